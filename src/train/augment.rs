//! Augmentation of a training pair: random crop (scale 0.75–1) resized back to the grid with the
//! intrinsics updated, horizontal flip with the pose mirrored, and a perturbed road-plane prior
//! (the mount is never known exactly at run time).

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
}

impl Augmentation {
    /// Training defaults.
    pub const TRAIN: Augmentation =
        Augmentation { min_crop_scale: 0.75, flip: true, plane_tilt_sigma: 0.02, height_sigma: 0.03 };
    /// None (validation): the prior is the true mount.
    pub const NONE: Augmentation =
        Augmentation { min_crop_scale: 1.0, flip: false, plane_tilt_sigma: 0.0, height_sigma: 0.0 };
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
        let aug = Augmentation { min_crop_scale: 1.0, flip: true, plane_tilt_sigma: 0.0, height_sigma: 0.0 };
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
}
