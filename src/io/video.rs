//! H.264 video in MP4/MOV containers, decoded in pure Rust (`mp4` demuxer, `rusty_h264`
//! decoder): frames in display order with stamps from the container's presentation times.
//!
//! A sample that does not decode is reported with its index and skipped (decoding resumes at
//! the next picture that references nothing broken, at the latest at the next key frame); a
//! container whose sample table points past the end of the file keeps the frames before.

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::core::frame::GrayImage;

/// Pictures held back to restore display order from decode order (B-frames).
const REORDER_DEPTH: usize = 16;

/// Why a video cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// The file cannot be read.
    #[error("{path}: {why}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        why: String,
    },
    /// Not an MP4/MOV container, or its index is damaged.
    #[error("{path}: not a readable MP4/MOV container: {why}")]
    Container {
        /// The file.
        path: PathBuf,
        /// The cause.
        why: String,
    },
    /// No H.264 video track.
    #[error("{path}: no H.264 video track (tracks: {tracks}); other codecs need an ffmpeg build")]
    NoH264 {
        /// The file.
        path: PathBuf,
        /// What the tracks are.
        tracks: String,
    },
}

/// A decoded frame, or why a sample gave none.
#[derive(Debug, Clone, PartialEq)]
pub enum VideoFrame {
    /// A picture: its presentation time (seconds from the first) and its luma.
    Picture {
        /// Presentation time, seconds.
        stamp_s: f64,
        /// The picture's luma plane.
        image: GrayImage,
    },
    /// A sample that could not be read or decoded.
    Unreadable(String),
}

/// An open H.264 MP4 video.
pub struct Video {
    path: PathBuf,
    reader: mp4::Mp4Reader<BufReader<std::fs::File>>,
    track_id: u32,
    timescale: f64,
    samples: u32,
    parameter_sets: Vec<u8>,
    /// Nominal frame rate from the container, Hz.
    pub frame_rate: f64,
    /// Width and height, pixels.
    pub size: (u32, u32),
}

fn annex_b(nal: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(&[0, 0, 0, 1]);
    out.extend_from_slice(nal);
}

impl Video {
    /// Opens `path` and finds its H.264 track.
    pub fn open(path: &Path) -> Result<Self, VideoError> {
        let io = |e: std::io::Error| VideoError::Io { path: path.to_path_buf(), why: e.to_string() };
        let mut file = std::fs::File::open(path).map_err(io)?;
        let size = complete_boxes_end(&mut file).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        super::mp4_check::check_index(&mut file, size)
            .map_err(|why| VideoError::Container { path: path.to_path_buf(), why: format!("damaged index: {why}") })?;
        let reader = mp4::Mp4Reader::read_header(BufReader::new(file), size)
            .map_err(|e| VideoError::Container { path: path.to_path_buf(), why: e.to_string() })?;
        let mut tracks = Vec::new();
        let mut found = None;
        for (id, track) in reader.tracks() {
            let media = track.media_type().map(|m| m.to_string()).unwrap_or_else(|_| "unknown".into());
            tracks.push(format!("{id}: {media}"));
            if matches!(track.media_type(), Ok(mp4::MediaType::H264)) && found.is_none() {
                found = Some(*id);
            }
        }
        let track_id =
            found.ok_or_else(|| VideoError::NoH264 { path: path.to_path_buf(), tracks: tracks.join(", ") })?;
        let track = &reader.tracks()[&track_id];
        let mut parameter_sets = Vec::new();
        if let (Ok(sps), Ok(pps)) = (track.sequence_parameter_set(), track.picture_parameter_set()) {
            annex_b(sps, &mut parameter_sets);
            annex_b(pps, &mut parameter_sets);
        }
        let (timescale, samples) = (track.timescale() as f64, track.sample_count());
        if timescale <= 0.0 {
            return Err(VideoError::Container { path: path.to_path_buf(), why: "the track's timescale is 0".into() });
        }
        check_sample_tables(track, file_len).map_err(|why| VideoError::Container {
            path: path.to_path_buf(),
            why: format!("damaged sample tables: {why}"),
        })?;
        // Not `track.frame_rate()`: it multiplies the duration in integers (overflow) first.
        let seconds = track.trak.mdia.mdhd.duration as f64 / timescale;
        let frame_rate = if seconds > 0.0 { samples as f64 / seconds } else { 0.0 };
        let size = (track.width() as u32, track.height() as u32);
        Ok(Video { path: path.to_path_buf(), reader, track_id, timescale, samples, parameter_sets, frame_rate, size })
    }

    /// Samples (coded pictures) in the track.
    pub fn len(&self) -> usize {
        self.samples as usize
    }

    /// Whether the track has no sample.
    pub fn is_empty(&self) -> bool {
        self.samples == 0
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Decodes every sample, calling `sink` with each frame in display order (and with every
    /// sample that gave no picture, in decode order).
    pub fn decode_all(&mut self, sink: &mut dyn FnMut(VideoFrame)) {
        let mut decoder = rusty_h264_decoder::Decoder::new();
        let mut pending: BTreeMap<i64, GrayImage> = BTreeMap::new();
        let mut first_pts: Option<i64> = None;
        let timescale = self.timescale.max(1.0);
        let emit = |pts: i64, image: GrayImage, first: i64, sink: &mut dyn FnMut(VideoFrame)| {
            sink(VideoFrame::Picture { stamp_s: (pts - first) as f64 / timescale, image });
        };
        for sample_id in 1..=self.samples {
            // The demuxer unwraps inside (a table that misses a sample panics); what it does not
            // check up front becomes an unreadable sample here, not a crash.
            let (reader, track_id) = (&mut self.reader, self.track_id);
            let read =
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| reader.read_sample(track_id, sample_id)));
            let Ok(read) = read else {
                sink(VideoFrame::Unreadable(format!(
                    "sample {} of {}: the demuxer failed on the container's tables; later samples are skipped",
                    sample_id - 1,
                    self.samples
                )));
                break;
            };
            let sample = match read {
                Ok(Some(s)) => s,
                Ok(None) => {
                    sink(VideoFrame::Unreadable(format!("sample {}: missing from the container", sample_id - 1)));
                    continue;
                }
                Err(e) => {
                    sink(VideoFrame::Unreadable(format!(
                        "sample {} of {}: {e} (the file ends early; later samples are lost)",
                        sample_id - 1,
                        self.samples
                    )));
                    break;
                }
            };
            let pts = sample.start_time as i64 + sample.rendering_offset as i64;
            match self.decode_sample(&mut decoder, &sample.bytes, sample.is_sync) {
                Ok(Some(frame)) if self.implausible_size(frame.width, frame.height) => {
                    // Damaged parameter sets: every further picture would cost as much.
                    sink(VideoFrame::Unreadable(format!(
                        "sample {}: a {}x{} picture in a {}x{} track (damaged parameter sets); later samples are skipped",
                        sample_id - 1,
                        frame.width,
                        frame.height,
                        self.size.0,
                        self.size.1
                    )));
                    break;
                }
                Ok(Some(frame)) => match GrayImage::new(frame.width as u32, frame.height as u32, full_range(frame.y)) {
                    Some(image) => {
                        pending.insert(pts, image);
                    }
                    None => sink(VideoFrame::Unreadable(format!("sample {}: empty picture", sample_id - 1))),
                },
                Ok(None) => sink(VideoFrame::Unreadable(format!("sample {}: no picture in it", sample_id - 1))),
                Err(why) => sink(VideoFrame::Unreadable(format!("sample {}: {why}", sample_id - 1))),
            }
            while pending.len() > REORDER_DEPTH {
                let (pts, image) = pending.pop_first().expect("non-empty");
                let first = *first_pts.get_or_insert(pts);
                emit(pts, image, first, sink);
            }
        }
        while let Some((pts, image)) = pending.pop_first() {
            let first = *first_pts.get_or_insert(pts);
            emit(pts, image, first, sink);
        }
    }

    /// One MP4 sample (length-prefixed NAL units) through the decoder.
    /// A decoded picture far larger than the track declares (tkhd): the stream's parameter sets
    /// are damaged.
    fn implausible_size(&self, width: usize, height: usize) -> bool {
        let (w, h) = (self.size.0.max(16) as usize, self.size.1.max(16) as usize);
        width > 2 * w || height > 2 * h
    }

    fn decode_sample(
        &self,
        decoder: &mut rusty_h264_decoder::Decoder,
        bytes: &[u8],
        key: bool,
    ) -> Result<Option<rusty_h264_common::YuvFrame>, String> {
        let mut au = Vec::with_capacity(bytes.len() + 64);
        if key {
            au.extend_from_slice(&self.parameter_sets);
        }
        let mut rest = bytes;
        while !rest.is_empty() {
            if rest.len() < 4 {
                return Err(format!("{} stray bytes after the last NAL unit", rest.len()));
            }
            let n = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
            if n == 0 || n > rest.len() - 4 {
                return Err(format!("NAL unit of {n} bytes in a sample with {} left", rest.len() - 4));
            }
            annex_b(&rest[4..4 + n], &mut au);
            rest = &rest[4 + n..];
        }
        // The decoder is pure Rust but not hardened against every malformed stream: a panic
        // on a damaged sample becomes that sample's error, not the process's end.
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| decoder.decode(&au)));
        match result {
            Ok(Ok(frame)) => Ok(frame),
            Ok(Err(e)) => Err(format!("{e:?}")),
            Err(_) => Err("the decoder rejected the sample (damaged data)".into()),
        }
    }
}

/// Luma in the video range 16–235 (H.264's default, what cameras and encoders write unless
/// they flag full range) expanded to 0–255 grey levels.
fn full_range(mut y: Vec<u8>) -> Vec<u8> {
    let lut: Vec<u8> = (0..=255u32).map(|v| ((v.saturating_sub(16) * 255 + 109) / 219).min(255) as u8).collect();
    for v in y.iter_mut() {
        *v = lut[*v as usize];
    }
    y
}

/// What the demuxer assumes of a track's sample tables and does not check: every sample has a
/// time (`stts`), chunk runs are not empty (`stsc`, a divisor), no sample is larger than the file
/// (its buffer is allocated first), and a fragmented track has at least one sample per fragment.
fn check_sample_tables(track: &mp4::Mp4Track, file_len: u64) -> Result<(), String> {
    let stbl = &track.trak.mdia.minf.stbl;
    let samples = track.sample_count() as u64;
    let timed: u64 = stbl.stts.entries.iter().map(|e| e.sample_count as u64).sum();
    if track.trafs.is_empty() && timed < samples {
        return Err(format!("stts times {timed} of the {samples} samples"));
    }
    if !track.trafs.is_empty() && samples < track.trafs.len() as u64 {
        return Err(format!("{samples} samples in {} fragments", track.trafs.len()));
    }
    if stbl.stsc.entries.iter().any(|e| e.samples_per_chunk == 0 || e.first_chunk == 0) {
        return Err("stsc has a chunk run of 0 samples (or chunk 0)".into());
    }
    let largest = stbl.stsz.sample_sizes.iter().copied().max().unwrap_or(0).max(stbl.stsz.sample_size);
    if largest as u64 > file_len {
        return Err(format!("a sample of {largest} bytes in a file of {file_len}"));
    }
    Ok(())
}

/// End of the last top-level box that lies wholly inside the file: a truncated file (cut in its
/// media data) is read up to there, so its index and the samples before the cut stay usable.
fn complete_boxes_end(file: &mut std::fs::File) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let len = file.metadata()?.len();
    let mut at = 0u64;
    while at + 8 <= len {
        file.seek(SeekFrom::Start(at))?;
        let mut header = [0u8; 16];
        let n = file.read(&mut header)?;
        let mut size = u32::from_be_bytes([header[0], header[1], header[2], header[3]]) as u64;
        if size == 1 && n >= 16 {
            size = u64::from_be_bytes(header[8..16].try_into().expect("8 bytes"));
        } else if size == 0 {
            size = len - at; // to the end of the file
        }
        if size < 8 || at + size > len {
            break;
        }
        at += size;
    }
    file.seek(SeekFrom::Start(0))?;
    Ok(at)
}

/// Whether `path` looks like a video file the runner reads (by extension).
pub fn is_video(path: &Path) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    let other = matches!(ext.as_deref(), Some("mkv" | "webm" | "avi" | "ts" | "mts" | "h264" | "h265" | "hevc"));
    matches!(ext.as_deref(), Some("mp4" | "mov" | "m4v")) || (other && cfg!(feature = "ffmpeg"))
}
