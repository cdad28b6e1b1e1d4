"""Online correction (thesis Ch. 6): offset policies behind one interface (offsets relative to the plan), the
compensation pose, the jerk-limited platform moves, the safety supervisor (last in every cycle) and the cell
controller's :class:`OnlineCorrector`. The QP policy is the package :mod:`planner.online.qp`.

```python
from planner.online import OnlineCorrector, QpOffsets, Measurement
corr = OnlineCorrector(cell, plan, QpOffsets())
cmd = corr.step(Measurement(t, q_encoders, phi_encoder, theta_encoders, sensor_frame))
```
"""

from .compensation import CompensationPose, PlatformPoseEstimator, compensation_constant, compensation_planned
from .corrector import OnlineCorrector
from .moves import PlatformMover, crank_sensitivity
from .no_correction import NoCorrection
from .policy import CellState, Command, Measurement, PlanData, Policy, PolicyOutput, Status
from .qp_offsets import QpOffsets, QpOptions, avoidance_reference, build_qp
from .rule_based import RuleBasedOffsets, RuleOptions, elbow_index
from .supervisor import SafetySupervisor

__all__ = [
    "CellState",
    "Command",
    "CompensationPose",
    "Measurement",
    "NoCorrection",
    "OnlineCorrector",
    "PlanData",
    "PlatformMover",
    "PlatformPoseEstimator",
    "Policy",
    "PolicyOutput",
    "QpOffsets",
    "QpOptions",
    "RuleBasedOffsets",
    "RuleOptions",
    "SafetySupervisor",
    "Status",
    "avoidance_reference",
    "build_qp",
    "compensation_constant",
    "compensation_planned",
    "crank_sensitivity",
    "elbow_index",
]
