"""What the numpy path adds to detection: ``Detector.detect(ndarray)`` against the same detector
timed inside Rust (``microfid._native.time_rust_detect``: one frame converted once, then
``Detector::detect_into`` in a loop, no Python in between), on the bundled 1600 × 1200 frame.

    python python/bench.py                  # 5 interleaved rounds of 40 calls each
    python python/bench.py --rounds 7 --calls 60 --frame testdata/frames/nanopositioner.png

Both sides use the same compiled library (the installed extension), the same frame and the
same configuration; rounds alternate Rust and Python so that the load of a shared machine
hits both alike. Reported: the median over rounds of each round's median per call, for the
default configuration (rayon inside the frame) and ``parallel=False`` (one thread, steadier).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import microfid
from microfid import _native

REPO = Path(__file__).resolve().parents[1]


def python_calls(det: microfid.Detector, frame: np.ndarray, calls: int) -> list[float]:
    out = []
    for _ in range(calls):
        t = time.perf_counter()
        det.detect(frame)
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frame", type=Path, default=REPO / "testdata/frames/nanopositioner.png")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--calls", type=int, default=40)
    a = ap.parse_args()

    img = microfid.load_image(a.frame)
    h, w = img.shape
    big = np.zeros((h + 8, w + 8), np.uint8)
    big[4:-4, 4:-4] = img
    frames = {
        "uint8 C-contiguous": img,
        "uint8 strided view": big[4:-4, 4:-4],
        "uint16 (16-bit rule)": img.astype(np.uint16) * 257,
    }
    n = len(microfid.Detector().detect(img))
    print(f"frame {a.frame.name}: {w} x {h}, {n} markers; {a.rounds} rounds x {a.calls} calls")
    for label, config in [("default (rayon)", {}), ("parallel=False", {"parallel": False})]:
        det = microfid.Detector(**config)
        rust, py = [], {k: [] for k in frames}
        for _ in range(a.rounds):
            rust.append(statistics.median(_native.time_rust_detect(img, a.calls, **config)))
            for k, f in frames.items():
                det.detect(f)  # warm: buffers sized
                py[k].append(statistics.median(python_calls(det, f, a.calls)))
        r = statistics.median(rust)
        print(f"\n{label}: Rust Detector::detect  {r * 1e3:8.3f} ms  (rounds: "
              + ", ".join(f"{x * 1e3:.3f}" for x in rust) + ")")
        for k, v in py.items():
            p = statistics.median(v)
            print(f"  Python detect, {k:22s} {p * 1e3:8.3f} ms  {100 * (p / r - 1):+6.2f} %  "
                  "(rounds: " + ", ".join(f"{x * 1e3:.3f}" for x in v) + ")")


if __name__ == "__main__":
    main()
