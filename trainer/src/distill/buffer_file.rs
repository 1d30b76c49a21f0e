//! The DAgger buffer as a checkpoint file: the distillation stage saves it with the student between
//! episodes, so a resumed distillation continues with the same aggregated data. Safetensors: the
//! samples as F32 tensors `obs [capacity, obs_dim]`, `actions [capacity, act_dim]`, `returns
//! [capacity, 1]`, the FIFO position in the metadata; every bit round-trips.

use crate::safetensors_bytes::serialize_sorted;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::DaggerBuffer;
use crate::train::run_dir::write_atomic;
use crate::{Result, TrainError};

/// The `format` metadata value of a DAgger buffer file.
pub const DAGGER_BUFFER_FORMAT: &str = "unidex-dagger-buffer";
/// The current `format_version`; other versions are refused.
pub const DAGGER_BUFFER_VERSION: u32 = 1;

fn bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bad(path: &Path, what: String) -> TrainError {
    TrainError::CheckpointMismatch {
        path: path.to_path_buf(),
        what,
    }
}

impl DaggerBuffer {
    /// Writes the buffer (all `capacity` slots and the FIFO position) to `path`, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let (obs, act, ret) = (bytes(&self.obs), bytes(&self.actions), bytes(&self.returns));
        fn view(shape: Vec<usize>, data: &[u8]) -> TensorView<'_> {
            TensorView::new(Dtype::F32, shape, data).expect("byte length matches the shape")
        }
        let c = self.capacity;
        let tensors = [
            ("obs", view(vec![c, self.obs_dim], &obs)),
            ("actions", view(vec![c, self.act_dim], &act)),
            ("returns", view(vec![c, 1], &ret)),
        ];
        let meta = BTreeMap::from([
            ("format".to_string(), DAGGER_BUFFER_FORMAT.to_string()),
            (
                "format_version".to_string(),
                DAGGER_BUFFER_VERSION.to_string(),
            ),
            ("next".to_string(), self.next.to_string()),
            ("len".to_string(), self.len.to_string()),
        ]);
        let data = serialize_sorted(tensors, &meta).map_err(|e| TrainError::CorruptCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        write_atomic(path, &data)
    }

    /// Reads a file written by [`DaggerBuffer::save`]. Errors name the file and what is wrong.
    pub fn load(path: &Path) -> Result<Self> {
        let data = std::fs::read(path).map_err(|source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let corrupt = |e: safetensors::SafeTensorError| TrainError::CorruptCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let (_, header) = SafeTensors::read_metadata(&data).map_err(corrupt)?;
        let st = SafeTensors::deserialize(&data).map_err(corrupt)?;
        let empty = HashMap::new();
        let meta = header.metadata().as_ref().unwrap_or(&empty);
        let field = |k: &str| {
            meta.get(k)
                .ok_or_else(|| bad(path, format!("metadata field {k} is missing")))
        };
        let number = |k: &str| -> Result<usize> {
            field(k)?
                .parse()
                .map_err(|_| bad(path, format!("metadata field {k} is not a number")))
        };
        if field("format")? != DAGGER_BUFFER_FORMAT
            || number("format_version")? != DAGGER_BUFFER_VERSION as usize
        {
            return Err(bad(
                path,
                format!("not a {DAGGER_BUFFER_FORMAT} file of version {DAGGER_BUFFER_VERSION}"),
            ));
        }
        let tensor = |name: &str| -> Result<(Vec<usize>, Vec<f32>)> {
            let v = st
                .tensor(name)
                .map_err(|_| bad(path, format!("tensor {name} is missing")))?;
            if v.dtype() != Dtype::F32 || v.shape().len() != 2 {
                return Err(bad(path, format!("tensor {name} is not a 2-d F32 tensor")));
            }
            let values = v
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            Ok((v.shape().to_vec(), values))
        };
        let (os, obs) = tensor("obs")?;
        let (a_shape, actions) = tensor("actions")?;
        let (r_shape, returns) = tensor("returns")?;
        let capacity = os[0];
        let (next, len) = (number("next")?, number("len")?);
        if capacity == 0
            || a_shape[0] != capacity
            || r_shape != [capacity, 1]
            || next >= capacity
            || len > capacity
        {
            return Err(bad(
                path,
                format!(
                    "inconsistent shapes {os:?} {a_shape:?} {r_shape:?} or position {next}/{len}"
                ),
            ));
        }
        Ok(DaggerBuffer {
            capacity,
            obs_dim: os[1],
            act_dim: a_shape[1],
            obs,
            actions,
            returns,
            next,
            len,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(b: &DaggerBuffer) -> Vec<u32> {
        b.obs
            .iter()
            .chain(&b.actions)
            .chain(&b.returns)
            .map(|v| v.to_bits())
            .collect()
    }

    #[test]
    fn a_wrapped_buffer_round_trips_every_bit_and_its_fifo_position() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dagger.safetensors");
        let mut b = DaggerBuffer::new(5, 3, 2);
        for k in 0..7 {
            let x = k as f32 * 0.1 + 1e-38; // includes subnormal-adjacent values
            b.push(&[x, -x, f32::MIN_POSITIVE * k as f32], &[x * 3.0, 1.0], -x);
        }
        b.save(&path).unwrap();
        let mut back = DaggerBuffer::load(&path).unwrap();
        assert_eq!(bits(&back), bits(&b));
        assert_eq!((back.next, back.len, back.capacity), (2, 5, 5));
        // The next push replaces the same (oldest) slot in both.
        b.push(&[9.0; 3], &[9.0; 2], 9.0);
        back.push(&[9.0; 3], &[9.0; 2], 9.0);
        assert_eq!(bits(&back), bits(&b));
        let data = std::fs::read(&path).unwrap();
        std::fs::write(&path, &data[..data.len() / 2]).unwrap();
        let e = DaggerBuffer::load(&path).unwrap_err().to_string();
        assert!(e.contains("dagger.safetensors"), "{e}");
    }
}
