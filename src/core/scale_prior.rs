//! What the metric scale rests on that no step measures: the camera height above the road and
//! the focal length. Every step's length is proportional to both (a road point's depth is
//! `H·f / (v − c_y)` for a level camera), so a relative error in either scales the whole
//! trajectory by one common factor, and a wrong focal length scales every turn read from the
//! flow as well. [`prior_bias`] gives those shared errors' standard deviations, which the pose
//! covariance carries ([`super::integrator::PoseIntegrator::set_shared_bias`]).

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

/// The errors every step shares through the camera height (`height_sigma_m` on `height_m`) and
/// the focal length (`intrinsics`), independent: the scale's relative error is both's, and the
/// turn's the focal length's (a rotation read from the flow is flow over focal length).
pub fn prior_bias(height_m: f64, height_sigma_m: f64, intrinsics: IntrinsicsSource) -> SharedBias {
    let height = if height_m > 0.0 && height_sigma_m.is_finite() { height_sigma_m.max(0.0) / height_m } else { 0.0 };
    let focal = intrinsics.focal_relative_sigma();
    SharedBias { scale: height.hypot(focal), turn: focal, ..SharedBias::default() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_is_as_uncertain_as_what_it_rests_on() {
        // 5 cm on 1.65 m and a calibrated camera: about 3 %.
        let calibrated = prior_bias(1.65, 0.05, IntrinsicsSource::Calibrated);
        assert!((calibrated.scale - 0.0307).abs() < 1e-3, "{calibrated:?}");
        assert_eq!(calibrated.turn, CALIBRATED_FOCAL_SIGMA);
        // The default field of view dominates everything else.
        let assumed = prior_bias(1.65, 0.05, IntrinsicsSource::DefaultFov);
        assert!(assumed.scale > 0.45 && assumed.scale < 0.46, "{assumed:?}");
        assert_eq!(assumed.turn, DEFAULT_FOV_FOCAL_SIGMA);
        // A self-calibration that could not decide counts as the default.
        let failed = IntrinsicsSource::Estimated { relative_sigma: f64::INFINITY };
        assert_eq!(failed.focal_relative_sigma(), DEFAULT_FOV_FOCAL_SIGMA);
        let estimated = IntrinsicsSource::Estimated { relative_sigma: 0.03 };
        assert_eq!(estimated.focal_relative_sigma(), 0.03);
    }
}
