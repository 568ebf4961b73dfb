//! Scan accumulation: each frame's scan joined by its neighbours' scans, brought into its
//! LiDAR frame by the LiDAR's own motion ([`scan_motion`]), for a denser view of the near
//! structure that pins the translation down.
//!
//! Contract: [`accumulate`] takes (and gives back) a drive's prepared frames in their order (each frame's
//! depth-edge weights computed on its own scan, [`FrameData::new`]) and, for `neighbours` =
//! k > 0, appends to frame i the points (with their own scan's edge weights and intensities)
//! of every frame j within k of i that a chain of registered consecutive pairs reaches, moved
//! by `lidar_i_from_lidar_j`; points of frame j nearer than `min_range_m` to its own sensor
//! (the vehicle) and non-finite points are left out. A failed pair stops the chains that
//! cross it, so a frame between failures keeps fewer neighbours or none; the report says how
//! many scans each frame merged and which pairs failed. With k = 0 the frames come back
//! unchanged and no registration runs. No camera and no calibration is used: the camera's
//! extrinsic is what the calibration looks for.

use rayon::prelude::*;
use serde::Serialize;

use super::scan_motion::{drive_motions, neighbours_of, IcpOptions, PairMotion};
use super::score::FrameData;

/// The accumulation's settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AccumulateOptions {
    /// Neighbouring scans on each side (0: each frame's own scan).
    pub neighbours: usize,
    /// A neighbour's points nearer than this to its own sensor are left out.
    pub min_range_m: f32,
    pub icp: IcpOptions,
}

impl AccumulateOptions {
    pub fn new(neighbours: usize) -> Self {
        Self { neighbours, min_range_m: 3.0, icp: IcpOptions::default() }
    }
}

/// One failed pair.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairFailure {
    /// The two frames' names, in order.
    pub frames: [String; 2],
    pub reason: String,
}

/// One frame's accumulation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameAccumulation {
    pub name: String,
    /// Scans merged, its own included.
    pub scans: usize,
    pub points: usize,
}

/// What [`accumulate`] did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AccumulationReport {
    /// `none` or `scan-to-scan ICP`.
    pub source: String,
    pub neighbours: usize,
    /// Consecutive pairs registered, and those that failed.
    pub pairs: usize,
    pub failures: Vec<PairFailure>,
    /// Over the registered pairs: the median motion, metres, the median iterations and the
    /// median share of points that agree.
    pub median_motion_m: f64,
    pub median_iterations: f64,
    pub median_inlier_share: f64,
    pub frames: Vec<FrameAccumulation>,
    pub settings: AccumulateOptions,
}

impl AccumulationReport {
    /// One line for a summary.
    pub fn text(&self) -> String {
        if self.neighbours == 0 {
            return "accumulation: none (each frame's own scan)".into();
        }
        let mut scans: Vec<usize> = self.frames.iter().map(|f| f.scans).collect();
        scans.sort_unstable();
        let median = scans.get(scans.len() / 2).copied().unwrap_or(0);
        format!(
            "accumulation: {} neighbours each side by {}; {} pairs, {} failed; scans per frame {}..{} (median {median}); median motion {:.2} m",
            self.neighbours,
            self.source,
            self.pairs,
            self.failures.len(),
            scans.first().copied().unwrap_or(0),
            scans.last().copied().unwrap_or(0),
            self.median_motion_m
        )
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The frames, accumulated (module header).
pub fn accumulate(
    frames: Vec<FrameData>,
    opts: &AccumulateOptions,
) -> (Vec<FrameData>, AccumulationReport) {
    let k = opts.neighbours;
    let own = |f: &FrameData| FrameAccumulation {
        name: f.name.clone(),
        scans: 1,
        points: f.points.len(),
    };
    if k == 0 || frames.len() < 2 {
        let report = AccumulationReport {
            source: if k == 0 { "none".into() } else { "scan-to-scan ICP".into() },
            neighbours: k,
            pairs: 0,
            failures: Vec::new(),
            median_motion_m: f64::NAN,
            median_iterations: f64::NAN,
            median_inlier_share: f64::NAN,
            frames: frames.iter().map(own).collect(),
            settings: opts.clone(),
        };
        return (frames, report);
    }
    let scans: Vec<&[[f32; 3]]> = frames.iter().map(|f| f.points.as_slice()).collect();
    let pairs: Vec<PairMotion> = drive_motions(&scans, &opts.icp);
    let r0 = opts.min_range_m * opts.min_range_m;
    let out: Vec<FrameData> = (0..frames.len())
        .into_par_iter()
        .map(|i| {
            let mut f = frames[i].clone();
            for (j, i_from_j) in neighbours_of(&pairs, i, k) {
                let g = &frames[j];
                let h = i_from_j.to_homogeneous();
                let m: [f32; 12] = std::array::from_fn(|e| h[(e / 4, e % 4)] as f32);
                for (idx, p) in g.points.iter().enumerate() {
                    let r2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
                    if !(r2 >= r0 && r2.is_finite()) {
                        continue;
                    }
                    f.points.push(std::array::from_fn(|r| {
                        m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3]
                    }));
                    f.edge_weight.push(g.edge_weight[idx]);
                    f.intensity.push(g.intensity.get(idx).copied().unwrap_or(0.0));
                }
            }
            f
        })
        .collect();
    let report_frames = (0..frames.len())
        .map(|i| FrameAccumulation {
            name: frames[i].name.clone(),
            scans: 1 + neighbours_of(&pairs, i, k).len(),
            points: out[i].points.len(),
        })
        .collect();
    let ok: Vec<_> = pairs.iter().filter_map(|p| p.motion.as_ref().ok()).collect();
    let failures = pairs
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            p.motion.as_ref().err().map(|e| PairFailure {
                frames: [frames[i].name.clone(), frames[i + 1].name.clone()],
                reason: e.to_string(),
            })
        })
        .collect();
    let report = AccumulationReport {
        source: "scan-to-scan ICP".into(),
        neighbours: k,
        pairs: pairs.len(),
        failures,
        median_motion_m: median(
            ok.iter().map(|r| r.target_from_source.translation.vector.norm()).collect(),
        ),
        median_iterations: median(ok.iter().map(|r| r.iterations as f64).collect()),
        median_inlier_share: median(ok.iter().map(|r| r.inlier_share).collect()),
        frames: report_frames,
        settings: opts.clone(),
    };
    (out, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::image_edges::edge_strength;
    use crate::geometry::Intrinsics;

    fn frame(name: &str, shift: f32) -> FrameData {
        let image =
            image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([(x * 4) as u8, (y * 5) as u8, 0]));
        let points: Vec<[f32; 3]> = (0..2000)
            .map(|i| [5.0 + (i % 50) as f32 * 0.3 + shift, (i / 50) as f32 * 0.3 - 6.0, -1.0])
            .collect();
        FrameData {
            name: name.into(),
            intrinsics: Intrinsics::new(50.0, 50.0, 32.0, 24.0, 64, 48).unwrap(),
            edges: edge_strength(&image),
            edge_weight: (0..points.len()).map(|i| (i % 7) as f32 * 0.1).collect(),
            intensity: vec![0.5; points.len()],
            points,
        }
    }

    #[test]
    fn no_neighbours_is_each_frames_own_scan() {
        let frames: Vec<FrameData> = (0..3).map(|i| frame(&format!("f{i}"), i as f32)).collect();
        let (out, report) = accumulate(frames.clone(), &AccumulateOptions::new(0));
        assert_eq!(out.len(), frames.len());
        for (a, b) in out.iter().zip(&frames) {
            assert_eq!(a.name, b.name);
            assert_eq!(a.points, b.points);
            assert_eq!(a.edge_weight, b.edge_weight);
            assert_eq!(a.intensity, b.intensity);
            assert_eq!(a.edges.data, b.edges.data);
        }
        assert_eq!(report.source, "none");
        assert_eq!(report.pairs, 0);
        assert!(report.frames.iter().all(|f| f.scans == 1));
    }

    #[test]
    fn a_frame_between_failed_pairs_keeps_its_own_scan() {
        // Empty scans: every pair fails, every frame keeps its own points only.
        let mut frames: Vec<FrameData> = (0..3).map(|i| frame(&format!("f{i}"), 0.0)).collect();
        for f in &mut frames {
            f.points.clear();
            f.edge_weight.clear();
            f.intensity.clear();
        }
        let (out, report) = accumulate(frames, &AccumulateOptions::new(2));
        assert_eq!(report.pairs, 2);
        assert_eq!(report.failures.len(), 2);
        assert!(report.frames.iter().all(|f| f.scans == 1));
        assert!(out.iter().all(|f| f.points.is_empty()));
    }
}
