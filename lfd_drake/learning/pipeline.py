"""The goal-model pipeline: a representation (ours / PCA / UMAP, or an ablation
variant of ours) fitted on demonstrations, a goal HMM on its latents, and their
verdicts on test demonstrations. No Drake.

Used by the monitoring and transfer experiments (their protocol, thesis 5.1 / 6.1),
by :func:`lfd_drake.rl.goal.TrainGoalModel` (the learned reward of RL) and by the
training benchmark:

- **Methods**: :func:`parse_method`, :func:`method_name`, :func:`expand_methods`
  (``"ours,pca"``, ``"ours:no_nsp"``, the ablation variants) and
  :func:`method_applies` (whether a variant differs from the normal model in a
  mode).
- **Models**: :func:`new_representation` (unfitted, seeded) and
  :func:`new_goal_hmm`.
- **Fitting**: :func:`fit_representation`: for "ours", the epoch with the best
  validation accuracy is kept, the accuracy of a goal HMM fitted on the encoded
  training demos that tells the validation positives from their reversals
  (:func:`reversal_accuracy`).
- **Evaluation**: :func:`evaluate_on_test`, the record fields of a fitted pair on
  test positives and near-misses (:data:`VERDICT_FIELDS`).

Settings, seeds and the split are in :mod:`lfd_drake.learning.pipeline_settings`
(cheap to import).
"""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from lfd_drake.learning.baselines import make_representation
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.pipeline_settings import (
    BASE_METHODS,
    DEFAULT_METHODS,
    GoalModelSettings,
)
from lfd_drake.learning.representation import (
    ABLATIONS,
    ThesisModel,
    ThesisModelConfig,
)

__all__ = [
    "BASE_METHODS",
    "DEFAULT_METHODS",
    "GoalModelSettings",
    "VERDICT_FIELDS",
    "evaluate_on_test",
    "expand_methods",
    "fit_representation",
    "method_applies",
    "method_name",
    "new_goal_hmm",
    "new_representation",
    "parse_method",
    "reversal_accuracy",
]

#: Record fields of :func:`evaluate_on_test` that say why test demos were judged
#: as they were (fractions of the test positives / near-misses; ``None`` when there
#: are none): final state never terminal in training, score below the threshold.
VERDICT_FIELDS: tuple[str, ...] = (
    "positive_not_terminal",
    "positive_below_threshold",
    "near_miss_not_terminal",
    "near_miss_below_threshold",
)

Demo = tuple[np.ndarray, np.ndarray]


# --------------------------------------------------------------------------- methods


def parse_method(method: str) -> tuple[str, str | None]:
    """``(base, variant)`` of a method name: ``"ours:no_nsp"`` -> ``("ours",
    "no_nsp")``, ``"pca"`` -> ``("pca", None)`` (``ours:normal`` is ``ours``).
    Raises ``ValueError`` for an unknown name."""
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


def method_name(base: str, variant: str | None) -> str:
    """The inverse of :func:`parse_method`."""
    return base if variant is None else f"{base}:{variant}"


def method_applies(method: str, mode: str) -> bool:
    """Whether ``method`` is run on tasks of ``mode``.

    Base methods always apply. An ablation variant does not apply in a mode where
    its config equals the normal model's or an earlier variant's (in
    :data:`ABLATIONS` order): in the continuous mode the contrastive loss is off
    already, so ``no_contrastive`` is the normal model and
    ``no_decoder_no_contrastive`` is ``no_decoder`` (thesis 6.3).
    """
    _, variant = parse_method(method)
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
    if isinstance(methods, str):
        methods = [m for m in methods.split(",") if m.strip()]
    out: list[str] = []
    for m in methods:
        name = method_name(*parse_method(m))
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


# --------------------------------------------------------------------------- models


def new_representation(
    method: str, mode: str, seed: int, settings: GoalModelSettings
) -> Any:
    """An unfitted representation of ``method`` (``ours``, ``ours:<ablation>``,
    ``pca``, ``umap``) for ``mode`` with these settings, seeded by ``seed``."""
    base, variant = parse_method(method)
    if base == "ours":
        cfg = ThesisModelConfig.for_ablation(
            variant or "normal",
            mode,
            latent_dim=settings.latent_dim,
            seed=seed,
            epochs=settings.epochs,
            eval_every=settings.eval_every,
            contrastive_margin=settings.contrastive_margin,
        )
        return ThesisModel(cfg)
    return make_representation(base, mode, latent_dim=settings.latent_dim, seed=seed)


def new_goal_hmm(seed: int, restarts: int) -> GoalHMM:
    """The monitoring protocol's unfitted goal HMM (``restarts`` Baum-Welch
    restarts, one thread)."""
    return GoalHMM(n_init=restarts, seed=seed, n_threads=1)


# --------------------------------------------------------------------------- fitting


def reversal_accuracy(hmm: GoalHMM, latents: Sequence[np.ndarray]) -> float:
    """Accuracy of ``hmm`` on ``latents`` (should succeed) vs their reversals."""
    return float(hmm.evaluate(latents, [z[::-1] for z in latents])["accuracy"])


def fit_representation(
    rep: Any,
    train: Sequence[Demo],
    val: Sequence[Demo],
    hmm_seed: int,
    settings: GoalModelSettings,
) -> tuple[Any, GoalHMM, dict[str, Any]]:
    """Fit ``rep`` (with validation selection for the thesis model) and the goal HMM.

    Returns ``(rep, hmm, info)``; ``info`` has ``best_epoch``, ``select_history``,
    ``train_seconds`` (representation incl. selection) and ``hmm_seconds``.
    """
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
                score = reversal_accuracy(h, model.transform_demos(val))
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


# --------------------------------------------------------------------------- evaluation


def evaluate_on_test(
    rep: Any,
    hmm: GoalHMM,
    test: Sequence[Demo],
    near_misses: Sequence[Demo],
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
