"""Pretraining the point cloud autoencoder on a corpus the project makes itself.

``lfd-drake pretrain-pcae --corpus task --out DIR`` renders the project's objects
through the real station camera and perception chain (random lid angles, object poses,
arm poses that partly occlude, depth noise on), adds synthetic primitive shapes
(:mod:`lfd_drake.perception.shapes`) so the features stay skill-agnostic, trains the
Achlioptas et al. autoencoder with the Chamfer loss, and writes:

- ``DIR/pcae_full.npz`` (encoder + decoder), ``DIR/pcae_task.npz`` (what runs
  online; ship it as ``lfd_drake/weights/pcae_task.npz``);
- ``DIR/corpus.npz`` (the clouds, reused by a re-run), ``DIR/report.json`` (losses,
  the lid-angle linear probe) and ``DIR/loss.png``.

Training resumes from ``DIR/pcae_full.npz`` if it exists (``--epochs`` more).

``--corpus generic`` (the default, as the shipped default weights) pretrains instead on
a corpus without any task object or hinged lid (:mod:`lfd_drake.tools.generic_corpus`:
meshes of ``pybullet_data`` and primitives, rendered through the same station and
perception), as the thesis's ShapeNet PCAE; it writes ``DIR/pcae_generic.npz`` (ship it
as ``lfd_drake/weights/pcae_generic.npz``) and reports the lid-angle probe on a held-out
set of box1/box2 views (``DIR/probe.npz``, seed :data:`PROBE_SEED`) for these weights
and for the shipped task weights alike.
"""

from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from tqdm import tqdm

from lfd_drake.fileio import save_figure
from lfd_drake.perception.config import (
    PoseConfigFor,
    RobotLabels,
    SegmentationConfigFor,
)
from lfd_drake.perception.geometry import resample_points
from lfd_drake.perception.pose import to_object_frame
from lfd_drake.perception.shapes import make_corpus
from lfd_drake.perception.systems import (
    LoadPcae,
    ObjectPoseEstimator,
    ObjectSegmenter,
)
from lfd_drake.resources import diagrams_dir
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.scripted import OBJECT_GEOMETRY
from lfd_drake.sim.station import GetPlant, MakeStation, ResetRobot
from lfd_drake.tools.generic_corpus import BuildGenericCorpus

#: Seed of the held-out box1/box2 probe views (box2: this + 1000); training renders
#: the task objects with ``--seed`` + 1000 i, small numbers, so never these views.
PROBE_SEED = 770_001


def RenderObjectClouds(
    scenario_file: str | Path,
    object_name: str,
    n: int,
    seed: int,
    n_points: int = 2048,
    progress: bool = True,
) -> dict:
    """Segmented object clouds in the perceived object frame, rendered in the station.

    Per sample: the object's pose drawn from a widened scenario range, the lid at
    a uniform angle in [0, max], the arm at home plus a random perturbation (so it
    sometimes occludes the box), noisy depth, the real segmentation and pose
    estimate. Samples with no observation are skipped (and counted).
    """
    scenario = LoadScenario(
        filename=scenario_file, data="cameras: {camera: {rgb: false}}"
    )
    station = MakeStation(scenario)
    context = station.CreateDefaultContext()
    plant = GetPlant(station)
    plant_context = station.GetMutableSubsystemContext(plant, context)
    sensor = station.GetSubsystemByName("camera")
    sensor_context = station.GetMutableSubsystemContext(sensor, context)
    noise = station.GetSubsystemByName("camera.depth_noise")
    segmenter = ObjectSegmenter(
        scenario.cameras["camera"],
        RobotLabels(station),
        SegmentationConfigFor(scenario, object_name),
    )
    estimator = ObjectPoseEstimator(PoseConfigFor(scenario, object_name))
    obj = next(o for o in scenario.objects if o.name == object_name)
    instance = plant.GetModelInstanceByName(object_name)
    base = plant.GetBodyByName(obj.base_body, instance)
    hinge = plant.GetJointByName(obj.outcome_joint, instance)
    max_angle = OBJECT_GEOMETRY[object_name].max_angle
    rng = np.random.default_rng(seed)
    clouds, angles, skipped = [], [], 0
    bar = tqdm(total=n, desc=f"render {object_name}", disable=not progress)
    attempts = 0
    while len(clouds) < n and attempts < 3 * n:
        attempts += 1
        x = rng.uniform(obj.x_range[0] - 0.03, obj.x_range[1] + 0.03)
        y = rng.uniform(obj.y_range[0] - 0.04, obj.y_range[1] + 0.04)
        yaw = np.radians(
            rng.uniform(obj.yaw_range_deg[0] - 10, obj.yaw_range_deg[1] + 10)
        )
        plant.SetFreeBodyPose(
            plant_context, base, RigidTransform(RollPitchYaw(0, 0, yaw), [x, y, 0])
        )
        angle = rng.uniform(0.0, max_angle)
        q = plant.GetPositions(plant_context).copy()
        q[hinge.position_start()] = angle
        plant.SetPositions(plant_context, q)
        q_arm = np.asarray(scenario.robot.home_q) + rng.normal(0, 0.25, 7)
        ResetRobot(station, context, scenario, q_arm)
        depth = sensor.depth_image_32F_output_port().Eval(sensor_context).data[:, :, 0]
        labels = sensor.label_image_output_port().Eval(sensor_context).data[:, :, 0]
        X_WC = sensor.body_pose_in_world_output_port().Eval(sensor_context)
        seg = segmenter.segment(noise.apply(depth), labels, X_WC)
        X_WO, ok = estimator.estimate(seg["points"])
        if not ok:
            skipped += 1
            continue
        P_O = to_object_frame(seg["points"], X_WO.GetAsMatrix4())
        clouds.append(resample_points(P_O, n_points, seed=int(rng.integers(1 << 31))))
        angles.append(angle)
        bar.update(1)
    bar.close()
    return {
        "clouds": np.asarray(clouds, dtype=np.float32),
        "lid_angles": np.asarray(angles),
        "skipped": skipped,
    }


def _render_objects(
    objects: tuple[str, ...], n_per_object: int, seed: int, n_points: int, progress
) -> tuple[list, list, list]:
    """Clouds, kinds and lid angles of each object (object ``i``: ``seed + 1000 i``)."""
    parts, kinds, angles = [], [], []
    for i, name in enumerate(objects):
        r = RenderObjectClouds(
            diagrams_dir() / f"{name}.scenario.yaml",
            name,
            n_per_object,
            seed + 1000 * i,
            n_points,
            progress,
        )
        parts.append(r["clouds"])
        kinds += [name] * len(r["clouds"])
        angles.append(r["lid_angles"])
    return parts, kinds, angles


def BuildCorpus(
    n_per_object: int,
    n_synthetic: int,
    seed: int,
    n_points: int = 2048,
    objects: tuple[str, ...] = ("box1", "box2"),
    progress: bool = True,
) -> dict:
    """Rendered clouds of each object plus synthetic primitives, with labels."""
    parts, kinds, angles = _render_objects(
        objects, n_per_object, seed, n_points, progress
    )
    if n_synthetic:
        syn = make_corpus(n_synthetic, n_points, seed + 99)
        parts.append(np.asarray(syn.clouds, dtype=np.float32))
        kinds += [f"synthetic_{k}" for k in syn.kinds]
        angles.append(np.asarray(syn.lid_angles, dtype=float))
    return {
        "clouds": np.concatenate(parts),
        "kinds": np.array(kinds),
        "lid_angles": np.concatenate(angles),
    }


def LidAngleProbe(features: np.ndarray, angles: np.ndarray, seed: int = 0) -> float:
    """R^2 of a ridge-regularised linear probe, features -> lid angle, on a held-out
    third of the samples."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import train_test_split

    Xtr, Xte, ytr, yte = train_test_split(
        features, angles, test_size=1 / 3, random_state=seed
    )
    probe = RidgeCV(alphas=np.logspace(-4, 2, 13)).fit(Xtr, ytr)
    return float(probe.score(Xte, yte))


def pretrain_main(args) -> int:
    import torch

    from lfd_drake.learning.pcae import PcaeFeatures

    torch.set_num_threads(max(1, args.threads))
    generic = getattr(args, "corpus", "generic") == "generic"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    corpus_file = out / "corpus.npz"
    if corpus_file.exists():
        corpus = _read_npz(corpus_file, "clouds")
        print(f"reusing {corpus_file} ({len(corpus['clouds'])} clouds)")
    else:
        t = time.time()
        if generic:
            corpus = BuildGenericCorpus(
                args.meshes, args.views, args.primitives, args.synthetic, args.seed
            )
        else:
            corpus = BuildCorpus(args.per_object, args.synthetic, args.seed)
        tmp = out / ".corpus.tmp.npz"
        np.savez_compressed(tmp, **corpus)
        tmp.replace(corpus_file)
        print(f"corpus: {len(corpus['clouds'])} clouds in {time.time() - t:.0f} s")
    clouds = corpus["clouds"]
    kinds = corpus["kinds"]
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(clouds))
    n_val = max(1, len(clouds) // 10)
    val, train = order[:n_val], order[n_val:]
    full = out / "pcae_full.npz"
    pcae = PcaeFeatures()
    warm = False
    if full.exists():
        pcae.load(full)
        warm = True
        print(f"resuming from {full}")
    t = time.time()
    pcae.fit(
        clouds[train],
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        val_clouds=clouds[val],
        warm_start=warm,
        progress=True,
    )
    train_seconds = time.time() - t
    pcae.save(full.with_suffix(".tmp.npz"))
    full.with_suffix(".tmp.npz").replace(full)
    if generic:
        pcae.save(out / "pcae_generic.npz", encoder_only=True)
        report = _generic_report(args, out, corpus, pcae, warm, train_seconds)
        (out / "report.json").write_text(json.dumps(report, indent=2))
        _plot_losses(report, out / "loss.png")
        print(json.dumps({k: v for k, v in report.items() if "chamfer" not in k}))
        return 0
    pcae.save(out / "pcae_task.npz", encoder_only=True)
    real = np.array([not str(k).startswith("synthetic") for k in kinds])
    features = pcae.transform(clouds[real])
    report = {
        "clouds": int(len(clouds)),
        "rendered_clouds": int(real.sum()),
        "epochs": int(args.epochs),
        "resumed": warm,
        "train_seconds": round(train_seconds, 1),
        "train_chamfer": [round(x, 6) for x in pcae.loss_history_],
        "val_chamfer": [round(x, 6) for x in pcae.val_loss_history_],
        "lid_angle_probe_r2": round(
            LidAngleProbe(features, corpus["lid_angles"][real], args.seed), 4
        ),
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    _plot_losses(report, out / "loss.png")
    print(json.dumps({k: v for k, v in report.items() if "chamfer" not in k}))
    return 0


def HeldOutProbeSet(
    n_per_object: int,
    seed: int = PROBE_SEED,
    n_points: int = 2048,
    progress: bool = True,
) -> dict:
    """Rendered box1/box2 views (as :func:`BuildCorpus` renders them, other seeds)
    for the lid-angle probe of weights that never trained on them."""
    parts, kinds, angles = _render_objects(
        ("box1", "box2"), n_per_object, seed, n_points, progress
    )
    return {
        "clouds": np.concatenate(parts),
        "kinds": np.array(kinds),
        "lid_angles": np.concatenate(angles),
        "seed": np.int64(seed),
    }


def _read_npz(path: Path, required: str) -> dict:
    """The arrays of a stored corpus or probe set; a damaged or foreign file raises
    ``ValueError`` naming it (move it aside to render the clouds anew)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(
            f"{path}: damaged or not a cloud archive ({type(e).__name__}: {e}); "
            "move it aside to render the clouds anew"
        ) from None
    if required not in arrays:
        raise ValueError(f"{path}: no '{required}' array; move it aside")
    return arrays


def _probe_set(out: Path, n_per_object: int) -> dict:
    """``out/probe.npz``, rendered once."""
    path = out / "probe.npz"
    if path.exists():
        return _read_npz(path, "clouds")
    probe = HeldOutProbeSet(n_per_object)
    tmp = out / ".probe.tmp.npz"
    np.savez_compressed(tmp, **probe)
    tmp.replace(path)
    return probe


def _generic_report(args, out: Path, corpus: dict, pcae, warm: bool, seconds) -> dict:
    """Losses, and the lid-angle probe on held-out box1/box2 views for these
    weights and for the shipped task weights (the same views, the same probe)."""
    kinds = corpus["kinds"]
    synthetic = np.array([str(k).startswith("synthetic") for k in kinds])
    probe = _probe_set(out, args.probe_per_object)
    r2 = {
        name: round(
            LidAngleProbe(model.transform(probe["clouds"]), probe["lid_angles"], 0), 4
        )
        for name, model in (("generic", pcae), ("task", LoadPcae("task")))
    }
    command = (
        f"lfd-drake pretrain-pcae --corpus generic --out {args.out} "
        f"--meshes {args.meshes} --views {args.views} --primitives {args.primitives} "
        f"--synthetic {args.synthetic} --probe-per-object {args.probe_per_object} "
        f"--epochs {args.epochs} --batch-size {args.batch_size} --lr {args.lr} "
        f"--seed {args.seed} --threads {args.threads}"
    )
    return {
        "command": command,
        "corpus": "generic",
        "clouds": int(len(kinds)),
        "rendered_clouds": int((~synthetic).sum()),
        "rendered_sources": int(len(set(kinds[~synthetic].tolist()))),
        "skipped_views": int(corpus.get("skipped", 0)),
        "epochs": int(args.epochs),
        "resumed": warm,
        "train_seconds": round(seconds, 1),
        "train_chamfer": [round(x, 6) for x in pcae.loss_history_],
        "val_chamfer": [round(x, 6) for x in pcae.val_loss_history_],
        "probe_set": {
            "objects": ["box1", "box2"],
            "clouds": int(len(probe["clouds"])),
            "seed": int(probe["seed"]),
        },
        "lid_angle_probe_r2": r2["generic"],
        "task_weights_lid_angle_probe_r2": r2["task"],
    }


def _plot_losses(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(report["train_chamfer"], label="train")
    if report["val_chamfer"]:
        ax.plot(report["val_chamfer"], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("Chamfer (scaled units)")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path, dpi=90, tight=False)
    plt.close(fig)
