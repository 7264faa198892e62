"""Benchmarks (lfd_drake.tools.bench): small smoke runs of ``bench rollouts`` and
``bench train`` on a 2-demo dataset recorded here. Keys and sanity only: speed
figures are what the benchmarks print, never asserted."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from lfd_drake.resources import scenario_file

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    """Two continuous box1-open positives, recorded with perception in the loop."""
    out = tmp_path_factory.mktemp("bench_data")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "lfd_drake.cli",
            "record",
            "--object",
            "box1",
            "--skill",
            "open",
            "--mode",
            "continuous",
            "--positives",
            "2",
            "--near-misses",
            "0",
            "--teachers",
            "1",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert (out / "box1_open_continuous.h5").exists()
    return out


def _positive_finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_bench_rollouts_json(tiny_data):
    from lfd_drake.tools.bench import bench_rollouts

    res = bench_rollouts(
        [1, 2],
        backend="local",
        rollouts=2,
        data=str(tiny_data),
        method="pca",
        demos=2,
        duration=0.8,
        settle=0.2,
        scenario=scenario_file("box1_fast"),
    )
    json.dumps(res)  # JSON-able
    assert res["camera"] == "320x240" and "box1_fast" in res["scenario"]
    assert str(tiny_data) in res["data"] and "first 2 positives" in res["data"]
    assert set(res["rollouts_per_minute"]) == set(res["speedup"]) == {"1", "2"}
    assert res["speedup"]["1"] == 1.0
    for w in ("1", "2"):
        assert _positive_finite(res["rollouts_per_minute"][w])
        assert _positive_finite(res["speedup"][w])
        # One peak RSS per worker process that ran (a worker may have taken none).
        assert 1 <= len(res["peak_rss_mb"][w]) <= int(w)
        assert all(100 < m < 20_000 for m in res["peak_rss_mb"][w])
    assert _positive_finite(res["realtime_factor_full"])
    assert _positive_finite(res["cpu_realtime_factor_full"])
    # The rollout simulated the DMP's 0.8 s plus 0.2 s settling (at 4 ms steps).
    assert res["rollout_sim_seconds"] == pytest.approx(1.0, abs=0.01)


def test_profile_rollout_writes_stats_once(tiny_data, tmp_path):
    from lfd_drake.tools.bench import MakeBenchRolloutSpec, profile_rollout

    spec, _ = MakeBenchRolloutSpec(
        data=str(tiny_data), method="pca", demos=2, epochs=2, duration=0.6, settle=0.2
    )
    out = tmp_path / "profile.txt"
    res = profile_rollout(spec, out)
    assert res["path"] == str(out)
    assert res["sim_seconds"] == pytest.approx(0.8, abs=0.01)
    assert _positive_finite(res["cpu_seconds"])
    text = out.read_text()
    assert "AdvanceTo" in text and "_CalcSegmentation" in text
    with pytest.raises(FileExistsError, match="profile.txt"):
        profile_rollout(spec, out)


def test_bench_train_cli_json(tiny_data):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "lfd_drake.cli",
            "bench",
            "train",
            "--data",
            str(tiny_data),
            "--demos",
            "2",
            "--epochs",
            "3",
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["demos"] == 2 and res["epochs"] == 3
    assert res["frames"] > 2 * 20  # two demos of several seconds at 10 Hz
    for key in (
        "train_seconds",
        "seconds_per_epoch",
        "train_cpu_seconds",
        "hmm_fit_seconds",
    ):
        assert _positive_finite(res[key]), key
    # The first optimiser's one-time import is timed apart from the training.
    assert math.isfinite(res["optimizer_import_seconds"])
    assert res["optimizer_import_seconds"] >= 0
    assert res["hmm_states"] >= 2


def test_bench_cli_rejects_bad_worker_counts():
    r = subprocess.run(
        [sys.executable, "-m", "lfd_drake.cli", "bench", "rollouts", "--workers", "0"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--workers" in r.stderr


def test_bench_perception_scores_a_drawer_and_names_unknown_objects():
    from lfd_drake.tools.bench import bench_perception

    res = bench_perception([str(scenario_file("drawer"))], views=2, probe_views=2)
    drawer = res["per_object"]["drawer"]
    assert res["views"] == 2 and drawer["segmentation_iou_mean"] > 0.9
    assert drawer["pose_error_cm_max"] < 3.0 and drawer["ms_per_frame"] > 0
    # No hinged lid, no lid-angle probe (a drawer's opening is in metres).
    assert res["pcae_lid_angle_probe_r2"] is None
    r = subprocess.run(
        [sys.executable, "-m", "lfd_drake.cli", "bench", "perception"]
        + ["--objects", "box1,nothere"],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "nothere.scenario.yaml" in r.stderr


def test_bench_features_saves_compares_and_refuses(tmp_path):
    """The noise-draw yardstick, a saved run compared with itself (distance 0),
    and the errors: an existing --save, an --against of other views."""
    from lfd_drake.tools.bench_features import bench_features, feature_distances

    files = [str(scenario_file("box1"))]
    saved = tmp_path / "f.npz"
    first = bench_features(files, views=2, save=saved)
    assert first["views"] == 2 and first["saved"] == str(saved)
    noise = first["noise_draw"]
    assert noise["views"] == 2 and noise["unseen_mismatch"] == 0
    # Another depth-noise draw moves the features, but by much less than their size.
    assert 0.0 < noise["mean"] <= noise["max"] < 5.0
    again = bench_features(files, views=2, against=saved)
    assert again["against"]["mean"] == again["against"]["max"] == 0.0
    assert again["noise_draw"] == noise  # deterministic
    assert again["per_object"]["box1"]["against"]["views"] == 2
    with pytest.raises(FileExistsError, match="save: .*f.npz exists"):
        bench_features(files, views=2, save=saved)
    with pytest.raises(ValueError, match="against: .*f.npz holds views of .*box1"):
        bench_features(files, views=3, against=saved)
    a = np.array([[0.0, 0.0], [np.nan, 1.0], [3.0, 4.0]])
    b = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0]])
    assert feature_distances(a, b) == {
        "mean": 3.0, "max": 5.0, "views": 2, "unseen_mismatch": 1
    }  # fmt: skip
