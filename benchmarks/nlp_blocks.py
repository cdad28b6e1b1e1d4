"""The NLP's results on representative tasks, to compare two versions of the code side by side.

Tasks (the tests' helpers): the 45° helix of ``tests/test_decompose.py`` (rule start feasible), its wrist-dip
and J5-limit joint-space courses (the rule start infeasible; local NLP and global start), a 44° geodesic over
the Y-shape junction (``tests/test_timing.py``), the helix with a node at every waypoint, and an infeasible
request on a short helix (|J5| >= 180°: the elastic report's worst rows). Each is solved with ``optimal``; the objective, IPOPT's iteration
count, the joints and the median time of ``repeat`` runs are recorded.

Usage: ``python benchmarks/nlp_blocks.py --save base.npz`` on one version, then
``python benchmarks/nlp_blocks.py --compare base.npz`` on the other: prints, per task, the relative
objective difference, the iteration counts, max |ΔX| and both times.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from kinematics import Cell
from planner.decompose import InfeasiblePlanError, NlpOptions, optimal, rule_based, task_trajectory


def _stat(d: Any, name: str) -> Any:
    st = d.stats
    return st[name] if isinstance(st, dict) else getattr(st, name)


def _tasks(cell: Cell) -> dict[str, Callable[[], Any]]:
    from test_decompose import helix_task, joint_space_task
    from test_timing import y_geodesic

    u = np.linspace(0, np.pi, 80)
    wrist = joint_space_task(15 - 13 * np.sin(u))
    limit = joint_space_task(100 + 22 * np.sin(u))
    helix = helix_task()
    short = helix_task(n=30)
    _, g = y_geodesic(0.0)
    y44 = task_trajectory(g)
    return {
        "helix": lambda: optimal(helix, cell),
        "helix_every_waypoint": lambda: optimal(helix, cell, NlpOptions(grid_step=None)),
        "wrist_local": lambda: optimal(wrist, cell, warm_start=rule_based(wrist, cell, spindle="fixed"),
                                       global_start=False),
        "limit_global": lambda: optimal(limit, cell, warm_start=rule_based(limit, cell, spindle="fixed")),
        "y44": lambda: optimal(y44, cell),
        # |J5| >= 180° inside ±120° limits: no plan; the elastic report names the rows
        "infeasible": lambda: optimal(short, cell, NlpOptions(wrist_margin=np.pi, grid_step=None)),
    }


def run(repeat: int, only: list[str] | None = None) -> dict[str, np.ndarray]:
    cell = Cell.default()
    out: dict[str, np.ndarray] = {}
    for name, f in _tasks(cell).items():
        if only and name not in only:
            continue
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            try:
                d = f()
                err = None
            except InfeasiblePlanError as e:
                d, err = None, e
            times.append(time.perf_counter() - t0)
        if d is not None:
            out[f"{name}/X"] = d.joints
            out[f"{name}/objective"] = np.array(_stat(d, "objective"))
            out[f"{name}/iterations"] = np.array(_stat(d, "iterations"))
        else:
            assert err is not None
            out[f"{name}/violations"] = np.array([v for _, _, v in err.violations])
            out[f"{name}/violation_rows"] = np.array([f"{i}:{c}" for i, c, _ in err.violations])
        out[f"{name}/time"] = np.array(statistics.median(times))
        print(f"{name:22s} {statistics.median(times):7.3f} s", flush=True)
    return out


def compare(base: dict[str, np.ndarray], new: dict[str, np.ndarray]) -> None:
    names = sorted({k.split("/")[0] for k in new})
    for n in names:
        line = f"{n:22s} time base {float(base[n + '/time']):6.3f} s  branch {float(new[n + '/time']):6.3f} s"
        if n + "/X" in base:
            fb, fn = float(base[n + "/objective"]), float(new[n + "/objective"])
            dx = np.abs(base[n + "/X"] - new[n + "/X"]).max()
            line += (f"  objective {fb:.12g} rel diff {abs(fn - fb) / max(abs(fb), 1e-300):.1e}"
                     f"  iterations {int(base[n + '/iterations'])}/{int(new[n + '/iterations'])}  max|dX| {dx:.1e}")
        else:
            same = list(base[n + "/violation_rows"]) == list(new[n + "/violation_rows"])
            dv = np.abs(base[n + "/violations"] - new[n + "/violations"]).max()
            line += f"  elastic report rows identical: {same}, max|d slack| {dv:.1e}"
        print(line)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path)
    ap.add_argument("--compare", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", nargs="*", help="task names to run (default: all)")
    a = ap.parse_args()
    res = run(a.repeat, a.only)
    if a.save:
        np.savez(a.save, **res)
    if a.compare:
        compare(dict(np.load(a.compare)), res)


if __name__ == "__main__":
    main()
