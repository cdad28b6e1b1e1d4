"""A comparison a researcher makes: the thesis's rule (platform still) against the NLP (platform and
spindle help) on courses of several ply angles — least joint-limit and wrist margins — as a figure.

Run: python examples/05_compare_figure.py
(writes compare_margins.png into $COAFP_EXAMPLE_OUT or ./out/examples)
"""

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from kinematics import Cell  # noqa: E402
from planner.decompose import optimal, rule_based, task_trajectory  # noqa: E402
from planner.mandrels import Cylinder  # noqa: E402
from planner.paths import constant_angle  # noqa: E402

cell = Cell.default()
mandrel = Cylinder(radius=0.05, length=0.30)
angles = [15.0, 45.0, 75.0]                                       # ply angles [deg]
rows = []
for a in angles:
    course = constant_angle(mandrel, [0.05, 0.0, 0.05], np.deg2rad(a), length=0.15, step=3e-3)
    task = task_trajectory(course)
    rule = rule_based(task, cell)
    nlp = optimal(task, cell, warm_start=rule)
    rows.append([np.rad2deg(d.margins[k].min()) for d in (rule, nlp) for k in ("joint_limit", "wrist")])
    print(f"{a:4.0f}°: least joint-limit margin rule {rows[-1][0]:6.1f}° / NLP {rows[-1][2]:6.1f}°, "
          f"wrist rule {rows[-1][1]:5.1f}° / NLP {rows[-1][3]:5.1f}°")
rows = np.array(rows)
assert rows.min() > 0.0                   # both keep every margin (the NLP may trade one for another)

fig, axes = plt.subplots(1, 2, figsize=(8, 3), sharex=True)
x = np.arange(len(angles))
for ax, (k, label) in zip(axes, [(0, "least joint-limit margin [deg]"), (1, "least wrist margin [deg]")]):
    ax.bar(x - 0.2, rows[:, k], 0.4, label="rule (platform still)")
    ax.bar(x + 0.2, rows[:, k + 2], 0.4, label="NLP")
    ax.set_xticks(x, [f"{a:.0f}°" for a in angles])
    ax.set_title(label, fontsize=9)
axes[0].legend(fontsize=8)
out = Path(os.environ.get("COAFP_EXAMPLE_OUT", "out/examples")) / "compare_margins.png"
out.parent.mkdir(parents=True, exist_ok=True)
fig.tight_layout()
fig.savefig(out, dpi=120)
print(f"wrote {out}")
