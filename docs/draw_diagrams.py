"""Draws the rollout diagram of the policy search into docs/images/.

Builds :class:`lfd_drake.rl.RolloutDiagram` (station, perception chain, goal
monitor and reward, the DMP trajectory source and the replay logger) with a
stand-in goal model fitted to random features and a DMP fitted to the scripted
open path (the wiring does not depend on what was learned), and renders Drake's
``GetGraphvizString`` with ``dot``. Needs the ``graphviz`` Python package and the
``dot`` program (Debian: ``apt-get install graphviz``)::

    python docs/draw_diagrams.py            # docs/images/rollout_diagram.svg
    python docs/draw_diagrams.py --depth 2  # also the station's insides
"""

from __future__ import annotations

import argparse
from pathlib import Path

import graphviz
import numpy as np

from lfd_drake.learning.baselines import PcaRepresentation
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.reward import MrpValues
from lfd_drake.rl import ActionDemo, FitActionModel, RolloutDiagram
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.scripted import GeometryOf, object_path

DOCS = Path(__file__).resolve().parent


def stand_in_rollout_diagram(scenario_file: Path) -> RolloutDiagram:
    """A RolloutDiagram for box1 open whose learned parts are stand-ins."""
    scenario = LoadScenario(filename=str(scenario_file))
    times, poses_O, _ = object_path(GeometryOf("box1"), "open").as_tuple()
    actions = np.array(
        [np.r_[X.translation(), X.rotation().ToQuaternion().wxyz()] for X in poses_O]
    )
    demo = ActionDemo(time=np.asarray(times), actions=actions)
    action_model = FitActionModel([demo, demo], "continuous", "open")
    rng = np.random.default_rng(0)
    features = [rng.normal(size=(40, 128)) for _ in range(2)]
    representation = PcaRepresentation(n_components=4).fit(features)
    goal_hmm = GoalHMM(candidates=(3,), n_init=1).fit(
        representation.transform_demos(features)
    )
    values = MrpValues(sequence_length=40).fit_hmm(
        goal_hmm.hmm_, sorted(goal_hmm.terminal_states_)
    )
    return RolloutDiagram(
        scenario, "box1", "open", action_model, representation, goal_hmm, values
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", default=str(DOCS.parent / "diagrams" / "box1.scenario.yaml")
    )
    parser.add_argument("--depth", type=int, default=1, help="nesting levels shown")
    parser.add_argument("--out", default=str(DOCS / "images" / "rollout_diagram"))
    parser.add_argument("--format", default="svg", choices=["svg", "png"])
    args = parser.parse_args()
    rollouts = stand_in_rollout_diagram(Path(args.scenario))
    dot = rollouts.diagram.GetGraphvizString(max_depth=args.depth)
    path = graphviz.Source(dot).render(
        outfile=f"{args.out}.{args.format}", format=args.format, cleanup=True
    )
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
