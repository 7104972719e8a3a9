//! The detector: owns every buffer and runs the whole pipeline frame after frame.

use std::time::{Duration, Instant};

use image::GrayImage;
use microfid_codec::{
    DecodeOptions, Decoded, GRID_SIZE, ImageCells, SIDE_CELLS, decode, decode_with_erasures,
    is_border,
};
use microfid_contour::{
    ApproxMethod, Contour, ContourError, ContourTracer, RetrievalMode, approx_poly_dp_into,
};
use microfid_pose::apply_homography;
use microfid_subpix::{QuadRefineParams, SubpixError, refine_quad, refine_quad_with_fixed_side};
use microfid_threshold::{
    AdaptiveParams, AdaptiveThreshold, BinnedPolarityMasks, BoxFilter, GaussianBlur, MaskSide,
    noise_sigma,
};
use nalgebra::{Matrix3, Point2};
use serde::{Deserialize, Serialize};

use crate::cells::{
    CellMeans, CellReading, CellSystem, GRID_CHECK_MIN_CELL_PX, GRID_SIZES, cell_homography,
    classify, classify_known, equalize, grid_core_errors, grid_fit_errors_visible,
    ground_contrast_per_edge, sample_cells, samples_for_cell,
};
use crate::codebook::{CodewordMatch, match_codeword};
use crate::gridfit::refine_by_pattern;
use crate::markerfit::refine_with_pattern;
use crate::nested;
use crate::occluded::{self, known_cells};
use crate::openside::place_open_side;
use crate::outline::outline_quads;
use crate::quad::{Quad, quad_candidate};
use crate::{
    DetectError, Detection, DetectorConfig, HiddenSide, Polarity, PolarityMode, Smoothing,
    ThresholdMean, TouchingSide,
};

/// A rectangle of pixels `[x, x + width) × [y, y + height)`: where region-limited detection
/// looks, and the tracker's search boxes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Region {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl Region {
    /// The region clipped to an image of `width × height`; `None` if nothing is left.
    pub fn clipped(&self, width: u32, height: u32) -> Option<Self> {
        let x0 = self.x.min(width);
        let y0 = self.y.min(height);
        let x1 = self.x.saturating_add(self.width).min(width);
        let y1 = self.y.saturating_add(self.height).min(height);
        (x1 > x0 && y1 > y0).then_some(Self {
            x: x0,
            y: y0,
            width: x1 - x0,
            height: y1 - y0,
        })
    }

    /// The box covering `[x0, x1] × [y0, y1]` (pixel coordinates, OpenCV convention), clipped
    /// to a `width × height` image; `None` when nothing is left.
    pub fn covering(x0: f64, y0: f64, x1: f64, y1: f64, width: u32, height: u32) -> Option<Self> {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return None;
        }
        let clip = |v: f64, max: u32| v.clamp(0.0, f64::from(max)) as u32;
        let (ax, ay) = (clip(x0.floor(), width), clip(y0.floor(), height));
        let (bx, by) = (clip(x1.ceil() + 1.0, width), clip(y1.ceil() + 1.0, height));
        (bx > ax && by > ay).then_some(Self {
            x: ax,
            y: ay,
            width: bx - ax,
            height: by - ay,
        })
    }

    /// Whether the centre of `o` lies inside this box.
    pub fn contains_centre_of(&self, o: &Self) -> bool {
        let (cx, cy) = (
            u64::from(o.x) * 2 + u64::from(o.width),
            u64::from(o.y) * 2 + u64::from(o.height),
        );
        (u64::from(self.x) * 2..u64::from(self.x + self.width) * 2).contains(&cx)
            && (u64::from(self.y) * 2..u64::from(self.y + self.height) * 2).contains(&cy)
    }

    /// Whether two boxes overlap.
    pub fn overlaps(&self, o: &Self) -> bool {
        self.x < o.x + o.width
            && o.x < self.x + self.width
            && self.y < o.y + o.height
            && o.y < self.y + self.height
    }

    /// The smallest box containing both.
    pub fn union(&self, o: &Self) -> Self {
        let x = self.x.min(o.x);
        let y = self.y.min(o.y);
        let x1 = (self.x + self.width).max(o.x + o.width);
        let y1 = (self.y + self.height).max(o.y + o.height);
        Self {
            x,
            y,
            width: x1 - x,
            height: y1 - y,
        }
    }

    /// Area in pixels.
    pub fn area(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }
}

/// Counts of what each stage kept in the last frame, and the wall time each stage took, for
/// tuning and diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct FrameStats {
    /// Outer contours traced (both polarities).
    pub contours: usize,
    /// Candidates: contours that passed the quad checks, and the candidates closed from three
    /// sides of outlines that did not ([`DetectorConfig::touching_candidates`]).
    pub quads: usize,
    /// Quads that passed the cheap border check and had their corners refined.
    pub refined: usize,
    /// Quads that decoded to a marker (before removing duplicates).
    pub decoded: usize,
    /// Whether the frame was smoothed before the threshold (always with a fixed smoothing,
    /// by the frame's noise with [`Smoothing::Auto`]).
    pub smoothed: bool,
    /// Wall time of smoothing and the local mean (with [`ThresholdMean::Exact`], also of the
    /// masks).
    pub threshold_time: Duration,
    /// Wall time of contour tracing, polygon simplification and the quad checks (with
    /// [`ThresholdMean::Binned`], also of the masks, which are made row by row straight into
    /// the tracers' buffers).
    pub contour_time: Duration,
    /// Wall time of corner refinement and decoding (all candidates, on the rayon pool when
    /// `parallel`).
    pub decode_time: Duration,
    /// Candidates skipped because the frame's budget for expensive work was spent
    /// ([`DetectorConfig::max_refined_per_frame`],
    /// [`DetectorConfig::max_pattern_fits_per_frame`]); 0 on ordinary frames. When it is not
    /// 0, markers among the skipped candidates were not looked at.
    pub budget_skipped: usize,
    /// Candidates that read as nothing and were searched again inside for a marker of the
    /// other printing (a dark marker on a gold pad: [`crate::nested`]).
    pub nested_searches: usize,
    /// Squares tried for candidates that read as nothing and may be the visible part of a
    /// marker an occluder hides ([`crate::occluded`]).
    pub occlusion_hypotheses: usize,
}

/// The masks' local mean ([`ThresholdMean`]).
enum Threshold {
    Exact(AdaptiveThreshold),
    Binned(BinnedPolarityMasks),
}

impl Threshold {
    fn new(config: &DetectorConfig) -> Result<Self, microfid_threshold::ThresholdError> {
        let block = config.threshold_block_size;
        Ok(
            if config.threshold_mean == ThresholdMean::Binned
                && (BinnedPolarityMasks::MIN_BLOCK_SIZE..=BinnedPolarityMasks::MAX_BLOCK_SIZE)
                    .contains(&block)
            {
                Self::Binned(BinnedPolarityMasks::new(block)?.with_parallel(config.parallel))
            } else {
                Self::Exact(
                    AdaptiveThreshold::new(AdaptiveParams::mean(block, 0.0))?
                        .with_parallel(config.parallel),
                )
            },
        )
    }
}

enum Smoother {
    None,
    /// The 3 × 3 box filter, applied when the frame's noise σ reaches the threshold.
    Auto(BoxFilter, f64),
    Box(BoxFilter),
    Gaussian(GaussianBlur),
}

/// The marker detector. Create it once with [`Detector::new`] and call [`Detector::detect`] on
/// every frame: the buffers for the smoothed image, the binary masks and the
/// contour tracer are kept and reused, so steady-state detection does not allocate per pixel.
pub struct Detector {
    config: DetectorConfig,
    /// `config` for the candidates inside a host's box ([`nested::nested_config`]).
    nested_config: DetectorConfig,
    smoother: Smoother,
    threshold: Threshold,
    /// One tracer per polarity (bright, dark), so both masks can be traced at once.
    tracers: [ContourTracer; 2],
    smoothed: GrayImage,
    bright_mask: GrayImage,
    dark_mask: GrayImage,
    region: GrayImage,
    /// The box of a host searched for a nested marker ([`nested`]).
    nested: GrayImage,
    stats: FrameStats,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Detector {
    /// Validates `config` and prepares the stages.
    pub fn new(config: DetectorConfig) -> Result<Self, DetectError> {
        config.validate()?;
        let stage = |e: &dyn std::fmt::Display| DetectError::InvalidConfig {
            name: "threshold_block_size",
            reason: e.to_string(),
        };
        let smoother = match config.smoothing {
            Smoothing::None => Smoother::None,
            Smoothing::Auto { min_noise } => Smoother::Auto(
                BoxFilter::new(3, 3)
                    .map_err(|e| stage(&e))?
                    .with_parallel(config.parallel),
                f64::from(min_noise),
            ),
            Smoothing::Box { size } => Smoother::Box(
                BoxFilter::new(size, size)
                    .map_err(|e| stage(&e))?
                    .with_parallel(config.parallel),
            ),
            Smoothing::Gaussian { sigma } => Smoother::Gaussian(
                GaussianBlur::new(0, f64::from(sigma))
                    .map_err(|e| DetectError::InvalidConfig {
                        name: "smoothing",
                        reason: e.to_string(),
                    })?
                    .with_parallel(config.parallel),
            ),
        };
        let threshold = Threshold::new(&config).map_err(|e| stage(&e))?;
        Ok(Self {
            nested_config: nested::nested_config(&config),
            config,
            smoother,
            threshold,
            tracers: [ContourTracer::new(), ContourTracer::new()],
            smoothed: GrayImage::new(0, 0),
            bright_mask: GrayImage::new(0, 0),
            dark_mask: GrayImage::new(0, 0),
            region: GrayImage::new(0, 0),
            nested: GrayImage::new(0, 0),
            stats: FrameStats::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// What each stage kept in the last frame.
    pub fn stats(&self) -> FrameStats {
        self.stats
    }

    /// Finds and decodes every marker in `image`.
    ///
    /// Markers are returned sorted by ID (then by x of the centre). An empty image gives an
    /// empty list.
    pub fn detect(&mut self, image: &GrayImage) -> Vec<Detection> {
        let mut out = Vec::new();
        self.detect_into(image, &mut out);
        out
    }

    /// As [`Detector::detect`], appending to a caller's vector (cleared first).
    pub fn detect_into(&mut self, image: &GrayImage, out: &mut Vec<Detection>) {
        out.clear();
        self.stats = FrameStats::default();
        if image.width() < 8 || image.height() < 8 {
            return;
        }
        self.run(image, out);
        finish(out);
    }

    /// Detects markers inside `region` of `image` only (clipped to the image); coordinates are
    /// in the full image. Used by tracking to search near a marker's last position.
    pub fn detect_in_region(&mut self, image: &GrayImage, region: Region) -> Vec<Detection> {
        let mut out = Vec::new();
        self.stats = FrameStats::default();
        let Some(r) = region.clipped(image.width(), image.height()) else {
            return out;
        };
        if r.width < 8 || r.height < 8 {
            return out;
        }
        if r.x == 0 && r.y == 0 && r.width == image.width() && r.height == image.height() {
            return self.detect(image);
        }
        let mut sub = std::mem::take(&mut self.region);
        copy_region(image, r, &mut sub);
        self.run(&sub, &mut out);
        self.region = sub;
        let (dx, dy) = (f64::from(r.x), f64::from(r.y));
        let shift = Matrix3::new(1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0);
        for d in &mut out {
            for c in &mut d.corners {
                c.x += dx;
                c.y += dy;
            }
            d.center.x += dx;
            d.center.y += dy;
            d.homography = shift * d.homography;
        }
        finish(&mut out);
        out
    }

    /// Smoothing, threshold and contours: the frame's quad candidates, bright first (`None`
    /// if the threshold rejects the frame); records the counts and the stages' times.
    fn candidates(&mut self, image: &GrayImage) -> Option<Vec<(Quad, Polarity)>> {
        let t0 = Instant::now();
        let smoothed_ok = self.smooth(image);
        self.stats.smoothed = smoothed_ok;
        let smoothed = std::mem::take(&mut self.smoothed);
        let src = if smoothed_ok { &smoothed } else { image };
        let wanted = [
            self.config.polarity != PolarityMode::Dark,
            self.config.polarity != PolarityMode::Bright,
        ];
        let traced = self.trace_candidates(src, wanted, false);
        self.smoothed = smoothed;
        let (t1, quads) = traced?;
        self.stats.threshold_time = t1 - t0;
        self.stats.quads = quads.len();
        self.stats.contour_time = t1.elapsed();
        Some(quads)
    }

    /// Threshold and contours of `src` (already smoothed) for the `wanted` printings (bright,
    /// dark): the quad candidates, bright first, and when the masks' local mean was ready
    /// (`None` if the threshold rejects the image). Adds the contours traced to the stats.
    /// `nested`: `src` is a host's box, whose candidates may come closer to its edge.
    fn trace_candidates(
        &mut self,
        src: &GrayImage,
        wanted: [bool; 2],
        nested: bool,
    ) -> Option<(Instant, Vec<(Quad, Polarity)>)> {
        let (w, h) = src.dimensions();
        let [want_bright, want_dark] = wanted;
        let offset = self.config.threshold_offset;
        let config = if nested {
            &self.nested_config
        } else {
            &self.config
        };
        let tracers = &mut self.tracers;
        let t1;
        let traced = match &mut self.threshold {
            Threshold::Binned(masks) => {
                let mean = masks.prepare(src, offset).ok()?;
                t1 = Instant::now();
                // The masks are made row by row straight into the tracers' buffers.
                trace_both(tracers, wanted, (w, h), config, |side, tracer, scratch| {
                    tracer.trace_rows(
                        w,
                        h,
                        RetrievalMode::External,
                        ApproxMethod::None,
                        |y, row| {
                            mean.mask_row(y, side, scratch, row);
                        },
                    )
                })
            }
            Threshold::Exact(t) => {
                for (&want, mask) in wanted
                    .iter()
                    .zip([&mut self.bright_mask, &mut self.dark_mask])
                {
                    if want {
                        resize(mask, w, h);
                    }
                }
                let (bright, dark) = (&mut self.bright_mask, &mut self.dark_mask);
                t.polarity_masks_into(
                    src,
                    offset,
                    want_bright.then_some(&mut *bright),
                    want_dark.then_some(&mut *dark),
                )
                .ok()?;
                t1 = Instant::now();
                let masks = [&*bright, &*dark];
                trace_both(tracers, wanted, (w, h), config, |side, tracer, _| {
                    let mask = masks[usize::from(side == MaskSide::Dark)];
                    tracer.trace(mask, RetrievalMode::External, ApproxMethod::None)
                })
            }
        };
        let mut quads = Vec::new();
        for (contours, q) in traced {
            self.stats.contours += contours;
            quads.extend(q);
        }
        Some((t1, quads))
    }

    fn run(&mut self, image: &GrayImage, out: &mut Vec<Detection>) {
        let Some(quads) = self.candidates(image) else {
            return;
        };
        let t2 = Instant::now();
        let mut spent = (0, 0);
        let failed = self.refine_and_decode_all(image, &quads, &mut spent, out);
        // Candidates that read as nothing may hold a marker of the other printing.
        let hosts: Vec<&(Quad, Polarity)> = quads
            .iter()
            .zip(&failed)
            .filter(|&(_, &f)| f)
            .map(|(q, _)| q)
            .collect();
        // … or be what an occluder leaves of one; so may those that read, through the cells an
        // occluder leaves whole, as a marker squeezed onto the occluder's edge.
        let extended = self.occlusion_hypotheses(image, &quads);
        if !hosts.is_empty() {
            let nested = self.nested_candidates(image, hosts);
            self.stats.quads += nested.len();
            self.refine_and_decode_all(image, &nested, &mut spent, out);
        }
        if !extended.is_empty() {
            self.refine_and_decode_all(image, &extended, &mut spent, out);
        }
        self.stats.decode_time = t2.elapsed();
    }

    /// The cheap rejections (the border check) on every candidate, then refinement and
    /// decoding of those that pass within the frame's budget (`spent`: refinements and
    /// pattern fits so far), appending the detections. Returns, per candidate, whether it was
    /// looked at and read as nothing (rejected by the border check or not decoded).
    fn refine_and_decode_all(
        &mut self,
        image: &GrayImage,
        quads: &[(Quad, Polarity)],
        spent: &mut (usize, usize),
        out: &mut Vec<Detection>,
    ) -> Vec<bool> {
        let config = &self.config;
        let plausible = map_maybe_parallel(quads, config.parallel, |(quad, polarity)| {
            !config.refine_corners || plausible_border(image, quad, *polarity, config)
        });
        let mut failed: Vec<bool> = plausible.iter().map(|&p| !p).collect();
        let work = self.schedule(quads, &plausible, spent);
        let config = &self.config;
        let decoded = map_maybe_parallel(&work, config.parallel, |&(i, _)| {
            let (quad, polarity) = &quads[i];
            refine_and_decode(image, quad, *polarity, config)
        });
        for (&(i, _), outcome) in work.iter().zip(decoded) {
            self.stats.refined += 1;
            match outcome {
                Some(det) => {
                    self.stats.decoded += 1;
                    out.push(det);
                }
                None => failed[i] = true,
            }
        }
        failed
    }

    /// The squares that the candidates `quads` may be the visible part of
    /// ([`occluded::extended_quads`]; cells of at least [`occluded::MIN_CELL_PX`]), larger
    /// first, at most [`occluded::MAX_HYPOTHESES`] (the rest counted in `budget_skipped`).
    fn occlusion_hypotheses(
        &mut self,
        image: &GrayImage,
        quads: &[(Quad, Polarity)],
    ) -> Vec<(Quad, Polarity)> {
        let mut out: Vec<(Quad, Polarity)> = quads
            .iter()
            // Under bright-field light an occluder is dark: over a dark marker it joins the
            // marker's own mask, so only a bright candidate is what an occluder left of one.
            .filter(|(_, p)| *p == Polarity::Bright)
            .flat_map(|&(q, p)| {
                occluded::extended_quads(image, &q)
                    .into_iter()
                    .map(move |e| (e, p))
            })
            .filter(|(q, _)| q.cell_px() >= occluded::MIN_CELL_PX)
            .collect();
        out.sort_by(|a, b| b.0.mean_side().total_cmp(&a.0.mean_side()));
        if out.len() > occluded::MAX_HYPOTHESES {
            self.stats.budget_skipped += out.len() - occluded::MAX_HYPOTHESES;
            out.truncate(occluded::MAX_HYPOTHESES);
        }
        self.stats.occlusion_hypotheses += out.len();
        self.stats.quads += out.len();
        out
    }

    /// The candidates of the other printing inside those of the failed candidates `order`
    /// that look like a host ([`nested::looks_like_host`], checked on the
    /// [`nested::MAX_HOST_CHECKS`] largest), larger first, within
    /// [`nested::MAX_NESTED_SEARCHES`] and the frame's area: each host's box
    /// ([`nested::search_region`]) cut out of the frame as thresholded (smoothed if it was)
    /// and traced on its own. In frame coordinates.
    fn nested_candidates(
        &mut self,
        image: &GrayImage,
        mut order: Vec<&(Quad, Polarity)>,
    ) -> Vec<(Quad, Polarity)> {
        let (w, h) = image.dimensions();
        order.sort_by(|a, b| b.0.mean_side().total_cmp(&a.0.mean_side()));
        // The host check itself is bounded too: a frame of marker-like squares has thousands.
        order.truncate(nested::MAX_HOST_CHECKS);
        let config = &self.config;
        order.retain(|(q, p)| nested::looks_like_host(image, q, *p, config));
        let smoothed = std::mem::take(&mut self.smoothed);
        let mut crop = std::mem::take(&mut self.nested);
        let src = if self.stats.smoothed {
            &smoothed
        } else {
            image
        };
        let mut area_left = u64::from(w) * u64::from(h);
        let mut searched: Vec<Region> = Vec::new();
        let mut found = Vec::new();
        for (quad, polarity) in order {
            let Some(r) = nested::search_region(quad, w, h) else {
                continue;
            };
            // The same host traced twice (a quad and a touching candidate of one outline).
            if searched.iter().any(|s| s.contains_centre_of(&r)) {
                continue;
            }
            if searched.len() >= nested::MAX_NESTED_SEARCHES || r.area() > area_left {
                self.stats.budget_skipped += 1;
                continue;
            }
            area_left -= r.area();
            searched.push(r);
            copy_region(src, r, &mut crop);
            let inner = polarity.inverted();
            let wanted = [inner == Polarity::Bright, inner == Polarity::Dark];
            if let Some((_, quads)) = self.trace_candidates(&crop, wanted, true) {
                let (dx, dy) = (f64::from(r.x), f64::from(r.y));
                found.extend(
                    quads
                        .into_iter()
                        .filter(|(q, _)| q.cell_px() >= nested::NESTED_MIN_CELL_PX)
                        .map(|(q, p)| (q.translated(dx, dy), p)),
                );
            }
        }
        self.stats.nested_searches += searched.len();
        self.smoothed = smoothed;
        self.nested = crop;
        found
    }

    /// Smooths `image` into `self.smoothed` as configured; false when the frame is used as it
    /// is (no smoothing, or automatic smoothing on a quiet frame).
    fn smooth(&mut self, image: &GrayImage) -> bool {
        let (w, h) = image.dimensions();
        resize(&mut self.smoothed, w, h);
        match &mut self.smoother {
            Smoother::None => false,
            Smoother::Auto(f, min_noise) => {
                noise_sigma(image).is_some_and(|sigma| sigma >= *min_noise)
                    && f.apply_into(image, &mut self.smoothed).is_ok()
            }
            Smoother::Box(f) => f.apply_into(image, &mut self.smoothed).is_ok(),
            Smoother::Gaussian(f) => f.apply_into(image, &mut self.smoothed).is_ok(),
        }
    }

    /// The per-frame budget of expensive work: the plausible candidates to refine and decode,
    /// larger first (deterministic: ties keep the tracing order), within
    /// `max_refined_per_frame` and, for small ones (pattern fits), `max_pattern_fits_per_frame`;
    /// the others are counted in `budget_skipped`. `spent` holds the refinements and pattern
    /// fits the frame has already had and is updated. Returns (candidate index, small), in
    /// index order.
    fn schedule(
        &mut self,
        quads: &[(Quad, Polarity)],
        plausible: &[bool],
        spent: &mut (usize, usize),
    ) -> Vec<(usize, bool)> {
        let config = &self.config;
        let mut order: Vec<usize> = (0..quads.len()).filter(|&i| plausible[i]).collect();
        order.sort_by(|&a, &b| quads[b].0.mean_side().total_cmp(&quads[a].0.mean_side()));
        let (mut refined_left, mut fits_left) = (
            config.max_refined_per_frame.saturating_sub(spent.0),
            config.max_pattern_fits_per_frame.saturating_sub(spent.1),
        );
        let mut work: Vec<(usize, bool)> = Vec::with_capacity(order.len());
        for i in order {
            let small = quads[i].0.cell_px() < SMALL_CELL_PX && config.refine_corners;
            if refined_left == 0 || (small && fits_left == 0) {
                self.stats.budget_skipped += 1;
                continue;
            }
            refined_left -= 1;
            spent.0 += 1;
            if small {
                fits_left -= 1;
                spent.1 += 1;
            }
            work.push((i, small));
        }
        work.sort_unstable();
        work
    }
}

/// Resizes a reusable buffer, reallocating only when the size changes.
fn resize(buf: &mut GrayImage, w: u32, h: u32) {
    if buf.dimensions() != (w, h) {
        *buf = GrayImage::new(w, h);
    }
}

/// Copies `r` of `image` into `dst` (resized as needed).
fn copy_region(image: &GrayImage, r: Region, dst: &mut GrayImage) {
    resize(dst, r.width, r.height);
    let sw = image.width() as usize;
    let src = image.as_raw();
    let rw = r.width as usize;
    for (row, out_row) in dst.chunks_exact_mut(rw).enumerate() {
        let start = (r.y as usize + row) * sw + r.x as usize;
        out_row.copy_from_slice(&src[start..start + rw]);
    }
}

/// Contours of fewer points (about a 30 px square) get a second, coarser polygon fit.
const SMALL_CONTOUR_POINTS: usize = 120;

/// The contours and quad candidates of both polarities, bright first, each mask traced by its
/// own tracer with `trace(side, tracer, scratch)` (both at once on the rayon pool when
/// `config.parallel`): per polarity, the number of contours traced and the candidates.
fn trace_both<F>(
    tracers: &mut [ContourTracer; 2],
    wanted: [bool; 2],
    size: (u32, u32),
    config: &DetectorConfig,
    trace: F,
) -> [(usize, Vec<(Quad, Polarity)>); 2]
where
    F: for<'a> Fn(
            MaskSide,
            &'a mut ContourTracer,
            &mut Vec<u16>,
        ) -> Result<&'a [Contour], ContourError>
        + Sync,
{
    let [bright, dark] = tracers;
    let one = |side: MaskSide, tracer: &mut ContourTracer, want: bool| {
        let polarity = match side {
            MaskSide::Bright => Polarity::Bright,
            MaskSide::Dark => Polarity::Dark,
        };
        let mut scratch = Vec::new();
        match (want, trace(side, tracer, &mut scratch)) {
            (true, Ok(contours)) => (contours.len(), quads_of(contours, size, config, polarity)),
            _ => (0, Vec::new()),
        }
    };
    let (b, d) = join_maybe_parallel(
        config.parallel && wanted == [true, true],
        || one(MaskSide::Bright, bright, wanted[0]),
        || one(MaskSide::Dark, dark, wanted[1]),
    );
    [b, d]
}

/// Simplifies the outer contours of one `size` mask and keeps the quad candidates.
fn quads_of(
    contours: &[Contour],
    size: (u32, u32),
    config: &DetectorConfig,
    polarity: Polarity,
) -> Vec<(Quad, Polarity)> {
    let mut quads = Vec::new();
    // Markers of the other printing in the outline's pockets, when that printing is wanted.
    let pockets = config.polarity == PolarityMode::Auto;
    let min_points = (4.0 * config.min_side_px * 0.7) as usize;
    let max_points = (config.max_perimeter_rate * 2.0 * f64::from(size.0 + size.1) * 1.5) as usize;
    let mut poly = Vec::new();
    for contour in contours {
        let n = contour.points.len();
        if n < min_points || n > max_points {
            continue;
        }
        let eps = config.polygon_epsilon_rate * n as f64;
        if approx_poly_dp_into(&contour.points, eps, true, &mut poly).is_err() {
            continue;
        }
        // Small contours: blur rounds the corners of a tilted marker into an extra vertex or
        // two at the usual epsilon; a second try at twice the epsilon finds the quad (the quad
        // checks below still apply).
        if (5..=6).contains(&poly.len())
            && n < SMALL_CONTOUR_POINTS
            && approx_poly_dp_into(&contour.points, 2.0 * eps, true, &mut poly).is_err()
        {
            continue;
        }
        let quad = quad_candidate(&contour.points, &poly, size, config);
        // A structure touching a marker can also hide in a coarse quad that passes the
        // checks (a pad as wide as the marker fills the quad around both): such an outline is
        // searched too, but only if it is not convex.
        let touching = config.touching_candidates && poly.len() >= 4;
        let concave_only = quad.is_some();
        quads.extend(quad.map(|q| (q, polarity)));
        if touching {
            let found = outline_quads(
                &contour.points,
                size,
                config,
                concave_only,
                pockets,
                &mut poly,
            );
            quads.extend(found.touching.into_iter().map(|q| (q, polarity)));
            let other = polarity.inverted();
            quads.extend(found.pockets.into_iter().map(|q| (q, other)));
        }
    }
    quads
}

/// `a()` and `b()`, at once on the rayon pool when `parallel` (and the `rayon` feature is on).
fn join_maybe_parallel<A: Send, B: Send>(
    parallel: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    #[cfg(feature = "rayon")]
    if parallel {
        return rayon::join(a, b);
    }
    #[cfg(not(feature = "rayon"))]
    let _ = parallel;
    (a(), b())
}

/// `f` over `items`, on all cores when `parallel` (and the `rayon` feature is on); results in
/// the items' order either way.
fn map_maybe_parallel<T: Sync, R: Send>(
    items: &[T],
    parallel: bool,
    f: impl Fn(&T) -> R + Sync + Send,
) -> Vec<R> {
    #[cfg(feature = "rayon")]
    if parallel {
        use rayon::prelude::*;
        return items.par_iter().map(f).collect();
    }
    #[cfg(not(feature = "rayon"))]
    let _ = parallel;
    items.iter().map(f).collect()
}

/// Refines the corners of a candidate that passed the border check, unwarps and decodes it:
/// [`refine_candidate`], [`read_candidate`], [`accept_reading`], then the detection in the
/// marker's frame.
fn refine_and_decode(
    image: &GrayImage,
    quad: &Quad,
    polarity: Polarity,
    config: &DetectorConfig,
) -> Option<Detection> {
    let (mut corners, blur, hidden) = refine_candidate(image, quad, polarity, config)?;
    // Too little of the open side is seen to fix it: the inner edge of the border places it
    // (first from the cells as they read through the outline's corners, then from the decoded
    // pattern), and the other three edges are refit against it. Not placed: not reported.
    // (An occluder hides the inner edge too: its side stays where it was extrapolated.)
    let hidden_side = quad
        .open_side
        .map(usize::from)
        .filter(|_| hidden >= PLACE_BY_INNER_EDGE_HIDDEN && quad.hidden_depths.is_none());
    if let Some(k) = hidden_side {
        corners = place_hidden_side(image, quad, &corners, k, None, polarity)?;
    }
    let mut read = read_candidate(image, quad, corners, blur, polarity, config)?;
    if !accept_reading(image, quad, &read, polarity, config) {
        // The run of sides may have taken a free side for the open one: tried once more
        // with the side the structure is on open.
        let retry = misplaced_open_side(image, quad, &read, polarity)?;
        return refine_and_decode(image, &retry, polarity, config);
    }
    if let Some(k) = hidden_side {
        let bright = read.reading.bright;
        read.corners = place_hidden_side(image, quad, &read.corners, k, Some(&bright), polarity)?;
    }
    // The pattern fit uses the outer edges too, which a touching structure is not.
    let corners = if config.pattern_fit
        && !read.by_codeword
        && quad.cell_px() >= SMALL_CELL_PX
        && quad.open_side.is_none()
    {
        pattern_corners(image, &read, blur, polarity).unwrap_or(read.corners)
    } else {
        read.corners
    };
    // A small marker read whole from what a thin occluder left of it (cells under the occluded
    // path's floor, whose hypotheses would otherwise be kept instead): its side on the
    // occluder's edge is moved out to where the square's is, and reported as hidden.
    let squeezed = (quad.open_side.is_none() && quad.cell_px() < occluded::MIN_CELL_PX)
        .then(|| occluded::squeezed_side(image, &corners))
        .flatten();
    let corners = squeezed.map_or(corners, |k| occluded::squared_up(&corners, k));
    let ordered = read.decoded.order_corners(corners);
    // Marker frame: (x, y) in cell units, origin first, counter-clockwise seen face-on.
    let hm = cell_homography(&ordered).ok()?;
    let center = apply_homography(&hm, &Point2::new(3.0, 3.0)).ok()?;
    // The open side in the spec's order, either way round (the codec's order may run the
    // candidate's corners backwards).
    let open_side = quad.open_side.map(usize::from).or(squeezed).and_then(|k| {
        let (a, b) = (corners[k], corners[(k + 1) % 4]);
        (0..4).find(|&i| {
            let (p, q) = (ordered[i], ordered[(i + 1) % 4]);
            (p == a && q == b) || (p == b && q == a)
        })
    });
    let occluded = quad.hidden_depths.is_some() || squeezed.is_some();
    // Reported where the structure covers some of the side: an open side left whole is a
    // free edge.
    let touching = open_side
        .filter(|_| hidden > 0.0 && !occluded)
        .map(|side| TouchingSide {
            side: side as u8,
            covered: hidden,
            placed_by_inner_edge: hidden_side.is_some(),
        });
    let hidden = open_side.filter(|_| occluded).map(|side| HiddenSide {
        side: side as u8,
        cells: read.decoded.erased_cells,
    });
    Some(Detection {
        id: read.decoded.id,
        corners: ordered,
        center,
        rotation: quarter_turns_on_screen(&ordered),
        confidence: read.reading.confidence,
        polarity,
        homography: hm,
        touching,
        hidden,
    })
}

/// `quad` with its open side moved, when the reading through it shows the structure on one
/// of its closed sides instead: the open side has a free side's ground step outside it and
/// exactly one closed side has under [`CLOSED_SIDE_MIN_GROUND_STEP`] (a trace narrower than
/// the side leaves two pieces of it on the outline, and a run of three sides can take one of
/// those for a whole side). `None` otherwise, and for any other candidate.
fn misplaced_open_side(
    image: &GrayImage,
    quad: &Quad,
    read: &CandidateRead,
    polarity: Polarity,
) -> Option<Quad> {
    let open = usize::from(quad.open_side?) % 4;
    if quad.hidden_depths.is_some() {
        return None;
    }
    let steps = ground_contrast_per_edge(image, &read.h, &read.cells, &read.reading, polarity)?;
    if steps[open] < CLOSED_SIDE_MIN_GROUND_STEP {
        return None;
    }
    let mut low = (0..4).filter(|&k| k != open && steps[k] < CLOSED_SIDE_MIN_GROUND_STEP);
    match (low.next(), low.next()) {
        (Some(k), None) => Some(Quad {
            open_side: Some(k as u8),
            ..*quad
        }),
        _ => None,
    }
}

/// The corners of a decoded candidate refit to every edge of its pattern
/// ([`refine_by_pattern`]; the border cells take the border's colour, whatever a tolerant
/// reading said), or `None` to keep the edge model's.
fn pattern_corners(
    image: &GrayImage,
    read: &CandidateRead,
    blur: Option<f64>,
    polarity: Polarity,
) -> Option<[Point2<f64>; 4]> {
    let mut bright = read.reading.bright;
    for (r, row) in bright.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            if is_border(r, c) {
                *cell = polarity.is_bright(true);
            }
        }
    }
    refine_by_pattern(
        image,
        &read.corners,
        blur?,
        &bright,
        polarity.is_bright(false),
    )
    .map(|f| f.corners)
}

/// The corners with the candidate's hidden side `k` placed by the inner edge of its border
/// ([`place_open_side`]) and the other three edges refit against it
/// ([`refine_quad_with_fixed_side`]); which cells are of the border's colour comes from
/// `bright`, or, before decoding, from the cells as they read through `corners`.
fn place_hidden_side(
    image: &GrayImage,
    quad: &Quad,
    corners: &[Point2<f64>; 4],
    k: usize,
    bright: Option<&ImageCells<bool>>,
    polarity: Polarity,
) -> Option<[Point2<f64>; 4]> {
    let read;
    let bright = match bright {
        Some(b) => b,
        None => {
            let h = cell_homography(corners).ok()?;
            read = classify(&sample_cells(image, &h, samples_for_cell(quad.cell_px()))?).bright;
            &read
        }
    };
    let placed = place_open_side(image, corners, k, bright, polarity)?;
    refine_quad_with_fixed_side(image, &placed, k, &refine_params(quad, polarity))
        .ok()
        .map(|r| r.corners)
}

/// The edge refinement's parameters for a candidate: sized by its cells, its polarity, its
/// open side.
fn refine_params(quad: &Quad, polarity: Polarity) -> QuadRefineParams {
    let mut params = QuadRefineParams::for_cell_size(quad.cell_px());
    params.polarity = Some(polarity);
    // (An occluded candidate's open side is the occluder's edge, traced and fitted.)
    params.open_side = quad
        .open_side
        .filter(|_| quad.hidden_depths.is_none())
        .map(usize::from);
    params
}

/// The candidate's subpixel corners, the edge model's mean blur σ (pixels, when it fitted all
/// four edges) and the share of its open side ([`Quad::open_side`]) that a touching structure
/// covers (0 without one, 1 when the side was kept where the outline put it); `None` when the
/// refinement fails on a candidate that is not small.
fn refine_candidate(
    image: &GrayImage,
    quad: &Quad,
    polarity: Polarity,
    config: &DetectorConfig,
) -> Option<([Point2<f64>; 4], Option<f64>, f64)> {
    if !config.refine_corners {
        return Some((quad.corners, None, 0.0));
    }
    let cell_px = quad.cell_px();
    let params = refine_params(quad, polarity);
    // What an occluder leaves of a marker: the three sides it does not cut are fitted against
    // its edge where the outline put it (the cells there, D cells joined to the occluder, do
    // not make one edge), and the hidden side placed from them.
    if let Some((k, depths)) = quad.occluded_side() {
        let refined = refine_quad_with_fixed_side(image, &quad.corners, k, &params).ok()?;
        let square = occluded::squared_up(&refined.corners, k);
        let square = occluded::fit_hidden_side(image, &square, k, &depths).unwrap_or(square);
        return Some((square, None, 0.0));
    }
    let refined = match (refine_quad(image, &quad.corners, &params), quad.open_side) {
        // The open side is covered all along: fit the other three against where the outline
        // put it; the inner edge of the border places it after decoding.
        (Err(SubpixError::HiddenEdge { edge, .. }), Some(_)) => {
            refine_quad_with_fixed_side(image, &quad.corners, edge, &params)
        }
        (r, _) => r,
    };
    match refined {
        Ok(r) => {
            // The edge model's mean blur, when it fitted all four edges (no allocation: this
            // runs for every refined candidate).
            let blur = r
                .edges
                .iter()
                .try_fold(0.0, |sum, e| e.blur_sigma.map(|s| sum + s / 4.0));
            let hidden = r.edges.iter().map(|e| e.hidden).fold(0.0, f64::max);
            Some((r.corners, blur, hidden))
        }
        // Small cells: the edge model (one level inside the border) can fail on them; the
        // codeword reader refits the corners with the whole pattern, so it starts from the
        // traced corners and a typical blur (not with a touching structure, whose pixels that
        // fit would take for the marker's).
        Err(_) if cell_px < SMALL_CELL_PX && quad.open_side.is_none() => {
            Some((quad.corners, Some(UNREFINED_BLUR_PX), 0.0))
        }
        Err(_) => None,
    }
}

/// A decoded candidate: its corners (refit by the codeword reader on small cells), the cells
/// under them and the reading that decoded.
struct CandidateRead {
    decoded: Decoded,
    reading: CellReading,
    corners: [Point2<f64>; 4],
    h: Matrix3<f64>,
    cells: CellMeans,
    /// Whether the reading's contrast is the fitted, unblurred one of a codeword reading.
    by_codeword: bool,
}

/// Unwarps the candidate and reads its cells: the sampled reading (equalised, then raw), or,
/// on small cells the sampled reading cannot decode (blur also lowers their sampled
/// contrast), the valid pattern that best explains the pixels through the measured blur.
fn read_candidate(
    image: &GrayImage,
    quad: &Quad,
    corners: [Point2<f64>; 4],
    blur: Option<f64>,
    polarity: Polarity,
    config: &DetectorConfig,
) -> Option<CandidateRead> {
    let cell_px = quad.cell_px();
    // Candidate frame: (u, v) = (col, row), c0 → c1 along u, c0 → c3 along v.
    let h = cell_homography(&corners).ok()?;
    let cells = sample_cells(image, &h, samples_for_cell(cell_px))?;
    if quad.hidden_depths.is_some() {
        return read_visible_cells(image, quad, corners, h, cells, polarity, config);
    }
    let reading = classify(&cells);
    let options = DecodeOptions {
        polarity: Some(polarity),
        max_border_errors: config.border_tolerance,
    };
    // Small cells with a measured blur have a stronger reader below: a sampled reading of them
    // stands only if it is confident and the best-fitting valid pattern at the same corners is
    // the same (two misread cells can make another valid ID); otherwise it is left to that
    // reader.
    let small_blur = blur.filter(|_| cell_px < SMALL_CELL_PX);
    // The best valid pattern at these corners, which every small candidate needs (to check
    // its sampled reading or to start the codeword reading).
    let first_match = small_blur
        .and_then(|sigma| CellSystem::build(image, &h, sigma))
        .and_then(|system| match_codeword(&system, polarity));
    let sampled = if reading.contrast >= config.min_cell_contrast {
        let equalized = equalize(&cells, &reading, polarity);
        match decode(&equalized.bright, &options) {
            Ok(d) => Some((d, equalized)),
            Err(_) => decode(&reading.bright, &options).ok().map(|d| (d, reading)),
        }
        .filter(|(_, r)| {
            small_blur.is_none() || {
                r.confidence >= SMALL_SAMPLED_MIN_CONFIDENCE
                    && first_match
                        .as_ref()
                        .is_some_and(|m| same_interior(&m.bright, &r.bright))
            }
        })
    } else {
        None
    };
    if let Some((decoded, reading)) = sampled {
        return Some(CandidateRead {
            decoded,
            reading,
            corners,
            h,
            cells,
            by_codeword: false,
        });
    }
    // The codeword reader fits the marker's ground too, which a touching structure is not.
    if quad.open_side.is_some() {
        return None;
    }
    let sigma = small_blur?;
    let read = read_by_codeword(
        image,
        &corners,
        sigma,
        first_match?,
        polarity,
        &options,
        config,
    )?;
    let h = cell_homography(&read.corners).ok()?;
    Some(CandidateRead {
        decoded: read.decoded,
        reading: read.reading,
        corners: read.corners,
        h,
        cells: sample_cells(image, &h, samples_for_cell(cell_px))?,
        by_codeword: true,
    })
}

/// The reading of a candidate an occluder partly hides ([`occluded::known_cells`]): the
/// visible cells classified among themselves, the hidden ones left to the code
/// ([`decode_with_erasures`]), which must find one marker and only one.
fn read_visible_cells(
    image: &GrayImage,
    quad: &Quad,
    corners: [Point2<f64>; 4],
    h: Matrix3<f64>,
    mut cells: CellMeans,
    polarity: Polarity,
    config: &DetectorConfig,
) -> Option<CandidateRead> {
    let (k, depths) = quad.occluded_side()?;
    // The occluder's edge measured again on the refined square.
    let depths = occluded::occluder_depth(image, &corners, k).unwrap_or(depths);
    let known = occluded::visible_cells(image, &h, k, &depths, &mut cells)?;
    let reading = classify_known(&cells, &known);
    if reading.contrast < config.min_cell_contrast {
        return None;
    }
    let mut seen = [[None; GRID_SIZE]; GRID_SIZE];
    for ((s, b), k) in seen
        .iter_mut()
        .flatten()
        .zip(reading.bright.iter().flatten())
        .zip(known.iter().flatten())
    {
        *s = k.then_some(*b);
    }
    let options = DecodeOptions {
        polarity: Some(polarity),
        max_border_errors: config.border_tolerance,
    };
    let decoded = decode_with_erasures(&seen, &options).ok()?;
    Some(CandidateRead {
        decoded,
        reading,
        corners,
        h,
        cells,
        by_codeword: false,
    })
}

/// Whether a decoded candidate is a marker: confident enough for its size, standing out from
/// its ground, and (cells of [`SMALL_CELL_PX`] and more) a 6 × 6 grid rather than another.
fn accept_reading(
    image: &GrayImage,
    quad: &Quad,
    read: &CandidateRead,
    polarity: Polarity,
    config: &DetectorConfig,
) -> bool {
    let side = quad.mean_side();
    let min_confidence = if side < TINY_MARKER_SIDE_PX {
        config.min_confidence.max(TINY_MARKER_MIN_CONFIDENCE)
    } else if side < SMALL_MARKER_SIDE_PX {
        config.min_confidence.max(SMALL_MARKER_MIN_CONFIDENCE)
    } else {
        config.min_confidence
    };
    if read.reading.confidence < min_confidence {
        return false;
    }
    if config.min_ground_contrast > 0.0 {
        let Some(steps) =
            ground_contrast_per_edge(image, &read.h, &read.cells, &read.reading, polarity)
        else {
            return false;
        };
        // A touching structure has the border's colour: its side has no ground step. (Matched
        // rather than compared: a comparison with the `Option` compiles to a branch-free read
        // of the unset byte of a `None`, which valgrind reports.)
        let mut kept = [true; 4];
        if let Some(open) = quad.open_side {
            kept[usize::from(open) % 4] = false;
        }
        let step = steps
            .iter()
            .zip(kept)
            .filter(|&(_, keep)| keep)
            .map(|(&s, _)| s)
            .fold(f64::INFINITY, f64::min);
        // A codeword reading's contrast is the unblurred one, the sampled step a blurred one.
        let share = if read.by_codeword {
            CODEWORD_GROUND_CONTRAST_SHARE
        } else {
            1.0
        };
        // The three closed sides of a candidate with an open side stand free: a structure
        // over part of one of them (a run of sides that took the wrong one for open) leaves
        // about half the step there.
        let least = if quad.open_side.is_some() && quad.hidden_depths.is_none() {
            config.min_ground_contrast.max(CLOSED_SIDE_MIN_GROUND_STEP)
        } else {
            config.min_ground_contrast
        };
        if step < share * least {
            return false;
        }
    }
    let cell = quad.cell_px();
    if cell >= SMALL_CELL_PX {
        // What an occluder hides is left out.
        six_by_six(image, &read.h, quad.occluded_side())
    } else {
        cell < GRID_CHECK_MIN_CELL_PX || six_by_six_at_the_cores(image, &read.h)
    }
}

/// The central share of each cell (both axes) that [`six_by_six_at_the_cores`] compares.
const GRID_CORE: f64 = 0.5;

/// [`six_by_six`] for cells of [`GRID_CHECK_MIN_CELL_PX`] to [`SMALL_CELL_PX`], where
/// blur makes the whole-cell residuals meaningless: the 6 × 6 grid must explain the cell
/// cores ([`grid_core_errors`]) at least as well as the coarser 5 × 5 one. (A finer grid's
/// cores are smaller than a pixel or two here and can win by their extra levels.)
fn six_by_six_at_the_cores(image: &GrayImage, h: &nalgebra::Matrix3<f64>) -> bool {
    grid_core_errors(image, h, GRID_CORE).is_some_and(|errors| six_fits_best(&errors, &[5]))
}

/// Whether the candidate's pixels are explained better by the marker's 6 × 6 cells than by a
/// 5 × 5, 7 × 7 or 8 × 8 grid over the same square ([`grid_fit_errors`]): a bordered grid of
/// another size can read as a valid 6 × 6 pattern (one random interior in eight is a codeword),
/// but its own grid explains it better. On rendered markers of 30–90 px (blur 0.8, noise 2,
/// bright-field illumination) the best other grid leaves 2.3–68 times the 6 × 6 residual; on
/// 5 × 5, 7 × 7 and 8 × 8 grids 0.04–0.46 times it (`tests/lookalike_grids.rs`).
/// Applied to cells of at least [`SMALL_CELL_PX`]: on smaller ones the blur spreads every
/// cell over its neighbours, a piecewise-constant grid explains nothing well, and the finer
/// 7 × 7 and 8 × 8 grids (more levels) win on real markers. `hidden`: the side and the depths
/// (cells, per column along it) an occluder hides, left out of every grid's fit
/// ([`grid_fit_errors_visible`]).
fn six_by_six(
    image: &GrayImage,
    h: &nalgebra::Matrix3<f64>,
    hidden: Option<(usize, [f32; 6])>,
) -> bool {
    grid_fit_errors_visible(image, h, hidden)
        .is_some_and(|errors| six_fits_best(&errors, &[5, 7, 8]))
}

/// Whether the 6 × 6 grid's error (of `errors`, per [`GRID_SIZES`]) is at most that of every
/// grid size in `others`.
fn six_fits_best(errors: &[f64; GRID_SIZES.len()], others: &[usize]) -> bool {
    let of = |n: usize| GRID_SIZES.iter().position(|&g| g == n).map(|i| errors[i]);
    of(6).is_some_and(|six| others.iter().all(|&n| of(n).is_some_and(|e| six <= e)))
}

/// Whether two readings agree on the 16 interior cells.
fn same_interior(a: &ImageCells<bool>, b: &ImageCells<bool>) -> bool {
    (1..5).all(|r| a[r][1..5] == b[r][1..5])
}

/// What [`read_by_codeword`] read, and the corners it refined for that pattern.
struct CodewordRead {
    decoded: Decoded,
    reading: CellReading,
    corners: [Point2<f64>; 4],
}

/// The last reading of a small candidate. Starting from `first`, the valid pattern that best
/// explains its pixels at `corners` ([`match_codeword`]), the corners and blur are refit for
/// that pattern ([`refine_with_pattern`]: the edge model's corners are a tenth of a cell off
/// on such markers) and the pattern matched again, up to [`CODEWORD_ROUNDS`] times until it no
/// longer changes. Each round starts the fit from the edge model's blur. Trusted only when the
/// final match is ([`CodewordMatch::is_trusted`]) and its contrast reaches
/// `min_cell_contrast`; its confidence is `gap / (gap + CODEWORD_CONFIDENCE_SCALE)`.
#[allow(clippy::too_many_arguments)] // the candidate's state at the end of the reading chain
fn read_by_codeword(
    image: &GrayImage,
    corners: &[Point2<f64>; 4],
    blur_sigma: f64,
    first: CodewordMatch,
    polarity: Polarity,
    options: &DecodeOptions,
    config: &DetectorConfig,
) -> Option<CodewordRead> {
    let mut m = first;
    let mut corners = *corners;
    for _ in 0..CODEWORD_ROUNDS {
        let Some(fit) = refine_with_pattern(
            image,
            &corners,
            blur_sigma,
            &m.bright,
            polarity.is_bright(false),
        ) else {
            break;
        };
        let h = cell_homography(&fit.corners).ok()?;
        let Some(next) =
            CellSystem::build(image, &h, fit.blur_sigma).and_then(|s| match_codeword(&s, polarity))
        else {
            break;
        };
        corners = fit.corners;
        let same = next.bright == m.bright;
        m = next;
        if same {
            break;
        }
    }
    if !(m.is_trusted() && m.contrast.abs() >= config.min_cell_contrast) {
        return None;
    }
    let decoded = decode(&m.bright, options).ok()?;
    let reading = CellReading {
        bright: m.bright,
        threshold: m.ground + 0.5 * m.contrast,
        contrast: m.contrast.abs(),
        confidence: m.gap / (m.gap + CODEWORD_CONFIDENCE_SCALE),
    };
    Some(CodewordRead {
        decoded,
        reading,
        corners,
    })
}

/// Share of a touching candidate's open side covered from which the side is placed by the
/// inner edge of the border ([`place_open_side`]) instead of by what is left of its outer edge.
const PLACE_BY_INNER_EDGE_HIDDEN: f64 = 0.5;
/// The least ground step ([`ground_contrast_per_edge`], about 1 for a free side) on each of
/// the three closed sides of a candidate with an open side.
const CLOSED_SIDE_MIN_GROUND_STEP: f64 = 0.7;

/// Share of `min_ground_contrast` a codeword reading ([`read_by_codeword`]) must reach:
/// [`ground_contrast`] divides the sampled (blurred) step between border and ground by the
/// reading's contrast, which for a codeword reading is the fitted, unblurred one; on
/// 2–3 px cells under σ 1.5 px blur real markers give 0.2–0.3 there, a border with its own
/// colour on both sides ≤ 0.
const CODEWORD_GROUND_CONTRAST_SHARE: f64 = 0.5;

/// Starting blur σ (pixels) of a small candidate whose edge refinement failed.
const UNREFINED_BLUR_PX: f64 = 1.2;

/// Rounds of pattern matching and refitting in [`read_by_codeword`].
const CODEWORD_ROUNDS: usize = 3;

/// Gap at which a codeword reading has confidence 0.5.
const CODEWORD_CONFIDENCE_SCALE: f64 = 100.0;

/// Markers (mean traced side, pixels) under which a reading needs at least
/// [`SMALL_MARKER_MIN_CONFIDENCE`]: with cells under 3.5 px a pair of misread data cells can
/// form another valid ID (the code's Hamming distance is 2), and such reads are marginal.
const SMALL_MARKER_SIDE_PX: f64 = 21.0;
/// Smallest confidence of a marker under [`SMALL_MARKER_SIDE_PX`]: in the crowded frames of
/// `docs/accuracy.md` (seed 7000) the one wrong ID had 0.084 and 1 of 1753 correct small
/// markers was under 0.1; the hold-out frames (seed 17000) confirm it.
const SMALL_MARKER_MIN_CONFIDENCE: f64 = 0.1;

/// Markers (mean traced side, pixels) under which a reading needs at least
/// [`TINY_MARKER_MIN_CONFIDENCE`]: cells under 2 px, where blur leaves the least margin.
const TINY_MARKER_SIDE_PX: f64 = 12.0;
/// Smallest confidence of a marker under [`TINY_MARKER_SIDE_PX`]: in the realistic and small
/// rows of `docs/accuracy.md` (12 px markers tilted 0–60°, and 10–12 px face-on; 200 a row,
/// seeds 11 and 15) the one wrong ID had 0.245 and the 1325 correct markers traced under
/// 13 px at least 0.35.
const TINY_MARKER_MIN_CONFIDENCE: f64 = 0.3;

/// Cells (mean side, pixels) below which a candidate that the sampled cells cannot read
/// confidently goes to [`read_by_codeword`], and whose failed edge refinement is not final.
const SMALL_CELL_PX: f64 = 5.0;
/// Smallest confidence of a sampled reading of cells under [`SMALL_CELL_PX`]: a marginal one
/// is left to [`read_by_codeword`] (which reads such markers better, and without the wrong IDs
/// that two misread cells give).
const SMALL_SAMPLED_MIN_CONFIDENCE: f64 = 0.3;

/// Cells (mean side, pixels) from which the unrefined border must read right: smaller cells
/// are blurred and off by a third of a cell before refinement, so only the contrast is checked.
const PREFILTER_BORDER_MIN_CELL_PX: f64 = 4.0;

/// Share of `min_cell_contrast` that the unrefined cells of a candidate under
/// [`PREFILTER_BORDER_MIN_CELL_PX`] must reach: blur averages cells of 2–4 px with their
/// neighbours, so their 2 × 2 samples separate by a fraction of the marker's contrast. The
/// readings after refinement still need the full `min_cell_contrast`.
const SMALL_PREFILTER_CONTRAST_SHARE: f64 = 0.5;

/// Border cells (of 20) that may read wrong on the unrefined quad before a candidate is
/// dropped without refinement.
const PREFILTER_MAX_BORDER_ERRORS: usize = 6;

/// Cells (on the quad's shortest side) from which the unrefined corners read every cell
/// reliably, so that a candidate must already decode before it is refined.
const PREDECODE_MIN_CELL_PX: f64 = 8.0;

/// A cheap look at a candidate before the costly edge refinement: reads the cells through the
/// unrefined quad (2 × 2 samples per cell) and keeps the candidate only if the cells separate
/// into two classes of at least `min_cell_contrast` and (for cells of at least
/// [`PREFILTER_BORDER_MIN_CELL_PX`]) at most [`PREFILTER_MAX_BORDER_ERRORS`] border cells have
/// the wrong colour. Texture rectangles and
/// other non-markers fail this; real markers pass with corners a pixel or more off.
///
/// Quads whose shortest side has cells of at least [`PREDECODE_MIN_CELL_PX`] must also decode
/// (orientation and parity, the same border tolerance): their unrefined corners are within a
/// pixel or two, a fifth of a cell, so every sample lands inside its cell. This drops the
/// frames around markers (a dark moat around a bright marker reads as a dark border) without
/// the refinement that would cost them twice a marker's (they fit badly and long).
fn plausible_border(
    image: &GrayImage,
    quad: &Quad,
    polarity: Polarity,
    config: &DetectorConfig,
) -> bool {
    let Ok(h) = cell_homography(&occluded::square_of(quad)) else {
        return false;
    };
    let Some(cells) = sample_cells(image, &h, 2) else {
        return false;
    };
    // An occluder's cells say nothing (all cells of other candidates are known).
    let known = known_cells(quad);
    let reading = classify_known(&cells, &known);
    let small = quad.cell_px() < PREFILTER_BORDER_MIN_CELL_PX;
    let min_contrast = if small {
        SMALL_PREFILTER_CONTRAST_SHARE * config.min_cell_contrast
    } else {
        config.min_cell_contrast
    };
    if reading.contrast < min_contrast {
        return false;
    }
    let wrong = (0..GRID_SIZE)
        .flat_map(|r| (0..GRID_SIZE).map(move |c| (r, c)))
        .filter(|&(r, c)| is_border(r, c) && known[r][c])
        .filter(|&(r, c)| reading.bright[r][c] != polarity.is_bright(true))
        .count();
    if wrong > PREFILTER_MAX_BORDER_ERRORS && !small {
        return false;
    }
    // A touching candidate's open side may be half a cell off before refinement.
    if quad.open_side.is_some() || quad.min_side() / SIDE_CELLS < PREDECODE_MIN_CELL_PX {
        return true;
    }
    let options = DecodeOptions {
        polarity: Some(polarity),
        max_border_errors: PREFILTER_MAX_BORDER_ERRORS as u8,
    };
    decode(&reading.bright, &options).is_ok()
}

/// The marker's rotation as the spec defines it: the counter-clockwise on-screen angle of its
/// X axis (origin → corner (6, 0)), rounded to a quarter turn. (The codec's rotation is relative
/// to whichever candidate corner came first, so it is not used here.)
fn quarter_turns_on_screen(ordered: &[Point2<f64>; 4]) -> u8 {
    let x_axis = ordered[1] - ordered[0];
    // Screen y points down: negate it for a counter-clockwise angle.
    let angle = (-x_axis.y).atan2(x_axis.x);
    let k = (angle / std::f64::consts::FRAC_PI_2).round() as i64;
    k.rem_euclid(4) as u8
}

/// Removes duplicates (the same ID found twice at the same place, e.g. from two nested
/// contours) keeping one read as partly hidden, else the most confident, and sorts by ID
/// then x.
fn finish(out: &mut Vec<Detection>) {
    // Of two detections of one marker, the one read as partly hidden is kept: its square goes
    // under the occluder, where the other's stops at the occluder's edge.
    out.sort_by(|a, b| {
        a.id.cmp(&b.id)
            .then(b.hidden.is_some().cmp(&a.hidden.is_some()))
            .then(b.confidence.total_cmp(&a.confidence))
    });
    let mut kept: Vec<Detection> = Vec::with_capacity(out.len());
    for d in out.drain(..) {
        let dup = kept.iter().any(|k| {
            k.id == d.id && (k.center - d.center).norm() < 0.25 * k.side_px().min(d.side_px())
        });
        if !dup {
            kept.push(d);
        }
    }
    kept.sort_by(|a, b| a.id.cmp(&b.id).then(a.center.x.total_cmp(&b.center.x)));
    *out = kept;
}
