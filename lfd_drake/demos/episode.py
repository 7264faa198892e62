"""One built diagram that runs many episodes: station + pose trajectory + logging.

:class:`EpisodeRunner` builds the station once with a
:class:`~lfd_drake.sim.systems.PoseTrajectorySource` on ``panda.X_WE_desired``, and
for each episode resets a fresh context (object pose and opening drawn from the
scenario's seeded distribution, robot put at the path's first pose by IK), swaps
in the episode's path and simulates it. Demonstration recording, scripted checks,
benchmarks and RL rollouts all run through it.
"""

from __future__ import annotations

import dataclasses as dc
import time

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from lfd_drake.perception.geometry import resample_points
from lfd_drake.perception.pose import to_object_frame
from lfd_drake.perception.systems import AddPerceptionChain
from lfd_drake.sim.pour import ContainerGeometryOf, PourPathParams, pour_path
from lfd_drake.sim.replay import AddTrajectoryLogger, TrajectoryLog
from lfd_drake.sim.scenario import Scenario
from lfd_drake.sim.scripted import (
    GeometryOf,
    LidPathParams,
    StartOpening,
    object_path,
    to_world,
)
from lfd_drake.sim.station import (
    GetPlant,
    MakeControllerPlant,
    MakeStation,
    RandomizeObjects,
    ResetRobot,
    SolveInverseKinematics,
)
from lfd_drake.sim.systems import MakePosePath, PoseTrajectorySource


class UnreachablePathError(RuntimeError):
    """A path whose first pose the arm cannot reach (no IK solution)."""


def AddEpisodeStation(
    builder: DiagramBuilder,
    scenario: Scenario,
    *,
    meshcat: Meshcat | None = None,
    include_cameras: bool = True,
    camera_holds: bool = True,
):
    """Adds the station (named ``station``, see
    :func:`~lfd_drake.sim.station.MakeStation`) to ``builder`` and exports its robot
    inputs as the diagram's ``gripper`` (``{robot}.gripper_width_desired``) and
    ``use_robot_state`` (``{robot}.use_robot_state``), the two inputs every
    episode fixes in its context. The caller connects a trajectory source to
    ``{robot}.X_WE_desired``. Returns the station."""
    station = builder.AddNamedSystem(
        "station",
        MakeStation(
            scenario,
            meshcat=meshcat,
            include_cameras=include_cameras,
            camera_holds=camera_holds,
        ),
    )
    robot = scenario.robot.model_instance
    builder.ExportInput(
        station.GetInputPort(f"{robot}.gripper_width_desired"), "gripper"
    )
    builder.ExportInput(
        station.GetInputPort(f"{robot}.use_robot_state"), "use_robot_state"
    )
    return station


@dc.dataclass
class EpisodeResult:
    """What one episode produced (ground truth is for evaluation only)."""

    X_WO: dict[str, RigidTransform]
    final_opening: dict[str, float]
    opening_times: np.ndarray
    openings: dict[str, np.ndarray]
    object_displacement: dict[str, float]
    sim_seconds: float
    wall_seconds: float
    trajectory: TrajectoryLog | None = None
    #: Per sample time (``Run(sample_times=...)``): ``time``, ``q``, ``X_WE``
    #: and, with perception, ``X_WO``, ``action``, ``features``,
    #: ``no_observation``, optionally ``cloud``; plus ``lid_angle_true`` (ground
    #: truth, evaluation only).
    frames: dict | None = None

    @property
    def realtime_factor(self) -> float:
        return self.sim_seconds / max(self.wall_seconds, 1e-9)


class EpisodeRunner:
    """Builds the diagram once; :meth:`Run` simulates one episode in a new context."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        meshcat: Meshcat | None = None,
        include_cameras: bool = True,
        record_period: float | None = 1.0 / 30.0,
        opening_log_period: float = 0.05,
        perception_object: str | None = None,
        pcae=None,
        cloud_points: int = 0,
        camera_holds: bool = True,
    ) -> None:
        """
        Args:
            perception_object: add the perception chain for this object (needs
                the camera); its outputs are then sampled by ``Run``.
            pcae: the PCAE encoder (default: the shipped weights).
            cloud_points: also record the segmented cloud, resampled to this many
                points in the perceived object frame (0: no clouds).
            camera_holds: see :func:`~lfd_drake.sim.station.MakeStation`; a recorder
                that samples perception at given times renders only then with
                False.
        """
        self.scenario = scenario
        self.perception_object = perception_object
        self.cloud_points = int(cloud_points)
        builder = DiagramBuilder()
        self.station = AddEpisodeStation(
            builder,
            scenario,
            meshcat=meshcat,
            include_cameras=include_cameras,
            camera_holds=camera_holds,
        )
        first = RigidTransform()
        self.source = PoseTrajectorySource.AddToBuilder(
            builder, self.station, MakePosePath([0.0, 1.0], [first, first])
        )
        self._opening_loggers = {}
        for obj in scenario.objects:
            signal = obj.opening_signal
            self._opening_loggers[obj.name] = LogVectorOutput(
                self.station.GetOutputPort(f"{obj.name}.{signal}"),
                builder,
                opening_log_period,
            )
        self.logger = (
            AddTrajectoryLogger(builder, self.station, record_period)
            if record_period
            else None
        )
        if perception_object is not None:
            chain = AddPerceptionChain(
                builder, self.station, scenario, perception_object, pcae=pcae
            )
            for name, port in chain.ports.items():
                builder.ExportOutput(port, f"perception.{name}")
        self.diagram = builder.Build()
        self.controller_plant = MakeControllerPlant(scenario)
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator_config, self.simulator)

    def Reset(
        self,
        rng: np.random.Generator,
        openings: dict[str, float] | None = None,
    ):
        """Fresh context with objects drawn from the scenario; returns ``X_WO``s."""
        context = self.diagram.CreateDefaultContext()
        self.simulator.reset_context(context)
        station_context = self.station.GetMyMutableContextFromRoot(context)
        X_WO = RandomizeObjects(
            self.station, station_context, self.scenario, rng, openings
        )
        self.diagram.GetInputPort("gripper").FixValue(
            context, [self.scenario.robot.initial_gripper_width]
        )
        self.diagram.GetInputPort("use_robot_state").FixValue(context, False)
        return X_WO

    def Run(
        self,
        times: list[float],
        poses_W: list[RigidTransform],
        *,
        rng: np.random.Generator | None = None,
        openings: dict[str, float] | None = None,
        settle: float = 1.5,
        duration: float | None = None,
        X_WO: dict | None = None,
        metadata: dict | None = None,
        sample_times: list[float] | None = None,
    ) -> EpisodeResult:
        """Simulates one path (already in the world frame) from a reset context.

        If ``X_WO`` is None, the context is reset first with ``rng``/``openings``.
        The robot starts at rest at an IK solution of the path's first pose. The
        simulation runs to the path's end plus ``settle`` seconds, or for
        ``duration`` seconds when given.
        """
        if X_WO is None:
            X_WO = self.Reset(
                rng if rng is not None else np.random.default_rng(0), openings
            )
        context = self.simulator.get_mutable_context()
        station_context = self.station.GetMyMutableContextFromRoot(context)
        q0 = SolveInverseKinematics(
            self.scenario, poses_W[0], controller_plant=self.controller_plant
        )
        if q0 is None:
            raise UnreachablePathError(
                f"no IK solution for the path's first pose {poses_W[0].translation()}"
            )
        ResetRobot(self.station, station_context, self.scenario, q0)
        self.source.SetTrajectory(
            self.source.GetMyMutableContextFromRoot(context),
            MakePosePath(times, poses_W),
        )
        plant = GetPlant(self.station)
        plant_context = plant.GetMyContextFromRoot(context)
        start = {
            name: plant.EvalBodyPoseInWorld(
                plant_context,
                plant.GetBodyByName(o.base_body, plant.GetModelInstanceByName(name)),
            ).translation()
            for name, o in ((o.name, o) for o in self.scenario.objects)
        }
        self.simulator.Initialize()
        t_end = times[-1] + settle if duration is None else float(duration)
        wall = time.perf_counter()
        frames = None
        if sample_times is not None:
            samples = []
            for t in sorted(float(x) for x in sample_times if x <= t_end):
                self.simulator.AdvanceTo(t)
                samples.append(self.Sample(context, station_context))
            frames = {
                k: np.asarray([f[k] for f in samples])
                for k in (samples[0] if samples else {})
            }
        self.simulator.AdvanceTo(t_end)
        wall = time.perf_counter() - wall
        openings_log, final, moved = {}, {}, {}
        t_open = None
        for obj in self.scenario.objects:
            log = self._opening_loggers[obj.name].FindLog(context)
            t_open = np.array(log.sample_times())
            openings_log[obj.name] = np.array(log.data()[0])
            signal = obj.opening_signal
            final[obj.name] = float(
                self.station.GetOutputPort(f"{obj.name}.{signal}").Eval(
                    station_context
                )[0]
            )
            X_now = self.station.GetOutputPort(f"{obj.name}.ground_truth_X_WO").Eval(
                station_context
            )
            moved[obj.name] = float(
                np.linalg.norm(X_now.translation() - start[obj.name])
            )
        traj = None
        if self.logger is not None:
            traj = TrajectoryLog.FromLogger(
                self.logger,
                context,
                self.scenario,
                metadata,
                num_positions=plant.num_positions(),
            )
        return EpisodeResult(
            X_WO=X_WO,
            final_opening=final,
            opening_times=t_open if t_open is not None else np.zeros(0),
            openings=openings_log,
            object_displacement=moved,
            sim_seconds=t_end,
            wall_seconds=wall,
            trajectory=traj,
            frames=frames,
        )

    def Sample(self, context, station_context) -> dict:
        """One frame of what the robot knows (and the ground truth, separately), from
        the diagram's ``context`` and the station's ``station_context``: the fields
        of a recorded frame (:mod:`lfd_drake.data.format`)."""
        robot = self.scenario.robot.model_instance
        frame = {
            "time": context.get_time(),
            "q": np.array(
                self.station.GetOutputPort(f"{robot}.state").Eval(station_context)[:9]
            ),
            "X_WE": self.station.GetOutputPort(f"{robot}.X_WE")
            .Eval(station_context)
            .GetAsMatrix4(),
        }
        obj = self.perception_object
        if obj is None:
            return frame
        d = self.diagram
        valid = d.GetOutputPort("perception.pose_valid").Eval(context)[0] > 0.5
        X_WO = d.GetOutputPort("perception.X_WO").Eval(context)
        frame["X_WO"] = X_WO.GetAsMatrix4()
        frame["no_observation"] = not valid
        action = np.array(d.GetOutputPort("perception.action").Eval(context))
        frame["action"] = action if valid else np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
        frame["features"] = np.array(
            d.GetOutputPort("perception.features").Eval(context)
        )
        if self.cloud_points:
            pts = d.GetOutputPort("perception.object_cloud").Eval(context).xyzs().T
            if valid and len(pts):
                P_O = to_object_frame(pts, frame["X_WO"])
                frame["cloud"] = resample_points(P_O, self.cloud_points, seed=0)
            else:
                frame["cloud"] = np.zeros((self.cloud_points, 3))
        o = next(x for x in self.scenario.objects if x.name == obj)
        signal = o.opening_signal
        frame["lid_angle_true"] = float(
            self.station.GetOutputPort(f"{obj}.{signal}").Eval(station_context)[0]
        )
        return frame

    def RunScripted(
        self,
        object_name: str,
        skill: str,
        *,
        rng: np.random.Generator,
        params: LidPathParams | PourPathParams | None = None,
        **kwargs,
    ) -> EpisodeResult:
        """The scripted (no learning) open / close path of ``object_name``, or
        the pour into it (:func:`~lfd_drake.sim.pour.pour_path`)."""
        if skill == "pour":
            X_WO = self.Reset(rng)
            path = pour_path(ContainerGeometryOf(object_name), params)
        elif skill in ("open", "close"):
            start_opening = StartOpening(object_name, skill)
            X_WO = self.Reset(rng, {object_name: start_opening})
            path = object_path(GeometryOf(object_name), skill, params)
        else:
            raise ValueError(f"skill must be 'open', 'close' or 'pour', got '{skill}'")
        times, poses_O, names = path.as_tuple()
        meta = {"object": object_name, "skill": skill, "phases": names}
        meta.update(kwargs.pop("metadata", {}) or {})
        return self.Run(
            times,
            to_world(X_WO[object_name], poses_O),
            X_WO=X_WO,
            metadata=meta,
            **kwargs,
        )
