//! A `sensor_msgs/PointCloud2` unpacked into a [`PointCloud`]: `x`, `y`, `z` and `intensity`
//! (or `reflectivity`, else 0) of any numeric type, in either byte order, at any offset within
//! `point_step`, rows `row_step` apart (organised clouds, `height > 1`, and padded rows alike).
//! Points with a non-finite coordinate (the holes of an organised cloud) are dropped and
//! counted.

use super::messages::{PointCloud2Msg, PointField};
use crate::cloud::PointCloud;

/// A scan unpacked, with what was dropped.
#[derive(Clone, Debug, PartialEq)]
pub struct UnpackedCloud {
    pub cloud: PointCloud,
    /// Points left out for a non-finite coordinate.
    pub dropped_non_finite: usize,
    /// Which field gave the intensity (`None`: the message has neither `intensity` nor
    /// `reflectivity`; intensity 0).
    pub intensity_field: Option<String>,
}

/// The size in bytes of a PointField datatype; `None` for an unknown one.
pub fn datatype_size(datatype: u8) -> Option<usize> {
    Some(match datatype {
        1 | 2 => 1,
        3 | 4 => 2,
        5..=7 => 4,
        8 => 8,
        _ => return None,
    })
}

#[derive(Clone, Copy)]
struct Field {
    offset: usize,
    datatype: u8,
}

impl Field {
    fn read(self, point: &[u8], big_endian: bool) -> f64 {
        let b = &point[self.offset..];
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                (if big_endian { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self.datatype {
            1 => b[0] as i8 as f64,
            2 => b[0] as f64,
            3 => num!(i16, 2),
            4 => num!(u16, 2),
            5 => num!(i32, 4),
            6 => num!(u32, 4),
            7 => num!(f32, 4),
            _ => num!(f64, 8),
        }
    }
}

/// The layout of a message checked; the reason when it cannot be unpacked.
fn field(m: &PointCloud2Msg, names: &[&str]) -> Result<Option<(Field, String)>, String> {
    let Some(f) = m.fields.iter().find(|f| names.contains(&f.name.as_str())) else {
        return Ok(None);
    };
    let size = datatype_size(f.datatype)
        .ok_or_else(|| format!("field '{}' has unknown datatype {}", f.name, f.datatype))?;
    check_fits(f, size, m.point_step)?;
    Ok(Some((Field { offset: f.offset as usize, datatype: f.datatype }, f.name.clone())))
}

fn check_fits(f: &PointField, size: usize, point_step: u32) -> Result<(), String> {
    let end = f.offset as u64 + size as u64 * f.count.max(1) as u64;
    if end > point_step as u64 {
        return Err(format!(
            "point_step {point_step} is smaller than field '{}' (bytes {}..{end})",
            f.name, f.offset
        ));
    }
    Ok(())
}

/// Unpacks `m`; at most `max_points` points (checked before anything is reserved).
pub fn unpack(m: &PointCloud2Msg, max_points: u64) -> Result<UnpackedCloud, String> {
    let (width, height) = (m.width as u64, m.height as u64);
    let n = width * height;
    if n > max_points {
        return Err(format!("{n} points, more than the {max_points} points a cloud may hold"));
    }
    let mut axes = [Field { offset: 0, datatype: 7 }; 3];
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        axes[a] = field(m, &[name])?.ok_or_else(|| format!("no field '{name}'"))?.0;
    }
    let intensity = match field(m, &["intensity"])? {
        Some(f) => Some(f),
        None => field(m, &["reflectivity"])?,
    };
    // Every field, even those not read, must lie within the point.
    for f in &m.fields {
        if let Some(size) = datatype_size(f.datatype) {
            check_fits(f, size, m.point_step)?;
        }
    }
    let step = m.point_step as u64;
    if width * step > m.row_step as u64 {
        return Err(format!(
            "row_step {} is smaller than width {width} x point_step {step}",
            m.row_step
        ));
    }
    let needed = if height == 0 { 0 } else { (height - 1) * m.row_step as u64 + width * step };
    if (m.data.len() as u64) < needed {
        return Err(format!(
            "data holds {} bytes, fewer than the {needed} of {height} rows of {width} points",
            m.data.len()
        ));
    }
    let mut cloud = PointCloud {
        xyz: Vec::with_capacity(n as usize),
        intensity: Vec::with_capacity(n as usize),
    };
    let mut dropped = 0;
    for row in 0..height as usize {
        let row_start = row * m.row_step as usize;
        for col in 0..width as usize {
            let start = row_start + col * step as usize;
            let point = &m.data[start..start + step as usize];
            let p = axes.map(|f| f.read(point, m.is_bigendian) as f32);
            if !p.iter().all(|c| c.is_finite()) {
                dropped += 1;
                continue;
            }
            let i = intensity.as_ref().map_or(0.0, |(f, _)| f.read(point, m.is_bigendian) as f32);
            cloud.xyz.push(p);
            cloud.intensity.push(if i.is_finite() { i } else { 0.0 });
        }
    }
    Ok(UnpackedCloud {
        cloud,
        dropped_non_finite: dropped,
        intensity_field: intensity.map(|(_, name)| name),
    })
}

#[cfg(test)]
mod tests {
    use super::super::messages::Header;
    use super::*;

    fn pf(name: &str, offset: u32, datatype: u8) -> PointField {
        PointField { name: name.into(), offset, datatype, count: 1 }
    }

    fn msg<'a>(
        fields: Vec<PointField>,
        data: &'a [u8],
        be: bool,
        dims: [u32; 4],
    ) -> PointCloud2Msg<'a> {
        let [width, height, point_step, row_step] = dims;
        PointCloud2Msg {
            header: Header { sec: 0, nanosec: 0, frame_id: String::new() },
            height,
            width,
            fields,
            is_bigendian: be,
            point_step,
            row_step,
            data,
            is_dense: false,
        }
    }

    /// Float64 coordinates big-endian after a 2-byte pad, a uint16 reflectivity, 4 bytes of
    /// padding at the end of each point and 3 at the end of each row, 2 rows of 2 points, one
    /// a NaN hole.
    #[test]
    fn unpacks_any_type_order_offset_and_padding() {
        let step = 2 + 24 + 2 + 4;
        let row_step = 2 * step + 3;
        let pts = [
            [1.0, 2.0, 3.0, 10.0],
            [f64::NAN, 0.0, 0.0, 5.0],
            [-4.5, 5.25, 6.0, 65535.0],
            [7.0, 8.0, 9.0, 0.0],
        ];
        let mut data = Vec::new();
        for row in 0..2 {
            for p in &pts[row * 2..row * 2 + 2] {
                data.extend_from_slice(&[0xee, 0xee]);
                for c in &p[..3] {
                    data.extend_from_slice(&c.to_be_bytes());
                }
                data.extend_from_slice(&(p[3] as u16).to_be_bytes());
                data.extend_from_slice(&[0xaa; 4]);
            }
            data.extend_from_slice(&[0xbb; 3]);
        }
        let fields = vec![pf("reflectivity", 26, 4), pf("z", 18, 8), pf("x", 2, 8), pf("y", 10, 8)];
        let m = msg(fields, &data, true, [2, 2, step as u32, row_step as u32]);
        let u = unpack(&m, 100).unwrap();
        assert_eq!(u.dropped_non_finite, 1);
        assert_eq!(u.intensity_field.as_deref(), Some("reflectivity"));
        assert_eq!(u.cloud.xyz, vec![[1.0, 2.0, 3.0], [-4.5, 5.25, 6.0], [7.0, 8.0, 9.0]]);
        assert_eq!(u.cloud.intensity, vec![10.0, 65535.0, 0.0]);
    }

    #[test]
    fn little_endian_float32_with_int8_intensity() {
        let mut data = Vec::new();
        for p in [[1.5f32, -2.0, 0.25]] {
            for c in p {
                data.extend_from_slice(&c.to_le_bytes());
            }
            data.push((-3i8) as u8);
        }
        let fields = vec![pf("x", 0, 7), pf("y", 4, 7), pf("z", 8, 7), pf("intensity", 12, 1)];
        let u = unpack(&msg(fields, &data, false, [1, 1, 13, 13]), 10).unwrap();
        assert_eq!(u.cloud.xyz, vec![[1.5, -2.0, 0.25]]);
        assert_eq!(u.cloud.intensity, vec![-3.0]);
    }

    #[test]
    fn refuses_layouts_that_do_not_hold_their_fields() {
        let data = [0u8; 64];
        let xyz = || vec![pf("x", 0, 7), pf("y", 4, 7), pf("z", 8, 7)];
        let e = unpack(&msg(xyz(), &data, false, [1, 1, 8, 8]), 10).unwrap_err();
        assert!(e.contains("point_step 8 is smaller than field 'z'"), "{e}");
        let e = unpack(&msg(xyz(), &data, false, [6, 1, 12, 72]), 10).unwrap_err();
        assert!(e.contains("fewer than"), "{e}");
        let e = unpack(&msg(xyz(), &data, false, [2, 1, 12, 12]), 10).unwrap_err();
        assert!(e.contains("row_step"), "{e}");
        let e = unpack(&msg(vec![pf("x", 0, 7)], &data, false, [1, 1, 12, 12]), 10).unwrap_err();
        assert!(e.contains("no field 'y'"), "{e}");
        let mut f = xyz();
        f[0].datatype = 9;
        assert!(unpack(&msg(f, &data, false, [1, 1, 12, 12]), 10)
            .unwrap_err()
            .contains("datatype 9"));
        let e =
            unpack(&msg(xyz(), &data, false, [100_000, 100_000, 12, 1_200_000]), 1000).unwrap_err();
        assert!(e.contains("more than"), "{e}");
    }
}
