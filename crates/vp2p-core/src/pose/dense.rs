//! # Small dense linear algebra of the pose solvers, on faer
//!
//! **Computes**, for the square systems of at most [`MAX_DIM`] unknowns that the solvers meet
//! (EPnP's 12x12 or 9x9 `M^T M`, its 3x3 / 4x4 beta normal equations, the refinement's 6x6
//! Gauss-Newton / Levenberg-Marquardt normal equations and covariance):
//! - [`symmetric_eigen`]: the eigen-decomposition of a symmetric matrix (faer's self-adjoint
//!   EVD: Householder tridiagonalisation and implicit QR), eigenvalues ascending;
//! - [`cholesky_solve`]: `A x = b` for a symmetric positive definite `A` (LL^T);
//! - [`lu_solve`]: `A x = b` for a general square `A` (LU with partial pivoting);
//! - [`spd_inverse`]: `A^-1` of a symmetric positive definite `A` through its LL^T factor.
//!
//! Matrices are column-major slices of `n * n` values (nalgebra's storage order, so a
//! `Matrix6` passes its `as_slice()` unchanged); every routine runs on one thread (`Par::Seq`).
//! - **Memory:** faer's workspace lives in a fixed buffer on the call's stack
//!   ([`SCRATCH_BYTES`]); a factor overwrites its input. No heap allocation (a test checks that
//!   every requirement up to [`MAX_DIM`] fits the buffer; a larger one falls back to the heap).
//! - **Failure:** a typed [`DenseError`], never a panic: a matrix that is not positive definite
//!   (Cholesky), an EVD that does not converge, or a non-finite result (a singular `A` in
//!   [`lu_solve`] gives non-finite values).

use std::mem::MaybeUninit;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::linalg::lu::partial_pivoting as lu;
use faer::{ColMut, Conj, MatMut, MatRef, Par};

/// The largest dimension the fixed workspace is sized for.
pub const MAX_DIM: usize = 12;
/// Bytes of the on-stack workspace handed to faer.
pub const SCRATCH_BYTES: usize = 8 * 1024;

/// Runs `f` with a faer workspace of at least `req`: on the stack when it fits, else on the heap.
#[inline(always)]
fn with_stack<R>(req: StackReq, f: impl FnOnce(&mut MemStack) -> R) -> R {
    let mut buf = [MaybeUninit::<u8>::uninit(); SCRATCH_BYTES];
    let stack = MemStack::new(&mut buf);
    if stack.can_hold(req) {
        f(stack)
    } else {
        let mut heap = MemBuffer::new(req);
        f(MemStack::new(&mut heap))
    }
}

/// Why a dense routine gave no result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DenseError {
    /// A Cholesky pivot was not positive.
    NotPositiveDefinite,
    /// The eigenvalue iteration did not converge.
    NoConvergence,
    /// The result holds a NaN or an infinity (a singular or non-finite input).
    NonFinite,
}

fn finite(v: &[f64]) -> Result<(), DenseError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(DenseError::NonFinite)
    }
}

/// Eigen-decomposition of the symmetric `n x n` matrix `a` (column-major; only its lower
/// triangle is read): the eigenvalues ascending into `values[..n]`, the unit eigenvector of
/// `values[k]` into column `k` of `vectors` (column-major `n x n`).
pub fn symmetric_eigen(
    a: &[f64],
    n: usize,
    values: &mut [f64],
    vectors: &mut [f64],
) -> Result<(), DenseError> {
    let a = MatRef::from_column_major_slice(&a[..n * n], n, n);
    let u = MatMut::from_column_major_slice_mut(&mut vectors[..n * n], n, n);
    let s = ColMut::from_slice_mut(&mut values[..n]).as_diagonal_mut();
    let req =
        self_adjoint_evd_scratch::<f64>(n, ComputeEigenvectors::Yes, Par::Seq, Default::default());
    with_stack(req, |stack| self_adjoint_evd(a, s, Some(u), Par::Seq, stack, Default::default()))
        .map_err(|_| DenseError::NoConvergence)?;
    finite(&values[..n])?;
    finite(&vectors[..n * n])
}

/// Factors the symmetric `n x n` matrix `a` in place into its Cholesky factor `L` (lower
/// triangle; the strict upper triangle is left as it was).
fn cholesky_in_place(a: &mut [f64], n: usize) -> Result<(), DenseError> {
    let a = MatMut::from_column_major_slice_mut(&mut a[..n * n], n, n);
    let req = llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
    match with_stack(req, |stack| {
        llt::factor::cholesky_in_place(a, Default::default(), Par::Seq, stack, Default::default())
    }) {
        Ok(_) => Ok(()),
        Err(_) => Err(DenseError::NotPositiveDefinite),
    }
}

/// Solves `A x = b` for the symmetric positive definite `n x n` matrix `a` (column-major, lower
/// triangle read, overwritten by its Cholesky factor); `b[..n]` is overwritten by `x` (and is
/// unspecified on an error).
pub fn cholesky_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> Result<(), DenseError> {
    cholesky_in_place(a, n)?;
    let l = MatRef::from_column_major_slice(&a[..n * n], n, n);
    let rhs = MatMut::from_column_major_slice_mut(&mut b[..n], n, 1);
    let req = llt::solve::solve_in_place_scratch::<f64>(n, 1, Par::Seq);
    with_stack(req, |stack| {
        llt::solve::solve_in_place_with_conj(l, Conj::No, rhs, Par::Seq, stack)
    });
    finite(&b[..n])
}

/// Solves `A x = b` for the square `n x n` matrix `a` (column-major, overwritten by its LU
/// factors) with partial pivoting; `b[..n]` is overwritten by `x`. A singular `A` gives
/// `Err(NonFinite)`.
pub fn lu_solve(a: &mut [f64], n: usize, b: &mut [f64]) -> Result<(), DenseError> {
    let mut perm = [0usize; MAX_DIM];
    let mut perm_inv = [0usize; MAX_DIM];
    assert!(n <= MAX_DIM, "lu_solve: {n} unknowns, at most {MAX_DIM}");
    let req = StackReq::any_of(&[
        lu::factor::lu_in_place_scratch::<usize, f64>(n, n, Par::Seq, Default::default()),
        lu::solve::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq),
    ]);
    with_stack(req, |stack| {
        let m = MatMut::from_column_major_slice_mut(&mut a[..n * n], n, n);
        let (_, p) = lu::factor::lu_in_place(
            m,
            &mut perm[..n],
            &mut perm_inv[..n],
            Par::Seq,
            stack,
            Default::default(),
        );
        let m = MatRef::from_column_major_slice(&a[..n * n], n, n);
        let rhs = MatMut::from_column_major_slice_mut(&mut b[..n], n, 1);
        lu::solve::solve_in_place_with_conj(m, m, p, Conj::No, rhs, Par::Seq, stack);
    });
    finite(&b[..n])
}

/// `A^-1` of the symmetric positive definite `n x n` matrix `a` (column-major, lower triangle
/// read, overwritten by its Cholesky factor) into `out` (column-major, both triangles).
pub fn spd_inverse(a: &mut [f64], n: usize, out: &mut [f64]) -> Result<(), DenseError> {
    cholesky_in_place(a, n)?;
    let l = MatRef::from_column_major_slice(&a[..n * n], n, n);
    let inv = MatMut::from_column_major_slice_mut(&mut out[..n * n], n, n);
    let req = llt::inverse::inverse_scratch::<f64>(n, Par::Seq);
    with_stack(req, |stack| llt::inverse::inverse(inv, l, Par::Seq, stack));
    // faer writes the lower triangle; mirror it.
    for c in 0..n {
        for r in 0..c {
            out[c * n + r] = out[r * n + c];
        }
    }
    finite(&out[..n * n])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::{DMatrix, DVector};

    /// A random symmetric positive definite matrix `B B^T + eps I`.
    fn spd(rng: &mut Rng, n: usize, eps: f64) -> DMatrix<f64> {
        let b = DMatrix::<f64>::from_fn(n, n, |_, _| rng.normal());
        &b * b.transpose() + DMatrix::<f64>::identity(n, n) * eps
    }

    #[test]
    fn every_workspace_up_to_max_dim_fits_the_stack_buffer() {
        let mut buf = [MaybeUninit::<u8>::uninit(); SCRATCH_BYTES];
        let stack = MemStack::new(&mut buf);
        for n in 1..=MAX_DIM {
            let reqs = [
                self_adjoint_evd_scratch::<f64>(
                    n,
                    ComputeEigenvectors::Yes,
                    Par::Seq,
                    Default::default(),
                ),
                llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()),
                llt::solve::solve_in_place_scratch::<f64>(n, 1, Par::Seq),
                llt::inverse::inverse_scratch::<f64>(n, Par::Seq),
                lu::factor::lu_in_place_scratch::<usize, f64>(n, n, Par::Seq, Default::default()),
                lu::solve::solve_in_place_scratch::<usize, f64>(n, 1, Par::Seq),
            ];
            for (k, req) in reqs.iter().enumerate() {
                assert!(stack.can_hold(*req), "n = {n}, requirement {k}: {req:?}");
            }
        }
    }

    #[test]
    fn eigen_matches_nalgebra_and_reconstructs() {
        let mut rng = Rng::new(31);
        for n in [3, 4, 6, 9, 12] {
            for _ in 0..20 {
                let a = spd(&mut rng, n, 0.0) - DMatrix::<f64>::identity(n, n) * 0.5 * n as f64;
                let (mut vals, mut vecs) = ([0.0; MAX_DIM], [0.0; MAX_DIM * MAX_DIM]);
                symmetric_eigen(a.as_slice(), n, &mut vals, &mut vecs).expect("converged");
                let mut reference: Vec<f64> =
                    a.clone().symmetric_eigen().eigenvalues.iter().copied().collect();
                reference.sort_by(f64::total_cmp);
                let scale = a.norm();
                for k in 0..n {
                    assert!(
                        (vals[k] - reference[k]).abs() < 1e-12 * scale,
                        "n {n} k {k}: {} vs {}",
                        vals[k],
                        reference[k]
                    );
                    let v = DVector::from_column_slice(&vecs[k * n..(k + 1) * n]);
                    assert!((v.norm() - 1.0).abs() < 1e-12);
                    assert!(
                        (&a * &v - &v * vals[k]).norm() < 1e-12 * scale,
                        "n {n} k {k}: A v != lambda v"
                    );
                }
                assert!(vals[..n].windows(2).all(|w| w[0] <= w[1]), "ascending");
            }
        }
    }

    #[test]
    fn solves_match_nalgebra() {
        let mut rng = Rng::new(32);
        for n in [3, 4, 6] {
            for _ in 0..50 {
                let a = spd(&mut rng, n, 1e-3);
                let b = DVector::<f64>::from_fn(n, |_, _| rng.normal());
                let want = a.clone().cholesky().unwrap().solve(&b);
                let tol = 1e-9 * (1.0 + want.norm());
                let mut x = b.clone();
                cholesky_solve(a.clone().as_mut_slice(), n, x.as_mut_slice()).unwrap();
                assert!((&x - &want).norm() < tol, "cholesky n {n}");
                let mut x = b.clone();
                lu_solve(a.clone().as_mut_slice(), n, x.as_mut_slice()).unwrap();
                assert!((&x - &want).norm() < tol, "lu n {n}");
                let mut inv = vec![0.0; n * n];
                spd_inverse(a.clone().as_mut_slice(), n, &mut inv).unwrap();
                let inv = DMatrix::from_column_slice(n, n, &inv);
                let want_inv = a.clone().cholesky().unwrap().inverse();
                assert!(
                    (&inv - &want_inv).norm() < 1e-9 * (1.0 + want_inv.norm()),
                    "inverse n {n}"
                );
                assert!((&inv - inv.transpose()).norm() == 0.0);
            }
        }
    }

    #[test]
    fn indefinite_and_singular_are_reported() {
        let mut a = [1.0, 0.0, 0.0, -1.0]; // diag(1, -1)
        let mut b = [1.0, 1.0];
        assert_eq!(cholesky_solve(&mut a, 2, &mut b), Err(DenseError::NotPositiveDefinite));
        let mut a = [1.0, 0.0, 0.0, -1.0];
        let mut b = [1.0, 1.0];
        assert!(lu_solve(&mut a, 2, &mut b).is_ok() && b == [1.0, -1.0]);
        let mut a = [1.0, 2.0, 2.0, 4.0]; // rank 1
        let mut b = [1.0, 1.0];
        assert_eq!(lu_solve(&mut a, 2, &mut b), Err(DenseError::NonFinite));
        let mut out = [0.0; 4];
        assert_eq!(spd_inverse(&mut [0.0; 4], 2, &mut out), Err(DenseError::NotPositiveDefinite));
        let mut a = [f64::NAN; 9];
        assert!(symmetric_eigen(&a.clone(), 3, &mut [0.0; 3], &mut a).is_err());
    }
}
