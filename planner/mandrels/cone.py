"""Cone (frustum) about z from radius r0 at z = 0 to radius r1 at z = L."""

from __future__ import annotations

import math

from ..errors import MandrelError
from .base import positive, register
from .revolution import ProfileLine, SurfaceOfRevolution

__all__ = ["Cone"]


@register
class Cone(SurfaceOfRevolution):
    """Cone ``radius_start`` r0 (z = 0) -> ``radius_end`` r1 (z = L) [m], ``length`` L [m].

    ``half_angle`` phi = atan((r1 - r0) / L) [rad] is the signed angle of a generator to the axis
    (> 0 when the cone widens with z). A zero radius is an apex (a pole, not a boundary).
    """

    kind = "cone"

    def __init__(self, radius_start: float, radius_end: float, length: float):
        self.radius_start = positive(radius_start, "radius_start", allow_zero=True)
        self.radius_end = positive(radius_end, "radius_end", allow_zero=True)
        self.length = positive(length, "length")
        if self.radius_start == 0.0 and self.radius_end == 0.0:
            raise MandrelError("radius_start, radius_end: at least one must be > 0")
        super().__init__([ProfileLine((self.radius_start, 0.0), (self.radius_end, self.length), "surface")])

    @property
    def half_angle(self) -> float:
        """Signed half-angle phi [rad]: angle between a generator and the axis."""
        return math.atan2(self.radius_end - self.radius_start, self.length)

    def radius_at(self, z: float) -> float:
        """Radius [m] at height ``z`` [m]."""
        return self.radius_start + (self.radius_end - self.radius_start) * z / self.length

    def to_dict(self) -> dict:
        return {"kind": self.kind, "radius_start": self.radius_start, "radius_end": self.radius_end,
                "length": self.length}
