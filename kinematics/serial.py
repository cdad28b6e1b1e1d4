"""Wrist-partitioned 6R serial robots in modified (Craig) DH form: FK, Jacobian, closed-form IK.

``q`` is always the vector of DH joint variables (the θ_i of the thesis's DH tables, before the table's
constant offsets are added) in [rad]. The robot controller's convention is reached only through
:meth:`SerialRobot.controller_from_dh` / :meth:`SerialRobot.dh_from_controller`; joint limits live there.

IK branches (``ik_all``): index ``b = 4*shoulder + 2*elbow + wrist`` with each bit one of the two solutions
(shoulder: θ1 = atan2(py, px) or +π; elbow: ± in Eq. 3-12; wrist: the sign of sin θ5).
"""

from __future__ import annotations

import math
from functools import cached_property, lru_cache
from itertools import product
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidInputError, UnreachableError
from .params import JointBox, SerialParams, serial_params
from .transforms import as_array, check_transform, inv_T

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

Array = np.ndarray
TWO_PI = 2.0 * np.pi
_TIE = 1e-9  # [rad] branches whose Σ|q - near| differ by less than this tie; the lowest index wins
_EPS_TURN = 1e-9  # [turns] slack of the controller-turn ranges of a coupled block (exact check after)
_WRIST_NEAR = 1e-6  # sin θ5 below this: θ6 from the wrist's θ4 ± θ6 (θ4, θ6 alone lose ~1e-16 / sin θ5)
_BLOCK = 1024  # ik_all works through a batch in blocks of this many poses (the temporaries stay in cache)

__all__ = ["SerialRobot", "denso_vp6242g", "fanuc_m20ia", "wrap_angle"]


def wrap_angle(x: ArrayLike) -> Array:
    """Wrap angles to (-π, π] [rad]."""
    x = np.asarray(x, dtype=float)
    return x - TWO_PI * np.ceil((x - np.pi) / TWO_PI)


def _dh_links(p: SerialParams, q: Array, ca: Array, sa: Array) -> Array:
    """Link transforms ``(..., 6, 4, 4)``: T_{i-1,i}(q_i), modified DH (``ca, sa`` = cos, sin of α)."""
    th = q + p.theta_offset
    ct, st = np.cos(th), np.sin(th)
    T = np.zeros(q.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st
    T[..., 0, 3] = p.a
    T[..., 1, 0] = st * ca
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -sa
    T[..., 1, 3] = -sa * p.d
    T[..., 2, 0] = st * sa
    T[..., 2, 1] = ct * sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = ca * p.d
    T[..., 3, 3] = 1.0
    return T


def _coupled_blocks(M: Array, free: list[int],
                    name: str) -> list[tuple[tuple[int, ...], tuple[int, ...], Array]]:
    """The coupled blocks of the controller map ``J = M q + c``: connected sets of rows and joints of ``M``'s
    nonzeros, other than the ``free`` joints (a ±1 row of their own), as ``(rows R, joints K, W)`` with
    ``W = M_RK^-1`` (integer, ``(|K|, |R|)``).

    A 2π turn of a controller row must be a whole number of turns of the block's joints: raises
    :class:`InvalidInputError` unless ``M_RK`` is integer and unimodular (det ±1, so ``W`` is integer too).
    """
    nz = M != 0.0
    seen = set(free)
    out = []
    for k0 in range(M.shape[1]):
        if k0 in seen:
            continue
        joints, rows, todo = {k0}, set(), [k0]
        while todo:
            for i in np.flatnonzero(nz[:, todo.pop()]).tolist():
                if i not in rows:
                    rows.add(i)
                    new = set(np.flatnonzero(nz[i]).tolist()) - joints
                    joints |= new
                    todo.extend(new)
        seen |= joints
        R, K = tuple(sorted(rows)), tuple(sorted(joints))
        Mb = M[np.ix_(R, K)]
        W = np.rint(np.linalg.inv(Mb)) if len(R) == len(K) else None
        if W is None or not np.array_equal(Mb, np.rint(Mb)) or not np.array_equal(W @ Mb, np.eye(len(K))):
            named = f"rows {', '.join(f'J{i + 1}' for i in R)} map joints {', '.join(f'q{k + 1}' for k in K)}"
            raise InvalidInputError(f"{name}: controller.M: {named} by a matrix that is not integer and "
                                    "unimodular; 2π turns of those rows are not whole turns of the joints")
        out.append((R, K, W))
    return out


@lru_cache(maxsize=64)
def _turn_grid(counts: tuple[int, ...]) -> Array:
    """Every ``t`` with ``0 <= t_r < counts[r]``, in ``itertools.product`` order (the last varies fastest);
    ``(Π counts, len(counts))`` float."""
    grid = np.indices(counts).reshape(len(counts), -1).T.astype(float)
    grid.setflags(write=False)  # shared by the cache
    return grid



class _IkConstants(NamedTuple):
    """Constants of the scalar IK and branch selection (Python floats, read once): link lengths [m] d6, a1,
    a2, a3, d1, d4; l2 = a2² + a3² + d4², two_a2 = 2 a2, R3 = |(a3, d4)|, phi = atan2(d4, a3); sines/cosines
    of the twists sg1 = sin α1, s4, ca1, ca3, sa3; the DH angle offsets ``offset (6,)`` [rad]."""

    d6: float
    a1: float
    a2: float
    a3: float
    d1: float
    d4: float
    l2: float
    two_a2: float
    R3: float
    phi: float
    sg1: float
    s4: float
    ca1: float
    ca3: float
    sa3: float
    offset: tuple[float, ...]


class SerialRobot:
    """A 6R wrist-partitioned arm (both machines of the thesis), built from one :class:`SerialParams`."""

    def __init__(self, params: SerialParams):
        p = params
        if not (abs(p.a[4]) < 1e-12 and abs(p.a[5]) < 1e-12 and abs(p.d[4]) < 1e-12
                and abs(p.d[1]) < 1e-12 and abs(p.d[2]) < 1e-12):
            raise InvalidInputError(
                f"{p.name}: closed-form IK needs a4 = a5 = d2 = d3 = d5 = 0 (a spherical wrist)"
            )
        s4 = math.sin(p.alpha[4])
        if not (
            abs(abs(s4) - 1.0) < 1e-12
            and abs(p.alpha[5] + p.alpha[4]) < 1e-12
            and abs(math.cos(p.alpha[1])) < 1e-12
            and abs(math.sin(p.alpha[2])) < 1e-12
            and abs(math.sin(p.alpha[0])) < 1e-12
        ):
            raise InvalidInputError(f"{p.name}: closed-form IK needs alpha = (0, ±90°, 0, *, ±90°, ∓90°)")
        self.params = p
        self.name = p.name
        self._T_0_base = inv_T(p.T_base_0)
        self._T_flange_6 = inv_T(p.T_6_flange)
        self._s4 = s4
        self._s1 = math.sin(p.alpha[1])
        self._ca, self._sa = np.cos(p.alpha), np.sin(p.alpha)
        # constants of the scalar IK and branch selection (Python floats, read once)
        a1, a2, a3, d1, d4 = (float(v) for v in (p.a[1], p.a[2], p.a[3], p.d[0], p.d[3]))
        self._ik_const = _IkConstants(
            float(p.d[5]),
            a1,
            a2,
            a3,
            d1,
            d4,
            a2 * a2 + a3 * a3 + d4 * d4,
            2.0 * a2,
            math.hypot(a3, d4),
            math.atan2(d4, a3),
            self._s1,
            s4,
            math.cos(p.alpha[1]),
            math.cos(p.alpha[3]),
            math.sin(p.alpha[3]),
            tuple(p.theta_offset.tolist()),
        )
        M = p.limits.M
        self._ctrl_all = tuple(  # per controller joint: (i, c_i, ((k, M_ik) for the nonzero M_ik))
            (i, float(p.limits.c[i]), tuple((k, float(M[i, k])) for k in range(6) if M[i, k] != 0.0))
            for i in range(6)
        )
        self._lower, self._upper = p.limits.lower.tolist(), p.limits.upper.tolist()
        # a joint is "free" when one controller row holds it alone (J_i = ±q_k + c_i) and no other row holds
        # it: its 2π-equivalent is chosen on its own, in closed form. The others form coupled blocks (rows
        # that mix joints, e.g. the Fanuc's J3 = -(q2 + q3) - 90° with J2 = q2 + 90°): their equivalents are
        # enumerated in controller space, a handful per row (see _coupled_blocks)
        nnz = M != 0.0
        free = [
            (k, i, float(M[i, k]), float(p.limits.c[i]))
            for i in range(6)
            for k in range(6)
            if abs(M[i, k]) == 1.0 and nnz[i].sum() == 1 and nnz[:, k].sum() == 1
        ]
        self._free = tuple(free)  # (joint k, row i, M_ik = ±1, c_i)
        self._free_k = np.array([f[0] for f in free], dtype=int)
        self._free_row = np.array([f[1] for f in free], dtype=int)
        self._free_pos = np.array([f[2] > 0 for f in free], dtype=bool)
        self._free_c = np.array([f[3] for f in free])
        blocks, blocks_np = [], []
        for R, K, W in _coupled_blocks(M, [f[0] for f in free], p.name):
            # for _fit: rows as (i, c_i, terms (a, M_ik) over the block's joints a = 0..|K|-1), the joints K,
            # W = M_RK^-1 as its integer nonzeros (r, W_ar) per joint a
            rows = tuple(
                (i, float(p.limits.c[i]), tuple((a, float(M[i, k])) for a, k in enumerate(K) if M[i, k]))
                for i in R
            )
            blocks.append((rows, K, tuple(tuple((r, int(v)) for r, v in enumerate(w) if v) for w in W)))
            # for _fit_batch: rows R, joints K, M_RK, c_R, W as arrays
            blocks_np.append((np.array(R), np.array(K), M[np.ix_(R, K)], p.limits.c[list(R)], 1.0 * W))
        self._blocks, self._blocks_np = tuple(blocks), tuple(blocks_np)
        # both machines place frame 0 and the flange by pure translations: then T06 is a shift of the rows
        pure = all(np.array_equal(T[:3, :3], np.eye(3)) for T in (self._T_0_base, self._T_flange_6))
        self._shifts_06 = (self._T_0_base[:3, 3].tolist(), self._T_flange_6[:3, 3].tolist()) if pure else None
        # the compiled ik_nearest (numba; compiled on first use): its constants, scratch, the kernel
        self._ik_kc = (
            np.array(self._T_0_base[:3, 3].tolist() + self._T_flange_6[:3, 3].tolist()
                     + list(self._ik_const[:15]) + list(self._ik_const.offset))
            if pure else None
        )

    # ------------------------------------------------------------------ conventions and limits
    @property
    def limits(self) -> JointBox:
        """Joint limits (controller convention) and the linear map to it."""
        return self.params.limits

    def controller_from_dh(self, q: ArrayLike) -> Array:
        """Controller joints ``J (..., 6)`` [rad] from DH joint variables ``q (..., 6)`` [rad]:
        J = M q + c."""
        q = np.asarray(q, dtype=float)
        return q @ self.limits.M.T + self.limits.c

    def dh_from_controller(self, J: ArrayLike) -> Array:
        """DH joint variables ``q (..., 6)`` [rad] from controller joints ``J (..., 6)`` [rad]."""
        J = np.asarray(J, dtype=float)
        return (J - self.limits.c) @ self.limits.M_inv.T

    def within_limits(self, q: ArrayLike, margin: float | ArrayLike = 0.0) -> Array:
        """True where every controller joint is inside [lower + margin, upper - margin]; ``(...)`` bool."""
        J = self.controller_from_dh(q)
        return np.all((J >= self.limits.lower + margin) & (J <= self.limits.upper - margin), axis=-1)

    @cached_property
    def home(self) -> Array:
        """Controller zero (J = 0) expressed as DH joint variables ``(6,)`` [rad]."""
        return self.dh_from_controller(np.zeros(6))

    def random_q(self, n: int, rng: np.random.Generator, margin: float = 0.0) -> Array:
        """``(n, 6)`` DH joint vectors drawn uniformly inside the controller box (shrunk by ``margin``
        [rad])."""
        lo, hi = self.limits.lower + margin, self.limits.upper - margin
        return self.dh_from_controller(rng.uniform(lo, hi, size=(n, 6)))

    # ------------------------------------------------------------------ forward kinematics
    def _check_q(self, q: ArrayLike) -> Array:
        return as_array(q, "q", (6,))

    def frames(self, q: ArrayLike) -> Array:
        """Poses of DH frames 1..6 and the flange in the robot base, ``(..., 7, 4, 4)`` [m]."""
        q = self._check_q(q)
        L = _dh_links(self.params, q, self._ca, self._sa)
        out = np.empty(q.shape[:-1] + (7, 4, 4))
        T = np.broadcast_to(self.params.T_base_0, q.shape[:-1] + (4, 4))
        for i in range(6):
            T = T @ L[..., i, :, :]
            out[..., i, :, :] = T
        out[..., 6, :, :] = T @ self.params.T_6_flange
        return out

    def fk(self, q: ArrayLike) -> Array:
        """Flange pose ``T_base_flange (..., 4, 4)`` [m] from DH joint variables ``q (..., 6)`` [rad]."""
        q = self._check_q(q)
        L = _dh_links(self.params, q, self._ca, self._sa)
        T = self.params.T_base_0 @ L[..., 0, :, :]
        for i in range(1, 6):
            T = T @ L[..., i, :, :]
        return T @ self.params.T_6_flange

    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian ``(..., 6, 6)`` at the flange, base-aligned, rows ``[v; ω]``."""
        F = self.frames(q)
        z = F[..., :6, :3, 2]
        r = F[..., 6, None, :3, 3] - F[..., :6, :3, 3]  # joint axis origins -> flange
        zx, zy, zz = z[..., 0], z[..., 1], z[..., 2]
        rx, ry, rz = r[..., 0], r[..., 1], r[..., 2]
        J = np.empty(z.shape[:-2] + (6, 6))
        J[..., 0, :] = zy * rz - zz * ry  # z x r, written out (np.cross costs more than the rest for one q)
        J[..., 1, :] = zz * rx - zx * rz
        J[..., 2, :] = zx * ry - zy * rx
        J[..., 3:, :] = np.swapaxes(z, -1, -2)
        return J

    def wrist_center(self, q: ArrayLike) -> Array:
        """Wrist centre (origin of frames 4 and 5) in the robot base ``(..., 3)`` [m]."""
        return self.frames(q)[..., 3, :3, 3]

    # ------------------------------------------------------------------ inverse kinematics
    def ik_all(self, T_base_flange: ArrayLike, check: bool = True) -> tuple[Array, Array]:
        """All 8 closed-form branches (Eq. 3-11..3-20, errata fixed) for flange poses ``(..., 4, 4)``.

        Returns ``Q (..., 8, 6)`` DH joint variables wrapped to (-π, π] [rad] and ``ok (..., 8)``: the branch
        exists (the wrist centre is reachable). Limits are not applied here (see :meth:`ik`). On the wrist
        singularity (sin θ5 = 0) θ4 is set to 0 and θ6 takes the whole rotation; near it (sin θ5 below
        1e-6, where θ4 and θ6 alone are ill-conditioned) θ6 comes from their well-conditioned sum (θ5 ≈ 0)
        or difference (θ5 ≈ π).
        """
        T = check_transform(T_base_flange, "T_base_flange") if check else np.asarray(T_base_flange, float)
        batch = T.shape[:-2]
        T = T.reshape(-1, 4, 4)
        Q = np.empty((len(T), 2, 2, 2, 6))
        ok = np.empty((len(T), 2, 2, 2), dtype=bool)
        for s in range(0, len(T), _BLOCK):
            self._ik_block(T[s : s + _BLOCK], Q[s : s + _BLOCK], ok[s : s + _BLOCK])
        return Q.reshape(batch + (8, 6)), ok.reshape(batch + (8,))

    def _ik_block(self, T_base_flange: Array, Q: Array, ok: Array) -> None:
        """:meth:`ik_all` for ``(n, 4, 4)`` poses, written into ``Q (n, 2, 2, 2, 6)`` and ``ok (n, 2, 2, 2)``.

        Axes of ``Q``: shoulder, elbow, wrist, joint. :meth:`_ik_one` is the same computation for one pose.
        """
        d6, a1, a2, a3, d1, d4, l2, two_a2, R3, phi, sg1, s4, ca1, ca3, sa3, _ = self._ik_const
        T06 = self._T_0_base @ T_base_flange @ self._T_flange_6
        R = T06[:, :3, :3]
        r = [[R[:, k, j, None, None] for j in range(3)] for k in range(3)]  # r[k][j] = R_kj (n, 1, 1)
        px = T06[:, 0, 3] - d6 * R[:, 0, 2]  # wrist centre
        py = T06[:, 1, 3] - d6 * R[:, 1, 2]
        pz = T06[:, 2, 3] - d6 * R[:, 2, 2]

        th1a = np.arctan2(py, px)
        rxy = np.hypot(px, py)
        th1 = np.stack([th1a, th1a + math.pi], axis=-1)  # (n, 2) [shoulder]
        u = np.stack([rxy, -rxy], axis=-1) - a1
        w = ((d1 - pz) * -sg1)[:, None]  # alpha1 = ∓90°: frame-1 z-coordinate of a point is -s1 * (...)
        c = (u * u + w * w - l2) / two_a2 / R3  # Eq. 3-12 (K, denominator 2*l3) over R3
        reach = np.abs(c) <= 1.0 + 1e-12
        acs = np.arccos(np.clip(c, -1.0, 1.0))
        th3 = np.stack([-phi + acs, -phi - acs], axis=-1)  # (n, 2, 2) [shoulder, elbow]
        c3, s3 = np.cos(th3), np.sin(th3)
        th2 = np.arctan2(w, u)[..., None] - np.arctan2(a3 * s3 + d4 * c3, a2 + a3 * c3 - d4 * s3)

        # wrist: M = Rx(-alpha3) R03^T R06 = Rz(th4) Ry(-s4 th5) Rz(th6); R03 = Rz(t1) Rx(alpha1) Rz(t2 + t3)
        t1 = th1[..., None]
        c1, s1 = np.cos(t1), np.sin(t1)
        s1ca1, c1ca1 = s1 * ca1, c1 * ca1
        c23, s23 = np.cos(th2 + th3), np.sin(th2 + th3)
        x3 = (c1 * c23 - s1ca1 * s23, s1 * c23 + c1ca1 * s23, sg1 * s23)  # columns of R03 in frame 0
        y3 = (-c1 * s23 - s1ca1 * c23, -s1 * s23 + c1ca1 * c23, sg1 * c23)
        z3 = (s1 * sg1, -c1 * sg1, ca1)

        def dot(v: tuple, j: int) -> Array:  # v . (column j of R06) = entry of R03^T R06
            return v[0] * r[0][j] + v[1] * r[1][j] + v[2] * r[2][j]

        m00, m02 = dot(x3, 0), dot(x3, 2)
        ry = [dot(y3, j) for j in range(3)]
        rz = [dot(z3, j) for j in range(3)]
        m10, m12 = ca3 * ry[0] + sa3 * rz[0], ca3 * ry[2] + sa3 * rz[2]
        m20, m21, m22 = (-sa3 * ry[j] + ca3 * rz[j] for j in range(3))
        sb = np.hypot(m02, m12)
        sing = sb < 1e-12
        near_sing = sb < _WRIST_NEAR
        for k, sig in enumerate((1.0, -1.0)):
            a = np.where(sing, 0.0, np.arctan2(sig * m12, sig * m02))
            Q[..., k, 0] = t1
            Q[..., k, 1] = th2
            Q[..., k, 2] = th3
            Q[..., k, 3] = a
            Q[..., k, 4] = -s4 * np.arctan2(sig * sb, m22)
            wrist_sum = np.where(m22 > 0.0, np.arctan2(m10, m00) - a, np.arctan2(m10, -m00) + a)
            Q[..., k, 5] = np.where(near_sing, wrist_sum, np.arctan2(sig * m21, -sig * m20))
        ok[...] = reach[..., None, None]
        Q[...] = wrap_angle(Q - self.params.theta_offset)

    def _ik_shoulders(self, T06: list[list[float]]) -> tuple[float, float, float]:
        """``(θ1, ρ, w)`` of the wrist centre of frame 6 in frame 0 (rows of the 4x4): the first shoulder
        group's θ1 (the second's is θ1 + π, radius −ρ) and the wrist centre's height term ``w``."""
        c = self._ik_const
        d6, d1, sg1 = c.d6, c.d1, c.sg1
        px, py, pz = T06[0][3] - d6 * T06[0][2], T06[1][3] - d6 * T06[1][2], T06[2][3] - d6 * T06[2][2]
        return math.atan2(py, px), math.hypot(px, py), (d1 - pz) * -sg1

    def _ik_one(self, T06: list[list[float]], groups: tuple[int, ...] = (0, 1)) -> list[list[float] | None]:
        """Scalar twin of :meth:`_ik_block` for one pose of frame 6 in frame 0 (rows of the 4x4, pure
        ``math``).

        Same branch order and formulas; ``None`` marks a branch that does not exist. Angles wrapped to
        [-π, π]. Tested equal to :meth:`ik_all`. ``groups``: the shoulder groups to solve (0: branches 0-3,
        1: branches 4-7), their 4 rows each in that order.
        """
        _, a1, a2, a3, _, d4, l2, two_a2, R3, phi, sg1, s4, ca1, ca3, sa3, off = self._ik_const
        o1, o2, o3, o4, o5, o6 = off
        (r00, r01, r02, _), (r10, r11, r12, _), (r20, r21, r22, _) = T06[0], T06[1], T06[2]
        th1a, rxy, w = self._ik_shoulders(T06)
        rem, atan2, cos, sin = math.remainder, math.atan2, math.cos, math.sin
        out: list[list[float] | None] = []
        both = ((th1a, rxy), (th1a + math.pi, -rxy))
        for t1, rho in (both[g] for g in groups):
            u = rho - a1
            c = (u * u + w * w - l2) / two_a2 / R3
            if abs(c) > 1.0 + 1e-12:
                out.extend([None] * 4)
                continue
            acs = math.acos(max(-1.0, min(1.0, c)))
            c1, s1 = cos(t1), sin(t1)
            s1ca1, c1ca1 = s1 * ca1, c1 * ca1
            z0, z1 = s1 * sg1, -c1 * sg1
            rz0 = z0 * r00 + z1 * r10 + ca1 * r20
            rz1 = z0 * r01 + z1 * r11 + ca1 * r21
            rz2 = z0 * r02 + z1 * r12 + ca1 * r22
            atwu = atan2(w, u)
            q1 = rem(t1 - o1, TWO_PI)
            for t3 in (-phi + acs, -phi - acs):
                c3, s3 = cos(t3), sin(t3)
                t2 = atwu - atan2(a3 * s3 + d4 * c3, a2 + a3 * c3 - d4 * s3)
                c23, s23 = cos(t2 + t3), sin(t2 + t3)
                x0, x1, x2 = c1 * c23 - s1ca1 * s23, s1 * c23 + c1ca1 * s23, sg1 * s23
                y0, y1, y2 = -c1 * s23 - s1ca1 * c23, -s1 * s23 + c1ca1 * c23, sg1 * c23
                m00, m02 = x0 * r00 + x1 * r10 + x2 * r20, x0 * r02 + x1 * r12 + x2 * r22
                ry0 = y0 * r00 + y1 * r10 + y2 * r20
                ry1 = y0 * r01 + y1 * r11 + y2 * r21
                ry2 = y0 * r02 + y1 * r12 + y2 * r22
                m10, m12 = ca3 * ry0 + sa3 * rz0, ca3 * ry2 + sa3 * rz2
                m20, m21, m22 = -sa3 * ry0 + ca3 * rz0, -sa3 * ry1 + ca3 * rz1, -sa3 * ry2 + ca3 * rz2
                sb = math.hypot(m02, m12)
                q2, q3 = rem(t2 - o2, TWO_PI), rem(t3 - o3, TWO_PI)
                for sig in (1.0, -1.0):
                    a = 0.0 if sb < 1e-12 else atan2(sig * m12, sig * m02)
                    if sb < _WRIST_NEAR:
                        cc = atan2(m10, m00) - a if m22 > 0.0 else atan2(m10, -m00) + a
                    else:
                        cc = atan2(sig * m21, -sig * m20)
                    out.append(
                        [
                            q1,
                            q2,
                            q3,
                            rem(a - o4, TWO_PI),
                            rem(-s4 * atan2(sig * sb, m22) - o5, TWO_PI),
                            rem(cc - o6, TWO_PI),
                        ]
                    )
        return out

    def ik(
        self,
        T_base_flange: ArrayLike,
        near: ArrayLike | None = None,
        margin: float = 0.0,
        apply_limits: bool = True,
    ) -> Array:
        """The valid branch inside the joint limits closest to ``near`` (Eq. 3-21: least Σ|Δq|; branches
        within 1e-9 rad of the least count as tied and the lowest branch index wins).

        Every joint is unwrapped to the 2π-equivalent nearest ``near``; where that leaves the limits, each
        branch takes its 2π-equivalent inside the limits of least Σ|q − near| (exact, closed form): each joint
        with a controller row of its own (J_i = ±q_k + c_i) independently, and each coupled block (the Fanuc's
        q2, q3 in J2 = q2 + 90°, J3 = −(q2 + q3) − 90°) by enumerating the turns of its controller rows that
        fit their ranges (see :meth:`_select_branch`). On the wrist singularity, θ4 is kept at ``near``'s
        value. ``T_base_flange (..., 4, 4)``, ``near (..., 6)`` (default: the controller's zero).
        Returns ``q (..., 6)`` [rad]; raises :class:`UnreachableError` naming why (``out_of_reach`` or
        ``outside_limits``) and the first failing pose index. With ``apply_limits=False`` the nearest existing
        branch is returned whatever the limits say (to report which joint a plan would push past its limit).
        """
        T = check_transform(T_base_flange, "T_base_flange")
        batch = T.shape[:-2]
        near = self.home if near is None else as_array(near, "near", (6,))
        if not batch and near.shape == (6,):  # one pose: pure-math twins of ik_all and _select_branch
            rows = self._ik_one(self._T06_rows(T))
            return np.array(self._select_one(rows, near.tolist(), margin, apply_limits))
        Q, ok = self.ik_all(T, check=False)
        return self._select_branch(Q, ok, near, margin, batch, apply_limits)

    def _T06_rows(self, T_base_flange: Array) -> list[list[float]]:
        """Rows of ``T_0_6 = T_0_base T_base_flange T_flange_6`` (3 x 4 used) for one pose, as Python
        floats."""
        if self._shifts_06 is None:
            return (self._T_0_base @ T_base_flange @ self._T_flange_6).tolist()
        (ax, ay, az), (bx, by, bz) = self._shifts_06
        rows = T_base_flange.tolist()
        for row, a in zip(rows, (ax, ay, az)):
            row[3] = row[0] * bx + row[1] * by + row[2] * bz + row[3] + a
        return rows

    def _unreachable(self, idx: tuple[int, ...], exists: bool) -> UnreachableError:
        """The error for pose ``idx`` (``()`` for one pose): no branch exists, or none inside the limits."""
        if not exists:
            return UnreachableError(
                f"{self.name}: flange pose {idx} is out of reach (wrist centre beyond the arm)",
                reason="out_of_reach",
                index=idx[0] if idx else None,
            )
        return UnreachableError(
            f"{self.name}: flange pose {idx} is reachable only outside the joint limits",
            reason="outside_limits",
            index=idx[0] if idx else None,
        )

    def _select_branch(
        self,
        Q: Array,
        ok: Array,
        near: Array,
        margin: float,
        batch: tuple[int, ...],
        apply_limits: bool = True,
    ) -> Array:
        """The branch rule of :meth:`ik` on ``Q (..., 8, 6)``, ``ok (..., 8)``; :meth:`_select_one` is its
        one-pose twin (tested equal). Per branch: (1) on the wrist singularity move θ4 to ``near`` and θ6 by
        the compensating amount; (2) unwrap every joint to the 2π-equivalent nearest ``near``; (3) if that
        vector leaves the limits (skipped when ``apply_limits`` is False): move every free joint (a controller
        row of its own, J_i = ±q_k + c_i) to its 2π-equivalent inside its range nearest ``near`` (closed form;
        each free joint independently); for every coupled block (rows R mixing joints K, ``M_RK`` integer and
        unimodular) whose rows are outside, enumerate the whole turns m_r of each row that put it inside its
        range (one or two per row when the range is under 4π), map each combination to joint turns
        ``M_RK^-1 m`` (integer) and keep the one of least Σ_K|q − near| (the first in ``itertools.product``
        order, increasing m, within ``_TIE`` of the least). The blocks and free joints are disjoint and the
        cost is a sum over joints, so the result is the closest equivalent inside the box; (4) return the
        existing branch of least Σ|q − near|, the lowest index among those within ``_TIE`` of the least (so
        rounding never decides).
        """
        nq = np.broadcast_to(near, batch + (6,))[..., None, :]
        # wrist singularity: keep θ4 at near; θ5 = 0 fixes only θ4 + θ6, θ5 = π only θ4 − θ6
        th5 = Q[..., 4] + self.params.theta_offset[4]
        sing = np.abs(np.sin(th5)) < 1e-9
        if np.any(sing):
            sgn = np.where(np.cos(th5) > 0, 1.0, -1.0)
            Q = Q.copy()
            Q[..., 5] = np.where(sing, Q[..., 5] + sgn * (Q[..., 3] - nq[..., 3]), Q[..., 5])
            Q[..., 3] = np.where(sing, nq[..., 3], Q[..., 3])
        # unwrap every joint to the 2π-equivalent nearest `near`; where that leaves the limits, move each free
        # joint and each coupled block to its equivalent inside nearest `near`
        Q = nq + wrap_angle(Q - nq)
        if apply_limits:
            lo, hi = self.limits.lower + margin, self.limits.upper - margin
            J = Q @ self.limits.M.T + self.limits.c
            inside = np.all((J >= lo) & (J <= hi), axis=-1)
            # only branches outside the box that could still win need the fit (moving a joint off its
            # unwrapped value adds to Σ|q - near|, so a branch whose unwrapped vector already costs more than
            # the best inside loses)
            cost0 = np.abs(Q - nq).sum(axis=-1)
            best_in = np.where(ok & inside, cost0, np.inf).min(axis=-1, keepdims=True)
            redo = np.nonzero(ok & ~inside & (cost0 <= best_in + _TIE))
            if len(redo[0]):
                fitted, found = self._fit_batch(Q[redo], np.broadcast_to(nq, Q.shape)[redo], lo, hi)
                Q[redo] = np.where(found[:, None], fitted, Q[redo])
                inside[redo] = found
        else:
            inside = np.ones(ok.shape, dtype=bool)
        good = ok & inside
        cost = np.where(good, np.abs(Q - nq).sum(axis=-1), np.inf)
        best = np.argmax(cost <= cost.min(axis=-1, keepdims=True) + _TIE, axis=-1)
        q = np.take_along_axis(Q, best[..., None, None], axis=-2)[..., 0, :]
        feasible = np.any(good, axis=-1)
        if not np.all(feasible):
            idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(~feasible))[0]) if batch else ()
            okb = np.atleast_2d(ok)[idx] if batch else ok
            raise self._unreachable(idx, bool(np.any(okb)))
        return q

    def _select_one(
        self, rows: list[list[float] | None], near: list[float], margin: float | ArrayLike, apply_limits: bool
    ) -> list[float]:
        """:meth:`_select_branch` for one pose, pure ``math`` (``rows``: the 8 branches, ``None`` = none).

        Same steps (1)-(4); the branches are visited by increasing Σ|q − near| of their unwrapped vector,
        which bounds the candidate's from below, so the search stops at the first branch that cannot win.
        """
        base = self._unwrap_one(rows, near)
        if not base:
            raise self._unreachable((), False)
        if not apply_limits:
            return self._lowest_within_tie(base)
        if isinstance(margin, (int, float)):
            lo = [v + margin for v in self._lower]
            hi = [v - margin for v in self._upper]
        else:
            m = np.broadcast_to(np.asarray(margin, dtype=float), (6,)).tolist()
            lo = [v + mk for v, mk in zip(self._lower, m)]
            hi = [v - mk for v, mk in zip(self._upper, m)]
        found = []
        least = math.inf
        for cost, b, q in sorted(base):
            if cost > least + _TIE:
                break  # this branch and every later one cost more than the least found plus the tie band
            cand = q if self._inside(q, lo, hi) else self._fit(q, near, lo, hi)  # (3)
            if cand is None:
                continue
            if cand is not q:
                cost = sum([abs(cand[k] - near[k]) for k in range(6)])
            found.append((cost, b, cand))
            least = min(least, cost)
        if not found:
            raise self._unreachable((), True)
        return self._lowest_within_tie(found)

    def _unwrap_one(
        self, rows: list[list[float] | None], near: list[float], b0: int = 0
    ) -> list[tuple[float, int, list[float]]]:
        """Steps (1)-(2) of :meth:`_select_one` on ``rows`` (branch indices from ``b0``; ``None`` skipped, the
        rows modified in place): ``[(Σ|q − near|, branch, unwrapped q)]``."""
        n4 = near[3]
        off5 = self._ik_const.offset[4]
        base = []
        for b, q in enumerate(rows, b0):
            if q is None:
                continue
            th5 = q[4] + off5
            if abs(math.sin(th5)) < 1e-9:  # (1)
                q[5] = q[5] + (1.0 if math.cos(th5) > 0 else -1.0) * (q[3] - n4)
                q[3] = n4
            cost = 0.0
            for k in range(6):  # (2), the arithmetic of wrap_angle (which leaves |d| < 3 alone)
                d = q[k] - near[k]
                if not -3.0 < d < 3.0:
                    d -= TWO_PI * math.ceil((d - math.pi) / TWO_PI)
                q[k] = near[k] + d
                cost += abs(d)
            base.append((cost, b, q))
        return base

    def ik_nearest(self, T_base_flange: ArrayLike, near: ArrayLike) -> Array:
        """``ik(T_base_flange, near=near, apply_limits=False)`` for one pose ``(4, 4)``, ``near (6,)``: the
        same value and errors, faster. The shoulder group whose θ1 is nearer ``near`` is solved first; the
        other is solved only if it could still win or tie: each of its branches costs at least its unwrapped
        ``|θ1 − near_1|`` (one term of the non-negative sum Σ|q − near|, same arithmetic).

        A float64 ``(4, 4)`` array and a finite float64 ``(6,)`` go through one compiled call (numba, when
        installed; the same formulas, tested equal to :meth:`ik_nearest_reference`: equal up to the last
        bits of ``math.hypot``, which numba takes from the C library); anything else, and every error, goes
        through :meth:`ik_nearest_reference`."""
        kc = self._ik_kc
        if (
            kc is not None
            and type(T_base_flange) is np.ndarray
            and type(near) is np.ndarray
            and T_base_flange.shape == (4, 4)
            and near.shape == (6,)
            and T_base_flange.dtype == np.float64
            and near.dtype == np.float64
        ):
            fn = _IK_COMPILED if _IK_COMPILED is not None else _ik_fast()
            if fn is not None and math.isfinite(near.sum()):
                out = np.empty(6)
                if fn(T_base_flange, kc, near, np.empty((8, 6)), np.empty(8), out) == 0:
                    return out
        return self.ik_nearest_reference(T_base_flange, near)

    def ik_kernel_args(self) -> tuple[Array, Array, Array] | None:
        """``(constants, branch scratch (8, 6), cost scratch (8,))`` for the compiled :meth:`ik_nearest`
        kernel (for a caller that fuses it into its own compiled call; the scratch arrays are new, the
        caller's own), or ``None`` if this robot has no compiled path."""
        if self._ik_kc is None:
            return None
        return self._ik_kc, np.zeros((8, 6)), np.zeros(8)

    def ik_nearest_reference(self, T_base_flange: ArrayLike, near: ArrayLike) -> Array:
        """:meth:`ik_nearest` in pure Python (``math``): the oracle of its compiled path, and its path for
        errors and other input types."""
        T = check_transform(T_base_flange, "T_base_flange")
        nl = as_array(near, "near", (6,)).tolist()
        if T.shape != (4, 4):
            return self.ik(T, near=near, apply_limits=False)
        T06 = self._T06_rows(T)
        th1a, _, _ = self._ik_shoulders(T06)
        o1, n1 = self._ik_const.offset[0], nl[0]
        d1 = []
        for t1 in (th1a, th1a + math.pi):  # θ1 of each group as _ik_one has it, unwrapped as step (2) does
            d = math.remainder(t1 - o1, TWO_PI) - n1
            if not -3.0 < d < 3.0:
                d -= TWO_PI * math.ceil((d - math.pi) / TWO_PI)
            d1.append(abs(d))
        g = 0 if d1[0] <= d1[1] else 1
        base = self._unwrap_one(self._ik_one(T06, (g,)), nl, 4 * g)
        if not base or d1[1 - g] <= min(c for c, _, _ in base) + _TIE:
            base += self._unwrap_one(self._ik_one(T06, (1 - g,)), nl, 4 * (1 - g))
        if not base:
            raise self._unreachable((), False)
        return np.array(self._lowest_within_tie(base))

    @staticmethod
    def _lowest_within_tie(found: list[tuple[float, int, list[float]]]) -> list[float]:
        """Step (4): of ``(cost, branch, q)``, the lowest branch index with cost within ``_TIE`` of the
        least."""
        least = min(f[0] for f in found)
        return min((b, q) for cost, b, q in found if cost <= least + _TIE)[1]

    def _fit(self, q: list[float], near: list[float], lo: list[float], hi: list[float]) -> list[float] | None:
        """Step (3) for one unwrapped branch ``q`` [rad] outside the controller box ``[lo, hi]``: every free
        joint moved to its 2π-equivalent inside nearest ``near``, each coupled block to its combination of
        controller-row turns inside nearest ``near`` (:meth:`_select_branch`, step 3). The moved vector, or
        ``None`` when none is inside. :meth:`_fit_batch` is its numpy twin.
        """
        c = list(q)
        floor = math.floor
        for k, i, mi, ci in self._free:
            a, b = (lo[i] - ci, hi[i] - ci) if mi > 0 else (ci - hi[i], ci - lo[i])  # the range of q_k
            xk = c[k]
            if a <= xk <= b:
                continue
            n = near[k]
            p = min(max(n, a), b)  # the point of [a, b] nearest near_k
            j = floor((p - xk) / TWO_PI)
            x0, x1 = xk + TWO_PI * j, xk + TWO_PI * (j + 1)  # the equivalents just below and above p
            in0, in1 = a <= x0 <= b, a <= x1 <= b
            if in1 and (not in0 or abs(x1 - n) < abs(x0 - n)):
                c[k] = x1
            elif in0:
                c[k] = x0
            else:
                return None  # a range shorter than 2π between two equivalents
        for rows, K, W in self._blocks:  # rows as (i, c_i, terms over the block's joints 0..|K|-1)
            x = [c[k] for k in K]
            m0s, m1s = [], []  # per row, the controller turns m0..m1 that may bring it inside (a little wide)
            inside, empty = True, False
            for i, ci, terms in rows:
                s = 0.0
                for a, mult in terms:
                    s += mult * x[a]
                s += ci
                if inside and not lo[i] <= s <= hi[i]:
                    inside = False
                m0, m1 = math.ceil((lo[i] - s) / TWO_PI - _EPS_TURN), floor((hi[i] - s) / TWO_PI + _EPS_TURN)
                empty = empty or m1 < m0
                m0s.append(m0)
                m1s.append(m1)
            if inside:
                continue  # the unwrapped joints are each nearest near: nothing inside is closer
            if empty:
                return None  # a row with no turn inside its range
            cands = []
            turns = (m0s,) if m0s == m1s else product(*[range(u, v + 1) for u, v in zip(m0s, m1s)])
            for m in turns:  # the joints turn by W m (integer: W = M_RK^-1 is unimodular)
                y = []
                for xa, w in zip(x, W):
                    t = 0
                    for r, wr in w:
                        t += wr * m[r]
                    y.append(xa + TWO_PI * t)
                for i, ci, terms in rows:  # the exact check (rounding at a limit), as _fit_batch does it
                    s = 0.0
                    for a, mk in terms:
                        s += mk * y[a]
                    s += ci
                    if not lo[i] <= s <= hi[i]:
                        break
                else:
                    cost = 0.0
                    for ya, k in zip(y, K):
                        cost += abs(ya - near[k])
                    cands.append((cost, y))
            if not cands:
                return None
            y = cands[0][1]
            if len(cands) > 1:  # ties: the first in enumeration order within _TIE of the least
                least = min(cost for cost, _ in cands)
                y = next(y for cost, y in cands if cost <= least + _TIE)
            for k, ya in zip(K, y):
                c[k] = ya
        return c

    def _fit_batch(self, Q: Array, N: Array, lo: Array, hi: Array) -> tuple[Array, Array]:
        """:meth:`_fit` for ``Q (m, 6)`` [rad], ``near`` rows ``N (m, 6)``, controller box ``lo, hi (6,)``.

        Returns the moved ``(m, 6)`` and ``found (m,)`` (rows where ``found`` is False are meaningless).
        """
        Q = Q.copy()
        found = np.ones(len(Q), dtype=bool)
        if len(self._free_k):
            K, rows, pos, cc = self._free_k, self._free_row, self._free_pos, self._free_c
            a = np.where(pos, lo[rows] - cc, cc - hi[rows])
            b = np.where(pos, hi[rows] - cc, cc - lo[rows])
            x, n = Q[:, K], N[:, K]
            keep = (x >= a) & (x <= b)
            p = np.minimum(np.maximum(n, a), b)
            j = np.floor((p - x) / TWO_PI)
            x0, x1 = x + TWO_PI * j, x + TWO_PI * (j + 1.0)
            in0, in1 = (x0 >= a) & (x0 <= b), (x1 >= a) & (x1 <= b)
            take1 = in1 & (~in0 | (np.abs(x1 - n) < np.abs(x0 - n)))
            Q[:, K] = np.where(keep, x, np.where(take1, x1, x0))
            found &= np.all(keep | in0 | in1, axis=-1)
        for R, K, MRK, cR, W in self._blocks_np:  # each coupled block as _fit does it
            lo_b, hi_b = lo[R], hi[R]
            x, n = Q[:, K], N[:, K]
            J = x @ MRK.T + cR
            keep = np.all((J >= lo_b) & (J <= hi_b), axis=-1)
            counts = np.floor((hi_b - lo_b) / TWO_PI + 2.0 * _EPS_TURN).astype(int) + 1  # turns per row, most
            if np.any(counts <= 0):
                found &= keep
                continue
            m0 = np.ceil((lo_b - J) / TWO_PI - _EPS_TURN)
            turns = (m0[:, None, :] + _turn_grid(tuple(counts.tolist()))) @ W.T  # (m, G, |K|) joint turns
            cand = x[:, None, :] + TWO_PI * turns
            Jc = cand @ MRK.T + cR
            valid = np.all((Jc >= lo_b) & (Jc <= hi_b), axis=-1)
            cost = np.where(valid, np.abs(cand - n[:, None, :]).sum(axis=-1), np.inf)
            pick = np.argmax(cost <= cost.min(axis=-1, keepdims=True) + _TIE, axis=-1)
            ar = np.arange(len(Q))
            Q[:, K] = np.where(keep[:, None], x, cand[ar, pick])
            found &= keep | valid[ar, pick]
        return Q, found

    def _inside(self, q: list[float], lo: list[float], hi: list[float]) -> bool:
        """Every controller joint ``J = M q + c`` of ``q`` inside ``[lo, hi]`` (``M``'s nonzeros only)."""
        for i, c, terms in self._ctrl_all:
            s = 0.0
            for k, m in terms:
                s += m * q[k]
            s += c
            if not lo[i] <= s <= hi[i]:
                return False
        return True

    # ------------------------------------------------------------------ other models of the same robot
    def pinocchio_model(self) -> pinocchio.Model:
        """The same chain as a pinocchio ``Model`` with revolute-z joints ``joint1..joint6`` and a ``flange``
        frame.

        pinocchio's configuration equals ``q`` (DH joint variables); the constant DH offsets sit in the joint
        placements.
        """
        import pinocchio as pin

        from .transforms import make_T, rot_x, rot_z, trans

        p = self.params
        model = pin.Model()
        model.name = p.name
        parent = 0
        for i in range(6):
            M = rot_x(p.alpha[i])
            T = make_T(M) @ trans(p.a[i]) @ make_T(rot_z(p.theta_offset[i])) @ trans(0, 0, p.d[i])
            if i == 0:
                T = p.T_base_0 @ T
            parent = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(T[:3, :3], T[:3, 3]), f"joint{i + 1}")
            model.addJointFrame(parent)
            model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
            model.addBodyFrame(f"link{i + 1}", parent, pin.SE3.Identity(), -1)
        Tf = p.T_6_flange
        model.addFrame(pin.Frame("flange", parent, pin.SE3(Tf[:3, :3], Tf[:3, 3]), pin.FrameType.OP_FRAME))
        J = self.dh_from_controller
        lo, hi = J(self.limits.lower), J(self.limits.upper)
        model.lowerPositionLimit = np.minimum(lo, hi) - 0.0
        model.upperPositionLimit = np.maximum(lo, hi)
        return model


# ---------------------------------------------------------------------------------------------------------
# compiled twin of SerialRobot.ik_nearest (numba, the constraints/cell_margins.py pattern): same formulas and
# operation order as _T06_rows, _ik_shoulders, _ik_one, _unwrap_one and _lowest_within_tie (tested equal)


def _rem2pi(x):  # noqa: ANN001, ANN202 - numba types it from the call
    """``math.remainder(x, TWO_PI)`` (exact, as fdlibm's remainder: fmod by 2·2π, then at most two exact
    subtractions; numba has no ``math.remainder``)."""
    p = TWO_PI
    neg = x < 0.0
    r = abs(np.fmod(x, p + p))
    if r + r > p:
        r -= p
        if r + r >= p:
            r -= p
    return -r if neg else r


def _ik_nearest_kernel(T, c, near, qs, cost, out):  # noqa: ANN001, ANN202 - numba types it from the call
    """``T (4, 4)`` flange in the base, ``c`` the constants (see ``SerialRobot._ik_kernel_const``), ``near
    (6,)``; scratch ``qs (8, 6)``, ``cost (8,)``; writes ``out (6,)``. Returns 0 (solved), 1 (no branch
    exists) or 2 (``T`` not finite or not rigid: the caller's reference path raises the error)."""
    tol = 1e-6
    a, b, cc_ = T[0, 0], T[0, 1], T[0, 2]
    d, e, f = T[1, 0], T[1, 1], T[1, 2]
    g, h, i = T[2, 0], T[2, 1], T[2, 2]
    if not (math.isfinite(T[0, 3] + T[1, 3] + T[2, 3]) and abs(T[3, 0]) <= tol and abs(T[3, 1]) <= tol
            and abs(T[3, 2]) <= tol and abs(T[3, 3] - 1.0) <= tol):
        return 2
    det = a * (e * i - f * h) - b * (d * i - f * g) + cc_ * (d * h - e * g)
    if not (abs(a * a + d * d + g * g - 1.0) <= tol and abs(b * b + e * e + h * h - 1.0) <= tol
            and abs(cc_ * cc_ + f * f + i * i - 1.0) <= tol and abs(a * b + d * e + g * h) <= tol
            and abs(a * cc_ + d * f + g * i) <= tol and abs(b * cc_ + e * f + h * i) <= tol
            and abs(det - 1.0) <= tol):
        return 2
    ax, ay, az, bx, by, bz = c[0], c[1], c[2], c[3], c[4], c[5]
    d6, a1, a2, a3, d1, d4 = c[6], c[7], c[8], c[9], c[10], c[11]
    l2, two_a2, R3, phi = c[12], c[13], c[14], c[15]
    sg1, s4, ca1, ca3, sa3 = c[16], c[17], c[18], c[19], c[20]
    o1, o2, o3, o4, o5, o6 = c[21], c[22], c[23], c[24], c[25], c[26]
    r00, r01, r02 = T[0, 0], T[0, 1], T[0, 2]
    r10, r11, r12 = T[1, 0], T[1, 1], T[1, 2]
    r20, r21, r22 = T[2, 0], T[2, 1], T[2, 2]
    t03 = r00 * bx + r01 * by + r02 * bz + T[0, 3] + ax
    t13 = r10 * bx + r11 * by + r12 * bz + T[1, 3] + ay
    t23 = r20 * bx + r21 * by + r22 * bz + T[2, 3] + az
    px, py, pz = t03 - d6 * r02, t13 - d6 * r12, t23 - d6 * r22
    th1a, rxy, w = math.atan2(py, px), math.hypot(px, py), (d1 - pz) * -sg1
    pi = math.pi
    n1 = near[0]
    dd0 = 0.0
    dd1 = 0.0
    for gi in range(2):
        t1 = th1a if gi == 0 else th1a + pi
        dd = _rem(t1 - o1) - n1
        if not -3.0 < dd < 3.0:
            dd -= TWO_PI * math.ceil((dd - pi) / TWO_PI)
        if gi == 0:
            dd0 = abs(dd)
        else:
            dd1 = abs(dd)
    first = 0 if dd0 <= dd1 else 1
    other_d = dd1 if first == 0 else dd0
    for bb in range(8):
        cost[bb] = math.inf
    n4 = near[3]
    least = math.inf
    for pas in range(2):
        grp = first if pas == 0 else 1 - first
        if pas == 1 and not (least == math.inf or other_d <= least + 1e-9):
            break
        if grp == 0:
            t1, rho = th1a, rxy
        else:
            t1, rho = th1a + pi, -rxy
        u = rho - a1
        cs = (u * u + w * w - l2) / two_a2 / R3
        if abs(cs) > 1.0 + 1e-12:
            continue
        acs = math.acos(max(-1.0, min(1.0, cs)))
        c1, s1 = math.cos(t1), math.sin(t1)
        s1ca1, c1ca1 = s1 * ca1, c1 * ca1
        z0, z1 = s1 * sg1, -c1 * sg1
        rz0 = z0 * r00 + z1 * r10 + ca1 * r20
        rz1 = z0 * r01 + z1 * r11 + ca1 * r21
        rz2 = z0 * r02 + z1 * r12 + ca1 * r22
        atwu = math.atan2(w, u)
        q1 = _rem(t1 - o1)
        bb = 4 * grp
        for el in range(2):
            t3 = -phi + acs if el == 0 else -phi - acs
            c3, s3 = math.cos(t3), math.sin(t3)
            t2 = atwu - math.atan2(a3 * s3 + d4 * c3, a2 + a3 * c3 - d4 * s3)
            c23, s23 = math.cos(t2 + t3), math.sin(t2 + t3)
            x0, x1, x2 = c1 * c23 - s1ca1 * s23, s1 * c23 + c1ca1 * s23, sg1 * s23
            y0, y1, y2 = -c1 * s23 - s1ca1 * c23, -s1 * s23 + c1ca1 * c23, sg1 * c23
            m00, m02 = x0 * r00 + x1 * r10 + x2 * r20, x0 * r02 + x1 * r12 + x2 * r22
            ry0 = y0 * r00 + y1 * r10 + y2 * r20
            ry1 = y0 * r01 + y1 * r11 + y2 * r21
            ry2 = y0 * r02 + y1 * r12 + y2 * r22
            m10, m12 = ca3 * ry0 + sa3 * rz0, ca3 * ry2 + sa3 * rz2
            m20, m21, m22 = -sa3 * ry0 + ca3 * rz0, -sa3 * ry1 + ca3 * rz1, -sa3 * ry2 + ca3 * rz2
            sb = math.hypot(m02, m12)
            q2, q3 = _rem(t2 - o2), _rem(t3 - o3)
            for wr in range(2):
                sig = 1.0 if wr == 0 else -1.0
                aa = 0.0 if sb < 1e-12 else math.atan2(sig * m12, sig * m02)
                if sb < _WRIST_NEAR:
                    cc = math.atan2(m10, m00) - aa if m22 > 0.0 else math.atan2(m10, -m00) + aa
                else:
                    cc = math.atan2(sig * m21, -sig * m20)
                q = qs[bb]
                q[0] = q1
                q[1] = q2
                q[2] = q3
                q[3] = _rem(aa - o4)
                q[4] = _rem(-s4 * math.atan2(sig * sb, m22) - o5)
                q[5] = _rem(cc - o6)
                th5 = q[4] + o5
                if abs(math.sin(th5)) < 1e-9:
                    q[5] = q[5] + (1.0 if math.cos(th5) > 0 else -1.0) * (q[3] - n4)
                    q[3] = n4
                s = 0.0
                for k in range(6):
                    dk = q[k] - near[k]
                    if not -3.0 < dk < 3.0:
                        dk -= TWO_PI * math.ceil((dk - pi) / TWO_PI)
                    q[k] = near[k] + dk
                    s += abs(dk)
                cost[bb] = s
                if s < least:
                    least = s
                bb += 1
    if least == math.inf:
        return 1
    for bb in range(8):
        if cost[bb] <= least + 1e-9:
            for k in range(6):
                out[k] = qs[bb, k]
            return 0
    return 1


_IK_COMPILED = None
_rem = _rem2pi  # the compiled helper once _ik_compiled ran (the kernel's pure-Python run uses this one)


def _ik_fast():  # noqa: ANN202
    """The compiled :func:`_ik_nearest_kernel` (compiled once per process, cached on disk), or ``None``
    without numba."""
    global _IK_COMPILED
    if _IK_COMPILED is None:
        try:
            import numba
        except ImportError:
            return None
        global _rem
        _rem = numba.njit(cache=True, fastmath=False)(_rem2pi)  # the kernel's calls resolve to it
        _IK_COMPILED = numba.njit(cache=True, fastmath=False)(_ik_nearest_kernel)
    return _IK_COMPILED


def fanuc_m20ia() -> SerialRobot:
    """The Fanuc M-20iA of the cell (thesis Table 3-2, limits Table 4-1)."""
    return SerialRobot(serial_params("fanuc_m20ia"))


def denso_vp6242g() -> SerialRobot:
    """The Denso VP6242G of the bowl simulation (thesis Table 3-1)."""
    return SerialRobot(serial_params("denso_vp6242g"))
