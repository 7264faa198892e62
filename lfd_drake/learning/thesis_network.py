"""The thesis model's parts (thesis chapter 4): settings, data, modules and losses.

:class:`~lfd_drake.learning.representation.ThesisModel` (the scikit-learn-like model
that trains and applies them) is built from these; they are public for tests and
for code that reuses a module (e.g. :mod:`lfd_drake.learning.domain`'s encoder).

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

The hinge's margin (``ThesisModelConfig.contrastive_margin``). Eq. 4.2 gives it as
an absolute number, 0.01, in the thesis's loss units; eq. 4.1 (which the losses
above follow: summed over a demo's frames, averaged over demos) fixes how the loss
grows with k but not its units, which are those of the features. Here ``x`` is
standardized per feature (an MSE of 1 is "as bad as predicting the mean"), so a
shuffled keyframe batch costs ~10-15 and ``0.01 - L_total(B_shuffled)`` is never
positive: the literal hinge never acts and "ours" is the "No Neg Loss" ablation
(measured on 8 box1 open keyframe positives, 100 epochs: L_C > 0 in 0 % of the
batches). Averaging per frame instead of summing would depart from eq. 4.1 and
still leave the shuffled loss more than 100x above 0.01. The default therefore keeps eq.
4.2's form and its intent (4.2.1: a shuffled demo is a negative that must not
look like a positive) and only expresses the margin in the loss's own scale, the
ordered batch's loss::

    "relative" (default): L_C = max(0, m * sg(L_total(B)) - L_total(B_shuffled))
    "literal":            L_C = max(0, margin - L_total(B_shuffled))   (eq. 4.2)

with ``m = relative_margin`` (1: a shuffled demo must cost at least as much as the
ordered one, the only value that needs no unit; the thesis gives none) and ``sg``
a stop-gradient: the margin is a constant of the batch, so L_C's gradient flows
only through ``L_total(B_shuffled)``, as in eq. 4.2. The relative hinge compares
two values of the same loss, so it has no units to get wrong: it acts on the
batches whose shuffled order the model predicts no worse than the true one.
Measured (same data, seed 0): 3 % of the batches, all in the first 20 epochs;
later a shuffled batch costs a median 2.8x (epochs 31-60) and 4.2x (61-100) an
ordered one without the hinge's help; the same fraction with "No Decoder". Every
training batch records whether ``L_C > 0`` (``L_C_active``).

Data contract: a demonstration is a pair ``(x, a)`` with ``x`` of shape (T, D)
(perceptual features) and ``a`` of shape (T, 7) (end-effector pose in the object frame:
translation xyz and unit quaternion wxyz). Frames flagged "no observation" must be
removed upstream, before a demonstration reaches this module: every row here is an
observed frame. Quaternion signs should be made consistent upstream (q and -q are the
same rotation but different network inputs).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

__all__ = [
    "ABLATIONS",
    "ACTION_DIM",
    "ARCHITECTURE_FIELDS",
    "CONTRASTIVE_MARGINS",
    "Decoder",
    "Encoder",
    "HasNetwork",
    "NextStatePredictor",
    "PaddedBatch",
    "ThesisModelConfig",
    "ThesisNetwork",
    "as_demo_arrays",
    "as_feature_frames",
    "demo_features",
    "elman_rnn",
    "keep_best_state",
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


#: Hinge margins of L_C (see the module docstring): ``"relative"`` (m times the
#: ordered batch's L_total, the default) and ``"literal"`` (eq. 4.2's absolute 0.01).
CONTRASTIVE_MARGINS = ("relative", "literal")
#: The margin of configs stored before ``contrastive_margin`` existed.
LEGACY_CONTRASTIVE_MARGIN = "literal"


# --------------------------------------------------------------------------- config


@dataclass
class ThesisModelConfig:
    """Hyper-parameters of :class:`~lfd_drake.learning.representation.ThesisModel`.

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
    #: How L_C's hinge margin is set (one of :data:`CONTRASTIVE_MARGINS`, see the
    #: module docstring): ``"relative"``, ``relative_margin`` times the ordered
    #: batch's L_total (the default: eq. 4.2's hinge at the scale of standardized
    #: inputs), or ``"literal"``, the absolute ``margin`` of eq. 4.2 (never active
    #: on standardized inputs).
    contrastive_margin: str = "relative"
    #: Absolute hinge margin of the ``"literal"`` L_C (thesis eq. 4.2: 0.01).
    margin: float = 0.01
    #: m of the ``"relative"`` L_C: a shuffled batch must cost at least m times the
    #: ordered one (1: not less; the thesis gives no relative value).
    relative_margin: float = 1.0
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
    #: :meth:`~lfd_drake.learning.representation.ThesisModel.fit`).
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
        if self.contrastive_margin not in CONTRASTIVE_MARGINS:
            raise ValueError(
                f"contrastive_margin must be one of {CONTRASTIVE_MARGINS}, got "
                f"{self.contrastive_margin!r}"
            )
        if not (math.isfinite(self.relative_margin) and self.relative_margin > 0):
            raise ValueError(
                f"relative_margin must be a positive number, got "
                f"{self.relative_margin!r}"
            )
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
        """The config of a stored dict (:meth:`to_json`). A dict stored before
        ``contrastive_margin`` existed was trained with the literal hinge and is
        read as ``"literal"``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown ThesisModelConfig fields: {unknown}")
        data = {"contrastive_margin": LEGACY_CONTRASTIVE_MARGIN, **data}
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


def demo_features(demo: Any) -> np.ndarray:
    """The features ``x`` (T, D), float64, of a demonstration (as
    :func:`as_demo_arrays` takes it) or of a bare (T, D) array."""
    if isinstance(demo, np.ndarray):
        x = np.asarray(demo, dtype=np.float64)
        if x.ndim != 2:
            raise ValueError(f"x must be 2-D (T, D); got shape {x.shape}")
        return x
    return as_demo_arrays(demo)[0]


def as_feature_frames(x: np.ndarray, input_dim: int | None) -> np.ndarray:
    """``x`` as float64 frames (T, input_dim), one frame (D,) as (1, D): the input
    check of every representation's ``transform``."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != input_dim:
        raise ValueError(f"x must have shape (T, {input_dim}); got {x.shape}")
    return x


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


class _TwoLayerMlp(nn.Module):
    """``in_dim -> hidden -> out_dim``: Linear, ReLU, Linear (as ``net``)."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim)
        )

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        return self.net(v)


class Encoder(_TwoLayerMlp):
    """M_E: X -> Z, 2-layer MLP with ReLU (linear output):
    ``Encoder(input_dim, hidden, latent_dim)``."""


class Decoder(_TwoLayerMlp):
    """M_D: Z -> X, 2-layer MLP with ReLU (linear output):
    ``Decoder(latent_dim, hidden, output_dim)``."""


class _ElmanTanh(torch.autograd.Function):
    """``nn.RNN``'s single-layer tanh recurrence with a hand-written backward.

    The forward computes the input projection of all frames at once, then
    ``h_t = tanh(pre_t + W_hh h_{t-1})`` with ``pre_t = W_ih x_t + b_ih + b_hh``
    (two in-place tensor operations a step); the backward is backpropagation
    through time in two tensor operations a step, the parameter and input
    gradients as one matrix product each after the loop. Autograd through
    ``nn.RNN`` on the CPU records several nodes per frame instead, and their
    overhead dominated training on continuous demos (~100 frames). Tensors are
    time-major (K, n, .).
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        inp: torch.Tensor,
        h0: torch.Tensor,
        w_ih: torch.Tensor,
        w_hh: torch.Tensor,
        b_ih: torch.Tensor,
        b_hh: torch.Tensor,
    ) -> torch.Tensor:
        # Both biases and the input term of every step at once; then one fused
        # multiply-add and one tanh a step, in place: ``out`` holds h_1 .. h_K.
        out = nn.functional.linear(inp, w_ih, b_ih).add_(b_hh)
        h = h0
        w_hh_t = w_hh.t()
        for out_t in out.unbind(0):
            h = out_t.addmm_(h, w_hh_t).tanh_()
        ctx.save_for_backward(inp, h0, w_ih, w_hh, out)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        inp, h0, w_ih, w_hh, out = ctx.saved_tensors
        dtanh = (1.0 - out * out).unbind(0)
        # dpre_t = (dL/dh_t + dpre_{t+1} W_hh) * tanh'(t), in place over a copy
        # of dL/dh (time-major, contiguous).
        dpre = grad_out.clone(memory_format=torch.contiguous_format)
        steps = dpre.unbind(0)
        last = len(steps) - 1
        steps[last].mul_(dtanh[last])
        for t in range(last, 0, -1):
            steps[t - 1].addmm_(steps[t], w_hh).mul_(dtanh[t - 1])
        hidden = out.shape[-1]
        flat = dpre.reshape(-1, hidden)
        need = ctx.needs_input_grad
        d_inp = dpre @ w_ih if need[0] else None
        d_h0 = steps[0] @ w_hh if need[1] else None
        d_w_ih = flat.t() @ inp.reshape(-1, inp.shape[-1]) if need[2] else None
        d_w_hh = None
        if need[3]:
            h_prev = torch.cat([h0[None], out[:-1]], dim=0).reshape(-1, hidden)
            d_w_hh = flat.t() @ h_prev
        d_b = flat.sum(0) if need[4] or need[5] else None
        d_b2 = d_b.clone() if d_b is not None else None  # one tensor per .grad
        return d_inp, d_h0, d_w_ih, d_w_hh, d_b, d_b2


def elman_rnn(
    rnn: nn.RNN, inp: torch.Tensor, h0: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``rnn(inp, h0)`` of a single-layer, unidirectional, batch-first tanh
    ``nn.RNN`` with biases; the same values (up to float rounding) and
    gradients, computed with :class:`_ElmanTanh` when a gradient is needed
    (``rnn`` itself otherwise). ``inp`` (n, K, I) -> (out (n, K, H), h (1, n, H))."""
    if not (
        rnn.num_layers == 1
        and not rnn.bidirectional
        and rnn.batch_first
        and rnn.bias
        and rnn.nonlinearity == "tanh"
        and rnn.proj_size == 0
    ):
        raise ValueError("elman_rnn needs a 1-layer batch-first tanh nn.RNN")
    params = (rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0)
    needs_grad = torch.is_grad_enabled() and (
        inp.requires_grad or any(p.requires_grad for p in params)
    )
    if not needs_grad or inp.shape[1] == 0:
        return rnn(inp, h0)
    start = inp.new_zeros((inp.shape[0], rnn.hidden_size)) if h0 is None else h0[0]
    out = _ElmanTanh.apply(inp.transpose(0, 1), start, *params)
    # Batch-first view of the time-major result: the strides nn.RNN returns.
    return out.transpose(0, 1), out[-1:]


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
        out, h = elman_rnn(self.rnn, inp, h0)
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


class HasNetwork(Protocol):
    """A fitted model holding its network (a
    :class:`~lfd_drake.learning.representation.ThesisModel`)."""

    network_: ThesisNetwork | None


def _net_of(model: ThesisNetwork | HasNetwork) -> ThesisNetwork:
    if isinstance(model, ThesisNetwork):
        return model
    net = getattr(model, "network_", None)
    if isinstance(net, ThesisNetwork):
        return net
    raise TypeError("expected a ThesisNetwork or a fitted ThesisModel")


def _as_batch(batch: PaddedBatch | Sequence[Any]) -> PaddedBatch:
    return batch if isinstance(batch, PaddedBatch) else pad_demos(batch)


def _squared_errors(target: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
    """``||target - pred||^2`` over the last dimension."""
    diff = target - pred
    return (diff * diff).sum(-1)


def total_loss_terms(
    model: ThesisNetwork | HasNetwork,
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
        # A term's sum over demos and pairs of MSEs, / n: the squared errors summed
        # over the vector's components, weighted with pair_mask / (n * width).
        z_weight = pair_mask / (n * z.shape[-1])
        x_weight = pair_mask / (n * b.x.shape[-1])
        z_now = z[:, :-1]
        if net.nsp is not None:
            z_hat, _ = net.nsp(z_now, b.a[:, :-1], b.a[:, 1:])
            target = z[:, 1:].detach() if config.detach_l1_target else z[:, 1:]
            l1 = (_squared_errors(target, z_hat) * z_weight).sum()
            if net.decoder is not None:
                # M_D of z_hat_{t+1} (L2) and of z_t (L3) in one pass: the two
                # halves of one batch, the same sums as two calls.
                x_hat = net.decoder(torch.cat([z_hat, z_now], dim=0))
                x_target = torch.cat([b.x[:, 1:], b.x[:, :-1]], dim=0)
                err = _squared_errors(x_target, x_hat).view(2, n, -1)
                l2, l3 = (err * x_weight).sum(dim=(1, 2)).unbind(0)
        elif net.decoder is not None:
            x_rec = net.decoder(z_now)
            l3 = (_squared_errors(b.x[:, :-1], x_rec) * x_weight).sum()
    if net.nsp is None:
        total = config.gamma * l3
    elif net.decoder is None:
        total = config.alpha * l1
    else:
        total = config.alpha * l1 + config.beta * l2 + config.gamma * l3
    return {"L1": l1, "L2": l2, "L3": l3, "L_total": total}


def thesis_losses(
    model: ThesisNetwork | HasNetwork,
    batch: PaddedBatch | Sequence[Any],
    config: ThesisModelConfig,
    generator: torch.Generator | None = None,
    shuffled: PaddedBatch | Sequence[Any] | None = None,
) -> dict[str, torch.Tensor]:
    """All loss terms of eq. 4.1 and 4.2 for one batch.

    Returns a dict of scalar tensors: ``L1``, ``L2``, ``L3``, ``L_total`` (on B),
    ``L_total_shuffled`` (L_total on B_shuffled), ``L_C`` (= max(0, margin -
    L_total_shuffled), the margin per ``config.contrastive_margin``: ``margin``
    or ``relative_margin * L_total`` without its gradient), ``L_C_active`` (1.0 if
    L_C > 0, else 0.0) and ``L_final`` (= L_total + L_C). With
    ``config.contrastive`` False, ``L_total_shuffled``, ``L_C`` and
    ``L_C_active`` are 0.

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
        if config.contrastive_margin == "literal":
            margin: torch.Tensor | float = config.margin
        else:
            margin = config.relative_margin * terms["L_total"].detach()
        l_c = torch.clamp(margin - shuffled_total, min=0.0)
    else:
        shuffled_total = zero
        l_c = zero
    terms["L_total_shuffled"] = shuffled_total
    terms["L_C"] = l_c
    terms["L_C_active"] = (l_c.detach() > 0).to(l_c.dtype)
    terms["L_final"] = terms["L_total"] + l_c
    return terms


# ------------------------------------------------------------------------- training


def keep_best_state(
    module: nn.Module,
    best_state: dict[str, torch.Tensor] | None,
    n_epochs: int,
    best_epoch: int | None,
) -> int | None:
    """The end of a training loop with epoch selection: loads ``best_state`` (the
    selected epoch's parameters, if one was kept) into ``module`` and leaves it in
    eval mode. Returns the epoch the parameters are from: ``best_epoch`` when a
    state was kept, else the last one (``best_epoch`` as given after 0 epochs)."""
    if best_state is not None:
        module.load_state_dict(best_state)
    elif n_epochs > 0:
        best_epoch = n_epochs - 1
    module.eval()
    return best_epoch
