//! The window's least-squares problem — keyframe poses, the ground plane and the points' inverse
//! depths, with reprojection, road-plane, prior, motion and (a wheeled platform's) travel and
//! sideways factors — and its Levenberg–Marquardt solve, the points eliminated by the Schur
//! complement (each point's inverse depth is one unknown touching only the poses that see it, so
//! the reduced system is the poses' and the ground's: at most a few dozen unknowns, solved dense).

use nalgebra::{
    DMatrix, DVector, Matrix2x3, Matrix3, Matrix3x2, Matrix6, Rotation3, Vector2, Vector3, Vector4, Vector6,
};
use rayon::prelude::*;

/// Pinhole intrinsics of the tracked image, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f64,
    /// Focal length along y.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

impl Intrinsics {
    /// The ray through `pixel`, with unit depth (z = 1).
    pub fn bearing(&self, pixel: &Vector2<f64>) -> Vector3<f64> {
        Vector3::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy, 1.0)
    }

    /// The pixel of a point in front of the camera (`None` behind it or on its plane).
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        (p.z > MIN_DEPTH).then(|| Vector2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
}

/// A step shorter than this (metres) has its angle out of the ground plane taken over this
/// length: a standing camera's step is noise in every direction.
pub const TRAVEL_STANDING_M: f64 = 0.05;

/// A measured depth's standard deviation is at least this, metres (a depth image's quantisation
/// and its registration to the colour image).
pub const MIN_DEPTH_SIGMA_M: f64 = 0.005;

/// Points closer than this to a camera's plane (metres) are taken as not seen by it.
pub const MIN_DEPTH: f64 = 1e-3;

/// A keyframe's pose, `world_from_camera` (optical frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseState {
    /// Rotation, camera to world.
    pub rotation: Matrix3<f64>,
    /// The camera's position in the world.
    pub translation: Vector3<f64>,
}

impl PoseState {
    /// The world's origin.
    pub fn identity() -> Self {
        PoseState { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    /// The pose moved by `delta` = (v, ω) in its own frame: `(R·exp(ω), t + R·v)`.
    pub fn retract(&self, delta: &Vector6<f64>) -> Self {
        let v = delta.fixed_rows::<3>(0).into_owned();
        let w = delta.fixed_rows::<3>(3).into_owned();
        let rotation = self.rotation * Rotation3::new(w).into_inner();
        PoseState { rotation: orthonormalised(&rotation), translation: self.translation + self.rotation * v }
    }

    /// This pose followed by `relative` (`self · relative`).
    pub fn compose(&self, relative: &PoseState) -> Self {
        PoseState {
            rotation: self.rotation * relative.rotation,
            translation: self.translation + self.rotation * relative.translation,
        }
    }

    /// `self⁻¹ · later`: the later pose seen from this one.
    pub fn between(&self, later: &PoseState) -> Self {
        PoseState {
            rotation: self.rotation.transpose() * later.rotation,
            translation: self.rotation.transpose() * (later.translation - self.translation),
        }
    }

    /// A world point in this camera's frame.
    pub fn to_camera(&self, world: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (world - self.translation)
    }

    /// A point of this camera's frame in the world.
    pub fn to_world(&self, camera: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * camera + self.translation
    }
}

/// The nearest rotation to `m` (Gram–Schmidt on its columns), so that products of many updates
/// stay rotations.
fn orthonormalised(m: &Matrix3<f64>) -> Matrix3<f64> {
    let x = m.column(0).normalize();
    let y = (m.column(1) - x * x.dot(&m.column(1))).normalize();
    let z = x.cross(&y);
    Matrix3::from_columns(&[x, y, z])
}

/// The ground plane in the camera's frame (the camera is rigidly mounted, so it is one plane
/// for every keyframe): points `X` on it have `up · X = −height`; and the platform's forward
/// direction on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// The ground's up direction, unit.
    pub up: Vector3<f64>,
    /// The camera's height above it, metres.
    pub height: f64,
    /// The platform's forward direction in the camera's frame, unit and orthogonal to `up`:
    /// where a wheeled platform drives.
    pub forward: Vector3<f64>,
}

impl Ground {
    /// The plane with up direction `up` (normalised) at `height`, the platform driving towards
    /// `ahead` (any direction not along `up`; its part in the plane is kept), or where `ahead`
    /// lies along `up`, towards the camera's optical axis.
    pub fn new(up: Vector3<f64>, height: f64, ahead: Vector3<f64>) -> Self {
        let up = up.normalize();
        let in_plane = |d: Vector3<f64>| (d - up * up.dot(&d)).try_normalize(1e-6);
        let forward =
            in_plane(ahead).or_else(|| in_plane(Vector3::z())).unwrap_or_else(|| tangent_basis(&up).column(0).into());
        Ground { up, height, forward }
    }

    /// The ground moved by its unknowns' `delta`: the up direction (and the forward with it)
    /// turned by the two tangent angles, the height, the forward direction turned about up.
    fn retract(&self, delta: &[f64; GROUND_UNKNOWNS]) -> Ground {
        let tilt = Rotation3::new(tangent_basis(&self.up) * Vector2::new(delta[0], delta[1]));
        let up = (tilt * self.up).normalize();
        let forward = Rotation3::new(up * delta[3]) * (tilt * self.forward);
        Ground::new(up, self.height + delta[2], forward)
    }

    /// The angle from `from` (projected into the plane) to the forward direction, about up.
    pub fn yaw_from(&self, from: &Vector3<f64>) -> f64 {
        let from = from - self.up * self.up.dot(from);
        self.up.dot(&from.cross(&self.forward)).atan2(from.dot(&self.forward))
    }
}

/// Two unit vectors spanning the plane orthogonal to the unit vector `n`.
fn tangent_basis(n: &Vector3<f64>) -> Matrix3x2<f64> {
    let e = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let b1 = n.cross(&e).normalize();
    let b2 = n.cross(&b1);
    Matrix3x2::from_columns(&[b1, b2])
}

/// One tracked point's sighting in a keyframe other than its host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Window index of the keyframe.
    pub keyframe: usize,
    /// Where it was seen, pixels.
    pub pixel: Vector2<f64>,
}

/// A point tracked across the window, parametrised by its inverse depth in its host keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Window index of the keyframe that first saw it.
    pub host: usize,
    /// Its ray in the host (z = 1), from the host's pixel.
    pub bearing: Vector3<f64>,
    /// Its host pixel.
    pub host_pixel: Vector2<f64>,
    /// 1 / depth in the host, 1/metres.
    pub inverse_depth: f64,
    /// Its sightings in the other keyframes.
    pub sightings: Vec<Sighting>,
    /// Its depth in the host as a depth image measured it, metres (a depth factor), if one did.
    pub measured_depth: Option<f64>,
    /// Its ray meets the ground in front of the camera: it gets a road-plane factor (robust:
    /// cars and kerbs there are down-weighted by the kernel).
    pub may_be_road: bool,
}

impl Point {
    /// The point in its host's frame.
    pub fn in_host(&self) -> Vector3<f64> {
        self.bearing / self.inverse_depth
    }
}

/// The measurement noise and the robust kernels' scales.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Noise {
    /// A tracked pixel's standard deviation, pixels (of the tracked image).
    pub pixel_sigma: f64,
    /// A road point's distance from the ground plane, metres (road unevenness and camber).
    pub road_sigma: f64,
    /// The configured camera height's standard deviation, metres.
    pub height_sigma: f64,
    /// The configured mount's up direction's standard deviation, radians.
    pub up_sigma_rad: f64,
    /// Change of velocity between consecutive steps, m/s², as a standard deviation.
    pub acceleration_sigma: f64,
    /// Change of angular velocity between consecutive steps, rad/s², as a standard deviation.
    pub angular_acceleration_sigma: f64,
    /// The Cauchy kernel's scale on whitened residuals (standard deviations).
    pub kernel: f64,
    /// The Cauchy kernel's scale on a measured relative pose's whitened rotation and
    /// translation (each a 3-vector), as a squared norm: the χ²(3) gate beyond which a
    /// measurement that disagrees with the rest of the window is down-weighted.
    pub relative_gate_chi2: f64,
    /// A measured depth's standard deviation over the square of the depth, 1/metres: the error
    /// of depth from disparity (stereo, structured light) grows as the depth squared.
    pub depth_sigma_per_m2: f64,
    /// A wheeled platform's direction of travel between keyframes out of the ground plane,
    /// radians, as a standard deviation: the camera's body rolls on its road, so each step lies
    /// in the plane up to the body's pitching on its suspension. `None`: a camera not carried on
    /// wheels (hand-held), whose steps leave the plane freely.
    pub travel_sigma_rad: Option<f64>,
    /// A wheeled platform's sideways motion between keyframes ([`Sideways`]); `None` for a
    /// camera not carried on wheels.
    pub sideways: Option<Sideways>,
    /// The mount's declared forward direction's standard deviation about up, radians.
    pub forward_sigma_rad: f64,
}

/// How far a wheeled platform's step leaves its forward direction: its wheels roll where they
/// point, so a step's chord lies along the heading half-way through the step's turn, up to the
/// tyres' slip and the camera's lever arm ahead of the axle that does not steer (turning by `ψ`,
/// a camera `L` ahead of it moves `L·ψ` sideways).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sideways {
    /// The chord's angle off the mid-step heading, radians, as a standard deviation.
    pub slip_sigma_rad: f64,
    /// The camera's distance ahead of the axle that does not steer, metres, as a standard
    /// deviation about zero (it is not known).
    pub lever_sigma_m: f64,
}

/// A measured relative pose between two keyframes (the network's step), each half whitened by
/// its own covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativePose {
    /// Window index of the earlier keyframe.
    pub from: usize,
    /// Window index of the later keyframe.
    pub to: usize,
    /// The later keyframe seen from the earlier (`from⁻¹ · to`).
    pub measured: PoseState,
    /// `L⁻¹` of the translation's covariance `L Lᵀ` (metres, the earlier keyframe's frame).
    pub translation_whitening: Matrix3<f64>,
    /// `L⁻¹` of the rotation's covariance (radians, right perturbation of `measured`).
    pub rotation_whitening: Matrix3<f64>,
}

impl RelativePose {
    /// The measurement `measured` with covariance `covariance` ((translation, rotation)), or
    /// `None` where the covariance is not positive definite.
    pub fn new(from: usize, to: usize, measured: PoseState, covariance: &Matrix6<f64>) -> Option<Self> {
        let whiten = |m: Matrix3<f64>| m.cholesky().and_then(|c| c.l().try_inverse());
        Some(RelativePose {
            from,
            to,
            measured,
            translation_whitening: whiten(covariance.fixed_view::<3, 3>(0, 0).into_owned())?,
            rotation_whitening: whiten(covariance.fixed_view::<3, 3>(3, 3).into_owned())?,
        })
    }

    /// Whitened residuals of the translation and of the rotation at poses `a` (`from`) and `b`
    /// (`to`).
    pub fn residuals(&self, a: &PoseState, b: &PoseState) -> (Vector3<f64>, Vector3<f64>) {
        let seen = a.between(b);
        let dt = self.translation_whitening * (seen.translation - self.measured.translation);
        let turn = Rotation3::from_matrix_unchecked(self.measured.rotation.transpose() * seen.rotation);
        (dt, self.rotation_whitening * turn.scaled_axis())
    }
}

/// The window's problem: states and measurements.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Keyframe poses, oldest first.
    pub poses: Vec<PoseState>,
    /// Seconds from the keyframe before each keyframe (the first's is unused).
    pub dt_s: Vec<f64>,
    /// This many leading poses are held (the gauge: the oldest).
    pub fixed: usize,
    /// The ground plane.
    pub ground: Ground,
    /// The ground plane the mount declares (the prior's centre).
    pub ground_prior: Ground,
    /// Tracked points.
    pub points: Vec<Point>,
    /// The tracked image's intrinsics.
    pub intrinsics: Intrinsics,
    /// Noise.
    pub noise: Noise,
    /// Motion factors between consecutive steps.
    pub motion_prior: bool,
    /// The ground plane is a state (else it is held at `ground`).
    pub solve_ground: bool,
    /// Measured relative poses between keyframes.
    pub relative: Vec<RelativePose>,
    /// Where nothing observes the metric scale (no road, no measured depth): the scale's gauge,
    /// the distance from the held pose to pose `.0` held at `.1` metres (to
    /// [`LENGTH_ANCHOR_SIGMA`] of it), so that the window keeps the scale it started on.
    pub length_anchor: Option<(usize, f64)>,
}

/// The standard deviation of a [`Problem::length_anchor`], relative to its length: a gauge, not
/// a measurement, tight enough that no other factor moves it.
pub const LENGTH_ANCHOR_SIGMA: f64 = 1e-3;

/// The ground's unknowns: its up direction's two tangent angles, its height, and its forward
/// direction's angle about up.
const GROUND_UNKNOWNS: usize = 4;

/// Points a thread takes at a time where the points' factors are summed: fixed, so that the
/// sums, and the solution, do not depend on how many threads share the work.
const POINTS_PER_TASK: usize = 128;

/// Which unknowns one solve frees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Freed {
    /// Every pose but the held ones, the ground and the points.
    All,
    /// The newest pose and the points, the older poses and the ground held: tracking a frame
    /// against the window, each point's depth free within what its other sightings, the road
    /// and its measured depth say of it. (With the points held, a point first seen while the
    /// camera turned on the spot, whose depth nothing had measured yet, held a robot still for
    /// 5 s after it drove off.)
    NewestPoseAndPoints,
}

/// What a solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// Robust cost before and after.
    pub initial_cost: f64,
    /// Robust cost at the solution.
    pub final_cost: f64,
    /// Iterations taken.
    pub iterations: usize,
}

/// The Cauchy kernel's cost of a squared whitened residual `s`.
fn cauchy_cost(s: f64, c: f64) -> f64 {
    let c2 = c * c;
    c2 * (s / c2).ln_1p()
}

/// The Cauchy kernel's weight of a squared whitened residual `s` (apart from its cost: the
/// logarithm is most of a reprojection's kernel, and a linearisation needs the weight only).
fn cauchy_weight(s: f64, c: f64) -> f64 {
    let c2 = c * c;
    1.0 / (1.0 + s / c2)
}

/// The Geman–McClure kernel's cost and weight of a squared whitened residual `s`: its
/// influence falls as the cube of the residual (Cauchy's as its inverse), so the many points
/// below the horizon that are not road (walls, kerbs, cars) do not pull the ground together.
fn geman_mcclure(s: f64, c: f64) -> (f64, f64) {
    let c2 = c * c;
    (s * c2 / (s + c2), (c2 / (s + c2)).powi(2))
}

/// One point's coupling to one block of reduced unknowns (a pose's 6 or the ground's 4).
#[derive(Debug, Clone, Copy)]
struct Coupling {
    offset: usize,
    len: usize,
    values: [f64; 6],
}

/// One point's part of the linear system: its own 1×1 block and gradient, and its coupling to
/// the reduced unknowns it touches.
struct PointBlock {
    hpp: f64,
    gp: f64,
    couplings: Vec<Coupling>,
}

impl PointBlock {
    fn couple(&mut self, offset: usize, values: &[f64]) {
        let entry = match self.couplings.iter_mut().position(|c| c.offset == offset) {
            Some(i) => &mut self.couplings[i],
            None => {
                self.couplings.push(Coupling { offset, len: values.len(), values: [0.0; 6] });
                let last = self.couplings.len() - 1;
                &mut self.couplings[last]
            }
        };
        for (e, v) in entry.values.iter_mut().zip(values) {
            *e += v;
        }
    }
}

/// The linearised problem.
struct Linear {
    h: DMatrix<f64>,
    g: DVector<f64>,
    points: Vec<Option<PointBlock>>,
}

/// Where each unknown lives in the reduced system.
#[derive(Debug, Clone, Copy)]
struct Layout {
    first_free: usize,
    ground: Option<usize>,
    points_free: bool,
    size: usize,
}

impl Layout {
    fn of(problem: &Problem, freed: Freed) -> Self {
        let n = problem.poses.len();
        let (first_free, ground, points_free) = match freed {
            Freed::All => (problem.fixed.min(n), problem.solve_ground, true),
            Freed::NewestPoseAndPoints => (n.saturating_sub(1).max(problem.fixed.min(n)), false, true),
        };
        let poses = n - first_free;
        let size = 6 * poses + if ground { GROUND_UNKNOWNS } else { 0 };
        Layout { first_free, ground: ground.then_some(6 * poses), points_free, size }
    }

    fn pose(&self, index: usize) -> Option<usize> {
        (index >= self.first_free).then(|| 6 * (index - self.first_free))
    }
}

/// Adds `w · aᵀ b` into `h` at (`ra`, `rb`), `a` and `b` row-major with `rows` rows, for a block
/// at or above the diagonal (`ra <= rb`) and only its entries on or above the diagonal: the
/// system is summed so and mirrored once it is complete ([`Problem::linearise`]).
fn add_block(h: &mut DMatrix<f64>, ra: usize, rb: usize, a: &[f64], b: &[f64], rows: usize, w: f64) {
    // A reprojection's 2 × 6 blocks, most of what a solve sums, with their sizes known here so
    // that the loops are unrolled (the same sums in the same order).
    match (rows, a.len(), b.len()) {
        (2, 12, 12) => add_block_sized(h, ra, rb, a, b, 2, 6, 6, w),
        _ => add_block_sized(h, ra, rb, a, b, rows, a.len() / rows, b.len() / rows, w),
    }
}

/// [`add_block`] with `a` of `na` and `b` of `nb` columns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn add_block_sized(
    h: &mut DMatrix<f64>,
    ra: usize,
    rb: usize,
    a: &[f64],
    b: &[f64],
    rows: usize,
    na: usize,
    nb: usize,
    w: f64,
) {
    let (a, b) = (&a[..rows * na], &b[..rows * nb]);
    let n = h.nrows();
    let data = h.as_mut_slice();
    for j in 0..nb {
        // Rows up to the diagonal: all of an off-diagonal block's.
        let upto = if ra == rb { (j + 1).min(na) } else { na };
        let column = &mut data[(rb + j) * n + ra..(rb + j) * n + ra + upto];
        for (i, entry) in column.iter_mut().enumerate() {
            let mut sum = 0.0;
            for r in 0..rows {
                sum += a[r * na + i] * b[r * nb + j];
            }
            *entry += w * sum;
        }
    }
}

/// Adds `w · aᵀ r` into `g` at `ra` (`a` row-major with `r.len()` rows).
fn add_gradient(g: &mut DVector<f64>, ra: usize, a: &[f64], r: &[f64], w: f64) {
    // A reprojection's 2 × 6, with its size known here (as [`add_block`]).
    match (r.len(), a.len()) {
        (2, 12) => add_gradient_sized(g, ra, a, r, 2, 6, w),
        (rows, len) => add_gradient_sized(g, ra, a, r, rows, len / rows, w),
    }
}

/// [`add_gradient`] with `a` of `rows` rows and `na` columns.
#[inline(always)]
fn add_gradient_sized(g: &mut DVector<f64>, ra: usize, a: &[f64], r: &[f64], rows: usize, na: usize, w: f64) {
    let (a, r, g) = (&a[..rows * na], &r[..rows], &mut g.as_mut_slice()[ra..ra + na]);
    for (i, entry) in g.iter_mut().enumerate() {
        *entry += w * (0..rows).map(|k| a[k * na + i] * r[k]).sum::<f64>();
    }
}

/// A factor's Jacobian on one block of reduced unknowns, row-major (at most 2 × 6 for a
/// reprojection, 6 × 6 for a motion factor).
struct BlockJacobian {
    offset: usize,
    values: Vec<f64>,
}

/// The same for the factors of a point, on the stack: 2 × 6 at most.
#[derive(Clone, Copy)]
struct SmallJacobian {
    offset: usize,
    len: usize,
    values: [f64; 12],
}

impl SmallJacobian {
    fn new(offset: usize, values: &[f64]) -> Self {
        let mut out = SmallJacobian { offset, len: values.len(), values: [0.0; 12] };
        out.values[..values.len()].copy_from_slice(values);
        out
    }

    fn values(&self) -> &[f64] {
        &self.values[..self.len]
    }
}

impl Problem {
    /// The robust cost of the whole problem.
    pub fn cost(&self) -> f64 {
        self.cost_with(true)
    }

    /// The cost less the reprojections', which rescaling the scene about the held pose does not
    /// change ([`Self::scale_in_place`]): what a choice between scales compares.
    fn cost_moved_by_scale(&self) -> f64 {
        self.cost_with(false)
    }

    /// The robust cost, the points' sightings' in it where `with_reprojections`.
    fn cost_with(&self, with_reprojections: bool) -> f64 {
        let parts: Vec<f64> = self
            .points
            .par_chunks(POINTS_PER_TASK)
            .map(|chunk| chunk.iter().map(|point| self.point_cost(point, with_reprojections)).sum())
            .collect();
        let cost: f64 = parts.iter().sum();
        cost + self.prior_residuals(&self.ground).norm_squared()
            + self
                .length_anchor
                .and_then(|(to, _)| self.anchor_residual(&self.poses[0], self.poses.get(to)?))
                .map_or(0.0, |r| r * r)
            + self.motion_residuals().iter().map(|r| r.norm_squared()).sum::<f64>()
            + self.relative.iter().map(|f| self.relative_cost(f)).sum::<f64>()
            + (1..self.poses.len())
                .flat_map(|i| {
                    let (a, b) = (&self.poses[i - 1], &self.poses[i]);
                    [self.travel_residual(a, b, &self.ground), self.sideways_residual(a, b, &self.ground)]
                })
                .flatten()
                .map(|r| cauchy_cost(r * r, self.noise.kernel))
                .sum::<f64>()
    }

    /// One point's robust cost: its sightings' (where `with_reprojections`), road's and measured
    /// depth's.
    fn point_cost(&self, point: &Point, with_reprojections: bool) -> f64 {
        if point.sightings.is_empty() {
            return 0.0;
        }
        let kernel = self.noise.kernel;
        let sightings: f64 = match with_reprojections {
            true => {
                let world = self.poses[point.host].to_world(&point.in_host());
                point
                    .sightings
                    .iter()
                    .filter_map(|s| self.reprojection_of(&world, s))
                    .map(|r| cauchy_cost(r.norm_squared(), kernel))
                    .sum()
            }
            false => 0.0,
        };
        sightings
            + self.road_residual(point).map_or(0.0, |r| geman_mcclure(r * r, kernel).0)
            + self.depth_residual(point).map_or(0.0, |r| cauchy_cost(r * r, kernel))
    }

    /// The length anchor's whitened residual ([`Problem::length_anchor`]) between the held pose
    /// at `held` and its other pose at `to`.
    fn anchor_residual(&self, held: &PoseState, to: &PoseState) -> Option<f64> {
        let (_, length) = self.length_anchor?;
        Some(((to.translation - held.translation).norm() - length) / (LENGTH_ANCHOR_SIGMA * length))
    }

    /// The whitened angle out of the `ground` plane of the step from `a` to `b`, a wheeled
    /// platform's (`None` for one that is not). A standing step's direction is its noise: below
    /// [`TRAVEL_STANDING_M`] the angle is taken over that length instead.
    fn travel_residual(&self, a: &PoseState, b: &PoseState, ground: &Ground) -> Option<f64> {
        let sigma = self.noise.travel_sigma_rad?;
        let t = a.between(b).translation;
        Some(ground.up.dot(&t) / (sigma * (t.norm_squared() + TRAVEL_STANDING_M * TRAVEL_STANDING_M).sqrt()))
    }

    /// The whitened sideways motion of the step from `a` to `b` ([`Sideways`]), a wheeled
    /// platform's (`None` for one that is not): the step's part across the platform's heading
    /// half-way through its turn about up, over the slip's share of its length (at least
    /// [`TRAVEL_STANDING_M`]'s) and the unknown lever arm's share of its turn.
    fn sideways_residual(&self, a: &PoseState, b: &PoseState, ground: &Ground) -> Option<f64> {
        let Sideways { slip_sigma_rad, lever_sigma_m } = self.noise.sideways?;
        let step = a.between(b);
        // The heading's turn over the step: the forward direction's, turned by the step, about up.
        let turn = ground.yaw_from(&(step.rotation.transpose() * ground.forward));
        let across = ground.up.cross(&(Rotation3::new(ground.up * (turn / 2.0)) * ground.forward));
        let t = step.translation;
        let slip = slip_sigma_rad * (t.norm_squared() + TRAVEL_STANDING_M * TRAVEL_STANDING_M).sqrt();
        Some(across.dot(&t) / slip.hypot(lever_sigma_m * turn))
    }

    /// The travel and sideways factors' part.
    fn linearise_travel(&self, layout: &Layout, h: &mut DMatrix<f64>, g: &mut DVector<f64>) {
        if self.noise.travel_sigma_rad.is_some() {
            self.linearise_step_factor(layout, h, g, Self::travel_residual);
        }
        if self.noise.sideways.is_some() {
            self.linearise_step_factor(layout, h, g, Self::sideways_residual);
        }
    }

    /// The part of the scalar factor `residual` on each two consecutive poses and the ground,
    /// by central differences, re-weighted by its kernel.
    fn linearise_step_factor(
        &self,
        layout: &Layout,
        h: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
        residual: fn(&Self, &PoseState, &PoseState, &Ground) -> Option<f64>,
    ) {
        const STEP: f64 = 1e-6;
        let ground = self.ground;
        for i in 1..self.poses.len() {
            let (a, b) = (self.poses[i - 1], self.poses[i]);
            let Some(r) = residual(self, &a, &b, &ground) else { continue };
            let w = cauchy_weight(r * r, self.noise.kernel);
            let mut blocks: Vec<(usize, Vec<f64>)> = Vec::with_capacity(3);
            for (slot, index) in [(0, i - 1), (1, i)] {
                let Some(offset) = layout.pose(index) else { continue };
                let column = |d: usize| {
                    let mut delta = Vector6::zeros();
                    delta[d] = STEP;
                    let moved = |sign: f64| {
                        let mut pair = [a, b];
                        pair[slot] = pair[slot].retract(&(delta * sign));
                        residual(self, &pair[0], &pair[1], &ground).unwrap_or(r)
                    };
                    (moved(1.0) - moved(-1.0)) / (2.0 * STEP)
                };
                blocks.push((offset, (0..6).map(column).collect()));
            }
            if let Some(offset) = layout.ground {
                let column = |d: usize| {
                    let moved = |sign: f64| {
                        let mut delta = [0.0; GROUND_UNKNOWNS];
                        delta[d] = STEP * sign;
                        residual(self, &a, &b, &ground.retract(&delta)).unwrap_or(r)
                    };
                    (moved(1.0) - moved(-1.0)) / (2.0 * STEP)
                };
                blocks.push((offset, (0..GROUND_UNKNOWNS).map(column).collect()));
            }
            for (oa, ja) in &blocks {
                for (ob, jb) in blocks.iter().filter(|(ob, _)| oa <= ob) {
                    add_block(h, *oa, *ob, ja, jb, 1, w);
                }
                add_gradient(g, *oa, ja, &[r], w);
            }
        }
    }

    /// A relative pose's robust cost: its translation and its rotation each under the Cauchy
    /// kernel at the χ² gate.
    fn relative_cost(&self, factor: &RelativePose) -> f64 {
        let (dt, dr) = factor.residuals(&self.poses[factor.from], &self.poses[factor.to]);
        let c = self.noise.relative_gate_chi2.sqrt();
        cauchy_cost(dt.norm_squared(), c) + cauchy_cost(dr.norm_squared(), c)
    }

    /// The points with a measured depth whose depth lies within the kernel's scale of it.
    pub fn depth_inliers(&self) -> usize {
        self.points
            .iter()
            .filter(|p| !p.sightings.is_empty())
            .filter_map(|p| self.depth_residual(p))
            .filter(|r| r.abs() < self.noise.kernel)
            .count()
    }

    /// The share of the sightings in keyframe `keyframe` whose reprojection residual lies
    /// outside the kernel's scale (0 with none).
    pub fn share_outside_kernel(&self, keyframe: usize) -> f64 {
        let residuals: Vec<f64> = self
            .points
            .iter()
            .flat_map(|p| p.sightings.iter().filter(|s| s.keyframe == keyframe).map(move |s| (p, s)))
            .filter_map(|(p, s)| self.reprojection(p, s).map(|r| r.norm()))
            .collect();
        let outside = residuals.iter().filter(|r| **r > self.noise.kernel).count();
        outside as f64 / residuals.len().max(1) as f64
    }

    /// The relative poses whose translation and rotation both lie within the χ² gate at the
    /// current state.
    pub fn relative_within_gate(&self) -> usize {
        self.relative
            .iter()
            .filter(|f| {
                let (dt, dr) = f.residuals(&self.poses[f.from], &self.poses[f.to]);
                dt.norm_squared().max(dr.norm_squared()) < self.noise.relative_gate_chi2
            })
            .count()
    }

    /// A sighting's whitened reprojection residual.
    pub fn reprojection(&self, point: &Point, sighting: &Sighting) -> Option<Vector2<f64>> {
        self.reprojection_of(&self.poses[point.host].to_world(&point.in_host()), sighting)
    }

    /// [`Self::reprojection`] of a point at `world`.
    fn reprojection_of(&self, world: &Vector3<f64>, sighting: &Sighting) -> Option<Vector2<f64>> {
        let seen = self.poses[sighting.keyframe].to_camera(world);
        self.intrinsics.project(&seen).map(|p| (p - sighting.pixel) / self.noise.pixel_sigma)
    }

    /// A road point's whitened distance from the ground plane, relative to the camera's height
    /// (so that shrinking the whole scene, the plane with it, does not shrink it: only the
    /// height's prior sets the scale, and every road point carries it to the poses).
    fn road_residual(&self, point: &Point) -> Option<f64> {
        point
            .may_be_road
            .then(|| (self.ground.up.dot(&point.in_host()) / self.ground.height + 1.0) / self.road_sigma_rel())
    }

    /// A point's whitened depth against the depth measured at its host pixel, if one was.
    fn depth_residual(&self, point: &Point) -> Option<f64> {
        let measured = point.measured_depth?;
        Some((1.0 / point.inverse_depth - measured) / self.depth_sigma(measured))
    }

    /// The standard deviation of a measured depth `d`, metres (at least [`MIN_DEPTH_SIGMA_M`]).
    fn depth_sigma(&self, d: f64) -> f64 {
        (self.noise.depth_sigma_per_m2 * d * d).max(MIN_DEPTH_SIGMA_M)
    }

    /// The road's unevenness relative to the configured camera height.
    fn road_sigma_rel(&self) -> f64 {
        self.noise.road_sigma / self.ground_prior.height.max(1e-3)
    }

    /// The prior's residuals of the ground at `ground` (height, then the up direction's two
    /// tangent angles, then the forward direction's angle about up).
    fn prior_residuals(&self, ground: &Ground) -> Vector4<f64> {
        if !self.solve_ground {
            return Vector4::zeros();
        }
        let b0 = tangent_basis(&self.ground_prior.up);
        let angles = b0.transpose() * (ground.up - self.ground_prior.up) / self.noise.up_sigma_rad;
        let yaw = ground.yaw_from(&self.ground_prior.forward) / self.noise.forward_sigma_rad;
        Vector4::new((ground.height - self.ground_prior.height) / self.noise.height_sigma, angles.x, angles.y, yaw)
    }

    /// The motion factors' whitened residuals: for each three consecutive keyframes, the change
    /// of body velocity and angular velocity between their two steps.
    fn motion_residuals(&self) -> Vec<Vector6<f64>> {
        if !self.motion_prior {
            return Vec::new();
        }
        (2..self.poses.len())
            .map(|i| self.motion_residual(i, &self.poses[i - 2], &self.poses[i - 1], &self.poses[i]))
            .collect()
    }

    fn motion_residual(&self, i: usize, a: &PoseState, b: &PoseState, c: &PoseState) -> Vector6<f64> {
        let (dt_a, dt_b) = (self.dt_s[i - 1].max(1e-3), self.dt_s[i].max(1e-3));
        let (first, second) = (a.between(b), b.between(c));
        let rate = |step: &PoseState, dt: f64| {
            let w = Rotation3::from_matrix_unchecked(step.rotation).scaled_axis() / dt;
            (step.translation / dt, w)
        };
        let ((v1, w1), (v2, w2)) = (rate(&first, dt_a), rate(&second, dt_b));
        let tau = 0.5 * (dt_a + dt_b);
        let dv = (v2 - v1) / (self.noise.acceleration_sigma * tau);
        let dw = (w2 - w1) / (self.noise.angular_acceleration_sigma * tau);
        Vector6::new(dv.x, dv.y, dv.z, dw.x, dw.y, dw.z)
    }

    /// One point's factors (its sightings', road's and measured depth's) added to `h` and `g`,
    /// and its own block (`None`: a point no keyframe sees).
    fn linearise_point(
        &self,
        point: &Point,
        layout: &Layout,
        h: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
    ) -> Option<PointBlock> {
        if point.sightings.is_empty() {
            return None;
        }
        let c = self.noise.kernel;
        let k = &self.intrinsics;
        let sigma = self.noise.pixel_sigma;
        let mut block = PointBlock { hpp: 0.0, gp: 0.0, couplings: Vec::with_capacity(point.sightings.len() + 2) };
        let host = &self.poses[point.host];
        let x_host = point.in_host();
        let world = host.to_world(&x_host);
        let d_xhost_d_rho = -point.bearing / (point.inverse_depth * point.inverse_depth);
        let host_offset = layout.pose(point.host);
        for s in &point.sightings {
            let target = &self.poses[s.keyframe];
            let x = target.to_camera(&world);
            if x.z <= MIN_DEPTH {
                continue;
            }
            let r = (Vector2::new(k.fx * x.x / x.z + k.cx, k.fy * x.y / x.z + k.cy) - s.pixel) / sigma;
            let w = cauchy_weight(r.norm_squared(), c);
            let z2 = x.z * x.z;
            let d_pix = Matrix2x3::new(k.fx / x.z, 0.0, -k.fx * x.x / z2, 0.0, k.fy / x.z, -k.fy * x.y / z2) / sigma;
            let rt = target.rotation.transpose();
            let mut jacobians = [SmallJacobian::new(0, &[]); 2];
            let mut count = 0;
            if let Some(offset) = layout.pose(s.keyframe) {
                let jw = d_pix * x.cross_matrix();
                jacobians[count] = SmallJacobian::new(offset, &row_major(&(-d_pix), &jw));
                count += 1;
            }
            if let Some(offset) = host_offset {
                let d_world = d_pix * rt * host.rotation;
                let jw = -(d_world * x_host.cross_matrix());
                jacobians[count] = SmallJacobian::new(offset, &row_major(&d_world, &jw));
                count += 1;
            }
            let j_rho = d_pix * (rt * (host.rotation * d_xhost_d_rho));
            let jacobians = &jacobians[..count];
            accumulate(h, g, &mut block, layout, jacobians, r.as_slice(), j_rho.as_slice(), w);
        }
        if let Some(r) = self.road_residual(point) {
            let (_, w) = geman_mcclure(r * r, c);
            let height = self.ground.height;
            let sigma = self.road_sigma_rel() * height;
            let up = self.ground.up;
            let mut jacobians = Vec::with_capacity(1);
            if let Some(offset) = layout.ground {
                let basis = tangent_basis(&up);
                let angles = (up.cross(&x_host)).transpose() * basis / sigma;
                let d_height = -up.dot(&x_host) / (height * sigma);
                jacobians.push(SmallJacobian::new(offset, &[angles[0], angles[1], d_height, 0.0]));
            }
            let j_rho = up.dot(&d_xhost_d_rho) / sigma;
            accumulate(h, g, &mut block, layout, &jacobians, &[r], &[j_rho], w);
        }
        if let (Some(r), Some(measured)) = (self.depth_residual(point), point.measured_depth) {
            let w = cauchy_weight(r * r, c);
            let j_rho = -1.0 / (point.inverse_depth * point.inverse_depth * self.depth_sigma(measured));
            accumulate(h, g, &mut block, layout, &[], &[r], &[j_rho], w);
        }
        Some(block)
    }

    /// Linearises the problem about its current state for the unknowns of `layout`.
    fn linearise(&self, layout: &Layout) -> Linear {
        let mut h = DMatrix::zeros(layout.size, layout.size);
        let mut g = DVector::zeros(layout.size);
        // The points' factors, in chunks of a fixed size summed in order: the same sums however
        // many threads share them.
        let parts: Vec<Linear> = self
            .points
            .par_chunks(POINTS_PER_TASK)
            .map(|chunk| {
                let mut h = DMatrix::zeros(layout.size, layout.size);
                let mut g = DVector::zeros(layout.size);
                let points = chunk.iter().map(|point| self.linearise_point(point, layout, &mut h, &mut g)).collect();
                Linear { h, g, points }
            })
            .collect();
        let mut points = Vec::with_capacity(self.points.len());
        for part in parts {
            h += part.h;
            g += part.g;
            points.extend(part.points);
        }
        if let Some(offset) = layout.ground {
            // The ground's prior, by central differences on its four unknowns.
            const STEP: f64 = 1e-6;
            let r = self.prior_residuals(&self.ground);
            let mut j = [0.0; GROUND_UNKNOWNS * GROUND_UNKNOWNS];
            for d in 0..GROUND_UNKNOWNS {
                let moved = |sign: f64| {
                    let mut delta = [0.0; GROUND_UNKNOWNS];
                    delta[d] = STEP * sign;
                    self.prior_residuals(&self.ground.retract(&delta))
                };
                let column = (moved(1.0) - moved(-1.0)) / (2.0 * STEP);
                for row in 0..GROUND_UNKNOWNS {
                    j[row * GROUND_UNKNOWNS + d] = column[row];
                }
            }
            add_block(&mut h, offset, offset, &j, &j, GROUND_UNKNOWNS, 1.0);
            add_gradient(&mut g, offset, &j, r.as_slice(), 1.0);
        }
        if self.motion_prior {
            self.linearise_motion(layout, &mut h, &mut g);
        }
        self.linearise_relative(layout, &mut h, &mut g);
        self.linearise_travel(layout, &mut h, &mut g);
        if let Some((to, _)) = self.length_anchor.filter(|(to, _)| *to < self.poses.len()) {
            let residual = |poses: &[PoseState]| {
                let mut r = Vector6::zeros();
                r[0] = self.anchor_residual(&poses[0], &poses[1]).unwrap_or(0.0);
                r
            };
            add_pose_factor(layout, &mut h, &mut g, &[0, to], &self.poses, residual);
        }
        // Every factor summed only the blocks on and above the diagonal: the rest is their
        // mirror.
        let n = h.nrows();
        for col in 0..n {
            for row in col + 1..n {
                h[(row, col)] = h[(col, row)];
            }
        }
        Linear { h, g, points }
    }

    /// The relative poses' part, by central differences, each half (translation, rotation)
    /// re-weighted by its kernel.
    fn linearise_relative(&self, layout: &Layout, h: &mut DMatrix<f64>, g: &mut DVector<f64>) {
        let c = self.noise.relative_gate_chi2.sqrt();
        for factor in &self.relative {
            let (dt, dr) = factor.residuals(&self.poses[factor.from], &self.poses[factor.to]);
            let weights = [cauchy_weight(dt.norm_squared(), c), cauchy_weight(dr.norm_squared(), c)];
            let residual = |poses: &[PoseState]| {
                let (dt, dr) = factor.residuals(&poses[0], &poses[1]);
                let (st, sr) = (weights[0].sqrt(), weights[1].sqrt());
                Vector6::new(dt.x * st, dt.y * st, dt.z * st, dr.x * sr, dr.y * sr, dr.z * sr)
            };
            add_pose_factor(layout, h, g, &[factor.from, factor.to], &self.poses, residual);
        }
    }

    /// The motion factors' part, by central differences (a handful of factors a window).
    fn linearise_motion(&self, layout: &Layout, h: &mut DMatrix<f64>, g: &mut DVector<f64>) {
        for i in 2..self.poses.len() {
            let residual = |poses: &[PoseState]| self.motion_residual(i, &poses[0], &poses[1], &poses[2]);
            add_pose_factor(layout, h, g, &[i - 2, i - 1, i], &self.poses, residual);
        }
    }

    /// Applies a step of the unknowns of `layout`: `reduced` for poses and ground, `points` for
    /// the inverse depths.
    fn apply(&mut self, layout: &Layout, reduced: &DVector<f64>, points: &[f64]) {
        for i in layout.first_free..self.poses.len() {
            let Some(offset) = layout.pose(i) else { continue };
            let delta = Vector6::from_iterator(reduced.rows(offset, 6).iter().copied());
            self.poses[i] = self.poses[i].retract(&delta);
        }
        if let Some(offset) = layout.ground {
            let delta: [f64; GROUND_UNKNOWNS] = std::array::from_fn(|i| reduced[offset + i]);
            self.ground = self.ground.retract(&delta);
        }
        if layout.points_free {
            for (point, d) in self.points.iter_mut().zip(points) {
                // A point pushed behind its host or to infinity is kept far, not flipped.
                point.inverse_depth = (point.inverse_depth + d).max(1e-4);
            }
        }
    }

    /// Scales the scene by `s` about the held pose (every other pose's
    /// position, every point's depth): the reprojections do not change, only the road's and
    /// the motion's factors.
    fn scale_in_place(&mut self, s: f64) {
        let origin = self.poses[0].translation;
        for pose in self.poses.iter_mut() {
            pose.translation = origin + (pose.translation - origin) * s;
        }
        for point in self.points.iter_mut() {
            point.inverse_depth /= s;
        }
    }

    /// Moves the scene along the scale's direction to where the cost is least, trying the scales
    /// that put the median road point on the ground, that give the measured relative poses
    /// their median length and the points their median measured depth, and a ladder around each. Levenberg–Marquardt cannot take this
    /// step: with inverse depths the scale's direction is curved, so its linear steps along it
    /// are short (a window started at half the scale crept back by a few per cent an iteration).
    fn align_scale(&mut self) {
        let road: Vec<f64> = self
            .points
            .iter()
            .filter(|p| p.may_be_road && !p.sightings.is_empty())
            .map(|p| -self.ground.height / self.ground.up.dot(&p.in_host()))
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        let measured: Vec<f64> = self
            .relative
            .iter()
            .map(|f| {
                let seen = self.poses[f.from].between(&self.poses[f.to]).translation.norm();
                f.measured.translation.norm() / seen
            })
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        let depths: Vec<f64> = self
            .points
            .iter()
            .filter(|p| !p.sightings.is_empty())
            .filter_map(|p| Some(p.measured_depth? * p.inverse_depth))
            .filter(|r| r.is_finite() && *r > 0.0)
            .collect();
        let anchors = [(road, 3), (measured, 1), (depths, 3)].into_iter().filter_map(|(mut ratios, least)| {
            (ratios.len() >= least).then(|| {
                let mid = ratios.len() / 2;
                *ratios.select_nth_unstable_by(mid, f64::total_cmp).1
            })
        });
        let candidates: Vec<f64> =
            anchors.flat_map(|a| [0.8, 0.9, 0.95, 0.98, 1.0, 1.02, 1.05, 1.1, 1.25].map(|f| a * f)).collect();
        if candidates.is_empty() {
            return;
        }
        let cost = self.cost();
        let cost = self.rescale_to_best(cost, &candidates, false);
        if self.solve_ground {
            self.align_height(cost);
        }
    }

    /// Scales the scene (and the ground's height with it where `with_height`) by the one of
    /// `candidates` that lowers the cost most below `cost`, if any; returns the cost after.
    fn rescale_to_best(&mut self, cost: f64, candidates: &[f64], with_height: bool) -> f64 {
        let saved = self.state();
        let unscaled = self.cost_moved_by_scale();
        let mut best = (unscaled, 1.0);
        for &s in candidates {
            self.rescale(s, with_height);
            let trial = self.cost_moved_by_scale();
            self.restore(saved.clone());
            if trial < best.0 {
                best = (trial, s);
            }
        }
        if best.1 != 1.0 {
            self.rescale(best.1, with_height);
        }
        cost - unscaled + best.0
    }

    fn rescale(&mut self, s: f64, with_height: bool) {
        self.scale_in_place(s);
        if with_height {
            self.ground.height *= s;
        }
    }

    /// Moves the scene and the ground's height together (the road factors, relative to the
    /// height, do not change: only the height's prior and the motion's factors do) to where the
    /// cost is least, from the scale that puts the height at its prior. Levenberg–Marquardt's
    /// damping, scaled by the Hessian's diagonal, all but stops along this direction: the
    /// reprojections' curvature on each of its coordinates is thousands of times the prior's
    /// on it.
    /// Returns the cost after the move (`cost`: before it).
    fn align_height(&mut self, cost: f64) -> f64 {
        let back = self.ground_prior.height / self.ground.height;
        if !back.is_finite() || back <= 0.0 || back == 1.0 {
            return cost;
        }
        let candidates = [1.0, 0.5].map(|fraction| 1.0 + (back - 1.0) * fraction);
        self.rescale_to_best(cost, &candidates, true)
    }

    /// The unknowns' values, to go back to after a rejected step.
    fn state(&self) -> (Vec<PoseState>, Ground, Vec<f64>) {
        (self.poses.clone(), self.ground, self.points.iter().map(|p| p.inverse_depth).collect())
    }

    fn restore(&mut self, (poses, ground, depths): (Vec<PoseState>, Ground, Vec<f64>)) {
        self.poses = poses;
        self.ground = ground;
        for (point, d) in self.points.iter_mut().zip(depths) {
            point.inverse_depth = d;
        }
    }

    /// Levenberg–Marquardt on the unknowns `freed` sets free, at most `max_iterations` steps
    /// (with every pose free, first the scale aligned: [`Self::align_scale`]).
    pub fn solve(&mut self, freed: Freed, max_iterations: usize) -> SolveReport {
        let layout = Layout::of(self, freed);
        let initial_cost = self.cost();
        if freed == Freed::All {
            self.align_scale();
        }
        let mut cost = initial_cost;
        let mut lambda = 1e-4;
        let mut iterations = 0;
        while iterations < max_iterations && layout.size > 0 {
            iterations += 1;
            let linear = self.linearise(&layout);
            let mut improved = false;
            for _ in 0..8 {
                let Some((reduced, points)) = solve_damped(&linear, &layout, lambda) else {
                    lambda *= 10.0;
                    continue;
                };
                let saved = self.state();
                self.apply(&layout, &reduced, &points);
                let trial_cost = self.cost();
                if trial_cost.is_finite() && trial_cost < cost {
                    let gain = (cost - trial_cost) / cost.max(1e-12);
                    cost = trial_cost;
                    if layout.ground.is_some() {
                        cost = self.align_height(cost);
                    }
                    lambda = (lambda / 3.0).max(1e-7);
                    improved = gain > 1e-7;
                    break;
                }
                self.restore(saved);
                lambda *= 4.0;
            }
            if !improved {
                break;
            }
        }
        SolveReport { initial_cost, final_cost: cost, iterations }
    }

    /// Covariance of the unknowns `freed` sets free but the points (which are marginalised) at
    /// the current state, in the order of the unknowns: 6 per freed pose (v, ω), then the
    /// ground's (two tangent angles, height, forward's angle about up) when it is solved. `None`
    /// where it is singular or nothing is free.
    pub fn covariance(&self, freed: Freed) -> Option<DMatrix<f64>> {
        let layout = Layout::of(self, freed);
        (layout.size > 0).then(|| marginal_covariance(&self.linearise(&layout), &layout)).flatten()
    }
}

/// Adds one factor's whitened residual `r`, its Jacobians on reduced unknowns and on the point's
/// inverse depth `j_rho`, with robust weight `w`.
#[allow(clippy::too_many_arguments)]
fn accumulate(
    h: &mut DMatrix<f64>,
    g: &mut DVector<f64>,
    block: &mut PointBlock,
    layout: &Layout,
    jacobians: &[SmallJacobian],
    r: &[f64],
    j_rho: &[f64],
    w: f64,
) {
    let rows = r.len();
    for ja in jacobians {
        for jb in jacobians.iter().filter(|jb| ja.offset <= jb.offset) {
            add_block(h, ja.offset, jb.offset, ja.values(), jb.values(), rows, w);
        }
        add_gradient(g, ja.offset, ja.values(), r, w);
        if layout.points_free {
            let n = ja.len / rows;
            let mut coupling = [0.0; 6];
            for (i, c) in coupling.iter_mut().enumerate().take(n) {
                *c = w * (0..rows).map(|k| ja.values[k * n + i] * j_rho[k]).sum::<f64>();
            }
            block.couple(ja.offset, &coupling[..n]);
        }
    }
    if layout.points_free {
        block.hpp += w * j_rho.iter().map(|v| v * v).sum::<f64>();
        block.gp += w * j_rho.iter().zip(r).map(|(a, b)| a * b).sum::<f64>();
    }
}

/// Adds a factor on poses only — its 6-vector whitened residual of the poses at `indices`,
/// `residual` — linearised by central differences on the free ones.
fn add_pose_factor(
    layout: &Layout,
    h: &mut DMatrix<f64>,
    g: &mut DVector<f64>,
    indices: &[usize],
    poses: &[PoseState],
    residual: impl Fn(&[PoseState]) -> Vector6<f64>,
) {
    const STEP: f64 = 1e-6;
    if indices.iter().all(|k| layout.pose(*k).is_none()) {
        return;
    }
    let base: Vec<PoseState> = indices.iter().map(|k| poses[*k]).collect();
    let r = residual(&base);
    let mut jacobians = Vec::with_capacity(indices.len());
    for (slot, k) in indices.iter().enumerate() {
        let Some(offset) = layout.pose(*k) else { continue };
        let mut j = DMatrix::zeros(6, 6);
        for d in 0..6 {
            let mut delta = Vector6::zeros();
            delta[d] = STEP;
            let (mut plus, mut minus) = (base.clone(), base.clone());
            plus[slot] = base[slot].retract(&delta);
            minus[slot] = base[slot].retract(&(-delta));
            j.set_column(d, &((residual(&plus) - residual(&minus)) / (2.0 * STEP)));
        }
        let values: Vec<f64> =
            (0..6).flat_map(|row| (0..6).map(move |col| (row, col))).map(|(row, col)| j[(row, col)]).collect();
        jacobians.push(BlockJacobian { offset, values });
    }
    for ja in &jacobians {
        for jb in jacobians.iter().filter(|jb| ja.offset <= jb.offset) {
            add_block(h, ja.offset, jb.offset, &ja.values, &jb.values, 6, 1.0);
        }
        add_gradient(g, ja.offset, &ja.values, r.as_slice(), 1.0);
    }
}

/// The 2×6 Jacobian `[a | b]`, row-major.
fn row_major(a: &Matrix2x3<f64>, b: &Matrix2x3<f64>) -> [f64; 12] {
    let mut out = [0.0; 12];
    for row in 0..2 {
        for col in 0..3 {
            out[row * 6 + col] = a[(row, col)];
            out[row * 6 + 3 + col] = b[(row, col)];
        }
    }
    out
}

/// A point's own block, damped, never zero (a point seen without parallax is then held).
fn damped_hpp(block: &PointBlock, lambda: f64) -> f64 {
    block.hpp * (1.0 + lambda) + 1e-9
}

/// The reduced system after eliminating the points: `(S, b)` with `S Δ = b`.
fn reduced_system(linear: &Linear, layout: &Layout, lambda: f64) -> (DMatrix<f64>, DVector<f64>) {
    let mut s = linear.h.clone();
    let mut b = -&linear.g;
    for i in 0..layout.size {
        s[(i, i)] += lambda * linear.h[(i, i)] + 1e-12;
    }
    if layout.points_free {
        // Each point's Schur complement, in chunks of a fixed size summed in order.
        let n = s.nrows();
        let parts: Vec<(DMatrix<f64>, DVector<f64>)> = linear
            .points
            .par_chunks(POINTS_PER_TASK)
            .map(|blocks| {
                let mut eliminated = DMatrix::zeros(n, n);
                let mut moved = DVector::zeros(n);
                let mut scaled = Vec::new();
                for block in blocks.iter().flatten() {
                    eliminate_point(block, lambda, &mut eliminated, &mut moved, &mut scaled);
                }
                (eliminated, moved)
            })
            .collect();
        let mut eliminated = DMatrix::zeros(n, n);
        for (part, moved) in parts {
            eliminated += part;
            b += moved;
        }
        // Only the blocks on and above the diagonal were summed: the rest is their mirror.
        for col in 0..n {
            for row in col + 1..n {
                eliminated[(row, col)] = eliminated[(col, row)];
            }
        }
        s -= eliminated;
    }
    (s, b)
}

/// Adds a point's share of the Schur complement: its couplings' outer product over its own
/// (damped) block to `eliminated` (the blocks on and above the diagonal only: it is symmetric),
/// and its gradient carried onto the reduced unknowns to `moved`.
fn eliminate_point(
    block: &PointBlock,
    lambda: f64,
    eliminated: &mut DMatrix<f64>,
    moved: &mut DVector<f64>,
    scaled: &mut Vec<[f64; 6]>,
) {
    let hpp = damped_hpp(block, lambda);
    let n = eliminated.nrows();
    // Each coupling over the point's block, divided once (not once per pair of couplings).
    scaled.clear();
    scaled.extend(block.couplings.iter().map(|c| c.values.map(|v| v / hpp)));
    let data = eliminated.as_mut_slice();
    for ca in &block.couplings {
        for i in 0..ca.len {
            moved[ca.offset + i] += ca.values[i] * block.gp / hpp;
        }
        for (cb, over) in block.couplings.iter().zip(scaled.iter()).filter(|(cb, _)| cb.offset >= ca.offset) {
            for (j, scaled) in over.iter().enumerate().take(cb.len) {
                let start = (cb.offset + j) * n + ca.offset;
                // A pose's 6 unknowns, most of the couplings, with the length known here.
                match ca.len {
                    6 => add_scaled(&mut data[start..start + 6], &ca.values, *scaled),
                    len => add_scaled(&mut data[start..start + len], &ca.values[..len], *scaled),
                }
            }
        }
    }
}

/// `entries += values · scale`, element by element.
#[inline(always)]
fn add_scaled(entries: &mut [f64], values: &[f64], scale: f64) {
    for (entry, a) in entries.iter_mut().zip(values) {
        *entry += a * scale;
    }
}

/// The damped step: the reduced unknowns' and each point's.
fn solve_damped(linear: &Linear, layout: &Layout, lambda: f64) -> Option<(DVector<f64>, Vec<f64>)> {
    let (s, b) = reduced_system(linear, layout, lambda);
    let reduced = s.cholesky()?.solve(&b);
    if reduced.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let points = linear
        .points
        .iter()
        .map(|block| match (block, layout.points_free) {
            (Some(block), true) => {
                let coupled: f64 = block
                    .couplings
                    .iter()
                    .map(|c| (0..c.len).map(|i| c.values[i] * reduced[c.offset + i]).sum::<f64>())
                    .sum();
                (-block.gp - coupled) / damped_hpp(block, lambda)
            }
            _ => 0.0,
        })
        .collect();
    Some((reduced, points))
}

/// The covariance of the reduced unknowns: the inverse of the undamped reduced system.
fn marginal_covariance(linear: &Linear, layout: &Layout) -> Option<DMatrix<f64>> {
    let (s, _) = reduced_system(linear, layout, 0.0);
    let inverse = s.cholesky()?.inverse();
    inverse.iter().all(|v| v.is_finite()).then_some(inverse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rng::SplitMix64;

    const K: Intrinsics = Intrinsics { fx: 300.0, fy: 300.0, cx: 160.0, cy: 96.0 };

    fn noise() -> Noise {
        Noise {
            pixel_sigma: 0.5,
            road_sigma: 0.05,
            height_sigma: 0.03,
            up_sigma_rad: 0.03,
            acceleration_sigma: 3.0,
            angular_acceleration_sigma: 1.0,
            kernel: 2.0,
            relative_gate_chi2: 11.34,
            travel_sigma_rad: None,
            sideways: None,
            forward_sigma_rad: 0.03,
            depth_sigma_per_m2: 0.0016,
        }
    }

    /// A camera 1.5 m above flat ground driving 1 m a keyframe along its optical axis, turning
    /// a little, with road points and points on walls either side; sightings exact.
    fn drive(keyframes: usize) -> (Problem, Vec<PoseState>, Vec<f64>) {
        let up = Vector3::new(0.0, -1.0, 0.0);
        let mut rng = SplitMix64::new(7);
        // The same step every keyframe (constant body velocity: the motion factors are zero).
        let step = PoseState {
            rotation: Rotation3::from_axis_angle(&Vector3::y_axis(), 0.01).into_inner(),
            translation: Vector3::new(0.02, 0.0, 1.0),
        };
        let poses: Vec<PoseState> =
            std::iter::successors(Some(PoseState::identity()), |p| Some(p.compose(&step))).take(keyframes).collect();
        let mut points = Vec::new();
        let mut depths = Vec::new();
        while points.len() < 120 {
            let road = points.len() % 2 == 0;
            let world = if road {
                Vector3::new(rng.unit() * 8.0 - 4.0, 1.5, 4.0 + rng.unit() * 20.0)
            } else {
                let side = if rng.unit() < 0.5 { -6.0 } else { 6.0 };
                Vector3::new(side, rng.unit() * 4.0 - 3.0, 4.0 + rng.unit() * 25.0)
            };
            let host = rng.below(keyframes / 2);
            let x_host = poses[host].to_camera(&world);
            let Some(host_pixel) = K.project(&x_host) else { continue };
            let sightings: Vec<Sighting> = (host + 1..keyframes)
                .filter_map(|k| K.project(&poses[k].to_camera(&world)).map(|pixel| Sighting { keyframe: k, pixel }))
                .collect();
            if sightings.len() < 2 {
                continue;
            }
            depths.push(1.0 / x_host.z);
            points.push(Point {
                host,
                bearing: K.bearing(&host_pixel),
                host_pixel,
                inverse_depth: 1.0 / x_host.z,
                sightings,
                measured_depth: None,
                may_be_road: road,
            });
        }
        let ground = Ground::new(up, 1.5, Vector3::z());
        let problem = Problem {
            poses: poses.clone(),
            dt_s: vec![0.1; keyframes],
            fixed: 1,
            ground,
            ground_prior: ground,
            points,
            intrinsics: K,
            noise: noise(),
            motion_prior: true,
            solve_ground: true,
            relative: Vec::new(),
            length_anchor: None,
        };
        (problem, poses, depths)
    }

    #[test]
    fn a_perturbed_window_returns_to_the_truth_at_its_metric_scale() {
        let (mut problem, truth, depths) = drive(6);
        // Every pose but the held first off by 0.3 m and 1°, the scale 20 % long, depths 30 % off.
        for (i, pose) in problem.poses.iter_mut().enumerate().skip(1) {
            let mut p = *pose;
            p.translation *= 1.2;
            *pose = p.retract(&Vector6::new(0.3, -0.1, 0.2, 0.01, -0.017, 0.01 * (i % 2) as f64));
        }
        for point in &mut problem.points {
            point.inverse_depth *= 0.7;
        }
        let report = problem.solve(Freed::All, 30);
        assert!(
            report.final_cost < 1e-6 * report.initial_cost.max(1.0),
            "{} of {}",
            report.final_cost,
            report.initial_cost
        );
        for (solved, true_pose) in problem.poses.iter().zip(&truth) {
            assert!((solved.translation - true_pose.translation).norm() < 1e-3, "{solved:?} vs {true_pose:?}");
            assert!((solved.rotation - true_pose.rotation).norm() < 1e-5);
        }
        for (point, depth) in problem.points.iter().zip(&depths) {
            assert!((point.inverse_depth / depth - 1.0).abs() < 1e-4);
        }
        assert!((problem.ground.height - 1.5).abs() < 1e-5);
        // 6 × 5 pose unknowns and the ground's 4, positive definite.
        let cov = problem.covariance(Freed::All).expect("observable");
        assert_eq!(cov.nrows(), 6 * 5 + GROUND_UNKNOWNS);
        assert!(cov.symmetric_eigenvalues().iter().all(|e| *e > 0.0));
    }

    #[test]
    fn the_road_sets_the_scale_even_against_a_wrong_motion_history() {
        // Only road factors and the height prior tell the scale: halve everything and it returns.
        let (mut problem, truth, _) = drive(5);
        problem.motion_prior = false;
        for pose in problem.poses.iter_mut() {
            pose.translation *= 0.5;
        }
        for point in &mut problem.points {
            point.inverse_depth *= 2.0;
        }
        problem.solve(Freed::All, 40);
        let last = truth.len() - 1;
        let ratio = problem.poses[last].translation.norm() / truth[last].translation.norm();
        assert!((ratio - 1.0).abs() < 1e-4, "{ratio}");
    }

    #[test]
    fn a_car_in_the_road_does_not_move_the_scale() {
        // A fifth of the road points lie 1 m above the road (the back of a car): the kernel
        // down-weights them and the scale stays within 1 %.
        let (mut problem, truth, _) = drive(6);
        let mut raised = 0;
        for point in problem.points.iter_mut().filter(|p| p.may_be_road).step_by(5) {
            // Same rays, a point 1 m higher: closer along the ray by the ratio of heights.
            point.inverse_depth *= 1.5 / 0.5;
            raised += 1;
        }
        assert!(raised >= 10);
        // Their sightings are regenerated from the raised position, so they are consistent
        // points of a car, not noise.
        let poses = problem.poses.clone();
        for point in problem.points.iter_mut() {
            let world = poses[point.host].to_world(&point.in_host());
            for s in &mut point.sightings {
                if let Some(p) = K.project(&poses[s.keyframe].to_camera(&world)) {
                    s.pixel = p;
                }
            }
        }
        for pose in problem.poses.iter_mut().skip(1) {
            pose.translation *= 1.1;
        }
        problem.solve(Freed::All, 40);
        let last = truth.len() - 1;
        let ratio = problem.poses[last].translation.norm() / truth[last].translation.norm();
        assert!((ratio - 1.0).abs() < 0.01, "{ratio}");
    }

    /// Relative poses between consecutive keyframes of `truth`, their translations `length`
    /// times the truth's, with standard deviations `sigma_m` (translation) and `sigma_rad`.
    fn measured_steps(truth: &[PoseState], sigma_m: f64, sigma_rad: f64, length: f64) -> Vec<RelativePose> {
        let (st, sr) = (sigma_m * sigma_m, sigma_rad * sigma_rad);
        let covariance = Matrix6::from_diagonal(&Vector6::new(st, st, st, sr, sr, sr));
        (1..truth.len())
            .map(|k| {
                let mut step = truth[k - 1].between(&truth[k]);
                step.translation *= length;
                RelativePose::new(k - 1, k, step, &covariance).expect("positive definite")
            })
            .collect()
    }

    #[test]
    fn measured_steps_set_the_scale_where_no_road_is_seen() {
        // No road factors, no motion prior: only the measured steps say how long the window is.
        let (mut problem, truth, _) = drive(5);
        problem.motion_prior = false;
        for point in &mut problem.points {
            point.may_be_road = false;
            point.inverse_depth *= 2.0;
        }
        for pose in problem.poses.iter_mut() {
            pose.translation *= 0.5;
        }
        problem.relative = measured_steps(&truth, 0.05, 0.002, 1.0);
        problem.solve(Freed::All, 40);
        let last = truth.len() - 1;
        let ratio = problem.poses[last].translation.norm() / truth[last].translation.norm();
        assert!((ratio - 1.0).abs() < 1e-3, "{ratio}");
    }

    #[test]
    fn rescaling_the_scene_leaves_the_reprojections_as_they_are() {
        // The scale search compares costs without the reprojections: they must not move.
        let (mut problem, _, depths) = drive(6);
        for (i, (point, depth)) in problem.points.iter_mut().zip(&depths).enumerate() {
            point.inverse_depth *= 1.0 + 0.01 * (i % 7) as f64;
            point.measured_depth = (i % 3 == 0).then(|| 1.1 / depth);
        }
        problem.poses[3].translation.x += 0.2;
        let reprojections = |p: &Problem| p.cost() - p.cost_moved_by_scale();
        let before = reprojections(&problem);
        assert!(before > 1.0, "{before}");
        let moved = problem.cost_moved_by_scale();
        problem.scale_in_place(1.3);
        assert!((reprojections(&problem) - before).abs() < 1e-9 * before, "{before} -> {}", reprojections(&problem));
        assert!((problem.cost_moved_by_scale() - moved).abs() > 1e-6, "the scale moved no other factor");
    }

    #[test]
    fn measured_depths_set_the_scale_where_no_ground_is_seen() {
        // A hand-held camera: no ground plane, no road factors, no motion prior; the window
        // started at half its scale. Every second point has its depth measured, one in ten of
        // those a wrong reading (an edge's), which the kernel takes.
        let (mut problem, truth, depths) = drive(5);
        problem.motion_prior = false;
        problem.solve_ground = false;
        for (i, (point, depth)) in problem.points.iter_mut().zip(&depths).enumerate() {
            point.may_be_road = false;
            point.inverse_depth *= 2.0;
            if i % 2 == 0 {
                let wrong = if i % 20 == 0 { 3.0 } else { 1.0 };
                point.measured_depth = Some(wrong / depth);
            }
        }
        for pose in problem.poses.iter_mut() {
            pose.translation *= 0.5;
        }
        problem.solve(Freed::All, 40);
        let last = truth.len() - 1;
        let ratio = problem.poses[last].translation.norm() / truth[last].translation.norm();
        assert!((ratio - 1.0).abs() < 5e-3, "{ratio}");
        assert!(problem.depth_inliers() >= 50, "{}", problem.depth_inliers());
    }

    #[test]
    fn an_overconfident_wrong_step_does_not_drag_the_window() {
        // Every measured step 30 % long and claiming 2 cm: 15 sigma off the road's scale, so the
        // χ² gate's kernel leaves the road in charge (within 2 %); all are reported outside it.
        let (mut problem, truth, _) = drive(6);
        problem.relative = measured_steps(&truth, 0.02, 0.002, 1.3);
        problem.solve(Freed::All, 40);
        let last = truth.len() - 1;
        let ratio = problem.poses[last].translation.norm() / truth[last].translation.norm();
        assert!((ratio - 1.0).abs() < 0.02, "{ratio}");
        assert_eq!(problem.relative_within_gate(), 0);
        // The same steps at their true length all pass the gate.
        problem.relative = measured_steps(&truth, 0.02, 0.002, 1.0);
        assert_eq!(problem.relative_within_gate(), problem.relative.len());
    }

    #[test]
    fn tracking_against_the_window_recovers_the_newest_pose() {
        let (mut problem, truth, _) = drive(5);
        let last = truth.len() - 1;
        problem.poses[last] = problem.poses[last].retract(&Vector6::new(0.4, 0.1, -0.5, 0.02, 0.03, -0.01));
        problem.solve(Freed::NewestPoseAndPoints, 20);
        assert!((problem.poses[last].translation - truth[last].translation).norm() < 1e-4);
        for (solved, true_pose) in problem.poses.iter().zip(&truth).take(last) {
            assert_eq!(solved, true_pose);
        }
    }

    #[test]
    fn tracking_a_frame_frees_the_depths_nothing_had_measured() {
        // The walls' points at 20 m, as where they were first seen while the camera turned on
        // the spot (no parallax yet); the road's at their plane depths. The frame's pose comes
        // out right, and the walls' depths with it, from their sightings across the window.
        let (mut problem, truth, depths) = drive(5);
        for point in problem.points.iter_mut().filter(|p| !p.may_be_road) {
            point.inverse_depth = 0.05;
        }
        let last = truth.len() - 1;
        problem.poses[last] = problem.poses[last].retract(&Vector6::new(0.3, 0.1, -0.4, 0.02, 0.03, -0.01));
        problem.solve(Freed::NewestPoseAndPoints, 20);
        let error = (problem.poses[last].translation - truth[last].translation).norm();
        assert!(error < 0.01, "the frame {error} m off");
        let worst_wall = problem
            .points
            .iter()
            .zip(&depths)
            .filter(|(p, _)| !p.may_be_road)
            .map(|(p, d)| (p.inverse_depth / d - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(worst_wall < 0.01, "a wall's inverse depth {worst_wall} off");
    }

    #[test]
    fn a_wheeled_platforms_steps_are_held_in_the_ground_plane() {
        // Tracks weak (20 px): the travel factors (each step in the ground plane up to 0.42°)
        // measure how far each step leaves the road, so the height of the pose one step from
        // the held one is known better; across the road, where they say nothing, its σ is
        // unchanged.
        let sigmas = |travel: Option<f64>| {
            let (mut problem, truth, _) = drive(6);
            problem.noise.pixel_sigma = 20.0;
            problem.noise.travel_sigma_rad = travel;
            problem.solve(Freed::All, 20);
            let covariance = problem.covariance(Freed::All).expect("a covariance");
            assert_eq!(covariance.nrows(), 6 * (truth.len() - 1) + GROUND_UNKNOWNS);
            (covariance[(1, 1)].sqrt(), covariance[(0, 0)].sqrt())
        };
        let (vertical_free, lateral_free) = sigmas(None);
        let (vertical_held, lateral_held) = sigmas(Some(0.42f64.to_radians()));
        assert!(vertical_held < 0.5 * vertical_free, "{vertical_held} vs {vertical_free}");
        assert!((lateral_held - lateral_free).abs() < 0.05 * lateral_free, "{lateral_held} vs {lateral_free}");
    }

    /// The [`Sideways`] noise of a car ([`crate::core::platform::Platform::sideways`]).
    fn car_sideways() -> Sideways {
        crate::core::platform::Platform::Car.sideways().expect("a car is wheeled")
    }

    #[test]
    fn a_wheeled_platforms_steps_do_not_go_sideways() {
        // Tracks weak (20 px): the sideways factors (each step along the heading half-way
        // through its turn) hold the pose one step from the held one across the road; its
        // height, which they say nothing of, is as free as without them.
        let sigmas = |sideways: Option<Sideways>| {
            let (mut problem, _, _) = drive(6);
            problem.noise.pixel_sigma = 20.0;
            problem.noise.sideways = sideways;
            problem.solve(Freed::All, 20);
            let covariance = problem.covariance(Freed::All).expect("a covariance");
            (covariance[(0, 0)].sqrt(), covariance[(1, 1)].sqrt())
        };
        let (lateral_free, vertical_free) = sigmas(None);
        let (lateral_held, vertical_held) = sigmas(Some(car_sideways()));
        assert!(lateral_held < 0.6 * lateral_free, "{lateral_held} vs {lateral_free}");
        assert!((vertical_held - vertical_free).abs() < 0.05 * vertical_free, "{vertical_held} vs {vertical_free}");
    }

    #[test]
    fn the_sideways_factors_find_the_mounts_yaw_instead_of_bending_the_steps() {
        // The drive's steps point 0.86° off the optical axis from their mid-step heading: a
        // camera yawed on its mount. Declared straight (forward along z), the window solves the
        // forward direction to the steps' and leaves the steps where the tracks put them.
        let (mut problem, truth, _) = drive(8);
        problem.noise.sideways = Some(car_sideways());
        let step = truth[0].between(&truth[1]);
        let up = problem.ground.up;
        let turn = up.dot(&Rotation3::from_matrix_unchecked(step.rotation).scaled_axis());
        let heading = Rotation3::new(up * (-turn / 2.0)) * step.translation;
        let mount_yaw = Ground::new(up, 1.5, heading).yaw_from(&Vector3::z());
        assert!(mount_yaw.abs() > 0.01, "the drive's mount is yawed: {mount_yaw}");
        problem.solve(Freed::All, 20);
        let solved = problem.ground.yaw_from(&Vector3::z());
        assert!((solved - mount_yaw).abs() < 1e-3, "forward {solved} rad, the steps' {mount_yaw}");
        for (solved, true_pose) in problem.poses.iter().zip(&truth) {
            assert!((solved.translation - true_pose.translation).norm() < 1e-3);
        }
    }

    #[test]
    fn every_gradient_matches_finite_differences() {
        // Away from the truth (kernel weights below 1, the motion factors on): the gradient of
        // every unknown — poses, ground, inverse depths — against the cost's central difference
        // (the cost is Σ ρ(‖r‖²), whose gradient is 2 Σ w Jᵀ r).
        let (mut problem, truth, _) = drive(4);
        problem.poses[2] = problem.poses[2].retract(&Vector6::new(0.05, 0.02, -0.06, 0.002, 0.003, -0.002));
        problem.poses[3] = problem.poses[3].retract(&Vector6::new(-0.04, 0.01, 0.08, -0.001, 0.002, 0.001));
        let up = (problem.ground.up + Vector3::new(0.01, 0.0, 0.02)).normalize();
        problem.ground = Ground::new(up, 1.4, Vector3::new(0.03, 0.0, 1.0));
        for (i, point) in problem.points.iter_mut().enumerate() {
            point.inverse_depth *= 1.0 + 0.05 * ((i % 5) as f64 - 2.0);
        }
        // Two measured relative poses, one far enough off for its kernel to bite.
        problem.relative = measured_steps(&truth, 0.05, 0.002, 1.0);
        problem.relative[1].measured.translation *= 1.3;
        // The travel and sideways factors on, the perturbed steps out of the ground plane and off
        // its forward direction; every third point with a measured depth 3 % off its own.
        problem.noise.travel_sigma_rad = Some(0.01);
        problem.noise.sideways = Some(car_sideways());
        for point in problem.points.iter_mut().step_by(3) {
            point.measured_depth = Some(1.03 / point.inverse_depth);
        }
        let layout = Layout::of(&problem, Freed::All);
        let linear = problem.linearise(&layout);
        let h = 1e-6;
        let check = |numeric: f64, analytic: f64, what: &str| {
            assert!((numeric - analytic).abs() < 1e-4 * (1.0 + analytic.abs()), "{what}: {numeric} vs {analytic}");
        };
        for pose in 1..problem.poses.len() {
            for d in 0..6 {
                let mut delta = Vector6::zeros();
                delta[d] = h;
                let (mut plus, mut minus) = (problem.clone(), problem.clone());
                plus.poses[pose] = problem.poses[pose].retract(&delta);
                minus.poses[pose] = problem.poses[pose].retract(&(-delta));
                let analytic = 2.0 * linear.g[layout.pose(pose).unwrap() + d];
                check((plus.cost() - minus.cost()) / (2.0 * h), analytic, &format!("pose {pose} axis {d}"));
            }
        }
        let ground = layout.ground.unwrap();
        for d in 0..GROUND_UNKNOWNS {
            let (mut plus, mut minus) = (problem.clone(), problem.clone());
            let mut delta = DVector::zeros(layout.size);
            delta[ground + d] = h;
            plus.apply(&layout, &delta, &vec![0.0; problem.points.len()]);
            minus.apply(&layout, &(-delta), &vec![0.0; problem.points.len()]);
            check((plus.cost() - minus.cost()) / (2.0 * h), 2.0 * linear.g[ground + d], &format!("ground {d}"));
        }
        for (i, block) in linear.points.iter().enumerate().step_by(7) {
            let block = block.as_ref().unwrap();
            let (mut plus, mut minus) = (problem.clone(), problem.clone());
            plus.points[i].inverse_depth += h;
            minus.points[i].inverse_depth -= h;
            check((plus.cost() - minus.cost()) / (2.0 * h), 2.0 * block.gp, &format!("point {i}"));
        }
    }
}
