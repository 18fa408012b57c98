//! What the network sees of a frame pair, prepared on the CPU: any image is cropped to the
//! model's aspect ratio and resized (intrinsics adjusted to match), its dense flow computed at
//! [`FLOW_WIDTH`]×[`FLOW_HEIGHT`] and averaged down to the network grid, and the metric depth
//! prior laid out on the same grid.
//!
//! All pixel quantities here (flow, intrinsics) are in *grid* pixels: the
//! [`GRID_WIDTH`]×[`GRID_HEIGHT`] lattice the network runs on (1/4 of the paper's 640×384 input).

use nalgebra::{Point2, Vector3};

use crate::core::camera::PinholeCamera;
use crate::core::frame::GrayImage;
use crate::priors::flow::{dense_flow_between, flow_pyramid, FlowError, FlowField, FlowParams};
use crate::priors::pyramid::ImageF32;

/// Width of the network grid.
pub const GRID_WIDTH: usize = 160;
/// Height of the network grid.
pub const GRID_HEIGHT: usize = 96;
/// Width of the image the flow is computed on (2× the grid).
pub const FLOW_WIDTH: usize = 320;
/// Height of the image the flow is computed on.
pub const FLOW_HEIGHT: usize = 192;
/// Depth prior values beyond this are treated as unknown, metres.
pub const MAX_PRIOR_DEPTH: f32 = 80.0;
/// The flow used for the network input (training and inference alike): the medium preset down to
/// half of the 320×192 flow image, i.e. the resolution of the network grid.
pub const NETWORK_FLOW: FlowParams = FlowParams { finest_level: 1, ..FlowParams::MEDIUM };

/// Intrinsics on the network grid, pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCamera {
    /// Focal length x.
    pub fx: f32,
    /// Focal length y.
    pub fy: f32,
    /// Principal point x.
    pub cx: f32,
    /// Principal point y.
    pub cy: f32,
}

impl GridCamera {
    /// The ray `[(u − cx)/fx, (v − cy)/fy, 1]` through grid pixel centre `(u, v)`.
    pub fn ray(&self, u: f32, v: f32) -> Vector3<f32> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// The grid pixel where the ray `ray` (optical frame) lands; `None` behind the camera.
    pub fn project(&self, ray: &Vector3<f32>) -> Option<Point2<f32>> {
        (ray.z > 1e-6).then(|| Point2::new(self.fx * ray.x / ray.z + self.cx, self.fy * ray.y / ray.z + self.cy))
    }

    /// The camera mirrored left–right (for flip augmentation).
    pub fn mirrored(&self) -> Self {
        GridCamera { cx: GRID_WIDTH as f32 - 1.0 - self.cx, ..*self }
    }
}

/// The region of an image the model uses: the largest centred window of the grid's aspect
/// ratio (5:3), in source pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    /// Left edge, source pixels.
    pub x0: f64,
    /// Top edge, source pixels.
    pub y0: f64,
    /// Width, source pixels.
    pub width: f64,
    /// Height, source pixels.
    pub height: f64,
}

impl Crop {
    /// The centred 5:3 window of a `width`×`height` image.
    pub fn centred(width: u32, height: u32) -> Self {
        let (w, h) = (width as f64, height as f64);
        let aspect = GRID_WIDTH as f64 / GRID_HEIGHT as f64;
        if w / h > aspect {
            let cw = h * aspect;
            Crop { x0: (w - cw) / 2.0, y0: 0.0, width: cw, height: h }
        } else {
            let ch = w / aspect;
            Crop { x0: 0.0, y0: (h - ch) / 2.0, width: w, height: ch }
        }
    }

    /// Source intrinsics mapped onto an `out_w`×`out_h` image of this window (pixel centres at
    /// integers in both).
    pub fn camera_on(&self, camera: &PinholeCamera, out_w: usize, out_h: usize) -> GridCamera {
        let (sx, sy) = (out_w as f64 / self.width, out_h as f64 / self.height);
        GridCamera {
            fx: (camera.fx * sx) as f32,
            fy: (camera.fy * sy) as f32,
            cx: ((camera.cx + 0.5 - self.x0) * sx - 0.5) as f32,
            cy: ((camera.cy + 0.5 - self.y0) * sy - 0.5) as f32,
        }
    }

    /// The window of `image` resampled to `out_w`×`out_h` (area-averaged when shrinking a lot).
    pub fn resample(&self, image: &GrayImage, out_w: usize, out_h: usize) -> ImageF32 {
        let mut src = ImageF32::from_gray(image);
        let mut factor = 1.0;
        while self.width / factor > out_w as f64 * 3.0 && src.width >= 4 && src.height >= 4 {
            src = src.downsample();
            factor *= 2.0;
        }
        let (sx, sy) = (self.width / factor / out_w as f64, self.height / factor / out_h as f64);
        let (x0, y0) = (self.x0 / factor, self.y0 / factor);
        let mut data = Vec::with_capacity(out_w * out_h);
        for y in 0..out_h {
            for x in 0..out_w {
                let u = x0 + (x as f64 + 0.5) * sx - 0.5;
                let v = y0 + (y as f64 + 0.5) * sy - 0.5;
                data.push(src.sample(u as f32, v as f32));
            }
        }
        ImageF32 { width: out_w, height: out_h, data }
    }
}

/// Flow of the [`FLOW_WIDTH`] image averaged 2×2 onto the grid and expressed in grid pixels,
/// channel-major `[u…, v…]`.
pub fn flow_to_grid(flow: &FlowField) -> Vec<f32> {
    assert_eq!((flow.width, flow.height), (FLOW_WIDTH, FLOW_HEIGHT), "flow must be computed at the flow size");
    let n = GRID_WIDTH * GRID_HEIGHT;
    let mut out = vec![0.0f32; 2 * n];
    for y in 0..GRID_HEIGHT {
        for x in 0..GRID_WIDTH {
            let mut s = (0.0, 0.0);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (u, v) = flow.at(2 * x + dx, 2 * y + dy);
                s.0 += u;
                s.1 += v;
            }
            // Mean of four, then half the pixel size.
            out[y * GRID_WIDTH + x] = s.0 / 8.0;
            out[n + y * GRID_WIDTH + x] = s.1 / 8.0;
        }
    }
    out
}

/// Dense forward flow between two flow-size images, on the grid.
pub fn grid_flow(previous: &[ImageF32], current: &[ImageF32]) -> Result<Vec<f32>, FlowError> {
    Ok(flow_to_grid(&dense_flow_between(previous, current, &NETWORK_FLOW)?))
}

/// The flow pyramid of one frame's model window.
pub fn flow_input_pyramid(image: &GrayImage, crop: &Crop) -> Vec<ImageF32> {
    flow_pyramid(crop.resample(image, FLOW_WIDTH, FLOW_HEIGHT), &NETWORK_FLOW)
}

/// The road-plane depth prior on the grid: depth (along the optical axis) of the ground plane
/// `height` metres below the camera, `up` the plane's up direction in the optical frame; 0 where
/// the ray does not meet the ground within [`MAX_PRIOR_DEPTH`].
pub fn road_plane_depth(camera: &GridCamera, up: &Vector3<f32>, height: f32) -> Vec<f32> {
    let mut out = vec![0.0f32; GRID_WIDTH * GRID_HEIGHT];
    for y in 0..GRID_HEIGHT {
        for x in 0..GRID_WIDTH {
            let down = -up.dot(&camera.ray(x as f32, y as f32));
            if down > 1e-6 {
                let d = height / down;
                if d <= MAX_PRIOR_DEPTH {
                    out[y * GRID_WIDTH + x] = d;
                }
            }
        }
    }
    out
}

/// One frame pair as the network takes it.
#[derive(Debug, Clone, PartialEq)]
pub struct PairInput {
    /// Forward flow on the grid, `[u…, v…]`, grid pixels.
    pub flow: Vec<f32>,
    /// Metric depth prior of the first frame on the grid, metres (0 = unknown).
    pub depth_previous: Vec<f32>,
    /// Metric depth prior of the second frame, metres (0 = unknown).
    pub depth_current: Vec<f32>,
    /// Intrinsics on the grid.
    pub camera: GridCamera,
    /// Time between the frames, seconds.
    pub dt_s: f32,
}

/// Stacks pairs into the network's batched input on `device`.
pub fn batch(pairs: &[PairInput], device: &burn::tensor::Device) -> crate::model::NetInput {
    use burn::tensor::Tensor;
    let b = pairs.len();
    let (h, w) = (GRID_HEIGHT, GRID_WIDTH);
    let gather =
        |f: &dyn Fn(&PairInput) -> &[f32]| -> Vec<f32> { pairs.iter().flat_map(|p| f(p).iter().copied()).collect() };
    let flow = gather(&|p| &p.flow);
    let d1 = gather(&|p| &p.depth_previous);
    let d2 = gather(&|p| &p.depth_current);
    let intrinsics: Vec<f32> =
        pairs.iter().flat_map(|p| [p.camera.fx, p.camera.fy, p.camera.cx, p.camera.cy]).collect();
    let dt: Vec<f32> = pairs.iter().map(|p| p.dt_s).collect();
    crate::model::NetInput {
        flow: Tensor::<1>::from_floats(flow.as_slice(), device).reshape([b, 2, h, w]),
        depth_previous: Tensor::<1>::from_floats(d1.as_slice(), device).reshape([b, 1, h, w]),
        depth_current: Tensor::<1>::from_floats(d2.as_slice(), device).reshape([b, 1, h, w]),
        intrinsics: Tensor::<1>::from_floats(intrinsics.as_slice(), device).reshape([b, 4]),
        dt_s: Tensor::<1>::from_floats(dt.as_slice(), device).reshape([b, 1]),
    }
}

/// The first frame's depth prior `[1, 1, H, W]` and the intrinsics `[1, 4]` of one pair on
/// `device`: what [`crate::model::OpenVoNet::context_tokens`] takes.
pub fn context_input(
    depth_previous: &[f32],
    camera: &GridCamera,
    device: &burn::tensor::Device,
) -> (burn::tensor::Tensor<4>, burn::tensor::Tensor<2>) {
    use burn::tensor::Tensor;
    let intrinsics = [camera.fx, camera.fy, camera.cx, camera.cy];
    (
        Tensor::<1>::from_floats(depth_previous, device).reshape([1, 1, GRID_HEIGHT, GRID_WIDTH]),
        Tensor::<1>::from_floats(intrinsics.as_slice(), device).reshape([1, 4]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_keeps_the_aspect_and_maps_the_principal_point() {
        let kitti = Crop::centred(1241, 376);
        assert!((kitti.width / kitti.height - 5.0 / 3.0).abs() < 1e-9);
        let cam = PinholeCamera::new(718.856, 718.856, 607.1928, 185.2157, 1241, 376).unwrap();
        let g = kitti.camera_on(&cam, GRID_WIDTH, GRID_HEIGHT);
        // The principal point is near the window's centre, the focal scaled by 96/376.
        assert!((g.fx - 718.856 * 96.0 / 376.0).abs() < 1e-3);
        let scale = 96.0 / 376.0;
        let expected_cx = (607.1928 + 0.5 - kitti.x0) * scale - 0.5;
        assert!(
            (g.cx as f64 - expected_cx).abs() < 1e-3 && (g.cy as f64 - (185.7157 * scale - 0.5)).abs() < 1e-3,
            "{g:?}"
        );
        let tall = Crop::centred(480, 640);
        assert_eq!((tall.width, tall.height), (480.0, 288.0));
    }

    #[test]
    fn plane_depth_is_the_ground_distance() {
        let cam = GridCamera { fx: 100.0, fy: 100.0, cx: 79.5, cy: 47.5 };
        let up = Vector3::new(0.0, -1.0, 0.0);
        let d = road_plane_depth(&cam, &up, 1.5);
        // Bottom row: ray y = (95 − 47.5)/100 → depth = 1.5 / 0.475.
        assert!((d[95 * GRID_WIDTH + 80] - 1.5 / 0.475).abs() < 1e-4);
        // At and above the horizon: unknown.
        assert_eq!(d[40 * GRID_WIDTH + 80], 0.0);
    }
}
