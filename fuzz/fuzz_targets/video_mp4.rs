//! Bytes as an MP4 video, demuxed and decoded frame by frame.
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::io::video::Video;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("openvo-fuzz-{}.mp4", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok(mut video) = Video::open(&path) {
        let mut frames = 0usize;
        video.decode_all(&mut |_| frames += 1);
    }
});
