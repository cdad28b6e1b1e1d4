"""The recorded search that placed the Denso bowl cell (``cells.toml [denso_bowl]``) on both thesis numbers.

The thesis gives no layout of its SimMechanics cell (§3.4.1). The unknowns searched, with the robot base at
the world origin and the platform base turned -90° about z (the robot on the platform's -y side):

- ``x``: the platform base's distance in front of the robot [mm];
- ``z``: the platform base's height [mm] (with the 60 mm chuck it sets the mandrel's height; the two are
  one unknown except for the lever of the 4° tilt, so the chuck is held at 60 mm);
- ``tool``: the roller's offset along the flange axis beyond l67 = 104 mm [mm];
- ``lift``: the stationary pose's height above home [mm] (the thesis's O_P).

Criterion: the thesis's (reach + cranks, :mod:`experiments.bowl_radius`), hoop contact 15° round from the
robot-facing point, rim lines towards the robot. A placement **fits** when the platform-still radius is
62 ± 2 mm and the offset radius 75 ± 3 mm, each without holes below (reduced scan 50–85 mm).

``python -m experiments.fit_denso_cell [--json]`` (about 10 min on one core) prints every placement tried
and the fitting ones; the result is recorded in ``docs/bowl_fit.md``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from typing import Any

import numpy as np

from kinematics import Cell
from kinematics.transforms import T_from_pose

from .bowl_radius import Setup, radius_scan

GRID = {"x": (311.3, 321.3, 331.3), "z": (119.4, 129.4, 139.4), "tool": (0.0, 20.0), "lift": (0.0, -10.0)}
TARGET = {"stationary": (62.0, 2.0), "thesis_offset": (75.0, 3.0)}


def placed_cell(
    x: float, z: float, tool: float, lift: float, yaw: float = -90.0, chuck: float = 60.0
) -> Cell:
    """The Denso cell with the platform base at (x, 0, z) mm, turned ``yaw`` deg, the roller ``tool`` mm
    beyond the flange and the stationary pose ``lift`` mm above home."""
    c = Cell.denso_bowl()
    return Cell(
        "denso_bowl_search",
        c.robot,
        c.platform,
        c.spindle,
        np.eye(4),
        T_from_pose([x * 1e-3, 0.0, z * 1e-3, np.deg2rad(yaw), 0.0, 0.0]),
        T_from_pose([0.0, 0.0, chuck * 1e-3, 0.0, 0.0, 0.0]),
        T_from_pose([0.0, 0.0, tool * 1e-3, 0, 0, 0]),
        [0.0, 0.0, lift * 1e-3, 0.0, 0.0, 0.0],
    )


def evaluate(cell: Cell, start: float = 0.05, stop: float = 0.085) -> dict[str, Any]:
    """Both rule-based radii of ``cell`` [mm] (reduced scan), their holes and binding constraints."""
    out: dict[str, Any] = {}
    for m in TARGET:
        sc = radius_scan(cell, m, start, stop, 1e-3, give_up=3, setup=Setup(criterion="thesis"))
        out[m] = {
            "best_mm": round(1e3 * sc["best"], 1),
            "no_hole_mm": round(1e3 * sc["no_hole"], 1),
            "binding": sc["binding"],
        }
    out["fits"] = all(
        abs(out[m]["no_hole_mm"] - t) <= tol and out[m]["best_mm"] == out[m]["no_hole_mm"]
        for m, (t, tol) in TARGET.items()
    )
    return out


def search(grid: dict[str, tuple[float, ...]] = GRID) -> dict[str, Any]:
    """Every placement of ``grid``; the fitting ones and how many there are."""
    rows = []
    t0 = time.perf_counter()
    for x, z, tool, lift in itertools.product(grid["x"], grid["z"], grid["tool"], grid["lift"]):
        r = {"x": x, "z": z, "tool": tool, "lift": lift, **evaluate(placed_cell(x, z, tool, lift))}
        rows.append(r)
        print(
            json.dumps(
                {k: r[k] for k in ("x", "z", "tool", "lift", "fits")} | {m: r[m]["best_mm"] for m in TARGET}
            ),
            flush=True,
        )
    fits = [r for r in rows if r["fits"]]
    return {
        "grid": grid,
        "tried": len(rows),
        "fitting": len(fits),
        "fits": fits,
        "rows": rows,
        "time_s": round(time.perf_counter() - t0, 1),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = search()
    if a.json:
        print(json.dumps(res))
    else:
        print(
            f"{res['fitting']} of {res['tried']} placements fit: "
            + "; ".join(f"x={r['x']} z={r['z']} tool={r['tool']} lift={r['lift']}" for r in res["fits"])
        )


if __name__ == "__main__":
    main()
