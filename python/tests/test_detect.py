"""Detection through numpy against the Rust library, on every bundled frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import microfid
from conftest import BUNDLED, GOLDEN, round_like_rust

NAMES = [p.name for p in BUNDLED]


def load(path: Path) -> np.ndarray:
    img = microfid.load_image(path)
    assert img.dtype == np.uint8 and img.ndim == 2
    return img


def assert_same_markers(got: list[microfid.Marker], want: list[dict], tol: float = 1e-9) -> None:
    assert [m.id for m in got] == [w["id"] for w in want]
    for m, w in zip(got, want):
        np.testing.assert_allclose(m.corners, np.array(w["corners"]), rtol=0, atol=tol)
        np.testing.assert_allclose(m.center, np.array(w["center"]), rtol=0, atol=tol)
        assert m.rotation == w["rotation"]
        assert m.confidence == pytest.approx(w["confidence"], abs=tol)
        assert m.polarity == w["polarity"]


def test_bundled_frames_are_there() -> None:
    assert len(BUNDLED) >= 8, BUNDLED
    assert "nanopositioner.png" in NAMES


@pytest.mark.parametrize("name", NAMES)
def test_matches_rust_reference_to_1e9(name: str, reference_results) -> None:
    path = next(p for p in BUNDLED if p.name == name)
    ref = reference_results[name]
    img = load(path)
    assert img.shape == (ref["height"], ref["width"])
    got = microfid.Detector().detect(img)
    if name != "clutter.png":  # the marker-free frame
        assert len(got) > 0
    assert_same_markers(got, ref["markers"], tol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_matches_cli_json_after_the_cli_rounding(name: str, cli_results) -> None:
    """The CLI prints 4 decimals; rounding our values the CLI's way must give its numbers
    exactly (so the two agree within 5e-5 px, and the defaults are the same)."""
    path = next(p for p in BUNDLED if p.name == name)
    cli = cli_results[name]
    got = microfid.Detector().detect(load(path))
    assert [m.id for m in got] == [c["id"] for c in cli["markers"]]
    r4 = lambda v: round_like_rust(float(v), 4)  # noqa: E731
    for m, c in zip(got, cli["markers"]):
        assert [[r4(x), r4(y)] for x, y in m.corners] == c["corners"]
        assert [r4(v) for v in m.center] == c["center"]
        assert m.rotation == c["rotation"]
        assert r4(m.confidence) == c["confidence"]
        assert m.polarity == c["polarity"]


@pytest.mark.parametrize("expected", sorted(GOLDEN.glob("*.expected.json")), ids=lambda p: p.name)
def test_golden_expectations(expected: Path) -> None:
    """The committed golden outputs, with the CLI golden test's tolerance (1e-3 px)."""
    want = json.loads(expected.read_text())
    img = load(GOLDEN / want["image"])
    got = microfid.Detector().detect(img)
    assert_same_markers(got, want["markers"], tol=1e-3)


def test_marker_object() -> None:
    img = load(GOLDEN / "nominal-60px.png")
    (m,) = microfid.Detector().detect(img)
    assert isinstance(m.id, int) and m.id == 20
    assert m.corners.shape == (4, 2) and m.corners.dtype == np.float64
    assert m.center.shape == (2,) and m.center.dtype == np.float64
    assert m.homography.shape == (3, 3) and m.homography[2, 2] == pytest.approx(1.0)
    # The centre is the image of the cell point (3, 3); the origin corner that of (0, 0).
    np.testing.assert_allclose(m.cell_to_image(3, 3), m.center, atol=1e-9)
    np.testing.assert_allclose(m.cell_to_image(0, 0), m.corners[0], atol=1e-6)
    assert 50 < m.side_px < 70
    assert m.touching is None  # a marker standing free
    assert m.hidden is None  # every cell read
    d = m.to_dict()
    assert set(d) == {"id", "corners", "center", "rotation", "confidence", "polarity"}
    assert d["corners"] == m.corners.tolist()
    assert "Marker(id=20" in repr(m)


def test_strided_and_fortran_frames_give_the_same_markers() -> None:
    img = load(Path(BUNDLED[0]))
    want = microfid.Detector().detect(img)
    assert want
    h, w = img.shape
    big = np.full((h + 40, w + 60), 17, np.uint8)
    big[10 : 10 + h, 25 : 25 + w] = img
    views = {
        "crop view": big[10 : 10 + h, 25 : 25 + w],
        "fortran order": np.asfortranarray(img),
        "column stride 2": np.repeat(img, 2, axis=1)[:, ::2],
    }
    det = microfid.Detector()
    for label, view in views.items():
        assert not view.flags["C_CONTIGUOUS"], label
        got = det.detect(view)
        assert [m.id for m in got] == [m.id for m in want], label
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a.corners, b.corners, err_msg=label)


def test_a_subsampled_view_equals_its_contiguous_copy() -> None:
    img = load(GOLDEN / "large-200px-dark.png")
    view = img[::2, ::2]
    det = microfid.Detector()
    got, want = det.detect(view), det.detect(np.ascontiguousarray(view))
    assert want, "the half-size dark marker is still found"
    assert [m.id for m in got] == [m.id for m in want]
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.corners, b.corners)


def test_uint16_goes_through_the_library_conversion() -> None:
    img = load(GOLDEN / "nominal-60px.png")
    img16 = img.astype(np.uint16) * 200 + np.uint16(1000)
    det = microfid.Detector()
    via16 = det.detect(img16)
    via8 = det.detect(microfid.to_gray8(img16))
    assert via16, "markers found in the 16-bit frame"
    assert [m.id for m in via16] == [m.id for m in via8]
    for a, b in zip(via16, via8):
        np.testing.assert_array_equal(a.corners, b.corners)
    # Strided 16-bit frames too.
    big = np.zeros((img.shape[0] + 2, img.shape[1] + 2), np.uint16)
    big[1:-1, 1:-1] = img16
    for view in (big[1:-1, 1:-1], np.asfortranarray(img16)):
        strided = det.detect(view)
        assert [m.id for m in strided] == [m.id for m in via16]
        for a, b in zip(strided, via16):
            np.testing.assert_array_equal(a.corners, b.corners)


def test_uint16_bit_depth_rule() -> None:
    """Tied to the rule chosen in python/src/frame.rs (GRAY16_SCALING): update together."""
    assert microfid.GRAY16_SCALING == "Auto"
    # 12-bit data in a 16-bit container use the whole 8-bit range (not the 16 codes of v/257).
    twelve = np.linspace(0, 4095, 1000).astype(np.uint16).reshape(10, 100)
    got = microfid.to_gray8(twelve).astype(np.int32)
    want = np.round(twelve.astype(np.float64) * 255 / 4095).astype(np.int32)
    assert got.max() == 255
    assert np.abs(got - want).max() <= 1
    # Full 16-bit data map by v/257 (rounded).
    full = np.linspace(0, 65535, 1000).astype(np.uint16).reshape(10, 100)
    want16 = np.round(full.astype(np.float64) / 257).astype(np.int32)
    assert np.abs(microfid.to_gray8(full).astype(np.int32) - want16).max() <= 1
    img = load(GOLDEN / "nominal-60px.png")
    # v * 257 maps back to v exactly, so a 16-bit copy of a frame detects identically.
    np.testing.assert_array_equal(microfid.to_gray8(img.astype(np.uint16) * 257), img)
    want = microfid.Detector().detect(img)
    got = microfid.Detector().detect(img.astype(np.uint16) * 257)
    assert [m.id for m in got] == [m.id for m in want]
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.corners, b.corners)


def test_config_kwargs_round_trip_and_change_results() -> None:
    det = microfid.Detector(polarity="dark", threshold_offset=5.0, smoothing="box:5")
    c = det.config
    assert c["polarity"] == "dark" and c["threshold_offset"] == 5.0 and c["smoothing"] == "box:5"
    assert microfid.Detector(**c).config == c
    # Bright-only misses the dark marker that the default finds.
    img = load(GOLDEN / "large-200px-dark.png")
    assert microfid.Detector().detect(img)
    assert microfid.Detector(polarity="bright").detect(img) == []
    assert microfid.Detector(polarity="dark").detect(img)
    # The exact (OpenCV bit-exact) local mean finds the same marker.
    exact = microfid.Detector(threshold_mean="exact")
    assert exact.config["threshold_mean"] == "exact" and c["threshold_mean"] == "binned"
    assert [m.id for m in exact.detect(img)] == [m.id for m in microfid.Detector().detect(img)]


def test_bad_input_raises() -> None:
    det = microfid.Detector()
    assert issubclass(microfid.MicrofidError, ValueError)
    with pytest.raises(TypeError, match="numpy array"):
        det.detect([[0, 1], [2, 3]])
    with pytest.raises(microfid.MicrofidError, match="uint8 or uint16"):
        det.detect(np.zeros((10, 10), np.float32))
    with pytest.raises(microfid.MicrofidError, match="uint8 or uint16"):
        det.detect(np.zeros((10, 10), ">u2"))
    with pytest.raises(microfid.MicrofidError, match="2-D"):
        det.detect(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(microfid.MicrofidError, match="empty"):
        det.detect(np.zeros((0, 10), np.uint8))
    with pytest.raises(microfid.MicrofidError, match="threshold_block_size"):
        microfid.Detector(threshold_block_size=30)
    with pytest.raises(microfid.MicrofidError, match="min_confidence"):
        microfid.Detector(min_confidence=float("nan"))
    with pytest.raises(microfid.MicrofidError, match="polarity"):
        microfid.Detector(polarity="sideways")
    with pytest.raises(microfid.MicrofidError, match="smoothing"):
        microfid.Detector(smoothing="box:4")
    with pytest.raises(microfid.MicrofidError, match="threshold_mean"):
        microfid.Detector(threshold_mean="median")
    with pytest.raises(microfid.MicrofidError, match="threshold_offset"):
        microfid.Detector(threshold_offset="seven")
    with pytest.raises(TypeError, match="unexpected keyword"):
        microfid.Detector(nonsense=1)
    with pytest.raises(microfid.MicrofidError, match="cannot read"):
        microfid.load_image("/nonexistent/frame.png")
    # A detector stays usable after errors, and on frames of changing size.
    assert det.detect(np.zeros((20, 30), np.uint8)) == []
    assert len(det.detect(load(GOLDEN / "nominal-60px.png"))) == 1
