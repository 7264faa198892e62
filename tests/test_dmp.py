"""Action models: position / quaternion / pose DMPs and the keyframe HMM model."""

from __future__ import annotations

import numpy as np
import pytest

from lfd_drake.learning.dmp import (
    Dmp,
    PoseDmp,
    QuaternionDmp,
    canonical_alpha,
    default_n_bases,
    demo_params,
    quat_angle,
    quat_error,
    quat_exp,
    quat_mul,
)
from lfd_drake.learning.keyframe_model import KeyframeActionModel

N_SAMPLES = 80
DURATION = 2.0


def min_jerk(n: int = N_SAMPLES, T: float = DURATION) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, T, n)
    u = t / T
    return t, 10 * u**3 - 15 * u**4 + 6 * u**5


def curved_path() -> tuple[np.ndarray, np.ndarray]:
    """A ~0.35 m 3-D reach with curvature (a hump in z, an S in x)."""
    t, s = min_jerk()
    y0, g = np.array([0.4, -0.1, 0.2]), np.array([0.6, 0.1, 0.3])
    y = y0 + (g - y0) * s[:, None]
    y[:, 2] += 0.08 * np.sin(np.pi * s)
    y[:, 0] += 0.03 * np.sin(2 * np.pi * s)
    return t, y


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def orientation_demo() -> tuple[np.ndarray, np.ndarray]:
    t, s = min_jerk()
    q_down = np.array([0.0, 1.0, 0.0, 0.0])
    rotvec = np.stack([0.6 * s, 0.3 * np.sin(np.pi * s), 0.9 * s], axis=1)
    return t, quat_mul(quat_exp(rotvec / 2.0), q_down)


# ---------------------------------------------------------------------- position DMP


def test_constants() -> None:
    assert canonical_alpha() == pytest.approx(-np.log(0.01))
    assert default_n_bases("open") == 20
    assert default_n_bases("close") == 10
    assert default_n_bases("Close", "real") == 13
    d = Dmp(10)
    assert d.alpha == 25.0 and d.beta == 6.25
    with pytest.raises(KeyError):
        default_n_bases("pour")


def test_dmp_reproduces_demo() -> None:
    t, y = curved_path()
    assert 0.3 < np.linalg.norm(np.diff(y, axis=0), axis=1).sum() < 0.4
    dmp = Dmp(default_n_bases("open")).fit(t, y)
    Y, Yd, Ydd = dmp.rollout(t=t)
    assert Y.shape == Yd.shape == Ydd.shape == (N_SAMPLES, 3)
    assert rmse(Y, y) < 5e-3  # measured 1.3 mm
    np.testing.assert_allclose(Y[0], y[0])
    assert np.linalg.norm(Y[-1] - y[-1]) < 1e-3
    # The 'lstsq' regression fits tighter.
    Y2, _, _ = Dmp(20, regression="lstsq").fit(t, y).rollout(t=t)
    assert rmse(Y2, y) < 1e-3


def test_dmp_reaches_moved_goal_and_start() -> None:
    t, y = curved_path()
    dmp = Dmp(20).fit(t, y)
    goal = y[-1] + np.array([0.05, -0.03, 0.02])
    start = y[0] + np.array([-0.02, 0.01, 0.0])
    Y, Yd, _ = dmp.rollout(t=t, y0=start, goal=goal)
    np.testing.assert_allclose(Y[0], start)
    assert np.linalg.norm(Y[-1] - goal) < 1e-3
    assert np.linalg.norm(Yd[-1]) < 0.02  # nearly at rest at t = tau
    # Shape kept: the deviation from the demo is bounded by the moves (~6 cm).
    assert np.max(np.linalg.norm(Y - y, axis=1)) < 0.08


def test_dmp_execution_time_keeps_shape() -> None:
    t, y = curved_path()
    dmp = Dmp(20).fit(t, y)
    ref, _, _ = dmp.rollout(t=t)
    dt = t[1] - t[0]
    slow, slow_d, _ = dmp.rollout(dt=dt, T=2 * DURATION)  # tau follows T
    assert slow.shape[0] == 2 * N_SAMPLES - 1
    # Time-normalised comparison: slow(2 t) == ref(t).
    assert rmse(slow[::2], ref) < 1e-4
    assert rmse(slow[::2], y) < 5e-3
    # Twice as slow -> half the speed.
    ref_d = dmp.rollout(t=t)[1]
    np.testing.assert_allclose(slow_d[::2], 0.5 * ref_d, atol=1e-3)
    fast, _, _ = dmp.rollout(t=np.linspace(0.0, 0.5 * DURATION, N_SAMPLES))
    assert rmse(fast, ref) < 1e-4
    # A horizon longer than tau continues toward the goal (the phase keeps decaying).
    Y, Yd, _ = dmp.rollout(dt=dt, T=1.5 * DURATION, tau=DURATION)
    assert np.linalg.norm(Y[-1] - y[-1]) < 1e-3 and np.linalg.norm(Yd[-1]) < 1e-3
    np.testing.assert_allclose(dmp.times(dt=dt, T=1.5 * DURATION)[-1], 1.5 * DURATION)


def test_dmp_start_equals_goal() -> None:
    t, s = min_jerk()
    loop = np.stack([0.1 * np.sin(np.pi * s), 0.05 * np.sin(2 * np.pi * s)], axis=1)
    loop[-1] = loop[0] + 1e-9  # start == goal up to noise: the classic 1/(g - y0) trap
    dmp = Dmp(20).fit(t, loop)
    assert not dmp.amplitude_scaled_.any()
    assert np.all(np.isfinite(dmp.weights_)) and np.abs(dmp.weights_).max() < 1e3
    Y, _, _ = dmp.rollout(t=t)
    assert rmse(Y, loop) < 5e-3
    # Moving the goal by 1 cm moves the loop, it does not blow it up.
    Y2, _, _ = dmp.rollout(t=t, goal=loop[-1] + np.array([0.01, 0.0]))
    assert np.abs(Y2).max() < 0.15
    assert np.linalg.norm(Y2[-1] - loop[-1] - [0.01, 0.0]) < 1e-3


def test_dmp_one_dimensional_and_params() -> None:
    t, s = min_jerk()
    dmp = Dmp(10).fit(t, 0.2 * s)
    y, yd, ydd = dmp.rollout(t=t)
    assert y.shape == yd.shape == ydd.shape == (N_SAMPLES,)
    assert rmse(y[:, None], 0.2 * s[:, None]) < 3e-3  # measured 2.3 mm
    theta = dmp.get_params()
    assert theta.shape == (10, 1)
    dmp.set_params(theta + 50.0)
    assert not np.allclose(dmp.rollout(t=t)[0], y)
    assert np.allclose(dmp.rollout(t=t, weights=theta)[0], y)


# ---------------------------------------------------------------------- orientation


def test_quaternion_dmp_unit_norm_and_reproduction() -> None:
    t, q = orientation_demo()
    dmp = QuaternionDmp(20).fit(t, q)
    Q, om, omd = dmp.rollout(t=t)
    assert Q.shape == (N_SAMPLES, 4) and om.shape == omd.shape == (N_SAMPLES, 3)
    assert np.abs(np.linalg.norm(Q, axis=1) - 1.0).max() < 1e-9
    assert np.degrees(quat_angle(Q, q)).max() < 2.0  # measured 0.5 deg
    # A rotated goal is reached; a slower execution stays unit and keeps the shape.
    goal = quat_mul(quat_exp(np.array([0.0, 0.0, 0.2])), q[-1])
    Q2, _, _ = dmp.rollout(t=t, goal=goal)
    assert np.degrees(quat_angle(Q2[-1], goal)) < 0.5
    Q3, _, _ = dmp.rollout(dt=t[1] - t[0], T=2 * DURATION)
    assert np.abs(np.linalg.norm(Q3, axis=1) - 1.0).max() < 1e-9
    assert np.degrees(quat_angle(Q3[::2], Q)).max() < 0.1
    # Sign flips in the demo (q and -q are the same rotation) change nothing.
    qf = q.copy()
    qf[::3] *= -1.0
    Q4, _, _ = QuaternionDmp(20).fit(t, qf).rollout(t=t)
    assert np.degrees(quat_angle(Q4, Q)).max() < 1e-6


def _array_quaternion_rollout(dmp: QuaternionDmp, t: np.ndarray, W: np.ndarray, g):
    """The rollout loop on (4,) arrays with quat_error / quat_exp / quat_mul (how
    QuaternionDmp.rollout computed it before its loop moved to Python floats)."""
    a, b, tau, m = dmp.alpha, dmp.beta, dmp.tau_, dmp.substeps
    rel = t - t[0]
    q = dmp.q0_ / np.linalg.norm(dmp.q0_)
    g = g / np.linalg.norm(g)
    frac = np.arange(m) / m
    sub_t = rel[:-1, None] + np.diff(rel)[:, None] * frac[None, :]
    all_t = np.append(sub_t.ravel(), rel[-1])
    F_all = dmp.basis.features(dmp.basis.phase(all_t, tau)) @ W
    F, f_end, n = F_all[:-1].reshape(len(t) - 1, m, 3), F_all[-1], len(t)
    Q, Om, Omd, eta = np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.zeros(3)
    for k in range(n):
        Q[k], Om[k] = q, eta / tau
        f = F[k, 0] if k < n - 1 else f_end
        Omd[k] = (a * (b * quat_error(g, q) - eta) + f) / tau / tau
        if k == n - 1:
            break
        h = (rel[k + 1] - rel[k]) / m
        for jj in range(m):
            eta = eta + h * ((a * (b * quat_error(g, q) - eta) + F[k, jj]) / tau)
            q = quat_mul(quat_exp(h / (2.0 * tau) * eta), q)
            q = q / np.linalg.norm(q)
    return Q, Om, Omd


def test_quaternion_rollout_equals_the_array_formulas_bit_for_bit() -> None:
    t, q = orientation_demo()
    dmp = QuaternionDmp(12).fit(t, q)
    rng = np.random.default_rng(3)
    for W, g in [
        (dmp.get_params(), dmp.goal_),
        (dmp.get_params() + rng.normal(0, 40, (12, 3)), -dmp.goal_),
        (np.zeros((12, 3)), dmp.q0_),  # at rest on the goal: zero error
    ]:
        got = dmp.rollout(t=t, weights=W, goal=g)
        want = _array_quaternion_rollout(dmp, t, W, g)
        for x, y in zip(got, want, strict=True):
            np.testing.assert_array_equal(x, y)


def test_pose_dmp_parametrisations() -> None:
    t, y = curved_path()
    _, q = orientation_demo()
    poses = np.hstack([y, q])
    for orientation, n_dims in (("quaternion", 6), ("components", 7)):
        dmp = PoseDmp(10, orientation=orientation).fit(t, poses)
        assert dmp.n_dims == n_dims
        theta = dmp.get_params()
        assert theta.shape == dmp.weights_.shape == (10, n_dims)
        P, V, A = dmp.rollout(t=t)
        assert P.shape == (N_SAMPLES, 7) and V.shape == A.shape == (N_SAMPLES, 6)
        assert np.abs(np.linalg.norm(P[:, 3:], axis=1) - 1.0).max() < 1e-9
        assert rmse(P[:, :3], y) < 5e-3
        assert np.degrees(quat_angle(P[:, 3:], q)).max() < 2.0
        perturbed = theta + np.random.default_rng(0).normal(0.0, 5.0, theta.shape)
        dmp.set_params(perturbed)
        np.testing.assert_array_equal(dmp.get_params(), perturbed)
        P2, _, _ = dmp.rollout(t=t)
        assert np.abs(np.linalg.norm(P2[:, 3:], axis=1) - 1.0).max() < 1e-9
        assert rmse(P2[:, :3], y) > 1e-4
    demos = [(t, poses), (t, poses + np.r_[0.01, 0, 0, 0, 0, 0, 0])]
    assert demo_params(demos, 10).shape == (2, 10, 6)


# ---------------------------------------------------------------------- keyframes

KEY_POS = np.array(
    [
        [0.45, 0.00, 0.35],
        [0.50, 0.00, 0.25],
        [0.50, 0.00, 0.15],
        [0.50, 0.05, 0.20],
        [0.45, 0.10, 0.30],
        [0.40, 0.10, 0.40],
    ]
)
KEY_ROT = np.array(
    [
        [0, 0, 0],
        [0, 0, 0.2],
        [0, 0.3, 0.2],
        [0, 0.5, 0.3],
        [0.2, 0.6, 0.3],
        [0.2, 0.6, 0.5],
    ]
)


def keyframe_demos(n: int = 5, seed: int = 0):
    rng = np.random.default_rng(seed)
    q_down = np.array([0.0, 1.0, 0.0, 0.0])
    demos, times = [], []
    for i in range(n):
        P = KEY_POS + rng.normal(0.0, 0.005, KEY_POS.shape)
        Q = quat_mul(
            quat_exp((KEY_ROT + rng.normal(0.0, 0.02, KEY_ROT.shape)) / 2), q_down
        )
        if i == 2:
            Q[3] *= -1.0  # same rotation, other hemisphere
        demos.append(np.hstack([P, Q]))
        times.append(np.cumsum(np.r_[0.0, rng.uniform(0.8, 1.2, len(P) - 1)]))
    return demos, times


def test_keyframe_most_likely_trajectory() -> None:
    demos, times = keyframe_demos()
    model = KeyframeActionModel(seed=0).fit(demos, times)
    assert model.n_states_ == 6
    traj = model.generate("most_likely", dt=0.01)
    np.testing.assert_array_equal(traj.states, np.arange(6))
    mean_pos = np.mean([d[:, :3] for d in demos], axis=0)
    # The trajectory passes within 1 mm of each mean keyframe position, at its time.
    for k, tk in enumerate(traj.keyframe_times):
        i = int(np.argmin(np.abs(traj.t - tk)))
        assert np.linalg.norm(traj.poses[i, :3] - mean_pos[k]) < 1e-3
    ref = demos[0][:, 3:]
    assert np.degrees(quat_angle(traj.keyframes[:, 3:], ref)).max() < 3.0
    assert np.abs(np.linalg.norm(traj.poses[:, 3:], axis=1) - 1.0).max() < 1e-9
    # Timed by the mean durations (~1 s per segment, demo mean within 10 %).
    mean_total = np.mean([t[-1] for t in times])
    assert traj.t[-1] == pytest.approx(mean_total, rel=0.1)
    # Smooth: no jumps between samples.
    assert np.linalg.norm(np.diff(traj.poses[:, :3], axis=0), axis=1).max() < 5e-3


def test_keyframe_dwell_rests_at_every_keyframe() -> None:
    # dwell > 0: the path comes to rest at each keyframe after the first, holds it
    # for the dwell, and keyframe_times are the ends of the holds.
    demos, times = keyframe_demos()
    model = KeyframeActionModel(seed=0).fit(demos, times)
    plain = model.generate("most_likely", dt=0.01)
    held = model.generate("most_likely", dt=0.01, dwell=0.4)
    k = len(plain.keyframe_times)
    np.testing.assert_allclose(held.keyframe_times[0], 0.0)
    np.testing.assert_allclose(
        held.keyframe_times, plain.keyframe_times + 0.4 * np.arange(k), atol=1e-12
    )
    np.testing.assert_allclose(held.t[-1], plain.t[-1] + 0.4 * (k - 1), atol=1e-9)
    for j in range(1, k):
        end = held.keyframe_times[j]
        hold = (held.t >= end - 0.4 + 1e-6) & (held.t <= end)
        assert hold.sum() >= 38
        np.testing.assert_allclose(
            held.poses[hold],
            np.repeat(held.keyframes[j : j + 1], hold.sum(), 0),
            atol=1e-9,
        )
    # No overshoot between keyframes (PCHIP keeps each axis between its ends).
    for j in range(k - 1):
        seg = (held.t >= held.keyframe_times[j]) & (
            held.t <= held.keyframe_times[j + 1] - 0.4
        )
        lo = np.minimum(held.keyframes[j, :3], held.keyframes[j + 1, :3]) - 1e-9
        hi = np.maximum(held.keyframes[j, :3], held.keyframes[j + 1, :3]) + 1e-9
        assert np.all((held.poses[seg, :3] >= lo) & (held.poses[seg, :3] <= hi))
    assert np.abs(np.linalg.norm(held.poses[:, 3:], axis=1) - 1.0).max() < 1e-9
    with pytest.raises(ValueError, match="dwell"):
        model.generate("most_likely", dwell=-0.1)


def test_keyframe_sampling_is_seeded_and_params() -> None:
    demos, times = keyframe_demos()
    model = KeyframeActionModel(seed=0).fit(demos, times)
    a = model.generate("sample", rng=1)
    b = model.generate("sample", rng=1)
    c = model.generate("sample", rng=2)
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.array_equal(a.poses, c.poses)
    for tr in (a, c):
        assert np.abs(np.linalg.norm(tr.poses[:, 3:], axis=1) - 1.0).max() < 1e-9
        # Samples stay close to the demos (emission std ~5 mm).
        assert np.linalg.norm(tr.keyframes[:, :3] - KEY_POS, axis=1).max() < 0.03
    theta = model.get_params()
    assert theta.shape == (6, 7)
    new = theta.copy()
    new[:, 3:] *= 2.0  # unnormalised quaternions get renormalised
    new[2, :3] += [0.0, 0.0, 0.05]
    model.set_params(new)
    np.testing.assert_allclose(np.linalg.norm(model.get_params()[:, 3:], axis=1), 1.0)
    traj = model.generate("most_likely")
    i = int(np.argmin(np.abs(traj.t - traj.keyframe_times[2])))
    assert traj.poses[i, 2] == pytest.approx(theta[2, 2] + 0.05, abs=1e-3)
    assert model.exploration_covariances().shape == (6, 7, 7)


def test_keyframe_model_with_a_missing_keyframe() -> None:
    demos, times = keyframe_demos(n=5, seed=1)
    demos[4] = np.delete(demos[4], 3, axis=0)  # one demo skipped keyframe 3
    times[4] = np.delete(times[4], 3)
    model = KeyframeActionModel(n_states=6, seed=0).fit(demos, times)
    traj = model.generate("most_likely")
    assert traj.states[0] == 0 and traj.states[-1] == 5
    assert np.all(np.diff(traj.states) > 0)  # left-to-right order kept
    assert np.abs(np.linalg.norm(traj.poses[:, 3:], axis=1) - 1.0).max() < 1e-9
