//! What `vp2p bench` reports: the table (printed and `summary.md`), `summary.json`, and the
//! error-distribution plots; [`write_reports`] writes them all (a run's and a merge's).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use vp2p_core::benchmark::{self, ModelSummary, PairJob, PairRecord, Shard, StageTimes, Status};
use vp2p_core::metrics::{ACC_MAX_RRE_DEG, ACC_MAX_RTE_M};
use vp2p_core::names::Shown;

use crate::output;
use crate::plot::{self, Series};

/// What the run was, for the reports' headings.
pub struct RunInfo<'a> {
    /// How the pairs were registered: the pair protocol, or whole frames.
    pub protocol: benchmark::Protocol,
    pub dataset: &'a str,
    pub source: &'a str,
    pub seed: u64,
    pub cameras: &'a [String],
    pub selected: usize,
    pub threads: usize,
    /// One pair at a time (`--latency`).
    pub latency: bool,
    /// The PnP-RANSAC minimal solver.
    pub solver: &'a str,
    /// The share of a run's pairs this one ran (`--shard K/N`); `None` for a whole run.
    pub shard: Option<Shard>,
}

fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".into()
    }
}

fn pm(mean: f64, std: f64) -> String {
    if mean.is_finite() {
        format!("{mean:.2} +- {std:.2}")
    } else {
        "-".into()
    }
}

/// The failed pairs of one model that share a cause: their messages alike but for the numbers
/// in them (frame names, counts), with the first such pair's message.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FailureCause {
    pub model: String,
    /// `no pose` (the registrar ran and found none) or `error` (the frame, the pair or the
    /// registrar failed).
    pub kind: &'static str,
    pub pairs: usize,
    pub example: String,
}

/// A message with every run of digits as `N`: the cause it names, whatever the frame.
fn cause_key(message: &str) -> String {
    let mut out = String::new();
    for c in message.chars() {
        if c.is_ascii_digit() {
            if !out.ends_with('N') {
                out.push('N');
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The causes of the failed pairs, per model (`selected`: each model's records, in `models`'
/// order), the most frequent first.
pub fn failure_causes(models: &[String], selected: &[Vec<&PairRecord>]) -> Vec<FailureCause> {
    let mut causes = Vec::new();
    for (model, recs) in models.iter().zip(selected) {
        let mut groups: Vec<(String, FailureCause)> = Vec::new();
        for r in recs.iter().filter(|r| r.status != Status::Posed) {
            let kind = if r.status == Status::NoPose { "no pose" } else { "error" };
            let key = format!("{kind}\u{0}{}", cause_key(&r.message));
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, g)) => g.pairs += 1,
                None => groups.push((
                    key,
                    FailureCause {
                        model: model.clone(),
                        kind,
                        pairs: 1,
                        example: r.message.clone(),
                    },
                )),
            }
        }
        groups.sort_by_key(|g| std::cmp::Reverse(g.1.pairs));
        causes.extend(groups.into_iter().map(|(_, g)| g));
    }
    causes
}

/// The tables, as Markdown (which also reads well in a terminal).
pub fn markdown(info: &RunInfo, summaries: &[ModelSummary], causes: &[FailureCause]) -> String {
    let mut s = format!(
        "# vp2p bench: {}, seed {}\n\n{}Frames: {}; cameras {}; {} pairs{}; {} threads{}; PnP-RANSAC with {}.\n\n",
        info.dataset,
        info.seed,
        match info.protocol {
            benchmark::Protocol::Pairs => "",
            benchmark::Protocol::Frames => "Protocol: frames (each frame and camera registered whole, as `vp2p register` registers it, against its ground-truth extrinsic).\n\n",
        },
        info.source,
        info.cameras.join(","),
        info.selected,
        info.shard.map(|s| format!(" (shard {s} of the run)")).unwrap_or_default(),
        info.threads,
        if info.latency { ", one pair at a time (latency)" } else { ", pairs in parallel" },
        info.solver
    );
    s += "| model | pairs | failed | RTE (m) | RRE (deg) | Acc (%) | RTE median (m) | RRE median (deg) | geodesic RRE (deg) | geodesic median (deg) |\n";
    s += "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for m in summaries {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            m.model,
            m.pairs,
            m.failed,
            pm(m.rte_m.mean, m.rte_m.std),
            pm(m.rre_deg.mean, m.rre_deg.std),
            num(100.0 * m.acc, 2),
            num(m.rte_m.median, 2),
            num(m.rre_deg.median, 2),
            pm(m.rre_geodesic_deg.mean, m.rre_geodesic_deg.std),
            num(m.rre_geodesic_deg.median, 2),
        );
    }
    s += &format!(
        "\nRTE and RRE (published form: sum of absolute 'xzy' Euler angles) mean +- std over the pairs with a pose; \
         Acc: share of all pairs with RTE < {ACC_MAX_RTE_M} m and RRE < {ACC_MAX_RRE_DEG} deg; failed: no pose or an error.\n"
    );
    if !causes.is_empty() {
        s += "\nFailed pairs by cause (messages alike but for their numbers; the first such pair's message):\n\n";
        s += "| model | pairs | failure | cause |\n|---|---:|---|---|\n";
        for c in causes {
            s += &format!(
                "| {} | {} | {} | {} |\n",
                c.model,
                c.pairs,
                c.kind,
                c.example.replace('|', "\\|").replace('\n', " ")
            );
        }
    }
    let low: Vec<String> = summaries
        .iter()
        .filter(|m| m.low_support > 0)
        .map(|m| {
            format!(
                "{}: {} of its {} posed pairs, {} of them successes",
                m.model,
                m.low_support,
                m.pairs - m.failed,
                m.low_support_successes
            )
        })
        .collect();
    if !low.is_empty() {
        s += &format!(
            "\nLow support (under {:.0} % of the matches inliers at the pose; `vp2p register` warns: the scene is likely unlike the model's training data): {}.\n",
            100.0 * vp2p_core::support::LOW_SUPPORT_SHARE,
            low.join("; ")
        );
    }
    let missing: usize = summaries.iter().map(|m| m.missing).sum();
    if missing > 0 {
        s += &format!(
            "\n**Incomplete**: {missing} selected pairs have no record yet (`--resume` goes on).\n"
        );
    }
    s += &format!("\nSuccessful pairs only (RTE < {ACC_MAX_RTE_M} m and RRE < {ACC_MAX_RRE_DEG} deg), as some later papers report; not the published figures:\n\n");
    s +=
        "| model | pairs | RTE (m) | RRE (deg) | geodesic RRE (deg) |\n|---|---:|---:|---:|---:|\n";
    for m in summaries {
        match &m.successful_only {
            Some(g) => {
                s += &format!(
                    "| {} | {} | {} | {} | {} |\n",
                    m.model,
                    g.pairs,
                    pm(g.rte_m.mean, g.rte_m.std),
                    pm(g.rre_deg.mean, g.rre_deg.std),
                    pm(g.rre_geodesic_deg.mean, g.rre_geodesic_deg.std)
                )
            }
            None => s += &format!("| {} | 0 | - | - | - |\n", m.model),
        }
    }
    s += match info.protocol {
        benchmark::Protocol::Pairs => "\nMedian time per pair (ms, over the pairs with a pose; `total` = preprocess (the pair protocol) + the registrar's stages, without `load`):\n\n",
        benchmark::Protocol::Frames => "\nMedian time per pair (ms, over the pairs with a pose; `total` = the registrar's stages, its preprocess included, without `load`):\n\n",
    };
    s += &format!(
        "| model | {} |\n|---|{}\n",
        StageTimes::NAMES.join(" | "),
        "---:|".repeat(StageTimes::NAMES.len())
    );
    for m in summaries {
        let t = m.time_ms;
        let cells: Vec<String> =
            [t.load, t.preprocess, t.plan, t.network, t.match_, t.pnp, t.refine, t.total]
                .iter()
                .map(|v| num(*v, 1))
                .collect();
        s += &format!("| {} | {} |\n", m.model, cells.join(" | "));
    }
    s
}

/// `summary.json`: the run, the first model's figures at the top level (so a one-model run
/// reads as `pairs`, `failed`, `rte_m.mean`...), and every model's under `models`.
pub fn summary_json(
    info: &RunInfo,
    summaries: &[ModelSummary],
    causes: &[FailureCause],
) -> Result<Value> {
    let mut top = match summaries.first() {
        Some(first) => serde_json::to_value(first)?,
        None => json!({}),
    };
    let obj = top.as_object_mut().context("a summary is a JSON object")?;
    obj.insert("protocol".into(), json!(info.protocol.name()));
    obj.insert("dataset".into(), json!(info.dataset));
    obj.insert("source".into(), json!(info.source));
    obj.insert("seed".into(), json!(info.seed));
    obj.insert("cameras".into(), json!(info.cameras));
    obj.insert("selected_pairs".into(), json!(info.selected));
    obj.insert("threads".into(), json!(info.threads));
    obj.insert("latency".into(), json!(info.latency));
    obj.insert("solver".into(), json!(info.solver));
    if let Some(shard) = info.shard {
        obj.insert("shard".into(), json!(shard.to_string()));
    }
    obj.insert(
        "notes".into(),
        json!({
            "rte_m / rre_deg / rre_geodesic_deg": "mean, std (population) and median over the pairs with a pose; acc: share of all pairs under `threshold`",
            "acc": format!("share of all pairs with RTE < {ACC_MAX_RTE_M} m and RRE < {ACC_MAX_RRE_DEG} deg (published form)"),
            "failed": "pairs without a pose: no_pose + errors",
            "failure_causes": "the failed pairs grouped by their message (alike but for the numbers in it), per model: kind, pairs, the first such pair's message",
            "low_support": "pairs whose pose has under vp2p_core::support::LOW_SUPPORT_SHARE of the matches as inliers; low_support_successes: how many of those poses are successes",
            "successful_only": "statistics over the successful pairs only; not the published figures",
            "time_ms": "medians per stage over the pairs the registrar ran on; total = preprocess + registrar stages, without load",
        }),
    );
    obj.insert("failure_causes".into(), serde_json::to_value(causes)?);
    obj.insert("models".into(), serde_json::to_value(summaries)?);
    Ok(top)
}

fn file_label(label: &str) -> String {
    label
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .collect()
}

/// Writes `errors_cdf.png` (RTE and RRE, one curve per model) and `errors_hist_<model>.png`
/// per model into `dir`; returns the paths written.
pub fn write_plots(
    dir: &Path,
    models: &[String],
    selected: &[Vec<&PairRecord>],
) -> Result<Vec<PathBuf>> {
    let series = |f: fn(&PairRecord) -> Option<f64>| -> Vec<Series> {
        models
            .iter()
            .zip(selected)
            .map(|(label, recs)| Series {
                label: label.as_str(),
                values: recs.iter().filter_map(|r| f(r)).filter(|v| v.is_finite()).collect(),
                total: recs.len(),
            })
            .collect()
    };
    let rte = series(|r| r.pose_error.map(|e| e.rte_m));
    let rre = series(|r| r.pose_error.map(|e| e.rre_deg));
    let (rte_max, rre_max) =
        (plot::x_range(&rte, ACC_MAX_RTE_M, 20.0), plot::x_range(&rre, ACC_MAX_RRE_DEG, 180.0));
    let rte_axis = || plot::Axis {
        name: "RTE",
        unit: "m",
        label: "RTE (m)",
        threshold: ACC_MAX_RTE_M,
        x_max: rte_max,
    };
    let rre_axis = || plot::Axis {
        name: "RRE",
        unit: "deg",
        label: "RRE (deg, sum of |Euler angles|)",
        threshold: ACC_MAX_RRE_DEG,
        x_max: rre_max,
    };
    let mut written = Vec::new();
    let img = plot::cdf_figure(&[(&rte, rte_axis()), (&rre, rre_axis())])?;
    let path = dir.join("errors_cdf.png");
    crate::output::write_image(&path, &img)?;
    written.push(path);
    for (i, (a, b)) in rte.iter().zip(&rre).enumerate() {
        let img =
            plot::histogram_figure(&[(a, rte_axis()), (b, rre_axis())], plot::model_color(i), 40)?;
        let path = dir.join(format!("errors_hist_{}.png", file_label(a.label)));
        crate::output::write_image(&path, &img)?;
        written.push(path);
    }
    Ok(written)
}

/// When every record of the selection is an error (no pair ran at all: a bad camera, a
/// missing folder...), the one line saying why.
fn all_failed(selected: &[&PairRecord]) -> Option<String> {
    let first = selected.first()?;
    if !selected.iter().all(|r| r.status == Status::Error) {
        return None;
    }
    let n = selected.len();
    Some(if selected.iter().all(|r| r.message == first.message) {
        format!("every pair failed ({n} of {n}), for one cause: {}", first.message)
    } else {
        format!("every pair failed ({n} of {n}); the first error: {}", first.message)
    })
}

/// Writes `summary.json`, `summary.md` and (`plots`) the plots of a run's `records` over its
/// `jobs` into `out`, prints the table and what was done (`ran`) and the files (`written`
/// first); when every pair failed, the error saying why.
// The run's and the merge's one call each, every argument named at the call.
#[allow(clippy::too_many_arguments)]
pub(crate) fn write_reports(
    out: &Path,
    info: &RunInfo,
    records: &[PairRecord],
    jobs: &[PairJob],
    labels: &[String],
    plots: bool,
    mut written: Vec<PathBuf>,
    ran: &str,
) -> Result<()> {
    let summaries = benchmark::summarise(records, jobs, labels);
    let by_key: std::collections::HashMap<_, &PairRecord> =
        records.iter().map(|r| (r.key(), r)).collect();
    let selected: Vec<Vec<&PairRecord>> = labels
        .iter()
        .map(|l| {
            jobs.iter()
                .filter_map(|j| by_key.get(&benchmark::resume::key_of(j, l)).copied())
                .collect()
        })
        .collect();
    let causes = failure_causes(labels, &selected);
    let md = markdown(info, &summaries, &causes);
    let summary_path = out.join("summary.json");
    let summary = summary_json(info, &summaries, &causes)?;
    output::write_file(&summary_path, (serde_json::to_string_pretty(&summary)? + "\n").as_bytes())?;
    output::write_file(&out.join("summary.md"), md.as_bytes())?;
    written.extend([summary_path, out.join("summary.md")]);
    if plots {
        written.extend(write_plots(out, labels, &selected)?);
    }
    let files: Vec<String> = written.iter().map(|p| p.shown().to_string()).collect();
    output::print(&format!("{md}\n{ran}; wrote {}\n", files.join(", ")))?;
    if let Some(why) = all_failed(&selected.concat()) {
        bail!("{why}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failures_are_grouped_by_cause_whatever_their_numbers() {
        let rec = |status, message: &str| PairRecord {
            model: "m".into(),
            sequence: "00".into(),
            frame: "000001".into(),
            camera: "2".into(),
            status,
            pose_error: None,
            inliers: 0,
            correspondences: 0,
            times: Default::default(),
            message: message.into(),
        };
        let recs = [
            rec(Status::NoPose, "no pose found: 3 matches, at least 6 needed"),
            rec(Status::Error, "seq/image_3/000001.png: not found"),
            rec(Status::NoPose, "no pose found: 12 matches, at least 6 needed"),
            rec(Status::Posed, ""),
            rec(Status::Error, "seq/image_3/000002.png: not found"),
            rec(Status::Error, "seq/image_3/000003.png: not found"),
        ];
        let causes = failure_causes(&["m".into()], &[recs.iter().collect()]);
        let counts: Vec<(&str, usize)> = causes.iter().map(|c| (c.kind, c.pairs)).collect();
        assert_eq!(counts, [("error", 3), ("no pose", 2)]);
        assert_eq!(causes[0].example, "seq/image_3/000001.png: not found");
        assert_eq!(cause_key("frame 000042: 3.5 m"), "frame N: N.N m");
    }
}
