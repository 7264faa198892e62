"""Perception against ground truth, for tests and ``lfd-drake bench perception``.

Ground truth (label image, object poses, lid angles, fill fractions) is read here
only to score the perception chain; the chain itself never sees it.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from lfd_drake.perception.geometry import segmentation_iou
from lfd_drake.perception.rig import StaticCameraRig
from lfd_drake.perception.systems import PointCloudEncoder
from lfd_drake.sim.pour import (
    ContainerGeometryOf,
    PieceBodies,
    PiecePositions,
    inside_mask,
    pile_in_container,
    pour_path,
)
from lfd_drake.sim.scripted import GeometryOf, object_path, to_world
from lfd_drake.sim.station import (
    MakeControllerPlant,
    MakeStation,
    ResetRobot,
    SolveInverseKinematics,
)


class PerceptionProbe(StaticCameraRig):
    """Renders views of one object with the station camera and scores perception.

    Each :meth:`View` draws the object pose from the scenario's distribution, its
    state uniformly (a lid's angle, a drawer's opening, a container's fill
    fraction) and the arm either at home or near the object (a pose of the
    scripted paths, by IK), then renders noisy depth + labels. A container's
    pieces not in it stay in the held cup; those in it lie in a static pile
    (:func:`~lfd_drake.sim.pour.pile_in_container`) and count as the object.
    """

    def __init__(self, scenario, object_name: str, pcae=None) -> None:
        super().__init__(MakeStation(scenario), scenario, object_name)
        self.encoder = PointCloudEncoder(pcae) if pcae is not None else None
        self.controller_plant = MakeControllerPlant(scenario)
        instance = self.plant.GetModelInstanceByName(object_name)
        self.object_ids = [int(b) for b in self.plant.GetBodyIndices(instance)]
        self.pieces = (
            PieceBodies(self.plant, scenario.pieces)
            if scenario.pieces.model_instance
            else []
        )
        if self.obj.kind == "container" and not self.pieces:
            raise ValueError(
                f"{object_name}: a container's views need the scenario's pieces "
                "(pieces.model_instance is empty)"
            )

    def _ArmNear(self, rng: np.random.Generator, X_WO, state: float):
        """Joint positions with the hand at a pose of the object's scripted path
        (the start or approach of opening a closed lid, closing an open one, or a
        pour)."""
        if self.obj.kind == "container":
            path = pour_path(ContainerGeometryOf(self.object_name))
            _, poses, names = path.as_tuple()
            picks = ("start", "approach", "lower")
        else:
            geom = GeometryOf(self.object_name)
            skill = "open" if state < 0.5 * geom.max_opening else "close"
            _, poses, names = object_path(geom, skill).as_tuple()
            picks = ("approach", "start")
        pick = [i for i, n in enumerate(names) if n in picks]
        X_WE = to_world(X_WO, [poses[int(rng.choice(pick))]])[0]
        return SolveInverseKinematics(
            self.scenario, X_WE, controller_plant=self.controller_plant
        )

    def _Fill(self, X_WO: RigidTransform, fill: float, rng: np.random.Generator):
        """Moves ``round(fill * pieces)`` of the pieces (resting in the cup) into a
        pile in the container at ``X_WO``; returns the fraction inside."""
        radius = self.scenario.pieces.radius
        count = int(round(fill * len(self.pieces)))
        pile = pile_in_container(
            ContainerGeometryOf(self.object_name), count, radius, rng
        )
        for body, p_O in zip(self.pieces, pile, strict=False):
            self.plant.SetFreeBodyPose(
                self.plant_context, body, RigidTransform(X_WO @ p_O)
            )
        return count / len(self.pieces)

    def View(
        self,
        rng: np.random.Generator,
        lid_angle: float | None = None,
        arm_near_box: bool = False,
        X_WO: RigidTransform | None = None,
        fill: float | None = None,
    ) -> dict:
        """Renders one view; returns images, ground truth (``true_state``: the
        lid angle, opening or fill fraction; ``true_lid_angle`` for a joint) and
        perception outputs."""
        o = self.obj
        if X_WO is None:
            yaw = np.radians(rng.uniform(*o.yaw_range_deg))
            X_WO = RigidTransform(
                RollPitchYaw(0, 0, yaw),
                [rng.uniform(*o.x_range), rng.uniform(*o.y_range), 0.0],
            )
        self.plant.SetFreeBodyPose(self.plant_context, self.object_base, X_WO)
        if o.kind == "container":
            state = rng.uniform(0.0, 1.0) if fill is None else fill
        else:
            geom = GeometryOf(self.object_name)
            state = rng.uniform(0, geom.max_opening) if lid_angle is None else lid_angle
        angle = state if o.kind != "container" else o.initial_opening
        if self.object_joint is not None:
            q = self.plant.GetPositions(self.plant_context).copy()
            q[self.object_joint.position_start()] = angle
            self.plant.SetPositions(self.plant_context, q)
        q_arm = self._ArmNear(rng, X_WO, state) if arm_near_box else None
        ResetRobot(self.station, self.context, self.scenario, q_arm)
        if o.kind == "container":
            state = self._Fill(X_WO, state, rng)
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
            "true_state": state,
            # The pieces' labels inside a container (part of the object).
            "true_contents": (self._PiecesIn(X_WO) if o.kind == "container" else []),
            "true_lid_angle": angle if self.object_joint is not None else None,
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

    def _PiecesIn(self, X_WO: RigidTransform) -> list[int]:
        """Labels (body indices) of the pieces now inside the container at
        ``X_WO``: part of the object."""
        o = self.obj
        p_WP = PiecePositions(self.plant, self.plant_context, self.scenario.pieces)
        inside = inside_mask(X_WO, p_WP, o.interior_radius, o.interior_height)
        return [int(b.index()) for b, m in zip(self.pieces, inside, strict=True) if m]

    def Score(self, view: dict) -> dict:
        """IoU against the label image, position [cm] and yaw [deg] errors, and the
        fraction of robot points that the self-filter removed."""
        s = self.segmenter.pixel_stride()
        labels = view["label"][::s, ::s]
        valid = np.isfinite(view["depth"][::s, ::s])
        true = np.isin(labels, self.object_ids + view["true_contents"]) & valid
        config = self.segmenter.config()
        if config.max_object_height is not None:
            # A container is what is below its interior height (an open lid
            # standing above it is not part of what is segmented).
            heights = self.segmenter.pixel_heights(view["depth"], view["X_WC"])
            true &= heights < config.table_height + config.max_object_height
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
