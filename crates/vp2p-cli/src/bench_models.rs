//! The models of `vp2p bench --models A,B`: each entry is `MODEL[@PRESET]`, MODEL an ONNX
//! model file, `default` (the shipped model) or `oracle` (ground-truth matches into PnP-RANSAC:
//! a check of the harness and the bound of PnP on the feature grid), PRESET `default` (the
//! model's own inference settings) or `published` (the paper's); without `@`, `--preset`'s
//! (or `default`). The settings flags of the command change each entry's settings field by
//! field. So `--models default,default@published` runs the shipped model through both
//! presets on the very same pairs. Each ONNX model registers the benchmark's prepared pairs
//! and, as `vp2p register` does, whole frames (`--protocol frames`, with the frames' rig); the
//! oracle registers pairs only.

use std::path::Path;
use std::sync::Arc;
use vp2p_core::names::Shown;

use anyhow::{bail, Context, Result};
use vp2p_core::benchmark::oracle::OracleRegistrar;
use vp2p_core::benchmark::{BenchModel, Estimate, FrameRegistrar, PairRegistrar};
use vp2p_core::io::Frame;
use vp2p_core::pairs::{Pair, PairOptions};
use vp2p_core::pose::PnpRansacOptions;
use vp2p_core::register::{RegisterOptions, RegisterOutcome, Registrar};
use vp2p_core::settings::{InferenceSettings, PnpSettings, PnpSolver, Preset};

use crate::bench_frames::FrameRig;
use crate::settings_args::SettingsArgs;

/// A model of the run and the inference settings it runs with.
pub struct Entry {
    pub model: BenchModel,
    pub settings: InferenceSettings,
}

/// Resolves the `--models` entries, labelling each by its file stem (`oracle`, `default`) and,
/// for a preset other than `default`, `@` and the preset's name; labels that repeat get
/// `#2`, `#3`... An ONNX model registers whole frames of `rig`.
pub fn resolve(
    entries: &[String],
    threads: Option<usize>,
    seed: u64,
    flags: &SettingsArgs,
    rig: &FrameRig,
) -> Result<Vec<Entry>> {
    let mut models: Vec<Entry> = Vec::new();
    for entry in entries {
        let entry = entry.trim();
        let (name, preset) = match entry.rsplit_once('@') {
            Some((name, p)) => {
                (name, Some(p.parse::<Preset>().with_context(|| format!("--models {entry}"))?))
            }
            None => (entry, None),
        };
        let preset_name = preset.or(flags.preset).unwrap_or_default();
        let mut resolved = match name {
            "" => bail!(
                "--models: an empty entry{}",
                if entry.is_empty() { String::new() } else { format!(" ({entry})") }
            ),
            "oracle" => {
                let settings = flags.settings(&oracle_settings(), preset)?;
                let oracle = OracleRegistrar {
                    pnp: oracle_pnp(&settings.pnp),
                    ..OracleRegistrar::default()
                };
                Entry {
                    model: BenchModel {
                        label: "oracle".into(),
                        pair_options: PairOptions::default(),
                        registrar: Arc::new(oracle),
                        frame_registrar: None,
                    },
                    settings,
                }
            }
            _ => onnx_model(name, threads, seed, flags, preset, rig)?,
        };
        if preset_name != Preset::Default {
            resolved.model.label = format!("{}@{preset_name}", resolved.model.label);
        }
        let base = resolved.model.label.clone();
        let mut k = 1;
        while models.iter().any(|m| m.model.label == resolved.model.label) {
            k += 1;
            resolved.model.label = format!("{base}#{k}");
        }
        models.push(resolved);
    }
    Ok(models)
}

/// The oracle's own PnP (it has no model to take settings from): upright two-point LO-RANSAC
/// with the final Cauchy refinement at 1 px.
fn oracle_settings() -> InferenceSettings {
    let pnp = PnpSettings {
        solver: PnpSolver::Upright,
        max_iterations: 10_000,
        threshold_px: 1.0,
        local_optimization: true,
        refine: true,
    };
    InferenceSettings { pnp, ..InferenceSettings::default() }
}

/// The oracle's RANSAC: the settings' (seed 0), with the final refinement when they ask for it.
fn oracle_pnp(s: &PnpSettings) -> PnpRansacOptions {
    let mut o = s.ransac_options(0);
    if s.refine {
        o.final_refinement =
            PnpRansacOptions::default().with_threshold_px(s.threshold_px).final_refinement;
    }
    o
}

fn onnx_model(
    entry: &str,
    threads: Option<usize>,
    seed: u64,
    flags: &SettingsArgs,
    preset: Option<Preset>,
    rig: &FrameRig,
) -> Result<Entry> {
    // `default`: the model built into the binary (or `default` as a file name, if one exists).
    let path = (entry != "default" || Path::new(entry).is_file()).then(|| Path::new(entry));
    if let Some(p) = path {
        if !p.is_file() {
            bail!("{}: no such model file (--models takes ONNX files, 'default' or 'oracle', each with an optional @default or @published)", p.shown());
        }
    }
    let model = crate::model_source::load_model(path, threads)?;
    let pair_options = model.contract().pair.clone();
    let settings = flags.settings(&model.contract().inference, preset)?;
    let label =
        path.and_then(|p| p.file_stem()).and_then(|s| s.to_str()).unwrap_or("default").to_string();
    // The axes and the ground target apply to whole frames only (a pair is prepared already).
    let opts = RegisterOptions {
        lidar_axes: rig.lidar_axes,
        seed,
        inference: Some(settings.clone()),
        ground_target: rig.ground_target,
        pnp: None,
    };
    let registrar = Arc::new(OnnxRegistrar(Registrar::new(model, opts)));
    Ok(Entry {
        model: BenchModel {
            label,
            pair_options,
            registrar: registrar.clone(),
            frame_registrar: Some(registrar),
        },
        settings,
    })
}

/// The PnP solver of the run, as `run.json` records it: one for all entries, else
/// `label: solver` for each.
pub fn solver_text(entries: &[Entry]) -> String {
    let each: Vec<(String, String)> = entries
        .iter()
        .map(|e| (e.model.label.clone(), e.settings.pnp.solver.name().to_string()))
        .collect();
    if each.windows(2).all(|w| w[0].1 == w[1].1) {
        each.first().map(|e| e.1.clone()).unwrap_or_default()
    } else {
        each.iter().map(|(l, s)| format!("{l}: {s}")).collect::<Vec<_>>().join(", ")
    }
}

/// The registration pipeline: from stage 2 on for a pair (the benchmark prepares the pair
/// itself, so its preprocess time is the pair protocol's, charged by the benchmark), whole for
/// a frame (`Registrar::register_frame`, as `vp2p register`).
struct OnnxRegistrar(Registrar);

impl PairRegistrar for OnnxRegistrar {
    fn register(&self, pair: &Pair) -> vp2p_core::Result<Estimate> {
        Ok(estimate_of(self.0.register_pair(pair)?))
    }
}

impl FrameRegistrar for OnnxRegistrar {
    fn register_frame(&self, frame: &Frame) -> vp2p_core::Result<Estimate> {
        Ok(estimate_of(self.0.register_frame(frame)?))
    }
}

/// What the pipeline found, as the benchmark records it.
fn estimate_of(outcome: RegisterOutcome) -> Estimate {
    match outcome {
        RegisterOutcome::Registered(reg) => Estimate {
            pose: Some(reg.cam_from_lidar),
            inliers: reg.num_inliers,
            correspondences: reg.correspondences.len(),
            times: reg.times,
            message: String::new(),
        },
        // Too few matches or inliers: a failed pair, not an error of the run; the stages
        // that ran keep their times.
        RegisterOutcome::NoPose { reason, times } => Estimate {
            pose: None,
            inliers: 0,
            correspondences: 0,
            times,
            message: format!("no pose found: {reason}"),
        },
    }
}

/// The pair options of a model, as the text `run.json` records: the JSON of the model's
/// `vp2p.pair_options` (names with their units).
pub fn options_text(o: &PairOptions) -> String {
    vp2p_core::options::pair_options_to_json(o).to_string()
}
