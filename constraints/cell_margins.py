"""All margins of one 13-joint cell configuration in one call: the online QP's per-cycle evaluation.

Rows (names in :attr:`CellMargins.names`): the 12 serial position margins ``J*_lower/upper`` [rad], the 12
crank margins ``crank*_lower/upper`` [rad], the spindle box if any, the 6 platform leg tangencies
``leg*_tangency`` (dimensionless, :func:`constraints.platform_singularity.tangency_margins`), then
``wrist`` [rad], ``elbow`` [m] and ``shoulder`` [m] (``side · factor - minimum``, see
:mod:`constraints.singularity`). Values and gradients are those of :meth:`JointLimits.position_margins`,
``tangency_margins`` and :func:`constraints.singularity.singularity_margins` (tested equal); the hot path
is one scalar kernel compiled with numba when numba is installed (else the reference functions are
called). :meth:`CellMargins.sx` is the CasADi twin for the NLP.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError
from kinematics.platform import PlatformUnreachableError, require_vertical_cranks

from .limits import JointLimits, _check_x
from .margin import Margin, stack_margins
from .platform_singularity import DEFAULT_MIN_TANGENCY, tangency_margins, tangency_margins_sx
from .singularity import DEFAULT_WRIST_THRESHOLD, singularity_margins, singularity_margins_sx

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["CellMargins", "numba_available"]

Array = np.ndarray


# numba types the arguments from the call (float64 arrays, lim and tmin floats): ANN001 waived on the line
def _kernel(
    x, value, grad, sM, sc, slo, shi, T, A, U, r, rl, br, co, so, lim, Lv, tmin, arm, smin, sside, spin  # noqa: ANN001
) -> int:
    """Scalar kernel (numba-compilable). Writes ``value (m,)`` and the non-constant entries of ``grad
    (m, 13)``; returns 0, or ``1 + i`` if leg i is out of reach."""
    # ---- serial box: J = M q + c
    for j in range(6):
        Jj = sc[j]
        for k in range(6):
            Jj += sM[j, k] * x[k]
        value[2 * j] = Jj - slo[j]
        value[2 * j + 1] = shi[j] - Jj
    # ---- cranks
    x0, y0, z0 = x[6], x[7], x[8]
    ca_, sa, cb, sb = math.cos(x[9]), math.sin(x[9]), math.cos(x[10]), math.sin(x[10])
    cg, sg = math.cos(x[11]), math.sin(x[11])
    r00, r01, r02 = ca_ * cb, ca_ * sb * sg - sa * cg, ca_ * sb * cg + sa * sg
    r10, r11, r12 = sa * cb, sa * sb * sg + ca_ * cg, sa * sb * cg - ca_ * sg
    r20, r21, r22 = -sb, cb * sg, cb * cg
    tb = 26 if spin[2] > 0.0 else 24  # first tangency row
    for i in range(6):
        tx, ty, tz = T[i, 0], T[i, 1], T[i, 2]
        px = r00 * tx + r01 * ty + r02 * tz
        py = r10 * tx + r11 * ty + r12 * tz
        pz = r20 * tx + r21 * ty + r22 * tz
        dx = px + x0 - A[i, 0]
        dy = py + y0 - A[i, 1]
        dz = pz + z0 - A[i, 2]
        ux, uy = U[i, 0], U[i, 1]
        xx = dx * ux + dy * uy
        p = (dx * dx + dy * dy + dz * dz + rl[i]) / (2.0 * r[i])
        n = xx * xx + dz * dz
        D = n - p * p
        if D < 0.0:
            return 1 + i
        sq = math.sqrt(D)
        s = br[i]
        S = p * dz + s * xx * sq
        C = p * xx - s * dz * sq
        th = math.atan2(S * co[i] - C * so[i], C * co[i] + S * so[i])
        value[12 + 2 * i] = th + lim
        value[13 + 2 * i] = lim - th
        k = 1.0 / (s * sq)
        kc, ks, kr = C / n * k, S / n * k, k / r[i]
        wx = kc * ux - kr * dx
        wy = kc * uy - kr * dy
        wz = ks - kr * dz
        mx = py * wz - pz * wy
        my = pz * wx - px * wz
        mz = px * wy - py * wx
        g3 = mz
        g4 = -sa * mx + ca_ * my
        g5 = ca_ * cb * mx + sa * cb * my - sb * mz
        row = 12 + 2 * i
        grad[row, 6], grad[row, 7], grad[row, 8] = wx, wy, wz
        grad[row, 9], grad[row, 10], grad[row, 11] = g3, g4, g5
        grad[row + 1, 6], grad[row + 1, 7], grad[row + 1, 8] = -wx, -wy, -wz
        grad[row + 1, 9], grad[row + 1, 10], grad[row + 1, 11] = -g3, -g4, -g5
        # leg tangency sqrt(D)/L: d/dd = (x u + z e_z - p d / r) / (sqrt(D) L)
        kt = 1.0 / (sq * Lv[i])
        pr = p / r[i]
        wx = (xx * ux - pr * dx) * kt
        wy = (xx * uy - pr * dy) * kt
        wz = (dz - pr * dz) * kt
        mx = py * wz - pz * wy
        my = pz * wx - px * wz
        mz = px * wy - py * wx
        row = tb + i
        value[row] = sq / Lv[i] - tmin
        grad[row, 6], grad[row, 7], grad[row, 8] = wx, wy, wz
        grad[row, 9] = mz
        grad[row, 10] = -sa * mx + ca_ * my
        grad[row, 11] = ca_ * cb * mx + sa * cb * my - sb * mz
    # ---- spindle box
    if spin[2] > 0.0:
        value[24] = x[12] - spin[0]
        value[25] = spin[1] - x[12]
    base = tb + 6
    # ---- singularity factors: arm = (a1, a2, a3, w, off2, off3, off5)
    t2 = x[1] + arm[4]
    t3 = x[2] + arm[5]
    t5 = x[4] + arm[6]
    c2, s2, c3, s3 = math.cos(t2), math.sin(t2), math.cos(t3), math.sin(t3)
    a3, w = arm[2], arm[3]
    u = arm[1] + a3 * c3 - w * s3
    v = a3 * s3 + w * c3
    dv3 = a3 * c3 - w * s3
    rho = arm[0] + c2 * u - s2 * v
    side = sside[0]
    if side == 0.0:
        side = 1.0 if t5 >= 0.0 else -1.0
    value[base] = side * t5 - smin[0]
    grad[base, 4] = side
    side = sside[1]
    if side == 0.0:
        side = 1.0 if v >= 0.0 else -1.0
    value[base + 1] = side * v - smin[1]
    grad[base + 1, 2] = side * dv3
    side = sside[2]
    if side == 0.0:
        side = 1.0 if rho >= 0.0 else -1.0
    value[base + 2] = side * rho - smin[2]
    grad[base + 2, 1] = side * (-s2 * u - c2 * v)
    grad[base + 2, 2] = side * (-c2 * v - s2 * dv3)
    return 0


_COMPILED = None


def numba_available() -> bool:
    """True if numba can be imported (the fast path of :class:`CellMargins`)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def compiled_kernel():  # noqa: ANN201
    """The margins' compiled kernel (numba, compiled on first use, cached on disk), called as
    ``kernel(x, value, grad, *CellMargins.kernel_constants())`` (for a caller that fuses it into its own
    compiled call)."""
    global _COMPILED
    if _COMPILED is None:
        import numba

        _COMPILED = numba.njit(cache=True, fastmath=False)(_kernel)
    return _COMPILED


class CellMargins:
    """Position and singularity margins of the cell at one configuration ``x (13,)``.

    Args:
        cell: the cell (robot box, platform, spindle).
        limits: joint limits (default :meth:`JointLimits.from_cell`).
        minimums: ``(wrist [rad], elbow [m], shoulder [m])`` minimum singularity factors.
        sides: fixed sides ``+-1`` of (wrist, elbow, shoulder), or ``None`` = the side at each evaluation.
        min_tangency: minimum platform leg tangency ``sqrt(D_i)/L_i``.
        backend: ``"numba"``, ``"reference"`` (the producers of :mod:`constraints.limits` and
            :mod:`constraints.singularity`) or ``"auto"`` (numba if installed).
    """

    def __init__(
        self,
        cell: Cell,
        limits: JointLimits | None = None,
        minimums: tuple[float, float, float] = (DEFAULT_WRIST_THRESHOLD, 0.05, 0.10),
        sides: tuple[float | None, float | None, float | None] = (None, None, None),
        min_tangency: float = DEFAULT_MIN_TANGENCY,
        backend: Literal["auto", "numba", "reference"] = "auto",
    ):
        self.cell = cell
        self.robot = cell.robot
        self.limits = JointLimits.from_cell(cell) if limits is None else limits
        if len(minimums) != 3 or len(sides) != 3:
            raise InvalidInputError("CellMargins: minimums and sides are (wrist, elbow, shoulder) triples")
        for s in sides:
            if s not in (None, 1, -1, 1.0, -1.0):
                raise InvalidInputError(f"CellMargins: sides must be +1, -1 or None, got {sides}")
        self.minimums = (float(minimums[0]), float(minimums[1]), float(minimums[2]))
        self.sides: tuple[float | None, float | None, float | None] = (sides[0], sides[1], sides[2])
        self.min_tangency = float(min_tangency)
        if backend == "auto":
            backend = "numba" if numba_available() else "reference"
        if backend not in ("numba", "reference"):
            raise InvalidInputError(
                f"CellMargins: backend must be 'auto', 'numba' or 'reference', got {backend!r}"
            )
        if backend == "numba" and not numba_available():
            raise InvalidInputError("CellMargins: backend 'numba' needs the numba package")
        self.backend = backend
        self.names: tuple[str, ...] = (
            self.limits.position_names
            + tuple(f"leg{i + 1}_tangency" for i in range(6))
            + ("wrist", "elbow", "shoulder")
        )
        m = len(self.names)
        P = self.limits.params
        require_vertical_cranks(P, "CellMargins")
        p = self.robot.params
        box = self.limits.serial
        lo, hi = self.limits.spindle_position
        self._args = (
            np.ascontiguousarray(box.M, float),
            np.ascontiguousarray(box.c, float),
            np.ascontiguousarray(box.lower, float),
            np.ascontiguousarray(box.upper, float),
            np.ascontiguousarray(P.T),
            np.ascontiguousarray(P.A),
            np.ascontiguousarray(P.crank_dir),
            np.ascontiguousarray(P.r),
            np.ascontiguousarray(P.r**2 - P.L**2),
            np.ascontiguousarray(P.branch),
            np.cos(P.theta_offset),
            np.sin(P.theta_offset),
            float(P.theta_limit),
            np.ascontiguousarray(P.L),
            self.min_tangency,
            np.array(
                [
                    p.a[1],
                    p.a[2],
                    p.a[3],
                    -math.sin(p.alpha[3]) * p.d[3],
                    p.theta_offset[1],
                    p.theta_offset[2],
                    p.theta_offset[4],
                ],
                float,
            ),
            np.array(self.minimums, float),
            np.array([0.0 if s is None else float(s) for s in self.sides]),
            np.array(
                [
                    lo if math.isfinite(lo) else 0.0,
                    hi if math.isfinite(hi) else 0.0,
                    1.0 if self.limits.has_spindle_position else 0.0,
                ]
            ),
        )
        G = np.zeros((m, N_JOINTS))
        G[0:12:2, :6] = box.M
        G[1:12:2, :6] = -box.M
        if self.limits.has_spindle_position:
            G[24, 12], G[25, 12] = 1.0, -1.0
        self._template = G
        if backend == "numba":
            self._fn = compiled_kernel()
            self._fn(np.r_[self.robot.home, self.cell.pose_home, 0.0], np.empty(m), G.copy(), *self._args)

    @property
    def size(self) -> int:
        """Number of rows."""
        return len(self.names)

    def evaluate(self, x: ArrayLike) -> Margin:
        """All margins at ``x (13,)`` (q [rad], pose [m, rad], phi [rad]); raises
        :class:`kinematics.platform.PlatformUnreachableError` if a leg is out of reach."""
        if self.backend == "reference":
            return self.reference(x)
        if (
            type(x) is not np.ndarray
            or x.dtype != np.float64
            or x.shape != (N_JOINTS,)
            or not math.isfinite(x.sum())
        ):
            x = _check_x(x, "x")
        value = np.empty(len(self.names))
        grad = self._template.copy()
        status = self._fn(x, value, grad, *self._args)
        if status:
            raise PlatformUnreachableError(
                f"x: platform leg {status} out of reach at pose {x[6:12].tolist()}", legs=(int(status),)
            )
        return Margin(value, grad, self.names)

    def evaluate_into(self, x: Array, value: Array, grad: Array) -> int:
        """:meth:`evaluate` without allocation (the supervisor's per-cycle call): ``x (13,)`` float64 finite
        (not checked), ``value (m,)`` receives the values, ``grad (m, 13)`` the gradient's non-constant
        entries (start it from :meth:`gradient_template`). Returns 0, or ``1 + i`` if leg ``i`` is out of
        reach. The same kernel as :meth:`evaluate` (numba backend only)."""
        if self.backend != "numba":
            raise InvalidInputError("CellMargins.evaluate_into: needs the numba backend")
        return int(self._fn(x, value, grad, *self._args))

    def kernel_constants(self) -> tuple:
        """The compiled kernel's constant arguments after ``(x, value, grad)``, in its order: the serial box
        (M, c, lower, upper), the platform (T, A, crank_dir, r, r² − L², branch, cos/sin theta_offset,
        theta_limit, L), the minimum tangency, the serial parameters, the minimums, the sides, the spindle's
        range (for a caller that fuses these rows into its own compiled call)."""
        return self._args

    def gradient_template(self) -> Array:
        """``(m, 13)`` the gradient's constant entries (the rest is written by each evaluation); a copy."""
        return self._template.copy()

    def reference(self, x: ArrayLike) -> Margin:
        """The same rows computed by the reference producers (slow; the test oracle of the kernel)."""
        x = _check_x(x, "x")
        return stack_margins(
            [
                self.limits.position_margins(x),
                tangency_margins(self.limits.platform, x[6:12], self.min_tangency),
                singularity_margins(self.robot, x[:6], self.minimums, self.sides),
            ]
        )

    def sx(self, x: ca.SX, sides: tuple[float, float, float] | None = None) -> ca.SX:
        """SX ``(m, 1)`` twin for a 13x1 SX ``x``; ``sides`` (default: the fixed sides of the constructor)
        must all be +-1 (an NLP fixes them from its warm start)."""
        w, e, s = self.sides if sides is None else sides
        if w is None or e is None or s is None:
            raise InvalidInputError("CellMargins.sx: give fixed sides (+-1) for (wrist, elbow, shoulder)")
        return ca.vertcat(
            self.limits.position_margins_sx(x),
            tangency_margins_sx(self.limits.platform, x[6:12], self.min_tangency),
            singularity_margins_sx(self.robot, x[0:6], self.minimums, (w, e, s)),
        )
