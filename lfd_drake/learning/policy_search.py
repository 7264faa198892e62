"""PI2-ES-Cov policy search (the variant in Eteke et al.'s research code, T-RO 2020).

Parameters ``theta`` are an ``(n_bases, n_dims)`` array (DMP weights, or keyframe-HMM
emission means).  Exploration is Gaussian with one ``n_dims x n_dims`` covariance per
basis (bases independent).  One update:

1. :meth:`PI2ESCov.ask` draws ``n_rollouts`` (K = 6, the thesis) parameter samples
   ``theta_k[b] = mean[b] + L_b z``, ``L_b L_b^T = Sigma_b``, ``z ~ N(0, I)``.
2. The caller executes them and :meth:`PI2ESCov.tell` receives their **returns, which
   are maximised** (the learned POMRP reward; pass ``-cost`` for a cost).
3. Elites: the best ``n_elites`` (K_e = 5) among *all* rollouts told so far
   (``reuse_samples=True``, sample reuse) or among this update's rollouts only.
4. Weights of the elites, ranked best first (k = 1..K_e):
   ``'rank'``: ``P(k) = ln(rank_alpha (K_e + 1)) - ln k`` normalised to sum 1 (the
   CMA-ES form; ``rank_alpha = 1`` keeps every weight positive, CMA-ES's own choice
   ``ln((K_e + 1)/2)`` corresponds to ``rank_alpha = 0.5`` and gives the worst elites
   negative weights, which is refused here); or ``'pibb'`` (PI^BB, Stulp & Sigaud
   2012): ``P_k ∝ exp(-h (J_k - min J)/(max J - min J))`` with costs ``J = -return``,
   ``h = pibb_h = 10``.
5. Mean: ``w <- w + sum_e P_e (w_e - w)``.
6. Covariance per basis: ``Sigma_b = sum_e P_e (w_e,b - c_b)(w_e,b - c_b)^T`` with
   ``c`` the mean *before* the update (``covariance_centre='old_mean'``, as in
   PI^BB / CMA-ES rank-mu, so a successful step widens the search along it) or after
   it (``'new_mean'``); optionally low-passed with the previous covariance
   (``covariance_learning_rate``, 1 = replace, as the authors' code does);
   projected to the nearest symmetric positive (semi)definite matrix in the
   Frobenius norm (Higham 1988: symmetrise, clip eigenvalues) with the eigenvalues
   floored at
   ``max(min_eigenvalue, min_eigenvalue_ratio * mean eigenvalue of the initial
   Sigma_b)``.  The floor matters: K_e = 5 elites give a rank <= 5 estimate for
   n_dims = 6-7, and without a floor exploration collapses.

Every random draw comes from one ``numpy`` Generator seeded in the constructor; the
whole state (including the Generator's) round-trips through :meth:`state_dict` /
:meth:`load_state_dict` (plain numpy / JSON types), so a run can be resumed and
continues bit-identically.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lfd_drake.fileio import atomic_write_text

__all__ = [
    "PI2ESCovConfig",
    "PI2ESCov",
    "rank_weights",
    "pibb_weights",
    "nearest_positive_definite",
    "covariances_from_samples",
    "from_json",
    "to_json",
]


@dataclass
class PI2ESCovConfig:
    """Settings of :class:`PI2ESCov` (defaults: thesis 7.1 and the authors' code).

    Attributes:
        n_rollouts: rollouts per update (K; 6 in the thesis, 5 in the authors' code).
        n_elites: elites used in an update (K_e = 5).
        reuse_samples: elites from all rollouts so far (True) or this update only.
        weighting: ``'rank'`` (CMA-ES-style rank weights) or ``'pibb'``.
        rank_alpha: ``alpha`` of ``P(k) = ln(alpha (K_e + 1)) - ln k``.
        pibb_h: eliteness ``h`` of PI^BB.
        update_covariance: adapt the covariances (False: keep the initial ones).
        covariance_centre: ``'old_mean'`` or ``'new_mean'`` (see the module).
        covariance_learning_rate: ``Sigma <- (1-lr) Sigma + lr Sigma_new``.
        min_eigenvalue: absolute eigenvalue floor of every ``Sigma_b``.
        min_eigenvalue_ratio: floor relative to the mean eigenvalue of the initial
            ``Sigma_b``.
    """

    n_rollouts: int = 6
    n_elites: int = 5
    reuse_samples: bool = True
    weighting: Literal["rank", "pibb"] = "rank"
    rank_alpha: float = 1.0
    pibb_h: float = 10.0
    update_covariance: bool = True
    covariance_centre: Literal["old_mean", "new_mean"] = "old_mean"
    covariance_learning_rate: float = 1.0
    min_eigenvalue: float = 1e-12
    min_eigenvalue_ratio: float = 1e-4

    def validate(self) -> None:
        """Raise ``ValueError`` on inconsistent settings."""
        if self.n_rollouts < 1 or self.n_elites < 1:
            raise ValueError("n_rollouts and n_elites must be >= 1")
        if not self.reuse_samples and self.n_elites > self.n_rollouts:
            raise ValueError("without sample reuse n_elites must be <= n_rollouts")
        if self.weighting not in ("rank", "pibb"):
            raise ValueError("weighting must be 'rank' or 'pibb'")
        if self.weighting == "rank" and self.rank_alpha * (self.n_elites + 1) <= (
            self.n_elites
        ):
            raise ValueError(
                "rank_alpha * (n_elites + 1) must exceed n_elites (positive weights)"
            )
        if self.covariance_centre not in ("old_mean", "new_mean"):
            raise ValueError("covariance_centre must be 'old_mean' or 'new_mean'")
        if not 0.0 < self.covariance_learning_rate <= 1.0:
            raise ValueError("covariance_learning_rate must be in (0, 1]")


def rank_weights(n_elites: int, alpha: float = 1.0) -> np.ndarray:
    """``P(k) = ln(alpha (K_e + 1)) - ln k``, k = 1..K_e, normalised to sum 1."""
    k = np.arange(1, n_elites + 1)
    w = np.log(alpha * (n_elites + 1)) - np.log(k)
    if np.any(w <= 0):
        raise ValueError("rank weights must be positive; increase alpha")
    return w / w.sum()


def pibb_weights(returns: np.ndarray, h: float = 10.0) -> np.ndarray:
    """PI^BB weights of returns (maximised): ``exp(-h (J - min J)/(max J - min J))``.

    ``J = -returns``; equal returns give uniform weights.  Normalised to sum 1.
    """
    J = -np.asarray(returns, dtype=float)
    span = J.max() - J.min()
    if span <= 0.0:
        return np.full(J.shape, 1.0 / J.size)
    w = np.exp(-h * (J - J.min()) / span)
    return w / w.sum()


def nearest_positive_definite(A: np.ndarray, min_eigenvalue: float = 0.0) -> np.ndarray:
    """Nearest symmetric matrix to ``A`` with eigenvalues ``>= min_eigenvalue``.

    Frobenius-nearest symmetric positive semidefinite matrix (Higham 1988): take the
    symmetric part and clip its negative eigenvalues; here they are clipped at the
    floor ``min_eigenvalue`` (> 0 makes the result positive definite).
    """
    B = 0.5 * (np.asarray(A, dtype=float) + np.asarray(A, dtype=float).T)
    vals, vecs = np.linalg.eigh(B)
    vals = np.maximum(vals, min_eigenvalue)
    out = (vecs * vals) @ vecs.T
    return 0.5 * (out + out.T)


def covariances_from_samples(
    samples: np.ndarray,
    scale: float = 1.0,
    regulariser: float = 1e-8,
    regulariser_ratio: float = 1e-2,
) -> np.ndarray:
    """Initial exploration covariances (n_bases, n_dims, n_dims) from demo parameters.

    ``samples`` (n_demos, n_bases, n_dims), e.g. the DMP weights fitted to each demo.
    Per basis: the sample covariance (ddof 1) times ``scale``, plus
    ``(regulariser + regulariser_ratio * trace / n_dims) I`` because a handful of
    demos gives a singular estimate (rank <= n_demos - 1).  With one demo only the
    absolute ``regulariser`` remains: pass a meaningful one.
    """
    S = np.asarray(samples, dtype=float)
    if S.ndim != 3:
        raise ValueError("samples must be (n_demos, n_bases, n_dims)")
    N, B, D = S.shape
    out = np.empty((B, D, D))
    for b in range(B):
        C = np.cov(S[:, b, :], rowvar=False, ddof=1) if N > 1 else np.zeros((D, D))
        C = scale * np.atleast_2d(C)
        reg = regulariser + regulariser_ratio * np.trace(C) / D
        out[b] = nearest_positive_definite(C + reg * np.eye(D), regulariser)
    return out


def to_json(obj: Any) -> Any:
    """``obj`` (e.g. :meth:`PI2ESCov.state_dict`) as JSON-able values: arrays
    as ``{"__ndarray__": list, "dtype": str}``, numpy scalars as Python ones;
    :func:`from_json` inverts it."""
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, dict):
        return {k: to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def from_json(obj: Any) -> Any:
    """The values :func:`to_json` encoded (its arrays with their dtypes)."""
    if isinstance(obj, dict):
        if "__ndarray__" in obj:
            return np.asarray(obj["__ndarray__"], dtype=obj["dtype"])
        return {k: from_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_json(v) for v in obj]
    return obj


class PI2ESCov:
    """PI2-ES-Cov with per-basis exploration covariances; returns are maximised.

    Args:
        mean: initial parameters (n_bases, n_dims) (e.g. the imitation DMP's weights).
        covariances: initial exploration covariances: (n_bases, n_dims, n_dims), one
            (n_dims, n_dims) shared by all bases, or a scalar variance.
        config: :class:`PI2ESCovConfig` (defaults if ``None``).
        seed: seed of the Generator used for every draw.

    Attributes:
        mean_: current (greedy) parameters (n_bases, n_dims).
        covariances_: current exploration covariances (n_bases, n_dims, n_dims).
        history_: one dict per update (returns, elite returns, weights, best so far).
        n_updates_: updates done.
        pool_thetas_, pool_returns_: every rollout told so far (for sample reuse).
    """

    def __init__(
        self,
        mean: np.ndarray,
        covariances: np.ndarray | float,
        config: PI2ESCovConfig | None = None,
        seed: int | None = 0,
    ) -> None:
        self.config = PI2ESCovConfig() if config is None else config
        self.config.validate()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        mean = np.asarray(mean, dtype=float)
        if mean.ndim != 2:
            raise ValueError("mean must be (n_bases, n_dims)")
        self.n_bases, self.n_dims = mean.shape
        self.mean_ = mean.copy()
        C = np.asarray(covariances, dtype=float)
        B, D = self.n_bases, self.n_dims
        if C.ndim == 0:
            C = np.broadcast_to(float(C) * np.eye(D), (B, D, D))
        elif C.shape == (D, D):
            C = np.broadcast_to(C, (B, D, D))
        if C.shape != (B, D, D):
            raise ValueError(f"covariances must be ({B}, {D}, {D}), got {C.shape}")
        self.initial_covariances_ = np.array(
            [nearest_positive_definite(c, self.config.min_eigenvalue) for c in C]
        )
        self.covariances_ = self.initial_covariances_.copy()
        self.eigenvalue_floor_ = np.maximum(
            self.config.min_eigenvalue,
            self.config.min_eigenvalue_ratio
            * np.trace(self.initial_covariances_, axis1=1, axis2=2)
            / D,
        )
        self.pool_thetas_ = np.empty((0, B, D))
        self.pool_returns_ = np.empty(0)
        self.history_: list[dict[str, Any]] = []
        self.n_updates_ = 0

    @classmethod
    def from_demonstrations(
        cls,
        demo_params: np.ndarray,
        config: PI2ESCovConfig | None = None,
        seed: int | None = 0,
        mean: np.ndarray | None = None,
        scale: float = 1.0,
        regulariser: float = 1e-8,
        regulariser_ratio: float = 1e-2,
    ) -> PI2ESCov:
        """Initialise from the parameters of each demo (n_demos, n_bases, n_dims).

        ``mean`` defaults to the demos' mean parameters; the covariances come from
        :func:`covariances_from_samples`.
        """
        demo_params = np.asarray(demo_params, dtype=float)
        m = demo_params.mean(axis=0) if mean is None else mean
        C = covariances_from_samples(demo_params, scale, regulariser, regulariser_ratio)
        return cls(m, C, config, seed)

    # ------------------------------------------------------------------ ask/tell
    def ask(self, n: int | None = None) -> list[np.ndarray]:
        """Draw ``n`` (default ``n_rollouts``) parameter samples (n_bases, n_dims)."""
        n = self.config.n_rollouts if n is None else int(n)
        L = np.linalg.cholesky(self.covariances_)  # (B, D, D)
        z = self.rng.standard_normal((n, self.n_bases, self.n_dims))
        eps = np.einsum("bij,nbj->nbi", L, z)
        return [self.mean_ + e for e in eps]

    def tell(self, thetas: list[np.ndarray] | np.ndarray, returns: np.ndarray) -> None:
        """Update from rollouts ``thetas`` and their returns (maximised).

        ``returns`` (K,) episode returns, or (K, T) per-step rewards that are summed
        (per-step PI2 weighting is not implemented; the update is episodic).
        """
        th = np.asarray(thetas, dtype=float).reshape(-1, self.n_bases, self.n_dims)
        R = np.asarray(returns, dtype=float)
        if R.ndim == 2:
            R = R.sum(axis=1)
        if R.shape != (th.shape[0],):
            raise ValueError("one return per rollout is needed")
        if not np.all(np.isfinite(R)):
            raise ValueError("returns must be finite")
        cfg = self.config
        self.pool_thetas_ = np.concatenate([self.pool_thetas_, th])
        self.pool_returns_ = np.concatenate([self.pool_returns_, R])
        cand_th, cand_R = (
            (self.pool_thetas_, self.pool_returns_) if cfg.reuse_samples else (th, R)
        )
        # Stable sort, best (highest return) first; ties keep the told order.
        order = np.argsort(-cand_R, kind="stable")[: cfg.n_elites]
        elites, elite_R = cand_th[order], cand_R[order]
        if cfg.weighting == "rank":
            P = rank_weights(len(order), cfg.rank_alpha)
        else:
            P = pibb_weights(elite_R, cfg.pibb_h)
        old_mean = self.mean_.copy()
        self.mean_ = old_mean + np.einsum("e,ebd->bd", P, elites - old_mean)
        if cfg.update_covariance:
            centre = old_mean if cfg.covariance_centre == "old_mean" else self.mean_
            dev = elites - centre  # (E, B, D)
            new = np.einsum("e,ebi,ebj->bij", P, dev, dev)
            lr = cfg.covariance_learning_rate
            new = (1.0 - lr) * self.covariances_ + lr * new
            self.covariances_ = np.array(
                [
                    nearest_positive_definite(c, f)
                    for c, f in zip(new, self.eigenvalue_floor_, strict=True)
                ]
            )
        self.n_updates_ += 1
        self.history_.append(
            {
                "update": self.n_updates_,
                "returns": R.tolist(),
                "mean_return": float(R.mean()),
                "best_return": float(R.max()),
                "best_return_so_far": float(self.pool_returns_.max()),
                "elite_returns": elite_R.tolist(),
                "elite_weights": P.tolist(),
                "exploration_std": float(
                    np.sqrt(np.trace(self.covariances_, axis1=1, axis2=2).mean())
                ),
            }
        )

    @property
    def best_theta_(self) -> np.ndarray:
        """Parameters of the best rollout told so far."""
        if self.pool_returns_.size == 0:
            raise AttributeError("no rollouts told yet")
        return self.pool_thetas_[int(np.argmax(self.pool_returns_))].copy()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Complete state: numpy arrays and plain Python values (JSON via ``save``)."""
        return {
            "config": asdict(self.config),
            "seed": self.seed,
            "mean": self.mean_.copy(),
            "covariances": self.covariances_.copy(),
            "initial_covariances": self.initial_covariances_.copy(),
            "eigenvalue_floor": self.eigenvalue_floor_.copy(),
            "pool_thetas": self.pool_thetas_.copy(),
            "pool_returns": self.pool_returns_.copy(),
            "n_updates": self.n_updates_,
            "history": json.loads(json.dumps(self.history_)),
            "rng_state": json.dumps(self.rng.bit_generator.state),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (continues bit-identically)."""
        names = {f.name for f in fields(PI2ESCovConfig)}
        self.config = PI2ESCovConfig(
            **{k: v for k, v in state["config"].items() if k in names}
        )
        self.config.validate()
        self.seed = state["seed"]
        self.mean_ = np.array(state["mean"], dtype=float)
        self.n_bases, self.n_dims = self.mean_.shape
        B, D = self.n_bases, self.n_dims
        self.covariances_ = np.array(state["covariances"], dtype=float).reshape(B, D, D)
        self.initial_covariances_ = np.array(
            state["initial_covariances"], dtype=float
        ).reshape(B, D, D)
        self.eigenvalue_floor_ = np.array(state["eigenvalue_floor"], dtype=float)
        self.pool_thetas_ = np.array(state["pool_thetas"], dtype=float).reshape(
            -1, B, D
        )
        self.pool_returns_ = np.array(state["pool_returns"], dtype=float).ravel()
        self.n_updates_ = int(state["n_updates"])
        self.history_ = json.loads(json.dumps(state["history"]))
        rng_state = state["rng_state"]
        if isinstance(rng_state, str):
            rng_state = json.loads(rng_state)
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = rng_state

    def save(self, path: str | Path) -> None:
        """Write :meth:`state_dict` as JSON."""
        atomic_write_text(path, json.dumps(to_json(self.state_dict())))

    @classmethod
    def load(cls, path: str | Path) -> PI2ESCov:
        """Read a JSON file written by :meth:`save`."""
        state = from_json(json.loads(Path(path).read_text()))
        obj = cls(np.zeros((1, 1)), 1.0)
        obj.load_state_dict(state)
        return obj
