"""Perceptual domain adaptation (thesis 8.3): a target-domain encoder that mimics
the source model's latents."""

import numpy as np
import pytest

from lfd_drake.learning.domain import DomainAdaptedEncoder, paired_frames
from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig


def _paired_demos(n: int, seed: int):
    """Source features (T, 12) along a smooth path, the target domain a fixed
    nonlinear 40-D view of the same frames, actions (T, 7)."""
    rng = np.random.default_rng(seed)
    W = np.random.default_rng(99).normal(size=(12, 40)) / np.sqrt(12)
    src, tgt = [], []
    for _ in range(n):
        T = int(rng.integers(6, 10))
        s = np.linspace(0, 1, T)[:, None]
        phase = rng.uniform(0, 2 * np.pi, 12)
        x = np.sin(3 * s + phase) + 0.05 * rng.normal(size=(T, 12))
        a = np.concatenate([s * np.ones((T, 3)), np.tile([1, 0, 0, 0], (T, 1))], 1)
        src.append((x, a))
        tgt.append((np.tanh(x @ W) + 0.02 * rng.normal(size=(T, 40)), a))
    return src, tgt


@pytest.fixture(scope="module")
def source_model():
    src, _ = _paired_demos(30, 0)
    cfg = ThesisModelConfig.for_mode("keyframe", epochs=30, seed=0)
    return ThesisModel(cfg).fit(src)


def test_adapted_encoder_mimics_source_latent_on_held_out_pairs(source_model):
    src, tgt = _paired_demos(30, 0)
    src_test, tgt_test = _paired_demos(6, 1)
    adapted = DomainAdaptedEncoder(source_model, epochs=300, seed=0).fit(tgt, src)
    fresh = DomainAdaptedEncoder(source_model, epochs=0, seed=0).fit(tgt, src)
    mse = adapted.latent_mse(tgt_test, src_test)
    mse_fresh = fresh.latent_mse(tgt_test, src_test)
    # The error of predicting each latent's mean.
    z_test = np.concatenate(source_model.transform_demos(src_test))
    z_var = float(np.var(z_test, axis=0).mean())
    assert adapted.history_[-1] < 0.05 * adapted.history_[0]
    # Measured: 0.0068 against 0.111 (fresh) and 0.029 (mean latent).
    assert mse < 0.1 * mse_fresh, (mse, mse_fresh)
    assert mse < 0.5 * z_var, (mse, z_var)
    # Deterministic from the seed.
    again = DomainAdaptedEncoder(source_model, epochs=300, seed=0).fit(tgt, src)
    np.testing.assert_array_equal(
        adapted.transform(tgt_test[0][0]), again.transform(tgt_test[0][0])
    )


def test_to_thesis_model_encodes_target_features_and_keeps_the_rest(source_model):
    src, tgt = _paired_demos(10, 0)
    adapted = DomainAdaptedEncoder(source_model, epochs=50, seed=1).fit(
        tgt, src, validation=_paired_demos(3, 2)[::-1]
    )
    model = adapted.to_thesis_model()
    x = tgt[0][0]
    np.testing.assert_allclose(model.transform(x), adapted.transform(x), atol=1e-6)
    assert model.input_dim_ == 40 and source_model.input_dim_ == 12
    nsp_a = model.network_.nsp.state_dict()
    for k, v in source_model.network_.nsp.state_dict().items():
        assert np.array_equal(v.numpy(), nsp_a[k].numpy())
    assert adapted.best_epoch_ is not None and adapted.val_history_


def test_pairs_must_match_frame_by_frame(source_model):
    src, tgt = _paired_demos(3, 0)
    bad = [(tgt[0][0][:-1], tgt[0][1][:-1])] + tgt[1:]
    with pytest.raises(ValueError, match="demo 0"):
        paired_frames(bad, src)
    with pytest.raises(ValueError, match="same demonstrations"):
        DomainAdaptedEncoder(source_model).fit(tgt[:2], src)
