"""Constant-angle courses: the iterative algorithm of Fig. 6.4 (thesis section 6.4.1 A).

At the current point P_i: d = the reference direction projected on the tangent plane; t = d rotated by
the placement angle psi about the normal n; P_F = P_i + h t; P_{i+1} = projection of P_F onto the
surface along -n. On exact surfaces the same step is used as the four stages of a projected RK4 scheme
(fourth order: a helix on a cylinder keeps its angle to ~1e-10 rad at h = 1 mm); on meshes the literal
first-order step. The march stops on the domain boundary (last point on it), at ``length``, or when the
course closes on itself.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PathError
from ..mandrels.base import FixedReference, Mandrel, ReferenceField
from ._march import DegenerateReference, angle_field, march_field, surface_start, uniform_resample
from .course import Course

__all__ = ["DEFAULT_MAX_LENGTH", "as_reference", "constant_angle", "helix_angle"]

DEFAULT_MAX_LENGTH = 20.0
"""Cap [m] on a course's length when none is given."""


def as_reference(
    mandrel: Mandrel, reference: ReferenceField | ArrayLike | None, start: ArrayLike | None = None
) -> ReferenceField:
    """A :class:`ReferenceField` from a field, a fixed 3-vector, or None (the mandrel's default)."""
    if reference is None:
        return mandrel.default_reference(start)
    if isinstance(reference, ReferenceField):
        return reference
    try:
        return FixedReference(reference)
    except ValueError as exc:
        raise PathError(f"reference: {exc}") from None


def helix_angle(radius: float, pitch: float) -> float:
    """Angle [rad] from the axis of a helix of ``pitch`` [m] on a cylinder of ``radius`` [m].

    The thesis's "90 deg" ply: a helix of pitch = course width, atan(2 pi R / W), slightly below 90 deg.
    """
    if not (radius > 0 and pitch > 0):
        raise PathError(f"helix_angle: radius and pitch must be > 0, got {radius!r}, {pitch!r}")
    return math.atan2(2 * math.pi * radius, pitch)


def _check_step(step: float) -> float:
    try:
        h = float(step)
    except (TypeError, ValueError):
        raise PathError(f"step: expected a number, got {step!r}") from None
    if not (math.isfinite(h) and h > 0):
        raise PathError(f"step: must be > 0 [m], got {step!r}")
    return h


def _check_length(length: float | None) -> float:
    if length is None:
        return DEFAULT_MAX_LENGTH
    L = float(length)
    if not (math.isfinite(L) and L > 0):
        raise PathError(f"length: must be > 0 [m], got {length!r}")
    return L


def constant_angle(
    mandrel: Mandrel,
    start: ArrayLike,
    angle: float,
    reference: ReferenceField | ArrayLike | None = None,
    length: float | None = None,
    *,
    step: float = 1e-3,
    order: int | None = None,
    stop_at_boundary: bool = True,
    close_loops: bool = True,
    name: str = "",
) -> Course:
    """Course at constant placement ``angle`` psi [rad] to the ``reference`` direction (Fig. 6.4).

    Args:
        mandrel: the surface.
        start: (3,) start point on the surface [m] (within 1e-5 m).
        angle: psi [rad], measured from the reference towards n x reference (right-handed about n).
        reference: a :class:`ReferenceField`, a fixed (3,) direction, or None: the mandrel axis z
            (the branch axis on a Y-shape).
        length: maximum length [m] (default: until the boundary, at most ``DEFAULT_MAX_LENGTH``).
        step: arclength step h [m].
        order: 4 (projected RK4) or 1 (literal Fig. 6.4 step); default 4 on exact surfaces, 1 on meshes.
    Returns a :class:`Course` with ``meta["stop"]`` in {"boundary", "length", "closed",
    "degenerate_reference"}.
    """
    h = _check_step(step)
    L = _check_length(length)
    try:
        psi = float(angle)
    except (TypeError, ValueError):
        raise PathError(f"angle: expected a number [rad], got {angle!r}") from None
    if not math.isfinite(psi):
        raise PathError(f"angle: must be finite, got {angle!r}")
    p0, n0 = surface_start(mandrel, start)
    ref = as_reference(mandrel, reference, p0)
    if order is None:
        order = 4 if mandrel.smooth else 1
    if order not in (1, 4):
        raise PathError(f"order: must be 1 or 4, got {order!r}")
    kernel = mandrel.kernel()
    f = angle_field(kernel.project, ref.at, psi)
    try:
        f(*p0)
    except DegenerateReference:
        raise PathError(f"reference: parallel to the surface normal at the start {p0.tolist()}") from None
    res = march_field(
        kernel, f, p0, h, L, order=order, stop_at_boundary=stop_at_boundary, close_loops=close_loops
    )
    P = np.array(res.P)
    if len(P) < 2:
        raise PathError(f"start: the course ends immediately ({res.reason}) at {p0.tolist()}")
    S, N, T = np.array(res.S), np.array(res.N), np.array(res.T)
    last = float(np.linalg.norm(P[0] - P[-1])) if res.closed else S[-1] - S[-2]
    if abs(last - h) > 1e-9 * h and len(P) > 2 and mandrel.smooth:
        S, P, N, T = uniform_resample(mandrel, S, P, T, h, res.closed, f)
    regions = mandrel.region(P)
    return Course.build(
        P,
        N,
        T,
        S,
        regions,
        name=name,
        closed=res.closed,
        meta={"kind": "constant_angle", "angle": psi, "stop": res.reason, "step": h},
    )
