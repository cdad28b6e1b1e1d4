"""planner.online.qp (the QP policy; planner.online.qp_offsets is its old name): linearisation (oracle:
Cell.roller_jacobian), the QP's rows, the reference."""

import math

import numpy as np
import pytest

from kinematics.transforms import pose_error
from planner.online import OnlineCorrector, QpOffsets, QpOptions, avoidance_reference
from planner.online.policy import CellState
from planner.scenarios import WRIST_CROSSING, WRIST_DIP, default_course_plan


@pytest.fixture(scope="module")
def dip(cell):
    plan = default_course_plan(WRIST_DIP)
    pol = QpOffsets()
    corr = OnlineCorrector(cell, plan, pol)
    return plan, pol, corr


def _state(cell, corr, q, pose, phi, k):
    # the QP linearises its serial side at the joints last commanded (the corrector's supervisor's): here q
    corr.supervisor.accept(q, pose, cell.platform.ik(pose))
    return CellState(corr.data, t=k * 0.008, k=k, k_next=k + 1, q=q, J=cell.robot.controller_from_dh(q),
                     J_prev=cell.robot.controller_from_dh(q), phi=phi, pose=pose, pose_cmd=pose.copy(),
                     theta=cell.platform.ik(pose), theta_cmd=cell.platform.ik(pose))


def test_linearisation_matches_the_cell_jacobian(cell, dip):
    def r(qq):
        return math.hypot(*cell.robot.wrist_center(qq)[:2])

    plan, pol, corr = dip
    rng = np.random.default_rng(5)
    for k in (50, 700, 1500):
        q = plan.q[k] + rng.normal(scale=0.02, size=6)
        pose = cell.pose_home + np.r_[rng.uniform(-0.005, 0.005, 3), rng.uniform(-0.03, 0.03, 3)]
        phi = float(rng.uniform(-0.3, 0.3))
        ctx = pol.linearise(_state(cell, corr, q, pose, phi, k))
        R = cell.T_platform_mandrel(pose, phi)[:3, :3]
        R6 = np.block([[R, np.zeros((3, 3))], [np.zeros((3, 3)), R]])
        Jm = cell.roller_jacobian(q, pose, phi)
        assert np.abs(ctx.relative_jacobian - R6 @ Jm[:, :12]).max() < 1e-12
        e_m = pose_error(cell.roller_in_mandrel(q, pose, phi), plan.T_mandrel_roller[k + 1]) \
            - Jm[:, 12] * (plan.phi[k + 1] - phi)
        assert np.abs(ctx.relative_error - R6 @ e_m).max() < 1e-12
        # shoulder row: finite differences of the wrist centre's distance from joint 1's axis
        h = 1e-7
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            assert ctx.shoulder_gradient[j] == pytest.approx((r(q + dq) - r(q - dq)) / (2 * h), abs=1e-6)


def test_solution_keeps_the_equality_and_every_row(cell, dip):
    plan, pol, corr = dip
    k = 300
    st = _state(cell, corr, plan.q[k].copy(), np.array(cell.pose_home, float), 0.0, k)
    pol.reset(st)
    out = pol.decide(st)
    assert out.ok
    prob = pol.problem
    A = prob.constraint_matrix()
    v = np.r_[prob.x, prob.slack] / pol.dt
    net = prob.sigma * prob.slack
    # inside every margin no row is relaxed (to the rows' tolerance below)
    assert np.abs(net).max() < 1e-3 * pol.dt
    Av = A @ v
    assert np.all(Av >= prob.l - 1e-3) and np.all(Av <= prob.u + 1e-3)        # rates [m/s, rad/s]
    # the relative-pose step is met to the tolerance (per cycle: < 1e-5 of a metre/radian)
    assert np.abs(pol.ctx.relative_jacobian @ prob.x - pol.ctx.relative_error).max() < 2e-6
    # on the plan, with the platform home and the reference = the plan, the serial joints take the plan's
    # step and the platform stays
    assert np.allclose(prob.x[:6], plan.q[k + 1] - plan.q[k], atol=2e-5)
    assert np.abs(prob.x[6:]).max() < 5e-6          # the reference's soft lift of J5 (<< 0.001 deg)


def test_every_accepted_step_keeps_the_wrist_margin(cell):
    """Test Two, cropped, closed loop: whenever the QP reports a solution its J5 step keeps
    ``|J5 + dJ5| >= wrist_margin``; the realised J5 never enters the 3.5 deg zone."""
    from planner.scenarios import critical_window, crop_plan
    from planner.simulate import simulate

    plan = default_course_plan(WRIST_DIP)
    r = cell.robot
    J = r.controller_from_dh(plan.q)
    plan = crop_plan(plan, *critical_window(plan, cell, np.abs(J[:, 4]) < math.radians(8.0)))
    pol = QpOffsets()
    seen = []
    decide = pol.decide

    def spy(state):
        out = decide(state)
        if out.ok:
            seen.append(float(state.J[4] + (r.limits.M @ pol.problem.x[:6])[4]))
        return out

    pol.decide = spy
    res = simulate(cell, plan, pol, seed=1)
    assert res.metrics.completed
    assert len(seen) > 0.9 * plan.n
    assert min(seen) >= pol.settings.wrist_margin - 1e-5
    assert res.metrics.min_abs_j5 > math.radians(3.5)


def test_failed_solve_is_reported_not_raised(cell, dip):
    plan, pol, corr = dip
    k = 200
    q = plan.q[k].copy()
    q[0] += 0.5                                                # far from the plan: the step cannot be met
    st = _state(cell, corr, q, np.array(cell.pose_home, float), 0.0, k)
    pol.reset(st)
    out = pol.decide(st)
    assert not out.ok
    assert np.all(np.isfinite(out.target)) and np.all(np.isfinite(out.target_velocity))


def test_sparsity_is_fixed_and_solver_set_up_once(cell, dip):
    plan, pol, corr = dip
    prob = pol.problem
    solver, indptr, indices = prob.solver, prob.A.indptr.copy(), prob.A.indices.copy()
    for k in range(100, 130):
        pol.decide(_state(cell, corr, plan.q[k].copy(), np.array(cell.pose_home, float), 0.0, k))
    assert prob.solver is solver
    assert np.array_equal(prob.A.indptr, indptr) and np.array_equal(prob.A.indices, indices)


def test_reference_goes_around_the_pole_for_a_crossing(cell):
    plan = default_course_plan(WRIST_CROSSING)
    r = cell.robot
    S = QpOptions()
    q_ref = avoidance_reference(r, plan.q, S)
    J_ref, J_plan = r.controller_from_dh(q_ref), r.controller_from_dh(plan.q)
    assert np.any(np.sign(J_plan[:, 4]) < 0) and np.any(np.sign(J_plan[:, 4]) > 0)
    assert np.abs(J_ref[:, 4]).min() >= S.wrist_detour * 0.9
    assert np.all(np.sign(J_ref[:, 4]) == np.sign(J_ref[0, 4]))          # stays on one side
    assert abs(abs(J_ref[-1, 3] - J_plan[-1, 3]) - math.pi) < 1e-6        # J4 swung by 180 deg
    # the same flange pose at the end (the wrist flip identity), and at the start
    assert np.allclose(r.fk(q_ref[-1]), r.fk(plan.q[-1]), atol=1e-9)
    assert np.allclose(r.fk(q_ref[0]), r.fk(plan.q[0]), atol=1e-9)
    assert np.all(r.within_limits(q_ref))


def test_reference_of_a_dip_only_lifts_j5(cell):
    plan = default_course_plan(WRIST_DIP)
    r = cell.robot
    S = QpOptions()
    q_ref = avoidance_reference(r, plan.q, S)
    J_ref, J_plan = r.controller_from_dh(q_ref), r.controller_from_dh(plan.q)
    assert np.abs(J_ref[:, 4]).min() >= S.wrist_detour
    assert np.allclose(J_ref[:, [0, 1, 2, 3, 5]], J_plan[:, [0, 1, 2, 3, 5]], atol=1e-9)
    far = np.abs(J_plan[:, 4]) > S.wrist_detour + math.radians(8.0)
    assert np.allclose(J_ref[far, 4], J_plan[far, 4], atol=1e-4)



def test_crank_range_rows_leave_room_to_brake(cell):
    """Each crank row's step towards a bound is the largest one after which the crank, decelerating at the
    row's ``a``, still stops before the bound (the quadratic checked by evaluation); beyond a bound the row
    asks for the excess back."""
    from planner.online.moves import PlatformMover
    from planner.online.qp import CrankRangeLimit, QpContext

    dt, margin, frac = 0.008, 0.012, 0.5
    box = PlatformMover(cell.platform, dt).box
    row = CrankRangeLimit(cell.platform, margin, dt, box, frac)
    P = cell.platform.params
    bound = P.theta_limit - margin
    rng = np.random.default_rng(2)
    ctx = QpContext()
    n_near = 0
    for _ in range(200):
        ctx.crank_jacobian[:] = rng.normal(size=(6, 6))
        ctx.crank_angles_cmd[:] = rng.uniform(-1.0, 1.0, 6)
        lo, hi = np.zeros(6), np.zeros(6)
        row.bounds(ctx, lo, hi)
        a = frac * np.minimum(P.acceleration * dt * dt, np.abs(ctx.crank_jacobian) @ (box[1] * dt * dt))
        for i in range(6):
            th = ctx.crank_angles_cmd[i]
            for d, step in ((bound - th, hi[i]), (bound + th, -lo[i])):
                if d <= 0.0:
                    assert step == pytest.approx(d, abs=1e-15)        # the excess back
                    continue
                n_near += d < 0.05
                stop = step + step * step / (2.0 * a[i])             # the step, then the braking distance
                assert 0.0 < step <= d and stop == pytest.approx(d, rel=1e-9)
                bigger = step * (1.0 + 1e-6)
                assert bigger + bigger * bigger / (2.0 * a[i]) > d
    assert n_near > 10


def test_constant_equilibration_keeps_the_solution(cell, dip):
    """The set-up's equilibration (D, E, c; OSQP's own scaling off) leaves the QP's solution what it is: a
    cycle's problem as filled, solved by OSQP with its own per-call scaling and tight tolerances, gives the
    rates the policy's equilibrated solve returns (well inside the policy's tolerance); and the equilibrated
    matrix's rows and columns are near unit size (the point of the equilibration)."""
    import osqp
    import scipy.sparse as sp

    from planner.online.qp.problem import ruiz_equilibration

    plan, pol, corr = dip
    prob = pol.problem
    k = 300
    st = _state(cell, corr, plan.q[k].copy(), np.array(plan.pose[k], float), float(plan.phi[k]), k)
    pol.reset(st)
    assert pol.decide(st).ok
    v = np.r_[prob.x, prob.slack] / pol.dt
    A = prob.constraint_matrix()
    ref = osqp.OSQP()
    ref.setup(prob.P, prob.qv, A, prob.l, prob.u, verbose=False, polishing=True, eps_abs=1e-9, eps_rel=1e-9,
              max_iter=200000, scaling=10)
    res = ref.solve(raise_error=False)
    assert res.info.status_val == 1
    assert np.abs(res.x[:12] - v[:12]).max() < 1e-5          # rates [rad/s, m/s]: 0.08 um a cycle (2.8e-8)
    D, E, c = prob.D, prob.E, prob.cost_scale
    assert np.all(D > 0) and np.all(E > 0) and c > 0
    As = sp.diags(E) @ A @ sp.diags(D)
    rows = abs(As).max(axis=1).toarray().ravel()
    cols = abs(As).max(axis=0).toarray().ravel()
    assert 0.5 < rows.min() and rows.max() < 2.0 and cols.max() < 2.0        # unequilibrated: rows to ~2500
    D2, E2, c2 = ruiz_equilibration(prob.P, A, prob.qv, 0)
    assert np.all(D2 == 1.0) and np.all(E2 == 1.0) and c2 == 1.0
