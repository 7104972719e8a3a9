//! Renders the nanopositioner scene and a few others, printing the time per frame.
//!
//! `cargo run --release -p microfid-synth --example synth_timing [OUT_DIR]`

use std::time::Instant;

use microfid_synth::presets::{ChessboardViews, Clutter, MultiMarker, Nanopositioner};
use microfid_synth::{Result, Scene};

fn time(name: &str, scene: &Scene, out: Option<&str>) -> Result<()> {
    let start = Instant::now();
    let frame = scene.render()?;
    let ms = start.elapsed().as_secs_f64() * 1e3;
    println!(
        "{name:>16}: {} x {} px in {ms:7.1} ms",
        scene.camera.width, scene.camera.height
    );
    if let Some(dir) = out {
        let path = format!("{dir}/{name}.png");
        if let Err(e) = frame.image.to_gray8().save(&path) {
            eprintln!("cannot write {path}: {e}");
        }
    }
    Ok(())
}

fn main() -> Result<()> {
    let out = std::env::args().nth(1);
    let out = out.as_deref();
    let nano = Nanopositioner::default();
    for i in 0..3 {
        time(&format!("nanopositioner{i}"), &nano.frame(i * 5)?, out)?;
    }
    if let Some(dir) = out {
        // The documentation picture: frame 10 cropped to the three markers.
        let frame = nano.frame(10)?.render()?;
        let crop =
            image::imageops::crop_imm(&frame.image.to_gray8(), 520, 340, 560, 480).to_image();
        let path = format!("{dir}/synth-nanopositioner.png");
        if let Err(e) = crop.save(&path) {
            eprintln!("cannot write {path}: {e}");
        }
    }
    time(
        "single_marker",
        &Scene::single_marker(20, 60.0, 30.0, 15.0, 0.8, 2.0, 1)?,
        out,
    )?;
    time("multi_marker", &MultiMarker::default().scene()?, out)?;
    time("clutter", &Clutter::default().scene()?, out)?;
    let views = ChessboardViews::default().scenes()?;
    time("chessboard", &views[0], out)?;
    Ok(())
}
