"""NLP decomposition scaling: solve time vs. waypoints, planning time vs. lay-up time, toppra time.

Course: a 45° helix on a 50 mm cylinder on the default Fanuc cell, 0.5 m long, resampled at N waypoints
(the NLP warm-started from the rule-based plan). Prints one line per N and, last, a JSON object:
``{"seconds": {"250", "500", "1000", "2000"}, "exponent", "layup_ratio_1000", "toppra_ms_1000"}``.

Usage: ``python benchmarks/nlp_scaling.py [--json] [--sizes 250 500 1000 2000] [--repeat 1]``
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from kinematics import Cell
from planner.decompose import optimal, rule_based, task_trajectory
from planner.mandrels import Cylinder
from planner.paths import constant_angle
from planner.timing import time_parameterize


def helix_task(n: int, length: float = 0.5):
    """A 45° constant-angle course (a helix) on a 50 mm cylinder, ``n`` waypoints over ``length`` [m]."""
    cyl = Cylinder(radius=0.05, length=0.6)
    course = constant_angle(cyl, [0.05, 0.0, 0.05], np.deg2rad(45.0), length=length, step=length / (n - 1))
    return task_trajectory(course)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 500, 1000, 2000])
    ap.add_argument("--repeat", type=int, default=1, help="solves per size (the median is reported)")
    args = ap.parse_args()
    cell = Cell.default()
    seconds: dict[str, float] = {}
    out: dict[str, float] = {}
    for n in args.sizes:
        task = helix_task(n)
        ws = rule_based(task, cell)
        times, cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            d = optimal(task, cell, warm_start=ws)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        seconds[str(n)] = float(np.median(times))
        t0 = time.perf_counter()
        plan = time_parameterize(d, cell, layup_speed=0.05)
        t_plan = time.perf_counter() - t0
        layup = plan.meta["timing"]["duration_s"]
        print(f"N={n:5d}  NLP {seconds[str(n)]:7.3f} s (cpu {np.median(cpu):.3f} s, {d.stats['iterations']} it, "
              f"jac nnz {d.stats.get('jacobian_nnz')})  toppra {1e3 * plan.meta['timing']['toppra_s']:6.1f} ms  "
              f"time law {t_plan:.3f} s  lay-up {layup:.2f} s", flush=True)
        if n == 1000:
            out["layup_ratio_1000"] = (seconds["1000"] + t_plan) / layup
            out["toppra_ms_1000"] = 1e3 * plan.meta["timing"]["toppra_s"]
    ns = np.array([int(k) for k in seconds], float)
    ts = np.array(list(seconds.values()))
    exponent = float(np.polyfit(np.log(ns), np.log(ts), 1)[0]) if len(ns) > 1 else float("nan")
    print(f"fitted growth exponent: {exponent:.2f}")
    if args.json:
        print(json.dumps({"seconds": seconds, "exponent": exponent, **out}))


if __name__ == "__main__":
    main()
