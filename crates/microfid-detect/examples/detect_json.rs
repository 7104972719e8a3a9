//! The detector's results on image files at full precision: one JSON line per image
//! (`{"image", "width", "height", "markers": [Detection]}`, every float printed so that it reads
//! back bit-exact, unlike `microfid detect --json`'s 4 decimals). The Python bindings' tests
//! (`python/tests/`) compare the numpy path against it to 1e-9.
//!
//! ```sh
//! cargo run -p microfid-detect --example detect_json -- testdata/golden/*.png
//! ```
//!
//! The default `DetectorConfig`, as `microfid detect` and `microfid.Detector()`; images are
//! read as `microfid detect` reads them.

use std::process::ExitCode;

use microfid_detect::{Detector, DetectorConfig};
use microfid_threshold::{Gray16Scaling, to_gray};

fn main() -> ExitCode {
    let mut detector = match Detector::new(DetectorConfig::default()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("detect_json: {e}");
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
                eprintln!("detect_json: {shown}: {e}");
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
