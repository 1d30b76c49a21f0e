//! The fixed-iteration projection (box ∩ pair halfspaces ∩ ball) agrees with an interior-point
//! solve by clarabel on 10,000 random feasible problems shaped like the safety layer's (ball on
//! the root translation, couplings between neighbouring finger joints), stays close on problems
//! where the ball and halfspaces share variables, and its output is always inside the box.
#![allow(clippy::needless_range_loop)] // index-parallel numeric loops
mod common;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT,
    SolverStatus,
};
use common::Rng;
use unidex_runtime::{project, Ball, PairHalfspace, ProjectionProblem};

const N: usize = 24;
/// The controller default (`ControllerConfig::projection_iterations`).
const SWEEPS: u32 = 64;
/// Share of problems (in tenths) that include the ball.
const BALL_TENTHS: usize = 7;

struct Problem {
    lo: [f32; N],
    hi: [f32; N],
    hs: Vec<PairHalfspace>,
    ball: Option<Ball>,
    v: [f32; N],
}

/// `shared`: the ball may use variables the halfspaces use (otherwise it sits on 0, 1, 2 and the
/// halfspaces on 3..24, as in the safety layer).
fn random_problem(rng: &mut Rng, shared: bool) -> Problem {
    let c0: Vec<f32> = (0..N).map(|_| rng.range(-1.0, 1.0)).collect();
    let mut lo = [0f32; N];
    let mut hi = [0f32; N];
    for k in 0..N {
        lo[k] = c0[k] - rng.range(0.02, 1.0);
        hi[k] = c0[k] + rng.range(0.02, 1.0);
    }
    let mut hs = Vec::new();
    for _ in 0..rng.below(17) {
        // Couplings link neighbouring joints (as finger couplings do); they may form chains.
        let first = if shared { 0 } else { 3 };
        let i = first + rng.below(N - 1 - first);
        let j = i + 1;
        let (mut a_i, mut a_j) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        let norm = (a_i * a_i + a_j * a_j).sqrt().max(1e-3);
        a_i /= norm;
        a_j /= norm;
        let b = a_i * c0[i] + a_j * c0[j] + rng.range(0.0, 0.3);
        hs.push(PairHalfspace { i, j, a_i, a_j, b });
    }
    let ball = if rng.below(10) < BALL_TENTHS {
        let axes = if shared {
            let a0 = rng.below(N);
            let a1 = (a0 + 1 + rng.below(N - 1)) % N;
            let mut a2 = rng.below(N);
            while a2 == a0 || a2 == a1 {
                a2 = rng.below(N);
            }
            [a0, a1, a2]
        } else {
            [0, 1, 2]
        };
        let [a0, a1, a2] = axes;
        let off = [
            rng.range(-0.1, 0.1),
            rng.range(-0.1, 0.1),
            rng.range(-0.1, 0.1),
        ];
        let r = (off[0] * off[0] + off[1] * off[1] + off[2] * off[2]).sqrt() + rng.range(0.01, 0.4);
        Some(Ball {
            axes,
            center: [c0[a0] + off[0], c0[a1] + off[1], c0[a2] + off[2]],
            radius: r,
        })
    } else {
        None
    };
    let mut v = [0f32; N];
    for k in 0..N {
        v[k] = c0[k] + rng.range(-1.5, 1.5);
    }
    Problem {
        lo,
        hi,
        hs,
        ball,
        v,
    }
}

/// min ½‖x‖² - v·x  s.t.  x ≤ hi, -x ≤ -lo, a·x ≤ b, (r, x[axes] - c) ∈ SOC.
fn clarabel_solve(p: &Problem) -> Vec<f64> {
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut b: Vec<f64> = Vec::new();
    for k in 0..N {
        let mut r = vec![0.0; N];
        r[k] = 1.0;
        rows.push(r);
        b.push(p.hi[k] as f64);
        let mut r = vec![0.0; N];
        r[k] = -1.0;
        rows.push(r);
        b.push(-(p.lo[k] as f64));
    }
    for h in &p.hs {
        let mut r = vec![0.0; N];
        r[h.i] += h.a_i as f64;
        r[h.j] += h.a_j as f64;
        rows.push(r);
        b.push(h.b as f64);
    }
    let n_lin = rows.len();
    let mut cones = vec![NonnegativeConeT(n_lin)];
    if let Some(ball) = &p.ball {
        rows.push(vec![0.0; N]);
        b.push(ball.radius as f64);
        for k in 0..3 {
            let mut r = vec![0.0; N];
            r[ball.axes[k]] = -1.0;
            rows.push(r);
            b.push(-(ball.center[k] as f64));
        }
        cones.push(SecondOrderConeT(4));
    }
    let a = CscMatrix::from(rows.iter().map(|r| r.iter()));
    let pm = CscMatrix::<f64>::identity(N);
    let q: Vec<f64> = p.v.iter().map(|&x| -(x as f64)).collect();
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .build()
        .unwrap();
    let mut solver = DefaultSolver::new(&pm, &q, &a, &b, &cones, settings).unwrap();
    solver.solve();
    assert!(
        matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ),
        "clarabel: {:?}",
        solver.solution.status
    );
    solver.solution.x.clone()
}

/// Solve `cases` random problems both ways; returns sorted errors and sweep counts.
fn compare(seed: u64, cases: usize, shared: bool) -> (Vec<f64>, Vec<u32>) {
    let mut rng = Rng(seed);
    let mut errors = Vec::with_capacity(cases);
    let mut iters = Vec::with_capacity(cases);
    for case in 0..cases {
        let p = random_problem(&mut rng, shared);
        let prob = ProjectionProblem {
            lo: &p.lo,
            hi: &p.hi,
            halfspaces: &p.hs,
            ball: p.ball,
        };
        let mut x = p.v;
        let report = project(&prob, &mut x, SWEEPS, 1e-6);
        for k in 0..N {
            assert!(
                x[k] >= p.lo[k] && x[k] <= p.hi[k],
                "case {case}: outside the box"
            );
        }
        let want = clarabel_solve(&p);
        let err = (0..N)
            .map(|k| (x[k] as f64 - want[k]).abs())
            .fold(0.0, f64::max);
        errors.push(err);
        iters.push(report.iterations);
    }
    errors.sort_by(f64::total_cmp);
    iters.sort();
    let q = |f: f64| errors[((errors.len() - 1) as f64 * f) as usize];
    println!(
        "shared={shared}: |x - x_clarabel|_inf median {:.2e}, p99 {:.2e}, p99.9 {:.2e}, max {:.2e}; \
         sweeps median {}, p99 {}, max {}",
        q(0.5),
        q(0.99),
        q(0.999),
        errors[errors.len() - 1],
        iters[iters.len() / 2],
        iters[iters.len() * 99 / 100],
        iters[iters.len() - 1]
    );
    (errors, iters)
}

#[test]
fn projection_matches_clarabel_on_10k_safety_shaped_problems() {
    let (errors, iters) = compare(0x005E_ED0F_DA7A, 10_000, false);
    let p999 = errors[errors.len() * 999 / 1000];
    let max = errors[errors.len() - 1];
    assert!(p999 < 2e-5 && max < 1e-3, "p99.9 {p999:.2e}, max {max:.2e}");
    // Disjoint ball and halfspaces: one sweep is exact.
    assert!(iters.iter().all(|&i| i <= 1));
}

#[test]
fn projection_stays_close_when_ball_and_halfspaces_share_variables() {
    // Dykstra between the exact linear part and the exact ball part converges linearly here;
    // 64 sweeps leave a small tail (documented in the module docs).
    let (errors, _) = compare(0x00C0_FFEE, 2_000, true);
    let median = errors[errors.len() / 2];
    let p95 = errors[errors.len() * 95 / 100];
    assert!(
        median < 1e-5 && p95 < 1e-3,
        "median {median:.2e}, p95 {p95:.2e}"
    );
}
