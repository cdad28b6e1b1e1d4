"""The compensation pose (thesis §6.6, Eq. 6-40 … 6-48) and the platform pose estimate it uses.

Eq. 6-45/6-46 (a constant relation between the two tool frames): the serial robot's desired pose is its
previous pose carried along by the platform's motion::

    T_b_cs(k) = T_b_po(k) · T_b_p(k-1)^-1 · T_b_s(k-1)

Eq. 6-47/6-48 (a pre-planned relation whose change ``dT = psi(k-1)^-1 psi(k)`` is known): the thesis prints
``T_b_po dT T_b_p^-1 T_b_s dT``; with ``psi = T_b_p^-1 T_b_s`` the relation ``T_b_cs = T_b_po psi(k)`` holds
only for ``T_b_po T_b_p^-1 T_b_s dT`` (the first ``dT`` would act in the world frame), which is what
:func:`compensation_planned` computes (erratum, tested against the relation).

In the corrector the reference ``T_b_p, T_b_s`` is the *plan's* sample (platform at its planned pose, the
roller on its planned pose), so the correction of the serial path is exactly the platform's deviation from
its plan; the mandrel frame (platform top · spindle · chuck) stands in for F_t^P so that the spindle
encoder is honoured too. The platform pose itself comes from :class:`PlatformPoseEstimator`: the
commanded pose (feed-forward, it is known exactly and has no latency) corrected by a low-pass
"bias" fitted to the photogrammetry frames (29 Hz, one frame late, noisy, dropouts): the sensor closes the
loop on what the platform really did, the command supplies the timing.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from kinematics.errors import InvalidInputError
from kinematics.transforms import T_from_pose, inv_T

from .policy import PlanData
from .scalar import rot_exp_into

if TYPE_CHECKING:
    from kinematics.cell import Cell

Array = np.ndarray

__all__ = [
    "PLATFORM_MODEL_ERROR_GRADIENT",
    "SERIAL_MODEL_ERROR_GRADIENT",
    "CompensationPose",
    "PlatformPoseEstimator",
    "ToolFrameEstimator",
    "compensation_constant",
    "compensation_planned",
]


# ---------------------------------------------------------------------------------------------------------
# The flange target of one cycle in one compiled call (numba; the constraints/cell_margins.py pattern). Each
# entry of a 4x4 or 3x3 product is one chain of fused multiply-adds in k order, which is what numpy's BLAS
# computes for these products on an FMA machine (checked bitwise in tests/test_online_compensation.py); the
# rest is the Python methods' IEEE arithmetic in their order, so the result is the Python path's.

_fma = None  # llvm.fma.f64 as a numba intrinsic, set by _flange_fast
_mm = None  # the compiled _matmul_fma, set by _flange_fast
_pose_err = None  # the compiled _pose_error_kernel, set by _flange_fast
_slot = None  # the compiled _history_slot_kernel, set by _flange_fast
_bias = None  # the compiled _apply_bias_kernel, set by _flange_fast


def _matmul_fma(P, Q, R, n):  # noqa: ANN001, ANN202 - numba types it from the call
    """``R[:n, :n] = P[:n, :n] @ Q[:n, :n]`` (``R`` aliases neither), each entry ``fma`` in k order."""
    for i in range(n):
        for j in range(n):
            s = P[i, 0] * Q[0, j]
            for k in range(1, n):
                s = _fma(P[i, k], Q[k, j], s)
            R[i, j] = s


def _flange_kernel(Tm, pb, prot, Rp, T_rw, RzT, psi, psi_rf, T_rfl, sb, smode, Rs,  # noqa: ANN001, ANN202
                   T_plan, W, A, X, out, corr):  # noqa: ANN001
    """``out (4, 4)`` = ``CompensationPose.flange_target(k, T_world_top, phi, serial)`` with ``T_world_top`` =
    the platform estimator's ``apply_bias(Tm)`` (bias ``pb (6,)``, its rotation ``Rp (3, 3)`` applied if
    ``prot``), the serial estimator's bias ``sb``, ``Rs`` (``smode`` 0: none, 1: translation, 2: with the
    rotation); ``corr (6,)`` = ``pose_error(T_plan, out)``. ``W, A, X (4, 4)``: scratch."""
    _bias(Tm, pb, prot, Rp, W)
    _mm(T_rw, W, A, 4)
    _mm(A, RzT, X, 4)
    if smode == 0:
        _mm(X, psi_rf, out, 4)
    else:
        _mm(X, psi, A, 4)
        if smode == 1:
            for i in range(4):
                for j in range(4):
                    W[i, j] = A[i, j]
        else:
            _mm(Rs.T, A, W, 3)
            W[3, 0] = 0.0
            W[3, 1] = 0.0
            W[3, 2] = 0.0
            W[3, 3] = 1.0
        for i in range(3):
            W[i, 3] = A[i, 3] - sb[i]
        _mm(W, T_rfl, out, 4)
    _pose_err(out, T_plan, X, corr)
    return 0


def _apply_bias_kernel(Tm, pb, prot, Rp, W):  # noqa: ANN001, ANN202
    """``W (4, 4)`` = ``ToolFrameEstimator.apply_bias(Tm)``: the bias rotation ``Rp (3, 3)`` applied if
    ``prot`` (else not), the translation ``pb[:3]`` added."""
    if prot == 0:
        for i in range(4):
            for j in range(4):
                W[i, j] = Tm[i, j]
    else:
        _mm(Rp, Tm, W, 3)
        W[3, 0] = 0.0
        W[3, 1] = 0.0
        W[3, 2] = 0.0
        W[3, 3] = 1.0
    for i in range(3):
        W[i, 3] = Tm[i, 3] + pb[i]
    return 0


def _history_slot_kernel(hk, j):  # noqa: ANN001, ANN202
    """The history slot of cycle ``j`` in the ring ``hk`` (its cycles): ``ToolFrameEstimator.model``'s
    lookup (the nearest cycle <= ``j``, else the oldest held)."""
    H = hk.shape[0]
    i = j % H
    if hk[i] != j:
        best, bi, oldest, oi = -(10**18), -1, 10**18, 0
        for ii in range(H):
            v = hk[ii]
            if v <= j and v > best:
                best, bi = v, ii
            if -(10**9) < v < oldest:
                oldest, oi = v, ii
        i = bi if bi >= 0 else oi
    return i


def _pose_error_kernel(out, T_plan, X, corr):  # noqa: ANN001, ANN202
    """``corr (6,)`` = ``pose_error(T_plan, out)`` of two 4x4 poses: the translation difference and the
    rotation vector of ``R_out R_plan^T`` (``X (4, 4)`` scratch)."""
    for i in range(3):
        corr[i] = out[i, 3] - T_plan[i, 3]
    _mm(out, T_plan.T, X, 3)
    v0, v1, v2 = X[2, 1] - X[1, 2], X[0, 2] - X[2, 0], X[1, 0] - X[0, 1]
    s = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = max(-1.0, min(1.0, 0.5 * (X[0, 0] + X[1, 1] + X[2, 2] - 1.0)))
    th = math.atan2(s, c)
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    corr[3] = f * v0
    corr[4] = f * v1
    corr[5] = f * v2
    return 0


_FLANGE_COMPILED = None


def _flange_fast():  # noqa: ANN202
    """The compiled :func:`_flange_kernel` (once per process, cached on disk), or ``None`` without numba."""
    global _FLANGE_COMPILED, _fma, _mm, _pose_err, _slot, _bias
    if _FLANGE_COMPILED is None:
        try:
            import numba
            from llvmlite import ir
            from numba import types
            from numba.core import cgutils
            from numba.extending import intrinsic
        except ImportError:
            return None

        @intrinsic
        def fma(typingctx, a, b, c):  # noqa: ANN001, ANN202, ARG001 - numba's intrinsic signature
            sig = types.float64(types.float64, types.float64, types.float64)

            def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
                d = ir.DoubleType()
                fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d, [d, d, d]),
                                                    "llvm.fma.f64")
                return builder.call(fn, args)

            return sig, codegen

        _fma = fma
        _mm = numba.njit(cache=True, fastmath=False)(_matmul_fma)
        _pose_err = numba.njit(cache=True, fastmath=False)(_pose_error_kernel)
        _slot = numba.njit(cache=True, fastmath=False)(_history_slot_kernel)
        _bias = numba.njit(cache=True, fastmath=False)(_apply_bias_kernel)
        _FLANGE_COMPILED = numba.njit(cache=True, fastmath=False)(_flange_kernel)
    return _FLANGE_COMPILED


# The frame filter's state in ToolFrameEstimator._F: the bias variance (6), the cycle, position (3) and
# rotation (9) of the last update, the last stamp, the counters accepted / rejected / re-acquired, the
# number of pending rejected frames, then those (oldest first, 12 each: innovation, frame variance).
F_PD, F_KUPD, F_PUPD, F_RUPD, F_STAMP, F_ACC, F_REJ, F_REACQ, F_NPEND, F_PENDING = (
    0, 6, 7, 10, 19, 20, 21, 22, 23, 24)
# ToolFrameEstimator._cfg: Q (6), G (6), R0 (6), lever, gate, reacquire, dt, delay
G_Q, G_G, G_R0, G_LEVER, G_GATE, G_NRE, G_DT, G_DELAY = 0, 6, 12, 18, 19, 20, 21, 22
G_N = 23
"""ToolFrameEstimator._S = [_cfg (G_N); _F]: the estimator's one array of the compiled feed."""
# PlatformPoseEstimator._P: T_robot_world (16), R * R of its rotation (9), the serial frame in the base (16)
P_T, P_RR, P_TS, P_N = 0, 16, 25, 41


def _feed_kernel(Tin, stamp, k_now, cov, mode, E, S, hist, hk, P):  # noqa: ANN001, ANN202, C901, PLR0912, PLR0915
    """``ToolFrameEstimator.feed_reference`` (``mode & 2`` 0) or
    ``PlatformPoseEstimator.feed_serial_reference`` (``mode & 2``: the frame is ``Tpre @ Tin`` into ``Ts``,
    the covariance's diagonal rotated with ``RR``, all three in ``P`` at ``P_T, P_RR, P_TS``) in one compiled
    call, on the estimator's arrays ``E`` (bias), ``S`` (``cfg``, then ``F`` the filter state), ``hist, hk``;
    ``cov`` is used if ``mode & 1``. The same IEEE operations in the same order. Returns 1 if the frame was
    used, else 0."""
    cfg = S[:G_N]
    F = S[G_N:]
    has_cov = mode & 1
    pre = mode & 2
    if not math.isfinite(stamp) or stamp <= F[F_STAMP]:
        F[F_REJ] += 1.0
        return 0
    k = round(stamp / cfg[G_DT])
    H = hk.shape[0]
    delay = int(cfg[G_DELAY])
    if k > k_now or k_now - k >= H - delay - 1:
        F[F_REJ] += 1.0
        return 0
    if pre:
        Ts = P[P_TS:P_TS + 16].reshape((4, 4))
        _mm(P[P_T:P_T + 16].reshape((4, 4)), Tin, Ts, 4)
        T = Ts
    else:
        T = Tin
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for j in range(4):
        s0 += T[0, j]
        s1 += T[1, j]
        s2 += T[2, j]
    if not math.isfinite(s0 + s1 + s2):
        F[F_REJ] += 1.0
        return 0
    Tm = hist[_slot(hk, k - delay)]
    # the innovation's pose error (compensation._pose_error_lists, Rd = R_meas R_model^T)
    Rd = np.empty((3, 3))
    _mm(T, Tm.T, Rd, 3)
    r00, r01, r02 = Rd[0, 0], Rd[0, 1], Rd[0, 2]
    r10, r11, r12 = Rd[1, 0], Rd[1, 1], Rd[1, 2]
    r20, r21, r22 = Rd[2, 0], Rd[2, 1], Rd[2, 2]
    v0, v1, v2 = r21 - r12, r02 - r20, r10 - r01
    sn = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    cs = 0.5 * (r00 + r11 + r22 - 1.0)
    ang = math.atan2(sn, max(-1.0, min(1.0, cs)))
    f = 0.5 if ang < 1e-9 else ang / (2.0 * math.sin(ang))
    e = np.empty(6)
    e[0], e[1], e[2] = T[0, 3] - Tm[0, 3], T[1, 3] - Tm[1, 3], T[2, 3] - Tm[2, 3]
    e[3], e[4], e[5] = f * v0, f * v1, f * v2
    R = np.empty(6)
    for i in range(6):
        R[i] = cfg[G_R0 + i]
    if has_cov:
        c = np.empty(6)
        if pre:
            RR = P[P_RR:P_RR + 9].reshape((3, 3))
            for b in range(2):
                for i in range(3):
                    s = RR[i, 0] * cov[3 * b, 3 * b]
                    for j in range(1, 3):
                        s += RR[i, j] * cov[3 * b + j, 3 * b + j]
                    c[3 * b + i] = s
        else:
            for i in range(6):
                c[i] = cov[i, i]
        sc = 0.0
        for i in range(6):
            sc += c[i]
        if math.isfinite(sc):
            for i in range(6):
                R[i] = c[i] if c[i] > R[i] else R[i]
    # predict: the bias wanders with time and with the tool's travel since the last update
    steps = max(k - int(F[F_KUPD]), 0)
    dpx, dpy, dpz = Tm[0, 3] - F[F_PUPD], Tm[1, 3] - F[F_PUPD + 1], Tm[2, 3] - F[F_PUPD + 2]
    tr = Tm[0, 0] * F[F_RUPD]
    for a in range(3):
        for b in range(3):
            if a or b:
                tr += Tm[a, b] * F[F_RUPD + 3 * a + b]
    ang = math.acos(max(-1.0, min(1.0, 0.5 * (tr - 1.0))))
    travel = math.sqrt(dpx * dpx + dpy * dpy + dpz * dpz) + cfg[G_LEVER] * ang
    t2 = travel * travel
    Pd = np.empty(6)
    nu = np.empty(6)
    S = np.empty(6)
    d2 = 0.0
    for i in range(6):
        Pd[i] = F[F_PD + i] + cfg[G_Q + i] * steps + cfg[G_G + i] * t2
        nu[i] = e[i] - E[6 + i]
        S[i] = Pd[i] + R[i]
        d2 += nu[i] * nu[i] / S[i]
    F[F_STAMP] = stamp
    F[F_KUPD] = max(int(F[F_KUPD]), k)
    for i in range(3):
        F[F_PUPD + i] = Tm[i, 3]
        for j in range(3):
            F[F_RUPD + 3 * i + j] = Tm[i, j]
    if d2 <= cfg[G_GATE]:
        for i in range(6):
            g = Pd[i] / S[i]
            E[6 + i] = E[6 + i] + g * nu[i]
            F[F_PD + i] = (1.0 - g) * Pd[i]
        F[F_NPEND] = 0.0
        F[F_ACC] += 1.0
        return 1
    for i in range(6):
        F[F_PD + i] = Pd[i]
    F[F_REJ] += 1.0
    # re-acquire when consecutive rejected frames agree with each other
    n = int(cfg[G_NRE])
    m = int(F[F_NPEND])
    if m == n:
        for j in range(12 * (n - 1)):
            F[F_PENDING + j] = F[F_PENDING + 12 + j]
        m = n - 1
    for i in range(6):
        F[F_PENDING + 12 * m + i] = e[i]
        F[F_PENDING + 12 * m + 6 + i] = R[i]
    m += 1
    F[F_NPEND] = m
    if m == n:
        mean = np.empty(6)
        Rm = np.empty(6)
        for i in range(6):
            s = 0.0                                   # Python's sum: 0 + the first (so -0.0 -> 0.0)
            mx = F[F_PENDING + 6 + i]
            for j in range(n):
                s += F[F_PENDING + 12 * j + i]
                if j:
                    mx = max(mx, F[F_PENDING + 12 * j + 6 + i])
            mean[i] = s / n
            Rm[i] = mx + cfg[G_Q + i] * 4.0
        agree = True
        for j in range(n):
            d = 0.0
            for i in range(6):
                x = F[F_PENDING + 12 * j + i] - mean[i]
                d += x * x / Rm[i]
            if not d <= cfg[G_GATE]:
                agree = False
        if agree:
            for i in range(6):
                E[6 + i] = mean[i]
                F[F_PD + i] = Rm[i] / n
            F[F_NPEND] = 0.0
            F[F_REACQ] += 1.0
            F[F_ACC] += 1.0
            return 1
    return 0


_FEED_COMPILED = None


def _feed_fast():  # noqa: ANN202
    """The compiled :func:`_feed_kernel` (once per process, cached on disk), or ``None`` without numba."""
    global _FEED_COMPILED
    if _FEED_COMPILED is None:
        if _flange_fast() is None:
            _FEED_COMPILED = False
        else:
            import numba

            _FEED_COMPILED = numba.njit(cache=True, fastmath=False)(_feed_kernel)
    return _FEED_COMPILED or None


def _advance_kernel(E, rate, k):  # noqa: ANN001, ANN202
    """``ToolFrameEstimator.advance_reference(k)`` on the estimator's bias buffer ``E (23,)`` (applied,
    bias, R(applied) row-major, its cycle, rotates) with the bias ``rate (6,)``: the same IEEE operations in
    the same order (the rotation as ``kinematics.transforms.so3_exp_one``). Returns 1 if the applied bias
    moved, else 0."""
    if k <= E[21]:
        return 0
    same = True
    for i in range(6):
        if E[i] != E[6 + i]:
            same = False
    if same:
        E[21] = k
        return 0
    n = k - int(E[21])
    for i in range(6):
        lim = rate[i] * n
        d = E[6 + i] - E[i]
        E[i] = E[i] + (lim if d > lim else (-lim if d < -lim else d))
    wx, wy, wz = E[3], E[4], E[5]
    th2 = wx * wx + wy * wy + wz * wz
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    E[12] = 1.0 - b * (wy * wy + wz * wz)
    E[13] = -a * wz + b * wx * wy
    E[14] = a * wy + b * wx * wz
    E[15] = a * wz + b * wx * wy
    E[16] = 1.0 - b * (wx * wx + wz * wz)
    E[17] = -a * wx + b * wy * wz
    E[18] = -a * wy + b * wx * wz
    E[19] = a * wx + b * wy * wz
    E[20] = 1.0 - b * (wx * wx + wy * wy)
    E[22] = 1.0 if wx * wx + wy * wy + wz * wz > 1e-24 else 0.0
    E[21] = k
    return 1


_ADVANCE_COMPILED = None


def _advance_fast():  # noqa: ANN202
    """The compiled :func:`_advance_kernel` (once per process, cached on disk), or ``None`` without numba."""
    global _ADVANCE_COMPILED
    if _ADVANCE_COMPILED is None:
        try:
            import numba
        except ImportError:
            _ADVANCE_COMPILED = False
        else:
            _ADVANCE_COMPILED = numba.njit(cache=True, fastmath=False)(_advance_kernel)
    return _ADVANCE_COMPILED or None


def compensation_constant(T_b_po: ArrayLike, T_b_p_prev: ArrayLike, T_b_s_prev: ArrayLike) -> Array:
    """Eq. 6-45/6-46: ``T_b_po · T_b_p_prev^-1 · T_b_s_prev`` ``(..., 4, 4)``.

    ``T_b_po``: platform tool frame with the offset now; ``T_b_p_prev``: platform tool frame before;
    ``T_b_s_prev``: serial tool frame before; all in the base frame F_b [m].
    """
    return np.asarray(T_b_po, float) @ inv_T(T_b_p_prev) @ np.asarray(T_b_s_prev, float)


def compensation_planned(
    T_b_po: ArrayLike, T_b_p_prev: ArrayLike, T_b_s_prev: ArrayLike, dT: ArrayLike
) -> Array:
    """Eq. 6-47/6-48 (erratum fixed, see the module docstring): ``T_b_po T_b_p_prev^-1 T_b_s_prev dT``.

    ``dT (..., 4, 4)`` is the planned change of the relation, ``psi(k-1)^-1 psi(k)``.
    """
    return compensation_constant(T_b_po, T_b_p_prev, T_b_s_prev) @ np.asarray(dT, float)


def _pose_error_lists(m: list, tm: list, Rd: list) -> list[float]:
    """``pose_error(Tm, T)`` of a model frame ``m`` and a measured frame ``tm`` (nested lists of the 4x4),
    with ``Rd = R_meas R_model^T`` (nested lists)."""
    r = Rd
    v0, v1, v2 = r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]
    sn = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    cs = 0.5 * (r[0][0] + r[1][1] + r[2][2] - 1.0)
    ang = math.atan2(sn, max(-1.0, min(1.0, cs)))
    f = 0.5 if ang < 1e-9 else ang / (2.0 * math.sin(ang))
    return [tm[0][3] - m[0][3], tm[1][3] - m[1][3], tm[2][3] - m[2][3], f * v0, f * v1, f * v2]


def _angle_between(m: list, R9: list) -> float:
    """The rotation angle between the rotation of ``m`` (nested lists of a 4x4) and ``R9`` (its 9 entries
    row by row) [rad] (from the trace of ``R_m^T R``)."""
    a0, a1, a2 = m[0], m[1], m[2]
    tr = (
        a0[0] * R9[0]
        + a0[1] * R9[1]
        + a0[2] * R9[2]
        + a1[0] * R9[3]
        + a1[1] * R9[4]
        + a1[2] * R9[5]
        + a2[0] * R9[6]
        + a2[1] * R9[7]
        + a2[2] * R9[8]
    )
    return math.acos(max(-1.0, min(1.0, 0.5 * (tr - 1.0))))


class ToolFrameEstimator:
    """One tool frame ``T_world_tool`` every cycle from its commands (feed-forward) and sensor frames (a
    bias).

    The command issued at cycle ``k`` is reached at ``k + delay`` (the machine's link and servo). The bias
    ``b = [dp; dw]`` (world frame) maps the modelled frame onto the measured one, ``T = (exp(dw) R, p + dp)``:
    the machine's model error at the tool (kinematic parameters, servo lag) seen through the frames (their own
    covariance ``frame.cov``, floored at ``frame_std``). It is a random walk whose variance grows with time
    (``process_std`` per cycle) and with the commanded frame's motion (``model_error_gradient``: a
    pose-dependent model error changes as the pose moves, so the bias may change by ``gradient x travel``
    between two frames). Every covariance involved is diagonal (diagonal prior, process noise and floored
    frame variances), so the filter is six independent scalar Kalman filters: no matrix is allocated per
    frame.
    Each frame:

    - is rejected if non-finite, stamped in the future, older than the history, or not later than the last
      frame used (duplicate / non-monotonic stamps);
    - its innovation ``nu = pose_error(T_model(stamp), T_meas) - b`` is gated on the Mahalanobis distance
      ``sum nu_i^2 / (P_i + R_i) <= gate`` (chi-square, 6 dof); accepted frames update ``b`` and ``P``;
    - when ``reacquire`` consecutive frames are rejected but agree with each other (each one's innovation
      within the gate of their mean), the bias is re-acquired: ``b`` = their mean, ``P`` = their spread. So a
      model error larger than the prior allows (a machine that is not its model) is learnt, not locked out.

    ``T_model(k)`` is the command recorded for cycle ``k - delay`` or, when that cycle has none (a missed or
    bad cycle), the nearest older one.

    Args:
        dt: cycle [s]; delay: command-to-pose delay [cycles]; history: commands kept [cycles].
        prior_std: ``(position [m], rotation [rad])`` prior std of the bias.
        process_std: bias random-walk std per cycle ``(position [m], rotation [rad])``.
        model_error_gradient: ``(position [m], rotation [rad])`` std of the bias change per metre of the
            commanded tool frame's travel (travel = translation + ``lever`` x rotation).
        lever: ``[m]`` the length that turns a rotation of the tool frame into travel.
        frame_std: floor of a frame's per-axis std ``(position [m], rotation [rad])``.
        gate: chi-square gate on the innovation (default 22.46: 6 dof, p = 0.999).
        reacquire: consecutive agreeing rejected frames that re-acquire the bias.
        bias_rate: the applied bias follows the learnt one at most this fast per cycle ``(m, rad)``.
    """

    _E: Array
    _hist: Array
    _hist_k: Array
    applied: Array
    bias: Array
    _Rb: Array

    def __init__(
        self,
        dt: float,
        *,
        delay: int = 1,
        history: int = 64,
        prior_std: tuple[float, float] = (5e-3, 0.01),
        process_std: tuple[float, float] = (3e-6, 6e-6),
        model_error_gradient: tuple[float, float] = (0.0, 0.0),
        lever: float = 0.1,
        frame_std: tuple[float, float] = (3e-5, 6e-5),
        gate: float = 22.46,
        reacquire: int = 3,
        bias_rate: tuple[float, float] = (5e-5, 1e-4),
    ):
        if delay < 0 or history < delay + 8:
            raise InvalidInputError(
                f"delay/history: need delay >= 0 and history >= delay + 8, got {delay}, {history}"
            )
        for nm, v in (
            ("prior_std", prior_std),
            ("process_std", process_std),
            ("frame_std", frame_std),
            ("bias_rate", bias_rate),
        ):
            if len(v) != 2 or not all(math.isfinite(x) and x > 0 for x in v):
                raise InvalidInputError(
                    f"{nm}: expected two positive finite stds (position [m], rotation [rad]), got {v}"
                )
        if len(model_error_gradient) != 2 or not all(
            math.isfinite(x) and x >= 0 for x in model_error_gradient
        ):
            raise InvalidInputError(
                f"model_error_gradient: expected two non-negative finite values (position [m/m], "
                f"rotation [rad/m]), got {model_error_gradient}"
            )
        if not (math.isfinite(lever) and lever >= 0):
            raise InvalidInputError(f"lever: expected a non-negative length [m], got {lever}")
        if not gate > 0 or reacquire < 2:
            raise InvalidInputError(
                f"gate/reacquire: need gate > 0 and reacquire >= 2, got {gate}, {reacquire}"
            )
        self.dt = float(dt)
        self.delay = int(delay)
        self._P0 = [prior_std[0] ** 2] * 3 + [prior_std[1] ** 2] * 3
        self._Q = [process_std[0] ** 2] * 3 + [process_std[1] ** 2] * 3
        self._G = [model_error_gradient[0] ** 2] * 3 + [model_error_gradient[1] ** 2] * 3
        self._lever = float(lever)
        self._R0 = [frame_std[0] ** 2] * 3 + [frame_std[1] ** 2] * 3
        self.gate = float(gate)
        self.n_reacquire = int(reacquire)
        self._H = int(history)
        # applied bias, learnt bias, the applied bias's rotation, its cycle and whether it rotates: views of
        # one buffer (the corrector's compiled cycle advances them)
        self.use_buffers(np.zeros(23), np.zeros((self._H, 4, 4)), np.full(self._H, -(10**9), dtype=np.int64))
        self._rate = [bias_rate[0]] * 3 + [bias_rate[1]] * 3
        self._rate_a = np.array(self._rate)
        self._adv: Any = None                       # the compiled advance (looked up on first use)
        self._Rb[:] = np.eye(3)
        self._bias_rot = False
        # the frame filter's state (see _FEED_LAYOUT) and settings, in arrays the compiled feed reads/writes
        # the compiled feed's settings and the frame filter's state (F_PD ...), views of one array
        self._S = np.zeros(G_N + F_PENDING + 12 * self.n_reacquire)
        self._cfg, self._F = self._S[:G_N], self._S[G_N:]
        self._cfg[:] = (self._Q + self._G + self._R0
                        + [self._lever, self.gate, self.n_reacquire, self.dt, self.delay])
        self._Pd = list(self._P0)
        self.reset_frames(np.eye(4), 0)

    def use_buffers(self, E: Array, hist: Array, hist_k: Array) -> None:
        """Keep the bias buffer in ``E (23,)`` (applied bias, learnt bias, the applied bias's rotation, its
        cycle, whether it rotates) and the command history in ``hist (H, 4, 4)`` / ``hist_k (H,)`` int64
        (their current values copied in): the corrector's compiled cycle gives views of its buffers."""
        if getattr(self, "_E", None) is not None:
            E[:], hist[:], hist_k[:] = self._E, self._hist, self._hist_k
        self._E, self._hist, self._hist_k = E, hist, hist_k
        self.applied, self.bias, self._Rb = E[0:6], E[6:12], E[12:21].reshape(3, 3)

    # ------------------------------------------------------------------ state
    # the frame filter's state, stored in self._F (the compiled feed's and the Python feed's one copy)
    def _fget(i: int, conv: Any = float) -> Any:  # type: ignore[misc]  # noqa: N805 - property factory
        return property(lambda self: conv(self._F[i]), lambda self, v: self._F.__setitem__(i, v))

    def _fslice(i: int, n: int) -> Any:  # type: ignore[misc]  # noqa: N805 - property factory
        sl = slice(i, i + n)
        return property(lambda self: self._F[sl].tolist(), lambda self, v: self._F.__setitem__(sl, v))

    _k_update = _fget(F_KUPD, int)
    _last_stamp = _fget(F_STAMP)
    accepted = _fget(F_ACC, int)
    rejected = _fget(F_REJ, int)
    reacquired = _fget(F_REACQ, int)
    _Pd = _fslice(F_PD, 6)             # the bias variance (list of 6)
    _p_update = _fslice(F_PUPD, 3)     # position of the last update (list of 3)
    _R_update = _fslice(F_RUPD, 9)     # rotation of the last update (row-major list of 9)
    del _fget, _fslice

    @property
    def _pending(self) -> list[tuple[list[float], list[float]]]:
        """The rejected frames kept for re-acquisition, oldest first: ``(innovation e, frame variance R)``
        (a copy; set it with the property)."""
        F = self._F
        return [(F[F_PENDING + 12 * j:F_PENDING + 12 * j + 6].tolist(),
                 F[F_PENDING + 12 * j + 6:F_PENDING + 12 * j + 12].tolist()) for j in range(int(F[F_NPEND]))]

    @_pending.setter
    def _pending(self, pend: list[tuple[list[float], list[float]]]) -> None:
        F = self._F
        F[F_NPEND] = len(pend)
        for j, (e, R) in enumerate(pend):
            F[F_PENDING + 12 * j:F_PENDING + 12 * j + 6] = e
            F[F_PENDING + 12 * j + 6:F_PENDING + 12 * j + 12] = R

    @property
    def _k_applied(self) -> int:
        return int(self._E[21])

    @_k_applied.setter
    def _k_applied(self, k: int) -> None:
        self._E[21] = k

    @property
    def _bias_rot(self) -> bool:
        return bool(self._E[22])

    @_bias_rot.setter
    def _bias_rot(self, r: bool) -> None:
        self._E[22] = 1.0 if r else 0.0

    @property
    def P(self) -> Array:
        """``(6, 6)`` covariance of the bias (diagonal; a new array)."""
        return np.diag(self._Pd)

    def reset_frames(self, T0: Array, k0: int = 0) -> None:
        """Forget the history; the tool is at ``T0 (4, 4)`` (world) at cycle ``k0``; zero bias, the prior."""
        self._hist[:] = T0
        self._hist_k[:] = -(10**9)
        for j in range(self.delay + 1):
            self._record(k0 - j, T0)
        self.bias[:] = 0.0
        self.applied[:] = 0.0
        self._k_applied = k0
        self._Pd = list(self._P0)
        self._Rb[:] = np.eye(3)
        self._bias_rot = False
        self._k_update = k0
        self._p_update = T0[:3, 3].tolist()
        self._R_update = T0[:3, :3].ravel().tolist()
        self._last_stamp = -math.inf
        self._pending = []
        self.accepted = self.rejected = self.reacquired = 0

    def _record(self, k: int, T: Array) -> None:
        i = k % self._H
        self._hist[i] = T
        self._hist_k[i] = k

    def push_command(self, k: int, T_world_tool_cmd: Array) -> None:
        """Record the tool frame commanded at cycle ``k`` (``(4, 4)``, world)."""
        self._record(k, T_world_tool_cmd)

    def push_command_product(self, k: int, T_a: Array, T_b: Array) -> None:
        """Record ``T_a @ T_b`` as the frame commanded at cycle ``k`` (no temporary)."""
        i = k % self._H
        np.matmul(T_a, T_b, out=self._hist[i])
        self._hist_k[i] = k

    def model(self, k: int) -> Array:
        """Modelled (bias-free) ``T_world_tool`` at cycle ``k``: the command of ``k - delay``, or of the
        nearest older cycle that has one (a view)."""
        j = k - self.delay
        hk = self._hist_k
        i = j % self._H
        if hk[i] != j:
            best, bi, oldest, oi = -(10**18), -1, 10**18, 0
            for ii, v in enumerate(hk.tolist()):
                if v <= j and v > best:
                    best, bi = v, ii
                if -(10**9) < v < oldest:
                    oldest, oi = v, ii
            i = bi if bi >= 0 else oi  # everything kept is newer: the oldest kept
        return self._hist[i]

    # ------------------------------------------------------------------ frames
    def feed(self, T_meas: Array, stamp: float, k_now: int, cov: Array | None = None) -> bool:
        """Use one sensor frame ``T_meas (4, 4)`` (world) captured at ``stamp`` [s] with covariance
        ``cov (6, 6)`` of ``[dp; dtheta]`` (or ``None``: the floor); False if rejected (see the class
        docstring). Float64 arrays go through one compiled call (:func:`_feed_kernel`, the same arithmetic as
        :meth:`feed_reference`, tested equal)."""
        fn = _feed_fast()
        if fn is not None and type(T_meas) is np.ndarray and T_meas.dtype == np.float64 \
                and T_meas.shape == (4, 4) and (cov is None or (
                    type(cov) is np.ndarray and cov.shape == (6, 6) and cov.dtype == np.float64)):
            if cov is None:
                return bool(fn(T_meas, float(stamp), int(k_now), T_meas, 0, self._E, self._S, self._hist,
                               self._hist_k, self._S))
            return bool(fn(T_meas, float(stamp), int(k_now), cov, 1, self._E, self._S, self._hist,
                           self._hist_k, self._S))
        return self.feed_reference(T_meas, stamp, k_now, cov)

    def feed_reference(self, T_meas: Array, stamp: float, k_now: int, cov: Array | None = None) -> bool:
        """:meth:`feed` in Python (list arithmetic): the oracle of its compiled path, and its path for other
        input types."""
        if not math.isfinite(stamp) or stamp <= self._last_stamp:
            self.rejected += 1
            return False
        k = round(stamp / self.dt)
        if k > k_now or k_now - k >= self._H - self.delay - 1:
            self.rejected += 1
            return False
        tm = T_meas.tolist()
        if not math.isfinite(sum(tm[0]) + sum(tm[1]) + sum(tm[2])):
            self.rejected += 1
            return False
        Tm = self.model(k)
        m = Tm.tolist()
        e = _pose_error_lists(m, tm, np.dot(T_meas[:3, :3], Tm[:3, :3].T).tolist())
        R = self._R0
        if cov is not None:
            c = cov.diagonal().tolist() if isinstance(cov, np.ndarray) and cov.shape == (6, 6) else None
            if c is not None and math.isfinite(sum(c)):
                R = [a if a > b else b for a, b in zip(c, R)]
        # predict: the bias wanders with time and with the tool's travel since the last update
        steps = max(k - self._k_update, 0)
        pu = self._p_update
        p = [m[0][3], m[1][3], m[2][3]]
        dpx, dpy, dpz = p[0] - pu[0], p[1] - pu[1], p[2] - pu[2]
        ang = _angle_between(m, self._R_update)
        travel = math.sqrt(dpx * dpx + dpy * dpy + dpz * dpz) + self._lever * ang
        t2 = travel * travel
        Pd = [pi + qi * steps + gi * t2 for pi, qi, gi in zip(self._Pd, self._Q, self._G)]
        b = self.bias.tolist()
        nu = [ei - bi for ei, bi in zip(e, b)]
        S = [pi + ri for pi, ri in zip(Pd, R)]
        d2 = sum(n * n / s for n, s in zip(nu, S))
        self._last_stamp = float(stamp)
        self._k_update = max(self._k_update, k)
        self._p_update = p
        self._R_update = m[0][:3] + m[1][:3] + m[2][:3]
        if d2 <= self.gate:
            Kg = [pi / s for pi, s in zip(Pd, S)]
            self.bias[:] = [bi + g * n for bi, g, n in zip(b, Kg, nu)]
            self._Pd = [(1.0 - g) * pi for g, pi in zip(Kg, Pd)]
            self._pending = []
            self.accepted += 1
            return True
        self._Pd = Pd
        self.rejected += 1
        # re-acquire when consecutive rejected frames agree with each other
        pend = self._pending
        pend.append((e, R))
        if len(pend) > self.n_reacquire:
            pend.pop(0)
        self._pending = pend
        if len(pend) == self.n_reacquire:
            n = self.n_reacquire
            mean = [sum(x[0][i] for x in pend) / n for i in range(6)]
            Rm = [max(x[1][i] for x in pend) + self._Q[i] * 4.0 for i in range(6)]
            if all(sum((x[0][i] - mean[i]) ** 2 / Rm[i] for i in range(6)) <= self.gate for x in pend):
                self.bias[:] = mean
                self._Pd = [r / n for r in Rm]
                self._pending = []
                self.reacquired += 1
                self.accepted += 1
                return True
        return False

    # ------------------------------------------------------------------ the estimate
    def _set_rotation(self) -> None:
        w0, w1, w2 = self.applied[3:].tolist()
        rot_exp_into(w0, w1, w2, self._Rb)
        self._bias_rot = w0 * w0 + w1 * w1 + w2 * w2 > 1e-24  # below 1e-12 rad: no rotation

    def advance(self, k: int) -> None:
        """Move the applied bias (:attr:`applied`) towards the learnt one (:attr:`bias`) up to cycle ``k``, at
        most ``bias_rate`` per cycle (a newly learnt or re-acquired error enters as a ramp, not a step). One
        compiled call (:func:`_advance_kernel`, tested equal to :meth:`advance_reference`) when numba is
        installed and ``k`` is an int."""
        fn = self._adv
        if fn is None:
            fn = self._adv = _advance_fast() or False
        if fn and type(k) is int:
            fn(self._E, self._rate_a, k)
        else:
            self.advance_reference(k)

    def advance_reference(self, k: int) -> None:
        """:meth:`advance` in Python (list arithmetic): the oracle of its compiled path."""
        if k > self._k_applied:
            a, b = self.applied.tolist(), self.bias.tolist()
            if a != b:
                n = k - self._k_applied
                out = []
                for ai, bi, r in zip(a, b, self._rate):
                    lim = r * n
                    d = bi - ai
                    out.append(ai + (lim if d > lim else (-lim if d < -lim else d)))
                self.applied[:] = out
                self._set_rotation()
            self._k_applied = k

    def apply_bias(self, T_model: Array, out: Array) -> Array:
        """``out (4, 4)`` = the applied bias (:attr:`applied`) on ``T_model``; returns ``out``."""
        b = self.applied
        if not self._bias_rot:
            out[:] = T_model
            out[:3, 3] += b[:3]
        else:
            np.matmul(self._Rb, T_model[:3, :3], out=out[:3, :3])
            np.add(T_model[:3, 3], b[:3], out=out[:3, 3])
            out[3] = (0.0, 0.0, 0.0, 1.0)
        return out

    def remove_bias(self, T_target: Array, out: Array) -> Array:
        """``out (4, 4)``: the frame to command so that the applied bias lands the tool on ``T_target``
        (the inverse of :meth:`apply_bias`: ``R = exp(-dw) R_target``, ``p = p_target - dp``); returns
        ``out``."""
        b = self.applied
        if not self._bias_rot:
            out[:] = T_target
            out[:3, 3] -= b[:3]
        else:
            np.matmul(self._Rb.T, T_target[:3, :3], out=out[:3, :3])
            np.subtract(T_target[:3, 3], b[:3], out=out[:3, 3])
            out[3] = (0.0, 0.0, 0.0, 1.0)
        return out

    def estimate(self, k: int, out: Array) -> Array:
        """``T_world_tool`` estimated at cycle ``k`` into ``out (4, 4)`` (the model with the applied bias, see
        :meth:`advance`); returns ``out``."""
        self.advance(k)
        return self.apply_bias(self.model(k), out)


PLATFORM_MODEL_ERROR_GRADIENT = (0.05, 0.2)
"""How fast the platform's model error may change with its motion: std of the bias change per metre of the
top's travel (translation + 0.1 m x rotation), (position [m/m], rotation [rad/m]). ASSUMPTION: the stated
accuracy (about 1 mm / 0.0045 rad, docs/DESIGN.md) changing over ~20 mm of travel gives 0.05 m/m and
0.2 rad/m (the Tables 5-1/5-2 platform's error changes by 0.036 m/m and 0.16 rad/m, p95 over random moves of
5 mm / 0.02 rad at Test One's pose)."""

SERIAL_MODEL_ERROR_GRADIENT = (0.002, 0.002)
"""The same for the serial robot's tool frame (position [m/m], rotation [rad/m]). ASSUMPTION: DH errors of an
uncalibrated arm, ~1 mm / 1 mrad at the tool, change over ~0.5 m of the tool's travel (the perturbed arm of
:func:`planner.simulate.perturbed_robot`: 0.0011 m/m, 0.0013 rad/m, p95 of random joint moves of 0.02 rad)."""


class PlatformPoseEstimator(ToolFrameEstimator):
    """``T_world_top`` every cycle from the commands and the sensor frames (a :class:`ToolFrameEstimator` of
    the platform tool frame F_t^P, world frame), and, in :attr:`serial`, the serial tool frame F_t^S in the
    robot base when the sensor sees it too (thesis §6.6, Eq. 6-40/6-41): the bias of the serial robot's tool,
    learnt the same way, that the compensation pose removes from the flange target.

    Args:
        T_world_platform: ``(4, 4)`` platform base in the world.
        dt, delay, history, gate, reacquire: as :class:`ToolFrameEstimator` (both frames).
        prior_std: ``(position [m], rotation [rad])`` prior std of the bias (default 5 mm / 0.01 rad: above
            the platform's stated accuracy 1 mm / 0.004 rad and the uncalibrated 3.3 mm; assumption).
        process_std: bias random-walk std per cycle (default 3 um / 6 urad: a steady-state gain near 0.2 at
            29 Hz; assumption).
        model_error_gradient: :data:`PLATFORM_MODEL_ERROR_GRADIENT` (assumption).
        frame_std: floor of a frame's per-axis std (default 30 um / 60 urad: the sensor's 0.085 mm volumetric
            accuracy spread over 3 axes, about; assumption).
        bias_rate: the applied bias follows the learnt one at most this fast per cycle (default 0.05 mm /
            0.1 mrad: 6 mm/s, within what the DPM correction may change; assumption).
        T_world_robot: ``(4, 4)`` the serial robot's base in the world (turns the serial frames into its
            base).
        serial: the serial tool frame's estimator (default: the same settings with
            :data:`SERIAL_MODEL_ERROR_GRADIENT`, a 0.1 m lever).
    """

    def __init__(
        self,
        T_world_platform: ArrayLike,
        dt: float,
        *,
        delay: int = 1,
        history: int = 64,
        prior_std: tuple[float, float] = (5e-3, 0.01),
        process_std: tuple[float, float] = (3e-6, 6e-6),
        model_error_gradient: tuple[float, float] = PLATFORM_MODEL_ERROR_GRADIENT,
        frame_std: tuple[float, float] = (3e-5, 6e-5),
        gate: float = 22.46,
        reacquire: int = 3,
        bias_rate: tuple[float, float] = (2.5e-4, 5e-4),
        T_world_robot: ArrayLike | None = None,
        serial: ToolFrameEstimator | None = None,
    ):
        shared: dict[str, Any] = dict(delay=delay, history=history, prior_std=prior_std,
                                      process_std=process_std, lever=0.1, frame_std=frame_std, gate=gate,
                                      reacquire=reacquire, bias_rate=bias_rate)
        super().__init__(dt, model_error_gradient=model_error_gradient, **shared)
        self.T_wp = np.asarray(T_world_platform, float)
        # T_robot_world, R * R of its rotation and the serial frame in the base: views of one array (_P), the
        # compiled feed_serial's
        self._P = np.zeros(P_N)
        self.T_robot_world = self._P[P_T:P_T + 16].reshape(4, 4)
        self.T_robot_world[:] = inv_T(np.eye(4) if T_world_robot is None else np.asarray(T_world_robot,
                                                                                          float))
        self.serial = serial if serial is not None else ToolFrameEstimator(
            dt, model_error_gradient=SERIAL_MODEL_ERROR_GRADIENT, **shared)
        self._T_rs = self._P[P_TS:P_TS + 16].reshape(4, 4)
        self._T_rs[:] = np.eye(4)
        # the frame covariance's rotation into the base, (R * R) @ d, is exact in any order when R * R is a
        # 0/1 matrix with one 1 a row (R a signed permutation): then the compiled feed_serial does it
        R = self.T_robot_world[:3, :3]
        self._RR = self._P[P_RR:P_RR + 9].reshape(3, 3)
        self._RR[:] = R * R
        self._RR_exact = bool(np.isin(self._RR, (0.0, 1.0)).all() and (self._RR.sum(axis=1) == 1.0).all())

    def reset(self, pose0: ArrayLike, k0: int = 0) -> None:
        """Forget the history; the platform is at ``pose0 (6,)`` at cycle ``k0``; zero bias, prior covariance
        (the serial frame's too: give it its first command with ``serial.reset_frames``)."""
        self.reset_frames(self.T_wp @ T_from_pose(np.asarray(pose0, float)), k0)
        self.serial.reset_frames(self.serial.model(k0).copy(), k0)

    def feed_serial(self, T_world_tool: Array, stamp: float, k_now: int, cov: Array | None = None) -> bool:
        """Use one frame of the serial tool frame F_t^S (``(4, 4)``, world; ``cov`` of ``[dp; dtheta]`` in the
        world) in :attr:`serial` (in the robot base); False if rejected."""
        fn = _feed_fast()
        if fn is not None and self._RR_exact and type(T_world_tool) is np.ndarray \
                and T_world_tool.dtype == np.float64 and T_world_tool.shape == (4, 4) and (cov is None or (
                    type(cov) is np.ndarray and cov.shape == (6, 6) and cov.dtype == np.float64)):
            ser = self.serial
            if cov is None:
                return bool(fn(T_world_tool, float(stamp), int(k_now), T_world_tool, 2, ser._E, ser._S,
                               ser._hist, ser._hist_k, self._P))
            return bool(fn(T_world_tool, float(stamp), int(k_now), cov, 3, ser._E, ser._S, ser._hist,
                           ser._hist_k, self._P))
        return self.feed_serial_reference(T_world_tool, stamp, k_now, cov)

    def feed_serial_reference(self, T_world_tool: Array, stamp: float, k_now: int,
                              cov: Array | None = None) -> bool:
        """:meth:`feed_serial` in Python (the oracle of its compiled path)."""
        T = np.dot(self.T_robot_world, T_world_tool, out=self._T_rs)
        if cov is not None and isinstance(cov, np.ndarray) and cov.shape == (6, 6):
            R = self.T_robot_world[:3, :3]
            d = np.diagonal(cov)
            # the diagonal of R C R^T, per block, for the floored diagonal model
            cov = np.diag(np.r_[(R * R) @ d[:3], (R * R) @ d[3:]])
        return self.serial.feed(T, stamp, k_now, cov)


class CompensationPose:
    """Eq. 6-45 in the corrector: the serial robot's corrected flange target for a plan sample.

    ``T_world_roller_cmd = T_world_mandrel_est · T_world_mandrel_plan(k)^-1 · T_world_roller_plan(k)``
    (:func:`compensation_constant` with the plan's sample as reference) = ``T_world_mandrel_est · psi(k)``;
    the mandrel frame estimate is ``T_world_top_est · Rz(phi_encoder) · T_top_mandrel``.
    """

    def __init__(self, cell: Cell, data: PlanData) -> None:
        self.T_robot_world = inv_T(cell.T_world_robot)
        self.T_roller_flange = inv_T(cell.T_flange_roller)
        self.T_top_mandrel = np.asarray(cell.T_top_mandrel, float)
        self.psi = np.ascontiguousarray(data.plan.T_mandrel_roller)
        # psi · T_roller_flange, precomputed per sample
        self._psi_rf = self.psi @ self.T_roller_flange
        self._Rz = np.eye(4)
        self._RzT = np.array(self.T_top_mandrel)  # Rz(phi) @ T_top_mandrel, cached for _phi
        self._phiA = np.zeros(1)                   # the phi of _RzT (the compiled cycle updates it)
        self._A = np.eye(4)
        self._B = np.eye(4)
        self._W = np.eye(4)
        self._X = np.eye(4)
        self._fast: object = None

    def use_buffer(self, RzT: Array, phiA: Array) -> None:
        """Keep ``Rz(phi) T_top_mandrel`` in ``RzT (4, 4)`` and its ``phi`` in ``phiA (1,)`` (their current
        values copied in): the corrector's compiled cycle gives views of its buffer."""
        RzT[:], phiA[:] = self._RzT, self._phiA
        self._RzT, self._phiA = RzT, phiA

    def _set_phi(self, phi: float) -> None:
        if phi != self._phiA[0]:
            c, s = math.cos(phi), math.sin(phi)
            Rz = self._Rz
            Rz[0, 0] = c
            Rz[0, 1] = -s
            Rz[1, 0] = s
            Rz[1, 1] = c
            np.matmul(Rz, self.T_top_mandrel, out=self._RzT)
            self._phiA[0] = phi

    def _flange_fast_fn(self) -> object:
        """The compiled flange target kernel (looked up once), or ``None`` without numba."""
        if self._fast is None:
            self._fast = _flange_fast() or False
        return self._fast or None

    def flange_target_model(self, k: int, T_model: Array, platform: ToolFrameEstimator, phi: float,
                            serial: ToolFrameEstimator, T_plan: Array, corr: Array) -> Array | None:
        """:meth:`flange_target` ``(k, platform.apply_bias(T_model), phi, serial)`` in one compiled call
        (``platform.advance`` done by the caller), and ``corr (6,)`` = ``pose_error(T_plan, target)``
        (robot base, the :class:`Command` correction); ``None`` without numba (then use
        :meth:`flange_target`). The same arithmetic, bitwise the Python path's on this machine (tested)."""
        fn = self._fast
        if fn is None:
            fn = self._fast = _flange_fast() or False
        if not fn:
            return None
        self._set_phi(phi)
        serial.advance(k)
        smode = (2 if serial._bias_rot else 1) if any(serial.applied.tolist()) else 0
        out = np.empty((4, 4))
        fn(T_model, platform.applied, 1 if platform._bias_rot else 0, platform._Rb,  # type: ignore[operator]
           self.T_robot_world, self._RzT, self.psi[k], self._psi_rf[k], self.T_roller_flange, serial.applied,
           smode, serial._Rb, T_plan, self._W, self._A, self._X, out, corr)
        return out

    def flange_target(
        self, k: int, T_world_top: Array, phi: float, serial: ToolFrameEstimator | None = None
    ) -> Array:
        """``T_robot_flange (4, 4)`` that keeps the roller at ``psi(k)`` on the mandrel at ``T_world_top``
        (world) and spindle angle ``phi`` [rad]; with ``serial`` (the serial tool frame's estimator, robot
        base, tool = roller) the target is corrected by the serial tool's learnt bias (its applied bias at
        cycle ``k``): the flange is commanded where the real robot puts the roller on ``psi(k)``."""
        self._set_phi(phi)
        A = np.matmul(self.T_robot_world, T_world_top, out=self._A)
        if serial is not None:
            serial.advance(k)
            if any(serial.applied.tolist()):
                T_rr = serial.remove_bias((A @ self._RzT) @ self.psi[k], self._B)
                return T_rr @ self.T_roller_flange
        return (A @ self._RzT) @ self._psi_rf[k]
