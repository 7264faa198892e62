"""What the perception chain takes from the station and the scenario: the
segmentation and pose settings (:class:`SegmentationConfig`, :class:`PoseConfig`) and
their values for an object of a scenario (:func:`SegmentationConfigFor`,
:func:`PoseConfigFor`), and the render labels of the robot and of the tool it holds
(:func:`RobotLabels`), which the self-filter removes."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.multibody.tree import JointIndex

from lfd_drake.sim.pour import CONTAINER_GEOMETRY
from lfd_drake.sim.scripted import GeometryOf
from lfd_drake.sim.station import GetPlant

__all__ = [
    "PoseConfig",
    "PoseConfigFor",
    "RobotLabels",
    "SegmentationConfig",
    "SegmentationConfigFor",
    "ToolInstances",
]


@dc.dataclass
class SegmentationConfig:
    """Geometric segmentation parameters (world frame, metres)."""

    table_height: float = 0.0
    table_tolerance: float = 0.01
    workspace_lower: tuple = (0.15, -0.45, -0.05)
    workspace_upper: tuple = (1.05, 0.45, 0.70)
    cluster_radius: float = 0.02
    min_cluster_points: int = 30
    #: Fewer object points than this is "no observation".
    min_object_points: int = 150
    #: Where the object is expected on the table, and how far from it to look.
    prior_xy: tuple = (0.5, 0.0)
    search_radius: float = 0.2
    #: Pieces split off by the arm's occlusion join within this of the centre.
    max_object_extent: float = 0.25
    #: A container's height [m]: points above it are not the container (what
    #: the held ladle carries, pieces in the air); None: no cap.
    max_object_height: float | None = None
    #: Use every ``pixel_stride``-th row and column of the depth image.
    pixel_stride: int = 1


@dc.dataclass
class PoseConfig:
    """Object pose from the segmented cloud (see ``object_pose_from_points``)."""

    table_height: float = 0.0
    #: Nominal world yaw of O [deg] for the sign of its x axis (lip -> hinge).
    yaw_prior_deg: float = 90.0
    #: The body's footprint along O's x (depth) and y (width) [m]. With both, the
    #: pose is fitted to the known footprint (robust to the arm's occlusion);
    #: without, the minimum-area rectangle of what is seen is taken as it is.
    body_depth: float | None = None
    body_width: float | None = None
    quantile: float = 0.005
    #: Where the robot base is (the side of the object it occludes) [m].
    base_xy: tuple = (0.0, 0.0)
    #: A visible extent this much short of the known size counts as occluded.
    occlusion_tolerance: float = 0.01
    #: Quantile taken as a footprint edge, and how far the closed lid reaches
    #: behind the hinge-side wall [m].
    edge_quantile: float = 0.99
    back_overhang: float = 0.005
    #: Rotational symmetry of the footprint [deg]: the fitted rectangle's yaw is
    #: taken modulo this, nearest the prior (90: rectangle; 45: octagon).
    symmetry_deg: float = 90.0
    #: When set, the yaw is instead searched within this many degrees of the
    #: prior (0.5 deg steps) for the smallest bounding box of the footprint: for
    #: shapes whose occluded footprint's minimum-area rectangle can turn far from
    #: the true edges (an octagon, a cabinet with the arm in front).
    yaw_window_deg: float | None = None
    #: The pose is fitted to at most this many of the cloud's points (strided).
    max_points: int = 5000
    #: A round object (a bowl): the radius of its rim [m] and the rim's height
    #: above the table. The centre is the circle of that radius fitted to the
    #: rim's points (:func:`~lfd_drake.perception.pose.fit_circle`); a round body
    #: has no yaw of its own, so the yaw is ``yaw_prior_deg``.
    round_radius: float | None = None
    rim_height: float | None = None


def ToolInstances(plant, robot: str = "panda") -> list:
    """The model instances welded to the robot (a held tool: the ladle)."""
    instance = plant.GetModelInstanceByName(robot)
    tools = set()
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        parent, child = joint.parent_body(), joint.child_body()
        if (
            joint.type_name() == "weld"
            and parent.model_instance() == instance
            and child.model_instance() != instance
        ):
            tools.add(child.model_instance())
    return sorted(tools)


def RobotLabels(station, robot: str = "panda") -> list[int]:
    """Render labels of the robot's geometry and of any tool welded to it (for
    the self-filter: a robot knows its own shape and what it holds)."""
    plant = GetPlant(station)
    scene_graph = station.GetSubsystemByName("scene_graph")
    context = scene_graph.CreateDefaultContext()
    inspector = scene_graph.get_query_output_port().Eval(context).inspector()
    labels = []
    instance = plant.GetModelInstanceByName(robot)
    bodies = list(plant.GetBodyIndices(instance))
    for tool in ToolInstances(plant, robot):
        bodies += plant.GetBodyIndices(tool)
    for body_index in bodies:
        frame_id = plant.GetBodyFrameIdIfExists(body_index)
        if frame_id is None:
            continue
        for gid in inspector.GetGeometries(frame_id):
            props = inspector.GetPerceptionProperties(gid)
            if props is not None and props.HasProperty("label", "id"):
                labels.append(int(props.GetProperty("label", "id")))
    return sorted(set(labels))


def SegmentationConfigFor(scenario, object_name: str) -> SegmentationConfig:
    """Segmentation settings with the object's prior position from the scenario
    (and a container's height: what is in it belongs to it, what is above not)."""
    obj = next(o for o in scenario.objects if o.name == object_name)
    return SegmentationConfig(
        prior_xy=(float(np.mean(obj.x_range)), float(np.mean(obj.y_range))),
        max_object_height=obj.interior_height if obj.kind == "container" else None,
    )


def PoseConfigFor(scenario, object_name: str) -> PoseConfig:
    """Pose settings with the object's yaw prior and footprint."""
    obj = next(o for o in scenario.objects if o.name == object_name)
    yaw_prior = float(np.mean(obj.yaw_range_deg))
    round_geom = CONTAINER_GEOMETRY.get(object_name)
    if round_geom is not None and round_geom.rim_radius is not None:
        return PoseConfig(
            yaw_prior_deg=yaw_prior,
            round_radius=round_geom.rim_radius,
            rim_height=round_geom.rim_height,
        )
    try:
        geom = GeometryOf(object_name)
    except ValueError:
        return PoseConfig(yaw_prior_deg=yaw_prior)
    return PoseConfig(
        yaw_prior_deg=yaw_prior,
        body_depth=geom.body_depth,
        body_width=geom.body_width,
        back_overhang=geom.back_overhang,
        symmetry_deg=geom.footprint_symmetry_deg,
        yaw_window_deg=geom.yaw_window_deg,
    )
