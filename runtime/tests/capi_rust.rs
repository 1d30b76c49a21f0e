//! The C ABI from Rust (feature `capi`): size/alignment checks, null handling, bad blobs and
//! kernels are reported as error codes, and a tick through the ABI equals a tick through the
//! Rust API bit for bit.
#![cfg(feature = "capi")]
mod common;

use common::{hand_limits, Policy, Rng, N_ACT, SMALL_DIMS};
use std::ptr;
use unidex_runtime::capi::*;
use unidex_runtime::{Controller, ControllerConfig, Instant, Observation, PolicyBlob};

fn c_limits() -> UnidexLimits {
    let l = hand_limits();
    let mut couplings = [UnidexCoupling {
        i: 0,
        j: 1,
        a_i: 0.0,
        a_j: 0.0,
        bound: 1.0,
    }; UNIDEX_MAX_COUPLINGS];
    for (c, r) in couplings.iter_mut().zip(l.active_couplings()) {
        *c = UnidexCoupling {
            i: r.i,
            j: r.j,
            a_i: r.a_i,
            a_j: r.a_j,
            bound: r.bound,
        };
    }
    UnidexLimits {
        position_min: l.position_min,
        position_max: l.position_max,
        velocity_max: l.velocity_max,
        acceleration_max: l.acceleration_max,
        effort_max: l.effort_max,
        stiffness: l.stiffness,
        damping: l.damping,
        safe_position: l.safe_position,
        ramp_velocity: l.ramp_velocity,
        workspace_axes: l.workspace.axes,
        workspace_min: l.workspace.min,
        workspace_max: l.workspace.max,
        cartesian_speed_max: l.cartesian_speed_max,
        coupling_count: l.coupling_count as u32,
        couplings,
    }
}

#[repr(C, align(64))]
struct Block([u8; 1 << 16]);

#[test]
fn abi_matches_the_rust_api_and_reports_errors() {
    assert!(unidex_controller_size() <= std::mem::size_of::<Block>() - 64);
    let mut mem = Box::new(Block([0; 1 << 16]));
    let cfg = UnidexConfig {
        tick_hz: 1000,
        policy_hz: 100,
        stale_after_ticks: 0,
        hold_ticks: 0,
    };
    let limits = c_limits();
    let mut h: *mut UnidexController = ptr::null_mut();
    let base = mem.0.as_mut_ptr().cast();
    let size = unidex_controller_size();
    unsafe {
        assert_eq!(
            unidex_controller_init(ptr::null_mut(), size, &cfg, &limits, &mut h),
            UNIDEX_ERR_NULL
        );
        assert_eq!(
            unidex_controller_init(base, size - 1, &cfg, &limits, &mut h),
            UNIDEX_ERR_SIZE
        );
        if unidex_controller_align() > 1 {
            let off = mem.0.as_mut_ptr().add(1).cast();
            assert_eq!(
                unidex_controller_init(off, size, &cfg, &limits, &mut h),
                UNIDEX_ERR_ALIGN
            );
        }
        let mut bad = limits;
        bad.velocity_max[3] = -1.0;
        assert_eq!(
            unidex_controller_init(base, size, &cfg, &bad, &mut h),
            UNIDEX_ERR_LIMITS
        );
        assert_eq!(
            unidex_controller_init(base, size, &cfg, &limits, &mut h),
            UNIDEX_OK
        );
    }
    let policy = Policy::random(&SMALL_DIMS, 8);
    let bytes: &'static [u8] = Box::leak(policy.blob().into_boxed_slice());
    let mut corrupt = bytes.to_vec();
    corrupt[100] ^= 1;
    unsafe {
        assert_eq!(
            unidex_controller_load_policy(h, corrupt.as_ptr(), corrupt.len()),
            UNIDEX_ERR_BLOB
        );
        assert_eq!(
            unidex_controller_load_policy(h, bytes.as_ptr(), bytes.len()),
            UNIDEX_OK
        );
        assert_eq!(unidex_controller_set_kernel(h, 99), UNIDEX_ERR_KERNEL);
        assert_eq!(
            unidex_controller_set_kernel(h, unidex_best_kernel()),
            UNIDEX_OK
        );
        assert_eq!(
            unidex_controller_start(h, 0, [0.1f32; N_ACT].as_ptr()),
            UNIDEX_OK
        );
    }
    let mut rust = Box::new(Controller::<N_ACT, 4096>::new(
        ControllerConfig::new(1000, 100),
        hand_limits(),
    ));
    rust.load_policy(PolicyBlob::parse(bytes).unwrap()).unwrap();
    rust.start(Instant::from_nanos(0), &[0.1; N_ACT]).unwrap();
    let mut rng = Rng(1);
    let jp = [0.1f32; N_ACT];
    let jv = [0.0f32; N_ACT];
    for t in 1..=500u64 {
        let x = policy.observation(&mut rng);
        let now = t * 1_000_000;
        let o = UnidexObservation {
            stamp_ns: now,
            values: x.as_ptr(),
            n_values: x.len(),
            joint_position: jp.as_ptr(),
            joint_velocity: jv.as_ptr(),
        };
        let mut out = std::mem::MaybeUninit::<UnidexCommand>::uninit();
        let c = unsafe {
            assert_eq!(
                unidex_controller_tick(h, now, &o, out.as_mut_ptr()),
                UNIDEX_OK
            );
            out.assume_init()
        };
        let r = rust.tick(
            Instant::from_nanos(now),
            &Observation {
                stamp: Instant::from_nanos(now),
                values: &x,
                joint_position: &jp,
                joint_velocity: &jv,
            },
        );
        assert_eq!(
            c.position.map(f32::to_bits),
            r.position.map(f32::to_bits),
            "tick {t}"
        );
        assert_eq!(
            (c.mode, c.fault, c.policy_step),
            (r.mode.code(), 0, u32::from(r.policy_step))
        );
    }
    unsafe {
        // A NaN observation latches a fault that the host reads and clears.
        let x = vec![f32::NAN; SMALL_DIMS[0]];
        let o = UnidexObservation {
            stamp_ns: 501_000_000,
            values: x.as_ptr(),
            n_values: x.len(),
            joint_position: ptr::null(),
            joint_velocity: ptr::null(),
        };
        let mut out = std::mem::MaybeUninit::<UnidexCommand>::uninit();
        assert_eq!(
            unidex_controller_tick(h, 501_000_000, &o, out.as_mut_ptr()),
            UNIDEX_OK
        );
        assert_eq!(unidex_controller_fault(h), 1);
        unidex_controller_clear_fault(h);
        assert_eq!(unidex_controller_fault(h), 0);
        assert_eq!(
            unidex_controller_tick(h, 0, ptr::null(), out.as_mut_ptr()),
            UNIDEX_ERR_NULL
        );
        unidex_controller_destroy(h);
    }
}
