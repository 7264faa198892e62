"""Scripted (no learning) end-effector paths that open and close a hinged lid or a
drawer.

The paths are written in the object frame O (see ``models/box1.sdf``: origin at the
footprint centre, +x from the front lip toward the hinge, z up) and mapped to the
world through ``X_WO``. They are the reference motions the simulated teachers of the
demonstration recorder perturb, and the physics check of the station.

Opening: the hand pitched so the fingers point along +x (toward the hinge), the
finger slid under the front lip's tab, then swept on an arc about the hinge with the
hand turning with the lid, until the lid is past vertical and falls open.

Closing: the hand pointing down, the finger put behind the open lid's outer face,
swept on an arc back past vertical; gravity closes the lid.

Drawers (:class:`DrawerGeometry`, ``models/drawer.sdf``): the hand pointing down,
the finger hooked into the gap behind the handle bar pulls the drawer out
(:func:`pull_drawer_path`); pressed on the bar's outer face it pushes the drawer
shut (:func:`push_drawer_path`). :func:`object_path` picks the path by geometry,
:func:`StartOpening` the opening a demonstration starts from.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix


@dc.dataclass(frozen=True)
class HingedLidGeometry:
    """Where an object's hinge and lid are, in the object frame O [m]."""

    #: Hinge line position (x, z); the hinge axis is O's +y.
    hinge_x: float
    hinge_z: float
    #: Lid length from the hinge to the tip of the front tab, and lid thickness.
    lid_length: float
    lid_thickness: float = 0.01
    #: Depth of the tab under the lip's front edge.
    tab_depth: float = 0.008
    #: Upper joint limit [rad].
    max_angle: float = 2.0
    #: How far the lid's front edge overhangs the front wall's outer face (x).
    front_overhang: float = 0.035
    #: Half the box's outer width across the hinge (O's y) [m].
    half_width: float = 0.15
    #: Rotational symmetry of the footprint [deg] for the pose fit (90: a
    #: rectangle; 45: a regular octagon).
    footprint_symmetry_deg: float = 90.0
    #: How far the closed lid reaches behind the hinge-side wall [m] (the pose
    #: fit's calibration of the back edge).
    back_overhang: float = 0.005
    #: Pose fit: search the yaw within this many degrees of the prior (None: the
    #: minimum-area rectangle's yaw; see ``perception.config.PoseConfig``).
    yaw_window_deg: float | None = None

    @property
    def max_opening(self) -> float:
        """Upper limit of the outcome joint (radians)."""
        return self.max_angle

    @property
    def body_depth(self) -> float:
        """Footprint extent along O's x [m]."""
        return 2 * self.hinge_x

    @property
    def body_width(self) -> float:
        """Footprint extent along O's y [m]."""
        return 2 * self.half_width


@dc.dataclass(frozen=True)
class DrawerGeometry:
    """A cabinet with a drawer sliding out of its front (O's -x), in O [m].

    The outcome joint is prismatic: the drawer's opening [m], 0 closed. A bar
    handle runs along O's y at height ``handle_z``, standing ``gap`` off the
    drawer front; a finger hooks into the gap to pull and pushes the bar's outer
    face to close (numbers as ``models/make_objects.py``).
    """

    #: x of the drawer front's outer face when closed (the cabinet's front).
    front_x: float = -0.11
    gap: float = 0.045
    bar: float = 0.012
    handle_z: float = 0.10
    #: Free length of the bar between its posts.
    handle_free: float = 0.11
    #: Upper joint limit [m], and the opening a close demonstration starts from.
    max_opening: float = 0.15
    close_start: float = 0.12
    body_depth: float = 0.22
    body_width: float = 0.30
    #: Half the cabinet's width (O's y) [m].
    half_width: float = 0.15
    height: float = 0.165
    footprint_symmetry_deg: float = 90.0
    #: Pose-fit calibration of the back edge (the edge quantile falls short).
    back_overhang: float = -0.004
    yaw_window_deg: float | None = 20.0

    def bar_inner_x(self, opening: float) -> float:
        """x of the bar's inner (drawer-side) face at ``opening``."""
        return self.front_x - self.gap - opening

    def bar_outer_x(self, opening: float) -> float:
        """x of the bar's outer face at ``opening``."""
        return self.bar_inner_x(opening) - self.bar


#: Geometry per model (checked against the SDFs by the tests).
OBJECT_GEOMETRY: dict[str, HingedLidGeometry] = {
    "box1": HingedLidGeometry(
        hinge_x=0.10, hinge_z=0.126, lid_length=0.235, half_width=0.15
    ),
    "box2": HingedLidGeometry(
        hinge_x=0.08, hinge_z=0.156, lid_length=0.195, half_width=0.12
    ),
    "sqr1": HingedLidGeometry(
        hinge_x=0.10,
        hinge_z=0.136,
        lid_length=0.235,
        half_width=0.10,
        back_overhang=0.0,
    ),
    "oct1": HingedLidGeometry(
        hinge_x=0.11,
        hinge_z=0.116,
        lid_length=0.255,
        half_width=0.11,
        footprint_symmetry_deg=45.0,
        yaw_window_deg=20.0,
        # The back flat is narrow: its edge quantile falls ~7 mm short.
        back_overhang=-0.002,
    ),
}

#: Drawers by model name (checked against the SDF by the tests).
DRAWER_GEOMETRY: dict[str, DrawerGeometry] = {"drawer": DrawerGeometry()}

#: Every object with a scripted path.
ObjectGeometry = HingedLidGeometry | DrawerGeometry


def GeometryOf(object_name: str) -> ObjectGeometry:
    """The geometry of a hinged-lid box or a drawer, by model name."""
    if object_name in OBJECT_GEOMETRY:
        return OBJECT_GEOMETRY[object_name]
    if object_name in DRAWER_GEOMETRY:
        return DRAWER_GEOMETRY[object_name]
    known = sorted([*OBJECT_GEOMETRY, *DRAWER_GEOMETRY])
    raise ValueError(f"no geometry for object '{object_name}'; known: {known}")


def StartOpening(object_name: str, skill: str) -> float:
    """The opening a demonstration starts from: closed (0) for ``open``; for
    ``close`` the lid on its stop (rad) or the drawer pulled out (m)."""
    if skill not in ("open", "close"):
        raise ValueError(f"skill must be 'open' or 'close', got '{skill}'")
    geom = GeometryOf(object_name)
    if skill == "open":
        return 0.0
    return geom.close_start if isinstance(geom, DrawerGeometry) else geom.max_angle


# Fingertip (closed fingers) half-thickness across the finger and TCP-to-tip length.
_FINGER_HALF = 0.00875
_TCP_TO_TIP = 0.0095


def _Ry(theta: float) -> RotationMatrix:
    return RotationMatrix.MakeYRotation(theta)


def _about_hinge(
    geom: HingedLidGeometry, theta: float, p_lid: np.ndarray
) -> np.ndarray:
    """A point given in the closed-lid hinge frame, rotated with the lid by theta."""
    h = np.array([geom.hinge_x, 0.0, geom.hinge_z])
    return h + _Ry(theta) @ np.asarray(p_lid, dtype=float)


@dc.dataclass
class LidPathParams:
    """Knobs of a scripted path (the teachers draw these)."""

    #: Seconds for each phase: approach, contact, sweep, retreat.
    t_approach: float = 2.5
    t_contact: float = 1.0
    t_sweep: float = 3.0
    t_retreat: float = 1.5
    #: Final lid angle the sweep aims for [rad] (open: past vertical; close: below).
    sweep_to: float | None = None
    #: How far the finger presses into the lid surface [m] (the controller is soft).
    press: float = 0.006
    #: Where along the lid, from the hinge, the finger works [fraction of length].
    along: float = 1.0
    #: Lateral (y) offset of the finger in the object frame [m].
    lateral: float = 0.0
    #: Pause at contact before sweeping [s].
    pause: float = 0.3
    #: Number of intermediate poses on the sweep arc.
    sweep_points: int = 6
    #: Forward pitch of the pointing-down hand when opening [deg].
    pitch_deg: float = 25.0
    #: Scale on the stand-off distances of the start and approach poses (how far
    #: from the lid the hand comes in from).
    standoff: float = 1.0
    #: Extra height of the start pose above the scripted one [m].
    approach_height: float = 0.0
    #: Extra height of the retreat pose above the scripted one [m].
    retreat_height: float = 0.0


@dc.dataclass
class LidPath:
    """A lid path: waypoint times, poses ``X_OE``, phase names and lid angles.

    ``thetas[i]`` is the lid angle [rad] the finger follows at waypoint ``i`` (the
    angle the path assumes the lid is at when the finger is in contact there), or
    NaN where the hand is in free space (start, approach, retreat).
    """

    times: list[float]
    poses: list[RigidTransform]
    names: list[str]
    thetas: list[float]

    def append(self, t: float, X: RigidTransform, name: str, theta: float) -> None:
        self.times.append(float(t))
        self.poses.append(X)
        self.names.append(name)
        self.thetas.append(float(theta))

    def as_tuple(self) -> tuple[list[float], list[RigidTransform], list[str]]:
        return list(self.times), list(self.poses), list(self.names)


def open_lid_path(
    geom: HingedLidGeometry, params: LidPathParams | None = None
) -> LidPath:
    """The lid-opening path of :func:`open_lid_keyposes`, with its lid angles."""
    p = params or LidPathParams()
    sweep_to = 1.8 if p.sweep_to is None else p.sweep_to
    pitch = np.radians(p.pitch_deg)
    R = _Ry(-pitch) @ RotationMatrix.MakeXRotation(np.pi)
    z_E = R.col(2)  # along the finger, toward the tip
    n = np.array([np.cos(pitch), 0.0, np.sin(pitch)])  # finger front-face normal
    # The lip's bottom front edge (tab included), in the closed-lid hinge frame.
    edge = np.array([-geom.lid_length * p.along, p.lateral, -geom.tab_depth])

    def tcp_at(theta: float, back_off: float, down: float = 0.0) -> RigidTransform:
        corner = _about_hinge(geom, theta, edge)
        tcp = corner - (_FINGER_HALF - p.press + back_off) * n + 0.003 * z_E
        return RigidTransform(R, tcp + [0.0, 0.0, -down])

    nan = float("nan")
    path = LidPath([], [], [], [])
    path.append(
        0.0, tcp_at(0.0, 0.06 * p.standoff, -0.06 - p.approach_height), "start", nan
    )
    t = p.t_approach
    path.append(t, tcp_at(0.0, 0.04 * p.standoff, 0.012), "approach", nan)
    t += p.t_contact
    path.append(t, tcp_at(0.0, p.press, 0.004), "contact", 0.0)
    if p.pause > 0:
        t += p.pause
        path.append(t, tcp_at(0.0, 0.0), "pause", 0.0)
    for k in range(1, p.sweep_points + 1):
        theta = sweep_to * k / p.sweep_points
        t += p.t_sweep / p.sweep_points
        path.append(t, tcp_at(theta, 0.0), "sweep", theta)
    t += p.t_retreat
    path.append(t, tcp_at(sweep_to, 0.08, -0.05 - p.retreat_height), "retreat", nan)
    return path


def open_lid_keyposes(
    geom: HingedLidGeometry, params: LidPathParams | None = None
) -> tuple[list[float], list[RigidTransform], list[str]]:
    """Times, poses ``X_OE`` and phase names of a lid-opening path.

    The hand points down, pitched forward by ``params.pitch_deg`` so the fingertip
    leads: the tip goes under the lip and the finger's front face presses on the
    lip's bottom front edge. A corner on a face is pushed along the face's normal,
    (cos p, 0, sin p) for pitch p, which lifts the lid (a vertical finger could only
    drag the edge up by friction). The finger then follows the edge's arc about the
    hinge to ``sweep_to`` (past vertical), and the lid falls open.
    """
    return open_lid_path(geom, params).as_tuple()


def close_lid_path(
    geom: HingedLidGeometry, params: LidPathParams | None = None
) -> LidPath:
    """The lid-closing path of :func:`close_lid_keyposes`, with its lid angles."""
    p = params or LidPathParams(along=0.75)
    sweep_to = 1.2 if p.sweep_to is None else p.sweep_to
    start = geom.max_angle
    r = geom.lid_length * p.along
    # Hand pointing down (E's z = -O's z), fingers' opening along O's y.
    R_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))
    outside = geom.lid_thickness + _FINGER_HALF - p.press

    def at(theta: float, normal: float) -> np.ndarray:
        return _about_hinge(geom, theta, np.array([-r, p.lateral, normal]))

    nan = float("nan")
    path = LidPath([], [], [], [])
    behind = at(start, outside + 0.10 * p.standoff)
    path.append(
        0.0,
        RigidTransform(R_down, behind + [0.0, 0.0, 0.12 + p.approach_height]),
        "start",
        nan,
    )
    t = p.t_approach
    path.append(
        t,
        RigidTransform(R_down, at(start, outside + 0.06 * p.standoff)),
        "approach",
        nan,
    )
    t += p.t_contact
    path.append(t, RigidTransform(R_down, at(start, outside + 0.004)), "contact", start)
    if p.pause > 0:
        t += p.pause
        path.append(t, RigidTransform(R_down, at(start, outside)), "pause", start)
    for k in range(1, p.sweep_points + 1):
        theta = start + (sweep_to - start) * k / p.sweep_points
        t += p.t_sweep / p.sweep_points
        path.append(t, RigidTransform(R_down, at(theta, outside)), "sweep", theta)
    t += p.t_retreat
    last = at(sweep_to, outside)
    path.append(
        t,
        RigidTransform(R_down, last + [0.06, 0.0, 0.10 + p.retreat_height]),
        "retreat",
        nan,
    )
    return path


def close_lid_keyposes(
    geom: HingedLidGeometry, params: LidPathParams | None = None
) -> tuple[list[float], list[RigidTransform], list[str]]:
    """Times, poses ``X_OE`` and phase names of a lid-closing path (lid open)."""
    return close_lid_path(geom, params).as_tuple()


def pull_drawer_path(
    geom: DrawerGeometry, params: LidPathParams | None = None
) -> LidPath:
    """Opening a drawer: the hand pointing down, the finger lowered into the gap
    behind the handle bar, pressed on the bar's inner face and moved out (O's -x)
    until the drawer is ``params.sweep_to`` [m] open, then lifted away.

    ``thetas`` are the drawer openings [m] the finger follows. Of the knobs,
    ``sweep_to`` is the target opening, ``press`` how far the finger presses
    into the bar, ``lateral`` where along the bar; the lid-only knobs
    (``along``, ``pitch_deg``) are not used.
    """
    p = params or LidPathParams()
    sweep_to = 0.11 if p.sweep_to is None else p.sweep_to
    R_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))
    z = geom.handle_z - 0.005  # finger pads just below the bar's centre
    x_gap = geom.front_x - geom.gap / 2

    def hook(d: float) -> np.ndarray:
        return np.array([geom.bar_inner_x(d) + _FINGER_HALF - p.press, p.lateral, z])

    nan = float("nan")
    path = LidPath([], [], [], [])
    up = np.array([0.0, 0.0, 0.12 + p.approach_height])
    start = np.array([x_gap - 0.03 * (p.standoff - 1.0), p.lateral, z]) + up
    path.append(0.0, RigidTransform(R_down, start), "start", nan)
    t = p.t_approach
    above = np.array([x_gap, p.lateral, z + 0.04 * p.standoff])
    path.append(t, RigidTransform(R_down, above), "approach", nan)
    t += p.t_contact
    path.append(t, RigidTransform(R_down, [x_gap, p.lateral, z]), "contact", 0.0)
    if p.pause > 0:
        t += p.pause
        path.append(t, RigidTransform(R_down, hook(0.0)), "pause", 0.0)
    for k in range(1, p.sweep_points + 1):
        d = sweep_to * k / p.sweep_points
        t += p.t_sweep / p.sweep_points
        path.append(t, RigidTransform(R_down, hook(d)), "sweep", d)
    t += p.t_retreat
    last = hook(sweep_to) + [0.012 + p.press, 0.0, 0.10 + p.retreat_height]
    path.append(t, RigidTransform(R_down, last), "retreat", nan)
    return path


def push_drawer_path(
    geom: DrawerGeometry, params: LidPathParams | None = None
) -> LidPath:
    """Closing a drawer (open at ``geom.close_start``): the hand pointing down
    comes in front of the handle bar, presses the bar's outer face and pushes
    (O's +x) until the drawer is at ``params.sweep_to`` [m] (at or below 0: shut
    against its stop), then backs off and up. Knobs as
    :func:`pull_drawer_path`."""
    p = params or LidPathParams()
    sweep_to = -0.003 if p.sweep_to is None else p.sweep_to
    start = geom.close_start
    R_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))
    z = geom.handle_z

    def push(d: float, off: float = 0.0) -> np.ndarray:
        return np.array(
            [geom.bar_outer_x(d) - _FINGER_HALF + p.press - off, p.lateral, z]
        )

    nan = float("nan")
    path = LidPath([], [], [], [])
    first = push(start, 0.06 * p.standoff) + [0.0, 0.0, 0.10 + p.approach_height]
    path.append(0.0, RigidTransform(R_down, first), "start", nan)
    t = p.t_approach
    path.append(
        t, RigidTransform(R_down, push(start, 0.04 * p.standoff)), "approach", nan
    )
    t += p.t_contact
    path.append(
        t, RigidTransform(R_down, push(start, p.press + 0.004)), "contact", start
    )
    if p.pause > 0:
        t += p.pause
        path.append(t, RigidTransform(R_down, push(start)), "pause", start)
    for k in range(1, p.sweep_points + 1):
        d = start + (sweep_to - start) * k / p.sweep_points
        t += p.t_sweep / p.sweep_points
        path.append(t, RigidTransform(R_down, push(d)), "sweep", max(d, 0.0))
    t += p.t_retreat
    last = push(sweep_to, 0.05) + [0.0, 0.0, 0.10 + p.retreat_height]
    path.append(t, RigidTransform(R_down, last), "retreat", nan)
    return path


def object_path(
    geom: ObjectGeometry, skill: str, params: LidPathParams | None = None
) -> LidPath:
    """The scripted path of ``skill`` on a hinged-lid box or a drawer."""
    if isinstance(geom, DrawerGeometry):
        if skill == "open":
            return pull_drawer_path(geom, params)
        if skill == "close":
            return push_drawer_path(geom, params)
        raise ValueError(f"skill must be 'open' or 'close', got '{skill}'")
    return lid_path(geom, skill, params)


def lid_path(
    geom: HingedLidGeometry, skill: str, params: LidPathParams | None = None
) -> LidPath:
    """:func:`open_lid_path` or :func:`close_lid_path` by ``skill``."""
    if skill == "open":
        return open_lid_path(geom, params)
    if skill == "close":
        return close_lid_path(geom, params)
    raise ValueError(f"skill must be 'open' or 'close', got '{skill}'")


def to_world(
    X_WO: RigidTransform, poses_O: list[RigidTransform]
) -> list[RigidTransform]:
    """Maps poses ``X_OE`` to ``X_WE``."""
    return [X_WO @ X for X in poses_O]
