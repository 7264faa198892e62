"""Thin Drake systems around the learning code: goal monitor, reward, policies.

Behind the perception chain (:func:`lfd_drake.perception.systems.AddPerceptionChain`)
:func:`AddGoalMonitor` wires::

    features, has_observation -> LatentEncoder -> latent, latent_valid
    latent, latent_valid -> HmmMonitor -> log_likelihood, belief, success, ...
    latent, latent_valid -> HmmReward  -> reward, episode_return

and the learned policies drive ``panda.X_WE_desired`` through
:class:`DmpTrajectorySource` (a :class:`~lfd_drake.learning.dmp.PoseDmp` rollout)
or :class:`KeyframeTrajectorySource` (the keyframe HMM and its splines), both
:class:`~lfd_drake.sim.systems.PoseTrajectorySource` s whose path is rebuilt into the
context per rollout, so one built diagram serves a whole policy search.

**Sampling.** The station's camera images are zero-order holds sampled at
``t_k = capture_offset + k * period``; the image seen at time ``t`` is the one
sampled at the last tick ``t_k <= t``. The monitor and the reward sample their
inputs with periodic discrete updates at ``t_k + offset`` with a small
``offset`` (:data:`SAMPLE_DELAY` = 0.1 ms by default), i.e. just after each tick:
an update at the tick itself would read the image held from the previous tick
(Drake's updates at one time all read the state from before that time), so
frame ``k`` would be processed one period late. 0.1 ms is far above the
round-off of the event times and below the plant's time step, so the robot state
the perception chain reads at ``t_k + offset`` is the one at the tick. Frame
``k`` of a recording (``EpisodeRunner.Run(sample_times=...)`` style) corresponds
to the monitor's ``k``-th update. When a simulation is advanced to
``T = K * period`` exactly, the camera's sample at ``T`` is still pending and
the monitor has processed frames ``0 .. K - 1``.

**No observation.** A frame with ``has_observation = 0`` gives
``latent_valid = 0`` and a zero latent; the filters then do a transition-only
prediction step (:meth:`lfd_drake.learning.goal_model.ForwardFilter.skip`):
the step counts, the log-likelihood and the number of observed frames do not
change.
"""

from __future__ import annotations

import copy
import dataclasses as dc
from typing import Any, Literal

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
    DiscreteValues,
    LeafSystem,
    OutputPort,
    State,
    ValueProducer,
)
from pydrake.trajectories import PiecewisePose
from scipy.special import logsumexp

from lfd_drake.learning.goal_model import ForwardFilter, GoalHMM, MonitorResult
from lfd_drake.sim.systems import MakePosePath, PoseTrajectorySource

__all__ = [
    "DEFAULT_PERIOD",
    "SAMPLE_DELAY",
    "AddGoalMonitor",
    "DmpTrajectorySource",
    "HmmMonitor",
    "HmmReward",
    "KeyframeTrajectorySource",
    "LatentEncoder",
    "ObjectFrameRollout",
]

#: The camera period the monitors sample at by default [s] (10 fps).
DEFAULT_PERIOD = 0.1
#: Delay of the monitors' samples after each camera tick [s] (see module docs).
SAMPLE_DELAY = 1e-4
#: Sample step of the dense pose paths of the trajectory sources [s].
DEFAULT_PATH_DT = 0.01


# --------------------------------------------------------------------------- latents


def _latent_dim(representation: Any, input_dim: int) -> int:
    """The width of ``representation.transform``'s output."""
    n = getattr(representation, "n_components_", None)
    if n is not None:
        return int(n)
    config = getattr(representation, "config", None)
    if config is not None and getattr(config, "latent_dim", None) is not None:
        return int(config.latent_dim)
    return int(np.asarray(representation.transform(np.zeros((1, input_dim)))).shape[1])


class LatentEncoder(LeafSystem):
    """Perceptual features -> skill-specific latent (any representation).

    .. pydrake_system::

        name: LatentEncoder
        input_ports:
        - features
        - has_observation
        output_ports:
        - latent
        - latent_valid

    ``representation`` is anything with ``transform(x (T, D)) -> (T, d)``: the
    thesis model (:class:`~lfd_drake.learning.representation.ThesisModel`) or a
    baseline (:class:`~lfd_drake.learning.baselines.PcaRepresentation`,
    ``UmapRepresentation``). The encoding has no state: it is computed when an
    output is evaluated and cached on the two inputs, so the perception chain and
    the encoder run once per camera frame however often the outputs are read.

    A frame with ``has_observation < 0.5`` (or non-finite features) is not
    encoded: ``latent`` is zeros and ``latent_valid = 0``.

    Args:
        representation: the fitted representation.
        period: the frame period; accepted for symmetry with :class:`HmmMonitor`
            and kept as :meth:`period`, but unused (the encoder has no state;
            sampling is the monitor's).
        input_dim: the features' width (default: ``representation.input_dim_``,
            else 128, the PCAE code).
        latent_dim: the latent width (default: from the representation's
            ``n_components_`` / ``config.latent_dim``, else one probe transform).
    """

    def __init__(
        self,
        representation: Any,
        period: float | None = None,
        *,
        input_dim: int | None = None,
        latent_dim: int | None = None,
    ) -> None:
        super().__init__()
        self._representation = representation
        self._period = None if period is None else float(period)
        if input_dim is None:
            input_dim = getattr(representation, "input_dim_", None) or 128
        self._input_dim = int(input_dim)
        self._latent_dim = (
            int(latent_dim)
            if latent_dim is not None
            else _latent_dim(representation, self._input_dim)
        )
        self._features_input = self.DeclareVectorInputPort("features", self._input_dim)
        self._observed_input = self.DeclareVectorInputPort("has_observation", 1)
        empty = (np.zeros(self._latent_dim), False)
        self._encoding = self.DeclareCacheEntry(
            description="encoding",
            value_producer=ValueProducer(
                allocate=AbstractValue.Make(empty).Clone,
                calc=self._CalcEncoding,
            ),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self._latent_output = self.DeclareVectorOutputPort(
            "latent",
            self._latent_dim,
            self._CalcLatent,
            prerequisites_of_calc={self._encoding.ticket()},
        )
        self._valid_output = self.DeclareVectorOutputPort(
            "latent_valid",
            1,
            self._CalcValid,
            prerequisites_of_calc={self._encoding.ticket()},
        )

    @property
    def latent_dim(self) -> int:
        """Width of the ``latent`` output."""
        return self._latent_dim

    def period(self) -> float | None:
        """The frame period given at construction (informational)."""
        return self._period

    def encode(self, features: np.ndarray, observed: bool = True) -> np.ndarray:
        """The computation behind ``latent``: the latent (d,) of one feature
        vector, zeros when not observed or not finite."""
        x = np.asarray(features, dtype=np.float64).reshape(-1)
        if not observed or not np.all(np.isfinite(x)):
            return np.zeros(self._latent_dim)
        z = np.asarray(self._representation.transform(x[None, :]), dtype=np.float64)
        return z.reshape(-1)

    def _CalcEncoding(self, context: Context, value: AbstractValue) -> None:
        x = self._features_input.Eval(context)
        observed = bool(self._observed_input.Eval(context)[0] >= 0.5) and bool(
            np.all(np.isfinite(x))
        )
        value.set_value((self.encode(x, observed), observed))

    def _CalcLatent(self, context: Context, output) -> None:
        output.SetFromVector(self._encoding.Eval(context)[0])

    def _CalcValid(self, context: Context, output) -> None:
        output.SetAtIndex(0, 1.0 if self._encoding.Eval(context)[1] else 0.0)


# --------------------------------------------------------------------------- filters


class _ForwardFilterSystem(LeafSystem):
    """Online scaled forward filter as discrete state (shared by the monitors).

    Discrete state groups: ``belief`` (S,) = p(s_t | observed z up to t), the
    prior ``startprob`` before the first frame; ``filter`` (3,) =
    ``[log_likelihood, n_observed, n_steps]``. One periodic discrete update per
    frame does :meth:`ForwardFilter.update` (observed) or
    :meth:`ForwardFilter.skip` (not observed) on them.
    """

    def __init__(self, hmm_model: Any, period: float, offset: float) -> None:
        super().__init__()
        if period <= 0:
            raise ValueError(f"period must be > 0, got {period}")
        if offset < 0:
            raise ValueError(f"offset must be >= 0, got {offset}")
        self._period = float(period)
        self._offset = float(offset)
        # Used for its parameters and emission densities only (never stepped).
        self._model = ForwardFilter(hmm_model)
        self._n_states = self._model.n_states
        self._latent_dim = self._model.n_features
        self._startprob = np.exp(self._model.log_startprob)
        self._latent_input = self.DeclareVectorInputPort("latent", self._latent_dim)
        self._valid_input = self.DeclareVectorInputPort("latent_valid", 1)
        self._belief_index = self.DeclareDiscreteState(self._startprob.copy())
        self._filter_index = self.DeclareDiscreteState(np.zeros(3))
        self.DeclarePeriodicDiscreteUpdateEvent(
            self._period, self._offset, self._UpdateFilter
        )

    @property
    def n_states(self) -> int:
        """Number of hidden states S."""
        return self._n_states

    def period(self) -> float:
        """Sampling period [s]."""
        return self._period

    def offset(self) -> float:
        """Sampling offset [s] (the first sample's time)."""
        return self._offset

    def _Observed(self, context: Context) -> tuple[bool, np.ndarray]:
        z = np.asarray(self._latent_input.Eval(context), dtype=np.float64)
        valid = self._valid_input.Eval(context)[0] >= 0.5
        return bool(valid and np.all(np.isfinite(z))), z

    def _Step(
        self, context: Context
    ) -> tuple[np.ndarray, float, float, float, bool, np.ndarray]:
        """One frame: ``(belief, log L, n_observed, n_steps, observed, z)`` after it."""
        belief = context.get_discrete_state(self._belief_index).get_value()
        ll, n_obs, n_steps = context.get_discrete_state(self._filter_index).get_value()
        if n_steps == 0:
            log_pred = self._model.log_startprob
        else:
            with np.errstate(divide="ignore"):
                log_belief = np.log(belief)
            log_pred = logsumexp(log_belief[:, None] + self._model.log_transmat, axis=0)
        observed, z = self._Observed(context)
        if observed:
            log_alpha = log_pred + self._model.emission_log_prob(z)
            c = float(logsumexp(log_alpha))
            ll += c
            n_obs += 1
            belief = np.exp(log_alpha - c)
        else:
            belief = np.exp(log_pred)
        return belief, float(ll), float(n_obs), float(n_steps + 1), observed, z

    def _UpdateFilter(self, context: Context, discrete_state: DiscreteValues) -> None:
        belief, ll, n_obs, n_steps, _, _ = self._Step(context)
        discrete_state.set_value(self._belief_index, belief)
        discrete_state.set_value(self._filter_index, np.array([ll, n_obs, n_steps]))
        self._UpdateExtra(context, discrete_state, belief)

    def _UpdateExtra(
        self, context: Context, discrete_state: DiscreteValues, belief: np.ndarray
    ) -> None:
        """Hook for subclasses: more discrete state from the new belief."""

    def _ResetFilter(self, context: Context) -> None:
        context.SetDiscreteState(self._belief_index, self._startprob.copy())
        context.SetDiscreteState(self._filter_index, np.zeros(3))

    def GetBelief(self, context: Context) -> np.ndarray:
        """The current filtered belief (S,) (``startprob`` before the first frame)."""
        return context.get_discrete_state(self._belief_index).get_value().copy()

    def GetLogLikelihood(self, context: Context) -> float:
        """Cumulative forward log-likelihood of the observed frames so far."""
        return float(context.get_discrete_state(self._filter_index).get_value()[0])

    def GetNumObserved(self, context: Context) -> int:
        """Number of observed frames processed so far."""
        return int(context.get_discrete_state(self._filter_index).get_value()[1])

    def GetNumSteps(self, context: Context) -> int:
        """Number of frames (observed or not) processed so far."""
        return int(context.get_discrete_state(self._filter_index).get_value()[2])

    def _DeclareStateOutput(self, name: str, size: int, calc) -> OutputPort:
        return self.DeclareVectorOutputPort(
            name, size, calc, prerequisites_of_calc={self.xd_ticket()}
        )


class HmmMonitor(_ForwardFilterSystem):
    """Online goal monitor: forward filtering of the latents as frames arrive.

    .. pydrake_system::

        name: HmmMonitor
        input_ports:
        - latent
        - latent_valid
        output_ports:
        - log_likelihood
        - normalized_log_likelihood
        - belief
        - map_state
        - success

    Every ``period`` seconds (at ``offset + k * period``, just after the camera's
    ticks, see the module docstring) the inputs are sampled and the forward
    filter advances one frame: an emission update for an observed frame
    (``latent_valid = 1``), a transition-only prediction otherwise (no
    log-likelihood). After N frames ``log_likelihood`` equals
    :meth:`GoalHMM.score` of the N latents when all were observed, and
    :class:`~lfd_drake.learning.goal_model.ForwardFilter` with ``skip`` for the
    unobserved ones in general.

    Outputs (from the discrete state only):

    * ``log_likelihood``: log p(observed z so far); 0 before the first frame;
    * ``normalized_log_likelihood``: per observed frame; NaN before the first;
    * ``belief`` (S): filtered p(s_t | z_1..t), ``startprob`` before any frame;
    * ``map_state``: argmax of ``belief`` (the filtered MAP state);
    * ``success``: 1.0 / 0.0, the goal model's rule on what has been seen so far:
      ``map_state`` is a terminal state and the (normalised, per the model's
      ``normalize_by_length``) log-likelihood reaches ``threshold_``; 0 before
      the first observed frame.

    The online verdict tests the **filtered MAP state**, not the Viterbi state
    of the batch rule (that needs the whole sequence, and can differ at the last
    frame). :meth:`Verdict` applies the batch rule (:meth:`GoalHMM.monitor`,
    Viterbi) to the observed latents collected so far, kept in an abstract state
    (appended by a periodic unrestricted update at the same times; unobserved
    frames are not kept, as the batch model expects). With unobserved frames the
    two log-likelihoods differ: the batch one has no transition for them.

    State (discrete): ``belief`` (S); ``[log_likelihood, n_observed, n_steps]``;
    (abstract): the observed latents (n_observed, d). The default context is
    the reset filter; :meth:`Reset` sets it again.
    """

    def __init__(
        self,
        goal_hmm: GoalHMM,
        period: float = DEFAULT_PERIOD,
        offset: float = SAMPLE_DELAY,
        *,
        record_latents: bool = True,
    ) -> None:
        super().__init__(goal_hmm, period, offset)
        self._goal_hmm = goal_hmm
        self._terminal = np.array(sorted(goal_hmm.terminal_states_), dtype=int)
        self._record = bool(record_latents)
        self._latents_index = self.DeclareAbstractState(
            AbstractValue.Make(np.zeros((0, self._latent_dim)))
        )
        if self._record:
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                self._period, self._offset, self._RecordLatent
            )
        self._DeclareStateOutput("log_likelihood", 1, self._CalcLogLikelihood)
        self._DeclareStateOutput(
            "normalized_log_likelihood", 1, self._CalcNormalizedLogLikelihood
        )
        self._DeclareStateOutput("belief", self._n_states, self._CalcBelief)
        self._DeclareStateOutput("map_state", 1, self._CalcMapState)
        self._DeclareStateOutput("success", 1, self._CalcSuccess)

    @property
    def goal_hmm(self) -> GoalHMM:
        """The goal model."""
        return self._goal_hmm

    def _RecordLatent(self, context: Context, state: State) -> None:
        observed, z = self._Observed(context)
        if observed:
            value = state.get_mutable_abstract_state(self._latents_index)
            value.set_value(np.vstack([value.get_value(), z[None, :]]))

    def Reset(self, context: Context) -> None:
        """Back to the state before the first frame (this system's context)."""
        self._ResetFilter(context)
        context.SetAbstractState(self._latents_index, np.zeros((0, self._latent_dim)))

    def GetLatents(self, context: Context) -> np.ndarray:
        """The observed latents collected so far (n_observed, d); empty when
        ``record_latents`` is off."""
        return np.array(context.get_abstract_state(self._latents_index).get_value())

    def OnlineScore(self, context: Context) -> float:
        """The value compared with the threshold (normalised or raw); NaN before
        the first observed frame."""
        ll = self.GetLogLikelihood(context)
        n = self.GetNumObserved(context)
        if n == 0:
            return float("nan")
        return ll / n if self._goal_hmm.normalize_by_length else ll

    def OnlineSuccess(self, context: Context) -> bool:
        """The ``success`` output as a bool (filtered-MAP-state rule)."""
        if self.GetNumObserved(context) == 0:
            return False
        state = int(np.argmax(self.GetBelief(context)))
        return bool(
            state in self._terminal
            and self.OnlineScore(context) >= self._goal_hmm.threshold_
        )

    def Verdict(self, context: Context) -> MonitorResult:
        """End-of-episode verdict: :meth:`GoalHMM.monitor` (Viterbi final state)
        on the observed latents collected so far.

        With no observed frame (or ``record_latents`` off) the result is a
        failure with reason ``"no observed frames"``.
        """
        Z = self.GetLatents(context)
        if Z.shape[0] == 0:
            return MonitorResult(
                success=False,
                log_likelihood=0.0,
                normalized_log_likelihood=float("nan"),
                final_state=-1,
                reason="no observed frames",
                terminal_ok=False,
                above_threshold=False,
                score=float("nan"),
            )
        return self._goal_hmm.monitor(Z)

    def _CalcLogLikelihood(self, context: Context, output) -> None:
        output.SetAtIndex(0, self.GetLogLikelihood(context))

    def _CalcNormalizedLogLikelihood(self, context: Context, output) -> None:
        n = self.GetNumObserved(context)
        ll = self.GetLogLikelihood(context)
        output.SetAtIndex(0, ll / n if n else float("nan"))

    def _CalcBelief(self, context: Context, output) -> None:
        output.SetFromVector(self.GetBelief(context))

    def _CalcMapState(self, context: Context, output) -> None:
        output.SetAtIndex(0, float(np.argmax(self.GetBelief(context))))

    def _CalcSuccess(self, context: Context, output) -> None:
        output.SetAtIndex(0, 1.0 if self.OnlineSuccess(context) else 0.0)


def _values_of(mrp_values: Any) -> np.ndarray:
    values = getattr(mrp_values, "values_", mrp_values)
    return np.asarray(values, dtype=np.float64).reshape(-1)


class HmmReward(_ForwardFilterSystem):
    """Dense POMRP reward from a goal HMM, online (thesis 3.3.3).

    .. pydrake_system::

        name: HmmReward
        input_ports:
        - latent
        - latent_valid
        output_ports:
        - reward
        - episode_return
        - belief

    Sampled like :class:`HmmMonitor`. At each frame the forward-filtered belief
    ``p_t`` (the transition-only prediction for an unobserved frame, the contract
    of :mod:`lfd_drake.learning.reward`) gives the reward ``r_t = p_t . V``;
    ``episode_return`` is the sum of the rewards so far. After N frames it equals
    :func:`~lfd_drake.learning.reward.episode_return` of
    :func:`~lfd_drake.learning.reward.forward_beliefs` on the same frames.

    State (discrete): the filter's ``belief`` and ``[log L, n_observed,
    n_steps]`` as in :class:`HmmMonitor`, and ``[reward, episode_return]`` (0
    before the first frame).

    Args:
        goal_hmm: a fitted :class:`GoalHMM` (or a diag hmmlearn ``GaussianHMM``).
        mrp_values: a fitted :class:`~lfd_drake.learning.reward.MrpValues` or the
            values array (S,).
    """

    def __init__(
        self,
        goal_hmm: GoalHMM | Any,
        mrp_values: Any,
        period: float = DEFAULT_PERIOD,
        offset: float = SAMPLE_DELAY,
    ) -> None:
        super().__init__(goal_hmm, period, offset)
        self._values = _values_of(mrp_values)
        if self._values.shape != (self._n_states,):
            raise ValueError(
                f"mrp_values has {self._values.size} values, the HMM "
                f"{self._n_states} states"
            )
        self._return_index = self.DeclareDiscreteState(np.zeros(2))
        self._DeclareStateOutput("reward", 1, self._CalcReward)
        self._DeclareStateOutput("episode_return", 1, self._CalcReturn)
        self._DeclareStateOutput("belief", self._n_states, self._CalcBelief)

    @property
    def values(self) -> np.ndarray:
        """The state values V (S,)."""
        return self._values.copy()

    def _UpdateExtra(
        self, context: Context, discrete_state: DiscreteValues, belief: np.ndarray
    ) -> None:
        r = float(belief @ self._values)
        total = context.get_discrete_state(self._return_index).get_value()[1]
        discrete_state.set_value(self._return_index, np.array([r, total + r]))

    def Reset(self, context: Context) -> None:
        """Back to the state before the first frame (this system's context)."""
        self._ResetFilter(context)
        context.SetDiscreteState(self._return_index, np.zeros(2))

    def GetReturn(self, context: Context) -> float:
        """The episode return so far."""
        return float(context.get_discrete_state(self._return_index).get_value()[1])

    def _CalcReward(self, context: Context, output) -> None:
        r = context.get_discrete_state(self._return_index).get_value()[0]
        output.SetAtIndex(0, r)

    def _CalcReturn(self, context: Context, output) -> None:
        output.SetAtIndex(0, self.GetReturn(context))

    def _CalcBelief(self, context: Context, output) -> None:
        output.SetFromVector(self.GetBelief(context))


def AddGoalMonitor(
    builder: DiagramBuilder,
    perception_ports: dict,
    representation: Any,
    goal_hmm: GoalHMM,
    mrp_values: Any = None,
    period: float = DEFAULT_PERIOD,
    *,
    offset: float = SAMPLE_DELAY,
    prefix: str = "goal",
) -> dict:
    """Adds LatentEncoder -> HmmMonitor (-> HmmReward) behind the perception chain.

    ``perception_ports`` is ``AddPerceptionChain(...).ports`` (or any dict with
    ``features`` and ``has_observation`` output ports). Set ``offset`` to the
    camera's ``capture_offset`` + :data:`SAMPLE_DELAY` if it is not 0.

    Returns a dict with the systems ``encoder``, ``monitor`` and (with
    ``mrp_values``) ``reward_system``, and the output ports ``latent``,
    ``latent_valid``, ``log_likelihood``, ``normalized_log_likelihood``,
    ``belief``, ``map_state``, ``success`` and (with ``mrp_values``) ``reward``
    and ``episode_return``.
    """
    encoder = builder.AddNamedSystem(
        f"{prefix}.encoder",
        LatentEncoder(
            representation,
            period,
            input_dim=perception_ports["features"].size(),
        ),
    )
    builder.Connect(perception_ports["features"], encoder.GetInputPort("features"))
    builder.Connect(
        perception_ports["has_observation"], encoder.GetInputPort("has_observation")
    )
    monitor = builder.AddNamedSystem(
        f"{prefix}.monitor", HmmMonitor(goal_hmm, period, offset)
    )
    latent = encoder.GetOutputPort("latent")
    valid = encoder.GetOutputPort("latent_valid")
    builder.Connect(latent, monitor.GetInputPort("latent"))
    builder.Connect(valid, monitor.GetInputPort("latent_valid"))
    out: dict = {
        "encoder": encoder,
        "monitor": monitor,
        "latent": latent,
        "latent_valid": valid,
    }
    for name in (
        "log_likelihood",
        "normalized_log_likelihood",
        "belief",
        "map_state",
        "success",
    ):
        out[name] = monitor.GetOutputPort(name)
    if mrp_values is not None:
        reward = builder.AddNamedSystem(
            f"{prefix}.reward", HmmReward(goal_hmm, mrp_values, period, offset)
        )
        builder.Connect(latent, reward.GetInputPort("latent"))
        builder.Connect(valid, reward.GetInputPort("latent_valid"))
        out["reward_system"] = reward
        out["reward"] = reward.GetOutputPort("reward")
        out["episode_return"] = reward.GetOutputPort("episode_return")
    return out


# --------------------------------------------------------------------------- policies


def _as_pose7(pose: Any) -> np.ndarray:
    """A pose as ``[x, y, z, qw, qx, qy, qz]`` (from 7 numbers or a RigidTransform)."""
    if isinstance(pose, RigidTransform):
        return np.r_[pose.translation(), pose.rotation().ToQuaternion().wxyz()]
    p = np.asarray(pose, dtype=np.float64).reshape(7)
    return np.r_[p[:3], p[3:] / np.linalg.norm(p[3:])]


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
    keyframes: Any = None


class _ObjectFramePathSource(PoseTrajectorySource):
    """A PoseTrajectorySource whose path is a rollout in O mapped through X_WO.

    The world path (``PoseTrajectorySource``'s abstract parameter) and the
    rollout it came from (a second abstract parameter) live in the context.
    """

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
        pose_dmp: Any,
        X_WO: RigidTransform,
        duration: float,
        start_pose_O: Any = None,
        goal_pose_O: Any = None,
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

    def _Rollout(
        self,
        theta: np.ndarray,
        start: np.ndarray,
        goal: np.ndarray,
        X_WO: RigidTransform,
    ) -> ObjectFrameRollout:
        theta = np.array(theta, dtype=np.float64).reshape(
            self._dmp.n_bases, self._dmp.n_dims
        )
        poses, _, _ = self._dmp.rollout(
            T=self._duration, dt=self._dt, start=start, goal=goal, params=theta
        )
        times = self._start_time + self._dmp.times(dt=self._dt, T=self._duration)
        return ObjectFrameRollout(
            times=times,
            poses_O=np.asarray(poses, dtype=np.float64),
            X_WO=X_WO,
            theta=theta,
            start_pose_O=start,
            goal_pose_O=goal,
        )

    def SetParameters(
        self,
        context: Context,
        theta: np.ndarray | None = None,
        *,
        start_pose_O: Any = None,
        goal_pose_O: Any = None,
        X_WO: RigidTransform | None = None,
    ) -> ObjectFrameRollout:
        """A new rollout into ``context``: DMP parameters ``theta`` (n_bases,
        n_dims), start, goal and object pose; each ``None`` keeps the context's
        current one. Returns the rollout."""
        cur = self.GetRollout(context)
        rollout = self._Rollout(
            cur.theta if theta is None else theta,
            cur.start_pose_O if start_pose_O is None else _as_pose7(start_pose_O),
            cur.goal_pose_O if goal_pose_O is None else _as_pose7(goal_pose_O),
            cur.X_WO if X_WO is None else RigidTransform(X_WO),
        )
        self._SetRollout(context, rollout)
        return rollout

    @staticmethod
    def AddToBuilder(
        builder: DiagramBuilder,
        station,
        pose_dmp: Any,
        X_WO: RigidTransform,
        duration: float,
        start_pose_O: Any = None,
        goal_pose_O: Any = None,
        *,
        robot: str = "panda",
        **kwargs: Any,
    ) -> DmpTrajectorySource:
        """Adds the source and connects it to ``{robot}.X_WE_desired``."""
        source = builder.AddNamedSystem(
            f"{robot}.dmp_trajectory",
            DmpTrajectorySource(
                pose_dmp, X_WO, duration, start_pose_O, goal_pose_O, **kwargs
            ),
        )
        builder.Connect(
            source.get_output_port(), station.GetInputPort(f"{robot}.X_WE_desired")
        )
        return source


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
    """

    def __init__(
        self,
        keyframe_model: Any,
        X_WO: RigidTransform,
        mode: Literal["most_likely", "sample"] = "most_likely",
        seed: int = 0,
        *,
        dt: float = DEFAULT_PATH_DT,
        time_scale: float = 1.0,
        sample_emissions: bool = True,
        start_time: float = 0.0,
    ) -> None:
        if mode not in ("most_likely", "sample"):
            raise ValueError(f"mode must be 'most_likely' or 'sample', got {mode!r}")
        self._model = copy.deepcopy(keyframe_model)
        self._mode = mode
        self._dt = float(dt)
        self._time_scale = float(time_scale)
        self._sample_emissions = bool(sample_emissions)
        self._start_time = float(start_time)
        super().__init__(
            self._Rollout(self._model.get_params(), int(seed), RigidTransform(X_WO))
        )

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
        cur = self.GetRollout(context)
        rollout = self._Rollout(
            cur.theta if theta is None else theta,
            cur.seed if seed is None else int(seed),
            cur.X_WO if X_WO is None else RigidTransform(X_WO),
        )
        self._SetRollout(context, rollout)
        return rollout

    @staticmethod
    def AddToBuilder(
        builder: DiagramBuilder,
        station,
        keyframe_model: Any,
        X_WO: RigidTransform,
        mode: Literal["most_likely", "sample"] = "most_likely",
        seed: int = 0,
        *,
        robot: str = "panda",
        **kwargs: Any,
    ) -> KeyframeTrajectorySource:
        """Adds the source and connects it to ``{robot}.X_WE_desired``."""
        source = builder.AddNamedSystem(
            f"{robot}.keyframe_trajectory",
            KeyframeTrajectorySource(keyframe_model, X_WO, mode, seed, **kwargs),
        )
        builder.Connect(
            source.get_output_port(), station.GetInputPort(f"{robot}.X_WE_desired")
        )
        return source
