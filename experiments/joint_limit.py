"""Test One (thesis §7.3.1, Fig. 7.13/7.14): a course whose stationary plan takes J5 past its 120 deg limit.

``python -m experiments.joint_limit [--json] [--out results/joint_limit] [--seed 0] [--quick]``

The pre-planned course over the Y-shape's crotch (:data:`planner.scenarios.JOINT_LIMIT`: J5 from 110 deg
to about 121.4 deg and back, 15 mm/s) runs on the simulated cell three times with the same sensor noise,
latency and seed: without correction (the Fanuc stops at the limit), with the thesis's rule-based offsets
(trigger 0.2 deg before the limit, Eq. 6-36..6-39: a rotation of the platform about joint 5's axis) and
with the QP offsets. Writes ``joint5_platform.png`` (Fig. 7.13), ``trajectory.png`` (Fig. 7.14),
``relative_error.png``, ``table.md``, ``results.json`` and the logs to ``results/joint_limit``.
"""

from __future__ import annotations

import math
from pathlib import Path

from experiments._courses import experiment_main, run_course_experiment
from planner.online import RuleOptions
from planner.scenarios import JOINT_LIMIT

OUT_DEFAULT = Path("results") / "joint_limit"
J5_LIMIT = 120.0
TRIGGER = math.radians(0.2)


def run(out_dir: str | Path = OUT_DEFAULT, seed: int = 0, quick: bool = False) -> dict:
    """Run Test One; returns ``{"none", "rule", "qp"}`` summaries (see :func:`run_course_experiment`)."""
    res = run_course_experiment(
        "joint_limit",
        JOINT_LIMIT,
        out_dir=out_dir,
        seed=seed,
        quick=quick,
        critical=lambda J: J[:, 4] > math.radians(J5_LIMIT - 3.0),
        limit_deg=J5_LIMIT,
        rule_options=RuleOptions(joint_threshold=TRIGGER),
        title="Test One: J5 limit (thesis Fig. 7.13)",
        notes=[
            (
                "Rule-based: trigger 0.2 deg before the limit (J5 >= 119.8 deg, encoders), offset 4 deg "
                "about joint 5's axis; release tested on the plan's J5 (< 119.8 deg), then back to the "
                "initial pose."
            )
        ],
    )
    res["_notes"] = []
    return res


def main(argv: list[str] | None = None) -> None:
    """Command line (see the module docstring)."""
    experiment_main(run, __doc__, argv)


if __name__ == "__main__":
    main()
