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
//! connected to `--tcp-listen ADDR` (this command listens). Output never blocks the tracking:
//! messages go through a bounded queue to a writer thread, and are dropped (counted on stderr
//! at the end) when a consumer cannot keep up. `latency_ms` is the time from the frame's
//! arrival (its bytes read, or its file found complete) to its message being queued.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use image::GrayImage;
use microfid_detect::Detector;
use microfid_threshold::FrameLoader;
use microfid_track::monitor::monitor_record;
use microfid_track::sequence::{decode_gray_with, load_gray_with};
use microfid_track::{
    FrameStreamReader, InPlaneModel, LineWriter, MonitorOptions, Sink, Tracker, WatchDir,
};

use super::displacement::{FrameArgs, event_name, expand_frames};
use crate::units::Length;

/// Options of `microfid monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The reference marker (ID); positions and rotations are in its frame.
    #[arg(long, default_value_t = 1)]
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
    /// With `--watch`, stop after this many seconds without a new frame (0: never).
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    pub idle_timeout: f64,
    /// With `--watch`, also process the frames already in the folder.
    #[arg(long)]
    pub include_existing: bool,
    /// Messages that may wait for a slow consumer before new ones are dropped.
    #[arg(long, default_value_t = 256, value_name = "N")]
    pub queue: usize,
    /// Write JSON Lines to stdout instead of human-readable lines.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub frames: FrameArgs,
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

/// Starts the thread that produces frames; it blocks when the tracker is two frames behind
/// (back-pressure on the camera pipe rather than silently skipping frames).
fn spawn_source(args: &Args) -> anyhow::Result<std::sync::mpsc::Receiver<Arrival>> {
    let (tx, rx) = sync_channel::<Arrival>(2);
    if let Some(dir) = &args.watch {
        let mut watch = WatchDir::new(dir, args.include_existing)
            .with_context(|| format!("--watch {}", dir.display()))?;
        // Files that appear from now on are new frames; say so, so that a script can wait
        // for this line before it starts writing frames.
        eprintln!("microfid: watching {}", dir.display());
        watch.idle_timeout =
            (args.idle_timeout > 0.0).then(|| Duration::from_secs_f64(args.idle_timeout));
        std::thread::spawn(move || {
            let mut loader = FrameLoader::new();
            loop {
                let paths = match watch.wait(&|| false) {
                    Ok(p) => p,
                    Err(e) => {
                        eprintln!("microfid: error: {e}");
                        return;
                    }
                };
                if paths.is_empty() {
                    return; // idle timeout
                }
                for p in paths {
                    let arrived = Instant::now();
                    let image = load_gray_with(&mut loader, &p).map_err(anyhow::Error::from);
                    if tx
                        .send(Arrival {
                            name: p.display().to_string(),
                            arrived,
                            image,
                        })
                        .is_err()
                    {
                        return;
                    }
                }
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
                        let sent = tx.send(Arrival {
                            name,
                            arrived: Instant::now(),
                            image: Err(e.into()),
                        });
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
                                eprintln!("microfid: error: stdin: {e}");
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
                    .send(Arrival {
                        name,
                        arrived,
                        image,
                    })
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
                .send(Arrival {
                    name,
                    arrived,
                    image,
                })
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
    let camera = match &args.calib {
        Some(p) => Some(
            microfid_calib::Calibration::load(p)
                .and_then(|c| c.camera())
                .with_context(|| format!("calibration {}", p.display()))?,
        ),
        None => None,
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
    let mut sinks = Vec::new();
    for u in &args.udp {
        sinks.push(Sink::udp(u.as_str()).with_context(|| format!("--udp {u}"))?);
    }
    if let Some(a) = &args.tcp {
        sinks.push(
            Sink::tcp_connect(a.as_str())
                .with_context(|| format!("--tcp {a}: no program listening"))?,
        );
    }
    if let Some(a) = &args.tcp_listen {
        let s = Sink::tcp_listen(a.as_str()).with_context(|| format!("--tcp-listen {a}"))?;
        if let Sink::TcpServer { listener, .. } = &s
            && let Ok(addr) = listener.local_addr()
        {
            eprintln!("microfid: listening on {addr}");
        }
        sinks.push(s);
    }
    let mut network = (!sinks.is_empty()).then(|| LineWriter::spawn(sinks, args.queue));
    let mut console =
        LineWriter::spawn(vec![Sink::Writer(Box::new(std::io::stdout()))], args.queue);

    let detector =
        Detector::new(args.frames.detector_config()).context("detector configuration")?;
    let mut tracker = Tracker::new(detector, args.frames.tracker_config())?;
    let frames = spawn_source(args)?;
    let mut first: Option<Instant> = None;
    let mut failed = false;
    let mut index = 0usize;
    while let Ok(arrival) = frames.recv() {
        let first_arrival = *first.get_or_insert(arrival.arrived);
        let image = match arrival.image {
            Ok(i) => i,
            Err(e) => {
                failed = true;
                eprintln!("microfid: error: {}: {e:#}", arrival.name);
                let line = serde_json::json!({"frame": arrival.name, "index": index, "error": format!("{e:#}")});
                if args.json {
                    console.send(line.to_string());
                }
                index += 1;
                continue;
            }
        };
        let tracked = tracker.process(&image);
        let time = time_base.live_time(index, &arrival.name, arrival.arrived, first_arrival);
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
        if let Some(n) = &mut network {
            n.send(line.clone());
        }
        if args.json {
            console.send(line);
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
            console.send(text);
        }
        index += 1;
    }
    let c = console.finish();
    let mut dropped = c.dropped;
    if let Some(n) = network {
        let s = n.finish();
        dropped += s.dropped;
        if s.errors > 0 {
            eprintln!("microfid: warning: {} network send(s) failed", s.errors);
        }
    }
    if dropped > 0 {
        eprintln!("microfid: warning: {dropped} message(s) dropped (consumer too slow)");
    }
    eprintln!("microfid: {index} frame(s) processed");
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
