"""``lfd-drake bench pour``: what the pour's knobs do to the pasta, by physics.

Runs the scripted pour (:func:`~lfd_drake.sim.pour.pour_path`) into a scenario's
container with one knob of :class:`~lfd_drake.sim.pour.PourPathParams` changed at a
time from the nominal (the table :data:`POUR_SWEEP`), without the camera, and reports
for each the fill fraction at the end, the most at any time, the fraction left in the
ladle, how far the container moved and the real-time factor. The near-miss kinds of
the Pour are set from these numbers (docs/experiments/pour.md).
"""

from __future__ import annotations

import dataclasses as dc
from typing import Any

import numpy as np
from tqdm import tqdm

from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.sim.pour import (
    ContainerGeometryOf,
    PourPathParams,
    fraction_in_cup,
    pour_path,
)
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.scripted import to_world
from lfd_drake.sim.station import GetPlant

__all__ = ["POUR_SWEEP", "bench_pour"]

_FAST_TIP = {"t_tilt": 0.15, "t_hold": 0.05, "t_return": 0.2, "tilt_points": 1}

#: The pours of the sweep: name -> the knobs changed from the nominal.
POUR_SWEEP: dict[str, dict[str, Any]] = {
    "nominal": {},
    **{f"floor_x_{x:+.3f}": {"offset": (x, 0.0)} for x in (0.0, 0.12, -0.06, -0.1)},
    **{f"tilt_{a:.2f}": {"tilt": a} for a in (1.2, 1.3, 1.45, 1.6)},
    "early_2.0": {"early": 2.0},
    "early_2.0_x_-0.15": {"early": 2.0, "start_x": -0.15},
    "early_2.0_x_-0.20": {"early": 2.0, "start_x": -0.2},
    "too_fast": _FAST_TIP,
    "too_fast_slower": {**_FAST_TIP, "t_tilt": 0.25, "t_hold": 0.15, "t_return": 0.3},
    "hard_tip_from_high": {
        "t_tilt": 0.15,
        "tilt": 2.8,
        "clearance": 0.24,
        "tilt_points": 1,
    },
    "level": {"tilt": 0.0},
}


def bench_pour(
    scenario_file: str,
    seed: int = 0,
    pours: dict[str, dict[str, Any]] | None = None,
    progress: bool = True,
) -> dict:
    """Each pour of ``pours`` (default :data:`POUR_SWEEP`) into the container of
    ``scenario_file``, from the same container pose (``seed``): per pour ``fill``
    (at the end), ``most``, ``in_ladle``, ``moved_cm`` and ``realtime_factor``, or
    ``error`` for a pour whose start is out of the arm's reach (no IK solution)."""
    scenario = LoadScenario(filename=scenario_file)
    containers = [o for o in scenario.objects if o.kind == "container"]
    if not containers or not scenario.pieces.model_instance:
        raise ValueError(
            f"bench pour: {scenario_file} has no container object and pieces "
            "(e.g. diagrams/bowl.scenario.yaml)"
        )
    name = containers[0].name
    geometry = ContainerGeometryOf(name)
    runner = EpisodeRunner(scenario, include_cameras=False, record_period=None)
    plant = GetPlant(runner.station)
    out: dict[str, Any] = {"scenario": scenario_file, "object": name, "pours": {}}
    pours = POUR_SWEEP if pours is None else pours
    for label, knobs in tqdm(pours.items(), desc="pours", disable=not progress):
        params = dc.replace(PourPathParams(), **knobs)
        X_WO = runner.Reset(np.random.default_rng(seed))
        times, poses, _ = pour_path(geometry, params).as_tuple()
        try:
            result = runner.Run(times, to_world(X_WO[name], poses), X_WO=X_WO)
        except RuntimeError as e:  # out of the arm's reach
            out["pours"][label] = {"error": str(e).splitlines()[0]}
            continue
        context = plant.GetMyContextFromRoot(runner.simulator.get_context())
        out["pours"][label] = {
            "fill": round(result.final_opening[name], 3),
            "most": round(float(np.max(result.openings[name])), 3),
            "in_ladle": round(fraction_in_cup(plant, context, scenario.pieces), 3),
            "moved_cm": round(100 * result.object_displacement[name], 2),
            "realtime_factor": round(result.realtime_factor, 3),
        }
    return out
