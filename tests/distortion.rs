//! Lens distortion end to end: a synthetic drive through a barrel-distorted lens (plumb_bob
//! k1 = −0.25, k2 = 0.07), recorded as a bag whose CameraInfo declares it. The offline runner
//! undistorts every image to the pinhole camera of K; its odometry must be as good as the same
//! drive through a pinhole lens, and clearly better than taking the distorted images as pinhole
//! images (what a node without undistortion would do).

use openvo::core::geometry::CameraMount;
use openvo::estimators::EstimatorChoice;
use openvo::eval::{evaluate, read_trajectory, EvalOptions, Trajectory};
use openvo::runner::{run_bag, run_folder, CameraPriors, RunOptions};
use openvo::synth::{Sequence, SynthConfig};

fn options(calib: Option<String>) -> RunOptions {
    RunOptions {
        camera: CameraPriors { calib, ..Default::default() },
        self_calibration_frames: 0,
        ..RunOptions::default()
    }
}

#[test]
fn distorted_images_are_undistorted_with_the_camera_info_coefficients() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = SynthConfig::default_with_seed(5);
    config.frames = 60;
    let pinhole = Sequence::new(config.clone()).unwrap();
    config.radial_distortion = Some((-0.25, 0.07));
    let distorted = Sequence::new(config).unwrap();
    pinhole.write_mcap(&dir.path().join("pinhole.mcap"), false).unwrap();
    distorted.write_mcap(&dir.path().join("distorted.mcap"), false).unwrap();
    // The same distorted frames as a folder whose calibration has K only.
    distorted.write_kitti(&dir.path().join("folder"), false, false).unwrap();
    let gt = read_trajectory(dir.path().join("folder/poses.txt").to_str().unwrap(), None).unwrap();
    let ate = |poses| evaluate(&gt, &Trajectory { poses, stamps: None }, EvalOptions::default()).unwrap().ate_m;

    let through_pinhole = ate(run_bag(&dir.path().join("pinhole.mcap"), &options(None)).unwrap().camera_poses);
    let run = run_bag(&dir.path().join("distorted.mcap"), &options(None)).unwrap();
    assert_eq!(run.distortion.as_deref(), Some("undistorted (plumb_bob)"));
    let undistorted = ate(run.camera_poses);
    let calib = dir.path().join("folder/calib.txt").display().to_string();
    let ignored = ate(run_folder(&dir.path().join("folder"), &options(Some(calib))).unwrap().camera_poses);
    // The same folder with a camera-calibration YAML that declares the distortion.
    let c = distorted.camera;
    let yaml = dir.path().join("camera.yaml");
    std::fs::write(
        &yaml,
        format!(
            "image_width: {}\nimage_height: {}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}, 0, {}, 0, {}, {}, 0, 0, 1]\n\
             distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.25, 0.07, 0, 0, 0]\n",
            c.width, c.height, c.fx, c.cx, c.fy, c.cy
        ),
    )
    .unwrap();
    let yaml = yaml.display().to_string();
    let run = run_folder(&dir.path().join("folder"), &options(Some(yaml.clone()))).unwrap();
    assert_eq!(run.distortion, Some(format!("undistorted (plumb_bob, from {yaml})")));
    let from_yaml = ate(run.camera_poses);
    eprintln!(
        "ATE: pinhole lens {through_pinhole:.2} m, distorted + undistorted {undistorted:.2} m (bag CameraInfo), \
         {from_yaml:.2} m (folder, --calib YAML), distortion ignored {ignored:.2} m"
    );
    assert!(undistorted < 1.5 * through_pinhole + 0.2, "undistorted {undistorted} vs pinhole {through_pinhole}");
    assert!(undistorted < 0.6 * ignored, "undistorted {undistorted} vs distortion ignored {ignored}");
    assert!((from_yaml - undistorted).abs() < 0.05 + 0.1 * undistorted, "YAML {from_yaml} vs CameraInfo {undistorted}");
}

#[test]
fn the_node_core_undistorts_and_reports_what_it_did_with_the_distortion() {
    use openvo::convert::image::mono8_image;
    use openvo::msgs::sensor_msgs::CameraInfo;
    use openvo::msgs::{Header, Time};
    use std::sync::{Arc, Mutex};
    let mut config = SynthConfig::default_with_seed(6);
    config.frames = 4;
    config.radial_distortion = Some((-0.25, 0.07));
    let seq = Sequence::new(config).unwrap();
    let c = seq.camera;
    let estimator = EstimatorChoice::Geometric.build(&CameraMount::forward_at_height(1.65).base_from_camera()).unwrap();
    let mut core =
        openvo::node::NodeCore::new(Arc::new(Mutex::new(openvo::params::NodeParams::default())), Some(estimator));
    let status = |core: &openvo::node::NodeCore| {
        let d = core.diagnostics(Time::from_nanos(0), "test");
        d.status[0].values.iter().find(|kv| kv.key == "distortion").unwrap().value.clone()
    };
    let info = |model: &str| CameraInfo {
        height: c.height,
        width: c.width,
        distortion_model: model.into(),
        d: vec![-0.25, 0.07, 0.0, 0.0, 0.0],
        k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
        ..Default::default()
    };
    for k in 0..seq.len() {
        // Halfway, a camera driver switches to a model openvo does not know.
        core.on_camera_info(info(if k < 2 { "plumb_bob" } else { "kannala_brandt" }));
        let view = seq.render(k);
        let header = Header { stamp: Time::from_secs_f64(10.0 + seq.stamps[k]), frame_id: "camera".into() };
        let msg = mono8_image(header, view.image);
        let out = core.on_image(&msg);
        if k == 1 {
            assert!(out.is_some());
            assert_eq!(status(&core), "undistorted (plumb_bob)");
        }
    }
    let s = status(&core);
    assert!(s.starts_with("ignored:") && s.contains("kannala_brandt"), "{s}");
}
