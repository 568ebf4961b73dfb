//! The fine stage's score: how well a candidate `cam_from_lidar` lays the scans' depth edges
//! on the images' edges, pooled over the frames of a drive.
//!
//! Contract: [`FrameData::new`] prepares a frame once (its image's edge strength, its scan's
//! depth-edge weights; neither depends on the extrinsic). [`Samples::select`] keeps, for one
//! starting guess, the points that the guess puts in front of the camera and inside the image
//! widened by a margin (every edge point, and a seeded subset of the others with a matching
//! sampling weight). [`score`] is the weighted Pearson correlation, over every sample that
//! projects into its image, between a sample's depth-edge weight and the standardised image
//! edge field at its projection: 1 where every depth edge falls on an image edge and nothing
//! else does, about 0 at random; times the share of samples in view over a half (at most 1),
//! so that a pose seeing few samples cannot win by correlating them. It is smooth in the pose (bilinear sampling of a blurred
//! field) and normalised, so that poses which move samples onto textured regions gain nothing
//! unless the samples there are edges too.

use image::RgbImage;
use nalgebra::Point3;

use super::image_edges::{edge_strength, EdgeField};
use super::lidar_edges::{depth_edges, RangeImageOptions};
pub use super::moments::{Moments, Samples};
use crate::cloud::PointCloud;
use crate::geometry::{Intrinsics, Rigid3};
use crate::rng::Rng;

/// One frame, prepared (module header).
#[derive(Clone, Debug)]
pub struct FrameData {
    pub name: String,
    pub intrinsics: Intrinsics,
    /// Texture-damped edge strength, unblurred.
    pub edges: EdgeField,
    /// The scan, LiDAR frame, and each point's depth-edge weight.
    pub points: Vec<[f32; 3]>,
    pub edge_weight: Vec<f32>,
    /// Reflectance, as the scan stores it.
    pub intensity: Vec<f32>,
}

impl FrameData {
    pub fn new(
        name: &str,
        image: &RgbImage,
        intrinsics: &Intrinsics,
        cloud: &PointCloud,
        range_image: &RangeImageOptions,
    ) -> Self {
        Self {
            name: name.to_string(),
            intrinsics: *intrinsics,
            edges: edge_strength(image),
            edge_weight: depth_edges(&cloud.xyz, range_image),
            points: cloud.xyz.clone(),
            intensity: cloud.intensity.clone(),
        }
    }

    /// Points whose depth-edge weight is not 0.
    pub fn num_edge_points(&self) -> usize {
        self.edge_weight.iter().filter(|&&w| w > 0.0).count()
    }
}

/// How samples are chosen around a guess.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleOptions {
    /// The image widened on every side by this share of its size.
    pub view_margin: f64,
    /// Non-edge samples kept: at most this many per edge sample.
    pub background_per_edge: f64,
    /// Points farther than this are not used.
    pub max_range_m: f64,
    /// At most this many edge samples per frame (a seeded subset, weighted to match).
    pub max_edges: usize,
}

impl Default for SampleOptions {
    fn default() -> Self {
        Self { view_margin: 0.35, background_per_edge: 1.0, max_range_m: 80.0, max_edges: 2500 }
    }
}

impl Samples {
    /// Samples of `frame` around `guess` (module header), seeded.
    pub fn select(frame: &FrameData, guess: &Rigid3, opts: &SampleOptions, seed: u64) -> Self {
        let k = &frame.intrinsics;
        let (w, h) = (k.width() as f64, k.height() as f64);
        let (mu, mv) = (opts.view_margin * w, opts.view_margin * h);
        let mut edges = Vec::new();
        let mut background = Vec::new();
        for (i, p) in frame.points.iter().enumerate() {
            let q = guess * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            if !(q.z > 0.5) || q.coords.norm() > opts.max_range_m {
                continue;
            }
            let (u, v) = (k.fx() * q.x / q.z + k.cx(), k.fy() * q.y / q.z + k.cy());
            if u < -mu || u > w + mu || v < -mv || v > h + mv {
                continue;
            }
            if frame.edge_weight[i] > 0.0 {
                edges.push(i);
            } else {
                background.push(i);
            }
        }
        let mut rng = Rng::from_parts(&[&seed.to_le_bytes(), b"calibrate", frame.name.as_bytes()]);
        let keep_edges = edges.len().min(opts.max_edges);
        shuffle_prefix(&mut edges, keep_edges, &mut rng);
        let edge_weight = if keep_edges > 0 { edges.len() as f32 / keep_edges as f32 } else { 0.0 };
        let keep = ((keep_edges as f64 * opts.background_per_edge) as usize).min(background.len());
        shuffle_prefix(&mut background, keep, &mut rng);
        // Each kept sample stands for the points of its kind that were not kept.
        let bg_weight = if keep > 0 { background.len() as f32 / keep as f32 } else { 0.0 };
        let mut s = Samples::default();
        for &i in &edges[..keep_edges] {
            s.push(frame.points[i], frame.edge_weight[i], edge_weight);
        }
        for &i in &background[..keep] {
            s.push(frame.points[i], 0.0, bg_weight);
        }
        s
    }
}

/// Partial Fisher-Yates: the first `k` of `v` become a seeded sample of it.
fn shuffle_prefix(v: &mut [usize], k: usize, rng: &mut Rng) {
    for j in 0..k.min(v.len()) {
        let r = j + rng.below((v.len() - j) as u64) as usize;
        v.swap(j, r);
    }
}

/// Samples at least `min_range_m` from the LiDAR (those whose projection hardly depends on
/// the translation).
pub fn far_samples(s: &Samples, min_range_m: f32) -> Samples {
    let mut out = Samples::default();
    for i in 0..s.len() {
        let p = s.point(i);
        if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] >= min_range_m * min_range_m {
            out.push(p, s.edge[i], s.weight[i]);
        }
    }
    out
}

/// One frame's moments at `cam_from_lidar` against `field` (the frame's blurred edge field;
/// the loop is [`super::score_kernel::moments`]).
pub fn frame_moments(
    samples: &Samples,
    field: &EdgeField,
    k: &Intrinsics,
    cam_from_lidar: &Rigid3,
) -> Moments {
    super::score_kernel::moments(samples, field, k, cam_from_lidar)
}

/// The pooled score at `cam_from_lidar` and each frame's moments (module header). `fields[i]`
/// is frame i's blurred edge field. One thread: one evaluation over 51 frames takes about a
/// millisecond, so callers run evaluations side by side rather than splitting one.
pub fn score(
    samples: &[Samples],
    fields: &[EdgeField],
    intrinsics: &[Intrinsics],
    cam_from_lidar: &Rigid3,
) -> (f64, Vec<Moments>) {
    let per: Vec<Moments> = (0..samples.len())
        .map(|i| frame_moments(&samples[i], &fields[i], &intrinsics[i], cam_from_lidar))
        .collect();
    let mut total = Moments::default();
    for m in &per {
        total.add(m);
    }
    let n: usize = samples.iter().map(Samples::len).sum();
    (total.correlation() * coverage(total.count, n), per)
}

/// The share of the samples in view, as a factor: 1 from half of them up, falling to 0 with
/// none, so that a pose which leaves a handful of samples in view cannot correlate them
/// perfectly and win.
pub fn coverage(in_view: usize, samples: usize) -> f64 {
    if samples == 0 {
        return 0.0;
    }
    (2.0 * in_view as f64 / samples as f64).min(1.0)
}
