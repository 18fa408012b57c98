//! The camera's yaw on its mount, measured from the direction of travel.
//!
//! A car drives where it points: on a straight road the direction of travel the road measures
//! ([`super::road_scale::measure_step`]) is the vehicle's axis, and its angle from the optical
//! axis about the road's up is the camera's yaw on its mount. A dashcam stuck on a windscreen a
//! few degrees off the car's axis is the common case, and the network (trained on cameras
//! looking along the axis) needs the yaw to turn its view (`benches/camera_yaw.sh` measures what
//! an unturned yaw costs). The median of recent straight steps' yaws replaces
//! the declared one once it is known well enough and differs from it.
//!
//! A step's direction is the road's, measured with the network's rotation trusted: a rotation
//! off by ε moves the road's flow as a sideways step of ε times the road's depth would, so
//! the direction is off by many times ε. On gentle curves the network calls straight, the
//! steps of a camera along the axis were measured 0.4–1.1° off it for 40–70 m at a time
//! (held-out worlds 104 and 131), though within 0.1° over a whole drive. So a measured yaw
//! must be [`EARLY_MIN_OFFSET_DEG`] from the declared one before [`SETTLED_DISTANCE_M`] of
//! straight steps, [`MIN_OFFSET_DEG`] after.
//!
//! The same angle also takes up a principal point off the image centre (an uncalibrated camera
//! is assumed centred): on the KITTI clip, whose principal point is 13 px (1.1°) left of centre,
//! the direction of travel is measured 1.2° off the optical axis, and turning the view by it is
//! what puts the focus of expansion where the network expects it.

use std::collections::VecDeque;

use nalgebra::{Rotation3, Vector3};

/// A step turning more than this about the road's up, degrees, is not straight enough: its
/// chord leaves the vehicle's axis by half the turn (corrected for).
pub const MAX_SAMPLE_TURN_DEG: f64 = 1.0;

/// A step on a curve tighter than this (turn over length, radians a metre: a 250 m radius) is
/// not straight enough either: a camera ahead of the rear axle moves sideways on a curve, its
/// direction of travel `L / R` off the car's heading (0.3° 1.3 m ahead on this curve).
pub const MAX_SAMPLE_CURVATURE_PER_M: f64 = 1.0 / 250.0;

/// The recent straight steps the median is over (about 600 m of straight road at 10 Hz and
/// 30 km/h).
pub const WINDOW: usize = 500;

/// Straight steps needed before the yaw is measured.
pub const MIN_SAMPLES: usize = 12;

/// The measured yaw is used once its standard error is below this, degrees.
pub const MAX_SIGMA_DEG: f64 = 0.25;

/// A measured yaw closer than this to the declared one (degrees) leaves the declared one: a
/// camera mounted along the axis keeps its view unturned.
pub const MIN_OFFSET_DEG: f64 = 0.5;

/// The same, before the straight steps sampled add up to [`SETTLED_DISTANCE_M`]: a stretch of
/// gentle curve can measure a yaw a degree off.
pub const EARLY_MIN_OFFSET_DEG: f64 = 1.5;

/// The straight steps' length (metres, within the window) after which a yaw
/// [`MIN_OFFSET_DEG`] from the declared one is used.
pub const SETTLED_DISTANCE_M: f64 = 200.0;

/// A measured yaw further than this from the declared one (degrees) is not used: the mount is
/// more likely declared wrong (a camera looking sideways or backwards) than measured so, and
/// the diagnostics say so.
pub const MAX_OFFSET_DEG: f64 = 30.0;

/// The camera's yaw as measured, and whether it is used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountYawEstimate {
    /// The median yaw of the recent straight steps, degrees, left positive (from the vehicle's
    /// axis, forward or backward, as [`super::network::NetworkPriors::mount_yaw_deg`]).
    pub yaw_deg: f64,
    /// Its standard error, degrees.
    pub sigma_deg: f64,
    /// The straight steps it is over.
    pub samples: usize,
    /// Their length, metres.
    pub distance_m: f64,
}

impl MountYawEstimate {
    /// The least offset from the declared yaw that is used, degrees ([`MIN_OFFSET_DEG`], or
    /// [`EARLY_MIN_OFFSET_DEG`] before [`SETTLED_DISTANCE_M`]).
    pub fn min_offset_deg(&self) -> f64 {
        if self.distance_m >= SETTLED_DISTANCE_M {
            MIN_OFFSET_DEG
        } else {
            EARLY_MIN_OFFSET_DEG
        }
    }
}

/// The yaw of the camera's mount from each straight step's direction of travel.
#[derive(Debug, Clone)]
pub struct MountYawTracker {
    /// The declared yaw, degrees.
    declared_deg: f64,
    /// The recent straight steps' yaws, degrees, and lengths, metres.
    samples: VecDeque<(f64, f64)>,
    /// Their estimate, made once a sample arrives (read every step).
    estimate: Option<MountYawEstimate>,
}

/// The yaw of the mount a step says, degrees (see [`MountYawEstimate::yaw_deg`]): the angle
/// from the direction of travel `direction` (unit, the first camera's frame) to the optical
/// axis about the road's up `up` there, corrected by half the step's turn (`rotation`,
/// `previous_from_current`: the chord of an arc leaves its start by half the turn). A step
/// against the optical axis (a camera looking backwards, or a car reversing) measures the yaw
/// from the backward axis. `None` for a step turning more than [`MAX_SAMPLE_TURN_DEG`] or on a
/// curve tighter than [`MAX_SAMPLE_CURVATURE_PER_M`] over its `length_m`, or one along the
/// road's up.
pub fn yaw_of_step(
    direction: &Vector3<f64>,
    length_m: f64,
    up: &Vector3<f64>,
    rotation: &Rotation3<f64>,
) -> Option<f64> {
    let up = up.try_normalize(1e-9)?;
    let flat = |v: Vector3<f64>| (v - up * v.dot(&up)).try_normalize(1e-6);
    let axis = flat(Vector3::z())?;
    // The angle from the optical axis to `v` about the road's up, left positive (up is the
    // optical frame's −y side: a direction to the camera's left has a negative x).
    let angle = |v: Vector3<f64>| flat(v).map(|d| axis.cross(&d).dot(&up).atan2(axis.dot(&d)).to_degrees());
    let turn = angle(rotation * Vector3::z())?;
    if turn.abs() > MAX_SAMPLE_TURN_DEG || turn.to_radians().abs() > MAX_SAMPLE_CURVATURE_PER_M * length_m {
        return None;
    }
    let travel = angle(*direction)?;
    let backwards = if travel.abs() > 90.0 { 180.0 } else { 0.0 };
    Some(wrap_deg(turn / 2.0 - travel + backwards))
}

/// `deg` to one decimal, a yaw a hair below zero (a rear camera's) said as 0.0.
pub fn one_decimal(deg: f64) -> String {
    let text = format!("{deg:.1}");
    if text == "-0.0" {
        "0.0".into()
    } else {
        text
    }
}

/// `deg` wrapped into (−180°, 180°].
fn wrap_deg(deg: f64) -> f64 {
    let wrapped = deg.rem_euclid(360.0);
    if wrapped > 180.0 {
        wrapped - 360.0
    } else {
        wrapped
    }
}

impl MountYawTracker {
    /// A tracker for a camera declared yawed by `declared_deg`.
    pub fn new(declared_deg: f64) -> Self {
        MountYawTracker { declared_deg, samples: VecDeque::with_capacity(WINDOW), estimate: None }
    }

    /// A step's direction of travel measured on the road (see [`yaw_of_step`]); steps that
    /// turn are left out.
    pub fn observe(&mut self, direction: &Vector3<f64>, length_m: f64, up: &Vector3<f64>, rotation: &Rotation3<f64>) {
        if let Some(yaw) = yaw_of_step(direction, length_m, up, rotation) {
            if self.samples.len() == WINDOW {
                self.samples.pop_front();
            }
            self.samples.push_back((yaw, length_m));
            self.estimate = self.estimate_of_samples();
        }
    }

    /// The yaw measured (the median of the recent straight steps, its standard error from
    /// their median absolute deviation), once there are [`MIN_SAMPLES`].
    pub fn estimate(&self) -> Option<MountYawEstimate> {
        self.estimate
    }

    /// [`Self::estimate`] from the samples.
    fn estimate_of_samples(&self) -> Option<MountYawEstimate> {
        let n = self.samples.len();
        if n < MIN_SAMPLES {
            return None;
        }
        let median = |values: &mut Vec<f64>| {
            values.sort_by(f64::total_cmp);
            let m = values.len() / 2;
            if values.len() % 2 == 1 {
                values[m]
            } else {
                0.5 * (values[m - 1] + values[m])
            }
        };
        let mut values: Vec<f64> = self.samples.iter().map(|(yaw, _)| *yaw).collect();
        let distance_m = self.samples.iter().map(|(_, length)| length).sum();
        let yaw_deg = median(&mut values);
        let mut deviations: Vec<f64> = values.iter().map(|v| (v - yaw_deg).abs()).collect();
        // σ ≈ 1.4826 MAD; the median's standard error ≈ 1.2533 σ / √n.
        let sigma_deg = 1.2533 * 1.4826 * median(&mut deviations) / (n as f64).sqrt();
        Some(MountYawEstimate { yaw_deg, sigma_deg, samples: n, distance_m })
    }

    /// The measured yaw where it is used: known within [`MAX_SIGMA_DEG`], at least
    /// [`MountYawEstimate::min_offset_deg`] and at most [`MAX_OFFSET_DEG`] from the declared
    /// one.
    pub fn measured_in_use(&self) -> Option<MountYawEstimate> {
        self.estimate().filter(|e| {
            let offset = (e.yaw_deg - self.declared_deg).abs();
            e.sigma_deg <= MAX_SIGMA_DEG && (e.min_offset_deg()..=MAX_OFFSET_DEG).contains(&offset)
        })
    }

    /// The yaw to turn the view by, degrees: the measured one where it is used, else the
    /// declared one.
    pub fn yaw_in_use_deg(&self) -> f64 {
        self.measured_in_use().map_or(self.declared_deg, |e| e.yaw_deg)
    }

    /// What the diagnostics say of the yaw.
    pub fn describe(&self) -> String {
        let declared = self.declared_deg;
        match (self.estimate(), self.measured_in_use()) {
            (None, _) => format!(
                "{} deg as declared ({} of {MIN_SAMPLES} straight steps to measure it)",
                one_decimal(declared),
                self.samples.len()
            ),
            (Some(e), Some(_)) => {
                format!(
                "{:.2} deg measured from the direction of travel (± {:.2}, {} straight steps, {:.0} m; declared {})",
                e.yaw_deg, e.sigma_deg, e.samples, e.distance_m, one_decimal(declared)
            )
            }
            (Some(e), None) => {
                let offset = (e.yaw_deg - declared).abs();
                let why = if e.sigma_deg > MAX_SIGMA_DEG {
                    format!("not known within {MAX_SIGMA_DEG} deg yet")
                } else if offset < e.min_offset_deg() {
                    format!("within {} deg of it", e.min_offset_deg())
                } else {
                    format!("more than {MAX_OFFSET_DEG:.0} deg from it: is camera.yaw_deg right?")
                };
                format!(
                    "{} deg as declared; measured {:.2} ± {:.2} over {} straight steps ({:.0} m), {why}",
                    one_decimal(declared),
                    e.yaw_deg,
                    e.sigma_deg,
                    e.samples,
                    e.distance_m
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The optical frame's up (−y) for a level camera.
    fn up() -> Vector3<f64> {
        -Vector3::y()
    }

    /// A direction of travel `left_deg` to the left of the optical axis on a level road.
    fn travel(left_deg: f64) -> Vector3<f64> {
        let a = left_deg.to_radians();
        Vector3::new(-a.sin(), 0.0, a.cos())
    }

    /// A turn of `left_deg` to the left about the road's up.
    fn turn(left_deg: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(up()), left_deg.to_radians())
    }

    #[test]
    fn a_camera_yawed_left_sees_the_car_travel_to_its_right() {
        let yaw = yaw_of_step(&travel(-5.0), 1.5, &up(), &Rotation3::identity()).unwrap();
        assert!((yaw - 5.0).abs() < 1e-9, "{yaw}");
        // Half a turn to the left: the chord leaves the start heading by 0.4° to the left.
        let yaw = yaw_of_step(&travel(-5.0 + 0.4), 10.0, &up(), &turn(0.8)).unwrap();
        assert!((yaw - 5.0).abs() < 1e-9, "{yaw}");
        assert!(yaw_of_step(&travel(-5.0), 10.0, &up(), &turn(3.0)).is_none(), "a turning step");
        assert!(yaw_of_step(&travel(-5.0 + 0.4), 1.5, &up(), &turn(0.8)).is_none(), "a 107 m radius");
        // A camera looking backwards, 5° to the left of the backward axis: the car travels
        // 175° from its optical axis, to the left.
        let yaw = yaw_of_step(&travel(175.0), 1.5, &up(), &Rotation3::identity()).unwrap();
        assert!((yaw - 5.0).abs() < 1e-9, "{yaw}");
        // Tilted: a camera pitched down 10° sees the same yaw about the road's up.
        let pitch = Rotation3::from_axis_angle(&Vector3::x_axis(), -10f64.to_radians());
        let yaw = yaw_of_step(&(pitch * travel(-5.0)), 1.5, &(pitch * up()), &Rotation3::identity()).unwrap();
        assert!((yaw - 5.0).abs() < 1e-9, "{yaw}");
    }

    #[test]
    fn the_measured_yaw_replaces_the_declared_one_once_known_and_different() {
        let mut tracker = MountYawTracker::new(0.0);
        for i in 0..MIN_SAMPLES - 1 {
            tracker.observe(&travel(-4.0 + 0.1 * (i % 3) as f64), 1.5, &up(), &Rotation3::identity());
        }
        assert_eq!(tracker.yaw_in_use_deg(), 0.0, "too few steps");
        assert!(tracker.describe().contains("11 of 12 straight steps"), "{}", tracker.describe());
        // Turning steps are left out.
        tracker.observe(&travel(-20.0), 1.5, &up(), &turn(5.0));
        assert!(tracker.estimate().is_none());
        tracker.observe(&travel(-4.1), 1.5, &up(), &Rotation3::identity());
        let e = tracker.estimate().unwrap();
        assert!((e.yaw_deg - 4.0).abs() < 0.11 && e.sigma_deg < MAX_SIGMA_DEG, "{e:?}");
        assert_eq!(tracker.yaw_in_use_deg(), e.yaw_deg);
        assert!(tracker.describe().contains("measured from the direction of travel"), "{}", tracker.describe());
        // A degree from the declared yaw: used only after 200 m of straight steps.
        let mut slightly = MountYawTracker::new(0.0);
        for i in 0..133 {
            slightly.observe(&travel(-1.0 + 0.01 * (i % 5) as f64), 1.5, &up(), &Rotation3::identity());
            assert_eq!(slightly.yaw_in_use_deg(), 0.0, "at {:.1} m", 1.5 * (i + 1) as f64);
        }
        assert!(slightly.describe().contains("(200 m), within 1.5 deg"), "{}", slightly.describe());
        slightly.observe(&travel(-1.0), 1.5, &up(), &Rotation3::identity());
        assert!((slightly.yaw_in_use_deg() - 0.98).abs() < 0.011, "{}", slightly.describe());
        // Within the dead band of the declared yaw, the declared one stays.
        let mut along = MountYawTracker::new(0.0);
        for i in 0..200 {
            along.observe(&travel(-0.3 + 0.01 * (i % 5) as f64), 1.5, &up(), &Rotation3::identity());
        }
        assert_eq!(along.yaw_in_use_deg(), 0.0);
        assert!(along.describe().contains("within 0.5 deg"), "{}", along.describe());
        // Far from the declared one: not used, and said.
        let mut sideways = MountYawTracker::new(0.0);
        for _ in 0..50 {
            sideways.observe(&travel(-60.0), 1.5, &up(), &Rotation3::identity());
        }
        assert_eq!(sideways.yaw_in_use_deg(), 0.0);
        assert!(sideways.describe().contains("is camera.yaw_deg right?"), "{}", sideways.describe());
    }

    #[test]
    fn scattered_steps_leave_the_declared_yaw_until_the_median_is_known() {
        let mut tracker = MountYawTracker::new(0.0);
        for i in 0..MIN_SAMPLES {
            tracker.observe(&travel(-3.0 + if i % 2 == 0 { 4.0 } else { -4.0 }), 1.5, &up(), &Rotation3::identity());
        }
        let e = tracker.estimate().unwrap();
        assert!(e.sigma_deg > MAX_SIGMA_DEG, "{e:?}");
        assert_eq!(tracker.yaw_in_use_deg(), 0.0);
        assert!(tracker.describe().contains("not known within"), "{}", tracker.describe());
        // The window keeps the recent steps only.
        for _ in 0..WINDOW {
            tracker.observe(&travel(-3.0), 1.5, &up(), &Rotation3::identity());
        }
        assert_eq!(tracker.estimate().unwrap().samples, WINDOW);
        assert!((tracker.yaw_in_use_deg() - 3.0).abs() < 1e-9);
    }
}
