"""Shared fixtures: the repository's frames and the Rust programs the results are checked against.

Two Rust references, both run by the tests themselves:

* ``detect_json`` (``crates/microfid-detect/examples/detect_json.rs``): the Rust detector on the
  image files, every float printed exactly (serde_json's shortest round-trip form), for
  comparisons to 1e-9.
* ``microfid`` (the CLI): the contract's ``--json`` output, whose floats are rounded to 4
  decimals; compared after rounding our values the same way.

``MICROFID_CLI`` and ``MICROFID_DETECT_JSON`` name already built binaries (``just python-test``
sets them to the dev build that ``cargo test --workspace`` makes); without them the tests use
``cargo run`` in the root workspace (``cargo`` must then be on PATH).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "testdata" / "golden"
FRAMES = REPO / "testdata" / "frames"
SHARED = REPO.parent / "shared"

#: Every bundled frame: the golden images and the nanopositioner frame.
BUNDLED = sorted(GOLDEN.glob("*.png")) + sorted(FRAMES.glob("*.png"))


def _cargo() -> str:
    cargo = shutil.which("cargo")
    if cargo is None:
        pytest.fail("cargo is not on PATH: the tests compare against the Rust programs")
    return cargo


def _run(args: list[str], cwd: Path) -> str:
    proc = subprocess.run(args, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise AssertionError(
            f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stderr[-4000:]}"
        )
    return proc.stdout


def _program(env: str, cargo_args: list[str]) -> list[str]:
    exe = os.environ.get(env)
    if exe:
        if not Path(exe).is_file():
            pytest.fail(f"{env}={exe} does not exist")
        return [exe]
    return [_cargo(), "run", "--quiet", "--manifest-path", str(REPO / "Cargo.toml"), *cargo_args, "--"]


def run_reference(paths: list[Path]) -> list[dict[str, Any]]:
    """The Rust detector's full-precision results, one dict per image."""
    cmd = _program("MICROFID_DETECT_JSON", ["-p", "microfid-detect", "--example", "detect_json"])
    out = _run([*cmd, *map(str, paths)], REPO)
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def run_cli(args: list[str], cwd: Path | None = None) -> str:
    """``microfid ARGS`` (the CLI); its stdout."""
    cmd = _program("MICROFID_CLI", ["-p", "microfid-cli", "--bin", "microfid"])
    return _run([*cmd, *args], cwd or REPO)


def run_cli_jsonl(args: list[str], cwd: Path | None = None) -> list[dict[str, Any]]:
    return [json.loads(line) for line in run_cli(args, cwd).splitlines() if line.strip()]


def round_like_rust(v: float, digits: int) -> float:
    """The CLI's ``round_to``: ``(v * 10^digits).round() / 10^digits`` with Rust's ``f64::round``
    (half away from zero), reproduced exactly (``y - floor(y)`` is exact for |y| < 2^52)."""
    s = 10.0**digits
    y = v * s
    q = math.floor(abs(y))
    r = q + 1.0 if abs(y) - q >= 0.5 else q
    return math.copysign(r, y) / s


@pytest.fixture(scope="session")
def reference_results() -> dict[str, dict[str, Any]]:
    """Full-precision Rust results for every bundled frame, by file name."""
    return {Path(r["image"]).name: r for r in run_reference(BUNDLED)}


@pytest.fixture(scope="session")
def cli_results() -> dict[str, dict[str, Any]]:
    """``microfid detect --json`` on every bundled frame, by file name."""
    lines = run_cli_jsonl(["detect", "--json", *map(str, BUNDLED)])
    return {Path(r["image"]).name: r for r in lines}
