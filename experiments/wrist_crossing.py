"""Beyond the thesis: a course whose stationary plan crosses J5 = 0 (the wrist flips sides).

``python -m experiments.wrist_crossing [--json] [--out results/wrist_crossing] [--seed 0] [--quick]``

The course (:data:`planner.scenarios.WRIST_CROSSING`: J5 from +12.4 deg through 0 to -15.6 deg) runs
without correction, with the thesis's rule-based offsets and with the QP offsets. A rotation of the
platform about joint 5's axis (Eq. 6-22) only shifts J5: the offset holds J5 away from zero while the
plan's |J5| is below the trigger, but once the plan has crossed and left the band the release sends the
platform home and J5 must pass through zero to reach the plan's side — the rule cannot pass this course
without entering the zone, and the run shows where it stops. The QP goes *around* the singularity: its
reference keeps |J5| >= 6 deg by swinging J4 by 180 deg (J6 the other way, J4 + J6 kept), the equality
makes the platform's other rotations take up the difference, and its hard row keeps |J5| >= 3.8 deg.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from experiments._courses import experiment_main, run_course_experiment
from planner.online import RuleOptions
from planner.scenarios import WRIST_CROSSING

OUT_DEFAULT = Path("results") / "wrist_crossing"
ZONE = 3.5


def run(out_dir: str | Path = OUT_DEFAULT, seed: int = 0, quick: bool = False) -> dict:
    """Run the crossing course; returns ``{"none", "rule", "qp"}`` summaries (+ ``"_notes"``)."""
    res = run_course_experiment(
        "wrist_crossing", WRIST_CROSSING, out_dir=out_dir, seed=seed, quick=quick,
        critical=lambda J: np.abs(J[:, 4]) < math.radians(8.0), zone_deg=ZONE,
        rule_options=RuleOptions(wrist_threshold=math.radians(4.0)),
        title="Wrist crossing (J5 changes sign)")
    notes = []
    r = res["rule"]
    if not r["completed"]:
        when = r.get("trigger_at_stop") or ""
        phase = (
            "while holding its offset: the rotation about joint 5's axis shifts J5 by a constant and the "
            "plan went on through zero"
            if when == "wrist"
            else "after the release, returning home: J5 had to pass zero to reach the plan's side"
            if when.endswith(":return")
            else f"(policy state '{when}')"
        )
        notes.append(
            f"rule-based: stopped at t = {r['stop_time_s']} s ({r['fault']}, |J5| down to "
            f"{r['min_abs_j5_deg']:.2f} deg) {phase}. A rotation about joint 5's axis only shifts J5, so "
            "the thesis's rule cannot pass a crossing without entering the zone."
        )
    else:
        notes.append("rule-based: completed (unexpected for a rotation about joint 5's axis alone)")
    q = res["qp"]
    notes.append(
        f"qp: completed={q['completed']}, min |J5| {q['min_abs_j5_deg']:.2f} deg; it went around the pole: "
        f"J4 and J6 swung by 180 deg (max rates {q['max_j4_rate_deg_s']:.1f} and "
        f"{q['max_j6_rate_deg_s']:.1f} deg/s, limits 360 and 550), the platform's other rotations took up "
        f"the difference (max "
        f"{q['max_platform_offset_deg']:.2f} deg / {q['max_platform_offset_mm']:.2f} mm)."
    )
    res["_notes"] = notes
    from pathlib import Path as _P

    t = _P(out_dir) / "table.md"
    if t.exists():
        t.write_text(t.read_text() + "\n" + "\n\n".join(notes) + "\n")
    return res


def main(argv: list[str] | None = None) -> None:
    """Command line (see the module docstring)."""
    experiment_main(run, __doc__, argv)


if __name__ == "__main__":
    main()
