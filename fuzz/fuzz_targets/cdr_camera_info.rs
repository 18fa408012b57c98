//! CDR bytes as a `sensor_msgs/CameraInfo`, then the intrinsics the node would take from it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use openvo::convert::camera_info::pinhole_from_camera_info;
use openvo::msgs::cdr::from_payload;
use openvo::msgs::sensor_msgs::CameraInfo;

fuzz_target!(|data: &[u8]| {
    if let Ok(info) = from_payload::<CameraInfo>(data) {
        if let Ok(camera) = pinhole_from_camera_info(&info, 640, 480) {
            assert!(camera.fx.is_finite() && camera.fx > 0.0, "accepted intrinsics must be usable: {camera:?}");
        }
    }
});
