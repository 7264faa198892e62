"""The ``lfd-drake`` command line: the only code that reads command-line
arguments.

One parser root (:func:`build_parser`); every command is registered the same way
(:func:`lfd_drake.cli.options.add_command`: a parser and the handler's name,
imported when the command runs, so that ``lfd-drake --help`` imports no torch or
Drake). The commands:

- :mod:`lfd_drake.cli.commands`: ``render``, ``replay``, ``bench`` (options of
  render and bench derived from :mod:`lfd_drake.tools.settings`; handlers in
  :mod:`lfd_drake.cli.tool_commands`), ``pretrain-pcae``, ``record``, ``dataset
  summary | build | plot | features`` (handlers in
  :mod:`lfd_drake.cli.dataset_commands`);
- :mod:`lfd_drake.cli.experiments`: ``experiment monitoring | transfer | rl |
  fig6-3 | reward-ranking`` (options derived from the settings dataclasses of
  :mod:`lfd_drake.experiments.settings`) and ``scenario open-box | close-box``
  (what ``scenarios/*.py`` run).
"""

from __future__ import annotations

import argparse
import sys

from lfd_drake.cli.commands import add_data_commands, add_tool_commands
from lfd_drake.cli.experiments import add_experiment_commands, add_scenario_commands
from lfd_drake.cli.options import run_handler
from lfd_drake.execution import exit_on_sigterm
from lfd_drake.fileio import LockedError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The ``lfd-drake`` parser with every command."""
    parser = argparse.ArgumentParser(
        prog="lfd-drake",
        description="Learning from demonstration on a simulated Panda in Drake.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_tool_commands(sub)
    add_data_commands(sub)
    add_experiment_commands(sub)
    add_scenario_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``) and run the command. Returns its
    exit status; 2 for a bad input (``ValueError``, a missing or existing file, an
    output directory in use), printed as ``lfd-drake COMMAND: error: ...``."""
    args = build_parser().parse_args(argv)
    exit_on_sigterm()
    try:
        return run_handler(args)
    except (ValueError, FileNotFoundError, FileExistsError, LockedError) as e:
        print(f"{args.command_name}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
