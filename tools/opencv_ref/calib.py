#!/usr/bin/env python3
"""OpenCV reference outputs for microfid-calib (run by hand, never by CI).

    /work/cvenv/bin/python tools/opencv_ref/calib.py [--datasets ../shared/datasets]

Writes, relative to the repository root:

* testdata/opencv/calib/synthetic.json -- object/image points of a synthetic 9x6 chessboard
  seen by a known camera (fixed seed, Gaussian pixel noise), and cv2.calibrateCameraExtended's
  result for several flag sets.
* testdata/opencv/calib/left.json -- for each of the 13 OpenCV sample photos
  (opencv-left/left*.jpg, 9x6 inner corners): the corners cv2.findChessboardCorners found (raw)
  and after cv2.cornerSubPix, and cv2.calibrateCameraExtended's result on the refined corners
  for the same flag sets.

Every result records RMS, camera matrix, distortion, per-view errors, standard deviations,
rvecs/tvecs, the flags, the termination criteria and cv2.__version__, so the Rust tests can
check that microfid-calib reaches the same optimum from the same correspondences.

Pixel convention: OpenCV's (centre of the top-left pixel at (0, 0)), as microfid's.
"""

import argparse
import glob
import json
import os
import sys

import cv2
import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
OUT_DIR = os.path.join(ROOT, "testdata", "opencv", "calib")

COLS, ROWS = 9, 6
SQUARE = 25.0  # mm for the synthetic board; 1 square for the photos
IMAGE_SIZE = (640, 480)

# Tight criteria so that the reference is the converged optimum, not an early stop.
CALIB_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, float(np.finfo(float).eps))
SUBPIX_WIN = (11, 11)  # half-size, i.e. a 23x23 window, as in OpenCV's calibration sample
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6)
FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE

FLAG_SETS = {
    "default": 0,
    "fix_aspect_ratio": cv2.CALIB_FIX_ASPECT_RATIO,
    "fix_principal_point": cv2.CALIB_FIX_PRINCIPAL_POINT,
    "zero_tangent_dist": cv2.CALIB_ZERO_TANGENT_DIST,
    "fix_k3": cv2.CALIB_FIX_K3,
    "fix_k2_k3": cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3,
    "zero_tangent_dist+fix_k3": cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3,
    "fix_aspect_ratio+fix_principal_point+zero_tangent_dist":
        cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_FIX_PRINCIPAL_POINT | cv2.CALIB_ZERO_TANGENT_DIST,
}


def board_points(square):
    """Inner corners row by row (x fastest), z = 0, as OpenCV's samples build them."""
    return np.array([[c * square, r * square, 0.0] for r in range(ROWS) for c in range(COLS)],
                    dtype=np.float64)


def calibrate(obj, img, flags, size):
    """cv2.calibrateCameraExtended; the initial camera matrix is the identity (aspect 1)."""
    k0 = np.eye(3)
    d0 = np.zeros(5)
    rms, k, d, rvecs, tvecs, sd_in, sd_ex, per_view = cv2.calibrateCameraExtended(
        [o.astype(np.float32) for o in obj], [i.astype(np.float32) for i in img], size,
        k0, d0, flags=flags, criteria=CALIB_CRITERIA)
    sd_in = sd_in.ravel()
    return {
        "flags": int(flags),
        "rms": float(rms),
        "camera_matrix": k.tolist(),
        "dist_coeffs": d.ravel()[:5].tolist(),
        "std_devs": {name: float(sd_in[i]) for i, name in
                     enumerate(["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"])},
        "std_devs_extrinsics": sd_ex.ravel().tolist(),
        "per_view_errors": per_view.ravel().tolist(),
        "rvecs": [r.ravel().tolist() for r in rvecs],
        "tvecs": [t.ravel().tolist() for t in tvecs],
    }


def common_meta():
    return {
        "cv2_version": cv2.__version__,
        "criteria": {"type": "COUNT+EPS", "max_iter": CALIB_CRITERIA[1], "eps": CALIB_CRITERIA[2]},
        "note": "object/image points are passed to OpenCV as float32 (what it uses internally); "
                "the values stored here are those float32 values.",
        "board": {"cols": COLS, "rows": ROWS},
        "image_size": list(IMAGE_SIZE),
    }


def synthetic():
    rng = np.random.default_rng(20261212)
    k = np.array([[820.0, 0.0, 331.0], [0.0, 812.0, 236.5], [0.0, 0.0, 1.0]])
    dist = np.array([-0.25, 0.12, 0.0012, -0.0008, -0.03])
    noise = 0.15
    obj_b = board_points(SQUARE)
    centre = obj_b.mean(axis=0)
    obj, img, truth_poses = [], [], []
    while len(img) < 14:
        rvec = rng.uniform(-0.6, 0.6, 3) * np.array([1.0, 1.0, 0.5])
        r, _ = cv2.Rodrigues(rvec)
        dist_z = rng.uniform(380.0, 650.0)
        shift = rng.uniform(-0.25, 0.25, 2) * dist_z * np.array([640 / 820, 480 / 812])
        tvec = np.array([shift[0], shift[1], dist_z]) - r @ centre
        pts, _ = cv2.projectPoints(obj_b, rvec, tvec, k, dist)
        pts = pts.reshape(-1, 2)
        cam = (r @ obj_b.T).T + tvec
        if np.any(cam[:, 2] <= 0):
            continue
        if pts.min() < 10 or pts[:, 0].max() > IMAGE_SIZE[0] - 10 or pts[:, 1].max() > IMAGE_SIZE[1] - 10:
            continue
        pts = pts + rng.normal(0.0, noise, pts.shape)
        obj.append(obj_b.astype(np.float32).astype(np.float64))
        img.append(pts.astype(np.float32).astype(np.float64))
        truth_poses.append({"rvec": rvec.tolist(), "tvec": tvec.tolist()})
    out = common_meta()
    out.update({
        "truth": {"camera_matrix": k.tolist(), "dist_coeffs": dist.tolist(), "noise_px": noise,
                  "poses": truth_poses},
        "square": SQUARE,
        "object_points": [o.tolist() for o in obj],
        "image_points": [i.tolist() for i in img],
        "results": {name: calibrate(obj, img, f, IMAGE_SIZE) for name, f in FLAG_SETS.items()},
    })
    return out


def photos(datasets):
    files = sorted(glob.glob(os.path.join(datasets, "opencv-left", "left*.jpg")))
    if not files:
        sys.exit(f"no photos under {datasets}/opencv-left")
    views = []
    obj, img = [], []
    obj_b = board_points(1.0)
    for f in files:
        gray = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
        found, corners = cv2.findChessboardCorners(gray, (COLS, ROWS), flags=FIND_FLAGS)
        view = {"image": os.path.basename(f), "found": bool(found)}
        if found:
            raw = corners.reshape(-1, 2).astype(np.float64)
            refined = cv2.cornerSubPix(gray, corners.copy(), SUBPIX_WIN, (-1, -1), SUBPIX_CRITERIA)
            refined = refined.reshape(-1, 2).astype(np.float64)
            view["corners_raw"] = raw.tolist()
            view["corners"] = refined.tolist()
            obj.append(obj_b)
            img.append(refined)
        views.append(view)
    out = common_meta()
    out.update({
        "find_chessboard_flags": int(FIND_FLAGS),
        "corner_sub_pix": {"win_size": list(SUBPIX_WIN), "zero_zone": [-1, -1],
                           "criteria": {"type": "COUNT+EPS", "max_iter": SUBPIX_CRITERIA[1],
                                        "eps": SUBPIX_CRITERIA[2]}},
        "square": 1.0,
        "views": views,
        "results": {name: calibrate(obj, img, f, IMAGE_SIZE) for name, f in FLAG_SETS.items()},
    })
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default=os.path.join(ROOT, "..", "shared", "datasets"))
    args = ap.parse_args()
    os.makedirs(OUT_DIR, exist_ok=True)
    for name, data in (("synthetic", synthetic()), ("left", photos(args.datasets))):
        path = os.path.join(OUT_DIR, f"{name}.json")
        with open(path, "w") as fh:
            json.dump(data, fh, indent=1)
        r = data["results"]["default"]
        print(f"{path}: default rms={r['rms']:.6f} K={np.array(r['camera_matrix']).round(3).tolist()}")
        if name == "left":
            print("  found:", sum(v["found"] for v in data["views"]), "of", len(data["views"]))


if __name__ == "__main__":
    main()
