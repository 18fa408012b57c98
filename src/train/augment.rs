//! Augmentation of a training pair: random crop (scale 0.75–1) resized back to the grid with the
//! intrinsics updated, horizontal flip with the pose mirrored, a perturbed road-plane prior
//! (the mount is never known exactly at run time), and the depth of everything off the road
//! rescaled (its distance is unknown to the network, so its flow must not set the scale).

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::dataset::PairRecord;
use crate::geometry::rng::SplitMix64;
use crate::model::input::{road_plane_depth, GridCamera, PairInput, GRID_HEIGHT, GRID_WIDTH};

/// What augmentation does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augmentation {
    /// Smallest crop scale (1 = no crop).
    pub min_crop_scale: f32,
    /// Whether to flip half of the pairs.
    pub flip: bool,
    /// σ of the pitch and roll error of the plane prior, radians.
    pub plane_tilt_sigma: f32,
    /// σ of the relative camera-height error of the plane prior.
    pub height_sigma: f32,
    /// Off-road structure: half of the pairs get the depth of every pixel that is not on the
    /// road plane multiplied by a factor drawn log-uniformly in `[1/f, f]` (the flow re-projected
    /// to match, [`rescale_structure_depth`]); 1 = off.
    pub structure_depth_factor: f32,
}

impl Augmentation {
    /// Training defaults.
    pub const TRAIN: Augmentation = Augmentation {
        min_crop_scale: 0.75,
        flip: true,
        plane_tilt_sigma: 0.02,
        height_sigma: 0.03,
        structure_depth_factor: 1.0,
    };
    /// None (validation): the prior is the true mount.
    pub const NONE: Augmentation = Augmentation {
        min_crop_scale: 1.0,
        flip: false,
        plane_tilt_sigma: 0.0,
        height_sigma: 0.0,
        structure_depth_factor: 1.0,
    };
}

fn gaussian(rng: &mut SplitMix64) -> f32 {
    let (u1, u2) = (rng.unit().max(1e-12), rng.unit());
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// The network input and the targets (`R`, `t`) of `record` under `augmentation`.
pub fn prepare(
    record: &PairRecord,
    augmentation: &Augmentation,
    rng: &mut SplitMix64,
) -> (PairInput, Matrix3<f32>, Vector3<f32>) {
    let (w, h) = (GRID_WIDTH, GRID_HEIGHT);
    let n = w * h;
    let mut flow = record.flow_pixels();
    let mut camera = record.camera;
    let (mut rotation, mut translation, mut up) = (record.rotation, record.translation, record.up);

    if augmentation.structure_depth_factor > 1.0 && rng.unit() < 0.5 {
        let log_f = augmentation.structure_depth_factor.ln();
        let factor = (log_f * (2.0 * rng.unit() as f32 - 1.0)).exp();
        rescale_structure_depth(&mut flow, record, factor);
    }
    let scale = augmentation.min_crop_scale + (1.0 - augmentation.min_crop_scale) * rng.unit() as f32;
    if scale < 0.999 {
        let (cw, ch) = (w as f32 * scale, h as f32 * scale);
        let x0 = (w as f32 - cw) * rng.unit() as f32;
        let y0 = (h as f32 - ch) * rng.unit() as f32;
        let mut out = vec![0.0f32; 2 * n];
        for y in 0..h {
            for x in 0..w {
                let sx = x0 + (x as f32 + 0.5) * scale - 0.5;
                let sy = y0 + (y as f32 + 0.5) * scale - 0.5;
                out[y * w + x] = bilinear(&flow[..n], sx, sy) / scale;
                out[n + y * w + x] = bilinear(&flow[n..], sx, sy) / scale;
            }
        }
        flow = out;
        camera = GridCamera {
            fx: camera.fx / scale,
            fy: camera.fy / scale,
            cx: (camera.cx + 0.5 - x0) / scale - 0.5,
            cy: (camera.cy + 0.5 - y0) / scale - 0.5,
        };
    }
    if augmentation.flip && rng.unit() < 0.5 {
        let mut out = vec![0.0f32; 2 * n];
        for y in 0..h {
            for x in 0..w {
                out[y * w + x] = -flow[y * w + (w - 1 - x)];
                out[n + y * w + x] = flow[n + y * w + (w - 1 - x)];
            }
        }
        flow = out;
        camera = camera.mirrored();
        let m = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
        rotation = m * rotation * m;
        translation = m * translation;
        up = m * up;
    }
    let tilt = Rotation3::from_euler_angles(
        gaussian(rng) * augmentation.plane_tilt_sigma,
        0.0,
        gaussian(rng) * augmentation.plane_tilt_sigma,
    );
    let prior_up = tilt * up;
    let prior_height = record.height * (1.0 + gaussian(rng) * augmentation.height_sigma);
    let depth = road_plane_depth(&camera, &prior_up, prior_height);
    let input = PairInput { flow, depth_previous: depth.clone(), depth_current: depth, camera, dt_s: record.dt_s };
    (input, rotation, translation)
}

/// A pixel counts as on the road when its depth triangulated from the flow and the true motion is
/// within this fraction of the road plane's depth there.
const ROAD_DEPTH_TOLERANCE: f32 = 0.25;
/// Pixels whose flow carries less translational parallax than this (normalised image units,
/// about a tenth of a grid pixel) are left alone: their depth cannot be triangulated.
const MIN_PARALLAX: f32 = 1e-3;

/// Multiplies by `factor` the depth of every pixel of `record` that is not on the road plane
/// (above the horizon, or off the plane below it: buildings, cars, poles), re-projecting its flow
/// with the true motion: the scene stays rigid and consistent with the motion, the rotation's
/// flow is untouched, and only the unknown distance of the off-road structure changes. Each
/// pixel's depth is triangulated from its flow, and the flow moves by the difference of the two
/// exact projections, so its noise is kept. `flow` is `record`'s flow in grid pixels.
pub fn rescale_structure_depth(flow: &mut [f32], record: &PairRecord, factor: f32) {
    let n = GRID_WIDTH * GRID_HEIGHT;
    let camera = record.camera;
    // X_current = Rᵀ (X_previous − t).
    let rt = record.rotation.transpose();
    let b = rt * record.translation;
    let plane = road_plane_depth(&camera, &record.up, record.height);
    for y in 0..GRID_HEIGHT {
        for x in 0..GRID_WIDTH {
            let i = y * GRID_WIDTH + x;
            let ray = camera.ray(x as f32, y as f32);
            let a = rt * ray;
            let m = ((x as f32 + flow[i] - camera.cx) / camera.fx, (y as f32 + flow[n + i] - camera.cy) / camera.fy);
            // m = (Z a − b)_xy / (Z a − b)_z  ⇒  Z (m a_z − a_xy) = m b_z − b_xy, least squares.
            let c = (m.0 * a.z - a.x, m.1 * a.z - a.y);
            let d = (m.0 * b.z - b.x, m.1 * b.z - b.y);
            let cc = c.0 * c.0 + c.1 * c.1;
            if cc.sqrt() < MIN_PARALLAX {
                continue;
            }
            let depth = (c.0 * d.0 + c.1 * d.1) / cc;
            if !(depth.is_finite() && depth > 0.3) {
                continue;
            }
            if plane[i] > 0.0 && (depth - plane[i]).abs() <= ROAD_DEPTH_TOLERANCE * plane[i] {
                continue;
            }
            let project = |z: f32| {
                let q = a * z - b;
                (q.z > 0.1).then(|| (camera.fx * q.x / q.z, camera.fy * q.y / q.z))
            };
            if let (Some(before), Some(after)) = (project(depth), project(depth * factor)) {
                flow[i] += after.0 - before.0;
                flow[n + i] += after.1 - before.1;
            }
        }
    }
}

/// Bilinear sample of a grid channel, clamped at the border.
fn bilinear(channel: &[f32], x: f32, y: f32) -> f32 {
    let (w, h) = (GRID_WIDTH, GRID_HEIGHT);
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |xx: usize, yy: usize| channel[yy * w + xx];
    (at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx) * (1.0 - fy) + (at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx) * fy
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::dataset::sequence_pairs;

    #[test]
    fn flip_mirrors_the_pose_and_keeps_the_flow_consistent() {
        let record = &sequence_pairs(5, 4, &[2]).unwrap()[0];
        let mut rng = SplitMix64::new(1);
        // Find a draw that flips (flip decided after the crop draw).
        let aug = Augmentation { min_crop_scale: 1.0, flip: true, ..Augmentation::NONE };
        let (plain, r0, t0) = prepare(record, &Augmentation::NONE, &mut rng);
        let (flipped, r1, t1) = (0..20)
            .map(|_| prepare(record, &aug, &mut rng))
            .find(|(p, _, _)| p.camera != plain.camera)
            .expect("a flip within 20 draws");
        assert!((t1.x + t0.x).abs() < 1e-6 && (t1.z - t0.z).abs() < 1e-6);
        // Yaw and roll change sign, pitch stays.
        let (e0, e1) = (Rotation3::from_matrix(&r0).euler_angles(), Rotation3::from_matrix(&r1).euler_angles());
        assert!((e0.0 - e1.0).abs() < 1e-5 && (e0.1 + e1.1).abs() < 1e-5 && (e0.2 + e1.2).abs() < 1e-5);
        let n = GRID_WIDTH * GRID_HEIGHT;
        let (x, y) = (30, 70);
        assert_eq!(flipped.flow[y * GRID_WIDTH + x], -plain.flow[y * GRID_WIDTH + GRID_WIDTH - 1 - x]);
        assert_eq!(flipped.flow[n + y * GRID_WIDTH + x], plain.flow[n + y * GRID_WIDTH + GRID_WIDTH - 1 - x]);
        // The depth prior of the true plane is defined on the road.
        assert!(plain.depth_previous[(GRID_HEIGHT - 1) * GRID_WIDTH + 80] > 0.5);
    }

    /// Exact flow of a scene with `depth(x, y)` under `record`'s motion.
    fn exact_flow(record: &PairRecord, depth: &dyn Fn(usize, usize) -> f32) -> Vec<f32> {
        let n = GRID_WIDTH * GRID_HEIGHT;
        let mut flow = vec![0.0; 2 * n];
        let rt = record.rotation.transpose();
        let c = record.camera;
        for y in 0..GRID_HEIGHT {
            for x in 0..GRID_WIDTH {
                let q = rt * (c.ray(x as f32, y as f32) * depth(x, y) - record.translation);
                flow[y * GRID_WIDTH + x] = c.fx * q.x / q.z + c.cx - x as f32;
                flow[n + y * GRID_WIDTH + x] = c.fy * q.y / q.z + c.cy - y as f32;
            }
        }
        flow
    }

    #[test]
    fn off_road_depth_is_rescaled_and_the_road_is_kept() {
        let record = PairRecord {
            flow: Vec::new(),
            camera: GridCamera { fx: 100.0, fy: 100.0, cx: 79.5, cy: 47.5 },
            up: Vector3::new(0.0, -1.0, 0.0),
            height: 1.5,
            dt_s: 0.2,
            rotation: *Rotation3::from_euler_angles(0.004, 0.02, 0.001).matrix(),
            translation: Vector3::new(0.15, -0.02, 2.0),
        };
        // A wall 3 m away on the left, the road below the horizon, far structure above it.
        let scene = |wall: f32, far: f32| {
            move |x: usize, y: usize| {
                let down = (y as f32 - 47.5) / 100.0;
                if x < 40 && y < 85 {
                    wall
                } else if down > 0.0 && 1.5 / down <= 80.0 {
                    1.5 / down
                } else {
                    far
                }
            }
        };
        let mut flow = exact_flow(&record, &scene(3.0, 30.0));
        let road = flow.clone();
        rescale_structure_depth(&mut flow, &record, 2.0);
        let expected = exact_flow(&record, &scene(6.0, 60.0));
        let n = GRID_WIDTH * GRID_HEIGHT;
        // Exact up to the pixels too close to the focus of expansion to triangulate (their
        // translational flow is under a tenth of a pixel, and so is its change).
        let errors: Vec<f32> = (0..2 * n).map(|i| (flow[i] - expected[i]).abs()).collect();
        let worst = errors.iter().fold(0.0f32, |a, b| a.max(*b));
        let mean = errors.iter().sum::<f32>() / errors.len() as f32;
        assert!(worst < 0.05 && mean < 1e-3, "flow error: largest {worst}, mean {mean} grid pixels");
        // The road (x ≥ 40, below the horizon) did not move; the wall's flow did.
        let (road_pixel, wall_pixel) = (90 * GRID_WIDTH + 100, 60 * GRID_WIDTH + 10);
        assert_eq!(flow[road_pixel], road[road_pixel]);
        assert!((flow[wall_pixel] - road[wall_pixel]).abs() > 1.0, "{} vs {}", flow[wall_pixel], road[wall_pixel]);
    }
}
