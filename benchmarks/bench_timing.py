"""Cost and outcome of the time law (planner.timing) per course of the demo job: prints medians; ``--json`` adds a line.

For each course of ``examples/jobs/demo.toml`` (decomposed once, as the pipeline does), the median wall time
of :func:`planner.timing.time_parameterize` over ``--repeats`` runs, the lay-up time (the plan's duration),
the verdict, and the worst velocity / acceleration / jerk ratios of the 8 ms samples (finite differences of
the plan's actuators; > 1 is over a limit).

    .venv/bin/python benchmarks/bench_timing.py [--json] [--repeats 5] [--job examples/jobs/demo.toml]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from planner.jobs import load_job
from planner.jobs.build import build_mandrel, placed_task, placement_T, ply_courses
from planner.pipeline import plan_course
from planner.timing import time_parameterize

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--job", default=str(ROOT / "examples/jobs/demo.toml"))
    args = ap.parse_args()
    job = load_job(args.job)
    cell = job.build_cell()
    mandrel = build_mandrel(job)
    T_pl = placement_T(job)
    rows = []
    for p in range(len(job.spec.plies)):
        for k, c in enumerate(ply_courses(mandrel, job, p)):
            name = f"ply{p}_c{k:02d}"
            task = placed_task(c, T_pl, job.spec.plies[p].direction, name)
            d, _ = plan_course(task, cell, job)
            ts, plan = [], None
            time_parameterize(d, cell, layup_speed=job.spec.timing.layup_speed, dt=job.spec.timing.dt)  # warm-up
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                plan = time_parameterize(d, cell, layup_speed=job.spec.timing.layup_speed, dt=job.spec.timing.dt)
                ts.append(time.perf_counter() - t0)
            assert plan is not None and plan.check is not None
            tm = plan.meta["timing"]
            rows.append({"course": name, "length_m": round(float(task.length), 4), "waypoints": int(task.n),
                         "time_law_ms": round(1e3 * float(np.median(ts)), 1), "duration_s": round(plan.duration, 4),
                         "feasible": plan.feasible, "n_violations": plan.check.n_violations,
                         "velocity_ratio": round(float(tm["velocity_ratio"]), 3),
                         "acceleration_ratio": round(float(tm["acceleration_ratio"]), 3),
                         "jerk_ratio": round(float(tm["jerk_ratio"]), 3) if "jerk_ratio" in tm else None,
                         "nominal_fraction": round(float(tm["nominal_fraction"]), 3), "rounds": tm.get("rounds"),
                         "samples": plan.n, "last_interval_ms": round(1e3 * float(plan.t[-1] - plan.t[-2]), 4)})
    print(f"{'course':10s} {'len[m]':>7s} {'wp':>4s} {'law[ms]':>8s} {'T[s]':>8s} {'ok':>5s} {'viol':>5s} "
          f"{'v':>6s} {'a':>6s} {'j':>6s} {'last dt[ms]':>11s}")
    for r in rows:
        print(f"{r['course']:10s} {r['length_m']:7.3f} {r['waypoints']:4d} {r['time_law_ms']:8.1f} "
              f"{r['duration_s']:8.3f} {str(r['feasible']):>5s} {r['n_violations']:5d} {r['velocity_ratio']:6.3f} "
              f"{r['acceleration_ratio']:6.3f} {str(r['jerk_ratio']):>6s} {r['last_interval_ms']:11.4f}")
    if args.json:
        print(json.dumps({"bench": "timing", "job": Path(args.job).name, "courses": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
