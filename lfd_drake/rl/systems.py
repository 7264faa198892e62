"""Thin Drake systems around the learning code: the goal monitor and the reward.

Behind the perception chain (:func:`lfd_drake.perception.systems.AddPerceptionChain`)
:func:`AddGoalMonitor` wires::

    features, has_observation -> LatentEncoder -> latent, latent_valid
    latent, latent_valid -> HmmMonitor -> log_likelihood, belief, success, ...
    latent, latent_valid -> HmmReward  -> reward, episode_return

(the learned policies that drive ``panda.X_WE_desired`` are in
:mod:`lfd_drake.rl.trajectory_sources`).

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

import numpy as np
from numpy.typing import ArrayLike
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
    DiscreteValues,
    LeafSystem,
    OutputPort,
    State,
    ValueProducer,
)
from scipy.special import logsumexp

from lfd_drake.learning.goal_model import ForwardFilter, GoalHMM, MonitorResult
from lfd_drake.learning.protocols import HmmParameters, Representation, StateValues

__all__ = [
    "DEFAULT_PERIOD",
    "SAMPLE_DELAY",
    "AddGoalMonitor",
    "HmmMonitor",
    "HmmReward",
    "LatentEncoder",
]

#: The camera period the monitors sample at by default [s] (10 fps).
DEFAULT_PERIOD = 0.1
#: Delay of the monitors' samples after each camera tick [s] (see module docs).
SAMPLE_DELAY = 1e-4

# --------------------------------------------------------------------------- latents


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

    ``representation`` is any
    :class:`~lfd_drake.learning.protocols.Representation` (``transform(x (T, D))
    -> (T, d)``, ``latent_dim`` d): the thesis model
    (:class:`~lfd_drake.learning.representation.ThesisModel`) or a baseline
    (:class:`~lfd_drake.learning.baselines.PcaRepresentation`,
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
        latent_dim: the latent width (default: ``representation.latent_dim``).
    """

    def __init__(
        self,
        representation: Representation,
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
        self._latent_dim = int(
            representation.latent_dim if latent_dim is None else latent_dim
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

    def __init__(
        self, hmm_model: GoalHMM | HmmParameters, period: float, offset: float
    ) -> None:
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


def _values_of(mrp_values: StateValues | ArrayLike) -> np.ndarray:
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
        goal_hmm: GoalHMM | HmmParameters,
        mrp_values: StateValues | ArrayLike,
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
    representation: Representation,
    goal_hmm: GoalHMM,
    mrp_values: StateValues | ArrayLike | None = None,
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
