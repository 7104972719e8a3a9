#!/usr/bin/env python3
"""OpenCV on the synthetic chessboard views written by microfid-calib's `synthetic_eval` example.

    cargo run --release -p microfid-calib --example synthetic_eval -- /tmp/calib-synth 18 2.0 7
    .venv-opencv/bin/python tools/opencv_ref/calib_synth.py /tmp/calib-synth

(.venv-opencv is the venv of docs/opencv-parity.md, from tools/requirements.txt; this script
is not a stage of tools/opencv_reference.py and writes nothing to testdata/.)

Reads DIR/truth.json and DIR/view*.png, runs cv2.findChessboardCorners + cv2.cornerSubPix
((11, 11) half window) + cv2.calibrateCamera (flags 0), prints the same accuracy figures as the
example (corner error against the renderer's truth, intrinsics against the true camera) and
writes DIR/opencv.json. Not run by CI.
"""

import json
import os
import sys

import cv2
import numpy as np


def main():
    d = sys.argv[1] if len(sys.argv) > 1 else "/tmp/calib-synth"
    truth = json.load(open(os.path.join(d, "truth.json")))
    cols, rows, sq = truth["cols"], truth["rows"], truth["square"]
    obj = np.array([[c * sq, r * sq, 0] for r in range(rows) for c in range(cols)], np.float32)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-6)
    objs, imgs, errs = [], [], []
    size = None
    for v in truth["views"]:
        g = cv2.imread(os.path.join(d, v["image"]), cv2.IMREAD_GRAYSCALE)
        size = g.shape[::-1]
        ok, c = cv2.findChessboardCorners(g, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            print(f"{v['image']}: not found")
            continue
        c = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2)
        t = np.array(v["corners"])
        for p in c:
            errs.append(np.min(np.linalg.norm(t - p, axis=1)))
        objs.append(obj)
        imgs.append(c.astype(np.float32))
    errs = np.array(errs)
    print(f"found {len(imgs)} of {len(truth['views'])} views; corner error vs truth: rms {np.sqrt(np.mean(errs**2)):.4f} px, max {errs.max():.4f} px")
    rms, k, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None, flags=0,
                                             criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15))
    tk = np.array(truth["camera_matrix"])
    td = np.array(truth["dist_coeffs"])
    dist = dist.ravel()[:5]
    print(f"rms {rms:.4f} px")
    print(f"fx {k[0,0]:.3f} ({100*(k[0,0]/tk[0,0]-1):+.3f} %)  fy {k[1,1]:.3f} ({100*(k[1,1]/tk[1,1]-1):+.3f} %)")
    print(f"cx {k[0,2]:.3f} ({k[0,2]-tk[0,2]:+.3f} px)  cy {k[1,2]:.3f} ({k[1,2]-tk[1,2]:+.3f} px)")
    print(f"dist {np.round(dist, 5).tolist()} truth {np.round(td, 5).tolist()}; k1 error {dist[0]-td[0]:+.5f}")
    json.dump({"cv2_version": cv2.__version__, "rms": rms, "camera_matrix": k.tolist(), "dist_coeffs": dist.tolist(),
               "views_found": len(imgs), "corner_rms_px": float(np.sqrt(np.mean(errs**2))), "corner_max_px": float(errs.max())},
              open(os.path.join(d, "opencv.json"), "w"), indent=1)


if __name__ == "__main__":
    main()
