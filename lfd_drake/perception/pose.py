"""Drake-free object pose and action vectors: footprint rectangle, ``X_WO``, ``X_OE``.

Plain numpy/scipy, like :mod:`lfd_drake.perception.geometry` (whose point
conventions apply: ``(N, 3)`` float points in the world frame ``W``, z up; the
table top is the plane ``z = table_height``).

Conventions
-----------
- The object frame ``O`` is the station's box model frame (``models/box*.sdf``;
  see :func:`object_pose_from_points` for the exact rule): origin at the centre
  of the object's footprint rectangle, on the table (``z = table_height``);
  ``z_O`` up; ``x_O`` along the footprint's short side by default
  (``long_axis="y"``), pointing from the front lip toward the hinge (back) side.
- Poses use monogram notation: ``X_WO`` is the pose of ``O`` in ``W`` as a 4x4
  homogeneous matrix; ``X_OE`` the end effector ``E`` in ``O``.
- Actions (:func:`pose_to_action`) are 7 numbers ``[x, y, z, qw, qx, qy, qz]``.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from lfd_drake.perception.geometry import as_points

__all__ = [
    "ObjectPose",
    "Rectangle",
    "action_to_pose",
    "footprint_height",
    "from_object_frame",
    "make_quaternions_continuous",
    "min_area_rectangle",
    "object_pose_from_points",
    "pose_to_action",
    "to_object_frame",
    "yaw_to_X_WO",
]


# ------------------------------------------------------------------ footprint & pose
class Rectangle(NamedTuple):
    """An oriented rectangle in the plane.

    ``size[0]`` is the extent along ``(cos yaw, sin yaw)``, ``size[1]`` along the
    perpendicular; :func:`min_area_rectangle` returns ``yaw`` in ``[0, pi/2)``.
    """

    centre: np.ndarray  # (2,)
    size: np.ndarray  # (2,)
    yaw: float


def min_area_rectangle(points_xy: np.ndarray, quantile: float = 0.0) -> Rectangle:
    """Minimum-area enclosing rectangle (convex hull + rotating edges).

    Every hull edge direction is tried (the optimum has a side along a hull edge);
    ties (e.g. the four sides of an exact rectangle) go to the smallest angle.
    Degenerate input (fewer than 3 distinct points or collinear) falls back to the
    principal direction, with zero width.

    Args:
        points_xy: ``(N, 2)`` points (``(N, 3)`` is accepted; z is ignored).
        quantile: 0 (default) for the exact enclosing rectangle. A small positive
            value (e.g. 0.005) measures the extents between the ``quantile`` and
            ``1 - quantile`` quantiles of the projected points instead of min/max,
            for every candidate direction: robust to a few outliers (flying
            pixels, sensor noise) at the price of a slight inward bias.

    Returns:
        :class:`Rectangle` with ``yaw`` in ``[0, pi/2)``.
    """
    Q = np.asarray(points_xy, dtype=np.float64)
    if Q.ndim != 2 or Q.shape[1] not in (2, 3) or len(Q) == 0:
        raise ValueError(f"points_xy: expected a non-empty (N, 2) array, got {Q.shape}")
    Q = Q[:, :2]
    try:
        hull = ConvexHull(Q)
        V = Q[hull.vertices]
        E = np.roll(V, -1, axis=0) - V
        angles = np.mod(np.arctan2(E[:, 1], E[:, 0]), np.pi / 2)
    except Exception:  # QhullError: too few or collinear points
        V = Q
        centred = Q - Q.mean(axis=0)
        if len(Q) > 1 and np.any(centred):
            _, _, vt = np.linalg.svd(centred, full_matrices=False)
            angles = np.array([np.mod(np.arctan2(vt[0, 1], vt[0, 0]), np.pi / 2)])
        else:
            angles = np.array([0.0])
    angles = np.where(angles >= np.pi / 2 - 1e-12, 0.0, angles)
    if quantile > 0:
        if not quantile < 0.5:
            raise ValueError(f"quantile must be in [0, 0.5), got {quantile}")
        V = Q
        angles = np.unique(np.round(angles, 12))
    c, s = np.cos(angles), np.sin(angles)
    pu = V @ np.stack([c, s])  # (H, A)
    pv = V @ np.stack([-s, c])
    if quantile > 0:
        lo_u, hi_u = np.quantile(pu, [quantile, 1 - quantile], axis=0)
        lo_v, hi_v = np.quantile(pv, [quantile, 1 - quantile], axis=0)
    else:
        lo_u, hi_u = pu.min(axis=0), pu.max(axis=0)
        lo_v, hi_v = pv.min(axis=0), pv.max(axis=0)
    ext_u, ext_v = hi_u - lo_u, hi_v - lo_v
    area = ext_u * ext_v
    best_area = area.min()
    tied = np.flatnonzero(area <= best_area + 1e-12 * max(best_area, 1e-30))
    k = int(tied[np.argmin(angles[tied])])
    mid_u = 0.5 * (hi_u[k] + lo_u[k])
    mid_v = 0.5 * (hi_v[k] + lo_v[k])
    centre = mid_u * np.array([c[k], s[k]]) + mid_v * np.array([-s[k], c[k]])
    return Rectangle(centre, np.array([ext_u[k], ext_v[k]]), float(angles[k]))


def footprint_height(
    points: np.ndarray,
    table_height: float,
    slice_height: float = 0.01,
    area_fraction: float = 0.5,
) -> float:
    """Estimates the top of the object's body, below an open lid's overhang.

    The cloud is cut into horizontal slices of ``slice_height``; each slice's
    footprint is the area of the convex hull of its ``xy`` points. The body top is
    the top of the highest slice whose area is at least ``area_fraction`` times the
    largest slice area. A closed lid (a full horizontal surface) counts as body; an
    open lid's slices are thin strips, far below the fraction, so its overhang
    behind the hinge is left out of the footprint.

    Returns:
        The height above ``table_height`` of the body top (metres).
    """
    P = as_points(points)
    z = P[:, 2] - table_height
    if len(P) == 0:
        raise ValueError("footprint_height: empty cloud")
    k = np.floor(z / slice_height).astype(np.int64)
    k_max = int(max(k.max(), 0))
    areas = np.zeros(k_max + 1)
    # The slices' points in their cloud order (a stable sort, split once).
    order = np.argsort(k, kind="stable")
    k_sorted = k[order]
    slices, starts = np.unique(k_sorted, return_index=True)
    ends = np.append(starts[1:], len(k_sorted))
    for i, a, b in zip(slices, starts, ends, strict=True):
        if i < 0 or b - a < 3:
            continue
        S = P[order[a:b], :2]
        try:
            areas[i] = ConvexHull(S).volume  # 2-D "volume" is the area
        except Exception:  # collinear slice
            areas[i] = 0.0
    if areas.max() <= 0:
        return float(z.max())
    top = int(np.flatnonzero(areas >= area_fraction * areas.max()).max())
    return float((top + 1) * slice_height)


class ObjectPose(NamedTuple):
    """Planar object pose from its cloud (see :func:`object_pose_from_points`).

    ``size`` is ``(extent along x_O, extent along y_O, height above the table)``;
    ``body_height`` is the cut used for the footprint (above the table).
    """

    x: float
    y: float
    yaw: float
    X_WO: np.ndarray  # (4, 4)
    size: np.ndarray  # (3,)
    body_height: float


def yaw_to_X_WO(
    x: float, y: float, yaw: float, table_height: float = 0.0
) -> np.ndarray:
    """4x4 pose of a frame at ``(x, y, table_height)``, turned by ``yaw`` about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array(
        [[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, table_height], [0, 0, 0, 1.0]]
    )


def object_pose_from_points(
    points: np.ndarray,
    table_height: float = 0.0,
    *,
    yaw_prior: float | None = None,
    long_axis: str = "y",
    base_xy: np.ndarray = (0.0, 0.0),
    hinge_hint: np.ndarray | None = None,
    body_depth: float | None = None,
    body_height: float | None = None,
    slice_height: float = 0.01,
    quantile: float = 0.0,
) -> ObjectPose:
    """Planar pose ``(x, y, yaw)`` and ``X_WO`` of a segmented object on the table.

    The frame matches the station's box models (``models/box*.sdf``: origin at
    the centre of the footprint on the table, ``+x`` from the front lip toward
    the hinge at the back, ``z`` up). The rule never looks at the lid angle, so a
    closed and an open lid give the same axes:

    1. Footprint: the ``xy`` points of the body, i.e. points no higher than
       ``body_height`` above the table (estimated by :func:`footprint_height` when
       None, which leaves out an open lid's overhang behind the hinge); its
       minimum-area rectangle (:func:`min_area_rectangle`).
    2. Axis: with ``long_axis="y"`` (default: the hinge runs along the long side),
       ``x_O`` lies along the rectangle's SHORT side; with ``long_axis="x"`` along
       the long side. ``z_O`` is the world z.
    3. Sign (front lip -> hinge), first rule that applies:

       - ``hinge_hint`` (a world ``xy`` direction from the front lip toward the
         hinge): ``x_O . hinge_hint >= 0``;
       - ``yaw_prior`` (the nominal yaw of ``O`` in the world, e.g. the middle of
         the scenario's ``yaw_range_deg``): the candidate nearest to it, i.e.
         ``x_O . (cos, sin)(yaw_prior) >= 0``; right whenever the true yaw is
         within 90 deg of the prior;
       - otherwise ``x_O . (centre - base_xy) >= 0``: ``x_O`` points away from
         the robot base (an object whose front lip faces the robot). This rule
         flips where ``x_O`` is perpendicular to the direction to the base, as in
         the station's scenarios (boxes at yaw 90 deg beside the line of sight
         from the base); a warning is issued within 15 deg of that: pass
         ``yaw_prior`` there.
    4. Origin: the rectangle's centre, at ``z = table_height``. With
       ``body_depth`` (the body's extent along ``x_O``, e.g. 0.2 m for box1) the
       origin is instead ``body_depth / 2`` in front of the footprint's back
       (hinge-side) edge: a closed lid overhanging the front wall (box1: 3.5 cm)
       then no longer moves the origin, which otherwise shifts forward by half
       the overhang while the lid is closed.

    The axis rule is unstable for a (nearly) square footprint: the sides should
    differ by a few centimetres more than the noise.

    Args:
        points: ``(N, 3)`` world points of the segmented object (table removed).
        table_height: world height of the table top.
        yaw_prior: nominal world yaw of ``O`` (radians) for the sign rule.
        long_axis: ``"y"`` or ``"x"``, the object axis along the footprint's long
            side.
        base_xy: world ``xy`` of the robot base (fallback sign rule).
        hinge_hint: optional world ``xy`` direction lip -> hinge (overrides the
            other sign rules).
        body_depth: optional body extent along ``x_O`` to anchor the origin on the
            back edge (see 4.).
        body_height: footprint cut above the table; None estimates it.
        slice_height: slice thickness for the estimate.
        quantile: passed to :func:`min_area_rectangle` (0 = exact hull; about
            0.005 for noisy clouds with outliers).

    Returns:
        :class:`ObjectPose` with ``yaw`` in ``(-pi, pi]``.
    """
    P = as_points(points)
    if len(P) < 3:
        raise ValueError(f"object_pose_from_points: need >= 3 points, got {len(P)}")
    if long_axis not in ("x", "y"):
        raise ValueError(f"long_axis must be 'x' or 'y', got {long_axis!r}")
    if body_height is None:
        body_height = footprint_height(P, table_height, slice_height)
    F = P[P[:, 2] <= table_height + body_height + 1e-9]
    if len(F) < 3:
        F = P
    rect = min_area_rectangle(F[:, :2], quantile)
    short_first = rect.size[0] <= rect.size[1]
    x_along_first = short_first if long_axis == "y" else not short_first
    if x_along_first:
        yaw, ext = rect.yaw, (rect.size[0], rect.size[1])
    else:
        yaw, ext = rect.yaw + np.pi / 2, (rect.size[1], rect.size[0])
    x_dir = np.array([np.cos(yaw), np.sin(yaw)])
    if hinge_hint is not None:
        ref = np.asarray(hinge_hint, dtype=np.float64).reshape(2)
    elif yaw_prior is not None:
        ref = np.array([np.cos(yaw_prior), np.sin(yaw_prior)])
    else:
        ref = rect.centre - np.asarray(base_xy, dtype=np.float64).reshape(2)
        cos = abs(float(x_dir @ ref)) / max(float(np.linalg.norm(ref)), 1e-12)
        if cos < np.sin(np.deg2rad(15.0)):
            warnings.warn(
                "object_pose_from_points: the object's x axis is within 15 deg of "
                "perpendicular to the direction from the robot base, where the "
                "base sign rule flips; pass yaw_prior (or hinge_hint)",
                stacklevel=2,
            )
    if float(x_dir @ ref) < 0:
        yaw += np.pi
        x_dir = -x_dir
    yaw = float(np.pi - np.mod(np.pi - yaw, 2 * np.pi))  # wrap to (-pi, pi]
    centre = rect.centre
    if body_depth is not None:
        back = centre + 0.5 * ext[0] * x_dir  # midpoint of the hinge-side edge
        centre = back - 0.5 * float(body_depth) * x_dir
    cx, cy = float(centre[0]), float(centre[1])
    size = np.array([ext[0], ext[1], float(P[:, 2].max() - table_height)])
    return ObjectPose(
        cx, cy, yaw, yaw_to_X_WO(cx, cy, yaw, table_height), size, float(body_height)
    )


def fit_circle(
    points_xy: np.ndarray, radius: float, iterations: int = 20
) -> np.ndarray:
    """The centre of the circle of ``radius`` nearest (least squares) to the
    points ``(N, 2)``, seen on any arc: Gauss-Newton from the algebraic
    (Kasa) fit's centre."""
    P = np.asarray(points_xy, dtype=np.float64)
    A = np.column_stack([2 * P, np.ones(len(P))])
    b = np.sum(P * P, axis=1)
    c = np.linalg.lstsq(A, b, rcond=None)[0][:2]
    for _ in range(iterations):
        d = P - c
        r = np.linalg.norm(d, axis=1)
        r = np.where(r > 1e-9, r, 1e-9)
        J = -d / r[:, None]
        step = np.linalg.lstsq(J, -(r - radius), rcond=None)[0]
        c = c + step
        if np.linalg.norm(step) < 1e-7:
            break
    return c


def to_object_frame(points: np.ndarray, X_WO: np.ndarray) -> np.ndarray:
    """Expresses world points in the object frame: ``p_O = R_WO^T (p_W - p_WO)``."""
    P = as_points(points)
    X = np.asarray(X_WO, dtype=np.float64)
    return (P - X[:3, 3]) @ X[:3, :3]


def from_object_frame(points_O: np.ndarray, X_WO: np.ndarray) -> np.ndarray:
    """Expresses object-frame points in the world: ``p_W = R_WO p_O + p_WO``."""
    P = as_points(points_O)
    X = np.asarray(X_WO, dtype=np.float64)
    return P @ X[:3, :3].T + X[:3, 3]


# -------------------------------------------------------------------------- actions
def pose_to_action(X_OE: np.ndarray, q_ref: np.ndarray | None = None) -> np.ndarray:
    """Pose(s) -> action vector(s) ``[x, y, z, qw, qx, qy, qz]`` (unit quaternion).

    Sign convention: by default ``qw >= 0`` (the rotation angle is taken in
    ``[0, pi]``). That is continuous except near half-turns (``qw`` near 0), where
    ``q`` and ``-q`` swap. Caution: a hand pointing down at the object is a half
    turn about a horizontal axis, so its ``qw`` is near 0; for such poses pass
    ``q_ref`` (e.g. the hand-down orientation ``[0, 1, 0, 0]``): the sign is then
    chosen with ``q . q_ref >= 0``, continuous for every rotation less than a half
    turn away from ``q_ref``. For trajectories, :func:`make_quaternions_continuous`
    is an alternative. On a tie (``q . q_ref == 0``) the first nonzero component
    of ``q`` is made positive.

    Args:
        X_OE: ``(4, 4)`` or ``(T, 4, 4)`` homogeneous pose(s).
        q_ref: optional ``(4,)`` reference quaternion ``wxyz`` (default
            ``[1, 0, 0, 0]``, i.e. ``qw >= 0``).

    Returns:
        ``(7,)`` or ``(T, 7)``.
    """
    X = np.asarray(X_OE, dtype=np.float64)
    single = X.ndim == 2
    X = X.reshape(-1, 4, 4)
    xyzw = Rotation.from_matrix(X[:, :3, :3]).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    ref = np.array([1.0, 0, 0, 0]) if q_ref is None else np.asarray(q_ref, float)
    ref = ref / np.linalg.norm(ref)
    dot = q @ ref
    tie = np.abs(dot) < 1e-12
    first = q[np.arange(len(q)), np.argmax(np.abs(q) > 1e-12, axis=1)]
    sign = np.where(tie, np.sign(first), np.sign(dot))
    sign[sign == 0] = 1.0
    q = q * sign[:, None]
    out = np.concatenate([X[:, :3, 3], q], axis=1)
    return out[0] if single else out


def action_to_pose(action: np.ndarray) -> np.ndarray:
    """Action vector(s) ``[x, y, z, qw, qx, qy, qz]`` -> ``(4, 4)`` / ``(T, 4, 4)``.

    The quaternion is normalised (either sign gives the same pose).
    """
    a = np.asarray(action, dtype=np.float64)
    single = a.ndim == 1
    a = a.reshape(-1, 7)
    norms = np.linalg.norm(a[:, 3:], axis=1)
    if np.any(norms < 1e-12):
        raise ValueError("action_to_pose: zero quaternion")
    q = a[:, 3:] / norms[:, None]
    X = np.tile(np.eye(4), (len(a), 1, 1))
    X[:, :3, :3] = Rotation.from_quat(
        np.concatenate([q[:, 1:], q[:, :1]], 1)
    ).as_matrix()
    X[:, :3, 3] = a[:, :3]
    return X[0] if single else X


def make_quaternions_continuous(q: np.ndarray) -> np.ndarray:
    """Flips signs along a ``(T, 4)`` quaternion sequence so neighbours agree.

    The first quaternion keeps its sign; each next one is negated when its dot
    product with the previous (already fixed) one is negative.
    """
    Q = np.array(q, dtype=np.float64, copy=True)
    if Q.ndim != 2 or Q.shape[1] != 4:
        raise ValueError(f"expected (T, 4) quaternions, got {Q.shape}")
    for t in range(1, len(Q)):
        if Q[t] @ Q[t - 1] < 0:
            Q[t] = -Q[t]
    return Q
