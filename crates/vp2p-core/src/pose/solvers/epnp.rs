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

use nalgebra::{
    DMatrix, DVector, Matrix3, Point2, Point3, Rotation3, SymmetricEigen, Translation3,
    UnitQuaternion, Vector3,
};

use crate::geometry::Rigid3;
use crate::pose::dense::{self, DenseError};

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
pub fn epnp_raw(
    normalized: &[Point2<f64>],
    points_world: &[Point3<f64>],
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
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
pub fn epnp_with_raw<F: Fn(usize) -> (Point2<f64>, Point3<f64>)>(
    n: usize,
    get: F,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    epnp_impl(n, get, dense::symmetric_eigen)
}

/// The symmetric eigen-solver of the null-space step, as [`dense::symmetric_eigen`] (the tests
/// swap in a reference).
type EigenFn = fn(&[f64], usize, &mut [f64], &mut [f64]) -> Result<(), DenseError>;

fn epnp_impl<F: Fn(usize) -> (Point2<f64>, Point3<f64>)>(
    n: usize,
    get: F,
    eigen: EigenFn,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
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
    let lam: [f64; 3] =
        [eig.eigenvalues[order[0]], eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]];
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
    let mut mtm = [0.0f64; 144]; // column-major dim x dim
    for j in 0..nc {
        for k in 0..nc {
            let (a, b) = if j <= k { (j, k) } else { (k, j) };
            let (w1, wx, wy, wr) = (s_1[a][b], s_x[a][b], s_y[a][b], s_r[a][b]);
            let (r, c) = (3 * j, 3 * k);
            let mut set = |row: usize, col: usize, value: f64| mtm[col * dim + row] = value;
            set(r, c, w1);
            set(r + 1, c + 1, w1);
            set(r, c + 2, -wx);
            set(r + 2, c, -wx);
            set(r + 1, c + 2, -wy);
            set(r + 2, c + 1, -wy);
            set(r + 2, c + 2, wr);
        }
    }
    // The null vectors (eq. 8): eigenvectors of the nv smallest eigenvalues, nv = 4 (non-planar)
    // or 3 (planar); the eigenvalues come ascending.
    let (mut values, mut vectors) = ([0.0f64; 12], [0.0f64; 144]);
    eigen(&mtm[..dim * dim], dim, &mut values, &mut vectors).ok()?;
    let nv = nc;
    let mut v = [[0.0f64; 12]; 4];
    for (k, vk) in v.iter_mut().enumerate().take(nv) {
        vk[..dim].copy_from_slice(&vectors[k * dim..(k + 1) * dim]);
    }

    // L (eq. 13): one row per control-point pair, one column per product beta_i beta_j
    // (order 11, 12, 22, 13, 23, 33, 14, 24, 34, 44), and rho the world distances.
    let pairs: &[(usize, usize)] = if planar {
        &[(0, 1), (0, 2), (1, 2)]
    } else {
        &[(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    };
    let mut sys = BetaSystem {
        l: [[0.0; 10]; 6],
        rho: [0.0; 6],
        rows: pairs.len(),
        cols: if planar { 6 } else { 10 },
    };
    for (row, &(a, b)) in pairs.iter().enumerate() {
        let dv: [Vector3<f64>; 4] = std::array::from_fn(|k| {
            Vector3::new(
                v[k][3 * a] - v[k][3 * b],
                v[k][3 * a + 1] - v[k][3 * b + 1],
                v[k][3 * a + 2] - v[k][3 * b + 2],
            )
        });
        for (c, &(i, j)) in PRODUCTS[..sys.cols].iter().enumerate() {
            sys.l[row][c] = if i == j { dv[i].dot(&dv[i]) } else { 2.0 * dv[i].dot(&dv[j]) };
        }
        sys.rho[row] = (ctrl_w[a] - ctrl_w[b]).norm_squared();
    }
    let rho = DVector::<f64>::from_column_slice(&sys.rho[..sys.rows]);

    // Initial betas (sec. 3.3), then Gauss-Newton (eq. 15) on all nv betas.
    let mut inits: Vec<[f64; 4]> = Vec::with_capacity(3);
    let solve_cols = |cols: &[usize]| -> Option<DVector<f64>> {
        let sub = DMatrix::<f64>::from_fn(sys.rows, cols.len(), |r, c| sys.l[r][cols[c]]);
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
        let beta = gauss_newton_betas(&sys, nv, init);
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

/// The products `beta_i beta_j` of L's columns, in order (11, 12, 22, 13, 23, 33, 14, 24, 34, 44).
const PRODUCTS: [(usize, usize); 10] =
    [(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2), (0, 3), (1, 3), (2, 3), (3, 3)];

/// The rigidity system `L products(beta) = rho` (eq. 13) in fixed storage: `rows` control-point
/// pairs (6, planar 3), `cols` products (10, planar 6).
struct BetaSystem {
    l: [[f64; 10]; 6],
    rho: [f64; 6],
    rows: usize,
    cols: usize,
}

/// Residual `L_row . products(beta) - rho_row` of one row and its gradient in the betas.
fn beta_residual(sys: &BetaSystem, row: usize, beta: &[f64; 4]) -> (f64, [f64; 4]) {
    let mut f = -sys.rho[row];
    let mut jrow = [0.0; 4];
    for (c, &(i, j)) in PRODUCTS[..sys.cols].iter().enumerate() {
        let lc = sys.l[row][c];
        f += lc * beta[i] * beta[j];
        jrow[i] += lc * beta[j];
        jrow[j] += lc * beta[i];
    }
    (f, jrow)
}

/// Gauss-Newton on `sum_rows (L_row . products(beta) - rho_row)^2` over `nv` betas (eq. 15); the
/// normal equations by Cholesky on faer, LU where `J^T J` is not positive definite.
fn gauss_newton_betas(sys: &BetaSystem, nv: usize, init: [f64; 4]) -> [f64; 4] {
    let mut beta = init;
    let residual = |beta: &[f64; 4]| -> f64 {
        (0..sys.rows).map(|r| beta_residual(sys, r, beta).0.powi(2)).sum()
    };
    let mut cost = residual(&beta);
    for _ in 0..20 {
        let mut jtj = [0.0f64; 16]; // column-major nv x nv
        let mut jtr = [0.0f64; 4];
        for r in 0..sys.rows {
            let (f, jrow) = beta_residual(sys, r, &beta);
            for a in 0..nv {
                jtr[a] += jrow[a] * f;
                for b in 0..nv {
                    jtj[b * nv + a] += jrow[a] * jrow[b];
                }
            }
        }
        let mut step = jtr;
        if dense::cholesky_solve(&mut jtj.clone(), nv, &mut step).is_err() {
            step = jtr;
            if dense::lu_solve(&mut jtj, nv, &mut step).is_err() {
                break;
            }
        }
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
pub(crate) fn absolute_orientation(
    world: &[Vector3<f64>],
    cam: &[Vector3<f64>],
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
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
        Rigid3::from_parts(
            Translation3::new(
                rng.uniform_in(-3.0, 3.0),
                rng.uniform_in(-3.0, 3.0),
                rng.uniform_in(-3.0, 3.0),
            ),
            q,
        )
    }

    /// `n` points in front of the camera; `planar` puts them on a random world plane.
    fn scene(
        rng: &mut Rng,
        n: usize,
        planar: bool,
        noise: f64,
    ) -> (Rigid3, Vec<Point2<f64>>, Vec<Point3<f64>>) {
        loop {
            let gt = random_pose(rng);
            let world_from_cam = gt.inverse();
            let mut img = Vec::new();
            let mut pw = Vec::new();
            // Plane through a point 8 m ahead with a random normal facing the camera.
            let normal = Vector3::new(rng.uniform_in(-0.5, 0.5), rng.uniform_in(-0.5, 0.5), -1.0)
                .normalize();
            let p0 = Vector3::new(0.0, 0.0, 8.0);
            for _ in 0..n {
                let dir = Vector3::new(rng.uniform_in(-0.7, 0.7), rng.uniform_in(-0.5, 0.5), 1.0);
                let depth = if planar {
                    p0.dot(&normal) / dir.dot(&normal)
                } else {
                    rng.uniform_in(2.0, 20.0)
                };
                let p_cam = dir * depth;
                img.push(Point2::new(
                    p_cam.x / p_cam.z + noise * rng.normal(),
                    p_cam.y / p_cam.z + noise * rng.normal(),
                ));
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
        let sys = BetaSystem {
            l: std::array::from_fn(|_| std::array::from_fn(|_| rng.normal())),
            rho: std::array::from_fn(|_| rng.uniform_in(0.5, 3.0)),
            rows: 6,
            cols: 10,
        };
        for _ in 0..20 {
            let beta = [rng.normal(), rng.normal(), rng.normal(), rng.normal()];
            for row in 0..6 {
                let (_, j) = beta_residual(&sys, row, &beta);
                for k in 0..4 {
                    let (mut bp, mut bm) = (beta, beta);
                    bp[k] += 1e-6;
                    bm[k] -= 1e-6;
                    let fd =
                        (beta_residual(&sys, row, &bp).0 - beta_residual(&sys, row, &bm).0) / 2e-6;
                    assert!(
                        (fd - j[k]).abs() < 1e-6 * (1.0 + fd.abs()),
                        "row {row} beta {k}: {fd} vs {}",
                        j[k]
                    );
                }
            }
        }
    }

    /// The null-space step on nalgebra's symmetric eigen-decomposition (the implementation
    /// before faer), eigenvalues sorted ascending: the reference of the faer path.
    fn nalgebra_eigen(
        a: &[f64],
        n: usize,
        values: &mut [f64],
        vectors: &mut [f64],
    ) -> Result<(), DenseError> {
        let eig = SymmetricEigen::new(DMatrix::from_column_slice(n, n, a));
        let mut idx: Vec<usize> = (0..n).collect();
        idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        for (k, &i) in idx.iter().enumerate() {
            values[k] = eig.eigenvalues[i];
            vectors[k * n..(k + 1) * n].copy_from_slice(eig.eigenvectors.column(i).as_slice());
        }
        Ok(())
    }

    /// Sum of squared reprojection errors (normalised coordinates) of a pose.
    fn reprojection_cost(
        r: &Matrix3<f64>,
        t: &Vector3<f64>,
        img: &[Point2<f64>],
        pw: &[Point3<f64>],
    ) -> f64 {
        img.iter()
            .zip(pw)
            .map(|(x, p)| {
                let q = r * p.coords + t;
                (q.x / q.z - x.x).powi(2) + (q.y / q.z - x.y).powi(2)
            })
            .sum()
    }

    #[test]
    fn faer_null_space_matches_the_nalgebra_reference() {
        let mut rng = Rng::new(8);
        let solve = |img: &[Point2<f64>], pw: &[Point3<f64>], eigen: EigenFn| {
            epnp_impl(img.len(), |i| (img[i], pw[i]), eigen)
        };
        // Well-posed problems: the same pose to round-off.
        let mut worst = (0.0f64, 0.0f64);
        for planar in [false, true] {
            for n in [5, 6, 10, 50, 500] {
                for _ in 0..20 {
                    let (_, img, pw) = scene(&mut rng, n, planar, 1.0 / 500.0);
                    let (rf, tf) = solve(&img, &pw, dense::symmetric_eigen).expect("faer solution");
                    let (rr, tr) = solve(&img, &pw, nalgebra_eigen).expect("reference solution");
                    worst.0 = worst.0.max((rf - rr).norm());
                    worst.1 = worst.1.max((tf - tr).norm() / (1.0 + tr.norm()));
                }
            }
        }
        assert!(
            worst.0 < 1e-8 && worst.1 < 1e-8,
            "largest difference: rotation {:e}, translation {:e}",
            worst.0,
            worst.1
        );

        // Near-degenerate problems, where the pose itself is ill-determined: nearly collinear
        // points (the second principal variance ~1e-9 of the first), points a hair off a plane
        // (just above PLANAR_RATIO: the non-planar branch on a rank-deficient M), and exactly
        // four points (a four-dimensional null space, whose basis the beta approximations
        // depend on). Both paths find a pose or neither does; the faer pose fits the data as
        // well as the reference's (four points: as often within 10x of the better fit).
        let mut four = [0usize; 2];
        for case in 0..3 {
            for _ in 0..30 {
                let (img, pw) = match case {
                    0 => {
                        let (gt, _, _) = scene(&mut rng, 4, false, 0.0);
                        let inv = gt.inverse();
                        let mut img = Vec::new();
                        let mut pw = Vec::new();
                        for _ in 0..20 {
                            let s = rng.uniform_in(-1.0, 1.0);
                            let p_cam = Vector3::new(2.0 * s, 0.5 * s, 10.0 + 3.0 * s)
                                + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 3e-5;
                            img.push(Point2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z));
                            pw.push(inv * Point3::from(p_cam));
                        }
                        (img, pw)
                    }
                    1 => {
                        let (_, img, mut pw) = scene(&mut rng, 30, true, 0.0);
                        let c = pw.iter().map(|p| p.coords).sum::<Vector3<f64>>() / pw.len() as f64;
                        let far = pw.iter().map(|p| (p.coords - c).norm()).fold(0.0, f64::max);
                        // Off the plane by ~1e-4.5 of the spread: variance ratio ~1e-9.
                        let normal = (pw[1] - pw[0]).cross(&(pw[2] - pw[0])).normalize();
                        for p in pw.iter_mut() {
                            *p += normal * (far * 3e-5 * rng.normal());
                        }
                        (img, pw)
                    }
                    _ => {
                        let (_, img, pw) = scene(&mut rng, 4, false, 1.0 / 500.0);
                        (img, pw)
                    }
                };
                let f = solve(&img, &pw, dense::symmetric_eigen);
                let r = solve(&img, &pw, nalgebra_eigen);
                assert_eq!(f.is_some(), r.is_some(), "case {case}");
                if let (Some((rf, tf)), Some((rr, tr))) = (f, r) {
                    let (cf, cr) = (
                        reprojection_cost(&rf, &tf, &img, &pw),
                        reprojection_cost(&rr, &tr, &img, &pw),
                    );
                    if case == 2 {
                        let best = cf.min(cr);
                        four[0] += (cf <= 10.0 * best + 1e-12) as usize;
                        four[1] += (cr <= 10.0 * best + 1e-12) as usize;
                    } else {
                        assert!(
                            cf <= cr * 1.01 + 1e-12,
                            "case {case}: faer cost {cf:e}, reference {cr:e}"
                        );
                    }
                }
            }
        }
        assert!(
            four[0] + 3 >= four[1],
            "four points: faer fits {} of 30, the reference {}",
            four[0],
            four[1]
        );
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
        let mut pw_nan: Vec<_> =
            (0..6).map(|i| Point3::new(i as f64, (i * i) as f64, 5.0 + i as f64)).collect();
        pw_nan[2].x = f64::NAN;
        assert!(epnp(&img, &pw_nan).is_none());
        assert!(epnp(&img[..5], &pw_nan).is_none()); // length mismatch
    }
}
