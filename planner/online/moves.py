"""Jerk-limited platform moves (ruckig) under the crank velocity, acceleration and jerk limits.

Every platform target a policy asks for goes through one :class:`PlatformMover`, a 6-DOF ruckig generator
in the pose coordinates (x, y, z, alpha, beta, gamma). The crank limits reach it through ``W = max |d theta
/ d pose|`` (elementwise over poses around home, computed once, :func:`crank_sensitivity`):

- :meth:`PlatformMover.move_to` (point-to-point: the rule-based offset in and out): for the move
  direction ``u`` the per-axis limits are ``kappa |u_j|`` with ``kappa = safety · theta_dot_max / max_i
  sum_j W_ij |u_j|`` (likewise acceleration and jerk), with phase synchronisation, so the move is a
  straight line in pose space and no crank exceeds its limits.
- :meth:`PlatformMover.track` (the QP's rate for the next cycle): ruckig's velocity interface reaches the
  requested pose rate under per-axis limits ``safety · theta_dot_max / max_i W_ij`` (likewise acceleration
  and jerk). The QP itself keeps the crank rates and the rate changes (its linearised rows) and
  re-linearises at the pose really commanded, so ruckig only adds the jerk shaping. (A moving *position*
  target re-set every cycle would make ruckig back up to arrive with the requested speed.)

Crank *position* limits are not left to ruckig: the corrector checks each commanded pose's crank angles
and holds the last safe command (:mod:`planner.online.corrector`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from kinematics.errors import InvalidInputError

if TYPE_CHECKING:
    from kinematics.platform import Rss6Platform

Array = np.ndarray

__all__ = ["PlatformMover", "crank_sensitivity"]

REST_TOL = 1e-12  # [m, rad, m/s, rad/s] a finished move this close to its target, this slow, is at it


def crank_sensitivity(platform: Rss6Platform, poses: ArrayLike | None = None) -> Array:
    """``W (6, 6)``: elementwise max of ``|d theta / d pose|`` over ``poses (M, 6)`` (default: home and
    ±12 mm / ±4 deg along each axis) [rad/m, rad/rad]."""
    from constraints.limits import crank_angles_and_gradient

    home = np.asarray(platform.home_pose, float)
    if poses is None:
        d = np.r_[[0.012] * 3, [np.radians(4.0)] * 3]
        poses = [home] + [home + s * d[j] * np.eye(6)[j] for j in range(6) for s in (-1.0, 1.0)]
    W = np.zeros((6, 6))
    for p in np.asarray(poses, float):
        _, G, _ = crank_angles_and_gradient(platform, p)
        W = np.maximum(W, np.abs(G))
    return W


class PlatformMover:
    """The platform's jerk-limited move generator (one per corrector, set up once).

    Args:
        platform: the :class:`kinematics.platform.Rss6Platform` (its crank velocity/acceleration/jerk).
        dt: control period [s].
        safety: fraction of the crank limits used, in (0, 1].
    """

    def __init__(self, platform: Rss6Platform, dt: float, safety: float = 0.85) -> None:
        from ruckig import (
            ControlInterface,
            InputParameter,
            OutputParameter,
            Result,
            Ruckig,
            RuckigError,
            Synchronization,
        )

        if not 0.0 < safety <= 1.0:
            raise InvalidInputError(f"safety: must be in (0, 1], got {safety}")
        P = platform.params
        self.dt = float(dt)
        self.W = crank_sensitivity(platform)
        self._crank = np.array([P.velocity, P.acceleration, P.jerk]) * safety
        colmax = self.W.max(axis=0)
        self.box = self._crank[:, None] / colmax[None, :]          # (3, 6): vel/acc/jerk per axis
        self._vclip, self._aclip = 0.99 * self.box[0], 0.99 * self.box[1]
        # the clip box as lists (track's clip in Python floats: numpy's maximum / minimum, elementwise)
        self._vclip_l, self._nvclip_l = self._vclip.tolist(), (-self._vclip).tolist()
        self._aclip_l, self._naclip_l = self._aclip.tolist(), (-self._aclip).tolist()
        self._vmin, self._amin = float(self._vclip.min()), float(self._aclip.min())
        self._zeros_l = [0.0] * 6
        self._otg = Ruckig(6, self.dt)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        self._Result = Result
        self._Error = RuckigError
        self._sync_phase, self._sync_time = Synchronization.Phase, Synchronization.Time
        self._ci_pos, self._ci_vel = ControlInterface.Position, ControlInterface.Velocity
        self.position = np.zeros(6)
        # element writes through memoryviews: ruckig's lists copied in at about half numpy's `a[:] = list`
        self._pos_mv: Any = self.position.data
        self._working, self._finished = Result.Working, Result.Finished
        self.target = np.zeros(6)
        self._tgt_mv: Any = self.target.data
        self.failures = 0
        self._mode = ""
        self.reset(np.zeros(6))

    def _set_limits(self, lim: Array) -> None:
        inp = self._inp
        inp.max_velocity = lim[0].tolist()
        inp.max_acceleration = lim[1].tolist()
        inp.max_jerk = lim[2].tolist()

    def reset(self, pose: ArrayLike) -> None:
        """At rest at ``pose (6,)``."""
        p = [float(v) for v in np.asarray(pose, float)]
        inp = self._inp
        inp.current_position = p
        inp.current_velocity = [0.0] * 6
        inp.current_acceleration = [0.0] * 6
        inp.target_position = p
        inp.target_velocity = [0.0] * 6
        inp.target_acceleration = [0.0] * 6
        inp.control_interface = self._ci_pos
        self.position[:] = p
        self.target[:] = p
        self._target_list = list(p)
        self._resting = False
        self._mode = ""

    def direction_limits(self, u: Array) -> Array:
        """``(3, 6)`` per-axis velocity/acceleration/jerk limits of a straight move along ``u (6,)``."""
        a = np.abs(u)
        scale = float((self.W @ a).max())
        if scale <= 0.0:
            return self.box.copy()
        lim = self._crank[:, None] * a[None, :] / scale
        return np.maximum(lim, 1e-6 * self.box)

    def move_to(self, target: Array) -> Array:
        """Point-to-point move towards ``target (6,)`` (re-planned when the target changes); returns the
        next pose (a view of :attr:`position`)."""
        return self.move_to_list(target, target.tolist())

    def move_to_list(self, target: Array, target_list: list[float]) -> Array:
        """:meth:`move_to` with ``target.tolist()`` given too (the corrector has it from its finiteness
        test)."""
        same = target_list == self._target_list
        if self._mode == "move" and self._resting and same:
            return self.position                 # arrived and at rest: nothing to compute
        if self._mode != "move" or not same:
            self._mode = "move"
            self.target[:] = target
            self._target_list = target_list
            lim = self.direction_limits(target - self.position)
            # re-planned while moving: the limits must admit the current state (ruckig rejects it otherwise;
            # the corrector's crank-rate check still bounds the result)
            np.maximum(lim[0], 1.001 * np.abs(self.velocity), out=lim[0])
            np.maximum(lim[1], 1.001 * np.abs(np.asarray(self._inp.current_acceleration)), out=lim[1])
            self._set_limits(lim)
            self._inp.control_interface = self._ci_pos
            self._inp.synchronization = self._sync_phase
            self._inp.target_position = target_list
            self._inp.target_velocity = [0.0] * 6
        return self._run()

    @property
    def velocity(self) -> Array:
        """``(6,)`` the pose rate of :attr:`position` [m/s, rad/s] (a copy of the generator's state)."""
        return np.array(self._inp.current_velocity)

    def track(self, target: Array, target_velocity: Array, target_acceleration: Array | None = None) -> Array:
        """Reach the pose rate ``target_velocity (6,)`` (and ``target_acceleration``), clipped to the box,
        with jerk-limited shaping; ``target (6,)`` is recorded. Returns the next pose (a view of
        :attr:`position`)."""
        self.target[:] = target
        return self.track_lists(self.target.tolist(), target_velocity.tolist(),
                                None if target_acceleration is None else target_acceleration.tolist())

    def track_lists(self, target: list[float], target_velocity: list[float],
                    target_acceleration: list[float] | None) -> Array:
        """:meth:`track` of the three vectors given as lists of 6 floats (as ``ndarray.tolist`` gives them:
        the corrector has them from its finiteness test)."""
        if self._mode != "track":
            self._mode = "track"
            self._set_limits(self.box)
            self._inp.control_interface = self._ci_vel
            self._inp.synchronization = self._sync_time
        mv = self._tgt_mv
        mv[0], mv[1], mv[2], mv[3], mv[4], mv[5] = target
        inp = self._inp
        # the clip of numpy's minimum(maximum(v, lo), hi) (lo = -hi < 0; a NaN v stays NaN), on Python floats;
        # the list itself when all its values are inside the smallest bound (then the clip changes nothing)
        v, m = target_velocity, self._vmin
        if not (len(v) == 6 and max(v) <= m and min(v) >= -m):
            v = [lo if x < lo else (hi if x > hi else x)
                 for x, lo, hi in zip(v, self._nvclip_l, self._vclip_l)]
        inp.target_velocity = v
        a = target_acceleration
        if a is None:
            a = self._zeros_l
        elif not (len(a) == 6 and max(a) <= self._amin and min(a) >= -self._amin):
            a = [lo if x < lo else (hi if x > hi else x)
                 for x, lo, hi in zip(a, self._naclip_l, self._aclip_l)]
        inp.target_acceleration = a
        return self._run()

    def _run(self) -> Array:
        out = self._out
        try:
            res = self._otg.update(self._inp, out)
        except (ValueError, RuntimeError, self._Error):  # invalid input, or a code the binding cannot map
            res = None
        finished = res == self._finished
        if not finished and res != self._working:
            self.failures += 1            # invalid input: stop where we are
            self.reset(self.position)
            return self.position
        mv = self._pos_mv
        p = out.new_position
        mv[0], mv[1], mv[2], mv[3], mv[4], mv[5] = p
        out.pass_to_input(self._inp)          # the new state, velocity included (:attr:`velocity`)
        self._resting = False
        if finished and self._mode == "move":
            # ruckig ends a move up to ~1e-17 off its target and would re-plan that remainder every cycle:
            # within REST_TOL of the target, at rest, the move is over and the pose is the target
            if max(abs(a - b) for a, b in zip(p, self._target_list)) <= REST_TOL and \
                    max(abs(a) for a in out.new_velocity) <= REST_TOL:
                self.reset(self.target)
                self._mode = "move"
                self._resting = True
        return self.position

    @property
    def at_rest(self) -> bool:
        """True when the generator is at rest."""
        return bool(np.all(np.abs(self.velocity) < 1e-12))
