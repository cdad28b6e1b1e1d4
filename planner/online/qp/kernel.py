"""Compiled hot path of the online QP: the linearisation and the fill of ``q, l, u, Ax`` as two scalar kernels
(numba, ``cache=True``, compiled lazily once per process; the pattern of :mod:`constraints.cell_margins`).

The reference definitions stay where they are: :meth:`QpOffsets.linearise_reference` (pinocchio, the
platform columns, :class:`constraints.cell_margins.CellMargins`) and the task/limit classes' ``linear``,
``values`` and ``bounds`` (:meth:`QpProblem.fill_reference`); the kernels are tested equal to them
(``tests/test_online_qp_kernel.py``), so a change of a row's meaning there shows up as a failing test.

:func:`linearise_kernel` — the roller frame's forward kinematics and geometric Jacobian of the serial arm
(the pinocchio model's joint placements, revolute z joints; the Jacobian's columns ``[z_i x (p - o_i); z_i]``
in robot-base axes, pinocchio's ``LOCAL_WORLD_ALIGNED``), the serial tool's applied bias, the platform
columns, the relative-pose error (and the spindle's planned step), the shoulder index, the reference step
``dq_ref`` and the crank/tangency rows copied from one ``CellMargins`` evaluation.

:func:`fill_kernel` — the rows of :func:`planner.online.qp.problem.build_qp`'s nine limits in their order,
the L1 slacks' sides, the tasks' linear terms, everything scaled to rates (``1 / dt``) and clipped to OSQP's
infinity; and their equilibrated copies (the set-up's constant equilibration factors), as OSQP gets them.

Around them, so that ``QpOffsets.decide`` makes two compiled calls a cycle besides OSQP's:
:func:`decide_linearise_kernel` (the serial estimator's advance and applied bias, then
:func:`linearise_fill_kernel`: :func:`linearise_packed_kernel` — the last step, ``CellMargins``' rows, then
:func:`linearise_kernel` —, then :func:`fill_kernel`) and :func:`solve_output_kernel` (:func:`unscale_kernel`:
OSQP's solution to the increments, then :func:`decide_output_kernel`: the step, the target's offset and its
rates); their ``*_based_kernel`` forms read the corrector's inputs from the one array that owns them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["CTX_LAYOUT", "CTX_SIZE", "OUT_LAYOUT", "OUT_SIZE", "decide_kernel", "decide_output_kernel",
           "fill_kernel", "interior", "interior_kernel", "kernels", "linearise_kernel",
           "decide_linearise", "decide_linearise_based_kernel", "decide_linearise_kernel", "solve_output",
           "solve_output_based_kernel", "solve_output_kernel",
           "linearise_fill", "linearise_fill_kernel", "linearise_packed", "linearise_packed_kernel",
           "margins_views", "pack_margins", "problem_views",
           "numba_available", "output_kernel", "output_kernels",
           "rate_kernel", "solution_kernel", "unscale_kernel"]

INF = 1e30
"""OSQP's infinity (as the limits write it)."""

CTX_LAYOUT = (("relative_jacobian", 0, (6, 12)), ("relative_error", 72, (6,)),
              ("shoulder_gradient", 78, (6,)), ("shoulder_distance", 84, (1,)),
              ("crank_jacobian", 85, (6, 6)), ("leg_tangency", 121, (6,)),
              ("leg_tangency_gradient", 127, (6, 6)), ("dq_ref", 163, (6,)), ("pose_plan", 169, (6,)),
              ("dp_plan", 175, (6,)), ("dp_plan_prev", 181, (6,)), ("dp_prev", 187, (6,)))
"""The kernels' context buffer ``W (193,)``: (field of :class:`planner.online.qp.QpContext`, offset, shape);
``shoulder_distance`` is its float's copy."""
CTX_SIZE = 193


def _view(a, o, shape):  # noqa: ANN001, ANN201
    """``a``'s elements from flat index ``o`` on as an array of ``shape`` (C order, a view; ``a``
    C-contiguous). Compiled (:func:`_register_view`): a view on the data pointer, without numba's
    ``reshape`` (~70 ns a call, a C helper) or a reference count; the size is checked."""
    n = 1
    for d in shape:
        n *= d
    return a.reshape(-1)[o:o + n].reshape(shape)


_VIEW_REGISTERED = False


def _register_view() -> None:
    """Register the compiled :func:`_view` (numba's ``carray`` on a pointer into a C-contiguous float64
    array), once, before the kernels that call it are compiled."""
    global _VIEW_REGISTERED
    if _VIEW_REGISTERED:
        return
    import numba
    from numba import types
    from numba.extending import intrinsic, overload
    from numba.np.arrayobj import make_array

    @intrinsic
    def _ptr(typingctx, a, o):  # noqa: ANN001, ANN202, ARG001
        if not (isinstance(a, types.Array) and a.layout == "C" and a.dtype == types.float64
                and isinstance(o, types.Integer)):
            return None
        sig = types.CPointer(types.float64)(a, o)

        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
            ary = make_array(signature.args[0])(context, builder, args[0])
            return builder.gep(ary.data, [args[1]])

        return sig, codegen

    @overload(_view, inline="always")
    def _view_compiled(a, o, shape):  # noqa: ANN001, ANN202, ARG001
        # one impl per rank, the size without a loop: a loop-carried variable in an inlined impl trips
        # numba's SSA check (NumbaIRAssumptionWarning at compile time)
        nd = len(shape)
        if nd == 2:
            def impl(a, o, shape):  # noqa: ANN001, ANN202
                if o < 0 or o + shape[0] * shape[1] > a.size:
                    raise IndexError("_view: out of the array")
                return numba.carray(_ptr(a, o), shape)
        elif nd == 3:
            def impl(a, o, shape):  # noqa: ANN001, ANN202
                if o < 0 or o + shape[0] * shape[1] * shape[2] > a.size:
                    raise IndexError("_view: out of the array")
                return numba.carray(_ptr(a, o), shape)
        else:
            return None
        return impl

    _VIEW_REGISTERED = True


def ctx_views(W):  # noqa: ANN001, ANN201
    """The context buffer ``W (193,)`` as its twelve views, in :data:`CTX_LAYOUT`'s order."""
    return (_view(W, 0, (6, 12)), W[72:78], W[78:84], W[84:85], _view(W, 85, (6, 6)), W[121:127],
            _view(W, 127, (6, 6)), W[163:169], W[169:175], W[175:181], W[181:187], W[187:193])


_views = ctx_views   # compiled by kernels() before the kernels that call it

LIN_CONSTANTS = "PL (6 x 4 x 4) | M_tool (4 x 4) | T_pr (4 x 4) | arm (6) | gain | ic | it"
""":func:`linearise_kernel`'s constants ``C (137,)``, flat in this order."""
PLAN_TABLE = "T_top_mandrel psi (16) | phi | q_ref (6) | q_ref step (6) | pose (6) | pose step (6)"
""":func:`linearise_kernel`'s plan table ``PT (N, 41)``, per sample in this order."""


# numba types the arguments from the call (float64 arrays, ints and floats): ANN001 waived on the line
def linearise_kernel(q, pose, phi, k, kn, B, has_bias, C, PT, mval, mgrad, m_ok, W) -> int:  # noqa: ANN001
    """Fill the context arrays of one cycle (see the module docstring) in ``W`` (:data:`CTX_LAYOUT`); ``C``
    the constants (:data:`LIN_CONSTANTS`), ``PT`` the plan's table (a row per sample, :data:`PLAN_TABLE`);
    returns 0. (Packed: a compiled call costs ~0.25 us per argument.)"""
    PL = _view(C, 0, (6, 4, 4))
    M_tool = _view(C, 96, (4, 4))
    T_pr = _view(C, 112, (4, 4))
    arm = C[128:134]
    gain = C[134]
    ic, it = int(C[135]), int(C[136])
    Jr, err, sgrad, scal, crank_jac, tang, tang_grad, dq_ref, pose_plan, dp_plan, dp_plan_prev, _ = _views(W)
    # ---- serial FK: T = prod_i PL_i Rz(q_i); joint i's axis z_i and origin o_i in the robot base
    t00, t01, t02, t03 = 1.0, 0.0, 0.0, 0.0
    t10, t11, t12, t13 = 0.0, 1.0, 0.0, 0.0
    t20, t21, t22, t23 = 0.0, 0.0, 1.0, 0.0
    zs = np.empty((6, 3))
    os_ = np.empty((6, 3))
    for i in range(6):
        P = PL[i]
        n00 = t00 * P[0, 0] + t01 * P[1, 0] + t02 * P[2, 0]
        n01 = t00 * P[0, 1] + t01 * P[1, 1] + t02 * P[2, 1]
        n02 = t00 * P[0, 2] + t01 * P[1, 2] + t02 * P[2, 2]
        n03 = t00 * P[0, 3] + t01 * P[1, 3] + t02 * P[2, 3] + t03
        n10 = t10 * P[0, 0] + t11 * P[1, 0] + t12 * P[2, 0]
        n11 = t10 * P[0, 1] + t11 * P[1, 1] + t12 * P[2, 1]
        n12 = t10 * P[0, 2] + t11 * P[1, 2] + t12 * P[2, 2]
        n13 = t10 * P[0, 3] + t11 * P[1, 3] + t12 * P[2, 3] + t13
        n20 = t20 * P[0, 0] + t21 * P[1, 0] + t22 * P[2, 0]
        n21 = t20 * P[0, 1] + t21 * P[1, 1] + t22 * P[2, 1]
        n22 = t20 * P[0, 2] + t21 * P[1, 2] + t22 * P[2, 2]
        n23 = t20 * P[0, 3] + t21 * P[1, 3] + t22 * P[2, 3] + t23
        zs[i, 0], zs[i, 1], zs[i, 2] = n02, n12, n22
        os_[i, 0], os_[i, 1], os_[i, 2] = n03, n13, n23
        c, s = math.cos(q[i]), math.sin(q[i])
        t00, t01, t02, t03 = n00 * c + n01 * s, n01 * c - n00 * s, n02, n03
        t10, t11, t12, t13 = n10 * c + n11 * s, n11 * c - n10 * s, n12, n13
        t20, t21, t22, t23 = n20 * c + n21 * s, n21 * c - n20 * s, n22, n23
    M = M_tool
    r00 = t00 * M[0, 0] + t01 * M[1, 0] + t02 * M[2, 0]
    r01 = t00 * M[0, 1] + t01 * M[1, 1] + t02 * M[2, 1]
    r02 = t00 * M[0, 2] + t01 * M[1, 2] + t02 * M[2, 2]
    px = t00 * M[0, 3] + t01 * M[1, 3] + t02 * M[2, 3] + t03
    r10 = t10 * M[0, 0] + t11 * M[1, 0] + t12 * M[2, 0]
    r11 = t10 * M[0, 1] + t11 * M[1, 1] + t12 * M[2, 1]
    r12 = t10 * M[0, 2] + t11 * M[1, 2] + t12 * M[2, 2]
    py = t10 * M[0, 3] + t11 * M[1, 3] + t12 * M[2, 3] + t13
    r20 = t20 * M[0, 0] + t21 * M[1, 0] + t22 * M[2, 0]
    r21 = t20 * M[0, 1] + t21 * M[1, 1] + t22 * M[2, 1]
    r22 = t20 * M[0, 2] + t21 * M[1, 2] + t22 * M[2, 2]
    pz = t20 * M[0, 3] + t21 * M[1, 3] + t22 * M[2, 3] + t23
    # ---- the Jacobian (model's roller frame, robot-base axes), rotated into the platform base
    R = T_pr
    for i in range(6):
        zx, zy, zz = zs[i, 0], zs[i, 1], zs[i, 2]
        dx, dy, dz = px - os_[i, 0], py - os_[i, 1], pz - os_[i, 2]
        vx, vy, vz = zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx
        for a in range(3):
            Jr[a, i] = R[a, 0] * vx + R[a, 1] * vy + R[a, 2] * vz
            Jr[3 + a, i] = R[a, 0] * zx + R[a, 1] * zy + R[a, 2] * zz
    # ---- the serial tool's applied bias (B = the bias applied to the identity: [R_b, b])
    if has_bias:
        b00 = B[0, 0] * r00 + B[0, 1] * r10 + B[0, 2] * r20
        b01 = B[0, 0] * r01 + B[0, 1] * r11 + B[0, 2] * r21
        b02 = B[0, 0] * r02 + B[0, 1] * r12 + B[0, 2] * r22
        b10 = B[1, 0] * r00 + B[1, 1] * r10 + B[1, 2] * r20
        b11 = B[1, 0] * r01 + B[1, 1] * r11 + B[1, 2] * r21
        b12 = B[1, 0] * r02 + B[1, 1] * r12 + B[1, 2] * r22
        b20 = B[2, 0] * r00 + B[2, 1] * r10 + B[2, 2] * r20
        b21 = B[2, 0] * r01 + B[2, 1] * r11 + B[2, 2] * r21
        b22 = B[2, 0] * r02 + B[2, 1] * r12 + B[2, 2] * r22
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = b00, b01, b02, b10, b11, b12, b20, b21, b22
        px, py, pz = px + B[0, 3], py + B[1, 3], pz + B[2, 3]
    # ---- the roller in the platform base: T_pro = T_pr T_roller
    a00 = R[0, 0] * r00 + R[0, 1] * r10 + R[0, 2] * r20
    a01 = R[0, 0] * r01 + R[0, 1] * r11 + R[0, 2] * r21
    a02 = R[0, 0] * r02 + R[0, 1] * r12 + R[0, 2] * r22
    a10 = R[1, 0] * r00 + R[1, 1] * r10 + R[1, 2] * r20
    a11 = R[1, 0] * r01 + R[1, 1] * r11 + R[1, 2] * r21
    a12 = R[1, 0] * r02 + R[1, 1] * r12 + R[1, 2] * r22
    a20 = R[2, 0] * r00 + R[2, 1] * r10 + R[2, 2] * r20
    a21 = R[2, 0] * r01 + R[2, 1] * r11 + R[2, 2] * r21
    a22 = R[2, 0] * r02 + R[2, 1] * r12 + R[2, 2] * r22
    qx = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + R[0, 3]
    qy = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + R[1, 3]
    qz = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + R[2, 3]
    # ---- shoulder index |a1 + cos t2 u - sin t2 v| and its gradient (ArmFactors.shoulder_into)
    t2, t3 = q[1] + arm[4], q[2] + arm[5]
    c2, s2, c3, s3 = math.cos(t2), math.sin(t2), math.cos(t3), math.sin(t3)
    dv3 = arm[2] * c3 - arm[3] * s3
    u = arm[1] + dv3
    v = arm[2] * s3 + arm[3] * c3
    sh = arm[0] + c2 * u - s2 * v
    sg = 1.0 if sh >= 0.0 else -1.0
    sgrad[0] = sgrad[3] = sgrad[4] = sgrad[5] = 0.0
    sgrad[1] = sg * (-s2 * u - c2 * v)
    sgrad[2] = sg * (-c2 * v - s2 * dv3)
    scal[0] = sg * sh
    # ---- platform columns: -I for the position, [skew(r_top) E; -E] for the Euler angles
    x0, y0, z0 = pose[0], pose[1], pose[2]
    ca, sa, cb, sb = math.cos(pose[3]), math.sin(pose[3]), math.cos(pose[4]), math.sin(pose[4])
    cg, sgm = math.cos(pose[5]), math.sin(pose[5])
    r0, r1, r2 = qx - x0, qy - y0, qz - z0
    e20, e21, e22 = ca * cb, sa * cb, -sb
    for a in range(6):
        for b in range(6, 12):
            Jr[a, b] = 0.0
    Jr[0, 6] = Jr[1, 7] = Jr[2, 8] = Jr[5, 9] = -1.0
    Jr[0, 9], Jr[0, 10], Jr[0, 11] = r1, -r2 * ca, r1 * e22 - r2 * e21
    Jr[1, 9], Jr[1, 10], Jr[1, 11] = -r0, -r2 * sa, r2 * e20 - r0 * e22
    Jr[2, 10], Jr[2, 11] = r0 * ca + r1 * sa, r0 * e21 - r1 * e20
    Jr[3, 10], Jr[3, 11] = sa, -e20
    Jr[4, 10], Jr[4, 11] = -ca, -e21
    Jr[5, 11] = -e22
    # ---- relative pose error to psi(k+1) in platform-base axes: T_tgt = T_top Rz(phi) T_tm_psi[kn]
    u00, u01, u02 = ca * cb, ca * sb * sgm - sa * cg, ca * sb * cg + sa * sgm
    u10, u11, u12 = sa * cb, sa * sb * sgm + ca * cg, sa * sb * cg - ca * sgm
    u20, u21, u22 = -sb, cb * sgm, cb * cg
    cp, sp = math.cos(phi), math.sin(phi)
    W4 = _view(PT, kn * PT.shape[1], (4, 4))
    g = np.empty((3, 4))
    for b in range(4):
        w0 = cp * W4[0, b] - sp * W4[1, b]
        w1 = sp * W4[0, b] + cp * W4[1, b]
        w2 = W4[2, b]
        g[0, b] = u00 * w0 + u01 * w1 + u02 * w2
        g[1, b] = u10 * w0 + u11 * w1 + u12 * w2
        g[2, b] = u20 * w0 + u21 * w1 + u22 * w2
    g[0, 3] += x0
    g[1, 3] += y0
    g[2, 3] += z0
    # rot_log(R_tgt R_pro^T)
    m00 = g[0, 0] * a00 + g[0, 1] * a01 + g[0, 2] * a02
    m01 = g[0, 0] * a10 + g[0, 1] * a11 + g[0, 2] * a12
    m02 = g[0, 0] * a20 + g[0, 1] * a21 + g[0, 2] * a22
    m10 = g[1, 0] * a00 + g[1, 1] * a01 + g[1, 2] * a02
    m11 = g[1, 0] * a10 + g[1, 1] * a11 + g[1, 2] * a12
    m12 = g[1, 0] * a20 + g[1, 1] * a21 + g[1, 2] * a22
    m20 = g[2, 0] * a00 + g[2, 1] * a01 + g[2, 2] * a02
    m21 = g[2, 0] * a10 + g[2, 1] * a11 + g[2, 2] * a12
    m22 = g[2, 0] * a20 + g[2, 1] * a21 + g[2, 2] * a22
    v0, v1, v2 = m21 - m12, m02 - m20, m10 - m01
    s = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = max(-1.0, min(1.0, 0.5 * (m00 + m11 + m22 - 1.0)))
    th = math.atan2(s, c)
    f = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    w0, w1, w2 = f * v0, f * v1, f * v2
    e0, e1, e2 = g[0, 3] - qx, g[1, 3] - qy, g[2, 3] - qz
    dphi = PT[kn, 16] - phi
    if dphi != 0.0:
        # the roller moves relative to the mandrel by -(z x r_top, z) per unit spindle angle
        tx, ty, tz = qx - x0, qy - y0, qz - z0
        e0 += (u12 * tz - u22 * ty) * dphi
        e1 += (u22 * tx - u02 * tz) * dphi
        e2 += (u02 * ty - u12 * tx) * dphi
        w0 += u02 * dphi
        w1 += u12 * dphi
        w2 += u22 * dphi
    err[0], err[1], err[2], err[3], err[4], err[5] = e0, e1, e2, w0, w1, w2
    # ---- crank Jacobian and leg tangencies at the commanded pose (CellMargins' rows; kept if unreachable)
    if m_ok:
        for i in range(6):
            tang[i] = mval[it + i]
            for j in range(6):
                crank_jac[i, j] = mgrad[ic + 2 * i, 6 + j]
                tang_grad[i, j] = mgrad[it + i, 6 + j]
    # ---- the plan's samples and the serial joints' target step
    for j in range(6):
        pose_plan[j] = PT[kn, 29 + j]
        dp_plan[j] = PT[k, 35 + j]
        dp_plan_prev[j] = PT[k - 1, 35 + j] if k > 0 else 0.0
        dq_ref[j] = (PT[k, 17 + j] - q[j]) * gain + PT[k, 23 + j]
    return 0


def fill_kernel(
    W, J, q, theta_cmd, pose_cmd, wrist_side, FC, IC, qv, lu, Ax, sigma, qs, lus, Axs,  # noqa: ANN001
) -> int:
    """Fill ``qv``, ``lu = [l; u]`` (in rates), ``Ax`` and the slacks' sides ``sigma`` (see the module
    docstring), and their equilibrated copies ``qs = Fq qv``, ``lus = Flu lu`` (clipped to OSQP's infinity),
    ``Axs = Fa Ax`` (elementwise: :meth:`planner.online.qp.QpProblem.push`'s numpy twin); returns 0.

    ``W``: the context (:data:`CTX_LAYOUT`); ``FC = [V; S; Fq; Flu; Fa]`` (flat), ``IC = [dyn_pos;
    sigma_pos; soft_rows]`` (the state-dependent entries' positions in ``Ax``, the slacks' sides' positions,
    the soft rows).

    ``V (12, 6)``: serial box lo, hi; serial rate; crank rate, crank acceleration; platform box v, a; the
    tasks' ``-2 w`` (tracking, home), ``w_smooth``, ``w_rate``; the crank range rows' braking accelerations of
    the mover's axes; ``S``: wrist margin, elbow phase, lo, hi, shoulder margin, crank range limit, slack
    weight, ``1 / dt``, m (rows, the slacks' included), the first slack row, the crank's own braking
    acceleration, 1 if the crank range rows are braking-aware (else 0: the plain range)."""
    (Jr, err, sgrad, sdist, crank_jac, tang, tang_grad, dq_ref, pose_plan, dp_plan, dp_plan_prev,
     dp_prev) = _views(W)
    V = _view(FC, 0, (12, 6))
    S = FC[72:84]
    m = int(S[8])
    inv = S[7]
    nx, na = qv.shape[0], Ax.shape[0]
    Fq = FC[84:84 + nx]
    Flu = FC[84 + nx:84 + nx + 2 * m]
    Fa = FC[84 + nx + 2 * m:84 + nx + 2 * m + na]
    ns = sigma.shape[0]
    nd = IC.shape[0] - 2 * ns
    dyn_pos = IC[0:nd]
    sigma_pos = IC[nd:nd + ns]
    soft_rows = IC[nd + ns:nd + 2 * ns]
    # ---- Ax: the state-dependent entries in the limits' order (relative pose, shoulder, crank range,
    # crank rate, tangency)
    n = 0
    for a in range(6):
        for b in range(12):
            Ax[dyn_pos[n]] = Jr[a, b]
            n += 1
    Ax[dyn_pos[n]] = sgrad[1]
    Ax[dyn_pos[n + 1]] = sgrad[2]
    n += 2
    for _rep in range(2):
        for a in range(6):
            for b in range(6):
                Ax[dyn_pos[n]] = crank_jac[a, b]
                n += 1
    for a in range(6):
        for b in range(6):
            Ax[dyn_pos[n]] = tang_grad[a, b]
            n += 1
    # ---- bounds (lu[r] = l, lu[m + r] = u), rows in build_qp's order
    for i in range(6):
        lu[i] = err[i]                                        # relative pose: equality
        lu[m + i] = err[i]
        lu[6 + i] = V[0, i] - J[i]                            # serial box (soft)
        lu[m + 6 + i] = V[1, i] - J[i]
        lu[12 + i] = -V[2, i]                                 # serial rate
        lu[m + 12 + i] = V[2, i]
    if wrist_side > 0:
        lu[10] = max(lu[10], S[0] - J[4])
    else:
        lu[m + 10] = min(lu[m + 10], -S[0] - J[4])
    ea = q[2] + S[1]                                          # elbow
    lu[18] = S[2] - ea
    lu[m + 18] = S[3] - ea
    lu[19] = S[4] - sdist[0]                                  # shoulder
    lu[m + 19] = 1e30
    braking = S[11] > 0.0
    for i in range(6):
        lo = -S[5] - theta_cmd[i]                             # crank range
        hi = S[5] - theta_cmd[i]
        if braking:
            # braking-aware (CrankRangeLimit with dt): a step u towards a bound at distance d > 0 at most
            # a (sqrt(1 + 2 d / a) - 1), a = min(|Theta| a_box, a_crank); beyond it (d <= 0) the plain row
            ab = 0.0
            for j in range(6):
                ab += abs(crank_jac[i, j]) * V[11, j]
            ab = min(ab, S[10])
            d0, d1 = -lo, hi
            if d0 > 0.0:
                d0 = ab * (math.sqrt(1.0 + 2.0 * d0 / ab) - 1.0)
            if d1 > 0.0:
                d1 = ab * (math.sqrt(1.0 + 2.0 * d1 / ab) - 1.0)
            lo, hi = -d0, d1
        lu[20 + i] = lo
        lu[m + 20 + i] = hi
        p = 0.0                                               # crank rate and acceleration
        for j in range(6):
            p += crank_jac[i, j] * dp_prev[j]
        r, ac = V[3, i], V[4, i]
        lo_i, hi_i = max(p - ac, -r), min(p + ac, r)
        if lo_i > hi_i:
            lo_i = hi_i = min(max(p, -r), r)
        lu[26 + i] = lo_i
        lu[m + 26 + i] = hi_i
        lu[32 + i] = -tang[i]                                 # tangency
        lu[m + 32 + i] = 1e30
        prev_off = dp_prev[i] - dp_plan_prev[i]               # platform box
        lo = max(-V[5, i], prev_off - V[6, i])
        hi = min(V[5, i], prev_off + V[6, i])
        hi = max(hi, lo)
        lu[38 + i] = lo + dp_plan[i]
        lu[m + 38 + i] = hi + dp_plan[i]
    # ---- the slacks' sides: +1 (relax l) when -l <= u (l nearer the row's value)
    for j in range(ns):
        r = soft_rows[j]
        sg = math.copysign(1.0, lu[m + r] + lu[r])
        Ax[sigma_pos[j]] = sg
        sigma[j] = sg
    # ---- costs: the tasks' linear terms, the slacks' price; all in rates
    for i in range(6):
        qv[i] = (0.0 + V[7, i] * dq_ref[i]) * inv
        d = (pose_plan[i] - pose_cmd[i]) * V[8, i]
        t = (V[9, i] * dp_prev[i] + V[10, i] * dp_plan[i]) * -2.0
        qv[6 + i] = ((0.0 + d) + t) * inv
    for j in range(12, qv.shape[0]):
        qv[j] = S[6] * inv
    for r in range(2 * m):
        x = lu[r] * inv
        lu[r] = -INF if x < -INF else (INF if x > INF else x)
    s0 = int(S[9])
    for r in range(s0, m):
        lu[r] = 0.0
        lu[m + r] = INF
    for j in range(qv.shape[0]):
        qs[j] = qv[j] * Fq[j]
    for r in range(2 * m):
        x = lu[r] * Flu[r]
        lus[r] = -INF if x < -INF else (INF if x > INF else x)
    for p in range(Ax.shape[0]):
        Axs[p] = Ax[p] * Fa[p]
    return 0


# numba types the arguments from the call: ANN001 waived on the line
def output_kernel(x, ok, dp_prev, dp_prev2, pose_cmd, dp, tgt) -> int:  # noqa: ANN001
    """:meth:`QpOffsets.decide`'s step ``dp`` (the solution's, else the last one decayed by 0.9), the rates'
    history and the target pose ``pose_cmd + dp`` (the numpy twin in ``decide``); returns 0."""
    for j in range(6):
        d = x[6 + j] if ok else dp_prev[j] * 0.9
        dp[j] = d
        dp_prev2[j] = dp_prev[j]
        dp_prev[j] = d
        tgt[j] = pose_cmd[j] + d
    return 0


def rate_kernel(off, offset_cmd, inv_dt, vel_prev, vel, acc) -> float:  # noqa: ANN001
    """The target offset's rate and its change (per ``inv_dt``), ``vel_prev`` updated; returns ``max |off|``
    (NaN if any is)."""
    mx = 0.0
    for j in range(6):
        v = (off[j] - offset_cmd[j]) * inv_dt
        acc[j] = (v - vel_prev[j]) * inv_dt
        vel[j] = v
        vel_prev[j] = v
        a = abs(off[j])
        if not a <= mx:
            mx = a
    return mx


# numba types the arguments from the call: ANN001 waived on the line
def unscale_kernel(xs, D, dt, accept, xr, x, slack) -> bool:  # noqa: ANN001
    """:meth:`planner.online.qp.QpProblem.solve`'s numpy twin: the rates ``xr = D xs`` of OSQP's
    equilibrated solution ``xs``; if they are finite and ``accept``, the increments ``x = dt xr[:12]`` and
    ``slack = dt xr[12:]``; returns whether they are finite (the sum of their squares is)."""
    s = 0.0
    for j in range(xs.shape[0]):
        v = xs[j] * D[j]
        xr[j] = v
        s += v * v
    fin = math.isfinite(s)
    if fin and accept:
        nx = x.shape[0]
        for j in range(nx):
            x[j] = xr[j] * dt
        for j in range(slack.shape[0]):
            slack[j] = xr[nx + j] * dt
    return fin


# set by linearise_packed: the compiled CellMargins kernel (constraints.cell_margins), linearise_kernel
_cm: Any = None
_lin: Any = None

MARGINS_SHAPES = ((6, 6), (6,), (6,), (6,), (6, 3), (6, 3), (6, 3), (6,), (6,), (6,), (6,), (6,), (), (6,),
                  (), (7,), (3,), (3,), (3,))
"""The shapes of :meth:`constraints.cell_margins.CellMargins.kernel_constants` (``()``: a float) that
:func:`margins_views` unpacks from one flat array (:func:`pack_margins`)."""
MARGINS_SIZE = 162


def pack_margins(margs: tuple) -> np.ndarray | None:
    """``CellMargins.kernel_constants()`` flat, in :data:`MARGINS_SHAPES`' order (None: other shapes)."""
    if len(margs) != len(MARGINS_SHAPES) or any(np.shape(a) != sh for a, sh in zip(margs, MARGINS_SHAPES)):
        return None
    return np.concatenate([np.ravel(np.asarray(a, float)) for a in margs])


def margins_views(M):  # noqa: ANN001, ANN201
    """The inverse of :func:`pack_margins`: ``M (162,)`` as the kernel constants' tuple (views, floats)."""
    return (_view(M, 0, (6, 6)), M[36:42], M[42:48], M[48:54], _view(M, 54, (6, 3)),
            _view(M, 72, (6, 3)), _view(M, 90, (6, 3)), M[108:114], M[114:120], M[120:126],
            M[126:132], M[132:138], M[138], M[139:145], M[145], M[146:153], M[153:156], M[156:159],
            M[159:162])


_mviews: Any = None   # the compiled margins_views (set by linearise_packed)

LIN_SCRATCH = "x13 (13) | B (16) | last pose_cmd (6) | 1 if it is set | value (m) | gradient (m x 13)"
""":func:`linearise_packed_kernel`'s scratch and state ``X (36 + 14 m,)``, flat in this order (``m`` the
CellMargins rows)."""


def linearise_packed_kernel(q, pose, pose_cmd, phi, k, kn, has_bias, C, PT, X, W) -> int:  # noqa: ANN001
    """One cycle's linearisation in one call: the step commanded last cycle ``dp_prev = pose_cmd -`` the
    last call's ``pose_cmd`` (if there was one), :class:`constraints.cell_margins.CellMargins`' rows at
    ``x13`` with ``x13[6:12] = pose_cmd`` (if its sum is finite), then :func:`linearise_kernel` with ``m_ok``
    = they were evaluated and every leg is in reach. Packed (a compiled call costs ~0.25 us per argument,
    ~5 us for CellMargins' 19 constants): ``C = [linearise_kernel's C (137); pack_margins (162)]``, ``X``
    :data:`LIN_SCRATCH` (``B`` the serial bias as applied to the identity, ``[R_b, b]``)."""
    x13, B, prev = X[0:13], _view(X, 13, (4, 4)), X[29:35]
    m = (X.shape[0] - 36) // 14
    mval, mgrad = X[36:36 + m], _view(X, 36 + m, (m, 13))
    dp_prev = W[187:193]
    if X[35] != 0.0:
        for j in range(6):
            dp_prev[j] = pose_cmd[j] - prev[j]
    for j in range(6):
        prev[j] = pose_cmd[j]
    X[35] = 1.0
    s = 0.0
    for j in range(6):
        x13[6 + j] = pose_cmd[j]
        s += pose_cmd[j]
    m_ok = math.isfinite(s) and _cm(x13, mval, mgrad, *_mviews(C[137:299])) == 0
    return _lin(q, pose, phi, k, kn, B, has_bias, C, PT, mval, mgrad, m_ok, W)


def problem_views(P):  # noqa: ANN001, ANN201
    """:class:`planner.online.qp.QpProblem`'s one array ``P`` as its views ``(qv, lu, Ax, sigma, qs, lus,
    Axs)`` (the header ``P[0:4]`` = nx, m, the entries of ``A``, the slacks)."""
    nx, m, na, ns = int(P[0]), int(P[1]), int(P[2]), int(P[3])
    o = 4
    qv = P[o:o + nx]
    o += nx
    lu = P[o:o + 2 * m]
    o += 2 * m
    Ax = P[o:o + na]
    o += na
    sigma = P[o:o + ns]
    o += ns
    qs = P[o:o + nx]
    o += nx
    lus = P[o:o + 2 * m]
    o += 2 * m
    return qv, lu, Ax, sigma, qs, lus, P[o:o + na]


# set by linearise_fill: the compiled linearise_packed_kernel, problem_views, fill_kernel
_linp: Any = None
_pviews: Any = None
_fill: Any = None


def linearise_fill_kernel(
    q, pose, pose_cmd, phi, k, kn, has_bias, C, PT, X, W, J, theta_cmd, wrist_side, FC, IC, P,  # noqa: ANN001
) -> int:
    """:func:`linearise_packed_kernel` then :func:`fill_kernel` in one call (``J`` the controller joints,
    ``theta_cmd`` the cranks of ``pose_cmd``, ``wrist_side`` +-1; ``FC, IC, P``:
    :meth:`planner.online.qp.QpProblem.fill_arguments`); returns 0."""
    _linp(q, pose, pose_cmd, phi, k, kn, has_bias, C, PT, X, W)
    qv, lu, Ax, sigma, qs, lus, Axs = _pviews(P)
    return _fill(W, J, q, theta_cmd, pose_cmd, wrist_side, FC, IC, qv, lu, Ax, sigma, qs, lus, Axs)


# set by decide_linearise: the compiled estimator advance (planner.online.compensation._advance_kernel)
_advk: Any = None

DECIDE_CONSTANTS = ("C (299: linearise_packed_kernel's) | the serial bias rate (6) | FC (fill_kernel's) | "
                    "PT (N x 42: PLAN_TABLE's 41, the reference's wrist side)")
""":func:`decide_linearise_kernel`'s constants ``K``, flat in this order (``FC``'s size from ``P``'s header:
``84 + nx + 2 m + na``)."""


DECIDE_SCRATCH = ("X (LIN_SCRATCH) | W (CTX_LAYOUT, 193) | S (OUT_LAYOUT, 76) | the inputs' offsets in their "
                  "owner (7)")
""":func:`decide_linearise_kernel`'s and :func:`solve_output_kernel`'s scratch ``XW``, flat in this order;
the offsets (of ``q, J, pose, pose_cmd, theta_cmd, E, offset_cmd``) are the based kernels'."""
XW_TAIL = CTX_SIZE + 76 + 7


def decide_linearise_kernel(q, pose, pose_cmd, J, theta_cmd, E, phi, k, kn, K, IC, XW, P) -> int:  # noqa: ANN001
    """:meth:`QpOffsets.linearise` (``fill=True``) in one call: the serial estimator's advance to ``kn`` on
    its bias buffer ``E (23,)`` (``ToolFrameEstimator.advance``'s compiled kernel), the bias as applied to the
    identity ``B = [R_b, b]`` (``ToolFrameEstimator.apply_bias``), then :func:`linearise_fill_kernel` with
    ``has_bias`` = any applied bias and the reference's wrist side of ``kn``. Packed (a compiled call costs
    ~0.25 us per argument): ``K`` :data:`DECIDE_CONSTANTS`, ``XW`` :data:`DECIDE_SCRATCH`, ``P`` the problem's
    array (:func:`problem_views`); ``J`` the controller joints, ``theta_cmd`` the cranks of ``pose_cmd``.
    Returns 0."""
    nfc = 84 + int(P[0]) + 2 * int(P[1]) + int(P[2])
    o = 305 + nfc
    nt = (K.shape[0] - o) // 42
    PT = _view(K, o, (nt, 42))
    nX = XW.shape[0] - XW_TAIL
    X, W = XW[0:nX], XW[nX:nX + CTX_SIZE]
    _advk(E, K[299:305], kn)
    B = X[13:29]
    rot = E[22] != 0.0
    for i in range(3):
        for j in range(3):
            B[4 * i + j] = E[12 + 3 * i + j] if rot else (1.0 if i == j else 0.0)
        B[4 * i + 3] = 0.0 + E[i]
    B[12], B[13], B[14], B[15] = 0.0, 0.0, 0.0, 1.0
    has_bias = False
    for i in range(6):
        if E[i] != 0.0:
            has_bias = True
    _linp(q, pose, pose_cmd, phi, k, kn, has_bias, K[0:299], PT, X, W)
    qv, lu, Ax, sigma, qs, lus, Axs = _pviews(P)
    return _fill(W, J, q, theta_cmd, pose_cmd, PT[kn, 41], K[305:o], IC, qv, lu, Ax, sigma, qs, lus, Axs)


# set by solve_output: the compiled unscale_kernel and decide_output_kernel
_unsc: Any = None
_dout: Any = None


def decide_linearise_based_kernel(base, phi, k, kn, K, IC, XW, P) -> int:  # noqa: ANN001
    """:func:`decide_linearise_kernel` with its six inputs ``q, pose, pose_cmd, J, theta_cmd, E`` read from
    the one array that owns them, ``base``, at the offsets stored in ``XW`` (:data:`DECIDE_SCRATCH`): five
    arguments fewer to unbox."""
    n = XW.shape[0]
    o = XW[n - 7:n]
    oq, oj, op, oc, ot, oe = int(o[0]), int(o[1]), int(o[2]), int(o[3]), int(o[4]), int(o[5])
    return _dlin(base[oq:oq + 6], base[op:op + 6], base[oc:oc + 6], base[oj:oj + 6], base[ot:ot + 6],
                 base[oe:oe + 23], phi, k, kn, K, IC, XW, P)


def solve_output_kernel(xs, solved, Z, pose_cmd, offset_cmd, T_plan, kn, XW):  # noqa: ANN001, ANN201
    """:meth:`QpProblem.result` and :meth:`QpOffsets.decide`'s output in one call, for a status that needs no
    row check (solved, ``solved`` True, or not usable, False): :func:`unscale_kernel` of OSQP's solution
    ``xs`` (if solved) on ``Z = [D; xr; x; slack]`` (the problem's equilibration factors, rates, increments,
    slacks), then :func:`decide_output_kernel` with ``T_a = T_plan[kn]``, the context buffer ``W``'s
    ``dp_prev`` and ``dt = S[75]`` (``W``, ``S`` in ``XW``, :data:`DECIDE_SCRATCH`). Returns ``(ok, max
    |off|)``."""
    nx = xs.shape[0]
    n = XW.shape[0]
    W, S = XW[n - XW_TAIL:n - 83], XW[n - 83:n - 7]
    ok = False
    if solved:
        ok = _unsc(xs, Z[0:nx], S[75], True, Z[nx:2 * nx], Z[2 * nx:2 * nx + 12], Z[2 * nx + 12:3 * nx])
    return ok, _dout(Z[2 * nx:2 * nx + 12], ok, pose_cmd, offset_cmd, T_plan[kn], W[187:193], S)


def solve_output_based_kernel(xs, solved, Z, base, T_plan, kn, XW):  # noqa: ANN001, ANN201
    """:func:`solve_output_kernel` with ``pose_cmd`` and ``offset_cmd`` read from ``base`` at the offsets in
    ``XW`` (as :func:`decide_linearise_based_kernel`)."""
    n = XW.shape[0]
    oc, of = int(XW[n - 4]), int(XW[n - 1])
    return _sout(xs, solved, Z, base[oc:oc + 6], base[of:of + 6], T_plan, kn, XW)


INTERIOR_LAYOUT = ("F: 1 / Pd (nx) | C (12 x 12) | C Pd^-1 (12 x 12) | M (12 x 12) | r (12) | lam (12) | "
                   "v (m) | x (12); "
                   "I: nv | m_lim | A's indptr (nx + 1) | its indices (na) | row -> equality (m) | "
                   "equality -> row (12)")
""":func:`interior_kernel`'s constants and scratch, flat in this order (``Pd`` the equilibrated cost's
diagonal, ``nv`` = 12 the columns that are not slacks, ``m_lim`` the first slack bound row)."""
NE_MAX = 12


def interior_kernel(P, F, I, xs, y) -> bool:  # noqa: ANN001, E741
    """:meth:`planner.online.qp.QpProblem.interior_reference` compiled: on the equilibrated problem in ``P``
    (:func:`problem_views`: ``qs``, ``[ls; us]``, ``Axs``) the minimiser of the cost (diagonal ``Pd``) subject
    to the equality rows ``C`` (``l == u``) alone, the slacks at zero, by the Cholesky factor of
    ``C Pd^-1 C'``;
    True if it holds every other row, with the solution in ``xs (nx,)`` and the multipliers (OSQP's sign: the
    Lagrangian's ``+ y' A x``) in ``y (m,)``; False (nothing usable written) if a row is violated, a slack's
    price is negative, an equality row holds a slack or the equalities are degenerate."""
    nx, m = int(P[0]), int(P[1])
    _qv, _lu, _Ax, _sg, qs, lus, Axs = _pviews(P)
    nv, m_lim = I[0], I[1]
    indptr = I[2:2 + nx + 1]
    o = 3 + nx
    na = indptr[nx]
    indices = I[o:o + na]
    eqi = I[o + na:o + na + m]
    eqr = I[o + na + m:o + na + m + NE_MAX]
    ipd = F[0:nx]
    C = _view(F, nx, (NE_MAX, NE_MAX))
    Cp = _view(F, nx + NE_MAX * NE_MAX, (NE_MAX, NE_MAX))
    M = _view(F, nx + 2 * NE_MAX * NE_MAX, (NE_MAX, NE_MAX))
    o = nx + 3 * NE_MAX * NE_MAX
    r, lam = F[o:o + NE_MAX], F[o + NE_MAX:o + 2 * NE_MAX]
    v, x = F[o + 2 * NE_MAX:o + 2 * NE_MAX + m], F[o + 2 * NE_MAX + m:o + 3 * NE_MAX + m]
    ne = 0
    for i in range(m):
        if lus[i] == lus[m + i]:
            if ne == NE_MAX:
                return False
            eqi[i] = ne
            eqr[ne] = i
            ne += 1
        else:
            eqi[i] = -1
    for j in range(nv, nx):
        if not qs[j] >= 0.0:
            return False
        for k in range(indptr[j], indptr[j + 1]):
            if eqi[indices[k]] >= 0:
                return False
    for a in range(ne):
        for j in range(nv):
            C[a, j] = 0.0
    for j in range(nv):
        for k in range(indptr[j], indptr[j + 1]):
            e = eqi[indices[k]]
            if e >= 0:
                C[e, j] = Axs[k]
    for a in range(ne):                 # M = C Pd^-1 C', r = -(l_eq + C Pd^-1 q)
        s = lus[eqr[a]]
        for j in range(nv):
            cp = C[a, j] * ipd[j]
            Cp[a, j] = cp
            s += cp * qs[j]
        r[a] = -s
        for b in range(a + 1):
            s = 0.0
            for j in range(nv):
                s += Cp[a, j] * C[b, j]
            M[a, b] = s
    for a in range(ne):                 # Cholesky, lower, in place
        s = M[a, a]
        for c in range(a):
            s -= M[a, c] * M[a, c]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        M[a, a] = d
        for b in range(a + 1, ne):
            s = M[b, a]
            for c in range(a):
                s -= M[b, c] * M[a, c]
            M[b, a] = s / d
    for a in range(ne):                 # L z = r
        s = r[a]
        for c in range(a):
            s -= M[a, c] * lam[c]
        lam[a] = s / M[a, a]
    for a in range(ne - 1, -1, -1):     # L' lam = z
        s = lam[a]
        for c in range(a + 1, ne):
            s -= M[c, a] * lam[c]
        lam[a] = s / M[a, a]
    for i in range(m):
        v[i] = 0.0
    for j in range(nv):
        s = qs[j]
        for a in range(ne):
            s += C[a, j] * lam[a]
        xj = -s * ipd[j]
        for k in range(indptr[j], indptr[j + 1]):
            v[indices[k]] += Axs[k] * xj
        x[j] = xj
    for i in range(m):
        if eqi[i] < 0 and not (lus[i] <= v[i] <= lus[m + i]):
            return False
    for j in range(nv):
        xs[j] = x[j]
    for j in range(nv, nx):
        xs[j] = 0.0
    for i in range(m):
        y[i] = 0.0
    for a in range(ne):
        y[eqr[a]] = lam[a]
    for j in range(nv, nx):              # s_j >= 0 active: its bound row's multiplier pays the price
        for k in range(indptr[j], indptr[j + 1]):
            if indices[k] >= m_lim:
                y[indices[k]] = -qs[j] / Axs[k]
    return True


# set by decide_kernel: the compiled PoseAlgebra.relative (planner.online.scalar), output_kernel, rate_kernel
_rel: Any = None
_step: Any = None
_rate: Any = None


def decide_output_kernel(x, ok, pose_cmd, offset_cmd, T_a, dp_prev, S) -> float:  # noqa: ANN001
    """:func:`output_kernel`, the target's offset from the plan's pose ``T_a = T(plan pose)``
    (:meth:`planner.online.scalar.PoseAlgebra.relative`'s compiled path) and :func:`rate_kernel` in one
    call; ``S (75,)`` the policy's state, :data:`OUT_LAYOUT`; returns ``max |off|`` (NaN if any is)."""
    dp, tgt, off = S[0:6], S[6:12], S[12:18]
    vel, acc, vel_prev, dp_prev2 = S[18:24], S[24:30], S[30:36], S[36:42]
    B, C = _view(S, 42, (4, 4)), _view(S, 58, (4, 4))
    _step(x, ok, dp_prev, dp_prev2, pose_cmd, dp, tgt)
    _rel(T_a, tgt, B, C, off)
    return _rate(off, offset_cmd, S[74], vel_prev, vel, acc)


OUT_LAYOUT = "dp | tgt | off | vel | acc | vel_prev | dp_prev2 (6 each) | B (16) | C (16) | 1/dt | dt"
""":func:`decide_output_kernel`'s state ``S (76,)``, flat in this order (``dt`` for
:func:`solve_output_kernel`)."""
OUT_SIZE = 76

_KERNELS: Any = None
_OUT_KERNELS: Any = None
_SOL_KERNEL: Any = None
_DECIDE_KERNEL: Any = None


_LIN_PACKED: Any = None


def linearise_packed() -> Any:
    """The compiled :func:`linearise_packed_kernel` (compiled on first use, cached on disk)."""
    global _LIN_PACKED, _mviews, _cm, _lin
    if _LIN_PACKED is None:
        import numba

        from constraints.cell_margins import compiled_kernel

        _cm, _lin = compiled_kernel(), kernels()[0]
        _mviews = numba.njit(cache=True)(margins_views)
        _LIN_PACKED = numba.njit(cache=True, fastmath=False)(linearise_packed_kernel)
    return _LIN_PACKED


_LIN_FILL: Any = None


def linearise_fill() -> Any:
    """The compiled :func:`linearise_fill_kernel` (compiled on first use, cached on disk)."""
    global _LIN_FILL, _linp, _pviews, _fill
    if _LIN_FILL is None:
        import numba

        _linp, _fill = linearise_packed(), kernels()[1]
        if _pviews is None:                 # one dispatcher, shared with interior()
            _pviews = numba.njit(cache=True)(problem_views)
        _LIN_FILL = numba.njit(cache=True, fastmath=False, error_model="numpy")(linearise_fill_kernel)
    return _LIN_FILL


_DECIDE_LIN: Any = None
_dlin: Any = None   # the compiled decide_linearise_kernel (for the based one)
_sout: Any = None   # the compiled solve_output_kernel (for the based one)


def decide_linearise() -> tuple[Any, Any]:
    """The compiled ``(decide_linearise_kernel, decide_linearise_based_kernel)`` (compiled on first use,
    cached on disk)."""
    global _DECIDE_LIN, _advk, _dlin
    if _DECIDE_LIN is None:
        import numba

        from ..compensation import _advance_fast

        linearise_fill()
        _advk = _advance_fast()
        _dlin = numba.njit(cache=True, fastmath=False, error_model="numpy")(decide_linearise_kernel)
        _DECIDE_LIN = (_dlin, numba.njit(cache=True)(decide_linearise_based_kernel))
    return _DECIDE_LIN


_SOLVE_OUT: Any = None
_INTERIOR: Any = None


def interior() -> Any:
    """The compiled :func:`interior_kernel` (compiled on first use, cached on disk)."""
    global _INTERIOR, _pviews
    if _INTERIOR is None:
        import numba

        _register_view()
        if _pviews is None:
            _pviews = numba.njit(cache=True)(problem_views)
        _INTERIOR = numba.njit(cache=True, fastmath=False, error_model="numpy")(interior_kernel)
    return _INTERIOR


def solve_output() -> tuple[Any, Any] | None:
    """The compiled ``(solve_output_kernel, solve_output_based_kernel)``, or None (:func:`decide_kernel`
    unavailable)."""
    global _SOLVE_OUT, _unsc, _dout, _sout
    if _SOLVE_OUT is None:
        dk = decide_kernel()
        if dk is None:
            return None
        import numba

        _unsc, _dout = solution_kernel(), dk
        _sout = numba.njit(cache=True)(solve_output_kernel)
        _SOLVE_OUT = (_sout, numba.njit(cache=True)(solve_output_based_kernel))
    return _SOLVE_OUT


def solution_kernel() -> Any:
    """The compiled :func:`unscale_kernel` (compiled on first use, cached on disk)."""
    global _SOL_KERNEL
    if _SOL_KERNEL is None:
        import numba

        _SOL_KERNEL = numba.njit(cache=True)(unscale_kernel)
    return _SOL_KERNEL


def decide_kernel() -> Any:
    """The compiled :func:`decide_output_kernel`, or None (PoseAlgebra's compiled path unavailable)."""
    global _DECIDE_KERNEL, _rel, _step, _rate
    if _DECIDE_KERNEL is None:
        from ..scalar import _pose_kernels

        pk = _pose_kernels()
        if pk is None:
            return None
        import numba

        _rel = pk[1]
        _step, _rate = output_kernels()
        _register_view()
        _DECIDE_KERNEL = numba.njit(cache=True)(decide_output_kernel)
    return _DECIDE_KERNEL


def output_kernels() -> tuple[Any, Any]:
    """The compiled ``(output_kernel, rate_kernel)`` (compiled on first use, cached on disk)."""
    global _OUT_KERNELS
    if _OUT_KERNELS is None:
        import numba

        _OUT_KERNELS = (numba.njit(cache=True)(output_kernel), numba.njit(cache=True)(rate_kernel))
    return _OUT_KERNELS


def numba_available() -> bool:
    """True if numba can be imported (else the reference paths are used)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def kernels() -> tuple[Any, Any]:
    """The compiled ``(linearise_kernel, fill_kernel)`` (compiled on first use, cached on disk)."""
    global _KERNELS, _views
    if _KERNELS is None:
        import numba

        _register_view()

        _views = numba.njit(cache=True)(ctx_views)
        _KERNELS = (numba.njit(cache=True, fastmath=False)(linearise_kernel),
                    numba.njit(cache=True, fastmath=False, error_model="numpy")(fill_kernel))
    return _KERNELS
