//! Optical flow on real camera images, not the renderer's: a frame of the KITTI 06 clip and one of
//! the 7-Scenes stretch (`../shared/data/`, read from there only), each warped onto a second view
//! by the homography a tilted plane induces under a known camera motion, so that the exact flow
//! is known at every pixel. (benches/flow_independent.py measures the same against OpenCV's DIS.)

mod common;

use std::path::PathBuf;

use nalgebra::{Matrix3, Rotation3, Vector3};
use openvo::core::frame::GrayImage;
use openvo::priors::flow::{dense_flow, end_point_error, FlowField, FlowParams};
use openvo::priors::pyramid::ImageF32;

/// The shared data's folder, or `None` where it is absent.
fn shared_data() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    dir.is_dir().then_some(dir)
}

/// A real grey image of the shared data.
fn shared_image(data: &std::path::Path, relative: &str) -> ImageF32 {
    let img = image::open(data.join(relative)).unwrap_or_else(|e| panic!("{relative}: {e}")).to_luma8();
    let (w, h) = img.dimensions();
    ImageF32::from_gray(&GrayImage::new(w, h, img.into_raw()).expect("pixels"))
}

/// The homography taking a pixel of the first view to the second: a plane at unit distance,
/// tilted 20° and 10° about the camera's x and y axes, seen by a camera of focal length `f`
/// (principal point `c`) that turns 0.6°, 1.2° and 0.4° about its x, y and optical axes and moves
/// 4 % of the plane's distance along its optical axis and 2 % across it.
fn homography(f: f64, c: (f64, f64)) -> Matrix3<f64> {
    let k = Matrix3::new(f, 0.0, c.0, 0.0, f, c.1, 0.0, 0.0, 1.0);
    let turn = Rotation3::from_euler_angles(0.6f64.to_radians(), 1.2f64.to_radians(), 0.4f64.to_radians());
    let tilt = Rotation3::from_euler_angles(20f64.to_radians(), 10f64.to_radians(), 0.0);
    let normal = tilt * Vector3::z();
    let t = Vector3::new(0.02, 0.0, -0.04);
    k * (turn.matrix() - t * normal.transpose()) * k.try_inverse().expect("intrinsics")
}

fn apply(h: &Matrix3<f64>, x: f64, y: f64) -> Option<(f64, f64)> {
    let p = h * Vector3::new(x, y, 1.0);
    (p.z > 1e-9).then(|| (p.x / p.z, p.y / p.z))
}

/// The second view (bilinear, replicated border) and the mean end-point error of each preset's
/// flow over the pixels whose target stays in view.
fn end_point_errors(first: &ImageF32, h: &Matrix3<f64>, presets: &[FlowParams]) -> Vec<f64> {
    let (w, ht) = (first.width, first.height);
    let inverse = h.try_inverse().expect("homography");
    let mut second = first.clone();
    for y in 0..ht {
        for x in 0..w {
            let (sx, sy) = apply(&inverse, x as f64, y as f64).unwrap_or((-1.0, -1.0));
            second.data[y * w + x] = first.sample(sx as f32, sy as f32);
        }
    }
    let mut exact = FlowField { width: w, height: ht, u: vec![0.0; w * ht], v: vec![0.0; w * ht] };
    let mut in_view = vec![false; w * ht];
    for y in 0..ht {
        for x in 0..w {
            let Some((tx, ty)) = apply(h, x as f64, y as f64) else { continue };
            let i = y * w + x;
            (exact.u[i], exact.v[i]) = ((tx - x as f64) as f32, (ty - y as f64) as f32);
            in_view[i] = tx >= 0.0 && ty >= 0.0 && tx <= (w - 1) as f64 && ty <= (ht - 1) as f64;
        }
    }
    presets
        .iter()
        .map(|params| end_point_error(&dense_flow(first, &second, params).expect("flow"), &exact, Some(&in_view)))
        .collect()
}

#[test]
fn real_images_warped_by_a_known_homography_get_accurate_flow() {
    // These pairs measure 0.12 and 0.14 px with the accurate preset, 0.29 and 0.34 px with
    // medium (OpenCV's DIS MEDIUM has 0.15 px on such pairs, BENCHMARKS.md).
    let cases = [
        // (image, focal length, principal point, accurate's and medium's bound in px)
        ("kitti/06_f0000-0050/image_0/000020.png", 707.09, (601.89, 183.11), 0.25, 0.5),
        ("7scenes/redkitchen_f0000-0598_15hz/image_2/000150.jpg", 585.0, (320.0, 240.0), 0.25, 0.5),
    ];
    let Some(data) = shared_data() else {
        return common::skip("../shared/data is absent (real frames, shared data only)");
    };
    for (relative, f, c, accurate_bound, medium_bound) in cases {
        let first = shared_image(&data, relative);
        let errors = end_point_errors(&first, &homography(f, c), &[FlowParams::ACCURATE, FlowParams::MEDIUM]);
        let (accurate, medium) = (errors[0], errors[1]);
        eprintln!("{relative}: accurate {accurate:.3} px, medium {medium:.3} px");
        assert!(accurate < accurate_bound, "{relative}: accurate preset's end-point error {accurate:.3} px");
        assert!(medium < medium_bound, "{relative}: medium preset's end-point error {medium:.3} px");
        assert!(accurate < medium, "{relative}: accurate {accurate:.3} px is no better than medium {medium:.3} px");
    }
}
