"""The handlers of the dataset commands of ``lfd-drake``: ``record``, ``dataset
summary | verify | build | plot | features`` and ``experiment fig6-3`` (the Figure 6.3
feature comparison).

Each ``*_main`` takes the parsed arguments (declared in :mod:`lfd_drake.cli.commands`
and :mod:`lfd_drake.cli.experiments`), calls the library and prints its result (JSON,
or a table); it returns the exit status.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lfd_drake.cli.options import from_args
from lfd_drake.data.feature_comparison import compare_features, format_comparison
from lfd_drake.data.format import DatasetFileError
from lfd_drake.data.plots import plot_lid_angles
from lfd_drake.data.summary import format_summary_table, summarize
from lfd_drake.data.verify import verify_dataset
from lfd_drake.demos.build import (
    RECORDABLE_SKILLS,
    BuildDataset,
    CheckSkillObject,
    SkillObjects,
)
from lfd_drake.demos.outcome import SuccessThreshold
from lfd_drake.demos.recorder import MakeJobs, RecordSet
from lfd_drake.experiments.settings import MODES, Execution
from lfd_drake.resources import dataset_spec_file
from lfd_drake.sim.scripted import DRAWER_GEOMETRY
from lfd_drake.tools.features import compute_dataset_features

__all__ = [
    "build_main",
    "demos_kept",
    "features_main",
    "fig6_3_main",
    "plot_main",
    "record_main",
    "summary_main",
    "verify_main",
]


# --------------------------------------------------------------------------- record


def _list_option(args: argparse.Namespace, name: str, known: list[str]) -> list[str]:
    """The comma-separated values of ``--NAME``, each one of ``known`` (else a
    ``ValueError`` naming the flag and the known values)."""
    values = [v.strip() for v in getattr(args, name).split(",")]
    bad = [v for v in values if v not in known]
    if bad or not values:
        raise ValueError(
            f"--{name}: unknown {', '.join(map(repr, bad)) or 'empty value'}; "
            f"expects comma-separated of {', '.join(known)}"
        )
    return values


def demos_kept(out: str | Path) -> str:
    """The line an interrupted ``record`` / ``dataset build`` ends with: how many
    demos ``out`` holds."""
    if not Path(out).is_dir():
        return f"nothing was written to {out}"
    n = sum(r.n_positive + r.n_near_miss for r in summarize(out, errors=[]))
    return f"{n} demos kept in {out}; re-run the same command to resume"


def record_main(args: argparse.Namespace) -> int:
    """``lfd-drake record --object O[,O] --skill S[,S] --mode M[,M] ... --out DIR``:
    records every object x skill x mode set (:func:`RecordSet`), prints the counts
    as JSON; returns 1 when some demo failed. Every option is checked before
    anything is written."""
    skills = _list_option(args, "skill", list(RECORDABLE_SKILLS))
    objects_known = sorted({o for s in RECORDABLE_SKILLS for o in SkillObjects(s)})
    modes = _list_option(args, "mode", list(MODES))
    objects = _list_option(args, "object", objects_known)
    for obj in objects:
        for skill in skills:
            CheckSkillObject(skill, obj, f"--skill {skill} --object {obj}")
    jobs = []
    for obj in objects:
        for skill in skills:
            for mode in modes:
                jobs += MakeJobs(
                    obj,
                    skill,
                    mode,
                    args.positives,
                    args.near_misses,
                    args.teachers,
                    args.seed,
                    rate=args.rate,
                    cloud_points=args.cloud_points,
                    replay_dir=str(Path(args.out) / "replays")
                    if args.replays
                    else None,
                    pcae_path=args.pcae,
                )
    t = time.time()
    opts = from_args(Execution, args).execution()
    try:
        summary = RecordSet(
            args.out,
            jobs,
            n_jobs=opts["workers"],
            backend=opts["backend"],
            address=opts["address"],
            overwrite=args.overwrite,
        )
    except (KeyboardInterrupt, SystemExit) as e:
        e.add_note(demos_kept(args.out))
        raise
    summary["seconds"] = round(time.time() - t, 1)
    print(json.dumps(summary, indent=2))
    return 1 if summary["failed"] else 0


# -------------------------------------------------------------------------- dataset


def summary_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset summary DIR [--json]``.

    Prints the table (problems to stderr), or with ``--json`` one JSON object
    ``{"sets": [...], "errors": [...]}`` on stdout. Returns 1 when some file or
    demo could not be read, else 0.
    """
    errors: list[DatasetFileError] = []
    rows = summarize(args.dir, errors=errors)
    if args.json:
        doc = {
            "sets": [r.to_dict() for r in rows],
            "errors": [e.to_dict() for e in errors],
        }
        print(json.dumps(doc, indent=2))
    else:
        print(format_summary_table(rows))
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
    return 1 if errors else 0


def verify_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset verify DIR``: reads everything in DIR
    (:func:`~lfd_drake.data.verify.verify_dataset`); prints one ``error:`` line per
    damaged file or demo (stderr) and a summary line (stdout). Returns 1 on any
    damage, else 0."""
    report = verify_dataset(args.dir)
    for e in report.errors:
        print(f"error: {e}", file=sys.stderr)
    print(report.summary_line())
    return 0 if report.ok else 1


def plot_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset plot DIR --object O --skill S --mode M --out PNG``."""
    threshold = SuccessThreshold(args.skill, args.object)
    result = plot_lid_angles(
        args.dir,
        args.object,
        args.skill,
        args.mode,
        args.out,
        success_angle=threshold,
        drawer=args.object in DRAWER_GEOMETRY,
        overwrite=args.overwrite,
    )
    print(json.dumps(result, indent=2))
    return 0


def build_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset build SPEC --out DIR [--workers J] [--backend B]
    [--address A] [--replays]``: SPEC is a packaged definition (``standard``) or a
    definition file (:func:`lfd_drake.resources.dataset_spec_file`); prints the
    counts as JSON; returns 1 when some demo failed."""
    try:
        summary = BuildDataset(
            dataset_spec_file(args.spec),
            args.out,
            replays=args.replays,
            pcae_path=args.pcae,
            overwrite=args.overwrite,
            **from_args(Execution, args).execution(),
        )
    except (KeyboardInterrupt, SystemExit) as e:
        e.add_note(demos_kept(args.out))
        raise
    print(json.dumps(summary, indent=2))
    return 1 if summary["failed"] else 0


def features_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset features DIR --kinds K[,K]``: prints the summary JSON."""
    import torch

    torch.set_num_threads(1)
    summary = compute_dataset_features(
        args.dir,
        args.kinds,
        object=args.object,
        skill=args.skill,
        mode=args.mode,
        max_demos=args.max_demos,
        overwrite=args.overwrite,
        pcae_path=args.pcae,
        progress=not args.json,
    )
    print(json.dumps(summary, indent=2))
    return 0


def lid_probe_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset lid-probe DIR --set S --kinds K[,K]``: a table or JSON."""
    from lfd_drake.data.lid_probe import format_lid_probe, set_lid_probe

    result = set_lid_probe(args.dir, args.set, args.kinds, label=args.label)
    print(json.dumps(result, indent=2) if args.json else format_lid_probe(result))
    return 0


# ----------------------------------------------------------------------- Figure 6.3


def fig6_3_main(args: argparse.Namespace) -> int:
    """Figure 6.3: compares monitoring runs with different features
    (:func:`~lfd_drake.data.feature_comparison.compare_features`), prints the
    table."""
    runs = dict(r.split("=", 1) for r in args.runs)
    result = compare_features(runs, args.out, args.mode)
    print(format_comparison(result), end="")
    return 0
