//! Normalised box (mean) filter with OpenCV's 8-bit rounding.
//!
//! Equivalent to `cv::boxFilter(src, dst, CV_8U, Size(kx, ky), Point(-1, -1), true,
//! BORDER_REPLICATE | BORDER_ISOLATED)`, bit-exact:
//!
//! * window sums are exact integers over the replicated border;
//! * for `kx * ky <= 256` OpenCV divides with a fixed-point reciprocal,
//!   `((sum + dd) * ds) >> 23` (`ds ≈ 2²³ / (kx·ky)`, `dd ≈ (kx·ky) / 2`), reproduced here;
//! * for larger windows it multiplies by the `f32` reciprocal and rounds half to even
//!   (its SIMD path; equal to exact rounding for windows up to ~101 × 101);
//! * a 1-row (1-column) image uses a window height (width) of 1, like OpenCV.
//!
//! Cost per pixel does not depend on the window: horizontal running sums, then vertical
//! running sums over bands of at least `2 * ky` rows (each band initialises its column
//! sums once, ≤ 50 % extra on the vertical pass).

use image::GrayImage;

use crate::ThresholdError;
use crate::error::{check_not_empty, check_same_size};
use crate::kernel::check_ksize;
use crate::par::{
    BAND_ROWS, band_count_with, clamp_index, for_each_band, for_each_band_pair, resize_scratch,
};

/// How a window sum becomes the 8-bit mean (OpenCV's `ColumnSum<…, uchar>` rounding).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Divider {
    /// 1 × 1 window: the sum is the value.
    One,
    /// `((s + dd) * ds) >> 23`, OpenCV's rule for windows of at most 256 pixels.
    Fixed { ds: u32, dd: u32 },
    /// `round_half_even(f32(s) * f32(1 / d))`, OpenCV's rule for larger windows.
    Float { scale: f32 },
}

impl Divider {
    /// The divider for a window of `area` pixels.
    pub(crate) fn new(area: u32) -> Self {
        if area <= 1 {
            Divider::One
        } else if area <= 256 {
            const SHIFT: u32 = 23;
            let scalef = f64::from(1_u32 << SHIFT) / f64::from(area);
            let mut ds = scalef.floor() as u32;
            let frac = scalef - f64::from(ds);
            let mut dd = area / 2;
            if frac < 0.5 {
                dd += 1;
            } else {
                ds += 1;
            }
            Divider::Fixed { ds, dd }
        } else {
            Divider::Float {
                scale: (1.0 / f64::from(area)) as f32,
            }
        }
    }

    /// The 8-bit mean of a window sum (one value; the filters use [`Divider::apply_row`]).
    #[cfg(test)]
    pub(crate) fn apply(self, s: u32) -> u8 {
        match self {
            Divider::One => s.min(255) as u8,
            Divider::Fixed { ds, dd } => (((s + dd) * ds) >> 23).min(255) as u8,
            Divider::Float { scale } => round_half_even_u8(s as i32 as f32 * scale),
        }
    }

    /// [`Divider::apply`] over a row: `out[x] = op(x, mean(sums[x]))`. The divider is matched
    /// once per row so every arm is a straight loop the compiler can vectorise.
    #[inline(always)]
    pub(crate) fn apply_row<F: Fn(usize, u8) -> u8>(self, sums: &[u32], out: &mut [u8], op: F) {
        let it = out.iter_mut().zip(sums).enumerate();
        match self {
            Divider::One => it.for_each(|(x, (o, &s))| *o = op(x, s.min(255) as u8)),
            Divider::Fixed { ds, dd } => {
                it.for_each(|(x, (o, &s))| *o = op(x, (((s + dd) * ds) >> 23).min(255) as u8));
            }
            Divider::Float { scale } => {
                it.for_each(|(x, (o, &s))| *o = op(x, round_half_even_u8(s as i32 as f32 * scale)));
            }
        }
    }
}

/// Rounds a non-negative `f32` half to even and saturates to 8 bits.
///
/// `f32::round_ties_even` is a library call on baseline x86-64 (no SSE4.1), which made it the
/// most expensive step of the box filter; adding and subtracting 2²³ rounds to an integer with
/// ties to even in the default rounding mode (exact for `0 <= v < 2²²`), in two instructions
/// that vectorise.
#[inline(always)]
fn round_half_even_u8(v: f32) -> u8 {
    const MAGIC: f32 = 8_388_608.0; // 2^23
    // In [2^23, 2^23 + 255] every f32 is an integer and its low mantissa byte is that integer
    // minus 2^23, so the bits give the rounded value directly (saturating `as` casts from
    // `f32` do not vectorise).
    (v.clamp(0.0, 255.0) + MAGIC).to_bits() as u8
}

/// Effective window after OpenCV's 1-row / 1-column rule.
pub(crate) fn effective_window(width: u32, height: u32, kx: u32, ky: u32) -> (u32, u32) {
    (
        if width == 1 { 1 } else { kx },
        if height == 1 { 1 } else { ky },
    )
}

/// Scratch memory of the running-sum engine, reused across calls.
#[derive(Debug, Clone, Default)]
pub(crate) struct BoxSums {
    /// Per band: column sums (`width`), the replicated-border padded copy of them
    /// (`width + kx - 1`) and the finished window sums of one row (`width`).
    scratch: Vec<u32>,
}

impl BoxSums {
    /// Addresses and capacities of the scratch buffers (to test that they are reused).
    #[cfg(test)]
    pub(crate) fn scratch_fingerprint(&self) -> Vec<(usize, usize)> {
        vec![(self.scratch.as_ptr() as usize, self.scratch.capacity())]
    }

    /// Computes the `kx × ky` window sums of `src` and hands every output row to
    /// `finish(y, sums, out_row)`, where `out` holds `width` elements per row.
    ///
    /// `kx`, `ky` must be odd (validated by callers).
    ///
    /// Vertical first: every band keeps one running sum per column (`u32`, updated by adding
    /// the row entering the window and subtracting the row leaving it, a loop the compiler
    /// vectorises), and each output row is the horizontal running sum of those column sums
    /// over a replicated-border padded copy. The source is read twice per pixel and no
    /// full-frame intermediate is written, so the cost per pixel is independent of the window
    /// and the working set of a band stays in cache.
    pub(crate) fn run<F>(
        &mut self,
        src: &GrayImage,
        kx: u32,
        ky: u32,
        out: &mut [u8],
        parallel: bool,
        finish: F,
    ) where
        F: Fn(usize, &[u32], &mut [u8]) + Sync + Send,
    {
        let geometry = self.prepare(src, kx, ky);
        for_each_band(
            out,
            geometry.w,
            geometry.band_rows,
            &mut self.scratch,
            geometry.per_band,
            parallel,
            |y0, band, scratch| {
                let w = geometry.w;
                geometry.band(src, y0, band.len() / w, scratch, |y, dy, sums| {
                    finish(y, sums, &mut band[dy * w..(dy + 1) * w]);
                });
            },
        );
    }

    /// As [`BoxSums::run`] with two outputs: `finish(y, sums, row_a, row_b)`.
    #[allow(clippy::too_many_arguments)] // the same as `run`, plus the second output
    pub(crate) fn run_pair<F>(
        &mut self,
        src: &GrayImage,
        kx: u32,
        ky: u32,
        out_a: &mut [u8],
        out_b: &mut [u8],
        parallel: bool,
        finish: F,
    ) where
        F: Fn(usize, &[u32], &mut [u8], &mut [u8]) + Sync + Send,
    {
        let geometry = self.prepare(src, kx, ky);
        for_each_band_pair(
            (out_a, out_b),
            geometry.w,
            geometry.band_rows,
            &mut self.scratch,
            geometry.per_band,
            parallel,
            |y0, band_a, band_b, scratch| {
                let w = geometry.w;
                geometry.band(src, y0, band_a.len() / w, scratch, |y, dy, sums| {
                    let rows = dy * w..(dy + 1) * w;
                    finish(y, sums, &mut band_a[rows.clone()], &mut band_b[rows]);
                });
            },
        );
    }

    /// Sizes the scratch for `src` and a `kx × ky` window.
    fn prepare(&mut self, src: &GrayImage, kx: u32, ky: u32) -> BandGeometry {
        let w = src.width() as usize;
        let h = src.height() as usize;
        let rx = (kx / 2) as usize;
        // Bands tall enough to amortise the initialisation of their column sums.
        let band_rows = BAND_ROWS.max(2 * ky as usize);
        let per_band = 3 * w + 2 * rx;
        resize_scratch(&mut self.scratch, band_count_with(h, band_rows) * per_band);
        BandGeometry {
            w,
            h,
            rx,
            ry: (ky / 2) as isize,
            band_rows,
            per_band,
        }
    }
}

/// Sizes of one running-sum pass: image `w × h`, window radii, rows and scratch per band.
#[derive(Debug, Clone, Copy)]
struct BandGeometry {
    w: usize,
    h: usize,
    rx: usize,
    ry: isize,
    band_rows: usize,
    per_band: usize,
}

impl BandGeometry {
    /// The window sums of rows `y0 .. y0 + rows`, each handed to `emit(y, y − y0, sums)`.
    fn band<F: FnMut(usize, usize, &[u32])>(
        &self,
        src: &GrayImage,
        y0: usize,
        rows: usize,
        scratch: &mut [u32],
        mut emit: F,
    ) {
        let (w, h, rx, ry) = (self.w, self.h, self.rx, self.ry);
        let src_raw: &[u8] = src.as_raw();
        let row = |y: usize| &src_raw[y * w..(y + 1) * w];
        let (cols, rest) = scratch.split_at_mut(w);
        let (padded, sums) = rest.split_at_mut(w + 2 * rx);
        cols.fill(0);
        for j in -ry..=ry {
            add_row(cols, row(clamp_index(y0 as isize + j, h)));
        }
        for dy in 0..rows {
            let y = y0 + dy;
            horizontal_sums(cols, rx, padded, sums);
            emit(y, dy, sums);
            if dy + 1 < rows && y + 1 < h {
                let add = clamp_index(y as isize + ry + 1, h);
                let sub = clamp_index(y as isize - ry, h);
                slide_row(cols, row(add), row(sub));
            }
        }
    }
}

/// `cols[x] += src[x]`.
#[inline]
fn add_row(cols: &mut [u32], src: &[u8]) {
    for (c, &v) in cols.iter_mut().zip(src) {
        *c += u32::from(v);
    }
}

/// `cols[x] += add[x] − sub[x]` (never negative: `sub` is inside the window).
#[inline]
fn slide_row(cols: &mut [u32], add: &[u8], sub: &[u8]) {
    for ((c, &a), &s) in cols.iter_mut().zip(add).zip(sub) {
        *c = *c + u32::from(a) - u32::from(s);
    }
}

/// Horizontal `2 * r + 1`-tap window sums of the column sums `cols` into `out`, with the
/// replicated border (`padded` has room for `cols.len() + 2 * r` values).
///
/// A running sum `s += enter − leave` is one long dependency chain of two operations per
/// pixel. Here the steps `out[x + 1] − out[x] = padded[x + k] − padded[x]` are computed first
/// (a loop that vectorises), then the row is scanned as [`SCAN_CHAINS`] independent segments,
/// each started from its own window sum, so the scans overlap in the pipeline. Unsigned
/// wrapping arithmetic is exact: every value written is a true window sum.
#[inline]
fn horizontal_sums(cols: &[u32], r: usize, padded: &mut [u32], out: &mut [u32]) {
    let w = cols.len();
    let (Some(&first), Some(&last)) = (cols.first(), cols.last()) else {
        return;
    };
    padded[..r].fill(first);
    padded[r..r + w].copy_from_slice(cols);
    padded[r + w..].fill(last);
    let k = 2 * r + 1;
    for ((o, &enter), &leave) in out[1..].iter_mut().zip(&padded[k..]).zip(padded.iter()) {
        *o = enter.wrapping_sub(leave);
    }
    let window = |x: usize| {
        padded[x..x + k]
            .iter()
            .fold(0_u32, |a, &v| a.wrapping_add(v))
    };
    let seg = w / SCAN_CHAINS;
    if seg < 2 * k {
        let mut s = window(0);
        out[0] = s;
        for v in &mut out[1..] {
            s = s.wrapping_add(*v);
            *v = s;
        }
        return;
    }
    let (a, rest) = out.split_at_mut(seg);
    let (b, rest) = rest.split_at_mut(seg);
    let (c, d) = rest.split_at_mut(seg);
    // The running sums live in registers (a scan through memory would chain every step
    // through a store and a reload).
    let mut s = [window(0), window(seg), window(2 * seg), window(3 * seg)];
    (a[0], b[0], c[0], d[0]) = (s[0], s[1], s[2], s[3]);
    let (d, tail) = d.split_at_mut(seg);
    for (((pa, pb), pc), pd) in a[1..]
        .iter_mut()
        .zip(&mut b[1..])
        .zip(&mut c[1..])
        .zip(&mut d[1..])
    {
        s[0] = s[0].wrapping_add(*pa);
        s[1] = s[1].wrapping_add(*pb);
        s[2] = s[2].wrapping_add(*pc);
        s[3] = s[3].wrapping_add(*pd);
        (*pa, *pb, *pc, *pd) = (s[0], s[1], s[2], s[3]);
    }
    let mut last = s[3];
    for v in tail {
        last = last.wrapping_add(*v);
        *v = last;
    }
}

/// Independent segments of the scan in [`horizontal_sums`].
const SCAN_CHAINS: usize = 4;

/// A reusable normalised box filter (`cv::boxFilter` on 8-bit images, replicated border).
///
/// Owns its scratch buffers: after the first frame of a given size, [`BoxFilter::apply_into`]
/// does not allocate.
#[derive(Debug, Clone)]
pub struct BoxFilter {
    kx: u32,
    ky: u32,
    parallel: bool,
    sums: BoxSums,
    /// Per band: one row of three-row column sums, for the 3 × 3 path ([`box3_into`]).
    column_sums: Vec<u16>,
}

impl BoxFilter {
    /// A `kx × ky` box filter (both odd, `1..=MAX_KERNEL_SIZE`; width × height in pixels).
    ///
    /// # Errors
    /// [`ThresholdError::InvalidKernelSize`] for even/zero sizes,
    /// [`ThresholdError::KernelTooLarge`].
    pub fn new(kx: u32, ky: u32) -> Result<Self, ThresholdError> {
        check_ksize(kx)?;
        check_ksize(ky)?;
        Ok(Self {
            kx,
            ky,
            parallel: true,
            sums: BoxSums::default(),
            column_sums: Vec::new(),
        })
    }

    /// Enables or disables rayon band parallelism (default on; no effect without the
    /// `rayon` feature). Results are identical either way.
    pub fn with_parallel(mut self, parallel: bool) -> Self {
        self.parallel = parallel;
        self
    }

    /// Filters `src` into `dst` (same dimensions).
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::SizeMismatch`].
    pub fn apply_into(
        &mut self,
        src: &GrayImage,
        dst: &mut GrayImage,
    ) -> Result<(), ThresholdError> {
        check_not_empty(src.width(), src.height())?;
        check_same_size(src.dimensions(), dst.dimensions())?;
        let (kx, ky) = effective_window(src.width(), src.height(), self.kx, self.ky);
        if (kx, ky) == (3, 3) {
            box3_into(src, dst, &mut self.column_sums, self.parallel);
            return Ok(());
        }
        let div = Divider::new(kx * ky);
        let out: &mut [u8] = dst;
        self.sums
            .run(src, kx, ky, out, self.parallel, |_, sums, out_row| {
                div.apply_row(sums, out_row, |_, m| m);
            });
        Ok(())
    }

    /// Filters `src` into a new image.
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`].
    pub fn apply(&mut self, src: &GrayImage) -> Result<GrayImage, ThresholdError> {
        let mut dst = GrayImage::new(src.width(), src.height());
        self.apply_into(src, &mut dst)?;
        Ok(dst)
    }
}

/// `((s + 4) · 7282) >> 16` equals OpenCV's fixed-point mean of a 3 × 3 window,
/// `((s + 4) · 932068) >> 23`, for every sum `s` of nine 8-bit values (checked exhaustively by a
/// test), and fits 16-bit lanes' high-half multiply.
const BOX3_ROUNDING: u32 = 4;
/// See [`BOX3_ROUNDING`].
const BOX3_RECIPROCAL: u32 = 7282;

/// The 3 × 3 mean of a window sum `s ≤ 2295`, rounded as OpenCV does.
#[inline(always)]
fn box3_mean(s: u16) -> u8 {
    (((u32::from(s) + BOX3_ROUNDING) * BOX3_RECIPROCAL) >> 16) as u8
}

/// The 3 × 3 box filter of an image of at least 2 × 2 pixels, replicated border, bit-exact
/// with the running-sum engine. The window is too small for running sums to pay: each row
/// adds its three source rows into `u16` column sums, then three neighbouring column sums,
/// in loops the compiler vectorises (about a third of the running-sum engine's time on
/// 1600 × 1200).
fn box3_into(src: &GrayImage, dst: &mut GrayImage, scratch: &mut Vec<u16>, parallel: bool) {
    let (w, h) = (src.width() as usize, src.height() as usize);
    let bands = band_count_with(h, BAND_ROWS);
    resize_scratch(scratch, w * bands);
    let raw = src.as_raw();
    let row = |y: isize| {
        let y = clamp_index(y, h);
        &raw[y * w..(y + 1) * w]
    };
    let out: &mut [u8] = dst;
    for_each_band(
        out,
        w,
        BAND_ROWS,
        scratch,
        w,
        parallel,
        |first, band, cols| {
            for (i, out_row) in band.chunks_exact_mut(w).enumerate() {
                let y = (first + i) as isize;
                let (above, here, below) = (row(y - 1), row(y), row(y + 1));
                for (((c, a), b), d) in cols.iter_mut().zip(above).zip(here).zip(below) {
                    *c = u16::from(*a) + u16::from(*b) + u16::from(*d);
                }
                // Interior columns, then the two replicated edges.
                for (((o, l), m), r) in out_row[1..w - 1]
                    .iter_mut()
                    .zip(&cols[..w - 2])
                    .zip(&cols[1..w - 1])
                    .zip(&cols[2..])
                {
                    *o = box3_mean(l + m + r);
                }
                out_row[0] = box3_mean(2 * cols[0] + cols[1]);
                out_row[w - 1] = box3_mean(cols[w - 2] + 2 * cols[w - 1]);
            }
        },
    );
}

/// Normalised `kx × ky` box filter of an 8-bit image, bit-exact with
/// `cv::boxFilter(src, CV_8U, Size(kx, ky), Point(-1,-1), true, BORDER_REPLICATE)`.
///
/// # Errors
/// As [`BoxFilter::new`] and [`BoxFilter::apply`].
pub fn box_filter(src: &GrayImage, kx: u32, ky: u32) -> Result<GrayImage, ThresholdError> {
    BoxFilter::new(kx, ky)?.apply(src)
}

/// [`box_filter`] into a caller-provided image of the same size (allocates only scratch).
///
/// # Errors
/// As [`BoxFilter::new`] and [`BoxFilter::apply_into`].
pub fn box_filter_into(
    src: &GrayImage,
    kx: u32,
    ky: u32,
    dst: &mut GrayImage,
) -> Result<(), ThresholdError> {
    BoxFilter::new(kx, ky)?.apply_into(src, dst)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force reference: exact window sum over the replicated border.
    fn window_sum(src: &GrayImage, x: i64, y: i64, kx: u32, ky: u32) -> u32 {
        let (w, h) = (src.width() as i64, src.height() as i64);
        let (rx, ry) = ((kx / 2) as i64, (ky / 2) as i64);
        let mut s = 0;
        for j in -ry..=ry {
            for i in -rx..=rx {
                let xx = (x + i).clamp(0, w - 1) as u32;
                let yy = (y + j).clamp(0, h - 1) as u32;
                s += u32::from(src.get_pixel(xx, yy)[0]);
            }
        }
        s
    }

    #[test]
    fn fixed_point_division_equals_exact_rounding_for_odd_windows() {
        // OpenCV's reciprocal trick is exact rounding for every odd area <= 256 we can use.
        for kx in (1..=15).step_by(2) {
            for ky in (1..=15).step_by(2) {
                let d = kx * ky;
                if d > 256 {
                    continue;
                }
                let div = Divider::new(d);
                for s in 0..=255 * d {
                    let exact = ((2 * s + d) / (2 * d)) as u8;
                    assert_eq!(div.apply(s), exact, "d={d} s={s}");
                }
            }
        }
    }

    #[test]
    fn box3_mean_equals_the_fixed_point_division_for_every_sum() {
        let div = Divider::new(9);
        for s in 0..=9 * 255u16 {
            assert_eq!(box3_mean(s), div.apply(u32::from(s)), "s={s}");
        }
    }

    /// The 3 × 3 path on images as narrow or short as it accepts.
    #[test]
    fn box3_matches_brute_force_on_tiny_images() {
        for (w, h) in [(2, 2), (2, 5), (5, 2), (3, 3), (4, 7)] {
            let img = GrayImage::from_fn(w, h, |x, y| {
                image::Luma([((x * 97 + y * 61 + 200) % 256) as u8])
            });
            assert_matches_brute_force(&img, &[(3, 3)]);
        }
    }

    #[test]
    fn float_division_equals_exact_rounding_up_to_101() {
        for k in (17..=101).step_by(12) {
            let d = k * k;
            let div = Divider::new(d);
            for s in (0..=255 * d).step_by(7) {
                let exact = ((2 * u64::from(s) + u64::from(d)) / (2 * u64::from(d))) as u8;
                assert_eq!(div.apply(s), exact, "d={d} s={s}");
            }
        }
    }

    #[test]
    fn matches_brute_force_on_small_images() {
        let img = GrayImage::from_fn(13, 9, |x, y| {
            image::Luma([((x * 37 + y * 91 + x * y) % 256) as u8])
        });
        assert_matches_brute_force(&img, &[(1, 1), (3, 3), (5, 3), (3, 7), (17, 17), (31, 1)]);
    }

    /// Rows wide enough for the segmented scan of `horizontal_sums` (and widths that do not
    /// divide into its segments).
    #[test]
    fn matches_brute_force_on_wide_rows() {
        for w in [24, 97, 130, 257] {
            let img = GrayImage::from_fn(w, 5, |x, y| {
                image::Luma([((x * 53 + y * 17 + x * x * y) % 256) as u8])
            });
            assert_matches_brute_force(&img, &[(3, 3), (5, 1), (7, 3), (31, 5)]);
        }
    }

    fn assert_matches_brute_force(img: &GrayImage, windows: &[(u32, u32)]) {
        for &(kx, ky) in windows {
            let out = box_filter(img, kx, ky).unwrap();
            let div = Divider::new(kx * ky);
            for y in 0..img.height() {
                for x in 0..img.width() {
                    let s = window_sum(img, x.into(), y.into(), kx, ky);
                    assert_eq!(
                        out.get_pixel(x, y)[0],
                        div.apply(s),
                        "{}x{} k={kx}x{ky} at ({x},{y})",
                        img.width(),
                        img.height()
                    );
                }
            }
        }
    }

    #[test]
    fn hand_checked_3x3() {
        // 3x3 image, centre 90, others 0: every 3x3 window (replicated) contains the centre once
        // except none — the centre pixel's window sum is 90 -> 10.
        let mut img = GrayImage::new(3, 3);
        img.put_pixel(1, 1, image::Luma([90]));
        let out = box_filter(&img, 3, 3).unwrap();
        assert_eq!(out.get_pixel(1, 1)[0], 10);
        // Corner (0,0): window rows {0,0,1} x cols {0,0,1}: centre counted once -> 10.
        assert_eq!(out.get_pixel(0, 0)[0], 10);
        // Edge (1,0): rows {0,0,1} x cols {0,1,2}: centre once -> 10.
        assert_eq!(out.get_pixel(1, 0)[0], 10);
    }

    #[test]
    fn one_row_image_uses_window_height_one() {
        let img = GrayImage::from_raw(4, 1, vec![0, 10, 20, 31]).unwrap();
        let out = box_filter(&img, 3, 3).unwrap();
        // Window (3 x 1): x=3 -> (20 + 31 + 31) / 3 = 27.33 -> 27.
        assert_eq!(out.as_raw(), &vec![3, 10, 20, 27]);
    }

    #[test]
    fn errors() {
        assert!(matches!(
            BoxFilter::new(4, 3),
            Err(ThresholdError::InvalidKernelSize(4))
        ));
        assert!(matches!(
            BoxFilter::new(3, 0),
            Err(ThresholdError::InvalidKernelSize(0))
        ));
        let img = GrayImage::new(4, 4);
        let mut dst = GrayImage::new(4, 5);
        assert!(matches!(
            box_filter_into(&img, 3, 3, &mut dst),
            Err(ThresholdError::SizeMismatch { .. })
        ));
        assert!(matches!(
            box_filter(&GrayImage::new(0, 3), 3, 3),
            Err(ThresholdError::EmptyImage { .. })
        ));
    }
}
