"""The lfd-drake command line, run as a user would (subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lfd_drake.resources import scenario_file

#: The repository root (the tests and scenarios/ live in the checkout).
REPO = Path(__file__).resolve().parents[1]


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lfd_drake.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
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
            str(REPO / "scenarios" / f"{skill}_box.py"),
            "--scripted",
            "--out",
            str(tmp_path),
            "--scenario",
            str(scenario_file("box1")),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["success"] is True
    assert all(Path(p).exists() for p in summary["replays"])


def test_help_builds_the_parser_without_torch_or_drake():
    # One parser root with every command; the handlers are imported only when
    # their command runs, so --help imports no torch, hmmlearn or Drake.
    code = (
        "import sys; from lfd_drake.cli import build_parser; p = build_parser(); "
        "[p.parse_args(a) for a in (['experiment', 'fig6-3', 'pcae=x', '--out', 'y'],"
        " ['scenario', 'open-box'], ['dataset', 'summary', 'd'])]; "
        "print(sorted(m for m in ('torch', 'pydrake', 'hmmlearn', 'sklearn') "
        "if m in sys.modules))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
    r = _cli("--help")
    assert r.returncode == 0
    for command in ("render", "replay", "bench", "record", "dataset", "experiment"):
        assert command in r.stdout
    r = _cli("experiment", "--help")
    for command in ("monitoring", "transfer", "rl", "fig6-3", "reward-ranking"):
        assert command in r.stdout


def test_experiment_options_come_from_the_settings_dataclasses():
    from lfd_drake.cli import build_parser
    from lfd_drake.cli.options import from_args
    from lfd_drake.experiments.settings import (
        MonitoringRun,
        MonitoringSettings,
        RlSettings,
        ScenarioRun,
        TransferRun,
        TransferSettings,
    )

    parser = build_parser()
    # Options not given are the dataclass defaults (declared only there).
    args = parser.parse_args(["experiment", "monitoring", "--data", "D", "--out", "O"])
    assert from_args(MonitoringSettings, args) == MonitoringSettings()
    assert from_args(MonitoringRun, args) == MonitoringRun(data="D", out="O")
    args = parser.parse_args(
        ["experiment", "transfer", "--data", "D", "--out", "O", "--freeze-epochs",
         "7", "--object-hmm", "combined", "--mode", "keyframe", "--jobs", "2",
         "--val-hmm-restarts", "2", "--only-agreeing", "--no-plots"]
    )  # fmt: skip
    assert from_args(TransferSettings, args) == TransferSettings(
        freeze_epochs=7, object_hmm="combined", val_hmm_restarts=2, only_agreeing=True
    )
    assert from_args(TransferRun, args) == TransferRun(
        data="D", out="O", modes="keyframe", workers=2, plots=False
    )
    with pytest.raises(SystemExit):  # choices come from the dataclass metadata
        parser.parse_args(
            ["experiment", "transfer", "--data", "D", "--out", "O", "--domain-hmm", "x"]
        )
    # The scenario scripts' flags: RlSettings.quick's defaults unless given.
    args = parser.parse_args(
        ["scenario", "close-box", "--quick", "--mode", "keyframe", "--episodes", "2",
         "--no-html", "--rollout-workers", "3", "--scenario", "s.yaml"]
    )  # fmt: skip
    settings = from_args(RlSettings.quick, args, skill="close")
    assert settings == RlSettings.quick(
        skill="close", mode="keyframe", n_episodes=2, html=False, scenario_file="s.yaml"
    )
    assert from_args(ScenarioRun, args) == ScenarioRun(
        out="out/close_box", rollout_workers=3
    )
