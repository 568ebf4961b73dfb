//! How sure the fine stage is: the score's curvature along each axis at the result, the axes
//! along which it is too flat to be trusted, and a per-axis spread over a bootstrap of frames.
//!
//! Contract: [`curvature`] takes central second differences of the pooled score at the result
//! along each of the six offset axes of [`super::search`] (steps of [`PROBE_DEG`] and
//! [`PROBE_M`]) and reports the score lost one step away (`drop`). An axis is flat when its
//! drop is under [`FLAT_SHARE`] of the median drop of the other axes of its kind (rotation or
//! translation) and under [`FLAT_DROP`] in absolute terms: the data do not fix it, and its
//! value is the guess's, not a measurement. [`bootstrap`] re-runs the finest level from the
//! result on `rounds` resamples of the frames (with replacement, seeded) and returns each
//! axis's standard deviation of the results: degrees and metres.

use serde::Serialize;

use super::image_edges::EdgeField;
use super::score::{score, FrameData, Samples};
use super::search::{nelder_mead, pose_at, Bounds, StopRule};
use crate::geometry::{Intrinsics, Rigid3};
use crate::rng::Rng;

/// The curvature probe's steps.
pub const PROBE_DEG: f64 = 0.5;
pub const PROBE_M: f64 = 0.05;
/// Flatness thresholds (module header).
pub const FLAT_SHARE: f64 = 0.2;
pub const FLAT_DROP: f64 = 2e-3;

/// The six axes' names, in offset order.
pub const AXES: [&str; 6] = ["rot_x_deg", "rot_y_deg", "rot_z_deg", "t_x_m", "t_y_m", "t_z_m"];

/// The score along one axis.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AxisCurvature {
    pub axis: &'static str,
    /// Score lost one probe step away (mean of both sides).
    pub drop: f64,
    pub flat: bool,
}

/// Curvature along each axis at `result` (module header).
pub fn curvature(
    samples: &[Samples],
    fields: &[EdgeField],
    intrinsics: &[Intrinsics],
    result: &Rigid3,
) -> Vec<AxisCurvature> {
    let at = |x: &[f64; 6]| score(samples, fields, intrinsics, &pose_at(result, x)).0;
    let f0 = at(&[0.0; 6]);
    let drops: Vec<f64> = (0..6)
        .map(|a| {
            let mut x = [0.0; 6];
            x[a] = if a < 3 { PROBE_DEG } else { PROBE_M };
            let plus = at(&x);
            x[a] = -x[a];
            let minus = at(&x);
            f0 - 0.5 * (plus + minus)
        })
        .collect();
    (0..6)
        .map(|a| {
            let kind = if a < 3 { 0..3 } else { 3..6 };
            let mut others: Vec<f64> = kind.filter(|&b| b != a).map(|b| drops[b]).collect();
            others.sort_by(|x, y| x.partial_cmp(y).unwrap_or(std::cmp::Ordering::Equal));
            let median = others.iter().sum::<f64>() / others.len() as f64;
            AxisCurvature {
                axis: AXES[a],
                drop: drops[a],
                flat: drops[a] < FLAT_DROP && drops[a] < FLAT_SHARE * median.max(0.0)
                    || drops[a] <= 0.0,
            }
        })
        .collect()
}

/// Per-axis standard deviations over `rounds` bootstrap resamples of the frames (module
/// header), and the rounds' offsets from `result`.
#[allow(clippy::too_many_arguments)]
pub fn bootstrap(
    frames: &[FrameData],
    samples: &[Samples],
    fields: &[EdgeField],
    result: &Rigid3,
    step_deg: f64,
    step_m: f64,
    rounds: usize,
    seed: u64,
) -> ([f64; 6], Vec<[f64; 6]>) {
    let n = frames.len();
    let mut rng = Rng::from_parts(&[&seed.to_le_bytes(), b"calibrate", b"bootstrap"]);
    let bounds = Bounds { max_rotation_deg: 5.0, max_translation_m: 0.5 };
    let stop = StopRule { max_evaluations: 300, f_tolerance: 1e-7, x_tolerance: 0.02 };
    // The rounds' frames drawn in order (so the draws do not depend on threads), then the
    // rounds run side by side.
    let picks: Vec<Vec<usize>> =
        (0..rounds).map(|_| (0..n).map(|_| rng.below(n as u64) as usize).collect()).collect();
    let offsets: Vec<[f64; 6]> = {
        use rayon::prelude::*;
        picks
            .par_iter()
            .map(|pick| {
                let s: Vec<Samples> = pick.iter().map(|&i| samples[i].clone()).collect();
                let f: Vec<EdgeField> = pick.iter().map(|&i| fields[i].clone()).collect();
                let k: Vec<Intrinsics> = pick.iter().map(|&i| frames[i].intrinsics).collect();
                let mut obj = |x: &[f64; 6]| score(&s, &f, &k, &pose_at(result, x)).0;
                nelder_mead(
                    &mut obj,
                    [0.0; 6],
                    [step_deg, step_deg, step_deg, step_m, step_m, step_m],
                    &bounds,
                    &stop,
                )
                .x
            })
            .collect()
    };
    let mut std = [0.0; 6];
    if offsets.len() >= 2 {
        for (a, s) in std.iter_mut().enumerate() {
            let mean = offsets.iter().map(|o| o[a]).sum::<f64>() / offsets.len() as f64;
            *s = (offsets.iter().map(|o| (o[a] - mean).powi(2)).sum::<f64>()
                / (offsets.len() - 1) as f64)
                .sqrt();
        }
    }
    (std, offsets)
}
