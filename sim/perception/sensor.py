"""A structured-light depth sensor's errors, applied to a backend's clean depth image.

Three effects, all from one seeded random stream:

- Gaussian depth noise with ``sigma(z) = sigma0 * (z / 1 m)^2``;
- random dropout of a share ``dropout`` of the pixels (value 0: no return);
- dropout at depth edges: a pixel whose depth differs from a 4-neighbour's
  by more than ``edge_jump`` times its depth (a discontinuity, not a slope) is lost with probability ``edge_dropout`` (the projector's pattern
  breaks up there);
- a range limit: a pixel whose surface lies beyond ``max_range`` [m] reads
  +inf ("nothing within range", no noise), as a camera's out-of-range flag;
  a camera without that flag would send 0 and the space in front would stay
  unknown.

``SensorModel(sigma0=0)`` with both dropouts 0, or :meth:`SensorModel.clean`,
returns the depth unchanged. Pixels with no return in the clean image (far
background) keep their far depth: the simulated background is real space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from boxels.depth import NoiseBound
from sim.errors import SimError

__all__ = ["SensorError", "SensorModel"]


class SensorError(SimError, ValueError):
    """A sensor parameter is out of range.

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class SensorModel:
    """Depth-noise parameters.

    Attributes:
        sigma0: depth noise standard deviation at 1 m [m] (grows with depth squared).
        dropout: share of pixels lost at random, in [0, 1).
        edge_dropout: probability of losing a pixel at a depth edge, in [0, 1].
        edge_jump: relative depth step between 4-neighbours that makes an edge.
        max_range: farthest surface measured [m]; beyond it the pixel reads +inf.
    """

    sigma0: float = 0.002
    dropout: float = 0.01
    edge_dropout: float = 0.5
    edge_jump: float = 0.03
    max_range: float = 5.0

    def __post_init__(self) -> None:
        checks = (
            ("sigma0", self.sigma0, 0.0, 0.1),
            ("dropout", self.dropout, 0.0, 0.99),
            ("edge_dropout", self.edge_dropout, 0.0, 1.0),
            ("edge_jump", self.edge_jump, 1e-4, 1.0),
            ("max_range", self.max_range, 0.1, 1e3),
        )
        for name, v, lo, hi in checks:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise SensorError(f"sensor {name} must be a number in [{lo}, {hi}], got {v!r}", v)

    @classmethod
    def clean(cls) -> SensorModel:
        """A perfect sensor (no noise, no dropout)."""
        return cls(sigma0=0.0, dropout=0.0, edge_dropout=0.0)

    @classmethod
    def with_noise(cls, sigma0: float) -> SensorModel:
        """Default dropouts with depth noise ``sigma0`` [m at 1 m]; ``0`` gives the clean sensor."""
        return cls.clean() if sigma0 == 0 else cls(sigma0=sigma0)

    @property
    def is_clean(self) -> bool:
        return self.sigma0 == 0 and self.dropout == 0 and self.edge_dropout == 0

    def bound(self, k: float = 3.0) -> NoiseBound:
        """The noise bound the pipeline should assume for this sensor (``k`` sigmas)."""
        return NoiseBound(sigma0=self.sigma0, k=k)

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of a clean depth image (H, W) [m]; 0 marks dropped pixels."""
        d = np.asarray(depth, float).copy()
        d[d > self.max_range] = np.inf
        if self.is_clean:
            return d
        finite = np.isfinite(d) & (d > 0)
        if self.sigma0 > 0:
            noise = rng.standard_normal(d.shape) * self.sigma0 * np.where(finite, d, 0.0) ** 2
            d = np.where(finite, np.maximum(d + noise, 1e-3), d)
        lost = rng.random(d.shape) < self.dropout
        if self.edge_dropout > 0:
            clean = np.where(finite, np.minimum(depth, self.max_range), self.max_range)
            step = np.zeros(clean.shape)
            dy = np.abs(np.diff(clean, axis=0))
            dx = np.abs(np.diff(clean, axis=1))
            step[1:] = np.maximum(step[1:], dy)
            step[:-1] = np.maximum(step[:-1], dy)
            step[:, 1:] = np.maximum(step[:, 1:], dx)
            step[:, :-1] = np.maximum(step[:, :-1], dx)
            edge = step > self.edge_jump * clean
            lost |= edge & (rng.random(d.shape) < self.edge_dropout)
        d[lost] = 0.0
        return d
