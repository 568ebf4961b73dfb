//! A bounding volume hierarchy over shapes: binned surface-area-heuristic build, ordered
//! stack traversal for the nearest hit and an any-hit query for shadow rays.

use crate::shapes::{Aabb, Ray, Shape, ShapeHit, P3, V3};

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first index into `order`; interior: index of the second child (the first child
    /// follows its parent).
    start_or_right: u32,
    /// Number of shapes in a leaf; 0 for an interior node.
    count: u32,
}

/// A BVH over a slice of shapes (it stores indices, not the shapes).
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const BINS: usize = 12;
const MAX_LEAF: usize = 4;

impl Bvh {
    pub fn build(shapes: &[Shape]) -> Bvh {
        let boxes: Vec<Aabb> = shapes.iter().map(|s| s.aabb()).collect();
        let centres: Vec<P3> = boxes.iter().map(|b| b.centroid()).collect();
        let mut order: Vec<u32> = (0..shapes.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * shapes.len().max(1));
        if !shapes.is_empty() {
            build_node(&boxes, &centres, &mut order, 0, 0, &mut nodes);
        }
        Bvh { nodes, order }
    }

    /// The nearest hit with `t` in `(tmin, tmax)` and the index of the shape hit.
    pub fn intersect(
        &self,
        shapes: &[Shape],
        ray: &Ray,
        tmin: f64,
        mut tmax: f64,
    ) -> Option<(u32, ShapeHit)> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv = V3::new(1.0 / ray.dir.x, 1.0 / ray.dir.y, 1.0 / ray.dir.z);
        let mut best = None;
        // Nodes still to visit with the distance at which the ray enters their bounds.
        let mut stack = [(0u32, 0.0f64); 64];
        let mut sp = 0usize;
        let mut node = 0u32;
        self.nodes[0].bounds.hit(&ray.origin, &inv, tmin, tmax)?;
        loop {
            let n = &self.nodes[node as usize];
            if n.count > 0 {
                for &i in
                    &self.order[n.start_or_right as usize..(n.start_or_right + n.count) as usize]
                {
                    if let Some(h) = shapes[i as usize].intersect(ray, tmin, tmax) {
                        tmax = h.t;
                        best = Some((i, h));
                    }
                }
            } else {
                let (a, b) = (node + 1, n.start_or_right);
                let ta = self.nodes[a as usize].bounds.hit(&ray.origin, &inv, tmin, tmax);
                let tb = self.nodes[b as usize].bounds.hit(&ray.origin, &inv, tmin, tmax);
                match (ta, tb) {
                    (Some(x), Some(y)) => {
                        let (near, far, t_far) = if x <= y { (a, b, y) } else { (b, a, x) };
                        stack[sp] = (far, t_far);
                        sp += 1;
                        node = near;
                        continue;
                    }
                    (Some(_), None) => {
                        node = a;
                        continue;
                    }
                    (None, Some(_)) => {
                        node = b;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            // Pop, skipping nodes that the shortened ray no longer reaches.
            loop {
                if sp == 0 {
                    return best;
                }
                sp -= 1;
                let (cand, t_enter) = stack[sp];
                if t_enter <= tmax {
                    node = cand;
                    break;
                }
            }
        }
    }

    /// Whether any shape blocks the ray within `(tmin, tmax)`.
    pub fn occluded(&self, shapes: &[Shape], ray: &Ray, tmin: f64, tmax: f64) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let inv = V3::new(1.0 / ray.dir.x, 1.0 / ray.dir.y, 1.0 / ray.dir.z);
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let idx = stack[sp];
            let n = &self.nodes[idx as usize];
            if n.bounds.hit(&ray.origin, &inv, tmin, tmax).is_none() {
                continue;
            }
            if n.count > 0 {
                for &i in
                    &self.order[n.start_or_right as usize..(n.start_or_right + n.count) as usize]
                {
                    if shapes[i as usize].intersect(ray, tmin, tmax).is_some() {
                        return true;
                    }
                }
            } else {
                stack[sp] = idx + 1;
                stack[sp + 1] = n.start_or_right;
                sp += 2;
            }
        }
        false
    }
}

/// Depth limit: traversal stacks hold 64 entries, so deeper subtrees become (large) leaves.
const MAX_DEPTH: usize = 48;

fn build_node(
    boxes: &[Aabb],
    centres: &[P3],
    order: &mut [u32],
    offset: u32,
    depth: usize,
    nodes: &mut Vec<Node>,
) {
    let mut bounds = Aabb::empty();
    let mut cbounds = Aabb::empty();
    for &i in order.iter() {
        bounds = bounds.union(&boxes[i as usize]);
        cbounds.grow(&centres[i as usize]);
    }
    let me = nodes.len();
    nodes.push(Node { bounds, start_or_right: offset, count: order.len() as u32 });
    if order.len() <= MAX_LEAF || depth >= MAX_DEPTH {
        return;
    }
    let ext = cbounds.max - cbounds.min;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    if ext[axis] <= 1e-9 {
        return;
    }
    // Binned SAH along the widest centroid axis.
    let lo = cbounds.min[axis];
    let k = BINS as f64 / ext[axis];
    let bin_of = |i: u32| (((centres[i as usize][axis] - lo) * k) as usize).min(BINS - 1);
    let mut bin_box = [Aabb::empty(); BINS];
    let mut bin_n = [0usize; BINS];
    for &i in order.iter() {
        let b = bin_of(i);
        bin_box[b] = bin_box[b].union(&boxes[i as usize]);
        bin_n[b] += 1;
    }
    let mut best = (f64::INFINITY, 0usize);
    for split in 1..BINS {
        let (mut lb, mut rb) = (Aabb::empty(), Aabb::empty());
        let (mut ln, mut rn) = (0, 0);
        for b in 0..split {
            lb = lb.union(&bin_box[b]);
            ln += bin_n[b];
        }
        for b in split..BINS {
            rb = rb.union(&bin_box[b]);
            rn += bin_n[b];
        }
        if ln == 0 || rn == 0 {
            continue;
        }
        let cost = lb.half_area() * ln as f64 + rb.half_area() * rn as f64;
        if cost < best.0 {
            best = (cost, split);
        }
    }
    let leaf_cost = bounds.half_area() * order.len() as f64;
    if !best.0.is_finite() || (best.0 >= leaf_cost && order.len() <= 2 * MAX_LEAF) {
        return;
    }
    // Partition in place.
    let mut mid = 0;
    for j in 0..order.len() {
        if bin_of(order[j]) < best.1 {
            order.swap(j, mid);
            mid += 1;
        }
    }
    nodes[me].count = 0;
    let (left, right) = order.split_at_mut(mid);
    build_node(boxes, centres, left, offset, depth + 1, nodes);
    nodes[me].start_or_right = nodes.len() as u32;
    build_node(boxes, centres, right, offset + mid as u32, depth + 1, nodes);
}

#[cfg(test)]
mod tests {
    use super::*;
    use vp2p_core::rng::Rng;

    #[test]
    fn matches_brute_force_on_random_shapes() {
        let mut rng = Rng::new(5);
        let mut shapes = Vec::new();
        for _ in 0..300 {
            let c = P3::new(
                rng.uniform_in(-50.0, 50.0),
                rng.uniform_in(-50.0, 50.0),
                rng.uniform_in(0.0, 10.0),
            );
            shapes.push(match rng.below(3) {
                0 => Shape::boxed(
                    c,
                    V3::new(
                        rng.uniform_in(0.1, 5.0),
                        rng.uniform_in(0.1, 2.0),
                        rng.uniform_in(0.1, 3.0),
                    ),
                    rng.uniform_in(0.0, 6.3),
                ),
                1 => Shape::cylinder(
                    c,
                    c + V3::new(rng.normal(), rng.normal(), rng.normal()),
                    rng.uniform_in(0.05, 1.0),
                ),
                _ => Shape::Ellipsoid {
                    center: c,
                    radii: V3::new(
                        rng.uniform_in(0.3, 3.0),
                        rng.uniform_in(0.3, 3.0),
                        rng.uniform_in(0.3, 3.0),
                    ),
                },
            });
        }
        let bvh = Bvh::build(&shapes);
        for _ in 0..2000 {
            let origin = P3::new(
                rng.uniform_in(-60.0, 60.0),
                rng.uniform_in(-60.0, 60.0),
                rng.uniform_in(0.0, 12.0),
            );
            let dir = V3::new(rng.normal(), rng.normal(), rng.normal()).normalize();
            let ray = Ray { origin, dir };
            let brute = shapes
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.intersect(&ray, 1e-6, 200.0).map(|h| (i as u32, h.t)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let fast = bvh.intersect(&shapes, &ray, 1e-6, 200.0).map(|(i, h)| (i, h.t));
            assert_eq!(brute.map(|b| b.1), fast.map(|f| f.1));
            assert_eq!(bvh.occluded(&shapes, &ray, 1e-6, 200.0), brute.is_some());
        }
    }
}
