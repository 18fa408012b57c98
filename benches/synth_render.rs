//! Rendering speed of the synthetic world at 640×384 (target: ≥ 30 frames/s on 2 cores, so that
//! training can render on the fly): frames per second of `Sequence::render` (image + depth), for
//! the plain renderer and with motion blur (5 renders per frame) and JPEG artefacts.
//!
//! Run: `cargo bench --bench synth_render` (env OPENVO_BENCH_FRAMES, default 60).

use std::time::Instant;

use openvo::synth::{Sequence, SynthConfig};

fn main() {
    let frames: usize = std::env::var("OPENVO_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
    println!("| renderer (640x384, {} threads) | frames/s | ms/frame |", rayon::current_num_threads());
    println!("|---|---|---|");
    let variants: [(&str, f64, Option<u8>); 3] =
        [("plain", 0.0, None), ("JPEG quality 60", 0.0, Some(60)), ("motion blur 20 ms", 0.02, None)];
    for (name, blur, jpeg) in variants {
        let mut config = SynthConfig::default_with_seed(211);
        config.frames = frames;
        config.motion_blur_s = blur;
        config.jpeg_quality = jpeg;
        let seq = Sequence::new(config).expect("synthetic sequence");
        let _ = seq.render(0);
        let start = Instant::now();
        let mut checksum = 0u64;
        for k in 0..seq.len() {
            checksum += seq.render(k).image.pixels[1000] as u64;
        }
        let s = start.elapsed().as_secs_f64();
        println!("| {name} | {:.1} | {:.1} |", seq.len() as f64 / s, 1e3 * s / seq.len() as f64);
        std::hint::black_box(checksum);
    }
}
