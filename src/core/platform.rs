//! What the camera is carried by, and how fast that can go: a step faster than its platform's
//! bound is not a measurement of it (an estimator out of its domain — a network shown a kitchen
//! as if it were a road), so it is limited to the bound and its covariance widened to cover what
//! was claimed ([`super::pipeline::Pipeline::set_platform`]).

use std::str::FromStr;

use crate::window::problem::Sideways;

/// A car's direction of travel out of its camera's ground plane within a window of keyframes,
/// degrees, as a standard deviation: the RMS, over the ground truth of KITTI sequences 00–05 and
/// 07–10 (06 holds the clip the benchmarks report on), of each 10 Hz step's angle above the
/// camera's horizontal less the mean of the 8 steps before it — the body's pitching within a
/// window's span, which the window's one ground plane does not follow. (The robust spread is
/// 0.21°: the tail is braking and bumps, which the factor's Cauchy kernel takes.)
pub const WHEELED_TRAVEL_SIGMA_DEG: f64 = 0.42;

/// A car's direction of travel across its heading, degrees, as a standard deviation: the robust
/// spread (1.4826 × the median absolute deviation), over the ground truth of KITTI sequences
/// 00–05 and 07–10 (06 holds the clip the benchmarks report on), of each 10 Hz step's chord
/// angle off the heading half-way through the step (the camera's yaw at its start plus half the
/// step's turn), steps of 0.3 m or more. Its RMS on the near-straight steps (curvature under
/// 0.005 /m, 61 % of them) is 0.62°.
pub const WHEELED_SLIP_SIGMA_DEG: f64 = 0.63;

/// A car's camera's distance ahead of the axle that does not steer, metres, as the standard
/// deviation of the sideways motion it adds (`L·ψ` turning by `ψ`): least squares of each step's
/// sideways motion on its turn over the same KITTI steps gives L = 0.85 m, and with it and
/// [`WHEELED_SLIP_SIGMA_DEG`] the steps' whitened sideways motion has an RMS of 1.05 and 98.6 %
/// of them within 3σ.
pub const WHEELED_LEVER_SIGMA_M: f64 = 0.85;

/// The vehicle or person carrying the camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Platform {
    /// A road vehicle.
    #[default]
    Car,
    /// A ground robot.
    Robot,
    /// A camera carried by hand.
    Handheld,
}

impl Platform {
    /// The fastest the platform goes, m/s: a car on a motorway at 250 km/h, a ground robot at a
    /// run (delivery and warehouse robots stay under 2 m/s), a person running with the camera.
    pub fn max_speed_m_s(&self) -> f64 {
        match self {
            Platform::Car => 70.0,
            Platform::Robot => 3.0,
            Platform::Handheld => 5.0,
        }
    }

    /// The direction of travel between keyframes out of the camera's ground plane, radians, as a
    /// standard deviation: a wheeled platform rolls on its ground, so its steps lie in the plane
    /// up to the body's pitching on its suspension ([`WHEELED_TRAVEL_SIGMA_DEG`]); a hand-held
    /// camera's leave it freely (`None`).
    pub fn travel_sigma_rad(&self) -> Option<f64> {
        match self {
            Platform::Car | Platform::Robot => Some(WHEELED_TRAVEL_SIGMA_DEG.to_radians()),
            Platform::Handheld => None,
        }
    }

    /// How far a step leaves the platform's forward direction: a wheeled platform's wheels roll
    /// where they point ([`WHEELED_SLIP_SIGMA_DEG`], [`WHEELED_LEVER_SIGMA_M`]); a hand-held
    /// camera moves any way (`None`).
    pub fn sideways(&self) -> Option<Sideways> {
        match self {
            Platform::Car | Platform::Robot => Some(Sideways {
                slip_sigma_rad: WHEELED_SLIP_SIGMA_DEG.to_radians(),
                lever_sigma_m: WHEELED_LEVER_SIGMA_M,
            }),
            Platform::Handheld => None,
        }
    }

    /// Whether the camera sees a ground plane at its mount's height: a wheeled platform's road
    /// or floor (the metric scale's cue); a hand-held camera's height over the floor is unknown.
    pub fn has_ground(&self) -> bool {
        !matches!(self, Platform::Handheld)
    }

    /// The speed a camera is assumed to move at where nothing it sees measures the metric scale
    /// (no ground, no depth), m/s: its odometry's lengths are then this guess's, the scale is
    /// reported unobserved and the pose covariance carries a scale error as large as the scale
    /// itself ([`super::integrator::UNOBSERVED_SCALE_SIGMA`]). A person's preferred walking speed,
    /// 1.4 m/s (Bohannon 1997, "Comfortable and maximum walking speed of adults aged 20–79
    /// years"). `None` for a wheeled platform: its scale is its ground's, and without the ground
    /// in view it has none.
    pub fn assumed_speed_m_s(&self) -> Option<f64> {
        match self {
            Platform::Car | Platform::Robot => None,
            Platform::Handheld => Some(1.4),
        }
    }

    /// The camera's height above its ground where none is given, metres: a car's roof-line
    /// mount as KITTI's (1.65 m), a small ground robot's camera (0.3 m; they are mounted at
    /// 0.2–0.5 m). A hand-held camera has no ground; its value is the car's and goes unused.
    pub fn default_camera_height_m(&self) -> f64 {
        match self {
            Platform::Car | Platform::Handheld => 1.65,
            Platform::Robot => 0.3,
        }
    }

    /// Its name as the parameter spells it.
    pub fn name(&self) -> &'static str {
        match self {
            Platform::Car => "car",
            Platform::Robot => "robot",
            Platform::Handheld => "handheld",
        }
    }
}

impl FromStr for Platform {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "car" => Ok(Platform::Car),
            "robot" => Ok(Platform::Robot),
            "handheld" => Ok(Platform::Handheld),
            other => Err(format!("unknown platform '{other}' (car, robot or handheld)")),
        }
    }
}
