//! Materials and their procedural textures.
//!
//! A material turns a hit (world point, point and normal in the shape's frame) into a
//! [`Surface`]: linear-light albedo for the camera, and reflectance and dropout for the LiDAR,
//! so both sensors see the same lane markings, windows and signs. Texture coordinates of boxes
//! follow the box frame (x along, y across, z up); see [`crate::shapes::ShapeHit`].

use crate::noise::{fbm2, lattice, noise2, noise3};
use crate::shapes::{P3, V3};

/// Linear-light RGB in `[0, 1]`.
pub type Rgb = [f64; 3];

/// What a sensor sees at a hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Diffuse albedo, linear RGB.
    pub albedo: Rgb,
    /// Share of mirror-like sky reflection the camera adds (glass, paint).
    pub gloss: f64,
    /// LiDAR reflectance in `[0, 1]` at normal incidence.
    pub reflectance: f64,
    /// Extra probability that a LiDAR return is lost (glass, foliage).
    pub dropout: f64,
}

/// The texture coordinates of a hit.
#[derive(Clone, Copy, Debug)]
pub struct TexCoord {
    pub world: P3,
    pub local: P3,
    pub local_normal: V3,
    /// Half-extents of the box hit (zero for other shapes).
    pub half: V3,
}

/// Lane layout painted on a road slab, in the slab's frame shifted by `s0` along the street.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoadMarks {
    /// Arc length of the slab's local x = 0, for dash phases continuous along the street.
    pub s0: f64,
    pub lane_w: f64,
    pub lanes_per_dir: u8,
    /// Lateral position of the edge lines (0: none).
    pub edge_d: f64,
    /// Local x range of a zebra crossing, if any.
    pub crosswalk: Option<(f64, f64)>,
    /// Whether to paint lane lines at all (intersections have none).
    pub lines: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Wall {
    Brick,
    Plaster,
    Panel,
}

/// A building's facade style.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Facade {
    pub wall: Wall,
    pub color: Rgb,
    pub trim: Rgb,
    pub roof: Rgb,
    pub floor_h: f64,
    pub win_w: f64,
    pub win_h: f64,
    pub spacing: f64,
    pub u_offset: f64,
    /// Ground-floor window column holding the door.
    pub door_cell: i32,
    /// Ground floor with large shop windows.
    pub shop: bool,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    Road(RoadMarks),
    Sidewalk { color: Rgb, tile_m: f64 },
    Terrain,
    Facade(Facade),
    CarBody { color: Rgb },
    CarCabin { color: Rgb },
    Tyre,
    Metal { color: Rgb },
    Bark,
    Foliage { color: Rgb },
    Fence { color: Rgb, plank_m: f64 },
    Sign { color: Rgb },
}

fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

fn scale(a: Rgb, k: f64) -> Rgb {
    [a[0] * k, a[1] * k, a[2] * k]
}

fn luminance(a: Rgb) -> f64 {
    0.2126 * a[0] + 0.7152 * a[1] + 0.0722 * a[2]
}

fn matte(albedo: Rgb, reflectance: f64) -> Surface {
    Surface { albedo, gloss: 0.0, reflectance, dropout: 0.0 }
}

const WHITE_PAINT: Rgb = [0.75, 0.75, 0.72];
const GLASS: Rgb = [0.035, 0.045, 0.055];

impl Material {
    /// The surface seen at `tc`.
    pub fn surface(&self, tc: &TexCoord) -> Surface {
        match *self {
            Material::Road(m) => road(&m, tc),
            Material::Sidewalk { color, tile_m } => sidewalk(color, tile_m, tc),
            Material::Terrain => terrain(&tc.world),
            Material::Facade(f) => facade(&f, tc),
            Material::CarBody { color } => car_body(color, tc),
            Material::CarCabin { color } => car_cabin(color, tc),
            Material::Tyre => {
                // Caps (local z < 0 holds minus the distance from the axis; half.y the radius)
                // show a rim around the hub.
                if tc.local.z < 0.0 && -tc.local.z < 0.62 * tc.half.y {
                    Surface {
                        albedo: [0.35, 0.35, 0.36],
                        gloss: 0.1,
                        reflectance: 0.3,
                        dropout: 0.0,
                    }
                } else {
                    matte([0.025, 0.025, 0.025], 0.05)
                }
            }
            Material::Metal { color } => {
                let n = noise2(tc.local.x * 2.0, tc.local.y * 4.0, 41);
                Surface {
                    albedo: scale(color, 0.85 + 0.3 * n),
                    gloss: 0.1,
                    reflectance: 0.35,
                    dropout: 0.0,
                }
            }
            Material::Bark => {
                let n = fbm2(tc.local.y * 6.0, tc.local.x * 1.5, 2, 51);
                matte(scale([0.09, 0.06, 0.04], 0.6 + 0.8 * n), 0.3)
            }
            Material::Foliage { color } => {
                let p = tc.world;
                let n = noise3(p.x * 2.5, p.y * 2.5, p.z * 2.5) * 0.6
                    + noise3(p.x * 9.0, p.y * 9.0, p.z * 9.0) * 0.4;
                let shade = if n < 0.35 { 0.35 } else { 0.6 + 0.8 * (n - 0.35) };
                Surface { albedo: scale(color, shade), gloss: 0.0, reflectance: 0.4, dropout: 0.12 }
            }
            Material::Fence { color, plank_m } => {
                let u = if tc.local_normal.x.abs() > 0.5 { tc.local.y } else { tc.local.x };
                let f = (u / plank_m).rem_euclid(1.0);
                let gap = f > 0.85;
                let n = lattice((u / plank_m).floor() as i32, 7, 61);
                let albedo = if gap { scale(color, 0.25) } else { scale(color, 0.8 + 0.4 * n) };
                matte(albedo, if gap { 0.1 } else { 0.3 })
            }
            Material::Sign { color } => {
                if tc.local_normal.x > 0.5 {
                    let border =
                        tc.local.y.abs() > tc.half.y - 0.06 || tc.local.z.abs() > tc.half.z - 0.06;
                    let albedo = if border { WHITE_PAINT } else { color };
                    // Retro-reflective sheeting: signs are among the brightest LiDAR returns.
                    matte(albedo, 0.95)
                } else {
                    matte([0.25, 0.25, 0.26], 0.3)
                }
            }
        }
    }
}

fn road(m: &RoadMarks, tc: &TexCoord) -> Surface {
    let (x, d) = (tc.local.x, tc.local.y);
    let s = x + m.s0;
    let w = tc.world;
    let coarse = fbm2(w.x * 0.35, w.y * 0.35, 2, 11);
    let fine = lattice((w.x * 25.0).floor() as i32, (w.y * 25.0).floor() as i32, 13);
    let mut grey = 0.075 + 0.035 * coarse + 0.02 * (fine - 0.5);
    // Darker tyre tracks in each lane and occasional repair patches.
    if m.lines {
        let lane_pos = (d.abs() / m.lane_w).fract();
        if (lane_pos - 0.25).abs() < 0.08 || (lane_pos - 0.75).abs() < 0.08 {
            grey *= 0.85;
        }
    }
    if noise2(w.x * 0.08, w.y * 0.08, 17) > 0.78 {
        grey *= 0.7;
    }
    let asphalt = Surface {
        albedo: [grey, grey, grey * 1.05],
        gloss: 0.0,
        reflectance: 0.1 + 0.05 * coarse,
        dropout: 0.0,
    };
    let paint = Surface {
        albedo: scale(WHITE_PAINT, 0.9 + 0.1 * fine),
        gloss: 0.0,
        reflectance: 0.6,
        dropout: 0.0,
    };
    if let Some((a, b)) = m.crosswalk {
        if x >= a
            && x <= b
            && d.abs() < m.lanes_per_dir as f64 * m.lane_w
            && d.rem_euclid(1.0) < 0.5
        {
            return paint;
        }
    }
    if !m.lines {
        return asphalt;
    }
    let half_line = 0.06;
    let dashed = (s.rem_euclid(9.0)) < 3.0;
    let lanes = m.lanes_per_dir as f64;
    let on_centre = if m.lanes_per_dir >= 2 {
        (d.abs() - 0.1).abs() < half_line
    } else {
        d.abs() < half_line && dashed
    };
    let mut on_lane = false;
    for k in 1..m.lanes_per_dir {
        if (d.abs() - k as f64 * m.lane_w).abs() < half_line && dashed {
            on_lane = true;
        }
    }
    let on_edge =
        m.edge_d > 0.0 && (d.abs() - m.edge_d).abs() < 0.075 && d.abs() > lanes * m.lane_w * 0.5;
    if on_centre || on_lane || on_edge {
        paint
    } else {
        asphalt
    }
}

fn sidewalk(color: Rgb, tile_m: f64, tc: &TexCoord) -> Surface {
    let (x, y) = (tc.local.x, tc.local.y);
    let w = tc.world;
    if tc.local_normal.z < 0.5 {
        // The kerb face.
        let n = noise2(w.x * 3.0, w.z * 10.0 + w.y * 3.0, 21);
        return matte(scale([0.32, 0.31, 0.29], 0.8 + 0.3 * n), 0.3);
    }
    // Sidewalk slabs are built with their road side at local -y.
    if tc.half.y > 0.0 && y < -(tc.half.y - 0.16) {
        // Kerb stones along the road edge.
        let n = lattice((x / 1.0).floor() as i32, 3, 23);
        return matte(scale([0.34, 0.33, 0.31], 0.85 + 0.25 * n), 0.3);
    }
    let (ti, tj) = ((x / tile_m).floor() as i32, (y / tile_m).floor() as i32);
    let (fx, fy) = ((x / tile_m).fract().abs(), (y / tile_m).fract().abs());
    let grout = fx < 0.04 || fy < 0.04;
    let tint = 0.85 + 0.3 * lattice(ti, tj, 27);
    let dirt = 0.8 + 0.3 * fbm2(w.x * 0.5, w.y * 0.5, 2, 29);
    let albedo = if grout { scale(color, 0.55 * dirt) } else { scale(color, tint * dirt) };
    matte(albedo, 0.25)
}

fn terrain(w: &P3) -> Surface {
    let big = fbm2(w.x * 0.15, w.y * 0.15, 3, 31);
    let fine = noise2(w.x * 4.0, w.y * 4.0, 33);
    let grass: Rgb = [0.05, 0.09, 0.025];
    let dirt: Rgb = [0.11, 0.085, 0.06];
    let t = ((big - 0.35) * 3.0).clamp(0.0, 1.0);
    let albedo = scale(mix(grass, dirt, t), 0.75 + 0.5 * fine);
    Surface { albedo, gloss: 0.0, reflectance: 0.35 - 0.1 * t, dropout: 0.0 }
}

fn facade(f: &Facade, tc: &TexCoord) -> Surface {
    let ln = tc.local_normal;
    if ln.z > 0.5 {
        let n = noise2(tc.world.x * 0.7, tc.world.y * 0.7, 37);
        return matte(scale(f.roof, 0.8 + 0.4 * n), 0.2);
    }
    let u = if ln.x.abs() > 0.5 { tc.local.y } else { tc.local.x };
    let h = tc.local.z + tc.half.z;
    let wall = wall_albedo(f, u, h, &tc.world);
    let wall_s = matte(wall, 0.15 + 0.5 * luminance(wall));
    if h < 0.45 {
        return matte(scale(wall, 0.6), 0.2);
    }
    // Window grid.
    let floor = (h / f.floor_h).floor();
    let fh = h - floor * f.floor_h;
    let cu = (u + f.u_offset) / f.spacing;
    let cell = cu.floor() as i32;
    let du = (cu.fract().abs() - 0.5).abs() * f.spacing;
    let glass = |edge: f64, inner_w: f64, inner_h: f64, v: f64| -> Surface {
        if inner_w - edge < 0.07 || inner_h - v.abs() < 0.07 {
            matte(f.trim, 0.3)
        } else {
            let sky = 0.04 * (v / inner_h + 1.0);
            Surface {
                albedo: [GLASS[0] + sky, GLASS[1] + sky, GLASS[2] + sky * 1.3],
                gloss: 0.45,
                reflectance: 0.05,
                dropout: 0.7,
            }
        }
    };
    if floor == 0.0 {
        if cell == f.door_cell && du < 0.6 && h < 2.3 {
            if du > 0.52 || h > 2.22 {
                return matte(f.trim, 0.3);
            }
            let n = noise2(u * 8.0, h * 0.5, 39);
            return matte(scale([0.12, 0.07, 0.04], 0.8 + 0.3 * n), 0.2);
        }
        if f.shop {
            let (hw, hh) = (f.spacing * 0.45, 1.1);
            let v = h - 1.6;
            if du < hw && v.abs() < hh {
                return glass(du, hw, hh, v);
            }
            return wall_s;
        }
    }
    let (hw, hh) = (f.win_w * 0.5, f.win_h * 0.5);
    let v = fh - (0.95 + hh);
    if du < hw && v.abs() < hh && h < tc.half.z * 2.0 - 0.6 {
        return glass(du, hw, hh, v);
    }
    // Sills under the windows.
    if du < hw + 0.05 && (v + hh + 0.05).abs() < 0.05 {
        return matte(scale(f.trim, 0.9), 0.3);
    }
    wall_s
}

fn wall_albedo(f: &Facade, u: f64, h: f64, w: &P3) -> Rgb {
    let stain = 0.85 + 0.3 * fbm2(w.x * 0.3 + w.y * 0.3, h * 0.3, 2, 43);
    match f.wall {
        Wall::Brick => {
            let row = (h / 0.075).floor();
            let shift = if (row as i64) % 2 == 0 { 0.0 } else { 0.12 };
            let bu = (u + shift) / 0.24;
            let mortar = (h / 0.075).fract() < 0.14 || bu.fract().abs() < 0.05;
            if mortar {
                scale([0.22, 0.21, 0.19], stain)
            } else {
                let t = lattice(bu.floor() as i32, row as i32, 47);
                scale(f.color, (0.75 + 0.45 * t) * stain)
            }
        }
        Wall::Plaster => {
            let n = noise2(u * 3.0, h * 3.0, 45);
            scale(f.color, (0.92 + 0.12 * n) * stain)
        }
        Wall::Panel => {
            let seam = (u / 3.0).fract().abs() < 0.01 || (h / f.floor_h).fract() < 0.012;
            let p = lattice((u / 3.0).floor() as i32, (h / f.floor_h).floor() as i32, 49);
            if seam {
                scale(f.color, 0.45)
            } else {
                scale(f.color, (0.9 + 0.15 * p) * stain)
            }
        }
    }
}

fn car_body(color: Rgb, tc: &TexCoord) -> Surface {
    let (l, ln, half) = (tc.local, tc.local_normal, tc.half);
    let paint = Surface {
        albedo: color,
        gloss: 0.25,
        reflectance: 0.25 + 0.4 * luminance(color).sqrt(),
        dropout: 0.0,
    };
    if ln.x.abs() > 0.5 {
        let side = l.y.abs();
        // Lamps 0.3-0.55 m above the bottom of the body.
        let above = l.z + half.z;
        let band = above > 0.3 && above < 0.55;
        if band && side > half.y - 0.45 && side < half.y - 0.08 {
            let light = if ln.x > 0.0 { [0.8, 0.8, 0.75] } else { [0.5, 0.03, 0.02] };
            return Surface { albedo: light, gloss: 0.3, reflectance: 0.9, dropout: 0.0 };
        }
        if above < 0.12 {
            return matte([0.03, 0.03, 0.03], 0.1);
        }
    }
    if ln.z.abs() < 0.5 && l.z < -half.z * 0.7 {
        return matte([0.03, 0.03, 0.03], 0.1);
    }
    paint
}

fn car_cabin(color: Rgb, tc: &TexCoord) -> Surface {
    let (l, ln, half) = (tc.local, tc.local_normal, tc.half);
    if ln.z > 0.5 {
        return Surface { albedo: color, gloss: 0.25, reflectance: 0.3, dropout: 0.0 };
    }
    let pillar = if ln.y.abs() > 0.5 {
        l.x.abs() > half.x - 0.12 || l.x.abs() < 0.05
    } else {
        l.y.abs() > half.y - 0.1
    };
    if pillar || l.z < -half.z + 0.06 {
        return Surface { albedo: color, gloss: 0.25, reflectance: 0.3, dropout: 0.0 };
    }
    let sky = 0.05 * (l.z / half.z + 1.0);
    Surface {
        albedo: [GLASS[0] + sky, GLASS[1] + sky, GLASS[2] + sky * 1.2],
        gloss: 0.5,
        reflectance: 0.05,
        dropout: 0.5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tc(local: [f64; 3], n: [f64; 3], half: [f64; 3]) -> TexCoord {
        TexCoord {
            world: P3::new(local[0], local[1], local[2]),
            local: P3::new(local[0], local[1], local[2]),
            local_normal: V3::new(n[0], n[1], n[2]),
            half: V3::new(half[0], half[1], half[2]),
        }
    }

    #[test]
    fn road_paints_centre_dashes_and_leaves_asphalt_between() {
        let m = Material::Road(RoadMarks {
            s0: 0.0,
            lane_w: 3.5,
            lanes_per_dir: 1,
            edge_d: 3.6,
            crosswalk: None,
            lines: true,
        });
        let on = m.surface(&tc([1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [10.0, 6.0, 0.05]));
        let gap = m.surface(&tc([5.0, 0.0, 0.0], [0.0, 0.0, 1.0], [10.0, 6.0, 0.05]));
        let lane = m.surface(&tc([1.0, 1.7, 0.0], [0.0, 0.0, 1.0], [10.0, 6.0, 0.05]));
        assert!(on.reflectance > 0.5 && on.albedo[0] > 0.5);
        assert!(gap.reflectance < 0.2 && lane.albedo[0] < 0.2);
    }

    #[test]
    fn facade_has_glass_windows_with_dropout() {
        let f = Facade {
            wall: Wall::Plaster,
            color: [0.5, 0.45, 0.4],
            trim: [0.7; 3],
            roof: [0.1; 3],
            floor_h: 3.0,
            win_w: 1.4,
            win_h: 1.5,
            spacing: 3.0,
            u_offset: 0.0,
            door_cell: 99,
            shop: false,
        };
        let m = Material::Facade(f);
        // Second floor, centre of a window column.
        let s = m.surface(&tc([1.5, -2.0, 4.7 - 6.0], [0.0, -1.0, 0.0], [5.0, 2.0, 6.0]));
        assert!(s.dropout > 0.5, "{s:?}");
        let wall = m.surface(&tc([0.05, -2.0, 4.7 - 6.0], [0.0, -1.0, 0.0], [5.0, 2.0, 6.0]));
        assert_eq!(wall.dropout, 0.0);
    }
}
