//! Bytes as an MCAP bag, then every message of it decoded as the runner would.
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::bag::BagReader;
use openvo::convert::image::{decode_compressed, decode_image};
use openvo::msgs::cdr::from_payload;
use openvo::msgs::sensor_msgs::{CompressedImage, Image};

fuzz_target!(|data: &[u8]| {
    if let Ok(bag) = BagReader::from_bytes("fuzz.mcap", data) {
        for m in &bag.messages {
            if let Ok(img) = from_payload::<Image>(&m.data) {
                let _ = decode_image(&img);
            }
            if let Ok(img) = from_payload::<CompressedImage>(&m.data) {
                let _ = decode_compressed(&img);
            }
        }
    }
});
