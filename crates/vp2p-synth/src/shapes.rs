//! Geometric primitives, ray intersection and distance to the surface.
//!
//! World frame of a scene: x and y on the ground, z up, metres. Every scene object is made of
//! three shapes: boxes turned about the vertical axis (road slabs, facades, car bodies, signs),
//! capped cylinders of any axis (poles, trunks, wheels) and axis-aligned ellipsoids (tree
//! crowns). The camera and the LiDAR see exactly these shapes.

use nalgebra::{Point3, Vector3};

pub type V3 = Vector3<f64>;
pub type P3 = Point3<f64>;

/// A ray `origin + t * dir`, `dir` of unit length, so `t` is a distance in metres.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub origin: P3,
    pub dir: V3,
}

/// An axis-aligned bounding box.
#[derive(Clone, Copy, Debug)]
pub struct Aabb {
    pub min: P3,
    pub max: P3,
}

impl Aabb {
    pub fn empty() -> Self {
        Self {
            min: P3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY),
            max: P3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
        }
    }
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.inf(&o.min), max: self.max.sup(&o.max) }
    }
    pub fn grow(&mut self, p: &P3) {
        self.min = self.min.inf(p);
        self.max = self.max.sup(p);
    }
    pub fn centroid(&self) -> P3 {
        nalgebra::center(&self.min, &self.max)
    }
    /// Half the surface area (the SAH cost only needs proportions).
    pub fn half_area(&self) -> f64 {
        let e = self.max - self.min;
        if e.x < 0.0 {
            return 0.0;
        }
        e.x * e.y + e.y * e.z + e.z * e.x
    }
    /// Entry distance of a ray given its inverse direction, if it meets the box within `[tmin, tmax]`.
    #[inline]
    pub fn hit(&self, o: &P3, inv_d: &V3, tmin: f64, tmax: f64) -> Option<f64> {
        let mut t0 = tmin;
        let mut t1 = tmax;
        for a in 0..3 {
            let ta = (self.min[a] - o[a]) * inv_d[a];
            let tb = (self.max[a] - o[a]) * inv_d[a];
            let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
            // NaN (0 * inf on a slab boundary) leaves the interval unchanged.
            if lo > t0 {
                t0 = lo;
            }
            if hi < t1 {
                t1 = hi;
            }
        }
        (t0 <= t1).then_some(t0)
    }
}

/// A shape in world coordinates.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// A box of half-extents `half` along its local axes (x along, y across, z up), centred at
    /// `center`, turned by the yaw angle (`cos_yaw`, `sin_yaw`) about the world z axis.
    Box { center: P3, half: V3, cos_yaw: f64, sin_yaw: f64 },
    /// A capped cylinder from `base` along the unit `axis` for `length` metres.
    Cylinder { base: P3, axis: V3, length: f64, radius: f64 },
    /// An axis-aligned ellipsoid.
    Ellipsoid { center: P3, radii: V3 },
}

/// Where a ray meets a shape.
#[derive(Clone, Copy, Debug)]
pub struct ShapeHit {
    /// Distance along the ray.
    pub t: f64,
    /// Outward unit normal, world frame.
    pub normal: V3,
    /// The hit point in the shape's own frame (box: relative to its centre, x along, y across,
    /// z up; cylinder: (axial distance, arc length, radius on the side or minus the distance
    /// from the axis on a cap); ellipsoid: relative to its centre).
    pub local: P3,
    /// The outward normal in the shape's own frame (boxes; the world normal otherwise).
    pub local_normal: V3,
}

impl Shape {
    pub fn boxed(center: P3, half: V3, yaw: f64) -> Shape {
        Shape::Box { center, half, cos_yaw: yaw.cos(), sin_yaw: yaw.sin() }
    }

    /// A cylinder given its two end-cap centres.
    pub fn cylinder(a: P3, b: P3, radius: f64) -> Shape {
        let v = b - a;
        let length = v.norm();
        Shape::Cylinder { base: a, axis: v / length, length, radius }
    }

    pub fn aabb(&self) -> Aabb {
        match *self {
            Shape::Box { center, half, cos_yaw, sin_yaw } => {
                let ex = half.x * cos_yaw.abs() + half.y * sin_yaw.abs();
                let ey = half.x * sin_yaw.abs() + half.y * cos_yaw.abs();
                let e = V3::new(ex, ey, half.z);
                Aabb { min: center - e, max: center + e }
            }
            Shape::Cylinder { base, axis, length, radius } => {
                let top = base + axis * length;
                // Extent of a disc of normal `axis`: radius * sqrt(1 - axis_i^2) per axis.
                let e = V3::new(
                    radius * (1.0 - axis.x * axis.x).max(0.0).sqrt(),
                    radius * (1.0 - axis.y * axis.y).max(0.0).sqrt(),
                    radius * (1.0 - axis.z * axis.z).max(0.0).sqrt(),
                );
                Aabb { min: base.inf(&top) - e, max: base.sup(&top) + e }
            }
            Shape::Ellipsoid { center, radii } => Aabb { min: center - radii, max: center + radii },
        }
    }

    /// The nearest intersection with `t` in `(tmin, tmax)`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<ShapeHit> {
        match *self {
            Shape::Box { center, half, cos_yaw: c, sin_yaw: s } => {
                let rel = ray.origin - center;
                let lo = V3::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z);
                let ld = V3::new(
                    c * ray.dir.x + s * ray.dir.y,
                    -s * ray.dir.x + c * ray.dir.y,
                    ray.dir.z,
                );
                let (mut t_near, mut t_far) = (f64::NEG_INFINITY, f64::INFINITY);
                let (mut ax_near, mut ax_far) = (0usize, 0usize);
                for a in 0..3 {
                    if ld[a].abs() < 1e-12 {
                        if lo[a].abs() > half[a] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ld[a];
                    let t1 = (-half[a] - lo[a]) * inv;
                    let t2 = (half[a] - lo[a]) * inv;
                    let (a1, a2) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                    if a1 > t_near {
                        t_near = a1;
                        ax_near = a;
                    }
                    if a2 < t_far {
                        t_far = a2;
                        ax_far = a;
                    }
                }
                if t_near > t_far {
                    return None;
                }
                let (t, axis, sign) = if t_near > tmin && t_near < tmax {
                    (t_near, ax_near, -ld[ax_near].signum())
                } else if t_far > tmin && t_far < tmax && t_near <= tmin {
                    (t_far, ax_far, ld[ax_far].signum())
                } else {
                    return None;
                };
                let mut ln = V3::zeros();
                ln[axis] = sign;
                let mut local = P3::from(lo + ld * t);
                local[axis] = sign * half[axis];
                let normal = V3::new(c * ln.x - s * ln.y, s * ln.x + c * ln.y, ln.z);
                Some(ShapeHit { t, normal, local, local_normal: ln })
            }
            Shape::Cylinder { base, axis, length, radius } => {
                let oc = ray.origin - base;
                let d_ax = ray.dir.dot(&axis);
                let o_ax = oc.dot(&axis);
                let dp = ray.dir - axis * d_ax;
                let op = oc - axis * o_ax;
                let mut best: Option<(f64, V3, f64, bool)> = None;
                let mut consider = |t: f64, n: V3, ax: f64, cap: bool| {
                    if t > tmin && t < tmax && best.is_none_or(|b| t < b.0) {
                        best = Some((t, n, ax, cap));
                    }
                };
                let a = dp.norm_squared();
                if a > 1e-18 {
                    let b = op.dot(&dp);
                    let cc = op.norm_squared() - radius * radius;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        for t in [(-b - sq) / a, (-b + sq) / a] {
                            let ax = o_ax + t * d_ax;
                            if (0.0..=length).contains(&ax) {
                                consider(t, (op + dp * t) / radius, ax, false);
                            }
                        }
                    }
                }
                if d_ax.abs() > 1e-12 {
                    for (cap, n) in [(0.0, -axis), (length, axis)] {
                        let t = (cap - o_ax) / d_ax;
                        if (op + dp * t).norm_squared() <= radius * radius {
                            consider(t, n, cap, true);
                        }
                    }
                }
                let (t, normal, ax, on_cap) = best?;
                // Arc coordinate around the axis, from a reference direction perpendicular to it.
                let refd = if axis.z.abs() < 0.9 { V3::z() } else { V3::x() };
                let e1 = (refd - axis * refd.dot(&axis)).normalize();
                let e2 = axis.cross(&e1);
                let radial = op + dp * t;
                let ang = radial.dot(&e2).atan2(radial.dot(&e1));
                let z = if on_cap { -radial.norm() } else { radius };
                Some(ShapeHit {
                    t,
                    normal,
                    local: P3::new(ax, ang * radius, z),
                    local_normal: normal,
                })
            }
            Shape::Ellipsoid { center, radii } => {
                let o = (ray.origin - center).component_div(&radii);
                let d = ray.dir.component_div(&radii);
                let a = d.norm_squared();
                let b = o.dot(&d);
                let c = o.norm_squared() - 1.0;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let t =
                    [(-b - sq) / a, (-b + sq) / a].into_iter().find(|&t| t > tmin && t < tmax)?;
                let local = P3::from((ray.origin - center) + ray.dir * t);
                let normal = local.coords.component_div(&radii.component_mul(&radii)).normalize();
                Some(ShapeHit { t, normal, local, local_normal: normal })
            }
        }
    }

    /// Distance from `p` to the shape's surface: exact for boxes and cylinders; for ellipsoids the
    /// deviation from the implicit surface scaled by the smallest radius (zero exactly on it).
    pub fn surface_distance(&self, p: &P3) -> f64 {
        match *self {
            Shape::Box { center, half, cos_yaw: c, sin_yaw: s } => {
                let rel = p - center;
                let l = V3::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z);
                let q = l.abs() - half;
                let outside = q.sup(&V3::zeros()).norm();
                let inside = q.max().min(0.0);
                (outside + inside).abs()
            }
            Shape::Cylinder { base, axis, length, radius } => {
                let rel = p - base;
                let ax = rel.dot(&axis);
                let r = (rel - axis * ax).norm();
                let dr = r - radius;
                let da = (ax - length / 2.0).abs() - length / 2.0;
                let outside = (dr.max(0.0).powi(2) + da.max(0.0).powi(2)).sqrt();
                let inside = dr.max(da).min(0.0);
                (outside + inside).abs()
            }
            Shape::Ellipsoid { center, radii } => {
                let l = (p - center).component_div(&radii);
                (l.norm() - 1.0).abs() * radii.min()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(o: [f64; 3], d: [f64; 3]) -> Ray {
        Ray { origin: P3::new(o[0], o[1], o[2]), dir: V3::new(d[0], d[1], d[2]).normalize() }
    }

    #[test]
    fn turned_box_hit_point_is_on_its_surface() {
        let b = Shape::boxed(P3::new(5.0, 1.0, 1.0), V3::new(2.0, 0.5, 1.0), 0.6);
        let r = ray([0.0, 0.0, 1.2], [1.0, 0.2, 0.0]);
        let h = b.intersect(&r, 1e-6, 100.0).unwrap();
        let p = r.origin + r.dir * h.t;
        assert!(b.surface_distance(&p) < 1e-9);
        assert!(h.normal.dot(&r.dir) < 0.0);
        assert!(b.intersect(&ray([0.0, 0.0, 5.0], [1.0, 0.0, 0.0]), 1e-6, 100.0).is_none());
        // From inside, the exit face.
        let h = b.intersect(&ray([5.0, 1.0, 1.0], [0.0, 0.0, 1.0]), 1e-6, 100.0).unwrap();
        assert!((h.t - 1.0).abs() < 1e-12);
    }

    #[test]
    fn cylinder_side_and_cap_hits_are_on_its_surface() {
        let c = Shape::cylinder(P3::new(0.0, 0.0, 0.0), P3::new(0.0, 0.0, 3.0), 0.5);
        let r = ray([-4.0, 0.1, 1.0], [1.0, 0.0, 0.0]);
        let h = c.intersect(&r, 1e-6, 100.0).unwrap();
        assert!(c.surface_distance(&(r.origin + r.dir * h.t)) < 1e-9);
        let r = ray([0.2, 0.0, 6.0], [0.0, 0.0, -1.0]);
        let h = c.intersect(&r, 1e-6, 100.0).unwrap();
        assert!((h.t - 3.0).abs() < 1e-12 && h.normal.z > 0.99);
        let w = Shape::cylinder(P3::new(0.0, -1.0, 0.4), P3::new(0.0, 1.0, 0.4), 0.3);
        let r = ray([-3.0, 0.5, 0.3], [1.0, 0.0, 0.05]);
        let h = w.intersect(&r, 1e-6, 100.0).unwrap();
        assert!(w.surface_distance(&(r.origin + r.dir * h.t)) < 1e-9);
        let bb = w.aabb();
        assert!((bb.max.z - 0.7).abs() < 1e-12 && (bb.max.y - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ellipsoid_hit_satisfies_its_equation() {
        let e = Shape::Ellipsoid { center: P3::new(3.0, 0.0, 4.0), radii: V3::new(2.0, 1.5, 2.5) };
        let r = ray([0.0, 0.0, 1.7], [1.0, 0.1, 0.6]);
        let h = e.intersect(&r, 1e-6, 100.0).unwrap();
        assert!(e.surface_distance(&(r.origin + r.dir * h.t)) < 1e-9);
    }
}
