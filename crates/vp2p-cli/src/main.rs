//! `vp2p`: register camera images to LiDAR scans (VP2P-Match). Glue over `vp2p-core`.
//!
//! Exit codes: 0 done; 2 bad input or usage (one line naming the file and the problem); 3 the
//! inputs were read but no pose was found (too few matches or inliers; the times of the stages
//! that ran are printed on stdout, the reason on stderr).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// `eprintln!` that never panics: a line on stderr, dropped when stderr cannot be written
/// (`2> /dev/full`), so that the exit code still says what happened.
macro_rules! eline {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

mod bench_bag;
mod bench_folder;
mod bench_frames;
mod bench_models;
mod bench_report;
mod calib_path;
mod calibrate_bench;
mod calibrate_bench_log;
mod calibrate_plots;
mod cmd_bag;
mod cmd_bag_inspect;
mod cmd_bench;
mod cmd_bench_merge;
mod cmd_calibrate;
mod cmd_demo;
mod cmd_inspect;
mod cmd_model;
mod cmd_register;
mod cmd_synth;
mod fine_register;
mod initial_pose;
mod model_source;
mod option_ranges;
mod output;
mod overlay_figure;
mod pair_list;
mod plot;
mod registration_report;
mod settings_args;

/// Register camera images to LiDAR point clouds (VP2P-Match).
#[derive(Parser)]
#[command(name = "vp2p", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Register a camera image to a LiDAR scan: prints cam_from_lidar (and RTE/RRE when the
    /// calibration holds the ground truth); JSON and overlay on request.
    Register(cmd_register::RegisterArgs),
    /// Calibrate a rig: one cam_from_lidar for a whole drive (the network's matches pooled, or
    /// a given guess, then a training-free alignment of the scans' depth edges with the images'
    /// edges), with its uncertainty, the layout's calibration file and plots.
    Calibrate(Box<cmd_calibrate::CalibrateArgs>),
    /// Inspect the ONNX model (inputs, outputs, metadata).
    #[command(subcommand)]
    Model(cmd_model::ModelCommand),
    /// Register a synthetic frame with the default model; prints the errors, writes the overlay.
    Demo(cmd_demo::DemoArgs),
    /// Show what a cloud, image, calibration or dataset folder holds.
    Inspect(cmd_inspect::InspectArgs),
    /// Benchmark models on a dataset's seeded pairs: the published table, summary.json, plots
    /// (`vp2p bench merge`: a sharded run's folders into one).
    Bench(cmd_bench::BenchCli),
    /// Write a synthetic KITTI-like sequence (camera images, LiDAR scans, calibration, poses).
    Synth(cmd_synth::SynthArgs),
}

fn main() -> ExitCode {
    // Frame after frame, the plan's arrays are reused instead of faulted in anew.
    vp2p_core::memory::retain_freed_memory();
    // Before any thread starts: ONNX Runtime then writes no device id or event cache under
    // ~/.cache (its API's telemetry switch comes too late for that).
    vp2p_core::network::runtime::disable_telemetry();
    output::report_file_size_limit();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // A value outside its flag's range (`option_ranges`) or of the wrong kind: one line
        // naming the flag, the value and the range.
        Err(e) if e.kind() == clap::error::ErrorKind::ValueValidation => {
            eline!("{}", e.to_string().lines().next().unwrap_or("error: invalid value"));
            return ExitCode::from(2);
        }
        Err(e) => e.exit(),
    };
    let result = match &cli.command {
        Command::Register(args) => cmd_register::run(args),
        Command::Calibrate(args) if args.bench.bench => calibrate_bench::run(args),
        Command::Calibrate(args) => cmd_calibrate::run(args),
        Command::Model(cmd) => cmd_model::run(cmd),
        Command::Demo(args) => cmd_demo::run(args),
        Command::Inspect(args) => cmd_inspect::run(args),
        Command::Synth(args) => cmd_synth::run(args),
        Command::Bench(args) => cmd_bench::dispatch(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // One clear line: the error and its causes.
            let chain: Vec<String> = err.chain().map(|e| e.to_string()).collect();
            // The inputs were fine but no pose was found: exit code 3, not a usage error.
            // (The command printed the times of the stages that ran on stdout.)
            let no_pose =
                err.chain().any(|e| e.downcast_ref::<vp2p_core::NoPoseReason>().is_some());
            if no_pose {
                eline!(
                    "no pose: {}",
                    vp2p_core::names::shown_text(&dedup_chain(&chain).join(": "))
                );
                return ExitCode::from(3);
            }
            // On one line whatever the causes quote (control characters escaped).
            eline!("error: {}", vp2p_core::names::shown_text(&dedup_chain(&chain).join(": ")));
            ExitCode::from(2)
        }
    }
}

/// Drops causes whose text the previous message already contains.
fn dedup_chain(chain: &[String]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for msg in chain {
        if !out.last().is_some_and(|prev| prev.contains(msg.as_str())) {
            out.push(msg.clone());
        }
    }
    out
}
