//! Detector parameters, their defaults and their validation.

use serde::{Deserialize, Serialize};

use crate::DetectError;

/// Which marker printings to look for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolarityMode {
    /// Both printings in one pass: the local mean is computed once and thresholded both ways.
    #[default]
    Auto,
    /// Bright border on a dark ground only (gold on silicon).
    Bright,
    /// Dark border on a bright ground only (ink on paper).
    Dark,
}

/// How the adaptive threshold's local mean is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ThresholdMean {
    /// On the frame's 2 × 2 blocks ([`microfid_threshold::BinnedPolarityMasks`]): a window as
    /// wide as the block (for 31 px: 15 blocks and a quarter-weighted block past each end),
    /// interpolated bilinearly to each pixel; the masks stay at full resolution. About 0.6×
    /// the time of the exact masks; they differ from the exact ones only at pixels within a
    /// grey level or two of their threshold. Blocks outside
    /// [`BinnedPolarityMasks::MIN_BLOCK_SIZE`](microfid_threshold::BinnedPolarityMasks::MIN_BLOCK_SIZE)
    /// to [`BinnedPolarityMasks::MAX_BLOCK_SIZE`](microfid_threshold::BinnedPolarityMasks::MAX_BLOCK_SIZE)
    /// (7–255 px) use the exact mean.
    #[default]
    Binned,
    /// The exact box mean of every pixel's block (`cv::adaptiveThreshold` with
    /// `ADAPTIVE_THRESH_MEAN_C`, bit for bit).
    Exact,
}

/// Smoothing applied before the adaptive threshold (the paper's `cvSmooth`).
///
/// Smoothing only shapes the binary image; corners are always refined on the unsmoothed
/// grayscale image, so it costs no accuracy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum Smoothing {
    /// A 3 × 3 box filter on frames whose estimated noise σ
    /// ([`microfid_threshold::noise_sigma`]) is at least `min_noise` grey levels, none on
    /// quieter ones (the default, with [`Smoothing::AUTO_MIN_NOISE`]). Noise comparable to
    /// the threshold offset breaks the thin border ring of small, low-contrast markers in the
    /// binary image; the box filter divides it by three. Estimating the noise costs a sample
    /// of about 65 000 pixels.
    Auto {
        /// Smallest estimated noise σ, grey levels, at which the frame is smoothed.
        min_noise: f32,
    },
    /// No smoothing (fastest; fine when noise σ is small next to the threshold constant).
    None,
    /// Box filter of odd side `size` pixels.
    Box {
        /// Odd kernel side in pixels, ≥ 3.
        size: u32,
    },
    /// Gaussian blur of standard deviation `sigma` pixels (kernel side `2·⌈3σ⌉ + 1`).
    Gaussian {
        /// Standard deviation in pixels, > 0.
        sigma: f32,
    },
}

impl Smoothing {
    /// [`Smoothing::Auto`]'s default `min_noise`, grey levels. In the `decode_bound`
    /// example's rows of 400 markers of contrast 40 under noise σ 8, a 3 × 3 box before the
    /// threshold raised detection from 74 % to 82.5 % (14 px on the image, blur σ 1) and from
    /// 91.5 % to 97.5 % (20 px, blur σ 1.5), mostly by markers that had not become quad
    /// candidates; it helped at σ 4 too. The detection bench's frames (σ 2, read as 2.03–2.06 by `stage_times`) stay
    /// unsmoothed, so quiet frames pay only for the estimate.
    pub const AUTO_MIN_NOISE: f32 = 3.0;
}

impl Default for Smoothing {
    /// [`Smoothing::Auto`] with [`Smoothing::AUTO_MIN_NOISE`].
    fn default() -> Self {
        Smoothing::Auto {
            min_noise: Self::AUTO_MIN_NOISE,
        }
    }
}

/// Parameters of the [`Detector`](crate::Detector). `Default` gives values that work for
/// markers of 14 px to several hundred px on 8-bit microscope frames.
///
/// In JSON (`detect --config`), every field is optional (missing ones take the default) and
/// an unknown field is an error, so that a misspelt name is not silently ignored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorConfig {
    /// Which printings to look for.
    pub polarity: PolarityMode,
    /// Smoothing before the threshold.
    pub smoothing: Smoothing,
    /// Adaptive threshold neighbourhood: odd side in pixels, ≥ 3. The cost per pixel does not
    /// depend on it. It should exceed a marker's cell on the image for the border ring to come
    /// out whole.
    pub threshold_block_size: u32,
    /// How the threshold's local mean over that block is computed.
    pub threshold_mean: ThresholdMean,
    /// How far (grey levels) a pixel must stand out from its local mean to count as marker
    /// colour. Larger values reject more noise and texture; smaller ones find fainter markers.
    pub threshold_offset: f64,
    /// Polygon simplification tolerance as a fraction of the contour's perimeter.
    pub polygon_epsilon_rate: f64,
    /// Smallest outer side length, in pixels, of a marker worth decoding (compared with the
    /// traced outline, which runs through the outermost pixel centres and so is about a pixel
    /// short of the marker's outer side). The paper's limit is 12 px (2 × 2 pixels per cell);
    /// the default of 8 px reads face-on 10 px markers (`docs/accuracy.md`, small markers)
    /// with no false positive on the clutter and MEMS-die frames there. Markers touching a
    /// structure are searched from 12 px ([`crate::outline::TOUCHING_MIN_SIDE_PX`]).
    pub min_side_px: f64,
    /// Largest perimeter of a candidate relative to the image's perimeter `2 (w + h)`.
    pub max_perimeter_rate: f64,
    /// Smallest distance of any candidate corner from the image border, in pixels.
    pub min_border_distance_px: f64,
    /// Largest relative difference between the contour's area and its quadrilateral's area
    /// (the paper's "area compared with the fitted rectangle"), plus a band of
    /// [`AREA_BAND_PX`](crate::quad::AREA_BAND_PX) along the perimeter.
    pub max_area_mismatch: f64,
    /// Largest distance between the contour's centroid and the quadrilateral's diagonal
    /// intersection, relative to the mean side length (the paper's "centre check").
    pub max_center_offset: f64,
    /// Also look for markers whose outline is not a quadrilateral because a structure of the
    /// border's colour touches one side (a gold trace or pad against a gold marker, a trench
    /// along a dark one): three sides in a row of the outline are closed into a candidate
    /// ([`crate::outline`]), whose hidden side is left out of the ground check. Such
    /// detections say so in [`Detection::open_side`](crate::Detection).
    pub touching_candidates: bool,
    /// Refine corners to subpixel accuracy by fitting the four outer edges.
    pub refine_corners: bool,
    /// After decoding a marker with cells of at least 5 px (and up to about 110 px), refit its
    /// corners to every edge of its decoded cell pattern ([`crate::gridfit`]); needs
    /// `refine_corners`. Off by default: under the bright-field condition of
    /// `docs/accuracy.md` it lowers the corner RMS of 48–100 px markers by 20–40 %, but costs
    /// about 30 ms of CPU per marker (more than the rest of the detection).
    pub pattern_fit: bool,
    /// Smallest contrast, in grey levels, between the S and D cell means of a marker.
    pub min_cell_contrast: f64,
    /// Border cells allowed to have the wrong colour (0 = strict, as the spec's default).
    pub border_tolerance: u8,
    /// Smallest step from the border cells to the ground just outside each of the four edges,
    /// as a fraction of the marker's cell contrast (the spec's ground has the D colour). Rejects
    /// candidates whose "edges" are not edges: halos around other markers, texture, clutter.
    /// 0 disables the check.
    pub min_ground_contrast: f64,
    /// Smallest cell-reading confidence ([`Detection::confidence`](crate::Detection), in
    /// [0, 1]) of a reported marker. Reads this marginal are where wrong IDs come from: when
    /// this default was chosen, on the crowded frames of the `accuracy` example
    /// (`--only crowded`), the one wrong ID had 0.007, while no correct one of 9704 was below
    /// 0.02 (not re-measured since).
    pub min_confidence: f64,
    /// Use rayon inside a frame (smoothing and threshold bands, and the candidates' refinement
    /// and decoding). Turn off when frames are already processed in parallel, or to measure
    /// single-core cost. Needs the `rayon` feature; without it detection is always
    /// single-threaded. Results are the same either way.
    pub parallel: bool,
    /// Per-frame budget: most candidates (quads that passed the cheap border check) whose
    /// corners are refined and cells decoded in one frame. Larger quads go first; the rest
    /// are skipped and counted in [`FrameStats::budget_skipped`](crate::FrameStats). Bounds
    /// the cost of a frame full of marker-like squares.
    pub max_refined_per_frame: usize,
    /// Per-frame budget: most small candidates (cells under 5 px) read with the blurred
    /// pattern fit, the detector's most expensive step (milliseconds per candidate), in one
    /// frame; larger candidates go first, the rest are skipped and counted as above.
    pub max_pattern_fits_per_frame: usize,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            polarity: PolarityMode::Auto,
            smoothing: Smoothing::default(),
            threshold_block_size: 31,
            threshold_mean: ThresholdMean::Binned,
            threshold_offset: 7.0,
            polygon_epsilon_rate: 0.05,
            min_side_px: 8.0,
            max_perimeter_rate: 1.0,
            min_border_distance_px: 2.0,
            max_area_mismatch: 0.2,
            max_center_offset: 0.15,
            touching_candidates: true,
            refine_corners: true,
            pattern_fit: false,
            min_cell_contrast: 10.0,
            border_tolerance: 0,
            min_ground_contrast: 0.3,
            min_confidence: 0.02,
            parallel: true,
            max_refined_per_frame: Self::DEFAULT_MAX_REFINED,
            max_pattern_fits_per_frame: Self::DEFAULT_MAX_PATTERN_FITS,
        }
    }
}

impl DetectorConfig {
    /// Default of [`DetectorConfig::max_refined_per_frame`].
    pub const DEFAULT_MAX_REFINED: usize = 512;
    /// Default of [`DetectorConfig::max_pattern_fits_per_frame`].
    pub const DEFAULT_MAX_PATTERN_FITS: usize = 32;

    /// Checks every parameter; the detector calls this in [`Detector::new`](crate::Detector::new).
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad =
            |name: &'static str, reason: String| Err(DetectError::InvalidConfig { name, reason });
        if self.threshold_block_size < 3 || self.threshold_block_size.is_multiple_of(2) {
            return bad(
                "threshold_block_size",
                format!("must be odd and ≥ 3, got {}", self.threshold_block_size),
            );
        }
        self.smoothing.validate()?;
        for (name, value, lo, hi, rule) in self.ranges() {
            if !(value.is_finite() && value >= lo && value <= hi) {
                return bad(name, format!("{rule}, got {value}"));
            }
        }
        if self.border_tolerance > 4 {
            return bad(
                "border_tolerance",
                format!("must be ≤ 4 cells, got {}", self.border_tolerance),
            );
        }
        Ok(())
    }

    /// The real-valued parameters: (name, value, smallest, largest, what the error says).
    fn ranges(&self) -> [(&'static str, f64, f64, f64, &'static str); 10] {
        [
            (
                "threshold_offset",
                self.threshold_offset,
                0.0,
                255.0,
                "must be in [0, 255]",
            ),
            (
                "polygon_epsilon_rate",
                self.polygon_epsilon_rate,
                1e-4,
                0.25,
                "must be in [1e-4, 0.25]",
            ),
            (
                "min_side_px",
                self.min_side_px,
                4.0,
                1e6,
                "must be in [4, 1e6] px",
            ),
            (
                "max_perimeter_rate",
                self.max_perimeter_rate,
                0.01,
                4.0,
                "must be in [0.01, 4]",
            ),
            (
                "min_border_distance_px",
                self.min_border_distance_px,
                0.0,
                1e6,
                "must be in [0, 1e6] px",
            ),
            (
                "max_area_mismatch",
                self.max_area_mismatch,
                0.0,
                1.0,
                "must be in [0, 1]",
            ),
            (
                "max_center_offset",
                self.max_center_offset,
                0.0,
                1.0,
                "must be in [0, 1]",
            ),
            (
                "min_cell_contrast",
                self.min_cell_contrast,
                0.0,
                255.0,
                "must be in [0, 255]",
            ),
            (
                "min_ground_contrast",
                self.min_ground_contrast,
                0.0,
                1.0,
                "must be in [0, 1]",
            ),
            (
                "min_confidence",
                self.min_confidence,
                0.0,
                1.0,
                "must be in [0, 1]",
            ),
        ]
    }
}

impl Smoothing {
    /// Checks the smoothing's parameter.
    fn validate(&self) -> Result<(), DetectError> {
        let reason = match *self {
            Smoothing::Auto { min_noise } if !(min_noise.is_finite() && min_noise >= 0.0) => {
                format!("auto min_noise must be finite and ≥ 0, got {min_noise}")
            }
            Smoothing::Box { size } if size < 3 || size % 2 == 0 => {
                format!("box size must be odd and ≥ 3, got {size}")
            }
            Smoothing::Gaussian { sigma }
                if !(sigma.is_finite() && sigma > 0.0 && sigma <= 20.0) =>
            {
                format!("gaussian sigma must be in (0, 20], got {sigma}")
            }
            _ => return Ok(()),
        };
        Err(DetectError::InvalidConfig {
            name: "smoothing",
            reason,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A change that makes one parameter invalid.
    type Spoil = fn(&mut DetectorConfig);

    fn rejected_field(config: &DetectorConfig) -> Option<&'static str> {
        match config.validate() {
            Err(DetectError::InvalidConfig { name, .. }) => Some(name),
            _ => None,
        }
    }

    #[test]
    fn defaults_are_valid_and_each_bad_parameter_is_named() {
        assert!(DetectorConfig::default().validate().is_ok());
        let even = DetectorConfig {
            threshold_block_size: 30,
            ..DetectorConfig::default()
        };
        assert_eq!(rejected_field(&even), Some("threshold_block_size"));
        let cases: [(&str, Spoil); 10] = [
            ("threshold_offset", |c| c.threshold_offset = -1.0),
            ("polygon_epsilon_rate", |c| c.polygon_epsilon_rate = 0.5),
            ("min_side_px", |c| c.min_side_px = 2.0),
            ("max_perimeter_rate", |c| c.max_perimeter_rate = f64::NAN),
            ("min_border_distance_px", |c| {
                c.min_border_distance_px = -0.5
            }),
            ("max_area_mismatch", |c| c.max_area_mismatch = 1.5),
            ("max_center_offset", |c| c.max_center_offset = f64::INFINITY),
            ("min_cell_contrast", |c| c.min_cell_contrast = 300.0),
            ("min_ground_contrast", |c| c.min_ground_contrast = -0.1),
            ("min_confidence", |c| c.min_confidence = f64::NAN),
        ];
        for (name, spoil) in cases {
            let mut c = DetectorConfig::default();
            spoil(&mut c);
            assert_eq!(rejected_field(&c), Some(name));
        }
        for smoothing in [
            Smoothing::Auto {
                min_noise: f32::NAN,
            },
            Smoothing::Auto { min_noise: -1.0 },
            Smoothing::Box { size: 4 },
            Smoothing::Gaussian { sigma: 0.0 },
        ] {
            let c = DetectorConfig {
                smoothing,
                ..DetectorConfig::default()
            };
            assert_eq!(rejected_field(&c), Some("smoothing"), "{smoothing:?}");
        }
    }

    #[test]
    fn smoothing_reads_from_json_with_its_kind() {
        let auto: Smoothing = serde_json::from_str(r#"{"kind": "auto", "min_noise": 5.0}"#)
            .expect("valid smoothing JSON");
        assert_eq!(auto, Smoothing::Auto { min_noise: 5.0 });
        let none: Smoothing = serde_json::from_str(r#"{"kind": "none"}"#).expect("valid JSON");
        assert_eq!(none, Smoothing::None);
        // A configuration file that does not name the smoothing gets the automatic one.
        let config: DetectorConfig =
            serde_json::from_str(r#"{"threshold_offset": 5.0}"#).expect("valid config JSON");
        assert_eq!(
            config.smoothing,
            Smoothing::Auto {
                min_noise: Smoothing::AUTO_MIN_NOISE
            }
        );
    }
}
