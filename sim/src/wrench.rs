//! Wrench resistance of a set of point contacts with Coulomb friction, solved as a second-order
//! cone program with clarabel: the check UniDexFPM's goal synthesis applies to a candidate grasp
//! before its simulated gravity test (issue 15).
//!
//! For an external wrench `w = (f, τ)` on the object (about its centre of mass, world frame), the
//! grasp resists `w` when contact forces `c_i` exist with
//! `Σ_i c_i + f = 0`, `Σ_i (p_i − com) × c_i + τ = 0`, each `c_i` inside its friction cone
//! `‖c_i,t‖ ≤ μ c_i,n` and `c_i,n ≤ f_max` (a finger pushes, never pulls, with bounded force).
//! The program minimises `Σ c_i,n`; its infeasibility certifies that `w` cannot be resisted.
//!
//! A grasp passes [`WrenchCheck::check`] when it resists gravity plus each of the 12 vertices
//! `±r_f e_k` (forces) and `±r_τ e_k` (torques) of a cross-polytope of disturbances. The set of
//! resistible wrenches is convex, so it then resists gravity plus every wrench of that
//! cross-polytope: every `(f, τ)` with `Σ_k |f_k| / r_f + Σ_k |τ_k| / r_τ ≤ 1`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT,
    SolverStatus, SupportedConeT, ZeroConeT,
};
use nalgebra::Vector3;

use crate::error::{Result, SimError};

/// One point contact on the object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Contact point in the world frame (m).
    pub point: [f64; 3],
    /// Contact normal pointing into the object, the direction the finger pushes (any length > 0).
    pub normal: [f64; 3],
}

/// The settings of the wrench-resistance check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WrenchCheck {
    /// Coulomb friction coefficient μ ≥ 0 (the simulator's finger-object friction).
    pub friction: f64,
    /// Largest normal force of one contact (N).
    pub max_normal_force: f64,
    /// Disturbance forces `±r_f e_k` added to gravity (N).
    pub force_ball: f64,
    /// Disturbance torques `±r_τ e_k` added to gravity (N m).
    pub torque_ball: f64,
}

/// What the check found.
#[derive(Clone, Debug, PartialEq)]
pub struct WrenchReport {
    /// Every tested wrench resisted.
    pub resists: bool,
    /// The tested wrenches (gravity first, then gravity plus each disturbance vertex) that
    /// could not be resisted, as `(f, τ)`.
    pub failed: Vec<[f64; 6]>,
    /// The largest total normal force the resisted wrenches needed (N).
    pub max_total_normal_force: f64,
}

fn bad(field: &str, message: String) -> SimError {
    SimError::Config {
        source_name: "wrench check".into(),
        field: field.into(),
        message,
    }
}

impl WrenchCheck {
    fn validate(&self, contacts: &[Contact]) -> Result<()> {
        for (field, v) in [
            ("friction", self.friction),
            ("max_normal_force", self.max_normal_force),
            ("force_ball", self.force_ball),
            ("torque_ball", self.torque_ball),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("{v}: expected a finite value >= 0")));
            }
        }
        for (i, c) in contacts.iter().enumerate() {
            let n = Vector3::from(c.normal);
            if !c.point.iter().chain(&c.normal).all(|v| v.is_finite()) || n.norm() < 1e-12 {
                return Err(bad(
                    &format!("contacts[{i}]"),
                    "expected a finite point and a finite, non-zero normal".into(),
                ));
            }
        }
        Ok(())
    }

    /// Checks `contacts` on an object of mass `mass` (kg) with centre of mass `com` (world
    /// frame) under gravity `g` (m/s², world frame, e.g. `[0, 0, −9.81]`): gravity alone, then
    /// gravity plus each of the 12 disturbance vertices.
    pub fn check(
        &self,
        contacts: &[Contact],
        mass: f64,
        com: [f64; 3],
        g: [f64; 3],
    ) -> Result<WrenchReport> {
        self.validate(contacts)?;
        if !(mass.is_finite() && mass >= 0.0 && com.iter().chain(&g).all(|v| v.is_finite())) {
            return Err(bad(
                "mass",
                "expected a finite mass >= 0, centre of mass and gravity".into(),
            ));
        }
        let gravity = [mass * g[0], mass * g[1], mass * g[2], 0.0, 0.0, 0.0];
        let mut wrenches = vec![gravity];
        for k in 0..6 {
            let r = if k < 3 {
                self.force_ball
            } else {
                self.torque_ball
            };
            if r > 0.0 {
                for s in [1.0, -1.0] {
                    let mut w = gravity;
                    w[k] += s * r;
                    wrenches.push(w);
                }
            }
        }
        let mut report = WrenchReport {
            resists: true,
            failed: Vec::new(),
            max_total_normal_force: 0.0,
        };
        for w in wrenches {
            match self.min_normal_force(contacts, com, &w)? {
                Some(total) => {
                    report.max_total_normal_force = report.max_total_normal_force.max(total)
                }
                None => {
                    report.resists = false;
                    report.failed.push(w);
                }
            }
        }
        Ok(report)
    }

    /// The least total normal force with which `contacts` resist the wrench `w = (f, τ)` about
    /// `com`, or `None` when no admissible contact forces do (up to the solver's accuracy).
    pub fn min_normal_force(
        &self,
        contacts: &[Contact],
        com: [f64; 3],
        w: &[f64; 6],
    ) -> Result<Option<f64>> {
        self.validate(contacts)?;
        let m = contacts.len();
        if m == 0 {
            return Ok(w.iter().all(|&v| v == 0.0).then_some(0.0));
        }
        // Variables: per contact (c_n, c_t1, c_t2) in its frame (n, t1, t2), then the residual
        // wrench e (6) and its bound t. Always feasible: G c + w = e, ‖e‖ ≤ t; minimising
        // t + ε Σ c_n gives t = 0 exactly when w can be resisted, with the least normal forces.
        let (nc, nv) = (3 * m, 3 * m + 7);
        let mut rows: Vec<Vec<f64>> = vec![vec![0.0; nv]; 6];
        let com = Vector3::from(com);
        for (i, c) in contacts.iter().enumerate() {
            let n = Vector3::from(c.normal).normalize();
            let helper = if n.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let t1 = n.cross(&helper).normalize();
            let t2 = n.cross(&t1);
            let r = Vector3::from(c.point) - com;
            for (k, d) in [n, t1, t2].iter().enumerate() {
                let tau = r.cross(d);
                for a in 0..3 {
                    rows[a][3 * i + k] = d[a];
                    rows[3 + a][3 * i + k] = tau[a];
                }
            }
        }
        for (a, row) in rows.iter_mut().enumerate() {
            row[nc + a] = -1.0;
        }
        // Zero cone: G c − e + w = 0, i.e. s = −w − (G c − e) = 0.
        let mut b: Vec<f64> = w.iter().map(|v| -v).collect();
        let mut cones: Vec<SupportedConeT<f64>> = vec![ZeroConeT(6)];
        // Normal-force bounds: s = f_max − c_n ≥ 0 and s = c_n ≥ 0 (a finger pushes; explicit, as
        // the friction cone below implies it only for μ > 0).
        for i in 0..m {
            for (sign, bound) in [(1.0, self.max_normal_force), (-1.0, 0.0)] {
                let mut r = vec![0.0; nv];
                r[3 * i] = sign;
                rows.push(r);
                b.push(bound);
            }
        }
        cones.push(NonnegativeConeT(2 * m));
        // Friction cones: s = (μ c_n, c_t1, c_t2) ∈ SOC(3), i.e. A = −diag(μ, 1, 1), b = 0.
        for i in 0..m {
            for (k, scale) in [self.friction, 1.0, 1.0].iter().enumerate() {
                let mut r = vec![0.0; nv];
                r[3 * i + k] = -scale;
                rows.push(r);
                b.push(0.0);
            }
            cones.push(SecondOrderConeT(3));
        }
        // Residual bound: s = (t, e) ∈ SOC(7).
        for k in 0..7 {
            let mut r = vec![0.0; nv];
            r[if k == 0 { nc + 6 } else { nc + k - 1 }] = -1.0;
            rows.push(r);
            b.push(0.0);
        }
        cones.push(SecondOrderConeT(7));
        let a = CscMatrix::from(rows.iter().map(|r| r.iter()));
        let p = CscMatrix::<f64>::zeros((nv, nv));
        let mut q = vec![0.0; nv];
        for i in 0..m {
            q[3 * i] = FORCE_WEIGHT;
        }
        q[nc + 6] = 1.0;
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .build()
            .expect("valid clarabel settings");
        let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
            .map_err(|e| bad("contacts", format!("clarabel rejected the problem: {e:?}")))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = &solver.solution.x;
                let scale = 1.0 + w.iter().map(|v| v * v).sum::<f64>().sqrt();
                let resisted = x[nc + 6] <= RESIDUAL_TOLERANCE * scale;
                Ok(resisted.then(|| (0..m).map(|i| x[3 * i]).sum()))
            }
            s => Err(bad(
                "contacts",
                format!("clarabel ended with status {s:?}; the contact set is ill-conditioned"),
            )),
        }
    }
}

/// Weight of the total normal force beside the residual bound in the objective: small, so the
/// residual decides, and positive, so the least forces are chosen among the exact solutions.
const FORCE_WEIGHT: f64 = 1e-6;
/// A residual wrench up to this times `1 + ‖w‖` counts as resisted (the solver's accuracy).
const RESIDUAL_TOLERANCE: f64 = 1e-6;

#[cfg(test)]
mod tests {
    use super::*;

    const G: [f64; 3] = [0.0, 0.0, -9.81];

    fn check(mu: f64, fmax: f64, rf: f64, rt: f64) -> WrenchCheck {
        WrenchCheck {
            friction: mu,
            max_normal_force: fmax,
            force_ball: rf,
            torque_ball: rt,
        }
    }

    /// Two fingers pinching a 6 cm cube at the centres of its ±x faces.
    fn pinch() -> Vec<Contact> {
        vec![
            Contact {
                point: [-0.03, 0.0, 0.0],
                normal: [1.0, 0.0, 0.0],
            },
            Contact {
                point: [0.03, 0.0, 0.0],
                normal: [-1.0, 0.0, 0.0],
            },
        ]
    }

    /// Four fingers, two on each ±x face, 2 cm above and below the centre.
    fn four() -> Vec<Contact> {
        let mut v = Vec::new();
        for (x, n) in [(-0.03, 1.0), (0.03, -1.0)] {
            for z in [-0.02, 0.02] {
                v.push(Contact {
                    point: [x, 0.0, z],
                    normal: [n, 0.0, 0.0],
                });
            }
        }
        v
    }

    #[test]
    fn a_pinch_holds_its_weight_with_the_force_friction_requires() {
        // 0.2 kg: each finger carries 0.981 N tangentially, so needs c_n ≥ 0.981 / μ.
        let r = check(0.5, 10.0, 0.0, 0.0)
            .check(&pinch(), 0.2, [0.0; 3], G)
            .unwrap();
        assert!(r.resists, "{r:?}");
        assert!(
            (r.max_total_normal_force - 2.0 * 0.981 / 0.5).abs() < 1e-4,
            "{r:?}"
        );
        // Too weak fingers, or no friction, drop it.
        assert!(
            !check(0.5, 1.9, 0.0, 0.0)
                .check(&pinch(), 0.2, [0.0; 3], G)
                .unwrap()
                .resists
        );
        assert!(
            !check(0.0, 10.0, 0.0, 0.0)
                .check(&pinch(), 0.2, [0.0; 3], G)
                .unwrap()
                .resists
        );
    }

    #[test]
    fn point_contacts_on_one_axis_cannot_resist_a_torque_about_it_and_four_can() {
        let c = check(0.5, 10.0, 0.5, 0.02);
        let r = c.check(&pinch(), 0.2, [0.0; 3], G).unwrap();
        assert!(!r.resists);
        // Exactly the two torques about the pinch axis (x) fail.
        assert_eq!(r.failed.len(), 2, "{r:?}");
        assert!(r
            .failed
            .iter()
            .all(|w| w[3].abs() > 0.0 && w[4] == 0.0 && w[5] == 0.0));
        let r = c.check(&four(), 0.2, [0.0; 3], G).unwrap();
        assert!(r.resists, "{r:?}");
    }

    #[test]
    fn contacts_on_one_side_hold_a_push_into_them_but_not_a_pull_or_the_weight() {
        let mut c = four();
        for k in &mut c {
            k.point[0] = -0.03;
            k.normal = [1.0, 0.0, 0.0];
        }
        let chk = check(1.0, 10.0, 0.0, 0.0);
        let w = |fx: f64| [fx, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(
            chk.min_normal_force(&c, [0.0; 3], &w(0.0))
                .unwrap()
                .unwrap()
                < 1e-6
        );
        // An external −x force presses the object into the fingers: 1 N of pushing balances it.
        let push = chk
            .min_normal_force(&c, [0.0; 3], &w(-1.0))
            .unwrap()
            .unwrap();
        assert!((push - 1.0).abs() < 1e-6, "{push}");
        // A pull away from the fingers (+x) and the weight need a pull: not resisted.
        assert_eq!(chk.min_normal_force(&c, [0.0; 3], &w(1.0)).unwrap(), None);
        assert!(!chk.check(&c, 0.2, [0.0; 3], G).unwrap().resists);
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_field() {
        let mut c = pinch();
        c[1].normal = [0.0; 3];
        let e = check(0.5, 10.0, 0.0, 0.0)
            .check(&c, 0.2, [0.0; 3], G)
            .unwrap_err()
            .to_string();
        assert!(e.contains("contacts[1]"), "{e}");
        c[1].normal = [f64::NAN, 0.0, 1.0];
        assert!(check(0.5, 10.0, 0.0, 0.0)
            .check(&c, 0.2, [0.0; 3], G)
            .is_err());
        let e = check(-0.1, 10.0, 0.0, 0.0)
            .check(&pinch(), 0.2, [0.0; 3], G)
            .unwrap_err()
            .to_string();
        assert!(e.contains("friction"), "{e}");
        let e = check(0.5, 10.0, 0.0, 0.0)
            .check(&pinch(), f64::NAN, [0.0; 3], G)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mass"), "{e}");
    }
}
