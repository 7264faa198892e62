"""Experiments of the thesis, run from the command line as ``lfd-drake experiment ...``.

Each experiment module provides a ``register_<name>(experiment_subparsers)`` function
that adds its sub-command to the ``experiment`` sub-parser, and a Python API (e.g.
:func:`lfd_drake.experiments.monitoring.run_monitoring`). :func:`add_experiment_parser`
creates the ``experiment`` command and calls every registrar in
:data:`EXPERIMENT_REGISTRARS`; a new experiment (``experiment rl``, ``experiment
transfer``) adds its registrar there.

Importing this package (and the registrars) is cheap: the experiment modules import
torch, hmmlearn, joblib and matplotlib only when an experiment runs.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from lfd_drake.experiments.monitoring import register_monitoring
from lfd_drake.experiments.reinforcement import register_rl
from lfd_drake.experiments.transfer import register_transfer

__all__ = ["EXPERIMENT_REGISTRARS", "add_experiment_parser"]

#: Functions ``register(experiment_subparsers)``, one per experiment sub-command.
EXPERIMENT_REGISTRARS: list[Callable[[Any], argparse.ArgumentParser]] = [
    register_monitoring,
    register_rl,
    register_transfer,
]


def add_experiment_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``experiment <name> ...`` on the CLI's top-level subparsers.

    Returns the ``experiment`` parser; its sub-commands set ``func`` (called with the
    parsed arguments, returning the exit status) like the other CLI commands.
    """
    p = subparsers.add_parser(
        "experiment", help="run an experiment of the thesis (monitoring, ...)"
    )
    esub = p.add_subparsers(dest="experiment_command", required=True)
    for register in EXPERIMENT_REGISTRARS:
        register(esub)
    return p
