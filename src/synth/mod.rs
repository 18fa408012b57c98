//! Synthetic driving sequences with exact ground truth (`openvo synth`): a procedural street
//! along a vehicle route, or a hall along a ground robot's ([`world`], [`trajectory`]), ray cast
//! ([`render`]) through any pinhole camera at any frame rate. Deterministic for a given
//! configuration and seed.

pub mod noise;
pub mod render;
pub mod trajectory;
pub mod world;

use std::path::Path;

use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

use crate::core::camera::PinholeCamera;
use crate::core::distortion::Distortion;
use crate::core::frame::{DepthImage, GrayImage};
use crate::core::geometry::{CameraMount, Pose3};
use crate::geometry::rng::SplitMix64;
use crate::priors::flow::FlowField;
use render::{project, render, Exposure, View};
use trajectory::{RobotModel, Route, VehicleModel};
use world::{Material, SceneBox, World};

/// Where the vehicle drives.
#[derive(Debug, Clone, PartialEq)]
pub enum RouteSource {
    /// The vehicle model, through a street.
    Model(VehicleModel),
    /// A ground robot's model, through a hall (see [`world::Scene::Hall`]; mount the camera
    /// low, e.g. 0.3 m).
    Robot(RobotModel),
    /// A real drive: camera poses (KITTI format) and their stamps (seconds).
    Recorded {
        /// `world_from_camera` poses.
        poses: Vec<Pose3>,
        /// Stamps, seconds.
        stamps: Vec<f64>,
    },
}

/// Everything that defines a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Seed of the world, the route model and the noise.
    pub seed: u64,
    /// Frames to render.
    pub frames: usize,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Principal point offset from the image centre, pixels.
    pub principal_offset: (f64, f64),
    /// Camera mount on the vehicle.
    pub mount: CameraMount,
    /// The route.
    pub route: RouteSource,
    /// Sensor noise, grey levels (σ).
    pub noise_sigma: f32,
    /// Exposure changes per frame (relative σ).
    pub exposure_jitter: f32,
    /// Timestamp jitter, seconds (σ).
    pub stamp_jitter_s: f64,
    /// Probability that a frame is dropped.
    pub drop_probability: f64,
    /// Exposure time for motion blur, seconds (0: none): each frame averages renders at poses
    /// spread over this time around its stamp (the ground truth is the pose at the stamp).
    pub motion_blur_s: f64,
    /// JPEG compression artefacts: frames are encoded at this quality (1–100) and decoded.
    pub jpeg_quality: Option<u8>,
    /// Cross roads every 120–220 m (a gap in the buildings, asphalt across the route).
    pub intersections: bool,
    /// Moving vehicles (dynamic objects): half drive ahead in the ego lane, half come the
    /// other way in the opposite lane. Depth includes them; the ground-truth flow treats every
    /// pixel as static, so `write_kitti` refuses flow with moving vehicles.
    pub moving_vehicles: usize,
    /// Radial distortion `(k1, k2)` of the lens (plumb_bob; `None`: a pinhole camera). Images
    /// and depth are the distorted ones; the bag's CameraInfo carries the coefficients.
    pub radial_distortion: Option<(f64, f64)>,
}

impl SynthConfig {
    /// A 640×384, 80° camera at 1.65 m on a 10 Hz model drive.
    pub fn default_with_seed(seed: u64) -> Self {
        SynthConfig {
            seed,
            frames: 100,
            fps: 10.0,
            width: 640,
            height: 384,
            hfov_deg: 80.0,
            principal_offset: (0.0, 0.0),
            mount: CameraMount::forward_at_height(1.65),
            route: RouteSource::Model(VehicleModel::default()),
            noise_sigma: 1.5,
            exposure_jitter: 0.02,
            stamp_jitter_s: 0.0,
            drop_probability: 0.0,
            motion_blur_s: 0.0,
            jpeg_quality: None,
            intersections: false,
            moving_vehicles: 0,
            radial_distortion: None,
        }
    }

    /// The camera's intrinsics.
    pub fn camera(&self) -> Result<PinholeCamera, crate::core::camera::CameraError> {
        let c = PinholeCamera::from_hfov(self.hfov_deg, self.width, self.height)?;
        PinholeCamera::new(
            c.fx,
            c.fy,
            c.cx + self.principal_offset.0,
            c.cy + self.principal_offset.1,
            self.width,
            self.height,
        )
    }
}

/// A synthetic sequence ready to render frame by frame.
pub struct Sequence {
    /// Configuration it was made from.
    pub config: SynthConfig,
    /// Intrinsics.
    pub camera: PinholeCamera,
    /// The world.
    pub world: World,
    /// Stamps of the kept frames, seconds.
    pub stamps: Vec<f64>,
    /// `world_from_camera` (optical frame) of each kept frame.
    pub world_from_camera: Vec<Pose3>,
    exposures: Vec<Exposure>,
    /// The moving vehicles at each kept frame's stamp.
    vehicles: Vec<Vec<SceneBox>>,
}

/// Why a sequence cannot be made or written.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// Bad configuration.
    #[error("synth configuration: {0}")]
    Config(String),
    /// Writing failed.
    #[error("writing {path}: {why}")]
    Write {
        /// The file.
        path: String,
        /// The cause.
        why: String,
    },
}

impl Sequence {
    /// Plans a sequence: route, world, stamps and poses (no rendering yet).
    pub fn new(config: SynthConfig) -> Result<Self, SynthError> {
        if !(config.fps > 0.0 && config.fps <= 1000.0) || config.frames < 2 {
            return Err(SynthError::Config(format!(
                "need fps in (0, 1000] and at least 2 frames, got {} Hz, {} frames",
                config.fps, config.frames
            )));
        }
        let camera = config.camera().map_err(|e| SynthError::Config(e.to_string()))?;
        // Lead vehicles drive up to 4 s ahead: the route runs on beyond the last frame for them.
        let ahead = if config.moving_vehicles > 0 { 5.0 } else { 0.0 };
        let duration = config.frames as f64 / config.fps + 1.0 + ahead;
        let route = match &config.route {
            RouteSource::Model(model) => Route::from_model(model, duration, config.seed),
            RouteSource::Robot(model) => Route::from_robot_model(model, duration, config.seed),
            RouteSource::Recorded { poses, stamps } => Route::from_camera_poses(poses, stamps)
                .ok_or_else(|| SynthError::Config("recorded route needs 2+ poses with stamps".into()))?,
        };
        let world = match config.route {
            RouteSource::Robot(_) if config.moving_vehicles > 0 || config.intersections => {
                return Err(SynthError::Config("a robot's hall has no moving vehicles or cross roads".into()));
            }
            RouteSource::Robot(_) => World::generate_hall(&route, config.seed),
            _ => World::generate_with(&route, config.seed, config.intersections),
        };
        let base_from_camera = config.mount.base_from_camera();
        let mut rng = SplitMix64::new(config.seed ^ 0x73_7461_6d70);
        let (mut stamps, mut poses, mut exposures) = (Vec::new(), Vec::new(), Vec::new());
        let mut gain = 1.0f32;
        for k in 0..config.frames {
            let jitter = if config.stamp_jitter_s > 0.0 {
                config.stamp_jitter_s * (rng.unit() * 2.0 - 1.0) * 1.732
            } else {
                0.0
            };
            let t = (k as f64 / config.fps + jitter).max(0.0);
            gain = (gain * (1.0 + config.exposure_jitter * (rng.unit() as f32 * 2.0 - 1.0) * 1.732)).clamp(0.6, 1.4);
            let dropped = config.drop_probability > 0.0 && k > 0 && rng.unit() < config.drop_probability;
            if dropped || t > route.duration() {
                continue;
            }
            let s = route.at(t);
            let world_from_base =
                Pose3::from_parts(Translation3::new(s.x, s.y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, s.yaw));
            stamps.push(t);
            poses.push(world_from_base * base_from_camera);
            exposures.push(Exposure {
                gain,
                noise_sigma: config.noise_sigma,
                noise_seed: config.seed.wrapping_mul(1000).wrapping_add(k as u64),
            });
        }
        if poses.len() < 2 {
            return Err(SynthError::Config("the route is shorter than two frames".into()));
        }
        let vehicles = moving_vehicles(&route, &stamps, config.moving_vehicles, config.seed);
        Ok(Sequence { config, camera, world, stamps, world_from_camera: poses, exposures, vehicles })
    }

    /// Frames in the sequence.
    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    /// Whether there is no frame.
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }

    /// Renders frame `k`, with the configured moving vehicles, motion blur, lens distortion and
    /// JPEG artefacts.
    pub fn render(&self, k: usize) -> View {
        let pose = &self.world_from_camera[k];
        let exposure = &self.exposures[k];
        let mut view = if self.config.motion_blur_s > 0.0 && self.len() > 1 {
            self.render_blurred(k)
        } else {
            render(&self.world, &self.vehicles[k], &self.camera, pose, exposure)
        };
        if let Some(d) = self.distortion() {
            view = distort_view(&view, &self.camera, &d);
        }
        if let Some(q) = self.config.jpeg_quality {
            view.image = jpeg_round_trip(&view.image, q);
        }
        view
    }

    /// The lens distortion of the camera, if any.
    pub fn distortion(&self) -> Option<Distortion> {
        self.config.radial_distortion.map(|(k1, k2)| Distortion::Radial {
            k: [k1, k2, 0.0],
            k_denominator: [0.0; 3],
            p: [0.0; 2],
        })
    }

    /// `D` of the camera's CameraInfo (model `plumb_bob`).
    fn ros_distortion(&self) -> Vec<f64> {
        match self.config.radial_distortion {
            Some((k1, k2)) => vec![k1, k2, 0.0, 0.0, 0.0],
            None => vec![0.0; 5],
        }
    }

    /// Frame `k` as the mean of renders at poses spread over the exposure time, interpolated
    /// towards the neighbouring frames; noise is added per render so that the mean has the
    /// configured σ.
    fn render_blurred(&self, k: usize) -> View {
        const SAMPLES: usize = 5;
        let poses = &self.world_from_camera;
        let (neighbour, sign) = if k + 1 < poses.len() { (k + 1, 1.0) } else { (k - 1, -1.0) };
        let gap = (self.stamps[neighbour] - self.stamps[k]).abs().max(1e-6);
        let mut exposure = self.exposures[k];
        exposure.noise_sigma *= (SAMPLES as f32).sqrt();
        let (mut sum, mut centre) = (Vec::new(), None);
        for i in 0..SAMPLES {
            let offset = (i as f64 / (SAMPLES - 1) as f64 - 0.5) * self.config.motion_blur_s;
            // Towards the neighbour, or beyond this frame on the other side (extrapolated).
            let pose = poses[k].lerp_slerp(&poses[neighbour], sign * offset / gap);
            exposure.noise_seed = self.exposures[k].noise_seed.wrapping_mul(31).wrapping_add(i as u64);
            let view = render(&self.world, &self.vehicles[k], &self.camera, &pose, &exposure);
            sum.resize(view.image.pixels.len(), 0.0f32);
            for (s, p) in sum.iter_mut().zip(&view.image.pixels) {
                *s += *p as f32;
            }
            if i == SAMPLES / 2 {
                centre = Some(view);
            }
        }
        let centre = centre.expect("the middle sample is rendered");
        let pixels = sum.iter().map(|s| (s / SAMPLES as f32).round().clamp(0.0, 255.0) as u8).collect();
        View { image: GrayImage { pixels, ..centre.image }, depth: centre.depth }
    }

    /// `camera_first_from_camera_k`: the KITTI ground-truth convention.
    pub fn relative_poses(&self) -> Vec<Pose3> {
        let first = self.world_from_camera[0].inverse();
        self.world_from_camera.iter().map(|p| first * p).collect()
    }

    /// Ground-truth flow from frame `k` to `k + 1` given frame `k`'s depth (static world; sky
    /// pixels move with the rotation only).
    pub fn ground_truth_flow(&self, k: usize, depth_k: &crate::core::frame::DepthImage) -> FlowField {
        let c = &self.camera;
        let next_from_this = self.world_from_camera[k + 1].inverse() * self.world_from_camera[k];
        let (w, h) = (c.width as usize, c.height as usize);
        let mut u = vec![0.0f32; w * h];
        let mut v = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let ray = Vector3::new((x as f64 - c.cx) / c.fx, (y as f64 - c.cy) / c.fy, 1.0);
                let d = depth_k.metres[i];
                let q = if d.is_finite() {
                    next_from_this * Point3::from(ray * d as f64)
                } else {
                    Point3::from(next_from_this.rotation * ray)
                };
                if let Some((px, py)) = project(c, &q) {
                    u[i] = (px - x as f64) as f32;
                    v[i] = (py - y as f64) as f32;
                } else {
                    u[i] = f32::NAN;
                    v[i] = f32::NAN;
                }
            }
        }
        FlowField { width: w, height: h, u, v }
    }

    /// Writes the sequence as a KITTI-layout folder: `image_0/NNNNNN.png`, `depth/NNNNNN.png`
    /// (16-bit millimetres, 0 = sky), `poses.txt`, `times.txt`, `calib.txt`, and with `flow` the
    /// ground-truth flow `flow/NNNNNN.flo` from each frame to the next.
    pub fn write_kitti(&self, out: &Path, flow: bool, progress: bool) -> Result<(), SynthError> {
        if flow && self.config.radial_distortion.is_some() {
            return Err(SynthError::Config(
                "ground-truth flow is for pinhole cameras: drop the distortion or the flow".into(),
            ));
        }
        if flow && self.config.moving_vehicles > 0 {
            return Err(SynthError::Config(
                "ground-truth flow is for a static world: drop the moving vehicles or the flow".into(),
            ));
        }
        let werr = |p: &Path, e: &dyn std::fmt::Display| SynthError::Write {
            path: p.display().to_string(),
            why: e.to_string(),
        };
        for sub in ["image_0", "depth"].iter().chain(flow.then_some(&"flow")) {
            std::fs::create_dir_all(out.join(sub)).map_err(|e| werr(&out.join(sub), &e))?;
        }
        let bar =
            if progress { indicatif::ProgressBar::new(self.len() as u64) } else { indicatif::ProgressBar::hidden() };
        let mut previous: Option<View> = None;
        for k in 0..self.len() {
            let view = self.render(k);
            let img_path = out.join(format!("image_0/{k:06}.png"));
            image::GrayImage::from_raw(view.image.width, view.image.height, view.image.pixels.clone())
                .ok_or_else(|| werr(&img_path, &"bad buffer"))?
                .save(&img_path)
                .map_err(|e| werr(&img_path, &e))?;
            let depth_path = out.join(format!("depth/{k:06}.png"));
            let mm: Vec<u16> = view
                .depth
                .metres
                .iter()
                .map(|d| if d.is_finite() { (d * 1000.0).round().clamp(1.0, 65535.0) as u16 } else { 0 })
                .collect();
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(view.depth.width, view.depth.height, mm)
                .ok_or_else(|| werr(&depth_path, &"bad buffer"))?
                .save(&depth_path)
                .map_err(|e| werr(&depth_path, &e))?;
            if flow {
                if let Some(prev) = &previous {
                    let f = self.ground_truth_flow(k - 1, &prev.depth);
                    let flo_path = out.join(format!("flow/{:06}.flo", k - 1));
                    let file = std::fs::File::create(&flo_path).map_err(|e| werr(&flo_path, &e))?;
                    f.write_flo(std::io::BufWriter::new(file)).map_err(|e| werr(&flo_path, &e))?;
                }
                previous = Some(view);
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        let write =
            |name: &str, text: String| std::fs::write(out.join(name), text).map_err(|e| werr(&out.join(name), &e));
        write("poses.txt", crate::eval::trajectory::to_kitti(&self.relative_poses()))?;
        write("times.txt", self.stamps.iter().map(|t| format!("{t:.9}\n")).collect())?;
        let c = &self.camera;
        write("calib.txt", format!("P0: {:e} 0 {:e} 0 0 {:e} {:e} 0 0 0 1 0\n", c.fx, c.cx, c.fy, c.cy))?;
        write(
            "synth.json",
            serde_json::json!({
                "seed": self.config.seed, "fps": self.config.fps, "frames": self.len(), "width": c.width, "height": c.height,
                "hfov_deg": self.config.hfov_deg, "camera_height_m": self.config.mount.translation.z,
                "camera_pitch_deg": self.config.mount.pitch.to_degrees(), "noise_sigma": self.config.noise_sigma,
                "motion_blur_s": self.config.motion_blur_s, "jpeg_quality": self.config.jpeg_quality,
                "radial_distortion": self.config.radial_distortion.map(|(k1, k2)| [k1, k2]),
                "moving_vehicles": self.config.moving_vehicles, "intersections": self.config.intersections,
            })
            .to_string(),
        )?;
        Ok(())
    }
}

impl Sequence {
    /// Writes the sequence as a rosbag2 MCAP bag: `/tf_static` (the mount, `base_link →
    /// camera_optical_frame`, once at the start), `/camera/image_raw` (mono8 Image),
    /// `/camera/camera_info`, `/camera/depth/image_raw` (16UC1 millimetres, 0 = sky) and the
    /// ground truth as `nav_msgs/Odometry` on `/ground_truth/odom` (`odom_from_base`, the first
    /// frame at the origin). Log times equal the header stamps.
    pub fn write_mcap(&self, path: &Path, progress: bool) -> Result<(), SynthError> {
        use crate::bag::BagWriter;
        use crate::convert::outputs::pose_msg;
        use crate::msgs::geometry_msgs::{PoseWithCovariance, TwistWithCovariance};
        use crate::msgs::nav_msgs::Odometry;
        use crate::msgs::sensor_msgs::{CameraInfo, Image};
        use crate::msgs::{Header, Time};
        let werr = |e: crate::bag::BagError| SynthError::Write { path: path.display().to_string(), why: e.to_string() };
        let mut bag = BagWriter::create(&path.to_string_lossy()).map_err(werr)?;
        let c = &self.camera;
        let base_from_camera = self.config.mount.base_from_camera();
        let camera_from_base = base_from_camera.inverse();
        let first = self.world_from_camera[0];
        let bar =
            if progress { indicatif::ProgressBar::new(self.len() as u64) } else { indicatif::ProgressBar::hidden() };
        // Stamps start at a realistic epoch, as a recording would.
        let epoch_ns: i64 = 1_700_000_000_000_000_000;
        let mount = crate::msgs::tf2_msgs::TFMessage {
            transforms: vec![crate::msgs::geometry_msgs::TransformStamped {
                header: Header { stamp: Time::from_nanos(epoch_ns), frame_id: "base_link".into() },
                child_frame_id: "camera_optical_frame".into(),
                transform: crate::convert::outputs::transform_msg(&base_from_camera),
            }],
        };
        bag.write("/tf_static", epoch_ns as u64, &mount).map_err(werr)?;
        for k in 0..self.len() {
            let view = self.render(k);
            let stamp_ns = epoch_ns + (self.stamps[k] * 1e9).round() as i64;
            let header = Header { stamp: Time::from_nanos(stamp_ns), frame_id: "camera_optical_frame".into() };
            let t = stamp_ns as u64;
            let info = CameraInfo {
                header: header.clone(),
                height: c.height,
                width: c.width,
                distortion_model: "plumb_bob".into(),
                d: self.ros_distortion(),
                k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
                ..Default::default()
            };
            bag.write("/camera/camera_info", t, &info).map_err(werr)?;
            let image = crate::convert::image::mono8_image(header.clone(), view.image);
            bag.write("/camera/image_raw", t, &image).map_err(werr)?;
            let mut depth_bytes = Vec::with_capacity(view.depth.metres.len() * 2);
            for d in &view.depth.metres {
                let mm = if d.is_finite() { (d * 1000.0).round().clamp(1.0, 65535.0) as u16 } else { 0 };
                depth_bytes.extend_from_slice(&mm.to_le_bytes());
            }
            let depth = Image {
                header,
                height: c.height,
                width: c.width,
                encoding: "16UC1".into(),
                is_bigendian: 0,
                step: c.width * 2,
                data: depth_bytes,
            };
            bag.write("/camera/depth/image_raw", t, &depth).map_err(werr)?;
            let odom_from_base = base_from_camera * (first.inverse() * self.world_from_camera[k]) * camera_from_base;
            let gt = Odometry {
                header: Header { stamp: Time::from_nanos(stamp_ns), frame_id: "odom".into() },
                child_frame_id: "base_link".into(),
                pose: PoseWithCovariance { pose: pose_msg(&odom_from_base), covariance: [0.0; 36] },
                twist: TwistWithCovariance::default(),
            };
            bag.write("/ground_truth/odom", t, &gt).map_err(werr)?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        bag.finish().map_err(werr)
    }
}

#[cfg(test)]
mod tests;

/// The image after JPEG compression at `quality` and decoding.
fn jpeg_round_trip(image: &GrayImage, quality: u8) -> GrayImage {
    let mut bytes = Vec::new();
    let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100));
    let encoded = image::ImageEncoder::write_image(
        encoder,
        &image.pixels,
        image.width,
        image.height,
        image::ExtendedColorType::L8,
    );
    let decoded = encoded.ok().and_then(|_| image::load_from_memory(&bytes).ok()).map(|d| d.to_luma8());
    match decoded {
        Some(d) if d.dimensions() == (image.width, image.height) => {
            GrayImage { width: image.width, height: image.height, pixels: d.into_raw() }
        }
        _ => image.clone(),
    }
}

/// The view as a lens with `distortion` records it: the image resampled bilinearly, the depth
/// (along the optical axis of each pixel's ray) taken from the nearest pinhole pixel.
fn distort_view(view: &View, camera: &PinholeCamera, distortion: &Distortion) -> View {
    let image = distortion.distort_image(camera, &view.image);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut metres = vec![f32::NAN; w * h];
    for v in 0..h {
        for u in 0..w {
            let (xd, yd) = ((u as f64 - camera.cx) / camera.fx, (v as f64 - camera.cy) / camera.fy);
            if let Some((x, y)) = distortion.undistort(xd, yd) {
                let (pu, pv) = ((camera.fx * x + camera.cx).round(), (camera.fy * y + camera.cy).round());
                if pu >= 0.0 && pv >= 0.0 && (pu as usize) < w && (pv as usize) < h {
                    metres[v * w + u] = view.depth.metres[pv as usize * w + pu as usize];
                }
            }
        }
    }
    View { image, depth: DepthImage { width: camera.width, height: camera.height, metres } }
}

/// Where `count` moving vehicles are at each of `stamps`: lead vehicles drive the route 1.5–4 s
/// ahead of the camera's car, oncoming ones drive it backwards 3.2 m to the left.
fn moving_vehicles(route: &Route, stamps: &[f64], count: usize, seed: u64) -> Vec<Vec<SceneBox>> {
    let mut rng = SplitMix64::new(seed ^ 0x6d6f_7665);
    let duration = route.duration();
    let plans: Vec<(bool, f64, f32)> = (0..count)
        .map(|i| {
            let lead = i % 2 == 0;
            let time = if lead { 1.5 + 2.5 * rng.unit() } else { duration * rng.unit() + 4.0 };
            (lead, time, rng.unit() as f32)
        })
        .collect();
    stamps
        .iter()
        .map(|&t| {
            plans
                .iter()
                .filter_map(|&(lead, time, tint)| {
                    let at = if lead { t + time } else { time - t };
                    if !(0.0..=duration).contains(&at) {
                        return None;
                    }
                    let s = route.at(at);
                    let (offset, yaw) = if lead { (0.0, s.yaw) } else { (3.2, s.yaw + std::f64::consts::PI) };
                    Some(SceneBox {
                        centre: Point3::new(s.x - s.yaw.sin() * offset, s.y + s.yaw.cos() * offset, 0.0),
                        half: Vector3::new(2.2, 0.9, 0.75),
                        yaw,
                        material: Material::Car,
                        tint,
                    })
                })
                .collect()
        })
        .collect()
}
