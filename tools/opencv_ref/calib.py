#!/usr/bin/env python3
"""OpenCV reference outputs for microfid-calib (run by hand, never by CI).

    .venv-opencv/bin/python tools/opencv_reference.py calib [--datasets ../shared/datasets]

(the documented driver, run from the repository root; see docs/opencv-parity.md. It passes
the options after the stage name to this script.)

Writes, relative to the repository root:

* testdata/opencv/calib/synthetic.json -- object/image points of a synthetic 9x6 chessboard
  seen by a known camera (fixed seed, Gaussian pixel noise), and cv2.calibrateCameraExtended's
  result for several flag sets.
* testdata/opencv/calib/left.json -- for each of the 13 OpenCV sample photos
  (opencv-left/left*.jpg, 9x6 inner corners): the corners cv2.findChessboardCorners found (raw),
  after cv2.cornerSubPix (11-px half window), after cv2.cornerSubPix with a 5-px half window
  (the drift check: which 11-px corners slid along an edge to the board's outer boundary), and cv2.calibrateCameraExtended's result on the refined corners
  for the same flag sets.

With --synth DIR (instead of writing the reference files): OpenCV on the synthetic views that
microfid-calib's synthetic_eval example rendered into DIR, side by side with microfid:

    cargo run --release -p microfid-calib --example synthetic_eval -- DIR [VIEWS] [NOISE] [SEED]
    .venv-opencv/bin/python tools/opencv_reference.py calib --synth DIR [--json OUT.json]

DIR holds view*.png, truth.json (the renderer's camera, distortion and exact corners) and
ours.json (microfid's corners and calibration). Printed for OpenCV (findChessboardCorners with
ADAPTIVE_THRESH + NORMALIZE_IMAGE, cornerSubPix with an 11-px half window, calibrateCamera
without flags) and for microfid: views found, corner error against the truth (index-wise, after
the board symmetry that maps the renderer's frame to OpenCV's ordering), RMS, and the errors of
fx, fy (%), cx, cy (px), k1..k3; then OpenCV's calibrateCamera on microfid's corners (solver
parity on these data).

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
# Drift check (the same rule as microfid-calib's chessboard refinement): cornerSubPix with a
# 5-px half window from findChessboardCorners' corners; where the 11-px result lies farther than
# DRIFT_TOL_PX from it, the large window reached the board's outer edge and slid along an edge.
CHECK_WIN = (5, 5)
DRIFT_TOL_PX = 0.5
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
            small = cv2.cornerSubPix(gray, corners.copy(), CHECK_WIN, (-1, -1), SUBPIX_CRITERIA)
            small = small.reshape(-1, 2).astype(np.float64)
            drift = np.linalg.norm(refined - small, axis=1)
            view["corners_raw"] = raw.tolist()
            view["corners"] = refined.tolist()
            view["corners_check_window"] = small.tolist()
            view["drifted"] = [int(i) for i in np.nonzero(drift > DRIFT_TOL_PX)[0]]
            view["max_drift_px"] = float(drift.max())
            obj.append(obj_b)
            img.append(refined)
        views.append(view)
    out = common_meta()
    out.update({
        "find_chessboard_flags": int(FIND_FLAGS),
        "corner_sub_pix": {"win_size": list(SUBPIX_WIN), "zero_zone": [-1, -1],
                           "criteria": {"type": "COUNT+EPS", "max_iter": SUBPIX_CRITERIA[1],
                                        "eps": SUBPIX_CRITERIA[2]}},
        "drift_check": {"win_size": list(CHECK_WIN), "tolerance_px": DRIFT_TOL_PX,
                        "note": "corners_check_window: cornerSubPix with win_size from "
                                "corners_raw; drifted: indices where corners (11-px window) "
                                "is farther than tolerance_px from it"},
        "square": 1.0,
        "views": views,
        "results": {name: calibrate(obj, img, f, IMAGE_SIZE) for name, f in FLAG_SETS.items()},
    })
    return out


# --- --synth: OpenCV vs microfid on rendered views ---------------------------------------



def synth_errors(k, d, truth_k, truth_d):
    d = list(d) + [0.0] * (5 - len(d))
    return {
        "fx_pct": 100.0 * (k[0][0] / truth_k[0][0] - 1.0),
        "fy_pct": 100.0 * (k[1][1] / truth_k[1][1] - 1.0),
        "cx_px": k[0][2] - truth_k[0][2],
        "cy_px": k[1][2] - truth_k[1][2],
        "k1": d[0] - truth_d[0],
        "k2": d[1] - truth_d[1],
        "k3": d[4] - truth_d[4],
    }


def synth_calibrate(obj, img, size):
    rms, k, d, _, _ = cv2.calibrateCamera(
        [o.astype(np.float32) for o in obj], [i.astype(np.float32) for i in img], size,
        np.eye(3), np.zeros(5), flags=0, criteria=CALIB_CRITERIA)
    return float(rms), k.tolist(), d.ravel().tolist()


def synth_compare(directory, json_out=None):
    """OpenCV vs microfid on the rendered views in `directory` (see the module docs)."""
    truth = json.load(open(os.path.join(directory, "truth.json")))
    ours = json.load(open(os.path.join(directory, "ours.json")))
    cols, rows, square = truth["cols"], truth["rows"], truth["square"]
    obj_b = np.array([[c * square, r * square, 0.0] for r in range(rows) for c in range(cols)])
    tk, td = truth["camera_matrix"], truth["dist_coeffs"]
    size = None
    cv_obj, cv_img, cv_err = [], [], []
    for v in truth["views"]:
        gray = cv2.imread(os.path.join(directory, v["image"]), cv2.IMREAD_GRAYSCALE)
        size = (gray.shape[1], gray.shape[0])
        found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=FIND_FLAGS)
        if not found:
            print(f"{v['image']}: OpenCV did not find the board")
            continue
        refined = cv2.cornerSubPix(gray, corners, SUBPIX_WIN, (-1, -1), SUBPIX_CRITERIA)
        refined = refined.reshape(-1, 2).astype(np.float64)
        t = np.array(v["corners"]).reshape(rows, cols, 2)
        # The renderer's board frame vs OpenCV's ordering: the board symmetry (rows and/or
        # columns reversed) that matches best, as in synthetic_eval.
        best = None
        for fr in (False, True):
            for fc in (False, True):
                tt = t[::-1] if fr else t
                tt = tt[:, ::-1] if fc else tt
                e = np.linalg.norm(refined - tt.reshape(-1, 2), axis=1)
                if best is None or e.max() < best[0].max():
                    best = (e, fr, fc)
        e = best[0]
        cv_obj.append(obj_b)
        cv_img.append(refined)
        cv_err.append(e)
    cv_err = np.concatenate(cv_err) if cv_err else np.zeros(1)
    cv_rms, cv_k, cv_d = synth_calibrate(cv_obj, cv_img, size)
    our_img = [np.array(v["corners"]) for v in ours["views"]]
    p_rms, p_k, p_d = synth_calibrate([obj_b] * len(our_img), our_img, size)
    out = {
        "cv2_version": cv2.__version__,
        "views": len(truth["views"]),
        "noise": truth["noise"], "blur": truth["blur"], "seed": truth["seed"],
        "opencv": {"found": len(cv_img), "corner_error_rms": float(np.sqrt(np.mean(cv_err ** 2))),
                   "corner_error_max": float(cv_err.max()), "rms": cv_rms, "camera_matrix": cv_k,
                   "dist_coeffs": cv_d, "errors": synth_errors(cv_k, cv_d, tk, td)},
        "microfid": {"found": len(our_img), "corner_error_rms": ours["corner_error_rms"],
                     "corner_error_max": ours["corner_error_max"], "rms": ours["rms"],
                     "camera_matrix": ours["camera_matrix"], "dist_coeffs": ours["dist_coeffs"],
                     "errors": synth_errors(ours["camera_matrix"], ours["dist_coeffs"], tk, td)},
        "opencv_on_microfid_corners": {"rms": p_rms, "camera_matrix": p_k, "dist_coeffs": p_d},
    }
    print(f"cv2 {cv2.__version__}; {out['views']} views, noise {out['noise']}, "
          f"blur {out['blur']}, seed {out['seed']}")
    hdr = f"{'':10} {'found':>5} {'corner rms':>10} {'max':>7} {'rms':>8} {'fx %':>8} {'fy %':>8} " \
          f"{'cx px':>7} {'cy px':>7} {'k1':>8} {'k2':>8} {'k3':>8}"
    print(hdr)
    for name in ("opencv", "microfid"):
        r = out[name]
        e = r["errors"]
        print(f"{name:10} {r['found']:5d} {r['corner_error_rms']:10.4f} {r['corner_error_max']:7.4f} "
              f"{r['rms']:8.4f} {e['fx_pct']:+8.4f} {e['fy_pct']:+8.4f} {e['cx_px']:+7.3f} "
              f"{e['cy_px']:+7.3f} {e['k1']:+8.5f} {e['k2']:+8.5f} {e['k3']:+8.5f}")
    p = out["opencv_on_microfid_corners"]
    ko = ours["camera_matrix"]
    print(f"OpenCV calibrateCamera on microfid's corners: rms {p['rms']:.6f} (ours {ours['rms']:.6f}), "
          f"max |K diff| {np.abs(np.array(p['camera_matrix']) - np.array(ko)).max():.2e} px")
    if json_out:
        with open(json_out, "w") as fh:
            json.dump(out, fh, indent=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", default=os.path.join(ROOT, "..", "shared", "datasets"))
    ap.add_argument("--synth", metavar="DIR",
                    help="compare with microfid on synthetic_eval's views in DIR instead")
    ap.add_argument("--json", metavar="OUT", help="with --synth: also write the numbers here")
    args = ap.parse_args()
    if args.synth:
        synth_compare(args.synth, args.json)
        return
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
