#!/usr/bin/env python3
"""Regenerate every OpenCV reference output under testdata/opencv/.

Run by hand, never by CI or tests (they read the committed outputs), from the repository
root:

    python3 -m venv .venv-opencv
    .venv-opencv/bin/pip install -r tools/requirements.txt
    .venv-opencv/bin/python tools/opencv_reference.py            # every stage
    .venv-opencv/bin/python tools/opencv_reference.py threshold  # one stage
    .venv-opencv/bin/python tools/opencv_reference.py calib --datasets ../shared/datasets

Each stage's script lives in tools/opencv_ref/<stage>.py, reads its inputs from testdata/
(and the real photos from ../shared/datasets/), and writes JSON/PNG outputs with the OpenCV
version recorded to testdata/opencv/<stage>/. Options after a single stage name (the first
argument starting with "-" and everything after it) are passed to that stage's script, e.g.
calib.py's --datasets DIR. See docs/opencv-parity.md.
"""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
STAGES = ["threshold", "contour", "subpix", "pose", "calib"]


def main(argv):
    args = argv[1:]
    split = next((i for i, a in enumerate(args) if a.startswith("-")), len(args))
    wanted, passthrough = args[:split] or STAGES, args[split:]
    unknown = [s for s in wanted if s not in STAGES]
    if unknown:
        sys.exit(f"unknown stage(s) {unknown}; choose from {STAGES}")
    if passthrough and len(wanted) != 1:
        sys.exit(f"options {passthrough} need exactly one stage (they go to its script)")
    for stage in wanted:
        script = ROOT / "tools" / "opencv_ref" / f"{stage}.py"
        print(f"== {stage}: {script.relative_to(ROOT)} {' '.join(passthrough)}".rstrip(), flush=True)
        subprocess.run([sys.executable, str(script), *passthrough], cwd=ROOT, check=True)


if __name__ == "__main__":
    main(sys.argv)
