"""The one value object every constraint returns: signed margins and their gradients over the 13 cell joints.

A margin ``g(x) >= 0`` is safe; its value is in metres or radians (each producer says which), and
``gradient = dg/dx`` is taken with respect to the 13 cell joints ``x = (q (6) [rad], platform pose (6)
[m, rad], phi [rad])`` in the order of :mod:`kinematics.cell` (rate margins take it with respect to the
13 joint rates instead; their producers say so). The online QP stacks them as ``-gradient @ dx <= value``
(the linearisation ``g(x + dx) ~ value + gradient @ dx >= 0``); the offline NLP uses the ``*_sx`` twins.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from kinematics.cell import N_JOINTS
from kinematics.errors import InvalidInputError

Array = NDArray[np.float64]

__all__ = ["N_JOINTS", "Margin", "stack_margins"]


class Margin(NamedTuple):
    """Signed margins (positive = safe) and their gradients.

    Attributes:
        value: ``(m,)`` margins [m or rad, per row; see the producer].
        gradient: ``(m, 13)`` d value / d x over the 13 cell joints (q, pose, phi).
        names: ``m`` row names, e.g. ``"q5_upper"``, ``"crank3_lower"``, ``"wrist"``.
    """

    value: Array
    gradient: Array
    names: tuple[str, ...]

    @property
    def size(self) -> int:
        """Number of rows ``m``."""
        return len(self.names)

    def violated(self, tol: float = 0.0) -> tuple[str, ...]:
        """Names of the rows with ``value < -tol``."""
        return tuple(n for n, v in zip(self.names, self.value.tolist()) if v < -tol)

    def select(self, names: Iterable[str]) -> Margin:
        """The rows named ``names`` (in that order); raises naming an unknown row and the known ones."""
        index = {n: i for i, n in enumerate(self.names)}
        rows = []
        for n in names:
            if n not in index:
                raise InvalidInputError(f"Margin.select: no row {n!r}; rows are {', '.join(self.names)}")
            rows.append(index[n])
        return Margin(self.value[rows], self.gradient[rows], tuple(self.names[i] for i in rows))

    def linear_inequality(self) -> tuple[Array, Array]:
        """``(G (m, 13), h (m,))`` of the QP inequality ``G dx <= h`` that keeps the linearised
        margin >= 0."""
        return -self.gradient, self.value.copy()


def stack_margins(margins: Iterable[Margin]) -> Margin:
    """One :class:`Margin` of several, rows in order; names must stay unique."""
    ms = list(margins)
    if not ms:
        return Margin(np.zeros(0), np.zeros((0, N_JOINTS)), ())
    names = tuple(n for m in ms for n in m.names)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InvalidInputError(f"stack_margins: duplicate row names {dup}")
    return Margin(
        np.concatenate([m.value for m in ms]), np.concatenate([m.gradient for m in ms], axis=0), names
    )
