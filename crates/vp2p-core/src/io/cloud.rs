//! Cloud files: dispatch on the extension, and the raw float-record formats.
//!
//! - KITTI Velodyne `.bin`: little-endian f32 records `x y z reflectance` (16 bytes).
//! - nuScenes `.pcd.bin`: little-endian f32 records `x y z intensity ring` (20 bytes).
//! - `.pcd` (ascii / binary / binary_compressed) and `.ply` (ascii / binary, either byte order): see [`super::pcd`],
//!   [`super::ply`].
//!
//! Clouds come back in the sensor's own frame, as stored.

use std::path::Path;

use super::file::{check_regular, read_file, Limits};
use super::point_checks::{check_finite, non_empty};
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

/// Reads a cloud, choosing the format from the file name, within the default [`Limits`].
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    read_cloud_with(path, &Limits::DEFAULT)
}

/// [`read_cloud`] within `limits` (file size, points per cloud).
pub fn read_cloud_with(path: &Path, limits: &Limits) -> Result<PointCloud> {
    let format = CloudFormat::from_path(path).ok_or_else(|| Error::Unsupported {
        path: path.to_path_buf(),
        what: "not a cloud file (expected .bin, .pcd.bin, .pcd or .ply)".into(),
    })?;
    read_cloud_as_with(path, format, limits)
}

/// Reads a cloud in the given format, within the default [`Limits`].
pub fn read_cloud_as(path: &Path, format: CloudFormat) -> Result<PointCloud> {
    read_cloud_as_with(path, format, &Limits::DEFAULT)
}

/// Reads a cloud in the given format within `limits`. The raw float records are checked
/// against the file's size before the file is read; PCD and PLY headers' point counts before
/// any point is stored.
pub fn read_cloud_as_with(path: &Path, format: CloudFormat, limits: &Limits) -> Result<PointCloud> {
    let fields = match format {
        CloudFormat::KittiBin => Some(4),
        CloudFormat::NuScenesBin => Some(5),
        CloudFormat::Pcd | CloudFormat::Ply => None,
    };
    if let Some(fields) = fields {
        let len = check_regular(path)?.len();
        check_record_count(path, len, fields * 4, limits.max_cloud_points)?;
    }
    let bytes = read_file(path, limits.max_cloud_bytes, "a cloud")?;
    match format {
        CloudFormat::KittiBin => parse_f32_records_within(path, &bytes, 4, limits.max_cloud_points),
        CloudFormat::NuScenesBin => {
            parse_f32_records_within(path, &bytes, 5, limits.max_cloud_points)
        }
        CloudFormat::Pcd => super::pcd::parse(path, &bytes, limits),
        CloudFormat::Ply => super::ply::parse(path, &bytes, limits.max_cloud_points),
    }
}

/// A file of `len` bytes must hold whole `record`-byte records, at most `max_points` of them.
fn check_record_count(path: &Path, len: u64, record: usize, max_points: u64) -> Result<u64> {
    if !len.is_multiple_of(record as u64) {
        return Err(Error::RecordSize { path: path.to_path_buf(), len, record });
    }
    let n = len / record as u64;
    if n > max_points {
        return Err(Error::TooManyPoints { path: path.to_path_buf(), count: n, limit: max_points });
    }
    Ok(n)
}

/// Parses little-endian f32 records of `fields` floats, the first four being x, y, z, intensity
/// (at most [`Limits::DEFAULT`]'s points).
pub fn parse_f32_records(path: &Path, bytes: &[u8], fields: usize) -> Result<PointCloud> {
    parse_f32_records_within(path, bytes, fields, Limits::DEFAULT.max_cloud_points)
}

/// [`parse_f32_records`] of at most `max_points` records.
pub fn parse_f32_records_within(
    path: &Path,
    bytes: &[u8],
    fields: usize,
    max_points: u64,
) -> Result<PointCloud> {
    let record = fields * 4;
    let n = check_record_count(path, bytes.len() as u64, record, max_points)? as usize;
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
        let nu: Vec<u8> =
            [1.0f32, 2.0, 3.0, 9.0, 31.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(parse_f32_records(p, &nu, 5).unwrap().intensity, vec![9.0]);
        assert!(matches!(
            parse_f32_records(p, &bytes[..30], 4),
            Err(Error::RecordSize { len: 30, record: 16, .. })
        ));
        assert!(matches!(parse_f32_records(p, &[], 4), Err(Error::EmptyCloud { .. })));
        let nan = records(&[[1.0, 2.0, 3.0, 0.5], [4.0, f32::NAN, 6.0, 0.25]]);
        assert!(matches!(
            parse_f32_records(p, &nan, 4),
            Err(Error::NonFinite { index: 1, offset: 16, .. })
        ));
        let inf = records(&[[f32::INFINITY, 2.0, 3.0, 0.5]]);
        assert!(matches!(parse_f32_records(p, &inf, 4), Err(Error::NonFinite { index: 0, .. })));
        // More points than the cap: refused, whether parsed or read from a file.
        assert!(matches!(
            parse_f32_records_within(p, &bytes, 4, 1),
            Err(Error::TooManyPoints { count: 2, limit: 1, .. })
        ));
    }

    #[test]
    fn files_beyond_the_limits_are_refused_before_they_are_read() {
        let dir = std::env::temp_dir().join(format!("vp2p-cloud-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bin = dir.join("000000.bin");
        std::fs::write(
            &bin,
            records(&[[1.0, 2.0, 3.0, 0.5], [4.0, 5.0, 6.0, 0.25], [7.0, 8.0, 9.0, 1.0]]),
        )
        .unwrap();
        assert_eq!(read_cloud(&bin).unwrap().len(), 3);
        let two = Limits { max_cloud_points: 2, ..Limits::DEFAULT };
        let e = read_cloud_with(&bin, &two).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("000000.bin: 3 points, more than the 2 points a cloud may hold"),
            "{e}"
        );
        let small = Limits { max_cloud_bytes: 40, ..Limits::DEFAULT };
        assert!(matches!(
            read_cloud_with(&bin, &small),
            Err(Error::TooLarge { len: 48, limit: 40, .. })
        ));
        // A folder (or a FIFO, a device) under a cloud's name.
        let folder = dir.join("folder.bin");
        std::fs::create_dir_all(&folder).unwrap();
        assert!(matches!(read_cloud(&folder), Err(Error::NotRegularFile { .. })));
        let pcd = dir.join("big.pcd");
        std::fs::write(
            &pcd,
            "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 3\nDATA ascii\n1 2 3\n4 5 6\n7 8 9\n",
        )
        .unwrap();
        assert!(matches!(
            read_cloud_with(&pcd, &two),
            Err(Error::TooManyPoints { count: 3, limit: 2, .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn format_from_name() {
        assert_eq!(
            CloudFormat::from_path(Path::new("a/b__LIDAR_TOP__1.pcd.bin")),
            Some(CloudFormat::NuScenesBin)
        );
        assert_eq!(CloudFormat::from_path(Path::new("000001.bin")), Some(CloudFormat::KittiBin));
        assert_eq!(CloudFormat::from_path(Path::new("x.PLY")), Some(CloudFormat::Ply));
        assert_eq!(CloudFormat::from_path(Path::new("x.png")), None);
    }
}
