//! Tracks: each marker ID followed from frame to frame, searched near where it was last.
//!
//! The [`Tracker`] predicts every visible marker's box in the next frame (last corners moved by
//! the last centre velocity, grown by a margin), runs the detector only inside those boxes, and
//! falls back to the whole frame when an expected marker is not found there, when a confirmed
//! marker is lost, or every `full_frame_interval` frames (to pick up newcomers). A recently lost
//! marker's last box is searched too, so a marker seen only once is still reacquired where it
//! was. It reports when markers
//! are first acquired, dropped and reacquired.

use std::collections::{BTreeMap, BTreeSet};

use image::GrayImage;
use microfid_detect::{Detection, Region};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrackError};

/// What the tracker needs from a marker detector. Implemented for
/// [`microfid_detect::Detector`]; tests use scripted detectors.
pub trait MarkerDetector {
    /// Every marker in the whole image.
    fn detect_full(&mut self, image: &GrayImage) -> Vec<Detection>;
    /// Markers inside `region` only, with coordinates in the full image.
    fn detect_region(&mut self, image: &GrayImage, region: Region) -> Vec<Detection>;
}

impl MarkerDetector for microfid_detect::Detector {
    fn detect_full(&mut self, image: &GrayImage) -> Vec<Detection> {
        self.detect(image)
    }

    fn detect_region(&mut self, image: &GrayImage, region: Region) -> Vec<Detection> {
        self.detect_in_region(image, region)
    }
}

impl<D: MarkerDetector + ?Sized> MarkerDetector for &mut D {
    fn detect_full(&mut self, image: &GrayImage) -> Vec<Detection> {
        (**self).detect_full(image)
    }

    fn detect_region(&mut self, image: &GrayImage, region: Region) -> Vec<Detection> {
        (**self).detect_region(image, region)
    }
}

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackerConfig {
    /// Search margin around a predicted marker box, as a fraction of the marker's side.
    pub margin_factor: f64,
    /// Smallest search margin, pixels.
    pub min_margin_px: f64,
    /// Search the whole frame at least every this many frames (to find new markers); 0 means
    /// only when a marker is missing.
    pub full_frame_interval: usize,
    /// While a marker is lost, search the whole frame every this many frames (1 = every frame).
    pub reacquire_interval: usize,
    /// Use the windowed search at all (false: every frame is searched whole).
    pub windowed: bool,
    /// Detections less confident than this (the detector's `confidence`, 0..1) are ignored:
    /// marginal reads are where false IDs come from.
    pub min_confidence: f64,
    /// A lost marker triggers whole-frame searches (every `reacquire_interval` frames) only if
    /// it was seen in at least this many frames (so a one-off false detection does not) …
    pub confirm_hits: usize,
    /// … and only for this many frames after it was lost; then only the periodic
    /// `full_frame_interval` search looks for it.
    pub reacquire_window: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            margin_factor: 0.75,
            min_margin_px: 12.0,
            full_frame_interval: 30,
            reacquire_interval: 1,
            windowed: true,
            min_confidence: 0.3,
            confirm_hits: 2,
            reacquire_window: 100,
        }
    }
}

impl TrackerConfig {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if !(self.margin_factor.is_finite() && self.margin_factor >= 0.0) {
            return Err(TrackError::InvalidParameter {
                name: "margin_factor",
                message: format!("{} must be finite and ≥ 0", self.margin_factor),
            });
        }
        if !(self.min_margin_px.is_finite() && self.min_margin_px >= 0.0) {
            return Err(TrackError::InvalidParameter {
                name: "min_margin_px",
                message: format!("{} must be finite and ≥ 0", self.min_margin_px),
            });
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(TrackError::InvalidParameter {
                name: "min_confidence",
                message: format!("{} is not in [0, 1]", self.min_confidence),
            });
        }
        if self.reacquire_interval == 0 {
            return Err(TrackError::InvalidParameter {
                name: "reacquire_interval",
                message: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// What happened to a marker's track in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    /// Seen for the first time.
    Acquired,
    /// Seen in the previous frame, missing in this one.
    Dropped,
    /// Seen again after `missed_frames` frames without it.
    Reacquired {
        /// How many frames the marker was missing.
        missed_frames: usize,
    },
}

impl std::fmt::Display for EventKind {
    /// The event in words, as the human-readable outputs print it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Acquired => f.write_str("acquired"),
            Self::Dropped => f.write_str("dropped"),
            Self::Reacquired { missed_frames } => {
                write!(f, "reacquired after {missed_frames} frame(s)")
            }
        }
    }
}

/// A track event: marker `id` in frame `frame`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct TrackEvent {
    /// Index of the frame in the sequence (0-based).
    pub frame: usize,
    /// The marker's ID.
    pub id: u16,
    /// What happened.
    #[serde(flatten)]
    pub kind: EventKind,
}

/// Turns the sets of IDs seen frame after frame into acquired/dropped/reacquired events.
#[derive(Debug, Clone, Default)]
pub struct EventLog {
    /// For every ID ever seen: the last frame it was seen in.
    last_seen: BTreeMap<u16, usize>,
    visible: BTreeSet<u16>,
}

impl EventLog {
    /// Records the IDs seen in frame `frame` (frames must come in increasing order) and
    /// returns that frame's events, in ID order.
    pub fn update(&mut self, frame: usize, seen: &BTreeSet<u16>) -> Vec<TrackEvent> {
        let mut events = Vec::new();
        for &id in self.visible.difference(seen) {
            events.push(TrackEvent {
                frame,
                id,
                kind: EventKind::Dropped,
            });
        }
        for &id in seen.difference(&self.visible) {
            let kind = match self.last_seen.get(&id) {
                None => EventKind::Acquired,
                Some(&last) => EventKind::Reacquired {
                    missed_frames: frame.saturating_sub(last + 1),
                },
            };
            events.push(TrackEvent { frame, id, kind });
        }
        for &id in seen {
            self.last_seen.insert(id, frame);
        }
        self.visible = seen.clone();
        events.sort_by_key(|e| e.id);
        events
    }

    /// IDs that have been seen at some time but are not visible now.
    pub fn lost(&self) -> impl Iterator<Item = u16> + '_ {
        self.last_seen
            .keys()
            .copied()
            .filter(|id| !self.visible.contains(id))
    }
}

/// One marker's track.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The last detection of the marker.
    pub last: Detection,
    /// The frame of the last detection.
    pub last_frame: usize,
    /// Centre velocity between its last two consecutive detections, pixels per frame.
    pub velocity: Vector2<f64>,
    /// Number of frames the marker was seen in.
    pub hits: usize,
}

/// The outcome of tracking one frame.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct TrackedFrame {
    /// Index of the frame in the sequence.
    pub index: usize,
    /// One detection per ID (the most confident when an ID was found twice), in ID order.
    pub detections: Vec<Detection>,
    /// Track events of this frame.
    pub events: Vec<TrackEvent>,
    /// Whether the whole frame was searched (rather than only the predicted boxes).
    pub full_search: bool,
}

/// Follows markers over a sequence with windowed search.
#[derive(Debug)]
pub struct Tracker<D> {
    detector: D,
    config: TrackerConfig,
    tracks: BTreeMap<u16, Track>,
    log: EventLog,
    next_index: usize,
    last_full: Option<usize>,
}

impl<D: MarkerDetector> Tracker<D> {
    /// A tracker that owns `detector`.
    pub fn new(detector: D, config: TrackerConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            detector,
            config,
            tracks: BTreeMap::new(),
            log: EventLog::default(),
            next_index: 0,
            last_full: None,
        })
    }

    /// The current tracks, by ID.
    pub fn tracks(&self) -> &BTreeMap<u16, Track> {
        &self.tracks
    }

    /// The detector (e.g. to change its configuration).
    pub fn detector_mut(&mut self) -> &mut D {
        &mut self.detector
    }

    /// Tracks the next frame of the sequence.
    pub fn process(&mut self, image: &GrayImage) -> TrackedFrame {
        let index = self.next_index;
        self.next_index += 1;
        let expected: Vec<u16> = self
            .tracks
            .iter()
            .filter(|(_, t)| t.last_frame + 1 == index)
            .map(|(&id, _)| id)
            .collect();
        let cfg = &self.config;
        let any_lost = self.tracks.values().any(|t| {
            t.last_frame + 1 < index
                && t.hits >= cfg.confirm_hits
                && index - t.last_frame <= cfg.reacquire_window
        });
        let since_full = self.last_full.map_or(usize::MAX, |f| index - f);
        let mut full = !self.config.windowed
            || expected.is_empty()
            || (self.config.full_frame_interval > 0
                && since_full >= self.config.full_frame_interval)
            || (any_lost && since_full >= self.config.reacquire_interval);
        let mut found = Vec::new();
        if !full {
            // Also look where recently lost markers were last seen (cheap, and the only
            // search for a lost marker too new to be chased over the whole frame).
            let window = self.config.reacquire_window;
            let recent: Vec<u16> = self
                .tracks
                .iter()
                .filter(|(_, t)| t.last_frame + 1 < index && index - t.last_frame <= window)
                .map(|(&id, _)| id)
                .collect();
            let searched: Vec<u16> = expected.iter().chain(&recent).copied().collect();
            for region in self.regions(&searched, image.width(), image.height()) {
                found.extend(self.detector.detect_region(image, region));
            }
            let ids: BTreeSet<u16> = found.iter().map(|d| d.id).collect();
            if expected.iter().any(|id| !ids.contains(id)) {
                full = true;
            }
        }
        if full {
            found = self.detector.detect_full(image);
            self.last_full = Some(index);
        }
        found.retain(|d| d.confidence >= self.config.min_confidence);
        let detections = best_per_id(found);
        for d in &detections {
            let (velocity, hits) = match self.tracks.get(&d.id) {
                Some(t) if t.last_frame + 1 == index => (d.center - t.last.center, t.hits + 1),
                Some(t) => (Vector2::zeros(), t.hits + 1),
                None => (Vector2::zeros(), 1),
            };
            self.tracks.insert(
                d.id,
                Track {
                    last: d.clone(),
                    last_frame: index,
                    velocity,
                    hits,
                },
            );
        }
        let seen: BTreeSet<u16> = detections.iter().map(|d| d.id).collect();
        let events = self.log.update(index, &seen);
        TrackedFrame {
            index,
            detections,
            events,
            full_search: full,
        }
    }

    /// The predicted search boxes of `ids`, merged where they overlap.
    fn regions(&self, ids: &[u16], width: u32, height: u32) -> Vec<Region> {
        let mut boxes: Vec<Region> = ids
            .iter()
            .filter_map(|id| self.tracks.get(id))
            .filter_map(|t| {
                let v = t.velocity;
                let margin =
                    (t.last.side_px() * self.config.margin_factor).max(self.config.min_margin_px);
                let xs = t.last.corners.iter().map(|c| c.x + v.x);
                let ys = t.last.corners.iter().map(|c| c.y + v.y);
                let (x0, x1) = xs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
                let (y0, y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
                Region::covering(
                    x0 - margin,
                    y0 - margin,
                    x1 + margin,
                    y1 + margin,
                    width,
                    height,
                )
            })
            .collect();
        // Merge overlapping boxes so that no marker is searched (and found) twice.
        let mut merged = true;
        while merged {
            merged = false;
            'outer: for i in 0..boxes.len() {
                for j in i + 1..boxes.len() {
                    if boxes[i].overlaps(&boxes[j]) {
                        boxes[i] = boxes[i].union(&boxes[j]);
                        boxes.swap_remove(j);
                        merged = true;
                        break 'outer;
                    }
                }
            }
        }
        boxes
    }
}

/// Keeps one detection per ID — the most confident — sorted by ID.
pub fn best_per_id(detections: Vec<Detection>) -> Vec<Detection> {
    let mut best: BTreeMap<u16, Detection> = BTreeMap::new();
    for d in detections {
        match best.get(&d.id) {
            Some(b) if b.confidence >= d.confidence => {}
            _ => {
                best.insert(d.id, d);
            }
        }
    }
    best.into_values().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{Scripted, detection, frame};

    #[test]
    fn windowed_search_follows_motion_and_reports_events() {
        // Marker 1 moves 5 px per frame; marker 2 disappears in frames 2–3.
        let scenes: Vec<Vec<Detection>> = (0..6)
            .map(|i| {
                let mut s = vec![detection(1, 50.0 + 5.0 * i as f64, 100.0, 30.0)];
                if !(2..4).contains(&i) {
                    s.push(detection(2, 250.0, 200.0, 30.0));
                }
                s
            })
            .collect();
        let det = Scripted {
            scenes,
            calls: Vec::new(),
        };
        let mut tracker = Tracker::new(det, TrackerConfig::default()).unwrap();
        let out: Vec<TrackedFrame> = (0..6).map(|i| tracker.process(&frame(i))).collect();
        assert!(out[0].full_search);
        assert!(!out[1].full_search, "both markers found in their boxes");
        assert_eq!(out[1].detections.len(), 2);
        assert!(out[2].full_search, "marker 2 missing → whole frame");
        assert_eq!(
            out[0].events,
            vec![
                TrackEvent {
                    frame: 0,
                    id: 1,
                    kind: EventKind::Acquired
                },
                TrackEvent {
                    frame: 0,
                    id: 2,
                    kind: EventKind::Acquired
                }
            ]
        );
        assert_eq!(
            out[2].events,
            vec![TrackEvent {
                frame: 2,
                id: 2,
                kind: EventKind::Dropped
            }]
        );
        assert!(out[3].events.is_empty());
        assert_eq!(
            out[4].events,
            vec![TrackEvent {
                frame: 4,
                id: 2,
                kind: EventKind::Reacquired { missed_frames: 2 }
            }]
        );
        assert!(!out[5].full_search);
        // The region searched in frame 5 for marker 1 is centred on the predicted position.
        let calls = &tracker.detector_mut().calls;
        let r = calls
            .iter()
            .find(|(f, r)| *f == 5 && r.is_some())
            .unwrap()
            .1
            .unwrap();
        let cx = f64::from(r.x) + f64::from(r.width) / 2.0;
        assert!((cx - (50.0 + 25.0 + 15.0)).abs() < 2.0, "box centre {cx}");
        let c = tracker.tracks()[&1].velocity;
        assert!((c.x - 5.0).abs() < 1e-12 && c.y.abs() < 1e-12);
    }

    #[test]
    fn weak_or_one_off_detections_do_not_force_whole_frame_searches() {
        let mut ghost = detection(9, 300.0, 250.0, 30.0);
        ghost.confidence = 0.1;
        let mut once = detection(7, 300.0, 100.0, 30.0);
        once.confidence = 0.9;
        let scenes: Vec<Vec<Detection>> = (0..5)
            .map(|i| {
                let mut s = vec![detection(1, 50.0, 100.0, 30.0)];
                if i == 0 {
                    s.push(ghost.clone());
                    s.push(once.clone());
                }
                s
            })
            .collect();
        let det = Scripted {
            scenes,
            calls: Vec::new(),
        };
        let mut tracker = Tracker::new(det, TrackerConfig::default()).unwrap();
        let out: Vec<TrackedFrame> = (0..5).map(|i| tracker.process(&frame(i))).collect();
        assert_eq!(
            out[0].detections.len(),
            2,
            "low-confidence marker 9 ignored"
        );
        assert!(out[1].full_search, "expected marker 7 missing from its box");
        assert_eq!(
            out[1].events,
            vec![TrackEvent {
                frame: 1,
                id: 7,
                kind: EventKind::Dropped
            }]
        );
        assert!(
            out[2..].iter().all(|f| !f.full_search),
            "one-off marker 7 is not chased"
        );
    }

    #[test]
    fn a_marker_seen_once_is_reacquired_in_its_last_box() {
        // Marker 3 is seen in frame 0 only, missing in 1–2, back (moved 6 px) in 3.
        let scenes: Vec<Vec<Detection>> = (0..4)
            .map(|i| {
                let mut s = vec![detection(1, 50.0, 100.0, 30.0)];
                if i == 0 || i == 3 {
                    s.push(detection(3, 200.0 + 2.0 * i as f64, 150.0, 30.0));
                }
                s
            })
            .collect();
        let det = Scripted {
            scenes,
            calls: Vec::new(),
        };
        let mut tracker = Tracker::new(det, TrackerConfig::default()).unwrap();
        let out: Vec<TrackedFrame> = (0..4).map(|i| tracker.process(&frame(i))).collect();
        assert!(
            !out[2].full_search && !out[3].full_search,
            "unconfirmed: not chased"
        );
        assert_eq!(out[3].detections.len(), 2, "found in its last box");
        assert_eq!(
            out[3].events,
            vec![TrackEvent {
                frame: 3,
                id: 3,
                kind: EventKind::Reacquired { missed_frames: 2 }
            }]
        );
    }

    #[test]
    fn regions_are_clipped_and_merged() {
        assert_eq!(Region::covering(-5.0, -5.0, 3.2, 2.0, 10, 10).unwrap().x, 0);
        assert!(Region::covering(20.0, 20.0, 30.0, 30.0, 10, 10).is_none());
        assert!(Region::covering(f64::NAN, 0.0, 1.0, 1.0, 10, 10).is_none());
        let scenes = vec![
            vec![
                detection(1, 50.0, 100.0, 30.0),
                detection(2, 60.0, 110.0, 30.0)
            ];
            2
        ];
        let det = Scripted {
            scenes,
            calls: Vec::new(),
        };
        let mut tracker = Tracker::new(det, TrackerConfig::default()).unwrap();
        tracker.process(&frame(0));
        let f1 = tracker.process(&frame(1));
        assert_eq!(
            f1.detections.len(),
            2,
            "found once each despite overlapping boxes"
        );
        let regions = tracker
            .detector_mut()
            .calls
            .iter()
            .filter(|c| c.1.is_some())
            .count();
        assert_eq!(regions, 1);
        assert!(
            Tracker::new(
                tracker.detector,
                TrackerConfig {
                    reacquire_interval: 0,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}
