//! Calibration: one `cam_from_lidar` for a whole drive.
//!
//! A rig's extrinsic is fixed, so the frames of a drive are pooled:
//! 1. **coarse** ([`coarse`], feature `onnx`): every frame's network matches pooled into one
//!    robust PnP, or a given guess;
//! 2. **fine** ([`refine`], [`refine_from`]): a training-free score of the scans' depth edges
//!    against the images' edges ([`score`]), summed over frames. Two rotation grids over the
//!    prior, scored on far points (which feel the translation least), propose starts: one at
//!    the guess's translation, and a coarser one whose cells each try a few translations
//!    across the prior on a thinned set of the far points (half a metre still moves a point
//!    15 m away by two degrees, so that the first grid alone can miss the truth), its best
//!    cells sharpened by a finer grid around each. Each start then tries a lattice of
//!    translations over the prior; the best go through bounded Nelder-Mead ([`search`]) at
//!    three blurs of the image edge field, several of them to the finest, which chooses.
//!    The box that
//!    bounds the search is the prior widened by half, so that a truth on the prior's edge is
//!    inside it. From a network's estimate, two starts ([`network_starts`]) each go through the
//!    whole search and the one whose result scores higher at the finest blur wins;
//! 3. **report** ([`uncertainty`]): per-axis spread over a bootstrap of the frames, the score's
//!    curvature along each axis, and the axes along which it is too flat to be trusted.
//!
//! The fine stage knows nothing of the network: it stands alone on any rig with a LiDAR whose
//! depth edges the camera sees. [`perturb`] draws the calibration benchmark's starting guesses.
//! [`accumulate`] optionally joins each frame's scan with its neighbours', moved by the
//! LiDAR's own scan-to-scan motion ([`scan_motion`], no calibration used), before the search.

pub mod accumulate;
pub mod calib_file;
#[cfg(feature = "onnx")]
pub mod coarse;
pub mod image_edges;
pub mod lidar_edges;
pub mod moments;
pub mod perturb;
pub mod scan_motion;
pub mod score;
pub mod score_kernel;
pub mod search;
pub mod uncertainty;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};
use image_edges::EdgeField;
use score::{FrameData, Moments, SampleOptions, Samples};
use search::{nelder_mead, pose_at, Bounds, SearchResult, StopRule};

/// One level of the coarse-to-fine search.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Level {
    /// Blur of the image edge field, pixels.
    pub sigma_px: f64,
    /// The simplex's first step: degrees about each axis, metres along each.
    pub step_deg: f64,
    pub step_m: f64,
    pub max_evaluations: usize,
}

/// The fine stage's settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FineOptions {
    /// The prior: how far from the starting guess the truth may lie.
    pub max_rotation_deg: f64,
    pub max_translation_m: f64,
    /// The search box is the prior widened by this factor, so that a truth on the prior's
    /// edge lies inside the box, not on the wall that stops the simplex.
    pub box_margin: f64,
    /// Random starts inside the box at the first level, besides the guess and the grid's.
    pub starts: usize,
    /// The rotation grid at the guess's translation: its step (degrees), the blur both grids
    /// are scored at, the least range of the samples both use (far points feel the
    /// translation least), and how many of its best local maxima become starts.
    pub grid_step_deg: f64,
    pub grid_sigma_px: f64,
    pub grid_min_range_m: f64,
    pub grid_keep: usize,
    /// The joint grid: its rotation step (degrees), the translations each of its cells tries
    /// (this many steps each way along each axis across the prior's translation, inside a
    /// ball), the share of the far samples it uses (every `joint_thin`-th), and how many of
    /// its best local maxima, each sharpened by a grid of `grid_step_deg` two steps each way
    /// around it (its translation held, all far samples), become starts. A step of 0: none.
    pub joint_step_deg: f64,
    pub joint_translation_steps: usize,
    pub joint_thin: usize,
    pub joint_keep: usize,
    /// The translation lattice each kept rotation then tries (the rotation held): this many
    /// steps each way along each axis, spanning the prior's translation, scored on all samples
    /// at the grid's blur; 0 for none.
    pub translation_steps: usize,
    /// The share of the samples the lattice uses: every `translation_thin`-th.
    pub translation_thin: usize,
    /// How many of the first level's best results go on to the second, and how many of each
    /// later level's to the next; the finest level's best is the result.
    pub keep: usize,
    pub keep_fine: usize,
    /// Before each level after the first, every candidate tries the rotations of a small grid
    /// around its own (this half-width and step, degrees; the translation held) at the level's
    /// blur, and starts from the best: a blur moves the score's peak by up to a degree or two,
    /// more than a short simplex travels. A half-width of 0: none.
    pub regrid_deg: f64,
    pub regrid_step_deg: f64,
    pub levels: Vec<Level>,
    #[serde(skip)]
    pub samples: SampleOptions,
    pub seed: u64,
}

impl FineOptions {
    /// The default levels for a prior of `max_rotation_deg` and `max_translation_m`.
    pub fn for_prior(max_rotation_deg: f64, max_translation_m: f64) -> Self {
        let grid_step_deg = (max_rotation_deg / 8.0).clamp(0.5, 1.0);
        let mut levels = Vec::new();
        let (mut step_deg, mut step_m) =
            ((grid_step_deg / 2.0).max(0.3), (max_translation_m / 3.0).max(0.03));
        for (k, sigma_px) in [4.0, 2.0, 1.0].into_iter().enumerate() {
            // The first level polishes many starts briefly; the finer ones one start each.
            levels.push(Level {
                sigma_px,
                step_deg,
                step_m,
                max_evaluations: if k == 0 { 200 } else { 400 },
            });
            step_deg = (step_deg / 2.0).max(0.1);
            step_m = (step_m / 2.0).max(0.01);
        }
        Self {
            max_rotation_deg,
            max_translation_m,
            box_margin: 1.5,
            starts: 0,
            grid_step_deg,
            grid_sigma_px: 4.0,
            grid_min_range_m: 15.0,
            grid_keep: 32,
            joint_step_deg: 2.0 * grid_step_deg,
            joint_translation_steps: 1,
            joint_thin: 3,
            joint_keep: 16,
            translation_steps: (max_translation_m / 0.25).round().clamp(2.0, 4.0) as usize,
            translation_thin: 3,
            keep: 4,
            keep_fine: 2,
            regrid_deg: 1.5,
            regrid_step_deg: 0.5,
            levels,
            samples: SampleOptions::default(),
            seed: 0,
        }
    }

    fn check(&self) -> Result<()> {
        let ok = self.max_rotation_deg.is_finite()
            && self.max_rotation_deg > 0.0
            && self.max_rotation_deg <= 90.0
            && self.max_translation_m.is_finite()
            && self.max_translation_m > 0.0
            && self.max_translation_m <= 10.0
            && self.box_margin >= 1.0
            && self.box_margin <= 4.0
            && !self.levels.is_empty()
            && self.keep >= 1
            && self.keep_fine >= 1
            && self.translation_thin >= 1
            && (self.grid_step_deg == 0.0
                || self.joint_step_deg == 0.0
                || (self.joint_step_deg >= self.grid_step_deg
                    && self.joint_thin >= 1
                    && (1..=3).contains(&self.joint_translation_steps)))
            && (0.0..=10.0).contains(&self.regrid_deg)
            && (self.regrid_deg == 0.0 || self.regrid_step_deg >= 0.05)
            && self.levels.iter().all(|l| {
                l.sigma_px >= 0.0
                    && l.sigma_px <= 200.0
                    && l.step_deg > 0.0
                    && l.step_m > 0.0
                    && l.max_evaluations > 0
            });
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidInput {
                what: format!(
                    "calibration search: a prior of {} deg and {} m (each in (0, 90] deg and (0, 10] m) with {} levels",
                    self.max_rotation_deg,
                    self.max_translation_m,
                    self.levels.len()
                ),
            })
        }
    }
}

impl Default for FineOptions {
    fn default() -> Self {
        Self::for_prior(10.0, 0.5)
    }
}

/// One frame's part of the result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameScore {
    pub name: String,
    /// The frame's own correlation at the initial guess and at the result.
    pub initial_score: f64,
    pub score: f64,
    /// Samples (edge and others) that project into the image at the result.
    pub samples_in_view: usize,
    pub edge_samples: usize,
}

/// What one level did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LevelReport {
    /// `rotation grid`, `translation lattice` or `simplex`.
    pub stage: &'static str,
    pub sigma_px: f64,
    pub score: f64,
    pub evaluations: usize,
    /// Wall time of the level, seconds.
    pub time_s: f64,
}

/// The fine stage's result.
#[derive(Clone, Debug, PartialEq)]
pub struct FineResult {
    pub cam_from_lidar: Rigid3,
    /// The starting guess whose box the result lies in, its index among the starts given, and
    /// each start's result's score at the finest level (NaN for one whose samples missed the
    /// images).
    pub initial: Rigid3,
    pub start_index: usize,
    pub start_scores: Vec<f64>,
    /// Pooled score at the finest level, at the initial guess and at the result.
    pub initial_score: f64,
    pub score: f64,
    pub frames: Vec<FrameScore>,
    pub levels: Vec<LevelReport>,
    pub evaluations: usize,
}

/// The frames' samples around one guess.
pub fn select_samples(
    frames: &[FrameData],
    guess: &Rigid3,
    opts: &SampleOptions,
    seed: u64,
) -> Vec<Samples> {
    use rayon::prelude::*;
    frames.par_iter().map(|f| Samples::select(f, guess, opts, seed)).collect()
}

/// Each frame's edge field at blur `sigma_px`.
pub fn blurred_fields(frames: &[FrameData], sigma_px: f64) -> Vec<EdgeField> {
    use rayon::prelude::*;
    frames.par_iter().map(|f| f.edges.blurred(sigma_px)).collect()
}

/// Offsets of a cube lattice inside a ball: `n` steps of `step` each way along each axis,
/// those within `n + 0.5` steps of the origin (the origin included).
fn ball_lattice(n: usize, step: f64) -> Vec<[f64; 3]> {
    let n = n as i64;
    (-n..=n)
        .flat_map(|i| (-n..=n).flat_map(move |j| (-n..=n).map(move |k| [i, j, k])))
        .filter(|c| ((c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) as f64).sqrt() <= n as f64 + 0.5)
        .map(|c| [c[0] as f64 * step, c[1] as f64 * step, c[2] as f64 * step])
        .collect()
}

/// A rotation grid (module header): every rotation offset of `step_deg` inside the prior,
/// each at every offset of `translations`, scored on the far samples `far`; the best `keep`
/// cells that are local maxima of the grid (by their best translation), best first, each
/// with its best translation; and the evaluations made.
#[allow(clippy::too_many_arguments)]
fn rotation_grid(
    fields: &[EdgeField],
    far: &[Samples],
    intrinsics: &[Intrinsics],
    initial: &Rigid3,
    max_rotation_deg: f64,
    step_deg: f64,
    translations: &[[f64; 3]],
    keep: usize,
) -> (Vec<([f64; 6], f64)>, usize) {
    use rayon::prelude::*;
    let g = step_deg;
    // Cells up to half a step beyond the prior, so that a truth on its edge has a cell beside it.
    let reach = max_rotation_deg + g / 2.0;
    let n = (reach / g).floor() as i64;
    let side = (2 * n + 1) as usize;
    let cells: Vec<[i64; 3]> = (-n..=n)
        .flat_map(|i| (-n..=n).flat_map(move |j| (-n..=n).map(move |k| [i, j, k])))
        .filter(|c| ((c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) as f64).sqrt() * g <= reach)
        .collect();
    let best: Vec<([f64; 6], f64)> = cells
        .par_iter()
        .map(|c| {
            translations
                .iter()
                .map(|t| {
                    let x = [c[0] as f64 * g, c[1] as f64 * g, c[2] as f64 * g, t[0], t[1], t[2]];
                    (x, score::score(far, fields, intrinsics, &pose_at(initial, &x)).0)
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .expect("the lattice holds the origin")
        })
        .collect();
    let mut grid = vec![f64::NEG_INFINITY; side * side * side];
    let at = |c: &[i64; 3]| {
        ((c[0] + n) as usize * side + (c[1] + n) as usize) * side + (c[2] + n) as usize
    };
    for (c, b) in cells.iter().zip(&best) {
        grid[at(c)] = b.1;
    }
    let mut maxima: Vec<([f64; 6], f64)> = cells
        .iter()
        .zip(&best)
        .filter(|(c, b)| {
            (-1..=1).all(|di| {
                (-1..=1).all(|dj| {
                    (-1..=1).all(|dk| {
                        let d = [c[0] + di, c[1] + dj, c[2] + dk];
                        d.iter().any(|x| x.abs() > n) || grid[at(&d)] <= b.1
                    })
                })
            })
        })
        .map(|(_, b)| *b)
        .collect();
    maxima.sort_by(|a, b| b.1.total_cmp(&a.1));
    maxima.truncate(keep);
    (maxima, cells.len() * translations.len())
}

/// The translation lattice (field doc of `translation_steps`) for each of `cells`: each cell's
/// best translation, and the evaluations made.
fn translation_grid(
    fields: &[EdgeField],
    samples: &[Samples],
    intrinsics: &[Intrinsics],
    initial: &Rigid3,
    cells: &[([f64; 6], f64)],
    opts: &FineOptions,
) -> (Vec<([f64; 6], f64)>, usize) {
    use rayon::prelude::*;
    let step = opts.max_translation_m / opts.translation_steps as f64;
    let offsets = ball_lattice(opts.translation_steps, step);
    let thinned: Vec<Samples> = samples.iter().map(|s| s.every(opts.translation_thin)).collect();
    let moved = cells
        .par_iter()
        .map(|(x, _)| {
            offsets
                .iter()
                .map(|t| {
                    let y = [x[0], x[1], x[2], t[0], t[1], t[2]];
                    let v = score::score(&thinned, fields, intrinsics, &pose_at(initial, &y)).0;
                    (y, v)
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .expect("the lattice holds the origin")
        })
        .collect();
    (moved, cells.len() * offsets.len())
}

/// The local rotation grid of half-width `half_width_deg` and step `step_deg` (a ball) around
/// each of `candidates`, the translation held: each one's best cell inside `bounds` (itself
/// included) with its score, and the evaluations made.
fn local_rotation_grid(
    f: &(dyn Fn(&[f64; 6]) -> f64 + Sync),
    candidates: &[[f64; 6]],
    bounds: &Bounds,
    half_width_deg: f64,
    step_deg: f64,
) -> (Vec<([f64; 6], f64)>, usize) {
    use rayon::prelude::*;
    let g = step_deg;
    let n = (half_width_deg / g).floor() as i64;
    let cells: Vec<[f64; 3]> = (-n..=n)
        .flat_map(|i| (-n..=n).flat_map(move |j| (-n..=n).map(move |k| [i, j, k])))
        .filter(|c| ((c[0] * c[0] + c[1] * c[1] + c[2] * c[2]) as f64).sqrt() <= n as f64 + 1e-9)
        .map(|c| [c[0] as f64 * g, c[1] as f64 * g, c[2] as f64 * g])
        .collect();
    let moved = candidates
        .iter()
        .map(|x| {
            cells
                .par_iter()
                .map(|r| {
                    let y = [x[0] + r[0], x[1] + r[1], x[2] + r[2], x[3], x[4], x[5]];
                    (y, if bounds.contains(&y) { f(&y) } else { f64::NEG_INFINITY })
                })
                .reduce_with(|a, b| if b.1 > a.1 || (b.1 == a.1 && b.0 < a.0) { b } else { a })
                .unwrap_or((*x, f64::NEG_INFINITY))
        })
        .collect();
    (moved, candidates.len() * cells.len())
}

/// The search box: the prior widened by [`FineOptions::box_margin`].
fn search_bounds(opts: &FineOptions) -> Bounds {
    Bounds {
        max_rotation_deg: opts.max_rotation_deg * opts.box_margin,
        max_translation_m: opts.max_translation_m * opts.box_margin,
    }
}

/// One starting guess, taken through the grids: its samples and the candidates that the
/// levels then polish, with what the grids cost.
struct Start {
    initial: Rigid3,
    samples: Vec<Samples>,
    candidates: Vec<[f64; 6]>,
    levels: Vec<LevelReport>,
    evaluations: usize,
}

fn start_from(
    frames: &[FrameData],
    grid_fields: &[EdgeField],
    intrinsics: &[Intrinsics],
    initial: &Rigid3,
    opts: &FineOptions,
) -> Result<Start> {
    let samples = select_samples(frames, initial, &opts.samples, opts.seed);
    let edge_samples: usize =
        samples.iter().map(|s| s.edge.len() - s.edge.iter().filter(|&&e| e == 0.0).count()).sum();
    if edge_samples < 50 {
        return Err(Error::InvalidInput {
            what: format!(
                "calibration: only {edge_samples} depth-edge points fall in the cameras' view at the starting guess (at least 50 needed): the scans and images do not overlap, or the scans hold no depth edges"
            ),
        });
    }
    let mut rng = crate::rng::Rng::from_parts(&[&opts.seed.to_le_bytes(), b"calibrate", b"starts"]);
    let mut candidates: Vec<[f64; 6]> = vec![[0.0; 6]];
    for _ in 0..opts.starts {
        let (a, b) =
            (opts.max_rotation_deg * rng.uniform(), opts.max_translation_m * rng.uniform());
        candidates.push(perturb::random_offset(&mut rng, a, b));
    }
    let mut levels = Vec::new();
    let mut evaluations = 0;
    if opts.grid_step_deg > 0.0 {
        let clock = std::time::Instant::now();
        let far: Vec<Samples> =
            samples.iter().map(|s| score::far_samples(s, opts.grid_min_range_m as f32)).collect();
        let g = opts.grid_step_deg;
        let (mut cells, evals) = rotation_grid(
            grid_fields,
            &far,
            intrinsics,
            initial,
            opts.max_rotation_deg,
            g,
            &[[0.0; 3]],
            opts.grid_keep,
        );
        evaluations += evals;
        levels.push(LevelReport {
            stage: "rotation grid",
            sigma_px: opts.grid_sigma_px,
            score: cells.first().map_or(f64::NAN, |c| c.1),
            evaluations: evals,
            time_s: clock.elapsed().as_secs_f64(),
        });
        if opts.joint_step_deg > 0.0 {
            let clock = std::time::Instant::now();
            let thinned: Vec<Samples> = far.iter().map(|s| s.every(opts.joint_thin)).collect();
            let n = opts.joint_translation_steps;
            let translations = ball_lattice(n, opts.max_translation_m / n as f64);
            let (joint, mut evals) = rotation_grid(
                grid_fields,
                &thinned,
                intrinsics,
                initial,
                opts.max_rotation_deg,
                opts.joint_step_deg,
                &translations,
                opts.joint_keep,
            );
            let f =
                |x: &[f64; 6]| score::score(&far, grid_fields, intrinsics, &pose_at(initial, x)).0;
            let starts: Vec<[f64; 6]> = joint.iter().map(|c| c.0).collect();
            let (sharpened, sharpen_evals) =
                local_rotation_grid(&f, &starts, &search_bounds(opts), 2.0 * g, g);
            evals += sharpen_evals;
            evaluations += evals;
            levels.push(LevelReport {
                stage: "joint grid",
                sigma_px: opts.grid_sigma_px,
                score: sharpened.iter().map(|c| c.1).fold(f64::NEG_INFINITY, f64::max),
                evaluations: evals,
                time_s: clock.elapsed().as_secs_f64(),
            });
            cells.extend(sharpened);
        }
        let cells = if opts.translation_steps > 0 {
            let clock = std::time::Instant::now();
            let (moved, evals) =
                translation_grid(grid_fields, &samples, intrinsics, initial, &cells, opts);
            evaluations += evals;
            levels.push(LevelReport {
                stage: "translation lattice",
                sigma_px: opts.grid_sigma_px,
                score: moved.iter().map(|c| c.1).fold(f64::NEG_INFINITY, f64::max),
                evaluations: evals,
                time_s: clock.elapsed().as_secs_f64(),
            });
            moved
        } else {
            cells
        };
        candidates.extend(cells.iter().map(|c| c.0));
    }
    Ok(Start { initial: *initial, samples, candidates, levels, evaluations })
}

/// One start's candidates, polished through the levels.
struct Polished {
    initial: Rigid3,
    samples: Vec<Samples>,
    /// The result's offset from `initial`, and its score at the finest level.
    best: [f64; 6],
    score: f64,
    levels: Vec<LevelReport>,
    evaluations: usize,
}

/// The levels of the coarse-to-fine search (module header) from one start's candidates;
/// `fields_of(li)` gives level `li`'s edge fields.
fn polish<'a>(
    start: Start,
    fields_of: &dyn Fn(usize) -> &'a [EdgeField],
    intrinsics: &[Intrinsics],
    bounds: &Bounds,
    opts: &FineOptions,
) -> Polished {
    let Start { initial, samples, mut candidates, mut levels, mut evaluations, .. } = start;
    let bounds = *bounds;
    let initial = &initial;
    let fields_of_next = |li: usize| (li + 1 < opts.levels.len()).then(|| fields_of(li + 1));
    for (li, level) in opts.levels.iter().enumerate() {
        let clock = std::time::Instant::now();
        let fields = fields_of(li);
        let f = |x: &[f64; 6]| score::score(&samples, fields, intrinsics, &pose_at(initial, x)).0;
        let step = [
            level.step_deg,
            level.step_deg,
            level.step_deg,
            level.step_m,
            level.step_m,
            level.step_m,
        ];
        if li > 0 && opts.regrid_deg > 0.0 {
            let (moved, evals) = local_rotation_grid(
                &f,
                &candidates,
                &bounds,
                opts.regrid_deg,
                opts.regrid_step_deg,
            );
            evaluations += evals;
            candidates = moved.into_iter().map(|m| m.0).collect();
        }
        let stop = StopRule {
            max_evaluations: level.max_evaluations,
            f_tolerance: 1e-7,
            x_tolerance: 0.02,
        };
        let mut results: Vec<SearchResult> = {
            use rayon::prelude::*;
            candidates
                .par_iter()
                .map(|c| nelder_mead(&mut { f }, *c, step, &bounds, &stop))
                .collect()
        };
        evaluations += results.iter().map(|r| r.evaluations).sum::<usize>();
        results.sort_by(|a, b| b.value.partial_cmp(&a.value).unwrap_or(std::cmp::Ordering::Equal));
        let keep = match li {
            0 => opts.keep,
            _ if li + 1 < opts.levels.len() => opts.keep_fine,
            _ => 1,
        };
        // Which go on is judged at the next level's blur: a blur's false maxima outscore the
        // truth's basin at that blur more often than at the finer one (module header).
        let mut ranked: Vec<([f64; 6], f64)> = match fields_of_next(li) {
            Some(next) => results
                .iter()
                .map(|r| {
                    let v = score::score(&samples, next, intrinsics, &pose_at(initial, &r.x)).0;
                    (r.x, v)
                })
                .collect(),
            None => results.iter().map(|r| (r.x, r.value)).collect(),
        };
        ranked.sort_by(|a, b| b.1.total_cmp(&a.1));
        candidates = ranked.iter().take(keep).map(|r| r.0).collect();
        levels.push(LevelReport {
            stage: "simplex",
            sigma_px: level.sigma_px,
            score: results[0].value,
            evaluations: results.iter().map(|r| r.evaluations).sum(),
            time_s: clock.elapsed().as_secs_f64(),
        });
    }
    let best = candidates[0];
    let score = score::score(
        &samples,
        fields_of(opts.levels.len() - 1),
        intrinsics,
        &pose_at(initial, &best),
    )
    .0;
    Polished { initial: *initial, samples, best, score, levels, evaluations }
}

/// The starts that a network's estimate gives the fine stage: the estimate itself, and its
/// rotation with the LiDAR at the camera's centre. A network's translation is its weakest
/// part (on a day it never saw, the pooled estimate of KITTI odometry 04 was 0.7 deg but
/// 1.4 m off, along the optical axis), while a rig's sensors sit within a prior's reach of
/// each other; their results' scores choose between the two ([`refine_from`]).
pub fn network_starts(estimate: &Rigid3) -> [Rigid3; 2] {
    let mut together = *estimate;
    together.translation.vector = nalgebra::Vector3::zeros();
    [*estimate, together]
}

/// The fine stage: maximises the pooled score over `frames` from `initial` (module header).
pub fn refine(frames: &[FrameData], initial: &Rigid3, opts: &FineOptions) -> Result<FineResult> {
    refine_from(frames, std::slice::from_ref(initial), opts)
}

/// The fine stage from several starting guesses: each goes through the grids and the levels
/// (its box, its samples), and the one whose result scores best at the finest level wins; the
/// result says which ([`FineResult::start_index`]). A start whose samples miss the images is
/// skipped while another remains.
pub fn refine_from(
    frames: &[FrameData],
    starts: &[Rigid3],
    opts: &FineOptions,
) -> Result<FineResult> {
    opts.check()?;
    if frames.is_empty() {
        return Err(Error::InvalidInput { what: "calibration: no frames".into() });
    }
    if starts.is_empty() {
        return Err(Error::InvalidInput { what: "calibration: no starting guess".into() });
    }
    let intrinsics: Vec<Intrinsics> = frames.iter().map(|f| f.intrinsics).collect();
    let bounds = search_bounds(opts);
    let mut tried: Vec<(usize, Start)> = Vec::new();
    let mut first_error = None;
    let mut start_scores = Vec::new();
    let grid_fields = blurred_fields(frames, opts.grid_sigma_px);
    for (i, s) in starts.iter().enumerate() {
        match start_from(frames, &grid_fields, &intrinsics, s, opts) {
            Ok(st) => {
                start_scores.push(f64::NAN);
                tried.push((i, st));
            }
            Err(e) => {
                start_scores.push(f64::NAN);
                first_error.get_or_insert(e);
            }
        }
    }
    if tried.is_empty() {
        return Err(first_error.expect("every start failed with an error"));
    }
    // Each level's edge fields (the grids' where the blur is the same).
    let blurred: Vec<Option<Vec<EdgeField>>> = opts
        .levels
        .iter()
        .map(|l| (l.sigma_px != opts.grid_sigma_px).then(|| blurred_fields(frames, l.sigma_px)))
        .collect();
    let fields_of = |li: usize| blurred[li].as_deref().unwrap_or(&grid_fields);
    let mut polished: Vec<(usize, Polished)> = Vec::new();
    for (i, st) in tried {
        let p = polish(st, &fields_of, &intrinsics, &bounds, opts);
        start_scores[i] = p.score;
        polished.push((i, p));
    }
    let evaluations: usize = polished.iter().map(|(_, p)| p.evaluations).sum();
    let (start_index, chosen) = polished
        .into_iter()
        .max_by(|a, b| a.1.score.total_cmp(&b.1.score))
        .expect("at least one start was tried");
    let Polished { initial, samples, best, levels, .. } = chosen;
    let initial = &initial;
    let cam_from_lidar = pose_at(initial, &best);
    let finest = fields_of(opts.levels.len() - 1);
    let (initial_score, initial_per) = score::score(&samples, finest, &intrinsics, initial);
    let (final_score, final_per) = score::score(&samples, finest, &intrinsics, &cam_from_lidar);
    let frame_scores = frames
        .iter()
        .zip(&samples)
        .zip(initial_per.iter().zip(&final_per))
        .map(|((f, s), (a, b)): ((&FrameData, &Samples), (&Moments, &Moments))| FrameScore {
            name: f.name.clone(),
            initial_score: a.correlation(),
            score: b.correlation(),
            samples_in_view: b.count,
            edge_samples: s.edge.iter().filter(|&&e| e > 0.0).count(),
        })
        .collect();
    Ok(FineResult {
        cam_from_lidar,
        initial: *initial,
        start_index,
        start_scores,
        initial_score,
        score: final_score,
        frames: frame_scores,
        levels,
        evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ball_lattice_holds_the_origin_and_its_ball_only() {
        let one = ball_lattice(1, 0.5);
        assert_eq!(one.len(), 19, "the cube's 27 less its 8 corners");
        assert!(one.contains(&[0.0, 0.0, 0.0]));
        let two = ball_lattice(2, 0.25);
        assert_eq!(two.len(), 81);
        for t in &two {
            let r = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
            assert!(r <= 0.25 * 2.5 + 1e-12, "{t:?}");
        }
    }

    #[test]
    fn a_joint_grid_finer_than_the_grid_or_without_translations_is_refused() {
        let mut o = FineOptions::for_prior(10.0, 0.5);
        assert!(o.check().is_ok());
        o.joint_step_deg = o.grid_step_deg / 2.0;
        assert!(o.check().is_err());
        o.joint_step_deg = 0.0;
        assert!(o.check().is_ok(), "no joint grid");
        o.joint_step_deg = 2.0 * o.grid_step_deg;
        o.joint_translation_steps = 0;
        assert!(o.check().is_err());
    }
}
