//! Saving and loading network parameters and Adam state as safetensors.

use super::{Adam, Parameters, Tensor};
use crate::safetensors_bytes::{serialize_sorted, SafetensorsFile};
use crate::{Result, TrainError};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::BTreeMap;
use std::path::Path;

/// The `format` metadata value of every file this module writes.
pub const CHECKPOINT_FORMAT: &str = "unidex-nn";
/// The current `format_version`; loading any other version is an error.
pub const CHECKPOINT_VERSION: u32 = 1;

/// What a checkpoint says about itself, besides its tensors.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointMeta {
    /// The file's format version ([`CHECKPOINT_VERSION`]).
    pub format_version: u32,
    /// The JSON config that made the network, as written by [`save_checkpoint`].
    pub config: String,
    /// The CPU SIMD level the weights were computed with (`avx512f`, `avx2`, `neon`, …); training is
    /// bit-reproducible only on the same level.
    pub cpu_features: String,
    /// The thread count the run used.
    pub threads: usize,
}

/// The SIMD level faer dispatches to on this CPU, as recorded in checkpoints.
pub fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86_64+avx512f".into();
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "x86_64+avx2+fma".into();
        }
        "x86_64".into()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.into()
    }
}

fn to_bytes(t: &Tensor) -> Vec<u8> {
    t.as_slice().iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Writes every parameter of `model` (as `model.<name>`), the Adam moments (`adam.m.<name>`,
/// `adam.v.<name>`) and hyper-parameters when `adam` is given, and the metadata `format`, `format_version`,
/// `config` (the JSON serialisation of `config`), `cpu_features` and `threads`, to `path`.
///
/// The file is written to `.<file name>.tmp` beside `path`, flushed to disk and renamed over `path`, so a
/// crash leaves either the old file or the new one, never half of one.
pub fn save_checkpoint(
    path: &Path,
    model: &dyn Parameters,
    adam: Option<&Adam>,
    config: &impl serde::Serialize,
    threads: usize,
) -> Result<()> {
    let io = |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut owned: Vec<(String, [usize; 2], Vec<u8>)> = Vec::new();
    model.visit_params("model", &mut |name, p| {
        owned.push((name.to_string(), p.value.shape(), to_bytes(&p.value)))
    });
    let mut meta = BTreeMap::new();
    meta.insert("format".to_string(), CHECKPOINT_FORMAT.to_string());
    meta.insert("format_version".to_string(), CHECKPOINT_VERSION.to_string());
    let config = serde_json::to_string(config).map_err(|e| TrainError::CheckpointMismatch {
        path: path.to_path_buf(),
        what: format!("config does not serialise to JSON: {e}"),
    })?;
    meta.insert("config".to_string(), config);
    meta.insert("cpu_features".to_string(), cpu_features());
    meta.insert("threads".to_string(), threads.to_string());
    if let Some(adam) = adam {
        let hyper = serde_json::json!({
            "step": adam.step, "lr": adam.lr, "beta1": adam.beta1, "beta2": adam.beta2, "eps": adam.eps,
            "max_grad_norm": adam.max_grad_norm,
        });
        meta.insert("adam".to_string(), hyper.to_string());
        for (name, m, v) in &adam.state {
            owned.push((format!("adam.m.{name}"), m.shape(), to_bytes(m)));
            owned.push((format!("adam.v.{name}"), v.shape(), to_bytes(v)));
        }
    }
    let views = owned
        .iter()
        .map(|(name, shape, bytes)| {
            let view = TensorView::new(Dtype::F32, shape.to_vec(), bytes)
                .expect("byte length matches the shape");
            (name.clone(), view)
        })
        .collect::<Vec<_>>();
    let bytes = serialize_sorted(views, &meta).map_err(|e| TrainError::CorruptCheckpoint {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = path.with_file_name(format!(".{file_name}.tmp"));
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp).map_err(|source| TrainError::Io {
            path: tmp.clone(),
            source,
        })?;
        f.write_all(&bytes)
            .and_then(|_| f.sync_all())
            .map_err(|source| TrainError::Io {
                path: tmp.clone(),
                source,
            })?;
    }
    std::fs::rename(&tmp, path).map_err(io)
}

fn read_tensor(st: &SafeTensors<'_>, path: &Path, name: &str, into: &mut Tensor) -> Result<()> {
    let mismatch = |what: String| TrainError::CheckpointMismatch {
        path: path.to_path_buf(),
        what,
    };
    let view = st
        .tensor(name)
        .map_err(|_| mismatch(format!("tensor {name} is missing")))?;
    if view.dtype() != Dtype::F32 {
        return Err(mismatch(format!(
            "tensor {name} has dtype {:?}, expected F32",
            view.dtype()
        )));
    }
    if view.shape() != into.shape() {
        return Err(mismatch(format!(
            "tensor {name} has shape {:?}, expected {:?}",
            view.shape(),
            into.shape()
        )));
    }
    for (v, b) in into
        .as_mut_slice()
        .iter_mut()
        .zip(view.data().chunks_exact(4))
    {
        *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    Ok(())
}

/// Loads a file written by [`save_checkpoint`] into `model` (and `adam`, when given), whose structure must
/// match the file exactly: every parameter present with the same shape, no extra tensors. Returns the
/// file's metadata.
///
/// Errors name the file and the offending tensor or field: [`TrainError::Io`] if it cannot be read,
/// [`TrainError::CorruptCheckpoint`] if it is truncated or not safetensors, [`TrainError::CheckpointMismatch`] for a
/// wrong format or version, a missing, extra or wrongly shaped tensor, or missing Adam state.
pub fn load_checkpoint(
    path: &Path,
    model: &mut dyn Parameters,
    adam: Option<&mut Adam>,
) -> Result<CheckpointMeta> {
    let file = SafetensorsFile::read(path)?;
    let st = file.tensors()?;
    let mismatch = |what: String| file.mismatch(what);
    let field = |key: &str| file.field(key);
    if field("format")? != CHECKPOINT_FORMAT {
        return Err(mismatch(format!(
            "format is {:?}, expected {CHECKPOINT_FORMAT:?}",
            field("format")?
        )));
    }
    let version: u32 = field("format_version")?
        .parse()
        .map_err(|_| mismatch("format_version is not a number".into()))?;
    if version != CHECKPOINT_VERSION {
        return Err(mismatch(format!(
            "format_version is {version}, this build reads {CHECKPOINT_VERSION}"
        )));
    }
    let threads = field("threads")?
        .parse()
        .map_err(|_| mismatch("threads is not a number".into()))?;
    let info = CheckpointMeta {
        format_version: version,
        config: field("config")?.to_string(),
        cpu_features: field("cpu_features")?.to_string(),
        threads,
    };

    let mut expected: Vec<String> = Vec::new();
    let mut result = Ok(());
    model.visit_params_mut("model", &mut |name, p| {
        expected.push(name.to_string());
        if result.is_ok() {
            result = read_tensor(&st, path, name, &mut p.value);
        }
    });
    result?;
    let adam_loaded = adam.is_some();
    if let Some(adam) = adam {
        let hyper: serde_json::Value = serde_json::from_str(field("adam")?)
            .map_err(|e| mismatch(format!("metadata field adam is not JSON: {e}")))?;
        let num = |key: &str| {
            hyper
                .get(key)
                .and_then(|v| v.as_f64())
                .ok_or_else(|| mismatch(format!("adam.{key} is missing")))
        };
        let step = num("step")? as u64;
        let (lr, beta1, beta2, eps) = (
            num("lr")? as f32,
            num("beta1")?,
            num("beta2")?,
            num("eps")? as f32,
        );
        let max_grad_norm = hyper
            .get("max_grad_norm")
            .and_then(|v| v.as_f64())
            .map(|v| v as f32);
        let mut state = Vec::new();
        if step > 0 {
            let mut result = Ok(());
            model.visit_params("", &mut |name, p| {
                let [r, c] = p.value.shape();
                let (mut m, mut v) = (Tensor::zeros(r, c), Tensor::zeros(r, c));
                let (mn, vn) = (format!("adam.m.{name}"), format!("adam.v.{name}"));
                if result.is_ok() {
                    result = read_tensor(&st, path, &mn, &mut m)
                        .and_then(|_| read_tensor(&st, path, &vn, &mut v));
                }
                expected.push(mn);
                expected.push(vn);
                state.push((name.to_string(), m, v));
            });
            result?;
        }
        *adam = Adam {
            lr,
            beta1,
            beta2,
            eps,
            max_grad_norm,
            // A hyper-parameter of the run's config, not optimiser state: kept as the caller set it.
            weight_decay: adam.weight_decay,
            step,
            state,
        };
    }
    let expected: std::collections::BTreeSet<String> = expected.into_iter().collect();
    let mut names = st.names();
    names.sort_unstable();
    // A model-only load may ignore the optimiser state in a full checkpoint; nothing else may be left over.
    let ignorable = |n: &str| !adam_loaded && n.starts_with("adam.");
    if let Some(extra) = names
        .iter()
        .find(|n| !expected.contains(**n) && !ignorable(n))
    {
        return Err(mismatch(format!(
            "tensor {extra} is not a parameter of this network"
        )));
    }
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Init, Layer, Mlp, Par};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn trained() -> (Mlp, Adam) {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut mlp = Mlp::new(3, &[5], 2, Init::Orthogonal { gain: 0.01 }, &mut rng);
        let mut adam = Adam::new(1e-2);
        let x = crate::nn::gradcheck::random(4, 3, &mut rng);
        let dy = crate::nn::gradcheck::random(4, 2, &mut rng);
        for _ in 0..2 {
            mlp.forward(&x, Par::Seq);
            mlp.zero_grad();
            mlp.backward(&dy, Par::Seq);
            adam.step(&mut mlp);
        }
        (mlp, adam)
    }

    fn values(p: &dyn Parameters) -> Vec<u32> {
        let mut v = Vec::new();
        p.visit_params("", &mut |_, p| {
            v.extend(p.value.as_slice().iter().map(|x| x.to_bits()))
        });
        v
    }

    #[test]
    fn checkpoint_round_trip_restores_weights_adam_state_and_config() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ckpt.safetensors");
        let (mlp, adam) = trained();
        let config = serde_json::json!({"hidden": [5], "lr": 0.01});
        save_checkpoint(&path, &mlp, Some(&adam), &config, 2).unwrap();
        assert!(
            !dir.path().join(".ckpt.safetensors.tmp").exists(),
            "temporary file left behind"
        );

        let mut fresh = Mlp::new(
            3,
            &[5],
            2,
            Init::Uniform,
            &mut ChaCha8Rng::seed_from_u64(99),
        );
        let mut fresh_adam = Adam::new(0.5);
        let meta = load_checkpoint(&path, &mut fresh, Some(&mut fresh_adam)).unwrap();
        assert_eq!(values(&fresh), values(&mlp));
        assert_eq!(fresh_adam, adam);
        assert_eq!(meta.format_version, CHECKPOINT_VERSION);
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&meta.config).unwrap(),
            config
        );
        assert_eq!(meta.threads, 2);
        assert_eq!(meta.cpu_features, cpu_features());

        // A model-only load of the same file ignores the optimiser state.
        let mut model_only = Mlp::new(
            3,
            &[5],
            2,
            Init::Uniform,
            &mut ChaCha8Rng::seed_from_u64(98),
        );
        load_checkpoint(&path, &mut model_only, None).unwrap();
        assert_eq!(values(&model_only), values(&mlp));
    }

    #[test]
    fn truncated_or_garbage_checkpoint_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.safetensors");
        let (mlp, adam) = trained();
        save_checkpoint(&path, &mlp, Some(&adam), &"cfg", 1).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let mut target = mlp.clone();
        for broken in [
            bytes[..bytes.len() - 7].to_vec(),
            bytes[..5].to_vec(),
            b"not a checkpoint at all".to_vec(),
        ] {
            std::fs::write(&path, &broken).unwrap();
            let err = load_checkpoint(&path, &mut target, None).unwrap_err();
            assert!(matches!(err, TrainError::CorruptCheckpoint { .. }), "{err}");
            assert!(
                err.to_string().contains("bad.safetensors"),
                "error does not name the file: {err}"
            );
        }
        let missing = dir.path().join("missing.safetensors");
        let err = load_checkpoint(&missing, &mut target, None).unwrap_err();
        assert!(
            matches!(err, TrainError::Io { .. }) && err.to_string().contains("missing.safetensors"),
            "{err}"
        );
    }

    #[test]
    fn checkpoint_of_another_network_names_the_tensor() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("other.safetensors");
        let (mlp, _) = trained();
        save_checkpoint(&path, &mlp, None, &"cfg", 1).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut wider = Mlp::new(3, &[6], 2, Init::Uniform, &mut rng);
        let err = load_checkpoint(&path, &mut wider, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("model.layers.0.weight")
                && err.contains("[3, 5]")
                && err.contains("other.safetensors"),
            "{err}"
        );
        let mut deeper = Mlp::new(3, &[5, 5], 2, Init::Uniform, &mut rng);
        let err = load_checkpoint(&path, &mut deeper, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("model.layers.1.weight"), "{err}");
        let mut shallower = Mlp::new(3, &[], 2, Init::Uniform, &mut rng);
        let err = load_checkpoint(&path, &mut shallower, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("shape") || err.contains("not a parameter"),
            "{err}"
        );
        // Asking for Adam state that was never saved.
        let mut same = mlp.clone();
        let err = load_checkpoint(&path, &mut same, Some(&mut Adam::new(1.0)))
            .unwrap_err()
            .to_string();
        assert!(err.contains("adam"), "{err}");
    }

    #[test]
    fn checkpoint_with_another_format_version_is_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("future.safetensors");
        let bytes = 0f32.to_le_bytes();
        let view = TensorView::new(Dtype::F32, vec![1, 1], &bytes).unwrap();
        let meta: std::collections::HashMap<String, String> = [
            ("format", CHECKPOINT_FORMAT),
            ("format_version", "2"),
            ("config", "{}"),
            ("cpu_features", "x"),
            ("threads", "1"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
        std::fs::write(
            &path,
            safetensors::tensor::serialize([("model.w", view)], Some(meta)).unwrap(),
        )
        .unwrap();
        let (mut mlp, _) = trained();
        let err = load_checkpoint(&path, &mut mlp, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("format_version is 2") && err.contains("future.safetensors"),
            "{err}"
        );
    }
}
