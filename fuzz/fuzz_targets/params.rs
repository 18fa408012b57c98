//! Bytes as a parameter YAML file and as `--ros-args` command lines.
//! The driver is `openvo::fuzzing::params`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::params(data);
});
