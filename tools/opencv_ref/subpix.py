#!/usr/bin/env python3
"""OpenCV reference data for microfid-subpix's cornerSubPix parity test.

Run by hand (never by CI), through the documented driver, from the repository root (see
docs/opencv-parity.md):

    .venv-opencv/bin/python tools/opencv_reference.py subpix

Writes test images to testdata/subpix/*.png and, for each image, the start points, the
cornerSubPix parameters and OpenCV's refined points to testdata/opencv/subpix/<name>.json.
Everything is deterministic (fixed seeds). Criteria are recorded both as OpenCV's
(type, maxCount, epsilon) and as the Rust equivalent (max_iter, epsilon): COUNT-only is
epsilon 0, EPS-only is max_iter 100.
"""

import json
import os
import sys

import cv2
import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
IMG_DIR = os.path.join(ROOT, "testdata", "subpix")
REF_DIR = os.path.join(ROOT, "testdata", "opencv", "subpix")
LEFT01 = os.path.abspath(os.path.join(ROOT, "..", "shared", "datasets", "opencv-left", "left01.jpg"))

SS = 8  # supersampling factor of the rendered test images


def render_polys(width, height, polys, fg, bg, blur_sigma, noise_sigma, seed):
    """Anti-aliased polygons: fill at SS x resolution, area-downsample, blur, add noise.

    Polygon vertices are in output pixels, OpenCV convention (pixel centres at integers).
    """
    big = np.full((height * SS, width * SS), float(bg), np.float32)
    for poly in polys:
        # Output pixel centre x maps to the big-image coordinate (x + 0.5) * SS - 0.5.
        pts = (np.asarray(poly, np.float64) + 0.5) * SS - 0.5
        fixed = np.round(pts * 256).astype(np.int32)
        cv2.fillConvexPoly(big, fixed, float(fg), lineType=cv2.LINE_AA, shift=8)
    img = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0:
        rng = np.random.default_rng(seed)
        img = img + rng.normal(0.0, noise_sigma, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def chessboard(width, height, origin, square, angle_deg, rows, cols, persp=0.0):
    """Dark/bright squares of a chessboard and its inner corners (output pixels)."""
    a = np.deg2rad(angle_deg)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])

    def tf(u, v):
        p = rot @ np.array([u * square, v * square]) + np.asarray(origin, np.float64)
        # A mild projective warp: scale grows with y.
        s = 1.0 + persp * (p[1] - height / 2) / height
        c = np.array([width / 2, height / 2])
        return c + (p - c) * s

    polys = []
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                polys.append([tf(c, r), tf(c + 1, r), tf(c + 1, r + 1), tf(c, r + 1)])
    inner = [tf(c, r) for r in range(1, rows) for c in range(1, cols)]
    return polys, np.array(inner)


def run_case(img, name, starts, win, zero_zone, crit):
    ctype, count, eps = crit
    pts = np.asarray(starts, np.float32).reshape(-1, 1, 2).copy()
    zz = (-1, -1) if zero_zone is None else tuple(zero_zone)
    refined = cv2.cornerSubPix(img, pts, tuple(win), zz, (ctype, count, eps))
    max_iter = count if ctype & cv2.TERM_CRITERIA_COUNT else 100
    epsilon = eps if ctype & cv2.TERM_CRITERIA_EPS else 0.0
    names = []
    if ctype & cv2.TERM_CRITERIA_COUNT:
        names.append("COUNT")
    if ctype & cv2.TERM_CRITERIA_EPS:
        names.append("EPS")
    return {
        "name": name,
        "win": list(win),
        "zero_zone": None if zero_zone is None else list(zero_zone),
        "cv_criteria": {"type": "+".join(names), "max_count": count, "epsilon": eps},
        "max_iter": int(max_iter),
        "epsilon": float(epsilon),
        "starts": [[float(x), float(y)] for x, y in np.asarray(starts, np.float32).reshape(-1, 2)],
        "refined": [[float(x), float(y)] for x, y in refined.reshape(-1, 2)],
    }


def write(name, img, cases, note):
    png = name + ".png"
    cv2.imwrite(os.path.join(IMG_DIR, png), img)
    doc = {
        "opencv_version": cv2.__version__,
        "generator": "tools/opencv_ref/subpix.py",
        "note": note,
        "image": png,
        "width": int(img.shape[1]),
        "height": int(img.shape[0]),
        "cases": cases,
    }
    with open(os.path.join(REF_DIR, name + ".json"), "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(f"{name}: {len(cases)} cases, {sum(len(c['starts']) for c in cases)} points")


COUNT_EPS = cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS


def synthetic_chessboard():
    w, h = 240, 180
    polys, inner = chessboard(w, h, (40, 22), 22.0, 7.0, 6, 8, persp=0.08)
    img = render_polys(w, h, polys, 210, 35, 1.0, 2.0, seed=1)
    rng = np.random.default_rng(11)
    starts = inner + rng.uniform(-1.5, 1.5, inner.shape)
    cases = [
        run_case(img, "win5_30_0.001", starts, (5, 5), None, (COUNT_EPS, 30, 0.001)),
        run_case(img, "win3_zz1_40_0.01", starts, (3, 3), (1, 1), (COUNT_EPS, 40, 0.01)),
        run_case(img, "win7x4_count1", starts, (7, 4), None, (cv2.TERM_CRITERIA_COUNT, 1, 0.0)),
        run_case(img, "win9_eps_only", starts, (9, 9), None, (cv2.TERM_CRITERIA_EPS, 0, 0.0005)),
    ]
    # Starts in flat regions and far from any corner exercise the singular / rejection paths.
    odd = np.array([[5.0, 5.0], [120.3, 3.2], [236.0, 176.0], [2.4, 90.6]])
    cases.append(run_case(img, "flat_and_border_starts", odd, (5, 5), None, (COUNT_EPS, 30, 0.001)))
    write("chessboard", img, cases,
          "8x6-square chessboard, 22 px squares, 7 deg, mild perspective, AA x8, blur 1.0, "
          "noise 2.0; starts = true inner corners + U(-1.5, 1.5)")


def border_chessboard():
    # A chessboard cut by the image border: corners 1-4 px from the edges use the
    # replicated-border path of getRectSubPix.
    w, h = 64, 48
    polys, inner = chessboard(w, h, (-18.6, -17.3), 20.0, 3.0, 5, 6)
    img = render_polys(w, h, polys, 200, 50, 0.8, 0.0, seed=2)
    inside = inner[(inner[:, 0] > -0.4) & (inner[:, 0] < w - 0.6) &
                   (inner[:, 1] > -0.4) & (inner[:, 1] < h - 0.6)]
    rng = np.random.default_rng(12)
    starts = inside + rng.uniform(-0.8, 0.8, inside.shape)
    starts[:, 0] = np.clip(starts[:, 0], 0.0, w - 1.0)
    starts[:, 1] = np.clip(starts[:, 1], 0.0, h - 1.0)
    cases = [
        run_case(img, "win5_30_0.001", starts, (5, 5), None, (COUNT_EPS, 30, 0.001)),
        run_case(img, "win4_count3", starts, (4, 4), None, (cv2.TERM_CRITERIA_COUNT, 3, 0.0)),
    ]
    write("border_chessboard", img, cases,
          "chessboard cut by the image border, 20 px squares, 3 deg, AA x8, blur 0.8, no noise")


def squares():
    # Bright squares on a dark ground (L-corners, the marker case), noisy.
    w, h = 160, 120
    polys = []
    corners = []
    rng = np.random.default_rng(13)
    for cx, cy, side, ang in [(40, 40, 40, 5.0), (115, 45, 36, -12.0), (45, 95, 24, 30.0), (118, 92, 30, 0.0)]:
        a = np.deg2rad(ang)
        d = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2
        r = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        q = d @ r.T + np.array([cx + 0.37, cy - 0.21])
        polys.append(q)
        corners.extend(q)
    img = render_polys(w, h, polys, 220, 30, 1.2, 4.0, seed=3)
    corners = np.array(corners)
    starts = corners + rng.uniform(-1.0, 1.0, corners.shape)
    cases = [
        run_case(img, "win4_30_0.01", starts, (4, 4), None, (COUNT_EPS, 30, 0.01)),
        run_case(img, "win6_zz2_50_0.001", starts, (6, 6), (2, 2), (COUNT_EPS, 50, 0.001)),
    ]
    write("squares", img, cases,
          "4 bright squares (24-40 px) on dark ground, AA x8, blur 1.2, noise 4.0; "
          "starts = true corners + U(-1, 1)")


def left01():
    src = cv2.imread(LEFT01, cv2.IMREAD_GRAYSCALE)
    if src is None:
        sys.exit(f"cannot read {LEFT01}")
    found, corners = cv2.findChessboardCorners(src, (9, 6))
    if not found:
        sys.exit("findChessboardCorners failed on left01.jpg")
    corners = corners.reshape(-1, 2)
    # Store the decoded grayscale image as PNG so that the Rust test does not depend on
    # JPEG decoder differences.
    cases = [
        run_case(src, "win11_30_0.001", corners, (11, 11), None, (COUNT_EPS, 30, 0.001)),
        run_case(src, "win5_30_0.01", corners, (5, 5), None, (COUNT_EPS, 30, 0.01)),
    ]
    write("left01", src, cases,
          "OpenCV sample left01.jpg decoded to grayscale by OpenCV; starts from "
          "findChessboardCorners(9x6)")


def main():
    os.makedirs(IMG_DIR, exist_ok=True)
    os.makedirs(REF_DIR, exist_ok=True)
    synthetic_chessboard()
    border_chessboard()
    squares()
    left01()


if __name__ == "__main__":
    main()
