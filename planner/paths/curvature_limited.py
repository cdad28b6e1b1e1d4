"""Curvature-limited courses (thesis section 6.4.1 B): |kappa_g| <= 1 / R_min everywhere.

The course starts as a constant-angle path (a helix on a cylindrical branch, a geodesic there), built by
the Fig. 6.4 step. As soon as the geodesic curvature at the current point would exceed the limit, every
following point is chosen by optimisation: the step direction is the incoming chord rotated by an angle
delta about the normal (the Fig. 6.4 step with a variable angle), and delta is found by a golden-section
search over the range of angles whose geodesic curvature is acceptable, minimising one of the thesis's
three fitness functions (``option``):

1. ``"min_curvature"``: |kappa_g| (the path of minimal curvature: a discrete geodesic);
2. ``"helix"``: the angle between the step and the target direction, the helix of ``target_angle``
   (pitch = course width on the next branch, see :func:`~planner.paths.constant_angle.helix_angle`)
   about ``target_reference``;
3. ``"straight"``: the same with target angle 0 (a 0 deg straight path on the next branch).

Minimising the angle to the target inside the admissible range turns at the largest allowed curvature
until the target is reached, which is the thesis's "difference between the minimal allowed curvature
radius and the obtained radius is minimised". Once the target angle is reached, the course follows the
target constant-angle field again while that satisfies the limit. The curvature constrained is the one
the :class:`~planner.paths.course.Course` reports (same estimator on the same points), with a safety
factor, so the limit is met on every sample, not only on average.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PathError
from ..mandrels.base import Mandrel, ReferenceField
from ._march import (
    DegenerateReference,
    Field,
    Point6,
    Vec,
    angle_field,
    boundary_fraction,
    euler_step,
    rk4_step,
    surface_start,
)
from .constant_angle import _check_length, _check_step, as_reference
from .course import Course, point_curvature

__all__ = ["MIN_STEERING_RADIUS", "OPTIONS", "curvature_limited", "golden_section"]

OPTIONS = ("min_curvature", "helix", "straight")
MIN_STEERING_RADIUS = 0.635
"""Minimum steering radius [m] for 3.175 mm tows (section 6.4.1 B)."""

_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # 0.618...

_Step = tuple[Point6, Vec | None, Vec]  # a march step's result; the steering step has no field value


def golden_section(f: Callable[[float], float], a: float, b: float, tol: float, max_iter: int = 200) -> float:
    """Minimiser of a unimodal ``f`` on [a, b] by golden-section search (interval shrinks by 0.618)."""
    c = b - _INV_PHI * (b - a)
    d = a + _INV_PHI * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(max_iter):
        if abs(b - a) <= tol:
            break
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _INV_PHI * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _INV_PHI * (b - a)
            fd = f(d)
    return c if fc <= fd else d


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def curvature_limited(mandrel: Mandrel, start: ArrayLike, angle: float,
                      reference: ReferenceField | ArrayLike | None = None, length: float | None = None, *,
                      min_radius: float = MIN_STEERING_RADIUS, option: str = "min_curvature",
                      target_reference: ReferenceField | ArrayLike | None = None,
                      target_angle: float | None = None, step: float = 1e-3, safety: float = 0.98,
                      name: str = "") -> Course:
    """Course starting at placement ``angle`` [rad] to ``reference`` whose |kappa_g| never exceeds
    ``1 / min_radius`` [1/m] (see the module docstring for ``option``, ``target_*``).

    ``meta`` records ``s_steer`` (arclength where steering began, or None), ``stop`` and the option.
    Raises :class:`PathError` for bad input (unknown option, min_radius <= 0, helix without target).
    """
    h = _check_step(step)
    L = _check_length(length)
    if option not in OPTIONS:
        raise PathError(f"option: must be one of {OPTIONS}, got {option!r}")
    if not (np.isfinite(min_radius) and min_radius > 0):
        raise PathError(f"min_radius: must be > 0 [m], got {min_radius!r}")
    if not (0 < safety <= 1):
        raise PathError(f"safety: must be in (0, 1], got {safety!r}")
    if option == "straight":
        target_angle = 0.0 if target_angle is None else float(target_angle)
    if option == "helix" and target_angle is None:
        raise PathError(
            "target_angle: needed for option 'helix' (e.g. helix_angle(branch_radius, course_width))"
        )
    p0, n0 = surface_start(mandrel, start)
    ref = as_reference(mandrel, reference, p0)
    tref = as_reference(mandrel, target_reference, p0) if target_reference is not None else ref
    kmax = 1.0 / float(min_radius)
    kcap = safety * kmax
    kern = mandrel.kernel()
    proj, margin = kern.project, kern.margin
    order4 = mandrel.smooth
    stepper = rk4_step if order4 else euler_step
    follow = angle_field(proj, ref.at, float(angle))
    target = angle_field(proj, tref.at, float(target_angle)) if target_angle is not None else None
    try:
        follow(*p0)
    except DegenerateReference:
        raise PathError(f"reference: parallel to the surface normal at the start {p0.tolist()}") from None

    P: list[tuple] = [tuple(p0)]
    N: list[tuple] = [tuple(n0)]
    mode = "follow"
    s_steer: float | None = None
    reason = "length"
    s = 0.0
    nmax = int(math.ceil(L / h)) + 2

    def kappa(q: Sequence[float]) -> float:
        return point_curvature(P[-2], P[-1], q, N[-1])[0]

    for _ in range(nmax):
        hh = min(h, L - s)
        if hh <= 1e-12:
            break
        x, y, z = P[-1]
        q: Point6 | None = None
        step_fn: Callable[[float], _Step] | None = None
        if mode in ("follow", "target"):
            fld = follow if mode == "follow" else target
            assert fld is not None  # "target" is entered only with a target field
            try:
                q, _, raw = stepper(proj, fld, x, y, z, hh)
                # a step that leaves the domain ends the course (no steering on the last, short step)
                ok = len(P) < 2 or margin(raw[0], raw[1], raw[2]) < 0.0 or abs(kappa(q)) <= kcap
            except DegenerateReference:
                ok = False
            if ok:

                def follow_step(
                    l: float, fld: Field = fld, x: float = x, y: float = y, z: float = z
                ) -> _Step:
                    return stepper(proj, fld, x, y, z, l)

                step_fn = follow_step
            else:
                if len(P) < 2:
                    reason = "degenerate_reference"
                    break
                if s_steer is None:
                    s_steer = s
                mode = "steer"
        if mode == "steer":
            nx, ny, nz = N[-1]
            cx, cy, cz = x - P[-2][0], y - P[-2][1], z - P[-2][2]
            cn = cx * nx + cy * ny + cz * nz
            a = (cx - cn * nx, cy - cn * ny, cz - cn * nz)
            na = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
            a = (a[0] / na, a[1] / na, a[2] / na)

            bx, by, bz = ny * a[2] - nz * a[1], nz * a[0] - nx * a[2], nx * a[1] - ny * a[0]  # n x a

            def cand(d: float, l: float = hh):
                """The Fig. 6.4 step with angle d from the incoming chord: translate, project."""
                c, s_ = math.cos(d), math.sin(d)
                raw = (
                    x + l * (c * a[0] + s_ * bx),
                    y + l * (c * a[1] + s_ * by),
                    z + l * (c * a[2] + s_ * bz),
                )
                return proj(*raw), None, raw

            k0 = kappa(cand(0.0)[0])
            eps = kcap * hh
            k1 = kappa(cand(eps)[0])
            slope = (k1 - k0) / eps
            if not slope > 0:  # pragma: no cover - the chord turns with delta
                raise PathError(f"curvature_limited: cannot steer at s = {s:.4f} m")
            d_geo = -k0 / slope
            half = 0.995 * kcap / slope  # kappa is linear in delta to ~1e-4 over this range
            lo, hi = d_geo - half, d_geo + half
            if option == "min_curvature":

                def fit(d: float) -> float:
                    return abs(kappa(cand(d)[0]))

                d_best = golden_section(fit, lo, hi, tol=1e-3 * (hi - lo))
            else:
                ax, ay, az = tref.at(x, y, z)
                dn = ax * nx + ay * ny + az * nz
                tx, ty, tz = ax - dn * nx, ay - dn * ny, az - dn * nz

                def fit(d: float) -> float:
                    qq = cand(d)[0]
                    vx, vy, vz = qq[0] - x, qq[1] - y, qq[2] - z
                    cr = (ty * vz - tz * vy) * nx + (tz * vx - tx * vz) * ny + (tx * vy - ty * vx) * nz
                    th = math.atan2(cr, tx * vx + ty * vy + tz * vz)
                    return abs(_wrap(th - target_angle))  # type: ignore[operator]

                # the fitness is unimodal; when the target angle is out of reach the optimum is at an end
                # of the admissible range (turn as hard as allowed), otherwise golden-section search
                e_lo, e_hi = fit(lo), fit(hi)
                e_in = fit(lo + 1e-6 * (hi - lo))
                if e_in > e_lo:
                    d_best = lo
                elif fit(hi - 1e-6 * (hi - lo)) > e_hi:
                    d_best = hi
                else:
                    d_best = golden_section(fit, lo, hi, tol=1e-3 * (hi - lo))
            q, _, raw = cand(d_best)
            for _ in range(60):
                if abs(kappa(q)) <= kcap:
                    break
                d_best = 0.5 * (d_best + d_geo)
                q, _, raw = cand(d_best)

            def steer_step(l: float, d: float = d_best) -> _Step:
                return cand(d, l)

            step_fn = steer_step
            if target is not None and fit(d_best) < 1e-6:
                mode = "target"
        assert q is not None and step_fn is not None  # set by the field step or by steering
        m = margin(raw[0], raw[1], raw[2])
        if m < 0.0:
            lam = boundary_fraction(margin, lambda l: step_fn(l * hh), margin(x, y, z))
            if lam * hh > 1e-9:
                q = step_fn(lam * hh)[0]
                P.append(q[:3])
                N.append(q[3:])
            reason = "boundary"
            break
        s += hh
        P.append(q[:3])
        N.append(q[3:])
    Pa, Na = np.array(P), np.array(N)
    if len(Pa) < 2:
        raise PathError(f"start: the course ends immediately ({reason}) at {p0.tolist()}")
    course = Course.build(
        Pa,
        Na,
        None,
        None,
        mandrel.region(Pa),
        name=name,
        meta={
            "kind": "curvature_limited",
            "angle": float(angle),
            "option": option,
            "min_radius": float(min_radius),
            "s_steer": s_steer,
            "stop": reason,
            "step": h,
        },
    )
    # the short last step (boundary) can raise the estimate at the last points: drop them if so
    kg = np.abs(course.geodesic_curvature)
    if np.any(kg > kmax):
        bad = np.flatnonzero(kg > kmax)
        if bad[0] < len(course) - 3:  # pragma: no cover - guarded by construction
            raise PathError(f"curvature_limited: limit broken at s = {course.s[bad[0]]:.4f} m")
        course = course.segment(0, int(bad[0]) - 1) if bad[0] >= 2 else course
    return course
