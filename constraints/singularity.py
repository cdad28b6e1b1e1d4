"""Singularities of the wrist-partitioned serial robot (thesis §4.4.2) and the thesis's trigger indices
(§6.5.1).

**The factorisation of det J (Eq. 4-25, derived for the DH structure of ``kinematics.serial``).**
Moving the Jacobian's reference point from the flange to the wrist centre C does not change det J, and
there J is block lower-triangular: ``det J = det[z_i x r_i]_{i=1..3} · det[z4 z5 z6]``. With axes 2 ∥ 3
(``e``), ``(z1 x r1) · e`` and ``e · (r2 x r3)`` separate, and with ``θ_i' = q_i + θ_offset_i``::

    det J = k · elbow · shoulder · sin(wrist),      k = -sin(α1) sin(α4) sin(α5) · a2

    elbow    = a3 sin θ3' + w cos θ3'                         [m],  w = -sin(α3) d4
             = signed distance of C from the upper-arm line (through axes 2 and 3), in the arm plane;
               0 on the stretched (θ3' = -atan2(w, a3)) and the folded arm
    shoulder = a1 + cos θ2' u - sin θ2' elbow,  u = a2 + a3 cos θ3' - w sin θ3'    [m]
             = x of C in DH frame 1 = signed distance of C from axis 1 (C lies in the x1-z1 plane
               because d2 = d3 = 0); the shoulder offset a1 enters the value, not the condition: C on axis 1
    wrist    = θ5' folded into [-π/2, π/2] (``sin(wrist) = sin θ5'``)                      [rad]
             = signed angle between the lines of axes 4 and 6; 0 exactly at θ5' = 0 (and at ±π)

For the Fanuc M-20iA (a1 = 0.15, a2 = 0.79, a3 = 0.25, d4 = 0.835 m; α1 = -90°, α4 = 90°, α5 = -90°):
``k = -a2 = -0.79 m``. Tested against ``np.linalg.det(robot.jacobian(q))`` to rounding.

**The thesis's elbow index "θ3 = 90°" (Eq. 4-28, 6-25) versus the exact condition.** In the controller
convention of the M-20iA, ``J2 = q2 + 90°``, ``J3 = -(q2 + q3) - 90°``, so ``q3 = -(J2 + J3)`` and the
exact elbow condition ``elbow = 0`` reads ``J2 + J3 = atan2(d4, a3) = 73.33°`` (stretched) or
``73.33° - 180° = -106.67°`` (folded; the thesis's θ3 = -90° case, which it rules out by interference).
The thesis's ``J3 = 90°`` is this condition with the forearm offset a3 neglected (``atan2(d4, 0) = 90°``)
*and* the upper arm vertical (J2 = 0); with a3 = 250 mm it is exact only at
``J2 = -atan2(a3, d4) = -16.67°``; at J2 = 0 the thesis index fires 16.67° away from the stretched arm
(elbow = -0.25 m = -a3 there). :func:`elbow_trigger` offers both: ``mode="thesis"`` (|J3 - 90°|) and
``mode="exact"`` (the elbow angle, |J2 + J3 - 73.33°| folded into [-90°, 90°], in general
``atan2(elbow, u - a2)`` folded).

Triggers (§6.5.1, Eq. 6-13, 6-25, 6-32) use the controller convention as the thesis does (encoders);
margins ``side · factor - minimum`` (positive = safe) feed the QP/NLP.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError
from kinematics.serial import SerialRobot
from kinematics.transforms import as_array

from .margin import Array, Margin
from .safe_set import WRIST_TRIGGER

__all__ = [
    "DEFAULT_ELBOW_THRESHOLD",
    "DEFAULT_SHOULDER_THRESHOLD",
    "DEFAULT_WRIST_THRESHOLD",
    "SerialSingularity",
    "SingularityFactors",
    "Trigger",
    "elbow_margin",
    "elbow_margin_sx",
    "elbow_sx",
    "elbow_trigger",
    "factor_gradients",
    "serial_singularity",
    "shoulder_margin",
    "shoulder_margin_sx",
    "shoulder_sx",
    "shoulder_trigger",
    "singularity_constant",
    "singularity_factors",
    "singularity_margins",
    "singularity_margins_sx",
    "wrist_margin",
    "wrist_margin_sx",
    "wrist_trigger",
]

DEFAULT_WRIST_THRESHOLD = WRIST_TRIGGER  # Δθ5min, thesis §7.3.2 (constraints.safe_set)
# Δθ3min and Δdmin: defaults of the free-standing trigger functions only (the online rule passes its
# RuleOptions). They are not the safe set's elbow / shoulder margins and do not read them: Δθ3min bounds
# an angle (|J3 - 90°|, or the exact elbow angle) where safe_set.PLAN bounds the elbow *factor* [m] (the
# wrist centre's distance from the stretched arm) and POLICY the exact angle as a keep-out margin; Δdmin
# is the half-width of the thesis's box on the wrist centre's (x, y) (Eq. 6-32), where the margins bound
# the signed distance from axis 1. Both are assumptions (the thesis gives no number).
DEFAULT_ELBOW_THRESHOLD = math.radians(5.0)  # Δθ3min [rad], assumption
DEFAULT_SHOULDER_THRESHOLD = 0.10  # Δdmin [m], assumption


class SingularityFactors(NamedTuple):
    """The three factors of det J (module docstring), each ``(...)``.

    Attributes:
        elbow: [m] signed distance of the wrist centre from the upper-arm line.
        shoulder: [m] signed distance of the wrist centre from axis 1.
        wrist: [rad] θ5' folded into [-π/2, π/2].
    """

    elbow: Array
    shoulder: Array
    wrist: Array


class SerialSingularity(NamedTuple):
    """Singularity measures of the serial robot at ``q (..., 6)``.

    Attributes:
        elbow, shoulder, wrist: the factors of :class:`SingularityFactors` [m, m, rad].
        det: ``det J`` of the flange Jacobian (rows [v; ω]) = ``k · elbow · shoulder · sin(wrist)`` [m^3].
        sigma_min: smallest singular value of J (mixed units: J maps [rad/s] to [m/s; rad/s]).
        manipulability: Yoshikawa's ``sqrt(det(J J^T))`` (= |det J| for the square J) [m^3].
    """

    elbow: Array
    shoulder: Array
    wrist: Array
    det: Array
    sigma_min: Array
    manipulability: Array


class Trigger(NamedTuple):
    """A thesis trigger index (§6.5.1).

    Attributes:
        active: ``(...)`` bool, the trigger condition holds.
        value: ``(...)`` or ``(..., 2)`` the index [rad or m] compared with the threshold.
        threshold: the threshold [rad or m].
    """

    active: NDArray[np.bool_]
    value: Array
    threshold: float


def _geometry(robot: SerialRobot) -> tuple[float, float, float, float, float]:
    p = robot.params
    return float(p.a[1]), float(p.a[2]), float(p.a[3]), float(-math.sin(p.alpha[3]) * p.d[3]), 0.0


def singularity_constant(robot: SerialRobot) -> float:
    """``k`` of ``det J = k · elbow · shoulder · sin(wrist)`` [m] (-0.79 m for the M-20iA)."""
    p = robot.params
    return float(-math.sin(p.alpha[1]) * math.sin(p.alpha[4]) * math.sin(p.alpha[5]) * p.a[2])


def _fold(t: Array) -> Array:
    """Angle folded into [-π/2, π/2] with the same sine."""
    t = np.remainder(t + np.pi, 2.0 * np.pi) - np.pi  # [-π, π)
    return np.where(t > 0.5 * np.pi, np.pi - t, np.where(t < -0.5 * np.pi, -np.pi - t, t))[()]


def _arm(robot: SerialRobot, q: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
    """``(c2, s2, u, v, c3, s3)`` of the arm at DH joints ``q (..., 6)``."""
    _, a2, a3, w, _ = _geometry(robot)
    th = q + robot.params.theta_offset
    c2, s2, c3, s3 = np.cos(th[..., 1]), np.sin(th[..., 1]), np.cos(th[..., 2]), np.sin(th[..., 2])
    u = a2 + a3 * c3 - w * s3
    v = a3 * s3 + w * c3
    return c2, s2, u, v, c3, s3


def singularity_factors(robot: SerialRobot, q: ArrayLike) -> SingularityFactors:
    """The closed-form factors (elbow [m], shoulder [m], wrist [rad]) of det J at ``q (..., 6)`` [rad]."""
    q = as_array(q, "q", (6,))
    a1 = float(robot.params.a[1])
    c2, s2, u, v, _, _ = _arm(robot, q)
    wrist = _fold(q[..., 4] + robot.params.theta_offset[4])
    return SingularityFactors(v, a1 + c2 * u - s2 * v, wrist)


def serial_singularity(robot: SerialRobot, q: ArrayLike) -> SerialSingularity:
    """Factors, det J, smallest singular value and manipulability of the flange Jacobian at ``q (..., 6)``."""
    f = singularity_factors(robot, q)
    det = singularity_constant(robot) * f.elbow * f.shoulder * np.sin(f.wrist)
    sv = np.linalg.svd(robot.jacobian(q), compute_uv=False)
    return SerialSingularity(f.elbow, f.shoulder, f.wrist, det, sv[..., -1], np.prod(sv, axis=-1))


def factor_gradients(robot: SerialRobot, q: ArrayLike) -> Array:
    """``(3, 6)``: d(elbow, shoulder, θ5')/dq at one ``q (6,)`` (θ5' unfolded: its gradient is e5)."""
    q = as_array(q, "q", (6,))
    if q.shape != (6,):
        raise InvalidInputError(f"q: expected shape (6,), got {q.shape}")
    _, _, a3, w, _ = _geometry(robot)
    c2, s2, u, v, c3, s3 = _arm(robot, q)
    dv3 = a3 * c3 - w * s3  # d elbow / d q3 (= u - a2)
    G = np.zeros((3, 6))
    G[0, 2] = dv3
    G[1, 1] = -s2 * u - c2 * v
    G[1, 2] = -c2 * v - s2 * dv3
    G[2, 4] = 1.0
    return G


# ---------------------------------------------------------------------------------------------- triggers
def wrist_trigger(robot: SerialRobot, q: ArrayLike, threshold: float = DEFAULT_WRIST_THRESHOLD) -> Trigger:
    """Eq. 6-13: ``|θ5| <= Δθ5min`` with θ5 the controller's joint 5 [rad] (J5 = -q5 on the M-20iA)."""
    J = robot.controller_from_dh(as_array(q, "q", (6,)))
    _check_threshold(threshold)
    return Trigger(np.abs(J[..., 4]) <= threshold, J[..., 4], float(threshold))


def elbow_trigger(
    robot: SerialRobot,
    q: ArrayLike,
    threshold: float = DEFAULT_ELBOW_THRESHOLD,
    mode: Literal["thesis", "exact"] = "thesis",
) -> Trigger:
    """Eq. 6-25 ``|θ3 - 90°| <= Δθ3min``.

    ``mode="thesis"``: value ``J3 - π/2`` with J3 the controller's joint 3 [rad] (the thesis's index).
    ``mode="exact"``: value = the elbow angle, ``atan2(elbow, u - a2)`` folded into [-π/2, π/2] [rad]: the
    angle between the forearm line (axis 3 → wrist centre) and the upper-arm line, 0 exactly where
    ``elbow = 0`` (see the module docstring for how the two relate).
    """
    q = as_array(q, "q", (6,))
    _check_threshold(threshold)
    if mode == "thesis":
        val = robot.controller_from_dh(q)[..., 2] - 0.5 * np.pi
    elif mode == "exact":
        _, a2, _, _, _ = _geometry(robot)
        _, _, u, v, _, _ = _arm(robot, q)
        val = _fold(np.arctan2(v, u - a2))
    else:
        raise InvalidInputError(f"elbow_trigger: mode must be 'thesis' or 'exact', got {mode!r}")
    return Trigger(np.abs(val) <= threshold, val, float(threshold))


def shoulder_trigger(
    robot: SerialRobot,
    q: ArrayLike,
    threshold: float = DEFAULT_SHOULDER_THRESHOLD,
    mode: Literal["thesis", "exact"] = "thesis",
) -> Trigger:
    """Eq. 6-32 ``|x6| <= Δdmin and |y6| <= Δdmin``.

    ``mode="thesis"``: value ``(..., 2)`` = (x, y) [m] of the wrist centre in DH frame 0 (= frame 1 at
    θ1 = 0, the thesis's "origin of frame 6 at the wrist centre"). ``mode="exact"``: value = the
    ``shoulder`` factor [m] (signed distance from axis 1), active where ``|shoulder| <= threshold``.
    """
    q = as_array(q, "q", (6,))
    _check_threshold(threshold)
    if mode == "thesis":
        T_0_4 = np.linalg.inv(robot.params.T_base_0) @ robot.frames(q)[..., 3, :, :]
        val = T_0_4[..., :2, 3]
        return Trigger(np.all(np.abs(val) <= threshold, axis=-1), val, float(threshold))
    if mode == "exact":
        val = singularity_factors(robot, q).shoulder
        return Trigger(np.abs(val) <= threshold, val, float(threshold))
    raise InvalidInputError(f"shoulder_trigger: mode must be 'thesis' or 'exact', got {mode!r}")


def _check_threshold(threshold: float) -> None:
    if not (isinstance(threshold, (int, float)) and math.isfinite(threshold) and threshold >= 0):
        raise InvalidInputError(f"threshold: must be a finite number >= 0, got {threshold!r}")


# ---------------------------------------------------------------------------------------------- margins
def _side(side: float | None, value: float, what: str) -> float:
    if side is None:
        return 1.0 if value >= 0.0 else -1.0
    if side not in (1, -1, 1.0, -1.0):
        raise InvalidInputError(f"{what}: side must be +1, -1 or None (the current side), got {side!r}")
    return float(side)


def _one(q: ArrayLike) -> Array:
    q = as_array(q, "q", (6,))
    if q.shape != (6,):
        raise InvalidInputError(f"q: expected shape (6,), got {q.shape}")
    return q


def _margin_row(value: float, grad6: Array, name: str) -> Margin:
    g = np.zeros((1, N_JOINTS))
    g[0, :6] = grad6
    return Margin(np.array([value]), g, (name,))


def wrist_margin(
    robot: SerialRobot, q: ArrayLike, minimum: float = DEFAULT_WRIST_THRESHOLD, side: float | None = None
) -> Margin:
    """``side · θ5' - minimum`` [rad] (θ5' = q5 + offset, unfolded); ``side=None`` takes the current side."""
    q = _one(q)
    t5 = float(q[4] + robot.params.theta_offset[4])
    s = _side(side, t5, "wrist_margin")
    g = np.zeros(6)
    g[4] = s
    return _margin_row(s * t5 - minimum, g, "wrist")


def elbow_margin(
    robot: SerialRobot, q: ArrayLike, minimum: float = 0.05, side: float | None = None
) -> Margin:
    """``side · elbow - minimum`` [m]; ``side=None`` takes the current side (elbow up/down branch)."""
    q = _one(q)
    e = float(singularity_factors(robot, q).elbow)
    s = _side(side, e, "elbow_margin")
    return _margin_row(s * e - minimum, s * factor_gradients(robot, q)[0], "elbow")


def shoulder_margin(
    robot: SerialRobot, q: ArrayLike, minimum: float = 0.10, side: float | None = None
) -> Margin:
    """``side · shoulder - minimum`` [m]; ``side=None`` takes the current side (wrist centre in
    front/behind)."""
    q = _one(q)
    sh = float(singularity_factors(robot, q).shoulder)
    s = _side(side, sh, "shoulder_margin")
    return _margin_row(s * sh - minimum, s * factor_gradients(robot, q)[1], "shoulder")


def singularity_margins(
    robot: SerialRobot,
    q: ArrayLike,
    minimums: tuple[float, float, float] = (DEFAULT_WRIST_THRESHOLD, 0.05, 0.10),
    sides: tuple[float | None, float | None, float | None] = (None, None, None),
) -> Margin:
    """Rows ``wrist`` [rad], ``elbow`` [m], ``shoulder`` [m] (see the single-row functions)."""
    from .margin import stack_margins

    return stack_margins(
        [
            wrist_margin(robot, q, minimums[0], sides[0]),
            elbow_margin(robot, q, minimums[1], sides[1]),
            shoulder_margin(robot, q, minimums[2], sides[2]),
        ]
    )


# ---------------------------------------------------------------------------------------------- CasADi twins
def elbow_sx(robot: SerialRobot, q: ca.SX) -> ca.SX:
    """SX twin of the elbow factor [m] of DH joints ``q`` (6x1 SX)."""
    _, _, a3, w, _ = _geometry(robot)
    t3 = q[2] + float(robot.params.theta_offset[2])
    return a3 * ca.sin(t3) + w * ca.cos(t3)


def shoulder_sx(robot: SerialRobot, q: ca.SX) -> ca.SX:
    """SX twin of the shoulder factor [m]."""
    a1, a2, a3, w, _ = _geometry(robot)
    t2 = q[1] + float(robot.params.theta_offset[1])
    t3 = q[2] + float(robot.params.theta_offset[2])
    u = a2 + a3 * ca.cos(t3) - w * ca.sin(t3)
    v = a3 * ca.sin(t3) + w * ca.cos(t3)
    return a1 + ca.cos(t2) * u - ca.sin(t2) * v


def _fixed_side(side: float, what: str) -> float:
    if side not in (1, -1, 1.0, -1.0):
        raise InvalidInputError(
            f"{what}: side must be +1 or -1 in the NLP (fix it from the warm start), got {side!r}"
        )
    return float(side)


def wrist_margin_sx(robot: SerialRobot, q: ca.SX, minimum: float, side: float) -> ca.SX:
    """SX ``side · θ5' - minimum`` [rad]."""
    return _fixed_side(side, "wrist_margin_sx") * (q[4] + float(robot.params.theta_offset[4])) - minimum


def elbow_margin_sx(robot: SerialRobot, q: ca.SX, minimum: float, side: float) -> ca.SX:
    """SX ``side · elbow - minimum`` [m]."""
    return _fixed_side(side, "elbow_margin_sx") * elbow_sx(robot, q) - minimum


def shoulder_margin_sx(robot: SerialRobot, q: ca.SX, minimum: float, side: float) -> ca.SX:
    """SX ``side · shoulder - minimum`` [m]."""
    return _fixed_side(side, "shoulder_margin_sx") * shoulder_sx(robot, q) - minimum


def singularity_margins_sx(
    robot: SerialRobot, q: ca.SX, minimums: tuple[float, float, float], sides: tuple[float, float, float]
) -> ca.SX:
    """SX ``(3, 1)`` twin of :func:`singularity_margins` (rows wrist, elbow, shoulder; sides fixed)."""
    return ca.vertcat(
        wrist_margin_sx(robot, q, minimums[0], sides[0]),
        elbow_margin_sx(robot, q, minimums[1], sides[1]),
        shoulder_margin_sx(robot, q, minimums[2], sides[2]),
    )
