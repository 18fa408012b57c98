//! The CPU backend choice, measured: the OpenVO network (CPU configuration) on each burn CPU
//! backend that builds here, side by side in one run: forward pass at batch 1 (inference) and a
//! training step at batch 16 (forward + backward + AdamW), p50 over repeated runs.
//!
//! Run: `cargo bench --bench backends --features bench-ndarray` (without the feature only `flex`).

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use openvo::model::input::{batch, road_plane_depth, GridCamera, PairInput, GRID_HEIGHT, GRID_WIDTH};
use openvo::model::loss::{openvo_loss, LossWeights};
use openvo::model::OpenVoConfig;

fn pair(k: usize) -> PairInput {
    let camera = GridCamera { fx: 100.0, fy: 100.0, cx: 79.5, cy: 47.5 };
    let depth = road_plane_depth(&camera, &nalgebra::Vector3::new(0.0, -1.0, 0.0), 1.65);
    let n = GRID_WIDTH * GRID_HEIGHT;
    let flow = (0..2 * n).map(|i| ((i * 7 + k) % 13) as f32 * 0.3 - 2.0).collect();
    PairInput { flow, depth_previous: depth.clone(), depth_current: depth, camera, dt_s: 0.1 }
}

fn p50(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn measure(name: &str, device: Device) {
    let config = OpenVoConfig::cpu();
    let net = config.init(&device);
    let one = [pair(0)];
    let forward: Vec<f64> = (0..30)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(net.forward(batch(&one, &device)).translation.try_to_vec_as::<f32>().unwrap());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let train_device = device.clone().autodiff();
    let mut model = config.init(&train_device);
    let mut optimizer = AdamWConfig::new().init();
    let pairs: Vec<PairInput> = (0..16).map(pair).collect();
    let rotation = Tensor::<2>::eye(3, &train_device).reshape([1, 3, 3]).repeat_dim(0, 16);
    let translation = Tensor::<2>::ones([16, 3], &train_device);
    let train: Vec<f64> = (0..6)
        .map(|_| {
            let t = Instant::now();
            let out = model.forward(batch(&pairs, &train_device));
            let loss = openvo_loss(&out, rotation.clone(), translation.clone(), &LossWeights::new());
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            model = optimizer.step(1e-4, model.clone(), grads);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!("| {name} | {:.1} | {:.0} |", p50(forward), p50(train));
}

fn main() {
    println!(
        "OpenVO CPU configuration, 160x96 grid, {} cores:",
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    );
    println!("| backend | forward, batch 1, ms (p50) | train step, batch 16, ms (p50) |");
    println!("|---|---|---|");
    measure("flex (pure Rust, simd + rayon)", Device::flex());
    #[cfg(feature = "bench-ndarray")]
    measure("ndarray", Device::ndarray());
}
