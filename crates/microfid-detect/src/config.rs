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

/// Smoothing applied before the adaptive threshold (the paper's `cvSmooth`).
///
/// Smoothing only shapes the binary image; corners are always refined on the unsmoothed
/// grayscale image, so it costs no accuracy.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum Smoothing {
    /// No smoothing (fastest; fine when noise σ is small next to the threshold constant).
    #[default]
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

/// Parameters of the [`Detector`](crate::Detector). `Default` gives values that work for
/// markers of 14 px to several hundred px on 8-bit microscope frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DetectorConfig {
    /// Which printings to look for.
    pub polarity: PolarityMode,
    /// Smoothing before the threshold.
    pub smoothing: Smoothing,
    /// Adaptive threshold neighbourhood: odd side in pixels, ≥ 3. The cost per pixel does not
    /// depend on it. It should exceed a marker's cell on the image for the border ring to come
    /// out whole.
    pub threshold_block_size: u32,
    /// How far (grey levels) a pixel must stand out from its local mean to count as marker
    /// colour. Larger values reject more noise and texture; smaller ones find fainter markers.
    pub threshold_offset: f64,
    /// Polygon simplification tolerance as a fraction of the contour's perimeter.
    pub polygon_epsilon_rate: f64,
    /// Smallest outer side length, in pixels, of a marker worth decoding. The paper's lower
    /// limit is 12 px (2 × 2 pixels per cell).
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
    /// Refine corners to subpixel accuracy by fitting the four outer edges.
    pub refine_corners: bool,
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
    /// [0, 1]) of a reported marker. Reads this marginal are where wrong IDs come from: in the
    /// crowded frames of `docs/accuracy.md` the one wrong ID had 0.007, while no correct one of
    /// 9704 was below 0.02.
    pub min_confidence: f64,
    /// Use rayon inside a frame (smoothing and threshold bands, and the candidates' refinement
    /// and decoding). Turn off when frames are already processed in parallel, or to measure
    /// single-core cost. Needs the `rayon` feature; without it detection is always
    /// single-threaded. Results are the same either way.
    pub parallel: bool,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            polarity: PolarityMode::Auto,
            smoothing: Smoothing::None,
            threshold_block_size: 31,
            threshold_offset: 7.0,
            polygon_epsilon_rate: 0.05,
            min_side_px: 12.0,
            max_perimeter_rate: 1.0,
            min_border_distance_px: 2.0,
            max_area_mismatch: 0.2,
            max_center_offset: 0.15,
            refine_corners: true,
            min_cell_contrast: 10.0,
            border_tolerance: 0,
            min_ground_contrast: 0.3,
            min_confidence: 0.02,
            parallel: true,
        }
    }
}

impl DetectorConfig {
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
        match self.smoothing {
            Smoothing::None => {}
            Smoothing::Box { size } if size < 3 || size % 2 == 0 => {
                return bad(
                    "smoothing",
                    format!("box size must be odd and ≥ 3, got {size}"),
                );
            }
            Smoothing::Gaussian { sigma }
                if !(sigma.is_finite() && sigma > 0.0 && sigma <= 20.0) =>
            {
                return bad(
                    "smoothing",
                    format!("gaussian sigma must be in (0, 20], got {sigma}"),
                );
            }
            _ => {}
        }
        // Real-valued parameters: (name, value, smallest, largest, what the error says).
        let ranges: [(&'static str, f64, f64, f64, &str); 10] = [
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
            ("min_side_px", self.min_side_px, 4.0, 1e6, "must be ≥ 4 px"),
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
                "must be ≥ 0",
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
        ];
        for (name, value, lo, hi, rule) in ranges {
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
    }
}
