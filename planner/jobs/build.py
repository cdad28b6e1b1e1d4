"""A job's geometry: the mandrel, its placement on the chuck, the plies' courses and the placed task
trajectories, and the resource guards checked before planning (:mod:`planner.jobs.guards`).

Frames: the mandrel is built in its own (geometry) frame; ``[mandrel] placement`` is the pose of that frame
in the mandrel (chuck) frame of the cell (:func:`placement_T`); courses are in the geometry frame, tasks in
the mandrel frame. Every problem is a :class:`~planner.jobs.JobFileError` naming the field to change.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import numpy as np

from .load import Job
from .schema import MeshSpec

if TYPE_CHECKING:  # pragma: no cover
    from ..decompose import TaskTrajectory
    from ..mandrels import Mandrel
    from ..paths.course import Course
    from ..paths.plies import Ply
    from .schema import PlySpec

__all__ = ["build_mandrel", "check_resources", "mandrel_extents", "placed_task", "placement_T", "ply_courses"]


def build_mandrel(job: Job) -> Mandrel:
    """The job's mandrel (in its own frame; :func:`placement_T` places it in the mandrel frame).

    Raises :class:`JobFileError` (field ``mandrel``) when the dimensions are inconsistent or the mesh cannot
    be used (unreadable, empty, non-manifold).
    """
    from ..errors import MandrelError
    from ..mandrels import MeshMandrel, mandrel_from_dict

    spec = job.spec.mandrel
    try:
        if isinstance(spec, MeshSpec):
            scale = 1e-3 if spec.mesh_unit == "mm" else 1.0
            return MeshMandrel.from_file(spec.path, flip_normals=spec.flip_normals, scale=scale)
        d = {k: v for k, v in spec.model_dump().items() if k != "placement" and v is not None}
        return mandrel_from_dict(d)
    except MandrelError as exc:
        raise job.error_at("mandrel", str(exc)) from None


def placement_T(job: Job) -> np.ndarray:
    """``T_mandrel_geometry (4, 4)`` [m]: the pose of the mandrel geometry in the mandrel (chuck) frame."""
    from kinematics.transforms import T_from_pose

    return T_from_pose(np.asarray(job.spec.mandrel.placement, dtype=float))


def _start_point(mandrel: Mandrel, width: float, region: list[float] | None, seed: int) -> np.ndarray:
    """Where a ply's reference course starts: on the surface, ``width / 2`` inside the start of the ply's
    extent along the mandrel's reference direction (its axis), in the mandrel geometry frame [m]."""
    ref = mandrel.default_reference()
    S = mandrel.sample(4000, seed=seed).points
    r = np.asarray(ref(S.mean(axis=0)[None]), dtype=float).reshape(-1, 3)[0]
    key = S @ r
    lo = key.min() if region is None else max(region[0], key.min())
    target = lo + 0.5 * width
    i = int(np.argmin(np.abs(key - target) + 1e-6 * np.linalg.norm(S - S.mean(axis=0), axis=1)))
    return mandrel.project(S[i][None]).points[0]


def _direction(mandrel: Mandrel, p: np.ndarray, angle: float) -> np.ndarray:
    """Unit tangent at ``p`` at ``angle`` [rad] from the reference direction (right-handed about the
    normal)."""
    n = mandrel.normal(p[None])[0]
    r = np.asarray(mandrel.default_reference()(p[None]), dtype=float).reshape(3)
    rt = r - (r @ n) * n
    rt /= np.linalg.norm(rt)
    return math.cos(angle) * rt + math.sin(angle) * np.cross(n, rt)


def _make_ply(mandrel: Mandrel, ply: PlySpec, seed: int) -> Ply:
    """The :class:`planner.paths.plies.Ply` of a ply spec (see :func:`ply_courses`)."""
    from ..mandrels import YShape
    from ..paths import plies
    from ..paths.curvature_limited import curvature_limited
    from ..paths.geodesic import geodesic
    from ..paths.plane_intersection import plane_intersection

    W = ply.course_width
    if isinstance(mandrel, YShape):
        if ply.path not in ("constant_angle", "curvature_limited"):
            raise ValueError(
                f"path {ply.path!r} is not available on the Y-shape; allowed: 'constant_angle', "
                f"'curvature_limited'"
            )
        br = ply.branches
        if br is not None and (len(br) < 2 or any(a == b for a, b in itertools.pairwise(br))):
            raise ValueError(
                f"branches: give a route of at least two different branches, e.g. ['A', 'B']; got {br}"
            )
        routes = plies.DEFAULT_ROUTES if br is None else tuple(itertools.pairwise(br))
        return plies.y_shape_ply(
            mandrel,
            ply.angle,
            W,
            routes=routes,
            method=ply.path,
            step=ply.step,
            min_radius=ply.r_min,
            start_phi=0.0,
        )
    if ply.branches is not None:
        raise ValueError(f"branches: only the Y-shape has branches (this mandrel is a {mandrel.kind})")
    start = _start_point(mandrel, W, ply.region, seed)
    steer = 1.0 / ply.r_min
    if ply.path == "constant_angle":
        return plies.constant_angle_ply(mandrel, start, ply.angle, W, step=ply.step, name="ply")
    if ply.path == "geodesic":
        ref = geodesic(mandrel, start, _direction(mandrel, start, ply.angle), step=ply.step, name="ply.+0")
    elif ply.path == "plane_intersection":
        n0 = mandrel.normal(start[None])[0]
        ref = plane_intersection(
            mandrel,
            start,
            None,
            normal=np.cross(n0, _direction(mandrel, start, ply.angle)),
            step=ply.step,
            name="ply.+0",
        )
    else:
        ref = curvature_limited(
            mandrel, start, ply.angle, None, min_radius=ply.r_min, step=ply.step, name="ply.+0"
        )
    return plies.offset_ply(
        mandrel, ref, W, angle=ply.angle, steering_limit=steer if ply.path != "geodesic" else None, name="ply"
    )


def ply_courses(mandrel: Mandrel, job: Job, ply_index: int) -> list[Course]:
    """The courses of ply ``ply_index`` to plan, in the mandrel geometry frame.

    The ply comes from :mod:`planner.paths.plies`: on the Y-shape :func:`~planner.paths.plies.y_shape_ply`
    over the routes given by ``branches`` (``["A", "B"]`` -> A->B; default: A->B, B->C, A->C); elsewhere a
    reference course (``path``) started ``width / 2`` inside the start of the ply's extent along the
    mandrel's reference direction and its geodesic offsets (:func:`~planner.paths.plies.offset_ply`).
    ``region = [start, end]`` cuts the courses to that extent along the reference direction;
    ``first_course`` and ``courses`` select a window of the ply's courses. Raises :class:`JobFileError`
    naming the ply when it cannot be laid on this mandrel.
    """
    from ..errors import PathError

    ply = job.spec.plies[ply_index]
    try:
        made = _make_ply(mandrel, ply, job.spec.seed)
        courses = list(made.courses)
        if ply.region is not None:
            r = np.asarray(mandrel.default_reference()(np.zeros((1, 3))), dtype=float).reshape(3)
            cut = []
            for c in courses:
                key = c.points @ r
                cut.extend(
                    c.split((key >= ply.region[0]) & (key <= ply.region[1]), min_length=2 * ply.course_width)
                )
            courses = cut
    except (PathError, ValueError) as exc:
        raise job.error_at(f"plies[{ply_index}]", str(exc)) from None
    first = ply.first_course
    n = ply.courses if ply.courses is not None else max(len(courses) - first, 0)
    sel = courses[first : first + n]
    if not courses and ply.region is not None:
        r = np.asarray(mandrel.default_reference()(np.zeros((1, 3))), dtype=float).reshape(3)
        key = mandrel.sample(2000, seed=job.spec.seed).points @ r
        scale = 1e3 if job.spec.unit == "mm" else 1.0
        raise job.error_at(
            f"plies[{ply_index}].region",
            f"the region [{ply.region[0] * scale:g}, {ply.region[1] * scale:g}] {job.spec.unit} "
            f"leaves no course of at least twice the course width; the mandrel spans "
            f"[{key.min() * scale:.4g}, {key.max() * scale:.4g}] {job.spec.unit} along its "
            f"reference axis",
        )
    if not courses:
        hint = (
            f" (is mesh_unit right? the mesh spans {max(mandrel_extents(mandrel)) * 1e3:.4g} mm)"
            if isinstance(job.spec.mandrel, MeshSpec)
            else ""
        )
        raise job.error_at("mandrel", f"ply {ply_index} has no course on this mandrel{hint}")
    if not sel:
        raise job.error_at(
            f"plies[{ply_index}].first_course",
            f"the ply has {len(courses)} course(s); first_course {first} selects none",
        )
    return sel


def mandrel_extents(mandrel: Mandrel, seed: int = 0) -> tuple[float, float, float]:
    """[m] the extents of the mandrel's bounding box (from 2000 surface samples, its geometry frame)."""
    P = mandrel.sample(2000, seed=seed).points
    e = P.max(axis=0) - P.min(axis=0)
    return float(e[0]), float(e[1]), float(e[2])


def check_resources(job: Job, mandrel: Mandrel, courses: list[tuple[int, Course]] | None = None) -> None:
    """The resource guards of :mod:`planner.jobs.guards`, before planning.

    Without ``courses``: each ply's course width against the mandrel's size and its waypoint count
    estimated from the mandrel's size (:func:`~planner.jobs.guards.course_length_bound`), before any course
    is made. With ``courses`` (``(ply index, course)`` pairs): the actual waypoint counts, the sample count
    of each course and the job's memory estimate. Raises :class:`JobFileError` naming the field to change.
    """
    from . import guards

    timing = job.spec.timing
    if courses is None:
        ext = mandrel_extents(mandrel, job.spec.seed)
        bound = guards.course_length_bound(ext)
        for p, ply in enumerate(job.spec.plies):
            why = guards.width_problem(ply.course_width, ext)
            if why:
                raise job.error_at(f"plies[{p}].tows", why)
            why = guards.waypoints_problem(bound / ply.step, ply.step)
            if why:
                raise job.error_at(f"plies[{p}].step", why)
        return
    total = 0.0
    for p, c in courses:
        length = float(np.sum(np.linalg.norm(np.diff(c.points, axis=0), axis=1)))
        why = guards.waypoints_problem(len(c.points), job.spec.plies[p].step)
        if why:
            raise job.error_at(f"plies[{p}].step", why)
        why = guards.samples_problem(length, timing.layup_speed, timing.dt)
        if why:
            raise job.error_at("timing.layup_speed", why)
        total += length / (timing.layup_speed * timing.dt)
    why = guards.memory_problem(total)
    if why:
        raise job.error_at("timing.layup_speed", why)


def placed_task(course: Course, T_mandrel_geometry: np.ndarray, direction: int, name: str) -> TaskTrajectory:
    """The task trajectory of ``course`` (mandrel geometry frame) in the mandrel (chuck) frame: the roller
    frames of :func:`planner.decompose.task_trajectory` (``direction`` +1/-1: lay-up along or against the
    course) placed by ``T_mandrel_geometry (4, 4)`` (:func:`placement_T`), named ``name``."""
    from ..decompose import task_from_frames, task_trajectory

    task = task_trajectory(course, direction=direction)
    T = task.T_mandrel_roller
    if not np.allclose(T_mandrel_geometry, np.eye(4)):
        T = T_mandrel_geometry @ T
    return task_from_frames(task.s, T, name=name, branch=task.branch)
