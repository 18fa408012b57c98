//! CDR bytes as a `rosgraph_msgs/Clock`.
//! The driver is `openvo::fuzzing::cdr_clock`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::cdr_clock(data);
});
