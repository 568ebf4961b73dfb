//! Voxel-grid downsampling: one point per occupied voxel, the mean of its points (position and
//! intensity), as Open3D's `voxel_down_sample` does. Voxel of a point: `floor(p / size)`.
//! Output order: voxels sorted by their packed key (lexicographic in x, y, z), so the result is
//! deterministic; points are grouped by a radix sort of their keys (no hashing).

use crate::cloud::PointCloud;
use crate::voxel_key::{pack, radix_sort_pairs, voxel_of};

/// Downsamples `cloud` on a grid of `voxel_size_m`. Points too far for the packed keys
/// (beyond about 2^20 voxels from the origin: 100 km at 0.1 m) are dropped.
pub fn voxel_downsample(cloud: &PointCloud, voxel_size_m: f32) -> PointCloud {
    let mut keyed: Vec<(u64, u32)> = cloud
        .xyz
        .iter()
        .enumerate()
        .filter_map(|(i, p)| pack(voxel_of(p, voxel_size_m)).map(|k| (k, i as u32)))
        .collect();
    radix_sort_pairs(&mut keyed);
    let mut out = PointCloud::default();
    let mut start = 0;
    while start < keyed.len() {
        let key = keyed[start].0;
        let mut end = start;
        let (mut sum, mut inten) = ([0f64; 3], 0f64);
        while end < keyed.len() && keyed[end].0 == key {
            let i = keyed[end].1 as usize;
            let p = cloud.xyz[i];
            for a in 0..3 {
                sum[a] += p[a] as f64;
            }
            inten += cloud.intensity[i] as f64;
            end += 1;
        }
        let n = (end - start) as f64;
        out.xyz.push([(sum[0] / n) as f32, (sum[1] / n) as f32, (sum[2] / n) as f32]);
        out.intensity.push((inten / n) as f32);
        start = end;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floors_and_averages() {
        assert_eq!(voxel_of(&[-0.01, 0.0, 0.19], 0.1), [-1, 0, 1]);
        let c = PointCloud {
            xyz: vec![[0.01, 0.01, 0.01], [0.09, 0.03, 0.05], [0.5, 0.5, 0.5], [-0.02, 0.0, 0.0]],
            intensity: vec![1.0, 3.0, 5.0, 7.0],
        };
        let d = voxel_downsample(&c, 0.1);
        assert_eq!(d.len(), 3);
        // Sorted by voxel: (-1, 0, 0), (0, 0, 0), (5, 5, 5).
        assert_eq!(d.intensity[0], 7.0);
        assert!((d.xyz[1][0] - 0.05).abs() < 1e-6 && (d.intensity[1] - 2.0).abs() < 1e-6);
        assert_eq!(d.xyz[2], [0.5, 0.5, 0.5]);
    }
}
