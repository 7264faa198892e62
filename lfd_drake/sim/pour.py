"""The Pour skill's world: containers, the ladle, the pasta, and the scripted pour.

The thesis's third skill pours pasta from a ladle held by the robot into a container
(a bowl, or the open oct1 box). Here the ladle is welded to the hand at the tool
centre point (``models/ladle.dmd.yaml``): its handle points out of the fingers along
E's z and its cup opens toward -E's x, so turning the hand about its own z tips the
cup over. The pasta is a model instance of small free spheres (``models/pasta.sdf``);
:func:`PlacePieces` puts them on a grid in the cup at every robot reset, and
:class:`FillFraction` gives the ground-truth outcome, the fraction of pieces inside the
container (evaluation only, like the lid angle).

Poses of the scripted pour are written in the container's frame O (origin at the
centre of its footprint on the table, z up) and mapped to the world with ``X_WO``.
A round bowl has no yaw of its own: its O frame is defined with x along the world's x
(away from the robot base); ``ContainerGeometry.handle_yaw_deg`` (-90) then points the
handle along the world's -y, the hand on the container's +y side.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RigidBody
from pydrake.systems.framework import Context, LeafSystem

from lfd_drake.sim.scenario import PiecesConfig
from lfd_drake.sim.scripted import LidPath


@dc.dataclass(frozen=True)
class ContainerGeometry:
    """What the scripted pour needs of a container, in its frame O [m] (what
    counts as inside is the scenario's: ``ObjectConfig.interior_radius`` and
    ``interior_height``)."""

    #: Height of the rim above the table [m].
    rim_height: float
    #: A round container's rim radius [m] (perception fits this circle; None
    #: for a polygonal one, whose pose comes from its lid geometry).
    rim_radius: float | None = None
    #: Direction of the ladle's handle (E's z) in O when pouring [deg about O's
    #: z]: -90 points it along O's -y, the hand on the container's +y side (an
    #: easy reach for the Panda; oct1's open lid is on its +x side).
    handle_yaw_deg: float = -90.0
    #: The top of its inner floor above the table and the radius of the disc of
    #: it that pieces can rest on (the inscribed circle of a polygon) [m].
    floor_height: float = 0.0
    floor_radius: float = 0.0


#: Containers by model name (checked against the SDF by the tests).
CONTAINER_GEOMETRY: dict[str, ContainerGeometry] = {
    # models/bowl.sdf: rim radius 0.065 + 0.07 sin 30 deg, rim 0.009 + 0.004 +
    # 0.07 cos 30 deg above the table.
    # Floor: a disc of radius 0.065 whose top is 0.013 above the table.
    "bowl": ContainerGeometry(
        rim_height=0.074, rim_radius=0.10, floor_height=0.013, floor_radius=0.065
    ),
    # models/oct1.sdf: 0.22 across flats, 0.01 walls, 0.11 high on 5 mm feet; its
    # O frame has x toward the hinge, which diagrams/oct1_pour.scenario.yaml
    # keeps near world +x (the open lid away from the hand).
    # Its bottom plates' top is 0.015 above the table, the walls 0.10 from O's z.
    "oct1": ContainerGeometry(rim_height=0.115, floor_height=0.015, floor_radius=0.10),
}


@dc.dataclass(frozen=True)
class LadleGeometry:
    """The ladle of ``models/ladle.sdf`` in its grip frame G (= E turned -90 deg
    about E's y, ``models/ladle.dmd.yaml``) [m]."""

    #: The centre of the cup's inner floor in G, and the walls' height above it
    #: (the scenario's ``PiecesConfig`` holds the same numbers for the cup body).
    p_GF: tuple[float, float, float] = (0.15, 0.0, -0.04)
    wall_height: float = 0.05

    @property
    def R_EG(self) -> RotationMatrix:
        return RotationMatrix.MakeYRotation(-np.pi / 2)

    @property
    def p_EF(self) -> np.ndarray:
        """The cup floor's centre in the end-effector frame E."""
        return self.R_EG @ np.asarray(self.p_GF, dtype=float)


LADLE = LadleGeometry()


def ContainerGeometryOf(object_name: str) -> ContainerGeometry:
    """The geometry of a container by model name."""
    if object_name not in CONTAINER_GEOMETRY:
        raise ValueError(
            f"no container geometry for object '{object_name}'; known: "
            f"{sorted(CONTAINER_GEOMETRY)}"
        )
    return CONTAINER_GEOMETRY[object_name]


# ------------------------------------------------------------------ pieces


def piece_grid(config: PiecesConfig, count: int) -> np.ndarray:
    """``count`` start positions in the cup body's frame (rows): layers of a square
    grid of pitch ``config.pitch`` over the inner floor, the lowest layer resting
    a millimetre above it."""
    pitch, r = config.pitch, config.radius
    n = [int(np.floor((s - 2 * r) / pitch)) + 1 for s in config.inner_size]
    if min(n) < 1:
        raise ValueError(
            f"pieces: a piece of radius {r:g} m does not fit the cup's inner size "
            f"{config.inner_size}"
        )
    xs = (np.arange(n[0]) - (n[0] - 1) / 2) * pitch
    ys = (np.arange(n[1]) - (n[1] - 1) / 2) * pitch
    layer = np.array([(x, y) for x in xs for y in ys])
    rows = []
    for k in range(count):
        i, j = divmod(k, len(layer))
        rows.append([*layer[j], r + 0.001 + i * pitch])
    return np.asarray(config.p_BF, dtype=float) + np.asarray(rows)


def pile_in_container(
    geometry: ContainerGeometry,
    count: int,
    radius: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """``count`` resting positions of pieces of ``radius`` in a container's frame
    O (rows): hexagonal layers over its floor disc, the lowest first, each layer's
    points in random order (a static pile for rendering views of a part-filled
    container; :class:`~lfd_drake.perception.evaluate.PerceptionProbe`)."""
    reach = geometry.floor_radius - radius
    if reach <= 0.0:
        raise ValueError(
            f"pile_in_container: no floor to rest pieces of radius {radius:g} m on"
        )
    pitch = 2.05 * radius
    n = int(np.ceil(reach / pitch)) + 1
    grid = [
        ((i + 0.5 * (j % 2)) * pitch, j * pitch * np.sqrt(3) / 2)
        for i in range(-n, n + 1)
        for j in range(-n, n + 1)
    ]
    layer = np.array([p for p in grid if np.hypot(*p) <= reach])
    rows = []
    for k in range(int(np.ceil(count / len(layer))) if count > 0 else 0):
        z = geometry.floor_height + radius + 0.0005 + k * pitch
        xy = layer[rng.permutation(len(layer))]
        rows += [[x, y, z] for x, y in xy]
    return np.asarray(rows[:count], dtype=float).reshape(-1, 3)


def PieceBodies(plant: MultibodyPlant, config: PiecesConfig) -> list[RigidBody]:
    """The bodies of the pieces' model instance (every body but the world's)."""
    instance = plant.GetModelInstanceByName(config.model_instance)
    return [plant.get_body(i) for i in plant.GetBodyIndices(instance)]


def CupPose(
    plant: MultibodyPlant, plant_context: Context, config: PiecesConfig
) -> RigidTransform:
    """``X_WB`` of the cup body ``config.cup_body`` (``instance::body``)."""
    instance, body = config.cup_body.split("::", 1)
    cup = plant.GetBodyByName(body, plant.GetModelInstanceByName(instance))
    return plant.EvalBodyPoseInWorld(plant_context, cup)


def PlacePieces(
    plant: MultibodyPlant, plant_context: Context, config: PiecesConfig
) -> None:
    """Puts every piece at rest on its grid point in the cup, at the cup's current
    pose in ``plant_context`` (call after the robot is placed)."""
    X_WB = CupPose(plant, plant_context, config)
    bodies = PieceBodies(plant, config)
    for piece, p_B in zip(bodies, piece_grid(config, len(bodies)), strict=True):
        plant.SetFreeBodyPose(plant_context, piece, RigidTransform(X_WB @ p_B))
        plant.SetFreeBodySpatialVelocity(plant_context, piece, SpatialVelocity.Zero())


def PiecePositions(
    plant: MultibodyPlant, plant_context: Context, config: PiecesConfig
) -> np.ndarray:
    """The pieces' centres in the world (rows)."""
    return np.array(
        [
            plant.EvalBodyPoseInWorld(plant_context, b).translation()
            for b in PieceBodies(plant, config)
        ]
    )


def fraction_in_cup(
    plant: MultibodyPlant, plant_context: Context, config: PiecesConfig
) -> float:
    """The fraction of the pieces inside the cup: over its inner floor and below
    its walls' top, in the cup body's frame."""
    X_WB = CupPose(plant, plant_context, config)
    p_B = X_WB.inverse().multiply(PiecePositions(plant, plant_context, config).T).T
    d = p_B - np.asarray(config.p_BF, dtype=float)
    half = np.asarray(config.inner_size, dtype=float) / 2
    inside = np.all(np.abs(d[:, :2]) < half, axis=1) & (
        (d[:, 2] > 0.0) & (d[:, 2] < config.wall_height)
    )
    return float(np.mean(inside)) if len(inside) else 0.0


def inside_mask(
    X_WO: RigidTransform, p_WP: np.ndarray, radius: float, height: float
) -> np.ndarray:
    """Which of the points ``p_WP`` (rows) are within ``radius`` of the z axis of
    frame O and between its xy plane and ``height``."""
    p_OP = X_WO.inverse().multiply(np.asarray(p_WP, dtype=float).reshape(-1, 3).T).T
    return (np.hypot(p_OP[:, 0], p_OP[:, 1]) < radius) & (
        (p_OP[:, 2] > 0.0) & (p_OP[:, 2] < height)
    )


def fraction_inside(
    X_WO: RigidTransform, p_WP: np.ndarray, radius: float, height: float
) -> float:
    """The fraction of the points ``p_WP`` (rows) inside (:func:`inside_mask`)."""
    inside = inside_mask(X_WO, p_WP, radius, height)
    return float(np.mean(inside)) if len(inside) else 0.0


class FillFraction(LeafSystem):
    """Ground truth: the fraction of a set of bodies (pieces) inside a container.

    .. pydrake_system::

        name: FillFraction
        input_ports:
        - body_poses
        output_ports:
        - fill_fraction

    A piece is inside when its centre is within ``interior_radius`` of the
    container frame's z axis and between the table and ``interior_height``
    (:func:`fraction_inside`).
    """

    def __init__(
        self,
        container_body_index,
        piece_body_indices,
        interior_radius: float,
        interior_height: float,
    ) -> None:
        super().__init__()
        self._container = int(container_body_index)
        self._pieces = [int(i) for i in piece_body_indices]
        self._interior = (float(interior_radius), float(interior_height))
        self._poses_input = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self._fill_output = self.DeclareVectorOutputPort(
            "fill_fraction", 1, self._CalcFill
        )

    def _CalcFill(self, context: Context, output) -> None:
        poses = self._poses_input.Eval(context)
        p_WP = np.array([poses[i].translation() for i in self._pieces])
        output.SetAtIndex(
            0, fraction_inside(poses[self._container], p_WP, *self._interior)
        )


# ------------------------------------------------------------------ the scripted pour


@dc.dataclass
class PourPathParams:
    """Knobs of a scripted pour (the teachers draw these)."""

    #: Seconds for each phase: approach above the rim, lower, tilt, hold, return
    #: level, retreat.
    t_approach: float = 2.5
    t_lower: float = 1.0
    t_tilt: float = 1.5
    t_hold: float = 1.0
    t_return: float = 1.0
    t_retreat: float = 1.5
    #: Tilt of the cup about the handle at the end of the tilt [rad] (positive
    #: turns its opening toward O's -x for the default handle direction).
    tilt: float = 2.0
    #: Height of the cup's floor above the rim while pouring [m].
    clearance: float = 0.06
    #: Where the cup's floor is while pouring, from the container's centre (O's
    #: x, y) [m]. The tipped cup's opening faces O's -x, and the pasta lands about
    #: 5 cm beyond the floor's centre that way: the default puts it in the middle
    #: (measured on the bowl: the floor at +0.025 to +0.12 m lands all of it, at
    #: -0.06 m none; docs/experiments/pour.md).
    offset: tuple[float, float] = (0.05, 0.0)
    #: Waypoints on the tilt (and on the return).
    tilt_points: int = 4
    #: Start (and retreat): the cup this much above the pouring pose and this far
    #: toward the hand's side (O's +y for the default handle direction) [m].
    start_height: float = 0.12
    start_side: float = 0.10
    #: The start's (and retreat's) offset along O's x [m]: negative is toward the
    #: robot.
    start_x: float = 0.0
    #: A pour begun too early: the cup is tipped this far [rad] where it starts,
    #: before it moves toward the container (0: level until it is above it).
    early: float = 0.0


def level_rotation(geometry: ContainerGeometry, tilt: float = 0.0) -> RotationMatrix:
    """``R_OE`` with the handle along ``handle_yaw_deg``, the fingers level and
    the cup tipped by ``tilt`` about the handle (E's z)."""
    return (
        RotationMatrix.MakeZRotation(np.radians(geometry.handle_yaw_deg))
        @ RotationMatrix.MakeYRotation(np.pi / 2)
        @ RotationMatrix.MakeZRotation(tilt)
    )


def pour_path(
    geometry: ContainerGeometry,
    params: PourPathParams | None = None,
    ladle: LadleGeometry = LADLE,
) -> LidPath:
    """The scripted pour in the container frame: start, approach above the rim,
    lower, tip the cup about its floor's centre, hold, return level, retreat
    (a :class:`~lfd_drake.sim.scripted.LidPath` whose ``thetas`` are NaN: the hand
    touches nothing)."""
    p = params or PourPathParams()
    phases = {k: getattr(p, k) for k in ("t_approach", "t_lower", "t_tilt")}
    phases.update(t_return=p.t_return, t_retreat=p.t_retreat)
    short = [k for k, v in phases.items() if not v > 0.0]
    if short or p.t_hold < 0.0 or p.tilt_points < 1:
        raise ValueError(
            f"pour path: {', '.join(short) or 't_hold or tilt_points'} must be "
            "positive (t_hold may be 0)"
        )
    R0 = level_rotation(geometry)
    # The hand is behind the cup along the handle (-E's z).
    toward_hand = -(R0 @ np.array([0.0, 0.0, 1.0]))
    floor = np.array([*p.offset, geometry.rim_height + p.clearance])

    def tcp(cup_floor: np.ndarray, tilt: float = 0.0) -> RigidTransform:
        R = level_rotation(geometry, tilt)
        return RigidTransform(R, cup_floor - R @ ladle.p_EF)

    up = np.array([0.0, 0.0, 1.0])
    path = LidPath([], [], [], [])
    nan = float("nan")
    t = 0.0
    start = floor + p.start_height * up + p.start_side * toward_hand
    start = start + np.array([p.start_x, 0.0, 0.0])
    path.append(t, tcp(start), "start", nan)
    if p.early > 0.0:
        path.append(0.4 * p.t_approach, tcp(start, p.early), "tilt", nan)
        t += 0.4 * p.t_approach
    t += p.t_approach
    path.append(t, tcp(floor + 0.04 * up, p.early), "approach", nan)
    t += p.t_lower
    path.append(t, tcp(floor, p.early), "lower", nan)
    for k in range(1, p.tilt_points + 1):
        s = k / p.tilt_points
        path.append(
            t + p.t_tilt * s, tcp(floor, p.early + (p.tilt - p.early) * s), "tilt", nan
        )
    t += p.t_tilt
    if p.t_hold > 0.0:
        t += p.t_hold
        path.append(t, tcp(floor, p.tilt), "hold", nan)
    for k in range(1, p.tilt_points + 1):
        path.append(
            t + p.t_return * k / p.tilt_points,
            tcp(floor, p.tilt * (1 - k / p.tilt_points)),
            "return",
            nan,
        )
    t += p.t_return + p.t_retreat
    path.append(t, tcp(start), "retreat", nan)
    return path
