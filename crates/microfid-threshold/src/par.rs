//! Band-parallel iteration shared by every filter.
//!
//! An image is processed in horizontal bands of [`BAND_ROWS`] rows. Each band gets its own
//! slice of the output and its own slice of scratch memory, so the serial and the rayon
//! versions run exactly the same per-band code on the same data: results are identical
//! whichever is used (every output pixel is computed by the same arithmetic in the same order).

/// Rows per band. Fixed (not derived from the thread count) so that scratch sizes depend
/// only on the image size.
pub(crate) const BAND_ROWS: usize = 32;

/// Number of bands of `band_rows` rows for an image of `height` rows.
pub(crate) fn band_count_with(height: usize, band_rows: usize) -> usize {
    height.div_ceil(band_rows.max(1))
}

/// Runs `f(first_row, out_band, scratch_band)` for every band of `band_rows` rows.
///
/// `out` holds `row_len` elements per row; `scratch` holds `scratch_len` elements per band
/// and must cover every band (`scratch_len` may be 0, then pass at least one element per
/// band, e.g. a `Vec<()>`, which never allocates). With `parallel` and the `rayon` feature
/// the bands run on the rayon pool.
pub(crate) fn for_each_band<T, S, F>(
    out: &mut [T],
    row_len: usize,
    band_rows: usize,
    scratch: &mut [S],
    scratch_len: usize,
    parallel: bool,
    f: F,
) where
    T: Send,
    S: Send,
    F: Fn(usize, &mut [T], &mut [S]) + Sync + Send,
{
    let band_rows = band_rows.max(1);
    let band_len = (row_len * band_rows).max(1);
    let scratch_len = scratch_len.max(1);
    debug_assert!(scratch.len() >= out.len().div_ceil(band_len) * scratch_len);
    #[cfg(feature = "rayon")]
    {
        if parallel {
            use rayon::prelude::*;
            out.par_chunks_mut(band_len)
                .zip(scratch.par_chunks_mut(scratch_len))
                .enumerate()
                .for_each(|(b, (o, s))| f(b * band_rows, o, s));
            return;
        }
    }
    #[cfg(not(feature = "rayon"))]
    let _ = parallel;
    out.chunks_mut(band_len)
        .zip(scratch.chunks_mut(scratch_len))
        .enumerate()
        .for_each(|(b, (o, s))| f(b * band_rows, o, s));
}

/// As [`for_each_band`] with two outputs of the same layout, banded alike:
/// `f(first_row, band_a, band_b, scratch_band)`. Used to write two masks in one pass.
pub(crate) fn for_each_band_pair<S, F>(
    (out_a, out_b): (&mut [u8], &mut [u8]),
    row_len: usize,
    band_rows: usize,
    scratch: &mut [S],
    scratch_len: usize,
    parallel: bool,
    f: F,
) where
    S: Send,
    F: Fn(usize, &mut [u8], &mut [u8], &mut [S]) + Sync + Send,
{
    let band_rows = band_rows.max(1);
    let band_len = (row_len * band_rows).max(1);
    let scratch_len = scratch_len.max(1);
    debug_assert_eq!(out_a.len(), out_b.len());
    debug_assert!(scratch.len() >= out_a.len().div_ceil(band_len) * scratch_len);
    #[cfg(feature = "rayon")]
    {
        if parallel {
            use rayon::prelude::*;
            out_a
                .par_chunks_mut(band_len)
                .zip(out_b.par_chunks_mut(band_len))
                .zip(scratch.par_chunks_mut(scratch_len))
                .enumerate()
                .for_each(|(b, ((a, o), s))| f(b * band_rows, a, o, s));
            return;
        }
    }
    #[cfg(not(feature = "rayon"))]
    let _ = parallel;
    out_a
        .chunks_mut(band_len)
        .zip(out_b.chunks_mut(band_len))
        .zip(scratch.chunks_mut(scratch_len))
        .enumerate()
        .for_each(|(b, ((a, o), s))| f(b * band_rows, a, o, s));
}

/// Makes `buf` exactly `len` long, reusing its allocation (no allocation when the capacity
/// suffices, e.g. frame after frame of the same size).
pub(crate) fn resize_scratch<T: Clone + Default>(buf: &mut Vec<T>, len: usize) {
    if buf.len() != len {
        buf.clear();
        buf.resize(len, T::default());
    }
}

/// Replicated-border index: clamps `i` into `0..len` (OpenCV `BORDER_REPLICATE`).
#[inline(always)]
pub(crate) fn clamp_index(i: isize, len: usize) -> usize {
    if i < 0 {
        0
    } else if i as usize >= len {
        len - 1
    } else {
        i as usize
    }
}
