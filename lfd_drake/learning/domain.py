"""Perceptual domain adaptation (thesis 8.3, Figure 8.4), Drake-free.

A representation model trained on the *source* perceptual domain (PCAE features of
the segmented cloud) is carried to a *target* domain (e.g. CNN features of the
unsegmented colour image) recorded for the same demonstrations, frame by frame:

1. train a :class:`~lfd_drake.learning.representation.ThesisModel` on the source
   domain (as usual);
2. initialise a new :class:`~lfd_drake.learning.thesis_network.Encoder` at random,
   with the source encoder's hidden width and latent size but the target domain's
   input size;
3. train it with a mean-square-error loss to map each target frame to the source
   encoder's latent of the *same* frame (the source model is frozen);
4. reuse the rest: the source model's Decoder / NSP and, above all, the goal HMM
   fitted on the source latents; target executions are encoded with the new encoder
   and fed to that HMM unchanged (``lfd-drake experiment transfer --setting domain
   --domain-hmm refit`` instead refits the HMM on the adapted latents of the
   target training demos).

API (for ``lfd_drake.experiments.transfer --setting domain`` and anyone else)::

    from lfd_drake.learning.domain import DomainAdaptedEncoder

    source = ThesisModel(ThesisModelConfig.for_mode("keyframe")).fit(pcae_demos)
    adapted = DomainAdaptedEncoder(source, seed=0).fit(rgb_x, pcae_x)
    #   rgb_x / pcae_x: lists of (T_i, D_target) / (T_i, D_source) arrays, or
    #   (x, a) demo pairs; frame t of rgb_x[i] is the same instant as that of
    #   pcae_x[i] (no-observation frames already removed from both alike).
    z = adapted.transform(rgb_frames)          # (T, latent_dim), like source.transform
    zs = adapted.transform_demos(rgb_demos)    # list, for GoalHMM.fit / score
    adapted.latent_mse(rgb_x_test, pcae_x_test)  # held-out mimicry error
    model = adapted.to_thesis_model()          # a ThesisModel whose encoder is the
    #   adapted one (input width D_target), Decoder / NSP copied from the source;
    #   works wherever a fitted ThesisModel is expected for encoding (e.g.
    #   lfd_drake.rl.systems.LatentEncoder). Its decoder still reconstructs
    #   the *source* features, so do not ``fit`` it on target data.

Training: inputs standardised per feature with the target training frames' mean /
std (like ThesisModel), the std floored at its median over the features; full-batch
Adam (lr 1e-3, weight decay 1e-2: the target features are wide, e.g. 1280-D, and a
task has only ~100 training frames) on all paired frames for ``epochs`` epochs;
with ``validation`` pairs, the epoch with the lowest validation MSE is kept
(evaluated every ``eval_every`` epochs), else the last.
Deterministic from ``seed`` (initialisation; the global torch RNG is left alone).

Learned attributes: ``encoder_`` (torch module), ``x_mean_``, ``x_std_``,
``input_dim_``, ``history_`` (training MSE per epoch), ``val_history_`` ((epoch,
MSE)), ``best_epoch_``; ``source_`` is the (unchanged) source model.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from lfd_drake.learning.representation import ThesisModel
from lfd_drake.learning.thesis_network import (
    Encoder,
    as_feature_frames,
    demo_features,
    keep_best_state,
)

__all__ = ["DomainAdaptedEncoder", "paired_frames"]


def paired_frames(
    target: Sequence[Any], source: Sequence[Any]
) -> tuple[np.ndarray, np.ndarray]:
    """Stack paired demos into frame arrays ``(X_target (N, Dt), X_source (N, Ds))``.

    Each element is a (T_i, D) array or an ``(x, a)`` demo. Raises ``ValueError``
    naming the demo whose frame counts differ.
    """
    if len(target) != len(source):
        raise ValueError(
            f"{len(target)} target demos but {len(source)} source demos; they must "
            "be the same demonstrations"
        )
    if len(target) == 0:
        raise ValueError("no paired demonstrations")
    xt, xs = [], []
    for i, (t, s) in enumerate(zip(target, source, strict=True)):
        a, b = demo_features(t), demo_features(s)
        if len(a) != len(b):
            raise ValueError(
                f"demo {i}: {len(a)} target frames but {len(b)} source frames"
            )
        xt.append(a)
        xs.append(b)
    return np.concatenate(xt), np.concatenate(xs)


class DomainAdaptedEncoder:
    """A target-domain Encoder trained to mimic a fitted source model's latents.

    Args:
        source: a fitted :class:`ThesisModel` on the source domain.
        hidden: hidden width of the new encoder (default: the source's
            ``encoder_hidden``).
        epochs, lr, weight_decay: full-batch Adam training (see the module doc).
        eval_every: validation period in epochs.
        seed: initialisation seed.
    """

    def __init__(
        self,
        source: ThesisModel,
        *,
        hidden: int | None = None,
        epochs: int = 400,
        lr: float = 1e-3,
        weight_decay: float = 1e-2,
        eval_every: int = 10,
        seed: int = 0,
    ) -> None:
        if getattr(source, "network_", None) is None:
            raise ValueError("source: the source ThesisModel must be fitted first")
        if epochs < 0:
            raise ValueError(f"epochs must be >= 0, got {epochs}")
        self.source_ = source
        self.hidden = int(
            hidden if hidden is not None else source.config.encoder_hidden
        )
        self.epochs = int(epochs)
        self.lr = float(lr)
        self.weight_decay = float(weight_decay)
        self.eval_every = max(1, int(eval_every))
        self.seed = int(seed)
        self.encoder_: Encoder | None = None
        self.x_mean_: np.ndarray | None = None
        self.x_std_: np.ndarray | None = None
        self.input_dim_: int | None = None
        self.history_: list[float] = []
        self.val_history_: list[tuple[int, float]] = []
        self.best_epoch_: int | None = None

    @property
    def latent_dim(self) -> int:
        """Width of :meth:`transform`'s output: the source model's latent size."""
        return int(self.source_.config.latent_dim)

    # ------------------------------------------------------------------ helpers
    def _new_encoder(self, input_dim: int) -> Encoder:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            return Encoder(input_dim, self.hidden, self.latent_dim)

    def _std(self, x: np.ndarray) -> torch.Tensor:
        assert self.x_mean_ is not None and self.x_std_ is not None
        return torch.as_tensor((x - self.x_mean_) / self.x_std_, dtype=torch.float32)

    def _check_fitted(self) -> Encoder:
        if self.encoder_ is None:
            raise RuntimeError("DomainAdaptedEncoder is not fitted; call fit()")
        return self.encoder_

    def fresh_copy(self) -> DomainAdaptedEncoder:
        """An unfitted twin with the same settings (for a 'no training' baseline,
        call ``fit`` with ``epochs=0`` on it)."""
        return DomainAdaptedEncoder(
            self.source_,
            hidden=self.hidden,
            epochs=self.epochs,
            lr=self.lr,
            weight_decay=self.weight_decay,
            eval_every=self.eval_every,
            seed=self.seed,
        )

    # ------------------------------------------------------------------ fit
    def fit(
        self,
        target: Sequence[Any],
        source: Sequence[Any],
        validation: tuple[Sequence[Any], Sequence[Any]] | None = None,
    ) -> DomainAdaptedEncoder:
        """Train the new encoder on paired demos (target-domain, source-domain).

        ``validation``: a (target, source) pair of held-out paired demos; the epoch
        with the lowest validation MSE is kept.
        """
        xt, xs = paired_frames(target, source)
        z_src = self.source_.transform(xs)  # frozen source latents (eval mode)
        self.input_dim_ = int(xt.shape[1])
        mean, std = xt.mean(axis=0), xt.std(axis=0)
        # Floor at the median spread: a feature almost constant on the few
        # training frames would otherwise be scaled up by orders of magnitude
        # and dominate unseen frames (measured on box1_open_keyframe, RGB from
        # PCAE: near-miss latent MSE 1.69 without the floor, 0.15 with it).
        floor = float(np.median(std))
        std = np.maximum(std, floor if floor > 0 else 1.0)
        self.x_mean_, self.x_std_ = mean, std
        enc = self._new_encoder(self.input_dim_)
        X = self._std(xt)
        Z = torch.as_tensor(z_src, dtype=torch.float32)
        val = None
        if validation is not None:
            vt, vs = paired_frames(*validation)
            if vt.shape[1] != self.input_dim_:
                raise ValueError(
                    f"validation: {vt.shape[1]} target features, training has "
                    f"{self.input_dim_}"
                )
            val = (
                self._std(vt),
                torch.as_tensor(self.source_.transform(vs), dtype=torch.float32),
            )
        opt = torch.optim.Adam(
            enc.parameters(), lr=self.lr, weight_decay=self.weight_decay
        )
        self.history_, self.val_history_ = [], []
        best, best_state = None, None
        for epoch in range(self.epochs):
            enc.train()
            loss = torch.mean((enc(X) - Z) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            self.history_.append(float(loss.detach()))
            if val is not None and (
                (epoch + 1) % self.eval_every == 0 or epoch == self.epochs - 1
            ):
                with torch.no_grad():
                    v = float(torch.mean((enc(val[0]) - val[1]) ** 2))
                self.val_history_.append((epoch, v))
                if best is None or v <= best:
                    best, best_state = v, copy.deepcopy(enc.state_dict())
                    self.best_epoch_ = epoch
        self.best_epoch_ = keep_best_state(
            enc, best_state, self.epochs, self.best_epoch_
        )
        self.encoder_ = enc
        return self

    # ------------------------------------------------------------------ inference
    def transform(self, x: np.ndarray) -> np.ndarray:
        """Target-domain features (T, D_target) -> latents (T, latent_dim), float64."""
        enc = self._check_fitted()
        x = as_feature_frames(x, self.input_dim_)
        with torch.no_grad():
            return enc(self._std(x)).numpy().astype(np.float64)

    def transform_demos(self, demos: Sequence[Any]) -> list[np.ndarray]:
        """``transform`` of each demo ((x, a) pairs or bare x arrays)."""
        return [self.transform(demo_features(d)) for d in demos]

    def latent_mse(self, target: Sequence[Any], source: Sequence[Any]) -> float:
        """Mean squared error between this encoder's latents of the target frames
        and the source model's latents of the paired source frames."""
        xt, xs = paired_frames(target, source)
        return float(np.mean((self.transform(xt) - self.source_.transform(xs)) ** 2))

    def score(self, target: Sequence[Any], source: Sequence[Any]) -> float:
        """``-latent_mse`` (higher is better, scikit-learn convention)."""
        return -self.latent_mse(target, source)

    def to_thesis_model(self) -> ThesisModel:
        """The source model with this encoder in place of its own (see module doc)."""
        enc = self._check_fitted()
        src = self.source_
        model = ThesisModel(copy.deepcopy(src.config))
        net = copy.deepcopy(src.network_)
        net.encoder = copy.deepcopy(enc)
        net.input_dim = int(self.input_dim_)
        net.eval()
        model.network_ = net
        model.input_dim_ = int(self.input_dim_)
        model.action_dim_ = src.action_dim_
        model.x_mean_ = np.array(self.x_mean_, copy=True)
        model.x_std_ = np.array(self.x_std_, copy=True)
        model.best_epoch_ = src.best_epoch_
        return model
