//! Softmax over a row, forward and backward.

use super::exp::fast_exp;

/// Replaces `v` by `softmax(v)ᵢ = e^(vᵢ − max v) / Σⱼ e^(vⱼ − max v)`, summing in index order.
pub fn softmax_in_place(v: &mut [f32]) {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0f32;
    for x in v.iter_mut() {
        *x = fast_exp(*x - max);
        sum += *x;
    }
    let inv = 1.0 / sum;
    v.iter_mut().for_each(|x| *x *= inv);
}

/// Turns `g = ∂L/∂p` for `p = softmax(s)` into `∂L/∂s = p ⊙ (g − Σⱼ pⱼ gⱼ)`, in place.
pub fn softmax_backward_in_place(g: &mut [f32], p: &[f32]) {
    let dot: f32 = g.iter().zip(p).map(|(a, b)| a * b).sum();
    for (g, p) in g.iter_mut().zip(p) {
        *g = p * (*g - dot);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_sums_to_one_and_matches_f64() {
        let s = [1.0f32, -2.0, 0.5, 30.0, 29.0];
        let mut p = s;
        softmax_in_place(&mut p);
        let z: f64 = s.iter().map(|v| (*v as f64 - 30.0).exp()).sum();
        for (pi, si) in p.iter().zip(s) {
            let want = (si as f64 - 30.0).exp() / z;
            assert!((*pi as f64 - want).abs() < 1e-6, "{pi} vs {want}");
        }
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn softmax_backward_matches_finite_differences() {
        let s = [0.3f32, -0.7, 1.1, 0.0];
        let g = [0.5f32, -1.0, 0.25, 2.0];
        let loss = |s: &[f32; 4]| {
            let mut p = *s;
            softmax_in_place(&mut p);
            p.iter()
                .zip(g)
                .map(|(a, b)| *a as f64 * b as f64)
                .sum::<f64>()
        };
        let mut p = s;
        softmax_in_place(&mut p);
        let mut ds = g;
        softmax_backward_in_place(&mut ds, &p);
        for i in 0..4 {
            let (mut up, mut down) = (s, s);
            up[i] += 1e-3;
            down[i] -= 1e-3;
            let num = (loss(&up) - loss(&down)) / 2e-3;
            assert!(
                (num - ds[i] as f64).abs() < 1e-3,
                "s[{i}]: {num} vs {}",
                ds[i]
            );
        }
    }
}
