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

use std::io::BufReader;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use image::GrayImage;
use microfid_detect::Detector;
use microfid_io::sequence::check_times;
use microfid_io::{
    Arrival, Fanout, FanoutConfig, FrameSource, Sink, SourceEvent, TimeBase, WatchDir,
};
use microfid_track::monitor::monitor_record;
use microfid_track::{InPlaneModel, MonitorLine, MonitorOptions, MonitorRecord, Tracker};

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

/// The frames of the options: a watched folder, stdin (`-`) or a list of files.
fn source(args: &Args) -> anyhow::Result<FrameSource> {
    if let Some(dir) = &args.watch {
        let mut watch = WatchDir::new(dir, args.include_existing)
            .with_context(|| format!("--watch {}", dir.display()))?;
        watch.idle_timeout = if args.idle_timeout > 0.0 {
            Some(
                Duration::try_from_secs_f64(args.idle_timeout)
                    .context("--idle-timeout is not a duration")?,
            )
        } else {
            None
        };
        // Files that appear from now on are new frames; say so, so that a script can wait
        // for this line before it starts writing frames.
        eprintln!("microfid: watching {}", dir.display());
        return Ok(FrameSource::Watch(watch));
    }
    let names = expand_frames(&args.frames.frames)?;
    if names.is_empty() {
        bail!("no frames: give FRAME..., `-` for stdin, or --watch DIR");
    }
    if names.iter().any(|n| n == "-") {
        if names.len() > 1 {
            bail!("`-` (stdin) cannot be combined with other frames");
        }
        return Ok(FrameSource::Stream(Box::new(BufReader::new(
            std::io::stdin(),
        ))));
    }
    Ok(FrameSource::Files(
        names.into_iter().map(PathBuf::from).collect(),
    ))
}

/// The console (stdout) and the network peers of the options.
fn fanout(args: &Args) -> anyhow::Result<Fanout> {
    let tcp_timeout = Duration::from_secs_f64(args.tcp_timeout);
    let mut config = FanoutConfig {
        queue: args.queue,
        udp_drop: args.udp_drop,
        ..FanoutConfig::default()
    };
    for u in &args.udp {
        config
            .udp
            .push(Sink::udp(u.as_str()).with_context(|| format!("--udp {u}"))?);
    }
    if let Some(a) = &args.tcp {
        config.tcp.push(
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
        config.tcp.push(s);
    }
    Ok(Fanout::spawn(
        Sink::Writer(Box::new(std::io::stdout())),
        config,
    ))
}

/// What to compute per frame, and the calibration's image size.
fn monitor_options(args: &Args) -> anyhow::Result<(MonitorOptions, Option<(u32, u32)>)> {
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
    let marker_size = args
        .marker_size
        .map(|s| (s.value, s.symbol_or("cal").to_owned()));
    let options = MonitorOptions {
        reference: args.reference,
        model: args.in_plane,
        marker_size,
        camera,
    };
    Ok((options, calib_size))
}

/// The state of a live run.
struct Session {
    tracker: Tracker<Detector>,
    options: MonitorOptions,
    calib_size: Option<(u32, u32)>,
    time_base: TimeBase,
    json: bool,
    out: Fanout,
    first: Option<Instant>,
    last_time: Option<f64>,
    index: usize,
    reference_seen: usize,
    failed: bool,
    stdout_closed: bool,
}

impl Session {
    /// Handles one frame; false when stdout has closed (the run ends).
    fn frame(&mut self, arrival: Arrival) -> anyhow::Result<bool> {
        let first = *self.first.get_or_insert(arrival.arrived);
        let (index, name) = (self.index, arrival.name);
        let time = self
            .time_base
            .live_time(index, &name, arrival.arrived, first);
        self.index += 1;
        let image = match self.check(&name, time, arrival.image) {
            Ok(image) => image,
            Err(e) => {
                self.failed = true;
                let error = crate::errors::chain(&e);
                eprintln!("microfid: error: {name}: {error}");
                let line = MonitorLine::Error {
                    frame: name,
                    index,
                    error,
                };
                return Ok(!self.json || self.console(serde_json::to_string(&line)?));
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
        let text = if self.json {
            String::new()
        } else {
            human_line(&record, time, latency_ms)
        };
        let mut line = MonitorLine::Frame {
            record,
            latency_ms,
            udp_dropped: None,
        };
        let json = serde_json::to_string(&line)?;
        // With --udp-drop every datagram says how many were dropped before it.
        let udp_json = if self.out.drops_udp() {
            if let MonitorLine::Frame { udp_dropped, .. } = &mut line {
                *udp_dropped = Some(self.out.udp_dropped());
            }
            Some(serde_json::to_string(&line)?)
        } else {
            None
        };
        let failed_tcp = self.out.send_network(&json, udp_json);
        if let Some(stats) = failed_tcp {
            // Every TCP peer failed: say so, and keep tracking for the other outputs.
            self.failed = true;
            report_network("TCP", &stats);
        }
        Ok(self.console(if self.json { json } else { text }))
    }

    /// The frame as decoded, of the calibration's size, at a time after the previous one's.
    fn check(
        &self,
        name: &str,
        time: f64,
        image: microfid_io::Result<GrayImage>,
    ) -> anyhow::Result<GrayImage> {
        let image = image?;
        if let Some((w, h)) = self.calib_size
            && image.dimensions() != (w, h)
        {
            bail!(
                "the frame is {} × {} but the calibration is for {w} × {h}",
                image.width(),
                image.height()
            );
        }
        if self.time_base.sidecar.is_some() {
            check_times([("the previous frame", self.last_time), (name, Some(time))])?;
        }
        Ok(image)
    }

    fn console(&mut self, line: String) -> bool {
        let ok = self.out.send_console(line);
        self.stdout_closed |= !ok;
        ok
    }
}

/// The human line of a frame's record.
fn human_line(record: &MonitorRecord, time: f64, latency_ms: f64) -> String {
    let mut text = format!(
        "{:>5} t={time:.3}s {latency_ms:.1}ms ref {}:",
        record.index, record.reference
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
}

/// Runs `microfid monitor`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (options, calib_size) = monitor_options(args)?;
    let time_base = args.frames.time_base(false)?;
    let out = fanout(args)?;
    let detector =
        Detector::new(args.frames.detector_config()).context("detector configuration")?;
    let tracker = Tracker::new(detector, args.frames.tracker_config())?;
    let frames = source(args)?.spawn();
    let mut s = Session {
        tracker,
        options,
        calib_size,
        time_base,
        json: args.json,
        out,
        first: None,
        last_time: None,
        index: 0,
        reference_seen: 0,
        failed: false,
        stdout_closed: false,
    };
    let mut fatal = None;
    while let Ok(event) = frames.recv() {
        match event {
            SourceEvent::Frame(a) => {
                if !s.frame(a)? {
                    break;
                }
            }
            SourceEvent::Resynced { skipped, offset } => eprintln!(
                "microfid: warning: stdin: skipped {skipped} byte(s); next frame at byte {offset}"
            ),
            SourceEvent::Fatal(e) => {
                fatal = Some(fatal_context(args, e));
                break;
            }
        }
    }
    drop(frames);
    finish(args, s, fatal)
}

/// The error that ended the source, with what the user gave.
fn fatal_context(args: &Args, e: microfid_io::IoError) -> anyhow::Error {
    let e = anyhow::Error::from(e);
    match &args.watch {
        Some(dir) => e.context(format!("--watch {}: the folder is gone", dir.display())),
        None => e.context("stdin"),
    }
}

/// Flushes the outputs and reports how the run ended.
fn finish(args: &Args, s: Session, fatal: Option<anyhow::Error>) -> anyhow::Result<ExitCode> {
    let (index, mut failed) = (s.index, s.failed);
    let stats = s.out.finish();
    if let Some(t) = stats.tcp.filter(|t| t.errors > 0) {
        failed = true;
        report_network("TCP", &t);
    }
    if let Some(u) = stats.udp.filter(|u| u.errors > 0) {
        eprintln!(
            "microfid: warning: {} UDP send(s) failed ({})",
            u.errors,
            u.first_error.as_deref().unwrap_or("?")
        );
    }
    if stats.udp_dropped > 0 {
        eprintln!(
            "microfid: warning: {} UDP datagram(s) dropped (--udp-drop; each datagram's udp_dropped counts them)",
            stats.udp_dropped
        );
    }
    if let Some(e) = stats
        .console
        .first_error
        .or_else(|| s.stdout_closed.then(|| "closed".to_owned()))
    {
        bail!("cannot write to stdout: {e} (after {index} frame(s))");
    }
    if let Some(e) = fatal {
        return Err(e.context(format!("after {index} frame(s)")));
    }
    eprintln!("microfid: {index} frame(s) processed");
    if index > 0 && s.reference_seen == 0 {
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
