"""The monitoring experiment (thesis chapter 6) on a small synthetic dataset.

The dataset has two tasks, one keyframe and one continuous, whose 128-D features
follow a left-to-right latent progress s = 0 .. 1 through a fixed random linear map
plus noise; the near-misses stop halfway or go back towards the start. On such easy
data a goal model must tell positives from near-misses well above chance.
"""

from __future__ import annotations

import dataclasses as dc
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lfd_drake.cli import main
from lfd_drake.data.format import Demonstration
from lfd_drake.data.store import DemoSet
from lfd_drake.experiments.monitoring import read_results, run_monitoring
from lfd_drake.experiments.monitoring_report import format_tables
from lfd_drake.experiments.runner import RESULTS_FILE
from lfd_drake.experiments.settings import (
    APART_KINDS,
    MonitoringRun,
    MonitoringSettings,
)
from lfd_drake.learning.pipeline import expand_methods, method_applies
from lfd_drake.learning.pipeline_settings import split_counts, split_indices

EPOCHS = 60
EVAL_EVERY = 20
#: One Baum-Welch restart per HMM keeps the tests fast (the default is 3).
HMM = {"hmm_restarts": 1}
N_POS = 8
N_NM = 4
TASKS = (
    ("box1", "open", "keyframe", (6, 9)),
    ("drawer", "open", "continuous", (16, 22)),
)


def _monitoring(data_dir: Path, **kw) -> dict:
    """:func:`run_monitoring` with the fields of its settings and run as keywords."""
    names = {f.name for f in dc.fields(MonitoringSettings)}
    settings = MonitoringSettings(**{k: v for k, v in kw.items() if k in names})
    rest = {k: v for k, v in kw.items() if k not in names}
    run = MonitoringRun(data=data_dir, **rest)
    return run_monitoring(settings, run)


# --------------------------------------------------------------------------- data


def progress_demo(
    rng: np.random.Generator,
    W: np.ndarray,
    s: np.ndarray,
    *,
    object: str,
    skill: str,
    mode: str,
    index: int,
    label: str,
    kind: str = "",
) -> Demonstration:
    T = s.size
    phi = np.stack([s, s**2, np.sin(np.pi * s), np.cos(np.pi * s)], axis=1)
    features = (phi @ W + 0.15 * rng.normal(size=(T, W.shape[1]))).astype(np.float32)
    # Smooth end-effector path in the object frame; rotation about z grows with s.
    xyz = np.stack([0.3 * s, 0.1 * np.sin(np.pi * s), 0.2 + 0.05 * s], axis=1)
    xyz += 0.002 * rng.normal(size=xyz.shape)
    half = 0.15 * s
    quat = np.stack([np.cos(half), 0 * s, 0 * s, np.sin(half)], axis=1)
    X = np.tile(np.eye(4), (T, 1, 1))
    X[:, :3, 3] = xyz
    final = float(s[-1])
    return Demonstration(
        object=object,
        skill=skill,
        mode=mode,
        label=label,
        near_miss_kind=kind,
        teacher="synthetic",
        teacher_seed=index,
        demo_index=index,
        final_opening=final,
        max_opening=float(s.max()),
        object_displacement=0.0,
        success=label == "positive",
        label_agrees=True,
        time=np.arange(T, dtype=np.float64),
        q=np.zeros((T, 9)),
        X_WE=X,
        X_WO=np.tile(np.eye(4), (T, 1, 1)),
        action=np.concatenate([xyz, quat], axis=1),
        features=features,
        no_observation=np.zeros(T, bool),
    )


def make_dataset(directory: Path) -> Path:
    """Write the two synthetic sets under ``directory``."""
    for k, (obj, skill, mode, (t_lo, t_hi)) in enumerate(TASKS):
        rng = np.random.default_rng(100 + k)
        W = rng.normal(size=(4, 128))
        demos = []
        for i in range(N_POS):
            T = int(rng.integers(t_lo, t_hi + 1))
            s = np.clip(np.linspace(0, 1, T) + 0.02 * rng.normal(size=T), 0, 1)
            demos.append(
                progress_demo(
                    rng, W, s, object=obj, skill=skill, mode=mode, index=i,
                    label="positive",
                )
            )  # fmt: skip
        for j in range(N_NM):
            T = int(rng.integers(t_lo, t_hi + 1))
            if j % 2 == 0:
                s, kind = np.linspace(0, 0.5, T), "stops_halfway"
            else:
                up = np.linspace(0, 0.8, T - T // 3)
                s, kind = (
                    np.concatenate([up, np.linspace(0.8, 0.1, T // 3)]),
                    "goes_back",
                )
            demos.append(
                progress_demo(
                    rng, W, s, object=obj, skill=skill, mode=mode, index=N_POS + j,
                    label="near_miss", kind=kind,
                )
            )  # fmt: skip
        DemoSet.in_dir(directory, obj, skill, mode).extend(demos)
    return directory


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("demos"))


@pytest.fixture(scope="module")
def base_run(data_dir, tmp_path_factory):
    """ours + pca, 2 seeds, both tasks, jobs=1."""
    out = tmp_path_factory.mktemp("mon") / "out"
    summary = _monitoring(
        data_dir,
        methods="ours,pca",
        seeds=2,
        out=out,
        workers=1,
        epochs=EPOCHS,
        eval_every=EVAL_EVERY,
        **HMM,
    )
    return out, summary


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _key(r: dict) -> tuple:
    return (r["task"], r["method"], r["seed"])


# --------------------------------------------------------------------------- units


def test_split_is_deterministic_disjoint_and_sized():
    assert split_counts(8) == (4, 2, 2)
    assert split_counts(40) == (20, 10, 10)
    a = split_indices(8, 4, seed=3, task="box1_open_keyframe")
    b = split_indices(8, 4, seed=3, task="box1_open_keyframe")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert sorted(np.concatenate([a["train"], a["val"], a["test"]])) == list(range(8))
    assert a["near_miss"].size == 2 and len(set(a["near_miss"])) == 2
    # Fewer near-misses than test positives: all of them.
    assert split_indices(8, 1, 0, "t")["near_miss"].tolist() == [0]
    others = [split_indices(8, 4, s, "box1_open_keyframe")["train"] for s in range(6)]
    others += [split_indices(8, 4, 3, "drawer_open_keyframe")["train"]]
    assert len({tuple(o) for o in others}) > 1
    with pytest.raises(ValueError):
        split_counts(2)


def test_methods_and_ablation_variants():
    assert expand_methods("OURS, pca,ours") == ["ours", "pca"]
    abl = expand_methods(["pca"], ablation=True)
    assert abl[:2] == ["pca", "ours"]
    assert {
        "ours:no_nsp",
        "ours:no_decoder",
        "ours:no_decoder_no_contrastive",
        "ours:no_action",
        "ours:no_contrastive",
    } <= set(abl)
    assert all(method_applies(m, "keyframe") for m in abl)
    cont = [m for m in abl if method_applies(m, "continuous")]
    assert cont == ["pca", "ours", "ours:no_nsp", "ours:no_decoder", "ours:no_action"]
    for bad in ("lda", "pca:no_nsp", "ours:no_such"):
        with pytest.raises(ValueError):
            expand_methods(bad)


# --------------------------------------------------------------------------- runs


def test_results_one_line_per_job_and_sane(base_run):
    out, summary = base_run
    recs = _lines(out / RESULTS_FILE)
    assert len(recs) == 2 * 2 * 2
    assert len({_key(r) for r in recs}) == len(recs)
    for r in recs:
        assert r["error"] is None
        assert 0.0 <= r["accuracy"] <= 1.0
        assert 0.0 <= r["optimal_accuracy"] <= 1.0
        # Same terminal-state rule in both, so the optimal threshold is never worse.
        assert r["optimal_accuracy"] >= r["accuracy"] - 1e-12
        assert (r["n_train"], r["n_val"], r["n_test"], r["n_near_miss"]) == (4, 2, 2, 2)
        assert not set(r["train_ids"]) & set(r["test_ids"])
        assert not set(r["val_ids"]) & set(r["test_ids"])
        assert r["n_states"] >= 1 and r["train_seconds"] > 0
        # Accuracy = the two groups' verdicts; each rejection has a stated reason.
        assert r["accuracy"] == pytest.approx(
            (r["positive_accuracy"] + r["near_miss_accuracy"]) / 2
        )
        rejected = {
            "positive": 1 - r["positive_accuracy"],
            "near_miss": r["near_miss_accuracy"],
        }
        for g, share in rejected.items():
            why = [r[f"{g}_not_terminal"], r[f"{g}_below_threshold"]]
            assert max(why) - 1e-9 <= share <= sum(why) + 1e-9, (g, r)
        if r["method"] == "ours":
            assert [e for e, _ in r["select_history"]] == [19, 39, 59]
            assert r["best_epoch"] in (19, 39, 59)
        else:
            assert r["best_epoch"] is None
    assert summary["run"] == {**summary["run"], "computed": 8, "skipped": 0}
    # Positives vs near-misses on this easy data: clearly above chance (0.5).
    for m, chance_plus in (("pca", 0.7), ("ours", 0.6)):
        accs = [r["accuracy"] for r in recs if r["method"] == m]
        assert np.mean(accs) > chance_plus, (m, accs)


def test_summary_has_table_6_1_layout(base_run):
    out, summary = base_run
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["table_6_1"] == summary["table_6_1"]
    assert summary["methods"] == ["ours", "pca"]
    for m in ("ours", "pca"):
        for mode in ("keyframe", "continuous"):
            cell = summary["table_6_1"][m][mode]
            for thr in ("normal", "optimal"):
                keys = {"mean", "std", "n_tasks", "n_seeds"}
                if m == "pca":  # against ours; 2 seeds are too few for a test
                    keys |= {"p", "p_against"}
                    assert cell[thr]["p"] is None and cell[thr]["p_against"] == "ours"
                assert set(cell[thr]) == keys
                assert cell[thr]["n_tasks"] == 1 and cell[thr]["n_seeds"] == 2
                assert 0.0 <= cell[thr]["mean"] <= 1.0
            assert cell["optimal"]["mean"] >= cell["normal"]["mean"] - 1e-12
    for task in ("box1_open_keyframe", "drawer_open_continuous"):
        e = summary["per_task"][task]["pca"]
        assert set(e["normal"]) == {"mean", "std", "n"} and e["normal"]["n"] == 2
    # A per-task cell is the mean / population std of the results over the seeds,
    # a Table 6.1 cell the mean over the mode's tasks (one task per mode here).
    recs = _lines(out / RESULTS_FILE)
    for task, mode in (
        ("box1_open_keyframe", "keyframe"),
        ("drawer_open_continuous", "continuous"),
    ):
        for m in ("ours", "pca"):
            for thr, field in (("normal", "accuracy"), ("optimal", "optimal_accuracy")):
                accs = [
                    r[field] for r in recs if r["task"] == task and r["method"] == m
                ]
                cell = summary["per_task"][task][m][thr]
                assert len(accs) == cell["n"] == 2
                assert cell["mean"] == pytest.approx(np.mean(accs), abs=1e-12)
                assert cell["std"] == pytest.approx(np.std(accs), abs=1e-12)
                assert summary["table_6_1"][m][mode][thr]["mean"] == pytest.approx(
                    np.mean(accs), abs=1e-12
                )
    table = (out / "table.txt").read_text()
    assert table == format_tables(summary)
    assert "Table 6.1" in table and "drawer_open_continuous" in table
    for name in ("fig6_1_normal.png", "fig6_2_optimal.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (out / "fig6_4_ablation.png").exists()


def test_rerun_skips_and_repairs_torn_line(base_run, data_dir, tmp_path):
    out0, summary0 = base_run
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    before = (out / RESULTS_FILE).read_text()
    s = _monitoring(
        data_dir,
        methods="ours,pca",
        seeds=2,
        out=out,
        epochs=EPOCHS,
        eval_every=EVAL_EVERY,
        plots=False,
        **HMM,
    )
    assert s["run"]["computed"] == 0 and s["run"]["skipped"] == 8
    assert (out / RESULTS_FILE).read_text() == before
    assert s["table_6_1"] == summary0["table_6_1"]

    # A crash mid-append leaves a torn last line: it is dropped, nothing recomputed.
    with open(out / RESULTS_FILE, "a") as f:
        f.write('{"task": "box1_open_keyframe", "meth')
    with pytest.warns(RuntimeWarning, match="torn"):
        s = _monitoring(
            data_dir, methods="ours,pca", seeds=2, out=out, epochs=EPOCHS,
            eval_every=EVAL_EVERY, plots=False, **HMM,
        )  # fmt: skip
    assert s["run"]["computed"] == 0
    assert (out / RESULTS_FILE).read_text() == before

    # Other settings for finished jobs: refused unless forced.
    with pytest.raises(ValueError, match="other settings"):
        _monitoring(
            data_dir, methods="pca", seeds=2, out=out, epochs=EPOCHS,
            eval_every=5, plots=False, **HMM,
        )  # fmt: skip
    s = _monitoring(
        data_dir, methods="pca", seeds=[1], out=out, epochs=EPOCHS,
        eval_every=EVAL_EVERY, sets=["box1_open_keyframe"], force=True, plots=False,
        **HMM,
    )  # fmt: skip
    assert s["run"]["computed"] == 1
    recs = _lines(out / RESULTS_FILE)
    assert len(recs) == 8 and len({_key(r) for r in recs}) == 8
    old = {_key(r): r for r in json.loads("[" + ",".join(before.splitlines()) + "]")}
    new = {_key(r): r for r in recs}
    k = ("box1_open_keyframe", "pca", 1)
    assert new[k]["accuracy"] == old[k]["accuracy"]  # deterministic recompute


def test_records_older_than_the_contrastive_margin_read_as_literal(
    base_run, data_dir, tmp_path
):
    """Records stored before ``contrastive_margin`` existed lack it in their
    settings: they were computed with the literal hinge, are reused by a literal
    run and refused, naming the option, by a run of the new default."""
    out0, _ = base_run
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    recs = _lines(out / RESULTS_FILE)
    assert {r["settings"]["contrastive_margin"] for r in recs} == {"relative"}
    assert all("contrastive_active_fraction" in r for r in recs)
    for r in recs:
        del r["settings"]["contrastive_margin"], r["contrastive_active_fraction"]
    (out / RESULTS_FILE).write_text("".join(json.dumps(r) + "\n" for r in recs))
    kw = dict(
        methods="ours,pca", seeds=2, out=out, epochs=EPOCHS, eval_every=EVAL_EVERY,
        plots=False, **HMM,
    )  # fmt: skip
    s = _monitoring(data_dir, contrastive_margin="literal", **kw)
    assert s["run"]["computed"] == 0 and s["run"]["skipped"] == 8
    assert s["settings"]["contrastive_margin"] == "literal"
    # Old records have no fraction: "-" in the table, None in the summary.
    cell = s["per_task"]["box1_open_keyframe"]["ours"]
    assert cell["contrastive_active_fraction"] is None
    with pytest.raises(ValueError, match=r"differing in \['contrastive_margin'\]"):
        _monitoring(data_dir, **kw)


def test_jobs_do_not_change_results(base_run, data_dir, tmp_path):
    out0, _ = base_run
    _monitoring(
        data_dir,
        methods="ours,pca",
        seeds=2,
        out=tmp_path / "par",
        workers=2,
        sets=["box1_open_keyframe"],
        epochs=EPOCHS,
        eval_every=EVAL_EVERY,
        plots=False,
        **HMM,
    )
    a = {
        _key(r): r
        for r in read_results(out0 / RESULTS_FILE)
        if r["task"] == "box1_open_keyframe"
    }
    b = {_key(r): r for r in read_results(tmp_path / "par" / RESULTS_FILE)}
    assert a.keys() == b.keys()
    fields = (
        "accuracy",
        "optimal_accuracy",
        "val_accuracy",
        "n_states",
        "threshold",
        "best_epoch",
        "select_history",
        "test_ids",
        "near_miss_ids",
    )
    for k in a:
        assert {f: a[k][f] for f in fields} == {f: b[k][f] for f in fields}, k


def test_ablation_and_latent_figures(data_dir, tmp_path):
    out = tmp_path / "abl"
    s = _monitoring(
        data_dir,
        methods="pca",
        seeds=1,
        out=out,
        ablation=True,
        sets="box1_open_keyframe",
        epochs=6,
        eval_every=3,
        plot_latent=True,
        **HMM,
    )
    assert s["run"]["failed"] == 0
    methods = {r["method"] for r in _lines(out / RESULTS_FILE)}
    assert len(methods) == 7 and "ours:no_decoder_no_contrastive" in methods
    assert set(s["table_6_1"]["ours:no_contrastive"]) == {"keyframe"}
    for name in ("fig6_4_ablation.png", "fig6_5_latent.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _untested(cells: dict) -> dict:
    """A method's Table 6.1 cells without the paired test against ours (a run of
    that method alone has none)."""
    return {
        mode: {
            k: {f: v for f, v in c.items() if f not in ("p", "p_against")}
            if isinstance(c, dict)
            else c
            for k, c in cell.items()
        }
        for mode, cell in cells.items()
    }


def test_cli_json(base_run, data_dir, tmp_path, capsys):
    out0, summary0 = base_run
    out = tmp_path / "cli"
    shutil.copytree(out0, out)
    status = main(
        [
            "experiment", "monitoring", "--data", str(data_dir), "--out", str(out),
            "--methods", "pca", "--seeds", "2", "--epochs", str(EPOCHS),
            "--eval-every", str(EVAL_EVERY), "--hmm-restarts", "1", "--json",
            "--no-plots",
        ]
    )  # fmt: skip
    assert status == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["methods"] == ["pca"]
    assert printed["run"]["skipped"] == 4 and printed["run"]["computed"] == 0

    # The same cells; alone, pca is its own reference: no test against ours.
    assert printed["table_6_1"]["pca"] == _untested(summary0["table_6_1"]["pca"])
    assert "p" in summary0["table_6_1"]["pca"]["keyframe"]["normal"]


# --------------------------------------------------------------------------- kinds

#: The close task of the per-kind tests: a third of its near-misses are
#: ``pushed_box``, whose features follow a positive's (the failure is invisible).
N_KIND_NM = {"stops_halfway": 2, "goes_back": 2, "pushed_box": 2}


def make_kind_dataset(directory: Path) -> Path:
    """One keyframe close task: 8 positives, 6 near-misses of three kinds."""
    rng = np.random.default_rng(7)
    W = rng.normal(size=(4, 128))
    common = dict(object="box1", skill="close", mode="keyframe")
    demos = []
    for i in range(N_POS):
        T = int(rng.integers(6, 10))
        s = np.clip(np.linspace(0, 1, T) + 0.02 * rng.normal(size=T), 0, 1)
        demos.append(progress_demo(rng, W, s, index=i, label="positive", **common))
    j = N_POS
    for kind, n in N_KIND_NM.items():
        for _ in range(n):
            T = int(rng.integers(6, 10))
            s = {
                "stops_halfway": np.linspace(0, 0.5, T),
                "goes_back": np.concatenate(
                    [np.linspace(0, 0.8, T - T // 3), np.linspace(0.8, 0.1, T // 3)]
                ),
                "pushed_box": np.clip(
                    np.linspace(0, 1, T) + 0.02 * rng.normal(size=T), 0, 1
                ),
            }[kind]
            demos.append(
                progress_demo(
                    rng, W, s, index=j, label="near_miss", kind=kind, **common
                )
            )
            j += 1
    DemoSet.in_dir(directory, "box1", "close", "keyframe").extend(demos)
    return directory


@pytest.fixture(scope="module")
def kind_data(tmp_path_factory) -> Path:
    return make_kind_dataset(tmp_path_factory.mktemp("kinds"))


KIND_RUN = dict(
    methods="ours,pca", seeds=3, epochs=20, eval_every=10, plots=False, **HMM
)


@pytest.fixture(scope="module")
def kind_runs(kind_data, tmp_path_factory):
    """The close task with the default apart kinds and with none."""
    root = tmp_path_factory.mktemp("kindruns")
    apart = _monitoring(kind_data, out=root / "apart", **KIND_RUN)
    mixed = _monitoring(kind_data, out=root / "mixed", apart_kinds=(), **KIND_RUN)
    return root, apart, mixed


def _assert_kinds_add_up(r: dict) -> None:
    """A record's per-kind counts give its headline numbers exactly."""
    kinds = r["per_kind"]
    n = sum(c["n"] for c in kinds.values())
    assert n == r["n_test"] + r["n_near_miss"]
    assert kinds["positive"]["n"] == r["n_test"]
    assert sum(c["normal_correct"] for c in kinds.values()) / n == pytest.approx(
        r["accuracy"], abs=1e-12
    )
    assert sum(c["optimal_correct"] for c in kinds.values()) / n == pytest.approx(
        r["optimal_accuracy"], abs=1e-12
    )
    assert kinds["positive"]["normal_correct"] / r["n_test"] == pytest.approx(
        r["positive_accuracy"]
    )
    nm = {k: c for k, c in kinds.items() if k != "positive"}
    assert sum(c["n"] for c in nm.values()) == r["n_near_miss"]
    assert {k: c["n"] for k, c in nm.items()} == {
        k: r["near_miss_kinds"].count(k) for k in set(r["near_miss_kinds"])
    }
    assert sum(c["normal_correct"] for c in nm.values()) / r[
        "n_near_miss"
    ] == pytest.approx(r["near_miss_accuracy"])


def test_optimal_threshold_choice():
    from lfd_drake.experiments.monitoring_kinds import choose_optimal_threshold
    from lfd_drake.learning.goal_model import optimal_threshold_accuracy

    rng = np.random.default_rng(0)
    for _ in range(50):
        pos, neg = rng.normal(1, 1, 5), rng.normal(0, 1, 4)
        pv, nv = rng.random(5) > 0.2, rng.random(4) > 0.2
        thr = choose_optimal_threshold(pos, neg, pv, nv, 0.5)
        acc = ((pv & (pos >= thr)).sum() + (~(nv & (neg >= thr))).sum()) / 9
        assert acc == optimal_threshold_accuracy(pos, neg, pv, nv)
    # Every threshold in (1, 2] separates these: the one nearest the normal one.
    assert choose_optimal_threshold([2, 3], [0, 1], [1, 1], [1, 1], 2.6) == 2.0
    assert choose_optimal_threshold([2, 3], [0, 1], [1, 1], [1, 1], -5) == 2.0
    # Ties in distance go to the lower threshold.
    assert choose_optimal_threshold([1, 3], [2], [1, 1], [1], 2.0) == 1.0
    assert choose_optimal_threshold([1, 3], [2], [1, 1], [1], 2.9) == 3.0


def test_per_kind_counts_add_up_to_the_headline(base_run):
    out, summary = base_run
    recs = _lines(out / RESULTS_FILE)
    for r in recs:
        _assert_kinds_add_up(r)
        assert set(r["near_miss_kinds"]) <= {"stops_halfway", "goes_back"}
        # No pushed_box in this data: nothing apart, the draw of the old code.
        assert r["apart"] == {} and r["apart_ids"] == []
        assert r["settings"]["apart_kinds"] == list(APART_KINDS)
        task = r["task"]
        nm_all = split_indices(N_POS, N_NM, r["seed"], task)["near_miss"]
        assert r["near_miss_ids"] == [N_POS + int(i) for i in nm_all]
    for task in ("box1_open_keyframe", "drawer_open_continuous"):
        for m in ("ours", "pca"):
            e = summary["per_task"][task][m]
            rs = [x for x in recs if x["task"] == task and x["method"] == m]
            for kind, c in e["per_kind"].items():
                got = [x["per_kind"][kind] for x in rs if kind in x["per_kind"]]
                assert c["n"] == sum(g["n"] for g in got)
                assert c["n_seeds"] == len(got)
                assert c["normal"] == pytest.approx(
                    sum(g["normal_correct"] for g in got) / c["n"]
                )
            assert e["apart"] is None or e["apart"] == {}
    table = (out / "table.txt").read_text()
    assert "Per near-miss kind" in table and "stops_halfway" in table
    assert (out / "per_kind.csv").read_text().startswith("task,object,skill,mode")
    assert summary["files"]["per_kind_md"] == "per_kind.md"


def test_pushed_box_is_left_out_of_the_headline_and_reported_apart(kind_runs):
    root, apart, mixed = kind_runs
    pushed_ids = list(range(N_POS + 4, N_POS + 6))
    a = {_key(r): r for r in _lines(root / "apart" / RESULTS_FILE)}
    b = {_key(r): r for r in _lines(root / "mixed" / RESULTS_FILE)}
    assert a.keys() == b.keys() and len(a) == 2 * 3
    seen_pushed_in_mix = False
    for k, r in a.items():
        assert r["error"] is None and b[k]["error"] is None
        _assert_kinds_add_up(r)
        _assert_kinds_add_up(b[k])
        # Headline: test positives and as many near-misses, none of them pushed_box.
        assert "pushed_box" not in r["per_kind"]
        assert "pushed_box" not in r["near_miss_kinds"]
        assert not set(r["near_miss_ids"]) & set(pushed_ids)
        assert r["n_near_miss"] == r["n_test"] == 2
        # Apart: every pushed_box demo, scored with the same model and thresholds.
        assert r["apart_ids"] == pushed_ids
        assert r["apart"]["pushed_box"]["n"] == 2
        # The positives' split does not depend on the rule.
        for f in ("train_ids", "val_ids", "test_ids"):
            assert r[f] == b[k][f]
        # Without apart kinds every near-miss is in the draw (the old protocol).
        assert b[k]["apart"] == {} and b[k]["apart_ids"] == []
        nm_all = split_indices(N_POS, 6, r["seed"], r["task"])["near_miss"]
        assert b[k]["near_miss_ids"] == [N_POS + int(i) for i in nm_all]
        seen_pushed_in_mix |= "pushed_box" in b[k]["near_miss_kinds"]
        if r["method"] == "pca":  # no training noise: the same fit in both runs
            assert r["threshold"] == b[k]["threshold"]
    assert seen_pushed_in_mix
    task = "box1_close_keyframe"
    for m in ("ours", "pca"):
        e = apart["per_task"][task][m]
        assert set(e["apart"]) == {"pushed_box"} and e["apart"]["pushed_box"]["n"] == 6
        assert "pushed_box" not in e["per_kind"]
        cell = apart["apart"][m]["keyframe"]["close"]["pushed_box"]
        assert cell["n"] == 6 and cell["n_tasks"] == 1
        assert cell["normal"] == e["apart"]["pushed_box"]["normal"]
        # The headline mean is that of the per-seed accuracies from the counts.
        accs = [
            sum(c["normal_correct"] for c in r["per_kind"].values())
            / sum(c["n"] for c in r["per_kind"].values())
            for r in a.values()
            if r["method"] == m
        ]
        assert apart["table_6_1"][m]["keyframe"]["normal"]["mean"] == pytest.approx(
            np.mean(accs)
        )
        assert mixed["apart"] == {}
    assert apart["apart_kinds"] == list(APART_KINDS) and mixed["apart_kinds"] == []
    table = (root / "apart" / "table.txt").read_text()
    assert "pushed_box (apart)" in table and "Apart: pca keyframe close" in table
    rows = (root / "apart" / "per_kind.csv").read_text().splitlines()
    assert sum(",pushed_box,apart," in row for row in rows) == 2
    md = (root / "apart" / "per_kind.md").read_text()
    assert "| box1_close_keyframe | box1 | close | keyframe | pca | pushed_box" in md


def test_apart_kinds_are_part_of_the_stored_settings(kind_runs, kind_data, tmp_path):
    """Records computed with other apart kinds are refused, naming the option;
    records stored before the option existed read as no apart kinds."""
    root, _, mixed = kind_runs
    out = tmp_path / "out"
    shutil.copytree(root / "mixed", out)
    with pytest.raises(ValueError, match=r"differing in \['apart_kinds'\]"):
        _monitoring(kind_data, out=out, **KIND_RUN)
    recs = _lines(out / RESULTS_FILE)
    for r in recs:
        del r["settings"]["apart_kinds"]
        for f in ("per_kind", "apart", "near_miss_kinds", "apart_ids"):
            del r[f]
    (out / RESULTS_FILE).write_text("".join(json.dumps(r) + "\n" for r in recs))
    s = _monitoring(kind_data, out=out, apart_kinds=(), **KIND_RUN)
    assert s["run"]["computed"] == 0 and s["run"]["skipped"] == 6
    assert s["table_6_1"] == mixed["table_6_1"]
    assert s["per_task"]["box1_close_keyframe"]["pca"]["per_kind"] is None
    assert "Per near-miss kind" not in (out / "table.txt").read_text()
    with pytest.raises(ValueError, match=r"differing in \['apart_kinds'\]"):
        _monitoring(kind_data, out=out, **KIND_RUN)


def test_cli_apart_kinds(kind_runs, kind_data, tmp_path, capsys):
    root, _, mixed = kind_runs
    out = tmp_path / "cli"
    shutil.copytree(root / "mixed", out)
    argv = [
        "experiment", "monitoring", "--data", str(kind_data), "--out", str(out),
        "--methods", "pca", "--seeds", "3", "--epochs", "20", "--eval-every", "10",
        "--hmm-restarts", "1", "--json", "--no-plots",
    ]  # fmt: skip
    assert main([*argv, "--apart-kinds", ""]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["run"]["skipped"] == 3 and printed["apart_kinds"] == []
    assert printed["table_6_1"]["pca"] == _untested(mixed["table_6_1"]["pca"])
    assert MonitoringSettings().apart_kinds == (
        "close/pushed_box",
        "dragged",
        "shoved",
    )
    assert MonitoringSettings(apart_kinds="a, b").apart_kinds == ("a", "b")
    with pytest.raises(ValueError):
        MonitoringSettings(apart_kinds=("a", "a"))
    # The transfer experiment is not changed by the option.
    from lfd_drake.experiments.settings import TransferSettings

    assert "apart_kinds" not in TransferSettings().to_dict()


def test_apart_entries_name_a_kind_of_one_skill_or_of_every_skill():
    from lfd_drake.experiments.monitoring_kinds import is_apart, partition_near_misses

    # The default: close's pushed_box (lid shut, box slid) and the drawer's cabinet
    # moves are apart; open's pushed_box (the lid barely lifts) stays in the mix.
    assert is_apart("pushed_box", "close", APART_KINDS)
    assert not is_apart("pushed_box", "open", APART_KINDS)
    assert is_apart("dragged", "open", APART_KINDS)
    assert is_apart("shoved", "close", APART_KINDS)
    assert not is_apart("slipped", "close", APART_KINDS)
    kinds = ["slipped", "pushed_box", "ajar", "pushed_box"]
    assert partition_near_misses(kinds, APART_KINDS, "open") == ([0, 1, 2, 3], [])
    assert partition_near_misses(kinds, APART_KINDS, "close") == ([0, 2], [1, 3])
    assert partition_near_misses(kinds, ("pushed_box",), "open") == ([0, 2], [1, 3])


def test_table_6_1_has_the_paired_t_test_against_the_first_method():
    from scipy import stats

    from lfd_drake.experiments.monitoring_report import summarize_results

    rng = np.random.default_rng(0)
    tasks = [
        {"task": t, "mode": "keyframe"} for t in ("a_open_keyframe", "b_open_keyframe")
    ]
    acc = {
        (t["task"], m, s): float(rng.uniform(0.7, 1.0))
        for t in tasks
        for m in ("ours", "pca")
        for s in range(5)
    }
    records = [
        {"task": t, "method": m, "seed": s, "accuracy": a, "optimal_accuracy": a}
        for (t, m, s), a in acc.items()
    ]
    # A seed with one task only is left out of the test (and a failed job).
    records.append(
        {
            "task": "a_open_keyframe",
            "method": "pca",
            "seed": 9,
            "accuracy": 0.1,
            "optimal_accuracy": 0.1,
        }
    )
    records.append(
        {"task": "b_open_keyframe", "method": "pca", "seed": 3, "error": "boom"}
    )
    summary = summarize_results(records, tasks, ["ours", "pca"], [0, 1, 2, 3, 4, 9])
    cell = summary["table_6_1"]["pca"]["keyframe"]["normal"]
    per_seed = {
        m: [np.mean([acc[(t["task"], m, s)] for t in tasks]) for s in range(5)]
        for m in ("ours", "pca")
    }
    expected = stats.ttest_rel(per_seed["ours"], per_seed["pca"]).pvalue
    assert cell["p"] == pytest.approx(expected, rel=1e-12)
    assert "p" not in summary["table_6_1"]["ours"]["keyframe"]["normal"]
    assert f"(p {expected:.2g})" in format_tables(summary)
