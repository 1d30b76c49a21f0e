//! Canonical byte encoding fed into SHA-256 for content hashes.

use sha2::{Digest, Sha256};

/// Incremental canonical encoder: every value is written little-endian with a
/// fixed width, strings and sequences are length-prefixed, so distinct values
/// can never produce the same byte stream.
pub(crate) struct Canon(Sha256);

impl Canon {
    /// Starts an encoding under a domain-separation tag.
    pub(crate) fn new(domain: &str) -> Self {
        let mut c = Canon(Sha256::new());
        c.str(domain);
        c
    }

    pub(crate) fn u8(&mut self, v: u8) {
        self.0.update([v]);
    }

    pub(crate) fn u32(&mut self, v: u32) {
        self.0.update(v.to_le_bytes());
    }

    pub(crate) fn u64(&mut self, v: u64) {
        self.0.update(v.to_le_bytes());
    }

    /// Writes the IEEE bits; `-0.0` is normalised to `0.0`.
    pub(crate) fn f32(&mut self, v: f32) {
        let v = if v == 0.0 { 0.0 } else { v };
        self.0.update(v.to_bits().to_le_bytes());
    }

    pub(crate) fn f32s(&mut self, vs: &[f32]) {
        self.u64(vs.len() as u64);
        for &v in vs {
            self.f32(v);
        }
    }

    pub(crate) fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.0.update(s.as_bytes());
    }

    pub(crate) fn bytes(&mut self, b: &[u8]) {
        self.u64(b.len() as u64);
        self.0.update(b);
    }

    pub(crate) fn finish(self) -> [u8; 32] {
        self.0.finalize().into()
    }
}

/// Lower-case hexadecimal rendering of a hash.
pub fn to_hex(bytes: &[u8]) -> String {
    const HEX: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for &b in bytes {
        s.push(HEX[(b >> 4) as usize] as char);
        s.push(HEX[(b & 15) as usize] as char);
    }
    s
}
