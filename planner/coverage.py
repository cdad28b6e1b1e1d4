"""Ply coverage: how many tow bands cover each mesh face; gaps, overlaps and steering per course.

A course of width W covers a face when the face centroid lies within W/2 of the course centre line,
measured across the course along the surface: from the nearest course sample, the part of the offset
orthogonal to the tangent, converted from chord to arc with the normal curvature across the course
(exact on cylinders), within the course's extent and on the same side of the part (normals agree).
Gap = target faces covered fewer times than the target layers, overlap = more; both in % of the target
area, overall, per region (branch) and for the junction.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import PathError
from .paths.course import Course
from .paths.curvature_limited import MIN_STEERING_RADIUS
from .paths.plies import Ply

if TYPE_CHECKING:  # pragma: no cover
    from trimesh import Trimesh

    from .mandrels.base import Mandrel

__all__ = ["CourseStats", "Coverage", "RegionCoverage", "band_counts", "course_stats", "coverage"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RegionCoverage:
    """Coverage of one region."""

    region: str
    target_layers: int
    area: float
    """Region area [m^2]."""
    gap_pct: float
    """% of the region's area covered fewer than ``target_layers`` times."""
    overlap_pct: float
    """% covered more than ``target_layers`` times."""
    mean_layers: float
    """Area-weighted mean number of bands."""
    layers: int
    """Area-weighted median number of bands (the typical layer count)."""


@dataclass(frozen=True)
class CourseStats:
    """Steering of one course."""

    name: str
    length: float
    """[m]"""
    max_abs_kg: float
    """max |kappa_g| [1/m]."""
    over_limit_fraction: float
    """Length fraction with |kappa_g| > the steering limit."""


@dataclass(frozen=True, eq=False)
class Coverage:
    """Per-face band counts on a mesh of the mandrel and their summaries."""

    counts: NDArray[np.int_]
    """(F,) number of tow bands covering each face."""
    face_areas: Array
    """(F,) [m^2]"""
    face_regions: NDArray[np.str_]
    """(F,) region labels."""
    target: NDArray[np.int_]
    """(F,) target layers per face (0: not in the target)."""
    gap_pct: float
    overlap_pct: float
    regions: Mapping[str, RegionCoverage]
    courses: tuple[CourseStats, ...]
    steering_limit: float
    """[1/m]"""
    mesh: Trimesh | None = field(repr=False, default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "regions", MappingProxyType(dict(self.regions)))

    @property
    def max_abs_kg(self) -> float:
        """max |kappa_g| over all courses [1/m]."""
        return max((c.max_abs_kg for c in self.courses), default=0.0)

    @property
    def over_limit_fraction(self) -> float:
        """Length fraction over the steering limit, all courses together."""
        tot = sum(c.length for c in self.courses)
        return float(sum(c.over_limit_fraction * c.length for c in self.courses) / tot) if tot > 0 else 0.0

    def layers_per_region(self) -> dict[str, int]:
        """Typical (area-weighted median) band count per region."""
        return {k: v.layers for k, v in self.regions.items()}

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"gap_pct": self.gap_pct, "overlap_pct": self.overlap_pct, "max_kg_per_m": self.max_abs_kg,
                "over_limit_fraction": self.over_limit_fraction,
                "regions": {k: {"target_layers": v.target_layers, "gap_pct": v.gap_pct,
                                "overlap_pct": v.overlap_pct, "mean_layers": v.mean_layers,
                                "layers": v.layers, "area_m2": v.area} for k, v in self.regions.items()}}


def course_stats(course: Course, limit: float = 1.0 / MIN_STEERING_RADIUS) -> CourseStats:
    """Max |kappa_g| and the length fraction beyond ``limit`` [1/m] of one course."""
    return CourseStats(course.name, course.length, course.max_abs_geodesic_curvature(),
                       course.over_limit_fraction(limit))


def band_counts(mandrel: Mandrel, mesh: Trimesh, courses: Iterable[Course], width: float) -> NDArray[np.int_]:
    """(F,) number of courses whose band of ``width`` [m] covers each face centroid of ``mesh``."""
    from scipy.spatial import cKDTree

    C = np.asarray(mesh.triangles_center)
    Fn = np.asarray(mesh.face_normals)
    tree = cKDTree(C)
    counts = np.zeros(len(C), dtype=np.int64)
    half = 0.5 * width
    for c in courses:
        h = float(np.max(np.diff(c.s))) if len(c) > 1 else 0.0
        kn_b = None
        cand = tree.query_ball_point(c.points, r=half + h)
        idx = (
            np.unique(np.concatenate([np.asarray(a, dtype=np.int64) for a in cand]))
            if len(cand)
            else np.zeros(0, dtype=np.int64)
        )
        if len(idx) == 0:
            continue
        ctree = cKDTree(c.points)
        _, j = ctree.query(C[idx])
        v = C[idx] - c.points[j]
        t, n = c.tangents[j], c.normals[j]
        along = np.einsum("ij,ij->i", v, t)
        vp = v - along[:, None] * t
        chord = np.linalg.norm(vp, axis=1)
        if kn_b is None:  # normal curvature across the course, once per sample
            kn_b = mandrel.normal_curvature(c.points, c.binormals)[1]
        kn = kn_b[j]
        x = np.clip(np.abs(kn) * chord / 2, 0.0, 1.0)
        arc = np.where(np.abs(kn) > 1e-9, 2 * np.arcsin(x) / np.maximum(np.abs(kn), 1e-300), chord)
        # a course ending on the domain boundary has its tows cut along the boundary: no end effect there
        free = mandrel.margin(c.points[[0, -1]]) > 1e-6
        ends = (free[0] & (j == 0) & (along < 0)) | (free[1] & (j == len(c) - 1) & (along > 0))
        same_side = np.einsum("ij,ij->i", Fn[idx], n) > 0.3
        at_cut = ((j == 0) & ~free[0]) | ((j == len(c) - 1) & ~free[1])
        inside = (arc <= half * (1 + 1e-9)) & ~ends & same_side & ((np.abs(along) <= h + 1e-9) | at_cut)
        counts[idx[inside]] += 1
    return counts


def coverage(mandrel: Mandrel, courses: Sequence[Course] | Ply, width: float | None = None,
             target: int | Mapping[str, int] | None = None, *, mesh: Trimesh | None = None,
             resolution: float = 0.003,
             steering_limit: float = 1.0 / MIN_STEERING_RADIUS) -> Coverage:
    """Coverage of ``courses`` (or a :class:`~planner.paths.plies.Ply`, which gives width and target).

    ``target``: layers wanted per region (int: the same on every region); regions not listed are not
    targeted. ``mesh`` defaults to ``mandrel.to_mesh(resolution)``.
    """
    if isinstance(courses, Ply):
        ply = courses
        courses = ply.courses
        width = ply.width if width is None else width
        target = dict(ply.target_layers) if target is None else target
    if width is None or not (np.isfinite(width) and width > 0):
        raise PathError(f"width: course width must be > 0 [m], got {width!r}")
    courses = list(courses)
    if mesh is None:
        mesh = mandrel.to_mesh(resolution)
    fr = mesh.metadata.get("face_regions")
    face_regions = np.asarray(fr if fr is not None and len(fr) == len(mesh.faces)
                              else mandrel.region(mesh.triangles_center)).astype(str)
    regions = list(dict.fromkeys(face_regions.tolist()))
    if target is None:
        target = 1
    tmap = (
        {str(k): int(v) for k, v in target.items()}
        if isinstance(target, Mapping)
        else {r: int(target) for r in regions}
    )
    tgt = np.array([tmap.get(r, 0) for r in face_regions], dtype=np.int64)
    counts = band_counts(mandrel, mesh, courses, float(width))
    area = np.asarray(mesh.area_faces)
    on = tgt > 0
    tot = float(area[on].sum())
    gap = float(area[on & (counts < tgt)].sum() / tot * 100) if tot > 0 else 0.0
    over = float(area[on & (counts > tgt)].sum() / tot * 100) if tot > 0 else 0.0
    per: dict[str, RegionCoverage] = {}
    for r in regions:
        sel = face_regions == r
        a = float(area[sel].sum())
        tr = tmap.get(r, 0)
        cr, ar = counts[sel], area[sel]
        order = np.argsort(cr)
        cum = np.cumsum(ar[order])
        med = int(cr[order][np.searchsorted(cum, 0.5 * cum[-1])]) if len(cr) else 0
        per[r] = RegionCoverage(
            r,
            tr,
            a,
            float(ar[cr < tr].sum() / a * 100) if a > 0 and tr > 0 else 0.0,
            float(ar[cr > tr].sum() / a * 100) if a > 0 and tr > 0 else 0.0,
            float((cr * ar).sum() / a) if a > 0 else 0.0,
            med,
        )
    stats = tuple(course_stats(c, steering_limit) for c in courses)
    return Coverage(counts, area, face_regions, tgt, gap, over, per, stats, float(steering_limit), mesh)
