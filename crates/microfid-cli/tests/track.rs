//! End-to-end tests of `microfid displacement`, `stability` and `monitor` on rendered
//! nanopositioner frames (ground truth from `microfid-synth`), including the network output on
//! loopback.
// Test helpers (frame rendering, JSON parsing) panic on failure: that is how a test fails.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use microfid_synth::Object;
use microfid_synth::presets::{Nanopositioner, Waveform};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_microfid");
/// IDs of A (moving), B and C (fixed).
const A: u16 = 20;
const B: u16 = 2;
const C: u16 = 5;
const FRAMES: usize = 6;

/// A small nanopositioner (640 × 480, 0.74 µm/px) moving by 17.731 µm over the frames.
fn preset(waveform: Waveform) -> Nanopositioner {
    Nanopositioner {
        ids: [A, B, C],
        width: 640,
        height: 480,
        waveform,
        period_frames: 2.0 * (FRAMES as f64 - 1.0),
        textured: false,
        ..Nanopositioner::default()
    }
}

struct Frames {
    _dir: tempfile::TempDir,
    moving: Vec<PathBuf>,
    still: Vec<PathBuf>,
    /// Frame 2 of the moving sequence without marker A.
    no_a: PathBuf,
    corrupt: PathBuf,
    /// Frame 4 of the moving sequence rendered at 720 × 540 (everything shifted by (40, 30) px).
    resized: PathBuf,
}

fn frames() -> &'static Frames {
    static F: OnceLock<Frames> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let render = |p: &Nanopositioner, i: usize, path: &Path, drop_a: bool| {
            let mut scene = p.frame(i).unwrap();
            if drop_a {
                scene
                    .objects
                    .retain(|o| !matches!(o, Object::Marker(m) if m.id == A));
            }
            scene.render_image().unwrap().to_gray8().save(path).unwrap();
        };
        let moving_p = preset(Waveform::Triangle);
        let still_p = preset(Waveform::Static);
        let moving: Vec<PathBuf> = (0..FRAMES)
            .map(|i| {
                let p = dir.path().join(format!("m{i:02}.png"));
                render(&moving_p, i, &p, false);
                p
            })
            .collect();
        let still: Vec<PathBuf> = (0..FRAMES)
            .map(|i| {
                let p = dir.path().join(format!("s{i:02}.pgm"));
                render(&still_p, i, &p, false);
                p
            })
            .collect();
        let no_a = dir.path().join("no_a.png");
        render(&moving_p, 2, &no_a, true);
        let corrupt = dir.path().join("corrupt.png");
        std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let resized = dir.path().join("resized.png");
        let big = Nanopositioner {
            width: 720,
            height: 540,
            ..moving_p.clone()
        };
        render(&big, 4, &resized, false);
        Frames {
            _dir: dir,
            moving,
            still,
            no_a,
            corrupt,
            resized,
        }
    })
}

fn json_lines(stdout: &[u8]) -> Vec<Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad JSON line {l}: {e}")))
        .collect()
}

#[test]
fn displacement_json_matches_ground_truth() {
    let f = frames();
    let truth = preset(Waveform::Triangle);
    let out = Command::new(BIN)
        .args(["displacement", "--json", "--reference", &format!("{B},{C}")])
        .args([
            "--reference-distance",
            "244.29um",
            "--moving",
            &A.to_string(),
            "--fps",
            "10",
        ])
        .args(&f.moving)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), FRAMES + 1);
    let mut max_err: f64 = 0.0;
    for (i, l) in lines[..FRAMES].iter().enumerate() {
        assert_eq!(l["index"], i);
        assert_eq!(l["unit"], "um");
        assert!(
            l["frame"]
                .as_str()
                .unwrap()
                .ends_with(&format!("m{i:02}.png"))
        );
        let d = l["displacement"].as_f64().unwrap();
        let expected = truth.displacement(i) - truth.displacement(0);
        max_err = max_err.max((d - expected).abs());
        let scale = l["scale_um_per_px"].as_f64().unwrap();
        assert!((scale / 0.74 - 1.0).abs() < 2e-3, "scale {scale}");
        let mut seen: Vec<u64> = l["markers_seen"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        seen.sort_unstable();
        assert_eq!(seen, vec![u64::from(B), u64::from(C), u64::from(A)]);
        assert!((l["time"].as_f64().unwrap() - i as f64 / 10.0).abs() < 1e-12);
    }
    // 0.1 µm = 0.14 px at 0.74 µm/px: loose enough for any sane detector.
    assert!(max_err < 0.1, "max displacement error {max_err} µm");
    let s = &lines[FRAMES]["summary"];
    assert_eq!(s["frames"], FRAMES);
    assert!((s["range"].as_f64().unwrap() - 17.731).abs() < 0.2, "{s}");
}

#[test]
fn displacement_reports_missing_markers_and_bad_frames_and_writes_csv_and_plot() {
    let f = frames();
    let dir = tempfile::tempdir().unwrap();
    let (csv, plot) = (dir.path().join("d.csv"), dir.path().join("d.png"));
    let out = Command::new(BIN)
        .args(["displacement", "--json", "--reference", &format!("{B},{C}")])
        .args([
            "--reference-distance",
            "0.24429mm",
            "--moving",
            &A.to_string(),
            "--axis",
            "x",
        ])
        .arg("--csv")
        .arg(&csv)
        .arg("--plot")
        .arg(&plot)
        .arg(&f.moving[0])
        .arg(&f.no_a)
        .arg(&f.corrupt)
        .arg(&f.moving[3])
        .arg(&f.resized)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "a corrupt frame makes the exit code 1"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("corrupt.png"), "{stderr}");
    assert!(
        stderr.contains("resized.png") && stderr.contains("720x540"),
        "{stderr}"
    );
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 6);
    assert_eq!(lines[0]["unit"], "mm");
    assert!(lines[1]["displacement"].is_null());
    assert_eq!(lines[1]["missing"], serde_json::json!([A]));
    assert!(lines[2]["error"].is_string());
    let d3 = lines[3]["displacement"].as_f64().unwrap();
    let truth = preset(Waveform::Triangle);
    assert!((d3 - truth.displacement(3) * 1e-3).abs() < 1e-4, "{d3} mm");
    // A frame of another size is flagged and still measured (the fixed markers calibrate it).
    assert!(
        lines[4]["warning"].as_str().unwrap().contains("differs"),
        "{}",
        lines[4]
    );
    let d4 = lines[4]["displacement"].as_f64().unwrap();
    assert!((d4 - truth.displacement(4) * 1e-3).abs() < 1e-4, "{d4} mm");
    // A marker that disappears and comes back is reported as dropped and reacquired.
    let events = |l: &Value| l["events"].as_array().cloned().unwrap_or_default();
    assert!(
        events(&lines[1])
            .iter()
            .any(|e| e["id"] == A && e["event"] == "dropped"),
        "{}",
        lines[1]
    );
    assert!(
        events(&lines[3])
            .iter()
            .any(|e| e["id"] == A && e["event"] == "reacquired"),
        "{}",
        lines[3]
    );
    assert_eq!(lines[5]["summary"]["frames"], 3);
    let csv_text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(csv_text.lines().count(), 6);
    assert!(csv_text.starts_with("index,frame,time_s,displacement_mm"));
    let png = image::open(&plot).unwrap();
    assert_eq!((png.width(), png.height()), (1000, 600));
}

#[test]
fn stability_of_static_markers_is_small_and_physical() {
    let f = frames();
    let out = Command::new(BIN)
        .args([
            "stability",
            "--json",
            "--reference",
            &format!("{B},{C}"),
            "--reference-distance",
            "244.29um",
        ])
        .args(&f.still)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], FRAMES);
    assert!((v["scale_um_per_px"].as_f64().unwrap() / 0.74 - 1.0).abs() < 2e-3);
    let markers = v["markers"].as_array().unwrap();
    assert_eq!(markers.len(), 3);
    for m in markers {
        assert_eq!(m["samples"], FRAMES);
        let s = m["sigma_px"].as_f64().unwrap();
        assert!(s > 0.0 && s < 0.05, "static marker jitter {s} px");
        assert!(
            (m["sigma_um"].as_f64().unwrap() - s * v["scale_um_per_px"].as_f64().unwrap()).abs()
                < 1e-12
        );
    }
    let counts = v["by_count"].as_array().unwrap();
    assert_eq!(counts.len(), 3);
    assert_eq!(counts[1]["subsets"], 3);
    assert!(!v["allan"].as_array().unwrap().is_empty());
}

fn check_monitor_record(v: &Value, index: usize) {
    assert_eq!(v["index"], index);
    assert_eq!(v["reference"], B);
    assert_eq!(v["reference_seen"], true);
    assert!(v["latency_ms"].as_f64().unwrap() >= 0.0);
    let markers = v["markers"].as_array().unwrap();
    let c = markers.iter().find(|m| m["id"] == C).unwrap();
    // C is 244.29 µm = 30.536 cells of 8 µm along B's X axis from B's centre (3, 3).
    let p = c["position_cells"].as_array().unwrap();
    assert!(
        (p[0].as_f64().unwrap() - (3.0 + 244.29 / 8.0)).abs() < 0.05,
        "{c}"
    );
    assert!((p[1].as_f64().unwrap() - 3.0).abs() < 0.05, "{c}");
    assert!(c["rotation_deg"].as_f64().unwrap().abs() < 0.5);
}

#[test]
fn monitor_streams_to_udp_and_tcp_on_loopback() {
    let f = frames();
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let tcp = TcpListener::bind("127.0.0.1:0").unwrap();
    let tcp_addr = tcp.local_addr().unwrap();
    let accept = std::thread::spawn(move || {
        let (conn, _) = tcp.accept().unwrap();
        conn.set_read_timeout(Some(Duration::from_secs(20)))
            .unwrap();
        BufReader::new(conn)
            .lines()
            .map(Result::unwrap)
            .collect::<Vec<String>>()
    });
    let out = Command::new(BIN)
        .args(["monitor", "--json", "--reference", &B.to_string()])
        .args([
            "--udp",
            &udp.local_addr().unwrap().to_string(),
            "--tcp",
            &tcp_addr.to_string(),
        ])
        .args(&f.moving[..3])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = json_lines(&out.stdout);
    assert_eq!(stdout.len(), 3);
    let mut buf = [0u8; 65536];
    for i in 0..3 {
        let n = udp.recv(&mut buf).unwrap();
        let v: Value = serde_json::from_slice(&buf[..n]).unwrap();
        check_monitor_record(&v, i);
    }
    let tcp_lines = accept.join().unwrap();
    assert_eq!(tcp_lines.len(), 3);
    for (i, l) in tcp_lines.iter().enumerate() {
        check_monitor_record(&serde_json::from_str(l).unwrap(), i);
    }
    assert_eq!(
        stdout[0]["events"].as_array().unwrap().len(),
        3,
        "three markers acquired"
    );
}

/// Runs `monitor --json --reference B --fps 5 -` on `stream` as stdin and returns its output
/// and stderr. Stdin is fed from another thread so that a child which stops reading cannot
/// deadlock the test; a write error (the child stopped reading) fails with its stderr.
fn monitor_stdin(stream: Vec<u8>) -> (std::process::Output, String) {
    let mut child = Command::new(BIN)
        .args([
            "monitor",
            "--json",
            "--reference",
            &B.to_string(),
            "--fps",
            "5",
            "-",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || stdin.write_all(&stream));
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    writer
        .join()
        .unwrap()
        .unwrap_or_else(|e| panic!("monitor stopped reading its stdin: {e}; stderr: {stderr}"));
    (out, stderr)
}

#[test]
fn monitor_reads_a_pgm_png_stream_on_stdin() {
    let f = frames();
    let mut stream = std::fs::read(&f.still[0]).unwrap(); // PGM
    stream.extend(std::fs::read(&f.moving[1]).unwrap()); // PNG
    stream.extend(std::fs::read(&f.still[2]).unwrap());
    let (out, stderr) = monitor_stdin(stream);
    assert!(out.status.success(), "{stderr}");
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 3);
    for (i, l) in lines.iter().enumerate() {
        check_monitor_record(l, i);
        assert_eq!(l["frame"], format!("stdin#{i}"));
        assert!((l["time"].as_f64().unwrap() - i as f64 / 5.0).abs() < 1e-12);
    }
}

/// Reads the monitor's stderr up to its "watching" line (files written before it may be
/// taken as already present and skipped).
fn wait_for_watch(stderr: &mut impl BufRead) {
    let mut line = String::new();
    while !line.contains("microfid: watching") {
        line.clear();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "monitor ended before watching"
        );
    }
}

#[test]
fn monitor_serves_tcp_clients_on_loopback() {
    let f = frames();
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(BIN)
        .args([
            "monitor",
            "--json",
            "--reference",
            &B.to_string(),
            "--idle-timeout",
            "1.5",
        ])
        .args(["--tcp-listen", "127.0.0.1:0", "--watch"])
        .arg(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The stderr lines name the port the monitor listens on, then say the watch started.
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut first = String::new();
    stderr.read_line(&mut first).unwrap();
    let addr = first.trim().rsplit(' ').next().unwrap().to_owned();
    assert!(first.contains("listening on"), "{first}");
    wait_for_watch(&mut stderr);
    let client = std::net::TcpStream::connect(&addr).unwrap();
    client
        .set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    for (i, p) in f.moving[..2].iter().enumerate() {
        std::fs::copy(p, dir.path().join(format!("new{i}.png"))).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = child.wait_with_output().unwrap();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    assert!(out.status.success(), "{rest}");
    let received: Vec<String> = BufReader::new(client).lines().map(Result::unwrap).collect();
    assert_eq!(received.len(), 2, "{rest}");
    for (i, l) in received.iter().enumerate() {
        check_monitor_record(&serde_json::from_str(l).unwrap(), i);
    }
    assert_eq!(json_lines(&out.stdout).len(), 2);
}

/// A frame as a binary PGM (`P5`) written by hand, as a camera program would.
fn p5_bytes(path: &Path) -> Vec<u8> {
    let img = image::open(path).unwrap().to_luma8();
    let mut out = format!("P5\n# camera\n{} {}\n255\n", img.width(), img.height()).into_bytes();
    out.extend_from_slice(img.as_raw());
    out
}

#[test]
fn monitor_reports_a_corrupt_frame_in_the_stdin_stream_and_processes_the_rest() {
    let f = frames();
    let mut stream = p5_bytes(&f.still[0]);
    // Foreign bytes, then a PNG whose first chunk header is garbage.
    stream.extend_from_slice(b"garbage between frames ");
    stream.extend(std::fs::read(&f.corrupt).unwrap());
    stream.extend(std::fs::read(&f.moving[1]).unwrap());
    stream.extend(std::fs::read(&f.still[2]).unwrap()); // PAM
    let (out, stderr) = monitor_stdin(stream);
    assert_eq!(
        out.status.code(),
        Some(1),
        "a bad frame makes the exit code 1: {stderr}"
    );
    assert!(
        stderr.contains("stdin#1") && stderr.contains("bad frame stream"),
        "{stderr}"
    );
    assert!(stderr.contains("skipped"), "{stderr}");
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 4, "{stderr}");
    assert_eq!(lines[1]["frame"], "stdin#1");
    assert_eq!(lines[1]["index"], 1);
    assert!(
        lines[1]["error"].as_str().unwrap().contains("byte"),
        "{}",
        lines[1]
    );
    for i in [0, 2, 3] {
        check_monitor_record(&lines[i], i);
        assert_eq!(lines[i]["frame"], format!("stdin#{i}"));
        assert!((lines[i]["time"].as_f64().unwrap() - i as f64 / 5.0).abs() < 1e-12);
    }
}

#[test]
fn monitor_watches_a_folder_until_idle() {
    let f = frames();
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(BIN)
        .args([
            "monitor",
            "--json",
            "--reference",
            &B.to_string(),
            "--idle-timeout",
            "1.5",
            "--watch",
        ])
        .arg(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    wait_for_watch(&mut stderr);
    for (i, p) in f.moving[..2].iter().enumerate() {
        std::fs::copy(p, dir.path().join(format!("new{i}.png"))).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = child.wait_with_output().unwrap();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    assert!(out.status.success(), "{rest}");
    let lines = json_lines(&out.stdout);
    assert_eq!(lines.len(), 2, "{rest}");
    for (i, l) in lines.iter().enumerate() {
        check_monitor_record(l, i);
    }
}
