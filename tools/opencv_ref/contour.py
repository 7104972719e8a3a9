#!/usr/bin/env python3
"""OpenCV reference outputs for microfid-contour (run by hand, never by CI).

Run through the documented driver, from the repository root (see docs/opencv-parity.md):

    .venv-opencv/bin/python tools/opencv_reference.py contour

Writes binary test images (8-bit PNG, 0 = background, 255 = foreground) to
``testdata/contour/<name>.png`` and, for each image, OpenCV's results to
``testdata/opencv/contour/<name>.json``:

* ``find``: ``cv2.findContours`` for every retrieval mode (EXTERNAL, LIST, CCOMP, TREE) and both
  approximation methods (NONE, SIMPLE): the contours as flat ``[x0, y0, x1, y1, ...]`` lists in
  OpenCV's output order, and the hierarchy rows ``[next, previous, first_child, parent]``.
* ``approx``: ``cv2.approxPolyDP`` applied to every contour of (LIST, NONE), closed and open,
  for fixed epsilons and for ``0.02 * cv2.arcLength(c, True)``; each entry records the epsilon
  actually used so the Rust test does not depend on the arc length being bit-identical.
* ``digest`` (large images only, instead of ``find``/``approx``): per mode and method the number
  of contours, the number of points and an FNV-1a 64-bit hash of the sequence of 32-bit values
  ``n, (len, x0, y0, ..., next, prev, child, parent) for each contour`` (each value as four
  little-endian bytes), which keeps the committed files small for frames with thousands of
  contours.
* ``perimeter``: ``cv2.arcLength(c, True)`` and ``cv2.contourArea(c, oriented=True)`` of every
  (LIST, NONE) contour, for the helper functions.

* ``detector/<frame>.json`` with ``detector/<frame>_{bright,dark}.png``: the marker detector's
  polygon rule on the frames rendered by microfid-synth in ``testdata/golden/`` (read only). The
  masks are OpenCV's versions of the detector's two masks (``adaptiveThreshold`` MEAN_C, block
  31: bright = THRESH_BINARY with C = -7, dark = THRESH_BINARY_INV with C = 8; see
  ``crates/microfid-detect/src/detector.rs``); for every ``RETR_EXTERNAL`` /
  ``CHAIN_APPROX_NONE`` contour of each mask that the detector simplifies (``collect_quads``:
  between ``min_points`` and ``max_points`` points) the file stores its index, the epsilon
  ``0.05 * len(contour)`` and ``cv2.approxPolyDP(contour, epsilon, True)``; all contours of the
  mask are covered by their count, point count and FNV-1a digest (as for ``digest``).

The Rust test (``crates/microfid-contour/tests/opencv_parity.rs``) reads the PNGs and JSON files;
it never needs Python or OpenCV.
"""

import json
import os
import sys

import cv2
import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
IMG_DIR = os.path.join(ROOT, "testdata", "contour")
OUT_DIR = os.path.join(ROOT, "testdata", "opencv", "contour")
# The real photos, next to the repository root.
SHARED = os.path.join(ROOT, "..", "shared", "datasets", "opencv-left")

MODES = {
    "EXTERNAL": cv2.RETR_EXTERNAL,
    "LIST": cv2.RETR_LIST,
    "CCOMP": cv2.RETR_CCOMP,
    "TREE": cv2.RETR_TREE,
}
METHODS = {"NONE": cv2.CHAIN_APPROX_NONE, "SIMPLE": cv2.CHAIN_APPROX_SIMPLE}
FIXED_EPS = [1.0, 2.5]
REL_EPS = 0.02


def tiny_images():
    """Hand-made small cases (also covered by hand-checked Rust unit tests)."""
    imgs = {}
    a = np.zeros((5, 5), np.uint8)
    a[2, 2] = 255
    imgs["single_pixel"] = a

    a = np.zeros((5, 9), np.uint8)
    a[2, 1:8] = 255
    imgs["hline"] = a

    a = np.zeros((9, 5), np.uint8)
    a[1:8, 2] = 255
    imgs["vline"] = a

    a = np.zeros((8, 8), np.uint8)
    for i in range(1, 7):
        a[i, i] = 255
    imgs["diagonal"] = a

    a = np.zeros((10, 10), np.uint8)
    a[2:8, 2:8] = 255
    imgs["square"] = a

    a = np.zeros((12, 12), np.uint8)
    a[2:10, 2:10] = 255
    a[4:8, 4:8] = 0
    imgs["ring"] = a

    # Nested squares and rings: outer ring, inner ring, solid centre, plus a separate blob.
    a = np.zeros((40, 48), np.uint8)
    a[2:38, 2:38] = 255
    a[5:35, 5:35] = 0
    a[8:32, 8:32] = 255
    a[11:29, 11:29] = 0
    a[14:26, 14:26] = 255
    a[17:23, 17:23] = 0
    a[19:21, 19:21] = 255
    a[10:20, 40:46] = 255
    a[30:33, 40:46] = 255
    a[31, 42] = 0
    imgs["nested"] = a

    # Foreground touching every image border, including corners and a full-width row.
    a = np.zeros((16, 20), np.uint8)
    a[0:4, 0:5] = 255
    a[0, 10:20] = 255
    a[6:12, 16:20] = 255
    a[8:10, 18:20] = 0
    a[13:16, 0:3] = 255
    a[15, 0:20] = 255
    a[5:9, 0] = 255
    imgs["border"] = a

    a = np.full((6, 7), 255, np.uint8)
    imgs["full"] = a

    a = np.full((9, 9), 255, np.uint8)
    a[3:6, 3:6] = 0
    imgs["full_with_hole"] = a

    # Diagonal (8-connected) pixels and checkerboards.
    a = np.zeros((10, 10), np.uint8)
    a[1::2, 1::2] = 255
    a[2::2, 2::2] = 255
    imgs["checker"] = a

    # Thick ring whose left side is one pixel wide (EXTERNAL corner case).
    a = np.zeros((12, 14), np.uint8)
    a[2:10, 2:12] = 255
    a[4:8, 3:8] = 0
    imgs["thin_left_ring"] = a
    return imgs


def random_blobs(seed, h, w, sigma, thresh):
    rng = np.random.default_rng(seed)
    noise = rng.random((h, w)).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), sigma)
    blurred = (blurred - blurred.min()) / max(1e-9, blurred.max() - blurred.min())
    return np.where(blurred > thresh, 255, 0).astype(np.uint8)


def photo(file="left01.jpg", block=15, c=7, y0=120, x0=160):
    src = os.path.join(SHARED, file)
    gray = cv2.imread(src, cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise SystemExit(f"cannot read {src}")
    binary = cv2.adaptiveThreshold(
        gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, block, c
    )
    # A 320 x 240 crop of the chessboard keeps the committed JSON small (< 2 MB in total) while
    # still producing several hundred contours (more than OpenCV's 7-bit label range).
    return np.ascontiguousarray(binary[y0 : y0 + 240, x0 : x0 + 320])


def flat(c):
    return [int(v) for v in c.reshape(-1)]


def reference(name, img):
    cv2.imwrite(os.path.join(IMG_DIR, name + ".png"), img)
    back = cv2.imread(os.path.join(IMG_DIR, name + ".png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(back, img)
    out = {
        "opencv_version": cv2.__version__,
        "image": f"testdata/contour/{name}.png",
        "width": int(img.shape[1]),
        "height": int(img.shape[0]),
        "find": [],
        "approx": [],
        "perimeter": [],
    }
    for mname, mode in MODES.items():
        for aname, method in METHODS.items():
            contours, hierarchy = cv2.findContours(img.copy(), mode, method)
            h = [] if hierarchy is None else hierarchy.reshape(-1, 4).tolist()
            out["find"].append(
                {
                    "mode": mname,
                    "method": aname,
                    "contours": [flat(c) for c in contours],
                    "hierarchy": h,
                }
            )
    contours, _ = cv2.findContours(img.copy(), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    for c in contours:
        out["perimeter"].append(
            [float(cv2.arcLength(c, True)), float(cv2.contourArea(c, oriented=True))]
        )
    for closed in (True, False):
        for eps in FIXED_EPS + ["rel"]:
            results = []
            epsilons = []
            for c in contours:
                e = REL_EPS * cv2.arcLength(c, True) if eps == "rel" else eps
                epsilons.append(float(e))
                results.append(flat(cv2.approxPolyDP(c, e, closed)))
            out["approx"].append(
                {
                    "source": "LIST/NONE",
                    "closed": closed,
                    "epsilon_kind": "rel0.02" if eps == "rel" else "fixed",
                    "epsilons": epsilons,
                    "results": results,
                }
            )
    path = os.path.join(OUT_DIR, name + ".json")
    with open(path, "w") as f:
        json.dump(out, f, separators=(",", ":"))
    n = len(contours)
    print(f"{name}: {img.shape[1]}x{img.shape[0]}, {n} contours, {os.path.getsize(path)} bytes")


FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3


def fnv1a(values):
    h = FNV_OFFSET
    for v in values:
        for b in int(v & 0xFFFFFFFF).to_bytes(4, "little"):
            h = ((h ^ b) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
    return h


def digest_reference(name, img):
    cv2.imwrite(os.path.join(IMG_DIR, name + ".png"), img)
    out = {
        "opencv_version": cv2.__version__,
        "image": f"testdata/contour/{name}.png",
        "width": int(img.shape[1]),
        "height": int(img.shape[0]),
        "digest": [],
    }
    for mname, mode in MODES.items():
        for aname, method in METHODS.items():
            contours, hierarchy = cv2.findContours(img.copy(), mode, method)
            h = [] if hierarchy is None else hierarchy.reshape(-1, 4).tolist()
            values = [len(contours)]
            for c, row in zip(contours, h):
                values.append(len(c))
                values.extend(flat(c))
                values.extend(row)
            out["digest"].append(
                {
                    "mode": mname,
                    "method": aname,
                    "contours": len(contours),
                    "points": int(sum(len(c) for c in contours)),
                    "fnv1a": f"{fnv1a(values):016x}",
                }
            )
    path = os.path.join(OUT_DIR, name + ".digest.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    print(f"{name}: {img.shape[1]}x{img.shape[0]}, digest, {out['digest'][1]['contours']} contours")


# The marker detector's settings (crates/microfid-detect/src/config.rs defaults).
DETECTOR_BLOCK = 31
DETECTOR_OFFSET = 7
DETECTOR_EPS_RATE = 0.05
DETECTOR_MIN_SIDE_PX = 12.0
DETECTOR_MAX_PERIMETER_RATE = 1.0
GOLDEN = ["many-markers", "nominal-60px", "small-16px", "tilt-60", "large-200px-dark",
          "blurry-noisy", "clutter"]


def detector_reference(frame):
    """The detector's approxPolyDP rule on OpenCV's versions of its masks of a golden frame."""
    src_path = os.path.join(ROOT, "testdata", "golden", frame + ".png")
    gray = cv2.imread(src_path, cv2.IMREAD_UNCHANGED)
    if gray is None or gray.ndim != 2:
        raise SystemExit(f"cannot read {src_path} as an 8-bit grey PNG")
    det_dir = os.path.join(OUT_DIR, "detector")
    os.makedirs(det_dir, exist_ok=True)
    out = {
        "opencv_version": cv2.__version__,
        "frame": f"testdata/golden/{frame}.png",
        "rule": {"retrieval": "EXTERNAL", "approx": "NONE", "closed": True,
                 "epsilon": f"{DETECTOR_EPS_RATE} * number of contour points",
                 "epsilon_rate": DETECTOR_EPS_RATE},
        "masks": [],
    }
    for polarity, ttype, c in [("bright", cv2.THRESH_BINARY, -DETECTOR_OFFSET),
                               ("dark", cv2.THRESH_BINARY_INV, DETECTOR_OFFSET + 1)]:
        mask = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, ttype,
                                     DETECTOR_BLOCK, c)
        name = f"{frame}_{polarity}.png"
        cv2.imwrite(os.path.join(det_dir, name), mask, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        contours, hierarchy = cv2.findContours(mask.copy(), cv2.RETR_EXTERNAL,
                                               cv2.CHAIN_APPROX_NONE)
        h = [] if hierarchy is None else hierarchy.reshape(-1, 4).tolist()
        values = [len(contours)]
        for cnt, row in zip(contours, h):
            values.append(len(cnt))
            values.extend(flat(cnt))
            values.extend(row)
        # The detector's size window (collect_quads: min_points, max_points, integer casts).
        min_points = int(4.0 * DETECTOR_MIN_SIDE_PX * 0.7)
        max_points = int(DETECTOR_MAX_PERIMETER_RATE * 2.0 * (mask.shape[0] + mask.shape[1]) * 1.5)
        indices, epsilons, results = [], [], []
        for i, cnt in enumerate(contours):
            if not min_points <= len(cnt) <= max_points:
                continue
            e = DETECTOR_EPS_RATE * len(cnt)
            indices.append(i)
            epsilons.append(float(e))
            results.append(flat(cv2.approxPolyDP(cnt, e, True)))
        out["masks"].append({
            "polarity": polarity,
            "threshold": {"method": "MEAN_C", "type": "BINARY" if ttype == cv2.THRESH_BINARY
                          else "BINARY_INV", "block_size": DETECTOR_BLOCK, "c": float(c)},
            "image": f"testdata/opencv/contour/detector/{name}",
            "width": int(mask.shape[1]),
            "height": int(mask.shape[0]),
            "contours": len(contours),
            "points": int(sum(len(c) for c in contours)),
            "fnv1a": f"{fnv1a(values):016x}",
            "min_points": min_points,
            "max_points": max_points,
            "indices": indices,
            "epsilons": epsilons,
            "results": results,
        })
    path = os.path.join(det_dir, frame + ".json")
    with open(path, "w") as f:
        json.dump(out, f, separators=(",", ":"))
    quads = sum(len(r) == 8 for m in out["masks"] for r in m["results"])
    n = sum(len(m["results"]) for m in out["masks"])
    total = sum(m["contours"] for m in out["masks"])
    print(f"detector/{frame}: {total} contours, {n} in the size window, {quads} quads, "
          f"{os.path.getsize(path)} bytes")


def main():
    os.makedirs(IMG_DIR, exist_ok=True)
    os.makedirs(OUT_DIR, exist_ok=True)
    imgs = tiny_images()
    imgs["blobs_a"] = random_blobs(1, 48, 64, 2.0, 0.55)
    imgs["blobs_b"] = random_blobs(2, 60, 80, 1.2, 0.5)
    imgs["blobs_c"] = random_blobs(3, 120, 160, 3.0, 0.45)
    imgs["noise"] = random_blobs(4, 40, 50, 0.01, 0.5)
    imgs["photo"] = photo()
    # Fine threshold on another view: many small contours (label wrap-around in TREE/CCOMP).
    imgs["photo_fine"] = photo("left02.jpg", 5, 2, 0, 0)
    for name, img in imgs.items():
        reference(name, img)
    # Large frames: digests only. The synthetic frame is the 640 x 480 frame of
    # benches/benches/contour.rs (generator shared with contour_timing.py).
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from contour_timing import synthetic_frame

    digest_reference("synthetic_640x480", synthetic_frame(640, 480, 640))
    full = cv2.adaptiveThreshold(
        cv2.imread(os.path.join(SHARED, "left03.jpg"), cv2.IMREAD_GRAYSCALE),
        255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, 7, 3,
    )
    digest_reference("photo_full", full)
    for frame in GOLDEN:
        detector_reference(frame)


if __name__ == "__main__":
    main()
