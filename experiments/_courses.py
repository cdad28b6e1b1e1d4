"""The runner of the online-correction experiments (thesis §7.3) on the courses of :mod:`planner.scenarios`.

Shared by ``experiments.joint_limit``, ``.wrist_singularity`` and ``.wrist_crossing``: the three policies
on one course, the table, the figures and the command line.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from kinematics.cell import Cell

# the course names are re-exported for the old import path (tests/test_online_qp.py still uses it)
from planner.scenarios import CourseSpec, critical_window, crop_plan, default_course_plan

if TYPE_CHECKING:
    from pathlib import Path

    from planner.online.rule_based import RuleOptions

__all__ = ["experiment_main", "run_course_experiment"]


def run_course_experiment(
    name: str,
    spec: CourseSpec,
    *,
    out_dir: str | Path,
    seed: int,
    quick: bool,
    critical: Callable[[np.ndarray], np.ndarray],
    limit_deg: float | None = None,
    zone_deg: float | None = None,
    rule_options: RuleOptions | None = None,
    title: str = "",
    notes: list[str] | None = None,
) -> dict:
    """Run the three policies on the course ``spec``; write figures, ``table.md`` and ``results.json``
    to ``out_dir``; return ``{"none": {...}, "rule": {...}, "qp": {...}}`` (+ ``"_notes"``).

    ``critical(J_plan (N, 6)) -> (N,) bool`` marks the samples near the limit/singularity; with ``quick``
    the plan is cropped to them ± 1.5 s (same outcome, a fraction of the time) and no figures are drawn.
    """
    import json
    from pathlib import Path

    from planner.online import NoCorrection, Policy, QpOffsets, RuleBasedOffsets
    from planner.simulate import simulate

    cell = Cell.default()
    plan = default_course_plan(spec)
    J_plan = cell.robot.controller_from_dh(plan.q)
    if quick:
        k0, k1 = critical_window(plan, cell, critical(J_plan))
        plan = crop_plan(plan, k0, k1)
        J_plan = J_plan[k0:k1]
    policies: dict[str, Policy] = {
        "none": NoCorrection(),
        "rule": RuleBasedOffsets(rule_options),
        "qp": QpOffsets(),
    }
    results, summary = {}, {}
    for key, pol in policies.items():
        r = simulate(cell, plan, pol, seed=seed)
        results[key] = r
        rec = r.metrics.to_json()
        rec["fallback_cycles"] = r.corrector.counts["FALLBACK"]
        rec["hold_cycles"] = r.corrector.counts["HOLD"]
        L = r.log
        rates = np.abs(np.diff(L.trimmed("J"), axis=0)) / plan.dt
        rec["max_j4_rate_deg_s"] = round(float(np.degrees(rates[:, 3].max())), 3) if len(rates) else 0.0
        rec["max_j6_rate_deg_s"] = round(float(np.degrees(rates[:, 5].max())), 3) if len(rates) else 0.0
        rec["trigger_at_stop"] = L.trigger[L.length - 1] if r.fault is not None else None
        summary[key] = rec
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan_j5 = np.degrees(J_plan[:, 4])
    info = {
        "course": spec.name,
        "samples": plan.n,
        "duration_s": round(plan.duration, 3),
        "seed": seed,
        "quick": quick,
        "plan_j5_min_deg": round(float(plan_j5.min()), 3),
        "plan_j5_max_deg": round(float(plan_j5.max()), 3),
        "plan_min_abs_j5_deg": round(float(np.abs(plan_j5).min()), 3),
    }
    lines = [
        f"# {title or name}",
        "",
        (
            f"Course `{spec.name}`: {plan.n} cycles of 8 ms ({plan.duration:.1f} s), "
            f"seed {seed}{', cropped (quick)' if quick else ''}. Plan J5 from {plan_j5.min():.2f} to "
            f"{plan_j5.max():.2f} deg (min |J5| {np.abs(plan_j5).min():.2f} deg)."
        ),
        "",
        (
            "| policy | completed | stop [s] | fault | max abs J5 [deg] | min abs J5 [deg] "
            "| max rel. pos. err [mm] | max rel. rot. err [deg] | RMS sync err [mm] "
            "| max platform offset [mm] | [deg] | fallback cycles |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, rec in summary.items():
        lines.append(
            f"| {key} | {rec['completed']} | {rec['stop_time_s']} | {rec['fault']} "
            f"| {rec['max_abs_j5_deg']:.3f} | {rec['min_abs_j5_deg']:.3f} "
            f"| {rec['max_rel_pos_err_mm']:.4f} | {rec['max_rel_rot_err_deg']:.4f} "
            f"| {rec['rms_sync_err_mm']:.4f} | {rec['max_platform_offset_mm']:.3f} "
            f"| {rec['max_platform_offset_deg']:.3f} | {rec['fallback_cycles']} |"
        )
    for n_ in notes or []:
        lines += ["", n_]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps({"info": info, **summary}, indent=2))
    if not quick:
        from planner.figures.online import fig_joint5, fig_relative_error, fig_trajectory

        fig_joint5(results, limit_deg=limit_deg, zone_deg=zone_deg, title=title).savefig(
            out / "joint5_platform.png", dpi=110
        )
        fig_trajectory(results, cell, title=title).savefig(out / "trajectory.png", dpi=110)
        fig_relative_error(results, title=title).savefig(out / "relative_error.png", dpi=110)
        for key, r in results.items():
            r.log.save(out / f"log_{key}.npz")
    summary["_info"] = info
    return summary


def experiment_main(run: Callable[..., dict[str, Any]], doc: str, argv: list[str] | None = None) -> None:
    """The command line of an online-correction experiment: ``[--json] [--out DIR] [--seed N] [--quick]``;
    the last line with ``--json`` is ``{"none": {...}, "rule": {...}, "qp": {...}}``."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON line at the end")
    ap.add_argument("--out", default=None, help="output folder (default results/<name>)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="crop the course to the critical part, no figures")
    a = ap.parse_args(argv)
    kw = {"seed": a.seed, "quick": a.quick}
    if a.out:
        kw["out_dir"] = a.out
    res = run(**kw)
    for key in ("none", "rule", "qp"):
        r = res[key]
        print(
            f"{key:5s} completed={r['completed']} stop={r['stop_time_s']} "
            f"|J5| in [{r['min_abs_j5_deg']:.2f}, "
            f"{r['max_abs_j5_deg']:.2f}] deg, max rel err {r['max_rel_pos_err_mm']:.3f} mm / "
            f"{r['max_rel_rot_err_deg']:.4f} deg, platform {r['max_platform_offset_mm']:.2f} mm / "
            f"{r['max_platform_offset_deg']:.2f} deg"
        )
    for n_ in res.get("_notes", []):
        print(n_)
    if a.json:
        print(json.dumps({k: res[k] for k in ("none", "rule", "qp")}))
