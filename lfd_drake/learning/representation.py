"""Skill-specific representation learning: the thesis model (thesis chapter 4).

:class:`ThesisModel` maps generic perceptual features ``x`` (T, D) (e.g. the 128-D
point cloud autoencoder code of the segmented object) to low-dimensional latents
``z`` (T, latent_dim) on which the goal HMM is learned, with a scikit-learn-like API
(``fit`` / ``transform`` / ``save`` / ``load``). It trains an Encoder, a Decoder and
a next-state predictor on the losses of thesis eq. 4.1 / 4.2; those parts, its
settings (:class:`ThesisModelConfig`) and the data contract of a demonstration
(pairs ``(x, a)`` of observed frames, ``a`` the end-effector pose in the object
frame) are in :mod:`lfd_drake.learning.thesis_network` (the settings and the
ablation presets are re-exported here).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from lfd_drake.fileio import atomic_torch_save
from lfd_drake.learning.thesis_network import (
    ABLATIONS,
    ARCHITECTURE_FIELDS,
    PaddedBatch,
    ThesisModelConfig,
    ThesisNetwork,
    as_demo_arrays,
    as_feature_frames,
    demo_features,
    keep_best_state,
    pad_demos,
    thesis_losses,
)

# The model's settings (and their ablation presets) are re-exported: they come
# with it (``ThesisModel(ThesisModelConfig(...))``).
__all__ = ["ABLATIONS", "ThesisModel", "ThesisModelConfig"]

_FILE_FORMAT = "lfd_drake.ThesisModel"
_FILE_VERSION = 1
_TERM_NAMES = ("L1", "L2", "L3", "L_C", "L_C_active", "L_final")


# --------------------------------------------------------------------------- model


@contextlib.contextmanager
def _eval_mode(module: nn.Module) -> Iterator[None]:
    was_training = module.training
    module.eval()
    try:
        yield
    finally:
        module.train(was_training)


@contextlib.contextmanager
def _trainable_after(params: Sequence[torch.Tensor]) -> Iterator[None]:
    """Leaves ``params`` trainable (``requires_grad``) however the block ends."""
    try:
        yield
    finally:
        for param in params:
            param.requires_grad_(True)


class ThesisModel:
    """The thesis's representation model with a scikit-learn-like API.

    ``fit(demos)`` trains on a list of demonstrations ``(x, a)``; ``transform(x)``
    maps perceptual features (T, D) to latents (T, latent_dim) with the encoder.
    Demonstrations must not contain "no observation" frames (remove them upstream).

    Learned attributes: ``network_``, ``x_mean_``, ``x_std_``, ``input_dim_``,
    ``action_dim_``, ``history_`` (mean L_final per epoch, train mode),
    ``history_terms_`` (mean of every term per epoch; ``L_C_active`` is the
    fraction of the epoch's batches with L_C > 0), ``contrastive_active_fraction_``
    (that fraction over all batches of all epochs; ``None`` without the
    contrastive term or without epochs), ``val_history_`` ((epoch, L_final) on the
    validation demos), ``select_history_`` ((epoch, score)), ``best_epoch_``,
    ``best_score_`` and ``optimizer_`` (the Adam optimiser of the last ``fit``, see
    :meth:`make_optimizer`).
    """

    def __init__(self, config: ThesisModelConfig | None = None, **overrides: Any):
        config = config if config is not None else ThesisModelConfig()
        if overrides:
            config = replace(config, **overrides)
        config.validate()
        self.config = config
        self.network_: ThesisNetwork | None = None
        self.x_mean_: np.ndarray | None = None
        self.x_std_: np.ndarray | None = None
        self.input_dim_: int | None = None
        self.action_dim_: int | None = None
        self.history_: list[float] = []
        self.history_terms_: list[dict[str, float]] = []
        self.contrastive_active_fraction_: float | None = None
        self.val_history_: list[tuple[int, float]] = []
        self.select_history_: list[tuple[int, float]] = []
        self.best_epoch_: int | None = None
        self.best_score_: float | None = None
        self.optimizer_: torch.optim.Optimizer | None = None
        # Set by from_pretrained_modules: fit() then keeps the copied weights and
        # input standardization instead of re-initialising, and holds the copied
        # Encoder / Decoder fixed for the first ``_freeze_epochs`` epochs.
        self._warm_start = False
        self._freeze_epochs = 0
        self._select_copy = False

    def __repr__(self) -> str:
        return f"ThesisModel({self.config!r})"

    @property
    def latent_dim(self) -> int:
        """Width of :meth:`transform`'s output (``config.latent_dim``)."""
        return int(self.config.latent_dim)

    # ----------------------------------------------------------------- helpers

    def _check_fitted(self) -> ThesisNetwork:
        if self.network_ is None:
            raise RuntimeError("ThesisModel is not fitted; call fit() or load()")
        return self.network_

    def _build_network(self, input_dim: int, action_dim: int) -> ThesisNetwork:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.config.seed)
            return ThesisNetwork(input_dim, action_dim, self.config)

    def _standardize(self, x: np.ndarray) -> np.ndarray:
        assert self.x_mean_ is not None and self.x_std_ is not None
        return (x - self.x_mean_) / self.x_std_

    def _prepare(self, demos: Sequence[Any]) -> PaddedBatch:
        pairs = []
        for d in demos:
            x, a = as_demo_arrays(d)
            if x.shape[1] != self.input_dim_:
                raise ValueError(
                    f"x has {x.shape[1]} features, the model expects {self.input_dim_}"
                )
            if a.shape[1] != self.action_dim_:
                raise ValueError(
                    f"a has {a.shape[1]} components, the model expects "
                    f"{self.action_dim_}"
                )
            pairs.append((self._standardize(x), a))
        return pad_demos(pairs)

    # ----------------------------------------------------------------- training

    def make_optimizer(self) -> torch.optim.Optimizer:
        """The optimiser ``fit`` trains with: Adam over all parameters of
        ``network_`` at ``config.lr`` with ``config.weight_decay`` (thesis 5.1).

        A model made by :meth:`from_pretrained_modules` has ``config.lr`` already
        scaled by its ``lr_scale`` (thesis 8.1: 0.2x), so fine-tuning runs at the
        reduced rate.
        """
        net = self._check_fitted()
        # ``fused``: Adam's update of all parameters in one kernel (the same
        # arithmetic up to float rounding; several times faster than the default
        # per-tensor loop on these small networks).
        return torch.optim.Adam(
            net.parameters(),
            lr=self.config.lr,
            weight_decay=self.config.weight_decay,
            fused=True,
        )

    def fit(
        self,
        demos: Sequence[Any],
        validation: Sequence[Any] | None = None,
        select_fn: Callable[[ThesisModel], float] | None = None,
    ) -> ThesisModel:
        """Train for ``config.epochs`` epochs on ``demos``.

        Input standardization: ``x`` is standardized per feature with the mean and
        std of the training frames (``x_mean_``, ``x_std_``; features with ~zero
        spread get std 1). Generic features have very different per-dimension
        scales (PCAE codes after max-pooled ReLUs include near-constant units;
        VFH / GASD histograms and ResNet activations differ by orders of magnitude).
        Without it the reconstruction MSEs L2 / L3 would be dominated by a few
        large-variance features, and the absolute hinge margin (0.01) of L_C would
        mean something different for every feature extractor. After
        standardization an MSE of 1 means "as bad as predicting the mean" (and
        the absolute margin never acts: hence ``contrastive_margin="relative"``,
        see :mod:`lfd_drake.learning.thesis_network`).

        ``validation``: demonstrations whose L_final (eval mode) is recorded in
        ``val_history_`` every ``config.eval_every`` epochs (monitoring only).

        ``select_fn(model) -> float`` (higher is better, e.g. the validation
        monitoring accuracy): evaluated every ``eval_every`` epochs and after the last
        epoch, with the model in eval mode; the parameters of the best evaluation are
        kept at the end (thesis 5.1). Ties go to the later epoch (a tie on a small
        validation set carries no information, so the longer-trained state wins).
        Without ``select_fn`` the final epoch's parameters are kept.

        Deterministic given ``config.seed`` (initialisation, dropout, batch order and
        frame shuffles); the global torch RNG state is left unchanged. Uses whatever
        ``torch.set_num_threads`` the caller set.

        Every call re-initialises the network and the standardization, except the
        first call on a model made by :meth:`from_pretrained_modules`, which
        fine-tunes the copied modules.
        """
        cfg = self.config
        arrays = self._init_for_fit(demos)
        net = self._check_fitted()

        data = self._prepare(arrays)
        val_batch = self._prepare(validation) if validation else None
        bs = data.n if cfg.batch_size is None else min(cfg.batch_size, data.n)
        self.history_, self.history_terms_ = [], []
        self.contrastive_active_fraction_ = None
        self.val_history_, self.select_history_ = [], []
        self.best_epoch_, self.best_score_ = None, None
        best_state: dict[str, torch.Tensor] | None = None

        gen = torch.Generator().manual_seed(cfg.seed)
        optimizer = self.make_optimizer()
        self.optimizer_ = optimizer
        active_batches = total_batches = 0
        # Warm-up of a transferred model: the copied modules get no gradient (Adam
        # skips them, weight decay included) until epoch ``freeze``.
        freeze = self._freeze_epochs if self._warm_start else 0
        copied = [
            p
            for m in (net.encoder, net.decoder)
            if m is not None
            for p in m.parameters()
        ]
        with torch.random.fork_rng(devices=[]), _trainable_after(copied):
            torch.manual_seed(cfg.seed + 1)  # dropout masks
            if self._warm_start and self._select_copy and select_fn is not None:
                # The copy before fine-tuning is a candidate too (epoch -1).
                best_state = self._checkpoint(-1, None, select_fn, best_state)
            for epoch in range(cfg.epochs):
                if epoch in (0, freeze):
                    for param in copied:
                        param.requires_grad_(epoch >= freeze)
                means, n_batches, active = self._train_epoch(
                    net, data, bs, gen, optimizer
                )
                total_batches += n_batches
                active_batches += active
                self.history_.append(means["L_final"])
                self.history_terms_.append(means)
                if (epoch + 1) % cfg.eval_every == 0 or epoch == cfg.epochs - 1:
                    best_state = self._checkpoint(
                        epoch, val_batch, select_fn, best_state
                    )
        if cfg.contrastive and total_batches:
            self.contrastive_active_fraction_ = active_batches / total_batches
        self.best_epoch_ = keep_best_state(
            net, best_state, cfg.epochs, self.best_epoch_
        )
        self._warm_start = False
        return self

    def _init_for_fit(self, demos: Sequence[Any]) -> list[tuple[np.ndarray, ...]]:
        """Checks ``demos`` and (unless warm-starting) fits the standardization and
        builds a fresh network; returns the demonstrations' ``(x, a)`` arrays."""
        cfg = self.config
        if len(demos) == 0:
            raise ValueError("fit() needs at least one demonstration")
        arrays = [as_demo_arrays(d) for d in demos]
        input_dim = arrays[0][0].shape[1]
        action_dim = arrays[0][1].shape[1]
        for x, a in arrays:
            if x.shape[1] != input_dim or a.shape[1] != action_dim:
                raise ValueError("all demonstrations must have the same x and a widths")
        if max(x.shape[0] for x, _ in arrays) < 2:
            raise ValueError("fit() needs at least one demonstration with >= 2 frames")

        if self._warm_start:
            if (input_dim, action_dim) != (self.input_dim_, self.action_dim_):
                raise ValueError(
                    f"pretrained modules expect x width {self.input_dim_} and a width "
                    f"{self.action_dim_}; got {input_dim} and {action_dim}"
                )
            return arrays
        self.input_dim_, self.action_dim_ = input_dim, action_dim
        frames = np.concatenate([x for x, _ in arrays], axis=0)
        if cfg.standardize_inputs:
            mean = frames.mean(axis=0)
            std = frames.std(axis=0)
            tiny = std <= 1e-8 * max(float(std.max()), 1.0)
            std = np.where(tiny, 1.0, std)
        else:
            mean = np.zeros(input_dim)
            std = np.ones(input_dim)
        self.x_mean_, self.x_std_ = mean, std
        self.network_ = self._build_network(input_dim, action_dim)
        return arrays

    def _train_epoch(
        self,
        net: ThesisNetwork,
        data: PaddedBatch,
        bs: int,
        gen: torch.Generator,
        optimizer: torch.optim.Optimizer,
    ) -> tuple[dict[str, float], int, int]:
        """One pass over ``data`` in shuffled mini-batches of ``bs`` demonstrations:
        the epoch's mean loss terms, its number of batches, and how many of them had
        an active contrastive term."""
        net.train()
        order = torch.randperm(data.n, generator=gen)
        sums = dict.fromkeys(_TERM_NAMES, 0.0)
        n_batches = active = 0
        for start in range(0, data.n, bs):
            idx = order[start : start + bs]
            k = int(data.lengths[idx].max())
            batch = PaddedBatch(
                data.x[idx, :k], data.a[idx, :k], data.lengths[idx], data.mask[idx, :k]
            )
            terms = thesis_losses(net, batch, self.config, generator=gen)
            loss = terms["L_final"]
            if loss.requires_grad:
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
            for name in _TERM_NAMES:
                sums[name] += float(terms[name].detach())
            n_batches += 1
            active += int(terms["L_C_active"] > 0)
        return {k_: v / n_batches for k_, v in sums.items()}, n_batches, active

    def _checkpoint(
        self,
        epoch: int,
        val_batch: PaddedBatch | None,
        select_fn: Callable[[ThesisModel], float] | None,
        best_state: dict[str, torch.Tensor] | None,
    ) -> dict[str, torch.Tensor] | None:
        """Records the validation loss and the selection score at ``epoch`` (eval
        mode); returns the parameters to keep (these if they score best so far, ties
        to the later epoch)."""
        net = self._check_fitted()
        if val_batch is not None:
            with _eval_mode(net), torch.no_grad():
                vt = thesis_losses(
                    net,
                    val_batch,
                    self.config,
                    generator=torch.Generator().manual_seed(self.config.seed),
                )
            self.val_history_.append((epoch, float(vt["L_final"])))
        if select_fn is None:
            return best_state
        with _eval_mode(net):
            score = float(select_fn(self))
        self.select_history_.append((epoch, score))
        if self.best_score_ is None or score >= self.best_score_:
            self.best_score_ = score
            self.best_epoch_ = epoch
            return copy.deepcopy(net.state_dict())
        return best_state

    # ----------------------------------------------------------------- inference

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Encode perceptual features ``x`` (T, D) to latents (T, latent_dim).

        Eval mode, no gradients; numpy float64 out. ``x`` must not contain
        "no observation" frames.
        """
        net = self._check_fitted()
        x = as_feature_frames(x, self.input_dim_)
        xt = torch.as_tensor(self._standardize(x), dtype=torch.float32)
        with _eval_mode(net), torch.no_grad():
            z = net.encoder(xt)
        return z.numpy().astype(np.float64)

    def transform_demos(self, demos: Sequence[Any]) -> list[np.ndarray]:
        """``transform`` of each demo's ``x`` (accepts (x, a) demos or bare x)."""
        return [self.transform(demo_features(d)) for d in demos]

    def losses(self, demos: Sequence[Any]) -> dict[str, float]:
        """Eval-mode loss terms (eq. 4.1/4.2) on ``demos`` as one batch.

        B_shuffled is drawn from a generator seeded with ``config.seed``, so the
        value is reproducible.
        """
        net = self._check_fitted()
        batch = self._prepare(demos)
        with _eval_mode(net), torch.no_grad():
            terms = thesis_losses(
                net,
                batch,
                self.config,
                generator=torch.Generator().manual_seed(self.config.seed),
            )
        return {k: float(v) for k, v in terms.items()}

    # ----------------------------------------------------------------- transfer

    @classmethod
    def from_pretrained_modules(
        cls,
        source: ThesisModel,
        config: ThesisModelConfig | None = None,
        lr_scale: float = 0.2,
        freeze_epochs: int = 0,
        select_copy: bool = True,
    ) -> ThesisModel:
        """A new model with ``source``'s Encoder and Decoder copied (thesis 8.1).

        The NSP is freshly initialised (it models the source skill's dynamics and is
        not transferred). The returned model's learning rate is ``config.lr *
        lr_scale`` (thesis: fine-tune at 0.2x the original rate). The source's input
        standardization is copied too, since the copied encoder only makes sense on
        inputs scaled the way it was trained; the following ``fit`` keeps both the
        copied weights and the standardization and fine-tunes all modules.
        ``config`` defaults to the source's; its encoder / decoder / latent sizes must
        match the source's.

        ``freeze_epochs``: the copied Encoder and Decoder are held fixed for the
        first that many epochs of the following ``fit`` (only the fresh NSP learns;
        the latent, and so the epoch selection's score, stays the copy's), then all
        modules are fine-tuned. ``freeze_epochs >= config.epochs`` never changes
        the copied modules. 0 (the thesis's procedure) fine-tunes from the start.

        ``select_copy``: with a ``select_fn``, the following ``fit`` also scores
        the copy before any fine-tuning (``select_history_`` epoch -1) and keeps
        it if no fine-tuned epoch scores at least as well (``best_epoch_ == -1``).
        """
        src_net = source._check_fitted()
        if not (math.isfinite(lr_scale) and lr_scale > 0):
            raise ValueError(f"lr_scale must be a positive number, got {lr_scale}")
        if int(freeze_epochs) != freeze_epochs or freeze_epochs < 0:
            raise ValueError(
                f"freeze_epochs must be a non-negative integer, got {freeze_epochs}"
            )
        cfg = config if config is not None else source.config
        for name in ("latent_dim", "encoder_hidden", "decoder_hidden"):
            if getattr(cfg, name) != getattr(source.config, name):
                raise ValueError(
                    f"field {name!r}: config has {getattr(cfg, name)}, source model "
                    f"has {getattr(source.config, name)}"
                )
        if cfg.use_decoder and src_net.decoder is None:
            raise ValueError("field 'use_decoder': the source model has no decoder")
        cfg = replace(cfg, lr=cfg.lr * lr_scale)
        model = cls(cfg)
        assert source.input_dim_ is not None and source.action_dim_ is not None
        model.input_dim_, model.action_dim_ = source.input_dim_, source.action_dim_
        model.x_mean_ = np.array(source.x_mean_, copy=True)
        model.x_std_ = np.array(source.x_std_, copy=True)
        net = model._build_network(source.input_dim_, source.action_dim_)
        net.encoder.load_state_dict(copy.deepcopy(src_net.encoder.state_dict()))
        if net.decoder is not None and src_net.decoder is not None:
            net.decoder.load_state_dict(copy.deepcopy(src_net.decoder.state_dict()))
        net.eval()
        model.network_ = net
        model._warm_start = True
        model._freeze_epochs = int(freeze_epochs)
        model._select_copy = bool(select_copy)
        return model

    # ----------------------------------------------------------------- persistence

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write config (JSON), sizes, standardization and state dict atomically."""
        net = self._check_fitted()
        assert self.x_mean_ is not None and self.x_std_ is not None
        obj = {
            "format": _FILE_FORMAT,
            "version": _FILE_VERSION,
            "config_json": self.config.to_json(),
            "input_dim": int(self.input_dim_),
            "action_dim": int(self.action_dim_),
            "x_mean": torch.as_tensor(self.x_mean_, dtype=torch.float64),
            "x_std": torch.as_tensor(self.x_std_, dtype=torch.float64),
            "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
            "history": [float(v) for v in self.history_],
            "best_epoch": self.best_epoch_,
            "best_score": self.best_score_,
        }
        atomic_torch_save(Path(path), obj)

    @classmethod
    def load(
        cls,
        path: str | os.PathLike[str],
        expected_config: ThesisModelConfig | None = None,
        input_dim: int | None = None,
        action_dim: int | None = None,
    ) -> ThesisModel:
        """Load a model written by :meth:`save`.

        If ``expected_config`` / ``input_dim`` / ``action_dim`` are given, the file
        must match them on the architecture fields (:data:`ARCHITECTURE_FIELDS`) and
        sizes; otherwise a ``ValueError`` names the file and the mismatched field.
        A state dict that does not fit the stored config also raises ``ValueError``.
        """
        path = Path(path)
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as exc:  # noqa: BLE001 - unreadable / foreign file
            raise ValueError(
                f"{path}: not a readable ThesisModel file ({exc})"
            ) from exc
        if not isinstance(obj, dict) or obj.get("format") != _FILE_FORMAT:
            raise ValueError(f"{path}: not a ThesisModel file")
        if obj.get("version") != _FILE_VERSION:
            raise ValueError(
                f"{path}: field 'version' is {obj.get('version')}, expected "
                f"{_FILE_VERSION}"
            )
        try:
            config = ThesisModelConfig.from_dict(json.loads(obj["config_json"]))
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{path}: bad config ({exc})") from exc
        if expected_config is not None:
            for name in ARCHITECTURE_FIELDS:
                got, want = getattr(config, name), getattr(expected_config, name)
                if got != want:
                    raise ValueError(
                        f"{path}: mismatched field {name!r}: file has {got!r}, "
                        f"expected {want!r}"
                    )
        for name, want in (("input_dim", input_dim), ("action_dim", action_dim)):
            if want is not None and int(obj[name]) != int(want):
                raise ValueError(
                    f"{path}: mismatched field {name!r}: file has {obj[name]}, "
                    f"expected {want}"
                )
        model = cls(config)
        model.input_dim_ = int(obj["input_dim"])
        model.action_dim_ = int(obj["action_dim"])
        net = model._build_network(model.input_dim_, model.action_dim_)
        own = net.state_dict()
        stored = obj["state_dict"]
        for key in sorted(set(own) | set(stored)):
            if key not in stored:
                raise ValueError(f"{path}: mismatched field {key!r}: missing in file")
            if key not in own:
                raise ValueError(
                    f"{path}: mismatched field {key!r}: not in the architecture"
                )
            if tuple(own[key].shape) != tuple(stored[key].shape):
                raise ValueError(
                    f"{path}: mismatched field {key!r}: file has shape "
                    f"{tuple(stored[key].shape)}, architecture has "
                    f"{tuple(own[key].shape)}"
                )
        net.load_state_dict(stored)
        net.eval()
        model.network_ = net
        model.x_mean_ = obj["x_mean"].numpy().astype(np.float64)
        model.x_std_ = obj["x_std"].numpy().astype(np.float64)
        if model.x_mean_.shape != (model.input_dim_,):
            raise ValueError(
                f"{path}: mismatched field 'x_mean': shape {model.x_mean_.shape}"
            )
        model.history_ = list(obj.get("history", []))
        model.best_epoch_ = obj.get("best_epoch")
        model.best_score_ = obj.get("best_score")
        return model
