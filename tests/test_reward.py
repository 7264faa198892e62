"""MRP values, forward beliefs and POMRP returns (lfd_drake.learning.reward)."""

from __future__ import annotations

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM

from lfd_drake.learning.reward import (
    MrpValues,
    OnlineBeliefFilter,
    emission_log_likelihood,
    episode_return,
    exact_mrp_values,
    forward_beliefs,
    jerk_reward,
    step_rewards,
    terminal_states_from_demos,
    total_jerk,
    total_reward,
)


def left_to_right(n_states: int, stay: float = 0.7) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((n_states, n_states))
    for i in range(n_states - 1):
        A[i, i], A[i, i + 1] = stay, 1.0 - stay
    A[-1, -1] = 1.0
    pi = np.zeros(n_states)
    pi[0] = 1.0
    return A, pi


def phase_demos(n_demos: int, seed: int) -> list[np.ndarray]:
    """2-D features walking through 4 well-separated phases, 40-60 frames."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    demos = []
    for _ in range(n_demos):
        T = int(rng.integers(40, 61))
        phase = np.minimum((np.arange(T) * 4) // T, 3)
        demos.append(centres[phase] + 0.2 * rng.standard_normal((T, 2)))
    return demos


@pytest.fixture(scope="module")
def goal_hmm() -> tuple[GaussianHMM, list[np.ndarray]]:
    demos = phase_demos(5, seed=0)
    hmm = GaussianHMM(n_components=4, covariance_type="diag", n_iter=50, random_state=0)
    hmm.fit(np.concatenate(demos), [len(d) for d in demos])
    return hmm, demos


# ------------------------------------------------------------------------ MRP values


def test_left_to_right_values_increase_to_terminal_state() -> None:
    A, pi = left_to_right(5)
    mrp = MrpValues(n_sequences=50, sequence_length=40, n_runs=3, seed=0)
    V = mrp.fit(A, pi, terminal_states=[4]).values_
    assert V.shape == (5,)
    assert V[4] == 1.0 and V.min() == 0.0
    assert np.all((V >= 0.0) & (V <= 1.0))
    assert np.all(np.diff(V) > 0.05)  # strictly increasing toward the terminal state
    assert mrp.visited_.all()
    # All states visited: equals the closed form (I - gamma A)^-1 r, min-max scaled.
    np.testing.assert_allclose(V, exact_mrp_values(A, [4], 0.9), atol=1e-8)
    # Raw values: terminal absorbing state is worth 1 / (1 - gamma) = 10.
    np.testing.assert_allclose(mrp.raw_values_[4], 10.0, atol=1e-8)
    # Closed form for the chain: V(s) = gamma (1-p) / (1 - gamma p) V(s+1).
    ratio = 0.9 * 0.3 / (1 - 0.9 * 0.7)
    np.testing.assert_allclose(mrp.raw_values_[3], ratio * 10.0, atol=1e-8)


def test_fitted_hmm_terminal_states_have_highest_value(goal_hmm) -> None:
    hmm, demos = goal_hmm
    terminal = terminal_states_from_demos(hmm, demos)
    assert terminal.size >= 1
    V = MrpValues(sequence_length=60, n_sequences=50, n_runs=5, seed=1)
    V = V.fit_hmm(hmm, terminal).values_
    assert np.all((V >= 0.0) & (V <= 1.0))
    non_terminal = np.setdiff1d(np.arange(4), terminal)
    assert V[terminal].min() > V[non_terminal].max()
    # Values follow the order the demos visit the states (decoded first frames -> 0).
    order = [int(hmm.predict(demos[0])[k]) for k in (0, 15, 30, -1)]
    assert np.all(np.diff(V[order]) > 0)


def test_unvisited_state_keeps_zero_value_and_seeds_repeat() -> None:
    A, pi = left_to_right(4)
    # State 3 (terminal) is the end; add an unreachable state 4.
    A = np.pad(A, ((0, 1), (0, 1)))
    A[4, 4] = 1.0
    pi = np.append(pi, 0.0)
    a = MrpValues(n_sequences=20, sequence_length=30, n_runs=2, seed=3).fit(A, pi, [3])
    b = MrpValues(n_sequences=20, sequence_length=30, n_runs=2, seed=3).fit(A, pi, [3])
    assert not a.visited_[:, 4].any()
    assert a.raw_values_[4] == 0.0 and a.values_[4] == 0.0
    np.testing.assert_array_equal(a.values_, b.values_)
    assert np.all(a.n_sweeps_ > 10)


def test_sampled_sequences_follow_the_chain() -> None:
    A = np.array([[0.5, 0.3, 0.2], [0.1, 0.6, 0.3], [0.0, 0.25, 0.75]])
    pi = np.array([0.2, 0.8, 0.0])
    mrp = MrpValues(n_sequences=400, sequence_length=50, seed=0)
    Z = mrp.sample_states(A, pi, np.random.default_rng(0))
    assert Z.shape == (400, 50)
    assert np.mean(Z[:, 0] == 1) == pytest.approx(0.8, abs=0.05)
    counts = np.zeros((3, 3))
    np.add.at(counts, (Z[:, :-1].ravel(), Z[:, 1:].ravel()), 1)
    np.testing.assert_allclose(counts / counts.sum(axis=1, keepdims=True), A, atol=0.02)


def test_mrp_rejects_bad_inputs() -> None:
    A, pi = left_to_right(3)
    with pytest.raises(ValueError):
        MrpValues().fit(A, pi, [])
    with pytest.raises(ValueError):
        MrpValues().fit(A, pi, [5])
    with pytest.raises(ValueError):
        MrpValues(gamma=1.0)


# ------------------------------------------------------------------------ beliefs


def test_forward_beliefs_match_hmmlearn(goal_hmm) -> None:
    hmm, demos = goal_hmm
    X = phase_demos(1, seed=7)[0]
    P, ll = forward_beliefs(hmm, X, return_log_likelihood=True)
    assert P.shape == (X.shape[0], 4)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)
    # Forward log-likelihood equals hmmlearn's score (same model, same emissions).
    np.testing.assert_allclose(ll, hmm.score(X), rtol=1e-10)
    # The filtered posterior at the last frame is the smoothed one there.
    np.testing.assert_allclose(P[-1], hmm.predict_proba(X)[-1], atol=1e-8)


def test_online_return_equals_offline(goal_hmm) -> None:
    hmm, demos = goal_hmm
    V = MrpValues(sequence_length=60, n_sequences=50, n_runs=3, seed=0)
    V = V.fit_hmm(hmm, terminal_states_from_demos(hmm, demos)).values_
    X = phase_demos(1, seed=11)[0]

    offline = episode_return(forward_beliefs(hmm, X), V)

    filt = OnlineBeliefFilter(hmm)
    online = 0.0
    prefix = 0.0
    for t in range(X.shape[0]):
        online += float(filt.step(X[t]) @ V)
        # Re-filtering the prefix up to t gives the same belief at t (causal).
        prefix += float(forward_beliefs(hmm, X[: t + 1])[-1] @ V)
    np.testing.assert_allclose(online, offline, rtol=1e-12)
    np.testing.assert_allclose(prefix, offline, rtol=1e-12)
    np.testing.assert_allclose(filt.log_likelihood_, hmm.score(X), rtol=1e-10)
    # A successful demo-like execution earns a good part of the maximal return T * 1.
    assert offline > 0.3 * X.shape[0]
    # On ambiguous frames hmmlearn's smoothed posterior (it uses future frames) gives
    # a different return than the causal one.
    Xa = X + 0.8 * np.random.default_rng(2).standard_normal(X.shape)
    causal = episode_return(forward_beliefs(hmm, Xa), V)
    smoothed = episode_return(hmm.predict_proba(Xa), V)
    assert abs(smoothed - causal) > 1e-2


def test_unobserved_frames_use_transition_prediction(goal_hmm) -> None:
    hmm, _ = goal_hmm
    X = phase_demos(1, seed=5)[0].copy()
    missing = [10, 11, 30]
    X[missing] = np.nan
    P = forward_beliefs(hmm, X)
    for t in missing:
        np.testing.assert_allclose(P[t], P[t - 1] @ hmm.transmat_, atol=1e-14)
    filt = OnlineBeliefFilter(hmm)
    online = np.array(
        [filt.step(None if t in missing else X[t]) for t in range(len(X))]
    )
    np.testing.assert_allclose(online, P, atol=1e-12)
    # Same via the observed mask on clean data.
    X2 = phase_demos(1, seed=5)[0]
    mask = np.ones(len(X2), dtype=bool)
    mask[missing] = False
    np.testing.assert_allclose(forward_beliefs(hmm, X2, observed=mask), P, atol=1e-14)


# ------------------------------------------------------------------------ returns


def test_step_rewards_and_return() -> None:
    V = np.array([0.0, 0.5, 1.0])
    P = np.array([[1.0, 0.0, 0.0], [0.2, 0.6, 0.2], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(step_rewards(P, V), [0.0, 0.5, 1.0])
    assert episode_return(P, V) == pytest.approx(1.5)
    assert total_reward(P, V) == pytest.approx(1.5)  # jerk term off by default
    with pytest.raises(ValueError):
        step_rewards(P[:, :2], V)


def test_jerk_term() -> None:
    T, n = 2.0, 201
    t = np.linspace(0.0, T, n)
    u = t / T
    L = 0.3
    x = (L * (10 * u**3 - 15 * u**4 + 6 * u**5))[:, None]
    # Analytic jerk of a minimum-jerk profile: L / T^3 (60 - 360 u + 360 u^2).
    uf = np.linspace(0.0, 1.0, 200_001)
    exact = np.trapezoid(np.abs(60 - 360 * uf + 360 * uf**2), uf) * L / T**2
    dt = t[1] - t[0]
    # Third differences miss the last 3 intervals (where the jerk is largest).
    assert total_jerk(x, dt) == pytest.approx(exact, rel=0.05)
    ref = total_jerk(x, dt)
    assert jerk_reward(x, dt, ref) == pytest.approx(1.0)
    noisy = x + 1e-4 * np.random.default_rng(0).standard_normal(x.shape)
    assert jerk_reward(noisy, dt, ref) < 0.1
    P = np.full((5, 2), 0.5)
    V = np.array([0.0, 1.0])
    R = total_reward(P, V, trajectory=x, dt=dt, reference_jerk=ref, jerk_weight=2.0)
    np.testing.assert_allclose(R, 2.5 + 2.0)
    with pytest.raises(ValueError):
        total_reward(P, V, jerk_weight=1.0)


def test_filter_survives_a_fall_back_to_the_start() -> None:
    """A left-to-right model that has reached its last phase and then sees the first
    phase again (the lid fell back) must not underflow to an impossible frame: the
    update works in log space and agrees with hmmlearn's log-space forward pass."""
    A, pi = left_to_right(4, stay=0.9)
    hmm = GaussianHMM(n_components=4, covariance_type="diag", init_params="")
    hmm.startprob_, hmm.transmat_ = pi, A
    hmm.means_ = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    hmm.covars_ = np.full((4, 2), 1e-3)
    centres = hmm.means_
    X = np.concatenate([np.repeat(centres, 5, axis=0), np.repeat(centres[:1], 5, 0)])
    # The old update (prior * exp(log_b - max log_b)) is all zeros at the fall-back.
    log_b = emission_log_likelihood(hmm, X[20:21])[0]
    assert np.all(np.eye(4)[3] * np.exp(log_b - log_b.max()) == 0.0)
    P, ll = forward_beliefs(hmm, X, return_log_likelihood=True)
    assert np.all(np.isfinite(P)) and np.isfinite(ll)
    np.testing.assert_allclose(ll, hmm.score(X), rtol=1e-9)
    # Stuck in the last phase: it cannot go back under the transition model.
    assert P[-1].argmax() == 3
    filt = OnlineBeliefFilter(hmm)
    for x in X:
        b = filt.step(x)
    np.testing.assert_allclose(b, P[-1], atol=1e-12)


def test_ranking_auc_counts_pairs_and_ties():
    from lfd_drake.learning.reward import ranking_auc

    # successes 3, 2 against failures 1, 2: three pairs above, one tie.
    assert ranking_auc([1, 0, 1, 0], [3.0, 1.0, 2.0, 2.0]) == 0.875
    assert ranking_auc([0, 1], [2.0, 1.0]) == 0.0
    assert ranking_auc([1, 1], [1.0, 2.0]) is None
