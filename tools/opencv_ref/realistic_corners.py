#!/usr/bin/env python3
"""OpenCV's corners on microfid's realistic frames (issue 13), for the side-by-side table.

Run by hand (never by CI or tests), from the repository root, on the folder the
`realistic_frames` example wrote (PNGs + truth.json):

    cargo run --release -p microfid-detect --example realistic_frames -- /tmp/realistic --markers 50
    /tmp/cvenv/bin/python tools/opencv_ref/realistic_corners.py /tmp/realistic \
        testdata/opencv/realistic/opencv.json

cv2.aruco cannot decode microfid's dictionary, so this script runs the pipeline a user would
hand-roll, ArUco's candidate stage restated, and then OpenCV's corner refiners on that same
initial quad:

- candidates: the image is inverted for bright-border markers (so the border is always dark,
  as ArUco assumes), adaptiveThreshold (ADAPTIVE_THRESH_MEAN_C, THRESH_BINARY_INV, C = 7) at
  ArUco's default window sizes 3, 13, 23, findContours (RETR_LIST, CHAIN_APPROX_NONE),
  approxPolyDP with epsilon 0.03 x contour length, 4 vertices, convex, perimeter at least
  0.03 x the larger image side, corners at least 0.05 x perimeter apart and 3 px from the
  image edge (ArUco's DetectorParameters defaults);
- matching to the truth (the truth is read only for this): the candidates whose centre is
  within a quarter side of the true centre and whose area is 0.6-1.6 x the true quad's
  (nearest centre); of those, keeping the outer one as ArUco does with candidates this
  close to each other, the largest (the outer edge, not the hole of the thresholded band
  inside the border; ties: the nearest centre); its corners are put in the truth's order (the cyclic order and direction
  nearest the truth), because decoding is not what is measured;
- methods on that quad: `quad` (the approxPolyDP vertices, unrefined), `subpix`
  (cornerSubPix, winSize 5 x 5 i.e. an 11 x 11 window, zeroZone -1, criteria COUNT + EPS,
  30 iterations, epsilon 0.01), `contour` (ArUco's CORNER_REFINE_CONTOUR restated: the
  contour points between consecutive quad vertices, a cv2.fitLine (DIST_L2) per side, the
  corners the intersections of adjacent lines).

Writes JSON: per row the row's parameters, per frame k, the frame's FNV-1a checksum from
truth.json and each method's corners (flat [x0, y0, ..., x3, y3], rounded to 1e-4 px, or
null when no candidate matched).
"""

import argparse
import json
import os
import sys
import time

import cv2
import numpy as np

WINDOWS = (3, 13, 23)
ADAPTIVE_C = 7
APPROX_RATE = 0.03
MIN_PERIMETER_RATE = 0.03
MIN_CORNER_DISTANCE_RATE = 0.05
MIN_DISTANCE_TO_BORDER = 3
SUBPIX_WIN = (5, 5)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)


def candidates(grey):
    """ArUco-style quad candidates: (vertices 4x2 float, contour Nx2 int, vertex indices)."""
    h, w = grey.shape
    min_perimeter = MIN_PERIMETER_RATE * max(h, w)
    out = []
    for win in WINDOWS:
        binary = cv2.adaptiveThreshold(
            grey, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV, win, ADAPTIVE_C
        )
        contours, _ = cv2.findContours(binary, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        for c in contours:
            if len(c) < min_perimeter:
                continue
            approx = cv2.approxPolyDP(c, len(c) * APPROX_RATE, True)
            if len(approx) != 4 or not cv2.isContourConvex(approx):
                continue
            q = approx.reshape(4, 2).astype(np.float64)
            perimeter = sum(np.linalg.norm(q[i] - q[(i + 1) % 4]) for i in range(4))
            min_side2 = min(np.sum((q[i] - q[(i + 1) % 4]) ** 2) for i in range(4))
            if min_side2 < (MIN_CORNER_DISTANCE_RATE * perimeter) ** 2:
                continue
            if (
                q[:, 0].min() < MIN_DISTANCE_TO_BORDER
                or q[:, 1].min() < MIN_DISTANCE_TO_BORDER
                or q[:, 0].max() > w - 1 - MIN_DISTANCE_TO_BORDER
                or q[:, 1].max() > h - 1 - MIN_DISTANCE_TO_BORDER
            ):
                continue
            pts = c.reshape(-1, 2)
            idx = []
            for v in approx.reshape(4, 2):
                hits = np.nonzero((pts[:, 0] == v[0]) & (pts[:, 1] == v[1]))[0]
                idx.append(int(hits[0]))
            # Vertices in contour order, so that side i runs from vertex i to vertex i + 1.
            o = np.argsort(idx)
            out.append((q[o], pts, [idx[j] for j in o]))
    return out


def area(q):
    x, y = q[:, 0], q[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def match(cands, truth):
    """The candidate nearest the true centre (within a quarter side, area 0.6-1.6 x)."""
    tc = truth.mean(axis=0)
    side = np.linalg.norm(truth[1] - truth[0])
    ta = area(truth)
    near = [
        cand
        for cand in cands
        if np.linalg.norm(cand[0].mean(axis=0) - tc) <= 0.25 * side
        and 0.6 * ta <= area(cand[0]) <= 1.6 * ta
    ]
    # Of candidates this close to each other ArUco keeps the outer one: here the largest
    # area, i.e. the marker's outer edge rather than the hole of the thresholded band inside
    # the border (whose ragged contour can be the longer); ties: the nearest centre.
    if not near:
        return None
    return max(near, key=lambda c: (round(area(c[0]), 6), -np.linalg.norm(c[0].mean(axis=0) - tc)))


def order(q, truth):
    """The permutation (cyclic shift, either direction) of q's 4 vertices nearest the truth."""
    best, best_e = None, None
    for direction in (1, -1):
        for shift in range(4):
            perm = [(shift + direction * i) % 4 for i in range(4)]
            e = np.sum((q[perm] - truth) ** 2)
            if best_e is None or e < best_e:
                best, best_e = perm, e
    return best


def contour_lines(pts, idx):
    """ArUco's CORNER_REFINE_CONTOUR restated: a line per side through the contour points
    between consecutive vertices (cv2.fitLine, DIST_L2), corners at adjacent intersections."""
    n = len(pts)
    lines = []
    for i in range(4):
        a, b = idx[i], idx[(i + 1) % 4]
        # Walk the contour from vertex i to vertex i + 1 (the contour order the vertices
        # came in, so the segment is the side between them).
        seg = pts[a : b + 1] if a <= b else np.concatenate([pts[a:], pts[: b + 1]])
        if len(seg) < 2:
            return None
        vx, vy, x0, y0 = cv2.fitLine(seg.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        lines.append((float(vx), float(vy), float(x0), float(y0)))
    corners = []
    for i in range(4):
        # Vertex i is where side i-1 (ending at i) meets side i (starting at i).
        l1, l2 = lines[(i - 1) % 4], lines[i]
        a = np.array([[l1[0], -l2[0]], [l1[1], -l2[1]]])
        rhs = np.array([l2[2] - l1[2], l2[3] - l1[3]])
        if abs(np.linalg.det(a)) < 1e-9:
            return None
        t = np.linalg.solve(a, rhs)
        corners.append([l1[2] + t[0] * l1[0], l1[3] + t[0] * l1[1]])
    return np.array(corners)


def flat(c):
    return None if c is None else [round(float(v), 4) for v in np.asarray(c).ravel()]


def frame_corners(grey, truth, dark_border):
    work = grey if dark_border else 255 - grey
    cand = match(candidates(work), truth)
    if cand is None:
        return {"quad": None, "subpix": None, "contour": None}
    q, pts, idx = cand
    # Vertices in contour order are what the contour refinement needs; reorder afterwards.
    contour = contour_lines(pts, idx)
    sub = cv2.cornerSubPix(
        grey, q.astype(np.float32).reshape(-1, 1, 2).copy(), SUBPIX_WIN, (-1, -1), SUBPIX_CRITERIA
    ).reshape(4, 2)
    perm = order(q, truth)
    return {
        "quad": flat(q[perm]),
        "subpix": flat(sub[perm]),
        "contour": None if contour is None else flat(contour[perm]),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("frames", help="folder with the PNGs and truth.json")
    ap.add_argument("out", help="output JSON, e.g. testdata/opencv/realistic/opencv.json")
    args = ap.parse_args()
    with open(os.path.join(args.frames, "truth.json")) as f:
        truth_doc = json.load(f)
    rows = []
    t0 = time.time()
    for row in truth_doc["rows"]:
        frames = []
        for fr in row["frames"]:
            grey = cv2.imread(os.path.join(args.frames, fr["file"]), cv2.IMREAD_GRAYSCALE)
            if grey is None:
                sys.exit(f"cannot read {fr['file']}")
            truth = np.array(fr["truth"], dtype=np.float64)
            entry = {"k": fr["k"], "fnv1a32": fr["fnv1a32"]}
            entry.update(frame_corners(grey, truth, row["polarity"] == "dark"))
            frames.append(entry)
        found = sum(e["subpix"] is not None for e in frames)
        print(f"{row['name']}: {found}/{len(frames)} quads ({time.time() - t0:.0f} s)", flush=True)
        rows.append({k: row[k] for k in ("name", "side_px", "tilt_max", "seed", "polarity")} | {"frames": frames})
    doc = {
        "about": "OpenCV corners on microfid's realistic frames; tools/opencv_ref/realistic_corners.py",
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "params": {
            "adaptive_windows": list(WINDOWS),
            "adaptive_c": ADAPTIVE_C,
            "approx_rate": APPROX_RATE,
            "subpix_win": list(SUBPIX_WIN),
            "subpix_criteria": {"max_iter": SUBPIX_CRITERIA[1], "epsilon": SUBPIX_CRITERIA[2]},
        },
        "markers_per_row": truth_doc["markers_per_row"],
        "rows": rows,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        # One frame a line: small and diffable.
        f.write("{\n")
        head = {k: v for k, v in doc.items() if k != "rows"}
        for k, v in head.items():
            f.write(f"{json.dumps(k)}: {json.dumps(v, ensure_ascii=False)},\n")
        f.write('"rows": [\n')
        for ri, row in enumerate(rows):
            meta = {k: v for k, v in row.items() if k != "frames"}
            f.write(json.dumps(meta)[:-1] + ', "frames": [\n')
            for fi, fr in enumerate(row["frames"]):
                sep = "," if fi + 1 < len(row["frames"]) else ""
                f.write(json.dumps(fr, separators=(",", ":")) + sep + "\n")
            f.write("]}" + ("," if ri + 1 < len(rows) else "") + "\n")
        f.write("]\n}\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
