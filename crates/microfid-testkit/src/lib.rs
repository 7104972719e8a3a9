//! Test support shared by microfid's crates (a dev-dependency only; nothing here ships).
//!
//! The OpenCV parity tests of several crates read references committed under
//! `testdata/opencv/` and check that they were written by the OpenCV version that
//! `tools/requirements.txt` pins; the helpers for that live here once.

use std::path::PathBuf;

/// The repository root (two levels above this crate's manifest).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The OpenCV version pinned by `tools/requirements.txt`: `opencv-python-headless==X.Y.Z.B`
/// is OpenCV `X.Y.Z`.
///
/// # Panics
/// When the file cannot be read or pins no `opencv-python-headless` (a broken checkout, which
/// a test should report loudly).
pub fn pinned_opencv_version() -> String {
    let path = repo_root().join("tools/requirements.txt");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let pin = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("opencv-python-headless=="))
        .unwrap_or_else(|| panic!("{} pins no opencv-python-headless", path.display()));
    pin.split('.').take(3).collect::<Vec<_>>().join(".")
}

/// Asserts that a reference file was written by the pinned OpenCV version.
///
/// `recorded` is the version the file records (`None` when it records none), `file` names the
/// file in the failure message, `stage` is the `tools/opencv_reference.py` stage that
/// regenerates it.
///
/// # Panics
/// When the versions differ, with the command that regenerates the file.
pub fn assert_pinned_opencv(recorded: Option<&str>, file: &str, stage: &str) {
    let pinned = pinned_opencv_version();
    let recorded = recorded.unwrap_or("<missing>");
    assert_eq!(
        recorded, pinned,
        "{file} was written by OpenCV {recorded}, but tools/requirements.txt pins OpenCV \
         {pinned}: regenerate with `.venv-opencv/bin/python tools/opencv_reference.py {stage}` \
         (docs/opencv-parity.md)"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pin_is_a_three_part_version() {
        let v = pinned_opencv_version();
        assert_eq!(v.split('.').count(), 3, "{v}");
        assert!(v.split('.').all(|p| p.parse::<u32>().is_ok()), "{v}");
    }

    #[test]
    fn a_different_version_fails_and_the_pinned_one_passes() {
        assert_pinned_opencv(Some(&pinned_opencv_version()), "x.json", "pose");
        let other =
            std::panic::catch_unwind(|| assert_pinned_opencv(Some("3.4.0"), "x.json", "pose"));
        assert!(other.is_err());
        let missing = std::panic::catch_unwind(|| assert_pinned_opencv(None, "x.json", "pose"));
        assert!(missing.is_err());
    }
}
