"""The handlers of ``lfd-drake experiment monitoring`` and ``experiment
transfer``: settings from the parsed options, the run, the tables (or the JSON)
printed. No Drake (the RL commands are in :mod:`lfd_drake.cli.rl_commands`)."""

from __future__ import annotations

import argparse
import json
import sys

from lfd_drake.cli.options import from_args
from lfd_drake.experiments.monitoring import run_monitoring
from lfd_drake.experiments.monitoring_report import format_tables
from lfd_drake.experiments.settings import (
    MonitoringRun,
    MonitoringSettings,
    TransferRun,
    TransferSettings,
)
from lfd_drake.experiments.transfer import run_transfer
from lfd_drake.experiments.transfer_report import format_transfer_tables

__all__ = ["monitoring_main", "transfer_main"]


def monitoring_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment monitoring ...``: run, then print the tables (or the
    summary JSON with ``--json``). Returns 1 if some job failed, 2 if OUT is in use
    by another run, else 0 (bad arguments raise ``ValueError``)."""
    settings = from_args(MonitoringSettings, args)
    run = from_args(MonitoringRun, args)
    try:
        summary = run_monitoring(settings, run, progress=not (args.quiet or args.json))
    except RuntimeError as e:  # OUT locked by another run
        print(f"lfd-drake experiment monitoring: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_tables(summary), end="")
        info = summary["run"]
        print(
            f"\n{info['computed']} computed, {info['skipped']} reused, "
            f"{info['failed']} failed; results in {run.out}"
        )
    for e in summary["run"]["errors"]:
        print(
            f"error: {e['task']} / {e['method']} / seed {e['seed']}: {e['error']}",
            file=sys.stderr,
        )
    return 1 if summary["run"]["failed"] else 0


def transfer_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment transfer ...``: run, then print the tables (or the
    summaries as JSON with ``--json``). Returns 1 if some job failed, 2 if OUT is in
    use by another run or the setting cannot run here, else 0."""
    settings = from_args(TransferSettings, args)
    run = from_args(TransferRun, args)
    try:
        summaries = run_transfer(settings, run, progress=not (args.quiet or args.json))
    except (RuntimeError, NotImplementedError) as e:  # OUT locked / domain missing
        print(f"lfd-drake experiment transfer: error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summaries, indent=2))
    else:
        for s in summaries.values():
            print(format_transfer_tables(s))
        info = next(iter(summaries.values()))["run"]
        print(
            f"{info['computed']} computed, {info['skipped']} reused, "
            f"{info['failed']} failed; results in {run.out}"
        )
    info = next(iter(summaries.values()))["run"]
    for e in info["errors"]:
        print(
            f"error: {e['method']} -> {e['task']} / seed {e['seed']}: {e['error']}",
            file=sys.stderr,
        )
    return 1 if info["failed"] else 0
