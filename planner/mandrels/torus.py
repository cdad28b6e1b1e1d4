"""Torus about z: tube radius r around a circle of radius R at height z = r (it starts at z = 0)."""

from __future__ import annotations

import math

from ..errors import MandrelError
from .base import positive, register
from .revolution import ProfileArc, SurfaceOfRevolution

__all__ = ["Torus"]


@register
class Torus(SurfaceOfRevolution):
    """Torus ``major_radius`` R > ``minor_radius`` r > 0 [m]; closed (no boundary)."""

    kind = "torus"

    def __init__(self, major_radius: float, minor_radius: float):
        self.major_radius = positive(major_radius, "major_radius")
        self.minor_radius = positive(minor_radius, "minor_radius")
        if self.minor_radius >= self.major_radius:
            raise MandrelError(
                f"minor_radius: must be < major_radius ({self.major_radius}), got {self.minor_radius}")
        r = self.minor_radius
        super().__init__([ProfileArc((self.major_radius, r), r, -math.pi / 2, 2 * math.pi, "surface")])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "major_radius": self.major_radius, "minor_radius": self.minor_radius}
