//! # Support: how many of the matches agree with a pose
//!
//! **Contract.** [`support_share`] is the share of a registration's correspondences that are
//! inliers at its final pose (0 when there are none). A pose whose share is below
//! [`LOW_SUPPORT_SHARE`] is *low support* ([`is_low_support`]): it is kept and returned, and
//! `vp2p register` warns, `vp2p bench` counts such pairs.
//!
//! What the flag says, measured with the shipped model at its default settings (1 px on the
//! feature grid): on scenes it knows (held-out synthetic streets, the trained-on KITTI drives)
//! every registration it got right had 9.8 % or more of its matches as inliers; on a drive of
//! another day (KITTI odometry 04, the validation drive) no pair reached 7.5 % and 97 of its 102
//! frames stayed under 8 %, where 86 % of the frames' poses are wrong. Below the threshold the
//! matches barely agree with any pose, the right one included (RANSAC then picks among
//! near-ties), which is what a scene unlike the model's training data looks like. It flags an
//! unfamiliar scene, not one wrong pose: within familiar scenes a share above it does not
//! promise success (a model with a third of its synthetic pairs wrong had as many failures
//! above the threshold as below it). The threshold was chosen on those validation figures (the
//! model card's "Support" section).

/// Below this share of inliers among the matches a pose is low support (module header).
pub const LOW_SUPPORT_SHARE: f64 = 0.08;

/// The share of `matches` that are `inliers` (0 for no matches).
pub fn support_share(inliers: usize, matches: usize) -> f64 {
    if matches == 0 {
        0.0
    } else {
        inliers as f64 / matches as f64
    }
}

/// A pose with `inliers` of `matches` is low support: its share is under [`LOW_SUPPORT_SHARE`].
pub fn is_low_support(inliers: usize, matches: usize) -> bool {
    support_share(inliers, matches) < LOW_SUPPORT_SHARE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn share_and_threshold() {
        assert_eq!(support_share(0, 0), 0.0);
        assert_eq!(support_share(25, 100), 0.25);
        assert!(is_low_support(0, 0));
        assert!(is_low_support(79, 1000) && !is_low_support(80, 1000));
        assert!(!is_low_support(300, 2400) && is_low_support(110, 2241));
    }
}
