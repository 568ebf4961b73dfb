//! `vp2p calibrate --bench`: the calibration benchmark.
//!
//! Protocol (seeded): for each camera, each level `(theta, d)` of `--levels`, each seed
//! `0..--seeds` and each frame count of `--frame-counts`, the starting guess is the layout's
//! own calibration turned by `theta` about a random axis (uniform on the sphere) and moved by
//! `d` in a random direction (`vp2p_core::calibrate::perturb`); the frames are the drive's
//! first N of a seeded shuffle (all of them for `all`); the prior is the level (the search box
//! is the prior times `FineOptions::box_margin`, 1.5).
//! The result's geodesic rotation error (RRE) and translation error (RTE) against the layout's
//! calibration are recorded, one CSV row per run, streamed; `--network` adds one row per camera
//! started from the network's pooled matches (no guess). `summary.json` and `summary.md` give,
//! per camera, level and frame count, the median RRE and RTE, the share within 1 deg and
//! 20 cm, and the median time. `--accumulate K` merges K neighbouring scans on each side into
//! each frame of the drive (`vp2p_core::calibrate::accumulate`) before the frames are drawn,
//! so a frame alone (`each`) carries its neighbours too.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::json;
use vp2p_core::calibrate::{self, perturb, FineOptions};
use vp2p_core::metrics::pose_error;
use vp2p_core::names::{path_json, Shown};
use vp2p_core::rng::Rng;

use crate::cmd_calibrate::{network_guess, CalibrateArgs, Drive};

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

pub fn run(args: &CalibrateArgs) -> Result<()> {
    let b = &args.bench;
    let root = args.root.as_deref().context("--bench needs --root (a dataset folder)")?;
    let levels = parse_levels(&b.levels)?;
    let counts = parse_counts(&b.frame_counts)?;
    let cameras: Vec<String> = match (&b.cameras, &args.camera) {
        (Some(c), _) => {
            c.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect()
        }
        (None, Some(c)) => vec![c.clone()],
        (None, None) => {
            vec![vp2p_core::io::Dataset::open(root)?.kind.default_camera().to_string()]
        }
    };
    let mut seen = std::collections::BTreeSet::new();
    if let Some(c) = cameras.iter().find(|c| !seen.insert(c.as_str())) {
        bail!("--cameras: camera {c} is given twice");
    }
    crate::cmd_calibrate::create_out(&args.out, args.force)?;
    let csv_path = args.out.join("results.csv");
    let mut csv = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&csv_path)
        .with_context(|| format!("{}: cannot create", csv_path.shown()))?;
    writeln!(csv, "camera,level_deg,level_m,seed,frames,start_rre_deg,start_rte_m,rre_deg,rte_m,score,seconds")?;
    let mut rows = Vec::new();
    let mut accumulations = Vec::new();
    for camera in &cameras {
        let drive = Drive::load(
            root,
            args.sequence.as_deref(),
            Some(camera),
            args.frames.as_deref(),
            args.every as usize,
        )?;
        let Some(truth) = drive.layout_extrinsic() else {
            bail!(
                "{}: the layout holds no single extrinsic for camera {camera} to benchmark against",
                root.shown()
            )
        };
        let (data, accumulation, accumulate_s) =
            crate::cmd_calibrate::accumulated(drive.prepare(), args.accumulate as usize);
        eline!("camera {camera}: {} ({accumulate_s:.1} s)", accumulation.text());
        accumulations
            .push(json!({ "camera": camera, "seconds": accumulate_s, "report": accumulation }));
        let runs_of = |c: &Count| if *c == Count::Each { data.len() } else { b.seeds as usize };
        let total: usize = counts.iter().map(|c| runs_of(c) * levels.len()).sum();
        let bar =
            crate::cmd_calibrate::progress(total, &format!("calibrate bench, camera {camera}"));
        for &count in &counts {
            for (order, level) in levels.iter().enumerate() {
                for seed in 0..runs_of(&count) as u64 {
                    let subset = match count {
                        Count::All => frame_subset(data.len(), None, seed),
                        Count::First(n) => frame_subset(data.len(), Some(n), seed),
                        Count::Each => vec![seed as usize],
                    };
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
                    writeln!(
                        csv,
                        "{camera},{},{},{seed},{},{:.4},{:.4},{:.4},{:.4},{:.5},{:.2}",
                        level.theta_deg,
                        level.d_m,
                        frames.len(),
                        e0.rre_geodesic_deg,
                        e0.rte_m,
                        e.rre_geodesic_deg,
                        e.rte_m,
                        score,
                        secs
                    )?;
                    csv.flush()?;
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
            }
        }
        bar.finish_and_clear();
        if b.network {
            let t = Instant::now();
            let (guess, _) = network_guess(&args.pipeline, &drive)?;
            let opts =
                FineOptions { seed: 0, ..FineOptions::for_prior(args.prior_deg, args.prior_m) };
            let r = calibrate::refine_from(&data, &calibrate::network_starts(&guess), &opts)?;
            let secs = t.elapsed().as_secs_f64();
            let (e0, e) = (pose_error(&guess, &truth), pose_error(&r.cam_from_lidar, &truth));
            writeln!(
                csv,
                "{camera},network,network,0,{},{:.4},{:.4},{:.4},{:.4},{:.5},{:.2}",
                data.len(),
                e0.rre_geodesic_deg,
                e0.rte_m,
                e.rre_geodesic_deg,
                e.rte_m,
                r.score,
                secs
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
    write_summary(&args.out, root, &rows, args.accumulate, &accumulations)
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
