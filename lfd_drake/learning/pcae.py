"""Point cloud autoencoder (PCAE) of Achlioptas et al. 2018, in torch (no Drake).

Architecture (``optas/latent_3d_points``, ``ae_templates.py``, the ICLR'18 one):

- encoder: 1-D convolutions with kernel 1 (a shared per-point MLP), filters
  ``[64, 128, 128, 256, code_dim]``, each followed by BatchNorm1d and ReLU, then a
  max over the points -> ``code_dim`` (128) features;
- decoder: fully connected ``[256, 256, n_points * 3]``, ReLU on the hidden layers,
  linear output;
- loss: Chamfer distance (squared distances, mean over both directions);
- training: Adam, batch 50, learning rate 5e-4.

Input normalisation (a deliberate choice): NO per-cloud centring or scaling. The
goal models must see the lid angle, the object's size and where the points lie
relative to the object, and a per-cloud centring/scaling would hide part of that
(an opening lid moves the centroid; scaling erases size). Callers express each
cloud in the object frame ``O`` (:func:`lfd_drake.perception.pose.to_object_frame`
with the pose from ``object_pose_from_points``), so position and yaw are already
normalised by the object's pose. Inside the network the coordinates (metres) are
multiplied by one fixed constant, ``input_scale`` (default 5: a 0.3 m object spans
1.5 units), stored in the weight file's header. Clouds must have exactly
``n_points`` points (``lfd_drake.perception.geometry.resample_points``).

Weight files are ``.npz`` archives (no pickle): a JSON header (``header`` entry)
with the architecture and format version, plus one array per tensor. A *full*
file holds encoder and decoder (to resume training); an *encoder* file only the
encoder, which is all that feature extraction needs (what ships).

Loading validates the whole file before any weight is used (:func:`read_weights`):
it is a zip archive, every member passes its CRC-32, the header names this format
and an architecture, the arrays have the shapes that architecture needs (the
``load_state_dict`` check) and finite values (batch-norm variances non-negative),
and the loaded encoder gives finite features for a fixed test cloud. Any failure is
a :class:`WeightsError` (a ``ValueError``) whose message starts with the file's path.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from lfd_drake.fileio import atomic_savez

__all__ = [
    "DEFAULT_DECODER_HIDDEN",
    "DEFAULT_ENCODER_FILTERS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "PcaeFeatures",
    "PointCloudAutoencoder",
    "WeightsError",
    "chamfer_distance",
    "read_header",
    "read_weights",
]

#: Encoder filters before the last layer (whose width is ``code_dim``).
DEFAULT_ENCODER_FILTERS = (64, 128, 128, 256)
DEFAULT_DECODER_HIDDEN = (256, 256)
FORMAT_NAME = "lfd_drake.pcae"
FORMAT_VERSION = 1


def _to_bn3(x: torch.Tensor) -> torch.Tensor:
    """``(B, N, 3)`` or ``(B, 3, N)`` -> ``(B, N, 3)``; ``(B, 3, 3)`` means N = 3."""
    if x.ndim != 3:
        raise ValueError(
            f"expected a (B, N, 3) or (B, 3, N) batch, got {tuple(x.shape)}"
        )
    if x.shape[2] == 3:
        return x
    if x.shape[1] == 3:
        return x.transpose(1, 2)
    raise ValueError(f"expected a (B, N, 3) or (B, 3, N) batch, got {tuple(x.shape)}")


def _nearest(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """For each point of ``a`` (B, N, 3), the index of its nearest point in ``b``.

    ``argmin_j |a_i - b_j|^2 = argmin_j (|b_j|^2 - 2 a_i . b_j)``, one batched
    matrix product (what ``torch.cdist`` does inside, without the root and the
    ``|a_i|^2`` term), reduced over the contiguous last axis.
    """
    d = torch.baddbmm((b * b).sum(-1).unsqueeze(1), a, b.transpose(1, 2), alpha=-2.0)
    return d.argmin(dim=2)


def chamfer_distance(
    a: torch.Tensor, b: torch.Tensor, reduction: str = "mean", chunk: int = 8
) -> torch.Tensor:
    """Chamfer distance between batches of clouds ``(B, N, 3)`` and ``(B, M, 3)``.

    ``mean_i min_j |a_i - b_j|^2 + mean_j min_i |a_i - b_j|^2`` per cloud (squared
    distances, mean over both directions, as in Achlioptas et al.). Nearest
    neighbours are found without gradient from batched squared distances (in
    chunks of ``chunk`` clouds, so no ``B x N x M`` matrix is held whole or kept
    for backward); the loss is then the squared distance to the chosen
    neighbour, whose gradient equals that of the min (away from ties).

    Args:
        reduction: ``"mean"`` over the batch (scalar), or ``"none"`` (``(B,)``).
    """
    a, b = _to_bn3(a), _to_bn3(b)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"batch sizes differ: {a.shape[0]} vs {b.shape[0]}")
    with torch.no_grad():
        ad, bd = a.detach(), b.detach()
        ia, ib = [], []
        for s in range(0, a.shape[0], chunk):
            ia.append(_nearest(ad[s : s + chunk], bd[s : s + chunk]))
            ib.append(_nearest(bd[s : s + chunk], ad[s : s + chunk]))
        nn_ab, nn_ba = torch.cat(ia), torch.cat(ib)
    b_near = torch.gather(b, 1, nn_ab.unsqueeze(-1).expand(-1, -1, 3))
    a_near = torch.gather(a, 1, nn_ba.unsqueeze(-1).expand(-1, -1, 3))
    per = ((a - b_near) ** 2).sum(-1).mean(-1) + ((b - a_near) ** 2).sum(-1).mean(-1)
    if reduction == "mean":
        return per.mean()
    if reduction == "none":
        return per
    raise ValueError(f"reduction must be 'mean' or 'none', got {reduction!r}")


class PointCloudAutoencoder(nn.Module):
    """Achlioptas et al. 2018 autoencoder; inputs and outputs in metres.

    Args:
        n_points: points per cloud (the decoder's output size).
        code_dim: width of the last encoder layer = code size.
        encoder_filters: widths of the encoder layers before the last.
        decoder_hidden: widths of the decoder's hidden layers.
        input_scale: fixed factor applied to the coordinates (see module doc).
    """

    def __init__(
        self,
        n_points: int = 2048,
        code_dim: int = 128,
        encoder_filters: Sequence[int] = DEFAULT_ENCODER_FILTERS,
        decoder_hidden: Sequence[int] = DEFAULT_DECODER_HIDDEN,
        input_scale: float = 5.0,
    ) -> None:
        super().__init__()
        self.n_points = int(n_points)
        self.code_dim = int(code_dim)
        self.encoder_filters = [int(f) for f in encoder_filters] + [self.code_dim]
        self.decoder_sizes = [int(f) for f in decoder_hidden] + [self.n_points * 3]
        self.input_scale = float(input_scale)
        layers: list[nn.Module] = []
        c_in = 3
        for c_out in self.encoder_filters:
            layers += [nn.Conv1d(c_in, c_out, 1), nn.BatchNorm1d(c_out), nn.ReLU()]
            c_in = c_out
        self.encoder = nn.Sequential(*layers)
        dec: list[nn.Module] = []
        f_in = self.code_dim
        for i, f_out in enumerate(self.decoder_sizes):
            dec.append(nn.Linear(f_in, f_out))
            if i < len(self.decoder_sizes) - 1:
                dec.append(nn.ReLU())
            f_in = f_out
        self.decoder = nn.Sequential(*dec)

    def architecture(self) -> dict:
        """Fields recorded in a weight file's header and checked on loading."""
        return {
            "n_points": self.n_points,
            "code_dim": self.code_dim,
            "encoder_filters": list(self.encoder_filters),
            "decoder_sizes": list(self.decoder_sizes),
            "input_scale": self.input_scale,
        }

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3)`` or ``(B, 3, N)`` clouds (metres) -> ``(B, code_dim)``."""
        x = _to_bn3(x) * self.input_scale
        return self.encoder(x.transpose(1, 2)).amax(dim=2)

    def decode(self, code: torch.Tensor) -> torch.Tensor:
        """``(B, code_dim)`` -> ``(B, n_points, 3)`` clouds (metres)."""
        out = self.decoder(code).view(-1, self.n_points, 3)
        return out / self.input_scale

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(reconstruction (B, n_points, 3), code (B, code_dim))``."""
        code = self.encode(x)
        return self.decode(code), code


# ---------------------------------------------------------------------- weight files
class WeightsError(ValueError):
    """A PCAE weight file that cannot be used; the message starts with its path.

    Attributes:
        path: the file.
        reason: what is wrong, without the path.
    """

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def _read_members(path: Path) -> dict[str, np.ndarray]:
    """Every ``.npy`` member of the archive, each read whole (which checks its
    CRC-32) before numpy parses it."""
    if not zipfile.is_zipfile(path):
        raise WeightsError(
            path,
            "not a PCAE weight file: not a .npz archive (no zip directory: "
            "truncated, or another kind of file)",
        )
    arrays: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(path) as z:
        for info in z.infolist():
            data = z.read(info)  # raises BadZipFile on a CRC mismatch
            name = info.filename.removesuffix(".npy")
            arrays[name] = np.load(io.BytesIO(data), allow_pickle=False)
    return arrays


def _parse_header(path: Path, arrays: dict[str, np.ndarray]) -> dict:
    if "header" not in arrays:
        raise WeightsError(path, "not a PCAE weight file (no 'header' entry)")
    header = json.loads(str(arrays["header"]))
    if not isinstance(header, dict):
        raise WeightsError(path, "not a PCAE weight file (header is not a mapping)")
    if header.get("format") != FORMAT_NAME:
        raise WeightsError(
            path,
            f"format: file has {header.get('format')!r}, expected {FORMAT_NAME!r}",
        )
    if header.get("format_version") != FORMAT_VERSION:
        raise WeightsError(
            path,
            f"format_version: file has {header.get('format_version')}, "
            f"expected {FORMAT_VERSION}",
        )
    return header


def read_weights(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """A weight file's header and weights (``{"encoder.0.weight": array, ...}``),
    all members CRC-checked, the weights checked finite.

    Raises:
        FileNotFoundError: no such file.
        WeightsError: anything else wrong with the file (named in the message).
    """
    path = Path(path)
    if not path.is_file():
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such PCAE weight file")
        raise WeightsError(path, "not a file")
    try:
        arrays = _read_members(path)
        header = _parse_header(path, arrays)
    except WeightsError:
        raise
    except Exception as e:  # zipfile, zlib, numpy and json errors of a damaged file
        raise WeightsError(
            path, f"damaged or not a PCAE weight file ({type(e).__name__}: {e})"
        ) from None
    weights = {k[2:]: v for k, v in arrays.items() if k.startswith("w/")}
    for name, w in weights.items():
        if w.dtype.kind not in "fiu":
            raise WeightsError(path, f"weights: {name} has dtype {w.dtype}")
        if not np.isfinite(w).all():
            raise WeightsError(path, f"weights: {name} has non-finite values")
        if name.endswith("running_var") and (w < 0).any():
            raise WeightsError(path, f"weights: {name} has negative variances")
    return header, weights


def read_header(path: str | os.PathLike) -> dict:
    """Reads (and checks, as :func:`read_weights`) a weight file; its JSON header.

    Raises:
        FileNotFoundError: no such file.
        WeightsError: naming the file.
    """
    return read_weights(path)[0]


def _check_probe(path: Path, model: PointCloudAutoencoder) -> None:
    """The encoder's features of a fixed cloud must be finite (catches weights that
    overflow, which finite values alone do not exclude)."""
    rng = np.random.default_rng(0)
    cloud = (0.1 * rng.standard_normal((1, model.n_points, 3))).astype(np.float32)
    with torch.no_grad():
        code = model.encode(torch.from_numpy(cloud).to(next(model.parameters())))
    if not torch.isfinite(code).all():
        raise WeightsError(path, "weights give non-finite features for a test cloud")


class PcaeFeatures:
    """Scikit-learn-like wrapper: ``fit`` the autoencoder, ``transform`` to codes.

    Clouds are ``(B, n_points, 3)`` arrays in metres, in the object frame ``O``
    (see the module docstring for why there is no per-cloud normalisation).

    Attributes (after ``fit`` or ``load``):
        model_: the :class:`PointCloudAutoencoder`.
        loss_history_: mean training Chamfer loss per epoch, in normalised units
            (metres times ``input_scale``, squared).
        val_loss_history_: the same on the validation clouds, if given.
        has_decoder_: False after loading an encoder-only file.
    """

    def __init__(
        self,
        n_points: int = 2048,
        code_dim: int = 128,
        encoder_filters: Sequence[int] = DEFAULT_ENCODER_FILTERS,
        decoder_hidden: Sequence[int] = DEFAULT_DECODER_HIDDEN,
        input_scale: float = 5.0,
        device: str | torch.device = "cpu",
    ) -> None:
        self.n_points = int(n_points)
        self.code_dim = int(code_dim)
        self.encoder_filters = tuple(int(f) for f in encoder_filters)
        self.decoder_hidden = tuple(int(f) for f in decoder_hidden)
        self.input_scale = float(input_scale)
        self.device = torch.device(device)
        self.model_: PointCloudAutoencoder | None = None
        self.has_decoder_ = False
        self.loss_history_: list[float] = []
        self.val_loss_history_: list[float] = []

    @classmethod
    def untrained(cls, seed: int = 0, **params: Any) -> PcaeFeatures:
        """A PCAE with the initial weights ``fit(seed=seed)`` starts from, in
        evaluation mode (e.g. for tests and benchmarks that need no trained
        features). ``params``: the constructor's."""
        pcae = cls(**params)
        pcae.model_ = pcae._build(seed)
        pcae.model_.eval()
        pcae.has_decoder_ = True
        return pcae

    # ------------------------------------------------------------------ helpers
    def _build(self, seed: int) -> PointCloudAutoencoder:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = PointCloudAutoencoder(
                self.n_points,
                self.code_dim,
                self.encoder_filters,
                self.decoder_hidden,
                self.input_scale,
            )
        return model.to(self.device)

    def _check_clouds(self, clouds: np.ndarray) -> np.ndarray:
        X = np.asarray(clouds, dtype=np.float32)
        if X.ndim == 2:
            X = X[None]
        if X.ndim != 3 or X.shape[2] != 3:
            if X.ndim == 3 and X.shape[1] == 3:
                X = np.ascontiguousarray(X.transpose(0, 2, 1))
            else:
                raise ValueError(f"clouds: expected (B, N, 3), got {np.shape(clouds)}")
        if X.shape[1] != self.n_points:
            raise ValueError(
                f"clouds have {X.shape[1]} points, the PCAE expects {self.n_points} "
                "(use perception.geometry.resample_points)"
            )
        if not np.isfinite(X).all():
            raise ValueError("clouds contain non-finite coordinates")
        return X

    def _require_model(self) -> PointCloudAutoencoder:
        if self.model_ is None:
            raise RuntimeError("PcaeFeatures: call fit() or load() first")
        return self.model_

    # --------------------------------------------------------------------- API
    def fit(
        self,
        clouds: np.ndarray,
        epochs: int = 100,
        batch_size: int = 50,
        lr: float = 5e-4,
        seed: int = 0,
        val_clouds: np.ndarray | None = None,
        warm_start: bool = False,
        progress: bool = True,
    ) -> PcaeFeatures:
        """Trains the autoencoder with Adam on the Chamfer loss.

        Args:
            clouds: ``(n, n_points, 3)`` training clouds (metres, frame ``O``).
            epochs: passes over the data.
            batch_size: minibatch size (50 in the paper); a last batch of one cloud
                is dropped (batch norm needs two).
            lr: Adam learning rate (5e-4 in the paper).
            seed: seeds the initial weights and the shuffling.
            val_clouds: optional clouds for ``val_loss_history_``.
            warm_start: continue from the current weights (e.g. after ``load``).
            progress: show a tqdm bar.
        """
        X = self._check_clouds(clouds)
        if len(X) < 2:
            raise ValueError("fit needs at least 2 clouds (batch norm)")
        V = None if val_clouds is None else self._check_clouds(val_clouds)
        if not (warm_start and self.model_ is not None):
            self.model_ = self._build(seed)
            self.loss_history_, self.val_loss_history_ = [], []
        elif not self.has_decoder_:
            raise RuntimeError("cannot train from an encoder-only file")
        model = self.model_
        self.has_decoder_ = True
        opt = torch.optim.Adam(model.parameters(), lr=lr)
        rng = np.random.default_rng(seed)
        scale = self.input_scale
        epoch_iter = range(epochs)
        if progress:
            from tqdm.auto import tqdm

            epoch_iter = tqdm(epoch_iter, desc="PCAE", unit="epoch")
        for _ in epoch_iter:
            model.train()
            order = rng.permutation(len(X))
            total, count = 0.0, 0
            for s in range(0, len(X), batch_size):
                idx = order[s : s + batch_size]
                if len(idx) < 2:
                    continue
                xb = torch.from_numpy(X[idx]).to(self.device)
                recon, _ = model(xb)
                loss = chamfer_distance(recon * scale, xb * scale)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
                count += len(idx)
            self.loss_history_.append(total / max(count, 1))
            if V is not None:
                self.val_loss_history_.append(self.reconstruction_loss(V))
            if progress:
                epoch_iter.set_postfix(loss=f"{self.loss_history_[-1]:.4g}")
        model.eval()
        return self

    @torch.no_grad()
    def transform(self, clouds: np.ndarray, batch_size: int = 8) -> np.ndarray:
        """Codes of ``(B, n_points, 3)`` clouds, eval mode -> ``(B, code_dim)`` float64.

        A single ``(n_points, 3)`` cloud gives a ``(1, code_dim)`` array. Batch norm
        uses its running statistics, so a cloud's code does not depend on the
        batch. Small batches are fastest on a CPU (the per-point activations of a
        few clouds fit in cache): about 5 ms a 2048-point cloud on one core.
        """
        model = self._require_model()
        X = self._check_clouds(clouds)
        model.eval()
        out = [
            model.encode(torch.from_numpy(X[s : s + batch_size]).to(self.device)).cpu()
            for s in range(0, len(X), batch_size)
        ]
        return torch.cat(out).double().numpy() if out else np.zeros((0, self.code_dim))

    @torch.no_grad()
    def reconstruct(self, clouds: np.ndarray, batch_size: int = 8) -> np.ndarray:
        """Autoencoded clouds ``(B, n_points, 3)`` in metres (needs the decoder)."""
        model = self._require_model()
        if not self.has_decoder_:
            raise RuntimeError("reconstruct needs the decoder (loaded encoder-only)")
        X = self._check_clouds(clouds)
        model.eval()
        out = [
            model(torch.from_numpy(X[s : s + batch_size]).to(self.device))[0].cpu()
            for s in range(0, len(X), batch_size)
        ]
        return torch.cat(out).numpy()

    @torch.no_grad()
    def reconstruction_loss(self, clouds: np.ndarray, batch_size: int = 8) -> float:
        """Mean Chamfer loss (normalised units, as ``loss_history_``) in eval mode."""
        X = self._check_clouds(clouds)
        R = self.reconstruct(X, batch_size)
        s = self.input_scale
        loss = chamfer_distance(
            torch.from_numpy(R) * s, torch.from_numpy(X) * s, "none"
        )
        return float(loss.mean())

    # ------------------------------------------------------------------- files
    def _header(self, kind: str) -> dict:
        model = self._require_model()
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "kind": kind,
            **model.architecture(),
            "torch_version": torch.__version__,
            "epochs_trained": len(self.loss_history_),
            "final_loss": self.loss_history_[-1] if self.loss_history_ else None,
        }

    def save(self, path: str | os.PathLike, encoder_only: bool = False) -> Path:
        """Writes the weights and a JSON header to ``path`` (``.npz``), atomically.

        ``encoder_only=True`` writes just the encoder (about 0.5 MB; the full file
        with the 2048 x 3 decoder is about 7 MB), which is all ``transform`` needs.
        """
        model = self._require_model()
        if not encoder_only and not self.has_decoder_:
            raise RuntimeError("no trained decoder to save; pass encoder_only=True")
        kind = "encoder" if encoder_only else "full"
        state = model.encoder.state_dict() if encoder_only else model.state_dict()
        prefix = "encoder." if encoder_only else ""
        arrays = {f"w/{prefix}{k}": v.detach().cpu().numpy() for k, v in state.items()}
        arrays["header"] = np.array(json.dumps(self._header(kind), sort_keys=True))
        path = Path(path)
        atomic_savez(path, arrays)
        return path

    def load(self, path: str | os.PathLike, encoder_only: bool = False) -> PcaeFeatures:
        """Loads weights, checking the file's architecture against this instance.

        The whole file is validated first (:func:`read_weights`), and the loaded
        encoder must give finite features for a fixed test cloud.

        Raises:
            FileNotFoundError: no such file.
            WeightsError: naming the file and the first problem, e.g.
                ``"pcae.npz: n_points: file has 1024, expected 2048"``; also when the
                file is encoder-only and ``encoder_only`` is False.
        """
        path = Path(path)
        header, state_np = read_weights(path)
        expected = self._build(0).architecture()
        for field, want in expected.items():
            have = header.get(field)
            if have != want:
                raise WeightsError(path, f"{field}: file has {have}, expected {want}")
        kind = header.get("kind")
        if kind not in ("full", "encoder"):
            raise WeightsError(
                path, f"kind: file has {kind!r}, expected 'full' or 'encoder'"
            )
        if kind == "encoder" and not encoder_only:
            raise WeightsError(
                path,
                "kind: file has 'encoder', expected 'full' "
                "(pass encoder_only=True to load an encoder-only file)",
            )
        model = self._build(0)
        state = {k: torch.from_numpy(v) for k, v in state_np.items()}
        if encoder_only:
            enc = {
                k[len("encoder.") :]: v
                for k, v in state.items()
                if k.startswith("encoder.")
            }
            try:
                model.encoder.load_state_dict(enc)
            except RuntimeError as e:
                raise WeightsError(path, f"weights: {e}") from None
        else:
            try:
                model.load_state_dict(state)
            except RuntimeError as e:
                raise WeightsError(path, f"weights: {e}") from None
        model.eval()
        _check_probe(path, model)
        self.model_ = model
        self.has_decoder_ = not encoder_only
        self.loss_history_, self.val_loss_history_ = [], []
        return self

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike,
        encoder_only: bool | None = None,
        device: str | torch.device = "cpu",
    ) -> PcaeFeatures:
        """Builds an instance with the architecture recorded in the file and loads it.

        ``encoder_only=None`` loads whatever the file holds.

        Raises:
            FileNotFoundError: no such file.
            WeightsError: anything wrong with the file (see :meth:`load`).
        """
        header = read_header(path)
        try:
            code_dim = int(header["code_dim"])
            n_points = int(header["n_points"])
            enc = [int(f) for f in header["encoder_filters"]]
            dec = [int(f) for f in header["decoder_sizes"]]
            scale = float(header["input_scale"])
            ok = (
                enc
                and enc[-1] == code_dim
                and dec
                and dec[-1] == 3 * n_points
                and min(enc + dec + [n_points]) > 0
                and np.isfinite(scale)
                and scale > 0
            )
        except (KeyError, TypeError, ValueError) as e:
            raise WeightsError(path, f"architecture in header: {e!r}") from None
        if not ok:
            raise WeightsError(path, f"inconsistent architecture in header: {header}")
        obj = cls(n_points, code_dim, enc[:-1], dec[:-1], scale, device)
        if encoder_only is None:
            encoder_only = header.get("kind") == "encoder"
        return obj.load(path, encoder_only=encoder_only)
