"""Dataset definitions (``datasets/*.yaml``): which sets to record, how many.

Loaded with Drake's ``yaml_load_typed`` into :class:`DatasetSpec` (so this module
does not use ``from __future__ import annotations``: the loader needs real types).
``lfd-drake dataset build SPEC --out DIR`` records them (:func:`build_main`).
"""

import dataclasses as dc
import json
import time
from pathlib import Path

from lfd_drake import DIAGRAMS_DIR
from lfd_drake.demos.recorder import MakeJobs, RecordJob, RecordSet
from lfd_drake.fileio import atomic_write_text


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
    #: Scenario file; empty: ``diagrams/{object}.scenario.yaml``.
    scenario: str = ""


@dc.dataclass
class DatasetSpec:
    """A dataset definition file (``datasets/*.yaml``), read by
    :func:`LoadDatasetSpec`: a seed and the sets to record."""

    seed: int = 0
    sets: list[SetSpec] = dc.field(default_factory=list)


def LoadDatasetSpec(filename: "str | Path") -> DatasetSpec:
    """Loads and checks a dataset definition with Drake's ``yaml_load_typed``.

    Raises ValueError naming the file and the offending field.
    """
    from pydrake.common.yaml import yaml_load_typed

    from lfd_drake.data.dataset import MODES
    from lfd_drake.demos.teachers import NEAR_MISS_KINDS, TEACHER_STYLES

    skills = tuple(sorted(NEAR_MISS_KINDS))
    path = Path(filename)
    if not path.exists():
        raise FileNotFoundError(f"{path}: dataset definition not found")
    try:
        spec = yaml_load_typed(schema=DatasetSpec, filename=str(path))
    except (RuntimeError, ValueError, TypeError, AssertionError) as e:
        raise ValueError(f"{path}: {e}") from e
    if not spec.sets:
        raise ValueError(f"{path}: 'sets' is empty")
    seen = set()
    for i, s in enumerate(spec.sets):
        where = f"{path}: sets[{i}]"
        if s.skill not in skills:
            raise ValueError(f"{where}.skill: '{s.skill}' is not one of {skills}")
        if not 1 <= s.teachers <= len(TEACHER_STYLES):
            raise ValueError(
                f"{where}.teachers: must be in 1..{len(TEACHER_STYLES)}, "
                f"got {s.teachers}"
            )
        if s.mode not in MODES:
            raise ValueError(f"{where}.mode: '{s.mode}' is not one of {MODES}")
        for name in ("positives", "near_misses", "cloud_points"):
            if getattr(s, name) < 0:
                raise ValueError(f"{where}.{name}: must be >= 0")
        if not s.rate > 0:
            raise ValueError(f"{where}.rate: must be > 0, got {s.rate}")
        scenario = Path(s.scenario) if s.scenario else _default_scenario(s.object)
        if not scenario.exists():
            raise ValueError(f"{where}: scenario file {scenario} not found")
        key = (s.object, s.skill, s.mode)
        if key in seen:
            raise ValueError(f"{where}: set {key} appears twice")
        seen.add(key)
    return spec


def _default_scenario(object_name: str) -> Path:
    return DIAGRAMS_DIR / f"{object_name}.scenario.yaml"


def ExtendsDefinition(stored: DatasetSpec, spec: DatasetSpec) -> bool:
    """Whether ``spec`` keeps every set of ``stored`` as it is (same seed) and
    only adds sets: then recording ``spec`` into ``stored``'s directory resumes
    the old sets and records the new ones, rewriting nothing."""
    new = {(s.object, s.skill, s.mode): s for s in spec.sets}
    return stored.seed == spec.seed and all(
        new.get((s.object, s.skill, s.mode)) == s for s in stored.sets
    )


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


def build_main(args) -> int:
    """``lfd-drake dataset build SPEC --out DIR [--workers J] [--backend B]
    [--address A] [--replays]``."""
    from lfd_drake.data.dataset import summarize
    from lfd_drake.execution import backend_options

    spec = LoadDatasetSpec(args.spec)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # The definition travels with the data; a different one is not mixed in
    # (one that only adds sets is: the old sets resume, the new ones are recorded).
    stored = out / "dataset.yaml"
    text = Path(args.spec).read_text()
    if (
        stored.exists()
        and stored.read_text() != text
        and not args.overwrite
        and not ExtendsDefinition(LoadDatasetSpec(stored), spec)
    ):
        raise FileExistsError(
            f"{stored} holds a different dataset definition than {args.spec}; "
            "use another --out (or --overwrite to re-record)"
        )
    atomic_write_text(stored, text)
    jobs = JobsFromSpec(
        spec,
        replay_dir=str(out / "replays") if args.replays else None,
        pcae_path=args.pcae,
    )
    t = time.time()
    opts = backend_options(args)
    summary = RecordSet(
        out,
        jobs,
        n_jobs=opts["workers"],
        backend=opts["backend"],
        address=opts["address"],
        overwrite=args.overwrite,
    )
    summary["seconds"] = round(time.time() - t, 1)
    summary["jobs"] = opts["workers"]
    summary["backend"] = opts["backend"]
    summary["sets"] = [
        {"set": f"{r.object} {r.skill} {r.mode}", "counts": r.counts}
        for r in summarize(out)
    ]
    print(json.dumps(summary, indent=2))
    return 1 if summary["failed"] else 0
