"""Save any simulation as a small trajectory file and replay it in Meshcat.

A trajectory file (``.npz``) holds the plant's generalized positions over time, the
scenario it came from (YAML text) and free-form metadata (JSON). Replaying rebuilds
the scenario's plant alone (no controller, no camera), poses it frame by frame into a
Meshcat recording (time slider), and can write Meshcat's self-contained HTML page.

Typical use::

    builder = DiagramBuilder()
    station = builder.AddSystem(MakeStation(scenario))
    logger = AddTrajectoryLogger(builder, station)
    ...simulate...
    log = TrajectoryLog.FromLogger(logger, context, scenario, {"skill": "open"})
    log.save("out/run.npz")

    lfd-drake replay out/run.npz --html out/run.html

(``lfd-drake replay --list DIR``: :func:`ListTrajectories`.)
"""

from __future__ import annotations

import base64
import dataclasses as dc
import json
import re
import zipfile
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
)
from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from lfd_drake.fileio import atomic_savez, atomic_write_bytes
from lfd_drake.sim.scenario import DumpScenario, LoadScenario, Scenario
from lfd_drake.sim.station import ConfigurePackageMap

#: Format version written into every trajectory file.
TRAJECTORY_FORMAT = 1


def AddTrajectoryLogger(
    builder: DiagramBuilder, station, period: float = 1.0 / 30.0
) -> VectorLogSink:
    """Logs the station's ``plant.state`` every ``period`` seconds."""
    logger = LogVectorOutput(station.GetOutputPort("plant.state"), builder, period)
    logger.set_name("trajectory_logger")
    return logger


@dc.dataclass
class TrajectoryLog:
    """Plant positions over time and where they came from."""

    times: np.ndarray
    positions: np.ndarray
    scenario_yaml: str
    metadata: dict = dc.field(default_factory=dict)

    @staticmethod
    def FromLogger(
        logger: VectorLogSink,
        root_context: Context,
        scenario: Scenario,
        metadata: dict | None = None,
        num_positions: int | None = None,
    ) -> TrajectoryLog:
        """Reads a logger added by :func:`AddTrajectoryLogger`."""
        log = logger.FindLog(root_context)
        data = log.data()
        nq = num_positions
        if nq is None:
            nq = _positions_of_state(scenario, data.shape[0])
        return TrajectoryLog(
            times=np.array(log.sample_times()),
            positions=np.array(data[:nq].T),
            scenario_yaml=DumpScenario(scenario),
            metadata=dict(metadata or {}),
        )

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Writes the ``.npz`` atomically; never replaces a file unless asked."""
        arrays = {
            "format": np.array(TRAJECTORY_FORMAT),
            "times": self.times,
            "positions": self.positions,
            "scenario_yaml": np.array(self.scenario_yaml),
            "metadata": np.array(json.dumps(self.metadata)),
        }
        atomic_savez(Path(path), arrays, compressed=True, overwrite=overwrite)
        return Path(path)

    @staticmethod
    def load(path: str | Path) -> TrajectoryLog:
        """Reads a trajectory file; raises ValueError naming the file when it is not
        one (not an npz archive, truncated, foreign or of another format version)
        or its trajectory is not one (times not increasing, values not finite)."""
        path = Path(path)
        if path.is_file() and not zipfile.is_zipfile(path):
            raise ValueError(
                f"{path}: not an npz archive (a trajectory file is NumPy's .npz)"
            )
        try:
            with np.load(path, allow_pickle=False) as f:
                fmt = int(f["format"])
                if fmt != TRAJECTORY_FORMAT:
                    raise ValueError(
                        f"{path}: trajectory format {fmt}, expected {TRAJECTORY_FORMAT}"
                    )
                log = TrajectoryLog(
                    times=np.array(f["times"]),
                    positions=np.array(f["positions"]),
                    scenario_yaml=str(f["scenario_yaml"]),
                    metadata=json.loads(str(f["metadata"])),
                )
        except FileNotFoundError:
            raise
        except ValueError as e:
            if str(e).startswith(str(path)):
                raise
            raise ValueError(f"{path}: not a readable trajectory file ({e})") from e
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as e:
            raise ValueError(f"{path}: not a readable trajectory file ({e})") from e
        if log.positions.ndim != 2 or log.positions.shape[0] != log.times.shape[0]:
            raise ValueError(
                f"{path}: positions {log.positions.shape} do not match "
                f"times {log.times.shape}"
            )
        if log.times.ndim != 1 or np.any(np.diff(log.times) < 0):
            raise ValueError(f"{path}: times must not decrease (they run backwards)")
        for name in ("times", "positions"):
            bad = ~np.isfinite(getattr(log, name))
            if bad.any():
                frame = int(np.argwhere(bad)[0][0])
                raise ValueError(
                    f"{path}: {name} hold non-finite values (NaN or inf), first at "
                    f"frame {frame}"
                )
        return log

    def scenario(self) -> Scenario:
        return LoadScenario(data=self.scenario_yaml)


def _positions_of_state(scenario: Scenario, num_states: int) -> int:
    plant, _ = _make_plant(scenario)
    if plant.num_multibody_states() != num_states:
        raise ValueError(
            f"logged state has {num_states} entries, the scenario's plant "
            f"{plant.num_multibody_states()}"
        )
    return plant.num_positions()


def _make_plant(scenario: Scenario, builder: DiagramBuilder | None = None):
    builder = builder or DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(
        builder, scenario.plant_config.time_step
    )
    parser = Parser(plant)
    ConfigurePackageMap(parser, scenario)
    ProcessModelDirectives(
        ModelDirectives(directives=scenario.directives), plant, parser
    )
    plant.Finalize()
    return plant, scene_graph


def ReplayInMeshcat(
    log: TrajectoryLog,
    meshcat: Meshcat,
    *,
    html_out: str | Path | None = None,
    overwrite: bool = False,
) -> Path | None:
    """Poses the log's plant frame by frame into a Meshcat recording.

    The recording is published (Meshcat's animation with a time slider). With
    ``html_out``, Meshcat's self-contained HTML page is written there too.
    """
    scenario = log.scenario()
    builder = DiagramBuilder()
    plant, scene_graph = _make_plant(scenario, builder)
    if plant.num_positions() != log.positions.shape[1]:
        raise ValueError(
            f"trajectory has {log.positions.shape[1]} positions per frame, its "
            f"scenario's plant {plant.num_positions()}"
        )
    params = MeshcatVisualizerParams(
        role=Role.kIllustration, delete_on_initialization_event=False
    )
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    vis_context = visualizer.GetMyContextFromRoot(context)
    meshcat.Delete()
    # A view of the workspace from the front-right, above the table.
    meshcat.SetCameraPose(
        camera_in_world=np.array([1.25, -1.15, 0.85]),
        target_in_world=np.array([0.45, 0.0, 0.15]),
    )
    visualizer.StartRecording(set_transforms_while_recording=False)
    for t, q in zip(log.times, log.positions, strict=True):
        context.SetTime(float(t))
        plant.SetPositions(plant_context, q)
        visualizer.ForcedPublish(vis_context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    if html_out is None:
        return None
    html = meshcat.StaticHtml()
    atomic_write_bytes(Path(html_out), html.encode(), overwrite=overwrite)
    return Path(html_out)


def ListTrajectories(directory: str | Path) -> list[str]:
    """One line per trajectory file (``*.npz``) under ``directory``, sorted: its
    path, duration and metadata (but its phases), or why it is unreadable."""
    lines = []
    for f in sorted(Path(directory).rglob("*.npz")):
        try:
            log = TrajectoryLog.load(f)
        except ValueError as e:
            lines.append(f"{f}  (unreadable: {e})")
            continue
        meta = ", ".join(f"{k}={v}" for k, v in log.metadata.items() if k != "phases")
        lines.append(f"{f}  {log.times[-1]:.1f} s  {meta}")
    return lines


def MeshcatHtmlPaths(html: str) -> set[str]:
    """The scene-tree paths (``/drake/...``) a Meshcat static HTML page sets.

    Meshcat embeds its commands as base64 msgpack ``data:`` URLs; this decodes them,
    for checking what a replay page contains without a browser.
    """
    paths: set[str] = set()
    for chunk in re.findall(
        r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html
    ):
        for m in re.findall(rb"/drake/[A-Za-z0-9_/.\-]+", base64.b64decode(chunk)):
            paths.add(m.decode())
    return paths
