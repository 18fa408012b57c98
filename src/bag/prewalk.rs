//! A bounded walk over an MCAP file's records before the `mcap` reader sees it.
//!
//! The `mcap` 0.26 message stream trusts the record lengths inside compressed chunks and
//! reserves whatever a damaged chunk claims (an allocation failure aborts the process). This
//! walk checks every top-level record length against the file, decompresses each chunk with its
//! claimed size capped, and checks the records inside against the decompressed bytes; it returns
//! where the first damaged record starts, so that the reader is given only the intact prefix.

/// Opcode of a Chunk record.
const OP_CHUNK: u8 = 0x06;
/// Opcode of the Footer record (the end of the file).
const OP_FOOTER: u8 = 0x02;
/// Opcode of a Data End record (the end of the data section).
const OP_DATA_END: u8 = 0x0F;
/// Magic at the start of an MCAP file.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// A chunk may decompress to at most this many times its compressed size, and this many bytes.
const MAX_RATIO: u64 = 1024;
const MAX_CHUNK: u64 = 1 << 30;

/// Where the intact part of an MCAP file ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Intact {
    /// Bytes from the start that hold only well-formed records.
    pub len: usize,
    /// Why the walk stopped before the end of the data, if it did.
    pub damage: Option<String>,
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// Walks `bytes` (a whole MCAP file, possibly damaged or truncated).
pub fn intact_prefix(bytes: &[u8]) -> Intact {
    if !bytes.starts_with(MAGIC) {
        // Let the reader give its own error.
        return Intact { len: bytes.len(), damage: None };
    }
    let mut pos = MAGIC.len();
    while pos < bytes.len() {
        let (Some(&op), Some(len)) = (bytes.get(pos), u64_at(bytes, pos + 1)) else {
            return Intact { len: pos, damage: Some(format!("truncated record header at byte {pos}")) };
        };
        let body_start = pos + 9;
        let Some(body_end) = usize::try_from(len).ok().and_then(|l| body_start.checked_add(l)) else {
            return Intact { len: pos, damage: Some(format!("record at byte {pos} claims {len} bytes")) };
        };
        if body_end > bytes.len() {
            return Intact {
                len: pos,
                damage: Some(format!("record at byte {pos} claims {len} bytes, the file ends first")),
            };
        }
        if op == OP_CHUNK {
            if let Err(why) = check_chunk(&bytes[body_start..body_end]) {
                return Intact { len: pos, damage: Some(format!("chunk at byte {pos}: {why}")) };
            }
        }
        pos = body_end;
        if op == OP_FOOTER || op == OP_DATA_END {
            // The summary and footer that follow are the reader's business (and bounded by
            // the file length it checks itself).
            return Intact { len: bytes.len(), damage: None };
        }
    }
    Intact { len: bytes.len(), damage: None }
}

/// Checks one chunk body: its compression, its size claims and the records inside.
fn check_chunk(body: &[u8]) -> Result<(), String> {
    // message_start_time u64, message_end_time u64, uncompressed_size u64, uncompressed_crc u32,
    // compression (u32 length + string), records (u64 length + bytes).
    let uncompressed_size = u64_at(body, 16).ok_or("truncated header")?;
    let name_len = u32_at(body, 28).ok_or("truncated header")? as usize;
    let name_end = 32usize.checked_add(name_len).filter(|e| *e <= body.len()).ok_or("bad compression name")?;
    let compression = std::str::from_utf8(&body[32..name_end]).map_err(|_| "compression name is not UTF-8")?;
    let records_len = u64_at(body, name_end).ok_or("truncated header")?;
    let records_start = name_end + 8;
    let records = usize::try_from(records_len)
        .ok()
        .and_then(|l| records_start.checked_add(l))
        .and_then(|end| body.get(records_start..end))
        .ok_or_else(|| format!("records claim {records_len} bytes, the chunk holds fewer"))?;
    let limit = (records.len() as u64).saturating_mul(MAX_RATIO).clamp(4096, MAX_CHUNK);
    if uncompressed_size > limit {
        return Err(format!("claims {uncompressed_size} uncompressed bytes from {} compressed", records.len()));
    }
    let decompressed;
    let content: &[u8] = match compression {
        "" => records,
        "zstd" => {
            decompressed =
                zstd::bulk::decompress(records, uncompressed_size as usize).map_err(|e| format!("zstd: {e}"))?;
            &decompressed
        }
        "lz4" => {
            use std::io::Read;
            let mut out = Vec::new();
            lz4::Decoder::new(records)
                .and_then(|d| d.take(uncompressed_size + 1).read_to_end(&mut out))
                .map_err(|e| format!("lz4: {e}"))?;
            decompressed = out;
            &decompressed
        }
        other => return Err(format!("unknown compression '{other}'")),
    };
    if content.len() as u64 != uncompressed_size {
        return Err(format!("decompresses to {} bytes, claims {uncompressed_size}", content.len()));
    }
    let mut at = 0usize;
    while at < content.len() {
        let len = u64_at(content, at + 1).ok_or_else(|| format!("truncated record header at {at} inside"))?;
        at = usize::try_from(len)
            .ok()
            .and_then(|l| (at + 9).checked_add(l))
            .filter(|end| *end <= content.len())
            .ok_or_else(|| format!("a record inside claims {len} bytes"))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::BagWriter;
    use crate::msgs::rosgraph_msgs::Clock;
    use crate::msgs::Time;

    fn small_bag() -> Vec<u8> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.mcap");
        let mut w = BagWriter::create(path.to_str().unwrap()).unwrap();
        for i in 0..2000 {
            w.write("/clock", i * 1000, &Clock { clock: Time::from_nanos(i as i64 * 1000) }).unwrap();
        }
        w.finish().unwrap();
        std::fs::read(&path).unwrap()
    }

    #[test]
    fn an_intact_bag_is_intact_and_a_truncated_one_ends_at_a_record_boundary() {
        let bytes = small_bag();
        assert_eq!(intact_prefix(&bytes), Intact { len: bytes.len(), damage: None });
        let cut = &bytes[..bytes.len() * 2 / 3];
        let intact = intact_prefix(cut);
        assert!(intact.len < cut.len() && intact.damage.is_some(), "{intact:?}");
    }

    #[test]
    fn a_chunk_whose_inner_record_claims_too_much_is_cut_off() {
        // The fuzzer's input: a record inside a zstd chunk claims ~8 EB (the `mcap` reader
        // aborted on it).
        let bytes = include_bytes!("../../fuzz/corpus/mcap_bag/regression-inner-record-allocation");
        let intact = intact_prefix(bytes);
        assert!(intact.len < bytes.len(), "{intact:?}");
        assert!(intact.damage.as_deref().is_some_and(|d| d.contains("chunk")), "{intact:?}");
    }
}
