//! A user's monocular metric-depth model (ONNX), as the network's depth prior.
//!
//! No depth weights ship with openvo (none can be had here); a user who has a metric depth model
//! exported to ONNX gives its path (`--depth-model`, parameter `depth_model`) and the network
//! takes its depth instead of the road plane. Built with the cargo feature `onnx`, which runs the
//! model with ONNX Runtime through `ort`, loaded at run time: `ORT_DYLIB_PATH` names the
//! `libonnxruntime.so` (for example the one in the `onnxruntime` wheel from PyPI,
//! `site-packages/onnxruntime/capi/libonnxruntime.so.*`); without it, the system's library path
//! is searched.
//!
//! The model's contract: one float input `[1, C, H, W]` (C = 1 or 3, grey values in `[0, 1]`
//! replicated to every channel; H and W fixed, or dynamic and then 192 × 320) fed the model's
//! 5:3 window of the frame, and one float output whose last two dimensions are a depth map in
//! metres (along the optical axis) of that window. Non-finite, non-positive and farther than
//! [`MAX_PRIOR_DEPTH`] values count as unknown. A model with other normalisation is wrapped in a
//! few ONNX nodes to this contract.

use std::path::Path;

use crate::core::frame::GrayImage;
use crate::model::input::{Crop, GRID_HEIGHT, GRID_WIDTH, MAX_PRIOR_DEPTH};

/// Why a depth model cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthModelError {
    /// This binary was built without the `onnx` feature.
    #[error("depth model {0}: this openvo was built without ONNX support (cargo feature `onnx`)")]
    NotBuilt(String),
    /// ONNX Runtime could not be loaded.
    #[error("ONNX Runtime could not be loaded ({0}); set ORT_DYLIB_PATH to libonnxruntime.so")]
    Runtime(String),
    /// The model could not be loaded or does not follow the contract.
    #[error("depth model {path}: {why}")]
    Model {
        /// The file.
        path: String,
        /// The cause.
        why: String,
    },
    /// Running the model failed on a frame.
    #[error("depth model {path}: inference failed: {why}")]
    Inference {
        /// The file.
        path: String,
        /// The cause.
        why: String,
    },
}

/// Input size used when the model's is dynamic: the flow window (height, width).
pub const DYNAMIC_INPUT_SIZE: (usize, usize) = (192, 320);

/// Bilinear resampling of a `w`×`h` depth map onto the network grid (pixel centres aligned);
/// unknown values (0) stay out of the interpolation.
#[cfg_attr(not(feature = "onnx"), allow(dead_code))]
fn to_grid(depth: &[f32], w: usize, h: usize) -> Vec<f32> {
    let valid = |v: f32| v.is_finite() && v > 0.0 && v <= MAX_PRIOR_DEPTH;
    let mut out = vec![0.0f32; GRID_WIDTH * GRID_HEIGHT];
    for gy in 0..GRID_HEIGHT {
        for gx in 0..GRID_WIDTH {
            let u = ((gx as f32 + 0.5) * w as f32 / GRID_WIDTH as f32 - 0.5).clamp(0.0, (w - 1) as f32);
            let v = ((gy as f32 + 0.5) * h as f32 / GRID_HEIGHT as f32 - 0.5).clamp(0.0, (h - 1) as f32);
            let (x0, y0) = (u.floor() as usize, v.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = (u - x0 as f32, v - y0 as f32);
            let (mut sum, mut weight) = (0.0f32, 0.0f32);
            for (x, y, wt) in [
                (x0, y0, (1.0 - fx) * (1.0 - fy)),
                (x1, y0, fx * (1.0 - fy)),
                (x0, y1, (1.0 - fx) * fy),
                (x1, y1, fx * fy),
            ] {
                let d = depth[y * w + x];
                if valid(d) && wt > 0.0 {
                    sum += d * wt;
                    weight += wt;
                }
            }
            if weight > 0.5 {
                out[gy * GRID_WIDTH + gx] = sum / weight;
            }
        }
    }
    out
}

#[cfg(feature = "onnx")]
mod runtime {
    use std::sync::OnceLock;

    use ort::environment::Environment;

    static ENVIRONMENT: OnceLock<Result<Environment, String>> = OnceLock::new();

    /// The process's ONNX Runtime environment (one per process), loaded on first use.
    pub fn environment() -> Result<&'static Environment, super::DepthModelError> {
        ENVIRONMENT
            .get_or_init(|| {
                let library = std::env::var("ORT_DYLIB_PATH").unwrap_or_else(|_| "libonnxruntime.so".into());
                let builder = ort::init_from(&library).map_err(|e| format!("{library}: {e}"))?;
                builder.with_name("openvo").build().map_err(|e| e.to_string())
            })
            .as_ref()
            .map_err(|e| super::DepthModelError::Runtime(e.clone()))
    }
}

/// A loaded ONNX depth model.
#[cfg(feature = "onnx")]
pub struct OnnxDepthModel {
    session: ort::session::Session,
    path: String,
    input: String,
    output: String,
    channels: usize,
    height: usize,
    width: usize,
}

#[cfg(feature = "onnx")]
impl OnnxDepthModel {
    /// Loads the model at `path` and checks its input against the contract (module docs).
    pub fn load(path: &Path) -> Result<Self, DepthModelError> {
        let path_text = path.display().to_string();
        let bad = |why: String| DepthModelError::Model { path: path_text.clone(), why };
        if !path.is_file() {
            return Err(bad("no such file".into()));
        }
        let env = runtime::environment()?;
        let session = ort::session::Session::builder(env)
            .and_then(|mut b| b.commit_from_file(path))
            .map_err(|e| bad(e.to_string()))?;
        let [input] = session.inputs() else {
            return Err(bad(format!("needs one input, has {}", session.inputs().len())));
        };
        let Some(output) = session.outputs().first() else { return Err(bad("has no output".into())) };
        let ort::value::ValueType::Tensor { ty, shape, .. } = input.dtype() else {
            return Err(bad(format!("input {} is not a tensor", input.name())));
        };
        if *ty != ort::value::TensorElementType::Float32 {
            return Err(bad(format!("input {} is {ty:?}, not float32", input.name())));
        }
        let dims: Vec<i64> = shape.iter().copied().collect();
        let (channels, height, width) = match dims.as_slice() {
            [n, c, h, w] if (*n == 1 || *n < 0) && (*c == 1 || *c == 3) => {
                let (dh, dw) = DYNAMIC_INPUT_SIZE;
                let size = |v: i64, d: usize| if v > 0 { v as usize } else { d };
                (*c as usize, size(*h, dh), size(*w, dw))
            }
            other => return Err(bad(format!("input {} has shape {other:?}, needs [1, 1 or 3, H, W]", input.name()))),
        };
        Ok(OnnxDepthModel {
            input: input.name().to_string(),
            output: output.name().to_string(),
            session,
            path: path_text,
            channels,
            height,
            width,
        })
    }

    /// The model, for logs and diagnostics: its path and input size.
    pub fn describe(&self) -> String {
        format!("{} ({}x{}x{} input)", self.path, self.channels, self.height, self.width)
    }

    /// Metric depth of the model's window `crop` of `image`, on the network grid (0 = unknown).
    pub fn depth_on_grid(&mut self, image: &GrayImage, crop: &Crop) -> Result<Vec<f32>, DepthModelError> {
        let fail = |why: String| DepthModelError::Inference { path: self.path.clone(), why };
        let window = crop.resample(image, self.width, self.height);
        let plane: Vec<f32> = window.data.iter().map(|v| v / 255.0).collect();
        let mut data = Vec::with_capacity(plane.len() * self.channels);
        for _ in 0..self.channels {
            data.extend_from_slice(&plane);
        }
        let tensor = ort::value::Tensor::from_array(([1usize, self.channels, self.height, self.width], data))
            .map_err(|e| fail(e.to_string()))?;
        let outputs = self.session.run(ort::inputs![self.input.as_str() => tensor]).map_err(|e| fail(e.to_string()))?;
        let (shape, depth) =
            outputs[self.output.as_str()].try_extract_tensor::<f32>().map_err(|e| fail(e.to_string()))?;
        let dims: Vec<i64> = shape.iter().copied().collect();
        let (h, w) = match dims.as_slice() {
            [.., h, w] if *h > 0 && *w > 0 && (*h * *w) as usize == depth.len() => (*h as usize, *w as usize),
            other => return Err(fail(format!("output shape {other:?} is not one depth map"))),
        };
        Ok(to_grid(depth, w, h))
    }
}

/// Without the `onnx` feature no model can be loaded ([`OnnxDepthModel::load`] says so).
#[cfg(not(feature = "onnx"))]
pub struct OnnxDepthModel {
    never: std::convert::Infallible,
}

#[cfg(not(feature = "onnx"))]
impl OnnxDepthModel {
    /// Always [`DepthModelError::NotBuilt`].
    pub fn load(path: &Path) -> Result<Self, DepthModelError> {
        Err(DepthModelError::NotBuilt(path.display().to_string()))
    }

    /// Never called: no model exists without the feature.
    pub fn describe(&self) -> String {
        match self.never {}
    }

    /// Never called: no model exists without the feature.
    pub fn depth_on_grid(&mut self, _: &GrayImage, _: &Crop) -> Result<Vec<f32>, DepthModelError> {
        match self.never {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_maps_resample_onto_the_grid_and_unknown_values_stay_unknown() {
        // A 2× finer map whose depth grows with the row, with a hole of NaN and a negative value.
        let (w, h) = (2 * GRID_WIDTH, 2 * GRID_HEIGHT);
        let mut depth: Vec<f32> = (0..w * h).map(|i| 2.0 + (i / w) as f32 * 0.1).collect();
        for y in 0..8 {
            for x in 0..8 {
                depth[y * w + x] = if x % 2 == 0 { f32::NAN } else { -1.0 };
            }
        }
        let grid = to_grid(&depth, w, h);
        assert_eq!(grid[0], 0.0, "a hole stays unknown");
        let row = 50;
        let expected = 2.0 + (2.0 * row as f32 + 0.5) * 0.1;
        assert!(
            (grid[row * GRID_WIDTH + 100] - expected).abs() < 1e-4,
            "{} vs {expected}",
            grid[row * GRID_WIDTH + 100]
        );
        assert!(grid.iter().all(|v| v.is_finite() && *v >= 0.0));
    }

    #[cfg(not(feature = "onnx"))]
    #[test]
    fn without_the_feature_loading_says_why() {
        let err = OnnxDepthModel::load(Path::new("model.onnx")).err().unwrap();
        assert!(err.to_string().contains("without ONNX support"), "{err}");
    }
}
