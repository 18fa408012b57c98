//! What the metric scale rests on that no step measures: the camera height above the road (or a
//! depth camera's calibration, where its depths hold the scale) and the focal length. Every
//! step's length is proportional to both (a road point's depth is `H·f / (v − c_y)` for a level
//! camera), so a relative error in either scales the whole trajectory by one common factor, and
//! a wrong focal length scales every turn read from the flow as well.
//! [`ScalePrior::shared_bias`] gives those shared errors' standard deviations, which the pose
//! covariance carries ([`super::integrator::PoseIntegrator::set_shared_bias`]).

use super::estimator::ScaleSource;
use super::integrator::SharedBias;

/// Where the intrinsics of the frames come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IntrinsicsSource {
    /// A `CameraInfo` message or a calibration file.
    Calibrated,
    /// A configured focal length (`camera.fx`, `--fx`).
    ConfiguredFocal,
    /// A configured horizontal field of view (`camera.hfov_deg`, `--hfov`).
    ConfiguredFov,
    /// Estimated from the first frames, with this relative standard deviation of the focal
    /// length ([`crate::priors::intrinsics::FocalEstimate::relative_sigma`]).
    Estimated {
        /// The estimate's relative standard deviation.
        relative_sigma: f64,
    },
    /// None known: the estimator's default field of view is used.
    DefaultFov,
}

/// Relative standard deviation of a calibrated focal length (a checkerboard calibration's focal
/// length is typically within a few tenths of a percent; lens heating and refocusing add as
/// much).
pub const CALIBRATED_FOCAL_SIGMA: f64 = 0.005;
/// Relative standard deviation of a focal length from a configured field of view (a data
/// sheet's FoV, rounded to the degree, of the lens as sold rather than as mounted: about a
/// degree at 60°, 2 % of the focal length).
pub const CONFIGURED_FOV_FOCAL_SIGMA: f64 = 0.02;
/// Relative standard deviation (of `ln f`) of the focal length the default field of view
/// assumes: dashcams and robot cameras span 50–140° of horizontal FoV, which is `ln f` from
/// +0.59 to −1.19 about the 80° default; a standard deviation of 0.45 puts that span within
/// about two of it.
pub const DEFAULT_FOV_FOCAL_SIGMA: f64 = 0.45;

impl IntrinsicsSource {
    /// The relative standard deviation of the focal length from this source.
    pub fn focal_relative_sigma(&self) -> f64 {
        match *self {
            IntrinsicsSource::Calibrated | IntrinsicsSource::ConfiguredFocal => CALIBRATED_FOCAL_SIGMA,
            IntrinsicsSource::ConfiguredFov => CONFIGURED_FOV_FOCAL_SIGMA,
            IntrinsicsSource::Estimated { relative_sigma } if relative_sigma.is_finite() => {
                relative_sigma.max(CALIBRATED_FOCAL_SIGMA)
            }
            IntrinsicsSource::Estimated { .. } | IntrinsicsSource::DefaultFov => DEFAULT_FOV_FOCAL_SIGMA,
        }
    }

    /// A short name for diagnostics.
    pub fn name(&self) -> &'static str {
        match self {
            IntrinsicsSource::Calibrated => "calibrated",
            IntrinsicsSource::ConfiguredFocal => "configured focal length",
            IntrinsicsSource::ConfiguredFov => "configured field of view",
            IntrinsicsSource::Estimated { .. } => "self-calibrated",
            IntrinsicsSource::DefaultFov => "default field of view",
        }
    }
}

/// Relative standard deviation of a depth camera's scale: the systematic part of its depth
/// error, which every step measured on its depths shares. Data sheets bound the absolute depth
/// error at 1–2 % of the distance (Intel RealSense D400: within 2 % at 2 m; Azure Kinect:
/// 11 mm + 0.1 %), so about 1 % as a standard deviation.
pub const DEPTH_SCALE_SIGMA: f64 = 0.01;

/// What the metric scale rests on outside the estimator, as relative standard deviations: the
/// camera height (a road's depth is `H·f / (v − c_y)` for a level camera) and the focal length.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScalePrior {
    /// The camera height's standard deviation over the height.
    pub height: f64,
    /// The focal length's relative standard deviation.
    pub focal: f64,
}

impl ScalePrior {
    /// The prior of a camera `height_m` above the ground (to `height_sigma_m`) with intrinsics
    /// from `intrinsics`.
    pub fn new(height_m: f64, height_sigma_m: f64, intrinsics: IntrinsicsSource) -> Self {
        let height =
            if height_m > 0.0 && height_sigma_m.is_finite() { height_sigma_m.max(0.0) / height_m } else { 0.0 };
        ScalePrior { height, focal: intrinsics.focal_relative_sigma() }
    }

    /// The errors every step shares whose metric scale `source` measured, independent: the
    /// scale's relative error is the focal length's and, where measured depths hold the scale,
    /// the depth camera's ([`DEPTH_SCALE_SIGMA`]; the camera height is then solved on them), else
    /// the camera height's; the turn's is the focal length's (a rotation read from the flow is
    /// flow over focal length).
    pub fn shared_bias(&self, source: Option<ScaleSource>) -> SharedBias {
        let scale = match source {
            Some(ScaleSource::Depth) => DEPTH_SCALE_SIGMA,
            _ => self.height,
        };
        SharedBias { scale: scale.hypot(self.focal), turn: self.focal, ..SharedBias::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_is_as_uncertain_as_what_it_rests_on() {
        // 5 cm on 1.65 m and a calibrated camera: about 3 %.
        let calibrated = ScalePrior::new(1.65, 0.05, IntrinsicsSource::Calibrated).shared_bias(Some(ScaleSource::Road));
        assert!((calibrated.scale - 0.0307).abs() < 1e-3, "{calibrated:?}");
        assert_eq!(calibrated.turn, CALIBRATED_FOCAL_SIGMA);
        // The default field of view dominates everything else.
        let assumed = ScalePrior::new(1.65, 0.05, IntrinsicsSource::DefaultFov).shared_bias(None);
        assert!(assumed.scale > 0.45 && assumed.scale < 0.46, "{assumed:?}");
        assert_eq!(assumed.turn, DEFAULT_FOV_FOCAL_SIGMA);
        // A self-calibration that could not decide counts as the default.
        let failed = IntrinsicsSource::Estimated { relative_sigma: f64::INFINITY };
        assert_eq!(failed.focal_relative_sigma(), DEFAULT_FOV_FOCAL_SIGMA);
        let estimated = IntrinsicsSource::Estimated { relative_sigma: 0.03 };
        assert_eq!(estimated.focal_relative_sigma(), 0.03);
    }

    #[test]
    fn measured_depths_take_the_camera_heights_place_in_the_scale() {
        // A robot's camera 0.3 m up to 5 cm: the height alone is 17 % of the scale; its depth
        // camera's 1 % replaces it where the depths hold the scale.
        let prior = ScalePrior::new(0.3, 0.05, IntrinsicsSource::Calibrated);
        let on_floor = prior.shared_bias(Some(ScaleSource::Road));
        let on_depth = prior.shared_bias(Some(ScaleSource::Depth));
        assert!((on_floor.scale - 0.1667).abs() < 1e-3, "{on_floor:?}");
        assert!((on_depth.scale - DEPTH_SCALE_SIGMA.hypot(CALIBRATED_FOCAL_SIGMA)).abs() < 1e-12, "{on_depth:?}");
        assert_eq!(on_depth.turn, on_floor.turn);
    }
}
