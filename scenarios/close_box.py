"""Close the lid of box1 with the Panda: demos -> learned goal -> better skill.

From nothing to an improved skill: records positive demonstrations (or reuses
``--data DIR``), trains the representation and goal HMM on them (the learned
reward), fits a DMP (``--mode continuous``, default) or keyframe HMM to the
demonstrations of a deliberately imperfect teacher (its push stops before the open
lid is past vertical, so the first greedy execution tends to fail), and improves it
by PI2-ES-Cov in Drake with the learned reward only (5 episodes x 6 rollouts, greedy
executions before and after each). Writes ``OUT/summary.json`` (greedy success per
episode, monitoring accuracy during RL, replay paths, timings), the curve
``OUT/greedy_success.png`` and Meshcat HTML replays under ``OUT/rl/replays``
(``lfd-drake replay --list OUT/rl``). Re-running the same command resumes;
``--quick`` is a small version (minutes). ``--scripted`` runs only the scripted
reference motion through the station (no learning: a quick station check with its
own summary).

    python scenarios/close_box.py --out out/close_box [--quick] [--meshcat]
        [--data DIR] [--scripted]
"""

from __future__ import annotations

import sys

from lfd_drake.cli import main as lfd_drake_main


def main(argv: list[str] | None = None) -> int:
    """``lfd-drake scenario close-box`` with these arguments."""
    args = sys.argv[1:] if argv is None else argv
    return lfd_drake_main(["scenario", "close-box", *args])


if __name__ == "__main__":
    sys.exit(main())
