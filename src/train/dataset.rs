//! Training pairs from the synthetic world: randomised cameras, mounts, speeds and frame rates,
//! pairs `(i, i + k)` at several strides (multi-time-scale), the network's flow input computed
//! exactly as at inference, and the ground-truth relative pose.

use std::io::{Read, Write};
use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::core::geometry::CameraMount;
use crate::geometry::rng::SplitMix64;
use crate::model::input::{
    flow_input_pyramid, grid_flow, Crop, GridCamera, FLOW_HEIGHT, FLOW_WIDTH, GRID_HEIGHT, GRID_WIDTH,
};
use crate::synth::trajectory::VehicleModel;
use crate::synth::{RouteSource, Sequence, SynthConfig};

/// Flow is stored as `i16` in units of 1/[`FLOW_QUANTUM`] grid pixel.
const FLOW_QUANTUM: f32 = 32.0;
const MAGIC: &[u8; 8] = b"OVPAIRS1";

/// One training pair.
#[derive(Debug, Clone, PartialEq)]
pub struct PairRecord {
    /// Forward flow on the grid, `[u…, v…]`, quantised.
    pub flow: Vec<i16>,
    /// Intrinsics on the grid.
    pub camera: GridCamera,
    /// True up direction of the ground in the optical frame.
    pub up: Vector3<f32>,
    /// True camera height above the ground, metres.
    pub height: f32,
    /// Time between the frames, seconds.
    pub dt_s: f32,
    /// `R_previous_from_current`.
    pub rotation: Matrix3<f32>,
    /// `t_previous_from_current`, metres, previous optical frame.
    pub translation: Vector3<f32>,
}

impl PairRecord {
    /// The flow in grid pixels.
    pub fn flow_pixels(&self) -> Vec<f32> {
        self.flow.iter().map(|q| *q as f32 / FLOW_QUANTUM).collect()
    }
}

/// The randomised camera, mount, route and frame rate of training sequence `seed`.
pub fn sequence_config(seed: u64, frames: usize) -> SynthConfig {
    let mut rng = SplitMix64::new(seed ^ 0x7261_696e);
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.unit();
    let deg = std::f64::consts::PI / 180.0;
    let hfov = uniform(40.0, 110.0);
    let offset = (uniform(-6.0, 6.0), uniform(-4.0, 4.0));
    let mount = CameraMount {
        translation: Vector3::new(0.0, 0.0, uniform(1.2, 2.0)),
        roll: uniform(-2.0, 2.0) * deg,
        pitch: uniform(-4.0, 4.0) * deg,
        yaw: 0.0,
    };
    let fps = [10.0, 12.0, 15.0, 20.0][(uniform(0.0, 4.0) as usize).min(3)];
    let max_speed = uniform(8.0, 30.0);
    let noise = uniform(0.5, 3.0) as f32;
    let mut config = SynthConfig::default_with_seed(seed);
    config.frames = frames;
    config.fps = fps;
    config.width = FLOW_WIDTH as u32;
    config.height = FLOW_HEIGHT as u32;
    config.hfov_deg = hfov;
    config.principal_offset = offset;
    config.mount = mount;
    config.route = RouteSource::Model(VehicleModel { max_speed, ..VehicleModel::default() });
    config.noise_sigma = noise;
    config
}

/// Which speeds a training sequence drives at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedRange {
    /// Cruising: top speed 8–30 m/s, starting at 30–80 % of it ([`sequence_config`]).
    Cruise,
    /// Slow, with tight turns: half of the drives pull away from rest (top speed 8–30 m/s,
    /// reached at 3 m/s²), half creep at 1–6 m/s with stops ([`slow_sequence_config`]); both
    /// steer to turns as tight as 6–8 m radius. Cruising drives of 4–8 s almost never go below
    /// 3 m/s nor turn faster than about 14°/s, while a car pulling out of a junction turns at
    /// 30–40°/s at walking pace.
    Slow,
}

/// Training sequence `seed` with a slow route: the camera, mount, frame rate and noise of
/// [`sequence_config`], the route pulling away from rest or creeping (see [`SpeedRange::Slow`]).
pub fn slow_sequence_config(seed: u64, frames: usize) -> SynthConfig {
    let mut config = sequence_config(seed, frames);
    let mut rng = SplitMix64::new(seed ^ 0x736c_6f77);
    let model = if rng.unit() < 0.5 {
        VehicleModel {
            max_speed: 8.0 + 22.0 * rng.unit(),
            max_curvature: 1.0 / 8.0,
            curvature_rate: 0.15,
            initial_speed: Some(0.0),
            ..VehicleModel::default()
        }
    } else {
        let max_speed = 1.0 + 5.0 * rng.unit();
        VehicleModel {
            max_speed,
            stop_probability: 0.3,
            max_curvature: 1.0 / 6.0,
            curvature_rate: 0.15,
            initial_speed: Some(max_speed * rng.unit()),
        }
    };
    config.route = RouteSource::Model(model);
    config
}

/// The configuration of training sequence `seed` in `speeds`.
pub fn config_for(seed: u64, frames: usize, speeds: SpeedRange) -> SynthConfig {
    match speeds {
        SpeedRange::Cruise => sequence_config(seed, frames),
        SpeedRange::Slow => slow_sequence_config(seed, frames),
    }
}

/// All pairs `(i, i + k)`, `k` in `strides`, of cruising training sequence `seed`.
pub fn sequence_pairs(seed: u64, frames: usize, strides: &[usize]) -> Result<Vec<PairRecord>, String> {
    config_pairs(seed, sequence_config(seed, frames), strides)
}

/// All pairs `(i, i + k)`, `k` in `strides`, of the sequence rendered from `config`.
fn config_pairs(seed: u64, config: SynthConfig, strides: &[usize]) -> Result<Vec<PairRecord>, String> {
    let mount = config.mount;
    let sequence = Sequence::new(config).map_err(|e| e.to_string())?;
    let crop = Crop::centred(FLOW_WIDTH as u32, FLOW_HEIGHT as u32);
    let camera = crop.camera_on(&sequence.camera, GRID_WIDTH, GRID_HEIGHT);
    let base_from_camera = mount.base_from_camera();
    let up = (base_from_camera.rotation.inverse() * Vector3::z()).cast::<f32>();
    let height = base_from_camera.translation.vector.z as f32;
    let pyramids: Vec<_> = (0..sequence.len()).map(|k| flow_input_pyramid(&sequence.render(k).image, &crop)).collect();
    let mut pairs = Vec::new();
    for &stride in strides {
        for i in 0..sequence.len().saturating_sub(stride) {
            let j = i + stride;
            let flow = grid_flow(&pyramids[i], &pyramids[j]).map_err(|e| format!("seed {seed} pair {i}-{j}: {e}"))?;
            let step = sequence.world_from_camera[i].inverse() * sequence.world_from_camera[j];
            pairs.push(PairRecord {
                flow: flow.iter().map(|f| (f * FLOW_QUANTUM).round().clamp(-32767.0, 32767.0) as i16).collect(),
                camera,
                up,
                height,
                dt_s: (sequence.stamps[j] - sequence.stamps[i]) as f32,
                rotation: step.rotation.to_rotation_matrix().matrix().cast::<f32>(),
                translation: step.translation.vector.cast::<f32>(),
            });
        }
    }
    Ok(pairs)
}

/// The pairs of sequences `first_seed .. first_seed + sequences` in `speeds`, rendered in
/// parallel.
pub fn generate(
    first_seed: u64,
    sequences: usize,
    frames: usize,
    strides: &[usize],
    speeds: SpeedRange,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<PairRecord>, String> {
    let per_sequence: Result<Vec<Vec<PairRecord>>, String> = (0..sequences as u64)
        .into_par_iter()
        .map(|s| {
            let seed = first_seed + s;
            let pairs = config_pairs(seed, config_for(seed, frames, speeds), strides);
            progress.inc(1);
            pairs
        })
        .collect();
    Ok(per_sequence?.into_iter().flatten().collect())
}

/// A fingerprint of the synthetic world as the training data sees it: one probe drive of each
/// [`SpeedRange`], its configuration, every pose and stamp, and its first and last frames
/// rendered. A change to the world, the renderer, the route model or the randomised sequence
/// configuration changes it, so caches of pairs rendered by other code are not reused.
pub fn world_fingerprint() -> Result<u64, String> {
    const PROBE_SEED: u64 = 0x7072_6f62;
    const PROBE_FRAMES: usize = 40;
    fingerprint_of([SpeedRange::Cruise, SpeedRange::Slow].map(|speeds| config_for(PROBE_SEED, PROBE_FRAMES, speeds)))
}

/// The fingerprint of the sequences rendered from `configs`.
fn fingerprint_of(configs: impl IntoIterator<Item = SynthConfig>) -> Result<u64, String> {
    let mut hash = Fnv1a::default();
    for config in configs {
        hash.write(format!("{config:?}").as_bytes());
        let sequence = Sequence::new(config).map_err(|e| e.to_string())?;
        for (stamp, pose) in sequence.stamps.iter().zip(&sequence.world_from_camera) {
            hash.write(&stamp.to_le_bytes());
            for x in pose.to_homogeneous().iter() {
                hash.write(&x.to_le_bytes());
            }
        }
        for k in [0, sequence.len().saturating_sub(1)] {
            hash.write(&sequence.render(k).image.pixels);
        }
    }
    Ok(hash.0)
}

/// A fingerprint of how the cached flow was computed (the network's flow settings and the flow
/// algorithm's revision): caches made with other flow are not reused.
pub fn flow_fingerprint() -> u64 {
    let text = format!("{:?} rev {}", crate::model::input::NETWORK_FLOW, crate::priors::flow::ALGORITHM_REVISION);
    let mut hash = Fnv1a::default();
    hash.write(text.as_bytes());
    hash.0
}

/// The 64-bit FNV-1a hash.
struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a {
    fn write(&mut self, bytes: &[u8]) {
        self.0 = bytes.iter().fold(self.0, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
    }
}

/// Writes pairs to a cache file.
pub fn save(pairs: &[PairRecord], path: &Path) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    out.write_all(MAGIC)?;
    out.write_all(&(pairs.len() as u64).to_le_bytes())?;
    for p in pairs {
        let floats = [p.camera.fx, p.camera.fy, p.camera.cx, p.camera.cy, p.up.x, p.up.y, p.up.z, p.height, p.dt_s];
        for f in floats.iter().chain(p.rotation.iter()).chain(p.translation.iter()) {
            out.write_all(&f.to_le_bytes())?;
        }
        for q in &p.flow {
            out.write_all(&q.to_le_bytes())?;
        }
    }
    out.flush()
}

/// Reads a cache file written by [`save`].
pub fn load(path: &Path) -> std::io::Result<Vec<PairRecord>> {
    let bad = |why: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("{}: {why}", path.display()));
    let mut input = std::io::BufReader::new(std::fs::File::open(path)?);
    let mut magic = [0u8; 8];
    input.read_exact(&mut magic)?;
    if &magic != MAGIC {
        return Err(bad("not a training-pair cache"));
    }
    let mut n = [0u8; 8];
    input.read_exact(&mut n)?;
    let n = u64::from_le_bytes(n) as usize;
    let mut pairs = Vec::with_capacity(n.min(1 << 20));
    let mut floats = [0f32; 21];
    let mut flow_bytes = vec![0u8; 2 * 2 * GRID_WIDTH * GRID_HEIGHT];
    for _ in 0..n {
        for f in floats.iter_mut() {
            let mut b = [0u8; 4];
            input.read_exact(&mut b)?;
            *f = f32::from_le_bytes(b);
        }
        input.read_exact(&mut flow_bytes)?;
        let [fx, fy, cx, cy, ux, uy, uz, height, dt_s] = floats[..9].try_into().expect("9 floats");
        pairs.push(PairRecord {
            flow: flow_bytes.chunks_exact(2).map(|b| i16::from_le_bytes([b[0], b[1]])).collect(),
            camera: GridCamera { fx, fy, cx, cy },
            up: Vector3::new(ux, uy, uz),
            height,
            dt_s,
            rotation: Matrix3::from_column_slice(&floats[9..18]),
            translation: Vector3::new(floats[18], floats[19], floats[20]),
        });
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_carry_the_true_motion_and_survive_the_cache() {
        let pairs = sequence_pairs(42, 6, &[1, 3]).unwrap();
        assert_eq!(pairs.len(), 5 + 3);
        let fps = sequence_config(42, 6).fps as f32;
        assert!((pairs[0].dt_s - 1.0 / fps).abs() < 1e-4);
        assert!((pairs[5].dt_s - 3.0 / fps).abs() < 1e-4);
        // A forward-driving car: the camera moves along +z of its optical frame.
        assert!(pairs.iter().all(|p| p.translation.z >= -0.01));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pairs.bin");
        save(&pairs, &path).unwrap();
        assert_eq!(load(&path).unwrap(), pairs);
    }

    #[test]
    fn the_world_fingerprint_is_stable_and_follows_what_is_rendered() {
        let a = world_fingerprint().unwrap();
        assert_eq!(world_fingerprint().unwrap(), a, "the same code renders the same probe");
        let probe = || sequence_config(3, 12);
        let base = fingerprint_of([probe()]).unwrap();
        assert_eq!(fingerprint_of([probe()]).unwrap(), base);
        // A different route model or sensor noise.
        let mut slower = probe();
        let RouteSource::Model(model) = &mut slower.route else { panic!("a model route") };
        model.max_speed *= 0.9;
        let mut noisier = probe();
        noisier.noise_sigma += 1.0;
        for changed in [slower, noisier] {
            assert_ne!(fingerprint_of([changed]).unwrap(), base);
        }
    }

    #[test]
    fn slow_sequences_pull_away_from_rest_or_creep() {
        let (mut pulling, mut creeping, mut fastest_turn) = (0, 0, 0.0f64);
        for seed in 0..12 {
            let config = slow_sequence_config(seed, 40);
            let RouteSource::Model(model) = config.route else { panic!("a model route") };
            let cruise = sequence_config(seed, 40);
            assert_eq!((config.hfov_deg, config.fps, config.mount), (cruise.hfov_deg, cruise.fps, cruise.mount));
            let sequence = Sequence::new(config).unwrap();
            let (speeds, turn_rates): (Vec<f64>, Vec<f64>) = (1..sequence.len())
                .map(|k| {
                    let step = sequence.world_from_camera[k - 1].inverse() * sequence.world_from_camera[k];
                    let dt = sequence.stamps[k] - sequence.stamps[k - 1];
                    (step.translation.vector.norm() / dt, step.rotation.angle().to_degrees() / dt)
                })
                .unzip();
            fastest_turn = turn_rates.iter().copied().fold(fastest_turn, f64::max);
            if model.initial_speed == Some(0.0) {
                pulling += 1;
                // From rest at 3 m/s²: the first step is centimetres.
                assert!(speeds[0] < 0.6, "seed {seed}: first step at {:.2} m/s", speeds[0]);
            } else {
                creeping += 1;
                assert!(speeds.iter().all(|v| *v <= 6.05), "seed {seed}: {speeds:?}");
            }
        }
        assert!(pulling >= 3 && creeping >= 3, "{pulling} pulling away, {creeping} creeping");
        // Cruising drives turn at up to about 14°/s; junctions at walking pace need more.
        assert!(fastest_turn > 20.0, "fastest turn {fastest_turn:.1}°/s");
    }
}
