//! `vp2p calibrate --bench`: the calibration benchmark.
//!
//! Protocol (seeded): for each camera, each level `(theta, d)` of `--levels`, each seed
//! `--first-seed..--first-seed + --seeds` and each frame count of `--frame-counts`, the starting guess is the layout's
//! own calibration turned by `theta` about a random axis (uniform on the sphere) and moved by
//! `d` in a random direction (`vp2p_core::calibrate::perturb`); the frames are the drive's
//! first N of a seeded shuffle (all of them for `all`); the prior is the level (the search box
//! is the prior times `FineOptions::box_margin`, 1.5).
//! The result's geodesic rotation error (RRE) and translation error (RTE) against the layout's
//! calibration are recorded, one CSV row per run, streamed; `--network` adds one row per camera
//! started from the network's pooled matches (no guess). `summary.json` and `summary.md` give,
//! per camera, level and frame count, the median RRE and RTE, the share within 1 deg and
//! 20 cm, and the median time; `errors.png` their distributions. `--shard K/N` runs the
//! protocol's runs at positions K-1, K-1+N, ...; `--resume` goes on with an interrupted run
//! (`calibrate_bench_log`).
//! `--accumulate K` merges K neighbouring scans on each side into
//! each frame of the drive (`vp2p_core::calibrate::accumulate`) before the frames are drawn,
//! so a frame alone (`each`) carries its neighbours too.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::json;
use vp2p_core::calibrate::{self, perturb, FineOptions};
use vp2p_core::metrics::pose_error;
use vp2p_core::names::{path_json, Shown};
use vp2p_core::rng::Rng;

use crate::calibrate_bench_log::{BenchLog, RunKey};
use crate::cmd_calibrate::{load_drive, network_guess, CalibrateArgs, Drive};

/// One level of the protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchLevel {
    pub theta_deg: f64,
    pub d_m: f64,
}

pub fn parse_levels(text: &str) -> Result<Vec<BenchLevel>> {
    let mut out = Vec::new();
    for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (a, b) = item
            .split_once(':')
            .with_context(|| format!("--levels {item}: expected THETA_DEG:D_M"))?;
        let (theta_deg, d_m): (f64, f64) = (
            a.trim().parse().with_context(|| format!("--levels {item}"))?,
            b.trim().parse().with_context(|| format!("--levels {item}"))?,
        );
        if !((0.0..=30.0).contains(&theta_deg) && (0.0..=3.0).contains(&d_m)) {
            bail!("--levels {item}: theta in [0, 30] degrees and d in [0, 3] metres");
        }
        out.push(BenchLevel { theta_deg, d_m });
    }
    if out.is_empty() {
        bail!("--levels {text}: no level");
    }
    Ok(out)
}

/// A frame count of the protocol.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Count {
    All,
    First(usize),
    Each,
}

fn parse_counts(text: &str) -> Result<Vec<Count>> {
    let mut out = Vec::new();
    for t in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        if t == "all" {
            out.push(Count::All);
        } else if t == "each" {
            out.push(Count::Each);
        } else {
            let n: usize = t
                .parse()
                .with_context(|| format!("--frame-counts {t}: a whole number or 'all'"))?;
            if n == 0 {
                bail!("--frame-counts {t}: at least one frame");
            }
            out.push(Count::First(n));
        }
    }
    if out.is_empty() {
        bail!("--frame-counts {text}: no count");
    }
    out.dedup();
    Ok(out)
}

/// The first `n` indices of a seeded shuffle of `0..total`, in order.
fn frame_subset(total: usize, n: Option<usize>, seed: u64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..total).collect();
    let Some(n) = n.filter(|&n| n < total) else { return idx };
    let mut rng = Rng::from_parts(&[&seed.to_le_bytes(), b"calibrate-bench", b"frames"]);
    for j in 0..n {
        let r = j + rng.below((total - j) as u64) as usize;
        idx.swap(j, r);
    }
    let mut v = idx[..n].to_vec();
    v.sort();
    v
}

struct Row {
    camera: String,
    /// Position of the level in `--levels` (the network row last), for the summary's order.
    order: usize,
    level: String,
    frames: usize,
    rre: f64,
    rte: f64,
    secs: f64,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The run's settings as `run.json` records them (what `--resume` must match).
fn settings_json(args: &CalibrateArgs, root: &Path, cameras: &[String]) -> serde_json::Value {
    let b = &args.bench;
    json!({
        "root": path_json(root), "calib": args.calib.as_deref().map(path_json), "sequence": args.sequence, "cameras": cameras,
        "levels": b.levels, "seeds": b.seeds, "first_seed": b.first_seed, "frame_counts": b.frame_counts,
        "frames": args.frames, "every": args.every, "network": b.network, "accumulate": args.accumulate,
        "network_prior": [args.prior_deg, args.prior_m], "seed": args.pipeline.seed,
        "shard": b.shard.map(|s| s.to_string()),
    })
}

pub fn run(args: &CalibrateArgs) -> Result<()> {
    let b = &args.bench;
    let root = match (&args.root, &args.pairs) {
        (Some(root), _) => root.as_path(),
        (None, Some(list)) => list.as_path(),
        (None, None) => {
            bail!("--bench needs --root (a dataset folder) or --pairs (a list of frames)")
        }
    };
    let levels = parse_levels(&b.levels)?;
    let counts = parse_counts(&b.frame_counts)?;
    let cameras: Vec<String> = match (&b.cameras, &args.camera) {
        (Some(c), _) => {
            c.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect()
        }
        (None, Some(c)) => vec![c.clone()],
        (None, None) if args.root.is_some() => {
            vec![vp2p_core::io::Dataset::open(root)?.kind.default_camera().to_string()]
        }
        // The calibration's colour camera, chosen by `Drive::from_pairs`.
        (None, None) => vec![String::new()],
    };
    let mut seen = std::collections::BTreeSet::new();
    if let Some(c) = cameras.iter().find(|c| !seen.insert(c.as_str())) {
        bail!("--cameras: camera {c} is given twice");
    }
    // Each camera's frames and the extrinsic to benchmark against; the first camera's before
    // the output folder is made, so that a drive that cannot be benchmarked leaves nothing.
    let load = |camera: &str| -> Result<(Drive, vp2p_core::Rigid3)> {
        let drive = load_drive(args, Some(camera).filter(|c| !c.is_empty()))?;
        let camera = &drive.camera;
        let Some(truth) = drive.layout_extrinsic() else {
            if drive.layout == "pair list" {
                bail!(
                    "{}: the calibration holds no extrinsic for camera {camera} to benchmark against (the benchmark starts from perturbations of a known one)",
                    drive.calib.source.shown()
                )
            }
            bail!(
                "{}: the layout holds no single extrinsic for camera {camera} to benchmark against",
                root.shown()
            )
        };
        Ok((drive, truth))
    };
    let mut first = Some(load(&cameras[0])?);
    let mut accumulations = Vec::new();
    let mut log =
        BenchLog::open(&args.out, &settings_json(args, root, &cameras), b.resume, args.force)?;
    let level_order = |deg: &str, m: &str| {
        levels
            .iter()
            .position(|l| l.theta_deg.to_string() == deg && l.d_m.to_string() == m)
            .unwrap_or(usize::MAX)
    };
    let mut rows: Vec<Row> = log
        .previous
        .iter()
        .map(|r| Row {
            camera: r.key.0.clone(),
            order: level_order(&r.key.1, &r.key.2),
            level: if r.key.1 == "network" {
                "network".into()
            } else {
                format!("{} deg, {} m", r.key.1, r.key.2)
            },
            frames: r.key.4,
            rre: r.rre,
            rte: r.rte,
            secs: r.secs,
        })
        .collect();
    // Every run of the protocol has a position; a shard takes its share of them.
    let mut position = 0usize;
    let mine = |position: &mut usize| {
        let p = *position;
        *position += 1;
        b.shard.is_none_or(|s| s.holds(p))
    };
    for camera in &cameras {
        let (drive, truth) = match first.take() {
            Some(loaded) => loaded,
            None => load(camera)?,
        };
        let camera = &drive.camera;
        let n_frames = drive.frames.len();
        // `each`: every frame, its index the seed; otherwise --seeds seeds from --first-seed.
        let seeds_of = |c: &Count| {
            if *c == Count::Each {
                0..n_frames as u64
            } else {
                b.first_seed..b.first_seed + b.seeds
            }
        };
        // This camera's runs still to do: (count, level order, seed, frame subset).
        let mut todo = Vec::new();
        for &count in &counts {
            for (order, level) in levels.iter().enumerate() {
                for seed in seeds_of(&count) {
                    let subset = match count {
                        Count::All => frame_subset(n_frames, None, seed),
                        Count::First(n) => frame_subset(n_frames, Some(n), seed),
                        Count::Each => vec![seed as usize],
                    };
                    let key: RunKey = (
                        camera.clone(),
                        level.theta_deg.to_string(),
                        level.d_m.to_string(),
                        seed,
                        subset.len(),
                    );
                    if mine(&mut position) && !log.has(&key) {
                        todo.push((order, *level, seed, subset, key));
                    }
                }
            }
        }
        let network_key: RunKey = (camera.clone(), "network".into(), "network".into(), 0, n_frames);
        let network = b.network && mine(&mut position) && !log.has(&network_key);
        if todo.is_empty() && !network {
            continue;
        }
        let (data, accumulation, accumulate_s) =
            crate::cmd_calibrate::accumulated(drive.prepare(), args.accumulate as usize);
        eline!("camera {camera}: {} ({accumulate_s:.1} s)", accumulation.text());
        accumulations
            .push(json!({ "camera": camera, "seconds": accumulate_s, "report": accumulation }));
        let bar = crate::cmd_calibrate::progress(
            todo.len(),
            &format!("calibrate bench, camera {camera}"),
        );
        for (order, level, seed, subset, key) in todo {
            let frames: Vec<_> = subset.iter().map(|&i| data[i].clone()).collect();
            let guess = perturb::perturbed_guess(&truth, level.theta_deg, level.d_m, seed);
            let opts = FineOptions {
                seed,
                ..FineOptions::for_prior(level.theta_deg.max(1.0), level.d_m.max(0.05))
            };
            let t = Instant::now();
            let (pose, score) = match calibrate::refine(&frames, &guess, &opts) {
                Ok(r) => (r.cam_from_lidar, r.score),
                Err(e) => {
                    bar.println(format!(
                        "camera {camera}, level {}:{}, seed {seed}: {e}",
                        level.theta_deg, level.d_m
                    ));
                    (guess, f64::NAN)
                }
            };
            let secs = t.elapsed().as_secs_f64();
            let (e0, e) = (pose_error(&guess, &truth), pose_error(&pose, &truth));
            log.write(
                &key,
                &format!(
                    "{:.4},{:.4},{:.4},{:.4},{score:.5},{secs:.2}",
                    e0.rre_geodesic_deg, e0.rte_m, e.rre_geodesic_deg, e.rte_m
                ),
            )?;
            rows.push(Row {
                camera: camera.clone(),
                order,
                level: format!("{} deg, {} m", level.theta_deg, level.d_m),
                frames: frames.len(),
                rre: e.rre_geodesic_deg,
                rte: e.rte_m,
                secs,
            });
            bar.inc(1);
        }
        bar.finish_and_clear();
        if network {
            let t = Instant::now();
            let (guess, _) = network_guess(&args.pipeline, &drive)?;
            let opts =
                FineOptions { seed: 0, ..FineOptions::for_prior(args.prior_deg, args.prior_m) };
            let r = calibrate::refine_from(&data, &calibrate::network_starts(&guess), &opts)?;
            let secs = t.elapsed().as_secs_f64();
            let (e0, e) = (pose_error(&guess, &truth), pose_error(&r.cam_from_lidar, &truth));
            log.write(
                &network_key,
                &format!(
                    "{:.4},{:.4},{:.4},{:.4},{:.5},{secs:.2}",
                    e0.rre_geodesic_deg, e0.rte_m, e.rre_geodesic_deg, e.rte_m, r.score
                ),
            )?;
            rows.push(Row {
                camera: camera.clone(),
                order: usize::MAX,
                level: "network".into(),
                frames: data.len(),
                rre: e.rre_geodesic_deg,
                rte: e.rte_m,
                secs,
            });
        }
    }
    write_summary(&args.out, root, &rows, args.accumulate, &accumulations)?;
    write_error_plot(&args.out.join("errors.png"), &rows)
}

/// `errors.png`: the share of runs below each rotation and translation error, one curve per
/// camera and level, the "within" thresholds dashed.
fn write_error_plot(path: &Path, rows: &[Row]) -> Result<()> {
    use crate::plot::{cdf_figure, x_range, Axis, Series};
    let mut groups: BTreeMap<(usize, String, String), Vec<&Row>> = BTreeMap::new();
    for r in rows {
        groups.entry((r.order, r.level.clone(), r.camera.clone())).or_default().push(r);
    }
    if groups.is_empty() {
        return Ok(());
    }
    let labels: Vec<String> =
        groups.keys().map(|(_, level, camera)| format!("camera {camera}, {level}")).collect();
    let series = |f: fn(&Row) -> f64| -> Vec<Series> {
        groups
            .values()
            .zip(&labels)
            .map(|(rs, label)| Series {
                label,
                values: rs.iter().map(|r| f(r)).filter(|v| v.is_finite()).collect(),
                total: rs.len(),
            })
            .collect()
    };
    let (rre, rte) = (series(|r| r.rre), series(|r| r.rte));
    let rre_axis = Axis {
        name: "RRE",
        unit: "deg",
        label: "rotation error (deg)",
        threshold: 1.0,
        x_max: x_range(&rre, 1.0, 30.0),
    };
    let rte_axis = Axis {
        name: "RTE",
        unit: "m",
        label: "translation error (m)",
        threshold: 0.2,
        x_max: x_range(&rte, 0.2, 3.0),
    };
    let img = cdf_figure(&[(&rre, rre_axis), (&rte, rte_axis)])?;
    crate::output::write_image(path, &img)
}

fn write_summary(
    out: &Path,
    root: &Path,
    rows: &[Row],
    neighbours: u64,
    accumulations: &[serde_json::Value],
) -> Result<()> {
    let mut groups: BTreeMap<(String, usize, String, usize), Vec<&Row>> = BTreeMap::new();
    for r in rows {
        groups.entry((r.camera.clone(), r.order, r.level.clone(), r.frames)).or_default().push(r);
    }
    let mut md = format!("# Calibration benchmark: {}\n\nScan accumulation: {}.\n\n| camera | start | frames | runs | median RRE (deg) | median RTE (m) | within 1 deg and 20 cm | median time (s) |\n|---|---|---|---|---|---|---|---|\n", root.shown(), if neighbours == 0 { "none".to_string() } else { format!("{neighbours} scans each side, scan-to-scan ICP") });
    let mut js = Vec::new();
    for ((camera, _, level, frames), rs) in &groups {
        let mut rre: Vec<f64> = rs.iter().map(|r| r.rre).collect();
        let mut rte: Vec<f64> = rs.iter().map(|r| r.rte).collect();
        let mut secs: Vec<f64> = rs.iter().map(|r| r.secs).collect();
        let within =
            rs.iter().filter(|r| r.rre <= 1.0 && r.rte <= 0.2).count() as f64 / rs.len() as f64;
        let (mr, mt, ms) = (median(&mut rre), median(&mut rte), median(&mut secs));
        md.push_str(&format!(
            "| {camera} | {level} | {frames} | {} | {mr:.3} | {mt:.3} | {:.0} % | {ms:.1} |\n",
            rs.len(),
            within * 100.0
        ));
        js.push(json!({ "camera": camera, "start": level, "frames": frames, "runs": rs.len(), "median_rre_deg": mr, "median_rte_m": mt, "within_1deg_20cm": within, "median_seconds": ms }));
    }
    crate::output::write_file(&out.join("summary.md"), md.as_bytes())?;
    crate::output::write_file(
        &out.join("summary.json"),
        (serde_json::to_string_pretty(&json!({ "root": path_json(root), "accumulate": neighbours, "accumulation": accumulations, "groups": js }))? + "\n")
            .as_bytes(),
    )?;
    crate::output::print(&md)?;
    Ok(())
}
