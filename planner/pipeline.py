"""The planning pipeline of one job: job -> mandrel -> ply courses -> task trajectories -> decomposition ->
time law -> plans, exports and report.

One :class:`planner.plan.Plan` per course (no transit moves between courses: the robot's approach and
retract are the controller's business), saved as ``<out>/plans/<stem>.npz`` + ``.json`` with the stem
``ply<p>_c<kk>``; the exports of each plan go to ``<out>/exports/`` and the report (``report.html`` and
the PNGs) to ``<out>/``. ``<out>/summary.json`` records the run (paths relative to ``<out>``, and the list
of files it wrote) and ``<out>/job.toml`` the job file.

The parts: the job's geometry (mandrel, placement, courses, resource guards) is :mod:`planner.jobs.build`,
the clearance check :mod:`planner.clearance`, the plans' metadata :mod:`planner.jobs.meta`, the staged
writing :mod:`planner.outputs` (the output folder checked before planning, additive outputs, runnable
exports of an infeasible course withheld). This module plans: :func:`plan_course` (the job's weights ->
:class:`~planner.decompose.NlpOptions`, :func:`nlp_options`), :func:`plan_job` (a :class:`PlannedJob`: what
the writers need, built once) and :func:`run_job` (planned and written).

A course whose decomposition leaves the machines' safe set (``Decomposition.feasible`` false: out of reach,
outside the limits, in the wrist zone, a crank beyond its range) is still saved, with its issues, but makes
the job fail (exit code 1); a course whose planning raises is failed and has no plan.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import time
import uuid
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kinematics.errors import CoafpError

from .clearance import check_clearance, clearance_model
from .jobs import Job
from .jobs import build as geometry
from .jobs.meta import plan_meta
from .outputs import (
    STAGE_PREFIX,
    Progress,
    check_output_dir,
    clean_stale_stages,
    install_outputs,
    previous_files,
    write_outputs,
)

if TYPE_CHECKING:  # pragma: no cover
    from constraints.collision import CollisionModel
    from kinematics.cell import Cell

    from .decompose import Decomposition, NlpOptions, TaskTrajectory
    from .mandrels import Mandrel
    from .paths.course import Course
    from .plan import Plan

__all__ = [
    "CourseResult",
    "CourseStatus",
    "JobRun",
    "PlannedCourse",
    "PlannedJob",
    "Progress",
    "nlp_options",
    "plan_course",
    "plan_job",
    "run_job",
]


class CourseStatus(StrEnum):
    """The outcome of a course (and of a job: :attr:`JobRun.status`); a ``str``, so JSON and the CLI show
    ``ok``, ``infeasible``, ``failed``."""

    OK = "ok"
    """planned inside the safe set"""
    INFEASIBLE = "infeasible"
    """planned and saved, but with violations (waypoints, samples or the clearance)"""
    FAILED = "failed"
    """its planning raised: no plan"""

    def __repr__(self) -> str:     # printed in lists and dicts as the string it was before it was typed
        return repr(self.value)


@dataclass(frozen=True)
class CourseResult:
    """The outcome of one course.

    Attributes:
        name: the course's stem (``ply0_c03``); ``ply``/``index``: where it sits in the job.
        status: :class:`CourseStatus`: ``ok``, ``infeasible`` (planned, but with issues that leave the safe
            set) or ``failed``.
        samples, duration [s], length [m]: of the plan (0 when failed).
        issues: number of waypoint issues; ``message``: the error or a note.
        plan: the saved plan's ``.npz`` path (relative to the job's folder) or ``None``.
    """

    name: str
    ply: int
    index: int
    status: CourseStatus
    samples: int = 0
    duration: float = 0.0
    length: float = 0.0
    issues: int = 0
    message: str = ""
    plan: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", CourseStatus(self.status))   # ValueError naming a bad status


def _job_status(results: list[CourseResult]) -> CourseStatus:
    """``ok`` (every course ok), ``failed`` (no course, or some course could not be planned) or
    ``infeasible``."""
    if results and all(c.status == CourseStatus.OK for c in results):
        return CourseStatus.OK
    if not results or any(c.status == CourseStatus.FAILED for c in results):
        return CourseStatus.FAILED
    return CourseStatus.INFEASIBLE


@dataclass(frozen=True)
class JobRun:
    """What :func:`run_job` did: per-course results, the report, the exports, the wall time [s].

    Attributes:
        out_dir: the output folder as the caller gave it.
        report: the report page relative to ``out_dir`` (``report.html``) or ``None``.
        exports: written files per format, relative to ``out_dir``.
        withheld: per course, the formats not written and why (an infeasible course's runnable exports, a
            robot program the robot does not run).
    """

    job: str
    content_hash: str
    out_dir: Path
    courses: list[CourseResult]
    report: Path | None
    exports: dict[str, list[str]] = field(default_factory=dict)
    seconds: float = 0.0
    withheld: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every course was planned inside the safe set."""
        return self.status == CourseStatus.OK

    @property
    def status(self) -> CourseStatus:
        """``ok`` (every course ok), ``failed`` (some course could not be planned) or ``infeasible``."""
        return _job_status(self.courses)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (also written to ``summary.json``; paths relative to ``out_dir``)."""
        return {
            "job": self.job,
            "content_hash": self.content_hash,
            "out_dir": str(self.out_dir),
            "ok": self.ok,
            "status": self.status,
            "n_plans": sum(c.plan is not None for c in self.courses),
            "n_courses": len(self.courses),
            "seconds": round(self.seconds, 3),
            "duration_s": round(sum(c.duration for c in self.courses), 4),
            "report": self.report.as_posix() if self.report else None,
            "courses": [dataclasses.asdict(c) for c in self.courses],
            "exports": self.exports,
            "withheld": self.withheld,
        }


@dataclass(frozen=True, eq=False)
class PlannedCourse:
    """One course planned in memory: its place in the job, the course (mandrel geometry frame), the task
    (mandrel frame), the decomposition and the timed plan (its ``meta``:
    :func:`planner.jobs.meta.plan_meta`)."""

    name: str
    ply: int
    index: int
    course: Course
    task: TaskTrajectory
    decomposition: Decomposition
    plan: Plan


@dataclass(frozen=True, eq=False)
class PlannedJob:
    """A job planned in memory: everything :func:`planner.outputs.write_outputs` needs, each built once.

    Attributes:
        job: the job.
        cell: the cell it was planned on (:meth:`Job.build_cell`).
        mandrel: the job's mandrel, in its own (geometry) frame (:func:`planner.jobs.build.build_mandrel`).
        T_mandrel_geometry: ``(4, 4)`` [m] the mandrel geometry's pose in the mandrel (chuck) frame
            (``[mandrel] placement``).
        courses: the planned courses (failed ones have none).
        results: one result per course, failed ones included, in the job's order.
        clearance: the job's collision model (``None`` without ``[decomposition] clearance``).
    """

    job: Job
    cell: Cell
    mandrel: Mandrel
    T_mandrel_geometry: np.ndarray
    courses: list[PlannedCourse]
    results: list[CourseResult]
    clearance: CollisionModel | None = None

    @property
    def status(self) -> CourseStatus:
        """``ok`` (every course ok), ``failed`` (some course could not be planned) or ``infeasible``."""
        return _job_status(self.results)


def nlp_options(job: Job) -> NlpOptions:
    """The NLP's options for ``job``: :class:`~planner.decompose.NlpOptions` defaults with the weights
    scaled by ``[decomposition.weights]`` (``smooth`` the velocity and acceleration terms, ``excursion`` the
    platform's, ``limits`` the distance from the limits), the iteration cap, the node grid, the clearance,
    and the per-step bounds at the job's lay-up speed."""
    from .decompose import NlpOptions

    dec = job.spec.decomposition
    base = NlpOptions()
    w = dec.weights
    return dataclasses.replace(
        base,
        w_velocity=tuple(w.smooth * x for x in base.w_velocity),
        w_accel=tuple(w.smooth * x for x in base.w_accel),
        w_platform=tuple(w.excursion * x for x in base.w_platform),
        w_limits=w.limits * base.w_limits,
        max_iter=dec.max_iter,
        layup_speed=job.spec.timing.layup_speed,  # step bounds at the job's speed
        grid_step=base.grid_step if dec.grid_step is None else (dec.grid_step or None),
        clearance_min=base.clearance_min if dec.clearance is None else dec.clearance,
    )


def plan_course(
    task: TaskTrajectory, cell: Cell, job: Job, clearance: CollisionModel | None = None
) -> tuple[Decomposition, Plan]:
    """Decompose ``task`` with the job's method and time it (lay-up speed, sample period).

    With ``[decomposition] clearance`` set, ``clearance`` is the job's collision model
    (:func:`planner.clearance.clearance_model`; built here when not given): the NLP keeps the clearance, and
    the plan of either method is re-checked (``plan.meta["clearance"]``,
    :meth:`~planner.clearance.ClearanceCheck.to_meta`; the clearance check is merged into ``plan.check``).
    Raises :class:`InfeasiblePlanError` when the NLP finds no plan (a clearance it cannot keep names the
    pair).
    """
    from .decompose import optimal, rule_based
    from .timing import time_parameterize

    dec = job.spec.decomposition
    if dec.clearance is not None and clearance is None:
        clearance = clearance_model(job, cell)
    rule = rule_based(task, cell)
    if dec.method == "rule":
        d = rule
    else:
        d = optimal(
            task,
            cell,
            options=nlp_options(job),
            warm_start=rule,
            clearance=clearance if dec.clearance is not None else None,
        )
    plan = time_parameterize(d, cell, layup_speed=job.spec.timing.layup_speed, dt=job.spec.timing.dt)
    if dec.clearance is not None and clearance is not None:
        chk = check_clearance(clearance, d, dec.clearance)
        assert plan.check is not None
        plan = dataclasses.replace(
            plan, meta={**plan.meta, "clearance": chk.to_meta()}, check=plan.check.merged(chk.to_check())
        )
    return d, plan


def plan_job(job: Job, progress: Progress | None = None) -> PlannedJob:
    """Plan every course of ``job`` in memory: the cell, the mandrel and the collision model are built once
    and kept in the returned :class:`PlannedJob` with the planned courses and one result per course (failed
    courses have a result but no :class:`PlannedCourse`). Raises :class:`JobFileError` when the job cannot
    be set up (mandrel, plies, resource guards)."""
    cell = job.build_cell()
    mandrel = geometry.build_mandrel(job)
    T_pl = geometry.placement_T(job)
    geometry.check_resources(job, mandrel)
    todo = []
    for p in range(len(job.spec.plies)):
        if progress:
            progress(f"courses of ply {p}", 0, 0)
        for k, c in enumerate(geometry.ply_courses(mandrel, job, p)):
            todo.append((p, k, c))
    geometry.check_resources(job, mandrel, [(p, c) for p, _, c in todo])
    if progress and job.spec.decomposition.clearance is not None:
        progress("collision model", 0, 0)
    model = clearance_model(job, cell, mandrel, T_pl)
    planned: list[PlannedCourse] = []
    results: list[CourseResult] = []
    from .interrupts import check as check_interrupt

    for n, (p, k, course) in enumerate(todo):
        name = f"ply{p}_c{k:02d}"
        check_interrupt(f"before {name}")
        if progress:
            progress(f"planning {name}", n, len(todo))
        try:
            task = geometry.placed_task(course, T_pl, job.spec.plies[p].direction, name)
            d, plan = plan_course(task, cell, job, clearance=model)
        except (CoafpError, ValueError) as exc:
            check_interrupt(name)  # an error an interrupt caused is the interrupt, not a failure
            results.append(
                CourseResult(name, p, k, CourseStatus.FAILED, message=f"{type(exc).__name__}: {exc}")
            )
            continue
        check_interrupt(name)
        # plan.check is the time law's verdict (waypoints and samples) merged with the clearance check's
        plan = dataclasses.replace(plan, meta={**plan.meta, **plan_meta(job, cell, mandrel, name, p, k, d)})
        planned.append(PlannedCourse(name, p, k, course, task, d, plan))
        assert plan.check is not None
        ok = plan.feasible
        msg = "" if ok else plan.check.summary()
        status = CourseStatus.OK if ok else CourseStatus.INFEASIBLE
        results.append(
            CourseResult(
                name,
                p,
                k,
                status,
                plan.n,
                plan.duration,
                float(task.length),
                len(d.issues),
                msg,
                f"plans/{name}.npz",
            )
        )
    if progress:
        progress("planned", len(todo), len(todo))
    return PlannedJob(job, cell, mandrel, T_pl, planned, results, model)


def run_job(
    job: Job,
    out_dir: str | Path,
    *,
    progress: Progress | None = None,
    quiet: bool = False,
    export_infeasible: bool = False,
) -> JobRun:
    """Plan ``job`` and write its plans, exports, report and ``summary.json`` into ``out_dir``.

    The output folder is checked first (:func:`planner.outputs.check_output_dir`;
    :class:`~planner.outputs.OutputDirError` before any planning). The outputs are built in a staging folder
    inside ``out_dir`` from the :class:`PlannedJob` (:func:`planner.outputs.write_outputs`) and installed by
    :func:`~planner.outputs.install_outputs`: additive (the user's files stay; only the files the previous
    run listed in its ``summary.json`` and this run did not write again are removed), ``summary.json``
    last, the stage removed (stale ones of killed runs too: :func:`~planner.outputs.clean_stale_stages`).
    Runnable exports of an infeasible course are withheld unless ``export_infeasible``
    (:func:`~planner.outputs.withheld_formats`). Raises :class:`JobFileError` when the job cannot be set up;
    per-course failures are in the result; an interrupt (``KeyboardInterrupt``) leaves ``out_dir`` as it
    was. ``quiet`` is accepted for the callers' symmetry: nothing here prints.
    """
    t0 = time.perf_counter()
    out = check_output_dir(out_dir)
    planned = plan_job(job, progress)
    out.mkdir(parents=True, exist_ok=True)
    clean_stale_stages(out)
    stage = out / f"{STAGE_PREFIX}{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
    try:
        report, exports, withheld = write_outputs(planned, stage, progress, export_infeasible)
        if job.source is not None and job.source.is_file():
            shutil.copyfile(job.source, stage / "job.toml")
        run = JobRun(
            job.name,
            job.content_hash,
            Path(out_dir),
            planned.results,
            report,
            exports,
            time.perf_counter() - t0,
            withheld,
        )
        previous = previous_files(out)
        files = install_outputs(stage, out, previous)
        on_disk = {k: v for k, v in run.to_dict().items() if k != "out_dir"}
        on_disk["files"] = sorted(files + ["summary.json"])
        from .export._atomic import atomic_write_text

        atomic_write_text(out / "summary.json", json.dumps(on_disk, indent=2, default=str))
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return run
