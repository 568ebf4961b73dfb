//! `vp2p register --image I --cloud C --calib K [--camera 2|3] [--model M] [--json OUT]
//! [--overlay OUT.png] [--pipeline default|published] [--refine] [--threads T]`: registers one
//! image to one scan with the model's inference settings (or a named pipeline's, each flag
//! changing one field) and prints the pose (and RTE/RRE when the calibration holds the ground
//! truth).

use vp2p_core::names::Shown;
use std::path::PathBuf;

use anyhow::{Context, Result};
use vp2p_core::io::dataset::load_frame_files;
use vp2p_core::{LidarAxes, RegisterOptions, Registrar};

use crate::model_source::{init_threads, load_model, thread_count};
use crate::registration_report as report;
use crate::settings_args::SettingsArgs;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Axes {
    /// x forward, y left, z up (KITTI, most driving datasets).
    ForwardLeftUp,
    /// x right, y forward, z up (nuScenes).
    RightForwardUp,
    /// x right, y down, z forward (already camera axes).
    Camera,
}

impl From<Axes> for LidarAxes {
    fn from(a: Axes) -> Self {
        match a {
            Axes::ForwardLeftUp => LidarAxes::ForwardLeftUp,
            Axes::RightForwardUp => LidarAxes::RightForwardUp,
            Axes::Camera => LidarAxes::Camera,
        }
    }
}

/// Options shared by the commands that register.
#[derive(clap::Args, Clone, Debug)]
pub struct PipelineArgs {
    /// ONNX model (default: the model built into the binary).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Threads for ONNX Runtime and the geometry (default: all cores; at most 4 per core,
    /// 256 in all).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of the point draw and of RANSAC.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Axes of the LiDAR frame.
    #[arg(long, value_enum, default_value = "forward-left-up")]
    pub lidar_axes: Axes,
    /// The inference settings: the model's, a named pipeline's, flags changing one field each.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// The plane to level the ground onto instead of the model's training plane, `NX,NY,NZ,D`
    /// (camera axes: the unit normal pointing down, +y, and the camera's height D in metres): where
    /// the training camera of a rig like yours saw the ground (`vp2p model info` shows the
    /// model's; `vp2p demo` uses the synthetic rig's).
    #[arg(long)]
    pub ground_plane: Option<String>,
}

/// `--ground-plane NX,NY,NZ,D`: four finite numbers, a normal within 60 deg of +y (normalised
/// here) and a positive height.
fn parse_ground_plane(text: &str) -> Result<vp2p_core::ground::GroundPlane> {
    let v: Vec<f64> = text.split(',').map(|t| t.trim().parse::<f64>()).collect::<std::result::Result<_, _>>().map_err(|e| anyhow::anyhow!("--ground-plane {text}: {e}"))?;
    let [nx, ny, nz, d] = v[..] else { anyhow::bail!("--ground-plane {text}: expected four numbers NX,NY,NZ,D") };
    let len = (nx * nx + ny * ny + nz * nz).sqrt();
    anyhow::ensure!(
        v.iter().all(|x| x.is_finite()) && len > 0.0 && ny / len > 0.5 && d > 0.0,
        "--ground-plane {text}: the normal must point down (+y, within 60 deg) and the height D be positive"
    );
    Ok(vp2p_core::ground::GroundPlane { normal: [nx / len, ny / len, nz / len], offset_m: d })
}

impl PipelineArgs {
    /// The registrar these options describe.
    pub fn registrar(&self) -> Result<Registrar> {
        let ground_target = self.ground_plane.as_deref().map(parse_ground_plane).transpose()?;
        let threads = thread_count(self.threads)?;
        init_threads(threads)?;
        let model = load_model(self.model.as_deref(), threads)?;
        let inference = Some(self.settings.settings(&model.contract().inference, None)?);
        let opts = RegisterOptions { lidar_axes: self.lidar_axes.into(), seed: self.seed, inference, ground_target, pnp: None };
        Ok(Registrar::new(model, opts))
    }

    /// The model's name for reports.
    pub fn model_name(&self) -> String {
        self.model.as_ref().map_or_else(|| vp2p_core::network::EMBEDDED_MODEL_NAME.to_string(), |p| p.shown().to_string())
    }
}

/// Refuses `--json` or `--overlay` naming an input (the image, the cloud, a calibration file,
/// the model) or each other.
fn check_outputs(args: &RegisterArgs) -> Result<()> {
    let calib_files = vp2p_core::io::calib::calibration_files(&args.calib);
    let mut inputs: Vec<(&str, &std::path::Path)> = vec![("the image", &args.image), ("the cloud", &args.cloud)];
    inputs.extend(calib_files.iter().map(|p| ("the calibration", p.as_path())));
    if let Some(m) = &args.pipeline.model {
        inputs.push(("the model", m));
    }
    let outputs: Vec<(&str, &std::path::Path)> =
        [("--json", &args.json), ("--overlay", &args.overlay)].into_iter().filter_map(|(f, p)| p.as_deref().map(|p| (f, p))).collect();
    crate::output::check_outputs(&outputs, &inputs)
}

#[derive(clap::Args)]
pub struct RegisterArgs {
    /// The camera image (PNG or JPEG).
    #[arg(long)]
    pub image: PathBuf,
    /// The LiDAR scan (.bin, .pcd.bin, .pcd, .ply), in the LiDAR frame.
    #[arg(long)]
    pub cloud: PathBuf,
    /// A calibration: KITTI odometry calib.txt, KITTI object calib, a KITTI raw date folder,
    /// nuScenes calib.json or a plain intrinsics file.
    #[arg(long)]
    pub calib: PathBuf,
    /// Camera of the calibration (KITTI: 2 or 3; default: the calibration's colour camera).
    #[arg(long)]
    pub camera: Option<String>,
    /// Write the result as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the overlay picture (PNG) here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

pub fn run(args: &RegisterArgs) -> Result<()> {
    check_outputs(args)?;
    for (what, p) in [("image", &args.image), ("cloud", &args.cloud), ("calibration", &args.calib)] {
        if !p.exists() {
            anyhow::bail!("{}: no such {what} file", p.shown());
        }
    }
    let frame = load_frame_files(&args.image, &args.cloud, &args.calib, args.camera.as_deref())?;
    let registrar = args.pipeline.registrar()?;
    let what = || format!("registering {} to {}", args.image.shown(), args.cloud.shown());
    let outcome = registrar.register_frame(&frame).with_context(what)?;
    let reg = report::registration_of(outcome, what)?;
    crate::output::print(&report::to_text(&reg, &frame))?;
    if let Some(w) = report::support_warning(&reg) {
        eline!("{w}");
    }
    if let Some(p) = &args.json {
        report::write_json(p, &report::to_json(&reg, &frame, &args.pipeline.model_name(), registrar.settings()))?;
    }
    if let Some(p) = &args.overlay {
        report::write_overlay(p, &reg, &frame)?;
    }
    Ok(())
}
