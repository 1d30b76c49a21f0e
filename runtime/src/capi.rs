//! C ABI (feature `capi`): an opaque controller placed in caller-provided memory.
//!
//! Sized for the grasping hand: [`UNIDEX_N_ACT`] joints and activation scratch of
//! [`UNIDEX_MAX_WIDTH`] bytes (any blob the format allows). A ros2_control controller calls
//! `unidex_controller_size`/`_align` once, allocates, calls `_init`, `_load_policy`, `_start` in
//! `on_activate`, then `_tick` in every `update()`. Nothing here allocates, blocks or panics.
//! The header `include/unidex_runtime.h` is generated from this file by cbindgen.
//!
//! `unsafe` is confined to turning the caller's raw pointers into references; each function
//! documents what the caller must guarantee.

use core::ffi::c_void;
use core::mem::{align_of, size_of};

use crate::{
    Controller, ControllerConfig, Coupling, Instant, Kernel, Observation, PolicyBlob, SafetyLimits,
    Workspace, MAX_COUPLINGS,
};

/// Joints per command in this ABI (6 hand-root DOF + 18 finger joints).
pub const UNIDEX_N_ACT: usize = 24;
/// Activation scratch width (bytes) of the ABI's controller: the format's largest layer.
pub const UNIDEX_MAX_WIDTH: usize = 4096;
/// Capacity of the coupling table.
pub const UNIDEX_MAX_COUPLINGS: usize = 16;

/// Success.
pub const UNIDEX_OK: i32 = 0;
/// A required pointer was null.
pub const UNIDEX_ERR_NULL: i32 = -1;
/// The memory block is smaller than `unidex_controller_size()`.
pub const UNIDEX_ERR_SIZE: i32 = -2;
/// The memory block is not aligned to `unidex_controller_align()`.
pub const UNIDEX_ERR_ALIGN: i32 = -3;
/// The policy blob failed validation (magic, version, sizes, CRC, values).
pub const UNIDEX_ERR_BLOB: i32 = -4;
/// The policy does not fit this controller (action width, limits disjoint).
pub const UNIDEX_ERR_POLICY: i32 = -5;
/// The safety limits are invalid.
pub const UNIDEX_ERR_LIMITS: i32 = -6;
/// The requested kernel is unknown or not supported by this CPU.
pub const UNIDEX_ERR_KERNEL: i32 = -7;

const _: () = assert!(UNIDEX_MAX_COUPLINGS == MAX_COUPLINGS);

type Inner = Controller<'static, UNIDEX_N_ACT, UNIDEX_MAX_WIDTH>;

/// Opaque controller; lives in memory the caller provides.
pub struct UnidexController {
    inner: Inner,
}

/// `a_i · q[i] + a_j · q[j] ≤ bound` between two joints.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct UnidexCoupling {
    /// First joint index.
    pub i: u16,
    /// Second joint index.
    pub j: u16,
    /// Coefficient of `q[i]`.
    pub a_i: f32,
    /// Coefficient of `q[j]`.
    pub a_j: f32,
    /// Right-hand side.
    pub bound: f32,
}

/// Safety limits (see the Rust `SafetyLimits` for the meaning of each field).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct UnidexLimits {
    /// Joint position lower limits (rad or m).
    pub position_min: [f32; UNIDEX_N_ACT],
    /// Joint position upper limits (rad or m).
    pub position_max: [f32; UNIDEX_N_ACT],
    /// Joint speed limits (rad/s or m/s).
    pub velocity_max: [f32; UNIDEX_N_ACT],
    /// Joint acceleration limits (rad/s² or m/s²).
    pub acceleration_max: [f32; UNIDEX_N_ACT],
    /// Joint effort limits (N·m or N); infinity disables.
    pub effort_max: [f32; UNIDEX_N_ACT],
    /// PD position gains used to estimate effort; 0 disables effort limiting.
    pub stiffness: [f32; UNIDEX_N_ACT],
    /// PD damping used to estimate effort.
    pub damping: [f32; UNIDEX_N_ACT],
    /// Pose to ramp to after a fault or watchdog trip (rad or m).
    pub safe_position: [f32; UNIDEX_N_ACT],
    /// Ramp speed to the safe pose (rad/s or m/s).
    pub ramp_velocity: [f32; UNIDEX_N_ACT],
    /// Action indices of the hand-root x, y, z translation.
    pub workspace_axes: [u16; 3],
    /// Workspace box lower corner (m).
    pub workspace_min: [f32; 3],
    /// Workspace box upper corner (m).
    pub workspace_max: [f32; 3],
    /// Root translation speed limit (m/s); infinity disables.
    pub cartesian_speed_max: f32,
    /// Used entries of `couplings`.
    pub coupling_count: u32,
    /// Coupling halfspaces.
    pub couplings: [UnidexCoupling; UNIDEX_MAX_COUPLINGS],
}

/// Loop timing.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct UnidexConfig {
    /// Control rate (Hz), e.g. 1000.
    pub tick_hz: u32,
    /// Policy rate (Hz), e.g. 100; the policy runs every round(tick_hz / policy_hz) ticks.
    pub policy_hz: u32,
    /// Watchdog: ticks without a fresh observation before the stale fault (0: default).
    pub stale_after_ticks: u32,
    /// Ticks to hold before ramping to the safe pose (0: default).
    pub hold_ticks: u32,
}

/// One observation. `joint_position` / `joint_velocity` may both be null.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct UnidexObservation {
    /// Measurement time (ns, same clock as `now_ns`).
    pub stamp_ns: u64,
    /// Policy input, `n_values` floats.
    pub values: *const f32,
    /// Number of floats at `values` (must equal the policy's observation width).
    pub n_values: usize,
    /// `UNIDEX_N_ACT` measured joint positions, or null.
    pub joint_position: *const f32,
    /// `UNIDEX_N_ACT` measured joint velocities, or null.
    pub joint_velocity: *const f32,
}

/// One tick's command.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct UnidexCommand {
    /// Tick time (ns).
    pub stamp_ns: u64,
    /// Position targets (rad or m).
    pub position: [f32; UNIDEX_N_ACT],
    /// Command velocity (rad/s or m/s).
    pub velocity: [f32; UNIDEX_N_ACT],
    /// 0 inactive, 1 policy, 2 hold, 3 ramp to safe pose.
    pub mode: u32,
    /// Bit set of active limits (see the Rust `LimitFlags`).
    pub limited: u32,
    /// Latched fault code (0: none; see the Rust `Fault::code`).
    pub fault: u32,
    /// 1 if the policy ran on this tick.
    pub policy_step: u32,
}

fn limits_from_c(l: &UnidexLimits) -> SafetyLimits<UNIDEX_N_ACT> {
    let mut s = SafetyLimits::new(
        l.position_min,
        l.position_max,
        l.velocity_max,
        l.acceleration_max,
    )
    .with_effort(l.effort_max, l.stiffness, l.damping)
    .with_safe_pose(l.safe_position, l.ramp_velocity)
    .with_workspace(Workspace {
        axes: l.workspace_axes,
        min: l.workspace_min,
        max: l.workspace_max,
    })
    .with_cartesian_speed(l.cartesian_speed_max);
    for c in l
        .couplings
        .iter()
        .take((l.coupling_count as usize).min(MAX_COUPLINGS))
    {
        s = s.with_coupling(Coupling {
            i: c.i,
            j: c.j,
            a_i: c.a_i,
            a_j: c.a_j,
            bound: c.bound,
        });
    }
    if l.coupling_count as usize > MAX_COUPLINGS {
        s.coupling_count = l.coupling_count as usize; // rejected by validate()
    }
    s
}

/// Bytes of memory `unidex_controller_init` needs.
#[no_mangle]
pub extern "C" fn unidex_controller_size() -> usize {
    size_of::<UnidexController>()
}

/// Alignment (bytes) of the memory `unidex_controller_init` needs.
#[no_mangle]
pub extern "C" fn unidex_controller_align() -> usize {
    align_of::<UnidexController>()
}

/// Fastest kernel this CPU supports (0 portable, 1 AVX2, 2 AVX-512 VNNI).
#[no_mangle]
pub extern "C" fn unidex_best_kernel() -> u32 {
    crate::VerifiedKernel::best().kernel().code()
}

/// Construct a controller in `mem` (`mem_len` bytes, aligned to `unidex_controller_align()`),
/// and store its handle in `*out`. No policy is loaded yet.
///
/// # Safety
/// `mem` must be valid for writes of `mem_len` bytes and not used for anything else while the
/// controller lives; `config`, `limits` and `out` must be valid pointers (or null, reported).
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_init(
    mem: *mut c_void,
    mem_len: usize,
    config: *const UnidexConfig,
    limits: *const UnidexLimits,
    out: *mut *mut UnidexController,
) -> i32 {
    if mem.is_null() || config.is_null() || limits.is_null() || out.is_null() {
        return UNIDEX_ERR_NULL;
    }
    if mem_len < size_of::<UnidexController>() {
        return UNIDEX_ERR_SIZE;
    }
    if !(mem as usize).is_multiple_of(align_of::<UnidexController>()) {
        return UNIDEX_ERR_ALIGN;
    }
    // SAFETY: both pointers are non-null and, by the contract above, valid for reads.
    let (cfg, lim) = unsafe { (&*config, &*limits) };
    let limits = limits_from_c(lim);
    if limits.validate().is_err() {
        return UNIDEX_ERR_LIMITS;
    }
    let mut c = ControllerConfig::new(cfg.tick_hz, cfg.policy_hz);
    if cfg.stale_after_ticks > 0 {
        c.stale_after_ticks = cfg.stale_after_ticks;
    }
    if cfg.hold_ticks > 0 {
        c.hold_ticks = cfg.hold_ticks;
    }
    let ctrl = mem.cast::<UnidexController>();
    // SAFETY: `mem` is non-null, large enough and aligned (checked above) and writable by the
    // contract; `write` does not read or drop the old contents.
    unsafe {
        ctrl.write(UnidexController {
            inner: Controller::new(c, limits),
        });
        *out = ctrl;
    }
    UNIDEX_OK
}

/// Turn a handle into a reference (null → None).
///
/// # Safety
/// `ctrl` must be null or a handle from `unidex_controller_init` not used concurrently.
unsafe fn inner<'a>(ctrl: *mut UnidexController) -> Option<&'a mut Inner> {
    // SAFETY: by the caller's contract the handle points to a live, exclusively used controller.
    unsafe { ctrl.as_mut().map(|c| &mut c.inner) }
}

/// Validate `blob` (`len` bytes) and use it as the policy.
///
/// # Safety
/// `ctrl` as for `unidex_controller_init`'s handle; `blob` must stay valid and unmodified for as
/// long as the controller is used (the controller reads the weights in place).
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_load_policy(
    ctrl: *mut UnidexController,
    blob: *const u8,
    len: usize,
) -> i32 {
    // SAFETY: see the function contract.
    let Some(c) = (unsafe { inner(ctrl) }) else {
        return UNIDEX_ERR_NULL;
    };
    if blob.is_null() {
        return UNIDEX_ERR_NULL;
    }
    // SAFETY: the caller guarantees `len` readable bytes that outlive the controller.
    let bytes: &'static [u8] = unsafe { core::slice::from_raw_parts(blob, len) };
    match PolicyBlob::parse(bytes) {
        Err(_) => UNIDEX_ERR_BLOB,
        Ok(b) => match c.load_policy(b) {
            Ok(()) => UNIDEX_OK,
            Err(_) => UNIDEX_ERR_POLICY,
        },
    }
}

/// Choose the inference kernel (0 portable, 1 AVX2, 2 AVX-512 VNNI).
///
/// # Safety
/// `ctrl` as for `unidex_controller_load_policy`.
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_set_kernel(
    ctrl: *mut UnidexController,
    kernel: u32,
) -> i32 {
    // SAFETY: see the function contract.
    let Some(c) = (unsafe { inner(ctrl) }) else {
        return UNIDEX_ERR_NULL;
    };
    match Kernel::from_code(kernel).map(|k| c.set_kernel(k)) {
        Some(Ok(())) => UNIDEX_OK,
        _ => UNIDEX_ERR_KERNEL,
    }
}

/// Start at rest at `position` (`UNIDEX_N_ACT` floats, clamped into the limits).
///
/// # Safety
/// `ctrl` as above; `position` must point to `UNIDEX_N_ACT` readable floats.
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_start(
    ctrl: *mut UnidexController,
    now_ns: u64,
    position: *const f32,
) -> i32 {
    // SAFETY: see the function contract.
    let Some(c) = (unsafe { inner(ctrl) }) else {
        return UNIDEX_ERR_NULL;
    };
    if position.is_null() {
        return UNIDEX_ERR_NULL;
    }
    // SAFETY: the caller guarantees UNIDEX_N_ACT readable floats; f32 arrays have align 4.
    let p = unsafe { &*position.cast::<[f32; UNIDEX_N_ACT]>() };
    match c.start(Instant::from_nanos(now_ns), p) {
        Ok(()) => UNIDEX_OK,
        Err(_) => UNIDEX_ERR_LIMITS,
    }
}

/// Run one tick at `now_ns` with `obs`, writing the command to `out`.
///
/// # Safety
/// `ctrl` as above; `obs` and `out` valid; `obs->values` readable for `obs->n_values` floats;
/// `obs->joint_position` / `joint_velocity` null or readable for `UNIDEX_N_ACT` floats each.
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_tick(
    ctrl: *mut UnidexController,
    now_ns: u64,
    obs: *const UnidexObservation,
    out: *mut UnidexCommand,
) -> i32 {
    // SAFETY: see the function contract.
    let Some(c) = (unsafe { inner(ctrl) }) else {
        return UNIDEX_ERR_NULL;
    };
    if obs.is_null() || out.is_null() {
        return UNIDEX_ERR_NULL;
    }
    // SAFETY: non-null and valid by the contract.
    let o = unsafe { &*obs };
    let slice = |p: *const f32, n: usize| -> &[f32] {
        if p.is_null() {
            &[]
        } else {
            // SAFETY: the caller guarantees `n` readable floats at a non-null `p`.
            unsafe { core::slice::from_raw_parts(p, n) }
        }
    };
    let both = !o.joint_position.is_null() && !o.joint_velocity.is_null();
    let n_joint = if both { UNIDEX_N_ACT } else { 0 };
    let observation = Observation {
        stamp: Instant::from_nanos(o.stamp_ns),
        values: slice(o.values, o.n_values),
        joint_position: slice(o.joint_position, n_joint),
        joint_velocity: slice(o.joint_velocity, n_joint),
    };
    let cmd = c.tick(Instant::from_nanos(now_ns), &observation);
    let result = UnidexCommand {
        stamp_ns: cmd.stamp.as_nanos(),
        position: cmd.position,
        velocity: cmd.velocity,
        mode: cmd.mode.code(),
        limited: u32::from(cmd.limited.0),
        fault: cmd.fault.map_or(0, |f| f.code()),
        policy_step: u32::from(cmd.policy_step),
    };
    // SAFETY: `out` is non-null and writable by the contract.
    unsafe { out.write(result) };
    UNIDEX_OK
}

/// Latched fault code (0: none).
///
/// # Safety
/// `ctrl` as above.
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_fault(ctrl: *mut UnidexController) -> u32 {
    // SAFETY: see the function contract.
    unsafe { inner(ctrl) }
        .and_then(|c| c.fault())
        .map_or(0, |f| f.code())
}

/// Clear the latched fault (the policy resumes on the next fresh observation).
///
/// # Safety
/// `ctrl` as above.
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_clear_fault(ctrl: *mut UnidexController) {
    // SAFETY: see the function contract.
    if let Some(c) = unsafe { inner(ctrl) } {
        c.clear_fault();
    }
}

/// End the controller's life; the memory may be reused afterwards. (The controller owns no
/// resources, so this only drops it in place.)
///
/// # Safety
/// `ctrl` null or a live handle, not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn unidex_controller_destroy(ctrl: *mut UnidexController) {
    if !ctrl.is_null() {
        // SAFETY: a live handle by the contract, never used again.
        unsafe { core::ptr::drop_in_place(ctrl) };
    }
}
