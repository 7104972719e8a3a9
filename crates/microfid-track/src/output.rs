//! Live output that never blocks the tracking loop: lines go through a bounded channel to a
//! writer thread, which sends each to every sink (stdout, a UDP peer, TCP peers). When the
//! channel is full — the consumer is slower than the camera — the newest line is dropped and
//! counted, so latency stays bounded.

use std::io::Write;
use std::net::{TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

/// Where the writer thread sends lines.
#[derive(Debug)]
pub enum Sink {
    /// Any writer (e.g. stdout); each line is written with a trailing newline and flushed.
    Writer(Box<dyn WriteDebug>),
    /// A UDP peer: each line is one datagram (no newline), connected socket.
    Udp(UdpSocket),
    /// A TCP connection to a listening control program: newline-terminated lines.
    Tcp(TcpStream),
    /// A TCP server: clients that connect (checked before each line, non-blocking accept)
    /// get every following line; a client that fails is dropped.
    TcpServer {
        /// The listening socket (set non-blocking).
        listener: TcpListener,
        /// The connected clients.
        clients: Vec<TcpStream>,
    },
}

/// `Write + Send` with `Debug`, for boxing.
pub trait WriteDebug: Write + Send + std::fmt::Debug {}
impl<T: Write + Send + std::fmt::Debug> WriteDebug for T {}

impl Sink {
    /// A UDP sink sending to `addr` (`HOST:PORT`) from an ephemeral local port.
    pub fn udp(addr: impl ToSocketAddrs) -> std::io::Result<Self> {
        let target = addr
            .to_socket_addrs()?
            .next()
            .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no address"))?;
        let local = if target.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        };
        let socket = UdpSocket::bind(local)?;
        socket.connect(target)?;
        Ok(Self::Udp(socket))
    }

    /// A TCP sink connected to a listening program at `addr`.
    pub fn tcp_connect(addr: impl ToSocketAddrs) -> std::io::Result<Self> {
        let s = TcpStream::connect(addr)?;
        s.set_nodelay(true)?;
        Ok(Self::Tcp(s))
    }

    /// A TCP server listening on `addr` for control programs.
    pub fn tcp_listen(addr: impl ToSocketAddrs) -> std::io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        Ok(Self::TcpServer {
            listener,
            clients: Vec::new(),
        })
    }

    fn send(&mut self, line: &str) -> std::io::Result<()> {
        match self {
            Self::Writer(w) => {
                w.write_all(line.as_bytes())?;
                w.write_all(b"\n")?;
                w.flush()
            }
            Self::Udp(s) => s.send(line.as_bytes()).map(|_| ()),
            Self::Tcp(s) => {
                s.write_all(line.as_bytes())?;
                s.write_all(b"\n")
            }
            Self::TcpServer { listener, clients } => {
                while let Ok((c, _)) = listener.accept() {
                    // Blocking writes to accepted clients; a stuck client stalls only this thread.
                    if c.set_nonblocking(false).is_ok() {
                        let _ = c.set_nodelay(true);
                        clients.push(c);
                    }
                }
                clients.retain_mut(|c| {
                    c.write_all(line.as_bytes())
                        .and_then(|()| c.write_all(b"\n"))
                        .is_ok()
                });
                Ok(())
            }
        }
    }
}

/// Counts of a finished writer.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriterStats {
    /// Lines accepted into the channel.
    pub queued: u64,
    /// Lines dropped because the channel was full.
    pub dropped: u64,
    /// Send failures (summed over sinks).
    pub errors: u64,
}

/// A writer thread fed through a bounded channel.
#[derive(Debug)]
pub struct LineWriter {
    tx: Option<SyncSender<String>>,
    handle: Option<JoinHandle<u64>>,
    stats: WriterStats,
}

impl LineWriter {
    /// Starts the writer thread with room for `capacity` pending lines.
    pub fn spawn(sinks: Vec<Sink>, capacity: usize) -> Self {
        let (tx, rx) = sync_channel::<String>(capacity.max(1));
        let handle = std::thread::spawn(move || write_loop(sinks, &rx));
        Self {
            tx: Some(tx),
            handle: Some(handle),
            stats: WriterStats::default(),
        }
    }

    /// Queues a line without blocking; returns false (and counts it) when it was dropped.
    pub fn send(&mut self, line: String) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(line) {
            Ok(()) => {
                self.stats.queued += 1;
                true
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.stats.dropped += 1;
                false
            }
        }
    }

    /// Queues a line, waiting for room (for the last lines of a stream, e.g. a summary).
    pub fn send_blocking(&mut self, line: String) -> bool {
        let ok = self.tx.as_ref().is_some_and(|tx| tx.send(line).is_ok());
        if ok {
            self.stats.queued += 1;
        } else {
            self.stats.dropped += 1;
        }
        ok
    }

    /// Lines dropped so far.
    pub fn dropped(&self) -> u64 {
        self.stats.dropped
    }

    /// Waits for the queued lines to be written and stops the thread.
    pub fn finish(mut self) -> WriterStats {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            self.stats.errors = h.join().unwrap_or(1);
        }
        self.stats
    }
}

fn write_loop(mut sinks: Vec<Sink>, rx: &Receiver<String>) -> u64 {
    let mut errors = 0;
    while let Ok(line) = rx.recv() {
        for s in &mut sinks {
            if s.send(&line).is_err() {
                errors += 1;
            }
        }
    }
    errors
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufRead, BufReader};
    use std::time::Duration;

    #[derive(Debug, Clone)]
    struct Shared(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            // Slow consumer: lets the channel fill up.
            std::thread::sleep(Duration::from_millis(2));
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn full_channel_drops_instead_of_blocking() {
        let buf = Shared(Default::default());
        let mut w = LineWriter::spawn(vec![Sink::Writer(Box::new(buf.clone()))], 2);
        let start = std::time::Instant::now();
        for i in 0..200 {
            w.send(format!("{i}"));
        }
        assert!(start.elapsed() < Duration::from_millis(200), "never blocks");
        let dropped = w.dropped();
        let stats = w.finish();
        assert!(dropped > 0);
        assert_eq!(stats.queued + stats.dropped, 200);
        let text = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        assert_eq!(text.lines().count() as u64, stats.queued);
        assert!(text.starts_with("0\n"));
    }

    #[test]
    fn udp_tcp_and_server_sinks_on_loopback() {
        let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
        udp.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let tcp = TcpListener::bind("127.0.0.1:0").unwrap();
        let server = Sink::tcp_listen("127.0.0.1:0").unwrap();
        let Sink::TcpServer { listener, .. } = &server else {
            unreachable!()
        };
        let server_addr = listener.local_addr().unwrap();
        let client = TcpStream::connect(server_addr).unwrap();
        let sinks = vec![
            Sink::udp(udp.local_addr().unwrap()).unwrap(),
            Sink::tcp_connect(tcp.local_addr().unwrap()).unwrap(),
            server,
        ];
        let mut w = LineWriter::spawn(sinks, 16);
        assert!(w.send_blocking("{\"a\":1}".into()));
        assert!(w.send_blocking("{\"a\":2}".into()));
        let stats = w.finish();
        assert_eq!(stats.errors, 0);
        let mut buf = [0u8; 64];
        let n = udp.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"{\"a\":1}");
        let (conn, _) = tcp.accept().unwrap();
        conn.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let lines: Vec<String> = BufReader::new(conn).lines().map(Result::unwrap).collect();
        assert_eq!(lines, vec!["{\"a\":1}", "{\"a\":2}"]);
        client
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let lines: Vec<String> = BufReader::new(client).lines().map(Result::unwrap).collect();
        assert_eq!(lines, vec!["{\"a\":1}", "{\"a\":2}"]);
    }
}
