//! The FPM expert's curricula (neither is in the paper or the release): on the success tolerances
//! ([`ToleranceCurriculum`]: wide first, down to the paper's) and over the expert's goals
//! ([`GoalCurriculum`]: a few first, more as they are mastered), and the state they share in a run
//! ([`CurriculumState`], part of the checkpoint).
//!
//! UniDexFPM (sec. IV-A) argues against GeoCurriculum across the whole task space, because
//! different geometries need different manipulation; inside one goal cluster, whose goals the
//! clustering put together for their similar hand + object geometry, the argument does not hold,
//! and a one-goal expert learns within a few M env steps where an expert on seventeen goals at once
//! does not (docs/results.md, "one expert on one goal cluster"). Training samples goals uniformly
//! among the first `levels[l]` of the curriculum's order; the validation and the final evaluation
//! always cover every goal.

use serde::{Deserialize, Serialize};
use unidex_sim::hand::HandModel;
use unidex_sim::tasks::fpm::{goal_clearance_at_rest, FpmEnvConfig, FpmRewardConfig};

use super::expert::FpmTask;
use crate::{Result, TrainError};

/// The order in which the curriculum takes the goals in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalOrder {
    /// The order of the expert's goals (after its filters and `goal_indices`).
    #[default]
    File,
    /// The goals that clear the table most at rest first
    /// ([`goal_clearance_at_rest`], the least blocked by the table), ties in file order.
    Clearance,
}

/// The goal curriculum of an FPM expert (`[goal_curriculum]`); `levels = []` (the default) is off.
///
/// At level `l` training draws goals among the first `levels[l]` of [`GoalOrder`]; the level goes
/// up once the tolerances are the paper's (the tolerance curriculum, when on, has come down to
/// 1 ε) and the training success over the last `window` iterations at this level reaches
/// `success`. A new level restarts the tolerance curriculum at its `start`, so the new goals find
/// the success bonus as the first one did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalCurriculum {
    /// Goals trained at each level, strictly increasing; the last must cover every goal. Default
    /// empty (off).
    pub levels: Vec<usize>,
    /// Training success (ended episodes, in (0, 1]) that moves to the next level. Default 0.8.
    pub success: f64,
    /// Iterations the success is measured over, all at this level and 1 ε. Default 20.
    pub window: usize,
    /// The order the goals come in. Default `file`.
    pub order: GoalOrder,
}

impl Default for GoalCurriculum {
    fn default() -> Self {
        GoalCurriculum {
            levels: Vec::new(),
            success: 0.8,
            window: 20,
            order: GoalOrder::File,
        }
    }
}

fn config_error(source: &str, field: &str, message: String) -> TrainError {
    TrainError::Config {
        source_name: source.into(),
        field: field.into(),
        message,
    }
}

fn bad(source: &str, field: &str, message: String) -> TrainError {
    config_error(source, &format!("goal_curriculum.{field}"), message)
}

/// A curriculum on the success tolerances (not in the paper or the release): training starts with
/// ε_p, ε_θ, ε_j (`[env.reward]`) multiplied by `start`, which widens both eq. 5's scale and the
/// success test, so the success bonus is found early; whenever the training success over the
/// last `window` iterations at the current multiplier reaches `success`, the multiplier is
/// multiplied by `factor`, down to 1 (the paper's tolerances). The validation and the final
/// evaluation always use the paper's tolerances. `start = 1` (the default) is off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ToleranceCurriculum {
    /// The first multiplier (≥ 1). Default 1 (off).
    pub start: f32,
    /// The multiplier's step (in (0, 1)). Default 0.7.
    pub factor: f32,
    /// Training success (ended episodes, 0..1] that tightens the tolerances. Default 0.5.
    pub success: f64,
    /// Iterations the success is measured over, all at the current multiplier. Default 20.
    pub window: usize,
}

impl Default for ToleranceCurriculum {
    fn default() -> Self {
        ToleranceCurriculum {
            start: 1.0,
            factor: 0.7,
            success: 0.5,
            window: 20,
        }
    }
}

impl ToleranceCurriculum {
    /// Whether the curriculum is off (the multiplier is 1 throughout).
    pub fn is_off(&self) -> bool {
        self.start == 1.0
    }

    /// Checks the fields; errors name `source` and the field.
    pub fn validate(&self, source: &str) -> Result<()> {
        let field =
            |f: &str, what: String| Err(config_error(source, &format!("tolerance.{f}"), what));
        if !(self.start.is_finite() && self.start >= 1.0) {
            return field(
                "start",
                format!("{}: expected a multiplier >= 1", self.start),
            );
        }
        if !(self.factor > 0.0 && self.factor < 1.0) {
            return field(
                "factor",
                format!("{}: expected a value in (0, 1)", self.factor),
            );
        }
        if !(self.success > 0.0 && self.success <= 1.0) {
            return field(
                "success",
                format!("{}: expected a rate in (0, 1]", self.success),
            );
        }
        if self.window == 0 {
            return field("window", "expected at least 1 iteration".into());
        }
        Ok(())
    }

    /// The reward settings of `base` with every tolerance multiplied by `multiplier`.
    pub fn scaled(base: &FpmRewardConfig, multiplier: f32) -> FpmRewardConfig {
        FpmRewardConfig {
            eps_position: base.eps_position * multiplier,
            eps_rotation: base.eps_rotation * multiplier,
            eps_joints: base.eps_joints * multiplier,
            ..*base
        }
    }
}

impl GoalCurriculum {
    /// Whether the curriculum is off (every goal from the start).
    pub fn is_off(&self) -> bool {
        self.levels.is_empty()
    }

    /// Checks the fields that do not depend on the goals; errors name `source` and the field.
    pub fn validate(&self, source: &str) -> Result<()> {
        if self.is_off() {
            return Ok(());
        }
        if self.levels[0] == 0 || self.levels.windows(2).any(|w| w[1] <= w[0]) {
            return Err(bad(
                source,
                "levels",
                format!(
                    "{:?}: expected goal counts >= 1, strictly increasing",
                    self.levels
                ),
            ));
        }
        if !(self.success > 0.0 && self.success <= 1.0) {
            return Err(bad(
                source,
                "success",
                format!("{}: expected a rate in (0, 1]", self.success),
            ));
        }
        if self.window == 0 {
            return Err(bad(
                source,
                "window",
                "expected at least 1 iteration".into(),
            ));
        }
        Ok(())
    }

    /// The goals in the curriculum's order, checked against their number: the last level must
    /// cover all `tasks` (else some goals would never be trained). Off: `tasks` as they are.
    pub fn ordered(
        &self,
        tasks: Vec<FpmTask>,
        hand: &HandModel,
        env: &FpmEnvConfig,
        source: &str,
    ) -> Result<Vec<FpmTask>> {
        if self.is_off() {
            return Ok(tasks);
        }
        let last = *self.levels.last().expect("levels not empty");
        if last < tasks.len() {
            return Err(bad(
                source,
                "levels",
                format!(
                    "the last level trains {last} goals of the expert's {}: expected it to cover all of them",
                    tasks.len()
                ),
            ));
        }
        Ok(match self.order {
            GoalOrder::File => tasks,
            GoalOrder::Clearance => {
                let mut keyed: Vec<(f32, FpmTask)> = tasks
                    .into_iter()
                    .map(|t| (goal_clearance_at_rest(hand, env, &t.object, &t.goal), t))
                    .collect();
                // Stable: equal clearances keep the file order.
                keyed.sort_by(|a, b| b.0.total_cmp(&a.0));
                keyed.into_iter().map(|(_, t)| t).collect()
            }
        })
    }

    /// The goals trained at `level` of `n` in all (every goal when off or past the last level).
    pub fn active(&self, level: usize, n: usize) -> usize {
        self.levels.get(level).map_or(n, |&k| k.min(n))
    }

    /// Whether `level` is the last (or the curriculum is off).
    pub fn is_last(&self, level: usize) -> bool {
        level + 1 >= self.levels.len()
    }
}

/// A sliding window of (ended episodes, successes) per iteration: the curricula's success test.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SuccessWindow(pub Vec<(f64, f64)>);

impl SuccessWindow {
    /// Adds one iteration's `episodes` ended with `rate` success, keeping the last `len`; returns
    /// the success over the window once it is full and has episodes.
    pub fn push(&mut self, episodes: f64, rate: f64, len: usize) -> Option<f64> {
        self.0.push((episodes, episodes * rate));
        if self.0.len() > len {
            self.0.remove(0);
        }
        let (e, s) = self
            .0
            .iter()
            .fold((0.0, 0.0), |(a, b), w| (a + w.0, b + w.1));
        (self.0.len() == len && e > 0.0).then(|| s / e)
    }

    /// Forgets every iteration.
    pub fn clear(&mut self) {
        self.0.clear();
    }
}

/// What an iteration's training success changed in the curricula.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CurriculumStep {
    /// The tolerances came down to this multiplier.
    Tightened(f32),
    /// The goal curriculum went up to this level (and the tolerances back to their start).
    Level(usize),
}

/// Where a run's curricula stand: the tolerance multiplier, the goal level, and the success
/// windows each is measured over. Serialised in the expert's checkpoint (field names as before
/// the goal curriculum, which adds `goal_level` and `goal_window`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurriculumState {
    /// The tolerance multiplier (1: the paper's tolerances).
    #[serde(default = "one_f32")]
    pub tolerance: f32,
    /// The iterations at this multiplier (the tolerance curriculum's window).
    #[serde(default)]
    pub tolerance_window: SuccessWindow,
    /// The goal curriculum's level.
    #[serde(default)]
    pub goal_level: usize,
    /// The iterations at this level and 1 ε (the goal curriculum's window).
    #[serde(default)]
    pub goal_window: SuccessWindow,
}

fn one_f32() -> f32 {
    1.0
}

impl CurriculumState {
    /// The state at the start of a run.
    pub fn start(tolerance: &ToleranceCurriculum) -> Self {
        CurriculumState {
            tolerance: tolerance.start,
            tolerance_window: SuccessWindow::default(),
            goal_level: 0,
            goal_window: SuccessWindow::default(),
        }
    }

    /// Takes one iteration's training result (`episodes` ended, `rate` of them successful): while
    /// the tolerances are wide, it counts toward tightening them; at 1 ε, toward the next goal
    /// level, which restarts the tolerances at `tolerance.start`.
    pub fn after_iteration(
        &mut self,
        tolerance: &ToleranceCurriculum,
        goals: &GoalCurriculum,
        episodes: f64,
        rate: f64,
    ) -> Option<CurriculumStep> {
        if self.tolerance > 1.0 {
            let s = self
                .tolerance_window
                .push(episodes, rate, tolerance.window)?;
            if s < tolerance.success {
                return None;
            }
            self.tolerance = (self.tolerance * tolerance.factor).max(1.0);
            self.tolerance_window.clear();
            return Some(CurriculumStep::Tightened(self.tolerance));
        }
        if goals.is_last(self.goal_level) {
            return None;
        }
        let s = self.goal_window.push(episodes, rate, goals.window)?;
        if s < goals.success {
            return None;
        }
        self.goal_level += 1;
        self.goal_window.clear();
        self.tolerance = tolerance.start;
        Some(CurriculumStep::Level(self.goal_level))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_and_rates_are_checked_naming_the_field() {
        let ok = GoalCurriculum {
            levels: vec![1, 4, 17],
            ..Default::default()
        };
        assert!(ok.validate("c.toml").is_ok());
        assert!(GoalCurriculum::default().validate("c.toml").is_ok());
        for (cur, field) in [
            (
                GoalCurriculum {
                    levels: vec![0, 4],
                    ..ok.clone()
                },
                "goal_curriculum.levels",
            ),
            (
                GoalCurriculum {
                    levels: vec![4, 4],
                    ..ok.clone()
                },
                "goal_curriculum.levels",
            ),
            (
                GoalCurriculum {
                    success: 0.0,
                    ..ok.clone()
                },
                "goal_curriculum.success",
            ),
            (
                GoalCurriculum {
                    window: 0,
                    ..ok.clone()
                },
                "goal_curriculum.window",
            ),
        ] {
            let e = cur.validate("c.toml").unwrap_err().to_string();
            assert!(e.contains(field) && e.contains("c.toml"), "{e}");
        }
    }

    #[test]
    fn the_active_goals_grow_with_the_level_up_to_all() {
        let cur = GoalCurriculum {
            levels: vec![1, 4, 17],
            ..Default::default()
        };
        assert_eq!(
            (0..4).map(|l| cur.active(l, 17)).collect::<Vec<_>>(),
            [1, 4, 17, 17]
        );
        assert_eq!(cur.active(1, 3), 3);
        assert!(!cur.is_last(1) && cur.is_last(2));
        assert_eq!(GoalCurriculum::default().active(0, 5), 5);
        assert!(GoalCurriculum::default().is_last(0));
    }

    #[test]
    fn the_window_reports_only_when_full() {
        let mut w = SuccessWindow::default();
        assert_eq!(w.push(10.0, 1.0, 3), None);
        assert_eq!(w.push(0.0, 0.0, 3), None);
        assert_eq!(w.push(10.0, 0.5, 3), Some(0.75));
        // The oldest iteration leaves: (0 + 10·0.5 + 20·0) / 30.
        assert_eq!(w.push(20.0, 0.0, 3), Some(5.0 / 30.0));
        w.clear();
        assert_eq!(w.push(0.0, 0.0, 1), None);
    }
    #[test]
    fn the_tolerances_come_down_before_the_level_goes_up_and_restart_with_it() {
        let tol = ToleranceCurriculum {
            start: 2.0,
            factor: 0.5,
            success: 0.5,
            window: 2,
        };
        let goals = GoalCurriculum {
            levels: vec![1, 3],
            success: 0.8,
            window: 2,
            order: GoalOrder::File,
        };
        let mut st = CurriculumState::start(&tol);
        // Full success: the tolerances first (after a full window), then the level.
        assert_eq!(st.after_iteration(&tol, &goals, 4.0, 1.0), None);
        assert_eq!(
            st.after_iteration(&tol, &goals, 4.0, 1.0),
            Some(CurriculumStep::Tightened(1.0))
        );
        assert_eq!(st.after_iteration(&tol, &goals, 4.0, 0.5), None);
        // The window holds 0.5 and 0.9: 0.7 < 0.8, not yet.
        assert_eq!(st.after_iteration(&tol, &goals, 4.0, 0.9), None);
        assert_eq!(
            st.after_iteration(&tol, &goals, 4.0, 1.0),
            Some(CurriculumStep::Level(1))
        );
        assert_eq!((st.tolerance, st.goal_level), (2.0, 1));
        // The last level: the tolerances come down again, and nothing moves after that.
        st.after_iteration(&tol, &goals, 4.0, 1.0);
        st.after_iteration(&tol, &goals, 4.0, 1.0);
        assert_eq!(st.tolerance, 1.0);
        for _ in 0..5 {
            assert_eq!(st.after_iteration(&tol, &goals, 4.0, 1.0), None);
        }
        assert_eq!(st.goal_level, 1);
    }

    #[test]
    fn the_state_reads_a_checkpoint_from_before_the_goal_curriculum() {
        let old = r#"{"tolerance":1.5,"tolerance_window":[[4.0,2.0]]}"#;
        let st: CurriculumState = serde_json::from_str(old).unwrap();
        assert_eq!(st.tolerance, 1.5);
        assert_eq!(st.tolerance_window, SuccessWindow(vec![(4.0, 2.0)]));
        assert_eq!((st.goal_level, st.goal_window.0.len()), (0, 0));
    }
}
