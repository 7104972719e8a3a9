#!/usr/bin/env python3
"""Times OpenCV on exactly the frames of the Rust `detect` bench (benches/benches/detect.rs):
the adaptive threshold, the contour tracing of its mask, and the paper's whole detection
pipeline built from OpenCV calls, single-threaded by default. Optional, run by hand; see
docs/opencv-speed.md. From the repository root:

    # 1. the bench's frames as PNG plus manifest.json (same MultiMarker presets, seed 5)
    cargo run --release -j 1 -p microfid-benches --example bench_frames -- out/bench-frames
    # 2. OpenCV side (prints a table; --json writes every number)
    .venv-opencv/bin/python tools/opencv_ref/pipeline_timing.py out/bench-frames \
        [--threads 1] [--min-time 1] [--rounds 4] [--json out/opencv-speed.json]
    # 3. side by side: after `cargo bench -p microfid-benches --bench detect -- --warm-up-time 1
    #    --measurement-time 3`, read criterion's medians from that target directory
    .venv-opencv/bin/python tools/opencv_ref/pipeline_timing.py out/bench-frames \
        --criterion target

(.venv-opencv is the venv of docs/opencv-parity.md, from tools/requirements.txt; this script
is not a stage of tools/opencv_reference.py and writes nothing to testdata/.)

Every number is a median of repeated calls (at least --min-time seconds, at least 7 calls,
after one warm-up call), taken in --rounds rounds over all frames; the smallest of the
per-round medians is reported (load from other processes only ever adds time), with the
thread's CPU time alongside. What is timed, in milliseconds, and the Rust bench it pairs with:

- ``threshold``: one ``cv2.adaptiveThreshold(MEAN_C, THRESH_BINARY, block 31, C = -7)``, the
  bright mask ``src - mean > 7`` (pairs with ``detect/stage/threshold``, one mask).
- ``thr_both_adaptive``: both masks from two adaptiveThreshold calls: the one above plus
  ``THRESH_BINARY_INV, C = 8``, i.e. ``mean - src > 7`` (OpenCV's INV rule is
  ``src - mean <= -C``, so C = 7 would give ``mean - src >= 7``; the script counts how many
  pixels that changes).
- ``thr_both_box``: both masks the way the detector computes them (one local mean, two
  comparisons; pairs with ``detect/stage/masks``, ``polarity_masks_into``): one ``cv2.boxFilter`` (31 x 31, normalised, BORDER_REPLICATE|BORDER_ISOLATED,
  the filter adaptiveThreshold calls), then per mask a saturating ``cv2.subtract`` and a
  ``cv2.threshold(7)``. The script checks that the masks equal the adaptiveThreshold ones.
- ``contours``: ``cv2.findContours(RETR_EXTERNAL, CHAIN_APPROX_NONE)`` of the bright mask (pairs
  with ``detect/stage/contours``); ``contours_both``: of both masks.
- ``pipeline``: grey frame in, decoded markers out (pairs with ``detect/full/1-thread``):
  [GaussianBlur, off by default as in DetectorConfig] -> both masks (``--masks box`` or
  ``adaptive``) -> findContours on each -> point-count filter -> approxPolyDP(eps = 0.05 x the
  contour's point count, as the detector) -> 4 vertices, isContourConvex, sides and diagonals
  >= 6 px, perimeter in [48 px, 2 (w + h)], corners >= 2 px from the border, contour/quad area
  mismatch <= 0.2, centroid-to-diagonal-centre <= 0.15 side -> cornerSubPix (half-window
  max(2, round(cell / 2)), 30 iterations / 0.01) -> getPerspectiveTransform + warpPerspective
  to a 24 x 24 cell image (4 x 4 px per cell) -> resize INTER_AREA to the 6 x 6 cell means ->
  Otsu threshold of the 36 means, contrast >= 10 -> the marker-spec decode (border all S,
  exactly one S interior corner, 11 bits, even number of D cells) -> duplicates removed.

The decoder here is written from shared/marker-spec.md, not from the Rust codec; found IDs,
rotations and corner errors are checked against the manifest's ground truth, so a reader can
see that the OpenCV pipeline really finds the markers. It is the paper's pipeline, not a copy of
microfid: microfid refines corners by fitting the four edges (not cornerSubPix) and has extra
rejection checks (border pre-filter, ground contrast, confidence). Per-contour work runs in
Python, which adds interpreter overhead (reported as ``py_candidates``, the number of contours
that reach approxPolyDP).
"""

import argparse
import json
import math
import os
import pathlib
import platform
import statistics
import sys
import time

import cv2
import numpy as np

BLOCK = 31
OFFSET = 7  # DetectorConfig::threshold_offset: a pixel counts when it differs by > 7
EPS_RATE = 0.05
MIN_SIDE = 12.0
MAX_PERIMETER_RATE = 1.0
MIN_BORDER = 2.0
MAX_AREA_MISMATCH = 0.2
MAX_CENTER_OFFSET = 0.15
MIN_CONTRAST = 10.0
CELL_PX = 4  # warped pixels per cell side
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.01)
BORDER = cv2.BORDER_REPLICATE | cv2.BORDER_ISOLATED

# marker-spec.md: identity bits k -> cell (i, j) in the marker frame; parity cell (3, 4).
BIT_CELLS = [(2, 1), (3, 1), (1, 2), (2, 2), (3, 2), (4, 2), (1, 3), (2, 3), (3, 3), (4, 3), (2, 4)]
PARITY_CELL = (3, 4)
# Interior corners A, B, C, D as (row, col) of the upright grid (row = 5 - j, col = i).
A_RC, B_RC, C_RC, D_RC = (4, 1), (4, 4), (1, 4), (1, 1)


def median_ms(fn, min_time, min_runs=7):
    """Medians of fn()'s wall time and of this thread's CPU time, the run count and the fastest
    wall time, in ms, after one warm-up call.

    With cv2.setNumThreads(1) OpenCV runs in the calling thread, so the CPU time excludes the
    time other processes hold the core: a check of the wall time on a loaded machine.
    """
    fn()
    wall, cpu = [], []
    start = time.perf_counter()
    while time.perf_counter() - start < min_time or len(wall) < min_runs:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return 1e3 * statistics.median(wall), 1e3 * statistics.median(cpu), len(wall), 1e3 * min(wall)


# ---------------------------------------------------------------------------- threshold

def masks_adaptive(g, out=None):
    """Both masks from two adaptiveThreshold calls (bright: src - mean > 7, dark: mean - src > 7)."""
    b, d = (None, None) if out is None else out
    b = cv2.adaptiveThreshold(g, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, BLOCK, -OFFSET, dst=b)
    d = cv2.adaptiveThreshold(g, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, BLOCK, OFFSET + 1, dst=d)
    return b, d


class BoxMasks:
    """Both masks from one local mean, reusing its buffers: bright = (src -sat mean) > 7,
    dark = (mean -sat src) > 7 with saturating uint8 subtractions and cv2.threshold.

    (cv2.add/subtract/compare with a Python scalar take a slow generic path in OpenCV 4.12,
    ten times slower than the matrix-matrix forms, so the scalar form is avoided.)
    """

    def __init__(self, shape):
        self.mean = np.empty(shape, np.uint8)
        self.diff = np.empty(shape, np.uint8)
        self.bright = np.empty(shape, np.uint8)
        self.dark = np.empty(shape, np.uint8)

    def __call__(self, g):
        cv2.boxFilter(g, -1, (BLOCK, BLOCK), dst=self.mean, normalize=True, borderType=BORDER)
        cv2.subtract(g, self.mean, dst=self.diff)
        cv2.threshold(self.diff, OFFSET, 255, cv2.THRESH_BINARY, dst=self.bright)
        cv2.subtract(self.mean, g, dst=self.diff)
        cv2.threshold(self.diff, OFFSET, 255, cv2.THRESH_BINARY, dst=self.dark)
        return self.bright, self.dark


def external_contours(mask):
    return cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0]


# ---------------------------------------------------------------------------- quads

def quad_candidate(contour, poly, w, h):
    """The detector's geometric checks; returns 4 corners clockwise on the y-down image.

    Plain Python floats: for four points they are several times faster than numpy calls.
    """
    if len(poly) != 4 or not cv2.isContourConvex(poly):
        return None
    q = [(float(p[0][0]), float(p[0][1])) for p in poly]
    signed = 0.5 * sum(q[i][0] * q[(i + 1) % 4][1] - q[(i + 1) % 4][0] * q[i][1] for i in range(4))
    if signed < 0:
        q = [q[0], q[3], q[2], q[1]]
    quad_area = abs(signed)
    sides = [math.dist(q[i], q[(i + 1) % 4]) for i in range(4)]
    perimeter = sum(sides)
    if perimeter < 4 * MIN_SIDE or perimeter > MAX_PERIMETER_RATE * 2 * (w + h):
        return None
    min_side = 0.5 * MIN_SIDE
    if min(sides) < min_side or math.dist(q[0], q[2]) < min_side or math.dist(q[1], q[3]) < min_side:
        return None
    if any(x < MIN_BORDER or y < MIN_BORDER or x > w - 1 - MIN_BORDER or y > h - 1 - MIN_BORDER
           for x, y in q):
        return None
    m = cv2.moments(contour)
    if quad_area <= 0 or m["m00"] == 0 or abs(abs(m["m00"]) - quad_area) > MAX_AREA_MISMATCH * quad_area:
        return None
    # Diagonal intersection against the contour's area centroid.
    d1 = (q[2][0] - q[0][0], q[2][1] - q[0][1])
    d2 = (q[3][0] - q[1][0], q[3][1] - q[1][1])
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        return None
    t = ((q[1][0] - q[0][0]) * d2[1] - (q[1][1] - q[0][1]) * d2[0]) / den
    centre = (q[0][0] + d1[0] * t, q[0][1] + d1[1] * t)
    centroid = (m["m10"] / m["m00"], m["m01"] / m["m00"])
    if math.dist(centroid, centre) > MAX_CENTER_OFFSET * perimeter / 4:
        return None
    return np.array(q, np.float32), perimeter


# ---------------------------------------------------------------------------- decode

UNIT = np.float32([[0, 0], [6, 0], [6, 6], [0, 6]])
# Warped pixel (x, y), centre at integers, is cell point ((x + 0.5) / k, (y + 0.5) / k).
PIX_TO_CELL = np.array([[1 / CELL_PX, 0, 0.5 / CELL_PX], [0, 1 / CELL_PX, 0.5 / CELL_PX], [0, 0, 1]])


def rot_index(r, row, col):
    """Index into a flat 6 x 6 grid of the cell that ``np.rot90(grid, r)[row][col]`` reads."""
    return [row * 6 + col, col * 6 + 5 - row, (5 - row) * 6 + 5 - col, (5 - col) * 6 + row][r % 4]


BORDER_IDX = [r * 6 + c for r in range(6) for c in range(6) if r in (0, 5) or c in (0, 5)]
# For each turn r: indices of A, B, C, D, the 11 bits and the parity cell in the image grid.
ROT_TABLES = [([rot_index(r, *rc) for rc in (A_RC, B_RC, C_RC, D_RC)],
               [rot_index(r, 5 - j, i) for i, j in BIT_CELLS]) for r in range(4)]


def decode_cells(same):
    """marker-spec.md on 36 booleans (True = S) in image order, index row * 6 + col.

    Returns (id, r) with r the number of counter-clockwise quarter turns (np.rot90) that make
    the grid upright, or None. Plain Python lists: for 36 cells they beat numpy calls.
    """
    if not all(same[i] for i in BORDER_IDX):
        return None
    for r, (abcd, bits) in enumerate(ROT_TABLES):
        a, b, c, d = (same[i] for i in abcd)
        if a and not (b or c or d):
            break
    else:
        return None  # no S interior corner, or several (only one can be A with B, C, D all D)
    marker_id = sum(1 << k for k, i in enumerate(bits) if same[i])
    if (36 - sum(same)) % 2 != 0:  # the number of D cells must be even
        return None
    return marker_id, r


def decode_quad(gray, q, perimeter, bright_border):
    """cornerSubPix, unwarp, threshold the cells, decode. Returns a dict or None."""
    cell = perimeter / 24.0
    half = max(2, int(round(0.5 * cell)))
    corners = q.reshape(4, 1, 2).copy()
    cv2.cornerSubPix(gray, corners, (half, half), (-1, -1), SUBPIX_CRITERIA)
    corners = corners.reshape(4, 2)
    hmat = cv2.getPerspectiveTransform(UNIT, corners)  # cell units -> image pixels
    warped = cv2.warpPerspective(gray, hmat @ PIX_TO_CELL, (6 * CELL_PX, 6 * CELL_PX),
                                 flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REPLICATE)
    cells = cv2.resize(warped, (6, 6), interpolation=cv2.INTER_AREA)
    t, _ = cv2.threshold(cells, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    values = cells.ravel().tolist()
    hi = [v > t for v in values]
    n_hi = sum(hi)
    if n_hi in (0, 36):
        return None
    mean_hi = sum(v for v, b in zip(values, hi) if b) / n_hi
    mean_lo = sum(v for v, b in zip(values, hi) if not b) / (36 - n_hi)
    if mean_hi - mean_lo < MIN_CONTRAST:
        return None
    dec = decode_cells(hi if bright_border else [not b for b in hi])
    if dec is None:
        return None
    marker_id, r = dec
    # Origin: the candidate corner that np.rot90(., r) carries to the bottom-left; then the
    # spec's order (counter-clockwise seen face-on) is descending detector indices.
    origin = (3 + r) % 4
    ordered = corners[[(origin - n) % 4 for n in range(4)]]
    x_axis = ordered[1] - ordered[0]
    rotation = int(round(math.atan2(-x_axis[1], x_axis[0]) / (math.pi / 2))) % 4
    centre = cv2.perspectiveTransform(np.float32([[[3, 3]]]), hmat)[0, 0]
    return {"id": marker_id, "rotation": rotation, "polarity": "bright" if bright_border else "dark",
            "corners": ordered.astype(float).tolist(), "center": centre.astype(float).tolist(),
            "side": float(perimeter / 4)}


class Pipeline:
    """The paper's pipeline from OpenCV calls, buffers reused frame after frame."""

    def __init__(self, shape, masks="box", blur_sigma=0.0):
        self.box = BoxMasks(shape)
        self.masks = masks
        self.out = (np.empty(shape, np.uint8), np.empty(shape, np.uint8))
        self.blur_sigma = blur_sigma
        self.smoothed = np.empty(shape, np.uint8)
        self.stats = {}

    def __call__(self, gray):
        h, w = gray.shape
        src = gray
        if self.blur_sigma > 0:
            src = cv2.GaussianBlur(gray, (0, 0), self.blur_sigma, dst=self.smoothed,
                                   borderType=cv2.BORDER_REPLICATE)
        bright, dark = self.box(src) if self.masks == "box" else masks_adaptive(src, self.out)
        min_points = int(4 * MIN_SIDE * 0.7)
        max_points = int(MAX_PERIMETER_RATE * 2 * (w + h) * 1.5)
        found, n_contours, n_cand, n_quads = [], 0, 0, 0
        for mask, bright_border in ((bright, True), (dark, False)):
            contours = external_contours(mask)
            n_contours += len(contours)
            for c in contours:
                n = len(c)
                if n < min_points or n > max_points:
                    continue
                n_cand += 1
                poly = cv2.approxPolyDP(c, EPS_RATE * n, True)
                if len(poly) != 4:
                    continue
                cand = quad_candidate(c, poly, w, h)
                if cand is None:
                    continue
                n_quads += 1
                det = decode_quad(gray, cand[0], cand[1], bright_border)
                if det is not None:
                    found.append(det)
        kept = []
        for d in sorted(found, key=lambda d: d["id"]):
            if not any(k["id"] == d["id"] and math.dist(k["center"], d["center"]) < 0.25 * min(k["side"], d["side"])
                       for k in kept):
                kept.append(d)
        kept.sort(key=lambda d: (d["id"], d["center"][0]))
        self.stats = {"contours": n_contours, "py_candidates": n_cand, "quads": n_quads, "decoded": len(found)}
        return kept


# ---------------------------------------------------------------------------- checks

def check_against_truth(found, truth):
    """Matches found markers to truth by ID; returns (correct, wrong, missing, max corner err)."""
    by_id = {t["id"]: t for t in truth}
    correct, wrong, errs = [], [], []
    for d in found:
        t = by_id.get(d["id"])
        if t is None or math.dist(d["center"], np.mean(t["corners"], axis=0)) > 0.5 * d["side"]:
            wrong.append(d["id"])
            continue
        err = max(math.dist(a, b) for a, b in zip(d["corners"], t["corners"]))
        errs.append(err)
        correct.append(d["id"] if d["rotation"] == t["rotation"] else f"{d['id']}(rot {d['rotation']}!={t['rotation']})")
    missing = sorted(set(by_id) - {d["id"] for d in found})
    return correct, wrong, missing, (max(errs) if errs else None)


def read_criterion(path):
    """Medians (ms) of every bench under a criterion dir: {(group, value): ms}."""
    root = pathlib.Path(path)
    if (root / "criterion").is_dir():
        root = root / "criterion"
    out = {}
    for bench in root.glob("**/new/benchmark.json"):
        est = bench.parent / "estimates.json"
        if not est.is_file():
            continue
        meta = json.loads(bench.read_text())
        median_ns = json.loads(est.read_text())["median"]["point_estimate"]
        out[(meta["group_id"], meta.get("value_str") or meta.get("function_id"))] = median_ns / 1e6
    return out, root


def uptime():
    try:
        return [float(x) for x in pathlib.Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("frames", type=pathlib.Path, help="directory written by the bench_frames example")
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (default 1)")
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds of repeated runs per median")
    ap.add_argument("--rounds", type=int, default=4,
                    help="rounds over all frames; each number is the smallest of its per-round medians")
    ap.add_argument("--masks", choices=["box", "adaptive"], default="box",
                    help="how the pipeline makes its two masks (default: one boxFilter, two subtract + threshold)")
    ap.add_argument("--blur", type=float, default=0.0, help="GaussianBlur sigma before the threshold (0: none)")
    ap.add_argument("--criterion", metavar="DIR", help="target dir (or its criterion/) of a `--bench detect` run")
    ap.add_argument("--only", help="time only frames whose name contains this")
    ap.add_argument("--json", metavar="OUT", type=pathlib.Path, help="write every number as JSON")
    args = ap.parse_args()

    cv2.setNumThreads(args.threads)
    manifest = json.loads((args.frames / "manifest.json").read_text())
    load_before = uptime()
    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, Python {platform.python_version()}, "
          f"cv2 threads {cv2.getNumThreads()}, CPUs {os.cpu_count()}, load {load_before}")
    print(f"pipeline: masks={args.masks}, blur sigma={args.blur}; {args.rounds} rounds, "
          f"median of >= {args.min_time} s of runs per round\n")

    # Set-up and checks per frame (not timed), then the timings in rounds over all frames.
    rows, jobs = [], []
    for fr in manifest["frames"]:
        if args.only and args.only not in fr["name"]:
            continue
        gray = cv2.imread(str(args.frames / fr["file"]), cv2.IMREAD_UNCHANGED)
        if gray is None or gray.ndim != 2 or gray.dtype != np.uint8:
            sys.exit(f"{fr['file']}: not an 8-bit grey PNG")
        if gray.shape != (fr["height"], fr["width"]):
            sys.exit(f"{fr['file']}: {gray.shape[::-1]} is not the manifest's size")
        row = {"name": fr["name"], "width": fr["width"], "height": fr["height"], "markers": fr["markers"]}

        # Equivalence of the threshold variants.
        box = BoxMasks(gray.shape)
        b_box, d_box = (m.copy() for m in box(gray))
        b_ad, d_ad = masks_adaptive(gray)
        d_c7 = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, BLOCK, OFFSET)
        row["masks_equal"] = bool(np.array_equal(b_box, b_ad) and np.array_equal(d_box, d_ad))
        row["inv_c7_extra_pixels"] = int(np.count_nonzero(d_c7 != d_ad))
        row["mask_fraction"] = [float(np.count_nonzero(b_ad)) / gray.size, float(np.count_nonzero(d_ad)) / gray.size]
        row["n_contours_bright"] = len(external_contours(b_ad))

        pipe = Pipeline(gray.shape, args.masks, args.blur)
        found = pipe(gray)
        row["stats"] = pipe.stats
        correct, wrong, missing, max_err = check_against_truth(found, fr["truth"])
        row["found"] = found
        row["check"] = {"correct": correct, "wrong": wrong, "missing": missing, "max_corner_err_px": max_err,
                        "microfid_ids": fr.get("microfid_ids")}
        err = f"{max_err:.3f}" if max_err is not None else "-"
        print(f"{fr['name']:>13}: OpenCV pipeline found {len(found)}/{fr['markers']}: IDs {[d['id'] for d in found]} "
              f"(correct {correct}, wrong {wrong}, missing {missing}, max corner error {err} px; "
              f"{pipe.stats}); microfid finds {fr.get('microfid_ids')}")
        print(f"{'':>13}  masks: boxFilter + 2 x (subtract, threshold) == adaptiveThreshold "
              f"BINARY -7 / BINARY_INV 8: {row['masks_equal']}; BINARY_INV C=7 differs in "
              f"{row['inv_c7_extra_pixels']} px; {row['n_contours_bright']} outer contours in the bright mask")

        one = np.empty_like(gray)
        out2 = (np.empty_like(gray), np.empty_like(gray))
        jobs.append((row, {
            "threshold": lambda g=gray, o=one: cv2.adaptiveThreshold(
                g, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, BLOCK, -OFFSET, dst=o),
            "thr_both_adaptive": lambda g=gray, o=out2: masks_adaptive(g, o),
            "thr_both_box": lambda g=gray, f=box: f(g),
            "contours": lambda m=b_ad: external_contours(m),
            "contours_both": lambda b=b_ad, d=d_ad: (external_contours(b), external_contours(d)),
            "pipeline": lambda g=gray, f=pipe: f(g),
        }))
        rows.append(row)

    # Each number: the smallest of the per-round medians (a loaded machine only adds time).
    for rnd in range(args.rounds):
        for row, fns in jobs:
            for key, fn in fns.items():
                wall, cpu, runs, fastest = median_ms(fn, args.min_time)
                row.setdefault("rounds_ms", {}).setdefault(key, []).append(wall)
                row.setdefault("rounds_cpu_ms", {}).setdefault(key, []).append(cpu)
                row.setdefault("runs", {})[key] = row.get("runs", {}).get(key, 0) + runs
                row.setdefault("min_ms", {})[key] = min(row.get("min_ms", {}).get(key, math.inf), fastest)
        print(f"round {rnd + 1}/{args.rounds} done, load {uptime()}", flush=True)
    for row, _ in jobs:
        row["ms"] = {k: min(v) for k, v in row["rounds_ms"].items()}
        row["cpu_ms"] = {k: min(v) for k, v in row["rounds_cpu_ms"].items()}
        # What the pipeline spends after the masks and contours: quads, cornerSubPix, decode.
        for key in ("ms", "cpu_ms"):
            row[key]["pipeline_rest"] = (row[key]["pipeline"] - row[key][f"thr_both_{args.masks}"]
                                         - row[key]["contours_both"])

    load_after = uptime()
    print(f"\nload average before {load_before}, after {load_after}\n")
    print("Wall-time medians, smallest of the rounds, ms (CPU time of the thread in brackets):\n")
    print("| frame | threshold (1 mask) | both masks, adaptive x2 | both masks, box + 2 x (subtract, threshold) | "
          "contours (bright mask) | contours (both) | pipeline | markers found |")
    print("|" + "---|" * 8)
    for r in rows:
        ms, cpu = r["ms"], r["cpu_ms"]
        cell = lambda k, p=3: f"{ms[k]:.{p}f} ({cpu[k]:.{p}f})"
        print(f"| {r['name']} | {cell('threshold')} | {cell('thr_both_adaptive')} | {cell('thr_both_box')} | "
              f"{cell('contours')} | {cell('contours_both')} | {cell('pipeline', 2)} | "
              f"{len(r['check']['correct'])}/{r['markers']} |")

    result = {"opencv": cv2.__version__, "numpy": np.__version__, "python": platform.python_version(),
              "threads": cv2.getNumThreads(), "cpus": os.cpu_count(), "load_before": load_before,
              "load_after": load_after, "masks": args.masks, "blur": args.blur, "min_time": args.min_time,
              "rounds": args.rounds,
              "frames": rows}

    if args.criterion:
        rust, root = read_criterion(args.criterion)
        if not rust:
            sys.exit(f"no criterion results under {root}")
        pairs = [("threshold", "detect/stage/threshold", "threshold"),
                 ("both masks", "detect/stage/masks", "thr_both_box"),
                 ("contours", "detect/stage/contours", "contours"),
                 ("pipeline", "detect/full/1-thread", "pipeline")]
        print(f"\nRust (criterion medians under {root}) / OpenCV; < 1 means Rust is faster\n")
        print("| frame | " + " | ".join(f"{s}: Rust ms, OpenCV ms, ratio" for s, _, _ in pairs) + " | Rust rayon ms |")
        print("|" + "---|" * (len(pairs) + 2))
        for r in rows:
            cells, r["rust_ms"], r["ratio_rust_over_opencv"] = [], {}, {}
            for stage, group, key in pairs:
                rm = rust.get((group, r["name"]))
                om = r["ms"][key]
                if rm is None:
                    cells.append(f"- / {om:.3f} / -")
                    continue
                r["rust_ms"][stage] = rm
                r["ratio_rust_over_opencv"][stage] = rm / om
                cells.append(f"{rm:.3f} / {om:.3f} / {rm / om:.2f}")
            ray = rust.get(("detect/full/rayon", r["name"]))
            if ray is not None:
                r["rust_ms"]["pipeline_rayon"] = ray
            ray_cell = f"{ray:.3f}" if ray is not None else "-"
            print(f"| {r['name']} | " + " | ".join(cells) + f" | {ray_cell} |")
        result["criterion_dir"] = str(root)

    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
