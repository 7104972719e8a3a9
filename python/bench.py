"""What the numpy path adds to detection, on the bundled 1600 × 1200 frame.

    python python/bench.py                     # 200 paired calls per configuration
    python python/bench.py --pairs 400 --frame testdata/frames/nanopositioner.png

For each call pair, the same ``Detector`` runs once from Python (``det.detect(ndarray)``:
checks, the copy into the detector's buffer, releasing the GIL, detection, the ``Marker``
objects) and once inside Rust on the frame it already holds (``det._rust_detect_seconds(1)``:
``Detector::detect_into`` alone, timed with ``Instant``). Alternating call by call lets the
load of a shared machine hit both sides alike; the overhead is the median of the paired
differences, relative to the median Rust time. Both sides use the same compiled library and
buffers. Configurations: the default (rayon inside the frame) and ``parallel=False``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import microfid

REPO = Path(__file__).resolve().parents[1]


def paired(det: microfid.Detector, frame: np.ndarray, pairs: int) -> tuple[float, float, float]:
    """(median Rust s, median Python s, median of the paired differences s)."""
    det.detect(frame)  # warm: buffers sized, frame held
    rust, py, diff = [], [], []
    for _ in range(pairs):
        t = time.perf_counter()
        det.detect(frame)
        p = time.perf_counter() - t
        (r,) = det._rust_detect_seconds(1)
        rust.append(r)
        py.append(p)
        diff.append(p - r)
    return statistics.median(rust), statistics.median(py), statistics.median(diff)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frame", type=Path, default=REPO / "testdata/frames/nanopositioner.png")
    ap.add_argument("--pairs", type=int, default=200)
    a = ap.parse_args()

    img = microfid.load_image(a.frame)
    h, w = img.shape
    big = np.zeros((h + 8, w + 8), np.uint8)
    big[4:-4, 4:-4] = img
    frames = {
        "uint8 C-contiguous": img,
        "uint8 strided view": big[4:-4, 4:-4],
        "uint16 (to_gray FullRange)": img.astype(np.uint16) * 257,
    }
    conv = []
    for _ in range(max(10, a.pairs // 10)):
        t = time.perf_counter()
        microfid.to_gray8(frames["uint16 (to_gray FullRange)"])
        conv.append(time.perf_counter() - t)
    n = len(microfid.Detector().detect(img))
    print(f"frame {a.frame.name}: {w} x {h}, {n} markers, {a.pairs} call pairs each")
    for label, config in [("default (rayon)", {}), ("parallel=False", {"parallel": False})]:
        print(f"\n{label}:")
        for k, f in frames.items():
            r, p, d = paired(microfid.Detector(**config), f, a.pairs)
            print(f"  {k:27s} Rust {r * 1e3:7.3f} ms  Python {p * 1e3:7.3f} ms  "
                  f"overhead {d * 1e3:+7.3f} ms = {100 * d / r:+6.2f} %")
    print(f"\nto_gray8(uint16 frame) alone (copy + microfid_threshold::to_gray_into, FullRange): "
          f"{statistics.median(conv) * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
