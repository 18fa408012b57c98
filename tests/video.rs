//! H.264 MP4 input: videos written by ffmpeg (libx264, High profile with B-frames) decode in pure
//! Rust frame for frame, in display order, and run through the same pipeline as image folders;
//! truncated and corrupted videos keep what can be read and say which frames were lost.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use openvo::io::video::{Video, VideoFrame};
use openvo::runner::{run_folder, run_video, CameraPriors, RunOptions};
use openvo::synth::{Sequence, SynthConfig};

fn ffmpeg_available() -> bool {
    Command::new("ffmpeg").arg("-version").output().map(|o| o.status.success()).unwrap_or(false)
}

/// A synthetic drive as PNGs and as an MP4 made by ffmpeg (`faststart`: index first).
fn drive(dir: &Path, faststart: bool) -> (Sequence, PathBuf) {
    let mut config = SynthConfig::default_with_seed(106);
    config.frames = 40;
    let seq = Sequence::new(config).unwrap();
    seq.write_kitti(dir, false, false).unwrap();
    let mp4 = dir.join("drive.mp4");
    let mut cmd = Command::new("ffmpeg");
    cmd.args(["-loglevel", "error", "-y", "-framerate", "10", "-i"]).arg(dir.join("image_0/%06d.png")).args([
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-profile:v",
        "high",
        "-bf",
        "2",
        "-crf",
        "16",
    ]);
    if faststart {
        cmd.args(["-movflags", "+faststart"]);
    }
    assert!(cmd.arg(&mp4).status().unwrap().success(), "ffmpeg failed");
    (seq, mp4)
}

fn options() -> RunOptions {
    RunOptions {
        camera: CameraPriors { hfov_deg: Some(80.0), ..CameraPriors::default() },
        self_calibration_frames: 0,
        ..RunOptions::default()
    }
}

#[test]
fn ffmpeg_videos_decode_in_display_order_and_track_like_the_images() {
    if !ffmpeg_available() {
        return common::skip("ffmpeg is not installed");
    }
    let dir = tempfile::tempdir().unwrap();
    let (seq, mp4) = drive(dir.path(), false);
    let mut video = Video::open(&mp4).unwrap();
    assert_eq!(video.size, (640, 384));
    let mut pictures = Vec::new();
    video.decode_all(&mut |f| match f {
        VideoFrame::Picture { stamp_s, image } => pictures.push((stamp_s, image)),
        VideoFrame::Unreadable(why) => panic!("unreadable: {why}"),
    });
    assert_eq!(pictures.len(), seq.len());
    for (k, (stamp, image)) in pictures.iter().enumerate() {
        assert!((stamp - k as f64 * 0.1).abs() < 1e-6, "frame {k} at {stamp} s");
        // The luma of frame k is frame k (a wrong B-frame order would compare neighbours).
        let source = image::open(dir.path().join(format!("image_0/{k:06}.png"))).unwrap().to_luma8();
        let diff: f64 =
            image.pixels.iter().zip(source.as_raw()).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>()
                / image.pixels.len() as f64;
        assert!(diff < 3.0, "frame {k}: mean |difference| {diff:.2} grey levels");
    }
    let from_video = run_video(&mp4, &options()).unwrap();
    let from_images = run_folder(dir.path(), &options()).unwrap();
    assert_eq!(from_video.outputs.len(), from_images.outputs.len());
    let end = |r: &openvo::runner::RunResult| r.camera_poses.last().unwrap().translation.vector;
    let gt_end = seq.relative_poses().last().unwrap().translation.vector;
    let (ev, ei) = ((end(&from_video) - gt_end).norm(), (end(&from_images) - gt_end).norm());
    // Compression costs little: the video's end-point error is within 1 % of the distance of
    // the lossless images' one (measured: 0.127 m against 0.128 m over 46 m).
    eprintln!("end-point error: video {ev:.3} m, images {ei:.3} m, over {:.1} m", gt_end.norm());
    assert!(ev < ei + 0.01 * gt_end.norm(), "video end error {ev:.2} m, images {ei:.2} m, over {:.1} m", gt_end.norm());
}

/// `ffprobe`'s packets of the video track in decode order: (presentation time s, byte offset,
/// size).
fn packets(mp4: &Path) -> Vec<(f64, usize, usize)> {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "packet=pts_time,pos,size", "-of", "csv=p=0"])
        .arg(mp4)
        .output()
        .expect("ffprobe runs");
    assert!(out.status.success(), "ffprobe failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[2].parse().unwrap(), f[1].parse().unwrap())
        })
        .collect()
}

/// The frames `ffmpeg` decodes from a video (its own count, decoding every packet).
fn ffmpeg_frame_count(mp4: &Path) -> usize {
    let out = Command::new("ffprobe")
        .args(["-v", "quiet", "-count_frames", "-select_streams", "v:0", "-show_entries", "stream=nb_read_frames"])
        .args(["-of", "csv=p=0"])
        .arg(mp4)
        .output()
        .expect("ffprobe runs");
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap_or_else(|e| panic!("ffprobe's frame count: {e}"))
}

#[test]
fn truncated_and_corrupted_videos_keep_what_can_be_read() {
    if !ffmpeg_available() {
        return common::skip("ffmpeg is not installed");
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, mp4) = drive(dir.path(), true);
    let bytes = std::fs::read(&mp4).unwrap();

    // Index first, data cut at 60 %: the frames FFmpeg decodes from the cut file run, and the
    // loss is reported by sample.
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let result = run_video(&cut, &options()).unwrap();
    assert_eq!(result.outputs.len(), ffmpeg_frame_count(&cut), "frames kept of the cut video, against FFmpeg's");
    assert!(
        result.unreadable.iter().any(|w| w.contains("sample") && w.contains("ends early")),
        "{:?}",
        result.unreadable
    );

    // Garbage over a stretch of the data: every sample is accounted for (a pose or a reason),
    // and the frames shown before the first damaged sample (in FFmpeg's packet table) have
    // exactly the poses of the undamaged video.
    let mut damaged = bytes.clone();
    let start = bytes.len() / 2;
    for (i, b) in damaged[start..start + 4000].iter_mut().enumerate() {
        *b = (i as u8).wrapping_mul(37) ^ 0xa5;
    }
    let bad = dir.path().join("damaged.mp4");
    std::fs::write(&bad, &damaged).unwrap();
    let table = packets(&mp4);
    let first_damaged = table.iter().position(|(_, pos, size)| pos + size > start).expect("a damaged packet");
    let shown_from = table[first_damaged..].iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let intact = table.iter().filter(|p| p.0 < shown_from).count();
    assert!(intact >= 10, "the damage starts at frame {intact}");
    let clean = run_video(&mp4, &options()).unwrap();
    let result = run_video(&bad, &options()).unwrap();
    assert_eq!(result.outputs.len() + result.unreadable.len(), table.len(), "{:?}", result.unreadable);
    assert!(result.outputs.len() < table.len(), "the damage went unnoticed");
    for (k, (a, b)) in result.camera_poses.iter().zip(&clean.camera_poses).take(intact).enumerate() {
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-9, "frame {k} before the damage moved");
    }
    for out in &result.outputs {
        assert!(out.odom_from_base.translation.vector.iter().all(|v| v.is_finite()));
    }

    // No index at all (moov lost): nothing usable, a clear error naming the file.
    let headless = dir.path().join("headless.mp4");
    std::fs::write(&headless, &bytes[bytes.len() / 2..]).unwrap();
    let err = run_video(&headless, &options()).expect_err("an error");
    assert!(err.to_string().contains("headless.mp4"), "{err}");
}

/// An HEVC video in Matroska, written by ffmpeg (libx265).
fn hevc_drive(dir: &Path) -> PathBuf {
    let mut config = SynthConfig::default_with_seed(107);
    config.frames = 20;
    Sequence::new(config).unwrap().write_kitti(dir, false, false).unwrap();
    let mkv = dir.join("drive.mkv");
    let status = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", "10", "-i"])
        .arg(dir.join("image_0/%06d.png"))
        .args(["-c:v", "libx265", "-x265-params", "log-level=error", "-pix_fmt", "yuv420p"])
        .arg(&mkv)
        .status()
        .unwrap();
    assert!(status.success(), "ffmpeg (libx265) failed");
    mkv
}

#[cfg(feature = "ffmpeg")]
#[test]
fn other_codecs_run_through_ffmpeg() {
    if !ffmpeg_available() {
        return common::skip("ffmpeg is not installed");
    }
    let dir = tempfile::tempdir().unwrap();
    let mkv = hevc_drive(dir.path());
    let result = run_video(&mkv, &options()).unwrap();
    assert_eq!(result.outputs.len(), 20);
    assert!(result.unreadable.is_empty(), "{:?}", result.unreadable);
    let dt = (result.outputs[1].stamp_ns - result.outputs[0].stamp_ns) as f64 * 1e-9;
    assert!((dt - 0.1).abs() < 1e-3, "stamps from the stream: {dt} s");
}

#[cfg(not(feature = "ffmpeg"))]
#[test]
fn other_codecs_are_a_clear_error_without_ffmpeg() {
    if !ffmpeg_available() {
        return common::skip("ffmpeg is not installed");
    }
    let dir = tempfile::tempdir().unwrap();
    let mkv = hevc_drive(dir.path());
    let hevc_mp4 = dir.path().join("hevc.mp4");
    let status = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-i"])
        .arg(&mkv)
        .args(["-c", "copy", "-tag:v", "hvc1"])
        .arg(&hevc_mp4)
        .status()
        .unwrap();
    assert!(status.success());
    let err = run_video(&hevc_mp4, &options()).expect_err("an error");
    assert!(err.to_string().contains("no H.264 video track"), "{err}");
}

/// Runs `f` on a thread and fails past `limit`: a guard against a hang (the margins are wide,
/// the checks themselves are on what the decoder did).
fn without_hanging<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).unwrap_or_else(|_| panic!("still running after {limit:?}: a hang"))
}

#[test]
fn the_fuzzers_regression_inputs_are_clear_errors() {
    // Damaged indexes the fuzzer found: one hung the demuxer, one had a timescale of 0 (a
    // division by zero in the demuxer's frame rate), others looped or unwrapped in it.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/video_mp4");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if !path.file_name().unwrap().to_string_lossy().starts_with("regression-") {
            continue;
        }
        let copy = tempfile::tempdir().unwrap();
        let mp4 = copy.path().join("v.mp4");
        std::fs::copy(&path, &mp4).unwrap();
        let err = without_hanging(Duration::from_secs(60), move || Video::open(&mp4).err().map(|e| e.to_string()))
            .unwrap_or_else(|| panic!("{} opened", path.display()));
        assert!(err.contains("v.mp4"), "{err}");
        seen += 1;
    }
    assert_eq!(seen, 5, "regression inputs in {}", dir.display());
}

#[test]
fn damaged_parameter_sets_claiming_a_huge_picture_stop_the_video_at_the_first() {
    // Found by the fuzzer: a corrupt SPS makes every picture far larger than the track declares
    // (about a second of decoding each); the first such picture ends the video with a reason,
    // so no picture is decoded and one reason is given for the whole video.
    let copy = tempfile::tempdir().unwrap();
    let mp4 = copy.path().join("v.mp4");
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/video_mp4/slow-damaged-sps"), &mp4).unwrap();
    let (pictures, reasons) = without_hanging(Duration::from_secs(60), move || {
        let mut video = Video::open(&mp4).unwrap();
        let (mut pictures, mut reasons) = (0usize, Vec::new());
        video.decode_all(&mut |f| match f {
            VideoFrame::Unreadable(why) => reasons.push(why),
            VideoFrame::Picture { .. } => pictures += 1,
        });
        (pictures, reasons)
    });
    assert_eq!(pictures, 0);
    assert_eq!(reasons.len(), 1, "{reasons:?}");
    assert!(reasons[0].contains("damaged parameter sets"), "{reasons:?}");
}
