"""Policy improvement in Drake with the learned reward (thesis chapter 7).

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
only after the run, to report success (:func:`~lfd_drake.demos.teachers.LabelOutcome`)
and the monitor's accuracy; nothing that learns sees it.

:func:`RunPolicySearch` is the thesis's schedule: a greedy (mean-parameter)
execution before the first episode and after each episode, ``n_episodes`` (5)
episodes of ``n_rollouts`` (6) rollouts, PI2-ES-Cov
(:class:`~lfd_drake.learning.policy_search.PI2ESCov`) over the DMP weights
(continuous) or the keyframe HMM's emission means (keyframe). After each episode its
state (search state with its Generator, every execution's record) is written
atomically to ``OUT/rl_state.json``; a re-run resumes from there and continues
bit-identically. Greedy executions (and with ``save_rollouts`` every rollout) are
saved as :class:`~lfd_drake.sim.replay.TrajectoryLog` files under ``OUT/replays``
(``lfd-drake replay --list OUT``) with a Meshcat HTML page each.

The action models come from demonstrations (:func:`FitActionModel`); the front-door
scenarios fit them to demonstrations of a deliberately imperfect teacher
(:func:`ImperfectTeacherStyle`: a real teacher style whose sweep stops just short
of tipping the lid over), recorded by :func:`RecordActionDemos`.

Seeding: execution ``k`` of episode ``e`` draws its object pose from
``default_rng([seed, 1 + e, k])``; greedy execution ``j`` of every checkpoint from
``default_rng([seed, 0, j])`` (the same poses at every checkpoint, so the greedy
curve compares policies, not poses); the search's own Generator is seeded with
``seed``.
"""

from __future__ import annotations

import contextlib
import dataclasses as dc
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.dmp import PoseDmp, default_n_bases
from lfd_drake.learning.dmp import demo_params as dmp_demo_params
from lfd_drake.learning.policy_search import (
    PI2ESCov,
    PI2ESCovConfig,
    _from_json,
    _to_json,
)
from lfd_drake.learning.reward import episode_return, forward_beliefs, step_rewards
from lfd_drake.rl.systems import (
    DEFAULT_PERIOD,
    SAMPLE_DELAY,
    AddGoalMonitor,
    DmpTrajectorySource,
    KeyframeTrajectorySource,
    LatentEncoder,
)
from lfd_drake.sim.replay import AddTrajectoryLogger, TrajectoryLog
from lfd_drake.sim.scenario import Scenario
from lfd_drake.sim.systems import PoseTrajectorySource

__all__ = [
    "IMPERFECT_SWEEP_TO",
    "ActionDemo",
    "ActionModel",
    "RlConfig",
    "RolloutDiagram",
    "RolloutResult",
    "RolloutSpec",
    "FitActionModel",
    "ImperfectTeacherStyle",
    "LoadActionDemos",
    "RecordActionDemos",
    "RunPolicySearch",
    "SaveActionDemos",
    "start_opening",
]

#: Where the imperfect teacher's sweep ends [rad of lid angle], per skill: open
#: stops short of vertical (about 1.53 rad; the lid falls back), close does not
#: push the open lid back past vertical (it falls open again). The scripted
#: reference sweeps to 1.8 (open) and 1.2 (close).
IMPERFECT_SWEEP_TO: dict[str, tuple[float, float]] = {
    "open": (1.42, 1.50),
    "close": (1.56, 1.64),
}
#: Keyframe-mode returns (:class:`RolloutDiagram`'s ``keyframe_return``).
KEYFRAME_RETURNS = ("sum", "mean", "last")

#: Version of ``rl_state.json``.
STATE_VERSION = 1
STATE_FILE = "rl_state.json"
#: Consecutive certain frames before an early stop (``RlConfig.early_stop``).
EARLY_STOP_FRAMES = 3


def start_opening(object_name: str, skill: str) -> float:
    """The opening an execution of ``skill`` starts from (closed / fully open lid
    or pulled-out drawer: :func:`lfd_drake.sim.scripted.StartOpening`)."""
    from lfd_drake.sim.scripted import StartOpening

    return float(StartOpening(object_name, skill))


# --------------------------------------------------------------------------- demos


@dc.dataclass
class ActionDemo:
    """The action part of one demonstration: what an action model is fitted to.

    ``time`` (T,) from the first observed frame, ``actions`` (T, 7) the
    end-effector pose in the perceived object frame ``X_OE`` (xyz + quaternion
    wxyz), observed frames only. ``success`` / ``final_opening`` are the physics'
    label (ground truth, reported only).
    """

    time: np.ndarray
    actions: np.ndarray
    success: bool = False
    final_opening: float = float("nan")
    teacher: str = ""
    #: (T, F) perceptual features of the same frames (when recorded here).
    features: np.ndarray | None = None


def ActionDemosFromDataset(demos: list[Any]) -> list[ActionDemo]:
    """:class:`ActionDemo` s of :class:`lfd_drake.data.dataset.Demonstration` s."""
    out = []
    for d in demos:
        mask = np.asarray(d.valid_mask, dtype=bool)
        t = np.asarray(d.time, dtype=np.float64)[mask]
        out.append(
            ActionDemo(
                time=t - t[0],
                actions=np.asarray(d.actions_valid(), dtype=np.float64),
                success=bool(d.success),
                final_opening=float(d.final_opening),
                teacher=str(d.teacher),
            )
        )
    return out


def ImperfectTeacherStyle(skill: str, base: str = "quick") -> Any:
    """A teacher style whose sweep ends just short of success (see
    :data:`IMPERFECT_SWEEP_TO`): ``base``'s habits otherwise."""
    from lfd_drake.demos.teachers import TEACHER_STYLES

    s = TEACHER_STYLES[base]
    lo_hi = IMPERFECT_SWEEP_TO[skill]
    field = "sweep_to_open" if skill == "open" else "sweep_to_close"
    return dc.replace(
        s,
        name=f"{base}_short",
        description=f"{s.description}; stops the {skill} sweep at {lo_hi} rad",
        # A steady hand at the lip (the scripted contact), so the sweep's end is
        # what goes wrong, not the contact.
        pitch_deg=(23.0, 27.0),
        press=(0.005, 0.007),
        lateral=(-0.005, 0.005),
        along_open=(0.98, 1.0),
        along_close=(0.7, 0.8),
        **{field: lo_hi},
    )


def RecordActionDemos(
    scenario: Scenario,
    object_name: str,
    skill: str,
    mode: str,
    n: int,
    seed: int,
    *,
    style: Any = None,
    pcae: Any = None,
    rate: float = 10.0,
    progress: bool = True,
) -> list[ActionDemo]:
    """Records ``n`` demonstrations of ``style`` (default the imperfect teacher)
    with perception in the loop, as :mod:`lfd_drake.demos.recorder` does, but keeps
    every one whatever its outcome (an imperfect teacher's demos may fail).

    Keyframe mode samples at the keyframes, continuous mode at ``rate`` Hz; only
    the actions (``X_OE`` in the perceived object frame) are kept.
    """
    from tqdm import tqdm

    from lfd_drake.demos.episode import EpisodeRunner
    from lfd_drake.demos.recorder import KEYFRAME_SAMPLE_DELAY
    from lfd_drake.demos.teachers import OutcomeOf, Teacher

    style = ImperfectTeacherStyle(skill) if style is None else style
    runner = EpisodeRunner(
        scenario,
        include_cameras=True,
        perception_object=object_name,
        pcae=pcae,
        camera_holds=False,
        record_period=None,
    )
    teacher = Teacher(style, int(seed), mode=mode)
    out = []
    for i in tqdm(range(int(n)), desc=f"record {style.name}", disable=not progress):
        plan = teacher.Plan(object_name, skill, i)
        world = teacher.Rng(object_name, skill, i, 0, "world")
        X_WO = runner.Reset(world, {object_name: start_opening(object_name, skill)})
        if mode == "keyframe":
            times = list(np.asarray(plan.keyframe_times) + KEYFRAME_SAMPLE_DELAY)
        else:
            times = list(plan.continuous_times(rate))
        result = runner.Run(
            list(plan.path_times),
            plan.path_W(X_WO[object_name]),
            X_WO=X_WO,
            sample_times=times,
        )
        f = result.frames
        valid = ~np.asarray(f["no_observation"], dtype=bool)
        if valid.sum() < 2:
            warnings.warn(
                f"imperfect demo {i}: fewer than 2 observed frames, skipped",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        t = np.asarray(f["time"], dtype=np.float64)[valid]
        outcome = OutcomeOf(result, object_name, skill)
        out.append(
            ActionDemo(
                time=t - t[0],
                actions=np.asarray(f["action"], dtype=np.float64)[valid],
                success=bool(outcome.success),
                final_opening=float(outcome.final_opening),
                teacher=style.name,
                features=np.asarray(f["features"], dtype=np.float32)[valid],
            )
        )
    return out


def SaveActionDemos(
    path: str | Path, demos: list[ActionDemo], *, overwrite: bool = False
) -> Path:
    """Writes the demos as one JSON file (atomically; not a ``.npz``, so that
    ``lfd-drake replay --list`` does not take it for a trajectory)."""
    rows = [
        {
            "time": d.time.tolist(),
            "actions": d.actions.tolist(),
            "success": bool(d.success),
            "final_opening": float(d.final_opening),
            "teacher": d.teacher,
        }
        for d in demos
    ]
    atomic_write_text(Path(path), json.dumps(rows), overwrite=overwrite)
    return Path(path)


def LoadActionDemos(path: str | Path) -> list[ActionDemo]:
    """Reads a file written by :func:`SaveActionDemos`."""
    rows = json.loads(Path(path).read_text())
    return [
        ActionDemo(
            time=np.asarray(r["time"], dtype=np.float64),
            actions=np.asarray(r["actions"], dtype=np.float64),
            success=bool(r["success"]),
            final_opening=float(r["final_opening"]),
            teacher=str(r["teacher"]),
        )
        for r in rows
    ]


# --------------------------------------------------------------------------- models


def _mean_pose(poses: np.ndarray) -> np.ndarray:
    """Mean of (N, 7) poses: mean position, sign-aligned normalised mean quaternion."""
    P = np.asarray(poses, dtype=np.float64)
    q = P[:, 3:] / np.linalg.norm(P[:, 3:], axis=1, keepdims=True)
    q = np.where((q @ q[0])[:, None] < 0, -q, q)
    m = q.mean(axis=0)
    return np.r_[P[:, :3].mean(axis=0), m / np.linalg.norm(m)]


@dc.dataclass
class ActionModel:
    """A fitted action model and what a policy search needs from it.

    ``mode`` ``"continuous"``: ``model`` a :class:`~lfd_drake.learning.dmp.PoseDmp`
    with the demos' mean weights, ``start_pose_O`` / ``goal_pose_O`` the demos'
    mean start and goal, ``duration`` their mean length; ``demo_params`` the
    weights fitted to each demo (their covariance initialises the exploration).
    ``"keyframe"``: ``model`` a
    :class:`~lfd_drake.learning.keyframe_model.KeyframeActionModel` whose emission
    means are the parameters and whose emission variances the exploration.
    """

    mode: str
    model: Any
    duration: float
    start_pose_O: np.ndarray | None = None
    goal_pose_O: np.ndarray | None = None
    demo_params: np.ndarray | None = None

    def initial_params(self) -> np.ndarray:
        """The parameters the search starts from (n_bases or n_states, n_dims)."""
        return np.asarray(self.model.get_params(), dtype=np.float64).copy()

    def exploration_covariances(self, scale: float = 1.0) -> np.ndarray:
        """Initial exploration covariances (n_bases, n_dims, n_dims)."""
        from lfd_drake.learning.policy_search import covariances_from_samples

        if self.mode == "keyframe":
            return scale * np.asarray(self.model.exploration_covariances())
        return covariances_from_samples(self.demo_params, scale=scale)

    def MakeSearch(
        self, config: PI2ESCovConfig | None = None, seed: int = 0, scale: float = 1.0
    ) -> PI2ESCov:
        """A :class:`PI2ESCov` from the initial parameters and covariances."""
        return PI2ESCov(
            self.initial_params(), self.exploration_covariances(scale), config, seed
        )


def FitActionModel(
    demos: list[ActionDemo],
    mode: str,
    skill: str,
    *,
    n_bases: int | None = None,
    n_states: int | None = None,
    seed: int = 0,
) -> ActionModel:
    """Fits a DMP (continuous; ``n_bases`` default 20 open / 10 close, the thesis)
    or a keyframe HMM (keyframe) to the demos' actions ``X_OE``."""
    if not demos:
        raise ValueError("no demonstrations to fit an action model to")
    if mode == "continuous":
        n_bases = default_n_bases(skill) if n_bases is None else int(n_bases)
        pairs = [(d.time, d.actions) for d in demos]
        params = dmp_demo_params(pairs, n_bases)
        dmp = PoseDmp(n_bases).fit(*pairs[0])
        dmp.set_params(params.mean(axis=0))
        return ActionModel(
            mode=mode,
            model=dmp,
            duration=float(np.mean([d.time[-1] for d in demos])),
            start_pose_O=_mean_pose(np.array([d.actions[0] for d in demos])),
            goal_pose_O=_mean_pose(np.array([d.actions[-1] for d in demos])),
            demo_params=params,
        )
    if mode == "keyframe":
        from lfd_drake.learning.keyframe_model import KeyframeActionModel

        model = KeyframeActionModel(n_states=n_states, seed=seed).fit(
            [d.actions for d in demos], [d.time for d in demos]
        )
        traj = model.generate("most_likely")
        return ActionModel(mode=mode, model=model, duration=float(traj.t[-1]))
    raise ValueError(f"mode must be 'continuous' or 'keyframe', got {mode!r}")


# --------------------------------------------------------------------------- rollouts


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
    representation: Any
    goal_hmm: Any
    mrp_values: Any
    options: dict = dc.field(default_factory=dict)

    @staticmethod
    def FromFile(
        scenario_file: str | Path,
        data: str | None,
        object_name: str,
        skill: str,
        action_model: ActionModel,
        representation: Any,
        goal_hmm: Any,
        mrp_values: Any,
        **options: Any,
    ) -> RolloutSpec:
        """A spec from a scenario file and its inline YAML layer."""
        from lfd_drake.sim.scenario import DumpScenario, LoadScenario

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
            import hashlib
            import pickle

            fields = {f.name: getattr(self, f.name) for f in dc.fields(self)}
            cached = hashlib.sha1(pickle.dumps(fields, protocol=4)).hexdigest()
            self.__dict__["_key"] = cached
        return cached

    def __getstate__(self) -> dict:
        self.key()
        return dict(self.__dict__)

    def Build(self, *, meshcat: Any = None) -> RolloutDiagram:
        """The :class:`RolloutDiagram` of this spec."""
        from lfd_drake.sim.scenario import LoadScenario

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


def _RolloutJob(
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
    from lfd_drake.execution import worker_cache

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
        action_model: a fitted :class:`ActionModel` (its mode picks the source
            and the sampling, see the module docstring).
        representation, goal_hmm, mrp_values: the learned goal model: anything
            with ``transform``, a fitted :class:`~lfd_drake.learning.goal_model.GoalHMM`
            and :class:`~lfd_drake.learning.reward.MrpValues` (or its values).
        meshcat: show the executions live.
        pcae: the PCAE encoder (default the shipped weights).
        settle: seconds simulated after the path's end.
        record_period: period of the replay logger (None: no replays).
        keyframe_return: keyframe mode's return from the POMRP step rewards at
            the keyframes: ``"sum"`` (the thesis's ``sum_t p_t . V``, default),
            ``"mean"`` (the sum over the number of keyframes) or ``"last"`` (the
            last keyframe's reward: only where the execution ended up counts).
    """

    def __init__(
        self,
        scenario: Scenario,
        object_name: str,
        skill: str,
        action_model: ActionModel,
        representation: Any,
        goal_hmm: Any,
        mrp_values: Any,
        *,
        meshcat: Any = None,
        pcae: Any = None,
        period: float = DEFAULT_PERIOD,
        settle: float = 1.5,
        record_period: float | None = 1.0 / 30.0,
        keyframe_return: str = "sum",
        _spec: RolloutSpec | None = None,
    ) -> None:
        from lfd_drake.demos.episode import AddEpisodeStation
        from lfd_drake.perception.systems import AddPerceptionChain
        from lfd_drake.sim.station import MakeControllerPlant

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
            },
        )
        if keyframe_return not in KEYFRAME_RETURNS:
            raise ValueError(
                f"keyframe_return must be one of {KEYFRAME_RETURNS}, got "
                f"{keyframe_return!r}"
            )
        self.keyframe_return = keyframe_return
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
                builder, self.station, action_model.model, RigidTransform()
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
            from lfd_drake.sim.scenario import DumpScenario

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
            from lfd_drake.sim.station import ResetRobot
            from lfd_drake.sim.systems import MakePosePath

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
        from lfd_drake.demos.recorder import KEYFRAME_SAMPLE_DELAY
        from lfd_drake.demos.teachers import LabelOutcome
        from lfd_drake.sim.station import (
            RandomizeObjects,
            ResetRobot,
            SolveInverseKinematics,
        )

        wall = time.perf_counter()
        context = self.diagram.CreateDefaultContext()
        self.simulator.reset_context(context)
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
        t_end = float(rollout.times[-1]) + self.settle
        if self.mode == "continuous":
            n = int(np.floor((t_end - self.offset) / self.period + 1e-9)) + 1
            times = self.offset + SAMPLE_DELAY + self.period * np.arange(n)
            times = times[times <= t_end] if record_frames else np.zeros(0)
        else:
            times = np.asarray(rollout.keyframes.keyframe_times) + rollout.times[0]
            times = times + KEYFRAME_SAMPLE_DELAY
            times = times[times <= t_end]
        self.simulator.Initialize()
        latents, valid = [], []
        checks = np.zeros(0)
        if early_stop is not None and self.mode == "continuous":
            n = int(np.floor((t_end - self.offset) / self.period + 1e-9)) + 1
            ticks = self.offset + SAMPLE_DELAY + self.period * np.arange(n)
            checks = ticks[(ticks >= float(rollout.times[-1])) & (ticks <= t_end)]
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
        ok = np.asarray(valid, dtype=bool)
        frames = None
        if self.mode == "continuous":
            rc = self.reward.GetMyContextFromRoot(context)
            mc = self.monitor.GetMyContextFromRoot(context)
            ret = self.reward.GetReturn(rc)
            if stop is not None:
                # The frames the full run would still have processed.
                n_full = int(np.floor((t_end - self.offset) / self.period + 1e-9)) + 1
                left = max(0, n_full - self.reward.GetNumSteps(rc))
                ret += left * float(self.reward.GetBelief(rc) @ self.values)
            verdict = self.monitor.Verdict(mc)
            n_frames = self.monitor.GetNumSteps(mc)
            n_observed = self.monitor.GetNumObserved(mc)
        else:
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
            n_frames, n_observed = int(len(ok)), int(ok.sum())
        if record_frames or self.mode == "keyframe":
            rewards = np.zeros(len(ok))
            if ok.any():
                X = np.where(ok[:, None], Z, np.nan)
                rewards = step_rewards(
                    forward_beliefs(self.goal_hmm.hmm_, X, observed=ok), self.values
                )
            frames = {"time": times, "latent": Z, "valid": ok, "rewards": rewards}
        angle, p_end = self._GroundTruth(context)
        log = self._opening_logger.FindLog(context)
        lid_log = np.asarray(log.data()[0])
        moved = float(np.linalg.norm(p_end - p_start))
        traj = None
        if self.logger is not None:
            from lfd_drake.sim.station import GetPlant

            meta = {
                "object": self.object_name,
                "skill": self.skill,
                "mode": self.mode,
                **(metadata or {}),
            }
            traj = TrajectoryLog.FromLogger(
                self.logger,
                context,
                self.scenario,
                meta,
                num_positions=GetPlant(self.station).num_positions(),
            )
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


def _quaternion(wxyz: np.ndarray) -> Any:
    from pydrake.common.eigen_geometry import Quaternion

    q = np.asarray(wxyz, dtype=np.float64)
    return Quaternion(q / np.linalg.norm(q))


# --------------------------------------------------------------------------- search


@dc.dataclass
class RlConfig:
    """The policy search's schedule and PI2-ES-Cov's settings (thesis 7.1).

    Attributes:
        n_episodes: updates (5).
        n_rollouts: rollouts per episode (6).
        n_elites, reuse_samples, weighting: see
            :class:`~lfd_drake.learning.policy_search.PI2ESCovConfig`.
        exploration_scale: multiplies the initial exploration covariances.
        n_greedy: greedy (mean-parameter) executions per checkpoint (1, the
            thesis), on the same object poses at every checkpoint.
        save_rollouts: also save every rollout's replay (not only the greedy ones).
        html: write a Meshcat HTML page per saved replay.
        seed: seeds the search and every object pose (module docstring).
        early_stop: stop a continuous rollout after its path once the monitor
            is this certain of success (:meth:`RolloutDiagram.Rollout`); None
            (default): every rollout runs to its end, the thesis's protocol.
    """

    n_episodes: int = 5
    n_rollouts: int = 6
    n_elites: int = 5
    reuse_samples: bool = True
    weighting: str = "rank"
    exploration_scale: float = 1.0
    n_greedy: int = 1
    save_rollouts: bool = False
    html: bool = True
    seed: int = 0
    early_stop: float | None = None

    def search_config(self) -> PI2ESCovConfig:
        n_elites = self.n_elites
        if not self.reuse_samples:
            n_elites = min(n_elites, self.n_rollouts)
        return PI2ESCovConfig(
            n_rollouts=self.n_rollouts,
            n_elites=n_elites,
            reuse_samples=self.reuse_samples,
            weighting=self.weighting,  # type: ignore[arg-type]
        )


class _Replays:
    """Saves replays under ``out/replays`` (npz + optional HTML)."""

    def __init__(self, out: Path | None, html: bool, done: set[str]) -> None:
        self.dir = None if out is None else Path(out) / "replays"
        self.html = html
        self.done = done
        self._meshcat = None

    def save(self, name: str, traj: TrajectoryLog | None) -> dict:
        if self.dir is None or traj is None:
            return {}
        from lfd_drake.sim.replay import ReplayInMeshcat

        npz = self.dir / f"{name}.npz"
        # A file of this name not recorded in the state belongs to an interrupted
        # episode that is being recomputed (identically): replaced, said so.
        if npz.exists() and name not in self.done:
            warnings.warn(
                f"{npz}: left by an interrupted run; replaced",
                RuntimeWarning,
                stacklevel=2,
            )
        traj.save(npz, overwrite=name not in self.done)
        out = {"replay": str(npz)}
        if self.html:
            if self._meshcat is None:
                from pydrake.geometry import StartMeshcat

                self._meshcat = StartMeshcat()
            html = self.dir / f"{name}.html"
            ReplayInMeshcat(
                traj, self._meshcat, html_out=html, overwrite=name not in self.done
            )
            out["html"] = str(html)
        return out


def _accuracy(records: list[dict]) -> float | None:
    judged = [
        r["monitor_correct"] for r in records if r.get("monitor_correct") is not None
    ]
    if not judged:
        return None
    return float(np.mean(judged))


#: A failed execution's return when nothing else in its batch succeeded (returns
#: are sums of belief x normalised values, so 0 is the lowest possible).
FAILED_RETURN = 0.0


def _failed_record(name: str, seed: list[int], error: str, ret: float) -> dict:
    """The record of an execution that raised: its error and seed, the worst
    return of its batch, no success, no monitor verdict."""
    return {
        "name": name,
        "failed": True,
        "error": error,
        "seed": [int(x) for x in seed],
        "return": float(ret),
        "success": False,
        "monitor_success": False,
        "monitor_correct": None,
        "final_opening": None,
    }


def RunPolicySearch(
    rollouts: RolloutDiagram | RolloutSpec,
    config: RlConfig | None = None,
    out: str | Path | None = None,
    *,
    search: PI2ESCov | None = None,
    progress: bool = True,
    resume: bool = True,
    record_frames: bool = False,
    backend: str = "serial",
    workers: int = 1,
    address: str | None = None,
) -> dict:
    """PI2-ES-Cov with greedy checkpoints (module docstring); returns the report.

    The report (also the last ``rl_state.json``'s ``report``) has
    ``greedy_success`` (success ratio of the greedy executions per checkpoint,
    the initial one first), ``greedy_return``, ``rollout_success`` and
    ``rollout_return`` per episode, ``monitoring_accuracy_during_rl`` (the
    monitor's verdict against the ground truth over every execution),
    ``greedy_monitoring_accuracy``, ``replays`` / ``html`` (saved files), the
    per-execution ``checkpoints`` and ``episodes`` records, ``search_history``
    and timings. ``search`` defaults to the action model's
    :meth:`ActionModel.MakeSearch`. With ``out`` and ``resume``, a state file
    there is continued (its config must match).

    **Parallel rollouts.** ``backend`` ``"serial"`` (default) runs every
    execution here, one after the other; ``"local"`` / ``"ray"``
    (:func:`lfd_drake.execution.run_jobs`, ``workers`` processes, Ray at
    ``address``) dispatch each episode's rollouts (and the greedy executions)
    as jobs: the workers rebuild the diagram from :attr:`RolloutDiagram.spec`
    once each. Every execution's object pose comes from its own seed (module
    docstring), so the results do not depend on the backend or worker count.
    Live Meshcat shows only serial executions.

    **Failures.** An execution that raises (in any backend; a crashed worker
    too) is recorded with ``failed: True``, its ``error`` and ``seed``, no
    success and no monitor verdict (left out of the accuracies); its return is
    the lowest return of the other executions of its batch (the episode's
    rollouts), :data:`FAILED_RETURN` when none succeeded, and the search goes
    on with it.
    """
    from tqdm import tqdm

    cfg = RlConfig() if config is None else config
    out_dir = None if out is None else Path(out)
    spec = rollouts if isinstance(rollouts, RolloutSpec) else None
    diagram = None if spec is not None else rollouts
    if backend not in ("serial", "local", "ray"):
        raise ValueError(f"backend must be serial, local or ray, got {backend!r}")
    if search is None:
        search = rollouts.action_model.MakeSearch(
            cfg.search_config(), cfg.seed, cfg.exploration_scale
        )
    state_path = None if out_dir is None else out_dir / STATE_FILE
    checkpoints: list[list[dict]] = []
    episodes: list[list[dict]] = []
    seconds = 0.0
    asked = dc.asdict(cfg)
    if state_path is not None and state_path.exists():
        if not resume:
            raise FileExistsError(
                f"{state_path}: a policy search is there; resume it or pick another OUT"
            )
        state = json.loads(state_path.read_text())
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"{state_path}: state version {state.get('version')}")
        # Fields added since the file was written take their defaults.
        saved = {**dc.asdict(RlConfig()), **state["config"]}
        if saved != asked:
            raise ValueError(
                f"{state_path}: saved with config {state['config']}, asked for "
                f"{asked}; use another OUT"
            )
        search.load_state_dict(_from_json(state["search"]))
        checkpoints, episodes = state["checkpoints"], state["episodes"]
        seconds = float(state.get("seconds", 0.0))
    done = {
        Path(r["replay"]).stem
        for rs in checkpoints + episodes
        for r in rs
        if "replay" in r
    }
    replays = _Replays(out_dir, cfg.html, done)
    t_start = time.perf_counter()
    stop_kw = {} if cfg.early_stop is None else {"early_stop": float(cfg.early_stop)}

    def record(res: RolloutResult, name: str, seed: list[int], save: bool) -> dict:
        rec = res.record()
        rec["name"] = name
        rec["seed"] = [int(x) for x in seed]
        if save:
            rec.update(replays.save(name, res.trajectory))
            t, a = res.lid_trace
            rec["lid_angle"] = {
                "t": np.round(t, 4).tolist(),
                "angle": np.round(a, 4).tolist(),
            }
        if record_frames and res.frames is not None:
            rec["frames"] = {k: np.asarray(v).tolist() for k, v in res.frames.items()}
        return rec

    def run_batch(batch: list[tuple[np.ndarray, list[int], str, bool]]) -> list[dict]:
        """Executes ``(theta, seed, name, save)`` s; records in the same order."""
        nonlocal diagram
        outcomes: list[tuple[RolloutResult | None, str | None]] = []
        if backend == "serial":
            if diagram is None:
                diagram = spec.Build()
            for theta, seed, name, _ in batch:
                try:
                    res = diagram.Rollout(
                        theta,
                        np.random.default_rng(seed),
                        record_frames=record_frames,
                        metadata={"execution": name},
                        **stop_kw,
                    )
                    outcomes.append((res, None))
                except Exception as e:  # noqa: BLE001 - recorded, the search goes on
                    outcomes.append((None, f"{type(e).__name__}: {e}"))
                bar.update(1)
                if outcomes[-1][0] is not None:
                    bar.set_postfix(ret=f"{outcomes[-1][0].ret:.2f}")
        else:
            from lfd_drake.execution import Job, run_jobs

            job_spec = rollouts.spec if spec is None else spec
            jobs = [
                Job(
                    key=name,
                    fn=_RolloutJob,
                    kwargs={
                        "spec": job_spec,
                        "theta": np.asarray(theta, dtype=np.float64),
                        "rng_seed": list(seed),
                        "record_frames": record_frames,
                        "metadata": {"execution": name},
                        "keep_trajectory": bool(save),
                        **stop_kw,
                    },
                )
                for theta, seed, name, save in batch
            ]
            results = run_jobs(jobs, backend=backend, workers=workers, address=address)
            for r in results:
                outcomes.append((r.value, None) if r.ok else (None, str(r.error)))
            bar.update(len(batch))
        ok = [res.ret for res, _ in outcomes if res is not None]
        worst = float(min(ok)) if ok else FAILED_RETURN
        recs = []
        for (res, err), (_, seed, name, save) in zip(outcomes, batch, strict=True):
            if res is None:
                warnings.warn(
                    f"{name} (seed {list(seed)}) failed: {err}; recorded with "
                    f"return {worst}",
                    RuntimeWarning,
                    stacklevel=3,
                )
                recs.append(_failed_record(name, seed, str(err), worst))
            else:
                recs.append(record(res, name, seed, save))
        return recs

    def greedy(checkpoint: int) -> list[dict]:
        return run_batch(
            [
                (search.mean_, [cfg.seed, 0, j], f"greedy_ep{checkpoint:02d}_{j}", True)
                for j in range(cfg.n_greedy)
            ]
        )

    def save_state() -> None:
        if state_path is None:
            return
        state = {
            "version": STATE_VERSION,
            "config": asked,
            "search": _to_json(search.state_dict()),
            "checkpoints": checkpoints,
            "episodes": episodes,
            "seconds": seconds + time.perf_counter() - t_start,
            "report": _report(cfg, search, checkpoints, episodes),
        }
        atomic_write_text(state_path, json.dumps(state))

    total = cfg.n_greedy * (cfg.n_episodes + 1) + cfg.n_rollouts * cfg.n_episodes
    session: Any = contextlib.nullcontext()
    if backend != "serial":
        from lfd_drake.execution import backend_session

        # One pool / Ray instance for the whole search: workers keep their diagram.
        session = backend_session(backend, workers, address)
    with session:
        bar = tqdm(total=total, desc="rl", disable=not progress)
        bar.update(
            len(episodes) * (cfg.n_rollouts + cfg.n_greedy)
            + cfg.n_greedy * bool(checkpoints)
        )
        if not checkpoints:
            checkpoints.append(greedy(0))
            save_state()
        while len(episodes) < cfg.n_episodes:
            e = len(episodes)
            if search.n_updates_ != e:
                raise RuntimeError(
                    f"search has {search.n_updates_} updates at episode {e}"
                )
            thetas = search.ask()
            recs = run_batch(
                [
                    (
                        theta,
                        [cfg.seed, 1 + e, k],
                        f"rollout_ep{e + 1:02d}_{k}",
                        cfg.save_rollouts,
                    )
                    for k, theta in enumerate(thetas)
                ]
            )
            search.tell(thetas, np.array([r["return"] for r in recs]))
            episodes.append(recs)
            checkpoints.append(greedy(e + 1))
            save_state()
        bar.close()
    report = _report(cfg, search, checkpoints, episodes)
    report["seconds"] = seconds + time.perf_counter() - t_start
    return report


def _report(cfg: RlConfig, search: PI2ESCov, checkpoints: list, episodes: list) -> dict:
    every = [r for rs in checkpoints + episodes for r in rs]
    greedy = [r for rs in checkpoints for r in rs]
    files = [r for r in every if "replay" in r]

    def means(groups: list, key: str) -> list[float | None]:
        # Failed executions have no final opening: left out of its mean.
        vals = [[r[key] for r in rs if r.get(key) is not None] for rs in groups]
        return [float(np.mean(v)) if v else None for v in vals]

    failed = [
        {k: r[k] for k in ("name", "seed", "error", "return")}
        for r in every
        if r.get("failed")
    ]
    return {
        "failed": failed,
        "greedy_success": means(checkpoints, "success"),
        "greedy_return": means(checkpoints, "return"),
        "greedy_final_opening": means(checkpoints, "final_opening"),
        "greedy_monitor_success": means(checkpoints, "monitor_success"),
        "rollout_success": means(episodes, "success"),
        "rollout_return": means(episodes, "return"),
        "monitoring_accuracy_during_rl": _accuracy(every),
        "greedy_monitoring_accuracy": _accuracy(greedy),
        "n_executions": len(every),
        "replays": [r["replay"] for r in files],
        "html": [r["html"] for r in files if "html" in r],
        "checkpoints": checkpoints,
        "episodes": episodes,
        "search_history": search.history_,
        "config": dc.asdict(cfg),
    }


# --------------------------------------------------------------------------- goal


def TrainGoalModel(
    method: str,
    mode: str,
    positives: list[tuple[np.ndarray, np.ndarray]],
    *,
    seed: int = 0,
    epochs: int = 400,
    eval_every: int = 50,
    latent_dim: int = 8,
    hmm_restarts: int = 3,
    val: list[tuple[np.ndarray, np.ndarray]] | None = None,
    mrp_seed: int | None = None,
) -> tuple[Any, Any, Any, dict]:
    """Representation, goal HMM and MRP values from positive demonstrations.

    The training of the monitoring experiment
    (:func:`lfd_drake.experiments.monitoring.fit_representation`, the same
    settings and selection): ``positives`` are ``(features (T, F), actions (T,
    7))`` pairs without no-observation frames; "ours" keeps the epoch whose goal
    model best tells ``val`` (default: the training demos) from their reversals.
    The MRP values (:class:`~lfd_drake.learning.reward.MrpValues`) are sampled
    over sequences as long as the demos on average. Returns ``(representation,
    goal_hmm, mrp_values, info)``.
    """
    from lfd_drake.execution import single_thread
    from lfd_drake.experiments.monitoring import (
        MonitoringSettings,
        fit_representation,
        new_representation,
    )
    from lfd_drake.learning.reward import MrpValues

    settings = MonitoringSettings(
        epochs=epochs,
        eval_every=eval_every,
        latent_dim=latent_dim,
        hmm_restarts=hmm_restarts,
    )
    with single_thread():
        rep = new_representation(method, mode, int(seed), settings)
        rep, hmm, info = fit_representation(
            rep, positives, positives if val is None else val, int(seed) + 1, settings
        )
    length = int(np.ceil(np.mean([len(x) for x, _ in positives])))
    values = MrpValues(
        sequence_length=max(length, 2),
        seed=int(seed) + 2 if mrp_seed is None else mrp_seed,
    ).fit_hmm(hmm.hmm_, sorted(hmm.terminal_states_))
    info = dict(info)
    info.update(
        {
            "method": method,
            "n_states": int(hmm.n_states_),
            "terminal_states": [int(s) for s in sorted(hmm.terminal_states_)],
            "threshold": float(hmm.threshold_),
            "values": values.values_.tolist(),
        }
    )
    return rep, hmm, values, info
