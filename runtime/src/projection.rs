//! Euclidean projection onto box ∩ pair halfspaces ∩ ball: the safety layer's coupled
//! constraints (Cartesian speed ball on the root translation, linear couplings between
//! neighbouring finger joints).
//!
//! Solves `min ‖x - v‖²` s.t. `lo ≤ x ≤ hi`, `a_i x_i + a_j x_j ≤ b` for each halfspace, and
//! `‖x[axes] - c‖ ≤ r`, with fixed-size arrays only:
//! - halfspaces that share no variable: closed form per 2D box ∩ halfplane;
//! - otherwise: projected Newton on the dual of the halfspaces (box kept in the inner problem);
//! - ball ∩ box: closed form up to a bisection on its multiplier;
//! - both: Dykstra's alternating projections between the linear part and the ball part, at most
//!   `max_iters` sweeps. When they share no variable (the safety layer's case) one sweep is
//!   exact.
//!
//! Checked against clarabel (`tests/projection_vs_clarabel.rs`): on 10,000 safety-shaped
//! problems the largest coordinate error is below 1e-3 (p99.9 below 2e-5, f32 rounding); when
//! the ball shares variables with halfspaces, 64 sweeps leave a small tail (p95 below 1e-3).
//! The output is clamped into `[lo, hi]` last, so the box holds exactly whatever the sweeps did.

use crate::softmath::sqrt_f32;
use crate::MAX_COUPLINGS;

/// `a_i · x[i] + a_j · x[j] ≤ b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairHalfspace {
    /// First index.
    pub i: usize,
    /// Second index.
    pub j: usize,
    /// Coefficient of `x[i]`.
    pub a_i: f32,
    /// Coefficient of `x[j]`.
    pub a_j: f32,
    /// Right-hand side.
    pub b: f32,
}

/// `‖(x[axes[0]], x[axes[1]], x[axes[2]]) - center‖ ≤ radius`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    /// The three indices.
    pub axes: [usize; 3],
    /// Centre.
    pub center: [f32; 3],
    /// Radius (≥ 0).
    pub radius: f32,
}

/// A projection problem over `N` variables.
#[derive(Clone, Copy, Debug)]
pub struct ProjectionProblem<'a, const N: usize> {
    /// Lower bounds.
    pub lo: &'a [f32; N],
    /// Upper bounds (`lo ≤ hi`).
    pub hi: &'a [f32; N],
    /// Halfspaces (at most [`MAX_COUPLINGS`] are used).
    pub halfspaces: &'a [PairHalfspace],
    /// Optional ball.
    pub ball: Option<Ball>,
}

/// Outcome of [`project`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionReport {
    /// Dykstra sweeps run (0: the box projection was already feasible).
    pub iterations: u32,
    /// Largest constraint violation of the returned point (halfspaces and ball; the box is
    /// always satisfied exactly).
    pub max_violation: f32,
}

fn halfspace_violation(h: &PairHalfspace, x: &[f32]) -> f32 {
    h.a_i * x[h.i] + h.a_j * x[h.j] - h.b
}

fn ball_violation(b: &Ball, x: &[f32]) -> f32 {
    let d = [
        x[b.axes[0]] - b.center[0],
        x[b.axes[1]] - b.center[1],
        x[b.axes[2]] - b.center[2],
    ];
    sqrt_f32(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) - b.radius
}

fn violation<const N: usize>(p: &ProjectionProblem<'_, N>, x: &[f32; N]) -> f32 {
    let mut v = 0f32;
    for h in p.halfspaces.iter().take(MAX_COUPLINGS) {
        v = v.max(halfspace_violation(h, x));
    }
    if let Some(b) = &p.ball {
        v = v.max(ball_violation(b, x));
    }
    v
}

/// Projection of `v` onto `{lo ≤ x ≤ hi} ∩ {a_r·x ≤ b_r}` by projected Newton on the dual.
///
/// The dual of the halfspace constraints is `max_{λ ≥ 0} q(λ)` with
/// `q(λ) = min_{lo ≤ x ≤ hi} ½‖x - v‖² + λᵀ(Gx - b)`, attained at `x(λ) = clamp(v - Gᵀλ)`;
/// `q` is concave and piecewise quadratic with gradient `G x(λ) - b` and negative Hessian
/// `G_F G_Fᵀ` (F: coordinates strictly inside the box). Each step solves the Newton system on
/// the non-binding multipliers (≤ 16 × 16 Cholesky) and backtracks along the projection arc
/// (Armijo; Bertsekas 1982), which identifies the active set in a few steps. Computes in f64.
fn project_box_halfspaces<const N: usize>(
    v: &[f32; N],
    lo: &[f32; N],
    hi: &[f32; N],
    hs: &[PairHalfspace],
    max_steps: u32,
) -> [f32; N] {
    let m = hs.len().min(MAX_COUPLINGS);
    let hs = &hs[..m];
    // x(λ), with a mask of the free coordinates, and q(λ).
    let primal = |lam: &[f64; MAX_COUPLINGS], x: &mut [f64; N], free: &mut [bool; N]| -> f64 {
        let mut u = [0f64; N];
        for k in 0..N {
            u[k] = v[k] as f64;
        }
        for (h, &l) in hs.iter().zip(lam.iter()) {
            u[h.i] -= l * h.a_i as f64;
            u[h.j] -= l * h.a_j as f64;
        }
        let mut q = 0.0;
        for k in 0..N {
            let (l, h) = (lo[k] as f64, hi[k] as f64);
            x[k] = u[k].clamp(l, h);
            free[k] = u[k] > l && u[k] < h;
            let d = x[k] - v[k] as f64;
            q += 0.5 * d * d;
        }
        for (h, &l) in hs.iter().zip(lam.iter()) {
            q += l * (h.a_i as f64 * x[h.i] + h.a_j as f64 * x[h.j] - h.b as f64);
        }
        q
    };
    let mut lam = [0f64; MAX_COUPLINGS];
    let mut x = [0f64; N];
    let mut free = [false; N];
    let mut q = primal(&lam, &mut x, &mut free);
    for _ in 0..max_steps {
        let mut g = [0f64; MAX_COUPLINGS];
        let mut kkt = 0f64;
        for (r, h) in hs.iter().enumerate() {
            g[r] = h.a_i as f64 * x[h.i] + h.a_j as f64 * x[h.j] - h.b as f64;
            kkt = kkt.max(if lam[r] > 0.0 {
                g[r].abs()
            } else {
                g[r].max(0.0)
            });
        }
        if kkt <= 1e-9 {
            break;
        }
        // Binding multipliers (at 0 with the gradient pointing outwards) stay fixed.
        let mut idx = [0usize; MAX_COUPLINGS];
        let mut nb = 0;
        for r in 0..m {
            if !(lam[r] <= 0.0 && g[r] < 0.0) {
                idx[nb] = r;
                nb += 1;
            }
        }
        let coef = |h: &PairHalfspace, k: usize| -> f64 {
            if h.i == k {
                h.a_i as f64
            } else if h.j == k {
                h.a_j as f64
            } else {
                0.0
            }
        };
        let mut l = [[0f64; MAX_COUPLINGS]; MAX_COUPLINGS];
        for a in 0..nb {
            for b in 0..=a {
                let (ha, hb) = (&hs[idx[a]], &hs[idx[b]]);
                let mut s = 0.0;
                for k in [ha.i, ha.j] {
                    if free[k] {
                        s += coef(ha, k) * coef(hb, k);
                    }
                }
                if a == b {
                    s += 1e-9;
                }
                for c in 0..b {
                    s -= l[a][c] * l[b][c];
                }
                l[a][b] = if a == b {
                    crate::softmath::sqrt_f64(s.max(1e-18))
                } else {
                    s / l[b][b]
                };
            }
        }
        let mut d = [0f64; MAX_COUPLINGS];
        let mut y = [0f64; MAX_COUPLINGS];
        for a in 0..nb {
            let mut s = g[idx[a]];
            for c in 0..a {
                s -= l[a][c] * y[c];
            }
            y[a] = s / l[a][a];
        }
        for a in (0..nb).rev() {
            let mut s = y[a];
            for c in a + 1..nb {
                s -= l[c][a] * d[idx[c]];
            }
            d[idx[a]] = s / l[a][a];
        }
        // Armijo backtracking along the projection arc λ(α) = max(0, λ + α d); if the Newton
        // direction makes no progress (near-singular system), fall back to the gradient.
        let mut accepted = false;
        for dir in [d, g] {
            let mut alpha = 1.0;
            for _ in 0..60 {
                let mut trial = [0f64; MAX_COUPLINGS];
                let mut gain = 0.0;
                for r in 0..m {
                    trial[r] = (lam[r] + alpha * dir[r]).max(0.0);
                    gain += g[r] * (trial[r] - lam[r]);
                }
                if gain <= 0.0 {
                    break;
                }
                let mut xt = [0f64; N];
                let mut ft = [false; N];
                let qt = primal(&trial, &mut xt, &mut ft);
                if qt >= q + 1e-4 * gain {
                    lam = trial;
                    x = xt;
                    free = ft;
                    q = qt;
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            if accepted {
                break;
            }
        }
        if !accepted {
            break;
        }
    }
    let mut out = [0f32; N];
    for k in 0..N {
        out[k] = (x[k] as f32).clamp(lo[k], hi[k]);
    }
    out
}

/// Project `y` onto `{lo ≤ x ≤ hi} ∩ {a·x ≤ b}` in 2D, exactly: the box clamp if it is feasible,
/// otherwise the point of the boundary segment `a·x = b` inside the box nearest to `y` (the
/// halfspace is then active at the optimum).
fn project_box_halfplane(y: [f32; 2], lo: [f32; 2], hi: [f32; 2], a: [f32; 2], b: f32) -> [f32; 2] {
    let z = [y[0].clamp(lo[0], hi[0]), y[1].clamp(lo[1], hi[1])];
    if a[0] * z[0] + a[1] * z[1] <= b {
        return z;
    }
    let n2 = a[0] * a[0] + a[1] * a[1];
    if n2 <= 0.0 {
        return z;
    }
    // Line point nearest the origin and unit direction along the line.
    let p0 = [a[0] * b / n2, a[1] * b / n2];
    let inv = 1.0 / crate::softmath::sqrt_f32(n2);
    let d = [-a[1] * inv, a[0] * inv];
    let (mut s_lo, mut s_hi) = (f32::NEG_INFINITY, f32::INFINITY);
    for k in 0..2 {
        if d[k] == 0.0 {
            if p0[k] < lo[k] || p0[k] > hi[k] {
                s_lo = f32::INFINITY;
            }
        } else {
            let (t0, t1) = ((lo[k] - p0[k]) / d[k], (hi[k] - p0[k]) / d[k]);
            s_lo = s_lo.max(t0.min(t1));
            s_hi = s_hi.min(t0.max(t1));
        }
    }
    if s_lo > s_hi {
        // Empty intersection: the box corner that violates the halfspace least.
        return [
            if a[0] > 0.0 { lo[0] } else { hi[0] },
            if a[1] > 0.0 { lo[1] } else { hi[1] },
        ];
    }
    let s = (d[0] * (y[0] - p0[0]) + d[1] * (y[1] - p0[1])).clamp(s_lo, s_hi);
    [
        (p0[0] + s * d[0]).clamp(lo[0], hi[0]),
        (p0[1] + s * d[1]).clamp(lo[1], hi[1]),
    ]
}

/// Project `y` onto `{lo ≤ x ≤ hi} ∩ {‖x - c‖ ≤ r}` in 3D. The solution is
/// `x(t) = clamp((1 - t) y + t c)` for the smallest `t ∈ [0, 1]` with `‖x(t) - c‖ ≤ r`
/// (KKT of the separable Lagrangian); `t` is found by bisection to f32 precision.
fn project_box_ball(y: [f32; 3], lo: [f32; 3], hi: [f32; 3], c: [f32; 3], r: f32) -> [f32; 3] {
    let at = |t: f32| {
        let mut x = [0f32; 3];
        for k in 0..3 {
            x[k] = ((1.0 - t) * y[k] + t * c[k]).clamp(lo[k], hi[k]);
        }
        x
    };
    let dist2 = |x: &[f32; 3]| {
        let d = [x[0] - c[0], x[1] - c[1], x[2] - c[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    };
    let r2 = r * r;
    let x0 = at(0.0);
    if dist2(&x0) <= r2 {
        return x0;
    }
    let (mut t_lo, mut t_hi) = (0f32, 1f32);
    let mut i = 0;
    while i < 32 {
        let t = 0.5 * (t_lo + t_hi);
        if dist2(&at(t)) > r2 {
            t_lo = t;
        } else {
            t_hi = t;
        }
        i += 1;
    }
    at(t_hi)
}

/// Project `x` (in place) onto the problem's feasible set.
///
/// The linear part (box ∩ halfspaces) is solved exactly by a dual active-set method, the ball
/// part (box ∩ ball on its three variables) exactly by bisection on its multiplier; Dykstra's
/// alternating projections between the two (with correction terms, so the limit is the
/// projection onto the intersection, not just a point in it) run for at most `max_iters` sweeps
/// and stop early when a sweep moves no coordinate by more than `tol`. When the ball shares no
/// variable with a halfspace one sweep is exact. The result is always clamped into `[lo, hi]`.
pub fn project<const N: usize>(
    p: &ProjectionProblem<'_, N>,
    x: &mut [f32; N],
    max_iters: u32,
    tol: f32,
) -> ProjectionReport {
    let n_h = p.halfspaces.len().min(MAX_COUPLINGS);
    let hs = &p.halfspaces[..n_h];
    let v = *x;
    for k in 0..N {
        x[k] = x[k].clamp(p.lo[k], p.hi[k]);
    }
    if violation(p, x) <= 0.0 {
        return ProjectionReport {
            iterations: 0,
            max_violation: 0.0,
        };
    }
    let steps = 4 * (N + n_h) as u32 + 8;
    // Halfspaces that share no variable (the usual finger couplings) are independent 2D
    // problems with a closed-form solution.
    let mut uses = [0u8; N];
    for h in hs {
        uses[h.i] = uses[h.i].saturating_add(1);
        uses[h.j] = uses[h.j].saturating_add(1);
    }
    let separable = hs.iter().all(|h| uses[h.i] == 1 && uses[h.j] == 1);
    let linear = |y: &[f32; N], lo: &[f32; N], hi: &[f32; N]| -> [f32; N] {
        if separable {
            let mut z = *y;
            for h in hs {
                let (i, j) = (h.i, h.j);
                let r = project_box_halfplane(
                    [y[i], y[j]],
                    [lo[i], lo[j]],
                    [hi[i], hi[j]],
                    [h.a_i, h.a_j],
                    h.b,
                );
                z[i] = r[0];
                z[j] = r[1];
            }
            z
        } else {
            project_box_halfspaces(y, lo, hi, hs, steps)
        }
    };
    let Some(b) = p.ball else {
        *x = linear(&v, p.lo, p.hi);
        for k in 0..N {
            x[k] = x[k].clamp(p.lo[k], p.hi[k]);
        }
        return ProjectionReport {
            iterations: 1,
            max_violation: violation(p, x).max(0.0),
        };
    };
    let a = b.axes;
    // The linear set leaves the ball's variables unbounded (the ball set carries their box), so
    // when the ball shares no variable with a halfspace the two sets act on disjoint variables
    // and one sweep is exact.
    let (mut lin_lo, mut lin_hi) = (*p.lo, *p.hi);
    for &k in &a {
        lin_lo[k] = f32::NEG_INFINITY;
        lin_hi[k] = f32::INFINITY;
    }
    let disjoint = !hs.iter().any(|h| a.contains(&h.i) || a.contains(&h.j));
    *x = v;
    let mut p_lin = [0f32; N];
    let mut p_ball = [0f32; 3];
    let mut iterations = 0;
    while iterations < max_iters {
        iterations += 1;
        let mut y = [0f32; N];
        for k in 0..N {
            y[k] = x[k] + p_lin[k];
        }
        let z = linear(&y, &lin_lo, &lin_hi);
        let mut moved = 0f32;
        for k in 0..N {
            p_lin[k] = y[k] - z[k];
            moved = moved.max((z[k] - x[k]).abs());
            x[k] = z[k];
        }
        let yb = [
            x[a[0]] + p_ball[0],
            x[a[1]] + p_ball[1],
            x[a[2]] + p_ball[2],
        ];
        let zb = project_box_ball(
            yb,
            [p.lo[a[0]], p.lo[a[1]], p.lo[a[2]]],
            [p.hi[a[0]], p.hi[a[1]], p.hi[a[2]]],
            b.center,
            b.radius,
        );
        for k in 0..3 {
            p_ball[k] = yb[k] - zb[k];
            moved = moved.max((zb[k] - x[a[k]]).abs());
            x[a[k]] = zb[k];
        }
        if (moved <= tol && iterations > 1) || disjoint {
            break;
        }
    }
    for k in 0..N {
        x[k] = x[k].clamp(p.lo[k], p.hi[k]);
    }
    ProjectionReport {
        iterations,
        max_violation: violation(p, x).max(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hs(i: usize, j: usize, a_i: f32, a_j: f32, b: f32) -> PairHalfspace {
        PairHalfspace { i, j, a_i, a_j, b }
    }

    #[test]
    fn active_set_solves_small_cases_exactly() {
        let lo = [-1f32; 3];
        let hi = [1f32; 3];
        // One halfspace: projection onto x0 + x1 ≤ 0.
        let x = project_box_halfspaces(&[0.5, 0.5, 2.0], &lo, &hi, &[hs(0, 1, 1.0, 1.0, 0.0)], 40);
        assert!(
            x[0].abs() < 1e-6 && x[1].abs() < 1e-6 && x[2] == 1.0,
            "{x:?}"
        );
        // Halfspace and box both active: x0 - x1 ≤ 0 with v = (3, -3): optimum (0, 0)?
        // On the line x0 = x1 the nearest point to (3, -3) is (0, 0), inside the box.
        let x =
            project_box_halfspaces(&[3.0, -3.0, 0.0], &lo, &hi, &[hs(0, 1, 1.0, -1.0, 0.0)], 40);
        assert!(x[0].abs() < 1e-6 && x[1].abs() < 1e-6, "{x:?}");
        // Chain x0 ≤ x1 ≤ x2 from v = (1, 0, -1): all equal to the mean 0.
        let h = [hs(0, 1, 1.0, -1.0, 0.0), hs(1, 2, 1.0, -1.0, 0.0)];
        let x = project_box_halfspaces(&[1.0, 0.0, -1.0], &lo, &hi, &h, 40);
        assert!(x.iter().all(|v| v.abs() < 1e-6), "{x:?}");
        // Box forces a variable: x0 + x1 ≤ -1.5 from v = (0, 0) → (-0.75, -0.75).
        let x = project_box_halfspaces(&[0.0, 0.0, 0.0], &lo, &hi, &[hs(0, 1, 1.0, 1.0, -1.5)], 40);
        assert!(
            (x[0] + 0.75).abs() < 1e-6 && (x[1] + 0.75).abs() < 1e-6,
            "{x:?}"
        );
        // ... and with x1 ≥ -0.5: x1 = -0.5 and x0 = -1.
        let lo2 = [-1.0, -0.5, -1.0];
        let x =
            project_box_halfspaces(&[0.0, 0.0, 0.0], &lo2, &hi, &[hs(0, 1, 1.0, 1.0, -1.5)], 40);
        assert!(
            (x[0] + 1.0).abs() < 1e-6 && (x[1] + 0.5).abs() < 1e-6,
            "{x:?}"
        );
    }

    #[test]
    fn box_ball_projection_is_on_the_sphere() {
        let x = project_box_ball([2.0, 0.0, 0.0], [-5.0; 3], [5.0; 3], [0.0; 3], 1.0);
        assert!(
            (x[0] - 1.0).abs() < 1e-6 && x[1] == 0.0 && x[2] == 0.0,
            "{x:?}"
        );
    }
}
