"""Cost of the global start (planner.decompose.global_start) on the bowl's hoop0 at 65 mm, the former Denso
placement (the far-branch warm start of issue 14), and of the NLP solved from it.

``.venv/bin/python benchmarks/bench_global_start.py`` prints medians over 5 runs [s] and the candidates tried.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from experiments.bowl_radius import NLP_OPTIONS, bowl_courses
from kinematics import Cell
from kinematics.transforms import T_from_pose
from planner.decompose import optimal, rule_based
from planner.decompose.global_start import global_start
from planner.mandrels import Bowl


def main() -> None:
    c = Cell.denso_bowl()
    cell = Cell("denso_bowl_former", c.robot, c.platform, c.spindle, np.eye(4),
                T_from_pose([0.33, 0.0, -0.08, 0.0, 0.0, 0.0]), T_from_pose([0, 0, 0.06, 0, 0, 0]),
                T_from_pose([0, 0, 0.06, 0, 0, 0]))
    task = bowl_courses(Bowl(radius=0.065))[0]
    ws = rule_based(task, cell, spindle="follow")
    gs_t, nlp_t = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        g = global_start(task, cell, ws)
        gs_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        optimal(task, cell, NLP_OPTIONS, warm_start=g, global_start=False)
        nlp_t.append(time.perf_counter() - t0)
    print(f"hoop0 (65 mm, {task.n} waypoints): global start median {statistics.median(gs_t):.3f} s "
          f"({g.stats.global_start.candidates} candidates); NLP from it median {statistics.median(nlp_t):.3f} s")


if __name__ == "__main__":
    main()
