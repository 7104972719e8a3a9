//! Frames piped as one byte stream: concatenated binary PNM (`P5` PGM, `P6` PPM, `P7` PAM)
//! and/or PNG files.
//!
//! A camera program can write frames to `microfid monitor -` one after the other, with no
//! framing of its own: the reader finds each frame's end from the format itself — a PNM
//! header gives its width, height, depth and sample size, a PNG ends with its `IEND` chunk.
//! (`P7` matters in practice: the `image` crate writes a `.pgm` file as a PAM.) Whitespace
//! between frames is skipped. The end of the stream at a frame boundary ends the sequence;
//! the end of the stream inside a frame is an error.
//!
//! After a framing error (a corrupt header, foreign bytes between frames),
//! [`FrameStreamReader::recover`] skips forward to the next frame that can be cut out whole,
//! so one bad frame does not end a live stream.

use std::io::{BufRead, ErrorKind};

use crate::error::{IoError, Result};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// The format of one frame in a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamFormat {
    /// Binary PGM (`P5`), 8 or 16 bits per sample.
    Pgm,
    /// Binary PPM (`P6`), 8 or 16 bits per sample (converted to gray when decoded).
    Ppm,
    /// PAM (`P7`), any depth, 8 or 16 bits per sample.
    Pam,
    /// PNG.
    Png,
}

/// One frame's encoded bytes, cut from a stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawFrame {
    /// Byte offset of the frame's first byte from the start of the stream.
    pub offset: u64,
    /// The frame's format.
    pub format: StreamFormat,
    /// The complete encoded frame (header included), ready for an image decoder.
    pub bytes: Vec<u8>,
}

/// Cuts a byte stream of concatenated PGM/PNG frames into frames.
#[derive(Debug)]
pub struct FrameStreamReader<R> {
    inner: R,
    offset: u64,
    /// Largest frame accepted, bytes: a guard against a corrupt header asking for gigabytes.
    max_frame_bytes: usize,
}

impl<R: BufRead> FrameStreamReader<R> {
    /// Wraps a buffered reader (e.g. `stdin().lock()`). Frames larger than
    /// [`MAX_FRAME_FILE_BYTES`](crate::sequence::MAX_FRAME_FILE_BYTES) (256 MiB), or whose
    /// header claims more than [`MAX_FRAME_PIXELS`](crate::sequence::MAX_FRAME_PIXELS)
    /// pixels, are rejected as corrupt before their raster is read.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            offset: 0,
            max_frame_bytes: usize::try_from(crate::sequence::MAX_FRAME_FILE_BYTES)
                .unwrap_or(usize::MAX),
        }
    }

    /// Reads the next frame; `Ok(None)` at the end of the stream.
    pub fn next_frame(&mut self) -> Result<Option<RawFrame>> {
        // Skip whitespace between frames.
        loop {
            let buf = self.fill()?;
            let Some(&first) = buf.first() else {
                return Ok(None);
            };
            if first.is_ascii_whitespace() {
                self.inner.consume(1);
                self.offset += 1;
            } else {
                break;
            }
        }
        let start = self.offset;
        let mut bytes = Vec::new();
        let first = self.fill()?.first().copied().unwrap_or(0);
        let format = match first {
            b'P' => self.read_pnm(&mut bytes, start)?,
            0x89 => {
                self.read_png(&mut bytes, start)?;
                StreamFormat::Png
            }
            other => {
                return Err(IoError::Stream {
                    offset: start,
                    message: format!("byte 0x{other:02x} starts neither a PGM (P5) nor a PNG"),
                });
            }
        };
        Ok(Some(RawFrame {
            offset: start,
            format,
            bytes,
        }))
    }

    /// Byte offset of the next unread byte from the start of the stream.
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// Resynchronises after an error of [`next_frame`](Self::next_frame): skips at least one
    /// byte, then forward to the next byte that can start a frame (`P` or PNG's `0x89`), and
    /// returns the first frame that can be cut out whole from there; candidates that turn out
    /// not to be frames are skipped silently (the returned frame's `offset` tells how much
    /// was skipped). `Ok(None)` at the end of the stream; an I/O error of the underlying
    /// reader is returned.
    ///
    /// A false candidate inside foreign bytes (e.g. `P5 20 20 255` by chance) may swallow the
    /// bytes its header claims; real frames after it are found again.
    pub fn recover(&mut self) -> Result<Option<RawFrame>> {
        loop {
            if !self.skip_to_candidate()? {
                return Ok(None);
            }
            match self.next_frame() {
                Ok(frame) => return Ok(frame),
                Err(_) => continue, // Not a frame after all: keep looking.
            }
        }
    }

    /// Consumes one byte, then every byte up to the next `P` or `0x89`; false at the end.
    fn skip_to_candidate(&mut self) -> Result<bool> {
        let mut first = true;
        loop {
            let buf = self.fill()?;
            if buf.is_empty() {
                return Ok(false);
            }
            let skip = if first { 1 } else { 0 };
            first = false;
            let at = buf[skip.min(buf.len())..]
                .iter()
                .position(|&b| b == b'P' || b == 0x89);
            match at {
                Some(k) => {
                    self.inner.consume(skip + k);
                    self.offset += (skip + k) as u64;
                    return Ok(true);
                }
                None => {
                    let n = buf.len();
                    self.inner.consume(n);
                    self.offset += n as u64;
                }
            }
        }
    }

    fn fill(&mut self) -> Result<&[u8]> {
        loop {
            match self.inner.fill_buf() {
                Ok(_) => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(IoError::Stream {
                        offset: self.offset,
                        message: e.to_string(),
                    });
                }
            }
        }
        // The data is buffered now; this second call does not read.
        let offset = self.offset;
        self.inner.fill_buf().map_err(|e| IoError::Stream {
            offset,
            message: e.to_string(),
        })
    }

    fn read_byte(&mut self, start: u64) -> Result<u8> {
        let b = self
            .fill()?
            .first()
            .copied()
            .ok_or_else(|| truncated(start))?;
        self.inner.consume(1);
        self.offset += 1;
        Ok(b)
    }

    fn read_exact_into(&mut self, out: &mut Vec<u8>, n: usize, start: u64) -> Result<()> {
        if out.len().saturating_add(n) > self.max_frame_bytes {
            return Err(IoError::Stream {
                offset: start,
                message: format!("frame larger than {} bytes", self.max_frame_bytes),
            });
        }
        let mut left = n;
        while left > 0 {
            let buf = self.fill()?;
            if buf.is_empty() {
                return Err(truncated(start));
            }
            let k = buf.len().min(left);
            out.extend_from_slice(&buf[..k]);
            self.inner.consume(k);
            self.offset += k as u64;
            left -= k;
        }
        Ok(())
    }

    /// Reads a P5 header token (skipping whitespace and `#` comments) into `out`.
    fn pgm_token(&mut self, out: &mut Vec<u8>, start: u64) -> Result<u64> {
        let mut b = self.read_byte(start)?;
        out.push(b);
        loop {
            if b == b'#' {
                while b != b'\n' && b != b'\r' {
                    b = self.read_byte(start)?;
                    out.push(b);
                }
            } else if b.is_ascii_whitespace() {
            } else {
                break;
            }
            b = self.read_byte(start)?;
            out.push(b);
        }
        let mut value: u64 = 0;
        let mut digits = 0;
        while b.is_ascii_digit() {
            value = value.saturating_mul(10).saturating_add(u64::from(b - b'0'));
            digits += 1;
            if digits > 12 {
                return Err(bad_pgm(start, "number too long"));
            }
            b = self.read_byte(start)?;
            out.push(b);
        }
        if digits == 0 || !b.is_ascii_whitespace() {
            return Err(bad_pgm(start, "malformed header"));
        }
        Ok(value)
    }

    /// Reads a binary PNM frame (`P5`, `P6` or `P7`) into `out`.
    fn read_pnm(&mut self, out: &mut Vec<u8>, start: u64) -> Result<StreamFormat> {
        let p = self.read_byte(start)?;
        let kind = self.read_byte(start)?;
        out.extend_from_slice(&[p, kind]);
        let (format, width, height, depth, maxval) = match kind {
            b'5' | b'6' => {
                // Each token ends with exactly one whitespace byte, consumed by `pgm_token`;
                // after the maximum value that byte is the single separator before the raster.
                let width = self.pgm_token(out, start)?;
                let height = self.pgm_token(out, start)?;
                let maxval = self.pgm_token(out, start)?;
                if kind == b'5' {
                    (StreamFormat::Pgm, width, height, 1, maxval)
                } else {
                    (StreamFormat::Ppm, width, height, 3, maxval)
                }
            }
            b'7' => {
                let (w, h, d, m) = self.pam_header(out, start)?;
                (StreamFormat::Pam, w, h, d, m)
            }
            _ => {
                return Err(bad_pgm(
                    start,
                    "only binary PNM (P5, P6, P7) frames can be streamed (not plain-text P1-P4)",
                ));
            }
        };
        if width == 0 || height == 0 || depth == 0 || depth > 4 || maxval == 0 || maxval > 65535 {
            return Err(bad_pgm(start, "bad width, height, depth or maximum value"));
        }
        if width.saturating_mul(height) > crate::sequence::MAX_FRAME_PIXELS {
            return Err(bad_pgm(
                start,
                &format!(
                    "{width} × {height} is larger than the largest frame ({} pixels)",
                    crate::sequence::MAX_FRAME_PIXELS
                ),
            ));
        }
        let sample = if maxval < 256 { 1 } else { 2 };
        let size = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(depth))
            .and_then(|n| n.checked_mul(sample))
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| bad_pgm(start, "image too large"))?;
        self.read_exact_into(out, size, start)?;
        Ok(format)
    }

    /// Reads a PAM header after `P7` (lines `KEY value` up to `ENDHDR`, `#` comments) into
    /// `out`: (width, height, depth, maxval).
    fn pam_header(&mut self, out: &mut Vec<u8>, start: u64) -> Result<(u64, u64, u64, u64)> {
        const MAX_HEADER: usize = 4096;
        let (mut w, mut h, mut d, mut m) = (None, None, None, None);
        let mut line = Vec::new();
        loop {
            let b = self.read_byte(start)?;
            out.push(b);
            if out.len() > MAX_HEADER {
                return Err(bad_pgm(start, "PAM header too long"));
            }
            if b != b'\n' {
                line.push(b);
                continue;
            }
            let text = String::from_utf8_lossy(&line).into_owned();
            line.clear();
            let text = text.trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let mut it = text.split_ascii_whitespace();
            let key = it.next().unwrap_or("");
            let value = it.next().and_then(|v| v.parse::<u64>().ok());
            match key {
                "ENDHDR" => break,
                "WIDTH" => w = value,
                "HEIGHT" => h = value,
                "DEPTH" => d = value,
                "MAXVAL" => m = value,
                "TUPLTYPE" => {}
                _ => return Err(bad_pgm(start, "unknown PAM header line")),
            }
        }
        match (w, h, d, m) {
            (Some(w), Some(h), Some(d), Some(m)) => Ok((w, h, d, m)),
            _ => Err(bad_pgm(
                start,
                "PAM header lacks WIDTH, HEIGHT, DEPTH or MAXVAL",
            )),
        }
    }

    fn read_png(&mut self, out: &mut Vec<u8>, start: u64) -> Result<()> {
        self.read_exact_into(out, 8, start)?;
        if out[..8] != PNG_SIGNATURE {
            return Err(IoError::Stream {
                offset: start,
                message: "bad PNG signature".into(),
            });
        }
        loop {
            let at = out.len();
            self.read_exact_into(out, 8, start)?;
            let len = u32::from_be_bytes([out[at], out[at + 1], out[at + 2], out[at + 3]]);
            let kind = [out[at + 4], out[at + 5], out[at + 6], out[at + 7]];
            let len = usize::try_from(len).map_err(|_| truncated(start))?;
            self.read_exact_into(out, len.saturating_add(4), start)?;
            if &kind == b"IEND" {
                return Ok(());
            }
        }
    }
}

impl<R: BufRead> Iterator for FrameStreamReader<R> {
    type Item = Result<RawFrame>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_frame().transpose()
    }
}

fn truncated(start: u64) -> IoError {
    IoError::Stream {
        offset: start,
        message: "stream ended inside a frame".into(),
    }
}

fn bad_pgm(start: u64, message: &str) -> IoError {
    IoError::Stream {
        offset: start,
        message: format!("PNM: {message}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, ImageFormat, Luma};
    use std::io::Cursor;

    fn png_bytes(img: &GrayImage) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Png).unwrap();
        out.into_inner()
    }

    fn pgm_bytes(img: &GrayImage, comment: bool) -> Vec<u8> {
        let mut out = if comment {
            format!(
                "P5\n# made by a test\n{} {}\n255\n",
                img.width(),
                img.height()
            )
            .into_bytes()
        } else {
            format!("P5 {} {} 255\n", img.width(), img.height()).into_bytes()
        };
        out.extend_from_slice(img.as_raw());
        out
    }

    #[test]
    fn splits_mixed_pgm_and_png_frames() {
        let a = GrayImage::from_fn(7, 5, |x, y| Luma([(x * 30 + y) as u8]));
        // A raster that starts with whitespace-valued bytes must not confuse the reader.
        let b = GrayImage::from_fn(4, 3, |x, _| Luma([if x == 0 { b'\n' } else { 200 }]));
        let mut stream = pgm_bytes(&a, true);
        stream.extend(png_bytes(&b));
        stream.push(b'\n');
        stream.extend(pgm_bytes(&b, false));
        let frames: Vec<_> = FrameStreamReader::new(Cursor::new(stream))
            .collect::<Result<Vec<_>>>()
            .unwrap();
        assert_eq!(frames.len(), 3);
        assert_eq!(frames[0].format, StreamFormat::Pgm);
        assert_eq!(frames[1].format, StreamFormat::Png);
        let decoded: Vec<GrayImage> = frames
            .iter()
            .map(|f| image::load_from_memory(&f.bytes).unwrap().to_luma8())
            .collect();
        assert_eq!(decoded[0], a);
        assert_eq!(decoded[1], b);
        assert_eq!(decoded[2], b);
        assert_eq!(frames[1].offset, pgm_bytes(&a, true).len() as u64);
    }

    /// What `image` writes for `frame.save("x.pgm")`: a PAM (`P7`) file.
    fn pam_bytes(img: &GrayImage) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Pnm).unwrap();
        out.into_inner()
    }

    #[test]
    fn pam_and_ppm_frames_as_written_by_the_image_crate() {
        let a = GrayImage::from_fn(9, 4, |x, y| Luma([(x * 20 + y * 3) as u8]));
        let pam = pam_bytes(&a);
        assert!(
            pam.starts_with(b"P7"),
            "the image crate writes PAM for .pgm"
        );
        let rgb = image::RgbImage::from_fn(3, 2, |x, _| image::Rgb([x as u8 * 50, 10, 200]));
        let mut ppm = b"P6\n3 2\n255\n".to_vec();
        ppm.extend_from_slice(rgb.as_raw());
        let mut stream = pam.clone();
        stream.extend(&ppm);
        stream.extend(&pam);
        let frames: Vec<_> = FrameStreamReader::new(Cursor::new(stream))
            .collect::<Result<Vec<_>>>()
            .unwrap();
        let formats: Vec<_> = frames.iter().map(|f| f.format).collect();
        assert_eq!(
            formats,
            vec![StreamFormat::Pam, StreamFormat::Ppm, StreamFormat::Pam]
        );
        assert_eq!(frames[0].bytes, pam);
        assert_eq!(frames[1].bytes, ppm);
        let decoded = image::load_from_memory(&frames[2].bytes)
            .unwrap()
            .to_luma8();
        assert_eq!(decoded, a);
        let rgb_back = image::load_from_memory(&frames[1].bytes).unwrap().to_rgb8();
        assert_eq!(rgb_back, rgb);
    }

    #[test]
    fn recover_skips_foreign_bytes_and_corrupt_headers() {
        let a = GrayImage::from_fn(8, 6, |x, y| Luma([(x * 7 + y * 11) as u8]));
        let b = GrayImage::from_fn(5, 5, |x, _| Luma([x as u8 * 40]));
        let mut stream = pgm_bytes(&a, false);
        let garbage_at = stream.len() as u64;
        // Foreign bytes with false frame starts ('P' not followed by a PNM header, a PNG
        // signature followed by a chunk length too large to be real).
        stream.extend_from_slice(b"junk P9 PP5x \x89PNG\r\n\x1a\nnot really");
        let png_at = stream.len() as u64;
        stream.extend(png_bytes(&b));
        stream.extend(pam_bytes(&a));
        let mut r = FrameStreamReader::new(Cursor::new(stream));
        assert_eq!(r.next_frame().unwrap().unwrap().format, StreamFormat::Pgm);
        let err = r.next_frame().unwrap_err();
        assert!(
            matches!(err, IoError::Stream { offset, .. } if offset == garbage_at),
            "{err}"
        );
        let f = r.recover().unwrap().unwrap();
        assert_eq!((f.format, f.offset), (StreamFormat::Png, png_at));
        assert_eq!(image::load_from_memory(&f.bytes).unwrap().to_luma8(), b);
        assert_eq!(r.next_frame().unwrap().unwrap().format, StreamFormat::Pam);
        assert!(r.next_frame().unwrap().is_none());
        assert!(r.recover().unwrap().is_none(), "nothing left to recover");
        // A frame truncated by the end of the stream: nothing to recover.
        let mut t = pgm_bytes(&a, true);
        t.truncate(t.len() - 1);
        let mut r = FrameStreamReader::new(Cursor::new(t));
        assert!(r.next_frame().is_err());
        assert!(r.recover().unwrap().is_none());
    }

    #[test]
    fn truncated_and_foreign_streams_are_errors() {
        let a = GrayImage::new(6, 6);
        let mut s = pgm_bytes(&a, false);
        s.truncate(s.len() - 3);
        let mut r = FrameStreamReader::new(Cursor::new(s));
        assert!(matches!(r.next_frame(), Err(IoError::Stream { .. })));
        let mut r = FrameStreamReader::new(Cursor::new(b"GIF89a".to_vec()));
        assert!(r.next_frame().is_err());
        let mut r = FrameStreamReader::new(Cursor::new(b"P2 3 3 255\n".to_vec()));
        assert!(r.next_frame().is_err());
        let mut png = png_bytes(&a);
        png.truncate(png.len() - 5);
        let mut r = FrameStreamReader::new(Cursor::new(png));
        assert!(r.next_frame().is_err());
        let mut r = FrameStreamReader::new(Cursor::new(b"  \n".to_vec()));
        assert!(r.next_frame().unwrap().is_none());
    }
}
