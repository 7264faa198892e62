"""The monitoring experiment's accuracy per near-miss kind, and the near-miss
kinds it evaluates apart (docs/experiments/monitoring.md, "Near-miss kinds the
inputs cannot show").

A near-miss kind in ``MonitoringSettings.apart_kinds`` (default ``pushed_box``) is
taken out of the standard near-miss mix for every method: the near-misses of a
(task, seed) are drawn from the task's other near-misses by the unchanged rule
(:func:`~lfd_drake.learning.pipeline_settings.split_indices`: as many as test
positives), and the headline accuracies (``accuracy``, ``optimal_accuracy``,
Table 6.1) are those of the test positives and these near-misses. Every near-miss
of an apart kind is still scored, with the same fitted representation, goal model
and thresholds, and reported apart (``apart``). With no apart kinds the draw and
the headline are exactly those of the records stored before the option existed.

Per record (:func:`kind_verdicts`): ``per_kind[kind] = {n, normal_correct,
optimal_correct}`` for the test positives (``kind`` :data:`POSITIVE`: judged
successes) and each kind of the drawn near-misses (judged failures), ``apart[kind]``
the same for the apart kinds, and ``optimal_threshold``. The optimal threshold is
chosen on the standard mix only (test positives and drawn near-misses; the apart
kinds play no part in it) among the thresholds that reach ``optimal_accuracy``:
the one nearest the normal threshold (ties: the lower), so the per-kind counts of
the standard mix add up to the headline numbers exactly. No Drake.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.experiments.common import text_grid
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.goal_model import GoalHMM

__all__ = [
    "KIND_CSV",
    "KIND_MD",
    "POSITIVE",
    "apart_summary",
    "choose_optimal_threshold",
    "format_kind_tables",
    "kind_rows",
    "kind_verdicts",
    "is_apart",
    "partition_near_misses",
    "pool_kinds",
    "write_kind_tables",
]

#: The ``per_kind`` key of the test positives.
POSITIVE = "positive"
#: Per-kind tables written to the output directory.
KIND_CSV = "per_kind.csv"
KIND_MD = "per_kind.md"
_COUNTS = ("n", "normal_correct", "optimal_correct")


def is_apart(kind: str, skill: str, apart_kinds: Sequence[str]) -> bool:
    """Whether a near-miss of ``kind`` of ``skill`` is evaluated apart: an entry of
    ``apart_kinds`` is ``skill/kind`` (that skill's kind) or ``kind`` (every
    skill's)."""
    return kind in apart_kinds or f"{skill}/{kind}" in apart_kinds


def partition_near_misses(
    kinds: Sequence[str], apart_kinds: Sequence[str], skill: str = ""
) -> tuple[list[int], list[int]]:
    """Indices of the near-misses (of ``skill``) in the standard mix and of those
    evaluated apart (:func:`is_apart`), each in the task's order."""
    apart = [is_apart(k, skill, apart_kinds) for k in kinds]
    return (
        [i for i, a in enumerate(apart) if not a],
        [i for i, a in enumerate(apart) if a],
    )


def choose_optimal_threshold(
    pos_scores: Sequence[float],
    neg_scores: Sequence[float],
    pos_valid: Sequence[bool],
    neg_valid: Sequence[bool],
    reference: float,
) -> float:
    """A threshold reaching the highest accuracy on these scores (the candidates
    of :func:`~lfd_drake.learning.goal_model.optimal_threshold_accuracy`: every
    distinct score and +inf; success iff valid and score >= threshold): of those,
    the one nearest ``reference`` (the normal threshold), ties to the lower."""
    pos = np.asarray(pos_scores, dtype=np.float64).ravel()
    neg = np.asarray(neg_scores, dtype=np.float64).ravel()
    pv, nv = np.asarray(pos_valid, bool), np.asarray(neg_valid, bool)
    if pos.size + neg.size == 0:
        raise ValueError("no scores")
    cands = np.concatenate([np.unique(np.concatenate([pos, neg])), [np.inf]])
    pos_ok = pv[None, :] & (pos[None, :] >= cands[:, None])
    neg_ok = nv[None, :] & (neg[None, :] >= cands[:, None])
    correct = pos_ok.sum(1) + (~neg_ok).sum(1)
    best = cands[correct == correct.max()]
    with np.errstate(invalid="ignore"):
        dist = np.abs(best - float(reference))
    dist = np.where(np.isnan(dist), np.inf, dist)
    return float(best[np.flatnonzero(dist == dist.min())[0]])


def _counts(
    results: Sequence[Any], want_success: bool, threshold: float
) -> dict[str, int]:
    return {
        "n": len(results),
        "normal_correct": sum(r.success == want_success for r in results),
        "optimal_correct": sum(
            (r.terminal_ok and r.score >= threshold) == want_success for r in results
        ),
    }


def kind_verdicts(
    rep: Any,
    hmm: GoalHMM,
    test: Sequence[tuple[np.ndarray, np.ndarray]],
    near_misses: Sequence[tuple[np.ndarray, np.ndarray]],
    near_miss_kinds: Sequence[str],
    apart: Sequence[tuple[np.ndarray, np.ndarray]],
    apart_kinds: Sequence[str],
) -> dict[str, Any]:
    """The per-kind record fields (module docstring) of a fitted representation
    and goal model: test positives, the standard mix's near-misses (and their
    kinds) and the apart near-misses (and their kinds)."""

    def monitor(demos: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[Any]:
        return [hmm.monitor(z) for z in rep.transform_demos(demos)] if demos else []

    pos, neg, far = monitor(test), monitor(near_misses), monitor(apart)
    thr = choose_optimal_threshold(
        [r.score for r in pos],
        [r.score for r in neg],
        [r.terminal_ok for r in pos],
        [r.terminal_ok for r in neg],
        float(hmm.threshold_),
    )

    def by_kind(results: list[Any], kinds: Sequence[str]) -> dict[str, Any]:
        return {
            k: _counts([r for r, kk in zip(results, kinds, strict=True) if kk == k],
                       False, thr)
            for k in sorted(set(kinds))
        }  # fmt: skip

    return {
        "per_kind": {
            POSITIVE: _counts(pos, True, thr),
            **by_kind(neg, near_miss_kinds),
        },
        "apart": by_kind(far, apart_kinds),
        # None: the optimal rule rejects everything (+inf).
        "optimal_threshold": thr if math.isfinite(thr) else None,
    }


# --------------------------------------------------------------------------- summary


def pool_kinds(records: Sequence[dict[str, Any]], field: str) -> dict[str, Any] | None:
    """``field`` (``per_kind`` or ``apart``) of one task and method's records,
    pooled over seeds: per kind the summed counts, ``n_seeds`` (records that had
    the kind) and the fractions ``normal`` / ``optimal`` judged correctly
    (``None`` without demos). ``None`` where no record has the field (records
    stored before it existed)."""
    have = [r[field] for r in records if r.get(field) is not None]
    if not have:
        return None
    out: dict[str, dict[str, Any]] = {}
    for d in have:
        for kind, c in d.items():
            o = out.setdefault(kind, {**dict.fromkeys(_COUNTS, 0), "n_seeds": 0})
            for f in _COUNTS:
                o[f] += int(c[f])
            o["n_seeds"] += 1
    for o in out.values():
        for thr in ("normal", "optimal"):
            o[thr] = o[f"{thr}_correct"] / o["n"] if o["n"] else None
    return dict(sorted(out.items(), key=lambda kv: (kv[0] != POSITIVE, kv[0])))


def apart_summary(
    per_task: dict[str, dict[str, Any]],
    tasks: Sequence[dict[str, Any]],
    methods: Sequence[str],
) -> dict[str, Any]:
    """The apart kinds per method, mode, skill and kind, pooled over the tasks
    and seeds: ``{n, n_tasks, normal, optimal}`` (fractions judged failures)."""
    out: dict[str, Any] = {}
    for m in methods:
        for t in tasks:
            e = per_task.get(t["task"], {}).get(m)
            for kind, c in ((e or {}).get("apart") or {}).items():
                cell = (
                    out.setdefault(m, {})
                    .setdefault(t["mode"], {})
                    .setdefault(t["skill"], {})
                    .setdefault(kind, {**dict.fromkeys(_COUNTS, 0), "n_tasks": 0})
                )
                for f in _COUNTS:
                    cell[f] += c[f]
                cell["n_tasks"] += 1
    for by_mode in out.values():
        for by_skill in by_mode.values():
            for by_kind in by_skill.values():
                for cell in by_kind.values():
                    for thr in ("normal", "optimal"):
                        n = cell["n"]
                        cell[thr] = cell.pop(f"{thr}_correct") / n if n else None
    return out


def kind_rows(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per task, method and kind (positives first, then the standard
    mix's kinds, then the apart ones): ``group`` (``positive`` / ``near_miss`` /
    ``apart``), counts and fractions judged correctly."""
    rows = []
    for t in summary["tasks"]:
        for m in summary["methods"]:
            e = summary["per_task"].get(t["task"], {}).get(m)
            if e is None:
                continue
            for field in ("per_kind", "apart"):
                for kind, c in (e.get(field) or {}).items():
                    group = (
                        "apart"
                        if field == "apart"
                        else "positive"
                        if kind == POSITIVE
                        else "near_miss"
                    )
                    rows.append(
                        {
                            **{k: t[k] for k in ("task", "object", "skill", "mode")},
                            "method": m,
                            "kind": kind,
                            "group": group,
                            **{k: c[k] for k in ("n", "n_seeds", "normal", "optimal")},
                        }
                    )
    return rows


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f}"


def format_kind_tables(summary: dict[str, Any]) -> list[str]:
    """The compact per-kind tables (one per set of kinds: tasks with the same
    kinds share one) and the apart kinds' averages, as text lines; empty where
    no record has per-kind counts."""
    rows = kind_rows(summary)
    if not rows:
        return []
    apart_names = ", ".join(summary.get("apart_kinds") or []) or "none"
    out = [
        "",
        "Per near-miss kind: % judged correctly (positives: successes; near-misses: "
        "failures), normal / optimal threshold, pooled over seeds (n = demos); "
        f"(apart) = not in the headline (apart kinds: {apart_names})",
    ]
    cols_of: dict[str, list[tuple[str, str]]] = {}
    for r in rows:
        key = (r["group"], r["kind"])
        cols = cols_of.setdefault(r["task"], [])
        if key not in cols:
            cols.append(key)
    groups: dict[tuple[tuple[str, str], ...], list[str]] = {}
    for task, cols in cols_of.items():
        groups.setdefault(tuple(cols), []).append(task)
    for cols, task_names in groups.items():
        head = ["task", "method"] + [
            k + (" (apart)" if g == "apart" else "") for g, k in cols
        ]
        grid = [head]
        for task in task_names:
            for m in summary["methods"]:
                cells = {
                    (r["group"], r["kind"]): r
                    for r in rows
                    if r["task"] == task and r["method"] == m
                }
                if not cells:
                    continue
                line = [task, m]
                for col in cols:
                    r = cells.get(col)
                    line.append(
                        "-"
                        if r is None
                        else f"{_pct(r['normal'])}/{_pct(r['optimal'])} ({r['n']})"
                    )
                grid.append(line)
        out += [""] + text_grid(grid, 1)
    for m, by_mode in (summary.get("apart") or {}).items():
        for mode, by_skill in by_mode.items():
            for skill, by_kind in by_skill.items():
                for kind, c in by_kind.items():
                    out.append(
                        f"Apart: {m} {mode} {skill} {kind}: {_pct(c['normal'])} / "
                        f"{_pct(c['optimal'])} % judged failures (normal / optimal), "
                        f"{c['n']} demos of {c['n_tasks']} task(s)"
                    )
    return out


def write_kind_tables(summary: dict[str, Any], out_dir: Path) -> dict[str, str]:
    """:data:`KIND_CSV` and :data:`KIND_MD` (the rows of :func:`kind_rows`) in
    ``out_dir``; returns their ``files`` entries."""
    rows = kind_rows(summary)
    fields = [
        "task", "object", "skill", "mode", "method", "kind", "group", "n",
        "n_seeds", "normal", "optimal",
    ]  # fmt: skip
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in fields})
    atomic_write_text(out_dir / KIND_CSV, buf.getvalue())
    md = [
        "Monitoring accuracy per near-miss kind: the fraction of the kind's test "
        "demos judged correctly (positives: successes; near-misses: failures), "
        "pooled over seeds. Group `apart`: not in the headline accuracies.",
        "",
        "| " + " | ".join(fields[:-2] + ["normal %", "optimal %"]) + " |",
        "|" + " --- |" * len(fields),
    ]
    for r in rows:
        vals = [str(r[k]) for k in fields[:-2]]
        vals += [_pct(r["normal"]), _pct(r["optimal"])]
        md.append("| " + " | ".join(vals) + " |")
    atomic_write_text(out_dir / KIND_MD, "\n".join(md) + "\n")
    return {"per_kind_csv": KIND_CSV, "per_kind_md": KIND_MD}
