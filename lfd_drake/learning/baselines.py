"""Baseline skill-specific representations: PCA and UMAP (thesis chapter 6).

Both have the same API as :class:`~lfd_drake.learning.representation.ThesisModel`:
``fit(demos)`` on the stacked perceptual frames of the training demonstrations (the
actions are ignored), ``transform(x)``, ``transform_demos(demos)``, ``save`` /
``load``. As for the thesis model, frames flagged "no observation" must be removed
upstream.

:func:`make_representation` builds any of the three methods from a name.
"""

from __future__ import annotations

import inspect
import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from lfd_drake.fileio import load_tagged_pickle, save_tagged_pickle
from lfd_drake.learning.representation import ThesisModel
from lfd_drake.learning.thesis_network import (
    ThesisModelConfig,
    as_feature_frames,
    demo_features,
)

__all__ = [
    "METHODS",
    "PcaRepresentation",
    "UmapRepresentation",
    "make_representation",
]

#: Names accepted by :func:`make_representation`.
METHODS = ("ours", "pca", "umap")


def _stack_frames(demos: Sequence[Any]) -> np.ndarray:
    if len(demos) == 0:
        raise ValueError("fit() needs at least one demonstration")
    xs = [demo_features(d) for d in demos]
    widths = {x.shape[1] for x in xs}
    if len(widths) != 1:
        raise ValueError(f"all demonstrations must have the same x width; got {widths}")
    return np.concatenate(xs, axis=0)


class _FrameRepresentation:
    """Common code: a per-frame estimator fitted on the stacked training frames."""

    _kind = "representation"

    def __init__(self) -> None:
        self.estimator_: Any = None
        self.input_dim_: int | None = None

    def _make_estimator(self, n_frames: int) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def fit(
        self,
        demos: Sequence[Any],
        validation: Sequence[Any] | None = None,
        select_fn: Callable[[Any], float] | None = None,
    ) -> _FrameRepresentation:
        """Fit on the stacked frames of ``demos`` ((x, a) pairs or bare x arrays).

        ``validation`` and ``select_fn`` are accepted for API compatibility with
        :class:`ThesisModel` and ignored (there is no epoch to select).
        """
        frames = _stack_frames(demos)
        self.input_dim_ = frames.shape[1]
        self.estimator_ = self._make_estimator(frames.shape[0])
        self.estimator_.fit(frames)
        return self

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Map perceptual features (T, D) to (T, n_components), float64."""
        if self.estimator_ is None:
            raise RuntimeError(f"{type(self).__name__} is not fitted; call fit()")
        x = as_feature_frames(x, self.input_dim_)
        if x.shape[0] == 0:
            return np.zeros((0, self.n_components_), dtype=np.float64)
        return np.asarray(self.estimator_.transform(x), dtype=np.float64)

    @property
    def n_components_(self) -> int:
        return int(self.n_components)  # type: ignore[attr-defined]

    @property
    def latent_dim(self) -> int:
        """Width of :meth:`transform`'s output (``n_components``)."""
        return self.n_components_

    def transform_demos(self, demos: Sequence[Any]) -> list[np.ndarray]:
        """``transform`` of each demo's x."""
        return [self.transform(demo_features(d)) for d in demos]

    def save(self, path: str | os.PathLike[str]) -> None:
        """Pickle the fitted representation atomically (temp file + os.replace)."""
        save_tagged_pickle(path, type(self).__name__, self)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Any:
        """Load a file written by :meth:`save` (pickle: only load trusted files)."""
        return load_tagged_pickle(path, cls.__name__)


class PcaRepresentation(_FrameRepresentation):
    """PCA on the training frames (Eteke et al. 2020: 8 components, per skill)."""

    def __init__(self, n_components: int = 8, seed: int = 0) -> None:
        super().__init__()
        self.n_components = int(n_components)
        self.seed = int(seed)

    def __repr__(self) -> str:
        return f"PcaRepresentation(n_components={self.n_components}, seed={self.seed})"

    def _make_estimator(self, n_frames: int) -> Any:
        from sklearn.decomposition import PCA

        if self.n_components > min(n_frames, self.input_dim_ or 0):
            raise ValueError(
                f"PCA with {self.n_components} components needs at least that many "
                f"frames and features; got {n_frames} frames, {self.input_dim_} "
                "features"
            )
        return PCA(n_components=self.n_components, random_state=self.seed)


class UmapRepresentation(_FrameRepresentation):
    """UMAP (McInnes et al. 2018) on the training frames.

    ``n_neighbors`` (UMAP's default 15) is clipped to ``n_frames - 1`` for small
    training sets. With a fixed ``seed`` UMAP runs single-threaded and is
    reproducible.
    """

    def __init__(
        self, n_components: int = 8, seed: int = 0, n_neighbors: int = 15
    ) -> None:
        super().__init__()
        self.n_components = int(n_components)
        self.seed = int(seed)
        self.n_neighbors = int(n_neighbors)
        self.n_neighbors_: int | None = None

    def __repr__(self) -> str:
        return (
            f"UmapRepresentation(n_components={self.n_components}, seed={self.seed}, "
            f"n_neighbors={self.n_neighbors})"
        )

    def _make_estimator(self, n_frames: int) -> Any:
        import umap

        if n_frames < 3:
            raise ValueError(f"UMAP needs at least 3 training frames; got {n_frames}")
        self.n_neighbors_ = max(2, min(self.n_neighbors, n_frames - 1))
        kwargs: dict[str, Any] = {}
        if "compatibility_layout" in inspect.signature(umap.UMAP).parameters:
            # umap-learn >= 0.6 changes the default layout pipeline in a future
            # release; keep the 0.5.x pipeline the thesis's UMAP baseline used.
            kwargs["compatibility_layout"] = True
        return umap.UMAP(
            n_components=self.n_components,
            n_neighbors=self.n_neighbors_,
            random_state=self.seed,
            **kwargs,
        )

    def fit(
        self,
        demos: Sequence[Any],
        validation: Sequence[Any] | None = None,
        select_fn: Callable[[Any], float] | None = None,
    ) -> UmapRepresentation:
        with warnings.catch_warnings():
            # "n_jobs value 1 overridden to 1 by setting random_state" is expected.
            warnings.filterwarnings(
                "ignore", message=".*n_jobs.*", category=UserWarning
            )
            super().fit(demos, validation, select_fn)
        return self

    def transform(self, x: np.ndarray) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.filterwarnings(
                "ignore", message=".*n_jobs.*", category=UserWarning
            )
            return super().transform(x)


def make_representation(
    method: str, mode: str = "keyframe", latent_dim: int = 8, seed: int = 0, **kw: Any
) -> ThesisModel | PcaRepresentation | UmapRepresentation:
    """Build an unfitted representation by name.

    ``method``: ``"ours"`` (thesis model, :meth:`ThesisModelConfig.for_mode` of
    ``mode`` with ``kw`` as config overrides), ``"pca"`` or ``"umap"`` (``kw`` passed
    to the constructor, e.g. ``n_neighbors``). ``mode`` ("keyframe" / "continuous")
    only changes the thesis model but is validated for all methods.
    """
    if mode not in ("keyframe", "continuous"):
        raise ValueError(f"mode must be 'keyframe' or 'continuous', got {mode!r}")
    name = method.lower()
    if name == "ours":
        return ThesisModel(
            ThesisModelConfig.for_mode(mode, latent_dim=latent_dim, seed=seed, **kw)
        )
    if name == "pca":
        return PcaRepresentation(n_components=latent_dim, seed=seed, **kw)
    if name == "umap":
        return UmapRepresentation(n_components=latent_dim, seed=seed, **kw)
    raise ValueError(
        f"unknown representation method {method!r}; expected one of {METHODS}"
    )
