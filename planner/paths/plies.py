"""Plies: a reference course and its geodesic offsets (thesis section 6.4.1), tow cut/restart.

- :func:`offset_course`: every point of a course is moved along a geodesic orthogonal to it (along its
  binormal e3) by the course width W; the moved points form the next course, which is resampled and
  extended along geodesics to the domain boundary (:func:`extend_to_boundary`);
- :func:`offset_ply`: courses offset one after another on one side, then on the other, until a new
  course would add nothing: it leaves the domain, or it reaches (within less than W) an existing
  course from behind, which is how a ply closes around a cylinder: ceil(2 pi R cos(alpha) / W)
  courses;
- tows are cut (and restarted) where a course leaves the ply's target regions and, optionally, where it
  would break the steering limit (:func:`cut_course`);
- :func:`y_shape_ply`: the thesis's multi-branch plies on the Y-shape: routes A->B, B->C, A->C, which
  give two layers on every branch; 0/45 deg constant-angle, "90 deg" as the helix of pitch W, or
  curvature-limited courses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import PathError
from ..mandrels.base import Mandrel, ReferenceField
from ._march import march_geodesic
from .constant_angle import constant_angle, helix_angle
from .course import Course
from .curvature_limited import MIN_STEERING_RADIUS, curvature_limited
from .geodesic import shoot

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from ..mandrels.yshape import YShape

__all__ = [
    "DEFAULT_ROUTES",
    "TOW_WIDTH",
    "Ply",
    "constant_angle_ply",
    "course_width",
    "cut_course",
    "extend_to_boundary",
    "offset_course",
    "offset_ply",
    "y_shape_ply",
]

TOW_WIDTH = 3.175e-3
"""Standard tow width [m] (1/8 in)."""
DEFAULT_ROUTES = (("A", "B"), ("B", "C"), ("A", "C"))


def course_width(tows: int, tow_width: float = TOW_WIDTH) -> float:
    """Course width W = tows x tow width [m]; :class:`PathError` unless tows >= 1 and tow_width > 0."""
    if int(tows) != tows or tows < 1:
        raise PathError(f"tows: must be an integer >= 1, got {tows!r}")
    if not (np.isfinite(tow_width) and tow_width > 0):
        raise PathError(f"tow_width: must be > 0 [m], got {tow_width!r}")
    return int(tows) * float(tow_width)


def _check_width(width: float) -> float:
    try:
        w = float(width)
    except (TypeError, ValueError):
        raise PathError(f"width: expected a number [m], got {width!r}") from None
    if not (math.isfinite(w) and w > 0):
        raise PathError(f"width: course width must be > 0 [m], got {width!r}")
    return w


@dataclass(frozen=True, eq=False)
class Ply:
    """A ply: its tow courses (after cuts), the course width and what it should cover."""

    name: str
    courses: tuple[Course, ...]
    width: float
    """Course width W [m]."""
    angle: float | None
    """Nominal placement angle [rad] (None for mixed)."""
    target_layers: Mapping[str, int]
    """Layers the ply should give on each region (regions absent: not targeted)."""
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "target_layers", MappingProxyType(dict(self.target_layers)))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    @property
    def n_courses(self) -> int:
        return len(self.courses)

    @property
    def total_length(self) -> float:
        """Sum of the course lengths [m]."""
        return float(sum(c.length for c in self.courses))

    def max_abs_geodesic_curvature(self) -> float:
        """max |kappa_g| over all courses [1/m]."""
        return max((c.max_abs_geodesic_curvature() for c in self.courses), default=0.0)

    def over_limit_fraction(self, limit: float = 1.0 / MIN_STEERING_RADIUS) -> float:
        """Length fraction of the whole ply where |kappa_g| > ``limit`` [1/m]."""
        tot = self.total_length
        if tot <= 0:
            return 0.0
        return float(sum(c.over_limit_fraction(limit) * c.length for c in self.courses) / tot)


# ---- single-course operations ----------------------------------------------------------------------
def offset_course(mandrel: Mandrel, course: Course, distance: float, side: int = 1,
                  step: float | None = None, min_points: int = 4) -> list[Course]:
    """Geodesic offset of ``course`` by ``distance`` [m] towards ``side`` * e3 (e3 = n x t).

    Points whose geodesic leaves the domain, and points where the offset curve folds back (offset
    larger than the radius of geodesic curvature), are dropped; the rest is split into pieces, each
    resampled at ``step`` (default: the course's). Returns the pieces in the order of the course (the
    first one is the offset of the course's start).
    """
    d = _check_width(distance)
    if side not in (1, -1):
        raise PathError(f"side: must be +1 or -1, got {side!r}")
    h = float(step or course.meta.get("step") or np.median(np.diff(course.s)))
    res = shoot(mandrel, course.points, side * course.binormals, d)
    Q = res.points
    keep = res.valid.copy()
    # folds: the offset curve must advance with the source course
    dq = np.diff(Q, axis=0)
    ldq = np.linalg.norm(dq, axis=1)
    adv = np.einsum("ij,ij->i", dq, 0.5 * (course.tangents[1:] + course.tangents[:-1]))
    ok_seg = (adv > 0.7 * ldq) & (ldq > 0.2 * np.diff(course.s))
    good = np.zeros(len(Q), dtype=bool)
    good[:-1] |= ok_seg
    good[1:] |= ok_seg
    keep &= good
    # breaks: a big jump between consecutive kept points splits the piece
    pieces: list[Course] = []
    idx = np.flatnonzero(keep)
    if len(idx) < min_points:
        return pieces
    jumps = np.linalg.norm(np.diff(Q[idx], axis=0), axis=1) > 4 * h + 2 * np.diff(course.s[idx])
    splits = np.split(idx, np.flatnonzero(jumps | (np.diff(idx) > 1)) + 1)
    for run in splits:
        if len(run) < min_points:
            continue
        P = Q[run]
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        if np.any(seg < 1e-9):
            sel = np.concatenate([[True], seg >= 1e-9])
            run, P = run[sel], P[sel]
            if len(run) < min_points:
                continue
        c = Course.build(P, res.normals[run], _chord_tangents(P), None,
                         mandrel.region(P), name=course.name, meta=dict(course.meta))
        pieces.append(c.resample(h, mandrel))
    return pieces


def _chord_tangents(P: np.ndarray) -> np.ndarray:
    T = np.empty_like(P)
    T[1:-1] = P[2:] - P[:-2]
    T[0], T[-1] = P[1] - P[0], P[-1] - P[-2]
    return T


def extend_to_boundary(mandrel: Mandrel, course: Course, max_extension: float, tol: float = 1e-6,
                       rule: Callable[[np.ndarray, bool], Course] | None = None) -> Course:
    """Extend both ends of ``course`` to the domain boundary when the boundary is reached within
    ``max_extension`` [m] (otherwise that end is left as it is: no hoops around a branch); no change at
    an end already on the boundary or for closed courses.

    The extension is a geodesic along the end tangent (on a mesh the exact polyhedral one, traced), or
    ``rule(point, forward)`` (e.g. the ply's constant-angle rule from that point, forwards or backwards)
    when given.
    """
    from ..mandrels.mesh import MeshMandrel
    from .geodesic import geodesic

    if course.closed or max_extension <= 0:
        return course
    h = float(course.meta.get("step") or np.median(np.diff(course.s)))
    kern = mandrel.kernel()
    parts: list[Course] = []
    m = mandrel.margin(course.points[[0, -1]])

    def grow(p: np.ndarray, t: np.ndarray, forward: bool) -> Course | None:
        if rule is not None:
            try:
                c = rule(p, forward)
            except PathError:
                return None
            if c.meta.get("stop") != "boundary" or c.length > max_extension:
                return None
            return c if forward else c.reversed()
        if isinstance(mandrel, MeshMandrel):
            try:
                c = geodesic(mandrel, p, t if forward else -t, max_extension, step=h)
            except PathError:
                return None
            if c.meta.get("stop") != "boundary":
                return None
            return c if forward else c.reversed()
        r = march_geodesic(kern, p, t if forward else -t, h, max_extension)
        if len(r.P) < 2 or r.reason != "boundary":
            return None
        P, N, T = np.array(r.P), np.array(r.N), np.array(r.T)
        c = Course.build(P, N, T, None, mandrel.region(P))
        return c if forward else c.reversed()

    if np.isfinite(m[0]) and m[0] > tol:
        c0 = grow(course.points[0], course.tangents[0], False)
        if c0 is not None:
            parts.append(c0)
    parts.append(course)
    if np.isfinite(m[1]) and m[1] > tol:
        c1 = grow(course.points[-1], course.tangents[-1], True)
        if c1 is not None:
            parts.append(c1)
    if len(parts) == 1:
        return course
    meta = dict(course.meta)
    meta["extended"] = True
    return Course.join(parts, name=course.name, meta=meta)


def cut_course(course: Course, keep_regions: Iterable[str] | None = None, steering_limit: float | None = None,
               min_length: float = 0.0) -> list[Course]:
    """Tow cut/restart: the pieces of ``course`` inside ``keep_regions`` (all if None) and, if
    ``steering_limit`` [1/m] is given, where |kappa_g| <= limit; pieces shorter than ``min_length``
    [m] are dropped."""
    keep = np.ones(len(course), dtype=bool)
    if keep_regions is not None:
        keep &= np.isin(course.regions, list(keep_regions))
    if steering_limit is not None:
        keep &= np.abs(course.geodesic_curvature) <= steering_limit
    if np.all(keep):
        return [course]
    pieces = course.split(keep, min_length=min_length)
    if steering_limit is not None:  # the end points of a piece re-estimate their curvature
        out: list[Course] = []
        for p in pieces:
            if p.max_abs_geodesic_curvature() <= steering_limit:
                out.append(p)
            else:
                out.extend(cut_course(p, None, steering_limit, min_length))
        pieces = out
    return pieces


# ---- plies -------------------------------------------------------------------------------------------
def _lateral(
    mandrel: Mandrel, course: Course, pts: np.ndarray, tree: cKDTree
) -> tuple[np.ndarray, np.ndarray]:
    """Signed geodesic-ish lateral offset of ``pts`` from ``course`` (along its e3) and distances."""
    dist, j = tree.query(pts)
    r = course.points[j]
    v = pts - r
    t, b = course.tangents[j], course.binormals[j]
    vp = v - np.einsum("ij,ij->i", v, t)[:, None] * t
    c = np.linalg.norm(vp, axis=1)
    _, kn = mandrel.normal_curvature(r, b)
    kc = np.clip(np.abs(kn) * c / 2, 0, 1)
    arc = np.where(np.abs(kn) > 1e-9, 2 * np.arcsin(kc) / np.maximum(np.abs(kn), 1e-300), c)
    sgn = np.sign(np.einsum("ij,ij->i", v, b))
    return sgn * arc, dist


def _stop_offsetting(mandrel: Mandrel, cand: Course, existing: Sequence[tuple[Course, cKDTree]], side: int,
                     width: float, region: str | None = None) -> bool:
    """True if ``cand`` reaches an existing course from behind within less than the width (wrap).

    Only the candidate's first run of points in ``region`` (where the reference starts) is compared.
    """
    if region is None:
        pts = cand.points
    else:
        inr = cand.regions == region
        first = int(np.argmax(inr)) if inr.any() else len(inr)
        out = np.flatnonzero(~inr[first:])
        end = first + (int(out[0]) if len(out) else len(inr) - first)
        pts = cand.points[first:end]
    if len(pts) < 3:
        return False
    for crs, tree in existing:
        lat, dist = _lateral(mandrel, crs, pts, tree)
        near = dist < 1.5 * width
        if np.count_nonzero(near) < max(3, 0.2 * len(pts)):
            continue
        l = np.median(lat[near] * side)
        if -1e-6 * width <= l < 0.98 * width:
            return True
    return False


def offset_ply(mandrel: Mandrel, reference: Course, width: float, *, both_sides: bool = True,
               max_courses: int = 200, extend: bool = True, max_extension: float | None = None,
               keep_regions: Iterable[str] | None = None, steering_limit: float | None = None,
               min_length: float | None = None, target_layers: Mapping[str, int] | None = None,
               angle: float | None = None, name: str = "ply",
               rule: Callable[[np.ndarray, bool], Course] | None = None,
               kink_angle: float = math.radians(15.0)) -> Ply:
    """Ply from ``reference`` and its successive geodesic offsets by ``width`` [m] (see module doc).

    ``rule(point, forward)`` extends offsets to the boundary (default: geodesics). Tows are cut where the
    course turns by more than ``kink_angle`` [rad] in one step (a corner the head cannot follow, e.g.
    where an offset that folded is continued by the rule), besides ``keep_regions``/``steering_limit``.
    """
    from scipy.spatial import cKDTree

    W = _check_width(width)
    if max_courses < 1:
        raise PathError(f"max_courses: must be >= 1, got {max_courses!r}")
    ext = max_extension if max_extension is not None else 4 * W
    ref = reference
    paths: list[Course] = [ref]
    existing = [(ref, cKDTree(ref.points))]
    offsets = [0]
    for side in ((1, -1) if both_sides else (1,)):
        prev = ref
        k = 0
        while len(paths) < max_courses:
            pieces = offset_course(mandrel, prev, W, side)
            if not pieces:
                break
            cand = pieces[0]
            if extend:
                cand = extend_to_boundary(mandrel, cand, ext, rule=rule)
            if _stop_offsetting(mandrel, cand, existing, side, W, str(ref.regions[0])):
                break
            k += 1
            cand = Course.build(cand.points, cand.normals, cand.tangents, cand.s, cand.regions,
                                name=f"{name}.{side * k:+d}", meta=dict(cand.meta))
            paths.append(cand)
            offsets.append(side * k)
            existing.append((cand, cKDTree(cand.points)))
            prev = cand
    order = np.argsort(offsets)
    paths = [paths[i] for i in order]
    ml = 2 * W if min_length is None else float(min_length)
    courses: list[Course] = []
    for p in paths:
        h = float(np.median(np.diff(p.s)))
        kink = 2 * math.sin(0.5 * kink_angle) / h
        for q in cut_course(p, None, kink, 0.0) if p.max_abs_geodesic_curvature() > kink else [p]:
            courses.extend(cut_course(q, keep_regions, steering_limit, ml))
    tl = (
        dict(target_layers)
        if target_layers is not None
        else {r: 1 for r in (keep_regions or mandrel.regions)}
    )
    return Ply(
        name,
        tuple(courses),
        W,
        angle,
        tl,
        meta={"paths": tuple(paths), "n_paths": len(paths), "offsets": tuple(sorted(offsets))},
    )


def constant_angle_ply(
    mandrel: Mandrel,
    start: ArrayLike,
    angle: float,
    width: float,
    reference: ReferenceField | ArrayLike | None = None,
    *,
    step: float = 1e-3,
    length: float | None = None,
    both_sides: bool = True,
    name: str = "ply",
    **kw: Any,
) -> Ply:
    """Constant-angle reference course (Fig. 6.4) from ``start`` and its offsets (:func:`offset_ply`)."""
    W = _check_width(width)
    ref = constant_angle(mandrel, start, angle, reference, length, step=step, name=f"{name}.+0")
    # offsets are extended to the boundary by the ply's own rule (constant angle) from their ends
    kw.setdefault("max_extension", max(1.0, 2 * ref.length))
    psi = float(angle)

    def rule(p: np.ndarray, forward: bool) -> Course:
        return constant_angle(
            mandrel,
            p,
            psi if forward else psi + math.pi,
            reference,
            kw["max_extension"],
            step=step,
            close_loops=False,
        )

    kw.setdefault("rule", rule)
    return offset_ply(mandrel, ref, W, both_sides=both_sides, angle=float(angle), name=name, **kw)


def y_shape_ply(
    y: YShape,
    angle: float,
    width: float,
    *,
    routes: Sequence[tuple[str, str]] = DEFAULT_ROUTES,
    method: str = "constant_angle",
    option: str = "helix",
    start_phi: float = 0.0,
    step: float = 1e-3,
    min_radius: float = MIN_STEERING_RADIUS,
    cut_to_route: bool = True,
    name: str | None = None,
) -> Ply:
    """The Y-shape's multi-branch ply (section 6.4.1): one sub-ply per route X -> Y.

    Each route starts at the free end of branch X (azimuth ``start_phi``), runs towards the junction
    and on to Y with the route's reference field (:class:`~planner.mandrels.yshape.RouteReference`).
    ``angle`` [rad] is the placement angle; pi/2 means the helix of pitch W (thesis's "90 deg").
    ``method="constant_angle"``: the reference course and its geodesic offsets;
    ``method="curvature_limited"``: every course is curvature-limited (|kappa_g| <= 1/min_radius, the
    ``option`` of :func:`curvature_limited`, target = the helix of pitch W (``"helix"``) or 0 deg
    (``"straight"``) about Y's axis), started at the offsets of the first course on branch X.
    With ``cut_to_route`` tows are cut where a course leaves X, Y and the junction. Target: one layer
    per route on each of its branches (two on every branch for the default routes) and two in the
    junction.
    """
    W = _check_width(width)
    if method not in ("constant_angle", "curvature_limited"):
        raise PathError(f"method: must be 'constant_angle' or 'curvature_limited', got {method!r}")
    helix = abs(float(angle) - math.pi / 2) < 1e-9
    psi = helix_angle(y.radius, W) if helix else float(angle)
    nm = name or f"{method}_{'helix' if helix else f'{math.degrees(angle):.0f}deg'}"
    courses: list[Course] = []
    paths: list[Course] = []
    layers = {r: 0 for r in y.regions}
    limit = 1.0 / min_radius
    for a, b in routes:
        ref_field = y.route_reference(a, b)
        start = y.branch_point(a, float(y.lengths[y.branch_index(a)]), start_phi)
        keep = (a, b, "junction") if cut_to_route else None
        layers[a] += 1
        layers[b] += 1
        rn = f"{nm}.{a}{b}"
        if method == "constant_angle":
            sub = constant_angle_ply(
                y,
                start,
                psi,
                W,
                ref_field,
                step=step,
                length=10.0,
                both_sides=False,
                keep_regions=keep,
                name=rn,
                max_courses=1 if helix else 200,
            )
            courses.extend(sub.courses)
            paths.extend(sub.meta["paths"])
            continue
        # curvature-limited: starts at the geodesic offsets on the pure start branch
        i = y.branch_index(a)
        if helix or option == "helix":
            t_ang = helix_angle(y.radius, W)
        else:
            t_ang = 0.0
        perim = 2 * math.pi * y.radius * abs(math.cos(psi))
        n_start = max(1, math.ceil(perim / W - 1e-9))
        dphi = 2 * math.pi * (W / perim if n_start > 1 else 1.0)
        for k in range(n_start):
            st = y.branch_point(a, float(y.lengths[i]), start_phi + k * dphi)
            c = curvature_limited(
                y,
                st,
                psi,
                ref_field,
                10.0,
                min_radius=min_radius,
                option=option,
                target_reference=y.axis(b),
                target_angle=t_ang,
                step=step,
                name=f"{rn}.{k}",
            )
            paths.append(c)
            courses.extend(cut_course(c, keep, limit, 2 * W))
    layers["junction"] = 2 if len(routes) >= 3 else 1
    target = {r: n for r, n in layers.items() if n > 0}
    return Ply(
        nm,
        tuple(courses),
        W,
        psi,
        target,
        meta={
            "method": method,
            "routes": tuple(routes),
            "paths": tuple(paths),
            "option": option,
            "helix": helix,
        },
    )
