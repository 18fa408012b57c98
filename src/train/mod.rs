//! `openvo train`: the network trained on synthetic pairs at several time scales, with AdamW,
//! warm-up + cosine learning rate, gradient clipping, checkpoints with exact resume, a CSV loss
//! log and its plot.
//!
//! Every step draws its batch from a generator seeded by `(seed, step)`, so a resumed run takes
//! exactly the batches the uninterrupted run would have taken.

pub mod augment;
pub mod dataset;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use nalgebra::{Matrix3, Vector3};

use crate::geometry::rng::SplitMix64;
use crate::model::fisher;
use crate::model::input::{batch, PairInput};
use crate::model::loss::{matrices, openvo_loss, LossWeights};
use crate::model::{OpenVoConfig, OpenVoNet};
use augment::{prepare, Augmentation};
use dataset::{PairRecord, SpeedRange};

/// Everything that defines a training run; saved as `train.json` in the run folder.
#[derive(Config, Debug)]
pub struct TrainConfig {
    /// The network.
    pub model: OpenVoConfig,
    /// The loss weights.
    pub loss: LossWeights,
    /// First seed of the training sequences (held-out evaluation uses seeds below 10 000).
    #[config(default = 10_000)]
    pub first_seed: u64,
    /// Training sequences.
    #[config(default = 96)]
    pub sequences: usize,
    /// Frames per sequence.
    #[config(default = 80)]
    pub frames: usize,
    /// Pair strides `k` of the multi-time-scale pairs `(i, i + k)`; with 10–20 Hz sequences,
    /// `{1, 2, 3, 4}` spans 2.5–20 Hz.
    #[config(default = "vec![1, 2, 3, 4]")]
    pub strides: Vec<usize>,
    /// Validation sequences (seeds `first_seed + sequences ..`).
    #[config(default = 4)]
    pub validation_sequences: usize,
    /// Further training sequences at slow speeds, pulling away or creeping
    /// ([`dataset::SpeedRange::Slow`]; seeds from `first_seed +` [`SLOW_SEED_OFFSET`]).
    #[config(default = 0)]
    pub slow_sequences: usize,
    /// Slow validation sequences (the seeds after the slow training ones), validated and
    /// reported apart from the cruising ones.
    #[config(default = 0)]
    pub slow_validation_sequences: usize,
    /// Pairs per batch.
    #[config(default = 16)]
    pub batch: usize,
    /// Optimiser steps.
    #[config(default = 4000)]
    pub steps: usize,
    /// Peak learning rate.
    #[config(default = 1e-3)]
    pub learning_rate: f64,
    /// Linear warm-up steps.
    #[config(default = 100)]
    pub warmup: usize,
    /// Final learning rate as a fraction of the peak (cosine decay).
    #[config(default = 0.02)]
    pub final_lr_fraction: f64,
    /// AdamW weight decay.
    #[config(default = 1e-4)]
    pub weight_decay: f32,
    /// Gradient clipping (L2 norm per parameter).
    #[config(default = 1.0)]
    pub clip_norm: f32,
    /// Steps between checkpoints (and validation).
    #[config(default = 200)]
    pub checkpoint_every: usize,
    /// Seed of the batch sampler and augmentation.
    #[config(default = 7)]
    pub seed: u64,
    /// The shipped weights are the mean of the last this many checkpoints (1: the last one).
    #[config(default = 8)]
    pub average_last: usize,
    /// Weights to start from (fine-tuning) instead of the seeded initialisation.
    #[config(default = "None")]
    pub init_from: Option<String>,
    /// Train only on pairs at most this many seconds apart (validation keeps every pair): the
    /// single-time-scale ablation. `None`: every stride.
    #[config(default = "None")]
    pub max_dt_s: Option<f32>,
    /// Augmentation: the depth of off-road structure is rescaled by up to this factor either way
    /// in half of the pairs (`augment::rescale_structure_depth`); 1 = off.
    #[config(default = 1.0)]
    pub structure_depth_factor: f32,
}

impl TrainConfig {
    /// Learning rate at `step`: linear warm-up, then cosine to `final_lr_fraction`.
    pub fn learning_rate_at(&self, step: usize) -> f64 {
        if step < self.warmup {
            return self.learning_rate * (step + 1) as f64 / self.warmup as f64;
        }
        let progress = (step - self.warmup) as f64 / (self.steps.saturating_sub(self.warmup)).max(1) as f64;
        let cosine = 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos());
        self.learning_rate * (self.final_lr_fraction + (1.0 - self.final_lr_fraction) * cosine)
    }
}

/// The slow sequences' seeds start this far above `first_seed`.
pub const SLOW_SEED_OFFSET: u64 = 100_000;

/// Accuracy of the network on validation pairs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Validation {
    /// Pairs evaluated.
    pub pairs: usize,
    /// Mean translation error, metres.
    pub translation_error_m: f64,
    /// Mean translation error relative to the step length (steps over 0.5 m).
    pub relative_translation_error: f64,
    /// Mean rotation error, degrees.
    pub rotation_error_deg: f64,
    /// Mean step-length error `|‖t̂‖ − ‖t‖| / ‖t‖` (steps over 0.5 m).
    pub scale_error: f64,
    /// Fraction of translation residuals within the predicted 2σ (per axis; 0.954 if calibrated).
    pub translation_within_2_sigma: f64,
}

impl std::fmt::Display for Validation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "validation on {} pairs: translation {:.3} m ({:.1} % of the step), rotation {:.3}°, step length {:.1} %, \
             2σ coverage {:.1} %",
            self.pairs,
            self.translation_error_m,
            100.0 * self.relative_translation_error,
            self.rotation_error_deg,
            100.0 * self.scale_error,
            100.0 * self.translation_within_2_sigma
        )
    }
}

/// Training progress saved with each checkpoint.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Progress {
    /// Steps done.
    step: usize,
    /// Seconds spent training so far (all sessions).
    seconds: f64,
    /// Last validation.
    validation: Option<Validation>,
}

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Files.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// Data generation.
    #[error("training data: {0}")]
    Data(String),
    /// Weights or optimiser state.
    #[error("checkpoint {path}: {why}")]
    Checkpoint {
        /// The file.
        path: String,
        /// The cause.
        why: String,
    },
}

fn checkpoint_error(path: &Path, why: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint { path: path.display().to_string(), why: why.to_string() }
}

/// [`dataset::world_fingerprint`], computed once per process.
fn world_fingerprint() -> Result<u64, TrainError> {
    static FINGERPRINT: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    if let Some(f) = FINGERPRINT.get() {
        return Ok(*f);
    }
    let f = dataset::world_fingerprint().map_err(TrainError::Data)?;
    Ok(*FINGERPRINT.get_or_init(|| f))
}

/// The pairs of `sequences` sequences from `first_seed`, from the cache in `dir` when present.
fn pairs_cached(
    dir: &Path,
    name: &str,
    first_seed: u64,
    sequences: usize,
    speeds: SpeedRange,
    config: &TrainConfig,
) -> Result<Vec<PairRecord>, TrainError> {
    if sequences == 0 {
        return Ok(Vec::new());
    }
    // The pairs hold flow rendered by the synthetic world, so the flow settings and the world's
    // fingerprint are part of the key.
    let key = format!(
        "{name}-{first_seed}-{sequences}-{}-{:?}-flow{:016x}-world{:016x}.bin",
        config.frames,
        config.strides,
        dataset::flow_fingerprint(),
        world_fingerprint()?
    )
    .replace([' ', '[', ']', ','], "");
    let path = dir.join(key);
    if path.exists() {
        return Ok(dataset::load(&path)?);
    }
    let bar = indicatif::ProgressBar::new(sequences as u64).with_message(format!("rendering {name} sequences"));
    let pairs = dataset::generate(first_seed, sequences, config.frames, &config.strides, speeds, &bar)
        .map_err(TrainError::Data)?;
    bar.finish_and_clear();
    std::fs::create_dir_all(dir)?;
    let tmp = path.with_extension("tmp");
    dataset::save(&pairs, &tmp)?;
    std::fs::rename(tmp, &path)?;
    Ok(pairs)
}

/// The targets of prepared pairs as tensors `[B, 3, 3]`, `[B, 3]`.
fn targets(rotations: &[Matrix3<f32>], translations: &[Vector3<f32>], device: &Device) -> (Tensor<3>, Tensor<2>) {
    let b = rotations.len();
    let r: Vec<f32> = rotations.iter().flat_map(|m| m.transpose().iter().copied().collect::<Vec<_>>()).collect();
    let t: Vec<f32> = translations.iter().flat_map(|v| v.iter().copied().collect::<Vec<_>>()).collect();
    (
        Tensor::<1>::from_floats(r.as_slice(), device).reshape([b, 3, 3]),
        Tensor::<1>::from_floats(t.as_slice(), device).reshape([b, 3]),
    )
}

/// Evaluates `net` (any device) on `pairs` without augmentation.
pub fn validate(net: &OpenVoNet, pairs: &[PairRecord], device: &Device) -> Validation {
    let mut rng = SplitMix64::new(0);
    let (mut t_err, mut rel, mut r_err, mut s_err, mut within, mut n_rel) = (0.0, 0.0, 0.0, 0.0, 0usize, 0usize);
    for chunk in pairs.chunks(32) {
        let prepared: Vec<_> = chunk.iter().map(|p| prepare(p, &Augmentation::NONE, &mut rng)).collect();
        let inputs: Vec<PairInput> = prepared.iter().map(|(i, _, _)| i.clone()).collect();
        let out = net.forward(batch(&inputs, device));
        let t_hat = out.translation.try_to_vec_as::<f32>().expect("f32");
        let lv = out.log_variance.try_to_vec_as::<f32>().expect("f32");
        for (k, (a, (_, r, t))) in matrices(&out.fisher).iter().zip(&prepared).enumerate() {
            let th = Vector3::new(t_hat[3 * k], t_hat[3 * k + 1], t_hat[3 * k + 2]).cast::<f64>();
            let t = t.cast::<f64>();
            let e = (th - t).norm();
            t_err += e;
            for axis in 0..3 {
                within += ((th[axis] - t[axis]).abs() <= 2.0 * (lv[3 * k + axis] as f64 * 0.5).exp()) as usize;
            }
            if t.norm() > 0.5 {
                rel += e / t.norm();
                s_err += (th.norm() - t.norm()).abs() / t.norm();
                n_rel += 1;
            }
            let mode = fisher::mode(a);
            let cos = ((mode.matrix().transpose() * r.cast::<f64>()).trace() - 1.0) * 0.5;
            r_err += cos.clamp(-1.0, 1.0).acos().to_degrees();
        }
    }
    let n = pairs.len().max(1) as f64;
    Validation {
        pairs: pairs.len(),
        translation_error_m: t_err / n,
        relative_translation_error: rel / n_rel.max(1) as f64,
        rotation_error_deg: r_err / n,
        scale_error: s_err / n_rel.max(1) as f64,
        translation_within_2_sigma: within as f64 / (3.0 * n),
    }
}

/// Saves `net` as burnpack at `path`.
pub fn save_weights(net: &OpenVoNet, path: &Path) -> Result<(), TrainError> {
    let mut store = BurnpackStore::from_file(path).auto_extension(false).overwrite(true);
    net.save_into(&mut store).map_err(|e| checkpoint_error(path, e))
}

/// Loads weights from `path` into a network built from `config`.
pub fn load_weights(config: &OpenVoConfig, path: &Path, device: &Device) -> Result<OpenVoNet, TrainError> {
    let mut net = config.init(device);
    let mut store = BurnpackStore::from_file(path).auto_extension(false);
    net.load_from(&mut store).map_err(|e| checkpoint_error(path, e))?;
    Ok(net)
}

/// The element-wise mean of the weights in `paths` (checkpoints of one configuration): a cheap
/// ensemble that averages out the noise of the last optimiser steps.
pub fn average_weights(config: &OpenVoConfig, paths: &[PathBuf], device: &Device) -> Result<OpenVoNet, TrainError> {
    use burn::store::burn_pack::{Bytes, Tensor as PackTensor};
    let first = paths.first().ok_or_else(|| TrainError::Data("no checkpoint to average".into()))?;
    let mut sums: Vec<(PackTensor, Vec<f64>)> = Vec::new();
    for path in paths {
        let net = load_weights(config, path, device)?;
        for (k, tensor) in net.collect(None, None, false).into_iter().enumerate() {
            let bytes = tensor.to_bytes().map_err(|e| checkpoint_error(path, e))?;
            let values = bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64);
            match sums.get_mut(k) {
                Some((t, sum)) if t.name == tensor.name => sum.iter_mut().zip(values).for_each(|(s, v)| *s += v),
                Some(_) => return Err(checkpoint_error(path, "tensor order differs between checkpoints")),
                None => sums.push((tensor, values.collect())),
            }
        }
    }
    let n = paths.len() as f64;
    let tensors: Vec<PackTensor> = sums
        .into_iter()
        .map(|(t, sum)| {
            let bytes: Vec<u8> = sum.iter().flat_map(|v| ((v / n) as f32).to_le_bytes()).collect();
            PackTensor::new(t.name.clone(), t.dtype, t.shape.clone(), t.param_id, Bytes::from_bytes_vec(bytes))
        })
        .collect();
    let mut net = config.init(device);
    let result = net.apply(tensors, None, None, false);
    if !result.errors.is_empty() || !result.missing.is_empty() {
        return Err(checkpoint_error(first, format!("averaging: {:?} / missing {:?}", result.errors, result.missing)));
    }
    Ok(net)
}

/// Averages checkpoints of the run in `dir` into `dir/model-averaged.bpk` (+ its `.json`), and
/// validates the average on the run's validation pairs (and its slow ones, if it has any).
pub fn average_run(
    dir: &Path,
    data_dir: &Path,
    paths: &[PathBuf],
) -> Result<(PathBuf, Validation, Option<Validation>), TrainError> {
    let files = RunFiles { dir: dir.to_path_buf() };
    let config = TrainConfig::load(files.config()).map_err(|e| checkpoint_error(&files.config(), e))?;
    let device = Device::flex();
    let net = average_weights(&config.model, paths, &device)?;
    let sets = ValidationSets::load(data_dir, &config)?;
    let out = dir.join("model-averaged.bpk");
    save_weights(&net, &out)?;
    config.model.save(out.with_extension("json"))?;
    Ok((out, validate(&net, &sets.cruise, &device), sets.validate_slow(&net, &device)))
}

/// The validation pairs of a run: cruising, and slow where the run has slow validation sequences.
struct ValidationSets {
    cruise: Vec<PairRecord>,
    slow: Vec<PairRecord>,
}

impl ValidationSets {
    fn load(data_dir: &Path, config: &TrainConfig) -> Result<Self, TrainError> {
        let cruise = pairs_cached(
            data_dir,
            "validation",
            config.first_seed + config.sequences as u64,
            config.validation_sequences,
            SpeedRange::Cruise,
            config,
        )?;
        let slow = pairs_cached(
            data_dir,
            "validation-slow",
            config.first_seed + SLOW_SEED_OFFSET + config.slow_sequences as u64,
            config.slow_validation_sequences,
            SpeedRange::Slow,
            config,
        )?;
        Ok(ValidationSets { cruise, slow })
    }

    /// The slow validation, `None` where the run has no slow validation sequences.
    fn validate_slow(&self, net: &OpenVoNet, device: &Device) -> Option<Validation> {
        (!self.slow.is_empty()).then(|| validate(net, &self.slow, device))
    }
}

/// Paths of a run folder.
struct RunFiles {
    dir: PathBuf,
}

impl RunFiles {
    fn config(&self) -> PathBuf {
        self.dir.join("train.json")
    }
    fn model(&self) -> PathBuf {
        self.dir.join("checkpoint").join("model.bpk")
    }
    fn optimizer(&self) -> PathBuf {
        self.dir.join("checkpoint").join("optimizer.bpk")
    }
    fn progress(&self) -> PathBuf {
        self.dir.join("checkpoint").join("progress.json")
    }
    fn snapshot(&self, step: usize) -> PathBuf {
        self.dir.join("checkpoint").join(format!("step-{step}.bpk"))
    }
    fn log(&self) -> PathBuf {
        self.dir.join("loss.csv")
    }
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Steps done in total.
    pub steps: usize,
    /// Training seconds in total (all sessions).
    pub seconds: f64,
    /// Final validation.
    pub validation: Validation,
    /// Final validation on the slow validation sequences, if the run has any.
    pub slow_validation: Option<Validation>,
    /// The trained weights.
    pub weights: PathBuf,
}

/// Trains (or resumes, when `dir` holds a checkpoint of the same configuration) and writes
/// `dir/model.bpk` + `dir/model.json` at the end. `data_dir` caches rendered pairs. With
/// `pause_at`, stops after that step with a checkpoint (to resume later).
pub fn train(
    config: &TrainConfig,
    dir: &Path,
    data_dir: &Path,
    progress: bool,
    pause_at: Option<usize>,
) -> Result<TrainSummary, TrainError> {
    let files = RunFiles { dir: dir.to_path_buf() };
    std::fs::create_dir_all(dir.join("checkpoint"))?;
    let device = Device::flex().autodiff();
    let mut pairs = pairs_cached(data_dir, "train", config.first_seed, config.sequences, SpeedRange::Cruise, config)?;
    pairs.extend(pairs_cached(
        data_dir,
        "train-slow",
        config.first_seed + SLOW_SEED_OFFSET,
        config.slow_sequences,
        SpeedRange::Slow,
        config,
    )?);
    if let Some(max_dt) = config.max_dt_s {
        pairs.retain(|p| p.dt_s <= max_dt + 1e-4);
    }
    let validation_sets = ValidationSets::load(data_dir, config)?;
    let validation_pairs = &validation_sets.cruise;
    if pairs.is_empty() {
        return Err(TrainError::Data("no training pairs".into()));
    }
    tracing::info!(
        pairs = pairs.len(),
        validation = validation_pairs.len(),
        slow_validation = validation_sets.slow.len(),
        "training data ready"
    );

    // Seeded initialisation: the same configuration gives the same network.
    device.seed(config.seed);
    let mut net = config.model.init(&device);
    if let Some(init) = &config.init_from {
        let mut store = BurnpackStore::from_file(init).auto_extension(false);
        net.load_from(&mut store).map_err(|e| checkpoint_error(Path::new(init), e))?;
        tracing::info!(init, "starting from these weights");
    }
    let mut optimizer = AdamWConfig::new()
        .with_weight_decay(config.weight_decay)
        .with_grad_clipping(Some(GradientClippingConfig::Norm(config.clip_norm)))
        .init();
    let mut state = Progress { step: 0, seconds: 0.0, validation: None };
    if files.progress().exists() {
        let saved = TrainConfig::load(files.config()).map_err(|e| checkpoint_error(&files.config(), e))?;
        if saved.to_string() != config.to_string() {
            return Err(checkpoint_error(&files.config(), "the run folder holds a different configuration"));
        }
        let mut store = BurnpackStore::from_file(files.model()).auto_extension(false);
        net.load_from(&mut store).map_err(|e| checkpoint_error(&files.model(), e))?;
        optimizer = optimizer.load(files.optimizer()).map_err(|e| checkpoint_error(&files.optimizer(), e))?;
        state = serde_json::from_str(&std::fs::read_to_string(files.progress())?)
            .map_err(|e| checkpoint_error(&files.progress(), e))?;
        truncate_log(&files.log(), state.step)?;
        tracing::info!(step = state.step, "resumed");
    } else {
        config.save(files.config())?;
        // The checkpoint's weights load with `--weights DIR/checkpoint/model.bpk`.
        config.model.save(files.dir.join("checkpoint").join("model.json"))?;
        std::fs::write(files.log(), "step,learning_rate,loss,translation_mse,rotation_nll,variance_nll,seconds\n")?;
    }

    let bar =
        if progress { indicatif::ProgressBar::new(config.steps as u64) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps, {elapsed} elapsed, {eta} left  {msg}")
            .expect("template"),
    );
    bar.set_position(state.step as u64);
    let mut log = std::fs::OpenOptions::new().append(true).open(files.log())?;
    let started = Instant::now();
    let seconds_before = state.seconds;
    let mut step = state.step;
    let last = pause_at.unwrap_or(config.steps).min(config.steps);
    let augmentation = Augmentation { structure_depth_factor: config.structure_depth_factor, ..Augmentation::TRAIN };
    while step < last {
        let mut rng = SplitMix64::new(config.seed.wrapping_mul(0x9e37_79b9).wrapping_add(step as u64));
        let prepared: Vec<_> = (0..config.batch)
            .map(|_| {
                let record = &pairs[(rng.next_u64() % pairs.len() as u64) as usize];
                prepare(record, &augmentation, &mut rng)
            })
            .collect();
        let inputs: Vec<PairInput> = prepared.iter().map(|(i, _, _)| i.clone()).collect();
        let (rotations, translations): (Vec<_>, Vec<_>) = prepared.iter().map(|(_, r, t)| (*r, *t)).unzip();
        let (r, t) = targets(&rotations, &translations, &device);
        let output = net.forward(batch(&inputs, &device));
        let loss = openvo_loss(&output, r, t, &config.loss);
        let lr = config.learning_rate_at(step);
        let total = loss.total.clone().inner().into_scalar::<f32>() as f64;
        if !total.is_finite() {
            return Err(TrainError::Data(format!("non-finite loss at step {step}")));
        }
        let grads = GradientsParams::from_grads(loss.total.backward(), &net);
        net = optimizer.step(lr, net, grads);
        step += 1;
        let seconds = seconds_before + started.elapsed().as_secs_f64();
        writeln!(
            log,
            "{step},{lr:.6e},{total:.6},{:.6},{:.6},{:.6},{seconds:.1}",
            loss.translation, loss.rotation_nll, loss.variance_nll
        )?;
        bar.set_position(step as u64);
        bar.set_message(format!("loss {total:.3} (t² {:.3}, R nll {:.2})", loss.translation, loss.rotation_nll));
        if step.is_multiple_of(config.checkpoint_every) || step == last {
            let validation = validate(&net.valid(), validation_pairs, &Device::flex());
            tracing::info!(
                step,
                seconds = seconds as u64,
                t_err_m = format!("{:.3}", validation.translation_error_m),
                rel = format!("{:.3}", validation.relative_translation_error),
                r_err_deg = format!("{:.3}", validation.rotation_error_deg),
                "validation"
            );
            if let Some(slow) = validation_sets.validate_slow(&net.valid(), &Device::flex()) {
                tracing::info!(
                    step,
                    t_err_m = format!("{:.3}", slow.translation_error_m),
                    r_err_deg = format!("{:.3}", slow.rotation_error_deg),
                    "slow validation"
                );
            }
            state = Progress { step, seconds, validation: Some(validation) };
            save_weights(&net, &files.model())?;
            save_weights(&net, &files.snapshot(step))?;
            if let Some(old) = step.checked_sub(config.average_last * config.checkpoint_every) {
                let _ = std::fs::remove_file(files.snapshot(old));
            }
            optimizer.save(files.optimizer()).map_err(|e| checkpoint_error(&files.optimizer(), e))?;
            std::fs::write(files.progress(), serde_json::to_string_pretty(&state).expect("json"))?;
            log.flush()?;
        }
    }
    bar.finish_and_clear();
    let weights = dir.join("model.bpk");
    let snapshots: Vec<PathBuf> = (0..config.average_last)
        .filter_map(|k| step.checked_sub(k * config.checkpoint_every))
        .map(|s| files.snapshot(s))
        .filter(|p| p.exists())
        .collect();
    if step == config.steps && snapshots.len() > 1 {
        let averaged = average_weights(&config.model, &snapshots, &Device::flex())?;
        save_weights(&averaged, &weights)?;
        let validation = validate(&averaged, validation_pairs, &Device::flex());
        tracing::info!(checkpoints = snapshots.len(), ?validation, "averaged weights");
        state.validation = Some(validation);
    } else {
        save_weights(&net, &weights)?;
    }
    config.model.save(dir.join("model.json"))?;
    crate::train::plot_loss(&files.log(), &dir.join("loss.svg"))?;
    let validation = state.validation.unwrap_or_else(|| validate(&net.valid(), validation_pairs, &Device::flex()));
    let slow_validation =
        validation_sets.validate_slow(&load_weights(&config.model, &weights, &Device::flex())?, &Device::flex());
    Ok(TrainSummary { steps: step, seconds: state.seconds, validation, slow_validation, weights })
}

/// Drops log lines after `step` (a resumed run rewrites them).
fn truncate_log(path: &Path, step: usize) -> std::io::Result<()> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| l.split(',').next().and_then(|s| s.parse::<usize>().ok()).is_none_or(|s| s <= step))
        .collect();
    std::fs::write(path, kept.join("\n") + "\n")
}

/// An SVG plot of the loss log (total loss, smoothed, against step).
pub fn plot_loss(csv: &Path, svg: &Path) -> std::io::Result<()> {
    let text = std::fs::read_to_string(csv)?;
    let points: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            let step = it.next()?.parse().ok()?;
            let loss: f64 = it.nth(1)?.parse().ok()?;
            Some((step, loss))
        })
        .collect();
    let (w, h, pad) = (640.0, 360.0, 40.0);
    let mut body = String::new();
    if points.len() >= 2 {
        let window = (points.len() / 50).max(1);
        let smooth: Vec<(f64, f64)> = points
            .windows(window)
            .map(|p| (p[p.len() - 1].0, p.iter().map(|q| q.1).sum::<f64>() / p.len() as f64))
            .collect();
        let (x_max, y_min, y_max) = (
            smooth.last().map(|p| p.0).unwrap_or(1.0),
            smooth.iter().map(|p| p.1).fold(f64::INFINITY, f64::min),
            smooth.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max),
        );
        let span = (y_max - y_min).max(1e-9);
        let path: Vec<String> = smooth
            .iter()
            .map(|(x, y)| {
                format!(
                    "{:.1},{:.1}",
                    pad + x / x_max * (w - 2.0 * pad),
                    h - pad - (y - y_min) / span * (h - 2.0 * pad)
                )
            })
            .collect();
        body = format!(
            "<polyline fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"1.5\" points=\"{}\"/>\
             <text x=\"{pad}\" y=\"20\" font-size=\"12\">training loss (smoothed), {y_min:.2} … {y_max:.2}, steps 0 … {x_max}</text>",
            path.join(" ")
        );
    }
    std::fs::write(
        svg,
        format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\"><rect width=\"100%\" height=\"100%\" fill=\"white\"/>{body}</svg>\n"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(steps: usize) -> TrainConfig {
        TrainConfig::new(OpenVoConfig::tiny(), LossWeights::new())
            .with_sequences(2)
            .with_frames(6)
            .with_strides(vec![1, 2])
            .with_validation_sequences(1)
            .with_slow_sequences(1)
            .with_slow_validation_sequences(1)
            .with_batch(2)
            .with_steps(steps)
            .with_warmup(1)
            .with_checkpoint_every(2)
    }

    #[test]
    fn resumed_training_equals_uninterrupted_training() {
        let data = tempfile::tempdir().unwrap();
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let straight = train(&tiny(4), a.path(), data.path(), false, None).unwrap();
        // The same run paused after 3 steps (checkpoint at 2 and 3), then resumed to 4.
        train(&tiny(4), b.path(), data.path(), false, Some(3)).unwrap();
        let resumed = train(&tiny(4), b.path(), data.path(), false, None).unwrap();
        assert_eq!(resumed.steps, 4);
        let device = Device::flex();
        let wa = load_weights(&OpenVoConfig::tiny(), &straight.weights, &device).unwrap();
        let wb = load_weights(&OpenVoConfig::tiny(), &resumed.weights, &device).unwrap();
        let pairs = pairs_cached(data.path(), "validation", 10_002, 1, SpeedRange::Cruise, &tiny(4)).unwrap();
        assert_eq!(validate(&wa, &pairs, &device), validate(&wb, &pairs, &device));
        // The slow sequences are trained on and validated apart.
        let slow = resumed.slow_validation.expect("a slow validation");
        assert_eq!(Some(slow), straight.slow_validation);
        assert!(slow.pairs > 0 && slow.rotation_error_deg.is_finite());
        let cached: Vec<String> =
            std::fs::read_dir(data.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into()).collect();
        assert!(cached.iter().any(|n| n.starts_with("train-slow-110000-1-")), "{cached:?}");
        let log = std::fs::read_to_string(b.path().join("loss.csv")).unwrap();
        assert_eq!(log.lines().count(), 5, "header + 4 steps:\n{log}");
        assert!(b.path().join("loss.svg").exists());
    }
}
