//! Writes one episode to MCAP (temp file, renamed on finish: a kill never leaves
//! a half-written log under the final name).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::foxglove;
use super::header::{hex, EpisodeHeader, FpmEpisode};
use super::RecordedEnv;
use crate::env::{GraspEnv, StepResult};
use crate::error::{Result, SimError};
use crate::tasks::fpm::{FpmEnv, FpmStep};
use crate::vision::{VisionConfig, VisionScratch};

/// Nanoseconds of simulated time per control step.
fn step_ns(env: &dyn RecordedEnv) -> u64 {
    (1e9 / env.control_hz() as f64).round() as u64
}

/// An episode being recorded.
pub struct EpisodeRecorder {
    writer: mcap::Writer<BufWriter<File>>,
    tmp: PathBuf,
    path: PathBuf,
    ch: BTreeMap<&'static str, u16>,
    seq: u32,
    points: Option<(VisionConfig, VisionScratch)>,
}

impl EpisodeRecorder {
    /// Creates `path` (through `path.tmp`), writes the header metadata, the scene (for an FPM
    /// episode also its goal) and the initial transforms and state hash (step 0).
    pub fn create(path: &Path, header: &EpisodeHeader, env: &dyn RecordedEnv) -> Result<Self> {
        let tmp = path.with_extension("mcap.tmp");
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| SimError::io(dir, e))?;
        }
        let file = File::create(&tmp).map_err(|e| SimError::io(&tmp, e))?;
        let merr = |e: mcap::McapError| SimError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
            complete_steps: 0,
        };
        let mut writer = mcap::Writer::new(BufWriter::new(file)).map_err(merr)?;
        let mut ch = BTreeMap::new();
        for (topic, schema) in [
            ("/unidex/action", "unidex.Action"),
            ("/unidex/teacher_action", "unidex.Action"),
            ("/unidex/observation", "unidex.Observation"),
            ("/unidex/reward", "unidex.Reward"),
            ("/unidex/state_hash", "unidex.StateHash"),
            ("/tf", "foxglove.FrameTransforms"),
            ("/scene", "foxglove.SceneUpdate"),
        ] {
            let sid = writer
                .add_schema(schema, "jsonschema", &foxglove::schema(schema))
                .map_err(merr)?;
            let cid = writer
                .add_channel(sid, topic, "json", &BTreeMap::new())
                .map_err(merr)?;
            ch.insert(topic, cid);
        }
        let mut meta = BTreeMap::new();
        meta.insert(
            "header".to_string(),
            serde_json::to_string(header).expect("header serialises"),
        );
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "unidex.episode".into(),
                metadata: meta,
            })
            .map_err(merr)?;
        let mut rec = EpisodeRecorder {
            writer,
            tmp,
            path: path.to_path_buf(),
            ch,
            seq: 0,
            points: None,
        };
        let desc = header.object_shape.clone();
        rec.write("/scene", 0, &foxglove::scene(env, &desc))?;
        if let Some(f) = &header.fpm {
            rec.write("/scene", 0, &foxglove::goal_scene(env, &desc, &f.goal))?;
        }
        rec.write("/tf", 0, &foxglove::frame_transforms(env, 0))?;
        rec.write(
            "/unidex/state_hash",
            0,
            &json!({"step": 0, "hash": hex(&env.state_hash())}),
        )?;
        Ok(rec)
    }

    /// Also records the scene point cloud P_t of `vision` on `/unidex/points`
    /// (`foxglove.PointCloud`): now (step 0) and after every recorded step.
    pub fn record_points(&mut self, env: &GraspEnv, vision: VisionConfig) -> Result<()> {
        self.add_channel("/unidex/points", "foxglove.PointCloud")?;
        self.points = Some((vision, VisionScratch::default()));
        self.write_points(env, env.steps() as u64 * step_ns(env))
    }

    fn write_points(&mut self, env: &GraspEnv, ns: u64) -> Result<()> {
        let Some((vision, scratch)) = self.points.as_mut() else {
            return Ok(());
        };
        let cloud = env.point_cloud(vision, scratch);
        self.write("/unidex/points", ns, &foxglove::point_cloud(&cloud, ns))
    }

    /// Writes a policy's telemetry message on its topic (a JSON channel created when first used;
    /// replay reads only the episode's own channels, so these never change a replay).
    pub fn record_telemetry(&mut self, t: &crate::rollout::Telemetry) -> Result<()> {
        if !self.ch.contains_key(t.topic) {
            self.add_channel(t.topic, "unidex.Telemetry")?;
        }
        self.write(t.topic, t.log_time_ns, &t.message)
    }

    /// Adds a JSON channel on `topic` with the JSON schema `schema` (after the header's channels).
    fn add_channel(&mut self, topic: &'static str, schema: &str) -> Result<()> {
        let merr = |e: mcap::McapError| SimError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
            complete_steps: 0,
        };
        let sid = self
            .writer
            .add_schema(schema, "jsonschema", &foxglove::schema(schema))
            .map_err(merr)?;
        let cid = self
            .writer
            .add_channel(sid, topic, "json", &BTreeMap::new())
            .map_err(merr)?;
        self.ch.insert(topic, cid);
        Ok(())
    }

    fn write(&mut self, topic: &'static str, ns: u64, v: &serde_json::Value) -> Result<()> {
        let data = serde_json::to_vec(v).expect("json values serialise");
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: self.ch[topic],
            sequence: self.seq,
            log_time: ns,
            publish_time: ns,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| SimError::Mcap {
                path: self.path.clone(),
                message: e.to_string(),
                complete_steps: 0,
            })
    }

    /// Records the observation at reset (step 0) on `/unidex/observation`, so a log holds every
    /// observation a policy acted on (a demonstration dataset reads them back).
    pub fn record_initial_observation(&mut self, env: &dyn RecordedEnv, obs: &[f32]) -> Result<()> {
        let step = env.steps();
        self.write(
            "/unidex/observation",
            step as u64 * step_ns(env),
            &json!({"step": step, "obs": obs}),
        )
    }

    /// Records the label of the coming control step `env.steps() + 1` on `/unidex/teacher_action`:
    /// the teacher's clean (clipped) action where the executed one on `/unidex/action` carries
    /// exploration noise (demonstrations with noise injection, Laskey et al. 2017).
    pub fn record_teacher_action(&mut self, env: &dyn RecordedEnv, action: &[f32]) -> Result<()> {
        let step = env.steps() + 1;
        let clipped: Vec<f32> = action.iter().map(|a| a.clamp(-1.0, 1.0)).collect();
        self.write(
            "/unidex/teacher_action",
            step as u64 * step_ns(env),
            &json!({"step": step, "action": clipped}),
        )
    }

    /// Records control step `env.steps()`: the applied (clipped) action, then the
    /// resulting observation, reward, transforms and state hash.
    pub fn record_step(
        &mut self,
        env: &GraspEnv,
        action: &[f32],
        result: &StepResult,
        obs: &[f32],
    ) -> Result<()> {
        let r = result.reward;
        let reward = json!({"reach": r.reach, "lift": r.lift, "moving": r.moving, "grip": r.grip, "action_rate": r.action_rate, "total": r.total, "success": result.success});
        self.record_step_of(env, action, reward, obs)?;
        self.write_points(env, env.steps() as u64 * step_ns(env))?;
        self.write_hash(env)
    }

    /// Records control step `env.steps()` of an FPM episode, like [`Self::record_step`]; the
    /// reward message holds the goal errors and every term of eqs. 5-8.
    pub fn record_fpm_step(
        &mut self,
        env: &FpmEnv,
        action: &[f32],
        result: &FpmStep,
        obs: &[f32],
    ) -> Result<()> {
        let r = &result.reward;
        let reward = json!({"position_error": r.errors.position, "rotation_error": r.errors.rotation, "joint_error": r.errors.joints, "normalized": r.normalized, "scale": r.scale, "distance": r.distance, "arm_penalty": r.arm_penalty, "total": r.total, "success": result.success, "off_table": result.off_table});
        self.record_step_of(env, action, reward, obs)?;
        self.write_hash(env)
    }

    /// The action, observation, reward (`reward`'s fields after `step`) and transforms of step
    /// `env.steps()`.
    fn record_step_of(
        &mut self,
        env: &dyn RecordedEnv,
        action: &[f32],
        reward: serde_json::Value,
        obs: &[f32],
    ) -> Result<()> {
        let step = env.steps();
        let ns = step as u64 * step_ns(env);
        let clipped: Vec<f32> = action.iter().map(|a| a.clamp(-1.0, 1.0)).collect();
        self.write(
            "/unidex/action",
            ns,
            &json!({"step": step, "action": clipped}),
        )?;
        self.write(
            "/unidex/observation",
            ns,
            &json!({"step": step, "obs": obs}),
        )?;
        let mut msg = json!({ "step": step });
        if let (Some(m), serde_json::Value::Object(r)) = (msg.as_object_mut(), reward) {
            m.extend(r);
        }
        self.write("/unidex/reward", ns, &msg)?;
        self.write("/tf", ns, &foxglove::frame_transforms(env, ns))
    }

    fn write_hash(&mut self, env: &dyn RecordedEnv) -> Result<()> {
        let step = env.steps();
        self.write(
            "/unidex/state_hash",
            step as u64 * step_ns(env),
            &json!({"step": step, "hash": hex(&env.state_hash())}),
        )
    }

    /// Finishes the file and renames it into place.
    pub fn finish(mut self) -> Result<()> {
        self.writer.finish().map_err(|e| SimError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
            complete_steps: 0,
        })?;
        drop(self.writer);
        std::fs::rename(&self.tmp, &self.path).map_err(|e| SimError::io(&self.path, e))
    }
}

/// Builds the header of an episode on `env`'s current task.
pub fn header_for(
    env: &GraspEnv,
    seed: u64,
    object: &crate::task::TaskObject,
    urdf_text: &str,
    policy: &str,
) -> EpisodeHeader {
    let config = toml::to_string(env.config()).expect("config serialises to TOML");
    let mut h = header_of(config, seed, object, urdf_text, policy);
    h.task = Some(env.task().expect("reset first"));
    h
}

/// Builds the header of an FPM episode on `env` (reset with `seed` on `object`); `urdf_texts` are
/// the hand's and the arm's URDF texts the rig was built from.
pub fn fpm_header_for(
    env: &FpmEnv,
    seed: u64,
    object: &crate::task::TaskObject,
    urdf_texts: [&str; 2],
    policy: &str,
) -> EpisodeHeader {
    let [hand_urdf, arm_urdf] = urdf_texts;
    let config = toml::to_string(env.config()).expect("config serialises to TOML");
    let mut h = header_of(config, seed, object, hand_urdf, policy);
    h.fpm = Some(FpmEpisode {
        goal: env.goal(),
        arm_urdf_hash: sha256_hex(arm_urdf),
    });
    h
}

fn sha256_hex(text: &str) -> String {
    use sha2::Digest;
    hex(&sha2::Sha256::digest(text.as_bytes()))
}

/// The fields every task's header has; `task` and `fpm` unset.
fn header_of(
    config_toml: String,
    seed: u64,
    object: &crate::task::TaskObject,
    hand_urdf: &str,
    policy: &str,
) -> EpisodeHeader {
    EpisodeHeader {
        format_version: super::header::LOG_FORMAT_VERSION,
        config_toml,
        seed,
        task: None,
        object_name: object.name.clone(),
        object_category: object.category.clone(),
        object_shape: object.description.clone(),
        object_mass: object.mass,
        object_friction: object.friction,
        object_hash: hex(&object.content_hash),
        urdf_hash: sha256_hex(hand_urdf),
        policy: policy.into(),
        fpm: None,
    }
}
