"""The displacement sensor and the monitor on rendered frames, against the CLI and the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import microfid
from conftest import run_cli, run_cli_jsonl

N_FRAMES = 5


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> tuple[list[Path], list[dict]]:
    """Rendered nanopositioner frames (A = 20 moving, B = 2 and C = 5 fixed) and their truth."""
    out = tmp_path_factory.mktemp("nano")
    run_cli(
        ["synth", "--preset", "nanopositioner", "--frames", str(N_FRAMES), "--waveform",
         "triangle", "--amplitude", "17.731um", "--output-dir", str(out)]
    )
    frames = sorted(out.glob("*.png"))
    truth = [json.loads(line) for line in (out / "truth.jsonl").read_text().splitlines() if line]
    assert len(frames) == N_FRAMES == len(truth)
    return frames, truth


def test_displacement_matches_the_cli_and_the_truth(sequence) -> None:
    frames, truth = sequence
    sensor = microfid.DisplacementSensor((2, 5), 244.29, 20)
    samples = [sensor.update(microfid.load_image(f), name=f.name) for f in frames]
    cli = run_cli_jsonl(
        ["displacement", "--reference", "2,5", "--reference-distance", "244.29um",
         "--moving", "20", "--json", "--single-thread", *map(str, frames)]
    )
    lines = [c for c in cli if "index" in c]
    assert len(lines) == N_FRAMES and "summary" in cli[-1]
    for s, c, t in zip(samples, lines, truth):
        assert s.index == c["index"] and s.frame == Path(c["frame"]).name
        assert s.error is None and s.missing == []
        assert s.unit == c["unit"] == "um"
        assert s.displacement == pytest.approx(c["displacement"], abs=1e-9)
        assert s.scale_um_per_px == pytest.approx(c["scale_um_per_px"], rel=1e-9)
        assert sorted(s.markers_seen) == sorted(c["markers_seen"])
        # The renderer's truth: A moved along B -> C (the sample's X axis here).
        assert s.displacement == pytest.approx(t["displacement"] - truth[0]["displacement"], abs=0.1)
        assert s.scale_um_per_px == pytest.approx(0.74, rel=1e-3)
    assert max(s.displacement for s in samples) > 10.0  # the triangle's peak is in the sequence
    assert [e.event for e in samples[0].events] == ["acquired"] * 3
    assert {e.id for e in samples[0].events} == {2, 5, 20}
    assert sensor.frames_seen == N_FRAMES


def test_displacement_run_iterates_frames_one_at_a_time(sequence) -> None:
    frames, _ = sequence
    imgs = [microfid.load_image(f) for f in frames]
    one = microfid.DisplacementSensor((2, 5), 244.29, 20)
    by_update = [one.update(i).displacement for i in imgs]
    drawn = []

    def gen():
        for i in imgs:
            drawn.append(1)
            yield i

    it = microfid.DisplacementSensor((2, 5), 244.29, 20).run(gen())
    first = next(it)
    assert len(drawn) == 1, "frames are drawn lazily"
    rest = list(it)
    assert [s.displacement for s in [first, *rest]] == by_update
    assert [s.index for s in [first, *rest]] == list(range(N_FRAMES))


def test_displacement_reports_missing_markers_without_raising(sequence) -> None:
    frames, _ = sequence
    img = microfid.load_image(frames[0])
    sensor = microfid.DisplacementSensor((2, 5), 244.29, 20)
    assert sensor.update(img).displacement == pytest.approx(0.0, abs=1e-12)
    blank = np.zeros_like(img)
    s = sensor.update(blank)
    assert s.displacement is None and sorted(s.missing) == [2, 5, 20]
    assert {e.event for e in s.events} == {"dropped"}
    s = sensor.update(img)  # found again by a search of the last boxes: same frame, ~same corners
    assert s.displacement == pytest.approx(0.0, abs=1e-6)
    assert {e.event for e in s.events} == {"reacquired"}
    assert all(e.missed_frames == 1 for e in s.events)


def test_displacement_errors() -> None:
    with pytest.raises(microfid.MicrofidError, match="three different IDs"):
        microfid.DisplacementSensor((2, 2), 244.29, 20)
    with pytest.raises(microfid.MicrofidError, match="reference_distance"):
        microfid.DisplacementSensor((2, 5), -1.0, 20)
    with pytest.raises(microfid.MicrofidError, match="unit"):
        microfid.DisplacementSensor((2, 5), 244.29, 20, unit="furlong")
    with pytest.raises(microfid.MicrofidError, match="axis"):
        microfid.DisplacementSensor((2, 5), 244.29, 20, axis="diagonal")
    with pytest.raises(microfid.MicrofidError, match="model"):
        microfid.DisplacementSensor((2, 5), 244.29, 20, model="projective")
    sensor = microfid.DisplacementSensor((2, 5), 244.29, 20)
    with pytest.raises(microfid.MicrofidError, match="uint8 or uint16"):
        sensor.update(np.zeros((8, 8), np.float64))
    with pytest.raises(TypeError):
        list(sensor.run([None]))


def test_monitor_matches_the_cli(sequence) -> None:
    frames, _ = sequence
    monitor = microfid.Monitor(2, marker_size=48.0, unit="um")
    records = list(monitor.run(microfid.load_image(f) for f in frames))
    cli = run_cli_jsonl(
        ["monitor", "--reference", "2", "--marker-size", "48um", "--json", *map(str, frames)]
    )
    assert len(records) == len(cli) == N_FRAMES
    for r, c in zip(records, cli):
        assert r.index == c["index"] and r.reference == 2 and r.reference_seen
        assert r.unit == c["unit"] == "um"
        assert sorted(r.markers_seen) == sorted(c["markers_seen"])
        theirs = {m["id"]: m for m in c["markers"]}
        assert sorted(m.id for m in r.markers) == sorted(theirs) == [5, 20]
        for m in r.markers:
            t = theirs[m.id]
            np.testing.assert_allclose(m.position_cells, t["position_cells"], atol=1e-9)
            np.testing.assert_allclose(m.position, t["position"], atol=1e-9)
            assert m.rotation_deg == pytest.approx(t["rotation_deg"], abs=1e-9)
            np.testing.assert_allclose(m.image_center, t["image_center"], atol=1e-9)
            assert m.pose is None
    # C sits 244.29 µm from B along the sample's X axis.
    c5 = next(m for m in records[0].markers if m.id == 5)
    assert np.hypot(c5.position[0] - 24.0, c5.position[1] - 24.0) == pytest.approx(244.29, abs=0.2)


def test_monitor_with_a_calibration_gives_poses(sequence) -> None:
    frames, truth = sequence
    cam = truth[0]["camera"]["intrinsics"]
    K = [[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]]
    monitor = microfid.Monitor(2, marker_size=48.0, K=K, dist=[0.0] * 5)
    rec = monitor.update(microfid.load_image(frames[0]), time=0.5, name="f0")
    assert rec.time == 0.5 and rec.frame == "f0"
    c5 = next(m for m in rec.markers if m.id == 5)
    assert c5.pose is not None
    assert np.hypot(*c5.pose.tvec[:2]) == pytest.approx(244.29, abs=1.0)
    with pytest.raises(microfid.MicrofidError, match="marker_size"):
        microfid.Monitor(2, K=K)
    with pytest.raises(microfid.MicrofidError, match="in_plane"):
        microfid.Monitor(2, in_plane="projective")
    blank = monitor.update(np.zeros((50, 50), np.uint8))
    assert not blank.reference_seen and blank.markers == []
