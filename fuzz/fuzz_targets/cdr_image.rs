//! CDR bytes as a `sensor_msgs/Image`, then every decoder the node runs on one (grey and depth).
//! The driver is `openvo::fuzzing::cdr_image`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::cdr_image(data);
});
