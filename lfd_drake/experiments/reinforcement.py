"""The RL experiment of thesis chapter 7 (Figures 7.3 / 7.5 / 7.6) and the pipeline
behind ``scenarios/open_box.py`` / ``close_box.py``.

``lfd-drake experiment rl --skill open --mode continuous --methods ours,pca,umap
--runs N --out OUT [--data DIR] [--quick] [--workers J] [--backend B] [--json]``, or
:func:`run_rl_experiment` with an :class:`~lfd_drake.experiments.settings.RlSettings`
(what a run depends on) and an :class:`~lfd_drake.experiments.settings.RlRun`.

One *run* of one *method* (:func:`run_one`):

1. **Goal model.** The method's representation (ours / PCA / UMAP) and a goal HMM
   are trained on the task's positive demonstrations as in the monitoring
   experiment (:func:`lfd_drake.rl.goal.TrainGoalModel`; all positives train, "ours"
   selects its epoch by telling them from their reversals); the MRP values turn
   it into the reward.
2. **Action model.** A DMP (continuous) or keyframe HMM (keyframe) is fitted to
   demonstrations of a deliberately imperfect teacher
   (:func:`lfd_drake.rl.actions.ImperfectTeacherStyle`: its sweep stops just short of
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
re-run when the settings match; failed runs go to ``errors.jsonl``: the shared
:func:`~lfd_drake.experiments.runner.run_resumable`), ``summary.json``,
``table.txt``, ``fig7_success.png`` (greedy success ratio over episodes, mean and
a band of one standard deviation over runs, per method) and ``fig7_6_monitoring.png``
(monitoring accuracy during RL per method).

The summary, table and figures are in
:mod:`lfd_drake.experiments.reinforcement_report`.
"""

from __future__ import annotations

import dataclasses as dc
import json
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.data.features import stored_pcae_variant
from lfd_drake.data.load import load_dataset
from lfd_drake.demos.recorder import MakeJobs, RecordSet
from lfd_drake.demos.styles import TeacherStyle
from lfd_drake.execution import Job, JobResult
from lfd_drake.experiments.common import out_lock
from lfd_drake.experiments.reinforcement_report import (
    format_panel_tables,
    format_table,
    plot_monitoring,
    plot_monitoring_panels,
    plot_success,
    plot_success_panels,
    summarize,
)
from lfd_drake.experiments.runner import Resumable, run_resumable
from lfd_drake.experiments.settings import RlRun, RlSettings, upgrade_rl_settings
from lfd_drake.experiments.tasks import load_tasks
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.goal_store import SaveGoalModel
from lfd_drake.learning.pipeline import expand_methods
from lfd_drake.learning.protocols import Representation, StateValues
from lfd_drake.perception.systems import PCAE_ENV, PcaeIdentity, PcaeMismatch
from lfd_drake.rl import (
    ActionDemo,
    ActionModel,
    FitActionModel,
    ImperfectTeacherStyle,
    LoadActionDemos,
    RecordActionDemos,
    RlConfig,
    RolloutDiagram,
    RolloutOverrides,
    RunPolicySearch,
    SaveActionDemos,
    TrainGoalModel,
    return_auc,
)
from lfd_drake.sim.scenario import LoadScenario, Scenario

__all__ = [
    "prepare_demos",
    "record_imperfect_demos",
    "rl_config",
    "rollout_diagram",
    "rollout_scenario",
    "run_one",
    "run_rl_experiment",
    "run_rl_panels",
    "train_goal_model",
]

RESULTS_FILE = "results.jsonl"
SUMMARY_FILE = "summary.json"
TABLE_FILE = "table.txt"
FIG_SUCCESS = "fig7_success.png"
FIG_MONITORING = "fig7_6_monitoring.png"


def rl_config(settings: RlSettings, seed: int) -> RlConfig:
    """The policy search's configuration of a run with these settings and seed."""
    return RlConfig(
        n_episodes=settings.n_episodes,
        n_rollouts=settings.n_rollouts,
        n_elites=settings.n_elites,
        n_greedy=settings.n_greedy,
        exploration_scale=settings.exploration_scale,
        save_rollouts=settings.save_rollouts,
        html=settings.html,
        seed=int(seed),
    )


def rollout_scenario(settings: RlSettings) -> Scenario:
    """The scenario the rollouts run in: no colour images (perception uses depth
    and labels only); with ``crop_cameras`` cropped to its perception region."""
    return LoadScenario(
        filename=settings.scenario_file,
        data=RolloutOverrides(crop_cameras=settings.crop_cameras),
    )


def rollout_diagram(
    settings: RlSettings,
    action_model: ActionModel,
    representation: Representation,
    goal_hmm: GoalHMM,
    values: StateValues | np.ndarray,
    *,
    scenario: Scenario | None = None,
    **options: Any,
) -> RolloutDiagram:
    """The rollout diagram of a run with these settings (its scenario, default
    :func:`rollout_scenario`; the keyframe return, rest and settled frame);
    ``options`` go to :class:`~lfd_drake.rl.RolloutDiagram` and override them."""
    kwargs: dict[str, Any] = {
        "keyframe_return": settings.keyframe_return,
        "keyframe_dwell": settings.keyframe_dwell,
        "keyframe_final_frame": settings.keyframe_settled_frame,
        **options,
    }
    return RolloutDiagram(
        rollout_scenario(settings) if scenario is None else scenario,
        settings.object,
        settings.skill,
        action_model,
        representation,
        goal_hmm,
        values,
        **kwargs,
    )


# --------------------------------------------------------------------------- data


def check_same_pcae(data: str | Path, settings: RlSettings) -> None:
    """Raises a one-line ``ValueError`` naming ``data`` when the task's stored
    features come from other PCAE weights than the ones the rollouts perceive with
    (``$LFD_DRAKE_PCAE``, else the default): the goal model would judge features of
    another encoder."""
    demos = load_dataset(
        data, settings.object, settings.skill, settings.mode, clouds=False
    )
    for d in demos:
        info = d.params.get("pcae") if isinstance(d.params, dict) else None
        # Demos recorded before the identity was stored: the task variant's.
        made = info if isinstance(info, dict) else PcaeIdentity(stored_pcae_variant(d))
        differ = PcaeMismatch(made)
        if differ:
            raise ValueError(
                f"{data}: the {settings.task} demos' features come from the PCAE "
                f"{differ[0]!r}, the rollouts would perceive with {differ[1]!r}; "
                f"set {PCAE_ENV}={differ[0]} or re-record the set"
            )


def record_imperfect_demos(
    settings: RlSettings,
    *,
    style: TeacherStyle | None = None,
    scenario: Scenario | None = None,
    progress: bool = True,
) -> list[ActionDemo]:
    """The run's demonstrations of the imperfect teacher (``style``, default
    :func:`~lfd_drake.rl.ImperfectTeacherStyle` of the settings), recorded in
    ``scenario`` (default :func:`rollout_scenario`)."""
    if style is None:
        style = ImperfectTeacherStyle(
            settings.skill, settings.imperfect_base, settings.mode
        )
    return RecordActionDemos(
        rollout_scenario(settings) if scenario is None else scenario,
        settings.object,
        settings.skill,
        settings.mode,
        settings.imperfect_demos,
        settings.record_seed,
        style=style,
        progress=progress,
    )


def prepare_demos(
    out: str | Path,
    settings: RlSettings,
    data: str | Path | None = None,
    *,
    progress: bool = True,
    execution: dict[str, Any] | None = None,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[Any], dict]:
    """The task's positives (``(features, actions)``, observed frames) and the
    imperfect teacher's :class:`~lfd_drake.rl.actions.ActionDemo` s; records what is
    missing (module docstring), the positives with ``execution`` (``backend``,
    ``workers``, ``address`` of :func:`lfd_drake.execution.run_jobs`; default
    serial). Returns them and timings."""
    import torch

    torch.set_num_threads(1)
    out = Path(out)
    info: dict[str, Any] = {}
    t0 = time.perf_counter()
    if data is None:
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
    check_same_pcae(data, settings)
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
        imperfect = record_imperfect_demos(settings, progress=progress)
        SaveActionDemos(path, imperfect)
    info["imperfect_seconds"] = time.perf_counter() - t0
    info["imperfect_success"] = [bool(d.success) for d in imperfect]
    info["imperfect_final_opening"] = [round(d.final_opening, 3) for d in imperfect]
    return positives, imperfect, info


# --------------------------------------------------------------------------- one run


def train_goal_model(
    settings: RlSettings,
    method: str,
    seed: int,
    positives: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[Any, Any, Any, dict]:
    """:func:`~lfd_drake.rl.goal.TrainGoalModel` with the run's goal-model
    settings: ``(representation, goal_hmm, mrp_values, info)``."""
    return TrainGoalModel(
        method,
        settings.mode,
        list(positives),
        seed=int(seed),
        epochs=settings.epochs,
        eval_every=settings.eval_every,
        latent_dim=settings.latent_dim,
        hmm_restarts=settings.hmm_restarts,
        contrastive_margin=settings.contrastive_margin,
    )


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

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rep, hmm, values, info = train_goal_model(settings, method, seed, positives)
    train_seconds = time.perf_counter() - t0
    # The goal model on disk, for `lfd-drake teach --goal-model OUT/goal_model`.
    SaveGoalModel(
        Path(out) / "goal_model",
        rep,
        hmm,
        object=settings.object,
        skill=settings.skill,
        mode=settings.mode,
        method=method,
        seed=int(seed),
        pcae=PcaeIdentity(),
        task=settings.task,
        values=np.asarray(values.values_, float).tolist(),
    )
    action_model = FitActionModel(
        list(imperfect), settings.mode, settings.skill, n_bases=settings.n_bases
    )
    t1 = time.perf_counter()
    rollouts = rollout_diagram(
        settings, action_model, rep, hmm, values, meshcat=meshcat
    )
    build_seconds = time.perf_counter() - t1
    report = RunPolicySearch(
        rollouts,
        rl_config(settings, seed),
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
        "return_auc": report["return_auc"],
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


# --------------------------------------------------------------------------- runs


def _resumable(
    out: Path,
    settings: RlSettings,
    methods: list[str],
    seeds: list[int],
    positives: Any,
    imperfect: Any,
    rollout_workers: int,
) -> Resumable[tuple[str, int]]:
    """The resumable loop of the (method, seed) runs: a stored run is reused when
    its settings are these (others are recomputed)."""
    want = dc.asdict(settings)

    def plan(todo: list[tuple[str, int]]) -> list[Job]:
        return [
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

    def unpack(res: JobResult) -> list[dict[str, Any]]:
        if res.ok:
            return [res.value]
        method, _, seed = res.key.rpartition("_s")  # the worker died
        return [
            {
                "method": method,
                "seed": int(seed),
                "task": settings.task,
                "settings": want,
                "error": res.error,
                "traceback": (res.traceback or [])[-6:],
            }
        ]

    return Resumable(
        out_dir=out,
        experiment="rl",
        # Seed-major: a run stopped part-way has about as many runs per method.
        wanted=[(m, s) for s in seeds for m in methods],
        record_key=lambda r: (r["method"], int(r["seed"])),
        plan=plan,
        unpack=unpack,
        describe=lambda r: f"{r['method']} / seed {r['seed']}",
        reusable=lambda r: upgrade_rl_settings(r.get("settings")) == want,
        key_fields=("method", "seed"),
    )


def _with_return_auc(record: dict[str, Any], run_dir: Path) -> dict[str, Any]:
    """``record`` with ``return_auc``; records stored before it existed get it
    from their run's ``rl_state.json`` (every execution's return and outcome)."""
    if "return_auc" in record or record.get("error"):
        return record
    path = run_dir / "rl_state.json"
    if not path.exists():
        return {**record, "return_auc": None}
    state = json.loads(path.read_text())
    auc = return_auc(state["checkpoints"], state["episodes"])
    return {**record, "return_auc": auc}


def run_rl_experiment(
    settings: RlSettings, run: RlRun, *, progress: bool = True
) -> dict[str, Any]:
    """All (method, run) pairs of ``run`` (``methods``, ``runs`` seeds from
    ``first_seed``); resumable (module docstring). Returns the summary.
    ``run.rollout_workers``: each run's rollouts in that many local processes
    (:func:`run_one`).

    The runs (and the recording of missing positives) go through
    :func:`lfd_drake.execution.run_jobs`: ``run.workers`` workers on
    ``run.backend`` (default ``local`` for more than one worker, ``ray`` with an
    ``address``, else ``serial``); each run is appended to ``results.jsonl`` as it
    finishes, a run whose worker crashes is recorded as failed (``errors.jsonl``)
    and the others go on."""
    methods = expand_methods(run.methods)
    out = Path(run.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    execution = run.execution()
    seeds = list(range(run.first_seed, run.first_seed + int(run.runs)))
    with out_lock(out, "rl"):
        positives, imperfect, data_info = prepare_demos(
            out, settings, run.data, progress=progress, execution=execution
        )
        outcome = run_resumable(
            _resumable(
                out, settings, methods, seeds, positives, imperfect, run.rollout_workers
            ),
            execution=execution,
            progress="rl runs" if progress else False,
        )
    done = outcome.records
    records = [
        _with_return_auc(done[(m, s)], out / "runs" / f"{m}_s{s}")
        for m in methods
        for s in seeds
        if (m, s) in done
    ]
    per_method = summarize(records, methods)
    summary = {
        "task": settings.task,
        "methods": per_method,
        "settings": dc.asdict(settings),
        "data": data_info,
        "errors": [
            {"method": e["method"], "seed": e["seed"], "error": e["error"]}
            for e in outcome.failed
        ],
        "seconds": time.perf_counter() - t0,
    }
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    atomic_write_text(out / TABLE_FILE, format_table(per_method))
    if run.plots:
        title = f"{settings.task}: greedy success during RL"
        plot_success(per_method, out / FIG_SUCCESS, title)
        plot_monitoring(per_method, out / FIG_MONITORING, settings.task)
        summary["figures"] = [str(out / FIG_SUCCESS), str(out / FIG_MONITORING)]
    return summary


def run_rl_panels(
    settings: RlSettings, run: RlRun, *, progress: bool = True
) -> dict[str, Any]:
    """One :func:`run_rl_experiment` per ``(object, skill)`` of
    :meth:`RlRun.panels` (``--objects`` / ``--skills``), each into
    ``OUT/{object}_{skill}``, and the combined ``summary.json`` (``panels``: the
    experiments' summaries by task), ``table.txt`` and figures, one panel per
    experiment (thesis Figures 7.3 / 7.5 and 7.6). Resumable as each experiment is.
    Without ``--objects`` / ``--skills``: :func:`run_rl_experiment`."""
    pairs = run.panels(settings)
    if not pairs:
        return run_rl_experiment(settings, run, progress=progress)
    out = Path(run.out)
    panels: dict[str, Any] = {}
    for obj, skill in pairs:
        sub_settings = settings.with_task(obj, skill)
        sub_run = dc.replace(
            run, out=str(out / f"{obj}_{skill}"), objects="", skills=""
        )
        panels[sub_settings.task] = run_rl_experiment(
            sub_settings, sub_run, progress=progress
        )
    summary = {
        "panels": panels,
        "errors": [e for p in panels.values() for e in p["errors"]],
        "seconds": sum(p["seconds"] for p in panels.values()),
    }
    by_title = {task: p["methods"] for task, p in panels.items()}
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    atomic_write_text(out / TABLE_FILE, format_panel_tables(by_title))
    if run.plots:
        plot_success_panels(by_title, out / FIG_SUCCESS)
        plot_monitoring_panels(by_title, out / FIG_MONITORING)
        summary["figures"] = [str(out / FIG_SUCCESS), str(out / FIG_MONITORING)]
    return summary
