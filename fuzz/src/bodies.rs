//! What each fuzz target does with one input. Each body must never panic, hang or allocate
//! without bound on any input; the properties it checks are stated where it checks them.
//! Shared by the libFuzzer targets (`fuzz/fuzz_targets/*.rs`) and the stable replay test
//! (`crates/microfid-cli/tests/fuzz_corpus.rs`), which includes this file by path.
#![allow(dead_code)]

use std::io::Cursor;

use microfid_detect::{Detector, DetectorConfig};
use microfid_io::FrameStreamReader;
use microfid_io::sequence::decode_gray;

/// Frames larger than this (pixels) are decoded but not detected, to keep the fuzzer fast.
const MAX_FUZZ_PIXELS: u32 = 1 << 20;

/// Image bytes → decode (with the frame limits) → detect.
pub fn detect_image(data: &[u8]) {
    let Ok(img) = decode_gray(data, "fuzz") else {
        return;
    };
    if img.width().saturating_mul(img.height()) > MAX_FUZZ_PIXELS {
        return;
    }
    if let Ok(mut d) = Detector::new(DetectorConfig {
        parallel: false,
        ..DetectorConfig::default()
    }) {
        for m in d.detect(&img) {
            assert!(m.id <= microfid_codec::MAX_ID, "decoded an ID out of range");
        }
    }
}

/// The stdin frame stream parser: cut frames, recover after errors, decode what was cut.
pub fn frame_stream(data: &[u8]) {
    let mut r = FrameStreamReader::new(Cursor::new(data));
    let mut last = 0;
    for _ in 0..256 {
        let frame = match r.next_frame() {
            Ok(Some(f)) => Some(f),
            Ok(None) => break,
            Err(_) => match r.recover() {
                Ok(Some(f)) => Some(f),
                _ => break,
            },
        };
        // Progress: the reader never goes back.
        assert!(r.offset() >= last, "stream offset went back");
        last = r.offset();
        if let Some(f) = frame {
            assert!(f.bytes.len() as u64 <= microfid_io::sequence::MAX_FRAME_FILE_BYTES);
            let _ = decode_gray(&f.bytes, "fuzz");
        }
    }
}

/// The JSON (and CSV) readers: calibration files, detector configuration, marker layouts,
/// timestamp sidecars.
pub fn json_readers(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = microfid_calib::Calibration::from_json_str(text) {
        // What the reader accepts is a usable camera.
        assert!(c.validate().is_ok());
        assert!(c.camera().is_ok());
    }
    if let Ok(cfg) = serde_json::from_str::<DetectorConfig>(text) {
        let _ = Detector::new(cfg);
    }
    let _ = microfid_artwork::Layout::from_json_str(text);
    if let Ok(t) = microfid_io::Timestamps::parse_json(text) {
        let _ = t.lookup(0, "a.png");
    }
    let _ = microfid_io::Timestamps::parse_csv(text);
}

/// The codec: 36 cells from the input's bits decode or fail cleanly; an ID encodes and
/// decodes back.
pub fn codec(data: &[u8]) {
    let bit = |k: usize| data.get(k / 8).is_some_and(|b| (b >> (k % 8)) & 1 == 1);
    let mut cells = [[false; 6]; 6];
    for (r, row) in cells.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            *cell = bit(r * 6 + c);
        }
    }
    let tolerance = data.get(5).map_or(0, |b| b % 5);
    let options = microfid_codec::DecodeOptions {
        polarity: None,
        max_border_errors: tolerance,
    };
    if let Ok(d) = microfid_codec::decode(&cells, &options) {
        assert!(d.id <= microfid_codec::MAX_ID);
    }
    if let (Some(&a), Some(&b)) = (data.get(6), data.get(7)) {
        let id = u16::from_le_bytes([a, b]);
        match microfid_codec::encode(id) {
            Ok(grid) => {
                assert!(id <= microfid_codec::MAX_ID, "encoded an ID out of range");
                assert_eq!(microfid_codec::decode_grid(&grid).ok(), Some(id));
            }
            Err(_) => assert!(id > microfid_codec::MAX_ID),
        }
    }
}

/// The command line's length parser: accepted lengths are finite and positive.
pub fn units(data: &[u8], parse: impl Fn(&str) -> Option<f64>) {
    if let Ok(text) = std::str::from_utf8(data)
        && let Some(v) = parse(text)
    {
        assert!(
            v.is_finite() && v > 0.0,
            "accepted the length {v} from {text:?}"
        );
    }
}
