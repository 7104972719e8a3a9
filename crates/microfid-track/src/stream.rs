//! Frames piped as one byte stream: concatenated binary PGM (`P5`) and/or PNG files.
//!
//! A camera program can write frames to `microfid monitor -` one after the other, with no
//! framing of its own: the reader finds each frame's end from the format itself — a PGM's
//! header gives its width, height and sample depth, a PNG ends with its `IEND` chunk.
//! Whitespace between frames is skipped. The end of the stream at a frame boundary ends the
//! sequence; the end of the stream inside a frame is an error.

use std::io::{BufRead, ErrorKind};

use crate::error::{Result, TrackError};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];

/// The format of one frame in a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamFormat {
    /// Binary PGM (`P5`), 8 or 16 bits per sample.
    Pgm,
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
    /// Wraps a buffered reader (e.g. `stdin().lock()`). Frames larger than 512 MiB are
    /// rejected as corrupt.
    pub fn new(inner: R) -> Self {
        Self { inner, offset: 0, max_frame_bytes: 512 << 20 }
    }

    /// Reads the next frame; `Ok(None)` at the end of the stream.
    pub fn next_frame(&mut self) -> Result<Option<RawFrame>> {
        // Skip whitespace between frames.
        loop {
            let buf = self.fill()?;
            let Some(&first) = buf.first() else { return Ok(None) };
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
            b'P' => {
                self.read_pgm(&mut bytes, start)?;
                StreamFormat::Pgm
            }
            0x89 => {
                self.read_png(&mut bytes, start)?;
                StreamFormat::Png
            }
            other => {
                return Err(TrackError::Stream {
                    offset: start,
                    message: format!("byte 0x{other:02x} starts neither a PGM (P5) nor a PNG"),
                });
            }
        };
        Ok(Some(RawFrame { offset: start, format, bytes }))
    }

    fn fill(&mut self) -> Result<&[u8]> {
        loop {
            match self.inner.fill_buf() {
                Ok(_) => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(TrackError::Stream { offset: self.offset, message: e.to_string() });
                }
            }
        }
        // The data is buffered now; this second call does not read.
        let offset = self.offset;
        self.inner
            .fill_buf()
            .map_err(|e| TrackError::Stream { offset, message: e.to_string() })
    }

    fn read_byte(&mut self, start: u64) -> Result<u8> {
        let b = self.fill()?.first().copied().ok_or_else(|| truncated(start))?;
        self.inner.consume(1);
        self.offset += 1;
        Ok(b)
    }

    fn read_exact_into(&mut self, out: &mut Vec<u8>, n: usize, start: u64) -> Result<()> {
        if out.len().saturating_add(n) > self.max_frame_bytes {
            return Err(TrackError::Stream {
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

    fn read_pgm(&mut self, out: &mut Vec<u8>, start: u64) -> Result<()> {
        let p = self.read_byte(start)?;
        let five = self.read_byte(start)?;
        out.extend_from_slice(&[p, five]);
        if five != b'5' {
            return Err(bad_pgm(start, "only binary PGM (P5) frames can be streamed"));
        }
        // Each token ends with exactly one whitespace byte, consumed by `pgm_token`; after the
        // maximum value that byte is the single separator before the raster.
        let width = self.pgm_token(out, start)?;
        let height = self.pgm_token(out, start)?;
        let maxval = self.pgm_token(out, start)?;
        if width == 0 || height == 0 || maxval == 0 || maxval > 65535 {
            return Err(bad_pgm(start, "bad width, height or maximum value"));
        }
        let depth = if maxval < 256 { 1 } else { 2 };
        let size = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(depth))
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| bad_pgm(start, "image too large"))?;
        self.read_exact_into(out, size, start)
    }

    fn read_png(&mut self, out: &mut Vec<u8>, start: u64) -> Result<()> {
        self.read_exact_into(out, 8, start)?;
        if out[..8] != PNG_SIGNATURE {
            return Err(TrackError::Stream { offset: start, message: "bad PNG signature".into() });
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

fn truncated(start: u64) -> TrackError {
    TrackError::Stream { offset: start, message: "stream ended inside a frame".into() }
}

fn bad_pgm(start: u64, message: &str) -> TrackError {
    TrackError::Stream { offset: start, message: format!("PGM: {message}") }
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
            format!("P5\n# made by a test\n{} {}\n255\n", img.width(), img.height()).into_bytes()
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

    #[test]
    fn truncated_and_foreign_streams_are_errors() {
        let a = GrayImage::new(6, 6);
        let mut s = pgm_bytes(&a, false);
        s.truncate(s.len() - 3);
        let mut r = FrameStreamReader::new(Cursor::new(s));
        assert!(matches!(r.next_frame(), Err(TrackError::Stream { .. })));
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
