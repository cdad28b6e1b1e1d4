"""Collision clearance from the job file: schema (mm -> m, pair names), the job's collision model (the mandrel as a
closed solid), the NLP keeping a clearance, courses that cannot keep it reported by pair, waypoint and mm."""

import math
import re

import numpy as np
import pytest

from constraints.collision import CollisionModel
from planner.jobs import JobFileError, parse_job
from planner.jobs.schema import CLEARANCE_BODIES, PLATFORM_BODIES, ROBOT_BODIES
from planner.mandrels import mandrel_from_dict
from planner.clearance import clearance_model
from planner.jobs.build import build_mandrel, placement_T
from planner.pipeline import plan_job

# a short course (about 65 mm, 14 waypoints) near the chuck end of a cylinder, where the forearm comes close
JOB = """name = "clr"
unit = "{unit}"
[mandrel]
kind = "cylinder"
radius = {radius}
length = {length}
placement = [0, 0, {z}, 0, 0, 0]
[[plies]]
angle = 45
tows = 8
tow_width = {tow}
courses = 1
region = [0, {region}]
[decomposition]
method = "{method}"
{extra}
"""


def job_text(method="nlp", extra="", unit="mm"):
    s = 1.0 if unit == "mm" else 1e-3
    return JOB.format(unit=unit, radius=50 * s, length=300 * s, z=20 * s, tow=3.175 * s, region=60 * s,
                      method=method, extra=extra)


# ------------------------------------------------------------------------------------------------ schema
def test_clearance_is_a_length_in_the_file_unit_and_pairs_are_robot_side_first():
    mm = parse_job(job_text(extra='clearance = 25\nclearance_pairs = [["top", "forearm"], ["head", "mandrel"]]'))
    m = parse_job(job_text(unit="m", extra='clearance = 0.025\nclearance_pairs = [["forearm", "top"], '
                                           '["mandrel", "head"]]'))
    for job in (mm, m):
        dec = job.spec.decomposition
        assert dec.clearance == pytest.approx(0.025, rel=1e-12)
        assert dec.clearance_pairs == [["forearm", "top"], ["head", "mandrel"]]
    dec = parse_job(job_text()).spec.decomposition
    assert dec.clearance is None and dec.clearance_pairs is None
    assert parse_job(job_text()).content_hash != mm.content_hash        # a batch re-plans a job given a clearance


@pytest.mark.parametrize("pairs, field, needles", [
    ('[["forearm", "top"], ["forearm", "spindel"]]', "decomposition.clearance_pairs[1][1]",
     ["'spindel' is not allowed", "'head', 'bracket', 'flange', 'forearm', 'top', 'spindle', 'chuck' or 'mandrel'"]),
    ('[["forarm", "top"]]', "decomposition.clearance_pairs[0][0]", ["'forarm'", "'forearm'"]),
    ('[["forearm", "head"]]', "decomposition.clearance_pairs[0]",
     ["[forearm, head]", "robot side: head, bracket, flange, forearm", "platform side: top, spindle, chuck, mandrel"]),
    ('[["forearm"]]', "decomposition.clearance_pairs[0]", ["at least 2"]),
    ('[["forearm", "top"], ["top", "forearm"]]', "decomposition.clearance_pairs", ["[forearm, top] is listed twice"]),
])
def test_a_bad_pair_names_the_field_the_name_and_the_allowed_names(pairs, field, needles):
    text = job_text(extra=f"clearance = 20\nclearance_pairs = {pairs}")
    with pytest.raises(JobFileError) as ei:
        parse_job(text)
    err = ei.value
    assert field in err.fields, str(err)
    prob = next(p for p in err.problems if p.field == field)
    assert prob.line == text.splitlines().index(f"clearance_pairs = {pairs}") + 1
    for n in needles:
        assert n in prob.message, (n, prob.message)


def test_pairs_without_a_clearance_and_a_negative_clearance_are_errors():
    with pytest.raises(JobFileError) as ei:
        parse_job(job_text(extra='clearance_pairs = [["forearm", "top"]]'))
    assert ei.value.fields == ["decomposition.clearance_pairs"] and "needs clearance" in str(ei.value)
    with pytest.raises(JobFileError) as ei:
        parse_job(job_text(extra="clearance = -5"))
    assert ei.value.fields == ["decomposition.clearance"] and ">= 0" in str(ei.value)


def test_the_schema_body_names_are_the_collision_models():
    job = parse_job(job_text(extra="clearance = 20"))
    cell = job.build_cell()
    model = CollisionModel.default(cell, mandrel=build_mandrel(job).to_solid(placement_T(job)))
    assert set(model.bodies) == set(CLEARANCE_BODIES)
    robot_frames = {"link1", "link2", "link3", "link4", "link5", "link6", "flange", "roller"}
    assert {n for n, b in model.bodies.items() if b.frame in robot_frames} == set(ROBOT_BODIES)
    assert {n for n, b in model.bodies.items() if b.frame not in robot_frames} == set(PLATFORM_BODIES)


# ------------------------------------------------------------------------------------------------ the model
def _cylinder_distance(P, R, L):
    """Signed distance [m] of points ``P (K, 3)`` (cylinder frame) from the solid 0 <= z <= L, rho <= R."""
    rho, z = np.hypot(P[:, 0], P[:, 1]), P[:, 2]
    out = np.hypot(np.maximum(rho - R, 0.0), np.maximum(np.maximum(-z, z - L), 0.0))
    inside = np.minimum(np.minimum(R - rho, z), L - z)
    return np.where(out > 0, out, -inside)


def test_the_mandrel_solid_is_the_capped_placed_cylinder():
    """The forearm's distance to the job's mandrel (capped mesh, placed) against the analytic solid cylinder,
    along the NLP's plan (the forearm passes over the cylinder's far end) and with the platform 40 mm lower
    and higher (clear of it, and into it)."""
    job = parse_job(job_text(extra="clearance = 0"))
    cell = job.build_cell()
    model = clearance_model(job, cell)
    assert model.pairs == (("forearm", "top"), ("forearm", "spindle"), ("forearm", "chuck"), ("forearm", "mandrel"))
    V = model.bodies["mandrel"].samples
    assert V[:, 2].min() == pytest.approx(0.02) and V[:, 2].max() == pytest.approx(0.32)   # placed 20 mm up
    X0 = plan_job(job).courses[0].decomposition.joints
    up = np.r_[np.zeros(8), 0.04, np.zeros(4)]                     # platform z
    X = np.vstack([X0, X0 - up, (X0 + up)[6::4]])                # (penetration is the slow case)
    got = model.check(X).distance[:, 3]
    fa = model.bodies["forearm"]
    r, length = fa.dims
    u = np.linspace(-0.5, 0.5, 4001) * length
    seg = np.c_[np.zeros((len(u), 2)), u, np.ones(len(u))]        # the capsule's axis, body frame
    sag = 0.01 ** 2 / (8 * 0.05)                                   # chords of the 10 mm mesh on r = 50 mm
    exact = []
    for x in X:
        T_world_link4 = cell.T_world_robot @ cell.robot.frames(x[:6])[3]
        T_geom_world = np.linalg.inv(cell.T_world_mandrel(x[6:12], x[12]) @ placement_T(job))
        P = (T_geom_world @ T_world_link4 @ fa.T_frame_body @ seg.T).T[:, :3]
        exact.append(_cylinder_distance(P, 0.05, 0.3).min() - r)
    exact = np.array(exact)
    out, deep = exact > 0, exact < -sag
    # the inscribed mesh, the penetration depth a lower bound (the uncapped tube reads -170 mm here: its open
    # end counts the forearm's samples beyond it as inside)
    assert np.all(got >= exact - 1e-4)
    assert np.all(got[out] <= exact[out] + sag + 1e-4)
    assert deep.any() and np.all(got[deep] < 0)
    assert got[:len(X0)].min() < 0.03                              # the plan does pass close


@pytest.mark.parametrize("spec, closed", [
    ({"kind": "cylinder", "radius": 0.05, "length": 0.3}, True),
    ({"kind": "cone", "radius_start": 0.1, "radius_end": 0.0, "length": 0.3}, True),
    ({"kind": "torus", "major_radius": 0.2, "minor_radius": 0.05}, True),
    ({"kind": "plane"}, False),                    # no solid side
    ({"kind": "bowl"}, False),                     # the cap would fold onto the flat rim
])
def test_which_mandrels_are_closed_solids(spec, closed):
    m = mandrel_from_dict(spec)
    solid = m.to_solid()
    assert (solid is not None) is closed
    if closed:
        exact = {"cylinder": math.pi * 0.05 ** 2 * 0.3, "cone": math.pi * 0.1 ** 2 * 0.3 / 3,
                 "torus": 2 * math.pi ** 2 * 0.2 * 0.05 ** 2}[spec["kind"]]
        assert solid.is_volume and solid.volume == pytest.approx(exact, rel=0.02)   # inscribed chords


def test_a_pair_with_a_mandrel_that_is_no_solid_is_a_job_error():
    text = ('[mandrel]\nkind = "plane"\n[[plies]]\n[decomposition]\nclearance = 20\n'
            'clearance_pairs = [["forearm", "top"], ["head", "mandrel"]]\n')
    job = parse_job(text)
    with pytest.raises(JobFileError) as ei:
        clearance_model(job, job.build_cell())
    assert ei.value.fields == ["decomposition.clearance_pairs"] and "plane mandrel is not a closed solid" in str(ei.value)
    model = clearance_model(parse_job(text.replace(', ["head", "mandrel"]', "")), job.build_cell())
    assert model.pairs == (("forearm", "top"),) and "mandrel" not in model.bodies
    assert clearance_model(parse_job(text.replace("clearance = 20\n", "").replace("clearance_pairs", "# ")),
                           job.build_cell()) is None


# ------------------------------------------------------------------------------------------------ planning
def _one(job):
    pj = plan_job(job)
    planned, results = pj.courses, pj.results
    assert len(results) == 1
    return (planned[0] if planned else None), results[0]


def test_the_nlp_keeps_a_clearance_it_did_not_have():
    free_job = parse_job(job_text())
    free, res = _one(free_job)
    assert res.status == "ok" and "clearance" not in free.plan.meta
    job0 = parse_job(job_text(extra="clearance = 0"))
    model = clearance_model(job0, job0.build_cell())
    before = model.check(free.decomposition.joints)
    job = parse_job(job_text(extra=f"clearance = {(before.min_distance.min() + 0.02) * 1e3:.3f}"))
    need = job.spec.decomposition.clearance
    pc, res = _one(job)
    assert res.status == "ok", res.message
    rep = model.check(pc.decomposition.joints, need - 1e-4)       # the collision model, not the NLP's rows
    assert not rep.colliding.any()
    assert pc.decomposition.stats.clearance.rounds >= 1
    meta = pc.plan.meta["clearance"]
    i = int(np.argmin(rep.min_distance))
    assert meta["ok"] and pc.plan.feasible and meta["minimum_m"] == pytest.approx(need, abs=1e-9)
    assert meta["min_distance_m"] == pytest.approx(rep.min_distance[i], abs=1e-9)
    assert tuple(meta["pair"]) == rep.pairs[rep.worst_pair[i]] and meta["waypoint"] == i
    assert set(meta["pairs"]) == {"forearm-top", "forearm-spindle", "forearm-chuck", "forearm-mandrel"}


def test_a_clearance_the_decomposition_cannot_change_fails_the_course_naming_the_pair():
    # the bracket moves with the roller, the top with the mandrel: the course fixes their distance
    job0 = parse_job(job_text(method="rule", extra='clearance = 0\nclearance_pairs = [["bracket", "top"]]'))
    pc, res = _one(job0)
    d0 = pc.plan.meta["clearance"]["min_distance_m"]
    job = parse_job(job_text(extra=f'clearance = {(d0 + 0.01) * 1e3:.3f}\nclearance_pairs = [["bracket", "top"]]'))
    pc, res = _one(job)
    assert pc is None and res.status == "failed"
    assert "InfeasiblePlanError" in res.message and "bracket–top" in res.message
    assert re.search(r"waypoint \d+: [\d.]+ mm", res.message), res.message


def test_a_rule_based_plan_below_the_clearance_is_kept_and_reported():
    job0 = parse_job(job_text(method="rule", extra="clearance = 0"))
    pc0, _ = _one(job0)
    chk = pc0.plan.meta["clearance"]
    need = chk["min_distance_m"] + 0.005
    job = parse_job(job_text(method="rule", extra=f"clearance = {need * 1e3:.3f}"))
    pc, res = _one(job)
    model = clearance_model(job, job.build_cell())
    rep = model.check(pc.decomposition.joints, need - 1e-4)
    i = int(np.argmin(rep.min_distance))
    a, b = rep.pairs[rep.worst_pair[i]]
    assert res.status == "infeasible" and res.plan == "plans/ply0_c00.npz" and pc is not None   # nothing lost
    assert f"clearance {a}–{b} at waypoint {i} is {rep.min_distance[i] * 1e3:.1f} mm" in res.message, res.message
    assert f"{int(rep.colliding.sum())} waypoint" in res.message
    meta = pc.plan.meta
    assert not pc.plan.feasible and not meta["clearance"]["ok"]
    assert meta["clearance"]["colliding_waypoints"] == np.nonzero(rep.colliding)[0].tolist()
