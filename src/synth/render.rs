//! Ray casting of a [`World`] through a pinhole camera: grey image and exact depth.

use nalgebra::{Point3, Rotation3, Vector3};
use rayon::prelude::*;

use super::noise::{fbm2, hash3};
use super::world::{SceneBox, World};
use crate::core::camera::PinholeCamera;
use crate::core::frame::{DepthImage, GrayImage};
use crate::core::geometry::Pose3;

/// Photometric settings of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// Multiplies the scene radiance.
    pub gain: f32,
    /// Standard deviation of additive sensor noise, grey levels.
    pub noise_sigma: f32,
    /// Seed of the noise of this frame.
    pub noise_seed: u64,
}

/// A rendered view.
#[derive(Debug, Clone)]
pub struct View {
    /// The image.
    pub image: GrayImage,
    /// Depth along the optical axis, metres; NaN for the sky.
    pub depth: DepthImage,
}

/// Largest distance rendered, metres (farther is sky).
pub const FAR: f64 = 400.0;

struct LocalBox<'a> {
    b: &'a SceneBox,
    rot_inv: Rotation3<f64>,
    centre: Vector3<f64>,
}

/// Nearest hit of a ray with a box: (distance, face, face coordinates u, v).
fn hit_box(lb: &LocalBox, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, usize, f64, f64)> {
    let lo = lb.rot_inv * (o - lb.centre);
    let ld = lb.rot_inv * d;
    let h = lb.b.half;
    let (mut tmin, mut tmax, mut axis) = (0.0f64, f64::INFINITY, 0usize);
    let mut sign = 1.0;
    for k in 0..3 {
        if ld[k].abs() < 1e-12 {
            if lo[k].abs() > h[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / ld[k];
        let (mut t0, mut t1) = ((-h[k] - lo[k]) * inv, (h[k] - lo[k]) * inv);
        let mut s = -1.0;
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
            s = 1.0;
        }
        if t0 > tmin {
            tmin = t0;
            axis = k;
            sign = s;
        }
        tmax = tmax.min(t1);
        if tmin > tmax {
            return None;
        }
    }
    if tmin <= 1e-6 {
        return None; // inside or behind
    }
    let p = lo + ld * tmin;
    let face = axis * 2 + usize::from(sign > 0.0);
    let (u, v) = match axis {
        0 => (p.y + h.y, p.z + h.z),
        1 => (p.x + h.x, p.z + h.z),
        _ => (p.x + h.x, p.y + h.y),
    };
    Some((tmin, face, u, v))
}

fn face_normal_local(face: usize) -> Vector3<f64> {
    let s = if face.is_multiple_of(2) { -1.0 } else { 1.0 };
    match face / 2 {
        0 => Vector3::new(s, 0.0, 0.0),
        1 => Vector3::new(0.0, s, 0.0),
        _ => Vector3::new(0.0, 0.0, s),
    }
}

fn gaussian(seed: u64, i: u64) -> f32 {
    let u1 = hash3(i as i64, 1, 2, seed).max(1e-7);
    let u2 = hash3(i as i64, 3, 4, seed);
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Renders the view of `world`, with `vehicles` (moving objects at this instant) in it, from a
/// camera at `world_from_camera` (optical frame).
pub fn render(
    world: &World,
    vehicles: &[SceneBox],
    camera: &PinholeCamera,
    world_from_camera: &Pose3,
    exposure: &Exposure,
) -> View {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let o = world_from_camera.translation.vector;
    let rot = world_from_camera.rotation;
    let forward = rot * Vector3::z();
    let locals: Vec<LocalBox> = world
        .boxes
        .iter()
        .chain(vehicles)
        .filter(|b| {
            let c = Vector3::new(b.centre.x, b.centre.y, b.centre.z + b.half.z);
            let to = c - o;
            let r = b.half.norm();
            to.norm() < 200.0 + r && (to.dot(&forward) > -r)
        })
        .map(|b| LocalBox {
            b,
            rot_inv: Rotation3::from_axis_angle(&Vector3::z_axis(), -b.yaw),
            centre: Vector3::new(b.centre.x, b.centre.y, b.centre.z + b.half.z),
        })
        .collect();
    let ground_shade = 0.55 + 0.45 * world.sun.z.max(0.0) as f32;
    let mut pixels = vec![0u8; w * h];
    let mut depth = vec![f32::NAN; w * h];
    pixels.par_chunks_mut(w).zip(depth.par_chunks_mut(w)).enumerate().for_each(|(y, (prow, drow))| {
        for x in 0..w {
            let ray_cam = Vector3::new((x as f64 - camera.cx) / camera.fx, (y as f64 - camera.cy) / camera.fy, 1.0);
            let d = rot * ray_cam;
            let mut best_t = FAR;
            let mut albedo = None;
            if d.z < -1e-9 {
                let t = -o.z / d.z;
                if t > 0.0 && t < best_t {
                    let p = o + d * t;
                    best_t = t;
                    albedo = Some(world.ground_albedo(p.x, p.y) * ground_shade);
                }
            }
            for lb in &locals {
                if let Some((t, face, u, v)) = hit_box(lb, &o, &d) {
                    if t < best_t {
                        best_t = t;
                        let n = Rotation3::from_axis_angle(&Vector3::z_axis(), lb.b.yaw) * face_normal_local(face);
                        let shade = 0.5 + 0.5 * n.dot(&world.sun).max(0.0) as f32;
                        albedo = Some(world.box_albedo(lb.b, face, u, v) * shade);
                    }
                }
            }
            let radiance = match albedo {
                Some(a) => {
                    drow[x] = best_t as f32; // ray_cam has z = 1: t is the optical depth
                    a
                }
                None => {
                    let elevation = (d.z / d.norm()).max(0.0) as f32;
                    let cloud = fbm2(d.x / d.z.abs().max(0.05), d.y / d.z.abs().max(0.05), 1.5, 4, world.seed ^ 9);
                    150.0 + 70.0 * elevation + 30.0 * cloud
                }
            };
            let noise = if exposure.noise_sigma > 0.0 {
                exposure.noise_sigma * gaussian(exposure.noise_seed, (y * w + x) as u64)
            } else {
                0.0
            };
            prow[x] = (radiance * exposure.gain + noise).round().clamp(0.0, 255.0) as u8;
        }
    });
    View {
        image: GrayImage { width: camera.width, height: camera.height, pixels },
        depth: DepthImage { width: camera.width, height: camera.height, metres: depth },
    }
}

/// Projects a point in the optical frame; `None` behind the camera.
pub fn project(camera: &PinholeCamera, p: &Point3<f64>) -> Option<(f64, f64)> {
    (p.z > 1e-6).then(|| (camera.fx * p.x / p.z + camera.cx, camera.fy * p.y / p.z + camera.cy))
}
