"""The largest bowl the cell can lay (thesis §3.4.2, Fig. 3.10, the Denso VP6242G cell).

Courses (the thesis's decomposition of the bowl, §6.4.2): on the flat **rim**, parallel lines across the
annulus, centred on the bowl's axis, running towards the robot (an assumption), with the spindle still at one
phase for the whole layer; on the curved **shell**, hoops one course width apart, each laid by one spindle
turn while the roller holds still at ``contact_azimuth`` round the spindle axis from the robot-facing
direction (an assumption: the thesis does not say where the roller touches; 0 is the robot-facing point,
the worst azimuth for a robot that has to reach over the bowl's near rim).

Three set-ups:

- ``stationary``: rule-based, the platform at the cell's stationary pose (``cells.toml``);
- ``thesis_offset``: rule-based, the stationary pose with the §3.4.2 offset: "rotating O_P about X by 4°,
  translating it by 13 mm along y, 8 mm in z" — chapter 3 writes y up, so in z up (the one mapping,
  :func:`kinematics.transforms.from_chapter3_offset`) a 13 mm lift, 8 mm along −y and 4° about X;
- ``nlp``: the CasADi/IPOPT decomposition, the platform free to move, started from the rule-based plan
  (through the global start when that is infeasible, :mod:`planner.decompose.global_start`).

A radius R is feasible under a **criterion**:

- ``thesis`` (§3.4.2's "limitation of the AFP system's workspace"): every waypoint reached by the robot
  (its wrist centre inside its reach) and every crank inside ±0.9948 rad; the robot's joint limits and wrist
  are not part of it;
- ``strict``: also every joint inside the Denso's own limits, the platform legs off tangency
  (sqrt(D)/L >= 0.01), and the Denso's wrist: |J5| >= ``STRICT_WRIST`` (1°, an assumption: the Denso has
  no Fanuc-style 3.5° stop zone; what it cannot do is move through the wrist singularity) at waypoints where
  the arm moves — on a hoop the robot stands still and its J5 does not matter.

The NLP keeps its own (stricter) safe set (:data:`NLP_OPTIONS`); every NLP plan is re-checked under both
criteria. Radii are scanned in ``step`` (1 mm); the scan reports the largest feasible R, the largest R with
no infeasible radius below it, the holes, and the **binding** constraint: the first violation (course,
waypoint, kind, joint, amount) at the first infeasible radius above the largest feasible one.

Usage: ``python -m experiments.bowl_radius [--json] [--criterion thesis|strict] [--out DIR]``; the JSON last
line holds ``stationary_mm``, ``thesis_offset_mm``, ``nlp_mm`` (largest R under the criterion; the NLP's
can be the scan's upper end, ``scan_mm`` = [start, stop, step, NLP step]), the no-hole radii, the holes,
``binding``, the strict re-check of the NLP plans, the rule-based radii under the other criterion, and the
cell's layout.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from constraints.platform_singularity import tangency_margins
from kinematics import Cell
from kinematics.errors import InvalidInputError
from kinematics.transforms import from_chapter3_offset
from planner.decompose import (
    InfeasiblePlanError,
    NlpOptions,
    SolveStats,
    optimal,
    rule_based,
    task_from_frames,
)
from planner.decompose.result import Decomposition, TaskTrajectory
from planner.decompose.rule_based import _azimuth_of_robot
from planner.mandrels import Bowl

THESIS_OFFSET = from_chapter3_offset()  # z up: (0, -8, +13) mm, +4° about X (§3.4.2, chapter 3 is y up)
COURSE_WIDTH = 8 * 3.175e-3  # 8 tows of 1/8" (assumption: the thesis's bowl course width is not given)
STRICT_WRIST = math.radians(1.0)  # assumption: the Denso's wrist keeps 1° off its singularity while moving
MIN_TANGENCY = 0.01  # strict: sqrt(D)/L of every leg (the NLP's min_tangency)
MODES = ("stationary", "thesis_offset", "nlp")
CRITERIA = ("thesis", "strict")


def _frames(points: np.ndarray, tangents: np.ndarray, normals: np.ndarray) -> np.ndarray:
    z = -normals / np.linalg.norm(normals, axis=1, keepdims=True)
    x = tangents - np.sum(tangents * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T = np.zeros((len(points), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, np.cross(z, x), z, points, 1.0
    return T


def bowl_courses(
    bowl: Bowl, width: float = COURSE_WIDTH, n_hoop: int = 36, n_line: int = 12
) -> list[TaskTrajectory]:
    """Rim lines (centred on the axis) and shell hoops of ``bowl`` as task trajectories (mandrel frame)."""
    R, w = bowl.radius, bowl.rim_width
    courses: list[TaskTrajectory] = []
    # shell hoops: meridian points from the rim's edge to near the apex, one course width apart
    h = bowl.depth
    rs = bowl.shell_radius
    zc = h - rs
    g0 = np.arctan2(-zc, R)
    arc = rs * (np.pi / 2 - g0)
    for k, a in enumerate(np.arange(0.5 * width, arc - 0.5 * width, width)):
        g = g0 + a / rs
        rho, zz = rs * np.cos(g), zc + rs * np.sin(g)
        t = np.linspace(0, 2 * np.pi, n_hoop, endpoint=False)
        p = np.stack([rho * np.cos(t), rho * np.sin(t), np.full_like(t, zz)], 1)
        sp = bowl.project(p)
        tan = np.stack([-np.sin(t), np.cos(t), 0 * t], 1)
        s = rho * t
        courses.append(task_from_frames(s, _frames(sp.points, tan, sp.normals), f"hoop{k}"))
    # rim lines along y across the flat annulus at x = const, centred: the line positions are symmetric about
    # the axis (an odd count has a line through it), covering [-(R + w), R + w] with the course width
    inner = R + bowl.fillet + 1e-3
    n_lines = int(math.ceil(2 * (R + w) / width))
    xs = (np.arange(n_lines) - 0.5 * (n_lines - 1)) * width
    for k, x in enumerate(xs):
        y_out = np.sqrt(max((R + w) ** 2 - x * x, 0.0))
        if y_out < 2e-3:
            continue
        segs = (
            [(-y_out, y_out)]
            if abs(x) >= inner
            else [(-y_out, -np.sqrt(inner**2 - x * x)), (np.sqrt(inner**2 - x * x), y_out)]
        )
        for j, (y0, y1) in enumerate(segs):
            if y1 - y0 < 2e-3:
                continue
            y = np.linspace(y0, y1, n_line)
            p = np.stack([np.full_like(y, x), y, 0 * y], 1)
            tan = np.tile([0.0, 1.0, 0.0], (len(y), 1))
            nrm = np.tile([0.0, 0.0, 1.0], (len(y), 1))
            courses.append(task_from_frames(y - y0, _frames(p, tan, nrm), f"rim{k}.{j}"))
    return courses


# The NLP's safe set: no extra joint/crank margins, the wrist 3.6° off (stricter than both criteria).
NLP_OPTIONS = NlpOptions(
    joint_margin=0.0,
    crank_margin=0.0,
    wrist_margin=np.deg2rad(3.6),
    elbow_margin=0.005,
    shoulder_margin=0.01,
    min_tangency=0.01,
)


@dataclass(frozen=True)
class Violation:
    """One place a plan leaves a criterion's safe set (amount in rad, or m for tangency/reach)."""

    course: str
    waypoint: int
    kind: str  # reach | joint | wrist | crank | tangency | nlp
    joint: str | None
    amount: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "course": self.course,
            "waypoint": self.waypoint,
            "kind": self.kind,
            "joint": self.joint,
            "amount": round(float(self.amount), 6),
        }


def violations(d: Decomposition, cell: Cell, criterion: str) -> list[Violation]:
    """Every violation of ``criterion`` by the decomposition ``d`` (worst first within each kind)."""
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    name = d.task.name
    out = [Violation(name, i.index, "reach", None, 0.0) for i in d.issues if i.kind == "out_of_reach"]
    lim = cell.platform.params.theta_limit
    th = np.abs(d.theta)
    for i, j in zip(*np.nonzero(th > lim)):
        out.append(Violation(name, int(i), "crank", f"crank{j + 1}", float(th[i, j] - lim)))
    if criterion == "strict":
        robot = cell.robot
        J = robot.controller_from_dh(d.q)
        ex = np.maximum(robot.limits.lower - J, J - robot.limits.upper)
        unreachable = {v.waypoint for v in out if v.kind == "reach"}
        for i, j in zip(*np.nonzero(ex > 1e-9)):
            if int(i) not in unreachable:
                out.append(Violation(name, int(i), "joint", f"J{j + 1}", float(ex[i, j])))
        dq = np.abs(np.diff(d.q, axis=0)).max(axis=1) if d.task.n > 1 else np.zeros(0)
        moving = np.zeros(d.task.n, bool)
        moving[1:] |= dq > 1e-9
        moving[:-1] |= dq > 1e-9
        for i in np.nonzero(moving & (np.abs(J[:, 4]) < STRICT_WRIST))[0]:
            if int(i) not in unreachable:
                out.append(Violation(name, int(i), "wrist", "J5", float(STRICT_WRIST - abs(J[i, 4]))))
        for i in range(d.task.n):
            try:
                m = tangency_margins(cell.platform, d.pose[i], MIN_TANGENCY).value
            except Exception:  # a leg out of reach: a tangency passed
                m = np.full(6, -MIN_TANGENCY)
            for j in np.nonzero(m < 0)[0]:
                out.append(Violation(name, i, "tangency", f"leg{j + 1}", float(-m[j])))
    return sorted(out, key=lambda v: (v.kind != "reach", -v.amount))


@dataclass
class Setup:
    """What :func:`feasible` plans with (every field an experiment parameter)."""

    criterion: str = "thesis"
    contact_azimuth: float = math.radians(15.0)  # assumption, see the module docstring
    # rim lines run towards the robot (assumption): the spindle holds the lines' direction (mandrel y) at the
    # robot's azimuth; one phase for the whole layer, as in the thesis's rule-based plan (a second entry, 180°
    # round, would let each line be laid from the near side)
    rim_phases: tuple[float, ...] = (-0.5 * math.pi,)
    nlp_options: NlpOptions = field(default_factory=lambda: NLP_OPTIONS)


def stationary_pose(cell: Cell) -> np.ndarray:
    """The cell's stationary platform pose ``(6,)`` [m, rad] (``cells.toml``: home + ``stationary_offset``).
    """
    return cell.pose_stationary


def _rule(
    task: TaskTrajectory, cell: Cell, pose: np.ndarray, setup: Setup, criterion: str
) -> tuple[Decomposition, list[Violation]]:
    """The rule-based plan of one course (hoops: spindle follows at the contact azimuth; rim lines: the
    spindle still at each of ``setup.rim_phases``, the first that passes wins, else the least violating)."""
    if task.name.startswith("hoop"):
        d = rule_based(
            task, cell, platform_pose=pose, spindle="follow", contact_azimuth=setup.contact_azimuth
        )
        return d, violations(d, cell, criterion)
    best = None
    face = _azimuth_of_robot(cell, pose)
    for ph in setup.rim_phases:
        d = rule_based(task, cell, platform_pose=pose, spindle="fixed", phi0=face + ph)
        v = violations(d, cell, criterion)
        if not v:
            return d, v
        if best is None or len(v) < len(best[1]):
            best = (d, v)
    if best is None:
        raise InvalidInputError("setup.rim_phases: expected at least one phase, got none")
    return best


def feasible_detail(
    cell: Cell,
    radius: float,
    mode: str,
    setup: Setup | None = None,
) -> tuple[bool, Violation | None, dict[str, Any]]:
    """Can every course of a bowl of ``radius`` [m] be planned in ``mode`` under ``setup.criterion``?
    Returns (ok, the first violation, extra: for ``nlp`` the strict re-check and the starts used)."""
    setup = setup or Setup()
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    bowl = Bowl(radius=radius)
    base = stationary_pose(cell)
    pose = base + THESIS_OFFSET if mode == "thesis_offset" else base
    extra: dict[str, Any] = {"strict_violations": 0, "global_starts": 0, "nlp_courses": 0}
    for task in bowl_courses(bowl):
        d, v = _rule(task, cell, pose, setup, setup.criterion)
        if mode != "nlp":
            if v:
                return False, v[0], extra
            continue
        if not v and not violations(d, cell, "strict"):
            continue
        extra["nlp_courses"] += 1
        try:
            dn = optimal(task, cell, setup.nlp_options, warm_start=d)
        except InfeasiblePlanError as e:
            i, c, a = e.violations[0] if e.violations else (-1, "nlp", float("nan"))
            return False, Violation(task.name, int(i), "nlp", str(c), float(a)), extra
        st = dn.stats
        extra["global_starts"] += int(
            isinstance(st, SolveStats) and st.start is not None and st.start.won == "candidate"
        )
        vs = violations(dn, cell, "strict")
        extra["strict_violations"] += len(vs)
        if violations(dn, cell, setup.criterion):
            return False, violations(dn, cell, setup.criterion)[0], extra
    return True, None, extra


def feasible(cell: Cell, radius: float, mode: str, setup: Setup | None = None) -> bool:
    """Can every course of a bowl of ``radius`` [m] be planned in ``mode``? (see :func:`feasible_detail`)"""
    return feasible_detail(cell, radius, mode, setup)[0]


def radius_scan(
    cell: Cell,
    mode: str,
    start: float = 0.03,
    stop: float = 0.14,
    step: float = 1e-3,
    give_up: int = 8,
    setup: Setup | None = None,
) -> dict[str, Any]:
    """Scan radii ``start, start + step, …`` [m] (stops after ``give_up`` infeasible radii in a row).

    Returns ``best`` (largest feasible R [m]), ``no_hole`` (largest R with every scanned radius below it
    feasible), ``holes`` (infeasible radii below ``best``), ``binding`` (the first violation at the first
    infeasible radius above ``best``, as a dict with its radius), ``strict_violations`` (NLP plans re-checked
    under the strict criterion: violations summed over the scan's feasible radii) and ``global_starts``."""
    best, no_hole, failed, streak = float("nan"), float("nan"), [], 0
    first_fail: dict[str, Any] | None = None
    strict, gstarts = 0, 0
    hole_seen = False
    for r in np.arange(start, stop + 0.5 * step, step):
        r = round(float(r), 6)
        ok, v, extra = feasible_detail(cell, r, mode, setup)
        if ok:
            best, streak = r, 0
            first_fail = None
            strict += extra["strict_violations"]
            gstarts += extra["global_starts"]
            if not hole_seen:
                no_hole = r
        else:
            failed.append(r)
            hole_seen = True
            streak += 1
            if first_fail is None:
                first_fail = {"radius_mm": round(1e3 * r, 1), **(v.as_dict() if v else {})}
            if streak >= give_up:
                break
    return {
        "best": best,
        "no_hole": no_hole,
        "holes": [r for r in failed if r < best],
        "binding": first_fail,
        "strict_violations": strict,
        "global_starts": gstarts,
    }


def layout(cell: Cell) -> dict[str, Any]:
    """The cell's placements as in ``cells.toml`` (mm, deg)."""
    from kinematics.transforms import pose_from_T

    def mmdeg(T: np.ndarray) -> list[float]:
        p = pose_from_T(T)
        return [round(float(v), 3) for v in np.r_[1e3 * p[:3], np.rad2deg(p[3:])]]

    return {
        "cell": cell.name,
        "world_robot": mmdeg(cell.T_world_robot),
        "world_platform": mmdeg(cell.T_world_platform),
        "top_mandrel": mmdeg(cell.T_top_mandrel),
        "flange_roller": mmdeg(cell.T_flange_roller),
        "stationary_offset": [
            round(float(v), 4)
            for v in np.r_[
                1e3 * (cell.pose_stationary - cell.pose_home)[:3],
                np.rad2deg((cell.pose_stationary - cell.pose_home)[3:]),
            ]
        ],
    }


def run(
    out_dir: str | Path = "results/bowl_radius",
    figures: bool = True,
    cell: Cell | None = None,
    setup: Setup | None = None,
    start: float = 0.03,
    stop: float = 0.14,
    step: float = 1e-3,
    nlp_step: float | None = None,
) -> dict[str, Any]:
    """The three set-ups' radii under ``setup.criterion`` (and the rule-based ones under the other
    criterion too); writes ``table.md``, ``results.json`` and a figure to ``out_dir``."""
    cell = cell or Cell.denso_bowl()
    setup = setup or Setup()
    other = Setup(**{**setup.__dict__, "criterion": "strict" if setup.criterion == "thesis" else "thesis"})
    res: dict[str, Any] = {
        "criterion": setup.criterion,
        "contact_azimuth_deg": round(math.degrees(setup.contact_azimuth), 3),
        "scan_mm": [
            round(1e3 * start, 1),
            round(1e3 * stop, 1),
            round(1e3 * step, 1),
            round(1e3 * (nlp_step or step), 1),
        ],
    }
    scans: dict[str, Any] = {}
    for m in MODES:
        sc = radius_scan(cell, m, start, stop, (nlp_step or step) if m == "nlp" else step, setup=setup)
        scans[m] = sc
        res[f"{m}_mm"] = round(1e3 * sc["best"], 1)
        res[f"{m}_no_hole_mm"] = round(1e3 * sc["no_hole"], 1)
    res["holes_mm"] = {m: [round(1e3 * g, 1) for g in scans[m]["holes"]] for m in MODES}
    res["binding"] = {m: scans[m]["binding"] for m in MODES}
    res["nlp_strict_violations"] = scans["nlp"]["strict_violations"]
    res["nlp_global_starts"] = scans["nlp"]["global_starts"]
    res[f"{other.criterion}_criterion"] = {}
    for m in MODES[:2]:
        sc = radius_scan(cell, m, start, stop, step, setup=other)
        res[f"{other.criterion}_criterion"][f"{m}_mm"] = round(1e3 * sc["best"], 1)
        res[f"{other.criterion}_criterion"][f"{m}_no_hole_mm"] = round(1e3 * sc["no_hole"], 1)
        res[f"{other.criterion}_criterion"][f"{m}_binding"] = sc["binding"]
    res["layout"] = layout(cell)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(res, indent=2))
    (out / "table.md").write_text(table(res))
    if figures:
        _figure(res, out / "bowl_radius.png")
    return res


def table(res: dict[str, Any]) -> str:
    """Markdown table of :func:`run`'s result."""
    thesis = {"stationary": 62, "thesis_offset": 75, "nlp": None}
    names = {
        "stationary": "platform still (rule-based)",
        "thesis_offset": "thesis offset 13 mm lift / 8 mm / 4° (rule-based)",
        "nlp": "NLP, platform free",
    }
    rows = [
        f"criterion: {res['criterion']}; hoop contact azimuth {res['contact_azimuth_deg']}°",
        "",
        "| set-up | largest R [mm] | largest R, no hole below [mm] | thesis [mm] | holes [mm] "
        "| binding at the next radius |",
        "|---|---|---|---|---|---|",
    ]
    for m in MODES:
        b = res["binding"][m]
        bind = (
            "-"
            if not b
            else f"{b.get('kind')} {b.get('joint') or ''} ({b.get('course')}, waypoint {b.get('waypoint')}, "
            f"R = {b['radius_mm']} mm)"
        )
        t = thesis[m]
        rows.append(
            f"| {names[m]} | {res[f'{m}_mm']} | {res[f'{m}_no_hole_mm']} | {'' if t is None else t} | "
            f"{', '.join(map(str, res['holes_mm'][m])) or '-'} | {bind} |"
        )
    return "\n".join(rows) + "\n"


def _figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.bar(MODES, [res[f"{n}_mm"] for n in MODES], color=["#888", "#4a7", "#36c"], label="coafp")
    ax.scatter(MODES[:2], [62, 75], color="k", marker="_", s=600, zorder=3, label="thesis §3.4.2")
    ax.set_ylabel("largest bowl radius R [mm]")
    ax.set_title(f"Bowl radius the Denso cell can lay ({res['criterion']} criterion)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Largest bowl radius (thesis §3.4.2)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last line")
    ap.add_argument("--out", default="results/bowl_radius")
    ap.add_argument("--criterion", choices=CRITERIA, default="thesis")
    ap.add_argument("--contact-azimuth", type=float, default=15.0, help="hoop contact azimuth [deg]")
    ap.add_argument("--stop", type=float, default=140.0, help="largest radius scanned [mm]")
    ap.add_argument(
        "--nlp-step", type=float, default=5.0, help="NLP scan step [mm] (holes are resolved at this step)"
    )
    args = ap.parse_args(argv)
    setup = Setup(criterion=args.criterion, contact_azimuth=math.radians(args.contact_azimuth))
    res = run(args.out, setup=setup, stop=args.stop * 1e-3, nlp_step=args.nlp_step * 1e-3)
    if not args.json:
        print((Path(args.out) / "table.md").read_text())
    print(json.dumps(res))


if __name__ == "__main__":
    main()
