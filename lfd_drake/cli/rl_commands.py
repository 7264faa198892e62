"""The handlers of the commands that run Drake with a learned reward: ``lfd-drake
experiment rl``, ``experiment reward-ranking`` and ``scenario open-box |
close-box`` (``scenarios/open_box.py`` / ``close_box.py``)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pydrake.geometry import StartMeshcat

from lfd_drake.cli.options import from_args
from lfd_drake.experiments.reinforcement import run_rl_panels
from lfd_drake.experiments.reinforcement_report import format_panel_tables
from lfd_drake.experiments.reward_ranking import format_ranking, reward_ranking
from lfd_drake.experiments.scenario import run_scripted_reference, run_skill_scenario
from lfd_drake.experiments.settings import (
    InitialPolicyRun,
    ReturnStudyRun,
    RlRun,
    RlSettings,
    ScenarioRun,
)
from lfd_drake.resources import scenario_file

__all__ = [
    "close_box_main",
    "format_rl_summary",
    "initial_policy_main",
    "keyframe_returns_main",
    "open_box_main",
    "reward_ranking_main",
    "rl_main",
    "rl_settings",
]


def rl_settings(args: argparse.Namespace, **overrides: Any) -> RlSettings:
    """The :class:`RlSettings` of the parsed options (``--quick``: from
    :meth:`RlSettings.quick`). ``--scenario`` is a packaged scenario name
    (``box1``) or a scenario file (:func:`lfd_drake.resources.scenario_file`;
    its ``ResourceError`` names the packaged ones)."""
    given = getattr(args, "scenario_file", "")
    if given and "scenario_file" not in overrides:
        overrides["scenario_file"] = str(scenario_file(given))
    return from_args(RlSettings.quick if args.quick else RlSettings, args, **overrides)


def format_rl_summary(summary: dict[str, Any]) -> str:
    """The printed tables of an RL experiment's summary: one per task (one, or
    one per panel of ``--objects`` / ``--skills``)."""
    panels = summary["panels"] if "panels" in summary else {summary["task"]: summary}
    tables = format_panel_tables({t: p["methods"] for t, p in panels.items()})
    return tables.rstrip("\n") + "\n"


def rl_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment rl ...``; 1 if a run failed."""
    run = from_args(RlRun, args)
    summary = run_rl_panels(
        rl_settings(args), run, progress=not (args.quiet or args.json)
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_rl_summary(summary), end="")
        print(f"results in {run.out}")
    for e in summary["errors"]:
        print(f"error: {e['method']} / seed {e['seed']}: {e['error']}", file=sys.stderr)
    return 1 if summary["errors"] else 0


def keyframe_returns_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment keyframe-returns ...``: the AUC table."""
    from lfd_drake.experiments.keyframe_returns import format_returns, run_return_study

    run = from_args(ReturnStudyRun, args)
    try:
        dwells = [float(d) for d in run.dwells.split(",") if d.strip()]
    except ValueError:
        raise ValueError(
            f"--dwells: not a comma-separated list of seconds: {run.dwells!r}"
        ) from None
    summary = run_return_study(
        rl_settings(args, mode="keyframe"),
        run.data,
        run.out,
        method=run.method,
        seed=run.seed,
        per_source=run.per_source,
        dwells=dwells,
        goal_model=run.goal_model or None,
        execution=run.execution(),
        progress=not (args.quiet or args.json),
    )
    print(
        json.dumps(summary, indent=2) if args.json else format_returns(summary), end=""
    )
    return 0


def initial_policy_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment initial-policy ...``: one printed row."""
    from lfd_drake.experiments.initial_policy import (
        check_initial_policy,
        format_initial_policy,
    )

    run = from_args(InitialPolicyRun, args)
    summary = check_initial_policy(
        rl_settings(args),
        run.data,
        run.out,
        draws=run.draws,
        sweep_to=run.sweep_to(),
        seed=run.seed,
        execution=run.execution(),
        progress=not (args.quiet or args.json),
    )
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(format_initial_policy(summary), end="")
    return 0


def reward_ranking_main(args: argparse.Namespace) -> int:
    """``lfd-drake experiment reward-ranking DATA TASK``: the AUCs per seed."""
    rows = reward_ranking(
        args.data, args.task, args.method, args.train, list(range(args.seeds))
    )
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_ranking(rows), end="")
    return 0


def _print_episodes(rec: dict[str, Any]) -> None:
    rows = [
        ("episode", "greedy success", "greedy return", "lid angle [rad]"),
        *[
            (str(i), f"{s:.2f}", f"{r:.2f}", f"{a:.2f}")
            for i, (s, r, a) in enumerate(
                zip(
                    rec["greedy_success"],
                    rec["greedy_return"],
                    rec["greedy_final_opening"],
                    strict=True,
                )
            )
        ],
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))


def _skill_scenario(args: argparse.Namespace, skill: str) -> int:
    """One run of one method of ``skill`` (or ``--scripted``), with a summary."""
    settings = rl_settings(args, skill=skill)
    run = from_args(ScenarioRun, args)
    meshcat = StartMeshcat() if run.meshcat else None
    if run.scripted:
        summary = run_scripted_reference(settings, run, meshcat)
        print(json.dumps(summary, indent=2))
        return 0 if summary["success"] else 1
    if meshcat is not None:
        print(f"live view: {meshcat.web_url()}")
    summary, rec = run_skill_scenario(settings, run, meshcat)
    _print_episodes(rec)
    acc = rec["monitoring_accuracy_during_rl"]
    print(
        f"monitoring accuracy during RL: {acc:.2f}"
        if acc is not None
        else "monitoring accuracy during RL: -"
    )
    print(
        f"replays: {len(summary['replays'])} HTML files, e.g. {summary['replays'][:1]}"
    )
    print(f"lfd-drake replay --list {Path(run.out) / 'rl'}")
    seconds = summary["timings"]["total_seconds"]
    print(f"summary: {Path(run.out) / 'summary.json'} ({seconds:.0f} s)")
    return 0


def open_box_main(args: argparse.Namespace) -> int:
    """``lfd-drake scenario open-box`` (``scenarios/open_box.py``)."""
    return _skill_scenario(args, "open")


def close_box_main(args: argparse.Namespace) -> int:
    """``lfd-drake scenario close-box`` (``scenarios/close_box.py``)."""
    return _skill_scenario(args, "close")
