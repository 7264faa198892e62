"""The station: the Panda, the table, articulated objects and an RGBD camera.

:func:`MakeStation` builds one Drake ``Diagram`` from a :class:`~lfd_drake.sim.scenario.
Scenario`, in the way ``manipulation.station.MakeHardwareStation`` does, and exports
its ports as ``{instance}.{signal}``:

.. pydrake_system::

    name: station
    input_ports:
    - panda.X_WE_desired
    - panda.gripper_width_desired
    - panda.use_robot_state (optional)
    output_ports:
    - panda.state
    - panda.X_WE
    - panda.q_desired
    - camera.rgb_image
    - camera.depth_image
    - camera.depth_image_clean
    - camera.label_image
    - camera.X_WC
    - box1.lid_angle
    - box1.ground_truth_X_WO
    - plant.state
    - body_poses
    - query_object
    - contact_results

``panda.X_WE_desired`` (``RigidTransform``) is the desired pose of the end-effector
frame E (tool centre point between the finger pads, z along the fingers) in the world;
differential IK integrates it into joint positions that an inverse-dynamics controller
tracks. ``panda.gripper_width_desired`` is the finger opening [m]. These two are
required: connect them or fix them in the context; one left unconnected fails at its
first evaluation with a ``RuntimeError`` that names it (:class:`ExportedInput`).
``panda.use_robot_state`` (``bool``) is optional: unconnected it is false, and
differential IK integrates from its own state (:func:`ResetRobot` sets it).

Per object the ground-truth ports (``{name}.lid_angle`` [rad] for a hinged lid,
``{name}.opening`` [m] for a drawer, ``{name}.fill_fraction`` for a container, see
``ObjectConfig.opening_signal``; and ``{name}.ground_truth_X_WO``) exist for
evaluation only: nothing that learns may read
them. Camera ports exist for every camera in the scenario (prefixed by its name); the
depth image carries the scenario's noise model, ``depth_image_clean`` does not.
"""

from __future__ import annotations

import os

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    MakeRenderEngineVtk,
    Meshcat,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.parsing import (
    FlattenModelDirectives,
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, ModelInstanceIndex
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    MatrixGain,
    Multiplexer,
    StateInterpolatorWithDiscreteDerivative,
    ZeroOrderHold,
)
from pydrake.systems.sensors import (
    ImageDepth32F,
    ImageLabel16I,
    ImageRgba8U,
    RgbdSensor,
)
from pydrake.visualization import ApplyVisualizationConfig

from lfd_drake.resources import models_dir
from lfd_drake.sim.camera_meshes import UseCameraMeshes
from lfd_drake.sim.depth_noise import DepthNoise
from lfd_drake.sim.panda import (
    ARM_JOINTS,
    FINGER_JOINTS,
    PANDA_PACKAGE,
    VISUAL_MAX_FACES,
    ensure_panda_model,
)
from lfd_drake.sim.pour import FillFraction, PlacePieces
from lfd_drake.sim.scenario import ObjectConfig, Scenario, ScenarioError
from lfd_drake.sim.systems import FramePose, JointOpening

#: Name of the end-effector frame E added to the Panda's hand.
EE_FRAME = "panda_tcp"


def ConfigurePackageMap(parser: Parser, scenario: Scenario | None = None) -> None:
    """Registers ``package://lfd_drake`` (``models/``) and the offline Panda (its
    visual meshes at ``scenario.robot.visual_max_faces``)."""
    pm = parser.package_map()
    if not pm.Contains("lfd_drake"):
        pm.Add("lfd_drake", str(models_dir()))
    if not pm.Contains(PANDA_PACKAGE):
        faces = (
            scenario.robot.visual_max_faces
            if scenario is not None
            else VISUAL_MAX_FACES
        )
        pm.Add(PANDA_PACKAGE, str(ensure_panda_model(max_faces=faces)))


def _flat_directives(scenario: Scenario, parser: Parser) -> ModelDirectives:
    return FlattenModelDirectives(
        ModelDirectives(directives=scenario.directives), parser.package_map()
    )


def _add_ee_frame(plant: MultibodyPlant, instance, scenario: Scenario) -> None:
    hand = plant.GetBodyByName(scenario.robot.hand_body, instance)
    plant.AddFrame(
        FixedOffsetFrame(
            EE_FRAME,
            hand.body_frame(),
            RigidTransform([0.0, 0.0, scenario.robot.tcp_offset]),
        )
    )


def MakeControllerPlant(scenario: Scenario) -> MultibodyPlant:
    """A plant with only the robot (welded as in the scenario) and any tool welded
    to it, for control and IK.

    It has the robot's nine joints (7 arm + 2 fingers) and the frame E
    (:data:`EE_FRAME`); it is finalized.
    """
    plant = MultibodyPlant(scenario.plant_config.time_step)
    parser = Parser(plant)
    ConfigurePackageMap(parser, scenario)
    name = scenario.robot.model_instance
    directives = _flat_directives(scenario, parser).directives
    # Tools welded to the robot (the ladle) are part of it: their mass is known.
    tools = {
        d.add_weld.child.split("::", 1)[0]
        for d in directives
        if d.add_weld is not None and d.add_weld.parent.startswith(f"{name}::")
    }
    keep = []
    for d in directives:
        is_robot = d.add_model is not None and d.add_model.name in {name, *tools}
        is_weld = d.add_weld is not None and (
            d.add_weld.child.startswith(f"{name}::")
            or d.add_weld.parent.startswith(f"{name}::")
        )
        if is_robot or is_weld:
            keep.append(d)
    if not keep:
        raise ScenarioError(
            f"directives: no add_model named '{name}' (robot.model_instance)"
        )
    ProcessModelDirectives(ModelDirectives(directives=keep), plant, parser)
    _add_ee_frame(plant, plant.GetModelInstanceByName(name), scenario)
    plant.Finalize()
    return plant


class ExportedInput(LeafSystem):
    """Passes one of the station's exported inputs through to the system it feeds,
    and names the exported port when it is left unconnected.

    .. pydrake_system::

        name: ExportedInput
        input_ports:
        - u
        output_ports:
        - y

    Drake cannot give an exported input a default value, and an unconnected one
    fails where it is first evaluated, deep inside the station (an internal
    ``Multiplexer``, or an assertion in differential IK that ends the process).
    This system is that first evaluation: its output raises ``RuntimeError``
    naming ``name`` (e.g. ``panda.X_WE_desired``) and how to supply it.

    Args:
        name: the exported port's name.
        model: an ``AbstractValue`` for an abstract port, or the size of a
            vector port.
    """

    def __init__(self, name: str, model: AbstractValue | int) -> None:
        super().__init__()
        self._name = name
        if isinstance(model, int):
            self._u = self.DeclareVectorInputPort("u", model)
            ticket = {self.input_port_ticket(self._u.get_index())}
            self.DeclareVectorOutputPort(
                "y", model, self._CalcVector, prerequisites_of_calc=ticket
            )
        else:
            self._u = self.DeclareAbstractInputPort("u", model)
            ticket = {self.input_port_ticket(self._u.get_index())}
            self.DeclareAbstractOutputPort(
                "y", model.Clone, self._CalcAbstract, prerequisites_of_calc=ticket
            )

    def _Eval(self, context: Context):
        if not self._u.HasValue(context):
            raise RuntimeError(
                f"the station's input '{self._name}' is not connected: connect a "
                f"source to station.GetInputPort('{self._name}') in the "
                f"DiagramBuilder, or fix it with station.GetInputPort("
                f"'{self._name}').FixValue(station_context, value)"
            )
        return self._u.Eval(context)

    def _CalcVector(self, context: Context, output) -> None:
        output.SetFromVector(self._Eval(context))

    def _CalcAbstract(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self._Eval(context))


def _add_renderer(scene_graph, name: str, renderer_class: str) -> None:
    if scene_graph.HasRenderer(name):
        return
    # Mesa's software rasteriser (llvmpipe, no GPU here) in the rendering thread:
    # with its helper threads a rollout ran 25-35 % slower on 2 cores
    # (docs/performance.md); parallelism comes from worker processes. The same
    # images either way. Set LP_NUM_THREADS yourself to choose otherwise.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    if renderer_class not in ("", "RenderEngineVtk"):
        raise ScenarioError(
            f"cameras: renderer_class '{renderer_class}' is not supported here; "
            "use RenderEngineVtk"
        )
    scene_graph.AddRenderer(name, MakeRenderEngineVtk(RenderEngineVtkParams()))


def _add_camera(
    builder, plant, scene_graph, name, config, scenario, holds: bool = True
) -> dict:
    """An RgbdSensor sampled at ``config.fps`` by zero-order holds.

    Only the images the config asks for (``rgb``, ``depth``, ``label``) are held
    and so rendered: each costs a render per sample (about 70, 20 and 30 ms at
    640x480 here), so a perception-only camera leaves colour off. With
    ``holds=False`` the images are rendered on demand instead, whenever a
    consumer evaluates them (e.g. a recorder sampling only at keyframes).
    """
    if config.X_PB.base_frame not in (None, "", "world"):
        raise ScenarioError(
            f"cameras.{name}.X_PB.base_frame: only 'world' is supported, "
            f"got '{config.X_PB.base_frame}'"
        )
    _add_renderer(scene_graph, config.renderer_name, config.renderer_class)
    color_camera, depth_camera = config.MakeCameras()
    X_PB = config.X_PB.GetDeterministicValue()
    sensor = builder.AddNamedSystem(
        name,
        RgbdSensor(
            parent_id=scene_graph.world_frame_id(),
            X_PB=X_PB,
            color_camera=color_camera,
            depth_camera=depth_camera,
        ),
    )
    builder.Connect(
        scene_graph.get_query_output_port(), sensor.query_object_input_port()
    )
    period = 1.0 / config.fps

    def held(port, model, signal: str):
        if not holds:
            return port
        zoh = builder.AddNamedSystem(
            f"{name}.{signal}_hold",
            ZeroOrderHold(period, AbstractValue.Make(model), config.capture_offset),
        )
        builder.Connect(port, zoh.get_input_port())
        return zoh.get_output_port()

    w, h = config.width, config.height
    ports = {f"{name}.X_WC": sensor.body_pose_in_world_output_port()}
    if config.rgb:
        ports[f"{name}.rgb_image"] = held(
            sensor.color_image_output_port(), ImageRgba8U(w, h), "rgb_image"
        )
    if config.label:
        ports[f"{name}.label_image"] = held(
            sensor.label_image_output_port(), ImageLabel16I(w, h), "label_image"
        )
    if config.depth:
        clean = held(
            sensor.depth_image_32F_output_port(), ImageDepth32F(w, h), "depth_image"
        )
        ports[f"{name}.depth_image_clean"] = clean
        if scenario.depth_noise.enabled:
            noise = builder.AddNamedSystem(
                f"{name}.depth_noise",
                DepthNoise(scenario.depth_noise, w, h, scenario.random_seed),
            )
            builder.Connect(clean, noise.get_input_port())
            ports[f"{name}.depth_image"] = noise.get_output_port()
        else:
            ports[f"{name}.depth_image"] = clean
    return ports


def _add_panda_controller(builder, plant, scenario: Scenario) -> dict:
    robot = scenario.robot
    ctl = scenario.controller
    instance = plant.GetModelInstanceByName(robot.model_instance)
    controller_plant = MakeControllerPlant(scenario)
    nq = controller_plant.num_positions()
    if nq != 9 or controller_plant.num_actuators() != 9:
        raise ScenarioError(
            f"robot '{robot.model_instance}': expected 9 positions and 9 actuators "
            f"(7 arm + 2 fingers), got {nq} and {controller_plant.num_actuators()}"
        )
    for i, jname in enumerate(ARM_JOINTS + FINGER_JOINTS):
        j = controller_plant.GetJointByName(jname)
        if j.position_start() != i:
            raise ScenarioError(f"robot: joint '{jname}' is not position {i}")

    kp = np.r_[np.full(7, ctl.kp_arm), np.full(2, ctl.kp_fingers)]
    kd = 2.0 * np.sqrt(kp)
    controller = builder.AddNamedSystem(
        f"{robot.model_instance}.controller",
        InverseDynamicsController(
            controller_plant, kp, np.zeros(9), kd, has_reference_acceleration=False
        ),
    )
    controller.set_name(f"{robot.model_instance}.controller")
    builder.Connect(
        plant.get_state_output_port(instance),
        controller.get_input_port_estimated_state(),
    )
    builder.Connect(
        controller.get_output_port_control(), plant.get_actuation_input_port(instance)
    )

    params = DifferentialInverseKinematicsParameters(nq, nq)
    params.set_time_step(ctl.diff_ik_time_step)
    v_max = np.r_[np.full(7, ctl.joint_speed_limit), np.zeros(2)]
    params.set_joint_velocity_limits((-v_max, v_max))
    params.set_joint_position_limits(
        (
            controller_plant.GetPositionLowerLimits(),
            controller_plant.GetPositionUpperLimits(),
        )
    )
    q_nominal = np.r_[robot.home_q, np.zeros(2)]
    params.set_nominal_joint_position(q_nominal)
    params.set_joint_centering_gain(
        np.diag(np.r_[np.full(7, ctl.joint_centering_gain), np.zeros(2)])
    )
    diff_ik = builder.AddNamedSystem(
        f"{robot.model_instance}.diff_ik",
        DifferentialInverseKinematicsIntegrator(
            controller_plant,
            controller_plant.world_frame(),
            controller_plant.GetFrameByName(EE_FRAME),
            ctl.diff_ik_time_step,
            params,
        ),
    )
    # q_desired = [arm q from diff IK (7); width / 2; width / 2].
    mux = builder.AddNamedSystem(f"{robot.model_instance}.q_mux", Multiplexer([nq, 1]))
    select = np.zeros((9, nq + 1))
    select[:7, :7] = np.eye(7)
    select[7:, nq] = 0.5
    q_desired = builder.AddNamedSystem(
        f"{robot.model_instance}.q_desired", MatrixGain(select)
    )
    builder.Connect(diff_ik.GetOutputPort("joint_positions"), mux.get_input_port(0))
    builder.Connect(mux.get_output_port(), q_desired.get_input_port())
    interp = builder.AddNamedSystem(
        f"{robot.model_instance}.desired_state",
        StateInterpolatorWithDiscreteDerivative(
            nq, scenario.plant_config.time_step, suppress_initial_transient=True
        ),
    )
    builder.Connect(q_desired.get_output_port(), interp.get_input_port())
    builder.Connect(interp.get_output_port(), controller.get_input_port_desired_state())
    # Diff IK integrates from its own state; it is reset from the robot on demand.
    builder.Connect(
        plant.get_state_output_port(instance), diff_ik.GetInputPort("robot_state")
    )

    hand = plant.GetBodyByName(robot.hand_body, instance)
    ee_pose = builder.AddNamedSystem(
        f"{robot.model_instance}.ee_pose",
        FramePose(hand.index(), RigidTransform([0.0, 0.0, robot.tcp_offset])),
    )
    builder.Connect(plant.get_body_poses_output_port(), ee_pose.get_input_port())
    name = robot.model_instance
    # The required inputs pass through ExportedInput, so that an unconnected one
    # fails naming the exported port; use_robot_state is optional (false).
    X_WE_desired = builder.AddNamedSystem(
        f"{name}.X_WE_desired",
        ExportedInput(f"{name}.X_WE_desired", AbstractValue.Make(RigidTransform())),
    )
    builder.Connect(
        X_WE_desired.get_output_port(), diff_ik.GetInputPort("X_AE_desired")
    )
    width = builder.AddNamedSystem(
        f"{name}.gripper_width_desired",
        ExportedInput(f"{name}.gripper_width_desired", 1),
    )
    builder.Connect(width.get_output_port(), mux.get_input_port(1))
    return {
        "inputs": {
            f"{name}.X_WE_desired": X_WE_desired.get_input_port(),
            f"{name}.gripper_width_desired": width.get_input_port(),
            f"{name}.use_robot_state": diff_ik.GetInputPort("use_robot_state"),
        },
        "outputs": {
            f"{name}.state": plant.get_state_output_port(instance),
            f"{name}.X_WE": ee_pose.get_output_port(),
            f"{name}.q_desired": q_desired.get_output_port(),
        },
    }


def _joint_names(plant: MultibodyPlant, instance) -> list[str]:
    return sorted(plant.get_joint(i).name() for i in plant.GetJointIndices(instance))


def _object_ports(builder, plant, obj: ObjectConfig) -> dict:
    try:
        instance = plant.GetModelInstanceByName(obj.name)
    except RuntimeError as e:
        raise ScenarioError(
            f"objects: '{obj.name}' is not a model instance in the directives"
        ) from e
    if obj.outcome_joint and not plant.HasJointNamed(obj.outcome_joint, instance):
        raise ScenarioError(
            f"objects: '{obj.name}'.outcome_joint: no joint '{obj.outcome_joint}' "
            f"in model instance '{obj.name}' (its joints: "
            f"{', '.join(_joint_names(plant, instance))})"
        )
    if not plant.HasBodyNamed(obj.base_body, instance):
        raise ScenarioError(
            f"objects: '{obj.name}'.base_body: no body '{obj.base_body}' in model "
            f"instance '{obj.name}'"
        )
    base = plant.GetBodyByName(obj.base_body, instance)
    signal = obj.opening_signal
    if obj.kind == "container":
        try:
            contents = plant.GetModelInstanceByName(obj.contents)
        except RuntimeError as e:
            raise ScenarioError(
                f"objects: '{obj.name}'.contents: '{obj.contents}' is not a model "
                "instance in the directives"
            ) from e
        opening = builder.AddNamedSystem(
            f"{obj.name}.{signal}",
            FillFraction(
                base.index(),
                plant.GetBodyIndices(contents),
                obj.interior_radius,
                obj.interior_height,
            ),
        )
        builder.Connect(plant.get_body_poses_output_port(), opening.get_input_port())
    else:
        joint = plant.GetJointByName(obj.outcome_joint, instance)
        opening = builder.AddNamedSystem(
            f"{obj.name}.{signal}",
            JointOpening(plant.num_multibody_states(), joint.position_start()),
        )
        builder.Connect(plant.get_state_output_port(), opening.get_input_port())
    pose = builder.AddNamedSystem(
        f"{obj.name}.ground_truth_pose", FramePose(base.index(), RigidTransform())
    )
    builder.Connect(plant.get_body_poses_output_port(), pose.get_input_port())
    return {
        f"{obj.name}.{signal}": opening.get_output_port(),
        f"{obj.name}.ground_truth_X_WO": pose.get_output_port(),
    }


def MakeStation(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    *,
    include_cameras: bool = True,
    camera_holds: bool = True,
) -> Diagram:
    """Builds the station diagram for ``scenario`` (see the module docstring).

    Args:
        scenario: a loaded :class:`~lfd_drake.sim.scenario.Scenario`.
        meshcat: if given, the plant is visualised there (scenario.visualization).
        include_cameras: set False to leave out every camera (physics-only runs).
        camera_holds: sample the cameras at their fps with zero-order holds
            (default); False renders on demand, when a consumer evaluates a port.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    plant.set_name("plant")
    scene_graph.set_name("scene_graph")
    parser = Parser(plant)
    ConfigurePackageMap(parser, scenario)
    try:
        ProcessModelDirectives(
            ModelDirectives(directives=scenario.directives), plant, parser
        )
    except RuntimeError as e:
        raise ScenarioError(f"directives: {str(e).removeprefix('error: ')}") from e
    try:
        panda = plant.GetModelInstanceByName(scenario.robot.model_instance)
    except RuntimeError as e:
        raise ScenarioError(
            f"robot.model_instance: '{scenario.robot.model_instance}' is not a model "
            "instance in the directives"
        ) from e
    _add_ee_frame(plant, panda, scenario)
    plant.Finalize()
    UseCameraMeshes(
        plant,
        scene_graph,
        panda,
        scenario.robot.visual_max_faces,
        scenario.robot.camera_max_faces,
    )

    inputs: dict = {}
    outputs: dict = {}
    robot_ports = _add_panda_controller(builder, plant, scenario)
    inputs.update(robot_ports["inputs"])
    outputs.update(robot_ports["outputs"])
    for obj in scenario.objects:
        outputs.update(_object_ports(builder, plant, obj))
    if include_cameras:
        for name, config in scenario.cameras.items():
            outputs.update(
                _add_camera(
                    builder, plant, scene_graph, name, config, scenario, camera_holds
                )
            )
    if meshcat is not None:
        ApplyVisualizationConfig(scenario.visualization, builder, meshcat=meshcat)

    outputs["plant.state"] = plant.get_state_output_port()
    outputs["body_poses"] = plant.get_body_poses_output_port()
    outputs["query_object"] = scene_graph.get_query_output_port()
    outputs["contact_results"] = plant.get_contact_results_output_port()
    for name, port in inputs.items():
        builder.ExportInput(port, name)
    for name, port in outputs.items():
        builder.ExportOutput(port, name)
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram


def GetPlant(station: Diagram) -> MultibodyPlant:
    """The station's ``MultibodyPlant``."""
    return station.GetSubsystemByName("plant")


def RandomizeObjects(
    station: Diagram,
    station_context: Context,
    scenario: Scenario,
    rng: np.random.Generator,
    openings: dict[str, float] | None = None,
) -> dict[str, RigidTransform]:
    """Draws each object's pose from the scenario's ranges and sets its opening.

    ``openings`` overrides ``initial_opening`` per object name. Returns the drawn
    ``X_WO`` per object.
    """
    plant = GetPlant(station)
    plant_context = station.GetMutableSubsystemContext(plant, station_context)
    poses = {}
    for obj in scenario.objects:
        instance = plant.GetModelInstanceByName(obj.name)
        base = plant.GetBodyByName(obj.base_body, instance)
        x = rng.uniform(*obj.x_range)
        y = rng.uniform(*obj.y_range)
        yaw = np.radians(rng.uniform(*obj.yaw_range_deg))
        X_WO = RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [x, y, 0.0])
        if base.is_floating_base_body():
            plant.SetFreeBodyPose(plant_context, base, X_WO)
        else:
            raise ScenarioError(
                f"objects: '{obj.name}.{obj.base_body}' is not a free body; its pose "
                "cannot be randomised"
            )
        poses[obj.name] = X_WO
        if not obj.outcome_joint:
            continue
        opening = (openings or {}).get(obj.name, obj.initial_opening)
        joint = plant.GetJointByName(obj.outcome_joint, instance)
        q = plant.GetPositions(plant_context).copy()
        q[joint.position_start()] = opening
        plant.SetPositions(plant_context, q)
    return poses


def CheckOpenings(
    station: Diagram, scenario: Scenario, openings: dict[str, float]
) -> None:
    """Raises :class:`ScenarioError` unless every name of ``openings`` is an
    object of the scenario and its value is finite and within the limits of the
    object's ``outcome_joint``."""
    plant = GetPlant(station)
    objects = {obj.name: obj for obj in scenario.objects}
    for name, value in openings.items():
        if name not in objects:
            raise ScenarioError(
                f"opening of '{name}': not an object of the scenario (objects: "
                f"{', '.join(sorted(objects)) or 'none'})"
            )
        obj = objects[name]
        if not obj.outcome_joint:
            raise ScenarioError(
                f"opening of '{name}': a {obj.kind} without an outcome_joint has "
                "no opening to set"
            )
        instance = plant.GetModelInstanceByName(name)
        joint = plant.GetJointByName(obj.outcome_joint, instance)
        low = float(joint.position_lower_limits()[0])
        high = float(joint.position_upper_limits()[0])
        unit = "rad" if obj.kind == "hinged_lid" else "m"
        if not (np.isfinite(value) and low <= value <= high):
            raise ScenarioError(
                f"opening of '{name}': {value:g} {unit} is outside the limits "
                f"[{low:g}, {high:g}] {unit} of its joint '{obj.outcome_joint}'"
            )


def ResetRobot(
    station: Diagram,
    station_context: Context,
    scenario: Scenario,
    q_arm: np.ndarray | None = None,
) -> RigidTransform:
    """Puts the Panda at ``q_arm`` (default home) at rest, with the controller,
    differential IK and desired-state interpolator consistent with it, and the
    scenario's pieces (if any) at rest in the cup it holds.

    Returns the end-effector pose ``X_WE`` there, a natural value to fix on
    ``panda.X_WE_desired`` for holding still.
    """
    robot = scenario.robot
    q_arm = np.asarray(robot.home_q if q_arm is None else q_arm, dtype=float)
    plant = GetPlant(station)
    plant_context = station.GetMutableSubsystemContext(plant, station_context)
    panda = plant.GetModelInstanceByName(robot.model_instance)
    w = robot.initial_gripper_width / 2
    q = np.r_[q_arm, w, w]
    plant.SetPositions(plant_context, panda, q)
    plant.SetVelocities(plant_context, panda, np.zeros(9))
    name = robot.model_instance
    diff_ik = station.GetSubsystemByName(f"{name}.diff_ik")
    diff_ik.SetPositions(
        station.GetMutableSubsystemContext(diff_ik, station_context), q
    )
    interp = station.GetSubsystemByName(f"{name}.desired_state")
    interp.set_initial_position(
        station.GetMutableSubsystemContext(interp, station_context), q
    )
    if scenario.pieces.model_instance:
        PlacePieces(plant, plant_context, scenario.pieces)
    hand = plant.GetBodyByName(robot.hand_body, panda)
    X_WH = plant.EvalBodyPoseInWorld(plant_context, hand)
    return X_WH @ RigidTransform([0.0, 0.0, robot.tcp_offset])


def StationInstances(station: Diagram) -> dict[str, ModelInstanceIndex]:
    """Model instance indices by name."""
    plant = GetPlant(station)
    return {
        plant.GetModelInstanceName(ModelInstanceIndex(i)): ModelInstanceIndex(i)
        for i in range(plant.num_model_instances())
    }


def SolveInverseKinematics(
    scenario: Scenario,
    X_WE: RigidTransform,
    q_guess: np.ndarray | None = None,
    *,
    position_tolerance: float = 1e-3,
    orientation_tolerance: float = 0.02,
    controller_plant: MultibodyPlant | None = None,
) -> np.ndarray | None:
    """Arm joint positions (7) that put E at ``X_WE``, or None when none is found.

    Solved globally (nonlinear program, joint limits, cost toward ``q_guess`` or
    home) on the controller plant with its own context, so no simulation context is
    touched.
    """
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    plant = controller_plant or MakeControllerPlant(scenario)
    context = plant.CreateDefaultContext()
    ik = InverseKinematics(plant, context, with_joint_limits=True)
    p = X_WE.translation()
    frame_E = plant.GetFrameByName(EE_FRAME)
    ik.AddPositionConstraint(
        frame_E,
        np.zeros(3),
        plant.world_frame(),
        p - position_tolerance,
        p + position_tolerance,
    )
    ik.AddOrientationConstraint(
        frame_E,
        RotationMatrix(),
        plant.world_frame(),
        X_WE.rotation(),
        orientation_tolerance,
    )
    q = ik.q()
    q0 = np.r_[scenario.robot.home_q if q_guess is None else q_guess, 0.0, 0.0]
    prog = ik.get_mutable_prog()
    prog.AddQuadraticErrorCost(np.eye(9), q0, q)
    prog.SetInitialGuess(q, q0)
    result = Solve(prog)
    if not result.is_success():
        return None
    return result.GetSolution(q)[:7]
