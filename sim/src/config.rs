//! Environment configuration: plain structs with `Default`, loaded from TOML with
//! unknown fields rejected.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::world::PhysicsConfig;

/// Which reward the env pays.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// The terms of the released UniDexGrasp(++) code (palm and fingertip distances, two proximity
    /// flags, flag-gated goal, lift and bonus terms; see [`ReleasedRewardConfig`]). Default: with
    /// it one-task PPO learns to lift (docs/results.md), with `paper` it did not.
    #[default]
    Released,
    /// UniDexGrasp++ eqs. 6-9 as printed (reach, lift, move), with the weights of Table 5.
    Paper,
}

/// Reward weights and thresholds: eqs. 6-9 of UniDexGrasp++ (Table 5 weights) for
/// `kind = "paper"`, and [`ReleasedRewardConfig`] for `kind = "released"`.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Which reward is paid. Default `released`.
    pub kind: RewardKind,
    /// ω_r, weight of the reaching term (eq. 6). Default 0.5.
    pub w_reach: f32,
    /// ω_l, weight of the lifting term (eq. 7). Default 0.1.
    pub w_lift: f32,
    /// ω_m, weight of the moving term (eq. 8). Default 2.
    pub w_move: f32,
    /// ω_b, bonus sharpness of the moving term (eq. 8 and the released bonus). Default 10.
    pub w_bonus: f32,
    /// λ_f1: the lifting flag needs Σ fingertip-object distance below this (m). Default 0.3.
    pub lambda_f1: f32,
    /// λ_0: object-target distance for the bonus and for success (m), both kinds. Default 0.05.
    pub lambda_0: f32,
    /// Smallest rise of the object above its settled height (m) for the lifting term to be paid.
    /// Default 0: eq. 7 as written. A positive value (e.g. 0.01) stops paying `ω_l (1 + a_z)` to a
    /// hand that commands a lift while wedged against an object that does not move (the exploit
    /// found in docs/results.md); our addition, not the paper's.
    pub lift_min_rise: f32,
    /// Weight of the action-rate penalty `−w·‖a_t − a_{t−1}‖²` over all 24 clipped action channels
    /// (the first step against the reset action: root 0, fingers at their start pose), paid with
    /// either kind. A policy whose mean action is bang-bang (saturated root commands flipping sign
    /// every step, the chatter found in docs/results.md) is charged up to 4·w per channel and step;
    /// a real hand cannot follow such commands. Our addition (common in legged-robot PPO), not in
    /// the paper or the released code. Default 0 (off).
    pub w_action_rate: f32,
    /// The released reward's terms.
    pub released: ReleasedRewardConfig,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            kind: RewardKind::default(),
            w_reach: 0.5,
            w_lift: 0.1,
            w_move: 2.0,
            w_bonus: 10.0,
            lambda_f1: 0.3,
            lambda_0: 0.05,
            lift_min_rise: 0.0,
            w_action_rate: 0.0,
            released: ReleasedRewardConfig::default(),
        }
    }
}

/// The reward of the released UniDexGrasp(++) code (non-goal-conditioned branch), in our frames:
/// `r = −w_tips·min(Σ‖tip − x_obj‖, tips_clip) − w_palm·min(‖palm − x_obj‖, palm_clip)
///      + [f = 2]·(goal_base − goal_slope·d_goal) + hand_up + bonus`, with the flag
/// `f = [Σ tips ≤ tips_flag] + [d_palm ≤ palm_flag]`, `hand_up = 0.1 + 0.1·a_z` once the object
/// has risen `rise_low` above its settled height and `0.2` once `rise_high`, both only at `f = 2`,
/// and `bonus = 1/(1 + w_bonus·d_goal)` at `f = 2` and `d_goal ≤ λ_0`. The release gates the lift
/// term on absolute heights of the object's centre above the table top (3 cm / 20 cm:
/// `lift_gate = "table"`, `table_low` / `table_high`); by default it is the rise above the settled
/// height (`lift_gate = "settled"`, `rise_low` / `rise_high`), which means the same for every
/// object size. The two differ where it matters for exploration: an object whose centre rests 3 cm
/// or more above the table (most objects of 6 cm and up) gets `0.1 + 0.1·a_z` with the table gate
/// as soon as the hand is at it (`f = 2`), so commanding the hand up there is paid before anything
/// rises; the settled gate pays it only after a 3 cm rise.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ReleasedRewardConfig {
    /// Palm point in the palm (wrist body) frame (m): +z is the finger direction, −y the palm's
    /// grasping side. Default (0, −0.02, 0.08), the release's offsets.
    pub palm_offset: [f32; 3],
    /// Weight of the clipped fingertip-distance sum. Default 0.5.
    pub w_tips: f32,
    /// Weight of the clipped palm distance. Default 1.
    pub w_palm: f32,
    /// Clip of the fingertip-distance sum (m). Default 3.
    pub tips_clip: f32,
    /// Clip of the palm distance (m). Default 0.5.
    pub palm_clip: f32,
    /// First flag: Σ fingertip distances at most this (m). Default 0.6.
    pub tips_flag: f32,
    /// Second flag: palm distance at most this (m). Default 0.12.
    pub palm_flag: f32,
    /// Constant of the flag-gated goal term. Default 0.9.
    pub goal_base: f32,
    /// Slope of the flag-gated goal term (1/m). Default 2.
    pub goal_slope: f32,
    /// Rise above the settled height (m) from which `0.1 + 0.1·a_z` is paid. Default 0.03.
    pub rise_low: f32,
    /// Rise above the settled height (m) from which `0.2` is paid. Default 0.18.
    pub rise_high: f32,
    /// What the lift term's thresholds measure: `"settled"` (default), the rise of the object's
    /// centre above its settled height against `rise_low` / `rise_high`; `"table"`, the height of
    /// its centre above the table top against `table_low` / `table_high` (the released code).
    #[serde(skip_serializing_if = "LiftGate::is_settled")]
    pub lift_gate: LiftGate,
    /// Height of the object's centre above the table top (m) from which `0.1 + 0.1·a_z` is paid
    /// with `lift_gate = "table"`. Default 0.03 (the release: 0.63 with its table top at 0.6).
    #[serde(skip_serializing_if = "is_default_table_low")]
    pub table_low: f32,
    /// Height of the object's centre above the table top (m) from which `0.2` is paid with
    /// `lift_gate = "table"`. Default 0.2 (the release: 0.8).
    #[serde(skip_serializing_if = "is_default_table_high")]
    pub table_high: f32,
    /// Weight of the grip term `w_grip·ā_fingers`, paid with both flags once the object's centre
    /// has risen `grip_rise` above its settled height; `ā_fingers` is the mean of the 18 clipped
    /// finger actions (−1 open … 1 closed). Not in the paper or the released code: there the
    /// fingers are paid only through `−w_tips·Σ d_tip`, which stops falling at contact, so a
    /// half-closed grasp that lets the lifted object slip earns as much as one that squeezes.
    /// Gated on the rise, it pays nothing to a hand resting on a fallen object; it does act during
    /// the search, on any 2 cm rise with both flags (measured: it changes the run before the first
    /// sticky success and drives the finger means past the clip, `docs/results.md`). Default 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub w_grip: f32,
    /// Rise of the object's centre above its settled height (m) from which the grip term is paid.
    /// Default 0.02 (above a 6 cm box tipped onto an edge, about 1.2 cm).
    #[serde(skip_serializing_if = "is_default_grip_rise")]
    pub grip_rise: f32,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

fn is_default_grip_rise(v: &f32) -> bool {
    *v == ReleasedRewardConfig::default().grip_rise
}

// Defaults are left out of serialised configs, so configs (and the files that embed them) written
// before these fields existed keep their bytes.
fn is_default_table_low(v: &f32) -> bool {
    *v == ReleasedRewardConfig::default().table_low
}

fn is_default_table_high(v: &f32) -> bool {
    *v == ReleasedRewardConfig::default().table_high
}

/// What the released reward's lift thresholds measure ([`ReleasedRewardConfig::lift_gate`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LiftGate {
    /// The rise of the object's centre above its settled height.
    #[default]
    Settled,
    /// The height of the object's centre above the table top (z = 0), as the released code.
    Table,
}

impl LiftGate {
    /// `true` for the default, [`LiftGate::Settled`].
    pub fn is_settled(&self) -> bool {
        *self == LiftGate::Settled
    }
}

impl Default for ReleasedRewardConfig {
    fn default() -> Self {
        ReleasedRewardConfig {
            palm_offset: [0.0, -0.02, 0.08],
            w_tips: 0.5,
            w_palm: 1.0,
            tips_clip: 3.0,
            palm_clip: 0.5,
            tips_flag: 0.6,
            palm_flag: 0.12,
            goal_base: 0.9,
            goal_slope: 2.0,
            rise_low: 0.03,
            rise_high: 0.18,
            lift_gate: LiftGate::Settled,
            table_low: 0.03,
            table_high: 0.2,
            w_grip: 0.0,
            grip_rise: 0.02,
        }
    }
}

/// Task and episode parameters (UniDexGrasp++ sec. 3, B.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Hand URDF, relative to the assets folder or absolute. Default `hands/unidex_hand.urdf`.
    pub hand_urdf: PathBuf,
    /// Control (policy) rate (Hz). Default 60 (paper dt 1/60).
    pub control_hz: f32,
    /// Episode length in control steps. Default 200.
    pub episode_length: usize,
    /// Height of the object's lowest point above the table when it is dropped (m). Default 0.1.
    pub drop_height: f32,
    /// Physics steps allowed for the dropped object to settle. Default 240.
    pub settle_steps: usize,
    /// Wrist start position (m): the hand starts palm-down above the table. Default (-0.09, 0, 0.22).
    pub hand_start: [f32; 3],
    /// Lift target: this height above the settled object centre, over the table centre (m). Default 0.2.
    pub lift_height: f32,
    /// Physics.
    pub physics: PhysicsConfig,
    /// Reward.
    pub reward: RewardConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            hand_urdf: PathBuf::from("hands/unidex_hand.urdf"),
            control_hz: 60.0,
            episode_length: 200,
            drop_height: 0.1,
            settle_steps: 240,
            hand_start: [-0.09, 0.0, 0.22],
            lift_height: 0.2,
            physics: PhysicsConfig::default(),
            reward: RewardConfig::default(),
        }
    }
}

impl EnvConfig {
    /// Physics steps per control step (rounded; at least 1).
    pub fn substeps(&self) -> usize {
        ((self.physics.physics_hz / self.control_hz).round() as usize).max(1)
    }

    /// Checks value ranges; errors name the field.
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let bad = |field: &str, message: &str| {
            Err(SimError::Config {
                source_name: source_name.into(),
                field: field.into(),
                message: message.into(),
            })
        };
        if !(self.control_hz > 0.0 && self.control_hz.is_finite()) {
            return bad("control_hz", "expected a positive rate in Hz");
        }
        if !(self.physics.physics_hz >= self.control_hz && self.physics.physics_hz.is_finite()) {
            return bad("physics.physics_hz", "expected a finite rate >= control_hz");
        }
        if self.episode_length == 0 {
            return bad("episode_length", "expected at least 1 control step");
        }
        let act = &self.physics.actuators;
        for (field, v) in [
            ("physics.actuators.root_target_speed", act.root_target_speed),
            ("physics.actuators.root_target_rate", act.root_target_rate),
            ("physics.actuators.root_kp", act.root_kp),
            ("physics.actuators.root_kp_rot", act.root_kp_rot),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(field, "expected a positive, finite value");
            }
        }
        if !(self.lift_height > 0.0) {
            return bad("lift_height", "expected a positive height in metres");
        }
        if !(self.reward.lift_min_rise >= 0.0 && self.reward.lift_min_rise.is_finite()) {
            return bad("reward.lift_min_rise", "expected a rise >= 0 in metres");
        }
        if !(self.reward.w_action_rate >= 0.0 && self.reward.w_action_rate.is_finite()) {
            return bad(
                "reward.w_action_rate",
                "expected a weight >= 0 (0 turns the action-rate penalty off)",
            );
        }
        let r = &self.reward.released;
        if !(r.rise_low >= 0.0 && r.rise_high >= r.rise_low && r.rise_high.is_finite()) {
            return bad(
                "reward.released.rise_high",
                "expected 0 <= rise_low <= rise_high, finite metres",
            );
        }
        if !(r.table_low >= 0.0 && r.table_high >= r.table_low && r.table_high.is_finite()) {
            return bad(
                "reward.released.table_high",
                "expected 0 <= table_low <= table_high, finite metres above the table top",
            );
        }
        if !(r.w_grip >= 0.0 && r.w_grip.is_finite()) {
            return bad(
                "reward.released.w_grip",
                "expected a weight >= 0 (0 turns the grip term off)",
            );
        }
        if !(r.grip_rise >= 0.0 && r.grip_rise.is_finite()) {
            return bad(
                "reward.released.grip_rise",
                "expected a rise >= 0 in metres above the settled height",
            );
        }
        if !(r.tips_clip > 0.0 && r.palm_clip > 0.0 && r.tips_flag > 0.0 && r.palm_flag > 0.0) {
            return bad(
                "reward.released",
                "expected positive clips and flag distances in metres",
            );
        }
        if !(self.reward.lambda_0 > 0.0) {
            return bad("reward.lambda_0", "expected a positive distance in metres");
        }
        if self.hand_start.iter().any(|v| !v.is_finite()) || self.hand_start[2] <= 0.05 {
            return bad(
                "hand_start",
                "expected finite metres with z above the table (> 0.05)",
            );
        }
        Ok(())
    }

    /// Parses TOML text; unknown or mistyped fields are errors naming the field.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self> {
        let cfg: EnvConfig =
            crate::config_toml::parse_config(text).map_err(|e| SimError::Config {
                source_name: source_name.into(),
                field: e.field,
                message: e.message,
            })?;
        cfg.validate(source_name)?;
        Ok(cfg)
    }

    /// Reads a TOML file.
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| SimError::io(path, e))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }
}

/// The `assets/` folder of this repository (compile-time default).
pub fn default_assets_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets")
}

/// Resolves a path relative to the assets folder.
pub fn asset_path(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        default_assets_dir().join(p)
    }
}
