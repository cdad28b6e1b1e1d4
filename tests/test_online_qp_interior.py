"""QpProblem.interior: the equality-constrained optimum used in place of OSQP when no other row is active.

Oracles independent of the code under test: the KKT conditions of the whole QP checked with dense numpy, the
equality-constrained minimiser recomputed from the full KKT system, and OSQP itself solved to a tight
tolerance on the same problem."""

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from planner.online import QpOffsets
from planner.online.qp.kernel import numba_available
from planner.scenarios import WRIST_DIP, default_course_plan
from planner.simulate import simulate


@pytest.fixture(scope="module")
def run(cell):
    """A closed-loop run of the QP (uncalibrated world, Test Two) whose problems are captured as filled and
    equilibrated (the problem's one array): every 10th cycle's, and those of the cycles OSQP solved."""
    plan = default_course_plan(WRIST_DIP)
    pol = QpOffsets()
    captured = []
    orig = None
    n_interior = 0

    def capture(filled=False):
        nonlocal n_interior
        ok = orig(filled)
        n_interior += ok
        if not ok or len(captured) % 10 == 0:
            captured.append(pol.problem._buf.copy())
        else:
            captured.append(None)
        return ok

    def bind(*a, _bind=pol.bind):
        nonlocal orig
        _bind(*a)
        orig = pol.problem.interior
        pol.problem.interior = capture

    pol.bind = bind
    r = simulate(cell, plan, pol, seed=0, truth="uncalibrated", record=True)
    pol.problem.interior = orig
    return plan, pol, r, [b for b in captured if b is not None], n_interior


@pytest.fixture(scope="module")
def problems(run):
    return run[3]


@pytest.fixture(scope="module")
def dip(run):
    return run[:2]


def _dense(prob):
    A = prob.A.copy()
    A.data[:] = prob._Axs
    m = prob.m
    return A.toarray(), prob._qs.copy(), prob._lus[:m].copy(), prob._lus[m:].copy()


def _equality_optimum(P, q, A, l, u, nv):
    """The minimiser of 1/2 x'Px + q'x s.t. the rows with l == u, the slack columns (>= nv) fixed at 0: the
    full KKT system, solved densely."""
    eq = l == u
    C = A[eq][:, :nv]
    ne = C.shape[0]
    K = np.block([[np.diag(P[:nv]), C.T], [C, np.zeros((ne, ne))]])
    z = np.linalg.solve(K, np.r_[-q[:nv], l[eq]])
    x = np.zeros(A.shape[1])
    x[:nv] = z[:nv]
    return x, eq


def test_interior_verdict_matches_the_full_kkt_system_and_the_compiled_kernel_equals_numpy(dip, problems):
    _plan, pol = dip
    prob = pol.problem
    verdicts = []
    for buf in problems:
        prob._buf[:] = buf
        A, q, l, u = _dense(prob)
        x, eq = _equality_optimum(prob._Pd, q, A, l, u, 12)
        v = A @ x
        holds = bool(((l <= v + 1e-12) & (v <= u + 1e-12))[~eq].all())
        margin = np.minimum(v - l, u - v)[~eq].min()
        ok_ref = prob.interior_reference()
        xr, yr = prob.xi.copy(), prob.yi.copy()
        if abs(margin) > 1e-9:                      # not on a bound within rounding: the verdict is exact
            assert ok_ref == holds
        if ok_ref:
            np.testing.assert_allclose(xr, x, rtol=0, atol=1e-9 * max(1.0, np.abs(x).max()))
        if numba_available():
            prob._buf[:] = buf
            prob.xi[:] = np.nan
            ok_k = prob._int_k(prob._buf, prob._int_F, prob._int_I, prob.xi, prob.yi)
            assert ok_k == ok_ref
            if ok_k:
                np.testing.assert_allclose(prob.xi, xr, rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(prob.yi, yr, rtol=1e-12, atol=1e-12)
        verdicts.append(ok_ref)
    assert any(verdicts) and not all(verdicts)      # both cases are exercised


def test_interior_solution_satisfies_the_whole_qps_kkt_conditions_and_equals_a_tight_osqp(dip, problems):
    _plan, pol = dip
    prob = pol.problem
    n_checked = 0
    for buf in problems:
        prob._buf[:] = buf
        if not prob.interior_reference():
            continue
        A, q, l, u = _dense(prob)
        x, y, P = prob.xi, prob.yi, prob._Pd
        v = A @ x
        scale = max(1.0, np.abs(q).max())
        assert np.abs(P * x + q + A.T @ y).max() <= 1e-9 * scale             # stationarity
        eq = l == u
        np.testing.assert_allclose(v[eq], l[eq], rtol=0, atol=1e-9 * scale)  # the equalities
        assert ((l <= v) & (v <= u))[~eq].all()                              # every other row
        lower, upper = np.isclose(v, l, rtol=0, atol=1e-12), np.isclose(v, u, rtol=0, atol=1e-12)
        assert np.all(lower[~eq & (y < 0)]) and np.all(upper[~eq & (y > 0)])  # complementarity, signs
        s = osqp.OSQP()
        s.setup(sp.diags(P).tocsc(), q, sp.csc_matrix(A), l, u, verbose=False, eps_abs=1e-10, eps_rel=1e-10,
                max_iter=200000, polishing=True, scaling=0)
        res = s.solve(raise_error=False)
        assert res.info.status_val == 1
        np.testing.assert_allclose(res.x, x, rtol=0, atol=1e-6 * max(1.0, np.abs(x).max()))
        n_checked += 1
    assert n_checked >= 3


def test_osqp_after_an_interior_cycle_is_warm_started_from_its_solution(dip, problems):
    """OSQP's next solve starts from the interior cycle's solution and multipliers: on the same problem it
    terminates at its first check (``check_termination`` iterations); from a cold start it needs more."""
    _plan, pol = dip
    prob = pol.problem
    for buf in problems:
        prob._buf[:] = buf
        if prob.interior(True):
            break
    else:
        pytest.fail("no interior problem among the captured ones")
    prob.push(True)
    ok, info = prob.solve()
    assert ok and info["iter"] == pol.settings.check_termination
    prob.warm_start_zero()
    prob._buf[:] = buf
    prob.push(True)
    ok, info = prob.solve()
    assert ok and info["iter"] > pol.settings.check_termination


def test_closed_loop_with_the_interior_shortcut_equals_the_loop_that_always_calls_osqp(cell, run):
    """The same closed-loop run (uncalibrated world, seed 0) with the shortcut off: OSQP was skipped on most
    cycles, yet the run's relative-pose error is the same and the platform commands agree to OSQP's own
    tolerance (1e-3 m/s on the rates: 8 um a cycle)."""
    plan, _pol, r, _, n_interior = run
    pol = QpOffsets()

    def bind(*a, _bind=pol.bind):
        _bind(*a)
        pol.problem.interior = lambda filled=False: False

    pol.bind = bind
    r2 = simulate(cell, plan, pol, seed=0, truth="uncalibrated", record=True)
    assert r.metrics.completed and r2.metrics.completed
    assert n_interior > 0.8 * r.log.length
    errs = []
    for x in (r, r2):
        L = x.log
        e = np.linalg.norm(L.rel_err[:L.length, :3], axis=1)
        errs.append((np.percentile(e, 95), e.max()))
        assert x.corrector.counts["FALLBACK"] == r.corrector.counts["FALLBACK"]
    np.testing.assert_allclose(errs[0], errs[1], rtol=0.01, atol=1e-6)
    n = min(r.log.length, r2.log.length)
    d = np.abs(r.log.pose_cmd[:n] - r2.log.pose_cmd[:n])
    assert d[:, :3].max() <= 1e-5 and d[:, 3:].max() <= 1e-4
