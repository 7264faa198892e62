"""The learned policies as Drake systems: sources of ``panda.X_WE_desired``.

:class:`DmpTrajectorySource` (a :class:`~lfd_drake.learning.dmp.PoseDmp` rollout)
and :class:`KeyframeTrajectorySource` (the keyframe HMM and its splines) are both
:class:`~lfd_drake.sim.systems.PoseTrajectorySource` s whose path, a rollout in the
object frame ``O`` (:class:`ObjectFrameRollout`) mapped to the world through
``X_WO``, is rebuilt into the context per rollout, so one built diagram serves a
whole policy search (:class:`~lfd_drake.rl.rollout.RolloutDiagram`).
"""

from __future__ import annotations

import copy
import dataclasses as dc
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.trajectories import PiecewisePose

from lfd_drake.learning.dmp import PoseDmp
from lfd_drake.learning.keyframe_model import KeyframeActionModel, KeyframeTrajectory
from lfd_drake.sim.systems import MakePosePath, PoseTrajectorySource

__all__ = [
    "DEFAULT_PATH_DT",
    "DmpTrajectorySource",
    "KeyframeTrajectorySource",
    "ObjectFrameRollout",
]

#: Sample step of the dense pose paths of the trajectory sources [s].
DEFAULT_PATH_DT = 0.01


def _as_pose7(pose: RigidTransform | ArrayLike) -> np.ndarray:
    """A pose as ``[x, y, z, qw, qx, qy, qz]`` (from 7 numbers or a RigidTransform)."""
    if isinstance(pose, RigidTransform):
        return np.r_[pose.translation(), pose.rotation().ToQuaternion().wxyz()]
    p = np.asarray(pose, dtype=np.float64).reshape(7)
    return np.r_[p[:3], p[3:] / np.linalg.norm(p[3:])]


def _same(value: Any) -> Any:
    return value


def _to_rigid(pose7: np.ndarray) -> RigidTransform:
    q = np.asarray(pose7[3:], dtype=np.float64)
    return RigidTransform(Quaternion(q / np.linalg.norm(q)), pose7[:3])


@dc.dataclass
class ObjectFrameRollout:
    """One rollout of a trajectory source, as kept in its context.

    Attributes:
        times: (n,) sample times [s] (from the source's ``start_time``).
        poses_O: (n, 7) end-effector poses ``X_OE`` in the object frame.
        X_WO: the object pose the path is mapped to the world with.
        theta: the policy parameters the rollout used.
        start_pose_O, goal_pose_O: the DMP's start and goal (DMP sources).
        seed: the sampling seed (keyframe sources in ``"sample"`` mode).
        keyframes: the generated ``KeyframeTrajectory`` (keyframe sources).
    """

    times: np.ndarray
    poses_O: np.ndarray
    X_WO: RigidTransform
    theta: np.ndarray
    start_pose_O: np.ndarray | None = None
    goal_pose_O: np.ndarray | None = None
    seed: int | None = None
    keyframes: KeyframeTrajectory | None = None


class _ObjectFramePathSource(PoseTrajectorySource):
    """A PoseTrajectorySource whose path is a rollout in O mapped through X_WO.

    The world path (``PoseTrajectorySource``'s abstract parameter) and the
    rollout it came from (a second abstract parameter) live in the context.
    A subclass defines ``_Rollout`` and, for each of its arguments, the conversion
    of a value given to ``SetParameters`` (``_CONVERT``).
    """

    _CONVERT: dict[str, Callable[[Any], Any]] = {}

    def __init__(self, rollout: ObjectFrameRollout) -> None:
        super().__init__(self._MakePath(rollout))
        self._rollout_index = self.DeclareAbstractParameter(AbstractValue.Make(rollout))

    @staticmethod
    def _MakePath(rollout: ObjectFrameRollout) -> PiecewisePose:
        X_WO = rollout.X_WO
        return MakePosePath(
            rollout.times, [X_WO @ _to_rigid(p) for p in rollout.poses_O]
        )

    def _SetRollout(self, context: Context, rollout: ObjectFrameRollout) -> None:
        context.get_mutable_abstract_parameter(self._rollout_index).set_value(rollout)
        self.SetTrajectory(context, self._MakePath(rollout))

    def GetRollout(self, context: Context) -> ObjectFrameRollout:
        """The rollout currently in ``context`` (this system's context)."""
        return context.get_abstract_parameter(self._rollout_index).get_value()

    def GetTrajectory(self, context: Context) -> PiecewisePose:
        """The world-frame path currently in ``context``."""
        return context.get_abstract_parameter(self._trajectory_index).get_value()

    def GetObjectPose(self, context: Context) -> RigidTransform:
        """The object pose ``X_WO`` the path is mapped with."""
        return self.GetRollout(context).X_WO

    def SetObjectPose(self, context: Context, X_WO: RigidTransform) -> None:
        """Maps the current rollout through a new ``X_WO`` (no new rollout)."""
        rollout = dc.replace(self.GetRollout(context), X_WO=RigidTransform(X_WO))
        self._SetRollout(context, rollout)

    def _NewRollout(
        self, context: Context, **given: object | None
    ) -> ObjectFrameRollout:
        """``SetParameters``: a rollout from ``given`` (the keyword arguments of
        ``_Rollout``, named as the fields of :class:`ObjectFrameRollout`; each
        None keeps the context's current value, any other is converted by
        ``_CONVERT``) put into ``context``."""
        cur = self.GetRollout(context)
        arguments = {
            name: getattr(cur, name) if value is None else self._CONVERT[name](value)
            for name, value in given.items()
        }
        rollout = self._Rollout(**arguments)
        self._SetRollout(context, rollout)
        return rollout

    @staticmethod
    def _AddConnected(
        builder: DiagramBuilder,
        station: Diagram,
        name: str,
        source: _ObjectFramePathSource,
        robot: str,
    ) -> _ObjectFramePathSource:
        """Adds ``source`` as ``{robot}.{name}``, connected to
        ``{robot}.X_WE_desired``."""
        source = builder.AddNamedSystem(f"{robot}.{name}", source)
        builder.Connect(
            source.get_output_port(), station.GetInputPort(f"{robot}.X_WE_desired")
        )
        return source


class DmpTrajectorySource(_ObjectFramePathSource):
    """Desired end-effector pose from a :class:`~lfd_drake.learning.dmp.PoseDmp`.

    .. pydrake_system::

        name: DmpTrajectorySource
        output_ports:
        - X_WE_desired

    The DMP (fitted on ``X_OE`` poses, the action frame) is rolled out over
    ``duration`` seconds (``tau = duration``) every ``dt`` in the object frame;
    the samples are mapped to the world, ``X_WE = X_WO @ X_OE(t)``, and joined by
    :func:`~lfd_drake.sim.systems.MakePosePath` (cubic position, SLERP orientation),
    so at the sample times the output is the rollout exactly. Before
    ``start_time`` the first pose is held, after ``start_time + duration`` the
    last.

    Per rollout, through the context (abstract parameters, nothing is rebuilt):
    :meth:`SetParameters` (new weights, start, goal and/or object pose: a new
    rollout) and :meth:`SetObjectPose` (the same rollout mapped through a new
    ``X_WO``). The constructor's arguments are the default context's.

    Args:
        pose_dmp: a fitted PoseDmp (not modified; rollouts pass the parameters).
        X_WO: the object pose.
        duration: movement duration [s].
        start_pose_O, goal_pose_O: ``X_OE`` start / goal as 7 numbers (xyz +
            wxyz) or RigidTransforms; default the DMP's demo start / goal.
        dt: sample step of the path [s].
        start_time: when the movement starts [s].
    """

    def __init__(
        self,
        pose_dmp: PoseDmp,
        X_WO: RigidTransform,
        duration: float,
        start_pose_O: RigidTransform | ArrayLike | None = None,
        goal_pose_O: RigidTransform | ArrayLike | None = None,
        *,
        dt: float = DEFAULT_PATH_DT,
        start_time: float = 0.0,
    ) -> None:
        if duration <= 0:
            raise ValueError(f"duration must be > 0, got {duration}")
        self._dmp = pose_dmp
        self._duration = float(duration)
        self._dt = float(dt)
        self._start_time = float(start_time)
        start = _as_pose7(pose_dmp.start_ if start_pose_O is None else start_pose_O)
        goal = _as_pose7(pose_dmp.goal_ if goal_pose_O is None else goal_pose_O)
        super().__init__(
            self._Rollout(pose_dmp.get_params(), start, goal, RigidTransform(X_WO))
        )

    _CONVERT = {
        "theta": _same,
        "start_pose_O": _as_pose7,
        "goal_pose_O": _as_pose7,
        "X_WO": RigidTransform,
    }

    def _Rollout(
        self,
        theta: np.ndarray,
        start_pose_O: np.ndarray,
        goal_pose_O: np.ndarray,
        X_WO: RigidTransform,
    ) -> ObjectFrameRollout:
        theta = np.array(theta, dtype=np.float64).reshape(
            self._dmp.n_bases, self._dmp.n_dims
        )
        poses, _, _ = self._dmp.rollout(
            T=self._duration,
            dt=self._dt,
            start=start_pose_O,
            goal=goal_pose_O,
            params=theta,
        )
        times = self._start_time + self._dmp.times(dt=self._dt, T=self._duration)
        return ObjectFrameRollout(
            times=times,
            poses_O=np.asarray(poses, dtype=np.float64),
            X_WO=X_WO,
            theta=theta,
            start_pose_O=start_pose_O,
            goal_pose_O=goal_pose_O,
        )

    def SetParameters(
        self,
        context: Context,
        theta: np.ndarray | None = None,
        *,
        start_pose_O: RigidTransform | ArrayLike | None = None,
        goal_pose_O: RigidTransform | ArrayLike | None = None,
        X_WO: RigidTransform | None = None,
    ) -> ObjectFrameRollout:
        """A new rollout into ``context``: DMP parameters ``theta`` (n_bases,
        n_dims), start, goal and object pose; each ``None`` keeps the context's
        current one. Returns the rollout."""
        return self._NewRollout(
            context,
            theta=theta,
            start_pose_O=start_pose_O,
            goal_pose_O=goal_pose_O,
            X_WO=X_WO,
        )

    @staticmethod
    def AddToBuilder(
        builder: DiagramBuilder,
        station: Diagram,
        pose_dmp: PoseDmp,
        X_WO: RigidTransform,
        duration: float,
        start_pose_O: RigidTransform | ArrayLike | None = None,
        goal_pose_O: RigidTransform | ArrayLike | None = None,
        *,
        robot: str = "panda",
        **kwargs: float,
    ) -> DmpTrajectorySource:
        """Adds the source and connects it to ``{robot}.X_WE_desired``."""
        source = DmpTrajectorySource(
            pose_dmp, X_WO, duration, start_pose_O, goal_pose_O, **kwargs
        )
        return _ObjectFramePathSource._AddConnected(
            builder, station, "dmp_trajectory", source, robot
        )


class KeyframeTrajectorySource(_ObjectFramePathSource):
    """Desired end-effector pose from the keyframe action model (thesis 3.4.1).

    .. pydrake_system::

        name: KeyframeTrajectorySource
        output_ports:
        - X_WE_desired

    :meth:`KeyframeActionModel.generate` (the HMM's most likely state sequence
    and emission means, or a seeded random one with emission samples) gives a
    spline path of ``X_OE`` samples every ``dt``; they are mapped through
    ``X_WO`` and joined as in :class:`DmpTrajectorySource`.

    Per rollout through the context: :meth:`SetParameters` (new keyframe means
    ``theta`` (n_states, 7), seed and/or object pose) and :meth:`SetObjectPose`.
    The model is copied at construction; rollouts work on copies, so neither the
    caller's model nor this system's changes.

    Args:
        keyframe_model: a fitted KeyframeActionModel.
        X_WO: the object pose.
        mode: ``"most_likely"`` or ``"sample"``.
        seed: the sampling seed (``"sample"`` mode).
        dt: sample step of the path [s].
        time_scale: stretches the model's mean keyframe durations.
        sample_emissions: in ``"sample"`` mode, draw each keyframe from its
            emission (else the mean).
        start_time: when the movement starts [s].
        dwell: the path rests this long at every keyframe after the first
            (:meth:`KeyframeActionModel.interpolate`); 0 passes through them.
    """

    def __init__(
        self,
        keyframe_model: KeyframeActionModel,
        X_WO: RigidTransform,
        mode: Literal["most_likely", "sample"] = "most_likely",
        seed: int = 0,
        *,
        dt: float = DEFAULT_PATH_DT,
        time_scale: float = 1.0,
        sample_emissions: bool = True,
        start_time: float = 0.0,
        dwell: float = 0.0,
    ) -> None:
        if mode not in ("most_likely", "sample"):
            raise ValueError(f"mode must be 'most_likely' or 'sample', got {mode!r}")
        self._model = copy.deepcopy(keyframe_model)
        self._mode = mode
        self._dt = float(dt)
        self._time_scale = float(time_scale)
        self._sample_emissions = bool(sample_emissions)
        self._start_time = float(start_time)
        self._dwell = float(dwell)
        super().__init__(
            self._Rollout(self._model.get_params(), int(seed), RigidTransform(X_WO))
        )

    _CONVERT = {"theta": _same, "seed": int, "X_WO": RigidTransform}

    def _Rollout(
        self, theta: np.ndarray, seed: int, X_WO: RigidTransform
    ) -> ObjectFrameRollout:
        model = copy.deepcopy(self._model)
        model.set_params(theta)
        traj = model.generate(
            method=self._mode,
            dt=self._dt,
            rng=np.random.default_rng(seed),
            sample_emissions=self._sample_emissions,
            time_scale=self._time_scale,
            dwell=self._dwell,
        )
        return ObjectFrameRollout(
            times=self._start_time + np.asarray(traj.t, dtype=np.float64),
            poses_O=np.asarray(traj.poses, dtype=np.float64),
            X_WO=X_WO,
            theta=model.get_params(),
            seed=int(seed),
            keyframes=traj,
        )

    def SetParameters(
        self,
        context: Context,
        theta: np.ndarray | None = None,
        *,
        seed: int | None = None,
        X_WO: RigidTransform | None = None,
    ) -> ObjectFrameRollout:
        """A new rollout into ``context``: keyframe means ``theta`` (n_states, 7),
        seed and object pose; each ``None`` keeps the context's current one.
        Returns the rollout."""
        return self._NewRollout(context, theta=theta, seed=seed, X_WO=X_WO)

    @staticmethod
    def AddToBuilder(
        builder: DiagramBuilder,
        station: Diagram,
        keyframe_model: KeyframeActionModel,
        X_WO: RigidTransform,
        mode: Literal["most_likely", "sample"] = "most_likely",
        seed: int = 0,
        *,
        robot: str = "panda",
        **kwargs: float | bool,
    ) -> KeyframeTrajectorySource:
        """Adds the source and connects it to ``{robot}.X_WE_desired``."""
        source = KeyframeTrajectorySource(keyframe_model, X_WO, mode, seed, **kwargs)
        return _ObjectFramePathSource._AddConnected(
            builder, station, "keyframe_trajectory", source, robot
        )
