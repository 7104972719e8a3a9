//! Live output through a writer thread: lines go through a bounded channel to a thread which
//! sends each to every sink (stdout, a UDP peer, TCP peers).
//!
//! Two ways to queue a line: [`LineWriter::send_blocking`] waits for room (back-pressure: a
//! slow consumer slows the producer and no line is lost — what files, pipes and TCP peers
//! get), [`LineWriter::send`] drops the line and counts it when the channel is full (for a
//! live datagram sink whose consumer prefers fresh data to complete data).
//!
//! A sink that fails is dropped from the writer (UDP send errors are only counted: a datagram
//! peer may come and go); the first error is kept in [`WriterStats::first_error`], and when no
//! sink is left the thread ends, so that [`LineWriter::send_blocking`] returns false. TCP
//! sockets have connect and write timeouts ([`DEFAULT_TCP_TIMEOUT`]), so a peer that stops
//! reading cannot hang the writer for longer than that.

use std::io::Write;
use std::net::{TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

/// Connect and write timeout of TCP sinks unless given otherwise: a peer that accepts no data
/// for this long is dropped with an error.
pub const DEFAULT_TCP_TIMEOUT: Duration = Duration::from_secs(5);

/// Largest queue of a [`LineWriter`], lines: the channel's buffer is allocated up front.
pub const MAX_QUEUE: usize = 1 << 20;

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
    /// get every following line; a client that fails (or accepts no data within `timeout`)
    /// is dropped.
    TcpServer {
        /// The listening socket (set non-blocking).
        listener: TcpListener,
        /// The connected clients.
        clients: Vec<TcpStream>,
        /// Write timeout of each client.
        timeout: Duration,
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

    /// A TCP sink connected to a listening program at `addr`, with [`DEFAULT_TCP_TIMEOUT`]
    /// for connecting and for each write.
    pub fn tcp_connect(addr: impl ToSocketAddrs) -> std::io::Result<Self> {
        Self::tcp_connect_timeout(addr, DEFAULT_TCP_TIMEOUT)
    }

    /// A TCP sink connected to `addr` within `timeout` (each address tried in turn); a write
    /// that cannot complete within `timeout` fails (the peer stopped reading).
    pub fn tcp_connect_timeout(
        addr: impl ToSocketAddrs,
        timeout: Duration,
    ) -> std::io::Result<Self> {
        let timeout = timeout.max(Duration::from_millis(1));
        let mut last = None;
        for a in addr.to_socket_addrs()? {
            match TcpStream::connect_timeout(&a, timeout) {
                Ok(s) => {
                    s.set_nodelay(true)?;
                    s.set_write_timeout(Some(timeout))?;
                    return Ok(Self::Tcp(s));
                }
                Err(e) => last = Some(e),
            }
        }
        Err(last
            .unwrap_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no address")))
    }

    /// A TCP server listening on `addr` for control programs ([`DEFAULT_TCP_TIMEOUT`] per
    /// write to a client).
    pub fn tcp_listen(addr: impl ToSocketAddrs) -> std::io::Result<Self> {
        Self::tcp_listen_timeout(addr, DEFAULT_TCP_TIMEOUT)
    }

    /// A TCP server listening on `addr`; a client that accepts no data for `timeout` is
    /// dropped.
    pub fn tcp_listen_timeout(
        addr: impl ToSocketAddrs,
        timeout: Duration,
    ) -> std::io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        Ok(Self::TcpServer {
            listener,
            clients: Vec::new(),
            timeout: timeout.max(Duration::from_millis(1)),
        })
    }

    /// True for a datagram sink, whose send errors are counted but do not remove it.
    fn is_datagram(&self) -> bool {
        matches!(self, Self::Udp(_))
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
            Self::TcpServer {
                listener,
                clients,
                timeout,
            } => {
                while let Ok((c, _)) = listener.accept() {
                    // Blocking writes (with a timeout) to accepted clients: every line arrives,
                    // and a client that stops reading is dropped after the timeout.
                    if c.set_nonblocking(false).is_ok()
                        && c.set_write_timeout(Some(*timeout)).is_ok()
                    {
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
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WriterStats {
    /// Lines accepted into the channel.
    pub queued: u64,
    /// Lines dropped: the channel was full ([`LineWriter::send`]) or the writer had stopped
    /// because every sink had failed.
    pub dropped: u64,
    /// Send failures (summed over sinks).
    pub errors: u64,
    /// The first send failure, in words.
    pub first_error: Option<String>,
}

/// What the writer thread reports when it ends.
type ThreadReport = (u64, Option<String>);

/// A writer thread fed through a bounded channel.
#[derive(Debug)]
pub struct LineWriter {
    tx: Option<SyncSender<String>>,
    handle: Option<JoinHandle<ThreadReport>>,
    stats: WriterStats,
}

impl LineWriter {
    /// Starts the writer thread with room for `capacity` pending lines (1 to [`MAX_QUEUE`];
    /// clamped).
    pub fn spawn(sinks: Vec<Sink>, capacity: usize) -> Self {
        let (tx, rx) = sync_channel::<String>(capacity.clamp(1, MAX_QUEUE));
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
            let (errors, first) = h
                .join()
                .unwrap_or_else(|_| (1, Some("the writer thread panicked".to_owned())));
            self.stats.errors = errors;
            self.stats.first_error = first;
        }
        self.stats
    }
}

fn write_loop(mut sinks: Vec<Sink>, rx: &Receiver<String>) -> ThreadReport {
    let mut errors = 0;
    let mut first = None;
    while let Ok(line) = rx.recv() {
        sinks.retain_mut(|s| match s.send(&line) {
            Ok(()) => true,
            Err(e) => {
                errors += 1;
                first.get_or_insert_with(|| e.to_string());
                s.is_datagram()
            }
        });
        if sinks.is_empty() {
            // Nothing left to write to: end, so that blocking senders see it.
            break;
        }
    }
    (errors, first)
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
