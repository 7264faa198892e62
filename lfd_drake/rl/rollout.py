"""One execution of an action model in Drake, judged by the learned goal model.

One diagram is built once and serves a whole policy search::

    trajectory source (DMP or keyframe HMM) -> station (panda.X_WE_desired)
    station cameras -> perception chain -> LatentEncoder -> HmmMonitor / HmmReward

:class:`RolloutDiagram` runs one execution in a fresh context of it with Drake's
``Simulator``: the object is placed from the scenario's seeded distribution, the
robot *perceives* it (the perception chain's ``X_WO`` at ``t = 0``, with the robot
at home), the action model's path (in the object frame ``O``, the frame of the
demonstrations' actions) is mapped through that perceived pose, the robot is put at
rest at an IK solution of the path's first pose, and the simulation runs to the
path's end plus ``settle`` seconds.

Reward and verdict come only from what the robot perceives:

* ``continuous`` mode: the frames are the camera's 10 Hz ticks, processed online by
  :class:`~lfd_drake.rl.systems.HmmReward` (forward-filtered POMRP reward;
  the return is its ``episode_return`` at the end) and
  :class:`~lfd_drake.rl.systems.HmmMonitor` (verdict: ``Verdict``, the goal
  model's batch rule on the observed latents).
* ``keyframe`` mode: the goal model was learned on the perception at the teacher's
  keyframes, so the frames are the perception at the generated keyframes' times
  (plus :data:`~lfd_drake.demos.recorder.KEYFRAME_SAMPLE_DELAY`, as the recorder samples
  them); the cameras render on demand, the latents are read from the
  :class:`~lfd_drake.rl.systems.LatentEncoder` at those times and the POMRP
  return is :func:`~lfd_drake.learning.reward.episode_return` of
  :func:`~lfd_drake.learning.reward.forward_beliefs` on them (the same computation
  as ``HmmReward``, which samples periodically).

The ground truth (``{object}.lid_angle``, ``{object}.ground_truth_X_WO``) is read
only after the run, to report success (:func:`~lfd_drake.demos.outcome.LabelOutcome`)
and the monitor's accuracy; nothing that learns sees it.

:class:`RolloutSpec` is the diagram as picklable values, from which worker processes
rebuild it (:func:`RolloutJob`, one rollout in a worker).
"""

from __future__ import annotations

import dataclasses as dc
import hashlib
import pickle
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from lfd_drake.demos.episode import AddEpisodeStation
from lfd_drake.demos.outcome import LabelOutcome
from lfd_drake.demos.recorder import KEYFRAME_SAMPLE_DELAY
from lfd_drake.execution import gc_paused, worker_cache
from lfd_drake.learning.goal_model import GoalHMM, MonitorResult
from lfd_drake.learning.protocols import Representation, StateValues
from lfd_drake.learning.reward import episode_return, forward_beliefs, step_rewards
from lfd_drake.perception.systems import AddPerceptionChain
from lfd_drake.rl.actions import ActionModel, start_opening
from lfd_drake.rl.systems import (
    DEFAULT_PERIOD,
    SAMPLE_DELAY,
    AddGoalMonitor,
    LatentEncoder,
)
from lfd_drake.rl.trajectory_sources import (
    DmpTrajectorySource,
    KeyframeTrajectorySource,
    ObjectFrameRollout,
)
from lfd_drake.sim.replay import AddTrajectoryLogger, TrajectoryLog
from lfd_drake.sim.scenario import CROP_CAMERAS, DumpScenario, LoadScenario, Scenario
from lfd_drake.sim.station import (
    GetPlant,
    MakeControllerPlant,
    RandomizeObjects,
    ResetRobot,
    SolveInverseKinematics,
)
from lfd_drake.sim.systems import MakePosePath, PoseTrajectorySource

if TYPE_CHECKING:
    from lfd_drake.learning.pcae import PcaeFeatures

__all__ = [
    "EARLY_STOP_FRAMES",
    "KEYFRAME_RETURNS",
    "RolloutDiagram",
    "RolloutJob",
    "RolloutOverrides",
    "RolloutResult",
    "RolloutSpec",
]

#: Keyframe-mode returns (:class:`RolloutDiagram`'s ``keyframe_return``).
KEYFRAME_RETURNS = ("sum", "mean", "last")

#: Consecutive certain frames before an early stop (``RlConfig.early_stop``).
EARLY_STOP_FRAMES = 3


def RolloutOverrides(*, crop_cameras: bool = False) -> str:
    """The YAML a rollout layers over its scenario file: no colour images
    (perception reads depth and labels only) and, with ``crop_cameras``, the
    cameras cropped to the scenario's ``perception_region``."""
    data = "cameras: {camera: {rgb: false}}"
    return f"{data}\n{CROP_CAMERAS}" if crop_cameras else data


@dc.dataclass
class RolloutResult:
    """One execution. ``ret`` (the learned POMRP return) and the monitor's
    verdict are from perception only; ``success``, ``final_opening`` and
    ``displacement`` are ground truth, for evaluation only."""

    ret: float
    monitor_success: bool
    monitor_score: float
    monitor_reason: str
    success: bool
    final_opening: float
    displacement: float
    max_opening: float
    min_opening: float
    n_frames: int
    n_observed: int
    perceived: bool
    X_WO_perceived: np.ndarray
    sim_seconds: float
    wall_seconds: float
    #: With ``record_frames``: ``time`` (F,), ``latent`` (F, d), ``valid`` (F,),
    #: ``rewards`` (F,) (the offline per-step rewards on those frames).
    frames: dict | None = None
    trajectory: TrajectoryLog | None = None
    #: The lid angle over time (ground truth, for plots): ``(times, angles)``.
    lid_trace: tuple[np.ndarray, np.ndarray] | None = None
    #: With ``early_stop``: when the run stopped (None: it ran to its end).
    stopped_at: float | None = None

    def record(self) -> dict:
        """JSON-able summary (no arrays)."""
        return {
            "return": float(self.ret),
            "monitor_success": bool(self.monitor_success),
            "monitor_score": float(self.monitor_score)
            if np.isfinite(self.monitor_score)
            else None,
            "monitor_reason": self.monitor_reason,
            "success": bool(self.success),
            "monitor_correct": bool(self.monitor_success == self.success),
            "final_opening": float(self.final_opening),
            "displacement": float(self.displacement),
            "max_opening": float(self.max_opening),
            "min_opening": float(self.min_opening),
            "n_frames": int(self.n_frames),
            "n_observed": int(self.n_observed),
            "perceived": bool(self.perceived),
            "sim_seconds": float(self.sim_seconds),
            "wall_seconds": float(self.wall_seconds),
            # Only with early stopping (the default records stay as they were).
            **({"stopped_at": self.stopped_at} if self.stopped_at is not None else {}),
        }


@dc.dataclass
class RolloutSpec:
    """Everything a :class:`RolloutDiagram` is built from, as picklable values.

    Drake objects are not pickled: a worker process rebuilds the diagram from
    this (:meth:`Build`, memoised per process by
    :func:`lfd_drake.execution.worker_cache` under :meth:`key`). ``scenario_yaml``
    is the scenario as YAML text (:func:`~lfd_drake.sim.scenario.DumpScenario`; a
    scenario file plus its inline layer loads to the same text), the learned
    parts are the fitted objects themselves (plain Python / numpy / torch).
    ``options`` are :class:`RolloutDiagram`'s keyword arguments other than
    ``meshcat`` (``pcae``, ``period``, ``settle``, ``record_period``).
    """

    scenario_yaml: str
    object_name: str
    skill: str
    action_model: ActionModel
    representation: Representation
    goal_hmm: GoalHMM
    mrp_values: StateValues | np.ndarray
    options: dict = dc.field(default_factory=dict)

    @staticmethod
    def FromFile(
        scenario_file: str | Path,
        data: str | None,
        object_name: str,
        skill: str,
        action_model: ActionModel,
        representation: Representation,
        goal_hmm: GoalHMM,
        mrp_values: StateValues | np.ndarray,
        **options: Any,
    ) -> RolloutSpec:
        """A spec from a scenario file and its inline YAML layer."""
        scenario = LoadScenario(filename=scenario_file, data=data)
        return RolloutSpec(
            DumpScenario(scenario),
            object_name,
            skill,
            action_model,
            representation,
            goal_hmm,
            mrp_values,
            dict(options),
        )

    def key(self) -> str:
        """A digest of the pickled fields: equal specs share a built diagram.

        Computed once and pickled with the spec, so every worker's copy has the
        key of the original (re-pickling an unpickled copy need not give the
        same bytes)."""
        cached = self.__dict__.get("_key")
        if cached is None:
            fields = {f.name: getattr(self, f.name) for f in dc.fields(self)}
            cached = hashlib.sha1(pickle.dumps(fields, protocol=4)).hexdigest()
            self.__dict__["_key"] = cached
        return cached

    def __getstate__(self) -> dict:
        self.key()
        return dict(self.__dict__)

    def Build(self, *, meshcat: Meshcat | None = None) -> RolloutDiagram:
        """The :class:`RolloutDiagram` of this spec."""
        return RolloutDiagram(
            LoadScenario(data=self.scenario_yaml),
            self.object_name,
            self.skill,
            self.action_model,
            self.representation,
            self.goal_hmm,
            self.mrp_values,
            meshcat=meshcat,
            _spec=self,
            **self.options,
        )


def RolloutJob(
    spec: RolloutSpec,
    theta: np.ndarray,
    rng_seed: list[int],
    record_frames: bool = False,
    metadata: dict | None = None,
    keep_trajectory: bool = True,
    early_stop: float | None = None,
) -> RolloutResult:
    """One rollout in a worker: the spec's diagram (built once per process) run
    with ``default_rng(rng_seed)``; plain arrays come back."""
    diagram = worker_cache(f"rollout-diagram-{spec.key()}", spec.Build)
    res = diagram.Rollout(
        np.asarray(theta),
        np.random.default_rng(list(rng_seed)),
        record_frames=record_frames,
        metadata=metadata,
        early_stop=early_stop,
    )
    if not keep_trajectory:
        res.trajectory = None
    return res


class RolloutDiagram:
    """Station + perception + goal monitor/reward + the action model's source,
    built once; :meth:`Rollout` runs one execution in a fresh context.

    Args:
        scenario: the station's scenario (its cameras need depth and labels).
        object_name, skill: what is manipulated and how.
        action_model: a fitted :class:`~lfd_drake.rl.actions.ActionModel` (its
            mode picks the source and the sampling, see the module docstring).
        representation, goal_hmm, mrp_values: the learned goal model: a
            :class:`~lfd_drake.learning.protocols.Representation`, a fitted
            :class:`~lfd_drake.learning.goal_model.GoalHMM` and
            :class:`~lfd_drake.learning.reward.MrpValues` (or its values).
        meshcat: show the executions live.
        pcae: the PCAE encoder (default the shipped weights).
        settle: seconds simulated after the path's end.
        record_period: period of the replay logger (None: no replays).
        keyframe_return: keyframe mode's return from the POMRP step rewards at
            the keyframes: ``"sum"`` (the thesis's ``sum_t p_t . V``, default),
            ``"mean"`` (the sum over the number of keyframes) or ``"last"`` (the
            last keyframe's reward: only where the execution ended up counts).
        keyframe_dwell: keyframe mode: the path rests this long at each generated
            keyframe and the frame is read at the end of the rest (as a teacher's
            snapshot after a pause); 0 (default) reads it mid-motion.
        keyframe_final_frame: keyframe mode: one more frame at the end of the
            settle period (default off).
    """

    def __init__(
        self,
        scenario: Scenario,
        object_name: str,
        skill: str,
        action_model: ActionModel,
        representation: Representation,
        goal_hmm: GoalHMM,
        mrp_values: StateValues | np.ndarray,
        *,
        meshcat: Meshcat | None = None,
        pcae: PcaeFeatures | None = None,
        period: float = DEFAULT_PERIOD,
        settle: float = 1.5,
        record_period: float | None = 1.0 / 30.0,
        keyframe_return: str = "sum",
        keyframe_dwell: float = 0.0,
        keyframe_final_frame: bool = False,
        _spec: RolloutSpec | None = None,
    ) -> None:
        self._spec = _spec
        self._spec_args = (
            scenario,
            object_name,
            skill,
            action_model,
            representation,
            goal_hmm,
            mrp_values,
            {
                "pcae": pcae,
                "period": period,
                "settle": settle,
                "record_period": record_period,
                "keyframe_return": keyframe_return,
                "keyframe_dwell": keyframe_dwell,
                "keyframe_final_frame": keyframe_final_frame,
            },
        )
        if keyframe_return not in KEYFRAME_RETURNS:
            raise ValueError(
                f"keyframe_return must be one of {KEYFRAME_RETURNS}, got "
                f"{keyframe_return!r}"
            )
        self.keyframe_return = keyframe_return
        if keyframe_dwell < 0:
            raise ValueError(f"keyframe_dwell must be >= 0, got {keyframe_dwell}")
        self.keyframe_dwell = float(keyframe_dwell)
        self.keyframe_final_frame = bool(keyframe_final_frame)
        self.scenario = scenario
        self.object_name = object_name
        self.skill = skill
        self.action_model = action_model
        self.mode = action_model.mode
        self.goal_hmm = goal_hmm
        self.values = np.asarray(getattr(mrp_values, "values_", mrp_values), float)
        self.period = float(period)
        self.settle = float(settle)
        self._start_opening = start_opening(object_name, skill)
        continuous = self.mode == "continuous"
        camera = scenario.cameras["camera"]
        self.offset = float(getattr(camera, "capture_offset", 0.0)) + SAMPLE_DELAY

        builder = DiagramBuilder()
        self.station = AddEpisodeStation(
            builder, scenario, meshcat=meshcat, camera_holds=continuous
        )
        if continuous:
            self.source = DmpTrajectorySource.AddToBuilder(
                builder,
                self.station,
                action_model.model,
                RigidTransform(),
                action_model.duration,
                action_model.start_pose_O,
                action_model.goal_pose_O,
            )
        else:
            self.source = KeyframeTrajectorySource.AddToBuilder(
                builder,
                self.station,
                action_model.model,
                RigidTransform(),
                dwell=self.keyframe_dwell,
            )
        self.chain = AddPerceptionChain(
            builder, self.station, scenario, object_name, pcae=pcae
        )
        if continuous:
            goal = AddGoalMonitor(
                builder,
                self.chain.ports,
                representation,
                goal_hmm,
                self.values,
                self.period,
                offset=self.offset,
            )
            self.encoder = goal["encoder"]
            self.monitor = goal["monitor"]
            self.reward = goal["reward_system"]
        else:
            self.encoder = builder.AddNamedSystem(
                "goal.encoder",
                LatentEncoder(
                    representation,
                    input_dim=self.chain.ports["features"].size(),
                ),
            )
            builder.Connect(
                self.chain.ports["features"], self.encoder.GetInputPort("features")
            )
            builder.Connect(
                self.chain.ports["has_observation"],
                self.encoder.GetInputPort("has_observation"),
            )
            self.monitor = self.reward = None
        obj = next(o for o in scenario.objects if o.name == object_name)
        self._signal = obj.opening_signal
        self.logger = (
            AddTrajectoryLogger(builder, self.station, record_period)
            if record_period
            else None
        )
        self._opening_logger = LogVectorOutput(
            self.station.GetOutputPort(f"{object_name}.{self._signal}"), builder, 0.05
        )
        self.diagram = builder.Build()
        self.diagram.set_name("rl_rollouts")
        self.controller_plant = MakeControllerPlant(scenario)
        self.simulator = Simulator(self.diagram)
        ApplySimulatorConfig(scenario.simulator_config, self.simulator)

    @property
    def spec(self) -> RolloutSpec:
        """What this diagram was built from, picklable (workers rebuild it)."""
        if self._spec is None:
            scenario, *rest, options = self._spec_args
            if options["pcae"] is None:
                options = {k: v for k, v in options.items() if k != "pcae"}
            self._spec = RolloutSpec(DumpScenario(scenario), *rest, options)
        return self._spec

    # ------------------------------------------------------------------ helpers
    def _PerceiveObject(self, context: Context) -> tuple[RigidTransform, bool]:
        """The perceived ``X_WO`` at ``t = 0`` (robot at home) and whether valid.

        With sampled cameras (continuous mode) the image at ``t = 0`` exists only
        after the first tick: a copy of the context is advanced just past it; the
        rollout's own context is not touched.
        """
        pose = self.chain.pose
        if self.mode == "continuous":
            look = context.Clone()
            # Hold the robot where it is while it looks.
            X_WE = ResetRobot(
                self.station,
                self.station.GetMyMutableContextFromRoot(look),
                self.scenario,
            )
            # The plain PoseTrajectorySource setter: no rollout, just a hold.
            PoseTrajectorySource.SetTrajectory(
                self.source,
                self.source.GetMyMutableContextFromRoot(look),
                MakePosePath([0.0, 1.0], [X_WE, X_WE]),
            )
            sim = Simulator(self.diagram, look)
            sim.Initialize()
            sim.AdvanceTo(self.offset)
            ctx = pose.GetMyContextFromRoot(look)
        else:
            ctx = pose.GetMyContextFromRoot(context)
        valid = pose.GetOutputPort("pose_valid").Eval(ctx)[0] > 0.5
        return RigidTransform(pose.GetOutputPort("X_WO").Eval(ctx)), bool(valid)

    def _ReadLatent(self, context: Context) -> tuple[np.ndarray, bool]:
        ctx = self.encoder.GetMyContextFromRoot(context)
        z = np.array(self.encoder.GetOutputPort("latent").Eval(ctx))
        ok = self.encoder.GetOutputPort("latent_valid").Eval(ctx)[0] > 0.5
        return z, bool(ok)

    def _Certain(self, context: Context, threshold: float) -> bool:
        """The monitor says success and the belief on terminal states >= threshold."""
        mc = self.monitor.GetMyContextFromRoot(context)
        if not self.monitor.OnlineSuccess(mc):
            return False
        belief = self.reward.GetBelief(self.reward.GetMyContextFromRoot(context))
        terminal = sorted(self.goal_hmm.terminal_states_)
        return float(belief[terminal].sum()) >= threshold

    def _GroundTruth(self, context: Context) -> tuple[float, np.ndarray]:
        sc = self.station.GetMyContextFromRoot(context)
        angle = float(
            self.station.GetOutputPort(f"{self.object_name}.{self._signal}").Eval(sc)[0]
        )
        X = self.station.GetOutputPort(f"{self.object_name}.ground_truth_X_WO").Eval(sc)
        return angle, np.array(X.translation())

    # ------------------------------------------------------------------ rollout
    def Rollout(
        self,
        theta: np.ndarray,
        rng: np.random.Generator,
        *,
        record_frames: bool = False,
        metadata: dict | None = None,
        early_stop: float | None = None,
    ) -> RolloutResult:
        """One execution of parameters ``theta`` with the object drawn by ``rng``.

        ``early_stop`` (continuous mode; off by default, it changes the numbers):
        once the action path has ended, the run stops at the first camera frame
        where, for :data:`EARLY_STOP_FRAMES` frames in a row, the monitor's
        online verdict is success and the reward's filtered belief on the
        goal's terminal states is at least ``early_stop``. The return is then the
        return so far plus the frames left to the full run's end at the last
        frame's reward (the terminal states absorb); ground truth and verdict are
        those at the stop (the lid could still move in the skipped settling).
        """
        wall = time.perf_counter()
        context = self.diagram.CreateDefaultContext()
        self.simulator.reset_context(context)
        rollout, X_WO, perceived, p_start = self._Start(context, theta, rng)
        t_end = float(rollout.times[-1]) + self.settle
        times = self._FrameTimes(rollout, t_end, record_frames)
        self.simulator.Initialize()
        checks = self._CheckTimes(rollout, t_end, early_stop)
        with gc_paused():
            Z, ok, stop = self._Simulate(context, times, checks, t_end, early_stop)
        ret, verdict, n_frames, n_observed = self._Judge(context, Z, ok, t_end, stop)
        frames = None
        if record_frames or self.mode == "keyframe":
            frames = self._Frames(times, Z, ok)
        angle, p_end = self._GroundTruth(context)
        log = self._opening_logger.FindLog(context)
        lid_log = np.asarray(log.data()[0])
        moved = float(np.linalg.norm(p_end - p_start))
        traj = self._Trajectory(context, metadata)
        return RolloutResult(
            ret=float(ret),
            monitor_success=bool(verdict.success) if verdict is not None else False,
            monitor_score=float(verdict.score) if verdict is not None else np.nan,
            monitor_reason=str(verdict.reason) if verdict is not None else "none",
            success=LabelOutcome(self.skill, angle, moved, self.object_name),
            final_opening=angle,
            displacement=moved,
            max_opening=float(lid_log.max()) if lid_log.size else angle,
            min_opening=float(lid_log.min()) if lid_log.size else angle,
            n_frames=int(n_frames),
            n_observed=int(n_observed),
            perceived=perceived,
            X_WO_perceived=X_WO.GetAsMatrix4(),
            sim_seconds=t_end if stop is None else stop,
            wall_seconds=time.perf_counter() - wall,
            stopped_at=stop,
            frames=frames if record_frames or self.mode == "keyframe" else None,
            trajectory=traj,
            lid_trace=(np.array(log.sample_times()), lid_log.copy()),
        )

    # ------------------------------------------------------------ rollout steps
    def _Start(
        self, context: Context, theta: np.ndarray, rng: np.random.Generator
    ) -> tuple[ObjectFrameRollout, RigidTransform, bool, np.ndarray]:
        """The start of an execution in ``context``: the object placed by ``rng``,
        perceived, the path of ``theta`` mapped through the perceived pose, the
        robot at rest at its first pose. Returns ``(rollout, X_WO perceived,
        perceived and reachable, the object's true start position)``."""
        station_context = self.station.GetMyMutableContextFromRoot(context)
        RandomizeObjects(
            self.station,
            station_context,
            self.scenario,
            rng,
            {self.object_name: self._start_opening},
        )
        self.diagram.GetInputPort("gripper").FixValue(
            context, [self.scenario.robot.initial_gripper_width]
        )
        self.diagram.GetInputPort("use_robot_state").FixValue(context, False)
        ResetRobot(self.station, station_context, self.scenario)
        _, p_start = self._GroundTruth(context)
        X_WO, perceived = self._PerceiveObject(context)
        source_context = self.source.GetMyMutableContextFromRoot(context)
        rollout = self.source.SetParameters(source_context, theta, X_WO=X_WO)
        X_WE0 = X_WO @ RigidTransform(
            _quaternion(rollout.poses_O[0, 3:]), rollout.poses_O[0, :3]
        )
        q0 = SolveInverseKinematics(
            self.scenario, X_WE0, controller_plant=self.controller_plant
        )
        if q0 is None:
            perceived = False  # unreachable start: the robot stays at home
        else:
            ResetRobot(self.station, station_context, self.scenario, q0)
        return rollout, X_WO, perceived, p_start

    def _NumTicks(self, t_end: float) -> int:
        """The number of camera frames a run to ``t_end`` processes."""
        return int(np.floor((t_end - self.offset) / self.period + 1e-9)) + 1

    def _FrameTimes(
        self, rollout: ObjectFrameRollout, t_end: float, record_frames: bool
    ) -> np.ndarray:
        """When the latents are read: every camera frame (continuous mode, with
        ``record_frames``; else none) or the generated keyframes (keyframe mode)."""
        if self.mode == "continuous":
            n = self._NumTicks(t_end)
            times = self.offset + SAMPLE_DELAY + self.period * np.arange(n)
            return times[times <= t_end] if record_frames else np.zeros(0)
        times = np.asarray(rollout.keyframes.keyframe_times) + rollout.times[0]
        times = times + KEYFRAME_SAMPLE_DELAY
        times = times[times <= t_end]
        if self.keyframe_final_frame:
            times = np.append(times, t_end)
        return times

    def _CheckTimes(
        self, rollout: ObjectFrameRollout, t_end: float, early_stop: float | None
    ) -> np.ndarray:
        """The camera frames after the path's end where an early stop is tested."""
        if early_stop is None or self.mode != "continuous":
            return np.zeros(0)
        ticks = (
            self.offset + SAMPLE_DELAY + self.period * np.arange(self._NumTicks(t_end))
        )
        return ticks[(ticks >= float(rollout.times[-1])) & (ticks <= t_end)]

    def _Simulate(
        self,
        context: Context,
        times: np.ndarray,
        checks: np.ndarray,
        t_end: float,
        early_stop: float | None,
    ) -> tuple[np.ndarray, np.ndarray, float | None]:
        """Runs the initialised simulation to ``t_end`` (or an early stop),
        reading the latents at ``times``. Returns ``(latents (F, d), valid (F,),
        the stop time or None)``."""
        latents, valid = [], []
        stop = None
        certain = 0
        # Without checks: exactly the frame times (keyframe times may repeat).
        for t in np.union1d(times, checks) if len(checks) else times:
            self.simulator.AdvanceTo(float(t))
            if t in times:
                z, ok = self._ReadLatent(context)
                latents.append(z)
                valid.append(ok)
            if t in checks:
                certain = certain + 1 if self._Certain(context, early_stop) else 0
                if certain >= EARLY_STOP_FRAMES:
                    stop = float(t)
                    break
        if stop is None:
            self.simulator.AdvanceTo(t_end)
        d = self.encoder.latent_dim
        Z = np.asarray(latents, dtype=np.float64).reshape(-1, d)
        return Z, np.asarray(valid, dtype=bool), stop

    def _Judge(
        self,
        context: Context,
        Z: np.ndarray,
        ok: np.ndarray,
        t_end: float,
        stop: float | None,
    ) -> tuple[float, MonitorResult | None, int, int]:
        """The return and the monitor's verdict from what was perceived:
        ``(return, verdict or None, n_frames, n_observed)``."""
        if self.mode == "continuous":
            rc = self.reward.GetMyContextFromRoot(context)
            mc = self.monitor.GetMyContextFromRoot(context)
            ret = self.reward.GetReturn(rc)
            if stop is not None:
                # The frames the full run would still have processed.
                n_full = self._NumTicks(t_end)
                left = max(0, n_full - self.reward.GetNumSteps(rc))
                ret += left * float(self.reward.GetBelief(rc) @ self.values)
            verdict = self.monitor.Verdict(mc)
            n_frames = self.monitor.GetNumSteps(mc)
            n_observed = self.monitor.GetNumObserved(mc)
            return ret, verdict, n_frames, n_observed
        if ok.any():
            X = np.where(ok[:, None], Z, np.nan)
            beliefs = forward_beliefs(self.goal_hmm.hmm_, X, observed=ok)
            ret = episode_return(beliefs, self.values)
            if self.keyframe_return == "mean":
                ret /= len(ok)
            elif self.keyframe_return == "last":
                ret = float(beliefs[-1] @ self.values)
            verdict = self.goal_hmm.monitor(Z[ok])
        else:
            ret = 0.0
            verdict = None
        return ret, verdict, int(len(ok)), int(ok.sum())

    def _Frames(self, times: np.ndarray, Z: np.ndarray, ok: np.ndarray) -> dict:
        """The frames read and their offline POMRP step rewards."""
        rewards = np.zeros(len(ok))
        if ok.any():
            X = np.where(ok[:, None], Z, np.nan)
            rewards = step_rewards(
                forward_beliefs(self.goal_hmm.hmm_, X, observed=ok), self.values
            )
        return {"time": times, "latent": Z, "valid": ok, "rewards": rewards}

    def _Trajectory(
        self, context: Context, metadata: dict | None
    ) -> TrajectoryLog | None:
        """The run's replay (None without a logger)."""
        if self.logger is None:
            return None
        meta = {
            "object": self.object_name,
            "skill": self.skill,
            "mode": self.mode,
            **(metadata or {}),
        }
        return TrajectoryLog.FromLogger(
            self.logger,
            context,
            self.scenario,
            meta,
            num_positions=GetPlant(self.station).num_positions(),
        )


def _quaternion(wxyz: np.ndarray) -> Quaternion:
    q = np.asarray(wxyz, dtype=np.float64)
    return Quaternion(q / np.linalg.norm(q))
