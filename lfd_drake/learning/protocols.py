"""Typed contracts between the learning code and the systems that use it (no Drake).

The Drake systems of :mod:`lfd_drake.rl.systems` (``LatentEncoder``, ``HmmMonitor``,
``HmmReward``, ``AddGoalMonitor``) and the experiment pipelines accept any object
with the right members, not one class; these :class:`~typing.Protocol` classes name
those members. All are ``runtime_checkable``, so ``isinstance(obj, Representation)``
checks that the members exist (not their signatures).

* :class:`Representation`: a fitted encoder from perceptual features to latents:
  :class:`~lfd_drake.learning.representation.ThesisModel`, the baselines
  :class:`~lfd_drake.learning.baselines.PcaRepresentation` and
  :class:`~lfd_drake.learning.baselines.UmapRepresentation`, and
  :class:`~lfd_drake.learning.domain.DomainAdaptedEncoder`.
* :class:`TrainableRepresentation`: a :class:`Representation` that is fitted on
  demonstrations (``fit(demos, validation, select_fn)``): the thesis model and the
  baselines (:func:`~lfd_drake.learning.baselines.make_representation`). The domain
  encoder is fitted on *paired* demonstrations instead.
* :class:`HmmParameters`: the parameters of a diagonal-covariance Gaussian HMM, as
  hmmlearn's ``GaussianHMM`` holds them (what
  :class:`~lfd_drake.learning.goal_model.ForwardFilter` and
  :mod:`lfd_drake.learning.reward` read).
* :class:`GoalModel`: what the goal monitor asks of a fitted goal model
  (:class:`~lfd_drake.learning.goal_model.GoalHMM`).
* :class:`StateValues`: the per-state values of the reward
  (:class:`~lfd_drake.learning.reward.MrpValues`).
* :class:`FeatureExtractor`: skill-agnostic features of a raw observation
  (:class:`~lfd_drake.learning.pcae.PcaeFeatures` of clouds,
  :class:`~lfd_drake.perception.rgb_features.RgbCnnFeatures` of images).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # only for annotations: goal_model needs nothing from here
    from lfd_drake.learning.goal_model import ForwardFilter, MonitorResult

__all__ = [
    "FeatureExtractor",
    "GoalModel",
    "HmmParameters",
    "Representation",
    "StateValues",
    "TrainableRepresentation",
]


@runtime_checkable
class Representation(Protocol):
    """A fitted map from perceptual features ``x`` (T, D) to latents ``z`` (T, d).

    ``input_dim_`` is D once fitted (``None`` before); ``latent_dim`` is d, known
    from the settings or the fitted state without running ``transform``.
    """

    input_dim_: int | None

    @property
    def latent_dim(self) -> int:
        """Width d of :meth:`transform`'s output."""
        ...

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Latents (T, latent_dim), float64, of the features ``x`` (T, D)."""
        ...

    def transform_demos(self, demos: Sequence[Any]) -> list[np.ndarray]:
        """``transform`` of each demonstration's ``x`` ((x, a) pairs or bare x)."""
        ...


@runtime_checkable
class TrainableRepresentation(Representation, Protocol):
    """A :class:`Representation` fitted on demonstrations ``(x, a)``.

    ``validation`` and ``select_fn`` (score of the model, higher is better) serve
    the epoch selection of models trained by epochs; others accept and ignore them.
    """

    def fit(
        self,
        demos: Sequence[Any],
        validation: Sequence[Any] | None = None,
        select_fn: Callable[[Any], float] | None = None,
    ) -> TrainableRepresentation:
        """Fit on ``demos`` and return ``self``."""
        ...


@runtime_checkable
class HmmParameters(Protocol):
    """A fitted Gaussian HMM's parameters (hmmlearn ``GaussianHMM`` names)."""

    n_components: int
    covariance_type: str
    startprob_: np.ndarray
    transmat_: np.ndarray
    means_: np.ndarray

    @property
    def covars_(self) -> np.ndarray:
        """Full covariances (n_components, d, d), whatever ``covariance_type``."""
        ...


@runtime_checkable
class GoalModel(Protocol):
    """A fitted goal model on latents, as the goal monitor uses it (thesis 3.3).

    ``terminal_states_``: the hidden states a successful execution ends in;
    ``threshold_``: the success threshold on the score, which is the per-frame
    log-likelihood when ``normalize_by_length`` is true, else the raw one.
    """

    normalize_by_length: bool
    n_features_: int
    terminal_states_: set[int]
    threshold_: float

    def monitor(self, z_seq: np.ndarray) -> MonitorResult:
        """The verdict on one execution's latents (T, d)."""
        ...

    def forward_filter(self) -> ForwardFilter:
        """A fresh online forward filter on the model's HMM."""
        ...


@runtime_checkable
class StateValues(Protocol):
    """Fitted values ``values_`` (n_states,) of the goal HMM's hidden states."""

    values_: np.ndarray


@runtime_checkable
class FeatureExtractor(Protocol):
    """Skill-agnostic features of raw observations (a batch of clouds or images)."""

    def transform(self, observations: np.ndarray) -> np.ndarray:
        """Features (N, D) of N observations."""
        ...
