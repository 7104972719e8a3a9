//! Writing to stdout without panicking: `println!` panics ("failed printing to stdout") when
//! stdout is a closed pipe (`| head -1`) or a full disk (`> /dev/full`). Every line a command
//! prints goes through [`line()`] (the `outln!` macro), which returns the error instead, so the
//! command stops with `microfid: error: cannot write to stdout: …` and exit code 2.

use std::io::Write;

/// Stdout could not be written (closed pipe, full disk, …).
#[derive(Debug, thiserror::Error)]
#[error("cannot write to stdout: {0}")]
pub struct StdoutError(#[source] pub std::io::Error);

/// Writes one line (with its newline) to stdout and flushes it.
pub fn line(args: std::fmt::Arguments<'_>) -> Result<(), StdoutError> {
    let mut out = std::io::stdout().lock();
    out.write_fmt(args)
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush())
        .map_err(StdoutError)
}

/// A stdout writer whose errors say that stdout failed (for commands that write through a
/// `BufWriter` with `writeln!`).
#[derive(Debug)]
pub struct Labeled<W>(pub W);

impl<W: Write> Write for Labeled<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf).map_err(label)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush().map_err(label)
    }
}

fn label(e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), StdoutError(e))
}

/// Buffered, labelled stdout.
pub fn buffered() -> std::io::BufWriter<Labeled<std::io::StdoutLock<'static>>> {
    std::io::BufWriter::new(Labeled(std::io::stdout().lock()))
}
