//! Voxel-grid downsampling: one point per occupied voxel, the mean of its points (position and
//! intensity), as Open3D's `voxel_down_sample` does. Voxel of a point: `floor(p / size)`.
//! Output order: voxels in order of their first point, so the result is deterministic.

use std::collections::HashMap;

use crate::cloud::PointCloud;

/// Integer voxel coordinates, `floor(p / voxel_size)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VoxelKey(pub [i32; 3]);

impl VoxelKey {
    pub fn of(p: &[f32; 3], voxel_size_m: f32) -> Self {
        Self([
            (p[0] / voxel_size_m).floor() as i32,
            (p[1] / voxel_size_m).floor() as i32,
            (p[2] / voxel_size_m).floor() as i32,
        ])
    }
}

/// Downsamples `cloud` on a grid of `voxel_size_m`.
pub fn voxel_downsample(cloud: &PointCloud, voxel_size_m: f32) -> PointCloud {
    let mut slot: HashMap<VoxelKey, usize> = HashMap::with_capacity(cloud.len());
    let mut sums: Vec<([f64; 3], f64, u32)> = Vec::new();
    for (p, &i) in cloud.xyz.iter().zip(&cloud.intensity) {
        let k = VoxelKey::of(p, voxel_size_m);
        let s = *slot.entry(k).or_insert_with(|| {
            sums.push(([0.0; 3], 0.0, 0));
            sums.len() - 1
        });
        let acc = &mut sums[s];
        for a in 0..3 {
            acc.0[a] += p[a] as f64;
        }
        acc.1 += i as f64;
        acc.2 += 1;
    }
    let mut out = PointCloud { xyz: Vec::with_capacity(sums.len()), intensity: Vec::with_capacity(sums.len()) };
    for (xyz, i, n) in sums {
        let n = n as f64;
        out.xyz.push([(xyz[0] / n) as f32, (xyz[1] / n) as f32, (xyz[2] / n) as f32]);
        out.intensity.push((i / n) as f32);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floors_and_averages() {
        assert_eq!(VoxelKey::of(&[-0.01, 0.0, 0.19], 0.1).0, [-1, 0, 1]);
        let c = PointCloud {
            xyz: vec![[0.01, 0.01, 0.01], [0.09, 0.03, 0.05], [0.5, 0.5, 0.5], [-0.02, 0.0, 0.0]],
            intensity: vec![1.0, 3.0, 5.0, 7.0],
        };
        let d = voxel_downsample(&c, 0.1);
        assert_eq!(d.len(), 3);
        assert!((d.xyz[0][0] - 0.05).abs() < 1e-6 && (d.intensity[0] - 2.0).abs() < 1e-6);
        assert_eq!(d.xyz[1], [0.5, 0.5, 0.5]);
        assert_eq!(d.intensity[2], 7.0);
    }
}
