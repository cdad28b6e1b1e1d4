"""Policies compared: no correction vs. the thesis's rule-based offsets vs. QP offsets (online, on the
rule-based plan) vs. the NLP decomposition (offline, run without correction), over randomised courses on the
Y-shape (Fanuc cell) and the bowl (Denso cell).

``python -m experiments.policies [--json] [--out results/policies] [--seed 0] [--courses 24] [--quick]``

Courses (deterministic from the seed): half on the Y-shape — a constant-angle course over a random route
(A->B, B->C, A->C) from a random point and azimuth on its start branch, at a random placement angle in
±50°, 0.35 m long; half on the bowl of a random radius 55 … 75 mm (around the 62 mm the thesis's still
platform reaches) — a constant-angle course at 60 … 90° to the axis from a random point on the shell.
Each is decomposed the thesis's way (platform at home, spindle follows, robot by IK) and timed at
50 mm/s; a course is redrawn while that plan starts outside the robot's reach or limits (in its first
20 %: nothing online can start it), so every course begins laying and any trouble comes on the way. The
plan is run in the simulator with each online policy. The NLP decomposes the same task
offline (warm-started from the rule-based split) and its plan is run with no correction; an NLP that
finds no feasible plan counts as not completed.

Per run: ``completed`` (no stop of the Fanuc, no unreachable pose), the largest relative position error of
the roller on the mandrel [mm] and the platform's largest excursion from its home pose [mm] (what the
offsets, or the NLP, moved it). The summary gives, per policy, the number completed and the medians over
the courses. The last printed line (``--json``) is ``{"courses", "completed": {"none", "rule", "qp",
"nlp"}, "median_rel_pos_err_mm": {...}, "median_platform_excursion_mm": {...}}``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

OUT_DEFAULT = Path("results/policies")
POLICIES = ("none", "rule", "qp", "nlp")
LAYUP_SPEED = 0.05  # [m/s]


def y_course(rng: np.random.Generator, length: float, step: float) -> tuple[Any, dict[str, Any]]:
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
    c = constant_angle(y, y.branch_point(a, t, phi), math.radians(psi), y.route_reference(a, b), length,
                       step=step, name=f"Y {a}{b} {psi:+.0f}deg")
    return c, {"mandrel": "yshape", "route": a + b, "start_t_mm": round(t * 1e3, 1),
               "start_phi_deg": round(math.degrees(phi), 1), "angle_deg": round(psi, 1)}


def bowl_course(rng: np.random.Generator, length: float, step: float) -> tuple[Any, dict[str, Any]]:
    """A random constant-angle course on the shell of a random bowl (see the module docstring)."""
    from planner.mandrels import Bowl
    from planner.paths.constant_angle import constant_angle

    R = float(rng.uniform(0.055, 0.075))
    bowl = Bowl(radius=R)
    pol = float(rng.uniform(0.25, 0.7)) * math.pi / 2  # polar angle of the start on the cap
    az = float(rng.uniform(0, 2 * math.pi))
    rs, zc = bowl.shell_radius, bowl.depth - bowl.shell_radius
    p = np.array([rs * math.sin(pol) * math.cos(az), rs * math.sin(pol) * math.sin(az), zc + rs * math.cos(pol)])
    p = bowl.project(p[None]).points[0]
    psi = float(rng.uniform(60, 90))
    c = constant_angle(bowl, p, math.radians(psi), None, length, step=step, name=f"bowl R{R * 1e3:.0f} {psi:.0f}deg")
    return c, {"mandrel": "bowl", "radius_mm": round(R * 1e3, 1), "start_polar_deg": round(math.degrees(pol), 1),
               "start_az_deg": round(math.degrees(az), 1), "angle_deg": round(psi, 1)}


def _excursion_mm(log: Any, home: np.ndarray) -> float:
    n = max(int(log.length), 1)
    return float(np.linalg.norm(log.pose[:n, :3] - home[:3], axis=1).max() * 1e3)


def _record(res: Any, home: np.ndarray) -> dict[str, Any]:
    m = res.metrics.to_json()
    return {"completed": bool(m["completed"]), "fault": m["fault"], "stop_time_s": m["stop_time_s"],
            "max_rel_pos_err_mm": m["max_rel_pos_err_mm"], "max_rel_rot_err_deg": m["max_rel_rot_err_deg"],
            "platform_excursion_mm": round(_excursion_mm(res.log, home), 4)}


def _cell(kind: str) -> Any:
    from kinematics.cell import Cell

    return Cell.default() if kind == "yshape" else Cell.denso_bowl()


def starts_inside(kind: str, course: Any) -> bool:
    """True when the rule-based plan of ``course`` is inside reach and limits over its first 20 %."""
    from planner.decompose import rule_based, task_trajectory

    task = task_trajectory(course)
    rule = rule_based(task, _cell(kind))
    head = int(0.2 * task.n)
    return not any(i.index <= head and i.kind in ("out_of_reach", "outside_limits", "wrist_zone", "crank_range")
                   for i in rule.issues)


def run_course(kind: str, course: Any, seed: int) -> dict[str, Any]:
    """Every policy on one course; returns ``{policy: record}`` plus the plan's issues."""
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
    out: dict[str, Any] = {"samples": plan.n, "length_mm": round(task.length * 1e3, 1),
                           "rule_issues": sorted({i.kind for i in rule.issues})}
    for key, pol in (("none", NoCorrection), ("rule", RuleBasedOffsets), ("qp", QpOffsets)):
        out[key] = _record(simulate(cell, plan, pol(), seed=seed), home)
    t0 = time.perf_counter()
    try:
        d = optimal(task, cell, warm_start=rule)
        nplan = time_parameterize(d, cell, layup_speed=LAYUP_SPEED)
        out["nlp"] = _record(simulate(cell, nplan, NoCorrection(), seed=seed), home)
        out["nlp"]["solve_s"] = round(time.perf_counter() - t0, 2)
    except CoafpError as exc:  # no feasible NLP plan, or its time law failed
        out["nlp"] = {"completed": False, "fault": "infeasible" if isinstance(exc, InfeasiblePlanError) else "timing",
                      "stop_time_s": None, "max_rel_pos_err_mm": None, "max_rel_rot_err_deg": None,
                      "platform_excursion_mm": None, "solve_s": round(time.perf_counter() - t0, 2),
                      "message": f"{type(exc).__name__}: {str(exc)[:200]}"}
    return out


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The summary line: counts and medians per policy (medians over the runs that have the value)."""
    def med(key: str, pol: str) -> float | None:
        v = [r[pol][key] for r in rows if r[pol][key] is not None]
        return round(float(np.median(v)), 4) if v else None

    return {"courses": len(rows),
            "completed": {p: sum(bool(r[p]["completed"]) for r in rows) for p in POLICIES},
            "median_rel_pos_err_mm": {p: med("max_rel_pos_err_mm", p) for p in POLICIES},
            "median_platform_excursion_mm": {p: med("platform_excursion_mm", p) for p in POLICIES}}


def _table(rows: list[dict[str, Any]], summary: dict[str, Any], seed: int) -> str:
    lines = [f"# Policies: none / rule / QP (online) / NLP (offline) — {summary['courses']} courses, seed {seed}", "",
             "| policy | completed | median max rel. pos. err [mm] | median platform excursion [mm] |",
             "|---|---|---|---|"]
    for p in POLICIES:
        lines.append(f"| {p} | {summary['completed'][p]} / {summary['courses']} | "
                     f"{summary['median_rel_pos_err_mm'][p]} | {summary['median_platform_excursion_mm'][p]} |")
    lines += ["", "Per mandrel (completed):", "", "| mandrel | courses | " + " | ".join(POLICIES) + " |",
              "|---|---|" + "---|" * len(POLICIES)]
    for m in ("yshape", "bowl"):
        sel = [r for r in rows if r["course"]["mandrel"] == m]
        lines.append(f"| {m} | {len(sel)} | " + " | ".join(str(sum(r[p]["completed"] for r in sel)) for p in POLICIES)
                     + " |")
    lines += ["", "| # | course | rule-plan issues | " + " | ".join(f"{p} (done, err mm, exc mm)" for p in POLICIES)
              + " |", "|---|---|---|" + "---|" * len(POLICIES)]
    for k, r in enumerate(rows):
        cells = []
        for p in POLICIES:
            x = r[p]
            cells.append(f"{'yes' if x['completed'] else x['fault']}, {x['max_rel_pos_err_mm']}, "
                         f"{x['platform_excursion_mm']}")
        lines.append(f"| {k} | {r['name']} | {', '.join(r['rule_issues']) or '-'} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _figure(rows: list[dict[str, Any]], summary: dict[str, Any], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4), layout="constrained")
    a1, a2, a3 = fig.subplots(1, 3)
    x = np.arange(len(POLICIES))
    for j, m in enumerate(("yshape", "bowl")):
        sel = [r for r in rows if r["course"]["mandrel"] == m]
        a1.bar(x + (j - 0.5) * 0.38, [sum(r[p]["completed"] for r in sel) for p in POLICIES], 0.38,
               label=f"{m} ({len(sel)})")
    a1.set(xticks=x, xticklabels=POLICIES, ylabel="courses completed", title="completed runs")
    a1.legend(fontsize=8)
    for ax, key, label in ((a2, "max_rel_pos_err_mm", "max relative position error [mm]"),
                           (a3, "platform_excursion_mm", "platform excursion from home [mm]")):
        data = [[r[p][key] for r in rows if r[p][key] is not None] for p in POLICIES]
        ax.boxplot([d if d else [np.nan] for d in data], tick_labels=list(POLICIES))
        ax.set(title=label)
    fig.suptitle(f"Policies over {summary['courses']} randomised courses (Y-shape / Fanuc, bowl / Denso)")
    fig.savefig(path, dpi=110)


def run(out_dir: str | Path = OUT_DEFAULT, seed: int = 0, courses: int = 24, quick: bool = False,
        figures: bool = True) -> dict[str, Any]:
    """Run the comparison (see the module docstring); writes ``results.json``, ``table.md`` and
    ``policies.png`` to ``out_dir``; returns ``{"summary": ..., "rows": [...]}``."""
    rng = np.random.default_rng(seed)
    length, step = (0.12, 0.006) if quick else (0.35, 0.005)
    rows = []
    for k in range(courses):
        kind = "yshape" if k % 2 == 0 else "bowl"
        for draw in range(50):
            course, info = (y_course if kind == "yshape" else bowl_course)(rng, length, step)
            if starts_inside(kind, course):
                break
        info["draws"] = draw + 1
        r = run_course(kind, course, seed + k)
        rows.append({"name": course.name, "course": info, **r})
    summary = summarise(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"seed": seed, "quick": quick, "summary": summary, "rows": rows},
                                                 indent=2, default=str))
    (out / "table.md").write_text(_table(rows, summary, seed))
    if figures:
        _figure(rows, summary, out / "policies.png")
    return {"summary": summary, "rows": rows}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON line at the end")
    ap.add_argument("--out", default=str(OUT_DEFAULT))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--courses", type=int, default=24, help="number of randomised courses (>= 20 for the claim)")
    ap.add_argument("--quick", action="store_true", help="short courses (a fast check, not the result)")
    a = ap.parse_args(argv)
    res = run(a.out, a.seed, a.courses, a.quick, figures=not a.quick)
    s = res["summary"]
    if not a.json:
        print((Path(a.out) / "table.md").read_text())
    else:
        for p in POLICIES:
            print(f"{p:5s} completed {s['completed'][p]}/{s['courses']}, median rel. pos. err "
                  f"{s['median_rel_pos_err_mm'][p]} mm, median platform excursion {s['median_platform_excursion_mm'][p]} mm")
        print(json.dumps(s))


if __name__ == "__main__":
    main()
