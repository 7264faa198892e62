"""What the robot sees: the camera's RGB, depth and label images side by side
(``lfd-drake render``: :func:`RenderCameraFigure`)."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from scipy import ndimage

from lfd_drake.fileio import save_figure
from lfd_drake.perception.config import (
    PoseConfigFor,
    RobotLabels,
    SegmentationConfigFor,
)
from lfd_drake.perception.systems import (
    ObjectPoseEstimator,
    ObjectSegmenter,
)
from lfd_drake.sim.scenario import LoadScenario, Scenario
from lfd_drake.sim.station import (
    CheckOpenings,
    GetPlant,
    MakeStation,
    RandomizeObjects,
    ResetRobot,
)
from lfd_drake.tools.settings import RenderSettings, scenario_path

__all__ = [
    "CaptureCameraImages",
    "RenderCameraFigure",
    "RenderResult",
    "SaveCameraFigure",
]


def CaptureCameraImages(
    scenario: Scenario,
    *,
    camera: str = "camera",
    seed: int | None = None,
    openings: dict[str, float] | None = None,
    q_arm: np.ndarray | None = None,
) -> dict:
    """Builds the station, draws the objects, and renders one frame of ``camera``.

    Returns ``rgb`` (H, W, 3) uint8 (if the camera has colour), ``depth`` (H, W)
    float32 [m] with the noise model, ``depth_clean``, ``label`` (H, W) int16 and
    ``X_WO`` per object; plus ``station`` and ``context`` for further queries.
    """
    if camera not in scenario.cameras:
        raise ValueError(
            f"camera '{camera}' is not in the scenario (cameras: "
            f"{sorted(scenario.cameras)})"
        )
    station = MakeStation(scenario)
    CheckOpenings(station, scenario, openings or {})
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    rng = np.random.default_rng(scenario.random_seed if seed is None else seed)
    X_WO = RandomizeObjects(station, context, scenario, rng, openings)
    X_WE = ResetRobot(station, context, scenario, q_arm)
    robot = scenario.robot.model_instance
    station.GetInputPort(f"{robot}.X_WE_desired").FixValue(context, X_WE)
    station.GetInputPort(f"{robot}.gripper_width_desired").FixValue(
        context, [scenario.robot.initial_gripper_width]
    )
    station.GetInputPort(f"{robot}.use_robot_state").FixValue(context, False)
    simulator.Initialize()
    # The camera's holds sample at t = 0 in the first step.
    simulator.AdvanceTo(1e-4)
    out: dict = {"X_WO": X_WO, "station": station, "context": context}
    ports = {p.get_name() for p in _output_ports(station)}
    if f"{camera}.rgb_image" in ports:
        rgba = station.GetOutputPort(f"{camera}.rgb_image").Eval(context).data
        out["rgb"] = np.array(rgba[:, :, :3])
    if f"{camera}.depth_image" in ports:
        out["depth"] = np.array(
            station.GetOutputPort(f"{camera}.depth_image").Eval(context).data[:, :, 0]
        )
        out["depth_clean"] = np.array(
            station.GetOutputPort(f"{camera}.depth_image_clean")
            .Eval(context)
            .data[:, :, 0]
        )
    if f"{camera}.label_image" in ports:
        out["label"] = np.array(
            station.GetOutputPort(f"{camera}.label_image").Eval(context).data[:, :, 0]
        )
    return out


def _output_ports(system):
    return [system.get_output_port(i) for i in range(system.num_output_ports())]


def SaveCameraFigure(images: dict, out: str | Path, title: str = "") -> Path:
    """Writes RGB | depth | label side by side as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [k for k in ("rgb", "depth", "label") if k in images]
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.6))
    axes = np.atleast_1d(axes)
    for ax, key in zip(axes, panels, strict=True):
        img = images[key]
        if key == "rgb":
            ax.imshow(img)
        elif key == "depth":
            shown = np.where(np.isfinite(img), img, np.nan)
            im = ax.imshow(shown, cmap="viridis")
            fig.colorbar(im, ax=ax, fraction=0.035, label="depth [m] (white: none)")
        else:
            labels = img.astype(int)
            im = ax.imshow(np.where(labels >= 32000, -1, labels), cmap="tab20")
        ax.set_title(key)
        ax.axis("off")
    if "segmentation" in images:
        # Depth dropout leaves pinholes in the mask; close them for display.
        seg = ndimage.binary_fill_holes(
            ndimage.binary_closing(images["segmentation"], iterations=2)
        )
        axes[0].contour(seg.astype(float), levels=[0.5], colors="magenta")
    for edge in images.get("bounding_box_uv", []):
        axes[0].plot(edge[:, 0], edge[:, 1], color="yellow", linewidth=1.5)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    save_figure(fig, out, dpi=90, tight=False)
    plt.close(fig)
    return out


def _add_segmentation(images: dict, scenario, camera: str) -> None:
    """Runs the perception chain on the captured frame; adds the object mask and
    the projected bounding box (perceived pose, known footprint, seen height)."""
    station, context = images["station"], images["context"]
    name = scenario.objects[0].name
    seg = ObjectSegmenter(
        scenario.cameras[camera],
        RobotLabels(station, scenario.robot.model_instance),
        SegmentationConfigFor(scenario, name),
    )
    X_WC = station.GetOutputPort(f"{camera}.X_WC").Eval(context)
    out = seg.segment(images["depth"], images["label"], X_WC)
    images["segmentation"] = out["mask"]
    pose_config = PoseConfigFor(scenario, name)
    X_WO, ok = ObjectPoseEstimator(pose_config).estimate(out["points"])
    images["perceived_X_WO"] = X_WO if ok else None
    if not ok or pose_config.body_depth is None:
        return
    P_O = (out["points"] - X_WO.translation()) @ X_WO.rotation().matrix()
    d, w, h = pose_config.body_depth, pose_config.body_width, float(P_O[:, 2].max())
    corners = np.array(
        [
            [sx * d / 2, sy * w / 2, sz * h]
            for sz in (0, 1)
            for sy in (-1, 1)
            for sx in (-1, 1)
        ]
    )
    p_W = corners @ X_WO.rotation().matrix().T + X_WO.translation()
    X_CW = X_WC.inverse()
    p_C = p_W @ X_CW.rotation().matrix().T + X_CW.translation()
    info = scenario.cameras[camera].MakeCameras()[1].core().intrinsics()
    uv = np.c_[
        info.focal_x() * p_C[:, 0] / p_C[:, 2] + info.center_x(),
        info.focal_y() * p_C[:, 1] / p_C[:, 2] + info.center_y(),
    ]
    edges = [(0, 1), (1, 3), (3, 2), (2, 0), (4, 5), (5, 7), (7, 6), (6, 4)]
    edges += [(0, 4), (1, 5), (2, 6), (3, 7)]
    images["bounding_box_uv"] = [uv[[a, b]] for a, b in edges]


@dc.dataclass
class RenderResult:
    """What :func:`RenderCameraFigure` wrote and saw."""

    #: The PNG written.
    path: Path
    #: :func:`CaptureCameraImages`' images (plus ``segmentation`` and
    #: ``bounding_box_uv`` when asked for).
    images: dict
    #: Per object: pixels on its label with a depth reading (none without a depth
    #: and a label image).
    depth_pixels: dict[str, int]


def RenderCameraFigure(settings: RenderSettings) -> RenderResult:
    """Renders one frame of ``settings.camera`` (:func:`CaptureCameraImages`), with
    the segmented object overlaid if asked, and writes it as a PNG
    (:func:`SaveCameraFigure`, titled with the scenario file and the seed).

    Raises:
        FileNotFoundError: no such scenario file or packaged name.
        ValueError: a bad scenario (naming file and field) or camera.
    """
    filename = scenario_path(settings.scenario)
    scenario = LoadScenario(filename=filename, data=settings.data)
    images = CaptureCameraImages(
        scenario,
        camera=settings.camera,
        seed=settings.seed,
        openings=dict(settings.openings),
    )
    if settings.segmentation:
        _add_segmentation(images, scenario, settings.camera)
    path = SaveCameraFigure(
        images, settings.out, title=f"{filename} seed {settings.seed}"
    )
    depth_pixels = {}
    if "label" in images and "depth" in images:
        plant = GetPlant(images["station"])
        for obj in scenario.objects:
            instance = plant.GetModelInstanceByName(obj.name)
            ids = [int(b) for b in plant.GetBodyIndices(instance)]
            mask = np.isin(images["label"], ids) & np.isfinite(images["depth"])
            depth_pixels[obj.name] = int(mask.sum())
    return RenderResult(path=path, images=images, depth_pixels=depth_pixels)
