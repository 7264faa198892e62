"""Tests of the Drake-free perception geometry and object pose (seeded, no mocks)."""

from __future__ import annotations

import numpy as np
import pytest

from lfd_drake.perception import geometry as g
from lfd_drake.perception import pose as op
from lfd_drake.perception import shapes


def _angle_diff(a: float, b: float, period: float = 2 * np.pi) -> float:
    d = np.mod(a - b + period / 2, period) - period / 2
    return abs(float(d))


def _table(rng: np.random.Generator, n: int, height: float = 0.0) -> np.ndarray:
    xy = rng.uniform([-0.2, -0.6], [1.0, 0.6], (n, 2))
    return np.c_[xy, height + rng.normal(0, 0.001, n)]


def _world_box(yaw: float, xy, lid: float, seed: int, view=shapes.DEFAULT_VIEWPOINT):
    """A lid box cloud placed in the world at (xy, yaw); also its X_WO."""
    P_O = shapes.lid_box_cloud(seed, lid_angle=lid, viewpoint=view, n_points=3000)
    X_WO = op.yaw_to_X_WO(xy[0], xy[1], yaw)
    return op.from_object_frame(P_O, X_WO), X_WO


# ---------------------------------------------------------------------- basics
def test_point_layout_checks():
    P = np.arange(30.0).reshape(10, 3)
    assert g.as_points(P).shape == (10, 3)
    with pytest.raises(ValueError, match="Drake"):
        g.as_points(P.T)
    X = P.T.copy()
    X[0, 4] = np.nan
    Q = g.points_from_xyzs(X)
    assert Q.shape == (9, 3)
    np.testing.assert_array_equal(Q[4], P[5])


def test_crop_and_nonfinite():
    rng = np.random.default_rng(0)
    P = rng.uniform(-1, 1, (1000, 3))
    P[:10] = np.inf
    Q = g.remove_nonfinite(P)
    assert len(Q) == 990
    C, mask = g.crop_workspace(Q, [-0.5, -0.5, 0.0], [0.5, 0.5, 0.5], return_mask=True)
    assert np.all(np.abs(C[:, :2]) <= 0.5) and np.all((C[:, 2] >= 0) & (C[:, 2] <= 0.5))
    expected = np.all((Q >= [-0.5, -0.5, 0]) & (Q <= [0.5, 0.5, 0.5]), axis=1)
    np.testing.assert_array_equal(mask, expected)


def test_remove_table_plane_drops_plane_points():
    rng = np.random.default_rng(1)
    table = _table(rng, 20000, height=0.05)
    obj, _ = _world_box(np.pi, (0.5, 0.0), 0.0, seed=1)
    obj = obj + [0, 0, 0.05]
    P = np.concatenate([table, obj])
    kept, mask = g.remove_table_plane(
        P, table_height=0.05, tolerance=0.01, return_mask=True
    )
    assert not mask[: len(table)].any()  # every table point goes
    # the object survives except its lowest centimetre
    assert mask[len(table) :].mean() > 0.9
    assert kept[:, 2].min() > 0.06


def test_ransac_finds_tilted_plane():
    rng = np.random.default_rng(2)
    tilt = np.deg2rad(20.0)
    n_true = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    u = np.cross(n_true, [0, 1, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n_true, u)
    st = rng.uniform(-0.5, 0.5, (6000, 2))
    plane = 0.3 * n_true + st[:, :1] * u + st[:, 1:] * v
    plane += rng.normal(0, 0.001, plane.shape) * n_true
    outliers = rng.uniform(-0.5, 0.8, (3000, 3))
    P = np.concatenate([plane, outliers])
    normal, offset, inliers = g.fit_plane_ransac(
        P, n_iters=200, threshold=0.005, seed=0
    )
    assert np.degrees(np.arccos(np.clip(normal @ n_true, -1, 1))) < 0.5
    assert abs(offset - 0.3) < 0.002
    assert inliers[:6000].mean() > 0.98
    assert inliers[6000:].mean() < 0.05
    # deterministic per seed
    n2, o2, i2 = g.fit_plane_ransac(P, n_iters=200, threshold=0.005, seed=0)
    np.testing.assert_array_equal(n2, normal)
    assert o2 == offset and np.array_equal(i2, inliers)


# ------------------------------------------------------------------ clustering
def _two_boxes(rng: np.random.Generator, gap: float = 0.10):
    """Two 0.2 x 0.3 x 0.12 boxes side by side along x, ``gap`` apart."""
    a = shapes.primitive_cloud(
        3,
        "box",
        dims=(0.2, 0.3, 0.12),
        yaw=0.0,
        offset_xy=(0, 0),
        viewpoint=None,
        n_points=6000,
    )
    b = shapes.primitive_cloud(
        4,
        "box",
        dims=(0.2, 0.3, 0.12),
        yaw=0.0,
        offset_xy=(0, 0),
        viewpoint=None,
        n_points=4000,
    )
    a = a + [0.5, 0.0, 0.0]
    b = b + [0.5 + 0.2 + gap, 0.0, 0.0]
    return a, b


@pytest.mark.parametrize("method", ["grid", "kdtree"])
def test_clustering_separates_two_boxes(method):
    rng = np.random.default_rng(3)
    a, b = _two_boxes(rng, gap=0.10)
    P = np.concatenate([b, a])[rng.permutation(10000)]
    clusters = g.euclidean_clusters(P, radius=0.02, min_points=50, method=method)
    assert [len(c) for c in clusters] == [6000, 4000]
    np.testing.assert_allclose(
        clusters[0].mean(axis=0)[:2], a.mean(axis=0)[:2], atol=1e-9
    )
    # nearest to a prior picks the smaller box
    picked = g.pick_object_cluster(clusters, prior_xy=(0.8, 0.0))
    assert len(picked) == 4000
    assert len(g.pick_object_cluster(clusters)) == 6000
    with pytest.raises(ValueError, match="max_distance"):
        g.pick_object_cluster(clusters, prior_xy=(3.0, 3.0), max_distance=0.2)


def test_cluster_labels_drop_small_clusters():
    rng = np.random.default_rng(4)
    a, b = _two_boxes(rng)
    noise = np.array([[2.0, 2.0, 0.5], [2.0, -2.0, 0.5]])
    P = np.concatenate([a, noise, b])
    labels = g.euclidean_cluster_labels(P, radius=0.02, min_points=10)
    assert set(np.unique(labels)) == {-1, 0, 1}
    assert np.all(labels[6000:6002] == -1)
    assert np.all(labels[:6000] == 0) and np.all(labels[6002:] == 1)


def test_segment_object_iou_with_table_and_distractor():
    rng = np.random.default_rng(5)
    obj, _ = _world_box(np.pi + 0.2, (0.5, 0.0), 1.0, seed=5)
    distractor = shapes.primitive_cloud(
        6, "cylinder", dims=(0.05, 0.15), n_points=3000, offset_xy=(0, 0)
    )
    distractor = distractor + [0.45, 0.45, 0.0]
    table = _table(rng, 15000)
    P = np.concatenate([table, obj, distractor])
    truth = np.zeros(len(P), bool)
    truth[len(table) : len(table) + len(obj)] = True
    truth &= P[:, 2] > 0.01  # the lowest centimetre counts as table
    pts, mask = g.segment_object(
        P,
        0.0,
        lower=[-0.2, -0.6, -0.1],
        upper=[1.0, 0.6, 1.0],
        cluster_radius=0.025,
        prior_xy=(0.5, 0.0),
    )
    assert g.segmentation_iou(mask, truth) > 0.999
    assert len(pts) == mask.sum()


def test_clustering_20k_points_finds_the_four_boxes():
    # Its speed is measured by ``lfd-drake bench`` (perception per frame), not here.
    rng = np.random.default_rng(6)
    a, b = _two_boxes(rng)
    P = np.concatenate([a, b, a + [0, 0.6, 0], b + [0, 0.6, 0]])  # 20k points
    clusters = g.euclidean_clusters(P, radius=0.01, min_points=20)
    assert len(clusters) == 4
    # Each cluster is one whole box.
    assert sorted(len(c) for c in clusters) == sorted([len(a), len(b)] * 2)


def test_segmentation_iou_values():
    a = np.array([1, 1, 0, 0], bool)
    b = np.array([1, 0, 1, 0], bool)
    assert g.segmentation_iou(a, b) == pytest.approx(1 / 3)
    assert g.segmentation_iou(a, a) == 1.0
    assert g.segmentation_iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0
    with pytest.raises(ValueError):
        g.segmentation_iou(a, b[:3])


# ------------------------------------------------------------------ resampling
def test_voxel_downsample():
    rng = np.random.default_rng(7)
    P = rng.uniform(0, 0.1, (50000, 3))
    D = g.voxel_downsample(P, 0.01)
    assert len(D) == 1000  # a full 10 x 10 x 10 grid
    np.testing.assert_allclose(D.mean(axis=0), P.mean(axis=0), atol=2e-3)
    np.testing.assert_allclose(g.voxel_downsample(P[::-1], 0.01), D, atol=1e-12)


@pytest.mark.parametrize("m", [100, 2047, 2048, 20000])
@pytest.mark.parametrize("method", ["random", "fps"])
def test_resample_points_size_and_determinism(m, method):
    rng = np.random.default_rng(8)
    P = rng.normal(size=(m, 3))
    Q1 = g.resample_points(P, 2048, seed=3, method=method)
    Q2 = g.resample_points(P, 2048, seed=3, method=method)
    assert Q1.shape == (2048, 3)
    np.testing.assert_array_equal(Q1, Q2)
    rows = {tuple(r) for r in P}
    assert all(tuple(r) in rows for r in Q1)  # only original points
    if m < 2048:
        np.testing.assert_array_equal(Q1[:m], P)  # keeps every point
        assert not np.array_equal(Q1, g.resample_points(P, 2048, seed=4))
    if m > 2048:
        assert len({tuple(r) for r in Q1}) == 2048  # without replacement
        assert not np.array_equal(Q1, g.resample_points(P, 2048, seed=4, method=method))


def test_fps_covers_evenly():
    rng = np.random.default_rng(9)
    # a dense blob plus a sparse far region: FPS reaches the far region
    P = np.concatenate([rng.normal(0, 0.01, (19000, 3)), rng.uniform(1, 2, (1000, 3))])
    Q = g.resample_points(P, 256, seed=0, method="fps")
    assert (Q[:, 0] > 0.5).mean() > 0.5


# ------------------------------------------------------------- rectangle & pose
def _check_rectangle(rect, centre, size, yaw, tol_pos, tol_deg):
    """Compares a rectangle with the truth, invariant to the 90/180 deg relabelling."""
    assert 0.0 <= rect.yaw < np.pi / 2
    assert np.degrees(_angle_diff(rect.yaw, yaw, np.pi / 2)) < tol_deg
    d = rect.yaw - yaw  # a multiple of pi/2 up to the error
    ext_u = size[0] * abs(np.cos(d)) + size[1] * abs(np.sin(d))
    ext_v = size[0] * abs(np.sin(d)) + size[1] * abs(np.cos(d))
    np.testing.assert_allclose(rect.centre, centre, atol=tol_pos)
    np.testing.assert_allclose(rect.size, [ext_u, ext_v], atol=tol_pos)


@pytest.mark.parametrize(
    "yaw", [0.0, 0.1, 0.7, 1.2, 1.5707963, np.pi / 2, 2.5, -0.4, -2.9]
)
def test_min_area_rectangle_exact_corners(yaw):
    a, b = 0.2, 0.3
    c = np.array([0.45, -0.12])
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    corners = np.array([[a, b], [-a, b], [-a, -b], [a, -b]]) / 2
    rng = np.random.default_rng(10)
    inside = rng.uniform(-0.5, 0.5, (50, 2)) * [a, b]
    pts = np.concatenate([corners, inside]) @ R.T + c
    rect = op.min_area_rectangle(pts)
    _check_rectangle(rect, c, (a, b), yaw, 1e-6, np.degrees(1e-6))
    assert rect.size[0] * rect.size[1] == pytest.approx(a * b, abs=1e-9)
    if abs(np.sin(2 * yaw)) > 1e-3:  # away from the 0 / pi/2 wrap: the labels too
        i = 0 if np.mod(yaw, np.pi) < np.pi / 2 else 1
        np.testing.assert_allclose(rect.size, [(a, b)[i], (a, b)[1 - i]], atol=1e-6)
        assert rect.yaw == pytest.approx(np.mod(yaw, np.pi / 2), abs=1e-6)


def test_min_area_rectangle_degenerate_input():
    line = np.c_[np.linspace(0, 1, 5), 2 * np.linspace(0, 1, 5)]
    rect = op.min_area_rectangle(line)
    assert rect.size.min() == pytest.approx(0.0, abs=1e-12)
    assert rect.size.max() == pytest.approx(np.sqrt(5), abs=1e-9)
    np.testing.assert_allclose(rect.centre, [0.5, 1.0], atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("noise", "quantile"), [(0.001, 0.0), (0.003, 0.01)])
def test_min_area_rectangle_noisy_box_surfaces(seed, noise, quantile):
    rng = np.random.default_rng(100 + seed)
    dims = (rng.uniform(0.1, 0.3), rng.uniform(0.1, 0.3) + 0.05, 0.12)
    yaw = rng.uniform(-np.pi, np.pi)
    off = rng.uniform(-0.05, 0.05, 2)
    view = shapes.random_viewpoint(rng)
    P = shapes.primitive_cloud(
        seed,
        "box",
        dims=dims,
        yaw=yaw,
        offset_xy=off,
        viewpoint=view,
        n_points=3000,
        noise=noise,
    )
    rect = op.min_area_rectangle(P[:, :2], quantile=quantile)
    _check_rectangle(rect, off, dims[:2], yaw, 0.01, 3.0)


def test_footprint_height_ignores_open_lid():
    P, _ = _world_box(np.pi, (0.5, 0.0), 2.0, seed=11)
    h = op.footprint_height(P, 0.0)
    assert 0.12 <= h <= 0.14  # body top at 0.125 m, lid reaching 0.34 m
    assert P[:, 2].max() > 0.3


@pytest.mark.parametrize("delta", [-1.0, -0.3, 0.0, 0.45, 1.0])
def test_object_pose_consistent_for_closed_and_open_lid(delta):
    """x_O roughly away from the base (+- delta): same frame for any lid angle."""
    xy = np.array([0.5 + 0.05 * delta, 0.1 * delta])
    yaw_true = np.arctan2(xy[1], xy[0]) + delta
    yaws = []
    for k, lid in enumerate([0.0, 0.3, 1.0, 1.6, 2.0]):
        view_rng = np.random.default_rng(200 + k)
        view = shapes.random_viewpoint(view_rng, azimuth_range=(-1.2, 1.2))
        P, X_WO = _world_box(yaw_true, xy, lid, seed=k, view=view)
        P = np.concatenate([P, _table(np.random.default_rng(k), 5000)])
        obj, _ = g.segment_object(P, 0.0, cluster_radius=0.025, prior_xy=(0.5, 0.0))
        # anchored on the hinge-side edge with box1's body depth: within 1 cm
        pose = op.object_pose_from_points(obj, table_height=0.0, body_depth=0.2)
        assert np.degrees(_angle_diff(pose.yaw, yaw_true)) < 3.0, lid
        assert np.linalg.norm([pose.x - xy[0], pose.y - xy[1]]) < 0.01, lid
        assert -np.pi < pose.yaw <= np.pi
        np.testing.assert_allclose(pose.X_WO, op.yaw_to_X_WO(pose.x, pose.y, pose.yaw))
        assert 0.19 < pose.size[0] < 0.25 and 0.29 < pose.size[1] < 0.33
        yaws.append(pose.yaw)
        # footprint centre: off by at most half the closed lid's front overhang
        plain = op.object_pose_from_points(obj, table_height=0.0)
        assert plain.yaw == pose.yaw
        assert np.linalg.norm([plain.x - xy[0], plain.y - xy[1]]) < 0.025, lid
    spread = max(_angle_diff(a, yaws[0]) for a in yaws)
    assert np.degrees(spread) < 3.0  # never flipped by 180 (or 90) degrees


def test_object_pose_station_layout_with_yaw_prior():
    """Boxes at yaw 82-98 deg with the station camera beside the table (-y)."""
    rng = np.random.default_rng(21)
    camera_W = np.array([0.5, -0.95, 0.80])
    for k in range(6):
        xy = np.array([rng.uniform(0.48, 0.52), rng.uniform(-0.04, 0.04)])
        yaw_true = np.deg2rad(rng.uniform(82.0, 98.0))
        lid = [0.0, 2.0][k % 2]
        X_WO = op.yaw_to_X_WO(xy[0], xy[1], yaw_true)
        view = op.to_object_frame(camera_W[None], X_WO)[0]
        P_O = shapes.lid_box_cloud(k, lid_angle=lid, viewpoint=view, n_points=4000)
        P = op.from_object_frame(P_O, X_WO)
        pose = op.object_pose_from_points(P, 0.0, yaw_prior=np.pi / 2, body_depth=0.2)
        assert np.degrees(_angle_diff(pose.yaw, yaw_true)) < 3.0
        assert np.linalg.norm([pose.x - xy[0], pose.y - xy[1]]) < 0.01
        with pytest.warns(UserWarning, match="yaw_prior"):
            op.object_pose_from_points(P, 0.0)  # the base rule is ambiguous here


def test_object_pose_sign_rules():
    """A box turned around: the base rule gives the away frame, a prior fixes it."""
    yaw_true = np.pi + 0.2  # x_O (lip -> hinge) points toward the base
    P, _ = _world_box(yaw_true, (0.5, 0.0), 2.0, seed=12)
    pose = op.object_pose_from_points(P, 0.0)
    assert np.degrees(_angle_diff(pose.yaw, yaw_true + np.pi)) < 3.0
    pose = op.object_pose_from_points(P, 0.0, yaw_prior=np.pi)
    assert np.degrees(_angle_diff(pose.yaw, yaw_true)) < 3.0
    hint = np.array([np.cos(yaw_true), np.sin(yaw_true)])  # lip -> hinge
    pose = op.object_pose_from_points(P, 0.0, hinge_hint=hint, yaw_prior=0.0)
    assert np.degrees(_angle_diff(pose.yaw, yaw_true)) < 3.0
    # long_axis="x": x_O along the long (0.3 m) side instead
    pose = op.object_pose_from_points(P, 0.0, long_axis="x", yaw_prior=yaw_true + 1.57)
    assert np.degrees(_angle_diff(pose.yaw, yaw_true + np.pi / 2)) < 3.0
    assert pose.size[0] > pose.size[1]


def test_object_frame_round_trip():
    rng = np.random.default_rng(13)
    P = rng.normal(size=(100, 3))
    X_WO = op.yaw_to_X_WO(0.3, -0.2, 2.1, table_height=0.05)
    P_O = op.to_object_frame(P, X_WO)
    np.testing.assert_allclose(op.from_object_frame(P_O, X_WO), P, atol=1e-12)
    np.testing.assert_allclose(
        op.to_object_frame(X_WO[:3, 3][None], X_WO), 0, atol=1e-12
    )


# ---------------------------------------------------------------------- actions
def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    X = np.tile(np.eye(4), (n, 1, 1))
    X[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    X[:, :3, 3] = rng.normal(size=(n, 3))
    return X


def test_pose_action_round_trip_and_sign():
    rng = np.random.default_rng(14)
    X = _random_poses(rng, 200)
    A = op.pose_to_action(X)
    assert A.shape == (200, 7)
    assert np.all(A[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(A[:, 3:], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(op.action_to_pose(A), X, atol=1e-10)
    a = op.pose_to_action(X[0])
    assert a.shape == (7,)
    np.testing.assert_allclose(op.action_to_pose(a), X[0], atol=1e-10)
    np.testing.assert_allclose(op.pose_to_action(np.eye(4)), [0, 0, 0, 1, 0, 0, 0])
    # an unnormalised, negated quaternion gives the same pose
    b = a.copy()
    b[3:] *= -3.0
    np.testing.assert_allclose(op.action_to_pose(b), X[0], atol=1e-10)


def test_hand_down_trajectory_continuity_with_reference():
    """Hand pointing down (qw ~ 0) with small tilts: q_ref keeps the sign steady."""
    from scipy.spatial.transform import Rotation

    t = np.linspace(-0.2, 0.2, 41)  # pitch through the exact half turn
    R = Rotation.from_euler("z", 0.3) * Rotation.from_euler("x", (np.pi + t)[:, None])
    X = np.tile(np.eye(4), (len(t), 1, 1))
    X[:, :3, :3] = R.as_matrix()
    jumps_w = np.abs(np.diff(op.pose_to_action(X)[:, 3:], axis=0)).max()
    A = op.pose_to_action(X, q_ref=[0, 1, 0, 0])
    np.testing.assert_allclose(op.action_to_pose(A), X, atol=1e-10)
    jumps_ref = np.abs(np.diff(A[:, 3:], axis=0)).max()
    assert jumps_w > 1.0  # qw >= 0 flips the quaternion where the tilt changes sign
    assert jumps_ref < 0.02
    Q = op.make_quaternions_continuous(op.pose_to_action(X)[:, 3:])
    assert np.abs(np.diff(Q, axis=0)).max() < 0.02


@pytest.mark.parametrize("arc_deg", [360.0, 120.0])
def test_fit_circle_finds_the_centre_from_a_partial_noisy_rim(arc_deg):
    rng = np.random.default_rng(4)
    a = np.radians(rng.uniform(-arc_deg / 2, arc_deg / 2, 400) + 30.0)
    r = 0.10 + rng.normal(0.0, 0.002, a.size)
    centre = np.array([0.52, -0.03])
    P = centre + np.column_stack([r * np.cos(a), r * np.sin(a)])
    np.testing.assert_allclose(op.fit_circle(P, 0.10), centre, atol=0.002)
    # The centroid of a partial arc is far off: the fit is what finds the centre.
    if arc_deg < 180:
        assert np.linalg.norm(P.mean(axis=0) - centre) > 0.05
