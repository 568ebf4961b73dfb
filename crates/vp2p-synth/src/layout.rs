//! Scene layout: the street is cut into blocks of `block_m` metres of arc length; each block's
//! content (road and sidewalk slabs, buildings, yards, trees, poles, signs, parked cars, or an
//! intersection) is a pure function of `(seed, sequence, block)`. A frame's scene gathers the
//! blocks within `radius_m` of the ego vehicle and the moving traffic at the frame's time.

use vp2p_core::rng::Rng;

use crate::material::{Facade, Material, Rgb, RoadMarks, Wall};
use crate::objects::{self, Objects};
use crate::shapes::{Shape, P3, V3};
use crate::street::Street;

/// Slab bottoms sit this far below the road surface.
const SLAB_DEPTH: f64 = 0.1;
/// Length of the chords that approximate curved blocks.
const CHORD_M: f64 = 4.0;

fn block_rng(street: &Street, block: i64, what: &str) -> Rng {
    Rng::from_parts(&[
        &street.seed.to_le_bytes(),
        street.sequence.as_bytes(),
        &block.to_le_bytes(),
        what.as_bytes(),
    ])
}

/// Whether `block` holds an intersection: straight, not at the street's start, and drawn with
/// probability `intersection_prob`, never two in a row.
pub fn is_intersection(street: &Street, block: i64) -> bool {
    let raw = |b: i64| {
        let l = street.params.block_m;
        b >= 2
            && (b as f64 + 1.0) * l < street.length()
            && street.max_curvature(b as f64 * l, (b + 1) as f64 * l) < 1e-9
            && block_rng(street, b, "crossing").uniform() < street.params.intersection_prob
    };
    raw(block) && !raw(block - 1)
}

/// A band of street: arc lengths `s`, lateral offsets `d`, heights `z`.
#[derive(Clone, Copy, Debug)]
struct Band {
    s: (f64, f64),
    d: (f64, f64),
    z: (f64, f64),
}

/// A slab of the street over `band`. Curved ranges become chords, lengthened to close the
/// gaps on the outside. `flip` turns the slab's frame by 180 degrees (its local -y then faces
/// the centre line). `material` gets the arc length of each chord's centre.
fn street_slab(
    out: &mut Objects,
    street: &Street,
    band: Band,
    flip: bool,
    material: impl Fn(f64) -> Material,
) {
    let Band { s: (s0, s1), d: (d0, d1), z: (z0, z1) } = band;
    let n = ((s1 - s0) / CHORD_M).ceil().max(1.0) as usize;
    let curved = street.max_curvature(s0, s1) > 1e-9;
    let n = if curved { n } else { 1 };
    let ds = (s1 - s0) / n as f64;
    let dmid = (d0 + d1) / 2.0;
    for i in 0..n {
        let (a, b) = (s0 + i as f64 * ds, s0 + (i + 1) as f64 * ds);
        let pa = street.point(a, dmid, 0.0);
        let pb = street.point(b, dmid, 0.0);
        let (_, ha) = street.at(a);
        let (_, hb) = street.at(b);
        let dh = (hb - ha).abs();
        let ext = if curved { (d0.abs().max(d1.abs()) + 0.5) * dh / 2.0 + 0.05 } else { 0.0 };
        let chord = pb - pa;
        let len = chord.norm() + 2.0 * ext;
        let mut yaw = chord.y.atan2(chord.x);
        if flip {
            yaw += std::f64::consts::PI;
        }
        let c = P3::new((pa.x + pb.x) / 2.0, (pa.y + pb.y) / 2.0, (z0 + z1) / 2.0);
        let half = V3::new(len / 2.0, (d1 - d0).abs() / 2.0, (z1 - z0) / 2.0);
        out.push((Shape::boxed(c, half, yaw), material((a + b) / 2.0)));
    }
}

fn facade_style(rng: &mut Rng) -> Facade {
    let wall = match rng.below(3) {
        0 => Wall::Brick,
        1 => Wall::Plaster,
        _ => Wall::Panel,
    };
    let color: Rgb = match wall {
        Wall::Brick => {
            [rng.uniform_in(0.2, 0.4), rng.uniform_in(0.07, 0.14), rng.uniform_in(0.04, 0.08)]
        }
        Wall::Plaster => {
            let palette: [Rgb; 6] = [
                [0.6, 0.55, 0.45],
                [0.7, 0.7, 0.66],
                [0.55, 0.4, 0.3],
                [0.45, 0.5, 0.55],
                [0.6, 0.5, 0.25],
                [0.35, 0.38, 0.32],
            ];
            palette[rng.below(6) as usize]
        }
        Wall::Panel => {
            let g = rng.uniform_in(0.25, 0.5);
            [g, g * 0.98, g * 0.95]
        }
    };
    let floor_h = rng.uniform_in(2.8, 3.6);
    Facade {
        wall,
        color,
        trim: if rng.uniform() < 0.7 { [0.7, 0.7, 0.68] } else { [0.1, 0.1, 0.1] },
        roof: [rng.uniform_in(0.05, 0.2), rng.uniform_in(0.05, 0.15), rng.uniform_in(0.05, 0.12)],
        floor_h,
        win_w: rng.uniform_in(0.9, 1.8),
        win_h: rng.uniform_in(1.2, (floor_h - 1.2).min(2.0)),
        spacing: rng.uniform_in(2.3, 4.0),
        u_offset: rng.uniform_in(0.0, 4.0),
        door_cell: rng.below(4) as i32 - 2,
        shop: rng.uniform() < 0.3,
    }
}

/// Pushes the static content of `block`.
pub fn block(out: &mut Objects, street: &Street, block: i64) {
    let l = street.params.block_m;
    let (s0, s1) = (block as f64 * l, (block + 1) as f64 * l);
    if s0 < 0.0 || s1 > street.length() {
        return;
    }
    let cs = street.cross;
    let w = cs.half_width();
    let sw = cs.sidewalk_w;
    let crossing = is_intersection(street, block);
    let marks = |s: f64, lines: bool, crosswalk: Option<(f64, f64)>| {
        Material::Road(RoadMarks {
            s0: s,
            lane_w: cs.lane_w,
            lanes_per_dir: cs.lanes_per_dir,
            edge_d: if cs.parking_w > 0.0 {
                cs.lanes_per_dir as f64 * cs.lane_w + 0.1
            } else {
                0.0
            },
            crosswalk,
            lines,
        })
    };
    let mut rng = block_rng(street, block, "content");
    if crossing {
        intersection(out, street, &mut rng, s0, s1, &marks);
        return;
    }
    street_slab(out, street, Band { s: (s0, s1), d: (-w, w), z: (-SLAB_DEPTH, 0.0) }, false, |s| {
        marks(s, true, None)
    });
    let tile_m = [0.3, 0.4, 0.5][block_rng(street, 0, "tiles").below(3) as usize];
    let pave: Rgb = if block_rng(street, 0, "paving").uniform() < 0.7 {
        [0.26, 0.25, 0.24]
    } else {
        [0.3, 0.16, 0.12]
    };
    let greenery = street.variety.greenery;
    let trees_here = block_rng(street, 0, "tree rows").uniform() < 0.55 + 0.45 * greenery;
    for side in [1.0f64, -1.0] {
        street_slab(
            out,
            street,
            Band { s: (s0, s1), d: (side * w, side * (w + sw)), z: (-SLAB_DEPTH, cs.kerb_h) },
            side < 0.0,
            |_| Material::Sidewalk { color: pave, tile_m },
        );
        let z = cs.kerb_h;
        // Lots: one to three per block and side.
        let lots = 1 + rng.below(3) as usize;
        let lot_l = l / lots as f64;
        let setback = if rng.uniform() < 0.45 { 0.0 } else { rng.uniform_in(0.5, 7.0) };
        for k in 0..lots {
            let (a, b) = (s0 + k as f64 * lot_l, s0 + (k + 1) as f64 * lot_l);
            let sm = (a + b) / 2.0;
            let (_, h) = street.at(sm);
            let front = w + sw + setback + rng.uniform_in(0.0, 0.6);
            // A green lot (domain randomisation only, from a stream of its own): trees and
            // bushes where a building would stand.
            let green = greenery > 0.0 && {
                let mut g = block_rng(street, block, &format!("green lot {side} {k}"));
                g.uniform() < greenery && {
                    let depth = g.uniform_in(3.0, 14.0);
                    objects::grove(
                        out,
                        &mut g,
                        |s, d| street.point(s, side * d, 0.0),
                        (a, b),
                        (front, front + depth),
                    );
                    true
                }
            };
            if rng.uniform() < 0.85 && !green {
                let gap = if rng.uniform() < 0.5 { 0.0 } else { rng.uniform_in(0.5, 3.0) };
                let floors = 1 + rng.below(7) as usize;
                let style = facade_style(&mut rng);
                let height = floors as f64 * style.floor_h + rng.uniform_in(0.3, 1.2);
                let depth = rng.uniform_in(8.0, 16.0);
                let c = street.point(sm, side * (front + depth / 2.0), height / 2.0);
                let yaw = if side > 0.0 { h + std::f64::consts::PI } else { h };
                out.push((
                    Shape::boxed(c, V3::new((lot_l - gap) / 2.0, depth / 2.0, height / 2.0), yaw),
                    Material::Facade(style),
                ));
            }
            if setback > 1.5 && rng.uniform() < 0.7 {
                let c = street.point(sm, side * (w + sw + 0.5), z);
                objects::boundary(out, &mut rng, c, h, lot_l - 0.4);
            }
            if setback > 3.0 && rng.uniform() < 0.5 {
                let c = street.point(
                    rng.uniform_in(a + 1.0, b - 1.0),
                    side * (w + sw + setback * 0.6),
                    0.0,
                );
                objects::tree(out, &mut rng, c);
            }
        }
        if trees_here && rng.uniform() < 0.7 {
            let spacing = rng.uniform_in(7.0, 12.0);
            let mut s = s0 + rng.uniform_in(0.5, spacing);
            while s < s1 - 0.5 {
                objects::tree(out, &mut rng, street.point(s, side * (w + 1.0), z));
                s += spacing;
            }
        }
        // Parked cars in the parking strip.
        if cs.parking_w > 0.0 {
            let mut s = s0 + rng.uniform_in(0.0, 2.0);
            while s + 5.0 < s1 {
                let len = rng.uniform_in(5.5, 7.0);
                if rng.uniform() < street.variety.parked_car_prob {
                    let (_, h) = street.at(s + len / 2.0);
                    let yaw = if side > 0.0 { h + std::f64::consts::PI } else { h }
                        + rng.uniform_in(-0.04, 0.04);
                    let at = street.point(
                        s + len / 2.0,
                        side * (w - cs.parking_w / 2.0 + rng.uniform_in(-0.15, 0.15)),
                        0.0,
                    );
                    objects::car(out, &mut rng, at, yaw);
                }
                s += len;
            }
        }
    }
    // A street lamp on alternating sides, sometimes a sign.
    let side = if block % 2 == 0 { 1.0 } else { -1.0 };
    if rng.uniform() < 0.8 {
        let s = rng.uniform_in(s0 + 1.0, s1 - 1.0);
        let (_, h) = street.at(s);
        let towards_road = h - side * std::f64::consts::FRAC_PI_2;
        objects::street_lamp(
            out,
            &mut rng,
            street.point(s, side * (w + 0.45), cs.kerb_h),
            towards_road,
        );
    }
    if rng.uniform() < 0.35 {
        let side = if rng.uniform() < 0.7 { -1.0 } else { 1.0 };
        let s = rng.uniform_in(s0 + 1.0, s1 - 1.0);
        let (_, h) = street.at(s);
        let face = if side < 0.0 { h + std::f64::consts::PI } else { h };
        objects::sign(out, &mut rng, street.point(s, side * (w + 0.5), cs.kerb_h), face);
    }
}

/// An intersection block: the main road without lane lines, zebra crossings on both sides of
/// a perpendicular street, corner sidewalks, traffic lights and corner buildings.
fn intersection(
    out: &mut Objects,
    street: &Street,
    rng: &mut Rng,
    s0: f64,
    s1: f64,
    marks: &dyn Fn(f64, bool, Option<(f64, f64)>) -> Material,
) {
    let cs = street.cross;
    let w = cs.half_width();
    let sw = cs.sidewalk_w;
    let wc = cs.lane_w + 0.6;
    let sm = (s0 + s1) / 2.0;
    let (centre, h) = street.at(sm);
    // The main road: entry and exit with a zebra crossing next to the cross street, and the
    // crossing itself. Slab-local x runs from -length/2 to length/2.
    let ea = sm - wc;
    let eb = sm + wc;
    let half_a = (ea - s0) / 2.0;
    let half_b = (s1 - eb) / 2.0;
    street_slab(
        out,
        street,
        Band { s: (s0, ea), d: (-w, w), z: (-SLAB_DEPTH, 0.0) },
        false,
        |_| marks(0.0, false, Some((half_a - 3.5, half_a - 0.5))),
    );
    street_slab(
        out,
        street,
        Band { s: (ea, eb), d: (-w, w), z: (-SLAB_DEPTH, 0.0) },
        false,
        |_| marks(0.0, false, None),
    );
    street_slab(
        out,
        street,
        Band { s: (eb, s1), d: (-w, w), z: (-SLAB_DEPTH, 0.0) },
        false,
        |_| marks(0.0, false, Some((-half_b + 0.5, -half_b + 3.5))),
    );
    let tile = Material::Sidewalk { color: [0.26, 0.25, 0.24], tile_m: 0.4 };
    for side in [1.0f64, -1.0] {
        street_slab(
            out,
            street,
            Band { s: (s0, ea), d: (side * w, side * (w + sw)), z: (-SLAB_DEPTH, cs.kerb_h) },
            side < 0.0,
            |_| tile,
        );
        street_slab(
            out,
            street,
            Band { s: (eb, s1), d: (side * w, side * (w + sw)), z: (-SLAB_DEPTH, cs.kerb_h) },
            side < 0.0,
            |_| tile,
        );
    }
    // The cross street: road and its sidewalks, out to the scene radius.
    let reach = street.params.radius_m * 0.6;
    let perp = h + std::f64::consts::FRAC_PI_2;
    for side in [1.0f64, -1.0] {
        let road_c =
            objects::offset(centre, perp, side * (w + reach / 2.0), 0.0, -SLAB_DEPTH / 2.0);
        let m = Material::Road(RoadMarks {
            s0: 0.0,
            lane_w: cs.lane_w,
            lanes_per_dir: 1,
            edge_d: 0.0,
            crosswalk: None,
            lines: true,
        });
        out.push((Shape::boxed(road_c, V3::new(reach / 2.0, wc, SLAB_DEPTH / 2.0), perp), m));
        for across in [1.0f64, -1.0] {
            let c = objects::offset(
                centre,
                perp,
                side * (w + sw + reach / 2.0),
                across * (wc + sw / 2.0),
                (cs.kerb_h - SLAB_DEPTH) / 2.0,
            );
            // Local -y faces the cross street's centre line.
            let yaw = if across > 0.0 { perp } else { perp + std::f64::consts::PI };
            out.push((
                Shape::boxed(
                    c,
                    V3::new(reach / 2.0, sw / 2.0, (cs.kerb_h + SLAB_DEPTH) / 2.0),
                    yaw,
                ),
                tile,
            ));
            // Corner buildings along the cross street.
            if rng.uniform() < 0.75 {
                let style = facade_style(rng);
                let floors = 1 + rng.below(6) as usize;
                let height = floors as f64 * style.floor_h + 0.5;
                let len = rng.uniform_in(10.0, 25.0);
                let depth = rng.uniform_in(8.0, 14.0);
                let c = objects::offset(
                    centre,
                    perp,
                    side * (w + sw + 1.0 + len / 2.0),
                    across * (wc + sw + rng.uniform_in(0.0, 3.0) + depth / 2.0),
                    height / 2.0,
                );
                out.push((
                    Shape::boxed(c, V3::new(len / 2.0, depth / 2.0, height / 2.0), perp),
                    Material::Facade(style),
                ));
            }
            // Traffic lights at the corners, facing the main road's traffic.
            if across > 0.0 {
                let at = street.point(
                    if side > 0.0 { ea - 1.0 } else { eb + 1.0 },
                    -side * (w + 0.4),
                    cs.kerb_h,
                );
                let face = if side > 0.0 { h + std::f64::consts::PI } else { h };
                objects::traffic_light(out, at, face);
            }
        }
    }
}

/// Pushes the moving cars of the street at time `t` within `radius` of `s_centre`.
pub fn traffic(out: &mut Objects, street: &Street, t: f64, s_centre: f64, radius: f64) {
    for car in street.traffic(t, s_centre, radius) {
        let (_, h) = street.at(car.s);
        let yaw = if car.oncoming { h + std::f64::consts::PI } else { h };
        let mut rng = Rng::from_parts(&[
            &street.seed.to_le_bytes(),
            street.sequence.as_bytes(),
            b"looks",
            &car.id.to_le_bytes(),
        ]);
        objects::car(out, &mut rng, street.point(car.s, car.d, 0.0), yaw);
    }
}
