"""A camera cropped to the pixels where a world box appears: the same sensor, fewer
pixels rendered.

A crop of a pinhole camera is a pinhole camera: the same focal lengths, the image
``width x height`` of the window and the principal point shifted by the window's
corner. Rendered with those intrinsics, the window's pixels are the full image's
(labels exactly, depth within the depth buffer's precision: at most tens of
micrometres, at a few pixels); what is not rendered is what lies outside the
window. :func:`CameraWindow` finds the window of a
world box (the scenario's ``perception_region``), :func:`CropCamera` makes the
cropped config. The crop is idempotent: cropping a cropped camera to the same
box returns it unchanged.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.sensors import CameraConfig

__all__ = ["CameraWindow", "CropCamera"]


def _camera_poses(config: CameraConfig) -> list[RigidTransform]:
    """X_WC of the colour and the depth camera (the sensor body B on the world)."""
    X_WB = config.X_PB.GetDeterministicValue()
    return [
        X_WB @ config.X_BC.GetDeterministicValue(),
        X_WB @ config.X_BD.GetDeterministicValue(),
    ]


def CameraWindow(
    config: CameraConfig, lower: list[float], upper: list[float], name: str = "camera"
) -> tuple[int, int, int, int]:
    """The window ``(x, y, width, height)`` [pixels] of ``config``'s image in which
    the world box ``[lower, upper]`` [m] appears, in both the colour and the depth
    camera, clipped to the image. A pixel is in the window when any part of it
    can show a point of the box.

    Raises:
        ValueError: the box is not wholly in front of the camera, or it is
            outside the image (the message names the camera ``name``).
    """
    fx, fy = config.focal_x(), config.focal_y()
    cx, cy = config.principal_point()
    pairs = zip(lower, upper, strict=True)
    corners = np.array(list(itertools.product(*pairs)), dtype=float)
    us, vs = [], []
    for X_WC in _camera_poses(config):
        p_C = X_WC.inverse().multiply(corners.T)
        if np.any(p_C[2] <= 0):
            raise ValueError(
                f"perception_region: not wholly in front of cameras.{name} "
                f"(lower {list(lower)}, upper {list(upper)})"
            )
        us += list(fx * p_C[0] / p_C[2] + cx)
        vs += list(fy * p_C[1] / p_C[2] + cy)
    # Pixel i covers [i - 0.5, i + 0.5]: a box projected into [a, b] touches
    # the pixels floor(a + 0.5) .. floor(b + 0.5).
    x0 = max(0, math.floor(min(us) + 0.5))
    x1 = min(config.width, math.floor(max(us) + 0.5) + 1)
    y0 = max(0, math.floor(min(vs) + 0.5))
    y1 = min(config.height, math.floor(max(vs) + 0.5) + 1)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(
            f"perception_region: outside the image of cameras.{name} "
            f"(lower {list(lower)}, upper {list(upper)})"
        )
    return x0, y0, x1 - x0, y1 - y0


def CropCamera(
    config: CameraConfig, lower: list[float], upper: list[float], name: str = "camera"
) -> CameraConfig:
    """A copy of ``config`` that renders only :func:`CameraWindow`'s pixels."""
    x0, y0, width, height = CameraWindow(config, lower, upper, name)
    cx, cy = config.principal_point()
    out = copy.deepcopy(config)
    out.focal = CameraConfig.FocalLength(x=config.focal_x(), y=config.focal_y())
    out.width, out.height = width, height
    out.center_x, out.center_y = float(cx - x0), float(cy - y0)
    return out
