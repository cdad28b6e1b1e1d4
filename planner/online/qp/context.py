"""The per-cycle context of the online QP (its fields named by what they are)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

Array = np.ndarray

__all__ = ["NX", "QpContext"]

NX = 12
"""Decision variables ``[dq (6); dp (6)]`` (the L1 slacks of the soft rows come after them)."""


@dataclass
class QpContext:
    """The linearisation of one cycle (preallocated, filled in place by :meth:`QpOffsets.linearise`).

    Attributes:
        joints: ``(6,)`` serial DH joints the QP is linearised at [rad]: the ones commanded last (the
        supervisor's, :meth:`QpOffsets.attach_supervisor`), else the encoders; controller_joints: the same,
        controller convention.
        pose_estimate: ``(6,)`` estimated platform pose [m, rad]; pose_cmd: the pose commanded last cycle.
        crank_angles_cmd: ``(6,)`` the cranks of ``pose_cmd`` [rad].
        relative_error: ``(6,)`` relative-pose error to the plan's next sample, platform-base axes [m, rad].
        relative_jacobian: ``(6, 12)`` its Jacobian in ``[dq; dp]``.
        shoulder_distance: ``|shoulder factor|`` [m]; shoulder_gradient: ``(6,)`` its gradient in ``q``.
        crank_jacobian: ``(6, 6)`` ``d theta / d pose`` at ``pose_cmd``.
        leg_tangency: ``(6,)`` ``sqrt(D_i)/L_i - min_tangency`` at ``pose_cmd``; leg_tangency_gradient: ``(6,
        6)``.
        dq_ref: ``(6,)`` the serial joints' target step; wrist_side: ``sign(J5)`` of the reference (+-1).
        dp_prev: the platform step really commanded last cycle (the mover's output, ``pose_cmd`` minus the
            one before); dp_prev2: the one before; pose_plan: the plan's pose of the next
            sample; dp_plan, dp_plan_prev: the plan's platform steps now and one cycle before.
        k_next: the plan sample the step is for.
        buffer: ``(193,)`` the one array the arrays above are views of, in the compiled kernels' layout
            (:data:`planner.online.qp.kernel.CTX_LAYOUT`), or None (separate arrays; see :meth:`packed`).
    """

    joints: Array = field(default_factory=lambda: np.zeros(6))
    controller_joints: Array = field(default_factory=lambda: np.zeros(6))
    pose_estimate: Array = field(default_factory=lambda: np.zeros(6))
    pose_cmd: Array = field(default_factory=lambda: np.zeros(6))
    crank_angles_cmd: Array = field(default_factory=lambda: np.zeros(6))
    relative_error: Array = field(default_factory=lambda: np.zeros(6))
    relative_jacobian: Array = field(default_factory=lambda: np.zeros((6, NX)))
    shoulder_gradient: Array = field(default_factory=lambda: np.zeros(6))
    shoulder_distance: float = 1.0
    crank_jacobian: Array = field(default_factory=lambda: np.zeros((6, 6)))
    dq_ref: Array = field(default_factory=lambda: np.zeros(6))
    wrist_side: float = 1.0
    dp_prev: Array = field(default_factory=lambda: np.zeros(6))
    dp_prev2: Array = field(default_factory=lambda: np.zeros(6))
    leg_tangency: Array = field(default_factory=lambda: np.ones(6))
    leg_tangency_gradient: Array = field(default_factory=lambda: np.zeros((6, 6)))
    pose_plan: Array = field(default_factory=lambda: np.zeros(6))
    dp_plan: Array = field(default_factory=lambda: np.zeros(6))
    dp_plan_prev: Array = field(default_factory=lambda: np.zeros(6))
    k_next: int = 0
    buffer: Array | None = None

    @classmethod
    def packed(cls, W: Array | None = None) -> QpContext:
        """A context whose kernel-side arrays are views of one :attr:`buffer` (one argument per compiled
        call instead of twelve): ``W (193,)`` float64, zeroed here (None: a new array)."""
        from .kernel import CTX_LAYOUT, CTX_SIZE

        if W is None:
            W = np.zeros(CTX_SIZE)
        if W.shape != (CTX_SIZE,) or W.dtype != np.float64:
            raise ValueError(f"QpContext.packed: W must be float64 of shape ({CTX_SIZE},), got {W.dtype} "
                             f"{W.shape}")
        W[:] = 0.0
        views: dict[str, Any] = {name: W[o:o + int(np.prod(shape))].reshape(shape)
                                 for name, o, shape in CTX_LAYOUT if name != "shoulder_distance"}
        views["leg_tangency"][:] = 1.0
        return cls(**views, buffer=W)
