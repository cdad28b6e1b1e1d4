"""Wrist-partitioned 6R serial robots in modified (Craig) DH form: FK, Jacobian, closed-form IK.

``q`` is always the vector of DH joint variables (the θ_i of the thesis's DH tables, before the table's
constant offsets are added) in [rad]. The robot controller's convention is reached only through
:meth:`SerialRobot.controller_from_dh` / :meth:`SerialRobot.dh_from_controller`; joint limits live there.

IK branches (``ik_all``): index ``b = 4*shoulder + 2*elbow + wrist`` with each bit one of the two solutions
(shoulder: θ1 = atan2(py, px) or +π; elbow: ± in Eq. 3-12; wrist: the sign of sin θ5).
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidInputError, UnreachableError
from .params import JointBox, SerialParams, serial_params
from .transforms import as_array, check_transform, inv_T

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

Array = np.ndarray
TWO_PI = 2.0 * np.pi
_SHIFTS = np.concatenate([np.zeros((1, 6)), np.kron(np.eye(6), [[1.0], [-1.0]]) * TWO_PI])  # (13, 6)

__all__ = ["SerialRobot", "fanuc_m20ia", "denso_vp6242g", "wrap_angle"]


def wrap_angle(x: ArrayLike) -> Array:
    """Wrap angles to (-π, π] [rad]."""
    x = np.asarray(x, dtype=float)
    return x - TWO_PI * np.ceil((x - np.pi) / TWO_PI)


def _dh_links(p: SerialParams, q: Array) -> Array:
    """Link transforms ``(..., 6, 4, 4)``: T_{i-1,i}(q_i), modified DH."""
    th = q + p.theta_offset
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(p.alpha), np.sin(p.alpha)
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


class SerialRobot:
    """A 6R wrist-partitioned arm (both machines of the thesis), built from one :class:`SerialParams`."""

    def __init__(self, params: SerialParams):
        p = params
        if not (abs(p.a[4]) < 1e-12 and abs(p.a[5]) < 1e-12 and abs(p.d[4]) < 1e-12
                and abs(p.d[1]) < 1e-12 and abs(p.d[2]) < 1e-12):
            raise InvalidInputError(f"{p.name}: closed-form IK needs a4 = a5 = d2 = d3 = d5 = 0 (a spherical wrist)")
        s4 = math.sin(p.alpha[4])
        if not (abs(abs(s4) - 1.0) < 1e-12 and abs(p.alpha[5] + p.alpha[4]) < 1e-12 and abs(math.cos(p.alpha[1])) < 1e-12
                and abs(math.sin(p.alpha[2])) < 1e-12 and abs(math.sin(p.alpha[0])) < 1e-12):
            raise InvalidInputError(f"{p.name}: closed-form IK needs alpha = (0, ±90°, 0, *, ±90°, ∓90°)")
        self.params = p
        self.name = p.name
        self._T_0_base = inv_T(p.T_base_0)
        self._T_flange_6 = inv_T(p.T_6_flange)
        self._s4 = s4
        self._s1 = math.sin(p.alpha[1])

    # ------------------------------------------------------------------ conventions and limits
    @property
    def limits(self) -> JointBox:
        """Joint limits (controller convention) and the linear map to it."""
        return self.params.limits

    def controller_from_dh(self, q: ArrayLike) -> Array:
        """Controller joints ``J (..., 6)`` [rad] from DH joint variables ``q (..., 6)`` [rad]: J = M q + c."""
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
        """``(n, 6)`` DH joint vectors drawn uniformly inside the controller box (shrunk by ``margin`` [rad])."""
        lo, hi = self.limits.lower + margin, self.limits.upper - margin
        return self.dh_from_controller(rng.uniform(lo, hi, size=(n, 6)))

    # ------------------------------------------------------------------ forward kinematics
    def _check_q(self, q: ArrayLike) -> Array:
        return as_array(q, "q", (6,))

    def frames(self, q: ArrayLike) -> Array:
        """Poses of DH frames 1..6 and the flange in the robot base, ``(..., 7, 4, 4)`` [m]."""
        q = self._check_q(q)
        L = _dh_links(self.params, q)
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
        L = _dh_links(self.params, q)
        T = self.params.T_base_0 @ L[..., 0, :, :]
        for i in range(1, 6):
            T = T @ L[..., i, :, :]
        return T @ self.params.T_6_flange

    def jacobian(self, q: ArrayLike) -> Array:
        """Geometric Jacobian ``(..., 6, 6)`` at the flange, base-aligned, rows ``[v; ω]``."""
        F = self.frames(q)
        z = F[..., :6, :3, 2]
        p = F[..., :6, :3, 3]
        pf = F[..., 6, :3, 3]
        Jv = np.cross(z, pf[..., None, :] - p)
        return np.concatenate([np.swapaxes(Jv, -1, -2), np.swapaxes(z, -1, -2)], axis=-2)

    def wrist_center(self, q: ArrayLike) -> Array:
        """Wrist centre (origin of frames 4 and 5) in the robot base ``(..., 3)`` [m]."""
        return self.frames(q)[..., 3, :3, 3]

    # ------------------------------------------------------------------ inverse kinematics
    def ik_all(self, T_base_flange: ArrayLike, check: bool = True) -> tuple[Array, Array]:
        """All 8 closed-form branches (Eq. 3-11..3-20, errata fixed) for flange poses ``(..., 4, 4)``.

        Returns ``Q (..., 8, 6)`` DH joint variables wrapped to (-π, π] [rad] and ``ok (..., 8)``: the branch
        exists (the wrist centre is reachable). Limits are not applied here (see :meth:`ik`). On the wrist
        singularity (sin θ5 = 0) θ4 is set to 0 and θ6 takes the whole rotation.
        """
        T = check_transform(T_base_flange, "T_base_flange") if check else np.asarray(T_base_flange, float)
        p = self.params
        T06 = self._T_0_base @ T @ self._T_flange_6
        R = T06[..., :3, :3]
        pw = T06[..., :3, 3] - p.d[5] * R[..., :, 2]
        px, py, pz = pw[..., 0], pw[..., 1], pw[..., 2]
        batch = px.shape

        a1, a2, a3, d1, d4 = p.a[1], p.a[2], p.a[3], p.d[0], p.d[3]
        sgn1 = self._s1  # alpha1 = ∓90°: frame-1 z-coordinate of a point is -s1 * (...)
        th1a = np.arctan2(py, px)
        rxy = np.hypot(px, py)
        th1 = np.stack([th1a, th1a + np.pi], axis=-1)  # (..., 2)
        rho = np.stack([rxy, -rxy], axis=-1)
        u = rho - a1
        w = np.broadcast_to(((d1 - pz) * -sgn1)[..., None], u.shape)
        R3 = math.hypot(a3, d4)
        phi = math.atan2(d4, a3)
        K = (u * u + w * w - a2 * a2 - a3 * a3 - d4 * d4) / (2.0 * a2)   # Eq. 3-12, denominator 2*l3
        c = K / R3
        reach = np.abs(c) <= 1.0 + 1e-12
        acs = np.arccos(np.clip(c, -1.0, 1.0))
        th3 = np.stack([-phi + acs, -phi - acs], axis=-1)  # (..., 2, 2) [shoulder, elbow]
        c3, s3 = np.cos(th3), np.sin(th3)
        vx = a2 + a3 * c3 - d4 * s3
        vy = a3 * s3 + d4 * c3
        th2 = np.arctan2(w, u)[..., None] - np.arctan2(vy, vx)

        # wrist: M = Rx(-alpha3) R03^T R06 = Rz(th4) Ry(-s4 th5) Rz(th6)
        t1 = th1[..., :, None]
        c1, s1 = np.cos(t1), np.sin(t1)
        c23, s23 = np.cos(th2 + th3), np.sin(th2 + th3)
        # R03 = Rz(t1) Rx(alpha1) Rz(t2 + t3) with alpha2 = 0; columns x3, y3, z3 in frame 0
        ca1 = math.cos(p.alpha[1])
        x3 = np.stack([c1 * c23 - s1 * ca1 * s23, s1 * c23 + c1 * ca1 * s23, sgn1 * s23 * np.ones_like(c1)], -1)
        y3 = np.stack([-c1 * s23 - s1 * ca1 * c23, -s1 * s23 + c1 * ca1 * c23, sgn1 * c23 * np.ones_like(c1)], -1)
        z3 = np.stack([s1 * sgn1 * np.ones_like(c23), -c1 * sgn1 * np.ones_like(c23), ca1 * np.ones_like(c23)], -1)
        R03 = np.stack([x3, y3, z3], axis=-1)  # (..., 2, 2, 3, 3)
        R36 = np.swapaxes(R03, -1, -2) @ R[..., None, None, :, :]
        ca3, sa3 = math.cos(p.alpha[3]), math.sin(p.alpha[3])
        # Rx(-alpha3) @ R36
        M0 = R36[..., 0, :]
        M1 = ca3 * R36[..., 1, :] + sa3 * R36[..., 2, :]
        M2 = -sa3 * R36[..., 1, :] + ca3 * R36[..., 2, :]
        sb = np.hypot(M0[..., 2], M1[..., 2])
        cb = M2[..., 2]
        sing = sb < 1e-12
        Q = np.empty(batch + (2, 2, 2, 6))
        ok = np.empty(batch + (2, 2, 2), dtype=bool)
        for k, sig in enumerate((1.0, -1.0)):
            b = np.arctan2(sig * sb, cb)
            a = np.where(sing, 0.0, np.arctan2(sig * M1[..., 2], sig * M0[..., 2]))
            cc = np.where(sing, np.arctan2(M1[..., 0], M0[..., 0]) - a, np.arctan2(sig * M2[..., 1], -sig * M2[..., 0]))
            Q[..., k, 0] = th1[..., :, None]
            Q[..., k, 1] = th2
            Q[..., k, 2] = th3
            Q[..., k, 3] = a
            Q[..., k, 4] = -self._s4 * b
            Q[..., k, 5] = cc
            ok[..., k] = reach[..., None]
        Q = wrap_angle(Q - p.theta_offset).reshape(batch + (8, 6))
        return Q, ok.reshape(batch + (8,))

    def _ik_one(self, T06: Array) -> list[tuple[float, ...] | None]:
        """Scalar twin of :meth:`ik_all` for one pose of frame 6 in frame 0 (pure ``math``, for latency).

        Same branch order and formulas; ``None`` marks a branch that does not exist. Tested equal to
        :meth:`ik_all`.
        """
        p = self.params
        R = T06[:3, :3].tolist()
        d6 = float(p.d[5])
        px = float(T06[0, 3]) - d6 * R[0][2]
        py = float(T06[1, 3]) - d6 * R[1][2]
        pz = float(T06[2, 3]) - d6 * R[2][2]
        a1, a2, a3, d1, d4 = (float(v) for v in (p.a[1], p.a[2], p.a[3], p.d[0], p.d[3]))
        sg1, s4 = self._s1, self._s4
        ca1, ca3, sa3 = math.cos(p.alpha[1]), math.cos(p.alpha[3]), math.sin(p.alpha[3])
        off = p.theta_offset.tolist()
        R3, phi = math.hypot(a3, d4), math.atan2(d4, a3)
        th1a, rxy = math.atan2(py, px), math.hypot(px, py)
        w = (d1 - pz) * -sg1
        out: list[tuple[float, ...] | None] = []
        for t1, rho in ((th1a, rxy), (th1a + math.pi, -rxy)):
            u = rho - a1
            c = (u * u + w * w - a2 * a2 - a3 * a3 - d4 * d4) / (2.0 * a2) / R3
            if abs(c) > 1.0 + 1e-12:
                out.extend([None] * 4)
                continue
            acs = math.acos(max(-1.0, min(1.0, c)))
            c1, s1 = math.cos(t1), math.sin(t1)
            for t3 in (-phi + acs, -phi - acs):
                c3, s3 = math.cos(t3), math.sin(t3)
                t2 = math.atan2(w, u) - math.atan2(a3 * s3 + d4 * c3, a2 + a3 * c3 - d4 * s3)
                c23, s23 = math.cos(t2 + t3), math.sin(t2 + t3)
                x3 = (c1 * c23 - s1 * ca1 * s23, s1 * c23 + c1 * ca1 * s23, sg1 * s23)
                y3 = (-c1 * s23 - s1 * ca1 * c23, -s1 * s23 + c1 * ca1 * c23, sg1 * c23)
                z3 = (s1 * sg1, -c1 * sg1, ca1)
                # R36 = R03^T R; then Rx(-alpha3) @ R36
                r0, r1, r2 = R
                m0 = [x3[0] * r0[j] + x3[1] * r1[j] + x3[2] * r2[j] for j in (0, 1, 2)]
                ry = [y3[0] * r0[j] + y3[1] * r1[j] + y3[2] * r2[j] for j in (0, 1, 2)]
                rz = [z3[0] * r0[j] + z3[1] * r1[j] + z3[2] * r2[j] for j in (0, 1, 2)]
                m1 = [ca3 * ry[j] + sa3 * rz[j] for j in (0, 1, 2)]
                m2 = [-sa3 * ry[j] + ca3 * rz[j] for j in (0, 1, 2)]
                sb, cb = math.hypot(m0[2], m1[2]), m2[2]
                for sig in (1.0, -1.0):
                    b = math.atan2(sig * sb, cb)
                    if sb < 1e-12:
                        a, cc = 0.0, math.atan2(m1[0], m0[0])
                    else:
                        a = math.atan2(sig * m1[2], sig * m0[2])
                        cc = math.atan2(sig * m2[1], -sig * m2[0])
                    th = (t1, t2, t3, a, -s4 * b, cc)
                    out.append(tuple(math.remainder(th[i] - off[i], 2.0 * math.pi) for i in range(6)))
        return out

    def ik(self, T_base_flange: ArrayLike, near: ArrayLike | None = None, margin: float = 0.0,
           apply_limits: bool = True) -> Array:
        """The valid branch inside the joint limits closest to ``near`` (Eq. 3-21: least Σ|Δq|).

        Joints whose range exceeds 2π are unwrapped to the equivalent angle nearest ``near``. On the wrist
        singularity, θ4 is kept at ``near``'s value. ``T_base_flange (..., 4, 4)``, ``near (..., 6)`` (default:
        the controller's zero). Returns ``q (..., 6)`` [rad]; raises :class:`UnreachableError` naming why
        (``out_of_reach`` or ``outside_limits``) and the first failing pose index. With
        ``apply_limits=False`` the nearest existing branch is returned whatever the limits say (to report
        which joint a plan would push past its limit).
        """
        T = check_transform(T_base_flange, "T_base_flange")
        batch = T.shape[:-2]
        near = self.home if near is None else as_array(near, "near", (6,))
        if not batch and near.shape == (6,):
            rows = self._ik_one(self._T_0_base @ T @ self._T_flange_6)
            ok = np.array([r is not None for r in rows])
            Q = np.array([r if r is not None else (0.0,) * 6 for r in rows])
        else:
            Q, ok = self.ik_all(T, check=False)
        return self._select_branch(Q, ok, near, margin, batch, apply_limits)

    def _select_branch(self, Q: Array, ok: Array, near: Array, margin: float, batch: tuple[int, ...],
                       apply_limits: bool = True) -> Array:
        nq = np.broadcast_to(near, batch + (6,))[..., None, :]
        # wrist singularity: keep θ4 at near; θ5 = 0 fixes only θ4 + θ6, θ5 = π only θ4 − θ6
        th5 = Q[..., 4] + self.params.theta_offset[4]
        sing = np.abs(np.sin(th5)) < 1e-9
        if np.any(sing):
            sgn = np.where(np.cos(th5) > 0, 1.0, -1.0)
            Q = Q.copy()
            Q[..., 5] = np.where(sing, Q[..., 5] + sgn * (Q[..., 3] - nq[..., 3]), Q[..., 5])
            Q[..., 3] = np.where(sing, nq[..., 3], Q[..., 3])
        # unwrap every joint to the 2π-equivalent nearest `near`; where that leaves the limits, try the
        # other equivalent of one joint (candidates: the unwrapped vector and its 12 single-joint shifts)
        Q = nq + wrap_angle(Q - nq)
        cand = Q[..., None, :] + _SHIFTS
        Jc = self.controller_from_dh(cand)
        lo, hi = self.limits.lower + margin, self.limits.upper - margin
        ins = np.all((Jc >= lo) & (Jc <= hi), axis=-1)
        if not apply_limits:
            ins[..., 0] = True
        first = np.argmax(ins, axis=-1)
        inside = np.any(ins, axis=-1)
        Q = np.take_along_axis(cand, first[..., None, None], axis=-2)[..., 0, :]
        good = ok & inside
        cost = np.where(good, np.abs(Q - nq).sum(axis=-1), np.inf)
        best = np.argmin(cost, axis=-1)
        q = np.take_along_axis(Q, best[..., None, None], axis=-2)[..., 0, :]
        feasible = np.any(good, axis=-1)
        if not np.all(feasible):
            idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(~feasible))[0]) if batch else ()
            okb = np.atleast_2d(ok)[idx] if batch else ok
            if not np.any(okb):
                raise UnreachableError(f"{self.name}: flange pose {idx} is out of reach (wrist centre beyond the arm)",
                                       reason="out_of_reach", index=idx[0] if idx else None)
            raise UnreachableError(f"{self.name}: flange pose {idx} is reachable only outside the joint limits",
                                   reason="outside_limits", index=idx[0] if idx else None)
        return q

    # ------------------------------------------------------------------ other models of the same robot
    def pinocchio_model(self) -> "pinocchio.Model":
        """The same chain as a pinocchio ``Model`` with revolute-z joints ``joint1..joint6`` and a ``flange`` frame.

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


def fanuc_m20ia() -> SerialRobot:
    """The Fanuc M-20iA of the cell (thesis Table 3-2, limits Table 4-1)."""
    return SerialRobot(serial_params("fanuc_m20ia"))


def denso_vp6242g() -> SerialRobot:
    """The Denso VP6242G of the bowl simulation (thesis Table 3-1)."""
    return SerialRobot(serial_params("denso_vp6242g"))
