"""Global 3-D descriptors of a segmented object cloud: VFH and GASD (thesis 6.2).

Drake-free numpy + scipy. Both take the object's points (N, 3) in any frame; VFH
also takes the viewpoint (the camera's position) in the same frame.

**Normals** (:func:`estimate_normals`): PCA of the ``k`` nearest neighbours (the
eigenvector of the smallest eigenvalue of their covariance), flipped to face the
viewpoint, as PCL's ``NormalEstimation`` does. (open3d installs as a ~400 MB
wheel; the numpy version avoids it and gives the same normals up to the
neighbourhood choice.)

**VFH** (Rusu, Bradski, Thibaux, Hsu, "Fast 3D recognition and pose using the
Viewpoint Feature Histogram", IROS 2010), 308 bins as in PCL's ``VFHSignature308``:

* the *extended FPFH* part: for every point ``p_i`` (normal ``n_i``) the Darboux
  frame pair features against the centroid ``c`` with the mean normal ``n_c`` as
  the source: ``u = n_c``, ``v = u x (p_i - c) / d``, ``w = u x v``; ``alpha = v .
  n_i``, ``phi = u . (p_i - c) / d``, ``theta = atan2(w . n_i, u . n_i)`` and the
  distance ``d = |p_i - c|`` (divided by the largest ``d``, so the histogram is
  scale-free); 45 bins each (4 x 45 = 180), each sub-histogram normalised to sum
  to 100 (PCL's percentage convention);
* the *viewpoint* part: 128 bins of the cosine of the angle between each normal
  and the direction from the centroid to the viewpoint, summing to 100.

VFH is invariant to a rigid motion of the cloud together with the viewpoint, and
(by design, the paper's point) changes when the object turns relative to the
viewpoint.

**GASD** (Lima, Teichrieb, "An efficient global point cloud descriptor for object
recognition and pose estimation", SIBGRAPI 2016), shape part, 512 bins as PCL's
``GASDSignature512`` default (half grid size 4, one histogram bin per cell):

* the *global reference frame*: the centroid and the eigenvectors of the covariance
  of the points; ``x`` along the largest-eigenvalue eigenvector, ``z`` along the
  smallest, ``y = z x x``. The paper leaves the eigenvectors' signs open; here the
  two axes along which the points are most skewed point to their positive third
  moment and the third axis completes a right-handed frame (a sign read off a
  nearly symmetric axis, such as a box's width, would flip between two samplings
  of the same object), so the frame is unique for a generic shape;
* the points in that frame are scaled by their largest absolute coordinate into the
  cube ``[-1, 1]^3``, split into 8 x 8 x 8 cells; each point adds to the cells
  around it with trilinear weights (PCL's default interpolation); the grid is
  normalised by the number of points.

GASD is invariant to any rigid motion of the cloud (and to its scale).

Both are deterministic given the points (and viewpoint); the clouds are first
brought to at most ``max_points`` points with :func:`resample_points`'s seeded draw,
which depends only on the point count, so the rigid invariances hold exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from lfd_drake.perception.geometry import as_points, resample_points

__all__ = [
    "GASD_DIM",
    "VFH_DIM",
    "VFH_FPFH_BINS",
    "VFH_VIEWPOINT_BINS",
    "estimate_normals",
    "gasd",
    "gasd_reference_frame",
    "vfh",
]

#: Bins of each of VFH's four extended-FPFH sub-histograms (Rusu et al. 2010).
VFH_FPFH_BINS = 45
#: Bins of VFH's viewpoint component.
VFH_VIEWPOINT_BINS = 128
#: VFH length: 4 x 45 + 128 (PCL's VFHSignature308).
VFH_DIM = 4 * VFH_FPFH_BINS + VFH_VIEWPOINT_BINS
#: GASD shape grid cells per axis (PCL's default half grid size 4).
GASD_GRID = 8
#: GASD shape-only length: 8^3 (PCL's GASDSignature512).
GASD_DIM = GASD_GRID**3
#: Default neighbourhood size of the PCA normals.
NORMAL_NEIGHBOURS = 16
#: Default cap on the number of points a descriptor is computed from.
MAX_POINTS = 2048


def _prepare(points: np.ndarray, max_points: int, seed: int) -> np.ndarray:
    P = as_points(points)
    if len(P) < 4:
        raise ValueError(f"a descriptor needs at least 4 points, got {len(P)}")
    if len(P) > max_points:
        P = resample_points(P, max_points, seed=seed)
    return P


def estimate_normals(
    points: np.ndarray,
    viewpoint: np.ndarray | None = None,
    k: int = NORMAL_NEIGHBOURS,
) -> np.ndarray:
    """Unit normals (N, 3) by PCA of the ``k`` nearest neighbours of each point.

    With ``viewpoint`` (3,), each normal is flipped to face it (``n . (v - p) >=
    0``); without, the signs are whatever the eigen-solver gives.
    """
    P = as_points(points)
    if len(P) < 3:
        raise ValueError(f"normals need at least 3 points, got {len(P)}")
    k = int(min(max(3, k), len(P)))
    _, idx = cKDTree(P).query(P, k=k)
    nbrs = P[idx]  # (N, k, 3)
    centred = nbrs - nbrs.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred) / k
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    if viewpoint is not None:
        v = np.asarray(viewpoint, dtype=float).reshape(3)
        flip = np.einsum("ni,ni->n", normals, v - P) < 0
        normals[flip] *= -1.0
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def _hist(values: np.ndarray, lo: float, hi: float, bins: int) -> np.ndarray:
    """Histogram in percent of the values (PCL's 100 / N increments)."""
    idx = np.floor((values - lo) / (hi - lo) * bins).astype(np.int64)
    idx = np.clip(idx, 0, bins - 1)
    return np.bincount(idx, minlength=bins).astype(float) * (100.0 / len(values))


def vfh(
    points: np.ndarray,
    viewpoint: np.ndarray,
    normals: np.ndarray | None = None,
    *,
    k: int = NORMAL_NEIGHBOURS,
    max_points: int = MAX_POINTS,
    seed: int = 0,
) -> np.ndarray:
    """The 308-bin Viewpoint Feature Histogram of a cloud seen from ``viewpoint``.

    ``normals`` (N, 3) may be given (they are then used as they are, and
    ``max_points`` does not apply); otherwise :func:`estimate_normals` computes them
    facing the viewpoint. Returns float64 (308,), each of the five sub-histograms
    summing to 100.
    """
    v = np.asarray(viewpoint, dtype=float).reshape(3)
    if normals is None:
        P = _prepare(points, max_points, seed)
        N = estimate_normals(P, v, k)
    else:
        P = as_points(points)
        N = np.asarray(normals, dtype=float)
        if N.shape != P.shape:
            raise ValueError(f"normals: shape {N.shape}, points {P.shape}")
    c = P.mean(axis=0)
    n_c = N.mean(axis=0)
    if np.linalg.norm(n_c) < 1e-9:
        raise ValueError("vfh: the normals cancel out (no mean direction)")
    u = n_c / np.linalg.norm(n_c)
    diff = P - c
    d = np.linalg.norm(diff, axis=1)
    ok = d > 1e-12
    diff, d, N_ok = diff[ok], d[ok], N[ok]
    dirs = diff / d[:, None]
    vv = np.cross(u, dirs)
    vn = np.linalg.norm(vv, axis=1, keepdims=True)
    vv = vv / np.maximum(vn, 1e-12)
    w = np.cross(u, vv)
    alpha = np.einsum("ni,ni->n", vv, N_ok)
    phi = dirs @ u
    theta = np.arctan2(np.einsum("ni,ni->n", w, N_ok), N_ok @ u)
    dist = d / d.max()
    b = VFH_FPFH_BINS
    view = v - c
    view = view / max(np.linalg.norm(view), 1e-12)
    cos_view = N @ view
    return np.concatenate(
        [
            _hist(alpha, -1.0, 1.0, b),
            _hist(phi, -1.0, 1.0, b),
            _hist(theta, -np.pi, np.pi, b),
            _hist(dist, 0.0, 1.0, b),
            _hist(cos_view, -1.0, 1.0, VFH_VIEWPOINT_BINS),
        ]
    )


def gasd_reference_frame(points: np.ndarray) -> np.ndarray:
    """GASD's global reference frame ``X_WG`` (4x4) of a cloud (see the module doc).

    Columns of the rotation: ``x`` (largest variance), ``y``, ``z`` (smallest
    variance), right-handed; origin at the centroid. Signs: positive third
    moment along the two most skewed axes.
    """
    P = as_points(points)
    c = P.mean(axis=0)
    Q = P - c
    _, vecs = np.linalg.eigh(Q.T @ Q / len(Q))
    E = vecs[:, ::-1].copy()  # columns x (largest variance), y, z (smallest)
    L = Q @ E
    skew = np.mean(L**3, axis=0) / np.maximum(np.std(L, axis=0), 1e-12) ** 3
    # The two most skewed axes point to their positive third moment; the third
    # completes a right-handed frame (a sign read off a near-symmetric axis
    # would flip between two samplings of the same shape).
    order = np.argsort(-np.abs(skew))
    for i in order[:2]:
        if skew[i] < 0:
            E[:, i] *= -1.0
    if np.linalg.det(E) < 0:
        E[:, order[2]] *= -1.0
    x, y, z = E.T
    X = np.eye(4)
    X[:3, :3] = np.stack([x, y, z], axis=1)
    X[:3, 3] = c
    return X


def gasd(
    points: np.ndarray,
    *,
    grid: int = GASD_GRID,
    max_points: int = MAX_POINTS,
    seed: int = 0,
) -> np.ndarray:
    """The shape GASD (``grid**3`` bins, 512 by default) of a cloud.

    The points in the reference frame of :func:`gasd_reference_frame`, scaled into
    ``[-1, 1]^3``, are spread over the grid with trilinear weights; the result
    (float64, C order over x, y, z cells) sums to 1.
    """
    P = _prepare(points, max_points, seed)
    X = gasd_reference_frame(P)
    L = (P - X[:3, 3]) @ X[:3, :3]
    scale = np.abs(L).max()
    if scale < 1e-12:
        raise ValueError("gasd: all points coincide")
    # Cell coordinates with cell centres at integers 0..grid-1.
    s = (L / scale + 1.0) * 0.5 * grid - 0.5
    s = np.clip(s, 0.0, grid - 1.0)
    i0 = np.minimum(np.floor(s).astype(np.int64), grid - 2)
    f = s - i0
    hist = np.zeros((grid, grid, grid))
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1.0 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1.0 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1.0 - f[:, 2]
                np.add.at(
                    hist,
                    (i0[:, 0] + dx, i0[:, 1] + dy, i0[:, 2] + dz),
                    wx * wy * wz,
                )
    return hist.reshape(-1) / len(P)
