#!/usr/bin/env python3
"""Times cv2.findContours / cv2.approxPolyDP on the synthetic frames of
benches/benches/contour.rs (same LCG, same drawing order, so the frames are identical; the
contour counts printed here match the ones the bench prints).

Usage: .venv-opencv/bin/python tools/opencv_ref/contour_timing.py [--threads N]
(.venv-opencv is the venv of docs/opencv-parity.md, from tools/requirements.txt; this script
is not a stage of tools/opencv_reference.py and writes nothing to testdata/.)
Reports the median of repeated runs in milliseconds.
"""

import argparse
import time

import cv2
import numpy as np

M64 = (1 << 64) - 1


class Lcg:
    def __init__(self, seed):
        self.s = seed

    def next(self):
        self.s = (self.s * 6364136223846793005 + 1442695040888963407) & M64
        return self.s >> 33

    def below(self, n):
        return self.next() % max(n, 1)


def synthetic_frame(w, h, seed):
    rng = Lcg(seed)
    img = np.zeros((h, w), np.uint8)

    def rect(x0, y0, rw, rh, v):
        img[y0 : min(y0 + rh, h), x0 : min(x0 + rw, w)] = v

    for _ in range((w * h) // 3000):
        rw, rh = 6 + rng.below(55), 6 + rng.below(55)
        x0, y0 = rng.below(w), rng.below(h)
        rect(x0, y0, rw, rh, 255)
        if rng.below(2) == 0:
            t = 2 + rng.below(4)
            if rw > 2 * t + 2 and rh > 2 * t + 2:
                rect(x0 + t, y0 + t, rw - 2 * t, rh - 2 * t, 0)
                iw, ih = rw - 2 * t, rh - 2 * t
                if iw > 8 and ih > 8:
                    rect(x0 + t + iw // 4, y0 + t + ih // 4, iw // 2, ih // 2, 255)
    for _ in range((w * h) // 333):
        x, y = rng.below(w), rng.below(h)
        img[y, x] = 255 if img[y, x] == 0 else 0
    return img


def median_ms(fn, min_time=2.0):
    times = []
    start = time.perf_counter()
    while time.perf_counter() - start < min_time or len(times) < 10:
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    print(f"OpenCV {cv2.__version__}, threads {args.threads}")
    for w, h in [(640, 480), (1600, 1200), (2592, 1944)]:
        img = synthetic_frame(w, h, w)
        n = len(cv2.findContours(img, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)[0])
        for mname, mode, aname, method in [
            ("LIST", cv2.RETR_LIST, "NONE", cv2.CHAIN_APPROX_NONE),
            ("LIST", cv2.RETR_LIST, "SIMPLE", cv2.CHAIN_APPROX_SIMPLE),
            ("TREE", cv2.RETR_TREE, "SIMPLE", cv2.CHAIN_APPROX_SIMPLE),
        ]:
            ms = median_ms(lambda: cv2.findContours(img, mode, method))
            print(f"{w}x{h} ({n} contours) findContours {mname}/{aname}: {ms:.3f} ms")
        if w == 640:
            cs = cv2.findContours(img, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)[0]
            eps = [max(0.02 * cv2.arcLength(c, True), 0.5) for c in cs]

            def approx_all():
                for c, e in zip(cs, eps):
                    cv2.approxPolyDP(c, e, True)

            print(f"640x480 approxPolyDP closed, all contours: {median_ms(approx_all):.3f} ms")


if __name__ == "__main__":
    main()
