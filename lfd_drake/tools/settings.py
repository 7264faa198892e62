"""The tools' settings, each declared once as a dataclass field:
:class:`RenderSettings` (:func:`lfd_drake.tools.render.RenderCameraFigure`) and
:class:`BenchSettings` (:func:`lfd_drake.tools.bench.run_benchmark`).

As in :mod:`lfd_drake.experiments.settings`, a field with a ``help`` in its
``metadata`` is a command-line option (:func:`lfd_drake.cli.options.add_options`:
``--field-name`` or ``metadata["flag"]``, its default, type, ``choices``, ``metavar``,
``parse`` and argument ``group``). Cheap to import (no torch, no Drake): the CLI
imports it to build its parser.
"""

from __future__ import annotations

import dataclasses as dc
import math
from collections.abc import Sequence
from typing import Any

from lfd_drake.resources import scenario_file

__all__ = [
    "BENCHMARKS",
    "BenchSettings",
    "RenderSettings",
    "check_bounds",
    "scenario_path",
    "worker_counts",
]

#: What ``bench`` measures (:func:`lfd_drake.tools.bench.run_benchmark`).
BENCHMARKS: tuple[str, ...] = (
    "station",
    "perception",
    "features",
    "rollouts",
    "train",
    "pour",
)
#: Help of the ``--scenario`` options.
SCENARIO_HELP = "packaged scenario name (box1, box1_fast, ...) or a scenario file"
#: Argument group of the rollout and training benchmarks' options.
ROLLOUTS_GROUP = "rollouts / train"


def scenario_path(name: str) -> str:
    """A packaged scenario name (``box1``) or a scenario file, as a file path
    (:func:`lfd_drake.resources.scenario_file`; raises its ``ResourceError``)."""
    return str(scenario_file(name))


def worker_counts(workers: str | Sequence[int]) -> list[int]:
    """Worker counts from ``"1,2"`` (or a sequence of counts); raises
    ``ValueError`` unless they are positive integers."""
    try:
        if isinstance(workers, str):
            counts = [int(w) for w in workers.split(",") if w.strip()]
        else:
            counts = [int(w) for w in workers]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1:
        raise ValueError(f"worker counts must be positive, like 1,2; got {workers!r}")
    return counts


def check_bounds(settings: Any) -> None:
    """Raises ``ValueError`` naming the field unless every number of the
    dataclass ``settings`` that is an option is finite and within its metadata's
    bounds (``min``, default 0; ``positive``; ``max``: as the command line checks
    them, :func:`lfd_drake.cli.options.number`)."""
    for f in dc.fields(settings):
        value = getattr(settings, f.name)
        if "help" not in f.metadata or isinstance(value, bool):
            continue
        if not isinstance(value, int | float):
            continue
        low, high = f.metadata.get("min", 0), f.metadata.get("max")
        if not math.isfinite(value):
            raise ValueError(f"{f.name} must be finite, got {value}")
        if f.metadata.get("positive") and value <= 0:
            raise ValueError(f"{f.name} must be positive, got {value}")
        if low is not None and value < low:
            raise ValueError(f"{f.name} must be >= {low}, got {value}")
        if high is not None and value > high:
            raise ValueError(f"{f.name} must be <= {high}, got {value}")


def _opt(default: Any, help: str, **metadata: Any) -> Any:
    """A dataclass field that is also a command-line option."""
    return dc.field(default=default, metadata={"help": help, **metadata})


@dc.dataclass(frozen=True, kw_only=True)
class RenderSettings:
    """One camera frame of a scenario, as ``lfd-drake render`` writes it."""

    scenario: str = _opt("box1", SCENARIO_HELP, parse=scenario_path)
    data: str | None = _opt(None, "inline YAML layered over the file")
    out: str = _opt(dc.MISSING, "PNG to write")
    camera: str = _opt("camera", "camera of the scenario")
    seed: int = _opt(0, "seed of the object poses and the depth noise")
    #: Initial opening per object name (the command line's ``--opening NAME=VALUE``).
    openings: dict[str, float] = dc.field(default_factory=dict)
    segmentation: bool = _opt(
        False, "overlay the segmented object and its bounding box"
    )

    def __post_init__(self) -> None:
        check_bounds(self)


@dc.dataclass(frozen=True, kw_only=True)
class BenchSettings:
    """The options of the benchmarks (each reads those it needs)."""

    scenario: str = _opt("box1", SCENARIO_HELP, parse=scenario_path)
    seconds: float = _opt(5.0, "station: simulated seconds", positive=True)
    seed: int = _opt(0, "seed")
    views: int = _opt(16, "perception, features: views each", min=1)
    pcae: str | None = _opt(None, "perception: PCAE weights file, or task | generic")
    objects: str = _opt(
        "box1,box2",
        "perception, features: scenarios by name (diagrams/NAME.scenario.yaml), "
        "e.g. box1,box2,sqr1,oct1,drawer or the Pour containers bowl,oct1_pour",
    )
    save: str | None = _opt(
        None, "features: write the features to this .npz", metavar="FILE"
    )
    against: str | None = _opt(
        None,
        "features: compare with the features a run with --save wrote",
        metavar="FILE",
    )
    crop_cameras: bool = _opt(
        False,
        "station, features, rollouts: cameras render only the scenario's "
        "perception_region window",
    )
    #: ``None``: 1, or 0 (no pinning) for ``rollouts`` (spread over processes).
    cores: int | None = _opt(
        None, "pin to this many cores (0: no pinning; default 1, rollouts: 0)"
    )
    workers: str | Sequence[int] = _opt(
        "1,2", "rollouts: worker counts", parse=worker_counts, group=ROLLOUTS_GROUP
    )
    backend: str = _opt(
        "local",
        "rollouts: where they run",
        choices=("local", "ray"),
        group=ROLLOUTS_GROUP,
    )
    address: str | None = _opt(None, "ray: auto or HOST:PORT", group=ROLLOUTS_GROUP)
    rollouts: int = _opt(8, "rollouts per count", group=ROLLOUTS_GROUP, min=1)
    method: str = _opt("ours", "rollouts: goal model", group=ROLLOUTS_GROUP)
    data: str | None = _opt(
        None, "dataset dir (default data/standard)", group=ROLLOUTS_GROUP
    )
    #: ``None``: 3 for ``rollouts``, 20 for ``train``.
    demos: int | None = _opt(None, "3 rollouts, 20 train", group=ROLLOUTS_GROUP, min=1)
    #: ``None``: 20 for ``rollouts``, 400 for ``train``.
    epochs: int | None = _opt(None, "20 rollouts, 400 train", group=ROLLOUTS_GROUP)
    duration: float | None = _opt(
        None,
        "rollouts: DMP duration [s] (default: the demos' mean)",
        group=ROLLOUTS_GROUP,
        positive=True,
    )
    settle: float = _opt(1.5, "rollouts: settling time [s]", group=ROLLOUTS_GROUP)
    profile: str | None = _opt(
        None,
        "rollouts: also cProfile one rollout in this process, stats to FILE",
        metavar="FILE",
        group=ROLLOUTS_GROUP,
    )

    def __post_init__(self) -> None:
        check_bounds(self)
