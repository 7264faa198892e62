"""The ``lfd-drake`` command line: the only code that reads command-line
arguments.

One parser root (:func:`build_parser`); every command is registered the same way
(:func:`lfd_drake.cli.options.add_command`: a parser and the handler's name,
imported when the command runs, so that ``lfd-drake --help`` imports no torch or
Drake). The commands:

- :mod:`lfd_drake.cli.commands`: ``render``, ``replay``, ``bench`` (options of
  render and bench derived from :mod:`lfd_drake.tools.settings`; handlers in
  :mod:`lfd_drake.cli.tool_commands`), ``pretrain-pcae``, ``record``, ``dataset
  summary | build | plot | features | verify`` (handlers in
  :mod:`lfd_drake.cli.dataset_commands`);
- :mod:`lfd_drake.cli.experiments`: ``experiment monitoring | transfer | rl |
  fig6-3 | reward-ranking`` (options derived from the settings dataclasses of
  :mod:`lfd_drake.experiments.settings`) and ``scenario open-box | close-box``
  (what ``scenarios/*.py`` run).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
import typing
import zipfile
from pathlib import Path

from lfd_drake.cli.commands import add_data_commands, add_tool_commands
from lfd_drake.cli.experiments import add_experiment_commands, add_scenario_commands
from lfd_drake.cli.options import run_handler
from lfd_drake.execution import exit_on_sigterm
from lfd_drake.fileio import LockedError

__all__ = ["DEBUG_ENV", "EXPECTED", "build_parser", "main"]

#: Environment variable that, set to 1, makes every error print its traceback.
DEBUG_ENV = "LFD_DRAKE_DEBUG"
#: The exceptions that are a bad input or state, not a bug: one line, exit 2.
#: (``ScenarioError``, ``DatasetFileError`` and ``ResourceError`` are among them.)
EXPECTED: tuple[type[BaseException], ...] = (
    ValueError,
    OSError,
    LockedError,
    zipfile.BadZipFile,
)


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line ``PROG: error: ...`` (no usage
    block; ``--help`` shows it), exit status 2. Its sub-parsers are of its class."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``lfd-drake`` parser with every command."""
    parser = _Parser(
        prog="lfd-drake",
        description="Learning from demonstration on a simulated Panda in Drake.",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help=f"a traceback for every error (also {DEBUG_ENV}=1)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_tool_commands(sub)
    add_data_commands(sub)
    add_experiment_commands(sub)
    add_scenario_commands(sub)
    return parser


def _debug(args: argparse.Namespace) -> bool:
    return bool(args.debug) or os.environ.get(DEBUG_ENV, "") not in ("", "0")


def _message(args: argparse.Namespace, exc: BaseException) -> str:
    """One line: ``exc``'s message; an ``OSError``'s with its file, and a scenario
    error raised where the file is not known (building the station) prefixed with
    the command's scenario file."""
    text = str(exc)
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    # Imported by whatever raised one (not here: --help imports no Drake).
    scenario_module = sys.modules.get("lfd_drake.sim.scenario")
    scenario = getattr(args, "scenario", None) or getattr(args, "scenario_file", None)
    if (
        scenario_module is not None
        and isinstance(exc, scenario_module.ScenarioError)
        and scenario
        and not text.startswith(str(scenario))
    ):
        text = f"{scenario}: {text}"
    if hasattr(args, "overwrite"):  # the library's advice, as a flag
        text = text.replace("pass overwrite=True", "pass --overwrite")
    return " ".join(text.split()) or type(exc).__name__


def _kept(args: argparse.Namespace, exc: BaseException) -> str:
    """What an interrupted command kept: the last note a handler added to the
    exception, else what its output directory holds."""
    notes = getattr(exc, "__notes__", None)
    if notes:
        return notes[-1]
    out = getattr(args, "out", None)
    if not out or not Path(out).is_dir():
        return "nothing was written"
    return f"finished results kept in {out}; re-run the same command to resume"


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``) and run the command; returns its
    exit status.

    Every expected failure (a bad file, value, flag or state: :data:`EXPECTED`)
    is one line ``lfd-drake COMMAND: error: ...`` and exit status 2; Ctrl-C and
    SIGTERM one line saying what was kept and 130 / 143. A traceback only with
    ``--debug`` (or ``LFD_DRAKE_DEBUG=1``), or for an unexpected exception (a bug).
    """
    args = build_parser().parse_args(argv)
    exit_on_sigterm()
    debug = _debug(args)
    try:
        return run_handler(args)
    except EXPECTED as e:
        if debug:
            traceback.print_exc()
        print(f"{args.command_name}: error: {_message(args, e)}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, SystemExit) as e:
        code = 130 if isinstance(e, KeyboardInterrupt) else e.code
        if code not in (130, 128 + signal.SIGTERM):
            raise  # a handler's own exit status
        if debug:
            traceback.print_exc()
        what = "interrupted" if code == 130 else "terminated"
        print(f"{args.command_name}: {what}: {_kept(args, e)}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
