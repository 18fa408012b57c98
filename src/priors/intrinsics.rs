//! Focal length of an uncalibrated car camera, estimated from the road while the car turns.
//!
//! Two-view geometry cannot give the focal length of a car camera: with the translation along
//! the optical axis, the rotational flow of a wrong focal length differs from the true one by a
//! field radial from the image centre, which free per-point depths absorb (the known degeneracy
//! of self-calibration for car motion). The road removes that freedom. Its points lie on one
//! plane, so their motion is a homography, and for a camera moving parallel to the road a yaw ω
//! shifts the road image by about ω·f and bends it by about ω·x²/f: only the true f explains
//! both (f² is their ratio), whatever the speed.
//!
//! [`FocalSearch`] collects road correspondences of frame pairs (below the image centre, the
//! outliers of a robust homography removed) and fits each pair's planar motion — road normal
//! (pitch and roll of the mount), rotation (3), motion parallel to the road (2) — by robust
//! Gauss–Newton at the default focal length. The mount's horizon is the median over the straight
//! pairs (in a turn, a free fit trades yaw for roll). Then, for each candidate focal length on a
//! log grid, the turning pairs' motions are refitted with the road normal that horizon gives, and
//! their costs added. The estimate is the minimum of the summed cost, its uncertainty the
//! block-jackknife spread over the turning pairs, calibrated on development drives. Straight
//! driving (or driving that never goes straight) leaves it unreliable
//! ([`FocalEstimate::is_reliable`]), and callers keep the default field of view until later turns
//! make it reliable ([`FocalCalibration::refine`]).
//! `benches/intrinsics.sh` measures it on synthetic cameras of random FoV.

use std::sync::Mutex;

use rayon::prelude::*;

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

use crate::core::frame::GrayImage;
use crate::geometry::rng::SplitMix64;
use crate::priors::flow::{consistent_matches, flow_both_ways, flow_pyramid, resize_to_width, FlowParams};
use crate::priors::pyramid::ImageF32;

/// Candidate horizontal fields of view span this range, degrees.
pub const FOV_RANGE_DEG: (f64, f64) = (30.0, 150.0);
/// Candidates on the log-focal grid.
const GRID: usize = 41;
/// An estimate is reliable when its relative 1σ is at most this: a block-jackknife spread of
/// 3 % ([`JACKKNIFE_CALIBRATION`]).
pub const MAX_RELATIVE_SIGMA: f64 = 0.03 * JACKKNIFE_CALIBRATION;
/// The block jackknife's spread over the turning pairs, times this, is the estimate's 1σ. The
/// pairs of one turn share its road, so their spread misses what they err by together: on the
/// development drives (synthetic cameras of 40–120° on KITTI routes, seeds 601–633, 5–20 Hz)
/// the accepted estimates' error was a median 1.97 spreads (21 estimates), 2.9 times the
/// median of a calibrated normal's |z| (0.674).
pub const JACKKNIFE_CALIBRATION: f64 = 3.0;
/// Fewest road correspondences (homography inliers) for a pair to count.
const MIN_ROAD_MATCHES: usize = 60;
/// Huber threshold of the reprojection residuals, pixels of the flow resolution.
const HUBER_PX: f64 = 1.0;
/// Width the frames are downscaled to before flow, pixels.
const FLOW_WIDTH: u32 = 640;
/// The flow settings of the search.
const SEARCH_FLOW: FlowParams = FlowParams::MEDIUM;

/// The focal length found by a [`FocalSearch`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FocalEstimate {
    /// Focal length, pixels of the frames given to [`FocalSearch::new`].
    pub fx: f64,
    /// The horizontal field of view it makes, degrees.
    pub hfov_deg: f64,
    /// One standard deviation of `fx`, relative (block jackknife over the pairs, calibrated:
    /// [`JACKKNIFE_CALIBRATION`]); infinite when the minimum lies on the edge of the searched
    /// range, too few pairs turned, or too few drove straight to place the horizon.
    pub relative_sigma: f64,
    /// Frame pairs that entered the estimate (those that turned enough to inform it).
    pub pairs: usize,
}

impl FocalEstimate {
    /// Whether the estimate is good enough to use instead of a default field of view.
    pub fn is_reliable(&self) -> bool {
        self.relative_sigma <= MAX_RELATIVE_SIGMA && self.pairs >= MIN_PAIRS
    }

    /// Confidence in 0..1 for diagnostics: 1 at zero uncertainty, 0.5 at the reliability limit.
    pub fn confidence(&self) -> f64 {
        if self.relative_sigma.is_finite() {
            1.0 / (1.0 + self.relative_sigma / MAX_RELATIVE_SIGMA)
        } else {
            0.0
        }
    }
}

/// Accumulates frame pairs and estimates the focal length from them (see the module docs).
#[derive(Debug)]
pub struct FocalSearch {
    width: u32,
    height: u32,
    /// Candidate focal lengths, pixels, increasing.
    candidates: Vec<f64>,
    /// The pairs with enough road.
    pairs: Vec<RoadPair>,
    /// Down direction of the road in the optical frame as mounted (the fits start there).
    initial_down: Vector3<f64>,
}

/// One frame pair's road: its correspondences and the free fit at the nominal focal length.
#[derive(Debug)]
struct RoadPair {
    /// `(p_previous, p_current)`, pixels from the image centre.
    road: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// The road's horizon in pixels: `v = slope · u + offset` (free fit).
    horizon: (f64, f64),
    /// Yaw between the frames about the road normal, radians (free fit, nominal focal length).
    yaw: f64,
    /// The free fit's motion (rotation vector, forward and lateral motion), to start from.
    motion: Motion,
    /// Its cost curve over the candidates ([`FocalSearch::cost_curve`]) and the horizon it was
    /// fitted with: an estimate refits only the pairs whose horizon has changed since.
    curve: Mutex<Option<FittedCurve>>,
}

/// A pair's cost at each candidate focal length, and the horizon `(slope, offset)` it was fitted
/// with.
type FittedCurve = ((f64, f64), Vec<f64>);

/// Yaw a pair needs to inform the focal length, radians.
const MIN_YAW: f64 = 0.003;
/// Straight pairs needed to know the mount's horizon (without them the estimate is unreliable).
const MIN_STRAIGHT_PAIRS: usize = 5;
/// Consecutive turning pairs per block of the jackknife.
const JACKKNIFE_BLOCK: usize = 4;
/// Correspondences kept per pair.
const MAX_ROAD_MATCHES: usize = 400;

impl FocalSearch {
    /// A search for frames of `width` × `height` pixels from a camera whose road-down direction
    /// in the optical frame is about `down_in_camera` (`(0, 1, 0)` for a level mount).
    pub fn new(width: u32, height: u32, down_in_camera: Vector3<f64>) -> Self {
        let focal = |fov_deg: f64| width as f64 / 2.0 / (fov_deg.to_radians() / 2.0).tan();
        let (f_lo, f_hi) = (focal(FOV_RANGE_DEG.1), focal(FOV_RANGE_DEG.0));
        let candidates =
            (0..GRID).map(|i| f_lo * (f_hi / f_lo).powf(i as f64 / (GRID - 1) as f64)).collect::<Vec<f64>>();
        let initial_down = down_in_camera.try_normalize(1e-9).unwrap_or_else(Vector3::y);
        FocalSearch { width, height, candidates, pairs: Vec::new(), initial_down }
    }

    /// Pairs added so far that had enough road.
    pub fn pairs(&self) -> usize {
        self.pairs.len()
    }

    /// Pairs added so far that turned enough to inform the focal length.
    pub fn turning_pairs(&self) -> usize {
        self.pairs.iter().filter(|p| p.yaw.abs() >= MIN_YAW).count()
    }

    /// The residual scale, pixels of the frames: one pixel of the flow, which runs on frames
    /// downscaled to [`FLOW_WIDTH`].
    fn huber(&self) -> f64 {
        HUBER_PX * (self.width as f64 / FLOW_WIDTH as f64).max(1.0)
    }

    /// The focal length the free fits assume: that of the default field of view.
    fn nominal_focal(&self) -> f64 {
        self.width as f64 / 2.0 / (crate::estimators::windowed::DEFAULT_HFOV_DEG.to_radians() / 2.0).tan()
    }

    /// The flow pyramid of a frame as the search uses it; `None` when the frame is not of the
    /// search's size.
    pub fn pyramid(&self, image: &GrayImage) -> Option<Vec<ImageF32>> {
        ((image.width, image.height) == (self.width, self.height))
            .then(|| flow_pyramid(resize_to_width(image, FLOW_WIDTH), &SEARCH_FLOW))
    }

    /// Adds the consecutive frames of pyramids `p0`, `p1` ([`FocalSearch::pyramid`]): computes
    /// their flow and adds the road correspondences. Returns whether the pair had enough road.
    pub fn add_pyramids(&mut self, p0: &[ImageF32], p1: &[ImageF32]) -> bool {
        let (Ok(fwd), Ok(bwd)) = flow_both_ways(p0, p1, &SEARCH_FLOW) else {
            return false;
        };
        let (fwd, bwd) = (fwd.into_full(), bwd.into_full());
        let s = self.width as f64 / p0[0].width as f64;
        let to_frame = |p: Vector2<f64>| (p.add_scalar(0.5) * s).add_scalar(-0.5);
        let matches: Vec<(Vector2<f64>, Vector2<f64>)> =
            consistent_matches(&fwd, &bwd, 6, 0.75).into_iter().map(|(a, b)| (to_frame(a), to_frame(b))).collect();
        self.add_matches(&matches)
    }

    /// Adds one pair's correspondences `(p_previous, p_current)`, pixels of the search's frames.
    /// Only those below the image centre that a common homography explains are used. Returns
    /// whether the pair had enough road.
    pub fn add_matches(&mut self, matches: &[(Vector2<f64>, Vector2<f64>)]) -> bool {
        let (w, h) = (self.width as f64, self.height as f64);
        let centre = Vector2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let centred: Vec<(Vector2<f64>, Vector2<f64>)> =
            matches.iter().map(|(a, b)| (a - centre, b - centre)).collect();
        let Some(fit) = fit_road_pair(&centred, (w, h), self.nominal_focal(), &self.initial_down, self.huber(), 0.5)
        else {
            return false;
        };
        let (down, f) = (fit.down, self.nominal_focal());
        // The horizon, where the road plane meets infinity: downᵀ (u/f, v/f, 1) = 0.
        let horizon = (-down.x / down.y, -down.z * f / down.y);
        self.pairs.push(RoadPair {
            road: fit.road,
            horizon,
            yaw: fit.yaw,
            motion: fit.motion,
            curve: Mutex::new(None),
        });
        true
    }

    /// The estimate from the pairs so far; `None` before any pair.
    pub fn estimate(&self) -> Option<FocalEstimate> {
        if self.pairs.is_empty() {
            return None;
        }
        // The mount is common to all pairs: its horizon is the median of the free fits of the
        // straight pairs, where yaw cannot bias it (in a turn the free fit trades yaw for roll).
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let straight: Vec<&RoadPair> = self.pairs.iter().filter(|p| p.yaw.abs() < MIN_YAW).collect();
        let level_known = straight.len() >= MIN_STRAIGHT_PAIRS;
        let level: Vec<&RoadPair> = if level_known { straight } else { self.pairs.iter().collect() };
        let slope = median(level.iter().map(|p| p.horizon.0).collect());
        let offset = median(level.iter().map(|p| p.horizon.1).collect());
        let turning: Vec<&RoadPair> = self.pairs.iter().filter(|p| p.yaw.abs() >= MIN_YAW).collect();
        let n = turning.len();
        let costs: Vec<Vec<f64>> = turning.par_iter().map(|p| self.cached_cost_curve(p, slope, offset)).collect();
        let total: Vec<f64> = (0..GRID).map(|i| costs.iter().map(|c| c[i]).sum()).collect();
        let (log_f, interior) = if n == 0 { (self.nominal_focal().ln(), false) } else { self.minimum(&total) };
        // Block jackknife: the minimum with each block of consecutive pairs left out (pairs
        // next to each other share flow errors and scene, so single pairs are not independent).
        let blocks: Vec<Vec<f64>> = costs
            .chunks(JACKKNIFE_BLOCK)
            .map(|block| (0..GRID).map(|i| block.iter().map(|c| c[i]).sum()).collect())
            .collect();
        let m = blocks.len();
        let relative_sigma = if !interior || m < 3 || !level_known {
            f64::INFINITY
        } else {
            let mut leave_out = Vec::with_capacity(m);
            for b in &blocks {
                let rest: Vec<f64> = total.iter().zip(b).map(|(t, bi)| t - bi).collect();
                match self.minimum(&rest) {
                    (l, true) => leave_out.push(l),
                    _ => break,
                }
            }
            if leave_out.len() < m {
                f64::INFINITY
            } else {
                let mean = leave_out.iter().sum::<f64>() / m as f64;
                let spread =
                    ((m - 1) as f64 / m as f64 * leave_out.iter().map(|l| (l - mean).powi(2)).sum::<f64>()).sqrt();
                JACKKNIFE_CALIBRATION * spread
            }
        };
        let fx = log_f.exp();
        let hfov_deg = 2.0 * (self.width as f64 / 2.0 / fx).atan().to_degrees();
        Some(FocalEstimate { fx, hfov_deg, relative_sigma, pairs: n })
    }

    /// [`Self::cost_curve`], fitted again only when the horizon differs from the one the pair's
    /// stored curve was fitted with.
    fn cached_cost_curve(&self, pair: &RoadPair, slope: f64, offset: f64) -> Vec<f64> {
        let mut cached = pair.curve.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match &*cached {
            Some((horizon, curve)) if *horizon == (slope, offset) => curve.clone(),
            _ => {
                let curve = self.cost_curve(pair, slope, offset);
                *cached = Some(((slope, offset), curve.clone()));
                curve
            }
        }
    }

    /// A turning pair's fitted cost at every candidate focal length, with the road normal given
    /// by the common horizon `v = slope · u + offset`.
    fn cost_curve(&self, pair: &RoadPair, slope: f64, offset: f64) -> Vec<f64> {
        let down_at = |f: f64| Vector3::new(-slope, 1.0, -offset / f).normalize();
        let mid = (0..GRID).min_by(|a, b| {
            (self.candidates[*a] / self.nominal_focal())
                .ln()
                .abs()
                .total_cmp(&(self.candidates[*b] / self.nominal_focal()).ln().abs())
        });
        let mid = mid.unwrap_or(GRID / 2);
        let mut costs = vec![f64::INFINITY; GRID];
        let huber = self.huber();
        let (start, c) =
            fit_motion(&pair.road, self.candidates[mid], &down_at(self.candidates[mid]), &pair.motion, 60, huber);
        costs[mid] = c;
        // Walk outwards from the nominal focal length, each fit starting from its neighbour's.
        for range in [(mid + 1..GRID).collect::<Vec<_>>(), (0..mid).rev().collect()] {
            let mut motion = start;
            for i in range {
                let f = self.candidates[i];
                let (m, c) = fit_motion(&pair.road, f, &down_at(f), &motion, 40, huber);
                costs[i] = c;
                motion = m;
            }
        }
        costs
    }

    /// The log focal length at the minimum of `cost` (parabola through the best candidate and
    /// its neighbours), and whether the minimum is inside the range.
    fn minimum(&self, cost: &[f64]) -> (f64, bool) {
        let best = (0..GRID).min_by(|a, b| cost[*a].total_cmp(&cost[*b])).unwrap_or(0);
        let log = |i: usize| self.candidates[i].ln();
        if best == 0 || best == GRID - 1 || !cost[best].is_finite() {
            return (log(best), false);
        }
        let (c0, c1, c2) = (cost[best - 1], cost[best], cost[best + 1]);
        let denom = c0 - 2.0 * c1 + c2;
        let offset = if denom > 1e-12 { (0.5 * (c0 - c2) / denom).clamp(-0.5, 0.5) } else { 0.0 };
        (log(best) + offset * (log(best + 1) - log(best)), true)
    }
}

/// Self-calibration over the first frames of a stream: feeds consecutive frames to a
/// [`FocalSearch`] until its estimate is reliable (with at least `MIN_PAIRS` pairs) or
/// `max_frames` frames have passed. Where they did not turn enough, the later frames that turn
/// go on informing it ([`Self::refine`]) until it is.
#[derive(Debug)]
pub struct FocalCalibration {
    search: FocalSearch,
    /// The previous frame's flow pyramid.
    previous: Option<Vec<ImageF32>>,
    frames: usize,
    max_frames: usize,
    done: bool,
    /// [`Self::refine`]: the frame offered before, the turning pairs it added so far, and the
    /// reliable estimate it reached.
    previous_image: Option<GrayImage>,
    refining_pairs: usize,
    refined: Option<FocalEstimate>,
}

/// How long the steps measured at the default field of view `default_hfov_deg` came out on
/// frames `width` pixels wide, against their true length, where `estimate` is right: a road's
/// scale, read through the focal length, goes with it (`benches/observability.sh`: the KITTI
/// clip's path 1.020 of the truth at the 80° default's focal length, 3.3 % long, and 0.982 at its
/// own).
pub fn length_ratio_at(default_hfov_deg: f64, width: u32, estimate: &FocalEstimate) -> f64 {
    width as f64 / 2.0 / (default_hfov_deg.to_radians() / 2.0).tan() / estimate.fx
}

/// Turning frame pairs [`FocalCalibration::refine`] adds at most (a bound on the memory and the
/// estimate's work where the road never tells the focal length).
pub const MAX_REFINING_PAIRS: usize = 500;

/// Frames a stream's self-calibration uses at most.
pub const DEFAULT_CALIBRATION_FRAMES: usize = 150;

/// Turning pairs a calibration wants before it may stop early.
pub const MIN_PAIRS: usize = 10;

impl FocalCalibration {
    /// A calibration of frames of `width` × `height` pixels (see [`FocalSearch::new`]).
    pub fn new(width: u32, height: u32, down_in_camera: Vector3<f64>, max_frames: usize) -> Self {
        FocalCalibration {
            search: FocalSearch::new(width, height, down_in_camera),
            previous: None,
            frames: 0,
            max_frames,
            done: false,
            previous_image: None,
            refining_pairs: 0,
            refined: None,
        }
    }

    /// Feeds the next frame; returns true once the calibration is finished.
    pub fn push(&mut self, image: &GrayImage) -> bool {
        if self.done {
            return true;
        }
        self.frames += 1;
        // Each frame's pyramid is built once: as the current frame, then kept as the previous.
        let current = self.search.pyramid(image);
        if let (Some(previous), Some(current)) = (self.previous.take(), &current) {
            self.done = self.add_pair(&previous, current).1.is_some();
        }
        self.previous = current;
        self.done |= self.frames >= self.max_frames;
        self.done
    }

    /// After [`Self::push`] finished without a reliable estimate, the later frames: `image` is
    /// the next one and `yaw_rad` the odometry's yaw from the frame offered before it, about the
    /// road's normal. A pair that turns as much as the search needs ([`MIN_YAW`], read at the
    /// default focal length like the search's own fits) is added, both frames' pyramids built
    /// then; a straight pair costs only keeping `image`. Returns the estimate once it is
    /// reliable (and from then on, adding nothing); `None` until then, and for good after
    /// [`MAX_REFINING_PAIRS`] turning pairs.
    pub fn refine(&mut self, image: GrayImage, yaw_rad: f64) -> Option<FocalEstimate> {
        if self.refined.is_some() || self.refining_pairs >= MAX_REFINING_PAIRS {
            return self.refined;
        }
        self.previous = None;
        let previous = self.previous_image.replace(image);
        if yaw_rad.abs() < MIN_YAW {
            return None;
        }
        let (Some(previous), Some(current)) = (previous, self.previous_image.as_ref()) else { return None };
        let (Some(p0), Some(p1)) = (self.search.pyramid(&previous), self.search.pyramid(current)) else {
            return None;
        };
        let (turned, reliable) = self.add_pair(&p0, &p1);
        self.refining_pairs += usize::from(turned);
        self.refined = reliable;
        if self.refined.is_some() {
            self.previous_image = None;
        }
        self.refined
    }

    /// Adds the pair of pyramids `p0`, `p1` to the search. Returns whether it was one more
    /// turning pair, and the estimate where it then is reliable (looked at from [`MIN_PAIRS`]
    /// turning pairs on, every fifth).
    fn add_pair(&mut self, p0: &[ImageF32], p1: &[ImageF32]) -> (bool, Option<FocalEstimate>) {
        let turning = self.search.turning_pairs();
        if !self.search.add_pyramids(p0, p1) || self.search.turning_pairs() == turning {
            return (false, None);
        }
        let turning = turning + 1;
        let looked_at = turning >= MIN_PAIRS && turning.is_multiple_of(5);
        (true, looked_at.then(|| self.search.estimate()).flatten().filter(|e| e.is_reliable()))
    }

    /// Frames fed so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The estimate so far (reliable or not).
    pub fn estimate(&self) -> Option<FocalEstimate> {
        self.search.estimate()
    }
}

/// One frame pair's road, fitted with planar motion at a known focal length.
#[derive(Debug, Clone)]
pub(crate) struct RoadFit {
    /// The correspondences the fit used (homography inliers, at most [`MAX_ROAD_MATCHES`]).
    road: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// Down direction of the road in the first camera's optical frame.
    pub down: Vector3<f64>,
    /// Yaw between the frames about the road normal, radians.
    pub yaw: f64,
    motion: Motion,
}

/// Fits planar motion to a pair's road correspondences `(p_previous, p_current)`, pixels from the
/// principal point of a camera of focal length `f` whose images are `size` = (width, height):
/// keeps those at least 0.12 of the height below the principal point and within 0.45 of the
/// width of it that a common homography explains within `huber` pixels, then fits road normal, rotation and motion parallel
/// to the road starting from `initial_down`. `None` when there are too few correspondences, fewer
/// than half move by `min_motion` pixels, or the fit fails or finds no road ahead.
pub(crate) fn fit_road_pair(
    matches: &[(Vector2<f64>, Vector2<f64>)],
    size: (f64, f64),
    f: f64,
    initial_down: &Vector3<f64>,
    huber: f64,
    min_motion: f64,
) -> Option<RoadFit> {
    let (w, h) = size;
    let road: Vec<(Vector2<f64>, Vector2<f64>)> =
        matches.iter().filter(|(a, _)| a.y > 0.12 * h && a.x.abs() < 0.45 * w).copied().collect();
    if road.len() < MIN_ROAD_MATCHES {
        return None;
    }
    let moving = road.iter().filter(|(a, b)| (b - a).norm() > min_motion).count();
    if moving < road.len() / 2 {
        return None;
    }
    let mut road = homography_inliers(&road, huber);
    if road.len() < MIN_ROAD_MATCHES {
        return None;
    }
    if road.len() > MAX_ROAD_MATCHES {
        let step = road.len() as f64 / MAX_ROAD_MATCHES as f64;
        road = (0..MAX_ROAD_MATCHES).map(|i| road[(i as f64 * step) as usize]).collect();
    }
    let (down, motion, cost) = fit_free(&road, f, initial_down, huber);
    // A road ahead is mostly below the optical axis.
    if !cost.is_finite() || down.y.abs() < 0.5 {
        return None;
    }
    let yaw = motion.rotation.dot(&down);
    Some(RoadFit { road, down, yaw, motion })
}

/// A camera's motion between two frames over the road: rotation vector (`camera2_from_camera1`)
/// and the second camera centre in the first frame, parallel to the road, in camera heights.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion {
    rotation: Vector3<f64>,
    forward: f64,
    lateral: f64,
}

impl Motion {
    fn to_params(self) -> SVector<f64, 5> {
        SVector::<f64, 5>::new(self.rotation.x, self.rotation.y, self.rotation.z, self.forward, self.lateral)
    }

    fn from_params(p: &[f64]) -> Motion {
        Motion { rotation: Vector3::new(p[0], p[1], p[2]), forward: p[3], lateral: p[4] }
    }
}

/// The road homography on normalised coordinates (`X₂ ∝ H X₁`) of a camera moving by `motion`
/// over a road whose down direction in the first camera frame is `down`.
fn homography(down: &Vector3<f64>, motion: &Motion) -> Matrix3<f64> {
    let forward = (Vector3::z() - down * down.z).normalize();
    let lateral = down.cross(&forward);
    let r = Rotation3::new(motion.rotation).into_inner();
    let centre = forward * motion.forward + lateral * motion.lateral;
    let t = -(r * centre);
    // Road points satisfy downᵀ X₁ = 1 (unit camera height): X₂ = R X₁ + t downᵀ X₁.
    r + t * down.transpose()
}

/// Reprojection residuals (pixels, two per correspondence) of the road homography at focal `f`:
/// `rays[i]` is the first image's point of `road[i]` on normalised coordinates ([`rays_of`]).
fn road_residuals(
    rays: &[Vector3<f64>],
    road: &[(Vector2<f64>, Vector2<f64>)],
    f: f64,
    h: &Matrix3<f64>,
    out: &mut Vec<f64>,
) {
    out.clear();
    for (ray, (_, b)) in rays.iter().zip(road) {
        let y = h * ray;
        if y.z <= 1e-6 {
            out.extend([1e3, 1e3]);
            continue;
        }
        out.push(f * y.x / y.z - b.x);
        out.push(f * y.y / y.z - b.y);
    }
}

/// The first image's points of `road` on normalised coordinates at focal `f`: `(u/f, v/f, 1)`.
fn rays_of(road: &[(Vector2<f64>, Vector2<f64>)], f: f64) -> Vec<Vector3<f64>> {
    road.iter().map(|(a, _)| Vector3::new(a.x / f, a.y / f, 1.0)).collect()
}

/// The road direction from (pitch, roll): `Rx(pitch) · Rz(roll) · (0, 1, 0)`.
pub(crate) fn down_of(pitch: f64, roll: f64) -> Vector3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), roll)
        * Vector3::y()
}

/// `(pitch, roll)` of a road direction: the inverse of [`down_of`].
pub(crate) fn angles_of(down: &Vector3<f64>) -> (f64, f64) {
    (down.z.atan2(down.y), (-down.x).clamp(-1.0, 1.0).asin())
}

/// The free fit at focal `f`: road direction and motion, from a level start near `down`.
/// Returns the road direction, the motion and the cost.
fn fit_free(
    road: &[(Vector2<f64>, Vector2<f64>)],
    f: f64,
    down: &Vector3<f64>,
    huber: f64,
) -> (Vector3<f64>, Motion, f64) {
    let (pitch, roll) = angles_of(down);
    let start = SVector::<f64, 7>::from_column_slice(&[pitch, roll, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (p, cost) = gauss_newton(
        road,
        f,
        |p: &SVector<f64, 7>| homography(&down_of(p[0], p[1]), &Motion::from_params(&p.as_slice()[2..])),
        start,
        30,
        huber,
    );
    (down_of(p[0], p[1]), Motion::from_params(&p.as_slice()[2..]), cost)
}

/// The motion fit at focal `f` with the road direction given. Returns the motion and the cost.
fn fit_motion(
    road: &[(Vector2<f64>, Vector2<f64>)],
    f: f64,
    down: &Vector3<f64>,
    start: &Motion,
    iterations: usize,
    huber: f64,
) -> (Motion, f64) {
    let (p, cost) = gauss_newton(
        road,
        f,
        |p: &SVector<f64, 5>| homography(down, &Motion::from_params(p.as_slice())),
        start.to_params(),
        iterations,
        huber,
    );
    (Motion::from_params(p.as_slice()), cost)
}

/// Robust (Huber on each point's residual norm) Levenberg–Marquardt on the road
/// correspondences' reprojection residuals at focal `f` ([`road_residuals`]) of the homography
/// `homography_of` the parameters give. The homography's derivatives are numeric (central
/// differences on its nine entries), the residuals' by the chain rule through the projection:
/// a residual's derivative costs a matrix-vector product, not two evaluations of every residual.
fn gauss_newton<const N: usize>(
    road: &[(Vector2<f64>, Vector2<f64>)],
    f: f64,
    homography_of: impl Fn(&SVector<f64, N>) -> Matrix3<f64>,
    start: SVector<f64, N>,
    iterations: usize,
    huber: f64,
) -> (SVector<f64, N>, f64) {
    let loss = |r: f64| if r <= huber { 0.5 * r * r } else { huber * (r - 0.5 * huber) };
    let cost_of = |r: &[f64]| r.chunks(2).map(|c| loss((c[0] * c[0] + c[1] * c[1]).sqrt())).sum::<f64>();
    let rays = rays_of(road, f);
    let mut p = start;
    let mut h = homography_of(&p);
    let mut r = Vec::new();
    road_residuals(&rays, road, f, &h, &mut r);
    let mut cost = cost_of(&r);
    let mut lambda = 1e-3;
    let mut trial = Vec::new();
    for _ in 0..iterations {
        let step = 1e-6;
        let dh: [Matrix3<f64>; N] = std::array::from_fn(|k| {
            let (mut a, mut b) = (p, p);
            a[k] += step;
            b[k] -= step;
            (homography_of(&a) - homography_of(&b)) / (2.0 * step)
        });
        let mut jtj = SMatrix::<f64, N, N>::zeros();
        let mut jtr = SVector::<f64, N>::zeros();
        for (ray, pair) in rays.iter().zip(r.chunks(2)) {
            let y = h * ray;
            if y.z <= 1e-6 {
                // A point behind the camera: its residual is a constant penalty.
                continue;
            }
            let norm = (pair[0] * pair[0] + pair[1] * pair[1]).sqrt();
            let w = if norm <= huber { 1.0 } else { huber / norm };
            // u = f·y.x/y.z: du = f·(dy.x − (y.x/y.z)·dy.z)/y.z, the same for v with y.y.
            let (s, ux, uy) = (f / y.z, y.x / y.z, y.y / y.z);
            let mut ju = SVector::<f64, N>::zeros();
            let mut jv = SVector::<f64, N>::zeros();
            for (k, d) in dh.iter().enumerate() {
                let dy = d * ray;
                ju[k] = s * (dy.x - ux * dy.z);
                jv[k] = s * (dy.y - uy * dy.z);
            }
            jtj += (ju * ju.transpose() + jv * jv.transpose()) * w;
            jtr += (ju * pair[0] + jv * pair[1]) * w;
        }
        let mut improved = false;
        for _ in 0..6 {
            let mut damped = jtj;
            for d in 0..N {
                damped[(d, d)] += lambda * (jtj[(d, d)] + 1e-9);
            }
            let Some(delta) = damped.cholesky().map(|c| c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = p - delta;
            let candidate_h = homography_of(&candidate);
            road_residuals(&rays, road, f, &candidate_h, &mut trial);
            let c = cost_of(&trial);
            if c < cost {
                improved = cost - c > 1e-9 * cost.max(1.0);
                p = candidate;
                h = candidate_h;
                cost = c;
                std::mem::swap(&mut r, &mut trial);
                lambda = (lambda * 0.3).max(1e-9);
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (p, cost)
}

/// Correspondences that a common homography explains within `threshold` pixels (4-point DLT in
/// RANSAC, deterministic).
fn homography_inliers(matches: &[(Vector2<f64>, Vector2<f64>)], threshold: f64) -> Vec<(Vector2<f64>, Vector2<f64>)> {
    if matches.len() < 4 {
        return Vec::new();
    }
    // The samples are drawn in order and the hypotheses scored on the thread pool; the first
    // with the most inliers wins, as in a sequential loop.
    let mut rng = SplitMix64::new(0x40a1);
    let mut sample = Vec::new();
    let samples: Vec<[usize; 4]> = (0..300)
        .map(|_| {
            rng.sample_distinct(matches.len(), 4, &mut sample);
            [sample[0], sample[1], sample[2], sample[3]]
        })
        .collect();
    let inlier = |h: &Matrix3<f64>, (a, b): &(Vector2<f64>, Vector2<f64>)| transfer_error(h, a, b) < threshold;
    let scored: Vec<Option<(usize, Matrix3<f64>)>> = samples
        .par_iter()
        .map(|sample| {
            let picked = sample.map(|i| matches[i]);
            let h = dlt_homography(&picked)?;
            Some((matches.iter().filter(|m| inlier(&h, m)).count(), h))
        })
        .collect();
    let mut best: Option<(usize, Matrix3<f64>)> = None;
    for (count, h) in scored.into_iter().flatten() {
        if count > best.map_or(0, |(c, _)| c) {
            best = Some((count, h));
        }
    }
    match best {
        Some((_, h)) => matches.iter().filter(|m| inlier(&h, m)).copied().collect(),
        None => Vec::new(),
    }
}

fn transfer_error(h: &Matrix3<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let y = h * Vector3::new(a.x, a.y, 1.0);
    if y.z.abs() < 1e-12 {
        return f64::INFINITY;
    }
    (Vector2::new(y.x / y.z, y.y / y.z) - b).norm()
}

/// The homography through four correspondences (coordinates scaled for conditioning).
fn dlt_homography(m: &[(Vector2<f64>, Vector2<f64>)]) -> Option<Matrix3<f64>> {
    let scale = 1.0 / 300.0;
    let mut a = SMatrix::<f64, 8, 9>::zeros();
    for (i, (p, q)) in m.iter().enumerate() {
        let (x, y, u, v) = (p.x * scale, p.y * scale, q.x * scale, q.y * scale);
        let rows = [[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u], [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]];
        for (d, row) in rows.iter().enumerate() {
            for (k, value) in row.iter().enumerate() {
                a[(2 * i + d, k)] = *value;
            }
        }
    }
    // The null vector of A: the eigenvector of AᵀA with the smallest eigenvalue.
    let ata = a.transpose() * a;
    let eig = ata.symmetric_eigen();
    let k = (0..9).min_by(|i, j| eig.eigenvalues[*i].total_cmp(&eig.eigenvalues[*j]))?;
    let hv = eig.eigenvectors.column(k);
    let hs = Matrix3::new(hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8]);
    let s = Matrix3::new(scale, 0.0, 0.0, 0.0, scale, 0.0, 0.0, 0.0, 1.0);
    let h = s.try_inverse()? * hs * s;
    h.iter().all(|v| v.is_finite()).then_some(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 640.0;
    const H: f64 = 384.0;

    /// Road correspondences (pixels from the image centre, ±0.3 px noise) of a 640 × 384 camera
    /// of focal `f` 1.65 m above a flat road, pitched down by `pitch_deg`, moving 1.2 m and
    /// turning `yaw_deg` between the frames.
    fn road_pair(f: f64, pitch_deg: f64, yaw_deg: f64, seed: u64) -> Vec<(Vector2<f64>, Vector2<f64>)> {
        let (forward, noise) = (1.2, 0.3);
        let mut rng = SplitMix64::new(seed);
        let pitch = pitch_deg.to_radians();
        let down = Vector3::new(0.0, pitch.cos(), pitch.sin());
        let yaw = yaw_deg.to_radians();
        // Second camera: moved along the road forward, turned about the road normal.
        let about_down = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(down), yaw);
        let fwd = (Vector3::z() - down * down.z).normalize();
        let centre2 = fwd * forward;
        let r = about_down.inverse().into_inner(); // camera2_from_camera1 rotation
        let t = -(r * centre2);
        let mut out = Vec::new();
        let mut noise_draw = || (rng.unit() - 0.5) * 2.0 * noise;
        for row in 0..40 {
            for col in 0..30 {
                let a = Vector2::new(-0.45 * W + 0.9 * W * col as f64 / 29.0, 0.15 * H + 0.33 * H * row as f64 / 39.0);
                let ray = Vector3::new(a.x / f, a.y / f, 1.0);
                let along = down.dot(&ray);
                if along <= 1e-3 {
                    continue;
                }
                let x1 = ray * (1.65 / along);
                let x2 = r * x1 + t;
                if x2.z <= 0.1 {
                    continue;
                }
                let b = Vector2::new(f * x2.x / x2.z + noise_draw(), f * x2.y / x2.z + noise_draw());
                out.push((a, b));
            }
        }
        out
    }

    /// The correspondences in pixels of the image (from its top-left corner).
    fn in_image(m: Vec<(Vector2<f64>, Vector2<f64>)>) -> Vec<(Vector2<f64>, Vector2<f64>)> {
        let c = Vector2::new((W - 1.0) / 2.0, (H - 1.0) / 2.0);
        m.into_iter().map(|(a, b)| (a + c, b + c)).collect()
    }

    #[test]
    fn the_road_of_a_turning_car_gives_its_focal_length() {
        for (fov, pitch) in [(50.0f64, 0.0), (80.0, 3.0), (110.0, -2.0)] {
            let f = W / 2.0 / (fov.to_radians() / 2.0).tan();
            let mut search = FocalSearch::new(640, 384, Vector3::y());
            // Straight driving, then turns.
            for k in 0..24 {
                let yaw = if k < 12 { 0.0 } else { [2.0, -1.5, 3.0, 1.0, -2.5, 2.0][k % 6] };
                let pair = road_pair(f, pitch, yaw, k as u64);
                assert!(search.add_matches(&in_image(pair)));
            }
            let e = search.estimate().unwrap();
            assert!((e.fx / f - 1.0).abs() < 0.03, "fov {fov}: {e:?} vs f {f}");
            assert!(e.is_reliable(), "{e:?}");
        }
    }

    #[test]
    fn straight_driving_leaves_the_focal_length_unknown() {
        let f = W / 2.0 / 40f64.to_radians().tan();
        let mut search = FocalSearch::new(640, 384, Vector3::y());
        for k in 0..12 {
            let pair = road_pair(f, 0.0, 0.0, k as u64);
            assert!(search.add_matches(&in_image(pair)));
        }
        let e = search.estimate().unwrap();
        assert!(!e.is_reliable(), "{e:?}");
    }

    #[test]
    fn too_little_road_is_refused() {
        let mut search = FocalSearch::new(640, 384, Vector3::y());
        let few: Vec<_> =
            (0..10).map(|i| (Vector2::new(300.0, 300.0 + i as f64), Vector2::new(301.0, 303.0 + i as f64))).collect();
        assert!(!search.add_matches(&few));
        assert!(search.estimate().is_none());
    }
}
