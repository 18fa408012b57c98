//! CDR bytes as a `rosgraph_msgs/Clock`.
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::msgs::cdr::from_payload;
use openvo::msgs::rosgraph_msgs::Clock;

fuzz_target!(|data: &[u8]| {
    let _ = from_payload::<Clock>(data);
});
