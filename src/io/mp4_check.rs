//! A structural check of an MP4/MOV index (`moov`) before the `mp4` demuxer parses it.
//!
//! The `mp4` 0.14 demuxer can loop forever on a damaged `moov` (a child box it cannot place makes
//! it seek back to the same offset). This check walks the index's box tree and refuses, with the
//! byte offset, anything the demuxer must not see: a child box that does not fit its parent, a
//! size under its header, a type that is not a four-character code, or a sample table whose entry
//! count does not fit its box.

use std::io::{Read, Seek, SeekFrom};

/// Boxes whose content is a sequence of boxes.
const CONTAINERS: [&[u8; 4]; 9] = [b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"mvex", b"udta"];

/// Boxes whose content is a fixed header then boxes: type, header bytes (version and flags plus
/// an entry count for the lists; the sample-entry fields for the sample descriptions).
const ENTRY_LISTS: [(&[u8; 4], usize); 7] =
    [(b"dref", 8), (b"stsd", 8), (b"avc1", 78), (b"avc3", 78), (b"hev1", 78), (b"hvc1", 78), (b"mp4a", 28)];

/// Sample tables: box type, bytes before the entry count (after the box header), bytes per entry.
const TABLES: [(&[u8; 4], usize, u64); 6] =
    [(b"stts", 4, 8), (b"ctts", 4, 8), (b"stsc", 4, 12), (b"stco", 4, 4), (b"co64", 4, 8), (b"stss", 4, 4)];

/// The largest index read into memory.
const MAX_MOOV: u64 = 512 << 20;

/// A box header: type, where its content starts and ends (absolute offsets in `bytes`).
fn header(bytes: &[u8], at: usize, end: usize) -> Result<([u8; 4], usize, usize), String> {
    let field = |from: usize, len: usize| bytes.get(from..from + len).filter(|_| from + len <= end);
    let head = field(at, 8).ok_or_else(|| format!("box header at byte {at} runs past its parent"))?;
    let mut size = u32::from_be_bytes(head[..4].try_into().expect("4 bytes")) as u64;
    let kind: [u8; 4] = head[4..8].try_into().expect("4 bytes");
    let mut content = at + 8;
    if size == 1 {
        let large = field(at + 8, 8).ok_or_else(|| format!("box at byte {at}: truncated 64-bit size"))?;
        size = u64::from_be_bytes(large.try_into().expect("8 bytes"));
        content = at + 16;
    } else if size == 0 {
        size = (end - at) as u64;
    }
    let box_end = usize::try_from(size).ok().and_then(|s| at.checked_add(s));
    match box_end {
        Some(e) if e <= end && e >= content => Ok((kind, content, e)),
        _ => Err(format!("box at byte {at} claims {size} bytes, its parent ends at byte {end}")),
    }
}

fn is_four_cc(kind: &[u8; 4]) -> bool {
    kind.iter().all(|&c| (0x20..0x7f).contains(&c) || c == 0xa9)
}

/// Checks the boxes in `bytes[start..end]` (and, for containers, their children); `offset` is
/// the position of `bytes[0]` in the file, for the messages.
fn check_children(bytes: &[u8], start: usize, end: usize, offset: u64, depth: usize) -> Result<(), String> {
    check_boxes(bytes, start, end, offset, depth, false)
}

/// [`check_children`]; with `all_containers`, every box found is checked as a container (the
/// items of an `ilst`).
fn check_boxes(
    bytes: &[u8],
    start: usize,
    end: usize,
    offset: u64,
    depth: usize,
    all_containers: bool,
) -> Result<(), String> {
    if depth > 16 {
        return Err(format!("boxes nested deeper than 16 at byte {}", offset + start as u64));
    }
    let mut at = start;
    while at < end {
        if end - at < 8 {
            // Trailing padding shorter than a header.
            break;
        }
        let file_at = offset + at as u64;
        // Inside the index a size of 0 ("to the end of the file") is not allowed (the demuxer
        // would read the same header again for ever).
        if bytes.get(at..at + 4) == Some(&[0, 0, 0, 0]) {
            return Err(format!("box at byte {file_at} has size 0 inside the index"));
        }
        let (kind, content, box_end) =
            header(bytes, at, end).map_err(|_| format!("box at byte {file_at} does not fit its parent box"))?;
        if !is_four_cc(&kind) {
            return Err(format!("box at byte {file_at} has no valid type ({kind:02x?})"));
        }
        if all_containers || CONTAINERS.contains(&&kind) {
            check_children(bytes, content, box_end, offset, depth + 1)?;
        } else if &kind == b"meta" {
            // ISO: version and flags, then boxes; QuickTime: boxes at once (the demuxer accepts
            // both when the first box is `hdlr`).
            let first = if bytes.get(content..content + 4) == Some(&[0, 0, 0, 0]) { content + 4 } else { content };
            check_children(bytes, first.min(box_end), box_end, offset, depth + 1)?;
        } else if let Some((_, skip)) = ENTRY_LISTS.iter().find(|(k, _)| *k == &kind) {
            check_children(bytes, (content + skip).min(box_end), box_end, offset, depth + 1)?;
        } else if &kind == b"ilst" {
            check_boxes(bytes, content, box_end, offset, depth + 1, true)?;
        } else if let Some((_, skip, entry)) = TABLES.iter().find(|(k, _, _)| *k == &kind) {
            let count_at = content + skip;
            let count = bytes
                .get(count_at..count_at + 4)
                .filter(|_| count_at + 4 <= box_end)
                .map(|b| u32::from_be_bytes(b.try_into().expect("4 bytes")) as u64)
                .ok_or_else(|| format!("{} box at byte {file_at} is truncated", String::from_utf8_lossy(&kind)))?;
            let room = (box_end - count_at - 4) as u64;
            if count * entry > room {
                return Err(format!(
                    "{} box at byte {file_at} claims {count} entries, room for {}",
                    String::from_utf8_lossy(&kind),
                    room / entry
                ));
            }
        } else if &kind == b"stsz" {
            // version/flags, sample_size, sample_count, then sample_count sizes when sample_size is 0.
            let field = |at: usize| {
                bytes
                    .get(at..at + 4)
                    .filter(|_| at + 4 <= box_end)
                    .map(|b| u32::from_be_bytes(b.try_into().expect("4")))
            };
            let (Some(sample_size), Some(count)) = (field(content + 4), field(content + 8)) else {
                return Err(format!("stsz box at byte {file_at} is truncated"));
            };
            let room = (box_end - content - 12) as u64;
            if sample_size == 0 && count as u64 * 4 > room {
                return Err(format!("stsz box at byte {file_at} claims {count} sizes, room for {}", room / 4));
            }
        }
        at = box_end;
    }
    Ok(())
}

/// Checks every top-level `moov` of the file's first `len` bytes.
pub fn check_index<R: Read + Seek>(file: &mut R, len: u64) -> Result<(), String> {
    let mut at = 0u64;
    while at + 8 <= len {
        file.seek(SeekFrom::Start(at)).map_err(|e| e.to_string())?;
        let mut head = [0u8; 16];
        let n = file.read(&mut head).map_err(|e| e.to_string())?;
        let mut size = u32::from_be_bytes(head[..4].try_into().expect("4 bytes")) as u64;
        if size == 1 && n >= 16 {
            size = u64::from_be_bytes(head[8..16].try_into().expect("8 bytes"));
        } else if size == 0 {
            size = len - at;
        }
        if size < 8 || at + size > len {
            break;
        }
        if &head[4..8] == b"moov" {
            if size > MAX_MOOV {
                return Err(format!("index (moov) at byte {at} is {size} bytes"));
            }
            let mut moov = vec![0u8; size as usize];
            file.seek(SeekFrom::Start(at)).map_err(|e| e.to_string())?;
            file.read_exact(&mut moov).map_err(|e| e.to_string())?;
            check_children(&moov, 0, moov.len(), at, 0)?;
        }
        at += size;
    }
    file.seek(SeekFrom::Start(0)).map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(kind: &[u8; 4], content: &[u8]) -> Vec<u8> {
        let mut out = ((content.len() + 8) as u32).to_be_bytes().to_vec();
        out.extend_from_slice(kind);
        out.extend_from_slice(content);
        out
    }

    fn check(bytes: &[u8]) -> Result<(), String> {
        check_index(&mut std::io::Cursor::new(bytes), bytes.len() as u64)
    }

    #[test]
    fn a_sound_index_passes_and_damage_is_named_with_its_offset() {
        let stco = boxed(b"stco", &[0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 2]);
        let good = boxed(b"moov", &boxed(b"trak", &boxed(b"mdia", &boxed(b"minf", &boxed(b"stbl", &stco)))));
        assert_eq!(check(&good), Ok(()));
        // Entry count beyond the box.
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 9] = 200;
        assert!(check(&bad).unwrap_err().contains("stco box"), "{:?}", check(&bad));
        // A child that runs past its parent.
        let mut bad = good.clone();
        bad[11] = 0xff;
        assert!(check(&bad).unwrap_err().contains("does not fit"), "{:?}", check(&bad));
        // A child with no type.
        let bad = boxed(b"moov", &boxed(b"trak", &boxed(&[1, 0, 0, 0], &[0; 8])));
        assert!(check(&bad).unwrap_err().contains("no valid type"), "{:?}", check(&bad));
    }

    #[test]
    fn a_meta_box_child_of_size_zero_is_refused() {
        // The demuxer skipped such a child by seeking back to its own header (for ever).
        let mut meta = vec![0u8; 4];
        meta.extend_from_slice(&boxed(b"hdlr", &[0; 24]));
        meta.extend_from_slice(&[0, 0, 0, 0, b'f', b'r', b'e', b'e']);
        let bad = boxed(b"moov", &boxed(b"udta", &boxed(b"meta", &meta)));
        assert!(check(&bad).unwrap_err().contains("size 0"), "{:?}", check(&bad));
        let good = boxed(b"moov", &boxed(b"udta", &boxed(b"meta", &meta[..meta.len() - 8])));
        assert_eq!(check(&good), Ok(()));
    }

    #[test]
    fn a_data_reference_of_size_zero_is_refused() {
        // The demuxer's dref reader looped on it (found by the fuzzer).
        let mut dref = vec![0, 0, 0, 0, 0, 0, 0, 1];
        dref.extend_from_slice(&[0, 0, 0, 0, b'u', b'r', b'l', b' ', 0, 0, 0, 1]);
        let bad =
            boxed(b"moov", &boxed(b"trak", &boxed(b"mdia", &boxed(b"minf", &boxed(b"dinf", &boxed(b"dref", &dref))))));
        assert!(check(&bad).unwrap_err().contains("size 0"), "{:?}", check(&bad));
    }

    #[test]
    fn the_index_that_hung_the_demuxer_is_refused() {
        let bytes = include_bytes!("../../fuzz/corpus/video_mp4/regression-moov-hang");
        let err = check(bytes).unwrap_err();
        assert!(err.contains("byte"), "{err}");
    }
}
