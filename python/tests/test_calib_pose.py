"""Chessboard calibration against the CLI and OpenCV's committed reference; marker pose."""

from __future__ import annotations

import json

import numpy as np
import pytest

import microfid
from conftest import FRAMES, REPO, SHARED, run_cli

PHOTOS = sorted((SHARED / "datasets" / "opencv-left").glob("*.jpg"))
OPENCV = json.loads((REPO / "testdata" / "opencv" / "calib" / "left.json").read_text())

needs_photos = pytest.mark.skipif(
    not PHOTOS, reason=f"OpenCV sample photos not found under {SHARED}/datasets/opencv-left"
)


@pytest.fixture(scope="module")
def calibration() -> microfid.Calibration:
    frames = [microfid.load_image(p) for p in PHOTOS]
    return microfid.calibrate_chessboard(frames, 9, 6, 1.0)


@needs_photos
def test_calibration_matches_the_cli(calibration: microfid.Calibration) -> None:
    cli = json.loads(
        run_cli(["calibrate", "--board", "chessboard:9x6:1", "--json", *map(str, PHOTOS)])
    )
    np.testing.assert_allclose(calibration.K, np.array(cli["camera_matrix"]), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(calibration.dist, np.array(cli["dist_coeffs"]), rtol=1e-9, atol=1e-12)
    assert calibration.rms == pytest.approx(cli["rms"], rel=1e-9)
    assert list(calibration.image_size) == cli["image_size"]
    assert [v.used for v in calibration.views] == [v["used"] for v in cli["views"]]


@needs_photos
def test_calibration_from_photos_is_no_worse_than_opencv(calibration: microfid.Calibration) -> None:
    """As the CLI's test: at least OpenCV's views found, an RMS not above OpenCV's (ours 0.18
    px against 0.41: OpenCV's corners drift on one photo)."""
    cv = OPENCV["results"]["default"]
    k, d = calibration.K, calibration.dist
    assert k.shape == (3, 3) and d.shape == (5,)
    assert k[0, 1] == 0 and k[1, 0] == 0 and k[2].tolist() == [0, 0, 1]
    assert calibration.camera_matrix.tolist() == k.tolist()
    assert calibration.dist_coeffs.tolist() == d.tolist()
    found = sum(v["found"] for v in OPENCV["views"])
    assert sum(v.used for v in calibration.views) >= found
    assert calibration.rms <= cv["rms"]
    assert all(v.rms is not None and v.rms > 0 for v in calibration.views if v.used)
    # Same camera as OpenCV's within 1 % (different corners, so not to the last digit).
    np.testing.assert_allclose(k, np.array(cv["camera_matrix"]), rtol=0.01)
    calib_file = json.loads(calibration.to_json())
    assert calib_file["camera_matrix"] == k.tolist()


FLAG_SETS = {
    "default": {},
    "fix_aspect_ratio": {"fix_aspect_ratio": True},
    "fix_principal_point": {"fix_principal_point": True},
    "zero_tangent_dist": {"zero_tangent_dist": True},
    "zero_tangent_dist+fix_k3": {"zero_tangent_dist": True, "fix_k3": True},
    "fix_k3": {"fix_k3": True},
    "fix_k2_k3": {"fix_k2": True, "fix_k3": True},
    "fix_aspect_ratio+fix_principal_point+zero_tangent_dist": {
        "fix_aspect_ratio": True, "fix_principal_point": True, "zero_tangent_dist": True},
}


@pytest.mark.parametrize("name", sorted(FLAG_SETS))
def test_calibration_on_opencvs_corners_reaches_opencvs_result(name: str) -> None:
    """Given OpenCV's own corners of the 13 photos (committed in testdata/opencv/calib/), the
    K, dist and RMS of cv2.calibrateCamera with the same flags (the Rust parity test's
    tolerances)."""
    if name not in OPENCV["results"]:
        pytest.fail(f"{name} not in the OpenCV reference")
    cv = OPENCV["results"][name]
    obj = np.array([[i % 9, i // 9, 0] for i in range(54)], float) * OPENCV["square"]
    views = [v for v in OPENCV["views"] if v["found"]]
    img = [np.array(v["corners"], np.float32).astype(np.float64) for v in views]
    c = microfid.calibrate_points([obj] * len(img), img, tuple(OPENCV["image_size"]), **FLAG_SETS[name])
    assert abs(c.rms - cv["rms"]) < 1e-6
    np.testing.assert_allclose(c.K, np.array(cv["camera_matrix"]), rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(c.dist, np.array(cv["dist_coeffs"]), rtol=0, atol=1e-5)
    np.testing.assert_allclose([v.rms for v in c.views], cv["per_view_errors"], atol=1e-5)


@needs_photos
def test_find_chessboard() -> None:
    img = microfid.load_image(PHOTOS[0])
    corners = microfid.find_chessboard(img, 9, 6)
    assert corners is not None and corners.shape == (54, 2)
    ref = next(v for v in OPENCV["views"] if v["image"] == PHOTOS[0].name)
    # OpenCV's cornerSubPix result for the same photo.
    assert np.abs(corners - np.array(ref["corners"])).max() < 0.1
    assert microfid.find_chessboard(np.zeros((480, 640), np.uint8), 9, 6) is None


def test_calibration_errors() -> None:
    with pytest.raises(microfid.MicrofidError, match="image point views"):
        microfid.calibrate_points([np.zeros((4, 3))], [], (64, 64))
    with pytest.raises(microfid.MicrofidError, match=r"\(N, 3\)"):
        microfid.calibrate_points([np.zeros((4, 2))], [np.zeros((4, 2))], (64, 64))
    with pytest.raises(microfid.MicrofidError, match="no frames"):
        microfid.calibrate_chessboard([], 9, 6, 1.0)
    with pytest.raises(microfid.MicrofidError, match="too few usable views"):
        microfid.calibrate_chessboard([np.zeros((64, 64), np.uint8)] * 3, 9, 6, 1.0)
    with pytest.raises(microfid.MicrofidError, match="chessboard"):
        microfid.calibrate_chessboard([np.zeros((64, 64), np.uint8)], 1, 6, 1.0)
    with pytest.raises(microfid.MicrofidError, match="first frame"):
        microfid.calibrate_chessboard(
            [np.zeros((64, 64), np.uint8), np.zeros((32, 64), np.uint8)], 9, 6, 1.0
        )


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(rvec)
    if theta < 1e-15:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def project(K, dist, rvec, tvec, pts):
    """OpenCV's projectPoints (k1, k2, p1, p2, k3), in numpy."""
    k1, k2, p1, p2, k3 = dist
    pc = pts @ rodrigues(np.asarray(rvec)).T + tvec
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)


def test_pose_recovers_a_projected_marker_with_distortion() -> None:
    K = np.array([[900.0, 0, 320.0], [0, 905.0, 240.0], [0, 0, 1]])
    dist = [-0.2, 0.05, 0.001, -0.0005, 0.01]
    rvec, tvec, side = np.array([0.4, -0.3, 0.2]), np.array([-5.0, 3.0, 120.0]), 30.0
    obj = np.array([[0, 0, 0], [side, 0, 0], [side, side, 0], [0, side, 0]], float)
    corners = project(K, dist, rvec, tvec, obj)
    pose = microfid.estimate_pose(corners, K, dist, side)
    np.testing.assert_allclose(rodrigues(pose.rvec), rodrigues(rvec), atol=1e-7)
    np.testing.assert_allclose(pose.tvec, tvec, atol=1e-6)
    assert pose.reprojection_error_px < 1e-6
    np.testing.assert_allclose(pose.best.rotation_matrix, rodrigues(pose.rvec), atol=1e-12)
    if pose.alternative is not None:
        assert pose.alternative.reprojection_error_px >= pose.reprojection_error_px
    # Ignoring the distortion gives a different, worse-fitting pose.
    naive = microfid.estimate_pose(corners, K, [0, 0, 0, 0, 0], side)
    assert naive.reprojection_error_px > 1e-3


def test_pose_of_detected_nanopositioner_markers_against_the_renderer_truth() -> None:
    truth = json.loads((FRAMES / "nanopositioner.json").read_text())
    cam = truth["camera"]["intrinsics"]
    K = [[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]]
    dist = list(truth["camera"]["distortion"].values())
    found = {m.id: m for m in microfid.Detector().detect(microfid.load_image(FRAMES / "nanopositioner.png"))}
    checked = 0
    for t in truth["markers"]:
        if t["id"] not in found:
            continue
        pose = microfid.estimate_pose(found[t["id"]], K, dist, t["side"])
        # In-plane position to a small fraction of a µm (0.74 µm per pixel); depth is weakly
        # determined at f = 20000 px.
        np.testing.assert_allclose(pose.tvec[:2], t["tvec"][:2], atol=0.1)
        assert abs(pose.tvec[2] - t["tvec"][2]) / t["tvec"][2] < 0.01
        checked += 1
    assert checked >= 3


def test_pose_errors() -> None:
    K = np.eye(3)
    with pytest.raises(microfid.MicrofidError, match="4 × 2"):
        microfid.estimate_pose(np.zeros((3, 2)), K, [0] * 5, 1.0)
    with pytest.raises(microfid.MicrofidError, match="3 × 3"):
        microfid.estimate_pose(np.zeros((4, 2)), np.eye(2), [0] * 5, 1.0)
    with pytest.raises(microfid.MicrofidError):
        microfid.estimate_pose(np.zeros((4, 2)), K, [0] * 5, -1.0)
