//! Recorded sequences on all cores: frames are cut into contiguous chunks, each chunk tracked
//! by its own [`Tracker`] (with its own detector) on a rayon worker, and the results put back
//! in frame order. Track events are then recomputed over the whole sequence, so they are the
//! same as a single-threaded run's.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use microfid_threshold::FrameLoader;
use microfid_track::tracker::{EventLog, MarkerDetector, TrackedFrame, Tracker, TrackerConfig};

use crate::error::{IoError, Result};
use crate::sequence::{FrameInput, load_gray_with};

/// What became of one frame of a recorded sequence.
#[derive(Debug)]
#[non_exhaustive]
pub struct FrameOutcome {
    /// Index of the frame in the sequence.
    pub index: usize,
    /// The frame's name.
    pub name: String,
    /// The frame's time, seconds, if known.
    pub time: Option<f64>,
    /// Image width and height, when it could be read.
    pub size: Option<(u32, u32)>,
    /// The tracked frame, or why the frame could not be processed.
    pub result: Result<TrackedFrame>,
    /// Time spent decoding and tracking the frame.
    pub elapsed: Duration,
}

/// How to run a recorded sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OfflineOptions {
    /// Tracker parameters (every chunk starts with a whole-frame search).
    pub tracker: TrackerConfig,
    /// Use all rayon threads (false: one thread, one tracker, in order).
    pub parallel: bool,
    /// Chunks per rayon thread (more balances better, fewer searches whole frames less).
    pub chunks_per_thread: usize,
    /// Shortest chunk, frames: every chunk starts with a whole-frame search, so chunks much
    /// shorter than this would spend their time detecting rather than tracking.
    pub min_chunk_frames: usize,
    /// Bit depth of 16-bit frames; `None`: the effective depth of the first readable frame,
    /// kept for the whole sequence (the rule of [`microfid_threshold::frame`]).
    pub bit_depth: Option<u8>,
}

impl Default for OfflineOptions {
    fn default() -> Self {
        Self {
            tracker: TrackerConfig::default(),
            parallel: true,
            chunks_per_thread: 4,
            min_chunk_frames: 16,
            bit_depth: None,
        }
    }
}

/// Tracks a recorded sequence of image files.
///
/// `make_detector` builds one detector per chunk (it is called from worker threads);
/// `progress` is called after each frame with the number of frames done so far (from any
/// thread). Unreadable frames give an error outcome and do not stop the others.
pub fn track_files<D, E, F>(
    frames: &[FrameInput],
    make_detector: F,
    options: OfflineOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<FrameOutcome>>
where
    D: MarkerDetector,
    E: std::fmt::Display,
    F: Fn() -> std::result::Result<D, E> + Sync,
{
    options.tracker.validate()?;
    let mut loader = FrameLoader::with_optional_bit_depth(options.bit_depth)
        .map_err(crate::sequence::frame_error)?;
    if loader.bit_depth().is_none() {
        // Fix the sequence's 16-bit mapping from its first readable frame before the chunks
        // run in parallel (read errors are reported again where the frame is processed).
        for input in frames {
            // The frame limits apply here too (`read_frame_file`: no unbounded read of a
            // device such as /dev/zero).
            let decoded = crate::sequence::read_frame_file(&input.path)
                .ok()
                .is_some_and(|bytes| {
                    crate::sequence::decode_gray_with(&mut loader, &bytes, &input.name).is_ok()
                });
            if decoded {
                break;
            }
        }
    }
    let loader = &loader;
    let done = AtomicUsize::new(0);
    let chunks = if options.parallel {
        rayon::current_num_threads().max(1) * options.chunks_per_thread.max(1)
    } else {
        1
    };
    let len = frames
        .len()
        .div_ceil(chunks)
        .max(options.min_chunk_frames)
        .max(1);
    let run_chunk = |(c, chunk): (usize, &[FrameInput])| -> Result<Vec<FrameOutcome>> {
        let detector = make_detector().map_err(|e| IoError::Detector(e.to_string()))?;
        let mut tracker = Tracker::new(detector, options.tracker)?;
        let mut loader = loader.clone();
        let mut out = Vec::with_capacity(chunk.len());
        for (k, input) in chunk.iter().enumerate() {
            let start = Instant::now();
            let index = c * len + k;
            let (size, result) = match load_gray_with(&mut loader, &input.path) {
                Ok(img) => (Some(img.dimensions()), Ok(tracker.process(&img))),
                Err(e) => (None, Err(e)),
            };
            out.push(FrameOutcome {
                index,
                name: input.name.clone(),
                time: input.time,
                size,
                result,
                elapsed: start.elapsed(),
            });
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
        }
        Ok(out)
    };
    let parts: Vec<Result<Vec<FrameOutcome>>> = if options.parallel {
        frames.par_chunks(len).enumerate().map(run_chunk).collect()
    } else {
        frames.chunks(len).enumerate().map(run_chunk).collect()
    };
    let mut outcomes = Vec::with_capacity(frames.len());
    for p in parts {
        outcomes.extend(p?);
    }
    renumber(&mut outcomes);
    Ok(outcomes)
}

/// Gives the tracked frames their sequence index and recomputes the track events over the
/// whole sequence (frames that failed count as frames in which nothing was seen).
fn renumber(outcomes: &mut [FrameOutcome]) {
    let mut log = EventLog::default();
    for o in outcomes.iter_mut() {
        let seen: BTreeSet<u16> = match &o.result {
            Ok(t) => t.detections.iter().map(|d| d.id).collect(),
            Err(_) => BTreeSet::new(),
        };
        let events = log.update(o.index, &seen);
        if let Ok(t) = &mut o.result {
            t.index = o.index;
            t.events = events;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use microfid_track::EventKind;
    use microfid_track::testing::{Scripted, detection, frame};

    #[test]
    fn parallel_equals_sequential_and_keeps_order() {
        let dir = std::env::temp_dir().join(format!("microfid-io-offline-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let n = 24;
        let mut inputs = Vec::new();
        for i in 0..n {
            let p = dir.join(format!("f{i:03}.png"));
            frame(i).save(&p).unwrap();
            inputs.push(FrameInput::new(&p));
        }
        inputs.insert(5, FrameInput::new(dir.join("missing.png")));
        let scenes: Vec<Vec<_>> = (0..n)
            .map(|i| {
                let mut s = vec![detection(1, 40.0 + i as f64, 100.0, 30.0)];
                if i % 7 != 3 {
                    s.push(detection(2, 200.0, 150.0, 30.0));
                }
                s
            })
            .collect();
        let make = || {
            Ok::<_, String>(Scripted {
                scenes: scenes.clone(),
                calls: vec![],
            })
        };
        let count = AtomicUsize::new(0);
        let progress = |k: usize| {
            count.fetch_max(k, Ordering::Relaxed);
        };
        // Chunks of 4 frames, so that the 25 frames span several chunks and threads.
        let par_opts = OfflineOptions {
            min_chunk_frames: 4,
            chunks_per_thread: 8,
            ..Default::default()
        };
        let par = track_files(&inputs, make, par_opts, &progress).unwrap();
        let seq_opts = OfflineOptions {
            parallel: false,
            ..Default::default()
        };
        let seq = track_files(&inputs, make, seq_opts, &|_| {}).unwrap();
        assert_eq!(count.load(Ordering::Relaxed), n + 1);
        assert_eq!(par.len(), n + 1);
        assert!(matches!(par[5].result, Err(IoError::Io { .. })));
        for (i, (p, s)) in par.iter().zip(&seq).enumerate() {
            assert_eq!(p.index, i);
            assert_eq!(p.name, s.name);
            match (&p.result, &s.result) {
                (Ok(a), Ok(b)) => {
                    assert_eq!(a.detections, b.detections);
                    assert_eq!(a.events, b.events);
                }
                (Err(_), Err(_)) => {}
                _ => panic!("frame {i} differs"),
            }
        }
        // Marker 2 is missing in scene 3 (frame 3) and reacquired in frame 4.
        let ev = &par[4].result.as_ref().unwrap().events;
        assert_eq!(ev[0].kind, EventKind::Reacquired { missed_frames: 1 });
        // The unreadable frame 5 drops both markers; frame 6 reacquires them.
        assert_eq!(par[6].result.as_ref().unwrap().events.len(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
