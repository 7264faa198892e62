"""The monitoring experiment of thesis chapter 6 (Table 6.1, Figures 6.1-6.2, 6.4-6.5).

``lfd-drake experiment monitoring --data DIR --methods ours,pca,umap --seeds 20
--out OUT`` or, from Python, :func:`run_monitoring` with a
:class:`~lfd_drake.experiments.settings.MonitoringSettings` (what every result
depends on) and a :class:`~lfd_drake.experiments.settings.MonitoringRun` (data,
output, methods, seeds, workers).

Protocol (thesis 6.1 and 5.1), for every *task* (one object-skill-mode set of the
dataset), every seed and every method:

1. The task's positives are split 50 / 25 / 25 % into train / validation / test
   demonstrations by a generator seeded with (seed, task)
   (:func:`~lfd_drake.learning.pipeline_settings.split_indices`); as many
   near-misses as there are test positives (all of them if the set has fewer) are
   drawn, without replacement, from the set's near-misses of the standard mix:
   those of a kind in ``settings.apart_kinds`` (default ``pushed_box``, a failure
   the inputs cannot show) are left out of it and evaluated apart, the same for
   every method (:mod:`lfd_drake.experiments.monitoring_kinds`). Near-misses
   are used **only for the final evaluation**, never for fitting or selection.
2. The representation is fitted on the training demos: the feature sequences, and
   for "ours" the actions too. PCA and UMAP map to the same latent size (8).
   "Ours" uses :meth:`ThesisModelConfig.for_mode` (400 epochs; keyframe: alpha 4 +
   contrastive loss; continuous: alpha 1, no contrastive loss) and keeps the
   parameters of the epoch with the best *validation accuracy* (thesis 5.1). The
   validation accuracy of an epoch is that of a goal model (:class:`GoalHMM`) fitted
   on the encoded **training** demos, classifying the **validation positives**
   (should succeed) against **their order-reversed versions** (should fail), with
   the goal model's normal threshold and terminal-state check. It is evaluated
   every ``eval_every`` epochs (default 50) and after the last one; ties go to the
   later epoch. The near-misses play no part in it.
3. A :class:`GoalHMM` is fitted on the encoded training demos (for "ours", the one
   fitted during selection at the kept epoch is reused: it is the same
   computation). It classifies the test positives and the drawn near-misses.
   ``accuracy`` uses the normal threshold (training demos vs their reversed
   versions, thesis 3.3.2); ``optimal_accuracy`` the best threshold for this test
   set (thesis 6.1). Both include the terminal-state check, so
   ``optimal_accuracy >= accuracy`` always holds. Both are on the test positives
   and the drawn near-misses only; ``per_kind`` breaks them down by kind (counts
   judged correctly under each threshold; the optimal threshold is chosen on this
   standard mix alone) and ``apart`` scores every near-miss of an apart kind with
   the same model and thresholds.

With ``ablation`` the ablation variants of thesis 6.3 run as extra methods named
``ours:<variant>`` (a key of :data:`~lfd_drake.learning.representation.ABLATIONS`);
a variant that is identical to the normal model or to an earlier variant in a mode
(continuous: ``no_contrastive``, ``no_decoder_no_contrastive``) is not run there.

Seeding: the split, the near-miss draw, the representation's seed and the goal
model's seed are all drawn from ``numpy.random.default_rng([seed, crc32(task),
k])`` (one stream ``k`` each), so a result depends only on (task, method, seed) and
the settings, not on ``jobs`` or on the order in which jobs run. All methods of one
(task, seed) see the same split and near-misses.

Outputs under ``OUT``:

* ``results.jsonl``: one JSON object per finished (task, method, seed), appended as
  a complete line with flush + fsync by the parent process only (a crash can lose
  at most the line being written; a torn last line is dropped on the next run).
  A re-run skips finished jobs; ``force`` recomputes the requested ones. Jobs that
  raised go to ``errors.jsonl`` and are retried on the next run.
* ``summary.json``: per task and method mean / std (over seeds, ``ddof = 0``) / n
  of the normal- and optimal-threshold accuracies; per method and mode the Table
  6.1 averages (mean over tasks of the per-task means; std over seeds of the
  per-seed average over tasks).
  Also per task and method the per-kind counts and fractions pooled over seeds
  (``per_kind``, ``apart``) and ``apart``: the apart kinds per method, mode and
  skill.
* ``table.txt``: Table 6.1, the per-task table and the per-kind tables (also
  printed by the CLI); ``per_kind.csv`` / ``per_kind.md``: one row per task,
  method and near-miss kind.
* ``fig6_1_normal.png``, ``fig6_2_optimal.png``: per-task bars with std error bars;
  ``fig6_4_ablation.png`` with ``ablation``; ``fig6_5_latent.png`` with
  ``plot_latent``.

Jobs run through :mod:`lfd_drake.execution` (``--backend serial|local|ray``,
``--workers N``, ``--address`` for a Ray cluster); a job whose worker crashes is
recorded as failed, the rest complete. The results loop (resume, force,
``errors.jsonl``) is
:func:`lfd_drake.experiments.runner.run_resumable`; summaries, tables and figures
are in :mod:`lfd_drake.experiments.monitoring_report`. No Drake here.
"""

from __future__ import annotations

import dataclasses as dc
import json
import os
import time
import traceback
from pathlib import Path
from typing import Any

from lfd_drake.execution import Job, JobResult, single_thread
from lfd_drake.experiments.common import (
    derived_seed,
    json_safe,
    out_lock,
    parse_lines,
    resolve_seeds,
)
from lfd_drake.experiments.monitoring_kinds import (
    kind_verdicts,
    partition_near_misses,
    write_kind_tables,
)
from lfd_drake.experiments.monitoring_report import (
    format_tables,
    plot_ablation,
    plot_latent,
    plot_task_bars,
    summarize_results,
)
from lfd_drake.experiments.runner import RESULTS_FILE, Resumable, run_resumable
from lfd_drake.experiments.settings import (
    MonitoringRun,
    MonitoringSettings,
    upgrade_monitoring_settings,
)
from lfd_drake.experiments.tasks import TaskData, load_tasks
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.pipeline import (
    evaluate_on_test,
    expand_methods,
    fit_representation,
    method_applies,
    new_representation,
    reversal_accuracy,
)
from lfd_drake.learning.pipeline_settings import split_indices
from lfd_drake.learning.representation import ThesisModel

__all__ = [
    "JobSpec",
    "read_results",
    "run_job",
    "run_monitoring",
]

SUMMARY_FILE = "summary.json"
TABLE_FILE = "table.txt"
FIG_NORMAL = "fig6_1_normal.png"
FIG_OPTIMAL = "fig6_2_optimal.png"
FIG_ABLATION = "fig6_4_ablation.png"
FIG_LATENT = "fig6_5_latent.png"


@dc.dataclass(frozen=True, order=True)
class JobSpec:
    """One unit of work: a (task, method, seed)."""

    task: str
    method: str
    seed: int

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.task, self.method, self.seed)


# --------------------------------------------------------------------------- one job


def _record_base(
    spec: JobSpec, task: TaskData, settings: MonitoringSettings
) -> dict[str, Any]:
    """The fields every record of ``spec`` has, failed or not."""
    return {
        "task": spec.task,
        "object": task.object,
        "skill": task.skill,
        "mode": task.mode,
        "method": spec.method,
        "seed": int(spec.seed),
        "settings": settings.to_dict(),
        "data_fingerprint": task.fingerprint,
    }


def run_job(
    spec: JobSpec, task: TaskData, settings: MonitoringSettings
) -> dict[str, Any]:
    """Run one (task, method, seed) of the protocol; return its result record.

    Single-threaded (torch / BLAS / OpenMP), deterministic. A failure is returned as
    a record with an ``error`` (the traceback's last lines) instead of raised.
    """
    t_start = time.perf_counter()
    base = _record_base(spec, task, settings)
    try:
        with single_thread():
            rec = _run_job(spec, task, settings)
    except Exception as exc:  # noqa: BLE001 - reported as a failed job
        tb = traceback.format_exc().strip().splitlines()
        return {
            **base,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": tb[-6:],
        }
    rec["seconds"] = time.perf_counter() - t_start
    return {**base, **rec}


def _run_job(
    spec: JobSpec, task: TaskData, settings: MonitoringSettings
) -> dict[str, Any]:
    # The near-misses are drawn from the standard mix (the apart kinds left out);
    # with no apart kinds that is every near-miss, the draw of old records.
    standard, apart = partition_near_misses(
        task.near_miss_kinds, settings.apart_kinds, task.skill
    )
    split = split_indices(len(task.positives), len(standard), spec.seed, spec.task)
    drawn = [standard[i] for i in split["near_miss"]]
    train = [task.positives[i] for i in split["train"]]
    val = [task.positives[i] for i in split["val"]]
    test = [task.positives[i] for i in split["test"]]
    nm = [task.near_misses[i] for i in drawn]
    nm_kinds = [task.near_miss_kinds[i] for i in drawn]
    model_seed = derived_seed(spec.seed, spec.task, 2)
    hmm_seed = derived_seed(spec.seed, spec.task, 3)

    rep = new_representation(spec.method, task.mode, model_seed, settings)
    rep, hmm, info = fit_representation(rep, train, val, hmm_seed, settings)

    return {
        **evaluate_on_test(rep, hmm, test, nm),
        **kind_verdicts(
            rep,
            hmm,
            test,
            nm,
            nm_kinds,
            [task.near_misses[i] for i in apart],
            [task.near_miss_kinds[i] for i in apart],
        ),
        "val_accuracy": reversal_accuracy(hmm, rep.transform_demos(val)),
        "threshold_train_accuracy": float(hmm.threshold_accuracy_),
        "n_terminal_states": len(hmm.terminal_states_),
        "best_epoch": info["best_epoch"],
        "select_history": info["select_history"],
        # Fraction of ours' training batches whose contrastive hinge acted
        # (L_C > 0); None without the contrastive term (continuous, PCA, UMAP).
        "contrastive_active_fraction": (
            rep.contrastive_active_fraction_ if isinstance(rep, ThesisModel) else None
        ),
        "train_seconds": float(info["train_seconds"]),
        "hmm_seconds": float(info["hmm_seconds"]),
        "n_train": len(train),
        "n_val": len(val),
        "n_test": len(test),
        "n_near_miss": len(nm),
        "train_ids": [task.positive_ids[i] for i in split["train"]],
        "val_ids": [task.positive_ids[i] for i in split["val"]],
        "test_ids": [task.positive_ids[i] for i in split["test"]],
        "near_miss_ids": [task.near_miss_ids[i] for i in drawn],
        "near_miss_kinds": nm_kinds,
        "apart_ids": [task.near_miss_ids[i] for i in apart],
        "model_seed": model_seed,
        "hmm_seed": hmm_seed,
        "error": None,
    }


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The complete result records of a ``results.jsonl`` (torn / bad lines skipped);
    for a key stored more than once the last record wins."""
    recs, _ = parse_lines(Path(path))
    latest: dict[tuple[str, str, int], dict[str, Any]] = {}
    for r in recs:
        latest[(r["task"], r["method"], int(r["seed"]))] = r
    return list(latest.values())


# --------------------------------------------------------------------------- driver


def _job_cost(spec: JobSpec, mode: str) -> tuple[int, int]:
    base = spec.method.split(":")[0]
    rank = {"ours": 0, "umap": 1, "pca": 2}[base]
    return (rank, 0 if mode == "continuous" else 1)


def _resumable(
    out_dir: Path,
    specs: list[JobSpec],
    tasks: dict[str, TaskData],
    settings: MonitoringSettings,
) -> Resumable[tuple[str, str, int]]:
    """The resumable loop of these jobs (:mod:`lfd_drake.experiments.runner`):
    a stored record of a requested job must have these settings and data."""
    settings_dict = json_safe(settings.to_dict())
    results_path = out_dir / RESULTS_FILE

    def key(r: dict[str, Any]) -> tuple[str, str, int]:
        return (r["task"], r["method"], int(r["seed"]))

    def reusable(r: dict[str, Any]) -> bool:
        fp = tasks[r["task"]].fingerprint
        # Records older than a settings field were computed with its legacy value.
        stored = upgrade_monitoring_settings(r.get("settings"))
        if stored != settings_dict or r.get("data_fingerprint") != fp:
            what = "data" if stored == settings_dict else "settings"
            differ = ""
            if isinstance(stored, dict):
                names = sorted(
                    k
                    for k in set(stored) | set(settings_dict)
                    if stored.get(k) != settings_dict.get(k)
                )
                differ = f" differing in {names}" if names else ""
            raise ValueError(
                f"{results_path} holds {key(r)} computed with other {what}{differ} "
                f"(stored {stored}, data {r.get('data_fingerprint')}; "
                f"now {settings_dict}, data {fp}); pass force (--force) to "
                "recompute or use another output directory"
            )
        return True

    def plan(todo: list[tuple[str, str, int]]) -> list[Job]:
        order = sorted(
            (JobSpec(*k) for k in todo),
            key=lambda sp: (_job_cost(sp, tasks[sp.task].mode), sp),
        )
        return [
            Job(
                "/".join(map(str, sp.key)),
                run_job,
                dict(spec=sp, task=tasks[sp.task], settings=settings),
                seed=sp.seed,
            )
            for sp in order
        ]

    def unpack(res: JobResult) -> list[dict[str, Any]]:
        if res.ok:
            return [res.value]
        # The worker died: run_job itself returns its errors.
        task_name, method, seed = res.key.split("/")
        return [
            {
                **_record_base(
                    JobSpec(task_name, method, int(seed)), tasks[task_name], settings
                ),
                "error": res.error,
                "traceback": (res.traceback or [])[-6:],
            }
        ]

    return Resumable(
        out_dir=out_dir,
        experiment="monitoring",
        wanted=[sp.key for sp in specs],
        record_key=key,
        plan=plan,
        unpack=unpack,
        describe=lambda r: f"{r['task']} / {r['method']} / seed {r['seed']}",
        reusable=reusable,
    )


def _write_figures(
    summary: dict[str, Any],
    tasks: list[TaskData],
    settings: MonitoringSettings,
    run: MonitoringRun,
    methods: list[str],
    seeds: list[int],
) -> dict[str, str]:
    """The figures the run asks for; returns their ``files`` entries."""
    out_dir = Path(run.out)
    files: dict[str, str] = {}
    if run.plots:
        plot_task_bars(summary, out_dir / FIG_NORMAL, "normal")
        plot_task_bars(summary, out_dir / FIG_OPTIMAL, "optimal")
        files["fig_normal"], files["fig_optimal"] = FIG_NORMAL, FIG_OPTIMAL
        if any(m.startswith("ours:") for m in methods):
            plot_ablation(summary, out_dir / FIG_ABLATION)
            files["fig_ablation"] = FIG_ABLATION
    if run.plot_latent:
        plot_latent(
            tasks, methods, seeds[0], settings, out_dir / FIG_LATENT, run.execution()
        )
        files["fig_latent"] = FIG_LATENT
    return files


def run_monitoring(
    settings: MonitoringSettings, run: MonitoringRun, *, progress: bool = False
) -> dict[str, Any]:
    """Run the monitoring experiment (see the module docstring) and write
    ``run.out``.

    ``settings``: what every result depends on (stored with each record).
    ``run``: the dataset, the output directory, the methods (``"ours"``,
    ``"pca"``, ``"umap"``, ``"ours:<ablation>"``, a list or comma-separated; with
    ``ablation`` the variants of "ours"), the seeds (a count from ``first_seed``,
    or a list), the task names (``sets``, default all), the ``features``
    (``pcae`` / ``vfh`` / ``gasd`` / ``rgb``, see
    :func:`~lfd_drake.experiments.tasks.load_tasks`; use one ``out`` per kind),
    ``force`` (recompute the requested jobs), the figures, and where jobs run
    (``workers`` / ``backend`` / ``address``, :func:`lfd_drake.execution.run_jobs`:
    each job is single-threaded and a crashed worker fails only its job).
    ``progress``: a tqdm progress bar (stderr).

    Returns the summary (also written to ``out/summary.json``), with ``run``:
    ``computed`` / ``skipped`` / ``failed`` job counts, ``seconds``, ``errors``.

    Raises ``ValueError`` if ``results.jsonl`` holds a requested job computed with
    other settings or data (use ``force`` or another ``out``).
    """
    t_start = time.perf_counter()
    execution = run.execution()
    method_list = expand_methods(run.methods, run.ablation)
    seed_list = resolve_seeds(run.seeds, run.first_seed)
    sets = run.sets
    if isinstance(sets, str):
        sets = [s for s in sets.split(",") if s.strip()]
    tasks = load_tasks(
        run.data, sets, only_agreeing=settings.only_agreeing, features=run.features
    )
    by_name = {t.name: t for t in tasks}
    specs = [
        JobSpec(t.name, m, s)
        for t in tasks
        for m in method_list
        if method_applies(m, t.mode)
        for s in seed_list
    ]
    out_dir = Path(run.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    with out_lock(out_dir, "monitoring"):
        outcome = run_resumable(
            _resumable(out_dir, specs, by_name, settings),
            execution=execution,
            force=run.force,
            progress="monitoring" if progress else False,
        )
        summary = summarize_results(
            list(outcome.records.values()),
            [t.info() for t in tasks],
            method_list,
            seed_list,
        )
        summary["settings"] = json_safe(settings.to_dict())
        summary["apart_kinds"] = list(settings.apart_kinds)
        summary["data_dir"] = str(run.data)
        summary["features"] = run.features
        summary["files"] = {
            "results": RESULTS_FILE,
            "table": TABLE_FILE,
            **write_kind_tables(summary, out_dir),
            **_write_figures(summary, tasks, settings, run, method_list, seed_list),
        }
        summary["run"] = {
            "jobs_total": len(specs),
            "computed": outcome.computed,
            "skipped": outcome.skipped,
            "failed": len(outcome.failed),
            "errors": [
                {k: r[k] for k in ("task", "method", "seed", "error")}
                for r in outcome.failed
            ],
            "seconds": time.perf_counter() - t_start,
        }
        summary = json_safe(summary)
        atomic_write_text(
            out_dir / SUMMARY_FILE,
            json.dumps(summary, indent=2, allow_nan=False) + "\n",
        )
        atomic_write_text(out_dir / TABLE_FILE, format_tables(summary))
    return summary
