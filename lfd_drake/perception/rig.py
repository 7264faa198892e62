"""A station built for rendering chosen configurations, and the perception chain on it.

No simulation: the plant's positions are set and the camera renders them.
:class:`StaticCameraRig` holds the station, its contexts, the depth-noise system and
the object's perception (segmenter, pose estimator); :class:`FrameRenderer` renders a
stored demonstration's frames (``lfd-drake dataset features``,
:mod:`lfd_drake.tools.features`). Ground truth is used only to set the scene.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram

from lfd_drake.perception.config import (
    PoseConfigFor,
    RobotLabels,
    SegmentationConfigFor,
)
from lfd_drake.perception.systems import (
    ObjectPoseEstimator,
    ObjectSegmenter,
)
from lfd_drake.sim.scenario import LoadScenario, Scenario
from lfd_drake.sim.station import GetPlant, MakeStation

__all__ = ["FrameRenderer", "StaticCameraRig"]


class StaticCameraRig:
    """A station built for rendering chosen configurations (no simulation): its
    context, the plant and camera sub-contexts, the depth-noise system (None when
    the scenario has none), and the object's segmenter, pose estimator, base body
    (``object_base``) and outcome joint (``object_joint``; None for a container
    without one, a bowl). Shared by
    :class:`FrameRenderer` and :class:`lfd_drake.perception.evaluate.PerceptionProbe`.
    """

    def __init__(self, station: Diagram, scenario: Scenario, object_name: str) -> None:
        self.scenario = scenario
        self.object_name = object_name
        self.station = station
        self.context = station.CreateDefaultContext()
        self.plant = GetPlant(station)
        self.plant_context = station.GetMutableSubsystemContext(
            self.plant, self.context
        )
        self.sensor = station.GetSubsystemByName("camera")
        self.sensor_context = station.GetMutableSubsystemContext(
            self.sensor, self.context
        )
        names = {s.get_name() for s in station.GetSystems()}
        self.noise = (
            station.GetSubsystemByName("camera.depth_noise")
            if "camera.depth_noise" in names
            else None
        )
        self.robot_labels = RobotLabels(station, scenario.robot.model_instance)
        self.segmenter = ObjectSegmenter(
            scenario.cameras["camera"],
            self.robot_labels,
            SegmentationConfigFor(scenario, object_name),
        )
        self.estimator = ObjectPoseEstimator(PoseConfigFor(scenario, object_name))
        self.obj = next(o for o in scenario.objects if o.name == object_name)
        instance = self.plant.GetModelInstanceByName(object_name)
        self.object_base = self.plant.GetBodyByName(self.obj.base_body, instance)
        self.object_joint = (
            self.plant.GetJointByName(self.obj.outcome_joint, instance)
            if self.obj.outcome_joint
            else None
        )


class FrameRenderer(StaticCameraRig):
    """The station of a demo's scenario, rendering a given configuration.

    Args:
        scenario_yaml: the demo's ``scenario_yaml``; colour is switched on.
        object_name: the perceived object.
        rgb: render the colour image too.
    """

    def __init__(self, scenario_yaml: str, object_name: str, rgb: bool = True) -> None:
        scenario = LoadScenario(data=scenario_yaml)
        if scenario.pieces.model_instance:
            # A demo stores the robot, object pose and opening, not where each
            # piece was: its frames cannot be rendered again.
            raise ValueError(
                f"{object_name}: the scenario has pieces "
                f"('pieces.model_instance: {scenario.pieces.model_instance}') whose "
                "poses a demo does not store; its frames cannot be re-rendered"
            )
        scenario = LoadScenario(
            data=f"cameras: {{camera: {{rgb: {'true' if rgb else 'false'}}}}}",
            defaults=scenario,
        )
        super().__init__(
            MakeStation(scenario, camera_holds=False), scenario, object_name
        )
        self._panda = self.plant.GetModelInstanceByName(scenario.robot.model_instance)
        self.rgb = bool(rgb)

    def set_state(self, q_panda: np.ndarray, X_WO: np.ndarray, lid: float) -> None:
        self.plant.SetFreeBodyPose(
            self.plant_context, self.object_base, RigidTransform(X_WO)
        )
        q = self.plant.GetPositions(self.plant_context).copy()
        q[self.object_joint.position_start()] = float(lid)
        self.plant.SetPositions(self.plant_context, q)
        self.plant.SetPositions(
            self.plant_context, self._panda, np.asarray(q_panda, float)
        )

    def render(self) -> dict[str, Any]:
        """Colour (H, W, 4 uint8, if on), noisy depth, labels, ``X_WC``, and the
        perception chain's ``points`` (N, 3) and ``X_WO`` / ``pose_valid``."""
        s, c = self.sensor, self.sensor_context
        depth = s.depth_image_32F_output_port().Eval(c).data[:, :, 0].copy()
        if self.noise is not None:
            depth = self.noise.apply(depth)
        labels = s.label_image_output_port().Eval(c).data[:, :, 0]
        X_WC = s.body_pose_in_world_output_port().Eval(c)
        seg = self.segmenter.segment(depth, labels, X_WC)
        X_WO, ok = self.estimator.estimate(seg["points"])
        out = {
            "depth": depth,
            "X_WC": X_WC,
            "points": seg["points"],
            "X_WO": X_WO,
            "pose_valid": bool(ok) and len(seg["points"]) > 0,
        }
        if self.rgb:
            out["rgb"] = np.array(s.color_image_output_port().Eval(c).data, copy=True)
        return out
