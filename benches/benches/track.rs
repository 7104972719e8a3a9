//! Tracking throughput on 1600 × 1200 rendered frames with 3 markers (the paper's
//! nanopositioner) and 5 markers: single-threaded tracking (windowed search, and every frame
//! searched whole) and parallel offline processing of a recorded sequence from disk (PNG
//! decoding included). The paper reports 6.7–24 measurements per second.
//!
//! `cargo bench -p microfid-benches --bench track`

#![allow(missing_docs)] // criterion_group! generates undocumented functions.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use image::GrayImage;
use microfid_detect::{Detector, DetectorConfig};
use microfid_io::{FrameInput, OfflineOptions, track_files};
use microfid_synth::presets::{MultiMarker, Nanopositioner, frame_seed};
use microfid_track::{Tracker, TrackerConfig};

const FRAMES: usize = 8;

fn nanopositioner_frames() -> Vec<GrayImage> {
    let p = Nanopositioner::default();
    (0..FRAMES)
        .map(|i| {
            p.frame(i)
                .and_then(|s| s.render_image())
                .map(|f| f.to_gray8())
        })
        .collect::<Result<_, _>>()
        .unwrap_or_default()
}

fn five_marker_frames() -> Vec<GrayImage> {
    let mm = MultiMarker {
        count: 5,
        side_px: [60.0, 70.0],
        width: 1600,
        height: 1200,
        noise: 3.0,
        blur: 1.0,
        seed: 11,
        ..MultiMarker::default()
    };
    let Ok(base) = mm.scene() else {
        return Vec::new();
    };
    (0..FRAMES)
        .filter_map(|i| {
            let mut s = base.clone();
            s.sensor.seed = frame_seed(mm.seed, i);
            s.render_image().ok().map(|f| f.to_gray8())
        })
        .collect()
}

fn bench_sequence(c: &mut Criterion, name: &str, frames: &[GrayImage]) {
    if frames.is_empty() {
        eprintln!("track bench {name}: no frames rendered");
        return;
    }
    let mut group = c.benchmark_group(format!("track/{name}"));
    group.sample_size(10);
    group.throughput(Throughput::Elements(frames.len() as u64));
    for (label, windowed) in [
        ("single_thread_windowed", true),
        ("single_thread_whole_frame", false),
    ] {
        group.bench_function(label, |b| {
            b.iter(|| {
                let Ok(det) = Detector::new(DetectorConfig::default()) else {
                    return;
                };
                let config = TrackerConfig {
                    windowed,
                    ..TrackerConfig::default()
                };
                let Ok(mut tracker) = Tracker::new(det, config) else {
                    return;
                };
                for f in frames {
                    black_box(tracker.process(f));
                }
            });
        });
    }
    // A recorded sequence on disk, 4× longer so every core gets chunks.
    let dir = std::env::temp_dir().join(format!(
        "microfid-bench-track-{name}-{}",
        std::process::id()
    ));
    if std::fs::create_dir_all(&dir).is_ok() {
        let mut inputs = Vec::new();
        for k in 0..4 * frames.len() {
            let path = dir.join(format!("f{k:04}.png"));
            if frames[k % frames.len()].save(&path).is_ok() {
                inputs.push(FrameInput::new(path));
            }
        }
        group.throughput(Throughput::Elements(inputs.len() as u64));
        for (label, parallel) in [
            ("offline_files_single_thread", false),
            ("offline_files_parallel", true),
        ] {
            group.bench_function(label, |b| {
                b.iter(|| {
                    let options = OfflineOptions {
                        parallel,
                        ..OfflineOptions::default()
                    };
                    let out = track_files(
                        &inputs,
                        || Detector::new(DetectorConfig::default()),
                        options,
                        &|_| {},
                    );
                    black_box(out.map(|o| o.len()).unwrap_or(0))
                });
            });
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    group.finish();
}

fn track_benches(c: &mut Criterion) {
    bench_sequence(c, "3_markers_1600x1200", &nanopositioner_frames());
    bench_sequence(c, "5_markers_1600x1200", &five_marker_frames());
}

criterion_group!(benches, track_benches);
criterion_main!(benches);
