//! Per-stage latency of the pipeline on 640×384 synthetic frames, p50/p99, and throughput:
//! decode (PNG CompressedImage → grey), flow (forward + backward, medium preset), the whole
//! step of the geometric estimator (the window without the network: its tracking flow, first
//! guess and solve) with the pipeline's integration, and serialising the outputs (Odometry + a 1000-pose Path) to CDR. Single process, no DDS.
//!
//! Run: `cargo bench --bench stages` (env OPENVO_BENCH_FRAMES, default 60).

use std::time::Instant;

use openvo::convert::image::decode_compressed;
use openvo::convert::outputs::{odometry_msg, pose_stamped_msg, OutputFrames};
use openvo::core::clock::ClockPolicy;
use openvo::core::frame::Frame;
use openvo::core::pipeline::Pipeline;
use openvo::estimators::windowed::{WindowedConfig, WindowedEstimator};
use openvo::msgs::cdr::to_payload;
use openvo::msgs::nav_msgs::Path;
use openvo::msgs::sensor_msgs::CompressedImage;
use openvo::msgs::Header;
use openvo::priors::flow::{dense_flow, FlowParams};
use openvo::priors::pyramid::ImageF32;
use openvo::synth::{Sequence, SynthConfig};

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let frames: usize = std::env::var("OPENVO_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    let mut config = SynthConfig::default_with_seed(201);
    config.frames = frames;
    let seq = Sequence::new(config).expect("synthetic sequence");
    // PNG-compressed frames, as a camera driver's CompressedImage would carry them.
    let messages: Vec<CompressedImage> = (0..seq.len())
        .map(|k| {
            let view = seq.render(k);
            let mut png = Vec::new();
            image::GrayImage::from_raw(view.image.width, view.image.height, view.image.pixels)
                .unwrap()
                .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
                .unwrap();
            CompressedImage { format: "png".into(), data: png, ..Default::default() }
        })
        .collect();

    let base_from_camera = seq.config.mount.base_from_camera();
    let mut pipeline = Pipeline::new(
        WindowedEstimator::new(WindowedConfig::for_mount(&base_from_camera)),
        base_from_camera,
        ClockPolicy::default(),
    );
    let frames_out = OutputFrames { odom: "odom".into(), base: "base_link".into() };
    let (mut decode, mut flow, mut step, mut publish, mut total) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut previous: Option<ImageF32> = None;
    let mut path = Vec::new();
    let run_start = Instant::now();
    for (k, msg) in messages.iter().enumerate() {
        let t0 = Instant::now();
        let image = decode_compressed(msg).unwrap();
        let t1 = Instant::now();
        decode.push((t1 - t0).as_secs_f64());
        // Flow alone, on the estimator's input (for the breakdown; the step below computes it again).
        let f = ImageF32::from_gray(&image);
        if let Some(p) = &previous {
            let ts = Instant::now();
            dense_flow(p, &f, &FlowParams::MEDIUM).unwrap();
            dense_flow(&f, p, &FlowParams::MEDIUM).unwrap();
            flow.push(ts.elapsed().as_secs_f64());
        }
        previous = Some(f);
        let t2 = Instant::now();
        let frame = Frame { stamp_ns: (seq.stamps[k] * 1e9) as i64, image, camera: Some(seq.camera), depth: None };
        let out = pipeline.process(frame).unwrap();
        let t3 = Instant::now();
        if k > 0 {
            step.push((t3 - t2).as_secs_f64());
        }
        let odom = to_payload(&odometry_msg(&out, &frames_out)).unwrap();
        path.push(pose_stamped_msg(&out, &frames_out));
        let poses: Vec<_> = path.iter().cycle().take(1000).cloned().collect();
        let path_bytes = to_payload(&Path { header: Header::default(), poses }).unwrap();
        let t4 = Instant::now();
        publish.push((t4 - t3).as_secs_f64());
        total.push((t4 - t0).as_secs_f64() - flow.last().copied().filter(|_| k > 0).unwrap_or(0.0));
        std::hint::black_box((odom, path_bytes));
    }
    let elapsed = run_start.elapsed().as_secs_f64() - flow.iter().sum::<f64>();
    println!("per-stage latency, {} frames of 640x384 (synthetic seed 201), ms:", messages.len());
    println!("| stage | p50 | p99 |");
    println!("|---|---|---|");
    for (name, v) in [
        ("decode (PNG → grey)", &mut decode),
        ("flow, forward + backward", &mut flow),
        ("geometric step (tracking flow + window solve) and integration", &mut step),
        ("serialise Odometry + 1000-pose Path", &mut publish),
        ("total per frame", &mut total),
    ] {
        println!("| {name} | {:.2} | {:.2} |", percentile(v, 0.5) * 1e3, percentile(v, 0.99) * 1e3);
    }
    println!("throughput: {:.1} frames/s", messages.len() as f64 / elapsed);
}
