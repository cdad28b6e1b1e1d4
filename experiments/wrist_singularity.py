"""Test Two (thesis §7.3.2, Fig. 7.15/7.16): a course whose stationary plan dips into the wrist zone.

``python -m experiments.wrist_singularity [--json] [--out results/wrist_singularity] [--seed 0] [--quick]``

The course (:data:`planner.scenarios.WRIST_DIP`: J5 from 12.4 deg down to 2.4 deg and back up on the
same side) runs without correction (the Fanuc stops inside |J5| <= 3.5 deg), with the rule-based offsets
(trigger |J5| <= 4.0 deg, Eq. 6-13..6-24: the platform turns about joint 5's axis by -+4 deg chosen by the
direction indicator) and with the QP offsets, under the same sensor noise, latency and seed. Writes
``joint5_platform.png`` (Fig. 7.15), ``trajectory.png`` (Fig. 7.16), ``relative_error.png``, ``table.md``,
``results.json`` and the logs to ``results/wrist_singularity``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from experiments._courses import experiment_main, run_course_experiment
from planner.online import RuleOptions
from planner.scenarios import WRIST_DIP

OUT_DEFAULT = Path("results") / "wrist_singularity"
ZONE = 3.5
TRIGGER = math.radians(4.0)


def run(out_dir: str | Path = OUT_DEFAULT, seed: int = 0, quick: bool = False) -> dict:
    """Run Test Two; returns ``{"none", "rule", "qp"}`` summaries."""
    res = run_course_experiment(
        "wrist_singularity", WRIST_DIP, out_dir=out_dir, seed=seed, quick=quick,
        critical=lambda J: np.abs(J[:, 4]) < math.radians(8.0), zone_deg=ZONE,
        rule_options=RuleOptions(wrist_threshold=TRIGGER),
        title="Test Two: wrist singularity (thesis Fig. 7.15)",
        notes=[("Rule-based: trigger |J5| <= 4.0 deg (encoders), offset 4 deg about joint 5's axis; release "
                "tested on the plan's |J5| (> 4.0 deg), then back to the initial pose.")])
    res["_notes"] = []
    return res


def main(argv: list[str] | None = None) -> None:
    """Command line (see the module docstring)."""
    experiment_main(run, __doc__, argv)


if __name__ == "__main__":
    main()
