"""The RL rollout loop in Drake (lfd_drake.rl): real station, perception, PCAE,
goal HMM, PI2-ES-Cov; small sizes (2 demos, 1 episode of 2 rollouts)."""

from __future__ import annotations

import dataclasses as dc
import json
import pickle

import numpy as np
import pytest
import torch

from lfd_drake import rl
from lfd_drake.learning.policy_search import PI2ESCov, from_json
from lfd_drake.learning.reward import episode_return, forward_beliefs

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scenario():
    from lfd_drake.resources import scenario_file
    from lfd_drake.sim.scenario import LoadScenario

    return LoadScenario(
        filename=scenario_file("box1"),
        data="cameras: {camera: {rgb: false}}",
    )


def _two_demo_models(scenario, mode: str, *, seed: int, style: str, **action_options):
    """Two perceived box1-open demos of a teacher style, a PCA goal model on them
    and the mode's action model: ``(demos, rep, hmm, values, model)``."""
    from lfd_drake.demos.styles import TEACHER_STYLES

    torch.set_num_threads(1)
    demos = rl.RecordActionDemos(
        scenario,
        "box1",
        "open",
        mode,
        2,
        seed=seed,
        style=TEACHER_STYLES[style],
        progress=False,
    )
    positives = [(d.features, d.actions) for d in demos]
    rep, hmm, values, _ = rl.TrainGoalModel(
        "pca", mode, positives, seed=0, hmm_restarts=1
    )
    model = rl.FitActionModel(demos, mode, "open", **action_options)
    return demos, rep, hmm, values, model


@pytest.fixture(scope="module")
def learned(scenario):
    """Two perceived demos of the quick teacher; PCA goal model; DMP on them."""
    demos, rep, hmm, values, model = _two_demo_models(
        scenario, "continuous", seed=3, style="quick", n_bases=10
    )
    rollouts = rl.RolloutDiagram(scenario, "box1", "open", model, rep, hmm, values)
    return {
        "demos": demos,
        "rep": rep,
        "hmm": hmm,
        "values": values,
        "model": model,
        "rollouts": rollouts,
    }


def test_action_demos_and_models(learned):
    demos, model = learned["demos"], learned["model"]
    assert len(demos) == 2
    for d in demos:
        assert d.actions.shape[1] == 7 and d.features.shape == (len(d.time), 128)
        np.testing.assert_allclose(np.linalg.norm(d.actions[:, 3:], axis=1), 1, 1e-6)
        assert d.time[0] == 0.0 and 3.0 < d.time[-1] < 10.0
    assert model.initial_params().shape == (10, 6)
    C = model.exploration_covariances()
    assert C.shape == (10, 6, 6)
    assert np.all(np.linalg.eigvalsh(C) > 0)
    assert model.duration == pytest.approx(np.mean([d.time[-1] for d in demos]))


def test_one_episode_in_drake_and_resume(learned, tmp_path):
    rollouts = learned["rollouts"]
    calls = []
    run = rollouts.Rollout

    def counted(*args, **kwargs):
        calls.append(1)
        return run(*args, **kwargs)

    rollouts.Rollout = counted
    try:
        cfg = rl.RlConfig(n_episodes=1, n_rollouts=2, n_elites=2, html=False, seed=0)
        report = rl.RunPolicySearch(
            rollouts, cfg, tmp_path, progress=False, record_frames=True
        )
        assert len(calls) == 1 + 2 + 1  # greedy, 2 rollouts, greedy
        hmm, V = learned["hmm"], learned["values"].values_
        execs = [r for rs in report["checkpoints"] + report["episodes"] for r in rs]
        assert len(execs) == 4
        for rec in execs:
            f = rec["frames"]
            ok = np.asarray(f["valid"], dtype=bool)
            Z = np.asarray(f["latent"])
            # Online HmmReward return == offline POMRP on the same frames.
            X = np.where(ok[:, None], Z, np.nan)
            offline = episode_return(forward_beliefs(hmm.hmm_, X, observed=ok), V)
            assert rec["return"] == pytest.approx(offline, rel=1e-9, abs=1e-9)
            assert rec["return"] == pytest.approx(sum(f["rewards"]), abs=1e-9)
            # Every camera frame of the run was processed by the monitor.
            assert rec["n_frames"] == len(ok) and rec["n_observed"] == ok.sum()
            assert rec["n_frames"] >= int(rec["sim_seconds"] / 0.1)
            assert 0.0 < rec["return"] <= rec["n_frames"] + 1e-9
            assert rec["perceived"]
            assert rec["monitor_correct"] == (rec["monitor_success"] == rec["success"])
        assert len(report["greedy_success"]) == 2
        assert set(report["greedy_success"]) <= {0.0, 1.0}
        acc = report["monitoring_accuracy_during_rl"]
        assert acc == pytest.approx(np.mean([r["monitor_correct"] for r in execs]))
        # Greedy executions: same object pose, so the same perceived X_WO.
        returns = [r["return"] for r in report["episodes"][0]]
        assert report["search_history"][0]["returns"] == pytest.approx(returns)
        replays = sorted(p.name for p in (tmp_path / "replays").glob("*.npz"))
        assert replays == ["greedy_ep00_0.npz", "greedy_ep01_0.npz"]

        # The state file resumes: nothing is re-run, the report is the same.
        state = json.loads((tmp_path / rl.STATE_FILE).read_text())
        assert len(state["episodes"]) == 1
        again = rl.RunPolicySearch(rollouts, cfg, tmp_path, progress=False)
        assert len(calls) == 4
        assert again["greedy_return"] == report["greedy_return"]
        # The saved search continues bit-identically.
        saved = learned["model"].MakeSearch(cfg.search_config(), 0)
        saved.load_state_dict(from_json(state["search"]))
        fresh = learned["model"].MakeSearch(cfg.search_config(), 0)
        thetas = fresh.ask()
        fresh.tell(thetas, np.asarray(returns))
        np.testing.assert_array_equal(saved.mean_, fresh.mean_)
        np.testing.assert_array_equal(saved.ask()[0], fresh.ask()[0])
        np.testing.assert_allclose(thetas[0], report_thetas(state)[0])
        # Another config is refused rather than mixed in.
        with pytest.raises(ValueError, match="config"):
            rl.RunPolicySearch(
                rollouts, dc.replace(cfg, n_rollouts=3), tmp_path, progress=False
            )
    finally:
        rollouts.Rollout = run


class _OneBadTheta(PI2ESCov):
    """A search whose rollout ``bad`` of each episode gets parameters of the
    wrong shape (the DMP source raises on them); told the real ones."""

    bad = 1

    def ask(self):
        self._asked = super().ask()
        thetas = [np.array(t) for t in self._asked]
        thetas[self.bad] = thetas[self.bad][:-1]
        return thetas

    def tell(self, thetas, returns):
        return super().tell(self._asked, returns)


@pytest.fixture(scope="module")
def short(learned, scenario):
    """The fixture's models on 1.5 s paths (0.6 s settling): cheap rollouts."""
    return rl.RolloutDiagram(
        scenario,
        "box1",
        "open",
        dc.replace(learned["model"], duration=1.5),
        learned["rep"],
        learned["hmm"],
        learned["values"],
        settle=0.6,
        record_period=None,
    )


def test_parallel_rollouts_match_serial_and_failures_are_recorded(short):
    """Same seeds -> identical executions serially and with 2 local workers
    (rebuilt from the spec); a rollout that raises is recorded with its error
    and seed, gets its episode's worst return, and the search goes on."""
    model = short.action_model
    cfg = rl.RlConfig(n_episodes=1, n_rollouts=3, n_elites=3, html=False, seed=4)

    def run(**backend):
        search = _OneBadTheta(
            model.initial_params(),
            model.exploration_covariances(),
            cfg.search_config(),
            4,
        )
        with pytest.warns(RuntimeWarning, match=r"rollout_ep01_1 \(seed \[4, 1, 1\]\)"):
            return rl.RunPolicySearch(
                short, cfg, None, search=search, progress=False, **backend
            )

    serial = run()
    parallel = run(backend="local", workers=2)

    def strip(report):
        return [
            {k: v for k, v in r.items() if k != "wall_seconds"}
            for rs in report["checkpoints"] + report["episodes"]
            for r in rs
        ]

    assert strip(serial) == strip(parallel)
    assert serial["search_history"] == parallel["search_history"]
    ok0, bad, ok2 = serial["episodes"][0]
    assert bad["failed"] and bad["seed"] == [4, 1, 1]
    assert "ValueError" in bad["error"] and "reshape" in bad["error"]
    assert bad["return"] == min(ok0["return"], ok2["return"])
    assert not bad["success"] and bad["monitor_correct"] is None
    assert [f["name"] for f in serial["failed"]] == ["rollout_ep01_1"]
    assert serial["search_history"][0]["returns"] == pytest.approx(
        [ok0["return"], bad["return"], ok2["return"]]
    )
    # The episode went on: the greedy checkpoint after it ran.
    assert len(serial["checkpoints"]) == 2
    assert "failed" not in serial["checkpoints"][1][0]
    # A worker's copy of the spec keeps the key its built diagram is cached under.
    copy = pickle.loads(pickle.dumps(short.spec))
    assert copy.key() == short.spec.key()
    assert pickle.loads(pickle.dumps(copy)).key() == short.spec.key()
    good = [r for r in strip(serial) if not r.get("failed")]
    assert serial["monitoring_accuracy_during_rl"] == pytest.approx(
        np.mean([r["monitor_correct"] for r in good])
    )


def report_thetas(state: dict) -> np.ndarray:
    return np.asarray(from_json(state["search"])["pool_thetas"])


def test_search_state_file_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    s = PI2ESCov(rng.normal(size=(4, 3)), 0.1, seed=5)
    s.tell(s.ask(), rng.normal(size=6))
    s.save(tmp_path / "s.json")
    t = PI2ESCov.load(tmp_path / "s.json")
    np.testing.assert_array_equal(s.ask()[2], t.ask()[2])
    assert t.n_updates_ == 1


def test_experiment_rl_is_registered_and_parses():
    from lfd_drake.cli import build_parser
    from lfd_drake.cli.rl_commands import rl_settings
    from lfd_drake.experiments.reinforcement_report import format_table, summarize
    from lfd_drake.experiments.settings import RlSettings
    from lfd_drake.resources import ResourceError, scenario_file

    args = build_parser().parse_args(
        [
            "experiment",
            "rl",
            "--skill",
            "close",
            "--mode",
            "keyframe",
            "--methods",
            "ours,pca",
            "--runs",
            "2",
            "--out",
            "/tmp/x",
            "--json",
            "--quick",
            "--episodes",
            "3",
        ]
    )
    s = rl_settings(args)
    assert (s.skill, s.mode, s.n_episodes, s.n_rollouts) == ("close", "keyframe", 3, 5)
    assert s == RlSettings.quick(skill="close", mode="keyframe", n_episodes=3)
    # Keyframe --quick keeps the full goal model and the 5 imperfect demos;
    # continuous --quick does not.
    assert (s.positives, s.epochs, s.imperfect_demos) == (8, 400, 5)
    q = RlSettings.quick()
    assert (q.positives, q.epochs, q.imperfect_demos) == (3, 40, 3)
    # Keyframe returns: the last reward, with a frame after the settle period.
    assert (s.keyframe_return, s.keyframe_settled_frame) == ("last", True)
    assert (
        rl_settings(
            build_parser().parse_args(
                [
                    "experiment",
                    "rl",
                    "--mode",
                    "keyframe",
                    "--methods",
                    "ours",
                    "--out",
                    "/tmp/x",
                    "--no-settled-frame",
                    "--keyframe-return",
                    "mean",
                ]
            )  # fmt: skip
        ).keyframe_settled_frame
        is False
    )
    assert RlSettings().n_episodes == 5 and RlSettings().n_rollouts == 6
    scales = {
        (m, k): RlSettings(mode=m, skill=k).exploration_scale
        for m in ("continuous", "keyframe")
        for k in ("open", "close")
    }
    assert scales == {
        ("continuous", "open"): 2.0,
        ("continuous", "close"): 2.0,
        ("keyframe", "open"): 2.0,
        ("keyframe", "close"): 8.0,
    }
    assert RlSettings(mode="keyframe", exploration_scale=3.0).exploration_scale == 3
    # --scenario: a packaged name or a file, both as the packaged file's path.
    packaged = str(scenario_file("box1_fast"))
    for given in ("box1_fast", packaged):
        argv = ["experiment", "rl", "--out", "/tmp/x", "--scenario", given]
        assert rl_settings(build_parser().parse_args(argv)).scenario_file == packaged
    bad = ["experiment", "rl", "--out", "/tmp/x", "--scenario", "box9"]
    with pytest.raises(ResourceError, match="box9.*known: .*box1"):
        rl_settings(build_parser().parse_args(bad))
    recs = [
        {
            "method": "ours",
            "seed": k,
            "greedy_success": g,
            "greedy_return": [1, 2],
            "initial_success": g[0],
            "final_success": g[-1],
            "monitoring_accuracy_during_rl": a,
            "seconds": 1.0,
        }
        for k, (g, a) in enumerate([([0.0, 1.0], 0.5), ([0.0, 0.0], 1.0)])
    ]
    out = summarize(recs, ["ours", "pca"])
    assert out["ours"]["greedy_success_mean"] == [0.0, 0.5]
    assert out["ours"]["greedy_success_std"] == [0.0, 0.5]
    assert out["ours"]["monitoring_accuracy_during_rl"]["mean"] == 0.75
    assert out["pca"] == {"n_runs": 0}
    assert "0.50±0.50" in format_table(out)
    # Figure 7.6 is over the greedy executions; records without it give n = 0.
    assert out["ours"]["greedy_monitoring_accuracy"]["n"] == 0
    recs[0]["greedy_monitoring_accuracy"] = 0.25
    assert summarize(recs, ["ours"])["ours"]["greedy_monitoring_accuracy"] == {
        "mean": 0.25,
        "std": 0.0,
        "n": 1,
    }


def test_rl_panels_settings_and_figures(tmp_path):
    """--objects / --skills: one experiment per (object, skill), each with its
    object's scenario unless another was given; the panel figures draw."""
    from lfd_drake.cli import build_parser
    from lfd_drake.cli.options import from_args
    from lfd_drake.experiments.reinforcement_report import (
        plot_monitoring_panels,
        plot_success_panels,
        summarize,
    )
    from lfd_drake.experiments.settings import RlRun, RlSettings
    from lfd_drake.resources import scenario_file

    argv = ["experiment", "rl", "--out", str(tmp_path), "--objects", "box1,box2"]
    run = from_args(RlRun, build_parser().parse_args([*argv, "--skills", "close"]))
    s = RlSettings(mode="keyframe")
    assert run.panels(s) == [("box1", "close"), ("box2", "close")]
    assert RlRun(out="x").panels(s) == []
    assert RlRun(out="x", skills="close,open").panels(s) == [
        ("box1", "close"),
        ("box1", "open"),
    ]
    with pytest.raises(ValueError, match="--skills: 'pour'"):
        RlRun(out="x", skills="pour").panels(s)
    b2 = s.with_task("box2", "close")
    assert (b2.task, b2.scenario_file) == (
        "box2_close_keyframe",
        str(scenario_file("box2")),
    )
    fast = dc.replace(s, scenario_file=str(scenario_file("box1_fast")))
    assert fast.with_task("box2", "open").scenario_file == fast.scenario_file
    rec = {
        "method": "ours",
        "seed": 0,
        "greedy_success": [0.0, 1.0],
        "greedy_return": [1.0, 2.0],
        "initial_success": 0.0,
        "final_success": 1.0,
        "monitoring_accuracy_during_rl": 0.9,
        "greedy_monitoring_accuracy": 1.0,
        "seconds": 1.0,
    }
    panels = {t: summarize([rec], ["ours", "pca"]) for t in ("box1", "box2")}
    from lfd_drake.cli.rl_commands import format_rl_summary

    one = format_rl_summary({"task": "box1", "methods": panels["box1"]})
    both = format_rl_summary({"panels": {t: {"methods": m} for t, m in panels.items()}})
    assert one.startswith("box1\nmethod") and "0.00±0.00 1.00±0.00" in one
    assert both.count("\nmethod") == 2 and "\nbox2\n" in both
    plot_success_panels(panels, tmp_path / "s.png")
    plot_monitoring_panels(panels, tmp_path / "m.png")
    import matplotlib.image as mpimg

    h, w = mpimg.imread(tmp_path / "s.png").shape[:2]
    assert w > 1.8 * h  # two panels side by side
    assert (tmp_path / "m.png").stat().st_size > 1000


def test_early_stop_extrapolates_the_return(short, monkeypatch):
    """With ``early_stop`` a rollout ends 3 certain frames after its path; the
    return is the frames' rewards so far plus the last one for each frame left.
    (Certainty is forced here: the mechanics, not the monitor, are tested.)"""
    monkeypatch.setattr(rl.RolloutDiagram, "_Certain", lambda self, c, thr: True)
    theta = short.action_model.initial_params()
    res = short.Rollout(
        theta, np.random.default_rng([0, 1, 0]), record_frames=True, early_stop=0.9
    )
    path_end = 1.5
    period = short.period
    assert res.stopped_at is not None
    assert path_end <= res.stopped_at <= path_end + 3 * period + 1e-3
    assert res.sim_seconds == res.stopped_at < path_end + 0.6
    rewards = np.asarray(res.frames["rewards"])
    n_full = int(np.floor((path_end + 0.6 - short.offset) / period + 1e-9)) + 1
    assert len(rewards) < n_full
    expected = rewards.sum() + (n_full - len(rewards)) * rewards[-1]
    assert res.ret == pytest.approx(expected, rel=1e-9)
    assert res.record()["stopped_at"] == res.stopped_at
    # Off (the default): the full run, no stop recorded.
    full = short.Rollout(theta, np.random.default_rng([0, 1, 0]))
    assert full.stopped_at is None and "stopped_at" not in full.record()
    assert full.sim_seconds == pytest.approx(path_end + 0.6)


def _hand_keyframe_rewards(goal_hmm, values, Z, valid) -> np.ndarray:
    """r_t = p_t . V with p_t the forward-filtered belief, by hand from the HMM's
    parameters (diagonal Gaussians written out; a frame without an observation
    gets the transition-only prediction)."""
    hmm = goal_hmm.hmm_
    means = np.asarray(hmm.means_)
    var = np.array([np.diag(c) for c in hmm.covars_])
    V = np.asarray(getattr(values, "values_", values), dtype=float)
    belief = None
    out = []
    for t, (z, ok) in enumerate(zip(Z, valid, strict=True)):
        prior = np.asarray(hmm.startprob_) if t == 0 else belief @ hmm.transmat_
        if ok:
            log_b = -0.5 * (
                np.sum((z - means) ** 2 / var, axis=1)
                + np.sum(np.log(2 * np.pi * var), axis=1)
            )
            post = prior * np.exp(log_b - log_b.max())
            belief = post / post.sum()
        else:
            belief = prior / prior.sum()
        out.append(float(belief @ V))
    return np.asarray(out)


def test_keyframe_returns(scenario):
    """Keyframe mode: the return is the sum (the default), mean or last of the
    keyframes' POMRP rewards, as asked, each against the rewards computed by hand
    from the rollout's latents; an unknown kind is refused before anything is
    built."""
    demos, rep, hmm, values, model = _two_demo_models(
        scenario, "keyframe", seed=5, style="careful"
    )
    args = (scenario, "box1", "open", model, rep, hmm, values)
    with pytest.raises(ValueError, match="keyframe_return"):
        rl.RolloutDiagram(*args, keyframe_return="first")
    theta = model.initial_params()
    for kind in (None, "mean", "last"):
        options = {} if kind is None else {"keyframe_return": kind}
        rollouts = rl.RolloutDiagram(*args, record_period=None, **options)
        res = rollouts.Rollout(theta, np.random.default_rng([0, 0, 0]))
        f = res.frames
        assert len(f["valid"]) == res.n_frames >= 3 and f["valid"].sum() >= 2
        hand = _hand_keyframe_rewards(hmm, values, f["latent"], f["valid"])
        np.testing.assert_allclose(f["rewards"], hand, rtol=1e-9, atol=1e-12)
        want = {
            None: hand.sum(),  # sum_t p_t . V, the thesis's return
            "mean": hand.sum() / len(hand),
            "last": hand[-1],
        }[kind]
        assert res.ret == pytest.approx(want, rel=1e-9, abs=1e-12), kind
    # The three differ on this rollout (so each assert above tells them apart).
    assert len({round(hand.sum(), 6), round(hand.mean(), 6), round(hand[-1], 6)}) == 3


def test_keyframe_dwell_and_settled_frame(scenario):
    """``keyframe_dwell``: the path rests at each generated keyframe and the frame
    is read at the end of the rest (later keyframes shift by the rests before
    them); ``keyframe_final_frame`` adds a frame at the end of the settle period."""
    demos, rep, hmm, values, model = _two_demo_models(
        scenario, "keyframe", seed=5, style="careful"
    )
    args = (scenario, "box1", "open", model, rep, hmm, values)
    theta = model.initial_params()
    plain = rl.RolloutDiagram(*args, record_period=None).Rollout(
        theta, np.random.default_rng([0, 0, 0])
    )
    held = rl.RolloutDiagram(
        *args, record_period=None, keyframe_dwell=0.5, keyframe_final_frame=True
    ).Rollout(theta, np.random.default_rng([0, 0, 0]))
    k = len(plain.frames["time"])
    t_plain, t_held = plain.frames["time"], held.frames["time"]
    assert len(t_held) == k + 1 == held.n_frames
    np.testing.assert_allclose(t_held[:k], t_plain + 0.5 * np.arange(k), atol=1e-9)
    assert held.sim_seconds == pytest.approx(plain.sim_seconds + 0.5 * (k - 1))
    assert t_held[-1] == pytest.approx(held.sim_seconds)
    with pytest.raises(ValueError, match="keyframe_dwell"):
        rl.RolloutDiagram(*args, keyframe_dwell=-1.0)
    # An RL run's rollouts: the settings' return, rest and settled frame.
    from lfd_drake.experiments.reinforcement import rollout_diagram
    from lfd_drake.experiments.settings import RlSettings

    for settings, want in (
        (RlSettings(mode="keyframe"), ("last", 0.5, True)),
        (
            RlSettings(
                mode="keyframe",
                keyframe_return="mean",
                keyframe_dwell=0.0,
                keyframe_settled_frame=False,
            ),
            ("mean", 0.0, False),
        ),
    ):
        run = rollout_diagram(
            settings, model, rep, hmm, values, scenario=scenario, record_period=None
        )
        got = (run.keyframe_return, run.keyframe_dwell, run.keyframe_final_frame)
        assert got == want
