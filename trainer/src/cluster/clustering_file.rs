//! Saving and loading a [`Clustering`] in a run folder, as JSON (`*.json`, readable) or safetensors
//! (`*.safetensors`, centres as an F32 tensor). Both round-trip every bit of the centres; files are
//! written to a temporary name and renamed.

use super::geo_clustering::{ClusterMethod, Clustering, FitSummary, GeoClusteringConfig};
use crate::nn::Tensor;
use crate::safetensors_bytes::serialize_sorted;
use crate::train::run_dir::write_atomic;
use crate::{Result, TrainError};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::BTreeMap;
use std::path::Path;

/// The `format` field of every clustering file.
pub const CLUSTERING_FORMAT: &str = "unidex-clustering";
/// The current `format_version`; loading any other version is an error.
pub const CLUSTERING_VERSION: u32 = 1;

/// The JSON file, and the safetensors file's `clustering` metadata (there with `centres: []`).
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClusteringJson {
    format: String,
    format_version: u32,
    method: ClusterMethod,
    config: GeoClusteringConfig,
    dim: usize,
    /// `[N_clu][d]` (JSON); empty in the safetensors metadata, where the `centres` tensor holds them.
    centres: Vec<Vec<f32>>,
    categories: Vec<(u32, usize)>,
    fit: FitSummary,
}

enum Kind {
    Json,
    Safetensors,
}

fn kind(path: &Path) -> Result<Kind> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") => Ok(Kind::Json),
        Some("safetensors") => Ok(Kind::Safetensors),
        _ => Err(bad(
            path,
            "the name must end in .json or .safetensors".into(),
        )),
    }
}

fn bad(path: &Path, reason: String) -> TrainError {
    TrainError::BadClusterFile {
        path: path.to_path_buf(),
        reason,
    }
}

impl Clustering {
    /// Writes the clustering to `path` (`*.json` or `*.safetensors`), through `.<name>.tmp` and a rename.
    pub fn save(&self, path: &Path) -> Result<()> {
        let kind = kind(path)?;
        let mut file = ClusteringJson {
            format: CLUSTERING_FORMAT.into(),
            format_version: CLUSTERING_VERSION,
            method: self.method,
            config: self.config.clone(),
            dim: self.dim,
            centres: Vec::new(),
            categories: self.categories.clone(),
            fit: self.fit.clone(),
        };
        let bytes = match kind {
            Kind::Json => {
                file.centres = (0..self.centres.rows())
                    .map(|j| self.centres.row(j).to_vec())
                    .collect();
                let mut s = serde_json::to_string_pretty(&file)
                    .map_err(|e| bad(path, format!("does not serialise: {e}")))?;
                s.push('\n');
                s.into_bytes()
            }
            Kind::Safetensors => {
                let meta = serde_json::to_string(&file)
                    .map_err(|e| bad(path, format!("does not serialise: {e}")))?;
                let data: Vec<u8> = self
                    .centres
                    .as_slice()
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect();
                let view = TensorView::new(Dtype::F32, self.centres.shape().to_vec(), &data)
                    .expect("byte length matches the shape");
                let meta = BTreeMap::from([
                    ("format".to_string(), CLUSTERING_FORMAT.to_string()),
                    ("clustering".to_string(), meta),
                ]);
                serialize_sorted([("centres", view)], &meta)
                    .map_err(|e| bad(path, e.to_string()))?
            }
        };
        write_atomic(path, &bytes)
    }

    /// Reads a file written by [`Clustering::save`].
    ///
    /// Errors name the file: [`TrainError::Io`] if it cannot be read, [`TrainError::BadClusterFile`] if it is
    /// not valid JSON / safetensors, has another format or version, or its centres do not have the shape
    /// its method and configuration require.
    pub fn load(path: &Path) -> Result<Self> {
        let kind = kind(path)?;
        let bytes = std::fs::read(path).map_err(|source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let (file, centres) = match kind {
            Kind::Json => {
                let file: ClusteringJson =
                    serde_json::from_slice(&bytes).map_err(|e| bad(path, e.to_string()))?;
                check_header(path, &file)?;
                let d = file.dim;
                if let Some(j) = file.centres.iter().position(|c| c.len() != d) {
                    return Err(bad(path, format!("centre {j} is not a {d}-vector")));
                }
                let rows = file.centres.len();
                let data = file.centres.concat();
                (file, Tensor::from_vec(rows, d, data))
            }
            Kind::Safetensors => {
                let (_, header) =
                    SafeTensors::read_metadata(&bytes).map_err(|e| bad(path, e.to_string()))?;
                let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(path, e.to_string()))?;
                let meta = header
                    .metadata()
                    .as_ref()
                    .and_then(|m| m.get("clustering"))
                    .ok_or_else(|| bad(path, "metadata field clustering is missing".into()))?;
                let file: ClusteringJson = serde_json::from_str(meta)
                    .map_err(|e| bad(path, format!("metadata field clustering: {e}")))?;
                check_header(path, &file)?;
                let view = st
                    .tensor("centres")
                    .map_err(|_| bad(path, "tensor centres is missing".into()))?;
                let shape = view.shape();
                if view.dtype() != Dtype::F32 || shape.len() != 2 || shape[1] != file.dim {
                    return Err(bad(
                        path,
                        format!(
                            "tensor centres is {:?} {shape:?}, expected F32 [k, {}]",
                            view.dtype(),
                            file.dim
                        ),
                    ));
                }
                let data = view
                    .data()
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                let centres = Tensor::from_vec(shape[0], shape[1], data);
                (file, centres)
            }
        };
        let k = file.config.n_clusters;
        let want = if file.method == ClusterMethod::Geo {
            k
        } else {
            0
        };
        if centres.rows() != want {
            return Err(bad(
                path,
                format!(
                    "{} centres for a {:?} clustering of {k} clusters",
                    centres.rows(),
                    file.method
                ),
            ));
        }
        if centres.as_slice().iter().any(|v| !v.is_finite()) {
            return Err(bad(path, "a centre holds a non-finite value".into()));
        }
        let sorted = file.categories.windows(2).all(|w| w[0].0 < w[1].0);
        if !sorted || file.categories.iter().any(|&(_, c)| c >= k) {
            return Err(bad(
                path,
                "categories must be sorted by id with clusters below n_clusters".into(),
            ));
        }
        Ok(Self {
            method: file.method,
            config: file.config,
            dim: file.dim,
            centres,
            categories: file.categories,
            fit: file.fit,
        })
    }
}

fn check_header(path: &Path, file: &ClusteringJson) -> Result<()> {
    if file.format != CLUSTERING_FORMAT {
        return Err(bad(
            path,
            format!(
                "format is {:?}, expected {CLUSTERING_FORMAT:?}",
                file.format
            ),
        ));
    }
    if file.format_version != CLUSTERING_VERSION {
        return Err(bad(
            path,
            format!(
                "format_version is {}, expected {CLUSTERING_VERSION}",
                file.format_version
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A Geo clustering whose centres are arbitrary finite f32 bit patterns (every exponent, subnormals),
    /// the hardest case for a text round trip.
    fn arbitrary_geo() -> Clustering {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (k, d) = (20, 64);
        let data = (0..k * d)
            .map(|_| loop {
                let v = f32::from_bits(rng.random::<u32>());
                if v.is_finite() {
                    break v;
                }
            })
            .collect();
        Clustering {
            method: ClusterMethod::Geo,
            config: GeoClusteringConfig::default(),
            dim: d,
            centres: Tensor::from_vec(k, d, data),
            categories: Vec::new(),
            fit: FitSummary {
                sizes: (0..k).collect(),
                inertia: 1234.5678,
                iterations: 17,
                converged: true,
            },
        }
    }

    fn bits(c: &Clustering) -> Vec<u32> {
        c.centres.as_slice().iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn save_load_round_trips_every_bit_in_both_formats() {
        let dir = tempfile::tempdir().unwrap();
        let c = arbitrary_geo();
        for name in ["clusters.json", "clusters.safetensors"] {
            let path = dir.path().join(name);
            c.save(&path).unwrap();
            assert!(!dir.path().join(format!(".{name}.tmp")).exists());
            let back = Clustering::load(&path).unwrap();
            assert_eq!(bits(&back), bits(&c), "{name}");
            assert_eq!(back.fit, c.fit);
            assert_eq!(back.config, c.config);
            assert_eq!(back.method, c.method);
        }
        let cats = Clustering::category_label(
            &[5, 1, 9, 7],
            &GeoClusteringConfig {
                n_clusters: 2,
                ..Default::default()
            },
        )
        .unwrap()
        .0;
        let path = dir.path().join("cats.safetensors");
        cats.save(&path).unwrap();
        assert_eq!(Clustering::load(&path).unwrap(), cats);
    }

    #[test]
    fn corrupt_or_foreign_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let c = arbitrary_geo();
        for name in ["c.json", "c.safetensors"] {
            let path = dir.path().join(name);
            c.save(&path).unwrap();
            let bytes = std::fs::read(&path).unwrap();
            std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
            let err = Clustering::load(&path).unwrap_err();
            assert!(matches!(err, TrainError::BadClusterFile { .. }), "{err}");
            assert!(err.to_string().contains(name), "{err}");
        }
        // Valid JSON of the wrong version, and one centre too few.
        let path = dir.path().join("v.json");
        c.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(
            &path,
            text.replace("\"format_version\": 1", "\"format_version\": 9"),
        )
        .unwrap();
        let err = Clustering::load(&path).unwrap_err().to_string();
        assert!(
            err.contains("v.json") && err.contains("format_version is 9"),
            "{err}"
        );
        let mut short = c.clone();
        short.centres = Tensor::zeros(19, 64);
        short.save(&path).unwrap();
        let err = Clustering::load(&path).unwrap_err().to_string();
        assert!(err.contains("19 centres"), "{err}");
        let missing = dir.path().join("none.json");
        let err = Clustering::load(&missing).unwrap_err();
        assert!(matches!(err, TrainError::Io { .. }) && err.to_string().contains("none.json"));
        assert!(Clustering::load(&dir.path().join("c.txt")).is_err());
    }
}
