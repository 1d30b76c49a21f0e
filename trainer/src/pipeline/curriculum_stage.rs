//! Stage 3, curriculum: the task sets of the levels that train `SG_1` — GeoCurriculum (Algorithm 2),
//! UniDexGrasp's object curriculum, or one level of every task.
//!
//! File: `levels.json` (the training-task indices of every level, ascending).

use std::path::Path;

use serde::{Deserialize, Serialize};
use unidex_sim::observation::GEOMETRY_DIM;

use super::clustering_stage::category_ids;
use super::stage_env::{Ran, StageEnv};
use super::{CurriculumChoice, StageResult};
use crate::curriculum::{geo_curriculum, object_curriculum, GeoCurriculumConfig};
use crate::train::run_dir::write_atomic;
use crate::train::Progress;
use crate::{Result, TrainError};

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LevelsFile {
    levels: Vec<Vec<usize>>,
}

/// Builds the levels. The object curriculum's levels coincide when a category has few objects or
/// the run one category; repeated levels are dropped.
pub(crate) fn run(env: &mut StageEnv) -> Result<Ran> {
    let p = env.pipeline();
    let train = &env.shared.train;
    let n = train.tasks.len();
    let mut levels = match p.curriculum {
        CurriculumChoice::None => vec![(0..n).collect()],
        CurriculumChoice::Ocl => {
            let object: Vec<usize> = train.tasks.iter().map(|t| t.object).collect();
            let category: Vec<usize> = category_ids(train).iter().map(|&c| c as usize).collect();
            object_curriculum(&object, &category, p.ocl_similar)
        }
        CurriculumChoice::Geo => {
            let z = train.features.as_deref().expect("geometry stage done");
            let gc = GeoCurriculumConfig {
                sizes: p.curriculum_sizes.clone(),
                seed: env.seed,
            };
            geo_curriculum(z, GEOMETRY_DIM, &gc).map_err(|e| TrainError::Config {
                source_name: env.shared.source.clone(),
                field: "pipeline.curriculum_sizes".into(),
                message: format!("{e} (the run has {n} training tasks)"),
            })?
        }
    };
    levels.dedup();
    let sizes: Vec<usize> = levels.iter().map(Vec::len).collect();
    let json = serde_json::to_vec(&LevelsFile { levels }).expect("serialises");
    write_atomic(&env.dir.join("levels.json"), &json)?;
    env.progress.message(&format!(
        "{:?} curriculum, levels of {sizes:?} tasks",
        p.curriculum
    ));
    Ok(Ran::Done(StageResult::Curriculum { sizes }))
}

/// The levels written by the curriculum stage in `dir` (indices below `tasks`).
pub(crate) fn load_levels(dir: &Path, tasks: usize) -> Result<Vec<Vec<usize>>> {
    let path = dir.join("levels.json");
    let bytes = std::fs::read(&path).map_err(|source| TrainError::Io {
        path: path.clone(),
        source,
    })?;
    let f: LevelsFile = serde_json::from_slice(&bytes).map_err(|e| TrainError::RunDir {
        path: path.clone(),
        message: format!("not a valid levels file: {e}"),
    })?;
    if f.levels.is_empty() || f.levels.iter().flatten().any(|&t| t >= tasks) {
        return Err(TrainError::RunDir {
            path,
            message: format!("expected at least one level of tasks below {tasks}"),
        });
    }
    Ok(f.levels)
}
