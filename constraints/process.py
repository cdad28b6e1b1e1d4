"""AFP process limits (thesis §6.4.1 B, DESIGN.md "Process"): roller orientation, steering, lay-up speed.

The course frame ``T_mandrel_course`` at a waypoint is the task's roller pose (``Course.frames()``):
x = path tangent (fiber feed), z = -surface normal (pressing into the mandrel), y = z × x (across the path,
the roller axis). The roller frame F_t^S has the same meaning. Their relative rotation
``R = R_course^T R_roller`` is split as ZYX angles ``R = Rz(axis) Ry(lead) Rx(tilt)`` (Eq. 5-3 order):

- ``axis`` [rad]: rotation about the normal: the roller axis turned away from "across the path";
- ``lead`` [rad]: rotation about the roller axis: the pressing axis leaning forward along the feed;
- ``tilt`` [rad]: rotation about the tangent: side tilt;
- ``normal`` [rad]: the angle between the pressing axis and the surface normal, ``acos(cos(lead) cos(tilt))``.

Margins (positive = safe) with gradients over the 13 cell joints through :meth:`Cell.roller_jacobian`:
``normal_tolerance - normal``, ``axis ± axis_tolerance``, the lead and tilt ranges (tool-tilt limits).
Steering: ``|κ_g| <= 1 / R_min`` with ``R_min = 635 mm`` for 3.175 mm tows (thesis, from [156]); for other
tow widths R_min scales linearly with the tow width (200 × width; an assumption) unless given.
Lay-up speed: the roller's speed along the course tangent relative to the mandrel within
``speed_range`` (assumption). Tolerances and ranges not in the thesis are marked as assumptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError
from kinematics.transforms import as_array, check_transform, euler_zyx_from_matrix, euler_zyx_rate_matrix

from .margin import Array, Margin

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = [
    "ALIGNMENT_NAMES",
    "THESIS_MIN_STEERING_RADIUS",
    "THESIS_TOW_WIDTH",
    "Alignment",
    "ProcessLimits",
    "alignment_margins",
    "alignment_values",
    "geodesic_curvature",
    "layup_speed_margins",
    "roller_alignment",
    "steering_margins",
    "steering_radius_for_tow",
]

THESIS_TOW_WIDTH = 3.175e-3            # [m] 1/8 in tows (thesis §6.4.1 B)
THESIS_MIN_STEERING_RADIUS = 0.635     # [m] minimum turning radius for those tows (thesis §6.4.1 B)
ALIGNMENT_NAMES = (
    "normal",
    "axis_lower",
    "axis_upper",
    "lead_lower",
    "lead_upper",
    "tilt_lower",
    "tilt_upper",
)


def steering_radius_for_tow(tow_width: float) -> float:
    """Minimum steering radius [m] for a tow width [m]: 635 mm at 3.175 mm (thesis), scaled linearly
    (assumption)."""
    if not (math.isfinite(tow_width) and tow_width > 0):
        raise InvalidInputError(f"tow_width: must be > 0 [m], got {tow_width!r}")
    return THESIS_MIN_STEERING_RADIUS * tow_width / THESIS_TOW_WIDTH


def _range(v: tuple[float, float], name: str) -> tuple[float, float]:
    lo, hi = (float(a) for a in v)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InvalidInputError(f"ProcessLimits.{name}: need finite lower < upper, got {v}")
    return lo, hi


@dataclass(frozen=True)
class ProcessLimits:
    """AFP process limits.

    Attributes:
        normal_tolerance: [rad] max angle between the pressing axis and the surface normal (assumption 1°).
        axis_tolerance: [rad] max turn of the roller axis from across the path (assumption 1°).
        lead_range: [rad] tool lead about the roller axis (assumption ±5°).
        tilt_range: [rad] side tilt about the tangent (assumption ±5°).
        tow_width: [m] (thesis 3.175 mm).
        min_steering_radius: [m]; ``None`` = :func:`steering_radius_for_tow` of ``tow_width``.
        speed_range: [m/s] lay-up speed along the course (assumption 5..200 mm/s).
    """

    normal_tolerance: float = math.radians(1.0)
    axis_tolerance: float = math.radians(1.0)
    lead_range: tuple[float, float] = (-math.radians(5.0), math.radians(5.0))
    tilt_range: tuple[float, float] = (-math.radians(5.0), math.radians(5.0))
    tow_width: float = THESIS_TOW_WIDTH
    min_steering_radius: float | None = None
    speed_range: tuple[float, float] = (0.005, 0.2)

    def __post_init__(self) -> None:
        for nm in ("normal_tolerance", "axis_tolerance"):
            v = getattr(self, nm)
            if not (math.isfinite(v) and 0 < v < math.pi / 2):
                raise InvalidInputError(f"ProcessLimits.{nm}: must be in (0, pi/2) [rad], got {v!r}")
        for nm in ("lead_range", "tilt_range", "speed_range"):
            object.__setattr__(self, nm, _range(getattr(self, nm), nm))
        r = (
            steering_radius_for_tow(self.tow_width)
            if self.min_steering_radius is None
            else self.min_steering_radius
        )
        if not (math.isfinite(r) and r > 0):
            raise InvalidInputError(f"ProcessLimits.min_steering_radius: must be > 0 [m], got {r!r}")
        object.__setattr__(self, "min_steering_radius", float(r))

    @property
    def max_geodesic_curvature(self) -> float:
        """``1 / R_min`` [1/m]."""
        return 1.0 / float(self.min_steering_radius)  # type: ignore[arg-type]


class Alignment(NamedTuple):
    """Roller orientation relative to the course frame, each ``(...)`` [rad] (module docstring)."""

    normal: Array
    axis: Array
    lead: Array
    tilt: Array


def roller_alignment(T_mandrel_roller: ArrayLike, T_mandrel_course: ArrayLike) -> Alignment:
    """Alignment angles of roller poses ``(..., 4, 4)`` against course frames ``(..., 4, 4)``
    (mandrel frame)."""
    Tr = check_transform(T_mandrel_roller, "T_mandrel_roller")
    Tc = check_transform(T_mandrel_course, "T_mandrel_course")
    R = np.swapaxes(Tc[..., :3, :3], -1, -2) @ Tr[..., :3, :3]
    e = euler_zyx_from_matrix(R)
    normal = np.arctan2(np.hypot(R[..., 0, 2], R[..., 1, 2]), R[..., 2, 2])
    return Alignment(normal, e[..., 0], e[..., 1], e[..., 2])


def alignment_values(
    T_mandrel_roller: ArrayLike, T_mandrel_course: ArrayLike, limits: ProcessLimits = ProcessLimits()
) -> Array:
    """``(..., 7)`` alignment margins [rad], rows :data:`ALIGNMENT_NAMES`, without gradients (plan checks)."""
    a = roller_alignment(T_mandrel_roller, T_mandrel_course)
    t, (llo, lhi), (tlo, thi) = limits.axis_tolerance, limits.lead_range, limits.tilt_range
    return np.stack(
        [
            limits.normal_tolerance - a.normal,
            a.axis + t,
            t - a.axis,
            a.lead - llo,
            lhi - a.lead,
            a.tilt - tlo,
            thi - a.tilt,
        ],
        axis=-1,
    )


def _x(x: ArrayLike, name: str) -> Array:
    x = as_array(x, name, (N_JOINTS,))
    if x.shape != (N_JOINTS,):
        raise InvalidInputError(f"{name}: expected the 13 cell joints, shape (13,), got {x.shape}")
    return x


def alignment_margins(
    cell: Cell, x: ArrayLike, T_mandrel_course: ArrayLike, limits: ProcessLimits = ProcessLimits()
) -> Margin:
    """The 7 alignment margins [rad] (rows :data:`ALIGNMENT_NAMES`) of the cell at ``x (13,)`` against one
    course frame ``(4, 4)``. Gradients: ``d(axis, lead, tilt) = E^-1 R_course^T J_ω`` with the roller's
    angular-velocity Jacobian ``J_ω`` (mandrel frame) and the ZYX rate matrix ``E``; the normal angle's
    gradient is 0 where it is exactly 0 (the cone's apex)."""
    x = _x(x, "x")
    Tc = check_transform(T_mandrel_course, "T_mandrel_course")
    if Tc.shape != (4, 4):
        raise InvalidInputError(f"T_mandrel_course: expected one frame (4, 4), got {Tc.shape}")
    q, pose, phi = x[:6], x[6:12], float(x[12])
    Tr = cell.roller_in_mandrel(q, pose, phi)
    value = alignment_values(Tr, Tc, limits)
    R = Tc[:3, :3].T @ Tr[:3, :3]
    Jw = Tc[:3, :3].T @ cell.roller_jacobian(q, pose, phi)[3:]  # (3, 13), course axes
    e = euler_zyx_from_matrix(R)
    dE = np.linalg.solve(euler_zyx_rate_matrix(np.r_[0, 0, 0, e]), Jw)  # d(axis, lead, tilt)/dx
    z = R[:, 2]
    s = math.hypot(z[0], z[1])
    dz_z = z[1] * Jw[0] - z[0] * Jw[1]  # (w x z)_z
    d_normal = -dz_z / s if s > 1e-12 else np.zeros(N_JOINTS)
    grad = np.stack([-d_normal, dE[0], -dE[0], dE[1], -dE[1], dE[2], -dE[2]])
    return Margin(value, grad, ALIGNMENT_NAMES)


def steering_margins(geodesic_curvature_: ArrayLike, limits: ProcessLimits = ProcessLimits()) -> Array:
    """``1 / R_min - |κ_g|`` [1/m] of geodesic curvatures ``(...)`` [1/m]."""
    k = as_array(geodesic_curvature_, "geodesic_curvature")
    return limits.max_geodesic_curvature - np.abs(k)


def layup_speed_margins(
    cell: Cell,
    x: ArrayLike,
    xdot: ArrayLike,
    T_mandrel_course: ArrayLike,
    limits: ProcessLimits = ProcessLimits(),
) -> Margin:
    """``speed - v_min, v_max - speed`` [m/s] of the roller's speed along the course tangent relative to the
    mandrel, at ``x (13,)`` with joint rates ``xdot (13,)``; gradient w.r.t. the 13 joint *rates*."""
    x, xdot = _x(x, "x"), _x(xdot, "xdot")
    Tc = check_transform(T_mandrel_course, "T_mandrel_course")
    if Tc.shape != (4, 4):
        raise InvalidInputError(f"T_mandrel_course: expected one frame (4, 4), got {Tc.shape}")
    g = Tc[:3, 0] @ cell.roller_jacobian(x[:6], x[6:12], float(x[12]))[:3]  # (13,)
    v = float(g @ xdot)
    lo, hi = limits.speed_range
    return Margin(np.array([v - lo, hi - v]), np.stack([g, -g]), ("speed_lower", "speed_upper"))


def geodesic_curvature(points: ArrayLike, normals: ArrayLike) -> Array:
    """Geodesic curvature ``(N,)`` [1/m] of a sampled surface curve: ``κ_g = (c' × c'') · n / |c'|³`` with
    second-order finite differences in the sample index (one-sided at the ends; any regular
    parameterisation gives the same κ_g); ``points (N, 3)`` [m],
    unit surface ``normals (N, 3)``. Positive = turning left seen from the normal's side."""
    P = as_array(points, "points", (3,))
    n = as_array(normals, "normals", (3,))
    if P.ndim != 2 or n.shape != P.shape or len(P) < 4:
        raise InvalidInputError(
            f"points, normals: need matching (N >= 4, 3) arrays, got {P.shape}, {n.shape}"
        )
    d1 = np.gradient(P, axis=0, edge_order=2)
    d2 = np.empty_like(P)
    d2[1:-1] = P[2:] - 2.0 * P[1:-1] + P[:-2]
    d2[0] = 2.0 * P[0] - 5.0 * P[1] + 4.0 * P[2] - P[3]  # one-sided, second order
    d2[-1] = 2.0 * P[-1] - 5.0 * P[-2] + 4.0 * P[-3] - P[-4]
    return np.einsum("ij,ij->i", np.cross(d1, d2), n) / np.linalg.norm(d1, axis=1) ** 3
