//! Surface normals by principal component analysis of each point's neighbourhood: the
//! eigenvector of the smallest eigenvalue of the neighbours' covariance, neighbours being the
//! `max_neighbors` nearest within `radius_m` (Open3D's hybrid search, as the published protocol
//! uses: radius 0.6 m, 30 neighbours). Normals are oriented towards `viewpoint` (the sensor), so
//! the orientation is consistent across the cloud. A point with fewer than 3 neighbours gets the
//! unit vector towards the viewpoint.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

/// Unit normals, one per point.
pub fn estimate_normals(
    points: &[[f32; 3]],
    radius_m: f32,
    max_neighbors: usize,
    viewpoint: [f32; 3],
) -> Vec<[f32; 3]> {
    let all: Vec<usize> = (0..points.len()).collect();
    estimate_normals_at(points, &all, radius_m, max_neighbors, viewpoint)
}

/// The unit normals of `points[i]` for each `i` of `at` (repeats allowed), neighbours searched
/// among all `points`: entry `k` equals `estimate_normals(points, ..)[at[k]]`, for the work of
/// `at.len()` queries. Indices must be in range.
pub fn estimate_normals_at(
    points: &[[f32; 3]],
    at: &[usize],
    radius_m: f32,
    max_neighbors: usize,
    viewpoint: [f32; 3],
) -> Vec<[f32; 3]> {
    if points.is_empty() || at.is_empty() {
        return Vec::new();
    }
    let tree: ImmutableKdTree<f32, 3> = match ImmutableKdTree::new_from_slice(points) {
        Ok(t) => t,
        Err(_) => return at.iter().map(|&i| towards(&points[i], &viewpoint)).collect(),
    };
    let k = NonZero::new(max_neighbors.max(1)).unwrap();
    let r_sq = radius_m * radius_m;
    at.par_iter()
        .map(|&i| {
            let p = &points[i];
            let nn = tree
                .query(p)
                .nearest_n::<SquaredEuclidean<f32>>(k)
                .within(r_sq)
                .unsorted()
                .execute();
            if nn.len() < 3 {
                return towards(p, &viewpoint);
            }
            let mut mean = Vector3::<f64>::zeros();
            for n in &nn {
                let q = points[n.item as usize];
                mean += Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
            }
            mean /= nn.len() as f64;
            let mut cov = Matrix3::<f64>::zeros();
            for n in &nn {
                let q = points[n.item as usize];
                let d = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) - mean;
                cov += d * d.transpose();
            }
            let eig = SymmetricEigen::new(cov);
            let (imin, _) = eig
                .eigenvalues
                .iter()
                .enumerate()
                .fold((0, f64::INFINITY), |b, (i, &v)| if v < b.1 { (i, v) } else { b });
            let mut n = eig.eigenvectors.column(imin).into_owned();
            let to_view = Vector3::new(
                (viewpoint[0] - p[0]) as f64,
                (viewpoint[1] - p[1]) as f64,
                (viewpoint[2] - p[2]) as f64,
            );
            if n.dot(&to_view) < 0.0 {
                n = -n;
            }
            let n = n.normalize();
            if n.iter().all(|v| v.is_finite()) {
                [n.x as f32, n.y as f32, n.z as f32]
            } else {
                towards(p, &viewpoint)
            }
        })
        .collect()
}

fn towards(p: &[f32; 3], viewpoint: &[f32; 3]) -> [f32; 3] {
    let d = Vector3::new(viewpoint[0] - p[0], viewpoint[1] - p[1], viewpoint[2] - p[2]);
    let n = d.norm();
    if n > 0.0 {
        [d.x / n, d.y / n, d.z / n]
    } else {
        [0.0, 0.0, -1.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_normals_point_to_the_viewpoint() {
        // A ground plane y = 1.5 (camera frame, y down): its normal is -y (up, towards the camera).
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                pts.push([i as f32 * 0.1 - 1.5, 1.5, j as f32 * 0.1 + 3.0]);
            }
        }
        pts.push([50.0, 50.0, 50.0]); // isolated point
        let n = estimate_normals(&pts, 0.6, 30, [0.0, 0.0, 0.0]);
        for v in &n[..900] {
            assert!((v[1] + 1.0).abs() < 1e-4, "{v:?}");
        }
        let iso = n[900];
        let len = (iso[0] * iso[0] + iso[1] * iso[1] + iso[2] * iso[2]).sqrt();
        assert!((len - 1.0).abs() < 1e-5 && iso[0] < 0.0);
    }

    #[test]
    fn normals_at_a_subset_equal_the_full_estimate() {
        // A bumpy surface and scattered points: every normal depends on its neighbourhood.
        let mut rng = crate::rng::Rng::new(5);
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                let (x, z) = (i as f32 * 0.15, j as f32 * 0.15 + 2.0);
                pts.push([x, 1.5 + 0.2 * (x * 1.3).sin() * (z * 0.7).cos(), z]);
            }
        }
        for _ in 0..500 {
            pts.push([
                rng.uniform_in(0.0, 9.0) as f32,
                rng.uniform_in(-1.0, 2.0) as f32,
                rng.uniform_in(2.0, 11.0) as f32,
            ]);
        }
        let full = estimate_normals(&pts, 0.6, 30, [0.0, 0.0, 0.0]);
        let at: Vec<usize> = (0..900).map(|_| rng.below(pts.len() as u64) as usize).collect();
        let sub = estimate_normals_at(&pts, &at, 0.6, 30, [0.0, 0.0, 0.0]);
        for (k, &i) in at.iter().enumerate() {
            assert_eq!(sub[k].map(f32::to_bits), full[i].map(f32::to_bits), "point {i}");
        }
    }
}
