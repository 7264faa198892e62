"""Goal model: a Gaussian HMM on skill-specific latents, and its monitor (thesis 3.3).

* :class:`GoalHMM` fits an hmmlearn ``GaussianHMM`` (diagonal covariances,
  Baum-Welch) on the latent sequences of the training demonstrations, choosing the
  number of hidden states by AIC from a small candidate set (the framework's authors
  used {5, 6, 8, 10, 12}). The terminal states are the Viterbi states at the last
  frame of each training demo, and the success threshold on the log-likelihood
  separates training demos from their order-reversed versions (thesis 3.3.2).
* :meth:`GoalHMM.monitor` judges an execution: failure if its final Viterbi state is
  not terminal or its log-likelihood is below the threshold.
* :class:`ForwardFilter` runs the scaled forward algorithm online, one frame at a time,
  for reward computation during a rollout; it also has a "no observation" step.

Sequences are latents ``z`` of shape (T, d), one row per observed frame; frames flagged
"no observation" are removed upstream for fitting and batch monitoring (use
:meth:`ForwardFilter.skip` online).
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from hmmlearn.hmm import GaussianHMM
from scipy.special import logsumexp
from threadpoolctl import threadpool_limits

from lfd_drake.fileio import load_tagged_pickle, save_tagged_pickle

__all__ = [
    "DEFAULT_CANDIDATES",
    "ForwardFilter",
    "GoalHMM",
    "MonitorResult",
    "best_threshold",
    "hmm_n_parameters",
    "optimal_threshold_accuracy",
    "threshold_accuracy",
]

#: Candidate numbers of hidden states (Eteke et al.'s research code).
DEFAULT_CANDIDATES: tuple[int, ...] = (5, 6, 8, 10, 12)

_log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- helpers


def hmm_n_parameters(n_states: int, n_features: int) -> int:
    """Free parameters of a diagonal-covariance Gaussian HMM.

    (n - 1) start probabilities + n (n - 1) transition probabilities (each row sums
    to 1) + n d means + n d variances.
    """
    n, d = int(n_states), int(n_features)
    return (n - 1) + n * (n - 1) + n * d + n * d


def threshold_accuracy(
    threshold: float, pos_scores: Sequence[float], neg_scores: Sequence[float]
) -> float:
    """Accuracy of "success iff score >= threshold" on positives and negatives."""
    pos = np.asarray(pos_scores, dtype=np.float64)
    neg = np.asarray(neg_scores, dtype=np.float64)
    correct = np.count_nonzero(pos >= threshold) + np.count_nonzero(neg < threshold)
    return correct / (pos.size + neg.size)


def best_threshold(
    pos_scores: Sequence[float], neg_scores: Sequence[float]
) -> tuple[float, float]:
    """Threshold of thesis 3.3.2 and its accuracy on the given scores.

    All scores are sorted; every midpoint between two consecutive distinct values is
    a candidate, and the one that best separates positives (success: score >=
    threshold) from negatives (failure: score < threshold) is returned. Among
    candidates with equal accuracy the one in the widest gap wins (the most robust
    separation), then the lowest. If all scores are equal the threshold is that value.
    Returns ``(threshold, accuracy)``.
    """
    pos = np.asarray(pos_scores, dtype=np.float64).ravel()
    neg = np.asarray(neg_scores, dtype=np.float64).ravel()
    if pos.size == 0 or neg.size == 0:
        raise ValueError("best_threshold needs at least one positive and one negative")
    values = np.unique(np.concatenate([pos, neg]))
    if not np.all(np.isfinite(values)):
        raise ValueError("scores must be finite")
    if values.size == 1:
        thr = float(values[0])
        return thr, threshold_accuracy(thr, pos, neg)
    mids = 0.5 * (values[:-1] + values[1:])
    gaps = values[1:] - values[:-1]
    # correct(thr) = #pos >= thr + #neg < thr, vectorised over candidates.
    pos_sorted, neg_sorted = np.sort(pos), np.sort(neg)
    n_pos_above = pos.size - np.searchsorted(pos_sorted, mids, side="left")
    n_neg_below = np.searchsorted(neg_sorted, mids, side="left")
    acc = (n_pos_above + n_neg_below) / (pos.size + neg.size)
    best = np.flatnonzero(acc == acc.max())
    pick = best[np.argmax(gaps[best])]  # argmax returns the first (lowest) on ties
    return float(mids[pick]), float(acc[pick])


def optimal_threshold_accuracy(
    pos_scores: Sequence[float],
    neg_scores: Sequence[float],
    pos_valid: Sequence[bool] | None = None,
    neg_valid: Sequence[bool] | None = None,
) -> float:
    """Highest accuracy any threshold achieves on these (test) scores (thesis 6.1).

    ``pos_valid`` / ``neg_valid`` mark executions that passed the terminal-state
    check; the others are predicted failures whatever the threshold. Every distinct
    score and +inf (nothing passes) are tried as thresholds (success iff valid and
    score >= threshold), which covers every achievable split.
    """
    pos = np.asarray(pos_scores, dtype=np.float64).ravel()
    neg = np.asarray(neg_scores, dtype=np.float64).ravel()
    if pos.size + neg.size == 0:
        raise ValueError("no scores")
    pv = np.ones(pos.size, bool) if pos_valid is None else np.asarray(pos_valid, bool)
    nv = np.ones(neg.size, bool) if neg_valid is None else np.asarray(neg_valid, bool)
    if pv.shape != pos.shape or nv.shape != neg.shape:
        raise ValueError("valid masks must match the scores' shapes")
    cands = np.concatenate([np.unique(np.concatenate([pos, neg])), [np.inf]])
    pos_ok = pv[None, :] & (pos[None, :] >= cands[:, None])
    neg_ok = nv[None, :] & (neg[None, :] >= cands[:, None])
    correct = pos_ok.sum(1) + (~neg_ok).sum(1)
    return float(correct.max() / (pos.size + neg.size))


def _as_seq(z: Any, n_features: int | None = None) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64)
    if z.ndim == 1:
        z = z[:, None] if n_features == 1 else z[None, :]
    if z.ndim != 2 or z.shape[0] == 0:
        raise ValueError(
            f"a latent sequence must be a non-empty (T, d) array; got {z.shape}"
        )
    if n_features is not None and z.shape[1] != n_features:
        raise ValueError(f"latents have {z.shape[1]} dims, the model has {n_features}")
    if not np.all(np.isfinite(z)):
        raise ValueError("latent sequence contains non-finite values")
    return z


class FlooredGaussianHMM(GaussianHMM):
    """hmmlearn ``GaussianHMM`` whose variances never drop below ``min_covar``.

    hmmlearn uses ``min_covar`` only at initialisation; its M-step lets a state's
    variance shrink towards 0 when the state covers a few (near-)identical frames
    (keyframe demos start and end with near-identical frames, continuous ones have
    long static stretches). The likelihood then diverges and the model overfits the
    training frames. Here the floor is re-applied after every M-step. Scoring,
    decoding and sampling are hmmlearn's.

    Two more repairs after each M-step keep the model valid on few demonstrations:

    * a state no frame is assigned to (posterior mass ~0) keeps its previous mean and
      variance (hmmlearn would compute 0 / 0);
    * a state with no observed outgoing transition, typically a terminal state seen
      only at the last frames of the demos, gets a zero transition row from hmmlearn
      (which then refuses to score); it is made absorbing (self-transition 1), the
      natural reading of "the skill ends here".
    """

    #: Compute the emission (log-)likelihoods of all sequences in one call per
    #: E-step (the same numbers: a frame's row depends on that frame only);
    #: hmmlearn computes them once per sequence, an overhead of about a fifth of a
    #: fit on short keyframe demos. ``False`` restores the per-sequence calls (the
    #: tests compare the two bit for bit).
    batch_emissions: bool = True

    def _take_rows(self, X: np.ndarray) -> np.ndarray | None:
        """The precomputed emission rows of the sequence ``X`` the E-step is on
        (used once), or None."""
        rows = self.__dict__.pop("_next_rows", None)
        return rows if rows is not None and rows.shape[0] == X.shape[0] else None

    def _compute_log_likelihood(self, X: np.ndarray) -> np.ndarray:
        rows = self._take_rows(X)
        return super()._compute_log_likelihood(X) if rows is None else rows

    def _compute_likelihood(self, X: np.ndarray) -> np.ndarray:
        rows = self._take_rows(X)
        return super()._compute_likelihood(X) if rows is None else rows

    def _do_estep(self, X: np.ndarray, lengths: Any) -> tuple[dict[str, Any], float]:
        # hmmlearn's E-step (base._AbstractHMM._do_estep), sequence by sequence in
        # the same order, with the emission rows computed for all frames at once.
        if not self.batch_emissions or lengths is None:
            return super()._do_estep(X, lengths)
        bounds = np.cumsum([0, *np.asarray(lengths, dtype=int)])
        if bounds[-1] != X.shape[0]:
            return super()._do_estep(X, lengths)
        log_rows = super()._compute_log_likelihood(X)
        if self.implementation == "scaling":
            with np.errstate(under="ignore"):
                rows, fit = np.exp(log_rows), self._fit_scaling
        else:
            rows, fit = log_rows, self._fit_log
        stats = self._initialize_sufficient_statistics()
        self._estep_begin()
        curr_logprob = 0
        try:
            for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
                sub_X = X[start:stop]
                self._next_rows = rows[start:stop]
                lattice, logprob, posteriors, fwdlattice, bwdlattice = fit(sub_X)
                self._accumulate_sufficient_statistics(
                    stats, sub_X, lattice, posteriors, fwdlattice, bwdlattice
                )
                curr_logprob += logprob
        finally:
            # Rows a failed pass did not use must not reach a later call.
            self.__dict__.pop("_next_rows", None)
        return stats, curr_logprob

    def _compute_posteriors_log(
        self, fwdlattice: np.ndarray, bwdlattice: np.ndarray
    ) -> np.ndarray:
        # hmmlearn normalises every frame with scipy's logsumexp, whose per-call
        # overhead was half of a fit's time on these short sequences (one call per
        # sequence and EM iteration). The same computation in plain numpy.
        log_gamma = fwdlattice + bwdlattice
        if log_gamma.shape[1] == 1:
            return np.ones_like(log_gamma)
        peak = np.max(log_gamma, axis=1, keepdims=True)
        peak[~np.isfinite(peak)] = 0.0
        with np.errstate(under="ignore", divide="ignore"):
            shifted = np.exp(log_gamma - peak)
            log_gamma -= peak + np.log(np.sum(shifted, axis=1, keepdims=True))
            return np.exp(log_gamma)

    def _do_mstep(self, stats: dict[str, Any]) -> None:
        old_means = np.array(self.means_, copy=True)
        old_covars = np.array(self._covars_, copy=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            super()._do_mstep(stats)
        dead = ~(stats["post"] > 1e-10)
        if dead.any():
            self.means_[dead] = old_means[dead]
            self._covars_[dead] = old_covars[dead]
        if self.covariance_type == "diag":
            self._covars_ = np.maximum(self._covars_, self.min_covar)
        rows = self.transmat_.sum(axis=1)
        no_exit = np.flatnonzero(~(rows > 0) | ~np.isfinite(rows))
        if no_exit.size:
            trans = np.array(self.transmat_, copy=True)
            trans[no_exit] = 0.0
            trans[no_exit, no_exit] = 1.0
            self.transmat_ = trans


# --------------------------------------------------------------------------- monitor


@dataclass(frozen=True)
class MonitorResult:
    """Outcome of :meth:`GoalHMM.monitor` for one execution."""

    success: bool
    #: Forward-algorithm log-likelihood log p(z_1..T).
    log_likelihood: float
    #: log_likelihood / T.
    normalized_log_likelihood: float
    #: Viterbi state at the last frame.
    final_state: int
    #: "ok", "final state N not terminal", "log-likelihood below threshold" (both
    #: reasons joined with "; " when both apply).
    reason: str
    #: Whether the final state is terminal / the score reaches the threshold.
    terminal_ok: bool = True
    above_threshold: bool = True
    #: The value compared with the threshold (normalized or raw, per the model).
    score: float = 0.0


class GoalHMM:
    """Goal model of thesis 3.3: Gaussian HMM + terminal states + threshold.

    Parameters
    ----------
    candidates:
        Numbers of hidden states tried; AIC picks one. A candidate is skipped when
        the training data cannot support it: more states than training frames, or
        more free parameters than scalar observations (hmmlearn's own degeneracy
        criterion). If no candidate is feasible the largest feasible smaller number
        of states is used (with a warning).
    normalize_by_length:
        Compare per-frame log-likelihoods (log L / T) with the threshold (default)
        instead of raw ones. Raw log-likelihoods grow linearly with the number of
        frames, and demonstrations of the same skill have different lengths (keyframe
        demos a handful of frames, continuous ones tens); with a raw threshold, length
        rather than goal achievement would decide, and a short near-miss would beat a
        long success.
    min_covar:
        Variance floor *relative* to the mean per-dimension variance of the training
        latents (the absolute floor is ``min_covar * mean(var(Z))``). Relative so the
        same setting works for latents of different scales (ours, PCA, UMAP). See
        :class:`FlooredGaussianHMM` for why a floor is needed at all; 1e-2 puts a
        state's std at >= ~10 % of the data's typical std, which keeps states
        estimated from a few frames of ~10 demos from becoming needle-sharp.
    n_init:
        Baum-Welch restarts per candidate (different seeds); the best log-likelihood
        is kept (EM finds local optima).
    n_iter, tol:
        EM iterations and convergence tolerance (hmmlearn).
    seed:
        Base random_state (restart r of candidate n uses seed + 1000 r + n).
    n_threads:
        Limit of BLAS / OpenMP threads while fitting (``None``: no limit). The data
        are tiny (hundreds of frames), so the k-means initialisation's thread pool is
        pure overhead; on a busy 2-core machine it made a fit 5x slower.

    Learned attributes: ``hmm_``, ``n_states_``, ``n_features_``, ``aic_`` (candidate
    -> AIC), ``log_likelihoods_`` (candidate -> training log-likelihood),
    ``skipped_candidates_``, ``covar_floor_``, ``terminal_states_``,
    ``train_scores_``, ``reversed_scores_``, ``threshold_``,
    ``threshold_accuracy_``.
    """

    def __init__(
        self,
        candidates: Sequence[int] = DEFAULT_CANDIDATES,
        normalize_by_length: bool = True,
        min_covar: float = 1e-2,
        n_init: int = 3,
        n_iter: int = 100,
        tol: float = 1e-3,
        seed: int = 0,
        n_threads: int | None = 1,
    ) -> None:
        cands = tuple(sorted({int(c) for c in candidates}))
        if not cands or cands[0] < 1:
            raise ValueError(f"candidates must be positive integers; got {candidates}")
        if n_init < 1:
            raise ValueError("n_init must be >= 1")
        if min_covar <= 0:
            raise ValueError("min_covar must be > 0")
        self.candidates = cands
        self.normalize_by_length = bool(normalize_by_length)
        self.min_covar = float(min_covar)
        self.n_init = int(n_init)
        self.n_iter = int(n_iter)
        self.tol = float(tol)
        self.seed = int(seed)
        self.n_threads = n_threads
        self.hmm_: FlooredGaussianHMM | None = None

    def __repr__(self) -> str:
        return (
            f"GoalHMM(candidates={self.candidates}, normalize_by_length="
            f"{self.normalize_by_length}, min_covar={self.min_covar}, "
            f"n_init={self.n_init}, seed={self.seed})"
        )

    # ----------------------------------------------------------------- fitting

    def _fit_one(
        self, X: np.ndarray, lengths: list[int], n: int, floor: float
    ) -> tuple[FlooredGaussianHMM, float]:
        best: tuple[FlooredGaussianHMM, float] | None = None
        for r in range(self.n_init):
            hmm = self._baum_welch(X, lengths, n, floor, self.seed + 1000 * r + n)
            ll = float(hmm.score(X, lengths))
            if np.isfinite(ll) and (best is None or ll > best[1]):
                best = (hmm, ll)
        if best is None:
            raise RuntimeError(f"HMM with {n} states: no restart gave a finite fit")
        return best

    def _baum_welch(
        self, X: np.ndarray, lengths: list[int], n: int, floor: float, seed: int
    ) -> FlooredGaussianHMM:
        """One EM fit. hmmlearn's scaled forward-backward is run first: the same EM
        as its log-space one (the same iterates and log-likelihoods to rounding)
        at 2-2.5x the speed; where it underflows the fit is redone in log space.
        Scoring always uses log space (an order-reversed demo's likelihood
        underflows the scaled pass)."""
        for implementation in ("scaling", "log"):
            # A fresh context per fit: threadpool_limits applies its limits when
            # made, so a second `with` on the same one would not limit the refit.
            limits = (
                threadpool_limits(limits=self.n_threads)
                if self.n_threads is not None
                else contextlib.nullcontext()
            )
            hmm = FlooredGaussianHMM(
                n_components=n,
                covariance_type="diag",
                min_covar=floor,
                covars_prior=0.0,
                n_iter=self.n_iter,
                tol=self.tol,
                random_state=seed,
                implementation=implementation,
            )
            try:
                with warnings.catch_warnings(), limits:
                    warnings.simplefilter("ignore")  # KMeans / convergence chatter
                    hmm.fit(X, lengths)
            except ValueError as e:
                if implementation == "log" or "underflow" not in str(e):
                    raise
                continue
            hmm.implementation = "log"
            return hmm
        raise AssertionError("unreachable")

    def fit(self, latent_demos: Sequence[np.ndarray]) -> GoalHMM:
        """Fit on the latent sequences (T_i, d) of the training demonstrations."""
        seqs = [_as_seq(z) for z in latent_demos]
        if not seqs:
            raise ValueError("fit() needs at least one latent sequence")
        d = seqs[0].shape[1]
        if any(z.shape[1] != d for z in seqs):
            raise ValueError("all latent sequences must have the same dimension")
        X = np.concatenate(seqs, axis=0)
        lengths = [z.shape[0] for z in seqs]
        n_frames = X.shape[0]
        scale = float(np.mean(np.var(X, axis=0)))
        floor = self.min_covar * (scale if scale > 0 else 1.0)

        def feasible(n: int) -> bool:
            return n <= n_frames and hmm_n_parameters(n, d) <= X.size

        use = [n for n in self.candidates if feasible(n)]
        self.skipped_candidates_ = [n for n in self.candidates if not feasible(n)]
        if not use:
            smaller = [n for n in range(self.candidates[0] - 1, 0, -1) if feasible(n)]
            if not smaller:
                raise ValueError(
                    f"{n_frames} frames of {d} dims cannot support any HMM"
                )
            use = [smaller[0]]
            warnings.warn(
                f"no candidate in {self.candidates} is supported by {n_frames} "
                f"frames of {d} dims; using {use[0]} states",
                RuntimeWarning,
                stacklevel=2,
            )
        self.aic_: dict[int, float] = {}
        self.log_likelihoods_: dict[int, float] = {}
        models: dict[int, FlooredGaussianHMM] = {}
        for n in use:
            hmm, ll = self._fit_one(X, lengths, n, floor)
            models[n] = hmm
            self.log_likelihoods_[n] = ll
            self.aic_[n] = 2.0 * hmm_n_parameters(n, d) - 2.0 * ll
        # min AIC; ties go to fewer states (candidates are sorted ascending).
        self.n_states_ = min(self.aic_, key=lambda n: (self.aic_[n], n))
        self.hmm_ = models[self.n_states_]
        self.n_features_ = d
        self.covar_floor_ = floor
        _log.debug("GoalHMM AIC %s -> %d states", self.aic_, self.n_states_)

        self.terminal_states_ = {int(self.viterbi(z)[-1]) for z in seqs}
        self.train_scores_ = np.array([self.threshold_score(z) for z in seqs])
        self.reversed_scores_ = np.array([self.threshold_score(z[::-1]) for z in seqs])
        self.threshold_, self.threshold_accuracy_ = best_threshold(
            self.train_scores_, self.reversed_scores_
        )
        return self

    # ----------------------------------------------------------------- inference

    def _check(self) -> FlooredGaussianHMM:
        if self.hmm_ is None:
            raise RuntimeError("GoalHMM is not fitted; call fit()")
        return self.hmm_

    def score(self, z_seq: np.ndarray) -> float:
        """Forward log-likelihood log p(z_1..T) (hmmlearn ``score``)."""
        hmm = self._check()
        return float(hmm.score(_as_seq(z_seq, self.n_features_)))

    def threshold_score(self, z_seq: np.ndarray) -> float:
        """The value compared with ``threshold_``: log L / T or log L."""
        z = _as_seq(z_seq, self._check().n_features)
        ll = float(self.hmm_.score(z))  # type: ignore[union-attr]
        return ll / z.shape[0] if self.normalize_by_length else ll

    def viterbi(self, z_seq: np.ndarray) -> np.ndarray:
        """Most likely hidden state sequence (Viterbi)."""
        hmm = self._check()
        _, states = hmm.decode(_as_seq(z_seq, self.n_features_), algorithm="viterbi")
        return np.asarray(states, dtype=int)

    def predict_proba(self, z_seq: np.ndarray) -> np.ndarray:
        """Smoothed state posteriors p(s_t | z_1..T), shape (T, n_states)."""
        hmm = self._check()
        return hmm.predict_proba(_as_seq(z_seq, self.n_features_))

    def monitor(self, z_seq: np.ndarray) -> MonitorResult:
        """Judge one execution (thesis 3.3.2).

        Failure if the final Viterbi state was never a terminal state in training, or
        if the (normalized) log-likelihood is below ``threshold_``.
        """
        hmm = self._check()
        z = _as_seq(z_seq, hmm.n_features)
        ll = float(hmm.score(z))
        norm = ll / z.shape[0]
        score = norm if self.normalize_by_length else ll
        final = int(self.viterbi(z)[-1])
        terminal_ok = final in self.terminal_states_
        above = score >= self.threshold_
        reasons = []
        if not terminal_ok:
            reasons.append(f"final state {final} not terminal")
        if not above:
            reasons.append("log-likelihood below threshold")
        return MonitorResult(
            success=terminal_ok and above,
            log_likelihood=ll,
            normalized_log_likelihood=norm,
            final_state=final,
            reason="; ".join(reasons) if reasons else "ok",
            terminal_ok=terminal_ok,
            above_threshold=above,
            score=score,
        )

    def evaluate(
        self, pos_seqs: Sequence[np.ndarray], neg_seqs: Sequence[np.ndarray]
    ) -> dict[str, float]:
        """Monitoring accuracy on positives (should succeed) and negatives (should
        fail): ``accuracy`` with the training threshold and ``optimal_accuracy``
        with the best threshold for this test set (thesis 6.1), both including the
        terminal-state check.

        Also, where a group is not empty, why the verdicts came out as they did
        (fractions of that group): ``positive_accuracy`` / ``negative_accuracy``
        (judged correctly), ``positive_not_terminal`` / ``negative_not_terminal``
        (final state never terminal in training) and ``positive_below_threshold`` /
        ``negative_below_threshold`` (score below ``threshold_``); an execution can
        be both. ``n``: the number of sequences."""
        pos = [self.monitor(z) for z in pos_seqs]
        neg = [self.monitor(z) for z in neg_seqs]
        correct = sum(r.success for r in pos) + sum(not r.success for r in neg)
        total = len(pos) + len(neg)
        if total == 0:
            raise ValueError("no sequences to evaluate")
        opt = optimal_threshold_accuracy(
            [r.score for r in pos],
            [r.score for r in neg],
            [r.terminal_ok for r in pos],
            [r.terminal_ok for r in neg],
        )
        out = {"accuracy": correct / total, "optimal_accuracy": opt, "n": float(total)}
        for name, group, want in (("positive", pos, True), ("negative", neg, False)):
            if group:
                k = len(group)
                out[f"{name}_accuracy"] = sum(r.success == want for r in group) / k
                out[f"{name}_not_terminal"] = sum(not r.terminal_ok for r in group) / k
                out[f"{name}_below_threshold"] = (
                    sum(not r.above_threshold for r in group) / k
                )
        return out

    def forward_filter(self) -> ForwardFilter:
        """A fresh :class:`ForwardFilter` on this model."""
        return ForwardFilter(self)

    # ----------------------------------------------------------------- persistence

    def save(self, path: str | os.PathLike[str]) -> None:
        """Pickle atomically (temp file + os.replace)."""
        self._check()
        save_tagged_pickle(path, "GoalHMM", self)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> GoalHMM:
        """Load a file written by :meth:`save` (pickle: only load trusted files)."""
        return load_tagged_pickle(path, "GoalHMM")


# --------------------------------------------------------------------------- filter


class ForwardFilter:
    """Online scaled forward algorithm in log space (Drake-free).

    ``update(z_t)`` incorporates one observed frame and returns the filtered belief
    p(s_t | z_1..t) and the cumulative log-likelihood log p(z_1..t); after the last
    frame the latter equals :meth:`GoalHMM.score` of the whole sequence.

    "No observation" contract: :meth:`skip` is called for a frame whose observation is
    missing. It does a transition-only prediction step (the belief becomes
    p(s_t | z of the observed frames before t), i.e. the prior pi at the first frame
    or the previous belief times the transition matrix) and adds nothing to the
    log-likelihood. The frame still counts as a time step (the next update transitions
    from it) but not in ``n_observed``.

    Accepts a fitted :class:`GoalHMM` or a diag-covariance hmmlearn ``GaussianHMM``.
    """

    def __init__(self, model: GoalHMM | GaussianHMM) -> None:
        hmm = model._check() if isinstance(model, GoalHMM) else model
        if hmm.covariance_type != "diag":
            raise ValueError("ForwardFilter needs a diag-covariance GaussianHMM")
        self.n_states = int(hmm.n_components)
        self.means = np.array(hmm.means_, dtype=np.float64)
        self.vars = np.array(
            [np.diag(c) for c in hmm.covars_], dtype=np.float64
        )  # covars_ is (n, d, d) for every covariance type
        self.n_features = self.means.shape[1]
        with np.errstate(divide="ignore"):
            self.log_startprob = np.log(np.asarray(hmm.startprob_, dtype=np.float64))
            self.log_transmat = np.log(np.asarray(hmm.transmat_, dtype=np.float64))
        self._log_norm = -0.5 * (
            self.n_features * np.log(2.0 * np.pi) + np.log(self.vars).sum(axis=1)
        )
        self.reset()

    def reset(self) -> None:
        """Start a new sequence."""
        self._log_pred = self.log_startprob.copy()  # log p(s_t | past observations)
        self._log_belief: np.ndarray | None = None
        self.log_likelihood = 0.0
        self.n_observed = 0
        self.n_steps = 0

    def emission_log_prob(self, z_t: np.ndarray) -> np.ndarray:
        """log N(z_t; mu_s, diag var_s) for every state s, shape (n_states,)."""
        z = np.asarray(z_t, dtype=np.float64).reshape(-1)
        if z.shape[0] != self.n_features:
            raise ValueError(
                f"z_t has {z.shape[0]} dims, the model has {self.n_features}"
            )
        return self._log_norm - 0.5 * (
            ((z[None, :] - self.means) ** 2) / self.vars
        ).sum(1)

    def _advance(self, log_belief: np.ndarray) -> None:
        self._log_belief = log_belief
        self._log_pred = logsumexp(log_belief[:, None] + self.log_transmat, axis=0)
        self.n_steps += 1

    def update(self, z_t: np.ndarray) -> tuple[np.ndarray, float]:
        """Incorporate an observed frame; return (belief (n_states,), log L so far)."""
        log_alpha = self._log_pred + self.emission_log_prob(z_t)
        c = float(logsumexp(log_alpha))
        self.log_likelihood += c
        self.n_observed += 1
        self._advance(log_alpha - c)
        return self.belief, self.log_likelihood

    def skip(self) -> tuple[np.ndarray, float]:
        """A frame without observation: prediction step only (see class docs)."""
        self._advance(self._log_pred.copy())
        return self.belief, self.log_likelihood

    @property
    def belief(self) -> np.ndarray:
        """Current state distribution (the prior pi before any step)."""
        lb = self._log_pred if self._log_belief is None else self._log_belief
        return np.exp(lb)

    @property
    def normalized_log_likelihood(self) -> float:
        """Cumulative log-likelihood per observed frame (nan before any)."""
        return (
            self.log_likelihood / self.n_observed if self.n_observed else float("nan")
        )
