"""Keyframe action model: HMM over keyframe poses (thesis 3.4.1, Akgun & Thomaz 2016).

Each demonstration is a short sequence of end-effector keyframe poses ``(K_i, 7)`` =
``[x, y, z, qw, qx, qy, qz]`` (object frame) with their times.  A ``GaussianHMM`` with
diagonal covariances is fitted to them; a trajectory is produced by

1. choosing a sequence of distinct states: the most likely one or a random (seeded)
   one, from the *jump chain* of the HMM (self-transitions removed, rows renormalised)
   with a termination probability at the states where demos ended;
2. taking a keyframe per state: the emission mean (most likely) or an emission sample;
3. timing the keyframes with the mean demo durations between consecutive states;
4. a clamped cubic spline (zero end velocities) through the positions and scipy's
   ``RotationSpline`` (cubic in the rotation vector, continuous angular acceleration)
   through the quaternions (``orientation_interp='slerp'`` for piecewise SLERP).

Left-to-right initialisation: state ``i`` may stay, go to ``i+1`` or skip to ``i+2``;
Baum-Welch keeps zero transitions at zero, so the learned model stays left-to-right,
the states keep the temporal order of the keyframes, and demos with a missing keyframe
are absorbed by the skip.  A free (ergodic) k-means initialisation can permute or merge
keyframes of different phases of the skill, which breaks trajectory generation.

Policy parameters for RL are the emission means ``(n_states, 7)``
(:meth:`KeyframeActionModel.get_params` / :meth:`~KeyframeActionModel.set_params`);
the quaternion part is renormalised on every set.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from hmmlearn.hmm import GaussianHMM
from scipy.interpolate import CubicSpline, PchipInterpolator
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

__all__ = ["KeyframeActionModel", "KeyframeTrajectory"]

#: Initial self-transition probability of the left-to-right chain.
LTR_STAY = 0.1
#: Initial probability of skipping one state (a keyframe missing from a demo).
LTR_SKIP = 0.1
#: Duration (s) between keyframes when no times are given.
DEFAULT_SEGMENT_DURATION = 1.0
#: Shortest segment duration (s) used for timing a generated trajectory.
MIN_SEGMENT_DURATION = 1e-2
#: Dirichlet pseudo-count on every self-transition: keeps the row of a state that
#: is never left (the end state) a valid distribution instead of all zeros.
SELF_TRANSITION_PSEUDOCOUNT = 1e-6


@dataclass
class KeyframeTrajectory:
    """A generated trajectory.

    Attributes:
        t: (n,) sample times from 0.
        poses: (n, 7) xyz + unit quaternion (wxyz).
        keyframe_times: (k,) times of the keyframes.
        keyframes: (k, 7) keyframe poses (unit quaternions).
        states: (k,) HMM states the keyframes came from.
    """

    t: np.ndarray
    poses: np.ndarray
    keyframe_times: np.ndarray
    keyframes: np.ndarray
    states: np.ndarray


def _normalise_quats(P: np.ndarray) -> np.ndarray:
    P = np.array(P, dtype=float, copy=True)
    P[..., 3:] /= np.linalg.norm(P[..., 3:], axis=-1, keepdims=True)
    return P


def _align(P: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Flip quaternions of (K, 7) poses into the hemisphere of ``ref`` (4,)."""
    P = np.array(P, dtype=float, copy=True)
    flip = P[:, 3:] @ ref < 0.0
    P[flip, 3:] *= -1.0
    return P


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [1, 2, 3, 0]]


def _xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[..., [3, 0, 1, 2]]


def _time_grid(t_end: float, dt: float) -> np.ndarray:
    """Sample times 0, dt, ... up to and including ``t_end``."""
    n = int(np.floor(t_end / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    return np.append(t, t_end) if t[-1] < t_end - 1e-9 else t


def _continuous_poses(pos: np.ndarray, q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(n, 7) poses from positions and quaternions (wxyz), the quaternions in the
    hemisphere of ``ref`` at the start and continuous from sample to sample."""
    q = _align(np.hstack([pos, q]), ref)[:, 3:]
    for k in range(1, q.shape[0]):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return np.hstack([pos, q / np.linalg.norm(q, axis=1, keepdims=True)])


class KeyframeActionModel:
    """HMM over keyframe poses, producing spline trajectories.

    Args:
        n_states: HMM states; ``None`` = the median number of keyframes per demo.
        n_iter: Baum-Welch iterations.
        tol: Baum-Welch convergence threshold (log-likelihood gain).
        min_covar: floor on the diagonal emission variances.
        covars_prior: hmmlearn's MAP prior added to the variance statistics in the
            M-step; ``None`` = ``min_covar``.  hmmlearn's own default (1e-2) would
            mean a ~4 cm standard deviation per state for five demos, far above the
            spread of real keyframes in metres.
        left_to_right: use the left-to-right initialisation (recommended, see module).
        orientation_interp: ``'spline'`` (RotationSpline) or ``'slerp'``.
        seed: seed for the HMM fit and the default sampling Generator.

    Attributes after :meth:`fit`: ``hmm_`` (fitted GaussianHMM), ``final_states_``,
    ``end_prob_`` (S,) probability that a state sequence ends at each state,
    ``durations_`` (S,) mean time from the previous state's keyframe,
    ``demo_states_`` (Viterbi paths of the demos).
    """

    def __init__(
        self,
        n_states: int | None = None,
        n_iter: int = 100,
        tol: float = 1e-4,
        min_covar: float = 1e-6,
        covars_prior: float | None = None,
        left_to_right: bool = True,
        orientation_interp: Literal["spline", "slerp"] = "spline",
        seed: int | None = 0,
    ) -> None:
        self.n_states = n_states
        self.n_iter = int(n_iter)
        self.tol = float(tol)
        self.min_covar = float(min_covar)
        self.covars_prior = self.min_covar if covars_prior is None else covars_prior
        self.left_to_right = bool(left_to_right)
        self.orientation_interp = orientation_interp
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    # ------------------------------------------------------------------ fit
    def _prepare(self, keyframes: Sequence[np.ndarray]) -> list[np.ndarray]:
        demos = []
        ref = None
        for P in keyframes:
            P = _normalise_quats(np.atleast_2d(np.asarray(P, dtype=float)))
            if P.shape[1] != 7:
                raise ValueError(f"keyframes must be (K, 7), got {P.shape}")
            if ref is None:
                ref = P[0, 3:].copy()
            demos.append(_align(P, ref))
        return demos

    def _ltr_init(self, hmm: GaussianHMM, demos: list[np.ndarray], S: int) -> None:
        start = np.zeros(S)
        start[0] = 1.0
        A = np.zeros((S, S))
        for i in range(S):
            if i == S - 1:
                A[i, i] = 1.0
            elif i == S - 2:
                A[i, i], A[i, i + 1] = LTR_STAY, 1.0 - LTR_STAY
            else:
                A[i, i], A[i, i + 2] = LTR_STAY, LTR_SKIP
                A[i, i + 1] = 1.0 - LTR_STAY - LTR_SKIP
        # Means / variances from a uniform split of each demo into S segments.
        buckets: list[list[np.ndarray]] = [[] for _ in range(S)]
        for P in demos:
            K = P.shape[0]
            for k in range(K):
                buckets[min(S - 1, (k * S) // K)].append(P[k])
        allv = np.concatenate(demos)
        means = np.empty((S, 7))
        var = np.empty((S, 7))
        for i, b in enumerate(buckets):
            b = np.asarray(b) if b else allv
            means[i] = b.mean(axis=0)
            var[i] = b.var(axis=0) if len(b) > 1 else allv.var(axis=0)
        hmm.startprob_ = start
        hmm.transmat_ = A
        hmm.means_ = means
        hmm.covars_ = np.maximum(var, self.min_covar) + self.min_covar

    def fit(
        self,
        keyframes: Sequence[np.ndarray],
        times: Sequence[np.ndarray] | None = None,
    ) -> KeyframeActionModel:
        """Fit to demos: ``keyframes[i]`` (K_i, 7) with optional ``times[i]`` (K_i,)."""
        demos = self._prepare(keyframes)
        if times is None:
            times = [DEFAULT_SEGMENT_DURATION * np.arange(P.shape[0]) for P in demos]
        times = [np.asarray(t, dtype=float).ravel() for t in times]
        for P, t in zip(demos, times, strict=True):
            if t.shape[0] != P.shape[0]:
                raise ValueError("each demo needs one time per keyframe")
        S = self.n_states
        if S is None:
            S = int(np.median([P.shape[0] for P in demos]))
        S = max(2, int(S))
        X = np.concatenate(demos)
        lengths = [P.shape[0] for P in demos]
        hmm = GaussianHMM(
            n_components=S,
            covariance_type="diag",
            n_iter=self.n_iter,
            tol=self.tol,
            min_covar=self.min_covar,
            covars_prior=self.covars_prior,
            transmat_prior=1.0 + SELF_TRANSITION_PSEUDOCOUNT * np.eye(S),
            random_state=self.seed,
            init_params="" if self.left_to_right else "stmc",
            params="stmc",
        )
        if self.left_to_right:
            self._ltr_init(hmm, demos, S)
        hmm.fit(X, lengths)
        # A state that is last in every demo never transitions, so Baum-Welch leaves its
        # row all zero: make it absorbing (the left-to-right end state).
        A = np.array(hmm.transmat_, copy=True)
        empty = A.sum(axis=1) <= 0.0
        A[empty, empty] = 1.0
        hmm.transmat_ = A / A.sum(axis=1, keepdims=True)
        self.hmm_ = hmm
        self.n_states_ = S
        self.reference_quat_ = demos[0][0, 3:].copy()
        self._fit_paths(demos, times)
        return self

    def _fit_paths(self, demos: list[np.ndarray], times: list[np.ndarray]) -> None:
        S = self.n_states_
        paths = [self.hmm_.predict(P) for P in demos]
        ends = np.zeros(S)
        visits = np.zeros(S)
        dur_sum = np.zeros(S)
        dur_n = np.zeros(S)
        for path, t in zip(paths, times, strict=True):
            runs = []  # (state, first index, last index)
            for k, s in enumerate(path):
                if runs and runs[-1][0] == s:
                    runs[-1][2] = k
                else:
                    runs.append([int(s), k, k])
            for j, (s, first, _) in enumerate(runs):
                visits[s] += 1
                if j > 0:
                    dur_sum[s] += t[first] - t[runs[j - 1][2]]
                    dur_n[s] += 1
            ends[runs[-1][0]] += 1
        mean_dur = dur_sum.sum() / dur_n.sum() if dur_n.sum() > 0 else 1.0
        dur = np.where(dur_n > 0, dur_sum / np.maximum(dur_n, 1), mean_dur)
        self.durations_ = np.maximum(dur, MIN_SEGMENT_DURATION)
        self.end_prob_ = np.where(visits > 0, ends / np.maximum(visits, 1), 0.0)
        self.final_states_ = np.flatnonzero(ends > 0)
        self.demo_states_ = paths

    # ------------------------------------------------------------------ params
    @property
    def means_(self) -> np.ndarray:
        """Emission means (n_states, 7), quaternions normalised."""
        return _normalise_quats(self.hmm_.means_)

    def get_params(self) -> np.ndarray:
        """Policy parameters: the emission means (n_states, 7) (a copy)."""
        return self.means_.copy()

    def set_params(self, theta: np.ndarray) -> None:
        """Set the emission means from (n_states, 7); quaternions renormalised."""
        theta = np.asarray(theta, dtype=float).reshape(self.n_states_, 7)
        self.hmm_.means_ = _normalise_quats(theta)

    def exploration_covariances(self) -> np.ndarray:
        """Emission covariances (n_states, 7, 7): a natural initial PI2 covariance."""
        return np.asarray(self.hmm_.covars_).copy()

    # ------------------------------------------------------------------ paths
    def _jump_chain(self) -> np.ndarray:
        A = np.array(self.hmm_.transmat_, dtype=float, copy=True)
        np.fill_diagonal(A, 0.0)
        rows = A.sum(axis=1, keepdims=True)
        return np.divide(A, rows, out=np.zeros_like(A), where=rows > 0)

    def _continue_prob(self) -> np.ndarray:
        """Probability of leaving each state to another one (1 - end probability)."""
        J = self._jump_chain()
        has_exit = J.sum(axis=1) > 0
        return np.where(has_exit, 1.0 - self.end_prob_, 0.0)

    def most_likely_states(self) -> np.ndarray:
        """Most probable sequence of distinct states, start to termination.

        Maximises ``pi(s_0) prod_k c(s_k) J(s_k, s_k+1) e(s_last)`` over paths of the
        jump chain ``J`` (``c`` = continue, ``e`` = end probability) by Dijkstra on
        the costs ``-log`` (all non-negative).
        """
        S = self.n_states_
        pi = np.asarray(self.hmm_.startprob_, dtype=float)
        J = self._jump_chain()
        cont = self._continue_prob()
        end = self.end_prob_
        with np.errstate(divide="ignore"):
            start_cost = -np.log(pi)
            step_cost = -np.log(cont)[:, None] - np.log(J)
            end_cost = -np.log(end)
        dist = np.full(S, np.inf)
        prev = np.full(S, -1)
        heap = []
        for s in range(S):
            if np.isfinite(start_cost[s]):
                dist[s] = start_cost[s]
                heap.append((dist[s], s))
        heapq.heapify(heap)
        done = np.zeros(S, dtype=bool)
        while heap:
            d, s = heapq.heappop(heap)
            if done[s]:
                continue
            done[s] = True
            for n in np.flatnonzero(np.isfinite(step_cost[s])):
                nd = d + step_cost[s, n]
                if nd < dist[n]:
                    dist[n], prev[n] = nd, s
                    heapq.heappush(heap, (nd, int(n)))
        total = dist + end_cost
        last = int(np.argmin(total))
        if not np.isfinite(total[last]):
            raise RuntimeError("no state sequence reaches a final state")
        path = [last]
        while prev[path[-1]] >= 0:
            path.append(int(prev[path[-1]]))
        return np.array(path[::-1], dtype=int)

    def sample_states(
        self, rng: np.random.Generator, max_length: int = 100
    ) -> np.ndarray:
        """Random sequence of distinct consecutive states from the jump chain."""
        pi = np.asarray(self.hmm_.startprob_, dtype=float)
        J = self._jump_chain()
        cont = self._continue_prob()
        s = int(rng.choice(self.n_states_, p=pi / pi.sum()))
        path = [s]
        while len(path) < max_length and rng.random() < cont[s]:
            s = int(rng.choice(self.n_states_, p=J[s]))
            path.append(s)
        return np.array(path, dtype=int)

    # ------------------------------------------------------------------ generate
    def generate(
        self,
        method: Literal["most_likely", "sample"] = "most_likely",
        dt: float = 0.01,
        rng: np.random.Generator | int | None = None,
        sample_emissions: bool = True,
        time_scale: float = 1.0,
        dwell: float = 0.0,
    ) -> KeyframeTrajectory:
        """Produce a trajectory sampled every ``dt`` seconds.

        ``method='most_likely'``: most likely state sequence, emission means.
        ``method='sample'``: random state sequence and (``sample_emissions``) a
        Gaussian emission sample per state; ``rng`` is a Generator or a seed (default:
        the model's own Generator, seeded in the constructor).  ``time_scale``
        stretches the mean durations. ``dwell`` > 0: the path stops at every
        keyframe after the first and holds it that long (see :meth:`interpolate`).
        """
        if method == "most_likely":
            states = self.most_likely_states()
            keys = self.means_[states]
        elif method == "sample":
            if rng is None:
                rng = self._rng
            elif not isinstance(rng, np.random.Generator):
                rng = np.random.default_rng(rng)
            states = self.sample_states(rng)
            keys = self.hmm_.means_[states].copy()
            if sample_emissions:
                var = np.diagonal(self.hmm_.covars_, axis1=1, axis2=2)
                sd = np.sqrt(var[states])
                keys = keys + sd * rng.standard_normal(keys.shape)
            keys = _normalise_quats(keys)
        else:
            raise ValueError("method must be 'most_likely' or 'sample'")
        keys = _align(keys, self.reference_quat_)
        t_keys = np.concatenate([[0.0], np.cumsum(self.durations_[states[1:]])])
        return self.interpolate(t_keys * time_scale, keys, dt, states, dwell=dwell)

    def interpolate(
        self,
        t_keys: np.ndarray,
        keys: np.ndarray,
        dt: float = 0.01,
        states: np.ndarray | None = None,
        dwell: float = 0.0,
    ) -> KeyframeTrajectory:
        """Spline through keyframe poses ``keys`` (k, 7) at times ``t_keys`` (k,).

        ``dwell`` > 0 moves as a teacher giving keyframes does: the path comes to
        rest at every keyframe after the first and holds it ``dwell`` seconds
        (later keyframes are shifted by the holds before them). Positions are then
        a shape-preserving PCHIP through the keyframes with every hold as a repeated
        point (zero velocity at each keyframe, no overshoot), orientations piecewise
        SLERP; ``keyframe_times`` are the ends of the holds, when a teacher's
        snapshot would be taken.
        """
        t_keys = np.asarray(t_keys, dtype=float)
        keys = _normalise_quats(keys)
        if keys.shape[0] < 2:
            raise ValueError("need at least two keyframes to interpolate")
        if np.any(np.diff(t_keys) <= 0):
            raise ValueError("keyframe times must increase")
        if dwell < 0:
            raise ValueError(f"dwell must be >= 0, got {dwell}")
        if dwell > 0:
            return self._interpolate_dwelling(t_keys, keys, dt, states, float(dwell))
        t = _time_grid(t_keys[-1], dt)
        pos = CubicSpline(t_keys, keys[:, :3], bc_type="clamped")(t)
        rot = Rotation.from_quat(_wxyz_to_xyzw(keys[:, 3:]))
        if self.orientation_interp == "spline":
            q = _xyzw_to_wxyz(RotationSpline(t_keys, rot)(t).as_quat())
        elif self.orientation_interp == "slerp":
            q = _xyzw_to_wxyz(Slerp(t_keys, rot)(t).as_quat())
        else:
            raise ValueError("orientation_interp must be 'spline' or 'slerp'")
        # Keep the hemisphere continuous and matching the keyframes.
        poses = _continuous_poses(pos, q, keys[0, 3:])
        st = np.arange(keys.shape[0]) if states is None else np.asarray(states)
        return KeyframeTrajectory(t, poses, t_keys, keys, st)

    def _interpolate_dwelling(
        self,
        t_keys: np.ndarray,
        keys: np.ndarray,
        dt: float,
        states: np.ndarray | None,
        dwell: float,
    ) -> KeyframeTrajectory:
        """:meth:`interpolate` with a hold of ``dwell`` s at every later keyframe."""
        k = keys.shape[0]
        shift = dwell * np.arange(k)  # holds before (and at) each keyframe
        arrive = t_keys + np.concatenate([[0.0], shift[:-1]])
        leave = t_keys + shift
        knots = np.concatenate([[arrive[0]], np.ravel(np.c_[arrive[1:], leave[1:]])])
        knot_keys = np.concatenate([keys[:1], np.repeat(keys[1:], 2, axis=0)])
        t = _time_grid(knots[-1], dt)
        pos = PchipInterpolator(knots, knot_keys[:, :3])(t)
        rot = Rotation.from_quat(_wxyz_to_xyzw(knot_keys[:, 3:]))
        q = _xyzw_to_wxyz(Slerp(knots, rot)(t).as_quat())
        poses = _continuous_poses(pos, q, keys[0, 3:])
        st = np.arange(k) if states is None else np.asarray(states)
        return KeyframeTrajectory(t, poses, leave, keys, st)
