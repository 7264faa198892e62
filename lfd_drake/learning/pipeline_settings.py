"""What the goal-model pipeline (:mod:`lfd_drake.learning.pipeline`) is configured,
seeded and split by. Cheap to import (numpy only): the command line builds its
options from :class:`GoalModelSettings`.

- **Seeds.** :func:`seed_stream` is the generator ``k`` of a (seed, task) pair (the
  monitoring protocol's streams: 0 split, 1 near-misses, 2 model, 3 HMM, and the
  transfer experiment's limit order); :func:`derived_seed` an integer seed drawn
  from it.
- **Split** (thesis 5.1): :func:`split_counts` / :func:`split_indices`, 50 / 25 / 25
  % of a task's positives into train / validation / test and as many near-misses
  as test positives.
- **Methods and settings**: :data:`DEFAULT_METHODS`, :data:`BASE_METHODS`, and
  :class:`GoalModelSettings`, the training options of the representation and the
  goal HMM.

The dataclass fields' ``metadata`` (``help``, and where needed ``flag``,
``choices``, ``metavar``, ``parse``) describes the command-line option of the field
(see :mod:`lfd_drake.cli.options`).
"""

from __future__ import annotations

import dataclasses as dc
import math
import zlib

import numpy as np

__all__ = [
    "BASE_METHODS",
    "CONTRASTIVE_MARGINS",
    "DEFAULT_METHODS",
    "GoalModelSettings",
    "SPLIT_FRACTIONS",
    "derived_seed",
    "seed_stream",
    "split_counts",
    "split_indices",
]

#: Methods of Table 6.1.
DEFAULT_METHODS: tuple[str, ...] = ("ours", "pca", "umap")
#: Base method names (an ablation variant is ``ours:<name>``).
BASE_METHODS: tuple[str, ...] = ("ours", "pca", "umap")
#: Hinge margins of ours' contrastive term (the values of
#: ``ThesisModelConfig.contrastive_margin``, repeated here to keep this module free
#: of torch; a test checks they agree).
CONTRASTIVE_MARGINS: tuple[str, ...] = ("relative", "literal")
#: Train / validation / test fractions of the positives (thesis 5.1).
SPLIT_FRACTIONS: tuple[float, float, float] = (0.5, 0.25, 0.25)


# --------------------------------------------------------------------------- seeds


def seed_stream(seed: int, task: str, k: int) -> np.random.Generator:
    """Generator ``k`` of (seed, task), independent of every other (seed, task, k)."""
    if seed < 0:
        raise ValueError(f"seeds must be >= 0, got {seed}")
    return np.random.default_rng([int(seed), zlib.crc32(task.encode("utf-8")), int(k)])


def derived_seed(seed: int, task: str, k: int) -> int:
    """An integer seed in [0, 2**30) drawn from :func:`seed_stream`."""
    return int(seed_stream(seed, task, k).integers(1 << 30))


# --------------------------------------------------------------------------- split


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


# --------------------------------------------------------------------------- settings


@dc.dataclass(frozen=True)
class GoalModelSettings:
    """Training options of the representation and its goal HMM (the monitoring
    protocol's; :class:`lfd_drake.experiments.settings.MonitoringSettings` adds to
    them)."""

    #: Training epochs of "ours" (thesis 5.1: 400, ``ThesisModelConfig().epochs``).
    epochs: int = dc.field(
        default=400, metadata={"help": "training epochs of ours", "metavar": "N"}
    )
    #: Validation accuracy every this many epochs (and after the last).
    eval_every: int = dc.field(
        default=50,
        metadata={"help": "validation accuracy every N epochs", "metavar": "N"},
    )
    #: Latent size of every method (8, as in Eteke et al. / thesis 6).
    latent_dim: int = dc.field(default=8, metadata={"help": "latent size"})
    #: Baum-Welch restarts of the goal HMM (``GoalHMM.n_init``).
    hmm_restarts: int = dc.field(default=3, metadata={"help": "Baum-Welch restarts"})
    #: Restarts of the HMMs fitted for validation; ``None``: as ``hmm_restarts``,
    #: and the kept epoch's HMM is reused as the final goal model.
    val_hmm_restarts: int | None = dc.field(
        default=None,
        metadata={
            "help": "restarts of the validation HMMs (default: as --hmm-restarts, "
            "and the kept epoch's HMM is reused)"
        },
    )
    #: The hinge margin of ours' contrastive term in the keyframe mode
    #: (``ThesisModelConfig.contrastive_margin``): relative to the ordered batch's
    #: loss (the default) or eq. 4.2's absolute 0.01 (literal). Records stored
    #: before the option existed were computed with ``literal``.
    contrastive_margin: str = dc.field(
        default="relative",
        metadata={
            "help": "hinge margin of ours' contrastive loss (keyframe): relative to "
            "the ordered batch's loss, or the literal 0.01 of thesis eq. 4.2 "
            "(never active on standardized inputs)",
            "choices": CONTRASTIVE_MARGINS,
        },
    )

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
        if self.contrastive_margin not in CONTRASTIVE_MARGINS:
            raise ValueError(
                f"contrastive_margin must be one of {CONTRASTIVE_MARGINS}, got "
                f"{self.contrastive_margin!r}"
            )
