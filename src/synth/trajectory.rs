//! Vehicle trajectories on the ground plane: from a vehicle model (speed profile with stops,
//! curvature changes), from a ground robot's model (slow, with turns on the spot) or from a real
//! drive (KITTI ground-truth poses).

use crate::geometry::rng::SplitMix64;

/// One vehicle state on the ground plane (world frame: z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Time, seconds.
    pub t: f64,
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Heading (yaw), radians, counter-clockwise from +x.
    pub yaw: f64,
    /// Speed, m/s.
    pub speed: f64,
}

/// A densely sampled path (100 Hz) that can be sampled at any time.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    states: Vec<VehicleState>,
}

/// Settings of the vehicle model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleModel {
    /// Cruise speeds are drawn up to this, m/s.
    pub max_speed: f64,
    /// Probability per segment of coming to a stop.
    pub stop_probability: f64,
    /// Largest curvature, 1/m.
    pub max_curvature: f64,
    /// How fast the curvature changes (steering), 1/m per second.
    pub curvature_rate: f64,
    /// Speed at the start, m/s (0: pulling away from rest); `None`: 30–80 % of `max_speed`.
    pub initial_speed: Option<f64>,
}

impl Default for VehicleModel {
    fn default() -> Self {
        VehicleModel {
            max_speed: 20.0,
            stop_probability: 0.15,
            max_curvature: 1.0 / 40.0,
            curvature_rate: 0.02,
            initial_speed: None,
        }
    }
}

/// Settings of a ground robot's model: slow drives along straights and arcs, and turns on the
/// spot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModel {
    /// Drive speeds are drawn up to this, m/s.
    pub max_speed: f64,
    /// Largest curvature of an arc, 1/m.
    pub max_curvature: f64,
    /// Fastest turn on the spot, rad/s.
    pub max_turn_rate: f64,
    /// Probability per segment of stopping and turning on the spot (by 45–180°).
    pub turn_probability: f64,
}

impl Default for RobotModel {
    fn default() -> Self {
        RobotModel { max_speed: 0.6, max_curvature: 1.0 / 1.5, max_turn_rate: 0.8, turn_probability: 0.35 }
    }
}

/// A robot's linear acceleration bound, m/s².
const ROBOT_ACCELERATION: f64 = 0.5;
/// A robot's angular acceleration bound, rad/s².
const ROBOT_ANGULAR_ACCELERATION: f64 = 1.5;

const DT: f64 = 0.01;

impl Route {
    /// A drive of `duration` seconds from the vehicle model: segments of a few seconds, each with
    /// a target speed (sometimes 0: a stop) and a target curvature (often 0: straight), reached
    /// with bounded acceleration (3 m/s²) and curvature rate.
    pub fn from_model(model: &VehicleModel, duration: f64, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed ^ 0x7261_6f75_7465);
        let drawn_speed = model.max_speed * (0.3 + 0.5 * rng.unit());
        let speed = model.initial_speed.map_or(drawn_speed, |v| v.max(0.0));
        let mut s = VehicleState { t: 0.0, x: 0.0, y: 0.0, yaw: 0.0, speed };
        let mut kappa = 0.0f64;
        let mut states = vec![s];
        let (mut target_v, mut target_k, mut seg_end) = (s.speed, 0.0, 0.0);
        while s.t < duration {
            if s.t >= seg_end {
                seg_end = s.t + 3.0 + 6.0 * rng.unit();
                target_v = if rng.unit() < model.stop_probability {
                    0.0
                } else {
                    model.max_speed * (0.25 + 0.75 * rng.unit())
                };
                target_k = if rng.unit() < 0.5 { 0.0 } else { model.max_curvature * (2.0 * rng.unit() - 1.0) };
            }
            let dv = (target_v - s.speed).clamp(-3.0 * DT, 3.0 * DT);
            s.speed = (s.speed + dv).max(0.0);
            // Lateral acceleration kept under 3 m/s².
            let k_limit =
                if s.speed > 1.0 { (3.0 / (s.speed * s.speed)).min(model.max_curvature) } else { model.max_curvature };
            let k_goal = target_k.clamp(-k_limit, k_limit);
            kappa += (k_goal - kappa).clamp(-model.curvature_rate * DT, model.curvature_rate * DT);
            s.yaw += kappa * s.speed * DT;
            s.x += s.speed * s.yaw.cos() * DT;
            s.y += s.speed * s.yaw.sin() * DT;
            s.t += DT;
            states.push(s);
        }
        Route { states }
    }

    /// A ground robot's route of `duration` seconds ([`RobotModel`]): segments of 2–5 s, each a
    /// drive at a target speed along a straight or an arc, or a stop and a turn on the spot by
    /// 45–180° either way, with bounded linear and angular accelerations.
    pub fn from_robot_model(model: &RobotModel, duration: f64, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed ^ 0x0072_6f62_6f74);
        let mut s = VehicleState { t: 0.0, x: 0.0, y: 0.0, yaw: 0.0, speed: 0.0 };
        let mut states = vec![s];
        let (mut target_v, mut target_k, mut seg_end) = (0.0, 0.0, 0.0);
        let (mut kappa, mut turn_rate) = (0.0f64, 0.0f64);
        // The angle left to turn on the spot (signed), while turning.
        let mut turn_left: Option<f64> = None;
        while s.t < duration {
            if turn_left.is_none() && s.t >= seg_end {
                seg_end = s.t + 2.0 + 3.0 * rng.unit();
                if rng.unit() < model.turn_probability {
                    let sign = if rng.unit() < 0.5 { 1.0 } else { -1.0 };
                    turn_left = Some(sign * std::f64::consts::PI * (0.25 + 0.75 * rng.unit()));
                } else {
                    target_v = model.max_speed * (0.4 + 0.6 * rng.unit());
                    target_k = if rng.unit() < 0.5 { 0.0 } else { model.max_curvature * (2.0 * rng.unit() - 1.0) };
                }
            }
            let goal_v = if turn_left.is_some() { 0.0 } else { target_v };
            s.speed = (s.speed + (goal_v - s.speed).clamp(-ROBOT_ACCELERATION * DT, ROBOT_ACCELERATION * DT)).max(0.0);
            kappa += (target_k - kappa).clamp(-DT, DT);
            // On the spot: the turn rate that still stops at the angle left, once standing.
            let goal_rate = match turn_left {
                Some(left) if s.speed == 0.0 => {
                    left.signum() * model.max_turn_rate.min((2.0 * ROBOT_ANGULAR_ACCELERATION * left.abs()).sqrt())
                }
                _ => 0.0,
            };
            let step = ROBOT_ANGULAR_ACCELERATION * DT;
            turn_rate += (goal_rate - turn_rate).clamp(-step, step);
            if let Some(left) = turn_left.as_mut() {
                *left -= turn_rate * DT;
                if s.speed == 0.0 && left.abs() < 0.01 && turn_rate.abs() <= step {
                    turn_left = None;
                    turn_rate = 0.0;
                    seg_end = s.t;
                }
            }
            s.yaw += (kappa * s.speed + turn_rate) * DT;
            s.x += s.speed * s.yaw.cos() * DT;
            s.y += s.speed * s.yaw.sin() * DT;
            s.t += DT;
            states.push(s);
        }
        Route { states }
    }

    /// A route along real camera poses (KITTI ground truth: `world_from_camera` with camera
    /// x right, y down, z forward) at the given stamps, projected to the ground plane.
    pub fn from_camera_poses(poses: &[crate::core::geometry::Pose3], stamps: &[f64]) -> Option<Self> {
        if poses.len() < 2 || stamps.len() < poses.len() {
            return None;
        }
        let mut states = Vec::with_capacity(poses.len());
        for (i, (p, &t)) in poses.iter().zip(stamps).enumerate() {
            let c = p.translation.vector;
            let forward = p.rotation * nalgebra::Vector3::z();
            let (x, y) = (c.z, -c.x);
            let yaw = (-forward.x).atan2(forward.z);
            let speed = if i > 0 {
                let q = poses[i - 1].translation.vector;
                ((c - q).norm() / (t - stamps[i - 1]).max(1e-6)).min(60.0)
            } else {
                0.0
            };
            states.push(VehicleState { t: t - stamps[0], x, y, yaw, speed });
        }
        Some(Route { states })
    }

    /// Duration, seconds.
    pub fn duration(&self) -> f64 {
        self.states.last().map(|s| s.t).unwrap_or(0.0)
    }

    /// The states, in time order.
    pub fn states(&self) -> &[VehicleState] {
        &self.states
    }

    /// The state at time `t` (linear interpolation; clamped to the route).
    pub fn at(&self, t: f64) -> VehicleState {
        let i = self.states.partition_point(|s| s.t <= t);
        if i == 0 {
            return self.states[0];
        }
        if i >= self.states.len() {
            return self.states[self.states.len() - 1];
        }
        let (a, b) = (self.states[i - 1], self.states[i]);
        let f = ((t - a.t) / (b.t - a.t).max(1e-12)).clamp(0.0, 1.0);
        let mut dyaw = b.yaw - a.yaw;
        while dyaw > std::f64::consts::PI {
            dyaw -= 2.0 * std::f64::consts::PI;
        }
        while dyaw < -std::f64::consts::PI {
            dyaw += 2.0 * std::f64::consts::PI;
        }
        VehicleState {
            t,
            x: a.x + f * (b.x - a.x),
            y: a.y + f * (b.y - a.y),
            yaw: a.yaw + f * dyaw,
            speed: a.speed + f * (b.speed - a.speed),
        }
    }

    /// Path length, metres.
    pub fn length(&self) -> f64 {
        self.states.windows(2).map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_respects_limits_and_is_deterministic() {
        let model = VehicleModel { max_speed: 30.0, ..Default::default() };
        let a = Route::from_model(&model, 60.0, 4);
        assert_eq!(a, Route::from_model(&model, 60.0, 4));
        assert!(a.states().iter().all(|s| s.speed >= 0.0 && s.speed <= 30.0 + 1e-9));
        assert!(a.length() > 100.0);
        let mid = a.at(30.005);
        assert!(mid.t == 30.005 && mid.x.is_finite());
    }

    #[test]
    fn a_robot_drives_slowly_and_turns_on_the_spot() {
        let model = RobotModel::default();
        let route = Route::from_robot_model(&model, 60.0, 7);
        assert_eq!(route, Route::from_robot_model(&model, 60.0, 7));
        let states = route.states();
        assert!(states.iter().all(|s| s.speed >= 0.0 && s.speed <= model.max_speed + 1e-9));
        // Turning while standing: yaw changes where the robot does not move.
        let on_the_spot: f64 = states
            .windows(2)
            .filter(|w| w[0].speed == 0.0 && w[1].speed == 0.0)
            .map(|w| (w[1].yaw - w[0].yaw).abs())
            .sum();
        assert!(on_the_spot > std::f64::consts::PI, "turned {on_the_spot} rad on the spot");
        let fastest_turn = states.windows(2).map(|w| (w[1].yaw - w[0].yaw).abs() / DT).fold(0.0, f64::max);
        assert!(fastest_turn <= model.max_turn_rate + model.max_speed * model.max_curvature + 1e-6);
        // It drives too, at most at its top speed.
        assert!(route.length() > 5.0 && route.length() < 36.0, "{} m", route.length());
    }
}
