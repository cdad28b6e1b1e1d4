"""Cylinder of radius R and length L about z, from z = 0 to z = L (open ends are the domain boundary)."""

from __future__ import annotations

import math

from .base import positive, register
from .revolution import ProfileLine, SurfaceOfRevolution

__all__ = ["Cylinder"]


@register
class Cylinder(SurfaceOfRevolution):
    """Cylinder ``radius`` R [m], ``length`` L [m]; axis z, 0 <= z <= L, normals pointing away from the
    axis."""

    kind = "cylinder"

    def __init__(self, radius: float, length: float):
        self.radius = positive(radius, "radius")
        self.length = positive(length, "length")
        super().__init__([ProfileLine((self.radius, 0.0), (self.radius, self.length), "surface")])

    def perimeter(self) -> float:
        """Circumference 2 pi R [m]."""
        return 2.0 * math.pi * self.radius

    def to_dict(self) -> dict:
        return {"kind": self.kind, "radius": self.radius, "length": self.length}
