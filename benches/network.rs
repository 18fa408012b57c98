//! Latency of the OpenVO network and of the estimators on 2 cores, on the same 640×384
//! synthetic frames, p50/p99: the network's flow input (320×192, one direction), the view
//! levelled alone, the network forward pass alone (batch 1, CPU configuration; by burn's
//! operations as in training, and as the estimators run it), the network's whole inference per
//! frame (input flow and forward pass, in the estimators' order), and the whole step of each
//! estimator (the window, the default, also with the frames arriving at 10 Hz; the geometric
//! estimator; the network's own steps); under the table, the flow input's fastest of five
//! passes per pair (the least disturbed by the load).
//!
//! Run: `cargo bench --bench network` (env OPENVO_BENCH_FRAMES, default 40).

use std::time::Instant;

use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::Frame;
use openvo::estimators::EstimatorChoice;
use openvo::model::input::{
    batch, context_input, flow_input_pyramid, grid_flow, road_plane_depth, Crop, PairInput, GRID_HEIGHT, GRID_WIDTH,
};
use openvo::model::level_view::rotate_grid_flow;
use openvo::model::OpenVoConfig;
use openvo::synth::{Sequence, SynthConfig};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let frames: usize = std::env::var("OPENVO_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(40);
    let mut config = SynthConfig::default_with_seed(201);
    config.frames = frames;
    let seq = Sequence::new(config).expect("synthetic sequence");
    let frames: Vec<Frame> = (0..seq.len())
        .map(|k| Frame {
            stamp_ns: (seq.stamps[k] * 1e9) as i64,
            image: seq.render(k).image,
            camera: Some(seq.camera),
            depth: None,
        })
        .collect();
    let base_from_camera = seq.config.mount.base_from_camera();

    // Flow input and forward pass alone.
    let crop = Crop::centred(seq.camera.width, seq.camera.height);
    let grid_camera = crop.camera_on(&seq.camera, GRID_WIDTH, GRID_HEIGHT);
    let device = burn::tensor::Device::flex();
    let net = OpenVoConfig::cpu().init(&device);
    let up = nalgebra::Vector3::new(0.0f32, -1.0, 0.0);
    let depth = road_plane_depth(&grid_camera, &up, 1.65);
    // A pair's network input: its grid flow, the road plane as both frames' depth prior.
    let pair_input = |flow| PairInput {
        flow,
        depth_previous: depth.clone(),
        depth_current: depth.clone(),
        camera: grid_camera,
        dt_s: 0.1,
    };
    let (mut flow_ms, mut level_ms) = (Vec::new(), Vec::new());
    let (mut forward_ms, mut infer_ms) = (Vec::new(), Vec::new());
    // A camera rolled 3° and pitched 2° against the road.
    let levelling = nalgebra::Rotation3::from_euler_angles(2f64.to_radians(), 0.0, 3f64.to_radians());
    let mut previous = flow_input_pyramid(&frames[0].image, &crop);
    for f in &frames[1..] {
        let t0 = Instant::now();
        let current = flow_input_pyramid(&f.image, &crop);
        let flow = grid_flow(&previous, &current).unwrap();
        flow_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        previous = current;
        let t = Instant::now();
        std::hint::black_box(rotate_grid_flow(&flow, &grid_camera, &levelling));
        level_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let input = pair_input(flow);
        let t1 = Instant::now();
        std::hint::black_box(
            net.forward(batch(std::slice::from_ref(&input), &device)).translation.try_to_vec_as::<f32>().unwrap(),
        );
        forward_ms.push(t1.elapsed().as_secs_f64() * 1e3);
        let t2 = Instant::now();
        std::hint::black_box(net.infer(batch(&[input], &device)).translation.try_to_vec_as::<f32>().unwrap());
        infer_ms.push(t2.elapsed().as_secs_f64() * 1e3);
    }

    // The network's whole inference per frame as the estimator runs it: the frame's crop,
    // pyramid and flow with the context tokens (which need only the depth prior) beside them,
    // then the two flow branches side by side and the heads.
    let mut inference_ms = Vec::new();
    let mut previous = flow_input_pyramid(&frames[0].image, &crop);
    for f in &frames[1..] {
        let t = Instant::now();
        let ((current, flow), context) = rayon::join(
            || {
                let current = flow_input_pyramid(&f.image, &crop);
                let flow = grid_flow(&previous, &current).unwrap();
                (current, flow)
            },
            || {
                let (depth, intrinsics) = context_input(&depth, &grid_camera, &device);
                net.context_tokens(depth, intrinsics)
            },
        );
        let input = pair_input(flow);
        let output = net.infer_with_context(batch(&[input], &device), context);
        std::hint::black_box(output.translation.try_to_vec_as::<f32>().unwrap());
        inference_ms.push(t.elapsed().as_secs_f64() * 1e3);
        previous = current;
    }

    let step = |choice: EstimatorChoice| {
        let mut estimator = choice.build(&base_from_camera).expect("estimator");
        let mut ms = Vec::new();
        for pair in frames.windows(2) {
            let t = Instant::now();
            let _ = std::hint::black_box(estimator.estimate(&pair[0], &pair[1], 0.1));
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        ms
    };
    // The same with the frames arriving at 10 Hz, as from a camera.
    let paced_step = |choice: EstimatorChoice| {
        let mut estimator = choice.build(&base_from_camera).expect("estimator");
        let start = Instant::now();
        let mut ms = Vec::new();
        for (k, pair) in frames.windows(2).enumerate() {
            let arrival = std::time::Duration::from_millis(100 * k as u64);
            std::thread::sleep(arrival.saturating_sub(start.elapsed()));
            let t = Instant::now();
            let _ = std::hint::black_box(estimator.estimate(&pair[0], &pair[1], 0.1));
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        ms
    };
    let mut window = step(EstimatorChoice::default());
    let mut window_paced = paced_step(EstimatorChoice::default());
    let mut geometric = step(EstimatorChoice::Geometric);
    let mut network_only = step(EstimatorChoice::from_names("network-only", "").expect("the network"));
    // The flow alone, as undisturbed as this machine allows: each pair's fastest of five passes
    // (the machine's load moves single runs by up to a third).
    let mut fastest = vec![f64::INFINITY; frames.len() - 1];
    for _ in 0..5 {
        for (k, pair) in frames.windows(2).enumerate() {
            let t = Instant::now();
            let (p0, p1) = (flow_input_pyramid(&pair[0].image, &crop), flow_input_pyramid(&pair[1].image, &crop));
            let t_pyramids = t.elapsed();
            let t = Instant::now();
            std::hint::black_box(grid_flow(&p0, &p1).unwrap());
            fastest[k] = fastest[k].min((t.elapsed() + t_pyramids / 2).as_secs_f64() * 1e3);
        }
    }
    println!("latency, {} steps of 640x384 (synthetic seed 201), ms:", frames.len() - 1);
    println!("| stage | p50 | p99 |");
    println!("|---|---|---|");
    for (name, v) in [
        ("network input: crop + 320×192 flow (one direction)", &mut flow_ms),
        ("the view levelled: grid flow re-expressed for the camera turned 3.6° (roll 3°, pitch 2°)", &mut level_ms),
        (
            "network forward (CPU config, batch 1) by burn's operations, branches one after the other (training's)",
            &mut forward_ms,
        ),
        (
            "network forward, the estimator's: the stems by the CPU inference kernel, the branches side by side",
            &mut infer_ms,
        ),
        (
            "network inference per frame: crop + pyramid + flow with the context tokens beside them, then the forward",
            &mut inference_ms,
        ),
        ("window step (the default: tracks, the network's step, the window solve)", &mut window),
        ("window step, the frames arriving at 10 Hz (as from a camera)", &mut window_paced),
        ("geometric step (the window without the network)", &mut geometric),
        ("network's own step (network-only: crop, flow, forward)", &mut network_only),
    ] {
        println!("| {name} | {:.2} | {:.2} |", percentile(v, 0.5), percentile(v, 0.99));
    }
    println!(
        "network input flow (one pyramid + 320×192 flow), each pair's fastest of 5 passes, mean: {:.2} ms",
        fastest.iter().sum::<f64>() / fastest.len() as f64
    );
}
