//! `vp2p calibrate --root DRIVE [--sequence S] [--camera C] [--frames A..B] [--every N]
//! [--initial CALIB] --out DIR`: one `cam_from_lidar` for a whole drive (vp2p_core::calibrate:
//! the network's matches pooled, or the given guess, then the training-free fine stage), with
//! its uncertainty, the layout's calibration file, overlays and score plots.
//! The drive may also be a recording (`--bag`) or a list of image and scan files with one
//! calibration (`--pairs LIST.csv --calib FILE`, module `pair_list`).
//! `--bench`: the calibration benchmark (seeded starting guesses around the layout's own
//! calibration; `calibrate_bench`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};
use vp2p_core::benchmark::FrameRange;
use vp2p_core::calibrate::accumulate::{accumulate, AccumulateOptions, AccumulationReport};
use vp2p_core::calibrate::lidar_edges::RangeImageOptions;
use vp2p_core::calibrate::score::FrameData;
use vp2p_core::calibrate::{self, calib_file, uncertainty, FineOptions, FineResult};
use vp2p_core::geometry::rigid_to_rows;
use vp2p_core::io::{Calibration, Dataset, Frame};
use vp2p_core::metrics::pose_error;
use vp2p_core::names::{path_json, Shown};
use vp2p_core::Rigid3;

use crate::cmd_register::PipelineArgs;

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("calib_drive").args(["bag", "pairs"])))]
pub struct CalibrateArgs {
    /// The drive: any dataset folder `vp2p inspect` knows (KITTI odometry, raw date folder or
    /// drive folder, ...).
    #[arg(long, required_unless_present_any = ["bag", "pairs"], conflicts_with_all = ["bag", "pairs"])]
    pub root: Option<PathBuf>,
    /// A drive of no dataset layout instead: a CSV list of frames, a header naming the columns
    /// `image` and `cloud` (and optionally `name`), one row per frame, paths relative to the
    /// list's folder or absolute; the camera's calibration from `--calib`. `--frames` and
    /// `--every` choose among its rows (counted from 0).
    #[arg(long, requires = "calib", conflicts_with = "bag")]
    pub pairs: Option<PathBuf>,
    /// A recording instead (`--bag`): its pairs whose image lies at or after this many seconds
    /// from its start.
    #[arg(long, requires = "bag")]
    pub start: Option<f64>,
    /// ... and at or before this many seconds from its start.
    #[arg(long, requires = "bag")]
    pub end: Option<f64>,
    /// With `--pairs`, the camera's calibration: any `vp2p register --calib` takes (KITTI
    /// calib.txt, a raw date folder, nuScenes calib.json, a plain intrinsics file); its
    /// extrinsic for the camera, when it holds one, is reported as the layout's calibration.
    /// With `--bag`, the recording's camera from a calibration file instead of its CameraInfo
    /// topic.
    #[arg(long, requires = "calib_drive")]
    pub calib: Option<PathBuf>,
    #[command(flatten)]
    pub bag: crate::cmd_bag::BagArgs,
    /// The sequence (odometry `04`) or drive (raw `0009`) when the folder holds several.
    #[arg(long, conflicts_with = "pairs")]
    pub sequence: Option<String>,
    /// Camera (KITTI: 2 or 3; default: the layout's colour camera, or the `--calib` file's).
    #[arg(long)]
    pub camera: Option<String>,
    /// Frames by index within the sequence: `a..b`, `a..`, `..b` or `a`.
    #[arg(long)]
    pub frames: Option<String>,
    /// Every N-th frame of the range.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub every: u64,
    /// The starting guess: any calibration `--calib` takes (its extrinsic for the camera), or a
    /// JSON file with `cam_from_lidar` (4x4 rows) or `rotation` (3x3 rows) and `translation`.
    /// Without it, the network's matches of every frame give the guess.
    #[arg(long)]
    pub initial: Option<PathBuf>,
    /// The prior: how far from the guess the search may go, degrees and metres.
    #[arg(long, default_value_t = 10.0, value_parser = crate::option_ranges::prior_deg)]
    pub prior_deg: f64,
    #[arg(long, default_value_t = 0.5, value_parser = crate::option_ranges::prior_m)]
    pub prior_m: f64,
    /// Scan accumulation: each frame's scan joined by this many neighbouring scans on each side
    /// (among the loaded frames), moved by the LiDAR's own scan-to-scan ICP (no calibration
    /// used); 0: each frame's own scan. On KITTI raw drive 0009, 2 helps a frame alone and
    /// neither helps nor harms all frames pooled, at more cost: the default stays 0
    /// (`docs/benchmarks.md`).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=10))]
    pub accumulate: u64,
    /// Bootstrap rounds for the uncertainty (0: curvature only).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(0..=200))]
    pub bootstrap: u64,
    /// Output folder (created; an existing one must be empty unless --force).
    #[arg(long)]
    pub out: PathBuf,
    /// Write into an existing, non-empty output folder, replacing the files it writes.
    #[arg(long)]
    pub force: bool,
    /// No overlays or score plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Run the calibration benchmark instead (see `calibrate_bench`).
    #[command(flatten)]
    pub bench: BenchOptions,
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// The calibration benchmark's options (`vp2p calibrate --bench`; run by `calibrate_bench`).
#[derive(clap::Args, Clone, Debug)]
pub struct BenchOptions {
    /// Run the calibration benchmark (module `calibrate_bench`).
    #[arg(long)]
    pub bench: bool,
    /// Levels `THETA_DEG:D_M`, comma-separated.
    #[arg(long, default_value = "2:0.1,5:0.25,10:0.5,20:1.5")]
    pub levels: String,
    /// Seeds per level.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub seeds: u64,
    /// The first seed (the seeds are FIRST..FIRST+SEEDS).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1_000_000_000))]
    pub first_seed: u64,
    /// Frame counts, comma-separated whole numbers, `all`, or `each` (every frame alone, with
    /// its index as the seed: `vp2p register --initial` on each frame).
    #[arg(long, default_value = "all")]
    pub frame_counts: String,
    /// Cameras, comma-separated (default: --camera, or the layout's colour camera).
    #[arg(long)]
    pub cameras: Option<String>,
    /// Add a row per camera started from the network's pooled matches.
    #[arg(long)]
    pub network: bool,
    /// Run shard K of N (1 <= K <= N): the protocol's runs at positions K-1, K-1+N, ...
    #[arg(long, requires = "bench")]
    pub shard: Option<vp2p_core::benchmark::Shard>,
    /// Go on with the run in --out (same settings), skipping the runs it recorded.
    #[arg(long, requires = "bench", conflicts_with = "force")]
    pub resume: bool,
}

/// The drive's frames for `camera`, loaded, checked to share one image size and one
/// ground-truth extrinsic when they have one.
pub struct Drive {
    /// The dataset folder, the recording or the pair list.
    pub root: PathBuf,
    /// The layout's name (`recording` for a bag, `pair list` for `--pairs`).
    pub layout: String,
    /// A recording's pairing and camera (for the report), and the `/tf_static` extrinsic.
    pub recording: Option<(Value, std::result::Result<Rigid3, String>)>,
    pub sequence: String,
    pub camera: String,
    pub frames: Vec<Frame>,
    pub calib: Calibration,
}

/// The frame refs of the chosen sequence, range and stride.
fn chosen_frames(
    dataset: &Dataset,
    sequence: Option<&str>,
    frames: Option<&str>,
    every: usize,
) -> Result<(String, Vec<vp2p_core::io::FrameRef>)> {
    let seqs = dataset.sequences();
    let seq = match sequence {
        Some(s) => seqs
            .iter()
            .find(|(name, _)| name == s || name.contains(&format!("drive_{s}")))
            .map(|(n, _)| n.clone())
            .with_context(|| {
                format!(
                    "{}: no sequence '{s}' (sequences: {})",
                    dataset.root.shown(),
                    seqs.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(", ")
                )
            })?,
        None if seqs.len() == 1 => seqs[0].0.clone(),
        None => bail!(
            "{}: {} sequences ({}); choose one with --sequence",
            dataset.root.shown(),
            seqs.len(),
            seqs.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>().join(", ")
        ),
    };
    let range: Option<FrameRange> = frames.map(|f| f.parse()).transpose()?;
    let refs: Vec<_> = dataset
        .frames()
        .iter()
        .filter(|f| f.sequence == seq && range.as_ref().is_none_or(|r| r.contains(f.index)))
        .enumerate()
        .filter(|(k, _)| k % every == 0)
        .map(|(_, f)| f.clone())
        .collect();
    if refs.is_empty() {
        bail!("{}: sequence {seq} has no frames in the chosen range", dataset.root.shown());
    }
    Ok((seq, refs))
}

impl Drive {
    pub fn load(
        root: &Path,
        sequence: Option<&str>,
        camera: Option<&str>,
        frames: Option<&str>,
        every: usize,
    ) -> Result<Self> {
        let dataset = Dataset::open(root)?;
        let camera = camera.unwrap_or(dataset.kind.default_camera()).to_string();
        let (sequence, refs) = chosen_frames(&dataset, sequence, frames, every)?;
        let bar = progress(refs.len(), "loading");
        let loaded: Vec<Result<Frame>> = refs
            .par_iter()
            .map(|r| {
                let f = dataset.load(r, &camera).map_err(anyhow::Error::from);
                bar.inc(1);
                f
            })
            .collect();
        bar.finish_and_clear();
        let frames: Vec<Frame> = loaded.into_iter().collect::<Result<_>>()?;
        one_camera(&frames)?;
        let calib = Calibration::read(&refs[0].calib_path)?;
        let (root, layout) = (dataset.root.clone(), dataset.kind.name().to_string());
        Ok(Self { root, layout, recording: None, sequence, camera, frames, calib })
    }

    /// `--pairs LIST --calib FILE`: the list's rows chosen by `frames` (row indices from 0)
    /// and `every`, each loaded as `vp2p register` loads its image, scan and calibration; the
    /// camera `camera` of the calibration (default: its colour camera). The drive's sequence is
    /// the list's file stem.
    pub fn from_pairs(
        list: &Path,
        calib: &Path,
        camera: Option<&str>,
        frames: Option<&str>,
        every: usize,
    ) -> Result<Self> {
        let pairs = crate::pair_list::PairList::read(list)?;
        let calib_path = crate::calib_path::calibration_path(calib);
        let calibration = Calibration::read(&calib_path)?;
        let camera = camera.unwrap_or(calibration.default_camera()).to_string();
        calibration.camera(&camera)?;
        let range: Option<FrameRange> = frames.map(|f| f.parse()).transpose()?;
        let chosen: Vec<&crate::pair_list::PairRow> = pairs
            .rows
            .iter()
            .enumerate()
            .filter(|(i, _)| range.as_ref().is_none_or(|r| r.contains(*i)))
            .enumerate()
            .filter(|(k, _)| k % every == 0)
            .map(|(_, (_, r))| r)
            .collect();
        if chosen.is_empty() {
            bail!(
                "{}: no frames in the chosen range (the list has {} rows, which --frames counts from 0)",
                list.shown(),
                pairs.rows.len()
            );
        }
        let at = |r: &crate::pair_list::PairRow| {
            format!("{}: row {} (line {})", list.shown(), r.row, r.line)
        };
        for r in &chosen {
            for (what, p) in [("image", &r.image), ("cloud", &r.cloud)] {
                if !p.exists() {
                    bail!("{}: {}: no such {what} file", at(r), p.shown());
                }
            }
        }
        let sequence = list.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into());
        let bar = progress(chosen.len(), "loading");
        let loaded: Vec<Result<Frame>> = chosen
            .par_iter()
            .map(|r| {
                let f = vp2p_core::io::dataset::load_frame_files(
                    &r.image,
                    &r.cloud,
                    &calib_path,
                    Some(&camera),
                )
                .map(|f| Frame { name: r.name.clone(), sequence: sequence.clone(), ..f })
                .with_context(|| at(r));
                bar.inc(1);
                f
            })
            .collect();
        bar.finish_and_clear();
        let frames: Vec<Frame> = loaded.into_iter().collect::<Result<_>>()?;
        one_camera(&frames)?;
        Ok(Self {
            root: list.to_path_buf(),
            layout: "pair list".into(),
            recording: None,
            sequence,
            camera,
            frames,
            calib: calibration,
        })
    }

    /// The layout's own extrinsic (the ground truth of the benchmark), when the frames share one.
    pub fn layout_extrinsic(&self) -> Option<Rigid3> {
        let first = self.frames[0].cam_from_lidar?;
        self.frames
            .iter()
            .all(|f| f.cam_from_lidar.is_some_and(|t| pose_error(&t, &first).rte_m < 1e-9))
            .then_some(first)
    }

    /// Each frame prepared for the fine stage.
    pub fn prepare(&self) -> Vec<FrameData> {
        let bar = progress(self.frames.len(), "edges");
        let out = self
            .frames
            .par_iter()
            .map(|f| {
                let d = FrameData::new(
                    &f.name,
                    &f.image,
                    &f.intrinsics,
                    &f.cloud,
                    &RangeImageOptions::default(),
                );
                bar.inc(1);
                d
            })
            .collect();
        bar.finish_and_clear();
        out
    }
}

/// Refuses frames whose images differ in size or intrinsics: one drive, one camera.
fn one_camera(frames: &[Frame]) -> Result<()> {
    let first = &frames[0];
    for f in &frames[1..] {
        if f.intrinsics != first.intrinsics {
            bail!(
                "{}: its image is {}x{} with other intrinsics than {}'s ({}x{}): one drive, one camera",
                f.image_path.shown(),
                f.image.width(),
                f.image.height(),
                first.image_path.shown(),
                first.image.width(),
                first.image.height()
            );
        }
    }
    Ok(())
}

/// The prepared frames with `neighbours` scans on each side merged into each
/// (`vp2p_core::calibrate::accumulate`), the report, and the seconds it took.
pub fn accumulated(
    data: Vec<FrameData>,
    neighbours: usize,
) -> (Vec<FrameData>, AccumulationReport, f64) {
    let t = Instant::now();
    if neighbours == 0 {
        let (out, report) = accumulate(data, &AccumulateOptions::new(0));
        return (out, report, t.elapsed().as_secs_f64());
    }
    let spinner = ProgressBar::new_spinner();
    spinner.set_message(format!("accumulating {neighbours} scans each side (ICP)"));
    spinner.enable_steady_tick(std::time::Duration::from_millis(200));
    let (out, report) = accumulate(data, &AccumulateOptions::new(neighbours));
    spinner.finish_and_clear();
    (out, report, t.elapsed().as_secs_f64())
}

pub fn progress(n: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(n as u64);
    let template = format!(
        "{{spinner}} {what} {{bar:30}} {{pos}}/{{len}} [{{elapsed_precise}} < {{eta_precise}}]"
    );
    bar.set_style(ProgressStyle::with_template(&template).expect("a valid progress template"));
    bar
}

/// Creates the output folder: new, or empty, or with --force.
pub fn create_out(out: &Path, force: bool) -> Result<()> {
    if let Ok(meta) = std::fs::symlink_metadata(out) {
        if meta.file_type().is_symlink() || !meta.is_dir() {
            bail!("{}: exists and is not a folder", out.shown());
        }
        let non_empty = std::fs::read_dir(out)
            .with_context(|| format!("{}: cannot read", out.shown()))?
            .next()
            .is_some();
        if non_empty && !force {
            bail!("{}: the output folder is not empty (another run's results?); choose another or pass --force", out.shown());
        }
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("{}: cannot create the folder", out.shown()))
}

/// Refuses an output folder that is, or holds, one of `inputs`.
fn check_out_holds_none<'a>(out: &Path, inputs: impl IntoIterator<Item = &'a Path>) -> Result<()> {
    let out_resolved = vp2p_core::io::file::resolved(out);
    for p in inputs {
        if vp2p_core::io::file::same_file(out, p)
            || vp2p_core::io::file::resolved(p).starts_with(&out_resolved)
        {
            bail!(
                "{}: the output folder holds an input ({}); choose another",
                out.shown(),
                p.shown()
            );
        }
    }
    Ok(())
}

/// The drive `args` name (`--root`, `--pairs` or `--bag`), for `camera` (default: the
/// layout's or the calibration's colour camera).
pub fn load_drive(args: &CalibrateArgs, camera: Option<&str>) -> Result<Drive> {
    match (&args.root, &args.pairs) {
        (Some(root), _) => Drive::load(
            root,
            args.sequence.as_deref(),
            camera,
            args.frames.as_deref(),
            args.every as usize,
        ),
        (None, Some(list)) => Drive::from_pairs(
            list,
            args.calib.as_deref().context("--pairs needs --calib")?,
            camera,
            args.frames.as_deref(),
            args.every as usize,
        ),
        (None, None) => bag_drive(args),
    }
}

/// Where the starting guess came from.
pub enum Start {
    Given(PathBuf),
    /// The recording's `/tf_static` transform from the scans' frame to the images'.
    TfStatic,
    Network(calibrate::coarse::CoarseReport),
}

/// The network's pooled estimate over the drive's frames.
pub fn network_guess(
    pipeline: &PipelineArgs,
    drive: &Drive,
) -> Result<(Rigid3, calibrate::coarse::CoarseReport)> {
    let frames = &drive.frames;
    let (axes, axes_warning) = pipeline.axes_for(drive.calib.kind, &drive.calib.source);
    if let Some(w) = axes_warning {
        eline!("{w}");
    }
    let registrar = pipeline.registrar(axes)?;
    let bar = progress(frames.len(), "network");
    let pooled = calibrate::coarse::pool_frames(&registrar, frames, |_| bar.inc(1))?;
    bar.finish_and_clear();
    let threshold = registrar.settings().pnp.ransac_options(pipeline.seed).max_reproj_error_px;
    match calibrate::coarse::pooled_pose(&pooled, threshold, pipeline.seed)? {
        Some(found) => Ok(found),
        None => bail!(
            "the network found no pose common to the {} frames ({} gave a pose, {} correspondences pooled); give a starting guess with --initial",
            frames.len(),
            pooled.frames_used.len(),
            pooled.correspondences.len()
        ),
    }
}

fn axes_json(x: &[f64; 6]) -> Value {
    json!({ "rot_x_deg": x[0], "rot_y_deg": x[1], "rot_z_deg": x[2], "t_x_m": x[3], "t_y_m": x[4], "t_z_m": x[5] })
}

/// `vp2p calibrate` without `--bench` (main runs `calibrate_bench` with it).
pub fn run(args: &CalibrateArgs) -> Result<()> {
    let inputs: Vec<PathBuf> = [
        args.root.clone(),
        args.bag.bag.clone(),
        args.pairs.clone(),
        args.calib.clone(),
        args.initial.clone(),
    ]
    .into_iter()
    .flatten()
    .collect();
    check_out_holds_none(&args.out, inputs.iter().map(PathBuf::as_path))?;
    let start = Instant::now();
    let drive = load_drive(args, args.camera.as_deref())?;
    if drive.layout == "pair list" {
        let files =
            drive.frames.iter().flat_map(|f| [f.image_path.as_path(), f.cloud_path.as_path()]);
        check_out_holds_none(&args.out, files)?;
    }
    let load_s = start.elapsed().as_secs_f64();
    let tf_start = drive.recording.as_ref().and_then(|(_, tf)| tf.as_ref().ok().copied());
    let (starts, source) = match (&args.initial, tf_start) {
        (Some(p), _) => {
            (vec![crate::initial_pose::read_initial(p, &drive.camera)?], Start::Given(p.clone()))
        }
        (None, Some(tf)) => (vec![tf], Start::TfStatic),
        (None, None) => {
            let (pose, report) = network_guess(&args.pipeline, &drive)?;
            (calibrate::network_starts(&pose).to_vec(), Start::Network(report))
        }
    };
    let coarse_s = start.elapsed().as_secs_f64() - load_s;
    create_out(&args.out, args.force)?;
    let t = Instant::now();
    let data = drive.prepare();
    let prepare_s = t.elapsed().as_secs_f64();
    let (data, accumulation, accumulate_s) = accumulated(data, args.accumulate as usize);
    let t = Instant::now();
    let opts = FineOptions {
        seed: args.pipeline.seed,
        ..FineOptions::for_prior(args.prior_deg, args.prior_m)
    };
    let result = calibrate::refine_from(&data, &starts, &opts)
        .with_context(|| format!("calibrating {}", drive.root.shown()))?;
    let fine_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let samples = calibrate::select_samples(&data, &result.initial, &opts.samples, opts.seed);
    let finest = calibrate::blurred_fields(&data, opts.levels.last().map_or(2.0, |l| l.sigma_px));
    let intr: Vec<_> = data.iter().map(|d| d.intrinsics).collect();
    let curv = uncertainty::curvature(&samples, &finest, &intr, &result.cam_from_lidar);
    let (std, _) = if args.bootstrap > 0 {
        uncertainty::bootstrap(
            &data,
            &samples,
            &finest,
            &result.cam_from_lidar,
            0.3,
            0.03,
            args.bootstrap as usize,
            opts.seed,
        )
    } else {
        ([f64::NAN; 6], Vec::new())
    };
    let uncertainty_s = t.elapsed().as_secs_f64();
    write_outputs(
        args,
        &drive,
        &data,
        &result,
        &source,
        &curv,
        &std,
        &accumulation,
        [
            load_s,
            coarse_s,
            prepare_s,
            accumulate_s,
            fine_s,
            uncertainty_s,
            start.elapsed().as_secs_f64(),
        ],
    )?;
    crate::output::print(&summary_text(
        &drive,
        &result,
        &source,
        &curv,
        &std,
        &accumulation,
        start.elapsed().as_secs_f64(),
    ))?;
    Ok(())
}

fn summary_text(
    drive: &Drive,
    result: &FineResult,
    source: &Start,
    curv: &[uncertainty::AxisCurvature],
    std: &[f64; 6],
    accumulation: &AccumulationReport,
    secs: f64,
) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "calibrated camera {} of {} from {} frames in {secs:.1} s",
        drive.camera,
        drive.sequence,
        drive.frames.len()
    );
    let _ = match source {
        Start::Given(p) => writeln!(s, "start: {}", p.shown()),
        Start::TfStatic => writeln!(s, "start: the recording's /tf_static"),
        Start::Network(r) => writeln!(
            s,
            "start: the network's matches pooled ({} frames with a pose, {} without; {} of {} matches agree), searched from {} (the two starts' results scored {})",
            r.frames_used,
            r.frames_without_pose,
            r.inliers,
            r.correspondences,
            if result.start_index == 0 { "its estimate" } else { "its rotation with the LiDAR at the camera" },
            result.start_scores.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(" / ")
        ),
    };
    let _ = writeln!(s, "{}", accumulation.text());
    let _ = writeln!(
        s,
        "score (edge correlation): {:.4} at the start, {:.4} at the result",
        result.initial_score, result.score
    );
    let _ = writeln!(s, "cam_from_lidar:");
    for r in rigid_to_rows(&result.cam_from_lidar) {
        let _ = writeln!(
            s,
            "  [{}]",
            r.iter().map(|x| format!("{x:10.6}")).collect::<Vec<_>>().join(" ")
        );
    }
    let _ = writeln!(s, "standard deviation (bootstrap over frames): rotation {:.3} {:.3} {:.3} deg, translation {:.3} {:.3} {:.3} m", std[0], std[1], std[2], std[3], std[4], std[5]);
    let flat: Vec<&str> = curv.iter().filter(|c| c.flat).map(|c| c.axis).collect();
    if !flat.is_empty() {
        let _ = writeln!(s, "warning: the score is flat along {}: the result there is the guess's, not a measurement", flat.join(", "));
    }
    if let Some(gt) = drive.layout_extrinsic() {
        let e = pose_error(&result.cam_from_lidar, &gt);
        let e0 = pose_error(&result.initial, &gt);
        let _ = writeln!(
            s,
            "against the layout's own calibration: {:.3} deg, {:.3} m (the start: {:.3} deg, {:.3} m)",
            e.rre_geodesic_deg, e.rte_m, e0.rre_geodesic_deg, e0.rte_m
        );
    }
    s
}

#[allow(clippy::too_many_arguments)]
fn write_outputs(
    args: &CalibrateArgs,
    drive: &Drive,
    data: &[FrameData],
    result: &FineResult,
    source: &Start,
    curv: &[uncertainty::AxisCurvature],
    std: &[f64; 6],
    accumulation: &AccumulationReport,
    times: [f64; 7],
) -> Result<()> {
    let out = &args.out;
    let gt = drive.layout_extrinsic();
    let mut v = json!({
        "root": path_json(&drive.root), "layout": drive.layout, "sequence": drive.sequence, "camera": drive.camera,
        "cam_from_lidar": rigid_to_rows(&result.cam_from_lidar),
        "initial": rigid_to_rows(&result.initial),
        "start": match source {
            Start::Given(p) => json!({ "kind": "given", "path": path_json(p) }),
            Start::TfStatic => json!({ "kind": "tf_static" }),
            Start::Network(r) => json!({
                "kind": "network",
                "pooled": r,
                "starts": ["the network's estimate", "its rotation, the LiDAR at the camera"],
                "start_scores": result.start_scores,
                "chosen": result.start_index,
            }),
        },
        "score": { "kind": "depth-edge / image-edge correlation", "initial": result.initial_score, "result": result.score },
        "standard_deviation": axes_json(std),
        "standard_deviation_note": "offsets of the bootstrap rounds about the camera's axes (x right, y down, z forward): degrees, metres",
        "curvature": curv,
        "flat_axes": curv.iter().filter(|c| c.flat).map(|c| c.axis).collect::<Vec<_>>(),
        "frames": result.frames,
        "levels": result.levels,
        "evaluations": result.evaluations,
        "settings": { "prior_deg": args.prior_deg, "prior_m": args.prior_m, "bootstrap": args.bootstrap, "seed": args.pipeline.seed, "frames": args.frames, "every": args.every, "accumulate": args.accumulate },
        "accumulation": accumulation,
        "time_s": { "load": times[0], "coarse": times[1], "prepare": times[2], "accumulate": times[3], "fine": times[4], "uncertainty": times[5], "total": times[6] },
    });
    if let Some((report, _)) = &drive.recording {
        v["recording"] = report.clone();
    }
    if drive.layout == "pair list" {
        v["calibration"] = path_json(&drive.calib.source);
    }
    if let Some(gt) = gt {
        let e = pose_error(&result.cam_from_lidar, &gt);
        v["layout_calibration"] = json!(rigid_to_rows(&gt));
        v["error_against_layout"] = json!({ "rre_deg": e.rre_geodesic_deg, "rte_m": e.rte_m });
    }
    crate::output::write_file(
        &out.join("calibration.json"),
        (serde_json::to_string_pretty(&v)? + "\n").as_bytes(),
    )?;
    for (name, text) in
        calib_file::layout_files(&drive.calib, &drive.camera, &result.cam_from_lidar)?
    {
        crate::output::write_file(&out.join(name), text.as_bytes())?;
    }
    crate::output::write_file(
        &out.join("calib_plain.txt"),
        calib_file::plain_file(&drive.frames[0].intrinsics, &result.cam_from_lidar).as_bytes(),
    )?;
    if !args.no_plots {
        crate::calibrate_plots::write_overlays(
            out,
            &drive.frames,
            &result.initial,
            &result.cam_from_lidar,
        )?;
        crate::calibrate_plots::write_score_plot(
            &out.join("score_axes.png"),
            data,
            &result.cam_from_lidar,
        )?;
    }
    Ok(())
}

/// `vp2p calibrate --bag`: the recording's pairs within `--start`/`--end`, every `--every`-th,
/// as a drive; the camera named `camera` (a plain calibration of its pinhole, written beside
/// the result).
fn bag_drive(args: &CalibrateArgs) -> Result<Drive> {
    if let Some(f) = &args.frames {
        bail!("--frames {f}: with --bag, choose the pairs by --start and --end (seconds)");
    }
    let (bag, pairs) = args.bag.open()?;
    let chosen: Vec<vp2p_core::io::bag::frames::PairRef> =
        pairs.within(args.start, args.end).into_iter().step_by(args.every as usize).collect();
    if chosen.is_empty() {
        bail!(
            "{}: no pair between {} and {} s (the pairs' images lie at {:.3}..{:.3} s)",
            bag.path.shown(),
            args.start.map_or("the start".into(), |s| s.to_string()),
            args.end.map_or("the end".into(), |s| s.to_string()),
            pairs.seconds(&pairs.pairs[0].image),
            pairs.seconds(&pairs.pairs[pairs.pairs.len() - 1].image),
        );
    }
    let frames = args.bag.load(&bag, pairs, &chosen, args.calib.as_deref())?;
    for line in frames.text().lines() {
        eline!("{line}");
    }
    let camera = frames.loaded[0].frame.camera.clone();
    let calib = vp2p_core::io::Calibration {
        kind: vp2p_core::io::calib::CalibKind::Plain,
        source: frames.bag_path.clone(),
        cameras: vec![frames.camera.pinhole(&camera)],
    };
    let report = frames.report();
    let tf = frames.tf_cam_from_lidar.clone();
    Ok(Drive {
        root: frames.bag_path.clone(),
        layout: "recording".into(),
        recording: Some((report, tf)),
        sequence: frames.loaded[0].frame.sequence.clone(),
        camera,
        frames: frames.loaded.into_iter().map(|l| l.frame).collect(),
        calib,
    })
}
