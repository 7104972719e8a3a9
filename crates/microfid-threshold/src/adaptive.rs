//! Adaptive threshold with OpenCV's `cv::adaptiveThreshold` semantics.
//!
//! For every pixel, the local mean `m` of a `block_size × block_size` neighbourhood
//! (replicated border, OpenCV's `BORDER_REPLICATE | BORDER_ISOLATED`) is computed and rounded
//! to 8 bits exactly as OpenCV does, then
//!
//! * `THRESH_BINARY`:     `dst = src - m > -ceil(C)  ? max_value : 0`
//! * `THRESH_BINARY_INV`: `dst = src - m <= -floor(C) ? max_value : 0`
//!
//! (OpenCV's integer `idelta` and its 768-entry lookup table; for integer `C` the two types are
//! complements). The mean is
//!
//! * [`AdaptiveMethod::Mean`] (`ADAPTIVE_THRESH_MEAN_C`): the 8-bit box filter, bit-exact with
//!   OpenCV; cost per pixel independent of the block size (running sums). The fast default
//!   for large blocks.
//! * [`AdaptiveMethod::Gaussian`] (`ADAPTIVE_THRESH_GAUSSIAN_C`): OpenCV converts to `f32`,
//!   runs `GaussianBlur(ksize = block_size, sigma = 0)` and rounds back to 8 bits; reproduced
//!   with the same kernel and summation order. Cost grows linearly with the block size.

use image::GrayImage;

use crate::boxfilter::{BoxSums, Divider, effective_window};
use crate::error::{check_not_empty, check_same_size};
use crate::gaussian::GaussianMeanF32;
use crate::{MAX_KERNEL_SIZE, ThresholdError};

/// How the local threshold level is computed (OpenCV's `AdaptiveThresholdTypes`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AdaptiveMethod {
    /// `ADAPTIVE_THRESH_MEAN_C`: mean of the block (box filter).
    Mean,
    /// `ADAPTIVE_THRESH_GAUSSIAN_C`: Gaussian-weighted mean, sigma from the block size.
    Gaussian,
}

/// Which side of the threshold becomes `max_value` (OpenCV's `THRESH_BINARY[_INV]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ThresholdType {
    /// `THRESH_BINARY`: pixels brighter than `mean - C` become `max_value`.
    Binary,
    /// `THRESH_BINARY_INV`: pixels not brighter than `mean - C` become `max_value` (dark
    /// markers on a bright background become white foreground).
    BinaryInv,
}

/// Parameters of an adaptive threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveParams {
    /// Local mean method.
    pub method: AdaptiveMethod,
    /// Binary or inverted binary output.
    pub threshold_type: ThresholdType,
    /// Side of the square neighbourhood in pixels: odd, `3..=MAX_KERNEL_SIZE`.
    pub block_size: u32,
    /// The constant `C` subtracted from the mean (8-bit grey levels; may be negative or
    /// fractional; must be finite).
    pub c: f64,
    /// Value written for pixels that pass (OpenCV's `maxValue`, saturated to 8 bits).
    pub max_value: u8,
}

impl Default for AdaptiveParams {
    /// ArUco-style defaults for dark markers on a bright background: mean, inverted binary,
    /// block 31, C = 7, max 255.
    fn default() -> Self {
        Self {
            method: AdaptiveMethod::Mean,
            threshold_type: ThresholdType::BinaryInv,
            block_size: 31,
            c: 7.0,
            max_value: 255,
        }
    }
}

impl AdaptiveParams {
    /// Mean-C parameters with `THRESH_BINARY` and max value 255.
    pub fn mean(block_size: u32, c: f64) -> Self {
        Self {
            method: AdaptiveMethod::Mean,
            threshold_type: ThresholdType::Binary,
            block_size,
            c,
            max_value: 255,
        }
    }

    /// Gaussian-C parameters with `THRESH_BINARY` and max value 255.
    pub fn gaussian(block_size: u32, c: f64) -> Self {
        Self {
            method: AdaptiveMethod::Gaussian,
            ..Self::mean(block_size, c)
        }
    }

    /// The same parameters with another threshold type.
    pub fn with_type(self, threshold_type: ThresholdType) -> Self {
        Self {
            threshold_type,
            ..self
        }
    }

    /// Checks the parameters.
    ///
    /// # Errors
    /// [`ThresholdError::EvenBlockSize`], [`ThresholdError::BlockSizeTooSmall`],
    /// [`ThresholdError::KernelTooLarge`], [`ThresholdError::NonFiniteC`].
    pub fn validate(&self) -> Result<(), ThresholdError> {
        if self.block_size.is_multiple_of(2) {
            return Err(ThresholdError::EvenBlockSize(self.block_size));
        }
        if self.block_size < 3 {
            return Err(ThresholdError::BlockSizeTooSmall(self.block_size));
        }
        if self.block_size > MAX_KERNEL_SIZE {
            return Err(ThresholdError::KernelTooLarge {
                size: self.block_size,
                max: MAX_KERNEL_SIZE,
            });
        }
        if !self.c.is_finite() {
            return Err(ThresholdError::NonFiniteC(self.c));
        }
        Ok(())
    }

    /// OpenCV's integer offset: `ceil(C)` for binary, `floor(C)` for inverted binary,
    /// clamped to ±1024 (beyond ±510 the result no longer changes).
    pub fn idelta(&self) -> i32 {
        let d = match self.threshold_type {
            ThresholdType::Binary => self.c.ceil(),
            ThresholdType::BinaryInv => self.c.floor(),
        };
        d.clamp(-1024.0, 1024.0) as i32
    }

    /// OpenCV's lookup table: entry `src - mean + 255` (0..=510) is the output value.
    pub fn lookup_table(&self) -> [u8; 511] {
        let idelta = self.idelta();
        let mut tab = [0_u8; 511];
        for (i, t) in tab.iter_mut().enumerate() {
            let diff = i as i32 - 255;
            let pass = match self.threshold_type {
                ThresholdType::Binary => diff > -idelta,
                ThresholdType::BinaryInv => diff <= -idelta,
            };
            *t = if pass { self.max_value } else { 0 };
        }
        tab
    }

    /// The comparison that [`AdaptiveParams::lookup_table`] tabulates, as branch-free
    /// arithmetic the compiler can vectorise.
    pub(crate) fn rule(&self) -> Rule {
        Rule {
            // Binary passes when diff > -idelta; inverted binary is its complement.
            t: -(self.idelta().clamp(-511, 511) as i16),
            invert: self.threshold_type == ThresholdType::BinaryInv,
            max: self.max_value,
        }
    }
}

/// `max` where `(src − mean > t) != invert`, else 0 (equal to OpenCV's lookup table).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rule {
    t: i16,
    invert: bool,
    max: u8,
}

impl Rule {
    /// The output for source value `v` and local mean `m`.
    #[inline(always)]
    pub(crate) fn apply(self, v: u8, m: u8) -> u8 {
        let pass = (i16::from(v) - i16::from(m) > self.t) != self.invert;
        // All ones or zero, masked: a select the compiler keeps in vector registers.
        u8::from(pass).wrapping_neg() & self.max
    }
}

/// The mean engine of a method.
#[derive(Debug, Clone)]
enum Engine {
    Mean(BoxSums),
    Gaussian(GaussianMeanF32),
}

/// A reusable adaptive threshold owning all scratch memory.
///
/// After the first frame of a given size, [`AdaptiveThreshold::apply_into`] does not
/// allocate (buffers are reused; a size change re-sizes them once).
///
/// ```
/// use image::GrayImage;
/// use microfid_threshold::{AdaptiveParams, AdaptiveThreshold};
///
/// let frame = GrayImage::from_fn(64, 48, |x, y| image::Luma([((x * 4 + y) % 256) as u8]));
/// let mut thr = AdaptiveThreshold::new(AdaptiveParams::mean(11, 2.5))?;
/// let mut mask = GrayImage::new(64, 48);
/// thr.apply_into(&frame, &mut mask)?;
/// assert!(mask.pixels().all(|p| p[0] == 0 || p[0] == 255));
/// # Ok::<(), microfid_threshold::ThresholdError>(())
/// ```
#[derive(Debug, Clone)]
pub struct AdaptiveThreshold {
    params: AdaptiveParams,
    parallel: bool,
    engine: Engine,
}

impl AdaptiveThreshold {
    /// Validates `params` and prepares kernels and lookup table.
    ///
    /// # Errors
    /// As [`AdaptiveParams::validate`].
    pub fn new(params: AdaptiveParams) -> Result<Self, ThresholdError> {
        params.validate()?;
        let engine = match params.method {
            AdaptiveMethod::Mean => Engine::Mean(BoxSums::default()),
            AdaptiveMethod::Gaussian => Engine::Gaussian(GaussianMeanF32::new(params.block_size)?),
        };
        Ok(Self {
            params,
            parallel: true,
            engine,
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &AdaptiveParams {
        &self.params
    }

    /// Enables or disables rayon band parallelism (default on; no effect without the
    /// `rayon` feature). Results are identical either way.
    pub fn with_parallel(mut self, parallel: bool) -> Self {
        self.parallel = parallel;
        self
    }

    /// Sets parallelism in place (see [`AdaptiveThreshold::with_parallel`]).
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }

    /// Thresholds `src` into `dst` (same dimensions).
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::SizeMismatch`].
    pub fn apply_into(
        &mut self,
        src: &GrayImage,
        dst: &mut GrayImage,
    ) -> Result<(), ThresholdError> {
        self.run(src, dst, true)
    }

    /// Thresholds `src` into a new image.
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`].
    pub fn apply(&mut self, src: &GrayImage) -> Result<GrayImage, ThresholdError> {
        let mut dst = GrayImage::new(src.width(), src.height());
        self.apply_into(src, &mut dst)?;
        Ok(dst)
    }

    /// Writes the 8-bit local mean the threshold compares against (before `C`) into `dst`:
    /// OpenCV's `boxFilter` output for [`AdaptiveMethod::Mean`], the rounded `f32` Gaussian
    /// for [`AdaptiveMethod::Gaussian`]. Useful for diagnostics.
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::SizeMismatch`].
    pub fn local_mean_into(
        &mut self,
        src: &GrayImage,
        dst: &mut GrayImage,
    ) -> Result<(), ThresholdError> {
        self.run(src, dst, false)
    }

    /// Both polarities of a symmetric threshold in one pass over the image: `bright` gets
    /// `max_value` where `src − mean > offset`, `dark` where `mean − src > offset` (grey
    /// levels; `mean` the 8-bit local mean of [`AdaptiveThreshold::local_mean_into`]). A
    /// detector that looks for bright-on-dark and dark-on-bright markers at once needs both;
    /// computing them together saves a pass over the frame and the mean image.
    ///
    /// Uses the method, block size and `max_value` of the parameters; `c` and
    /// `threshold_type` are replaced by the symmetric `offset`. In OpenCV's terms, with
    /// `o = floor(offset)`: `bright` is `adaptiveThreshold(THRESH_BINARY, C = −o)` and `dark`
    /// is `adaptiveThreshold(THRESH_BINARY_INV, C = o + 1)`. Either output may be `None`.
    ///
    /// ```
    /// use image::GrayImage;
    /// use microfid_threshold::{AdaptiveParams, AdaptiveThreshold};
    ///
    /// let frame = GrayImage::from_fn(64, 48, |x, y| image::Luma([((x * 7 + y * 3) % 256) as u8]));
    /// let mut thr = AdaptiveThreshold::new(AdaptiveParams::mean(15, 0.0))?;
    /// let (mut bright, mut dark) = (GrayImage::new(64, 48), GrayImage::new(64, 48));
    /// thr.polarity_masks_into(&frame, 5.0, Some(&mut bright), Some(&mut dark))?;
    /// // A pixel cannot be both brighter and darker than its mean by more than 5.
    /// assert!(bright.pixels().zip(dark.pixels()).all(|(b, d)| b[0] == 0 || d[0] == 0));
    /// # Ok::<(), microfid_threshold::ThresholdError>(())
    /// ```
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::SizeMismatch`] (for either output),
    /// [`ThresholdError::NonFiniteC`] for a non-finite `offset`.
    pub fn polarity_masks_into(
        &mut self,
        src: &GrayImage,
        offset: f64,
        bright: Option<&mut GrayImage>,
        dark: Option<&mut GrayImage>,
    ) -> Result<(), ThresholdError> {
        if !offset.is_finite() {
            return Err(ThresholdError::NonFiniteC(offset));
        }
        check_not_empty(src.width(), src.height())?;
        for out in [&bright, &dark].into_iter().flatten() {
            check_same_size(src.dimensions(), out.dimensions())?;
        }
        let o = offset.floor().clamp(-512.0, 512.0);
        let rule = |c: f64, threshold_type| {
            AdaptiveParams {
                c,
                threshold_type,
                ..self.params
            }
            .rule()
        };
        match (bright, dark) {
            (Some(b), Some(d)) => self.run_pair(src, o as i16, b, d),
            (Some(b), None) => self.run_rule(src, b, Some(rule(-o, ThresholdType::Binary))),
            (None, Some(d)) => self.run_rule(src, d, Some(rule(o + 1.0, ThresholdType::BinaryInv))),
            (None, None) => {}
        }
        Ok(())
    }

    /// Writes `src − mean > offset` into `bright` and `mean − src > offset` into `dark` in one
    /// pass (sizes checked by the caller; `|offset| ≤ 512`).
    fn run_pair(
        &mut self,
        src: &GrayImage,
        offset: i16,
        bright: &mut GrayImage,
        dark: &mut GrayImage,
    ) {
        let w = src.width() as usize;
        let src_raw: &[u8] = src.as_raw();
        let parallel = self.parallel;
        let max = self.params.max_value;
        // The mean row goes into the dark row first, then both comparisons read it there
        // (two plain comparisons of one difference: the loop vectorises).
        let split = |src_row: &[u8], b_row: &mut [u8], d_row: &mut [u8]| {
            for ((&v, b), d) in src_row.iter().zip(b_row.iter_mut()).zip(d_row.iter_mut()) {
                let diff = i16::from(v) - i16::from(*d);
                *b = u8::from(diff > offset).wrapping_neg() & max;
                *d = u8::from(-diff > offset).wrapping_neg() & max;
            }
        };
        match &mut self.engine {
            Engine::Mean(sums) => {
                let b = self.params.block_size;
                let (kx, ky) = effective_window(src.width(), src.height(), b, b);
                let div = Divider::new(kx * ky);
                let (out_b, out_d): (&mut [u8], &mut [u8]) = (bright, dark);
                sums.run_pair(src, kx, ky, out_b, out_d, parallel, |y, s, b_row, d_row| {
                    div.apply_row(s, d_row, |_, m| m);
                    split(&src_raw[y * w..(y + 1) * w], b_row, d_row);
                });
            }
            Engine::Gaussian(_) => {
                self.run_rule(src, dark, None);
                for ((src_row, b_row), d_row) in src_raw
                    .chunks_exact(w)
                    .zip(bright.chunks_exact_mut(w))
                    .zip(dark.chunks_exact_mut(w))
                {
                    split(src_row, b_row, d_row);
                }
            }
        }
    }

    fn run(
        &mut self,
        src: &GrayImage,
        dst: &mut GrayImage,
        threshold: bool,
    ) -> Result<(), ThresholdError> {
        check_not_empty(src.width(), src.height())?;
        check_same_size(src.dimensions(), dst.dimensions())?;
        let rule = self.params.rule();
        self.run_rule(src, dst, threshold.then_some(rule));
        Ok(())
    }

    /// Writes `rule` applied to the local mean into `dst`, or the mean itself for `None`
    /// (sizes checked by the caller).
    fn run_rule(&mut self, src: &GrayImage, dst: &mut GrayImage, rule: Option<Rule>) {
        let w = src.width() as usize;
        let src_raw: &[u8] = src.as_raw();
        let out: &mut [u8] = dst;
        let parallel = self.parallel;
        match &mut self.engine {
            Engine::Mean(sums) => {
                let b = self.params.block_size;
                let (kx, ky) = effective_window(src.width(), src.height(), b, b);
                let div = Divider::new(kx * ky);
                sums.run(src, kx, ky, out, parallel, |y, s, out_row| {
                    let src_row = &src_raw[y * w..(y + 1) * w];
                    if let Some(rule) = rule {
                        div.apply_row(s, out_row, |x, m| rule.apply(src_row[x], m));
                    } else {
                        div.apply_row(s, out_row, |_, m| m);
                    }
                });
            }
            Engine::Gaussian(g) => {
                g.run(src, out, parallel, |y, row| {
                    if let Some(rule) = rule {
                        let src_row = &src_raw[y * w..(y + 1) * w];
                        for (o, &v) in row.iter_mut().zip(src_row) {
                            *o = rule.apply(v, *o);
                        }
                    }
                });
            }
        }
    }
}

/// Adaptive threshold of an 8-bit image into a new image (see [`AdaptiveThreshold`]).
///
/// # Errors
/// As [`AdaptiveParams::validate`] and [`AdaptiveThreshold::apply`].
pub fn adaptive_threshold(
    src: &GrayImage,
    params: &AdaptiveParams,
) -> Result<GrayImage, ThresholdError> {
    AdaptiveThreshold::new(*params)?.apply(src)
}

/// Adaptive threshold into a caller-provided image of the same size (allocates only scratch;
/// use [`AdaptiveThreshold`] to reuse scratch across frames).
///
/// # Errors
/// As [`AdaptiveParams::validate`] and [`AdaptiveThreshold::apply_into`].
pub fn adaptive_threshold_into(
    src: &GrayImage,
    params: &AdaptiveParams,
    dst: &mut GrayImage,
) -> Result<(), ThresholdError> {
    AdaptiveThreshold::new(*params)?.apply_into(src, dst)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fingerprint(t: &AdaptiveThreshold) -> Vec<(usize, usize)> {
        match &t.engine {
            Engine::Mean(s) => s.scratch_fingerprint(),
            Engine::Gaussian(g) => g.scratch_fingerprint(),
        }
    }

    #[test]
    fn scratch_is_reused_frame_after_frame() {
        for p in [
            AdaptiveParams::mean(31, 5.0),
            AdaptiveParams::gaussian(11, 5.0),
        ] {
            let mut thr = AdaptiveThreshold::new(p).unwrap();
            let mut dst = GrayImage::new(100, 70);
            let frame = |k: u32| {
                GrayImage::from_fn(100, 70, |x, y| image::Luma([((x * k + y) % 256) as u8]))
            };
            thr.apply_into(&frame(3), &mut dst).unwrap();
            let before = fingerprint(&thr);
            for k in 4..8 {
                thr.apply_into(&frame(k), &mut dst).unwrap();
                assert_eq!(fingerprint(&thr), before, "scratch re-allocated for {p:?}");
            }
        }
    }

    /// The one-pass masks equal two OpenCV-semantics thresholds with the documented
    /// parameters, for both methods, with and without band parallelism, on an image taller
    /// than one band (so band edges are crossed).
    #[test]
    fn polarity_masks_equal_two_thresholds() {
        let frame = GrayImage::from_fn(77, 150, |x, y| {
            image::Luma([((x * 13 + y * 7 + (x * y) % 31) % 256) as u8])
        });
        let (w, h) = frame.dimensions();
        for base in [
            AdaptiveParams::mean(15, 0.0),
            AdaptiveParams::gaussian(7, 0.0),
        ] {
            for offset in [-3.0, 0.0, 2.5, 7.0] {
                let o: f64 = f64::floor(offset);
                let expect = |params: AdaptiveParams| {
                    AdaptiveThreshold::new(params)
                        .unwrap()
                        .apply(&frame)
                        .unwrap()
                };
                let want_bright = expect(AdaptiveParams { c: -o, ..base });
                let want_dark = expect(AdaptiveParams {
                    c: o + 1.0,
                    threshold_type: ThresholdType::BinaryInv,
                    ..base
                });
                for parallel in [false, true] {
                    let mut thr = AdaptiveThreshold::new(base)
                        .unwrap()
                        .with_parallel(parallel);
                    let (mut b, mut d) = (GrayImage::new(w, h), GrayImage::new(w, h));
                    thr.polarity_masks_into(&frame, offset, Some(&mut b), Some(&mut d))
                        .unwrap();
                    assert_eq!(b, want_bright, "bright, {base:?} offset {offset}");
                    assert_eq!(d, want_dark, "dark, {base:?} offset {offset}");
                    let mut only = GrayImage::new(w, h);
                    thr.polarity_masks_into(&frame, offset, Some(&mut only), None)
                        .unwrap();
                    assert_eq!(only, want_bright);
                    thr.polarity_masks_into(&frame, offset, None, Some(&mut only))
                        .unwrap();
                    assert_eq!(only, want_dark);
                }
            }
        }
    }

    #[test]
    fn polarity_masks_reject_bad_input() {
        let mut thr = AdaptiveThreshold::new(AdaptiveParams::mean(5, 0.0)).unwrap();
        let frame = GrayImage::new(10, 10);
        let mut small = GrayImage::new(9, 10);
        assert!(matches!(
            thr.polarity_masks_into(&frame, 1.0, None, Some(&mut small)),
            Err(ThresholdError::SizeMismatch { .. })
        ));
        assert!(matches!(
            thr.polarity_masks_into(&frame, f64::NAN, None, None),
            Err(ThresholdError::NonFiniteC(_))
        ));
        assert!(matches!(
            thr.polarity_masks_into(&GrayImage::new(0, 0), 1.0, None, None),
            Err(ThresholdError::EmptyImage { .. })
        ));
    }

    #[test]
    fn rule_equals_lookup_table() {
        for c in [-600.0, -7.0, -2.5, 0.0, 0.4, 3.0, 7.0, 254.5, 600.0] {
            for ty in [ThresholdType::Binary, ThresholdType::BinaryInv] {
                let p = AdaptiveParams::mean(3, c).with_type(ty);
                let (tab, rule) = (p.lookup_table(), p.rule());
                for v in 0..=255_u8 {
                    for m in 0..=255_u8 {
                        let i = usize::from(v) + 255 - usize::from(m);
                        assert_eq!(rule.apply(v, m), tab[i], "C={c} {ty:?} v={v} m={m}");
                    }
                }
            }
        }
    }

    #[test]
    fn lookup_table_semantics() {
        let p = AdaptiveParams::mean(3, 2.5);
        assert_eq!(p.idelta(), 3);
        let tab = p.lookup_table();
        // src - mean = -3 fails (> -3 needed), -2 passes.
        assert_eq!(tab[255 - 3], 0);
        assert_eq!(tab[255 - 2], 255);
        let q = p.with_type(ThresholdType::BinaryInv);
        assert_eq!(q.idelta(), 2);
        let tab = q.lookup_table();
        assert_eq!(tab[255 - 2], 255);
        assert_eq!(tab[255 - 1], 0);
        // Huge C saturates instead of overflowing.
        assert_eq!(AdaptiveParams::mean(3, 1e300).idelta(), 1024);
        assert!(
            AdaptiveParams::mean(3, 1e300)
                .lookup_table()
                .iter()
                .all(|&v| v == 255)
        );
    }
}
