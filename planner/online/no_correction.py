"""The baseline without correction: the platform stays at its planned pose, the serial robot follows the
plan as it is (no compensation pose) — the thesis's "without the algorithm" runs (Fig. 7.13/7.15, solid)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .policy import CellState, PlanData, PolicyOutput

if TYPE_CHECKING:
    from kinematics.cell import Cell

__all__ = ["NoCorrection"]


class NoCorrection:
    """Platform at the plan's pose; ``compensate`` is False."""

    name = "none"
    compensate = False
    tracking = False
    uses_estimate = False

    def bind(self, cell: Cell, data: PlanData, dt: float) -> None:
        """Nothing to set up: the offset is always zero."""
        self._zero6 = np.zeros(6)

    def reset(self, state: CellState | None) -> None:
        """Nothing to reset."""

    def decide(self, state: CellState) -> PolicyOutput:
        """Zero offset: the plan's platform pose of the next sample."""
        return PolicyOutput(self._zero6, self._zero6, "")
