"""Session-scoped fixtures for what many test files build: the two cells and the thesis §7.3 course plans.

Shared objects are read-only: the cells' placement arrays and the plans' arrays are write-protected, so a
test that modifies one fails loudly instead of changing the fixture under the other tests (a test that needs
to change a cell or a plan builds its own).
"""

from __future__ import annotations

import pytest

from kinematics.cell import Cell
from planner.plan import Plan
from planner.scenarios import WRIST_CROSSING, WRIST_DIP, default_course_plan

_CELL_ARRAYS = ("stationary_offset", "T_world_robot", "T_world_platform", "T_top_mandrel", "T_flange_roller")


def _read_only_cell(cell: Cell) -> Cell:
    for name in _CELL_ARRAYS:
        getattr(cell, name).setflags(write=False)
    return cell


@pytest.fixture(scope="session")
def cell() -> Cell:
    """``Cell.default()``: the Fanuc M-20iA cell (placement arrays read-only)."""
    return _read_only_cell(Cell.default())


@pytest.fixture(scope="session")
def denso_cell() -> Cell:
    """``Cell.denso_bowl()``: the Denso VP6242G cell of the bowl simulation (placement arrays read-only)."""
    return _read_only_cell(Cell.denso_bowl())


@pytest.fixture(scope="session")
def wrist_dip_plan() -> Plan:
    """Test Two's stationary plan (``planner.scenarios.WRIST_DIP``) for ``Cell.default()``."""
    return default_course_plan(WRIST_DIP)


@pytest.fixture(scope="session")
def wrist_crossing_plan() -> Plan:
    """The wrist-crossing course's stationary plan (``planner.scenarios.WRIST_CROSSING``)."""
    return default_course_plan(WRIST_CROSSING)

