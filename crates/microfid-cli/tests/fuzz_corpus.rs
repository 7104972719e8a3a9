//! Replays the committed seed corpus of every fuzz target (`fuzz/corpus/TARGET/*`) through
//! the same bodies the libFuzzer targets run (`fuzz/src/bodies.rs`), on the stable
//! toolchain: a corpus input that once crashed a target stays a regression test here.
// Test helpers panic on failure: that is how a test fails.
#![allow(clippy::unwrap_used)]

#[path = "../../../fuzz/src/bodies.rs"]
mod bodies;

use std::path::PathBuf;

fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/corpus")
        .join(target);
    let mut out: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            let bytes = std::fs::read(&p).unwrap();
            (p, bytes)
        })
        .collect();
    out.sort();
    assert!(
        out.len() >= 3,
        "{target}: the seed corpus has {} inputs",
        out.len()
    );
    out
}

fn replay(target: &str, body: impl Fn(&[u8])) {
    for (path, bytes) in corpus(target) {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| body(&bytes)));
        assert!(r.is_ok(), "{target}: {} panics", path.display());
    }
}

#[test]
fn detect_image_corpus() {
    replay("detect_image", bodies::detect_image);
}

#[test]
fn frame_stream_corpus() {
    replay("frame_stream", bodies::frame_stream);
}

#[test]
fn json_readers_corpus() {
    replay("json_readers", bodies::json_readers);
}

#[test]
fn codec_corpus() {
    replay("codec", bodies::codec);
}

#[test]
fn units_corpus() {
    replay("units", |d| {
        bodies::units(d, |s| {
            s.parse::<microfid_units::Length>().ok().map(|l| l.value)
        });
    });
}
