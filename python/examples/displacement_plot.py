"""Measure a displacement series with microfid and plot it (the paper's Fig. 8, in Python).

Renders a nanopositioner sequence with the ``microfid synth`` CLI (A = 20 on the moving part,
B = 2 and C = 5 fixed 244.29 µm apart), runs ``microfid.DisplacementSensor`` over the frames
one at a time, and writes a PNG of measured and true displacement against the frame index.

    pip install ./python matplotlib
    python python/examples/displacement_plot.py --frames 20 --output out/displacement.png
    python python/examples/displacement_plot.py --frames-dir my_frames/ --output d.png

``--frames-dir`` uses existing frames (PNG/TIFF/PGM, sorted by name) instead of rendering; a
``truth.jsonl`` beside them (as ``microfid synth`` writes) adds the true curve. The renderer is
the ``microfid`` binary on PATH, else ``cargo run --release -p microfid-cli`` in this checkout.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import microfid

REPO = Path(__file__).resolve().parents[2]


def render(frames: int, out: Path) -> None:
    args = ["synth", "--preset", "nanopositioner", "--frames", str(frames), "--waveform",
            "triangle", "--amplitude", "17.731um", "--output-dir", str(out)]
    exe = shutil.which("microfid")
    if exe:
        cmd = [exe, *args]
    else:
        cmd = ["cargo", "run", "--quiet", "--release", "--manifest-path",
               str(REPO / "Cargo.toml"), "-p", "microfid-cli", "--", *args]
    subprocess.run(cmd, check=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=20, help="frames to render (default 20)")
    ap.add_argument("--frames-dir", type=Path, help="use these frames instead of rendering")
    ap.add_argument("--output", type=Path, default=Path("displacement.png"), help="PNG to write")
    a = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with tempfile.TemporaryDirectory() as tmp:
        folder = a.frames_dir
        if folder is None:
            folder = Path(tmp)
            render(a.frames, folder)
        paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in {".png", ".tif", ".tiff", ".pgm"})
        if not paths:
            print(f"no frames in {folder}", file=sys.stderr)
            return 1
        truth_file = folder / "truth.jsonl"
        truth = None
        if truth_file.exists():
            lines = [json.loads(x) for x in truth_file.read_text().splitlines() if x.strip()]
            truth = [t["displacement"] - lines[0]["displacement"] for t in lines]

        sensor = microfid.DisplacementSensor((2, 5), 244.29, 20, unit="um")
        t0 = time.perf_counter()
        samples = list(sensor.run(microfid.load_image(p) for p in paths))
        elapsed = time.perf_counter() - t0

    idx = [s.index for s in samples if s.displacement is not None]
    disp = [s.displacement for s in samples if s.displacement is not None]
    missing = [s.index for s in samples if s.displacement is None]
    print(f"{len(samples)} frames in {elapsed:.2f} s (loading included); "
          f"{len(missing)} without a displacement {missing if missing else ''}")
    if disp:
        print(f"range {max(disp) - min(disp):.4f} um, "
              f"scale {samples[0].scale_um_per_px or float('nan'):.6f} um/px")

    fig, ax = plt.subplots(figsize=(10, 6), dpi=100)
    if truth is not None:
        ax.plot(range(len(truth)), truth, "-", color="0.6", label="true (renderer)")
    ax.plot(idx, disp, "o-", label="measured (microfid)")
    if truth is not None and disp:
        err = [d - truth[i] for i, d in zip(idx, disp)]
        rms = (sum(e * e for e in err) / len(err)) ** 0.5
        ax.set_title(f"Self-calibrated displacement sensor: error RMS {rms * 1000:.1f} nm")
    else:
        ax.set_title("Self-calibrated displacement sensor")
    ax.set_xlabel("frame")
    ax.set_ylabel("displacement of A along B→C (µm)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    a.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.output)
    print(f"wrote {a.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
