"""The keyframe-return study's scoring (no Drake: synthetic latents)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lfd_drake.experiments.keyframe_returns import (
    RETURN_VARIANTS,
    GoalParts,
    adopt_goal_model,
    floored_goal,
    monitor_accuracy,
    score_returns,
)
from lfd_drake.experiments.settings import RlSettings
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.reward import MrpValues


def _progress(rng, n_frames: int, reach: float) -> np.ndarray:
    """Latents along a path from (0, 0) to (4, 4) up to ``reach`` of it, then
    back to the start (a lid that rises and falls shut again)."""
    up = np.linspace(0.0, reach, n_frames)
    s = up if reach >= 1.0 else np.concatenate([up, up[::-1][1:3]])
    return np.stack([4 * s, 4 * s**2], 1) + 0.08 * rng.normal(size=(len(s), 2))


def test_returns_rank_successes_and_floor_keeps_rows_stochastic() -> None:
    rng = np.random.default_rng(0)
    demos = [_progress(rng, 7, 1.0) for _ in range(10)]
    goal = GoalHMM(candidates=(4, 5), seed=0).fit(demos)
    values = MrpValues(sequence_length=7, seed=2).fit_hmm(
        goal.hmm_, sorted(goal.terminal_states_)
    )
    base = GoalParts(goal.hmm_, np.asarray(values.values_), goal)
    floored = floored_goal(base, 0.1)
    np.testing.assert_allclose(floored.hmm.transmat_.sum(axis=1), 1.0)
    assert floored.hmm.transmat_.min() >= 0.1 / goal.n_states_ - 1e-12
    assert goal.hmm_.transmat_.min() < 0.1 / goal.n_states_  # the original untouched

    def rollout(reach: float) -> dict:
        z = _progress(rng, 7, reach)
        settled = z[-1:] + 0.05 * rng.normal(size=(1, 2))
        return {
            "latent": np.vstack([z, settled]).tolist(),
            "valid": [True] * (len(z) + 1),
            "success": reach >= 1.0,
        }

    rollouts = [rollout(1.0) for _ in range(6)] + [rollout(0.6) for _ in range(6)]
    goals = {"base": base, "floored": floored, "fewer": base}
    auc = score_returns(rollouts, goals)
    assert set(auc) == {"keyframes", "with_settled"}
    assert set(auc["keyframes"]) == set(RETURN_VARIANTS)
    # Ending back at the start is what a failure looks like here: the returns that
    # look at the end of the execution rank every success first.
    for name in ("filtered_last", "smoothed_last", "floored_last", "monitor_margin"):
        assert auc["keyframes"][name] == 1.0, name
    # The monitor's verdict: every success ends in a terminal state at a usual
    # likelihood, every failure back at the start.
    acc = monitor_accuracy(rollouts, goal)
    assert acc == {"keyframes": 1.0, "with_settled": 1.0}
    half_wrong = [{**r, "success": not r["success"]} for r in rollouts[::2]]
    assert monitor_accuracy(rollouts[1::2] + half_wrong, goal)["keyframes"] == 0.5
    # Only one class: no AUC.
    assert score_returns(rollouts[:6], goals)["keyframes"]["filtered_sum"] is None


def test_a_saved_goal_model_is_adopted_once_and_checked(tmp_path) -> None:
    """``--goal-model``: a scenario's saved goal model (index without ``task``,
    with its object / skill / mode and MRP values) is copied into the study's
    ``goal_model``; another task's, one without values or a missing one are
    refused in one line naming the flag, and so is a different model on a re-run
    (the stored latents are of the first)."""
    settings = RlSettings(object="box1", skill="open", mode="keyframe")
    src = tmp_path / "rl" / "goal_model"
    src.mkdir(parents=True)
    index = {"object": "box1", "skill": "open", "mode": "keyframe", "values": [0, 1]}
    (src / "goal_model.json").write_text(json.dumps(index))
    (src / "representation.pt").write_bytes(b"weights")
    dst = tmp_path / "study" / "goal_model"
    dst.parent.mkdir()
    adopt_goal_model(src, dst, settings)
    assert (dst / "representation.pt").read_bytes() == b"weights"
    assert json.loads((dst / "goal_model.json").read_text()) == index
    adopt_goal_model(src, dst, settings)  # the same model again: fine
    (src / "representation.pt").write_bytes(b"other weights")
    with pytest.raises(ValueError, match="holds another goal model"):
        adopt_goal_model(src, dst, settings)
    assert (dst / "representation.pt").read_bytes() == b"weights"  # kept
    with pytest.raises(ValueError, match="box1_open_keyframe, not box1_close_keyframe"):
        adopt_goal_model(
            src, tmp_path / "x", RlSettings(skill="close", mode="keyframe")
        )
    del index["values"]
    (src / "goal_model.json").write_text(json.dumps(index))
    with pytest.raises(ValueError, match="no MRP 'values'"):
        adopt_goal_model(src, tmp_path / "y", settings)
    with pytest.raises(ValueError, match="--goal-model .*: no goal_model.json"):
        adopt_goal_model(tmp_path / "none", tmp_path / "z", settings)
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
