"""The alternative skill-agnostic features as Drake systems (thesis 6.2 and 8.3).

Next to :class:`~lfd_drake.perception.systems.PointCloudEncoder` (PCAE), one
``LeafSystem`` per feature kind:

- :class:`CloudDescriptor` (``object_cloud``, ``X_WC``, ``pose_valid`` ->
  ``features``): VFH (308) or GASD (512) of the segmented cloud
  (:mod:`lfd_drake.perception.descriptors`), VFH seen from the camera;
- :class:`RgbFeatureExtractor` (``rgb_image`` -> ``features``): ImageNet CNN
  features (1280) of the unsegmented colour image
  (:mod:`lfd_drake.perception.rgb_features`).

:func:`AddFeatureSystem` wires one behind a perception chain and the station's
camera. Like the rest of the chain, no observation gives zeros (``CloudDescriptor``);
the colour image is always "observed".
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import Context, DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.sensors import ImageRgba8U

from lfd_drake.perception.descriptors import GASD_DIM, VFH_DIM, gasd, vfh
from lfd_drake.perception.rgb_features import RgbCnnFeatures

__all__ = ["AddFeatureSystem", "CloudDescriptor", "RgbFeatureExtractor"]

_DIMS = {"vfh": VFH_DIM, "gasd": GASD_DIM}


class CloudDescriptor(LeafSystem):
    """Segmented cloud -> VFH or GASD global descriptor.

    .. pydrake_system::

        name: CloudDescriptor
        input_ports:
        - object_cloud
        - X_WC
        - pose_valid
        output_ports:
        - features

    ``kind``: ``"vfh"`` (uses ``X_WC``'s position as the viewpoint) or ``"gasd"``
    (ignores ``X_WC``). Zeros when ``pose_valid`` is 0 or the cloud has fewer than
    ``min_points`` points.
    """

    def __init__(self, kind: str = "vfh", min_points: int = 10) -> None:
        super().__init__()
        if kind not in _DIMS:
            raise ValueError(f"kind must be one of {sorted(_DIMS)}, got {kind!r}")
        self._kind = kind
        self._min_points = int(min_points)
        self._cloud_input = self.DeclareAbstractInputPort(
            "object_cloud", AbstractValue.Make(PointCloud(0, Fields(BaseField.kXYZs)))
        )
        self._camera_input = self.DeclareAbstractInputPort(
            "X_WC", AbstractValue.Make(RigidTransform())
        )
        self._valid_input = self.DeclareVectorInputPort("pose_valid", 1)
        self.DeclareVectorOutputPort("features", _DIMS[kind], self._CalcFeatures)

    def describe(self, points_W: np.ndarray, X_WC: RigidTransform) -> np.ndarray:
        """The descriptor of world points (N, 3) seen from the camera ``X_WC``."""
        if self._kind == "vfh":
            return vfh(points_W, X_WC.translation())
        return gasd(points_W)

    def _CalcFeatures(self, context: Context, output) -> None:
        points = self._cloud_input.Eval(context).xyzs().T
        if self._valid_input.Eval(context)[0] < 0.5 or len(points) < self._min_points:
            output.SetFromVector(np.zeros(_DIMS[self._kind]))
            return
        output.SetFromVector(self.describe(points, self._camera_input.Eval(context)))


class RgbFeatureExtractor(LeafSystem):
    """Colour image -> ImageNet CNN features (the unsegmented scene).

    .. pydrake_system::

        name: RgbFeatureExtractor
        input_ports:
        - rgb_image
        output_ports:
        - features

    ``extractor``: an :class:`~lfd_drake.perception.rgb_features.RgbCnnFeatures`
    (loaded from the installed weights if None).
    """

    def __init__(self, width: int, height: int, extractor=None) -> None:
        super().__init__()
        if extractor is None:
            extractor = RgbCnnFeatures()
        self._extractor = extractor
        self._image_input = self.DeclareAbstractInputPort(
            "rgb_image", AbstractValue.Make(ImageRgba8U(width, height))
        )
        self.DeclareVectorOutputPort("features", extractor.dim, self._CalcFeatures)

    def _CalcFeatures(self, context: Context, output) -> None:
        image = self._image_input.Eval(context).data
        output.SetFromVector(self._extractor.transform(np.asarray(image)))


def AddFeatureSystem(
    builder: DiagramBuilder,
    station,
    chain,
    kind: str,
    *,
    camera: str = "camera",
    prefix: str = "perception",
    rgb_extractor=None,
) -> OutputPort:
    """Adds the ``kind`` feature system behind ``chain`` (a
    :class:`~lfd_drake.perception.systems.PerceptionChain`) and returns its
    ``features`` port. ``"pcae"`` returns the chain's own encoder output; ``"rgb"``
    needs the camera's colour image (``rgb: true`` in the scenario)."""
    if kind == "pcae":
        if "features" not in chain.ports:
            raise ValueError("kind 'pcae': the perception chain has no encoder")
        return chain.ports["features"]
    if kind in _DIMS:
        system = builder.AddNamedSystem(f"{prefix}.{kind}", CloudDescriptor(kind))
        builder.Connect(
            chain.ports["object_cloud"], system.GetInputPort("object_cloud")
        )
        builder.Connect(chain.ports["pose_valid"], system.GetInputPort("pose_valid"))
        builder.Connect(
            station.GetOutputPort(f"{camera}.X_WC"), system.GetInputPort("X_WC")
        )
        return system.GetOutputPort("features")
    if kind == "rgb":
        name = f"{camera}.rgb_image"
        if not station.HasOutputPort(name):
            raise ValueError(f"kind 'rgb': the station has no {name} (set rgb: true)")
        port = station.GetOutputPort(name)
        image = port.Allocate().get_value()
        system = builder.AddNamedSystem(
            f"{prefix}.rgb",
            RgbFeatureExtractor(image.width(), image.height(), rgb_extractor),
        )
        builder.Connect(port, system.GetInputPort("rgb_image"))
        return system.GetOutputPort("features")
    raise ValueError(f"kind must be pcae, vfh, gasd or rgb; got {kind!r}")
