"""The camera's depth error model as a Drake system (:class:`DepthNoise`), which
:func:`lfd_drake.sim.station.MakeStation` puts behind every depth camera."""

from __future__ import annotations

import zlib

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

__all__ = ["DepthNoise"]


class DepthNoise(LeafSystem):
    """Adds a Kinect-like error model to a depth image.

    .. pydrake_system::

        name: DepthNoise
        input_ports:
        - depth_image
        output_ports:
        - depth_image

    The noise is a function of the image and the seed only (the pseudo-random stream
    is keyed on a checksum of the input), so a simulation is reproducible however
    often and whenever the output is evaluated.
    """

    def __init__(self, config, width: int, height: int, seed: int) -> None:
        super().__init__()
        self._config = config
        self._seed = int(seed)
        model = AbstractValue.Make(ImageDepth32F(width, height))
        self._depth_input = self.DeclareAbstractInputPort("depth_image", model)
        self.DeclareAbstractOutputPort(
            "depth_image",
            lambda: AbstractValue.Make(ImageDepth32F(width, height)),
            self._CalcNoisy,
            prerequisites_of_calc={
                self.input_port_ticket(self._depth_input.get_index())
            },
        )

    def apply(self, clean: np.ndarray) -> np.ndarray:
        """The noisy version of a clean (H, W) depth image [m], as float32.

        In float32 throughout (the draws too): a tenth of a micrometre of
        rounding on noise of a millimetre or more, at under half the cost of
        float64."""
        c = self._config
        clean = np.ascontiguousarray(clean, dtype=np.float32)
        # SFC64: a quarter faster than numpy's default PCG64 for these draws.
        rng = np.random.Generator(np.random.SFC64([self._seed, zlib.crc32(clean)]))
        f32 = np.float32
        with np.errstate(invalid="ignore", over="ignore"):
            # clean + N(0, 1) (sigma_base + sigma_quadratic (clean - 0.4)^2).
            sigma = np.subtract(clean, f32(0.4))
            np.square(sigma, out=sigma)
            sigma *= f32(c.sigma_quadratic)
            sigma += f32(c.sigma_base)
            noisy = rng.standard_normal(clean.shape, dtype=np.float32)
            noisy *= sigma
            noisy += clean
            # No return stays as rendered (NaN, inf), then drop-outs and range.
            finite = np.isfinite(clean)
            np.copyto(noisy, clean, where=~finite)
            # Drop-outs: Binomial(n, dropout) pixels, uniformly without
            # replacement (independent Bernoulli(dropout) pixels, a few thousand
            # draws instead of one a pixel).
            n = clean.size
            k = int(rng.binomial(n, c.dropout))
            noisy.reshape(-1)[rng.choice(n, size=k, replace=False)] = np.nan
            noisy[clean < f32(c.min_range)] = np.nan
            noisy[finite & (clean > f32(c.max_range))] = np.inf
        return noisy

    def _CalcNoisy(self, context: Context, output: AbstractValue) -> None:
        clean = self._depth_input.Eval(context).data[:, :, 0]
        output.get_mutable_value().mutable_data[:, :, 0] = self.apply(clean)
