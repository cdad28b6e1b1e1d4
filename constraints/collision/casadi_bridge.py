"""The CasADi bridge of the collision model: a ``casadi.Callback`` evaluating
:meth:`CollisionModel.clearance_margins` and one for its exact Jacobian (the NLP's clearance rows)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from kinematics.cell import N_JOINTS

if TYPE_CHECKING:  # pragma: no cover
    from .model import CollisionModel

__all__ = ["ClearanceCallback", "ClearanceJacobian"]


class ClearanceCallback(ca.Callback):
    """``x (13) -> clearance margins (P)`` [m] of ``model`` (rows of :attr:`CollisionModel.pairs`), with the
    exact Jacobian :class:`ClearanceJacobian`; keep the object alive while CasADi uses it."""

    def __init__(self, name: str, model: CollisionModel, minimum: float, opts: dict | None = None):
        ca.Callback.__init__(self)
        self.model, self.minimum = model, minimum
        self._jac: ClearanceJacobian | None = None
        self.construct(name, {} if opts is None else opts)

    def get_n_in(self) -> int:
        return 1

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(N_JOINTS, 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(len(self.model.pairs), 1)

    def eval(self, arg: Sequence[ca.DM]) -> list[np.ndarray]:
        return [self.model.clearance_margins(np.array(arg[0]).ravel(), self.minimum).value]

    def has_jacobian(self, *args: Any) -> bool:
        return True

    def get_jacobian(
        self, name: str, inames: Sequence[str], onames: Sequence[str], opts: Mapping[str, Any]
    ) -> ca.Function:
        self._jac = ClearanceJacobian(name, self.model, self.minimum, dict(opts))
        return self._jac


class ClearanceJacobian(ca.Callback):
    """``(x (13), out (P)) -> (P, 13)``: the gradients of :meth:`CollisionModel.clearance_margins`."""

    def __init__(self, name: str, model: CollisionModel, minimum: float, opts: dict):
        ca.Callback.__init__(self)
        self.model, self.minimum = model, minimum
        self.construct(name, opts)

    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(N_JOINTS, 1) if i == 0 else ca.Sparsity.dense(len(self.model.pairs), 1)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(len(self.model.pairs), N_JOINTS)

    def eval(self, arg: Sequence[ca.DM]) -> list[np.ndarray]:
        return [self.model.clearance_margins(np.array(arg[0]).ravel(), self.minimum).gradient]
