//! Image and scan messages paired by time: each image with the scan nearest to it, when that
//! one lies within the tolerance; images without a scan so near are counted and listed, never
//! dropped in silence. A scan may serve two images (a camera faster than the LiDAR).

use serde::Serialize;

/// The default tolerance of `--max-skew-ms`: half a period of a 10 Hz LiDAR.
pub const DEFAULT_MAX_SKEW_MS: f64 = 50.0;

/// One image and its scan: indices into the lists given to [`pair_by_time`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pair {
    pub image: usize,
    pub scan: usize,
    /// The scan's time less the image's, nanoseconds.
    pub skew_ns: i64,
}

/// The pairs, and the images that found no scan within the tolerance.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Pairing {
    pub pairs: Vec<Pair>,
    /// Images (indices) with no scan within the tolerance, and how far the nearest was (ns;
    /// `None` when there is no scan at all).
    pub unpaired: Vec<(usize, Option<i64>)>,
    pub max_skew_ns: i64,
}

impl Pairing {
    /// The largest skew among the pairs, nanoseconds (0 without pairs).
    pub fn largest_skew_ns(&self) -> i64 {
        self.pairs.iter().map(|p| p.skew_ns.abs()).max().unwrap_or(0)
    }
    pub fn mean_abs_skew_ns(&self) -> f64 {
        if self.pairs.is_empty() {
            return 0.0;
        }
        self.pairs.iter().map(|p| p.skew_ns.abs() as f64).sum::<f64>() / self.pairs.len() as f64
    }
}

/// The tolerance in nanoseconds for `max_skew_ms` (finite, not negative, at most a day).
pub fn tolerance_ns(max_skew_ms: f64) -> Option<i64> {
    (max_skew_ms.is_finite() && (0.0..=86_400_000.0).contains(&max_skew_ms))
        .then(|| (max_skew_ms * 1e6).round() as i64)
}

/// Pairs `images` with `scans` (times in nanoseconds, any order): each image with the scan
/// nearest in time (the earlier one on a tie) when `|skew| <= max_skew_ns`.
pub fn pair_by_time(images: &[u64], scans: &[u64], max_skew_ns: i64) -> Pairing {
    let mut order: Vec<usize> = (0..scans.len()).collect();
    order.sort_by_key(|&k| (scans[k], k));
    let sorted: Vec<u64> = order.iter().map(|&k| scans[k]).collect();
    let mut out = Pairing { max_skew_ns, ..Default::default() };
    for (i, &t) in images.iter().enumerate() {
        let at = sorted.partition_point(|&s| s < t);
        let mut best: Option<(usize, i64)> = None;
        for k in [at.wrapping_sub(1), at] {
            if let Some(&s) = sorted.get(k) {
                let skew = s as i128 - t as i128;
                let skew = skew.clamp(-(i64::MAX as i128), i64::MAX as i128) as i64;
                if best.is_none_or(|(_, b)| skew.unsigned_abs() < b.unsigned_abs()) {
                    best = Some((order[k], skew));
                }
            }
        }
        match best {
            Some((scan, skew)) if skew.unsigned_abs() <= max_skew_ns as u64 => {
                out.pairs.push(Pair { image: i, scan, skew_ns: skew })
            }
            other => out.unpaired.push((i, other.map(|(_, s)| s))),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn each_image_takes_the_nearest_scan_within_the_tolerance() {
        // Scans at 10 Hz, out of order; images 3 ms after each, one 70 ms off, one before all.
        let scans = [200 * MS, 0, 100 * MS, 300 * MS];
        let images = [103 * MS, 3 * MS, 370 * MS, 196 * MS, 0];
        let p = pair_by_time(&images, &scans, tolerance_ns(50.0).unwrap());
        assert_eq!(
            p.pairs,
            vec![
                Pair { image: 0, scan: 2, skew_ns: -3_000_000 },
                Pair { image: 1, scan: 1, skew_ns: -3_000_000 },
                Pair { image: 3, scan: 0, skew_ns: 4_000_000 },
                Pair { image: 4, scan: 1, skew_ns: 0 },
            ]
        );
        assert_eq!(p.unpaired, vec![(2, Some(-70_000_000))]);
        assert_eq!(p.largest_skew_ns(), 4_000_000);
        let none = pair_by_time(&images, &[], 1);
        assert_eq!(none.unpaired.len(), 5);
        assert!(none.unpaired.iter().all(|(_, s)| s.is_none()));
    }

    #[test]
    fn the_tolerance_is_inclusive_and_checked() {
        let p = pair_by_time(&[0], &[50 * MS], tolerance_ns(50.0).unwrap());
        assert_eq!(p.pairs.len(), 1);
        let p = pair_by_time(&[0], &[50 * MS + 1], tolerance_ns(50.0).unwrap());
        assert_eq!(p.pairs.len(), 0);
        assert_eq!(tolerance_ns(f64::NAN), None);
        assert_eq!(tolerance_ns(-1.0), None);
        // Extreme times do not overflow.
        let p = pair_by_time(&[u64::MAX], &[0], i64::MAX);
        assert_eq!(p.pairs[0].skew_ns, i64::MIN + 1);
    }
}
