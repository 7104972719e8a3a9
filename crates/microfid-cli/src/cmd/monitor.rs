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
use std::time::Duration;

use anyhow::{Context, bail};
use microfid_detect::Detector;
use microfid_io::{
    ConsoleFormat, Delivery, Fanout, FanoutConfig, FrameSource, LiveMonitor, MonitorSummary, Sink,
    SourceEvent, WatchDir, error_text,
};
use microfid_track::{InPlaneModel, MonitorOptions, Tracker};

use super::displacement::FrameArgs;
use crate::images::expand_frames;
use microfid_units::Length;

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

/// Runs `microfid monitor`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let (options, calib_size) = monitor_options(args)?;
    let time_base = args.frames.time_base(false)?;
    let out = fanout(args)?;
    let detector =
        Detector::new(args.frames.detector_config()).context("detector configuration")?;
    let tracker = Tracker::new(detector, args.frames.tracker_config())?;
    let frames = source(args)?.spawn();
    let console = if args.json {
        ConsoleFormat::Json
    } else {
        ConsoleFormat::Human
    };
    let mut live = LiveMonitor::new(tracker, options, calib_size, time_base, console, out);
    let mut fatal = None;
    while let Ok(event) = frames.recv() {
        match event {
            SourceEvent::Frame(a) => {
                match live.frame(a)? {
                    Delivery::Sent => {}
                    // Every TCP peer failed: say so, and keep tracking for the other outputs.
                    Delivery::TcpFailed(stats) => report_network("TCP", &stats),
                    Delivery::Rejected { name, error } => {
                        eprintln!("microfid: error: {name}: {}", error_text(&error));
                    }
                }
                if live.console_closed() {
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
    finish(args, live.finish(), fatal)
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
fn finish(
    args: &Args,
    s: MonitorSummary,
    fatal: Option<anyhow::Error>,
) -> anyhow::Result<ExitCode> {
    let (index, mut failed, stats) = (s.frames, s.failed, s.outputs);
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
        .or_else(|| s.console_closed.then(|| "closed".to_owned()))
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
