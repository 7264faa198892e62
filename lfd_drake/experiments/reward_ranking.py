"""Does the learned return rank successes above failures? (offline, on a dataset)

For one task of a dataset directory: train a goal model (``ours``, ``pca`` or
``umap``) on ``n_train`` positives, then score the held-out positives and every
near-miss with several returns built from the POMRP step rewards (forward-filtered
or smoothed belief x MRP values): their sum (the thesis's return), mean and last
value. :func:`reward_ranking` returns the ROC AUC of each return (1: every success
scored above every failure) per seed. ``lfd-drake experiment reward-ranking DATA
TASK`` (or ``scenarios/reward_ranking.py``) prints them.
"""

from __future__ import annotations

import numpy as np
from sklearn.metrics import roc_auc_score

from lfd_drake.experiments.tasks import load_tasks
from lfd_drake.learning.reward import forward_beliefs, step_rewards
from lfd_drake.rl.goal import TrainGoalModel

__all__ = ["format_ranking", "reward_ranking"]


def reward_ranking(
    data: str, task_name: str, method: str, n_train: int, seeds: list[int]
) -> list[dict]:
    """Per seed: a goal model trained on ``n_train`` positives of ``task_name``
    (drawn by the seed), and the ROC AUC of each return over the held-out positives
    (label 1) and every near-miss (label 0) (module docstring)."""
    (task,) = load_tasks(data, sets=[task_name])
    if len(task.positives) <= n_train or not task.near_misses:
        raise ValueError(
            f"{data}/{task_name}: needs more than {n_train} positives and some "
            f"near-misses; has {len(task.positives)} and {len(task.near_misses)}"
        )
    rows = []
    for seed in seeds:
        order = np.random.default_rng(seed).permutation(len(task.positives))
        train = [task.positives[i] for i in order[:n_train]]
        held_out = [task.positives[i] for i in order[n_train:]]
        rep, hmm, values, _ = TrainGoalModel(method, task.mode, train, seed=seed)
        scores: dict[str, list[float]] = {}
        labels: list[int] = []
        for label, demos in ((1, held_out), (0, task.near_misses)):
            for x, _a in demos:
                z = rep.transform(x)
                r_f = step_rewards(forward_beliefs(hmm.hmm_, z), values.values_)
                r_s = step_rewards(hmm.hmm_.predict_proba(z), values.values_)
                for name, v in (
                    ("filtered_sum", r_f.sum()),
                    ("filtered_mean", r_f.mean()),
                    ("filtered_last", r_f[-1]),
                    ("smoothed_sum", r_s.sum()),
                ):
                    scores.setdefault(name, []).append(float(v))
                labels.append(label)
        rows.append(
            {
                "task": task_name,
                "method": method,
                "seed": seed,
                "n_held_out_positives": len(held_out),
                "n_near_misses": len(task.near_misses),
                "auc": {k: float(roc_auc_score(labels, v)) for k, v in scores.items()},
            }
        )
    return rows


def format_ranking(rows: list[dict]) -> str:
    """The AUCs per seed as a plain-text table."""
    names = list(rows[0]["auc"])
    lines = ["seed  " + "  ".join(f"{n:>13}" for n in names)]
    for r in rows:
        aucs = "  ".join(f"{r['auc'][n]:13.3f}" for n in names)
        lines.append(f"{r['seed']:>4}  {aucs}")
    return "\n".join(lines) + "\n"
