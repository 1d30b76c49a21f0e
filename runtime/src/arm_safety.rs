//! The arm's wrist-workspace limit, the Cartesian part of the safety layer for the UniDexFPM
//! arm-and-hand rig (the per-joint position, velocity, acceleration and effort limits of
//! [`crate::SafetyState`] hold for the arm joints as for any other).
//!
//! The wrist (the arm's flange) must stay inside an axis-aligned box of the arm's base frame. The
//! box is a constraint on `FK(q)`, not on the joints, so it cannot be a per-joint clamp: after the
//! per-joint filter, the step of the arm joints from the previous command `q₀` to the new one `q₁`
//! is shortened to `q₀ + α (q₁ − q₀)`, with `α ∈ [0, 1]` the largest fraction (found by bisection,
//! `2^−steps` resolution) whose wrist is inside the box — or, when `q₀`'s wrist is already
//! outside (a start outside the box), no farther outside than `q₀`'s, so the arm may always move
//! back in. A convex combination of two commands inside the joint limits and under the velocity
//! limit stays inside both. A 1 kHz step moves the wrist by millimetres, so along one step the
//! wrist path is close to a straight segment and the box (convex) meets it in one interval.
//!
//! `no_std`, no allocation, total: non-finite joints count as infinitely far outside, so such a
//! step is never taken.

use crate::arm::{ArmKinematics, ARM_JOINTS};

/// The wrist box and where the arm joints sit in the command vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WristWorkspace {
    /// The arm.
    pub kinematics: ArmKinematics,
    /// Indices of the six arm joints in the controller's command vector, base to wrist.
    pub joints: [u16; ARM_JOINTS],
    /// Lower corner of the flange-position box in the arm's base frame (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
    /// Bisection steps (resolution `2^−steps` of the step fraction). 16 is ample.
    pub bisection_steps: u32,
}

/// Why a [`WristWorkspace`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WristWorkspaceError {
    /// A joint index is not below the command's length, or two are equal.
    Joints,
    /// A corner is not finite or `min ≥ max` on an axis.
    Corners,
}

impl core::fmt::Display for WristWorkspaceError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WristWorkspaceError::Joints => {
                f.write_str("wrist workspace: arm joint indices must be distinct and below N")
            }
            WristWorkspaceError::Corners => f.write_str(
                "wrist workspace: box corners must be finite with min < max on every axis",
            ),
        }
    }
}

impl WristWorkspace {
    /// Checks the indices against a command of `n` joints and the box.
    pub fn validate(&self, n: usize) -> Result<(), WristWorkspaceError> {
        for (k, &j) in self.joints.iter().enumerate() {
            if j as usize >= n || self.joints[..k].contains(&j) {
                return Err(WristWorkspaceError::Joints);
            }
        }
        let ok = (0..3).all(|i| {
            self.min[i].is_finite() && self.max[i].is_finite() && self.min[i] < self.max[i]
        });
        if ok {
            Ok(())
        } else {
            Err(WristWorkspaceError::Corners)
        }
    }

    /// The arm joints of `command` (f64).
    pub fn arm_joints<const N: usize>(&self, command: &[f32; N]) -> [f64; ARM_JOINTS] {
        let mut q = [f64::NAN; ARM_JOINTS];
        for (qi, &j) in q.iter_mut().zip(&self.joints) {
            if let Some(v) = command.get(j as usize) {
                *qi = f64::from(*v);
            }
        }
        q
    }

    /// How far the wrist at arm joints `q` is outside the box (m, the largest per-axis excess; 0
    /// inside, +∞ for a non-finite pose).
    pub fn outside(&self, q: &[f64; ARM_JOINTS]) -> f64 {
        if q.iter().any(|v| !v.is_finite()) {
            return f64::INFINITY;
        }
        let p = self.kinematics.forward(q).translation.vector;
        let mut worst = 0.0f64;
        for i in 0..3 {
            let e = (self.min[i] - p[i]).max(p[i] - self.max[i]);
            worst = worst.max(e);
        }
        if worst.is_finite() {
            worst
        } else {
            f64::INFINITY
        }
    }

    /// The largest fraction `α ∈ [0, 1]` of the step from arm joints `from` to `to` whose wrist is
    /// inside the box, or no farther outside than `from`'s (see the module docs). 1 when the whole
    /// step is admissible, 0 when none of it is found to be.
    pub fn admissible_fraction(&self, from: &[f64; ARM_JOINTS], to: &[f64; ARM_JOINTS]) -> f64 {
        let allowed = self.outside(from).max(0.0);
        let at = |alpha: f64| {
            let mut q = [0.0; ARM_JOINTS];
            for i in 0..ARM_JOINTS {
                q[i] = from[i] + alpha * (to[i] - from[i]);
            }
            self.outside(&q)
        };
        let end = at(1.0);
        if !end.is_finite() {
            return 0.0;
        }
        if end <= allowed {
            return 1.0;
        }
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        for _ in 0..self.bisection_steps.min(52) {
            let mid = 0.5 * (lo + hi);
            if at(mid) <= allowed {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 0.5 m box centred on the flange at [`inside`].
    fn ws() -> WristWorkspace {
        let kinematics = ArmKinematics::ur10e();
        let p = kinematics.forward(&inside()).translation.vector;
        WristWorkspace {
            kinematics,
            joints: [0, 1, 2, 3, 4, 5],
            min: [p[0] - 0.25, p[1] - 0.25, p[2] - 0.25],
            max: [p[0] + 0.25, p[1] + 0.25, p[2] + 0.25],
            bisection_steps: 16,
        }
    }

    /// An arm pose (its flange in the middle of the box of `ws()`).
    fn inside() -> [f64; ARM_JOINTS] {
        [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]
    }

    #[test]
    fn steps_inside_pass_whole_and_steps_out_stop_at_the_wall() {
        let w = ws();
        let q0 = inside();
        assert_eq!(w.outside(&q0), 0.0, "the test pose is inside");
        let mut small = q0;
        small[0] += 1e-3;
        assert_eq!(w.admissible_fraction(&q0, &small), 1.0);
        // Lift the shoulder until the wrist leaves the box through its top or side.
        let mut far = q0;
        far[1] += 1.5;
        assert!(w.outside(&far) > 0.0);
        let a = w.admissible_fraction(&q0, &far);
        assert!(a > 0.0 && a < 1.0, "{a}");
        let mut at = [0.0; ARM_JOINTS];
        for i in 0..ARM_JOINTS {
            at[i] = q0[i] + a * (far[i] - q0[i]);
        }
        assert_eq!(w.outside(&at), 0.0);
        // Just past the fraction found, the wrist is outside: the wall, to 2^-16.
        for i in 0..ARM_JOINTS {
            at[i] = q0[i] + (a + 2.0 / 65536.0) * (far[i] - q0[i]);
        }
        assert!(w.outside(&at) > 0.0);
    }

    #[test]
    fn from_outside_the_arm_may_move_back_in_but_not_farther_out() {
        let w = ws();
        let mut out = inside();
        out[1] += 1.5;
        let d = w.outside(&out);
        assert!(d > 0.0);
        assert_eq!(w.admissible_fraction(&out, &inside()), 1.0);
        let mut farther = out;
        farther[1] += 0.3;
        assert!(w.outside(&farther) > d);
        let a = w.admissible_fraction(&out, &farther);
        assert!(a < 1.0, "{a}");
    }

    #[test]
    fn non_finite_poses_and_bad_configs_are_refused_without_panicking() {
        let w = ws();
        let mut nan = inside();
        nan[2] = f64::NAN;
        assert_eq!(w.outside(&nan), f64::INFINITY);
        assert_eq!(w.admissible_fraction(&inside(), &nan), 0.0);
        // From a non-finite command every intermediate pose is non-finite too (the safety
        // filter's commands are always finite, so the controller never starts a step there).
        assert_eq!(w.admissible_fraction(&nan, &inside()), 0.0);
        assert_eq!(w.admissible_fraction(&nan, &nan), 0.0);
        assert_eq!(w.validate(6), Ok(()));
        assert_eq!(w.validate(5), Err(WristWorkspaceError::Joints));
        let twice = WristWorkspace {
            joints: [0, 1, 2, 3, 4, 4],
            ..w
        };
        assert_eq!(twice.validate(26), Err(WristWorkspaceError::Joints));
        let flat = WristWorkspace {
            min: [0.0, 0.0, 1.0],
            ..w
        };
        assert_eq!(flat.validate(26), Err(WristWorkspaceError::Corners));
        let q: [f32; 3] = [0.0; 3];
        assert!(w.arm_joints(&q).iter().any(|v| v.is_nan()));
    }
}
