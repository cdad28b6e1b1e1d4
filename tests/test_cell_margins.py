import casadi as ca
import numpy as np
import pytest

from constraints.cell_margins import CellMargins, numba_available
from constraints.limits import JointLimits
from kinematics import InvalidInputError, UnreachableError
from kinematics.cell import Cell

CELLS = [Cell.default(), Cell.denso_bowl()]
IDS = [c.name for c in CELLS]
BACKENDS = ["numba", "reference"] if numba_available() else ["reference"]


def random_x(cell, rng):
    q = cell.robot.random_q(1, rng, margin=0.1)[0]
    while True:
        pose = cell.pose_home + rng.uniform(-1, 1, 6) * np.r_[0.015, 0.015, 0.015, 0.05, 0.05, 0.05]
        det = cell.platform.ik_detail(pose)
        if det.reachable.all():
            return np.r_[q, pose, rng.uniform(-3, 3)]


@pytest.mark.parametrize("cell", CELLS, ids=IDS)
def test_fast_kernel_equals_the_reference_producers(cell):
    rng = np.random.default_rng(0)
    for kw in ({}, {"sides": (1.0, -1.0, 1.0), "minimums": (0.1, 0.02, 0.2), "min_tangency": 0.1,
                    "limits": JointLimits.from_cell(cell, spindle_position=(-2.0, 2.5))}):
        cm = CellMargins(cell, **kw)
        for _ in range(20):
            x = random_x(cell, rng)
            a, b = cm.evaluate(x), cm.reference(x)
            assert a.names == b.names == cm.names and a.gradient.shape == (cm.size, 13)
            np.testing.assert_allclose(a.value, b.value, atol=1e-13)
            np.testing.assert_allclose(a.gradient, b.gradient, atol=1e-11)


@pytest.mark.parametrize("cell", CELLS, ids=IDS)
def test_all_margin_gradients_match_central_differences(cell):
    cm = CellMargins(cell, sides=(1.0, 1.0, 1.0))
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(5):
        x = random_x(cell, rng)
        m = cm.evaluate(x)
        G = np.empty_like(m.gradient)
        for k in range(13):
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            G[:, k] = (cm.evaluate(xp).value - cm.evaluate(xm).value) / (2 * h)
        np.testing.assert_allclose(m.gradient, G, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("cell", CELLS, ids=IDS)
def test_casadi_twin_equals_the_numeric_margins(cell):
    cm = CellMargins(cell, sides=(-1.0, 1.0, -1.0), limits=JointLimits.from_cell(cell, spindle_position=(-4, 4)))
    xs = ca.SX.sym("x", 13)
    g = cm.sx(xs)
    f = ca.Function("f", [xs], [g, ca.jacobian(g, xs)])
    rng = np.random.default_rng(2)
    for _ in range(10):
        x = random_x(cell, rng)
        m = cm.evaluate(x)
        v, G = f(x)
        np.testing.assert_allclose(np.array(v).ravel(), m.value, atol=1e-12)
        np.testing.assert_allclose(np.array(G), m.gradient, atol=1e-10)


@pytest.mark.parametrize("backend", BACKENDS)
def test_errors_are_named(backend):
    cell = CELLS[0]
    cm = CellMargins(cell, backend=backend)
    with pytest.raises(InvalidInputError, match="x"):
        cm.evaluate(np.zeros(12))
    with pytest.raises(InvalidInputError, match="x"):
        cm.evaluate(np.r_[np.zeros(12), np.inf])
    x = np.r_[cell.robot.home, cell.pose_home + np.r_[0, 0, 0.3, 0, 0, 0], 0.0]
    with pytest.raises(UnreachableError):
        cm.evaluate(x)
    with pytest.raises(InvalidInputError, match="sides"):
        CellMargins(cell, sides=(0.5, None, None))
    with pytest.raises(InvalidInputError, match="backend"):
        CellMargins(cell, backend="fortran")
    with pytest.raises(InvalidInputError, match="sides"):
        CellMargins(cell).sx(ca.SX.sym("x", 13))
