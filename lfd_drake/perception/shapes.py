"""Synthetic point clouds for pretraining the point cloud autoencoder (numpy only).

ShapeNet is not reachable here, so the PCAE is pretrained on clouds generated from
simple surface models: boxes with a hinged lid at random angles and sizes (the
project's own object family), plus primitives (boxes, cylinders, spheres,
octagonal prisms, open-top containers) with random dimensions and poses.

Every cloud is in the object frame ``O`` of :mod:`lfd_drake.perception.pose`
(``z`` up, the table at ``z = 0``, origin at the centre of the footprint), which is
the station's box model frame: a lid box has its front lip at ``x = -depth / 2``
and its hinge on the back top edge at ``x = +depth / 2``; the lid opens about
``+y`` (lid angle 0 = closed), its front rising. Only what a camera at
``viewpoint`` would see is kept: surfaces are sampled by area, back faces are
culled and a coarse z-buffer drops occluded points (e.g. the inside of a box
under its closed lid).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry import resample_points

__all__ = [
    "DEFAULT_VIEWPOINT",
    "PRIMITIVE_KINDS",
    "ShapeCorpus",
    "lid_box_cloud",
    "make_corpus",
    "primitive_cloud",
    "random_viewpoint",
]

#: The station camera (``diagrams/box1.scenario.yaml``) seen from box1 at its
#: nominal pose: 0.95 m in front of the lip and 0.8 m up, in ``O``.
DEFAULT_VIEWPOINT = (-0.95, 0.0, 0.80)
PRIMITIVE_KINDS = ("box", "cylinder", "sphere", "octagon", "container")


# ------------------------------------------------------------------ surface models
class _Mesh:
    """A bag of triangles with outward normals (one per triangle)."""

    def __init__(self) -> None:
        self.tris: list[np.ndarray] = []  # each (k, 3, 3)
        self.normals: list[np.ndarray] = []  # each (k, 3)

    def quad(self, o, u, v, normal) -> None:
        o, u, v = (np.asarray(a, dtype=np.float64) for a in (o, u, v))
        t = np.array([[o, o + u, o + u + v], [o, o + u + v, o + v]])
        n = np.asarray(normal, dtype=np.float64)
        self.tris.append(t)
        self.normals.append(np.tile(n / np.linalg.norm(n), (2, 1)))

    def triangles(self, tris: np.ndarray, normals: np.ndarray) -> None:
        self.tris.append(np.asarray(tris, dtype=np.float64))
        self.normals.append(np.asarray(normals, dtype=np.float64))

    def box(self, lo, hi, faces: str = "xXyYzZ") -> None:
        """Axis-aligned box faces (x/X = min/max x face, ...), outward normals."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        d = hi - lo
        ex, ey, ez = np.diag(d)
        if "x" in faces:
            self.quad(lo, ey, ez, (-1, 0, 0))
        if "X" in faces:
            self.quad(lo + ex, ey, ez, (1, 0, 0))
        if "y" in faces:
            self.quad(lo, ex, ez, (0, -1, 0))
        if "Y" in faces:
            self.quad(lo + ey, ex, ez, (0, 1, 0))
        if "z" in faces:
            self.quad(lo, ex, ey, (0, 0, -1))
        if "Z" in faces:
            self.quad(lo + ez, ex, ey, (0, 0, 1))

    def transform(self, R: np.ndarray, t: np.ndarray, start: int = 0) -> None:
        """Applies ``p -> R p + t`` to the parts added since index ``start``."""
        for i in range(start, len(self.tris)):
            self.tris[i] = self.tris[i] @ R.T + t
            self.normals[i] = self.normals[i] @ R.T

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points uniformly by area, with their normals; also the total area."""
        T = np.concatenate(self.tris)
        N = np.concatenate(self.normals)
        area = 0.5 * np.linalg.norm(
            np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1
        )
        idx = rng.choice(len(T), n, p=area / area.sum())
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        a, b, c = T[idx, 0], T[idx, 1], T[idx, 2]
        P = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
        return P, N[idx], float(area.sum())


def _prism(mesh: _Mesh, k: int, radius: float, height: float, top: bool, inner=None):
    """A k-sided prism standing on z = 0 (side walls, optional top cap).

    With ``inner=(radius_in, floor)`` it is an open container: inner walls with
    inward normals, an inner floor and a rim instead of the top cap.
    """
    phi = 2 * np.pi * (np.arange(k) + 0.5) / k
    ring = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    nxt = np.roll(ring, -1, axis=0)
    mid = 0.5 * (ring + nxt)
    out_n = mid / np.linalg.norm(mid, axis=1, keepdims=True)  # facet normals
    out_n3 = np.concatenate([out_n, np.zeros((k, 1))], axis=1)

    def walls(r: float, z0: float, z1: float, sign: float) -> None:
        a = np.concatenate([r * ring, np.full((k, 1), z0)], axis=1)
        b = np.concatenate([r * nxt, np.full((k, 1), z0)], axis=1)
        dz = np.array([0.0, 0.0, z1 - z0])
        t1 = np.stack([a, b, b + dz], axis=1)
        t2 = np.stack([a, b + dz, a + dz], axis=1)
        mesh.triangles(
            np.concatenate([t1, t2]), np.concatenate([out_n3, out_n3]) * sign
        )

    def disk(r: float, z: float) -> None:
        c = np.array([0.0, 0.0, z])
        a = np.concatenate([r * ring, np.full((k, 1), z)], axis=1)
        b = np.concatenate([r * nxt, np.full((k, 1), z)], axis=1)
        mesh.triangles(
            np.stack([np.tile(c, (k, 1)), a, b], axis=1), np.tile([0, 0, 1.0], (k, 1))
        )

    walls(radius, 0.0, height, 1.0)
    if inner is None:
        if top:
            disk(radius, height)
        return
    r_in, floor = inner
    walls(r_in, floor, height, -1.0)
    disk(r_in, floor)
    a_o = np.concatenate([radius * ring, np.full((k, 1), height)], axis=1)
    b_o = np.concatenate([radius * nxt, np.full((k, 1), height)], axis=1)
    a_i = np.concatenate([r_in * ring, np.full((k, 1), height)], axis=1)
    b_i = np.concatenate([r_in * nxt, np.full((k, 1), height)], axis=1)
    up = np.tile([0, 0, 1.0], (k, 1))
    mesh.triangles(np.stack([a_i, a_o, b_o], axis=1), up)
    mesh.triangles(np.stack([a_i, b_o, b_i], axis=1), up)


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------- visibility
def _visible(
    P: np.ndarray,
    N: np.ndarray,
    viewpoint: np.ndarray,
    target: np.ndarray,
    spacing: float,
) -> np.ndarray:
    """Mask of points a pinhole camera at ``viewpoint`` looking at ``target`` sees.

    Back faces are culled, then a z-buffer with pixels about three sample spacings
    wide keeps, per pixel, the points within a pixel's depth of the nearest one.
    """
    eye = np.asarray(viewpoint, dtype=np.float64)
    to_eye = eye - P
    front = np.einsum("ij,ij->i", N, to_eye) > 0
    f = target - eye
    f = f / np.linalg.norm(f)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(f, up)
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    D = P - eye
    depth = D @ f
    ok = front & (depth > 1e-6)
    dist = float(np.median(depth[ok])) if np.any(ok) else 1.0
    pix = 3.0 * spacing / dist  # ~9 samples a pixel: no leaks through holes
    tol = max(0.004, pix * dist)
    u = np.floor((D @ right) / np.maximum(depth, 1e-6) / pix).astype(np.int64)
    v = np.floor((D @ up) / np.maximum(depth, 1e-6) / pix).astype(np.int64)
    idx = np.flatnonzero(ok)
    key = (u[idx] - u[idx].min()) * (v[idx].max() - v[idx].min() + 1) + (
        v[idx] - v[idx].min()
    )
    order = np.lexsort((depth[idx], key))
    ks = key[order]
    starts = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
    group_min = np.repeat(depth[idx][order][starts], np.diff(np.r_[starts, len(ks)]))
    keep = np.zeros(len(P), dtype=bool)
    keep[idx[order]] = depth[idx][order] <= group_min + tol
    return keep


def _render(
    mesh: _Mesh,
    rng: np.random.Generator,
    viewpoint,
    target,
    n_points: int,
    noise: float,
    oversample: int,
    min_z: float,
) -> np.ndarray:
    n_samples = max(oversample * n_points, 4000)
    P, N, area = mesh.sample(n_samples, rng)
    spacing = np.sqrt(area / n_samples)
    if viewpoint is not None:
        vis = _visible(
            P, N, np.asarray(viewpoint, float), np.asarray(target, float), spacing
        )
        P = P[vis]
    if noise > 0:
        P = P + rng.normal(0.0, noise, P.shape)
    P = P[P[:, 2] >= min_z]
    if len(P) == 0:
        raise ValueError("no visible points; check the viewpoint")
    return resample_points(P, n_points, seed=int(rng.integers(2**31)))


# -------------------------------------------------------------------------- clouds
def lid_box_cloud(
    seed: int | np.random.Generator = 0,
    size: tuple[float, float, float] = (0.20, 0.30, 0.125),
    lid_angle: float = 0.0,
    *,
    wall: float = 0.01,
    lid_thickness: float = 0.01,
    lid_front_overhang: float = 0.035,
    lid_side_overhang: float = 0.01,
    tab: float = 0.008,
    viewpoint: tuple[float, float, float] | None = DEFAULT_VIEWPOINT,
    n_points: int = 2048,
    noise: float = 0.001,
    oversample: int = 8,
    min_z: float = 0.0,
) -> np.ndarray:
    """Cloud of an open-top box with a lid hinged on its back top edge, in ``O``.

    The geometry follows ``models/box1.sdf`` (the defaults are box1's): body
    walls from the table to ``height``; the hinge on the back top edge at
    ``x = +depth / 2``; the closed lid lies on top, from the hinge forward past
    the front wall (``x = -depth / 2``) by ``lid_front_overhang`` and past the side
    walls by ``lid_side_overhang``; opening rotates the lid about ``+y`` by
    ``lid_angle``, so the front lip rises and, beyond 90 deg, the lid leans back
    over the hinge.

    Args:
        seed: seed or generator.
        size: ``(depth along x, width along y, height)`` of the body (metres).
        lid_angle: 0 closed, increasing as the front lip rises (up to ~2 rad).
        wall: wall and floor thickness.
        lid_thickness: thickness of the lid slab.
        lid_front_overhang: how far the closed lid reaches past the front wall.
        lid_side_overhang: how far the lid reaches past each side wall.
        tab: height of a 2 cm deep tab under the lid's front edge (0 = none).
        viewpoint: camera position in ``O`` (None keeps all surfaces, no culling).
        n_points: size of the returned cloud.
        noise: standard deviation of Gaussian noise per coordinate.
        oversample: surface samples per returned point before visibility.
        min_z: drop points below this height (e.g. the table-removal tolerance).

    Returns:
        ``(n_points, 3)`` float64 points.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    d, w, h = size
    m = _Mesh()
    m.box((-d / 2, -w / 2, 0), (d / 2, w / 2, h), "xXyY")  # outer walls
    lo_i = np.array([-d / 2 + wall, -w / 2 + wall, wall])
    hi_i = np.array([d / 2 - wall, w / 2 - wall, h])
    # inner walls face into the cavity (normals opposite to the box's outward ones)
    di = hi_i - lo_i
    m.quad(lo_i, (0, di[1], 0), (0, 0, di[2]), (1, 0, 0))
    m.quad(lo_i + (di[0], 0, 0), (0, di[1], 0), (0, 0, di[2]), (-1, 0, 0))
    m.quad(lo_i, (di[0], 0, 0), (0, 0, di[2]), (0, 1, 0))
    m.quad(lo_i + (0, di[1], 0), (di[0], 0, 0), (0, 0, di[2]), (0, -1, 0))
    m.quad(lo_i, (di[0], 0, 0), (0, di[1], 0), (0, 0, 1))  # inner floor
    # rim: four strips on top of the walls
    m.quad((-d / 2, -w / 2, h), (d, 0, 0), (0, wall, 0), (0, 0, 1))
    m.quad((-d / 2, w / 2 - wall, h), (d, 0, 0), (0, wall, 0), (0, 0, 1))
    m.quad((-d / 2, -w / 2 + wall, h), (wall, 0, 0), (0, w - 2 * wall, 0), (0, 0, 1))
    m.quad(
        (d / 2 - wall, -w / 2 + wall, h), (wall, 0, 0), (0, w - 2 * wall, 0), (0, 0, 1)
    )
    # lid in its hinge frame (origin on the hinge line, lid along -x), then rotated
    start = len(m.tris)
    L = d + lid_front_overhang
    wl = w + 2 * lid_side_overhang
    m.box((-L, -wl / 2, 0), (0, wl / 2, lid_thickness))
    if tab > 0:
        m.box((-L, -wl / 8, -tab), (-L + 0.02, wl / 8, 0), "xXyYz")
    c, s = np.cos(lid_angle), np.sin(lid_angle)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about +y
    m.transform(R, np.array([d / 2, 0.0, h]), start)
    target = (0.0, 0.0, 0.5 * h)
    return _render(m, rng, viewpoint, target, n_points, noise, oversample, min_z)


def primitive_cloud(
    seed: int | np.random.Generator = 0,
    kind: str = "box",
    *,
    dims: tuple[float, ...] | None = None,
    yaw: float | None = None,
    offset_xy: tuple[float, float] | None = None,
    viewpoint: tuple[float, float, float] | None = DEFAULT_VIEWPOINT,
    n_points: int = 2048,
    noise: float = 0.001,
    oversample: int = 8,
    min_z: float = 0.0,
) -> np.ndarray:
    """Cloud of a primitive resting on the table, in ``O``.

    Kinds and their ``dims`` (random when None):

    - ``"box"``: ``(sx, sy, sz)``; ``"octagon"``: ``(radius, height)`` (octagonal
      prism, circumradius); ``"cylinder"``: ``(radius, height)`` (48-gon);
      ``"sphere"``: ``(radius,)``; ``"container"``: ``(radius, height, sides)``, an
      open-top bowl/bin with 4 to 48 sides.

    ``yaw`` (about z) and ``offset_xy`` are random when None (full turn, +-2 cm).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    m = _Mesh()
    if kind == "box":
        sx, sy, sz = dims or rng.uniform([0.05, 0.05, 0.03], [0.35, 0.35, 0.30])
        m.box((-sx / 2, -sy / 2, 0), (sx / 2, sy / 2, sz), "xXyYZ")
        h = sz
    elif kind in ("octagon", "cylinder"):
        r, h = dims or rng.uniform([0.04, 0.03], [0.18, 0.30])
        _prism(m, 8 if kind == "octagon" else 48, r, h, top=True)
    elif kind == "container":
        if dims is None:
            r, h = rng.uniform([0.06, 0.04], [0.18, 0.20])
            sides = int(rng.choice([4, 6, 8, 48]))
        else:
            r, h, sides = dims
        _prism(m, int(sides), r, h, top=False, inner=(0.93 * r, 0.1 * h))
    elif kind == "sphere":
        (r,) = dims or (rng.uniform(0.03, 0.15),)
        h = 2 * r
        k = 24
        # UV sphere: latitude bands of quads as triangles
        th = np.linspace(0, np.pi, k + 1)
        ph = np.linspace(0, 2 * np.pi, 2 * k + 1)
        T, Pm = np.meshgrid(th, ph, indexing="ij")
        V = r * np.stack(
            [np.sin(T) * np.cos(Pm), np.sin(T) * np.sin(Pm), np.cos(T)], -1
        )
        V[..., 2] += r
        a, b = V[:-1, :-1], V[1:, :-1]
        c, d = V[1:, 1:], V[:-1, 1:]
        tris = np.concatenate([np.stack([a, b, c], -2), np.stack([a, c, d], -2)])
        tris = tris.reshape(-1, 3, 3)
        cen = tris.mean(axis=1) - [0, 0, r]
        m.triangles(
            tris, cen / np.maximum(np.linalg.norm(cen, axis=1, keepdims=True), 1e-12)
        )
    else:
        raise ValueError(f"kind must be one of {PRIMITIVE_KINDS}, got {kind!r}")
    yaw = rng.uniform(-np.pi, np.pi) if yaw is None else yaw
    off = rng.uniform(-0.02, 0.02, 2) if offset_xy is None else np.asarray(offset_xy)
    m.transform(_rot_z(yaw), np.array([off[0], off[1], 0.0]))
    target = (off[0], off[1], 0.5 * h)
    return _render(m, rng, viewpoint, target, n_points, noise, oversample, min_z)


def random_viewpoint(
    rng: np.random.Generator,
    azimuth_range: tuple[float, float] = (-1.75, 1.75),
    elevation_range: tuple[float, float] = (0.45, 1.2),
    distance_range: tuple[float, float] = (0.7, 1.5),
) -> np.ndarray:
    """A camera position in ``O`` on the front side.

    Azimuth 0 is straight in front (along ``-x_O``, where the station's camera is:
    :data:`DEFAULT_VIEWPOINT`), positive toward ``+y_O``; elevation above the table.
    """
    az = rng.uniform(*azimuth_range)
    el = rng.uniform(*elevation_range)
    r = rng.uniform(*distance_range)
    return r * np.array([-np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


class ShapeCorpus(NamedTuple):
    """A pretraining corpus: clouds plus what generated them (for probes)."""

    clouds: np.ndarray  # (n, n_points, 3) float32
    kinds: list[str]  # "lid_box" or a primitive kind
    lid_angles: np.ndarray  # (n,), NaN for primitives
    sizes: np.ndarray  # (n, 3) bounding extents (x, y, z) of each cloud


def make_corpus(
    n_clouds: int,
    n_points: int = 2048,
    seed: int = 0,
    lid_box_fraction: float = 0.5,
    noise_range: tuple[float, float] = (0.0, 0.002),
    max_lid_angle: float = 2.0,
    pose_jitter: tuple[float, float] = (0.01, 0.07),
    min_z: float = 0.0,
) -> ShapeCorpus:
    """Generates ``n_clouds`` clouds; cloud ``i`` depends only on ``(seed, i)``.

    Lid boxes: depth 0.12-0.30 m, width at least the depth (long side along
    ``y_O``, matching ``long_axis="y"``), up to 0.42 m, height 0.06-0.20 m, lid
    angle uniform in ``[0, max_lid_angle]``, lid overhangs up to 4 cm at the front
    and 1.5 cm at the sides, a tab half the time, and a small pose
    error (``pose_jitter`` = xy std in metres, yaw std in radians) as left by the
    pose estimate. Primitives: kinds from :data:`PRIMITIVE_KINDS`, random sizes
    and yaw. Viewpoints from :func:`random_viewpoint`.
    """
    clouds = np.empty((n_clouds, n_points, 3), dtype=np.float32)
    kinds: list[str] = []
    angles = np.full(n_clouds, np.nan)
    for i in range(n_clouds):
        rng = np.random.default_rng([seed, i])
        noise = rng.uniform(*noise_range)
        view = random_viewpoint(rng)
        if rng.random() < lid_box_fraction:
            d = rng.uniform(0.12, 0.30)
            w = rng.uniform(d, max(d, 0.42))
            h = rng.uniform(0.06, 0.20)
            a = rng.uniform(0.0, max_lid_angle)
            P = lid_box_cloud(
                rng,
                (d, w, h),
                a,
                wall=rng.uniform(0.004, 0.012),
                lid_thickness=rng.uniform(0.005, 0.015),
                lid_front_overhang=rng.uniform(0.0, 0.04),
                lid_side_overhang=rng.uniform(0.0, 0.015),
                tab=rng.uniform(0.004, 0.012) if rng.random() < 0.5 else 0.0,
                viewpoint=view,
                n_points=n_points,
                noise=noise,
                min_z=min_z,
            )
            yaw = rng.normal(0.0, pose_jitter[1])
            P = P @ _rot_z(yaw).T + np.r_[rng.normal(0.0, pose_jitter[0], 2), 0.0]
            kinds.append("lid_box")
            angles[i] = a
        else:
            kind = str(rng.choice(PRIMITIVE_KINDS))
            P = primitive_cloud(
                rng, kind, viewpoint=view, n_points=n_points, noise=noise, min_z=min_z
            )
            kinds.append(kind)
        clouds[i] = P
    sizes = clouds.max(axis=1) - clouds.min(axis=1)
    return ShapeCorpus(clouds, kinds, angles, sizes.astype(np.float64))
