"""The experiments' shared plumbing: seeds, result lines, the OUT lock."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lfd_drake.execution import Job
from lfd_drake.experiments.common import (
    append_line,
    derived_seed,
    dumps,
    mean_std,
    out_lock,
    parse_lines,
    pct,
    resolve_seeds,
    rewrite_lines,
    seed_stream,
    text_grid,
)
from lfd_drake.experiments.runner import (
    ERRORS_FILE,
    RESULTS_FILE,
    Resumable,
    run_resumable,
)


def test_seeds_are_the_ones_stored_records_were_made_with():
    # Values of the code these helpers came from (monitoring._derived_seed /
    # _stream before they moved): the records in users' OUT directories carry
    # them as model_seed / hmm_seed and the limit order.
    assert derived_seed(3, "box1_open_keyframe", 2) == 404046609
    assert derived_seed(0, "drawer_close_keyframe", 3) == 603702823
    assert seed_stream(7, "sqr1_open_keyframe", 4).permutation(10).tolist() == [
        6, 4, 3, 2, 9, 1, 8, 0, 5, 7,
    ]  # fmt: skip
    assert derived_seed(3, "box1_open_keyframe", 3) != derived_seed(
        3, "box1_open_keyframe", 2
    )
    with pytest.raises(ValueError, match="seeds must be >= 0"):
        seed_stream(-1, "t", 0)
    assert resolve_seeds(3, first_seed=5) == [5, 6, 7]
    assert resolve_seeds([4, 1, 4]) == [1, 4]
    with pytest.raises(ValueError, match=">= 1"):
        resolve_seeds(0)


def test_result_lines_survive_a_torn_line_and_keep_nan_out(tmp_path):
    path = tmp_path / "results.jsonl"
    rec = {"task": "t", "method": "m", "seed": np.int64(2), "acc": float("nan")}
    append_line(path, rec)
    append_line(path, {**rec, "seed": 3, "acc": np.float32(0.5)})
    line = dumps(rec)
    assert json.loads(line)["acc"] is None and json.loads(line)["seed"] == 2
    with open(path, "ab") as f:
        f.write(b'{"task": "t", "method": "m", "se')  # killed mid-write
    recs, damaged = parse_lines(path)
    assert damaged and [r["seed"] for r in recs] == [2, 3]
    assert recs[1]["acc"] == 0.5
    # A line without the keys asked for counts as damage, not as a record.
    assert parse_lines(path, keys=("method", "seed", "limit")) == ([], True)
    rewrite_lines(path, recs)
    assert parse_lines(path) == (recs, False)


def test_out_lock_refuses_a_second_run_of_the_same_experiment(tmp_path):
    with out_lock(tmp_path, "transfer"):
        with (
            pytest.raises(RuntimeError, match="another transfer run"),
            out_lock(tmp_path, "transfer"),
        ):
            pass
        with out_lock(tmp_path, "monitoring"):  # another experiment's lock
            pass
    with out_lock(tmp_path, "transfer"):  # released
        pass


def test_mean_std_pct_and_grid():
    s = mean_std([0.5, None, 1.0])
    assert (
        s["n"] == 2 and math.isclose(s["mean"], 0.75) and math.isclose(s["std"], 0.25)
    )
    assert mean_std([None]) == {"mean": None, "std": None, "n": 0}
    assert pct(s) == "75.0 ± 25.0" and pct(None) == "-"
    assert pct(s, std=False) == "75.0" and pct(None, std=False) == "-"
    lines = text_grid([["a", "bb"], ["ccc", "d"]], 1)
    assert lines == ["a    bb", "---  --", "ccc  d"]


def test_save_figure_writes_a_png_atomically_and_crops_when_tight(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lfd_drake.experiments.common import save_figure as common_save_figure
    from lfd_drake.fileio import save_figure

    assert common_save_figure is save_figure  # one helper, re-exported
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1])
    path = tmp_path / "sub" / "fig.png"
    path.parent.mkdir()
    path.write_bytes(b"old")
    save_figure(fig, path, dpi=50, tight=False)
    full = plt.imread(path)
    assert full.shape[:2] == (150, 200)  # 4 x 3 in at 50 dpi, uncropped
    save_figure(fig, path, dpi=50)
    tight = plt.imread(path)
    assert tight.shape[0] < 150 and tight.shape[1] < 200
    assert sorted(p.name for p in path.parent.iterdir()) == ["fig.png"]  # no temp
    plt.close(fig)


def test_exclusive_lock_runs_unlocked_with_a_warning_where_flock_is_unsupported(
    tmp_path, monkeypatch
):
    import errno

    import lfd_drake.fileio as fileio

    lock = tmp_path / ".x.lock"
    with fileio.exclusive_lock(lock, "busy"):  # a normal file system: it locks
        assert fileio.lock_held(lock)
        with (
            pytest.raises(fileio.LockedError, match="busy"),
            fileio.exclusive_lock(lock, "busy"),
        ):
            pass

    def no_locks(fd, op):  # what flock does on an NFS mount without lock support
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fileio.fcntl, "flock", no_locks)
    ran = []
    with (
        pytest.warns(RuntimeWarning, match=r"\.x\.lock: cannot lock it \(No locks"),
        fileio.exclusive_lock(lock, "busy"),
    ):
        ran.append(True)
        assert not fileio.lock_held(lock)
    assert ran == [True]


def _square(x: int) -> dict:
    if x == 3:
        raise ValueError("three")
    return {"task": "t", "method": "m", "seed": x, "value": x * x, "v": 1}


def _square_jobs(todo):
    return [Job(f"t/m/{k[2]}", _square, {"x": k[2]}, seed=k[2]) for k in todo]


def _unpack(res):
    if res.ok:
        return [res.value]
    return [{"task": "t", "method": "m", "seed": res.seed, "error": res.error}]


def test_resumable_runner_reuses_forces_and_retries(tmp_path):
    def spec(seeds, version=1):
        def reusable(r):
            if r["v"] != version:
                raise ValueError("other settings")
            return True

        return Resumable(
            out_dir=tmp_path,
            experiment="test",
            wanted=[("t", "m", s) for s in seeds],
            record_key=lambda r: (r["task"], r["method"], int(r["seed"])),
            plan=_square_jobs,
            unpack=_unpack,
            describe=lambda r: f"seed {r['seed']}",
            reusable=reusable,
        )

    with pytest.warns(RuntimeWarning, match="test job seed 3 failed: ValueError"):
        first = run_resumable(spec([1, 2, 3]))
    assert (first.computed, first.skipped, len(first.failed)) == (2, 0, 1)
    assert {k[2]: r["value"] for k, r in first.records.items()} == {1: 1, 2: 4}
    assert len((tmp_path / ERRORS_FILE).read_text().splitlines()) == 1
    # A re-run computes only what is missing (and retries the failure); a torn
    # last line is dropped with a warning and the file repaired.
    with (tmp_path / RESULTS_FILE).open("a") as f:
        f.write('{"task": "t", "met')
    with pytest.warns(RuntimeWarning, match="torn or unreadable"):
        again = run_resumable(spec([1, 2, 4]))
    assert (again.computed, again.skipped) == (1, 2)
    assert list(again.records) == [("t", "m", 1), ("t", "m", 2), ("t", "m", 4)]
    lines = (tmp_path / RESULTS_FILE).read_text().splitlines()
    assert len(lines) == 3 and all(json.loads(x) for x in lines)
    # A stored record of other settings is refused, unless forced.
    with pytest.raises(ValueError, match="other settings"):
        run_resumable(spec([1], version=2))
    # summary_only runs nothing and rewrites nothing.
    only = run_resumable(spec([1, 2, 5]), summary_only=True)
    assert (only.computed, only.skipped, len(only.records)) == (0, 2, 2)
    forced = run_resumable(spec([2]), force=True)
    assert (forced.computed, forced.skipped) == (1, 0)
    assert len((tmp_path / RESULTS_FILE).read_text().splitlines()) == 3
