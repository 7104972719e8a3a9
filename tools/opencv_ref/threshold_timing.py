#!/usr/bin/env python3
"""Times cv2.adaptiveThreshold and cv2.cvtColor on the frame sizes of the Rust bench
(benches/benches/threshold.rs), for a side-by-side comparison. Optional, run by hand:

    .venv-opencv/bin/python tools/opencv_ref/threshold_timing.py [--threads N]

(.venv-opencv is the venv of docs/opencv-parity.md, from tools/requirements.txt; this script
is not a stage of tools/opencv_reference.py and writes nothing to testdata/.)

The frames are generated with the same formula as the Rust bench (vignetted background, dark
squares, hash noise). Prints the median of repeated runs in milliseconds.
"""

import argparse
import time

import cv2
import numpy as np

SIZES = [(640, 480), (1600, 1200), (2592, 1944)]


def synthetic_gray(w: int, h: int) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w].astype(np.uint32)
    fx = x.astype(np.float32) / w - 0.5
    fy = y.astype(np.float32) / h - 0.5
    background = 200.0 - 120.0 * (fx * fx + fy * fy)
    cell = (((x // 40 + y // 40) % 3) == 0) & ((x % 40) > 8) & ((y % 40) > 8)
    noise = (((x * np.uint32(2654435761)) ^ (y * np.uint32(40503))) >> 7) % 17
    v = np.where(cell, 40.0, background) + noise.astype(np.float32) - 8.0
    return np.clip(v, 0, 255).astype(np.uint8)


def median_ms(fn, min_time=1.0) -> float:
    fn()
    times = []
    start = time.perf_counter()
    while time.perf_counter() - start < min_time or len(times) < 5:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=-1, help="cv2.setNumThreads (default: OpenCV's)")
    args = ap.parse_args()
    if args.threads >= 0:
        cv2.setNumThreads(args.threads)
    print(f"OpenCV {cv2.__version__}, threads {cv2.getNumThreads()}")
    for w, h in SIZES:
        g = synthetic_gray(w, h)
        rgb = np.dstack([g, g + (np.arange(w) % 7).astype(np.uint8)[None, :],
                         g - (np.arange(h) % 5).astype(np.uint8)[:, None]])
        for name, method, block in [("mean31", cv2.ADAPTIVE_THRESH_MEAN_C, 31),
                                    ("mean51", cv2.ADAPTIVE_THRESH_MEAN_C, 51),
                                    ("gauss11", cv2.ADAPTIVE_THRESH_GAUSSIAN_C, 11)]:
            ms = median_ms(lambda: cv2.adaptiveThreshold(g, 255, method, cv2.THRESH_BINARY_INV, block, 7))
            print(f"adaptive_threshold/{name}/{w}x{h}: {ms:.3f} ms")
        ms = median_ms(lambda: cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        print(f"to_gray/rgb8/{w}x{h}: {ms:.3f} ms")


if __name__ == "__main__":
    main()
