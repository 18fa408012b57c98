//! The node core's live-rate policy: with several frames waiting when the estimator is free, it
//! measures the newest one that decodes, skips the older ones and counts each outcome, and the
//! step it publishes spans the time from the last frame it used; frames whose stamps are not
//! ordinary steps are each handled in turn.

use std::sync::{Arc, Mutex};

use openvo::convert::image::mono8_image;
use openvo::core::geometry::CameraMount;
use openvo::estimators::EstimatorChoice;
use openvo::msgs::{Header, Time};
use openvo::node::NodeCore;
use openvo::params::{NodeParams, ParamValue};
use openvo::synth::{Sequence, SynthConfig};

fn diagnostic(core: &NodeCore, key: &str) -> u64 {
    let d = core.diagnostics(Time::from_nanos(0), "test");
    d.status[0].values.iter().find(|kv| kv.key == key).map(|kv| kv.value.parse().unwrap()).unwrap()
}

#[test]
fn the_newest_decodable_frame_waiting_is_measured_and_the_older_ones_are_skipped() {
    let mut config = SynthConfig::default_with_seed(41);
    config.frames = 12;
    config.hfov_deg = 70.0;
    let seq = Sequence::new(config).unwrap();
    let mut params = NodeParams::default();
    params.set("camera.hfov_deg", ParamValue::Double(seq.config.hfov_deg), "test").unwrap();
    let estimator = EstimatorChoice::Geometric.build(&CameraMount::forward_at_height(1.65).base_from_camera()).unwrap();
    let mut core = NodeCore::new(Arc::new(Mutex::new(params)), Some(estimator));
    let stamp = |k: usize| Time::from_secs_f64(5.0 + seq.stamps[k]);
    let image = |k: usize| {
        let header = Header { stamp: stamp(k), frame_id: "camera_optical_frame".into() };
        mono8_image(header, seq.render(k).image)
    };
    // Frames 0..6 one by one, as a camera the estimator keeps up with.
    let mut published = Vec::new();
    for k in 0..6 {
        published.extend(core.on_image(&image(k)).map(|out| out.odom.header.stamp));
    }
    assert_eq!(published.len(), 6, "every frame measured while the estimator keeps up");
    // Then 6..10 all waiting at once, the newest of them not decodable.
    let mut undecodable = image(10);
    undecodable.encoding = "yuv420x".into();
    let waiting = [image(6), image(7), image(8), image(9), undecodable];
    let outs = core.on_newest_image(&waiting);
    assert_eq!(outs.len(), 1, "one frame measured");
    let out = &outs[0];
    assert_eq!(out.odom.header.stamp, stamp(9), "frame 9, the newest that decodes");
    assert_eq!(diagnostic(&core, "frames_skipped_behind"), 3, "frames 6, 7 and 8");
    assert_eq!(diagnostic(&core, "frames_undecodable"), 1);
    assert_eq!(diagnostic(&core, "frames_in"), 11);
    assert_eq!(diagnostic(&core, "frames_processed"), 7);
    // Its step covers frames 5 to 9: the speed it publishes is that of the car, not four
    // times it.
    let truth = (seq.world_from_camera[9].translation.vector - seq.world_from_camera[5].translation.vector).norm()
        / (seq.stamps[9] - seq.stamps[5]);
    let v = out.odom.twist.twist.linear;
    let speed = (v.x * v.x + v.y * v.y + v.z * v.z).sqrt();
    eprintln!("speed over the skipped frames {speed:.2} m/s, true {truth:.2} m/s");
    assert!((speed / truth - 1.0).abs() < 0.15, "{speed} m/s against {truth} m/s");
    // A repeated stamp among the frames waiting: each is handled in turn and keeps its own
    // outcome, so the repeat is dropped as such and no good frame is skipped for it.
    let outs = core.on_newest_image(&[image(10), image(10), image(11)]);
    let stamps: Vec<Time> = outs.iter().map(|out| out.odom.header.stamp).collect();
    assert_eq!(stamps, [stamp(10), stamp(11)]);
    assert_eq!(diagnostic(&core, "frames_dropped_non_monotonic"), 1);
    assert_eq!(diagnostic(&core, "frames_skipped_behind"), 3);
    let accounted = ["frames_processed", "frames_dropped_non_monotonic", "frames_undecodable", "frames_skipped_behind"]
        .map(|key| diagnostic(&core, key));
    assert_eq!(diagnostic(&core, "frames_in"), accounted.iter().sum::<u64>(), "{accounted:?}");
}
