//! The coarse stage: the network's matches of every frame pooled into one robust PnP.
//!
//! Contract: [`pool_frames`] registers each frame with a [`Registrar`] and keeps the
//! correspondences of every frame that gave a pose (all of them, inliers or not: the pooled
//! RANSAC decides); frames without a pose are counted, with their reason. [`pooled_pose`] then
//! solves one PnP-RANSAC (P3P, the frames' LiDAR points being in one fixed frame, whatever
//! each frame's levelling was) over the union, on the feature grid of the first frame; every
//! frame must have the same grid. A rig's extrinsic is one transform, so the frames' wrong
//! matches scatter while the right ones agree.

use nalgebra::{Point2, Point3};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};
use crate::io::Frame;
use crate::pose::{self, PnpProblem, PnpRansacOptions, PnpSolver};
use crate::register::{Correspondence, RegisterOutcome, Registrar};

/// Correspondences of many frames on one feature grid.
#[derive(Clone, Debug, Default)]
pub struct PooledMatches {
    pub grid: Option<Intrinsics>,
    pub correspondences: Vec<Correspondence>,
    /// Frames whose matches were pooled, and those without a pose (name, reason).
    pub frames_used: Vec<String>,
    pub frames_without_pose: Vec<(String, String)>,
}

impl PooledMatches {
    /// Adds one frame's outcome.
    pub fn add(&mut self, name: &str, outcome: RegisterOutcome) -> Result<()> {
        match outcome {
            RegisterOutcome::Registered(reg) => {
                match self.grid {
                    None => self.grid = Some(reg.grid_intrinsics),
                    Some(g) if g != reg.grid_intrinsics => {
                        return Err(Error::InvalidInput {
                            what: format!("frame {name}: its feature grid differs from the first frame's (images of different sizes or intrinsics in one drive)"),
                        })
                    }
                    Some(_) => {}
                }
                self.correspondences.extend(reg.correspondences);
                self.frames_used.push(name.to_string());
            }
            RegisterOutcome::NoPose { reason, .. } => {
                self.frames_without_pose.push((name.to_string(), reason.to_string()))
            }
        }
        Ok(())
    }
}

/// Registers every frame and pools the matches (module header).
pub fn pool_frames(
    registrar: &Registrar,
    frames: &[Frame],
    mut progress: impl FnMut(usize),
) -> Result<PooledMatches> {
    let mut pooled = PooledMatches::default();
    for (i, f) in frames.iter().enumerate() {
        let outcome = registrar.register_frame(f)?;
        pooled.add(&f.name, outcome)?;
        progress(i + 1);
    }
    Ok(pooled)
}

/// The pooled estimate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CoarseReport {
    pub frames_used: usize,
    pub frames_without_pose: usize,
    pub correspondences: usize,
    pub inliers: usize,
}

/// One PnP-RANSAC over the pooled matches (module header); `None` without consensus.
pub fn pooled_pose(
    pooled: &PooledMatches,
    threshold_px: f64,
    seed: u64,
) -> Result<Option<(Rigid3, CoarseReport)>> {
    let Some(grid) = pooled.grid else { return Ok(None) };
    if pooled.correspondences.len() < 6 {
        return Ok(None);
    }
    let pixels: Vec<Point2<f64>> = pooled
        .correspondences
        .iter()
        .map(|c| Point2::new(c.grid_pixel[0] as f64, c.grid_pixel[1] as f64))
        .collect();
    let points: Vec<Point3<f64>> = pooled
        .correspondences
        .iter()
        .map(|c| Point3::new(c.point[0] as f64, c.point[1] as f64, c.point[2] as f64))
        .collect();
    let problem = PnpProblem::new(grid, pixels, points)?;
    let mut opts = PnpRansacOptions::default().with_threshold_px(threshold_px);
    opts.solver = PnpSolver::P3p;
    opts.ransac.seed = seed;
    opts.ransac.max_iterations = 20_000;
    let outcome = pose::estimate_pose(&problem, &opts)?;
    Ok(outcome.pose.map(|p| {
        let report = CoarseReport {
            frames_used: pooled.frames_used.len(),
            frames_without_pose: pooled.frames_without_pose.len(),
            correspondences: pooled.correspondences.len(),
            inliers: p.num_inliers,
        };
        (p.cam_from_world, report)
    }))
}
