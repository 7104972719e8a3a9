//! A bounded soak of `monitor` on loopback (127.0.0.1 only; a few seconds): thousands of
//! frames piped in, every message to a TCP peer, a UDP peer (`--udp-drop`) and a slow stdout
//! pipe at once, then again into a file. Checks that the pipe, the file and TCP get every
//! record in order, and that every datagram missing at the UDP peer is counted in the
//! stream's `udp_dropped`.
// Test helpers panic on failure: that is how a test fails.
#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_microfid");
const FRAMES: u64 = 4000;

fn stream(n: u64) -> Vec<u8> {
    let mut out = Vec::new();
    for k in 0..n {
        out.extend(b"P5\n12 12\n255\n");
        let mut px = vec![90u8; 144];
        px[(k % 144) as usize] = 250;
        out.extend(px);
    }
    out
}

fn index_of(line: &str) -> u64 {
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    v["index"].as_u64().unwrap()
}

#[test]
fn monitor_soak_on_loopback() {
    let start = Instant::now();
    let tcp = TcpListener::bind("127.0.0.1:0").unwrap();
    let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
    udp.set_read_timeout(Some(Duration::from_millis(1500)))
        .unwrap();
    let (tcp_addr, udp_addr) = (tcp.local_addr().unwrap(), udp.local_addr().unwrap());
    let tcp_reader = std::thread::spawn(move || {
        let (conn, _) = tcp.accept().unwrap();
        conn.set_read_timeout(Some(Duration::from_secs(60)))
            .unwrap();
        BufReader::new(conn)
            .lines()
            .map(|l| index_of(&l.unwrap()))
            .collect::<Vec<_>>()
    });
    let udp_reader = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = vec![0u8; 65536];
        while let Ok(n) = udp.recv(&mut buf) {
            let v: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
            got.push((
                v["index"].as_u64().unwrap(),
                v["udp_dropped"].as_u64().unwrap(),
            ));
        }
        got
    });
    let mut child = Command::new(BIN)
        .args(["monitor", "--json", "--queue", "16", "--udp-drop"])
        .args([
            "--tcp",
            &tcp_addr.to_string(),
            "--udp",
            &udp_addr.to_string(),
            "-",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || stdin.write_all(&stream(FRAMES)).unwrap());
    let out = child.stdout.take().unwrap();
    let pipe_reader = std::thread::spawn(move || {
        let mut got = Vec::new();
        for (k, line) in BufReader::new(out).lines().enumerate() {
            if k % 20 == 0 {
                std::thread::sleep(Duration::from_millis(1)); // a slow consumer
            }
            got.push(index_of(&line.unwrap()));
        }
        got
    });
    let status = child.wait().unwrap();
    feeder.join().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{stderr}");
    let all: Vec<u64> = (0..FRAMES).collect();
    assert_eq!(
        pipe_reader.join().unwrap(),
        all,
        "the pipe gets every record in order"
    );
    assert_eq!(
        tcp_reader.join().unwrap(),
        all,
        "TCP gets every record in order"
    );
    let udp_got = udp_reader.join().unwrap();
    assert!(!udp_got.is_empty());
    // Every gap in the datagrams received is counted by the `udp_dropped` of the next one.
    let mut prev: Option<(u64, u64)> = None;
    for &(i, d) in &udp_got {
        let (pi, pd) = prev.map_or((None, 0), |(a, b)| (Some(a), b));
        let missing = pi.map_or(i, |p| i - p - 1);
        assert_eq!(
            d - pd,
            missing,
            "datagram {i}: {missing} missing, {} counted",
            d - pd
        );
        prev = Some((i, d));
    }

    // The same stream into a file.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.jsonl");
    let mut child = Command::new(BIN)
        .args(["monitor", "--json", "--queue", "2", "-"])
        .stdin(Stdio::piped())
        .stdout(std::fs::File::create(&path).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let feeder = std::thread::spawn(move || stdin.write_all(&stream(FRAMES)).unwrap());
    assert!(child.wait().unwrap().success());
    feeder.join().unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let got: Vec<u64> = text.lines().map(index_of).collect();
    assert_eq!(got, all, "the file gets every record in order");
    assert!(
        start.elapsed() < Duration::from_secs(120),
        "bounded in time"
    );
}
