"""The report of a job: the status of every course, margins along each plan, the coverage of the ply, PNG
figures, the interactive 3D cell view (:mod:`planner.view`) and one self-contained HTML page (figures
embedded as base64 PNG, plotly.js inlined: no external files, scripts or styles, no network).

:func:`plan_margins` and :func:`coverage` are plain numpy; matplotlib is imported only by
:func:`write_report` (through :mod:`planner.figures.plan`).
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from constraints.safe_set import WRIST_STOP
from kinematics.errors import InvalidInputError

from .export._atomic import atomic_write_bytes, atomic_write_text
from .plan import Plan

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from kinematics.cell import Cell

    from .mandrels import Mandrel
    from .paths import Course
    from .pipeline import CourseResult

__all__ = ["PlanMargins", "plan_margins", "Coverage", "coverage", "spanned_region", "Report", "write_report",
           "FIGURES", "WRIST_STOP_DEG", "StatusRow", "status_rows"]

WRIST_STOP_DEG = math.degrees(WRIST_STOP)  # the Fanuc stops for |J5| <= 3.5 deg (thesis §7.3)
#: the PNGs of a report, by key
FIGURES = {"courses": "courses.png", "joints": "joints.png", "margins": "margins.png",
           "platform": "platform.png", "coverage": "coverage.png"}


class PlanMargins(NamedTuple):
    """Margins of a plan at every sample (positive = safe), at the report's edge units.

    Attributes:
        joint_limit_deg: ``(N,)`` distance of the closest robot joint to its limit (controller convention)
            [deg].
        wrist_deg: ``(N,)`` |J5| minus the wrist stop 3.5° [deg].
        crank_deg: ``(N,)`` the crank range left, 0.9948 rad − max |θ_i| [deg].
        speed_pct: ``(N,)`` the fastest robot joint's speed in % of its limit.
        closest_joint: ``(N,)`` 1-based index of the robot joint closest to its limit.
    """

    joint_limit_deg: np.ndarray
    wrist_deg: np.ndarray
    crank_deg: np.ndarray
    speed_pct: np.ndarray
    closest_joint: np.ndarray


def plan_margins(plan: Plan, cell: Cell) -> PlanMargins:
    """The :class:`PlanMargins` of ``plan`` on ``cell``."""
    J = cell.robot.controller_from_dh(plan.q)
    lim = cell.robot.limits
    d = np.minimum(J - lim.lower, lim.upper - J)
    speed = np.zeros(plan.n)
    if plan.n > 1:
        v = np.abs(np.gradient(J, plan.t, axis=0)) / lim.velocity
        speed = 100.0 * v.max(axis=1)
    return PlanMargins(
        joint_limit_deg=np.rad2deg(d.min(axis=1)),
        wrist_deg=np.rad2deg(np.abs(J[:, 4])) - WRIST_STOP_DEG,
        crank_deg=np.rad2deg(cell.platform.params.theta_limit - np.abs(plan.theta).max(axis=1)),
        speed_pct=speed,
        closest_joint=d.argmin(axis=1) + 1,
    )


class Coverage(NamedTuple):
    """How the planned courses cover the mandrel: per face of a mesh of the mandrel.

    Attributes:
        points: ``(F, 3)`` [m] face centroids, mandrel (chuck) frame.
        count: ``(F,)`` number of course bands covering each face (:func:`planner.coverage.band_counts`).
        in_region: ``(F,)`` the face is covered, or lies between its two nearest courses (their closest
            points on opposite sides, the farther within 1.5 ``width``): the part of the ply the planned
            courses span, where a face not covered is a gap.
        area: ``(F,)`` [m^2] face areas.
        width: course width [m].
        covered_fraction: area share of the region covered at least once.
        overlap_fraction: area share of the region covered twice or more.
    """

    points: np.ndarray
    count: np.ndarray  # type: ignore[assignment]  # shadows tuple.count, as the field always has
    in_region: np.ndarray
    area: np.ndarray
    width: float
    covered_fraction: float
    overlap_fraction: float


def spanned_region(
    points: np.ndarray, count: np.ndarray, centre_lines: Sequence[np.ndarray], width: float
) -> np.ndarray:
    """``(K,)`` bool: covered, or between the two nearest courses (see :attr:`Coverage.in_region`)."""
    from scipy.spatial import cKDTree

    P = np.asarray(points, dtype=float)
    in_region = np.asarray(count) >= 1
    if len(centre_lines) < 2:
        return in_region
    dists: list[np.ndarray] = []
    feet: list[np.ndarray] = []
    for c in centre_lines:
        c = np.asarray(c, dtype=float)
        seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
        k = np.maximum(1, np.ceil(seg / (width / 32)).astype(int))
        dense = np.vstack(
            [
                c[i] + np.linspace(0, 1, k[i], endpoint=False)[:, None] * (c[i + 1] - c[i])
                for i in range(len(c) - 1)
            ]
            + [c[-1:]]
        )
        d, j = cKDTree(dense).query(P)
        dists.append(d)
        feet.append(dense[j])
    D, F = np.array(dists), np.array(feet)
    order = np.argsort(D, axis=0)[:2]
    cols = np.arange(len(P))
    v1, v2 = F[order[0], cols] - P, F[order[1], cols] - P
    return in_region | ((np.einsum("ij,ij->i", v1, v2) < 0) & (D[order[1], cols] <= 1.5 * width))


def coverage(
    mandrel: Mandrel,
    courses: Sequence[Course],
    width: float,
    placement: Sequence[float] | None = None,
    resolution: float = 0.004,
) -> Coverage:
    """Coverage of ``mandrel`` by ``courses`` (:class:`planner.paths.Course`, mandrel geometry frame) of
    ``width`` [m], on a mesh of edge ~``resolution`` [m]; ``placement`` (x, y, z [m], α, β, γ [rad]) puts
    the geometry in the mandrel frame for the returned points. Band counts by
    :func:`planner.coverage.band_counts`."""
    from .coverage import band_counts

    if not width > 0:
        raise InvalidInputError(f"width must be > 0 [m], got {width!r}")
    if not courses:
        raise InvalidInputError("coverage: no courses")
    mesh = mandrel.to_mesh(resolution)
    count = np.asarray(band_counts(mandrel, mesh, courses, float(width)))
    C = np.asarray(mesh.triangles_center, dtype=float)
    area = np.asarray(mesh.area_faces, dtype=float)
    region = spanned_region(C, count, [c.points for c in courses], width)
    if placement is not None and np.any(np.asarray(placement) != 0):
        from kinematics.transforms import T_from_pose

        T = T_from_pose(np.asarray(placement, dtype=float))
        C = C @ T[:3, :3].T + T[:3, 3]
    a_in = max(float(area[region].sum()), 1e-300)
    return Coverage(
        C,
        count,
        region,
        area,
        float(width),
        float(area[region & (count >= 1)].sum() / a_in),
        float(area[region & (count >= 2)].sum() / a_in),
    )


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote: ``html`` (the page) and ``pngs`` (figure key -> path)."""

    html: Path | None
    pngs: dict[str, Path] = field(default_factory=dict)
    coverage: Coverage | None = None


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _surface_in_mandrel_frame(
    mandrel: Mandrel, placement: Sequence[float] | None, n: int, seed: int
) -> np.ndarray:
    from kinematics.transforms import T_from_pose

    pts = mandrel.sample(n, seed=seed).points
    if placement is not None and np.any(np.asarray(placement) != 0):
        T = T_from_pose(np.asarray(placement, dtype=float))
        pts = pts @ T[:3, :3].T + T[:3, 3]
    return pts


def _fmt(x: Any, nd: int = 3) -> str:
    if isinstance(x, (float, np.floating)):
        return f"{x:.{nd}f}"
    return html.escape(str(x))


def write_report(
    out_dir: str | Path,
    plans: Sequence[Plan],
    cell: Cell,
    *,
    title: str = "coafp plan",
    mandrel: Mandrel | None = None,
    placement: Sequence[float] | None = None,
    courses: Sequence[Course] | None = None,
    summary: dict[str, Any] | None = None,
    html_page: bool = True,
    figures: bool = True,
    surface_samples: int = 6000,
    seed: int = 0,
    results: Sequence[CourseResult] | None = None,
    withheld: dict[str, dict[str, str]] | None = None,
    view: bool = True,
) -> Report:
    """Write the PNGs of :data:`FIGURES` and ``report.html`` for the plans of one job into ``out_dir``.

    ``mandrel`` (a :class:`planner.mandrels.Mandrel`, with ``placement`` = its pose in the mandrel frame,
    x, y, z [m], α, β, γ [rad]) adds the surface to the course figure; with the plans' ``courses``
    (mandrel geometry frame, width from ``plans[0].meta["course_width_m"]``) it also makes the coverage map.
    ``summary`` is shown as a key/value table. The page opens with the status of every course: ``results``
    (:class:`planner.pipeline.CourseResult`, failed courses included) or, without them, each plan's typed
    check (:attr:`Plan.check`), with the first violation and the exports ``withheld`` (course -> format ->
    why). ``view`` adds the interactive 3D cell view (:mod:`planner.view`). Returns what was written.
    """
    if not plans:
        raise InvalidInputError("write_report: no plans")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    from .figures.plan import fig_courses, fig_coverage, fig_joints, fig_margins, fig_platform

    margins = [plan_margins(p, cell) for p in plans]
    surface = None
    cov = None
    if mandrel is not None:
        surface = _surface_in_mandrel_frame(mandrel, placement, surface_samples, seed)
        width = float(plans[0].meta.get("course_width_m") or 0.0)
        if width > 0 and courses:
            cov = coverage(mandrel, courses, width, placement)
    figs: dict[str, bytes] = {}
    figs["courses"] = _png(fig_courses(plans, surface[::2] if surface is not None else None))
    figs["joints"] = _png(fig_joints(plans, cell))
    figs["margins"] = _png(fig_margins(plans, margins))
    figs["platform"] = _png(fig_platform(plans, cell))
    if cov is not None:
        figs["coverage"] = _png(fig_coverage(cov))
    pngs: dict[str, Path] = {}
    if figures:
        for k, data in figs.items():
            pngs[k] = atomic_write_bytes(out_dir / FIGURES[k], data)
    page = None
    if html_page:
        scene = None
        if view:
            from .view import view_div

            scene = view_div(plans, cell, mandrel=mandrel, placement=placement)
        page = atomic_write_text(
            out_dir / "report.html",
            _html(
                title, plans, cell, margins, figs, cov, summary, status_rows(plans, results, withheld), scene
            ),
        )
    return Report(page, pngs, cov)


class StatusRow(NamedTuple):
    """One course's line of the report's status table."""

    course: str
    status: str  # ok | infeasible | failed
    first: str  # the first violation (or the failure), "" when ok
    n_violations: int
    withheld: str  # the exports not written and why, "" when none


def status_rows(
    plans: Sequence[Plan],
    results: Sequence[CourseResult] | None = None,
    withheld: dict[str, dict[str, str]] | None = None,
) -> list[StatusRow]:
    """The status of every course, from the typed checks (:attr:`Plan.check`): one row per result when the
    pipeline's ``results`` are given (failed courses, without a plan, too), else one per plan."""
    withheld = withheld or {}
    by_name = {str(p.meta.get("course", i)): p for i, p in enumerate(plans)}

    def row(name: str, plan: Plan | None, failed: str = "") -> StatusRow:
        w = "; ".join(f"{k}: {v}" for k, v in withheld.get(name, {}).items())
        if plan is None:
            return StatusRow(name, "failed", failed or "no plan", 0, w)
        chk = plan.check
        if plan.feasible:
            return StatusRow(name, "ok", "", 0, w)
        first = (
            chk.first.describe()
            if chk is not None and chk.first is not None
            else "the plan was never checked"
        )
        return StatusRow(name, "infeasible", first, chk.n_violations if chk is not None else 0, w)

    if results is None:
        return [row(n, p) for n, p in by_name.items()]
    return [row(r.name, by_name.get(r.name), r.message if r.status == "failed" else "") for r in results]


_STATUS_STYLE = {
    "ok": "background:#d7f5d7",
    "infeasible": "background:#ffd9cc;font-weight:bold",
    "failed": "background:#ffb3b3;font-weight:bold",
}


def _status_table(rows: Sequence[StatusRow]) -> str:
    n_bad = sum(r.status != "ok" for r in rows)
    head = ("course", "status", "first violation", "violations", "exports withheld")
    body = "".join(
        f'<tr class="status-{r.status}"><td>{_fmt(r.course)}</td><td style="{_STATUS_STYLE[r.status]}">'
        f"{_fmt(r.status)}</td><td>{_fmt(r.first)}</td><td>{r.n_violations}</td><td>{_fmt(r.withheld)}</td></tr>"
        for r in rows
    )
    verdict = (
        f'<p class="verdict" style="{_STATUS_STYLE["infeasible"]};padding:6px">{n_bad} of {len(rows)} '
        f"course(s) not ok: no runnable program is written for them.</p>"
        if n_bad
        else f'<p class="verdict" style="{_STATUS_STYLE["ok"]};padding:6px">all {len(rows)} course(s) ok.</p>'
    )
    return (
        f'<h2>Status</h2>{verdict}<table id="status"><tr>'
        + "".join(f"<th>{h}</th>" for h in head)
        + "</tr>"
        + body
        + "</table>"
    )


def _html(
    title: str,
    plans: Sequence[Plan],
    cell: Cell,
    margins: Sequence[PlanMargins],
    figs: dict[str, bytes],
    cov: Coverage | None,
    summary: dict[str, Any] | None,
    status: Sequence[StatusRow] = (),
    scene: str | None = None,
) -> str:
    rows = []
    for p, m in zip(plans, margins):
        issues = p.meta.get("issues") or []
        rows.append(
            "<tr>"
            + "".join(
                f"<td>{c}</td>"
                for c in (
                    _fmt(p.meta.get("course", "-")),
                    _fmt(p.meta.get("method", "-")),
                    p.n,
                    _fmt(p.duration, 2),
                    _fmt((p.s[-1] - p.s[0]) * 1e3, 1),
                    _fmt(float(m.joint_limit_deg.min()), 2),
                    f"J{int(m.closest_joint[int(np.argmin(m.joint_limit_deg))])}",
                    _fmt(float(m.wrist_deg.min()), 2),
                    _fmt(float(m.crank_deg.min()), 2),
                    _fmt(float(m.speed_pct.max()), 1),
                    _fmt(float(np.abs(p.pose - cell.pose_home)[:, :3].max() * 1e3), 2),
                    len(issues),
                )
            )
            + "</tr>"
        )
    head = (
        "course",
        "method",
        "samples",
        "duration [s]",
        "length [mm]",
        "min joint-limit margin [deg]",
        "closest joint",
        "min |J5| − 3.5° [deg]",
        "min crank margin [deg]",
        "max joint speed [%]",
        "max platform offset [mm]",
        "issues",
    )
    table = "<table><tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>" + "".join(rows) + "</table>"
    kv = dict(summary or {})
    kv.setdefault("cell", cell.name)
    kv.setdefault("plans", len(plans))
    kv.setdefault("total duration [s]", round(sum(p.duration for p in plans), 3))
    if cov is not None:
        kv["coverage of the ply region"] = (
            f"{100 * cov.covered_fraction:.1f} % (overlap {100 * cov.overlap_fraction:.1f} %)"
        )
    kvt = (
        "<table>"
        + "".join(f"<tr><th>{html.escape(str(k))}</th><td>{_fmt(v)}</td></tr>" for k, v in kv.items())
        + "</table>"
    )
    issue_rows = []
    for p in plans:
        for it in (p.meta.get("issues") or [])[:50]:
            issue_rows.append(
                f"<tr><td>{_fmt(p.meta.get('course', '-'))}</td>"
                + "".join(f"<td>{_fmt(it.get(k, '-'))}</td>" for k in ("index", "kind", "joint", "value"))
                + "</tr>"
            )
    issues = (
        (
            "<h2>Issues</h2><table><tr><th>course</th><th>waypoint</th><th>kind</th><th>joint</th><th>value</th>"
            "</tr>" + "".join(issue_rows) + "</table>"
        )
        if issue_rows
        else "<p>No waypoint issues.</p>"
    )
    captions = {
        "courses": "Courses on the mandrel",
        "joints": "Joint trajectories, limits shaded",
        "margins": "Margins along the courses",
        "platform": "Platform offsets",
        "coverage": "Coverage map",
    }
    imgs = "".join(
        f'<figure><img alt="{captions[k]}" src="data:image/png;base64,{base64.b64encode(v).decode()}"/>'
        f"<figcaption>{captions[k]}</figcaption></figure>"
        for k, v in figs.items()
    )
    style = (
        "body{font-family:sans-serif;margin:2em;max-width:1300px}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #bbb;padding:3px 8px;font-size:13px;text-align:left}th{background:#eee}"
        "img{max-width:100%}figure{margin:1.5em 0}figcaption{color:#555}"
    )
    view = f"<h2>3D cell view</h2>{scene}" if scene else ""
    return (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<style>{style}</style></head><body><h1>{html.escape(title)}</h1>{_status_table(status)}{kvt}"
        f"<h2>Plans</h2>{table}{issues}{view}<h2>Figures</h2>{imgs}</body></html>\n"
    )
