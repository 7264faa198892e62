"""The lid probe: how much of the lid angle PCA finds in a feature kind."""

from __future__ import annotations

import numpy as np
import pytest

from lfd_drake.data.lid_probe import format_lid_probe, lid_probe


def test_features_ruled_by_the_lid_put_it_in_the_first_component():
    rng = np.random.default_rng(0)
    lid = rng.uniform(0.0, 1.6, 300)
    w = rng.normal(size=128)
    X = np.outer(lid, w) + 0.05 * rng.normal(size=(300, 128))
    r = lid_probe(X, lid)
    assert r["frames"] == 300
    assert r["pc1_variance_share"] > 0.9
    assert r["pc1_lid_abs_r"] > 0.99 and r["pca8_lid_r2"] > 0.99


def test_features_that_hide_the_lid_in_a_small_direction():
    rng = np.random.default_rng(1)
    lid = rng.uniform(0.0, 1.6, 400)
    X = rng.normal(size=(400, 32)) * np.r_[np.full(31, 3.0), 0.0]
    X[:, -1] = 0.01 * lid  # the lid is in the features, but in their 32nd direction
    r = lid_probe(X, lid)
    assert r["pc1_variance_share"] < 0.1
    assert r["pc1_lid_abs_r"] < 0.2 and r["pca8_lid_r2"] < 0.1
    table = format_lid_probe(
        {"set": "box1_open_keyframe", "label": "positive", "demos": 4, "x": r}
    )
    assert "box1_open_keyframe (4 positive demos)" in table and "\nx " in table


def test_too_few_frames_is_a_clear_error():
    with pytest.raises(ValueError, match="more than 8 frames"):
        lid_probe(np.zeros((5, 16)), np.zeros(5))
