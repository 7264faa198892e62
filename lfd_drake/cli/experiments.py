"""The parsers of ``lfd-drake experiment monitoring | transfer | rl | fig6-3 |
reward-ranking`` and ``lfd-drake scenario open-box | close-box``.

Each experiment's options are derived from its settings dataclasses
(:mod:`lfd_drake.experiments.settings`, :func:`lfd_drake.cli.options.add_options`);
only the options of the command line itself (``--json``, ``--quiet``, ``--quick``)
are declared here. Each command is the function that adds its options, decorated
with its name and handler (:func:`lfd_drake.cli.options.command`); its docstring is
the command's help and description. Cheap to import: the handlers are in
:mod:`lfd_drake.cli.experiment_commands`, :mod:`lfd_drake.cli.rl_commands` and
:mod:`lfd_drake.cli.dataset_commands`, imported when a command runs.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
from typing import Any

from lfd_drake.cli.options import (
    EXECUTION_TITLE,
    add_command,
    add_commands,
    add_options,
    command,
    number,
)
from lfd_drake.experiments.settings import (
    Execution,
    InitialPolicyRun,
    MonitoringRun,
    MonitoringSettings,
    ReturnStudyRun,
    RlRun,
    RlSettings,
    ScenarioRun,
    TransferRun,
    TransferSettings,
)
from lfd_drake.learning.pipeline_settings import GoalModelSettings

__all__ = ["add_experiment_commands", "add_scenario_commands"]

HANDLERS = "lfd_drake.cli.experiment_commands"
RL_HANDLERS = "lfd_drake.cli.rl_commands"
DATASET_HANDLERS = "lfd_drake.cli.dataset_commands"
#: Options added separately (in their own groups).
EXECUTION = tuple(f.name for f in dc.fields(Execution))
TRAINING = tuple(f.name for f in dc.fields(GoalModelSettings))
#: The goal-model training options (``--epochs``, ``--eval-every``, ...).
TRAINING_TITLE = "representation and goal model"


def _add_experiment_options(
    p: argparse.ArgumentParser, run: type, settings: type, json_help: str
) -> None:
    """The options of an experiment with goal-model training: its run's, the
    training options, its other settings, the execution options, and the output
    switches."""
    add_options(p, run, exclude=EXECUTION)
    add_options(p, GoalModelSettings, title=TRAINING_TITLE)
    add_options(p, settings, exclude=TRAINING)
    add_options(p, Execution, title=EXECUTION_TITLE)
    _add_output(p, json_help)


def _add_output(p: argparse.ArgumentParser, json_help: str) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help=json_help)


@command("monitoring", f"{HANDLERS}:monitoring_main")
def _monitoring(p: argparse.ArgumentParser) -> None:
    """monitoring accuracy of ours / PCA / UMAP (thesis chapter 6)

    Monitoring experiment of thesis 6.1: per task and seed, a 50/25/25 split of the
    positives, the representation fitted on the training demos, a goal HMM on their
    latents, accuracy on the test positives and as many near-misses, with the normal
    and the optimal threshold. Resumable: finished jobs in OUT/results.jsonl are
    skipped.
    """
    _add_experiment_options(p, MonitoringRun, MonitoringSettings, "print summary.json")


@command("transfer", f"{HANDLERS}:transfer_main")
def _transfer(p: argparse.ArgumentParser) -> None:
    """transfer learning between skills / objects / domains (thesis ch. 8)

    Transfer experiments of thesis chapter 8: monitoring accuracy with and without
    transfer at target data limits (the number of the target's training positives),
    per source -> target pair; counts of positive / negative / no significant effect
    per limit (Tables 8.1 / 8.2). Resumable: finished records in OUT/results.jsonl
    are skipped.
    """
    _add_experiment_options(
        p, TransferRun, TransferSettings, "print the summaries as JSON"
    )


def _add_rl_settings(p: argparse.ArgumentParser, *, exclude: tuple = ()) -> None:
    p.add_argument(
        "--quick",
        action="store_true",
        help="a small version: 3 + 3 demos, 40 epochs, 3 episodes x 5 rollouts "
        "(keyframe: 8 positives, 400 epochs; the options given still apply)",
    )
    add_options(p, RlSettings, exclude=exclude, title="run settings")


@command("rl", f"{RL_HANDLERS}:rl_main")
def _rl(p: argparse.ArgumentParser) -> None:
    """policy improvement with the learned reward (thesis chapter 7)

    Per method and run: goal model on the positives, action model from an imperfect
    teacher, PI2-ES-Cov in Drake with the learned reward; greedy success over
    episodes and monitoring accuracy during RL. Resumable.
    """
    add_options(p, RlRun, exclude=EXECUTION)
    _add_rl_settings(p)
    add_options(p, Execution, title=EXECUTION_TITLE)
    _add_output(p, "print summary.json")


@command("fig6-3", f"{DATASET_HANDLERS}:fig6_3_main")
def _fig6_3(p: argparse.ArgumentParser) -> None:
    """Figure 6.3: monitoring accuracy with different perceptual features

    Compares finished monitoring runs (`lfd-drake experiment monitoring --features
    KIND`), one per feature kind: the table and Figure 6.3.
    """
    p.add_argument(
        "runs", nargs="+", metavar="KIND=DIR", help="e.g. pcae=out/m_pcae vfh=out/m_vfh"
    )
    p.add_argument("--out", required=True)
    p.add_argument("--mode", default="keyframe", choices=("keyframe", "continuous"))


@command("reward-ranking", f"{RL_HANDLERS}:reward_ranking_main")
def _reward_ranking(p: argparse.ArgumentParser) -> None:
    """does the learned return rank successes above failures? (offline)"""
    p.add_argument("data", help="dataset directory")
    p.add_argument("task", help="e.g. box1_open_keyframe")
    p.add_argument("--method", default="ours", choices=["ours", "pca", "umap"])
    p.add_argument(
        "--train", type=number(int, min=1), default=8, help="training positives"
    )
    p.add_argument("--seeds", type=number(int, min=1), default=2)
    p.add_argument("--json", action="store_true")


@command("keyframe-returns", f"{RL_HANDLERS}:keyframe_returns_main")
def _keyframe_returns(p: argparse.ArgumentParser) -> None:
    """which keyframe return ranks outcomes? (rollouts stored once, re-scored)

    Records a fixed set of keyframe rollouts of the task (an imperfect and a
    teacher action model, with and without a rest at each keyframe) and prints the
    ROC AUC of every return variant against ground-truth success. Resumable.
    """
    add_options(p, ReturnStudyRun, exclude=EXECUTION)
    _add_rl_settings(p, exclude=("mode",))
    add_options(p, Execution, title=EXECUTION_TITLE)
    _add_output(p, "print returns.json")


@command("initial-policy", f"{RL_HANDLERS}:initial_policy_main")
def _initial_policy(p: argparse.ArgumentParser) -> None:
    """how imperfect is the RL run's initial policy? (demos, greedy, draws)

    Records the imperfect teacher's demonstrations, fits the action model and
    executes its greedy execution and draws of its initial exploration; prints
    which succeed (ground truth). The check behind the teacher's sweep ranges.
    """
    add_options(p, InitialPolicyRun, exclude=EXECUTION)
    _add_rl_settings(p)
    add_options(p, Execution, title=EXECUTION_TITLE)
    _add_output(p, "print initial_policy.json")


def add_experiment_commands(sub: Any) -> argparse.ArgumentParser:
    """``experiment monitoring | transfer | rl | fig6-3 | reward-ranking``."""
    p = sub.add_parser(
        "experiment", help="run an experiment of the thesis (monitoring, ...)"
    )
    esub = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    add_commands(
        esub,
        (
            _monitoring,
            _transfer,
            _rl,
            _fig6_3,
            _reward_ranking,
            _keyframe_returns,
            _initial_policy,
        ),
    )
    return p


def add_scenario_commands(sub: Any) -> argparse.ArgumentParser:
    """``scenario open-box | close-box`` (``scenarios/open_box.py`` ...)."""
    p = sub.add_parser(
        "scenario", help="a skill from demonstrations to RL (scenarios/*.py)"
    )
    ssub = p.add_subparsers(dest="scenario", required=True, metavar="SCENARIO")
    for skill, verb in (("open", "Open"), ("close", "Close")):
        s = add_command(
            ssub,
            f"{skill}-box",
            f"{RL_HANDLERS}:{skill}_box_main",
            help=f"{verb} the lid of box1: demos -> learned goal -> better skill",
        )
        add_options(s, ScenarioRun)
        _add_rl_settings(s, exclude=("skill",))
        s.set_defaults(out=f"out/{skill}_box")
    return p
