"""The RL experiment of thesis chapter 7 (Figures 7.3 / 7.5 / 7.6) and the pipeline
behind ``scenarios/open_box.py`` / ``close_box.py``.

``lfd-drake experiment rl --skill open --mode continuous --methods ours,pca,umap
--runs N --out OUT [--data DIR] [--quick] [--workers J] [--backend B] [--json]``.

One *run* of one *method* (:func:`run_one`):

1. **Goal model.** The method's representation (ours / PCA / UMAP) and a goal HMM
   are trained on the task's positive demonstrations as in the monitoring
   experiment (:func:`lfd_drake.rl.search.TrainGoalModel`; all positives train, "ours"
   selects its epoch by telling them from their reversals); the MRP values turn
   it into the reward.
2. **Action model.** A DMP (continuous) or keyframe HMM (keyframe) is fitted to
   demonstrations of a deliberately imperfect teacher
   (:func:`lfd_drake.rl.search.ImperfectTeacherStyle`: its sweep stops just short of
   tipping the lid), so the initial greedy execution tends to fail.
3. **Policy search.** :func:`lfd_drake.rl.search.RunPolicySearch` in Drake: greedy
   execution before and after each episode, PI2-ES-Cov on the learned return.

The positives come from ``--data DIR`` (a dataset with the task's set) or are
recorded into ``OUT/demos`` (:mod:`lfd_drake.demos.recorder`, resumable); the imperfect
teacher's demonstrations are recorded once into ``OUT/imperfect_{task}.json`` and
shared by every method and run (so runs differ by the representation's, the
search's and the poses' seeds, all ``seed`` = the run number).

Outputs under ``OUT``: ``runs/{method}_s{seed}/`` (``rl_state.json``, resumable,
and ``replays/``), ``results.jsonl`` (one line per finished run, skipped on a
re-run when the settings match), ``summary.json``, ``table.txt``,
``fig7_success.png`` (greedy success ratio over episodes, mean and a band of one
standard deviation over runs, per method) and ``fig7_6_monitoring.png``
(monitoring accuracy during RL per method).
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.experiments.common import append_line, mean_std, parse_lines, save_figure

__all__ = [
    "RlSettings",
    "prepare_demos",
    "register_rl",
    "rl_main",
    "run_one",
    "run_rl_experiment",
    "skill_scenario_main",
    "summarize",
]

RESULTS_FILE = "results.jsonl"
SUMMARY_FILE = "summary.json"
TABLE_FILE = "table.txt"
FIG_SUCCESS = "fig7_success.png"
FIG_MONITORING = "fig7_6_monitoring.png"


@dc.dataclass(frozen=True)
class RlSettings:
    """Everything a run depends on (stored with each result)."""

    object: str = "box1"
    skill: str = "open"
    mode: str = "continuous"
    scenario_file: str = ""
    #: Positives recorded when no dataset is given (teacher i % teachers).
    positives: int = 8
    teachers: int = 3
    record_seed: int = 0
    #: Demonstrations of the imperfect teacher (the action model's data).
    imperfect_demos: int = 5
    #: The teacher style the imperfect teacher is made from ("": "quick" for
    #: continuous demos, short rollouts; "careful" for keyframe demos, whose
    #: rollouts are cheap and whose reward needs more than quick's 4 keyframes).
    imperfect_base: str = ""
    #: Representation / goal model (monitoring experiment's settings).
    epochs: int = 400
    eval_every: int = 50
    latent_dim: int = 8
    hmm_restarts: int = 3
    #: Action model: DMP bases (None: 20 open / 10 close).
    n_bases: int | None = None
    #: Policy search (lfd_drake.rl.search.RlConfig).
    n_episodes: int = 5
    n_rollouts: int = 6
    n_elites: int = 5
    n_greedy: int = 1
    #: Multiplies the demos' weight covariances (the initial exploration); 2 (std
    #: x 1.41) because a handful of demos of one teacher vary little.
    exploration_scale: float = 2.0
    #: Keyframe mode's return (``lfd_drake.rl.search.KEYFRAME_RETURNS``): the sum of the
    #: keyframes' POMRP rewards (the thesis), their mean, or the last one.
    keyframe_return: str = "sum"
    save_rollouts: bool = False
    html: bool = True

    def __post_init__(self) -> None:
        if self.skill not in ("open", "close"):
            raise ValueError(f"skill must be 'open' or 'close', got {self.skill!r}")
        if self.mode not in ("continuous", "keyframe"):
            raise ValueError(f"mode must be continuous or keyframe, got {self.mode!r}")
        if not self.imperfect_base:
            base = "quick" if self.mode == "continuous" else "careful"
            object.__setattr__(self, "imperfect_base", base)
        if not self.scenario_file:
            from lfd_drake import DIAGRAMS_DIR

            object.__setattr__(
                self,
                "scenario_file",
                str(DIAGRAMS_DIR / f"{self.object}.scenario.yaml"),
            )

    @classmethod
    def quick(cls, **overrides: Any) -> RlSettings:
        """A small version (``--quick``): 3 + 3 demos, 40 epochs, 3 episodes x 5."""
        base: dict[str, Any] = {
            "positives": 3,
            "imperfect_demos": 3,
            "epochs": 40,
            "eval_every": 20,
            "hmm_restarts": 1,
            "n_episodes": 3,
            "n_rollouts": 5,
            "n_elites": 3,
        }
        base.update(overrides)
        return cls(**base)

    @property
    def task(self) -> str:
        return f"{self.object}_{self.skill}_{self.mode}"

    def rl_config(self, seed: int) -> Any:
        from lfd_drake.rl.search import RlConfig

        return RlConfig(
            n_episodes=self.n_episodes,
            n_rollouts=self.n_rollouts,
            n_elites=self.n_elites,
            n_greedy=self.n_greedy,
            exploration_scale=self.exploration_scale,
            save_rollouts=self.save_rollouts,
            html=self.html,
            seed=int(seed),
        )


def _scenario(settings: RlSettings) -> Any:
    from lfd_drake.sim.scenario import LoadScenario

    # No colour images: perception uses depth and labels only.
    return LoadScenario(
        filename=settings.scenario_file, data="cameras: {camera: {rgb: false}}"
    )


# --------------------------------------------------------------------------- data


def prepare_demos(
    out: str | Path,
    settings: RlSettings,
    data: str | Path | None = None,
    *,
    progress: bool = True,
    execution: dict[str, Any] | None = None,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[Any], dict]:
    """The task's positives (``(features, actions)``, observed frames) and the
    imperfect teacher's :class:`~lfd_drake.rl.search.ActionDemo` s; records what is
    missing (module docstring), the positives with ``execution`` (``backend``,
    ``workers``, ``address`` of :func:`lfd_drake.execution.run_jobs`; default
    serial). Returns them and timings."""
    import torch

    from lfd_drake.experiments.monitoring import load_tasks
    from lfd_drake.rl.search import (
        ImperfectTeacherStyle,
        LoadActionDemos,
        RecordActionDemos,
        SaveActionDemos,
    )

    torch.set_num_threads(1)
    out = Path(out)
    info: dict[str, Any] = {}
    t0 = time.perf_counter()
    if data is None:
        from lfd_drake.demos.recorder import MakeJobs, RecordSet

        data = out / "demos"
        jobs = MakeJobs(
            settings.object,
            settings.skill,
            settings.mode,
            settings.positives,
            0,
            min(settings.teachers, settings.positives),
            settings.record_seed,
            scenario_file=settings.scenario_file,
        )
        ex = execution or {}
        rec = RecordSet(
            data,
            jobs,
            n_jobs=int(ex.get("workers", 1)),
            backend=ex.get("backend"),
            address=ex.get("address"),
            progress=progress,
        )
        if rec["failed"]:
            raise RuntimeError(f"recording failed: {rec['failed']}")
    (task,) = load_tasks(data, sets=[settings.task])
    positives = task.positives
    if data == out / "demos":
        positives = positives[: settings.positives]
    info["positives_seconds"] = time.perf_counter() - t0
    info["data"] = str(data)
    info["n_positives"] = len(positives)
    t0 = time.perf_counter()
    path = out / f"imperfect_{settings.task}.json"
    if path.exists():
        imperfect = LoadActionDemos(path)
    else:
        imperfect = RecordActionDemos(
            _scenario(settings),
            settings.object,
            settings.skill,
            settings.mode,
            settings.imperfect_demos,
            settings.record_seed,
            style=ImperfectTeacherStyle(settings.skill, settings.imperfect_base),
            progress=progress,
        )
        SaveActionDemos(path, imperfect)
    info["imperfect_seconds"] = time.perf_counter() - t0
    info["imperfect_success"] = [bool(d.success) for d in imperfect]
    info["imperfect_final_opening"] = [round(d.final_opening, 3) for d in imperfect]
    return positives, imperfect, info


# --------------------------------------------------------------------------- one run


def run_one(
    method: str,
    seed: int,
    settings: RlSettings,
    positives: Sequence[tuple[np.ndarray, np.ndarray]],
    imperfect: Sequence[Any],
    out: str | Path,
    *,
    meshcat: Any = None,
    progress: bool = True,
    rollout_workers: int = 1,
) -> dict[str, Any]:
    """Goal model, action model and policy search of one (method, seed); the RL
    state and replays go to ``out`` (resumed when there). Returns a record.
    ``rollout_workers`` > 1 runs each episode's rollouts in that many local
    processes (the same results, :func:`lfd_drake.rl.search.RunPolicySearch`; inside a
    worker of the runs' own pool they run serially)."""
    import torch

    from lfd_drake.rl.search import (
        FitActionModel,
        RolloutDiagram,
        RunPolicySearch,
        TrainGoalModel,
    )

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rep, hmm, values, info = TrainGoalModel(
        method,
        settings.mode,
        list(positives),
        seed=int(seed),
        epochs=settings.epochs,
        eval_every=settings.eval_every,
        latent_dim=settings.latent_dim,
        hmm_restarts=settings.hmm_restarts,
    )
    train_seconds = time.perf_counter() - t0
    action_model = FitActionModel(
        list(imperfect), settings.mode, settings.skill, n_bases=settings.n_bases
    )
    t1 = time.perf_counter()
    rollouts = RolloutDiagram(
        _scenario(settings),
        settings.object,
        settings.skill,
        action_model,
        rep,
        hmm,
        values,
        meshcat=meshcat,
        keyframe_return=settings.keyframe_return,
    )
    build_seconds = time.perf_counter() - t1
    report = RunPolicySearch(
        rollouts,
        settings.rl_config(seed),
        Path(out),
        progress=progress,
        backend="local" if rollout_workers > 1 else "serial",
        workers=max(1, int(rollout_workers)),
    )
    return {
        "method": method,
        "seed": int(seed),
        "task": settings.task,
        "greedy_success": report["greedy_success"],
        "greedy_return": report["greedy_return"],
        "greedy_final_opening": report["greedy_final_opening"],
        "rollout_success": report["rollout_success"],
        "rollout_return": report["rollout_return"],
        "initial_success": report["greedy_success"][0],
        "final_success": report["greedy_success"][-1],
        "monitoring_accuracy_during_rl": report["monitoring_accuracy_during_rl"],
        "greedy_monitoring_accuracy": report["greedy_monitoring_accuracy"],
        "replays": report["html"] or report["replays"],
        "greedy_lid_angle": [rs[0].get("lid_angle") for rs in report["checkpoints"]],
        "trajectories": report["replays"],
        "goal_model": {k: v for k, v in info.items() if k != "select_history"},
        "train_seconds": train_seconds,
        "build_seconds": build_seconds,
        "rl_seconds": report["seconds"],
        "seconds": time.perf_counter() - t0,
        "settings": dc.asdict(settings),
        "error": None,
    }


def _run_job(
    method: str,
    seed: int,
    settings: RlSettings,
    positives: Any,
    imperfect: Any,
    out: str,
    rollout_workers: int = 1,
) -> dict[str, Any]:
    try:
        return run_one(
            method,
            seed,
            settings,
            positives,
            imperfect,
            out,
            progress=False,
            rollout_workers=rollout_workers,
        )
    except Exception as exc:  # noqa: BLE001 - reported as a failed run
        tb = traceback.format_exc().strip().splitlines()
        return {
            "method": method,
            "seed": int(seed),
            "task": settings.task,
            "settings": dc.asdict(settings),
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": tb[-6:],
        }


# --------------------------------------------------------------------------- summary


def summarize(records: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict:
    """Per method: greedy success ratio per checkpoint (mean / std over runs,
    ``ddof = 0``), initial / final success, monitoring accuracy during RL."""
    out: dict[str, Any] = {}
    for m in methods:
        rs = [r for r in records if r["method"] == m and not r.get("error")]
        if not rs:
            out[m] = {"n_runs": 0}
            continue
        curves = np.asarray([r["greedy_success"] for r in rs], dtype=np.float64)
        out[m] = {
            "n_runs": len(rs),
            "seeds": sorted(int(r["seed"]) for r in rs),
            "greedy_success_mean": curves.mean(axis=0).tolist(),
            "greedy_success_std": curves.std(axis=0).tolist(),
            "greedy_return_mean": np.mean(
                [r["greedy_return"] for r in rs], axis=0
            ).tolist(),
            "initial_success": mean_std([r["initial_success"] for r in rs]),
            "final_success": mean_std([r["final_success"] for r in rs]),
            "monitoring_accuracy_during_rl": mean_std(
                [r["monitoring_accuracy_during_rl"] for r in rs]
            ),
            "seconds": mean_std([r["seconds"] for r in rs]),
        }
    return out


def format_table(summary: dict[str, Any]) -> str:
    """Printed table: per method, success per checkpoint and monitoring accuracy."""
    rows = [
        ["method", "runs", "greedy success per episode (0 = before RL)", "mon. acc"]
    ]
    for m, s in summary.items():
        if not s.get("n_runs"):
            rows.append([m, "0", "-", "-"])
            continue
        curve = " ".join(
            f"{a:.2f}±{b:.2f}"
            for a, b in zip(
                s["greedy_success_mean"], s["greedy_success_std"], strict=True
            )
        )
        acc = s["monitoring_accuracy_during_rl"]
        rows.append(
            [
                m,
                str(s["n_runs"]),
                curve,
                f"{acc['mean']:.2f}±{acc['std']:.2f}" if acc["n"] else "-",
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"


def plot_success(summary: dict[str, Any], path: Path, title: str) -> None:
    """Greedy success ratio over episodes with a +-1 std band per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for m, s in summary.items():
        if not s.get("n_runs"):
            continue
        mu = np.asarray(s["greedy_success_mean"])
        sd = np.asarray(s["greedy_success_std"])
        x = np.arange(mu.size)
        ax.plot(x, mu, marker="o", label=f"{m} (n={s['n_runs']})")
        ax.fill_between(x, np.clip(mu - sd, 0, 1), np.clip(mu + sd, 0, 1), alpha=0.2)
    if names := [s for s in summary.values() if s.get("n_runs")]:
        ax.set_xticks(range(len(names[0]["greedy_success_mean"])))
    ax.set_xlabel("episode (0: before RL)")
    ax.set_ylabel("greedy success ratio")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot_monitoring(summary: dict[str, Any], path: Path, title: str) -> None:
    """Monitoring accuracy during RL per method (mean, std error bar)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [m for m, s in summary.items() if s.get("n_runs")]
    acc = [summary[m]["monitoring_accuracy_during_rl"] for m in names]
    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    ax.bar(
        names,
        [a["mean"] or 0.0 for a in acc],
        yerr=[a["std"] or 0.0 for a in acc],
        capsize=4,
    )
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("monitoring accuracy during RL")
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot_lid_angles(rec: dict[str, Any], path: Path, title: str) -> bool:
    """The lid angle (ground truth) of every greedy execution over time; False
    when the record has none (e.g. a run resumed from an older state)."""
    traces = [(i, t) for i, t in enumerate(rec.get("greedy_lid_angle") or []) if t]
    if not traces:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    cmap = plt.get_cmap("viridis")
    n = max(len(rec["greedy_lid_angle"]) - 1, 1)
    for i, tr in traces:
        ok = rec["greedy_success"][i]
        ax.plot(
            tr["t"],
            tr["angle"],
            color=cmap(i / n),
            label=f"greedy after episode {i} ({'success' if ok else 'fail'})",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("lid angle [rad] (ground truth)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return True


def _camera_view(settings: RlSettings, seed: int, path: Path) -> Path:
    """The camera's view of the scene at the start of an execution."""
    from lfd_drake.rl.search import start_opening
    from lfd_drake.sim.scenario import LoadScenario
    from lfd_drake.tools.render import CaptureCameraImages, SaveCameraFigure

    scenario = LoadScenario(filename=settings.scenario_file)
    images = CaptureCameraImages(
        scenario,
        seed=seed,
        openings={settings.object: start_opening(settings.object, settings.skill)},
    )
    return Path(SaveCameraFigure(images, path, title=f"{settings.object} at the start"))


# --------------------------------------------------------------------------- runs


def run_rl_experiment(
    out: str | Path,
    settings: RlSettings,
    methods: Sequence[str],
    runs: int,
    *,
    data: str | Path | None = None,
    first_seed: int = 0,
    jobs: int = 1,
    progress: bool = True,
    plots: bool = True,
    backend: str | None = None,
    address: str | None = None,
    rollout_workers: int = 1,
) -> dict[str, Any]:
    """All (method, run) pairs; resumable (module docstring). Returns the summary.
    ``rollout_workers``: each run's rollouts in that many local processes
    (:func:`run_one`).

    The runs (and the recording of missing positives) go through
    :func:`lfd_drake.execution.run_jobs`: ``jobs`` workers on ``backend`` (default
    ``local`` if ``jobs`` > 1, ``ray`` with an ``address``, else ``serial``); each
    run is appended to ``results.jsonl`` as it finishes, a run whose worker crashes
    is recorded as failed and the others go on."""
    from lfd_drake.execution import Job, choose_backend, iter_jobs
    from lfd_drake.experiments.monitoring import expand_methods
    from lfd_drake.fileio import atomic_write_text

    methods = expand_methods(list(methods))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    backend = choose_backend(backend, int(jobs), address)
    execution = {"backend": backend, "workers": int(jobs), "address": address}
    positives, imperfect, data_info = prepare_demos(
        out, settings, data, progress=progress, execution=execution
    )
    results = out / RESULTS_FILE
    want = dc.asdict(settings)
    done = {
        (r["method"], int(r["seed"])): r
        for r in parse_lines(results, keys=("method", "seed"))[0]
        if not r.get("error") and r.get("settings") == want
    }
    seeds = list(range(first_seed, first_seed + int(runs)))
    todo = [(m, s) for m in methods for s in seeds if (m, s) not in done]
    work = [
        Job(
            f"{m}_s{s}",
            _run_job,
            dict(
                method=m,
                seed=s,
                settings=settings,
                positives=positives,
                imperfect=imperfect,
                out=str(out / "runs" / f"{m}_s{s}"),
                rollout_workers=int(rollout_workers),
            ),
            seed=s,
        )
        for m, s in todo
    ]
    by_key = {w.key: w for w in work}
    errors = []
    for res in iter_jobs(work, **execution, progress="rl runs" if progress else False):
        if res.ok:
            rec = res.value
        else:  # the worker died (_run_job returns its own errors)
            job = by_key[res.key]
            rec = {
                "method": job.kwargs["method"],
                "seed": int(job.seed),
                "task": settings.task,
                "settings": dc.asdict(settings),
                "error": res.error,
                "traceback": (res.traceback or [])[-6:],
            }
        append_line(results, rec)
        if rec.get("error"):
            errors.append(rec)
        else:
            done[(rec["method"], int(rec["seed"]))] = rec
    records = [done[(m, s)] for m in methods for s in seeds if (m, s) in done]
    per_method = summarize(records, methods)
    summary = {
        "task": settings.task,
        "methods": per_method,
        "settings": want,
        "data": data_info,
        "errors": [
            {"method": e["method"], "seed": e["seed"], "error": e["error"]}
            for e in errors
        ],
        "seconds": time.perf_counter() - t0,
    }
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    atomic_write_text(out / TABLE_FILE, format_table(per_method))
    if plots:
        title = f"{settings.task}: greedy success during RL"
        plot_success(per_method, out / FIG_SUCCESS, title)
        plot_monitoring(per_method, out / FIG_MONITORING, settings.task)
        summary["figures"] = [str(out / FIG_SUCCESS), str(out / FIG_MONITORING)]
    return summary


def _settings_from_args(
    args: argparse.Namespace, skill: str | None = None
) -> RlSettings:
    overrides: dict[str, Any] = {
        "object": args.object,
        "skill": skill or args.skill,
        "mode": args.mode,
    }
    if args.scenario:
        overrides["scenario_file"] = args.scenario
    for name in (
        "positives",
        "imperfect_demos",
        "epochs",
        "n_episodes",
        "n_rollouts",
        "n_greedy",
        "exploration_scale",
        "keyframe_return",
    ):
        v = getattr(args, name, None)
        if v is not None:
            overrides[name] = v
    if getattr(args, "save_rollouts", False):
        overrides["save_rollouts"] = True
    if getattr(args, "no_html", False):
        overrides["html"] = False
    return RlSettings.quick(**overrides) if args.quick else RlSettings(**overrides)


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--object", default="box1")
    p.add_argument("--mode", default="continuous", choices=["continuous", "keyframe"])
    p.add_argument("--scenario", default=None, help="scenario file (default: object's)")
    p.add_argument("--data", default=None, metavar="DIR", help="dataset with positives")
    p.add_argument("--quick", action="store_true", help="a small version")
    p.add_argument("--positives", type=int, default=None, help="positives to record")
    p.add_argument("--imperfect-demos", type=int, default=None)
    p.add_argument("--epochs", type=int, default=None, help="epochs of ours")
    p.add_argument("--episodes", dest="n_episodes", type=int, default=None)
    p.add_argument("--rollouts", dest="n_rollouts", type=int, default=None)
    p.add_argument("--greedy", dest="n_greedy", type=int, default=None)
    p.add_argument("--exploration-scale", type=float, default=None)
    p.add_argument(
        "--keyframe-return",
        choices=["sum", "mean", "last"],
        default=None,
        help="keyframe mode's return from the keyframes' rewards (default: sum)",
    )
    p.add_argument("--save-rollouts", action="store_true", help="replay every rollout")
    p.add_argument("--no-html", action="store_true", help="no HTML replays")
    p.add_argument(
        "--rollout-workers",
        type=int,
        default=1,
        metavar="N",
        help="each episode's rollouts in N local processes (the same results)",
    )


def rl_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment rl ...``; 1 if a run failed."""
    settings = _settings_from_args(args)
    summary = run_rl_experiment(
        args.out,
        settings,
        [m for m in args.methods.split(",") if m.strip()],
        args.runs,
        data=args.data,
        first_seed=args.first_seed,
        jobs=args.workers,
        backend=args.backend,
        address=args.address,
        progress=not (args.quiet or args.json),
        plots=not args.no_plots,
        rollout_workers=args.rollout_workers,
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_table(summary["methods"]), end="")
        print(f"results in {args.out}")
    for e in summary["errors"]:
        print(f"error: {e['method']} / seed {e['seed']}: {e['error']}", file=sys.stderr)
    return 1 if summary["errors"] else 0


def register_rl(experiment_subparsers: Any) -> argparse.ArgumentParser:
    """Add ``rl`` to the ``experiment`` sub-parsers."""
    p = experiment_subparsers.add_parser(
        "rl",
        help="policy improvement with the learned reward (thesis chapter 7)",
        description=(
            "Per method and run: goal model on the positives, action model from an "
            "imperfect teacher, PI2-ES-Cov in Drake with the learned reward; greedy "
            "success over episodes and monitoring accuracy during RL. Resumable."
        ),
    )
    p.add_argument("--skill", default="open", choices=["open", "close"])
    p.add_argument("--methods", default="ours,pca,umap")
    p.add_argument("--runs", type=int, default=3, help="runs per method (seeds)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="OUT")
    from lfd_drake.execution import add_backend_arguments

    add_backend_arguments(p)
    _add_common(p)
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.set_defaults(func=rl_main)
    return p


# --------------------------------------------------------------------------- scenario


def scripted_reference_main(args: argparse.Namespace, skill: str) -> int:
    """``--scripted``: the scripted reference motion through the full station
    (physics, controller, camera), no learning: ``OUT/summary.json`` (``success``
    by physics), a Meshcat HTML replay, the camera view and the lid angle plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pydrake.geometry import StartMeshcat

    from lfd_drake import DIAGRAMS_DIR
    from lfd_drake.demos.episode import EpisodeRunner
    from lfd_drake.demos.teachers import LabelOutcome
    from lfd_drake.fileio import atomic_write_text
    from lfd_drake.rl.search import start_opening
    from lfd_drake.sim.replay import ReplayInMeshcat
    from lfd_drake.sim.scenario import LoadScenario
    from lfd_drake.tools.render import CaptureCameraImages, SaveCameraFigure

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario_file = args.scenario or str(DIAGRAMS_DIR / f"{args.object}.scenario.yaml")
    scenario = LoadScenario(filename=scenario_file)
    meshcat = StartMeshcat() if args.meshcat else None
    runner = EpisodeRunner(scenario, meshcat=meshcat, include_cameras=True)
    result = runner.RunScripted(
        args.object, skill, rng=np.random.default_rng(args.seed)
    )
    traj = result.trajectory.save(
        out / f"{skill}_scripted.npz", overwrite=args.overwrite
    )
    html = ReplayInMeshcat(
        result.trajectory,
        meshcat or StartMeshcat(),
        html_out=out / f"{skill}_scripted.html",
        overwrite=args.overwrite,
    )
    images = CaptureCameraImages(
        scenario,
        seed=args.seed,
        openings={args.object: start_opening(args.object, skill)},
    )
    png = SaveCameraFigure(images, out / "camera.png", title=f"{args.object} at start")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(result.opening_times, result.openings[args.object])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{args.object} lid angle [rad]")
    ax.set_title(f"scripted {skill}")
    ax.grid(True)
    fig.tight_layout()
    save_figure(fig, out / "lid_angle.png", dpi=100)
    plt.close(fig)
    final = result.final_opening[args.object]
    moved = result.object_displacement[args.object]
    success = LabelOutcome(skill, final, moved, args.object)
    summary = {
        "object": args.object,
        "skill": skill,
        "policy": "scripted",
        "final_lid_angle": round(final, 4),
        "success": bool(success),
        "object_displacement_m": round(moved, 5),
        "sim_seconds": round(result.sim_seconds, 2),
        "wall_seconds": round(result.wall_seconds, 2),
        "replays": [str(html)],
        "trajectory": str(traj),
        "figures": [str(png), str(out / "lid_angle.png")],
    }
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0 if success else 1


def skill_scenario_main(argv: list[str] | None, skill: str, doc: str) -> int:
    """``scenarios/{open,close}_box.py``: one run of one method, with a summary."""
    from lfd_drake.fileio import atomic_write_text

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--out", default=f"out/{skill}_box")
    parser.add_argument("--method", default="ours", choices=["ours", "pca", "umap"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--meshcat", action="store_true", help="show it live")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="start over: replace OUT's earlier summary and RL state",
    )
    parser.add_argument(
        "--scripted",
        action="store_true",
        help="only the scripted reference motion (no learning; a station check)",
    )
    _add_common(parser)
    args = parser.parse_args(argv)
    if args.scripted:
        return scripted_reference_main(args, skill)
    settings = _settings_from_args(args, skill)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rl_dir = out / "rl"
    summary_path = out / SUMMARY_FILE
    if args.overwrite:
        import shutil

        if rl_dir.exists():
            shutil.rmtree(rl_dir)
        summary_path.unlink(missing_ok=True)
    elif summary_path.exists():
        prev = json.loads(summary_path.read_text())
        if prev.get("settings") != dc.asdict(settings) or prev.get("seed") != args.seed:
            print(
                f"{summary_path} is from other settings; pass --overwrite or another "
                "--out",
                file=sys.stderr,
            )
            return 2
    t0 = time.perf_counter()
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"live view: {meshcat.web_url()}")
    positives, imperfect, data_info = prepare_demos(out, settings, args.data)
    rec = run_one(
        args.method,
        args.seed,
        settings,
        positives,
        imperfect,
        rl_dir,
        meshcat=meshcat,
        rollout_workers=args.rollout_workers,
    )
    per_method = summarize([rec], [args.method])
    title = f"{settings.task} ({args.method}): greedy success"
    plot_success(per_method, out / "greedy_success.png", title)
    figures = [str(out / "greedy_success.png")]
    if plot_lid_angles(rec, out / "lid_angle.png", settings.task):
        figures.append(str(out / "lid_angle.png"))
    figures.append(str(_camera_view(settings, args.seed, out / "camera.png")))
    summary = {
        "object": settings.object,
        "skill": skill,
        "mode": settings.mode,
        "method": args.method,
        "seed": args.seed,
        "greedy_success": rec["greedy_success"],
        "initial_success": rec["initial_success"],
        "final_success": rec["final_success"],
        "monitoring_accuracy_during_rl": rec["monitoring_accuracy_during_rl"],
        "greedy_monitoring_accuracy": rec["greedy_monitoring_accuracy"],
        "greedy_return": rec["greedy_return"],
        "greedy_final_opening": rec["greedy_final_opening"],
        "rollout_success": rec["rollout_success"],
        "rollout_return": rec["rollout_return"],
        "replays": [p for p in rec["replays"] if Path(p).exists()],
        "trajectories": rec["trajectories"],
        "goal_model": rec["goal_model"],
        "data": data_info,
        "figures": figures,
        "timings": {
            "demos_seconds": data_info["positives_seconds"],
            "imperfect_demos_seconds": data_info["imperfect_seconds"],
            "train_seconds": rec["train_seconds"],
            "build_seconds": rec["build_seconds"],
            "rl_seconds": rec["rl_seconds"],
            "total_seconds": time.perf_counter() - t0,
        },
        "settings": dc.asdict(settings),
    }
    atomic_write_text(summary_path, json.dumps(summary, indent=2))
    rows = [
        ("episode", "greedy success", "greedy return", "lid angle [rad]"),
        *[
            (str(i), f"{s:.2f}", f"{r:.2f}", f"{a:.2f}")
            for i, (s, r, a) in enumerate(
                zip(
                    rec["greedy_success"],
                    rec["greedy_return"],
                    rec["greedy_final_opening"],
                    strict=True,
                )
            )
        ],
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
    acc = rec["monitoring_accuracy_during_rl"]
    print(
        f"monitoring accuracy during RL: {acc:.2f}"
        if acc is not None
        else "monitoring accuracy during RL: -"
    )
    print(
        f"replays: {len(summary['replays'])} HTML files, e.g. {summary['replays'][:1]}"
    )
    print(f"lfd-drake replay --list {rl_dir}")
    print(f"summary: {summary_path} ({summary['timings']['total_seconds']:.0f} s)")
    return 0
