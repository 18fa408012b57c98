//! Deterministic procedural noise: hashed lattice values, smoothly interpolated.

/// Hash of integer lattice coordinates and a seed to `[0, 1)`.
#[inline]
pub fn hash3(x: i64, y: i64, z: i64, seed: u64) -> f32 {
    let mut h = seed ^ 0x9E37_79B9_7F4A_7C15;
    for v in [x as u64, y as u64, z as u64] {
        h ^= v.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h = h.rotate_left(27).wrapping_mul(0x94D0_49BB_1331_11EB);
    }
    h ^= h >> 31;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// 2D value noise with a smooth (C¹) interpolant, in `[0, 1)`.
#[inline]
pub fn value2(x: f64, y: f64, seed: u64) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (smooth((x - x0) as f32), smooth((y - y0) as f32));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let a = hash3(ix, iy, 0, seed);
    let b = hash3(ix + 1, iy, 0, seed);
    let c = hash3(ix, iy + 1, 0, seed);
    let d = hash3(ix + 1, iy + 1, 0, seed);
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

/// Fractal sum of `octaves` octaves of value noise starting at `base_scale` (world units per
/// lattice cell), each octave half the scale and half the amplitude; in `[0, 1)`.
pub fn fbm2(x: f64, y: f64, base_scale: f64, octaves: u32, seed: u64) -> f32 {
    let (mut sum, mut amp, mut norm, mut scale) = (0.0f32, 1.0f32, 0.0f32, base_scale);
    for o in 0..octaves {
        sum += amp * value2(x / scale, y / scale, seed.wrapping_add(o as u64 * 7919));
        norm += amp;
        amp *= 0.5;
        scale *= 0.5;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_bounded() {
        assert_eq!(value2(1.3, -2.7, 5), value2(1.3, -2.7, 5));
        assert_ne!(value2(1.3, -2.7, 5), value2(1.3, -2.7, 6));
        for i in 0..1000 {
            let v = fbm2(i as f64 * 0.37, i as f64 * -0.11, 2.0, 5, 1);
            assert!((0.0..1.0).contains(&v));
        }
        // Continuous: nearby points have nearby values.
        assert!((value2(10.0, 10.0, 3) - value2(10.0001, 10.0, 3)).abs() < 1e-3);
    }
}
