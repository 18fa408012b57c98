//! H.264 decoding speed on its own: every picture of an MP4 video through the pure-Rust
//! decoder ([`openvo::io::video::Video`]), one thread, frames/s and per-picture p50/p99 ms.
//! Without a path, renders a 960×540 synthetic drive (10 s at 25 fps) and encodes it with the
//! `ffmpeg` command-line tool (libx264, preset medium, CRF 20, yuv420p) as a dashcam would.
//!
//! Run: `cargo bench --bench video_decode [-- VIDEO.mp4]`.

use std::path::PathBuf;
use std::time::Instant;

use openvo::io::video::{Video, VideoFrame};
use openvo::synth::{Sequence, SynthConfig};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A 960×540 synthetic drive encoded by ffmpeg into `dir`.
fn encoded_drive(dir: &std::path::Path) -> PathBuf {
    let mut config = SynthConfig::default_with_seed(301);
    (config.width, config.height, config.fps, config.frames) = (960, 540, 25.0, 250);
    let seq = Sequence::new(config).expect("synthetic sequence");
    seq.write_kitti(dir, false, false).expect("the drive's frames");
    let video = dir.join("drive.mp4");
    let status = std::process::Command::new("ffmpeg")
        .args(["-y", "-loglevel", "error", "-framerate", "25", "-i"])
        .arg(dir.join("image_0").join("%06d.png"))
        .args(["-c:v", "libx264", "-preset", "medium", "-crf", "20", "-pix_fmt", "yuv420p"])
        .arg(&video)
        .status()
        .expect("the ffmpeg command-line tool");
    assert!(status.success(), "ffmpeg failed");
    video
}

fn main() {
    let scratch = std::env::temp_dir().join(format!("openvo-video-decode-{}", std::process::id()));
    let path = match std::env::args().skip(1).find(|a| !a.starts_with('-')) {
        Some(p) => PathBuf::from(p),
        None => encoded_drive(&scratch),
    };
    let mut video = Video::open(&path).expect("an H.264 MP4");
    let (mut times, mut pictures, mut unreadable) = (Vec::new(), 0usize, 0usize);
    let mut size = (0, 0);
    let started = Instant::now();
    let mut last = Instant::now();
    video.decode_all(&mut |frame| {
        let now = Instant::now();
        times.push((now - last).as_secs_f64() * 1e3);
        last = now;
        match frame {
            VideoFrame::Picture { image, .. } => {
                pictures += 1;
                size = (image.width, image.height);
            }
            VideoFrame::Unreadable(_) => unreadable += 1,
        }
    });
    let total = started.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&scratch);
    println!(
        "{}x{} H.264, {pictures} pictures ({unreadable} unreadable): {:.1} frames/s on one thread; per picture p50 {:.2} ms, p99 {:.2} ms",
        size.0,
        size.1,
        pictures as f64 / total,
        percentile(&mut times, 0.5),
        percentile(&mut times, 0.99)
    );
}
