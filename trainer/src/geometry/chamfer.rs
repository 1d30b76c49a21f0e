//! Chamfer distance between point sets, the reconstruction loss of the point-cloud autoencoder
//! (UniDexGrasp++ eq. 5).

/// `CD(P, Q) = (1/|P|) Σ_{p∈P} min_{q∈Q} ‖p − q‖² + (1/|Q|) Σ_{q∈Q} min_{p∈P} ‖q − p‖²` (m²), for
/// flat `[x, y, z]` point lists. When `grad_q` is given it receives `∂CD/∂Q` (same layout as `q`);
/// `P` is the target and gets no gradient. Ties go to the lowest index; sums run in `f64` in point
/// order, so the result is deterministic.
///
/// # Panics
/// If either set is empty or not a whole number of points, or `grad_q` has the wrong length.
pub fn chamfer(p: &[f32], q: &[f32], grad_q: Option<&mut [f32]>) -> f32 {
    assert!(
        p.len().is_multiple_of(3) && q.len().is_multiple_of(3) && !p.is_empty() && !q.is_empty(),
        "chamfer: expected non-empty [x, y, z] point lists"
    );
    let (np, nq) = (p.len() / 3, q.len() / 3);
    let d2 = |a: &[f32], b: &[f32]| {
        let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
        dx * dx + dy * dy + dz * dz
    };
    let nearest = |x: &[f32], set: &[f32]| {
        let (mut best, mut at) = (f32::INFINITY, 0usize);
        for (j, s) in set.chunks_exact(3).enumerate() {
            let d = d2(x, s);
            if d < best {
                (best, at) = (d, j);
            }
        }
        (best, at)
    };
    let mut grad = grad_q;
    if let Some(g) = grad.as_deref_mut() {
        assert_eq!(g.len(), q.len(), "chamfer: gradient buffer length");
        g.fill(0.0);
    }
    let mut sum_p = 0.0f64;
    for a in p.chunks_exact(3) {
        let (d, j) = nearest(a, q);
        sum_p += d as f64;
        if let Some(g) = grad.as_deref_mut() {
            let s = 2.0 / np as f32;
            for k in 0..3 {
                g[3 * j + k] += s * (q[3 * j + k] - a[k]);
            }
        }
    }
    let mut sum_q = 0.0f64;
    for (j, b) in q.chunks_exact(3).enumerate() {
        let (d, i) = nearest(b, p);
        sum_q += d as f64;
        if let Some(g) = grad.as_deref_mut() {
            let s = 2.0 / nq as f32;
            for k in 0..3 {
                g[3 * j + k] += s * (b[k] - p[3 * i + k]);
            }
        }
    }
    (sum_p / np as f64 + sum_q / nq as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// P = {(0,0,0), (1,0,0)}, Q = {(0,0,1)}: P→Q minima 1 and 2 (mean 1.5), Q→P minimum 1: CD = 2.5.
    #[test]
    fn hand_computed_case() {
        let p = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let q = [0.0, 0.0, 1.0];
        let mut g = [0.0f32; 3];
        assert_eq!(chamfer(&p, &q, Some(&mut g)), 2.5);
        // ∂/∂q: from P→Q, (2/2)[(q − p1) + (q − p2)] = (−1, 0, 2); from Q→P, 2(q − p1) = (0, 0, 2).
        assert_eq!(g, [-1.0, 0.0, 4.0]);
        assert_eq!(chamfer(&p, &p, None), 0.0);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let p: Vec<f32> = (0..30)
            .map(|i| ((i * 37 % 17) as f32) * 0.1 - 0.8)
            .collect();
        let mut q: Vec<f32> = (0..24)
            .map(|i| ((i * 53 % 19) as f32) * 0.09 - 0.7)
            .collect();
        let mut g = vec![0.0; q.len()];
        chamfer(&p, &q, Some(&mut g));
        let h = 1e-3;
        for k in 0..q.len() {
            q[k] += h;
            let up = chamfer(&p, &q, None);
            q[k] -= 2.0 * h;
            let down = chamfer(&p, &q, None);
            q[k] += h;
            let fd = (up - down) / (2.0 * h);
            assert!((fd - g[k]).abs() < 2e-3, "q[{k}]: {} vs {fd}", g[k]);
        }
    }
}
