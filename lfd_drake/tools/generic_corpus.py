"""A generic shape corpus for a skill-agnostic PCAE (``pretrain-pcae --corpus
generic``).

The thesis's PCAE was pretrained on ShapeNet and never saw the task objects. This
corpus holds none of the five task objects (``box1``, ``box2``, ``sqr1``, ``oct1``,
``drawer``) and no hinged lid (no :func:`lfd_drake.perception.shapes.lid_box_cloud`):

- meshes shipped in the data files of PyPI's ``pybullet`` (the ``pretrain`` extra,
  ``pip install -e '.[pretrain]'``; only its files are read, nothing of the physics
  engine runs): the 1000 procedurally generated ``random_urdfs/NNN/NNN.obj`` and the
  everyday meshes of :data:`NAMED_MESHES` (duck, bunny, teddy, torus, tray, mug, ...);
- primitive meshes (box, cylinder, sphere) made with ``trimesh``;
- optionally synthetic primitive clouds (box, cylinder, sphere) of
  :func:`lfd_drake.perception.shapes.primitive_cloud`.

Meshes are rescaled to table-top sizes (longest side 10-30 cm, each axis stretched by
up to a third), written as OBJ with normals beside a one-link SDF in a temporary
directory, and rendered through the real station (:func:`~lfd_drake.sim.station.
MakeStation`: the scenario's camera, depth noise and label image) and perception
chain (segmentation with the robot self-filter, pose estimate, object frame), as
:func:`lfd_drake.tools.pretrain.RenderObjectClouds` renders the task objects: one
free body at a random pose on the table, the arm at a perturbed home pose that
sometimes occludes it. A station holds a batch of meshes; the ones not being
rendered wait far outside the camera's clipping range.

Every mesh's scale and views depend only on ``(seed, its index)``.
"""

from __future__ import annotations

import dataclasses as dc
import tempfile
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import trimesh
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from tqdm import tqdm

from lfd_drake.perception.config import (
    PoseConfig,
    RobotLabels,
    SegmentationConfig,
)
from lfd_drake.perception.geometry import resample_points
from lfd_drake.perception.pose import to_object_frame
from lfd_drake.perception.shapes import primitive_cloud, random_viewpoint
from lfd_drake.perception.systems import (
    ObjectPoseEstimator,
    ObjectSegmenter,
)
from lfd_drake.resources import diagrams_dir
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.station import GetPlant, MakeStation, ResetRobot

__all__ = [
    "NAMED_MESHES",
    "PRIMITIVE_MESH_KINDS",
    "TASK_OBJECTS",
    "MeshSource",
    "BuildGenericCorpus",
    "GenericSources",
    "RenderMeshClouds",
    "pybullet_data_dir",
]

#: The task objects: none of them is in the generic corpus.
TASK_OBJECTS = ("box1", "box2", "sqr1", "oct1", "drawer")
#: Everyday meshes of ``pybullet_data`` (paths inside it) besides ``random_urdfs``.
NAMED_MESHES = (
    "duck.obj",
    "bunny.obj",
    "teddy2_VHACD_CHs.obj",
    "torus/torus_textured.obj",
    "tray/tray_textured.obj",
    "tray/tray_textured2.obj",
    "objects/mug.obj",
    "lego/lego.obj",
    "domino/domino.obj",
    "toys/concave_box.obj",
    "toys/cylinder.obj",
    "toys/prism.obj",
    "toys/shape_sorter.obj",
    "soccerball.obj",
    "sphere_smooth.obj",
    "stone.obj",
)
#: Primitive meshes rendered like the others (lid boxes never).
PRIMITIVE_MESH_KINDS = ("box", "cylinder", "sphere")
#: The same kinds as synthetic clouds (``perception.shapes.primitive_cloud``).
SYNTHETIC_KINDS = PRIMITIVE_MESH_KINDS
#: Longest side of a rendered mesh [m], and the per-axis stretch before it.
SIZE_RANGE = (0.10, 0.30)
STRETCH_RANGE = (0.75, 1.33)
#: Where on the table a mesh is put (world x, y [m]), around the segmenter's prior.
X_RANGE, Y_RANGE, PRIOR_XY = (0.44, 0.56), (-0.06, 0.06), (0.5, 0.0)
#: Where the meshes not being rendered wait: beyond the camera's far clipping plane.
PARKED_Z = 50.0


@dc.dataclass(frozen=True)
class MeshSource:
    """One mesh of the corpus: ``name`` (the corpus kind), and either a ``path`` (a
    file of ``pybullet_data``) or a primitive ``kind``."""

    name: str
    path: Path | None = None
    primitive: str | None = None


def pybullet_data_dir() -> Path:
    """The data directory of the ``pybullet`` wheel (the ``pretrain`` extra)."""
    try:
        root = resources.files("pybullet_data")
    except ModuleNotFoundError:
        raise SystemExit(
            "pretrain-pcae --corpus generic needs the meshes of pybullet: "
            "pip install -e '.[pretrain]' (pybullet==3.2.7)"
        ) from None
    return Path(str(root))


def GenericSources(
    n_random: int = 1000, n_primitives: int = 0, named: bool = True
) -> list[MeshSource]:
    """The corpus's meshes: the first ``n_random`` of ``random_urdfs``, the
    :data:`NAMED_MESHES` (``named``), and ``n_primitives`` primitive meshes (kinds in
    turn). No task object and no lid box, by construction."""
    root = pybullet_data_dir()
    sources = [
        MeshSource(f"random_urdfs/{i:03d}", root / f"random_urdfs/{i:03d}/{i:03d}.obj")
        for i in range(min(n_random, 1000))
    ]
    if named:
        sources += [MeshSource(Path(p).stem, root / p) for p in NAMED_MESHES]
    sources += [
        MeshSource(f"primitive_{kind}", primitive=kind)
        for kind in (
            PRIMITIVE_MESH_KINDS[i % len(PRIMITIVE_MESH_KINDS)]
            for i in range(n_primitives)
        )
    ]
    return sources


def _primitive_mesh(kind: str, rng: np.random.Generator) -> trimesh.Trimesh:
    if kind == "box":
        return trimesh.creation.box(extents=rng.uniform(0.05, 0.30, 3))
    if kind == "cylinder":
        r, h = rng.uniform([0.03, 0.03], [0.12, 0.30])
        return trimesh.creation.cylinder(radius=r, height=h, sections=48)
    if kind == "sphere":
        return trimesh.creation.icosphere(
            subdivisions=3, radius=rng.uniform(0.03, 0.12)
        )
    raise ValueError(f"primitive kind must be one of {PRIMITIVE_MESH_KINDS}: {kind!r}")


def _table_top_mesh(
    source: MeshSource, rng: np.random.Generator
) -> trimesh.Trimesh | None:
    """The source's mesh centred on its bounding box, at a table-top size (meshes of
    a file) or at its own random size (primitives); None for an empty file."""
    if source.primitive is not None:
        mesh = _primitive_mesh(source.primitive, rng)
    else:
        mesh = trimesh.load(source.path, force="mesh", process=True)
        if len(mesh.faces) == 0 or not np.all(np.isfinite(mesh.vertices)):
            return None  # random_urdfs/168 is all NaN
        mesh.apply_scale(rng.uniform(*STRETCH_RANGE, 3))
        mesh.apply_scale(rng.uniform(*SIZE_RANGE) / float(mesh.extents.max()))
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def _write_model(mesh: trimesh.Trimesh, folder: Path, name: str) -> Path:
    """An OBJ with normals and a one-link SDF using it; returns the SDF."""
    obj = folder / f"{name}.obj"
    obj.write_text(
        trimesh.exchange.obj.export_obj(
            mesh, include_normals=True, include_color=False, include_texture=False
        )
    )
    sdf = folder / f"{name}.sdf"
    sdf.write_text(
        '<?xml version="1.0"?>\n<sdf version="1.9"><model name="'
        f'{name}"><link name="base"><inertial><mass>0.1</mass></inertial>'
        f'<visual name="visual"><geometry><mesh><uri>{obj.name}</uri></mesh>'
        "</geometry><material><diffuse>0.6 0.6 0.7 1</diffuse></material>"
        "</visual></link></model></sdf>\n"
    )
    return sdf


def _random_rotation(rng: np.random.Generator, upright: bool) -> RotationMatrix:
    """Uniform over SO(3), or (``upright``) a yaw about the mesh's own z."""
    if upright:
        return RotationMatrix(RollPitchYaw(0.0, 0.0, rng.uniform(-np.pi, np.pi)))
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return RotationMatrix(Quaternion(q))


class _MeshStation:
    """A station with a batch of mesh models and the perception that segments them."""

    def __init__(self, sdfs: Sequence[Path], scenario_file: Path) -> None:
        models = "\n".join(
            f"- add_model: {{name: mesh{i}, file: '{sdf.resolve().as_uri()}'}}"
            for i, sdf in enumerate(sdfs)
        )
        self.scenario = LoadScenario(
            filename=scenario_file,
            data=(
                "directives:\n"
                "- add_directives: {file: package://lfd_drake/panda.dmd.yaml}\n"
                "- add_directives: {file: package://lfd_drake/table.dmd.yaml}\n"
                f"{models}\nobjects: []\ncameras: {{camera: {{rgb: false}}}}\n"
            ),
        )
        self.station = MakeStation(self.scenario)
        self.context = self.station.CreateDefaultContext()
        self.plant = GetPlant(self.station)
        self.plant_context = self.station.GetMutableSubsystemContext(
            self.plant, self.context
        )
        self.sensor = self.station.GetSubsystemByName("camera")
        self.sensor_context = self.station.GetMutableSubsystemContext(
            self.sensor, self.context
        )
        self.noise = self.station.GetSubsystemByName("camera.depth_noise")
        self.segmenter = ObjectSegmenter(
            self.scenario.cameras["camera"],
            RobotLabels(self.station),
            SegmentationConfig(prior_xy=PRIOR_XY),
        )
        self.estimator = ObjectPoseEstimator(PoseConfig())
        self.bodies = [
            self.plant.GetBodyByName(
                "base", self.plant.GetModelInstanceByName(f"mesh{i}")
            )
            for i in range(len(sdfs))
        ]
        for k in range(len(self.bodies)):
            self.park(k)

    def park(self, k: int) -> None:
        self.plant.SetFreeBodyPose(
            self.plant_context, self.bodies[k], RigidTransform([0.0, 0.0, PARKED_Z + k])
        )

    def view(
        self, k: int, vertices: np.ndarray, rng: np.random.Generator, upright: bool
    ) -> np.ndarray | None:
        """Mesh ``k`` at a random pose resting on the table, the arm perturbed; its
        segmented cloud in the perceived object frame, or None (no observation)."""
        R = _random_rotation(rng, upright)
        z = -float((vertices @ R.matrix().T)[:, 2].min()) + 1e-3
        xy = rng.uniform([X_RANGE[0], Y_RANGE[0]], [X_RANGE[1], Y_RANGE[1]])
        self.plant.SetFreeBodyPose(
            self.plant_context, self.bodies[k], RigidTransform(R, [xy[0], xy[1], z])
        )
        q_arm = np.asarray(self.scenario.robot.home_q) + rng.normal(0, 0.25, 7)
        ResetRobot(self.station, self.context, self.scenario, q_arm)
        sensor, ctx = self.sensor, self.sensor_context
        depth = sensor.depth_image_32F_output_port().Eval(ctx).data[:, :, 0]
        labels = sensor.label_image_output_port().Eval(ctx).data[:, :, 0]
        X_WC = sensor.body_pose_in_world_output_port().Eval(ctx)
        self.park(k)
        seg = self.segmenter.segment(self.noise.apply(depth), labels, X_WC)
        X_WO, ok = self.estimator.estimate(seg["points"])
        if not ok:
            return None
        return to_object_frame(seg["points"], X_WO.GetAsMatrix4())


def RenderMeshClouds(
    sources: Sequence[MeshSource],
    views: int,
    seed: int,
    n_points: int = 2048,
    batch: int = 50,
    scenario_file: str | Path | None = None,
    progress: bool = True,
) -> dict:
    """``views`` segmented clouds of every source, rendered in the station.

    Per source: a random table-top scale; per view a random pose (uniform rotation,
    or upright with a random yaw for the primitives half the time), the arm at home
    plus a random perturbation, noisy depth, segmentation and pose estimate. A view
    with no observation is drawn again (up to ``3 * views`` tries; the rest are
    skipped and counted). A source whose file has no valid mesh is left out and
    counted (``empty_sources``).
    """
    scenario_file = Path(scenario_file or diagrams_dir() / "box1.scenario.yaml")
    clouds, kinds, skipped, empty = [], [], 0, 0
    bar = tqdm(total=len(sources) * views, desc="render meshes", disable=not progress)
    with tempfile.TemporaryDirectory(prefix="lfd_generic_") as tmp:
        for start in range(0, len(sources), batch):
            chunk = sources[start : start + batch]
            rngs = [np.random.default_rng([seed, start + j]) for j in range(len(chunk))]
            meshes = [_table_top_mesh(s, r) for s, r in zip(chunk, rngs, strict=True)]
            keep = [j for j, m in enumerate(meshes) if m is not None]
            empty += len(chunk) - len(keep)
            bar.total -= views * (len(chunk) - len(keep))
            chunk = [chunk[j] for j in keep]
            meshes, rngs = [meshes[j] for j in keep], [rngs[j] for j in keep]
            folder = Path(tmp) / f"batch{start}"
            folder.mkdir()
            sdfs = [_write_model(m, folder, f"mesh{j}") for j, m in enumerate(meshes)]
            station = _MeshStation(sdfs, scenario_file)
            for k, (source, mesh, rng) in enumerate(
                zip(chunk, meshes, rngs, strict=True)
            ):
                got, tries = 0, 0
                while got < views and tries < 3 * views:
                    tries += 1
                    upright = source.primitive is not None and rng.random() < 0.5
                    P_O = station.view(k, np.asarray(mesh.vertices), rng, upright)
                    if P_O is None:
                        continue
                    seed_k = int(rng.integers(1 << 31))
                    clouds.append(resample_points(P_O, n_points, seed=seed_k))
                    kinds.append(source.name)
                    got += 1
                    bar.update(1)
                skipped += views - got
                bar.total -= views - got
    bar.close()
    return {
        "clouds": np.asarray(clouds, dtype=np.float32).reshape(-1, n_points, 3),
        "kinds": np.array(kinds),
        "skipped": skipped,
        "empty_sources": empty,
    }


def SyntheticPrimitives(n: int, seed: int, n_points: int = 2048) -> dict:
    """``n`` synthetic clouds of :data:`SYNTHETIC_KINDS` (no lid boxes), cloud ``i``
    from ``(seed, i)``, seen from a random viewpoint as in ``shapes.make_corpus``."""
    clouds = np.empty((n, n_points, 3), dtype=np.float32)
    kinds = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        noise = rng.uniform(0.0, 0.002)
        view = random_viewpoint(rng)
        kind = str(rng.choice(SYNTHETIC_KINDS))
        clouds[i] = primitive_cloud(
            rng, kind, viewpoint=view, n_points=n_points, noise=noise
        )
        kinds.append(f"synthetic_{kind}")
    return {"clouds": clouds, "kinds": np.array(kinds)}


def BuildGenericCorpus(
    n_random: int,
    views: int,
    n_primitives: int,
    n_synthetic: int,
    seed: int,
    n_points: int = 2048,
    progress: bool = True,
) -> dict:
    """Rendered meshes (:func:`GenericSources`) plus synthetic primitives, with
    labels: ``clouds``, ``kinds`` (the source of each cloud), ``lid_angles`` (NaN:
    nothing here has a lid) and ``skipped`` (views without an observation)."""
    sources = GenericSources(n_random, n_primitives)
    rendered = RenderMeshClouds(sources, views, seed, n_points, progress=progress)
    parts, kinds = [rendered["clouds"]], [rendered["kinds"]]
    if n_synthetic:
        syn = SyntheticPrimitives(n_synthetic, seed + 99, n_points)
        parts.append(syn["clouds"])
        kinds.append(syn["kinds"])
    clouds = np.concatenate(parts)
    return {
        "clouds": clouds,
        "kinds": np.concatenate(kinds),
        "lid_angles": np.full(len(clouds), np.nan),
        "skipped": np.int64(rendered["skipped"]),
        "empty_sources": np.int64(rendered["empty_sources"]),
    }
