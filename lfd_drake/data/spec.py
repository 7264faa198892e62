"""Dataset definitions (``datasets/*.yaml``): which sets to record, how many.

Loaded with Drake's ``yaml_load_typed`` into :class:`DatasetSpec` (so this module
does not use ``from __future__ import annotations``: the loader needs real types).
What the recorder can record (its skills, its number of teacher styles) is passed in
by the caller; ``lfd-drake dataset build SPEC --out DIR`` records a definition
(:func:`lfd_drake.demos.build.BuildDataset`).
"""

import dataclasses as dc
from collections.abc import Sequence
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from lfd_drake.data.format import MODES, SKILLS
from lfd_drake.fileio import yaml_error_message
from lfd_drake.resources import diagrams_dir

__all__ = [
    "DatasetSpec",
    "ExtendsDefinition",
    "LoadDatasetSpec",
    "SetSpec",
    "default_scenario",
]


@dc.dataclass
class SetSpec:
    """One object-skill-mode set of a :class:`DatasetSpec` (``sets:`` entry)."""

    object: str = "box1"
    skill: str = "open"
    mode: str = "keyframe"
    positives: int = 4
    near_misses: int = 4
    teachers: int = 3
    #: Continuous recording rate [Hz] (ignored in keyframe mode).
    rate: float = 10.0
    #: Points of the segmented cloud stored per frame (0: none).
    cloud_points: int = 0
    #: Scenario file; empty: :func:`default_scenario`.
    scenario: str = ""


@dc.dataclass
class DatasetSpec:
    """A dataset definition file (``datasets/*.yaml``), read by
    :func:`LoadDatasetSpec`: a seed and the sets to record."""

    seed: int = 0
    sets: list[SetSpec] = dc.field(default_factory=list)


def LoadDatasetSpec(
    filename: "str | Path",
    *,
    skills: Sequence[str] = SKILLS,
    max_teachers: "int | None" = None,
) -> DatasetSpec:
    """Loads and checks a dataset definition with Drake's ``yaml_load_typed``.

    Args:
        filename: the definition file.
        skills: the skills a set may have (the recorder passes the ones it
            records, see :func:`lfd_drake.demos.build.LoadRecordableSpec`).
        max_teachers: the number of teacher styles a set may use at most (None:
            no upper bound).

    Raises ValueError naming the file and the offending field.
    """
    skills = tuple(skills)
    path = Path(filename)
    if not path.exists():
        raise FileNotFoundError(f"{path}: dataset definition not found")
    try:
        spec = yaml_load_typed(schema=DatasetSpec, filename=str(path))
    except yaml.YAMLError as e:
        raise ValueError(yaml_error_message(str(path), e)) from None
    except (RuntimeError, ValueError, TypeError, AssertionError) as e:
        raise ValueError(f"{path}: {e}") from e
    if not spec.sets:
        raise ValueError(f"{path}: 'sets' is empty")
    seen = set()
    for i, s in enumerate(spec.sets):
        where = f"{path}: sets[{i}]"
        if s.skill not in skills:
            raise ValueError(f"{where}.skill: '{s.skill}' is not one of {skills}")
        if s.teachers < 1 or (max_teachers is not None and s.teachers > max_teachers):
            bound = ">= 1" if max_teachers is None else f"in 1..{max_teachers}"
            raise ValueError(f"{where}.teachers: must be {bound}, got {s.teachers}")
        if s.mode not in MODES:
            raise ValueError(f"{where}.mode: '{s.mode}' is not one of {MODES}")
        for name in ("positives", "near_misses", "cloud_points"):
            if getattr(s, name) < 0:
                raise ValueError(f"{where}.{name}: must be >= 0")
        if not s.rate > 0:
            raise ValueError(f"{where}.rate: must be > 0, got {s.rate}")
        scenario = (
            Path(s.scenario) if s.scenario else default_scenario(s.object, s.skill)
        )
        if not scenario.exists():
            raise ValueError(f"{where}: scenario file {scenario} not found")
        key = (s.object, s.skill, s.mode)
        if key in seen:
            raise ValueError(f"{where}: set {key} appears twice")
        seen.add(key)
    return spec


def default_scenario(object_name: str, skill: str | None = None) -> Path:
    """The scenario of a set that names none:
    ``diagrams/{object}_{skill}.scenario.yaml`` where the skill has its own
    (``oct1_pour``: the lid open, the ladle held), else
    ``diagrams/{object}.scenario.yaml``."""
    if skill:
        own = diagrams_dir() / f"{object_name}_{skill}.scenario.yaml"
        if own.exists():
            return own
    return diagrams_dir() / f"{object_name}.scenario.yaml"


def ExtendsDefinition(stored: DatasetSpec, spec: DatasetSpec) -> bool:
    """Whether ``spec`` keeps every set of ``stored`` as it is (same seed) and
    only adds sets: then recording ``spec`` into ``stored``'s directory resumes
    the old sets and records the new ones, rewriting nothing."""
    new = {(s.object, s.skill, s.mode): s for s in spec.sets}
    return stored.seed == spec.seed and all(
        new.get((s.object, s.skill, s.mode)) == s for s in stored.sets
    )
