//! Cloud files: dispatch on the extension, and the raw float-record formats.
//!
//! - KITTI Velodyne `.bin`: little-endian f32 records `x y z reflectance` (16 bytes).
//! - nuScenes `.pcd.bin`: little-endian f32 records `x y z intensity ring` (20 bytes).
//! - `.pcd` (ascii / binary) and `.ply` (ascii / binary little-endian): see [`super::pcd`],
//!   [`super::ply`].
//!
//! Clouds come back in the sensor's own frame, as stored.

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// The cloud formats the data layer reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudFormat {
    KittiBin,
    NuScenesBin,
    Pcd,
    Ply,
}

impl CloudFormat {
    /// The format a file name implies, if any.
    pub fn from_path(path: &Path) -> Option<Self> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".pcd.bin") {
            Some(Self::NuScenesBin)
        } else if name.ends_with(".bin") {
            Some(Self::KittiBin)
        } else if name.ends_with(".pcd") {
            Some(Self::Pcd)
        } else if name.ends_with(".ply") {
            Some(Self::Ply)
        } else {
            None
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::KittiBin => "KITTI velodyne .bin (x y z reflectance, f32)",
            Self::NuScenesBin => "nuScenes .pcd.bin (x y z intensity ring, f32)",
            Self::Pcd => "PCD",
            Self::Ply => "PLY",
        }
    }
}

/// Reads a cloud, choosing the format from the file name.
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    let format = CloudFormat::from_path(path).ok_or_else(|| Error::Unsupported {
        path: path.to_path_buf(),
        what: "not a cloud file (expected .bin, .pcd.bin, .pcd or .ply)".into(),
    })?;
    read_cloud_as(path, format)
}

/// Reads a cloud in the given format.
pub fn read_cloud_as(path: &Path, format: CloudFormat) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    match format {
        CloudFormat::KittiBin => parse_f32_records(path, &bytes, 4),
        CloudFormat::NuScenesBin => parse_f32_records(path, &bytes, 5),
        CloudFormat::Pcd => super::pcd::parse(path, &bytes),
        CloudFormat::Ply => super::ply::parse(path, &bytes),
    }
}

/// Parses little-endian f32 records of `fields` floats, the first four being x, y, z, intensity.
pub fn parse_f32_records(path: &Path, bytes: &[u8], fields: usize) -> Result<PointCloud> {
    let record = fields * 4;
    if bytes.len() % record != 0 {
        return Err(Error::RecordSize { path: path.to_path_buf(), len: bytes.len() as u64, record });
    }
    let n = bytes.len() / record;
    let mut cloud = PointCloud { xyz: Vec::with_capacity(n), intensity: Vec::with_capacity(n) };
    for (i, rec) in bytes.chunks_exact(record).enumerate() {
        let f = |k: usize| f32::from_le_bytes(rec[4 * k..4 * k + 4].try_into().unwrap());
        let vals = [f(0), f(1), f(2), f(3)];
        check_finite(path, i, (i * record) as u64, &vals)?;
        cloud.xyz.push([vals[0], vals[1], vals[2]]);
        cloud.intensity.push(vals[3]);
    }
    non_empty(path, cloud)
}

/// Errors on the first non-finite value of a point.
pub(crate) fn check_finite(path: &Path, index: usize, offset: u64, vals: &[f32]) -> Result<()> {
    match vals.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(Error::NonFinite { path: path.to_path_buf(), index, offset, value }),
        None => Ok(()),
    }
}

pub(crate) fn non_empty(path: &Path, cloud: PointCloud) -> Result<PointCloud> {
    if cloud.is_empty() {
        Err(Error::EmptyCloud { path: path.to_path_buf() })
    } else {
        Ok(cloud)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn records(points: &[[f32; 4]]) -> Vec<u8> {
        points.iter().flatten().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn reads_records_and_rejects_bad_ones() {
        let p = Path::new("x.bin");
        let bytes = records(&[[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 0.25]]);
        let c = parse_f32_records(p, &bytes, 4).unwrap();
        assert_eq!(c.xyz, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(c.intensity, vec![0.5, 0.25]);
        // nuScenes: 5 floats, the fifth (ring) ignored.
        let nu: Vec<u8> = [1.0f32, 2.0, 3.0, 9.0, 31.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(parse_f32_records(p, &nu, 5).unwrap().intensity, vec![9.0]);
        assert!(matches!(parse_f32_records(p, &bytes[..30], 4), Err(Error::RecordSize { len: 30, record: 16, .. })));
        assert!(matches!(parse_f32_records(p, &[], 4), Err(Error::EmptyCloud { .. })));
        let nan = records(&[[1.0, 2.0, 3.0, 0.5], [4.0, f32::NAN, 6.0, 0.25]]);
        assert!(matches!(parse_f32_records(p, &nan, 4), Err(Error::NonFinite { index: 1, offset: 16, .. })));
        let inf = records(&[[f32::INFINITY, 2.0, 3.0, 0.5]]);
        assert!(matches!(parse_f32_records(p, &inf, 4), Err(Error::NonFinite { index: 0, .. })));
    }

    #[test]
    fn format_from_name() {
        assert_eq!(CloudFormat::from_path(Path::new("a/b__LIDAR_TOP__1.pcd.bin")), Some(CloudFormat::NuScenesBin));
        assert_eq!(CloudFormat::from_path(Path::new("000001.bin")), Some(CloudFormat::KittiBin));
        assert_eq!(CloudFormat::from_path(Path::new("x.PLY")), Some(CloudFormat::Ply));
        assert_eq!(CloudFormat::from_path(Path::new("x.png")), None);
    }
}
