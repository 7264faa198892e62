"""The resumable results loop shared by the monitoring, transfer and RL
experiments.

An experiment's output directory ``OUT`` holds:

* ``results.jsonl``: one JSON object per finished unit (a *record*), appended as a
  complete line with flush + fsync by the parent process only (a crash can lose
  at most the line being written; a torn or unreadable line is dropped, with a
  warning, and the file rewritten on the next run);
* ``errors.jsonl``: the records of units that failed (they are retried on the next
  run).

:func:`run_resumable` reads the results, keeps the records of the requested keys
that can be reused (``Resumable.reusable``: it may raise ``ValueError`` for a
record computed with other settings or data), drops the requested ones with
``force``, runs the jobs that compute the others through
:func:`lfd_drake.execution.iter_jobs` (a job whose worker crashes fails only its
records) and appends their records as they arrive. It returns the latest
reusable record of every requested key. The caller holds ``OUT``'s lock
(:func:`lfd_drake.experiments.common.out_lock`) around it and its summary.
"""

from __future__ import annotations

import dataclasses as dc
import warnings
from collections.abc import Callable, Collection, Hashable, Sequence
from pathlib import Path
from typing import Any, Generic, TypeVar

from lfd_drake.execution import Job, JobResult, iter_jobs
from lfd_drake.experiments.common import append_line, parse_lines, rewrite_lines

__all__ = ["ERRORS_FILE", "RESULTS_FILE", "Resumable", "RunOutcome", "run_resumable"]

RESULTS_FILE = "results.jsonl"
ERRORS_FILE = "errors.jsonl"

K = TypeVar("K", bound=Hashable)


def _always(_rec: dict[str, Any]) -> bool:
    return True


@dc.dataclass
class Resumable(Generic[K]):
    """What :func:`run_resumable` needs to know of an experiment.

    Attributes:
        out_dir: ``OUT``.
        experiment: its name, for warnings.
        wanted: the requested record keys.
        record_key: the key of a stored record.
        plan: the jobs that compute the given missing keys (in the order to run).
        unpack: the records of one finished job (for a failed job: records with an
            ``error``).
        describe: a failed record in a warning (``"{task} / seed {seed}"``).
        reusable: whether a stored record of a requested key can be reused (may
            raise ``ValueError`` instead); records it refuses are recomputed.
        key_fields: fields every record has (other lines count as damaged).
    """

    out_dir: Path
    experiment: str
    wanted: Collection[K]
    record_key: Callable[[dict[str, Any]], K]
    plan: Callable[[list[K]], Sequence[Job]]
    unpack: Callable[[JobResult], list[dict[str, Any]]]
    describe: Callable[[dict[str, Any]], str]
    reusable: Callable[[dict[str, Any]], bool] = _always
    key_fields: tuple[str, ...] = ("task", "method", "seed")


@dc.dataclass
class RunOutcome(Generic[K]):
    """What :func:`run_resumable` did: ``records`` (the latest reusable record of
    each requested key that has one, in the file's order), ``computed`` (records
    appended), ``skipped`` (requested keys reused), ``failed`` (error records)."""

    records: dict[K, dict[str, Any]]
    computed: int
    skipped: int
    failed: list[dict[str, Any]]


def run_resumable(
    spec: Resumable[K],
    *,
    execution: dict[str, Any] | None = None,
    force: bool = False,
    summary_only: bool = False,
    progress: str | bool = False,
) -> RunOutcome[K]:
    """Resume the experiment of ``spec`` (module docstring): reuse, run, append.

    ``execution``: ``backend`` / ``workers`` / ``address`` of ``iter_jobs``
    (default serial). ``force``: recompute the requested keys. ``summary_only``:
    run and rewrite nothing, only read. ``progress``: a progress bar's label.
    """
    results_path = spec.out_dir / RESULTS_FILE
    wanted = set(spec.wanted)
    recs, damaged = parse_lines(results_path, keys=spec.key_fields)
    if damaged and not summary_only:
        warnings.warn(
            f"{results_path}: dropped torn or unreadable lines",
            RuntimeWarning,
            stacklevel=3,
        )
    if force and not summary_only:
        recs = [r for r in recs if spec.record_key(r) not in wanted]
    if (damaged or force) and not summary_only:
        rewrite_lines(results_path, recs)
    done: set[K] = set()
    for r in recs:
        key = spec.record_key(r)
        if key in wanted and not r.get("error") and spec.reusable(r):
            done.add(key)
    todo = [k for k in spec.wanted if k not in done]
    computed, failed = 0, []
    if todo and not summary_only:
        for res in iter_jobs(
            list(spec.plan(todo)), **(execution or {}), progress=progress
        ):
            for rec in spec.unpack(res):
                if rec.get("error"):
                    failed.append(rec)
                    append_line(spec.out_dir / ERRORS_FILE, rec)
                else:
                    append_line(results_path, rec)
                    computed += 1
    for rec in failed:
        warnings.warn(
            f"{spec.experiment} job {spec.describe(rec)} failed: {rec['error']}",
            RuntimeWarning,
            stacklevel=3,
        )
    latest: dict[K, dict[str, Any]] = {}
    for r in parse_lines(results_path, keys=spec.key_fields)[0]:
        key = spec.record_key(r)
        if key in wanted and not r.get("error") and spec.reusable(r):
            latest[key] = r
    return RunOutcome(latest, computed, len(done), failed)
