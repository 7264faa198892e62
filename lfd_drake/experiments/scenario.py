"""The skill scenarios behind ``scenarios/open_box.py`` / ``close_box.py``
(``lfd-drake scenario open-box | close-box``).

- :func:`run_skill_scenario`: from nothing to an improved skill, one run of one
  method (:func:`lfd_drake.experiments.reinforcement.run_one`): positives recorded
  (or read from a dataset), the goal model trained on them, the action model fitted
  to an imperfect teacher's demonstrations, PI2-ES-Cov with the learned reward.
  Writes ``OUT/summary.json`` (greedy success per episode, monitoring accuracy
  during RL, replays, timings), ``OUT/greedy_success.png``, ``OUT/lid_angle.png``,
  ``OUT/camera.png`` and the RL state and replays under ``OUT/rl``; re-running
  resumes.
- :func:`run_scripted_reference`: the scripted reference motion through the full
  station (physics, controller, camera), no learning: a station check with its own
  summary.
"""

from __future__ import annotations

import dataclasses as dc
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import StartMeshcat

from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.outcome import LabelOutcome
from lfd_drake.experiments.common import save_figure
from lfd_drake.experiments.reinforcement import prepare_demos, run_one
from lfd_drake.experiments.reinforcement_report import (
    plot_lid_angles,
    plot_success,
    summarize,
)
from lfd_drake.experiments.settings import RlSettings, ScenarioRun
from lfd_drake.fileio import atomic_write_text
from lfd_drake.rl import start_opening
from lfd_drake.sim.replay import ReplayInMeshcat
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.tools.render import CaptureCameraImages, SaveCameraFigure

__all__ = ["camera_view", "run_scripted_reference", "run_skill_scenario"]

SUMMARY_FILE = "summary.json"


def camera_view(settings: RlSettings, seed: int, path: Path) -> Path:
    """The camera's view of the scene at the start of an execution."""
    scenario = LoadScenario(filename=settings.scenario_file)
    images = CaptureCameraImages(
        scenario,
        seed=seed,
        openings={settings.object: start_opening(settings.object, settings.skill)},
    )
    return Path(SaveCameraFigure(images, path, title=f"{settings.object} at the start"))


def _plot_scripted_lid(result: Any, obj: str, skill: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(result.opening_times, result.openings[obj])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{obj} lid angle [rad]")
    ax.set_title(f"scripted {skill}")
    ax.grid(True)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def run_scripted_reference(
    settings: RlSettings, run: ScenarioRun, meshcat: Any = None
) -> dict[str, Any]:
    """The scripted reference motion of ``settings.skill`` on ``settings.object``
    through the full station, no learning; returns the summary (also
    ``OUT/summary.json``: ``success`` by physics, a Meshcat HTML replay, the camera
    view and the lid angle plot)."""
    obj, skill = settings.object, settings.skill
    out = Path(run.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = LoadScenario(filename=settings.scenario_file)
    runner = EpisodeRunner(scenario, meshcat=meshcat, include_cameras=True)
    result = runner.RunScripted(obj, skill, rng=np.random.default_rng(run.seed))
    traj = result.trajectory.save(
        out / f"{skill}_scripted.npz", overwrite=run.overwrite
    )
    html = ReplayInMeshcat(
        result.trajectory,
        meshcat or StartMeshcat(),
        html_out=out / f"{skill}_scripted.html",
        overwrite=run.overwrite,
    )
    images = CaptureCameraImages(
        scenario, seed=run.seed, openings={obj: start_opening(obj, skill)}
    )
    png = SaveCameraFigure(images, out / "camera.png", title=f"{obj} at start")
    _plot_scripted_lid(result, obj, skill, out / "lid_angle.png")
    final = result.final_opening[obj]
    moved = result.object_displacement[obj]
    success = LabelOutcome(skill, final, moved, obj)
    summary = {
        "object": obj,
        "skill": skill,
        "policy": "scripted",
        "final_lid_angle": round(final, 4),
        "success": bool(success),
        "object_displacement_m": round(moved, 5),
        "sim_seconds": round(result.sim_seconds, 2),
        "wall_seconds": round(result.wall_seconds, 2),
        "replays": [str(html)],
        "trajectory": str(traj),
        "figures": [str(png), str(out / "lid_angle.png")],
    }
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    return summary


def _check_previous(out: Path, settings: RlSettings, run: ScenarioRun) -> None:
    """With ``overwrite``: remove OUT's earlier summary and RL state; else refuse
    (``ValueError``) an earlier summary of other settings or another seed."""
    rl_dir, summary_path = out / "rl", out / SUMMARY_FILE
    if run.overwrite:
        if rl_dir.exists():
            shutil.rmtree(rl_dir)
        summary_path.unlink(missing_ok=True)
    elif summary_path.exists():
        prev = json.loads(summary_path.read_text())
        if prev.get("settings") != dc.asdict(settings) or prev.get("seed") != run.seed:
            raise ValueError(
                f"{summary_path} is from other settings; pass --overwrite or another "
                "--out"
            )


def run_skill_scenario(
    settings: RlSettings, run: ScenarioRun, meshcat: Any = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One run of ``run.method`` at ``run.seed`` (module docstring); returns the
    summary (also ``OUT/summary.json``) and the run's record. Raises
    ``ValueError`` if OUT holds a summary of other settings (without
    ``overwrite``)."""
    out = Path(run.out)
    out.mkdir(parents=True, exist_ok=True)
    _check_previous(out, settings, run)
    t0 = time.perf_counter()
    positives, imperfect, data_info = prepare_demos(out, settings, run.data)
    rec = run_one(
        run.method,
        run.seed,
        settings,
        positives,
        imperfect,
        out / "rl",
        meshcat=meshcat,
        rollout_workers=run.rollout_workers,
    )
    per_method = summarize([rec], [run.method])
    title = f"{settings.task} ({run.method}): greedy success"
    plot_success(per_method, out / "greedy_success.png", title)
    figures = [str(out / "greedy_success.png")]
    if plot_lid_angles(rec, out / "lid_angle.png", settings.task):
        figures.append(str(out / "lid_angle.png"))
    figures.append(str(camera_view(settings, run.seed, out / "camera.png")))
    summary = {
        "object": settings.object,
        "skill": settings.skill,
        "mode": settings.mode,
        "method": run.method,
        "seed": run.seed,
        **{
            k: rec[k]
            for k in (
                "greedy_success",
                "initial_success",
                "final_success",
                "monitoring_accuracy_during_rl",
                "greedy_monitoring_accuracy",
                "greedy_return",
                "greedy_final_opening",
                "rollout_success",
                "rollout_return",
            )
        },
        "replays": [p for p in rec["replays"] if Path(p).exists()],
        "trajectories": rec["trajectories"],
        "goal_model": rec["goal_model"],
        "data": data_info,
        "figures": figures,
        "timings": {
            "demos_seconds": data_info["positives_seconds"],
            "imperfect_demos_seconds": data_info["imperfect_seconds"],
            "train_seconds": rec["train_seconds"],
            "build_seconds": rec["build_seconds"],
            "rl_seconds": rec["rl_seconds"],
            "total_seconds": time.perf_counter() - t0,
        },
        "settings": dc.asdict(settings),
    }
    atomic_write_text(out / SUMMARY_FILE, json.dumps(summary, indent=2))
    return summary, rec
