"""The monitoring experiment of thesis chapter 6 (Table 6.1, Figures 6.1-6.2, 6.4-6.5).

``lfd-drake experiment monitoring --data DIR --methods ours,pca,umap --seeds 20
--out OUT`` or :func:`run_monitoring` from Python.

Protocol (thesis 6.1 and 5.1), for every *task* (one object-skill-mode set of the
dataset), every seed and every method:

1. The task's positives are split 50 / 25 / 25 % into train / validation / test
   demonstrations by a generator seeded with (seed, task) (:func:`split_indices`);
   as many near-misses as there are test positives (all of them if the set has
   fewer) are drawn, without replacement, from the set's near-misses. Near-misses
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
   ``optimal_accuracy >= accuracy`` always holds.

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
* ``table.txt``: Table 6.1 and the per-task table (also printed by the CLI).
* ``fig6_1_normal.png``, ``fig6_2_optimal.png``: per-task bars with std error bars;
  ``fig6_4_ablation.png`` with ``ablation``; ``fig6_5_latent.png`` with
  ``plot_latent``.

Jobs run through :mod:`lfd_drake.execution` (``--backend serial|local|ray``,
``--workers N``, ``--address`` for a Ray cluster); a job whose worker crashes is
recorded as failed, the rest complete.

Heavy libraries (torch, hmmlearn, ray, matplotlib) are imported when needed, so
that importing this module for the CLI parser is cheap. No Drake here.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses as dc
import hashlib
import json
import math
import os
import sys
import time
import traceback
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.execution import single_thread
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
from lfd_drake.fileio import atomic_write_text

__all__ = [
    "ABLATION_LABELS",
    "DEFAULT_METHODS",
    "JobSpec",
    "MonitoringSettings",
    "TaskData",
    "VERDICT_FIELDS",
    "evaluate_on_test",
    "expand_methods",
    "fit_representation",
    "format_tables",
    "load_tasks",
    "method_applies",
    "monitoring_main",
    "new_goal_hmm",
    "new_representation",
    "read_results",
    "register_monitoring",
    "run_job",
    "run_monitoring",
    "split_indices",
    "summarize_results",
]

#: Methods of Table 6.1.
DEFAULT_METHODS: tuple[str, ...] = ("ours", "pca", "umap")
#: Base method names (an ablation variant is ``ours:<name>``).
BASE_METHODS: tuple[str, ...] = ("ours", "pca", "umap")
#: Train / validation / test fractions of the positives (thesis 5.1).
SPLIT_FRACTIONS: tuple[float, float, float] = (0.5, 0.25, 0.25)
#: Bar labels of Figure 6.4.
ABLATION_LABELS: dict[str, str] = {
    "normal": "Normal",
    "no_nsp": "No NSP",
    "no_decoder": "No Decoder",
    "no_decoder_no_contrastive": "No Decoder + No Neg Loss",
    "no_action": "No Action",
    "no_contrastive": "No Neg Loss",
}
MODES: tuple[str, ...] = ("keyframe", "continuous")

RESULTS_FILE = "results.jsonl"
ERRORS_FILE = "errors.jsonl"
SUMMARY_FILE = "summary.json"
TABLE_FILE = "table.txt"
FIG_NORMAL = "fig6_1_normal.png"
FIG_OPTIMAL = "fig6_2_optimal.png"
FIG_ABLATION = "fig6_4_ablation.png"
FIG_LATENT = "fig6_5_latent.png"
#: Version of the record layout in results.jsonl.
RECORD_VERSION = 1


# --------------------------------------------------------------------------- data


@dc.dataclass
class TaskData:
    """The demonstrations of one task (an object-skill-mode set).

    ``positives`` / ``near_misses`` are ``(features (T, F), actions (T, 7))`` pairs
    with the no-observation frames removed; ``*_ids`` their ``demo_index``es.
    ``fingerprint`` is a hash of all of it (results computed on other data are not
    reused).
    """

    object: str
    skill: str
    mode: str
    positives: list[tuple[np.ndarray, np.ndarray]]
    positive_ids: list[int]
    near_misses: list[tuple[np.ndarray, np.ndarray]]
    near_miss_ids: list[int]
    fingerprint: str = ""

    @property
    def name(self) -> str:
        """``"{object}_{skill}_{mode}"``, like the set's file name."""
        return f"{self.object}_{self.skill}_{self.mode}"

    def info(self) -> dict[str, Any]:
        return {
            "task": self.name,
            "object": self.object,
            "skill": self.skill,
            "mode": self.mode,
            "n_positive": len(self.positives),
            "n_near_miss": len(self.near_misses),
        }


def _fingerprint(
    pos: Sequence[tuple[np.ndarray, np.ndarray]],
    pos_ids: Sequence[int],
    nm: Sequence[tuple[np.ndarray, np.ndarray]],
    nm_ids: Sequence[int],
) -> str:
    h = hashlib.sha1()
    for tag, demos, ids in (("p", pos, pos_ids), ("n", nm, nm_ids)):
        for (x, a), i in zip(demos, ids, strict=True):
            h.update(f"{tag}{i}:{x.shape}:{a.shape};".encode())
            h.update(np.ascontiguousarray(x, dtype=np.float32).tobytes())
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def load_tasks(
    data_dir: str | os.PathLike[str],
    sets: Sequence[str] | None = None,
    *,
    only_agreeing: bool = False,
    min_frames: int = 2,
    features: str = "pcae",
) -> list[TaskData]:
    """Read the dataset directory into one :class:`TaskData` per set (Table 5.1 order).

    ``sets``: task names (``box1_open_keyframe``) to keep, in the dataset's order;
    an unknown name is a ``ValueError``. ``only_agreeing``: drop demos whose physics
    outcome disagreed with their label. Demos with fewer than ``min_frames``
    observed frames are dropped. Unreadable files / demos are warned about and
    skipped (see :mod:`lfd_drake.data.dataset`).

    ``features``: the perceptual features to learn from (thesis 6.2): ``"pcae"``
    (stored with the demos), or ``"vfh"``, ``"gasd"``, ``"rgb"`` from the side-car
    files of ``lfd-drake dataset features`` (:mod:`lfd_drake.data.features`);
    frames the re-rendered segmentation missed are dropped for the cloud
    descriptors. Without ``sets``, a set with no side-car file is skipped with a
    warning; a named set's missing side-car or demo is a ``ValueError`` naming it.
    """
    from lfd_drake.data.dataset import DatasetFileError, load_dataset
    from lfd_drake.data.features import (
        FEATURE_KINDS,
        features_path,
        load_feature_kind,
        read_sidecar,
    )

    if features not in FEATURE_KINDS:
        raise ValueError(
            f"features must be one of {list(FEATURE_KINDS)}, got {features!r}"
        )
    sidecars: dict[tuple[str, str, str], dict] = {}

    errors: list[DatasetFileError] = []
    demos = load_dataset(data_dir, clouds=False, errors=errors)
    for e in errors:
        warnings.warn(f"dataset: {e}", RuntimeWarning, stacklevel=2)
    grouped: dict[tuple[str, str, str], dict[str, list[Any]]] = {}
    dropped = 0
    for d in demos:
        if features == "pcae":
            x, valid = d.features_valid(), ~np.asarray(d.no_observation, bool)
        else:
            name = "_".join(d.set_key)
            if sets is not None and name not in {s.strip() for s in sets}:
                continue
            if d.set_key not in sidecars:
                side = features_path(data_dir, d.set_key)
                if sets is None and not side.exists():
                    warnings.warn(
                        f"{side}: no {features} features; set {name} skipped",
                        RuntimeWarning,
                        stacklevel=2,
                    )
                    sidecars[d.set_key] = {}
                else:
                    sidecars[d.set_key] = {"recs": read_sidecar(side)}
            if not sidecars[d.set_key]:
                continue
            x, valid = load_feature_kind(
                data_dir, d, features, sidecars[d.set_key]["recs"]
            )
        g = grouped.setdefault(
            d.set_key, {"pos": [], "pos_ids": [], "nm": [], "nm_ids": []}
        )
        if int(valid.sum()) < min_frames or (only_agreeing and not d.label_agrees):
            dropped += 1
            continue
        pair = (x, np.asarray(d.action, dtype=np.float64)[valid])
        if d.label == "positive":
            g["pos"].append(pair)
            g["pos_ids"].append(int(d.demo_index))
        else:
            g["nm"].append(pair)
            g["nm_ids"].append(int(d.demo_index))
    tasks = [
        TaskData(
            object=k[0],
            skill=k[1],
            mode=k[2],
            positives=g["pos"],
            positive_ids=g["pos_ids"],
            near_misses=g["nm"],
            near_miss_ids=g["nm_ids"],
            fingerprint=_fingerprint(g["pos"], g["pos_ids"], g["nm"], g["nm_ids"]),
        )
        for k, g in grouped.items()
    ]
    if sets is not None:
        wanted = [s.strip() for s in sets if s.strip()]
        by_name = {t.name: t for t in tasks}
        unknown = [s for s in wanted if s not in by_name]
        if unknown:
            raise ValueError(
                f"unknown set(s) {unknown}; {data_dir} has {sorted(by_name)}"
            )
        keep = set(wanted)
        tasks = [t for t in tasks if t.name in keep]
    if not tasks:
        raise ValueError(f"{data_dir}: no demonstration sets to run")
    return tasks


# --------------------------------------------------------------------------- seeding


def split_counts(n_positive: int) -> tuple[int, int, int]:
    """Train / validation / test sizes for ``n_positive`` positives (50 / 25 / 25 %,
    rounded half up, at least one each)."""
    if n_positive < 3:
        raise ValueError(
            f"a task needs at least 3 positives for a train/val/test split; got "
            f"{n_positive}"
        )
    n_train = max(1, int(math.floor(n_positive * SPLIT_FRACTIONS[0] + 0.5)))
    n_val = max(1, int(math.floor(n_positive * SPLIT_FRACTIONS[1] + 0.5)))
    n_test = n_positive - n_train - n_val
    if n_test < 1:
        n_train -= 1 - n_test
        n_test = 1
    return n_train, n_val, n_test


def split_indices(
    n_positive: int, n_near_miss: int, seed: int, task: str
) -> dict[str, np.ndarray]:
    """The split of one (task, seed): indices into the task's positives
    (``train``, ``val``, ``test``) and near-misses (``near_miss``: as many as
    ``test``, or all when there are fewer; without replacement). Each list is
    sorted. Deterministic in (seed, task)."""
    n_train, n_val, _ = split_counts(n_positive)
    perm = seed_stream(seed, task, 0).permutation(n_positive)
    train = np.sort(perm[:n_train])
    val = np.sort(perm[n_train : n_train + n_val])
    test = np.sort(perm[n_train + n_val :])
    k = min(test.size, int(n_near_miss))
    nm = np.sort(seed_stream(seed, task, 1).choice(int(n_near_miss), k, replace=False))
    return {"train": train, "val": val, "test": test, "near_miss": nm}


# --------------------------------------------------------------------------- methods


def _parse_method(method: str) -> tuple[str, str | None]:
    from lfd_drake.learning.representation import ABLATIONS

    base, sep, variant = method.strip().lower().partition(":")
    if base not in BASE_METHODS:
        raise ValueError(
            f"unknown method {method!r}; expected one of {list(BASE_METHODS)} or "
            f"ours:<ablation> with ablation in {sorted(ABLATIONS)}"
        )
    if not sep:
        return base, None
    if base != "ours":
        raise ValueError(f"only 'ours' has ablation variants; got {method!r}")
    if variant not in ABLATIONS:
        raise ValueError(
            f"unknown ablation {variant!r} in {method!r}; expected one of "
            f"{sorted(ABLATIONS)}"
        )
    return base, (None if variant == "normal" else variant)


def _method_name(base: str, variant: str | None) -> str:
    return base if variant is None else f"{base}:{variant}"


def method_applies(method: str, mode: str) -> bool:
    """Whether ``method`` is run on tasks of ``mode``.

    Base methods always apply. An ablation variant does not apply in a mode where
    its config equals the normal model's or an earlier variant's (in
    :data:`ABLATIONS` order): in the continuous mode the contrastive loss is off
    already, so ``no_contrastive`` is the normal model and
    ``no_decoder_no_contrastive`` is ``no_decoder`` (thesis 6.3).
    """
    from lfd_drake.learning.representation import ABLATIONS, ThesisModelConfig

    _, variant = _parse_method(method)
    if variant is None:
        return True
    seen = [dc.asdict(ThesisModelConfig.for_mode(mode))]
    for name in ABLATIONS:
        if name == "normal":
            continue
        cfg = dc.asdict(ThesisModelConfig.for_ablation(name, mode))
        if name == variant:
            return cfg not in seen
        seen.append(cfg)
    return False  # pragma: no cover - variant is a key of ABLATIONS


def expand_methods(methods: Sequence[str] | str, ablation: bool = False) -> list[str]:
    """Normalised, de-duplicated method names; with ``ablation`` the variants of
    "ours" (``ours:<name>`` for every non-normal :data:`ABLATIONS` key) are added
    after the given methods (and "ours" itself if missing, as the "Normal" bar)."""
    from lfd_drake.learning.representation import ABLATIONS

    if isinstance(methods, str):
        methods = [m for m in methods.split(",") if m.strip()]
    out: list[str] = []
    for m in methods:
        name = _method_name(*_parse_method(m))
        if name not in out:
            out.append(name)
    if ablation:
        if "ours" not in out:
            out.append("ours")
        for name in ABLATIONS:
            if name != "normal" and f"ours:{name}" not in out:
                out.append(f"ours:{name}")
    if not out:
        raise ValueError("no methods given")
    return out


# --------------------------------------------------------------------------- settings


@dc.dataclass(frozen=True)
class MonitoringSettings:
    """Settings every result depends on (stored with each record; a re-run reuses a
    record only if they match)."""

    #: Training epochs of "ours" (thesis 5.1: 400).
    epochs: int = 400
    #: Validation accuracy every this many epochs (and after the last).
    eval_every: int = 50
    #: Latent size of every method (8, as in Eteke et al. / thesis 6).
    latent_dim: int = 8
    #: Baum-Welch restarts of the goal HMM (``GoalHMM.n_init``).
    hmm_restarts: int = 3
    #: Restarts of the HMMs fitted for validation; ``None``: as ``hmm_restarts``,
    #: and the kept epoch's HMM is reused as the final goal model.
    val_hmm_restarts: int | None = None
    #: Drop demos whose physics outcome disagreed with their label.
    only_agreeing: bool = False

    def __post_init__(self) -> None:
        if self.epochs < 0:
            raise ValueError(f"epochs must be >= 0, got {self.epochs}")
        if self.eval_every < 1:
            raise ValueError(f"eval_every must be >= 1, got {self.eval_every}")
        if self.latent_dim < 1:
            raise ValueError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if self.hmm_restarts < 1:
            raise ValueError("hmm_restarts must be >= 1")
        if self.val_hmm_restarts is not None and self.val_hmm_restarts < 1:
            raise ValueError("val_hmm_restarts must be >= 1 or None")

    def to_dict(self) -> dict[str, Any]:
        d = dc.asdict(self)
        d["split"] = list(SPLIT_FRACTIONS)
        d["record_version"] = RECORD_VERSION
        return d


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


def new_representation(
    method: str, mode: str, seed: int, settings: MonitoringSettings
) -> Any:
    """An unfitted representation of ``method`` (``ours``, ``ours:<ablation>``,
    ``pca``, ``umap``) for ``mode`` with these settings, seeded by ``seed``."""
    from lfd_drake.learning.baselines import make_representation
    from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig

    base, variant = _parse_method(method)
    if base == "ours":
        cfg = ThesisModelConfig.for_ablation(
            variant or "normal",
            mode,
            latent_dim=settings.latent_dim,
            seed=seed,
            epochs=settings.epochs,
            eval_every=settings.eval_every,
        )
        return ThesisModel(cfg)
    return make_representation(base, mode, latent_dim=settings.latent_dim, seed=seed)


def new_goal_hmm(seed: int, restarts: int) -> Any:
    """The monitoring protocol's unfitted goal HMM (``restarts`` Baum-Welch
    restarts, one thread)."""
    from lfd_drake.learning.goal_model import GoalHMM

    return GoalHMM(n_init=restarts, seed=seed, n_threads=1)


#: Record fields of :func:`evaluate_on_test` that say why test demos were judged
#: as they were (fractions of the test positives / near-misses; ``None`` when there
#: are none): final state never terminal in training, score below the threshold.
VERDICT_FIELDS: tuple[str, ...] = (
    "positive_not_terminal",
    "positive_below_threshold",
    "near_miss_not_terminal",
    "near_miss_below_threshold",
)


def evaluate_on_test(
    rep: Any,
    hmm: Any,
    test: Sequence[tuple[np.ndarray, np.ndarray]],
    near_misses: Sequence[tuple[np.ndarray, np.ndarray]],
) -> dict[str, Any]:
    """The record fields of a fitted representation and goal HMM on test positives
    (should succeed) and near-misses (should fail): ``accuracy`` (normal
    threshold), ``optimal_accuracy``, ``positive_accuracy``,
    ``near_miss_accuracy`` (``None`` without near-misses), the
    :data:`VERDICT_FIELDS`, ``n_states`` and ``threshold``."""
    ev = hmm.evaluate(rep.transform_demos(test), rep.transform_demos(near_misses))

    def get(key: str) -> float | None:
        return float(ev[key]) if key in ev else None

    out: dict[str, Any] = {
        "accuracy": float(ev["accuracy"]),
        "optimal_accuracy": float(ev["optimal_accuracy"]),
        "positive_accuracy": get("positive_accuracy"),
        "near_miss_accuracy": get("negative_accuracy"),
    }
    for f in VERDICT_FIELDS:
        out[f] = get(f.replace("near_miss", "negative"))
    out["n_states"] = int(hmm.n_states_)
    out["threshold"] = float(hmm.threshold_)
    return out


def _reversal_accuracy(hmm: Any, latents: Sequence[np.ndarray]) -> float:
    """Accuracy of ``hmm`` on ``latents`` (should succeed) vs their reversals."""
    return float(hmm.evaluate(latents, [z[::-1] for z in latents])["accuracy"])


def fit_representation(
    rep: Any,
    train: Sequence[tuple[np.ndarray, np.ndarray]],
    val: Sequence[tuple[np.ndarray, np.ndarray]],
    hmm_seed: int,
    settings: MonitoringSettings,
) -> tuple[Any, Any, dict[str, Any]]:
    """Fit ``rep`` (with validation selection for the thesis model) and the goal HMM.

    Returns ``(rep, hmm, info)``; ``info`` has ``best_epoch``, ``select_history``,
    ``train_seconds`` (representation incl. selection) and ``hmm_seconds``.
    """
    from lfd_drake.learning.representation import ThesisModel

    info: dict[str, Any] = {"best_epoch": None, "select_history": None}
    t0 = time.perf_counter()
    hmm = None
    if isinstance(rep, ThesisModel):
        val_restarts = settings.val_hmm_restarts or settings.hmm_restarts
        fitted: list[Any] = []

        def select(model: ThesisModel) -> float:
            try:
                h = new_goal_hmm(hmm_seed, val_restarts).fit(
                    model.transform_demos(train)
                )
                score = _reversal_accuracy(h, model.transform_demos(val))
            except (ValueError, RuntimeError, np.linalg.LinAlgError):
                h, score = None, -1.0  # e.g. a degenerate latent early in training
            fitted.append(h)
            return score

        rep.fit(train, select_fn=select)
        info["best_epoch"] = rep.best_epoch_
        info["select_history"] = [[int(e), float(s)] for e, s in rep.select_history_]
        if settings.val_hmm_restarts is None and rep.select_history_:
            epochs = [e for e, _ in rep.select_history_]
            hmm = fitted[epochs.index(rep.best_epoch_)]
    else:
        rep.fit(train)
    t1 = time.perf_counter()
    if hmm is None:
        hmm = new_goal_hmm(hmm_seed, settings.hmm_restarts).fit(
            rep.transform_demos(train)
        )
    info["train_seconds"] = t1 - t0
    info["hmm_seconds"] = time.perf_counter() - t1
    return rep, hmm, info


def run_job(
    spec: JobSpec, task: TaskData, settings: MonitoringSettings
) -> dict[str, Any]:
    """Run one (task, method, seed) of the protocol; return its result record.

    Single-threaded (torch / BLAS / OpenMP), deterministic. A failure is returned as
    a record with an ``error`` (the traceback's last lines) instead of raised.
    """
    t_start = time.perf_counter()
    base = {
        "task": spec.task,
        "object": task.object,
        "skill": task.skill,
        "mode": task.mode,
        "method": spec.method,
        "seed": int(spec.seed),
        "settings": settings.to_dict(),
        "data_fingerprint": task.fingerprint,
    }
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
    split = split_indices(
        len(task.positives), len(task.near_misses), spec.seed, spec.task
    )
    train = [task.positives[i] for i in split["train"]]
    val = [task.positives[i] for i in split["val"]]
    test = [task.positives[i] for i in split["test"]]
    nm = [task.near_misses[i] for i in split["near_miss"]]
    model_seed = derived_seed(spec.seed, spec.task, 2)
    hmm_seed = derived_seed(spec.seed, spec.task, 3)

    rep = new_representation(spec.method, task.mode, model_seed, settings)
    rep, hmm, info = fit_representation(rep, train, val, hmm_seed, settings)

    return {
        **evaluate_on_test(rep, hmm, test, nm),
        "val_accuracy": _reversal_accuracy(hmm, rep.transform_demos(val)),
        "threshold_train_accuracy": float(hmm.threshold_accuracy_),
        "n_terminal_states": len(hmm.terminal_states_),
        "best_epoch": info["best_epoch"],
        "select_history": info["select_history"],
        "train_seconds": float(info["train_seconds"]),
        "hmm_seconds": float(info["hmm_seconds"]),
        "n_train": len(train),
        "n_val": len(val),
        "n_test": len(test),
        "n_near_miss": len(nm),
        "train_ids": [task.positive_ids[i] for i in split["train"]],
        "val_ids": [task.positive_ids[i] for i in split["val"]],
        "test_ids": [task.positive_ids[i] for i in split["test"]],
        "near_miss_ids": [task.near_miss_ids[i] for i in split["near_miss"]],
        "model_seed": model_seed,
        "hmm_seed": hmm_seed,
        "error": None,
    }


# --------------------------------------------------------------------------- files


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The complete result records of a ``results.jsonl`` (torn / bad lines skipped);
    for a key stored more than once the last record wins."""
    recs, _ = parse_lines(Path(path))
    latest: dict[tuple[str, str, int], dict[str, Any]] = {}
    for r in recs:
        latest[(r["task"], r["method"], int(r["seed"]))] = r
    return list(latest.values())


# --------------------------------------------------------------------------- summary


def summarize_results(
    records: Sequence[dict[str, Any]],
    tasks: Sequence[dict[str, Any]],
    methods: Sequence[str],
    seeds: Sequence[int],
) -> dict[str, Any]:
    """Aggregate result records (one per task, method, seed) into the summary.

    ``tasks``: :meth:`TaskData.info` dicts (order of the tables). Only records of
    the given tasks, methods and seeds without an error count.

    Layout: ``per_task[task][method] = {"normal": {mean, std, n}, "optimal": {...},
    "positive_accuracy", "near_miss_accuracy", the :data:`VERDICT_FIELDS`,
    "train_seconds", "seconds", "n_states"}`` (the last ones: means over seeds;
    ``None`` where no record has the field) and ``table_6_1[method][mode] =
    {"normal": {mean, std, n_tasks, n_seeds}, "optimal": {...}}``: the mean over
    the mode's tasks of the per-task means, and the std over seeds of the per-seed
    average over the tasks that seed has results for.
    """
    task_names = [t["task"] for t in tasks]
    mode_of = {t["task"]: t["mode"] for t in tasks}
    seed_set = {int(s) for s in seeds}
    by_key: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for r in records:
        if r.get("error") or r["task"] not in mode_of or r["method"] not in methods:
            continue
        if int(r["seed"]) not in seed_set:
            continue
        by_key.setdefault((r["task"], r["method"]), {})[int(r["seed"])] = r

    fields = {"normal": "accuracy", "optimal": "optimal_accuracy"}
    per_task: dict[str, dict[str, Any]] = {}
    for t in task_names:
        per_task[t] = {}
        for m in methods:
            runs = by_key.get((t, m))
            if not runs:
                continue
            rs = [runs[s] for s in sorted(runs)]
            entry: dict[str, Any] = {
                k: mean_std([r[f] for r in rs]) for k, f in fields.items()
            }
            for f in (
                "positive_accuracy",
                "near_miss_accuracy",
                *VERDICT_FIELDS,
                "train_seconds",
                "seconds",
                "n_states",
            ):
                entry[f] = mean_std([r.get(f) for r in rs])["mean"]
            per_task[t][m] = entry

    table: dict[str, dict[str, Any]] = {}
    for m in methods:
        table[m] = {}
        for mode in MODES:
            mode_tasks = [
                t for t in task_names if mode_of[t] == mode and m in per_task[t]
            ]
            if not mode_tasks:
                continue
            cell: dict[str, Any] = {}
            for k, f in fields.items():
                task_means = [per_task[t][m][k]["mean"] for t in mode_tasks]
                per_seed: dict[int, list[float]] = {}
                for t in mode_tasks:
                    for s, r in by_key[(t, m)].items():
                        per_seed.setdefault(s, []).append(float(r[f]))
                seed_avgs = [float(np.mean(v)) for v in per_seed.values()]
                cell[k] = {
                    "mean": float(np.mean(task_means)),
                    "std": float(np.std(seed_avgs)),
                    "n_tasks": len(mode_tasks),
                    "n_seeds": len(seed_avgs),
                }
            table[m][mode] = cell
    return {
        "methods": list(methods),
        "seeds": sorted(seed_set),
        "tasks": list(tasks),
        "per_task": per_task,
        "table_6_1": table,
    }


def format_tables(summary: dict[str, Any]) -> str:
    """Table 6.1 (methods x {normal, optimal} x {keyframe, continuous}, accuracies in
    % as mean ± std) and the per-task table, as plain text."""
    methods = summary["methods"]
    table = summary["table_6_1"]
    n_seeds = len(summary["seeds"])
    rows = [
        ["method", "normal threshold", "", "optimal threshold", ""],
        ["", "keyframe", "continuous", "keyframe", "continuous"],
    ]
    for m in methods:
        cells = [m]
        for k in ("normal", "optimal"):
            for mode in MODES:
                cells.append(pct(table.get(m, {}).get(mode, {}).get(k)))
        rows.append(cells)
    out = [
        "Table 6.1: monitoring accuracy (%) averaged over the tasks of each mode; "
        f"± std over {n_seeds} seed(s) of the task average",
        *text_grid(rows, 2),
        "",
        "Per task: accuracy (%) mean ± std over seeds (n = seeds)",
    ]
    rows = [["task", "method", "normal", "optimal", "n", "pos acc", "nm acc"]]
    for t in summary["tasks"]:
        for m in methods:
            e = summary["per_task"].get(t["task"], {}).get(m)
            if e is None:
                continue
            rows.append(
                [
                    t["task"],
                    m,
                    pct(e["normal"]),
                    pct(e["optimal"]),
                    str(e["normal"]["n"]),
                    "-"
                    if e["positive_accuracy"] is None
                    else f"{100 * e['positive_accuracy']:.1f}",
                    "-"
                    if e["near_miss_accuracy"] is None
                    else f"{100 * e['near_miss_accuracy']:.1f}",
                ]
            )
    out += text_grid(rows, 1)
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- plots


def _method_colors(methods: Sequence[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {m: cmap(i % 10) for i, m in enumerate(methods)}


def _display(method: str) -> str:
    base, variant = _parse_method(method)
    if variant is None:
        return {"ours": "Ours", "pca": "PCA", "umap": "UMAP"}[base]
    return f"Ours ({ABLATION_LABELS.get(variant, variant)})"


def plot_task_bars(summary: dict[str, Any], path: Path, threshold: str) -> None:
    """Figures 6.1 / 6.2: per-task accuracy bars (mean, std error bars) of the
    non-ablation methods, keyframe tasks left and continuous tasks right."""
    from matplotlib.figure import Figure

    methods = [m for m in summary["methods"] if ":" not in m] or summary["methods"]
    colors = _method_colors(methods)
    panels = [
        (mode, [t for t in summary["tasks"] if t["mode"] == mode]) for mode in MODES
    ]
    panels = [(mode, ts) for mode, ts in panels if ts]
    widths = [max(len(ts), 1.5) for _, ts in panels]
    fig = Figure(
        figsize=(2.0 + 0.9 * sum(widths) * max(1, len(methods) / 3), 4.2),
        layout="constrained",
    )
    axes = fig.subplots(1, len(panels), squeeze=False, width_ratios=widths)[0]
    w = 0.8 / len(methods)
    for ax, (mode, ts) in zip(axes, panels, strict=True):
        x = np.arange(len(ts))
        for j, m in enumerate(methods):
            means, stds = [], []
            for t in ts:
                e = summary["per_task"].get(t["task"], {}).get(m)
                st = e[threshold] if e else None
                means.append(100 * st["mean"] if st and st["mean"] is not None else 0)
                stds.append(100 * st["std"] if st and st["std"] is not None else 0)
            ax.bar(
                x - 0.4 + w * (j + 0.5),
                means,
                w,
                yerr=stds,
                capsize=2,
                color=colors[m],
                label=_display(m),
            )
        ax.set_xticks(x, [f"{t['object']}\n{t['skill']}" for t in ts], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(mode.capitalize())
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(f"accuracy (%), {threshold} threshold")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncols=len(methods), fontsize=8
    )
    n = len(summary["seeds"])
    fig.suptitle(f"Monitoring accuracy, {threshold} threshold ({n} seeds)")
    save_figure(fig, path)


def plot_ablation(summary: dict[str, Any], path: Path) -> None:
    """Figure 6.4: average accuracy of the normal model and its ablation variants per
    mode (normal threshold solid, optimal threshold hatched; std error bars)."""
    from matplotlib.figure import Figure

    table = summary["table_6_1"]
    variants = ["ours"] + [m for m in summary["methods"] if m.startswith("ours:")]
    panels = [
        (mode, [m for m in variants if mode in table.get(m, {})]) for mode in MODES
    ]
    panels = [(mode, ms) for mode, ms in panels if ms]
    if not panels:
        return
    fig = Figure(
        figsize=(2.0 + 1.3 * sum(len(ms) for _, ms in panels), 4.6),
        layout="constrained",
    )
    axes = fig.subplots(
        1, len(panels), squeeze=False, width_ratios=[len(ms) for _, ms in panels]
    )[0]
    for ax, (mode, ms) in zip(axes, panels, strict=True):
        x = np.arange(len(ms))
        for k, (thr, style) in enumerate(
            (("normal", {}), ("optimal", {"hatch": "//", "alpha": 0.6}))
        ):
            cells = [table[m][mode][thr] for m in ms]
            ax.bar(
                x - 0.2 + 0.4 * k,
                [100 * c["mean"] for c in cells],
                0.4,
                yerr=[100 * c["std"] for c in cells],
                capsize=2,
                color="tab:blue" if thr == "normal" else "tab:orange",
                label=f"{thr} threshold",
                **style,
            )
        labels = [
            ABLATION_LABELS.get(_parse_method(m)[1] or "normal", m).replace(
                " + ", "\n+ "
            )
            for m in ms
        ]
        ax.set_xticks(x, labels, fontsize=8, rotation=20)
        ax.set_ylim(0, 105)
        ax.set_title(mode.capitalize())
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("average accuracy (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=8)
    fig.suptitle("Ablation study (average over tasks)")
    save_figure(fig, path)


def _latent_job(
    task: TaskData, method: str, seed: int, settings: MonitoringSettings
) -> dict[str, Any]:
    """Fit ``method`` with a 2-D latent on the training split of (task, seed) and
    encode every positive demo of the task (for Figure 6.5)."""
    with single_thread():
        s2 = dc.replace(settings, latent_dim=2)
        split = split_indices(
            len(task.positives), len(task.near_misses), seed, task.name
        )
        train = [task.positives[i] for i in split["train"]]
        val = [task.positives[i] for i in split["val"]]
        rep = new_representation(
            method, task.mode, derived_seed(seed, task.name, 2), s2
        )
        # Only the final goal HMM can fail here, after the representation is fitted;
        # the plot needs the representation only.
        with contextlib.suppress(ValueError, RuntimeError):
            fit_representation(rep, train, val, derived_seed(seed, task.name, 3), s2)
        zs = rep.transform_demos(task.positives)
    return {"task": task.name, "method": method, "latents": zs}


def plot_latent(
    tasks: Sequence[TaskData],
    methods: Sequence[str],
    seed: int,
    settings: MonitoringSettings,
    path: Path,
    jobs: int = 1,
    *,
    backend: str | None = None,
    address: str | None = None,
) -> None:
    """Figure 6.5: 2-D latents of every positive frame of the open tasks (keyframe
    ones if any), one row per task and one column per method, coloured by the
    frame's normalised position in its demonstration (0 first, 1 last). Each method
    is trained with latent size 2 on the training demos of ``seed``'s split.
    ``jobs`` / ``backend`` / ``address``: see :func:`lfd_drake.execution.run_jobs`."""
    from matplotlib.figure import Figure

    from lfd_drake.execution import Job, choose_backend, run_jobs

    chosen = [t for t in tasks if t.skill == "open" and t.mode == "keyframe"]
    chosen = chosen or [t for t in tasks if t.skill == "open"] or list(tasks[:1])
    base = [m for m in methods if ":" not in m] or list(methods[:1])
    work = [(t, m) for t in chosen for m in base]
    results = run_jobs(
        [
            Job(
                f"latent/{t.name}/{m}",
                _latent_job,
                dict(task=t, method=m, seed=seed, settings=settings),
                seed=seed,
            )
            for t, m in work
        ],
        backend=choose_backend(backend, jobs, address),
        workers=jobs,
        address=address,
    )
    for r in results:
        if not r.ok:
            raise RuntimeError(f"latent plot: job {r.key} failed: {r.error}")
    got = {(r.value["task"], r.value["method"]): r.value["latents"] for r in results}
    fig = Figure(
        figsize=(3.2 * len(base) + 1.2, 3.0 * len(chosen) + 0.6), layout="constrained"
    )
    axes = fig.subplots(len(chosen), len(base), squeeze=False)
    sc = None
    for i, t in enumerate(chosen):
        for j, m in enumerate(base):
            ax = axes[i, j]
            zs = got[(t.name, m)]
            z = np.concatenate(zs, axis=0)
            pos = np.concatenate(
                [np.linspace(0.0, 1.0, len(zi)) if len(zi) > 1 else [1.0] for zi in zs]
            )
            sc = ax.scatter(
                z[:, 0], z[:, 1], c=pos, cmap="viridis", s=8, vmin=0, vmax=1
            )
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(_display(m))
            if j == 0:
                ax.set_ylabel(t.name, fontsize=8)
    if sc is not None:
        fig.colorbar(sc, ax=axes, label="position in demonstration", shrink=0.8)
    fig.suptitle(f"2-D latent space, seed {seed}")
    save_figure(fig, path)


# --------------------------------------------------------------------------- driver


def _job_cost(spec: JobSpec, mode: str) -> tuple[int, int]:
    base = spec.method.split(":")[0]
    rank = {"ours": 0, "umap": 1, "pca": 2}[base]
    return (rank, 0 if mode == "continuous" else 1)


def run_monitoring(
    data_dir: str | os.PathLike[str],
    methods: Sequence[str] | str = DEFAULT_METHODS,
    seeds: int | Sequence[int] = 20,
    out: str | os.PathLike[str] = "monitoring_out",
    jobs: int = 1,
    ablation: bool = False,
    sets: Sequence[str] | str | None = None,
    epochs: int | None = None,
    eval_every: int = 50,
    *,
    latent_dim: int = 8,
    hmm_restarts: int = 3,
    val_hmm_restarts: int | None = None,
    only_agreeing: bool = False,
    features: str = "pcae",
    first_seed: int = 0,
    force: bool = False,
    plots: bool = True,
    plot_latent_space: bool = False,
    progress: bool = False,
    backend: str | None = None,
    address: str | None = None,
) -> dict[str, Any]:
    """Run the monitoring experiment (see the module docstring) and write ``out``.

    Args:
        data_dir: dataset directory (``*.h5`` set files).
        methods: ``"ours"``, ``"pca"``, ``"umap"``, ``"ours:<ablation>"`` (a list or
            a comma-separated string).
        seeds: a count N (seeds ``first_seed .. first_seed + N - 1``) or a list.
        out: output directory (created).
        jobs: parallel workers; each job is single-threaded.
        ablation: add the ablation variants of "ours" (thesis 6.3).
        sets: task names to run (default all sets in ``data_dir``).
        epochs: training epochs of "ours" (``None``: the thesis's 400).
        eval_every: validation-accuracy period in epochs.
        latent_dim: latent size of every method.
        hmm_restarts / val_hmm_restarts: see :class:`MonitoringSettings`.
        only_agreeing: drop demos whose physics outcome disagreed with the label.
        features: perceptual features, ``pcae`` / ``vfh`` / ``gasd`` / ``rgb`` (see
            :func:`load_tasks`); use one ``out`` per kind.
        force: recompute the requested jobs even if ``results.jsonl`` has them.
        plots: write the figures; ``plot_latent_space``: also Figure 6.5.
        progress: show a tqdm progress bar (stderr).
        backend / address: where jobs run (:func:`lfd_drake.execution.run_jobs`;
            default ``local`` if ``jobs`` > 1, ``ray`` with an address, else
            ``serial``). A crashed worker fails only its job.

    Returns the summary (also written to ``out/summary.json``), with ``run``:
    ``computed`` / ``skipped`` / ``failed`` job counts, ``seconds``, ``errors``.

    Raises ``ValueError`` if ``results.jsonl`` holds a requested job computed with
    other settings or data (use ``force`` or another ``out``).
    """
    from lfd_drake.execution import Job, choose_backend, iter_jobs
    from lfd_drake.learning.representation import ThesisModelConfig

    t_start = time.perf_counter()
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    backend = choose_backend(backend, int(jobs), address)
    method_list = expand_methods(methods, ablation)
    seed_list = resolve_seeds(seeds, first_seed)
    settings = MonitoringSettings(
        epochs=ThesisModelConfig().epochs if epochs is None else int(epochs),
        eval_every=int(eval_every),
        latent_dim=int(latent_dim),
        hmm_restarts=int(hmm_restarts),
        val_hmm_restarts=val_hmm_restarts,
        only_agreeing=bool(only_agreeing),
    )
    if isinstance(sets, str):
        sets = [s for s in sets.split(",") if s.strip()]
    tasks = load_tasks(data_dir, sets, only_agreeing=only_agreeing, features=features)
    by_name = {t.name: t for t in tasks}
    specs = [
        JobSpec(t.name, m, s)
        for t in tasks
        for m in method_list
        if method_applies(m, t.mode)
        for s in seed_list
    ]
    wanted = {sp.key for sp in specs}

    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    results_path = out_dir / RESULTS_FILE
    settings_dict = json_safe(settings.to_dict())
    failed: list[dict[str, Any]] = []
    with out_lock(out_dir, "monitoring"):
        recs, damaged = parse_lines(results_path)
        if damaged:
            warnings.warn(
                f"{results_path}: dropped torn or unreadable lines",
                RuntimeWarning,
                stacklevel=2,
            )
        if force:
            recs = [
                r
                for r in recs
                if (r["task"], r["method"], int(r["seed"])) not in wanted
            ]
        if damaged or force:
            rewrite_lines(results_path, recs)
        done: set[tuple[str, str, int]] = set()
        for r in recs:
            key = (r["task"], r["method"], int(r["seed"]))
            if key not in wanted:
                continue
            fp = by_name[r["task"]].fingerprint
            if r.get("settings") != settings_dict or r.get("data_fingerprint") != fp:
                what = "data" if r.get("settings") == settings_dict else "settings"
                raise ValueError(
                    f"{results_path} holds {key} computed with other {what} "
                    f"(stored {r.get('settings')}, data {r.get('data_fingerprint')}; "
                    f"now {settings_dict}, data {fp}); pass force (--force) to "
                    "recompute or use another output directory"
                )
            done.add(key)
        todo = [sp for sp in specs if sp.key not in done]
        todo.sort(key=lambda sp: (_job_cost(sp, by_name[sp.task].mode), sp))

        computed = 0
        if todo:
            spec_of = {"/".join(map(str, sp.key)): sp for sp in todo}
            work = [
                Job(
                    k,
                    run_job,
                    dict(spec=sp, task=by_name[sp.task], settings=settings),
                    seed=sp.seed,
                )
                for k, sp in spec_of.items()
            ]
            for res in iter_jobs(
                work,
                backend=backend,
                workers=int(jobs),
                address=address,
                progress="monitoring" if progress else False,
            ):
                if res.ok:
                    rec = res.value
                else:  # the worker died: run_job itself returns its errors
                    sp = spec_of[res.key]
                    task = by_name[sp.task]
                    rec = {
                        "task": sp.task,
                        "object": task.object,
                        "skill": task.skill,
                        "mode": task.mode,
                        "method": sp.method,
                        "seed": int(sp.seed),
                        "settings": settings.to_dict(),
                        "data_fingerprint": task.fingerprint,
                        "error": res.error,
                        "traceback": (res.traceback or [])[-6:],
                    }
                if rec.get("error"):
                    failed.append(rec)
                    append_line(out_dir / ERRORS_FILE, rec)
                else:
                    append_line(results_path, rec)
                    computed += 1
        for rec in failed:
            warnings.warn(
                f"monitoring job {rec['task']} / {rec['method']} / seed {rec['seed']} "
                f"failed: {rec['error']}",
                RuntimeWarning,
                stacklevel=2,
            )

        all_recs = [
            r
            for r in read_results(results_path)
            if (r["task"], r["method"], int(r["seed"])) in wanted
        ]
        summary = summarize_results(
            all_recs, [t.info() for t in tasks], method_list, seed_list
        )
        summary["settings"] = settings_dict
        summary["data_dir"] = str(data_dir)
        summary["features"] = features
        files = {"results": RESULTS_FILE, "table": TABLE_FILE}
        if plots:
            plot_task_bars(summary, out_dir / FIG_NORMAL, "normal")
            plot_task_bars(summary, out_dir / FIG_OPTIMAL, "optimal")
            files["fig_normal"], files["fig_optimal"] = FIG_NORMAL, FIG_OPTIMAL
            if any(m.startswith("ours:") for m in method_list):
                plot_ablation(summary, out_dir / FIG_ABLATION)
                files["fig_ablation"] = FIG_ABLATION
        if plot_latent_space:
            plot_latent(
                tasks,
                method_list,
                seed_list[0],
                settings,
                out_dir / FIG_LATENT,
                jobs,
                backend=backend,
                address=address,
            )
            files["fig_latent"] = FIG_LATENT
        summary["files"] = files
        summary["run"] = {
            "jobs_total": len(specs),
            "computed": computed,
            "skipped": len(specs) - len(todo),
            "failed": len(failed),
            "errors": [
                {k: r[k] for k in ("task", "method", "seed", "error")} for r in failed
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


# --------------------------------------------------------------------------- CLI


def _run_from_args(args: argparse.Namespace) -> dict[str, Any]:
    return run_monitoring(
        args.data,
        methods=args.methods,
        seeds=args.seeds,
        out=args.out,
        jobs=args.workers,
        backend=args.backend,
        address=args.address,
        ablation=args.ablation,
        sets=args.sets,
        epochs=args.epochs,
        eval_every=args.eval_every,
        latent_dim=args.latent_dim,
        hmm_restarts=args.hmm_restarts,
        val_hmm_restarts=args.val_hmm_restarts,
        only_agreeing=args.only_agreeing,
        features=args.features,
        first_seed=args.first_seed,
        force=args.force,
        plots=not args.no_plots,
        plot_latent_space=args.plot_latent,
        progress=not (args.quiet or args.json),
    )


def monitoring_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment monitoring ...``: run, then print the tables (or the
    summary JSON with ``--json``). Returns 1 if some job failed, 2 if OUT is in use
    by another run, else 0 (bad arguments raise ``ValueError``)."""
    try:
        summary = _run_from_args(args)
    except RuntimeError as e:  # OUT locked by another run
        print(f"lfd-drake experiment monitoring: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_tables(summary), end="")
        run = summary["run"]
        print(
            f"\n{run['computed']} computed, {run['skipped']} reused, "
            f"{run['failed']} failed; results in {args.out}"
        )
    for e in summary["run"]["errors"]:
        print(
            f"error: {e['task']} / {e['method']} / seed {e['seed']}: {e['error']}",
            file=sys.stderr,
        )
    return 1 if summary["run"]["failed"] else 0


def add_training_arguments(p: argparse.ArgumentParser) -> None:
    """The representation / goal-model training options (``--epochs``,
    ``--eval-every``, ``--latent-dim``, ``--hmm-restarts``, ``--val-hmm-restarts``),
    shared by the experiments that train them."""
    p.add_argument(
        "--epochs", type=int, default=None, help="epochs of ours (default 400)"
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=50,
        help="validation accuracy every N epochs (default %(default)s)",
    )
    p.add_argument("--latent-dim", type=int, default=8, help="latent size (default 8)")
    p.add_argument(
        "--hmm-restarts", type=int, default=3, help="Baum-Welch restarts (default 3)"
    )
    p.add_argument(
        "--val-hmm-restarts",
        type=int,
        default=None,
        help="restarts of the validation HMMs (default: as --hmm-restarts, and the "
        "kept epoch's HMM is reused)",
    )


def register_monitoring(experiment_subparsers: Any) -> argparse.ArgumentParser:
    """Add ``monitoring`` to the ``experiment`` sub-parsers."""
    p = experiment_subparsers.add_parser(
        "monitoring",
        help="monitoring accuracy of ours / PCA / UMAP (thesis chapter 6)",
        description=(
            "Monitoring experiment of thesis 6.1: per task and seed, a 50/25/25 "
            "split of the positives, the representation fitted on the training "
            "demos, a goal HMM on their latents, accuracy on the test positives and "
            "as many near-misses, with the normal and the optimal threshold. "
            "Resumable: finished jobs in OUT/results.jsonl are skipped."
        ),
    )
    p.add_argument("--data", required=True, metavar="DIR", help="dataset directory")
    p.add_argument("--out", required=True, metavar="OUT", help="output directory")
    p.add_argument(
        "--methods",
        default=",".join(DEFAULT_METHODS),
        help="comma-separated: ours, pca, umap, ours:<ablation> (default %(default)s)",
    )
    p.add_argument(
        "--seeds", type=int, default=20, help="number of seeds (default %(default)s)"
    )
    p.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument(
        "--sets", default=None, help="comma-separated task names (default: all)"
    )
    p.add_argument(
        "--ablation", action="store_true", help="add the ablation variants of ours"
    )
    add_training_arguments(p)
    p.add_argument(
        "--only-agreeing",
        action="store_true",
        help="drop demos whose physics outcome disagreed with their label",
    )
    p.add_argument(
        "--features",
        default="pcae",
        choices=("pcae", "vfh", "gasd", "rgb"),
        help="perceptual features (thesis 6.2); vfh / gasd / rgb need `lfd-drake "
        "dataset features DIR` first (default %(default)s)",
    )
    p.add_argument(
        "--force", action="store_true", help="recompute finished (task, method, seed)"
    )
    p.add_argument("--plot-latent", action="store_true", help="also Figure 6.5")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print summary.json")
    from lfd_drake.execution import add_backend_arguments

    add_backend_arguments(p)
    p.set_defaults(func=monitoring_main)
    return p
