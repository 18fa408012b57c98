//! The convolution stems' inference on the CPU, from their burn weights: three 3×3 stride-2
//! convolutions with GELU, then the 2×2 stride-2 patch convolution, straight to tokens.
//!
//! burn's CPU backend runs these small convolutions slowly (the first, on 4 channels, through
//! a scalar strided loop) and its GELU calls a scalar `erff` per element: the stems were over
//! half of the forward pass. Here each convolution reads its input through three
//! column-shifted copies (one per kernel column), so a tile of 8 output channels × 8
//! neighbouring outputs is one vector load and 8 broadcast multiply-adds per kernel tap, held
//! in AVX registers; GELU uses the rational `erf` approximation of Eigen and XLA (within
//! 4·10⁻⁷ of `erf`; libm's `erff`, which burn calls, within 6·10⁻⁸) over whole planes. The
//! AVX code does the portable code's multiplications and additions in the same order (no fused
//! multiply-add), so the outputs are the same bits on any x86-64 CPU.
//!
//! Training keeps burn's operations (the autodiff graph); [`OpenVoNet::infer`](super::OpenVoNet::infer)
//! uses this on the CPU backend, and the tests hold the two to the same outputs within
//! rounding.

use burn::nn::conv::Conv2d;
use burn::nn::PaddingConfig2d;
use burn::prelude::*;

/// Output channels computed together (each input value read once for all of them).
const CHANNEL_BLOCK: usize = 8;
/// Neighbouring outputs of a row computed together (one AVX register of `f32`).
const LANES: usize = 8;

/// One convolution's weights, `[c_out, c_in, k, k]` row-major, and its bias.
#[derive(Debug, Clone)]
struct ConvWeights {
    c_in: usize,
    c_out: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl ConvWeights {
    /// The weights of `conv` if it is a `kernel`×`kernel` convolution with stride `stride`,
    /// padding `padding` on every side, no dilation or groups, and a bias; `None` otherwise.
    fn of(conv: &Conv2d, kernel: usize, stride: usize, padding: usize) -> Option<Self> {
        let [c_out, c_in, kh, kw] = conv.weight.dims();
        let plain = conv.stride == [stride, stride] && conv.dilation == [1, 1] && conv.groups == 1;
        let padded = match conv.padding {
            PaddingConfig2d::Explicit(top, left, bottom, right) => [top, left, bottom, right] == [padding; 4],
            PaddingConfig2d::Valid => padding == 0,
            PaddingConfig2d::Same => false,
        };
        if !plain || !padded || kh != kernel || kw != kernel {
            return None;
        }
        let bias = conv.bias.as_ref()?.val().into_data().try_into_vec::<f32>().ok()?;
        let weight = conv.weight.val().into_data().try_into_vec::<f32>().ok()?;
        Some(ConvWeights { c_in, c_out, weight, bias })
    }
}

/// A stem's weights, read from its burn module.
#[derive(Debug, Clone)]
pub(crate) struct StemWeights {
    convs: [ConvWeights; 3],
    patch: ConvWeights,
}

impl StemWeights {
    /// The stem's weights, if its layers are the stem's (3×3 stride 2 padding 1, three times,
    /// then 2×2 stride 2 unpadded).
    pub(crate) fn of(layers: [&Conv2d; 4]) -> Option<Self> {
        let convs: Vec<ConvWeights> =
            layers[..3].iter().map(|conv| ConvWeights::of(conv, 3, 2, 1)).collect::<Option<_>>()?;
        let patch = ConvWeights::of(layers[3], 2, 2, 0)?;
        let chained = convs.windows(2).all(|w| w[0].c_out == w[1].c_in) && convs[2].c_out == patch.c_in;
        let convs: [ConvWeights; 3] = convs.try_into().ok()?;
        chained.then_some(StemWeights { convs, patch })
    }

    /// Input channels the stem takes.
    pub(crate) fn channels(&self) -> usize {
        self.convs[0].c_in
    }

    /// Runs the stem on `input` `[B, C, H, W]`: tokens `[B, (H/16)·(W/16), width]`, the
    /// feature map's pixels in row-major order (as `reshape` then `swap_dims(1, 2)` gives).
    pub(crate) fn tokens(&self, input: Tensor<4>) -> Tensor<3> {
        let device = input.device();
        let [batch, channels, height, width] = input.dims();
        assert_eq!(channels, self.channels(), "stem input channels");
        let data = input.into_data().try_into_vec::<f32>().expect("an f32 tensor");
        let plane = channels * height * width;
        let mut tokens = Vec::new();
        let mut grid = (0, 0);
        for b in 0..batch {
            let mut x = data[b * plane..(b + 1) * plane].to_vec();
            let (mut h, mut w) = (height, width);
            for conv in &self.convs {
                let (oh, ow) = (conv3x3_s2_size(h), conv3x3_s2_size(w));
                let mut out = vec![0.0; conv.c_out * oh * ow];
                conv3x3_s2_gelu(&x, h, w, conv, &mut out);
                (x, h, w) = (out, oh, ow);
            }
            grid = (h / 2, w / 2);
            tokens.extend(patch2x2_tokens(&x, h, w, &self.patch));
        }
        let shape = [batch, grid.0 * grid.1, self.patch.c_out];
        Tensor::from_data(TensorData::new(tokens, shape), &device)
    }
}

/// Output size of a 3×3 stride-2 convolution padded by 1.
fn conv3x3_s2_size(n: usize) -> usize {
    n.div_ceil(2)
}

/// `erf` as Eigen and XLA evaluate it in single precision: an odd over an even polynomial on
/// `x` clamped to ±4 (where `erf` is ±1 in `f32`).
#[inline(always)]
#[allow(clippy::excessive_precision)] // the published coefficients, as Eigen writes them
fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = -2.72614225801306e-10_f32;
    p = p * x2 + 2.77068142495902e-08;
    p = p * x2 - 2.10102402082508e-06;
    p = p * x2 - 5.69250639462346e-05;
    p = p * x2 - 7.34990630326855e-04;
    p = p * x2 - 2.95459980854025e-03;
    p = p * x2 - 1.60960333262415e-02;
    let mut q = -1.45660718464996e-05_f32;
    q = q * x2 - 2.13374055278905e-04;
    q = q * x2 - 1.68282697438203e-03;
    q = q * x2 - 7.37332916720468e-03;
    q = q * x2 - 1.42647390514189e-02;
    x * p / q
}

/// GELU, `x·Φ(x)`, in burn's form `0.5·x·(1 + erf(x/√2))`.
#[inline(always)]
fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x / std::f32::consts::SQRT_2))
}

/// A 3×3 stride-2 convolution padded by 1 with its bias, then GELU: `input` `[c_in, h, w]`
/// into `out` `[c_out, ⌈h/2⌉, ⌈w/2⌉]`.
fn conv3x3_s2_gelu(input: &[f32], h: usize, w: usize, conv: &ConvWeights, out: &mut [f32]) {
    let (c_in, c_out) = (conv.c_in, conv.c_out);
    let (oh, ow) = (conv3x3_s2_size(h), conv3x3_s2_size(w));
    assert_eq!(input.len(), c_in * h * w, "convolution input size");
    assert_eq!(out.len(), c_out * oh * ow, "convolution output size");
    // Rows of LANES outputs; each row padded to whole lanes (the padding's outputs dropped).
    let row_len = ow.div_ceil(LANES) * LANES;
    // shifted[((kx·c_in + ci)·h + y)·row_len + ox] = input[ci, y, 2·ox + kx − 1], 0 in the padding.
    let mut shifted = vec![0.0f32; 3 * c_in * h * row_len];
    for kx in 0..3 {
        for ci in 0..c_in {
            for y in 0..h {
                let row = &input[(ci * h + y) * w..][..w];
                let dst = &mut shifted[((kx * c_in + ci) * h + y) * row_len..][..ow];
                // Output ox reads column 2·ox + kx − 1: from ox = 1 for kx = 0.
                let (skip, first) = if kx == 0 { (1, 1) } else { (0, kx - 1) };
                for (d, &v) in dst[skip..].iter_mut().zip(row[first..].iter().step_by(2)) {
                    *d = v;
                }
            }
        }
    }
    // blocked[((block·c_in + ci)·9 + ky·3 + kx)·CHANNEL_BLOCK + j] = weight[block·CHANNEL_BLOCK + j, ci, ky, kx],
    // 0 past the last channel.
    let blocks = c_out.div_ceil(CHANNEL_BLOCK);
    let mut blocked = vec![0.0f32; blocks * c_in * 9 * CHANNEL_BLOCK];
    for co in 0..c_out {
        let (block, j) = (co / CHANNEL_BLOCK, co % CHANNEL_BLOCK);
        for k in 0..c_in * 9 {
            blocked[((block * c_in) * 9 + k) * CHANNEL_BLOCK + j] = conv.weight[co * c_in * 9 + k];
        }
    }
    let mut taps = Vec::with_capacity(c_in * 9);
    for block in 0..blocks {
        let weights = &blocked[block * c_in * 9 * CHANNEL_BLOCK..][..c_in * 9 * CHANNEL_BLOCK];
        for oy in 0..oh {
            // (row of `shifted`, weights) of each kernel tap inside the image.
            taps.clear();
            for ci in 0..c_in {
                for ky in 0..3 {
                    let Some(iy) = (2 * oy + ky).checked_sub(1).filter(|&iy| iy < h) else { continue };
                    for kx in 0..3 {
                        taps.push((((kx * c_in + ci) * h + iy) * row_len, (ci * 9 + ky * 3 + kx) * CHANNEL_BLOCK));
                    }
                }
            }
            row_tiles(&shifted, weights, &taps, row_len, |lane0, acc| {
                let valid = LANES.min(ow - lane0);
                for (j, a) in acc.iter().enumerate().take(c_out - block * CHANNEL_BLOCK) {
                    let co = block * CHANNEL_BLOCK + j;
                    let bias = conv.bias[co];
                    for (d, &a) in out[(co * oh + oy) * ow + lane0..][..valid].iter_mut().zip(a) {
                        *d = a + bias;
                    }
                }
            });
        }
    }
    gelu_in_place(out);
}

/// The tiles of one output row: for each `lane0` in steps of `LANES` below `row_len`,
/// `CHANNEL_BLOCK` output channels × `LANES` neighbouring outputs,
/// `Σ weights[w + j] · shifted[v + lane0 + l]` over the `(v, w)` of `taps` in their order,
/// handed to `store`.
fn row_tiles(
    shifted: &[f32],
    weights: &[f32],
    taps: &[(usize, usize)],
    row_len: usize,
    mut store: impl FnMut(usize, &[[f32; LANES]; CHANNEL_BLOCK]),
) {
    assert!(row_len.is_multiple_of(LANES), "rows of whole lanes");
    for &(v, w) in taps {
        assert!(v + row_len <= shifted.len() && w + CHANNEL_BLOCK <= weights.len(), "tap out of range");
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        for lane0 in (0..row_len).step_by(LANES) {
            // SAFETY: the CPU has AVX; every tap's loads are in range (checked above).
            store(lane0, &unsafe { tile_avx(shifted, weights, taps, lane0) });
        }
        return;
    }
    for lane0 in (0..row_len).step_by(LANES) {
        store(lane0, &tile(shifted, weights, taps, lane0));
    }
}

/// One tile of [`row_tiles`].
fn tile(shifted: &[f32], weights: &[f32], taps: &[(usize, usize)], lane0: usize) -> [[f32; LANES]; CHANNEL_BLOCK] {
    let mut acc = [[0.0f32; LANES]; CHANNEL_BLOCK];
    for &(v, w) in taps {
        let row = &shifted[v + lane0..][..LANES];
        for (j, a) in acc.iter_mut().enumerate() {
            let weight = weights[w + j];
            for (a, &x) in a.iter_mut().zip(row) {
                *a += weight * x;
            }
        }
    }
    acc
}

/// [`tile`] in AVX registers: the same multiplications and additions in the same order.
///
/// # Safety
/// The CPU has AVX and, for every `(v, w)` of `taps`, `v + lane0 + LANES ≤ shifted.len()` and
/// `w + CHANNEL_BLOCK ≤ weights.len()`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn tile_avx(
    shifted: &[f32],
    weights: &[f32],
    taps: &[(usize, usize)],
    lane0: usize,
) -> [[f32; LANES]; CHANNEL_BLOCK] {
    use std::arch::x86_64::*;
    let mut acc = [_mm256_setzero_ps(); CHANNEL_BLOCK];
    for &(v, w) in taps {
        let row = _mm256_loadu_ps(shifted.as_ptr().add(v + lane0));
        for (j, a) in acc.iter_mut().enumerate() {
            let weight = _mm256_broadcast_ss(&*weights.as_ptr().add(w + j));
            *a = _mm256_add_ps(*a, _mm256_mul_ps(weight, row));
        }
    }
    let mut out = [[0.0f32; LANES]; CHANNEL_BLOCK];
    for (o, a) in out.iter_mut().zip(acc) {
        _mm256_storeu_ps(o.as_mut_ptr(), a);
    }
    out
}

/// [`gelu`] of every value.
fn gelu_in_place(values: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { gelu_in_place_avx2(values) };
    }
    values.iter_mut().for_each(|v| *v = gelu(*v));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gelu_in_place_avx2(values: &mut [f32]) {
    values.iter_mut().for_each(|v| *v = gelu(*v));
}

/// The 2×2 stride-2 patch convolution with its bias: `input` `[c_in, h, w]` → tokens
/// `[(h/2)·(w/2), c_out]`.
fn patch2x2_tokens(input: &[f32], h: usize, w: usize, patch: &ConvWeights) -> Vec<f32> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { patch2x2_tokens_avx2(input, h, w, patch) };
    }
    patch2x2_tokens_body(input, h, w, patch)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn patch2x2_tokens_avx2(input: &[f32], h: usize, w: usize, patch: &ConvWeights) -> Vec<f32> {
    patch2x2_tokens_body(input, h, w, patch)
}

#[inline(always)]
fn patch2x2_tokens_body(input: &[f32], h: usize, w: usize, patch: &ConvWeights) -> Vec<f32> {
    let (c_in, c_out) = (patch.c_in, patch.c_out);
    assert_eq!(input.len(), c_in * h * w, "patch input size");
    // transposed[(ci·4 + ky·2 + kx)·c_out + co] = weight[co, ci, ky, kx]
    let mut transposed = vec![0.0f32; 4 * c_in * c_out];
    for co in 0..c_out {
        for k in 0..4 * c_in {
            transposed[k * c_out + co] = patch.weight[co * 4 * c_in + k];
        }
    }
    let (ph, pw) = (h / 2, w / 2);
    let mut tokens = vec![0.0f32; ph * pw * c_out];
    for py in 0..ph {
        for px in 0..pw {
            let token = &mut tokens[(py * pw + px) * c_out..][..c_out];
            for ci in 0..c_in {
                for ky in 0..2 {
                    for kx in 0..2 {
                        let v = input[(ci * h + 2 * py + ky) * w + 2 * px + kx];
                        let column = &transposed[(ci * 4 + ky * 2 + kx) * c_out..][..c_out];
                        for (t, &c) in token.iter_mut().zip(column) {
                            *t += v * c;
                        }
                    }
                }
            }
            for (t, &b) in token.iter_mut().zip(&patch.bias) {
                *t += b;
            }
        }
    }
    tokens
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::activation;
    use burn::tensor::Distribution;

    #[test]
    fn erf_is_within_four_tenths_of_a_millionth_of_the_exact_one() {
        let worst = (-6000..=6000)
            .map(|i| i as f32 * 1e-3)
            .map(|x| (erf(x) as f64 - libm::erf(x as f64)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 4e-7, "erf off by {worst:e}");
        assert_eq!(erf(0.0), 0.0);
        assert_eq!(erf(10.0), 1.0);
        assert_eq!(erf(-10.0), -1.0);
        assert!(gelu(f32::NAN).is_nan());
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx_tiles_are_the_portable_ones_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx") {
            return;
        }
        let values = |n: usize, seed: u32| -> Vec<f32> {
            (0..n)
                .map(|i| ((i as u32).wrapping_mul(2654435761).wrapping_add(seed) >> 8) as f32 / 65536.0 - 128.0)
                .collect()
        };
        let (shifted, weights) = (values(4000, 1), values(900, 2));
        let taps: Vec<(usize, usize)> = (0..90).map(|k| ((k * 37) % 3900, (k * 7) % 890)).collect();
        for lane0 in [0, 8, 48] {
            let portable = tile(&shifted, &weights, &taps, lane0);
            // SAFETY: AVX is there; the taps stay 8 below the ends.
            let avx = unsafe { tile_avx(&shifted, &weights, &taps, lane0) };
            let bits = |t: [[f32; LANES]; CHANNEL_BLOCK]| t.concat().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(portable), bits(avx), "lane {lane0}");
        }
        let mut a = values(1000, 3);
        let mut b = a.clone();
        gelu_in_place(&mut a);
        b.iter_mut().for_each(|v| *v = gelu(*v));
        assert_eq!(a, b);
    }

    fn stem_layers(c_in: usize, device: &Device) -> [Conv2d; 4] {
        let conv = |i: usize, o: usize| {
            Conv2dConfig::new([i, o], [3, 3])
                .with_stride([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(device)
        };
        [conv(c_in, 8), conv(8, 12), conv(12, 16), Conv2dConfig::new([16, 24], [2, 2]).with_stride([2, 2]).init(device)]
    }

    /// The stem by burn's operations: `[B, C, H, W]` → `[B, h·w, width]`.
    fn burn_tokens(layers: &[Conv2d; 4], x: Tensor<4>) -> Tensor<3> {
        let x = activation::gelu(layers[0].forward(x));
        let x = activation::gelu(layers[1].forward(x));
        let x = activation::gelu(layers[2].forward(x));
        let x = layers[3].forward(x);
        let [b, c, h, w] = x.dims();
        x.reshape([b, c, h * w]).swap_dims(1, 2)
    }

    #[test]
    fn the_stem_gives_burns_tokens_at_even_and_odd_sizes() {
        let device = Device::flex();
        for (c_in, h, w) in [(4, 96, 160), (7, 50, 37), (3, 17, 33)] {
            let layers = stem_layers(c_in, &device);
            let x = Tensor::<4>::random([2, c_in, h, w], Distribution::Normal(0.0, 2.0), &device);
            let expected = burn_tokens(&layers, x.clone());
            let weights = StemWeights::of([&layers[0], &layers[1], &layers[2], &layers[3]]).unwrap();
            let got = weights.tokens(x);
            assert_eq!(got.dims(), expected.dims(), "{c_in}×{h}×{w}");
            let scale = expected.clone().abs().max().into_scalar::<f32>() as f64;
            let diff = (got - expected).abs().max().into_scalar::<f32>() as f64;
            assert!(diff < 2e-6 * scale.max(1.0), "{c_in}×{h}×{w}: off by {diff:e} (outputs up to {scale})");
        }
    }

    #[test]
    fn layers_that_are_not_the_stems_are_declined() {
        let device = Device::flex();
        let layers = stem_layers(4, &device);
        let unpadded = Conv2dConfig::new([4, 8], [3, 3]).with_stride([2, 2]).init(&device);
        assert!(StemWeights::of([&unpadded, &layers[1], &layers[2], &layers[3]]).is_none());
        let no_bias = Conv2dConfig::new([8, 12], [3, 3])
            .with_stride([2, 2])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .with_bias(false)
            .init(&device);
        assert!(StemWeights::of([&layers[0], &no_bias, &layers[2], &layers[3]]).is_none());
        assert!(StemWeights::of([&layers[0], &layers[2], &layers[1], &layers[3]]).is_none());
    }
}
