//! The decoders that see outside bytes, each driven as one function of the bytes that says what
//! came of them. The fuzz targets (`fuzz/fuzz_targets/`) call these, and `tests/fuzz_corpus.rs`
//! replays every input of `fuzz/corpus/` through them and compares the outcomes with the recorded
//! ones, so a fuzz finding stays fixed and a decoder cannot change what it accepts unnoticed.
//!
//! An outcome names what was decoded (`ok` and a size or a count) or the class of the error (its
//! variant), never the error's text, so that rewording a message does not count as a change.
//! A panic is a bug in both uses; an assertion here states a property every accepted input must
//! have.

use std::fmt::Debug;

use crate::bag::BagReader;
use crate::convert::camera_info::pinhole_from_camera_info;
use crate::convert::image::{decode_compressed, decode_depth, decode_image};
use crate::io::video::{Video, VideoFrame};
use crate::msgs::cdr::from_payload;
use crate::msgs::rosgraph_msgs::Clock;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::params::ros_args::parse_node_args;
use crate::params::yaml::parameters_from_file;

/// The fuzz targets, by name (the folders of `fuzz/corpus/`).
pub const TARGETS: [&str; 7] =
    ["cdr_camera_info", "cdr_clock", "cdr_compressed_image", "cdr_image", "mcap_bag", "params", "video_mp4"];

/// Runs target `name` on `data`; `None` for an unknown target.
pub fn run(name: &str, data: &[u8]) -> Option<String> {
    Some(match name {
        "cdr_camera_info" => cdr_camera_info(data),
        "cdr_clock" => cdr_clock(data),
        "cdr_compressed_image" => cdr_compressed_image(data),
        "cdr_image" => cdr_image(data),
        "mcap_bag" => mcap_bag(data),
        "params" => params(data),
        "video_mp4" => video_mp4(data),
        _ => return None,
    })
}

/// The class of an error: its variant's name (`TooShort` of `TooShort(3)`).
pub fn error_class<E: Debug>(e: &E) -> String {
    let text = format!("{e:?}");
    let end = text.find(|c: char| !(c.is_alphanumeric() || c == '_')).unwrap_or(text.len());
    format!("err {}", &text[..end])
}

fn outcome<T, E: Debug>(result: &Result<T, E>, ok: impl FnOnce(&T) -> String) -> String {
    match result {
        Ok(v) => ok(v),
        Err(e) => error_class(e),
    }
}

/// CDR bytes as a `sensor_msgs/CameraInfo`, then the intrinsics the node would take from it
/// (for a 640×480 image); accepted intrinsics must be usable.
pub fn cdr_camera_info(data: &[u8]) -> String {
    match from_payload::<CameraInfo>(data) {
        Err(e) => error_class(&e),
        Ok(info) => {
            let camera = pinhole_from_camera_info(&info, 640, 480);
            if let Ok(c) = &camera {
                assert!(c.fx.is_finite() && c.fx > 0.0, "accepted intrinsics must be usable: {c:?}");
            }
            format!("cdr ok; intrinsics {}", outcome(&camera, |_| "ok".into()))
        }
    }
}

/// CDR bytes as a `rosgraph_msgs/Clock`.
pub fn cdr_clock(data: &[u8]) -> String {
    outcome(&from_payload::<Clock>(data), |_| "ok".into())
}

/// CDR bytes as a `sensor_msgs/CompressedImage` and its decoding, then the bytes alone as the
/// JPEG and as the PNG payload of one (what a camera driver sends).
pub fn cdr_compressed_image(data: &[u8]) -> String {
    let size = |g: &crate::core::frame::GrayImage| format!("ok {}x{}", g.width, g.height);
    let cdr = match from_payload::<CompressedImage>(data) {
        Err(e) => error_class(&e),
        Ok(msg) => outcome(&decode_compressed(&msg), size),
    };
    let as_payload = |format: &str| {
        let msg = CompressedImage { format: format.into(), data: data.to_vec(), ..Default::default() };
        outcome(&decode_compressed(&msg), size)
    };
    format!("cdr {cdr}; jpeg {}; png {}", as_payload("jpeg"), as_payload("png"))
}

/// CDR bytes as a `sensor_msgs/Image`, then both decoders the node runs on one (grey, depth).
pub fn cdr_image(data: &[u8]) -> String {
    match from_payload::<Image>(data) {
        Err(e) => error_class(&e),
        Ok(msg) => format!(
            "grey {}; depth {}",
            outcome(&decode_image(&msg), |g| format!("ok {}x{}", g.width, g.height)),
            outcome(&decode_depth(&msg), |d| format!("ok {}x{}", d.width, d.height))
        ),
    }
}

/// Bytes as an MCAP bag, then every Image and CompressedImage message in it decoded as the
/// runner would.
pub fn mcap_bag(data: &[u8]) -> String {
    match BagReader::from_bytes("fuzz.mcap", data) {
        Err(e) => error_class(&e),
        Ok(bag) => {
            let mut decoded = 0usize;
            for m in &bag.messages {
                if from_payload::<Image>(&m.data).is_ok_and(|img| decode_image(&img).is_ok()) {
                    decoded += 1;
                }
                if from_payload::<CompressedImage>(&m.data).is_ok_and(|img| decode_compressed(&img).is_ok()) {
                    decoded += 1;
                }
            }
            let damaged = if bag.damage.is_some() { "; damaged" } else { "" };
            format!("ok {} messages, {decoded} images decoded{damaged}", bag.messages.len())
        }
    }
}

/// Bytes as a parameter YAML file and as `--ros-args` command lines (split at spaces; a
/// `--params-file` reads the same text).
pub fn params(data: &[u8]) -> String {
    let Ok(text) = std::str::from_utf8(data) else { return "not utf-8".into() };
    let yaml = outcome(&parameters_from_file("fuzz.yaml", text, "/openvo"), |p| format!("ok {}", p.len()));
    let args: Vec<&str> = text.split(' ').collect();
    let read = |_: &str| Ok(text.to_string());
    let args = outcome(&parse_node_args(&args, &read), |_| "ok".into());
    format!("yaml {yaml}; args {args}")
}

/// Bytes as an MP4 video (written to a temporary file, as the reader takes a path), demuxed and
/// decoded picture by picture.
pub fn video_mp4(data: &[u8]) -> String {
    let file = match tempfile_path(data) {
        Ok(f) => f,
        Err(e) => return format!("not written: {e}"),
    };
    let result = match Video::open(&file.0) {
        Err(e) => error_class(&e),
        Ok(mut video) => {
            let (mut pictures, mut unreadable) = (0usize, 0usize);
            video.decode_all(&mut |f| match f {
                VideoFrame::Picture { .. } => pictures += 1,
                VideoFrame::Unreadable(_) => unreadable += 1,
            });
            format!("ok {pictures} pictures, {unreadable} unreadable")
        }
    };
    drop(file);
    result
}

/// A file removed when dropped.
struct TempFile(std::path::PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// `data` in a new file of its own under the system's temporary folder.
fn tempfile_path(data: &[u8]) -> std::io::Result<TempFile> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let name = format!("openvo-fuzz-{}-{}.mp4", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed));
    let path = std::env::temp_dir().join(name);
    std::fs::write(&path, data)?;
    Ok(TempFile(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_classes_are_variant_names() {
        #[derive(Debug)]
        #[allow(dead_code)]
        enum E {
            TooShort(usize),
            Bad { why: String },
            Plain,
        }
        assert_eq!(error_class(&E::TooShort(3)), "err TooShort");
        assert_eq!(error_class(&E::Bad { why: "x".into() }), "err Bad");
        assert_eq!(error_class(&E::Plain), "err Plain");
    }

    #[test]
    fn every_target_has_a_driver() {
        for name in TARGETS {
            assert!(run(name, b"").is_some(), "{name}");
        }
        assert!(run("no_such_target", b"").is_none());
    }
}
