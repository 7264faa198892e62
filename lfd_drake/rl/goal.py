"""The learned goal model and reward a policy search is judged by.

:func:`TrainGoalModel` fits, on positive demonstrations, the representation and
goal HMM of the goal-model pipeline (:mod:`lfd_drake.learning.pipeline`, the
monitoring experiment's training) and the MRP state values of the reward
(:class:`~lfd_drake.learning.reward.MrpValues`): what
:class:`~lfd_drake.rl.rollout.RolloutDiagram` and
:func:`~lfd_drake.rl.systems.AddGoalMonitor` take.
"""

from __future__ import annotations

import numpy as np

from lfd_drake.execution import single_thread
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.pipeline import (
    GoalModelSettings,
    fit_representation,
    new_representation,
)
from lfd_drake.learning.protocols import Representation
from lfd_drake.learning.reward import MrpValues

__all__ = ["TrainGoalModel"]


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
    contrastive_margin: str = "relative",
    val: list[tuple[np.ndarray, np.ndarray]] | None = None,
    mrp_seed: int | None = None,
) -> tuple[Representation, GoalHMM, MrpValues, dict]:
    """Representation, goal HMM and MRP values from positive demonstrations.

    The training of the monitoring experiment
    (:func:`lfd_drake.learning.pipeline.fit_representation`, the same
    settings and selection): ``positives`` are ``(features (T, F), actions (T,
    7))`` pairs without no-observation frames; "ours" keeps the epoch whose goal
    model best tells ``val`` (default: the training demos) from their reversals.
    The MRP values (:class:`~lfd_drake.learning.reward.MrpValues`) are sampled
    over sequences as long as the demos on average. Returns ``(representation,
    goal_hmm, mrp_values, info)``.
    """
    settings = GoalModelSettings(
        epochs=epochs,
        eval_every=eval_every,
        latent_dim=latent_dim,
        hmm_restarts=hmm_restarts,
        contrastive_margin=contrastive_margin,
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
