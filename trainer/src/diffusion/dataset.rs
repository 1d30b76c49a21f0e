//! Demonstrations read back from MCAP episode logs, sliced into (observation frames, action
//! sequence) windows.

use std::path::{Path, PathBuf};

use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::record::EpisodeLog;

use crate::{Result, TrainError};

/// One demonstration: the observation the teacher acted on at each control step and its clipped
/// action (`obs: [len, OBS_DIM]`, `actions: [len, ACTION_DIM]`, row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct DemoEpisode {
    /// The log it came from.
    pub path: PathBuf,
    /// Observations before each action.
    pub obs: Vec<f32>,
    /// The action labels: the teacher's clean actions where the log has them
    /// (`/unidex/teacher_action`, demos recorded with noise injection), else the executed (clipped)
    /// actions.
    pub actions: Vec<f32>,
}

impl DemoEpisode {
    /// Control steps in the episode.
    pub fn len(&self) -> usize {
        self.actions.len() / ACTION_DIM
    }

    /// Whether it has no steps.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Reads one episode log: the observation at reset and after every step but the last, and every
    /// action. A log without the observations (written before they were recorded) is an error naming
    /// the file and the missing step.
    pub fn read(path: &Path) -> Result<Self> {
        let log = EpisodeLog::read(path).map_err(|e| TrainError::Demo {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let n = log.steps.len();
        if n == 0 {
            return Err(TrainError::Demo {
                path: path.to_path_buf(),
                message: "the episode has no steps".into(),
            });
        }
        let mut obs = Vec::with_capacity(n * OBS_DIM);
        let mut actions = Vec::with_capacity(n * ACTION_DIM);
        for (t, step) in log.steps.iter().enumerate() {
            let o = log.observations.get(&t).ok_or_else(|| TrainError::Demo {
                path: path.to_path_buf(),
                message: format!(
                    "/unidex/observation has no message for step {t} (the observation the action of \
                     step {} acted on)",
                    t + 1
                ),
            })?;
            obs.extend_from_slice(o);
            if log.teacher_actions.is_empty() {
                actions.extend_from_slice(&step.action);
            } else {
                let label =
                    log.teacher_actions
                        .get(&step.step)
                        .ok_or_else(|| TrainError::Demo {
                            path: path.to_path_buf(),
                            message: format!(
                        "/unidex/teacher_action has no label for step {} (the log has labels for \
                         other steps)",
                        step.step
                    ),
                        })?;
                actions.extend_from_slice(label);
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            obs,
            actions,
        })
    }
}

/// The `.mcap` files of `dir`, in name order.
pub fn demo_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let io = |source| TrainError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .map(|e| e.map(|e| e.path()).map_err(io))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    Ok(files)
}

/// Every demonstration of `dir`, each read and checked (only the observation and action arrays are
/// kept, not the logs).
pub fn read_demos(dir: &Path) -> Result<Vec<DemoEpisode>> {
    demo_files(dir)?
        .iter()
        .map(|p| DemoEpisode::read(p))
        .collect()
}

/// The window at step `t` of an episode, as Diffusion Policy slices its demonstrations (Chi et al.
/// 2023, with the edge padding of its sequence sampler):
///
/// - `obs_out` (`[T_o·OBS_DIM]`): the frames `o_{t−T_o+1} … o_t`, oldest first, each index clamped
///   to `0` (so at an episode's start the first frame is repeated);
/// - `act_out` (`[T_p·ACTION_DIM]`): the actions `a_t … a_{t+T_p−1}`, each index clamped to the last
///   step (so at the end the last action is repeated).
///
/// The policy executes the first action of a sampled sequence (`T_a = 1`).
pub fn window(
    ep: &DemoEpisode,
    t: usize,
    obs_frames: usize,
    horizon: usize,
    obs_out: &mut [f32],
    act_out: &mut [f32],
) {
    let n = ep.len();
    for i in 0..obs_frames {
        let src = (t + i + 1).saturating_sub(obs_frames);
        obs_out[i * OBS_DIM..(i + 1) * OBS_DIM]
            .copy_from_slice(&ep.obs[src * OBS_DIM..(src + 1) * OBS_DIM]);
    }
    for j in 0..horizon {
        let src = (t + j).min(n - 1);
        act_out[j * ACTION_DIM..(j + 1) * ACTION_DIM]
            .copy_from_slice(&ep.actions[src * ACTION_DIM..(src + 1) * ACTION_DIM]);
    }
}

/// Per-dimension mean and standard deviation of the observations (over every step of every
/// demonstration, in `f64`, summed in order); a dimension that barely varies (σ < 1e-2, e.g. a
/// constant slot) gets σ = 1 so it is centred, not blown up.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObsNormalizer {
    /// Mean per dimension.
    pub mean: Vec<f32>,
    /// Standard deviation per dimension.
    pub std: Vec<f32>,
}

impl ObsNormalizer {
    /// Fits the demonstrations' observations.
    pub fn fit(demos: &[DemoEpisode]) -> Self {
        let mut sum = vec![0.0f64; OBS_DIM];
        let mut sq = vec![0.0f64; OBS_DIM];
        let mut n = 0usize;
        for ep in demos {
            for row in ep.obs.chunks_exact(OBS_DIM) {
                for (j, &v) in row.iter().enumerate() {
                    sum[j] += v as f64;
                    sq[j] += v as f64 * v as f64;
                }
                n += 1;
            }
        }
        let n = n.max(1) as f64;
        let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
        let std = sum
            .iter()
            .zip(&sq)
            .map(|(s, q)| {
                let m = s / n;
                let sd = (q / n - m * m).max(0.0).sqrt();
                if sd < 1e-2 {
                    1.0
                } else {
                    sd as f32
                }
            })
            .collect();
        Self { mean, std }
    }

    /// Normalises `obs` (any whole number of frames of the normaliser's width) in place, clipped
    /// to ±5.
    pub fn apply(&self, obs: &mut [f32]) {
        let width = self.mean.len();
        for (i, v) in obs.iter_mut().enumerate() {
            let j = i % width;
            *v = ((*v - self.mean[j]) / self.std[j]).clamp(-5.0, 5.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An episode whose observation at step `t` is all `t` and whose action is all `100 + t`.
    fn counting(len: usize) -> DemoEpisode {
        DemoEpisode {
            path: PathBuf::from("counting.mcap"),
            obs: (0..len)
                .flat_map(|t| std::iter::repeat_n(t as f32, OBS_DIM))
                .collect(),
            actions: (0..len)
                .flat_map(|t| std::iter::repeat_n(100.0 + t as f32, ACTION_DIM))
                .collect(),
        }
    }

    fn frames(v: &[f32], width: usize) -> Vec<f32> {
        v.chunks(width).map(|c| c[0]).collect()
    }

    #[test]
    fn windows_repeat_the_first_frame_and_the_last_action_at_the_episode_edges() {
        let ep = counting(5);
        let (mut o, mut a) = (vec![0.0; 2 * OBS_DIM], vec![0.0; 4 * ACTION_DIM]);
        window(&ep, 0, 2, 4, &mut o, &mut a);
        assert_eq!(frames(&o, OBS_DIM), [0.0, 0.0]);
        assert_eq!(frames(&a, ACTION_DIM), [100.0, 101.0, 102.0, 103.0]);
        window(&ep, 1, 2, 4, &mut o, &mut a);
        assert_eq!(frames(&o, OBS_DIM), [0.0, 1.0]);
        assert_eq!(frames(&a, ACTION_DIM), [101.0, 102.0, 103.0, 104.0]);
        window(&ep, 3, 2, 4, &mut o, &mut a);
        assert_eq!(frames(&o, OBS_DIM), [2.0, 3.0]);
        assert_eq!(frames(&a, ACTION_DIM), [103.0, 104.0, 104.0, 104.0]);
        window(&ep, 4, 2, 4, &mut o, &mut a);
        assert_eq!(frames(&a, ACTION_DIM), [104.0; 4]);
        // Three frames at step 1: o_0 is repeated twice.
        let mut o3 = vec![0.0; 3 * OBS_DIM];
        window(&ep, 1, 3, 4, &mut o3, &mut a);
        assert_eq!(frames(&o3, OBS_DIM), [0.0, 0.0, 1.0]);
    }

    #[test]
    fn normaliser_centres_and_scales_and_leaves_constant_slots_at_unit_scale() {
        let ep = counting(5); // every dimension 0..4: mean 2, σ √2
        let norm = ObsNormalizer::fit(&[ep]);
        assert!((norm.mean[0] - 2.0).abs() < 1e-6 && (norm.std[0] - 2f32.sqrt()).abs() < 1e-6);
        let mut o = vec![4.0; OBS_DIM];
        norm.apply(&mut o);
        assert!((o[0] - 2.0 / 2f32.sqrt()).abs() < 1e-6);
        let flat = DemoEpisode {
            path: PathBuf::new(),
            obs: vec![3.0; 2 * OBS_DIM],
            actions: vec![0.0; 2 * ACTION_DIM],
        };
        let n = ObsNormalizer::fit(&[flat]);
        assert_eq!((n.mean[0], n.std[0]), (3.0, 1.0));
    }
}
