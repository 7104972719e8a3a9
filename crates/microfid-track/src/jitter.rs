//! The stability (jitter) test of the paper's section 4.3: how much static markers seem to
//! move.
//!
//! For every marker: the standard deviation of its centre over time. For `k = 1 … N`: the
//! standard deviation of the centre *averaged over k markers* (the paper's Fig. 9: averaging
//! several markers reduces the jitter). And the overlapping Allan deviation against averaging
//! time, which separates white noise (falls as `1/√τ`) from drift (rises).
//!
//! Deviations are given per axis (`sigma_x`, `sigma_y`) and as `sigma`, the per-axis RMS
//! `√((σx² + σy²) / 2)`, comparable with a one-dimensional sensor's standard deviation; the
//! radial RMS deviation is `√2 · sigma`. Units are pixels, and the unit of `scale` × pixels
//! when a scale is known.

use std::collections::BTreeMap;

use nalgebra::Point2;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrackError};
use crate::stats::{AllanPoint, mean, overlapping_allan, std_dev};

/// Standard deviations of a 2-D position series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Number of positions.
    pub samples: usize,
    /// Mean position, pixels.
    pub mean: [f64; 2],
    /// Standard deviation of x, pixels.
    pub sigma_x: f64,
    /// Standard deviation of y, pixels.
    pub sigma_y: f64,
    /// Per-axis RMS `√((σx² + σy²) / 2)`, pixels.
    pub sigma: f64,
}

impl Spread {
    /// The spread of `points`, or `None` with fewer than two.
    pub fn of(points: &[Point2<f64>]) -> Option<Self> {
        let xs: Vec<f64> = points.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = points.iter().map(|p| p.y).collect();
        let (sx, sy) = (std_dev(&xs)?, std_dev(&ys)?);
        Some(Self {
            samples: points.len(),
            mean: [mean(&xs)?, mean(&ys)?],
            sigma_x: sx,
            sigma_y: sy,
            sigma: ((sx * sx + sy * sy) / 2.0).sqrt(),
        })
    }
}

/// The jitter of one marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerJitter {
    /// The marker's ID.
    pub id: u16,
    /// Its spread over the frames it was seen in.
    pub spread: Spread,
    /// Allan deviation of x, pixels.
    pub allan_x: Vec<AllanPoint>,
    /// Allan deviation of y, pixels.
    pub allan_y: Vec<AllanPoint>,
}

/// The jitter of the position averaged over `count` markers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CountJitter {
    /// How many markers are averaged.
    pub count: usize,
    /// How many subsets of `count` markers were evaluated.
    pub subsets: usize,
    /// Mean over the subsets of the per-axis RMS `sigma`, pixels.
    pub sigma: f64,
    /// Smallest subset `sigma`, pixels.
    pub sigma_min: f64,
    /// Largest subset `sigma`, pixels.
    pub sigma_max: f64,
}

/// The complete stability report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct JitterReport {
    /// Frames analysed.
    pub frames: usize,
    /// Sample interval `τ0` of the Allan curves: seconds, or 1 (frame) without times.
    pub tau0: f64,
    /// Per marker, in ID order.
    pub markers: Vec<MarkerJitter>,
    /// Against the number of averaged markers, `count = 1 … N`.
    pub by_count: Vec<CountJitter>,
    /// Allan deviation (per-axis RMS of x and y) of the position averaged over all markers,
    /// in frames where all are seen; pixels.
    pub allan_all: Vec<AllanPoint>,
}

/// Largest number of marker subsets evaluated per count.
pub const MAX_SUBSETS: usize = 256;

/// Analyses a static sequence: `frames[i]` holds the centres (pixels) of the markers seen in
/// frame `i`; `tau0` is the frame interval (seconds, or 1.0 for frames).
///
/// Frames in which a marker is missing are skipped for that marker (and for the subsets that
/// contain it); the Allan curves treat the remaining frames as evenly spaced.
pub fn analyze(frames: &[BTreeMap<u16, Point2<f64>>], tau0: f64) -> JitterReport {
    let mut series: BTreeMap<u16, Vec<Point2<f64>>> = BTreeMap::new();
    for f in frames {
        for (&id, &p) in f {
            series.entry(id).or_default().push(p);
        }
    }
    let markers: Vec<MarkerJitter> = series
        .iter()
        .filter_map(|(&id, pts)| {
            let spread = Spread::of(pts)?;
            let xs: Vec<f64> = pts.iter().map(|p| p.x).collect();
            let ys: Vec<f64> = pts.iter().map(|p| p.y).collect();
            Some(MarkerJitter {
                id,
                spread,
                allan_x: overlapping_allan(&xs, tau0),
                allan_y: overlapping_allan(&ys, tau0),
            })
        })
        .collect();
    let ids: Vec<u16> = markers.iter().map(|m| m.id).collect();
    let by_count = (1..=ids.len())
        .filter_map(|k| {
            let sigmas: Vec<f64> = subsets(&ids, k, MAX_SUBSETS)
                .iter()
                .filter_map(|s| Spread::of(&averaged(frames, s)).map(|sp| sp.sigma))
                .collect();
            let n = sigmas.len();
            (n > 0).then(|| CountJitter {
                count: k,
                subsets: n,
                sigma: sigmas.iter().sum::<f64>() / n as f64,
                sigma_min: sigmas.iter().copied().fold(f64::INFINITY, f64::min),
                sigma_max: sigmas.iter().copied().fold(0.0, f64::max),
            })
        })
        .collect();
    let all = averaged(frames, &ids);
    let ax = overlapping_allan(&all.iter().map(|p| p.x).collect::<Vec<_>>(), tau0);
    let ay = overlapping_allan(&all.iter().map(|p| p.y).collect::<Vec<_>>(), tau0);
    let allan_all = ax
        .iter()
        .zip(&ay)
        .map(|(x, y)| AllanPoint {
            deviation: ((x.deviation.powi(2) + y.deviation.powi(2)) / 2.0).sqrt(),
            ..*x
        })
        .collect();
    JitterReport {
        frames: frames.len(),
        tau0,
        markers,
        by_count,
        allan_all,
    }
}

/// The mean centre of the markers `ids` in each frame where all of them are seen.
pub fn averaged(frames: &[BTreeMap<u16, Point2<f64>>], ids: &[u16]) -> Vec<Point2<f64>> {
    if ids.is_empty() {
        return Vec::new();
    }
    frames
        .iter()
        .filter_map(|f| {
            let pts: Option<Vec<_>> = ids.iter().map(|id| f.get(id)).collect();
            let pts = pts?;
            let sum = pts
                .iter()
                .fold(nalgebra::Vector2::zeros(), |acc, p| acc + p.coords);
            Some(Point2::from(sum / pts.len() as f64))
        })
        .collect()
}

/// Up to `cap` subsets of `k` elements of `ids`, in lexicographic order, thinned evenly when
/// there are more.
fn subsets(ids: &[u16], k: usize, cap: usize) -> Vec<Vec<u16>> {
    fn rec(ids: &[u16], k: usize, start: usize, cur: &mut Vec<u16>, out: &mut Vec<Vec<u16>>) {
        if cur.len() == k {
            out.push(cur.clone());
            return;
        }
        if out.len() > 100_000 {
            return;
        }
        for i in start..ids.len() {
            cur.push(ids[i]);
            rec(ids, k, i + 1, cur, out);
            cur.pop();
        }
    }
    let mut all = Vec::new();
    rec(ids, k, 0, &mut Vec::new(), &mut all);
    if all.len() <= cap {
        return all;
    }
    let step = all.len() as f64 / cap as f64;
    (0..cap)
        .filter_map(|i| all.get((i as f64 * step) as usize).cloned())
        .collect()
}

/// Spread σ (pixels) above which a marker of a "static" sequence is taken to move whatever the
/// others do: static jitter under a microscope is hundredths of a pixel.
pub const MOVING_SIGMA_PX: f64 = 1.0;

/// A marker's σ above this many times the median σ of all markers (and above
/// [`MOVING_MIN_SIGMA_PX`]) marks it as moving.
pub const MOVING_SIGMA_RATIO: f64 = 10.0;

/// Smallest σ (pixels) that [`MOVING_SIGMA_RATIO`] applies to: below it, a marker ten times
/// noisier than very quiet ones is still static jitter.
pub const MOVING_MIN_SIGMA_PX: f64 = 0.1;

impl JitterReport {
    /// The markers whose spread shows motion rather than jitter (σ over [`MOVING_SIGMA_PX`],
    /// or over [`MOVING_MIN_SIGMA_PX`] and [`MOVING_SIGMA_RATIO`] times the median σ of all
    /// markers), in ID order: their σ, and every average that includes them, measure the motion,
    /// not the sensor's jitter.
    #[must_use]
    pub fn moving_markers(&self) -> Vec<u16> {
        let mut sigmas: Vec<f64> = self.markers.iter().map(|m| m.spread.sigma).collect();
        sigmas.sort_by(f64::total_cmp);
        let median = sigmas.get(sigmas.len() / 2).copied().unwrap_or(0.0);
        self.markers
            .iter()
            .filter(|m| {
                let s = m.spread.sigma;
                s > MOVING_SIGMA_PX || (s > MOVING_MIN_SIGMA_PX && s > MOVING_SIGMA_RATIO * median)
            })
            .map(|m| m.id)
            .collect()
    }
}

/// The estimated frame interval: the median difference of consecutive known times (seconds),
/// or `None` when fewer than two times are known or they do not increase.
pub fn frame_interval(times: &[Option<f64>]) -> Option<f64> {
    let t: Vec<f64> = times.iter().flatten().copied().collect();
    let mut d: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(d[d.len() / 2])
}

/// Where the µm-per-pixel scale of a stability report comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// No scale: pixels only.
    Unknown,
    /// A known scale on the sample, µm per pixel.
    Known(f64),
    /// Two markers `b` and `c` a known distance apart (µm): the scale is that distance over
    /// their mean centre-to-centre distance on the image.
    Reference {
        /// First reference marker.
        b: u16,
        /// Second reference marker.
        c: u16,
        /// Their true centre-to-centre distance, µm.
        distance_um: f64,
    },
}

impl Scale {
    /// The scale in µm per pixel over `frames` (centres per frame), `None` for
    /// [`Scale::Unknown`].
    ///
    /// # Errors
    /// A known scale that is not positive, or reference markers never seen at least a pixel
    /// apart.
    pub fn um_per_px(&self, frames: &[BTreeMap<u16, Point2<f64>>]) -> Result<Option<f64>> {
        match *self {
            Self::Unknown => Ok(None),
            Self::Known(s) if s.is_finite() && s > 0.0 => Ok(Some(s)),
            Self::Known(s) => Err(TrackError::InvalidParameter {
                name: "scale_um_per_px",
                message: format!("{s} must be positive"),
            }),
            Self::Reference { b, c, distance_um } => {
                let d: Vec<f64> = frames
                    .iter()
                    .filter_map(|f| Some((f.get(&c)? - f.get(&b)?).norm()))
                    .collect();
                match mean(&d) {
                    Some(m) if m >= 1.0 => Ok(Some(distance_um / m)),
                    _ => Err(TrackError::NotEnoughData(format!(
                        "reference markers {b} and {c} never seen apart: no scale"
                    ))),
                }
            }
        }
    }
}

/// One point of an Allan curve in the stability record: pixels, and µm with a scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AllanLine {
    /// Averaging time, in the record's `tau_unit`.
    pub tau: f64,
    /// Averaging factor (consecutive samples averaged).
    pub m: usize,
    /// The deviation, pixels.
    pub px: f64,
    /// The deviation, µm (`null` without a scale).
    pub um: Option<f64>,
}

/// One marker's jitter in the stability record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerJitterLine {
    /// The marker's ID.
    pub id: u16,
    /// Frames it was seen in.
    pub samples: usize,
    /// Mean centre, pixels.
    pub mean_px: [f64; 2],
    /// Standard deviation of x, pixels.
    pub sigma_x_px: f64,
    /// Standard deviation of y, pixels.
    pub sigma_y_px: f64,
    /// Per-axis RMS of the two, pixels.
    pub sigma_px: f64,
    /// `sigma_px` in µm (`null` without a scale).
    pub sigma_um: Option<f64>,
    /// Allan deviation of x.
    pub allan_x: Vec<AllanLine>,
    /// Allan deviation of y.
    pub allan_y: Vec<AllanLine>,
}

/// The jitter of the position averaged over `count` markers, in the stability record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CountJitterLine {
    /// Markers averaged.
    pub count: usize,
    /// Subsets of `count` markers evaluated.
    pub subsets: usize,
    /// Mean subset σ, pixels.
    pub sigma_px: f64,
    /// Smallest subset σ, pixels.
    pub sigma_min_px: f64,
    /// Largest subset σ, pixels.
    pub sigma_max_px: f64,
    /// `sigma_px` in µm (`null` without a scale).
    pub sigma_um: Option<f64>,
}

/// What `microfid stability --json` prints: the [`JitterReport`] of a static sequence with
/// its time base, its scale and the markers that moved.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct StabilityRecord {
    /// Frames analysed.
    pub frames: usize,
    /// Sample interval of the Allan curves, in `tau_unit`.
    pub tau0: f64,
    /// `s` when frame times are known, else `frames`.
    pub tau_unit: &'static str,
    /// The scale, µm per pixel, if known.
    pub scale_um_per_px: Option<f64>,
    /// Markers that moved ([`JitterReport::moving_markers`]): their σ is motion, not jitter.
    pub moving_ids: Vec<u16>,
    /// Per marker, in ID order.
    pub markers: Vec<MarkerJitterLine>,
    /// Against the number of averaged markers.
    pub by_count: Vec<CountJitterLine>,
    /// Allan deviation of the all-marker average.
    pub allan: Vec<AllanLine>,
}

impl StabilityRecord {
    /// Analyses a static sequence: `frames[i]` holds the marker centres (pixels) of frame `i`,
    /// `times[i]` its time in seconds if known.
    ///
    /// # Errors
    /// From [`Scale::um_per_px`].
    pub fn analyze(
        frames: &[BTreeMap<u16, Point2<f64>>],
        times: &[Option<f64>],
        scale: Scale,
    ) -> Result<Self> {
        let scale = scale.um_per_px(frames)?;
        let tau0 = frame_interval(times);
        let report = analyze(frames, tau0.unwrap_or(1.0));
        let um = |px: f64| scale.map(|s| s * px);
        let allan = |a: &[AllanPoint]| -> Vec<AllanLine> {
            a.iter()
                .map(|p| AllanLine {
                    tau: p.tau,
                    m: p.m,
                    px: p.deviation,
                    um: um(p.deviation),
                })
                .collect()
        };
        let markers = report
            .markers
            .iter()
            .map(|m| MarkerJitterLine {
                id: m.id,
                samples: m.spread.samples,
                mean_px: m.spread.mean,
                sigma_x_px: m.spread.sigma_x,
                sigma_y_px: m.spread.sigma_y,
                sigma_px: m.spread.sigma,
                sigma_um: um(m.spread.sigma),
                allan_x: allan(&m.allan_x),
                allan_y: allan(&m.allan_y),
            })
            .collect();
        let by_count = report
            .by_count
            .iter()
            .map(|c| CountJitterLine {
                count: c.count,
                subsets: c.subsets,
                sigma_px: c.sigma,
                sigma_min_px: c.sigma_min,
                sigma_max_px: c.sigma_max,
                sigma_um: um(c.sigma),
            })
            .collect();
        Ok(Self {
            frames: report.frames,
            tau0: report.tau0,
            tau_unit: if tau0.is_some() { "s" } else { "frames" },
            scale_um_per_px: scale,
            moving_ids: report.moving_markers(),
            markers,
            by_count,
            allan: allan(&report.allan_all),
        })
    }
}

impl std::fmt::Display for StabilityRecord {
    /// The human report (`microfid stability` without `--json`): per marker σ, σ against the
    /// number of averaged markers, the Allan deviation of the average; nm beside px with a
    /// scale. One line each, every line ending in a newline.
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let f = |px: f64| match self.scale_um_per_px {
            Some(s) => format!("{px:.4} px = {:.1} nm", s * px * 1e3),
            None => format!("{px:.4} px"),
        };
        let tau_unit = self.tau_unit;
        writeln!(out, "{} frames, τ0 = {} {tau_unit}", self.frames, self.tau0)?;
        if let Some(s) = self.scale_um_per_px {
            writeln!(out, "scale {s:.5} µm/px")?;
        }
        writeln!(
            out,
            "per marker (σ = per-axis RMS standard deviation of the centre):"
        )?;
        for m in &self.markers {
            writeln!(
                out,
                "  id {:>4}: σ {} (σx {:.4}, σy {:.4} px), {} frames",
                m.id,
                f(m.sigma_px),
                m.sigma_x_px,
                m.sigma_y_px,
                m.samples
            )?;
        }
        writeln!(out, "position averaged over k markers:")?;
        for c in &self.by_count {
            writeln!(
                out,
                "  k = {}: σ {} ({} subsets, {:.4}–{:.4} px)",
                c.count,
                f(c.sigma_px),
                c.subsets,
                c.sigma_min_px,
                c.sigma_max_px
            )?;
        }
        writeln!(out, "Allan deviation of the all-marker average:")?;
        for a in &self.allan {
            writeln!(out, "  τ = {:>10.4} {tau_unit}: {}", a.tau, f(a.px))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic unit-variance noise.
    fn noise(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed;
        move || {
            // Sum of 12 uniforms − 6: approximately N(0, 1).
            (0..12)
                .map(|_| {
                    s = s
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (s >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        }
    }

    #[test]
    fn a_marker_that_moves_is_flagged_and_quiet_ones_are_not() {
        let mut n = noise(3);
        let frames: Vec<BTreeMap<u16, Point2<f64>>> = (0..50)
            .map(|i| {
                let mut f = BTreeMap::new();
                f.insert(2, Point2::new(100.0 + 0.02 * n(), 50.0 + 0.02 * n()));
                // Twice as noisy, still static.
                f.insert(5, Point2::new(300.0 + 0.04 * n(), 50.0 + 0.04 * n()));
                // A stage moving 0.5 px a frame.
                f.insert(
                    20,
                    Point2::new(200.0 + 0.5 * f64::from(i), 150.0 + 0.02 * n()),
                );
                f
            })
            .collect();
        assert_eq!(analyze(&frames, 0.1).moving_markers(), vec![20]);
        let still: Vec<_> = frames
            .iter()
            .map(|f| {
                f.iter()
                    .filter(|(id, _)| **id != 20)
                    .map(|(k, v)| (*k, *v))
                    .collect()
            })
            .collect();
        assert!(analyze(&still, 0.1).moving_markers().is_empty());
    }

    #[test]
    fn averaging_independent_markers_divides_sigma_by_sqrt_k() {
        let mut n = noise(7);
        let sigma = 0.05;
        let frames: Vec<BTreeMap<u16, Point2<f64>>> = (0..4000)
            .map(|_| {
                (0..4u16)
                    .map(|id| {
                        let base = f64::from(id) * 100.0;
                        (id, Point2::new(base + sigma * n(), 50.0 + sigma * n()))
                    })
                    .collect()
            })
            .collect();
        let r = analyze(&frames, 0.1);
        assert_eq!(r.markers.len(), 4);
        for m in &r.markers {
            assert!(
                (m.spread.sigma / sigma - 1.0).abs() < 0.06,
                "{:?}",
                m.spread
            );
            assert!((m.allan_x[0].deviation / sigma - 1.0).abs() < 0.08);
        }
        assert_eq!(r.by_count.len(), 4);
        assert_eq!(r.by_count[1].subsets, 6);
        for c in &r.by_count {
            let expected = sigma / (c.count as f64).sqrt();
            assert!((c.sigma / expected - 1.0).abs() < 0.06, "{c:?}");
        }
        assert!((r.allan_all[0].tau - 0.1).abs() < 1e-12);
        assert!((r.allan_all[0].deviation / (sigma / 2.0) - 1.0).abs() < 0.08);
    }

    #[test]
    fn the_record_scales_from_the_reference_pair_or_refuses() {
        let mut n = noise(11);
        let frames: Vec<BTreeMap<u16, Point2<f64>>> = (0..20)
            .map(|_| {
                BTreeMap::from([
                    (1, Point2::new(100.0 + 0.02 * n(), 50.0 + 0.02 * n())),
                    (2, Point2::new(300.0 + 0.02 * n(), 50.0 + 0.02 * n())),
                ])
            })
            .collect();
        let times: Vec<Option<f64>> = (0..20).map(|i| Some(f64::from(i) * 0.1)).collect();
        let scale = Scale::Reference {
            b: 1,
            c: 2,
            distance_um: 100.0,
        };
        let r = StabilityRecord::analyze(&frames, &times, scale).unwrap();
        let s = r.scale_um_per_px.unwrap();
        assert!((s - 0.5).abs() < 1e-3, "{s}");
        assert_eq!((r.tau_unit, r.markers.len()), ("s", 2));
        assert!((r.tau0 - 0.1).abs() < 1e-12);
        let m = &r.markers[0];
        assert_eq!(m.sigma_um, Some(m.sigma_px * s));
        assert!(r.moving_ids.is_empty());

        let unseen = Scale::Reference {
            b: 1,
            c: 9,
            distance_um: 100.0,
        };
        assert!(StabilityRecord::analyze(&frames, &times, unseen).is_err());
        assert!(Scale::Known(-1.0).um_per_px(&frames).is_err());
        let none = StabilityRecord::analyze(&frames, &[], Scale::Unknown).unwrap();
        assert_eq!((none.tau_unit, none.scale_um_per_px), ("frames", None));
    }

    #[test]
    fn missing_frames_are_skipped_and_intervals_estimated() {
        let mut frames = vec![BTreeMap::new(); 5];
        for (i, f) in frames.iter_mut().enumerate() {
            f.insert(1, Point2::new(i as f64, 0.0));
            if i % 2 == 0 {
                f.insert(2, Point2::new(10.0, 0.0));
            }
        }
        let r = analyze(&frames, 1.0);
        assert_eq!(r.markers[0].spread.samples, 5);
        assert_eq!(r.markers[1].spread.samples, 3);
        assert_eq!(r.markers[1].spread.sigma, 0.0);
        assert_eq!(averaged(&frames, &[1, 2]).len(), 3);
        assert_eq!(
            frame_interval(&[Some(0.0), None, Some(0.5), Some(1.0), Some(1.6)]),
            Some(0.5)
        );
        assert_eq!(frame_interval(&[Some(1.0)]), None);
        assert_eq!(subsets(&[1, 2, 3, 4, 5], 2, 4).len(), 4);
    }
}
