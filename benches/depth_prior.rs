//! Accuracy of the metric depth prior the network gets with no depth camera: the road plane from
//! the camera mount (`model::input::road_plane_depth`, on the network's 160×96 grid), against the
//! exact depth of held-out synthetic drives. Cases: the mount exactly as configured, the camera
//! pitched 2° down without telling openvo (the plane from the mount as told; the window gives
//! the network the plane it solves instead), and the camera height configured 10 % too low.
//!
//! Metrics on the grid pixels the prior covers (rays that meet the ground within 80 m): AbsRel
//! (mean |d − d*| / d*), the median relative error, δ < 1.1 (share within 10 %), and the share of
//! the image covered. Pixels of cars, kerbs and facades below the horizon count too: the prior
//! claims road there, and that is the error the network sees.
//!
//! Run: `cargo bench --bench depth_prior` (env OPENVO_BENCH_FRAMES, default 20 per drive).

use nalgebra::Vector3;
use openvo::core::geometry::CameraMount;
use openvo::model::input::{road_plane_depth, GridCamera, GRID_HEIGHT, GRID_WIDTH};
use openvo::synth::{Sequence, SynthConfig};

struct Case {
    name: &'static str,
    true_pitch_deg: f64,
    configured_height: f64,
}

fn main() {
    let frames: usize = std::env::var("OPENVO_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(20);
    let cases = [
        Case { name: "mount as configured", true_pitch_deg: 0.0, configured_height: 1.65 },
        Case { name: "camera pitched 2 deg down, not configured", true_pitch_deg: 2.0, configured_height: 1.65 },
        Case { name: "height configured 10 % low (1.485 m)", true_pitch_deg: 0.0, configured_height: 1.485 },
    ];
    println!("| case | drive | AbsRel | median rel. error | δ < 1.1 | covered |");
    println!("|---|---|---|---|---|---|");
    for case in &cases {
        for (seed, hfov) in [(101u64, 60.0), (102, 90.0)] {
            let mut config = SynthConfig::default_with_seed(seed);
            config.frames = frames * 5;
            config.hfov_deg = hfov;
            config.mount.pitch = case.true_pitch_deg.to_radians();
            let seq = Sequence::new(config).expect("synthetic sequence");
            let cam = seq.camera;
            let (sx, sy) = (GRID_WIDTH as f64 / cam.width as f64, GRID_HEIGHT as f64 / cam.height as f64);
            let grid = GridCamera {
                fx: (cam.fx * sx) as f32,
                fy: (cam.fy * sy) as f32,
                cx: ((cam.cx + 0.5) * sx - 0.5) as f32,
                cy: ((cam.cy + 0.5) * sy - 0.5) as f32,
            };
            // What openvo is told: a level camera at the configured height.
            let told = CameraMount::forward_at_height(case.configured_height).base_from_camera();
            let told_up = told.rotation.inverse() * Vector3::z();
            let prior = road_plane_depth(&grid, &told_up.cast::<f32>(), case.configured_height as f32);
            let (mut rel, mut total) = (Vec::new(), 0usize);
            for k in (0..seq.len()).step_by(5) {
                let view = seq.render(k);
                let d = &view.depth;
                for gy in 0..GRID_HEIGHT {
                    for gx in 0..GRID_WIDTH {
                        total += 1;
                        let p = prior[gy * GRID_WIDTH + gx];
                        let x = (((gx as f64 + 0.5) / sx) as u32).min(d.width - 1);
                        let y = (((gy as f64 + 0.5) / sy) as u32).min(d.height - 1);
                        let truth = d.metres[(y * d.width + x) as usize];
                        if p > 0.0 && truth.is_finite() && truth > 0.0 {
                            rel.push(((p - truth) / truth).abs() as f64);
                        }
                    }
                }
            }
            rel.sort_by(f64::total_cmp);
            let abs_rel = rel.iter().sum::<f64>() / rel.len().max(1) as f64;
            let median = rel.get(rel.len() / 2).copied().unwrap_or(f64::NAN);
            let within = rel.iter().filter(|r| **r < 0.1).count() as f64 / rel.len().max(1) as f64;
            println!(
                "| {} | seed {seed}, {hfov} deg | {abs_rel:.3} | {median:.3} | {:.1} % | {:.1} % |",
                case.name,
                100.0 * within,
                100.0 * rel.len() as f64 / total as f64
            );
        }
    }
}
