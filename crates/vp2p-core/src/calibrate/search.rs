//! Maximising the score: Nelder-Mead in six dimensions, bounded, from several starts.
//!
//! Contract: the pose is searched as an offset `x` from a centre `cam_from_lidar_0`:
//! `cam_from_lidar(x) = [R(x[0..3]) | x[3..6]] * cam_from_lidar_0`, the rotation a rotation
//! vector in degrees about the camera's axes (x right, y down, z forward: `x[2]` turns about
//! the optical axis), the translation in metres in the camera's frame (`x[5]` moves along the
//! optical axis). [`nelder_mead`] maximises `f` from a start with a given initial step per
//! axis; a point outside the bounds (`|rotation| <= max_rotation_deg`, `|translation| <=
//! max_translation_m`) scores `-inf`. It stops when the simplex's spread in score falls
//! under `f_tolerance`, or its size under `x_tolerance` of its starting step, or after
//! `max_evaluations`.

use nalgebra::{Translation3, UnitQuaternion, Vector3};

use crate::geometry::Rigid3;

/// The pose at offset `x` from `centre` (module header).
pub fn pose_at(centre: &Rigid3, x: &[f64; 6]) -> Rigid3 {
    let rot = UnitQuaternion::from_scaled_axis(Vector3::new(x[0], x[1], x[2]).map(f64::to_radians));
    let delta = Rigid3::from_parts(Translation3::new(x[3], x[4], x[5]), rot);
    delta * centre
}

/// The offset of `pose` from `centre`: the inverse of [`pose_at`].
pub fn offset_of(centre: &Rigid3, pose: &Rigid3) -> [f64; 6] {
    let delta = pose * centre.inverse();
    let r = delta.rotation.scaled_axis().map(f64::to_degrees);
    let t = delta.translation.vector;
    [r.x, r.y, r.z, t.x, t.y, t.z]
}

/// The search box around the centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    pub max_rotation_deg: f64,
    pub max_translation_m: f64,
}

impl Bounds {
    pub fn contains(&self, x: &[f64; 6]) -> bool {
        let r = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
        let t = (x[3] * x[3] + x[4] * x[4] + x[5] * x[5]).sqrt();
        r <= self.max_rotation_deg && t <= self.max_translation_m
    }
}

/// When one run stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopRule {
    pub max_evaluations: usize,
    pub f_tolerance: f64,
    pub x_tolerance: f64,
}

/// The best point found and what it cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchResult {
    pub x: [f64; 6],
    pub value: f64,
    pub evaluations: usize,
}

/// Maximises `f` inside `bounds` from `start` (module header).
pub fn nelder_mead(
    f: &mut dyn FnMut(&[f64; 6]) -> f64,
    start: [f64; 6],
    step: [f64; 6],
    bounds: &Bounds,
    stop: &StopRule,
) -> SearchResult {
    let mut evals = 0usize;
    let mut eval = |x: &[f64; 6], evals: &mut usize| -> f64 {
        *evals += 1;
        if bounds.contains(x) {
            let v = f(x);
            if v.is_finite() {
                return v;
            }
        }
        f64::NEG_INFINITY
    };
    let mut simplex: Vec<([f64; 6], f64)> = Vec::with_capacity(7);
    let v0 = eval(&start, &mut evals);
    simplex.push((start, v0));
    for a in 0..6 {
        let mut x = start;
        x[a] += step[a];
        if !bounds.contains(&x) {
            x[a] = start[a] - step[a];
        }
        let v = eval(&x, &mut evals);
        simplex.push((x, v));
    }
    let size0: f64 = step.iter().map(|s| s.abs()).fold(0.0, f64::max);
    loop {
        // Best first.
        simplex.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap_or(std::cmp::Ordering::Equal));
        let (best, worst) = (simplex[0].1, simplex[6].1);
        let size = simplex[1..]
            .iter()
            .map(|(x, _)| {
                x.iter()
                    .zip(&simplex[0].0)
                    .zip(&step)
                    .map(|((a, b), s)| (a - b).abs() / s.abs().max(1e-12))
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        let spread_small =
            best.is_finite() && worst.is_finite() && (best - worst).abs() <= stop.f_tolerance;
        if evals >= stop.max_evaluations || spread_small || size * size0 <= stop.x_tolerance * size0
        {
            break;
        }
        let mut centroid = [0.0; 6];
        for (x, _) in &simplex[..6] {
            for a in 0..6 {
                centroid[a] += x[a] / 6.0;
            }
        }
        let along = |t: f64| -> [f64; 6] {
            let mut p = [0.0; 6];
            for a in 0..6 {
                p[a] = centroid[a] + t * (simplex[6].0[a] - centroid[a]);
            }
            p
        };
        let xr = along(-1.0);
        let vr = eval(&xr, &mut evals);
        if vr > simplex[0].1 {
            let xe = along(-2.0);
            let ve = eval(&xe, &mut evals);
            simplex[6] = if ve > vr { (xe, ve) } else { (xr, vr) };
        } else if vr > simplex[5].1 {
            simplex[6] = (xr, vr);
        } else {
            let (xc, vc) = if vr > simplex[6].1 {
                let xc = along(-0.5);
                (xc, eval(&xc, &mut evals))
            } else {
                let xc = along(0.5);
                (xc, eval(&xc, &mut evals))
            };
            if vc > simplex[6].1.max(vr) {
                simplex[6] = (xc, vc);
            } else {
                // Shrink towards the best.
                let b = simplex[0].0;
                for s in simplex.iter_mut().skip(1) {
                    for (x, best) in s.0.iter_mut().zip(&b) {
                        *x = best + 0.5 * (*x - best);
                    }
                    s.1 = eval(&s.0, &mut evals);
                }
            }
        }
    }
    simplex.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap_or(std::cmp::Ordering::Equal));
    SearchResult { x: simplex[0].0, value: simplex[0].1, evaluations: evals }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_peak_of_a_smooth_bowl_inside_the_bounds() {
        let peak = [1.5, -0.7, 0.3, 0.12, -0.05, 0.2];
        let scale = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1];
        let mut f =
            |x: &[f64; 6]| -(0..6).map(|a| ((x[a] - peak[a]) / scale[a]).powi(2)).sum::<f64>();
        let bounds = Bounds { max_rotation_deg: 5.0, max_translation_m: 0.5 };
        let stop = StopRule { max_evaluations: 4000, f_tolerance: 1e-14, x_tolerance: 1e-7 };
        let r = nelder_mead(&mut f, [0.0; 6], [1.0, 1.0, 1.0, 0.1, 0.1, 0.1], &bounds, &stop);
        for a in 0..6 {
            assert!((r.x[a] - peak[a]).abs() < 1e-3 * scale[a].max(0.1), "{a}: {:?}", r.x);
        }
        // A peak outside the box: the result stays inside it.
        let mut g = |x: &[f64; 6]| -((x[3] - 2.0).powi(2));
        let r = nelder_mead(&mut g, [0.0; 6], [1.0, 1.0, 1.0, 0.1, 0.1, 0.1], &bounds, &stop);
        assert!(bounds.contains(&r.x) && (r.x[3] - 0.5).abs() < 0.05, "{:?}", r.x);
    }

    #[test]
    fn offsets_and_poses_are_inverse() {
        let centre = crate::geometry::rigid_from_parts(
            &UnitQuaternion::from_scaled_axis(Vector3::new(1.2, -0.4, 0.3))
                .to_rotation_matrix()
                .into_inner(),
            &Vector3::new(0.3, -0.1, 1.0),
        );
        let x = [2.0, -1.0, 0.5, 0.1, 0.2, -0.3];
        let back = offset_of(&centre, &pose_at(&centre, &x));
        for a in 0..6 {
            assert!((back[a] - x[a]).abs() < 1e-9, "{back:?}");
        }
    }
}
