//! Live runs (`microfid monitor`): frames as they arrive, and every message fanned out to
//! stdout and network peers.
//!
//! [`FrameSource`] produces frames on a thread of its own from a list of files, a watched
//! folder or a byte stream (concatenated PGM/PPM/PAM or PNG frames, e.g. a camera piped into
//! stdin), each stamped with its arrival time. The channel holds two frames: when the tracker
//! falls behind, the source waits (back-pressure on the pipe or the folder) instead of
//! silently skipping frames. A frame that cannot be decoded arrives as an error and the source
//! goes on: a watched file still being written is given [`SETTLE`] to change first, and a
//! stream is resynchronised at the next whole frame.
//!
//! [`Fanout`] sends each message to the console and the TCP peers, waiting for them when they
//! are slow, and to the UDP peers, waiting or (with `udp_drop`) dropping datagrams and
//! counting them.

use std::io::BufRead;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::time::{Duration, Instant};

use image::GrayImage;
use microfid_threshold::FrameLoader;

use crate::error::{IoError, Result};
use crate::output::{LineWriter, Sink, WriterStats};
use crate::sequence::{WatchDir, decode_gray_with, load_gray_with};
use crate::stream::FrameStreamReader;

/// How long a watched frame that failed to decode gets to change (its writer still writing)
/// before its error is reported.
pub const SETTLE: Duration = Duration::from_secs(1);

/// Frames the source may read ahead of the consumer.
const BACKLOG: usize = 2;

/// Where live frames come from.
pub enum FrameSource {
    /// These files, in order.
    Files(Vec<PathBuf>),
    /// New files in a watched folder, until it is idle for its `idle_timeout`.
    Watch(WatchDir),
    /// Concatenated frames on a byte stream, named `stdin#0`, `stdin#1`, …
    Stream(Box<dyn BufRead + Send>),
}

impl std::fmt::Debug for FrameSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Files(v) => f.debug_tuple("Files").field(v).finish(),
            Self::Watch(w) => f.debug_tuple("Watch").field(w).finish(),
            Self::Stream(_) => f.write_str("Stream(..)"),
        }
    }
}

/// A frame as it arrives: its name, its arrival time and the decoded image (or why not).
#[derive(Debug)]
pub struct Arrival {
    /// File name, or `stdin#N`.
    pub name: String,
    /// When its bytes were read (or its file was found complete).
    pub arrived: Instant,
    /// The frame, or why it could not be decoded.
    pub image: Result<GrayImage>,
}

/// What the source sends: a frame, or the error that ended the source (the watched folder is
/// gone, the stream cannot be resynchronised).
#[derive(Debug)]
pub enum SourceEvent {
    /// The next frame.
    Frame(Arrival),
    /// A stream was resynchronised after a bad frame: `skipped` bytes were dropped and the
    /// next frame starts at byte `offset`.
    Resynced {
        /// Bytes dropped.
        skipped: u64,
        /// Byte offset of the next frame.
        offset: u64,
    },
    /// The source ended on this error.
    Fatal(IoError),
}

impl FrameSource {
    /// Starts the thread that produces the frames; the receiver ends with the source.
    pub fn spawn(self) -> Receiver<SourceEvent> {
        let (tx, rx) = sync_channel::<SourceEvent>(BACKLOG);
        std::thread::spawn(move || match self {
            Self::Files(paths) => files(&paths, &tx),
            Self::Watch(watch) => watched(watch, &tx),
            Self::Stream(reader) => stream(reader, &tx),
        });
        rx
    }
}

/// Sends a frame; false when the consumer has gone.
fn send(
    tx: &SyncSender<SourceEvent>,
    name: String,
    arrived: Instant,
    image: Result<GrayImage>,
) -> bool {
    tx.send(SourceEvent::Frame(Arrival {
        name,
        arrived,
        image,
    }))
    .is_ok()
}

fn files(paths: &[PathBuf], tx: &SyncSender<SourceEvent>) {
    let mut loader = FrameLoader::new();
    for p in paths {
        let arrived = Instant::now();
        let image = load_gray_with(&mut loader, p);
        if !send(tx, p.display().to_string(), arrived, image) {
            return;
        }
    }
}

fn watched(mut watch: WatchDir, tx: &SyncSender<SourceEvent>) {
    let mut loader = FrameLoader::new();
    // Frames that failed to decode, waiting to see whether their writer was still writing.
    let mut deferred: Vec<(PathBuf, Instant, IoError)> = Vec::new();
    loop {
        let paths = match watch.poll() {
            Ok(p) => p,
            Err(e) => {
                let _ = tx.send(SourceEvent::Fatal(e));
                return;
            }
        };
        let mut out = Vec::new();
        for p in paths {
            deferred.retain(|(d, _, _)| *d != p);
            let arrived = Instant::now();
            match load_gray_with(&mut loader, &p) {
                Ok(image) => out.push((p, arrived, Ok(image))),
                // A frame still being written fails to decode, then changes: the watch returns
                // it again once it is stable. Only a failure unchanged for SETTLE is reported.
                Err(e) => deferred.push((p, arrived, e)),
            }
        }
        settle(&watch, &mut deferred, &mut out);
        for (p, at, image) in out {
            if !send(tx, p.display().to_string(), at, image) {
                return;
            }
        }
        if deferred.is_empty() && watch.is_idle() {
            return;
        }
        std::thread::sleep(watch.poll_interval);
    }
}

/// Moves the deferred failures that stayed unchanged for [`SETTLE`] into `out`, and forgets
/// those whose file changed since (the watch will return them again).
fn settle(
    watch: &WatchDir,
    deferred: &mut Vec<(PathBuf, Instant, IoError)>,
    out: &mut Vec<(PathBuf, Instant, Result<GrayImage>)>,
) {
    let mut k = 0;
    while k < deferred.len() {
        let (p, at, _) = &deferred[k];
        if watch.changed_since_returned(p) {
            deferred.swap_remove(k);
        } else if at.elapsed() >= SETTLE {
            let (p, at, e) = deferred.swap_remove(k);
            out.push((p, at, Err(e)));
        } else {
            k += 1;
        }
    }
}

fn stream(reader: Box<dyn BufRead + Send>, tx: &SyncSender<SourceEvent>) {
    let mut loader = FrameLoader::new();
    let mut reader = FrameStreamReader::new(reader);
    let mut recovered = None;
    for n in 0.. {
        let name = format!("stdin#{n}");
        let next = match recovered.take() {
            Some(raw) => Ok(Some(raw)),
            None => reader.next_frame(),
        };
        let raw = match next {
            Ok(Some(raw)) => raw,
            Ok(None) => return,
            Err(e) => {
                // Report the bad frame, then look for the next frame that can be cut out
                // whole, so one bad frame does not end a live stream.
                let at = reader.offset();
                if !send(tx, name, Instant::now(), Err(e)) {
                    return;
                }
                match reader.recover() {
                    Ok(Some(raw)) => {
                        let event = SourceEvent::Resynced {
                            skipped: raw.offset.saturating_sub(at),
                            offset: raw.offset,
                        };
                        if tx.send(event).is_err() {
                            return;
                        }
                        recovered = Some(raw);
                    }
                    Ok(None) => return,
                    Err(e) => {
                        let _ = tx.send(SourceEvent::Fatal(e));
                        return;
                    }
                }
                continue;
            }
        };
        let arrived = Instant::now();
        let image = decode_gray_with(&mut loader, &raw.bytes, &name);
        if !send(tx, name, arrived, image) {
            return;
        }
    }
}

/// Where the messages of a live run go.
#[derive(Debug, Default)]
pub struct FanoutConfig {
    /// TCP peers (connected or listening): every message, waiting for slow peers.
    pub tcp: Vec<Sink>,
    /// UDP peers: one datagram per message.
    pub udp: Vec<Sink>,
    /// Messages that may wait for a slow consumer before the sender waits (or, with
    /// `udp_drop`, before datagrams are dropped).
    pub queue: usize,
    /// Drop UDP datagrams that find the queue full (counted) instead of waiting.
    pub udp_drop: bool,
}

/// Every message of a live run to the console, the TCP peers and the UDP peers, each through a
/// bounded queue to a writer thread.
#[derive(Debug)]
pub struct Fanout {
    console: LineWriter,
    tcp: Option<LineWriter>,
    udp: Option<LineWriter>,
    udp_drop: bool,
    udp_dropped: u64,
}

/// How the outputs of a [`Fanout`] ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FanoutStats {
    /// The console writer.
    pub console: WriterStats,
    /// The TCP writer (`None` without TCP peers, or when they all failed and
    /// [`Fanout::send_network`] already returned its statistics).
    pub tcp: Option<WriterStats>,
    /// The UDP writer (`None` without UDP peers).
    pub udp: Option<WriterStats>,
    /// UDP datagrams dropped (`udp_drop`).
    pub udp_dropped: u64,
}

impl Fanout {
    /// Starts the writers: `console` (stdout, usually) and the configured peers.
    pub fn spawn(console: Sink, config: FanoutConfig) -> Self {
        let queue = config.queue;
        let writer =
            |sinks: Vec<Sink>| (!sinks.is_empty()).then(|| LineWriter::spawn(sinks, queue));
        Self {
            console: LineWriter::spawn(vec![console], queue),
            tcp: writer(config.tcp),
            udp: writer(config.udp),
            udp_drop: config.udp_drop,
            udp_dropped: 0,
        }
    }

    /// Whether UDP datagrams may be dropped, so each should carry [`Fanout::udp_dropped`].
    pub fn drops_udp(&self) -> bool {
        self.udp_drop && self.udp.is_some()
    }

    /// UDP datagrams dropped so far.
    pub fn udp_dropped(&self) -> u64 {
        self.udp_dropped
    }

    /// Sends one message to the network peers: `line` to the TCP peers, and to the UDP peers
    /// `udp_line` when given (the message with its drop count, see [`Fanout::drops_udp`]),
    /// else `line`.
    ///
    /// Returns the TCP writer's statistics once, when every TCP peer has failed (the others
    /// keep their messages).
    pub fn send_network(&mut self, line: &str, udp_line: Option<String>) -> Option<WriterStats> {
        let mut failed = None;
        if let Some(t) = &mut self.tcp
            && !t.send_blocking(line.to_owned())
        {
            failed = self.tcp.take().map(LineWriter::finish);
        }
        if let Some(u) = &mut self.udp {
            let datagram = udp_line.unwrap_or_else(|| line.to_owned());
            if self.udp_drop {
                if !u.send(datagram) {
                    self.udp_dropped += 1;
                }
            } else {
                u.send_blocking(datagram);
            }
        }
        failed
    }

    /// Sends a line to the console, waiting for room; false when the console has failed.
    pub fn send_console(&mut self, line: String) -> bool {
        self.console.send_blocking(line)
    }

    /// Waits for every queued message to be written and stops the writers.
    pub fn finish(self) -> FanoutStats {
        FanoutStats {
            console: self.console.finish(),
            tcp: self.tcp.map(LineWriter::finish),
            udp: self.udp.map(LineWriter::finish),
            udp_dropped: self.udp_dropped,
        }
    }
}
