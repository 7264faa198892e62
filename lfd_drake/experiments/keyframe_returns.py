"""Which keyframe return ranks outcomes? A stored set of rollouts, re-scored offline.

``lfd-drake experiment keyframe-returns --object box1 --skill close --data DIR
--out OUT [--per-source N] [--dwells 0,0.5] [--workers J] [--json]``, or
:func:`run_return_study`.

In keyframe mode the policy search is only as good as the return's ordering of
executions: a return that scores a failure above a success leads the search away.
This study measures that ordering for several returns, each by the ROC AUC of the
return against ground-truth success over one fixed set of rollouts:

1. **Goal model**: the RL experiment's (:func:`lfd_drake.rl.goal.TrainGoalModel`
   on the task's positives, ``method`` and ``seed``), saved to ``OUT/goal_model``
   and loaded from there on a re-run, so every stored latent is of one model.
2. **Rollouts** (recorded once, journaled, resumable): from two action models,
   ``imperfect`` (the RL experiment's imperfect teacher: mostly failures) and
   ``teacher`` (fitted on the positives' own keyframe actions: mostly successes),
   ``per_source`` executions each: the mean parameters and then draws of the policy
   search's initial exploration (:meth:`ActionModel.MakeSearch`, ``ask``), each with
   an object pose of its own seed. One set per ``dwell``: 0 reads each generated
   keyframe mid-motion (as the RL experiment does now), ``dwell`` > 0 rests there
   first (as a teacher pauses before a snapshot). Every rollout also reads one frame
   at the end of its settle period. Stored per rollout: the latents, which were
   observed, success and the lid's final angle (ground truth, for the AUC only).
3. **Returns** (:data:`RETURN_VARIANTS`), from the stored latents only: nothing
   reads the lid angle but the label. Each is scored on the keyframes alone and on
   the keyframes plus the settled frame.

Outputs: ``OUT/dwell_{d}/rollouts.jsonl`` (journal), ``OUT/returns.json`` (AUC per
set, frames and variant, with the counts), ``OUT/returns_table.txt`` (printed)
and ``OUT/returns_auc.png``.
"""

from __future__ import annotations

import copy
import dataclasses as dc
import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.data.load import load_dataset
from lfd_drake.execution import Job, run_jobs
from lfd_drake.experiments.common import out_lock, save_figure
from lfd_drake.experiments.reinforcement import (
    prepare_demos,
    rollout_diagram,
    train_goal_model,
)
from lfd_drake.experiments.settings import RlSettings
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.goal_store import LoadGoalModel, SaveGoalModel
from lfd_drake.learning.reward import (
    MrpValues,
    forward_beliefs,
    ranking_auc,
    step_rewards,
)
from lfd_drake.rl import ActionDemosFromDataset, FitActionModel

__all__ = [
    "GoalParts",
    "RETURN_VARIANTS",
    "adopt_goal_model",
    "floored_goal",
    "format_returns",
    "monitor_accuracy",
    "record_rollouts",
    "run_return_study",
    "score_returns",
]

#: Transition floor of the ``floored_*`` variants: every transition gets at least
#: this probability (rows renormalised), so belief can leave an absorbing state.
TRANSITION_FLOOR = 0.02
#: The frames a return or verdict is scored on, and where a rollout's stored
#: frames are cut: its keyframes (the settled frame, stored last, left out) or
#: all of them.
FRAME_CHOICES: tuple[tuple[str, int | None], ...] = (
    ("keyframes", -1),
    ("with_settled", None),
)
#: Goal-HMM state candidates of the ``fewer_states_*`` variants (the default
#: candidates start at 5, for demonstrations of 4-8 keyframes).
FEWER_STATES = (2, 3, 4)


@dc.dataclass
class GoalParts:
    """One goal model's parts a return needs: the hmmlearn model, the MRP state
    values and the :class:`GoalHMM` (threshold, terminal states)."""

    hmm: Any  # hmmlearn model
    values: np.ndarray
    goal: GoalHMM


def _filtered(g: GoalParts, Z: np.ndarray, ok: np.ndarray) -> np.ndarray:
    X = np.where(ok[:, None], Z, np.nan)
    return step_rewards(forward_beliefs(g.hmm, X, observed=ok), g.values)


def _smoothed(g: GoalParts, Z: np.ndarray, ok: np.ndarray) -> np.ndarray:
    return step_rewards(g.hmm.predict_proba(Z[ok]), g.values)


def _monitor_margin(g: GoalParts, Z: np.ndarray, ok: np.ndarray) -> float:
    """Per-frame log-likelihood minus the threshold; a final state that is not
    terminal ranks below every execution that ends in one."""
    res = g.goal.monitor(Z[ok])
    margin = float(res.score) - float(g.goal.threshold_)
    return margin if res.terminal_ok else margin - 1e6


#: name -> (which goal model: "base" / "floored" / "fewer", score function).
RETURN_VARIANTS: dict[str, tuple[str, Callable[..., float]]] = {
    "filtered_sum": ("base", lambda g, Z, ok: float(_filtered(g, Z, ok).sum())),
    "filtered_mean": ("base", lambda g, Z, ok: float(_filtered(g, Z, ok).mean())),
    "filtered_last": ("base", lambda g, Z, ok: float(_filtered(g, Z, ok)[-1])),
    "smoothed_sum": ("base", lambda g, Z, ok: float(_smoothed(g, Z, ok).sum())),
    "smoothed_last": ("base", lambda g, Z, ok: float(_smoothed(g, Z, ok)[-1])),
    "floored_sum": ("floored", lambda g, Z, ok: float(_filtered(g, Z, ok).sum())),
    "floored_last": ("floored", lambda g, Z, ok: float(_filtered(g, Z, ok)[-1])),
    "fewer_states_sum": ("fewer", lambda g, Z, ok: float(_filtered(g, Z, ok).sum())),
    "fewer_states_last": ("fewer", lambda g, Z, ok: float(_filtered(g, Z, ok)[-1])),
    "monitor_margin": ("base", _monitor_margin),
}


def floored_goal(g: GoalParts, floor: float = TRANSITION_FLOOR) -> GoalParts:
    """``g`` with every transition probability at least ``floor / n`` (rows
    renormalised): belief can leave an absorbing terminal state."""
    hmm = copy.deepcopy(g.hmm)
    A = np.asarray(hmm.transmat_, dtype=float)
    A = (1.0 - floor) * A + floor / A.shape[0]
    hmm.transmat_ = A / A.sum(axis=1, keepdims=True)
    return GoalParts(hmm, g.values, g.goal)


def _fewer(train_latents: Sequence[np.ndarray], seed: int) -> GoalParts:
    goal = GoalHMM(candidates=FEWER_STATES, seed=seed).fit(train_latents)
    length = int(np.ceil(np.mean([len(z) for z in train_latents])))
    values = MrpValues(sequence_length=max(length, 2), seed=seed + 2).fit_hmm(
        goal.hmm_, sorted(goal.terminal_states_)
    )
    return GoalParts(goal.hmm_, np.asarray(values.values_, float), goal)


def score_returns(
    rollouts: Sequence[dict[str, Any]],
    goals: dict[str, GoalParts],
) -> dict[str, dict[str, float | None]]:
    """AUC of every variant, on the keyframes (``keyframes``) and on the keyframes
    plus the settled frame (``with_settled``): ``{frames: {variant: auc}}``."""
    usable = [r for r in rollouts if np.asarray(r["valid"], bool)[:-1].any()]
    labels = np.array([bool(r["success"]) for r in usable])
    out: dict[str, dict[str, float | None]] = {}
    for frames, cut in FRAME_CHOICES:
        out[frames] = {}
        for name, (which, fn) in RETURN_VARIANTS.items():
            scores = []
            for r in usable:
                Z = np.asarray(r["latent"], float)[:cut]
                ok = np.asarray(r["valid"], bool)[:cut]
                scores.append(fn(goals[which], Z, ok) if ok.any() else -np.inf)
            out[frames][name] = ranking_auc(labels, scores)
    return out


def monitor_accuracy(
    rollouts: Sequence[dict[str, Any]], goal: GoalHMM
) -> dict[str, float | None]:
    """The goal model's monitoring accuracy (its verdict at its threshold against
    success) on the keyframes and with the settled frame:
    ``{frames: accuracy}`` (None without a rollout that saw anything)."""
    out: dict[str, float | None] = {}
    for frames, cut in FRAME_CHOICES:
        correct = []
        for r in rollouts:
            Z = np.asarray(r["latent"], float)[:cut]
            ok = np.asarray(r["valid"], bool)[:cut]
            if ok.any():
                correct.append(goal.monitor(Z[ok]).success == bool(r["success"]))
        out[frames] = float(np.mean(correct)) if correct else None
    return out


# --------------------------------------------------------------------------- rollouts


def _rollout_job(
    spec: Any, theta: np.ndarray, rng_seed: list[int], source: str
) -> dict[str, Any]:
    from lfd_drake.rl.rollout import RolloutJob

    res = RolloutJob(spec, theta, rng_seed, keep_trajectory=False)
    f = res.frames or {}
    return {
        "source": source,
        "seed": list(rng_seed),
        "latent": np.asarray(f.get("latent", np.zeros((0, 0)))).tolist(),
        "valid": np.asarray(f.get("valid", np.zeros(0, bool))).tolist(),
        "time": np.asarray(f.get("time", np.zeros(0))).tolist(),
        "success": bool(res.success),
        "final_opening": float(res.final_opening),
        "max_opening": float(res.max_opening),
        "return_as_run": float(res.ret),
    }


def _index_task(index: dict[str, Any], where: Path) -> str:
    """The task of a saved goal model's index (``task``, else its object, skill
    and mode); a one-line error naming ``where`` if it lacks the MRP values."""
    if "values" not in index:
        raise ValueError(
            f"{where}: no MRP 'values' (saved by an older version); re-run the "
            "scenario to save them"
        )
    return index.get("task") or "_".join(
        str(index.get(k)) for k in ("object", "skill", "mode")
    )


def adopt_goal_model(src: Path, dst: Path, settings: RlSettings) -> None:
    """Copies the saved goal model ``src`` to ``dst`` (the study's own), checking
    it is of the task; an existing ``dst`` must hold the same files."""
    index_file = src / "goal_model.json"
    if not index_file.is_file():
        raise ValueError(f"--goal-model {src}: no goal_model.json there")
    index = json.loads(index_file.read_text())
    task = _index_task(index, index_file)
    if task != settings.task:
        raise ValueError(
            f"--goal-model {src}: a goal model of {task}, not {settings.task}"
        )
    if dst.exists():
        same = all(
            (dst / f.name).is_file() and (dst / f.name).read_bytes() == f.read_bytes()
            for f in src.iterdir()
            if f.is_file()
        )
        if not same:
            raise ValueError(
                f"--goal-model {src}: {dst} holds another goal model, whose "
                "latents are stored; use another --out"
            )
        return
    tmp = dst.with_name(dst.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    tmp.replace(dst)


def record_rollouts(
    settings: RlSettings,
    data: str | Path,
    out: str | Path,
    *,
    method: str = "ours",
    seed: int = 0,
    per_source: int = 12,
    dwells: Sequence[float] = (0.0, 0.5),
    goal_model: str | Path | None = None,
    execution: dict[str, Any] | None = None,
    progress: bool = True,
) -> tuple[dict[str, list[dict]], dict[str, GoalParts]]:
    """Records (or resumes) the rollout sets of the module docstring. Returns
    ``({set name: rollout records}, {"base" / "floored" / "fewer": goal})``.

    ``goal_model``: a saved goal model of the task (with its MRP ``values``, as
    the RL runs save it) scores the rollouts instead of one trained on the
    dataset's positives; copied to ``out/goal_model`` (a re-run with another one
    is refused, the stored latents are of the first)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if goal_model is not None:
        adopt_goal_model(Path(goal_model), out / "goal_model", settings)
    positives, imperfect, _ = prepare_demos(out, settings, data, progress=progress)
    if (out / "goal_model" / "goal_model.json").exists():
        rep, hmm, index = LoadGoalModel(out / "goal_model")
        task = _index_task(index, out / "goal_model" / "goal_model.json")
        stored = (index.get("method"), index.get("seed"), task)
        # An adopted --goal-model has its own method and seed (its task is
        # checked by adopt_goal_model); a trained one must be the one asked for.
        if goal_model is None and stored != (method, seed, settings.task):
            raise ValueError(
                f"{out / 'goal_model'}: holds the goal model of method, seed, task "
                f"{stored}, not {(method, seed, settings.task)}; use another --out"
            )
        values = np.asarray(index["values"], float)
    else:
        rep, hmm, mrp, _ = train_goal_model(settings, method, seed, positives)
        values = np.asarray(mrp.values_, float)
        SaveGoalModel(
            out / "goal_model",
            rep,
            hmm,
            method=method,
            seed=seed,
            task=settings.task,
            values=values.tolist(),
        )
    demos = load_dataset(
        data, settings.object, settings.skill, "keyframe", clouds=False
    )
    teacher = [d for d in ActionDemosFromDataset(demos) if d.success]
    models = {
        "imperfect": FitActionModel(list(imperfect), "keyframe", settings.skill),
        "teacher": FitActionModel(teacher, "keyframe", settings.skill),
    }
    sets: dict[str, list[dict]] = {}
    for dwell in dwells:
        name = f"dwell_{dwell:g}"
        jobs = []
        for k, (source, model) in enumerate(models.items()):
            spec = rollout_diagram(
                settings,
                model,
                rep,
                hmm,
                values,
                record_period=None,
                keyframe_dwell=float(dwell),
                keyframe_final_frame=True,
            ).spec
            search = model.MakeSearch(seed=seed + k, scale=settings.exploration_scale)
            thetas = [model.initial_params(), *search.ask(per_source - 1)]
            for i, theta in enumerate(thetas):
                jobs.append(
                    Job(
                        f"{name}/{source}/{i}/x{settings.exploration_scale:g}",
                        _rollout_job,
                        dict(
                            spec=spec,
                            theta=np.asarray(theta),
                            rng_seed=[seed, k, i],
                            source=source,
                        ),
                        seed=i,
                    )
                )
        (out / name).mkdir(exist_ok=True)
        results = run_jobs(
            jobs,
            **(execution or {}),
            resume=out / name / "rollouts.jsonl",
            progress=f"rollouts {name}" if progress else False,
        )
        failed = [r.key for r in results if not r.ok]
        if failed:
            raise RuntimeError(f"{out / name}: rollouts failed: {failed[:3]}")
        sets[name] = [r.value for r in results]
    train = [rep.transform(x) for x, _a in positives]
    base = GoalParts(hmm.hmm_, values, hmm)
    goals = {"base": base, "floored": floored_goal(base), "fewer": _fewer(train, seed)}
    return sets, goals


def run_return_study(
    settings: RlSettings,
    data: str | Path,
    out: str | Path,
    **options: Any,
) -> dict[str, Any]:
    """Records the sets (:func:`record_rollouts`, ``options`` its keywords), scores
    every return and writes ``returns.json``, ``returns_table.txt`` and
    ``returns_auc.png`` under ``out``. Returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with out_lock(out, "keyframe-returns"):
        sets, goals = record_rollouts(settings, data, out, **options)
        summary: dict[str, Any] = {"task": settings.task, "sets": {}}
        for name, rollouts in sets.items():
            success = [bool(r["success"]) for r in rollouts]
            by_source = {
                s: float(np.mean([r["success"] for r in rollouts if r["source"] == s]))
                for s in sorted({r["source"] for r in rollouts})
            }
            summary["sets"][name] = {
                "n": len(rollouts),
                "n_success": int(sum(success)),
                "success_by_source": by_source,
                "auc": score_returns(rollouts, goals),
                "monitor_accuracy": monitor_accuracy(rollouts, goals["base"].goal),
            }
        summary["goal_states"] = {
            k: int(g.goal.n_states_) for k, g in goals.items() if k != "floored"
        }
        atomic_write_text(out / "returns.json", json.dumps(summary, indent=2))
        atomic_write_text(out / "returns_table.txt", format_returns(summary))
        _plot(summary, out / "returns_auc.png")
    return summary


def format_returns(summary: dict[str, Any]) -> str:
    """The AUC table: one row per variant, one column per set and frame choice."""
    cols = [(s, f) for s in summary["sets"] for f, _ in FRAME_CHOICES]
    head = ["return"] + [f"{s}/{f}" for s, f in cols]
    rows = [head]
    for v in RETURN_VARIANTS:
        cells = [summary["sets"][s]["auc"][f][v] for s, f in cols]
        rows.append([v] + ["-" if c is None else f"{c:.3f}" for c in cells])
    counts = [
        f"{s}: {d['n_success']}/{d['n']} successes {d['success_by_source']}"
        for s, d in summary["sets"].items()
    ]
    acc = [summary["sets"][s].get("monitor_accuracy", {}).get(f) for s, f in cols]
    rows.append(["monitor accuracy"] + ["-" if c is None else f"{c:.3f}" for c in acc])
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = [f"{summary['task']}: ROC AUC of each return against success"]
    lines += [
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows
    ]
    return "\n".join(lines + counts) + "\n"


def _plot(summary: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    cols = [(s, f) for s in summary["sets"] for f, _ in FRAME_CHOICES]
    names = list(RETURN_VARIANTS)
    fig = Figure(figsize=(1.0 + 0.9 * len(names), 3.6), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / max(1, len(cols))
    for j, (s, f) in enumerate(cols):
        vals = [summary["sets"][s]["auc"][f][v] for v in names]
        ax.bar(
            np.arange(len(names)) + j * width,
            [np.nan if v is None else v for v in vals],
            width,
            label=f"{s}, {f}",
        )
    ax.axhline(0.5, color="k", lw=0.6, ls=":")
    ax.set_xticks(
        np.arange(len(names)) + 0.4 - width / 2,
        names,
        rotation=30,
        ha="right",
        fontsize=8,
    )
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("ROC AUC vs success")
    ax.set_title(summary["task"])
    ax.legend(fontsize=7)
    save_figure(fig, path)
