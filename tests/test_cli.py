"""The lfd-drake command line, run as a user would (subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lfd_drake import DIAGRAMS_DIR, REPO_DIR


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lfd_drake.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO_DIR,
    )


def test_render_writes_a_png_and_counts_box_pixels(tmp_path):
    out = tmp_path / "camera.png"
    r = _cli("render", "--out", str(out), "--opening", "box1=1.0", "--segmentation")
    assert r.returncode == 0, r.stderr
    assert out.exists() and out.stat().st_size > 10_000
    n = int(r.stdout.split("box1:")[1].split()[0])
    assert n > 2000


def test_render_rejects_a_bad_scenario_with_its_name(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("not_a_field: 3\n")
    r = _cli("render", "--scenario", str(bad), "--out", str(tmp_path / "x.png"))
    assert r.returncode == 2
    assert "bad.yaml" in r.stderr and "not_a_field" in r.stderr


def test_bench_station_prints_one_json_object():
    r = _cli("bench", "station", "--seconds", "0.3", "--json", "--cores", "0")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout.strip().splitlines()[-1])
    for key in (
        "realtime_factor_physics",
        "realtime_factor_with_camera",
        "render_ms_per_frame",
    ):
        assert result[key] > 0
    assert result["realtime_factor_physics"] > result["realtime_factor_with_camera"]


def test_replay_lists_and_exports(tmp_path, box1_runner):
    result = box1_runner.RunScripted(
        "box1", "close", rng=np.random.default_rng(1), duration=1.0
    )
    path = result.trajectory.save(tmp_path / "runs" / "close.npz")
    (tmp_path / "runs" / "junk.npz").write_bytes(b"junk")
    r = _cli("replay", "--list", str(tmp_path / "runs"))
    assert r.returncode == 0, r.stderr
    assert "close.npz" in r.stdout and "skill=close" in r.stdout
    assert "junk.npz  (unreadable" in r.stdout
    html = tmp_path / "close.html"
    r = _cli("replay", str(path), "--html", str(html))
    assert r.returncode == 0, r.stderr
    assert html.stat().st_size > 100_000
    r = _cli("replay", str(path), "--html", str(html))
    assert r.returncode == 2 and "exists" in r.stderr  # never overwritten silently


@pytest.mark.parametrize("skill", ["open"])
def test_open_box_scenario_runs_end_to_end(tmp_path, skill):
    r = subprocess.run(
        [
            sys.executable,
            str(REPO_DIR / "scenarios" / f"{skill}_box.py"),
            "--scripted",
            "--out",
            str(tmp_path),
            "--scenario",
            str(DIAGRAMS_DIR / "box1.scenario.yaml"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] is True
    assert all(Path(p).exists() for p in summary["replays"])
