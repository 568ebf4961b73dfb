//! The calibration benchmark's starting guesses: the truth turned by `theta` about a random
//! axis (uniform on the sphere) and moved by `d` in a random direction (uniform on the sphere),
//! both in the camera's frame, seeded.
//!
//! `guess = [R(theta, axis) | d * dir] * truth`, the offset convention of [`super::search`].

use nalgebra::Vector3;

use super::search::pose_at;
use crate::geometry::Rigid3;
use crate::rng::Rng;

/// A direction uniform on the unit sphere.
pub fn unit_vector(rng: &mut Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let n = v.norm();
        if n > 1e-9 {
            return v / n;
        }
    }
}

/// An offset of exactly `theta_deg` and `d_m` in random directions.
pub fn random_offset(rng: &mut Rng, theta_deg: f64, d_m: f64) -> [f64; 6] {
    let a = unit_vector(rng) * theta_deg;
    let t = unit_vector(rng) * d_m;
    [a.x, a.y, a.z, t.x, t.y, t.z]
}

/// The seeded starting guess of the benchmark for `truth` at level `(theta_deg, d_m)`.
pub fn perturbed_guess(truth: &Rigid3, theta_deg: f64, d_m: f64, seed: u64) -> Rigid3 {
    let mut rng = Rng::from_parts(&[
        &seed.to_le_bytes(),
        b"calibrate-bench",
        &theta_deg.to_le_bytes(),
        &d_m.to_le_bytes(),
    ]);
    pose_at(truth, &random_offset(&mut rng, theta_deg, d_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::pose_error;

    #[test]
    fn guesses_are_at_the_level_and_seeded() {
        let truth = crate::geometry::rigid_from_parts(
            &nalgebra::Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0),
            &Vector3::new(0.06, -0.08, -0.27),
        );
        for seed in 0..20 {
            let g = perturbed_guess(&truth, 5.0, 0.25, seed);
            let e = pose_error(&g, &truth);
            assert!((e.rre_geodesic_deg - 5.0).abs() < 1e-6, "{e:?}");
            assert_eq!(g, perturbed_guess(&truth, 5.0, 0.25, seed));
        }
        assert_ne!(perturbed_guess(&truth, 5.0, 0.25, 1), perturbed_guess(&truth, 5.0, 0.25, 2));
    }
}
