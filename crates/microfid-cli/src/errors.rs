//! Error messages as users read them: the chain of causes, each said once.

/// The error and its causes joined by `: `, leaving out a cause whose text the message so far
/// already contains (`image` and `std::io` errors often repeat their source in their own
/// message, which `{:#}` would print twice: "x: No such file (os error 2): No such file
/// (os error 2)").
pub fn chain(err: &anyhow::Error) -> String {
    microfid_io::error_text(err.as_ref())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_causes_are_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let err = anyhow::Error::new(io).context("cannot open a.png: No such file");
        assert_eq!(chain(&err), "cannot open a.png: No such file");
        let err = anyhow::anyhow!("inner").context("outer");
        assert_eq!(chain(&err), "outer: inner");
    }
}
