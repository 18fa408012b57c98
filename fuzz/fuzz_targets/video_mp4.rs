//! Bytes as an MP4 video, demuxed and decoded frame by frame.
//! The driver is `openvo::fuzzing::video_mp4`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::video_mp4(data);
});
