//! GeoClustering's K-Means at the paper's size: 270,000 task features of 64 dimensions (N_sample ≈ 270,000,
//! UniDexGrasp++ sec. 4.2) into N_clu = 20 clusters, k-means++ seeding plus Lloyd passes until no
//! assignment changes. The features are synthetic and seeded: 100 "objects" with means drawn from N(0, 1)
//! per dimension, each task its object's mean plus N(0, 0.5²) "pose" noise.
//!
//! `cargo bench -p unidex-trainer --bench kmeans`. Set `KMEANS_BENCH_DUMP=<file>` to also write the
//! features as raw little-endian f32 for the scikit-learn peer (`python3 trainer/benches/kmeans_sklearn.py
//! <file>`).

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use unidex_trainer::cluster::{kmeans, KMeansConfig};
use unidex_trainer::nn::normal;

const N: usize = 270_000;
const DIM: usize = 64;
const OBJECTS: usize = 100;

fn features() -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let means: Vec<f32> = (0..OBJECTS * DIM)
        .map(|_| normal(&mut rng) as f32)
        .collect();
    let mut z = Vec::with_capacity(N * DIM);
    for _ in 0..N {
        let o = rng.random_range(0..OBJECTS);
        for t in 0..DIM {
            z.push(means[o * DIM + t] + 0.5 * normal(&mut rng) as f32);
        }
    }
    z
}

fn bench(c: &mut Criterion) {
    let z = features();
    if let Ok(path) = std::env::var("KMEANS_BENCH_DUMP") {
        let bytes: Vec<u8> = z.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&path, bytes).expect("writing KMEANS_BENCH_DUMP");
    }
    let cfg = KMeansConfig::default(); // k = 20, max_iters = 300, seed 0
    let mut group = c.benchmark_group("kmeans_270k_x64_k20");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(20));
    for threads in [2, 1] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let r = pool.install(|| kmeans(&z, DIM, &cfg).unwrap());
        eprintln!(
            "{threads} thread(s): {} Lloyd passes, converged {}, inertia {:.6e}",
            r.iterations, r.converged, r.inertia
        );
        group.bench_function(format!("{threads}_threads"), |b| {
            b.iter(|| pool.install(|| kmeans(&z, DIM, &cfg).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
