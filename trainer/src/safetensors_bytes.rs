//! safetensors files with a canonical header, so equal content gives equal bytes.
//!
//! `safetensors::tensor::serialize` sorts the tensors (by dtype alignment, then name) but writes
//! the `__metadata__` map in `HashMap` order, which differs from process to process. Every
//! safetensors file the trainer writes goes through [`serialize_sorted`], which writes the
//! metadata with its keys in byte order, so two runs of one config and seed give files with the
//! same SHA-256.

use safetensors::tensor::View;
use safetensors::{SafeTensorError, SafeTensors};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::{Result, TrainError};

/// A safetensors file read from disk with its string metadata, for loaders whose every error
/// names the file.
pub(crate) struct SafetensorsFile {
    path: PathBuf,
    bytes: Vec<u8>,
    /// The `__metadata__` map (empty when the file has none).
    pub(crate) meta: BTreeMap<String, String>,
}

impl SafetensorsFile {
    /// Reads `path` and parses its header.
    pub(crate) fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| TrainError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut file = SafetensorsFile {
            path: path.to_path_buf(),
            bytes,
            meta: BTreeMap::new(),
        };
        let (_, header) =
            SafeTensors::read_metadata(&file.bytes).map_err(|e| file.corrupt(e.to_string()))?;
        file.meta = header
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect();
        Ok(file)
    }

    /// The tensors (validated offsets and shapes).
    pub(crate) fn tensors(&self) -> Result<SafeTensors<'_>> {
        SafeTensors::deserialize(&self.bytes).map_err(|e| self.corrupt(e.to_string()))
    }

    /// Metadata field `key`, or an error naming it.
    pub(crate) fn field(&self, key: &str) -> Result<&str> {
        self.meta
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| self.mismatch(format!("metadata field {key} is missing")))
    }

    /// The file is not valid safetensors.
    pub(crate) fn corrupt(&self, reason: String) -> TrainError {
        TrainError::CorruptCheckpoint {
            path: self.path.clone(),
            reason,
        }
    }

    /// The file is valid but not what the loader expects.
    pub(crate) fn mismatch(&self, what: String) -> TrainError {
        TrainError::CheckpointMismatch {
            path: self.path.clone(),
            what,
        }
    }
}

/// Bytes of a safetensors file holding `tensors` and the string metadata `meta`, with the
/// metadata keys in sorted order and the header padded with spaces to a multiple of 8 bytes (as
/// the format requires). Readers see exactly what `safetensors::tensor::serialize` would give.
///
/// # Errors
/// What `safetensors::tensor::serialize` reports (e.g. a tensor whose bytes do not match its
/// shape).
pub(crate) fn serialize_sorted<S, V, I>(
    tensors: I,
    meta: &BTreeMap<String, String>,
) -> std::result::Result<Vec<u8>, SafeTensorError>
where
    S: AsRef<str> + Ord + std::fmt::Display,
    V: View,
    I: IntoIterator<Item = (S, V)>,
{
    // Without metadata the library's header is already canonical: `{"name":{...},...}` in
    // sorted tensor order.
    let plain = safetensors::tensor::serialize(tensors, None)?;
    let header_len = u64::from_le_bytes(plain[..8].try_into().expect("8 bytes")) as usize;
    let header = std::str::from_utf8(&plain[8..8 + header_len])
        .expect("safetensors writes a UTF-8 header")
        .trim_end_matches(' ');
    let body = &header[1..header.len() - 1]; // inside the outer braces
    let meta_json = serde_json::to_string(meta).expect("a string map serialises");
    let mut canonical = String::with_capacity(header.len() + meta_json.len() + 20);
    canonical.push_str("{\"__metadata__\":");
    canonical.push_str(&meta_json);
    if !body.is_empty() {
        canonical.push(',');
        canonical.push_str(body);
    }
    canonical.push('}');
    while !canonical.len().is_multiple_of(8) {
        canonical.push(' ');
    }
    let data = &plain[8 + header_len..];
    let mut out = Vec::with_capacity(8 + canonical.len() + data.len());
    out.extend_from_slice(&(canonical.len() as u64).to_le_bytes());
    out.extend_from_slice(canonical.as_bytes());
    out.extend_from_slice(data);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::tensor::{Dtype, SafeTensors, TensorView};

    fn meta(pairs: &[(&str, &str)]) -> BTreeMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn header_is_sorted_aligned_and_reads_back() {
        let a: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let b: Vec<u8> = [5.0f32].iter().flat_map(|v| v.to_le_bytes()).collect();
        let views = || {
            [
                ("w", TensorView::new(Dtype::F32, vec![2, 2], &a).unwrap()),
                ("b", TensorView::new(Dtype::F32, vec![1], &b).unwrap()),
            ]
        };
        let m = meta(&[("zeta", "1"), ("alpha", "x\"y"), ("mid", "")]);
        let bytes = serialize_sorted(views(), &m).unwrap();
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
        assert!(header.starts_with(r#"{"__metadata__":{"alpha":"x\"y","mid":"","zeta":"1"},"#));
        let st = SafeTensors::deserialize(&bytes).unwrap();
        assert_eq!(st.tensor("w").unwrap().data(), &a[..]);
        assert_eq!(st.tensor("b").unwrap().data(), &b[..]);
        let (_, md) = SafeTensors::read_metadata(&bytes).unwrap();
        let read: BTreeMap<String, String> = md.metadata().clone().unwrap().into_iter().collect();
        assert_eq!(read, m);
    }

    #[test]
    fn no_tensors_still_valid() {
        let bytes =
            serialize_sorted(Vec::<(&str, TensorView)>::new(), &meta(&[("k", "v")])).unwrap();
        let (_, md) = SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!(md.metadata().as_ref().unwrap()["k"], "v");
    }
}
