//! The PnP problem: pixels, the world points they observe and the intrinsics, validated
//! ([`PnpProblem`]), and the same laid out for the hot loops ([`PnpData`]).

use nalgebra::{Point2, Point3, Vector3};

use crate::error::{Error, Result};
use crate::geometry::{Intrinsics, Rigid3};

/// A validated PnP problem: pixel coordinates (`u`, `v` as in [`Intrinsics::project`]) and the
/// world points they observe, pairwise, with the camera's intrinsics.
///
/// Invariants (checked by [`PnpProblem::new`]): as many pixels as points, every coordinate
/// finite. The solvers can rely on them.
#[derive(Clone, Debug)]
pub struct PnpProblem {
    intrinsics: Intrinsics,
    pixels: Vec<Point2<f64>>,
    points_world: Vec<Point3<f64>>,
}

impl PnpProblem {
    /// Builds a problem; `Err(InvalidInput)` when the lengths differ or a coordinate is not
    /// finite. Any count is accepted here: [`estimate_pose`] needs at least 4.
    pub fn new(
        intrinsics: Intrinsics,
        pixels: Vec<Point2<f64>>,
        points_world: Vec<Point3<f64>>,
    ) -> Result<Self> {
        if pixels.len() != points_world.len() {
            return Err(Error::InvalidInput {
                what: format!("{} pixels but {} points", pixels.len(), points_world.len()),
            });
        }
        if let Some(i) = pixels.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(Error::InvalidInput {
                what: format!("pixel {i} is not finite ({:?})", pixels[i]),
            });
        }
        if let Some(i) = points_world.iter().position(|p| !p.coords.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidInput {
                what: format!("point {i} is not finite ({:?})", points_world[i]),
            });
        }
        Ok(Self { intrinsics, pixels, points_world })
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }
    pub fn pixels(&self) -> &[Point2<f64>] {
        &self.pixels
    }
    pub fn points_world(&self) -> &[Point3<f64>] {
        &self.points_world
    }
    pub fn len(&self) -> usize {
        self.pixels.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    /// Per correspondence: in front of the camera at `cam_from_world` and reprojected within
    /// `threshold_px` of its pixel.
    pub fn inliers_at(&self, cam_from_world: &Rigid3, threshold_px: f64) -> Vec<bool> {
        let k = &self.intrinsics;
        self.pixels
            .iter()
            .zip(&self.points_world)
            .map(|(uv, p)| {
                k.project(&(cam_from_world * p)).is_some_and(|q| (q - uv).norm() <= threshold_px)
            })
            .collect()
    }
}

/// The problem laid out for the hot loops: structure of arrays, normalised image coordinates
/// (`x_n = (u - cx) / fx`, `y_n = (v - cy) / fy`) precomputed next to the pixels.
#[derive(Clone, Debug)]
pub struct PnpData {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub xn: Vec<f64>,
    pub yn: Vec<f64>,
    pub px: Vec<f64>,
    pub py: Vec<f64>,
    pub pz: Vec<f64>,
}

impl PnpData {
    pub fn new(problem: &PnpProblem) -> Self {
        let k = problem.intrinsics();
        let n = problem.len();
        let mut d = PnpData {
            fx: k.fx(),
            fy: k.fy(),
            cx: k.cx(),
            cy: k.cy(),
            u: Vec::with_capacity(n),
            v: Vec::with_capacity(n),
            xn: Vec::with_capacity(n),
            yn: Vec::with_capacity(n),
            px: Vec::with_capacity(n),
            py: Vec::with_capacity(n),
            pz: Vec::with_capacity(n),
        };
        for (uv, p) in problem.pixels().iter().zip(problem.points_world()) {
            d.u.push(uv.x);
            d.v.push(uv.y);
            d.xn.push((uv.x - k.cx()) / k.fx());
            d.yn.push((uv.y - k.cy()) / k.fy());
            d.px.push(p.x);
            d.py.push(p.y);
            d.pz.push(p.z);
        }
        d
    }

    pub fn len(&self) -> usize {
        self.u.len()
    }
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }
    pub fn point(&self, i: usize) -> Point3<f64> {
        Point3::new(self.px[i], self.py[i], self.pz[i])
    }
    pub fn normalized(&self, i: usize) -> Point2<f64> {
        Point2::new(self.xn[i], self.yn[i])
    }
    /// The unit bearing of correspondence `i`.
    pub fn bearing(&self, i: usize) -> Vector3<f64> {
        Vector3::new(self.xn[i], self.yn[i], 1.0).normalize()
    }
}
