//! The length and direction of a step measured on the road: the network's rotation kept, how
//! far and which way the camera went read from how the road in front of the car moved.
//!
//! The road plane is the only structure whose distance is known (camera height and the road's
//! tilt, [`crate::model::input::road_plane_depth`]). For a road pixel `p` of the first frame at
//! plane depth `d`, the point `X = d·K⁻¹p` seen after the step (`R`, `s·t`) lands at
//! `π(K·Rᵀ(X − s·t))`. The second frame is first warped back along the road motion the step
//! predicts (`s = 1`), so the flow only has to find what the prediction missed: unaided, the
//! flow of the near road, tens of pixels per frame and weakly textured, comes out short (the
//! network's input flow, on a rendered drive, by a third at the bottom rows). The
//! correspondences are then fitted with the length factor `s`, the direction of `t` (the
//! network's as a prior, within its reported error) and the road's tilt (robust Gauss–Newton);
//! what the fit cannot explain (a car, a kerb, a shadow's edge) is not road. The direction
//! matters for the length: a few degrees wrong, the near road is warped pixels off and the fit
//! explains little of it (real frames 0.3 s apart: 10 of 16 pairs unmeasured with the
//! network's direction kept). [`LengthFusion`] weighs the factor against the network's own
//! length.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Matrix5, Rotation3, Vector2, Vector3, Vector5};

use crate::core::geometry::Pose3;
use crate::model::input::GridCamera;
use crate::priors::flow::{dense_flow_between, flow_pyramid, FlowError, FlowParams};
use crate::priors::pyramid::ImageF32;

/// Road pixels farther than this are not used, metres (their flow barely depends on the length).
pub const MAX_ROAD_DEPTH: f64 = 25.0;
/// Road pixels more than this far to the side of the camera are not used, metres (parked cars,
/// kerbs and walls stand there).
pub const MAX_LATERAL: f64 = 4.0;
/// A pixel whose position the step's length moves by less than this is not used, pixels of
/// the 320-wide flow image.
pub const MIN_SENSITIVITY: f64 = 0.6;
/// A pixel further than this from the best length's prediction is not road, pixels of the
/// 320-wide flow image.
pub const MAX_RESIDUAL: f64 = 0.7;
/// Spacing of the road samples, pixels.
const SAMPLE_STEP: usize = 2;
/// Pixels at the image border are not used (the flow there is extrapolated).
const BORDER: usize = 4;
/// Gauss–Newton iterations of the fit.
const FIT_ITERATIONS: usize = 8;
/// Finite-difference step of the fit's Jacobian.
const FIT_STEP: f64 = 1e-5;
/// The fitted tilt is kept within this of the view's road, radians (5°).
pub const MAX_TILT: f64 = 0.087;
/// A fitted length factor beyond e^±this is not a measurement of this step.
const MAX_LOG_FACTOR: f64 = 1.0;
/// Neighbouring samples' flow is correlated (the flow is smooth over about a patch); the
/// standard error counts one independent measurement per this many inliers.
const CORRELATED_SAMPLES: f64 = 16.0;
/// The standard error is at least this (in `ln`): the road plane's own error (a tilt 0.15° off
/// is 1 % of its depth) and the network's rotation error are not in the samples' spread.
pub const MIN_SIGMA_LOG: f64 = 0.02;
/// Fewest inliers for a measurement.
pub const MIN_INLIERS: usize = 40;
/// The smallest share of the road samples a fit must explain to be a measurement: below it the
/// fit has locked onto something else (on a held-out 2.5 Hz drive, fits explaining 7–10 % gave
/// lengths 30–35 % short with the tilt at its bound; the real clip's fits explain 21–86 %).
pub const MIN_EXPLAINED: f64 = 0.15;
/// The flow on the warped road: the fast preset (no variational refinement: a quarter of the
/// time, and after the second warp as accurate) down to full resolution, without the coarse
/// search (what is left to find is small, and the road's repeating marks would lure it).
const ROAD_FLOW: FlowParams = FlowParams { finest_level: 0, coarse_search: 0, ..FlowParams::FAST };
/// Pyramid levels of that flow (it reaches about a patch at the coarsest: ±16 pixels).
const ROAD_FLOW_LEVELS: usize = 3;
/// A first measurement further than this from the step (in `ln`) is measured again, warped
/// along it (the flow of what the warp missed comes out short: on rendered pairs a single pass
/// is 1.4 % off on average and up to 14 %, two 0.8 % and 2.4 %).
const REWARP_LOG_FACTOR: f64 = 0.03;
/// Warps (and measurements) of a pair at most (2.5 Hz drives: with two, 1.9 / 1.5 % t_err; with
/// three, 1.5 / 1.1 %).
pub const MAX_WARPS: usize = 3;
/// Likewise a measured direction further than this from the step's, radians.
const REWARP_TURN: f64 = 0.01;
/// The smallest standard error of the measured direction reported, radians (0.5°). Set from
/// the real KITTI clip, whose pairs are 0.3–1.6° off with fits that claim a tenth of that (with
/// 0.3°: RMS 1.8σ across travel there); the synthetic drives are then underconfident.
pub const MIN_TURN_SIGMA: f64 = 0.0087;
/// The smallest standard error of the measured length's `ln` reported, likewise from the real
/// clip (its road lengths are about 4 % off, RMS, with fits that claim 2 %; with 3 %: RMS 1.3σ);
/// the weighing uses the fit's own.
pub const MIN_REPORTED_SIGMA_LOG: f64 = 0.04;

/// A road correspondence: a pixel of the first frame and where it is seen in the second.
pub type RoadMatch = (Vector2<f64>, Vector2<f64>);

/// The road as one camera sees it: intrinsics in the pixels of the images measured, and the
/// road plane below it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadView {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Up direction of the road in the optical frame (unit).
    pub up: Vector3<f64>,
    /// Camera height above the road, metres.
    pub height: f64,
}

impl RoadView {
    /// The road under a camera whose intrinsics on the images measured are `camera`, the road's
    /// up direction `up` (optical frame) and the camera `height` metres above it.
    pub fn new(camera: &GridCamera, up: Vector3<f64>, height: f64) -> Self {
        let (fx, fy, cx, cy) = (camera.fx as f64, camera.fy as f64, camera.cx as f64, camera.cy as f64);
        RoadView { fx, fy, cx, cy, up, height }
    }

    /// The road point seen at pixel `p`, in the camera frame; `None` above the horizon or beyond
    /// [`MAX_ROAD_DEPTH`].
    pub fn point(&self, p: &Vector2<f64>) -> Option<Vector3<f64>> {
        let ray = Vector3::new((p.x - self.cx) / self.fx, (p.y - self.cy) / self.fy, 1.0);
        let down = -self.up.dot(&ray);
        let depth = self.height / down;
        (down > 1e-6 && depth <= MAX_ROAD_DEPTH).then(|| ray * depth)
    }

    /// How far the position of the point `x` (camera frame) moves per unit of the step's
    /// length factor, the step's translation in that frame being `b`, pixels.
    fn sensitivity(&self, x: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        let z2 = x.z * x.z;
        Vector2::new(self.fx * (x.x * b.z - b.x * x.z) / z2, self.fy * (x.y * b.z - b.y * x.z) / z2).norm()
    }

    fn project(&self, x: &Vector3<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * x.x / x.z + self.cx, self.fy * x.y / x.z + self.cy)
    }

    /// Where road pixel `p` of the first frame is seen after `step` (`previous_from_current`).
    fn moved(&self, p: &Vector2<f64>, step: &Pose3) -> Option<Vector2<f64>> {
        let x = step.inverse_transform_point(&self.point(p)?.into());
        (x.z > 1e-3).then(|| self.project(&x.coords))
    }
}

/// The road's measurement of a step's length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadScale {
    /// The factor the step's translation is to be multiplied by.
    pub factor: f64,
    /// Standard error of `ln(factor)` from the fit's residuals alone (at least
    /// [`MIN_SIGMA_LOG`]): what the factor is weighed with.
    pub fit_sigma_log: f64,
    /// Standard error of `ln(factor)` as reported in the step's covariance: the fit's, divided
    /// by the square root of the share of road samples explained, at least
    /// [`MIN_REPORTED_SIGMA_LOG`].
    pub sigma_log: f64,
    /// Pitch of the road fitted with it, relative to the view's, degrees.
    pub pitch_deg: f64,
    /// Roll of the road fitted with it, relative to the view's, degrees.
    pub roll_deg: f64,
    /// The road's up direction fitted with it (the view's tilted by `pitch_deg` and
    /// `roll_deg`), unit, in the first camera's frame.
    pub up: Vector3<f64>,
    /// The direction of travel measured with it, unit, in the first camera's frame.
    pub direction: Vector3<f64>,
    /// The turn from the step's direction to it, radians (about the second camera's y and x
    /// axes: yaw, pitch).
    pub turn: Vector2<f64>,
    /// Standard error of the turn (yaw, pitch) as reported, radians: the fit's (the prior
    /// counted), inflated as `sigma_log` is, at least [`MIN_TURN_SIGMA`], at most the prior's.
    pub turn_sigma: Vector2<f64>,
    /// Road samples whose motion the factor explains.
    pub inliers: usize,
    /// Road samples the step's length moves enough to be measured.
    pub candidates: usize,
}

/// Measures the length and direction of `step` (`previous_from_current`, its rotation trusted;
/// its direction within `direction_sigma`, radians, about the second camera's y and x axes) on
/// the road between `previous` and `current` (images of the same camera, `view`), the road's
/// tilt fitted with them. While a measurement moves the step by more than 3 % or 0.6°, the road
/// is warped again along the measured step and measured once more (at most [`MAX_WARPS`]
/// warps). `Ok(None)` when too little road is seen or explained.
pub fn measure_step(
    previous: &ImageF32,
    current: &ImageF32,
    view: &RoadView,
    step: &Pose3,
    direction_sigma: Vector2<f64>,
) -> Result<Option<RoadScale>, FlowError> {
    measure_step_from(previous, current, view, step, direction_sigma, None)
}

/// [`measure_step`], the road first warped along `first_warp` (the step's translation as
/// predicted otherwise, first camera's frame) instead of along `step`'s own: the prior on the
/// direction stays `step`'s, and the factor and turn found are relative to `step`. A warp
/// closer to the truth leaves the flow less to find, and fewer warps to come.
pub fn measure_step_from(
    previous: &ImageF32,
    current: &ImageF32,
    view: &RoadView,
    step: &Pose3,
    direction_sigma: Vector2<f64>,
    first_warp: Option<Vector3<f64>>,
) -> Result<Option<RoadScale>, FlowError> {
    let (w, h) = (previous.width, previous.height);
    if (current.width, current.height) != (w, h) {
        return Err(FlowError::SizeMismatch((w, h), (current.width, current.height)));
    }
    let prior = DirectionPrior { turn: Vector2::zeros(), sigma: direction_sigma };
    let length = step.translation.vector.norm();
    // The step the road is warped along, and its length factor and the turn of its direction
    // (as the fit turns it) relative to `step`.
    let mut warp = (*step, 1.0, Vector2::zeros());
    if let Some(t) = first_warp.filter(|t| t.norm() > 1e-9 && t.iter().all(|v| v.is_finite()) && length > 1e-9) {
        let r_t = step.rotation.inverse();
        warp.0.translation.vector = t;
        warp = (warp.0, t.norm() / length, turn_between(&(r_t * step.translation.vector), &(r_t * t)));
    }
    let mut total: Option<RoadScale> = None;
    for _ in 0..MAX_WARPS {
        let (again, factor, turn) = warp;
        // The step's direction, seen from the one warped along, is the prior's centre.
        let prior = DirectionPrior { turn: -turn, ..prior };
        let Some(r) = measure(&road_matches(previous, current, view, &again)?, view, &again, &prior) else {
            break;
        };
        let (factor_change, turn_change) = (r.factor, r.turn);
        let measured = RoadScale { factor: r.factor * factor, turn: r.turn + turn, ..r };
        warp.0.translation.vector = measured.direction * (length * measured.factor);
        (warp.1, warp.2) = (measured.factor, measured.turn);
        total = Some(measured);
        if factor_change.ln().abs() <= REWARP_LOG_FACTOR && turn_change.norm() <= REWARP_TURN {
            break;
        }
    }
    Ok(total)
}

/// The turn (about the y axis, then the x axis: yaw, pitch, radians; as [`measure`] turns a
/// step's direction) that takes the direction of `from` to that of `to`.
fn turn_between(from: &Vector3<f64>, to: &Vector3<f64>) -> Vector2<f64> {
    let (u, v) = (from.normalize(), to.normalize());
    // Ry(yaw)·u has v's x component; then Rx(pitch) takes its (y, z) to v's.
    let (a, b) = (u.x, u.z);
    let r = a.hypot(b);
    if r < 1e-12 {
        return Vector2::zeros();
    }
    // x' = a·cos(yaw) + b·sin(yaw) = r·sin(yaw + φ), φ = atan2(a, b).
    let phi = a.atan2(b);
    let yaw = (v.x / r).clamp(-1.0, 1.0).asin() - phi;
    let turned = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw) * u;
    let pitch = v.z.atan2(v.y) - turned.z.atan2(turned.y);
    let wrap = |a: f64| (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    Vector2::new(wrap(yaw), wrap(pitch))
}

/// What is known of a step's direction before the road is measured: the turn (radians, about
/// the second camera's y and x axes) that takes the step's direction to the prior's centre, and
/// its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DirectionPrior {
    /// The prior's centre relative to the step measured, radians (yaw, pitch).
    pub turn: Vector2<f64>,
    /// Its standard deviation, radians (yaw, pitch).
    pub sigma: Vector2<f64>,
}

/// The road correspondences (first frame's pixel, second frame's pixel) of a pair: the current
/// frame warped back along the road motion `step` predicts, and the flow between the first frame
/// and it over the road rows. Empty when the step leaves too few road rows in view.
fn road_matches(
    previous: &ImageF32,
    current: &ImageF32,
    view: &RoadView,
    step: &Pose3,
) -> Result<Vec<RoadMatch>, FlowError> {
    let (w, h) = (previous.width, previous.height);
    let centre = w as f64 / 2.0;
    let inside = |q: &Vector2<f64>| q.x >= 0.0 && q.y >= 0.0 && q.x <= (w - 1) as f64 && q.y <= (h - 1) as f64;
    // The road rows: from a few rows above the farthest road pixel used (so that the flow's
    // patches there have context) down to the last row the step keeps in view.
    let first_row = (0..h)
        .find(|&y| (0..w).step_by(8).any(|x| view.point(&Vector2::new(x as f64, y as f64)).is_some()))
        .map(|y| y.saturating_sub(8))
        .unwrap_or(h);
    let end_row = (first_row..h)
        .rev()
        .find(|&y| view.moved(&Vector2::new(centre, y as f64), step).is_some_and(|q| inside(&q)))
        .map_or(first_row, |y| y + 1);
    if end_row - first_row < 6 * BORDER {
        return Ok(Vec::new());
    }
    let rows = first_row..end_row;
    let band = |image: &ImageF32| ImageF32 {
        width: w,
        height: rows.len(),
        data: image.data[rows.start * w..rows.end * w].to_vec(),
    };
    // The current frame warped back along the predicted road motion (the first frame's own
    // value where it predicts none, so that nothing there looks like motion).
    let mut warped = band(previous);
    for y in rows.clone() {
        for x in 0..w {
            if let Some(q) = view.moved(&Vector2::new(x as f64, y as f64), step).filter(|q| inside(q)) {
                warped.data[(y - rows.start) * w + x] = current.sample(q.x as f32, q.y as f32);
            }
        }
    }
    let pyramid = |image: ImageF32| {
        let mut p = flow_pyramid(image, &ROAD_FLOW);
        p.truncate(ROAD_FLOW_LEVELS);
        p
    };
    let residual = dense_flow_between(&pyramid(band(previous)), &pyramid(warped), &ROAD_FLOW)?;
    let mut matches = Vec::new();
    for y in (first_row + BORDER..end_row - BORDER).step_by(SAMPLE_STEP) {
        for x in (BORDER..w - BORDER).step_by(SAMPLE_STEP) {
            let p = Vector2::new(x as f64, y as f64);
            let (du, dv) = residual.at(x, y - first_row);
            // Pixel p matches p + residual in the warped frame, which shows the current frame
            // where the prediction moves that pixel.
            if let Some(q) = view.moved(&(p + Vector2::new(du as f64, dv as f64)), step).filter(|q| inside(q)) {
                matches.push((p, q));
            }
        }
    }
    Ok(matches)
}

/// The factor `s` by which the translation of `step` (`previous_from_current`) best explains
/// the road correspondences `matches` (first frame's pixel, second frame's pixel), fitted
/// together with the direction of travel (`prior` on it: the network's) and the road's tilt
/// (pitch and roll from `view.up`): a tilt of the plane changes every road depth, and left out
/// it goes into the length (2° is 12–19 %); the pair's own tilt follows the car's pitching,
/// which a tilt tracked over seconds does not. Robust Gauss–Newton (Cauchy weights), the tilt
/// kept within [`MAX_TILT`] (a fit at that bound is kept, not refused: the bound stops a tilt
/// running away, it does not say the length is wrong); `None` when too few are road
/// the step's length moves, or the fit explains less than [`MIN_EXPLAINED`] of them.
pub fn measure(matches: &[RoadMatch], view: &RoadView, step: &Pose3, prior: &DirectionPrior) -> Option<RoadScale> {
    let t = step.translation.vector;
    if !(t.norm() > 1e-6 && t.iter().all(|v| v.is_finite())) {
        return None;
    }
    let r_t = step.rotation.inverse().to_rotation_matrix();
    let b = r_t * t;
    // The samples the length moves enough: (first-frame ray, observed pixel).
    let samples: Vec<(Vector3<f64>, Vector2<f64>)> = matches
        .iter()
        .filter_map(|(p, observed)| {
            let x = view.point(p)?;
            let a = r_t * x;
            let moved = a - b;
            (x.x.abs() <= MAX_LATERAL && moved.z > 1e-3 && view.sensitivity(&moved, &b) >= MIN_SENSITIVITY)
                .then(|| (x / x.z, *observed))
        })
        .collect();
    if samples.len() < MIN_INLIERS {
        return None;
    }
    // Parameters: ln s, pitch and roll of the plane (radians, about the camera's x and z axes),
    // and the direction of travel turned about the second camera's y and x axes (radians).
    // The plane's up direction and the step's translation under parameters theta; a sample's
    // residual under them (its ray also rotated into the second camera, Rᵀ·ray).
    let model = |theta: &Vector5<f64>| {
        let up = Rotation3::from_axis_angle(&Vector3::x_axis(), theta[1])
            * Rotation3::from_axis_angle(&Vector3::z_axis(), theta[2])
            * view.up;
        let turn = Rotation3::from_axis_angle(&Vector3::x_axis(), theta[4])
            * Rotation3::from_axis_angle(&Vector3::y_axis(), theta[3]);
        (up, turn * b * theta[0].exp())
    };
    let residual = |(up, shift): &(Vector3<f64>, Vector3<f64>),
                    (ray, rotated, observed): &(Vector3<f64>, Vector3<f64>, Vector2<f64>)| {
        let down = -up.dot(ray);
        let x = rotated * (view.height / down) - shift;
        (down > 1e-6 && x.z > 1e-3).then(|| view.project(&x) - observed)
    };
    let samples: Vec<_> = samples.into_iter().map(|(ray, observed)| (ray, r_t * ray, observed)).collect();
    // The prior's information (per pixel² of the nominal residual, the samples' correlation
    // counted), none on the length and the tilt; its centre.
    let information = |sigma: f64| CORRELATED_SAMPLES * (0.5 * MAX_RESIDUAL).powi(2) / (sigma * sigma).max(1e-12);
    let prior_information = Vector5::new(0.0, 0.0, 0.0, information(prior.sigma.x), information(prior.sigma.y));
    let prior_centre = Vector5::new(0.0, 0.0, 0.0, prior.turn.x, prior.turn.y);
    let mut theta = Vector5::zeros();
    let mut normal = Matrix5::zeros();
    for iteration in 0..FIT_ITERATIONS {
        let at = model(&theta);
        let shifted: [_; 5] = std::array::from_fn(|k| {
            let mut t = theta;
            t[k] += FIT_STEP;
            model(&t)
        });
        let (mut jtj, mut jtr) = (
            Matrix5::<f64>::from_diagonal(&prior_information),
            prior_information.component_mul(&(theta - prior_centre)),
        );
        // Cauchy weight; the first pass with a wide scale, then the flow's accuracy.
        let c = if iteration == 0 { 4.0 * MAX_RESIDUAL } else { 0.5 * MAX_RESIDUAL };
        for sample in &samples {
            let Some(r) = residual(&at, sample) else { continue };
            let weight = 1.0 / (1.0 + r.norm_squared() / (c * c));
            let mut j = nalgebra::Matrix2x5::<f64>::zeros();
            for (k, m) in shifted.iter().enumerate() {
                let Some(rk) = residual(m, sample) else { continue };
                j.set_column(k, &((rk - r) / FIT_STEP));
            }
            jtj += j.transpose() * j * weight;
            jtr += j.transpose() * r * weight;
        }
        let delta = -(jtj.try_inverse()? * jtr);
        theta += delta;
        theta[1] = theta[1].clamp(-MAX_TILT, MAX_TILT);
        theta[2] = theta[2].clamp(-MAX_TILT, MAX_TILT);
        normal = jtj;
        if delta.norm() < 1e-6 {
            break;
        }
    }
    let at = model(&theta);
    let residuals: Vec<f64> = samples.iter().filter_map(|sample| residual(&at, sample)).map(|r| r.norm()).collect();
    let inliers: Vec<f64> = residuals.iter().copied().filter(|r| *r <= MAX_RESIDUAL).collect();
    let explained = inliers.len() as f64 / samples.len() as f64;
    if inliers.len() < MIN_INLIERS
        || explained < MIN_EXPLAINED
        || !theta.iter().all(|v| v.is_finite())
        || theta[0].abs() > MAX_LOG_FACTOR
    {
        return None;
    }
    // The fit's covariance from the inliers' spread, counting one independent sample per
    // CORRELATED_SAMPLES.
    let variance = inliers.iter().map(|r| r * r).sum::<f64>() / (inliers.len() as f64 - 5.0).max(1.0);
    let covariance = normal.try_inverse()? * variance * CORRELATED_SAMPLES;
    let fit_sigma = covariance[(0, 0)].max(0.0).sqrt().max(MIN_SIGMA_LOG);
    // Reported errors: the fit's, inflated where little of the road region fits (real frames),
    // at least what the real clip's pairs show (step covariance section of BENCHMARKS.md).
    let turn_sigma = Vector2::new(covariance[(3, 3)], covariance[(4, 4)])
        .map(|v| (v.max(0.0).sqrt() / explained.sqrt()).max(MIN_TURN_SIGMA));
    let (up, shift) = model(&theta);
    Some(RoadScale {
        up: up.normalize(),
        direction: (step.rotation * shift).normalize(),
        turn: Vector2::new(theta[3], theta[4]),
        turn_sigma: turn_sigma.zip_map(&prior.sigma, f64::min),
        factor: theta[0].exp(),
        fit_sigma_log: fit_sigma,
        sigma_log: (fit_sigma / explained.sqrt()).max(MIN_REPORTED_SIGMA_LOG),
        pitch_deg: theta[1].to_degrees(),
        roll_deg: theta[2].to_degrees(),
        inliers: inliers.len(),
        candidates: samples.len(),
    })
}

/// Where a step's length came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LengthSource {
    /// Measured on this pair's road (and weighed against the network's own).
    Road(RoadScale),
    /// The road was not measured in this pair: the median of the recent pairs' road factors
    /// (the network's bias on this camera and scene, which changes slowly).
    RecentRoad {
        /// The median factor.
        factor: f64,
        /// Recent factors it is the median of.
        pairs: usize,
    },
    /// The network's own length (no road measured yet).
    Network,
    /// Nothing moved in the view: the camera stands still, the step is zero.
    Standing,
}

/// A step's length correction: multiply the translation by `factor`, `ln factor` = `weight` ×
/// `ln` of the measured factor; its relative variance along the step is `(1 − weight)²` × the
/// network's + `weight²` × `sigma_log²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LengthCorrection {
    /// The factor applied to the network's translation.
    pub factor: f64,
    /// The measured factor's weight against the network's length (inverse variance), `[0, 1]`.
    pub weight: f64,
    /// The standard error of the measured factor's `ln` as reported (0 without one).
    pub sigma_log: f64,
    /// Where it came from.
    pub source: LengthSource,
}

impl LengthCorrection {
    /// The translation covariance of the corrected step, from the network's `covariance` of a
    /// step `length` metres long along unit `along`: the along-track variance becomes `(1 − w)²`
    /// of the network's + `w²` of the measurement's, by the update `C − k·(Ca)(Ca)ᵀ / aᵀCa`
    /// (0 ≤ k ≤ 1, which keeps it positive definite and lowers the variance correlated with the
    /// along-track part as a Kalman update would); then all of it scales with the length.
    pub fn corrected_covariance(&self, covariance: &Matrix3<f64>, along: &Vector3<f64>, length: f64) -> Matrix3<f64> {
        let along_variance = along.dot(&(covariance * along));
        if !(along_variance > 0.0 && along_variance.is_finite()) {
            return covariance * (self.factor * self.factor);
        }
        let w = self.weight;
        let measured_variance = (self.sigma_log * length).powi(2);
        let corrected = (1.0 - w).powi(2) * along_variance + w * w * measured_variance;
        narrowed_along(covariance, along, corrected) * (self.factor * self.factor)
    }
}

/// `covariance` with its variance along unit `u` lowered to `variance` (unchanged where it is
/// already no more), by the update `C − k·(Cu)(Cu)ᵀ / uᵀCu` (0 ≤ k ≤ 1: positive definite kept,
/// the variance correlated with `u` lowered with it, as a Kalman update would).
pub fn narrowed_along(covariance: &Matrix3<f64>, u: &Vector3<f64>, variance: f64) -> Matrix3<f64> {
    let cu = covariance * u;
    let current = u.dot(&cu);
    if !(current > 0.0 && current.is_finite() && variance.is_finite()) {
        return *covariance;
    }
    let k = (1.0 - variance / current).clamp(0.0, 1.0);
    covariance - cu * cu.transpose() * (k / current)
}

/// Two unit vectors across a step's direction `along` (unit, camera frame): the first close to
/// the camera's x axis (where a turn of the direction about y moves it), the second close to its
/// y axis (a turn about x).
pub fn across(along: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let x = Vector3::y().cross(along);
    let x = if x.norm() > 1e-6 { x.normalize() } else { Vector3::x() };
    (x, along.cross(&x))
}

/// The smallest and largest standard error of the network's direction given to the road fit,
/// radians.
pub const DIRECTION_SIGMA_RANGE: (f64, f64) = (0.002, 0.35);

/// The standard error of a network step's direction (yaw, pitch: radians) from its translation
/// `covariance`, the step `length` metres along unit `along`.
pub fn direction_sigma(covariance: &Matrix3<f64>, along: &Vector3<f64>, length: f64) -> Vector2<f64> {
    let (x, y) = across(along);
    let (lo, hi) = DIRECTION_SIGMA_RANGE;
    let sigma = |u: Vector3<f64>| {
        let s = u.dot(&(covariance * u)).max(0.0).sqrt() / length;
        if s.is_finite() {
            s.clamp(lo, hi)
        } else {
            hi
        }
    };
    Vector2::new(sigma(x), sigma(y))
}

impl RoadScale {
    /// The share of the road samples the fit explains.
    pub fn explained_share(&self) -> f64 {
        self.inliers as f64 / self.candidates as f64
    }

    /// The translation `covariance` of a step `length` metres long (after its length is
    /// corrected) along the measured direction, its variance across travel lowered to the
    /// measured direction's.
    pub fn narrowed_across(&self, covariance: &Matrix3<f64>, length: f64) -> Matrix3<f64> {
        let (x, y) = across(&self.direction);
        let c = narrowed_along(covariance, &x, (self.turn_sigma.x * length).powi(2));
        narrowed_along(&c, &y, (self.turn_sigma.y * length).powi(2))
    }
}

/// Recent road factors kept for the pairs without road.
pub const RECENT_FACTORS: usize = 10;
/// Road factors needed before their median corrects pairs without road.
pub const MIN_RECENT_FACTORS: usize = 3;

/// Weighs each step's road measurement against the network's own length (inverse variance, in
/// `ln`), and carries the recent road factors over to the pairs where the road is hidden.
#[derive(Debug, Clone, Default)]
pub struct LengthFusion {
    /// `ln` of the recent road factors.
    recent: VecDeque<f64>,
}

impl LengthFusion {
    /// No road seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The correction of a network step whose length has relative standard error
    /// `network_sigma` (σ along the step / its length), with this pair's road measurement.
    pub fn correct(&mut self, road: Option<RoadScale>, network_sigma: f64) -> LengthCorrection {
        let network_variance = network_sigma * network_sigma;
        let weigh = |sigma_log: f64| network_variance / (network_variance + sigma_log * sigma_log);
        if let Some(r) = road {
            if self.recent.len() == RECENT_FACTORS {
                self.recent.pop_front();
            }
            self.recent.push_back(r.factor.ln());
            // Weighed by the fit's own error: the reported one is inflated where the road region
            // fits poorly (real frames), and the road's length is still far better there than
            // the network's, which the inflated error would let take over.
            let weight = weigh(r.fit_sigma_log);
            let factor = (weight * r.factor.ln()).exp();
            return LengthCorrection { factor, weight, sigma_log: r.sigma_log, source: LengthSource::Road(r) };
        }
        if self.recent.len() < MIN_RECENT_FACTORS {
            return LengthCorrection { factor: 1.0, weight: 0.0, sigma_log: 0.0, source: LengthSource::Network };
        }
        let logs = self.sorted_recent_logs();
        let median = logs[logs.len() / 2];
        let mut deviations: Vec<f64> = logs.iter().map(|l| (l - median).abs()).collect();
        deviations.sort_by(f64::total_cmp);
        // The spread of the recent factors is how far this pair's may be from their median.
        let sigma = (1.4826 * deviations[deviations.len() / 2]).max(MIN_SIGMA_LOG);
        let weight = weigh(sigma);
        LengthCorrection {
            factor: (weight * median).exp(),
            weight,
            sigma_log: sigma,
            source: LengthSource::RecentRoad { factor: median.exp(), pairs: logs.len() },
        }
    }

    /// The median of the recent road factors, once there are [`MIN_RECENT_FACTORS`]: the
    /// network's length bias on this camera and scene lately.
    pub fn recent_factor(&self) -> Option<f64> {
        if self.recent.len() < MIN_RECENT_FACTORS {
            return None;
        }
        let logs = self.sorted_recent_logs();
        Some(logs[logs.len() / 2].exp())
    }

    fn sorted_recent_logs(&self) -> Vec<f64> {
        let mut logs: Vec<f64> = self.recent.iter().copied().collect();
        logs.sort_by(f64::total_cmp);
        logs
    }

    /// Forgets the recent factors (a new camera or mount).
    pub fn clear(&mut self) {
        self.recent.clear();
    }
}

impl std::fmt::Display for LengthSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LengthSource::Road(r) => write!(
                f,
                "measured on the road: x{:.3} (sigma {:.1} %, {:.1} % from the fit alone), direction turned {:+.2} / {:+.2} deg (yaw / pitch), {} of {} road samples explained, road tilt {:+.2} / {:+.2} deg (pitch / roll)",
                r.factor,
                100.0 * r.sigma_log,
                100.0 * r.fit_sigma_log,
                r.turn.x.to_degrees(),
                r.turn.y.to_degrees(),
                r.inliers,
                r.candidates,
                r.pitch_deg,
                r.roll_deg
            ),
            LengthSource::RecentRoad { factor, pairs } => {
                write!(f, "road not measured in this pair: the median of the last {pairs} road factors, x{factor:.3}")
            }
            LengthSource::Network => write!(f, "the network's own (no road measured yet)"),
            LengthSource::Standing => write!(f, "standing still: nothing moves in the view (the step is zero)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::input::{flow_input_pyramid, Crop, FLOW_HEIGHT, FLOW_WIDTH};
    use crate::synth::{Sequence, SynthConfig};
    use nalgebra::{Translation3, UnitQuaternion};

    /// The step's direction within about 3°.
    const LOOSE: DirectionPrior = DirectionPrior { turn: Vector2::new(0.0, 0.0), sigma: Vector2::new(0.05, 0.05) };

    fn level_view(fx: f64, w: f64, h: f64) -> RoadView {
        RoadView { fx, fy: fx, cx: (w - 1.0) / 2.0, cy: (h - 1.0) / 2.0, up: -Vector3::y(), height: 1.65 }
    }

    #[test]
    fn exact_road_matches_give_the_steps_length() {
        let view = level_view(277.0, 320.0, 192.0);
        let truth =
            Pose3::from_parts(Translation3::new(0.05, 0.0, 2.0), UnitQuaternion::from_euler_angles(0.0, 0.02, 0.0));
        let matches: Vec<_> = (96..192)
            .flat_map(|y| (0..320).map(move |x| Vector2::new(x as f64, y as f64)))
            .filter_map(|p| Some((p, view.moved(&p, &truth)?)))
            .collect();
        // The network said 1.4 m along the same direction: the road says ×2/1.4.
        let guess = Pose3::from_parts(Translation3::from(truth.translation.vector * 0.7), truth.rotation);
        let r = measure(&matches, &view, &guess, &LOOSE).expect("road measured");
        assert!((r.factor - 1.0 / 0.7).abs() < 1e-3, "{r:?}");
        assert!(r.pitch_deg.abs() < 0.01 && r.roll_deg.abs() < 0.01, "{r:?}");
        assert_eq!(r.inliers, r.candidates);
        assert!(r.inliers > 1000, "{r:?}");
        // Matches that are not road at all (no motion) are not explained by any length.
        let still: Vec<_> = matches.iter().map(|(p, _)| (*p, *p)).collect();
        assert!(measure(&still, &view, &guess, &LOOSE).is_none());
    }

    #[test]
    fn a_wrong_direction_is_measured_with_the_length() {
        let view = level_view(277.0, 320.0, 192.0);
        let truth = Pose3::from_parts(Translation3::new(0.0, -0.05, 3.6), UnitQuaternion::identity());
        let matches: Vec<_> = (96..192)
            .flat_map(|y| (0..320).map(move |x| Vector2::new(x as f64, y as f64)))
            .filter_map(|p| Some((p, view.moved(&p, &truth)?)))
            .collect();
        // The network said 4.3 m, 4° to the left and 2° up of the truth.
        let wrong = UnitQuaternion::from_euler_angles(0.035, -0.07, 0.0) * truth.translation.vector * 1.2;
        let guess = Pose3::from_parts(Translation3::from(wrong), truth.rotation);
        let r = measure(&matches, &view, &guess, &LOOSE).expect("road measured");
        let direction_error = r.direction.angle(&truth.translation.vector).to_degrees();
        assert!(direction_error < 0.05, "{direction_error} deg: {r:?}");
        assert!((r.factor * 1.2 - 1.0).abs() < 1e-3, "{r:?}");
        assert!(r.turn_sigma.max() < LOOSE.sigma.min(), "{r:?}");
        // With the direction held (a tight prior) the same matches are not explained.
        let held = DirectionPrior { sigma: Vector2::repeat(1e-6), ..LOOSE };
        assert!(measure(&matches, &view, &guess, &held).is_none_or(|r| r.inliers < r.candidates / 2));
    }

    #[test]
    fn a_tilted_road_is_fitted_with_the_length() {
        let view = level_view(277.0, 320.0, 192.0);
        // The road seen 1.5° more from above than the view says.
        let pitch = 1.5f64.to_radians();
        let tilted = RoadView { up: Rotation3::from_axis_angle(&Vector3::x_axis(), pitch) * view.up, ..view };
        let truth = Pose3::from_parts(Translation3::new(0.0, 0.0, 1.5), UnitQuaternion::identity());
        let matches: Vec<_> = (96..192)
            .flat_map(|y| (0..320).map(move |x| Vector2::new(x as f64, y as f64)))
            .filter_map(|p| Some((p, tilted.moved(&p, &truth)?)))
            .collect();
        let r = measure(&matches, &view, &truth, &LOOSE).expect("road measured");
        assert!((r.factor - 1.0).abs() < 2e-3, "{r:?}");
        assert!((r.pitch_deg - 1.5).abs() < 0.02 && r.roll_deg.abs() < 0.02, "{r:?}");
        assert!(r.up.angle(&tilted.up) < 0.02f64.to_radians(), "{r:?}");
        assert!(r.inliers > 1000, "{r:?}");
    }

    #[test]
    fn a_rendered_drive_gives_the_steps_length_from_a_wrong_guess() {
        // Rendered at the flow size, and at twice it (the window resampled, as at inference).
        for (width, height) in [(FLOW_WIDTH as u32, FLOW_HEIGHT as u32), (640, 384)] {
            let mut config = SynthConfig::default_with_seed(101);
            config.frames = 60;
            config.width = width;
            config.height = height;
            config.hfov_deg = 60.0;
            let seq = Sequence::new(config).unwrap();
            let crop = Crop::centred(width, height);
            let c = crop.camera_on(&seq.camera, FLOW_WIDTH, FLOW_HEIGHT);
            let view = RoadView::new(&c, -Vector3::y(), 1.65);
            for (i, j, guess) in [(40, 42, 0.7), (50, 52, 1.3), (30, 34, 0.8), (30, 31, 1.2), (44, 48, 0.75)] {
                let p0 = flow_input_pyramid(&seq.render(i).image, &crop);
                let p1 = flow_input_pyramid(&seq.render(j).image, &crop);
                let truth = seq.world_from_camera[i].inverse() * seq.world_from_camera[j];
                // The guess 2° off in direction, too.
                let wrong = UnitQuaternion::from_euler_angles(0.0, 0.035, 0.0) * truth.translation.vector * guess;
                let step = Pose3::from_parts(Translation3::from(wrong), truth.rotation);
                let r = measure_step(&p0[0], &p1[0], &view, &step, LOOSE.sigma).unwrap().expect("road measured");
                let length = r.factor * guess;
                assert!((length - 1.0).abs() < 0.03, "{width}: pair {i}-{j}: {r:?}, length ×{length}");
                let direction_error = r.direction.angle(&truth.translation.vector).to_degrees();
                assert!(direction_error < 0.5, "{width}: pair {i}-{j}: direction {direction_error} deg off: {r:?}");
                assert!(r.fit_sigma_log < 0.03, "{r:?}");
                assert!(r.pitch_deg.abs() < 0.3 && r.roll_deg.abs() < 0.3, "{r:?}");
            }
        }
    }

    #[test]
    fn a_warp_predicted_near_the_truth_gives_the_steps_length_relative_to_the_step() {
        let mut config = SynthConfig::default_with_seed(101);
        config.frames = 60;
        config.hfov_deg = 60.0;
        let seq = Sequence::new(config).unwrap();
        let crop = Crop::centred(seq.camera.width, seq.camera.height);
        let c = crop.camera_on(&seq.camera, FLOW_WIDTH, FLOW_HEIGHT);
        let view = RoadView::new(&c, -Vector3::y(), 1.65);
        let (p0, p1) =
            (flow_input_pyramid(&seq.render(40).image, &crop), flow_input_pyramid(&seq.render(42).image, &crop));
        let truth = seq.world_from_camera[40].inverse() * seq.world_from_camera[42];
        // The step 30 % short and 2° off; the prediction 2 % long and 0.3° off.
        let wrong = UnitQuaternion::from_euler_angles(0.0, 0.035, 0.0) * truth.translation.vector * 0.7;
        let step = Pose3::from_parts(Translation3::from(wrong), truth.rotation);
        let predicted = UnitQuaternion::from_euler_angles(0.0, -0.005, 0.0) * truth.translation.vector * 1.02;
        let from_step = measure_step(&p0[0], &p1[0], &view, &step, LOOSE.sigma).unwrap().expect("road measured");
        let from_prediction =
            measure_step_from(&p0[0], &p1[0], &view, &step, LOOSE.sigma, Some(predicted)).unwrap().expect("measured");
        for r in [from_step, from_prediction] {
            assert!((r.factor * 0.7 - 1.0).abs() < 0.02, "{r:?}");
            let direction_error = r.direction.angle(&truth.translation.vector).to_degrees();
            assert!(direction_error < 0.5, "{direction_error} deg: {r:?}");
        }
        // The turn is the step's: it takes the step's direction (as the fit turns it) to the
        // measured one.
        let b = step.rotation.inverse() * step.translation.vector;
        let turn = Rotation3::from_axis_angle(&Vector3::x_axis(), from_prediction.turn.y)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), from_prediction.turn.x);
        let measured = step.rotation.inverse() * from_prediction.direction;
        assert!((turn * b).normalize().angle(&measured) < 0.05f64.to_radians(), "{from_prediction:?}");
    }

    #[test]
    fn the_turn_between_two_directions_is_the_fits_yaw_then_pitch() {
        for (yaw, pitch) in [(0.0, 0.0), (0.03, -0.02), (-0.2, 0.1), (0.5, 0.3)] {
            let from = Vector3::new(0.1, -0.05, 1.0);
            let to = Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), yaw)
                * from
                * 3.0;
            let turn = turn_between(&from, &to);
            assert!((turn - Vector2::new(yaw, pitch)).norm() < 1e-9, "{yaw} {pitch}: {turn:?}");
        }
    }

    fn road(factor: f64, sigma_log: f64) -> RoadScale {
        RoadScale {
            factor,
            fit_sigma_log: sigma_log,
            sigma_log,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            up: -Vector3::y(),
            direction: Vector3::z(),
            turn: Vector2::zeros(),
            turn_sigma: Vector2::repeat(0.01),
            inliers: 500,
            candidates: 600,
        }
    }

    #[test]
    fn the_road_outweighs_an_uncertain_network_and_covers_for_pairs_without_road() {
        let mut fusion = LengthFusion::new();
        // No road yet: the network's own length.
        let c = fusion.correct(None, 0.2);
        assert_eq!((c.factor, c.weight, c.sigma_log, c.source), (1.0, 0.0, 0.0, LengthSource::Network));
        // A sharp road measurement against a 20 % network: almost all the road's.
        let c = fusion.correct(Some(road(0.8, 0.02)), 0.2);
        assert!((c.weight - 0.04 / 0.0404).abs() < 1e-9 && (c.factor.ln() - c.weight * 0.8f64.ln()).abs() < 1e-12);
        // Equal uncertainties: halfway in ln.
        let c = fusion.correct(Some(road(0.8, 0.2)), 0.2);
        assert!((c.factor - 0.8f64.sqrt()).abs() < 1e-9, "{c:?}");
        fusion.correct(Some(road(0.9, 0.02)), 0.2);
        // Hidden road: the recent factors' median (0.8, 0.8, 0.9).
        assert!((fusion.recent_factor().unwrap() - 0.8).abs() < 1e-12);
        let c = fusion.correct(None, 0.2);
        assert!(matches!(c.source, LengthSource::RecentRoad { pairs: 3, .. }), "{c:?}");
        assert!((c.factor.ln() - c.weight * 0.8f64.ln()).abs() < 1e-12 && c.weight > 0.9, "{c:?}");
        fusion.clear();
        assert_eq!(fusion.recent_factor(), None);
        assert_eq!(fusion.correct(None, 0.2).source, LengthSource::Network);
    }

    #[test]
    fn the_corrected_covariance_takes_the_measured_along_track_variance_and_stays_positive() {
        // A diagonal network covariance and a step not along an axis (the case a plain
        // subtraction of the along-track variance makes indefinite).
        let covariance = Matrix3::from_diagonal(&Vector3::new(0.01, 0.0004, 0.09));
        let along = Vector3::new(0.3, 0.05, 1.0).normalize();
        let c = LengthCorrection { factor: 0.9, weight: 0.95, sigma_log: 0.03, source: LengthSource::Network };
        let corrected = c.corrected_covariance(&covariance, &along, 2.0);
        let along_variance = along.dot(&(covariance * along));
        let expected = (0.05f64.powi(2) * along_variance + 0.95f64.powi(2) * (0.03f64 * 2.0).powi(2)) * 0.81;
        assert!((along.dot(&(corrected * along)) - expected).abs() < 1e-12);
        let eigenvalues = corrected.symmetric_eigenvalues();
        assert!(eigenvalues.iter().all(|e| *e > 0.0), "{eigenvalues:?}");
        // No weight: the network's covariance, scaled with the length.
        let none = LengthCorrection { factor: 1.1, weight: 0.0, sigma_log: 0.0, source: LengthSource::Network };
        assert!((none.corrected_covariance(&covariance, &along, 2.0) - covariance * 1.21).norm() < 1e-12);
    }
}
