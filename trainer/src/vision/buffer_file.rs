//! The vision DAgger buffer as a checkpoint file, so a resumed distillation trains on the same
//! samples. Safetensors, F32: `robot [n, ROBOT_DIM]`, `robot_points [n·rp, 4]`, `object_points
//! [n·op, 4]`, `scene_points [n·sp, 4]` (the packed point sets of the n samples in slot order),
//! `labels [n, ACTION_DIM]` and `returns [n, 1]` (NaN for a sample whose return window is open);
//! the capacity, the FIFO position and the count of samples ever pushed in the metadata. Every bit
//! round-trips.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use unidex_sim::observation::ACTION_DIM;

use super::dagger::VisionDaggerBuffer;
use super::input::{VisionBatch, POINT_CHANNELS, ROBOT_DIM};
use crate::nn::Tensor;
use crate::safetensors_bytes::{serialize_sorted, SafetensorsFile};
use crate::train::run_dir::write_atomic;
use crate::{Result, TrainError};

/// The `format` metadata value of a vision buffer file.
pub const VISION_BUFFER_FORMAT: &str = "unidex-vision-buffer";
/// Its version; other versions are refused.
pub const VISION_BUFFER_VERSION: u32 = 2;

const SETS: [&str; 3] = ["robot_points", "object_points", "scene_points"];

fn bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn view(rows: usize, cols: usize, data: &[u8]) -> TensorView<'_> {
    TensorView::new(Dtype::F32, vec![rows, cols], data).expect("byte length matches the shape")
}

fn set_of<'a>(b: &'a VisionBatch, name: &str) -> &'a Tensor {
    match name {
        "robot_points" => &b.robot_points,
        "object_points" => &b.object_points,
        _ => &b.scene_points,
    }
}

impl VisionDaggerBuffer {
    /// Writes every held sample, the capacity and the FIFO position to `path` (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        let n = self.samples.len();
        let concat = |get: &dyn Fn(&VisionBatch) -> &Tensor| -> Vec<u8> {
            let all: Vec<f32> = self
                .samples
                .iter()
                .flat_map(|(b, _)| get(b).as_slice().iter().copied())
                .collect();
            bytes(&all)
        };
        let robot = concat(&|b| &b.robot);
        let sets: Vec<Vec<u8>> = SETS.iter().map(|s| concat(&|b| set_of(b, s))).collect();
        let labels: Vec<f32> = self.samples.iter().flat_map(|(_, l)| *l).collect();
        let labels = bytes(&labels);
        let returns = bytes(&self.returns);
        let per = |name: &str| {
            self.samples
                .first()
                .map_or(0, |(b, _)| set_of(b, name).rows())
        };
        let mut tensors = vec![
            ("robot", view(n, ROBOT_DIM, &robot)),
            ("labels", view(n, ACTION_DIM, &labels)),
            ("returns", view(n, 1, &returns)),
        ];
        for (name, data) in SETS.iter().zip(&sets) {
            tensors.push((*name, view(n * per(name), POINT_CHANNELS, data)));
        }
        let meta = BTreeMap::from([
            ("format".to_string(), VISION_BUFFER_FORMAT.to_string()),
            (
                "format_version".to_string(),
                VISION_BUFFER_VERSION.to_string(),
            ),
            ("capacity".to_string(), self.capacity.to_string()),
            ("next".to_string(), self.next.to_string()),
            ("pushed".to_string(), self.pushed.to_string()),
        ]);
        let data = serialize_sorted(tensors, &meta).map_err(|e| TrainError::CorruptCheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        write_atomic(path, &data)
    }

    /// Reads a file written by [`VisionDaggerBuffer::save`] for a buffer of `capacity` samples whose
    /// point sets have `points = [robot, object, scene]` points each. Errors name the file and what
    /// is wrong.
    pub fn load(path: &Path, capacity: usize, points: [usize; 3]) -> Result<Self> {
        let file = SafetensorsFile::read(path)?;
        let st = file.tensors()?;
        let bad = |what: String| file.mismatch(what);
        let number = |k: &str| -> Result<usize> {
            file.field(k)?
                .parse()
                .map_err(|_| bad(format!("metadata field {k} is not a number")))
        };
        if file.field("format")? != VISION_BUFFER_FORMAT
            || number("format_version")? != VISION_BUFFER_VERSION as usize
        {
            return Err(bad(format!(
                "not a {VISION_BUFFER_FORMAT} file of version {VISION_BUFFER_VERSION}"
            )));
        }
        if number("capacity")? != capacity {
            return Err(bad(format!(
                "capacity {} but the config's dagger.buffer is {capacity}",
                number("capacity")?
            )));
        }
        let tensor = |name: &str, cols: usize| -> Result<Vec<f32>> {
            let v = st
                .tensor(name)
                .map_err(|_| bad(format!("tensor {name} is missing")))?;
            if v.dtype() != Dtype::F32 || v.shape().len() != 2 || v.shape()[1] != cols {
                return Err(bad(format!(
                    "tensor {name}: expected a 2-d F32 tensor of {cols} columns, got {:?} {:?}",
                    v.dtype(),
                    v.shape()
                )));
            }
            Ok(v.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect())
        };
        let robot = tensor("robot", ROBOT_DIM)?;
        let labels = tensor("labels", ACTION_DIM)?;
        let returns = tensor("returns", 1)?;
        let n = robot.len() / ROBOT_DIM;
        let next = number("next")?;
        let pushed = number("pushed")? as u64;
        let sets: Vec<Vec<f32>> = SETS
            .iter()
            .map(|s| tensor(s, POINT_CHANNELS))
            .collect::<Result<_>>()?;
        let sizes_ok = sets
            .iter()
            .zip(points)
            .all(|(v, p)| v.len() == n * p * POINT_CHANNELS);
        if n > capacity
            || labels.len() != n * ACTION_DIM
            || returns.len() != n
            || !sizes_ok
            || next >= capacity.max(1)
            || (pushed.min(capacity as u64)) != n as u64
            || pushed % capacity.max(1) as u64 != next as u64
        {
            return Err(bad(format!(
                "{n} samples with {} labels and {} returns, point sets of {:?} values for \
                 {points:?} points per sample, position {next} after {pushed} pushes in a buffer \
                 of {capacity}",
                labels.len() / ACTION_DIM,
                returns.len(),
                sets.iter().map(Vec::len).collect::<Vec<_>>()
            )));
        }
        let slice = |v: &[f32], i: usize, per: usize, cols: usize| {
            Tensor::from_vec(per, cols, v[i * per * cols..(i + 1) * per * cols].to_vec())
        };
        let samples = (0..n)
            .map(|i| {
                let batch = VisionBatch {
                    robot: slice(&robot, i, 1, ROBOT_DIM),
                    robot_points: slice(&sets[0], i, points[0], POINT_CHANNELS),
                    object_points: slice(&sets[1], i, points[1], POINT_CHANNELS),
                    scene_points: slice(&sets[2], i, points[2], POINT_CHANNELS),
                };
                let label: [f32; ACTION_DIM] = labels[i * ACTION_DIM..(i + 1) * ACTION_DIM]
                    .try_into()
                    .expect("ACTION_DIM values");
                (batch, label)
            })
            .collect();
        Ok(VisionDaggerBuffer {
            capacity,
            samples,
            returns,
            next,
            pushed,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(seed: f32, points: [usize; 3]) -> (VisionBatch, [f32; ACTION_DIM]) {
        let t = |rows: usize, cols: usize, k: f32| {
            Tensor::from_fn(rows, cols, |r, c| seed + k + (r * cols + c) as f32 * 1e-3)
        };
        let batch = VisionBatch {
            robot: t(1, ROBOT_DIM, 0.1),
            robot_points: t(points[0], POINT_CHANNELS, 0.2),
            object_points: t(points[1], POINT_CHANNELS, 0.3),
            scene_points: t(points[2], POINT_CHANNELS, 0.4),
        };
        let mut label = [0.0; ACTION_DIM];
        for (i, l) in label.iter_mut().enumerate() {
            *l = seed - i as f32 * 0.01;
        }
        (batch, label)
    }

    #[test]
    fn the_buffer_round_trips_bit_exactly_and_bad_files_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let points = [3, 2, 5];
        let buf = VisionDaggerBuffer {
            capacity: 4,
            samples: (0..4)
                .map(|i| sample(i as f32 + 0.123_456_7, points))
                .collect(),
            returns: vec![1.5, f32::NAN, -0.25, f32::NAN],
            next: 3,
            pushed: 7,
        };
        let path = dir.path().join("buffer.safetensors");
        buf.save(&path).unwrap();
        let back = VisionDaggerBuffer::load(&path, 4, points).unwrap();
        assert_eq!(back.capacity, 4);
        assert_eq!(back.next, 3);
        assert_eq!(back.pushed, 7);
        assert_eq!(
            back.returns.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
            buf.returns.iter().map(|r| r.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(back.samples.len(), 4);
        for ((a, la), (b, lb)) in buf.samples.iter().zip(&back.samples) {
            assert_eq!(a, b);
            assert_eq!(la.map(f32::to_bits), lb.map(f32::to_bits));
        }
        // An empty buffer (a checkpoint before the first sample) round-trips too.
        let empty = VisionDaggerBuffer::new(4);
        empty.save(&path).unwrap();
        assert!(VisionDaggerBuffer::load(&path, 4, points)
            .unwrap()
            .is_empty());

        buf.save(&path).unwrap();
        let err = VisionDaggerBuffer::load(&path, 8, points)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("capacity 4") && err.contains("buffer.safetensors"),
            "{err}"
        );
        let err = VisionDaggerBuffer::load(&path, 4, [3, 2, 6])
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("point sets"), "{err}");
        std::fs::write(&path, b"not safetensors").unwrap();
        let err = VisionDaggerBuffer::load(&path, 4, points)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("buffer.safetensors"), "{err}");
    }
}
