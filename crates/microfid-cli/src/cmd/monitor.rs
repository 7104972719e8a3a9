//! `microfid monitor`: every marker's position and rotation relative to a reference marker,
//! frame after frame, for control software (the paper's section 5).
//!
//! Frames come from a list of files, a folder watched for new files (`--watch DIR`, polled;
//! ends after `--idle-timeout` seconds without a new frame, or on Ctrl-C), or stdin (`-`:
//! concatenated binary PGM/PPM/PAM or PNG frames; ends at end of stream; after a corrupt frame
//! the stream is resynchronised at the next whole frame). One JSON message per frame
//! goes to stdout (`--json`; a short human-readable line otherwise) and, always as JSON, to
//! every `--udp HOST:PORT` peer (one datagram per message), to a control program listening at
//! `--tcp ADDR` (this command connects; newline-terminated messages) and to every client
//! connected to `--tcp-listen ADDR` (this command listens). Messages go through bounded
//! queues (`--queue`) to writer threads. Stdout (file or pipe) and TCP peers get every
//! message: when a consumer is slower than the frames, the queue fills and the tracking waits
//! for it (back-pressure; frames wait in the pipe or the folder). A TCP peer that accepts no
//! data for `--tcp-timeout` seconds is dropped with an error. UDP peers get every message too
//! unless `--udp-drop` is given: then a datagram that finds the UDP queue full is dropped,
//! and every datagram carries `udp_dropped`, the number dropped before it. A stdout write
//! error stops the command (exit 2). `latency_ms` is the time from the frame's arrival (its
//! bytes read, or its file found complete) to its message being queued.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use image::GrayImage;
use microfid_detect::Detector;
use microfid_io::sequence::{decode_gray_with, load_gray_with};
use microfid_io::{FrameStreamReader, LineWriter, Sink, WatchDir};
use microfid_threshold::FrameLoader;
use microfid_track::monitor::monitor_record;
use microfid_track::{InPlaneModel, MonitorOptions, Tracker};

use super::displacement::{FrameArgs, event_name};
use crate::images::expand_frames;
use crate::units::Length;

/// Options of `microfid monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The reference marker (ID, 0..=2047); positions and rotations are in its frame.
    #[arg(long, default_value_t = 1, value_parser = crate::parse::id)]
    pub reference: u16,
    /// Outer side of the markers: positions in this unit instead of cells; with `--calib`,
    /// adds the full 6-DoF relative pose.
    #[arg(long, value_name = "LENGTH")]
    pub marker_size: Option<Length>,
    /// Camera calibration (`microfid calibrate --output`), for 6-DoF relative poses.
    #[arg(long, value_name = "CALIB.json", requires = "marker_size")]
    pub calib: Option<PathBuf>,
    /// In-plane map into the reference marker's frame: `affine` (default; least noisy) or
    /// `homography` (exact under strong perspective).
    #[arg(long, default_value = "affine", value_parser = parse_in_plane)]
    pub in_plane: InPlaneModel,
    /// Send each message as a UDP datagram to HOST:PORT (repeatable).
    #[arg(long, value_name = "HOST:PORT")]
    pub udp: Vec<String>,
    /// Connect to a control program listening at ADDR and send it newline-terminated messages.
    #[arg(long, value_name = "ADDR")]
    pub tcp: Option<String>,
    /// Listen at ADDR; every client that connects receives the following messages.
    #[arg(long, value_name = "ADDR")]
    pub tcp_listen: Option<String>,
    /// Watch a folder for new frames instead of reading FRAME arguments.
    #[arg(long, value_name = "DIR", conflicts_with = "frames")]
    pub watch: Option<PathBuf>,
    /// With `--watch`, stop after this many seconds without a new frame (0: never; at most
    /// 1e7).
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS", value_parser = parse_idle)]
    pub idle_timeout: f64,
    /// With `--watch`, also process the frames already in the folder.
    #[arg(long)]
    pub include_existing: bool,
    /// Messages that may wait for a slow consumer (1 to 65536) before the tracking waits
    /// (or, with `--udp-drop`, before UDP datagrams are dropped).
    #[arg(long, default_value_t = 256, value_name = "N", value_parser = parse_queue)]
    pub queue: usize,
    /// Seconds to connect to `--tcp` and for a TCP peer to accept each message before it is
    /// dropped with an error (0.001 to 3600).
    #[arg(long, default_value_t = 5.0, value_name = "SECONDS", value_parser = parse_tcp_timeout)]
    pub tcp_timeout: f64,
    /// Let UDP datagrams be dropped when UDP peers fall `--queue` messages behind (each
    /// datagram then carries `udp_dropped`, the count dropped before it) instead of waiting.
    #[arg(long)]
    pub udp_drop: bool,
    /// Write JSON Lines to stdout instead of human-readable lines.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub frames: FrameArgs,
}

/// Largest `--queue`.
pub const MAX_QUEUE: usize = 65_536;
/// Largest `--idle-timeout`, seconds (0 means never).
pub const MAX_IDLE_S: f64 = 1e7;

fn parse_queue(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_QUEUE).contains(&n) => Ok(n),
        _ => Err(format!("`{s}`: the queue holds 1 to {MAX_QUEUE} messages")),
    }
}

fn parse_idle(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=MAX_IDLE_S).contains(&v) => Ok(v),
        _ => Err(format!(
            "`{s}`: expected 0 (never) or a number of seconds up to {MAX_IDLE_S:e}"
        )),
    }
}

fn parse_tcp_timeout(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.001..=3600.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}`: expected 0.001 to 3600 seconds")),
    }
}

fn parse_in_plane(s: &str) -> Result<InPlaneModel, String> {
    match s {
        "affine" => Ok(InPlaneModel::Affine),
        "homography" => Ok(InPlaneModel::Homography),
        _ => Err(format!("`{s}`: expected affine or homography")),
    }
}

/// A frame as it arrives: name, arrival time and the decoded image (or why not).
struct Arrival {
    name: String,
    arrived: Instant,
    image: anyhow::Result<GrayImage>,
}

/// What the source thread sends: a frame, or the error that ended the source.
enum Event {
    Frame(Arrival),
    Fatal(anyhow::Error),
}

/// How long a watched frame that failed to decode gets to change (its writer still writing)
/// before its error is reported.
const SETTLE: Duration = Duration::from_secs(1);

/// Starts the thread that produces frames; it blocks when the tracker is two frames behind
/// (back-pressure on the camera pipe rather than silently skipping frames).
fn spawn_source(args: &Args) -> anyhow::Result<std::sync::mpsc::Receiver<Event>> {
    let (tx, rx) = sync_channel::<Event>(2);
    if let Some(dir) = &args.watch {
        let mut watch = WatchDir::new(dir, args.include_existing)
            .with_context(|| format!("--watch {}", dir.display()))?;
        // Files that appear from now on are new frames; say so, so that a script can wait
        // for this line before it starts writing frames.
        eprintln!("microfid: watching {}", dir.display());
        watch.idle_timeout = if args.idle_timeout > 0.0 {
            Some(
                Duration::try_from_secs_f64(args.idle_timeout)
                    .context("--idle-timeout is not a duration")?,
            )
        } else {
            None
        };
        let dir = dir.clone();
        std::thread::spawn(move || {
            let mut loader = FrameLoader::new();
            // Frames that failed to decode, waiting to see whether their writer was still
            // writing: (path, when, error).
            let mut deferred: Vec<(PathBuf, Instant, anyhow::Error)> = Vec::new();
            loop {
                let paths = match watch.poll() {
                    Ok(p) => p,
                    Err(e) => {
                        let e = anyhow::Error::from(e)
                            .context(format!("--watch {}: the folder is gone", dir.display()));
                        let _ = tx.send(Event::Fatal(e));
                        return;
                    }
                };
                let mut out = Vec::new();
                for p in paths {
                    deferred.retain(|(d, _, _)| *d != p);
                    let arrived = Instant::now();
                    match load_gray_with(&mut loader, &p) {
                        Ok(image) => out.push(Arrival {
                            name: p.display().to_string(),
                            arrived,
                            image: Ok(image),
                        }),
                        // A frame still being written fails to decode, then changes: the
                        // watch returns it again once it is stable. Only a failure that
                        // stays unchanged for SETTLE is reported.
                        Err(e) => deferred.push((p, arrived, e.into())),
                    }
                }
                let mut k = 0;
                while k < deferred.len() {
                    let (p, at, _) = &deferred[k];
                    if watch.changed_since_returned(p) {
                        deferred.swap_remove(k);
                    } else if at.elapsed() >= SETTLE {
                        let (p, at, e) = deferred.swap_remove(k);
                        out.push(Arrival {
                            name: p.display().to_string(),
                            arrived: at,
                            image: Err(e),
                        });
                    } else {
                        k += 1;
                    }
                }
                for a in out {
                    if tx.send(Event::Frame(a)).is_err() {
                        return;
                    }
                }
                if deferred.is_empty() && watch.is_idle() {
                    return;
                }
                std::thread::sleep(watch.poll_interval);
            }
        });
        return Ok(rx);
    }
    let names = expand_frames(&args.frames.frames)?;
    if names.is_empty() {
        bail!("no frames: give FRAME..., `-` for stdin, or --watch DIR");
    }
    if names.iter().any(|n| n == "-") {
        if names.len() > 1 {
            bail!("`-` (stdin) cannot be combined with other frames");
        }
        std::thread::spawn(move || {
            let mut loader = FrameLoader::new();
            let stdin = std::io::stdin();
            let lock: Box<dyn BufRead> = Box::new(stdin.lock());
            let mut reader = FrameStreamReader::new(lock);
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
                        // Report the bad frame, then look for the next frame that can be cut
                        // out whole, so one bad frame does not end a live stream.
                        let at = reader.offset();
                        let sent = tx.send(Event::Frame(Arrival {
                            name,
                            arrived: Instant::now(),
                            image: Err(e.into()),
                        }));
                        if sent.is_err() {
                            return;
                        }
                        match reader.recover() {
                            Ok(Some(raw)) => {
                                eprintln!(
                                    "microfid: warning: stdin: skipped {} byte(s); next frame at byte {}",
                                    raw.offset.saturating_sub(at),
                                    raw.offset
                                );
                                recovered = Some(raw);
                            }
                            Ok(None) => return,
                            Err(e) => {
                                let e = anyhow::Error::from(e).context("stdin");
                                let _ = tx.send(Event::Fatal(e));
                                return;
                            }
                        }
                        continue;
                    }
                };
                let arrived = Instant::now();
                let image =
                    decode_gray_with(&mut loader, &raw.bytes, &name).map_err(anyhow::Error::from);
                if tx
                    .send(Event::Frame(Arrival {
                        name,
                        arrived,
                        image,
                    }))
                    .is_err()
                {
                    return;
                }
            }
        });
        return Ok(rx);
    }
    std::thread::spawn(move || {
        let mut loader = FrameLoader::new();
        for name in names {
            let arrived = Instant::now();
            let image = load_gray_with(&mut loader, std::path::Path::new(&name))
                .map_err(anyhow::Error::from);
            if tx
                .send(Event::Frame(Arrival {
                    name,
                    arrived,
                    image,
                }))
                .is_err()
            {
                return;
            }
        }
    });
    Ok(rx)
}

/// Runs `microfid monitor`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (camera, calib_size) = match &args.calib {
        Some(p) => {
            // The loader names the file in its errors.
            let c = microfid_calib::Calibration::load(p)?;
            let camera = c
                .camera()
                .with_context(|| format!("{}: invalid camera", p.display()))?;
            (Some(camera), Some((c.image_size[0], c.image_size[1])))
        }
        None => (None, None),
    };
    let options = MonitorOptions {
        reference: args.reference,
        model: args.in_plane,
        marker_size: args
            .marker_size
            .map(|s| (s.value, s.symbol_or("cal").to_owned())),
        camera,
    };
    let time_base = args.frames.time_base(false)?;
    let tcp_timeout = Duration::from_secs_f64(args.tcp_timeout);
    let mut udp_sinks = Vec::new();
    for u in &args.udp {
        udp_sinks.push(Sink::udp(u.as_str()).with_context(|| format!("--udp {u}"))?);
    }
    let mut tcp_sinks = Vec::new();
    if let Some(a) = &args.tcp {
        tcp_sinks.push(
            Sink::tcp_connect_timeout(a.as_str(), tcp_timeout)
                .with_context(|| format!("--tcp {a}: no program listening"))?,
        );
    }
    if let Some(a) = &args.tcp_listen {
        let s = Sink::tcp_listen_timeout(a.as_str(), tcp_timeout)
            .with_context(|| format!("--tcp-listen {a}"))?;
        if let Sink::TcpServer { listener, .. } = &s
            && let Ok(addr) = listener.local_addr()
        {
            eprintln!("microfid: listening on {addr}");
        }
        tcp_sinks.push(s);
    }
    let mut tcp = (!tcp_sinks.is_empty()).then(|| LineWriter::spawn(tcp_sinks, args.queue));
    let mut udp = (!udp_sinks.is_empty()).then(|| LineWriter::spawn(udp_sinks, args.queue));
    let mut console =
        LineWriter::spawn(vec![Sink::Writer(Box::new(std::io::stdout()))], args.queue);

    let detector =
        Detector::new(args.frames.detector_config()).context("detector configuration")?;
    let mut tracker = Tracker::new(detector, args.frames.tracker_config())?;
    let frames = spawn_source(args)?;
    let mut first: Option<Instant> = None;
    let mut failed = false;
    let mut fatal = None;
    let mut index = 0usize;
    let mut udp_dropped = 0u64;
    // Frames in which the reference marker was seen.
    let mut reference_seen = 0usize;
    let mut last_time: Option<f64> = None;
    let mut stdout_closed = false;
    while let Ok(event) = frames.recv() {
        let arrival = match event {
            Event::Frame(a) => a,
            Event::Fatal(e) => {
                fatal = Some(e);
                break;
            }
        };
        let first_arrival = *first.get_or_insert(arrival.arrived);
        let time = time_base.live_time(index, &arrival.name, arrival.arrived, first_arrival);
        let checked = arrival.image.and_then(|image| {
            if let Some((w, h)) = calib_size
                && image.dimensions() != (w, h)
            {
                bail!(
                    "the frame is {} × {} but the calibration is for {w} × {h}",
                    image.width(),
                    image.height()
                );
            }
            if time_base.sidecar.is_some() {
                microfid_io::sequence::check_times([
                    ("the previous frame", last_time),
                    (arrival.name.as_str(), Some(time)),
                ])?;
            }
            Ok(image)
        });
        let image = match checked {
            Ok(i) => i,
            Err(e) => {
                failed = true;
                let msg = crate::errors::chain(&e);
                eprintln!("microfid: error: {}: {msg}", arrival.name);
                let line = serde_json::json!({"frame": arrival.name, "index": index, "error": msg});
                if args.json && !console.send_blocking(line.to_string()) {
                    stdout_closed = true;
                    break;
                }
                index += 1;
                continue;
            }
        };
        last_time = Some(time);
        let tracked = tracker.process(&image);
        let record = monitor_record(
            index,
            arrival.name,
            Some(time),
            &tracked.detections,
            &options,
            tracked.events,
        );
        let mut value = serde_json::to_value(&record)?;
        let latency_ms = arrival.arrived.elapsed().as_secs_f64() * 1e3;
        value["latency_ms"] = serde_json::json!(latency_ms);
        let line = value.to_string();
        if !tcp.as_mut().is_none_or(|n| n.send_blocking(line.clone())) {
            // Every TCP peer failed: say so, and keep tracking for the other outputs.
            failed = true;
            if let Some(n) = tcp.take() {
                report_network("TCP", &n.finish());
            }
        }
        if let Some(u) = &mut udp {
            if args.udp_drop {
                let mut v = value.clone();
                v["udp_dropped"] = serde_json::json!(udp_dropped);
                if !u.send(v.to_string()) {
                    udp_dropped += 1;
                }
            } else {
                u.send_blocking(line.clone());
            }
        }
        let text = if args.json {
            line
        } else {
            let mut text = format!(
                "{:>5} t={time:.3}s {:.1}ms ref {}:",
                record.index, latency_ms, record.reference
            );
            if !record.reference_seen {
                text.push_str(" not seen");
            }
            for m in &record.markers {
                let p = m.in_plane.position.unwrap_or(m.in_plane.position_cells);
                text.push_str(&format!(
                    " [{} ({:.3}, {:.3}) {} {:.2}°]",
                    m.in_plane.id, p[0], p[1], record.unit, m.in_plane.rotation_deg
                ));
            }
            for e in &record.events {
                text.push_str(&format!(" {{{} {}}}", e.id, event_name(&e.kind)));
            }
            text
        };
        index += 1;
        reference_seen += usize::from(record.reference_seen);
        if !console.send_blocking(text) {
            stdout_closed = true;
            break;
        }
    }
    drop(frames);
    let c = console.finish();
    if let Some(n) = tcp {
        let s = n.finish();
        if s.errors > 0 {
            failed = true;
            report_network("TCP", &s);
        }
    }
    if let Some(u) = udp {
        let s = u.finish();
        if s.errors > 0 {
            eprintln!(
                "microfid: warning: {} UDP send(s) failed ({})",
                s.errors,
                s.first_error.as_deref().unwrap_or("?")
            );
        }
    }
    if udp_dropped > 0 {
        eprintln!(
            "microfid: warning: {udp_dropped} UDP datagram(s) dropped (--udp-drop; each datagram's udp_dropped counts them)"
        );
    }
    if let Some(e) = c
        .first_error
        .or_else(|| stdout_closed.then(|| "closed".to_owned()))
    {
        bail!("cannot write to stdout: {e} (after {index} frame(s))");
    }
    if let Some(e) = fatal {
        return Err(e.context(format!("after {index} frame(s)")));
    }
    eprintln!("microfid: {index} frame(s) processed");
    if index > 0 && reference_seen == 0 {
        eprintln!(
            "microfid: warning: the reference marker {} was never seen: no position could be \
             given in its frame",
            args.reference
        );
    }
    if index == 0 {
        eprintln!("microfid: error: no frame arrived");
        return Ok(ExitCode::from(1));
    }
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn report_network(what: &str, s: &microfid_io::output::WriterStats) {
    eprintln!(
        "microfid: error: {what} output: {} send(s) failed, first: {}",
        s.errors,
        s.first_error.as_deref().unwrap_or("?")
    );
}
