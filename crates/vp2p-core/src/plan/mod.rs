//! The geometry plan: every index structure the network needs, built once in Rust and handed,
//! as the same named flat arrays, to the ONNX model and to the trainer.
//!
//! [`build_plan`] takes the pair's points (the `[N x 3]` the network sees) and [`PlanOptions`]
//! (defaults: PROTOCOL.md's network sizes) and returns a [`GeometryPlan`]. Its
//! [`GeometryPlan::arrays`] lists every array by name, shape and type; the ONNX model's plan
//! inputs carry exactly these names. Indices are i64, weights f32, everything row-major.
//!
//! # Spec (plan version 1)
//!
//! `N` points; `V_l` voxels at level `l` (`l = 0..levels`, voxel size `voxel_size_m * 2^l`);
//! `M1`, `M2` set-abstraction centres; `K1`, `K2` group sizes; `A` attention neighbours.
//! "sentinel `X`" means the index `X` (one past the end) stands for "none": the graph appends
//! one zero row to the gathered features.
//!
//! | name | shape | type | meaning |
//! |---|---|---|---|
//! | `v{l}_point_index` | `[N]` | i64 | voxel of each point at level `l` |
//! | `v{l}_point_order` | `[N]` | i64 | points sorted by voxel (stable) |
//! | `v{l}_segment_offsets` | `[V_l + 1]` | i64 | voxel `v`'s points are `point_order[offsets[v]..offsets[v+1]]`; a scatter-mean is a gather, a cumulative sum and a difference |
//! | `v{l}_neighbors` | `[V_l x 27]` | i64 | the 3x3x3 submanifold neighbours, offset `k = (dx+1)*9 + (dy+1)*3 + (dz+1)`, sentinel `V_l` |
//! | `v{l}_kmap_in`, `v{l}_kmap_out` | `[P_l]` | i64 | kernel map: the existing `(in, out)` neighbour pairs, sorted by offset then `out` |
//! | `v{l}_kmap_offsets` | `[28]` | i64 | offset `k`'s pairs are `kmap_offsets[k]..kmap_offsets[k+1]` |
//! | `down{l}_parent` | `[V_l]` | i64 | voxel of level `l+1` holding each voxel of level `l` (down and up steps) |
//! | `down{l}_slot` | `[V_l]` | i64 | child slot `(x&1)*4 + (y&1)*2 + (z&1)` of each voxel of level `l` |
//! | `down{l}_children` | `[V_{l+1} x 8]` | i64 | the level-`l` voxel in each slot, sentinel `V_l` |
//! | `v{l}_trilinear_index` | `[N x 8]` | i64 | the 8 voxel corners around each point (levels in `trilinear_levels`), sentinel `V_l` |
//! | `v{l}_trilinear_weight` | `[N x 8]` | f32 | their trilinear weights, missing corners 0, rows summing to 1 |
//! | `sa1_centers` | `[M1]` | i64 | farthest-point samples of the `N` points |
//! | `sa1_groups` | `[M1 x K1]` | i64 | each centre's `K1` nearest points within `sa1_radius_m` (padded with the nearest) |
//! | `attn1_knn` | `[M1 x A]` | i64 | each centre's `A` nearest centres (itself first) |
//! | `sa2_centers` | `[M2]` | i64 | farthest-point samples of the `M1` centres (indices into `sa1_centers`' order) |
//! | `sa2_groups` | `[M2 x K2]` | i64 | each SA2 centre's `K2` nearest SA1 centres within `sa2_radius_m` |
//! | `attn2_knn` | `[M2 x A]` | i64 | each SA2 centre's `A` nearest SA2 centres |
//! | `fp2_index`, `fp2_weight` | `[M1 x 3]` | i64, f32 | 3 nearest SA2 centres of each SA1 centre, inverse-distance weights |
//! | `fp1_index`, `fp1_weight` | `[N x 3]` | i64, f32 | 3 nearest SA1 centres of each point, inverse-distance weights |
//!
//! Set abstraction 3 groups all `M2` centres and needs no index. The coordinates themselves are
//! not plan arrays: the network takes the points (`[N x 3]`) as an input of its own.

pub mod fps;
pub mod grid_knn;
pub mod grouping;
pub mod sparse_levels;
mod trilinear;
/// The voxel keys the plan sorts by ([`crate::voxel_key`], shared with the pair protocol's
/// voxel downsampling).
pub use crate::voxel_key;

use std::borrow::Cow;

use rayon::prelude::*;

pub use sparse_levels::{neighbor_offset, DownStep, SparseLevel};

use crate::error::{Error, Result};

/// The version of the plan's layout; models record the version they were exported with.
pub const PLAN_VERSION: u32 = 1;

/// Sizes of the plan. Defaults: the published network (PROTOCOL.md).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlanOptions {
    /// Finest voxel size (5 cm).
    pub voxel_size_m: f32,
    /// Number of levels: the finest plus one per down stage (5: four down stages).
    pub levels: usize,
    /// Levels whose trilinear point-voxel weights the network fuses (SPVCNN: 0, 2, 4).
    pub trilinear_levels: Vec<usize>,
    /// Set abstraction 1: centres, group size, radius (1024, 64, 20 m).
    pub sa1_centers: usize,
    pub sa1_neighbors: usize,
    pub sa1_radius_m: f32,
    /// Set abstraction 2 (256, 32, 40 m).
    pub sa2_centers: usize,
    pub sa2_neighbors: usize,
    pub sa2_radius_m: f32,
    /// Neighbours of the self-attention blocks (16).
    pub attention_neighbors: usize,
}

/// Bounds of [`PlanOptions::check`]: far beyond any network's sizes, small enough that nothing
/// sized by them (level tables, voxel sizes `voxel_size_m * 2^l`, sample and group arrays)
/// can exhaust memory or overflow.
pub const MAX_PLAN_LEVELS: usize = 16;
pub const MAX_PLAN_CENTERS: usize = 1 << 16;
pub const MAX_PLAN_NEIGHBORS: usize = 1 << 10;

impl PlanOptions {
    /// Refuses options outside their bounds (a model's metadata or a config may say anything):
    /// levels in 1..=[`MAX_PLAN_LEVELS`], trilinear levels among them, centres in
    /// 1..=[`MAX_PLAN_CENTERS`], neighbours in 1..=[`MAX_PLAN_NEIGHBORS`], voxel size and radii
    /// finite and positive.
    pub fn check(&self) -> Result<()> {
        let bad = |what: String| Err(Error::InvalidInput { what: format!("plan options: {what}") });
        if !(self.voxel_size_m.is_finite() && self.voxel_size_m > 0.0 && self.voxel_size_m <= 100.0)
        {
            return bad(format!("voxel size {} m must be in (0, 100]", self.voxel_size_m));
        }
        if !(1..=MAX_PLAN_LEVELS).contains(&self.levels) {
            return bad(format!("levels {} must be in 1..={MAX_PLAN_LEVELS}", self.levels));
        }
        if self.trilinear_levels.len() > MAX_PLAN_LEVELS {
            return bad(format!(
                "{} trilinear levels: at most {MAX_PLAN_LEVELS}",
                self.trilinear_levels.len()
            ));
        }
        if let Some(l) = self.trilinear_levels.iter().find(|&&l| l >= self.levels) {
            return bad(format!("trilinear level {l} does not exist ({} levels)", self.levels));
        }
        for (name, v) in [("sa1_centers", self.sa1_centers), ("sa2_centers", self.sa2_centers)] {
            if !(1..=MAX_PLAN_CENTERS).contains(&v) {
                return bad(format!("{name} {v} must be in 1..={MAX_PLAN_CENTERS}"));
            }
        }
        for (name, v) in [
            ("sa1_neighbors", self.sa1_neighbors),
            ("sa2_neighbors", self.sa2_neighbors),
            ("attention_neighbors", self.attention_neighbors),
        ] {
            if !(1..=MAX_PLAN_NEIGHBORS).contains(&v) {
                return bad(format!("{name} {v} must be in 1..={MAX_PLAN_NEIGHBORS}"));
            }
        }
        for (name, v) in [("sa1_radius_m", self.sa1_radius_m), ("sa2_radius_m", self.sa2_radius_m)]
        {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} {v} must be finite and positive"));
            }
        }
        Ok(())
    }
}

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            voxel_size_m: 0.05,
            levels: 5,
            trilinear_levels: vec![0, 2, 4],
            sa1_centers: 1024,
            sa1_neighbors: 64,
            sa1_radius_m: 20.0,
            sa2_centers: 256,
            sa2_neighbors: 32,
            sa2_radius_m: 40.0,
            attention_neighbors: 16,
        }
    }
}

/// Per-level point assignment and scatter-mean segments.
#[derive(Clone, Debug, PartialEq)]
pub struct PointVoxels {
    pub point_index: Vec<i64>,
    pub point_order: Vec<i64>,
    pub segment_offsets: Vec<i64>,
}

/// Trilinear weights of one level.
#[derive(Clone, Debug, PartialEq)]
pub struct Trilinear {
    pub level: usize,
    pub index: Vec<i64>,
    pub weight: Vec<f32>,
}

/// The plan of one cloud. See the module docs for the meaning of each array.
#[derive(Clone, Debug, PartialEq)]
pub struct GeometryPlan {
    pub version: u32,
    pub num_points: usize,
    pub levels: Vec<SparseLevel>,
    pub point_voxels: Vec<PointVoxels>,
    pub down: Vec<DownStep>,
    pub trilinear: Vec<Trilinear>,
    pub sa1_centers: Vec<i64>,
    pub sa1_groups: Vec<i64>,
    pub attn1_knn: Vec<i64>,
    pub sa2_centers: Vec<i64>,
    pub sa2_groups: Vec<i64>,
    pub attn2_knn: Vec<i64>,
    pub fp2_index: Vec<i64>,
    pub fp2_weight: Vec<f32>,
    pub fp1_index: Vec<i64>,
    pub fp1_weight: Vec<f32>,
}

/// The data of one named plan array.
#[derive(Clone, Debug, PartialEq)]
pub enum ArrayData<'a> {
    I64(Cow<'a, [i64]>),
    F32(Cow<'a, [f32]>),
}

/// One named plan array: what the ONNX model's input of that name receives.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanArray<'a> {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: ArrayData<'a>,
}

/// Counting sort of points by voxel: the order and the segment offsets.
fn segments(point_index: &[i64], num_voxels: usize) -> (Vec<i64>, Vec<i64>) {
    let mut offsets = vec![0i64; num_voxels + 1];
    for &v in point_index {
        offsets[v as usize + 1] += 1;
    }
    for v in 0..num_voxels {
        offsets[v + 1] += offsets[v];
    }
    let mut cursor = offsets.clone();
    let mut order = vec![0i64; point_index.len()];
    for (i, &v) in point_index.iter().enumerate() {
        order[cursor[v as usize] as usize] = i as i64;
        cursor[v as usize] += 1;
    }
    (order, offsets)
}

/// Wall-clock milliseconds of the plan's stages. The voxel stages and the point stages run
/// side by side (two rayon tasks), so `total` is less than the sum. `voxel_levels` is the whole
/// voxel part (every level built side by side, trilinear weights included); `trilinear` is the
/// time spent in trilinear weights, summed over the fused levels.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PlanTimings {
    pub voxel_levels: f64,
    pub trilinear: f64,
    pub fps: f64,
    pub groups: f64,
    pub three_nn: f64,
    pub total: f64,
}

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Builds the plan of `points` (finite, in metres).
pub fn build_plan(points: &[[f32; 3]], opts: &PlanOptions) -> Result<GeometryPlan> {
    build_plan_timed(points, opts).map(|(plan, _)| plan)
}

/// [`build_plan`], with the time each stage took.
pub fn build_plan_timed(
    points: &[[f32; 3]],
    opts: &PlanOptions,
) -> Result<(GeometryPlan, PlanTimings)> {
    let start = std::time::Instant::now();
    let bad = |what: String| Err(Error::InvalidInput { what });
    if points.is_empty() {
        return bad("the plan needs at least one point".into());
    }
    opts.check()?;
    if let Some((i, p)) = points.iter().enumerate().find(|(_, p)| {
        p.iter().any(|c| {
            !c.is_finite() || (c / opts.voxel_size_m).abs() >= (voxel_key::MAX_COORD - 1) as f32
        })
    }) {
        return bad(format!(
            "point {i} {p:?} is not finite or too far for {} m voxels",
            opts.voxel_size_m
        ));
    }

    let mut timings = PlanTimings::default();
    let (tv, tp) = (&mut timings.clone(), &mut timings.clone());
    let (voxel_part, point_part) =
        rayon::join(|| build_voxel_part(points, opts, tv), || build_point_part(points, opts, tp));
    let (levels, point_voxels, down, trilinear) = voxel_part;
    let (sa1_centers, sa1_groups, attn1_knn, sa2_centers, sa2_groups, attn2_knn, fp2, fp1) =
        point_part;
    timings = PlanTimings {
        voxel_levels: tv.voxel_levels,
        trilinear: tv.trilinear,
        fps: tp.fps,
        groups: tp.groups,
        three_nn: tp.three_nn,
        total: ms_since(start),
    };
    let plan = GeometryPlan {
        version: PLAN_VERSION,
        num_points: points.len(),
        levels,
        point_voxels,
        down,
        trilinear,
        sa1_centers,
        sa1_groups,
        attn1_knn,
        sa2_centers,
        sa2_groups,
        attn2_knn,
        fp2_index: fp2.0,
        fp2_weight: fp2.1,
        fp1_index: fp1.0,
        fp1_weight: fp1.1,
    };
    Ok((plan, timings))
}

type VoxelPart = (Vec<SparseLevel>, Vec<PointVoxels>, Vec<DownStep>, Vec<Trilinear>);

fn build_voxel_part(
    points: &[[f32; 3]],
    opts: &PlanOptions,
    timings: &mut PlanTimings,
) -> VoxelPart {
    let t = std::time::Instant::now();
    // Level 0: the points' voxel keys, sorted and made distinct.
    let keys: Vec<u64> = points
        .iter()
        .map(|p| voxel_key::pack(voxel_key::voxel_of(p, opts.voxel_size_m)).expect("range checked"))
        .collect();
    let (keys, point_index) = voxel_key::sorted_unique(&keys);
    // Every level's keys and down step first (a short chain), then the levels themselves, the
    // costly part, side by side.
    let mut level_keys = vec![keys];
    let mut down = Vec::new();
    let mut point_indices = vec![point_index];
    for _ in 1..opts.levels {
        let (coarse, step) = sparse_levels::coarsen(level_keys.last().unwrap());
        let pi: Vec<i64> =
            point_indices.last().unwrap().iter().map(|&v| step.parent[v as usize]).collect();
        point_indices.push(pi);
        down.push(step);
        level_keys.push(coarse);
    }
    // Per level, one task: its neighbour table and kernel maps, its scatter-mean segments and,
    // for a fused level, its trilinear weights.
    type Weights = (Vec<i64>, Vec<f32>);
    let built: Vec<(SparseLevel, PointVoxels, Option<Weights>, f64)> = level_keys
        .par_iter()
        .zip(point_indices)
        .enumerate()
        .map(|(l, (keys, point_index))| {
            let level = sparse_levels::build_level(keys, opts.voxel_size_m * (1u32 << l) as f32);
            let (point_order, segment_offsets) = segments(&point_index, keys.len());
            let t = std::time::Instant::now();
            let weights = opts
                .trilinear_levels
                .contains(&l)
                .then(|| trilinear::trilinear_weights(points, &level, &point_index));
            let trilinear_ms = if weights.is_some() { ms_since(t) } else { 0.0 };
            (
                level,
                PointVoxels { point_index, point_order, segment_offsets },
                weights,
                trilinear_ms,
            )
        })
        .collect();
    let (mut levels, mut point_voxels, mut weights) = (Vec::new(), Vec::new(), Vec::new());
    for (level, pv, w, ms) in built {
        levels.push(level);
        point_voxels.push(pv);
        weights.push(w);
        timings.trilinear += ms;
    }
    // In the order of `trilinear_levels` (a level listed twice gets a copy).
    let mut trilinear: Vec<Trilinear> = Vec::with_capacity(opts.trilinear_levels.len());
    for &l in &opts.trilinear_levels {
        let (index, weight) = match weights[l].take() {
            Some(w) => w,
            None => trilinear
                .iter()
                .find(|t| t.level == l)
                .map(|t| (t.index.clone(), t.weight.clone()))
                .expect("computed once"),
        };
        trilinear.push(Trilinear { level: l, index, weight });
    }
    timings.voxel_levels = ms_since(t);
    (levels, point_voxels, down, trilinear)
}

type PointPart = (
    Vec<i64>,
    Vec<i64>,
    Vec<i64>,
    Vec<i64>,
    Vec<i64>,
    Vec<i64>,
    (Vec<i64>, Vec<f32>),
    (Vec<i64>, Vec<f32>),
);

fn build_point_part(
    points: &[[f32; 3]],
    opts: &PlanOptions,
    timings: &mut PlanTimings,
) -> PointPart {
    let t = std::time::Instant::now();
    let c1 = fps::farthest_point_sampling(points, opts.sa1_centers);
    let p1: Vec<[f32; 3]> = c1.iter().map(|&i| points[i]).collect();
    let c2 = fps::farthest_point_sampling(&p1, opts.sa2_centers);
    let p2: Vec<[f32; 3]> = c2.iter().map(|&i| p1[i]).collect();
    timings.fps = ms_since(t);
    let t = std::time::Instant::now();
    let ((sa1_groups, attn1), (sa2_groups, attn2)) = rayon::join(
        || {
            (
                grouping::knn_groups(points, &p1, opts.sa1_neighbors, opts.sa1_radius_m),
                grouping::knn_groups(&p1, &p1, opts.attention_neighbors, f32::INFINITY),
            )
        },
        || {
            (
                grouping::knn_groups(&p1, &p2, opts.sa2_neighbors, opts.sa2_radius_m),
                grouping::knn_groups(&p2, &p2, opts.attention_neighbors, f32::INFINITY),
            )
        },
    );
    timings.groups = ms_since(t);
    let t = std::time::Instant::now();
    let (fp2, fp1) =
        rayon::join(|| grouping::three_nn(&p2, &p1), || grouping::three_nn(&p1, points));
    timings.three_nn = ms_since(t);
    let to_i64 = |v: Vec<usize>| v.into_iter().map(|i| i as i64).collect::<Vec<_>>();
    (to_i64(c1), sa1_groups, attn1, to_i64(c2), sa2_groups, attn2, fp2, fp1)
}

impl GeometryPlan {
    /// Every plan array, by name, in a fixed order (the ONNX model's plan inputs).
    pub fn arrays(&self) -> Vec<PlanArray<'_>> {
        fn int<'a>(name: String, shape: Vec<usize>, d: &'a [i64]) -> PlanArray<'a> {
            PlanArray { name, shape, data: ArrayData::I64(Cow::Borrowed(d)) }
        }
        fn float<'a>(name: String, shape: Vec<usize>, d: &'a [f32]) -> PlanArray<'a> {
            PlanArray { name, shape, data: ArrayData::F32(Cow::Borrowed(d)) }
        }
        let n = self.num_points;
        let mut out = Vec::new();
        for (l, (lvl, pv)) in self.levels.iter().zip(&self.point_voxels).enumerate() {
            let v = lvl.len();
            out.push(int(format!("v{l}_point_index"), vec![n], &pv.point_index));
            out.push(int(format!("v{l}_point_order"), vec![n], &pv.point_order));
            out.push(int(format!("v{l}_segment_offsets"), vec![v + 1], &pv.segment_offsets));
            out.push(int(format!("v{l}_neighbors"), vec![v, 27], &lvl.neighbors));
            out.push(int(format!("v{l}_kmap_in"), vec![lvl.kmap_in.len()], &lvl.kmap_in));
            out.push(int(format!("v{l}_kmap_out"), vec![lvl.kmap_out.len()], &lvl.kmap_out));
            out.push(int(format!("v{l}_kmap_offsets"), vec![28], &lvl.kmap_offsets));
        }
        for (l, d) in self.down.iter().enumerate() {
            out.push(int(format!("down{l}_parent"), vec![d.parent.len()], &d.parent));
            out.push(int(format!("down{l}_slot"), vec![d.slot.len()], &d.slot));
            out.push(int(format!("down{l}_children"), vec![d.children.len() / 8, 8], &d.children));
        }
        for t in &self.trilinear {
            out.push(int(format!("v{}_trilinear_index", t.level), vec![n, 8], &t.index));
            out.push(float(format!("v{}_trilinear_weight", t.level), vec![n, 8], &t.weight));
        }
        let (m1, m2) = (self.sa1_centers.len(), self.sa2_centers.len());
        let cols = |d: &[i64], r: usize| d.len().checked_div(r).unwrap_or(0);
        out.push(int("sa1_centers".into(), vec![m1], &self.sa1_centers));
        out.push(int("sa1_groups".into(), vec![m1, cols(&self.sa1_groups, m1)], &self.sa1_groups));
        out.push(int("attn1_knn".into(), vec![m1, cols(&self.attn1_knn, m1)], &self.attn1_knn));
        out.push(int("sa2_centers".into(), vec![m2], &self.sa2_centers));
        out.push(int("sa2_groups".into(), vec![m2, cols(&self.sa2_groups, m2)], &self.sa2_groups));
        out.push(int("attn2_knn".into(), vec![m2, cols(&self.attn2_knn, m2)], &self.attn2_knn));
        out.push(int("fp2_index".into(), vec![m1, 3], &self.fp2_index));
        out.push(float("fp2_weight".into(), vec![m1, 3], &self.fp2_weight));
        out.push(int("fp1_index".into(), vec![n, 3], &self.fp1_index));
        out.push(float("fp1_weight".into(), vec![n, 3], &self.fp1_weight));
        out
    }

    /// The names of [`GeometryPlan::arrays`] for a plan built with `opts`, without building one.
    pub fn array_names(opts: &PlanOptions) -> Vec<String> {
        let mut names = Vec::new();
        for l in 0..opts.levels {
            for s in [
                "point_index",
                "point_order",
                "segment_offsets",
                "neighbors",
                "kmap_in",
                "kmap_out",
                "kmap_offsets",
            ] {
                names.push(format!("v{l}_{s}"));
            }
        }
        for l in 0..opts.levels.saturating_sub(1) {
            for s in ["parent", "slot", "children"] {
                names.push(format!("down{l}_{s}"));
            }
        }
        for l in &opts.trilinear_levels {
            names.push(format!("v{l}_trilinear_index"));
            names.push(format!("v{l}_trilinear_weight"));
        }
        for s in [
            "sa1_centers",
            "sa1_groups",
            "attn1_knn",
            "sa2_centers",
            "sa2_groups",
            "attn2_knn",
            "fp2_index",
            "fp2_weight",
            "fp1_index",
            "fp1_weight",
        ] {
            names.push(s.into());
        }
        names
    }
}

/// Builds the plans of several clouds in parallel (one per pair of a batch).
pub fn build_plans(clouds: &[&[[f32; 3]]], opts: &PlanOptions) -> Result<Vec<GeometryPlan>> {
    clouds.par_iter().map(|c| build_plan(c, opts)).collect()
}

#[cfg(test)]
mod tests;
