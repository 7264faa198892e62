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
   (:func:`~lfd_drake.experiments.monitoring.split_indices`: 50 / 25 / 25 % of its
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
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses as dc
import json
import sys
import time
import traceback
import warnings
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.execution import add_backend_arguments, backend_options, single_thread
from lfd_drake.experiments.common import (
    append_line,
    derived_seed,
    json_safe,
    mean_std,
    out_lock,
    parse_lines,
    pct,
    resolve_seeds,
    rewrite_lines,
    save_figure,
    seed_stream,
    text_grid,
)
from lfd_drake.experiments.monitoring import (
    MODES,
    VERDICT_FIELDS,
    MonitoringSettings,
    TaskData,
    add_training_arguments,
    evaluate_on_test,
    fit_representation,
    load_tasks,
    new_goal_hmm,
    new_representation,
    split_indices,
)
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.transfer import (
    EFFECTS,
    FINE_TUNE_LR_SCALE,
    SIGNIFICANCE_TESTS,
    compare_accuracies,
    count_effects,
    format_limit,
    object_transfer_demos,
    parse_limits,
)

__all__ = [
    "DOMAIN_HMMS",
    "OBJECT_HMMS",
    "SETTINGS",
    "TransferJob",
    "TransferSettings",
    "format_transfer_tables",
    "make_pairs",
    "register_transfer",
    "run_transfer",
    "run_transfer_job",
    "summarize_transfer",
    "target_split",
    "transfer_main",
]

#: Transfer settings of thesis chapter 8.
SETTINGS: tuple[str, ...] = ("skill", "object", "domain")
DEFAULT_LIMITS: tuple[int | None, ...] = (None, 10, 5, 2)
RESULTS_FILE = "results.jsonl"
ERRORS_FILE = "errors.jsonl"
FIGURES = {
    "skill": "fig8_2_skill.png",
    "object": "fig8_3_object.png",
    "domain": "fig8_5_domain.png",
}
TABLE_NAMES = {"skill": "Table 8.1", "object": "Table 8.2", "domain": "Figure 8.5"}
TITLES = {
    "skill": "same object - different skill",
    "object": "same skill - different object",
    "domain": "perceptual domain adaptation",
}
#: Features of the source domain (and of the skill / object settings).
SOURCE_FEATURES = "pcae"
#: Default target domain of the domain setting (thesis 8.3: CNN features of the
#: unsegmented colour image).
DOMAIN_FEATURES = "rgb"
#: Record fields whose means :func:`summarize_transfer` reports per cell.
_VERDICT_SUMMARY: tuple[str, ...] = (
    "positive_accuracy",
    "near_miss_accuracy",
    *VERDICT_FIELDS,
)
#: Version of the record layout in results.jsonl.
RECORD_VERSION = 1
#: Stream of (seed, target) that orders the training positives for the limits.
_LIMIT_STREAM = 4
#: Goal HMMs of the domain arm: the source HMM unchanged, or one refit on the
#: adapted latents of the limited target-domain training demos.
DOMAIN_HMMS: tuple[str, ...] = ("source", "refit")
#: Goal HMM of the object arm: fitted on the limited target demos' latents
#: (``target``, the default) or on the union's (``combined``).
OBJECT_HMMS: tuple[str, ...] = ("combined", "target")
#: Version of the domain adaptation (stored in domain records' ``domain_settings``;
#: a re-run refuses records of another version). 1: target std floored at 1e-8 x
#: max, weight decay 1e-5 (records of that code lack ``domain_settings``); 2: std
#: floored at its median, weight decay 1e-2 (DomainAdaptedEncoder's defaults).
DOMAIN_VERSION = 2


# --------------------------------------------------------------------------- settings


@dc.dataclass(frozen=True)
class TransferSettings(MonitoringSettings):
    """Settings every result depends on (stored with each record; a re-run reuses a
    record only if they match): the monitoring experiment's (training epochs,
    validation period, latent size, HMM restarts, ...) and the transfer arms'."""

    #: Fine-tuning learning rate factor of skill transfer (thesis 8.1: 0.2).
    lr_scale: float = FINE_TUNE_LR_SCALE
    #: Goal HMM of the domain arm (one of :data:`DOMAIN_HMMS`). Not in
    #: :meth:`to_dict` (so the other arms' records stay valid); stored in the
    #: domain records' ``domain_settings`` instead.
    domain_hmm: str = "source"
    #: Goal HMM of the object arm (one of :data:`OBJECT_HMMS`). Not in
    #: :meth:`to_dict` either; stored in the object records' ``object_settings``
    #: (records without it are ``combined``, the default before ``target``).
    object_hmm: str = "target"
    #: Epochs the skill arm holds the copied Encoder / Decoder fixed before
    #: fine-tuning them (0: the thesis's procedure). Not in :meth:`to_dict`;
    #: stored in the skill records' ``skill_settings`` (records without it: 0).
    freeze_epochs: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.lr_scale > 0:
            raise ValueError(f"lr_scale must be > 0, got {self.lr_scale}")
        if int(self.freeze_epochs) != self.freeze_epochs or self.freeze_epochs < 0:
            raise ValueError(
                f"freeze_epochs must be a non-negative integer, got "
                f"{self.freeze_epochs}"
            )
        if self.object_hmm not in OBJECT_HMMS:
            raise ValueError(
                f"object_hmm must be one of {OBJECT_HMMS}, got {self.object_hmm!r}"
            )
        if self.domain_hmm not in DOMAIN_HMMS:
            raise ValueError(
                f"domain_hmm must be one of {DOMAIN_HMMS}, got {self.domain_hmm!r}"
            )

    def monitoring(self) -> MonitoringSettings:
        """The monitoring experiment's settings with the same values."""
        return MonitoringSettings(
            **{f.name: getattr(self, f.name) for f in dc.fields(MonitoringSettings)}
        )

    def to_dict(self) -> dict[str, Any]:
        d = {**self.monitoring().to_dict(), "lr_scale": self.lr_scale}
        d["record_version"] = RECORD_VERSION
        return d

    def domain_dict(self) -> dict[str, Any]:
        """The domain arm's own settings (its records' ``domain_settings``)."""
        return {"hmm": self.domain_hmm, "version": DOMAIN_VERSION}

    def refits_goal_hmm(self, arm: str) -> bool:
        """Whether ``arm``'s goal HMM (and threshold) is fitted on the limited
        target demos' latents: ``domain`` with ``domain_hmm="refit"``, ``object``
        with ``object_hmm="target"``."""
        return (arm == "domain" and self.domain_hmm == "refit") or (
            arm == "object" and self.object_hmm == "target"
        )

    def object_dict(self) -> dict[str, Any]:
        """The object arm's own settings (its records' ``object_settings``)."""
        return {"hmm": self.object_hmm}

    def skill_dict(self) -> dict[str, Any]:
        """The skill arm's own settings (its records' ``skill_settings``)."""
        return {"freeze_epochs": int(self.freeze_epochs)}


@dc.dataclass(frozen=True, order=True)
class TransferJob:
    """One unit of work: an arm (``scratch``, ``skill``, ``object``, ``domain``) for
    a target, (a source) and a seed, computing the given limits (``None`` = all);
    one record per limit. The skill and domain arms' source model is trained once
    per job. ``features``: the target's perceptual features (``pcae``, or the
    target domain's, e.g. ``rgb``, for ``domain`` and its ``scratch``)."""

    arm: str
    target: str
    seed: int
    source: str = ""
    limits: tuple[int | None, ...] = ()
    features: str = SOURCE_FEATURES

    @property
    def method(self) -> str:
        """The record's ``method``: ``scratch`` (``scratch:{features}`` off the
        PCAE domain) or ``{arm}:{source}``."""
        if self.arm == "scratch":
            return _scratch_method(self.features)
        return f"{self.arm}:{self.source}"


def _scratch_method(features: str) -> str:
    return "scratch" if features == SOURCE_FEATURES else f"scratch:{features}"


def _limit_key(limit: int | None) -> int:
    return 0 if limit is None else int(limit)


def _rec_key(r: dict[str, Any]) -> tuple[str, str, int, int]:
    lim = r.get("limit")
    return (r["task"], r["method"], int(r["seed"]), _limit_key(lim))


# --------------------------------------------------------------------------- pairs


def make_pairs(tasks: Sequence[TaskData], setting: str) -> list[tuple[str, str]]:
    """Ordered (source, target) task pairs of ``setting`` among ``tasks``: skill -
    same object and mode, different skill; object - same skill and mode, different
    object. In the tasks' order."""
    if setting not in ("skill", "object"):
        raise ValueError(f"pairs are defined for 'skill' and 'object', not {setting!r}")
    pairs = []
    for s in tasks:
        for t in tasks:
            if s is t or s.mode != t.mode:
                continue
            if setting == "skill" and s.object == t.object and s.skill != t.skill:
                pairs.append((s.name, t.name))
            if setting == "object" and s.skill == t.skill and s.object != t.object:
                pairs.append((s.name, t.name))
    return pairs


# --------------------------------------------------------------------------- one job


def target_split(task: TaskData, seed: int) -> dict[str, np.ndarray]:
    """The monitoring split of (task, seed) plus ``order``: the training indices in
    the seeded order the limits take them in (``order[:limit]``)."""
    split = split_indices(len(task.positives), len(task.near_misses), seed, task.name)
    perm = seed_stream(seed, task.name, _LIMIT_STREAM).permutation(split["train"].size)
    return {**split, "order": split["train"][perm]}


def _limited_indices(split: dict[str, np.ndarray], limit: int | None) -> np.ndarray:
    order = split["order"]
    return np.sort(order if limit is None else order[: int(limit)])


def _pretrain_source(
    source: TaskData, seed: int, ms: MonitoringSettings, keep_hmm: bool = False
) -> tuple[Any, ...]:
    """The source model of the skill and domain arms: the monitoring experiment's
    "ours" on the source task at this seed (training split, epoch selection on
    validation). Returns ``(model, info)``, or ``(model, goal HMM, info)`` with
    ``keep_hmm``."""
    split = split_indices(
        len(source.positives), len(source.near_misses), seed, source.name
    )
    train = [source.positives[i] for i in split["train"]]
    val = [source.positives[i] for i in split["val"]]
    rep = new_representation(
        "ours", source.mode, derived_seed(seed, source.name, 2), ms
    )
    rep, hmm, info = fit_representation(
        rep, train, val, derived_seed(seed, source.name, 3), ms
    )
    out = {
        "source_best_epoch": info["best_epoch"],
        "source_train_seconds": float(info["train_seconds"]),
        "n_source_train": len(train),
        "source_train_ids": [source.positive_ids[i] for i in split["train"]],
    }
    return (rep, hmm, out) if keep_hmm else (rep, out)


def _check_paired(source: TaskData, target: TaskData) -> None:
    """The domain arm needs the same demos, frame by frame, in both domains."""
    if source.positive_ids != target.positive_ids or [
        len(x) for x, _ in source.positives
    ] != [len(x) for x, _ in target.positives]:
        raise ValueError(
            f"{target.name}: the {SOURCE_FEATURES} and target-domain positives are "
            "not the same demos with the same frames"
        )
    if source.near_miss_ids != target.near_miss_ids:
        raise ValueError(f"{target.name}: the two domains' near-misses differ")


def _adapt_domain(
    source_model: Any,
    train: tuple[list[Any], list[Any]],
    val: tuple[list[Any], list[Any]],
    test: tuple[list[Any], list[Any]],
    seed: int,
    settings: TransferSettings,
) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """Domain arm, one limit: a target-domain Encoder trained to mimic the source
    model's latents on the limited paired training demos (the epoch with the
    lowest validation MSE kept); ``train`` / ``val`` / ``test``: (target-domain,
    source-domain) demo lists. Returns ``(encoder, info, extra record fields)``
    with the held-out latent MSE of the adapted and of an untrained encoder."""
    from lfd_drake.learning.domain import DomainAdaptedEncoder

    t0 = time.perf_counter()
    adapted = DomainAdaptedEncoder(source_model, epochs=settings.epochs, seed=seed).fit(
        *train, validation=val
    )
    seconds = time.perf_counter() - t0
    fresh = DomainAdaptedEncoder(source_model, epochs=0, seed=seed).fit(*train)
    info = {"best_epoch": adapted.best_epoch_, "select_history": None}
    info["train_seconds"] = seconds
    extra = {
        "lr": float(adapted.lr),
        "test_latent_mse": adapted.latent_mse(*test),
        "test_latent_mse_untrained": fresh.latent_mse(*test),
    }
    return adapted, info, extra


def _source_train(source: TaskData, seed: int) -> tuple[list[Any], list[int]]:
    split = split_indices(
        len(source.positives), len(source.near_misses), seed, source.name
    )
    return (
        [source.positives[i] for i in split["train"]],
        [source.positive_ids[i] for i in split["train"]],
    )


def run_transfer_job(
    job: TransferJob,
    target: TaskData,
    source: TaskData | None,
    settings: TransferSettings,
) -> list[dict[str, Any]]:
    """Run one :class:`TransferJob`; return one record per limit.

    Single-threaded, deterministic. A failure is returned as one record with an
    ``error`` (and no ``limit``) instead of raised.
    """
    from lfd_drake.learning.transfer import skill_transfer_model

    base = {
        "task": job.target,
        "method": job.method,
        "arm": job.arm,
        "source": job.source or None,
        "target": job.target,
        "object": target.object,
        "skill": target.skill,
        "mode": target.mode,
        "seed": int(job.seed),
        "settings": settings.to_dict(),
        "data_fingerprint": target.fingerprint,
        "source_fingerprint": source.fingerprint if source is not None else None,
    }
    if job.arm not in ("scratch", "skill", "object", "domain"):
        return [{**base, "error": f"ValueError: unknown arm {job.arm!r}"}]
    base["features"] = job.features
    if job.arm != "scratch" and (source is None or source.mode != target.mode):
        return [{**base, "error": "ValueError: transfer needs a source of the mode"}]
    ms = settings.monitoring()
    out = []
    try:
        with single_thread(), warnings.catch_warnings():
            # Few target frames make the HMM fall back to fewer states (a warning).
            warnings.simplefilter("ignore", RuntimeWarning)
            split = target_split(target, job.seed)
            val = [target.positives[i] for i in split["val"]]
            test = [target.positives[i] for i in split["test"]]
            nm = [target.near_misses[i] for i in split["near_miss"]]
            model_seed = derived_seed(job.seed, target.name, 2)
            hmm_seed = derived_seed(job.seed, target.name, 3)
            shared: dict[str, Any] = {}
            source_model = None
            if job.arm == "skill":
                assert source is not None
                t0 = time.perf_counter()
                source_model, shared = _pretrain_source(source, job.seed, ms)
                shared["source_seconds"] = time.perf_counter() - t0
                shared["skill_settings"] = settings.skill_dict()
            elif job.arm == "object":
                assert source is not None
                src_train, src_ids = _source_train(source, job.seed)
                shared = {
                    "n_source_train": len(src_train),
                    "source_train_ids": src_ids,
                    "object_settings": settings.object_dict(),
                }
            elif job.arm == "domain":
                assert source is not None
                _check_paired(source, target)
                t0 = time.perf_counter()
                source_model, source_hmm, shared = _pretrain_source(
                    source, job.seed, ms, keep_hmm=True
                )
                shared["source_seconds"] = time.perf_counter() - t0
                src_val = [source.positives[i] for i in split["val"]]
                src_test = [source.positives[i] for i in split["test"]]
                src_nm = [source.near_misses[i] for i in split["near_miss"]]
                # The source model and HMM in their own domain: the ceiling.
                src_ev = evaluate_on_test(source_model, source_hmm, src_test, src_nm)
                shared["source_accuracy"] = src_ev["accuracy"]
                shared["source_optimal_accuracy"] = src_ev["optimal_accuracy"]
                shared["domain_settings"] = settings.domain_dict()
            for limit in job.limits:
                t0 = time.perf_counter()
                idx = _limited_indices(split, limit)
                tgt_train = [target.positives[i] for i in idx]
                train = tgt_train
                extra: dict[str, Any] = {}
                if job.arm == "domain":
                    rep, info, extra = _adapt_domain(
                        source_model,
                        (tgt_train, [source.positives[i] for i in idx]),
                        (val, src_val),
                        (test, src_test),
                        model_seed,
                        settings,
                    )
                    hmm = source_hmm
                else:
                    rep = new_representation("ours", target.mode, model_seed, ms)
                    if job.arm == "skill":
                        rep = skill_transfer_model(
                            source_model,
                            rep.config,
                            lr_scale=settings.lr_scale,
                            freeze_epochs=settings.freeze_epochs,
                        )
                    elif job.arm == "object":
                        train = object_transfer_demos(src_train, tgt_train)
                    rep, hmm, info = fit_representation(rep, train, val, hmm_seed, ms)
                    extra["lr"] = float(rep.config.lr)
                if settings.refits_goal_hmm(job.arm):
                    t1 = time.perf_counter()
                    hmm = new_goal_hmm(hmm_seed, settings.hmm_restarts).fit(
                        rep.transform_demos(tgt_train)
                    )
                    extra["hmm_seconds"] = time.perf_counter() - t1
                rec = {
                    **base,
                    **shared,
                    "limit": limit,
                    **evaluate_on_test(rep, hmm, test, nm),
                    **extra,
                    "best_epoch": info["best_epoch"],
                    "select_history": info["select_history"],
                    "train_seconds": float(info["train_seconds"]),
                    "n_target_train": len(tgt_train),
                    "n_train": len(train),
                    "n_val": len(val),
                    "n_test": len(test),
                    "n_near_miss": len(nm),
                    "target_train_ids": [target.positive_ids[i] for i in idx],
                    "test_ids": [target.positive_ids[i] for i in split["test"]],
                    "near_miss_ids": [
                        target.near_miss_ids[i] for i in split["near_miss"]
                    ],
                    "model_seed": model_seed,
                    "hmm_seed": hmm_seed,
                    "error": None,
                }
                rec["seconds"] = time.perf_counter() - t0
                out.append(rec)
    except Exception as exc:  # noqa: BLE001 - reported as a failed job
        tb = traceback.format_exc().strip().splitlines()
        return [
            *out,
            {**base, "error": f"{type(exc).__name__}: {exc}", "traceback": tb[-6:]},
        ]
    return out


def _crashed(res: Any) -> dict[str, Any]:
    """A failed record for a job whose worker raised or died."""
    method, task, _ = res.key.split("|")
    return {
        "task": task,
        "method": method,
        "seed": res.seed,
        "error": res.error,
        "traceback": res.traceback,
    }


# --------------------------------------------------------------------------- summary


def _cell_effects(cells: Sequence[dict[str, Any]], key: str) -> dict[str, int]:
    """Counts of the effects of the cells' ``key`` tests, and ``untested``: cells
    without one (fewer than 2 seeds on a side)."""
    tested = [c[key] for c in cells if key in c and c[key]["p_value"] is not None]
    return {**count_effects(tested), "untested": len(cells) - len(tested)}


def summarize_transfer(
    records: Sequence[dict[str, Any]],
    setting: str,
    pairs: Sequence[tuple[str, str]],
    modes: dict[str, str],
    limits: Sequence[int | None],
    seeds: Sequence[int],
    test: str = "welch",
    alpha: float = 0.05,
    scratch_method: str = "scratch",
) -> dict[str, Any]:
    """Per pair and limit: accuracy with / without transfer (mean, std over seeds,
    ``ddof = 0``), the test's p-value and the effect; per limit (all modes and each
    mode) the counts of positive / negative / no significant effect, and
    ``untested``: pairs with fewer than 2 seeds (no test). Only seeds with both
    results count (so the comparison stays paired by split).

    Each cell also has the optimal-threshold accuracies (``optimal_with`` /
    ``optimal_without``, thesis 6.1: the best threshold for the test set, so the
    representation's ranking alone) with their ``optimal_test``, and ``verdicts``:
    the mean fractions, with and without transfer, of test positives accepted
    (``positive_accuracy``), of near-misses rejected (``near_miss_accuracy``) and
    the :data:`~lfd_drake.experiments.monitoring.VERDICT_FIELDS` (``None`` for
    records written before those fields existed). ``optimal_counts`` counts the
    effects on the optimal-threshold accuracy as ``counts`` does."""
    seed_set = {int(s) for s in seeds}
    got: dict[tuple[str, str, int, int], dict[str, Any]] = {}
    for r in records:
        if r.get("error") or int(r["seed"]) not in seed_set:
            continue
        got[_rec_key(r)] = r
    per_pair = []
    for src, tgt in pairs:
        entry: dict[str, Any] = {
            "source": src,
            "target": tgt,
            "mode": modes[tgt],
            "limits": {},
        }
        method = f"{setting}:{src}"
        for lim in limits:
            k = _limit_key(lim)
            both = sorted(
                s
                for s in seed_set
                if (tgt, method, s, k) in got and (tgt, scratch_method, s, k) in got
            )
            w = [got[(tgt, method, s, k)] for s in both]
            wo = [got[(tgt, scratch_method, s, k)] for s in both]
            cell: dict[str, Any] = {
                "with": mean_std(r["accuracy"] for r in w),
                "without": mean_std(r["accuracy"] for r in wo),
                "seeds": both,
                "n_target_train": wo[0]["n_target_train"] if both else None,
                # Ranking alone (thesis 6.1's optimal threshold) and the verdicts'
                # reasons: where an effect comes from (representation or threshold).
                "optimal_with": mean_std(r.get("optimal_accuracy") for r in w),
                "optimal_without": mean_std(r.get("optimal_accuracy") for r in wo),
                "verdicts": {
                    f: {
                        "with": mean_std(r.get(f) for r in w)["mean"],
                        "without": mean_std(r.get(f) for r in wo)["mean"],
                    }
                    for f in _VERDICT_SUMMARY
                },
            }
            if both:
                cell["test"] = compare_accuracies(
                    [r["accuracy"] for r in w], [r["accuracy"] for r in wo], test, alpha
                ).to_dict()
                opt_w = [r.get("optimal_accuracy") for r in w]
                opt_wo = [r.get("optimal_accuracy") for r in wo]
                if None not in opt_w and None not in opt_wo:
                    cell["optimal_test"] = compare_accuracies(
                        opt_w, opt_wo, test, alpha
                    ).to_dict()
            entry["limits"][format_limit(lim)] = cell
        per_pair.append(entry)
    counts: dict[str, dict[str, dict[str, int]]] = {"all": {}}
    optimal_counts: dict[str, dict[str, dict[str, int]]] = {}
    for mode in MODES:
        if any(p["mode"] == mode for p in per_pair):
            counts[mode] = {}
    for lim in limits:
        name = format_limit(lim)
        for group in counts:
            cells = [p["limits"][name] for p in per_pair if group in ("all", p["mode"])]
            counts[group][name] = _cell_effects(cells, "test")
            optimal_counts.setdefault(group, {})[name] = _cell_effects(
                cells, "optimal_test"
            )
    return {
        "setting": setting,
        "title": TITLES[setting],
        "test": test,
        "test_name": SIGNIFICANCE_TESTS[test],
        "alpha": alpha,
        "limits": [format_limit(x) for x in limits],
        "seeds": sorted(seed_set),
        "pairs": per_pair,
        "counts": counts,
        "optimal_counts": optimal_counts,
    }


def _short(task: str) -> str:
    return task.rsplit("_", 1)[0]


def _pair_label(summary: dict[str, Any], p: dict[str, Any]) -> str:
    if summary["setting"] == "domain":
        return f"{_short(p['target'])}: {SOURCE_FEATURES} -> {summary.get('features')}"
    return f"{_short(p['source'])} -> {_short(p['target'])}"


def _change(v: dict[str, Any] | None) -> str:
    """``"without -> with"`` in % (rounded), or ``"-"``."""
    if not v or v.get("with") is None or v.get("without") is None:
        return "-"
    return f"{100 * v['without']:.0f} -> {100 * v['with']:.0f}"


def format_transfer_tables(summary: dict[str, Any]) -> str:
    """Table 8.1 / 8.2 (effect counts per limit, per mode group; the same counts on
    the optimal-threshold accuracy) and the per-pair table (accuracy % with /
    without, difference, p, effect, optimal-threshold accuracies, positives
    accepted and near-misses rejected), as plain text."""
    setting = summary["setting"]
    limits = summary["limits"]
    n_seeds = len(summary["seeds"])
    out = [
        f"{TABLE_NAMES[setting]} ({summary['title']}): pairs by effect of transfer "
        f"on monitoring accuracy; {summary['test_name']}, p < {summary['alpha']}, "
        f"over up to {n_seeds} seed(s)"
    ]
    label = {
        "positive": "Positive transfer",
        "negative": "Negative transfer",
        "none": "No significant effect",
    }
    for group, by_lim in summary["counts"].items():
        rows = [[f"data limit ({group} modes)" if group == "all" else group, *limits]]
        for eff in EFFECTS:
            rows.append([label[eff], *(str(by_lim[lim][eff]) for lim in limits)])
        if any(by_lim[lim].get("untested") for lim in limits):
            rows.append(
                [
                    "Untested (< 2 seeds)",
                    *(str(by_lim[lim].get("untested", 0)) for lim in limits),
                ]
            )
        out += ["", *text_grid(rows, 1)]
    opt_counts = summary.get("optimal_counts", {}).get("all")
    if opt_counts:
        rows = [["optimal threshold (all modes)", *limits]]
        for eff in EFFECTS:
            rows.append([label[eff], *(str(opt_counts[lim][eff]) for lim in limits)])
        out += [
            "",
            "The same counts on the optimal-threshold accuracy (the test set's best "
            "threshold: the representation's ranking alone, thesis 6.1):",
            *text_grid(rows, 1),
        ]
    out += [
        "",
        "Per pair: accuracy (%) mean ± std over seeds; opt: optimal-threshold "
        "accuracy (%), mean; pos / nm: test positives accepted / near-misses "
        "rejected (%), without -> with",
    ]
    rows = [
        [
            "source -> target",
            "mode",
            "limit",
            "n",
            "without",
            "with",
            "diff",
            "p",
            "effect",
            "opt without",
            "opt with",
            "pos",
            "nm",
        ]
    ]
    for p in summary["pairs"]:
        for lim in limits:
            c = p["limits"][lim]
            t = c.get("test")
            rows.append(
                [
                    _pair_label(summary, p),
                    p["mode"],
                    lim,
                    str(c["with"]["n"]),
                    pct(c["without"]),
                    pct(c["with"]),
                    "-" if t is None else f"{100 * t['diff']:+.1f}",
                    "-" if t is None or t["p_value"] is None else f"{t['p_value']:.3f}",
                    "" if t is None or t["effect"] == "none" else t["effect"],
                    pct(c.get("optimal_without"), std=False),
                    pct(c.get("optimal_with"), std=False),
                    _change(c.get("verdicts", {}).get("positive_accuracy")),
                    _change(c.get("verdicts", {}).get("near_miss_accuracy")),
                ]
            )
    out += text_grid(rows, 1)
    return "\n".join(out) + "\n"


def plot_transfer(summary: dict[str, Any], path: Path) -> None:
    """Figures 8.2 / 8.3 / 8.5: one panel per unordered task pair (and mode), the
    two directions in blue and red; light bars without transfer, dark bars with;
    x: target data limits; std error bars; a star marks a significant effect."""
    from matplotlib.figure import Figure

    groups: dict[tuple[str, frozenset[str]], list[dict[str, Any]]] = {}
    for p in summary["pairs"]:
        # Domain: one panel per object (its skills); else per unordered pair.
        names = (
            (p["target"].split("_")[0],)
            if summary["setting"] == "domain"
            else (p["source"], p["target"])
        )
        groups.setdefault((p["mode"], frozenset(names)), []).append(p)
    if not groups:
        return
    keys = sorted(groups, key=lambda k: (MODES.index(k[0]), sorted(k[1])))
    ncol = min(4, len(keys))
    nrow = -(-len(keys) // ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.4 * nrow + 0.6), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    limits = summary["limits"]
    # Seeds per limit (the most any arm of any pair has there): when they differ,
    # each tick says its own.
    n_at = {
        lim: max(
            (
                int(p["limits"][lim][arm]["n"] or 0)
                for p in summary["pairs"]
                for arm in ("with", "without")
            ),
            default=0,
        )
        for lim in limits
    }
    same_n = len(set(n_at.values())) <= 1
    colors = [("#9ecae1", "#08519c"), ("#fcae91", "#a50f15")]
    for ax, key in zip(axes.flat, keys, strict=False):
        ps = sorted(groups[key], key=lambda p: p["target"])
        x = np.arange(len(limits))
        w = 0.8 / (2 * len(ps))
        for j, p in enumerate(ps):
            light, dark = colors[j % 2]
            name = _pair_label(summary, p)
            for k, (arm, col) in enumerate((("without", light), ("with", dark))):
                cells = [p["limits"][lim][arm] for lim in limits]
                ax.bar(
                    x - 0.4 + w * (2 * j + k + 0.5),
                    [100 * (c["mean"] or 0) for c in cells],
                    w,
                    yerr=[100 * (c["std"] or 0) for c in cells],
                    capsize=2,
                    color=col,
                    label=f"{name}, {'transfer' if arm == 'with' else 'no transfer'}",
                )
            # A star over the transfer bar marks a significant effect.
            for i, lim in enumerate(limits):
                t = p["limits"][lim].get("test")
                if t and t["effect"] != "none":
                    c = p["limits"][lim]["with"]
                    ax.text(
                        x[i] - 0.4 + w * (2 * j + 1.5),
                        min(100 * (c["mean"] + c["std"]) + 1, 101),
                        "*",
                        ha="center",
                        fontsize=10,
                    )
        ticks = ["No limit" if lim == "all" else lim for lim in limits]
        if not same_n:
            ticks = [
                f"{t}\n(n={n_at[lim]})" for t, lim in zip(ticks, limits, strict=True)
            ]
        ax.set_xticks(x, ticks)
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
        names = sorted({_short(t) for t in key[1]})
        ax.set_title(f"{' / '.join(names)} ({key[0]})", fontsize=9)
        ax.legend(
            fontsize=6,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.1 if same_n else -0.2),
            ncols=2,
        )
    for ax in list(axes.flat)[len(keys) :]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("accuracy (%)")
    fig.suptitle(
        f"Transfer, {summary['title']}: accuracy at target data limits "
        + (f"({len(summary['seeds'])} seeds)" if same_n else "(n: seeds per limit)")
    )
    save_figure(fig, path)


# --------------------------------------------------------------------------- driver


def _domain_unavailable() -> str:
    """Why ``--setting domain`` cannot run yet (or ``""`` when it can)."""
    missing = []
    try:
        import lfd_drake.learning.domain  # noqa: F401
    except ImportError:
        missing.append(
            "lfd_drake.learning.domain (an Encoder on RGB-CNN features trained to "
            "mimic the source Encoder's latent, thesis 8.3)"
        )
    import inspect

    if "features" not in inspect.signature(load_tasks).parameters:
        missing.append(
            "load_tasks(features=...) to read a second feature domain (RGB CNN "
            "features) of the same demonstrations"
        )
    if missing:
        return "the domain setting needs: " + "; ".join(missing)
    return ""


def run_transfer(
    data_dir: str | PathLike[str],
    setting: str | Sequence[str] = "skill",
    limits: str | Sequence[int | str | None] = DEFAULT_LIMITS,
    seeds: int | Sequence[int] = 20,
    out: str | PathLike[str] = "transfer_out",
    jobs: int = 1,
    sets: Sequence[str] | str | None = None,
    modes: Sequence[str] | str | None = None,
    epochs: int | None = None,
    eval_every: int = 50,
    *,
    latent_dim: int = 8,
    hmm_restarts: int = 3,
    val_hmm_restarts: int | None = None,
    lr_scale: float = FINE_TUNE_LR_SCALE,
    domain_features: str = DOMAIN_FEATURES,
    domain_hmm: str = "source",
    object_hmm: str = "target",
    freeze_epochs: int = 0,
    only_agreeing: bool = False,
    test: str = "welch",
    alpha: float = 0.05,
    first_seed: int = 0,
    force: bool = False,
    plots: bool = True,
    progress: bool = False,
    backend: str | None = None,
    address: str | None = None,
    summary_only: bool = False,
) -> dict[str, dict[str, Any]]:
    """Run the transfer experiment(s) (see the module docstring) and write ``out``.

    ``setting``: ``"skill"``, ``"object"``, ``"domain"`` or several (a list or
    ``"skill,object"``; they share the ``scratch`` results). ``limits``: target data
    limits (``"all,10,5,2"``). ``modes``: keep only tasks of these modes.
    ``domain_features``: the target domain of ``domain`` (a side-car kind of
    ``lfd-drake dataset features``; sets without it are left out).
    ``domain_hmm``: the domain arm's goal HMM, ``source`` or ``refit`` (see the
    module docstring). ``object_hmm``: the object arm's goal HMM, fitted on the
    limited target demos' latents (``target``, default) or on the union's
    (``combined``). ``freeze_epochs``: epochs the skill arm holds the copied
    Encoder / Decoder fixed before fine-tuning them (0, default: the thesis's).
    ``jobs`` / ``backend`` / ``address``: the workers, backend (``serial``,
    ``local``, ``ray``; default: ``local`` for ``jobs > 1``) and Ray cluster of
    :func:`lfd_drake.execution.iter_jobs`; the results do not depend on them.
    ``summary_only``: compute nothing; summarise the records ``results.jsonl``
    has so far (also while another run is appending to it) into the summaries,
    tables and figures. The other
    arguments are as for :func:`~lfd_drake.experiments.monitoring.run_monitoring`.

    Returns ``{setting: summary}`` (also ``out/summary_{setting}.json``), each with
    ``run``: ``computed`` / ``skipped`` / ``failed`` records, ``seconds``, ``errors``.
    """
    from tqdm import tqdm

    from lfd_drake.execution import Job, choose_backend, iter_jobs

    t_start = time.perf_counter()
    backend = choose_backend(backend, int(jobs), address)
    if isinstance(setting, str):
        setting = [s.strip() for s in setting.split(",") if s.strip()]
    chosen = list(dict.fromkeys(setting))
    bad = [s for s in chosen if s not in SETTINGS]
    if bad or not chosen:
        raise ValueError(f"unknown setting(s) {bad or chosen}; expected {SETTINGS}")
    if "domain" in chosen and (why := _domain_unavailable()):
        raise NotImplementedError(why)
    if test not in SIGNIFICANCE_TESTS:
        raise ValueError(
            f"unknown test {test!r}; expected {sorted(SIGNIFICANCE_TESTS)}"
        )
    limit_list = parse_limits(limits if isinstance(limits, str) else list(limits))
    seed_list = resolve_seeds(seeds, first_seed)
    settings = TransferSettings(
        epochs=400 if epochs is None else int(epochs),
        eval_every=int(eval_every),
        latent_dim=int(latent_dim),
        hmm_restarts=int(hmm_restarts),
        val_hmm_restarts=val_hmm_restarts,
        only_agreeing=bool(only_agreeing),
        lr_scale=float(lr_scale),
        domain_hmm=str(domain_hmm),
        object_hmm=str(object_hmm),
        freeze_epochs=int(freeze_epochs),
    )
    if isinstance(sets, str):
        sets = [s for s in sets.split(",") if s.strip()]
    tasks = load_tasks(data_dir, sets, only_agreeing=only_agreeing)
    if modes is not None:
        if isinstance(modes, str):
            modes = [m.strip() for m in modes.split(",") if m.strip()]
        unknown = sorted(set(modes) - set(MODES))
        if unknown:
            raise ValueError(f"unknown mode(s) {unknown}; expected {list(MODES)}")
        tasks = [t for t in tasks if t.mode in modes]
    by_name = {t.name: t for t in tasks}
    # Tasks by features: the PCAE domain, and the target domain of "domain".
    data = {SOURCE_FEATURES: by_name}
    pairs = {s: make_pairs(tasks, s) for s in chosen if s != "domain"}
    if "domain" in chosen:
        if domain_features == SOURCE_FEATURES:
            raise ValueError(f"domain_features must differ from {SOURCE_FEATURES!r}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # sets without side-car
            try:
                target_tasks = load_tasks(
                    data_dir,
                    sets,
                    only_agreeing=only_agreeing,
                    features=domain_features,
                )
            except ValueError as e:
                raise ValueError(
                    f"{data_dir}: the domain setting found no sets with "
                    f"{domain_features} features ({e}); compute them with "
                    f"`lfd-drake dataset features {data_dir} --kinds "
                    f"{domain_features}`"
                ) from e
        data[domain_features] = {t.name: t for t in target_tasks if t.name in by_name}
        pairs["domain"] = [(n, n) for n in by_name if n in data[domain_features]]
    pairs = {s: pairs[s] for s in chosen}
    if not any(pairs.values()):
        raise ValueError(
            f"{data_dir}: no {'/'.join(chosen)} transfer pairs among the sets "
            f"{sorted(by_name)}"
        )

    # Requested records: (target, method, seed, limit) -> (arm, target, source,
    # target features).
    wanted: dict[tuple[str, str, int, int], tuple[str, str, str, str]] = {}
    for s in chosen:
        feats = domain_features if s == "domain" else SOURCE_FEATURES
        for src, tgt in pairs[s]:
            for seed in seed_list:
                for lim in limit_list:
                    k = _limit_key(lim)
                    wanted[(tgt, f"{s}:{src}", seed, k)] = (s, tgt, src, feats)
                    scratch = ("scratch", tgt, "", feats)
                    wanted[(tgt, _scratch_method(feats), seed, k)] = scratch

    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    results_path = out_dir / RESULTS_FILE
    settings_dict = json_safe(settings.to_dict())
    domain_dict = json_safe(settings.domain_dict())
    object_dict = json_safe(settings.object_dict())
    skill_dict = json_safe(settings.skill_dict())
    failed: list[dict[str, Any]] = []
    computed = 0
    summaries: dict[str, dict[str, Any]] = {}
    # summary_only: no lock (a run may be appending), nothing rewritten or run.
    lock = contextlib.nullcontext() if summary_only else out_lock(out_dir, "transfer")
    with lock:
        recs, damaged = parse_lines(results_path)
        if damaged and not summary_only:
            warnings.warn(
                f"{results_path}: dropped torn or unreadable lines",
                RuntimeWarning,
                stacklevel=2,
            )
        if force and not summary_only:
            recs = [r for r in recs if _rec_key(r) not in wanted]
        if (damaged or force) and not summary_only:
            rewrite_lines(results_path, recs)
        done: set[tuple[str, str, int, int]] = set()
        for r in recs:
            key = _rec_key(r)
            if key not in wanted:
                continue
            arm, tgt, src, feats = wanted[key]
            fp = data[feats][tgt].fingerprint
            sfp = by_name[src].fingerprint if src else None
            # Domain, object and skill records also depend on their arm's own
            # settings (records of the first adaptation code have none; object
            # records without them fitted the goal HMM on the union; skill
            # records without them froze nothing).
            arm_stored, arm_now = None, None
            if arm == "domain":
                arm_stored, arm_now = r.get("domain_settings"), domain_dict
            elif arm == "object":
                arm_stored = r.get("object_settings", {"hmm": "combined"})
                arm_now = object_dict
            elif arm == "skill":
                arm_stored = r.get("skill_settings", {"freeze_epochs": 0})
                arm_now = skill_dict
            arm_ok = arm_stored == arm_now
            if (
                r.get("settings") != settings_dict
                or not arm_ok
                or r.get("data_fingerprint") != fp
                or r.get("source_fingerprint") != sfp
            ):
                same_settings = r.get("settings") == settings_dict
                what = "data" if same_settings and arm_ok else "settings"
                stored, now = r.get("settings"), settings_dict
                hint = ""
                if what == "data":
                    stored = {
                        "data": r.get("data_fingerprint"),
                        "source": r.get("source_fingerprint"),
                    }
                    now = {"data": fp, "source": sfp}
                    hint = (
                        " (the sets changed since: re-recorded, or still being "
                        "recorded when that run read them)"
                    )
                elif not arm_ok:
                    stored, now = arm_stored, arm_now
                    if same_settings and isinstance(arm_stored, dict):
                        if "hmm" in arm_now and (
                            {**arm_stored, "hmm": arm_now["hmm"]} == arm_now
                        ):  # only the goal-HMM variant differs
                            hint = f" (--{arm}-hmm {arm_stored['hmm']} reads them)"
                        elif arm == "skill":
                            k = arm_stored.get("freeze_epochs")
                            hint = f" (--freeze-epochs {k} reads them)"
                raise ValueError(
                    f"{results_path} holds {key} computed with other {what} "
                    f"(stored {stored}; now {now}){hint}; pass force "
                    "(--force) to recompute or use another output directory"
                )
            done.add(key)
        # Group the missing records into jobs (arm, target, source, features, seed).
        todo_limits: dict[tuple[str, str, str, str, int], list[int | None]] = {}
        for key, (arm, tgt, src, feats) in wanted.items():
            if key in done:
                continue
            lim = None if key[3] == 0 else key[3]
            todo_limits.setdefault((arm, tgt, src, feats, key[2]), []).append(lim)
        todo = [
            TransferJob(
                arm,
                tgt,
                seed,
                src,
                tuple(sorted(lims, key=lambda x: -(x or 10**9))),
                feats,
            )
            for (arm, tgt, src, feats, seed), lims in todo_limits.items()
        ]
        # Seed-major order: a stopped run leaves complete seeds behind.
        todo.sort(key=lambda j: (j.seed, j.target, j.arm != "scratch", j.source))
        jobs_list = [
            Job(
                key=f"{j.method}|{j.target}|{j.seed}",
                fn=run_transfer_job,
                kwargs={
                    "job": j,
                    "target": data[j.features][j.target],
                    "source": by_name.get(j.source),
                    "settings": settings,
                },
                seed=j.seed,
            )
            for j in todo
        ]
        n_todo = sum(len(j.limits) for j in todo)
        if todo and not summary_only:
            bar = tqdm(
                total=n_todo, desc="transfer", disable=not progress, file=sys.stderr
            )
            try:
                for res in iter_jobs(
                    jobs_list,
                    backend=backend,
                    workers=jobs,
                    address=address,
                ):
                    got = res.value if res.ok else [_crashed(res)]
                    for rec in got:
                        if rec.get("error"):
                            failed.append(rec)
                            append_line(out_dir / ERRORS_FILE, rec)
                        else:
                            append_line(results_path, rec)
                            computed += 1
                            bar.update(1)
            finally:
                bar.close()
        for rec in failed:
            warnings.warn(
                f"transfer job {rec['method']} -> {rec['task']} / seed {rec['seed']} "
                f"failed: {rec['error']}",
                RuntimeWarning,
                stacklevel=2,
            )
        recs, _ = parse_lines(results_path)
        latest = {_rec_key(r): r for r in recs if _rec_key(r) in wanted}
        mode_of = {t.name: t.mode for t in tasks}
        for s in chosen:
            summary = summarize_transfer(
                list(latest.values()),
                s,
                pairs[s],
                mode_of,
                limit_list,
                seed_list,
                test,
                alpha,
                scratch_method=_scratch_method(
                    domain_features if s == "domain" else SOURCE_FEATURES
                ),
            )
            summary["features"] = domain_features if s == "domain" else None
            summary["settings"] = settings_dict
            if s == "domain":
                summary["domain_settings"] = domain_dict
            if s == "object":
                summary["object_settings"] = object_dict
            if s == "skill":
                summary["skill_settings"] = skill_dict
            summary["data_dir"] = str(data_dir)
            files = {"results": RESULTS_FILE, "table": f"table_{s}.txt"}
            if plots:
                plot_transfer(summary, out_dir / FIGURES[s])
                files["figure"] = FIGURES[s]
            summary["files"] = files
            summary["run"] = {
                "summary_only": bool(summary_only),
                "records_total": len(wanted),
                "computed": computed,
                "skipped": len(done),
                "failed": len(failed),
                "errors": [
                    {k: r.get(k) for k in ("task", "method", "seed", "error")}
                    for r in failed
                ],
                "seconds": time.perf_counter() - t_start,
            }
            summary = json_safe(summary)
            atomic_write_text(
                out_dir / f"summary_{s}.json",
                json.dumps(summary, indent=2, allow_nan=False) + "\n",
            )
            atomic_write_text(
                out_dir / f"table_{s}.txt", format_transfer_tables(summary)
            )
            summaries[s] = summary
    return summaries


# --------------------------------------------------------------------------- CLI


def _backend_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    opts = backend_options(args)
    return {
        "jobs": opts["workers"],
        "backend": opts["backend"],
        "address": opts["address"],
    }


def transfer_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment transfer ...``: run, then print the tables (or the
    summaries as JSON with ``--json``). Returns 1 if some job failed, 2 if OUT is in
    use by another run or the setting cannot run here, else 0."""
    try:
        summaries = run_transfer(
            args.data,
            setting=args.setting,
            limits=args.limits,
            seeds=args.seeds,
            out=args.out,
            **_backend_kwargs(args),
            sets=args.sets,
            modes=args.mode,
            epochs=args.epochs,
            eval_every=args.eval_every,
            latent_dim=args.latent_dim,
            hmm_restarts=args.hmm_restarts,
            val_hmm_restarts=args.val_hmm_restarts,
            lr_scale=args.lr_scale,
            domain_features=args.domain_features,
            domain_hmm=args.domain_hmm,
            object_hmm=args.object_hmm,
            freeze_epochs=args.freeze_epochs,
            only_agreeing=args.only_agreeing,
            test=args.test,
            alpha=args.alpha,
            first_seed=args.first_seed,
            force=args.force,
            summary_only=args.summary_only,
            plots=not args.no_plots,
            progress=not (args.quiet or args.json),
        )
    except (RuntimeError, NotImplementedError) as e:  # OUT locked / domain missing
        print(f"lfd-drake experiment transfer: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summaries, indent=2))
    else:
        for s in summaries.values():
            print(format_transfer_tables(s))
        run = next(iter(summaries.values()))["run"]
        print(
            f"{run['computed']} computed, {run['skipped']} reused, "
            f"{run['failed']} failed; results in {args.out}"
        )
    run = next(iter(summaries.values()))["run"]
    for e in run["errors"]:
        print(
            f"error: {e['method']} -> {e['task']} / seed {e['seed']}: {e['error']}",
            file=sys.stderr,
        )
    return 1 if run["failed"] else 0


def register_transfer(experiment_subparsers: Any) -> argparse.ArgumentParser:
    """Add ``transfer`` to the ``experiment`` sub-parsers."""
    p = experiment_subparsers.add_parser(
        "transfer",
        help="transfer learning between skills / objects / domains (thesis ch. 8)",
        description=(
            "Transfer experiments of thesis chapter 8: monitoring accuracy with and "
            "without transfer at target data limits (the number of the target's "
            "training positives), per source -> target pair; counts of positive / "
            "negative / no significant effect per limit (Tables 8.1 / 8.2). "
            "Resumable: finished records in OUT/results.jsonl are skipped."
        ),
    )
    p.add_argument(
        "--setting",
        default="skill",
        help="skill, object or domain, or several comma-separated (default skill)",
    )
    p.add_argument("--data", required=True, metavar="DIR", help="dataset directory")
    p.add_argument("--out", required=True, metavar="OUT", help="output directory")
    p.add_argument(
        "--limits",
        default="all,10,5,2",
        help="target training positives: 'all' or counts (default %(default)s)",
    )
    p.add_argument(
        "--seeds", type=int, default=20, help="number of seeds (default %(default)s)"
    )
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument(
        "--sets", default=None, help="comma-separated task names (default: all)"
    )
    p.add_argument(
        "--mode", default=None, help="keyframe and/or continuous (default: both)"
    )
    add_backend_arguments(p)
    add_training_arguments(p)
    p.add_argument(
        "--lr-scale",
        type=float,
        default=FINE_TUNE_LR_SCALE,
        help="fine-tuning learning rate factor of skill transfer (default 0.2)",
    )
    p.add_argument(
        "--domain-features",
        default=DOMAIN_FEATURES,
        help="target domain of --setting domain: a kind of `lfd-drake dataset "
        "features` (default %(default)s)",
    )
    p.add_argument(
        "--domain-hmm",
        default="source",
        choices=DOMAIN_HMMS,
        help="goal HMM of --setting domain: the source model's, unchanged "
        "(source), or one refit on the adapted latents of the limited target "
        "training demos (refit); default %(default)s",
    )
    p.add_argument(
        "--object-hmm",
        default="target",
        choices=OBJECT_HMMS,
        help="goal HMM of --setting object: fitted on the limited target demos' "
        "latents (target), or on those of the source + limited target demos the "
        "model trains on (combined); default %(default)s",
    )
    p.add_argument(
        "--freeze-epochs",
        type=int,
        default=0,
        metavar="K",
        help="--setting skill: hold the copied Encoder and Decoder fixed for the "
        "first K epochs (only the fresh NSP learns), then fine-tune all modules; "
        "K >= --epochs never changes them (default 0: the thesis's procedure)",
    )
    p.add_argument(
        "--test",
        default="welch",
        choices=sorted(SIGNIFICANCE_TESTS),
        help="significance test over seeds (default welch)",
    )
    p.add_argument(
        "--alpha", type=float, default=0.05, help="significance level (default 0.05)"
    )
    p.add_argument(
        "--only-agreeing",
        action="store_true",
        help="drop demos whose physics outcome disagreed with their label",
    )
    p.add_argument("--force", action="store_true", help="recompute finished records")
    p.add_argument(
        "--summary-only",
        action="store_true",
        help="run nothing: summarise the records in OUT so far (also during a run)",
    )
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summaries as JSON")
    p.set_defaults(func=transfer_main)
    return p
