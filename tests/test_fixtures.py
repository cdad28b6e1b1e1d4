"""The shared fixtures of conftest.py cannot be changed by one test under the others."""

import pytest

from planner.scenarios import WRIST_DIP, crop_plan, default_course_plan


def test_the_shared_cell_is_read_only(cell, denso_cell):
    for c in (cell, denso_cell):
        with pytest.raises(ValueError, match="read-only"):
            c.T_world_robot[0, 3] = 1.0
        with pytest.raises(ValueError, match="read-only"):
            c.T_flange_roller[2, 3] += 0.1


def test_the_cached_course_plans_and_their_crops_are_read_only(wrist_dip_plan, wrist_crossing_plan):
    assert wrist_dip_plan is default_course_plan(WRIST_DIP)
    names = ("t", "s", "q", "pose", "phi", "theta", "T_mandrel_roller")
    crop = crop_plan(wrist_dip_plan, 10, 20)
    for p, shared in ((wrist_dip_plan, names), (wrist_crossing_plan, names), (crop, names[1:])):
        for name in shared:                 # a crop's arrays are views of the cached plan's (its times are new)
            with pytest.raises(ValueError, match="read-only"):
                getattr(p, name)[0] = 0.0
    crop.t[0] = 1.0
    assert wrist_dip_plan.t[10] == pytest.approx(10 * wrist_dip_plan.dt)
