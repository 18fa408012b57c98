//! The road's orientation in the camera, tracked online: the metric depth prior's tilt.
//!
//! The road-plane depth prior puts the ground `height` metres below the camera, along the down
//! direction of the mount as configured. A mount pitched 2° more than configured makes that
//! prior 12–19 % wrong (BENCHMARKS.md, depth prior). [`RoadNormalTracker`] measures the down
//! direction instead: four times a second, a pair of consecutive frames' road correspondences (below the image centre, the
//! outliers of a robust homography removed) are fitted with planar motion at the known focal
//! length (road normal, rotation, motion along the road); the straight pairs' road normals, as
//! pitch and roll, are kept over a window of [`WINDOW`] (about 20 s), and their median is the estimate once there are
//! [`MIN_PAIRS`] of them. Turning pairs are left out (a free fit trades yaw for roll), and so are
//! normals more than [`MAX_DEVIATION_DEG`] from the mount's (not the road under the car).
//!
//! Until then (a drive that starts in a long curve has no straight pairs: held-out seed 121
//! turns at 9°/s for its first 12 s) the road's tilt fitted with each step's length
//! ([`RoadNormalTracker::add_step_road`], the estimator's road measurement, the rotation known,
//! so turns included) stands in, the median of the last [`WINDOW`] of those.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

use super::flow::{consistent_matches, flow_both_ways, flow_pyramid, resize_to_width, FlowParams};
use super::intrinsics::{angles_of, down_of, fit_road_pair};
use super::pyramid::ImageF32;
use crate::core::camera::PinholeCamera;
use crate::core::frame::GrayImage;
use crate::core::geometry::Pose3;

/// Yaw above which a pair is a turn, radians (a free fit in a turn trades yaw for roll).
pub const MAX_YAW: f64 = 0.01;

/// Seconds between road measurements (the mount's tilt changes slowly).
pub const SAMPLE_PERIOD_S: f64 = 0.25;
/// Width the road flow runs at, pixels (frames are downscaled by halves to about this).
const FLOW_WIDTH: u32 = 640;

/// Straight pairs needed before the estimate replaces the mount's down direction.
pub const MIN_PAIRS: usize = 5;
/// Pairs the median runs over (the most recent).
pub const WINDOW: usize = 60;
/// The median replaces the mount's plane only when its standard error is at most this, degrees
/// (the synthetic drives give 0.07–0.3°; a 1° error costs about 6 % of the prior's depth).
pub const MAX_SIGMA_DEG: f64 = 0.5;
/// The flow starts from the predicted road motion only when the pair's predicted motion is at
/// least this many camera heights (2 m at 1.65 m: 2.5 Hz from 5 m/s, 5 Hz from 10 m/s, 10 Hz from
/// 20 m/s). Below, the flow finds the road unaided, and the prediction's own errors (the
/// network's step) would tilt the fit (+0.5–0.75° at 20 Hz, where steps are underestimated).
pub const PREWARP_MIN_HEIGHTS: f64 = 1.2;
/// A fitted road normal this far from the mount's is not the road, degrees.
pub const MAX_DEVIATION_DEG: f64 = 10.0;

/// Where the depth prior's down direction comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadNormalEstimate {
    /// Up direction of the road in the optical frame (unit): the measured one when
    /// [`is_measured`](Self::is_measured), else the mount's.
    pub up_in_camera: Vector3<f64>,
    /// Pitch of the estimate relative to the mount's, degrees (positive: the road is seen more
    /// from above, the camera looks further down than configured).
    pub pitch_offset_deg: f64,
    /// Roll of the estimate relative to the mount's, degrees.
    pub roll_offset_deg: f64,
    /// Straight pairs the median is over (offsets and σ are 0 and infinite below [`MIN_PAIRS`]).
    pub pairs: usize,
    /// Standard error of the median pitch, degrees (infinite when not estimated).
    pub sigma_deg: f64,
    /// Where the measured tilt comes from: the straight pairs or, before there are
    /// [`MIN_PAIRS`] of those, the steps' road measurements.
    pub source: TiltSource,
}

/// What a measured road tilt is the median of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TiltSource {
    /// The tracker's own straight pairs (`pairs` of them).
    StraightPairs,
    /// The road fitted with the steps' lengths (`pairs` of them), while fewer than
    /// [`MIN_PAIRS`] straight pairs are measured.
    StepRoads,
}

impl RoadNormalEstimate {
    /// Whether the measured plane is used: enough pairs and a standard error of at most
    /// [`MAX_SIGMA_DEG`] (else the mount as configured is).
    pub fn is_measured(&self) -> bool {
        self.pairs >= MIN_PAIRS && self.sigma_deg <= MAX_SIGMA_DEG
    }

    /// Confidence in the prior's tilt, `[0, 1]`: 0 on the configured mount alone, 0.5 at a
    /// standard error of 0.25°, towards 1 as it shrinks.
    pub fn confidence(&self) -> f64 {
        if !self.is_measured() || !self.sigma_deg.is_finite() {
            return 0.0;
        }
        1.0 / (1.0 + self.sigma_deg / 0.25)
    }
}

impl std::fmt::Display for RoadNormalEstimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = match self.source {
            TiltSource::StraightPairs => "straight pairs",
            TiltSource::StepRoads => "steps' road measurements (no straight pairs yet)",
        };
        if self.is_measured() {
            write!(
                f,
                "road plane measured over {} {what}: pitch {:+.2} deg, roll {:+.2} deg from the mount (sigma {:.2} deg)",
                self.pairs, self.pitch_offset_deg, self.roll_offset_deg, self.sigma_deg
            )
        } else if self.pairs >= MIN_PAIRS {
            write!(
                f,
                "road plane from the mount as configured: the {} {what} disagree (pitch {:+.2} deg, roll {:+.2} deg, sigma {:.2} deg > {MAX_SIGMA_DEG})",
                self.pairs, self.pitch_offset_deg, self.roll_offset_deg, self.sigma_deg
            )
        } else {
            write!(f, "road plane from the mount as configured ({} of {MIN_PAIRS} straight pairs measured)", self.pairs)
        }
    }
}

/// Online estimate of the road's down direction in the camera.
#[derive(Debug, Clone)]
pub struct RoadNormalTracker {
    mount_down: Vector3<f64>,
    /// (pitch, roll) of the recent straight pairs' road normals, radians (`intrinsics::down_of`).
    samples: VecDeque<(f64, f64)>,
    /// (pitch, roll) of the recent steps' fitted roads ([`Self::add_step_road`]), radians.
    step_roads: VecDeque<(f64, f64)>,
    /// The flow pyramid of the frame a due measurement starts from: (stamp, size, pyramid).
    armed: Option<(i64, (u32, u32), Vec<ImageF32>)>,
    /// Stamp of the last measurement.
    last_sample_ns: Option<i64>,
    /// The camera's last measured motion per second ([`Self::set_motion`]): rotation vector and
    /// translation in camera heights, `previous_from_current`.
    velocity: Option<(Vector3<f64>, Vector3<f64>)>,
}

impl RoadNormalTracker {
    /// A tracker for a camera whose road-up direction as mounted is `mount_up_in_camera`.
    pub fn new(mount_up_in_camera: Vector3<f64>) -> Self {
        let mount_down = -mount_up_in_camera.try_normalize(1e-9).unwrap_or_else(|| -Vector3::y());
        RoadNormalTracker {
            mount_down,
            samples: VecDeque::new(),
            step_roads: VecDeque::new(),
            armed: None,
            last_sample_ns: None,
            velocity: None,
        }
    }

    /// The camera's last measured step (`previous_from_current`, metres), `dt_s` long, and its
    /// height above the road. When a pair's predicted motion is long ([`PREWARP_MIN_HEIGHTS`]),
    /// its flow starts from the road motion this predicts: at low frame rates the road near the
    /// car moves and grows too much between two frames for the flow to find it unaided (2.5 Hz:
    /// a few metres per frame).
    pub fn set_motion(&mut self, previous_from_current: &Pose3, dt_s: f64, camera_height: f64) {
        let ok = dt_s > 0.0 && camera_height > 0.0 && crate::core::geometry::is_finite(previous_from_current);
        self.velocity = ok.then(|| {
            (
                previous_from_current.rotation.scaled_axis() / dt_s,
                previous_from_current.translation.vector / (camera_height * dt_s),
            )
        });
    }

    /// Forgets the last motion (the trajectory restarted): the next pairs' flow starts from zero.
    pub fn forget_motion(&mut self) {
        self.velocity = None;
    }

    /// The road homography (`X₂ ∝ H X₁` on normalised coordinates) the last motion predicts over
    /// `dt_s`, on the mount's road plane; `None` without a measured motion or below
    /// [`PREWARP_MIN_HEIGHTS`].
    fn predicted_homography(&self, dt_s: f64) -> Option<Matrix3<f64>> {
        let (omega, v) = self.velocity?;
        let r = Rotation3::new(omega * dt_s);
        let t = v * dt_s;
        if t.norm() < PREWARP_MIN_HEIGHTS {
            return None;
        }
        // A road point X₁ has downᵀX₁ = 1 (unit height); X₂ = Rᵀ (X₁ − t) = Rᵀ (I − t downᵀ) X₁.
        Some(r.inverse().into_inner() * (Matrix3::identity() - t * self.mount_down.transpose()))
    }

    /// Adds one pair's correspondences `(p_previous, p_current)` in pixels from the principal
    /// point of a camera of focal length `f` (square pixels), `huber` the flow's accuracy in those
    /// pixels, of an image `size` = (width, height) pixels. Only those well below the principal
    /// point and away from the sides are used. Returns whether the pair was used.
    pub fn add_matches(
        &mut self,
        matches: &[(Vector2<f64>, Vector2<f64>)],
        f: f64,
        huber: f64,
        size: (f64, f64),
    ) -> bool {
        let Some(fit) = fit_road_pair(matches, size, f, &self.mount_down, huber, 0.5 * huber) else {
            return false;
        };
        fit.yaw.abs() < MAX_YAW && keep_recent(&mut self.samples, &self.mount_down, &fit.down)
    }

    /// Adds the road's up direction (in the camera) fitted with a step's length (the estimator's
    /// road measurement: the step's rotation known, so turning pairs count too). Used while fewer
    /// than [`MIN_PAIRS`] straight pairs are measured; one more than [`MAX_DEVIATION_DEG`] from
    /// the mount's is not the road. Returns whether it was kept.
    pub fn add_step_road(&mut self, up_in_camera: &Vector3<f64>) -> bool {
        let Some(down) = (-up_in_camera).try_normalize(1e-9) else { return false };
        down.iter().all(|v| v.is_finite()) && keep_recent(&mut self.step_roads, &self.mount_down, &down)
    }

    /// Feeds the next frame of the stream (`stamp_ns` increasing), from `camera`. Every
    /// [`SAMPLE_PERIOD_S`] it measures the road between two consecutive frames: dense flow at
    /// [`FLOW_WIDTH`] pixels wide, forward–backward checked (the coarser flow the network takes
    /// tilts the fit by 0.5–0.8°). About 30 ms on the sampled frame, nothing on the others.
    /// Returns whether a pair was added.
    pub fn observe(&mut self, stamp_ns: i64, image: &GrayImage, camera: &PinholeCamera) -> bool {
        let size = (image.width, image.height);
        if !self.is_due(stamp_ns) || (camera.width, camera.height) != size {
            self.armed = None;
            return false;
        }
        let base = resize_to_width(image, FLOW_WIDTH);
        // The first frame of a due pair is kept; the next one completes it.
        let Some((armed_ns, _, p0)) = self.armed.take().filter(|(t, s, _)| *t < stamp_ns && *s == size) else {
            self.armed = Some((stamp_ns, size, flow_pyramid(base, &FlowParams::MEDIUM)));
            return false;
        };
        self.last_sample_ns = Some(stamp_ns);
        let s = image.width as f64 / p0[0].width as f64;
        let (cx, cy, aspect) = (camera.cx, camera.cy, camera.fx / camera.fy);
        let to_camera = |p: Vector2<f64>| {
            let q = (p.add_scalar(0.5) * s).add_scalar(-0.5);
            Vector2::new(q.x - cx, (q.y - cy) * aspect)
        };
        let from_camera = |c: Vector2<f64>| {
            let q = Vector2::new(c.x + cx, c.y / aspect + cy);
            (q.add_scalar(0.5) / s).add_scalar(-0.5)
        };
        // Through H (on "pixels at focal fx from the principal point"); None behind the camera.
        let f = camera.fx;
        let apply = |h: &Matrix3<f64>, c: Vector2<f64>| {
            let y = h * Vector3::new(c.x / f, c.y / f, 1.0);
            (y.z > 1e-6).then(|| Vector2::new(f * y.x / y.z, f * y.y / y.z))
        };
        // With a predicted road motion, the current frame is warped onto the previous one along
        // it, and the flow only has to find what the prediction missed.
        let homography = self.predicted_homography((stamp_ns - armed_ns) as f64 * 1e-9);
        let p1 = match &homography {
            Some(h) => flow_pyramid(warp(&base, |p| apply(h, to_camera(p)).map(from_camera)), &FlowParams::MEDIUM),
            None => flow_pyramid(base, &FlowParams::MEDIUM),
        };
        let (Ok(fwd), Ok(bwd)) = flow_both_ways(&p0, &p1, &FlowParams::MEDIUM) else {
            return false;
        };
        let matches: Vec<(Vector2<f64>, Vector2<f64>)> = consistent_matches(&fwd, &bwd, 6, 0.75)
            .into_iter()
            .filter_map(|(a, b)| {
                let b = to_camera(b);
                let b = match &homography {
                    Some(h) => apply(h, b)?,
                    None => b,
                };
                Some((to_camera(a), b))
            })
            .collect();
        let huber = (image.width as f64 / FLOW_WIDTH as f64).max(1.0);
        self.add_matches(&matches, camera.fx, huber, (image.width as f64, image.height as f64 * aspect))
    }

    /// Whether a frame stamped `stamp_ns` is one [`Self::observe`] measures (a
    /// [`SAMPLE_PERIOD_S`] after the last measurement); the others it only lets go.
    pub fn is_due(&self, stamp_ns: i64) -> bool {
        self.last_sample_ns.is_none_or(|t| (stamp_ns - t) as f64 * 1e-9 >= SAMPLE_PERIOD_S)
    }

    /// The estimate: the median of the recent straight pairs once there are [`MIN_PAIRS`], else
    /// that of the recent steps' roads once there are as many, else the mount as configured.
    pub fn estimate(&self) -> RoadNormalEstimate {
        let (samples, source) = if self.samples.len() >= MIN_PAIRS || self.step_roads.len() < MIN_PAIRS {
            (&self.samples, TiltSource::StraightPairs)
        } else {
            (&self.step_roads, TiltSource::StepRoads)
        };
        let (mount_pitch, mount_roll) = angles_of(&self.mount_down);
        let n = samples.len();
        if n < MIN_PAIRS {
            return RoadNormalEstimate {
                up_in_camera: -self.mount_down,
                pitch_offset_deg: 0.0,
                roll_offset_deg: 0.0,
                pairs: n,
                sigma_deg: f64::INFINITY,
                source,
            };
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let pitches: Vec<f64> = samples.iter().map(|s| s.0).collect();
        let pitch = median(pitches.clone());
        let roll = median(samples.iter().map(|s| s.1).collect());
        // Median absolute deviation → σ of one sample → standard error of the median.
        let mad = median(pitches.iter().map(|p| (p - pitch).abs()).collect());
        let sigma = 1.4826 * mad * 1.2533 / (n as f64).sqrt();
        let used = sigma.to_degrees() <= MAX_SIGMA_DEG;
        RoadNormalEstimate {
            up_in_camera: if used { -down_of(pitch, roll) } else { -self.mount_down },
            pitch_offset_deg: (pitch - mount_pitch).to_degrees(),
            roll_offset_deg: (roll - mount_roll).to_degrees(),
            pairs: n,
            sigma_deg: sigma.to_degrees(),
            source,
        }
    }
}

/// Adds `down`'s (pitch, roll) to `window` (the last [`WINDOW`] kept) unless it is more than
/// [`MAX_DEVIATION_DEG`] from `mount_down` (not the road under the car). Returns whether it was
/// kept.
fn keep_recent(window: &mut VecDeque<(f64, f64)>, mount_down: &Vector3<f64>, down: &Vector3<f64>) -> bool {
    if down.angle(mount_down) > MAX_DEVIATION_DEG.to_radians() {
        return false;
    }
    if window.len() == WINDOW {
        window.pop_front();
    }
    window.push_back(angles_of(down));
    true
}

/// `image` resampled at `source_of(pixel)` (bilinear; 0 where there is none).
fn warp(image: &ImageF32, source_of: impl Fn(Vector2<f64>) -> Option<Vector2<f64>> + Sync) -> ImageF32 {
    use rayon::prelude::*;
    let (w, h) = (image.width, image.height);
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            if let Some(p) = source_of(Vector2::new(x as f64, y as f64)) {
                if p.x >= 0.0 && p.y >= 0.0 && p.x <= (w - 1) as f64 && p.y <= (h - 1) as f64 {
                    *out = image.sample(p.x as f32, p.y as f32);
                }
            }
        }
    });
    ImageF32 { width: w, height: h, data }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// Exact road correspondences of a camera `height` metres above the road, pitched down by
    /// `pitch` (radians), moving `forward` metres along the road, focal `f`.
    fn road_pair(f: f64, pitch: f64, forward: f64, yaw: f64) -> Vec<(Vector2<f64>, Vector2<f64>)> {
        let down = down_of(pitch, 0.0);
        let along = (Vector3::z() - down * down.z).normalize();
        let height = 1.5;
        let r = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(-down), yaw);
        let mut out = Vec::new();
        for v in (20..180).step_by(6) {
            for u in (-280..280).step_by(12) {
                let ray = Vector3::new(u as f64 / f, v as f64 / f, 1.0);
                let s = height / ray.dot(&down);
                if !(s > 0.0 && s < 60.0) {
                    continue;
                }
                let p = ray * s;
                let q = r.inverse() * (p - along * forward);
                if q.z <= 0.1 {
                    continue;
                }
                out.push((Vector2::new(u as f64, v as f64), Vector2::new(f * q.x / q.z, f * q.y / q.z)));
            }
        }
        out
    }

    #[test]
    fn measures_a_pitch_the_mount_does_not_know() {
        let f = 400.0;
        let mut tracker = RoadNormalTracker::new(-Vector3::y());
        for i in 0..8 {
            let pitch = 2.5f64.to_radians() + (i as f64 - 3.5) * 1e-3;
            assert!(tracker.add_matches(&road_pair(f, pitch, 1.0, 0.0), f, 0.5, (640.0, 384.0)));
            let e = tracker.estimate();
            assert_eq!(e.is_measured(), i + 1 >= MIN_PAIRS, "{e}");
        }
        let e = tracker.estimate();
        assert!((e.pitch_offset_deg - 2.5).abs() < 0.1, "{e}");
        assert!(e.roll_offset_deg.abs() < 0.1, "{e}");
        assert!(e.confidence() > 0.5, "{e}");
        let expected_up = -down_of(2.5f64.to_radians(), 0.0);
        assert!(e.up_in_camera.angle(&expected_up) < 0.1f64.to_radians());
    }

    #[test]
    fn the_steps_roads_stand_in_until_there_are_straight_pairs() {
        let f = 400.0;
        let mut tracker = RoadNormalTracker::new(-Vector3::y());
        // A drive starting in a curve: the steps' road fits say the camera looks 4° down and
        // rolls 1.5°; no straight pair yet.
        let fitted_up = |k: usize| -down_of((4.0 + 0.02 * k as f64).to_radians(), 1.5f64.to_radians());
        for k in 0..MIN_PAIRS {
            assert!(!tracker.estimate().is_measured());
            assert!(tracker.add_step_road(&fitted_up(k)));
        }
        let e = tracker.estimate();
        assert!(e.is_measured() && e.source == TiltSource::StepRoads, "{e}");
        assert!((e.pitch_offset_deg - 4.04).abs() < 0.01 && (e.roll_offset_deg - 1.5).abs() < 0.01, "{e}");
        assert!(e.to_string().contains("steps' road measurements"), "{e}");
        // Something more than MAX_DEVIATION_DEG off is not the road.
        assert!(!tracker.add_step_road(&-down_of(20f64.to_radians(), 0.0)));
        assert!(!tracker.add_step_road(&Vector3::new(f64::NAN, -1.0, 0.0)));
        // Once its own straight pairs are measured, they are the estimate.
        for _ in 0..MIN_PAIRS {
            assert!(tracker.add_matches(&road_pair(f, 2f64.to_radians(), 1.0, 0.0), f, 0.5, (640.0, 384.0)));
        }
        let e = tracker.estimate();
        assert!(e.source == TiltSource::StraightPairs && (e.pitch_offset_deg - 2.0).abs() < 0.1, "{e}");
    }

    #[test]
    fn the_last_motion_predicts_the_road_homography() {
        let f = 400.0;
        let pitch = 3f64.to_radians();
        let mut tracker = RoadNormalTracker::new(-down_of(pitch, 0.0));
        assert!(tracker.predicted_homography(0.4).is_none(), "no motion measured yet");
        // 10 m/s along the road, measured over a 0.1 s step; the pair is 0.4 s long: 4 m.
        let down = down_of(pitch, 0.0);
        let along = (Vector3::z() - down * down.z).normalize();
        let step = Pose3::from_parts(nalgebra::Translation3::from(along * 1.0), nalgebra::UnitQuaternion::identity());
        tracker.set_motion(&step, 0.1, 1.5);
        let h = tracker.predicted_homography(0.4).unwrap();
        let pairs = road_pair(f, pitch, 4.0, 0.0);
        assert!(pairs.len() > 100);
        for (a, b) in pairs {
            let y = h * Vector3::new(a.x / f, a.y / f, 1.0);
            let predicted = Vector2::new(f * y.x / y.z, f * y.y / y.z);
            assert!((predicted - b).norm() < 1e-6, "{a} -> {predicted} vs {b}");
        }
        assert!(tracker.predicted_homography(0.15).is_none(), "1.5 m: the flow needs no help");
        tracker.forget_motion();
        assert!(tracker.predicted_homography(0.4).is_none());
    }

    #[test]
    fn turns_and_far_off_planes_are_left_out() {
        let f = 400.0;
        let mut tracker = RoadNormalTracker::new(-Vector3::y());
        assert!(!tracker.add_matches(&road_pair(f, 0.0, 1.0, 0.02), f, 0.5, (640.0, 384.0)), "a turn");
        assert!(
            !tracker.add_matches(&road_pair(f, 20f64.to_radians(), 1.0, 0.0), f, 0.5, (640.0, 384.0)),
            "20 deg off"
        );
        assert!(!tracker.add_matches(&road_pair(f, 0.0, 0.0, 0.0), f, 0.5, (640.0, 384.0)), "standing still");
        assert!(!tracker.add_matches(&[], f, 0.5, (640.0, 384.0)));
        let e = tracker.estimate();
        assert!(!e.is_measured());
        assert_eq!(e.confidence(), 0.0);
        assert_eq!(e.up_in_camera, -Vector3::y());
        assert!(e.to_string().contains("as configured"), "{e}");

        // Pairs that disagree by ±3° leave the mount's plane in use, and say so.
        for i in 0..8 {
            let pitch = if i % 2 == 0 { 3f64 } else { -3.0 }.to_radians() + i as f64 * 1e-3;
            assert!(tracker.add_matches(&road_pair(f, pitch, 1.0, 0.0), f, 0.5, (640.0, 384.0)));
        }
        let e = tracker.estimate();
        assert_eq!(e.pairs, 8);
        assert!(!e.is_measured() && e.sigma_deg > MAX_SIGMA_DEG, "{e}");
        assert_eq!(e.up_in_camera, -Vector3::y());
        assert!(e.to_string().contains("disagree"), "{e}");
    }
}
