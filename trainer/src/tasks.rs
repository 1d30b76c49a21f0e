//! The task space of a run: which library objects train and evaluate, and their drop rotations
//! (UniDexGrasp++ sec. 3 and 5.1: train objects, unseen objects of seen categories, unseen categories).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use unidex_sim::objects::{
    default_cache_dir, Category, LibraryConfig, ObjectLibrary, ObjectSpec, Split,
};
use unidex_sim::task::{task_grid, Task, TaskObject};

use crate::{Result, TrainError};

/// Which objects and poses a run uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskSetConfig {
    /// Seed of the procedural object library (the same seed gives the same 3,360 objects).
    pub library_seed: u64,
    /// Instances generated per category (140 gives the 3,360-object library).
    pub instances_per_category: usize,
    /// Training categories by name (`box`, `mug`, …); empty means every seen category.
    pub categories: Vec<String>,
    /// At most this many training objects, taken evenly from the training split (0: all).
    pub max_objects: usize,
    /// Random drop rotations per training object; the training task set is objects × rotations.
    pub rotations: usize,
    /// Objects evaluated per split, taken evenly from the split (0: all).
    pub eval_objects: usize,
    /// Drop rotations per evaluated object (fresh ones, not the training rotations).
    pub eval_rotations: usize,
    /// Unseen categories to evaluate (a subset of the library's held-out categories); empty: all of them.
    pub eval_unseen_categories: Vec<String>,
    /// Seed of the drop rotations.
    pub rotation_seed: u64,
    /// Evaluate the `train` split on the training tasks themselves (same objects and drop
    /// rotations) instead of fresh rotations of the training objects. Default false.
    pub eval_train_tasks: bool,
    /// Evaluation episodes per task; each repeat gets its own hand start jitter. Default 1.
    pub eval_repeats: usize,
    /// Largest hand start jitter of an evaluation episode: `[shift (m), angle (degrees)]`
    /// ([`unidex_sim::Task::with_start_jitter`]); drawn from a stream of `rotation_seed`, so an
    /// evaluation is repeatable. Default `[0, 0]` (every episode starts at the nominal pose).
    pub eval_start_jitter: [f32; 2],
}

impl Default for TaskSetConfig {
    fn default() -> Self {
        TaskSetConfig {
            library_seed: 0,
            instances_per_category: 140,
            categories: Vec::new(),
            max_objects: 0,
            rotations: 20,
            eval_objects: 50,
            eval_rotations: 2,
            eval_unseen_categories: Vec::new(),
            rotation_seed: 1,
            eval_train_tasks: false,
            eval_repeats: 1,
            eval_start_jitter: [0.0, 0.0],
        }
    }
}

/// The jitter stream of the validation episodes of snapshot selection (the evaluation splits
/// use streams 0-2, one per split of [`EVAL_SPLITS`]).
pub const VALIDATION_STREAM: u64 = 16;

/// The evaluation splits of Table 1.
pub const EVAL_SPLITS: [Split; 3] = [
    Split::Train,
    Split::TestSeenCategory,
    Split::TestUnseenCategory,
];

/// A human name for a split, as in the paper's tables.
pub fn split_name(split: Split) -> &'static str {
    match split {
        Split::Train => "train",
        Split::TestSeenCategory => "unseen objects (seen categories)",
        Split::TestUnseenCategory => "unseen categories",
    }
}

/// Objects and tasks of one split.
#[derive(Clone)]
pub struct TaskSet {
    /// The objects (tasks index into this list).
    pub objects: Vec<TaskObject>,
    /// Object × rotation tasks.
    pub tasks: Vec<Task>,
    /// The geometry feature `z` of each task (`[tasks, 64]`, from the frozen point-cloud encoder), written
    /// into the observation's geometry slot at every reset; `None` leaves the slot at zero.
    pub features: Option<Vec<f32>>,
}

fn categories(names: &[String], source: &str, field: &str) -> Result<Vec<Category>> {
    names
        .iter()
        .map(|n| {
            Category::from_name(n).ok_or_else(|| TrainError::Config {
                source_name: source.into(),
                field: field.into(),
                message: format!("unknown category `{n}`"),
            })
        })
        .collect()
}

/// Every `len / k`-th element, so a cap keeps the spread of the list.
fn evenly<T: Clone>(items: Vec<T>, cap: usize) -> Vec<T> {
    if cap == 0 || items.len() <= cap {
        return items;
    }
    (0..cap)
        .map(|i| items[i * items.len() / cap].clone())
        .collect()
}

impl TaskSetConfig {
    /// Checks names and counts; errors name the field.
    pub fn validate(&self, source: &str) -> Result<()> {
        categories(&self.categories, source, "tasks.categories")?;
        categories(
            &self.eval_unseen_categories,
            source,
            "tasks.eval_unseen_categories",
        )?;
        let [shift, angle] = self.eval_start_jitter;
        if self.eval_repeats == 0
            || !(shift >= 0.0 && shift.is_finite() && (0.0..=180.0).contains(&angle))
        {
            return Err(TrainError::Config {
                source_name: source.into(),
                field: "tasks.eval_repeats".into(),
                message:
                    "expected eval_repeats >= 1 and eval_start_jitter = [m >= 0, 0..=180 degrees]"
                        .into(),
            });
        }
        if self.rotations == 0 || self.instances_per_category == 0 {
            return Err(TrainError::Config {
                source_name: source.into(),
                field: "tasks.rotations".into(),
                message: "rotations and instances_per_category must be positive".into(),
            });
        }
        Ok(())
    }

    /// The library's objects of `split` that this config uses, with the split's rotation count and
    /// rotation seed (no geometry is built).
    fn split_specs(&self, split: Split, source: &str) -> Result<(Vec<ObjectSpec>, usize, u64)> {
        let train_cats = categories(&self.categories, source, "tasks.categories")?;
        let unseen = categories(
            &self.eval_unseen_categories,
            source,
            "tasks.eval_unseen_categories",
        )?;
        let lib = ObjectLibrary::generate(&LibraryConfig {
            seed: self.library_seed,
            instances_per_category: self.instances_per_category,
            ..Default::default()
        })
        .map_err(unidex_sim::SimError::from)?;
        let specs: Vec<_> = lib
            .split(split)
            .filter(|s| {
                let c = s.category.expect("procedural library");
                match split {
                    Split::TestUnseenCategory => unseen.is_empty() || unseen.contains(&c),
                    _ => train_cats.is_empty() || train_cats.contains(&c),
                }
            })
            .cloned()
            .collect();
        let (cap, rotations, seed) = match split {
            Split::Train => (self.max_objects, self.rotations, self.rotation_seed),
            _ => (
                self.eval_objects,
                self.eval_rotations,
                self.rotation_seed ^ 0xE7A1,
            ),
        };
        let specs = evenly(specs, cap);
        if specs.is_empty() {
            return Err(TrainError::Config {
                source_name: source.into(),
                field: "tasks.categories".into(),
                message: format!("no objects in split `{}`", split_name(split)),
            });
        }
        Ok((specs, rotations, seed))
    }

    /// Builds the objects and tasks of `split` (geometry from the on-disk cache where it exists).
    pub fn build(&self, split: Split, source: &str) -> Result<TaskSet> {
        let (specs, rotations, seed) = self.split_specs(split, source)?;
        let cache = default_cache_dir();
        let objects = specs
            .iter()
            .map(|s| TaskObject::from_spec(s, Some(&cache)))
            .collect::<unidex_sim::Result<Vec<_>>>()?;
        let tasks = task_grid(objects.len(), rotations, seed);
        Ok(TaskSet {
            objects,
            tasks,
            features: None,
        })
    }

    /// The category name of each task of [`TaskSetConfig::build`]`(split)`, in task order, without
    /// building any geometry (for reports on a finished run).
    pub fn task_categories(&self, split: Split, source: &str) -> Result<Vec<String>> {
        let (specs, rotations, seed) = self.split_specs(split, source)?;
        Ok(task_grid(specs.len(), rotations, seed)
            .iter()
            .map(|t| specs[t.object].category_name.clone())
            .collect())
    }

    /// The evaluation task set of `split`: the split's tasks (for `Train`, [`Self::train_eval`]),
    /// each repeated `eval_repeats` times with its own hand start jitter.
    pub fn eval_set(&self, split: Split, train: &TaskSet, source: &str) -> Result<TaskSet> {
        let set = match split {
            Split::Train => self.train_eval(train),
            s => self.build(s, source)?,
        };
        let [shift, angle] = self.eval_start_jitter;
        if self.eval_repeats > 1 || shift > 0.0 || angle > 0.0 {
            let stream = EVAL_SPLITS.iter().position(|&s| s == split).unwrap_or(0) as u64;
            let tasks = set
                .tasks
                .iter()
                .flat_map(|&t| std::iter::repeat_n(t, self.eval_repeats))
                .collect();
            return Ok(self.jittered(set, tasks, stream));
        }
        Ok(set)
    }

    /// The validation episodes of snapshot selection (`train.select_every`): `episodes` episodes
    /// of the training-evaluation tasks ([`Self::train_eval`]) in turn, each start jittered by
    /// `eval_start_jitter` from a stream of its own ([`VALIDATION_STREAM`]), so no validation
    /// start is one of the evaluation's.
    pub fn validation_set(&self, train: &TaskSet, episodes: usize) -> TaskSet {
        let set = self.train_eval(train);
        let n = set.tasks.len().max(1);
        let tasks = (0..episodes).map(|i| set.tasks[i % n]).collect();
        self.jittered(set, tasks, VALIDATION_STREAM)
    }

    /// `set` with `tasks` in place of its own, each start jittered by `eval_start_jitter` drawn
    /// from `stream` of the evaluation seed (geometry features dropped: one per task is
    /// recomputed by the caller).
    fn jittered(&self, mut set: TaskSet, tasks: Vec<Task>, stream: u64) -> TaskSet {
        let [shift, angle] = self.eval_start_jitter;
        let mut rng = ChaCha8Rng::seed_from_u64(self.rotation_seed ^ 0x0057_A127);
        rng.set_stream(stream);
        set.tasks = tasks
            .into_iter()
            .map(|t| {
                if shift > 0.0 || angle > 0.0 {
                    t.with_start_jitter(shift, angle.to_radians(), &mut rng)
                } else {
                    t
                }
            })
            .collect();
        set.features = None;
        set
    }

    /// Evaluation tasks of the training objects: the same objects with fresh rotations, or the
    /// training tasks themselves with `eval_train_tasks`.
    pub fn train_eval(&self, train: &TaskSet) -> TaskSet {
        if self.eval_train_tasks {
            return TaskSet {
                objects: train.objects.clone(),
                tasks: train.tasks.clone(),
                features: None,
            };
        }
        let objects = evenly(train.objects.clone(), self.eval_objects);
        let tasks = task_grid(
            objects.len(),
            self.eval_rotations,
            self.rotation_seed ^ 0xE7A1,
        );
        TaskSet {
            objects,
            tasks,
            features: None,
        }
    }
}
