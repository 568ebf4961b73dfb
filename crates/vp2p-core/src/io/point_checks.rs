//! What every cloud reader checks of the points it decodes.

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// Errors on the first non-finite value of a point.
pub(crate) fn check_finite(path: &Path, index: usize, offset: u64, vals: &[f32]) -> Result<()> {
    match vals.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(Error::NonFinite { path: path.to_path_buf(), index, offset, value }),
        None => Ok(()),
    }
}

/// The cloud, or an error if it holds no point.
pub(crate) fn non_empty(path: &Path, cloud: PointCloud) -> Result<PointCloud> {
    if cloud.is_empty() {
        Err(Error::EmptyCloud { path: path.to_path_buf() })
    } else {
        Ok(cloud)
    }
}
