//! The geometric estimator: weight-free, metric, monocular.
//!
//! Dense flow (forward and backward, [`crate::priors::flow`]) sampled on a grid with a
//! forward–backward check → essential matrix in RANSAC → rotation and translation direction;
//! the road in front of the car triangulated with a unit baseline and fitted with a plane whose
//! distance from the camera, against the known camera height, gives the metric scale. This is
//! the classical baseline that the OpenVO network is measured against and the estimator the node
//! runs until trained weights ship.

use nalgebra::{Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

use crate::core::camera::PinholeCamera;
use crate::core::estimator::{EstimateError, MotionEstimator, MotionStep};
use crate::core::frame::Frame;
use crate::core::geometry::Pose3;
use crate::geometry::plane::fit_plane;
use crate::geometry::two_view::{relative_pose, RansacParams};
use crate::priors::flow::{
    consistent_matches, flow_both_ways, flow_pyramid, grid_samples, resize_to_width, FlowError, FlowParams,
};
use crate::priors::pyramid::ImageF32;

/// Horizontal field of view assumed when neither CameraInfo nor a configured focal length or
/// FoV is known, degrees. (A dashcam-like default; a wrong FoV goes almost straight into the
/// scale, so configure it when known.)
pub const DEFAULT_HFOV_DEG: f64 = 80.0;

/// Largest change of speed accepted between steps, m/s² (about 1 g).
const MAX_ACCELERATION: f64 = 10.0;
/// Largest speed accepted for a first step, m/s (250 km/h).
const MAX_SPEED: f64 = 70.0;
/// Raw speed measurements kept for the plausibility check.
const SPEED_HISTORY: usize = 5;

/// Settings of the geometric estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricConfig {
    /// Camera height above the ground, metres (the metric-scale prior).
    pub camera_height: f64,
    /// Up direction of the ground plane in the camera's optical frame.
    pub ground_up_in_camera: Vector3<f64>,
    /// Images wider than this are downscaled before flow, pixels.
    pub max_width: u32,
    /// Flow settings.
    pub flow: FlowParams,
    /// Spacing of the flow samples, pixels of the processed image.
    pub grid_step: usize,
    /// Forward–backward consistency limit, pixels.
    pub fb_threshold: f32,
    /// Epipolar (Sampson) threshold, pixels.
    pub epipolar_threshold_px: f64,
    /// Below this median flow (pixels) the camera is taken as not moving.
    pub stationary_flow_px: f32,
}

impl GeometricConfig {
    /// Defaults for a camera mounted at `base_from_camera` (height = its z).
    pub fn for_mount(base_from_camera: &Pose3) -> Self {
        let up_in_camera = base_from_camera.rotation.inverse() * Vector3::z();
        GeometricConfig {
            camera_height: base_from_camera.translation.vector.z,
            ground_up_in_camera: up_in_camera,
            max_width: 640,
            flow: FlowParams::MEDIUM,
            grid_step: 8,
            fb_threshold: 1.0,
            epipolar_threshold_px: 1.0,
            stationary_flow_px: 0.3,
        }
    }
}

/// The estimator.
pub struct GeometricEstimator {
    config: GeometricConfig,
    /// Speed of the last measured step, m/s (used when the road is not visible).
    last_speed: Option<f64>,
    /// The flow pyramid of the last current frame, by stamp: it is the next step's previous
    /// frame, so each image is resized and pyramided once.
    cache: Option<(i64, Vec<ImageF32>)>,
    /// The last raw speed measurements, m/s.
    speed_history: std::collections::VecDeque<f64>,
    /// The last pair's flow confidence: the share of flow samples that pass the
    /// forward–backward check.
    flow_confidence: Option<f64>,
}

impl GeometricEstimator {
    /// A new estimator.
    pub fn new(config: GeometricConfig) -> Self {
        GeometricEstimator {
            config,
            last_speed: None,
            cache: None,
            speed_history: std::collections::VecDeque::new(),
            flow_confidence: None,
        }
    }

    /// The step between the frames of pyramids `p0` and `p1` (`original_width`: the frames'
    /// width before resizing, which `camera` refers to).
    fn measure(
        &mut self,
        p0: &[ImageF32],
        p1: &[ImageF32],
        camera: &PinholeCamera,
        original_width: u32,
        dt_s: f64,
    ) -> Result<MotionStep, EstimateError> {
        let (i0, i1) = (&p0[0], &p1[0]);
        let s = i0.width as f64 / original_width as f64;
        let (fx, fy) = (camera.fx * s, camera.fy * s);
        let (cx, cy) = ((camera.cx + 0.5) * s - 0.5, (camera.cy + 0.5) * s - 0.5);

        let failed = |e: FlowError| EstimateError::TrackingFailed(e.to_string());
        let (fwd, bwd) = flow_both_ways(p0, p1, &self.config.flow);
        let (fwd, bwd) = (fwd.map_err(failed)?, bwd.map_err(failed)?);
        let matches = consistent_matches(&fwd, &bwd, self.config.grid_step, self.config.fb_threshold);
        let samples = grid_samples(fwd.width, fwd.height, self.config.grid_step);
        self.flow_confidence = Some(matches.len() as f64 / samples.max(1) as f64);
        if matches.len() < 30 {
            return Err(EstimateError::TrackingFailed(format!("only {} consistent flow samples", matches.len())));
        }
        let motion = median(matches.iter().map(|(a, b)| (b - a).norm()).collect()).unwrap_or(0.0);
        if motion < self.config.stationary_flow_px as f64 {
            self.last_speed = Some(0.0);
            return Ok(MotionStep {
                previous_from_current: Pose3::identity(),
                covariance: Matrix6::from_diagonal(&nalgebra::Vector6::new(1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6)),
                scale_confidence: 0.9,
            });
        }
        let norm = |p: &Vector2<f64>| Vector2::new((p.x - cx) / fx, (p.y - cy) / fy);
        let (x1, x2): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = matches.iter().map(|(a, b)| (norm(a), norm(b))).unzip();
        let params = RansacParams { threshold: self.config.epipolar_threshold_px / fx, iterations: 200, seed: 0x5eed };
        let pose = relative_pose(&x1, &x2, &params)
            .ok_or_else(|| EstimateError::TrackingFailed("no essential matrix".into()))?;
        let inliers = pose.inliers.iter().filter(|i| **i).count();
        if inliers < 20 {
            return Err(EstimateError::TrackingFailed(format!("only {inliers} epipolar inliers")));
        }

        // Metric scale from the road: inlier points below the horizon, in the central part.
        let (w, h) = (i0.width as f64, i0.height as f64);
        let road: Vec<Vector3<f64>> = matches
            .iter()
            .zip(&x1)
            .zip(&pose.depths)
            .filter_map(|(((p, _), x), d)| {
                let (l1, _) = (*d)?;
                let below = p.y > cy + 0.05 * h;
                let central = (p.x - w / 2.0).abs() < 0.35 * w;
                (below && central).then(|| Vector3::new(x.x, x.y, 1.0) * l1)
            })
            .collect();
        let depth_scale = median(road.iter().map(|p| p.z).collect()).unwrap_or(1.0);
        let plane =
            fit_plane(&road, &self.config.ground_up_in_camera, 15f64.to_radians(), 0.01 * depth_scale, 150, 0x9a7e);
        let k = Intrinsics { fx, fy, cx, cy };
        let height = self.config.camera_height;
        let refine = |normal: &Vector3<f64>, s0: f64, range: f64| {
            refine_scale_on_road(i0, i1, k, &pose.rotation, &pose.translation, normal, height, s0, range)
                .map(|(s, _)| s)
        };
        let (scale, scale_confidence, scale_sigma) = match plane.filter(|p| p.inliers >= 15 && p.distance > 1e-9) {
            Some(plane) => {
                let s0 = height / plane.distance;
                let support = (plane.inliers as f64 / road.len().max(1) as f64).min(1.0);
                match refine(&plane.normal, s0, 2.0) {
                    Some(s) => (s, support, 0.03),
                    None => (s0, 0.5 * support, 0.08),
                }
            }
            None => {
                // No road plane from the flow (large road motion at low frame rates, few road
                // points): align the road at the nominal ground orientation over a wide range.
                let nominal = -self.config.ground_up_in_camera;
                let s0 = self.last_speed.map(|v| v * dt_s).filter(|s| *s > 1e-3).unwrap_or(10.0 * dt_s);
                match (refine(&nominal, s0, 8.0), self.last_speed) {
                    (Some(s), _) => (s, 0.3, 0.1),
                    (None, Some(speed)) => (speed * dt_s, 0.1, 0.3),
                    (None, None) => {
                        return Err(EstimateError::TrackingFailed("road not found and no previous speed".into()))
                    }
                }
            }
        };
        if !scale.is_finite() {
            return Err(EstimateError::TrackingFailed("non-finite scale".into()));
        }
        // The speed is checked against the median of the last raw measurements: a step far from
        // it is a wrong scale (a false road alignment) and is replaced by that median. Raw
        // measurements enter the history whether accepted or not, so a real change of speed
        // takes over within a few frames and a wrong speed can neither run away nor lock in.
        let dt = dt_s.max(1e-6);
        let speed = scale / dt;
        if self.last_speed.is_none() && speed > MAX_SPEED {
            return Err(EstimateError::TrackingFailed(format!("implausible speed {speed:.0} m/s")));
        }
        let prior =
            (self.speed_history.len() >= 3).then(|| median(self.speed_history.iter().copied().collect())).flatten();
        self.speed_history.push_back(speed.min(MAX_SPEED));
        while self.speed_history.len() > SPEED_HISTORY {
            self.speed_history.pop_front();
        }
        let (scale, scale_confidence, scale_sigma) = match prior {
            Some(p) if (speed - p).abs() > 0.3 * p + MAX_ACCELERATION * dt + 1.0 => (p * dt, 0.1, 0.3),
            _ => (scale, scale_confidence, scale_sigma),
        };
        self.last_speed = Some(scale / dt);

        let r: Matrix3<f64> = pose.rotation;
        let t = pose.translation * scale;
        // camera2_from_camera1 = (R, t); previous_from_current is its inverse.
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r.transpose()));
        let translation = -(r.transpose() * t);
        let step = Pose3::from_parts(Translation3::from(translation), rotation);

        // Heuristic covariance (not yet calibrated on held-out data): scale uncertainty along the
        // motion plus a floor; rotation from the epipolar noise over the inliers.
        let along = translation.norm() * scale_sigma;
        let t_var = along * along + 0.02f64.powi(2);
        let r_var = (1.0 / fx).powi(2) * 100.0 / inliers as f64 + 1e-8;
        let covariance = Matrix6::from_diagonal(&nalgebra::Vector6::new(t_var, t_var, t_var, r_var, r_var, r_var));
        Ok(MotionStep { previous_from_current: step, covariance, scale_confidence })
    }

    /// The flow pyramid of a frame (taken from the cache when it is the last current frame).
    fn pyramid_of(&mut self, frame: &Frame) -> Vec<ImageF32> {
        match self.cache.take() {
            Some((stamp, pyramid)) if stamp == frame.stamp_ns => pyramid,
            _ => flow_pyramid(resize_to_width(&frame.image, self.config.max_width), &self.config.flow),
        }
    }
}

/// Intrinsics of the frame, or the default field of view.
pub(crate) fn intrinsics(frame: &Frame) -> Result<PinholeCamera, EstimateError> {
    match frame.camera {
        Some(c) => Ok(c),
        None => PinholeCamera::from_hfov(DEFAULT_HFOV_DEG, frame.image.width, frame.image.height)
            .map_err(|e| EstimateError::MissingInput(e.to_string())),
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Pinhole intrinsics at the processed resolution.
#[derive(Debug, Clone, Copy)]
struct Intrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

/// Refines the metric scale `s` of the step by aligning the road directly: road pixels of image
/// 0 are mapped into image 1 by the plane-induced homography `K (R + s t nᵀ / h) K⁻¹` and the
/// scale that minimises the (mean-normalised, truncated) photometric error is kept. This removes
/// the bias of flow that underestimates the large motion of the road near the image bottom.
/// Returns `None` when the road does not constrain the scale (flat cost).
#[allow(clippy::too_many_arguments)]
fn refine_scale_on_road(
    i0: &ImageF32,
    i1: &ImageF32,
    k: Intrinsics,
    r: &Matrix3<f64>,
    t_unit: &Vector3<f64>,
    normal: &Vector3<f64>,
    height: f64,
    s0: f64,
    range: f64,
) -> Option<(f64, f64)> {
    let (w, h) = (i0.width, i0.height);
    // Road pixels: rays that meet the plane within 30 m, central 60 % of the columns.
    let mut pixels = Vec::new();
    for v in (0..h).step_by(2) {
        for u in ((w as f64 * 0.2) as usize..(w as f64 * 0.8) as usize).step_by(2) {
            let ray = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
            let along = normal.dot(&ray);
            if along <= 0.0 {
                continue;
            }
            let depth = height / along;
            if depth < 30.0 {
                pixels.push((u, v, ray));
            }
        }
    }
    if pixels.len() < 200 {
        return None;
    }
    let cost = |s: f64| -> f64 {
        let m = r + (t_unit * normal.transpose()) * (s / height);
        let mut diffs = Vec::with_capacity(pixels.len());
        for (u, v, ray) in &pixels {
            let q = m * ray;
            if q.z <= 1e-6 {
                continue;
            }
            let (x, y) = (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy);
            if x < 0.0 || y < 0.0 || x > (w - 1) as f64 || y > (h - 1) as f64 {
                continue;
            }
            diffs.push(i1.sample(x as f32, y as f32) - i0.data[v * w + u]);
        }
        if diffs.len() < pixels.len() / 3 {
            return f64::INFINITY;
        }
        let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
        diffs.iter().map(|d| ((d - mean).abs().min(30.0)) as f64).sum::<f64>() / diffs.len() as f64
    };
    // Log-spaced candidates over s0 / range .. s0 * range, 24 per octave... of the range's log.
    let steps = (24.0 * range.log2()).ceil().max(8.0) as usize * 2;
    let candidates: Vec<f64> = (0..=steps).map(|i| s0 * range.powf(2.0 * i as f64 / steps as f64 - 1.0)).collect();
    let costs: Vec<f64> = candidates.iter().map(|&s| cost(s)).collect();
    let (best, &best_cost) = costs.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    if !best_cost.is_finite() || best == 0 || best == steps {
        return None;
    }
    let mut finite: Vec<f64> = costs.iter().copied().filter(|c| c.is_finite()).collect();
    finite.sort_by(f64::total_cmp);
    let median_cost = finite[finite.len() / 2];
    if best_cost > 0.9 * median_cost {
        return None;
    }
    // Parabola through the best and its neighbours (in log scale).
    let (c0, c1, c2) = (costs[best - 1], best_cost, costs[best + 1]);
    let denom = c0 - 2.0 * c1 + c2;
    let offset = if denom > 1e-12 { (0.5 * (c0 - c2) / denom).clamp(-0.5, 0.5) } else { 0.0 };
    let log_step = (candidates[best + 1] / candidates[best]).ln();
    Some((candidates[best] * (offset * log_step).exp(), best_cost))
}

impl MotionEstimator for GeometricEstimator {
    fn name(&self) -> &str {
        "geometric"
    }

    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        super::flow_diagnostics(
            "DIS medium at 640 px: share of flow samples passing the forward-backward check",
            self.flow_confidence,
        )
    }

    /// The new camera height and road normal; the other settings stay.
    fn set_mount(&mut self, base_from_camera: &Pose3) {
        let mount = GeometricConfig::for_mount(base_from_camera);
        self.config.camera_height = mount.camera_height;
        self.config.ground_up_in_camera = mount.ground_up_in_camera;
    }

    fn reset(&mut self) {
        self.last_speed = None;
        self.cache = None;
        self.speed_history.clear();
    }

    fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
        let (pw, ph) = (previous.image.width, previous.image.height);
        if (pw, ph) != (current.image.width, current.image.height) {
            return Err(EstimateError::SizeChanged {
                previous: (pw, ph),
                current: (current.image.width, current.image.height),
            });
        }
        let camera = intrinsics(current)?;
        let p0 = self.pyramid_of(previous);
        let p1 = flow_pyramid(resize_to_width(&current.image, self.config.max_width), &self.config.flow);
        let measured = self.measure(&p0, &p1, &camera, pw, dt_s);
        // The current frame's pyramid serves as the next step's previous one.
        self.cache = Some((current.stamp_ns, p1));
        measured
    }
}
