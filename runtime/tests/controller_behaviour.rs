//! The 1 kHz loop's contract: policy every k-th tick, linear interpolation between policy
//! outputs, watchdog hold then ramp to the safe pose, typed faults for bad observations and
//! time, fault clearing, and a controller that lives in a `static`. Time comes from a mock clock.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use common::{hand_limits, Policy, Rng, N_ACT, SMALL_DIMS};
use unidex_runtime::{
    Clock, Command, Controller, ControllerConfig, Fault, InferenceScratch, Instant, MockClock,
    Mode, Observation, PolicyBlob, SafetyLimits, VerifiedKernel,
};

const MS: u64 = 1_000_000;

/// Limits loose enough that interpolation is never clipped.
fn loose_limits() -> SafetyLimits<N_ACT> {
    SafetyLimits::new([-10.0; N_ACT], [10.0; N_ACT], [1e4; N_ACT], [1e8; N_ACT])
}

struct Rig {
    policy: Policy,
    bytes: Vec<u8>,
}

impl Rig {
    fn new() -> Rig {
        let mut policy = Policy::random(&SMALL_DIMS, 77);
        // Joint limits in the blob wider than the action range, so targets are never clipped.
        policy.joint_min = vec![-10.0; N_ACT];
        policy.joint_max = vec![10.0; N_ACT];
        let bytes = policy.blob();
        Rig { policy, bytes }
    }
}

fn obs<'a>(stamp: u64, values: &'a [f32]) -> Observation<'a> {
    Observation {
        stamp: Instant::from_nanos(stamp),
        values,
        joint_position: &[],
        joint_velocity: &[],
    }
}

#[test]
fn policy_runs_every_kth_tick_and_targets_are_interpolated_linearly() {
    let rig = Rig::new();
    let blob = PolicyBlob::parse(&rig.bytes).unwrap();
    let cfg = ControllerConfig::new(1000, 100);
    assert_eq!(cfg.policy_period_ticks, 10);
    assert_eq!(ControllerConfig::new(1000, 60).policy_period_ticks, 17);
    let mut c = Box::new(Controller::<N_ACT, 64>::new(cfg, loose_limits()));
    c.load_policy(blob).unwrap();
    c.start(Instant::from_nanos(0), &[0.0; N_ACT]).unwrap();
    let x = rig.policy.observation(&mut Rng(3));
    let mut expected = [0f32; N_ACT];
    InferenceScratch::<64>::new()
        .forward(&blob, VerifiedKernel::PORTABLE, &x, &mut expected)
        .unwrap();
    let clock = MockClock::new(Instant::from_nanos(0));
    let mut cmds: Vec<Command<N_ACT>> = Vec::new();
    for _ in 0..30 {
        clock.advance(MS);
        // The same observation every tick (stamp = its measurement time, 1 ms old).
        let o = obs(clock.now().as_nanos() - MS, &x);
        cmds.push(c.tick_with(&clock, &o));
    }
    let steps: Vec<usize> = cmds
        .iter()
        .enumerate()
        .filter(|(_, c)| c.policy_step)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(steps, vec![0, 10, 20]);
    assert!(cmds
        .iter()
        .all(|c| c.mode == Mode::Policy && c.fault.is_none()));
    // Ticks 0..10 ramp from 0 to the policy target in ten equal steps.
    for (i, cmd) in cmds.iter().take(10).enumerate() {
        let t = (i + 1) as f32 / 10.0;
        for j in 0..N_ACT {
            assert_eq!(cmd.position[j], expected[j] * t, "tick {i} joint {j}");
        }
    }
    // Same input, so later policy steps hold the target.
    assert_eq!(cmds[29].position, expected);
    assert_eq!(c.policy_steps(), 3);
}

#[test]
fn stale_observations_trip_the_watchdog_then_hold_then_ramp_to_the_safe_pose() {
    let rig = Rig::new();
    let blob = PolicyBlob::parse(&rig.bytes).unwrap();
    let limits = hand_limits();
    let cfg = ControllerConfig::new(1000, 100).with_watchdog(30, 50);
    let mut c = Box::new(Controller::<N_ACT, 64>::new(cfg, limits));
    c.load_policy(blob).unwrap();
    let mut start = [0.2f32; N_ACT];
    start[2] = 0.2;
    c.start(Instant::from_nanos(0), &start).unwrap();
    let x = rig.policy.observation(&mut Rng(4));
    let mut now = 0;
    for _ in 0..40 {
        now += MS;
        assert!(c
            .tick(Instant::from_nanos(now), &obs(now, &x))
            .fault
            .is_none());
    }
    // The sensor freezes: same stamp from now on.
    let frozen = now;
    let mut modes = Vec::new();
    let mut last = None;
    for _ in 0..20_000 {
        now += MS;
        let cmd = c.tick(Instant::from_nanos(now), &obs(frozen, &x));
        modes.push(cmd.mode);
        last = Some(cmd);
    }
    let first_hold = modes.iter().position(|&m| m == Mode::Hold).unwrap();
    // Stale ticks are counted from the first frozen tick (index 0); the 31st (index 30) is
    // "more than 30" and trips the watchdog.
    assert_eq!(first_hold, 30, "hold after more than 30 stale ticks");
    let first_ramp = modes.iter().position(|&m| m == Mode::SafeRamp).unwrap();
    assert_eq!(first_ramp, first_hold + 50);
    let last = last.unwrap();
    assert_eq!(last.fault, Some(Fault::StaleObservation));
    assert_eq!(
        &last.position, &limits.safe_position,
        "ended at the safe pose"
    );
    assert!(last.velocity.iter().all(|&v| v == 0.0));
}

#[test]
fn bad_observations_latch_typed_faults_until_cleared() {
    let rig = Rig::new();
    let blob = PolicyBlob::parse(&rig.bytes).unwrap();
    let x = rig.policy.observation(&mut Rng(5));
    type Edit = Box<dyn Fn(&mut Vec<f32>, &mut u64)>;
    let cases: Vec<(Edit, Fault)> = vec![
        (
            Box::new(|v, _| v[3] = f32::NAN),
            Fault::NonFiniteObservation,
        ),
        (
            Box::new(|v, _| v[0] = f32::INFINITY),
            Fault::NonFiniteObservation,
        ),
        (Box::new(|v, _| v[7] = 1e30), Fault::ObservationOutOfRange),
        (Box::new(|_, s| *s -= 5 * MS), Fault::OutOfOrderTimestamp),
        (Box::new(|_, s| *s += 5 * MS), Fault::FutureTimestamp),
        (Box::new(|v, _| v.truncate(10)), Fault::ObservationShape),
    ];
    for (edit, want) in cases {
        let mut c = Box::new(Controller::<N_ACT, 64>::new(
            ControllerConfig::new(1000, 100),
            hand_limits(),
        ));
        c.load_policy(blob).unwrap();
        c.start(Instant::from_nanos(0), &[0.1; N_ACT]).unwrap();
        let mut now = 0;
        for _ in 0..20 {
            now += MS;
            assert!(c
                .tick(Instant::from_nanos(now), &obs(now, &x))
                .fault
                .is_none());
        }
        now += MS;
        let (mut v, mut stamp) = (x.clone(), now);
        edit(&mut v, &mut stamp);
        let cmd = c.tick(Instant::from_nanos(now), &obs(stamp, &v));
        assert_eq!(cmd.fault, Some(want));
        assert_eq!(cmd.mode, Mode::Hold);
        assert_eq!(c.fault_mask(), want.bit());
        // Good observations do not clear it by themselves.
        for _ in 0..5 {
            now += MS;
            assert_eq!(
                c.tick(Instant::from_nanos(now), &obs(now, &x)).fault,
                Some(want)
            );
        }
        c.clear_fault();
        now += MS;
        let cmd = c.tick(Instant::from_nanos(now), &obs(now, &x));
        assert_eq!(
            (cmd.fault, cmd.mode, cmd.policy_step),
            (None, Mode::Policy, true)
        );
    }
}

#[test]
fn clock_going_backwards_is_a_fault() {
    let mut c = Box::new(Controller::<N_ACT, 64>::new(
        ControllerConfig::new(1000, 100),
        hand_limits(),
    ));
    c.start(Instant::from_nanos(10 * MS), &[0.1; N_ACT])
        .unwrap();
    let cmd = c.tick(Instant::from_nanos(11 * MS), &obs(11 * MS, &[]));
    assert_eq!((cmd.fault, cmd.mode), (None, Mode::Inactive));
    let cmd = c.tick(Instant::from_nanos(9 * MS), &obs(11 * MS, &[]));
    assert_eq!(cmd.fault, Some(Fault::ClockWentBackwards));
}

#[test]
fn effort_limit_bounds_the_command_around_the_measured_pose() {
    let rig = Rig::new();
    let blob = PolicyBlob::parse(&rig.bytes).unwrap();
    let limits = hand_limits();
    let mut c = Box::new(Controller::<N_ACT, 64>::new(
        ControllerConfig::new(1000, 100),
        limits,
    ));
    c.load_policy(blob).unwrap();
    let measured = [0.1f32; N_ACT];
    c.start(Instant::from_nanos(0), &measured).unwrap();
    let x = rig.policy.observation(&mut Rng(6));
    let mut now = 0;
    let band = limits.effort_max[10] / limits.stiffness[10]; // 0.1 rad at zero velocity
    for _ in 0..2000 {
        now += MS;
        let o = Observation {
            stamp: Instant::from_nanos(now),
            values: &x,
            joint_position: &measured,
            joint_velocity: &[0.0; N_ACT],
        };
        let cmd = c.tick(Instant::from_nanos(now), &o);
        for j in 0..N_ACT {
            let tau = limits.stiffness[j] * (cmd.position[j] - measured[j]);
            assert!(
                tau.abs() <= limits.effort_max[j] * (1.0 + 1e-4),
                "joint {j}: {tau} N·m"
            );
        }
    }
    assert!(band > 0.0);
}

#[test]
fn a_blob_of_the_wrong_width_is_handed_back() {
    let p = Policy::random(&[8, 16, 24], 1);
    let bytes = p.blob();
    let blob = PolicyBlob::parse(&bytes).unwrap();
    let mut narrow = Box::new(Controller::<12, 64>::new(
        ControllerConfig::new(1000, 100),
        SafetyLimits::new([-1.0; 12], [1.0; 12], [1.0; 12], [1.0; 12]),
    ));
    let (err, back) = narrow.load_policy(blob).unwrap_err();
    assert_eq!(
        err,
        unidex_runtime::LoadError::ActionWidth {
            expected: 12,
            found: 24
        }
    );
    assert_eq!(back.as_bytes().as_ptr(), bytes.as_ptr());
    let wide = Policy::random(&[8, 200, 24], 1).blob();
    let mut small = Box::new(Controller::<N_ACT, 64>::new(
        ControllerConfig::new(1000, 100),
        hand_limits(),
    ));
    let (err, _) = small
        .load_policy(PolicyBlob::parse(&wide).unwrap())
        .unwrap_err();
    assert_eq!(
        err,
        unidex_runtime::LoadError::ScratchTooSmall { needed: 256 }
    );
}

const STATIC_LIMITS: SafetyLimits<4> = SafetyLimits::new([-1.0; 4], [1.0; 4], [2.0; 4], [20.0; 4]);
static STATIC_CONTROLLER: Controller<'static, 4, 64> =
    Controller::new(ControllerConfig::new(1000, 50), STATIC_LIMITS);

#[test]
fn a_controller_can_live_in_a_static() {
    assert_eq!(STATIC_CONTROLLER.config().policy_period_ticks, 20);
    assert_eq!(STATIC_CONTROLLER.mode(), Mode::Inactive);
    let mut c = STATIC_CONTROLLER.clone();
    let cmd = c.tick(Instant::from_nanos(MS), &obs(MS, &[]));
    assert_eq!(cmd.position, [0.0; 4]); // the default safe pose, mid-range
}

/// The arm's wrist workspace (UniDexFPM rig): joints 0..6 of the command are a UR10e-class arm.
/// The controller starts with the wrist inside the box and its safe pose outside it; the watchdog
/// ramps to the safe pose. With the wrist limit every command keeps the wrist inside and the
/// ramp stops at the wall with `WORKSPACE` set; without it the ramp reaches the safe pose.
#[cfg(feature = "arm")]
#[test]
fn the_wrist_workspace_stops_the_arm_at_the_wall_of_its_box() {
    use unidex_runtime::arm_safety::{WristWorkspace, WristWorkspaceError};
    use unidex_runtime::LimitFlags;
    let inside = [0.0f32, -1.2, 1.6, -1.9, -1.57, 0.0];
    // A 0.5 m box around the start's wrist.
    let ws = common::wrist_box(inside.map(f64::from), 0.25);
    let mut start = [0.0f32; N_ACT];
    start[..6].copy_from_slice(&inside);
    let mut safe = start;
    safe[1] += 1.5; // the shoulder lifted: the wrist far outside the box
    let limits = loose_limits().with_safe_pose(safe, [1.0; N_ACT]);
    let outside = |cmd: &[f32; N_ACT]| ws.outside(&ws.arm_joints(cmd));
    assert_eq!(outside(&start), 0.0);
    assert!(outside(&safe) > 0.1);
    let run = |wrist: Option<WristWorkspace>| {
        let rig = Rig::new();
        let blob = PolicyBlob::parse(&rig.bytes).unwrap();
        let cfg = ControllerConfig::new(1000, 100).with_watchdog(5, 5);
        let mut c = Box::new(Controller::<N_ACT, 64>::new(cfg, limits));
        c.load_policy(blob).unwrap();
        c.set_wrist_workspace(wrist).unwrap();
        c.start(Instant::from_nanos(0), &start).unwrap();
        let x = rig.policy.observation(&mut Rng(5));
        let mut cmds = Vec::new();
        for t in 1..3000u64 {
            // One fresh observation, then a frozen sensor: hold, then the ramp to the safe pose.
            cmds.push(c.tick(Instant::from_nanos(t * MS), &obs(MS, &x)));
        }
        cmds
    };
    let limited = run(Some(ws));
    assert!(limited.iter().any(|c| c.mode == Mode::SafeRamp));
    assert!(limited.iter().all(|c| outside(&c.position) == 0.0));
    let last = limited.last().unwrap();
    assert!(last.limited.contains(LimitFlags::WORKSPACE));
    assert!(
        (last.position[1] - safe[1]).abs() > 0.1,
        "the arm stopped short of the safe pose"
    );
    // It got to the wall: a step 1 mrad further along the ramp leaves the box.
    let mut further = last.position;
    further[1] += 1e-3 * (safe[1] - further[1]).signum();
    assert!(outside(&further) > 0.0);
    // The hand's joints still reach their safe pose (the limit shortens the arm's step only).
    assert_eq!(last.position[6..], safe[6..]);
    let free = run(None);
    assert!(outside(&free.last().unwrap().position) > 0.1);
    assert_eq!(free.last().unwrap().position, safe);
    // A box with indices outside the command is refused.
    let mut c = Box::new(Controller::<N_ACT, 64>::new(
        ControllerConfig::new(1000, 100),
        limits,
    ));
    let bad = WristWorkspace {
        joints: [0, 1, 2, 3, 4, N_ACT as u16],
        ..ws
    };
    assert_eq!(
        c.set_wrist_workspace(Some(bad)),
        Err(WristWorkspaceError::Joints)
    );
}
