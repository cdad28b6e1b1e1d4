"""The largest bowl the cell can lay (thesis §3.4.2, Fig. 3.10, the Denso VP6242G cell).

Courses (the thesis's decomposition of the bowl, §6.4.2): on the flat **rim**, parallel lines across the
annulus with the spindle still (one layer; the spindle turns between layers); on the curved **shell**,
hoops one course width apart, each laid by one spindle turn while the roller holds still (Fig. 6.3).
A radius R (scanned in 1 mm steps) can be planned when every waypoint of every course is reached inside the joint limits,
outside the wrist zone (|J5| > 3.5°) and with every crank inside ±0.9948 rad. Three set-ups:

- ``stationary``: rule-based, the platform at home;
- ``thesis_offset``: rule-based, the platform rotated 4° about X and shifted 13 mm along y, 8 mm along z;
- ``nlp``: the CasADi/IPOPT decomposition, the platform free to move.

The thesis gives no layout of its SimMechanics cell; ``cells.toml [denso_bowl]`` is an assumption, so the
numbers here are this cell's, to be compared with the thesis's 62 mm / 75 mm in their ratio and trend.

Usage: ``python -m experiments.bowl_radius [--json] [--out DIR]``; the JSON last line is
``{"stationary_mm", "thesis_offset_mm", "nlp_mm"}``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from kinematics import Cell
from planner.decompose import InfeasiblePlanError, NlpOptions, optimal, rule_based, task_from_frames
from planner.decompose.result import TaskTrajectory
from planner.mandrels import Bowl

THESIS_OFFSET = np.array([0.0, 0.013, 0.008, 0.0, 0.0, np.deg2rad(4.0)])  # (x, y, z, α, β, γ): γ about X
COURSE_WIDTH = 8 * 3.175e-3  # 8 tows of 1/8"


def _frames(points: np.ndarray, tangents: np.ndarray, normals: np.ndarray) -> np.ndarray:
    z = -normals / np.linalg.norm(normals, axis=1, keepdims=True)
    x = tangents - np.sum(tangents * z, axis=1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T = np.zeros((len(points), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, np.cross(z, x), z, points, 1.0
    return T


def bowl_courses(bowl: Bowl, width: float = COURSE_WIDTH, n_hoop: int = 36, n_line: int = 12) -> list[TaskTrajectory]:
    """Rim lines and shell hoops of ``bowl`` as task trajectories (mandrel frame)."""
    R, w = bowl.radius, bowl.rim_width
    courses: list[TaskTrajectory] = []
    # shell hoops: meridian points from the rim's edge to near the apex, one course width apart
    h = bowl.depth
    rs = bowl.shell_radius
    zc = h - rs
    g0 = np.arctan2(-zc, R)
    arc = rs * (np.pi / 2 - g0)
    for k, a in enumerate(np.arange(0.5 * width, arc - 0.5 * width, width)):
        g = g0 + a / rs
        rho, zz = rs * np.cos(g), zc + rs * np.sin(g)
        t = np.linspace(0, 2 * np.pi, n_hoop, endpoint=False)
        p = np.stack([rho * np.cos(t), rho * np.sin(t), np.full_like(t, zz)], 1)
        sp = bowl.project(p)
        tan = np.stack([-np.sin(t), np.cos(t), 0 * t], 1)
        s = rho * t
        courses.append(task_from_frames(s, _frames(sp.points, tan, sp.normals), f"hoop{k}"))
    # rim lines along y across the flat annulus, x = const, outside the shell (+ fillet)
    inner = R + bowl.fillet + 1e-3
    for k, x in enumerate(np.arange(-(R + w) + 0.5 * width, R + w - 0.5 * width + 1e-12, width)):
        y_out = np.sqrt(max((R + w) ** 2 - x * x, 0.0))
        if y_out < 2e-3:
            continue
        segs = [(-y_out, y_out)] if abs(x) >= inner else [(-y_out, -np.sqrt(inner**2 - x * x)),
                                                         (np.sqrt(inner**2 - x * x), y_out)]
        for j, (y0, y1) in enumerate(segs):
            if y1 - y0 < 2e-3:
                continue
            y = np.linspace(y0, y1, n_line)
            p = np.stack([np.full_like(y, x), y, 0 * y], 1)
            tan = np.tile([0.0, 1.0, 0.0], (len(y), 1))
            nrm = np.tile([0.0, 0.0, 1.0], (len(y), 1))
            courses.append(task_from_frames(y - y0, _frames(p, tan, nrm), f"rim{k}.{j}"))
    return courses


# The NLP keeps the same safe set as the rule-based check (no extra margins), so the three set-ups are
# compared on one criterion.
NLP_OPTIONS = NlpOptions(joint_margin=0.0, crank_margin=0.0, wrist_margin=np.deg2rad(3.6),
                         elbow_margin=0.005, shoulder_margin=0.01, min_tangency=0.01)


def feasible(cell: Cell, radius: float, mode: str) -> bool:
    """Can every course of a bowl of ``radius`` [m] be planned in ``mode``?"""
    bowl = Bowl(radius=radius)
    home = cell.pose_home
    offset = home + THESIS_OFFSET
    pose = offset if mode == "thesis_offset" else home
    for task in bowl_courses(bowl):
        spindle = "follow" if task.name.startswith("hoop") else "fixed"
        d = rule_based(task, cell, platform_pose=pose, spindle=spindle)
        if d.feasible:
            continue
        if mode != "nlp":
            return False
        d2 = rule_based(task, cell, platform_pose=offset, spindle=spindle)
        ws = d2 if len(d2.issues) < len(d.issues) else d
        try:
            optimal(task, cell, NLP_OPTIONS, warm_start=ws)
        except InfeasiblePlanError:
            return False
    return True


def radius_scan(cell: Cell, mode: str, start: float = 0.03, stop: float = 0.12, step: float = 1e-3,
                give_up: int = 8) -> tuple[float, list[float]]:
    """Scan radii ``start, start + step, …`` [m]; returns the largest feasible radius and the infeasible
    radii below it ("holes": the rim lines' positions change with R, so feasibility is not monotonic).
    The scan stops after ``give_up`` infeasible radii in a row."""
    best, failed, streak = float("nan"), [], 0
    for r in np.arange(start, stop + 0.5 * step, step):
        r = round(float(r), 6)
        if feasible(cell, r, mode):
            best, streak = r, 0
        else:
            failed.append(r)
            streak += 1
            if streak >= give_up:
                break
    return best, [r for r in failed if r < best]


def run(out_dir: str | Path = "results/bowl_radius", seed: int = 0, figures: bool = True) -> dict:
    """Compute the three radii; write ``table.md``, ``results.json`` and a figure to ``out_dir``."""
    cell = Cell.denso_bowl()
    res: dict = {}
    holes: dict = {}
    for m in ("stationary", "thesis_offset", "nlp"):
        best, gaps = radius_scan(cell, m)
        res[f"{m}_mm"] = round(1e3 * best, 1)
        holes[m] = [round(1e3 * g, 1) for g in gaps]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({**res, "infeasible_below_mm": holes}, indent=2))
    rows = [("platform at home (rule-based)", res["stationary_mm"], 62),
            ("thesis offset 4° / 13 mm / 8 mm (rule-based)", res["thesis_offset_mm"], 75),
            ("NLP, platform free", res["nlp_mm"], None)]
    table = ["| set-up | largest R [mm] | thesis [mm] | infeasible radii below it [mm] |", "|---|---|---|---|"]
    table += [f"| {a} | {b} | {'' if c is None else c} | {', '.join(map(str, h)) or '-'} |"
              for (a, b, c), h in zip(rows, holes.values())]
    (out / "table.md").write_text("\n".join(table) + "\n")
    if figures:
        _figure(cell, res, out / "bowl_radius.png")
    return res


def _figure(cell: Cell, res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = ["stationary", "thesis_offset", "nlp"]
    ax.bar(names, [res[f"{n}_mm"] for n in names], color=["#888", "#4a7", "#36c"], label="coafp")
    ax.scatter(names[:2], [62, 75], color="k", marker="_", s=600, zorder=3, label="thesis §3.4.2")
    ax.set_ylabel("largest bowl radius R [mm]")
    ax.set_title("Bowl radius the Denso cell can lay")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description="Largest bowl radius (thesis §3.4.2)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last line")
    ap.add_argument("--out", default="results/bowl_radius")
    args = ap.parse_args()
    res = run(args.out)
    if not args.json:
        print((Path(args.out) / "table.md").read_text())
    print(json.dumps(res))


if __name__ == "__main__":
    main()
