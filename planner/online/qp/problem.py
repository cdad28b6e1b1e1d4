"""The OSQP problem wrapper of the online QP: the only module that touches OSQP (its set-up, its compiled
solver object's update/solve); the assembly of tasks and limits (:func:`build_qp`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from .context import NX, QpContext
from .limits import (
    CrankRangeLimit,
    CrankRateLimit,
    ElbowLimit,
    PlatformBoxLimit,
    RelativePoseLimit,
    SerialBoxLimit,
    SerialRateLimit,
    ShoulderLimit,
    TangencyLimit,
)
from .tasks import PlanTrackingTask, PlatformHomeTask, PlatformRateTask

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.platform import Rss6Platform
    from kinematics.serial import SerialRobot

    from .policy import QpOptions

Array = np.ndarray

__all__ = ["QpProblem", "build_qp", "ruiz_equilibration"]


class QpProblem:
    """The assembled QP (fixed sparsity), its OSQP solver and the per-cycle update (see :func:`build_qp`).

    OSQP solves for the rates ``v = x / dt`` (rows and cost divided by ``dt``), equilibrated by the constant
    factors of :meth:`setup` (``D``, ``E``, ``cost_scale``: its tolerances are on that problem); ``qv``,
    ``l``, ``u``, ``A`` hold the rates' problem before the equilibration, :attr:`x` the increments.

    Soft rows (``lim.soft``) get one exact L1 slack each: ``a x + sigma s in [l, u]``, ``s >= 0``, cost
    ``slack_weight · s``; the side ``sigma`` (+1 relaxes the lower bound, -1 the upper) is chosen per cycle
    as the bound nearer the row's current value (``x = 0``): a row cannot be beyond both of its bounds, and
    the far side stays far (it only tightens by ``s``, a fraction of one cycle's step, against the range of a
    joint box or of a crank). One-sided rows (``u`` = OSQP's infinity) always relax ``l``. Only the value
    ``sigma`` changes in ``A``; the pattern is fixed."""

    def __init__(self, tasks: list, limits: list, settings: QpOptions, dt: float):
        import osqp

        self.dt = float(dt)
        self.tasks, self.limits, self.settings = tasks, limits, settings
        wsum = sum(t.weights() for t in tasks) + 1e-9
        rows, cols = [], []
        r0 = 0
        soft_rows = []
        for lim in limits:
            for i, c in enumerate(lim.cols):
                rows += [r0 + i] * len(c)
                cols += c
            if getattr(lim, "soft", False):
                soft_rows += list(range(r0, r0 + lim.n_rows))
            r0 += lim.n_rows
        self.n_slack = len(soft_rows)
        self.nx = NX + self.n_slack
        m_lim = r0
        self.m = m_lim + self.n_slack
        n_lim_ent = len(rows)
        slack_vals = []
        for j, r in enumerate(soft_rows):           # sigma_j s_j in soft row r (sigma set each cycle)
            rows.append(r)
            cols.append(NX + j)
            slack_vals.append(1.0)
        for j in range(self.n_slack):               # s_j >= 0
            rows.append(m_lim + j)
            cols.append(NX + j)
            slack_vals.append(1.0)
        n_ent = len(rows)
        wsum = np.r_[wsum, np.full(self.n_slack, 1e-6)]
        self.P = sp.diags(2.0 * wsum).tocsc()
        A = sp.csc_matrix((np.arange(1, n_ent + 1, dtype=float), (rows, cols)), shape=(self.m, self.nx))
        A.sort_indices()
        # position in A.data of each entry, in the order the limits list them
        order = np.empty(n_ent, dtype=np.int64)
        order[A.data.astype(np.int64) - 1] = np.arange(n_ent)
        self._pos = order
        # q, [l; u], A.data, the slacks' sides and their equilibrated copies: views of one array (the compiled
        # fused fill's argument, kernel.problem_views) after a header of their sizes
        sizes = (self.nx, 2 * self.m, n_ent, self.n_slack, self.nx, 2 * self.m, n_ent)
        self._buf = np.zeros(4 + sum(sizes))
        self._buf[:4] = (self.nx, self.m, n_ent, self.n_slack)
        bounds = np.cumsum((4,) + sizes)
        self.qv, self._lu, self._Ax, self.sigma, self._qs, self._lus, self._Axs = (
            self._buf[a:b] for a, b in zip(bounds[:-1], bounds[1:]))
        self._Ax[:] = 1.0
        self._vals = np.zeros(n_ent)
        const = np.zeros(n_ent, dtype=bool)
        self._offsets = []
        o = 0
        self._row0 = []
        r0 = 0
        for lim in limits:
            n = sum(len(c) for c in lim.cols)
            self._offsets.append((o, o + n))
            self._row0.append((r0, r0 + lim.n_rows))
            if lim.constant:
                self._vals[o:o + n] = lim.values(QpContext())
                const[o:o + n] = True
            o += n
            r0 += lim.n_rows
        self._vals[n_lim_ent:] = slack_vals
        const[n_lim_ent:] = True
        # the constant entries (and the slacks' 1) in A.data order; the state-dependent ones are filled
        # each cycle (before, the constant values were never copied: every constant entry was 1.0)
        self._Ax[self._pos[const]] = self._vals[const]
        self._sigma_pos = self._pos[n_lim_ent:n_lim_ent + self.n_slack].copy()
        self._soft_rows = np.array(soft_rows, dtype=np.int64)
        self._soft_lu = np.r_[self._soft_rows, self.m + self._soft_rows]   # their l, then their u, in _lu
        self.sigma[:] = 1.0
        self.A = A
        # [l; u] in one array (self._lu): one scaling and one clip a cycle
        self.l = self._lu[:self.m]
        self.u = self._lu[self.m:]
        self.l[m_lim:] = 0.0
        self.u[m_lim:] = 1e30
        self._m_lim = m_lim
        self.slack_weight = float(settings.slack_weight)
        self.x = np.zeros(NX)
        self.slack = np.zeros(self.n_slack)
        # per limit: the positions of its values in Ax (state-dependent ones) and views of its l/u rows
        self._plan = []
        for lim, (a, b), (r0, r1) in zip(limits, self._offsets, self._row0):
            idx = None if lim.constant else self._pos[a:b].copy()
            self._plan.append((lim, idx, self.l[r0:r1], self.u[r0:r1]))
        self._osqp = osqp
        self.solver: Any = None
        self._scaled = False                 # the equilibrated copies are the filled values' (compiled fill)
        self._kernel = self._kernel_layout()

    def _kernel_layout(self) -> tuple[Any, tuple] | None:
        """The compiled fill (:func:`planner.online.qp.kernel.fill_kernel`) and its constants, read from the
        limit and task objects; None (the reference fill) unless they are :func:`build_qp`'s, in its order,
        and numba is installed."""
        from . import kernel

        kinds = [RelativePoseLimit, SerialBoxLimit, SerialRateLimit, ElbowLimit, ShoulderLimit,
                 CrankRangeLimit, CrankRateLimit, TangencyLimit, PlatformBoxLimit]
        if [type(lim) for lim in self.limits] != kinds or not kernel.numba_available():
            return None
        if [type(t) for t in self.tasks] != [PlanTrackingTask, PlatformHomeTask, PlatformRateTask]:
            return None
        rel, sbox, srate, elbow, shoulder, crange, crate, _tang, pbox = self.limits
        track, home, rate = self.tasks
        # braking-aware crank range rows (CrankRangeLimit built with dt): their accelerations
        braking = bool(crange.braking)
        a_box = np.asarray(crange.a_box, float)
        a_crank = float(crange.a_crank)
        V = np.ascontiguousarray(np.array([np.broadcast_to(v, 6) for v in (
            sbox.lo, sbox.hi, srate.rate, crate.rate, crate.acc, pbox.v, pbox.a, track._m2w, home._m2w,
            rate.w_smooth, rate.w_rate, a_box)], float))
        S = np.array([sbox.wrist, elbow.phi, elbow.lo, elbow.hi, shoulder.margin, crange.lim,
                      self.slack_weight, 1.0 / self.dt, self.m, self._m_lim, a_crank, float(braking)], float)
        dyn = np.concatenate([idx for _lim, idx, _l, _u in self._plan if idx is not None]).astype(np.int64)
        return kernel.kernels()[1], (V, S, dyn, self._sigma_pos.astype(np.int64), self._soft_rows)

    def _fill(self, ctx: QpContext) -> None:
        qv = self.qv
        qv[:] = 0.0
        for t in self.tasks:
            t.linear(ctx, qv)
        Ax = self._Ax
        for lim, idx, lv, uv in self._plan:
            if idx is not None:
                Ax[idx] = lim.values(ctx)
            lim.bounds(ctx, lv, uv)
        if self.n_slack:
            qv[NX:] = self.slack_weight
            lu = self._lu[self._soft_lu]
            n = self.n_slack
            sg = self.sigma
            # +1 (relax l) when -l <= u: l nearer
            np.copysign(1.0, np.add(lu[n:], lu[:n], out=lu[:n]), out=sg)
            Ax[self._sigma_pos] = sg
        # solve for rates v = x / dt (well-scaled for the tolerances): A v in [l, u] / dt, cost q / dt
        qv *= 1.0 / self.dt

    def fill(self, ctx: QpContext) -> None:
        """Fill ``q``, ``l``, ``u``, the state-dependent ``Ax`` values and the slacks' sides from ``ctx`` (the
        compiled kernel if the rows are :func:`build_qp`'s, else :meth:`fill_reference`)."""
        if self._kernel is None:
            self.fill_reference(ctx)
            return
        fn = self._kernel[0]
        c = ctx
        W = c.buffer
        if W is None:                        # a context of separate arrays: packed here
            from .kernel import CTX_LAYOUT

            W = self._W
            for name, o, shape in CTX_LAYOUT:
                W[o:o + int(np.prod(shape))] = np.ravel(getattr(c, name))
        W[84] = c.shoulder_distance
        FC, IC = self._packed
        _Fq, _Flu, _Fa, qs, lus, Axs = self._scaling
        fn(W, c.controller_joints, c.joints, c.crank_angles_cmd, c.pose_cmd, float(c.wrist_side), FC, IC,
           self.qv, self._lu, self._Ax, self.sigma, qs, lus, Axs)
        self._scaled = True

    def fill_reference(self, ctx: QpContext) -> None:
        """:meth:`fill` by the task and limit objects' ``linear``, ``values`` and ``bounds`` (the definition
        of the rows; the kernel is tested equal to it)."""
        self._fill(ctx)
        self._scaled = False
        lu = self._lu
        # the slacks' rows too: 0 stays 0, 1e30 is clipped back to OSQP's infinity
        lu *= 1.0 / self.dt
        np.minimum(lu, 1e30, out=lu)
        np.maximum(lu, -1e30, out=lu)

    def setup(self, ctx: QpContext) -> None:
        """Set OSQP up once, with the values of a representative linearisation ``ctx``: its equilibration
        (``settings.scaling`` Ruiz iterations, :func:`ruiz_equilibration`) is computed here, once, and applied
        to every cycle's data by :meth:`push`; OSQP's own scaling is off (it would redo the equilibration on
        every matrix update, ~45 us a cycle)."""
        self._fill(ctx)
        inv, m = 1.0 / self.dt, self._m_lim
        self.l[:m] *= inv
        self.u[:m] *= inv
        self.A.data = self._Ax               # one array: A stays in sync with what OSQP has
        s = self.settings
        D, E, c = ruiz_equilibration(self.P, self.A, self.qv, int(s.scaling))
        self.D, self.E, self.cost_scale = D, E, c
        self._Pd = c * D * D * self.P.diagonal()        # the equilibrated cost's diagonal (P is diagonal)
        if not (self._Pd > 0.0).all():
            raise ValueError("QpProblem: the cost must be positive definite on every column")
        cols = np.repeat(np.arange(self.nx), np.diff(self.A.indptr))
        # per entry of q, [l; u] and A.data (in its order): the factor of the equilibrated problem
        self._Fq = c * D
        self._Flu = np.r_[E, E]
        self._Fa = E[self.A.indices] * D[cols]
        self._scaling = (self._Fq, self._Flu, self._Fa, self._qs, self._lus, self._Axs)
        self._lus_views = (self._lus[:self.m], self._lus[self.m:])
        if self._kernel is not None:
            # the compiled fill's constants, packed: [V; S; Fq; Flu; Fa] and [dyn; sigma_pos; soft_rows]
            _fn, (V, S, dyn, sig, soft) = self._kernel
            self._packed = (np.concatenate([V.ravel(), S, self._Fq, self._Flu, self._Fa]),
                            np.concatenate([dyn, sig, soft]).astype(np.int64))
            from .kernel import CTX_SIZE

            self._W = np.zeros(CTX_SIZE)
        # D, the solution's rates (unequilibrated), the increments and the slacks: views of one array (the
        # compiled solution's argument, kernel.solve_output_kernel)
        nx = self.nx
        self._Z = np.zeros(3 * nx)
        self._Z[:nx] = D
        self.D, self._xr, self.x, self.slack = (self._Z[:nx], self._Z[nx:2 * nx], self._Z[2 * nx:2 * nx + NX],
                                                self._Z[2 * nx + NX:])
        self._xr_views = (self._xr[:NX], self._xr[NX:])
        self._scale()
        self.solver = self.new_solver()
        # the compiled solver object behind osqp's Python wrapper: its update/solve without the wrapper's
        # per-call bookkeeping (derivative cache, info namespace), ~30 us a cycle; public API as fallback
        self._ext = getattr(self.solver, "_solver", None)
        need = ("update_data_vec", "update_data_mat", "solve", "info", "solution")
        if not all(hasattr(self._ext, a) for a in need):
            self._ext = None
        # its info and solution: references into the solver's own structs (updated in place by each solve;
        # fetched once here, ~1-3 us a fetch); the status strings read once per status value
        self._info: Any = self._ext.info if self._ext is not None else None
        self._sol: Any = self._ext.solution if self._ext is not None else None
        self._status_names: dict[int, str] = {}
        from . import kernel

        self._sol_k = kernel.solution_kernel() if kernel.numba_available() else None
        # the equality-constrained optimum (interior): its solution and multipliers (xi, yi: OSQP's warm
        # start after cycles it did not solve), the compiled form's constants and scratch
        self.xi, self.yi = np.zeros(nx), np.zeros(self.m)
        self._warm_pending = False
        self.interior_info: dict[str, Any] = {"status": "solved", "iter": 0, "run_time": 0.0}
        self._int_k = None
        if kernel.numba_available():
            self._int_k = kernel.interior()
            n_int = nx + 3 * kernel.NE_MAX ** 2 + 3 * kernel.NE_MAX + self.m
            self._int_F = np.zeros(n_int)
            self._int_F[:nx] = 1.0 / self._Pd
            self._int_I = np.concatenate([[NX, self._m_lim], self.A.indptr, self.A.indices,
                                          np.zeros(self.m + kernel.NE_MAX)]).astype(np.int64)

    def new_solver(self) -> Any:
        """A new OSQP solver of this problem, set up with the settings of :meth:`setup` on the equilibrated
        data last filled (the policy's own, made in :meth:`setup`; a benchmark's shadow solve of the same
        problem)."""
        s = self.settings
        Ps = sp.diags(self._Pd).tocsc()
        As = self.A.copy()
        As.data[:] = self._Axs
        solver = self._osqp.OSQP()
        solver.setup(Ps, self._qs, As, self._lus[:self.m], self._lus[self.m:], verbose=False,
                     polishing=False, warm_starting=True, adaptive_rho=False, rho=s.rho, sigma=1e-6,
                     max_iter=s.max_iter, eps_abs=s.eps, eps_rel=s.eps_rel,
                     check_termination=s.check_termination, time_limit=s.time_limit, scaling=0)
        return solver

    def _scale(self) -> None:
        """The equilibrated ``q``, ``[l; u]`` (clipped to OSQP's infinity) and ``A.data`` OSQP is given."""
        np.multiply(self.qv, self._Fq, out=self._qs)
        lus = np.multiply(self._lu, self._Flu, out=self._lus)
        np.minimum(lus, 1e30, out=lus)
        np.maximum(lus, -1e30, out=lus)
        np.multiply(self._Ax, self._Fa, out=self._Axs)

    def fill_arguments(self) -> tuple[Any, Any, Array] | None:
        """The compiled fill's constants and arrays ``(FC, IC, P)`` for a caller that fuses the fill into its
        own compiled call (:func:`planner.online.qp.kernel.linearise_fill_kernel`; it then calls
        ``push(filled=True)``); None without the compiled fill. After :meth:`setup`."""
        if self._kernel is None:
            return None
        return self._packed[0], self._packed[1], self._buf

    def push(self, filled: bool = False) -> None:
        """Hand the filled ``q``, ``l``, ``u``, ``Ax`` to OSQP (equilibrated: by the compiled fill or, if
        ``filled``, by a caller's fused call with :meth:`fill_arguments`; else here)."""
        if not (self._scaled or filled):
            self._scale()
        self._scaled = False
        ls, us = self._lus_views
        if self._ext is not None:
            # positional (pybind's keyword matching costs ~1 us a cycle)
            self._ext.update_data_vec(self._qs, ls, us)
            self._ext.update_data_mat(None, None, self._Axs, None)
        else:
            self.solver.update(q=self._qs, l=ls, u=us, Ax=self._Axs)

    def update(self, ctx: QpContext) -> None:
        """Fill ``q``, ``l``, ``u`` and the state-dependent ``Ax`` values from ``ctx`` and hand them to
        OSQP."""
        self.fill(ctx)
        self.push()

    def constraint_matrix(self) -> sp.csc_matrix:
        """A copy of ``A`` (``(m, nx)``, CSC) with the values of the last :meth:`push` (or the set-up's),
        before the equilibration; its columns are ``[dq; dp; slacks]``, in the rates ``v = x / dt``
        (``l <= A v <= u``)."""
        A = self.A.copy()
        A.data[:] = self._Ax
        return A

    def solve(self) -> tuple[bool, dict[str, Any]]:
        """OSQP's solve; returns (solved, info) with info = status, iter, run_time [s]; :attr:`x` =
        increments."""
        self._warm()
        if self._ext is not None:
            self._ext.solve()
            return self.result()
        return self.result(self.solver.solve(raise_error=False))

    def interior(self, filled: bool = False) -> bool:
        """Whether the QP's optimum is its equality-constrained one, found without OSQP: the minimiser of the
        cost subject to the equality rows (``l == u``: the relative pose) alone, the slacks at zero. If it
        holds every other row it is the QP's exact optimum (its other rows' multipliers zero, the slacks' at
        their price); then it is in :attr:`xi` (equilibrated, as OSQP's solution), its multipliers in
        :attr:`yi` (OSQP's next solve is warm-started from them), and True. After the fill (``filled``: by a
        caller's fused call, which equilibrated it too). The compiled :func:`planner.online.qp.kernel.
        interior_kernel` when numba is installed, else :meth:`interior_reference` (tested equal)."""
        if not (self._scaled or filled):
            self._scale()
            self._scaled = True
        ok = (self._int_k(self._buf, self._int_F, self._int_I, self.xi, self.yi) if self._int_k is not None
              else self.interior_reference())
        if ok:
            self._warm_pending = True
        return bool(ok)

    def interior_reference(self) -> bool:
        """:meth:`interior` with numpy on the equilibrated problem OSQP would get (dense; the definition the
        compiled kernel is tested equal to)."""
        m, nv = self.m, NX
        A = self.A.copy()
        A.data[:] = self._Axs
        Ad = A.toarray()
        qs, ls, us = self._qs, self._lus[:m], self._lus[m:]
        eq = ls == us
        if (qs[nv:] < 0.0).any() or not np.isfinite(qs[nv:]).all() or Ad[eq][:, nv:].any():
            return False
        C, pinv = Ad[eq][:, :nv], 1.0 / self._Pd[:nv]
        try:
            L = np.linalg.cholesky((C * pinv) @ C.T)
        except np.linalg.LinAlgError:
            return False
        lam = np.linalg.solve(L.T, np.linalg.solve(L, -(ls[eq] + C @ (pinv * qs[:nv]))))
        x = np.zeros(self.nx)
        x[:nv] = -pinv * (qs[:nv] + C.T @ lam)
        v = Ad @ x
        if not ((ls <= v) & (v <= us))[~eq].all():
            return False
        self.xi[:] = x
        self.yi[:] = 0.0
        self.yi[eq] = lam
        Ab = Ad[self._m_lim:, nv:]                  # the slacks' bound rows s >= 0, active at s = 0
        rows, cols = np.nonzero(Ab)
        self.yi[self._m_lim + rows] = -qs[nv + cols] / Ab[rows, cols]
        return True

    def interior_result(self) -> tuple[bool, dict[str, Any]]:
        """:meth:`solve`'s answer for a cycle :meth:`interior` solved (``iter`` 0: OSQP was not called)."""
        return self.result(None, (1, self.xi, self.interior_info["status"], 0, 0.0))

    def _warm(self) -> None:
        """Before OSQP's solve: after cycles :meth:`interior` solved, warm-start from the last one's
        solution and multipliers (OSQP's own iterate is older)."""
        if self._warm_pending:
            self._warm_pending = False
            if self._ext is not None:
                self._ext.warm_start(self.xi, self.yi)
            else:
                self.solver.warm_start(x=self.xi, y=self.yi)

    def warm_start_zero(self) -> None:
        """Reset OSQP's warm start to zero (the policy's reset)."""
        self._warm_pending = False
        self.solver.warm_start(x=np.zeros(self.nx), y=np.zeros(self.m))

    def compiled_solution(self) -> Array | None:
        """``Z = [D; rates;`` the increments :attr:`x`; the slacks ``]``, the array a caller's compiled call
        unscales OSQP's solution into after :meth:`solve_status` (:func:`planner.online.qp.kernel.
        solve_output_kernel`); None without OSQP's compiled solver object (then use :meth:`solve`)."""
        return None if self._ext is None else self._Z

    def solve_status(self) -> tuple[int, Array | None, dict[str, Any] | None]:
        """OSQP's solve for a caller that unscales the solution itself (:meth:`compiled_solution`): ``(status
        value, OSQP's equilibrated solution or None if not solved, info)``. For "solved inaccurate" (2) the
        solution and info are None: call :meth:`result`, which checks its rows. Needs the compiled solver
        object."""
        self._warm()
        self._ext.solve()  # type: ignore[union-attr]
        inf = self._info
        sv = inf.status_val
        if sv == 2:
            return sv, None, None
        status = self._status_names.get(sv)
        if status is None:
            status = self._status_names[sv] = inf.status
        return sv, (self._sol.x if sv == 1 else None), {"status": status, "iter": inf.iter,
                                                         "run_time": inf.run_time}

    def result(self, res: Any = None, given: tuple | None = None) -> tuple[bool, dict[str, Any]]:
        """:meth:`solve`'s answer for the solve just done (``res``: the OSQP wrapper's result, without the
        compiled solver object; ``given``: ``(status value, equilibrated solution, status, iter, run_time)``
        of a solve not OSQP's)."""
        if given is not None:
            sv, x, status, it, rt = given
            info = _Info(it, rt)
        elif res is None:
            info = self._info
            x = self._sol.x
            sv = info.status_val
            status = self._status_names.get(sv)
            if status is None:
                status = self._status_names[sv] = info.status
        else:
            info, x = res.info, res.x
            sv, status = info.status_val, info.status
        ok = (sv == 1 or sv == 2) and x is not None
        kern = self._sol_k
        if ok and kern is not None:
            # the unscaling, the finiteness check and the increments (if solved) in one compiled call
            ok = kern(x, self.D, self.dt, sv == 1, self._xr, self.x, self.slack)
            if ok and sv == 2:
                ok = self._holds(self._xr)
                if ok:
                    kern(x, self.D, self.dt, True, self._xr, self.x, self.slack)
            return ok, {"status": status, "iter": info.iter, "run_time": info.run_time}
        if ok:
            x = np.multiply(x, self.D, out=self._xr)         # the rates of the problem as filled
            ok = math.isfinite(x.dot(x))                     # (a dot: ~4x cheaper than a sum here)
        if ok and sv == 2:
            ok = self._holds(x)
        if ok:
            xv, sv_ = self._xr_views
            np.multiply(xv, self.dt, out=self.x)
            np.multiply(sv_, self.dt, out=self.slack)
        return ok, {"status": status, "iter": info.iter, "run_time": info.run_time}

    def _holds(self, v: Array) -> bool:
        """"Solved inaccurate" (iteration or time budget) is accepted only if every row holds to
        ``settings.accept_tol`` at the rates ``v``."""
        Av = self.A @ v
        tol = self.settings.accept_tol
        return bool((Av >= self.l - tol).all() and (Av <= self.u + tol).all())


class _Info:
    """OSQP's ``info`` fields :meth:`QpProblem.result` reads, for a solve not OSQP's."""

    __slots__ = ("iter", "run_time")

    def __init__(self, it: int, run_time: float):
        self.iter, self.run_time = it, run_time


_MIN_SCALING, _MAX_SCALING = 1e-4, 1e4
"""The bounds OSQP puts on each equilibration factor (its ``MIN_SCALING``, ``MAX_SCALING``)."""


def _limit(v: Array) -> Array:
    return np.where(v < _MIN_SCALING, 1.0, np.minimum(v, _MAX_SCALING))


def ruiz_equilibration(P: sp.spmatrix, A: sp.spmatrix, q: Array, iters: int) -> tuple[Array, Array, float]:
    """OSQP's modified Ruiz equilibration (its ``scale_data``): column factors ``D (n,)``, row factors ``E
    (m,)`` and the cost factor ``c`` of ``min c/2 (Dx)' P (Dx) + c q' D x``, ``E l <= E A D x <= E u``
    (``iters`` = 0: ones). ``P`` is the full symmetric matrix."""
    Pk = sp.csc_matrix(P, dtype=float)
    Ak = sp.csc_matrix(A, dtype=float)
    qk = np.asarray(q, float).copy()
    D, E, c = np.ones(Pk.shape[0]), np.ones(Ak.shape[0]), 1.0
    for _ in range(iters):
        col = np.maximum(abs(Pk).max(axis=0).toarray().ravel(), abs(Ak).max(axis=0).toarray().ravel())
        Dt = 1.0 / np.sqrt(_limit(col))
        Et = 1.0 / np.sqrt(_limit(abs(Ak).max(axis=1).toarray().ravel()))
        Pk = sp.diags(Dt) @ Pk @ sp.diags(Dt)
        Ak = sp.diags(Et) @ Ak @ sp.diags(Dt)
        qk *= Dt
        D *= Dt
        E *= Et
        ct = max(float(np.mean(abs(Pk).max(axis=0).toarray().ravel())), float(_limit(np.abs(qk).max())))
        ct = 1.0 / float(_limit(np.array(ct)))
        Pk = Pk * ct
        qk *= ct
        c *= ct
    return D, E, c


def build_qp(robot: SerialRobot, platform: Rss6Platform, dt: float, settings: QpOptions, box: Array,
             elbow_interval: tuple[float, float],
             w_track: Array) -> QpProblem:
    """Assemble the tasks and limits of the module docstring into a :class:`QpProblem` (set up once)."""
    S = settings
    limits = [RelativePoseLimit(), SerialBoxLimit(robot, dt, S.joint_margin, S.wrist_margin),
              SerialRateLimit(robot, dt), ElbowLimit(robot, elbow_interval[0], elbow_interval[1],
              S.elbow_margin),
              ShoulderLimit(S.shoulder_margin), CrankRangeLimit(platform, S.crank_margin, dt, box,
              S.braking_fraction),
              CrankRateLimit(platform, dt), TangencyLimit(), PlatformBoxLimit(box, dt)]
    tasks = [PlanTrackingTask(w_track), PlatformHomeTask(S.w_home), PlatformRateTask(S.w_rate, S.w_smooth)]
    return QpProblem(tasks, limits, S, dt)
