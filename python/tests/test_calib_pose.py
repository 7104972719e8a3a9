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
def test_calibration_is_opencv_compatible(calibration: microfid.Calibration) -> None:
    cv = OPENCV["results"]["default"]
    k, d = calibration.K, calibration.dist
    assert k.shape == (3, 3) and d.shape == (5,)
    assert k[0, 1] == 0 and k[1, 0] == 0 and k[2].tolist() == [0, 0, 1]
    assert calibration.camera_matrix.tolist() == k.tolist()
    assert calibration.dist_coeffs.tolist() == d.tolist()
    # Same model and convention as cv2.calibrateCamera: within OpenCV's own standard errors.
    cvk = np.array(cv["camera_matrix"])
    for (r, c), name in [((0, 0), "fx"), ((1, 1), "fy"), ((0, 2), "cx"), ((1, 2), "cy")]:
        assert abs(k[r, c] - cvk[r, c]) < 3 * cv["std_devs"][name], name
    for i, name in enumerate(["k1", "k2", "p1", "p2", "k3"]):
        assert abs(d[i] - cv["dist_coeffs"][i]) < 3 * cv["std_devs"][name], name
    found = sum(v["found"] for v in OPENCV["views"])
    assert sum(v.used for v in calibration.views) >= found
    assert calibration.rms <= cv["rms"]
    assert all(v.rms is not None and v.rms > 0 for v in calibration.views if v.used)
    calib_file = json.loads(calibration.to_json())
    assert calib_file["camera_matrix"] == k.tolist()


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
