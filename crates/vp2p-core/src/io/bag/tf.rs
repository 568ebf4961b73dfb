//! The static transforms of a recording (`/tf_static`, `tf2_msgs/TFMessage`): a tree of frames,
//! each `TransformStamped` giving `parent_from_child` (its header's `frame_id` is the parent).
//! [`StaticTransforms::target_from_source`] chains them, either way along each edge, into the
//! transform from one frame to another (the camera's from the LiDAR's: a starting guess).

use std::collections::{HashMap, VecDeque};

use nalgebra::{Quaternion, Translation3, UnitQuaternion};

use super::messages::TransformMsg;
use crate::geometry::Rigid3;

/// Largest difference of a quaternion's norm from 1 accepted (it is then normalised).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

#[derive(Clone, Debug, Default)]
pub struct StaticTransforms {
    /// `(parent, child) -> parent_from_child`; a later message replaces an earlier one.
    edges: HashMap<(String, String), Rigid3>,
}

impl StaticTransforms {
    /// Adds the transforms of one message; a quaternion that is not a rotation is refused.
    pub fn add(&mut self, msgs: &[TransformMsg]) -> Result<(), String> {
        for t in msgs {
            let [x, y, z, w] = t.rotation_xyzw;
            let q = Quaternion::new(w, x, y, z);
            let n = q.norm();
            let finite = t.translation.iter().chain(&t.rotation_xyzw).all(|v| v.is_finite());
            if !finite || (n - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                return Err(format!(
                    "transform {} -> {}: rotation ({x}, {y}, {z}, {w}) is not a unit quaternion",
                    t.header.frame_id, t.child_frame_id
                ));
            }
            let [tx, ty, tz] = t.translation;
            let iso = Rigid3::from_parts(
                Translation3::new(tx, ty, tz),
                UnitQuaternion::from_quaternion(q),
            );
            self.edges.insert((t.header.frame_id.clone(), t.child_frame_id.clone()), iso);
        }
        Ok(())
    }

    /// The `(parent, child)` frame names of every transform, sorted.
    pub fn edges(&self) -> Vec<(String, String)> {
        let mut e: Vec<_> = self.edges.keys().cloned().collect();
        e.sort();
        e
    }

    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// `target_from_source` through the tree, `None` when no chain joins the two frames.
    pub fn target_from_source(&self, target: &str, source: &str) -> Option<Rigid3> {
        if target == source {
            return Some(Rigid3::identity());
        }
        // Breadth-first from the source: `found[f]` is `f_from_source`.
        let mut found: HashMap<&str, Rigid3> = HashMap::from([(source, Rigid3::identity())]);
        let mut queue = VecDeque::from([source]);
        while let Some(f) = queue.pop_front() {
            let f_from_source = found[f];
            for ((parent, child), parent_from_child) in &self.edges {
                let (next, next_from_f) = if child == f {
                    (parent.as_str(), *parent_from_child)
                } else if parent == f {
                    (child.as_str(), parent_from_child.inverse())
                } else {
                    continue;
                };
                if found.contains_key(next) {
                    continue;
                }
                found.insert(next, next_from_f * f_from_source);
                if next == target {
                    return Some(found[next]);
                }
                queue.push_back(next);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::super::messages::Header;
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn tf(parent: &str, child: &str, t: [f64; 3], q: UnitQuaternion<f64>) -> TransformMsg {
        TransformMsg {
            header: Header { sec: 0, nanosec: 0, frame_id: parent.into() },
            child_frame_id: child.into(),
            translation: t,
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }

    #[test]
    fn chains_up_and_down_the_tree() {
        // base -> velo and base -> camera: camera_from_velo = inverse(base_from_camera) * base_from_velo.
        let q1 = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let q2 = UnitQuaternion::from_euler_angles(-1.5, 0.05, -1.6);
        let mut s = StaticTransforms::default();
        s.add(&[
            tf("base", "velo", [1.0, 0.0, 1.7], q1),
            tf("base", "camera", [1.2, 0.3, 1.6], q2),
        ])
        .unwrap();
        let c_from_v = s.target_from_source("camera", "velo").unwrap();
        let p = Point3::new(5.0, -2.0, 0.5);
        let base_p = Translation3::new(1.0, 0.0, 1.7) * (q1 * p);
        let want = q2.inverse() * (base_p - Vector3::new(1.2, 0.3, 1.6));
        assert!((c_from_v * p - want).norm() < 1e-12);
        let v_from_c = s.target_from_source("velo", "camera").unwrap();
        assert!((v_from_c * c_from_v * p - p).norm() < 1e-12);
        assert!(s.target_from_source("camera", "imu").is_none());
    }

    #[test]
    fn refuses_a_quaternion_that_is_no_rotation() {
        let mut s = StaticTransforms::default();
        let mut t = tf("a", "b", [0.0; 3], UnitQuaternion::identity());
        t.rotation_xyzw = [0.0, 0.0, 0.0, 2.0];
        assert!(s.add(&[t]).unwrap_err().contains("not a unit quaternion"));
    }
}
