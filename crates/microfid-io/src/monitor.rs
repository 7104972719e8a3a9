//! The live monitor: every arriving frame tracked, turned into a [`MonitorLine`] and fanned
//! out to the console and the network peers (`microfid monitor`, the paper's section 5).
//!
//! A frame that cannot be used (undecodable, not of the calibration's size, timed before the
//! previous one) is not dropped silently: it becomes a [`MonitorLine::Error`] on a JSON
//! console and a [`Delivery::Rejected`] for the caller, and tracking goes on.

use std::time::Instant;

use image::GrayImage;
use microfid_track::monitor::monitor_record;
use microfid_track::tracker::MarkerDetector;
use microfid_track::{MonitorLine, MonitorOptions, Tracker};

use crate::error::{IoError, Result};
use crate::live::{Arrival, Fanout, FanoutStats};
use crate::output::WriterStats;
use crate::sequence::{TimeBase, check_times};

/// What the console gets for each frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConsoleFormat {
    /// The JSON message (as the network peers get it), errors included.
    Json,
    /// [`MonitorRecord::human_line`](microfid_track::MonitorRecord::human_line); nothing for
    /// a rejected frame (the caller reports it).
    Human,
}

/// What became of one frame.
#[derive(Debug)]
pub enum Delivery {
    /// Tracked, and its message queued for every output.
    Sent,
    /// Tracked, but every TCP peer has now failed (their statistics; the other outputs go on).
    TcpFailed(WriterStats),
    /// The frame could not be used; its error was sent to a JSON console.
    Rejected {
        /// The frame's name.
        name: String,
        /// Why.
        error: IoError,
    },
}

/// How a live run ended ([`LiveMonitor::finish`]).
#[derive(Debug)]
pub struct MonitorSummary {
    /// Frames that arrived (used or not).
    pub frames: usize,
    /// Frames in which the reference marker was seen.
    pub reference_seen: usize,
    /// Frames rejected, or tracked after every TCP peer failed.
    pub failed: bool,
    /// The console refused a line (closed pipe, full disk).
    pub console_closed: bool,
    /// How every output ended.
    pub outputs: FanoutStats,
}

/// A live run's state: the tracker, the time base and the outputs.
#[derive(Debug)]
pub struct LiveMonitor<D> {
    tracker: Tracker<D>,
    options: MonitorOptions,
    frame_size: Option<(u32, u32)>,
    time_base: TimeBase,
    console: ConsoleFormat,
    out: Fanout,
    first: Option<Instant>,
    last_time: Option<f64>,
    frames: usize,
    reference_seen: usize,
    failed: bool,
    console_closed: bool,
}

impl<D: MarkerDetector> LiveMonitor<D> {
    /// A run over `tracker`'s frames; `frame_size` (width, height), when given, is the only
    /// size accepted (a calibration's).
    pub fn new(
        tracker: Tracker<D>,
        options: MonitorOptions,
        frame_size: Option<(u32, u32)>,
        time_base: TimeBase,
        console: ConsoleFormat,
        out: Fanout,
    ) -> Self {
        Self {
            tracker,
            options,
            frame_size,
            time_base,
            console,
            out,
            first: None,
            last_time: None,
            frames: 0,
            reference_seen: 0,
            failed: false,
            console_closed: false,
        }
    }

    /// Whether the console has refused a line (the run should end).
    pub fn console_closed(&self) -> bool {
        self.console_closed
    }

    /// Tracks one frame and sends its message.
    ///
    /// # Errors
    /// Only if a message cannot be serialised (not expected: every field is plain data).
    pub fn frame(&mut self, arrival: Arrival) -> std::result::Result<Delivery, serde_json::Error> {
        let first = *self.first.get_or_insert(arrival.arrived);
        let (index, name) = (self.frames, arrival.name);
        let time = self
            .time_base
            .live_time(index, &name, arrival.arrived, first);
        self.frames += 1;
        let image = match self.check(&name, time, arrival.image) {
            Ok(image) => image,
            Err(error) => {
                self.failed = true;
                if self.console == ConsoleFormat::Json {
                    let line = MonitorLine::Error {
                        frame: name.clone(),
                        index,
                        error: error_text(&error),
                    };
                    self.send_console(serde_json::to_string(&line)?);
                }
                return Ok(Delivery::Rejected { name, error });
            }
        };
        self.last_time = Some(time);
        let tracked = self.tracker.process(&image);
        let record = monitor_record(
            index,
            name,
            Some(time),
            &tracked.detections,
            &self.options,
            tracked.events,
        );
        let latency_ms = arrival.arrived.elapsed().as_secs_f64() * 1e3;
        self.reference_seen += usize::from(record.reference_seen);
        let human =
            (self.console == ConsoleFormat::Human).then(|| record.human_line(time, latency_ms));
        let mut line = MonitorLine::Frame {
            record,
            latency_ms,
            udp_dropped: None,
        };
        let json = serde_json::to_string(&line)?;
        // With dropped datagrams allowed, every datagram says how many were dropped before it.
        let udp_json = if self.out.drops_udp() {
            if let MonitorLine::Frame { udp_dropped, .. } = &mut line {
                *udp_dropped = Some(self.out.udp_dropped());
            }
            Some(serde_json::to_string(&line)?)
        } else {
            None
        };
        let failed_tcp = self.out.send_network(&json, udp_json);
        self.send_console(human.unwrap_or(json));
        Ok(match failed_tcp {
            Some(stats) => {
                self.failed = true;
                Delivery::TcpFailed(stats)
            }
            None => Delivery::Sent,
        })
    }

    /// The frame as decoded, of the expected size, at a time after the previous one's.
    fn check(&self, name: &str, time: f64, image: Result<GrayImage>) -> Result<GrayImage> {
        let image = image?;
        if let Some(expected) = self.frame_size
            && image.dimensions() != expected
        {
            let (width, height) = image.dimensions();
            return Err(IoError::WrongSize {
                width,
                height,
                expected,
            });
        }
        if self.time_base.sidecar.is_some() {
            check_times([("the previous frame", self.last_time), (name, Some(time))])?;
        }
        Ok(image)
    }

    fn send_console(&mut self, line: String) {
        self.console_closed |= !self.out.send_console(line);
    }

    /// Waits for every queued message to be written; how the run went.
    pub fn finish(self) -> MonitorSummary {
        MonitorSummary {
            frames: self.frames,
            reference_seen: self.reference_seen,
            failed: self.failed,
            console_closed: self.console_closed,
            outputs: self.out.finish(),
        }
    }
}

/// An error and its causes joined by `: `, leaving out a cause whose text is already in the
/// message so far (image and I/O errors often repeat their source in their own message).
pub fn error_text(err: &(dyn std::error::Error + 'static)) -> String {
    let mut out = String::new();
    let mut cause = Some(err);
    while let Some(c) = cause {
        let text = c.to_string();
        if !text.is_empty() && !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        cause = c.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::FanoutConfig;
    use crate::output::Sink;
    use microfid_track::testing::{Scripted, detection, frame};
    use microfid_track::{InPlaneModel, TrackerConfig};
    use std::io::Write;
    use std::sync::{Arc, Mutex};

    #[derive(Debug, Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0
                .lock()
                .map_err(|_| std::io::Error::other("poisoned"))?
                .extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn arrival(name: &str, image: GrayImage) -> Arrival {
        Arrival {
            name: name.to_owned(),
            arrived: Instant::now(),
            image: Ok(image),
        }
    }

    #[test]
    fn every_frame_gets_a_message_and_bad_ones_an_error() {
        let scene = vec![
            detection(1, 100.0, 100.0, 40.0),
            detection(7, 250.0, 120.0, 40.0),
        ];
        let detector = Scripted {
            scenes: vec![scene.clone(), scene],
            calls: Vec::new(),
        };
        let tracker = Tracker::new(detector, TrackerConfig::default()).expect("valid config");
        let options = MonitorOptions {
            reference: 1,
            model: InPlaneModel::Affine,
            marker_size: None,
            camera: None,
        };
        let console = Shared::default();
        let out = Fanout::spawn(
            Sink::Writer(Box::new(console.clone())),
            FanoutConfig {
                queue: 4,
                ..FanoutConfig::default()
            },
        );
        let time_base = TimeBase {
            sidecar: None,
            fps: Some(10.0),
            use_mtime: false,
        };
        let mut live = LiveMonitor::new(
            tracker,
            options,
            Some((400, 300)),
            time_base,
            ConsoleFormat::Json,
            out,
        );
        assert!(matches!(
            live.frame(arrival("a", frame(0))),
            Ok(Delivery::Sent)
        ));
        let small = GrayImage::new(40, 30);
        match live.frame(arrival("b", small)) {
            Ok(Delivery::Rejected { name, error }) => {
                assert_eq!(name, "b");
                assert!(
                    matches!(error, IoError::WrongSize { width: 40, .. }),
                    "{error}"
                );
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            live.frame(arrival("c", frame(1))),
            Ok(Delivery::Sent)
        ));
        let summary = live.finish();
        assert_eq!((summary.frames, summary.reference_seen), (3, 2));
        assert!(summary.failed && !summary.console_closed);
        let text = String::from_utf8(console.0.lock().expect("unpoisoned").clone()).expect("UTF-8");
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).expect("JSON"))
            .collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0]["reference_seen"], true);
        assert_eq!(lines[1]["frame"], "b");
        assert!(
            lines[1]["error"]
                .as_str()
                .is_some_and(|e| e.contains("40 × 30"))
        );
        assert_eq!(lines[2]["index"], 2);
        assert!((lines[2]["time"].as_f64().unwrap_or(0.0) - 0.2).abs() < 1e-9);
    }
}
