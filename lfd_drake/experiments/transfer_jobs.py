"""One job of the transfer experiments (:mod:`lfd_drake.experiments.transfer`):
an arm (``scratch``, ``skill``, ``object``, ``domain``) for a target task, a source
task and a seed, computing one record per target data limit
(:func:`run_transfer_job`); the target's split and the nested limited training
sets (:func:`target_split`, :func:`limited_indices`), the source model
(:func:`pretrain_source`) and the task pairs of a setting (:func:`make_pairs`).
"""

from __future__ import annotations

import dataclasses as dc
import time
import traceback
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from lfd_drake.execution import single_thread
from lfd_drake.experiments.common import derived_seed, seed_stream
from lfd_drake.experiments.settings import (
    SOURCE_FEATURES,
    MonitoringSettings,
    TransferSettings,
)
from lfd_drake.experiments.tasks import TaskData
from lfd_drake.learning.domain import DomainAdaptedEncoder
from lfd_drake.learning.pipeline import (
    evaluate_on_test,
    fit_representation,
    new_goal_hmm,
    new_representation,
)
from lfd_drake.learning.pipeline_settings import split_indices
from lfd_drake.learning.transfer import object_transfer_demos, skill_transfer_model

__all__ = [
    "LIMIT_STREAM",
    "TransferJob",
    "limited_indices",
    "make_pairs",
    "pretrain_source",
    "run_transfer_job",
    "scratch_method",
    "source_indices",
    "target_split",
]

#: Stream of (seed, target) that orders the training positives for the limits.
LIMIT_STREAM = 4

Demos = list[tuple[np.ndarray, np.ndarray]]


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
            return scratch_method(self.features)
        return f"{self.arm}:{self.source}"


def scratch_method(features: str) -> str:
    """The ``method`` of the no-transfer arm on ``features``."""
    return "scratch" if features == SOURCE_FEATURES else f"scratch:{features}"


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
    perm = seed_stream(seed, task.name, LIMIT_STREAM).permutation(split["train"].size)
    return {**split, "order": split["train"][perm]}


def limited_indices(split: dict[str, np.ndarray], limit: int | None) -> np.ndarray:
    """The sorted training indices of a :func:`target_split` at ``limit`` (``None``:
    all of them)."""
    order = split["order"]
    return np.sort(order if limit is None else order[: int(limit)])


def source_indices(
    source: TaskData, seed: int, source_train: str = "split"
) -> dict[str, np.ndarray]:
    """The source positives a source model trains on (``train``) and selects its
    epoch on (``val``): the monitoring split of (source, seed) (``split``), or
    every positive but that split's validation ones (``all``)."""
    split = split_indices(
        len(source.positives), len(source.near_misses), seed, source.name
    )
    if source_train == "all":
        rest = np.setdiff1d(np.arange(len(source.positives)), split["val"])
        return {"train": rest, "val": split["val"]}
    if source_train == "split":
        return {"train": split["train"], "val": split["val"]}
    raise ValueError(f"source_train must be 'all' or 'split', got {source_train!r}")


def pretrain_source(
    source: TaskData,
    seed: int,
    ms: MonitoringSettings,
    keep_hmm: bool = False,
    source_train: str = "split",
) -> tuple[Any, ...]:
    """The source model of the skill and domain arms: the monitoring experiment's
    "ours" on the source task at this seed, trained on the :func:`source_indices`
    of ``source_train`` (epoch selection on their ``val``). Returns ``(model,
    info)``, or ``(model, goal HMM, info)`` with ``keep_hmm``."""
    idx = source_indices(source, seed, source_train)
    train = [source.positives[i] for i in idx["train"]]
    val = [source.positives[i] for i in idx["val"]]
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
        "source_train_ids": [source.positive_ids[i] for i in idx["train"]],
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


def _source_train(
    source: TaskData, seed: int, source_train: str
) -> tuple[list[Any], list[int]]:
    """The object arm's source demos: every source positive (``all``) or the
    monitoring split's training ones (``split``)."""
    if source_train == "all":
        idx = np.arange(len(source.positives))
    else:
        idx = source_indices(source, seed, "split")["train"]
    return [source.positives[i] for i in idx], [source.positive_ids[i] for i in idx]


@dc.dataclass
class _ArmSource:
    """What an arm brings from its source task to every limit of a job: the
    source model (skill, domain), its goal HMM and the source domain's validation
    and test demos (domain), the source's training demos (object), and the record
    fields they add (``shared``)."""

    shared: dict[str, Any] = dc.field(default_factory=dict)
    model: Any = None
    hmm: Any = None
    train: Demos = dc.field(default_factory=list)
    val: Demos = dc.field(default_factory=list)
    test: Demos = dc.field(default_factory=list)


def _arm_source(
    job: TransferJob,
    target: TaskData,
    source: TaskData | None,
    split: dict[str, np.ndarray],
    settings: TransferSettings,
) -> _ArmSource:
    """The source side of ``job``'s arm (nothing for ``scratch``)."""
    ms = settings.monitoring()
    if job.arm == "skill":
        assert source is not None
        t0 = time.perf_counter()
        model, shared = pretrain_source(
            source, job.seed, ms, source_train=settings.source_train
        )
        shared["source_seconds"] = time.perf_counter() - t0
        shared["skill_settings"] = settings.skill_dict()
        return _ArmSource(shared, model)
    if job.arm == "object":
        assert source is not None
        src_train, src_ids = _source_train(source, job.seed, settings.source_train)
        shared = {
            "n_source_train": len(src_train),
            "source_train_ids": src_ids,
            "object_settings": settings.object_dict(),
        }
        return _ArmSource(shared, train=src_train)
    if job.arm == "domain":
        assert source is not None
        _check_paired(source, target)
        t0 = time.perf_counter()
        model, hmm, shared = pretrain_source(source, job.seed, ms, keep_hmm=True)
        shared["source_seconds"] = time.perf_counter() - t0
        src_val = [source.positives[i] for i in split["val"]]
        src_test = [source.positives[i] for i in split["test"]]
        src_nm = [source.near_misses[i] for i in split["near_miss"]]
        # The source model and HMM in their own domain: the ceiling.
        src_ev = evaluate_on_test(model, hmm, src_test, src_nm)
        shared["source_accuracy"] = src_ev["accuracy"]
        shared["source_optimal_accuracy"] = src_ev["optimal_accuracy"]
        shared["domain_settings"] = settings.domain_dict()
        return _ArmSource(shared, model, hmm, val=src_val, test=src_test)
    return _ArmSource()


def _limit_record(
    job: TransferJob,
    target: TaskData,
    source: TaskData | None,
    split: dict[str, np.ndarray],
    limit: int | None,
    arm: _ArmSource,
    settings: TransferSettings,
) -> dict[str, Any]:
    """The record fields of one limit of ``job`` (without the job's ``base``)."""
    t0 = time.perf_counter()
    ms = settings.monitoring()
    val = [target.positives[i] for i in split["val"]]
    test = [target.positives[i] for i in split["test"]]
    nm = [target.near_misses[i] for i in split["near_miss"]]
    model_seed = derived_seed(job.seed, target.name, 2)
    hmm_seed = derived_seed(job.seed, target.name, 3)
    idx = limited_indices(split, limit)
    tgt_train = [target.positives[i] for i in idx]
    train = tgt_train
    extra: dict[str, Any] = {}
    if job.arm == "domain":
        assert source is not None
        rep, info, extra = _adapt_domain(
            arm.model,
            (tgt_train, [source.positives[i] for i in idx]),
            (val, arm.val),
            (test, arm.test),
            model_seed,
            settings,
        )
        hmm = arm.hmm
    else:
        rep = new_representation("ours", target.mode, model_seed, ms)
        if job.arm == "skill":
            rep = skill_transfer_model(
                arm.model,
                rep.config,
                lr_scale=settings.lr_scale,
                freeze_epochs=settings.freeze_epochs,
                select_copy=settings.select_copy,
            )
        elif job.arm == "object":
            train = object_transfer_demos(arm.train, tgt_train)
        rep, hmm, info = fit_representation(rep, train, val, hmm_seed, ms)
        extra["lr"] = float(rep.config.lr)
    if settings.refits_goal_hmm(job.arm):
        t1 = time.perf_counter()
        hmm = new_goal_hmm(hmm_seed, settings.hmm_restarts).fit(
            rep.transform_demos(tgt_train)
        )
        extra["hmm_seconds"] = time.perf_counter() - t1
    rec = {
        **arm.shared,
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
        "near_miss_ids": [target.near_miss_ids[i] for i in split["near_miss"]],
        "model_seed": model_seed,
        "hmm_seed": hmm_seed,
        "error": None,
    }
    rec["seconds"] = time.perf_counter() - t0
    return rec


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
    out = []
    try:
        with single_thread(), warnings.catch_warnings():
            # Few target frames make the HMM fall back to fewer states (a warning).
            warnings.simplefilter("ignore", RuntimeWarning)
            split = target_split(target, job.seed)
            arm = _arm_source(job, target, source, split, settings)
            for limit in job.limits:
                rec = _limit_record(job, target, source, split, limit, arm, settings)
                out.append({**base, **rec})
    except Exception as exc:  # noqa: BLE001 - reported as a failed job
        tb = traceback.format_exc().strip().splitlines()
        return [
            *out,
            {**base, "error": f"{type(exc).__name__}: {exc}", "traceback": tb[-6:]},
        ]
    return out
