//! `microfid-python-reference IMAGE...`: the Rust detector's results on image files at full
//! precision, one JSON line per image (`{"image", "width", "height", "markers": [Detection]}`,
//! every float printed so that it reads back bit-exact), for `python/tests/` to compare the
//! numpy path against. The default `DetectorConfig`, as `microfid detect` and
//! `microfid.Detector()`; images are read as `microfid detect` reads them (8-bit frames are
//! what the tests use, so the 16-bit scaling does not matter here).

use std::process::ExitCode;

use microfid_detect::{Detector, DetectorConfig};
use microfid_threshold::{Gray16Scaling, to_gray};

fn main() -> ExitCode {
    let mut detector = match Detector::new(DetectorConfig::default()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("microfid-python-reference: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut failed = false;
    for path in std::env::args_os().skip(1) {
        let shown = path.to_string_lossy().into_owned();
        let gray = image::open(&path)
            .map_err(|e| e.to_string())
            .and_then(|img| to_gray(&img, Gray16Scaling::MinMax).map_err(|e| e.to_string()));
        match gray {
            Ok(gray) => {
                let markers = detector.detect(&gray);
                let line = serde_json::json!({
                    "image": shown,
                    "width": gray.width(),
                    "height": gray.height(),
                    "markers": markers,
                });
                println!("{line}");
            }
            Err(e) => {
                eprintln!("microfid-python-reference: {shown}: {e}");
                failed = true;
            }
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
