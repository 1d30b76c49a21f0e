//! The per-tick safety filter: every command passes through [`SafetyState::step`].
//!
//! Order of priority (highest first): position limits (joint ∩ policy ∩ workspace box),
//! velocity limits, acceleration limits with a braking-distance bound, effort limits, then
//! the coupled constraints (Cartesian root speed ball, finger coupling halfspaces) by projection.
//! Position and velocity limits hold for every command exactly (they are clamped last);
//! acceleration holds too, because the braking bound keeps it feasible, unless the state was
//! put outside the limits from outside (then flagged `ACCELERATION_DROPPED`).

use crate::projection::{project, Ball, PairHalfspace, ProjectionProblem};
use crate::softmath::sqrt_f32;
use crate::{LimitFlags, SafetyLimits, MAX_COUPLINGS};

/// Largest residual of a coupled constraint accepted without setting `COUPLED_UNMET`
/// (joint units).
pub const COUPLED_TOLERANCE: f32 = 1e-4;

/// The last command (position and velocity) the filter produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyState<const N: usize> {
    position: [f32; N],
    velocity: [f32; N],
}

impl<const N: usize> SafetyState<N> {
    /// At rest at `position`.
    #[must_use]
    pub const fn new(position: [f32; N]) -> Self {
        SafetyState {
            position,
            velocity: [0.0; N],
        }
    }

    /// Last commanded position (rad or m).
    #[must_use]
    pub fn position(&self) -> &[f32; N] {
        &self.position
    }

    /// Last commanded velocity (rad/s or m/s).
    #[must_use]
    pub fn velocity(&self) -> &[f32; N] {
        &self.velocity
    }

    /// Filter one desired target into the next command.
    ///
    /// `pos_lo`/`pos_hi` are the effective position bounds (rad or m), `measured` the measured
    /// joint positions and velocities (for effort limiting), `dt` the tick period (s),
    /// `projection_iterations` the Dykstra sweep limit.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        limits: &SafetyLimits<N>,
        pos_lo: &[f32; N],
        pos_hi: &[f32; N],
        desired: &[f32; N],
        measured: Option<(&[f32; N], &[f32; N])>,
        dt: f32,
        projection_iterations: u32,
    ) -> LimitFlags {
        let mut flags = LimitFlags::NONE;
        let mut lo = [0f32; N];
        let mut hi = [0f32; N];
        let mut target = *desired;
        let ws = &limits.workspace;
        for j in 0..N {
            let (q0, v0) = (self.position[j], self.velocity[j]);
            if !target[j].is_finite() {
                target[j] = q0;
                flags.insert(LimitFlags::NON_FINITE_TARGET);
            }
            let (pmin, pmax) = (pos_lo[j], pos_hi[j]);
            let vmax = limits.velocity_max[j];
            let a = limits.acceleration_max[j];
            let ad = a * dt;
            // Effort band around the measured pose (position units), if effort limiting is on.
            let kp = limits.stiffness[j];
            let band = match measured {
                Some((qm, qdm)) if kp > 0.0 && limits.effort_max[j].is_finite() => {
                    let tau = limits.effort_max[j];
                    let kd_v = limits.damping[j] * qdm[j];
                    Some((qm[j] + (-tau + kd_v) / kp, qm[j] + (tau + kd_v) / kp))
                }
                _ => None,
            };
            // Fastest speed towards each limit from which a stop at `a` is still possible.
            let brake_hi = sqrt_f32(ad * ad + 2.0 * a * (pmax - q0).max(0.0)) - ad;
            let brake_lo = ad - sqrt_f32(ad * ad + 2.0 * a * (q0 - pmin).max(0.0));
            let mut vlo = (-vmax).max(v0 - ad).max(brake_lo);
            let mut vhi = vmax.min(v0 + ad).min(brake_hi);
            if vlo > vhi {
                flags.insert(LimitFlags::ACCELERATION_DROPPED);
                vlo = (-vmax).max(brake_lo).min(0.0);
                vhi = vmax.min(brake_hi).max(0.0);
            }
            // While inside the effort band, also brake for its edges (soft: only if compatible
            // with the hard rate limits), so the command stops at the edge instead of overshooting.
            if let Some((e_lo, e_hi)) = band {
                if q0 >= e_lo && q0 <= e_hi {
                    let eb_hi = sqrt_f32(ad * ad + 2.0 * a * (e_hi - q0)) - ad;
                    let eb_lo = ad - sqrt_f32(ad * ad + 2.0 * a * (q0 - e_lo));
                    let (nl, nh) = (vlo.max(eb_lo), vhi.min(eb_hi));
                    if nl <= nh {
                        (vlo, vhi) = (nl, nh);
                    }
                }
            }
            let mut l = pmin.max(q0 + vlo * dt);
            let mut h = pmax.min(q0 + vhi * dt);
            if l > h {
                let c = q0.clamp(pmin, pmax);
                (l, h) = (c, c);
            }
            let t = target[j];
            if t < limits.position_min[j] || t > limits.position_max[j] {
                flags.insert(LimitFlags::POSITION);
            }
            if let Some(k) = ws.axes.iter().position(|&ax| ax as usize == j) {
                if t < ws.min[k] || t > ws.max[k] {
                    flags.insert(LimitFlags::WORKSPACE);
                }
            }
            let tv = (t - q0) / dt;
            if tv.abs() > vmax {
                flags.insert(LimitFlags::VELOCITY);
            } else if tv < v0 - ad || tv > v0 + ad || tv < brake_lo || tv > brake_hi {
                flags.insert(LimitFlags::ACCELERATION);
            }
            if let Some((e_lo, e_hi)) = band {
                if e_hi < l {
                    flags.insert(LimitFlags::EFFORT_UNREACHABLE);
                    h = l;
                } else if e_lo > h {
                    flags.insert(LimitFlags::EFFORT_UNREACHABLE);
                    l = h;
                } else {
                    if t < e_lo || t > e_hi {
                        flags.insert(LimitFlags::EFFORT);
                    }
                    l = l.max(e_lo);
                    h = h.min(e_hi);
                }
            }
            lo[j] = l;
            hi[j] = h;
        }

        let mut halfspaces = [PairHalfspace {
            i: 0,
            j: 0,
            a_i: 0.0,
            a_j: 0.0,
            b: 1.0,
        }; MAX_COUPLINGS];
        let couplings = limits.active_couplings();
        for (h, c) in halfspaces.iter_mut().zip(couplings) {
            *h = PairHalfspace {
                i: c.i as usize,
                j: c.j as usize,
                a_i: c.a_i,
                a_j: c.a_j,
                b: c.bound,
            };
        }
        let ball = if limits.cartesian_speed_max.is_finite() {
            let axes = [
                ws.axes[0] as usize,
                ws.axes[1] as usize,
                ws.axes[2] as usize,
            ];
            Some(Ball {
                axes,
                center: [
                    self.position[axes[0]],
                    self.position[axes[1]],
                    self.position[axes[2]],
                ],
                radius: limits.cartesian_speed_max * dt,
            })
        } else {
            None
        };
        let problem = ProjectionProblem {
            lo: &lo,
            hi: &hi,
            halfspaces: &halfspaces[..couplings.len()],
            ball,
        };
        let report = project(&problem, &mut target, projection_iterations, 1e-7);
        if report.iterations > 0 {
            flags.insert(LimitFlags::PROJECTED);
        }
        if report.max_violation > COUPLED_TOLERANCE {
            flags.insert(LimitFlags::COUPLED_UNMET);
        }
        // `project` clamps into [lo, hi] last; the hard limits hold whatever it converged to.
        for j in 0..N {
            let q = target[j].clamp(lo[j], hi[j]);
            self.velocity[j] = (q - self.position[j]) / dt;
            self.position[j] = q;
        }
        flags
    }

    /// Shortens the last step of the joints `joints` to the fraction `alpha ∈ [0, 1]` of it,
    /// from `before` (the state the step started at), for a constraint on several joints at once
    /// applied after [`SafetyState::step`] (the wrist workspace of an arm). A convex combination of
    /// the two commands keeps every per-joint position and velocity limit; the velocity becomes
    /// the shortened step over `dt`.
    pub fn shorten_step(&mut self, before: &SafetyState<N>, joints: &[u16], alpha: f32, dt: f32) {
        let alpha = if alpha.is_finite() {
            alpha.clamp(0.0, 1.0)
        } else {
            0.0
        };
        for &j in joints {
            if let (Some(p), Some(&p0)) = (
                self.position.get_mut(j as usize),
                before.position.get(j as usize),
            ) {
                let q = p0 + alpha * (*p - p0);
                self.velocity[j as usize] = (q - p0) / dt;
                *p = q;
            }
        }
    }
}
