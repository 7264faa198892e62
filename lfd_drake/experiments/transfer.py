"""The transfer learning experiments of thesis chapter 8 (Tables 8.1, 8.2, Figures
8.2, 8.3, 8.5).

``lfd-drake experiment transfer --setting skill|object|domain --data DIR --limits
all,10,5,2 --seeds 20 --out OUT`` or :func:`run_transfer` from Python.

Pairs, from the dataset's sets (a set is a *task*, ``{object}_{skill}_{mode}``):

* ``skill`` (same object, different skill; 8.1): for every object and mode, every
  ordered pair of its skills (``box1_open -> box1_close`` and back);
* ``object`` (same skill, different object; 8.2): for every skill and mode, every
  ordered pair of objects that have it (``box1_open -> box2_open`` and back). New
  objects' sets join automatically; ``sets`` restricts the tasks used.

Protocol, for every pair, seed and target data limit (``all``, 10, 5, 2):

1. The **target** task is split exactly as in the monitoring experiment
   (:func:`~lfd_drake.learning.pipeline_settings.split_indices`: 50 / 25 / 25 % of its
   positives into train / validation / test, as many near-misses as test
   positives). The **limit counts the target's training positives**: the first
   ``limit`` of the training split in an order drawn from (seed, target), so the
   limited sets are nested (2 of 5 of 10 of all); ``all`` is the whole training split
   (half of the positives: 20 of 40, 15 of 30). The validation positives (for the
   epoch selection) and the test positives and near-misses are the same at every
   limit and with or without transfer; near-misses are used only for the test.
2. **Without transfer** (``scratch``): the thesis model trained from scratch on the
   limited target demos, the best epoch by validation accuracy, a goal HMM on their
   latents, exactly as in the monitoring experiment (at limit ``all`` the result
   equals the monitoring experiment's "ours" at the same seed).
3. **With transfer**:

   * ``skill``: the source model is trained as the monitoring experiment trains it
     on the source task at this seed (its training split, epoch selection on its
     validation split); its Encoder and Decoder are copied into a new model with a
     fresh NSP (:func:`~lfd_drake.learning.transfer.skill_transfer_model`), which is
     fine-tuned on the limited target demos at ``lr_scale`` (0.2) x the learning rate
     for the same number of epochs, with the same epoch selection; the goal HMM is
     fitted on the limited target demos' latents. ``freeze_epochs``
     (``--freeze-epochs K``) holds the copied Encoder and Decoder fixed for the
     first K epochs (only the fresh NSP learns), then fine-tunes all modules;
     K >= epochs keeps the copied Encoder as it is. 0, the thesis's procedure,
     is the default.
   * ``object``: the model is trained from scratch on the union of the source's
     training split and the limited target demos
     (:func:`~lfd_drake.learning.transfer.object_transfer_demos`), epoch selection
     on the target's validation positives (the thesis trains "the model on the
     combined data": one skill, two objects); the goal HMM, which monitors the
     target object, is fitted on the limited target demos' latents
     (``object_hmm="target"``, the default), or on the union's
     (``object_hmm="combined"``, ``--object-hmm combined``: its threshold and
     terminal states are then mostly the source object's; measured on box1 / box2 /
     sqr1 at 2 demos, 5 seeds: 2 positive / 1 negative pairs against 2 / 0 for
     ``target``, which at 20 seeds has 7 / 0 of 12 and every pair's mean higher).
   * ``domain`` (perceptual domain adaptation, 8.3; pairs: every task that has
     target-domain features, by default ``rgb``, the ImageNet-CNN features of the
     unsegmented colour image from ``lfd-drake dataset features``): the source
     model is trained as the monitoring experiment trains "ours" on the task's
     PCAE features (full training split, epoch selection); a new Encoder on the
     target-domain features is trained with an MSE loss to reproduce the source
     Encoder's latents of the same frames of the **limited** training demos
     (:class:`~lfd_drake.learning.domain.DomainAdaptedEncoder`, lowest validation
     MSE kept). Its latents are classified by a goal HMM chosen by
     ``domain_hmm`` (``--domain-hmm``): ``source`` (default) - the source goal
     HMM unchanged, terminal states and success threshold included (thesis 8.3:
     "the rest of the model is reused"); ``refit`` - a goal HMM (and threshold)
     fitted on the adapted latents of the limited target-domain training demos,
     with the HMM seed of the other arms. "Without
     transfer" is the thesis model trained from scratch on the target-domain
     features of the limited demos (``scratch:rgb``). The limit counts the
     target-domain training demos; the source domain keeps its full training
     split (the premise of 8.3: demos were recorded with the source sensor).
     Domain records also hold ``source_accuracy`` (the source model and HMM on
     the source-domain test demos), the held-out latent MSE of the adapted and
     of an untrained encoder, and ``domain_settings`` (``hmm`` variant and
     ``version`` of the adaptation code, checked on resume like ``settings``).

4. Accuracy on the target's test positives + near-misses (normal threshold; the
   optimal one is stored too).

Effects (Tables 8.1 / 8.2): per pair and limit, the accuracies with and without
transfer over the seeds both have are compared by
:func:`~lfd_drake.learning.transfer.compare_accuracies`, by default Welch's
two-sided t-test, ``p < 0.05`` (the thesis does not name its test); positive /
negative / no significant effect are counted per limit.

Seeding: everything from ``numpy.random.default_rng([seed, crc32(task), k])`` as in
the monitoring experiment (k = 0 split, 1 near-misses, 2 model, 3 HMM, 4 the order
the limits take the training positives in), so a result depends only on (arm,
source, target, limit, seed) and the settings.

Outputs under ``OUT`` (several settings may share one OUT; their ``scratch`` results
are then computed once):

* ``results.jsonl``: one JSON object per (arm, target, limit, seed), appended by the
  parent process (flush + fsync). A re-run skips finished ones; ``force`` recomputes
  the requested ones; failures go to ``errors.jsonl`` and are retried next time.
* ``summary_{setting}.json``, ``table_{setting}.txt`` (Table 8.1 / 8.2 and the
  per-pair table, also printed by the CLI) and ``fig8_2_skill.png`` /
  ``fig8_3_object.png`` / ``fig8_5_domain.png``.

One job (an arm for a target, a source and a seed, one record per limit) is
:func:`lfd_drake.experiments.transfer_jobs.run_transfer_job`; the results loop is
:func:`lfd_drake.experiments.runner.run_resumable`; the summaries, tables and
figures are in :mod:`lfd_drake.experiments.transfer_report`.
"""

from __future__ import annotations

import contextlib
import json
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lfd_drake.execution import Job, JobResult
from lfd_drake.experiments.common import (
    json_safe,
    out_lock,
    resolve_seeds,
)
from lfd_drake.experiments.runner import RESULTS_FILE, Resumable, run_resumable
from lfd_drake.experiments.settings import (
    MODES,
    SOURCE_FEATURES,
    TransferRun,
    TransferSettings,
    upgrade_stored_settings,
)
from lfd_drake.experiments.tasks import TaskData, load_tasks
from lfd_drake.experiments.transfer_jobs import (
    TransferJob,
    make_pairs,
    run_transfer_job,
    scratch_method,
)
from lfd_drake.experiments.transfer_report import (
    FIGURES,
    format_transfer_tables,
    limit_key,
    plot_transfer,
    record_key,
    summarize_transfer,
)
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.transfer import (
    SIGNIFICANCE_TESTS,
    parse_limits,
)

__all__ = ["SETTINGS", "run_transfer"]

#: Transfer settings of thesis chapter 8.
SETTINGS: tuple[str, ...] = ("skill", "object", "domain")


# --------------------------------------------------------------------------- driver

#: A requested record: (target, method, seed, limit key).
Key = tuple[str, str, int, int]
#: What computes it: (arm, target, source, target features).
Arm = tuple[str, str, str, str]


def _crashed(res: JobResult) -> dict[str, Any]:
    """A failed record for a job whose worker raised or died."""
    method, task, _ = res.key.split("|")
    return {
        "task": task,
        "method": method,
        "seed": res.seed,
        "error": res.error,
        "traceback": res.traceback,
    }


def _chosen(setting: str | Sequence[str]) -> list[str]:
    if isinstance(setting, str):
        setting = [s.strip() for s in setting.split(",") if s.strip()]
    chosen = list(dict.fromkeys(setting))
    bad = [s for s in chosen if s not in SETTINGS]
    if bad or not chosen:
        raise ValueError(f"unknown setting(s) {bad or chosen}; expected {SETTINGS}")
    return chosen


def _load_pairs(
    run: TransferRun, settings: TransferSettings, chosen: list[str]
) -> tuple[list[TaskData], dict[str, dict[str, TaskData]], dict[str, list]]:
    """The tasks (of the requested sets and modes), the tasks by features (the
    PCAE domain and the target domain of ``domain``) and the pairs per setting."""
    sets = run.sets
    if isinstance(sets, str):
        sets = [s for s in sets.split(",") if s.strip()]
    tasks = load_tasks(run.data, sets, only_agreeing=settings.only_agreeing)
    modes = run.modes
    if modes is not None:
        if isinstance(modes, str):
            modes = [m.strip() for m in modes.split(",") if m.strip()]
        unknown = sorted(set(modes) - set(MODES))
        if unknown:
            raise ValueError(f"unknown mode(s) {unknown}; expected {list(MODES)}")
        tasks = [t for t in tasks if t.mode in modes]
    by_name = {t.name: t for t in tasks}
    data = {SOURCE_FEATURES: by_name}
    pairs = {s: make_pairs(tasks, s) for s in chosen if s != "domain"}
    if "domain" in chosen:
        feats = run.domain_features
        if feats == SOURCE_FEATURES:
            raise ValueError(f"domain_features must differ from {SOURCE_FEATURES!r}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # sets without side-car
            try:
                target_tasks = load_tasks(
                    run.data, sets, only_agreeing=settings.only_agreeing, features=feats
                )
            except ValueError as e:
                raise ValueError(
                    f"{run.data}: the domain setting found no sets with "
                    f"{feats} features ({e}); compute them with "
                    f"`lfd-drake dataset features {run.data} --kinds {feats}`"
                ) from e
        data[feats] = {t.name: t for t in target_tasks if t.name in by_name}
        pairs["domain"] = [(n, n) for n in by_name if n in data[feats]]
    pairs = {s: pairs[s] for s in chosen}
    if not any(pairs.values()):
        raise ValueError(
            f"{run.data}: no {'/'.join(chosen)} transfer pairs among the sets "
            f"{sorted(by_name)}"
        )
    return tasks, data, pairs


def _wanted(
    pairs: dict[str, list],
    seeds: list[int],
    limits: list[int | None],
    domain_features: str,
) -> dict[Key, Arm]:
    """Requested records and what computes each (the transfer arm of a pair, and
    the ``scratch`` arm of its target, shared by the settings)."""
    wanted: dict[Key, Arm] = {}
    for s, ps in pairs.items():
        feats = domain_features if s == "domain" else SOURCE_FEATURES
        for src, tgt in ps:
            for seed in seeds:
                for lim in limits:
                    k = limit_key(lim)
                    wanted[(tgt, f"{s}:{src}", seed, k)] = (s, tgt, src, feats)
                    scratch = ("scratch", tgt, "", feats)
                    wanted[(tgt, scratch_method(feats), seed, k)] = scratch
    return wanted


def _check_record(
    r: dict[str, Any],
    arm_of: dict[Key, Arm],
    data: dict[str, dict[str, TaskData]],
    settings: TransferSettings,
    results_path: Path,
) -> bool:
    """A stored record can be reused only if its settings (the arm's own too) and
    data are today's; raises ``ValueError`` naming the difference otherwise."""
    key = record_key(r)
    arm, tgt, src, feats = arm_of[key]
    settings_dict = json_safe(settings.to_dict())
    fp = data[feats][tgt].fingerprint
    sfp = data[SOURCE_FEATURES][src].fingerprint if src else None
    # Domain, object and skill records also depend on their arm's own settings
    # (records of the first adaptation code have none; object records without
    # them fitted the goal HMM on the union; skill records without them froze
    # nothing).
    arm_stored, arm_now = None, None
    if arm == "domain":
        arm_stored, arm_now = (
            r.get("domain_settings"),
            json_safe(settings.domain_dict()),
        )
    elif arm == "object":
        arm_stored = {
            "hmm": "combined",
            "source_train": "split",
            **r.get("object_settings", {}),
        }
        arm_now = json_safe(settings.object_dict())
    elif arm == "skill":
        arm_stored = {
            "freeze_epochs": 0,
            "source_train": "split",
            "select_copy": False,
            **r.get("skill_settings", {}),
        }
        arm_now = json_safe(settings.skill_dict())
    arm_ok = arm_stored == arm_now
    stored_settings = upgrade_stored_settings(r.get("settings"))
    if (
        stored_settings == settings_dict
        and arm_ok
        and r.get("data_fingerprint") == fp
        and r.get("source_fingerprint") == sfp
    ):
        return True
    same_settings = stored_settings == settings_dict
    what = "data" if same_settings and arm_ok else "settings"
    stored, now = stored_settings, settings_dict
    hint = ""
    if what == "data":
        stored = {
            "data": r.get("data_fingerprint"),
            "source": r.get("source_fingerprint"),
        }
        now = {"data": fp, "source": sfp}
        hint = (
            " (the sets changed since: re-recorded, or still being recorded when "
            "that run read them)"
        )
    elif not arm_ok:
        stored, now = arm_stored, arm_now
        if same_settings and isinstance(arm_stored, dict):
            if "hmm" in arm_now and ({**arm_stored, "hmm": arm_now["hmm"]} == arm_now):
                # only the goal-HMM variant differs
                hint = f" (--{arm}-hmm {arm_stored['hmm']} reads them)"
            elif arm == "skill":
                hint = (
                    f" (--freeze-epochs {arm_stored.get('freeze_epochs')} reads them)"
                )
    raise ValueError(
        f"{results_path} holds {key} computed with other {what} "
        f"(stored {stored}; now {now}){hint}; pass force "
        "(--force) to recompute or use another output directory"
    )


def _resumable(
    out_dir: Path,
    arm_of: dict[Key, Arm],
    data: dict[str, dict[str, TaskData]],
    settings: TransferSettings,
) -> Resumable[Key]:
    """The resumable loop (:mod:`lfd_drake.experiments.runner`): the missing
    records grouped into jobs (arm, target, source, features, seed), seed-major
    (a stopped run leaves complete seeds behind)."""

    def plan(todo: list[Key]) -> list[Job]:
        limits: dict[tuple[str, str, str, str, int], list[int | None]] = {}
        for key in todo:
            arm, tgt, src, feats = arm_of[key]
            lim = None if key[3] == 0 else key[3]
            limits.setdefault((arm, tgt, src, feats, key[2]), []).append(lim)
        jobs = [
            TransferJob(
                arm,
                tgt,
                seed,
                src,
                tuple(sorted(lims, key=lambda x: -(x or 10**9))),
                feats,
            )
            for (arm, tgt, src, feats, seed), lims in limits.items()
        ]
        jobs.sort(key=lambda j: (j.seed, j.target, j.arm != "scratch", j.source))
        return [
            Job(
                key=f"{j.method}|{j.target}|{j.seed}",
                fn=run_transfer_job,
                kwargs={
                    "job": j,
                    "target": data[j.features][j.target],
                    "source": data[SOURCE_FEATURES].get(j.source),
                    "settings": settings,
                },
                seed=j.seed,
            )
            for j in jobs
        ]

    return Resumable(
        out_dir=out_dir,
        experiment="transfer",
        wanted=list(arm_of),
        record_key=record_key,
        plan=plan,
        unpack=lambda res: res.value if res.ok else [_crashed(res)],
        describe=lambda r: f"{r['method']} -> {r['task']} / seed {r['seed']}",
        reusable=lambda r: _check_record(
            r, arm_of, data, settings, out_dir / RESULTS_FILE
        ),
    )


def run_transfer(
    settings: TransferSettings, run: TransferRun, *, progress: bool = False
) -> dict[str, dict[str, Any]]:
    """Run the transfer experiment(s) (see the module docstring) and write
    ``run.out``.

    ``settings``: what every result depends on (stored with each record).
    ``run``: ``setting`` (``"skill"``, ``"object"``, ``"domain"`` or several, a
    list or ``"skill,object"``; they share the ``scratch`` results), ``limits``
    (target data limits, ``"all,10,5,2"``), ``modes`` (keep only tasks of these
    modes), ``domain_features`` (the target domain of ``domain``: a side-car kind
    of ``lfd-drake dataset features``; sets without it are left out), ``test`` /
    ``alpha`` (the significance test of the effects), ``summary_only`` (compute
    nothing; summarise the records ``results.jsonl`` has so far, also while
    another run is appending to it), and as for
    :func:`~lfd_drake.experiments.monitoring.run_monitoring` the data, output,
    seeds, ``force``, figures and workers (the results do not depend on them).

    Returns ``{setting: summary}`` (also ``out/summary_{setting}.json``), each with
    ``run``: ``computed`` / ``skipped`` / ``failed`` records, ``seconds``, ``errors``.
    """
    t_start = time.perf_counter()
    execution = run.execution()
    chosen = _chosen(run.setting)
    if run.test not in SIGNIFICANCE_TESTS:
        raise ValueError(
            f"unknown test {run.test!r}; expected {sorted(SIGNIFICANCE_TESTS)}"
        )
    limits = run.limits
    limit_list = parse_limits(limits if isinstance(limits, str) else list(limits))
    seed_list = resolve_seeds(run.seeds, run.first_seed)
    tasks, data, pairs = _load_pairs(run, settings, chosen)
    arm_of = _wanted(pairs, seed_list, limit_list, run.domain_features)
    out_dir = Path(run.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    # summary_only: no lock (a run may be appending), nothing rewritten or run.
    lock = (
        contextlib.nullcontext() if run.summary_only else out_lock(out_dir, "transfer")
    )
    with lock:
        outcome = run_resumable(
            _resumable(out_dir, arm_of, data, settings),
            execution=execution,
            force=run.force,
            summary_only=run.summary_only,
            progress="transfer" if progress else False,
        )
        run_info = {
            "summary_only": bool(run.summary_only),
            "records_total": len(arm_of),
            "computed": outcome.computed,
            "skipped": outcome.skipped,
            "failed": len(outcome.failed),
            "errors": [
                {k: r.get(k) for k in ("task", "method", "seed", "error")}
                for r in outcome.failed
            ],
        }
        mode_of = {t.name: t.mode for t in tasks}
        records = list(outcome.records.values())
        summaries = {}
        for s in chosen:
            summary = summarize_transfer(
                records,
                s,
                pairs[s],
                mode_of,
                limit_list,
                seed_list,
                run.test,
                run.alpha,
                scratch_method=scratch_method(
                    run.domain_features if s == "domain" else SOURCE_FEATURES
                ),
            )
            run_info["seconds"] = time.perf_counter() - t_start
            summaries[s] = _write_summary(summary, s, settings, run, dict(run_info))
    return summaries


def _write_summary(
    summary: dict[str, Any],
    setting: str,
    settings: TransferSettings,
    run: TransferRun,
    run_info: dict[str, Any],
) -> dict[str, Any]:
    """Complete the summary of ``setting`` (settings, files, run) and write its
    JSON, table and figure."""
    out_dir = Path(run.out)
    summary["features"] = run.domain_features if setting == "domain" else None
    summary["settings"] = json_safe(settings.to_dict())
    if setting == "domain":
        summary["domain_settings"] = json_safe(settings.domain_dict())
    if setting == "object":
        summary["object_settings"] = json_safe(settings.object_dict())
    if setting == "skill":
        summary["skill_settings"] = json_safe(settings.skill_dict())
    summary["data_dir"] = str(run.data)
    files = {"results": RESULTS_FILE, "table": f"table_{setting}.txt"}
    if run.plots:
        plot_transfer(summary, out_dir / FIGURES[setting])
        files["figure"] = FIGURES[setting]
    summary["files"] = files
    summary["run"] = run_info
    summary = json_safe(summary)
    atomic_write_text(
        out_dir / f"summary_{setting}.json",
        json.dumps(summary, indent=2, allow_nan=False) + "\n",
    )
    atomic_write_text(out_dir / f"table_{setting}.txt", format_transfer_tables(summary))
    return summary
