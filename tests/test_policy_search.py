"""PI2-ES-Cov on a known task without Drake: a DMP that must pass a via-point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lfd_drake.learning.dmp import Dmp
from lfd_drake.learning.policy_search import (
    PI2ESCov,
    PI2ESCovConfig,
    covariances_from_samples,
    nearest_positive_definite,
    pibb_weights,
    rank_weights,
)

N_SAMPLES = 51
VIA_POINT = np.array([0.15, 0.10])
MID = N_SAMPLES // 2
#: Exploration standard deviation on the DMP weights (their scale is ~170).
SIGMA = 50.0
ACCEL_COST = 1e-5


class ViaPointTask:
    """A 10-basis 2-D DMP imitating a straight 0.3 m reach along x in 1 s.

    Return (maximised) = -|y(0.5 s) - via-point| - ACCEL_COST * mean |ydd|^2; the
    demo passes 10 cm from the via-point.  The y dimension has start == goal, so it
    also runs the unscaled forcing term.
    """

    def __init__(self) -> None:
        self.t = np.linspace(0.0, 1.0, N_SAMPLES)
        u = self.t
        s = 10 * u**3 - 15 * u**4 + 6 * u**5
        self.dmp = Dmp(10).fit(self.t, np.stack([0.3 * s, 0.0 * s], axis=1))

    def error(self, theta: np.ndarray) -> float:
        Y, _, _ = self.dmp.rollout(t=self.t, weights=theta)
        return float(np.linalg.norm(Y[MID] - VIA_POINT))

    def ret(self, theta: np.ndarray) -> float:
        Y, _, Ydd = self.dmp.rollout(t=self.t, weights=theta)
        accel = np.mean(np.sum(Ydd**2, axis=1))
        return -float(np.linalg.norm(Y[MID] - VIA_POINT)) - ACCEL_COST * accel


@pytest.fixture(scope="module")
def task() -> ViaPointTask:
    return ViaPointTask()


def run(
    task: ViaPointTask,
    seed: int | None,
    n_updates: int,
    config: PI2ESCovConfig | None = None,
    learner: PI2ESCov | None = None,
) -> tuple[PI2ESCov, list[float]]:
    if learner is None:
        learner = PI2ESCov(task.dmp.get_params(), SIGMA**2, config, seed=seed)
    errors = []
    for _ in range(n_updates):
        thetas = learner.ask()
        learner.tell(thetas, [task.ret(th) for th in thetas])
        errors.append(task.error(learner.mean_))
    return learner, errors


# ---------------------------------------------------------------------- pieces


def test_rank_and_pibb_weights() -> None:
    P = rank_weights(5, alpha=1.0)
    expected = np.log(6.0) - np.log(np.arange(1, 6))
    np.testing.assert_allclose(P, expected / expected.sum())
    assert P.sum() == pytest.approx(1.0) and np.all(np.diff(P) < 0)
    with pytest.raises(ValueError):
        rank_weights(5, alpha=0.5)  # CMA-ES's ln((K_e+1)/2): negative weights
    with pytest.raises(ValueError):
        PI2ESCovConfig(rank_alpha=0.5).validate()
    w = pibb_weights(np.array([1.0, 0.0, 0.5]), h=10.0)
    assert w.sum() == pytest.approx(1.0) and np.argmax(w) == 0
    assert w[1] == pytest.approx(np.exp(-10.0) * w[0])
    np.testing.assert_allclose(pibb_weights(np.ones(4)), 0.25)


def test_nearest_positive_definite_and_demo_covariances() -> None:
    A = np.array([[2.0, 0.0], [0.0, -1.0]]) + np.array([[0.0, 0.3], [0.1, 0.0]])
    B = nearest_positive_definite(A, min_eigenvalue=1e-3)
    np.testing.assert_allclose(B, B.T)
    assert np.linalg.eigvalsh(B).min() >= 1e-3 - 1e-12
    C = np.array([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(nearest_positive_definite(C, 1e-6), C, atol=1e-12)
    # Three demos in 7-D: singular sample covariance, regularised to PD.
    demos = np.random.default_rng(0).normal(size=(3, 4, 7))
    S = covariances_from_samples(demos)
    assert S.shape == (4, 7, 7)
    assert np.all(np.linalg.eigvalsh(S) > 0.0)
    raw = np.cov(demos[:, 0, :], rowvar=False)
    np.testing.assert_allclose(
        S[0], raw + 0.01 * np.trace(raw) / 7 * np.eye(7), atol=1e-7
    )
    learner = PI2ESCov.from_demonstrations(demos, seed=0)
    np.testing.assert_allclose(learner.mean_, demos.mean(axis=0))
    assert len(learner.ask()) == 6 and learner.ask()[0].shape == (4, 7)


def test_sample_reuse_keeps_old_elites() -> None:
    learner = PI2ESCov(np.zeros((2, 3)), 1.0, seed=0)
    first = learner.ask()
    learner.tell(first, np.arange(6.0))  # returns 0..5: elites are 5, 4, 3, 2, 1
    second = learner.ask()
    learner.tell(second, np.full(6, -10.0))  # all worse
    assert learner.history_[-1]["elite_returns"] == [5.0, 4.0, 3.0, 2.0, 1.0]
    # Without reuse only the current batch counts.
    fresh = PI2ESCov(np.zeros((2, 3)), 1.0, PI2ESCovConfig(reuse_samples=False), seed=0)
    fresh.tell(fresh.ask(), np.arange(6.0))
    fresh.tell(fresh.ask(), np.full(6, -10.0))
    assert fresh.history_[-1]["elite_returns"] == [-10.0] * 5
    # Higher returns win: the mean moves toward the best rollout.
    np.testing.assert_allclose(learner.best_theta_, first[5])
    with pytest.raises(ValueError):
        learner.tell(second, [np.nan] * 6)


# ---------------------------------------------------------------------- convergence


def test_converges_on_via_point_task(task: ViaPointTask) -> None:
    theta0 = task.dmp.get_params()
    assert task.error(theta0) == pytest.approx(0.10, abs=2e-3)  # demo misses by 10 cm
    for seed in (0, 1, 2):
        learner, errors = run(task, seed, n_updates=30)
        # Measured (seeds 0-2): below 1 cm after 5-6 updates, 6 / 0.2 / 0.2 mm after
        # 10 updates (60 rollouts), <= 0.04 mm after 30.
        assert errors[9] < 0.01, (seed, errors[:10])
        assert errors[-1] < 2e-3, (seed, errors[-1])
        assert learner.n_updates_ == 30 and len(learner.history_) == 30
        assert learner.history_[-1]["best_return_so_far"] > -0.01
        # Exploration shrank (but stays above the floor).
        assert learner.history_[-1]["exploration_std"] < 0.5 * SIGMA * np.sqrt(2)
        assert np.all(np.linalg.eigvalsh(learner.covariances_) > 0.0)


@pytest.mark.parametrize(
    "config",
    [
        PI2ESCovConfig(weighting="pibb"),
        PI2ESCovConfig(covariance_learning_rate=0.5),
    ],
    ids=["pibb", "lowpass"],
)
def test_variants_converge(task: ViaPointTask, config: PI2ESCovConfig) -> None:
    _, errors = run(task, seed=0, n_updates=20, config=config)
    assert errors[-1] < 1e-2


def test_same_seed_same_result(task: ViaPointTask) -> None:
    a, ea = run(task, seed=4, n_updates=5)
    b, eb = run(task, seed=4, n_updates=5)
    c, _ = run(task, seed=5, n_updates=5)
    np.testing.assert_array_equal(a.mean_, b.mean_)
    np.testing.assert_array_equal(a.covariances_, b.covariances_)
    assert ea == eb and a.history_ == b.history_
    assert not np.array_equal(a.mean_, c.mean_)


def test_state_dict_round_trip_resumes_identically(
    task: ViaPointTask, tmp_path
) -> None:
    straight, _ = run(task, seed=3, n_updates=8)

    first, _ = run(task, seed=3, n_updates=5)
    path = tmp_path / "pi2.json"
    first.save(path)
    json.loads(path.read_text())  # plain JSON
    resumed = PI2ESCov.load(path)
    np.testing.assert_array_equal(resumed.mean_, first.mean_)
    run(task, seed=None, n_updates=3, learner=resumed)

    # The in-memory dict round trip (numpy arrays) works the same way.
    other, _ = run(task, seed=3, n_updates=5)
    clone = PI2ESCov(np.zeros((1, 1)), 1.0)
    clone.load_state_dict(other.state_dict())
    run(task, seed=None, n_updates=3, learner=clone)

    for r in (resumed, clone):
        np.testing.assert_array_equal(r.mean_, straight.mean_)
        np.testing.assert_array_equal(r.covariances_, straight.covariances_)
        np.testing.assert_array_equal(r.pool_returns_, straight.pool_returns_)
        assert r.history_ == straight.history_ and r.n_updates_ == 8
