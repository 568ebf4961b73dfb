//! Pixel-to-point matching: from descriptors and overlap scores to 2D-3D correspondences.
//!
//! Contract: given pixel descriptors `[T x C]` (one per feature-grid cell, row-major cells) and
//! point descriptors `[N x C]`, both L2-normalised, and their overlap scores:
//! 1. keep pixels and points whose score exceeds `score_threshold` (0.95); when fewer than
//!    `min_kept` (256) pass on a side, that side keeps its `min_kept` highest scores instead;
//! 2. cap them at `max_pixels` (2,800) and `max_points` (8,500): the highest scores by default
//!    ([`Selection::TopScore`], ties to the lower index), or the published truncation
//!    ([`Selection::FirstInOrder`]: the first in raster order / in the points' order);
//! 3. for each kept pixel, the kept point of highest cosine similarity (ties to the lower point
//!    index; the published rule, `dual_softmax: None`) or, by default, of highest dual-softmax
//!    score at temperature 0.1 ([`dual_softmax`]: similarity less half the temperature times the
//!    point's log-sum-exp over the kept pixels, which stops points that resemble many pixels from
//!    drawing them all), optionally only where that pixel is also the point's best (`mutual`).
//!
//! Step 3 is [`argmax_dot`]; the similarity matrix is never stored. Two ways to it:
//! - on CPUs with AMX (Intel Xeon since Sapphire Rapids), [`amx_argmax`]: every similarity
//!   approximated on the tile unit in bfloat16 (split in high and low parts, error below
//!   `1e-4 * |a| * |b|`), the candidates within the error bound of each row's best kept, and
//!   those re-scored by [`exact_dot`]: the result is the exact arg-max of `exact_dot` over all
//!   points, at a fraction of an f32 GEMM's time;
//! - elsewhere (or with `VP2P_NO_AMX=1` in the environment), [`gemm_argmax`]: faer's f32 GEMM
//!   blockwise with a fused row arg-max, the value as the GEMM rounds it.
//!
//! Both run the pixel blocks in parallel (rayon).
//!
//! The pixel coordinate of a match is its cell's centre, `(col + 0.5, row + 0.5)`, on the
//! feature grid (a point projecting anywhere in the cell belongs to it; see the pair protocol).

pub mod amx_argmax;
mod amx_tiles;
pub mod dual_softmax;
pub mod gemm_argmax;

pub use amx_argmax::{amx_available, argmax_dot_amx, exact_dot};
pub use gemm_argmax::argmax_dot_gemm;

use crate::error::{Error, Result};
/// The matcher's settings live with the other options a model's metadata carries (below the
/// network, whose contract holds them).
pub use crate::options::{MatchOptions, Selection};

/// For each row of `a` (`[ta x c]`), the index and value of its largest dot product with the
/// rows of `b` (`[tb x c]`), ties to the lower index: [`argmax_dot_amx`] where the CPU has AMX
/// and `VP2P_NO_AMX` is not set, else [`argmax_dot_gemm`] (module header).
pub fn argmax_dot(a: &[f32], b: &[f32], c: usize) -> (Vec<u32>, Vec<f32>) {
    if amx_in_use() {
        if let Some(r) = argmax_dot_amx(a, b, c) {
            return r;
        }
    }
    argmax_dot_gemm(a, b, c)
}

/// Whether [`argmax_dot`] takes the AMX path: the CPU has it ([`amx_available`]) and
/// `VP2P_NO_AMX` is unset, empty or `0`. Read once per process.
pub fn amx_in_use() -> bool {
    static WANTED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *WANTED.get_or_init(|| {
        std::env::var_os("VP2P_NO_AMX").is_none_or(|v| v.is_empty() || v == "0") && amx_available()
    })
}

/// Correspondences, one entry per kept pixel (that survived the mutual check).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Matches {
    /// Feature-grid coordinates of the cell centres.
    pub pixel_xy: Vec<[f32; 2]>,
    /// Cell indices (`row * grid_width + col`).
    pub pixel_index: Vec<u32>,
    /// Indices of the matched points and their coordinates.
    pub point_index: Vec<u32>,
    pub points: Vec<[f32; 3]>,
    /// Cosine similarity of each match.
    pub similarity: Vec<f32>,
}

impl Matches {
    pub fn len(&self) -> usize {
        self.pixel_index.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pixel_index.is_empty()
    }
}

/// Indices of the kept items.
pub fn select(scores: &[f32], threshold: f32, cap: usize, selection: Selection) -> Vec<u32> {
    let mut kept: Vec<u32> =
        (0..scores.len() as u32).filter(|&i| scores[i as usize] > threshold).collect();
    if kept.len() > cap {
        match selection {
            Selection::FirstInOrder => kept.truncate(cap),
            Selection::TopScore => {
                kept.sort_by(|&a, &b| {
                    scores[b as usize].total_cmp(&scores[a as usize]).then(a.cmp(&b))
                });
                kept.truncate(cap);
                kept.sort_unstable();
            }
        }
    }
    kept
}

fn gather(desc: &[f32], c: usize, idx: &[u32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(idx.len() * c);
    for &i in idx {
        out.extend_from_slice(&desc[i as usize * c..(i as usize + 1) * c]);
    }
    out
}

/// Matches pixels to points. `pixel_desc` is `[T x c]`, `point_desc` `[N x c]`, `points` `[N]`.
#[allow(clippy::too_many_arguments)]
pub fn match_pixels_to_points(
    pixel_desc: &[f32],
    pixel_scores: &[f32],
    grid_width: usize,
    point_desc: &[f32],
    point_scores: &[f32],
    points: &[[f32; 3]],
    c: usize,
    opts: &MatchOptions,
) -> Result<Matches> {
    let (t, n) = (pixel_scores.len(), point_scores.len());
    if c == 0
        || pixel_desc.len() != t * c
        || point_desc.len() != n * c
        || points.len() != n
        || grid_width == 0
        || t % grid_width != 0
    {
        return Err(Error::InvalidInput {
            what: format!(
                "matcher shapes disagree: pixel descriptors {} for {t} x {c}, point descriptors {} for {n} x {c}, {} points, grid width {grid_width}",
                pixel_desc.len(),
                point_desc.len(),
                points.len()
            ),
        });
    }
    let keep = |scores: &[f32], cap: usize| {
        let kept = select(scores, opts.score_threshold, cap, opts.selection);
        if kept.len() >= opts.min_kept.min(cap) {
            kept
        } else {
            select(scores, f32::NEG_INFINITY, opts.min_kept.min(cap), Selection::TopScore)
        }
    };
    let px = keep(pixel_scores, opts.max_pixels);
    let pt = keep(point_scores, opts.max_points);
    if px.is_empty() || pt.is_empty() {
        return Ok(Matches::default());
    }
    let a = gather(pixel_desc, c, &px);
    let b = gather(point_desc, c, &pt);
    let (best, sim) = match opts.dual_softmax {
        Some(tau) if tau > 0.0 && tau.is_finite() => {
            dual_softmax::dual_softmax_argmax(&a, &b, c, tau)
        }
        Some(tau) => {
            return Err(Error::InvalidInput {
                what: format!("dual-softmax temperature {tau}: must be finite and positive"),
            })
        }
        None => argmax_dot(&a, &b, c),
    };
    let back = if opts.mutual { Some(argmax_dot(&b, &a, c).0) } else { None };
    let mut m = Matches::default();
    for (i, (&j, &s)) in best.iter().zip(&sim).enumerate() {
        if let Some(back) = &back {
            if back[j as usize] as usize != i {
                continue;
            }
        }
        let cell = px[i];
        let point = pt[j as usize];
        m.pixel_xy.push([
            (cell as usize % grid_width) as f32 + 0.5,
            (cell as usize / grid_width) as f32 + 0.5,
        ]);
        m.pixel_index.push(cell);
        m.point_index.push(point);
        m.points.push(points[point as usize]);
        m.similarity.push(s);
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// Random unit rows, `[n x c]` (also the AMX path's tests).
    pub(super) fn unit_rows(rng: &mut Rng, n: usize, c: usize) -> Vec<f32> {
        let mut v: Vec<f32> = (0..n * c).map(|_| rng.normal() as f32).collect();
        for row in v.chunks_exact_mut(c) {
            let norm = row.iter().map(|x| x * x).sum::<f32>().sqrt();
            row.iter_mut().for_each(|x| *x /= norm);
        }
        v
    }

    #[test]
    fn argmax_equals_brute_force() {
        let mut rng = Rng::new(1);
        let c = 64;
        let (ta, tb) = (300, 5000); // several pixel blocks and a partial point block
        let a = unit_rows(&mut rng, ta, c);
        let b = unit_rows(&mut rng, tb, c);
        // The GEMM path, and the dispatch (the AMX path where the CPU has it).
        for (idx, val) in [argmax_dot_gemm(&a, &b, c), argmax_dot(&a, &b, c)] {
            for i in 0..ta {
                let dots: Vec<f32> =
                    (0..tb).map(|j| (0..c).map(|k| a[i * c + k] * b[j * c + k]).sum()).collect();
                let (bj, bv) =
                    dots.iter().enumerate().fold((0, f32::NEG_INFINITY), |acc, (j, &d)| {
                        if d > acc.1 {
                            (j, d)
                        } else {
                            acc
                        }
                    });
                assert!((val[i] - bv).abs() < 1e-5);
                if idx[i] as usize != bj {
                    assert!(
                        (dots[idx[i] as usize] - bv).abs() < 1e-5,
                        "only a numerical near-tie may differ"
                    );
                }
            }
        }
    }

    #[test]
    fn selection_modes_and_mutual_check() {
        let scores = [0.99, 0.5, 0.97, 0.999, 0.96];
        assert_eq!(select(&scores, 0.95, 2, Selection::TopScore), vec![0, 3]);
        assert_eq!(select(&scores, 0.95, 2, Selection::FirstInOrder), vec![0, 2]);
        assert_eq!(select(&scores, 0.95, 10, Selection::TopScore), vec![0, 2, 3, 4]);
        // Two pixels both prefer point 0; with the mutual check only the closer one stays.
        let pix = vec![1.0, 0.0, 0.8, 0.6];
        let pts = vec![1.0, 0.0, 0.0, 1.0];
        let xyz = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let ones = [1.0f32; 2];
        // The plain arg-max (dual softmax would give the second pixel point 1).
        let opts = MatchOptions { mutual: false, dual_softmax: None, ..Default::default() };
        let m = match_pixels_to_points(&pix, &ones, 2, &pts, &ones, &xyz, 2, &opts).unwrap();
        let dual = match_pixels_to_points(
            &pix,
            &ones,
            2,
            &pts,
            &ones,
            &xyz,
            2,
            &MatchOptions { mutual: false, ..Default::default() },
        )
        .unwrap();
        assert_eq!(dual.point_index, vec![0, 1]);
        assert_eq!(m.point_index, vec![0, 0]);
        assert_eq!(m.pixel_xy, vec![[0.5, 0.5], [1.5, 0.5]]);
        assert_eq!(m.points[1], [1.0, 2.0, 3.0]);
        let m = match_pixels_to_points(
            &pix,
            &ones,
            2,
            &pts,
            &ones,
            &xyz,
            2,
            &MatchOptions { mutual: true, ..opts },
        )
        .unwrap();
        assert_eq!((m.pixel_index.clone(), m.point_index.clone()), (vec![0], vec![0]));
        assert!(match_pixels_to_points(
            &pix,
            &ones,
            3,
            &pts,
            &ones,
            &xyz,
            2,
            &MatchOptions::default()
        )
        .is_err());
        let published = MatchOptions { min_kept: 0, ..Default::default() };
        let none =
            match_pixels_to_points(&pix, &[0.1, 0.2], 2, &pts, &ones, &xyz, 2, &published).unwrap();
        assert!(none.is_empty());
    }

    #[test]
    fn low_scores_fall_back_to_the_highest_ones() {
        // 6 pixels, 1 above the threshold; min_kept 3: the 3 highest pixels are matched.
        let pix: Vec<f32> = (0..6).flat_map(|i| [1.0f32, i as f32 * 0.1]).collect();
        let pix_scores = [0.2, 0.96, 0.1, 0.5, 0.4, 0.3];
        let pts = vec![1.0, 0.0, 0.0, 1.0];
        let xyz = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let opts = MatchOptions { min_kept: 3, ..Default::default() };
        let m = match_pixels_to_points(&pix, &pix_scores, 3, &pts, &[0.9, 0.99], &xyz, 2, &opts)
            .unwrap();
        assert_eq!(m.pixel_index, vec![1, 3, 4]);
        // Enough above the threshold: the threshold alone decides.
        let m = match_pixels_to_points(
            &pix,
            &pix_scores,
            3,
            &pts,
            &[0.9, 0.99],
            &xyz,
            2,
            &MatchOptions { min_kept: 1, ..opts },
        )
        .unwrap();
        assert_eq!(m.pixel_index, vec![1]);
    }
}
