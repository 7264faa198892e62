"""Tests of the point cloud autoencoder and the synthetic shape corpus (no mocks)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lfd_drake.learning.pcae import (
    PcaeFeatures,
    PointCloudAutoencoder,
    chamfer_distance,
    read_header,
)
from lfd_drake.perception import shapes

torch.set_num_threads(1)

N_SMALL = 256


@pytest.fixture(scope="module")
def corpus() -> shapes.ShapeCorpus:
    return shapes.make_corpus(48, n_points=N_SMALL, seed=0)


@pytest.fixture(scope="module")
def trained(corpus) -> PcaeFeatures:
    f = PcaeFeatures(n_points=N_SMALL)
    return f.fit(corpus.clouds[:40], epochs=8, batch_size=10, seed=0, progress=False)


# ------------------------------------------------------------------- shapes
def test_corpus_shapes_and_determinism():
    c1 = shapes.make_corpus(12, n_points=300, seed=3)
    c2 = shapes.make_corpus(6, n_points=300, seed=3)
    assert c1.clouds.shape == (12, 300, 3) and c1.clouds.dtype == np.float32
    np.testing.assert_array_equal(
        c1.clouds[:6], c2.clouds
    )  # cloud i depends on (seed, i)
    assert len(c1.kinds) == 12
    assert set(c1.kinds) <= {"lid_box", *shapes.PRIMITIVE_KINDS}
    lid = np.array([k == "lid_box" for k in c1.kinds])
    assert np.all(np.isfinite(c1.lid_angles[lid])) and np.all(
        np.isnan(c1.lid_angles[~lid])
    )
    assert np.all(c1.clouds[..., 2] > -0.01)  # everything rests on the table
    assert not np.array_equal(
        c1.clouds, shapes.make_corpus(12, n_points=300, seed=4).clouds
    )


def test_lid_box_occlusion_and_lid_height():
    size = (0.20, 0.30, 0.125)
    view = (-0.5, 0.2, 1.0)  # in front, high
    closed = shapes.lid_box_cloud(0, size, 0.0, viewpoint=view, n_points=4000, noise=0)
    opened = shapes.lid_box_cloud(0, size, 2.0, viewpoint=view, n_points=4000, noise=0)

    def interior(P):  # strictly inside the cavity, below the rim
        return (np.abs(P[:, 0]) < 0.08) & (np.abs(P[:, 1]) < 0.13) & (P[:, 2] < 0.1)

    assert interior(closed).sum() == 0  # hidden by the closed lid
    assert interior(opened).sum() > 200  # floor and inner walls seen from above
    assert closed[:, 2].max() == pytest.approx(0.135, abs=1e-6)  # lid on top
    assert closed[:, 0].min() == pytest.approx(-0.135, abs=1e-3)  # front overhang
    # the open lid rises above the hinge at the back (x = +depth / 2)
    high = opened[opened[:, 2] > 0.2]
    assert len(high) > 100 and np.all(high[:, 0] > 0.05)
    # the back wall's outside faces away from the (front) camera
    assert ((opened[:, 0] > 0.1001) & (opened[:, 2] < 0.124)).sum() == 0


@pytest.mark.parametrize("kind", shapes.PRIMITIVE_KINDS)
def test_primitive_clouds(kind):
    P = shapes.primitive_cloud(1, kind, n_points=500)
    assert P.shape == (500, 3)
    assert np.isfinite(P).all()
    assert P[:, 2].min() > -0.005
    np.testing.assert_array_equal(P, shapes.primitive_cloud(1, kind, n_points=500))


# ------------------------------------------------------------------ network
def test_architecture_and_shapes():
    model = PointCloudAutoencoder(n_points=N_SMALL, code_dim=128).eval()
    convs = [m for m in model.encoder if isinstance(m, torch.nn.Conv1d)]
    assert [m.out_channels for m in convs] == [64, 128, 128, 256, 128]
    assert all(m.kernel_size == (1,) for m in convs)
    assert sum(isinstance(m, torch.nn.BatchNorm1d) for m in model.encoder) == 5
    linears = [m for m in model.decoder if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == [256, 256, N_SMALL * 3]
    assert isinstance(model.decoder[-1], torch.nn.Linear)  # linear output
    x = torch.randn(4, N_SMALL, 3) * 0.1
    recon, code = model(x)
    assert recon.shape == (4, N_SMALL, 3) and code.shape == (4, 128)
    # (B, 3, N) input gives the same codes; codes are permutation invariant
    with torch.no_grad():
        torch.testing.assert_close(model.encode(x.transpose(1, 2)), model.encode(x))
        perm = torch.randperm(N_SMALL)
        torch.testing.assert_close(model.encode(x[:, perm]), model.encode(x))
    default = PointCloudAutoencoder()
    assert default.decoder_sizes == [256, 256, 2048 * 3]
    assert default.architecture()["encoder_filters"] == [64, 128, 128, 256, 128]


def _chamfer_bruteforce(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    d = ((a[:, :, None, :] - b[:, None, :, :]) ** 2).sum(-1)
    return (d.min(dim=2).values.mean(-1) + d.min(dim=1).values.mean(-1)).mean()


def test_chamfer_zero_grows_and_matches_bruteforce():
    g = torch.Generator().manual_seed(0)
    a = torch.rand(3, 200, 3, generator=g, dtype=torch.float64)
    assert float(chamfer_distance(a, a)) == 0.0
    losses = [
        float(chamfer_distance(a, a + torch.tensor([s, 0, 0])))
        for s in (0.005, 0.02, 0.1, 0.5)
    ]
    assert all(x < y for x, y in zip(losses, losses[1:], strict=False))
    assert losses[-1] > 0.1
    # a rigid shift by s much smaller than the spacing costs 2 s^2
    assert losses[0] == pytest.approx(2 * 0.005**2, rel=0.05)
    b = torch.rand(3, 150, 3, generator=g, dtype=torch.float64)
    a1 = a.clone().requires_grad_(True)
    a2 = a.clone().requires_grad_(True)
    l1, l2 = chamfer_distance(a1, b), _chamfer_bruteforce(a2, b)
    l1.backward()
    l2.backward()
    torch.testing.assert_close(l1, l2)
    torch.testing.assert_close(a1.grad, a2.grad)
    per = chamfer_distance(a, b, reduction="none", chunk=1)
    assert per.shape == (3,)
    torch.testing.assert_close(per.mean(), l1.detach())


# ----------------------------------------------------------------- training
def test_short_training_reduces_loss(corpus, trained):
    hist = trained.loss_history_
    assert len(hist) == 8
    assert hist[-1] < 0.6 * hist[0]
    untrained = PcaeFeatures(n_points=N_SMALL)
    untrained.fit(corpus.clouds[:4], epochs=0, seed=0, progress=False)
    held_out = corpus.clouds[40:]
    assert trained.reconstruction_loss(held_out) < 0.6 * untrained.reconstruction_loss(
        held_out
    )
    recon = trained.reconstruct(held_out[:2])
    assert recon.shape == (2, N_SMALL, 3)


def test_fit_is_deterministic(corpus):
    kw = dict(epochs=2, batch_size=10, seed=7, progress=False)
    f1 = PcaeFeatures(n_points=N_SMALL).fit(corpus.clouds[:20], **kw)
    f2 = PcaeFeatures(n_points=N_SMALL).fit(corpus.clouds[:20], **kw)
    np.testing.assert_array_equal(
        f1.transform(corpus.clouds), f2.transform(corpus.clouds)
    )
    assert f1.loss_history_ == f2.loss_history_


def test_transform_shapes_and_batch_independence(corpus, trained):
    Z = trained.transform(corpus.clouds)
    assert Z.shape == (48, 128) and Z.dtype == np.float64
    np.testing.assert_allclose(
        trained.transform(corpus.clouds, batch_size=1), Z, atol=1e-5
    )
    assert trained.transform(corpus.clouds[0]).shape == (1, 128)
    with pytest.raises(ValueError, match="expects 256"):
        trained.transform(np.zeros((2, 100, 3), np.float32))


# -------------------------------------------------------------------- files
def test_save_load_round_trip(tmp_path, corpus, trained):
    full = trained.save(tmp_path / "pcae_full.npz")
    enc = trained.save(tmp_path / "pcae_task.npz", encoder_only=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "pcae_full.npz",
        "pcae_task.npz",
    ]
    assert enc.stat().st_size < 0.5 * full.stat().st_size
    header = read_header(enc)
    assert header["kind"] == "encoder" and header["n_points"] == N_SMALL
    assert header["encoder_filters"] == [64, 128, 128, 256, 128]
    assert header["decoder_sizes"] == [256, 256, 3 * N_SMALL]
    Z = trained.transform(corpus.clouds)
    f_full = PcaeFeatures(n_points=N_SMALL).load(full)
    np.testing.assert_array_equal(f_full.transform(corpus.clouds), Z)
    np.testing.assert_array_equal(
        f_full.reconstruct(corpus.clouds[:3]), trained.reconstruct(corpus.clouds[:3])
    )
    f_enc = PcaeFeatures(n_points=N_SMALL).load(enc, encoder_only=True)
    np.testing.assert_array_equal(f_enc.transform(corpus.clouds), Z)
    with pytest.raises(RuntimeError, match="decoder"):
        f_enc.reconstruct(corpus.clouds[:1])
    np.testing.assert_array_equal(
        PcaeFeatures.from_file(enc).transform(corpus.clouds), Z
    )
    # overwriting is atomic: same content again, no temporary files left over
    trained.save(enc, encoder_only=True)
    assert len(list(tmp_path.iterdir())) == 2


def test_load_mismatch_names_file_and_field(tmp_path, trained):
    path = trained.save(tmp_path / "weights.npz")
    with pytest.raises(
        ValueError, match=r"weights\.npz: n_points: file has 256, expected 512"
    ):
        PcaeFeatures(n_points=512).load(path)
    with pytest.raises(
        ValueError, match=r"weights\.npz: code_dim: file has 128, expected 64"
    ):
        PcaeFeatures(n_points=N_SMALL, code_dim=64).load(path)
    with pytest.raises(ValueError, match=r"weights\.npz: encoder_filters"):
        PcaeFeatures(n_points=N_SMALL, encoder_filters=(64, 128)).load(path)
    enc = trained.save(tmp_path / "enc.npz", encoder_only=True)
    with pytest.raises(ValueError, match=r"enc\.npz: kind"):
        PcaeFeatures(n_points=N_SMALL).load(enc)
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ValueError, match=r"bad\.npz: not a PCAE weight file"):
        PcaeFeatures(n_points=N_SMALL).load(bad)


# -------------------------------------------------------------------- probe
def test_codes_keep_lid_angle_linearly_decodable(trained):
    """No per-cloud normalisation: a linear probe on the codes finds the lid angle."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import cross_val_score

    rng = np.random.default_rng(5)
    angles = rng.uniform(0.0, 2.0, 100)
    clouds = np.stack(
        [
            shapes.lid_box_cloud(
                i,
                lid_angle=a,
                n_points=N_SMALL,
                noise=0.002,
                viewpoint=shapes.random_viewpoint(np.random.default_rng(100 + i)),
            )
            for i, a in enumerate(angles)
        ]
    )
    Z = trained.transform(clouds)
    r2 = cross_val_score(
        RidgeCV(alphas=np.logspace(-4, 3, 15)), Z, angles, cv=5, scoring="r2"
    )
    assert r2.mean() > 0.9
