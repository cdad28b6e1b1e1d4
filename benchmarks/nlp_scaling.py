"""NLP decomposition scaling: solve time vs. waypoints, planning time vs. lay-up time, toppra time.

Course: a 45° helix on a 50 mm cylinder on the default Fanuc cell, 0.5 m long, resampled at N waypoints
(the NLP warm-started from the rule-based plan). Two methods per N: ``optimal`` as shipped (the NLP on
nodes every ``grid_step``, filled in and re-checked at every waypoint; its numbers are the headline) and the
NLP with a node at every waypoint (``grid_step=None``). Both objectives are evaluated on every waypoint.
Prints one line per N and method and, last, a JSON object:
``{"seconds": {"250", "500", "1000", "2000"}, "exponent", "layup_ratio_1000", "toppra_ms_1000",
"every_waypoint": {"seconds", "exponent", "layup_ratio_1000"}, "objective_ratio_1000",
"length_sweep": {"seconds", "exponent"}}``. The length sweep times ``optimal`` on 75° helices 0.25–2 m long
at 0.5 mm spacing (the node count grows with the length).

Usage: ``python benchmarks/nlp_scaling.py [--json] [--sizes 250 500 1000 2000] [--repeat 1] [--nodes-only]``
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from kinematics import Cell
from planner.decompose import NlpOptions, optimal, rule_based, task_trajectory
from planner.decompose.nlp import objective_value
from planner.mandrels import Cylinder
from planner.paths import constant_angle
from planner.timing import time_parameterize


def helix_task(n: int, length: float = 0.5, angle_deg: float = 45.0):
    """A constant-angle course (a helix, 45° by default) on a 50 mm cylinder, ``n`` waypoints over
    ``length`` [m]."""
    cyl = Cylinder(radius=0.05, length=0.6)
    course = constant_angle(cyl, [0.05, 0.0, 0.05], np.deg2rad(angle_deg), length=length, step=length / (n - 1))
    return task_trajectory(course)


def length_sweep(cell, lengths=(0.25, 0.5, 1.0, 2.0), spacing: float = 5e-4) -> dict[str, float]:
    """``optimal`` on 75° helices of growing length at a fixed waypoint spacing: the node count grows with
    the length, so this is the growth that the node NLP itself shows. Returns seconds per length [m]."""
    out = {}
    for length in lengths:
        task = helix_task(int(round(length / spacing)) + 1, length, 75.0)
        ws = rule_based(task, cell)
        t0 = time.perf_counter()
        d = optimal(task, cell, warm_start=ws)
        out[f"{length:g}"] = time.perf_counter() - t0
        print(f"L={length:4.2f} m  N={task.n:5d}  {d.stats.grid.nodes:4d} nodes  NLP {out[f'{length:g}']:.3f} s "
              f"(lay-up {length / 0.05:.0f} s)", flush=True)
    return out


def fitted_exponent(seconds: dict[str, float]) -> float:
    """Slope of log(seconds) against log(size), the sizes being the keys."""
    ns = np.array([float(k) for k in seconds])
    ts = np.array(list(seconds.values()))
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0]) if len(ns) > 1 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 500, 1000, 2000])
    ap.add_argument("--repeat", type=int, default=1, help="solves per size (the median is reported)")
    ap.add_argument("--nodes-only", action="store_true", help="skip the every-waypoint NLP")
    args = ap.parse_args()
    cell = Cell.default()
    methods = {"nodes": NlpOptions()} if args.nodes_only else {"nodes": NlpOptions(),
                                                               "every_waypoint": NlpOptions(grid_step=None)}
    seconds: dict[str, dict[str, float]] = {m: {} for m in methods}
    ratio: dict[str, float] = {}
    out: dict[str, float] = {}
    warm = helix_task(60)  # first-call costs (imports, CasADi/numba set-up) stay out of the timings
    for opts in methods.values():
        time_parameterize(optimal(warm, cell, opts), cell)
    for n in args.sizes:
        task = helix_task(n)
        ws = rule_based(task, cell)
        cost = {}
        for m, opts in methods.items():
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                d = optimal(task, cell, opts, warm_start=ws)
                times.append(time.perf_counter() - t0)
            seconds[m][str(n)] = float(np.median(times))
            cost[m] = objective_value(task, cell, d.joints)
            t0 = time.perf_counter()
            plan = time_parameterize(d, cell, layup_speed=0.05)
            t_plan = time.perf_counter() - t0
            layup = plan.meta["timing"]["duration_s"]
            print(f"N={n:5d} {m:14s} NLP {seconds[m][str(n)]:7.3f} s ({d.stats.iterations} it, "
                  f"{d.stats.grid.nodes} nodes, {d.stats.grid.rounds} rounds)  objective {cost[m]:.5f}  "
                  f"toppra {1e3 * plan.meta['timing']['toppra_s']:6.1f} ms  time law {t_plan:.3f} s  "
                  f"lay-up {layup:.2f} s", flush=True)
            if n == 1000:
                ratio[m] = (seconds[m]["1000"] + t_plan) / layup
                if m == "nodes":
                    out["toppra_ms_1000"] = 1e3 * plan.meta["timing"]["toppra_s"]
        if n == 1000 and len(cost) == 2:
            out["objective_ratio_1000"] = cost["nodes"] / cost["every_waypoint"]
    for m in methods:
        print(f"{m}: fitted growth exponent {fitted_exponent(seconds[m]):.2f}")
    sweep = {} if args.nodes_only else length_sweep(cell)
    if sweep:
        print(f"length sweep: fitted growth exponent {fitted_exponent(sweep):.2f}")
    summary = {"seconds": seconds["nodes"], "exponent": fitted_exponent(seconds["nodes"]),
               "layup_ratio_1000": ratio.get("nodes"), **out}
    if "every_waypoint" in methods:
        summary["every_waypoint"] = {"seconds": seconds["every_waypoint"],
                                     "exponent": fitted_exponent(seconds["every_waypoint"]),
                                     "layup_ratio_1000": ratio.get("every_waypoint")}
    if sweep:
        summary["length_sweep"] = {"seconds": sweep, "exponent": fitted_exponent(sweep)}
    if args.json:
        print(json.dumps(summary))


if __name__ == "__main__":
    main()
