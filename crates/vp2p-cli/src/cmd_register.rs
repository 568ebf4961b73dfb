//! `vp2p register --image I --cloud C --calib K [--camera 2|3] [--model M] [--json OUT]
//! [--overlay OUT.png] [--preset default|published] [--refine] [--threads T]`: registers one
//! image to one scan with the model's inference settings (or a named preset's, each flag
//! changing one field) and prints the pose (and RTE/RRE when the calibration holds the ground
//! truth).

use std::path::PathBuf;
use vp2p_core::names::Shown;

use anyhow::{Context, Result};
use vp2p_core::io::calib::CalibKind;
use vp2p_core::io::dataset::load_frame_files;
use vp2p_core::io::Calibration;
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
    /// Axes of the LiDAR frame (default: the calibration's convention: KITTI's forward-left-up,
    /// nuScenes' right-forward-up; forward-left-up, with a warning, where it has none).
    #[arg(long, value_enum)]
    pub lidar_axes: Option<Axes>,
    /// The inference settings: the model's, a named preset's, flags changing one field each.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// The plane to level the ground onto instead of the model's training plane, `NX,NY,NZ,D`
    /// (camera axes: the unit normal pointing down, +y, and the camera's height D in metres): where
    /// the training camera of a rig like yours saw the ground (`vp2p model info` shows the
    /// model's; `vp2p demo` uses the synthetic rig's).
    #[arg(long)]
    pub ground_plane: Option<String>,
}

/// `--ground-plane NX,NY,NZ,D`: the rule of a model's plane
/// ([`vp2p_core::ground::GroundPlane::parse_target`]), the normal normalised here.
fn parse_ground_plane(text: &str) -> Result<vp2p_core::ground::GroundPlane> {
    vp2p_core::ground::GroundPlane::parse_target(text, false)
        .map_err(|e| anyhow::anyhow!("--ground-plane {}: {e}", vp2p_core::names::shown_text(text)))
}

impl Axes {
    /// The name, as `--lidar-axes` takes it and the JSON records it.
    pub fn name(self) -> &'static str {
        match self {
            Axes::ForwardLeftUp => "forward-left-up",
            Axes::RightForwardUp => "right-forward-up",
            Axes::Camera => "camera",
        }
    }

    /// The LiDAR axes a calibration of `kind` is written for; `None` where the format does not
    /// say (a plain intrinsics file).
    pub fn of_calibration(kind: CalibKind) -> Option<Axes> {
        match kind {
            CalibKind::KittiOdometry | CalibKind::KittiRaw | CalibKind::KittiObject => {
                Some(Axes::ForwardLeftUp)
            }
            CalibKind::NuScenes => Some(Axes::RightForwardUp),
            CalibKind::Plain => None,
        }
    }
}

impl PipelineArgs {
    /// The LiDAR axes to use with the calibration `calib` (of kind `kind`): `--lidar-axes`,
    /// else the calibration's convention, else forward-left-up with the warning that they were
    /// assumed (for the caller to print).
    pub fn axes_for(&self, kind: CalibKind, calib: &std::path::Path) -> (Axes, Option<String>) {
        if let Some(a) = self.lidar_axes {
            return (a, None);
        }
        match Axes::of_calibration(kind) {
            Some(a) => (a, None),
            None => (
                Axes::ForwardLeftUp,
                Some(format!(
                    "warning: {}: the calibration does not say how the LiDAR's axes point; assumed x forward, y left, z up (KITTI's; --lidar-axes for others)",
                    calib.shown()
                )),
            ),
        }
    }

    /// The registrar these options describe, for a LiDAR of `axes`.
    pub fn registrar(&self, axes: Axes) -> Result<Registrar> {
        let ground_target = self.ground_plane.as_deref().map(parse_ground_plane).transpose()?;
        let threads = thread_count(self.threads)?;
        init_threads(threads)?;
        let model = load_model(self.model.as_deref(), threads)?;
        let inference = Some(self.settings.settings(&model.contract().inference, None)?);
        let opts = RegisterOptions {
            lidar_axes: axes.into(),
            seed: self.seed,
            inference,
            ground_target,
            pnp: None,
        };
        Ok(Registrar::new(model, opts))
    }

    /// The model's name for reports.
    pub fn model_name(&self) -> String {
        self.model.as_ref().map_or_else(
            || vp2p_core::network::EMBEDDED_MODEL_NAME.to_string(),
            |p| p.shown().to_string(),
        )
    }
}

/// Whether `--json` names standard output (`-`).
fn json_to_stdout(args: &RegisterArgs) -> bool {
    args.json.as_deref().is_some_and(|p| p.as_os_str() == "-")
}

/// Refuses, before any work: `--json` or `--overlay` naming an input (the image, the cloud, a
/// calibration file, the model) or each other, an `--overlay` whose name asks for no picture
/// format it can be written in, an output name that is no file name.
fn check_outputs(args: &RegisterArgs) -> Result<()> {
    check_outputs_against_inputs(args)?;
    for (flag, p) in [("--json", &args.json), ("--overlay", &args.overlay)] {
        if let Some(p) = p.as_deref().filter(|p| p.as_os_str() != "-" || flag != "--json") {
            crate::output::check_file_name(flag, p)?;
        }
    }
    match &args.overlay {
        Some(p) => crate::output::check_image_name("--overlay", p),
        None => Ok(()),
    }
}

/// Refuses `--json` or `--overlay` naming an input or each other.
fn check_outputs_against_inputs(args: &RegisterArgs) -> Result<()> {
    let calib_files =
        args.calib.as_deref().map(vp2p_core::io::calib::calibration_files).unwrap_or_default();
    let mut inputs: Vec<(&str, &std::path::Path)> =
        [("the image", &args.image), ("the cloud", &args.cloud), ("the recording", &args.bag.bag)]
            .into_iter()
            .filter_map(|(w, p)| p.as_deref().map(|p| (w, p)))
            .collect();
    inputs.extend(calib_files.iter().map(|p| ("the calibration", p.as_path())));
    if let Some(m) = &args.pipeline.model {
        inputs.push(("the model", m));
    }
    let outputs: Vec<(&str, &std::path::Path)> = [
        ("--json", if json_to_stdout(args) { &None } else { &args.json }),
        ("--overlay", &args.overlay),
    ]
    .into_iter()
    .filter_map(|(f, p)| p.as_deref().map(|p| (f, p)))
    .collect();
    crate::output::check_outputs(&outputs, &inputs)
}

#[derive(clap::Args, Clone)]
pub struct RegisterArgs {
    /// The camera image (PNG or JPEG).
    #[arg(long, required_unless_present = "bag", conflicts_with = "bag")]
    pub image: Option<PathBuf>,
    /// The LiDAR scan (.bin, .pcd.bin, .pcd, .ply), in the LiDAR frame.
    #[arg(long, required_unless_present = "bag", conflicts_with = "bag")]
    pub cloud: Option<PathBuf>,
    /// A calibration: KITTI odometry calib.txt, KITTI object calib, a KITTI raw date folder
    /// (or one of its `*_sync` drive folders), nuScenes calib.json or a plain intrinsics file (with `--bag`, optional: also a ROS or
    /// OpenCV YAML, or JSON intrinsics, with distortion).
    #[arg(long, required_unless_present = "bag")]
    pub calib: Option<PathBuf>,
    /// The recording's pair to register: the image topic's N-th message (from 0).
    #[arg(long, requires = "bag", conflicts_with = "time")]
    pub index: Option<usize>,
    /// The recording's pair to register: the image nearest this many seconds from its start.
    #[arg(long, requires = "bag")]
    pub time: Option<f64>,
    #[command(flatten)]
    pub bag: crate::cmd_bag::BagArgs,
    /// Camera of the calibration (KITTI: 2 or 3; default: the calibration's colour camera).
    #[arg(long)]
    pub camera: Option<String>,
    /// Write the result as JSON here (`-`: on standard output, in place of the text report).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the overlay picture (PNG) here.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Skip the network: align the scan's depth edges with the image's edges from this guess
    /// (any calibration `--calib` takes, or a pose JSON; `vp2p calibrate`'s fine stage, on one
    /// frame).
    #[arg(long, conflicts_with = "fine")]
    pub initial: Option<PathBuf>,
    /// After the network, run the same fine stage from its estimate.
    #[arg(long)]
    pub fine: bool,
    /// The fine stage's search box around its start, degrees and metres.
    #[arg(long, default_value_t = 10.0, value_parser = crate::option_ranges::prior_deg)]
    pub prior_deg: f64,
    #[arg(long, default_value_t = 0.5, value_parser = crate::option_ranges::prior_m)]
    pub prior_m: f64,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// The fine stage's part of `args`.
fn fine_request(args: &RegisterArgs) -> crate::fine_register::FineRequest<'_> {
    crate::fine_register::FineRequest {
        json: args.json.as_deref(),
        overlay: args.overlay.as_deref(),
        prior_deg: args.prior_deg,
        prior_m: args.prior_m,
        seed: args.pipeline.seed,
    }
}

pub fn run(args: &RegisterArgs) -> Result<()> {
    let calib = args.calib.as_deref().map(crate::calib_path::calibration_path);
    let args = &RegisterArgs { calib, ..args.clone() };
    check_outputs(args)?;
    for (what, p) in [("image", &args.image), ("cloud", &args.cloud), ("calibration", &args.calib)]
    {
        if let Some(p) = p.as_deref().filter(|p| !p.exists()) {
            anyhow::bail!("{}: no such {what} file", p.shown());
        }
    }
    let frame = match (&args.image, &args.cloud, &args.calib) {
        (Some(image), Some(cloud), Some(calib)) => {
            load_frame_files(image, cloud, calib, args.camera.as_deref())?
        }
        _ => bag_frame(args)?,
    };
    if let Some(initial) = &args.initial {
        let guess = crate::initial_pose::read_initial(initial, &frame.camera)?;
        return crate::fine_register::run(
            &fine_request(args),
            &frame,
            guess,
            crate::fine_register::FineStart::Given(initial.clone()),
        );
    }
    // The warning of assumed axes comes with the report, after a pose was found (an error is
    // one line). A recording's LiDAR frame follows ROS's convention (REP 103: x forward, y
    // left, z up) unless --lidar-axes says otherwise.
    let (axes, axes_warning) = match (&args.calib, &args.bag.bag) {
        (Some(c), None) => args.pipeline.axes_for(Calibration::read(c)?.kind, c),
        _ => (args.pipeline.lidar_axes.unwrap_or(Axes::ForwardLeftUp), None),
    };
    let registrar = args.pipeline.registrar(axes)?;
    let what =
        || format!("registering {} to {}", frame.image_path.shown(), frame.cloud_path.shown());
    let outcome = registrar.register_frame(&frame).with_context(what)?;
    let reg = report::registration_of(outcome, what)?;
    if args.fine {
        return crate::fine_register::run(
            &fine_request(args),
            &frame,
            reg.cam_from_lidar,
            crate::fine_register::FineStart::Network,
        );
    }
    let json = || {
        let mut v =
            report::to_json(&reg, &frame, &args.pipeline.model_name(), registrar.settings());
        v["lidar_axes"] = axes.name().into();
        v["lidar_axes_assumed"] = axes_warning.is_some().into();
        v
    };
    if json_to_stdout(args) {
        crate::output::print(&(serde_json::to_string_pretty(&json())? + "\n"))?;
    } else {
        crate::output::print(&report::to_text(&reg, &frame, registrar.settings()))?;
    }
    if let Some(w) = &axes_warning {
        eline!("{w}");
    }
    if let Some(w) = report::support_warning(&reg) {
        eline!("{w}");
    }
    if let Some(p) = args.json.as_deref().filter(|_| !json_to_stdout(args)) {
        report::write_json(p, &json())?;
    }
    if let Some(p) = &args.overlay {
        let panels = report::write_overlay(p, &reg.cam_from_lidar, report::ESTIMATE_TITLE, &frame)?;
        let line = format!("wrote the overlay {}: {panels}\n", p.shown());
        if json_to_stdout(args) {
            eline!("{}", line.trim_end());
        } else {
            crate::output::print(&line)?;
        }
    }
    Ok(())
}

/// `vp2p register --bag`: the chosen pair as a frame; what was paired said on stderr.
fn bag_frame(args: &RegisterArgs) -> Result<vp2p_core::io::Frame> {
    let (bag, pairs) = args.bag.open()?;
    let chosen = crate::cmd_bag::choose_one(&bag, &pairs, args.index, args.time)?;
    let frames = args.bag.load(&bag, pairs, &[chosen], args.calib.as_deref())?;
    for line in frames.text().lines() {
        eline!("{line}");
    }
    Ok(frames.loaded.into_iter().next().expect("one pair loaded").frame)
}
