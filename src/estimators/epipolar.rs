//! The network's rotation refined on the flow of the whole view where the network is unsure of
//! it: the epipolar constraint (Sampson distance) of every sampled pixel whose forward and
//! backward flow agree, fitted robustly over the rotation, the direction of travel held, with the
//! network's rotation as the prior. The rotation's flow is the same at every depth, so the whole
//! view pins it down where the network, trained on pairs at most 0.4 s apart, is least sure:
//! large turns between distant frames (held-out drive at 2.5 Hz, turning 4–5° a frame: the
//! network 0.1–0.5° off, refined 0.03–0.16°). Its own floor, about 0.1–0.2° a pair (the flow's
//! accuracy), is above the network's error on gentle turns: it runs where the network reports
//! its rotation unsure.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::core::geometry::Pose3;
use crate::geometry::two_view::essential_of;
use crate::model::input::GridCamera;
use crate::priors::flow::FlowField;

/// Pixels between samples of the flow (both directions).
const SAMPLE_STEP: usize = 4;
/// Pixels at the edges left out (the flow there sees less context).
const BORDER: usize = 6;
/// A pixel's forward and backward flow agree when they add up to less than this, pixels: flow
/// that returns only within a pixel still biases the rotation fit, which weighs every sample
/// alike.
pub const MAX_ROUND_TRIP: f32 = 0.3;
/// A sample's epipolar residual counted as explained, pixels (of the flow's image).
pub const MAX_RESIDUAL: f64 = 1.0;
/// Nominal accuracy of the flow, pixels: the prior's weight against the samples.
const FLOW_SIGMA: f64 = 0.5;
/// Neighbouring samples' flow errors are correlated (the flow's patches overlap): one
/// independent sample per this many.
const CORRELATED_SAMPLES: f64 = 16.0;
/// Gauss–Newton iterations.
const FIT_ITERATIONS: usize = 8;
/// Finite-difference step of the Jacobian, radians.
const FIT_STEP: f64 = 1e-6;
/// Fewest explained samples for a refinement.
pub const MIN_INLIERS: usize = 200;
/// Smallest share of the samples explained for a refinement.
pub const MIN_EXPLAINED: f64 = 0.3;
/// The largest rotation change accepted, radians: beyond it the flow, not the network, is wrong.
pub const MAX_ROTATION_CHANGE: f64 = 0.05;

/// The refined rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationFit {
    /// `R_previous_from_current`.
    pub rotation: UnitQuaternion<f64>,
    /// The change from the step's rotation, radians.
    pub change: f64,
    /// Samples the refined step explains within [`MAX_RESIDUAL`].
    pub inliers: usize,
    /// Samples fitted (those whose flow made the round trip).
    pub samples: usize,
}

/// Refines the rotation of `step` (`previous_from_current`, its direction of travel held) on
/// `forward` flow (previous → current, in the image of `camera`), sampling the pixels whose
/// `backward` flow returns within [`MAX_ROUND_TRIP`]; `rotation_sigma` (radians) is the prior's
/// spread about the step's rotation. `None` when the step has no direction, too little of the
/// view is explained, or the fit moves the rotation by more than [`MAX_ROTATION_CHANGE`].
pub fn refine_rotation(
    forward: &FlowField,
    backward: &FlowField,
    camera: &GridCamera,
    step: &Pose3,
    rotation_sigma: f64,
) -> Option<RotationFit> {
    let t = step.translation.vector;
    if !(t.norm() > 1e-6 && t.iter().all(|v| v.is_finite()) && rotation_sigma > 0.0) {
        return None;
    }
    let direction = t.normalize();
    let rotation = step.rotation.to_rotation_matrix();
    let (fx, fy, cx, cy) = (camera.fx as f64, camera.fy as f64, camera.cx as f64, camera.cy as f64);
    let ray = |x: f64, y: f64| Vector3::new((x - cx) / fx, (y - cy) / fy, 1.0);
    let (w, h) = (forward.width, forward.height);
    // (ray in the current frame, ray in the previous frame) of the consistent samples.
    let mut samples = Vec::new();
    for y in (BORDER..h.saturating_sub(BORDER)).step_by(SAMPLE_STEP) {
        for x in (BORDER..w.saturating_sub(BORDER)).step_by(SAMPLE_STEP) {
            let (u, v) = forward.at(x, y);
            let (qx, qy) = (x as f32 + u, y as f32 + v);
            if !(qx >= 0.0 && qy >= 0.0 && qx <= (w - 1) as f32 && qy <= (h - 1) as f32) {
                continue;
            }
            let (bu, bv) = backward.at(qx.round() as usize, qy.round() as usize);
            if (u + bu).hypot(v + bv) < MAX_ROUND_TRIP {
                samples.push((ray(qx as f64, qy as f64), ray(x as f64, y as f64)));
            }
        }
    }
    if samples.len() < MIN_INLIERS {
        return None;
    }
    // Parameters: the rotation's change, axis-angle in the current frame (R·exp(ω)). The signed
    // Sampson distance in pixels (the mean focal length).
    let essential = |omega: &Vector3<f64>| essential_of((rotation * Rotation3::new(*omega)).matrix(), &direction);
    let focal = 0.5 * (fx + fy);
    let residual = |e: &Matrix3<f64>, (current, previous): &(Vector3<f64>, Vector3<f64>)| -> Option<f64> {
        let ep = e * current;
        let etq = e.transpose() * previous;
        let den = ep.x * ep.x + ep.y * ep.y + etq.x * etq.x + etq.y * etq.y;
        (den > 1e-18).then(|| focal * previous.dot(&ep) / den.sqrt())
    };
    let prior_information = CORRELATED_SAMPLES * FLOW_SIGMA * FLOW_SIGMA / (rotation_sigma * rotation_sigma);
    let mut omega = Vector3::zeros();
    for iteration in 0..FIT_ITERATIONS {
        let at = essential(&omega);
        let shifted: [Matrix3<f64>; 3] = std::array::from_fn(|k| {
            let mut o = omega;
            o[k] += FIT_STEP;
            essential(&o)
        });
        let mut jtj = Matrix3::from_diagonal_element(prior_information);
        let mut jtr = omega * prior_information;
        // Cauchy weights: a wide scale first (the network's rotation may be a few pixels off).
        let c = if iteration == 0 { 4.0 * MAX_RESIDUAL } else { MAX_RESIDUAL };
        for sample in &samples {
            let Some(r) = residual(&at, sample) else { continue };
            let weight = 1.0 / (1.0 + (r / c).powi(2));
            let mut j = Vector3::zeros();
            for (k, e) in shifted.iter().enumerate() {
                j[k] = residual(e, sample).map_or(0.0, |rk| (rk - r) / FIT_STEP);
            }
            jtj += j * j.transpose() * weight;
            jtr += j * (r * weight);
        }
        let delta = -(jtj.try_inverse()? * jtr);
        omega += delta;
        if !omega.iter().all(|v| v.is_finite()) {
            return None;
        }
        if delta.norm() < 1e-8 {
            break;
        }
    }
    let e = essential(&omega);
    let inliers = samples.iter().filter(|s| residual(&e, s).is_some_and(|r| r.abs() <= MAX_RESIDUAL)).count();
    let change = omega.norm();
    if inliers < MIN_INLIERS || (inliers as f64) < MIN_EXPLAINED * samples.len() as f64 || change > MAX_ROTATION_CHANGE
    {
        return None;
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&(rotation * Rotation3::new(omega)));
    Some(RotationFit { rotation, change, inliers, samples: samples.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3};

    /// The flow of a scene of points at `depth(x, y)` (in the first frame) under `first_from_second`.
    fn flow_of(camera: &GridCamera, first_from_second: &Pose3, depth: impl Fn(usize, usize) -> f64) -> FlowField {
        let (w, h) = (320, 192);
        let (mut u, mut v) = (vec![0.0f32; w * h], vec![0.0f32; w * h]);
        let second_from_first = first_from_second.inverse();
        for y in 0..h {
            for x in 0..w {
                let ray = camera.ray(x as f32, y as f32).cast::<f64>();
                let p = second_from_first * Point3::from(ray * depth(x, y));
                u[y * w + x] = (camera.fx as f64 * p.x / p.z + camera.cx as f64 - x as f64) as f32;
                v[y * w + x] = (camera.fy as f64 * p.y / p.z + camera.cy as f64 - y as f64) as f32;
            }
        }
        FlowField { width: w, height: h, u, v }
    }

    #[test]
    fn a_turn_the_network_misjudges_is_measured_on_the_flow() {
        let camera = GridCamera { fx: 280.0, fy: 280.0, cx: 160.0, cy: 96.0 };
        let truth =
            Pose3::from_parts(Translation3::new(0.3, 0.02, 5.0), UnitQuaternion::from_euler_angles(0.004, 0.08, 0.002));
        // A scene of depths 8–38 m.
        let depth = |x: usize, y: usize| 8.0 + 30.0 * ((x * 7 + y * 13) % 17) as f64 / 17.0;
        let forward = flow_of(&camera, &truth, depth);
        let exact_backward = {
            // The backward flow at the pixel each forward flow lands on: minus that flow.
            let mut b =
                FlowField { u: vec![f32::NAN; forward.u.len()], v: vec![f32::NAN; forward.v.len()], ..forward.clone() };
            for y in 0..forward.height {
                for x in 0..forward.width {
                    let (u, v) = forward.at(x, y);
                    let (qx, qy) = ((x as f32 + u).round(), (y as f32 + v).round());
                    if qx >= 0.0 && qy >= 0.0 && (qx as usize) < b.width && (qy as usize) < b.height {
                        let i = qy as usize * b.width + qx as usize;
                        b.u[i] = -u;
                        b.v[i] = -v;
                    }
                }
            }
            b
        };
        let mut guess = truth;
        guess.rotation = UnitQuaternion::from_euler_angles(0.0, 0.01, 0.0) * truth.rotation;
        let fit = refine_rotation(&forward, &exact_backward, &camera, &guess, 0.02).expect("a fit");
        let error = (fit.rotation.inverse() * truth.rotation).angle();
        assert!(error < 1e-4, "rotation off by {error} rad (guess 0.01)");
        assert!((fit.change - 0.01).abs() < 1e-3, "{fit:?}");
        assert!(fit.inliers == fit.samples && fit.samples > 1000, "{fit:?}");

        // Flow that does not make the round trip is not used: with a backward flow that never
        // returns there is nothing to fit.
        let lost = FlowField { u: vec![50.0; forward.u.len()], ..exact_backward.clone() };
        assert_eq!(refine_rotation(&forward, &lost, &camera, &guess, 0.02), None);
        // A confident prior holds the rotation.
        let held = refine_rotation(&forward, &exact_backward, &camera, &guess, 1e-6);
        assert!(held.map_or(0.0, |f| f.change) < 1e-4, "{held:?}");
    }
}
