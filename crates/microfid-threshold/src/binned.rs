//! Both polarity masks against a local mean computed at half resolution.
//!
//! The adaptive threshold's local mean varies slowly (its window is wider than a marker's
//! cell), so it need not be computed at every pixel: [`BinnedPolarityMasks`] sums the frame
//! over 2 × 2 blocks, takes a windowed mean of that quarter-size image whose weights make it
//! the same window as the full-resolution block, and compares every full-resolution pixel
//! with that mean interpolated to the pixel. The masks stay at full resolution (small markers
//! keep their outlines); both masks take about 0.6× the time of the exact ones.

use image::GrayImage;

use crate::error::{ThresholdError, check_not_empty, check_same_size};
use crate::par::{BAND_ROWS, band_count_with, for_each_band_pair, resize_scratch};

/// The sums of `src` over 2 × 2 blocks into `out` (`⌈w/2⌉ × ⌈h/2⌉` values, row-major, each
/// 0–1020; the last column and row of an odd-sized image replicated). Block `(i, j)` covers
/// pixels `2i, 2i + 1` × `2j, 2j + 1`; its centre lies at `(2i + 0.5, 2j + 0.5)`.
fn sum_2x2_into(src: &GrayImage, out: &mut Vec<u16>) -> (usize, usize) {
    let (w, h) = (src.width() as usize, src.height() as usize);
    let (bw, bh) = (w.div_ceil(2), h.div_ceil(2));
    resize_scratch(out, bw * bh);
    if w == 0 || h == 0 {
        return (bw, bh);
    }
    let raw = src.as_raw();
    let pairs = w / 2;
    for (j, row) in out.chunks_exact_mut(bw).enumerate() {
        let top = &raw[2 * j * w..(2 * j + 1) * w];
        let bottom = if 2 * j + 1 < h {
            &raw[(2 * j + 1) * w..(2 * j + 2) * w]
        } else {
            top
        };
        sum_row_pairs(&top[..2 * pairs], &bottom[..2 * pairs], &mut row[..pairs]);
        if w % 2 == 1 {
            row[pairs] = 2 * (u16::from(top[w - 1]) + u16::from(bottom[w - 1]));
        }
    }
    (bw, bh)
}

/// `out[i] = top[2i] + top[2i + 1] + bottom[2i] + bottom[2i + 1]` (`top` and `bottom` hold
/// `2 · out.len()` values).
///
/// Eight bytes of each row at a time as one `u64` (SWAR): the pair sums land in four 16-bit
/// lanes (at most 4 · 255 = 1020, no carry between lanes). Baseline x86-64 has no vector
/// deinterleave the compiler finds for a stride-2 byte loop, so this is several times faster
/// than the plain loop it ends with.
#[inline]
fn sum_row_pairs(top: &[u8], bottom: &[u8], out: &mut [u16]) {
    const LOW: u64 = 0x00ff_00ff_00ff_00ff;
    let lanes = |b: &[u8; 8]| {
        let v = u64::from_le_bytes(*b);
        (v & LOW) + ((v >> 8) & LOW)
    };
    let (o, o_rest) = out.as_chunks_mut::<4>();
    let (t, t_rest) = top.as_chunks::<8>();
    let (b, b_rest) = bottom.as_chunks::<8>();
    for ((o, t), b) in o.iter_mut().zip(t).zip(b) {
        let s = lanes(t) + lanes(b);
        *o = [
            s as u16,
            (s >> 16) as u16,
            (s >> 32) as u16,
            (s >> 48) as u16,
        ];
    }
    for ((o, t), b) in o_rest
        .iter_mut()
        .zip(t_rest.chunks_exact(2))
        .zip(b_rest.chunks_exact(2))
    {
        *o = u16::from(t[0]) + u16::from(t[1]) + u16::from(b[0]) + u16::from(b[1]);
    }
}

/// The binned mean's window for a full-resolution block of `B` pixels (odd), per direction:
/// weight 4 on the `2r + 1` blocks around the centre and `e = B − 2(2r + 1)` (1 or 3) on the
/// two blocks beyond, `2r + 1` the largest odd number of blocks within `B / 2`. The weights
/// sum to `2B`, so the window covers exactly `B` full-resolution pixels (a block is two):
/// 15 blocks and two quarter blocks for `B = 31`. A plain box of whole blocks changes the
/// detection of small markers: in scratch runs of the `accuracy` example
/// (`--only realistic --sizes 12 --markers 200`) boxes of 30 and 34 px found 27.5 % and
/// 41.5 % of the tilted bright 12 px markers, this window 33 % and the exact mean 32.5 %.
#[derive(Debug, Clone, Copy)]
struct Window {
    r: usize,
    e: u32,
    /// `16 / (16 B²)`: turns the weighted sum of 2 × 2 sums into the mean in 1/16 grey levels.
    scale: f32,
}

impl Window {
    fn for_block(block: u32) -> Self {
        let half = block / 2;
        let m = if half % 2 == 1 { half } else { half - 1 };
        Self {
            r: (m as usize - 1) / 2,
            e: block - 2 * m,
            scale: 1.0 / (block as f32 * block as f32),
        }
    }
}

/// The windowed mean ([`Window`]) of the 2 × 2 sums `sums` (`bw × bh`) into `mean`, in 1/16
/// grey levels (0–4080), the border replicated. `column`, `padded` and `prefix` are scratch.
///
/// Vertical running sums of the centre rows per column, then per row a prefix sum of the
/// weighted column values: the cost per block does not depend on the window. Hot loop (every
/// block of every frame): kept in one function.
fn windowed_mean_into(
    sums: &[u16],
    (bw, bh): (usize, usize),
    win: Window,
    mean: &mut Vec<u16>,
    column: &mut Vec<u32>,
    padded: &mut Vec<u32>,
    prefix: &mut Vec<u32>,
) {
    resize_scratch(mean, bw * bh);
    if bw == 0 || bh == 0 {
        return;
    }
    let (r, e) = (win.r as isize, win.e);
    let row = |j: isize| {
        let j = j.clamp(0, bh as isize - 1) as usize;
        &sums[j * bw..(j + 1) * bw]
    };
    resize_scratch(column, bw);
    column.fill(0);
    for d in -r..=r {
        for (c, &s) in column.iter_mut().zip(row(d)) {
            *c += u32::from(s);
        }
    }
    let pad = win.r + 1;
    resize_scratch(padded, bw + 2 * pad + 1);
    resize_scratch(prefix, bw + 2 * pad + 2);
    const MAGIC: f32 = 8_388_608.0; // 2^23: adding it rounds a float below 2^22 to an integer
    for (j, out) in mean.chunks_exact_mut(bw).enumerate() {
        let j = j as isize;
        if j > 0 {
            for ((c, &a), &s) in column.iter_mut().zip(row(j + r)).zip(row(j - r - 1)) {
                *c = *c + u32::from(a) - u32::from(s);
            }
        }
        // The column values with their end rows, replicated `pad` blocks beyond each side.
        let (lo, hi) = (row(j - r - 1), row(j + r + 1));
        let body = &mut padded[pad..pad + bw];
        for (((p, &c), &a), &b) in body.iter_mut().zip(&*column).zip(lo).zip(hi) {
            *p = 4 * c + e * (u32::from(a) + u32::from(b));
        }
        let (first, last) = (padded[pad], padded[pad + bw - 1]);
        padded[..pad].fill(first);
        padded[pad + bw..pad + bw + pad].fill(last);
        // Window sums as differences of prefix sums (one serial add per block; the rest
        // vectorises), then the weighted sum and its scaling to 1/16 grey levels.
        let width = 2 * win.r + 1;
        let mut acc = 0_u32;
        for (q, &v) in prefix.iter_mut().zip(padded.iter()) {
            *q = acc;
            acc = acc.wrapping_add(v);
        }
        if let Some(q) = prefix.last_mut() {
            *q = acc;
        }
        // Output i: centre blocks i + 1 ..= i + width of `padded`, ends i and i + width + 1.
        let ends = padded[..bw].iter().zip(&padded[width + 1..]);
        let centre = prefix[1..].iter().zip(&prefix[width + 1..]);
        for (o, ((&a, &b), (&q0, &q1))) in out.iter_mut().zip(ends.zip(centre)) {
            let h = 4 * q1.wrapping_sub(q0) + e * (a + b);
            *o = ((h as f32 * win.scale + MAGIC).to_bits() & 0xffff) as u16;
        }
    }
}

/// The mean (grey levels, rounded) of full-resolution row `y` from the binned mean `mean`
/// (1/16 grey levels, `bw` values a row, `bh` rows) by bilinear interpolation between block
/// centres, into `row` (`w` values), through `vertical` (`bw` values of scratch).
///
/// Block `(i, j)` is centred at `(2i + 0.5, 2j + 0.5)`, so pixel `2i` lies a quarter of a
/// block before block `i`'s centre and `2i + 1` a quarter after: weights 3/4 and 1/4 on the
/// two nearest blocks in each direction (the border block replicated). In integers:
/// `(Σ 16 · weight · m + 128) >> 8`, one rounding of the interpolated mean.
#[inline]
fn interpolated_row(
    mean: &[u16],
    bw: usize,
    bh: usize,
    y: usize,
    vertical: &mut [u16],
    row: &mut [u8],
) {
    let j = y / 2;
    let k = if y.is_multiple_of(2) {
        j.saturating_sub(1)
    } else {
        (j + 1).min(bh - 1)
    };
    let (near, far) = (&mean[j * bw..(j + 1) * bw], &mean[k * bw..(k + 1) * bw]);
    for ((v, &n), &f) in vertical.iter_mut().zip(near).zip(far) {
        *v = 3 * n + f;
    }
    let v = &*vertical;
    let blend = |a: u16, b: u16| (3 * a + b + 128) >> 8;
    // Both pixels of a block as one little-endian u16 store (an interleaving byte store
    // does not vectorise); the interior without index clamps, so the loop vectorises.
    let pack =
        |left: u16, mid: u16, right: u16| (blend(mid, left) | blend(mid, right) << 8).to_le_bytes();
    let (pairs, odd) = row.as_chunks_mut::<2>();
    let n = pairs.len();
    if let (Some(first), Some(&v0)) = (pairs.first_mut(), v.first()) {
        *first = pack(v0, v0, v.get(1).copied().unwrap_or(v0));
    }
    let interior = n.min(bw.saturating_sub(1));
    if interior > 1 {
        for (((p, &l), &m), &r) in pairs[1..interior]
            .iter_mut()
            .zip(&v[..interior - 1])
            .zip(&v[1..interior])
            .zip(&v[2..=interior])
        {
            *p = pack(l, m, r);
        }
    }
    if n > interior.max(1)
        && let (Some(last), Some(&m)) = (pairs.last_mut(), v.get(n - 1))
    {
        *last = pack(v[n - 2], m, m);
    }
    if let (Some(o), Some(&m)) = (odd.first_mut(), v.get(n)) {
        *o = blend(m, v[n.saturating_sub(1)]) as u8;
    }
}

/// Bright and dark masks of a symmetric adaptive threshold whose local mean is computed on
/// the 2 × 2-binned frame: `bright` gets 255 where `src − m > o` and `dark` where
/// `m − src > o`, `o = ⌊offset⌋`, `m` the local mean rounded to a grey level: the mean of the
/// frame's 2 × 2 blocks over a window as wide as the block (for a block of 31: 15 blocks
/// and a quarter-weighted block beyond each end, each way), in 1/16 grey levels, then
/// interpolated bilinearly from the blocks' centres to the pixel's (weights 3/4 and 1/4 each
/// way), so the window is centred on the pixel.
///
/// The result differs from [`AdaptiveThreshold::polarity_masks_into`](crate::AdaptiveThreshold)
/// with the same block only where a pixel lies within a grey level or two of its threshold
/// (the windows differ by a pixel's width at their edges); both masks of a 1600 × 1200 frame
/// take about 0.6× the time of the exact ones (`docs/performance.md`).
///
/// ```
/// use image::{GrayImage, Luma};
/// use microfid_threshold::BinnedPolarityMasks;
///
/// // A bright 12 px square on a dark ground.
/// let frame = GrayImage::from_fn(64, 48, |x, y| {
///     Luma([if (20..32).contains(&x) && (18..30).contains(&y) { 200 } else { 60 }])
/// });
/// let mut masks = BinnedPolarityMasks::new(31)?;
/// let (mut bright, mut dark) = (GrayImage::new(64, 48), GrayImage::new(64, 48));
/// masks.apply(&frame, 7.0, Some(&mut bright), Some(&mut dark))?;
/// assert_eq!(bright.get_pixel(25, 22)[0], 255);
/// assert_eq!(bright.get_pixel(5, 5)[0], 0);
/// # Ok::<(), microfid_threshold::ThresholdError>(())
/// ```
#[derive(Debug, Clone)]
pub struct BinnedPolarityMasks {
    block_size: u32,
    window: Window,
    parallel: bool,
    /// The 2 × 2 sums of the last frame.
    sums: Vec<u16>,
    /// Their windowed mean, 1/16 grey levels.
    mean: Vec<u16>,
    /// Blocks per row and rows of blocks.
    dims: (usize, usize),
    column: Vec<u32>,
    padded: Vec<u32>,
    prefix: Vec<u32>,
    /// The mask nobody asked for, when only one is wanted.
    spare: GrayImage,
    /// Per band: one row of the binned mean's vertical interpolation.
    rows: Vec<u16>,
}

impl BinnedPolarityMasks {
    /// Smallest block size (pixels): the binned window then has one centre block.
    pub const MIN_BLOCK_SIZE: u32 = 7;
    /// Largest block size (pixels): keeps the window's fixed-point sums within `u32`.
    pub const MAX_BLOCK_SIZE: u32 = 255;

    /// Masks with the local mean of a `block_size` window (odd, [`Self::MIN_BLOCK_SIZE`] to
    /// [`Self::MAX_BLOCK_SIZE`] pixels of the full-resolution frame).
    ///
    /// # Errors
    /// [`ThresholdError::EvenBlockSize`], [`ThresholdError::BlockSizeTooSmallForBinning`],
    /// [`ThresholdError::KernelTooLarge`].
    pub fn new(block_size: u32) -> Result<Self, ThresholdError> {
        if block_size.is_multiple_of(2) {
            return Err(ThresholdError::EvenBlockSize(block_size));
        }
        if block_size < Self::MIN_BLOCK_SIZE {
            return Err(ThresholdError::BlockSizeTooSmallForBinning(block_size));
        }
        if block_size > Self::MAX_BLOCK_SIZE {
            return Err(ThresholdError::KernelTooLarge {
                size: block_size,
                max: Self::MAX_BLOCK_SIZE,
            });
        }
        Ok(Self {
            block_size,
            window: Window::for_block(block_size),
            parallel: true,
            sums: Vec::new(),
            mean: Vec::new(),
            dims: (0, 0),
            column: Vec::new(),
            padded: Vec::new(),
            prefix: Vec::new(),
            spare: GrayImage::new(0, 0),
            rows: Vec::new(),
        })
    }

    /// Enables or disables rayon band parallelism (default on; no effect without the `rayon`
    /// feature). Results are identical either way.
    #[must_use]
    pub fn with_parallel(mut self, parallel: bool) -> Self {
        self.parallel = parallel;
        self
    }

    /// The block size (full-resolution pixels) this was made for.
    #[must_use]
    pub fn block_size(&self) -> u32 {
        self.block_size
    }

    /// Bins `src` and computes its local mean, for masks made row by row
    /// ([`BinnedMean::mask_row`]; e.g. straight into a contour tracer's buffer, so that the
    /// masks are never stored as images).
    ///
    /// ```
    /// use image::{GrayImage, Luma};
    /// use microfid_threshold::{BinnedPolarityMasks, MaskSide};
    ///
    /// let frame = GrayImage::from_fn(64, 48, |x, y| {
    ///     Luma([if (20..32).contains(&x) && (18..30).contains(&y) { 200 } else { 60 }])
    /// });
    /// let mut masks = BinnedPolarityMasks::new(31)?;
    /// let mean = masks.prepare(&frame, 7.0)?;
    /// let (mut row, mut scratch) = (vec![0; 64], Vec::new());
    /// mean.mask_row(22, MaskSide::Bright, &mut scratch, &mut row);
    /// assert_eq!((row[25], row[5]), (255, 0));
    /// # Ok::<(), microfid_threshold::ThresholdError>(())
    /// ```
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::NonFiniteC`] for a non-finite
    /// `offset`.
    pub fn prepare<'a>(
        &'a mut self,
        src: &'a GrayImage,
        offset: f64,
    ) -> Result<BinnedMean<'a>, ThresholdError> {
        let offset = self.compute_mean(src, offset)?;
        Ok(BinnedMean {
            src,
            mean: &self.mean,
            dims: self.dims,
            offset,
        })
    }

    /// Sums `src` over 2 × 2 blocks and takes their windowed mean into `self.mean`; returns
    /// the masks' integer offset `⌊offset⌋` (clamped to ±512).
    fn compute_mean(&mut self, src: &GrayImage, offset: f64) -> Result<i16, ThresholdError> {
        if !offset.is_finite() {
            return Err(ThresholdError::NonFiniteC(offset));
        }
        check_not_empty(src.width(), src.height())?;
        self.dims = sum_2x2_into(src, &mut self.sums);
        windowed_mean_into(
            &self.sums,
            self.dims,
            self.window,
            &mut self.mean,
            &mut self.column,
            &mut self.padded,
            &mut self.prefix,
        );
        Ok(offset.floor().clamp(-512.0, 512.0) as i16)
    }

    /// Writes the masks of `src` (see the type's docs); either may be `None`.
    ///
    /// # Errors
    /// [`ThresholdError::EmptyImage`], [`ThresholdError::SizeMismatch`] (for either output),
    /// [`ThresholdError::NonFiniteC`] for a non-finite `offset`.
    pub fn apply(
        &mut self,
        src: &GrayImage,
        offset: f64,
        bright: Option<&mut GrayImage>,
        dark: Option<&mut GrayImage>,
    ) -> Result<(), ThresholdError> {
        for out in [&bright, &dark].into_iter().flatten() {
            check_same_size(src.dimensions(), out.dimensions())?;
        }
        let offset = self.compute_mean(src, offset)?;
        let (w, h) = src.dimensions();
        if (bright.is_none() || dark.is_none()) && self.spare.dimensions() != (w, h) {
            self.spare = GrayImage::new(w, h);
        }
        let (b, d): (&mut [u8], &mut [u8]) = match (bright, dark) {
            (Some(b), Some(d)) => (b, d),
            (Some(b), None) => (b, &mut self.spare),
            (None, Some(d)) => (&mut self.spare, d),
            (None, None) => return Ok(()),
        };
        // Borrows only the mean's fields, so the band scratch below stays free.
        let mean = BinnedMean {
            src,
            mean: &self.mean,
            dims: self.dims,
            offset,
        };
        let (w, bw) = (w as usize, self.dims.0);
        resize_scratch(&mut self.rows, band_count_with(h as usize, BAND_ROWS) * bw);
        for_each_band_pair(
            (b, d),
            w,
            BAND_ROWS,
            &mut self.rows,
            bw,
            self.parallel,
            |y0, bb, db, v| {
                for (dy, (b_row, d_row)) in bb
                    .chunks_exact_mut(w)
                    .zip(db.chunks_exact_mut(w))
                    .enumerate()
                {
                    mean.pair_row(y0 + dy, v, b_row, d_row);
                }
            },
        );
        Ok(())
    }
}

/// Which of the two masks: pixels brighter than their local mean by more than the offset, or
/// darker by more than it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskSide {
    /// `src − mean > offset`.
    Bright,
    /// `mean − src > offset`.
    Dark,
}

/// A frame's binned local mean, ready to make mask rows ([`BinnedPolarityMasks::prepare`]).
/// Shared (`Sync`): threads may make rows of either mask at once.
#[derive(Debug, Clone, Copy)]
pub struct BinnedMean<'a> {
    src: &'a GrayImage,
    /// The windowed mean of the 2 × 2 sums, 1/16 grey levels.
    mean: &'a [u16],
    dims: (usize, usize),
    offset: i16,
}

impl BinnedMean<'_> {
    /// Row `y` of the `side` mask into `row` (255 foreground, 0 background; `row` as long as
    /// the frame is wide), with `scratch` for the mean's interpolation (resized as needed). A
    /// row outside the frame, or a `row` of another length, comes out as background.
    pub fn mask_row(&self, y: usize, side: MaskSide, scratch: &mut Vec<u16>, row: &mut [u8]) {
        let w = self.src.width() as usize;
        if y >= self.src.height() as usize || row.len() != w {
            row.fill(0);
            return;
        }
        scratch.resize(self.dims.0, 0);
        self.mean_row(y, scratch, row);
        let s = &self.src.as_raw()[y * w..(y + 1) * w];
        let o = self.offset;
        match side {
            MaskSide::Bright => {
                for (&v, r) in s.iter().zip(row.iter_mut()) {
                    *r = u8::from(i16::from(v) - i16::from(*r) > o).wrapping_neg();
                }
            }
            MaskSide::Dark => {
                for (&v, r) in s.iter().zip(row.iter_mut()) {
                    *r = u8::from(i16::from(*r) - i16::from(v) > o).wrapping_neg();
                }
            }
        }
    }

    /// Row `y` of both masks (rows of the frame's width; `y` inside the frame).
    fn pair_row(&self, y: usize, vertical: &mut [u16], b_row: &mut [u8], d_row: &mut [u8]) {
        let w = self.src.width() as usize;
        // The mean row goes into the dark row first, then both comparisons read it there (as
        // `AdaptiveThreshold::polarity_masks_into`: the loop vectorises).
        self.mean_row(y, vertical, d_row);
        let s = &self.src.as_raw()[y * w..(y + 1) * w];
        let o = self.offset;
        for ((&v, b), d) in s.iter().zip(b_row.iter_mut()).zip(d_row.iter_mut()) {
            let diff = i16::from(v) - i16::from(*d);
            *b = u8::from(diff > o).wrapping_neg();
            *d = u8::from(-diff > o).wrapping_neg();
        }
    }

    /// The interpolated mean of row `y` into `row` ([`interpolated_row`]).
    fn mean_row(&self, y: usize, vertical: &mut [u16], row: &mut [u8]) {
        let (bw, bh) = self.dims;
        interpolated_row(self.mean, bw, bh, y, vertical, row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AdaptiveParams, AdaptiveThreshold};
    use image::Luma;

    /// A textured frame with bright and dark squares of several sizes.
    fn frame(w: u32, h: u32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let ground = 90.0 + 20.0 * ((x as f64) * 0.05).sin() + 10.0 * ((y as f64) * 0.07).cos();
            let cell = ((x / 9) + (y / 9)) % 3;
            let v = match cell {
                0 => ground + 80.0,
                1 => ground - 50.0,
                _ => ground,
            };
            Luma([v.clamp(0.0, 255.0) as u8])
        })
    }

    #[test]
    fn masks_match_the_exact_threshold_away_from_its_margin() {
        for (w, h) in [(101, 67), (64, 48), (23, 17)] {
            let src = frame(w, h);
            let mut binned = BinnedPolarityMasks::new(31).unwrap();
            let mut exact = AdaptiveThreshold::new(AdaptiveParams::mean(31, 0.0)).unwrap();
            let mut mean = GrayImage::new(w, h);
            exact.local_mean_into(&src, &mut mean).unwrap();
            let (mut b, mut d) = (GrayImage::new(w, h), GrayImage::new(w, h));
            binned.apply(&src, 7.0, Some(&mut b), Some(&mut d)).unwrap();
            let (mut b_only, mut d_only) = (GrayImage::new(w, h), GrayImage::new(w, h));
            binned.apply(&src, 7.0, Some(&mut b_only), None).unwrap();
            binned.apply(&src, 7.0, None, Some(&mut d_only)).unwrap();
            assert_eq!(b, b_only);
            assert_eq!(d, d_only);
            let mut compared = 0;
            for (x, y, p) in src.enumerate_pixels() {
                let diff = i32::from(p[0]) - i32::from(mean.get_pixel(x, y)[0]);
                // Farther than the binned mean can differ from the exact one (see the test
                // below; more within half a window of the border).
                let inside = (16..w - 16).contains(&x) && (16..h - 16).contains(&y);
                let margin = if inside { 1 } else { 6 };
                if (diff - 7).abs() > margin && (diff + 7).abs() > margin {
                    compared += 1;
                    assert_eq!(b.get_pixel(x, y)[0] != 0, diff > 7, "bright ({x}, {y})");
                    assert_eq!(d.get_pixel(x, y)[0] != 0, -diff > 7, "dark ({x}, {y})");
                }
            }
            assert!(compared > (w * h) as usize / 2, "{compared} of {}", w * h);
        }
    }

    #[test]
    fn the_mean_is_the_exact_one_within_a_grey_level_inside() {
        let (w, h) = (101, 67);
        let src = frame(w, h);
        let mut exact = AdaptiveThreshold::new(AdaptiveParams::mean(31, 0.0)).unwrap();
        let mut want = GrayImage::new(w, h);
        exact.local_mean_into(&src, &mut want).unwrap();
        let mut masks = BinnedPolarityMasks::new(31).unwrap();
        let mean = masks.prepare(&src, 7.0).unwrap();
        let (mut row, mut vertical) = (vec![0; w as usize], vec![0; mean.dims.0]);
        let mut equal = 0;
        for y in 0..h {
            mean.mean_row(y as usize, &mut vertical, &mut row);
            for x in 0..w {
                let d = (i32::from(row[x as usize]) - i32::from(want.get_pixel(x, y)[0])).abs();
                // Within half a window of the border the two replicate different rows
                // (2 px blocks against 1 px rows).
                let inside = (16..w - 16).contains(&x) && (16..h - 16).contains(&y);
                assert!(d <= if inside { 1 } else { 3 }, "({x}, {y}): {d}");
                equal += usize::from(d == 0);
            }
        }
        assert!(equal > (w * h) as usize * 4 / 5, "{equal}");
    }

    #[test]
    fn parallel_and_serial_agree_and_bad_input_is_an_error() {
        let src = frame(300, 130);
        let run = |parallel: bool| {
            let mut m = BinnedPolarityMasks::new(15)
                .unwrap()
                .with_parallel(parallel);
            let (mut b, mut d) = (GrayImage::new(300, 130), GrayImage::new(300, 130));
            m.apply(&src, 5.0, Some(&mut b), Some(&mut d)).unwrap();
            (b, d)
        };
        assert_eq!(run(true), run(false));
        assert!(BinnedPolarityMasks::new(5).is_err());
        assert!(BinnedPolarityMasks::new(30).is_err());
        let mut m = BinnedPolarityMasks::new(31).unwrap();
        let mut small = GrayImage::new(10, 10);
        assert!(m.apply(&src, 5.0, Some(&mut small), None).is_err());
        assert!(m.apply(&src, f64::NAN, None, None).is_err());
        assert!(m.apply(&GrayImage::new(0, 0), 5.0, None, None).is_err());
    }

    #[test]
    fn rows_equal_the_masks_and_bad_rows_are_background() {
        for (w, h) in [(101, 67), (23, 17)] {
            let src = frame(w, h);
            let mut masks = BinnedPolarityMasks::new(15).unwrap();
            let (mut b, mut d) = (GrayImage::new(w, h), GrayImage::new(w, h));
            masks.apply(&src, 6.0, Some(&mut b), Some(&mut d)).unwrap();
            let mean = masks.prepare(&src, 6.0).unwrap();
            let (mut row, mut scratch) = (vec![0; w as usize], Vec::new());
            for y in 0..h {
                for (side, want) in [(MaskSide::Bright, &b), (MaskSide::Dark, &d)] {
                    mean.mask_row(y as usize, side, &mut scratch, &mut row);
                    let start = (y * w) as usize;
                    assert_eq!(
                        &row[..],
                        &want.as_raw()[start..start + w as usize],
                        "{side:?} {y}"
                    );
                }
            }
            mean.mask_row(h as usize, MaskSide::Bright, &mut scratch, &mut row);
            assert!(row.iter().all(|&v| v == 0));
            let mut short = vec![7; 3];
            mean.mask_row(0, MaskSide::Dark, &mut scratch, &mut short);
            assert_eq!(short, vec![0; 3]);
        }
    }

    #[test]
    fn interpolated_rows_match_the_direct_formula() {
        for w in 1..12_usize {
            let (bw, bh) = (w.div_ceil(2), 3);
            let mean: Vec<u16> = (0..bw * bh)
                .map(|i| ((i * 531 + 17) % 4081) as u16)
                .collect();
            let mut vertical = vec![0; bw];
            let mut row = vec![0; w];
            for y in 0..2 * bh {
                interpolated_row(&mean, bw, bh, y, &mut vertical, &mut row);
                for (x, &got) in row.iter().enumerate() {
                    let at =
                        |i: usize, j: usize| u32::from(mean[j.min(bh - 1) * bw + i.min(bw - 1)]);
                    let (i, j) = (x / 2, y / 2);
                    let i2 = if x % 2 == 0 {
                        i.saturating_sub(1)
                    } else {
                        i + 1
                    };
                    let j2 = if y % 2 == 0 {
                        j.saturating_sub(1)
                    } else {
                        j + 1
                    };
                    let v = |i| 3 * at(i, j) + at(i, j2);
                    assert_eq!(
                        u32::from(got),
                        (3 * v(i) + v(i2) + 128) >> 8,
                        "w {w} ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn block_sums_and_the_window_mean_match_direct_sums() {
        // The eight-byte path against plain sums, odd widths and heights included.
        for (w, h) in [(16_u32, 4_u32), (19, 5), (37, 9), (3, 1)] {
            let src = GrayImage::from_fn(w, h, |x, y| Luma([((x * 97 + y * 31) % 256) as u8]));
            let mut sums = Vec::new();
            let (bw, bh) = sum_2x2_into(&src, &mut sums);
            assert_eq!((bw, bh), (w.div_ceil(2) as usize, h.div_ceil(2) as usize));
            let at = |x: u32, y: u32| u32::from(src.get_pixel(x.min(w - 1), y.min(h - 1))[0]);
            for j in 0..bh as u32 {
                for i in 0..bw as u32 {
                    let s = at(2 * i, 2 * j)
                        + at(2 * i + 1, 2 * j)
                        + at(2 * i, 2 * j + 1)
                        + at(2 * i + 1, 2 * j + 1);
                    assert_eq!(
                        u32::from(sums[j as usize * bw + i as usize]),
                        s,
                        "{w}×{h} ({i}, {j})"
                    );
                }
            }
            // The window's mean against its definition, for blocks with both end weights.
            for block in [7_u32, 9, 15, 31, 33] {
                let win = Window::for_block(block);
                assert_eq!(4 * (2 * win.r as u32 + 1) + 2 * win.e, 2 * block);
                let mut mean = Vec::new();
                windowed_mean_into(
                    &sums,
                    (bw, bh),
                    win,
                    &mut mean,
                    &mut Vec::new(),
                    &mut Vec::new(),
                    &mut Vec::new(),
                );
                let weight = |d: isize| {
                    if d.unsigned_abs() <= win.r {
                        4.0
                    } else if d.unsigned_abs() == win.r + 1 {
                        f64::from(win.e)
                    } else {
                        0.0
                    }
                };
                let reach = win.r as isize + 1;
                for j in 0..bh as isize {
                    for i in 0..bw as isize {
                        let mut total = 0.0;
                        for dj in -reach..=reach {
                            for di in -reach..=reach {
                                let (ii, jj) = (
                                    (i + di).clamp(0, bw as isize - 1),
                                    (j + dj).clamp(0, bh as isize - 1),
                                );
                                total += weight(di)
                                    * weight(dj)
                                    * f64::from(sums[jj as usize * bw + ii as usize]);
                            }
                        }
                        let want = total / f64::from(block * block);
                        let got = f64::from(mean[j as usize * bw + i as usize]);
                        assert!(
                            (got - want).abs() <= 0.5 + 1e-6,
                            "block {block} ({i}, {j}): {got} vs {want}"
                        );
                    }
                }
            }
        }
    }
}
