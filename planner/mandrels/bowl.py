"""Bowl mandrel of Fig. 3.10: a curved shell (spherical cap) standing on a flat rim, with a fillet.

Geometry (mandrel frame, axis z): the flat **rim** is the annulus z = 0, R <= rho <= R + w (less the
fillet); the curved **shell** is a spherical cap of base radius R and height ``depth`` h (h = R: a
hemisphere) with its apex at (0, 0, h); a concave **fillet** of radius f joins them (f = 0: a crease).
The tow is laid on the outside (normals point up/outward), so the part laid up is a bowl with a flange;
the decomposition turns the mandrel about z. The radius R is the quantity the thesis sweeps (its
largest bowls: R = 62 mm with the platform still, 75 mm with an offset, section 3.4.2).
"""

from __future__ import annotations

import math

from ..errors import MandrelError
from .base import positive, register
from .revolution import ProfileArc, ProfileLine, SurfaceOfRevolution

__all__ = ["Bowl"]


@register
class Bowl(SurfaceOfRevolution):
    """Bowl: ``radius`` R [m], ``rim_width`` w [m], ``depth`` h [m] (default R), ``fillet`` f [m].

    Regions: ``"rim"``, ``"fillet"``, ``"shell"``. The outer rim edge rho = R + w is the domain boundary.
    """

    kind = "bowl"
    regions_all = ("rim", "fillet", "shell")

    def __init__(self, radius: float = 0.062, rim_width: float = 0.03, depth: float | None = None,
                 fillet: float = 0.008):
        R = self.radius = positive(radius, "radius")
        w = self.rim_width = positive(rim_width, "rim_width")
        h = self.depth = positive(R if depth is None else depth, "depth")
        f = self.fillet = positive(fillet, "fillet", allow_zero=True)
        if h > R * (1 + 1e-12):
            raise MandrelError(f"depth: must be <= radius ({R}) (no undercut), got {h}")
        rs = (R * R + h * h) / (2 * h)  # sphere radius of the cap
        zc = h - rs  # sphere centre height (<= 0)
        self.shell_radius = rs
        prof: list = []
        if f > 0:
            rf = math.sqrt((rs + f) ** 2 - (f - zc) ** 2)
            if rf >= R + w:
                raise MandrelError(f"rim_width: must exceed {rf - R:.6g} m for fillet {f} m, got {w}")
            tsr, tsz = rs * rf / (rs + f), zc + rs * (f - zc) / (rs + f)  # fillet-shell tangency
            prof.append(ProfileLine((R + w, 0.0), (rf, 0.0), "rim"))
            b_t = math.atan2(tsz - f, tsr - rf)
            prof.append(ProfileArc((rf, f), f, -math.pi / 2, b_t + math.pi / 2, "fillet"))
            g_t = math.atan2(tsz - zc, tsr)
        else:
            prof.append(ProfileLine((R + w, 0.0), (R, 0.0), "rim"))
            g_t = math.atan2(-zc, R)
        prof.append(ProfileArc((0.0, zc), rs, g_t, math.pi / 2 - g_t, "shell"))
        super().__init__(prof)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "radius": self.radius, "rim_width": self.rim_width, "depth": self.depth,
                "fillet": self.fillet}
