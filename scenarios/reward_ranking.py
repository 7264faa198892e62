"""Does the learned return rank successes above failures? (offline, on a dataset)

For one task of a dataset directory: train a goal model (``ours``, ``pca`` or
``umap``) on ``--train`` positives, then score the held-out positives and every
near-miss with several returns built from the POMRP step rewards (forward-filtered
or smoothed belief x MRP values): their sum (the thesis's return), mean and last
value. Prints the ROC AUC of each return (1: every success scored above every
failure) per seed, and writes them as JSON with ``--json``::

    python scenarios/reward_ranking.py data/standard box1_open_keyframe --seeds 2

The same as ``lfd-drake experiment reward-ranking`` (the code is
:mod:`lfd_drake.experiments.reward_ranking`).
"""

from __future__ import annotations

import sys

from lfd_drake.cli import main as lfd_drake_main


def main(argv: list[str] | None = None) -> int:
    """``lfd-drake experiment reward-ranking`` with these arguments."""
    args = sys.argv[1:] if argv is None else argv
    return lfd_drake_main(["experiment", "reward-ranking", *args])


if __name__ == "__main__":
    sys.exit(main())
