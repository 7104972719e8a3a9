//! Runs [`find_chessboard`] on images and prints the result (set `MICROFID_CB_DEBUG=1` for
//! per-scale diagnostics).
//!
//! ```text
//! cargo run -p microfid-calib --example chessboard_find -- COLS ROWS IMAGE...
//! ```

use microfid_calib::{ChessboardConfig, ChessboardSpec, find_chessboard};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: chessboard_find COLS ROWS IMAGE...".into());
    }
    let spec = ChessboardSpec::new(args[1].parse()?, args[2].parse()?, 1.0)?;
    for path in &args[3..] {
        let img = image::open(path)?.to_luma8();
        let t = std::time::Instant::now();
        match find_chessboard(&img, &spec, &ChessboardConfig::default()) {
            Ok(c) => println!(
                "{path}: found, first corner ({:.2}, {:.2}) [{:.1} ms]",
                c[0].x,
                c[0].y,
                t.elapsed().as_secs_f64() * 1e3
            ),
            Err(e) => println!("{path}: {e} [{:.1} ms]", t.elapsed().as_secs_f64() * 1e3),
        }
    }
    Ok(())
}
