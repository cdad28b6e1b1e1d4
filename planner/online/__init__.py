"""Online correction (thesis Ch. 6): offset policies behind one interface, the compensation pose, the
jerk-limited platform moves and the cell controller's :class:`OnlineCorrector`.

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
from .qp_offsets import QpOffsets, QpSettings, avoidance_reference, build_qp
from .rule_based import RuleBasedOffsets, RuleSettings, elbow_index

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
    "QpSettings",
    "RuleBasedOffsets",
    "RuleSettings",
    "Status",
    "avoidance_reference",
    "build_qp",
    "compensation_constant",
    "compensation_planned",
    "crank_sensitivity",
    "elbow_index",
]
