//! Point tracks from dense flow: a tracked pixel moves by the forward flow and must come back
//! by the backward flow (the forward–backward check drops occluded, moving-edge and ambiguous
//! pixels); new tracks start on the most textured pixel of every grid cell no track holds.

use nalgebra::Vector2;
use rayon::prelude::*;

use crate::priors::flow::{FlowField, LevelFlow};
use crate::priors::pyramid::ImageF32;

/// Settings of the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Side of the grid cells new tracks start in, pixels: about one track a cell. At 640 px
    /// wide, 12 px cells (about 1700 cells) tracked the development drives (synthetic seeds
    /// 201–203, 60° and 90°, 5 Hz) 2–18 % more accurately than 20 px cells (t_err 0.89–2.79 %
    /// against 0.91–3.12 %), the road's scale resting on more road points.
    pub cell: usize,
    /// A tracked pixel must come back within this of where it started, pixels.
    pub forward_backward_px: f32,
    /// Tracks closer than this to the border are dropped, pixels.
    pub margin: f64,
    /// Cells whose best pixel has a gradient below this (grey levels a pixel) get no track:
    /// flat sky and road paint interiors track badly.
    pub min_gradient: f32,
    /// Half the side of the patch each track's flow is refined on ([`refine`]), pixels (0: the
    /// flow as it is). On the development drives (synthetic seeds 201–203, 2.5–10 Hz, 60–110°
    /// FoV, the window estimator) 6 (13 × 13 patches) gave a mean t_err of 0.96 %, 4 gave 1.23 %,
    /// 8 gave 0.95 % at twice 6's cost; without refinement 1.79 %.
    pub refine_half: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig { cell: 12, forward_backward_px: 1.0, margin: 2.0, min_gradient: 4.0, refine_half: 6 }
    }
}

/// Where `pixel` moves by `forward`, if `backward` brings it back within the check's limit and it
/// stays inside the image. With a `predicted` flow, `forward` and `backward` are the flow to and
/// from the next image warped back by the prediction ([`warp_by`]): the pixel moves by the
/// residual flow, then by the prediction from there. `images` (the previous image, the one the
/// forward flow goes into): the residual move is refined on the pixel's own patch ([`refine`]).
pub fn follow(
    pixel: &Vector2<f64>,
    forward: &LevelFlow,
    backward: &LevelFlow,
    predicted: Option<&FlowField>,
    images: Option<(&ImageF32, &ImageF32)>,
    config: &TrackerConfig,
) -> Option<Vector2<f64>> {
    let (w, h) = (forward.width as f64, forward.height as f64);
    let inside = |p: &Vector2<f64>| {
        p.x >= config.margin && p.y >= config.margin && p.x <= w - 1.0 - config.margin && p.y <= h - 1.0 - config.margin
    };
    if !inside(pixel) {
        return None;
    }
    let (u, v) = forward.sample(pixel.x as f32, pixel.y as f32);
    let moved = Vector2::new(pixel.x + u as f64, pixel.y + v as f64);
    if !moved.iter().all(|c| c.is_finite()) || !inside(&moved) {
        return None;
    }
    let (bu, bv) = backward.sample(moved.x as f32, moved.y as f32);
    if (u + bu).hypot(v + bv) > config.forward_backward_px {
        return None;
    }
    let moved = match images {
        Some((template, image)) if config.refine_half > 0 => {
            let refined = refine(template, pixel, image, &moved, config.refine_half);
            if !inside(&refined) {
                return None;
            }
            refined
        }
        _ => moved,
    };
    let Some(predicted) = predicted else { return Some(moved) };
    let (pu, pv) = predicted.sample(moved.x as f32, moved.y as f32);
    let landed = Vector2::new(moved.x + pu as f64, moved.y + pv as f64);
    (landed.iter().all(|c| c.is_finite()) && inside(&landed)).then_some(landed)
}

/// `image` sampled at every pixel moved by `flow` (bilinear, clamped at the border): the next
/// image seen back from the previous one's pixels, so that the flow left between it and the
/// previous image is what the prediction missed — small, where dense flow is accurate (DIS
/// underestimates large displacements: on synthetic roads, flow of 50–70 px by a quarter, of
/// 140–200 px by three quarters, and 13–16 px by 7 %).
pub fn warp_by(image: &ImageF32, flow: &FlowField) -> ImageF32 {
    let mut data = vec![0.0; image.width * image.height];
    data.par_chunks_mut(image.width.max(1)).enumerate().for_each(|(y, row)| {
        for (x, value) in row.iter_mut().enumerate() {
            let (u, v) = flow.at(x.min(flow.width - 1), y.min(flow.height - 1));
            *value = image.sample(x as f32 + u, y as f32 + v);
        }
    });
    ImageF32 { width: image.width, height: image.height, data }
}

/// The place in `image` of the patch of `template` around `pixel`, found by Lucas–Kanade
/// (inverse compositional, translation only) from `start`, where the patch has texture both
/// ways and the search converges within [`REFINE_MAX_PX`] of `start`; else `start`. Dense flow
/// smooths each pixel's motion with its neighbours' and stops short of large ones (DIS finds
/// 75–93 % of a road's motion); the patch's own alignment does not. With the next image warped
/// back by a prediction ([`warp_by`]) the patch's motion left is a small shift, which a
/// translation models well even where the road expands.
pub fn refine(
    template: &ImageF32,
    pixel: &Vector2<f64>,
    image: &ImageF32,
    start: &Vector2<f64>,
    half: usize,
) -> Vector2<f64> {
    let half = half as isize;
    let (px, py) = (pixel.x as f32, pixel.y as f32);
    let side = (2 * half + 1) as usize;
    let mut patch = Vec::with_capacity(side * side);
    // The template around the patch, one pixel wider on each side for the gradients: a grid of
    // samples where it lies inside the image, else each sample clamped at the border.
    let wide = side + 2;
    let around = template.grid(px - half as f32 - 1.0, py - half as f32 - 1.0, wide).unwrap_or_else(|| {
        (0..wide * wide)
            .map(|i| {
                template.sample(px + (i % wide) as f32 - half as f32 - 1.0, py + (i / wide) as f32 - half as f32 - 1.0)
            })
            .collect()
    });
    let (mut hxx, mut hxy, mut hyy) = (0.0f64, 0.0f64, 0.0f64);
    for j in 1..=side {
        for i in 1..=side {
            let at = |di: usize, dj: usize| around[(j + dj - 1) * wide + i + di - 1];
            let gx = 0.5 * (at(2, 1) - at(0, 1));
            let gy = 0.5 * (at(1, 2) - at(1, 0));
            patch.push((at(1, 1), gx, gy));
            hxx += (gx * gx) as f64;
            hxy += (gx * gy) as f64;
            hyy += (gy * gy) as f64;
        }
    }
    let det = hxx * hyy - hxy * hxy;
    let trace = hxx + hyy;
    // The smaller eigenvalue of the structure tensor: an edge's (or a flat patch's) is near
    // zero, and its shift along the edge is not measured.
    let min_eigen = 0.5 * (trace - (trace * trace - 4.0 * det).max(0.0).sqrt());
    if min_eigen < REFINE_MIN_EIGEN * patch.len() as f64 {
        return *start;
    }
    let mut at = *start;
    for _ in 0..REFINE_ITERATIONS {
        let (mut bx, mut by) = (0.0f64, 0.0f64);
        let (ax, ay) = (at.x as f32 - half as f32, at.y as f32 - half as f32);
        let seen = image.grid(ax, ay, side).unwrap_or_else(|| {
            (0..side * side).map(|i| image.sample(ax + (i % side) as f32, ay + (i / side) as f32)).collect()
        });
        for (&(t, gx, gy), &value) in patch.iter().zip(&seen) {
            let e = (value - t) as f64;
            bx += gx as f64 * e;
            by += gy as f64 * e;
        }
        let step = Vector2::new(hyy * bx - hxy * by, hxx * by - hxy * bx) / det;
        at -= step;
        if (at - start).norm() > REFINE_MAX_PX || !at.iter().all(|c| c.is_finite()) {
            return *start;
        }
        if step.norm() < 0.01 {
            break;
        }
    }
    at
}

/// Lucas–Kanade iterations of [`refine`] at most.
const REFINE_ITERATIONS: usize = 8;
/// [`refine`] keeps the flow's place when its search goes further than this from it, pixels (a
/// search that wanders further has locked onto another patch). On the development drives
/// ([`TrackerConfig::refine_half`]) 4 gave a mean t_err of 1.23 % at 9 × 9 patches, 1.5 gave 1.32 %;
/// 8 at 13 × 13 patches 0.98 % against 4's 0.96 %.
const REFINE_MAX_PX: f64 = 4.0;
/// A patch whose structure tensor's smaller eigenvalue is under this (squared grey levels a
/// pixel, a pixel's gradient of 2 grey levels) is not refined.
const REFINE_MIN_EIGEN: f64 = 4.0;

/// Pixels to start new tracks at: in each grid cell of `image` holding none of `occupied`, its
/// pixel of the largest gradient (when above the configured minimum).
pub fn new_track_pixels(image: &ImageF32, occupied: &[Vector2<f64>], config: &TrackerConfig) -> Vec<Vector2<f64>> {
    let cell = config.cell.max(4);
    let (cols, rows) = (image.width / cell, image.height / cell);
    let mut taken = vec![false; cols * rows];
    for p in occupied {
        let (cx, cy) = ((p.x.max(0.0) as usize) / cell, (p.y.max(0.0) as usize) / cell);
        if cx < cols && cy < rows {
            taken[cy * cols + cx] = true;
        }
    }
    let mut out = Vec::new();
    for cy in 0..rows {
        for cx in 0..cols {
            if taken[cy * cols + cx] {
                continue;
            }
            let mut best = (config.min_gradient, None);
            // Every second pixel of the cell's interior, gradient by central differences.
            for y in (cy * cell + 1..(cy + 1) * cell - 1).step_by(2) {
                for x in (cx * cell + 1..(cx + 1) * cell - 1).step_by(2) {
                    let (xi, yi) = (x as isize, y as isize);
                    let gx = image.at(xi + 1, yi) - image.at(xi - 1, yi);
                    let gy = image.at(xi, yi + 1) - image.at(xi, yi - 1);
                    let g = 0.5 * gx.hypot(gy);
                    if g > best.0 {
                        best = (g, Some(Vector2::new(x as f64, y as f64)));
                    }
                }
            }
            out.extend(best.1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(w: usize, h: usize, u: f32, v: f32) -> FlowField {
        FlowField { width: w, height: h, u: vec![u; w * h], v: vec![v; w * h] }
    }

    #[test]
    fn a_pixel_follows_a_consistent_flow_and_not_an_inconsistent_one() {
        let (fwd, bwd) = (LevelFlow::full(uniform(64, 48, 3.0, -2.0)), LevelFlow::full(uniform(64, 48, -3.0, 2.0)));
        let config = TrackerConfig::default();
        let p = Vector2::new(20.0, 20.0);
        assert_eq!(follow(&p, &fwd, &bwd, None, None, &config), Some(Vector2::new(23.0, 18.0)));
        // Backward flow that does not return it (an occlusion): dropped.
        assert_eq!(follow(&p, &fwd, &LevelFlow::full(uniform(64, 48, -1.0, 2.0)), None, None, &config), None);
        // Carried out of the image: dropped.
        assert_eq!(follow(&Vector2::new(61.0, 20.0), &fwd, &bwd, None, None, &config), None);
        // After a prediction of (10, 4), the residual flow's move and then the prediction's.
        let predicted = uniform(64, 48, 10.0, 4.0);
        assert_eq!(follow(&p, &fwd, &bwd, Some(&predicted), None, &config), Some(Vector2::new(33.0, 22.0)));
    }

    /// A smooth texture (sums of sines), shifted by `(sx, sy)`: pixel `p` of the first image is
    /// at `p + (sx, sy)` in the second.
    fn texture(w: usize, h: usize, sx: f32, sy: f32, stripes_only: bool) -> ImageF32 {
        let value = |x: f32, y: f32| {
            let stripes = 60.0 * (0.45 * x).sin() + 30.0 * (0.13 * x + 1.0).sin();
            if stripes_only {
                128.0 + stripes
            } else {
                128.0 + stripes + 50.0 * (0.37 * y + 0.5).sin() + 25.0 * (0.21 * (x + y)).cos()
            }
        };
        let data = (0..w * h).map(|i| value((i % w) as f32 - sx, (i / w) as f32 - sy)).collect();
        ImageF32 { width: w, height: h, data }
    }

    #[test]
    fn refinement_finds_the_shift_the_flow_missed_where_the_patch_has_texture_both_ways() {
        let (w, h) = (96, 64);
        let (first, second) = (texture(w, h, 0.0, 0.0, false), texture(w, h, 2.3, -1.7, false));
        let pixel = Vector2::new(40.0, 30.0);
        // The flow stopped 0.8, 0.6 px short of the truth.
        let start = Vector2::new(41.5, 28.9);
        let refined = refine(&first, &pixel, &second, &start, 6);
        assert!((refined - Vector2::new(42.3, 28.3)).norm() < 0.05, "{refined:?}");
        // Vertical stripes: the shift along them is not measured, the flow's place is kept.
        let (first, second) = (texture(w, h, 0.0, 0.0, true), texture(w, h, 2.3, -1.7, true));
        assert_eq!(refine(&first, &pixel, &second, &start, 6), start);
        // A start further off than the search goes: kept.
        let far = Vector2::new(50.0, 30.0);
        assert_eq!(refine(&texture(w, h, 0.0, 0.0, false), &pixel, &texture(w, h, 2.3, -1.7, false), &far, 6), far);
    }

    #[test]
    fn the_warped_image_is_the_next_one_seen_from_the_previous_pixels() {
        let (w, h) = (32, 24);
        let image = ImageF32 { width: w, height: h, data: (0..w * h).map(|i| (i % w) as f32).collect() };
        let warped = warp_by(&image, &uniform(w, h, 3.0, 1.0));
        // Grey level = column: each pixel sees the column 3 to its right (clamped at the border).
        assert_eq!(warped.at(5, 5), 8.0);
        assert_eq!(warped.at(30, 5), 31.0);
    }

    #[test]
    fn new_tracks_start_in_free_textured_cells_only() {
        let (w, h) = (80, 40);
        // Texture (a checkerboard of 3-pixel squares) in the left half, flat in the right.
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                if x < 40 && (x / 3 + y / 3) % 2 == 0 {
                    200.0
                } else {
                    50.0
                }
            })
            .collect();
        let image = ImageF32 { width: w, height: h, data };
        let config = TrackerConfig { cell: 20, ..TrackerConfig::default() };
        let occupied = [Vector2::new(5.0, 5.0)];
        let pixels = new_track_pixels(&image, &occupied, &config);
        // 4 × 2 cells; the right half flat, the top-left one taken: 3 new tracks, each in its cell.
        assert_eq!(pixels.len(), 3, "{pixels:?}");
        assert!(pixels.iter().all(|p| p.x < 40.0 && !(p.x < 20.0 && p.y < 20.0)));
    }
}
