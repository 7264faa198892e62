"""How imperfect is an RL run's initial policy? Its demos, greedy execution and
initial exploration, executed once.

``lfd-drake experiment initial-policy --object box1 --skill close --mode keyframe
--data DIR --out OUT [--draws 20] [--sweep LO,HI] [--exploration-scale S]
[--workers J] [--json]``, or :func:`check_initial_policy`.

The RL experiment (:mod:`lfd_drake.experiments.reinforcement`) starts from an
action model fitted to demonstrations of an imperfect teacher
(:func:`lfd_drake.rl.ImperfectTeacherStyle`). An initial policy that never fails
has nothing to learn; one that no exploration draw can fix gives the search nothing
to follow. This records the teacher's demonstrations (as the RL experiment does,
``--sweep`` overriding where its sweep ends), fits the action model, and executes
its mean parameters (the greedy execution) and ``draws`` samples of the policy
search's initial exploration (:meth:`~lfd_drake.rl.ActionModel.MakeSearch`,
``seed``), each on an object pose of its own seed. Reported: which demos, the
greedy execution and the draws succeed (ground truth) and their lid's extreme
angles. The reward plays no part; the rollout diagram gets a PCA goal model of
the positives in ``--data`` because it needs one.

Outputs: ``OUT/initial_policy.json`` and the printed table.
"""

from __future__ import annotations

import dataclasses as dc
import json
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.execution import Job, run_jobs
from lfd_drake.experiments.reinforcement import (
    record_imperfect_demos,
    rollout_diagram,
    rollout_scenario,
    train_goal_model,
)
from lfd_drake.experiments.settings import RlSettings
from lfd_drake.experiments.tasks import load_tasks
from lfd_drake.fileio import atomic_write_text
from lfd_drake.rl import FitActionModel, ImperfectTeacherStyle

__all__ = ["check_initial_policy", "format_initial_policy"]

RESULT_FILE = "initial_policy.json"


def _execute(spec: Any, theta: np.ndarray, rng_seed: list[int]) -> dict[str, Any]:
    from lfd_drake.rl.rollout import RolloutJob

    res = RolloutJob(spec, theta, rng_seed, keep_trajectory=False)
    return {
        "success": bool(res.success),
        "min_opening": round(float(res.min_opening), 3),
        "max_opening": round(float(res.max_opening), 3),
        "final_opening": round(float(res.final_opening), 3),
    }


def check_initial_policy(
    settings: RlSettings,
    data: str | Path,
    out: str | Path,
    *,
    draws: int = 20,
    sweep_to: tuple[float, float] | None = None,
    seed: int = 0,
    execution: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """The module docstring's check; writes and returns ``OUT/initial_policy.json``.
    Refuses an ``out`` that holds a result already (it is not overwritten)."""
    out = Path(out)
    path = out / RESULT_FILE
    if path.exists():
        raise FileExistsError(f"{path}: exists; use another --out")
    out.mkdir(parents=True, exist_ok=True)
    (task,) = load_tasks(data, sets=[settings.task])
    rep, hmm, mrp, _ = train_goal_model(
        settings, "pca", seed, task.positives[: settings.positives]
    )
    style = ImperfectTeacherStyle(
        settings.skill, settings.imperfect_base, settings.mode, sweep_to
    )
    scenario = rollout_scenario(settings)
    demos = record_imperfect_demos(
        settings, style=style, scenario=scenario, progress=progress
    )
    model = FitActionModel(
        demos, settings.mode, settings.skill, n_bases=settings.n_bases
    )
    spec = rollout_diagram(
        settings,
        model,
        rep,
        hmm,
        np.asarray(mrp.values_, float),
        scenario=scenario,
        record_period=None,
    ).spec
    search = model.MakeSearch(seed=seed, scale=float(settings.exploration_scale))
    thetas = [model.initial_params(), *search.ask(int(draws))]
    jobs = [
        Job(
            f"{i}",
            _execute,
            dict(spec=spec, theta=np.asarray(t), rng_seed=[seed, 0, i]),
        )
        for i, t in enumerate(thetas)
    ]
    results = run_jobs(
        jobs, **(execution or {}), progress="executions" if progress else False
    )
    failed = [r.key for r in results if not r.ok]
    if failed:
        raise RuntimeError(f"{out}: executions failed: {failed[:3]}")
    rows = [r.value for r in results]
    summary = {
        "task": settings.task,
        "sweep_to": list(
            style.sweep_to_close if settings.skill == "close" else style.sweep_to_open
        ),
        "exploration_scale": float(settings.exploration_scale),
        "seed": int(seed),
        "demos": [
            {"success": bool(d.success), "final_opening": round(d.final_opening, 3)}
            for d in demos
        ],
        "greedy": rows[0],
        "draws": rows[1:],
        "demo_success": int(sum(d.success for d in demos)),
        "draw_success": int(sum(r["success"] for r in rows[1:])),
        "settings": dc.asdict(settings),
    }
    atomic_write_text(path, json.dumps(summary, indent=2))
    return summary


def format_initial_policy(summary: dict[str, Any]) -> str:
    """One printed row: the demos', the greedy's and the draws' successes."""
    lo, hi = summary["sweep_to"]
    angle = "max_opening" if summary["task"].split("_")[1] == "open" else "min_opening"
    g = summary["greedy"]
    return (
        f"{summary['task']}, sweep to {lo:.2f}-{hi:.2f} rad, exploration "
        f"x {summary['exploration_scale']:g}: demos {summary['demo_success']} / "
        f"{len(summary['demos'])} succeed; greedy "
        f"{'succeeds' if g['success'] else 'fails'} ({angle} {g[angle]:.2f}); "
        f"draws {summary['draw_success']} / {len(summary['draws'])} succeed\n"
    )
