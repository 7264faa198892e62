"""The handlers of ``lfd-drake render``, ``replay`` and ``bench``: the library
call (:func:`~lfd_drake.tools.render.RenderCameraFigure`,
:func:`~lfd_drake.sim.replay.ReplayInMeshcat`,
:func:`~lfd_drake.tools.bench.run_benchmark`) with the parsed options, and what
it printed on the command line (the options are declared in
:mod:`lfd_drake.cli.commands`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

from pydrake.geometry import StartMeshcat

from lfd_drake.cli.options import from_args
from lfd_drake.sim.replay import ListTrajectories, ReplayInMeshcat, TrajectoryLog
from lfd_drake.tools.bench import run_benchmark
from lfd_drake.tools.render import RenderCameraFigure
from lfd_drake.tools.settings import BenchSettings, RenderSettings

__all__ = ["bench_main", "render_main", "replay_main"]


def render_main(args: argparse.Namespace) -> int:
    """``lfd-drake render --out PNG ...``: writes the figure, prints the depth
    pixels on each object's label."""
    settings = from_args(RenderSettings, args, openings=dict(args.opening or ()))
    result = RenderCameraFigure(settings)
    print(f"wrote {result.path}")
    for name, n in result.depth_pixels.items():
        print(f"  {name}: {n} depth pixels on its label")
    return 0


def replay_main(args: argparse.Namespace) -> int:
    """``lfd-drake replay FILE [--html OUT]`` or ``replay --list DIR``: list,
    replay live, or export HTML."""
    if args.list:
        if not Path(args.list).is_dir():
            why = "not a directory" if Path(args.list).exists() else "no such directory"
            raise FileNotFoundError(f"--list {args.list}: {why}")
        lines = ListTrajectories(args.list)
        for line in lines:
            print(line)
        if not lines:
            print(f"no trajectory files under {args.list}")
        return 0
    if not args.file:
        raise ValueError("replay: give a trajectory FILE or --list DIR")
    log = TrajectoryLog.load(args.file)
    if args.html and Path(args.html).exists() and not args.overwrite:
        raise FileExistsError(f"{args.html}: exists; pass --overwrite to replace it")
    meshcat = StartMeshcat()
    out = ReplayInMeshcat(log, meshcat, html_out=args.html, overwrite=args.overwrite)
    if out is not None:
        print(f"wrote {out}")
    print(f"replaying {args.file} at {meshcat.web_url()} (use the animation slider)")
    wait = args.wait if args.wait is not None else (0.0 if args.html else None)
    if wait is None:
        with contextlib.suppress(EOFError):
            input("press Enter to quit ")
    elif wait > 0:
        time.sleep(wait)
    return 0


def bench_main(args: argparse.Namespace) -> int:
    """``lfd-drake bench WHAT [--json]``: the figures as one JSON object, or one
    per line."""
    results = run_benchmark(args.what, from_args(BenchSettings, args))
    if args.json:
        print(json.dumps(results))
    else:
        for k, v in results.items():
            print(f"{k:34s} {v}")
    return 0
