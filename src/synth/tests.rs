//! Geometric truth of the renderer: frames, depth, poses and intrinsics agree exactly.

use super::*;

/// Six 320×192 frames of `seed`'s drive without sensor noise or exposure changes.
fn clean_config(seed: u64) -> SynthConfig {
    let mut config = SynthConfig::default_with_seed(seed);
    config.frames = 6;
    config.width = 320;
    config.height = 192;
    config.noise_sigma = 0.0;
    config.exposure_jitter = 0.0;
    config
}

fn clean_sequence(seed: u64, fps: f64) -> Sequence {
    Sequence::new(SynthConfig { fps, ..clean_config(seed) }).unwrap()
}

/// Warps frame k+1 into frame k with frame k's depth, the poses and K; returns the absolute
/// photometric errors of the pixels that land inside frame k+1.
fn warp_errors(seq: &Sequence, k: usize) -> Vec<f32> {
    warp_errors_with(seq, k, seq.world_from_camera[k + 1])
}

/// As [`warp_errors`], with frame k+1 rendered at its true pose but warped as if it were at
/// `claimed`.
fn warp_errors_with(seq: &Sequence, k: usize, claimed: Pose3) -> Vec<f32> {
    let (a, b) = (seq.render(k), seq.render(k + 1));
    let mut poses = seq.world_from_camera.clone();
    poses[k + 1] = claimed;
    let claimed_seq = Sequence {
        world_from_camera: poses,
        config: seq.config.clone(),
        camera: seq.camera,
        world: seq.world.clone(),
        stamps: seq.stamps.clone(),
        exposures: seq.exposures.clone(),
        vehicles: seq.vehicles.clone(),
    };
    let flow = claimed_seq.ground_truth_flow(k, &a.depth);
    let next = crate::priors::pyramid::ImageF32::from_gray(&b.image);
    let (w, h) = (a.image.width as usize, a.image.height as usize);
    let mut errors = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !a.depth.metres[i].is_finite() {
                continue; // sky: no parallax-free truth at infinity for clouds drawn per direction
            }
            let (px, py) = (x as f32 + flow.u[i], y as f32 + flow.v[i]);
            if !(px >= 0.0 && py >= 0.0 && px <= (w - 1) as f32 && py <= (h - 1) as f32) {
                continue;
            }
            errors.push((next.sample(px, py) - a.image.pixels[i] as f32).abs());
        }
    }
    errors
}

#[test]
fn warping_with_true_depth_and_pose_reproduces_the_image() {
    for (seed, fps) in [(1u64, 10.0), (2, 5.0)] {
        let seq = clean_sequence(seed, fps);
        let mut e = warp_errors(&seq, 2);
        assert!(e.len() > 10_000, "too few comparable pixels: {}", e.len());
        e.sort_by(f32::total_cmp);
        let median = e[e.len() / 2];
        let p80 = e[e.len() * 8 / 10];
        // Bilinear resampling of a textured image and occlusion edges leave small residuals.
        assert!(median < 3.0 && p80 < 8.0, "seed {seed}: median {median}, p80 {p80}");
    }
}

#[test]
fn a_wrong_pose_does_not_reproduce_the_image() {
    // The same check must fail when the geometry is wrong: turn frame k+1's camera by 1°.
    let seq = clean_sequence(1, 10.0);
    let mut good = warp_errors(&seq, 2);
    let turn =
        Pose3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.0, 1f64.to_radians(), 0.0));
    let mut bad = warp_errors_with(&seq, 2, seq.world_from_camera[3] * turn);
    good.sort_by(f32::total_cmp);
    bad.sort_by(f32::total_cmp);
    assert!(
        bad[bad.len() / 2] > 2.0 * good[good.len() / 2].max(0.5),
        "good {} bad {}",
        good[good.len() / 2],
        bad[bad.len() / 2]
    );
}

#[test]
fn deterministic_for_a_seed() {
    let a = clean_sequence(7, 10.0);
    let b = clean_sequence(7, 10.0);
    assert_eq!(a.render(3).image, b.render(3).image);
    assert_eq!(a.stamps, b.stamps);
    let c = clean_sequence(8, 10.0);
    assert_ne!(a.render(3).image, c.render(3).image);
}

#[test]
fn depth_is_the_camera_height_over_the_ray_on_flat_road() {
    let seq = clean_sequence(3, 10.0);
    let view = seq.render(0);
    let c = &seq.camera;
    // The bottom-centre pixel sees the road: depth = h / ((v - cy) / fy) for a level camera.
    let (x, y) = (c.width as usize / 2, c.height as usize - 1);
    let d = view.depth.metres[y * c.width as usize + x] as f64;
    let expected = 1.65 / ((y as f64 - c.cy) / c.fy);
    assert!((d - expected).abs() < 1e-3 * expected, "{d} vs {expected}");
}

/// Mean absolute difference of two images' pixels.
fn mean_abs_diff(a: &GrayImage, b: &GrayImage) -> f64 {
    a.pixels.iter().zip(&b.pixels).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>() / a.pixels.len() as f64
}

/// Sum of squared horizontal gradients: what blur takes away.
fn sharpness(img: &GrayImage) -> f64 {
    img.pixels.windows(2).map(|w| (w[1] as f64 - w[0] as f64).powi(2)).sum::<f64>()
}

#[test]
fn motion_blur_softens_moving_frames_keeps_depth_and_is_deterministic() {
    let sharp = clean_sequence(8, 10.0);
    let mut config = sharp.config.clone();
    config.motion_blur_s = 0.03;
    let blurred = Sequence::new(config).unwrap();
    let (s, b) = (sharp.render(3), blurred.render(3));
    assert!(sharpness(&b.image) < 0.9 * sharpness(&s.image), "blur must remove detail");
    assert!(mean_abs_diff(&s.image, &b.image) < 20.0, "the same scene");
    // The ground truth is the pose at the stamp: depth is the sharp frame's.
    assert_eq!(s.depth.metres.len(), b.depth.metres.len());
    assert!(s.depth.metres.iter().zip(&b.depth.metres).all(|(x, y)| x == y || (x.is_nan() && y.is_nan())));
    assert_eq!(blurred.render(3).image, b.image);
}

#[test]
fn jpeg_artefacts_change_pixels_but_not_the_picture() {
    let clean = clean_sequence(9, 10.0);
    let mut config = clean.config.clone();
    config.jpeg_quality = Some(20);
    let compressed = Sequence::new(config).unwrap();
    let (a, b) = (clean.render(2), compressed.render(2));
    let d = mean_abs_diff(&a.image, &b.image);
    assert!(d > 0.3 && d < 10.0, "mean difference {d}");
    assert_eq!((b.image.width, b.image.height), (a.image.width, a.image.height));
}

#[test]
fn moving_vehicles_appear_and_keep_pace_ahead_of_the_camera() {
    let mut config = SynthConfig::default_with_seed(12);
    config.frames = 40;
    config.noise_sigma = 0.0;
    config.exposure_jitter = 0.0;
    config.moving_vehicles = 1; // one lead vehicle
    let busy = Sequence::new(config.clone()).unwrap();
    // The same world and drive without it.
    let mut empty = Sequence::new(config).unwrap();
    empty.vehicles.iter_mut().for_each(Vec::clear);
    let (k0, k1) = (5, 35);
    let lead_depths = |k: usize| -> Vec<f32> {
        let (a, b) = (empty.render(k), busy.render(k));
        a.depth
            .metres
            .iter()
            .zip(&b.depth.metres)
            .filter(|(x, y)| !(*x == *y || (x.is_nan() && y.is_nan())))
            .map(|(_, y)| *y)
            .collect()
    };
    let (d0, d1) = (lead_depths(k0), lead_depths(k1));
    assert!(d0.len() > 200 && d1.len() > 200, "the lead vehicle is in view: {} and {} pixels", d0.len(), d1.len());
    let median = |mut v: Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let travelled =
        (busy.world_from_camera[k1].translation.vector - busy.world_from_camera[k0].translation.vector).norm();
    let (m0, m1) = (median(d0), median(d1));
    // A parked car would come closer by the distance travelled; the lead vehicle keeps pace.
    assert!(travelled > 10.0, "travelled {travelled}");
    assert!((m1 - m0).abs() < 0.5 * travelled as f32, "lead vehicle at {m0} m then {m1} m; travelled {travelled} m");
    assert_eq!(busy.render(k1).image, Sequence::new(busy.config.clone()).unwrap().render(k1).image);
    assert!(busy.write_kitti(&std::env::temp_dir().join("openvo-no-flow"), true, false).is_err());
}

#[test]
fn intersections_cut_across_the_route_and_leave_the_rest_of_the_world_alone() {
    let mut config = SynthConfig::default_with_seed(3);
    config.frames = 150;
    let plain = Sequence::new(config.clone()).unwrap();
    config.intersections = true;
    let crossed = Sequence::new(config).unwrap();
    assert!(plain.world.crossings.is_empty());
    let signs = |w: &World| w.boxes.iter().filter(|b| b.material == world::Material::Sign).count();
    assert_eq!(signs(&plain.world), 0);
    assert_eq!(signs(&crossed.world), 2 * crossed.world.crossings.len(), "a sign on each side before each junction");
    let c = *crossed.world.crossings.first().expect("a cross road within 150 m");
    // 20 m to the side of the route, on the cross road's centreline: asphalt, not verge or a
    // building; without the cross road, that point is off the road.
    let (nx, ny) = (-c.yaw.sin(), c.yaw.cos());
    let (x, y) = (c.x + 20.0 * nx, c.y + 20.0 * ny);
    assert!(crossed.world.cross_road(x, y, crossed.world.road_half_width).is_some());
    assert!(plain.world.cross_road(x, y, plain.world.road_half_width).is_none());
    for b in &crossed.world.boxes {
        assert!(
            crossed.world.cross_road(b.centre.x, b.centre.y, crossed.world.road_half_width).is_none(),
            "nothing stands on the cross road: {b:?}"
        );
    }
    // Away from the cross roads, the same objects stand where they stood.
    let clear_of_crossings = |b: &&world::SceneBox| crossed.world.cross_road(b.centre.x, b.centre.y, 60.0).is_none();
    let a: Vec<_> = plain.world.boxes.iter().filter(clear_of_crossings).collect();
    let b: Vec<_> = crossed.world.boxes.iter().filter(clear_of_crossings).collect();
    assert!(!a.is_empty());
    assert!(
        a.iter().filter(|x| b.contains(x)).count() * 10 >= a.len() * 9,
        "{} of {} kept",
        a.iter().filter(|x| b.contains(x)).count(),
        a.len()
    );
}

#[test]
fn a_robot_hall_is_clear_of_the_route_and_renders_exactly() {
    let mut config = clean_config(17);
    config.mount = CameraMount::forward_at_height(0.3);
    config.route = RouteSource::Robot(trajectory::RobotModel::default());
    let seq = Sequence::new(config.clone()).unwrap();
    assert_eq!(seq.world.scene, world::Scene::Hall);
    let walls = seq.world.boxes.iter().filter(|b| b.material == Material::Wall).count();
    let crates = seq.world.boxes.iter().filter(|b| b.material == Material::Crate).count();
    assert!(walls >= 5 && crates >= 10, "{walls} walls, {crates} crates");
    // Nothing stands where the camera goes: every frame's centre is outside every footprint.
    for pose in &seq.world_from_camera {
        let c = pose.translation.vector;
        for b in &seq.world.boxes {
            let (dx, dy) = (c.x - b.centre.x, c.y - b.centre.y);
            let (along, across) = (dx * b.yaw.cos() + dy * b.yaw.sin(), -dx * b.yaw.sin() + dy * b.yaw.cos());
            assert!(along.abs() > b.half.x || across.abs() > b.half.y, "the camera inside a {:?}", b.material);
        }
        assert!((c.z - 0.3).abs() < 1e-9, "camera at {} m", c.z);
    }
    // The floor, walls and crates are as consistent between views as the street is.
    let errors = warp_errors(&seq, 2);
    let median = {
        let mut e = errors.clone();
        e.sort_by(f32::total_cmp);
        e[e.len() / 2]
    };
    assert!(errors.len() > 1000 && median < 2.0, "{} pixels, median error {median}", errors.len());
    // A robot's hall has no traffic.
    config.moving_vehicles = 2;
    assert!(Sequence::new(config).is_err());
}
