//! The OpenVO network: time encoding, time-conditioned flow tokens, 2D-guided 3D flow tokens,
//! the geometry-aware context encoder and the rotation (matrix Fisher) and metric translation
//! heads.

use burn::module::{Initializer, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::gelu;

use super::flow3d::{flow_3d, ray_field};
use super::stem_kernel::StemWeights;

/// Hyper-parameters of the network; saved next to its weights.
#[derive(Config, Debug, PartialEq)]
pub struct OpenVoConfig {
    /// Grid height the network runs on (flow, depth and rays are given at this size).
    #[config(default = 96)]
    pub grid_height: usize,
    /// Grid width.
    #[config(default = 160)]
    pub grid_width: usize,
    /// Token width.
    #[config(default = 96)]
    pub width: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
    /// Self-attention blocks over the time-conditioned flow tokens.
    #[config(default = 2)]
    pub flow_blocks: usize,
    /// Self-attention blocks over the 3D-flow tokens.
    #[config(default = 2)]
    pub flow3d_blocks: usize,
    /// Self-attention blocks of the context encoder.
    #[config(default = 2)]
    pub context_blocks: usize,
    /// Self-attention blocks over the fused tokens before the heads.
    #[config(default = 1)]
    pub decoder_blocks: usize,
    /// Channels of the first convolution of each stem (doubling twice).
    #[config(default = 16)]
    pub stem_channels: usize,
    /// Time-encoding frequencies K (17 numbers for K = 8).
    #[config(default = 8)]
    pub time_frequencies: usize,
    /// Hidden width of the heads.
    #[config(default = 256)]
    pub head_hidden: usize,
    /// Ablation switch: the time condition layers.
    #[config(default = true)]
    pub use_time: bool,
    /// Ablation switch: the 3D flow branch.
    #[config(default = true)]
    pub use_flow3d: bool,
    /// Ablation switch: the geometry-aware context encoder.
    #[config(default = true)]
    pub use_context: bool,
}

impl OpenVoConfig {
    /// The configuration shipped for CPUs (real time on 2 cores).
    pub fn cpu() -> Self {
        OpenVoConfig::new()
    }

    /// The paper's sizes (width 768, 4 heads, 4 + 4 flow blocks, 8 context blocks): for a GPU.
    pub fn paper() -> Self {
        OpenVoConfig::new()
            .with_width(768)
            .with_flow_blocks(4)
            .with_flow3d_blocks(4)
            .with_context_blocks(8)
            .with_decoder_blocks(2)
            .with_stem_channels(64)
            .with_head_hidden(1024)
    }

    /// A very small configuration for tests and CI training runs.
    pub fn tiny() -> Self {
        OpenVoConfig::new()
            .with_width(32)
            .with_heads(2)
            .with_flow_blocks(1)
            .with_flow3d_blocks(1)
            .with_context_blocks(1)
            .with_decoder_blocks(1)
            .with_stem_channels(8)
            .with_head_hidden(64)
    }

    /// Numbers in the time encoding: `2K + 1`.
    pub fn time_encoding_len(&self) -> usize {
        2 * self.time_frequencies + 1
    }

    /// Tokens per branch (the stems reduce the grid 16×).
    pub fn tokens(&self) -> usize {
        (self.grid_height / 16) * (self.grid_width / 16)
    }

    /// Builds the network with freshly initialised weights.
    pub fn init(&self, device: &Device) -> OpenVoNet {
        let d = self.width;
        let encoder = |blocks: usize| {
            TransformerEncoderConfig::new(d, 2 * d, self.heads, blocks.max(1))
                .with_dropout(0.0)
                .with_norm_first(true)
                .init(device)
        };
        let tokens = self.tokens();
        let pos = |device: &Device| Initializer::Normal { mean: 0.0, std: 0.02 }.init::<3, _>([1, tokens, d], device);
        let zero_linear =
            || LinearConfig::new(self.time_encoding_len(), d).with_initializer(Initializer::Zeros).init(device);
        let small = Initializer::Normal { mean: 0.0, std: 1e-3 };
        OpenVoNet {
            flow_stem: Stem::new(FLOW_CHANNELS, self.stem_channels, d, device),
            film_alpha: zero_linear(),
            film_beta: zero_linear(),
            flow_pos: pos(device),
            flow_blocks: encoder(self.flow_blocks),
            flow3d_stem: Stem::new(FLOW3D_CHANNELS, self.stem_channels, d, device),
            flow3d_pos: pos(device),
            flow3d_blocks: encoder(self.flow3d_blocks),
            context_stem: Stem::new(CONTEXT_CHANNELS, self.stem_channels, d, device),
            context_pos: pos(device),
            context_blocks: encoder(self.context_blocks),
            fuse: LinearConfig::new(2 * d, d).init(device),
            decoder_blocks: encoder(self.decoder_blocks),
            squeeze: LinearConfig::new(d, TOKEN_SUMMARY).init(device),
            hidden: LinearConfig::new(tokens * TOKEN_SUMMARY, self.head_hidden).init(device),
            rotation_head: LinearConfig::new(self.head_hidden, 9).with_initializer(small.clone()).init(device),
            translation_head: LinearConfig::new(self.head_hidden, 3).init(device),
            variance_head: LinearConfig::new(self.head_hidden, 3).with_initializer(small).init(device),
            time_frequencies: self.time_frequencies,
            use_time: self.use_time,
            use_flow3d: self.use_flow3d,
            use_context: self.use_context,
        }
    }
}

/// Input channels of the flow branch: flow (2) and the ray field (2).
const FLOW_CHANNELS: usize = 4;
/// Input channels of the 3D flow branch: S (3) and its mask.
const FLOW3D_CHANNELS: usize = 4;
/// Input channels of the context branch: rays (2), points M (3), depth, depth known.
const CONTEXT_CHANNELS: usize = 7;
/// Numbers each fused token contributes to the heads.
const TOKEN_SUMMARY: usize = 8;
/// Flow is divided by this before the network (grid pixels).
const FLOW_SCALE: f64 = 8.0;
/// Metric quantities (points, depth, 3D flow) are divided by this (metres).
const METRIC_SCALE: f64 = 10.0;
/// 3D flow is clamped to ±this before scaling (metres): far points amplify flow noise.
const FLOW3D_CLAMP: f64 = 20.0;
/// Gain of the rotation head: `A = gain · head + prior · I`.
const FISHER_GAIN: f64 = 500.0;
/// Concentration of the untrained network around the identity.
const FISHER_PRIOR: f64 = 50.0;

/// Four strided convolutions: grid → grid/16, `channels → c, 2c, 4c, width`.
#[derive(Module, Debug)]
pub struct Stem {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    patch: Conv2d,
}

impl Stem {
    fn new(input: usize, c: usize, width: usize, device: &Device) -> Self {
        let conv = |i: usize, o: usize| {
            Conv2dConfig::new([i, o], [3, 3])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device)
        };
        Stem {
            conv1: conv(input, c),
            conv2: conv(c, 2 * c),
            conv3: conv(2 * c, 4 * c),
            patch: Conv2dConfig::new([4 * c, width], [2, 2]).with_stride([2, 2]).init(device),
        }
    }

    /// `[B, C, H, W]` → `[B, width, H/16, W/16]`.
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = gelu(self.conv1.forward(x));
        let x = gelu(self.conv2.forward(x));
        let x = gelu(self.conv3.forward(x));
        self.patch.forward(x)
    }

    /// `[B, C, H, W]` → tokens `[B, (H/16)·(W/16), width]`: with `path` [`StemPath::CpuKernel`]
    /// on the CPU backend without autodiff, by the stems' inference kernel
    /// ([`super::stem_kernel`]); otherwise by burn's operations.
    fn tokens(&self, x: Tensor<4>, path: StemPath) -> Tensor<3> {
        let device = x.device();
        if path == StemPath::CpuKernel && device == Device::flex() && !device.is_autodiff() {
            if let Some(weights) = StemWeights::of([&self.conv1, &self.conv2, &self.conv3, &self.patch]) {
                return weights.tokens(x);
            }
        }
        to_tokens(self.forward(x))
    }
}

/// How the convolution stems run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StemPath {
    /// burn's operations (training: gradients flow through them).
    Burn,
    /// The CPU inference kernel where the tensors are on the CPU backend.
    CpuKernel,
}

/// What the network is given, batched. Pixel quantities are in grid pixels.
#[derive(Debug, Clone)]
pub struct NetInput {
    /// Forward flow `[B, 2, H, W]`.
    pub flow: Tensor<4>,
    /// Depth prior of the first frame `[B, 1, H, W]`, metres, 0 unknown.
    pub depth_previous: Tensor<4>,
    /// Depth prior of the second frame `[B, 1, H, W]`.
    pub depth_current: Tensor<4>,
    /// Intrinsics `(fx, fy, cx, cy)` `[B, 4]`.
    pub intrinsics: Tensor<2>,
    /// Time between the frames, seconds, `[B, 1]`.
    pub dt_s: Tensor<2>,
}

/// What the network predicts, batched.
#[derive(Debug, Clone)]
pub struct NetOutput {
    /// Matrix Fisher parameter of `R = R_previous_from_current`, `[B, 3, 3]`.
    pub fisher: Tensor<3>,
    /// Metric translation `t_previous_from_current` in the previous optical frame, `[B, 3]`.
    pub translation: Tensor<2>,
    /// Log-variance of each translation component (m²), `[B, 3]`.
    pub log_variance: Tensor<2>,
}

/// The geometry-aware context tokens of a pair ([`OpenVoNet::context_tokens`]; none in the
/// ablation without the context encoder).
#[derive(Debug, Clone)]
pub struct ContextTokens(Option<Tensor<3>>);

/// The network.
#[derive(Module, Debug)]
pub struct OpenVoNet {
    flow_stem: Stem,
    film_alpha: Linear,
    film_beta: Linear,
    flow_pos: Param<Tensor<3>>,
    flow_blocks: TransformerEncoder,
    flow3d_stem: Stem,
    flow3d_pos: Param<Tensor<3>>,
    flow3d_blocks: TransformerEncoder,
    context_stem: Stem,
    context_pos: Param<Tensor<3>>,
    context_blocks: TransformerEncoder,
    fuse: Linear,
    decoder_blocks: TransformerEncoder,
    squeeze: Linear,
    hidden: Linear,
    rotation_head: Linear,
    translation_head: Linear,
    variance_head: Linear,
    time_frequencies: usize,
    use_time: bool,
    use_flow3d: bool,
    use_context: bool,
}

/// `PE(Δt) = [Δt, sin(ω_i Δt)…, cos(ω_i Δt)…]`, `ω_i = π·2^i`, `i < k`: `[B, 1]` → `[B, 2k + 1]`.
pub fn time_encoding(dt_s: Tensor<2>, k: usize) -> Tensor<2> {
    let device = dt_s.device();
    let omegas: Vec<f32> = (0..k).map(|i| std::f32::consts::PI * (1u32 << i) as f32).collect();
    let omega = Tensor::<1>::from_floats(omegas.as_slice(), &device).reshape([1, k]);
    let phase = dt_s.clone() * omega;
    Tensor::cat(vec![dt_s, phase.clone().sin(), phase.cos()], 1)
}

/// `[B, C, h, w]` feature map → `[B, h·w, C]` tokens.
fn to_tokens(x: Tensor<4>) -> Tensor<3> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h * w]).swap_dims(1, 2)
}

impl OpenVoNet {
    /// Runs the network, one branch after the other (training: the autodiff graph is built in
    /// one order, so a seeded run repeats exactly).
    pub fn forward(&self, input: NetInput) -> NetOutput {
        let rays = self.rays(&input);
        let path = StemPath::Burn;
        let flow_tokens = self.flow_branch(&input, rays.clone(), path);
        let flow3d_tokens = self.flow3d_branch(&input, path);
        let context = self.context_branch(input.depth_previous.clone(), rays, path);
        self.decode(flow_tokens, flow3d_tokens, context)
    }

    /// Runs the network for inference: its three branches (time-aware flow, 3D flow, context)
    /// side by side on the thread pool (most of their operations are too small to spread over
    /// cores on their own), and on the CPU backend the convolution stems by their inference
    /// kernel ([`super::stem_kernel`]; BENCHMARKS.md has the forward pass with and without). The
    /// outputs are [`OpenVoNet::forward`]'s within rounding.
    pub fn infer(&self, input: NetInput) -> NetOutput {
        let rays = self.rays(&input);
        let path = StemPath::CpuKernel;
        let (flow_tokens, (flow3d_tokens, context)) = rayon::join(
            || self.flow_branch(&input, rays.clone(), path),
            || {
                rayon::join(
                    || self.flow3d_branch(&input, path),
                    || self.context_branch(input.depth_previous.clone(), rays.clone(), path),
                )
            },
        );
        self.decode(flow_tokens, flow3d_tokens, context)
    }

    /// The geometry-aware context tokens for the first frame's depth prior `depth_previous`
    /// `[B, 1, H, W]` seen with `intrinsics` `[B, 4]`: they need no flow, so an estimator can
    /// compute them while the pair's flow is being found ([`OpenVoNet::infer_with_context`]).
    pub fn context_tokens(&self, depth_previous: Tensor<4>, intrinsics: Tensor<2>) -> ContextTokens {
        let [_, _, h, w] = depth_previous.dims();
        ContextTokens(self.context_branch(depth_previous, ray_field(intrinsics, h, w), StemPath::CpuKernel))
    }

    /// [`OpenVoNet::infer`] with the context tokens computed beforehand (from `input`'s first
    /// depth prior and intrinsics): the two flow branches side by side, then the decoder.
    pub fn infer_with_context(&self, input: NetInput, context: ContextTokens) -> NetOutput {
        let rays = self.rays(&input);
        let path = StemPath::CpuKernel;
        let (flow_tokens, flow3d_tokens) =
            rayon::join(|| self.flow_branch(&input, rays, path), || self.flow3d_branch(&input, path));
        self.decode(flow_tokens, flow3d_tokens, context.0)
    }

    /// The ray field of the grid `[B, 2, H, W]`.
    fn rays(&self, input: &NetInput) -> Tensor<4> {
        let [_, _, h, w] = input.flow.dims();
        ray_field(input.intrinsics.clone(), h, w)
    }

    /// Time-aware flow tokens: flow features, FiLM from PE(Δt), self-attention.
    fn flow_branch(&self, input: &NetInput, rays: Tensor<4>, path: StemPath) -> Tensor<3> {
        let b = input.flow.dims()[0];
        let flow_in = Tensor::cat(vec![input.flow.clone() / FLOW_SCALE, rays], 1);
        let mut features = self.flow_stem.tokens(flow_in, path);
        if self.use_time {
            // FiLM on the feature map: each channel (a token's component) scaled and shifted.
            let pe = time_encoding(input.dt_s.clone(), self.time_frequencies);
            let d = features.dims()[2];
            let alpha = self.film_alpha.forward(pe.clone()).reshape([b, 1, d]);
            let beta = self.film_beta.forward(pe).reshape([b, 1, d]);
            features = features.clone() * (alpha + 1.0) + beta;
        }
        self.flow_blocks.forward(TransformerEncoderInput::new(features + self.flow_pos.val()))
    }

    /// 2D-guided 3D flow tokens (`None` in the ablation without them).
    fn flow3d_branch(&self, input: &NetInput, path: StemPath) -> Option<Tensor<3>> {
        if !self.use_flow3d {
            return None;
        }
        let (s, mask) = flow_3d(
            input.flow.clone(),
            input.depth_previous.clone(),
            input.depth_current.clone(),
            input.intrinsics.clone(),
        );
        let s = s.clamp(-FLOW3D_CLAMP, FLOW3D_CLAMP) / METRIC_SCALE;
        let tokens = self.flow3d_stem.tokens(Tensor::cat(vec![s, mask], 1), path) + self.flow3d_pos.val();
        Some(self.flow3d_blocks.forward(TransformerEncoderInput::new(tokens)))
    }

    /// Geometry-aware context tokens over rays, points M = D·r and the first frame's depth
    /// (`None` in the ablation without them).
    fn context_branch(&self, depth: Tensor<4>, rays: Tensor<4>, path: StemPath) -> Option<Tensor<3>> {
        if !self.use_context {
            return None;
        }
        let known = depth.clone().greater_elem(0.0).float();
        let points = Tensor::cat(vec![rays.clone() * depth.clone().repeat_dim(1, 2), depth.clone()], 1) / METRIC_SCALE;
        let x = Tensor::cat(vec![rays, points, depth / METRIC_SCALE, known], 1);
        let tokens = self.context_stem.tokens(x, path) + self.context_pos.val();
        Some(self.context_blocks.forward(TransformerEncoderInput::new(tokens)))
    }

    /// Decoder: the 3D-flow tokens summed with the flow tokens, fused with the context tokens,
    /// self-attention, then the heads.
    fn decode(
        &self,
        flow_tokens: Tensor<3>,
        flow3d_tokens: Option<Tensor<3>>,
        context: Option<Tensor<3>>,
    ) -> NetOutput {
        let b = flow_tokens.dims()[0];
        let time_aware = match flow3d_tokens {
            Some(tokens) => flow_tokens + tokens,
            None => flow_tokens,
        };
        let context = context.unwrap_or_else(|| time_aware.zeros_like());
        let fused = self.fuse.forward(Tensor::cat(vec![time_aware, context], 2));
        let fused = self.decoder_blocks.forward(TransformerEncoderInput::new(fused));
        let summary = self.squeeze.forward(fused);
        let [_, n, k] = summary.dims();
        let hidden = gelu(self.hidden.forward(summary.reshape([b, n * k])));
        let eye = Tensor::<2>::eye(3, &hidden.device()).reshape([1, 3, 3]);
        let fisher = self.rotation_head.forward(hidden.clone()).reshape([b, 3, 3]) * FISHER_GAIN + eye * FISHER_PRIOR;
        let translation = self.translation_head.forward(hidden.clone());
        let log_variance = self.variance_head.forward(hidden).clamp(-14.0, 6.0);
        NetOutput { fisher, translation, log_variance }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_encoding_has_seventeen_numbers() {
        let dev = Device::flex();
        let pe = time_encoding(Tensor::<1>::from_floats([0.1f32, 0.25].as_slice(), &dev).reshape([2, 1]), 8);
        assert_eq!(pe.dims(), [2, 17]);
        let v = pe.try_to_vec_as::<f32>().unwrap();
        assert!((v[0] - 0.1).abs() < 1e-7);
        // sin(π·2^3·0.1), cos(π·2^0·0.1)
        assert!((v[4] - (std::f32::consts::PI * 0.8).sin()).abs() < 1e-5);
        assert!((v[9] - (std::f32::consts::PI * 0.1).cos()).abs() < 1e-5);
    }

    #[test]
    fn time_layers_start_as_the_identity_and_shapes_hold() {
        let dev = Device::flex();
        let config = OpenVoConfig::tiny();
        let net = config.init(&dev);
        let (h, w) = (config.grid_height, config.grid_width);
        let input = |dt: f32| NetInput {
            flow: Tensor::<4>::ones([2, 2, h, w], &dev),
            depth_previous: Tensor::<4>::ones([2, 1, h, w], &dev) * 5.0,
            depth_current: Tensor::<4>::ones([2, 1, h, w], &dev) * 5.0,
            intrinsics: Tensor::<1>::from_floats([80.0f32, 80.0, 79.5, 47.5, 80.0, 80.0, 79.5, 47.5].as_slice(), &dev)
                .reshape([2, 4]),
            dt_s: Tensor::<2>::ones([2, 1], &dev) * dt,
        };
        let a = net.forward(input(0.1));
        let b = net.forward(input(0.4));
        assert_eq!(a.fisher.dims(), [2, 3, 3]);
        assert_eq!(a.translation.dims(), [2, 3]);
        // Zero-initialised FiLM: Δt has no effect before training.
        let diff = (a.translation - b.translation).abs().max().into_scalar::<f32>() as f64;
        assert!(diff < 1e-6, "untrained time layers changed the output by {diff}");
    }

    #[test]
    fn inference_with_the_branches_side_by_side_or_the_context_first_is_the_forward_pass() {
        let dev = Device::flex();
        let config = OpenVoConfig::tiny();
        let net = config.init(&dev);
        let (h, w) = (config.grid_height, config.grid_width);
        let ramp = |c: usize, scale: f32| {
            let values: Vec<f32> = (0..c * h * w).map(|i| scale * ((i % 97) as f32 / 97.0 + 0.5)).collect();
            Tensor::<1>::from_floats(values.as_slice(), &dev).reshape([1, c, h, w])
        };
        let input = NetInput {
            flow: ramp(2, 3.0),
            depth_previous: ramp(1, 8.0),
            depth_current: ramp(1, 7.5),
            intrinsics: Tensor::<1>::from_floats([80.0f32, 80.0, 79.5, 47.5].as_slice(), &dev).reshape([1, 4]),
            dt_s: Tensor::<2>::ones([1, 1], &dev) * 0.1,
        };
        let context = net.context_tokens(input.depth_previous.clone(), input.intrinsics.clone());
        let a = net.forward(input.clone());
        let b = net.infer(input.clone());
        let c = net.infer_with_context(input, context);
        // The two inference orders are the same arithmetic.
        assert_eq!(b.fisher.clone().into_data(), c.fisher.into_data());
        assert_eq!(b.translation.clone().into_data(), c.translation.into_data());
        assert_eq!(b.log_variance.clone().into_data(), c.log_variance.into_data());
        // The stems' inference kernel sums in another order than burn's convolutions.
        let close = |x: Tensor<2>, y: Tensor<2>, what: &str| {
            let scale = x.clone().abs().max().into_scalar::<f32>() as f64;
            let diff = (x - y).abs().max().into_scalar::<f32>() as f64;
            assert!(diff <= 1e-5 * scale.max(1.0), "{what}: off by {diff:e} (values up to {scale})");
        };
        close(a.fisher.reshape([1, 9]), b.fisher.reshape([1, 9]), "fisher");
        close(a.translation, b.translation, "translation");
        close(a.log_variance, b.log_variance, "log variance");
    }
}
