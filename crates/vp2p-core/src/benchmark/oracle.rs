//! A registrar that matches by the ground truth: each point in the true overlap (the first
//! `max_matches` in the pair's shuffled order) paired with the centre of the grid cell it
//! projects to, then PnP-RANSAC on the feature grid. It checks the benchmark harness end to end
//! and bounds what PnP on the 40x128 grid can do with perfect matches (the cell quantisation
//! is its only noise).

use std::time::Instant;

use nalgebra::{Point2, Point3};

use crate::error::Result;
use crate::pairs::Pair;
use crate::pose::{estimate_pose, PnpProblem, PnpRansacOptions};

use super::{Estimate, PairRegistrar, StageTimes};

/// The ground-truth registrar.
#[derive(Clone, Debug)]
pub struct OracleRegistrar {
    /// At most this many matches (the published pixel cap, 2,800).
    pub max_matches: usize,
    pub pnp: PnpRansacOptions,
}

impl Default for OracleRegistrar {
    fn default() -> Self {
        Self { max_matches: 2800, pnp: PnpRansacOptions::default() }
    }
}

impl PairRegistrar for OracleRegistrar {
    fn register(&self, pair: &Pair) -> Result<Estimate> {
        let t0 = Instant::now();
        let g = pair.grid_intrinsics;
        let (mut pixels, mut points) = (Vec::new(), Vec::new());
        for (p, &cell) in pair.points.iter().zip(&pair.point_cell) {
            if pixels.len() >= self.max_matches {
                break;
            }
            if let Ok(cell) = u32::try_from(cell) {
                pixels.push(Point2::new(
                    (cell % g.width()) as f64 + 0.5,
                    (cell / g.width()) as f64 + 0.5,
                ));
                points.push(Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            }
        }
        let correspondences = pixels.len();
        let match_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        let pose = if correspondences >= 4 {
            estimate_pose(&PnpProblem::new(g, pixels, points)?, &self.pnp)?.pose
        } else {
            None
        };
        let pnp_ms = t1.elapsed().as_secs_f64() * 1e3;
        Ok(Estimate {
            inliers: pose.as_ref().map_or(0, |p| p.num_inliers),
            message: if pose.is_none() {
                format!("no pose from {correspondences} ground-truth matches")
            } else {
                String::new()
            },
            pose: pose.map(|p| p.cam_from_world),
            correspondences,
            times: StageTimes { match_ms, pnp_ms, ..Default::default() },
        })
    }
}
