//! The keyframe sliding window: the back end that turns tracked points, the road, depth images,
//! the motion's smoothness and a wheeled platform's rolling on its road into poses, each cue
//! weighted by its own noise and a robust kernel, solved as one least-squares problem
//! ([`problem`]) — windowed bundle adjustment with the ground plane as a state (its height's
//! prior the configured camera height, which fixes the metric scale from every tracked road
//! point in the window, not from one pair; a hand-held camera has no ground, and its scale is
//! its depth images').
//!
//! A new keyframe is first tracked against the window's points (its pose and their depths free,
//! the older keyframes held; from a constant-velocity prediction and from the essential matrix
//! of its matches, at the last speed and at the length its points measure), its new points
//! triangulated, then the whole window solved. When the window is full its oldest keyframe
//! leaves: its points move to the next keyframe that saw them, and the new oldest is held as the
//! gauge. The newest step and its covariance (the solver's, the points marginalised) go out;
//! until the window first slides, the step from the last frame as published to the new keyframe
//! as solved, so that the published path follows the solve while its scale is being found; after
//! it, the new keyframe turned as solved and moved by its solved displacement from the previous
//! keyframe as published, so that the orientation corrections the window makes after a keyframe
//! was published reach the path and its position corrections do not make it jump. A frame
//! between keyframes is located against the window's points alone and published from the last
//! frame.

pub mod problem;

use nalgebra::{DMatrix, Matrix3, Matrix6, Rotation3, Vector2, Vector3};

use crate::core::platform::Platform;
use crate::geometry::two_view::{relative_pose, rotation_between, RansacParams};
use problem::{Freed, Ground, Intrinsics, Noise, Point, PoseState, Problem, RelativePose, Sideways, Sighting};

/// The χ²(3) value 99 % of a correct 3-vector measurement's squared whitened residual stays
/// under: where a measured relative pose's translation or rotation lies beyond it, the Cauchy
/// kernel scaled by it down-weights that half.
pub const RELATIVE_GATE_CHI2: f64 = 11.34;

/// Settings of the window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowConfig {
    /// Keyframes in the window.
    pub keyframes: usize,
    /// Noise and kernel scales.
    pub noise: Noise,
    /// Levenberg–Marquardt iterations a solve (a keyframe's, a frame's location): a keyframe's
    /// pose is solved again at each later keyframe while it is in the window, so one solve need
    /// not converge. (On the development drives, synthetic seeds 201–203, five gave a mean t_err
    /// of 0.78 %, three 0.76 %, with the keyframe solve a fifth faster.)
    pub iterations: usize,
    /// A point whose ray meets the ground within this many camera heights may be on the road
    /// (beyond, the road's points carry no scale a keyframe's baseline can see).
    pub road_depth_heights: f64,
    /// A point with a sighting this many standard deviations off after the solve is dropped.
    pub outlier_sigmas: f64,
    /// Rays closer than this (radians) give a point no depth by triangulation.
    pub min_parallax_rad: f64,
    /// The camera looks at a ground plane at the configured camera height (a wheeled
    /// platform's road or floor): its points get road factors and the plane is solved. Off (a
    /// hand-held camera), the scale comes from depth images or measured steps alone.
    pub road: bool,
    /// Where nothing in the first pair's view observes the metric scale (no road, no measured
    /// depth), the window starts on a first step at this speed, m/s, instead of failing
    /// ([`Platform::assumed_speed_m_s`]): its lengths are then relative, the window keeps the
    /// scale it started on ([`Problem::length_anchor`]) and says so
    /// ([`SlidingWindow::scale_observed`]). `None`: such a pair fails with
    /// [`WindowError::NoScale`].
    pub assumed_speed_m_s: Option<f64>,
}

/// A Kinect-class depth image's standard deviation over the depth squared, 1/metres: the random
/// error of depth from disparity, 1.5 mm at 0.5 m to 4 cm at 5 m (Khoshelham and Elberink 2012,
/// "Accuracy and resolution of Kinect depth data"), about 1.6·10⁻³·d².
pub const DEPTH_SIGMA_PER_M2: f64 = 0.0016;

impl WindowConfig {
    /// The defaults for a tracked image whose flow is good to about a pixel.
    pub fn new() -> Self {
        WindowConfig {
            keyframes: 8,
            noise: Noise {
                pixel_sigma: 0.7,
                road_sigma: 0.05,
                height_sigma: 0.03,
                up_sigma_rad: 2f64.to_radians(),
                acceleration_sigma: 3.0,
                angular_acceleration_sigma: 1.0,
                kernel: 2.0,
                relative_gate_chi2: RELATIVE_GATE_CHI2,
                travel_sigma_rad: Platform::default().travel_sigma_rad(),
                sideways: Platform::default().sideways(),
                // Solved for rather than taken as mounted: on development drives (seeds 201
                // and 203) with the camera yawed 5-10 deg without saying so, a fixed forward
                // direction made the sideways factors bend the steps.
                forward_sigma_rad: 2f64.to_radians(),
                depth_sigma_per_m2: DEPTH_SIGMA_PER_M2,
            },
            iterations: 3,
            road_depth_heights: 25.0,
            outlier_sigmas: 6.0,
            min_parallax_rad: 0.3f64.to_radians(),
            road: Platform::default().has_ground(),
            assumed_speed_m_s: Platform::default().assumed_speed_m_s(),
        }
    }
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self::new()
    }
}

/// Why a keyframe could not be added.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WindowError {
    /// Too few points tracked into the keyframe.
    #[error("only {0} points tracked")]
    TooFewTracks(usize),
    /// The first two keyframes' matches gave no essential matrix.
    #[error("no relative pose from the first pair's {0} matches")]
    NoInitialPose(usize),
    /// Nothing in the first pair's view is on the ground or has a measured depth: the metric
    /// scale is not observed.
    #[error("no road points or measured depths in the first pair: the metric scale is not observed")]
    NoScale,
    /// The solve produced a non-finite pose.
    #[error("the window's solve diverged")]
    Diverged,
}

/// The newest step out of the window.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowStep {
    /// `previous_from_current` from the last frame as published (the previous keyframe, or a
    /// frame tracked since) to the new keyframe: where the solve puts it while the window is
    /// [`SlidingWindow::initialising`] (so that composing the published steps gives the solve's
    /// newest pose); once it slides, turned as the solve turns it and moved by the solved
    /// displacement from the previous keyframe as published.
    pub previous_from_current: PoseState,
    /// Its covariance, (translation, rotation): the solved keyframe step's, the share of it the
    /// time since the last frame is, and once the window slides the turn the solve has since
    /// given the previous keyframe.
    pub covariance: Matrix6<f64>,
    /// Points tracked into the newest keyframe.
    pub tracked: usize,
    /// Road points the solve kept on the ground (within the kernel's scale): how many hold the
    /// metric scale.
    pub road_inliers: usize,
    /// How well the solved ground plane's tilt is known, radians, from how far the road
    /// departs from it ([`road_tilt_sigma`]); `None` with fewer than [`MIN_ROAD_POINTS`] road
    /// points kept.
    pub road_tilt_sigma_rad: Option<f64>,
    /// Points whose measured depth the solve kept (within the kernel's scale).
    pub depth_inliers: usize,
    /// The ground plane as solved.
    pub ground: Ground,
    /// Measured relative poses in the window, and how many of them lie within the χ² gate of
    /// the solution.
    pub measured_steps: (usize, usize),
}

/// A relative pose measured by something other than the tracks (the network), from a keyframe
/// in the window to the new one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredStep {
    /// The keyframe it starts from, counted back from the new one (1: the newest in the window).
    pub keyframes_back: usize,
    /// The new keyframe seen from that one.
    pub step: PoseState,
    /// Its covariance, (translation, rotation) in that keyframe's frame.
    pub covariance: Matrix6<f64>,
}

/// A frame between keyframes, tracked against the window ([`SlidingWindow::publish_frame`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStep {
    /// `previous_from_current` from the last frame as published.
    pub previous_from_current: PoseState,
    /// Its covariance, (translation, rotation) in the last frame's frame.
    pub covariance: Matrix6<f64>,
}

/// A point's place in the newest keyframe while it is still tracked.
type Tip = Option<Vector2<f64>>;

/// The window.
#[derive(Debug, Clone)]
pub struct SlidingWindow {
    config: WindowConfig,
    intrinsics: Intrinsics,
    stamps: Vec<i64>,
    poses: Vec<PoseState>,
    dt_s: Vec<f64>,
    points: Vec<Point>,
    tips: Vec<Tip>,
    ground: Ground,
    /// The ground as mounted, its forward direction as the drive has measured it so far (its
    /// standard deviation `config.noise.forward_sigma_rad`).
    ground_prior: Ground,
    relative: Vec<RelativePose>,
    /// Whether the window's lengths are metric (else they are the first step's assumed speed's).
    scale_observed: bool,
    /// The last frame's pose as published, in the published path's frame (the window's until
    /// it slides).
    published: PoseState,
    /// The newest keyframe's pose as published, in the published path's frame: turned as the
    /// window turns it, its position the published path's.
    published_keyframe: PoseState,
    /// The covariance of the newest keyframe's rotation when it was published (the solve's,
    /// against the window's oldest keyframe): how far a later solve may still turn it.
    published_keyframe_rotation: Matrix3<f64>,
    /// The last frame's stamp (a keyframe's or one tracked between keyframes).
    last_stamp_ns: i64,
    /// The newest keyframe step's covariance and its time, seconds: frames between keyframes
    /// publish their share of it.
    keyframe_step: (Matrix6<f64>, f64),
    /// The last frame's pose in the window, and its step from the frame before and that step's
    /// time, seconds: the next frame's prediction.
    last_frame: (PoseState, PoseState, f64),
    /// Whether a keyframe has left the window.
    slid: bool,
    /// The translation variance per axis published for the frames turned from the first
    /// keyframe ([`SlidingWindow::publish_turn`]), m².
    turn_variance: f64,
}

impl SlidingWindow {
    /// A window whose first keyframe, at `stamp_ns`, is the origin; its points start at
    /// `pixels`, with the depths a depth image measured there (`depths`, one for each pixel, or
    /// empty). The camera sees the ground `ground_prior` as mounted.
    pub fn start(
        config: WindowConfig,
        intrinsics: Intrinsics,
        ground_prior: Ground,
        stamp_ns: i64,
        pixels: &[Vector2<f64>],
        depths: &[Option<f64>],
    ) -> Self {
        let mut window = SlidingWindow {
            config,
            intrinsics,
            stamps: vec![stamp_ns],
            poses: vec![PoseState::identity()],
            dt_s: vec![0.0],
            points: Vec::new(),
            tips: Vec::new(),
            ground: ground_prior,
            ground_prior,
            relative: Vec::new(),
            scale_observed: true,
            published: PoseState::identity(),
            published_keyframe: PoseState::identity(),
            published_keyframe_rotation: Matrix3::zeros(),
            last_stamp_ns: stamp_ns,
            keyframe_step: (Matrix6::identity(), 1.0),
            last_frame: (PoseState::identity(), PoseState::identity(), 0.0),
            slid: false,
            turn_variance: 0.0,
        };
        window.tips = pixels.iter().map(|p| Some(*p)).collect();
        window.points =
            pixels.iter().enumerate().map(|(i, p)| window.new_point(0, p, depths.get(i).copied().flatten())).collect();
        window
    }

    /// The platform's direction of travel out of the ground plane as a standard deviation and
    /// its sideways motion (`None`: not carried on wheels; [`Noise::travel_sigma_rad`],
    /// [`Noise::sideways`]).
    pub fn set_wheeled_motion(&mut self, travel_sigma_rad: Option<f64>, sideways: Option<Sideways>) {
        self.config.noise.travel_sigma_rad = travel_sigma_rad;
        self.config.noise.sideways = sideways;
    }

    /// Whether the window's lengths are metric: false where it started on an assumed speed
    /// ([`WindowConfig::assumed_speed_m_s`]), nothing it sees measuring the scale.
    pub fn scale_observed(&self) -> bool {
        self.scale_observed
    }

    /// Whether the window still holds its first keyframe (it has not slid yet): its scale is
    /// then still being found, and the steps it publishes carry its corrections of the earlier
    /// ones ([`WindowStep::previous_from_current`]).
    pub fn initialising(&self) -> bool {
        !self.slid
    }

    /// Whether the camera sees a ground plane at the camera height ([`WindowConfig::road`]).
    pub fn sees_road(&self) -> bool {
        self.config.road
    }

    /// The intrinsics the window tracks with.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The newest keyframe's stamp.
    pub fn newest_stamp(&self) -> i64 {
        self.stamps.last().copied().unwrap_or(i64::MIN)
    }

    /// The last frame's stamp: the newest keyframe's, or a later frame's tracked against the
    /// window ([`SlidingWindow::publish_frame`]).
    pub fn last_stamp(&self) -> i64 {
        self.last_stamp_ns
    }

    /// Keyframes in the window.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Never: a window starts with its first keyframe.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The ground plane as last solved.
    pub fn ground(&self) -> Ground {
        self.ground
    }

    /// The next step, `dt_s` after the newest keyframe, if the window keeps its last step's
    /// velocity and turn rate (`None` before it has a step).
    pub fn predicted_step(&self, dt_s: f64) -> Option<PoseState> {
        let n = self.poses.len();
        (n >= 2).then(|| {
            constant_velocity(&self.poses[n - 2].between(&self.poses[n - 1]), dt_s / self.dt_s[n - 1].max(1e-6))
        })
    }

    /// The next frame, `dt_s` after the last one, seen from the newest keyframe, if it keeps the
    /// last frame's velocity and turn rate (`None` before the window has a step).
    pub fn predicted_frame(&self, dt_s: f64) -> Option<PoseState> {
        if self.last_stamp_ns == self.newest_stamp() || self.poses.len() < 2 {
            return self.predicted_step(dt_s);
        }
        Some(self.extrapolated_frame(self.poses.len() - 1, dt_s))
    }

    /// A frame `dt_s` after the last one (which is not keyframe `keyframe`), seen from keyframe
    /// `keyframe`, at the last frame's velocity and turn rate.
    fn extrapolated_frame(&self, keyframe: usize, dt_s: f64) -> PoseState {
        let (pose, step, step_s) = &self.last_frame;
        self.poses[keyframe].between(pose).compose(&constant_velocity(step, dt_s / step_s.max(1e-6)))
    }

    /// Where the tracked points are in the newest keyframe (`None`: no longer tracked).
    pub fn tips(&self) -> &[Tip] {
        &self.tips
    }

    /// The depth along `bearing` (z = 1) at which its ray meets the ground plane, where the road
    /// is used and the ray meets it below the horizon.
    fn ground_depth(&self, bearing: &Vector3<f64>) -> Option<f64> {
        let along_up = self.ground.up.dot(bearing);
        (self.config.road && along_up < 0.0).then(|| self.ground.height / -along_up)
    }

    /// [`Self::ground_depth`] where it is near enough for the ray to be taken for the road's
    /// (within [`WindowConfig::road_depth_heights`] camera heights).
    fn road_depth(&self, bearing: &Vector3<f64>) -> Option<f64> {
        self.ground_depth(bearing).filter(|d| *d < self.config.road_depth_heights * self.ground.height)
    }

    fn new_point(&self, host: usize, pixel: &Vector2<f64>, measured_depth: Option<f64>) -> Point {
        let bearing = self.intrinsics.bearing(pixel);
        let plane_depth = self.ground_depth(&bearing);
        let may_be_road = self.road_depth(&bearing).is_some();
        let measured_depth = measured_depth.filter(|d| d.is_finite() && *d > 0.0);
        Point {
            host,
            bearing,
            host_pixel: *pixel,
            inverse_depth: measured_depth.or(plane_depth).map(|d| 1.0 / d).unwrap_or(0.05),
            sightings: Vec::new(),
            measured_depth,
            may_be_road,
        }
    }

    fn problem(&self) -> Problem {
        self.problem_with(self.points.clone())
    }

    /// The window's problem with `points` in place of its own: a solve of the new pose against
    /// the window needs only the points the new pose sees (the others' cost does not move).
    fn problem_with(&self, points: Vec<Point>) -> Problem {
        Problem {
            poses: self.poses.clone(),
            dt_s: self.dt_s.clone(),
            fixed: 1,
            ground: self.ground,
            ground_prior: self.ground_prior,
            points,
            intrinsics: self.intrinsics,
            noise: self.config.noise,
            motion_prior: true,
            solve_ground: self.config.road && self.baseline_observes_ground(),
            relative: self.relative.clone(),
            length_anchor: (!self.scale_observed).then(|| self.length_anchor()).flatten(),
        }
    }

    /// Whether the keyframes stand far enough apart for the road to tell where the ground is:
    /// the widest baseline between two of them moves the road more than its tracks' noise
    /// ([`Self::moves_the_road`]). Turning on the spot, the road points' depths are not
    /// observed: solved free, they fit the tracks' noise with sub-millimetre steps, and the
    /// plane chases them (a robot's 6 s spin left it 50° from the mount, and the drive after it
    /// was published at a tenth of its speed). The ground is then held where it was.
    fn baseline_observes_ground(&self) -> bool {
        let baseline = self
            .poses
            .iter()
            .enumerate()
            .flat_map(|(i, a)| self.poses[i + 1..].iter().map(move |b| (a.translation - b.translation).norm()))
            .fold(0.0, f64::max);
        self.moves_the_road(baseline).unwrap_or(true)
    }

    /// Whether a move of `length` metres shifts the median road point (at its depth on the
    /// ground plane) by more than three times the tracks' pixel noise: less, and the tracks
    /// cannot tell it from standing. `None` with no road points.
    fn moves_the_road(&self, length: f64) -> Option<bool> {
        let mut depths: Vec<f64> = self
            .points
            .iter()
            .filter(|p| p.may_be_road)
            .filter_map(|p| self.ground_depth(&p.bearing))
            .filter(|d| d.is_finite())
            .collect();
        if depths.is_empty() {
            return None;
        }
        let mid = depths.len() / 2;
        let depth = *depths.select_nth_unstable_by(mid, f64::total_cmp).1;
        Some(self.intrinsics.fx * length / depth > 3.0 * self.config.noise.pixel_sigma)
    }

    /// The gauge of a window whose scale is not observed: the distance from its oldest pose to
    /// the farthest of the others but the newest (the first pair's: its newest), as it stands.
    fn length_anchor(&self) -> Option<(usize, f64)> {
        let n = self.poses.len();
        let origin = self.poses.first()?.translation;
        let others = if n <= 2 { 1..n } else { 1..n - 1 };
        others
            .map(|k| (k, (self.poses[k].translation - origin).norm()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|(_, length)| *length > 1e-9)
    }

    /// Adds the keyframe at `stamp_ns`, `dt_s` after the newest: `moved[i]` is where tip `i`
    /// went (`None`: lost), `started` the pairs (pixel in the newest keyframe, pixel in the new
    /// one) of tracks starting now, `started_depths` the depths a depth image of the newest
    /// keyframe measured at their first pixels (one each, or empty); `measured` the steps into it
    /// measured otherwise (factors weighted by their covariance, gated by their consistency with
    /// the rest). Solves the window and returns the new step.
    pub fn add_keyframe(
        &mut self,
        stamp_ns: i64,
        dt_s: f64,
        moved: &[Tip],
        started: &[(Vector2<f64>, Vector2<f64>)],
        started_depths: &[Option<f64>],
        measured: &[MeasuredStep],
    ) -> Result<WindowStep, WindowError> {
        let previous = self.poses.len() - 1;
        let new = previous + 1;
        // The matches between the two newest keyframes, for the essential matrix.
        let mut matches: Vec<(Vector2<f64>, Vector2<f64>)> = Vec::new();
        // The established points tracked into the new keyframe: index, pixel in the previous.
        let mut tracked_from: Vec<(usize, Vector2<f64>)> = Vec::new();
        let mut tracked = 0;
        for (i, ((point, tip), to)) in self.points.iter_mut().zip(self.tips.iter_mut()).zip(moved).enumerate() {
            match (tip.as_ref(), to) {
                (Some(from), Some(to)) => {
                    matches.push((*from, *to));
                    tracked_from.push((i, *from));
                    point.sightings.push(Sighting { keyframe: new, pixel: *to });
                    *tip = Some(*to);
                    tracked += 1;
                }
                _ => *tip = None,
            }
        }
        matches.extend(started.iter().copied());
        tracked += started.len();
        if tracked < MIN_TRACKS {
            return Err(WindowError::TooFewTracks(tracked));
        }
        let established = self.points.len();
        for (i, (from, to)) in started.iter().enumerate() {
            let mut point = self.new_point(previous, from, started_depths.get(i).copied().flatten());
            point.sightings.push(Sighting { keyframe: new, pixel: *to });
            self.points.push(point);
            self.tips.push(Some(*to));
        }
        self.stamps.push(stamp_ns);
        self.dt_s.push(dt_s);
        let essential = self.essential_step(&matches);
        let last_measured = measured.iter().find(|m| m.keyframes_back == 1 && self.scale_observed).map(|m| m.step);
        let guess = match (new, essential) {
            (1, None) => return Err(WindowError::NoInitialPose(matches.len())),
            (1, Some(unit)) => self.first_step(unit, established)?,
            (_, essential) => {
                let tracks = tracked_from.iter().filter_map(|&(i, from)| {
                    let point = &self.points[i];
                    point.sightings.last().filter(|s| s.keyframe == new).map(|to| (point, from, to.pixel))
                });
                let measured_length = essential.and_then(|unit| self.measured_length(&unit, previous, tracks));
                self.tracked_step(essential, measured_length, last_measured, dt_s, established)
            }
        };
        // Where the window's lengths are assumed, a measured step's metric length has nothing to
        // agree with: it is not taken.
        let measured = if self.scale_observed { measured } else { &[] };
        for m in measured.iter().filter(|m| (1..=previous + 1).contains(&m.keyframes_back)) {
            if let Some(factor) = RelativePose::new(new - m.keyframes_back, new, m.step, &m.covariance) {
                self.relative.push(factor);
            }
        }
        self.poses.push(self.poses[previous].compose(&guess));
        for i in established..self.points.len() {
            self.triangulate(i);
        }
        let mut problem = self.problem();
        let solved_ground = problem.solve_ground;
        problem.solve(Freed::All, self.config.iterations);
        if problem.poses.iter().any(|p| !p.translation.iter().chain(p.rotation.iter()).all(|v| v.is_finite())) {
            return Err(WindowError::Diverged);
        }
        let solved_covariance = problem.covariance(Freed::All);
        let road = road_fit(&problem);
        let road_inliers = road.len();
        let road_tilt_sigma_rad = road_tilt_sigma(&road);
        let depth_inliers = problem.depth_inliers();
        let measured_steps = (problem.relative.len(), problem.relative_within_gate());
        let keep = self.inliers(&problem);
        self.poses = problem.poses;
        self.ground = problem.ground;
        self.points = problem.points;
        let step = self.poses[previous].between(&self.poses[new]);
        let covariance = step_covariance(solved_covariance.as_ref(), &step, previous, new, 1);
        // While the window still holds its first keyframe, its scale is still being found from
        // the road it sees: the first pair's rests on one pair's road points alone (on the KITTI
        // clip at 3.3 Hz it came out a fifth long, the window's later solves of the same step
        // within 1 %). The new keyframe is then published where the solve puts it, so that the
        // solve's corrections of the earlier steps reach the published path. Once the window
        // slides, it is published turned as the solve turns it and moved by the solved
        // displacement from the newest keyframe as published: the later corrections of a
        // position are small, and as jumps they would break the odometry frame's continuity
        // (REP 105), which a user's controller relies on; those of an orientation are as small,
        // and left out they add up (a pitch the road corrected after the keyframe was published
        // tilted every later step: on the development drives, `benches/dev_drives.sh`, the
        // window's mean t_err was 0.44 % without them, 0.36 % with them).
        let (now, turn) = if self.initialising() {
            (self.poses[new], Matrix6::zeros())
        } else {
            let moved = self.poses[new].translation - self.poses[previous].translation;
            let now = PoseState {
                rotation: self.poses[new].rotation,
                translation: self.published_keyframe.translation + moved,
            };
            let turned =
                solved_covariance.as_ref().map(|c| self.published_keyframe_rotation - rotation_block(c, previous));
            (now, turned.map_or_else(Matrix6::zeros, |t| turn_covariance(&step, &t)))
        };
        if let Some(c) = solved_covariance.as_ref() {
            self.published_keyframe_rotation = rotation_block(c, new);
        }
        let published = self.published.between(&now);
        let share = self.frame_share(stamp_ns, dt_s);
        let since_last = (stamp_ns - self.last_stamp_ns) as f64 * 1e-9;
        self.last_frame = (self.poses[new], self.last_frame.0.between(&self.poses[new]), since_last);
        (self.published, self.published_keyframe, self.last_stamp_ns) = (now, now, stamp_ns);
        self.keyframe_step = (covariance, dt_s);
        self.drop_outliers(&keep);
        let dropping = self.poses.len().saturating_sub(self.config.keyframes.max(2));
        if solved_ground {
            self.keep_forward_information(solved_covariance.as_ref(), dropping);
        }
        while self.poses.len() > self.config.keyframes.max(2) {
            self.drop_oldest();
        }
        Ok(WindowStep {
            previous_from_current: published,
            covariance: covariance * share + turn,
            tracked,
            road_inliers,
            road_tilt_sigma_rad,
            depth_inliers,
            ground: self.ground,
            measured_steps,
        })
    }

    /// Locates a frame `dt_s` after the newest keyframe against the window's points (the older
    /// keyframes held, from `prediction`, the newest keyframe's view of it; the window is unchanged):
    /// `moved[i]` is where tip `i` went. Returns the newest keyframe's view of the frame.
    pub fn locate_frame(&self, dt_s: f64, moved: &[Tip], prediction: &PoseState) -> Result<PoseState, WindowError> {
        let n = self.poses.len();
        let seen: Vec<Point> = self
            .points
            .iter()
            .zip(&self.tips)
            .zip(moved)
            .filter_map(|((point, tip), to)| {
                let (Some(_), Some(to)) = (tip, to) else { return None };
                let mut point = point.clone();
                point.sightings.push(Sighting { keyframe: n, pixel: *to });
                Some(point)
            })
            .collect();
        if seen.len() < MIN_TRACKS {
            return Err(WindowError::TooFewTracks(seen.len()));
        }
        let mut problem = self.problem_with(seen);
        problem.poses.push(self.poses[n - 1].compose(prediction));
        problem.dt_s.push(dt_s);
        let report = problem.solve(Freed::NewestPoseAndPoints, self.config.iterations);
        // A prediction to stay (after standing or turning on the spot), or most tracks left
        // outside the robust kernel: a camera starting off from a standing prediction has the
        // tracks that moved taken for outliers (a robot driving off after a spin was published
        // standing for 1.3 s with 27–46 % of them outside). It is solved again from the
        // essential matrix's direction at the length the points measure, the better kept.
        let standing = self.moves_the_road(prediction.translation.norm()) == Some(false);
        if standing || problem.share_outside_kernel(n) > 0.5 {
            let tracks: Vec<(&Point, Vector2<f64>, Vector2<f64>)> = self
                .points
                .iter()
                .zip(&self.tips)
                .zip(moved)
                .filter_map(|((point, tip), to)| Some((point, (*tip)?, (*to)?)))
                .collect();
            let matches: Vec<_> = tracks.iter().map(|(_, from, to)| (*from, *to)).collect();
            let scaled = self.essential_step(&matches).and_then(|unit| {
                let length = self.measured_length(&unit, n - 1, tracks.iter().copied())?;
                Some(PoseState { rotation: unit.rotation, translation: unit.translation * length })
            });
            if let Some(step) = scaled {
                let mut retried = problem.clone();
                retried.poses[n] = self.poses[n - 1].compose(&step);
                if retried.solve(Freed::NewestPoseAndPoints, self.config.iterations).final_cost < report.final_cost {
                    problem = retried;
                }
            }
        }
        let pose = problem.poses[n];
        if !pose.translation.iter().chain(pose.rotation.iter()).all(|v| v.is_finite()) {
            return Err(WindowError::Diverged);
        }
        Ok(self.poses[n - 1].between(&pose))
    }

    /// Publishes the frame at `stamp_ns`, `dt_s` after the newest keyframe, where the newest
    /// keyframe sees it at `from_keyframe` ([`SlidingWindow::locate_frame`]): the step from the
    /// last frame as published to it, and its covariance, the newest keyframe step's share of
    /// it by time.
    pub fn publish_frame(&mut self, stamp_ns: i64, dt_s: f64, from_keyframe: &PoseState) -> FrameStep {
        let share = self.frame_share(stamp_ns, self.keyframe_step.1.max(dt_s));
        let covariance = self.keyframe_step.0 * share;
        self.publish_at(stamp_ns, from_keyframe, covariance)
    }

    /// Publishes a frame whose pair with the window's only keyframe had too little parallax to
    /// start the window ([`WindowError::NoInitialPose`]): a camera pulling away slowly, whose
    /// turn the window would otherwise lose. `moved` and `started` are as for
    /// [`SlidingWindow::add_keyframe`]; the window keeps its keyframe, and the next frame is
    /// paired with it again. The frame is turned from the keyframe by the rotation that best
    /// explains its matches ([`rotation_between`], the points' parallax down-weighted) and not
    /// moved; its covariance is the rotation's residual, and, in translation, what the
    /// residual's parallax on the road implies the camera has moved since the keyframe (each
    /// ray's residual angle times its depth on the ground plane over the sine of its angle to
    /// the direction of travel, the median; on no road, the assumed speed's distance), so that
    /// the frames published since the keyframe add up to it. `None` before the window has a
    /// single keyframe or with too few matches.
    pub fn publish_turn(
        &mut self,
        stamp_ns: i64,
        moved: &[Tip],
        started: &[(Vector2<f64>, Vector2<f64>)],
    ) -> Option<FrameStep> {
        if self.poses.len() != 1 {
            return None;
        }
        let (b1, b2): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = tracked_pairs(&self.tips, moved)
            .chain(started.iter().copied())
            .map(|(a, b)| (self.intrinsics.bearing(&a).normalize(), self.intrinsics.bearing(&b).normalize()))
            .unzip();
        if b1.len() < MIN_TRACKS {
            return None;
        }
        let pixel_rad = self.config.noise.pixel_sigma / self.intrinsics.fx;
        let fit = rotation_between(&b1, &b2, self.config.noise.kernel * pixel_rad)?;
        let since_keyframe_s = (stamp_ns - self.stamps[0]) as f64 * 1e-9;
        let ground = self.ground;
        let mut moved_m: Vec<f64> = Vec::new();
        if self.config.road {
            for (a, c) in b1.iter().zip(&b2) {
                let below = -ground.up.dot(a);
                let depth = ground.height / below;
                let sine = ground.forward.cross(a).norm();
                if below > 0.0 && depth < self.config.road_depth_heights * ground.height && sine > 0.2 {
                    moved_m.push((fit.rotation * a).angle(c) * depth / sine);
                }
            }
        }
        moved_m.sort_by(f64::total_cmp);
        let moved_m = match moved_m.get(moved_m.len() / 2) {
            Some(m) if moved_m.len() >= MIN_ROAD_POINTS => *m,
            _ => self.config.assumed_speed_m_s.map_or(0.0, |v| v * since_keyframe_s),
        };
        let variance = (moved_m * moved_m - self.turn_variance).max(STANDING_SIGMA_M.powi(2));
        self.turn_variance += variance;
        let rotation_variance = fit.median_residual_rad.max(pixel_rad).powi(2);
        let mut covariance = Matrix6::zeros();
        covariance.fixed_view_mut::<3, 3>(0, 0).fill_diagonal(variance);
        covariance.fixed_view_mut::<3, 3>(3, 3).fill_diagonal(rotation_variance);
        let turned = PoseState { rotation: fit.rotation.transpose(), translation: Vector3::zeros() };
        Some(self.publish_at(stamp_ns, &turned, covariance))
    }

    /// Publishes the frame at `stamp_ns` where the newest keyframe sees it at `from_keyframe`,
    /// with `covariance`: the step from the last frame as published.
    fn publish_at(&mut self, stamp_ns: i64, from_keyframe: &PoseState, covariance: Matrix6<f64>) -> FrameStep {
        let newest = self.poses[self.poses.len() - 1];
        let keyframe = if self.initialising() { newest } else { self.published_keyframe };
        let now = keyframe.compose(from_keyframe);
        let published = self.published.between(&now);
        let in_window = newest.compose(from_keyframe);
        let since_last = (stamp_ns - self.last_stamp_ns) as f64 * 1e-9;
        self.last_frame = (in_window, self.last_frame.0.between(&in_window), since_last);
        (self.published, self.last_stamp_ns) = (now, stamp_ns);
        FrameStep { previous_from_current: published, covariance }
    }

    /// The share of a keyframe step `step_s` long that the time since the last frame is: the
    /// share of the step's covariance a frame at `stamp_ns` publishes, so that the frames a
    /// keyframe step spans add up to its covariance (1 where every frame is a keyframe).
    fn frame_share(&self, stamp_ns: i64, step_s: f64) -> f64 {
        let since_last = (stamp_ns - self.last_stamp_ns) as f64 * 1e-9;
        if step_s > 0.0 && since_last > 0.0 {
            (since_last / step_s).min(1.0)
        } else {
            1.0
        }
    }

    /// Keeps what the `dropping` oldest steps told of the mount's forward direction (a constant
    /// of the drive, unlike the steps) in its prior, as marginalising them would: the window's
    /// information on it beyond the prior's (its solved marginal `covariance`'s last unknown),
    /// taken as shared evenly by the window's steps, the dropped steps' share moving the prior
    /// towards the solved direction. Without it each window would measure the forward direction
    /// anew from a few steps, and its wander would turn the newest steps with it.
    fn keep_forward_information(&mut self, covariance: Option<&DMatrix<f64>>, dropping: usize) {
        let steps = self.poses.len().saturating_sub(1);
        let Some(covariance) = covariance else { return };
        if !self.config.road || dropping == 0 || steps == 0 {
            return;
        }
        let solved_variance = covariance[(covariance.nrows() - 1, covariance.nrows() - 1)];
        if !(solved_variance > 0.0 && solved_variance.is_finite()) {
            return;
        }
        let prior_information = self.config.noise.forward_sigma_rad.powi(-2);
        let gained = (1.0 / solved_variance - prior_information).max(0.0) * dropping.min(steps) as f64 / steps as f64;
        let information = prior_information + gained;
        let prior = self.ground_prior;
        let turn = self.ground.yaw_from(&prior.forward) * gained / information;
        self.ground_prior = Ground::new(prior.up, prior.height, Rotation3::new(prior.up * turn) * prior.forward);
        self.config.noise.forward_sigma_rad = information.sqrt().recip();
    }

    /// The essential matrix's step between the two newest keyframes, unit length, as
    /// `previous_from_current`.
    fn essential_step(&self, matches: &[(Vector2<f64>, Vector2<f64>)]) -> Option<PoseState> {
        let k = &self.intrinsics;
        let norm = |p: &Vector2<f64>| {
            let b = k.bearing(p);
            Vector2::new(b.x, b.y)
        };
        let (x1, x2): (Vec<_>, Vec<_>) = matches.iter().map(|(a, b)| (norm(a), norm(b))).unzip();
        let params = RansacParams { threshold: 1.0 / k.fx, iterations: 200, seed: 0x5eed };
        let pose = relative_pose(&x1, &x2, &params)?;
        let inliers = pose.inliers.iter().filter(|i| **i).count();
        (inliers >= MIN_TRACKS).then(|| {
            // camera2_from_camera1 = (R, t): the current camera seen from the previous is its inverse.
            let rotation = pose.rotation.transpose();
            PoseState { rotation, translation: -(rotation * pose.translation) }
        })
    }

    /// The first step: the essential matrix's, its length as the first keyframe's points
    /// triangulated along it measure it ([`Self::measured_length`]: the road points, or the points
    /// with a measured depth), or where the pair is too slow to triangulate, tracked against the
    /// points at their measured depths; where nothing measures it, at the assumed
    /// speed ([`WindowConfig::assumed_speed_m_s`]), the scale then unobserved. A window does not
    /// start on the network's metric alone: its covariance does not cover its error where it
    /// does not know the scene (a kitchen taken for a road: 0 % of frames inside 3σ).
    fn first_step(&mut self, unit: PoseState, established: usize) -> Result<PoseState, WindowError> {
        let tracks =
            self.points[..established].iter().filter_map(|p| p.sightings.last().map(|s| (p, p.host_pixel, s.pixel)));
        let step = if let Some(length) = self.measured_length(&unit, 0, tracks) {
            PoseState { rotation: unit.rotation, translation: unit.translation * length }
        } else if let Some(step) = self.step_on_measured_depths(&unit, established) {
            step
        } else {
            let speed = self.config.assumed_speed_m_s.ok_or(WindowError::NoScale)?;
            self.scale_observed = false;
            PoseState { rotation: unit.rotation, translation: unit.translation * speed * self.dt_s[1] }
        };
        // The first keyframe's points are triangulated with the scaled step.
        let poses = [self.poses[0], self.poses[0].compose(&step)];
        for i in 0..established {
            self.triangulate_with(i, &poses);
        }
        Ok(step)
    }

    /// The first step tracked against the first keyframe's points at their measured depths
    /// (motion only), from the essential matrix's direction at lengths from 2 mm to 10 m, the best
    /// kept: a slow camera's first pair has too little parallax to triangulate its points, but
    /// a point whose depth is measured needs none. `None` with fewer than [`MIN_ROAD_POINTS`]
    /// such points.
    fn step_on_measured_depths(&self, unit: &PoseState, established: usize) -> Option<PoseState> {
        let points: Vec<Point> = self.points[..established]
            .iter()
            .filter(|p| p.measured_depth.is_some() && !p.sightings.is_empty())
            .cloned()
            .collect();
        if points.len() < MIN_ROAD_POINTS {
            return None;
        }
        // (cost, sightings still in view, step): a step that takes the camera past its points
        // sees none of them, at no cost; the most seen are kept.
        let mut tried: Vec<(f64, usize, PoseState)> = Vec::new();
        for k in 0..24 {
            let length = 0.002 * 1.45f64.powi(k);
            let mut problem = self.problem();
            problem.points = points.clone();
            problem.relative.clear();
            problem.poses.push(
                self.poses[0].compose(&PoseState { rotation: unit.rotation, translation: unit.translation * length }),
            );
            let report = problem.solve(Freed::NewestPoseAndPoints, self.config.iterations);
            let seen = problem
                .points
                .iter()
                .flat_map(|p| p.sightings.iter().map(move |s| (p, s)))
                .filter(|(p, s)| problem.reprojection(p, s).is_some())
                .count();
            tried.push((report.final_cost, seen, self.poses[0].between(&problem.poses[1])));
        }
        let most_seen = tried.iter().map(|t| t.1).max()?;
        tried
            .into_iter()
            .filter(|t| t.1 * 10 >= most_seen * 9)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, _, step)| step)
    }

    /// The length of the `unit` step from keyframe `previous` to a new pose that the `tracks`
    /// (a point, its pixel in `previous` and in the new pose) measure when triangulated: the
    /// median over the road points of the camera height over their depth below it, or where too
    /// few are seen, over the points with a measured depth of their depth (as the window holds
    /// it) over the triangulated one. `None` where too few points measure it.
    fn measured_length<'p>(
        &self,
        unit: &PoseState,
        previous: usize,
        tracks: impl IntoIterator<Item = (&'p Point, Vector2<f64>, Vector2<f64>)>,
    ) -> Option<f64> {
        let (mut road, mut depth): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
        for (point, from, to) in tracks {
            let bearing = self.intrinsics.bearing(&from);
            let Some(triangulated) = self.triangulated_depth(&bearing, &to, unit) else { continue };
            if self.road_depth(&bearing).is_some() {
                road.push(self.ground.height / (-self.ground.up.dot(&bearing) * triangulated));
            }
            if point.measured_depth.is_some() {
                let held = self.poses[previous].to_camera(&self.poses[point.host].to_world(&point.in_host())).z;
                if held > 0.0 {
                    depth.push(held / triangulated);
                }
            }
        }
        let ratios = if road.len() >= MIN_ROAD_POINTS { road } else { depth };
        (ratios.len() >= MIN_ROAD_POINTS).then(|| {
            let mut ratios = ratios;
            ratios.sort_by(f64::total_cmp);
            ratios[ratios.len() / 2]
        })
    }

    /// A later step: tracked against the window's points from a constant-velocity prediction,
    /// from the essential matrix's direction at the last speed and at the length the points
    /// triangulated with it measure (`measured_length`: a camera that starts off after standing
    /// or turning on the spot has no last speed, and from a standing start the robust kernel
    /// takes the tracks that moved for outliers) and from the `measured` step, the best kept.
    /// The guesses are compared on the points whose depth was measured ([`Self::depth_measured`];
    /// the new pose, not solved yet, measures none), unless too few were.
    fn tracked_step(
        &self,
        essential: Option<PoseState>,
        measured_length: Option<f64>,
        measured: Option<PoseState>,
        dt_s: f64,
        established: usize,
    ) -> PoseState {
        let n = self.poses.len();
        let constant_velocity = if self.last_stamp_ns == self.stamps[n - 1] {
            let last = self.poses[n - 2].between(&self.poses[n - 1]);
            constant_velocity(&last, dt_s / self.dt_s[n - 1].max(1e-6))
        } else {
            // Frames were tracked since the newest keyframe: the last one's velocity.
            self.extrapolated_frame(n - 1, (self.stamps[n] - self.last_stamp_ns) as f64 * 1e-9)
        };
        let speed_step = constant_velocity.translation.norm();
        let mut candidates = vec![constant_velocity];
        if let Some(e) = essential {
            candidates.push(PoseState { rotation: e.rotation, translation: e.translation * speed_step });
            candidates
                .extend(measured_length.map(|l| PoseState { rotation: e.rotation, translation: e.translation * l }));
        }
        candidates.extend(measured);
        let mut best: Option<(f64, PoseState)> = None;
        // The established points the new pose sees (its sighting is their last) whose depth was
        // measured ([`Self::depth_measured`]; all of them where too few were).
        let sees = |p: &Point| p.sightings.last().is_some_and(|s| s.keyframe == n);
        let established = &self.points[..established.min(self.points.len())];
        let measured_seen: Vec<Point> =
            established.iter().filter(|p| sees(p) && self.depth_measured(p)).cloned().collect();
        let seen = match measured_seen.len() >= MIN_TRACKS {
            true => measured_seen,
            false => established.iter().filter(|p| sees(p)).cloned().collect(),
        };
        for candidate in candidates {
            let mut problem = self.problem_with(seen.clone());
            problem.poses.push(self.poses[n - 1].compose(&candidate));
            let report = problem.solve(Freed::NewestPoseAndPoints, CANDIDATE_ITERATIONS);
            let step = self.poses[n - 1].between(&problem.poses[n]);
            if best.as_ref().is_none_or(|(cost, _)| report.final_cost < *cost) {
                best = Some((report.final_cost, step));
            }
        }
        best.map(|(_, step)| step).unwrap_or(constant_velocity)
    }

    /// The depth along `bearing` (previous keyframe) of the point seen at `pixel` after `step`.
    fn triangulated_depth(&self, bearing: &Vector3<f64>, pixel: &Vector2<f64>, step: &PoseState) -> Option<f64> {
        let seen = step.rotation * self.intrinsics.bearing(pixel);
        let a = bearing;
        // λa·a − λb·seen = t, least squares.
        let m = nalgebra::Matrix3x2::from_columns(&[*a, -seen]);
        let mtm = m.transpose() * m;
        let lambda = mtm.try_inverse()? * m.transpose() * step.translation;
        let parallax = a.normalize().dot(&seen.normalize()).clamp(-1.0, 1.0).acos();
        (lambda.x > 0.0 && lambda.y > 0.0 && parallax > self.config.min_parallax_rad).then_some(lambda.x)
    }

    /// Whether anything has measured `point`'s depth at the window's poses: a depth image, the
    /// road plane, or a sighting seen with parallax. A point seen only while the camera turned
    /// on the spot, or too far for the steps to move it, fits any depth, and at the depth it
    /// holds its reprojections favour the guess of the smallest translation: a robot driving
    /// off after a spin (synthetic seed 721) had its first five keyframes solved at under 2 mm
    /// a step for 24–34 mm, its hall's walls at the default depth, and never made the
    /// distance up.
    fn depth_measured(&self, point: &Point) -> bool {
        point.measured_depth.is_some()
            || point.may_be_road
            || point.sightings.iter().any(|s| {
                self.poses.get(s.keyframe).is_some_and(|seen| {
                    let step = self.poses[point.host].between(seen);
                    let ray = step.rotation * self.intrinsics.bearing(&s.pixel);
                    point.bearing.normalize().dot(&ray.normalize()).clamp(-1.0, 1.0).acos()
                        > self.config.min_parallax_rad
                })
            })
    }

    /// Point `i`'s inverse depth from its host and its first sighting at the window's poses.
    fn triangulate(&mut self, i: usize) {
        let poses = self.poses.clone();
        self.triangulate_with(i, &poses);
    }

    /// (A point with a measured depth starts from it instead.)
    fn triangulate_with(&mut self, i: usize, poses: &[PoseState]) {
        let point = &self.points[i];
        if point.measured_depth.is_some() {
            return;
        }
        let Some(sighting) = point.sightings.first() else { return };
        let Some(target) = poses.get(sighting.keyframe) else { return };
        let step = poses[point.host].between(target);
        if let Some(depth) = self.triangulated_depth(&point.bearing, &sighting.pixel, &step) {
            self.points[i].inverse_depth = 1.0 / depth;
        }
    }

    /// Which of the solved `problem`'s points have every sighting within the outlier limit.
    fn inliers(&self, problem: &Problem) -> Vec<bool> {
        let limit = self.config.outlier_sigmas;
        problem
            .points
            .iter()
            .map(|p| p.sightings.iter().all(|s| problem.reprojection(p, s).is_some_and(|r| r.norm() < limit)))
            .collect()
    }

    /// Drops the points with a sighting far off their solved position (a mismatch the kernel
    /// down-weighted), ending their tracks.
    fn drop_outliers(&mut self, keep: &[bool]) {
        let mut keep_iter = keep.iter();
        self.points.retain(|_| *keep_iter.next().unwrap_or(&true));
        let mut keep_iter = keep.iter();
        self.tips.retain(|_| *keep_iter.next().unwrap_or(&true));
    }

    /// The oldest keyframe leaves: its points move to the next keyframe that saw them.
    fn drop_oldest(&mut self) {
        let poses = self.poses.clone();
        let mut points = Vec::with_capacity(self.points.len());
        let mut tips = Vec::with_capacity(self.tips.len());
        for (mut point, tip) in std::mem::take(&mut self.points).into_iter().zip(std::mem::take(&mut self.tips)) {
            if point.host == 0 {
                if point.sightings.is_empty() {
                    continue;
                }
                let first = point.sightings.remove(0);
                let world = poses[0].to_world(&point.in_host());
                let depth = poses[first.keyframe].to_camera(&world).z;
                if depth <= 0.0 {
                    continue;
                }
                point.host = first.keyframe;
                // The depth measured was the old host's.
                point.measured_depth = None;
                point.bearing = self.intrinsics.bearing(&first.pixel);
                point.host_pixel = first.pixel;
                point.inverse_depth = 1.0 / depth;
            }
            if point.sightings.is_empty() && tip.is_none() {
                continue;
            }
            point.host -= 1;
            for s in &mut point.sightings {
                s.keyframe -= 1;
            }
            points.push(point);
            tips.push(tip);
        }
        self.points = points;
        self.tips = tips;
        self.slid = true;
        self.poses.remove(0);
        self.stamps.remove(0);
        self.dt_s.remove(0);
        self.relative.retain(|f| f.from > 0);
        for factor in &mut self.relative {
            factor.from -= 1;
            factor.to -= 1;
        }
    }
}

/// `step` at the same velocity and turn rate over `ratio` times its time.
fn constant_velocity(step: &PoseState, ratio: f64) -> PoseState {
    let turn = Rotation3::from_matrix_unchecked(step.rotation).scaled_axis() * ratio;
    PoseState { rotation: Rotation3::new(turn).into_inner(), translation: step.translation * ratio }
}

/// Levenberg–Marquardt steps a new keyframe's candidate start is taken before the candidates'
/// costs are compared ([`SlidingWindow::tracked_step`]): the window's solve from the one kept
/// refines it. (With five-iteration solves, five here gave the development drives, synthetic
/// seeds 201–203, a mean t_err of 0.80 % against 0.78 % with one, at a quarter of the
/// candidates' time.)
const CANDIDATE_ITERATIONS: usize = 1;

/// Fewer points tracked than this and the keyframe is not added.
const MIN_TRACKS: usize = 20;
/// The first pair needs this many road points for its scale (and a keyframe that sees fewer
/// takes its scale from the window's older ones).
pub const MIN_ROAD_POINTS: usize = 10;
/// The translation standard deviation per axis of a standing camera's step, metres (motion under
/// the flow's error at a few metres' depth): also the least a frame turned from the first
/// keyframe carries ([`SlidingWindow::publish_turn`]).
pub const STANDING_SIGMA_M: f64 = 0.01;

/// The (tip, where it moved) pairs of the tips still tracked: `tips[i]` went to `moved[i]`.
pub fn tracked_pairs<'a>(tips: &'a [Tip], moved: &'a [Tip]) -> impl Iterator<Item = (Vector2<f64>, Vector2<f64>)> + 'a {
    tips.iter().zip(moved).filter_map(|(a, b)| Some((*a.as_ref()?, *b.as_ref()?)))
}

/// The road points the solve kept on the ground (within the kernel's scale): each one's
/// distance from the solved plane, metres, and its depth in its host keyframe.
fn road_fit(problem: &Problem) -> Vec<(f64, f64)> {
    let bound = problem.noise.kernel * problem.noise.road_sigma * problem.ground.height / problem.ground_prior.height;
    problem
        .points
        .iter()
        .filter(|p| p.may_be_road && !p.sightings.is_empty())
        .map(|p| {
            let in_host = p.in_host();
            (problem.ground.up.dot(&in_host) + problem.ground.height, in_host.z)
        })
        .filter(|(off, _)| off.abs() < bound)
        .collect()
}

/// How well the ground plane's tilt is known, radians, from the road's own departure from it
/// (`road`: each kept road point's distance from the plane and depth): a real road's camber,
/// crown and bumps are not independent noise on each point — they stay in view from keyframe
/// to keyframe, so the plane the points fit is tilted by them however many points there are.
/// The tilt is taken as uncertain by the points' robust spread about the plane (1.4826 times
/// their median distance from it) over their median depth. `None` with fewer than
/// [`MIN_ROAD_POINTS`].
pub fn road_tilt_sigma(road: &[(f64, f64)]) -> Option<f64> {
    if road.len() < MIN_ROAD_POINTS {
        return None;
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let spread = 1.4826 * median(road.iter().map(|(off, _)| off.abs()).collect());
    let depth = median(road.iter().map(|(_, z)| *z).collect());
    (depth > 0.0).then(|| spread / depth)
}

/// The rotation block of keyframe `index` (at least 1: the oldest is held) in the solve's
/// covariance of the free poses.
fn rotation_block(covariance: &DMatrix<f64>, index: usize) -> Matrix3<f64> {
    let o = 6 * (index - 1) + 3;
    covariance.fixed_view::<3, 3>(o, o).into_owned()
}

/// The covariance a turn of a step's first keyframe adds to the step (translation, rotation in
/// that keyframe's frame), the turn's covariance `turn` (its negative part dropped): the solve
/// turned the keyframe after it was published, by as much as its rotation's covariance then
/// exceeds its covariance now, and the step published from it carries that turn.
fn turn_covariance(step: &PoseState, turn: &Matrix3<f64>) -> Matrix6<f64> {
    let eigen = ((turn + turn.transpose()) * 0.5).symmetric_eigen();
    let turn = eigen.eigenvectors
        * Matrix3::from_diagonal(&eigen.eigenvalues.map(|v| v.max(0.0)))
        * eigen.eigenvectors.transpose();
    let mut j = nalgebra::Matrix6x3::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&step.translation.cross_matrix());
    j.fixed_view_mut::<3, 3>(3, 0).copy_from(&-Matrix3::identity());
    let out = j * turn * j.transpose();
    (out + out.transpose()) * 0.5
}

/// The covariance of the step between keyframes `a` and `b` (translation, rotation in `a`'s
/// frame) from the solve's covariance of the free poses (the first `first_free` held); where
/// the solve had none, a wide one (the step is then barely known).
fn step_covariance(
    covariance: Option<&DMatrix<f64>>,
    step: &PoseState,
    a: usize,
    b: usize,
    first_free: usize,
) -> Matrix6<f64> {
    let Some(covariance) = covariance else {
        return Matrix6::identity();
    };
    // d t = −v_a + [t]ₓ ω_a + R v_b ; d φ = −ω_a + R ω_b.
    let r = step.rotation;
    let mut j = DMatrix::zeros(6, covariance.nrows());
    let mut place = |index: usize, block: [[Matrix3<f64>; 2]; 2]| {
        if index < first_free {
            return;
        }
        let o = 6 * (index - first_free);
        for (row, blocks) in block.iter().enumerate() {
            for (col, m) in blocks.iter().enumerate() {
                j.view_mut((3 * row, o + 3 * col), (3, 3)).copy_from(m);
            }
        }
    };
    let z = Matrix3::zeros();
    place(a, [[-Matrix3::identity(), step.translation.cross_matrix()], [z, -Matrix3::identity()]]);
    place(b, [[r, z], [z, r]]);
    let c = &j * covariance * j.transpose();
    let mut out = Matrix6::zeros();
    out.copy_from(&c);
    (out + out.transpose()) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rng::SplitMix64;

    const K: Intrinsics = Intrinsics { fx: 320.0, fy: 320.0, cx: 320.0, cy: 96.0 };

    /// A world of road points and walls either side of a road; a camera 1.5 m up drives along
    /// it at 10 m/s, 10 Hz, turning gently. Tracks are exact projections.
    pub(super) struct World {
        pub(super) points: Vec<Vector3<f64>>,
    }

    impl World {
        pub(super) fn new() -> Self {
            let mut rng = SplitMix64::new(3);
            let mut points = Vec::new();
            for _ in 0..6000 {
                let z = rng.unit() * 140.0;
                points.push(Vector3::new(rng.unit() * 10.0 - 5.0, 1.5, z));
                let side = if rng.unit() < 0.5 { -7.0 } else { 7.0 };
                points.push(Vector3::new(side, 1.5 - rng.unit() * 5.0, z));
            }
            World { points }
        }

        /// A curve tightening as it goes: 1 m a keyframe, turning 0.05° more each keyframe.
        pub(super) fn pose(i: usize) -> PoseState {
            (0..i).fold(PoseState::identity(), |pose, k| {
                let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.05f64.to_radians() * k as f64);
                pose.compose(&PoseState { rotation: turn.into_inner(), translation: Vector3::z() })
            })
        }

        pub(super) fn pixel(&self, point: usize, pose: &PoseState) -> Option<Vector2<f64>> {
            let p = K.project(&pose.to_camera(&self.points[point]))?;
            (p.x > 2.0 && p.y > 2.0 && p.x < 637.0 && p.y < 189.0).then_some(p)
        }
    }

    /// Drives `keyframes` keyframes of [`World::pose`] through a window of `config`, `check`
    /// called on each keyframe's step with the true one; returns the window and its odometry, or
    /// the first keyframe's error.
    fn drive(
        config: WindowConfig,
        keyframes: usize,
        mut check: impl FnMut(usize, &WindowStep, &PoseState),
    ) -> Result<(SlidingWindow, PoseState), WindowError> {
        let world = World::new();
        let ground = Ground::new(Vector3::new(0.0, -1.0, 0.0), 1.5, Vector3::z());
        let first = World::pose(0);
        let pixels: Vec<Vector2<f64>> =
            (0..world.points.len()).step_by(25).filter_map(|i| world.pixel(i, &first)).collect();
        let mut window = SlidingWindow::start(config, K, ground, 0, &pixels, &[]);
        let mut odometry = PoseState::identity();
        for k in 1..keyframes {
            let step = drive_to(&mut window, &world, k)?;
            odometry = odometry.compose(&step.previous_from_current);
            check(k, &step, &World::pose(k - 1).between(&World::pose(k)));
        }
        Ok((window, odometry))
    }

    /// Adds the drive's keyframe `k` (tracks exact) to a window holding keyframes up to `k - 1`.
    fn drive_to(window: &mut SlidingWindow, world: &World, k: usize) -> Result<WindowStep, WindowError> {
        // The world point seen at a pixel from a pose (tracks are exact, so it is exact).
        let key = |p: &Vector2<f64>| ((p.x * 1e4).round() as i64, (p.y * 1e4).round() as i64);
        let (previous, pose) = (World::pose(k - 1), World::pose(k));
        let seen: std::collections::HashMap<(i64, i64), usize> =
            (0..world.points.len()).filter_map(|i| world.pixel(i, &previous).map(|p| (key(&p), i))).collect();
        let tracked: Vec<Option<usize>> =
            window.tips().iter().map(|tip| tip.and_then(|t| seen.get(&key(&t)).copied())).collect();
        let moved: Vec<Tip> = tracked.iter().map(|id| id.and_then(|i| world.pixel(i, &pose))).collect();
        let started: Vec<(Vector2<f64>, Vector2<f64>)> = (0..world.points.len())
            .skip(k)
            .step_by(25)
            .filter(|i| !tracked.contains(&Some(*i)))
            .filter_map(|i| Some((world.pixel(i, &previous)?, world.pixel(i, &pose)?)))
            .take(40)
            .collect();
        window.add_keyframe(k as i64 * 100_000_000, 0.1, &moved, &started, &[], &[])
    }

    #[test]
    fn a_road_that_departs_from_its_plane_leaves_the_plane_tilt_as_uncertain() {
        // A flat road: the plane's tilt is as certain as its points.
        let flat: Vec<(f64, f64)> = (0..40).map(|i| (0.0, 5.0 + i as f64 * 0.5)).collect();
        assert_eq!(road_tilt_sigma(&flat), Some(0.0));
        // Bumps of ±5 cm seen at a median depth near 15 m: about 0.2 deg, however many points.
        let bumpy: Vec<(f64, f64)> =
            (0..400).map(|i| (if i % 2 == 0 { 0.05 } else { -0.05 }, 5.0 + (i % 40) as f64 * 0.5)).collect();
        let tilt = road_tilt_sigma(&bumpy).unwrap();
        assert!((tilt - 1.4826 * 0.05 / 15.0).abs() < 1e-3, "{tilt}");
        // Too few road points to say.
        assert_eq!(road_tilt_sigma(&bumpy[..MIN_ROAD_POINTS - 1]), None);
    }

    #[test]
    fn a_camera_pulling_away_too_slowly_to_start_is_published_turned_with_its_distance_as_uncertainty() {
        let world = World::new();
        let ground = Ground::new(Vector3::new(0.0, -1.0, 0.0), 1.5, Vector3::z());
        let first = PoseState::identity();
        let ids: Vec<usize> =
            (0..world.points.len()).step_by(5).filter(|i| world.pixel(*i, &first).is_some()).collect();
        let pixels: Vec<Vector2<f64>> = ids.iter().filter_map(|i| world.pixel(*i, &first)).collect();
        let mut window = SlidingWindow::start(WindowConfig::new(), K, ground, 0, &pixels, &[]);
        let mut odometry = PoseState::identity();
        let mut variance = 0.0;
        for j in 1..=3 {
            // 2 cm and a 0.5 deg turn a frame.
            let turn = Rotation3::from_axis_angle(&Vector3::y_axis(), (0.5 * j as f64).to_radians());
            let pose = PoseState { rotation: turn.into_inner(), translation: Vector3::z() * 0.02 * j as f64 };
            let moved: Vec<Tip> = ids.iter().map(|i| world.pixel(*i, &pose)).collect();
            let frame = window.publish_turn(j as i64 * 100_000_000, &moved, &[]).expect("turned");
            odometry = odometry.compose(&frame.previous_from_current);
            variance += frame.covariance[(2, 2)];
            let error = Rotation3::from_matrix_unchecked(odometry.rotation.transpose() * pose.rotation).angle();
            assert!(error < 0.02f64.to_radians(), "frame {j}: turned {error} rad off");
            assert!(odometry.translation.norm() < 1e-12, "not moved: {odometry:?}");
            // The frames' variances add up to the distance the parallax left, 2 cm a frame.
            let moved_m = 0.02 * j as f64;
            assert!(variance.sqrt() > 0.5 * moved_m && variance.sqrt() < 2.0 * moved_m, "frame {j}: {variance}");
        }
        assert_eq!(window.len(), 1, "the keyframe is kept for the next frame");
        assert_eq!(window.predicted_frame(0.1), None, "no step to predict from");
    }

    #[test]
    fn dropped_keyframes_leave_their_share_of_the_forward_direction_in_its_prior() {
        let config = WindowConfig::new();
        let mounted = Ground::new(Vector3::new(0.0, -1.0, 0.0), 1.5, Vector3::z());
        let mut window = SlidingWindow::start(config, K, mounted, 0, &[], &[]);
        window.poses = vec![PoseState::identity(); 9];
        let yaw = 3f64.to_radians();
        window.ground = Ground::new(mounted.up, mounted.height, Rotation3::new(mounted.up * yaw) * mounted.forward);
        // The window measured the forward direction 16 times as well as the prior says (σ 0.5°
        // against 2°): 15 priors' worth over 8 steps, of which the one dropped takes its eighth.
        let sigma = config.noise.forward_sigma_rad;
        let mut covariance = DMatrix::identity(4, 4);
        covariance[(3, 3)] = (sigma / 4.0).powi(2);
        window.keep_forward_information(Some(&covariance), 0);
        assert_eq!(window.ground_prior, mounted, "nothing dropped, nothing kept");
        window.keep_forward_information(Some(&covariance), 1);
        let information = 1.0 + 15.0 / 8.0;
        assert!((window.ground_prior.yaw_from(&mounted.forward) - yaw * (15.0 / 8.0) / information).abs() < 1e-9);
        assert!((window.config.noise.forward_sigma_rad - sigma / information.sqrt()).abs() < 1e-12);
        assert_eq!((window.ground_prior.up, window.ground_prior.height), (mounted.up, mounted.height));
    }

    #[test]
    fn a_drive_through_the_window_keeps_its_length_and_heading() {
        let mut path = PoseState::identity();
        let (window, odometry) = drive(WindowConfig::new(), 30, |k, step, truth| {
            assert!(step.road_inliers > 10, "keyframe {k}: {step:?}");
            path = path.compose(&step.previous_from_current);
            // The first pair's scale comes from its road points alone (a few walls' feet among
            // them): until the window slides, what it publishes is its newest pose as solved
            // (the earlier steps' corrections in it), within centimetres of the truth; once it
            // slides every step is within millimetres.
            let (error, limit) = if k < 8 {
                ((path.translation - World::pose(k).translation).norm(), 0.04)
            } else {
                ((step.previous_from_current.translation - truth.translation).norm(), 0.003)
            };
            assert!(error < limit, "keyframe {k}: {error} m off");
            // The reported covariance is positive and covers the (tiny) error.
            let sigma = (step.covariance[(0, 0)] + step.covariance[(1, 1)] + step.covariance[(2, 2)]).sqrt();
            assert!(sigma > 0.0 && sigma < 0.5, "{sigma}");
        })
        .unwrap();
        assert!(window.scale_observed());
        assert!(window.len() <= WindowConfig::new().keyframes);
        let truth = World::pose(29);
        let error = (odometry.translation - truth.translation).norm();
        assert!(error < 0.1, "{:?} against {:?}", odometry.translation, truth.translation);
    }

    #[test]
    fn until_it_slides_the_published_path_is_the_window_as_solved() {
        // Six keyframes in a window of eight: the published steps compose to the newest pose as
        // the last solve placed it, the earlier steps' corrections included.
        let (window, odometry) = drive(WindowConfig::new(), 6, |_, _, _| ()).unwrap();
        assert!(window.initialising());
        let newest = window.poses.last().unwrap();
        assert!((odometry.translation - newest.translation).norm() < 1e-9, "{odometry:?} against {newest:?}");
        assert!((odometry.rotation - newest.rotation).norm() < 1e-9);
        // Once a keyframe has left, it is slid.
        let (mut window, _) = drive(WindowConfig::new(), 12, |_, _, _| ()).unwrap();
        assert!(!window.initialising());
        // A keyframe then goes out turned as the solve turns it: published 1 deg pitched (as if
        // the solve had corrected its pitch since), the next step takes the path back to the
        // solve's orientation, moving it by the solve's displacement alone.
        let pitch = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 1f64.to_radians()).into_inner();
        let stale = PoseState { rotation: pitch * window.published.rotation, ..window.published };
        (window.published, window.published_keyframe) = (stale, stale);
        let step = drive_to(&mut window, &World::new(), 12).unwrap();
        let published = stale.compose(&step.previous_from_current);
        let [.., previous, newest] = window.poses.as_slice() else { unreachable!() };
        assert!((published.rotation - newest.rotation).norm() < 1e-9, "{published:?} against {newest:?}");
        let moved = newest.translation - previous.translation;
        assert!((published.translation - stale.translation - moved).norm() < 1e-9);
        assert!(step.covariance.symmetric_eigenvalues().iter().all(|v| *v > -1e-12));
    }

    /// Where the window's tips (tracked up to the `newest` keyframe's pose) are seen from `frame`.
    fn tips_moved_to(window: &SlidingWindow, newest: &PoseState, frame: &PoseState) -> Vec<Tip> {
        let world = World::new();
        let key = |p: &Vector2<f64>| ((p.x * 1e4).round() as i64, (p.y * 1e4).round() as i64);
        let seen: std::collections::HashMap<(i64, i64), usize> =
            (0..world.points.len()).filter_map(|i| world.pixel(i, newest).map(|p| (key(&p), i))).collect();
        window.tips().iter().map(|t| t.and_then(|t| seen.get(&key(&t))).and_then(|i| world.pixel(*i, frame))).collect()
    }

    #[test]
    fn a_frame_between_keyframes_is_located_against_the_window_and_published_from_the_last() {
        let (mut window, odometry) = drive(WindowConfig::new(), 6, |_, _, _| ()).unwrap();
        // A frame 0.4 m on from the newest keyframe, 40 ms later.
        let newest = World::pose(5);
        let frame = newest.compose(&PoseState { rotation: Matrix3::identity(), translation: Vector3::z() * 0.4 });
        let moved = tips_moved_to(&window, &newest, &frame);
        let prediction = window.predicted_frame(0.04).unwrap();
        let located = window.locate_frame(0.04, &moved, &prediction).unwrap();
        let truth = newest.between(&frame);
        assert!((located.translation - truth.translation).norm() < 0.01, "{located:?} against {truth:?}");
        // Published from the last frame (the newest keyframe), with a share of the keyframe
        // step's covariance by time: 40 ms of a 100 ms step.
        let stamp = window.newest_stamp() + 40_000_000;
        let step = window.publish_frame(stamp, 0.04, &located);
        assert_eq!(window.last_stamp(), stamp);
        let published = odometry.compose(&step.previous_from_current);
        assert!((published.translation - frame.translation).norm() < 0.05, "{published:?}");
        let trace = |c: &Matrix6<f64>| (0..6).map(|i| c[(i, i)]).sum::<f64>();
        assert!((trace(&step.covariance) / trace(&window.keyframe_step.0) - 0.4).abs() < 1e-9);
    }

    #[test]
    fn the_essential_direction_takes_its_length_from_the_road_and_the_measured_depths() {
        // Where the camera started off after standing, no last speed gives the step its
        // length: the points triangulated along the essential matrix's direction do, the road's
        // by the camera height and, with no road, those with a measured depth by it.
        let (window, _) = drive(WindowConfig::new(), 6, |_, _, _| ()).unwrap();
        let newest = World::pose(5);
        let frame = newest.compose(&PoseState { rotation: Matrix3::identity(), translation: Vector3::z() * 2.5 });
        let moved = tips_moved_to(&window, &newest, &frame);
        let tracks: Vec<(&Point, Vector2<f64>, Vector2<f64>)> = window
            .points
            .iter()
            .zip(window.tips().iter().zip(&moved))
            .filter_map(|(point, (tip, to))| Some((point, (*tip)?, (*to)?)))
            .collect();
        let matches: Vec<_> = tracks.iter().map(|(_, from, to)| (*from, *to)).collect();
        let unit = window.essential_step(&matches).unwrap();
        let n = window.len() - 1;
        let length = window.measured_length(&unit, n, tracks.iter().copied()).unwrap();
        assert!((length - 2.5).abs() < 0.05, "{length}");
        // No road, and the points' depths as measured: the same length.
        let mut no_road = window.clone();
        no_road.config.road = false;
        let measured: Vec<Point> = tracks
            .iter()
            .map(|(p, _, _)| {
                let depth = window.poses[n].to_camera(&window.poses[p.host].to_world(&p.in_host())).z;
                Point { measured_depth: Some(depth), ..(*p).clone() }
            })
            .collect();
        let with_depths = measured.iter().zip(&tracks).map(|(p, (_, from, to))| (p, *from, *to));
        let length = no_road.measured_length(&unit, n, with_depths).unwrap();
        assert!((length - 2.5).abs() < 0.05, "{length}");
        // Nothing measures it: no length.
        assert!(no_road.measured_length(&unit, n, tracks.iter().copied()).is_none());
    }

    #[test]
    fn a_window_turning_on_the_spot_holds_the_ground() {
        // Driving 1 m a keyframe, the road's parallax is hundreds of pixels: the ground is solved.
        let (window, _) = drive(WindowConfig::new(), 6, |_, _, _| ()).unwrap();
        assert!(window.baseline_observes_ground());
        assert!(window.problem().solve_ground);
        // The same keyframes a millimetre apart (a camera turning on the spot, its steps its
        // tracks' noise): the road's parallax is below the pixel noise, and the ground is held.
        let mut spinning = window.clone();
        for (k, pose) in spinning.poses.iter_mut().enumerate() {
            pose.translation = Vector3::x() * 0.001 * k as f64 / 5.0;
        }
        assert!(!spinning.baseline_observes_ground());
        assert!(!spinning.problem().solve_ground);
    }

    #[test]
    fn a_window_that_sees_no_scale_keeps_the_one_it_assumed() {
        // No road factors and no depths: the first step is taken at 5 m/s over 0.1 s, half the
        // true 1 m, and every later step keeps that half however far the window slides.
        let config = WindowConfig { road: false, assumed_speed_m_s: Some(5.0), ..WindowConfig::new() };
        let (window, odometry) = drive(config, 30, |k, step, truth| {
            let error = (step.previous_from_current.translation - truth.translation * 0.5).norm();
            assert!(error < 0.01, "keyframe {k}: {error} m off half the true step");
        })
        .unwrap();
        assert!(!window.scale_observed());
        let truth = World::pose(29).translation * 0.5;
        assert!((odometry.translation - truth).norm() < 0.1, "{:?} against {truth:?}", odometry.translation);
        let refused = WindowConfig { road: false, assumed_speed_m_s: None, ..WindowConfig::new() };
        let first = drive(refused, 2, |_, _, _| ()).map(|_| ());
        assert!(matches!(first, Err(WindowError::NoScale)), "{first:?}");
    }
}
