"""The closed loop on real plans: job-file plans × policies × truth × lay-up speed.

``python -m experiments.closed_loop [--json] [--quick] [--out DIR] [--seed N]``

Plans come from job files through the public pipeline (:func:`planner.pipeline.plan_job`: the demo ply,
NLP-decomposed, and the Y-shape plies of ``examples/jobs/yshape_three_routes.toml``, decomposed as that job
says), each re-timed (:func:`planner.timing.time_parameterize`) at every lay-up speed; plus the thesis's
Test One (joint limit) and Test Two (wrist) courses at the same speeds. Each plan runs in the simulator with
each policy (``none`` / ``rule`` / ``qp``) in each world (``calibrated``: the platform is its model;
``uncalibrated``: the per-leg lengths of Tables 5-1/5-2, :meth:`planner.simulate.Truth.uncalibrated`).
Recorded per case: completion, the relative pose error of the roller on the mandrel (median, p95, max [mm]),
the stop and its cause (the robot's own or the safety supervisor's), supervisor holds, fallback cycles, and
whether the plan itself was feasible at the 8 ms level (``plan_feasible``; infeasible plans are run and
reported but never counted as the policy's failure).

The last line with ``--json``: ``{"cases": [{"course", "policy", "truth", "speed_mm_s", "completed",
"rel_err_p95_mm", "rel_err_max_mm", "supervisor_holds", ...}, ...]}``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kinematics.tracking import VOLUMETRIC_ACCURACY

if TYPE_CHECKING:
    from kinematics.cell import Cell
    from planner.plan import Plan

Case = tuple[str, float, "Cell", "Plan"]
"""``(course name, speed [mm/s], cell, plan)``."""

SPEEDS_MM_S = (15, 30, 50, 80)
POLICIES = ("none", "rule", "qp")
TRUTHS = ("calibrated", "uncalibrated")
JOBS = ("examples/jobs/demo.toml", "examples/jobs/yshape_three_routes.toml")
ROOT = Path(__file__).resolve().parents[1]
SETTLE_S = 0.5
"""[s] the cell stands at each course's start this long, sensor and corrector running, before the lay-up
starts (:attr:`planner.simulate.SimOptions.settle_s`; ASSUMPTION: the end of the approach move)."""
NOISE_FLOOR_MM = VOLUMETRIC_ACCURACY * 1e3
"""The sensor's noise floor [mm]: the C-Track 780's volumetric accuracy, 0.085 mm (thesis §5.4,
:data:`kinematics.tracking.VOLUMETRIC_ACCURACY`), the error of one measured frame."""


def _policy(name: str):
    from planner.online import NoCorrection, QpOffsets, RuleBasedOffsets

    return {"none": NoCorrection, "rule": RuleBasedOffsets, "qp": QpOffsets}[name]()


def job_plans(
    jobs: Sequence[str] = JOBS, speeds: Sequence[float] = SPEEDS_MM_S, max_courses: int | None = None
) -> list[Case]:
    """``[(course name, speed [mm/s], cell, plan)]``: every course of each job re-timed at each speed."""
    from planner.jobs import load_job
    from planner.pipeline import plan_job
    from planner.timing import time_parameterize

    out: list[Case] = []
    for path in jobs:
        job = load_job(ROOT / path)
        planned = plan_job(job)
        cell = planned.cell
        for pc in planned.courses[:max_courses]:
            for v in speeds:
                plan = time_parameterize(pc.decomposition, cell, layup_speed=v * 1e-3)
                out.append((f"{job.name}/{pc.name}", v, cell, plan))
    return out


def thesis_plans(speeds: Sequence[float] = SPEEDS_MM_S) -> list[Case]:
    """Test One and Test Two (:mod:`planner.scenarios`) at each lay-up speed."""
    from kinematics.cell import Cell
    from planner.scenarios import JOINT_LIMIT, WRIST_DIP, course_plan

    cell = Cell.default()
    return [(spec.name, v, cell, course_plan(dataclasses.replace(spec, speed=v * 1e-3), cell))
            for spec in (JOINT_LIMIT, WRIST_DIP) for v in speeds]


def run_case(course: str, speed: float, cell: Cell, plan: Plan, policy: str, truth: str, seed: int) -> dict:
    """One simulation: the case's record (see the module docstring)."""
    from planner.simulate import SimOptions, simulate

    r = simulate(cell, plan, _policy(policy), seed=seed, truth=truth, options=SimOptions(settle_s=SETTLE_S))
    L = r.log
    rel = np.linalg.norm(L.rel_err[:L.length, :3], axis=1) * 1e3
    holds = r.corrector.holds
    f = r.fault
    return {
        "course": course,
        "policy": policy,
        "truth": truth,
        "speed_mm_s": speed,
        "completed": bool(r.metrics.completed),
        "plan_feasible": bool(plan.feasible) if plan.check else None,
        "rel_err_median_mm": round(float(np.median(rel)), 4),
        "rel_err_p95_mm": round(float(np.percentile(rel, 95)), 4),
        "rel_err_max_mm": round(float(rel.max()), 4),
        "supervisor_holds": int(sum(holds.values())),
        "holds_by_check": {k: v for k, v in holds.items() if v},
        "stop": None
        if f is None
        else {"t_s": round(f.t, 3), "kind": f.kind, "joint": f.joint, "source": f.source},
        "fallback_cycles": int(r.corrector.counts["FALLBACK"]),
        "cycles": int(L.length),
    }


def run(
    out_dir: str | Path | None = None,
    seed: int = 0,
    quick: bool = False,
    policies: Sequence[str] | None = None,
    truths: Sequence[str] | None = None,
) -> dict:
    """The grid (``quick``: the demo's last course and Test Two, 50 mm/s, none / qp, uncalibrated);
    ``policies`` / ``truths`` restrict it."""
    t0 = time.time()
    if quick:
        plans = job_plans(jobs=JOBS[:1], speeds=(50,))[-1:] + [
            p for p in thesis_plans((50,)) if "wrist" in p[0]
        ]
        policies, truths = ("none", "qp"), ("uncalibrated",)
    else:
        plans = job_plans() + thesis_plans()
        policies, truths = policies or POLICIES, truths or TRUTHS
    cases = []
    for c, v, cell, plan in plans:
        for pol in policies:
            for tr in truths:
                cases.append(run_case(c, v, cell, plan, pol, tr, seed))
                print(json.dumps(cases[-1]), file=sys.stderr, flush=True)  # progress of a long grid
    res = {
        "cases": cases,
        "seed": seed,
        "quick": quick,
        "noise_floor_mm": NOISE_FLOOR_MM,
        "settle_s": SETTLE_S,
        "run_time_s": round(time.time() - t0, 1),
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(res, indent=2))
        (out / "table.md").write_text(table(cases))
    return res


def table(cases: list[dict]) -> str:
    """A markdown table of the cases."""
    lines = [
        "| course | speed [mm/s] | truth | policy | plan feasible | completed "
        "| rel. err median / p95 / max [mm] | stop | supervisor holds | fallback |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cases:
        s = c["stop"]
        stop = "" if s is None else f"{s['kind']} ({s['source']}) at {s['t_s']} s"
        lines.append(
            f"| {c['course']} | {c['speed_mm_s']} | {c['truth']} | {c['policy']} | {c['plan_feasible']} "
            f"| {c['completed']} | {c['rel_err_median_mm']} / {c['rel_err_p95_mm']} / {c['rel_err_max_mm']} "
            f"| {stop} | {c['supervisor_holds']} | {c['fallback_cycles']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print the cases as one JSON line at the end")
    ap.add_argument("--out", default=None, help="output folder (default results/closed_loop)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="a reduced grid (minutes -> seconds)")
    ap.add_argument("--policies", default=None, help="comma-separated subset of none,rule,qp")
    ap.add_argument("--truths", default=None, help="comma-separated subset of calibrated,uncalibrated")
    a = ap.parse_args(argv)
    pick = {"policies": (a.policies, POLICIES), "truths": (a.truths, TRUTHS)}
    sel: dict[str, tuple[str, ...] | None] = {}
    for k, (v, allowed) in pick.items():
        chosen = None if v is None else tuple(v.split(","))
        if chosen is not None and not set(chosen) <= set(allowed):
            ap.error(f"--{k}: expected a subset of {','.join(allowed)}, got {v!r}")
        sel[k] = chosen
    res = run(out_dir=a.out or "results/closed_loop", seed=a.seed, quick=a.quick, policies=sel["policies"],
              truths=sel["truths"])
    print(table(res["cases"]), end="")
    if a.json:
        keys = (
            "course",
            "policy",
            "truth",
            "speed_mm_s",
            "completed",
            "rel_err_p95_mm",
            "rel_err_max_mm",
            "supervisor_holds",
        )
        print(json.dumps({"cases": [{k: c[k] for k in keys} for c in res["cases"]]}))


if __name__ == "__main__":
    main()
