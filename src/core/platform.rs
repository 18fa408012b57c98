//! What the camera is carried by, and how fast that can go: a step faster than its platform's
//! bound is not a measurement of it (an estimator out of its domain — a network shown a kitchen
//! as if it were a road), so it is limited to the bound and its covariance widened to cover what
//! was claimed ([`super::pipeline::Pipeline::set_platform`]).

use std::str::FromStr;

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
