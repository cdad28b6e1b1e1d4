import numpy as np

from experiments.bowl_radius import THESIS_OFFSET, bowl_courses, feasible
from kinematics import Cell
from planner.mandrels import Bowl

CELL = Cell.denso_bowl()


def test_bowl_courses_lie_on_the_bowl_with_roller_frames():
    bowl = Bowl(radius=0.06)
    courses = bowl_courses(bowl)
    assert any(c.name.startswith("hoop") for c in courses) and any(c.name.startswith("rim") for c in courses)
    for c in courses:
        T = c.T_mandrel_roller
        assert bowl.distance(T[:, :3, 3]).max() < 1e-9
        np.testing.assert_allclose(-T[:, :3, 2], bowl.normal(T[:, :3, 3]), atol=1e-9)  # z into the surface
        R = T[:, :3, :3]
        np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


def test_thesis_offset_is_inside_the_platform_range():
    theta = CELL.platform.ik(CELL.pose_home + THESIS_OFFSET)
    assert np.all(np.abs(theta) <= 0.9948)


def test_small_bowls_are_feasible_large_ones_are_not():
    assert feasible(CELL, 0.045, "stationary")
    assert not feasible(CELL, 0.090, "stationary")
    assert not feasible(CELL, 0.090, "thesis_offset")


def test_moving_the_platform_extends_the_range():
    # 64 mm: beyond the still platform, inside what the NLP reaches by moving it (experiment result)
    assert not feasible(CELL, 0.064, "stationary")
    assert feasible(CELL, 0.064, "nlp")
