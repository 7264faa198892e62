"""Tests of the goal HMM, its threshold, monitor and online forward filter."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM
from scipy.stats import multivariate_normal

from lfd_drake.learning.goal_model import (
    ForwardFilter,
    GoalHMM,
    best_threshold,
    hmm_n_parameters,
    optimal_threshold_accuracy,
    threshold_accuracy,
)

# --------------------------------------------------------------------------- helpers


def known_hmm(n_states: int = 3, d: int = 2, seed: int = 0) -> GaussianHMM:
    """A well-separated, sticky ergodic HMM with diag covariances."""
    hmm = GaussianHMM(n_components=n_states, covariance_type="diag", random_state=seed)
    hmm.startprob_ = np.full(n_states, 1.0 / n_states)
    trans = np.full((n_states, n_states), 0.1 / (n_states - 1))
    np.fill_diagonal(trans, 0.9)
    hmm.transmat_ = trans
    angles = 2 * np.pi * np.arange(n_states) / n_states
    means = np.zeros((n_states, d))
    means[:, 0], means[:, 1] = 6 * np.cos(angles), 6 * np.sin(angles)
    hmm.means_ = means
    hmm.covars_ = np.full((n_states, d), 0.3)
    return hmm


def sample_sequences(hmm: GaussianHMM, n: int, length: int, seed: int):
    rng = np.random.default_rng(seed)
    return [
        hmm.sample(length, random_state=int(rng.integers(1 << 30)))[0] for _ in range(n)
    ]


def progress_latents(n: int, seed: int, t_range=(15, 26), noise: float = 0.15):
    """Latents moving monotonically from A = (0, 0) to B = (4, 4) (with a bend)."""
    rng = np.random.default_rng(seed)
    seqs = []
    for _ in range(n):
        k = int(rng.integers(*t_range))
        s = np.linspace(0.0, 1.0, k)
        z = np.stack([4 * s, 4 * s**2], axis=1) + noise * rng.normal(size=(k, 2))
        seqs.append(z)
    return seqs


def brute_force_loglik(hmm, z: np.ndarray, skip: frozenset[int] = frozenset()) -> float:
    """log sum over every state path of p(path, z) (frames in ``skip`` unobserved)."""
    n = hmm.n_components
    covs = hmm.covars_
    emis = np.array(
        [
            [multivariate_normal(hmm.means_[s], covs[s]).pdf(z[t]) for s in range(n)]
            for t in range(len(z))
        ]
    )
    total = 0.0
    for path in itertools.product(range(n), repeat=len(z)):
        p = hmm.startprob_[path[0]]
        for t in range(1, len(z)):
            p *= hmm.transmat_[path[t - 1], path[t]]
        for t in range(len(z)):
            if t not in skip:
                p *= emis[t, path[t]]
        total += p
    return float(np.log(total))


def forward_loglik(hmm, z: np.ndarray) -> float:
    """log p(z) by the scaled forward recursion, by hand from the HMM's parameters
    (diagonal Gaussian emissions written out; nothing of hmmlearn's scoring)."""
    means = np.asarray(hmm.means_)
    var = np.array([np.diag(c) for c in hmm.covars_])  # (n, d, d) -> (n, d)
    diff = z[:, None, :] - means[None, :, :]  # (T, n, d)
    log_b = -0.5 * (
        np.sum(diff**2 / var, axis=2) + np.sum(np.log(2 * np.pi * var), axis=1)
    )
    alpha = np.asarray(hmm.startprob_, dtype=float)
    A = np.asarray(hmm.transmat_, dtype=float)
    total = 0.0
    for t in range(len(z)):
        if t > 0:
            alpha = alpha @ A
        shift = log_b[t].max()
        alpha = alpha * np.exp(log_b[t] - shift)
        c = alpha.sum()
        total += np.log(c) + shift
        alpha = alpha / c
    return float(total)


@pytest.fixture(scope="module")
def progress_model() -> GoalHMM:
    return GoalHMM(candidates=(3, 4, 5, 6), seed=0).fit(progress_latents(10, seed=1))


# --------------------------------------------------------------------------- likelihood


def test_score_of_a_known_model_is_the_sum_over_state_paths() -> None:
    hmm = known_hmm(3)
    z = sample_sequences(hmm, 1, 5, seed=3)[0]
    goal = GoalHMM(candidates=(3,), n_init=1).fit(sample_sequences(hmm, 4, 20, seed=4))
    # Score a known model exactly: put its parameters into the fitted GoalHMM.
    goal.hmm_.startprob_ = hmm.startprob_
    goal.hmm_.transmat_ = hmm.transmat_
    goal.hmm_.means_ = hmm.means_
    goal.hmm_.covars_ = np.array([np.diag(c) for c in hmm.covars_])
    want = brute_force_loglik(hmm, z)
    assert goal.score(z) == pytest.approx(want, rel=1e-10)
    # The hand-written forward recursion is the brute force too (checks the helper).
    assert forward_loglik(hmm, z) == pytest.approx(want, rel=1e-10)


def test_fitted_score_matches_brute_force(progress_model: GoalHMM) -> None:
    """The fitted model scores by the forward algorithm: every state path summed
    on a short prefix, the hand-written recursion on the whole sequence."""
    z = progress_latents(1, seed=50)[0]
    hmm = progress_model.hmm_
    assert progress_model.score(z[:5]) == pytest.approx(
        brute_force_loglik(hmm, z[:5]), rel=1e-9
    )
    assert progress_model.score(z) == pytest.approx(forward_loglik(hmm, z), rel=1e-9)
    assert isinstance(progress_model.hmm_, GaussianHMM)
    # Variance floor held through EM.
    assert np.all(progress_model.hmm_._covars_ >= progress_model.covar_floor_ * 0.999)


def test_forward_filter_matches_batch_score(progress_model: GoalHMM) -> None:
    z = progress_latents(1, seed=51)[0]
    filt = progress_model.forward_filter()
    for t in range(z.shape[0]):
        belief, ll = filt.update(z[t])
        assert belief.sum() == pytest.approx(1.0, abs=1e-12)
        if t in (0, 4, z.shape[0] - 1):
            # Filtered belief at t = smoothed posterior of the prefix at its last frame.
            post = progress_model.predict_proba(z[: t + 1])[-1]
            np.testing.assert_allclose(belief, post, atol=1e-8)
            assert ll == pytest.approx(progress_model.score(z[: t + 1]), abs=1e-8)
    assert abs(ll - progress_model.score(z)) < 1e-8
    assert filt.normalized_log_likelihood == pytest.approx(ll / z.shape[0])
    filt.reset()
    assert filt.log_likelihood == 0.0 and filt.n_observed == 0
    np.testing.assert_allclose(filt.belief, progress_model.hmm_.startprob_)


def test_forward_filter_skip_marginalises_missing_frame() -> None:
    hmm = known_hmm(3)
    z = sample_sequences(hmm, 1, 4, seed=7)[0]
    filt = ForwardFilter(hmm)
    filt.update(z[0])
    b1 = filt.belief.copy()
    ll_before = filt.log_likelihood
    belief, ll = filt.skip()
    assert ll == ll_before  # adds nothing to the log-likelihood
    np.testing.assert_allclose(belief, b1 @ hmm.transmat_, atol=1e-12)
    filt.update(z[2])
    _, ll = filt.update(z[3])
    assert filt.n_observed == 3 and filt.n_steps == 4
    assert ll == pytest.approx(
        brute_force_loglik(hmm, z, skip=frozenset({1})), rel=1e-10
    )
    # A skip before any observation: the first frame's state prior is pi.
    filt.reset()
    filt.skip()
    _, ll = filt.update(z[1])
    assert ll == pytest.approx(brute_force_loglik(hmm, z[:2], skip=frozenset({0})))


# --------------------------------------------------------------------------- AIC


def test_n_parameters() -> None:
    # 3 states, 2 dims: 2 start + 6 transition + 6 means + 6 variances.
    assert hmm_n_parameters(3, 2) == 20
    assert hmm_n_parameters(5, 8) == 4 + 20 + 40 + 40


@pytest.mark.parametrize("true_n", [3, 4])
def test_aic_picks_true_state_count(true_n: int) -> None:
    hmm = known_hmm(true_n, seed=true_n)
    seqs = sample_sequences(hmm, 15, 30, seed=10 + true_n)
    goal = GoalHMM(candidates=(2, 3, 4, 5, 6), seed=1).fit(seqs)
    assert goal.n_states_ == true_n
    assert sorted(goal.aic_) == [2, 3, 4, 5, 6]
    X, lengths = np.concatenate(seqs), [len(s) for s in seqs]
    # Our AIC equals hmmlearn's for the chosen model.
    assert goal.aic_[true_n] == pytest.approx(goal.hmm_.aic(X, lengths), rel=1e-9)
    assert goal.aic_[true_n] < min(v for k, v in goal.aic_.items() if k != true_n)


def test_candidates_too_large_for_data_are_skipped() -> None:
    seqs = [np.random.default_rng(0).normal(size=(6, 2))]  # 12 scalars
    goal = GoalHMM(candidates=(2, 3, 5), n_init=1).fit(seqs)
    assert goal.skipped_candidates_ == [3, 5]  # p(3, 2) = 20 > 12
    assert goal.n_states_ == 2
    with pytest.warns(RuntimeWarning, match="using 1 states"):
        g = GoalHMM(candidates=(4,), n_init=1).fit([np.zeros((3, 2)) + [[0], [1], [2]]])
    assert g.n_states_ == 1


def test_state_seen_only_at_last_frames_becomes_absorbing() -> None:
    # A state only ever occupied by the last frame has no observed outgoing
    # transition; hmmlearn leaves a zero transmat row (and then refuses to score).
    rng = np.random.default_rng(3)
    seqs = []
    for _ in range(6):
        z = np.concatenate(
            [np.zeros((5, 2)), np.full((5, 2), 5.0), [[10.0, -10.0]]]
        ) + 0.1 * rng.normal(size=(11, 2))
        seqs.append(z)
    g = GoalHMM(candidates=(3,), n_init=1, seed=0).fit(seqs)
    np.testing.assert_allclose(g.hmm_.transmat_.sum(axis=1), 1.0)
    end = int(np.argmin(np.linalg.norm(g.hmm_.means_ - [10, -10], axis=1)))
    assert g.hmm_.transmat_[end, end] == 1.0
    assert g.terminal_states_ == {end}
    assert g.monitor(seqs[0]).success and not g.monitor(seqs[0][::-1]).success


def test_fast_posteriors_equal_hmmlearns() -> None:
    # FlooredGaussianHMM normalises the posteriors in numpy instead of scipy's
    # logsumexp (for speed): the same numbers, including -inf entries and the
    # single-state case, and the same fitted model.
    from lfd_drake.learning.goal_model import FlooredGaussianHMM

    rng = np.random.default_rng(5)
    for n_states in (1, 3, 7):
        model = FlooredGaussianHMM(n_components=n_states)
        fwd = rng.normal(scale=30.0, size=(40, n_states)) - 500.0
        bwd = rng.normal(scale=30.0, size=(40, n_states))
        if n_states > 1:
            fwd[3, 0] = -np.inf  # a state that cannot be reached at frame 3
        ours = model._compute_posteriors_log(fwd.copy(), bwd.copy())
        ref = GaussianHMM._compute_posteriors_log(model, fwd.copy(), bwd.copy())
        np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(ours.sum(axis=1), 1.0)
    seqs = sample_sequences(known_hmm(3), n=6, length=30, seed=2)
    X, lengths = np.concatenate(seqs), [len(s) for s in seqs]
    kw = dict(n_components=3, covariance_type="diag", random_state=0, n_iter=30)
    fast = FlooredGaussianHMM(**kw).fit(X, lengths)

    class Reference(FlooredGaussianHMM):
        _compute_posteriors_log = GaussianHMM._compute_posteriors_log

    ref = Reference(**kw).fit(X, lengths)
    np.testing.assert_allclose(fast.means_, ref.means_, rtol=1e-10)
    np.testing.assert_allclose(fast.transmat_, ref.transmat_, rtol=1e-10, atol=1e-14)
    assert fast.score(X, lengths) == pytest.approx(ref.score(X, lengths), rel=1e-12)


def test_scaled_fit_equals_log_space_fit() -> None:
    # GoalHMM runs Baum-Welch with hmmlearn's scaled passes (faster) and scores in
    # log space: the model is hmmlearn's log-space fit to rounding.
    from lfd_drake.learning.goal_model import FlooredGaussianHMM

    seqs = sample_sequences(known_hmm(3), n=6, length=30, seed=4)
    goal = GoalHMM(candidates=(3,), n_init=1, seed=0).fit(seqs)
    assert goal.hmm_.implementation == "log"
    X, lengths = np.concatenate(seqs), [len(s) for s in seqs]
    ref = FlooredGaussianHMM(
        n_components=3,
        covariance_type="diag",
        min_covar=goal.covar_floor_,
        covars_prior=0.0,
        n_iter=100,
        tol=1e-3,
        random_state=3,
        implementation="log",
    ).fit(X, lengths)
    np.testing.assert_allclose(goal.hmm_.means_, ref.means_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(goal.hmm_.transmat_, ref.transmat_, atol=1e-12)
    assert goal.log_likelihoods_[3] == pytest.approx(ref.score(X, lengths), rel=1e-12)
    # Reversed sequences score in log space without underflow.
    assert np.all(np.isfinite(goal.reversed_scores_))


@pytest.mark.parametrize("implementation", ["scaling", "log"])
def test_batched_emissions_fit_is_bit_identical(
    implementation: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The E-step computes the emission rows of all sequences at once: the fitted
    # parameters and every log-likelihood equal the per-sequence E-step's exactly,
    # on many short sequences of different lengths (keyframe demos) and a GoalHMM
    # fit over its candidates and restarts.
    from lfd_drake.learning.goal_model import FlooredGaussianHMM

    rng = np.random.default_rng(11)
    seqs = []
    for _ in range(25):
        n = int(rng.integers(3, 12))
        seqs.append(np.linspace(0, 1, n)[:, None] * [2.0, -1.0, 0.5, 3.0])
        seqs[-1] = seqs[-1] + 0.2 * rng.normal(size=seqs[-1].shape)
    X, lengths = np.concatenate(seqs), [len(s) for s in seqs]

    class PerSequence(FlooredGaussianHMM):
        batch_emissions = False

    # Count hmmlearn's emission computations by the number of frames they see.
    sizes: list[int] = []
    emissions = GaussianHMM._compute_log_likelihood

    def counted(self: GaussianHMM, x: np.ndarray) -> np.ndarray:
        sizes.append(len(x))
        return emissions(self, x)

    monkeypatch.setattr(GaussianHMM, "_compute_log_likelihood", counted)
    kw = dict(n_components=4, covariance_type="diag", min_covar=1e-2)
    kw.update(random_state=1, n_iter=40, tol=0.0, implementation=implementation)
    fast = FlooredGaussianHMM(**kw).fit(X, lengths)
    assert sizes == [len(X)] * 40  # one call per E-step, over all frames
    sizes.clear()
    ref = PerSequence(**kw).fit(X, lengths)
    assert sizes == lengths * 40
    assert fast.monitor_.iter == ref.monitor_.iter == 40
    assert list(fast.monitor_.history) == list(ref.monitor_.history)
    for name in ("startprob_", "transmat_", "means_", "covars_"):
        assert np.array_equal(getattr(fast, name), getattr(ref, name)), name
    assert fast.score(X, lengths) == ref.score(X, lengths)

    # The same through GoalHMM (candidates, restarts, threshold).
    goals = []
    for batched in (True, False):
        monkeypatch.setattr(FlooredGaussianHMM, "batch_emissions", batched)
        goals.append(GoalHMM(seed=3).fit(seqs))
    a, b = goals
    assert a.n_states_ == b.n_states_ and a.aic_ == b.aic_
    assert a.threshold_ == b.threshold_
    assert np.array_equal(a.train_scores_, b.train_scores_)
    assert np.array_equal(a.hmm_.means_, b.hmm_.means_)


# --------------------------------------------------------------------------- threshold


def test_best_threshold_hand_case() -> None:
    # Sorted: -5n -4n -3p -2.5n -2p -1p. Midpoints -4.5, -3.5, -2.75, -2.25, -1.5
    # give 4/6, 5/6, 4/6, 5/6, 4/6; of the two best, -3.5 lies in the wider gap (1.0).
    pos, neg = [-1.0, -2.0, -3.0], [-5.0, -4.0, -2.5]
    thr, acc = best_threshold(pos, neg)
    assert thr == -3.5 and acc == pytest.approx(5 / 6)
    assert threshold_accuracy(-2.25, pos, neg) == pytest.approx(5 / 6)
    assert threshold_accuracy(-2.75, pos, neg) == pytest.approx(4 / 6)
    # Separable: the midpoint between max negative and min positive.
    assert best_threshold([1.0, 2.0, 3.0], [-1.0, 0.0]) == (0.5, 1.0)
    # Equal widest gaps: the lowest.
    assert best_threshold([1.0, 3.0], [0.0, 2.0]) == (0.5, 0.75)
    assert best_threshold([1.0], [1.0]) == (1.0, 0.5)
    with pytest.raises(ValueError):
        best_threshold([], [1.0])


def test_optimal_threshold_accuracy() -> None:
    assert optimal_threshold_accuracy([3.0, 1.0], [2.0, 0.0]) == 0.75
    # The negative at 2 fails the terminal check, so threshold 1 separates all.
    assert (
        optimal_threshold_accuracy([3.0, 1.0], [2.0, 0.0], neg_valid=[False, True]) == 1
    )
    # A positive that failed the terminal check is wrong whatever the threshold.
    assert (
        optimal_threshold_accuracy([5.0, 4.0], [0.0], pos_valid=[True, False]) == 2 / 3
    )
    # Everything rejected (threshold +inf) is best when negatives score highest.
    assert optimal_threshold_accuracy([0.0], [1.0, 2.0]) == 2 / 3


# --------------------------------------------------------------------------- monitor


def test_monitor_accepts_forward_and_rejects_reversed(progress_model: GoalHMM) -> None:
    g = progress_model
    assert g.threshold_accuracy_ == 1.0
    assert np.all(g.train_scores_ > g.threshold_)
    assert np.all(g.reversed_scores_ < g.threshold_)
    # The terminal state is the one whose mean is at B = (4, 4).
    b_state = int(np.argmin(np.linalg.norm(g.hmm_.means_ - [4, 4], axis=1)))
    a_state = int(np.argmin(np.linalg.norm(g.hmm_.means_ - [0, 0], axis=1)))
    assert b_state in g.terminal_states_ and a_state not in g.terminal_states_

    held_out = progress_latents(5, seed=99)
    for z in held_out:
        res = g.monitor(z)
        assert res.success and res.reason == "ok", res
        assert res.log_likelihood == pytest.approx(forward_loglik(g.hmm_, z))
        assert res.normalized_log_likelihood == pytest.approx(
            res.log_likelihood / len(z)
        )
        rev = g.monitor(z[::-1])
        assert not rev.success
        assert rev.reason.startswith(f"final state {rev.final_state} not terminal")

    # Twice as long as any training demo: per-frame normalisation still accepts it.
    long = progress_latents(1, seed=100, t_range=(50, 51))[0]
    assert g.monitor(long).success

    # Ends at B but wanders wildly on the way: terminal, yet far too unlikely.
    rng = np.random.default_rng(5)
    base = progress_latents(1, seed=101)[0]
    wild = base + rng.normal(scale=3.0, size=base.shape)
    wild[-3:] = [4.0, 4.0]
    res = g.monitor(wild)
    assert not res.success and res.terminal_ok and not res.above_threshold
    assert res.reason == "log-likelihood below threshold"

    ev = g.evaluate(held_out, [z[::-1] for z in held_out])
    assert ev["accuracy"] == 1.0 and ev["optimal_accuracy"] == 1.0 and ev["n"] == 10
    assert ev["positive_accuracy"] == ev["negative_accuracy"] == 1.0
    assert ev["positive_not_terminal"] == ev["positive_below_threshold"] == 0.0
    assert ev["negative_not_terminal"] == 1.0  # reversed: they end where A is

    # Why each verdict: 5 accepted positives + the wild one (above the terminal
    # check, below the threshold) against 5 reversals and the wild one.
    ev = g.evaluate([*held_out, wild], [*(z[::-1] for z in held_out), wild])
    assert ev["accuracy"] == pytest.approx(11 / 12)
    assert ev["positive_accuracy"] == pytest.approx(5 / 6)
    assert ev["positive_below_threshold"] == pytest.approx(1 / 6)
    assert ev["positive_not_terminal"] == 0.0
    assert ev["negative_accuracy"] == 1.0
    assert ev["negative_not_terminal"] == pytest.approx(5 / 6)
    assert ev["negative_below_threshold"] >= 1 / 6  # the wild one at least
    assert set(g.evaluate(held_out, [])) == {
        "accuracy",
        "optimal_accuracy",
        "n",
        "positive_accuracy",
        "positive_not_terminal",
        "positive_below_threshold",
    }  # no negatives: no negative_* fields


def test_raw_likelihood_option() -> None:
    """``normalize_by_length=False`` thresholds log L itself, the default log L / T;
    both against the hand-written forward recursion."""
    seqs = progress_latents(10, seed=1)
    raw = GoalHMM(candidates=(4,), normalize_by_length=False, seed=0).fit(seqs)
    norm = GoalHMM(candidates=(4,), seed=0).fit(seqs)
    for z in (seqs[0], seqs[3][::-1]):
        ll_raw, ll_norm = forward_loglik(raw.hmm_, z), forward_loglik(norm.hmm_, z)
        assert raw.threshold_score(z) == pytest.approx(ll_raw, rel=1e-9)
        assert raw.monitor(z).score == pytest.approx(ll_raw, rel=1e-9)
        assert raw.monitor(z).above_threshold == (ll_raw >= raw.threshold_)
        assert norm.threshold_score(z) == pytest.approx(ll_norm / len(z), rel=1e-9)
        assert norm.monitor(z).score == pytest.approx(ll_norm / len(z), rel=1e-9)
        assert norm.monitor(z).above_threshold == (ll_norm / len(z) >= norm.threshold_)
    # The threshold is set on the scores it is compared with.
    np.testing.assert_allclose(
        raw.train_scores_, [forward_loglik(raw.hmm_, z) for z in seqs], rtol=1e-9
    )
    np.testing.assert_allclose(
        norm.train_scores_,
        [forward_loglik(norm.hmm_, z) / len(z) for z in seqs],
        rtol=1e-9,
    )


def test_save_load_roundtrip(tmp_path, progress_model: GoalHMM) -> None:
    path = tmp_path / "goal.pkl"
    progress_model.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["goal.pkl"]
    loaded = GoalHMM.load(path)
    z = progress_latents(1, seed=77)[0]
    assert loaded.monitor(z) == progress_model.monitor(z)
    assert loaded.terminal_states_ == progress_model.terminal_states_
    assert loaded.threshold_ == progress_model.threshold_
    (tmp_path / "junk.pkl").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.pkl"):
        GoalHMM.load(tmp_path / "junk.pkl")


def test_thesis_model_latents_feed_the_monitor() -> None:
    """End to end: ThesisModel latents -> GoalHMM; reversed demos are rejected."""
    import torch

    from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    w = rng.normal(size=(2, 32))

    def demo(k: int):
        s = np.linspace(0.0, 1.0, k)
        lat = np.stack([s, np.sin(np.pi * s)], axis=1)
        x = np.tanh(lat @ w) + 0.05 * rng.normal(size=(k, 32))
        a = np.concatenate([np.stack([s, s, s], 1), np.tile([1, 0, 0, 0], (k, 1))], 1)
        return x, a

    train = [demo(int(k)) for k in rng.integers(8, 14, size=10)]
    test = [demo(int(k)) for k in rng.integers(8, 14, size=4)]
    rep = ThesisModel(ThesisModelConfig.for_mode("keyframe", epochs=80, seed=0))
    rep.fit(train)
    goal = GoalHMM(candidates=(3, 4, 5), seed=0).fit(rep.transform_demos(train))
    z_test = rep.transform_demos(test)
    ev = goal.evaluate(z_test, [z[::-1] for z in z_test])
    assert ev["accuracy"] >= 0.75
    assert not any(goal.monitor(z[::-1]).success for z in z_test)
