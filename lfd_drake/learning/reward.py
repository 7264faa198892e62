"""Dense rewards from a goal HMM: a Markov reward process and its POMRP return.

Thesis section 3.3.3 (after Eteke et al., T-RO 2020) turns the goal HMM into a Markov
reward process (MRP): the terminal hidden states get a positive reward and Monte Carlo
sweeps over state sequences sampled from the transition model give every other state
a value.  The HMM emissions then define a partially observable MRP whose episode return
is ``R = sum_t sum_i p_t(i) V(i)``, ``p_t`` being the belief over hidden states at
frame ``t`` (as in the base framework's research code: Eteke, Kebude, Akgun,
"Reward learning from very few demonstrations", IEEE T-RO 2020).

Beliefs
    The authors' code used hmmlearn's ``predict_proba`` (the *smoothed* posterior,
    which looks at future frames).  A reward that is computed while the robot moves can
    only use the *forward-filtered* posterior ``p(s_t | x_1..x_t)``; this module
    computes that one (:func:`forward_beliefs`, :class:`OnlineBeliefFilter`) so that the
    return accumulated online frame by frame equals the one computed offline on the
    whole recording.

Frames without an observation
    Contract: for a frame where perception produced nothing (occlusion, failed
    segmentation) the belief used for the reward is the transition-only prediction
    ``p_t = p_{t-1} A`` (no emission update).  The caller provides it: either mark the
    frame as unobserved (``observed[t] = False`` or a row of NaNs in ``X`` for
    :func:`forward_beliefs`, ``x=None`` for :meth:`OnlineBeliefFilter.step`), or pass
    that prediction itself in the ``beliefs`` array given to :func:`episode_return`.

Nothing here imports Drake.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only
    from hmmlearn.base import BaseHMM

    from lfd_drake.learning.protocols import HmmParameters

__all__ = [
    "MrpValues",
    "exact_mrp_values",
    "terminal_states_from_demos",
    "emission_log_likelihood",
    "forward_beliefs",
    "OnlineBeliefFilter",
    "step_rewards",
    "episode_return",
    "total_jerk",
    "jerk_reward",
    "total_reward",
    "ranking_auc",
]

#: Discount of the MRP (the value in Eteke et al.'s research code, T-RO 2020).
DEFAULT_GAMMA = 0.9
#: Reward of a terminal ("final") hidden state; every other state gets 0.
TERMINAL_REWARD = 1.0
#: Convergence threshold on the largest change of V in one sweep (Eteke et al.'s code).
DEFAULT_TOL = 1e-10


def _check_transmat(transmat: np.ndarray) -> np.ndarray:
    A = np.asarray(transmat, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"transmat must be square, got shape {A.shape}")
    if np.any(A < 0) or not np.allclose(A.sum(axis=1), 1.0, atol=1e-6):
        raise ValueError("transmat rows must be probability distributions")
    return A


def _reward_vector(n_states: int, terminal_states: Sequence[int]) -> np.ndarray:
    terminal = np.unique(np.asarray(list(terminal_states), dtype=int))
    if terminal.size == 0:
        raise ValueError("at least one terminal state is needed")
    if terminal.min() < 0 or terminal.max() >= n_states:
        raise ValueError(f"terminal states {terminal} out of range [0, {n_states})")
    r = np.zeros(n_states)
    r[terminal] = TERMINAL_REWARD
    return r


def _min_max(v: np.ndarray) -> np.ndarray:
    """Min-max normalise to [0, 1]; a constant vector maps to all ones."""
    span = v.max() - v.min()
    if span <= 0.0:
        # Every state equally valuable (e.g. all states terminal): no ordering to keep.
        return np.ones_like(v)
    return (v - v.min()) / span


class MrpValues:
    """State values of the MRP of a goal HMM (Monte Carlo, as in the authors' code).

    Algorithm, with every choice named:

    1. Sample ``n_sequences`` hidden-state sequences of ``sequence_length`` frames from
       the Markov chain ``(startprob, transmat)``.  Only the hidden states are needed,
       so no emissions are sampled (hmmlearn's ``sample`` would also draw observations
       and return the generating states; the states are the same chain).
    2. Reward ``r_t = TERMINAL_REWARD (1)`` where ``s_t`` is a terminal state, else 0.
    3. Starting from ``V = 0`` repeat sweeps ``V(s_t) <- r_t + gamma * A[s_t] . V``
       over the sampled frames until the largest change in a sweep is ``< tol``.
       Because the reward depends on the state alone, every frame that visits ``s``
       applies the same update, so a sweep over the sampled sequences equals one
       synchronous update of the visited states (done vectorised here).  It converges
       to the unique fixed point on the visited states; states never visited keep
       ``V = 0``.  The in-order (Gauss-Seidel) sweep of the authors' code reaches the
       same fixed point, only along a different path.
    4. Average the values of ``n_runs`` independent runs (different samples).
    5. Min-max normalise to ``[0, 1]`` (``values_``).  ``raw_values_`` keeps step 4.

    Args:
        gamma: discount, 0.9 in the authors' code.
        n_sequences: sampled sequences per run.
        sequence_length: frames per sequence; use about the demonstrations' length.
        n_runs: independent runs averaged.
        tol: stop when ``max |V_new - V| < tol``.
        max_sweeps: safety cap on sweeps per run (a ``RuntimeError`` if reached).
        seed: seed of the ``numpy`` Generator used for all sampling.
    """

    def __init__(
        self,
        gamma: float = DEFAULT_GAMMA,
        n_sequences: int = 100,
        sequence_length: int = 100,
        n_runs: int = 10,
        tol: float = DEFAULT_TOL,
        max_sweeps: int = 100_000,
        seed: int | None = 0,
    ) -> None:
        if not 0.0 <= gamma < 1.0:
            raise ValueError("gamma must be in [0, 1)")
        self.gamma = float(gamma)
        self.n_sequences = int(n_sequences)
        self.sequence_length = int(sequence_length)
        self.n_runs = int(n_runs)
        self.tol = float(tol)
        self.max_sweeps = int(max_sweeps)
        self.seed = seed

    def sample_states(
        self,
        transmat: np.ndarray,
        startprob: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Sample ``(n_sequences, sequence_length)`` hidden states of the chain."""
        A = _check_transmat(transmat)
        pi = np.asarray(startprob, dtype=float)
        n, T = self.n_sequences, self.sequence_length
        cum_A = np.cumsum(A, axis=1)
        cum_A[:, -1] = 1.0  # guard against rows summing to 1 - 1e-16
        cum_pi = np.cumsum(pi)
        cum_pi[-1] = 1.0
        u = rng.random((n, T))
        states = np.empty((n, T), dtype=int)
        states[:, 0] = np.searchsorted(cum_pi, u[:, 0], side="right")
        for t in range(1, T):
            rows = cum_A[states[:, t - 1]]
            states[:, t] = (u[:, t, None] >= rows).sum(axis=1)
        return np.minimum(states, A.shape[0] - 1)

    def _one_run(
        self, A: np.ndarray, r: np.ndarray, visited: np.ndarray
    ) -> tuple[np.ndarray, int]:
        V = np.zeros(A.shape[0])
        A_vis, r_vis = A[visited], r[visited]
        for sweep in range(1, self.max_sweeps + 1):
            new = r_vis + self.gamma * (A_vis @ V)
            change = np.max(np.abs(new - V[visited]))
            V[visited] = new
            if change < self.tol:
                return V, sweep
        raise RuntimeError(f"MRP values did not converge in {self.max_sweeps} sweeps")

    def fit(
        self,
        transmat: np.ndarray,
        startprob: np.ndarray,
        terminal_states: Sequence[int],
    ) -> MrpValues:
        """Compute ``values_`` (S,) in [0, 1] for the chain and its terminal states."""
        A = _check_transmat(transmat)
        r = _reward_vector(A.shape[0], terminal_states)
        rng = np.random.default_rng(self.seed)
        runs, sweeps, visits = [], [], []
        for _ in range(self.n_runs):
            states = self.sample_states(A, startprob, rng)
            visited = np.zeros(A.shape[0], dtype=bool)
            visited[np.unique(states)] = True
            V, n = self._one_run(A, r, visited)
            runs.append(V)
            sweeps.append(n)
            visits.append(visited)
        self.run_values_ = np.asarray(runs)
        self.raw_values_ = self.run_values_.mean(axis=0)
        self.values_ = _min_max(self.raw_values_)
        self.n_sweeps_ = np.asarray(sweeps)
        self.visited_ = np.asarray(visits)
        self.terminal_states_ = np.flatnonzero(r > 0)
        return self

    def fit_hmm(self, hmm: HmmParameters, terminal_states: Sequence[int]) -> MrpValues:
        """:meth:`fit` with the ``transmat_`` and ``startprob_`` of a fitted HMM."""
        return self.fit(hmm.transmat_, hmm.startprob_, terminal_states)


def exact_mrp_values(
    transmat: np.ndarray,
    terminal_states: Sequence[int],
    gamma: float = DEFAULT_GAMMA,
    normalise: bool = True,
) -> np.ndarray:
    """Closed-form MRP values ``(I - gamma A)^-1 r`` over all states (a reference).

    Equals :class:`MrpValues` when the samples visit every state.
    """
    A = _check_transmat(transmat)
    r = _reward_vector(A.shape[0], terminal_states)
    V = np.linalg.solve(np.eye(A.shape[0]) - gamma * A, r)
    return _min_max(V) if normalise else V


def terminal_states_from_demos(
    hmm: BaseHMM, sequences: Sequence[np.ndarray]
) -> np.ndarray:
    """Terminal ("final") states: the Viterbi state at the last frame of each demo."""
    finals = {int(hmm.predict(np.asarray(X))[-1]) for X in sequences}
    return np.array(sorted(finals), dtype=int)


# ----------------------------------------------------------------------------- beliefs


def emission_log_likelihood(hmm: BaseHMM, X: np.ndarray) -> np.ndarray:
    """``log p(x_t | s_t = i)`` as a ``(T, S)`` array.

    For a ``GaussianHMM`` it is computed from the public ``means_`` / ``covars_``
    (hmmlearn returns full matrices for every covariance type); other hmmlearn models
    fall back to their ``_compute_log_likelihood``.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    means = getattr(hmm, "means_", None)
    covars = getattr(hmm, "covars_", None) if means is not None else None
    if means is None or covars is None or type(hmm).__name__ != "GaussianHMM":
        return np.asarray(hmm._compute_log_likelihood(X))
    covars = np.asarray(covars)
    T, D = X.shape
    out = np.empty((T, means.shape[0]))
    for i, (mu, C) in enumerate(zip(means, covars, strict=True)):
        L = np.linalg.cholesky(C)
        z = np.linalg.solve(L, (X - mu).T)
        log_det = 2.0 * np.sum(np.log(np.diag(L)))
        out[:, i] = -0.5 * (D * np.log(2.0 * np.pi) + log_det + np.sum(z * z, axis=0))
    return out


def _observed_mask(X: np.ndarray, observed: np.ndarray | None) -> np.ndarray:
    mask = ~np.all(np.isnan(X), axis=1)
    if observed is not None:
        observed = np.asarray(observed, dtype=bool)
        if observed.shape != (X.shape[0],):
            raise ValueError("observed must have one flag per frame")
        mask &= observed
    return mask


def _update(
    prior: np.ndarray, log_b: np.ndarray, what: str
) -> tuple[np.ndarray, float]:
    """Bayes update of a belief in log space: ``normalise(prior * exp(log_b))`` and
    ``log sum(prior * exp(log_b))``. Working with ``log prior + log_b`` (not
    ``prior * exp(log_b - max log_b)``) keeps an observation that is far more likely
    under a state the prior rules out (a left-to-right HMM told the lid fell back)
    from underflowing to an all-zero belief."""
    with np.errstate(divide="ignore"):
        log_post = np.log(prior) + log_b
    m = log_post.max()
    if not np.isfinite(m):
        raise FloatingPointError(f"{what} impossible under every state")
    unnorm = np.exp(log_post - m)
    c = unnorm.sum()
    return unnorm / c, float(np.log(c) + m)


class OnlineBeliefFilter:
    """Frame-by-frame forward filter ``p(s_t | x_1..x_t)`` for an hmmlearn HMM.

    Scaled forward algorithm: ``alpha_t = normalise((alpha_{t-1} A) * b(x_t))`` with
    ``alpha_0 = normalise(pi * b(x_0))``; the update is done in log space
    (:func:`_update`), so no under/overflow.  ``x=None`` (or an all-NaN
    row) skips the emission update: the belief is the transition-only prediction.

    Attributes:
        belief_: current belief (S,), ``None`` before the first step.
        log_likelihood_: ``log p(x_1..x_t)`` of the observed frames so far.
        n_steps_: number of frames processed.
    """

    def __init__(self, hmm: BaseHMM) -> None:
        self.hmm = hmm
        self.reset()

    def reset(self) -> None:
        """Forget all frames."""
        self.belief_: np.ndarray | None = None
        self.log_likelihood_ = 0.0
        self.n_steps_ = 0

    def step(self, x: np.ndarray | None) -> np.ndarray:
        """Process one frame (``(F,)`` features or ``None``) and return the belief."""
        if self.belief_ is None:
            prior = np.asarray(self.hmm.startprob_, dtype=float)
        else:
            prior = self.belief_ @ np.asarray(self.hmm.transmat_, dtype=float)
        if x is None or np.all(np.isnan(x)):
            belief = prior / prior.sum()
        else:
            log_b = emission_log_likelihood(self.hmm, np.asarray(x, dtype=float)[None])
            belief, log_c = _update(prior, log_b[0], "observation")
            self.log_likelihood_ += log_c
        self.belief_ = belief
        self.n_steps_ += 1
        return belief.copy()


def forward_beliefs(
    hmm: BaseHMM,
    X: np.ndarray,
    observed: np.ndarray | None = None,
    return_log_likelihood: bool = False,
) -> np.ndarray | tuple[np.ndarray, float]:
    """Forward-filtered state posteriors ``p(s_t | x_1..x_t)``, shape ``(T, S)``.

    Not hmmlearn's ``predict_proba`` (smoothed, uses future frames).  Frames with
    ``observed[t] == False`` or an all-NaN row get the transition-only prediction.
    With ``return_log_likelihood`` also returns ``log p(X)`` of the observed frames
    (equals ``hmm.score(X)`` when every frame is observed).
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    mask = _observed_mask(X, observed)
    pi = np.asarray(hmm.startprob_, dtype=float)
    A = np.asarray(hmm.transmat_, dtype=float)
    T, S = X.shape[0], pi.size
    log_b = np.zeros((T, S))
    if mask.any():
        log_b[mask] = emission_log_likelihood(hmm, X[mask])
    beliefs = np.empty((T, S))
    log_lik = 0.0
    prior = pi
    for t in range(T):
        if t > 0:
            prior = beliefs[t - 1] @ A
        if mask[t]:
            beliefs[t], log_c = _update(prior, log_b[t], f"frame {t}")
            log_lik += log_c
        else:
            beliefs[t] = prior / prior.sum()
    if return_log_likelihood:
        return beliefs, float(log_lik)
    return beliefs


# ----------------------------------------------------------------------------- returns


def step_rewards(beliefs: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-step rewards ``r_t = p_t . V`` (T,) from beliefs (T, S) and values (S,)."""
    P = np.atleast_2d(np.asarray(beliefs, dtype=float))
    V = np.asarray(values, dtype=float)
    if P.shape[1] != V.shape[0]:
        raise ValueError(f"beliefs have {P.shape[1]} states, values {V.shape[0]}")
    return P @ V


def episode_return(beliefs: np.ndarray, values: np.ndarray) -> float:
    """POMRP episode return ``R = sum_t sum_i p_t(i) V(i)`` (to be maximised).

    ``beliefs`` (T, S) are the forward-filtered posteriors of the execution's
    observations (:func:`forward_beliefs`); for frames without an observation the row
    must be the transition-only prediction (see the module docstring).
    """
    return float(step_rewards(beliefs, values).sum())


def total_jerk(x: np.ndarray, dt: float) -> float:
    """Time integral of the jerk norm, ``sum_t ||d^3x/dt^3|| dt``, for x (T, D).

    Third finite differences of the samples; the ``dt`` factor makes the value
    independent of the sampling rate (the authors summed without it; the ratio used in
    :func:`jerk_reward` is the same when demo and execution share ``dt``).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.shape[0] < 4:
        raise ValueError("need at least 4 samples for a third difference")
    dddx = np.diff(x, n=3, axis=0) / dt**3
    return float(np.linalg.norm(dddx, axis=1).sum() * dt)


def jerk_reward(x: np.ndarray, dt: float, reference_jerk: float) -> float:
    """Jerk term ``reference_jerk / total_jerk(x)``: 1 when as smooth as the demo.

    The authors' term is ``1 / sum ||dddx||`` scaled by the demonstration's total jerk
    (``reference_jerk = total_jerk(demo, dt)``).  Smoother than the demo gives > 1.
    """
    J = total_jerk(x, dt)
    return float(reference_jerk / max(J, np.finfo(float).tiny))


def total_reward(
    beliefs: np.ndarray,
    values: np.ndarray,
    trajectory: np.ndarray | None = None,
    dt: float | None = None,
    reference_jerk: float | None = None,
    perception_weight: float = 1.0,
    jerk_weight: float = 0.0,
) -> float:
    """``perception_weight * episode_return + jerk_weight * jerk_reward``.

    The jerk term is off by default (``jerk_weight = 0``): the thesis (sections 3.3.3,
    7) defines the return from the goal model alone; the jerk term comes from the
    authors' research code, and its scale (about 1 for demo-like smoothness) is not
    commensurate with a return summed over T frames of values in [0, 1], so a weight
    has to be chosen per task.  To use it pass ``trajectory`` (T', D), ``dt`` and
    ``reference_jerk = total_jerk(demo, dt)``.
    """
    R = perception_weight * episode_return(beliefs, values)
    if jerk_weight != 0.0:
        if trajectory is None or dt is None or reference_jerk is None:
            raise ValueError("the jerk term needs trajectory, dt and reference_jerk")
        R += jerk_weight * jerk_reward(trajectory, dt, reference_jerk)
    return float(R)


def ranking_auc(success: Sequence[bool], returns: Sequence[float]) -> float | None:
    """How well returns rank outcomes: the ROC AUC of ``returns`` against
    ``success`` (1: every success above every failure, 0.5: chance; ties count
    one half). None without both a success and a failure."""
    labels = np.asarray(success, dtype=bool)
    scores = np.asarray(returns, dtype=np.float64)
    pos, neg = scores[labels], scores[~labels]
    if not len(pos) or not len(neg):
        return None
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (len(pos) * len(neg)))
