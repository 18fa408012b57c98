//! Top-view trajectory plots (SVG and PNG): ground truth in grey, the estimate coloured by its
//! per-frame position error (green → red).

use std::fmt::Write as _;

use nalgebra::Vector3;

const SIZE: u32 = 800;
const MARGIN: f64 = 40.0;

/// Picks the two axes with the largest ground-truth extent (the ground plane for KITTI's camera
/// frame and for REP-103 odometry alike) and maps both trajectories to pixel coordinates.
struct Projection {
    axes: (usize, usize),
    min: (f64, f64),
    scale: f64,
}

impl Projection {
    fn new(gt: &[Vector3<f64>], est: &[Vector3<f64>]) -> Self {
        let range = |k: usize| {
            let lo = gt.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min);
            let hi = gt.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max);
            hi - lo
        };
        let mut order = [0usize, 1, 2];
        order.sort_by(|a, b| range(*b).total_cmp(&range(*a)));
        let axes = (order[0].min(order[1]), order[0].max(order[1]));
        let all = gt.iter().chain(est).filter(|p| p.iter().all(|v| v.is_finite()));
        let (mut lo, mut hi) = ((f64::INFINITY, f64::INFINITY), (f64::NEG_INFINITY, f64::NEG_INFINITY));
        for p in all {
            lo = (lo.0.min(p[axes.0]), lo.1.min(p[axes.1]));
            hi = (hi.0.max(p[axes.0]), hi.1.max(p[axes.1]));
        }
        let span = (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-3);
        let scale = (SIZE as f64 - 2.0 * MARGIN) / span;
        // Centre the narrower axis.
        let min = ((lo.0 + hi.0) / 2.0 - span / 2.0, (lo.1 + hi.1) / 2.0 - span / 2.0);
        Projection { axes, min, scale }
    }

    fn pixel(&self, p: &Vector3<f64>) -> (f64, f64) {
        let x = MARGIN + (p[self.axes.0] - self.min.0) * self.scale;
        let y = SIZE as f64 - MARGIN - (p[self.axes.1] - self.min.1) * self.scale;
        (x, y)
    }
}

fn error_colour(error: f64, max_error: f64) -> [u8; 3] {
    let a = if max_error > 0.0 { (error / max_error).clamp(0.0, 1.0) } else { 0.0 };
    [(255.0 * a) as u8, (200.0 * (1.0 - a)) as u8, 40]
}

/// An SVG top view.
pub fn svg(gt: &[Vector3<f64>], est: &[Vector3<f64>], errors: &[f64], title: &str) -> String {
    let proj = Projection::new(gt, est);
    let max_error = errors.iter().copied().fold(0.0, f64::max);
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{SIZE}" height="{SIZE}" viewBox="0 0 {SIZE} {SIZE}">"#
    );
    let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let points: Vec<String> = gt.iter().map(|p| proj.pixel(p)).map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
    let _ = writeln!(
        out,
        r#"<polyline fill="none" stroke="rgb(136,136,136)" stroke-width="3" points="{}"/>"#,
        points.join(" ")
    );
    for (i, pair) in est.windows(2).enumerate() {
        let ((x0, y0), (x1, y1)) = (proj.pixel(&pair[0]), proj.pixel(&pair[1]));
        let [r, g, b] = error_colour(errors.get(i + 1).copied().unwrap_or(0.0), max_error);
        let _ = writeln!(
            out,
            r#"<line x1="{x0:.1}" y1="{y0:.1}" x2="{x1:.1}" y2="{y1:.1}" stroke="rgb({r},{g},{b})" stroke-width="2"/>"#
        );
    }
    let axis = ["x", "y", "z"];
    let _ = writeln!(
        out,
        r#"<text x="10" y="20" font-family="sans-serif" font-size="14">{} — grey: ground truth; estimate green→red by position error (max {max_error:.2} m); axes {} (right), {} (up); 1 px = {:.3} m</text>"#,
        xml_escape(title),
        axis[proj.axes.0],
        axis[proj.axes.1],
        1.0 / proj.scale
    );
    out.push_str("</svg>\n");
    out
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// A PNG top view (RGB pixels, no text).
pub fn png(gt: &[Vector3<f64>], est: &[Vector3<f64>], errors: &[f64]) -> image::RgbImage {
    let proj = Projection::new(gt, est);
    let max_error = errors.iter().copied().fold(0.0, f64::max);
    let mut img = image::RgbImage::from_pixel(SIZE, SIZE, image::Rgb([255, 255, 255]));
    for pair in gt.windows(2) {
        draw_line(&mut img, proj.pixel(&pair[0]), proj.pixel(&pair[1]), [136, 136, 136], 2);
    }
    for (i, pair) in est.windows(2).enumerate() {
        let colour = error_colour(errors.get(i + 1).copied().unwrap_or(0.0), max_error);
        draw_line(&mut img, proj.pixel(&pair[0]), proj.pixel(&pair[1]), colour, 1);
    }
    img
}

fn draw_line(img: &mut image::RgbImage, a: (f64, f64), b: (f64, f64), colour: [u8; 3], radius: i64) {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return;
    }
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 4 * SIZE as usize);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = ((a.0 + t * (b.0 - a.0)).round() as i64, (a.1 + t * (b.1 - a.1)).round() as i64);
        for dy in -radius + 1..radius {
            for dx in -radius + 1..radius {
                let (px, py) = (x + dx, y + dy);
                if px >= 0 && py >= 0 && px < SIZE as i64 && py < SIZE as i64 {
                    img.put_pixel(px as u32, py as u32, image::Rgb(colour));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_draw_both_trajectories() {
        let gt: Vec<Vector3<f64>> =
            (0..50).map(|i| Vector3::new(i as f64, 0.0, (i as f64 * 0.1).sin() * 10.0)).collect();
        let est: Vec<Vector3<f64>> = gt.iter().map(|p| p * 1.1).collect();
        let errors: Vec<f64> = gt.iter().zip(&est).map(|(a, b)| (a - b).norm()).collect();
        let s = svg(&gt, &est, &errors, "test <seq>");
        assert!(s.contains("<polyline") && s.matches("<line").count() == 49 && s.contains("&lt;seq&gt;"));
        let img = png(&gt, &est, &errors);
        let grey = img.pixels().filter(|p| p.0 == [136, 136, 136]).count();
        let red = img.pixels().filter(|p| p.0[0] > 200 && p.0[1] < 60).count();
        assert!(grey > 100 && red > 0, "grey {grey} red {red}");
    }
}
