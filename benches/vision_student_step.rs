//! One training step of the vision student at the paper's backbone sizes (issue 14): PointNets
//! [64, 128, 256] (ELU) over 128 hand, 128 object and 256 scene points of 4 channels, a robot-state
//! MLP 191 → 256 → 256, two pre-norm Transformer blocks (4 heads, 512-wide ELU MLP) over the four
//! tokens, attention pooling, a head 256 → 128 → 64 and the policy MLP [64 + 191] → 256, 256, 128 →
//! 24, on Table 5's 500-sample DAgger minibatch: forward, the action loss of eq. 1, backward,
//! global-norm clipping (1.0) and Adam (lr 3e-4).
//! `cargo bench --bench vision_student_step`; the PyTorch peer:
//! `python3 benches/vision_student_step_torch.py`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use unidex_sim::observation::ACTION_DIM;
use unidex_trainer::nn::{Adam, Par, Parameters, Tensor};
use unidex_trainer::vision::{
    vision_distill_step, VisionActor, VisionBatch, VisionStudentConfig, POINT_CHANNELS, ROBOT_DIM,
};

const BATCH: usize = 500;

struct Step {
    student: VisionActor,
    adam: Adam,
    batch: VisionBatch,
    labels: Tensor,
}

impl Step {
    fn new() -> Self {
        let cfg = VisionStudentConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let student = VisionActor::new(&cfg, &mut rng).unwrap();
        let mut t = |rows: usize, cols: usize| {
            Tensor::from_fn(rows, cols, |_, _| rng.random::<f32>() * 2.0 - 1.0)
        };
        let p = cfg.points;
        let batch = VisionBatch {
            robot: t(BATCH, ROBOT_DIM),
            robot_points: t(BATCH * p.robot_points, POINT_CHANNELS),
            object_points: t(BATCH * p.object_points, POINT_CHANNELS),
            scene_points: t(BATCH * p.scene_points, POINT_CHANNELS),
        };
        let labels = t(BATCH, ACTION_DIM);
        Step {
            student,
            adam: Adam::new(3e-4),
            batch,
            labels,
        }
    }

    fn run(&mut self, par: Par) {
        let loss = vision_distill_step(
            &mut self.student,
            &mut self.adam,
            &self.batch,
            &self.labels,
            par,
        );
        std::hint::black_box(loss);
    }
}

fn bench(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut g = c.benchmark_group("vision_student_step");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .warm_up_time(Duration::from_secs(2));
    let mut step = Step::new();
    let mut params = 0usize;
    step.student
        .visit_params("", &mut |_, p| params += p.value.as_slice().len());
    eprintln!("{params} parameters");
    g.bench_function("paper_backbone_batch500_2threads", |b| {
        pool.install(|| b.iter(|| step.run(Par::rayon(2))))
    });
    let mut step = Step::new();
    g.bench_function("paper_backbone_batch500_1thread", |b| {
        b.iter(|| step.run(Par::Seq))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
