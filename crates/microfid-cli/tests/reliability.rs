//! Issue 15: no panic, no hang, no lost record, and every bad input a clear error.
//!
//! Each test runs the real binary under a deadline (a hang fails the test instead of hanging
//! the suite). Closed pipes, full disks (`/dev/full`, directly or through a symlink named
//! like the output file) and slow readers are real ones.
// Test helpers panic on failure: that is how a test fails.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use microfid_synth::presets::{Nanopositioner, Waveform};

const BIN: &str = env!("CARGO_BIN_EXE_microfid");
const FRAME: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../testdata/frames/nanopositioner.png"
);

/// What a finished run gave.
struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

impl Run {
    /// Neither a panic (101, "panicked") nor an abort (killed by a signal).
    fn assert_no_panic(&self) {
        assert_ne!(self.code, Some(101), "panicked: {}", self.stderr);
        assert!(self.code.is_some(), "killed by a signal: {}", self.stderr);
        assert!(!self.stderr.contains("panicked"), "{}", self.stderr);
    }
}

/// Waits for a spawned child with a deadline, collecting its output on threads (so a full
/// pipe cannot block it); kills it and fails the test when the deadline passes.
fn finish(mut child: Child, deadline: Duration) -> Run {
    let collect = |r: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut s = Vec::new();
            if let Some(mut r) = r {
                let _ = r.read_to_end(&mut s);
            }
            String::from_utf8_lossy(&s).into_owned()
        })
    };
    let out = collect(
        child
            .stdout
            .take()
            .map(|s| Box::new(s) as Box<dyn Read + Send>),
    );
    let err = collect(
        child
            .stderr
            .take()
            .map(|s| Box::new(s) as Box<dyn Read + Send>),
    );
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("hung for more than {deadline:?}: {}", err.join().unwrap());
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    Run {
        code: status.code(),
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

/// Runs the binary with `args`, stdout to `stdout` (piped when `None`), no stdin.
fn run_to(args: &[&str], stdout: Option<Stdio>) -> Run {
    let child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .stdout(stdout.unwrap_or_else(Stdio::piped))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    finish(child, Duration::from_secs(120))
}

fn run(args: &[&str]) -> Run {
    run_to(args, None)
}

fn dev_full() -> Stdio {
    Stdio::from(
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap(),
    )
}

/// A binary PGM frame of `w × h` (a flat grey with one bright pixel at `k % w`).
fn pgm(w: u32, h: u32, k: u32) -> Vec<u8> {
    let mut out = format!("P5\n{w} {h}\n255\n").into_bytes();
    let mut px = vec![80u8; (w * h) as usize];
    px[(k % w) as usize] = 200;
    out.extend(px);
    out
}

/// A stream of `n` small frames, as a camera program would pipe them.
fn stream(n: u32) -> Vec<u8> {
    (0..n).flat_map(|k| pgm(16, 16, k)).collect()
}

/// Three rendered nanopositioner frames (640 × 480) in a temporary folder.
fn nano_frames() -> &'static (tempfile::TempDir, Vec<PathBuf>) {
    static F: OnceLock<(tempfile::TempDir, Vec<PathBuf>)> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let p = Nanopositioner {
            ids: [20, 2, 5],
            width: 640,
            height: 480,
            waveform: Waveform::Triangle,
            period_frames: 4.0,
            textured: false,
            ..Nanopositioner::default()
        };
        let paths = (0..3)
            .map(|i| {
                let path = dir.path().join(format!("n{i}.png"));
                let img = p.frame(i).unwrap().render_image().unwrap().to_gray8();
                img.save(&path).unwrap();
                path
            })
            .collect();
        (dir, paths)
    })
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

// ---------------------------------------------------------------- 1. stdout write errors

#[test]
fn stdout_on_a_full_disk_is_an_error_not_a_panic() {
    let f = nano_frames();
    let dir = tempfile::tempdir().unwrap();
    let synth_dir = dir.path().join("synth");
    let svg = dir.path().join("m.svg");
    let frames: Vec<&str> = f.1.iter().map(|p| s(p)).collect();
    let mut stability = vec!["stability", "--json", "--single-thread"];
    stability.extend(&frames);
    let mut displacement = vec![
        "displacement",
        "--json",
        "--reference",
        "2,5",
        "--reference-distance",
        "244.29um",
        "--moving",
        "20",
    ];
    displacement.extend(&frames);
    let cases: Vec<Vec<&str>> = vec![
        vec!["detect", "--json", FRAME],
        vec!["detect", FRAME],
        stability,
        displacement,
        vec!["marker", "--id", "3", "--output", s(&svg)],
        vec!["marker", "--json", "--id", "3", "--output", s(&svg)],
        vec![
            "synth",
            "--json",
            "--preset",
            "marker",
            "--output-dir",
            s(&synth_dir),
        ],
    ];
    for args in cases {
        let r = run_to(&args, Some(dev_full()));
        r.assert_no_panic();
        assert_eq!(r.code, Some(2), "{args:?}: {}", r.stderr);
        assert!(
            r.stderr.contains("cannot write to stdout"),
            "{args:?}: {}",
            r.stderr
        );
    }
}

#[test]
fn stdout_closed_early_is_an_error_not_a_panic() {
    // `detect --json | head -1`: the reader goes away after one line.
    let mut child = Command::new(BIN)
        .args(["detect", "--json"])
        .args(std::iter::repeat_n(FRAME, 40))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.contains("\"markers\""), "{first}");
    // The pipe's read end is closed here.
    let r = finish(child, Duration::from_secs(120));
    r.assert_no_panic();
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("cannot write to stdout"), "{}", r.stderr);
}

// ------------------------------------------------------- 2, 3, 21. numbers that mean nothing

#[test]
fn monitor_rejects_durations_and_queues_out_of_range() {
    for bad in [
        ["--idle-timeout", "inf"],
        ["--idle-timeout", "1e300"],
        ["--idle-timeout", "NaN"],
        ["--idle-timeout=-1", "--json"],
        ["--queue", "99999999999999"],
        ["--queue", "0"],
        ["--tcp-timeout", "0"],
        ["--reference", "2048"],
    ] {
        let mut args = vec!["monitor", "--watch", "."];
        args.extend(bad);
        let r = run(&args);
        r.assert_no_panic();
        assert_eq!(r.code, Some(2), "{bad:?}: {}", r.stderr);
        assert!(r.stderr.contains("invalid value"), "{bad:?}: {}", r.stderr);
    }
}

#[test]
fn detect_rejects_smoothing_that_means_nothing() {
    for bad in ["NaN", "-1", "inf", "21"] {
        let r = run(&["detect", "--smooth", bad, FRAME]);
        r.assert_no_panic();
        assert_eq!(r.code, Some(2), "{bad}: {}", r.stderr);
        assert!(r.stderr.contains("--smooth"), "{bad}: {}", r.stderr);
    }
}

// ------------------------------------------------------------ 4, 22. synth: memory and options

#[test]
fn synth_rejects_frame_counts_levels_and_prefixes_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    let out = s(dir.path());
    for (bad, says) in [
        (vec!["--frames", "0"], "--frames 0"),
        (vec!["--frames", "10000000"], "at most 1000000"),
        (vec!["--levels", "300,400"], "0 to 255"),
        (vec!["--levels", "200,100"], "below the bright"),
        (vec!["--prefix", "../x"], "--prefix"),
        (vec!["--prefix", "a/b"], "--prefix"),
    ] {
        let mut args = vec!["synth", "--preset", "marker", "--output-dir", out];
        args.extend(&bad);
        let r = run(&args);
        r.assert_no_panic();
        assert_eq!(r.code, Some(2), "{bad:?}: {}", r.stderr);
        assert!(r.stderr.contains(says), "{bad:?}: {}", r.stderr);
    }
    assert!(
        !dir.path().join("..").join("x0000.png").exists(),
        "nothing written outside --output-dir"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn synth_frames_are_built_one_at_a_time() {
    // 3000 frames: the first frame is written long before the last scene would have been
    // built; kill the run once a few frames exist (memory stays that of one frame).
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(BIN)
        .args([
            "synth",
            "--preset",
            "clutter",
            "--frames",
            "3000",
            "--output-dir",
        ])
        .arg(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !dir.path().join("frame0001.png").exists() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no frame written"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

#[test]
fn synth_scene_larger_than_the_frame_limit_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("big.json");
    let r = run(&[
        "synth",
        "--preset",
        "marker",
        "--write-scene",
        "--output",
        s(&dir.path().join("m.png")),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let text = std::fs::read_to_string(dir.path().join("m.scene.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["camera"]["width"] = 16384.into();
    v["camera"]["height"] = 16384.into();
    std::fs::write(&scene, v.to_string()).unwrap();
    let r = run(&[
        "synth",
        "--scene",
        s(&scene),
        "--output-dir",
        s(&dir.path().join("o")),
    ]);
    r.assert_no_panic();
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("8192 × 8192"), "{}", r.stderr);
}

// ------------------------------------------------------- 5. unbounded reads of frame files

#[test]
fn frames_from_endless_devices_are_refused_with_the_limit() {
    for cmd in [
        vec!["stability", "/dev/zero"],
        vec![
            "displacement",
            "--reference",
            "1,2",
            "--reference-distance",
            "1um",
            "--moving",
            "3",
            "/dev/zero",
        ],
        vec!["monitor", "/dev/zero"],
        vec!["detect", "/dev/zero"],
    ] {
        let r = run(&cmd);
        r.assert_no_panic();
        assert_eq!(r.code, Some(1), "{cmd:?}: {}", r.stderr);
        assert!(
            r.stderr.contains("larger than 256 MiB"),
            "{cmd:?}: {}",
            r.stderr
        );
    }
}

// -------------------------------------------------------------------- 6, 15. watched folders

fn spawn_watch(dir: &Path, extra: &[&str]) -> Child {
    let mut child = Command::new(BIN)
        .args(["monitor", "--json", "--watch"])
        .arg(dir)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for "watching" on stderr, then hand stderr back to the collector.
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert!(line.contains("watching"), "{line}");
    child.stderr = None;
    std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = err.read_to_string(&mut rest);
    });
    child
}

#[test]
fn watch_ends_at_its_idle_timeout_despite_an_empty_file() {
    let dir = tempfile::tempdir().unwrap();
    let child = spawn_watch(dir.path(), &["--idle-timeout", "1"]);
    std::fs::write(dir.path().join("empty.png"), b"").unwrap();
    let start = Instant::now();
    let r = finish(child, Duration::from_secs(20));
    assert!(start.elapsed() < Duration::from_secs(10));
    // Nothing arrived: a run that produced nothing is not a success.
    assert_eq!(r.code, Some(1));
}

#[test]
fn watch_waits_for_half_written_files_rereads_replaced_ones_and_reads_ppm() {
    let f = nano_frames();
    let png = std::fs::read(&f.1[0]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let child = spawn_watch(dir.path(), &["--idle-timeout", "2"]);
    // Written in two halves with a pause longer than the poll interval.
    let path = dir.path().join("a.png");
    {
        let mut file = std::fs::File::create(&path).unwrap();
        file.write_all(&png[..png.len() / 2]).unwrap();
        file.flush().unwrap();
        std::thread::sleep(Duration::from_millis(300));
        file.write_all(&png[png.len() / 2..]).unwrap();
    }
    std::thread::sleep(Duration::from_millis(500));
    // Replaced under the same name (another frame).
    let other = std::fs::read(&f.1[2]).unwrap();
    std::fs::write(dir.path().join("a.tmp"), &other).unwrap();
    std::fs::rename(dir.path().join("a.tmp"), &path).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    // A PPM frame.
    let img = image::open(&f.1[1]).unwrap().to_rgb8();
    img.save(dir.path().join("c.ppm")).unwrap();
    let r = finish(child, Duration::from_secs(60));
    let lines: Vec<serde_json::Value> = r
        .stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let names: Vec<&str> = lines.iter().map(|l| l["frame"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 3, "{names:?}\n{}", r.stdout);
    assert!(names[0].ends_with("a.png") && names[1].ends_with("a.png"));
    assert!(names[2].ends_with("c.ppm"));
    for l in &lines {
        assert!(l.get("error").is_none(), "{l}");
        assert_eq!(l["markers_seen"].as_array().unwrap().len(), 3, "{l}");
    }
    assert_eq!(r.code, Some(0));
}

#[test]
fn watch_of_a_deleted_folder_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let watched = dir.path().join("w");
    std::fs::create_dir(&watched).unwrap();
    let child = spawn_watch(&watched, &["--idle-timeout", "30"]);
    std::thread::sleep(Duration::from_millis(200));
    std::fs::remove_dir(&watched).unwrap();
    let r = finish(child, Duration::from_secs(20));
    assert_ne!(r.code, Some(0));
    r.assert_no_panic();
}

// --------------------------------------------------------------- 7, 9, 10. monitor output

fn spawn_monitor(args: &[&str], stdout: Stdio) -> Child {
    Command::new(BIN)
        .arg("monitor")
        .args(args)
        .arg("-")
        .stdin(Stdio::piped())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn feed(child: &mut Child, bytes: Vec<u8>) -> std::thread::JoinHandle<()> {
    let mut stdin = child.stdin.take().unwrap();
    std::thread::spawn(move || {
        let _ = stdin.write_all(&bytes);
    })
}

#[test]
fn monitor_into_a_slow_pipe_loses_no_record() {
    let n = 600;
    let mut child = spawn_monitor(&["--json", "--queue", "4"], Stdio::piped());
    let feeder = feed(&mut child, stream(n));
    let out = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut indices = Vec::new();
        for (k, line) in BufReader::new(out).lines().enumerate() {
            if k < 100 {
                std::thread::sleep(Duration::from_millis(3)); // a slow consumer
            }
            let v: serde_json::Value = serde_json::from_str(&line.unwrap()).unwrap();
            indices.push(v["index"].as_u64().unwrap());
        }
        indices
    });
    let r = finish(child, Duration::from_secs(120));
    feeder.join().unwrap();
    let indices = reader.join().unwrap();
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(indices, (0..u64::from(n)).collect::<Vec<_>>());
    assert!(!r.stderr.contains("dropped"), "{}", r.stderr);
}

#[test]
fn monitor_into_a_file_loses_no_record() {
    let n = 3000;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.jsonl");
    let mut child = spawn_monitor(
        &["--json", "--queue", "1"],
        Stdio::from(std::fs::File::create(&out).unwrap()),
    );
    let feeder = feed(&mut child, stream(n));
    let r = finish(child, Duration::from_secs(120));
    feeder.join().unwrap();
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().count(), n as usize);
}

#[test]
fn monitor_stdout_write_errors_fail_the_run() {
    let mut child = spawn_monitor(&["--json"], dev_full());
    let feeder = feed(&mut child, stream(50));
    let r = finish(child, Duration::from_secs(60));
    feeder.join().unwrap();
    r.assert_no_panic();
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("cannot write to stdout"), "{}", r.stderr);
}

#[test]
fn monitor_tcp_peer_that_stops_reading_does_not_hang() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    // Accept, then never read.
    let holder = std::thread::spawn(move || listener.accept().map(|(c, _)| c));
    let mut child = spawn_monitor(
        &["--tcp", &addr, "--tcp-timeout", "1", "--queue", "8"],
        Stdio::null(),
    );
    // Far more than the socket buffers hold.
    let feeder = feed(&mut child, stream(30_000));
    let start = Instant::now();
    let r = finish(child, Duration::from_secs(120));
    let _conn = holder.join().unwrap();
    feeder.join().unwrap();
    r.assert_no_panic();
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("TCP output"), "{}", r.stderr);
    assert!(start.elapsed() < Duration::from_secs(100));
}

#[test]
fn monitor_tcp_listen_client_that_stops_reading_does_not_hang() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let addr = format!("127.0.0.1:{port}");
    let mut child = spawn_monitor(
        &["--tcp-listen", &addr, "--tcp-timeout", "1"],
        Stdio::null(),
    );
    let start = Instant::now();
    let client = loop {
        match std::net::TcpStream::connect(&addr) {
            Ok(c) => break c,
            Err(_) if start.elapsed() < Duration::from_secs(20) => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => panic!("{e}"),
        }
    };
    let feeder = feed(&mut child, stream(30_000));
    let r = finish(child, Duration::from_secs(120));
    feeder.join().unwrap();
    drop(client);
    r.assert_no_panic();
    assert_eq!(r.code, Some(0), "a stuck client is dropped: {}", r.stderr);
}

// ---------------------------------------------------- 10. small files on a full disk

#[test]
fn artwork_and_frames_on_a_full_disk_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["m.png", "m.gds", "m.svg"] {
        let link = dir.path().join(name);
        std::os::unix::fs::symlink("/dev/full", &link).unwrap();
        let r = run(&["marker", "--id", "3", "--output", s(&link)]);
        r.assert_no_panic();
        assert_eq!(r.code, Some(2), "{name}: {}", r.stderr);
        assert!(r.stderr.contains("No space left"), "{name}: {}", r.stderr);
    }
    let out = dir.path().join("synth");
    std::fs::create_dir(&out).unwrap();
    std::os::unix::fs::symlink("/dev/full", out.join("frame0000.png")).unwrap();
    let r = run(&["synth", "--preset", "marker", "--output-dir", s(&out)]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("No space left"), "{}", r.stderr);
}

// ------------------------------------------------------------- 11, 12, 13. detect inputs

#[test]
fn detect_config_file_values_are_kept_and_unknown_keys_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("cfg.json");
    // A smallest side larger than every marker: nothing is found, unless the command-line
    // default overwrote the file's value.
    std::fs::write(&cfg, r#"{"min_side_px": 5000, "polarity": "dark"}"#).unwrap();
    let r = run(&["detect", "--json", "--config", s(&cfg), FRAME]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(r.stdout.trim()).unwrap();
    assert_eq!(v["markers"].as_array().unwrap().len(), 0, "{v}");
    // An option given on the command line still overrides the file.
    let r = run(&[
        "detect",
        "--json",
        "--config",
        s(&cfg),
        "--min-side",
        "12",
        "--polarity",
        "auto",
        FRAME,
    ]);
    let v: serde_json::Value = serde_json::from_str(r.stdout.trim()).unwrap();
    assert_eq!(v["markers"].as_array().unwrap().len(), 3, "{v}");
    std::fs::write(&cfg, r#"{"min_side": 20}"#).unwrap();
    let r = run(&["detect", "--config", s(&cfg), FRAME]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr.contains("unknown field `min_side`"),
        "{}",
        r.stderr
    );
}

#[test]
fn detect_overlays_of_images_with_the_same_name_do_not_collide() {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["a", "b"] {
        std::fs::create_dir(dir.path().join(sub)).unwrap();
        std::fs::copy(FRAME, dir.path().join(sub).join("x.png")).unwrap();
    }
    let out = dir.path().join("ov");
    let r = run(&[
        "detect",
        "--json",
        "--overlay-dir",
        s(&out),
        s(&dir.path().join("a/x.png")),
        s(&dir.path().join("b/x.png")),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let overlays: Vec<String> = r
        .stdout
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["overlay"].as_str().unwrap().to_owned()
        })
        .collect();
    assert_eq!(overlays.len(), 2);
    assert_ne!(overlays[0], overlays[1]);
    assert!(overlays.iter().all(|o| Path::new(o).exists()));
}

#[test]
fn detect_truncated_jpeg_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let jpg = dir.path().join("f.jpg");
    image::open(FRAME).unwrap().to_luma8().save(&jpg).unwrap();
    let bytes = std::fs::read(&jpg).unwrap();
    let cut = dir.path().join("cut.jpg");
    std::fs::write(&cut, &bytes[..bytes.len() * 3 / 5]).unwrap();
    let r = run(&["detect", "--json", s(&jpg), s(&cut)]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    let lines: Vec<serde_json::Value> = r
        .stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines[0].get("error").is_none());
    assert!(
        lines[1]["error"]
            .as_str()
            .unwrap()
            .contains("truncated JPEG"),
        "{}",
        lines[1]
    );
}

// ------------------------------------------------------------------ 16. calibration files

fn calib_file(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

#[test]
fn calibration_files_are_checked_and_named_in_errors() {
    let dir = tempfile::tempdir().unwrap();
    let k = r#""camera_matrix": [[900, 0, 320], [0, 900, 240], [0, 0, 1]], "dist_coeffs": [0, 0, 0, 0, 0]"#;
    let cases = [
        ("nosize.json", format!("{{{k}}}"), "image_size"),
        ("zero.json", format!(r#"{{"image_size": [0, 480], {k}}}"#), "image_size"),
        (
            "focal.json",
            r#"{"image_size": [640, 480], "camera_matrix": [[1e300, 0, 320], [0, 1e300, 240], [0, 0, 1]], "dist_coeffs": [0, 0, 0, 0, 0]}"#.to_owned(),
            "focal length",
        ),
        (
            "pp.json",
            r#"{"image_size": [640, 480], "camera_matrix": [[900, 0, 5000], [0, 900, 240], [0, 0, 1]], "dist_coeffs": [0, 0, 0, 0, 0]}"#.to_owned(),
            "principal point",
        ),
    ];
    for (name, body, says) in cases {
        let p = calib_file(dir.path(), name, &body);
        let r = run(&["detect", "--calib", s(&p), "--marker-size", "30um", FRAME]);
        r.assert_no_panic();
        assert_eq!(r.code, Some(2), "{name}: {}", r.stderr);
        assert!(r.stderr.contains(says), "{name}: {}", r.stderr);
        assert!(r.stderr.contains(name), "names the file: {}", r.stderr);
    }
}

#[test]
fn poses_that_are_not_numbers_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = calib_file(
        dir.path(),
        "c.json",
        r#"{"image_size": [1600, 1200], "camera_matrix": [[2000, 0, 800], [0, 2000, 600], [0, 0, 1]], "dist_coeffs": [0, 0, 0, 0, 0]}"#,
    );
    let r = run(&[
        "detect",
        "--json",
        "--calib",
        s(&p),
        "--marker-size",
        "1e300um",
        FRAME,
    ]);
    r.assert_no_panic();
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        r.stderr.contains("not a finite number") || r.stderr.contains("no pose"),
        "{}",
        r.stderr
    );
}

#[test]
fn monitor_with_a_calibration_for_another_image_size_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let p = calib_file(
        dir.path(),
        "c.json",
        r#"{"image_size": [640, 480], "camera_matrix": [[900, 0, 320], [0, 900, 240], [0, 0, 1]], "dist_coeffs": [0, 0, 0, 0, 0]}"#,
    );
    let r = run(&[
        "monitor",
        "--json",
        "--calib",
        s(&p),
        "--marker-size",
        "30um",
        FRAME,
    ]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        r.stdout.contains("the calibration is for 640 × 480"),
        "{}",
        r.stdout
    );
}

// --------------------------------------------------------------- 19, 20. IDs and times

#[test]
fn ids_above_2047_are_refused() {
    for args in [
        vec![
            "displacement",
            "--reference",
            "1,2",
            "--reference-distance",
            "1um",
            "--moving",
            "2048",
            FRAME,
        ],
        vec![
            "displacement",
            "--reference",
            "1,4000",
            "--reference-distance",
            "1um",
            "--moving",
            "3",
            FRAME,
        ],
        vec![
            "stability",
            "--reference",
            "1,4000",
            "--reference-distance",
            "1um",
            FRAME,
        ],
    ] {
        let r = run(&args);
        assert_eq!(r.code, Some(2), "{args:?}: {}", r.stderr);
        assert!(r.stderr.contains("0 to 2047"), "{args:?}: {}", r.stderr);
    }
}

#[test]
fn runs_that_measure_nothing_fail() {
    // The markers named are not in the frame: no displacement at all.
    let r = run(&[
        "displacement",
        "--reference",
        "100,101",
        "--reference-distance",
        "1um",
        "--moving",
        "102",
        FRAME,
    ]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(r.stderr.contains("no frame"), "{}", r.stderr);
}

#[test]
fn bad_timestamps_are_refused() {
    let f = nano_frames();
    let dir = tempfile::tempdir().unwrap();
    for (name, body, says) in [
        ("nan.csv", "n0.png,nan\nn1.png,1\n", "finite"),
        ("dup.csv", "n0.png,0\nn0.png,1\n", "two times"),
        ("dec.csv", "n0.png,2\nn1.png,1\n", "increase"),
        ("same.csv", "n0.png,1\nn1.png,1\n", "increase"),
    ] {
        let p = calib_file(dir.path(), name, body);
        let r = run(&["stability", "--timestamps", s(&p), s(&f.1[0]), s(&f.1[1])]);
        assert_eq!(r.code, Some(2), "{name}: {}", r.stderr);
        assert!(r.stderr.contains(says), "{name}: {}", r.stderr);
    }
}

// --------------------------------------------------------------------- 22, 23. messages

#[test]
fn marker_rejects_cells_and_layers_that_make_no_artwork() {
    let dir = tempfile::tempdir().unwrap();
    let gds = dir.path().join("m.gds");
    for (bad, says) in [
        (vec!["--cell", "1e-300um"], "1 nm to 1 m"),
        (vec!["--layer=-1"], "invalid value"),
        (vec!["--datatype=-3"], "invalid value"),
    ] {
        let mut args = vec!["marker", "--id", "3", "--output", s(&gds)];
        args.extend(&bad);
        let r = run(&args);
        assert_eq!(r.code, Some(2), "{bad:?}: {}", r.stderr);
        assert!(r.stderr.contains(says), "{bad:?}: {}", r.stderr);
    }
    assert!(!gds.exists());
}

#[test]
fn messages_state_the_real_bounds_once_and_only_on_stderr() {
    let r = run(&["detect", "--min-side", "1e9", FRAME]);
    assert_eq!(r.code, Some(2));
    assert!(r.stderr.contains("[4, 1e6]"), "{}", r.stderr);
    // A missing file: said once, on stderr only.
    let r = run(&["detect", "/nonexistent/p.png"]);
    assert_eq!(r.code, Some(1));
    assert_eq!(r.stderr.matches("No such file").count(), 1, "{}", r.stderr);
    assert_eq!(
        r.stderr.matches("/nonexistent/p.png").count(),
        1,
        "{}",
        r.stderr
    );
    assert!(r.stdout.is_empty(), "{}", r.stdout);
}

// ---------------------------------------------------------------- 18, 23. calibrate inputs

#[test]
fn calibrate_counts_the_same_image_once_and_refuses_bad_guesses() {
    let dir = tempfile::tempdir().unwrap();
    let view = dir.path().join("v.png");
    let r = run(&["synth", "--preset", "chessboard", "--output", s(&view)]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let copy = dir.path().join("copy.png");
    std::fs::copy(&view, &copy).unwrap();
    let mut args = vec!["calibrate", "--board", "chessboard:9x6:25mm"];
    for _ in 0..7 {
        args.push(s(&view));
    }
    args.push(s(&copy));
    let r = run(&args);
    r.assert_no_panic();
    assert_eq!(
        r.code,
        Some(2),
        "one distinct view cannot calibrate: {}",
        r.stderr
    );
    assert!(r.stderr.contains("the same image as"), "{}", r.stderr);
    // A guess with the principal point outside the image.
    let guess = calib_file(
        dir.path(),
        "guess.json",
        r#"{"image_size": [640, 480], "camera_matrix": [[900, 0, -50], [0, 900, 240], [0, 0, 1]], "dist_coeffs": [0, 0, 0, 0, 0]}"#,
    );
    let r = run(&[
        "calibrate",
        "--board",
        "chessboard:9x6:25mm",
        "--guess",
        s(&guess),
        s(&view),
    ]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr.contains("principal point") && r.stderr.contains("guess.json"),
        "{}",
        r.stderr
    );
    // The real bounds of a chessboard.
    let r = run(&["calibrate", "--board", "chessboard:1000000x2:1mm", s(&view)]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("at most 100000"), "{}", r.stderr);
}

#[test]
fn plot_errors_are_plain_words() {
    let f = nano_frames();
    let r = run(&[
        "displacement",
        "--reference",
        "2,5",
        "--reference-distance",
        "244.29um",
        "--moving",
        "20",
        "--plot",
        "/nonexistent/dir/p.png",
        s(&f.1[0]),
        s(&f.1[1]),
    ]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(
        r.stderr
            .contains("--plot: cannot write /nonexistent/dir/p.png"),
        "{}",
        r.stderr
    );
    assert!(!r.stderr.contains("Os {"), "Debug text: {}", r.stderr);
}

// ------------------------------------------- results that mean nothing are said so (issue 18)

#[test]
fn meaningless_results_are_warned_and_time_bases_stated() {
    let f = nano_frames();
    let frames: Vec<&str> = f.1.iter().map(|p| s(p)).collect();
    // Marker 20 moves in these frames: its "jitter" is the motion.
    let mut args = vec!["stability", "--json", "--single-thread", "--fps", "10"];
    args.extend(&frames);
    let r = run(&args);
    r.assert_no_panic();
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(r.stderr.contains("marker(s) 20 moved"), "{}", r.stderr);
    assert!(
        r.stderr.contains("frame times: 10 frames per second"),
        "{}",
        r.stderr
    );
    let v: serde_json::Value = serde_json::from_str(r.stdout.trim()).unwrap();
    assert_eq!(v["moving_ids"], serde_json::json!([20]));
    // Without a rate or a sidecar the modification times are used, and said to be.
    let mut args = vec!["stability", "--json", "--single-thread"];
    args.extend(&frames);
    assert!(
        run(&args)
            .stderr
            .contains("frame times: file modification times")
    );
    // A reference marker that no frame shows.
    let mut args = vec!["monitor", "--reference", "7", "--fps", "10"];
    args.extend(&frames);
    let r = run(&args);
    r.assert_no_panic();
    assert!(
        r.stderr.contains("reference marker 7 was never seen"),
        "{}",
        r.stderr
    );
    let mut args = vec!["monitor", "--reference", "2", "--fps", "10"];
    args.extend(&frames);
    assert!(!run(&args).stderr.contains("never seen"));
}

#[test]
fn a_layout_of_another_sheet_is_not_overwritten_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.png");
    let b = dir.path().join("b.png");
    let layout = dir.path().join("LAYOUT.json");
    let sheet = |ids: &str, out: &Path, force: bool| {
        let mut args = vec!["marker", "--ids", ids, "--cols", "2", "--cell-px", "4"];
        args.extend(["--output", s(out)]);
        if force {
            args.push("--force");
        }
        run(&args)
    };
    assert_eq!(sheet("0-3", &a, false).code, Some(0));
    let first = std::fs::read_to_string(&layout).unwrap();
    // The same sheet again keeps its layout.
    assert_eq!(sheet("0-3", &a, false).code, Some(0));
    let r = sheet("4-7", &b, false);
    r.assert_no_panic();
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("describes another layout"),
        "{}",
        r.stderr
    );
    assert_eq!(std::fs::read_to_string(&layout).unwrap(), first);
    assert!(!b.exists(), "the artwork is not written without its layout");
    assert_eq!(sheet("4-7", &b, true).code, Some(0));
    assert_ne!(std::fs::read_to_string(&layout).unwrap(), first);
}

#[test]
fn human_detect_output_gives_units_and_reference_offsets() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let calib = seq.join("calib.json");
    let r = run(&[
        "synth",
        "--preset",
        "nanopositioner",
        "--frames",
        "1",
        "--output-dir",
        s(&seq),
        "--calib-out",
        s(&calib),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let frame = seq.join("frame0000.png");
    let r = run(&[
        "detect",
        "--calib",
        s(&calib),
        "--marker-size",
        "48um",
        "--reference",
        "2",
        s(&frame),
    ]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(r.stdout.matches(") um  reproj").count(), 3, "{}", r.stdout);
    // Markers 5 and 20 relative to 2; 5 lies 244.29 µm along the reference's X axis.
    assert!(r.stdout.contains("relative to 2 (244."), "{}", r.stdout);
    assert_eq!(r.stdout.matches("relative to 2").count(), 2, "{}", r.stdout);
}

#[test]
fn every_command_expands_a_quoted_glob() {
    let f = nano_frames();
    let dir = f.0.path();
    let glob = format!("{}/n*.png", dir.display());
    let r = run(&["detect", "--json", &glob]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(r.stdout.lines().count(), 3, "{}", r.stdout);
    let r = run(&["stability", "--json", "--single-thread", &glob]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let nothing = format!("{}/none*.png", dir.display());
    let r = run(&["detect", &nothing]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    assert!(r.stderr.contains("no frame matches"), "{}", r.stderr);
}
