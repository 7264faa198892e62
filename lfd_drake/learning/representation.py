"""Skill-specific representation learning: the thesis model (thesis chapter 4).

The model maps generic perceptual features ``x`` (e.g. the 128-D point cloud
autoencoder code of the segmented object) to a low-dimensional latent ``z`` on which
the goal HMM is learned. It has three modules (thesis 4.1.2, Figure 4.1):

* ``Encoder``  M_E: X -> Z, a 2-layer MLP with ReLU;
* ``Decoder``  M_D: Z -> X, a 2-layer MLP with ReLU;
* ``NextStatePredictor`` M_N: a single-layer Elman RNN (tanh) fed
  ``concat(z_t, a_t, a_{t+1})`` followed by 50 % dropout and a linear output layer
  that predicts ``z_hat_{t+1}`` (thesis 4.1.1: the action is the end-effector pose at
  t and t + 1).

Losses (thesis eq. 4.1 / 4.2), for a batch B of n demonstrations with k frames each
(k may differ per demonstration), MSE being the mean over the vector's components::

    L1 = 1/n sum_i sum_{t=1}^{k-1} MSE(z_{t+1}, z_hat_{t+1})
    L2 = 1/n sum_i sum_{t=1}^{k-1} MSE(x_{t+1}, M_D(z_hat_{t+1}))
    L3 = 1/n sum_i sum_{t=1}^{k-1} MSE(x_t, M_D(z_t))
    L_total = alpha L1 + beta L2 + gamma L3
    L_C(B) = max(0, margin - L_total(B))
    L_final(B) = L_total(B) + L_C(B_shuffled)

``B_shuffled`` permutes the frames (x and a together) inside every demonstration.

Data contract: a demonstration is a pair ``(x, a)`` with ``x`` of shape (T, D)
(perceptual features) and ``a`` of shape (T, 7) (end-effector pose in the object frame:
translation xyz and unit quaternion wxyz). Frames flagged "no observation" must be
removed upstream, before a demonstration reaches this module: every row here is an
observed frame. Quaternion signs should be made consistent upstream (q and -q are the
same rotation but different network inputs).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from lfd_drake.fileio import atomic_open

__all__ = [
    "ABLATIONS",
    "ARCHITECTURE_FIELDS",
    "Decoder",
    "Encoder",
    "NextStatePredictor",
    "PaddedBatch",
    "ThesisModel",
    "ThesisModelConfig",
    "ThesisNetwork",
    "as_demo_arrays",
    "pad_demos",
    "shuffle_batch",
    "thesis_losses",
    "total_loss_terms",
]

#: Size of an action frame: translation xyz + unit quaternion wxyz.
ACTION_DIM = 7

#: Config fields that determine the network's parameter shapes. A saved model whose
#: values differ from the expected ones cannot be loaded into that architecture.
ARCHITECTURE_FIELDS = (
    "latent_dim",
    "encoder_hidden",
    "decoder_hidden",
    "rnn_hidden",
    "use_nsp",
    "use_decoder",
    "use_action",
)

_FILE_FORMAT = "lfd_drake.ThesisModel"
_FILE_VERSION = 1


# --------------------------------------------------------------------------- config


@dataclass
class ThesisModelConfig:
    """Hyper-parameters of :class:`ThesisModel`.

    The defaults are the thesis's keyframe setting (thesis 4.2 and 5.1); use
    :meth:`for_mode` for the continuous one and :meth:`for_ablation` for the ablation
    study of thesis 6.3.
    """

    #: Dimension of the latent space Z (8, like the PCA baseline of Eteke et al.).
    latent_dim: int = 8
    #: Hidden width of the 2-layer encoder / decoder MLPs. The thesis does not give it.
    #: 64 sits between the 128-D input and the 8-D code (a funnel 128 -> 64 -> 8) and
    #: keeps the encoder at ~8.8k parameters: a skill has only 10-40 demonstrations
    #: of ~5-60 frames (a few hundred frames), and the thesis stresses a small model
    #: for this low-data regime (4.1.2).
    encoder_hidden: int = 64
    decoder_hidden: int = 64
    #: Hidden size of the Elman RNN of the next state predictor (not given by the
    #: thesis; 32 is 4x the latent size and keeps the NSP at ~2.1k parameters).
    rnn_hidden: int = 32
    #: Loss weights (thesis 4.2): alpha = 4 keyframe / 1 continuous, beta = gamma = 1.
    alpha: float = 4.0
    beta: float = 1.0
    gamma: float = 1.0
    #: Contrastive (negative) loss on frame-shuffled demos: on for keyframe, off for
    #: continuous demonstrations (thesis 4.2.1).
    contrastive: bool = True
    #: Hinge margin of L_C (thesis eq. 4.2: 0.01).
    margin: float = 0.01
    #: Adam settings (thesis 5.1).
    lr: float = 1e-3
    weight_decay: float = 1e-5
    #: Training epochs (thesis 5.1: 400).
    epochs: int = 400
    #: Dropout ratio on the NSP's linear output layer (thesis 5.1: 50 %).
    dropout: float = 0.5
    #: Demonstrations per batch; ``None`` uses all training demos in one batch. The
    #: thesis allows a different n for each batch; the last batch of an epoch holds the
    #: remainder. Not given by the thesis: 4 gives ~5 updates per epoch on 20 demos.
    batch_size: int | None = 4
    #: How often (in epochs) ``select_fn`` / the validation loss are evaluated.
    eval_every: int = 10
    #: Ablation switches (thesis 6.3).
    use_nsp: bool = True
    use_decoder: bool = True
    use_action: bool = True
    #: Whether L1's target z_{t+1} = M_E(x_{t+1}) is detached. Eq. 4.1 has no
    #: stop-gradient and the text says L1 is "mainly" (not only) for training the NSP,
    #: and that without a decoder the model can collapse to a constant latent (6.3.1),
    #: which needs the encoder to receive L1's gradient. So, following the text
    #: literally, the target is NOT detached by default.
    detach_l1_target: bool = False
    #: Standardize x per feature with the training frames' mean / std (see
    #: :meth:`ThesisModel.fit`).
    standardize_inputs: bool = True
    #: Seed of the weight initialisation, dropout, batch order and frame shuffles.
    seed: int = 0
    #: "keyframe" or "continuous"; informational (for_mode sets alpha / contrastive).
    mode: str = "keyframe"

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ``ValueError`` for inconsistent settings."""
        if self.mode not in ("keyframe", "continuous"):
            raise ValueError(
                f"mode must be 'keyframe' or 'continuous', got {self.mode!r}"
            )
        for name in ("latent_dim", "encoder_hidden", "decoder_hidden", "rnn_hidden"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.epochs < 0:
            raise ValueError(f"epochs must be >= 0, got {self.epochs}")
        if self.eval_every < 1:
            raise ValueError(f"eval_every must be >= 1, got {self.eval_every}")
        if self.batch_size is not None and self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1 or None, got {self.batch_size}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if not (self.use_nsp or self.use_decoder):
            raise ValueError(
                "use_nsp=False and use_decoder=False leaves no loss term to train"
            )

    @classmethod
    def for_mode(cls, mode: str, **overrides: Any) -> ThesisModelConfig:
        """Thesis defaults for ``"keyframe"`` (alpha 4, contrastive on) or
        ``"continuous"`` (alpha 1, contrastive off) demonstrations, then overrides."""
        if mode == "keyframe":
            base: dict[str, Any] = {"alpha": 4.0, "contrastive": True}
        elif mode == "continuous":
            base = {"alpha": 1.0, "contrastive": False}
        else:
            raise ValueError(f"mode must be 'keyframe' or 'continuous', got {mode!r}")
        base["mode"] = mode
        base.update(overrides)
        return cls(**base)

    @classmethod
    def for_ablation(
        cls, name: str, mode: str = "keyframe", **overrides: Any
    ) -> ThesisModelConfig:
        """Config of one ablation case of thesis 6.3 (a key of :data:`ABLATIONS`)."""
        if name not in ABLATIONS:
            raise ValueError(
                f"unknown ablation {name!r}; expected one of {sorted(ABLATIONS)}"
            )
        merged = dict(ABLATIONS[name])
        merged.update(overrides)
        return cls.for_mode(mode, **merged)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ThesisModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown ThesisModelConfig fields: {unknown}")
        return cls(**data)


#: Overrides for the ablation study (thesis 6.3), on top of the mode's defaults.
#: In the continuous mode the contrastive loss is already off, so "no_decoder" equals
#: "no_decoder_no_contrastive" there and "no_contrastive" equals "normal".
ABLATIONS: dict[str, dict[str, Any]] = {
    "normal": {},
    # Effectively an auto-encoder: only L3 remains.
    "no_nsp": {"use_nsp": False},
    # Decoder and its loss terms (L2, L3) disabled: only L1 (+ contrastive) remains.
    "no_decoder": {"use_decoder": False},
    "no_decoder_no_contrastive": {"use_decoder": False, "contrastive": False},
    # The NSP gets only z_t, no end-effector poses.
    "no_action": {"use_action": False},
    "no_contrastive": {"contrastive": False},
}


# --------------------------------------------------------------------------- data


def as_demo_arrays(demo: Any) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(x, a)`` float64 arrays of one demonstration.

    Accepts a pair ``(x, a)``, a mapping with keys ``"x"`` and ``"a"`` or an object
    with attributes ``x`` and ``a``. Frames without an observation must already have
    been removed.
    """
    if isinstance(demo, dict):
        x, a = demo["x"], demo["a"]
    elif hasattr(demo, "x") and hasattr(demo, "a"):
        x, a = demo.x, demo.a
    elif isinstance(demo, (tuple, list)) and len(demo) == 2:
        x, a = demo
    else:
        raise TypeError(
            "a demonstration must be a pair (x, a), a dict with 'x' and 'a' or an "
            f"object with attributes x and a; got {type(demo).__name__}"
        )
    x = np.asarray(x, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    if x.ndim != 2 or a.ndim != 2:
        raise ValueError(
            f"x and a must be 2-D (T, D) and (T, 7); got shapes {x.shape}, {a.shape}"
        )
    if x.shape[0] != a.shape[0]:
        raise ValueError(
            f"x and a must have the same number of frames; got {x.shape[0]} and "
            f"{a.shape[0]}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(a))):
        raise ValueError("demonstration contains non-finite values")
    return x, a


@dataclass
class PaddedBatch:
    """Demonstrations padded to a common length.

    ``x`` (n, K, D) and ``a`` (n, K, A) are zero beyond each demo's length;
    ``lengths`` (n,) holds the frame counts and ``mask`` (n, K) marks real frames.
    """

    x: torch.Tensor
    a: torch.Tensor
    lengths: torch.Tensor
    mask: torch.Tensor

    @property
    def n(self) -> int:
        return int(self.x.shape[0])


def pad_demos(demos: Sequence[Any], dtype: torch.dtype = torch.float32) -> PaddedBatch:
    """Pad a list of demonstrations ``(x, a)`` (arrays or tensors) to a PaddedBatch.

    The values are used as given (no standardization).
    """
    if len(demos) == 0:
        raise ValueError("empty batch")
    xs, as_ = [], []
    for d in demos:
        if isinstance(d, (tuple, list)) and all(torch.is_tensor(v) for v in d):
            x, a = d
        else:
            x, a = as_demo_arrays(d)
        xs.append(torch.as_tensor(x, dtype=dtype))
        as_.append(torch.as_tensor(a, dtype=dtype))
    lengths = torch.tensor([x.shape[0] for x in xs], dtype=torch.long)
    k = int(lengths.max())
    n = len(xs)
    x_pad = xs[0].new_zeros((n, k, xs[0].shape[1]))
    a_pad = as_[0].new_zeros((n, k, as_[0].shape[1]))
    for i, (x, a) in enumerate(zip(xs, as_, strict=True)):
        x_pad[i, : x.shape[0]] = x
        a_pad[i, : a.shape[0]] = a
    mask = torch.arange(k)[None, :] < lengths[:, None]
    return PaddedBatch(x_pad, a_pad, lengths, mask)


def shuffle_batch(batch: PaddedBatch, generator: torch.Generator) -> PaddedBatch:
    """B_shuffled: permute the frames (x and a together) inside each demonstration.

    Each demo gets its own uniformly random permutation of its real frames, drawn
    from ``generator``; padding stays at the end.
    """
    keys = torch.rand(batch.mask.shape, generator=generator)
    keys = torch.where(batch.mask, keys, torch.full_like(keys, 2.0))
    perm = keys.argsort(dim=1)
    x = torch.gather(batch.x, 1, perm[..., None].expand_as(batch.x))
    a = torch.gather(batch.a, 1, perm[..., None].expand_as(batch.a))
    return PaddedBatch(x, a, batch.lengths, batch.mask)


# --------------------------------------------------------------------------- modules


class Encoder(nn.Module):
    """M_E: X -> Z, 2-layer MLP with ReLU (linear output)."""

    def __init__(self, input_dim: int, hidden: int, latent_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(input_dim, hidden), nn.ReLU(), nn.Linear(hidden, latent_dim)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Decoder(nn.Module):
    """M_D: Z -> X, 2-layer MLP with ReLU (linear output)."""

    def __init__(self, latent_dim: int, hidden: int, output_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(latent_dim, hidden), nn.ReLU(), nn.Linear(hidden, output_dim)
        )

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)


class NextStatePredictor(nn.Module):
    """M_N: single-layer Elman RNN (tanh) + dropout + linear output layer.

    Input at step t: ``concat(z_t, a_t, a_{t+1})`` (only ``z_t`` when
    ``use_action`` is False); output: ``z_hat_{t+1}``. The recurrent state carries
    the history of the demonstration up to t.
    """

    def __init__(
        self,
        latent_dim: int,
        action_dim: int,
        hidden: int,
        dropout: float,
        use_action: bool = True,
    ) -> None:
        super().__init__()
        self.use_action = use_action
        in_dim = latent_dim + (2 * action_dim if use_action else 0)
        self.rnn = nn.RNN(
            in_dim, hidden, num_layers=1, nonlinearity="tanh", batch_first=True
        )
        self.dropout = nn.Dropout(dropout)
        self.out = nn.Linear(hidden, latent_dim)

    def forward(
        self,
        z: torch.Tensor,
        a_now: torch.Tensor,
        a_next: torch.Tensor,
        h0: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``z`` (n, K, L), ``a_now`` / ``a_next`` (n, K, A) -> (z_hat (n, K, L), h)."""
        inp = torch.cat([z, a_now, a_next], dim=-1) if self.use_action else z
        out, h = self.rnn(inp, h0)
        return self.out(self.dropout(out)), h


class ThesisNetwork(nn.Module):
    """Encoder + optional Decoder + optional NextStatePredictor."""

    def __init__(
        self, input_dim: int, action_dim: int, config: ThesisModelConfig
    ) -> None:
        super().__init__()
        self.input_dim = int(input_dim)
        self.action_dim = int(action_dim)
        self.encoder = Encoder(input_dim, config.encoder_hidden, config.latent_dim)
        self.decoder = (
            Decoder(config.latent_dim, config.decoder_hidden, input_dim)
            if config.use_decoder
            else None
        )
        self.nsp = (
            NextStatePredictor(
                config.latent_dim,
                action_dim,
                config.rnn_hidden,
                config.dropout,
                config.use_action,
            )
            if config.use_nsp
            else None
        )


# --------------------------------------------------------------------------- losses


def _net_of(model: Any) -> ThesisNetwork:
    if isinstance(model, ThesisNetwork):
        return model
    net = getattr(model, "network_", None)
    if isinstance(net, ThesisNetwork):
        return net
    raise TypeError("expected a ThesisNetwork or a fitted ThesisModel")


def _as_batch(batch: PaddedBatch | Sequence[Any]) -> PaddedBatch:
    return batch if isinstance(batch, PaddedBatch) else pad_demos(batch)


def total_loss_terms(
    model: ThesisNetwork | ThesisModel,
    batch: PaddedBatch | Sequence[Any],
    config: ThesisModelConfig,
) -> dict[str, torch.Tensor]:
    """L1, L2, L3 and L_total of eq. 4.1 for one batch (network-input units).

    Terms of disabled modules are 0 (no NSP: L1 = L2 = 0; no decoder: L2 = L3 = 0).
    A demo with k frames contributes k - 1 terms (none if k = 1).
    """
    net = _net_of(model)
    b = _as_batch(batch)
    n = b.n
    z = net.encoder(b.x)  # (n, K, L)
    zero = z.new_zeros(())
    l1 = l2 = l3 = zero
    if b.x.shape[1] >= 2:
        # pair_mask[i, t] = 1 where frames t and t+1 (0-based) both exist, i.e. for
        # t = 0 .. k_i - 2, the thesis's t = 1 .. k - 1.
        pair_mask = b.mask[:, 1:].to(z.dtype)
        if net.nsp is not None:
            z_hat, _ = net.nsp(z[:, :-1], b.a[:, :-1], b.a[:, 1:])
            target = z[:, 1:].detach() if config.detach_l1_target else z[:, 1:]
            l1 = (((target - z_hat) ** 2).mean(-1) * pair_mask).sum() / n
            if net.decoder is not None:
                x_hat_next = net.decoder(z_hat)
                l2 = (((b.x[:, 1:] - x_hat_next) ** 2).mean(-1) * pair_mask).sum() / n
        if net.decoder is not None:
            x_rec = net.decoder(z[:, :-1])
            l3 = (((b.x[:, :-1] - x_rec) ** 2).mean(-1) * pair_mask).sum() / n
    if net.nsp is None:
        total = config.gamma * l3
    elif net.decoder is None:
        total = config.alpha * l1
    else:
        total = config.alpha * l1 + config.beta * l2 + config.gamma * l3
    return {"L1": l1, "L2": l2, "L3": l3, "L_total": total}


def thesis_losses(
    model: ThesisNetwork | ThesisModel,
    batch: PaddedBatch | Sequence[Any],
    config: ThesisModelConfig,
    generator: torch.Generator | None = None,
    shuffled: PaddedBatch | Sequence[Any] | None = None,
) -> dict[str, torch.Tensor]:
    """All loss terms of eq. 4.1 and 4.2 for one batch.

    Returns a dict of scalar tensors: ``L1``, ``L2``, ``L3``, ``L_total`` (on B),
    ``L_total_shuffled`` (L_total on B_shuffled), ``L_C`` (= max(0, margin -
    L_total_shuffled)) and ``L_final`` (= L_total + L_C). With
    ``config.contrastive`` False, ``L_total_shuffled`` and ``L_C`` are 0.

    ``batch`` is in network-input units (already standardized). ``shuffled`` gives
    B_shuffled explicitly; otherwise it is drawn with :func:`shuffle_batch` from
    ``generator`` (a fresh ``torch.Generator`` seeded with ``config.seed`` if None).
    Dropout follows the module's train/eval mode.
    """
    b = _as_batch(batch)
    terms = total_loss_terms(model, b, config)
    zero = terms["L_total"].new_zeros(())
    if config.contrastive:
        if shuffled is None:
            if generator is None:
                generator = torch.Generator().manual_seed(config.seed)
            shuffled = shuffle_batch(b, generator)
        shuffled_total = total_loss_terms(model, shuffled, config)["L_total"]
        l_c = torch.clamp(config.margin - shuffled_total, min=0.0)
    else:
        shuffled_total = zero
        l_c = zero
    terms["L_total_shuffled"] = shuffled_total
    terms["L_C"] = l_c
    terms["L_final"] = terms["L_total"] + l_c
    return terms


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


def _atomic_torch_save(obj: Any, path: Path) -> None:
    with atomic_open(path) as f:
        torch.save(obj, f)


class ThesisModel:
    """The thesis's representation model with a scikit-learn-like API.

    ``fit(demos)`` trains on a list of demonstrations ``(x, a)``; ``transform(x)``
    maps perceptual features (T, D) to latents (T, latent_dim) with the encoder.
    Demonstrations must not contain "no observation" frames (remove them upstream).

    Learned attributes: ``network_``, ``x_mean_``, ``x_std_``, ``input_dim_``,
    ``action_dim_``, ``history_`` (mean L_final per epoch, train mode),
    ``history_terms_`` (mean of every term per epoch), ``val_history_`` ((epoch,
    L_final) on the validation demos), ``select_history_`` ((epoch, score)),
    ``best_epoch_``, ``best_score_`` and ``optimizer_`` (the Adam optimiser of the
    last ``fit``, see :meth:`make_optimizer`).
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

    def __repr__(self) -> str:
        return f"ThesisModel({self.config!r})"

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
        return torch.optim.Adam(
            net.parameters(), lr=self.config.lr, weight_decay=self.config.weight_decay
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
        standardization an MSE of 1 means "as bad as predicting the mean".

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
        else:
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
        net = self._check_fitted()

        data = self._prepare(arrays)
        val_batch = self._prepare(validation) if validation else None
        n = data.n
        bs = n if cfg.batch_size is None else min(cfg.batch_size, n)
        self.history_, self.history_terms_ = [], []
        self.val_history_, self.select_history_ = [], []
        self.best_epoch_, self.best_score_ = None, None
        best_state: dict[str, torch.Tensor] | None = None

        gen = torch.Generator().manual_seed(cfg.seed)
        optimizer = self.make_optimizer()
        self.optimizer_ = optimizer
        term_names = ("L1", "L2", "L3", "L_C", "L_final")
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
            for epoch in range(cfg.epochs):
                if epoch in (0, freeze):
                    for param in copied:
                        param.requires_grad_(epoch >= freeze)
                net.train()
                order = torch.randperm(n, generator=gen)
                sums = dict.fromkeys(term_names, 0.0)
                n_batches = 0
                for start in range(0, n, bs):
                    idx = order[start : start + bs]
                    k = int(data.lengths[idx].max())
                    batch = PaddedBatch(
                        data.x[idx, :k],
                        data.a[idx, :k],
                        data.lengths[idx],
                        data.mask[idx, :k],
                    )
                    terms = thesis_losses(net, batch, cfg, generator=gen)
                    loss = terms["L_final"]
                    if loss.requires_grad:
                        optimizer.zero_grad(set_to_none=True)
                        loss.backward()
                        optimizer.step()
                    for name in term_names:
                        sums[name] += float(terms[name].detach())
                    n_batches += 1
                means = {k_: v / n_batches for k_, v in sums.items()}
                self.history_.append(means["L_final"])
                self.history_terms_.append(means)

                last = epoch == cfg.epochs - 1
                if (epoch + 1) % cfg.eval_every == 0 or last:
                    if val_batch is not None:
                        with _eval_mode(net), torch.no_grad():
                            vt = thesis_losses(
                                net,
                                val_batch,
                                cfg,
                                generator=torch.Generator().manual_seed(cfg.seed),
                            )
                        self.val_history_.append((epoch, float(vt["L_final"])))
                    if select_fn is not None:
                        with _eval_mode(net):
                            score = float(select_fn(self))
                        self.select_history_.append((epoch, score))
                        if self.best_score_ is None or score >= self.best_score_:
                            self.best_score_ = score
                            self.best_epoch_ = epoch
                            best_state = copy.deepcopy(net.state_dict())
        if best_state is not None:
            net.load_state_dict(best_state)
        elif cfg.epochs > 0:
            self.best_epoch_ = cfg.epochs - 1
        net.eval()
        self._warm_start = False
        return self

    # ----------------------------------------------------------------- inference

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Encode perceptual features ``x`` (T, D) to latents (T, latent_dim).

        Eval mode, no gradients; numpy float64 out. ``x`` must not contain
        "no observation" frames.
        """
        net = self._check_fitted()
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.input_dim_:
            raise ValueError(f"x must have shape (T, {self.input_dim_}); got {x.shape}")
        xt = torch.as_tensor(self._standardize(x), dtype=torch.float32)
        with _eval_mode(net), torch.no_grad():
            z = net.encoder(xt)
        return z.numpy().astype(np.float64)

    def transform_demos(self, demos: Sequence[Any]) -> list[np.ndarray]:
        """``transform`` of each demo's ``x`` (accepts (x, a) demos or bare x)."""
        out = []
        for d in demos:
            x = d if isinstance(d, np.ndarray) else as_demo_arrays(d)[0]
            out.append(self.transform(x))
        return out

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
        _atomic_torch_save(obj, Path(path))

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
