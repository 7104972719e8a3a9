//! Edge-based refinement of a quadrilateral (a marker's outer square).
//!
//! For each of the four edges the image is sampled along many short profiles normal to the
//! edge. On each profile the edge is located to a fraction of a pixel as the centroid of the
//! derivative lobe of the expected polarity; the located points of an edge are fitted with a
//! gradient-weighted total-least-squares line (with robust outlier rejection), and
//! neighbouring lines are intersected to give the corners. The procedure can be repeated
//! with profiles centred on the refined edges, which removes the bias of profiles that were
//! off-centre in the first pass. Only the straight middle part of every edge is profiled (a
//! margin at each corner is skipped), so the rounding of the corner tips by blur does not
//! pull the corners inwards, which is what limits corner-based methods on L-shaped corners.
//!
//! By default the profile lines are then only the start of a joint fit of a blurred-quad
//! model to the raw pixels along the whole boundary (see `quadmodel.rs`), whose lines give
//! the corners.

use image::GrayImage;
use nalgebra::{Point2, Vector2};

use crate::error::SubpixError;
use crate::interp::bilinear;
use crate::line::{Line, fit_line_tls};
use crate::quadmodel::{Ring, fit_quad_model};

/// Smallest sine of the angle between neighbouring edge lines that still gives a corner.
const MIN_CORNER_SIN: f64 = 1e-3;
/// Residual (pixels) below which a sample is never rejected as an outlier.
const OUTLIER_FLOOR_PX: f64 = 0.05;
/// Smallest edge length (pixels) of a quad that can be refined.
const MIN_EDGE_PX: f64 = 3.0;
/// The edge model's ring reaches at most this many (estimated) blur sigmas when its levels
/// may vary along the edges (their pieces must be known from their own pixels) …
const RING_REACH_SIGMAS: f64 = 4.0;
/// … or this many with one level pair for the whole ring …
const RING_REACH_SIGMAS_ONE_LEVEL: f64 = 2.5;
/// … plus this many pixels to either side of the boundary (and never beyond
/// `model_inner_range` / `half_range`).
const RING_REACH_PX: f64 = 1.0;
/// Default length of the edge model's level segments (pixels), see
/// [`QuadRefineParams::level_segment_px`].
pub const LEVEL_SEGMENT_PX: f64 = 8.0;
/// Cells (pixels) below which [`QuadRefineParams::for_cell_size`] fits one level pair only:
/// on markers under 30 px the ring is a few pixels wide and per-piece levels cost more
/// precision than they win (the small-marker reader refits those corners anyway).
pub const MIN_CELL_FOR_LEVEL_SEGMENTS_PX: f64 = 5.0;

/// Which side of the quad's edges is bright: [`Polarity::Bright`] when the quad is brighter
/// than its surroundings (a marker's bright border on a dark ground), [`Polarity::Dark`]
/// when it is darker (ink on paper). The marker's own polarity type.
pub use microfid_codec::Polarity;

/// Parameters of [`refine_quad`]. Lengths are in pixels.
///
/// Build them with [`QuadRefineParams::for_cell_size`] and adjust fields as needed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadRefineParams {
    /// Half length of each intensity profile along the edge normal, in pixels. It must cover
    /// the blurred edge (a few blur sigmas plus the error of the input quad) but stay inside
    /// the marker border (one cell wide) so interior cells do not enter the profile.
    pub half_range: f64,
    /// Sampling step along the normal, in pixels.
    pub step: f64,
    /// Distance between neighbouring profiles along the edge, in pixels.
    pub spacing: f64,
    /// Length skipped at each end of every edge, in pixels, so the profiles avoid the
    /// corners.
    pub corner_margin: f64,
    /// Number of sample-fit-intersect passes (1..=10); later passes centre the profiles on
    /// the previous pass's edges.
    pub iterations: u32,
    /// Fraction (0..1) of the derivative peak subtracted before taking the centroid; only
    /// the contiguous lobe above it around the peak contributes.
    pub lobe_fraction: f64,
    /// Samples farther from the fitted line than this many robust sigmas (1.4826 · MAD) are
    /// rejected (never closer than 0.05 px).
    pub outlier_k: f64,
    /// Minimum number of inlier samples per edge.
    pub min_samples: usize,
    /// Minimum peak derivative along a profile, in grey levels per pixel; weaker profiles
    /// are dropped.
    pub min_gradient: f64,
    /// Largest allowed distance between an input and a refined corner, in pixels.
    pub max_corner_shift: f64,
    /// The polarity to look for, or `None` to decide from the image.
    pub polarity: Option<Polarity>,
    /// After the profile passes, fit a blurred-quad model (four lines, one blur, two grey
    /// levels: the product of the four blurred half-planes) jointly to the raw pixels of a
    /// ring along the whole boundary, by Levenberg–Marquardt, and intersect those lines
    /// instead. This is the maximum-likelihood quad under Gaussian noise; it uses every edge
    /// over its full length (corners included, unlike the profiles) and roughly halves the
    /// corner error on noisy images. It also reports the blur ([`EdgeFit::blur_sigma`]).
    pub edge_model: bool,
    /// With [`QuadRefineParams::edge_model`]: how far inside the quad (pixels) the model ring
    /// reaches; the ring reaches `half_range` outwards. Keep it well inside the border
    /// (about half a cell) so the blur of interior cells' edges stays out of the fit.
    pub model_inner_range: f64,
    /// With [`QuadRefineParams::edge_model`]: the ring reaches at most this fraction (0–0.5]
    /// of the quad's width across each edge inside it (the distance from the edge's line to
    /// the nearer of the two far corners), and never less than 1 px. A tilted marker's
    /// border is narrower across the foreshortened edges than a cell of the mean side
    /// (half as wide at 60°), so [`QuadRefineParams::model_inner_range`] alone lets interior
    /// cells into those edges' pixels; `0.5 / 6` keeps the ring within half the border cell
    /// of a 6-cell marker on every edge.
    pub model_inner_fraction: f64,
    /// With [`QuadRefineParams::edge_model`]: length (pixels) of the pieces of each edge that
    /// may have inner and outer grey levels of their own. Real illumination (gradients,
    /// vignetting) and textured silicon and gold make the levels drift along every edge; one
    /// level pair for the whole ring turns such a drift into a tilted, shifted line. The model
    /// is fitted with one level pair first and with a pair per piece from there, and the
    /// second is kept only when its residual drops by more than its extra parameters explain
    /// (so flat images keep the more precise single pair). `f64::INFINITY`: one level pair
    /// for the whole ring, always.
    pub level_segment_px: f64,
    /// An edge (`k`: from `quad[k]` to `quad[k + 1]`) that something of the quad's own
    /// colour may cover from outside: a gold trace or pad touching a gold marker. Where the
    /// outside of that edge looks like its inside, the edge is left out of the fit (profiles
    /// and model ring, with a margin of 3 px for the blur of the structure's own edges), and
    /// the fraction left out is reported in [`EdgeFit::hidden`]; when less than a fifth of the
    /// edge is left, the refinement fails with [`SubpixError::HiddenEdge`]. `None`: every edge
    /// is an edge along its whole length.
    pub open_side: Option<usize>,
}

impl QuadRefineParams {
    /// Parameters for a marker whose cells (and so whose border width) measure `cell_px`
    /// pixels on the image, with the edge model (the default and most accurate refiner):
    /// profile half range `0.75 · cell_px` (at least 1.5 px), step `half_range / 8` within
    /// 0.25–0.5 px, one profile every `0.3 · cell_px` within 1–4 px, corner margin equal to
    /// the half range (at least 2 px); one profile pass to start the model, two for cells
    /// under 5 px; level pieces of [`LEVEL_SEGMENT_PX`] from cells of
    /// [`MIN_CELL_FOR_LEVEL_SEGMENTS_PX`] up, one level pair below.
    ///
    /// The profiles only start the model: on 60 px markers finer or repeated profiles change
    /// its corners by < 0.001 px RMS and cost a third of the time; on small markers (14–20 px)
    /// the model's ring is narrow and a good start matters (coarse single-pass profiles lost
    /// 5–16 % of the detections there).
    pub fn for_cell_size(cell_px: f64) -> Self {
        let half_range = (0.75 * cell_px).max(1.5);
        Self {
            half_range,
            step: (half_range / 8.0).clamp(0.25, 0.5),
            spacing: (0.3 * cell_px).clamp(1.0, 4.0),
            corner_margin: half_range.max(2.0),
            iterations: if cell_px < 5.0 { 2 } else { 1 },
            lobe_fraction: 0.2,
            outlier_k: 3.0,
            min_samples: 5,
            min_gradient: 2.0,
            max_corner_shift: 2.0 * half_range,
            polarity: None,
            edge_model: true,
            model_inner_range: (0.5 * cell_px).max(1.0),
            model_inner_fraction: 0.5 / microfid_codec::SIDE_CELLS,
            level_segment_px: if cell_px < MIN_CELL_FOR_LEVEL_SEGMENTS_PX {
                f64::INFINITY
            } else {
                LEVEL_SEGMENT_PX
            },
            open_side: None,
        }
    }

    /// Parameters for refining by the intensity profiles alone (no edge model; about twice
    /// the corner error under noise, but no iterative fit): as
    /// [`QuadRefineParams::for_cell_size`] with step 0.25 px, one profile per pixel and two
    /// passes (the second centres the profiles on the first pass's edges).
    pub fn profiles_only(cell_px: f64) -> Self {
        Self {
            step: 0.25,
            spacing: 1.0,
            iterations: 2,
            edge_model: false,
            ..Self::for_cell_size(cell_px)
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SubpixError> {
        let bad = |name: &'static str, reason: &str| {
            Err(SubpixError::InvalidParameter {
                name,
                reason: reason.to_string(),
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.half_range) || self.half_range > 1000.0 {
            return bad("half_range", "must be finite, > 0 and <= 1000 px");
        }
        if !pos(self.step) || self.step > self.half_range / 2.0 {
            return bad("step", "must be > 0 and at most half_range / 2");
        }
        if !pos(self.spacing) {
            return bad("spacing", "must be finite and > 0");
        }
        if !(self.corner_margin.is_finite() && self.corner_margin >= 0.0) {
            return bad("corner_margin", "must be finite and >= 0");
        }
        if !(1..=10).contains(&self.iterations) {
            return bad("iterations", "must be in 1..=10");
        }
        if !(0.0..1.0).contains(&self.lobe_fraction) {
            return bad("lobe_fraction", "must be in [0, 1)");
        }
        if !pos(self.outlier_k) {
            return bad("outlier_k", "must be finite and > 0");
        }
        if self.min_samples < 2 {
            return bad("min_samples", "must be at least 2");
        }
        if !(self.min_gradient.is_finite() && self.min_gradient >= 0.0) {
            return bad("min_gradient", "must be finite and >= 0");
        }
        if !pos(self.model_inner_range) || self.model_inner_range > self.half_range {
            return bad("model_inner_range", "must be > 0 and at most half_range");
        }
        if !(self.model_inner_fraction > 0.0 && self.model_inner_fraction <= 0.5) {
            return bad("model_inner_fraction", "must be > 0 and at most 0.5");
        }
        if self.level_segment_px.is_nan() || self.level_segment_px < 2.0 {
            return bad("level_segment_px", "must be at least 2 px (or infinite)");
        }
        if !pos(self.max_corner_shift) {
            return bad("max_corner_shift", "must be finite and > 0");
        }
        if self.open_side.is_some_and(|k| k > 3) {
            return bad("open_side", "must be an edge index, 0 to 3");
        }
        Ok(())
    }
}

/// The fitted line of one edge and how well the image supported it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeFit {
    /// The fitted edge line; its normal points out of the quad.
    pub line: Line,
    /// Fraction (0–1) of the edge's length left out of the fit because something of the
    /// quad's colour covers it from outside ([`QuadRefineParams::open_side`]); 0 elsewhere.
    pub hidden: f64,
    /// RMS perpendicular distance of the inlier samples from the line, in pixels.
    pub rms_residual: f64,
    /// Number of inlier samples used in the fit.
    pub samples: usize,
    /// Number of profiles that gave no edge or were rejected as outliers.
    pub rejected: usize,
    /// Step across the edge (inside minus outside for [`Polarity::Bright`], the
    /// reverse for dark), in grey levels: the fitted step of the edge model with
    /// [`QuadRefineParams::edge_model`], else the mean difference of the profile ends.
    pub contrast: f64,
    /// Mean peak derivative across the edge, in grey levels per pixel (a sharpness measure).
    pub gradient: f64,
    /// With [`QuadRefineParams::edge_model`]: the fitted effective blur sigma of the edge
    /// (optics plus pixel integration), in pixels.
    pub blur_sigma: Option<f64>,
    /// With [`QuadRefineParams::edge_model`]: RMS intensity residual of the model fit, in grey
    /// levels (about the image noise for a clean edge).
    pub model_rms: Option<f64>,
    /// With [`QuadRefineParams::edge_model`]: over how many pieces of the boundary the kept
    /// model's grey levels varied (1: one level pair for the whole ring, the levels did not
    /// vary measurably; see [`QuadRefineParams::level_segment_px`]).
    pub level_segments: Option<usize>,
}

/// The result of [`refine_quad`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefinedQuad {
    /// Refined corners in the input order (pixels, OpenCV convention). Corner `i` is the
    /// intersection of edges `i - 1` and `i`.
    pub corners: [Point2<f64>; 4],
    /// The fits of edges `i` (from corner `i` to corner `i + 1`) of the last pass.
    pub edges: [EdgeFit; 4],
    /// The polarity used.
    pub polarity: Polarity,
}

impl RefinedQuad {
    /// Largest per-edge RMS residual (pixels): a single number for rejecting poor quads.
    pub fn max_rms_residual(&self) -> f64 {
        self.edges
            .iter()
            .map(|e| e.rms_residual)
            .fold(0.0, f64::max)
    }

    /// Smallest per-edge contrast (grey levels).
    pub fn min_contrast(&self) -> f64 {
        self.edges
            .iter()
            .map(|e| e.contrast)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Refines the corners of a convex quadrilateral by fitting lines to its four edges.
///
/// * `quad`: the approximate corners (pixels, OpenCV convention), in either rotational
///   order, e.g. from a polygon approximation of a contour; the edges must be within about
///   `params.half_range` of the true ones.
/// * `params`: see [`QuadRefineParams`]; `half_range` should be below the marker's border
///   width (one cell) so that interior cells stay out of the profiles.
///
/// Works for both polarities and is the recommended refiner for marker corners (see the
/// crate docs for measured accuracy).
///
/// Errors: [`SubpixError::NonFinite`], [`SubpixError::DegenerateQuad`] (not convex,
/// self-intersecting, or edges shorter than 3 px), [`SubpixError::TooCloseToBorder`],
/// [`SubpixError::TooFewEdgeSamples`], [`SubpixError::ParallelEdges`],
/// [`SubpixError::Diverged`], [`SubpixError::InvalidParameter`].
pub fn refine_quad(
    image: &GrayImage,
    quad: &[Point2<f64>; 4],
    params: &QuadRefineParams,
) -> Result<RefinedQuad, SubpixError> {
    let orientation = check_input(quad, params)?;
    let covered = match params.open_side {
        Some(k) => covered_span(image, &edge_geometry(quad, orientation)?, k, params)?,
        None => None,
    };
    refine(image, quad, params, orientation, covered, false)
}

/// Refines a quad one of whose edges cannot be seen: edge `k` (from `quad[k]` to
/// `quad[k + 1]`), covered along its whole length by something of the quad's own colour (a
/// pad wider than a marker, flush against it), keeps the line the input puts it on; the other
/// three edges are fitted as by [`refine_quad`] (its corner regions, which the fixed line
/// bounds, included), and none of edge `k`'s pixels enter the fit. Edge `k`'s
/// [`EdgeFit::hidden`] is 1 and its quality fields are those of the other edges (contrast,
/// gradient) or empty. The two corners on edge `k` are only as good as its input line: the
/// caller places it otherwise (the marker detector from the inner edge of the border) and may
/// call this again with the placed line.
///
/// Errors: as [`refine_quad`], and [`SubpixError::InvalidParameter`] for `k > 3`.
pub fn refine_quad_with_fixed_side(
    image: &GrayImage,
    quad: &[Point2<f64>; 4],
    k: usize,
    params: &QuadRefineParams,
) -> Result<RefinedQuad, SubpixError> {
    if k > 3 {
        return Err(SubpixError::InvalidParameter {
            name: "k",
            reason: "must be an edge index, 0 to 3".into(),
        });
    }
    let orientation = check_input(quad, params)?;
    let covered = Covered {
        edge: k,
        from: f64::NEG_INFINITY,
        to: f64::INFINITY,
        hidden: 1.0,
    };
    refine(image, quad, params, orientation, Some(covered), true)
}

/// Checks the parameters and the input quad (finite, convex); its orientation.
fn check_input(quad: &[Point2<f64>; 4], params: &QuadRefineParams) -> Result<f64, SubpixError> {
    params.validate()?;
    for (index, p) in quad.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(SubpixError::NonFinite {
                index,
                x: p.x,
                y: p.y,
            });
        }
    }
    check_convex(quad)
}

/// The profile passes and the edge model of [`refine_quad`] with `covered` left out; with
/// `fixed`, the covered edge keeps its input line throughout.
fn refine(
    image: &GrayImage,
    quad: &[Point2<f64>; 4],
    params: &QuadRefineParams,
    orientation: f64,
    covered: Option<Covered>,
    fixed: bool,
) -> Result<RefinedQuad, SubpixError> {
    let mut corners = *quad;
    let mut polarity = params.polarity;
    let mut last = None;
    let mut profiles = EdgeProfiles::default();
    for _ in 0..params.iterations {
        let geometry = edge_geometry(&corners, orientation)?;
        for (edge, g) in geometry.iter().enumerate() {
            let skip = covered.filter(|c| c.edge == edge);
            profiles.sample(image, edge, g, params, skip)?;
        }
        let pol = *polarity.get_or_insert_with(|| profiles.polarity());
        let fit = |edge: usize| {
            let profiled = profiles.fit(edge, &geometry[edge], pol, params);
            match covered.filter(|c| c.edge == edge) {
                // A fixed edge keeps its line, whatever a stray profile found; the open side's
                // few visible profiles only start the model, and its line through the current
                // corners does as well.
                Some(_) if fixed || profiled.is_err() => Ok(unprofiled_fit(&geometry[edge])),
                _ => profiled,
            }
        };
        let mut fits = [fit(0)?, fit(1)?, fit(2)?, fit(3)?];
        if let Some(c) = covered {
            share_quality(&mut fits, c);
        }
        let next = intersect_all(&fits, quad, params)?;
        check_convex(&next)?;
        corners = next;
        last = Some((fits, pol));
    }
    let (mut edges, polarity) = last.ok_or(SubpixError::InvalidParameter {
        name: "iterations",
        reason: "must be at least 1".into(),
    })?;
    if params.edge_model {
        corners = refine_with_edge_model(
            image,
            quad,
            &corners,
            &profiles,
            &mut edges,
            polarity,
            orientation,
            params,
            covered,
            fixed,
        )?;
    }
    Ok(RefinedQuad {
        corners,
        edges,
        polarity,
    })
}

/// The joint blurred-quad model fit from the profile fit's lines (`edges`, updated with the
/// model's lines, blur, residuals and contrast); returns the corners of the model's lines.
#[allow(clippy::too_many_arguments)] // the profile stage's state, handed on whole
fn refine_with_edge_model(
    image: &GrayImage,
    quad: &[Point2<f64>; 4],
    corners: &[Point2<f64>; 4],
    profiles: &EdgeProfiles,
    edges: &mut [EdgeFit; 4],
    polarity: Polarity,
    orientation: f64,
    params: &QuadRefineParams,
    covered: Option<Covered>,
    fixed: bool,
) -> Result<[Point2<f64>; 4], SubpixError> {
    let lines = edges.map(|e| e.line);
    // The starting levels: the mean over the edges that have profiles.
    let (inner, outer, n) =
        (0..4)
            .filter(|&e| profiles.count(e) > 0)
            .fold((0.0, 0.0, 0.0), |(a, b, n), edge| {
                let (i, o) = profiles.levels(edge);
                (a + i, b + o, n + 1.0)
            });
    let (inner, outer) = (inner / f64::max(n, 1.0), outer / f64::max(n, 1.0));
    let (contrast, gradient) = edges.iter().fold((0.0, 0.0), |(c, g), e| {
        (c + 0.25 * e.contrast, g + 0.25 * e.gradient)
    });
    let sigma0 = (contrast / (gradient * (2.0 * std::f64::consts::PI).sqrt()))
        .clamp(0.3, 0.5 * params.half_range);
    // Pixels farther than a few blur sigmas from the edge only inform the levels: limit the
    // ring to them. The levels of a piece of edge must be known from its own pixels when
    // they vary along the edge, which a wider ring helps: at 65 px, blur 1.2, noise 3,
    // ±(4 σ + 1 px) gave a corner RMS of 0.0165 / 0.0233 px (flat / bright-field) where
    // ±(2.5 σ + 1 px) gave 0.0176 / 0.0242 (40 markers each, scratch run of the
    // `accuracy` example's conditions).
    let sigmas = if params.level_segment_px.is_finite() {
        RING_REACH_SIGMAS
    } else {
        RING_REACH_SIGMAS_ONE_LEVEL
    };
    let reach = sigmas * sigma0 + RING_REACH_PX;
    let inner_cap = params.model_inner_range.min(reach);
    let ring = Ring {
        inner: std::array::from_fn(|i| {
            let width = [2, 3]
                .map(|k| lines[i].signed_distance(&corners[(i + k) % 4]).abs())
                .into_iter()
                .fold(f64::INFINITY, f64::min);
            (params.model_inner_fraction * width)
                .max(1.0)
                .min(inner_cap)
        }),
        outer: params.half_range.min(reach),
        segment_px: params.level_segment_px,
        blocked: covered.map(|c| (c.edge, c.from, c.to)),
        fixed_line: covered.filter(|_| fixed).map(|c| c.edge),
    };
    let m = fit_quad_model(image, &lines, corners, ring, sigma0, inner, outer).ok_or(
        SubpixError::TooFewEdgeSamples {
            edge: 0,
            found: 0,
            needed: 48,
        },
    )?;
    let geometry = edge_geometry(corners, orientation)?;
    for (edge, fit) in edges.iter_mut().enumerate() {
        let line = m.lines[edge];
        fit.line = if line.normal.dot(&geometry[edge].normal) < 0.0 {
            line.flipped()
        } else {
            line
        };
        fit.blur_sigma = Some(m.sigma);
        fit.model_rms = Some(m.edge_rms[edge]);
        fit.level_segments = Some(m.segments);
        fit.contrast = match polarity {
            Polarity::Bright => -m.step,
            Polarity::Dark => m.step,
        };
    }
    let corners = intersect_all(edges, quad, params)?;
    check_convex(&corners)?;
    Ok(corners)
}

/// A total-least-squares line through weighted `points`, refit up to five times without the
/// points farther than `outlier_k` robust sigmas (at least [`OUTLIER_FLOOR_PX`]); the line and
/// the inlier mask, or the number of inliers when fewer than `min_samples` remain.
fn robust_line(
    points: &[Point2<f64>],
    weights: &[f64],
    params: &QuadRefineParams,
) -> Result<(Line, Vec<bool>), usize> {
    let mut mask = vec![true; points.len()];
    let mut line = fit_line_tls(points, weights, &mask).ok_or(points.len())?;
    let mut abs_res = Vec::with_capacity(points.len());
    for _ in 0..5 {
        abs_res.clear();
        abs_res.extend(
            points
                .iter()
                .zip(&mask)
                .filter(|(_, m)| **m)
                .map(|(p, _)| line.signed_distance(p).abs()),
        );
        let sigma = 1.4826 * median(&mut abs_res);
        let thr = (params.outlier_k * sigma).max(OUTLIER_FLOOR_PX);
        let new_mask: Vec<bool> = points
            .iter()
            .map(|p| line.signed_distance(p).abs() <= thr)
            .collect();
        let inliers = new_mask.iter().filter(|m| **m).count();
        if inliers < params.min_samples {
            return Err(inliers);
        }
        if new_mask == mask {
            break;
        }
        mask = new_mask;
        line = fit_line_tls(points, weights, &mask).ok_or(inliers)?;
    }
    Ok((line, mask))
}

/// Corner `i` = intersection of edges `i - 1` and `i`, with the shift limit checked against
/// the input `quad`.
fn intersect_all(
    fits: &[EdgeFit; 4],
    quad: &[Point2<f64>; 4],
    params: &QuadRefineParams,
) -> Result<[Point2<f64>; 4], SubpixError> {
    let mut next = *quad;
    for (i, c) in next.iter_mut().enumerate() {
        let prev = (i + 3) % 4;
        *c = fits[prev]
            .line
            .intersect(&fits[i].line, MIN_CORNER_SIN)
            .ok_or(SubpixError::ParallelEdges {
                first: prev,
                second: i,
            })?;
    }
    for (corner, (n, q)) in next.iter().zip(quad).enumerate() {
        let shift = (n - q).norm();
        if shift.is_nan() || shift > params.max_corner_shift {
            return Err(SubpixError::Diverged {
                corner,
                shift,
                limit: params.max_corner_shift,
            });
        }
    }
    Ok(next)
}

/// Returns `+1.0` for a counter-clockwise quad in image coordinates (x right, y down: positive
/// cross products), `-1.0` for clockwise; errors unless the quad is strictly convex and not
/// tiny.
fn check_convex(q: &[Point2<f64>; 4]) -> Result<f64, SubpixError> {
    let mut sign = 0.0;
    for i in 0..4 {
        let a = q[i];
        let b = q[(i + 1) % 4];
        let c = q[(i + 2) % 4];
        if (b - a).norm() < MIN_EDGE_PX {
            return Err(SubpixError::DegenerateQuad {
                reason: "an edge is shorter than 3 px",
            });
        }
        let cross = (b - a).perp(&(c - b));
        let s = cross.signum();
        if cross.abs() < 1e-9 * (b - a).norm_squared().max(1.0) {
            return Err(SubpixError::DegenerateQuad {
                reason: "three corners are collinear",
            });
        }
        if sign == 0.0 {
            sign = s;
        } else if s != sign {
            return Err(SubpixError::DegenerateQuad {
                reason: "not convex or self-intersecting",
            });
        }
    }
    Ok(sign)
}

/// One edge's frame: start point, unit direction, outward unit normal, length.
#[derive(Debug, Clone, Copy)]
struct EdgeGeometry {
    start: Point2<f64>,
    dir: Vector2<f64>,
    normal: Vector2<f64>,
    length: f64,
}

/// The part of the open side that something of the quad's colour covers from outside:
/// positions `from..=to` (pixels from the edge's start corner, with a margin), and the
/// fraction of the edge they take.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Covered {
    edge: usize,
    from: f64,
    to: f64,
    hidden: f64,
}

/// Where the outside of edge `k` looks like the quad's inside: at every pixel along it, the
/// step between the image half a profile inside and half a profile outside the edge is
/// compared with the median step of the other three edges, and positions below half of it
/// count as covered. `None` when nothing is covered; [`SubpixError::HiddenEdge`] when less
/// than [`MIN_VISIBLE_SHARE`] of the edge (and of `4 · half_range`) is left.
fn covered_span(
    image: &GrayImage,
    geometry: &[EdgeGeometry; 4],
    k: usize,
    params: &QuadRefineParams,
) -> Result<Option<Covered>, SubpixError> {
    let (w, h) = image.dimensions();
    let inside_image = |p: Point2<f64>| {
        p.x >= 0.0 && p.y >= 0.0 && p.x <= f64::from(w) - 1.0 && p.y <= f64::from(h) - 1.0
    };
    let d = params.half_range;
    let step_at = |g: &EdgeGeometry, along: f64| {
        let base = g.start + g.dir * along;
        let (a, b) = (base - g.normal * d, base + g.normal * d);
        (inside_image(a) && inside_image(b))
            .then(|| bilinear(image, a.x, a.y) - bilinear(image, b.x, b.y))
    };
    // The reference step: the other edges' middle halves.
    let mut reference = Vec::new();
    for g in geometry
        .iter()
        .enumerate()
        .filter(|&(e, _)| e != k)
        .map(|(_, g)| g)
    {
        let n = (0.5 * g.length).ceil().max(1.0) as usize;
        reference
            .extend((0..n).filter_map(|i| {
                step_at(g, 0.25 * g.length + 0.5 * g.length * i as f64 / n as f64)
            }));
    }
    if reference.is_empty() {
        return Ok(None);
    }
    let r = median(&mut reference);
    let g = &geometry[k];
    // The ends of an edge are blurred by the neighbouring edges: only the stretch between
    // them is looked at, and a covered position there is taken with [`COVER_MARGIN_PX`] each way.
    let end = d + 1.0;
    let (mut from, mut to) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut along = end;
    while along <= g.length - end {
        if step_at(g, along).is_none_or(|s| s * r.signum() < 0.5 * r.abs()) {
            from = from.min(along);
            to = to.max(along);
        }
        along += 1.0;
    }
    if from > to {
        return Ok(None);
    }
    // Covered where the scan starts or ends: covered up to the corner.
    let from = if from <= end + 1.0 {
        f64::NEG_INFINITY
    } else {
        from - COVER_MARGIN_PX
    };
    let to = if to >= g.length - end - 1.0 {
        f64::INFINITY
    } else {
        to + COVER_MARGIN_PX
    };
    let hidden_px = to.min(g.length) - from.max(0.0);
    let visible_px = g.length - hidden_px;
    if visible_px < MIN_VISIBLE_SHARE * g.length.max(4.0 * d) {
        return Err(SubpixError::HiddenEdge {
            edge: k,
            visible_px,
        });
    }
    Ok(Some(Covered {
        edge: k,
        from,
        to,
        hidden: hidden_px / g.length,
    }))
}

/// Margin (pixels) left out on each side of a covered stretch: the blur of the covering
/// structure's own edges.
const COVER_MARGIN_PX: f64 = 3.0;

/// Smallest share of the open side that must be left uncovered for it to be fitted.
const MIN_VISIBLE_SHARE: f64 = 0.2;

/// The fit of an edge without profiles: its line where the geometry puts it, no quality.
fn unprofiled_fit(g: &EdgeGeometry) -> EdgeFit {
    EdgeFit {
        line: line_through(g),
        hidden: 0.0,
        rms_residual: 0.0,
        samples: 0,
        rejected: 0,
        contrast: 0.0,
        gradient: 0.0,
        blur_sigma: None,
        model_rms: None,
        level_segments: None,
    }
}

/// The covered edge's share hidden, and (when it had no profiles) the other edges' mean
/// contrast and gradient, which start the model's blur.
fn share_quality(fits: &mut [EdgeFit; 4], c: Covered) {
    let others = fits.iter().enumerate().filter(|(i, _)| *i != c.edge);
    let (sc, sg) = others.fold((0.0, 0.0), |(a, b), (_, f)| {
        (a + f.contrast, b + f.gradient)
    });
    let fit = &mut fits[c.edge];
    if fit.samples == 0 {
        (fit.contrast, fit.gradient) = (sc / 3.0, sg / 3.0);
    }
    fit.hidden = c.hidden;
}

/// The line along an edge's geometry, its normal pointing out of the quad.
fn line_through(g: &EdgeGeometry) -> Line {
    Line {
        normal: g.normal,
        offset: g.normal.dot(&g.start.coords),
    }
}

fn edge_geometry(q: &[Point2<f64>; 4], orientation: f64) -> Result<[EdgeGeometry; 4], SubpixError> {
    let mut out = [EdgeGeometry {
        start: q[0],
        dir: Vector2::zeros(),
        normal: Vector2::zeros(),
        length: 0.0,
    }; 4];
    for (i, g) in out.iter_mut().enumerate() {
        let a = q[i];
        let d = q[(i + 1) % 4] - a;
        let length = d.norm();
        if length.is_nan() || length < MIN_EDGE_PX {
            return Err(SubpixError::DegenerateQuad {
                reason: "an edge is shorter than 3 px",
            });
        }
        let dir = d / length;
        // With positive cross products (x right, y down) the interior is to the right of the
        // direction, i.e. along (-dir.y, dir.x); outward is the opposite.
        let normal = Vector2::new(dir.y, -dir.x) * orientation;
        *g = EdgeGeometry {
            start: a,
            dir,
            normal,
            length,
        };
    }
    Ok(out)
}

/// Intensity profiles of the four edges of the current pass, reused between passes.
#[derive(Debug, Default)]
struct EdgeProfiles {
    /// Per edge: the profile base points (on the current edge) and the values, `len` per
    /// profile, stored contiguously.
    bases: [Vec<Point2<f64>>; 4],
    values: [Vec<f64>; 4],
    len: usize,
    step: f64,
    half_range: f64,
}

impl EdgeProfiles {
    fn sample(
        &mut self,
        image: &GrayImage,
        edge: usize,
        g: &EdgeGeometry,
        params: &QuadRefineParams,
        skip: Option<Covered>,
    ) -> Result<(), SubpixError> {
        let k = (2.0 * params.half_range / params.step).round().max(2.0) as usize;
        self.len = k + 1;
        self.step = 2.0 * params.half_range / k as f64;
        self.half_range = params.half_range;
        let usable = g.length - 2.0 * params.corner_margin;
        let bases = &mut self.bases[edge];
        let values = &mut self.values[edge];
        bases.clear();
        values.clear();
        if usable < 0.0 {
            return Ok(());
        }
        let count = (usable / params.spacing).floor() as usize + 1;
        let first = 0.5 * (g.length - (count - 1) as f64 * params.spacing);
        // The sampled region is a rectangle: its four corners inside the image mean every
        // sample is.
        let (w, h) = image.dimensions();
        let (xmax, ymax) = (f64::from(w) - 1.0, f64::from(h) - 1.0);
        let last = first + (count - 1) as f64 * params.spacing;
        for s in [first, last] {
            for t in [-params.half_range, params.half_range] {
                let p = g.start + g.dir * s + g.normal * t;
                if !(p.x >= 0.0 && p.y >= 0.0 && p.x <= xmax && p.y <= ymax) {
                    return Err(SubpixError::TooCloseToBorder { edge });
                }
            }
        }
        for i in 0..count {
            let along = first + i as f64 * params.spacing;
            if skip.is_some_and(|c| (c.from..=c.to).contains(&along)) {
                continue;
            }
            let base = g.start + g.dir * along;
            bases.push(base);
            for j in 0..self.len {
                let p = base + g.normal * (j as f64 * self.step - params.half_range);
                values.push(bilinear(image, p.x, p.y));
            }
        }
        Ok(())
    }

    /// Number of profiles of an edge.
    fn count(&self, edge: usize) -> usize {
        self.bases[edge].len()
    }

    /// Mean inner and outer profile-end values of an edge (grey levels).
    fn levels(&self, edge: usize) -> (f64, f64) {
        let (mut a, mut b, mut n) = (0.0, 0.0, 0usize);
        for prof in self.values[edge].chunks_exact(self.len) {
            a += prof[0];
            b += prof[self.len - 1];
            n += 1;
        }
        let n = n.max(1) as f64;
        (a / n, b / n)
    }

    /// Polarity from the sign of the total outward intensity change over all profiles.
    fn polarity(&self) -> Polarity {
        let mut total = 0.0;
        for values in &self.values {
            for prof in values.chunks_exact(self.len) {
                total += prof[self.len - 1] - prof[0];
            }
        }
        // Index 0 is innermost: brighter outside means a dark quad.
        if total > 0.0 {
            Polarity::Dark
        } else {
            Polarity::Bright
        }
    }

    fn fit(
        &self,
        edge: usize,
        g: &EdgeGeometry,
        polarity: Polarity,
        params: &QuadRefineParams,
    ) -> Result<EdgeFit, SubpixError> {
        // Outward derivative sign of the expected edge: bright inside means falling outwards.
        let sign = match polarity {
            Polarity::Bright => -1.0,
            Polarity::Dark => 1.0,
        };
        let profiles = self.values[edge].chunks_exact(self.len);
        let mut points = Vec::with_capacity(self.bases[edge].len());
        let mut weights = Vec::with_capacity(points.capacity());
        let mut contrasts = Vec::with_capacity(points.capacity());
        let mut deriv = vec![0.0; self.len];
        for (base, prof) in self.bases[edge].iter().zip(profiles) {
            if let Some((t, peak)) = locate_step(
                prof,
                sign,
                self.step,
                params.lobe_fraction,
                params.min_gradient,
                &mut deriv,
            ) {
                let t = t - self.half_range;
                points.push(base + g.normal * t);
                weights.push(peak);
                contrasts.push(sign * (prof[self.len - 1] - prof[0]));
            }
        }
        let total = self.bases[edge].len();
        let too_few = |found| SubpixError::TooFewEdgeSamples {
            edge,
            found,
            needed: params.min_samples,
        };
        if points.len() < params.min_samples {
            return Err(too_few(points.len()));
        }
        let (mut line, mask) = robust_line(&points, &weights, params).map_err(too_few)?;
        if line.normal.dot(&g.normal) < 0.0 {
            line = line.flipped();
        }
        let mut n = 0usize;
        let (mut ss, mut sc, mut sg) = (0.0, 0.0, 0.0);
        for (((p, &m), &c), &w) in points.iter().zip(&mask).zip(&contrasts).zip(&weights) {
            if m {
                let d = line.signed_distance(p);
                ss += d * d;
                sc += c;
                sg += w;
                n += 1;
            }
        }
        let nf = n as f64;
        Ok(EdgeFit {
            line,
            hidden: 0.0,
            rms_residual: (ss / nf).sqrt(),
            samples: n,
            rejected: total - n,
            contrast: sc / nf,
            gradient: sg / nf,
            blur_sigma: None,
            model_rms: None,
            level_segments: None,
        })
    }
}

/// Locates a step edge on one intensity profile: values `prof` sampled every `step` pixels
/// along a line, `sign` +1 for an edge that rises along it, −1 for one that falls.
///
/// The position is the centroid of the derivative lobe of that sign around its peak, above
/// `lobe_fraction` (0–1) of the peak (the part below is subtracted). Returns the position in
/// pixels from the first sample and the peak derivative (grey levels per pixel), or `None` if
/// the profile (of at least 3 samples) has no lobe of that sign at least `min_gradient` high.
/// `deriv` is scratch space of the profile's length.
///
/// ```
/// use microfid_subpix::locate_step;
/// // A ramp from 10 to 90 between samples 4 and 6 (step 0.5 px): the edge at 2.5 px.
/// let prof = [10.0, 10.0, 10.0, 10.0, 10.0, 50.0, 90.0, 90.0, 90.0, 90.0, 90.0];
/// let mut deriv = [0.0; 11];
/// let (at, peak) = locate_step(&prof, 1.0, 0.5, 0.2, 2.0, &mut deriv).unwrap();
/// assert!((at - 2.5).abs() < 1e-9 && peak > 0.0);
/// ```
pub fn locate_step(
    prof: &[f64],
    sign: f64,
    step: f64,
    lobe_fraction: f64,
    min_gradient: f64,
    deriv: &mut [f64],
) -> Option<(f64, f64)> {
    let n = prof.len();
    if n < 3 || deriv.len() < n {
        return None;
    }
    let inv = sign / (2.0 * step);
    let mut peak_k = 0;
    let mut peak = f64::NEG_INFINITY;
    for k in 1..n - 1 {
        let d = (prof[k + 1] - prof[k - 1]) * inv;
        deriv[k] = d;
        if d > peak {
            peak = d;
            peak_k = k;
        }
    }
    if peak.is_nan() || peak < min_gradient || peak <= 0.0 {
        return None;
    }
    let thr = lobe_fraction * peak;
    let mut lo = peak_k;
    while lo > 1 && deriv[lo - 1] > thr {
        lo -= 1;
    }
    let mut hi = peak_k;
    while hi < n - 2 && deriv[hi + 1] > thr {
        hi += 1;
    }
    let (mut sw, mut st) = (0.0, 0.0);
    for (k, &d) in deriv.iter().enumerate().take(hi + 1).skip(lo) {
        let w = d - thr;
        sw += w;
        st += w * k as f64;
    }
    if sw.is_nan() || sw <= 0.0 {
        return None;
    }
    Some((st / sw * step, peak))
}

/// Median of `v` (reorders it); 0 for an empty slice.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}
