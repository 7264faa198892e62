"""PCAE pretraining (``lfd-drake pretrain-pcae``), run tiny: a few clouds rendered
through the real station and perception, two epochs; then resumed. The generic
corpus (``--corpus generic``): its sources, a mesh rendered, a tiny run, the shipped
variants by name."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from lfd_drake.cli import main
from lfd_drake.learning.pcae import PcaeFeatures
from lfd_drake.perception.shapes import primitive_cloud
from lfd_drake.perception.systems import DEFAULT_PCAE_WEIGHTS, PCAE_VARIANTS, LoadPcae
from lfd_drake.sim.scripted import OBJECT_GEOMETRY
from lfd_drake.tools import generic_corpus
from lfd_drake.tools.generic_corpus import (
    NAMED_MESHES,
    PRIMITIVE_MESH_KINDS,
    SIZE_RANGE,
    SYNTHETIC_KINDS,
    TASK_OBJECTS,
    GenericSources,
    MeshSource,
    RenderMeshClouds,
    pybullet_data_dir,
)
from lfd_drake.tools.pretrain import PROBE_SEED

pytestmark = pytest.mark.slow

PER_OBJECT, SYNTHETIC = 3, 4


def _pretrain(out, epochs: int) -> int:
    return main(
        [
            "pretrain-pcae",
            "--corpus",
            "task",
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
    encoder = LoadPcae(out / "pcae_task.npz")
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


# --- The generic corpus (``--corpus generic``): no task object, no hinged lid. ---


def test_generic_corpus_sources_hold_no_task_object_and_no_lid():
    assert set(TASK_OBJECTS) == {"box1", "box2", "sqr1", "oct1", "drawer"}
    sources = GenericSources(1000, 9)
    root = pybullet_data_dir().resolve()
    files = [s for s in sources if s.path is not None]
    primitives = [s for s in sources if s.primitive is not None]
    assert len(files) == 1000 + len(NAMED_MESHES) and len(primitives) == 9
    # Every mesh file is one of pybullet's, none of the project's models.
    assert all(s.path.resolve().is_relative_to(root) for s in files)
    assert all(s.path.is_file() for s in files)
    for s in sources:
        text = f"{s.name} {s.path} {s.primitive}".lower()
        assert not any(name in text for name in TASK_OBJECTS), s
        assert "lid" not in text and "drawer" not in text, s
    # Primitives are boxes, cylinders and spheres; never lid boxes.
    assert {s.primitive for s in primitives} == set(PRIMITIVE_MESH_KINDS)
    assert (
        set(PRIMITIVE_MESH_KINDS)
        == set(SYNTHETIC_KINDS)
        == {
            "box",
            "cylinder",
            "sphere",
        }
    )


def test_missing_pybullet_is_one_line_naming_the_extra(monkeypatch):
    def missing(name):
        raise ModuleNotFoundError(f"No module named '{name}'")

    monkeypatch.setattr(generic_corpus.resources, "files", missing)
    with pytest.raises(SystemExit, match=r"\.\[pretrain\]"):
        generic_corpus.GenericSources(3)


def test_a_mesh_renders_into_a_segmented_cloud_through_the_station():
    sources = GenericSources(2, named=False) + [
        MeshSource("primitive_box", None, "box")
    ]
    r = RenderMeshClouds(sources, views=2, seed=3, n_points=1024, progress=False)
    clouds, kinds = r["clouds"], r["kinds"]
    assert r["skipped"] == 0 and r["empty_sources"] == 0
    assert clouds.shape == (6, 1024, 3) and np.all(np.isfinite(clouds))
    assert list(kinds) == [s.name for s in sources for _ in range(2)]
    extent = clouds.max(axis=1) - clouds.min(axis=1)
    # A table-top object (longest side 10-30 cm, partly seen) in its perceived
    # frame at the table: not the room, not the table, not a speck.
    assert np.all(extent.max(axis=1) > 0.04)
    assert np.all(extent <= np.sqrt(3) * SIZE_RANGE[1] * 1.35 + 0.02)
    assert np.all(np.abs(clouds[..., :2]).max(axis=1) < 0.35)
    assert np.all(clouds[..., 2].min(axis=1) > -0.03)
    # Two views of one mesh differ (pose, arm, noise).
    assert not np.allclose(clouds[0], clouds[1])


def test_generic_pretraining_tiny_run(tmp_path):
    torch.set_num_threads(1)
    args = ["pretrain-pcae", "--corpus", "generic", "--out", str(tmp_path)]
    args += ["--meshes", "2", "--views", "1", "--primitives", "3", "--synthetic", "2"]
    args += ["--probe-per-object", "6", "--epochs", "1", "--batch-size", "4"]
    assert main([*args, "--threads", "1", "--seed", "0"]) == 0
    with np.load(tmp_path / "corpus.npz") as f:
        clouds, kinds = f["clouds"], f["kinds"]
    n_rendered = 2 + len(NAMED_MESHES) + 3
    assert clouds.shape == (n_rendered + 2, 2048, 3) and np.all(np.isfinite(clouds))
    assert not any(str(k) in TASK_OBJECTS for k in kinds)
    assert [str(k).startswith("synthetic_") for k in kinds].count(True) == 2
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["corpus"] == "generic" and report["clouds"] == n_rendered + 2
    assert report["rendered_clouds"] == n_rendered and report["epochs"] == 1
    assert len(report["train_chamfer"]) == len(report["val_chamfer"]) == 1
    assert report["probe_set"] == {
        "objects": ["box1", "box2"],
        "clouds": 12,
        "seed": PROBE_SEED,
    }
    assert np.isfinite(report["lid_angle_probe_r2"])
    assert np.isfinite(report["task_weights_lid_angle_probe_r2"])
    assert "--corpus generic" in report["command"]
    encoder = LoadPcae(tmp_path / "pcae_generic.npz")
    assert encoder.transform(clouds[:1]).shape == (1, 128)
    assert not (tmp_path / "pcae_task.npz").exists()


def test_shipped_variants_load_by_name():
    # The generic (skill-agnostic) PCAE is the default, the task one selectable.
    assert PCAE_VARIANTS["generic"] == DEFAULT_PCAE_WEIGHTS
    assert DEFAULT_PCAE_WEIGHTS.name == "pcae_generic.npz"
    assert PCAE_VARIANTS["task"].name == "pcae_task.npz"
    cloud = primitive_cloud(0, "cylinder")
    generic = LoadPcae("generic")
    code = generic.transform(cloud)
    assert code.shape == (1, 128) and np.all(np.isfinite(code))
    task = LoadPcae("task")
    np.testing.assert_array_equal(code, LoadPcae().transform(cloud))
    assert not np.allclose(code, task.transform(cloud))
