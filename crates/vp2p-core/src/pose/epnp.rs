//! # EPnP (Lepetit, Moreno-Noguer & Fua, "EPnP: An Accurate O(n) Solution to the PnP Problem",
//! IJCV 81(2), 2009)
//!
//! **Solves** `min_{R,t} sum_i | pi(R p_i + t) - x_i |^2` approximately, in O(n), for
//! normalised image points `x_i` (z = 1 plane) and world points `p_i`. Each world point is
//! written in barycentric coordinates of control points, `p_i = sum_j alpha_ij c_j`
//! (eq. 1-2, control points from the centroid and the principal directions of the points); the
//! projections give a homogeneous linear system `M z = 0` in the camera-frame control points
//! (eq. 7). `z = sum_k beta_k v_k` over the right singular vectors of `M` with the smallest
//! singular values (eq. 8); the betas follow from the rigidity constraints
//! `|c^c_a - c^c_b|^2 = |c^w_a - c^w_b|^2` by linearisation (`L beta = rho`, eq. 13, the three
//! approximations of sec. 3.3: the column subsets B11 B12 B13 B14, B11 B12 B22 and
//! B11 B12 B22 B13 B23),
//! then Gauss-Newton on the betas (eq. 15, at most 20 steps). The pose comes from absolute orientation between the
//! camera-frame and world points (Horn / Umeyama, SVD); the candidate with the smallest
//! reprojection error is returned.
//!
//! - **Minimum points:** 4 (non-planar or planar).
//! - **Solutions:** at most 1.
//! - **Planar configurations** (smallest principal variance below [`PLANAR_RATIO`] times the
//!   largest): three control points, a 2n x 9 system, two beta approximations (sec. 3.4).
//! - **Preconditions:** finite input; points not all collinear (the two largest principal
//!   variances non-zero). Violations, a singular system or a non-finite result give `None`,
//!   never a panic.
//! - **Cost:** O(n) to accumulate `M^T M` (12x12, not formed as 2n x 12), one 12x12 symmetric
//!   eigen-decomposition, a few 6x10 least-squares and Gauss-Newton steps, O(n) per candidate
//!   to score; small heap buffers (alphas) of O(n).

use nalgebra::{DMatrix, DVector, Matrix3, Point2, Point3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion, Vector3};

use crate::geometry::Rigid3;

/// Ratio of the smallest to the largest principal variance of the world points below which the
/// configuration is treated as planar.
pub const PLANAR_RATIO: f64 = 1e-10;

/// EPnP on normalised image points and world points (same length, at least 4).
pub fn epnp(normalized: &[Point2<f64>], points_world: &[Point3<f64>]) -> Option<Rigid3> {
    if normalized.len() != points_world.len() {
        return None;
    }
    epnp_with(normalized.len(), |i| (normalized[i], points_world[i]))
}

/// As [`epnp`] but rotation matrix and translation.
pub fn epnp_raw(normalized: &[Point2<f64>], points_world: &[Point3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    if normalized.len() != points_world.len() {
        return None;
    }
    epnp_with_raw(normalized.len(), |i| (normalized[i], points_world[i]))
}

/// EPnP over `n` correspondences given by an accessor (`i -> (normalised point, world point)`),
/// so callers can solve on index subsets without copying.
pub fn epnp_with<F: Fn(usize) -> (Point2<f64>, Point3<f64>)>(n: usize, get: F) -> Option<Rigid3> {
    let (r, t) = epnp_with_raw(n, get)?;
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Some(Rigid3::from_parts(Translation3::from(t), q))
}

/// As [`epnp_with`], returning `(R, t)` of `cam_from_world`.
pub fn epnp_with_raw<F: Fn(usize) -> (Point2<f64>, Point3<f64>)>(n: usize, get: F) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    if n < 4 {
        return None;
    }
    let mut img = Vec::with_capacity(n);
    let mut pw = Vec::with_capacity(n);
    for i in 0..n {
        let (x, p) = get(i);
        if !(x.x.is_finite() && x.y.is_finite() && p.coords.iter().all(|c| c.is_finite())) {
            return None;
        }
        img.push(x);
        pw.push(p.coords);
    }

    // Control points (sec. 3.1): centroid plus principal directions scaled by their spread.
    let c0 = pw.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    for p in &pw {
        let d = p - c0;
        cov += d * d.transpose();
    }
    cov /= n as f64;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let lam: [f64; 3] = [eig.eigenvalues[order[0]], eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]];
    if !(lam[0] > 0.0 && lam[1] > 1e-12 * lam[0]) {
        return None; // all points coincide or are collinear
    }
    let planar = !(lam[2] > PLANAR_RATIO * lam[0]);
    let nc = if planar { 3 } else { 4 };
    let mut axes = [Vector3::zeros(); 3];
    let mut ctrl_w = [c0; 4];
    for j in 0..nc - 1 {
        let v: Vector3<f64> = eig.eigenvectors.column(order[j]).into_owned();
        let s = lam[j].sqrt();
        axes[j] = v / s; // alpha_j = axes_j . (p - c0)
        ctrl_w[j + 1] = c0 + v * s;
    }

    // Barycentric coordinates (eq. 1-2) and M^T M (eq. 7) accumulated as
    // sum_i (alpha alpha^T) kron Q_i, Q_i = [[1,0,-x],[0,1,-y],[-x,-y,x^2+y^2]].
    let mut alphas = Vec::with_capacity(n);
    let mut s_1 = [[0.0; 4]; 4];
    let mut s_x = [[0.0; 4]; 4];
    let mut s_y = [[0.0; 4]; 4];
    let mut s_r = [[0.0; 4]; 4];
    for (p, x) in pw.iter().zip(&img) {
        let d = p - c0;
        let mut a = [0.0; 4];
        let mut rest = 1.0;
        for j in 0..nc - 1 {
            a[j + 1] = axes[j].dot(&d);
            rest -= a[j + 1];
        }
        a[0] = rest;
        let r2 = x.x * x.x + x.y * x.y;
        for j in 0..nc {
            for k in j..nc {
                let w = a[j] * a[k];
                s_1[j][k] += w;
                s_x[j][k] += w * x.x;
                s_y[j][k] += w * x.y;
                s_r[j][k] += w * r2;
            }
        }
        alphas.push(a);
    }
    let dim = 3 * nc;
    let mut mtm = DMatrix::<f64>::zeros(dim, dim);
    for j in 0..nc {
        for k in 0..nc {
            let (a, b) = if j <= k { (j, k) } else { (k, j) };
            let (w1, wx, wy, wr) = (s_1[a][b], s_x[a][b], s_y[a][b], s_r[a][b]);
            let (r, c) = (3 * j, 3 * k);
            mtm[(r, c)] = w1;
            mtm[(r + 1, c + 1)] = w1;
            mtm[(r, c + 2)] = -wx;
            mtm[(r + 2, c)] = -wx;
            mtm[(r + 1, c + 2)] = -wy;
            mtm[(r + 2, c + 1)] = -wy;
            mtm[(r + 2, c + 2)] = wr;
        }
    }
    let eig = SymmetricEigen::new(mtm);
    let mut idx: Vec<usize> = (0..dim).collect();
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let nv = nc; // null vectors considered: 4 (non-planar) or 3 (planar)
    let v: Vec<DVector<f64>> = idx[..nv].iter().map(|&i| eig.eigenvectors.column(i).into_owned()).collect();
    if !v.iter().all(|c| c.iter().all(|x| x.is_finite())) {
        return None;
    }

    // L (eq. 13): one row per control-point pair, one column per product beta_i beta_j
    // (order 11, 12, 22, 13, 23, 33, 14, 24, 34, 44), and rho the world distances.
    let pairs: &[(usize, usize)] = if planar { &[(0, 1), (0, 2), (1, 2)] } else { &[(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)] };
    let products: &[(usize, usize)] = &[(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2), (0, 3), (1, 3), (2, 3), (3, 3)];
    let nprod = if planar { 6 } else { 10 };
    let mut l = DMatrix::<f64>::zeros(pairs.len(), nprod);
    let mut rho = DVector::<f64>::zeros(pairs.len());
    for (row, &(a, b)) in pairs.iter().enumerate() {
        let dv: Vec<Vector3<f64>> = v
            .iter()
            .map(|vk| Vector3::new(vk[3 * a] - vk[3 * b], vk[3 * a + 1] - vk[3 * b + 1], vk[3 * a + 2] - vk[3 * b + 2]))
            .collect();
        for (c, &(i, j)) in products[..nprod].iter().enumerate() {
            l[(row, c)] = if i == j { dv[i].dot(&dv[i]) } else { 2.0 * dv[i].dot(&dv[j]) };
        }
        rho[row] = (ctrl_w[a] - ctrl_w[b]).norm_squared();
    }

    // Initial betas (sec. 3.3), then Gauss-Newton (eq. 15) on all nv betas.
    let mut inits: Vec<[f64; 4]> = Vec::with_capacity(3);
    let solve_cols = |cols: &[usize]| -> Option<DVector<f64>> {
        let mut sub = DMatrix::<f64>::zeros(pairs.len(), cols.len());
        for (c, &col) in cols.iter().enumerate() {
            sub.set_column(c, &l.column(col));
        }
        let svd = sub.svd(true, true);
        let b = svd.solve(&rho, 1e-12).ok()?;
        b.iter().all(|x| x.is_finite()).then_some(b)
    };
    // N = 4 style: B11 B12 B13 B14 (planar: B11 B12 B13).
    let cols1: &[usize] = if planar { &[0, 1, 3] } else { &[0, 1, 3, 6] };
    if let Some(b) = solve_cols(cols1) {
        let mut beta = [0.0; 4];
        if b[0].abs() > 0.0 {
            let s = if b[0] < 0.0 { -1.0 } else { 1.0 };
            beta[0] = (s * b[0]).sqrt();
            for k in 1..cols1.len() {
                beta[k] = s * b[k] / beta[0];
            }
            inits.push(beta);
        }
    }
    // N = 2: B11 B12 B22.
    if let Some(b) = solve_cols(&[0, 1, 2]) {
        inits.push(two_betas(&b));
    }
    // N = 3: B11 B12 B22 B13 B23.
    if !planar {
        if let Some(b) = solve_cols(&[0, 1, 2, 3, 4]) {
            let mut beta = two_betas(&b);
            if beta[0] != 0.0 {
                beta[2] = b[3] / beta[0];
            }
            inits.push(beta);
        }
    }

    let mut best: Option<(f64, Matrix3<f64>, Vector3<f64>)> = None;
    let mut pc = vec![Vector3::zeros(); n];
    for init in inits {
        let beta = gauss_newton_betas(&l, &rho, products, nv, init);
        // Camera-frame control points and points (eq. 8, 2).
        let mut cc = [Vector3::zeros(); 4];
        for (j, c) in cc.iter_mut().enumerate().take(nc) {
            for k in 0..nv {
                *c += Vector3::new(v[k][3 * j], v[k][3 * j + 1], v[k][3 * j + 2]) * beta[k];
            }
        }
        let mut zsum = 0.0;
        for (p, a) in pc.iter_mut().zip(&alphas) {
            *p = (0..nc).map(|j| cc[j] * a[j]).sum();
            zsum += p.z;
        }
        if zsum < 0.0 {
            pc.iter_mut().for_each(|p| *p = -*p);
        }
        let Some((r, t)) = absolute_orientation(&pw, &pc) else { continue };
        let mut err = 0.0;
        for (p, x) in pw.iter().zip(&img) {
            let q = r * p + t;
            let (ex, ey) = (q.x / q.z - x.x, q.y / q.z - x.y);
            err += ex * ex + ey * ey;
        }
        if err.is_finite() && best.as_ref().is_none_or(|b| err < b.0) {
            best = Some((err, r, t));
        }
    }
    best.map(|(_, r, t)| (r, t))
}

/// Betas 1 and 2 from `[B11, B12, B22, ...]` (signs as in the paper's N = 2 case).
fn two_betas(b: &DVector<f64>) -> [f64; 4] {
    let mut beta = [0.0; 4];
    if b[0] < 0.0 {
        beta[0] = (-b[0]).sqrt();
        beta[1] = if b[2] < 0.0 { (-b[2]).sqrt() } else { 0.0 };
    } else {
        beta[0] = b[0].sqrt();
        beta[1] = if b[2] > 0.0 { b[2].sqrt() } else { 0.0 };
    }
    if b[1] < 0.0 {
        beta[0] = -beta[0];
    }
    beta
}

/// Residual `L_row . products(beta) - rho_row` of one row and its gradient in the betas.
fn beta_residual(l: &DMatrix<f64>, rho: &DVector<f64>, products: &[(usize, usize)], row: usize, beta: &[f64; 4]) -> (f64, [f64; 4]) {
    let mut f = -rho[row];
    let mut jrow = [0.0; 4];
    for (c, &(i, j)) in products[..l.ncols()].iter().enumerate() {
        let lc = l[(row, c)];
        f += lc * beta[i] * beta[j];
        jrow[i] += lc * beta[j];
        jrow[j] += lc * beta[i];
    }
    (f, jrow)
}

/// Gauss-Newton on `sum_rows (L_row . products(beta) - rho_row)^2` over `nv` betas (eq. 15).
fn gauss_newton_betas(l: &DMatrix<f64>, rho: &DVector<f64>, products: &[(usize, usize)], nv: usize, init: [f64; 4]) -> [f64; 4] {
    let mut beta = init;
    let rows = l.nrows();
    let residual = |beta: &[f64; 4]| -> f64 { (0..rows).map(|r| beta_residual(l, rho, products, r, beta).0.powi(2)).sum() };
    let mut cost = residual(&beta);
    for _ in 0..20 {
        let mut jtj = DMatrix::<f64>::zeros(nv, nv);
        let mut jtr = DVector::<f64>::zeros(nv);
        for r in 0..rows {
            let (f, jrow) = beta_residual(l, rho, products, r, &beta);
            for a in 0..nv {
                jtr[a] += jrow[a] * f;
                for b in 0..nv {
                    jtj[(a, b)] += jrow[a] * jrow[b];
                }
            }
        }
        let Some(step) = jtj.clone().cholesky().map(|c| c.solve(&jtr)).or_else(|| jtj.clone().lu().solve(&jtr)) else {
            break;
        };
        let mut cand = beta;
        for a in 0..nv {
            cand[a] -= step[a];
        }
        let c = residual(&cand);
        if !(c.is_finite() && c <= cost) {
            break;
        }
        let small = cost - c <= 1e-12 * cost;
        beta = cand;
        cost = c;
        if small {
            break;
        }
    }
    beta
}

/// Rigid `(R, t)` with `cam ~ R world + t` in the least-squares sense (Umeyama 1991, no scale).
pub(crate) fn absolute_orientation(world: &[Vector3<f64>], cam: &[Vector3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let n = world.len() as f64;
    let cw = world.iter().sum::<Vector3<f64>>() / n;
    let cc = cam.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (w, c) in world.iter().zip(cam) {
        h += (c - cc) * (w - cw).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let t = cc - r * cw;
    (r.iter().all(|x| x.is_finite()) && t.iter().all(|x| x.is_finite())).then_some((r, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_pose(rng: &mut Rng) -> Rigid3 {
        let axis = Vector3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
        let q = UnitQuaternion::from_scaled_axis(axis * rng.uniform_in(-3.0, 3.0));
        Rigid3::from_parts(Translation3::new(rng.uniform_in(-3.0, 3.0), rng.uniform_in(-3.0, 3.0), rng.uniform_in(-3.0, 3.0)), q)
    }

    /// `n` points in front of the camera; `planar` puts them on a random world plane.
    fn scene(rng: &mut Rng, n: usize, planar: bool, noise: f64) -> (Rigid3, Vec<Point2<f64>>, Vec<Point3<f64>>) {
        loop {
            let gt = random_pose(rng);
            let world_from_cam = gt.inverse();
            let mut img = Vec::new();
            let mut pw = Vec::new();
            // Plane through a point 8 m ahead with a random normal facing the camera.
            let normal = Vector3::new(rng.uniform_in(-0.5, 0.5), rng.uniform_in(-0.5, 0.5), -1.0).normalize();
            let p0 = Vector3::new(0.0, 0.0, 8.0);
            for _ in 0..n {
                let dir = Vector3::new(rng.uniform_in(-0.7, 0.7), rng.uniform_in(-0.5, 0.5), 1.0);
                let depth = if planar { p0.dot(&normal) / dir.dot(&normal) } else { rng.uniform_in(2.0, 20.0) };
                let p_cam = dir * depth;
                img.push(Point2::new(p_cam.x / p_cam.z + noise * rng.normal(), p_cam.y / p_cam.z + noise * rng.normal()));
                pw.push(world_from_cam * Point3::from(p_cam));
            }
            if img.iter().all(|p| p.x.is_finite()) {
                return (gt, img, pw);
            }
        }
    }

    fn errors(a: &Rigid3, b: &Rigid3) -> (f64, f64) {
        let rot = (a.rotation.inverse() * b.rotation).angle().to_degrees();
        (rot, (a.translation.vector - b.translation.vector).norm())
    }

    #[test]
    fn exact_non_planar_and_planar() {
        let mut rng = Rng::new(5);
        for planar in [false, true] {
            for n in [4, 5, 6, 10, 50, 500] {
                let mut exact = 0;
                for _ in 0..20 {
                    let (gt, img, pw) = scene(&mut rng, n, planar, 0.0);
                    let est = epnp(&img, &pw).expect("solution");
                    let (r, t) = errors(&est, &gt);
                    if r < 1e-5 && t < 1e-6 {
                        exact += 1;
                    }
                }
                // With exactly 4 non-planar points the null space has 4 dimensions and the
                // N = 4 linearisation is approximate (the paper relinearises); from 5 points on
                // the solution is exact.
                let need = if n == 4 && !planar { 10 } else { 20 };
                assert!(exact >= need, "planar={planar} n={n}: {exact}/20 exact");
            }
        }
    }

    #[test]
    fn noisy_many_points_are_accurate() {
        let mut rng = Rng::new(6);
        for planar in [false, true] {
            let mut rot = Vec::new();
            for _ in 0..50 {
                let (gt, img, pw) = scene(&mut rng, 200, planar, 1.0 / 500.0);
                let est = epnp(&img, &pw).expect("solution");
                rot.push(errors(&est, &gt).0);
            }
            rot.sort_by(f64::total_cmp);
            assert!(rot[25] < 0.5, "planar={planar}: median {} deg", rot[25]);
        }
    }

    #[test]
    fn beta_jacobian_matches_finite_differences() {
        let mut rng = Rng::new(7);
        let products: &[(usize, usize)] = &[(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2), (0, 3), (1, 3), (2, 3), (3, 3)];
        let l = DMatrix::<f64>::from_fn(6, 10, |_, _| rng.normal());
        let rho = DVector::<f64>::from_fn(6, |_, _| rng.uniform_in(0.5, 3.0));
        for _ in 0..20 {
            let beta = [rng.normal(), rng.normal(), rng.normal(), rng.normal()];
            for row in 0..6 {
                let (_, j) = beta_residual(&l, &rho, products, row, &beta);
                for k in 0..4 {
                    let (mut bp, mut bm) = (beta, beta);
                    bp[k] += 1e-6;
                    bm[k] -= 1e-6;
                    let fd = (beta_residual(&l, &rho, products, row, &bp).0 - beta_residual(&l, &rho, products, row, &bm).0) / 2e-6;
                    assert!((fd - j[k]).abs() < 1e-6 * (1.0 + fd.abs()), "row {row} beta {k}: {fd} vs {}", j[k]);
                }
            }
        }
    }

    #[test]
    fn degenerate_inputs() {
        let img = vec![Point2::new(0.0, 0.0); 3];
        let pw = vec![Point3::new(0.0, 0.0, 1.0); 3];
        assert!(epnp(&img, &pw).is_none()); // too few
        let img: Vec<_> = (0..6).map(|i| Point2::new(i as f64 * 0.1, 0.0)).collect();
        let pw: Vec<_> = (0..6).map(|i| Point3::new(i as f64, 0.0, 5.0)).collect();
        assert!(epnp(&img, &pw).is_none()); // collinear
        let pw_same = vec![Point3::new(1.0, 2.0, 3.0); 6];
        assert!(epnp(&img, &pw_same).is_none()); // coincident
        let mut pw_nan: Vec<_> = (0..6).map(|i| Point3::new(i as f64, (i * i) as f64, 5.0 + i as f64)).collect();
        pw_nan[2].x = f64::NAN;
        assert!(epnp(&img, &pw_nan).is_none());
        assert!(epnp(&img[..5], &pw_nan).is_none()); // length mismatch
    }
}
