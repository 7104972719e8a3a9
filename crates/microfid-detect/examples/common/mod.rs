//! What the `accuracy` and `decode_bound` examples share: how a single-marker row draws its
//! markers, so that both see the same markers for the same seed.

use microfid_codec::Polarity as CodecPolarity;
use microfid_synth::Levels;
use microfid_synth::presets::{Microscope, SingleMarker, Touching};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// One rendering condition of a single-marker row.
#[derive(Debug, Clone, Copy)]
pub struct Condition {
    /// Marker side, pixels: face-on, or the shortest side on the image (`side_on_image`).
    pub side_px: f64,
    /// Tilts are drawn from `0..tilt_max` degrees (0: face-on).
    pub tilt_max: f64,
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// Grey levels 100/140 instead of 60/200.
    pub low_contrast: bool,
    /// Border colour.
    pub polarity: CodecPolarity,
    /// `side_px` is the shortest side on the image, not face-on: the face-on side is
    /// `side_px / cos(tilt)` (the tilt foreshortens one pair of sides by about `cos(tilt)`).
    pub side_on_image: bool,
    /// What the microscope adds. With anything but [`Microscope::flat`], each marker is
    /// placed anywhere in its frame (so vignetting and gradients vary across it as they do
    /// off-centre) and the gradient's direction is drawn at random.
    pub microscope: Microscope,
    /// A structure of the border's colour flush against one edge: `None`, or what it is.
    pub touching: Option<TouchingKind>,
}

/// What touches the marker in a [`Condition`] (sizes in marker sides, drawn per marker).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(dead_code)] // `decode_bound` shares this module and uses no touching condition
pub enum TouchingKind {
    /// A trace 0.15–0.6 sides wide and 0.3–0.9 long, anywhere along the edge.
    Trace,
    /// A pad 1.2–2 sides wide, 0.3–0.9 deep, centred on the edge within ±0.1: it covers the
    /// whole edge.
    Pad,
}

impl Condition {
    /// The realistic condition: 65 px, tilt 0–60°, blur σ 1.2, noise σ 3, contrast 140, bright
    /// border, through [`Microscope::bright_field`].
    #[allow(dead_code)] // `decode_bound` shares this module and uses only the flat conditions
    pub fn realistic() -> Self {
        Self {
            side_px: 65.0,
            blur: 1.2,
            noise: 3.0,
            microscope: Microscope::bright_field(),
            ..Self::nominal()
        }
    }

    /// 60 px, tilt 0–60°, blur σ 1, noise σ 4, contrast 140, bright border, flat image.
    pub fn nominal() -> Self {
        Self {
            side_px: 60.0,
            tilt_max: 60.0,
            blur: 1.0,
            noise: 4.0,
            low_contrast: false,
            polarity: CodecPolarity::Bright,
            side_on_image: false,
            microscope: Microscope::flat(),
            touching: None,
        }
    }

    /// Marker `k` of a row with seed `seed`: random ID, tilt, in-plane rotation, offset within
    /// ±20 px of the principal point and noise seed, drawn in this order; then, for a
    /// microscope other than flat, an offset anywhere in the frame (keeping the marker inside)
    /// and the gradient's direction.
    pub fn marker(&self, seed: u64, k: usize) -> SingleMarker {
        let mut rng = StdRng::seed_from_u64(seed.wrapping_mul(1_000_003).wrapping_add(k as u64));
        let id = rng.random_range(0..=2047);
        let tilt_deg = if self.tilt_max > 0.0 {
            rng.random_range(0.0..self.tilt_max)
        } else {
            0.0
        };
        let side_px = if self.side_on_image {
            self.side_px / tilt_deg.to_radians().cos()
        } else {
            self.side_px
        };
        let mut spec = SingleMarker {
            id,
            side_px,
            tilt_deg,
            rotation_deg: rng.random_range(0.0..360.0),
            offset_px: [rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)],
            blur: self.blur,
            noise: self.noise,
            seed: rng.random(),
            polarity: self.polarity,
            levels: if self.low_contrast {
                Levels::low_contrast()
            } else {
                Levels::default()
            },
            textured: false,
            microscope: self.microscope,
            touching: None,
        };
        if self.microscope != Microscope::flat() {
            let (w, h) = spec.frame_size();
            let reach = |n: u32| (0.5 * f64::from(n) - 0.8 * side_px).max(20.0);
            let (rx, ry) = (reach(w), reach(h));
            spec.offset_px = [rng.random_range(-rx..rx), rng.random_range(-ry..ry)];
            spec.microscope.gradient_deg = rng.random_range(0.0..360.0);
        }
        if let Some(kind) = self.touching {
            let (width, slack) = match kind {
                TouchingKind::Trace => {
                    let w = rng.random_range(0.15..0.6);
                    (w, 0.5 - w / 2.0)
                }
                TouchingKind::Pad => (rng.random_range(1.2..2.0), 0.1),
            };
            spec.touching = Some(Touching {
                edge: rng.random_range(0..4),
                width,
                length: rng.random_range(0.3..0.9),
                offset: rng.random_range(-slack..=slack),
            });
        }
        spec
    }
}
