"""planner.online.moves: ruckig platform moves under the crank limits."""

import numpy as np
import pytest

from constraints.limits import crank_angles_and_gradient
from kinematics.errors import InvalidInputError
from planner.online import PlatformMover, crank_sensitivity

DT = 0.008


def test_crank_sensitivity_bounds_the_jacobian(cell):
    W = crank_sensitivity(cell.platform)
    _, G, _ = crank_angles_and_gradient(cell.platform, cell.pose_home)
    assert np.all(W >= np.abs(G) - 1e-12)


@pytest.mark.parametrize("offset", [
    np.r_[0, 0, 0, 0, np.radians(4.0), 0],
    np.r_[0.004, -0.003, 0.002, np.radians(1.0), np.radians(-2.0), np.radians(3.0)],
])
def test_move_to_is_a_straight_line_within_crank_limits(cell, offset):
    P = cell.platform
    m = PlatformMover(P, DT, safety=0.85)
    home = cell.pose_home
    m.reset(home)
    target = home + offset
    th_prev = P.ik(home)
    for k in range(2000):  # noqa: B007 - the cycle of arrival, asserted below
        p = m.move_to(target).copy()
        th = P.ik(p)
        v = (th - th_prev) / DT
        assert np.abs(v).max() <= P.params.velocity * 0.85 * 1.02
        # on the line home -> target
        d = p - home
        lam = d @ offset / (offset @ offset)
        assert np.allclose(d, lam * offset, atol=1e-9)
        th_prev = th
        if m.at_rest and np.allclose(p, target, atol=1e-12):
            break
    assert np.allclose(m.position, target, atol=1e-12)
    assert k < 1999


def test_a_finished_move_ends_exactly_at_its_target_and_stays(cell):
    # ruckig ends a move ~1e-17 off its target; the mover then takes the target itself, so the pose it holds
    # is the target bit for bit and the next cycles do not re-plan (before: off by ~1e-17 for ever, ruckig run
    # every cycle). The first 40 cycles of a move are a move (not at the target yet).
    m = PlatformMover(cell.platform, DT)
    home = cell.pose_home
    m.reset(home)
    target = home + np.r_[0.003, -0.002, 0.001, np.radians(0.7), np.radians(-1.3), np.radians(2.1)]
    arrived = None
    for k in range(1500):
        p = m.move_to(target)
        if k < 40:
            assert not np.array_equal(p, target)
        if arrived is None and np.array_equal(p, target):
            arrived = k
        if arrived is not None:
            assert np.array_equal(p, target) and not m.velocity.any() and m.at_rest, k
    assert arrived is not None and arrived < 1400
    # a new target after the rest: moved towards it again
    p = m.move_to(home).copy()
    assert 0.0 < np.abs(p - target).max() < 1e-3


def test_track_reaches_the_requested_rate(cell):
    m = PlatformMover(cell.platform, DT)
    m.reset(cell.pose_home)
    v = 0.5 * m.box[0] * np.r_[1, 0, 0, 0, 1, 0]
    for _ in range(200):
        m.track(m.position + v * DT, v)
    assert np.allclose(m.velocity, v, atol=1e-9)
    # and requests beyond the box are clipped
    m.track(m.position, 10 * m.box[0])
    for _ in range(300):
        m.track(m.position, 10 * m.box[0])
    assert np.all(np.abs(m.velocity) <= m.box[0] + 1e-12)


def test_bad_safety(cell):
    with pytest.raises(InvalidInputError, match="safety"):
        PlatformMover(cell.platform, DT, safety=1.5)


def test_track_hands_ruckig_the_clipped_rates(cell):
    # what track gives ruckig is numpy's minimum(maximum(v, -clip), clip) of the rate and the acceleration,
    # bit for bit (the sign of a zero, a NaN kept), whether the values are inside the box (the list passed on
    # as it is) or not; track_lists (the corrector's call, the vectors as lists) is track
    m = PlatformMover(cell.platform, DT)
    m.reset(cell.pose_home)
    handed = []

    class Recorder:                       # what ruckig's update is called with
        def __init__(self, otg):
            self.otg = otg

        def update(self, inp, out):
            handed.append((np.array(inp.target_velocity), np.array(inp.target_acceleration)))
            return self.otg.update(inp, out)

    m._otg = Recorder(m._otg)
    rng = np.random.default_rng(3)
    vc, ac = m._vclip, m._aclip
    n_inside = n_outside = 0
    for trial in range(300):
        v = rng.normal(scale=[0.02] * 6) * rng.choice([0.1, 1.0, 10.0]) * (vc / vc.min())
        a = rng.normal(scale=[0.1] * 6) * rng.choice([0.1, 1.0, 10.0]) * (ac / ac.min())
        if trial % 7 == 0:
            v[trial % 6], a[(trial + 1) % 6] = -0.0, np.nan
        inside = bool(np.all(np.abs(v) <= vc.min()))
        n_inside += inside
        n_outside += not inside
        lists = trial % 2 == 1
        tgt = m.position.copy()
        if lists:
            m.track_lists(tgt.tolist(), v.tolist(), a.tolist())
        else:
            m.track(tgt, v, a)
        want_v, want_a = np.minimum(np.maximum(v, -vc), vc), np.minimum(np.maximum(a, -ac), ac)
        got_v, got_a = handed.pop()
        assert got_v.tobytes() == want_v.tobytes()
        assert got_a.tobytes() == want_a.tobytes()
        assert m.target.tobytes() == tgt.tobytes()
        m.reset(cell.pose_home)
    assert n_inside > 50 and n_outside > 50
