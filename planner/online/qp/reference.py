"""The avoidance reference of the online QP (set up once from the plan): the wrist taken around the J5 = 0
pole, the joints softly clamped inside their box (see :mod:`planner.online.qp`) — only where the plan leaves
the QP's own margins (:data:`constraints.safe_set.POLICY`). A plan inside them (every NLP plan: it keeps the
wider ``PLAN`` tier) is its own reference: the QP does not pull the arm away from it (before, the soft clamp
1.5 deg inside the box pulled the demo's second course, J5 0.2 deg from its limit, 1.3 deg in — through the
relative-pose equality, with the platform)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.serial import SerialRobot

    from .policy import QpOptions

Array = np.ndarray

__all__ = ["avoidance_reference"]


def _smin(x: Array, c: float, w: float) -> Array:
    """Smooth min(x, c) with softness ``w``."""
    return c - w * np.logaddexp(0.0, (c - x) / w)


def _smax(x: Array, c: float, w: float) -> Array:
    return c + w * np.logaddexp(0.0, (x - c) / w)


def avoidance_reference(robot: SerialRobot, q_plan: Array, settings: QpOptions) -> Array:
    """``q_ref (N, 6)`` DH: the plan with the wrist taken around the J5 = 0 pole where ``|J5|`` comes within
    ``settings.wrist_margin`` of it (or crosses it), and a joint softly clamped inside its box where the plan
    comes within ``settings.joint_margin`` of a limit; elsewhere the plan itself (see the module
    docstring)."""
    S = settings
    p = robot.params
    lim = robot.limits
    q = np.array(q_plan, float)
    J_plan = robot.controller_from_dh(q)
    s4 = -math.sin(p.alpha[4])                  # tilt = s4 * (q5 + offset5) (wrist: Rz(q4) Ry(tilt) Rz(q6))
    tilt = s4 * (q[:, 4] + p.theta_offset[4])
    az = q[:, 3] + p.theta_offset[3]
    rd = S.wrist_detour
    soft = math.radians(1.0)
    P = np.stack([tilt * np.cos(az), tilt * np.sin(az)], axis=1)
    rad = np.linalg.norm(P, axis=1)
    crosses = bool(np.any(np.sign(tilt[1:]) * np.sign(tilt[:-1]) < 0)) or bool(np.any(tilt == 0.0))
    if crosses:
        kc = int(np.argmin(rad))
        a, b = max(kc - 5, 0), min(kc + 5, len(q) - 1)
        t_hat = P[b] - P[a]
        t_hat /= np.linalg.norm(t_hat)
        width = 2.0 * rd
        best = None
        for side in (1.0, -1.0):
            n_hat = side * np.array([-t_hat[1], t_hat[0]])
            u = (P - P[kc]) @ t_hat
            v = P @ n_hat
            c = np.where(np.abs(u) < width, np.cos(np.pi * u / (2 * width)) ** 2, 0.0)
            push = (_smax(v, rd, soft) - v) * c
            A = P + push[:, None] * n_hat
            s0 = 1.0 if tilt[0] > 0 else -1.0
            tilt_r = s0 * np.linalg.norm(A, axis=1)
            az_r = np.unwrap(np.arctan2(s0 * A[:, 1], s0 * A[:, 0]))
            az_r += np.round((az[0] - az_r[0]) / (2 * np.pi)) * 2 * np.pi
            cand = q.copy()
            cand[:, 3] = az_r - p.theta_offset[3]
            cand[:, 4] = tilt_r / s4 - p.theta_offset[4]
            cand[:, 5] = q[:, 5] + (az - az_r)
            J = robot.controller_from_dh(cand)
            margin = float(np.min(np.minimum(J - lim.lower, lim.upper - J)))
            if best is None or margin > best[0]:
                best = (margin, cand)
        assert best is not None
        q = best[1]
    elif float(np.abs(J_plan[:, 4]).min()) < S.wrist_margin:
        s0 = 1.0 if np.median(tilt) >= 0 else -1.0
        tilt_r = s0 * _smax(s0 * tilt, rd, soft)
        q[:, 4] = tilt_r / s4 - p.theta_offset[4]
    J = robot.controller_from_dh(q)
    near = np.minimum(J - lim.lower, lim.upper - J).min(axis=0) < S.joint_margin
    if not near.any():
        return q
    lo, hi = lim.lower + S.reference_margin, lim.upper - S.reference_margin
    for i in np.flatnonzero(near):
        J[:, i] = _smin(_smax(J[:, i], lo[i], soft), hi[i], soft)
    return robot.dh_from_controller(J)
