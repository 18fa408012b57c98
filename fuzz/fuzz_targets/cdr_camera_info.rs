//! CDR bytes as a `sensor_msgs/CameraInfo`, then the intrinsics the node would take from it.
//! The driver is `openvo::fuzzing::cdr_camera_info`, which `tests/fuzz_corpus.rs` replays the corpus through.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = openvo::fuzzing::cdr_camera_info(data);
});
