"""Building a dataset from its definition: every set of a ``datasets/*.yaml`` recorded.

The definition format is :mod:`lfd_drake.data.spec`; this module checks a definition
against what the recorder can record (:func:`LoadRecordableSpec`), turns it into
recording jobs (:func:`JobsFromSpec`) and records them into a dataset directory
(:func:`BuildDataset`, ``lfd-drake dataset build SPEC --out DIR``), resuming what is
already there.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from lfd_drake.data.spec import DatasetSpec, ExtendsDefinition, LoadDatasetSpec
from lfd_drake.data.summary import summarize
from lfd_drake.demos.near_misses import NEAR_MISS_KINDS
from lfd_drake.demos.recorder import MakeJobs, RecordJob, RecordSet
from lfd_drake.demos.styles import TEACHER_STYLES
from lfd_drake.execution import choose_backend
from lfd_drake.fileio import atomic_write_text
from lfd_drake.sim.pour import CONTAINER_GEOMETRY
from lfd_drake.sim.scripted import DRAWER_GEOMETRY, OBJECT_GEOMETRY

__all__ = [
    "DEFINITION_FILE",
    "RECORDABLE_SKILLS",
    "BuildDataset",
    "CheckSkillObject",
    "JobsFromSpec",
    "LoadRecordableSpec",
    "SkillObjects",
]

#: The skills the recorder records (those with near-miss kinds), sorted.
RECORDABLE_SKILLS = tuple(sorted([*NEAR_MISS_KINDS, "pour"]))
#: Name of the copy of the definition kept in the dataset directory.
DEFINITION_FILE = "dataset.yaml"


def SkillObjects(skill: str) -> list[str]:
    """The objects ``skill`` can be recorded on: a container for ``pour``, a
    hinged lid or a drawer for ``open`` / ``close``."""
    if skill == "pour":
        return sorted(CONTAINER_GEOMETRY)
    return sorted([*OBJECT_GEOMETRY, *DRAWER_GEOMETRY])


def CheckSkillObject(skill: str, object_name: str, where: str) -> None:
    """Raises ValueError (prefixed by ``where``) unless ``object_name`` can be
    recorded with ``skill``."""
    known = SkillObjects(skill)
    if object_name not in known:
        what = "poured into" if skill == "pour" else f"{skill}ed"
        raise ValueError(
            f"{where}: {object_name} cannot be {what}; {skill} objects: "
            f"{', '.join(known)}"
        )


def LoadRecordableSpec(filename: str | os.PathLike[str]) -> DatasetSpec:
    """:func:`~lfd_drake.data.spec.LoadDatasetSpec` checked against the recorder:
    skills of :data:`RECORDABLE_SKILLS` on objects that have them
    (:func:`CheckSkillObject`), at most as many teachers as there are teacher
    styles. Raises ValueError naming the file and the offending field."""
    spec = LoadDatasetSpec(
        filename, skills=RECORDABLE_SKILLS, max_teachers=len(TEACHER_STYLES)
    )
    for i, s in enumerate(spec.sets):
        CheckSkillObject(s.skill, s.object, f"{filename}: sets[{i}].skill '{s.skill}'")
    return spec


def JobsFromSpec(
    spec: DatasetSpec,
    *,
    replay_dir: str | None = None,
    pcae_path: str | None = None,
) -> list[RecordJob]:
    """The recording jobs of every set of ``spec`` (see :func:`MakeJobs`)."""
    jobs: list[RecordJob] = []
    for s in spec.sets:
        jobs += MakeJobs(
            s.object,
            s.skill,
            s.mode,
            s.positives,
            s.near_misses,
            s.teachers,
            spec.seed,
            scenario_file=s.scenario or None,
            rate=s.rate,
            cloud_points=s.cloud_points,
            replay_dir=replay_dir,
            pcae_path=pcae_path,
        )
    return jobs


def BuildDataset(
    spec_file: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    replays: bool = False,
    pcae_path: str | None = None,
    overwrite: bool = False,
    workers: int = 1,
    backend: str | None = None,
    address: str | None = None,
) -> dict[str, Any]:
    """Records every set of the definition ``spec_file`` into the directory ``out``.

    The definition travels with the data (``out/dataset.yaml``); a different one is
    not mixed in (one that only adds sets is: the old sets resume, the new ones are
    recorded), unless ``overwrite`` (which also re-records existing demos).
    ``replays``: also save Meshcat replays under ``out/replays``; ``pcae_path``:
    PCAE weights (None: shipped); ``workers``, ``backend``, ``address``: as
    :func:`lfd_drake.execution.choose_backend`.

    Returns :func:`~lfd_drake.demos.recorder.RecordSet`'s counts plus ``seconds``,
    ``jobs`` (the workers), ``backend`` and per set its ``counts`` afterwards.

    Raises:
        FileExistsError: ``out`` holds another definition.
        ValueError: a bad definition or backend combination.
    """
    spec = LoadRecordableSpec(spec_file)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stored = out / DEFINITION_FILE
    text = Path(spec_file).read_text()
    if (
        stored.exists()
        and stored.read_text() != text
        and not overwrite
        and not ExtendsDefinition(LoadRecordableSpec(stored), spec)
    ):
        raise FileExistsError(
            f"{stored} holds a different dataset definition than {spec_file}; "
            "use another --out (or --overwrite to re-record)"
        )
    atomic_write_text(stored, text)
    jobs = JobsFromSpec(
        spec,
        replay_dir=str(out / "replays") if replays else None,
        pcae_path=pcae_path,
    )
    t = time.time()
    workers = int(workers)
    backend = choose_backend(backend, workers, address)
    summary: dict[str, Any] = RecordSet(
        out,
        jobs,
        n_jobs=workers,
        backend=backend,
        address=address,
        overwrite=overwrite,
    )
    summary["seconds"] = round(time.time() - t, 1)
    summary["jobs"] = workers
    summary["backend"] = backend
    summary["sets"] = [
        {"set": f"{r.object} {r.skill} {r.mode}", "counts": r.counts}
        for r in summarize(out)
    ]
    return summary
