//! The `openvo` command line.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use nalgebra::Vector3;

use openvo::eval::{self, EvalOptions, TrajectoryFormat};

#[derive(Parser)]
#[command(name = "openvo", version, about = "Open-world monocular metric visual odometry (OpenVO) with a ROS 2 node")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the ROS 2 node. Options go after `--ros-args` as for any ROS 2 node:
    /// `-r from:=to`, `-r __ns:=/ns`, `-r __node:=name`, `-p name:=value`, `--params-file FILE`.
    Node {
        /// `--ros-args ...`
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        ros_args: Vec<String>,
    },
    /// Print the node's parameters, their defaults and what they do.
    Params,
    /// KITTI/XVO metrics of a trajectory against ground truth.
    Eval(EvalArgs),
    /// Dense optical flow between two images (Middlebury .flo, optional colour picture).
    Flow(FlowArgs),
    /// Run the pipeline offline over every frame of an image folder (KITTI layout).
    Run(RunArgs),
    /// Estimate the focal length of an uncalibrated camera from an image folder (the road while
    /// the car turns), with its uncertainty.
    Intrinsics(IntrinsicsArgs),
    /// Render a synthetic driving sequence with exact ground truth (KITTI layout).
    Synth(SynthArgs),
    /// Render a synthetic drive, run the pipeline on it and evaluate against its ground truth.
    Demo(DemoArgs),
    /// Train the OpenVO network on synthetic pairs (resumes from the run folder's checkpoint).
    Train(TrainArgs),
    /// rosbag2 MCAP bags: play onto DDS, record from DDS, list contents.
    Bag {
        #[command(subcommand)]
        action: BagCommand,
    },
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Run folder: configuration, checkpoints, loss log and the final weights.
    #[arg(long)]
    out: PathBuf,
    /// Network size: cpu (shipped), tiny (tests) or paper (GPU-sized).
    #[arg(long, default_value = "cpu")]
    size: String,
    /// Optimiser steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Training sequences rendered.
    #[arg(long)]
    sequences: Option<usize>,
    /// Frames per sequence.
    #[arg(long)]
    frames: Option<usize>,
    /// Further training sequences at slow speeds: half pulling away from rest, half creeping at
    /// 1-6 m/s with stops.
    #[arg(long)]
    slow_sequences: Option<usize>,
    /// Slow validation sequences, validated and reported apart.
    #[arg(long)]
    slow_validation_sequences: Option<usize>,
    /// Pairs per batch.
    #[arg(long)]
    batch: Option<usize>,
    /// Steps between checkpoints.
    #[arg(long)]
    checkpoint_every: Option<usize>,
    /// Ablations: drop the time layers, the 3D flow or the context encoder.
    #[arg(long, value_delimiter = ',')]
    without: Vec<String>,
    /// Pair strides (multi-time-scale), e.g. 1,2,3,4.
    #[arg(long, value_delimiter = ',')]
    strides: Vec<usize>,
    /// Train only on pairs at most this many seconds apart (single-time-scale ablation).
    #[arg(long)]
    max_dt: Option<f32>,
    /// Stop (with a checkpoint) after this step, to resume later.
    #[arg(long)]
    pause_at: Option<usize>,
    /// Where rendered training pairs are cached.
    #[arg(long, default_value = "target/openvo-train-data")]
    data: PathBuf,
    /// Start from these weights (a burnpack of the same network configuration) instead of a seeded
    /// initialisation: fine-tuning.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Peak learning rate.
    #[arg(long)]
    learning_rate: Option<f64>,
    /// The final weights are the mean of the last this many checkpoints.
    #[arg(long)]
    average_last: Option<usize>,
    /// Seed of the initialisation, the batch sampler and the augmentation (default 7).
    #[arg(long)]
    seed: Option<u64>,
    /// Augmentation: rescale the depth of off-road structure (everything not on the road plane)
    /// by up to this factor either way in half of the pairs, so that its flow does not set the
    /// scale (1 = off).
    #[arg(long)]
    structure_depth_factor: Option<f32>,
    /// Instead of training: average these checkpoints of the run into OUT/model-averaged.bpk.
    #[arg(long, num_args = 1..)]
    average: Vec<PathBuf>,
}

#[derive(Subcommand)]
enum BagCommand {
    /// Publish a bag's messages on DDS with their original timing.
    Play {
        /// The bag (.mcap file or rosbag2 directory).
        bag: PathBuf,
        /// Speed factor.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Repeat until stopped.
        #[arg(long = "loop")]
        looped: bool,
        /// Publish rosgraph_msgs/Clock on /clock with the bag time.
        #[arg(long)]
        clock: bool,
        /// Only these topics.
        #[arg(long, num_args = 1..)]
        topics: Vec<String>,
        /// Seconds to wait at most, before the first message, for every played topic to have a
        /// subscriber (playing starts as soon as all have one).
        #[arg(long, default_value_t = 1.0)]
        settle: f64,
    },
    /// Record topics from DDS into an MCAP bag until SIGINT/SIGTERM (or --duration, or
    /// --max-messages).
    Record {
        /// Output bag.
        #[arg(short = 'o', long)]
        output: PathBuf,
        /// Topics, as TOPIC or TOPIC:pkg/msg/Type (the type is discovered when omitted).
        #[arg(required = true)]
        topics: Vec<String>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Stop once this many messages (all topics together) are recorded.
        #[arg(long)]
        max_messages: Option<usize>,
    },
    /// List a bag's topics, types and message counts.
    Info {
        /// The bag.
        bag: PathBuf,
    },
}

#[derive(clap::Args, Clone)]
struct SynthCommon {
    /// Frame rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Image width, pixels.
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 384)]
    height: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 80.0)]
    hfov: f64,
    /// What carries the camera: car (a street, the vehicle model) or robot (a hall with a tiled
    /// floor, slow drives and turns on the spot).
    #[arg(long, default_value = "car")]
    platform: openvo::core::platform::Platform,
    /// Camera height, metres (default: 1.65 on a car, 0.3 on a robot).
    #[arg(long)]
    camera_height: Option<f64>,
    /// Camera pitch, degrees (positive down).
    #[arg(long, default_value_t = 0.0)]
    camera_pitch_deg: f64,
    /// Top speed of the vehicle or robot model, m/s (default: 20 for a car, 0.6 for a robot).
    #[arg(long)]
    max_speed: Option<f64>,
    /// Drive along a recorded trajectory instead (KITTI poses file; 10 Hz stamps unless --route-times).
    #[arg(long)]
    route: Option<PathBuf>,
    /// Stamps of --route, seconds per line.
    #[arg(long, requires = "route")]
    route_times: Option<PathBuf>,
    /// Sensor noise, grey levels.
    #[arg(long, default_value_t = 1.5)]
    noise: f32,
    /// Motion blur: exposure time, milliseconds (0: none).
    #[arg(long, default_value_t = 0.0)]
    motion_blur_ms: f64,
    /// JPEG artefacts: encode every frame at this quality (1-100) and decode it.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: Option<u8>,
    /// Cross roads every 120-220 m.
    #[arg(long)]
    intersections: bool,
    /// Camera roll, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    camera_roll_deg: f64,
    /// Camera yaw, degrees, positive to the left (180: looking backwards).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    camera_yaw_deg: f64,
    /// Principal point offset from the image centre, pixels: DX,DY.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    principal_offset: Vec<f64>,
    /// Timestamp jitter, seconds (standard deviation).
    #[arg(long, default_value_t = 0.0)]
    stamp_jitter: f64,
    /// Probability that a frame is dropped (a gap in the stamps).
    #[arg(long, default_value_t = 0.0)]
    drop_probability: f64,
    /// Moving vehicles: half ahead in the ego lane, half oncoming.
    #[arg(long, default_value_t = 0)]
    moving_vehicles: usize,
    /// Radial lens distortion K1,K2 (plumb_bob; the bag's CameraInfo carries it), e.g. -0.25,0.07.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    radial_distortion: Vec<f64>,
}

impl SynthCommon {
    /// The camera's height above the ground, metres.
    fn camera_height_m(&self) -> f64 {
        self.camera_height.unwrap_or(self.platform.default_camera_height_m())
    }

    /// The drive of world and route `seed`, `frames` long, with these options.
    fn config(&self, seed: u64, frames: usize) -> Result<openvo::synth::SynthConfig> {
        use openvo::core::platform::Platform;
        use openvo::synth::{
            trajectory::{RobotModel, VehicleModel},
            RouteSource, SynthConfig,
        };
        let mut c = SynthConfig::default_with_seed(seed);
        c.frames = frames;
        c.fps = self.fps;
        c.width = self.width;
        c.height = self.height;
        c.hfov_deg = self.hfov;
        c.noise_sigma = self.noise;
        if !(self.motion_blur_ms >= 0.0 && self.motion_blur_ms.is_finite()) {
            bail!("--motion-blur-ms must be >= 0");
        }
        c.motion_blur_s = self.motion_blur_ms * 1e-3;
        c.jpeg_quality = self.jpeg_quality;
        c.moving_vehicles = self.moving_vehicles;
        c.intersections = self.intersections;
        c.principal_offset = match self.principal_offset.as_slice() {
            [] => (0.0, 0.0),
            [dx, dy] if dx.is_finite() && dy.is_finite() => (*dx, *dy),
            other => bail!("--principal-offset takes two numbers DX,DY, got {other:?}"),
        };
        if !(self.stamp_jitter >= 0.0 && self.stamp_jitter.is_finite()) {
            bail!("--stamp-jitter must be >= 0");
        }
        if !(0.0..1.0).contains(&self.drop_probability) {
            bail!("--drop-probability must be in [0, 1)");
        }
        c.stamp_jitter_s = self.stamp_jitter;
        c.drop_probability = self.drop_probability;
        c.radial_distortion = match self.radial_distortion.as_slice() {
            [] => None,
            [k1, k2] if k1.is_finite() && k2.is_finite() => Some((*k1, *k2)),
            other => bail!("--radial-distortion takes two finite numbers K1,K2, got {other:?}"),
        };
        c.mount = openvo::core::geometry::CameraMount::forward_at_height(self.camera_height_m());
        c.mount.pitch = self.camera_pitch_deg.to_radians();
        c.mount.roll = self.camera_roll_deg.to_radians();
        c.mount.yaw = self.camera_yaw_deg.to_radians();
        c.route = match (&self.route, self.platform) {
            (None, Platform::Car) => RouteSource::Model(VehicleModel {
                max_speed: self.max_speed.unwrap_or(VehicleModel::default().max_speed),
                ..Default::default()
            }),
            (None, Platform::Robot) => RouteSource::Robot(RobotModel {
                max_speed: self.max_speed.unwrap_or(RobotModel::default().max_speed),
                ..Default::default()
            }),
            (_, Platform::Handheld) => bail!("synth renders a car's street or a robot's hall, not a hand-held camera"),
            (Some(_), Platform::Robot) => bail!("--route drives a car's street; a robot's route comes from its model"),
            (Some(path), Platform::Car) => {
                let poses = eval::read_trajectory(&path.to_string_lossy(), Some(TrajectoryFormat::Kitti))?.poses;
                let stamps = match &self.route_times {
                    Some(t) => std::fs::read_to_string(t)
                        .with_context(|| format!("reading {}", t.display()))?
                        .lines()
                        .filter(|l| !l.trim().is_empty())
                        .map(|l| l.trim().parse::<f64>().with_context(|| format!("bad stamp '{l}'")))
                        .collect::<Result<Vec<f64>>>()?,
                    None => (0..poses.len()).map(|i| i as f64 * 0.1).collect(),
                };
                RouteSource::Recorded { poses, stamps }
            }
        };
        Ok(c)
    }
}

#[derive(clap::Args)]
struct SynthArgs {
    /// Output folder (KITTI layout).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also (or only) write a rosbag2 MCAP bag: images, CameraInfo, depth, ground-truth odometry.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Also write ground-truth optical flow (flow/NNNNNN.flo).
    #[arg(long)]
    flow: bool,
    /// Seed of the world, the route and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frames.
    #[arg(long, default_value_t = 100)]
    frames: usize,
    #[command(flatten)]
    common: SynthCommon,
}

#[derive(clap::Args)]
struct DemoArgs {
    /// Where to write the sequence, the trajectory and the plot (default: a temporary folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of the world, the route and the noise (the default's route turns within the first
    /// 15 s, the frames the focal length is estimated from).
    #[arg(long, default_value_t = DEMO_SEED)]
    seed: u64,
    /// Frames.
    #[arg(long, default_value_t = 300)]
    frames: usize,
    #[command(flatten)]
    common: SynthCommon,
    /// Motion estimator: window (the keyframe window over flow tracks with the network's steps
    /// as factors), geometric (the same window without the network) or network-only (the
    /// network's own steps alone, 0.2 s apart: an ablation).
    #[arg(long, default_value = "window")]
    estimator: String,
    /// Network weights (burnpack, with its .json configuration beside it); default: shipped.
    #[arg(long, default_value = "")]
    weights: String,
}

#[derive(clap::Args)]
struct RunArgs {
    /// A rosbag2 MCAP bag (file or directory), or a folder with image_0/ (or image_2/, or
    /// images directly) and times.txt.
    input: PathBuf,
    /// Bags: the image topic (default: the first Image or CompressedImage topic).
    #[arg(long)]
    image_topic: Option<String>,
    /// Write the odometry (nav_msgs/Odometry on /openvo/odom, the final nav_msgs/Path on
    /// /openvo/path) to a rosbag2 MCAP file.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Frame rate, when there is no times.txt (or to override it).
    #[arg(long)]
    fps: Option<f64>,
    /// Use every k-th frame (a lower frame rate).
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Camera height above the ground, metres (default: a bag's TF, else the platform's: 1.65
    /// for a car, 0.3 for a robot).
    #[arg(long)]
    camera_height: Option<f64>,
    /// Standard deviation of the camera height, metres: with the focal length's, the
    /// uncertainty of the metric scale that the pose covariance carries.
    #[arg(long, default_value_t = openvo::runner::DEFAULT_CAMERA_HEIGHT_SIGMA_M)]
    camera_height_sigma: f64,
    /// What carries the camera: car (up to 70 m/s), robot (3 m/s) or handheld (5 m/s); a step
    /// faster than that is limited to it, its covariance widened, and reported.
    #[arg(long, default_value = "car")]
    platform: openvo::core::platform::Platform,
    /// Folders: read each image's metric depth from DIR/depth/ (16-bit PNG, millimetres, 0 = no
    /// reading, named as the image) and measure the scale on it (the window estimators).
    #[arg(long)]
    use_depth: bool,
    /// Motion estimator: window (the keyframe window over flow tracks with the network's steps
    /// as factors), geometric (the same window without the network) or network-only (the
    /// network's own steps alone, 0.2 s apart: an ablation).
    #[arg(long, default_value = "window")]
    estimator: String,
    /// Network weights (burnpack, with its .json configuration beside it); default: shipped.
    #[arg(long, default_value = "")]
    weights: String,
    /// Camera pitch, degrees, positive looking down (default: a bag's TF, else 0).
    #[arg(long)]
    camera_pitch_deg: Option<f64>,
    /// Camera yaw, degrees, positive to the left (180: a camera looking backwards; default: a
    /// bag's TF, else 0).
    #[arg(long, allow_hyphen_values = true)]
    camera_yaw_deg: Option<f64>,
    /// Bags without --camera-height / --camera-pitch-deg / --camera-yaw-deg: the mount is the bag's transform
    /// (/tf_static, /tf) from this frame, whose origin is on the ground, to the images' frame.
    #[arg(long, default_value = "base_link")]
    base_frame: String,
    /// Horizontal field of view, degrees.
    #[arg(long, conflicts_with_all = ["fx", "calib"])]
    hfov: Option<f64>,
    /// Focal length, pixels.
    #[arg(long, conflicts_with = "calib")]
    fx: Option<f64>,
    /// Calibration file: KITTI (first 3x4 projection matrix) or a ROS camera-calibration YAML
    /// (its lens distortion, plumb_bob / rational_polynomial / equidistant, is undistorted).
    #[arg(long)]
    calib: Option<String>,
    /// With no intrinsics (no --calib, --fx, --hfov or CameraInfo): estimate the focal length
    /// from up to this many first frames (the road while the car turns), held back until then,
    /// and where they do not turn enough, from the later frames that turn; 0: assume the default
    /// 80 deg FoV.
    #[arg(long, default_value_t = openvo::priors::intrinsics::DEFAULT_CALIBRATION_FRAMES)]
    self_calibration_frames: usize,
    /// Time between keyframes, seconds: each frame is measured from the last keyframe (default:
    /// the estimator's own: 0 = every frame for the window estimators, network-only 0.2 s).
    #[arg(long)]
    keyframe_interval: Option<f64>,
    /// An ONNX monocular metric-depth model for the network's depth prior instead of the road
    /// plane (window, network-only; needs the `onnx` feature and ORT_DYLIB_PATH; contract in
    /// src/priors/depth_model.rs).
    #[arg(long)]
    depth_model: Option<PathBuf>,
    /// Write the camera trajectory in TUM format.
    #[arg(long)]
    tum: Option<PathBuf>,
    /// Write the camera trajectory in KITTI format.
    #[arg(long)]
    kitti: Option<PathBuf>,
    /// Ground truth (KITTI or TUM, full frame rate) to evaluate against.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// With --gt: write a plot, PATH.svg and PATH.png.
    #[arg(long, requires = "gt")]
    plot: Option<PathBuf>,
}

#[derive(Clone, Copy, ValueEnum)]
enum FlowPreset {
    Fast,
    Medium,
    Accurate,
}

#[derive(clap::Args)]
struct FlowArgs {
    /// First image.
    first: PathBuf,
    /// Second image.
    second: PathBuf,
    /// Output .flo file.
    #[arg(long)]
    out: PathBuf,
    /// Colour visualisation (PNG).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Speed/accuracy preset.
    #[arg(long, value_enum, default_value = "medium")]
    preset: FlowPreset,
    /// Compute the flow this many times after one warm-up run and report the median time (for
    /// benchmarks).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
}

#[derive(clap::Args)]
struct IntrinsicsArgs {
    /// A folder with image_0/ (or image_2/, or images directly).
    input: PathBuf,
    /// Use every k-th frame.
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Frames to use at most.
    #[arg(long, default_value_t = openvo::priors::intrinsics::DEFAULT_CALIBRATION_FRAMES)]
    max_frames: usize,
    /// Camera pitch, degrees, positive looking down (where the search starts).
    #[arg(long, default_value_t = 0.0)]
    camera_pitch_deg: f64,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    Auto,
    Kitti,
    Tum,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// Ground-truth trajectory (KITTI or TUM).
    #[arg(long)]
    gt: PathBuf,
    /// Estimated trajectory (KITTI or TUM), one pose per evaluated frame.
    #[arg(long)]
    est: PathBuf,
    /// File format of both files.
    #[arg(long, value_enum, default_value = "auto")]
    format: FormatArg,
    /// Keep every k-th ground-truth frame (the estimate was made at the reduced rate).
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Write a top-view plot: PATH.svg and PATH.png (an extension on PATH is replaced).
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn main() -> Result<()> {
    openvo::heap::keep_freed_memory();
    let cli = Cli::parse();
    match cli.command {
        Command::Node { ros_args } => Ok(openvo::node::run_from_args(&ros_args)?),
        Command::Params => {
            for p in openvo::params::table::PARAMS {
                println!("{:<22} {:<22} {}", p.name, (p.default)().to_string(), p.description);
            }
            Ok(())
        }
        Command::Eval(args) => run_eval(args),
        Command::Flow(args) => run_flow(args),
        Command::Run(args) => run_offline(args),
        Command::Intrinsics(args) => run_intrinsics(args),
        Command::Synth(args) => run_synth(args),
        Command::Demo(args) => run_demo(args),
        Command::Bag { action } => run_bag_command(action),
        Command::Train(args) => run_train(args),
    }
}

fn run_train(args: TrainArgs) -> anyhow::Result<()> {
    openvo::node::init_logging(None);
    if !args.average.is_empty() {
        let (path, v, slow) = openvo::train::average_run(&args.out, &args.data, &args.average)?;
        println!("average of {} checkpoints: {v}; weights {}", args.average.len(), path.display());
        if let Some(slow) = slow {
            println!("slow {slow}");
        }
        return Ok(());
    }
    use openvo::model::loss::LossWeights;
    use openvo::model::OpenVoConfig;
    use openvo::train::TrainConfig;
    let mut model = match args.size.as_str() {
        "cpu" => OpenVoConfig::cpu(),
        "tiny" => OpenVoConfig::tiny(),
        "paper" => OpenVoConfig::paper(),
        other => anyhow::bail!("unknown --size {other} (cpu, tiny, paper)"),
    };
    for part in &args.without {
        match part.as_str() {
            "time" => model.use_time = false,
            "flow3d" => model.use_flow3d = false,
            "context" => model.use_context = false,
            other => anyhow::bail!("unknown --without {other} (time, flow3d, context)"),
        }
    }
    let mut config = TrainConfig::new(model, LossWeights::new());
    if let Some(v) = args.steps {
        config.steps = v;
    }
    if let Some(v) = args.sequences {
        config.sequences = v;
    }
    if let Some(v) = args.frames {
        config.frames = v;
    }
    if let Some(v) = args.slow_sequences {
        config.slow_sequences = v;
    }
    if let Some(v) = args.slow_validation_sequences {
        config.slow_validation_sequences = v;
    }
    if let Some(v) = args.batch {
        config.batch = v;
    }
    if let Some(v) = args.checkpoint_every {
        config.checkpoint_every = v;
    }
    if !args.strides.is_empty() {
        config.strides = args.strides;
    }
    if let Some(v) = args.learning_rate {
        config.learning_rate = v;
    }
    if let Some(v) = args.average_last {
        config.average_last = v;
    }
    if let Some(v) = args.seed {
        config.seed = v;
    }
    if let Some(v) = args.structure_depth_factor {
        anyhow::ensure!(v.is_finite() && v >= 1.0, "--structure-depth-factor must be at least 1, got {v}");
        config.structure_depth_factor = v;
    }
    config.init_from = args.init.map(|p| p.display().to_string());
    config.max_dt_s = args.max_dt;
    let summary = openvo::train::train(&config, &args.out, &args.data, true, args.pause_at)?;
    println!(
        "steps {} ({:.0} s): {}; weights {}",
        summary.steps,
        summary.seconds,
        summary.validation,
        summary.weights.display()
    );
    if let Some(slow) = summary.slow_validation {
        println!("slow {slow}");
    }
    Ok(())
}

fn run_eval(args: EvalArgs) -> Result<()> {
    let format = match args.format {
        FormatArg::Auto => None,
        FormatArg::Kitti => Some(TrajectoryFormat::Kitti),
        FormatArg::Tum => Some(TrajectoryFormat::Tum),
    };
    let gt = eval::read_trajectory(&args.gt.to_string_lossy(), format)?;
    let est = eval::read_trajectory(&args.est.to_string_lossy(), format)?;
    if args.stride == 0 {
        bail!("--stride must be at least 1");
    }
    let report = eval::evaluate(&gt, &est, EvalOptions { stride: args.stride }).context("evaluation failed")?;
    if let Some(plot) = &args.plot {
        write_plot(plot, &gt, &est, &report, args.stride)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("frames          {}", report.frames);
    println!("path length     {:.2} m", report.path_length_m);
    match (report.t_err_percent, report.r_err_deg_per_100m) {
        (Some(t), Some(r)) => {
            println!("segments        {} (100-800 m, every 10 frames)", report.segments);
            println!("t_err           {t:.4} %");
            println!("r_err           {r:.4} deg/100m");
        }
        _ => println!("t_err, r_err    undefined: the path is shorter than 100 m (no segment)"),
    }
    println!("ATE             {:.4} m (first-frame alignment)", report.ate_m);
    println!("s_err           {:.4} ({} pairs)", report.s_err, report.s_err_pairs);
    println!("RPE per frame   {:.4} m RMSE, {:.4} deg mean", report.rpe_trans_rmse_m, report.rpe_rot_mean_deg);
    if let Some(a) = report.aligned {
        println!(
            "ATE after fit   SE(3) {:.4} m, Sim(3) {:.4} m (scale {:.4}) — not the paper's protocol",
            a.se3_m, a.sim3_m, a.sim3_scale
        );
    }
    Ok(())
}

fn write_plot(
    path: &std::path::Path,
    gt: &eval::Trajectory,
    est: &eval::Trajectory,
    report: &eval::EvalReport,
    stride: usize,
) -> Result<()> {
    let first_aligned = |poses: &[openvo::core::geometry::Pose3]| -> Vec<Vector3<f64>> {
        let origin = poses.first().map(|p| p.inverse()).unwrap_or_default();
        poses.iter().map(|p| (origin * p).translation.vector).collect()
    };
    let gt_poses: Vec<_> = gt.poses.iter().step_by(stride.max(1)).copied().collect();
    let (g, e) = (first_aligned(&gt_poses), first_aligned(&est.poses));
    let title = format!("ATE {:.2} m, s_err {:.3}", report.ate_m, report.s_err);
    let svg_path = path.with_extension("svg");
    let png_path = path.with_extension("png");
    std::fs::write(&svg_path, eval::plot::svg(&g, &e, &report.position_errors_m, &title))
        .with_context(|| format!("writing {}", svg_path.display()))?;
    eval::plot::png(&g, &e, &report.position_errors_m)
        .save(&png_path)
        .with_context(|| format!("writing {}", png_path.display()))?;
    eprintln!("plot written to {} and {}", svg_path.display(), png_path.display());
    Ok(())
}

fn load_gray(path: &std::path::Path) -> Result<openvo::priors::pyramid::ImageF32> {
    let img = image::open(path).with_context(|| format!("reading {}", path.display()))?.to_luma8();
    let (w, h) = img.dimensions();
    let gray = openvo::core::frame::GrayImage::new(w, h, img.into_raw())
        .with_context(|| format!("{} has no pixels", path.display()))?;
    Ok(openvo::priors::pyramid::ImageF32::from_gray(&gray))
}

fn run_flow(args: FlowArgs) -> Result<()> {
    use openvo::priors::flow::{dense_flow, flow_to_rgb, FlowParams};
    let (a, b) = (load_gray(&args.first)?, load_gray(&args.second)?);
    let params = match args.preset {
        FlowPreset::Fast => FlowParams::FAST,
        FlowPreset::Medium => FlowParams::MEDIUM,
        FlowPreset::Accurate => FlowParams::ACCURATE,
    };
    let mut flow = dense_flow(&a, &b, &params)?;
    let mut times = Vec::new();
    for _ in 0..args.repeat.max(1) {
        let start = std::time::Instant::now();
        flow = dense_flow(&a, &b, &params)?;
        times.push(start.elapsed());
    }
    times.sort();
    let elapsed = times[times.len() / 2];
    let file = std::fs::File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    flow.write_flo(std::io::BufWriter::new(file))?;
    if let Some(png) = &args.png {
        flow_to_rgb(&flow, None).save(png).with_context(|| format!("writing {}", png.display()))?;
    }
    eprintln!("{}x{} flow in {:.1} ms", flow.width, flow.height, elapsed.as_secs_f64() * 1e3);
    Ok(())
}

fn run_intrinsics(args: IntrinsicsArgs) -> Result<()> {
    use openvo::priors::intrinsics::FocalCalibration;
    let folder = openvo::io::image_folder::ImageFolder::open(&args.input, Some(10.0))?;
    let mut mount = openvo::core::geometry::CameraMount::forward_at_height(1.65);
    mount.pitch = args.camera_pitch_deg.to_radians();
    let down = mount.base_from_camera().rotation.inverse() * -nalgebra::Vector3::z();
    let start = std::time::Instant::now();
    let mut calibration = None;
    for i in (0..folder.files.len()).step_by(args.stride.max(1)) {
        let image = folder.load(i).with_context(|| format!("frame {i}"))?;
        let c =
            calibration.get_or_insert_with(|| FocalCalibration::new(image.width, image.height, down, args.max_frames));
        if c.push(&image) {
            break;
        }
    }
    let Some(c) = calibration else { bail!("no frame in {}", args.input.display()) };
    let e = c.estimate();
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "frames": c.frames(),
            "pairs": e.map(|e| e.pairs),
            "fx": e.map(|e| e.fx),
            "hfov_deg": e.map(|e| e.hfov_deg),
            "relative_sigma": e.map(|e| e.relative_sigma).filter(|s| s.is_finite()),
            "reliable": e.is_some_and(|e| e.is_reliable()),
            "seconds": start.elapsed().as_secs_f64(),
        }))?
    );
    Ok(())
}

fn run_offline(args: RunArgs) -> Result<()> {
    use openvo::runner::{run_input, CameraPriors, RunOptions};
    let mount_given = args.camera_height.is_some() || args.camera_pitch_deg.is_some() || args.camera_yaw_deg.is_some();
    let mut mount = openvo::core::geometry::CameraMount::forward_at_height(
        args.camera_height.unwrap_or(args.platform.default_camera_height_m()),
    );
    mount.pitch = args.camera_pitch_deg.unwrap_or(0.0).to_radians();
    mount.yaw = args.camera_yaw_deg.unwrap_or(0.0).to_radians();
    let options = RunOptions {
        mount,
        camera: CameraPriors { hfov_deg: args.hfov, fx: args.fx, calib: args.calib.clone() },
        stride: args.stride,
        fps: args.fps,
        image_topic: args.image_topic.clone(),
        progress: true,
        estimator: openvo::estimators::EstimatorChoice::from_names(&args.estimator, &args.weights)
            .map_err(anyhow::Error::msg)?
            .with_depth_model(args.depth_model.clone())
            .map_err(anyhow::Error::msg)?,
        self_calibration_frames: args.self_calibration_frames,
        keyframe_interval_s: args.keyframe_interval,
        tf_base_frame: (!mount_given).then(|| args.base_frame.clone()),
        camera_height_sigma_m: args.camera_height_sigma,
        platform: args.platform,
        use_depth: args.use_depth,
    };
    let result = run_input(&args.input, &options)?;
    if let Some(path) = &args.mcap {
        write_odometry_bag(path, &result.outputs)?;
    }
    let stamps: Vec<f64> = result.outputs.iter().map(|o| o.stamp_ns as f64 * 1e-9).collect();
    if let Some(path) = &args.tum {
        std::fs::write(path, eval::trajectory::to_tum(&result.camera_poses, &stamps))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.kitti {
        std::fs::write(path, eval::trajectory::to_kitti(&result.camera_poses))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let n = result.outputs.len();
    eprintln!(
        "{n} frames in {:.1} s ({:.1} frames/s); {} unreadable, {} dropped, {} without a measured step, {} faster than a {} goes",
        result.seconds,
        n as f64 / result.seconds.max(1e-9),
        result.unreadable.len(),
        result.dropped,
        result.degraded.len(),
        result.implausible.len(),
        options.platform.name()
    );
    if let Some(calibration) = &result.self_calibration {
        eprintln!("{calibration}");
    }
    if let Some(mount) = &result.mount {
        eprintln!("camera mount: {mount}");
    }
    if let Some(distortion) = &result.distortion {
        eprintln!("lens distortion: {distortion}");
    }
    for (key, value) in &result.priors {
        eprintln!("{key}: {value}");
    }
    for why in result.unreadable.iter().chain(&result.degraded).chain(&result.implausible).take(20) {
        eprintln!("  {why}");
    }
    if let Some(damage) = &result.damage {
        eprintln!("input ended early: {damage}");
    }
    if let Some(gt_path) = &args.gt {
        let gt = eval::read_trajectory(&gt_path.to_string_lossy(), None)?;
        let est = eval::Trajectory { poses: result.camera_poses.clone(), stamps: Some(stamps) };
        if !result.unreadable.is_empty() || result.dropped > 0 || result.damage.is_some() {
            bail!("frames were lost, so the estimate no longer matches the ground truth frame for frame");
        }
        let report = eval::evaluate(&gt, &est, EvalOptions { stride: args.stride })?;
        let truth: Vec<_> = gt.poses.iter().step_by(args.stride.max(1)).copied().collect();
        let consistency =
            eval::consistency::position_consistency(&truth, &result.camera_poses, &result.camera_position_covariances)?;
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "frames": report.frames, "path_length_m": report.path_length_m, "t_err_percent": report.t_err_percent,
                "r_err_deg_per_100m": report.r_err_deg_per_100m, "ate_m": report.ate_m, "s_err": report.s_err,
                "rpe_trans_rmse_m": report.rpe_trans_rmse_m, "rpe_rot_mean_deg": report.rpe_rot_mean_deg,
                "sim3_ate_m": report.aligned.map(|a| a.sim3_m), "fx_px": result.intrinsics.map(|c| c.fx),
                "within_3_sigma": consistency.within_3_sigma, "median_nees": consistency.median_nees,
            }))?
        );
        if let Some(plot) = &args.plot {
            write_plot(plot, &gt, &est, &report, args.stride)?;
        }
    }
    Ok(())
}

fn write_odometry_bag(path: &std::path::Path, outputs: &[openvo::core::pipeline::PoseOutput]) -> Result<()> {
    use openvo::convert::outputs::{odometry_msg, pose_stamped_msg, OutputFrames};
    let frames = OutputFrames { odom: "odom".into(), base: "base_link".into() };
    let mut bag = openvo::bag::BagWriter::create(&path.to_string_lossy())?;
    for out in outputs {
        bag.write("/openvo/odom", out.stamp_ns.max(0) as u64, &odometry_msg(out, &frames))?;
    }
    if let Some(last) = outputs.last() {
        let path_msg = openvo::msgs::nav_msgs::Path {
            header: openvo::msgs::Header {
                stamp: openvo::msgs::Time::from_nanos(last.stamp_ns),
                frame_id: frames.odom.clone(),
            },
            poses: outputs.iter().map(|o| pose_stamped_msg(o, &frames)).collect(),
        };
        bag.write("/openvo/path", last.stamp_ns.max(0) as u64, &path_msg)?;
    }
    bag.finish()?;
    eprintln!("odometry written to {}", path.display());
    Ok(())
}

fn run_synth(args: SynthArgs) -> Result<()> {
    let seq = openvo::synth::Sequence::new(args.common.config(args.seed, args.frames)?)?;
    let start = std::time::Instant::now();
    if let Some(bag) = &args.mcap {
        seq.write_mcap(bag, true)?;
        eprintln!("bag written to {}", bag.display());
    }
    if args.mcap.is_some() && args.out.is_none() {
        return Ok(());
    }
    let Some(out) = &args.out else { bail!("give --out DIR (KITTI folder) and/or --mcap FILE") };
    seq.write_kitti(out, args.flow, true)?;
    eprintln!(
        "{} frames ({:.0} m) written to {} in {:.1} s",
        seq.len(),
        path_length(&seq.relative_poses()),
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn path_length(poses: &[openvo::core::geometry::Pose3]) -> f64 {
    poses.windows(2).map(|w| (w[1].translation.vector - w[0].translation.vector).norm()).sum()
}

/// The demo's drive: the first seed whose route turns by more than 45° within its first 15 s
/// (the frames the focal length is estimated from), so that the self-calibration has turns to
/// measure and the plot shows more than a line.
const DEMO_SEED: u64 = 4;

fn run_demo(args: DemoArgs) -> Result<()> {
    let temp;
    let out = match &args.out {
        Some(p) => p.clone(),
        None => {
            temp = std::env::temp_dir().join(format!("openvo-demo-{}", std::process::id()));
            temp.clone()
        }
    };
    let seq = openvo::synth::Sequence::new(args.common.config(args.seed, args.frames)?)?;
    eprintln!(
        "rendering {} frames of seed {} to {} (the camera's true focal length, not given to the run: fx {:.1} px, {:.0} deg FoV) ...",
        seq.len(),
        args.seed,
        out.display(),
        seq.camera.fx,
        args.common.hfov
    );
    seq.write_kitti(&out, false, true)?;
    let run = RunArgs {
        input: out.clone(),
        image_topic: None,
        mcap: None,
        fps: None,
        stride: 1,
        camera_height: Some(args.common.camera_height_m()),
        camera_height_sigma: openvo::runner::DEFAULT_CAMERA_HEIGHT_SIGMA_M,
        platform: args.common.platform,
        use_depth: false,
        estimator: args.estimator,
        weights: args.weights,
        camera_pitch_deg: Some(args.common.camera_pitch_deg),
        camera_yaw_deg: Some(args.common.camera_yaw_deg),
        base_frame: "base_link".into(),
        hfov: None,
        fx: None,
        calib: None,
        self_calibration_frames: openvo::priors::intrinsics::DEFAULT_CALIBRATION_FRAMES,
        keyframe_interval: None,
        depth_model: None,
        tum: Some(out.join("estimate_tum.txt")),
        kitti: Some(out.join("estimate_kitti.txt")),
        gt: Some(out.join("poses.txt")),
        plot: Some(out.join("trajectory")),
    };
    eprintln!(
        "running the pipeline (no intrinsics given: estimated from the first frames; camera height {} m) ...",
        args.common.camera_height_m()
    );
    run_offline(run)
}

fn domain_id() -> Result<u16> {
    Ok(openvo::node::domain_id_from_env()?)
}

fn run_bag_command(action: BagCommand) -> Result<()> {
    openvo::node::init_logging(None);
    match action {
        BagCommand::Info { bag } => {
            let r = openvo::bag::BagReader::open(&bag)?;
            for (topic, ty) in r.topics() {
                let n = r.messages.iter().filter(|m| m.topic == topic).count();
                println!("{topic:<40} {ty:<40} {n}");
            }
            if let Some(d) = r.damage {
                println!("damaged: {d}");
            }
            Ok(())
        }
        BagCommand::Play { bag, rate, looped, clock, topics, settle } => {
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc_flag(flag)?;
            let options = openvo::bag::dds::PlayOptions {
                rate,
                looped,
                clock,
                topics,
                settle: std::time::Duration::from_secs_f64(settle.max(0.0)),
                domain_id: domain_id()?,
            };
            let n = openvo::bag::dds::play(&bag, &options, &|| stop.load(std::sync::atomic::Ordering::Relaxed))?;
            eprintln!("{n} messages played");
            Ok(())
        }
        BagCommand::Record { output, topics, duration, max_messages } => {
            let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
            runtime.block_on(async {
                let specs = openvo::bag::dds::resolve_types(&topics, domain_id()?).await?;
                let stop = async move {
                    match duration {
                        Some(d) => {
                            tokio::select! {
                                _ = tokio::time::sleep(std::time::Duration::from_secs_f64(d)) => {}
                                _ = openvo::node::shutdown_signal() => {}
                            }
                        }
                        None => openvo::node::shutdown_signal().await,
                    }
                };
                let n = openvo::bag::dds::record(&output, &specs, domain_id()?, max_messages, stop).await?;
                eprintln!("{n} messages recorded to {}", output.display());
                Ok(())
            })
        }
    }
}

/// Sets `flag` on SIGINT/SIGTERM (for the blocking player).
fn ctrlc_flag(flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    std::thread::spawn(move || {
        runtime.block_on(openvo::node::shutdown_signal());
        flag.store(true, std::sync::atomic::Ordering::Relaxed);
    });
    Ok(())
}
