//! Bytes as an MCAP bag, then every message of it decoded as the runner would.
//! The driver is `openvo::fuzzing::mcap_bag`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::mcap_bag(data);
});
