"""Policies compared: no correction vs. the thesis's rule-based offsets vs. QP offsets (online, on the
rule-based plan) vs. the NLP decomposition (offline, run without correction), over randomised courses on the
Y-shape (Fanuc cell) and the bowl (Denso cell).

``python -m experiments.policies [--json] [--out results/policies] [--seed 0] [--courses 24] [--quick]``

Courses (deterministic from the seed): half on the Y-shape — a constant-angle course over a random route
(A->B, B->C, A->C) from a random point and azimuth on its start branch, at a random placement angle in
±50°, 0.35 m long; half on the bowl of a random radius 55 … 75 mm (around the 62 mm the thesis's still
platform reaches) — a constant-angle course at 60 … 90° to the axis from a random point on the shell,
cut where it first comes within ``POLE_CLEARANCE`` (5 mm) of the axis: a constant angle to the axis is a
loxodrome that spirals into the pole, and the path generator (whose degenerate-reference test is at 1e-9)
kept marching on the spot there, the lay-up direction whirling — 7 of the 12 bowl courses of seed 0 were
such, and their plans needed J6 600 … 2600° past its limit (a course no machine lays). Each is decomposed
the thesis's way (platform at home, spindle follows, robot by IK) and timed at
50 mm/s; a course is redrawn while that plan starts outside the robot's reach or limits (in its first
20 %: nothing online can start it), so every course begins laying and any trouble comes on the way. The
plan is run in the simulator with each online policy. The NLP decomposes the same task
offline (warm-started from the rule-based split) and its plan is run with no correction; an NLP that
finds no feasible plan counts as not completed.

Per run: ``completed`` (no stop of the Fanuc, no unreachable pose), the largest relative position error of
the roller on the mandrel [mm] and the platform's largest excursion from its home pose [mm] (what the
offsets, or the NLP, moved it). The summary gives, per policy, the number completed and the medians over
the courses. The last printed line (``--json``) is ``{"courses", "completed": {"none", "rule", "qp",
"nlp"}, "median_rel_pos_err_mm": {...}, "median_platform_excursion_mm": {...}}``. Each row also has the
rule plan's ``diagnosis`` (:func:`diagnose`), the stopping joint (``fault_joint``) and, for the NLP, its own
verdict ``feasible`` and the timed plan's smallest |J5|.

Why the online policies rescue no course (seed 0, 24 courses): every course that ``none`` fails is one whose
rule-based plan itself leaves the safe set part-way (from 29 … 96 % of the course), by more than an offset
reacting at a trigger can take back:

- bowl (6 of 12): the plan's J5 changes sign — the wrist goes *through* the singularity. The thesis's wrist
  rule rotates the platform about joint 5's axis, which only shifts q5 by 4°, so it cannot avoid a crossing
  and the robot still stops in the zone; the QP's detour around the pole swings J4 and stops at J4's limit
  (3) or still enters the wrist zone (3). The NLP plans 5 of them with 7 … 17 mm of platform excursion
  over the whole course; its 6th plan keeps |J5| >= 4° at the waypoints but its timed plan dips to 0.4°
  between the first two, and the simulated robot stops there (a limit of waypoint-only constraints);
- Y-shape (4 of 12): a joint runs past its limit near the end (J5 9.8°, J2 10.8°, J4 40.6° — more than the
  4° joint offset — and J5 2° with two unreachable waypoints); the rule stops at the same joint, the QP
  moves the platform only 0.4 … 4 mm there and stops at the same joint too. The NLP plans 3 of the 4
  (1.8 … 5.4 mm excursion) and finds no plan for the 4th (J5 9.8° past), infeasible for every method.

So what these courses need is a platform pose planned over the whole course (the NLP's), not a reaction at
the trigger. ``table.md`` gives the diagnosis per course ("why (rule plan)").
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from kinematics.cell import Cell
    from planner.decompose import Decomposition
    from planner.paths.course import Course
    from planner.simulate import SimLog, SimResult

OUT_DEFAULT = Path("results/policies")
POLICIES = ("none", "rule", "qp", "nlp")
LAYUP_SPEED = 0.05  # [m/s]
POLE_CLEARANCE = 0.005  # [m] bowl courses end this close to the mandrel axis (see bowl_course)


def y_course(rng: np.random.Generator, length: float, step: float) -> tuple[Course, dict[str, Any]]:
    """A random constant-angle course over a route of the Y-shape (see the module docstring)."""
    from planner.mandrels import YShape
    from planner.paths.constant_angle import constant_angle
    from planner.paths.plies import DEFAULT_ROUTES

    y = YShape()
    a, b = DEFAULT_ROUTES[int(rng.integers(len(DEFAULT_ROUTES)))]
    i = y.branch_index(a)
    t = float(rng.uniform(0.55, 0.9)) * float(y.lengths[i])
    phi = float(rng.uniform(0, 2 * math.pi))
    psi = float(rng.uniform(-50, 50))
    c = constant_angle(
        y,
        y.branch_point(a, t, phi),
        math.radians(psi),
        y.route_reference(a, b),
        length,
        step=step,
        name=f"Y {a}{b} {psi:+.0f}deg",
    )
    return c, {
        "mandrel": "yshape",
        "route": a + b,
        "start_t_mm": round(t * 1e3, 1),
        "start_phi_deg": round(math.degrees(phi), 1),
        "angle_deg": round(psi, 1),
    }


def bowl_course(rng: np.random.Generator, length: float, step: float) -> tuple[Course, dict[str, Any]]:
    """A random constant-angle course on the shell of a random bowl (see the module docstring)."""
    from planner.mandrels import Bowl
    from planner.paths.constant_angle import constant_angle

    R = float(rng.uniform(0.055, 0.075))
    bowl = Bowl(radius=R)
    pol = float(rng.uniform(0.25, 0.7)) * math.pi / 2  # polar angle of the start on the cap
    az = float(rng.uniform(0, 2 * math.pi))
    rs, zc = bowl.shell_radius, bowl.depth - bowl.shell_radius
    p = np.array(
        [rs * math.sin(pol) * math.cos(az), rs * math.sin(pol) * math.sin(az), zc + rs * math.cos(pol)]
    )
    p = bowl.project(p[None]).points[0]
    psi = float(rng.uniform(60, 90))
    name = f"bowl R{R * 1e3:.0f} {psi:.0f}deg"
    c = constant_angle(bowl, p, math.radians(psi), None, length, step=step, name=name)
    # A constant angle to the axis is a loxodrome: it spirals into the pole, and the march (whose
    # degenerate-reference test is at 1e-9) keeps turning on the spot there. Cut the course where it first
    # comes within POLE_CLEARANCE of the axis.
    r_axis = np.hypot(c.points[:, 0], c.points[:, 1])
    near = np.nonzero(r_axis < POLE_CLEARANCE)[0]
    cut = bool(near.size and near[0] >= 2)
    if cut:
        c = constant_angle(bowl, p, math.radians(psi), None, float(c.s[near[0] - 1]), step=step, name=name)
    return c, {
        "mandrel": "bowl",
        "radius_mm": round(R * 1e3, 1),
        "start_polar_deg": round(math.degrees(pol), 1),
        "start_az_deg": round(math.degrees(az), 1),
        "angle_deg": round(psi, 1),
        "cut_at_pole": cut,
        "stop": "pole" if cut else str(c.meta.get("stop")),
    }


def _excursion_mm(log: SimLog, home: np.ndarray) -> float:
    n = max(int(log.length), 1)
    return float(np.linalg.norm(log.pose[:n, :3] - home[:3], axis=1).max() * 1e3)


def _record(res: SimResult, home: np.ndarray) -> dict[str, Any]:
    m = res.metrics.to_json()
    joint = None if res.fault is None or res.fault.joint is None else f"J{res.fault.joint}"
    return {
        "completed": bool(m["completed"]),
        "fault": m["fault"],
        "fault_joint": joint,
        "stop_time_s": m["stop_time_s"],
        "max_rel_pos_err_mm": m["max_rel_pos_err_mm"],
        "max_rel_rot_err_deg": m["max_rel_rot_err_deg"],
        "platform_excursion_mm": round(_excursion_mm(res.log, home), 4),
    }


def _cell(kind: str) -> Cell:
    from kinematics.cell import Cell

    return Cell.default() if kind == "yshape" else Cell.denso_bowl()


def starts_inside(kind: str, course: Course) -> bool:
    """True when the rule-based plan of ``course`` is inside reach and limits over its first 20 %."""
    from constraints.safe_set import IssueKind
    from planner.decompose import rule_based, task_trajectory

    task = task_trajectory(course)
    rule = rule_based(task, _cell(kind))
    head = int(0.2 * task.n)
    return not any(i.index <= head and IssueKind(i.kind).blocking for i in rule.issues)


def diagnose(rule: Decomposition, cell: Cell) -> dict[str, Any]:
    """What stands in the way of the rule-based plan ``rule`` (a :class:`Decomposition`) on ``cell``.

    Returns ``{"beyond_deg": {joint: largest excursion past its limit [deg]}, "wrist_crossing": J5 changes
    sign, "min_abs_j5_deg", "out_of_reach": waypoints, "first_issue": fraction of the course at the first
    blocking issue (or None), "reason": one line}``. The online offsets move the platform only: a joint
    offset is at most ``RuleOptions.joint_offset`` (4 deg) and a J5 offset only shifts q5, so a plan past a
    limit by more than that, or one whose J5 changes sign, is beyond what the thesis's rule can undo.
    """
    from constraints.safe_set import WRIST_STOP, IssueKind
    from planner.online import RuleOptions

    robot = cell.robot
    J = np.rad2deg(robot.controller_from_dh(rule.q))
    lo, hi = np.rad2deg(robot.limits.lower), np.rad2deg(robot.limits.upper)
    past = np.maximum(lo - J, J - hi).max(axis=0)
    beyond = {f"J{j + 1}": round(float(v), 2) for j, v in enumerate(past) if v > 0}
    s5 = np.sign(J[:, 4])
    crossing = bool(np.any(s5[1:] * s5[:-1] < 0))
    oor = sum(i.kind == "out_of_reach" for i in rule.issues)
    blocking = [i.index for i in rule.issues if IssueKind(i.kind).blocking]
    first = round(min(blocking) / max(rule.task.n - 1, 1), 3) if blocking else None
    off = math.degrees(RuleOptions().joint_offset)
    parts = []
    if oor:
        parts.append(f"out of reach at {oor} waypoints")
    if crossing:
        parts.append("J5 changes sign (wrist crossing)")
    elif blocking and float(np.abs(J[:, 4]).min()) <= np.rad2deg(WRIST_STOP):
        parts.append(f"|J5| down to {float(np.abs(J[:, 4]).min()):.1f} deg")
    for name, v in beyond.items():
        parts.append(f"{name} {v:.1f} deg past its limit" + (f" (> {off:.0f} deg offset)" if v > off else ""))
    return {
        "beyond_deg": beyond,
        "wrist_crossing": crossing,
        "min_abs_j5_deg": round(float(np.abs(J[:, 4]).min()), 3),
        "out_of_reach": int(oor),
        "first_issue": first,
        "reason": "; ".join(parts) or "-",
    }


def run_course(kind: str, course: Course, seed: int) -> dict[str, Any]:
    """Every policy on one course; returns ``{policy: record}`` plus the rule plan's issues and diagnosis."""
    from kinematics.errors import CoafpError
    from planner.decompose import InfeasiblePlanError, optimal, rule_based, task_trajectory
    from planner.online import NoCorrection, QpOffsets, RuleBasedOffsets
    from planner.simulate import simulate
    from planner.timing import time_parameterize

    cell = _cell(kind)
    home = cell.pose_home
    task = task_trajectory(course)
    rule = rule_based(task, cell)
    plan = time_parameterize(rule, cell, layup_speed=LAYUP_SPEED)
    out: dict[str, Any] = {
        "samples": plan.n,
        "length_mm": round(task.length * 1e3, 1),
        "rule_issues": sorted({i.kind for i in rule.issues}),
        "diagnosis": diagnose(rule, cell),
    }
    for key, pol in (("none", NoCorrection), ("rule", RuleBasedOffsets), ("qp", QpOffsets)):
        out[key] = _record(simulate(cell, plan, pol(), seed=seed), home)
    t0 = time.perf_counter()
    feasible: bool | None = None  # the NLP's own verdict on its waypoints (None: it raised)
    solve_s = None
    try:
        d = optimal(task, cell, warm_start=rule)
        solve_s = round(time.perf_counter() - t0, 2)
        feasible = d.feasible
        nplan = time_parameterize(d, cell, layup_speed=LAYUP_SPEED)
        out["nlp"] = _record(simulate(cell, nplan, NoCorrection(), seed=seed), home)
        J5 = cell.robot.controller_from_dh(nplan.q)[:, 4]
        out["nlp"].update(
            solve_s=solve_s,
            feasible=feasible,
            timed_min_abs_j5_deg=round(float(np.rad2deg(np.abs(J5).min())), 3),
        )
    except CoafpError as exc:  # no feasible NLP plan, or the time law of its plan failed
        out["nlp"] = {
            "completed": False,
            "fault": "infeasible" if isinstance(exc, InfeasiblePlanError) else "timing",
            "fault_joint": None,
            "feasible": bool(feasible),
            "stop_time_s": None,
            "max_rel_pos_err_mm": None,
            "max_rel_rot_err_deg": None,
            "platform_excursion_mm": None,
            "solve_s": solve_s if solve_s is not None else round(time.perf_counter() - t0, 2),
            "message": f"{type(exc).__name__}: {str(exc)[:200]}",
        }
    return out


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary line: counts and medians per policy (medians over the runs that have the value)."""

    def med(key: str, pol: str) -> float | None:
        v = [r[pol][key] for r in rows if r[pol][key] is not None]
        return round(float(np.median(v)), 4) if v else None

    return {
        "courses": len(rows),
        "completed": {p: sum(bool(r[p]["completed"]) for r in rows) for p in POLICIES},
        "median_rel_pos_err_mm": {p: med("max_rel_pos_err_mm", p) for p in POLICIES},
        "median_platform_excursion_mm": {p: med("platform_excursion_mm", p) for p in POLICIES},
    }


def _outcome(x: dict[str, Any]) -> str:
    if x["completed"]:
        return "yes"
    return f"{x['fault']} {x['fault_joint']}" if x.get("fault_joint") else str(x["fault"])


def _table(rows: list[dict[str, Any]], summary: dict[str, Any], seed: int) -> str:
    lines = [
        f"# Policies: none / rule / QP (online) / NLP (offline) — {summary['courses']} courses, seed {seed}",
        "",
        "| policy | completed | median max rel. pos. err [mm] | median platform excursion [mm] |",
        "|---|---|---|---|",
    ]
    for p in POLICIES:
        lines.append(
            f"| {p} | {summary['completed'][p]} / {summary['courses']} | "
            f"{summary['median_rel_pos_err_mm'][p]} | {summary['median_platform_excursion_mm'][p]} |"
        )
    both = [r for r in rows if all(r[p]["completed"] for p in POLICIES)]
    lines += [
        "",
        (
            f"The medians above are over every run that has the value (a failed online run up to its stop, "
            f"an infeasible NLP not at all). Over the {len(both)} courses that every policy completed:"
        ),
        "",
        "| policy | median max rel. pos. err [mm] | median platform excursion [mm] |",
        "|---|---|---|",
    ]
    for p in POLICIES:
        e = [r[p]["max_rel_pos_err_mm"] for r in both]
        x = [r[p]["platform_excursion_mm"] for r in both]
        lines.append(
            f"| {p} | {round(float(np.median(e)), 4) if e else None} | "
            f"{round(float(np.median(x)), 4) if x else None} |"
        )
    lines += [
        "",
        "Per mandrel (completed):",
        "",
        "| mandrel | courses | " + " | ".join(POLICIES) + " |",
        "|---|---|" + "---|" * len(POLICIES),
    ]
    for m in ("yshape", "bowl"):
        sel = [r for r in rows if r["course"]["mandrel"] == m]
        lines.append(
            f"| {m} | {len(sel)} | "
            + " | ".join(str(sum(r[p]["completed"] for r in sel)) for p in POLICIES)
            + " |"
        )
    failed = [r for r in rows if not r["none"]["completed"]]
    rescued = {p: sum(r[p]["completed"] for r in failed) for p in ("rule", "qp", "nlp")}
    lines += [
        "",
        f"Courses that `none` fails: {len(failed)}; rescued by rule {rescued['rule']}, QP {rescued['qp']}, "
        f"NLP {rescued['nlp']}. Why (from the rule-based plan, see the module docstring): "
        f"{sum(r['diagnosis']['wrist_crossing'] for r in failed)} cross the wrist singularity (J5 changes "
        "sign), " + f"{sum(bool(r['diagnosis']['beyond_deg']) for r in failed)} run a joint past its limit, "
        f"{sum(r['nlp']['fault'] == 'infeasible' for r in failed)} have no feasible NLP plan either.",
    ]
    lines += [
        "",
        "| # | course | rule-plan issues | why (rule plan) | "
        + " | ".join(f"{p} (done, err mm, exc mm)" for p in POLICIES)
        + " |",
        "|---|---|---|---|" + "---|" * len(POLICIES),
    ]
    for k, r in enumerate(rows):
        cells = [
            f"{_outcome(r[p])}, {r[p]['max_rel_pos_err_mm']}, {r[p]['platform_excursion_mm']}"
            for p in POLICIES
        ]
        first = r["diagnosis"]["first_issue"]
        why = r["diagnosis"]["reason"] + (f" (from {100 * first:.0f} %)" if first is not None else "")
        lines.append(
            f"| {k} | {r['name']} | {', '.join(r['rule_issues']) or '-'} | {why} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


def _figure(rows: list[dict[str, Any]], summary: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4), layout="constrained")
    a1, a2, a3 = fig.subplots(1, 3)
    x = np.arange(len(POLICIES))
    for j, m in enumerate(("yshape", "bowl")):
        sel = [r for r in rows if r["course"]["mandrel"] == m]
        a1.bar(
            x + (j - 0.5) * 0.38,
            [sum(r[p]["completed"] for r in sel) for p in POLICIES],
            0.38,
            label=f"{m} ({len(sel)})",
        )
    a1.set(xticks=x, xticklabels=POLICIES, ylabel="courses completed", title="completed runs")
    a1.legend(fontsize=8)
    for ax, key, label in (
        (a2, "max_rel_pos_err_mm", "max relative position error [mm]"),
        (a3, "platform_excursion_mm", "platform excursion from home [mm]"),
    ):
        data = [[r[p][key] for r in rows if r[p][key] is not None] for p in POLICIES]
        ax.boxplot([d if d else [np.nan] for d in data], tick_labels=list(POLICIES))
        ax.set(title=label)
    fig.suptitle(f"Policies over {summary['courses']} randomised courses (Y-shape / Fanuc, bowl / Denso)")
    fig.savefig(path, dpi=110)


def run(
    out_dir: str | Path = OUT_DEFAULT,
    seed: int = 0,
    courses: int = 24,
    quick: bool = False,
    figures: bool = True,
) -> dict[str, Any]:
    """Run the comparison (see the module docstring); writes ``results.json``, ``table.md`` and
    ``policies.png`` to ``out_dir``; returns ``{"summary": ..., "rows": [...]}``."""
    from kinematics.errors import InvalidInputError

    if isinstance(courses, bool) or not isinstance(courses, (int, np.integer)) or courses < 1:
        raise InvalidInputError(f"courses must be an integer >= 1, got {courses!r}")
    rng = np.random.default_rng(seed)
    length, step = (0.12, 0.006) if quick else (0.35, 0.005)
    rows = []
    for k in range(courses):
        kind = "yshape" if k % 2 == 0 else "bowl"
        for draw in range(50):
            course, info = (y_course if kind == "yshape" else bowl_course)(rng, length, step)
            info["draws"] = draw + 1
            if starts_inside(kind, course):
                break
        r = run_course(kind, course, seed + k)
        rows.append({"name": course.name, "course": info, **r})
    summary = summarise(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(
        json.dumps({"seed": seed, "quick": quick, "summary": summary, "rows": rows}, indent=2, default=str)
    )
    (out / "table.md").write_text(_table(rows, summary, seed))
    if figures:
        _figure(rows, summary, out / "policies.png")
    return {"summary": summary, "rows": rows}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON line at the end")
    ap.add_argument("--out", default=str(OUT_DEFAULT))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--courses", type=int, default=24, help="number of randomised courses (>= 20 for the claim)"
    )
    ap.add_argument("--quick", action="store_true", help="short courses (a fast check, not the result)")
    a = ap.parse_args(argv)
    res = run(a.out, a.seed, a.courses, a.quick, figures=not a.quick)
    s = res["summary"]
    if not a.json:
        print((Path(a.out) / "table.md").read_text())
    else:
        for p in POLICIES:
            print(
                f"{p:5s} completed {s['completed'][p]}/{s['courses']}, median rel. pos. err "
                f"{s['median_rel_pos_err_mm'][p]} mm, median platform excursion "
                f"{s['median_platform_excursion_mm'][p]} mm"
            )
        print(json.dumps(s))


if __name__ == "__main__":
    main()
