//! Bounds checks of the few MCAP record bodies the episode reader parses, before the mcap crate
//! does: its string and map readers reserve whatever a length prefix says (a flipped byte asked for
//! 4 GB, found by fuzzing, `docs/reliability.md`), so every prefix must first fit in the record.

/// MCAP opcodes the reader uses (MCAP spec, "Records").
pub const OP_FOOTER: u8 = 0x02;
/// Channel: `id u16, schema_id u16, topic string, message_encoding string, metadata map`.
pub const OP_CHANNEL: u8 = 0x04;
/// Message: `channel_id u16, sequence u32, log_time u64, publish_time u64, data bytes…`.
pub const OP_MESSAGE: u8 = 0x05;
/// Metadata: `name string, metadata map`.
pub const OP_METADATA: u8 = 0x0C;

/// Reads fields of a record body up to `end` (the body's length, or the end of a map inside it),
/// failing when a length runs past it; offsets in errors are from the start of the record body.
struct Fields<'a> {
    body: &'a [u8],
    at: usize,
    end: usize,
}

impl Fields<'_> {
    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        match self.at.checked_add(n) {
            Some(to) if to <= self.end => {
                self.at = to;
                Ok(())
            }
            _ => Err(format!(
                "{what} needs {n} bytes at offset {} of a {}-byte record{}",
                self.at,
                self.body.len(),
                if self.end < self.body.len() {
                    format!(" (its map ends at offset {})", self.end)
                } else {
                    String::new()
                }
            )),
        }
    }

    fn prefix(&mut self, what: &str) -> Result<usize, String> {
        let at = self.at;
        self.skip(4, what)?;
        let b: [u8; 4] = self.body[at..at + 4].try_into().expect("4 bytes");
        Ok(u32::from_le_bytes(b) as usize)
    }

    /// A `u32` length-prefixed string or byte array.
    fn string(&mut self, what: &str) -> Result<(), String> {
        let n = self.prefix(what)?;
        self.skip(n, what)
    }

    /// A `u32` byte-length-prefixed map of strings to strings, each entry checked too.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.prefix(what)?;
        let start = self.at;
        self.skip(n, what)?;
        let mut inner = Fields {
            body: self.body,
            at: start,
            end: start + n,
        };
        while inner.at < inner.end {
            inner.string(&format!("{what} key"))?;
            inner.string(&format!("{what} value"))?;
        }
        Ok(())
    }
}

/// `Ok` when every length prefix of the record body `data` of `opcode` stays inside it (and the
/// fixed-size fields are present); records of other opcodes are not checked (the reader skips them).
pub fn check(opcode: u8, data: &[u8]) -> Result<(), String> {
    let mut f = Fields {
        body: data,
        at: 0,
        end: data.len(),
    };
    match opcode {
        OP_FOOTER => f.skip(20, "footer"),
        OP_MESSAGE => f.skip(22, "message header"),
        OP_CHANNEL => {
            f.skip(4, "channel ids")?;
            f.string("channel topic")?;
            f.string("channel message encoding")?;
            f.string_map("channel metadata")
        }
        OP_METADATA => {
            f.string("metadata name")?;
            f.string_map("metadata map")
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    fn metadata(name: &str, entries: &[(&str, &str)]) -> Vec<u8> {
        let map: Vec<u8> = entries
            .iter()
            .flat_map(|(k, v)| [string(k), string(v)].concat())
            .collect();
        [string(name), (map.len() as u32).to_le_bytes().to_vec(), map].concat()
    }

    #[test]
    fn whole_records_pass_and_any_overlong_length_is_refused() {
        let good = metadata("unidex.episode", &[("header", "{}"), ("k", "v")]);
        assert_eq!(check(OP_METADATA, &good), Ok(()));
        // Every prefix of the record is refused: a length then points past the end.
        for cut in 0..good.len() {
            assert!(check(OP_METADATA, &good[..cut]).is_err(), "cut at {cut}");
        }
        // The name's length made huge (the fuzzer's 4 GB case).
        let mut huge = good.clone();
        huge[3] = 0xff;
        let e = check(OP_METADATA, &huge).unwrap_err();
        assert!(e.contains("metadata name"), "{e}");
        // A map entry's length past the map's own end, though inside the record.
        let mut inner = metadata("m", &[("key", "value")]);
        inner.extend_from_slice(&[0; 16]);
        let key_len_at = 4 + 1 + 4;
        inner[key_len_at] = 13;
        let e = check(OP_METADATA, &inner).unwrap_err();
        assert!(
            e.contains("metadata map key needs 13 bytes at offset 13"),
            "{e}"
        );
        assert!(e.contains("its map ends at offset 25"), "{e}");
        assert_eq!(check(OP_MESSAGE, &[0; 22]), Ok(()));
        assert!(check(OP_MESSAGE, &[0; 21]).is_err());
        assert!(check(OP_FOOTER, &[0; 19]).is_err());
    }
}
