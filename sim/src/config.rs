//! Environment configuration: plain structs with `Default`, loaded from TOML with
//! unknown fields rejected.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::world::PhysicsConfig;

/// Reward weights and thresholds of UniDexGrasp++ eqs. 6-9 (Table 5 weights).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// ω_r, weight of the reaching term (eq. 6). Default 0.5.
    pub w_reach: f32,
    /// ω_l, weight of the lifting term (eq. 7). Default 0.1.
    pub w_lift: f32,
    /// ω_m, weight of the moving term (eq. 8). Default 2.
    pub w_move: f32,
    /// ω_b, bonus sharpness of the moving term (eq. 8). Default 10.
    pub w_bonus: f32,
    /// λ_f1: the lifting flag needs Σ fingertip-object distance below this (m). Default 0.3.
    pub lambda_f1: f32,
    /// λ_0: object-target distance for the bonus and for success (m). Default 0.05.
    pub lambda_0: f32,
    /// Smallest rise of the object above its settled height (m) for the lifting term to be paid.
    /// Default 0: eq. 7 as written. A positive value (e.g. 0.01) stops paying `ω_l (1 + a_z)` to a
    /// hand that commands a lift while wedged against an object that does not move (the exploit
    /// found in docs/results.md); our addition, not the paper's.
    pub lift_min_rise: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            w_reach: 0.5,
            w_lift: 0.1,
            w_move: 2.0,
            w_bonus: 10.0,
            lambda_f1: 0.3,
            lambda_0: 0.05,
            lift_min_rise: 0.0,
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
        if !(self.lift_height > 0.0) {
            return bad("lift_height", "expected a positive height in metres");
        }
        if !(self.reward.lift_min_rise >= 0.0 && self.reward.lift_min_rise.is_finite()) {
            return bad("reward.lift_min_rise", "expected a rise >= 0 in metres");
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
        let cfg: EnvConfig = toml::from_str(text).map_err(|e| SimError::Config {
            source_name: source_name.into(),
            field: e.span().map(|s| text[s].to_string()).unwrap_or_default(),
            message: e.message().to_string(),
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
