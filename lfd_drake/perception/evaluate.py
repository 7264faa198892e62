"""Perception against ground truth, for tests and ``lfd-drake bench perception``.

Ground truth (label image, object poses, lid angles) is read here only to score
the perception chain; the chain itself never sees it.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from lfd_drake.perception.geometry import segmentation_iou
from lfd_drake.perception.rig import StaticCameraRig
from lfd_drake.perception.systems import PointCloudEncoder
from lfd_drake.sim.scripted import GeometryOf, object_path, to_world
from lfd_drake.sim.station import (
    MakeControllerPlant,
    MakeStation,
    ResetRobot,
    SolveInverseKinematics,
)


class PerceptionProbe(StaticCameraRig):
    """Renders views of one object with the station camera and scores perception.

    Each :meth:`View` draws the object pose from the scenario's distribution, the
    lid angle (a drawer's opening) uniformly, and the arm either at home or near
    the box (a pose of the scripted paths, by IK), then renders noisy depth + labels.
    """

    def __init__(self, scenario, object_name: str, pcae=None) -> None:
        super().__init__(MakeStation(scenario), scenario, object_name)
        self.encoder = PointCloudEncoder(pcae) if pcae is not None else None
        self.controller_plant = MakeControllerPlant(scenario)
        instance = self.plant.GetModelInstanceByName(object_name)
        self.object_ids = [int(b) for b in self.plant.GetBodyIndices(instance)]

    def View(
        self,
        rng: np.random.Generator,
        lid_angle: float | None = None,
        arm_near_box: bool = False,
        X_WO: RigidTransform | None = None,
    ) -> dict:
        """Renders one view; returns images, ground truth and perception outputs."""
        o = self.obj
        if X_WO is None:
            yaw = np.radians(rng.uniform(*o.yaw_range_deg))
            X_WO = RigidTransform(
                RollPitchYaw(0, 0, yaw),
                [rng.uniform(*o.x_range), rng.uniform(*o.y_range), 0.0],
            )
        self.plant.SetFreeBodyPose(self.plant_context, self.object_base, X_WO)
        geom = GeometryOf(self.object_name)
        angle = rng.uniform(0, geom.max_opening) if lid_angle is None else lid_angle
        q = self.plant.GetPositions(self.plant_context).copy()
        q[self.object_joint.position_start()] = angle
        self.plant.SetPositions(self.plant_context, q)
        q_arm = None
        if arm_near_box:
            skill = "open" if angle < 0.5 * geom.max_opening else "close"
            _, poses, names = object_path(geom, skill).as_tuple()
            pick = [i for i, n in enumerate(names) if n in ("approach", "start")]
            X_WE = to_world(X_WO, [poses[int(rng.choice(pick))]])[0]
            q_arm = SolveInverseKinematics(
                self.scenario, X_WE, controller_plant=self.controller_plant
            )
        ResetRobot(self.station, self.context, self.scenario, q_arm)
        clean = self.sensor.depth_image_32F_output_port().Eval(self.sensor_context)
        clean = np.array(clean.data[:, :, 0])
        depth = self.noise.apply(clean) if self.noise is not None else clean
        labels = np.array(
            self.sensor.label_image_output_port()
            .Eval(self.sensor_context)
            .data[:, :, 0]
        )
        X_WC = self.sensor.body_pose_in_world_output_port().Eval(self.sensor_context)
        return self.Perceive(depth, labels, X_WC) | {
            "depth": depth,
            "label": labels,
            "X_WC": X_WC,
            "true_X_WO": X_WO,
            "true_lid_angle": angle,
            "arm_near_box": arm_near_box,
        }

    def Perceive(self, depth, labels, X_WC) -> dict:
        t = time.perf_counter()
        seg = self.segmenter.segment(depth, labels, X_WC)
        X_WO, ok = self.estimator.estimate(seg["points"])
        features = None
        if self.encoder is not None and ok:
            features = self.encoder.encode(seg["points"], X_WO)
        seconds = time.perf_counter() - t
        return {
            "points": seg["points"],
            "mask": seg["mask"],
            "X_WO": X_WO,
            "pose_valid": ok,
            "features": features,
            "seconds": seconds,
        }

    def Score(self, view: dict) -> dict:
        """IoU against the label image, position [cm] and yaw [deg] errors, and the
        fraction of robot points that the self-filter removed."""
        s = self.segmenter.pixel_stride()
        labels = view["label"][::s, ::s]
        valid = np.isfinite(view["depth"][::s, ::s])
        true = np.isin(labels, self.object_ids) & valid
        robot = np.isin(labels, self.robot_labels) & valid
        robot_kept = np.count_nonzero(view["mask"] & robot)
        X, Xt = view["X_WO"], view["true_X_WO"]
        dyaw = RollPitchYaw(Xt.rotation().inverse() @ X.rotation()).yaw_angle()
        return {
            "iou": segmentation_iou(view["mask"], true),
            "pos_err_cm": 100
            * float(np.linalg.norm((X.translation() - Xt.translation())[:2])),
            "yaw_err_deg": abs(float(np.degrees(dyaw))),
            "robot_pixels": int(np.count_nonzero(robot)),
            "robot_removed_fraction": 1.0
            - robot_kept / max(1, np.count_nonzero(robot)),
        }
