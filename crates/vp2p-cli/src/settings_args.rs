//! The inference settings on the command line (`register`, `demo`, `bench`): a named preset
//! (`--preset default|published`) and flags that each change one field of it
//! (`vp2p_core::settings`).

use anyhow::Result;
use vp2p_core::settings::{InferenceSettings, MatcherKind, PnpSolver, Preset, SettingsOverrides};

#[derive(clap::Args, Clone, Debug, Default)]
pub struct SettingsArgs {
    /// The inference settings to start from: `default` (the model's own, from its metadata) or
    /// `published` (the paper's: arg-max matcher, EPnP in RANSAC, 500 iterations, 1 px, no
    /// refinement). The flags below change one field each.
    #[arg(long, alias = "pipeline", value_parser = parse_preset)]
    pub preset: Option<Preset>,
    /// Matcher [default: the preset's].
    #[arg(long, value_enum)]
    pub matcher: Option<MatcherKind>,
    /// Dual-softmax temperature [default: the preset's].
    #[arg(long, allow_negative_numbers = true)]
    pub temperature: Option<f32>,
    /// Overlap score a pixel or point must exceed, in [0, 1] [default: the preset's].
    #[arg(long, allow_negative_numbers = true, value_parser = crate::option_ranges::score_threshold)]
    pub score_threshold: Option<f32>,
    /// Most pixels kept [default: the preset's].
    #[arg(long, allow_negative_numbers = true, value_parser = crate::option_ranges::cap)]
    pub max_pixels: Option<usize>,
    /// Most points kept [default: the preset's].
    #[arg(long, allow_negative_numbers = true, value_parser = crate::option_ranges::cap)]
    pub max_points: Option<usize>,
    /// When fewer pixels (points) pass the threshold, keep this many of the highest scores
    /// [default: the preset's; 0: the threshold alone].
    #[arg(long, allow_negative_numbers = true)]
    pub min_kept: Option<usize>,
    /// Minimal solver of PnP-RANSAC [default: the preset's].
    #[arg(long, value_enum)]
    pub solver: Option<PnpSolver>,
    /// Most RANSAC iterations [default: the preset's].
    #[arg(long, allow_negative_numbers = true, value_parser = crate::option_ranges::ransac_iterations)]
    pub ransac_iterations: Option<usize>,
    /// RANSAC inlier threshold, pixels of the feature grid [default: the preset's].
    #[arg(long, allow_negative_numbers = true, value_parser = crate::option_ranges::ransac_threshold_px)]
    pub ransac_threshold_px: Option<f64>,
    /// Local optimisation in RANSAC, `true` or `false` [default: the preset's].
    #[arg(long, value_name = "BOOL")]
    pub local_optimization: Option<bool>,
    /// Refine the pose on the inliers (robust Levenberg-Marquardt) and report its covariance.
    #[arg(long)]
    pub refine: bool,
    /// Do not level the cloud's ground onto the model's training ground plane (after the
    /// nominal axis change; models that record no such plane are never levelled).
    #[arg(long)]
    pub no_level_ground: bool,
    /// Half-width of the band around the ground plane that counts as ground when it is fitted,
    /// metres, in (0, 1] [default: the preset's, 0.03 for the shipped model: about twice a
    /// Velodyne's range noise; widen it for a noisier LiDAR].
    #[arg(long, allow_negative_numbers = true, value_parser = crate::option_ranges::ground_band_m)]
    pub ground_band_m: Option<f64>,
}

fn parse_preset(text: &str) -> std::result::Result<Preset, String> {
    text.parse().map_err(|e: vp2p_core::Error| e.to_string())
}

impl SettingsArgs {
    /// The flags' changes, field by field.
    pub fn overrides(&self) -> SettingsOverrides {
        SettingsOverrides {
            matcher: self.matcher,
            temperature: self.temperature,
            score_threshold: self.score_threshold,
            max_pixels: self.max_pixels,
            max_points: self.max_points,
            min_kept: self.min_kept,
            solver: self.solver,
            max_iterations: self.ransac_iterations,
            threshold_px: self.ransac_threshold_px,
            local_optimization: self.local_optimization,
            refine: self.refine.then_some(true),
            level_ground: self.no_level_ground.then_some(false),
            ground_band_m: self.ground_band_m,
        }
    }

    /// The settings of `preset` (or `--preset`, or `default`) for a model whose own are
    /// `model`, with the flags' changes.
    pub fn settings(
        &self,
        model: &InferenceSettings,
        preset: Option<Preset>,
    ) -> Result<InferenceSettings> {
        let base = preset.or(self.preset).unwrap_or_default().settings(model);
        Ok(self.overrides().apply(&base)?)
    }
}
