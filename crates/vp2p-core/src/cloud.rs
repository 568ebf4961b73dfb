//! Point clouds as structure-of-arrays.

use serde::Serialize;

/// A point cloud: positions (metres) and one intensity per point.
///
/// Which frame the positions are in is stated where a cloud is produced: readers return the
/// sensor's own frame (KITTI Velodyne: x forward, y left, z up); the pair protocol returns the
/// camera frame (x right, y down, z forward). Intensity is the sensor's reflectance as stored
/// (KITTI: 0-1; nuScenes: 0-255); 0 where a format has none.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub xyz: Vec<[f32; 3]>,
    pub intensity: Vec<f32>,
}

/// Axis-aligned bounds of a cloud.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bounds {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
    /// Bounds of the points; `None` for an empty cloud.
    pub fn bounds(&self) -> Option<Bounds> {
        let first = *self.xyz.first()?;
        let mut b = Bounds { min: first, max: first };
        for p in &self.xyz {
            for ((lo, hi), v) in b.min.iter_mut().zip(b.max.iter_mut()).zip(p) {
                *lo = lo.min(*v);
                *hi = hi.max(*v);
            }
        }
        Some(b)
    }
    /// Range of the intensities, `None` for an empty cloud.
    pub fn intensity_range(&self) -> Option<(f32, f32)> {
        let first = *self.intensity.first()?;
        Some(self.intensity.iter().fold((first, first), |(lo, hi), &i| (lo.min(i), hi.max(i))))
    }
}
