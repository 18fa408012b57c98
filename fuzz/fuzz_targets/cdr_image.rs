//! CDR bytes as a `sensor_msgs/Image`, then every decoder the node runs on one (grey and depth).
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::convert::image::{decode_depth, decode_image};
use openvo::msgs::cdr::from_payload;
use openvo::msgs::sensor_msgs::Image;

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = from_payload::<Image>(data) {
        let _ = decode_image(&msg);
        let _ = decode_depth(&msg);
    }
});
