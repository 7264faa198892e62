"""PCAE pretraining (``lfd-drake pretrain-pcae``), run tiny: a few clouds rendered
through the real station and perception, two epochs; then resumed."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lfd_drake.cli import main
from lfd_drake.learning.pcae import PcaeFeatures
from lfd_drake.perception.systems import LoadPcae
from lfd_drake.sim.scripted import OBJECT_GEOMETRY

pytestmark = pytest.mark.slow

PER_OBJECT, SYNTHETIC = 3, 4


def _pretrain(out, epochs: int) -> int:
    return main(
        [
            "pretrain-pcae",
            "--out",
            str(out),
            "--per-object",
            str(PER_OBJECT),
            "--synthetic",
            str(SYNTHETIC),
            "--epochs",
            str(epochs),
            "--batch-size",
            "4",
            "--threads",
            "1",
            "--seed",
            "0",
        ]
    )


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("pcae")
    assert _pretrain(out, epochs=2) == 0
    return out, json.loads((out / "report.json").read_text())


def test_pretraining_writes_corpus_weights_report_and_plot(pretrained):
    out, report = pretrained
    with np.load(out / "corpus.npz") as f:
        clouds, kinds, angles = f["clouds"], f["kinds"], f["lid_angles"]
    n = 2 * PER_OBJECT + SYNTHETIC
    assert clouds.shape == (n, 2048, 3) and np.all(np.isfinite(clouds))
    assert (
        list(kinds[: 2 * PER_OBJECT]) == ["box1"] * PER_OBJECT + ["box2"] * PER_OBJECT
    )
    assert all(str(k).startswith("synthetic_") for k in kinds[2 * PER_OBJECT :])
    for name in ("box1", "box2"):
        a = angles[kinds == name]
        assert np.all((a >= 0) & (a <= OBJECT_GEOMETRY[name].max_angle))
    # Clouds in the perceived object frame: about the box's size, not the room's.
    real = clouds[: 2 * PER_OBJECT]
    assert np.all(np.abs(real).max(axis=(1, 2)) < 0.5)

    assert report["clouds"] == n and report["rendered_clouds"] == 2 * PER_OBJECT
    assert report["epochs"] == 2 and report["resumed"] is False
    train, val = report["train_chamfer"], report["val_chamfer"]
    assert len(train) == len(val) == 2
    assert all(np.isfinite(x) and x > 0 for x in train + val)
    assert train[1] < train[0]  # it learns
    assert np.isfinite(report["lid_angle_probe_r2"])
    assert (out / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # The encoder file is what runs online: it encodes like the full model.
    full = PcaeFeatures().load(out / "pcae_full.npz")
    encoder = LoadPcae(out / "pcae_encoder.npz")
    assert encoder.code_dim == 128
    codes = encoder.transform(clouds[:2])
    assert codes.shape == (2, 128) and np.all(np.isfinite(codes))
    np.testing.assert_allclose(codes, full.transform(clouds[:2]), atol=1e-6)


def test_rerun_reuses_the_corpus_and_resumes_training(pretrained, tmp_path, capsys):
    first, report0 = pretrained
    out = tmp_path / "pcae"
    out.mkdir()
    (out / "pcae_full.npz").write_bytes((first / "pcae_full.npz").read_bytes())
    # A corpus one cloud short of what the settings would render: a re-run uses it.
    with np.load(first / "corpus.npz") as f:
        np.savez_compressed(out / "corpus.npz", **{k: f[k][:-1] for k in f.files})
    corpus = (out / "corpus.npz").read_bytes()
    weights = (out / "pcae_full.npz").read_bytes()
    capsys.readouterr()
    assert _pretrain(out, epochs=1) == 0
    printed = capsys.readouterr().out
    assert "reusing" in printed and "resuming from" in printed
    # Nothing rendered again; the weights trained further.
    assert (out / "corpus.npz").read_bytes() == corpus
    assert (out / "pcae_full.npz").read_bytes() != weights
    report = json.loads((out / "report.json").read_text())
    assert report["resumed"] is True and report["epochs"] == 1
    assert report["clouds"] == 2 * PER_OBJECT + SYNTHETIC - 1
    assert len(report["train_chamfer"]) == 1
    # It went on from the trained weights: its epoch is better than the first
    # run's first epoch from random ones.
    assert report["train_chamfer"][0] < report0["train_chamfer"][0]
