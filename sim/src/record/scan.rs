//! A bounds-checked scan of MCAP's top-level records before the mcap crate parses
//! them: the crate trusts length fields and would try to allocate whatever a
//! corrupted length says. The scan finds the longest prefix of whole, plausible
//! records, so a truncated or corrupted file is read up to its damage.

/// MCAP magic bytes.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode of a chunk record.
const OP_CHUNK: u8 = 0x06;
/// Largest uncompressed chunk accepted (bytes).
const MAX_CHUNK: u64 = 1 << 30;

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at + 8)
        .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes(s.try_into().expect("4 bytes")))
}

/// Checks a chunk body: its declared sizes must fit and its CRC must be set.
fn chunk_ok(body: &[u8]) -> Result<(), String> {
    let uncompressed = u64_at(body, 16).ok_or("chunk header too short")?;
    let crc = u32_at(body, 24).ok_or("chunk header too short")?;
    let clen = u32_at(body, 28).ok_or("chunk header too short")? as usize;
    let rec_at = 32 + clen;
    let rlen = u64_at(body, rec_at).ok_or("chunk compression field out of bounds")?;
    if rlen != (body.len() - rec_at - 8) as u64 {
        return Err("chunk records length does not match the record".into());
    }
    if uncompressed > MAX_CHUNK || uncompressed > rlen.saturating_mul(256).saturating_add(1 << 20) {
        return Err(format!(
            "implausible uncompressed chunk size {uncompressed}"
        ));
    }
    if crc == 0 {
        return Err("chunk without CRC".into());
    }
    Ok(())
}

/// Returns the length of the longest prefix made of whole, plausible records
/// (ending right after the last good record), and the problem found after it.
pub fn valid_prefix(b: &[u8]) -> (usize, Option<String>) {
    if b.len() < MAGIC.len() || &b[..8] != MAGIC {
        return (0, Some("missing MCAP magic".into()));
    }
    let mut at = 8;
    loop {
        if at == b.len() {
            return (at, Some("file ends without the closing magic".into()));
        }
        if b.len() - at == 8 && &b[at..] == MAGIC {
            return (b.len(), None);
        }
        let Some(op) = b.get(at).copied() else {
            return (at, Some("truncated record".into()));
        };
        let Some(len) = u64_at(b, at + 1) else {
            return (at, Some("truncated record header".into()));
        };
        let end = (at as u64).saturating_add(9).saturating_add(len);
        if end > b.len() as u64 {
            return (
                at,
                Some(format!("record at byte {at} runs past the end of the file")),
            );
        }
        let body = &b[at + 9..end as usize];
        if op == OP_CHUNK {
            if let Err(e) = chunk_ok(body) {
                return (at, Some(format!("chunk at byte {at}: {e}")));
            }
        }
        at = end as usize;
    }
}
