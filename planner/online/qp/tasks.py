"""The online QP's costs (mink style: one object per task), quadratic with constant weights."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .context import NX, QpContext

Array = np.ndarray

__all__ = ["PlanTrackingTask", "PlatformHomeTask", "PlatformRateTask", "SCALE", "Task"]

SCALE = np.r_[np.full(3, 1.0 / 0.005**2), np.full(3, 1.0 / 0.1**2)]
"""Platform pose normalisation: 5 mm ~ 0.1 rad (rotations preferred)."""
_SCALE = SCALE


class Task(Protocol):
    """A quadratic cost ``sum_i w_i (x_i - t_i)^2`` with constant weights ``w (12,)`` and targets ``t``."""

    name: str

    def weights(self) -> Array: ...

    def linear(self, ctx: QpContext, out: Array) -> None: ...


class PlanTrackingTask:
    """The serial joints follow the reference: ``w (dq - dq_ref)^2``."""

    name = "plan_tracking"

    def __init__(self, w: Array):
        self.w = np.r_[w, np.zeros(6)]
        self._m2w = -2.0 * self.w[:6]

    def weights(self) -> Array:
        return self.w

    def linear(self, ctx: QpContext, out: Array) -> None:
        out[:6] += self._m2w * ctx.dq_ref


class PlatformHomeTask:
    """Small excursion from the plan's platform pose: ``w (p_cmd + dp - p_plan(k+1))^2``."""

    name = "platform_home"

    def __init__(self, w: float):
        self.w = np.r_[np.zeros(6), w * _SCALE]
        self._m2w = -2.0 * self.w[6:]
        self._d = np.zeros(6)

    def weights(self) -> Array:
        return self.w

    def linear(self, ctx: QpContext, out: Array) -> None:
        d = np.subtract(ctx.pose_plan, ctx.pose_cmd, out=self._d)
        d *= self._m2w
        out[6:NX] += d


class PlatformRateTask:
    """Platform rates near the plan's and smooth: ``w_rate (dp - dp_plan)^2 + w_smooth (dp - dp_prev)^2``."""

    name = "platform_rate"

    def __init__(self, w_rate: float, w_smooth: float):
        self.w_smooth = w_smooth * _SCALE
        self.w_rate = w_rate * _SCALE
        self.w = np.r_[np.zeros(6), (w_rate + w_smooth) * _SCALE]
        self._t, self._t2 = np.zeros(6), np.zeros(6)

    def weights(self) -> Array:
        return self.w

    def linear(self, ctx: QpContext, out: Array) -> None:
        t = self._t
        np.multiply(self.w_smooth, ctx.dp_prev, out=t)
        t += np.multiply(self.w_rate, ctx.dp_plan, out=self._t2)
        t *= -2.0
        out[6:NX] += t
