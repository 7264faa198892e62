"""The RL experiment runner (``lfd-drake experiment rl``) end to end, at the smallest
size that still runs real rollouts: 2 recorded positives, 2 imperfect demos, a PCA
goal model, one episode of 2 rollouts (4 executions with the greedy ones), keyframe
mode (its rollouts render only at the keyframes)."""

from __future__ import annotations

import dataclasses as dc
import json

import numpy as np
import pytest

from lfd_drake.experiments import reinforcement as rx
from lfd_drake.experiments import reinforcement_report as report
from lfd_drake.experiments.settings import (
    RlRun,
    RlSettings,
    upgrade_rl_settings,
    upgrade_stored_settings,
)

pytestmark = pytest.mark.slow

#: Open success: the lid ends above this [rad] (README).
OPEN_RAD = 1.5
TINY = RlSettings(
    mode="keyframe",
    positives=2,
    teachers=2,
    imperfect_demos=2,
    hmm_restarts=1,
    n_episodes=1,
    n_rollouts=2,
    n_elites=2,
    html=False,
)
PNG = b"\x89PNG\r\n\x1a\n"


def _run(out, settings: RlSettings = TINY) -> dict:
    return rx.run_rl_experiment(
        settings, RlRun(out=str(out), methods="pca", runs=1), progress=False
    )


@pytest.fixture(scope="module")
def rl_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rl") / "out"
    return out, _run(out)


def _records(out) -> list[dict]:
    return [json.loads(x) for x in (out / rx.RESULTS_FILE).read_text().splitlines()]


def test_one_run_records_physics_consistent_executions(rl_run):
    out, summary = rl_run
    assert summary["errors"] == [] and summary["task"] == "box1_open_keyframe"
    assert summary["data"]["n_positives"] == 2
    assert len(summary["data"]["imperfect_success"]) == 2
    (rec,) = _records(out)
    assert (rec["method"], rec["seed"], rec["error"]) == ("pca", 0, None)
    assert rec["settings"] == json.loads(json.dumps(summary["settings"]))
    # Every execution of the run: greedy before RL and after its one episode, and
    # the episode's rollouts.
    state = json.loads((out / "runs" / "pca_s0" / "rl_state.json").read_text())
    greedy, episodes = state["checkpoints"], state["episodes"]
    assert [len(g) for g in greedy] == [TINY.n_greedy] * (TINY.n_episodes + 1)
    assert [len(e) for e in episodes] == [TINY.n_rollouts] * TINY.n_episodes
    every = [r for rs in greedy + episodes for r in rs]
    for r in every:
        assert not r.get("failed"), r
        # Success is by physics and the documented thresholds.
        assert r["success"] == (
            r["final_opening"] > OPEN_RAD and r["displacement"] < 0.02
        )
        assert r["monitor_correct"] == (r["monitor_success"] == r["success"])
        assert np.isfinite(r["return"]) and r["return"] >= 0.0
    # The record's curves are the per-checkpoint / per-episode means.
    for key, field, groups in (
        ("greedy_success", "success", greedy),
        ("greedy_return", "return", greedy),
        ("greedy_final_opening", "final_opening", greedy),
        ("rollout_success", "success", episodes),
        ("rollout_return", "return", episodes),
    ):
        want = [np.mean([r[field] for r in rs]) for rs in groups]
        assert rec[key] == pytest.approx(want, abs=1e-12), key
    assert (rec["initial_success"], rec["final_success"]) == (
        rec["greedy_success"][0],
        rec["greedy_success"][-1],
    )
    assert rec["monitoring_accuracy_during_rl"] == pytest.approx(
        np.mean([r["monitor_correct"] for r in every])
    )
    # The goal model on disk carries its task and MRP values (a return study can
    # score with it: keyframe-returns --goal-model).
    index = json.loads(
        (out / "runs" / "pca_s0" / "goal_model" / "goal_model.json").read_text()
    )
    assert index["task"] == "box1_open_keyframe"
    assert index["values"] == pytest.approx(rec["goal_model"]["values"])
    # The greedy executions' ground-truth lid traces end where the lid came to rest.
    for trace, (r,) in zip(rec["greedy_lid_angle"], greedy, strict=True):
        assert len(trace["t"]) == len(trace["angle"]) > 10
        assert trace["angle"][-1] == pytest.approx(r["final_opening"], abs=0.05)


def test_summary_table_and_figures_are_the_records_statistics(rl_run):
    out, summary = rl_run
    (rec,) = _records(out)
    s = summary["methods"]["pca"]
    # One run: the mean is the run, the spread zero.
    assert s["n_runs"] == 1 and s["seeds"] == [0]
    assert s["greedy_success_mean"] == [float(x) for x in rec["greedy_success"]]
    assert s["greedy_success_std"] == [0.0] * (TINY.n_episodes + 1)
    assert s["greedy_return_mean"] == pytest.approx(rec["greedy_return"])
    assert s["initial_success"]["mean"] == float(rec["initial_success"])
    assert s["final_success"]["mean"] == float(rec["final_success"])
    written = json.loads((out / rx.SUMMARY_FILE).read_text())
    assert written["methods"] == json.loads(json.dumps(summary["methods"]))
    table = (out / rx.TABLE_FILE).read_text()
    assert table == report.format_table(summary["methods"])
    row = next(line for line in table.splitlines() if line.startswith("pca"))
    curve = " ".join(f"{float(x):.2f}±0.00" for x in rec["greedy_success"])
    assert curve in row
    for name in (rx.FIG_SUCCESS, rx.FIG_MONITORING):
        assert (out / name).read_bytes()[:8] == PNG
    assert summary["figures"] == [
        str(out / rx.FIG_SUCCESS),
        str(out / rx.FIG_MONITORING),
    ]


def test_lid_angle_plot_of_a_real_record(rl_run, tmp_path):
    out, _ = rl_run
    (rec,) = _records(out)
    assert report.plot_lid_angles(rec, tmp_path / "lid.png", "box1_open_keyframe")
    assert (tmp_path / "lid.png").read_bytes()[:8] == PNG
    # No traces (e.g. a run resumed from an older state): no figure.
    bare = {**rec, "greedy_lid_angle": [None] * len(rec["greedy_success"])}
    assert not report.plot_lid_angles(bare, tmp_path / "none.png", "x")
    assert not (tmp_path / "none.png").exists()


def test_rerun_skips_the_finished_run(rl_run):
    out, summary = rl_run
    before = (out / rx.RESULTS_FILE).read_text()
    again = _run(out)
    assert (out / rx.RESULTS_FILE).read_text() == before
    assert again["errors"] == []
    assert again["methods"] == summary["methods"]


def test_runs_stored_before_the_hinge_option_count_as_literal():
    # A run's stored settings from before ``contrastive_margin`` existed were
    # computed with eq. 4.2's literal margin: reused under ``literal``, refused
    # under today's default.
    literal = dc.asdict(RlSettings(mode="keyframe", contrastive_margin="literal"))
    old = {k: v for k, v in literal.items() if k != "contrastive_margin"}
    assert upgrade_stored_settings(old) == literal
    assert upgrade_stored_settings(old) != dc.asdict(RlSettings(mode="keyframe"))
    assert RlSettings().goal_model().contrastive_margin == "relative"
    assert (
        RlSettings(contrastive_margin="literal").goal_model().contrastive_margin
        == "literal"
    )


def test_runs_stored_before_the_dwell_option_read_keyframes_mid_motion():
    # Stored before ``keyframe_dwell`` existed: computed without a rest, reused
    # under --keyframe-dwell 0 only.
    mid = dc.asdict(RlSettings(mode="keyframe", keyframe_dwell=0.0))
    old = {k: v for k, v in mid.items() if k != "keyframe_dwell"}
    assert upgrade_rl_settings(old) == mid
    assert upgrade_rl_settings(old) != dc.asdict(RlSettings(mode="keyframe"))
    assert RlSettings().keyframe_dwell == 0.5
    assert RlSettings().keyframe_return == "last"


def test_runs_stored_before_the_settled_frame_read_none():
    # Stored before ``keyframe_settled_frame`` existed (the runs of the mean
    # return): no frame after the settle period, reused under --no-settled-frame.
    before = dc.asdict(
        RlSettings(
            mode="keyframe", keyframe_return="mean", keyframe_settled_frame=False
        )
    )
    old = {k: v for k, v in before.items() if k != "keyframe_settled_frame"}
    assert upgrade_rl_settings(old) == before
    assert upgrade_rl_settings(old) != dc.asdict(
        RlSettings(mode="keyframe", keyframe_return="mean")
    )
    assert RlSettings().keyframe_settled_frame is True


def test_rl_on_stored_data_needs_the_pcae_that_made_its_features(tmp_path, monkeypatch):
    from lfd_drake.data.format import Demonstration
    from lfd_drake.data.store import DemoSet
    from lfd_drake.experiments.reinforcement import check_same_pcae
    from lfd_drake.perception.systems import PCAE_ENV, PcaeIdentity

    T = 2
    demo = Demonstration(
        object="box1",
        skill="open",
        mode="keyframe",
        label="positive",
        teacher="careful",
        teacher_seed=0,
        demo_index=0,
        final_opening=1.6,
        max_opening=1.6,
        object_displacement=0.0,
        success=True,
        label_agrees=True,
        scenario_yaml="{}",
        params={"pcae": PcaeIdentity("task")},
        time=np.arange(T, dtype=float),
        q=np.zeros((T, 9)),
        X_WE=np.tile(np.eye(4), (T, 1, 1)),
        X_WO=np.tile(np.eye(4), (T, 1, 1)),
        action=np.tile([0.0, 0, 0, 1, 0, 0, 0], (T, 1)),
        features=np.zeros((T, 128), np.float32),
        no_observation=np.zeros(T, bool),
    )
    DemoSet.in_dir(tmp_path, "box1", "open", "keyframe").append(demo)
    settings = RlSettings(mode="keyframe")
    monkeypatch.delenv(PCAE_ENV, raising=False)
    # The default (generic) PCAE would perceive: the task features are refused ...
    with pytest.raises(
        ValueError, match=r"PCAE 'task'.*'generic'.*LFD_DRAKE_PCAE=task"
    ):
        check_same_pcae(tmp_path, settings)
    # ... and accepted when the rollouts perceive with the task weights too.
    monkeypatch.setenv(PCAE_ENV, "task")
    check_same_pcae(tmp_path, settings)


def test_return_auc_is_the_runs_executions_ranking(rl_run):
    from lfd_drake.learning.reward import ranking_auc

    out, summary = rl_run
    (rec,) = _records(out)
    state = json.loads((out / "runs" / "pca_s0" / "rl_state.json").read_text())
    every = [r for rs in state["checkpoints"] + state["episodes"] for r in rs]
    want = ranking_auc([r["success"] for r in every], [r["return"] for r in every])
    assert rec["return_auc"] == want
    n = 0 if want is None else 1
    assert summary["methods"]["pca"]["return_auc"]["n"] == n
    # A record stored before the field gets it from its run's state.
    old = {k: v for k, v in rec.items() if k != "return_auc"}
    assert rx._with_return_auc(old, out / "runs" / "pca_s0")["return_auc"] == want


def test_initial_policy_check_executes_the_imperfect_model(rl_run, tmp_path):
    """The initial-policy check: the imperfect teacher's demos, the greedy
    execution and the draws, their success by physics; --sweep moves the sweep."""
    from lfd_drake.experiments.initial_policy import (
        check_initial_policy,
        format_initial_policy,
    )

    out, _ = rl_run
    s = check_initial_policy(
        TINY, out / "demos", tmp_path / "a", draws=1, progress=False
    )
    assert s["sweep_to"] == [1.42, 1.50] and s["exploration_scale"] == 2.0
    assert len(s["demos"]) == 2 and len(s["draws"]) == 1
    for r in [s["greedy"], *s["draws"]]:
        assert r["success"] == (r["final_opening"] > OPEN_RAD)
        assert r["max_opening"] >= r["final_opening"] >= r["min_opening"]
    # The default sweep stops short of tipping the lid: every demo falls shut.
    assert s["demo_success"] == 0
    assert all(d["final_opening"] < 0.3 for d in s["demos"])
    stored = json.loads((tmp_path / "a" / "initial_policy.json").read_text())
    assert stored["draws"] == s["draws"]
    assert "demos 0 / 2 succeed" in format_initial_policy(s)
    with pytest.raises(FileExistsError, match="initial_policy.json"):
        check_initial_policy(TINY, out / "demos", tmp_path / "a", draws=1)
    # Past vertical the lid falls open: the demos succeed.
    far = check_initial_policy(
        TINY,
        out / "demos",
        tmp_path / "b",
        draws=1,
        sweep_to=(1.85, 1.9),
        progress=False,
    )
    assert far["sweep_to"] == [1.85, 1.9] and far["demo_success"] == 2


def test_initial_policy_sweep_option_is_checked():
    from lfd_drake.experiments.settings import InitialPolicyRun

    assert InitialPolicyRun(out="o", data="d", sweep="1.6,1.7").sweep_to() == (1.6, 1.7)
    assert InitialPolicyRun(out="o", data="d").sweep_to() is None
    with pytest.raises(ValueError, match="--sweep: not two"):
        InitialPolicyRun(out="o", data="d", sweep="1.6").sweep_to()
    with pytest.raises(ValueError, match="--sweep: LO 1.8 is above HI 1.7"):
        InitialPolicyRun(out="o", data="d", sweep="1.8,1.7").sweep_to()
