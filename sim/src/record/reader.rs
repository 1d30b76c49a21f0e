//! Reads an episode log back, tolerating (and reporting) truncation and corruption.

use std::path::Path;

use super::header::{EpisodeHeader, LOG_FORMAT_VERSION};
use super::record_fields::{OP_CHANNEL, OP_FOOTER, OP_MESSAGE, OP_METADATA};
use crate::error::{Result, SimError};

/// One recorded control step.
#[derive(Clone, Debug)]
pub struct LoggedStep {
    /// Control step number (1-based: the state after the action).
    pub step: usize,
    /// Applied action.
    pub action: Vec<f32>,
    /// State hash (hex) after the step.
    pub hash: String,
}

/// A whole episode log.
#[derive(Clone, Debug)]
pub struct EpisodeLog {
    /// Header metadata.
    pub header: EpisodeHeader,
    /// State hash (hex) at reset.
    pub initial_hash: String,
    /// Steps in order.
    pub steps: Vec<LoggedStep>,
    /// The observations on `/unidex/observation` by control step (0: at reset, `t`: after step
    /// `t`'s action); logs written before the reset observation was recorded lack step 0.
    pub observations: std::collections::BTreeMap<usize, Vec<f32>>,
    /// The teacher's clean actions on `/unidex/teacher_action` by control step (1-based, like
    /// [`LoggedStep::step`]); empty unless the episode was recorded with noise injection.
    pub teacher_actions: std::collections::BTreeMap<usize, Vec<f32>>,
}

impl EpisodeLog {
    /// Reads `path`. A truncated or corrupted file is an error that says how many
    /// complete steps could be read.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| SimError::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses log bytes; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut header: Option<EpisodeHeader> = None;
        let mut topics = std::collections::BTreeMap::new();
        let mut initial_hash = None;
        let mut steps: Vec<LoggedStep> = Vec::new();
        let mut pending_action: Option<(usize, Vec<f32>)> = None;
        let mut observations = std::collections::BTreeMap::new();
        let mut teacher_actions = std::collections::BTreeMap::new();
        let fail = |message: String, complete: usize| SimError::Mcap {
            path: path.to_path_buf(),
            message,
            complete_steps: complete,
        };
        let (good, problem) = super::scan::valid_prefix(bytes);
        if good == 0 {
            return Err(fail(
                format!("not an MCAP file: {}", problem.unwrap_or_default()),
                0,
            ));
        }
        // The sans-io reader with chunk CRCs checked *before* parsing their records and
        // a record length cap, so corrupted lengths cannot trigger huge allocations.
        let opts = mcap::sans_io::LinearReaderOptions::default()
            .with_skip_end_magic(problem.is_some())
            .with_prevalidate_chunk_crcs(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(good.max(1 << 16) * 256);
        let mut reader = mcap::sans_io::LinearReader::new_with_options(opts);
        let mut input = &bytes[..good];
        let mut saw_footer = false;
        while let Some(event) = reader.next_event() {
            let event = event
                .map_err(|e| fail(format!("truncated or corrupted MCAP: {e}"), steps.len()))?;
            let (opcode, data) = match event {
                mcap::sans_io::LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(input.len());
                    reader.insert(n).copy_from_slice(&input[..n]);
                    reader.notify_read(n);
                    input = &input[n..];
                    continue;
                }
                mcap::sans_io::LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            if ![OP_FOOTER, OP_CHANNEL, OP_MESSAGE, OP_METADATA].contains(&opcode) {
                continue; // not read: header, schemas, attachments, indexes and statistics
            }
            super::record_fields::check(opcode, data).map_err(|e| {
                fail(
                    format!("corrupted MCAP record (opcode {opcode:#04x}): {e}"),
                    steps.len(),
                )
            })?;
            let rec = mcap::parse_record(opcode, data)
                .map_err(|e| fail(format!("corrupted MCAP record: {e}"), steps.len()))?;
            match rec {
                mcap::records::Record::Metadata(m) if m.name == "unidex.episode" => {
                    let text = m.metadata.get("header").ok_or_else(|| {
                        fail("metadata `unidex.episode` lacks field `header`".into(), 0)
                    })?;
                    let h: EpisodeHeader = serde_json::from_str(text)
                        .map_err(|e| fail(format!("metadata `unidex.episode`.header: {e}"), 0))?;
                    if h.format_version != LOG_FORMAT_VERSION {
                        return Err(fail(
                            format!(
                                "log format version {} is not the supported {LOG_FORMAT_VERSION}",
                                h.format_version
                            ),
                            0,
                        ));
                    }
                    header = Some(h);
                }
                mcap::records::Record::Channel(c) => {
                    topics.insert(c.id, c.topic.clone());
                }
                mcap::records::Record::Message { header: mh, data } => {
                    let topic = topics.get(&mh.channel_id).map(String::as_str).unwrap_or("");
                    let v: serde_json::Value = match topic {
                        "/unidex/action"
                        | "/unidex/state_hash"
                        | "/unidex/observation"
                        | "/unidex/teacher_action" => serde_json::from_slice(&data)
                            .map_err(|e| fail(format!("message on {topic}: {e}"), steps.len()))?,
                        _ => continue,
                    };
                    let step = v["step"].as_u64().ok_or_else(|| {
                        fail(
                            format!("message on {topic}: field `step` missing"),
                            steps.len(),
                        )
                    })? as usize;
                    // A float array `field` of `len` values in this message.
                    let floats = |field: &str, len: usize| -> Result<Vec<f32>> {
                        let x: Vec<f32> =
                            serde_json::from_value(v[field].clone()).map_err(|e| {
                                fail(
                                    format!("{topic} step {step}: field `{field}`: {e}"),
                                    steps.len(),
                                )
                            })?;
                        if x.len() != len {
                            return Err(fail(
                                format!(
                                    "{topic} step {step}: expected {len} values, got {}",
                                    x.len()
                                ),
                                steps.len(),
                            ));
                        }
                        Ok(x)
                    };
                    let (obs_dim, action_dim) = header.as_ref().map_or(
                        (crate::observation::OBS_DIM, crate::observation::ACTION_DIM),
                        EpisodeHeader::dims,
                    );
                    if topic == "/unidex/observation" {
                        observations.insert(step, floats("obs", obs_dim)?);
                    } else if topic == "/unidex/teacher_action" {
                        teacher_actions.insert(step, floats("action", action_dim)?);
                    } else if topic == "/unidex/action" {
                        pending_action = Some((step, floats("action", action_dim)?));
                    } else {
                        let hash = v["hash"].as_str().ok_or_else(|| {
                            fail(
                                format!("/unidex/state_hash step {step}: field `hash` missing"),
                                steps.len(),
                            )
                        })?;
                        if step == 0 {
                            initial_hash = Some(hash.to_string());
                        } else {
                            match pending_action.take() {
                                Some((s, action)) if s == step && step == steps.len() + 1 => steps
                                    .push(LoggedStep {
                                        step,
                                        action,
                                        hash: hash.to_string(),
                                    }),
                                _ => {
                                    return Err(fail(
                                        format!(
                                            "state hash of step {step} does not follow its action"
                                        ),
                                        steps.len(),
                                    ))
                                }
                            }
                        }
                    }
                }
                mcap::records::Record::Footer(_) => saw_footer = true,
                _ => {}
            }
        }
        if let Some(p) = problem {
            return Err(fail(
                format!("truncated or corrupted MCAP: {p}"),
                steps.len(),
            ));
        }
        if !saw_footer {
            return Err(fail("truncated MCAP: no footer record".into(), steps.len()));
        }
        let header = header
            .ok_or_else(|| fail("no `unidex.episode` metadata record".into(), steps.len()))?;
        let initial_hash = initial_hash
            .ok_or_else(|| fail("no initial state hash (step 0)".into(), steps.len()))?;
        Ok(EpisodeLog {
            header,
            initial_hash,
            steps,
            observations,
            teacher_actions,
        })
    }
}
