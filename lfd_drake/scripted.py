"""Scripted (no learning) end-effector paths that open and close a hinged lid.

The paths are written in the object frame O (see ``models/box1.sdf``: origin at the
footprint centre, +x from the front lip toward the hinge, z up) and mapped to the
world through ``X_WO``. They are the reference motions the simulated teachers of the
demonstration recorder perturb, and the physics check of the station.

Opening: the hand pitched so the fingers point along +x (toward the hinge), the
finger slid under the front lip's tab, then swept on an arc about the hinge with the
hand turning with the lid, until the lid is past vertical and falls open.

Closing: the hand pointing down, the finger put behind the open lid's outer face,
swept on an arc back past vertical; gravity closes the lid.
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


#: Geometry per model (checked against the SDFs by the tests).
OBJECT_GEOMETRY: dict[str, HingedLidGeometry] = {
    "box1": HingedLidGeometry(hinge_x=0.10, hinge_z=0.126, lid_length=0.235),
    "box2": HingedLidGeometry(hinge_x=0.08, hinge_z=0.156, lid_length=0.195),
}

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

    times, poses, names = [0.0], [tcp_at(0.0, 0.06, -0.06)], ["start"]
    t = p.t_approach
    times.append(t)
    poses.append(tcp_at(0.0, 0.04, 0.012))
    names.append("approach")
    t += p.t_contact
    times.append(t)
    poses.append(tcp_at(0.0, p.press, 0.004))
    names.append("contact")
    if p.pause > 0:
        t += p.pause
        times.append(t)
        poses.append(tcp_at(0.0, 0.0))
        names.append("pause")
    for k in range(1, p.sweep_points + 1):
        theta = sweep_to * k / p.sweep_points
        t += p.t_sweep / p.sweep_points
        times.append(t)
        poses.append(tcp_at(theta, 0.0))
        names.append("sweep")
    t += p.t_retreat
    times.append(t)
    poses.append(tcp_at(sweep_to, 0.08, -0.05))
    names.append("retreat")
    return times, poses, names


def close_lid_keyposes(
    geom: HingedLidGeometry, params: LidPathParams | None = None
) -> tuple[list[float], list[RigidTransform], list[str]]:
    """Times, poses ``X_OE`` and phase names of a lid-closing path (lid open)."""
    p = params or LidPathParams(along=0.75)
    sweep_to = 1.2 if p.sweep_to is None else p.sweep_to
    start = geom.max_angle
    r = geom.lid_length * p.along
    # Hand pointing down (E's z = -O's z), fingers' opening along O's y.
    R_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))
    outside = geom.lid_thickness + _FINGER_HALF - p.press

    def at(theta: float, normal: float) -> np.ndarray:
        return _about_hinge(geom, theta, np.array([-r, p.lateral, normal]))

    times, poses, names = [0.0], [], []
    t = 0.0
    behind = at(start, outside + 0.10)
    poses.append(RigidTransform(R_down, behind + [0.0, 0.0, 0.12]))
    names.append("start")
    t += p.t_approach
    times.append(t)
    poses.append(RigidTransform(R_down, at(start, outside + 0.06)))
    names.append("approach")
    t += p.t_contact
    times.append(t)
    poses.append(RigidTransform(R_down, at(start, outside + 0.004)))
    names.append("contact")
    if p.pause > 0:
        t += p.pause
        times.append(t)
        poses.append(RigidTransform(R_down, at(start, outside)))
        names.append("pause")
    for k in range(1, p.sweep_points + 1):
        theta = start + (sweep_to - start) * k / p.sweep_points
        t += p.t_sweep / p.sweep_points
        times.append(t)
        poses.append(RigidTransform(R_down, at(theta, outside)))
        names.append("sweep")
    t += p.t_retreat
    times.append(t)
    last = at(sweep_to, outside)
    poses.append(RigidTransform(R_down, last + [0.06, 0.0, 0.10]))
    names.append("retreat")
    return times, poses, names


def to_world(
    X_WO: RigidTransform, poses_O: list[RigidTransform]
) -> list[RigidTransform]:
    """Maps poses ``X_OE`` to ``X_WE``."""
    return [X_WO @ X for X in poses_O]
