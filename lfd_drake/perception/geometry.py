"""Drake-free point cloud geometry: cropping, table removal, clustering, object pose.

Everything here is plain numpy/scipy so it can be tested and reused without Drake.

Conventions
-----------
- Points are ``(N, 3)`` float arrays in the world frame ``W`` (z up). Drake's
  ``PointCloud.xyzs()`` is ``(3, N)``: convert it with :func:`points_from_xyzs`
  (transposes and drops non-finite points). Functions here reject a ``(3, N)``
  array with ``N != 3`` instead of guessing.
- The table top is the horizontal plane ``z = table_height``.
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
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.transform import Rotation

__all__ = [
    "ObjectPose",
    "Rectangle",
    "action_to_pose",
    "as_points",
    "crop_workspace",
    "euclidean_cluster_labels",
    "euclidean_clusters",
    "fit_plane_ransac",
    "footprint_height",
    "from_object_frame",
    "inside_xy_hull",
    "make_quaternions_continuous",
    "mask_window",
    "min_area_rectangle",
    "object_pose_from_points",
    "pick_object_cluster",
    "points_from_xyzs",
    "pose_to_action",
    "remove_nonfinite",
    "remove_table_plane",
    "resample_points",
    "segment_object",
    "segmentation_iou",
    "to_object_frame",
    "voxel_downsample",
    "yaw_to_X_WO",
]


# --------------------------------------------------------------------------- basics
def as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """Returns ``points`` as a float64 ``(N, 3)`` array (no copy when possible).

    Raises:
        ValueError: if the array is not ``(N, 3)``; a ``(3, N)`` array (Drake's
            layout) gets a message pointing to :func:`points_from_xyzs`.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim == 2 and P.shape[1] == 3:
        return P
    if P.ndim == 2 and P.shape[0] == 3:
        raise ValueError(
            f"{name}: expected an (N, 3) array, got {P.shape}; this looks like "
            "Drake's (3, N) layout, use points_from_xyzs() or transpose it"
        )
    raise ValueError(f"{name}: expected an (N, 3) array, got shape {P.shape}")


def points_from_xyzs(xyzs: np.ndarray) -> np.ndarray:
    """Converts Drake's ``(3, N)`` ``PointCloud.xyzs()`` to finite ``(N, 3)`` points."""
    X = np.asarray(xyzs, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] != 3:
        raise ValueError(f"xyzs: expected a (3, N) array, got shape {X.shape}")
    return remove_nonfinite(X.T)


def remove_nonfinite(points: np.ndarray) -> np.ndarray:
    """Drops rows with a NaN or infinite coordinate (depth-camera holes)."""
    P = as_points(points)
    return P[np.isfinite(P).all(axis=1)]


def crop_workspace(
    points: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    return_mask: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Keeps the points inside the axis-aligned box ``lower <= p <= upper``.

    Args:
        points: ``(N, 3)`` points.
        lower, upper: ``(3,)`` box corners (inclusive), same frame as the points.
        return_mask: also return the boolean ``(N,)`` mask of kept points.
    """
    P = as_points(points)
    lo = np.asarray(lower, dtype=np.float64).reshape(3)
    hi = np.asarray(upper, dtype=np.float64).reshape(3)
    if np.any(lo > hi):
        raise ValueError(f"crop_workspace: lower {lo} exceeds upper {hi}")
    mask = np.all((lo <= P) & (hi >= P), axis=1)
    return (P[mask], mask) if return_mask else P[mask]


def remove_table_plane(
    points: np.ndarray,
    table_height: float,
    tolerance: float = 0.01,
    return_mask: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Drops the table top and everything below it, with a known table height.

    Keeps points with ``z > table_height + tolerance``. Points of the object within
    ``tolerance`` of the table go too (the bottom of its walls); the pose estimate
    does not need them.

    Args:
        points: ``(N, 3)`` world points (z up).
        table_height: height of the table top in the world frame.
        tolerance: thickness of the removed band above the table (metres).
        return_mask: also return the boolean ``(N,)`` mask of kept points.
    """
    P = as_points(points)
    mask = P[:, 2] > table_height + tolerance
    return (P[mask], mask) if return_mask else P[mask]


def fit_plane_ransac(
    points: np.ndarray,
    n_iters: int = 200,
    threshold: float = 0.005,
    seed: int = 0,
    max_score_points: int = 5000,
) -> tuple[np.ndarray, float, np.ndarray]:
    """Fits the dominant plane ``normal . p = offset`` with RANSAC + least squares.

    For when the table height is unknown. Hypotheses are vectorised; the best one
    (most inliers within ``threshold``) is refined by a least-squares (SVD) fit to
    its inliers and the inliers are recomputed.

    Args:
        points: ``(N, 3)`` points, ``N >= 3``.
        n_iters: number of 3-point hypotheses.
        threshold: inlier distance to the plane (metres).
        seed: seed of the hypothesis sampler (deterministic).
        max_score_points: hypotheses are counted on a seeded random subset of this
            many points (all points when fewer); the refit uses every point.

    Returns:
        ``(normal, offset, inliers)``: unit ``(3,)`` normal oriented with
        ``normal[2] >= 0`` (up for a table), scalar offset, boolean ``(N,)`` mask.
    """
    P = as_points(points)
    n = len(P)
    if n < 3:
        raise ValueError(f"fit_plane_ransac: need at least 3 points, got {n}")
    rng = np.random.default_rng(seed)
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(n_iters)])
    a, b, c = P[idx[:, 0]], P[idx[:, 1]], P[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    good = norms > 1e-12
    if not np.any(good):
        raise ValueError("fit_plane_ransac: all sampled triples are degenerate")
    normals = normals[good] / norms[good, None]
    offsets = np.einsum("ij,ij->i", normals, a[good])
    # hypotheses are scored on at most ``max_score_points`` points, then refined on all
    S = (
        P
        if n <= max_score_points
        else P[rng.choice(n, max_score_points, replace=False)]
    )
    best_count, best = -1, 0
    chunk = max(1, int(4e6 // len(S)))
    for start in range(0, len(normals), chunk):
        d = np.abs(
            S @ normals[start : start + chunk].T - offsets[start : start + chunk]
        )
        counts = (d < threshold).sum(axis=0)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best = int(counts[k]), start + k
    inliers = np.abs(P @ normals[best] - offsets[best]) < threshold
    normal, offset = normals[best], float(offsets[best])
    if inliers.sum() >= 3:
        Q = P[inliers]
        centroid = Q.mean(axis=0)
        _, _, vt = np.linalg.svd(Q - centroid, full_matrices=False)
        normal = vt[-1]
        offset = float(normal @ centroid)
        inliers = np.abs(P @ normal - offset) < threshold
    if normal[2] < 0:
        normal, offset = -normal, -offset
    return normal, offset, inliers


# ----------------------------------------------------------------------- clustering
_HALF_OFFSETS = np.array(
    [
        (dx, dy, dz)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
        if (dx, dy, dz) > (0, 0, 0)
    ],
    dtype=np.int64,
)


def euclidean_cluster_labels(
    points: np.ndarray,
    radius: float,
    min_points: int = 1,
    method: str = "grid",
) -> np.ndarray:
    """Labels connected clusters; label 0 is the largest, -1 marks dropped points.

    Two methods (both deterministic):

    - ``"kdtree"`` (exact Euclidean clustering): points are linked when they are at
      most ``radius`` apart (``cKDTree.query_pairs``), clusters are the connected
      components. Cost grows with the number of neighbour pairs: 20-150 ms for
      20k surface points with ``radius`` 2-4 times the point spacing.
    - ``"grid"`` (default, fast: about 5 ms for 20k points): points are binned into
      cubic cells of side ``radius``; occupied cells that touch (26-neighbourhood)
      are linked. This is conservative: points at most ``radius`` apart are always
      in the same cluster (it never splits an exact cluster), and clusters whose gap
      exceeds ``2 * sqrt(3) * radius`` are always separated; gaps in between may be
      merged. Use it to separate objects that are a few radii apart.

    Args:
        points: ``(N, 3)`` points.
        radius: linking distance (metres).
        min_points: clusters with fewer points get label -1.
        method: ``"grid"`` or ``"kdtree"``.

    Returns:
        ``(N,)`` int labels, 0..K-1 in order of decreasing size (ties: the cluster
        holding the lowest point index first), -1 for points of small clusters.
    """
    P = as_points(points)
    n = len(P)
    if radius <= 0:
        raise ValueError(f"radius must be positive, got {radius}")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if method == "grid":
        cells = np.floor((P - P.min(axis=0)) / radius).astype(np.int64) + 1
        dims = cells.max(axis=0) + 2
        lin = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        uniq, inverse = np.unique(lin, return_inverse=True)
        n_cells = len(uniq)
        offs = (_HALF_OFFSETS[:, 0] * dims[1] + _HALF_OFFSETS[:, 1]) * dims[2]
        offs = offs + _HALF_OFFSETS[:, 2]
        nb = uniq[None, :] + offs[:, None]
        pos = np.searchsorted(uniq, nb)
        pos_c = np.minimum(pos, n_cells - 1)
        hit = uniq[pos_c] == nb
        rows = np.broadcast_to(np.arange(n_cells), nb.shape)[hit]
        cols = pos_c[hit]
        graph = coo_matrix(
            (np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_cells, n_cells)
        )
        _, cell_labels = connected_components(graph, directed=False)
        raw = cell_labels[inverse.reshape(-1)]
    elif method == "kdtree":
        tree = cKDTree(P, balanced_tree=False, compact_nodes=False)
        pairs = tree.query_pairs(radius, output_type="ndarray")
        graph = coo_matrix(
            (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
            shape=(n, n),
        )
        _, raw = connected_components(graph, directed=False)
    else:
        raise ValueError(f"method must be 'grid' or 'kdtree', got {method!r}")
    counts = np.bincount(raw)
    first = np.full(len(counts), n, dtype=np.int64)
    np.minimum.at(first, raw, np.arange(n))
    order = np.lexsort((first, -counts))  # by size desc, then first index
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    labels = rank[raw]
    keep_rank = int((counts >= min_points).sum())
    labels[labels >= keep_rank] = -1
    return labels


def euclidean_clusters(
    points: np.ndarray,
    radius: float,
    min_points: int = 1,
    method: str = "grid",
) -> list[np.ndarray]:
    """Euclidean clusters as a list of ``(M_i, 3)`` arrays, largest first.

    See :func:`euclidean_cluster_labels` for the two linking rules; clusters with
    fewer than ``min_points`` points are dropped.
    """
    P = as_points(points)
    labels = euclidean_cluster_labels(P, radius, min_points, method)
    k = int(labels.max()) + 1 if len(labels) else 0
    if k == 0:
        return []
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(k + 1))
    return [P[order[bounds[i] : bounds[i + 1]]] for i in range(k)]


def pick_object_cluster(
    clusters: list[np.ndarray],
    prior_xy: np.ndarray | None = None,
    max_distance: float | None = None,
    search_radius: float | None = None,
) -> np.ndarray:
    """Chooses the object's cluster: the largest, or by a prior position.

    Args:
        clusters: output of :func:`euclidean_clusters` (largest first).
        prior_xy: optional expected ``(x, y)`` of the object. When given, the
            cluster whose centroid is nearest in ``xy`` wins, unless
            ``search_radius`` is set: then the largest cluster whose centroid is
            within ``search_radius`` of the prior wins (the nearest when none is).
        max_distance: with ``prior_xy``, reject a chosen cluster farther than this.
        search_radius: see ``prior_xy``.

    Raises:
        ValueError: no clusters, or none within ``max_distance`` of the prior.
    """
    if len(clusters) == 0:
        raise ValueError("pick_object_cluster: no clusters")
    if prior_xy is None:
        return clusters[0]
    prior = np.asarray(prior_xy, dtype=np.float64).reshape(2)
    dist = np.array([np.linalg.norm(c[:, :2].mean(axis=0) - prior) for c in clusters])
    k = int(np.argmin(dist))
    if search_radius is not None:
        near = np.flatnonzero(dist <= search_radius)
        if len(near):
            k = int(near[np.argmax([len(clusters[i]) for i in near])])
    if max_distance is not None and dist[k] > max_distance:
        raise ValueError(
            f"pick_object_cluster: nearest cluster is {dist[k]:.3f} m from the prior "
            f"{prior}, more than max_distance={max_distance}"
        )
    return clusters[k]


def mask_window(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    """The bounding box of a non-empty 2-D ``mask``, grown by ``pad`` pixels and
    clipped to the image (slices for rows and columns)."""
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (
        slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, h)),
        slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, w)),
    )


def inside_xy_hull(hull_points: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Whether each ``query`` xy point lies in the convex hull of ``hull_points``.

    Uses the hull's facet inequalities (``Delaunay.find_simplex`` took ~300 ms a
    call here, even for a 20-vertex hull).
    """
    try:
        hull = ConvexHull(np.asarray(hull_points, dtype=np.float64))
    except Exception:  # degenerate hull
        return np.zeros(len(query), dtype=bool)
    q = np.asarray(query, dtype=np.float64).reshape(-1, 2)
    return np.all(q @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9, axis=1)


def segment_object(
    points: np.ndarray,
    table_height: float,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    table_tolerance: float = 0.01,
    cluster_radius: float = 0.02,
    min_points: int = 30,
    prior_xy: np.ndarray | None = None,
    max_distance: float | None = None,
    search_radius: float | None = 0.15,
    merge_under: bool = True,
    method: str = "grid",
) -> tuple[np.ndarray, np.ndarray]:
    """Runs the geometric segmentation chain on one cloud.

    Non-finite removal -> optional workspace crop -> table removal -> clustering
    (:func:`euclidean_cluster_labels`) -> cluster choice
    (:func:`pick_object_cluster`) -> with ``merge_under``, every other cluster
    whose ``xy`` centroid lies inside the chosen cluster's ``xy`` convex hull is
    added: an overhanging lid hides the top of the wall under it from an elevated
    camera (about 3 cm for box1 from the station camera), which can split the
    object into a lid part and a lower wall part.

    Objects closer together than a few ``cluster_radius`` (e.g. the two boxes of
    ``diagrams/two_boxes.scenario.yaml``, nearly touching) cannot be separated
    geometrically: use the camera's label image there.

    Returns:
        ``(object_points, mask)``: the object's ``(M, 3)`` points and the boolean
        ``(N,)`` mask over the input points (for :func:`segmentation_iou`).
    """
    P = as_points(points)
    keep = np.isfinite(P).all(axis=1)
    if lower is not None or upper is not None:
        lo = np.full(3, -np.inf) if lower is None else np.asarray(lower, float)
        hi = np.full(3, np.inf) if upper is None else np.asarray(upper, float)
        keep &= np.all((lo <= P) & (hi >= P), axis=1)
    keep &= P[:, 2] > table_height + table_tolerance
    idx = np.flatnonzero(keep)
    labels = euclidean_cluster_labels(P[idx], cluster_radius, min_points, method)
    k = int(labels.max()) + 1 if len(labels) else 0
    clusters = [P[idx[labels == i]] for i in range(k)]
    chosen = pick_object_cluster(clusters, prior_xy, max_distance, search_radius)
    first = next(i for i, c in enumerate(clusters) if c is chosen)
    members = {first}
    if merge_under and k > 1:
        centroids = np.array([c[:, :2].mean(axis=0) for c in clusters])
        inside = inside_xy_hull(chosen[:, :2], centroids)
        members |= set(np.flatnonzero(inside).tolist())
    mask = np.zeros(len(P), dtype=bool)
    mask[idx[np.isin(labels, sorted(members))]] = True
    return P[mask], mask


def segmentation_iou(pred_mask: np.ndarray, true_mask: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    a = np.asarray(pred_mask, dtype=bool)
    b = np.asarray(true_mask, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"mask shapes differ: {a.shape} vs {b.shape}")
    union = np.count_nonzero(a | b)
    if union == 0:
        return 1.0
    return np.count_nonzero(a & b) / union


# ----------------------------------------------------------------------- resampling
def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Replaces the points in each cubic voxel of side ``voxel`` by their centroid.

    Deterministic: the output is ordered by voxel index (lexicographic x, y, z).
    """
    P = as_points(points)
    if voxel <= 0:
        raise ValueError(f"voxel must be positive, got {voxel}")
    if len(P) == 0:
        return P.copy()
    keys = np.floor(P / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    lin = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]  # lexicographic
    _, inverse, counts = np.unique(lin, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    out = np.stack(
        [
            np.bincount(inverse, weights=P[:, i], minlength=len(counts))
            for i in range(3)
        ],
        axis=1,
    )
    return out / counts[:, None]


def resample_points(
    points: np.ndarray,
    n: int = 2048,
    seed: int = 0,
    method: str = "random",
) -> np.ndarray:
    """Returns exactly ``n`` points (fixed-size input for the PCAE), deterministically.

    - fewer than ``n`` points: all of them plus ``n - M`` drawn with replacement;
    - more than ``n``: ``method="random"`` draws ``n`` without replacement,
      ``method="fps"`` does farthest-point sampling from a seeded start point
      (more even coverage, O(n M));
    - exactly ``n``: a copy.

    The same input and seed always give the same output.
    """
    P = as_points(points)
    m = len(P)
    if m == 0:
        raise ValueError("resample_points: empty cloud")
    if n <= 0:
        raise ValueError(f"n must be positive, got {n}")
    rng = np.random.default_rng(seed)
    if m == n:
        return P.copy()
    if m < n:
        extra = rng.choice(m, n - m, replace=True)
        return np.concatenate([P, P[extra]], axis=0)
    if method == "random":
        return P[rng.choice(m, n, replace=False)]
    if method == "fps":
        chosen = np.empty(n, dtype=np.int64)
        chosen[0] = rng.integers(m)
        x, y, z = np.ascontiguousarray(P.T)
        d2 = np.full(m, np.inf)
        buf, acc = np.empty(m), np.empty(m)
        for i in range(n):
            if i:
                chosen[i] = int(np.argmax(d2))
            px, py, pz = P[chosen[i]]
            np.subtract(x, px, out=acc)
            np.multiply(acc, acc, out=acc)
            np.subtract(y, py, out=buf)
            np.multiply(buf, buf, out=buf)
            acc += buf
            np.subtract(z, pz, out=buf)
            np.multiply(buf, buf, out=buf)
            acc += buf
            np.minimum(d2, acc, out=d2)
        return P[chosen]
    raise ValueError(f"method must be 'random' or 'fps', got {method!r}")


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
    for i in np.unique(k[k >= 0]):
        S = P[k == i, :2]
        if len(S) < 3:
            continue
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
