"""Small reusable Drake systems shared by the station, teachers and rollouts."""

from __future__ import annotations

from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem
from pydrake.trajectories import PiecewisePose


class PoseTrajectorySource(LeafSystem):
    """Outputs a desired pose ``X_WE(t)`` from a ``PiecewisePose``.

    .. pydrake_system::

        name: PoseTrajectorySource
        output_ports:
        - X_WE_desired

    Before the trajectory's start it holds the first pose, after its end the last.
    The trajectory can be swapped between rollouts with :meth:`SetTrajectory`
    through the context (abstract parameter), so one built diagram serves many
    rollouts.
    """

    def __init__(self, trajectory: PiecewisePose) -> None:
        super().__init__()
        self._trajectory_index = self.DeclareAbstractParameter(
            AbstractValue.Make(trajectory)
        )
        self._pose_output = self.DeclareAbstractOutputPort(
            "X_WE_desired",
            lambda: AbstractValue.Make(RigidTransform()),
            self._CalcPose,
        )

    def SetTrajectory(self, context: Context, trajectory: PiecewisePose) -> None:
        """Replaces the trajectory in ``context`` (this system's context)."""
        context.get_mutable_abstract_parameter(self._trajectory_index).set_value(
            trajectory
        )

    def _CalcPose(self, context: Context, output: AbstractValue) -> None:
        traj = context.get_abstract_parameter(self._trajectory_index).get_value()
        t = min(max(context.get_time(), traj.start_time()), traj.end_time())
        output.set_value(traj.GetPose(t))

    @staticmethod
    def AddToBuilder(
        builder: DiagramBuilder, station, trajectory: PiecewisePose, robot="panda"
    ) -> PoseTrajectorySource:
        """Adds the source and connects it to ``{robot}.X_WE_desired``."""
        source = builder.AddNamedSystem(
            f"{robot}.pose_trajectory", PoseTrajectorySource(trajectory)
        )
        builder.Connect(
            source.get_output_port(), station.GetInputPort(f"{robot}.X_WE_desired")
        )
        return source


def MakePosePath(times, poses: list[RigidTransform]) -> PiecewisePose:
    """A pose path through ``poses`` at ``times``: cubic in position (zero end
    velocities), SLERP-interpolated orientation."""
    quats = []
    for X in poses:
        q = X.rotation().ToQuaternion()
        # Keep consecutive quaternions in one hemisphere (shortest rotation).
        if quats and q.wxyz() @ quats[-1].wxyz() < 0:
            q = Quaternion(-q.wxyz())
        quats.append(q)
    return PiecewisePose.MakeCubicLinearWithEndLinearVelocity(
        list(times),
        [RigidTransform(q, X.translation()) for q, X in zip(quats, poses, strict=True)],
    )


class FramePose(LeafSystem):
    """Pose of a frame fixed on a body, from the plant's ``body_poses``.

    .. pydrake_system::

        name: FramePose
        input_ports:
        - body_poses
        output_ports:
        - X_WF
    """

    def __init__(self, body_index, X_BF: RigidTransform) -> None:
        super().__init__()
        self._body_index = int(body_index)
        self._X_BF = X_BF
        self._poses_input = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self.DeclareAbstractOutputPort(
            "X_WF", lambda: AbstractValue.Make(RigidTransform()), self._CalcPose
        )

    def _CalcPose(self, context: Context, output: AbstractValue) -> None:
        X_WB = self._poses_input.Eval(context)[self._body_index]
        output.set_value(X_WB @ self._X_BF)


class JointOpening(LeafSystem):
    """Ground truth: one joint's position (lid angle [rad] or drawer opening [m]).

    .. pydrake_system::

        name: JointOpening
        input_ports:
        - plant_state
        output_ports:
        - opening
    """

    def __init__(self, num_states: int, position_index: int) -> None:
        super().__init__()
        self._index = int(position_index)
        self._state_input = self.DeclareVectorInputPort("plant_state", num_states)
        self.DeclareVectorOutputPort("opening", 1, self._CalcOpening)

    def _CalcOpening(self, context: Context, output) -> None:
        output.SetAtIndex(0, self._state_input.Eval(context)[self._index])
