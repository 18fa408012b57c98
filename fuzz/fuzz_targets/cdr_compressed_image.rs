//! CDR bytes as a `sensor_msgs/CompressedImage`, then its JPEG/PNG decoding.
//! The driver is `openvo::fuzzing::cdr_compressed_image`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::cdr_compressed_image(data);
});
