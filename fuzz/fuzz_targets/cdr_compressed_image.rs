//! CDR bytes as a `sensor_msgs/CompressedImage`, then its JPEG/PNG decoding.
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::convert::image::decode_compressed;
use openvo::msgs::cdr::from_payload;
use openvo::msgs::sensor_msgs::CompressedImage;

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = from_payload::<CompressedImage>(data) {
        let _ = decode_compressed(&msg);
    }
    // The compressed payload alone (what a camera driver's bytes are).
    let msg = CompressedImage { format: "jpeg".into(), data: data.to_vec(), ..Default::default() };
    let _ = decode_compressed(&msg);
    let msg = CompressedImage { format: "png".into(), data: data.to_vec(), ..Default::default() };
    let _ = decode_compressed(&msg);
});
