"""Drake-free point cloud geometry: cropping, table removal, clustering, resampling.

Everything here is plain numpy/scipy so it can be tested and reused without Drake.

Conventions
-----------
- Points are ``(N, 3)`` float arrays in the world frame ``W`` (z up). Drake's
  ``PointCloud.xyzs()`` is ``(3, N)``: convert it with :func:`points_from_xyzs`
  (transposes and drops non-finite points). Functions here reject a ``(3, N)``
  array with ``N != 3`` instead of guessing.
- The table top is the horizontal plane ``z = table_height``.
- The object frame ``O``, object poses and action vectors are defined in
  :mod:`lfd_drake.perception.pose`.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree

__all__ = [
    "as_points",
    "crop_workspace",
    "euclidean_cluster_labels",
    "euclidean_clusters",
    "fit_plane_ransac",
    "inside_xy_hull",
    "mask_window",
    "pick_object_cluster",
    "points_from_xyzs",
    "remove_nonfinite",
    "remove_table_plane",
    "resample_points",
    "segment_object",
    "segmentation_iou",
    "voxel_downsample",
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
