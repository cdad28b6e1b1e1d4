import numpy as np
import pytest

from kinematics import Cell, InvalidInputError
from kinematics.transforms import pose_error
from planner.decompose import (
    InfeasiblePlanError,
    NlpOptions,
    optimal,
    rule_based,
    task_from_frames,
    task_trajectory,
)

CELL = Cell.default()


def helix_task(n=120, R=0.05, alpha_deg=45.0, L=0.25, z0=0.06):
    """Roller frames along a helix on a cylinder of radius R about the mandrel's z axis (analytic)."""
    a = np.deg2rad(alpha_deg)
    s = np.linspace(0, L, n)
    th = s * np.sin(a) / R
    p = np.stack([R * np.cos(th), R * np.sin(th), z0 + s * np.cos(a)], 1)
    nrm = np.stack([np.cos(th), np.sin(th), 0 * th], 1)
    t = np.stack([-np.sin(th) * np.sin(a), np.cos(th) * np.sin(a), np.full(n, np.cos(a))], 1)

    class C:  # a Course-like object
        name = "helix"
    C.s, C.points, C.tangents, C.normals = s, p, t, nrm
    return task_trajectory(C)


def joint_space_task(j5_deg, n=80):
    """A task traced by the stationary cell when J5 follows ``j5_deg`` (controller convention), the other
    joints moving a little: the roller path over the mandrel that the thesis's stationary plan produces."""
    robot = CELL.robot
    u = np.linspace(0, 1, n)
    J = np.zeros((n, 6))
    J[:, 0] = np.deg2rad(-2 + 4 * u)
    J[:, 1] = np.deg2rad(25 + 3 * u)
    J[:, 2] = np.deg2rad(-25 + 5 * u)
    J[:, 3] = np.deg2rad(10 * u)
    J[:, 4] = np.deg2rad(j5_deg)
    J[:, 5] = np.deg2rad(20 * u)
    q = robot.dh_from_controller(J)
    T = CELL.roller_in_mandrel(q, CELL.pose_home, 0.0)
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1))]
    s += np.arange(n) * 1e-6  # strictly increasing even where the roller pauses
    return task_from_frames(s, T, "joint_space")


def check_nlp_plan(task, d):
    T = CELL.roller_in_mandrel(d.q, d.pose, d.phi)  # numeric model, not the CasADi twin
    e = pose_error(T, task.T_mandrel_roller)
    assert np.linalg.norm(e[:, :3], axis=1).max() <= 1e-6
    assert np.linalg.norm(e[:, 3:], axis=1).max() <= 1e-6
    J = np.rad2deg(CELL.robot.controller_from_dh(d.q))
    lo, hi = np.rad2deg(CELL.robot.limits.lower), np.rad2deg(CELL.robot.limits.upper)
    assert np.all(J >= lo + 0.2 - 1e-6) and np.all(J <= hi - 0.2 + 1e-6)
    assert np.all(np.abs(J[:, 4]) >= 4.0 - 1e-6)
    assert np.all(np.abs(CELL.platform.ik(d.pose)) <= 0.9948)


def test_task_frames_are_roller_frames():
    task = helix_task()
    R = task.T_mandrel_roller[:, :3, :3]
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # z into the surface: towards the cylinder axis
    p = task.T_mandrel_roller[:, :3, 3]
    radial = p[:, :2] / np.linalg.norm(p[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(task.T_mandrel_roller[:, :2, 2], -radial, atol=1e-12)


def test_rule_based_helix_is_spindle_rotation_plus_a_line():
    task = helix_task()
    d = rule_based(task, CELL)
    assert d.feasible and not d.issues
    T = CELL.roller_in_mandrel(d.q, d.pose, d.phi)
    assert np.abs(pose_error(T, task.T_mandrel_roller)).max() < 1e-9
    # the contact point stays in front of the robot: the roller moves on a straight vertical line
    p = CELL.T_robot_roller(d.q)[:, :3, 3]
    assert np.ptp(p[:, 0]) < 1e-9 and np.ptp(p[:, 1]) < 1e-9
    assert np.ptp(d.pose, axis=0).max() == 0.0


def test_rule_based_reports_the_j5_limit_and_the_wrist_zone():
    up = 100 + 22 * np.sin(np.linspace(0, np.pi, 80))          # 100 -> 122 -> 100 deg
    d = rule_based(joint_space_task(up), CELL, spindle="fixed")
    over = [i for i in d.issues if i.kind == "outside_limits"]
    assert over and {i.joint for i in over} == {"J5"} and not d.feasible
    dip = 15 - 13 * np.sin(np.linspace(0, np.pi, 80))           # 15 -> 2 -> 15 deg
    d = rule_based(joint_space_task(dip), CELL, spindle="fixed")
    assert any(i.kind == "wrist_zone" and i.joint == "J5" for i in d.issues)


@pytest.mark.parametrize("profile", ["limit", "wrist"])
def test_nlp_keeps_every_margin_where_the_rule_based_plan_fails(profile):
    u = np.linspace(0, np.pi, 80)
    j5 = 100 + 22 * np.sin(u) if profile == "limit" else 15 - 13 * np.sin(u)
    task = joint_space_task(j5)
    ws = rule_based(task, CELL, spindle="fixed")
    assert not ws.feasible
    # the local NLP from the rule-based start (the global start, which may pick another branch or spindle
    # phase instead of moving the platform, is tested below)
    d = optimal(task, CELL, warm_start=ws, global_start=False)
    assert d.feasible and d.stats.success and d.stats.start.won == "warm_start"
    check_nlp_plan(task, d)
    assert np.abs(d.pose - CELL.pose_home).max() > 1e-3  # the platform did the work
    g = optimal(task, CELL, warm_start=ws)                # by default the global start is searched
    assert g.feasible and g.stats.start.searched
    check_nlp_plan(task, g)


def test_nlp_on_a_feasible_course_is_exact_and_stays_near_home():
    task = helix_task(n=100)
    d = optimal(task, CELL, NlpOptions(grid_step=None))
    check_nlp_plan(task, d)
    assert d.stats.size.n_variables == 13 * task.n and d.stats.grid.every_waypoint


def test_nlp_jacobian_nonzeros_grow_linearly():
    from planner.decompose import build_nlp
    nnz = []
    for n in (40, 80, 120):
        pr = build_nlp(helix_task(n=n), CELL, NlpOptions(), (1.0, 1.0, 1.0))
        nnz.append(pr.meta["derivatives"]["jac_g"].sparsity_out(1).nnz())
    assert nnz[2] - nnz[1] == nnz[1] - nnz[0] > 0      # affine in n: a banded problem
    assert nnz[0] < 40 * 13 * 40                         # far from dense (13 x 40 variables, 40 rows each)


@pytest.mark.parametrize("n", [60, 200])               # 4.2 mm apart: a node at every waypoint; 1.3 mm: nodes
def test_nlp_keeps_a_forearm_clearance_it_did_not_have(n):
    from constraints.collision import CollisionModel
    task = helix_task(n=n)
    model = CollisionModel.default(CELL, pairs=[("forearm", "top"), ("forearm", "spindle"), ("forearm", "chuck")])
    free = optimal(task, CELL)
    before = model.check(free.joints).min_distance.min()
    need = before + 0.03
    d = optimal(task, CELL, NlpOptions(clearance_min=need), clearance=model)
    report = model.check(d.joints, need - 1e-4)       # the collision model itself, not the NLP's rows
    assert not report.colliding.any() and d.stats.clearance.rounds >= 1
    assert d.stats.grid.every_waypoint is (n == 60)
    check_nlp_plan(task, d)


def test_a_clearance_the_decomposition_cannot_change_is_reported():
    from constraints.collision import CollisionModel
    task = helix_task(n=40)
    # the bracket is rigid with the roller and the top with the mandrel: the task fixes their distance
    model = CollisionModel.default(CELL, pairs=[("bracket", "top")])
    d0 = model.check(optimal(task, CELL).joints).min_distance.min()
    with pytest.raises(InfeasiblePlanError, match="bracket"):
        optimal(task, CELL, NlpOptions(clearance_min=d0 + 0.01, clearance_rounds=2), clearance=model)


def test_infeasible_waypoint_is_named():
    task = helix_task(n=40)
    T = task.T_mandrel_roller.copy()
    T[23, :3, 3] += [0.0, 0.0, 3.0]   # 3 m above the mandrel: out of every reach
    bad = task_from_frames(task.s, T, "bad")
    with pytest.raises(InfeasiblePlanError) as e:
        optimal(bad, CELL, NlpOptions(max_iter=60))
    assert e.value.violations and e.value.violations[0][0] == 23
    assert "waypoint 23" in str(e.value)


def test_bad_task_input():
    task = helix_task(n=10)
    with pytest.raises(InvalidInputError, match="waypoint 3"):
        task_from_frames(np.r_[task.s[:3], task.s[2], task.s[4:]], task.T_mandrel_roller)
    with pytest.raises(InvalidInputError, match="spindle"):
        rule_based(task, CELL, spindle="spin")
    with pytest.raises(InvalidInputError, match="direction"):
        task_trajectory(object(), direction=2)


def test_grid_nodes_are_an_even_spacing_with_both_ends():
    from planner.decompose.nodes import grid_nodes
    s = np.linspace(0, 0.5, 1001)
    nodes = grid_nodes(s, 0.005)
    assert nodes[0] == 0 and nodes[-1] == 1000 and len(nodes) == 101
    np.testing.assert_allclose(np.diff(s[nodes]), 0.005, atol=1e-12)
    assert grid_nodes(s, 0.0004) is None and grid_nodes(s, None) is None   # no sparser than the waypoints


def test_node_nlp_matches_the_every_waypoint_nlp_and_holds_between_nodes():
    task = helix_task(n=400)                      # 0.63 mm spacing, nodes every 5 mm
    full = optimal(task, CELL, NlpOptions(grid_step=None))
    d = optimal(task, CELL)
    assert not d.stats.grid.every_waypoint and d.stats.grid.nodes < task.n / 5
    check_nlp_plan(task, d)                       # every waypoint, not only the nodes
    from planner.decompose.nlp import objective_value
    cost = [objective_value(task, CELL, x.joints) for x in (full, d)]
    assert cost[1] <= cost[0] * 1.005             # the full objective, on every waypoint
    assert np.abs(d.pose - full.pose).max() < 1e-3 and np.abs(d.phi - full.phi).max() < 1e-2


def test_a_violation_between_nodes_becomes_a_node():
    u = np.linspace(0, np.pi, 80)
    task = joint_space_task(15 - 13 * np.sin(u))
    ws = rule_based(task, CELL, spindle="fixed")
    d = optimal(task, CELL, NlpOptions(grid_step=0.02, grid_tighten=0.0, grid_refine=np.inf), warm_start=ws,
                global_start=False)   # the grid's refinement from this start (the global start would pick another)
    from planner.decompose.nodes import grid_nodes
    g = d.stats.grid
    assert g.rounds >= 1 and not g.every_waypoint and g.nodes > len(grid_nodes(task.s, 0.02))
    check_nlp_plan(task, d)


def test_refinement_that_does_not_settle_hands_over_to_every_waypoint():
    u = np.linspace(0, np.pi, 80)
    task = joint_space_task(15 - 13 * np.sin(u))
    ws = rule_based(task, CELL, spindle="fixed")
    d = optimal(task, CELL, NlpOptions(grid_step=0.02, grid_tighten=0.0, grid_refine=np.inf, grid_rounds=0),
                warm_start=ws, global_start=False)
    assert d.stats.grid.fallback and d.stats.grid.nodes == task.n
    check_nlp_plan(task, d)


def test_an_unreachable_waypoint_between_nodes_is_named():
    task = helix_task(n=201)
    from planner.decompose.nodes import grid_nodes
    k = 101
    assert k not in grid_nodes(task.s, NlpOptions().grid_step)
    T = task.T_mandrel_roller.copy()
    T[k, :3, 3] += [0.0, 0.0, 3.0]
    with pytest.raises(InfeasiblePlanError) as e:
        optimal(task_from_frames(task.s, T, "bad"), CELL, NlpOptions(max_iter=60))
    assert e.value.violations[0][0] == k and f"waypoint {k}" in str(e.value)


def test_the_job_files_grid_step_reaches_the_nlp():
    from planner.jobs import parse_job
    from planner.pipeline import plan_course
    text = ('[mandrel]\nkind = "cylinder"\nradius = 50\nlength = 300\n[[plies]]\nangle = 45\n'
            '[decomposition]\nmethod = "nlp"\ngrid_step = {}\n')
    task = helix_task(n=120)                         # 2.1 mm between waypoints
    for step, every in ((0, True), (10, False)):
        d, plan = plan_course(task, CELL, parse_job(text.format(step)))
        assert d.stats.grid.every_waypoint is every and plan.feasible


# ---------------------------------------------------------------------------------------------------------
# the global start (issue 14) and rule_based's least-violating fallback
# ---------------------------------------------------------------------------------------------------------

def _old_denso_cell():
    """The Denso bowl cell with its former placement (platform base 330 mm in front, 80 mm below the robot
    base, 60 mm chuck, 60 mm roller tool): the cell on which the NLP started from a far branch at 65 mm."""
    from kinematics.transforms import T_from_pose
    c = Cell.denso_bowl()
    return Cell("denso_bowl_former", c.robot, c.platform, c.spindle, np.eye(4),
                T_from_pose([0.33, 0.0, -0.08, 0.0, 0.0, 0.0]), T_from_pose([0, 0, 0.06, 0, 0, 0]),
                T_from_pose([0, 0, 0.06, 0, 0, 0]))


@pytest.fixture(scope="module")
def bowl65():
    from helpers import bowl_hoop

    from planner.mandrels import Bowl
    cell = _old_denso_cell()
    hoop0 = bowl_hoop(Bowl(radius=0.065), 0)
    return cell, hoop0, rule_based(hoop0, cell, spindle="follow")


def test_rule_based_falls_back_to_the_least_violating_branch_and_names_the_joint_that_binds(bowl65):
    import itertools
    cell, task, ws = bowl65
    robot = cell.robot
    T0 = cell.flange_target(task.T_mandrel_roller[0], ws.pose[0], ws.phi[0])
    # no branch of the first waypoint is inside the Denso's limits
    with pytest.raises(Exception, match="limit"):
        robot.ik(T0, apply_limits=True)
    # brute force: every branch, every 2π turn of every joint; the least summed excess over the box
    Q, ok = robot.ik_all(T0)
    lo, hi = robot.limits.lower, robot.limits.upper

    def excess(q):
        J = robot.controller_from_dh(q)
        return np.maximum(np.maximum(lo - J, J - hi), 0.0).sum()
    best = min(excess(q + 2 * np.pi * np.array(k)) for q in Q[ok] for k in itertools.product((-1, 0, 1), repeat=6))
    assert excess(ws.q[0]) == pytest.approx(best, abs=1e-12) and best > 0
    np.testing.assert_allclose(robot.fk(ws.q[0]), T0, atol=1e-9)           # still the task's pose
    # the issues name J5, the joint that binds, not J2/J3 of the branch nearest the controller's zero
    first = {i.joint for i in ws.issues if i.index == 0 and i.kind == "outside_limits"}
    assert first == {"J5"}


def test_global_start_is_an_exact_feasible_start_on_another_branch_and_phase(bowl65):
    from planner.decompose.global_start import global_start, start_score
    cell, task, ws = bowl65
    gs = global_start(task, cell, ws)
    info = gs.stats.global_start
    assert info.won == "candidate" and info.candidates >= 8
    assert gs.feasible and info.score.bad_waypoints == 0
    assert start_score(cell, gs.q, gs.theta) < start_score(cell, ws.q, ws.theta)
    # the start still lays the course: the roller relative to the mandrel is the task (independent FK)
    e = pose_error(cell.roller_in_mandrel(gs.q, gs.pose, gs.phi), task.T_mandrel_roller)
    assert np.abs(e).max() < 1e-9
    # the spindle profile is the warm start's turned by the winning phase
    np.testing.assert_allclose(gs.phi - ws.phi, info.phase_rad, atol=1e-12)
    with pytest.raises(InvalidInputError, match="waypoints"):
        global_start(task, cell, rule_based(helix_task(n=10), CELL))


@pytest.mark.slow
def test_the_nlp_from_the_bad_warm_start_is_solved_through_the_global_start(bowl65):
    from constraints.safe_set import joint_issues
    from helpers import BOWL_NLP_OPTIONS as NLP_OPTIONS
    from planner.decompose import Decomposition, RuleStats
    cell, task, _ = bowl65
    # the bad warm start of issue 14 (1): the former rule_based fallback, the branch nearest the controller's
    # zero whatever the limits, followed continuously (J2 about -148 deg)
    rb = rule_based(task, cell, spindle="follow")
    T = cell.flange_target(task.T_mandrel_roller, rb.pose, rb.phi)
    q, near = np.empty((task.n, 6)), cell.robot.home
    for i in range(task.n):
        q[i] = near = cell.robot.ik(T[i], near=near, apply_limits=False)
    assert np.rad2deg(cell.robot.controller_from_dh(q[0]))[1] == pytest.approx(-147, abs=3)
    ws = Decomposition(task=task, q=q, pose=rb.pose, phi=rb.phi, theta=rb.theta, method="rule",
                       issues=joint_issues(q, rb.theta, cell), stats=RuleStats("follow", tuple(rb.pose[0])))
    assert not ws.feasible
    # without the global start the same NLP, same options, is infeasible from that start
    with pytest.raises(InfeasiblePlanError):
        optimal(task, cell, NLP_OPTIONS, warm_start=ws, global_start=False)
    d = optimal(task, cell, NLP_OPTIONS, warm_start=ws)
    assert d.stats.start.won == "candidate" and d.stats.start.searched
    assert d.feasible and not d.issues
    # re-checked independently: exact relative pose, joints and cranks inside their ranges
    e = pose_error(cell.roller_in_mandrel(d.q, d.pose, d.phi), task.T_mandrel_roller)
    assert np.abs(e).max() < 1e-6
    J = cell.robot.controller_from_dh(d.q)
    assert np.all(J >= cell.robot.limits.lower - 1e-9) and np.all(J <= cell.robot.limits.upper + 1e-9)
    assert np.all(np.abs(J[:, 4]) > np.deg2rad(3.5))
    assert np.all(np.abs(cell.platform.ik(d.pose)) <= cell.platform.params.theta_limit)
