//! `vp2p bench`: the protocol's seeded pairs of a dataset (or of a recording's time-paired
//! frames, `--dataset bag`: `bench_bag`) (or, `--protocol frames`, its whole
//! frames as `vp2p register` registers them) through one or more models, on all cores, with the published table, `summary.json`, `summary.md`, plots and a per-pair CSV that
//! grows as pairs finish (`--resume` goes on from it). The work is in
//! `vp2p_core::benchmark`; this is the glue: arguments, threads, progress, files.
//!
//! A run holds its folder's lock (`bench.lock`) from start to end, so two runs never write one
//! folder; a folder that holds another run's results is refused unless `--resume` (which goes
//! on with it, same settings) or `--force` (which replaces it). A run in which every pair
//! failed with an error (bad input, such as a camera the dataset lacks) exits with code 2.
//! `--shard K/N` runs a stable share of the pairs (`vp2p_core::benchmark::shard`);
//! `vp2p bench merge` (`cmd_bench_merge`) joins the shards' folders. Records are streamed to
//! `pairs.csv` and read back for the summary, never held through the run.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;
use vp2p_core::names::Shown;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use vp2p_core::benchmark::lock::RunLock;
use vp2p_core::benchmark::{
    self, csv, BenchModel, FrameRange, PairRecord, Protocol, ResumeState, RunIdentity, Selection,
    Shard, ShardPlan,
};

use crate::bench_frames::{BenchDataset, FrameSource, SyntheticSpec};
use crate::bench_report::{self, RunInfo};
use crate::settings_args::SettingsArgs;
use crate::{bench_folder, bench_models, cmd_bench_merge, option_ranges, output};

/// `vp2p bench`: a run (the options of [`BenchArgs`]), or `vp2p bench merge` of a run's shards.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct BenchCli {
    #[command(subcommand)]
    pub command: Option<cmd_bench_merge::BenchCommand>,
    #[command(flatten)]
    pub run: BenchArgs,
}

pub fn dispatch(cli: &BenchCli) -> Result<()> {
    match &cli.command {
        Some(cmd_bench_merge::BenchCommand::Merge(args)) => cmd_bench_merge::run(args),
        None => run(&cli.run),
    }
}

/// The `--protocol` values ([`Protocol`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ProtocolArg {
    /// The published pair protocol: each frame's seeded pair, with a random mis-registration.
    Pairs,
    /// Each frame registered whole as `vp2p register` registers it: the cloud in the LiDAR
    /// frame, the calibration's axis convention, the ground levelling; scored against the
    /// frame's ground-truth `cam_from_lidar`.
    Frames,
}

impl From<ProtocolArg> for Protocol {
    fn from(p: ProtocolArg) -> Self {
        match p {
            ProtocolArg::Pairs => Protocol::Pairs,
            ProtocolArg::Frames => Protocol::Frames,
        }
    }
}

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Dataset layout of `--root` (synthetic: generated frames, no root; bag: a recording's
    /// time-paired frames, `--bag`).
    #[arg(long, value_enum, required = true)]
    pub dataset: Option<BenchDataset>,
    /// Dataset folder: holding `sequences/` (kitti-odometry), a date folder (kitti-raw),
    /// holding `training/` (kitti-object).
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Sequences to keep, e.g. `09,10` (KITTI raw: a drive folder or its number, `0001`).
    #[arg(long, value_delimiter = ',')]
    pub sequences: Option<Vec<String>>,
    /// Frame indices to keep within each sequence: `a..b` (half-open), `a..`, `..b` or `a`.
    #[arg(long)]
    pub frames: Option<String>,
    /// How each (frame, camera) is registered: `pairs` (the published protocol) or `frames`
    /// (whole frames, as `vp2p register`; the oracle cannot).
    #[arg(long, value_enum, default_value = "pairs")]
    pub protocol: ProtocolArg,
    /// Cameras of each frame [default: 2,3 for kitti-odometry (the protocol), 2 otherwise].
    #[arg(long, value_delimiter = ',')]
    pub cameras: Option<Vec<String>>,
    /// Seed of the pair protocol (crop, points, mis-registration) and of the registrars.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The inference settings of every model (the oracle's PnP included): `--preset` for
    /// the entries of `--models` that name none, flags changing one field each.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// At most this many pairs (the first ones, in sequence, frame, camera order).
    #[arg(long, allow_negative_numbers = true, value_parser = option_ranges::limit)]
    pub limit: Option<usize>,
    /// Run shard K of N (1 <= K <= N): the pairs at positions K-1, K-1+N, ... of the run's
    /// order, whatever the threads or the failures; `vp2p bench merge` joins the N folders.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<Shard>,
    /// Output folder [default: vp2p-bench-<dataset>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Go on from the output folder's `pairs.csv`: pairs already recorded are not run again.
    #[arg(long)]
    pub resume: bool,
    /// Replace the results of another run that the output folder holds (without it, such a
    /// folder is refused).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Models to evaluate on the very same pairs, each `MODEL[@PRESET]`: MODEL an ONNX file,
    /// `default` (the shipped model) or `oracle` (ground-truth matches into PnP: a check of the
    /// harness); PRESET `default` (the model's settings) or `published` (the paper's), e.g.
    /// `default,default@published`.
    #[arg(long, value_delimiter = ',', default_value = "default")]
    pub models: Vec<String>,
    /// Worker threads, pairs in parallel (default: all cores; at most 4 per core, 256 in all).
    /// Stage times are measured under this concurrency; `--threads 1` gives single-pair
    /// latencies on one thread.
    #[arg(long)]
    pub threads: Option<usize>,
    /// One pair at a time, all the threads on it (ONNX Runtime, plan, matcher): the stage
    /// times are the latency of a single registration on this machine.
    #[arg(long)]
    pub latency: bool,
    /// Synthetic: sequences `b00`, `b01`, ... (held out: the trainer uses `t..` and `v..`).
    #[arg(long, default_value_t = 2, allow_negative_numbers = true, value_parser = option_ranges::synthetic_sequences)]
    pub synthetic_sequences: usize,
    /// Synthetic: frames per sequence.
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = option_ranges::sequence_frames)]
    pub synthetic_frames: usize,
    /// Synthetic: the generator's seed (the trainer's synthetic data uses 1, other street names).
    #[arg(long, default_value_t = 1)]
    pub synthetic_seed: u64,
    /// Do not write the PNG plots.
    #[arg(long)]
    pub no_plots: bool,
    /// `--dataset bag`: the recording and its topics, camera, pairing tolerance.
    #[command(flatten)]
    pub bag: crate::cmd_bag::BagArgs,
    /// `--dataset bag`: the pairs whose image lies at or after this many seconds from the
    /// recording's start.
    #[arg(long, requires = "bag")]
    pub start: Option<f64>,
    /// `--dataset bag`: ... and at or before this many seconds from its start.
    #[arg(long, requires = "bag")]
    pub end: Option<f64>,
    /// `--dataset bag`: the camera from this calibration file instead of the CameraInfo topic,
    /// and, when it holds one, the ground-truth extrinsic instead of `/tf_static`'s.
    #[arg(long, requires = "bag")]
    pub calib: Option<PathBuf>,
}

/// The CSV of a run, opened for appending one whole line per record.
struct CsvSink {
    path: PathBuf,
    file: File,
}

impl CsvSink {
    fn append(&mut self, r: &PairRecord) -> Result<()> {
        self.file
            .write_all(csv::to_line(r).as_bytes())
            .and_then(|_| self.file.flush())
            .with_context(|| format!("writing {}", self.path.shown()))
    }
}

/// Prepares the output folder: taken ([`bench_folder::claim_folder`]); `run.json` checked (resume) and
/// written; the CSV opened for appending; the records already there.
fn open_run(
    out: &Path,
    identity: &RunIdentity,
    resume: bool,
    force: bool,
) -> Result<(CsvSink, ResumeState, RunLock)> {
    let lock = bench_folder::claim_folder(
        out,
        resume,
        force,
        "pass --resume to go on with it (same settings) or --force to replace it",
    )?;
    let (csv_path, run_path) = (out.join("pairs.csv"), out.join("run.json"));
    let mut identity = identity.clone();
    let state = if resume {
        // Records are appended in place: never through a link to another run's file.
        vp2p_core::io::file::refuse_link(&csv_path)?;
        if run_path.is_file() {
            let recorded = bench_folder::read_identity(&run_path)?;
            identity.check_continues(&recorded, &run_path)?;
            identity = identity.merged(&recorded);
        } else if csv_path.symlink_metadata().is_ok() {
            // Without run.json nothing says which run (seed, models, settings) its rows are of.
            bail!(
                "{}: missing: cannot tell which run {} belongs to (start afresh with --force)",
                run_path.shown(),
                csv_path.shown()
            );
        }
        let state = ResumeState::read(&csv_path)?;
        state.cut_torn_tail(&csv_path)?;
        state
    } else {
        ResumeState::default()
    };
    output::write_file(&run_path, (serde_json::to_string_pretty(&identity)? + "\n").as_bytes())?;
    let fresh = !resume || state.valid_len == 0;
    let mut file = if fresh {
        vp2p_core::io::file::create_fresh(&csv_path)?
    } else {
        vp2p_core::io::file::open_append(&csv_path)?
    };
    if fresh {
        file.write_all(csv::header().as_bytes())
            .with_context(|| format!("writing {}", csv_path.shown()))?;
    }
    Ok((CsvSink { path: csv_path, file }, state, lock))
}

/// The cameras to run, and what to say of them once the run's options and folder are checked: a default
/// camera without images in the dataset (camera 3 of a `vp2p synth` drive written without
/// `--image-3`) is left out, saying so; one named in `--cameras` stays, with a warning that its
/// pairs will fail.
fn usable_cameras(
    source: &FrameSource,
    cameras: Vec<String>,
    named: bool,
) -> (Vec<String>, Vec<String>) {
    let absent = source.cameras_without_images(&cameras);
    let drop = !named && !absent.is_empty() && absent.len() < cameras.len();
    let notes = absent
        .iter()
        .map(|(c, image)| {
            let c = vp2p_core::names::shown_text(c);
            if drop {
                format!(
                    "camera {c}: no images (no {}): left out; --cameras {} counts its pairs as failures",
                    image.shown(),
                    cameras.join(",")
                )
            } else {
                format!("warning: camera {c}: no images (no {}): its pairs will fail", image.shown())
            }
        })
        .collect();
    let cameras = if drop {
        cameras.into_iter().filter(|c| absent.iter().all(|(a, _)| a != c)).collect()
    } else {
        cameras
    };
    (cameras, notes)
}

/// The selection as `run.json` records it: which sequences, frames and cameras, and the limit.
fn selection_text(s: &Selection) -> String {
    let frames = s.frames.map_or_else(
        || "all".to_string(),
        |r| format!("{}..{}", r.start, r.end.map_or_else(String::new, |e| e.to_string())),
    );
    format!(
        "sequences {}; frames {frames}; cameras {}; limit {}",
        s.sequences.as_ref().map_or_else(|| "all".to_string(), |q| q.join(",")),
        s.cameras.join(","),
        s.limit.map_or_else(|| "none".to_string(), |n| n.to_string())
    )
}

pub fn run(args: &BenchArgs) -> Result<()> {
    // Required by clap unless `merge` is given.
    let dataset = args.dataset.context("--dataset is required")?;
    let protocol = Protocol::from(args.protocol);
    // Before any model is loaded: the oracle matches by a pair's ground truth.
    if protocol == Protocol::Frames {
        if let Some(m) = args.models.iter().find(|m| m.trim().split('@').next() == Some("oracle")) {
            bail!("--models {}: the oracle cannot register whole frames (--protocol frames); drop it or use --protocol pairs", vp2p_core::names::shown_text(m.trim()));
        }
    }
    let cameras = args.cameras.clone().unwrap_or_else(|| dataset.default_cameras());
    // A camera named twice would count each of its pairs twice.
    if let Some((i, c)) = cameras.iter().enumerate().find(|(i, c)| cameras[..*i].contains(c)) {
        bail!(
            "--cameras {}: camera {} is named twice (at {} and {})",
            cameras.join(","),
            vp2p_core::names::shown_text(c),
            cameras.iter().position(|x| x == c).unwrap_or(0) + 1,
            i + 1
        );
    }
    let spec = SyntheticSpec {
        sequences: args.synthetic_sequences,
        frames: args.synthetic_frames,
        seed: args.synthetic_seed,
    };
    if dataset == BenchDataset::Synthetic && args.root.is_some() {
        bail!("--dataset synthetic generates its frames: drop --root");
    }
    let source = match dataset {
        BenchDataset::Bag => bag_source(args, &cameras)?,
        _ if args.bag.bag.is_some() => bail!("--bag: a recording is benched with --dataset bag"),
        _ => FrameSource::open(dataset, args.root.as_deref(), &spec, &cameras)?,
    };
    let (cameras, camera_notes) = usable_cameras(&source, cameras, args.cameras.is_some());
    let frames: Option<FrameRange> =
        args.frames.as_deref().map(str::parse).transpose().context("--frames")?;
    let selection = Selection {
        sequences: args.sequences.clone(),
        frames,
        cameras: cameras.clone(),
        limit: args.limit,
    };
    let jobs = benchmark::select_pairs(&source.frame_ids(), &selection)?;
    if jobs.is_empty() {
        bail!("no pairs selected (check --sequences, --frames, --limit)");
    }
    let selected = jobs.len();
    let jobs = match args.shard {
        Some(shard) if shard.count > selected => bail!("--shard {shard}: the run has {selected} pairs, fewer than its {} shards (N must be at most {selected})", shard.count),
        Some(shard) => shard.take(&jobs),
        None => jobs,
    };
    let requested_threads = crate::model_source::thread_count(args.threads)?;
    let threads = requested_threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let entries = bench_models::resolve(
        &args.models,
        requested_threads,
        args.seed,
        &args.settings,
        &source.rig(),
    )?;
    let solver = bench_models::solver_text(&entries);
    let settings = entries
        .iter()
        .map(|e| (e.model.label.clone(), e.settings.to_json()))
        .collect::<BTreeMap<_, _>>();
    let models: Vec<BenchModel> = entries.into_iter().map(|e| e.model).collect();
    protocol.check_models(&models)?;
    let labels: Vec<String> = models.iter().map(|m| m.label.clone()).collect();
    let identity = RunIdentity {
        protocol,
        dataset: dataset.name().into(),
        source: source.identity(),
        seed: args.seed,
        models: models
            .iter()
            .map(|m| (m.label.clone(), bench_models::options_text(&m.pair_options)))
            .collect::<BTreeMap<_, _>>(),
        solver,
        settings,
        shard: args.shard.map(|shard| ShardPlan {
            shard,
            selection: selection_text(&selection),
            selected,
            cameras: cameras.clone(),
            labels: labels.clone(),
            latency: args.latency,
            threads,
            jobs: jobs.clone(),
        }),
    };
    let out =
        args.out.clone().unwrap_or_else(|| PathBuf::from(format!("vp2p-bench-{}", dataset.name())));
    let model_files: Vec<PathBuf> = args
        .models
        .iter()
        .map(|m| PathBuf::from(m.rsplit_once('@').map_or(m.as_str(), |(name, _)| name)))
        .filter(|p| p.is_file())
        .collect();
    let outputs: Vec<PathBuf> = bench_folder::RUN_FILES.iter().map(|n| out.join(n)).collect();
    output::check_outputs(
        &outputs.iter().map(|p| ("the run's output", p.as_path())).collect::<Vec<_>>(),
        &model_files.iter().map(|p| ("the model", p.as_path())).collect::<Vec<_>>(),
    )?;
    let (mut sink, state, _lock) = open_run(&out, &identity, args.resume, args.force)?;
    let pending = state.pending(&jobs, &labels);
    if args.resume {
        output::print(&format!(
            "resuming {}: {} records there, {} of {} pairs to run\n",
            sink.path.shown(),
            state.records.len(),
            pending.len(),
            jobs.len()
        ))?;
    }

    for note in source.notes().iter().chain(&camera_notes) {
        eline!("{note}");
    }
    let start = Instant::now();
    drop(state);
    let spec = RunSpec { protocol, seed: args.seed, threads, latency: args.latency };
    run_pending(&pending, &source, &models, &spec, &mut sink)?;
    let elapsed = start.elapsed().as_secs_f64();
    // The records were streamed to the CSV, not held (a long run's small records, kept among
    // each pair's large buffers, fragmented the heap: its memory grew with the pairs); read
    // back, exactly, for the summary.
    let records = ResumeState::read(&sink.path)?.records;
    let info = RunInfo {
        protocol,
        dataset: dataset.name(),
        source: &identity.source,
        seed: args.seed,
        cameras: &cameras,
        selected: jobs.len(),
        threads,
        latency: args.latency,
        solver: &identity.solver,
        shard: args.shard,
    };
    let ran = format!("{} pairs run in {elapsed:.1} s", pending.len());
    bench_report::write_reports(
        &out,
        &info,
        &records,
        &jobs,
        &labels,
        !args.no_plots,
        vec![sink.path.clone()],
        &ran,
    )
}

/// How the pending pairs run: their protocol and seed, on how many threads, one at a time or not.
#[derive(Clone, Copy)]
struct RunSpec {
    protocol: Protocol,
    seed: u64,
    threads: usize,
    latency: bool,
}

/// Runs the pending pairs on `threads` workers (one pair at a time on all of them when
/// `latency`); each record is appended to the CSV (and flushed) as soon as its pair is done,
/// on this thread, and dropped.
fn run_pending(
    pending: &[(&benchmark::PairJob, Vec<usize>)],
    source: &FrameSource,
    models: &[BenchModel],
    spec: &RunSpec,
    sink: &mut CsvSink,
) -> Result<()> {
    let RunSpec { protocol, seed, threads, latency } = *spec;
    let bar = ProgressBar::new(pending.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} bench {bar:30} {pos}/{len} pairs [{elapsed_precise} < {eta_precise}] {msg}",
        )
        .expect("a valid progress template"),
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker threads")?;
    let (tx, rx) = mpsc::channel::<Vec<PairRecord>>();
    let mut write_error = None;
    std::thread::scope(|s| {
        s.spawn(move || {
            let run = |tx: &mut mpsc::Sender<Vec<PairRecord>>,
                       (job, todo): &(&benchmark::PairJob, Vec<usize>)| {
                let chosen: Vec<BenchModel> = todo.iter().map(|&m| models[m].clone()).collect();
                let t = Instant::now();
                let frame = source.load(&job.frame, &job.camera);
                let load_ms = t.elapsed().as_secs_f64() * 1e3;
                let _ = tx.send(protocol.evaluate(job, seed, frame, load_ms, &chosen));
            };
            pool.install(|| {
                if latency {
                    let mut tx = tx;
                    pending.iter().for_each(|p| run(&mut tx, p));
                } else {
                    pending.par_iter().with_max_len(1).for_each_with(tx, run);
                }
            })
        });
        let (mut done, mut good) = (0usize, 0usize);
        for recs in rx {
            for r in &recs {
                done += 1;
                good += r.success() as usize;
                if write_error.is_none() {
                    write_error = sink.append(r).err();
                }
            }
            bar.set_message(format!("acc {:.1}%", 100.0 * good as f64 / done.max(1) as f64));
            bar.inc(1);
        }
    });
    bar.finish_and_clear();
    match write_error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The source of `vp2p bench --dataset bag` (no `--root`, the one camera), or the error of the
/// options that belong to another dataset or are missing.
fn bag_source(args: &BenchArgs, cameras: &[String]) -> Result<FrameSource> {
    use crate::bench_bag::{BagSource, CAMERA};
    if args.root.is_some() {
        bail!("--dataset bag takes its frames from --bag: drop --root");
    }
    if args.bag.bag.is_none() {
        bail!("--dataset bag needs --bag (a recording, MCAP)");
    }
    if cameras != [CAMERA] {
        bail!("--cameras {}: a recording has one camera, '{CAMERA}'", cameras.join(","));
    }
    Ok(FrameSource::Bag(BagSource::open(&args.bag, args.start, args.end, args.calib.as_deref())?))
}
