"""Timing of the fiber-path planner (planner.paths, planner.coverage): prints medians; ``--json`` adds a line.

Goals (issue 4): constant-angle course >= 20 000 points/s on parametric surfaces and >= 5 000 points/s on
a 50 000-face mesh; a whole Y-shape ply (all courses) with its coverage <= 10 s.

    .venv/bin/python benchmarks/bench_paths.py [--json] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from planner.coverage import coverage
from planner.mandrels import Bowl, Cone, Cylinder, MeshMandrel, Torus, YShape
from planner.paths import constant_angle, course_width, geodesic, y_shape_ply


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median wall time [s] over ``repeats`` calls, and the last result."""
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    args = ap.parse_args()
    rep = 3 if args.quick else 7
    res: dict[str, Any] = {}

    cases = [
        ("cylinder r50 L1000, 45 deg", Cylinder(0.05, 1.0), [0.05, 0, 0], math.radians(45), None),
        ("cone r50->100 L300, 30 deg", Cone(0.05, 0.1, 0.3), [0.05, 0, 0], math.radians(30), None),
        ("torus R100 r30, 60 deg, 2 m", Torus(0.1, 0.03), [0.13, 0, 0.03], math.radians(60), 2.0),
        ("bowl R62, 80 deg, 1 m", Bowl(), [0.06, 0, 0.0], math.radians(80), 1.0),
    ]
    y = YShape()
    cases.append(("Y-shape A->B, 45 deg", y, y.branch_point("A", y.length_a, 0.0), math.radians(45),
                  None))
    print("constant-angle course (Fig. 6.4, projected RK4, step 1 mm)")
    for name, m, start, ang, L in cases:
        p0 = m.project(np.array([start])).points[0]
        ref = y.route_reference("A", "B") if m is y else None
        constant_angle(m, p0, ang, ref, L)  # warm-up
        t, c = timed(lambda: constant_angle(m, p0, ang, ref, L), rep)
        res[f"constant_angle/{name}"] = {"points": len(c), "seconds": t, "points_per_s": len(c) / t}
        print(f"  {name:32s} {len(c):6d} pts  {t * 1e3:7.1f} ms  {len(c) / t:9.0f} pts/s")

    mesh_m = MeshMandrel.from_mandrel(Cylinder(0.05, 0.6), 0.00275)
    p0 = mesh_m.project(np.array([[0.05, 0, 0.0005]])).points[0]
    constant_angle(mesh_m, p0, math.radians(45))
    t, c = timed(lambda: constant_angle(mesh_m, p0, math.radians(45)), rep)
    nf = len(mesh_m.F)
    res["constant_angle/mesh"] = {"faces": nf, "points": len(c), "seconds": t, "points_per_s": len(c) / t}
    print(f"  mesh cylinder {nf} faces, 45 deg   {len(c):6d} pts  {t * 1e3:7.1f} ms  {len(c) / t:9.0f} pts/s")

    cyl = Cylinder(0.05, 1.2)
    t, g = timed(lambda: geodesic(cyl, [0.05, 0, 0], [0, 1, 0.7]), rep)
    res["geodesic/cylinder DOP853"] = {"points": len(g), "seconds": t}
    print(f"geodesic on a cylinder (DOP853, rtol 1e-11): {g.length:.2f} m, {len(g)} pts, {t * 1e3:.0f} ms")

    W = course_width(8)
    mesh = y.to_mesh(0.004)
    print(f"Y-shape plies (routes A->B, B->C, A->C, W = {W * 1e3:.1f} mm) with coverage on {len(mesh.faces)} faces")
    for name, deg, method in (("0deg", 0, "constant_angle"), ("45deg", 45, "constant_angle"),
                              ("90deg_helix", 90, "constant_angle"), ("curvature_limited_45deg", 45,
                                                                       "curvature_limited")):
        def whole() -> tuple[Any, Any]:
            ply = y_shape_ply(y, math.radians(deg), W, method=method, cut_to_route=(method == "constant_angle"))
            return ply, coverage(y, ply, mesh=mesh)

        t, (ply, cov) = timed(whole, 1 if args.quick else 3)
        tp, _ = timed(lambda: y_shape_ply(y, math.radians(deg), W, method=method,
                                          cut_to_route=(method == "constant_angle")), 1)
        res[f"y_ply/{name}"] = {"courses": ply.n_courses, "seconds_with_coverage": t, "seconds_planning": tp,
                                "points": int(sum(len(c) for c in ply.courses))}
        print(f"  {name:26s} {ply.n_courses:3d} courses  plan {tp:5.2f} s  plan+coverage {t:5.2f} s")
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
