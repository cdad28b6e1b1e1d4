"""Thesis section 6.4.1 on the Y-shape: 0, 45, "90" deg constant-angle plies and a curvature-limited ply.

Every ply is the thesis's multi-branch combination of routes A->B, B->C, A->C (two layers on every
branch). Constant-angle plies: reference course by the Fig. 6.4 algorithm with the route's reference
field, geodesic offsets by the course width, tows cut where a course leaves the route's branches.
Curvature-limited ply: a 45 deg helix on the start branch, then |kappa_g| <= 1/R_min (R_min = 635 mm)
by golden-section steering (option "helix": towards the helix of pitch W on the next branch); its
tows are cut only at the part's ends. Reports per ply: courses, max |kappa_g|, length fraction over
the limit, gap / overlap (% of the target area), typical layers per branch.

Usage: ``python -m experiments.y_shape_plies [--json] [--out DIR] [--tows N] [--seed S]``; with
``--json`` the last stdout line is the JSON summary. Figures and a markdown table go to the out dir.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from typing import Any

import numpy as np

from planner.coverage import coverage
from planner.mandrels import YShape
from planner.paths import MIN_STEERING_RADIUS, course_width, y_shape_ply

__all__ = ["PLIES", "main", "run"]

PLIES = (
    # name, angle [deg], method, option
    ("0deg", 0.0, "constant_angle", None),
    ("45deg", 45.0, "constant_angle", None),
    ("90deg_helix", 90.0, "constant_angle", None),
    ("curvature_limited_45deg", 45.0, "curvature_limited", "helix"),
)


def run(out_dir: str = "results/y_shape_plies", seed: int = 0, tows: int = 8, figures: bool = True,
        resolution: float = 0.004, keep_plies: bool = False,
        plies: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Plan the four plies on the default :class:`YShape`, measure them, write figures and a table.

    ``seed`` sets the start azimuth of the reference courses (seed 0: azimuth 0). Returns
    ``{"plies": [...], "mandrel": {...}, "course_width_m": W, "min_radius_m": R_min}`` (JSON-ready);
    with ``keep_plies`` also ``"objects": {name: (Ply, Coverage)}`` (not written to disk). ``plies``
    selects some of :data:`PLIES` by name (default: all).
    """
    y = YShape()
    W = course_width(tows)
    phi0 = float(np.random.default_rng(seed).uniform(0, 2 * np.pi)) if seed else 0.0
    mesh = y.to_mesh(resolution)
    limit = 1.0 / MIN_STEERING_RADIUS
    os.makedirs(out_dir, exist_ok=True)
    rows: list[dict[str, Any]] = []
    objects: dict[str, Any] = {}
    for name, deg, method, option in PLIES:
        if plies is not None and name not in plies:
            continue
        t0 = time.perf_counter()
        ply = y_shape_ply(y, math.radians(deg), W, method=method, option=option or "helix",
                          start_phi=phi0, cut_to_route=(method == "constant_angle"), name=name)
        t_plan = time.perf_counter() - t0
        cov = coverage(y, ply, mesh=mesh, steering_limit=limit)
        t_all = time.perf_counter() - t0
        reg = cov.regions
        row = {
            "name": name,
            "path": method,
            "angle_deg": math.degrees(ply.angle) if ply.angle is not None else deg,
            "courses": ply.n_courses,
            "max_kg_per_m": cov.max_abs_kg,
            "over_limit_fraction": cov.over_limit_fraction,
            "gap_pct": cov.gap_pct,
            "overlap_pct": cov.overlap_pct,
            "layers_per_branch": {b: int(reg[b].layers) for b in ("A", "B", "C")},
            "mean_layers": {r: round(v.mean_layers, 3) for r, v in reg.items()},
            "gap_pct_per_region": {r: round(v.gap_pct, 2) for r, v in reg.items()},
            "overlap_pct_per_region": {r: round(v.overlap_pct, 2) for r, v in reg.items()},
            "option": option,
            "total_length_m": ply.total_length,
            "seconds": round(t_all, 2),
            "seconds_planning": round(t_plan, 2),
        }
        rows.append(row)
        if keep_plies:
            objects[name] = (ply, cov)
        if figures:
            from planner.figures.paths import courses_html, plot_courses, plot_coverage, plot_curvature

            title = (
                f"{name}: {ply.n_courses} courses, gap {cov.gap_pct:.1f} %, overlap {cov.overlap_pct:.1f} %,"
                f" max|kg| {cov.max_abs_kg:.2f} 1/m"
            )
            plot_courses(y, ply.courses, os.path.join(out_dir, f"{name}_courses.png"), title=title)
            plot_coverage(cov, os.path.join(out_dir, f"{name}_coverage.png"), title=f"{name}: band count")
            plot_curvature(
                ply.courses,
                os.path.join(out_dir, f"{name}_curvature.png"),
                limit=limit,
                title=f"{name}: |kappa_g| along the courses",
            )
            courses_html(
                y,
                ply.courses,
                os.path.join(out_dir, f"{name}.html"),
                title=title,
                mesh=mesh,
                counts=cov.counts,
            )
    result = {
        "plies": rows,
        "mandrel": y.to_dict(),
        "course_width_m": W,
        "tows": tows,
        "min_radius_m": MIN_STEERING_RADIUS,
        "start_phi_rad": phi0,
        "seed": seed,
    }
    _write_table(out_dir, result)
    with open(os.path.join(out_dir, "summary.json"), "w") as fh:
        json.dump(result, fh, indent=2)
    if keep_plies:
        result["objects"] = objects
    return result


def _write_table(out_dir: str, result: dict[str, Any]) -> str:
    path = os.path.join(out_dir, "table.md")
    y = result["mandrel"]
    lines = [
        "# Y-shape plies (thesis 6.4.1)",
        "",
        f"Y-shape r = {y['radius'] * 1e3:.0f} mm, branches A/B/C = {y['length_a'] * 1e3:.0f}/"
        f"{y['length_b'] * 1e3:.0f}/{y['length_c'] * 1e3:.0f} mm, "
        f"arms at {math.degrees(y['arm_angle']):.0f} deg, "
        f"blend {y['blend'] * 1e3:.0f} mm; course width {result['course_width_m'] * 1e3:.2f} mm "
        f"({result['tows']} tows); R_min = {result['min_radius_m'] * 1e3:.0f} mm "
        f"(1/R_min = {1 / result['min_radius_m']:.3f} 1/m). Routes A->B, B->C, A->C; "
        "target 2 layers everywhere.",
        "",
        "| ply | path | angle [deg] | courses | max abs kg [1/m] | length over limit | gap % | overlap % "
        "| layers A/B/C | gap % A/B/C/junction | time [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["plies"]:
        lb = r["layers_per_branch"]
        g = r["gap_pct_per_region"]
        lines.append(
            f"| {r['name']} | {r['path']} | {r['angle_deg']:.1f} | {r['courses']} "
            f"| {r['max_kg_per_m']:.2f} | "
            f"{100 * r['over_limit_fraction']:.1f} % | {r['gap_pct']:.1f} | {r['overlap_pct']:.1f} | "
            f"{lb['A']}/{lb['B']}/{lb['C']} | {g.get('A', 0):.1f}/{g.get('B', 0):.1f}/{g.get('C', 0):.1f}/"
            f"{g.get('junction', 0):.1f} | {r['seconds']:.1f} |"
        )
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(
        prog="python -m experiments.y_shape_plies", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last stdout line")
    ap.add_argument("--out", default="results/y_shape_plies", help="output directory")
    ap.add_argument("--seed", type=int, default=0, help="start azimuth seed (0: azimuth 0)")
    ap.add_argument("--tows", type=int, default=8, help="tows per course (3.175 mm each)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    args = ap.parse_args(argv)
    res = run(out_dir=args.out, seed=args.seed, tows=args.tows, figures=not args.no_figures)
    for r in res["plies"]:
        print(
            f"{r['name']:>26}: {r['courses']:3d} courses, max|kg| {r['max_kg_per_m']:7.2f} 1/m, "
            f"over limit {100 * r['over_limit_fraction']:5.1f} %, gap {r['gap_pct']:5.1f} %, "
            f"overlap {r['overlap_pct']:5.1f} %, layers {r['layers_per_branch']}"
        )
    print(f"figures and table.md in {args.out}")
    if args.json:
        keys = (
            "name",
            "path",
            "angle_deg",
            "courses",
            "max_kg_per_m",
            "over_limit_fraction",
            "gap_pct",
            "overlap_pct",
            "layers_per_branch",
        )
        print(json.dumps({"plies": [{k: r[k] for k in keys} for r in res["plies"]]}))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
