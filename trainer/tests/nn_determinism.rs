//! Pins down the determinism contract for the networks: forward + backward + Adam give bit-identical
//! weights across runs and between 1 thread (`Par::Seq`) and 2 threads (`Par::rayon(2)`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unidex_trainer::nn::{
    Adam, AttentionPool, Init, Layer, Mlp, MultiHeadAttention, Par, Parameters, PointNet, Tensor,
    TransformerBlock,
};

/// FNV-1a over the bits of every parameter value, in visiting order.
fn hash(p: &dyn Parameters) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    p.visit_params("", &mut |_, p| {
        for v in p.value.as_slice() {
            for b in v.to_bits().to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
            }
        }
    });
    h
}

fn random(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Tensor {
    Tensor::from_fn(rows, cols, |_, _| rng.random::<f32>() * 2.0 - 1.0)
}

/// Three MSE-regression steps of an MLP large enough that faer splits its matmuls across threads.
fn mlp_steps(par: Par) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut mlp = Mlp::new(
        96,
        &[256, 256, 128],
        12,
        Init::Orthogonal { gain: 0.01 },
        &mut rng,
    );
    let mut adam = Adam::new(3e-4);
    for _ in 0..3 {
        let x = random(512, 96, &mut rng);
        let target = random(512, 12, &mut rng);
        let y = mlp.forward(&x, par).clone();
        let n = y.as_slice().len() as f32;
        let dy = Tensor::from_fn(512, 12, |r, c| 2.0 * (y.get(r, c) - target.get(r, c)) / n);
        mlp.zero_grad();
        mlp.backward_params(&dy, par);
        adam.step(&mut mlp);
    }
    hash(&mlp)
}

/// Two steps of PointNet → self-attention over the point features → attention pooling.
fn set_steps(par: Par) -> u64 {
    struct Net(PointNet, MultiHeadAttention, AttentionPool);
    impl Parameters for Net {
        fn visit_params(&self, _: &str, f: &mut dyn FnMut(&str, &unidex_trainer::nn::Param)) {
            self.0.visit_params("pointnet", f);
            self.1.visit_params("attention", f);
            self.2.visit_params("pool", f);
        }
        fn visit_params_mut(
            &mut self,
            _: &str,
            f: &mut dyn FnMut(&str, &mut unidex_trainer::nn::Param),
        ) {
            self.0.visit_params_mut("pointnet", f);
            self.1.visit_params_mut("attention", f);
            self.2.visit_params_mut("pool", f);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (batch, tokens, points) = (16, 8, 32);
    let mut net = Net(
        PointNet::new(3, &[64, 128, 128], points, &mut rng),
        MultiHeadAttention::new(128, 4, tokens, &mut rng).unwrap(),
        AttentionPool::new(128, 4, tokens, &mut rng).unwrap(),
    );
    let mut adam = Adam::new(1e-3);
    for _ in 0..2 {
        // Each sample is `tokens` point clouds (e.g. one per finger link), encoded, mixed and pooled.
        let x = random(batch * tokens * points, 3, &mut rng);
        let f = net.0.forward(&x, par).clone();
        let a = net.1.forward(&f, par).clone();
        let y = net.2.forward(&a, par).clone();
        let dy = Tensor::from_fn(y.rows(), y.cols(), |r, c| {
            y.get(r, c) * 0.1 + if c == r % 7 { 1.0 } else { 0.0 }
        });
        net.zero_grad();
        let da = net.2.backward(&dy, par).clone();
        let df = net.1.backward(&da, par).clone();
        net.0.backward(&df, par);
        adam.step(&mut net);
    }
    hash(&net)
}

/// Two AdamW steps of a causal pre-norm transformer block (the denoiser's), with enough rows that
/// its LayerNorms, ELU and optimiser split their loops across threads (`nn::chunks`).
fn transformer_steps(par: Par) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let (batch, tokens, dim) = (64, 7, 64);
    let mut block = TransformerBlock::new(dim, 4, 256, tokens, &mut rng)
        .unwrap()
        .with_mask(|i, j| j <= i)
        .unwrap();
    let mut adam = Adam::new(1e-3);
    adam.weight_decay = 1e-2;
    for _ in 0..2 {
        let x = random(batch * tokens, dim, &mut rng);
        let y = block.forward(&x, par).clone();
        let dy = Tensor::from_fn(y.rows(), y.cols(), |r, c| {
            y.get(r, c) * 0.1 + (r % 3 == c % 5) as u8 as f32
        });
        block.zero_grad();
        block.backward(&dy, par);
        adam.step(&mut block);
    }
    hash(&block)
}

fn two_threads<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn mlp_training_is_bit_identical_across_runs_and_thread_counts() {
    let seq = mlp_steps(Par::Seq);
    assert_eq!(seq, mlp_steps(Par::Seq), "two sequential runs differ");
    let par = two_threads(|| mlp_steps(Par::rayon(2)));
    assert_eq!(seq, par, "1 thread and 2 threads give different weights");
}

#[test]
fn set_encoder_training_is_bit_identical_across_runs_and_thread_counts() {
    let seq = set_steps(Par::Seq);
    assert_eq!(seq, set_steps(Par::Seq), "two sequential runs differ");
    let par = two_threads(|| set_steps(Par::rayon(2)));
    assert_eq!(seq, par, "1 thread and 2 threads give different weights");
}

#[test]
fn transformer_training_is_bit_identical_across_runs_and_thread_counts() {
    let seq = transformer_steps(Par::Seq);
    assert_eq!(
        seq,
        transformer_steps(Par::Seq),
        "two sequential runs differ"
    );
    let par = two_threads(|| transformer_steps(Par::rayon(2)));
    assert_eq!(seq, par, "1 thread and 2 threads give different weights");
}

#[test]
fn different_seeds_give_different_weights() {
    // The hash is sensitive: one changed input changes it (so the equalities above mean something).
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut a = Mlp::new(4, &[8], 2, Init::Uniform, &mut rng);
    let h = hash(&a);
    a.layers[0].weight.value.as_mut_slice()[3] += 1e-7;
    assert_ne!(h, hash(&a));
}
