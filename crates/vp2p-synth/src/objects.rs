//! Builders for street furniture made of primitives: cars, trees, lamps, signs, traffic
//! lights, hedges and fences. Each pushes `(Shape, Material)` pairs; positions are world
//! coordinates on the ground (z = 0 at the road surface), `yaw` the object's heading.

use vp2p_core::rng::Rng;

use crate::material::{Material, Rgb};
use crate::shapes::{Shape, P3, V3};

/// A list of shapes with one material each.
pub type Objects = Vec<(Shape, Material)>;

const CAR_COLOURS: [Rgb; 10] = [
    [0.75, 0.75, 0.75],  // white
    [0.02, 0.02, 0.025], // black
    [0.35, 0.36, 0.38],  // silver
    [0.12, 0.12, 0.13],  // dark grey
    [0.45, 0.03, 0.02],  // red
    [0.03, 0.08, 0.35],  // blue
    [0.03, 0.15, 0.06],  // green
    [0.55, 0.45, 0.2],   // beige
    [0.06, 0.12, 0.25],  // petrol
    [0.5, 0.25, 0.02],   // orange
];

/// A point `along` metres ahead and `across` metres to the left of `origin` facing `yaw`.
pub fn offset(origin: P3, yaw: f64, along: f64, across: f64, up: f64) -> P3 {
    let (c, s) = (yaw.cos(), yaw.sin());
    P3::new(origin.x + c * along - s * across, origin.y + s * along + c * across, origin.z + up)
}

/// A car: body, cabin (glass with pillars) and four wheels. `at` is the centre of its
/// footprint on the ground.
pub fn car(out: &mut Objects, rng: &mut Rng, at: P3, yaw: f64) {
    let colour = CAR_COLOURS[rng.below(CAR_COLOURS.len() as u64) as usize];
    let tint = rng.uniform_in(0.85, 1.15);
    let color = [colour[0] * tint, colour[1] * tint, colour[2] * tint];
    let van = rng.uniform() < 0.12;
    let length = if van { rng.uniform_in(4.8, 5.5) } else { rng.uniform_in(3.8, 4.9) };
    let width = rng.uniform_in(1.7, 1.95);
    let r = rng.uniform_in(0.3, 0.35);
    let body_lo = r * 0.75;
    let body_hi = if van { rng.uniform_in(1.9, 2.3) } else { rng.uniform_in(0.9, 1.05) };
    let body_c = offset(at, yaw, 0.0, 0.0, (body_lo + body_hi) / 2.0);
    out.push((
        Shape::boxed(body_c, V3::new(length / 2.0, width / 2.0, (body_hi - body_lo) / 2.0), yaw),
        Material::CarBody { color },
    ));
    if van {
        // Windscreen and front side windows: a glass box standing slightly out of the body.
        let cab_c = offset(at, yaw, length / 2.0 - 0.47, 0.0, body_hi - 0.45);
        out.push((
            Shape::boxed(cab_c, V3::new(0.5, width / 2.0 + 0.02, 0.3), yaw),
            Material::CarCabin { color },
        ));
    } else {
        let cab_len = length * rng.uniform_in(0.45, 0.58);
        let cab_h = rng.uniform_in(0.45, 0.58);
        let cab_c = offset(at, yaw, -length * 0.06, 0.0, body_hi + cab_h / 2.0);
        out.push((
            Shape::boxed(cab_c, V3::new(cab_len / 2.0, width / 2.0 - 0.12, cab_h / 2.0), yaw),
            Material::CarCabin { color },
        ));
    }
    let wx = length / 2.0 - r - 0.45;
    let wy = width / 2.0 - 0.11;
    for (a, b) in [(wx, wy), (wx, -wy), (-wx, wy), (-wx, -wy)] {
        let inner = offset(at, yaw, a, b - b.signum() * 0.11, r);
        let outer = offset(at, yaw, a, b + b.signum() * 0.11, r);
        out.push((Shape::cylinder(inner, outer, r), Material::Tyre));
    }
}

/// A deciduous tree: trunk and an ellipsoidal crown.
pub fn tree(out: &mut Objects, rng: &mut Rng, at: P3) {
    let trunk_h = rng.uniform_in(1.8, 3.4);
    let trunk_r = rng.uniform_in(0.1, 0.22);
    out.push((
        Shape::cylinder(at, offset(at, 0.0, 0.0, 0.0, trunk_h + 0.5), trunk_r),
        Material::Bark,
    ));
    let rh = rng.uniform_in(1.3, 2.8);
    let rz = rng.uniform_in(1.4, 3.2);
    let color =
        [rng.uniform_in(0.04, 0.09), rng.uniform_in(0.09, 0.16), rng.uniform_in(0.02, 0.05)];
    let c = offset(at, 0.0, 0.0, 0.0, trunk_h + rz * 0.8);
    out.push((
        Shape::Ellipsoid { center: c, radii: V3::new(rh, rh * rng.uniform_in(0.85, 1.15), rz) },
        Material::Foliage { color },
    ));
}

/// A grove filling a lot: trees every 1.5-4 m along it, a second row and bushes as deep as
/// `depth` allows. `at(s, d)` is the ground point at arc length `s` and distance `d` from the
/// centre line; the lot spans `s` in `along` and `d` in `depth`.
pub fn grove(
    out: &mut Objects,
    rng: &mut Rng,
    at: impl Fn(f64, f64) -> P3,
    along: (f64, f64),
    depth: (f64, f64),
) {
    let (s0, s1) = along;
    let (d0, d1) = depth;
    let rows = if d1 - d0 > 6.0 { 2 } else { 1 };
    for row in 0..rows {
        let mut s = s0 + rng.uniform_in(0.0, 2.0);
        while s < s1 {
            let d = d0 + (d1 - d0) * (row as f64 + rng.uniform_in(0.2, 0.8)) / rows as f64;
            tree(out, rng, at(s, d));
            s += rng.uniform_in(1.5, 4.0);
        }
    }
    let bushes = ((s1 - s0) / 3.0) as usize;
    for _ in 0..bushes {
        let c = at(rng.uniform_in(s0, s1), rng.uniform_in(d0, d0 + (d1 - d0) * 0.5));
        let r = rng.uniform_in(0.5, 1.4);
        let color =
            [rng.uniform_in(0.03, 0.08), rng.uniform_in(0.07, 0.15), rng.uniform_in(0.02, 0.05)];
        out.push((
            Shape::Ellipsoid {
                center: offset(c, 0.0, 0.0, 0.0, r * 0.6),
                radii: V3::new(r, r * rng.uniform_in(0.8, 1.2), r * 0.8),
            },
            Material::Foliage { color },
        ));
    }
}

const POLE: Material = Material::Metal { color: [0.25, 0.26, 0.27] };

/// A street lamp at the kerb, its arm reaching over the road (towards `road_yaw` + 90 deg).
pub fn street_lamp(out: &mut Objects, rng: &mut Rng, at: P3, towards_road: f64) {
    let h = rng.uniform_in(6.5, 9.0);
    out.push((Shape::cylinder(at, offset(at, 0.0, 0.0, 0.0, h), rng.uniform_in(0.07, 0.11)), POLE));
    let arm = rng.uniform_in(1.0, 2.2);
    let c = offset(at, towards_road, arm / 2.0, 0.0, h - 0.1);
    out.push((Shape::boxed(c, V3::new(arm / 2.0, 0.04, 0.04), towards_road), POLE));
    let head = offset(at, towards_road, arm, 0.0, h - 0.25);
    out.push((
        Shape::boxed(head, V3::new(0.35, 0.15, 0.09), towards_road),
        Material::Metal { color: [0.5, 0.5, 0.48] },
    ));
}

/// A traffic sign on a pole; its face looks along `face_yaw`.
pub fn sign(out: &mut Objects, rng: &mut Rng, at: P3, face_yaw: f64) {
    let h = rng.uniform_in(2.2, 2.8);
    out.push((Shape::cylinder(at, offset(at, 0.0, 0.0, 0.0, h), 0.035), POLE));
    let colours: [Rgb; 4] =
        [[0.45, 0.02, 0.02], [0.02, 0.08, 0.4], [0.6, 0.45, 0.02], [0.7, 0.7, 0.7]];
    let color = colours[rng.below(4) as usize];
    let s = rng.uniform_in(0.28, 0.38);
    let c = offset(at, face_yaw, 0.05, 0.0, h);
    out.push((Shape::boxed(c, V3::new(0.02, s, s), face_yaw), Material::Sign { color }));
}

/// A traffic light: pole and a dark signal head facing along `face_yaw`.
pub fn traffic_light(out: &mut Objects, at: P3, face_yaw: f64) {
    out.push((Shape::cylinder(at, offset(at, 0.0, 0.0, 0.0, 3.4), 0.07), POLE));
    let c = offset(at, face_yaw, 0.15, 0.0, 3.0);
    out.push((
        Shape::boxed(c, V3::new(0.12, 0.17, 0.5), face_yaw),
        Material::Metal { color: [0.03, 0.03, 0.03] },
    ));
}

/// A hedge or a fence along a lot front, `length` along `yaw`, centred at `at`.
pub fn boundary(out: &mut Objects, rng: &mut Rng, at: P3, yaw: f64, length: f64) {
    if rng.uniform() < 0.55 {
        let h = rng.uniform_in(0.7, 1.7);
        let d = rng.uniform_in(0.5, 1.0);
        let color =
            [rng.uniform_in(0.03, 0.06), rng.uniform_in(0.07, 0.12), rng.uniform_in(0.02, 0.04)];
        out.push((
            Shape::boxed(
                offset(at, 0.0, 0.0, 0.0, h / 2.0),
                V3::new(length / 2.0, d / 2.0, h / 2.0),
                yaw,
            ),
            Material::Foliage { color },
        ));
    } else {
        let h = rng.uniform_in(0.9, 1.8);
        let wood = rng.uniform() < 0.5;
        let color = if wood { [0.2, 0.12, 0.06] } else { [0.12, 0.13, 0.12] };
        let plank_m = if wood { 0.12 } else { 0.2 };
        out.push((
            Shape::boxed(
                offset(at, 0.0, 0.0, 0.0, h / 2.0),
                V3::new(length / 2.0, 0.03, h / 2.0),
                yaw,
            ),
            Material::Fence { color, plank_m },
        ));
    }
}
