//! Test helpers: central-difference gradient checks for any [`Layer`].
//!
//! The loss is `L = Σ y ⊙ R` for a fixed random `R` of the output's shape, summed in `f64`, so
//! `∂L/∂y = R`. Each input element and each parameter element `θ` is perturbed by `±EPS` and the numeric
//! derivative `(L(θ+ε) − L(θ−ε)) / 2ε` is compared with the analytic one from `backward`.
//!
//! Tolerance: `|numeric − analytic| ≤ ATOL + RTOL·|analytic|` with `EPS = 1e-3`, `ATOL = 2e-3`,
//! `RTOL = 1e-2`. The forward pass is `f32`, so the numeric derivative carries a rounding error of about
//! `1e-7·|L| / EPS ≈ 1e-4` for the O(1) losses of these tiny layers; the truncation error `EPS²·L'''/6` is
//! far smaller. A wrong backward (a missing term, a transposed product) is off by O(0.1–1).

use super::{Layer, Par, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const EPS: f32 = 1e-3;
const ATOL: f64 = 2e-3;
const RTOL: f64 = 1e-2;

pub(crate) fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Tensor {
    Tensor::from_fn(rows, cols, |_, _| rng.random::<f32>() * 2.0 - 1.0)
}

fn loss(y: &Tensor, r: &Tensor) -> f64 {
    y.as_slice()
        .iter()
        .zip(r.as_slice())
        .map(|(a, b)| *a as f64 * *b as f64)
        .sum()
}

fn close(num: f64, ana: f64) -> bool {
    (num - ana).abs() <= ATOL + RTOL * ana.abs()
}

/// Sets parameter scalar number `index` (in visiting order) to `f(old)`.
fn poke(layer: &mut dyn Layer, index: usize, f: impl Fn(f32) -> f32) {
    let mut offset = 0;
    layer.visit_params_mut("", &mut |_, p| {
        let n = p.value.as_slice().len();
        if (offset..offset + n).contains(&index) {
            let v = &mut p.value.as_mut_slice()[index - offset];
            *v = f(*v);
        }
        offset += n;
    });
}

/// Runs forward with a random `[rows, cols]` input and backward with a random `R`; returns `(x, R, dx)`.
fn analytic(
    layer: &mut dyn Layer,
    rows: usize,
    cols: usize,
    seed: u64,
) -> (Tensor, Tensor, Tensor) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = random(rows, cols, &mut rng);
    let y = layer.forward(&x, Par::Seq).clone();
    let r = random(y.rows(), y.cols(), &mut rng);
    layer.zero_grad();
    let dx = layer.backward(&r, Par::Seq).clone();
    (x, r, dx)
}

/// Checks `∂L/∂x` and every parameter's gradient against central differences (see the module docs).
pub(crate) fn check_layer(layer: &mut dyn Layer, rows: usize, cols: usize, seed: u64) {
    let (x, r, dx) = analytic(layer, rows, cols, seed);
    assert_eq!(dx.shape(), x.shape(), "input gradient has the wrong shape");
    let mut grads = Vec::new();
    layer.visit_params("", &mut |name, p| {
        for (i, g) in p.grad.as_slice().iter().enumerate() {
            grads.push((format!("{name}[{i}]"), *g as f64));
        }
    });
    let mut worst = 0.0f64;
    for i in 0..x.as_slice().len() {
        let mut xp = x.clone();
        xp.as_mut_slice()[i] += EPS;
        let lp = loss(layer.forward(&xp, Par::Seq), &r);
        xp.as_mut_slice()[i] -= 2.0 * EPS;
        let lm = loss(layer.forward(&xp, Par::Seq), &r);
        let num = (lp - lm) / (2.0 * EPS as f64);
        let ana = dx.as_slice()[i] as f64;
        worst = worst.max((num - ana).abs());
        assert!(
            close(num, ana),
            "input[{i}]: numeric {num:.6} vs analytic {ana:.6}"
        );
    }
    for (index, (name, ana)) in grads.iter().enumerate() {
        poke(layer, index, |v| v + EPS);
        let lp = loss(layer.forward(&x, Par::Seq), &r);
        poke(layer, index, |v| v - 2.0 * EPS);
        let lm = loss(layer.forward(&x, Par::Seq), &r);
        poke(layer, index, |v| v + EPS);
        let num = (lp - lm) / (2.0 * EPS as f64);
        worst = worst.max((num - ana).abs());
        assert!(
            close(num, *ana),
            "{name}: numeric {num:.6} vs analytic {ana:.6}"
        );
    }
    assert!(worst < ATOL, "worst absolute error {worst:e}");
}

/// Checks that after one backward pass every parameter scalar has a non-zero gradient, i.e. that no
/// parameter is disconnected from the output.
pub(crate) fn check_every_param_gets_gradient(
    layer: &mut dyn Layer,
    rows: usize,
    cols: usize,
    seed: u64,
) {
    analytic(layer, rows, cols, seed);
    let mut seen = 0;
    layer.visit_params("", &mut |name, p| {
        seen += 1;
        for (i, g) in p.grad.as_slice().iter().enumerate() {
            assert!(
                *g != 0.0 && g.is_finite(),
                "{name}[{i}] received gradient {g}"
            );
        }
    });
    assert!(seen > 0, "layer has no parameters");
}
