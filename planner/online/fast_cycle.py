"""The corrector's common cycle in two compiled calls (numba; the constraints/cell_margins.py pattern).

:class:`planner.online.corrector.OnlineCorrector` keeps its Python path as the reference; these kernels run
the cycles that need nothing else, and report anything else as "not the common case" with nothing observable
committed, so that the reference path runs that cycle:

- :func:`_pre_kernel` (before the policy): the plausibility checks of ``OnlineCorrector._implausible`` on a
  well-typed measurement (0: plausible, then the per-cycle state the policy reads is written; 1: not, the
  reference gives the reason).
- :func:`_post_kernel` (after the policy and the mover): the commanded platform pose (the plan's, or the
  plan's composed with the offset, whose pose-only checks the caller ran with the supervisor), the
  supervisor's platform checks (the plan's precomputed, crank rate), the platform's commit, the flange
  target (the estimators' biases advanced, the compensation pose), the supervisor's serial checks
  (nearest-branch IK, limits, wrist, rates) and the commit of the safe pair; 0, or the stage that left the
  common case (a failed check: the reference path then holds or shortens, and says why).

Both take one float64 buffer ``B`` (the constants, the corrector's, supervisor's, estimators' and
compensation's state, whose owners keep views of it, and the scratch: see :data:`O_ST` ...) and the int64
buffer ``I`` of the histories' cycles instead of ~20 arrays: numba unboxes every argument on every call.

The arithmetic is the Python path's, operation by operation (the 4x4/3x3 products as the kernels of
:mod:`planner.online.compensation` and :mod:`planner.online.scalar` compute them, bitwise numpy's here), so
the commands are the reference path's bitwise (tested on recorded streams,
``tests/test_online_fast_cycle.py``).
"""

from __future__ import annotations

import math

_TOL = 1e-9   # the supervisor's comparison slack (supervisor._TOL)

# the compiled kernels these call (set by fast_cycle_kernels before compiling)
_mm = None
_flange = None
_serial = None
_relative = None
_model = None
_bias = None
_corr_k = None
_compose = None
_platform = None
_advance = None
_matvec = None
_pre = None
_est = None
_pft = None

# the per-sample plan table (N, PC_SIZE): pose, T(pose), the offset of the pose from itself, T_world_top, the
# supervisor's pose-only verdict (1 passed) and cranks, psi, psi T_roller_flange, the planned flange target
PC_POSE, PC_TPLAN, PC_OFF, PC_TWT, PC_OK, PC_TL, PC_PSI, PC_PSIRF, PC_TRF, PC_PHISTEP = (
    0, 6, 22, 28, 44, 45, 51, 67, 83, 99)
PC_SIZE = 100
# the constants: T_world_platform, T_robot_world, T_roller_flange, T_flange_roller, the supervisor's crank
# step, the estimator's delay, compensate, the plausibility's joint rates, crank and spindle steps, encoder
# slack, dt, uses_estimate; T_top_mandrel, the two estimators' bias rates; M, c of the controller joints and
# whether this kernel computes M q + c (M's rows have at most two entries, all 0 or +-1: then every order of
# the sum is numpy's)
C_TWP, C_TRW, C_TRFL, C_TFR, C_CRATE, C_DELAY, C_COMP, C_JRATE, C_PCRATE, C_SRATE, C_ENC, C_DT, C_EST, \
    C_TTM, C_PRATE, C_SRATEB, C_M, C_CJ, C_JFAST, C_LIM, C_THLIM, C_TMIN, C_TPW = (
        0, 16, 32, 48, 64, 65, 66, 67, 73, 74, 75, 76, 77, 78, 94, 100, 106, 142, 148, 149, 150, 151, 152)
C_SIZE = 168
# (the crank limit, its margin-reduced range, the minimum leg tangency; T_platform_world)
# the corrector's state rows (ST_ROWS, 6): the CellState's and the corrector's own vectors are views of them
ST_Q, ST_J, ST_JPREV, ST_THETA, ST_POSECMD, ST_OFFCMD, ST_THCMD, ST_POSE, ST_SAFE_POSE, ST_SAFE_OFF, \
    ST_SAFE_TH, ST_TH_GOOD, ST_J_GOOD, ST_Q_GOOD = range(14)
ST_ROWS = 14
# the supervisor's rows (4, 6): its last commanded q, J, pose, theta
SUP_Q, SUP_J, SUP_POSE, SUP_THETA = range(4)
# The one buffer B (float64) the kernels take instead of ~20 arrays (numba unboxes every argument on every
# call): the constants C (C_SIZE) first, so the C_* offsets index B; then the cycle's scalars (its time,
# spindle, cranks measured; the last good read's time, cycle, cycles since and spindle; the plan's length
# and the variable parts' offsets); then the state its owners keep as views of B (the corrector's rows, the
# supervisor's rows, each estimator's bias buffer, the compensation's Rz(phi) T_top_mandrel and its phi, the
# last commanded T_world_top, the correction, M q + c of the encoders, the estimate's T_world_top and
# T_platform_top, the last safe flange target) and the scratch; the IK constants and the two command
# histories last (their lengths vary). The histories' cycle numbers are the int64 buffer I: [platform's
# (H) | serial's (Hs)].
B_T, B_PHI, B_HASTH, B_TGOOD, B_KGOOD, B_SINCE, B_PHIGOOD, B_N, B_H, B_HS, B_OKC, B_NKC, B_OHIST, B_OSHIST = \
    range(C_SIZE, C_SIZE + 14)
O_ST = C_SIZE + 14                  # (ST_ROWS, 6) the corrector's rows
O_SUP = O_ST + 6 * ST_ROWS          # (4, 6) the supervisor's rows
O_PE = O_SUP + 24                   # (23,) the platform estimator's bias buffer (ToolFrameEstimator._E)
O_SE = O_PE + 23                    # (23,) the serial estimator's
O_RZT = O_SE + 23                   # (4, 4) CompensationPose._RzT
O_PHIA = O_RZT + 16                 # (1,) its phi
O_W4 = O_PHIA + 1                   # (5, 4, 4) scratch, [4] the last commanded T_world_top
O_CORR = O_W4 + 80                  # (6,) the correction
O_JM = O_CORR + 6                   # (6,) M q + c of this cycle's encoders
O_TWT = O_JM + 6                    # (4, 4) the estimate's T_world_top (CellState.T_world_top)
O_TPT = O_TWT + 16                  # (4, 4) its T_platform_top
O_TRF = O_TPT + 16                  # (4, 4) the last safe flange target
O_TRFN = O_TRF + 16                 # (4, 4) this cycle's flange target (scratch)
O_XS = O_TRFN + 16                  # (43,) scratch
O_SC = O_XS + 43                    # (62,) the serial check's constants (SafetySupervisor._sc)
O_MARGS = O_SC + 62                 # (6, 15) the platform constants of the supervisor's CellMargins kernel
O_QS = O_MARGS + 90                 # (8, 6) the IK's branch scratch
O_COST = O_QS + 48                  # (8,) its cost scratch
B_FIXED = O_COST + 8                # then the IK constants (n_kc), the platform's and the serial's histories


def buffer_size(n_kc: int, H: int, Hs: int) -> int:
    """The length of B for IK constants of ``n_kc`` and command histories of ``H`` / ``Hs`` cycles."""
    return B_FIXED + n_kc + 16 * (H + Hs)


def _matvec_k(C, q, out):  # noqa: ANN001, ANN202
    """``out = M q + c`` (``C``'s M, c)."""
    for i in range(6):
        s = C[C_M + 6 * i] * q[0]
        for j in range(1, 6):
            s += C[C_M + 6 * i + j] * q[j]
        out[i] = s + C[C_CJ + i]
    return 0


def _pre_kernel(q, th, has_th, t, phi, B):  # noqa: ANN001, ANN202
    """``OnlineCorrector._implausible``'s checks of the encoders ``q (6,)``, time ``t``, spindle ``phi``,
    cranks ``th (6,)`` (if ``has_th``) against the last good read in ``B``; ``M q + c`` (B's ``O_JM``):
    computed here if ``C[C_JFAST]``, else by the caller with numpy as the reference does. Returns 1 if
    implausible (only ``M q + c`` written), else 0 with the cycle's scalars (t, phi, has_th) and state rows
    (q, J, J_prev, theta, pose_cmd, offset_cmd, theta_cmd, and pose unless the policy uses the estimate)
    written as ``OnlineCorrector._cycle`` writes them."""
    C = B[0:C_SIZE]
    J = B[O_JM:O_JM + 6]
    st = B[O_ST:O_ST + 6 * ST_ROWS].reshape((ST_ROWS, 6))
    if C[C_JFAST] != 0.0:
        _matvec(C, q, J)
    for i in range(6):
        if not math.isfinite(q[i]):
            return 1
    if not (math.isfinite(t) and math.isfinite(phi)):
        return 1
    if has_th:
        for i in range(6):
            if not math.isfinite(th[i]):
                return 1
    dt = C[C_DT]
    t_good = B[B_TGOOD]
    if t <= t_good:
        return 1
    expected = t_good + dt * (B[B_SINCE] + 1.0)
    if abs(t - expected) > dt * (1.0 + 1e-6):
        return 1
    n = max(round((t - t_good) / dt), 1)
    f = 1.5 * n
    enc = C[C_ENC]
    for i in range(6):
        if abs(J[i] - st[ST_J_GOOD, i]) - (f * C[C_JRATE + i] + enc) > 0.0:
            return 1
    if abs(phi - B[B_PHIGOOD]) > 1.5 * n * C[C_SRATE] + enc:
        return 1
    if has_th:
        tol = f * C[C_PCRATE] + enc
        for i in range(6):
            if abs(th[i] - st[ST_TH_GOOD, i]) - tol > 0.0:
                return 1
    for i in range(6):
        st[ST_JPREV, i] = st[ST_J, i]
        st[ST_J, i] = J[i]
        st[ST_Q, i] = q[i]
        st[ST_THETA, i] = th[i] if has_th else st[ST_SAFE_TH, i]
        st[ST_POSECMD, i] = st[ST_SAFE_POSE, i]
        st[ST_OFFCMD, i] = st[ST_SAFE_OFF, i]
        st[ST_THCMD, i] = st[ST_SAFE_TH, i]
        if C[C_EST] == 0.0:
            st[ST_POSE, i] = st[ST_SAFE_POSE, i]
    B[B_T] = t
    B[B_PHI] = phi
    B[B_HASTH] = 1.0 if has_th else 0.0
    return 0


def _pre_est_kernel(q, th, has_th, t, phi, B, I, ek):  # noqa: ANN001, ANN202, E741
    """:func:`_pre_kernel`, then, if plausible, :func:`_estimate_kernel` (a policy that uses the estimate, a
    cycle without a sensor frame); a separate call, so the others unbox no more arguments."""
    if _pre(q, th, has_th, t, phi, B):
        return 1
    return _est(B, I, ek)


def _estimate_kernel(B, I, ek):  # noqa: ANN001, ANN202, E741
    """The platform estimator's ``estimate(ek)`` (its history and bias buffer in ``B`` and ``I``, the bias
    advanced here) into B's ``O_TWT`` (``CellState.T_world_top``), ``T_platform_world T_wt`` into ``O_TPT``
    and its pose vector into the estimated pose's row (``CellState.pose``). Returns 0."""
    # ToolFrameEstimator.estimate(ek): advance, model, apply_bias; then T_platform_world @ T_wt
    C = B[0:C_SIZE]
    pE = B[O_PE:O_PE + 23]
    H = int(B[B_H])
    o = int(B[B_OHIST])
    hist = B[o:o + 16 * H].reshape((H, 4, 4))
    T_wt = B[O_TWT:O_TWT + 16].reshape((4, 4))
    T_pt = B[O_TPT:O_TPT + 16].reshape((4, 4))
    _advance(pE, C[C_PRATE:C_PRATE + 6], ek)
    Tm = hist[_model(I[0:H], ek - int(C[C_DELAY]))]
    _bias(Tm, pE, pE[22], pE[12:21].reshape((3, 3)), T_wt)    # pE[22] != 0: the bias rotation is applied
    _mm(C[C_TPW:C_TPW + 16].reshape((4, 4)), T_wt, T_pt, 4)
    _pft(T_pt, B[O_ST + 6 * ST_POSE:O_ST + 6 * ST_POSE + 6])   # the estimated pose (pose_from_T_into)
    return 0


def _platform_kernel(x, T, A, U, r, rl, br, co, so, Lv, C, theta):  # noqa: ANN001, ANN202
    """``SafetySupervisor._platform_static`` of the pose ``x[6:12]`` on the crank and tangency rows of
    ``constraints.cell_margins._kernel`` (the same arithmetic; ``T .. Lv`` its platform constants): 0 with
    ``theta (6,)`` the cranks as the supervisor reads them, or 1 (out of reach, crank range or tangency)."""
    lim, tmin = C[C_LIM], C[C_TMIN]
    x0, y0, z0 = x[6], x[7], x[8]
    ca_, sa, cb, sb = math.cos(x[9]), math.sin(x[9]), math.cos(x[10]), math.sin(x[10])
    cg, sg = math.cos(x[11]), math.sin(x[11])
    r00, r01, r02 = ca_ * cb, ca_ * sb * sg - sa * cg, ca_ * sb * cg + sa * sg
    r10, r11, r12 = sa * cb, sa * sb * sg + ca_ * cg, sa * sb * cg - ca_ * sg
    r20, r21, r22 = -sb, cb * sg, cb * cg
    mx = 0.0
    mn = math.inf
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
            return 1
        sq = math.sqrt(D)
        s = br[i]
        S = p * dz + s * xx * sq
        Cc = p * xx - s * dz * sq
        th = math.atan2(S * co[i] - Cc * so[i], Cc * co[i] + S * so[i])
        theta[i] = (th + lim) - lim             # the supervisor's crank_i_lower - theta_limit
        mx = max(mx, abs(theta[i]))
        mn = min(mn, sq / Lv[i] - tmin)
    if mx > C[C_THLIM] + _TOL or mn < -_TOL:
        return 1
    return 0


def _post_kernel(off, k, PC, B, I):  # noqa: ANN001, ANN202, E741
    """The rest of the cycle after the mover (see the module docstring).

    ``off (6,)`` the mover's offset; ``k`` the cycle's plan sample (the command is for the next, ``kn``);
    ``PC`` the plan table; ``B`` the buffer of constants, state and scratch (see :data:`O_ST` ...: the
    corrector's and the supervisor's rows, the estimators' bias buffers ``ToolFrameEstimator._E``, advanced
    here, the compensation's ``Rz(phi) T_top_mandrel`` of the spindle angle in ``O_PHIA``, updated here, the
    last commanded ``T_world_top``, the correction, the last safe flange target, the IK's and the serial
    check's constants, the platform constants of the supervisor's CellMargins kernel, the estimators' command
    histories); ``I`` the histories' cycles. The cycle's time, spindle and "cranks measured" are the ones
    :func:`_pre_kernel` wrote into ``B`` this cycle.

    Returns 0 (committed: also the last good read's time, cycle and spindle), 1 (the platform pose is not the
    common case: nothing written), 2 (the serial target failed a check or is not rigid: the platform's
    history entry of cycle ``k``, the estimators' applied biases at ``k + 1`` and the spindle rotation are
    written, which the reference path computes again, to the same values)."""
    C = B[0:C_SIZE]
    st = B[O_ST:O_ST + 6 * ST_ROWS].reshape((ST_ROWS, 6))
    sup = B[O_SUP:O_SUP + 24].reshape((4, 6))
    pE = B[O_PE:O_PE + 23]
    sE = B[O_SE:O_SE + 23]
    RzT = B[O_RZT:O_RZT + 16].reshape((4, 4))
    phiA = B[O_PHIA:O_PHIA + 1]
    W4 = B[O_W4:O_W4 + 80].reshape((5, 4, 4))
    corr = B[O_CORR:O_CORR + 6]
    T_rf = B[O_TRFN:O_TRFN + 16].reshape((4, 4))
    xs = B[O_XS:O_XS + 43]
    sc = B[O_SC:O_SC + 62]
    margs = B[O_MARGS:O_MARGS + 90].reshape((6, 15))
    qs = B[O_QS:O_QS + 48].reshape((8, 6))
    cost = B[O_COST:O_COST + 8]
    kc = B[int(B[B_OKC]):int(B[B_OKC]) + int(B[B_NKC])]
    H, Hs = int(B[B_H]), int(B[B_HS])
    o, os_ = int(B[B_OHIST]), int(B[B_OSHIST])
    hist = B[o:o + 16 * H].reshape((H, 4, 4))
    shist = B[os_:os_ + 16 * Hs].reshape((Hs, 4, 4))
    hk, shk = I[0:H], I[H:H + Hs]
    n = int(B[B_N])
    kn = min(k + 1, n - 1)
    cycles = max(k - int(B[B_KGOOD]), 1)
    has_th = B[B_HASTH] != 0.0
    phi = B[B_PHI]
    row = PC[kn]
    pose = xs[0:6]
    theta = xs[6:12]
    at_plan = True
    for i in range(6):
        if off[i] != 0.0:
            at_plan = False
    T_plan = row[PC_TPLAN:PC_TPLAN + 16].reshape((4, 4))
    if at_plan:
        if row[PC_OK] == 0.0:
            return 1
        for i in range(6):
            pose[i] = row[PC_POSE + i]
            theta[i] = row[PC_TL + i]
    else:
        # SafetySupervisor._platform_static of plan.pose[kn] composed with the offset
        _compose(T_plan, off, W4[0], W4[1], pose)
        s = 0.0
        for i in range(6):
            s += pose[i]
        if not math.isfinite(s):
            return 1
        x = xs[30:43]
        for i in range(6):
            x[6 + i] = pose[i]
        if _platform(x, margs[:, 0:3], margs[:, 3:6], margs[:, 6:9], margs[:, 9], margs[:, 10], margs[:, 11],
                     margs[:, 12], margs[:, 13], margs[:, 14], C, theta):
            return 1
    step = C[C_CRATE] * cycles + _TOL
    mx = 0.0
    for i in range(6):
        mx = max(mx, abs(theta[i] - sup[SUP_THETA, i]))
    if mx > step:
        return 1
    # the platform command: its offset and frame, recorded in the platform estimator's history
    offn = xs[12:18]
    T_wt = W4[2]
    if at_plan:
        for i in range(6):
            offn[i] = row[PC_OFF + i]
        for i in range(4):
            for j in range(4):
                T_wt[i, j] = row[PC_TWT + 4 * i + j]
    else:
        _relative(T_plan, pose, W4[0], W4[1], offn)        # W4[0] = T(pose)
        _mm(C[C_TWP:C_TWP + 16].reshape((4, 4)), W4[0], T_wt, 4)
    H = hk.shape[0]
    hist[k % H] = T_wt
    hk[k % H] = k
    # the flange target for the platform just commanded
    T_pl = row[PC_TRF:PC_TRF + 16].reshape((4, 4))
    if C[C_COMP] != 0.0:
        # OnlineCorrector._flange_target: the estimators' applied biases, the spindle angle, the target
        _advance(pE, C[C_PRATE:C_PRATE + 6], k + 1)
        ph = phi + (PC[k, PC_PHISTEP] if kn > k else 0.0)
        if ph != phiA[0]:
            Rz = W4[0]
            for i in range(4):
                for j in range(4):
                    Rz[i, j] = 1.0 if i == j else 0.0
            c, s = math.cos(ph), math.sin(ph)
            Rz[0, 0] = c
            Rz[0, 1] = -s
            Rz[1, 0] = s
            Rz[1, 1] = c
            _mm(Rz, C[C_TTM:C_TTM + 16].reshape((4, 4)), RzT, 4)
            phiA[0] = ph
        _advance(sE, C[C_SRATEB:C_SRATEB + 6], kn)
        Tm = hist[_model(hk, k + 1 - int(C[C_DELAY]))]
        smode = 0
        for i in range(6):
            if sE[i] != 0.0:
                smode = 2 if sE[22] != 0.0 else 1
        _flange(Tm, pE[0:6], 1 if pE[22] != 0.0 else 0, pE[12:21].reshape((3, 3)),
                C[C_TRW:C_TRW + 16].reshape((4, 4)), RzT,
                row[PC_PSI:PC_PSI + 16].reshape((4, 4)), row[PC_PSIRF:PC_PSIRF + 16].reshape((4, 4)),
                C[C_TRFL:C_TRFL + 16].reshape((4, 4)), sE[0:6], smode, sE[12:21].reshape((3, 3)), T_pl,
                W4[0], W4[1], W4[3], T_rf, corr)
    else:
        for i in range(4):
            for j in range(4):
                T_rf[i, j] = T_pl[i, j]
        _corr_k(T_rf, T_pl, W4[3], corr)
    q_out, J_out = xs[18:24], xs[24:30]
    if _serial(T_rf, kc, sup[SUP_Q], qs, cost, q_out, sc, sup[SUP_J], cycles, J_out):
        return 2
    # commit: the safe pair, the supervisor's last pair (its J: the caller's, with numpy), the serial
    # history, the last good read
    for i in range(6):
        st[ST_SAFE_POSE, i] = pose[i]
        st[ST_SAFE_OFF, i] = offn[i]
        st[ST_SAFE_TH, i] = theta[i]
        sup[SUP_Q, i] = q_out[i]
        sup[SUP_POSE, i] = pose[i]
        sup[SUP_THETA, i] = theta[i]
        st[ST_J_GOOD, i] = st[ST_J, i]
        st[ST_Q_GOOD, i] = st[ST_Q, i]
        if has_th:
            st[ST_TH_GOOD, i] = st[ST_THETA, i]
    if C[C_JFAST] != 0.0:
        _matvec(C, sup[SUP_Q], sup[SUP_J])
    Hs = shk.shape[0]
    _mm(T_rf, C[C_TFR:C_TFR + 16].reshape((4, 4)), shist[k % Hs], 4)
    shk[k % Hs] = k
    for i in range(4):
        for j in range(4):
            W4[4, i, j] = T_wt[i, j]
            B[O_TRF + 4 * i + j] = T_rf[i, j]
    B[B_TGOOD] = B[B_T]
    B[B_KGOOD] = k
    B[B_SINCE] = 0.0
    B[B_PHIGOOD] = phi
    return 0


_KERNELS: tuple | None = None


def fast_cycle_kernels() -> tuple | None:
    """``(pre, post, pre_est, estimate)`` compiled (once per process, cached on disk), or ``None`` without
    numba; ``post`` and ``estimate`` are the entry points of their one signature (arguments exactly
    ``(float64[::1], int, float64[:, ::1], float64[::1], int64[::1])`` and ``(float64[::1], int64[::1],
    int)``: no other types)."""
    global _KERNELS, _mm, _flange, _serial, _relative, _model, _corr_k, _advance, _matvec, _compose, _bias, \
        _platform, _pre, _est, _pft
    if _KERNELS is None:
        from . import compensation, scalar, supervisor

        fl = compensation._flange_fast()
        pk = scalar._pose_kernels() if fl is not None else None
        sk = supervisor._serial_fast() if fl is not None else None
        adv = compensation._advance_fast() if fl is not None else None
        if fl is None or pk is None or sk is None or adv is None:
            return None
        import numba

        jit = numba.njit(cache=True, fastmath=False)
        _mm, _flange, _serial, _compose, _relative = compensation._mm, fl, sk, pk[0], pk[1]
        _pft = scalar._pft
        _platform = jit(_platform_kernel)
        _advance, _matvec = adv, jit(_matvec_k)
        _corr_k, _model, _bias = compensation._pose_err, compensation._slot, compensation._bias
        _pre, _est = jit(_pre_kernel), jit(_estimate_kernel)
        post = jit(_post_kernel)
        # the post and estimate calls take only the corrector's own arrays (float64 / int64, C-contiguous, its
        # int cycle): their one compiled signature's entry point, without the dispatcher's type matching
        # (~0.5 us a call); the plausibility calls take the measurement's arrays and keep the dispatcher
        from numba import types

        f1, i1 = types.Array(types.float64, 1, "C"), types.Array(types.int64, 1, "C")
        f2 = types.Array(types.float64, 2, "C")
        try:
            post_ep, est_ep = post.compile((f1, types.int64, f2, f1, i1)), _est.compile((f1, i1, types.int64))
        except Exception:                 # noqa: BLE001 - another numba: the dispatchers
            post_ep, est_ep = post, _est
        _KERNELS = (_pre, post_ep, jit(_pre_est_kernel), est_ep)
    return _KERNELS
