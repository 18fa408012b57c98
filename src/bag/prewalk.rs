//! A bounded walk over an MCAP file's records before the `mcap` reader sees it.
//!
//! The `mcap` 0.26 message stream trusts lengths it reads: those of the records inside
//! compressed chunks, and those of the strings, byte arrays and maps inside records (it reserves
//! what they claim before reading: an allocation failure aborts the process, a 4 GB claim costs
//! 4 GB). This walk checks every record length against the file and every length-prefixed field
//! against its record, decompresses each chunk with its claimed size capped and checks the
//! records inside the same way; it returns where the first damaged record starts, and the end of
//! the data section, so that the reader is given only the intact data.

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
        let body = &bytes[body_start..body_end];
        let checked = if op == OP_CHUNK { check_chunk(body) } else { check_fields(op, body) };
        if let Err(why) = checked {
            return Intact { len: pos, damage: Some(format!("record 0x{op:02x} at byte {pos}: {why}")) };
        }
        pos = body_end;
        if op == OP_FOOTER || op == OP_DATA_END {
            // The messages are all read; the summary that follows is not needed.
            return Intact { len: pos, damage: None };
        }
    }
    Intact { len: bytes.len(), damage: None }
}

/// A field of a record: fixed size, or a length prefix (of 4 or 8 bytes) and that many bytes; a
/// map is a 4-byte byte length and pairs of 4-byte-prefixed strings.
#[derive(Clone, Copy)]
enum Field {
    Fixed(usize),
    Prefixed32,
    Prefixed64,
    StringMap,
}

/// The leading fields of every record type whose lengths the reader trusts (the rest of a
/// record, such as a message's payload, is read to its end). Index and summary records count
/// too: the message stream parses whatever record it meets.
fn layout(op: u8) -> &'static [Field] {
    use Field::*;
    match op {
        0x01 => &[Prefixed32, Prefixed32],                                           // Header
        0x03 => &[Fixed(2), Prefixed32, Prefixed32, Prefixed32],                     // Schema
        0x04 => &[Fixed(2), Fixed(2), Prefixed32, Prefixed32, StringMap],            // Channel
        0x05 => &[Fixed(2), Fixed(4), Fixed(8), Fixed(8)],                           // Message
        0x07 => &[Fixed(2), Prefixed32],                                             // MessageIndex
        0x09 => &[Fixed(8), Fixed(8), Prefixed32, Prefixed32, Prefixed64, Fixed(4)], // Attachment
        0x08 => &[Fixed(32), Prefixed32, Fixed(8), Prefixed32, Fixed(16)],           // ChunkIndex
        0x0A => &[Fixed(40), Prefixed32, Prefixed32],                                // AttachmentIndex
        0x0B => &[Fixed(42), Prefixed32],                                            // Statistics
        0x0C => &[Prefixed32, StringMap],                                            // Metadata
        0x0D => &[Fixed(16), Prefixed32],                                            // MetadataIndex
        0x0E => &[Fixed(17)],                                                        // SummaryOffset
        OP_FOOTER => &[Fixed(20)],
        OP_DATA_END => &[Fixed(4)],
        _ => &[],
    }
}

/// Checks that the fields of record `op` fit in `body`.
fn check_fields(op: u8, body: &[u8]) -> Result<(), String> {
    let mut at = 0usize;
    let take = |at: usize, n: u64| -> Result<usize, String> {
        usize::try_from(n)
            .ok()
            .and_then(|n| at.checked_add(n))
            .filter(|end| *end <= body.len())
            .ok_or_else(|| format!("a field at offset {at} claims {n} bytes, the record has {}", body.len()))
    };
    for field in layout(op) {
        at = match field {
            Field::Fixed(n) => take(at, *n as u64)?,
            Field::Prefixed32 => {
                let n = u32_at(body, at).ok_or("truncated field")? as u64;
                take(at + 4, n)?
            }
            Field::Prefixed64 => {
                let n = u64_at(body, at).ok_or("truncated field")?;
                take(at + 8, n)?
            }
            Field::StringMap => {
                let n = u32_at(body, at).ok_or("truncated map")? as u64;
                let end = take(at + 4, n)?;
                let mut entry = at + 4;
                while entry < end {
                    for _ in 0..2 {
                        let len = u32_at(body, entry).filter(|_| entry + 4 <= end).ok_or("truncated map entry")?;
                        entry = take(entry + 4, len as u64)?;
                        if entry > end {
                            return Err("a map entry runs past its map".into());
                        }
                    }
                }
                end
            }
        };
    }
    Ok(())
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
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| (at + 9).checked_add(l))
            .filter(|end| *end <= content.len())
            .ok_or_else(|| format!("a record inside claims {len} bytes"))?;
        check_fields(content[at], &content[at + 9..end])
            .map_err(|why| format!("record 0x{:02x} inside: {why}", content[at]))?;
        at = end;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::{BagReader, BagWriter};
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
        let intact = intact_prefix(&bytes);
        // Everything up to the end of the data section (the summary is not needed).
        assert!(intact.damage.is_none() && intact.len > bytes.len() / 2, "{intact:?}");
        assert_eq!(BagReader::from_bytes("b", &bytes[..intact.len]).unwrap().messages.len(), 2000);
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
        assert!(intact.damage.as_deref().is_some_and(|d| d.contains("record 0x06")), "{intact:?}");
    }

    #[test]
    fn every_fuzzer_regression_is_cut_off_before_the_reader() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/mcap_bag");
        let mut seen = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.file_name().unwrap().to_string_lossy().starts_with("regression-") {
                let bytes = std::fs::read(&path).unwrap();
                assert!(intact_prefix(&bytes).damage.is_some(), "{} passed the pre-walk", path.display());
                seen += 1;
            }
        }
        assert!(seen >= 3);
    }

    #[test]
    fn a_string_claiming_gigabytes_is_cut_off() {
        // The fuzzer's next input: the Header record's profile string claims 2.2 GB (the reader
        // reserved it).
        let bytes = include_bytes!("../../fuzz/corpus/mcap_bag/regression-header-string-length");
        let intact = intact_prefix(bytes);
        assert!(intact.damage.as_deref().is_some_and(|d| d.contains("claims")), "{intact:?}");
        // And a hand-made one: a Metadata record whose map entry runs past the map.
        let mut body = Vec::new();
        body.extend_from_slice(&1u32.to_le_bytes());
        body.push(b'm');
        body.extend_from_slice(&8u32.to_le_bytes());
        body.extend_from_slice(&100u32.to_le_bytes());
        body.extend_from_slice(b"abcd");
        assert!(check_fields(0x0C, &body).is_err());
    }
}
