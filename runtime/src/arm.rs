//! Arm kinematics for the UniDexFPM arm + hand rig: forward kinematics of a 6-DOF revolute arm
//! from standard Denavit–Hartenberg parameters, its geometric Jacobian, and the damped
//! least-squares IK step that turns a wrist pose delta into joint-target deltas.
//!
//! `no_std`, no allocation: nalgebra's fixed-size types only. Every function is total: a
//! non-finite input gives a zero step (never a panic), and the joint targets it returns are
//! always inside the arm's limits.
//!
//! The UniDexFPM action (the paper's public release): a wrist translation
//! `Δp = a · 1.0 m/s · dt` and a rotation `a · π · dt` as Euler-XYZ angles, turned into arm joint
//! deltas by damped least squares with `λ = 0.05` and added to the previous joint targets.

use nalgebra::{Isometry3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// Number of arm joints.
pub const ARM_JOINTS: usize = 6;

/// A 6-DOF revolute arm in standard DH convention: link `i` is
/// `Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)` with `θ_i = q_i + offset_i`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmKinematics {
    /// Link lengths `a_i` (m).
    pub a: [f64; ARM_JOINTS],
    /// Link offsets `d_i` (m).
    pub d: [f64; ARM_JOINTS],
    /// Link twists `α_i` (rad).
    pub alpha: [f64; ARM_JOINTS],
    /// Joint zero offsets (rad).
    pub offset: [f64; ARM_JOINTS],
    /// Lower joint limits (rad).
    pub lower: [f64; ARM_JOINTS],
    /// Upper joint limits (rad).
    pub upper: [f64; ARM_JOINTS],
}

impl ArmKinematics {
    /// A UR10e-class arm: Universal Robots' published DH parameters of the UR10e
    /// (`d1 = 0.1807`, `a2 = −0.6127`, `a3 = −0.57155`, `d4 = 0.17415`, `d5 = 0.11985`,
    /// `d6 = 0.11655` m; `α = (π/2, 0, 0, π/2, −π/2, 0)`), joint limits ±2π with the elbow ±π
    /// (the UniDexFPM release's limits).
    pub fn ur10e() -> Self {
        use core::f64::consts::{FRAC_PI_2, PI, TAU};
        ArmKinematics {
            a: [0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0],
            d: [0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655],
            alpha: [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0],
            offset: [0.0; ARM_JOINTS],
            lower: [-TAU, -TAU, -PI, -TAU, -TAU, -TAU],
            upper: [TAU, TAU, PI, TAU, TAU, TAU],
        }
    }

    /// The transform of link `i` at joint angle `q` (`Rz(θ) Tz(d) Tx(a) Rx(α)`).
    fn link(&self, i: usize, q: f64) -> Isometry3<f64> {
        let theta = q + self.offset[i];
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta);
        let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha[i]);
        // Rz(θ) Tz(d) Tx(a) Rx(α) = [Rz(θ) Rx(α) | Rz(θ) (a, 0, d)].
        let t = rz * Vector3::new(self.a[i], 0.0, self.d[i]);
        Isometry3::from_parts(Translation3::from(t), rz * rx)
    }

    /// The flange pose in the arm's base frame at joint angles `q`.
    pub fn forward(&self, q: &[f64; ARM_JOINTS]) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (i, &qi) in q.iter().enumerate() {
            t *= self.link(i, qi);
        }
        t
    }

    /// The geometric Jacobian at `q` in the base frame: rows 0..3 map joint rates to the flange's
    /// linear velocity (m/s per rad/s), rows 3..6 to its angular velocity; column `i` is
    /// `(z_{i−1} × (p_e − p_{i−1}), z_{i−1})`.
    pub fn jacobian(&self, q: &[f64; ARM_JOINTS]) -> Matrix6<f64> {
        let mut frames = [Isometry3::identity(); ARM_JOINTS + 1];
        for i in 0..ARM_JOINTS {
            frames[i + 1] = frames[i] * self.link(i, q[i]);
        }
        let pe = frames[ARM_JOINTS].translation.vector;
        let mut j = Matrix6::zeros();
        for i in 0..ARM_JOINTS {
            let z = frames[i].rotation * Vector3::z();
            let p = frames[i].translation.vector;
            let v = z.cross(&(pe - p));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// Clamps `q` into the joint limits; a non-finite entry becomes the middle of its range.
    pub fn clamp(&self, q: &mut [f64; ARM_JOINTS]) {
        for i in 0..ARM_JOINTS {
            q[i] = if q[i].is_finite() {
                q[i].clamp(self.lower[i], self.upper[i])
            } else {
                0.5 * (self.lower[i] + self.upper[i])
            };
        }
    }

    /// One damped least-squares step (Wampler 1986; Buss 2004, eq. 11):
    /// `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` for the pose error `e = (Δp, ω)` in the base frame, where
    /// `ω` is the rotation vector of the orientation change. Returns `Δq` (rad); zero when `q` or
    /// `e` is not finite or the system cannot be factored.
    pub fn dls_step(
        &self,
        q: &[f64; ARM_JOINTS],
        error: &Vector6<f64>,
        lambda: f64,
    ) -> Vector6<f64> {
        if !q.iter().all(|v| v.is_finite()) || !error.iter().all(|v| v.is_finite()) {
            return Vector6::zeros();
        }
        let j = self.jacobian(q);
        let a = j * j.transpose() + Matrix6::identity() * (lambda * lambda);
        match a.cholesky() {
            Some(c) => {
                let dq = j.transpose() * c.solve(error);
                if dq.iter().all(|v| v.is_finite()) {
                    dq
                } else {
                    Vector6::zeros()
                }
            }
            None => Vector6::zeros(),
        }
    }

    /// The UniDexFPM arm action: the new joint targets after moving the flange by `dp` (m, base
    /// frame) and rotating it by the Euler-XYZ angles `drot` (rad, applied in the base frame:
    /// `R ← Rx Ry Rz(drot) · R`), one DLS step with damping `lambda` from the current targets
    /// `q`, saturated to the joint limits. A non-finite input leaves the (clamped) targets as
    /// they were.
    pub fn pose_delta_targets(
        &self,
        q: &[f64; ARM_JOINTS],
        dp: &Vector3<f64>,
        drot: &Vector3<f64>,
        lambda: f64,
    ) -> [f64; ARM_JOINTS] {
        let mut base = *q;
        self.clamp(&mut base);
        let w = euler_xyz_rotation_vector(drot);
        let e = Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z);
        let dq = self.dls_step(&base, &e, lambda);
        let mut out = base;
        for i in 0..ARM_JOINTS {
            out[i] += dq[i];
        }
        self.clamp(&mut out);
        out
    }
}

/// The rotation vector (axis × angle, rad) of `Rx(e.x) · Ry(e.y) · Rz(e.z)`, the UniDexFPM
/// action's Euler-XYZ rotation delta.
pub fn euler_xyz_rotation_vector(e: &Vector3<f64>) -> Vector3<f64> {
    (Rotation3::from_axis_angle(&Vector3::x_axis(), e.x)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), e.y)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), e.z))
    .scaled_axis()
}

/// The pose error `(p_target − p, ω)` from `from` to `to`, both in the base frame, with `ω` the
/// rotation vector of `R_to · R_fromᵀ` (rad).
pub fn pose_error(from: &Isometry3<f64>, to: &Isometry3<f64>) -> Vector6<f64> {
    let dp = to.translation.vector - from.translation.vector;
    let w = (to.rotation * from.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, w.x, w.y, w.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (xorshift64*), so the tests need no RNG crate.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let u = (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
            lo + (hi - lo) * u
        }
        fn q(&mut self) -> [f64; ARM_JOINTS] {
            core::array::from_fn(|_| self.uniform(-3.0, 3.0))
        }
    }

    #[test]
    fn the_zero_pose_matches_the_dh_table() {
        // With every θ = 0 the UR10e flange sits at x = a2 + a3, y = −(d4 + d6), z = d1 − d5
        // (the UR convention: the arm stretched out along −x, tool pointing along −y).
        let k = ArmKinematics::ur10e();
        let t = k.forward(&[0.0; ARM_JOINTS]).translation.vector;
        let want = Vector3::new(-0.6127 - 0.57155, -(0.17415 + 0.11655), 0.1807 - 0.11985);
        assert!((t - want).norm() < 1e-12, "{t:?} vs {want:?}");
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let k = ArmKinematics::ur10e();
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let h = 1e-6;
        for _ in 0..200 {
            let q = rng.q();
            let j = k.jacobian(&q);
            let t0 = k.forward(&q);
            for i in 0..ARM_JOINTS {
                let (mut qp, mut qm) = (q, q);
                qp[i] += h;
                qm[i] -= h;
                let d = (pose_error(&t0, &k.forward(&qp)) - pose_error(&t0, &k.forward(&qm)))
                    / (2.0 * h);
                let col = j.column(i);
                assert!(
                    (d - col).norm() < 1e-6,
                    "column {i} at {q:?}: {d:?} vs {col:?}"
                );
            }
        }
    }

    #[test]
    fn repeated_dls_steps_reach_reachable_poses() {
        // Targets are poses of the arm itself (so reachable); the start is a perturbation of the
        // target's joints by up to 0.3 rad, the regime of a tracking controller; 200 steps reach
        // 1 mm and 5 mrad everywhere (damping slows convergence near singularities).
        let k = ArmKinematics::ur10e();
        let mut rng = Rng(42);
        let mut worst = 0.0f64;
        for _ in 0..500 {
            let target_q: [f64; ARM_JOINTS] = core::array::from_fn(|_| rng.uniform(-2.5, 2.5));
            let target = k.forward(&target_q);
            let mut q: [f64; ARM_JOINTS] =
                core::array::from_fn(|i| target_q[i] + rng.uniform(-0.3, 0.3));
            for _ in 0..200 {
                let e = pose_error(&k.forward(&q), &target);
                let dq = k.dls_step(&q, &e, 0.05);
                for i in 0..ARM_JOINTS {
                    q[i] += dq[i];
                }
            }
            let e = pose_error(&k.forward(&q), &target);
            worst = worst.max(e.fixed_rows::<3>(0).norm());
            assert!(
                e.fixed_rows::<3>(0).norm() < 1e-3 && e.fixed_rows::<3>(3).norm() < 5e-3,
                "target {target_q:?}: error {e:?}"
            );
        }
        // Damping slows convergence only near singularities (e.g. the wrist's sin q5 ≈ 0).
        assert!(worst < 1e-3, "{worst}");
    }

    #[test]
    fn a_pose_delta_moves_the_flange_by_about_that_delta() {
        // One 3.33 cm / 6° step (the release's largest per-step move) from a well-conditioned pose.
        let k = ArmKinematics::ur10e();
        let q = [0.3, -1.2, 1.5, -1.8, -1.5, 0.4];
        let (dp, drot) = (
            Vector3::new(0.02, -0.015, 0.0222),
            Vector3::new(0.05, -0.06, 0.08),
        );
        let q1 = k.pose_delta_targets(&q, &dp, &drot, 0.05);
        let moved = pose_error(&k.forward(&q), &k.forward(&q1));
        let want_w = euler_xyz_rotation_vector(&drot);
        assert!((moved.fixed_rows::<3>(0) - dp).norm() < 2e-3, "{moved:?}");
        assert!(
            (moved.fixed_rows::<3>(3) - want_w).norm() < 1e-2,
            "{moved:?}"
        );
    }

    #[test]
    fn bad_inputs_give_targets_inside_the_limits_and_no_panic() {
        let k = ArmKinematics::ur10e();
        let odd = [f64::NAN, f64::INFINITY, -f64::INFINITY, 1e300, -1e300, 0.0];
        let mut rng = Rng(7);
        for case in 0..2000 {
            let mut q = rng.q();
            q[case % ARM_JOINTS] = odd[case % odd.len()];
            let dp = Vector3::new(rng.uniform(-1.0, 1.0), odd[(case / 6) % 6], 0.01);
            let drot = Vector3::new(odd[(case / 36) % 6], 0.0, rng.uniform(-1.0, 1.0));
            for (dp, drot) in [(dp, drot), (Vector3::zeros(), Vector3::zeros())] {
                let out = k.pose_delta_targets(&q, &dp, &drot, 0.05);
                for i in 0..ARM_JOINTS {
                    assert!(out[i].is_finite() && out[i] >= k.lower[i] && out[i] <= k.upper[i]);
                }
            }
        }
        // At the fully stretched singularity (every θ = 0) the damping keeps the step bounded.
        let dq = k.dls_step(
            &[0.0; ARM_JOINTS],
            &Vector6::new(0.0, 0.0, 0.03, 0.0, 0.0, 0.0),
            0.05,
        );
        assert!(
            dq.iter().all(|v| v.is_finite()) && dq.norm() < 10.0,
            "{dq:?}"
        );
    }
}
