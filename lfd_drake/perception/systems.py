"""Perception as Drake systems: RGBD -> object cloud -> pose -> action, features.

The chain behind the station's camera (wired by :func:`AddPerceptionChain`)::

    camera.depth_image, camera.label_image, camera.X_WC
        -> ObjectSegmenter -> object_cloud, has_observation
    object_cloud -> ObjectPoseEstimator -> X_WO, pose_valid
    panda.X_WE, X_WO -> ActionFrame -> action (X_OE as 7 numbers)
    object_cloud, X_WO -> PointCloudEncoder -> features (128-D)

**The "no observation" contract.** When the object is not seen (occluded, out of
frame, empty crop, fewer than ``min_object_points`` points) every stage outputs
``has_observation = 0`` (``pose_valid = 0``) and zeros for its numbers; it never
raises. Downstream, frames with ``has_observation = 0`` are dropped before learning
(the dataset loader removes them), and the online goal-model filter does a
transition-only prediction step for them (it adds nothing to the log-likelihood).

The robot's own points are removed using the label image, restricted to the
robot's bodies and the tool welded to it (a robot knows its own shape and what it
holds: rendering its known geometry with its labels is the self-filter). The
object is then segmented geometrically
(:func:`lfd_drake.perception.geometry.segment_object`): the other labels are used
only by tests and benchmarks, never here.
"""

from __future__ import annotations

import dataclasses as dc
import os
import zlib
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
    LeafSystem,
    ValueProducer,
)
from pydrake.systems.sensors import CameraConfig, ImageDepth32F, ImageLabel16I
from scipy import ndimage

from lfd_drake.perception.config import (
    PoseConfig,
    PoseConfigFor,
    RobotLabels,
    SegmentationConfig,
    SegmentationConfigFor,
)
from lfd_drake.perception.geometry import (
    euclidean_cluster_labels,
    inside_xy_hull,
    mask_window,
    resample_points,
)
from lfd_drake.perception.pose import (
    fit_circle,
    footprint_height,
    min_area_rectangle,
    object_pose_from_points,
    pose_to_action,
    to_object_frame,
    yaw_to_X_WO,
)
from lfd_drake.resources import weights_file

#: The shipped PCAE variants by name (``LoadPcae("task")``, ``--pcae task``):
#: ``generic`` was pretrained on generic shapes only (none of the task objects, no
#: hinged lids: the thesis's skill-agnostic setting), ``task`` on the task objects'
#: clouds. See ``lfd-drake pretrain-pcae``.
PCAE_VARIANTS = {
    "generic": weights_file("pcae_generic.npz"),
    "task": weights_file("pcae_task.npz"),
}
#: The variant every command uses without ``--pcae`` or ``LFD_DRAKE_PCAE``.
DEFAULT_PCAE_VARIANT = "generic"
#: Its weights file.
DEFAULT_PCAE_WEIGHTS = PCAE_VARIANTS[DEFAULT_PCAE_VARIANT]
#: Environment variable naming the PCAE weights (a file or a variant name) that
#: :func:`LoadPcae` uses when given no path: every command without ``--pcae``.
PCAE_ENV = "LFD_DRAKE_PCAE"
#: Sign reference for action quaternions: the hand pointing down in O.
HAND_DOWN_Q = np.array([0.0, 1.0, 0.0, 0.0])


def _camera_rays(config: CameraConfig, stride: int) -> np.ndarray:
    """Unit-depth rays (H', W', 3) in the camera frame C for the sampled pixels."""
    color, depth = config.MakeCameras()
    info = depth.core().intrinsics()
    v, u = np.mgrid[0 : info.height() : stride, 0 : info.width() : stride]
    x = (u - info.center_x()) / info.focal_x()
    y = (v - info.center_y()) / info.focal_y()
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def _point_cloud(points: np.ndarray) -> PointCloud:
    cloud = PointCloud(len(points), Fields(BaseField.kXYZs))
    if len(points):
        cloud.mutable_xyzs()[:] = points.T
    return cloud


class ObjectSegmenter(LeafSystem):
    """Depth (+ robot labels) -> the object's point cloud in the world frame.

    .. pydrake_system::

        name: ObjectSegmenter
        input_ports:
        - depth_image
        - label_image
        - X_WC
        output_ports:
        - object_cloud
        - has_observation
        - object_mask

    ``object_mask`` (an ``(H', W')`` bool array over the sampled pixels) is for
    evaluation and display. Non-finite depths (dropout, too near/far) are ignored.
    """

    def __init__(
        self,
        camera_config: CameraConfig,
        robot_labels: list[int],
        config: SegmentationConfig | None = None,
    ) -> None:
        super().__init__()
        self._config = config or SegmentationConfig()
        stride = int(self._config.pixel_stride)
        self._stride = stride
        self._rays = _camera_rays(camera_config, stride).reshape(-1, 3)
        self._rays = self._rays.astype(np.float32)
        self._height_memo: tuple[bytes, np.ndarray] | None = None
        self._shape = (
            len(range(0, camera_config.height, stride)),
            len(range(0, camera_config.width, stride)),
        )
        self._robot_labels = np.array(sorted(set(int(x) for x in robot_labels)))
        # Lookup table over all 16-bit label values: robot or not.
        self._robot_lut = np.zeros(1 << 16, dtype=bool)
        self._robot_lut[self._robot_labels.astype(np.uint16)] = True
        w, h = camera_config.width, camera_config.height
        self._depth_input = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(w, h))
        )
        self._label_input = self.DeclareAbstractInputPort(
            "label_image", AbstractValue.Make(ImageLabel16I(w, h))
        )
        self._pose_input = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        empty = {"points": np.zeros((0, 3)), "mask": np.zeros(self._shape, bool)}
        self._segmentation = self.DeclareCacheEntry(
            description="segmentation",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(empty).Clone,
                calc=self._CalcSegmentation,
            ),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "object_cloud",
            lambda: AbstractValue.Make(PointCloud(0, Fields(BaseField.kXYZs))),
            self._CalcCloud,
            prerequisites_of_calc={self._segmentation.ticket()},
        )
        self.DeclareVectorOutputPort(
            "has_observation",
            1,
            self._CalcHasObservation,
            prerequisites_of_calc={self._segmentation.ticket()},
        )
        self.DeclareAbstractOutputPort(
            "object_mask",
            lambda: AbstractValue.Make(np.zeros(self._shape, bool)),
            self._CalcMask,
            prerequisites_of_calc={self._segmentation.ticket()},
        )

    def config(self) -> SegmentationConfig:
        """The segmentation settings."""
        return self._config

    def pixel_stride(self) -> int:
        """The step between the depth image's rows (and columns) it samples; the
        ``object_mask`` is over those pixels."""
        return self._stride

    def segment(
        self, depth: np.ndarray, labels: np.ndarray, X_WC: RigidTransform
    ) -> dict:
        """The computation behind the ports, on plain arrays (H, W)."""
        s = self._stride
        c = self._config
        z = np.asarray(depth, dtype=np.float32)[::s, ::s].reshape(-1)
        finite = np.isfinite(z)
        valid = finite & (z > 0)
        robot = np.zeros(z.shape, bool)
        if len(self._robot_labels):
            lab = np.asarray(labels)[::s, ::s].reshape(-1)
            # int16 -> uint16 by reinterpretation (the values astype gives).
            if lab.dtype == np.int16:
                lab = lab.view(np.uint16)
            else:
                lab = lab.astype(np.uint16)
            robot = self._robot_lut[lab]
            valid &= ~robot
            robot &= finite
        X = X_WC.GetAsMatrix4().astype(np.float32)
        # Height first (one multiply-add a pixel, on the whole image: cheaper
        # than gathering the valid ones first): most pixels are table.
        with np.errstate(invalid="ignore", over="ignore"):
            z_W = self._height_rays(X) * z + X[2, 3]
            valid &= z_W > c.table_height + c.table_tolerance
            if c.max_object_height is not None:
                valid &= z_W < c.table_height + c.max_object_height
        idx = np.flatnonzero(valid)
        p_W = ((self._rays[idx] * z[idx, None]) @ X[:3, :3].T + X[:3, 3]).astype(
            np.float64
        )
        mask = np.zeros(z.shape, bool)
        points = np.zeros((0, 3))
        if len(p_W) >= c.min_object_points:
            chosen = self._cluster(p_W, idx, robot)
            if chosen is not None:
                mask[idx[chosen]] = True
                points = p_W[chosen]
        if len(points) < c.min_object_points:
            points = np.zeros((0, 3))
            mask[:] = False
        return {"points": points, "mask": mask.reshape(self._shape)}

    def pixel_heights(self, depth: np.ndarray, X_WC: RigidTransform) -> np.ndarray:
        """World heights of the sampled pixels (the ``mask``'s grid; NaN where
        the depth has no return)."""
        s = self._stride
        z = np.asarray(depth, dtype=np.float32)[::s, ::s].reshape(-1)
        X = X_WC.GetAsMatrix4().astype(np.float32)
        z_W = self._height_rays(X) * z + X[2, 3]
        z_W[~(np.isfinite(z) & (z > 0))] = np.nan
        return z_W.reshape(self._shape)

    def _height_rays(self, X: np.ndarray) -> np.ndarray:
        """``rays @ X[2, :3]`` for every sampled pixel: a point's world height is
        this times its depth plus ``X[2, 3]``. Kept for the last camera pose (a
        fixed camera pays for it once)."""
        key = X[2, :3].tobytes()
        memo = self._height_memo  # one read: a (key, value) pair, thread-safe
        if memo is None or memo[0] != key:
            memo = self._height_memo = (key, self._rays @ X[2, :3])
        return memo[1]

    def _cluster(self, p_W: np.ndarray, idx: np.ndarray, robot: np.ndarray):
        """Indices into ``p_W`` of the object: workspace crop, table removal,
        Euclidean clusters, the cluster at the prior position, plus the pieces the
        arm's occlusion split off it.

        A piece joins the object when its ``xy`` centroid lies under the object's
        outline (an overhanging lid hides the wall top below it), or when it
        touches, in the image, the object or robot pixels connected to the
        object, and lies within ``max_object_extent`` of the object's centre: the
        gap between the two is then the robot in front of the object.
        """
        c = self._config
        lo, hi = np.asarray(c.workspace_lower), np.asarray(c.workspace_upper)
        keep = np.all((lo <= p_W) & (p_W <= hi), axis=1)
        keep &= p_W[:, 2] > c.table_height + c.table_tolerance
        sel = np.flatnonzero(keep)
        if len(sel) < c.min_object_points:
            return None
        labels = euclidean_cluster_labels(
            p_W[sel], c.cluster_radius, c.min_cluster_points
        )
        k = int(labels.max()) + 1 if len(labels) else 0
        if k == 0:
            return None
        members = [sel[labels == i] for i in range(k)]
        centroids = np.array([p_W[m, :2].mean(axis=0) for m in members])
        dist = np.linalg.norm(centroids - np.asarray(c.prior_xy), axis=1)
        near = np.flatnonzero(dist <= c.search_radius)
        if len(near) == 0:
            return None
        main = int(near[np.argmax([len(members[i]) for i in near])])
        chosen = {main}
        main_xy = p_W[members[main], :2]
        inside = inside_xy_hull(main_xy[:: len(main_xy) // 3000 + 1], centroids)
        chosen |= set(np.flatnonzero(inside).tolist())
        if k > 1 and robot.any():
            # Pixel image of cluster ids (-1: none) over the sampled pixels.
            ids = np.full(robot.shape, -1)
            for i, m in enumerate(members):
                ids[idx[m]] = i
            ids = ids.reshape(self._shape)
            robot = robot.reshape(self._shape)
            chosen_px = np.isin(ids, sorted(chosen))
            # The dilations (2 iterations of the 3x3 cross) run on windows: the
            # chosen clusters' bounding box for the pixels that touch them, all
            # clusters' for the pieces; each padded by 2 pixels so that inside
            # it they equal the dilations of the whole image.
            win = mask_window(chosen_px, pad=2)
            grown = np.zeros_like(chosen_px)
            grown[win] = ndimage.binary_dilation(chosen_px[win], iterations=2)
            arm, _ = ndimage.label(robot)
            touching = np.unique(arm[grown & (arm > 0)])
            win = mask_window(ids >= 0, pad=2)
            region = chosen_px[win] | np.isin(arm[win], touching[touching > 0])
            region = ndimage.binary_dilation(region, iterations=2)
            centre = p_W[np.concatenate([members[i] for i in chosen]), :2].mean(axis=0)
            ids_w = ids[win]
            for i in np.unique(ids_w[region & (ids_w >= 0)]):
                if np.linalg.norm(centroids[i] - centre) <= c.max_object_extent:
                    chosen.add(int(i))
        return np.concatenate([members[i] for i in sorted(chosen)])

    def _CalcSegmentation(self, context: Context, value: AbstractValue) -> None:
        depth = self._depth_input.Eval(context).data[:, :, 0]
        labels = self._label_input.Eval(context).data[:, :, 0]
        X_WC = self._pose_input.Eval(context)
        value.set_value(self.segment(depth, labels, X_WC))

    def _CalcCloud(self, context: Context, output: AbstractValue) -> None:
        seg = self._segmentation.Eval(context)
        output.set_value(_point_cloud(seg["points"]))

    def _CalcHasObservation(self, context: Context, output) -> None:
        seg = self._segmentation.Eval(context)
        output.SetAtIndex(0, 1.0 if len(seg["points"]) else 0.0)

    def _CalcMask(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self._segmentation.Eval(context)["mask"])


class ObjectPoseEstimator(LeafSystem):
    """Object cloud -> planar pose ``X_WO`` (min-area rectangle of the hull).

    .. pydrake_system::

        name: ObjectPoseEstimator
        input_ports:
        - object_cloud
        output_ports:
        - X_WO
        - pose_valid

    An empty cloud gives ``pose_valid = 0`` and the identity pose.
    """

    def __init__(self, config: PoseConfig | None = None) -> None:
        super().__init__()
        self._config = config or PoseConfig()
        self._cloud_input = self.DeclareAbstractInputPort(
            "object_cloud", AbstractValue.Make(PointCloud(0, Fields(BaseField.kXYZs)))
        )
        self._estimate = self.DeclareCacheEntry(
            description="pose",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make((RigidTransform(), False)).Clone,
                calc=self._CalcEstimate,
            ),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "X_WO",
            lambda: AbstractValue.Make(RigidTransform()),
            lambda context, out: out.set_value(self._estimate.Eval(context)[0]),
            prerequisites_of_calc={self._estimate.ticket()},
        )
        self.DeclareVectorOutputPort(
            "pose_valid",
            1,
            lambda context, out: out.SetAtIndex(
                0, 1.0 if self._estimate.Eval(context)[1] else 0.0
            ),
            prerequisites_of_calc={self._estimate.ticket()},
        )

    def estimate(self, points: np.ndarray) -> tuple[RigidTransform, bool]:
        """``(X_WO, valid)`` from world points (N, 3)."""
        if len(points) < 3:
            return RigidTransform(), False
        c = self._config
        if c.round_radius is not None and c.rim_height is not None:
            return self._fit_round(points)
        if c.body_depth is not None and c.body_width is not None:
            return RigidTransform(self._fit_known_footprint(points)), True
        pose = object_pose_from_points(
            points,
            c.table_height,
            yaw_prior=np.radians(c.yaw_prior_deg),
            body_depth=c.body_depth,
            quantile=c.quantile,
        )
        return RigidTransform(pose.X_WO), True

    def _fit_round(self, points: np.ndarray) -> tuple[RigidTransform, bool]:
        """A round object's ``X_WO``: the rim circle's centre on the table, the
        prior's yaw. Invalid when fewer than 20 rim points are seen."""
        c = self._config
        P = np.asarray(points, dtype=np.float64)
        P = P[:: len(P) // c.max_points + 1]
        z = P[:, 2] - c.table_height
        rim = P[(z > c.rim_height - 0.012) & (z < c.rim_height + 0.006)][:, :2]
        if len(rim) < 20:
            return RigidTransform(), False
        centre = fit_circle(rim, c.round_radius)
        yaw = np.radians(c.yaw_prior_deg)
        return RigidTransform(
            yaw_to_X_WO(centre[0], centre[1], yaw, c.table_height)
        ), True

    def _fit_known_footprint(self, points: np.ndarray) -> np.ndarray:
        """X_WO (4x4) from the seen footprint and the known body size.

        1. Footprint: the body's points (below its top, so an open lid's overhang
           is left out); its minimum-area rectangle gives the edge directions.
        2. Axes: of the four edge directions, x_O is the one nearest the yaw prior
           (the scenario's yaw range is well inside +-45 deg of it), so an
           occluded footprint whose seen sides have swapped length cannot swap
           the axes.
        3. Origin: the hinge-side (+x) edge is always seen from above (the front
           lip overhangs), so the centre is half the depth (plus the lid's
           overhang behind the hinge) in front of it; across
           (y), the centre of the seen extent, or, when the seen width is short
           of the known width (the arm in front), half the width from the edge
           away from the robot.
        """
        c = self._config
        P = np.asarray(points, dtype=np.float64)
        # A few thousand points fix a 2-D footprint; the full cloud is 20-40k.
        P = P[:: len(P) // c.max_points + 1]
        height = footprint_height(P, c.table_height)
        F = P[P[:, 2] <= c.table_height + height + 1e-9][:, :2]
        if len(F) < 3:
            F = P[:, :2]
        rect = min_area_rectangle(F, c.quantile)
        prior = np.radians(c.yaw_prior_deg)
        if c.yaw_window_deg is not None:
            yaw = self._windowed_yaw(F, prior, np.radians(c.yaw_window_deg))
        else:
            period = np.radians(c.symmetry_deg)
            yaw = rect.yaw + np.round((prior - rect.yaw) / period) * period
        R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        local = (F - rect.centre) @ R
        # Robust extremes: depth noise makes the plain max an outlier.
        x_hi = np.quantile(local[:, 0], c.edge_quantile)
        y_lo, y_hi = np.quantile(local[:, 1], [1 - c.edge_quantile, c.edge_quantile])
        cx = x_hi - c.back_overhang - c.body_depth / 2
        if y_hi - y_lo >= c.body_width - c.occlusion_tolerance:
            cy = 0.5 * (y_lo + y_hi)
        else:
            base = (np.asarray(c.base_xy, dtype=np.float64) - rect.centre) @ R
            cy = y_lo + c.body_width / 2 if base[1] > 0 else y_hi - c.body_width / 2
        centre = rect.centre + R @ np.array([cx, cy])
        yaw = float(np.pi - np.mod(np.pi - yaw, 2 * np.pi))
        return yaw_to_X_WO(centre[0], centre[1], yaw, c.table_height)

    def _windowed_yaw(self, F: np.ndarray, prior: float, window: float) -> float:
        """The yaw within ``window`` of ``prior`` whose bounding polygon of the
        footprint points is smallest: the product of the robust (quantile)
        widths across the footprint's edge normals, every ``symmetry_deg`` (two
        for a rectangle: the bounding box's area; four for an octagon)."""
        c = self._config
        yaws = prior + np.arange(-window, window + 1e-9, np.radians(0.5))
        normals = np.arange(0.0, np.pi - 1e-9, np.radians(c.symmetry_deg))
        angles = yaws[:, None] + normals[None, :]  # (yaws, normals)
        u = F @ np.stack([np.cos(angles.ravel()), np.sin(angles.ravel())])
        lo, hi = np.quantile(u, [c.quantile, 1.0 - c.quantile], axis=0)
        score = np.log(hi - lo + 1e-9).reshape(angles.shape).sum(axis=1)
        return float(yaws[int(np.argmin(score))])

    def _CalcEstimate(self, context: Context, value: AbstractValue) -> None:
        points = self._cloud_input.Eval(context).xyzs().T
        value.set_value(self.estimate(points))


class ActionFrame(LeafSystem):
    """End-effector pose in the object frame, ``X_OE``, as 7 numbers.

    .. pydrake_system::

        name: ActionFrame
        input_ports:
        - X_WE
        - X_WO
        - pose_valid
        output_ports:
        - action

    ``action = [x, y, z, qw, qx, qy, qz]`` with the quaternion's sign chosen
    continuous around the hand-down orientation; zeros when the pose is invalid.
    """

    def __init__(self) -> None:
        super().__init__()
        self._ee_input = self.DeclareAbstractInputPort(
            "X_WE", AbstractValue.Make(RigidTransform())
        )
        self._object_input = self.DeclareAbstractInputPort(
            "X_WO", AbstractValue.Make(RigidTransform())
        )
        self._valid_input = self.DeclareVectorInputPort("pose_valid", 1)
        self.DeclareVectorOutputPort("action", 7, self._CalcAction)

    def _CalcAction(self, context: Context, output) -> None:
        if self._valid_input.Eval(context)[0] < 0.5:
            output.SetFromVector(np.zeros(7))
            return
        X_OE = self._object_input.Eval(context).inverse() @ self._ee_input.Eval(context)
        output.SetFromVector(pose_to_action(X_OE.GetAsMatrix4(), q_ref=HAND_DOWN_Q))


class PointCloudEncoder(LeafSystem):
    """Segmented cloud -> 128-D skill-agnostic PCAE features.

    .. pydrake_system::

        name: PointCloudEncoder
        input_ports:
        - object_cloud
        - X_WO
        - pose_valid
        output_ports:
        - features

    The cloud is expressed in the (perceived) object frame, resampled to the
    encoder's point count with a fixed seed, and encoded; zeros when there is no
    observation.
    """

    def __init__(self, pcae, *, resample_seed: int = 0) -> None:
        super().__init__()
        self._pcae = pcae
        self._seed = int(resample_seed)
        dim = int(pcae.code_dim)
        self._cloud_input = self.DeclareAbstractInputPort(
            "object_cloud", AbstractValue.Make(PointCloud(0, Fields(BaseField.kXYZs)))
        )
        self._object_input = self.DeclareAbstractInputPort(
            "X_WO", AbstractValue.Make(RigidTransform())
        )
        self._valid_input = self.DeclareVectorInputPort("pose_valid", 1)
        self.DeclareVectorOutputPort("features", dim, self._CalcFeatures)

    def encode(self, points_W: np.ndarray, X_WO: RigidTransform) -> np.ndarray:
        """Features of world points (N, 3) seen in the object frame ``X_WO``."""
        P_O = to_object_frame(points_W, X_WO.GetAsMatrix4())
        cloud = resample_points(P_O, self._pcae.n_points, seed=self._seed)
        return self._pcae.transform(cloud[None])[0]

    def _CalcFeatures(self, context: Context, output) -> None:
        points = self._cloud_input.Eval(context).xyzs().T
        if self._valid_input.Eval(context)[0] < 0.5 or len(points) == 0:
            output.SetFromVector(np.zeros(self._pcae.code_dim))
            return
        output.SetFromVector(self.encode(points, self._object_input.Eval(context)))


def PcaeWeightsPath(path: str | Path | None = None) -> Path:
    """The weights file that ``path`` names: a file, a variant name of
    :data:`PCAE_VARIANTS`, or None for ``$LFD_DRAKE_PCAE`` (:data:`PCAE_ENV`), else
    the default variant (:data:`DEFAULT_PCAE_VARIANT`, ``generic``)."""
    if path is None:
        path = os.environ.get(PCAE_ENV) or None
    if isinstance(path, str) and path in PCAE_VARIANTS:
        path = PCAE_VARIANTS[path]
    return Path(path) if path is not None else DEFAULT_PCAE_WEIGHTS


def PcaeIdentity(path: str | Path | None = None) -> dict[str, object]:
    """What a dataset records about the PCAE weights that made its features: the
    variant name (``generic`` / ``task``, or ``""`` for another file), the file name
    and its CRC-32."""
    file = PcaeWeightsPath(path)
    variant = next(
        (n for n, f in PCAE_VARIANTS.items() if f.resolve() == file.resolve()), ""
    )
    crc = zlib.crc32(file.read_bytes()) if file.exists() else 0
    return {"variant": variant, "file": file.name, "crc32": int(crc)}


def PcaeMismatch(
    made: dict[str, object], path: str | Path | None = None
) -> tuple[str, str] | None:
    """``None`` when the recorded :func:`PcaeIdentity` ``made`` is that of the
    weights ``path`` names (same CRC-32), else their names ``(made, now)``: the
    variant, or the file of weights that are no variant."""
    now = PcaeIdentity(path)
    if made.get("crc32") == now["crc32"]:
        return None
    return str(made.get("variant") or made.get("file") or "?"), str(
        now["variant"] or now["file"]
    )


def LoadPcae(path: str | Path | None = None):
    """The PCAE encoder from ``path`` (default: the weights shipped with lfd_drake).

    ``path`` is a weights file or the name of a shipped variant
    (:data:`PCAE_VARIANTS`): ``"generic"`` (the default; pretrained on generic
    shapes only, the thesis's skill-agnostic PCAE) or ``"task"`` (pretrained on the
    task objects' clouds). Without ``path``, the environment variable
    ``LFD_DRAKE_PCAE`` (:data:`PCAE_ENV`), if set, names one of those.

    Raises:
        FileNotFoundError: no such weights file.
        lfd_drake.learning.pcae.WeightsError: a damaged or invalid file (a
            ``ValueError`` naming it).
    """
    # Here, not at the top: it imports torch, which only the features need.
    from lfd_drake.learning.pcae import PcaeFeatures

    path = PcaeWeightsPath(path)
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no PCAE weights; train them with `lfd-drake pretrain-pcae`"
        )
    return PcaeFeatures.from_file(path, encoder_only=True)


@dc.dataclass
class PerceptionChain:
    """The systems :func:`AddPerceptionChain` added, and its output ports."""

    segmenter: ObjectSegmenter
    pose: ObjectPoseEstimator
    action: ActionFrame
    encoder: PointCloudEncoder | None
    ports: dict


def AddPerceptionChain(
    builder: DiagramBuilder,
    station,
    scenario,
    object_name: str,
    *,
    camera: str = "camera",
    pcae=None,
    segmentation: SegmentationConfig | None = None,
    pose: PoseConfig | None = None,
    with_features: bool = True,
    prefix: str = "perception",
) -> PerceptionChain:
    """Adds segmenter, pose estimator, action frame and (optionally) encoder.

    Returns the systems and the output ports by name: ``object_cloud``,
    ``has_observation``, ``object_mask``, ``X_WO``, ``pose_valid``, ``action`` and
    ``features``. ``pcae`` defaults to :func:`LoadPcae`'s shipped weights.
    """
    cam = scenario.cameras[camera]
    if not (cam.depth and cam.label):
        raise ValueError(
            f"cameras.{camera}: perception needs depth and label images "
            "(depth: true, label: true)"
        )
    robot = scenario.robot.model_instance
    segmenter = builder.AddNamedSystem(
        f"{prefix}.segmenter",
        ObjectSegmenter(
            cam,
            RobotLabels(station, robot),
            segmentation or SegmentationConfigFor(scenario, object_name),
        ),
    )
    builder.Connect(
        station.GetOutputPort(f"{camera}.depth_image"),
        segmenter.GetInputPort("depth_image"),
    )
    builder.Connect(
        station.GetOutputPort(f"{camera}.label_image"),
        segmenter.GetInputPort("label_image"),
    )
    builder.Connect(
        station.GetOutputPort(f"{camera}.X_WC"), segmenter.GetInputPort("X_WC")
    )
    estimator = builder.AddNamedSystem(
        f"{prefix}.pose",
        ObjectPoseEstimator(pose or PoseConfigFor(scenario, object_name)),
    )
    builder.Connect(
        segmenter.GetOutputPort("object_cloud"), estimator.GetInputPort("object_cloud")
    )
    action = builder.AddNamedSystem(f"{prefix}.action", ActionFrame())
    builder.Connect(station.GetOutputPort(f"{robot}.X_WE"), action.GetInputPort("X_WE"))
    builder.Connect(estimator.GetOutputPort("X_WO"), action.GetInputPort("X_WO"))
    builder.Connect(
        estimator.GetOutputPort("pose_valid"), action.GetInputPort("pose_valid")
    )
    ports = {
        "object_cloud": segmenter.GetOutputPort("object_cloud"),
        "has_observation": segmenter.GetOutputPort("has_observation"),
        "object_mask": segmenter.GetOutputPort("object_mask"),
        "X_WO": estimator.GetOutputPort("X_WO"),
        "pose_valid": estimator.GetOutputPort("pose_valid"),
        "action": action.GetOutputPort("action"),
    }
    encoder = None
    if with_features:
        encoder = builder.AddNamedSystem(
            f"{prefix}.encoder", PointCloudEncoder(pcae or LoadPcae())
        )
        builder.Connect(
            segmenter.GetOutputPort("object_cloud"),
            encoder.GetInputPort("object_cloud"),
        )
        builder.Connect(estimator.GetOutputPort("X_WO"), encoder.GetInputPort("X_WO"))
        builder.Connect(
            estimator.GetOutputPort("pose_valid"), encoder.GetInputPort("pose_valid")
        )
        ports["features"] = encoder.GetOutputPort("features")
    return PerceptionChain(segmenter, estimator, action, encoder, ports)
