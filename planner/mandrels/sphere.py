"""Sphere of radius R, centre (0, 0, R): it spans 0 <= z <= 2R on the z axis. Closed (no boundary)."""

from __future__ import annotations

import math

import numpy as np

from .base import Array, positive, register
from .revolution import ProfileArc, SurfaceOfRevolution

__all__ = ["Sphere"]


@register
class Sphere(SurfaceOfRevolution):
    """Sphere ``radius`` R [m]; centre (0, 0, R) so that the surface starts at z = 0."""

    kind = "sphere"

    def __init__(self, radius: float):
        self.radius = positive(radius, "radius")
        super().__init__([ProfileArc((0.0, self.radius), self.radius, -math.pi / 2, math.pi, "surface")])

    @property
    def centre(self) -> Array:
        """(3,) centre [m]."""
        return np.array([0.0, 0.0, self.radius])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "radius": self.radius}
