"""Discrete dynamic movement primitives for positions and orientations.

Position DMP (Ijspeert et al. 2002/2013), one independent system per dimension::

    tau z' = alpha (beta (g - y) - z) + f(s),     tau y' = z,     tau s' = -alpha_s s
    f(s)   = s * a * sum_i psi_i(s) w_i / sum_i psi_i(s),    a = g - y0 (see below)

with ``tau`` the movement duration, ``s(0) = 1`` and ``alpha_s`` chosen so that
``s(tau) = PHASE_AT_END = 0.01``.  Orientation DMP (Ude, Nemec, Petric, Morimoto 2014)::

    tau eta' = alpha (beta 2 log(g * conj(q)) - eta) + f(s),
    q(t + h) = exp(h / (2 tau) * eta) * q(t)      (angular velocity omega = eta / tau)

integrated with the exponential map, so quaternions stay unit (each step is also
renormalised to remove round-off).  Quaternions are ``(w, x, y, z)``.

Traps handled (those users report in public DMP libraries):

* start == goal: the amplitude factor ``a = g - y0`` is decided per dimension at
  :meth:`Dmp.fit` time.  Where the demo's ``|g - y0|`` is below
  ``max(min_amplitude, min_amplitude_ratio * range(y))`` the dimension is fitted and
  executed with ``a = 1`` (no amplitude scaling); elsewhere ``a = g - y0`` of the
  rollout (classic goal scaling).  No division by ~0 ever happens.
  ``amplitude_scaled_`` records the choice.  The orientation DMP never scales
  (``a = 1``): a rotation-vector amplitude has the same trap and does not transform
  consistently when the goal rotates.
* tau: the same convention (``tau`` = movement duration, multiplying ``y'`` and
  ``z'``) is used to compute the forcing target and to integrate.
* execution time: the phase ``s(t) = exp(-alpha_s t / tau)`` is evaluated for the
  execution's ``tau``; the bases live in phase, so they stretch with it.

Policy-search parametrisation (:class:`PoseDmp`): with the quaternion DMP the forcing
term of the orientation is 3-D (angular), so the parameters are ``(n_bases, 6)``: 3
position + 3 orientation columns, one 6 x 6 exploration covariance per basis.  The
authors' code ran a plain DMP over the 7 pose components (xyz + quaternion, then
renormalised), hence their 7 x 7 covariances; ``PoseDmp(orientation="components")``
reproduces that (parameters ``(n_bases, 7)``).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

__all__ = [
    "PHASE_AT_END",
    "DEFAULT_ALPHA",
    "canonical_alpha",
    "default_n_bases",
    "Dmp",
    "QuaternionDmp",
    "PoseDmp",
    "quat_mul",
    "quat_conj",
    "quat_exp",
    "quat_log",
    "quat_error",
    "quat_continuous",
    "quat_angle",
    "demo_params",
]

#: Spring constant of the transformation system (common default).
DEFAULT_ALPHA = 25.0
#: Phase value reached at ``t = tau``; sets ``alpha_s = -ln(PHASE_AT_END)``.
PHASE_AT_END = 0.01
#: Neighbouring basis functions intersect at this height.
BASIS_OVERLAP = 0.5
#: Ridge term in the locally weighted regression denominators.
LWR_RIDGE = 1e-10

#: DMP basis counts used in the thesis (section 7.2): Open 20; Close 10 in
#: simulation, 13 on the real robot.
_THESIS_N_BASES = {("open", "sim"): 20, ("open", "real"): 20,
                   ("close", "sim"): 10, ("close", "real"): 13}  # fmt: skip


def default_n_bases(skill: str, setting: str = "sim") -> int:
    """Number of DMP bases the thesis used for ``skill`` ('open' / 'close')."""
    key = (skill.lower(), setting.lower())
    if key not in _THESIS_N_BASES:
        raise KeyError(f"no thesis default for skill={skill!r}, setting={setting!r}")
    return _THESIS_N_BASES[key]


def canonical_alpha(phase_at_end: float = PHASE_AT_END) -> float:
    """``alpha_s`` such that the phase decays from 1 to ``phase_at_end`` over tau."""
    if not 0.0 < phase_at_end < 1.0:
        raise ValueError("phase_at_end must be in (0, 1)")
    return float(-np.log(phase_at_end))


# --------------------------------------------------------------------------- quaternion


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) wxyz quaternions."""
    pw, px, py, pz = np.moveaxis(np.asarray(p, dtype=float), -1, 0)
    qw, qx, qy, qz = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse for unit quaternions)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_exp(r: np.ndarray) -> np.ndarray:
    """``exp`` of a pure quaternion ``(0, r)``: ``(cos|r|, sin|r| r/|r|)``."""
    r = np.asarray(r, dtype=float)
    n = np.linalg.norm(r, axis=-1, keepdims=True)
    sinc = np.where(n > 1e-12, np.sin(n) / np.where(n > 1e-12, n, 1.0), 1.0 - n**2 / 6)
    return np.concatenate([np.cos(n), sinc * r], axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """``log`` of a unit quaternion: the 3-vector ``theta/2 * axis``."""
    q = np.asarray(q, dtype=float)
    w, v = q[..., :1], q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = np.arctan2(n, w)
    scale = np.where(n > 1e-12, ang / np.where(n > 1e-12, n, 1.0), 1.0)
    return scale * v


def quat_error(goal: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``2 log(goal * conj(q))`` the shortest way (rotation vector, world frame)."""
    d = quat_mul(goal, quat_conj(q))
    d = np.where(d[..., :1] < 0.0, -d, d)
    return 2.0 * quat_log(d)


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions of (T, 4) lie in the same hemisphere."""
    q = np.array(q, dtype=float, copy=True)
    for t in range(1, q.shape[0]):
        if np.dot(q[t], q[t - 1]) < 0.0:
            q[t] = -q[t]
    return q


def quat_angle(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions (sign-invariant, atan2 form)."""
    d = quat_mul(quat_conj(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


# --------------------------------------------------------------------------- helpers


def _as_time(t: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=float).ravel()
    if t.size < 3 or np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be strictly increasing with at least 3 samples")
    return t


class _PhaseBasis:
    """Canonical system and Gaussian bases in phase (shared by both DMP kinds)."""

    def __init__(self, n_bases: int, phase_at_end: float, overlap: float) -> None:
        if n_bases < 2:
            raise ValueError("n_bases must be >= 2")
        if not 0.0 < overlap < 1.0:
            raise ValueError("basis_overlap must be in (0, 1)")
        self.alpha_s = canonical_alpha(phase_at_end)
        # Centres evenly spaced in (normalised) time over [0, tau], mapped to phase.
        self.centres = np.exp(-self.alpha_s * np.linspace(0.0, 1.0, n_bases))
        spacing = np.abs(np.diff(self.centres))
        spacing = np.append(spacing, spacing[-1])
        # psi_i and psi_{i+1} meet at height `overlap` halfway between the centres.
        self.widths = -np.log(overlap) / (0.5 * spacing) ** 2

    def phase(self, t_rel: np.ndarray, tau: float) -> np.ndarray:
        return np.exp(-self.alpha_s * np.asarray(t_rel, dtype=float) / tau)

    def psi(self, s: np.ndarray) -> np.ndarray:
        """(n, n_bases) unnormalised basis activations."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.exp(-self.widths * (s[:, None] - self.centres) ** 2)

    def features(self, s: np.ndarray) -> np.ndarray:
        """(n, n_bases) ``s * psi_i / sum psi`` (forcing term before amplitude)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        P = self.psi(s)
        return s[:, None] * P / np.maximum(P.sum(axis=1, keepdims=True), 1e-300)


def _regress(
    basis: _PhaseBasis,
    s: np.ndarray,
    xi: np.ndarray,
    f_target: np.ndarray,
    method: str,
) -> np.ndarray:
    """Weights (n_bases, D) with ``f ~= a_d * features(s) @ w`` (``xi = s * a``)."""
    if method == "lwr":
        P = basis.psi(s)  # (T, B)
        num = P.T @ (xi * f_target)  # (B, D)
        den = P.T @ (xi**2) + LWR_RIDGE  # (B, D)
        return num / den
    if method == "lstsq":
        Phi = basis.features(s)  # (T, B), includes s
        amp = xi / s[:, None]  # a_d per dimension (constant in t)
        W = np.empty((Phi.shape[1], f_target.shape[1]))
        for d in range(f_target.shape[1]):
            M = Phi * amp[:, d : d + 1]
            G = M.T @ M + LWR_RIDGE * np.eye(M.shape[1])
            W[:, d] = np.linalg.solve(G, M.T @ f_target[:, d])
        return W
    raise ValueError(f"unknown regression {method!r} (use 'lwr' or 'lstsq')")


def _output_times(
    t: np.ndarray | None,
    dt: float | None,
    T: float | None,
    tau: float | None,
    demo_tau: float,
    demo_dt: float,
) -> tuple[np.ndarray, float]:
    """Relative output times (from 0) and the execution tau."""
    if t is not None:
        t = _as_time(t)
        rel = t - t[0]
        horizon = rel[-1]
        tau = horizon if tau is None else float(tau)
        return rel, tau
    if T is None:
        T = demo_tau if tau is None else float(tau)
    tau = float(T) if tau is None else float(tau)
    if dt is None:
        dt = demo_dt * tau / demo_tau  # same number of samples per movement
    # The step is adjusted to T / round(T / dt) so that the last sample is at T.
    n = max(int(round(T / dt)), 1) + 1
    return np.linspace(0.0, float(T), n), tau


class _DmpBase:
    """What both DMP kinds share: the settings, the phase bases, the parameter
    access and the output times (``weights_``, ``tau_`` and ``dt_`` are set by the
    subclasses' ``fit``)."""

    weights_: np.ndarray
    tau_: float
    dt_: float

    def __init__(
        self,
        n_bases: int,
        alpha: float,
        beta: float | None,
        phase_at_end: float,
        basis_overlap: float,
        regression: Literal["lwr", "lstsq"],
        substeps: int,
    ) -> None:
        self.n_bases = int(n_bases)
        self.alpha = float(alpha)
        self.beta = self.alpha / 4.0 if beta is None else float(beta)
        self.phase_at_end = float(phase_at_end)
        self.basis_overlap = float(basis_overlap)
        self.regression = regression
        self.substeps = int(substeps)
        self.basis = _PhaseBasis(self.n_bases, self.phase_at_end, self.basis_overlap)

    def get_params(self) -> np.ndarray:
        """Copy of the weights, (n_bases, D)."""
        return self.weights_.copy()

    def _weights(self, weights: np.ndarray | None, n_dims: int) -> np.ndarray:
        """``weights`` (default: the fitted ones) as (n_bases, n_dims)."""
        W = self.weights_ if weights is None else np.asarray(weights, dtype=float)
        return W.reshape(self.n_bases, n_dims)

    def _stage_forcing(
        self, rel: np.ndarray, frac: np.ndarray, tau: float, W: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``features(phase(t)) @ W`` (the forcing before any amplitude) at the
        integrator's stage times ``rel[k] + frac * (rel[k + 1] - rel[k])`` of every
        output interval k, and at the last output time: ``(F (n - 1, len(frac),
        D), f_end (D,))``. The forcing depends on time only, so it is evaluated
        once for the whole rollout."""
        stage_t = rel[:-1, None] + np.diff(rel)[:, None] * frac[None, :]
        all_t = np.append(stage_t.ravel(), rel[-1])
        F_all = self.basis.features(self.basis.phase(all_t, tau)) @ W
        return F_all[:-1].reshape(rel.size - 1, frac.size, W.shape[1]), F_all[-1]

    def times(
        self, dt: float | None = None, T: float | None = None, tau: float | None = None
    ) -> np.ndarray:
        """Relative sample times :meth:`rollout` uses for ``dt`` / ``T`` / ``tau``."""
        return _output_times(None, dt, T, tau, self.tau_, self.dt_)[0]


# --------------------------------------------------------------------------- position


class Dmp(_DmpBase):
    """Discrete DMP for a 1-D or N-D trajectory (independent dimensions).

    Args:
        n_bases: Gaussian bases in phase.
        alpha: spring constant (default 25).
        beta: damper ratio; ``None`` gives ``alpha / 4`` (critical damping).
        phase_at_end: ``s(tau)``; ``alpha_s = -ln(phase_at_end)`` (4.6 for 0.01).
        basis_overlap: height at which neighbouring bases intersect.
        min_amplitude: absolute floor on ``|g - y0|`` for goal scaling (demo units).
        min_amplitude_ratio: relative floor, times the demo's range per dimension.
        regression: ``'lwr'`` (locally weighted regression, Schaal/Ijspeert) or
            ``'lstsq'`` (ridge least squares on the normalised bases).
        substeps: RK4 substeps between consecutive output samples.

    Attributes (after :meth:`fit`): ``weights_`` (n_bases, D), ``y0_`` (D,),
    ``goal_`` (D,), ``tau_`` (demo duration, s), ``dt_`` (mean demo step),
    ``amplitude_scaled_`` (D,) bool, ``n_dims_``.
    """

    def __init__(
        self,
        n_bases: int = 20,
        alpha: float = DEFAULT_ALPHA,
        beta: float | None = None,
        phase_at_end: float = PHASE_AT_END,
        basis_overlap: float = BASIS_OVERLAP,
        min_amplitude: float = 1e-3,
        min_amplitude_ratio: float = 0.1,
        regression: Literal["lwr", "lstsq"] = "lwr",
        substeps: int = 4,
    ) -> None:
        super().__init__(
            n_bases, alpha, beta, phase_at_end, basis_overlap, regression, substeps
        )
        self.min_amplitude = float(min_amplitude)
        self.min_amplitude_ratio = float(min_amplitude_ratio)

    # ------------------------------------------------------------------ fitting
    def fit(self, t: np.ndarray, y: np.ndarray) -> Dmp:
        """Imitate ``y`` (T,) or (T, D) sampled at times ``t`` (T,)."""
        t = _as_time(t)
        y = np.asarray(y, dtype=float)
        self.one_dim_ = y.ndim == 1
        Y = y[:, None] if self.one_dim_ else y
        if Y.shape[0] != t.size:
            raise ValueError("t and y must have the same number of samples")
        tau = t[-1] - t[0]
        rel = t - t[0]
        yd = np.gradient(Y, t, axis=0, edge_order=2)
        ydd = np.gradient(yd, t, axis=0, edge_order=2)
        y0, g = Y[0].copy(), Y[-1].copy()
        threshold = np.maximum(
            self.min_amplitude, self.min_amplitude_ratio * np.ptp(Y, axis=0)
        )
        self.amplitude_scaled_ = np.abs(g - y0) >= threshold
        amp = np.where(self.amplitude_scaled_, g - y0, 1.0)
        s = self.basis.phase(rel, tau)
        f_target = tau**2 * ydd - self.alpha * (self.beta * (g - Y) - tau * yd)
        xi = s[:, None] * amp[None, :]
        self.weights_ = _regress(self.basis, s, xi, f_target, self.regression)
        self.y0_, self.goal_ = y0, g
        self.tau_ = float(tau)
        self.dt_ = float(tau / (t.size - 1))
        self.n_dims_ = Y.shape[1]
        return self

    # ------------------------------------------------------------------ params
    def set_params(self, theta: np.ndarray) -> None:
        """Set the weights from an (n_bases, D) array."""
        theta = np.asarray(theta, dtype=float).reshape(self.weights_.shape)
        self.weights_ = theta.copy()

    # ------------------------------------------------------------------ rollout
    def _amplitude(self, y0: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.where(self.amplitude_scaled_, goal - y0, 1.0)

    def forcing(
        self,
        s: np.ndarray,
        y0: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> np.ndarray:
        """Forcing term f(s), (n, D)."""
        y0 = self.y0_ if y0 is None else np.atleast_1d(np.asarray(y0, dtype=float))
        g = self.goal_ if goal is None else np.atleast_1d(np.asarray(goal, dtype=float))
        W = self.weights_ if weights is None else np.asarray(weights, dtype=float)
        return (self.basis.features(s) @ W) * self._amplitude(y0, g)

    def rollout(
        self,
        t: np.ndarray | None = None,
        dt: float | None = None,
        T: float | None = None,
        y0: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        tau: float | None = None,
        weights: np.ndarray | None = None,
        yd0: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate the DMP; returns ``y, yd, ydd`` of shape (n,) or (n, D).

        Times: either ``t`` (n,) (only its differences matter; the movement starts at
        ``t[0]``), or a step ``dt`` and horizon ``T`` giving ``n = round(T/dt) + 1``
        samples ``linspace(0, T, n)`` (the step is ``T / round(T / dt)``, i.e. ``dt``
        when ``T`` is a multiple of it; see :meth:`times`).  ``tau`` is the execution
        duration: by default the horizon (``t[-1] - t[0]`` or ``T``), else the demo's
        ``tau_``; a horizon longer than ``tau`` lets the system settle on the goal.
        ``dt`` defaults to the demo's step scaled by ``tau / tau_``.
        Starts at rest (``yd0 = 0``) unless ``yd0`` is given.
        """
        rel, tau = _output_times(t, dt, T, tau, self.tau_, self.dt_)
        D = self.n_dims_
        y0 = self.y0_ if y0 is None else np.asarray(y0, dtype=float).reshape(D)
        g = self.goal_ if goal is None else np.asarray(goal, dtype=float).reshape(D)
        W = self._weights(weights, D)
        amp = self._amplitude(y0, g)
        a, b = self.alpha, self.beta
        n, m = rel.size, self.substeps
        # The forcing at every RK4 stage time (m substeps per interval, stages at
        # 0, h/2, h) for the execution's tau.
        F, f_end = self._stage_forcing(rel, np.arange(2 * m + 1) / (2 * m), tau, W)
        F, f_end = F * amp, f_end * amp

        def zdot(y: np.ndarray, z: np.ndarray, f: np.ndarray) -> np.ndarray:
            return (a * (b * (g - y) - z) + f) / tau

        Y = np.empty((n, D))
        Yd = np.empty((n, D))
        Ydd = np.empty((n, D))
        y = y0.copy()
        z = np.zeros(D) if yd0 is None else tau * np.asarray(yd0, dtype=float)
        for k in range(n):
            Y[k] = y
            Yd[k] = z / tau
            Ydd[k] = zdot(y, z, F[k, 0] if k < n - 1 else f_end) / tau
            if k == n - 1:
                break
            h = (rel[k + 1] - rel[k]) / m
            for j in range(m):
                f0, f1, f2 = F[k, 2 * j], F[k, 2 * j + 1], F[k, 2 * j + 2]
                k1y, k1z = z / tau, zdot(y, z, f0)
                y2, z2 = y + 0.5 * h * k1y, z + 0.5 * h * k1z
                k2y, k2z = z2 / tau, zdot(y2, z2, f1)
                y3, z3 = y + 0.5 * h * k2y, z + 0.5 * h * k2z
                k3y, k3z = z3 / tau, zdot(y3, z3, f1)
                y4, z4 = y + h * k3y, z + h * k3z
                k4y, k4z = z4 / tau, zdot(y4, z4, f2)
                y = y + h / 6.0 * (k1y + 2 * k2y + 2 * k3y + k4y)
                z = z + h / 6.0 * (k1z + 2 * k2z + 2 * k3z + k4z)
        if self.one_dim_:
            return Y[:, 0], Yd[:, 0], Ydd[:, 0]
        return Y, Yd, Ydd


# ------------------------------------------------------------------------- orientation


class QuaternionDmp(_DmpBase):
    """Orientation DMP of Ude et al. (2014) on unit quaternions (w, x, y, z).

    The forcing term lives in the 3-D tangent space (angular acceleration), is not
    amplitude-scaled (``a = 1``, see the module docstring) and its weights are
    ``weights_`` (n_bases, 3).  Integration: semi-implicit (Lie-)Euler with the exp
    map, ``substeps`` per output sample, renormalised each step.

    Attributes after :meth:`fit`: ``weights_``, ``q0_``, ``goal_``, ``tau_``, ``dt_``.
    """

    def __init__(
        self,
        n_bases: int = 20,
        alpha: float = DEFAULT_ALPHA,
        beta: float | None = None,
        phase_at_end: float = PHASE_AT_END,
        basis_overlap: float = BASIS_OVERLAP,
        regression: Literal["lwr", "lstsq"] = "lwr",
        substeps: int = 10,
    ) -> None:
        super().__init__(
            n_bases, alpha, beta, phase_at_end, basis_overlap, regression, substeps
        )

    def fit(self, t: np.ndarray, q: np.ndarray) -> QuaternionDmp:
        """Imitate unit quaternions ``q`` (T, 4) sampled at ``t`` (T,)."""
        t = _as_time(t)
        q = np.asarray(q, dtype=float)
        if q.shape != (t.size, 4):
            raise ValueError(f"q must be ({t.size}, 4), got {q.shape}")
        q = quat_continuous(q / np.linalg.norm(q, axis=1, keepdims=True))
        tau = t[-1] - t[0]
        qd = np.gradient(q, t, axis=0, edge_order=2)
        omega = 2.0 * quat_mul(qd, quat_conj(q))[:, 1:]
        omegad = np.gradient(omega, t, axis=0, edge_order=2)
        g = q[-1].copy()
        err = quat_error(g, q)
        f_target = tau**2 * omegad - self.alpha * (self.beta * err - tau * omega)
        s = self.basis.phase(t - t[0], tau)
        xi = np.repeat(s[:, None], 3, axis=1)
        self.weights_ = _regress(self.basis, s, xi, f_target, self.regression)
        self.q0_, self.goal_ = q[0].copy(), g
        self.tau_ = float(tau)
        self.dt_ = float(tau / (t.size - 1))
        return self

    def set_params(self, theta: np.ndarray) -> None:
        """Set the weights from an (n_bases, 3) array."""
        self.weights_ = np.asarray(theta, dtype=float).reshape(self.n_bases, 3).copy()

    def rollout(
        self,
        t: np.ndarray | None = None,
        dt: float | None = None,
        T: float | None = None,
        q0: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        tau: float | None = None,
        weights: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate; returns ``q`` (n, 4) unit, ``omega`` (n, 3), ``omegad`` (n, 3).

        Time arguments as in :meth:`Dmp.rollout`; starts at rest.
        """
        rel, tau = _output_times(t, dt, T, tau, self.tau_, self.dt_)
        q = self.q0_ if q0 is None else np.asarray(q0, dtype=float)
        q = q / np.linalg.norm(q)
        g = self.goal_ if goal is None else np.asarray(goal, dtype=float)
        g = g / np.linalg.norm(g)
        W = self._weights(weights, 3)
        a, b = self.alpha, self.beta
        m = self.substeps
        # The forcing at every Euler substep time.
        F, f_end = self._stage_forcing(rel, np.arange(m) / m, tau, W)
        Q, Om, Omd = _integrate_quaternion(q, g, F, f_end, rel, a, b, tau, m)
        return Q, Om, Omd


def _integrate_quaternion(q, g, F, f_end, rel, a, b, tau, m):
    """The semi-implicit Euler loop of :meth:`QuaternionDmp.rollout` on Python
    floats: the same operations in the same order as :func:`quat_error`,
    :func:`quat_exp` and :func:`quat_mul` on arrays (so the same numbers, bit for
    bit; ``tests/test_dmp.py`` checks it against them), without numpy's
    per-call overhead on 4-vectors, which was most of a rollout's DMP time. The
    transcendental functions and the renormalising norm stay numpy's."""
    sin, cos, atan2, sqrt = np.sin, np.cos, np.arctan2, math.sqrt
    gw, gx, gy, gz = (float(v) for v in g)
    a, b, tau = float(a), float(b), float(tau)
    n = rel.size
    Fl = F.tolist()
    f_end = [float(v) for v in f_end]
    rel = [float(v) for v in rel]
    qa = np.asarray(q, dtype=float)
    qw, qx, qy, qz = (float(v) for v in qa)

    def etad(qw, qx, qy, qz, e0, e1, e2, f):
        # d = goal * conj(q)
        pw, px, py, pz = qw, -qx, -qy, -qz
        dw = gw * pw - gx * px - gy * py - gz * pz
        dx = gw * px + gx * pw + gy * pz - gz * py
        dy = gw * py - gx * pz + gy * pw + gz * px
        dz = gw * pz + gx * py - gy * px + gz * pw
        if dw < 0.0:
            dw, dx, dy, dz = -dw, -dx, -dy, -dz
        nv = sqrt(dx * dx + dy * dy + dz * dz)
        scale = float(atan2(nv, dw)) / nv if nv > 1e-12 else 1.0
        r0, r1, r2 = 2.0 * (scale * dx), 2.0 * (scale * dy), 2.0 * (scale * dz)
        return (
            (a * (b * r0 - e0) + f[0]) / tau,
            (a * (b * r1 - e1) + f[1]) / tau,
            (a * (b * r2 - e2) + f[2]) / tau,
        )

    Q = np.empty((n, 4))
    Om = np.empty((n, 3))
    Omd = np.empty((n, 3))
    e0 = e1 = e2 = 0.0
    for k in range(n):
        Q[k] = (qw, qx, qy, qz)
        Om[k] = (e0 / tau, e1 / tau, e2 / tau)
        d = etad(qw, qx, qy, qz, e0, e1, e2, Fl[k][0] if k < n - 1 else f_end)
        Omd[k] = (d[0] / tau, d[1] / tau, d[2] / tau)
        if k == n - 1:
            break
        h = (rel[k + 1] - rel[k]) / m
        c = h / (2.0 * tau)
        Fk = Fl[k]
        for jj in range(m):
            d = etad(qw, qx, qy, qz, e0, e1, e2, Fk[jj])
            e0, e1, e2 = e0 + h * d[0], e1 + h * d[1], e2 + h * d[2]
            # p = exp(c * eta) = (cos|r|, sinc(|r|) r)
            r0, r1, r2 = c * e0, c * e1, c * e2
            nr = sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            sinc = float(sin(nr)) / nr if nr > 1e-12 else 1.0 - nr**2 / 6
            pw, px, py, pz = float(cos(nr)), sinc * r0, sinc * r1, sinc * r2
            # q = p * q, renormalised
            qa = np.array(
                [
                    pw * qw - px * qx - py * qy - pz * qz,
                    pw * qx + px * qw + py * qz - pz * qy,
                    pw * qy - px * qz + py * qw + pz * qx,
                    pw * qz + px * qy - py * qx + pz * qw,
                ]
            )
            qa = qa / np.linalg.norm(qa)
            qw, qx, qy, qz = qa.tolist()
    return Q, Om, Omd


# --------------------------------------------------------------------------- pose


class PoseDmp:
    """DMP of an end-effector pose trajectory ``(T, 7)``: xyz + quaternion (wxyz).

    ``orientation='quaternion'`` (default): a 3-D position :class:`Dmp` plus a
    :class:`QuaternionDmp`; parameters ``(n_bases, 6)`` = [position | angular].
    ``orientation='components'``: one 7-D :class:`Dmp` over the raw components
    (the authors' research code), quaternion renormalised after the rollout;
    parameters ``(n_bases, 7)``.  Extra keyword arguments go to the sub-DMPs.
    """

    def __init__(
        self,
        n_bases: int = 20,
        orientation: Literal["quaternion", "components"] = "quaternion",
        **dmp_kwargs: Any,
    ) -> None:
        if orientation not in ("quaternion", "components"):
            raise ValueError("orientation must be 'quaternion' or 'components'")
        self.n_bases = int(n_bases)
        self.orientation = orientation
        self.dmp_kwargs = dict(dmp_kwargs)
        if orientation == "quaternion":
            self.position_dmp = Dmp(self.n_bases, **dmp_kwargs)
            qkw = {k: v for k, v in dmp_kwargs.items() if not k.startswith("min_ampl")}
            self.orientation_dmp: QuaternionDmp | None = QuaternionDmp(
                self.n_bases,
                **qkw,
            )
        else:
            self.position_dmp = Dmp(self.n_bases, **dmp_kwargs)
            self.orientation_dmp = None

    @property
    def n_dims(self) -> int:
        """Columns of the parameter array: 6 (quaternion) or 7 (components)."""
        return 6 if self.orientation == "quaternion" else 7

    def fit(self, t: np.ndarray, poses: np.ndarray) -> PoseDmp:
        """Imitate ``poses`` (T, 7) = [x, y, z, qw, qx, qy, qz] at times ``t``."""
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 7:
            raise ValueError(f"poses must be (T, 7), got {poses.shape}")
        q = quat_continuous(
            poses[:, 3:] / np.linalg.norm(poses[:, 3:], axis=1)[:, None]
        )
        if self.orientation_dmp is not None:
            self.position_dmp.fit(t, poses[:, :3])
            self.orientation_dmp.fit(t, q)
        else:
            self.position_dmp.fit(t, np.hstack([poses[:, :3], q]))
        self.tau_ = self.position_dmp.tau_
        self.start_ = np.hstack([poses[0, :3], q[0]])
        self.goal_ = np.hstack([poses[-1, :3], q[-1]])
        return self

    @property
    def weights_(self) -> np.ndarray:
        """Parameter array (n_bases, n_dims) (a copy)."""
        return self.get_params()

    def get_params(self) -> np.ndarray:
        """Policy parameters (n_bases, 6) or (n_bases, 7)."""
        if self.orientation_dmp is not None:
            return np.hstack(
                [self.position_dmp.weights_, self.orientation_dmp.weights_]
            )
        return self.position_dmp.get_params()

    def set_params(self, theta: np.ndarray) -> None:
        """Set the policy parameters from an (n_bases, n_dims) array."""
        theta = np.asarray(theta, dtype=float).reshape(self.n_bases, self.n_dims)
        if self.orientation_dmp is not None:
            self.position_dmp.set_params(theta[:, :3])
            self.orientation_dmp.set_params(theta[:, 3:])
        else:
            self.position_dmp.set_params(theta)

    def rollout(
        self,
        t: np.ndarray | None = None,
        dt: float | None = None,
        T: float | None = None,
        start: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        tau: float | None = None,
        params: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Integrate; returns ``poses`` (n, 7) with unit quaternions, ``vel`` (n, 6)
        and ``acc`` (n, 6) = [linear | angular] (world frame).

        ``start`` / ``goal`` are (7,) poses; ``params`` an (n_bases, n_dims) array
        (default: the current parameters).  Time arguments as in :meth:`Dmp.rollout`.
        """
        start = self.start_ if start is None else np.asarray(start, dtype=float)
        goal = self.goal_ if goal is None else np.asarray(goal, dtype=float)
        theta = self.get_params() if params is None else np.asarray(params, float)
        theta = theta.reshape(self.n_bases, self.n_dims)
        kw = dict(t=t, dt=dt, T=T, tau=tau)
        if self.orientation_dmp is not None:
            p, pd, pdd = self.position_dmp.rollout(
                y0=start[:3], goal=goal[:3], weights=theta[:, :3], **kw
            )
            q0 = start[3:]
            qg = goal[3:] if np.dot(goal[3:], q0) >= 0 else -goal[3:]
            q, om, omd = self.orientation_dmp.rollout(
                q0=q0, goal=qg, weights=theta[:, 3:], **kw
            )
            return np.hstack([p, q]), np.hstack([pd, om]), np.hstack([pdd, omd])
        q0 = start[3:] / np.linalg.norm(start[3:])
        qg = goal[3:] / np.linalg.norm(goal[3:])
        qg = qg if np.dot(qg, q0) >= 0 else -qg
        y, yd, ydd = self.position_dmp.rollout(
            y0=np.hstack([start[:3], q0]),
            goal=np.hstack([goal[:3], qg]),
            weights=theta,
            **kw,
        )
        q = y[:, 3:] / np.linalg.norm(y[:, 3:], axis=1, keepdims=True)
        rel = _output_times(
            t, dt, T, tau, self.position_dmp.tau_, self.position_dmp.dt_
        )[0]
        qd = np.gradient(q, rel, axis=0, edge_order=2)
        om = 2.0 * quat_mul(qd, quat_conj(q))[:, 1:]
        omd = np.gradient(om, rel, axis=0, edge_order=2)
        return (
            np.hstack([y[:, :3], q]),
            np.hstack([yd[:, :3], om]),
            np.hstack([ydd[:, :3], omd]),
        )

    def times(
        self, dt: float | None = None, T: float | None = None, tau: float | None = None
    ) -> np.ndarray:
        """Relative sample times :meth:`rollout` uses for ``dt`` / ``T`` / ``tau``."""
        return self.position_dmp.times(dt=dt, T=T, tau=tau)


def demo_params(
    demos: list[tuple[np.ndarray, np.ndarray]],
    n_bases: int,
    **pose_dmp_kwargs: Any,
) -> np.ndarray:
    """Fit one :class:`PoseDmp` per ``(t, poses)`` demo; stack the parameters.

    Returns (n_demos, n_bases, n_dims), e.g. for
    :func:`lfd_drake.learning.policy_search.covariances_from_samples`.
    """
    out = [PoseDmp(n_bases, **pose_dmp_kwargs).fit(t, p).get_params() for t, p in demos]
    return np.stack(out)
