"""Tests of the thesis representation model and the PCA / UMAP baselines."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lfd_drake.learning.baselines import (
    PcaRepresentation,
    UmapRepresentation,
    make_representation,
)
from lfd_drake.learning.pipeline_settings import (
    CONTRASTIVE_MARGINS as SETTINGS_CONTRASTIVE_MARGINS,
)
from lfd_drake.learning.pipeline_settings import GoalModelSettings
from lfd_drake.learning.representation import ThesisModel
from lfd_drake.learning.thesis_network import (
    ABLATIONS,
    CONTRASTIVE_MARGINS,
    ThesisModelConfig,
    ThesisNetwork,
    elman_rnn,
    pad_demos,
    shuffle_batch,
    thesis_losses,
    total_loss_terms,
)

torch.set_num_threads(1)


# --------------------------------------------------------------------------- helpers


def tiny_config(**kw) -> ThesisModelConfig:
    base = dict(
        latent_dim=2,
        encoder_hidden=3,
        decoder_hidden=3,
        rnn_hidden=3,
        alpha=4.0,
        beta=1.0,
        gamma=1.0,
        dropout=0.5,
        seed=3,
    )
    base.update(kw)
    return ThesisModelConfig(**base)


def tiny_demos(seed: int = 0, lengths=(3, 4), d: int = 4):
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=(k, d)), rng.normal(size=(k, 7))) for k in lengths]


def tiny_net(cfg: ThesisModelConfig, d: int = 4) -> ThesisNetwork:
    torch.manual_seed(cfg.seed)
    net = ThesisNetwork(d, 7, cfg).double()
    net.eval()  # no dropout: the hand computation is deterministic
    return net


def hand_losses(net: ThesisNetwork, demos, cfg: ThesisModelConfig) -> dict[str, float]:
    """Eq. 4.1 computed directly, demo by demo, with a hand-written Elman RNN."""

    def mlp(module, v):
        lin1, lin2 = module.net[0], module.net[2]
        w1, b1 = lin1.weight.detach().numpy(), lin1.bias.detach().numpy()
        w2, b2 = lin2.weight.detach().numpy(), lin2.bias.detach().numpy()
        return w2 @ np.maximum(w1 @ v + b1, 0.0) + b2

    def mse(u, v):
        return float(np.mean((u - v) ** 2))

    l1 = l2 = l3 = 0.0
    for x, a in demos:
        k = x.shape[0]
        z = np.stack([mlp(net.encoder, x[t]) for t in range(k)])
        if net.nsp is not None:
            rnn = net.nsp.rnn
            w_ih = rnn.weight_ih_l0.detach().numpy()
            w_hh = rnn.weight_hh_l0.detach().numpy()
            b_ih = rnn.bias_ih_l0.detach().numpy()
            b_hh = rnn.bias_hh_l0.detach().numpy()
            w_o = net.nsp.out.weight.detach().numpy()
            b_o = net.nsp.out.bias.detach().numpy()
            h = np.zeros(w_hh.shape[0])
            for t in range(k - 1):
                inp = np.concatenate([z[t], a[t], a[t + 1]]) if cfg.use_action else z[t]
                h = np.tanh(w_ih @ inp + b_ih + w_hh @ h + b_hh)
                z_hat = w_o @ h + b_o
                l1 += mse(z[t + 1], z_hat)
                if net.decoder is not None:
                    l2 += mse(x[t + 1], mlp(net.decoder, z_hat))
        if net.decoder is not None:
            for t in range(k - 1):
                l3 += mse(x[t], mlp(net.decoder, z[t]))
    n = len(demos)
    l1, l2, l3 = l1 / n, l2 / n, l3 / n
    if net.nsp is None:
        total = cfg.gamma * l3
    elif net.decoder is None:
        total = cfg.alpha * l1
    else:
        total = cfg.alpha * l1 + cfg.beta * l2 + cfg.gamma * l3
    return {"L1": l1, "L2": l2, "L3": l3, "L_total": total}


def progress_demos(n: int, seed: int, d: int = 16, t_range=(6, 14)):
    """Synthetic demos: a 2-D progress latent s -> (s, sin(pi s)), embedded in d-D."""
    rng = np.random.default_rng(seed)
    w = np.random.default_rng(1234).normal(size=(2, d))
    demos = []
    for _ in range(n):
        k = int(rng.integers(*t_range))
        s = np.linspace(0.0, 1.0, k)
        lat = np.stack([s, np.sin(np.pi * s)], axis=1)
        x = np.tanh(lat @ w) + 0.05 * rng.normal(size=(k, d))
        a = np.concatenate(
            [
                np.stack([0.3 * s, 0.1 - 0.2 * s, 0.2 + 0.1 * s], 1),
                np.tile([1, 0, 0, 0], (k, 1)),
            ],
            axis=1,
        )
        demos.append((x, a))
    return demos


# --------------------------------------------------------------------------- losses


@pytest.mark.parametrize("ablation", ["normal", "no_nsp", "no_decoder", "no_action"])
@torch.no_grad()
def test_loss_terms_match_hand_computation(ablation: str) -> None:
    cfg = tiny_config(**ABLATIONS[ablation])
    net = tiny_net(cfg)
    demos = tiny_demos()
    batch = pad_demos(demos, dtype=torch.float64)
    got = total_loss_terms(net, batch, cfg)
    want = hand_losses(net, demos, cfg)
    for key in ("L1", "L2", "L3", "L_total"):
        assert float(got[key]) == pytest.approx(want[key], rel=1e-10, abs=1e-12), key
    if ablation == "normal":
        assert want["L1"] > 0 and want["L2"] > 0 and want["L3"] > 0
    if ablation == "no_nsp":
        assert float(got["L1"]) == 0.0 and float(got["L2"]) == 0.0
    if ablation == "no_decoder":
        assert float(got["L2"]) == 0.0 and float(got["L3"]) == 0.0


def test_l1_target_gradient_reaches_encoder_unless_detached() -> None:
    demos = tiny_demos()
    grads = {}
    for detach in (False, True):
        cfg = tiny_config(detach_l1_target=detach, use_decoder=False)
        net = tiny_net(cfg)
        total_loss_terms(net, pad_demos(demos, dtype=torch.float64), cfg)[
            "L1"
        ].backward()
        grads[detach] = net.encoder.net[0].weight.grad.clone()
    # Both paths (z_t through the NSP, and the target z_{t+1}) feed the encoder.
    assert grads[True].abs().sum() > 0
    assert not torch.allclose(grads[False], grads[True])


@torch.no_grad()
def test_padding_does_not_change_losses() -> None:
    # The 3-frame demo alone gives the same per-demo sum as inside the padded batch.
    cfg = tiny_config()
    net = tiny_net(cfg)
    demos = tiny_demos()
    both = total_loss_terms(net, pad_demos(demos, dtype=torch.float64), cfg)
    each = [
        total_loss_terms(net, pad_demos([d], dtype=torch.float64), cfg) for d in demos
    ]
    for key in ("L1", "L2", "L3"):
        assert float(both[key]) == pytest.approx(
            0.5 * (float(each[0][key]) + float(each[1][key])), rel=1e-12
        )


def test_shuffle_permutes_frames_within_demos() -> None:
    demos = tiny_demos(lengths=(3, 6))
    batch = pad_demos(demos, dtype=torch.float64)
    sh = shuffle_batch(batch, torch.Generator().manual_seed(0))
    sh2 = shuffle_batch(batch, torch.Generator().manual_seed(0))
    assert torch.equal(sh.x, sh2.x)
    for i, (x, a) in enumerate(demos):
        k = x.shape[0]
        xs, as_ = sh.x[i, :k].numpy(), sh.a[i, :k].numpy()
        # Each shuffled frame is an original frame, x and a moved together.
        idx = [int(np.argmin(np.abs(x - row).sum(1))) for row in xs]
        assert sorted(idx) == list(range(k))
        np.testing.assert_array_equal(xs, x[idx])
        np.testing.assert_array_equal(as_, a[idx])
        assert torch.all(sh.x[i, k:] == 0)
    assert not torch.equal(sh.x[1, :6], batch.x[1, :6])


@torch.no_grad()
def test_contrastive_hinge() -> None:
    cfg = tiny_config()
    net = tiny_net(cfg)
    demos = tiny_demos()
    batch = pad_demos(demos, dtype=torch.float64)
    shuffled = pad_demos(
        [(x[::-1].copy(), a[::-1].copy()) for x, a in demos], torch.float64
    )
    l_shuf = float(total_loss_terms(net, shuffled, cfg)["L_total"])
    hand_shuf = hand_losses(net, [(x[::-1], a[::-1]) for x, a in demos], cfg)["L_total"]
    assert l_shuf == pytest.approx(hand_shuf, rel=1e-10)
    l_total = float(total_loss_terms(net, batch, cfg)["L_total"])

    # The literal hinge of eq. 4.2 (absolute margin).
    # Shuffled loss above the margin: hinge inactive.
    cfg_lo = tiny_config(contrastive_margin="literal", margin=0.5 * l_shuf)
    out = thesis_losses(net, batch, cfg_lo, shuffled=shuffled)
    assert float(out["L_C"]) == 0.0
    assert float(out["L_final"]) == pytest.approx(l_total, rel=1e-12)
    # Below the margin: L_C = margin - L_total(B_shuffled).
    cfg_hi = tiny_config(contrastive_margin="literal", margin=2.0 * l_shuf)
    out = thesis_losses(net, batch, cfg_hi, shuffled=shuffled)
    assert float(out["L_total_shuffled"]) == pytest.approx(l_shuf, rel=1e-12)
    assert float(out["L_C"]) == pytest.approx(l_shuf, rel=1e-10)  # 2 L - L
    assert float(out["L_C_active"]) == 1.0
    assert float(out["L_final"]) == pytest.approx(l_total + l_shuf, rel=1e-10)
    # Off: no contrastive term at all.
    out = thesis_losses(net, batch, tiny_config(margin=1e9, contrastive=False))
    assert float(out["L_C"]) == 0.0 and float(out["L_C_active"]) == 0.0


def test_relative_hinge_margin_is_the_ordered_loss_without_its_gradient() -> None:
    cfg = tiny_config(dropout=0.0)
    assert cfg.contrastive_margin == "relative" and cfg.relative_margin == 1.0
    net = tiny_net(cfg)
    demos = tiny_demos()
    batch = pad_demos(demos, dtype=torch.float64)
    shuffled = pad_demos(
        [(x[::-1].copy(), a[::-1].copy()) for x, a in demos], torch.float64
    )
    with torch.no_grad():
        l_total = float(total_loss_terms(net, batch, cfg)["L_total"])
        l_shuf = float(total_loss_terms(net, shuffled, cfg)["L_total"])
    # m below / above the ratio of the shuffled to the ordered loss.
    for m in (0.5 * l_shuf / l_total, 2.0 * l_shuf / l_total):
        out = thesis_losses(
            net, batch, tiny_config(relative_margin=m), shuffled=shuffled
        )
        want = max(0.0, m * l_total - l_shuf)
        assert float(out["L_C"].detach()) == pytest.approx(want, rel=1e-10, abs=1e-12)
        assert float(out["L_C_active"]) == float(want > 0)
    # Active: L_C's gradient is -grad L_total(B_shuffled) (the margin is constant).
    cfg_hi = tiny_config(relative_margin=2.0 * l_shuf / l_total)
    params = list(net.parameters())
    out = thesis_losses(net, batch, cfg_hi, shuffled=shuffled)
    g_c = torch.autograd.grad(out["L_C"], params, allow_unused=True)
    g_s = torch.autograd.grad(
        total_loss_terms(net, shuffled, cfg_hi)["L_total"], params, allow_unused=True
    )
    for gc, gs in zip(g_c, g_s, strict=True):
        if gs is None:
            assert gc is None or torch.all(gc == 0)
        else:
            torch.testing.assert_close(gc, -gs)


@torch.no_grad()
def test_default_shuffle_is_seeded() -> None:
    cfg = tiny_config(contrastive_margin="literal", margin=1e6)
    net = tiny_net(cfg)
    batch = pad_demos(tiny_demos(lengths=(5, 7)), dtype=torch.float64)
    a = thesis_losses(net, batch, cfg, generator=torch.Generator().manual_seed(7))
    b = thesis_losses(net, batch, cfg, generator=torch.Generator().manual_seed(7))
    c = thesis_losses(net, batch, cfg, generator=torch.Generator().manual_seed(8))
    assert float(a["L_C"]) == float(b["L_C"])
    assert float(a["L_C"]) != float(c["L_C"])


def test_config_modes_and_ablations() -> None:
    kf = ThesisModelConfig.for_mode("keyframe")
    ct = ThesisModelConfig.for_mode("continuous", epochs=7)
    assert (kf.alpha, kf.contrastive, kf.margin, kf.dropout) == (4.0, True, 0.01, 0.5)
    assert (kf.contrastive_margin, kf.relative_margin) == ("relative", 1.0)
    assert (ct.alpha, ct.contrastive, ct.epochs) == (1.0, False, 7)
    assert (kf.lr, kf.weight_decay, kf.epochs, kf.beta, kf.gamma) == (
        1e-3,
        1e-5,
        400,
        1,
        1,
    )
    nd = ThesisModelConfig.for_ablation("no_decoder_no_contrastive")
    assert not nd.use_decoder and not nd.contrastive
    with pytest.raises(ValueError, match="mode"):
        ThesisModelConfig.for_mode("dense")
    with pytest.raises(ValueError, match="ablation"):
        ThesisModelConfig.for_ablation("no_everything")
    with pytest.raises(ValueError, match="no loss"):
        ThesisModelConfig(use_nsp=False, use_decoder=False)


def test_contrastive_margin_validation_and_legacy_files() -> None:
    with pytest.raises(ValueError, match="contrastive_margin"):
        ThesisModelConfig(contrastive_margin="absolute")
    with pytest.raises(ValueError, match="contrastive_margin"):
        ThesisModelConfig.for_mode("keyframe", contrastive_margin="")
    with pytest.raises(ValueError, match="contrastive_margin"):
        ThesisModel(ThesisModelConfig(), contrastive_margin="Relative")
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="relative_margin"):
            ThesisModelConfig(relative_margin=bad)
    with pytest.raises(ValueError, match="contrastive_margin"):
        GoalModelSettings(contrastive_margin="absolute")
    assert CONTRASTIVE_MARGINS == SETTINGS_CONTRASTIVE_MARGINS
    assert (
        GoalModelSettings().contrastive_margin == ThesisModelConfig().contrastive_margin
    )
    # A config stored before the option existed was trained with the literal hinge.
    stored = json.loads(ThesisModelConfig().to_json())
    del stored["contrastive_margin"], stored["relative_margin"]
    assert ThesisModelConfig.from_dict(stored).contrastive_margin == "literal"
    assert (
        ThesisModelConfig.from_dict(json.loads(ThesisModelConfig().to_json()))
        == ThesisModelConfig()
    )


def _order_free_demos() -> list:
    """Frames of i.i.d. noise: the shuffled order is as predictable as the true one,
    and after standardization a shuffled batch costs far more than 0.01."""
    rng = np.random.default_rng(0)
    return [(rng.normal(size=(5, 8)), rng.normal(size=(5, 7))) for _ in range(6)]


def test_contrastive_active_fraction_literal_vs_relative() -> None:
    demos = _order_free_demos()
    kw = dict(epochs=10, seed=1, latent_dim=2)
    lit = ThesisModel(
        ThesisModelConfig.for_mode("keyframe", contrastive_margin="literal", **kw)
    ).fit(demos)
    assert lit.losses(demos)["L_total_shuffled"] > 100 * lit.config.margin
    assert [t["L_C_active"] for t in lit.history_terms_] == [0.0] * 10
    assert lit.contrastive_active_fraction_ == 0.0
    rel = ThesisModel(ThesisModelConfig.for_mode("keyframe", **kw)).fit(demos)
    fractions = [t["L_C_active"] for t in rel.history_terms_]
    assert len(fractions) == 10 and all(0.0 <= f <= 1.0 for f in fractions)
    assert rel.contrastive_active_fraction_ == pytest.approx(np.mean(fractions))
    assert rel.contrastive_active_fraction_ > 0.0


# L_final per epoch of ThesisModelConfig.for_mode("continuous", epochs=6, seed=2)
# on progress_demos(4, seed=1, t_range=(8, 12)), computed by the code before the
# contrastive margin option existed (torch float32, one thread).
_CONTINUOUS_HISTORY = [
    16.33041763305664,
    15.996831893920898,
    15.897956848144531,
    15.692895889282227,
    15.449258804321289,
    15.373976707458496,
]


@pytest.mark.parametrize("margin", CONTRASTIVE_MARGINS)
def test_continuous_fit_does_not_depend_on_the_contrastive_margin(margin) -> None:
    demos = progress_demos(4, seed=1, t_range=(8, 12))
    cfg = ThesisModelConfig.for_mode(
        "continuous", epochs=6, seed=2, contrastive_margin=margin
    )
    m = ThesisModel(cfg).fit(demos)
    assert m.history_ == pytest.approx(_CONTINUOUS_HISTORY, rel=1e-5)
    assert all(t["L_C"] == 0.0 and t["L_C_active"] == 0.0 for t in m.history_terms_)
    assert m.contrastive_active_fraction_ is None
    # Exactly the fit with the contrastive term switched off in the other variant.
    other = "literal" if margin == "relative" else "relative"
    ref = ThesisModel(
        ThesisModelConfig.for_mode(
            "continuous", epochs=6, seed=2, contrastive_margin=other
        )
    ).fit(demos)
    assert m.history_ == ref.history_
    np.testing.assert_array_equal(m.transform(demos[0][0]), ref.transform(demos[0][0]))


# --------------------------------------------------------------------------- training


@pytest.mark.parametrize("with_h0", [False, True])
def test_elman_rnn_matches_nn_rnn_values_and_gradients(with_h0: bool) -> None:
    # The NSP's recurrence with its hand-written backward against torch's nn.RNN.
    torch.manual_seed(0)
    rnn = torch.nn.RNN(6, 5, batch_first=True).double()
    x = torch.randn(3, 9, 6, dtype=torch.float64, requires_grad=True)
    h0 = torch.randn(1, 3, 5, dtype=torch.float64, requires_grad=True)
    weights = torch.randn(3, 9, 5, dtype=torch.float64)
    inputs = [x, *rnn.parameters()] + ([h0] if with_h0 else [])
    results = []
    for run in (rnn, lambda v, h: elman_rnn(rnn, v, h)):
        out, h_n = run(x, h0 if with_h0 else None)
        loss = (out * weights).sum() + (h_n**2).sum()
        results.append((out, h_n, torch.autograd.grad(loss, inputs)))
    (out_ref, h_ref, g_ref), (out, h_n, grads) = results
    # The same layout as nn.RNN's output (dropout draws its mask in memory order).
    assert out.shape == out_ref.shape and out.stride() == out_ref.stride()
    torch.testing.assert_close(out, out_ref, rtol=0, atol=1e-12)
    torch.testing.assert_close(h_n, h_ref, rtol=0, atol=1e-12)
    for got, want in zip(grads, g_ref, strict=True):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-12)
    with torch.no_grad():  # no gradient needed: nn.RNN itself
        torch.testing.assert_close(elman_rnn(rnn, x)[0], rnn(x)[0], rtol=0, atol=0)
    with pytest.raises(ValueError, match="batch-first tanh"):
        elman_rnn(torch.nn.RNN(6, 5), x)


@pytest.mark.parametrize(
    ("mode", "overrides", "history", "active", "z_last"),
    [
        (
            "continuous",
            {},
            [47.294645, 42.508378, 35.402458],
            None,
            [-0.745722, -0.647443, -0.352409, -1.062522]
            + [-0.335661, -0.38605, 0.414734, 0.546332],
        ),
        (
            # An absolute margin above the shuffled loss: L_C acts in 3/4 of
            # the batches.
            "keyframe",
            {"contrastive_margin": "literal", "margin": 120.0},
            [112.598269, 101.215538, 76.19753],
            0.75,
            [-1.351738, -0.76022, 0.152327, -1.491019]
            + [-1.45703, -0.83272, -0.687711, 1.377503],
        ),
    ],
)
def test_fit_matches_values_recorded_before_the_speed_work(
    mode: str, overrides: dict, history: list, active, z_last: list
) -> None:
    # Values recorded with the training code before it was made faster (autograd
    # through nn.RNN, two decoder passes, per-tensor Adam): the faster code
    # computes the same fit up to float rounding.
    demos = progress_demos(6, seed=11, t_range=(20, 40))
    cfg = ThesisModelConfig.for_mode(mode, epochs=12, seed=7, batch_size=2, **overrides)
    m = ThesisModel(cfg).fit(demos)
    np.testing.assert_allclose(m.history_[::4], history, rtol=1e-5)
    assert m.contrastive_active_fraction_ == active
    np.testing.assert_allclose(m.transform(demos[0][0])[-1], z_last, atol=1e-4)


def test_training_reduces_loss_and_is_deterministic() -> None:
    demos = progress_demos(8, seed=0)
    cfg = ThesisModelConfig.for_mode("keyframe", epochs=60, seed=5)
    rng_before = torch.get_rng_state()
    m1 = ThesisModel(cfg).fit(demos)
    assert torch.equal(rng_before, torch.get_rng_state())  # global RNG untouched
    assert len(m1.history_) == 60
    assert m1.history_[-1] < 0.5 * m1.history_[0]
    m2 = ThesisModel(cfg).fit(demos)
    x_test = progress_demos(2, seed=9)[0][0]
    z1, z2 = m1.transform(x_test), m2.transform(x_test)
    assert z1.shape == (x_test.shape[0], 8) and z1.dtype == np.float64
    np.testing.assert_array_equal(z1, z2)
    m3 = ThesisModel(cfg, seed=6).fit(demos)
    assert not np.allclose(z1, m3.transform(x_test))
    # Standardization statistics come from the training frames.
    frames = np.concatenate([x for x, _ in demos])
    np.testing.assert_allclose(m1.x_mean_, frames.mean(0))
    np.testing.assert_allclose(m1.x_std_, frames.std(0))
    zs = m1.transform_demos(demos)
    assert [z.shape[0] for z in zs] == [x.shape[0] for x, _ in demos]


def test_continuous_mode_trains() -> None:
    demos = progress_demos(6, seed=1, t_range=(20, 30))
    m = ThesisModel(ThesisModelConfig.for_mode("continuous", epochs=40, seed=0)).fit(
        demos
    )
    assert m.history_[-1] < 0.5 * m.history_[0]
    assert all(t["L_C"] == 0.0 for t in m.history_terms_)


def test_select_fn_keeps_best_epoch_and_validation_history() -> None:
    demos = progress_demos(6, seed=2)
    probe = demos[0][0]
    scores = iter([0.1, 0.9, 0.3, 0.2, 0.5])
    seen: list[np.ndarray] = []

    def select(model: ThesisModel) -> float:
        assert not model.network_.training
        seen.append(model.transform(probe))
        return next(scores)

    cfg = ThesisModelConfig.for_mode("keyframe", epochs=50, eval_every=10)
    m = ThesisModel(cfg).fit(
        demos, validation=progress_demos(2, seed=3), select_fn=select
    )
    assert [e for e, _ in m.select_history_] == [9, 19, 29, 39, 49]
    assert m.best_epoch_ == 19 and m.best_score_ == 0.9
    np.testing.assert_array_equal(m.transform(probe), seen[1])
    assert not np.allclose(seen[1], seen[-1])
    assert [e for e, _ in m.val_history_] == [9, 19, 29, 39, 49]
    assert all(np.isfinite(v) for _, v in m.val_history_)


def test_fit_on_thesis_sized_data() -> None:
    # 20 demos of 128-D features, 100 of the 400 epochs (its speed is measured by
    # ``lfd-drake bench``, not here).
    demos = progress_demos(20, seed=4, d=128, t_range=(8, 30))
    cfg = ThesisModelConfig.for_mode("keyframe", epochs=100)
    m = ThesisModel(cfg).fit(demos)
    assert len(m.history_) == 100 and np.all(np.isfinite(m.history_))
    assert m.history_[-1] < 0.5 * m.history_[0]
    z = m.transform(demos[0][0])
    assert z.shape == (len(demos[0][0]), cfg.latent_dim) and np.all(np.isfinite(z))


# ------------------------------------------------------------------------ persistence


def test_save_load_roundtrip_and_mismatch(tmp_path) -> None:
    demos = progress_demos(5, seed=5)
    cfg = ThesisModelConfig.for_mode("keyframe", epochs=5)
    m = ThesisModel(cfg).fit(demos)
    path = tmp_path / "model.pt"
    m.save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]  # no temp left over
    loaded = ThesisModel.load(path, expected_config=cfg, input_dim=16)
    x = demos[1][0]
    np.testing.assert_array_equal(loaded.transform(x), m.transform(x))
    assert loaded.config == cfg
    np.testing.assert_array_equal(loaded.x_std_, m.x_std_)

    with pytest.raises(ValueError, match="latent_dim") as err:
        ThesisModel.load(path, expected_config=ThesisModelConfig(latent_dim=4))
    assert "model.pt" in str(err.value)
    with pytest.raises(ValueError, match="input_dim"):
        ThesisModel.load(path, input_dim=128)
    with pytest.raises(ValueError, match="use_decoder"):
        ThesisModel.load(path, expected_config=ThesisModelConfig(use_decoder=False))

    # A file whose state dict does not fit its own config.
    obj = torch.load(path, weights_only=True)
    obj["state_dict"]["encoder.net.0.weight"] = torch.zeros(5, 16)
    torch.save(obj, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="encoder.net.0.weight"):
        ThesisModel.load(tmp_path / "bad.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.pt"):
        ThesisModel.load(tmp_path / "junk.pt")


def test_from_pretrained_modules_copies_encoder_and_decoder() -> None:
    src = ThesisModel(ThesisModelConfig.for_mode("keyframe", epochs=10)).fit(
        progress_demos(5, seed=6)
    )
    new = ThesisModel.from_pretrained_modules(src, lr_scale=0.2)
    assert new.config.lr == pytest.approx(0.2 * src.config.lr)
    for name in ("encoder", "decoder"):
        a = getattr(src.network_, name).state_dict()
        b = getattr(new.network_, name).state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k])
            assert a[k].data_ptr() != b[k].data_ptr()  # a copy, not shared
    w_src = src.network_.nsp.out.weight
    assert not torch.equal(w_src, new.network_.nsp.out.weight)
    x = progress_demos(1, seed=7)[0][0]
    np.testing.assert_array_equal(new.transform(x), src.transform(x))
    # Fine-tuning on other data keeps the copied standardization.
    new.fit(progress_demos(3, seed=8, t_range=(10, 12)))
    np.testing.assert_array_equal(new.x_mean_, src.x_mean_)
    assert not np.allclose(new.transform(x), src.transform(x))
    with pytest.raises(ValueError, match="latent_dim"):
        ThesisModel.from_pretrained_modules(src, ThesisModelConfig(latent_dim=3))


# --------------------------------------------------------------------------- baselines


def test_pca_roundtrip_and_variance(tmp_path) -> None:
    demos = progress_demos(6, seed=10)
    pca = PcaRepresentation(n_components=3, seed=0).fit(demos)
    z = pca.transform(demos[0][0])
    assert z.shape == (demos[0][0].shape[0], 3)
    # Most variance of the 2-D progress manifold is in the first components.
    ratio = pca.estimator_.explained_variance_ratio_
    assert ratio[:2].sum() > 0.8
    pca.save(tmp_path / "pca.pkl")
    loaded = PcaRepresentation.load(tmp_path / "pca.pkl")
    np.testing.assert_array_equal(
        loaded.transform(demos[2][0]), pca.transform(demos[2][0])
    )
    with pytest.raises(ValueError, match="PcaRepresentation"):
        UmapRepresentation.load(tmp_path / "pca.pkl")


@pytest.fixture
def keep_torch_threads():
    """A UMAP fit starts numba's OpenMP threads, which resets the thread count
    torch shares with it (to the number of cores): restore it for later tests."""
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def test_umap_roundtrip_and_neighbor_clip(tmp_path, keep_torch_threads) -> None:
    demos = progress_demos(3, seed=11, t_range=(4, 5))  # 12 frames
    um = UmapRepresentation(n_components=2, seed=0).fit(demos)
    assert um.n_neighbors_ == 11
    test_x = progress_demos(1, seed=12)[0][0]
    z = um.transform(test_x)
    assert z.shape == (test_x.shape[0], 2) and np.all(np.isfinite(z))
    um.save(tmp_path / "umap.pkl")
    loaded = UmapRepresentation.load(tmp_path / "umap.pkl")
    np.testing.assert_array_equal(loaded.transform(test_x), um.transform(test_x))


def test_make_representation() -> None:
    ours = make_representation("ours", "continuous", latent_dim=4, epochs=3)
    assert isinstance(ours, ThesisModel)
    assert (ours.config.latent_dim, ours.config.alpha, ours.config.epochs) == (
        4,
        1.0,
        3,
    )
    assert not ours.config.contrastive
    pca = make_representation("pca", "keyframe", latent_dim=5, seed=2)
    assert isinstance(pca, PcaRepresentation) and pca.n_components == 5
    um = make_representation("UMAP", "keyframe", n_neighbors=7)
    assert isinstance(um, UmapRepresentation) and um.n_neighbors == 7
    with pytest.raises(ValueError, match="unknown representation method 'vae'"):
        make_representation("vae", "keyframe")
    with pytest.raises(ValueError, match="mode"):
        make_representation("pca", "dense")
