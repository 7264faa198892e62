"""The tools as library calls, without argparse: ``RenderCameraFigure``,
``ListTrajectories``, ``run_benchmark``; and their command-line options, derived
from the settings dataclasses."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from lfd_drake.cli import build_parser
from lfd_drake.cli.options import from_args
from lfd_drake.resources import scenario_file
from lfd_drake.sim.replay import ListTrajectories, TrajectoryLog
from lfd_drake.tools.bench import run_benchmark
from lfd_drake.tools.render import RenderCameraFigure
from lfd_drake.tools.settings import BenchSettings, RenderSettings, worker_counts


def _png_size(path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def test_render_writes_the_three_panels_and_sees_the_box(tmp_path):
    out = tmp_path / "camera.png"
    settings = RenderSettings(
        out=str(out), seed=2, openings={"box1": 1.0}, segmentation=True
    )
    result = RenderCameraFigure(settings)
    assert result.path == out
    # RGB | depth | label, 6 x 4.6 inches each at 90 dpi.
    assert _png_size(out) == (3 * 6 * 90, round(4.6 * 90))
    depth = result.images["depth"]
    assert depth.shape == (480, 640) and np.isfinite(depth).mean() > 0.5
    assert result.depth_pixels["box1"] > 2000
    assert result.images["segmentation"].sum() > 1000
    assert len(result.images["bounding_box_uv"]) == 12  # a box's edges


def test_render_names_a_missing_camera(tmp_path):
    with pytest.raises(ValueError, match="camera 'nope'"):
        RenderCameraFigure(RenderSettings(out=str(tmp_path / "x.png"), camera="nope"))


def test_list_trajectories_describes_each_file(tmp_path):
    log = TrajectoryLog(
        times=np.linspace(0.0, 2.5, 6),
        positions=np.zeros((6, 3)),
        scenario_yaml="{}",
        metadata={"skill": "open", "phases": [0.5, 1.0]},
    )
    path = log.save(tmp_path / "a" / "run.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    lines = ListTrajectories(tmp_path)
    assert lines[0] == f"{path}  2.5 s  skill=open"  # phases left out
    assert lines[1].startswith(f"{tmp_path / 'junk.npz'}  (unreadable: ")
    assert ListTrajectories(tmp_path / "a" / "none") == []


def test_run_benchmark_rejects_bad_settings_before_pinning():
    with pytest.raises(ValueError, match="unknown benchmark 'nope'"):
        run_benchmark("nope")
    with pytest.raises(ValueError, match="positive"):
        run_benchmark("rollouts", BenchSettings(workers="0,1"))
    with pytest.raises(FileNotFoundError, match="nothere.scenario.yaml"):
        run_benchmark("perception", BenchSettings(objects="box1,nothere"))
    with pytest.raises(FileNotFoundError, match="nothere"):
        run_benchmark("station", BenchSettings(scenario="nothere"))
    assert worker_counts("1, 2,") == worker_counts((1, 2)) == [1, 2]


def test_tool_options_come_from_the_settings_dataclasses():
    parser = build_parser()
    args = parser.parse_args(["render", "--out", "x.png"])
    assert from_args(RenderSettings, args) == RenderSettings(out="x.png")
    args = parser.parse_args(
        ["render", "--out", "x.png", "--scenario", "box1_fast", "--seed", "3",
         "--opening", "box1=1.0", "--opening", "box2=0.5", "--segmentation"]
    )  # fmt: skip
    assert args.opening == [("box1", 1.0), ("box2", 0.5)]
    assert from_args(RenderSettings, args) == RenderSettings(
        out="x.png",
        scenario=str(scenario_file("box1_fast")),
        seed=3,
        segmentation=True,
    )
    args = parser.parse_args(["bench", "rollouts", "--workers", "1,3", "--json"])
    assert args.what == "rollouts" and args.json
    assert from_args(BenchSettings, args) == BenchSettings(workers=[1, 3])
    for bad in (
        ["render", "--out", "x.png", "--opening", "box1"],
        ["render", "--out", "x.png", "--scenario", "nothere"],
        ["bench", "rollouts", "--workers", "0"],
        ["bench", "nope"],
    ):
        with pytest.raises(SystemExit):
            parser.parse_args(bad)
