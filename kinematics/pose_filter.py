"""A constant-velocity Kalman filter on SE(3) for the 29 Hz photogrammetry stream.

State: position ``p`` [m], linear velocity ``v`` [m/s], orientation ``R`` and angular velocity ``w``
[rad/s], all in the world (sensor) frame, with ``R(t + dt) = exp(w dt) R(t)``. The covariance ``P
(12, 12)`` is that of the error state ``[dp, dv, dtheta, dw]`` with ``R_true = exp(dtheta) R`` — the
same left, world-frame convention as :func:`kinematics.transforms.pose_error` — so the rotation is
handled on the manifold and never through Euler angles.

Model (white-noise acceleration, per axis)::

    F = [[I, dt I, 0, 0], [0, I, 0, 0], [0, 0, I, dt I], [0, 0, 0, I]]
    Q = q_a [[dt^3/3, dt^2/2], [dt^2/2, dt]] (translation),  q_alpha [...] (rotation)

Measurements (poses with a ``(6, 6)`` covariance of ``[dp; dtheta]``) are time-stamped at capture: the
filter keeps its posterior at the last measurement's stamp and :meth:`PoseFilter.estimate` predicts it
to any time (e.g. every 8 ms cycle), so dropouts are bridged by prediction with a growing covariance.
A Mahalanobis gate rejects outliers. :class:`RawPoseHold` has the same interface with no filtering
(zero-order hold of the last measurement), so the online corrector can take either.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError
from .tracking import Measurement
from .transforms import check_transform, so3_exp_one, so3_log

Array = NDArray[np.float64]

__all__ = ["PoseEstimate", "PoseFilter", "PoseSource", "RawPoseHold"]


class PoseEstimate(NamedTuple):
    """The pose estimate at a time ``t``."""

    T: Array
    """``(4, 4)`` estimated pose ``T_world_body`` [m]."""
    twist: Array
    """``(6,)`` estimated ``[v; w]`` in the world frame [m/s, rad/s] (zeros for :class:`RawPoseHold`)."""
    cov: Array
    """``(6, 6)`` covariance of ``[dp; dtheta]`` [m^2, rad^2]."""
    t: float
    """Time the estimate refers to [s]."""
    age: float
    """``t`` minus the stamp of the last accepted measurement [s] (dropout length when coasting)."""
    valid: bool
    """False before the first measurement or when ``age`` exceeds the source's ``max_age``."""


class PoseSource(Protocol):
    """What the online corrector needs: feed measurements, ask for the pose at a cycle time."""

    def feed(self, m: Measurement) -> bool: ...

    def estimate(self, t: float) -> PoseEstimate: ...


def _log(R: Array) -> Array:
    """Rotation vector of one rotation; scalar path away from pi, the robust batched one near pi."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    if c < -0.9:
        return so3_log(R)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = 0.5 * math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    th = math.atan2(s, min(max(c, -1.0), 1.0))
    fac = 0.5 + th * th / 12.0 if th < 1e-6 else th / (2.0 * math.sin(th))
    return fac * v


class PoseFilter:
    """Constant-acceleration (or constant-velocity) error-state Kalman filter on SE(3) (see the module doc).

    Args:
        model: ``"ca"`` (default; white jerk; state p, v, a, R, w, alpha), which bridges long dropouts of a
            smoothly accelerating body better, or ``"cv"`` (white acceleration; state p, v, R, w).
            Defaults of the noises are tuned for slow platform offsets (a few mm at 0.1..0.3 Hz).
        accel_noise: sqrt of the PSD of the driving noise of translation: acceleration (cv) [m/s^2/sqrt(Hz)]
            or jerk (ca) [m/s^3/sqrt(Hz)].
        angular_accel_noise: the same for rotation [rad/s^2/sqrt(Hz)] (cv) or [rad/s^3/sqrt(Hz)] (ca).
        meas_std: default ``(position [m], rotation [rad])`` std of a measurement without a covariance.
        init_vel_std: ``(linear [m/s], angular [rad/s])`` std of the velocities at the first measurement
            (accelerations, for ``"ca"``: ten times these per second).
        gate: Mahalanobis threshold (chi^2, 6 dof; 22.46 = 99.9 %) above which a measurement is rejected.
        max_rejects: after this many consecutive rejections the filter re-initialises on the measurement.
        max_age: estimates older than this [s] since the last measurement are marked invalid.

    Error-state layout: ``[dp, dv, (da), dtheta, dw, (dalpha)]``, 3 each; ``P`` is ``(6 m, 6 m)`` with
    ``m = 2`` (cv) or ``3`` (ca).
    """

    def __init__(
        self,
        *,
        model: str = "ca",
        accel_noise: float | None = None,
        angular_accel_noise: float | None = None,
        meas_std: tuple[float, float] = (3e-5, 2e-4),
        init_vel_std: tuple[float, float] = (0.05, 0.5),
        gate: float = 22.46,
        max_rejects: int = 5,
        max_age: float = 1.0,
    ) -> None:
        if model not in ("cv", "ca"):
            raise InvalidInputError(f"model: must be 'cv' or 'ca', got {model!r}")
        if accel_noise is None:
            accel_noise = 0.05 if model == "cv" else 0.02
        if angular_accel_noise is None:
            angular_accel_noise = 0.2 if model == "cv" else 0.1
        for name, val in (
            ("accel_noise", accel_noise),
            ("angular_accel_noise", angular_accel_noise),
            ("meas_std[0]", meas_std[0]),
            ("meas_std[1]", meas_std[1]),
            ("init_vel_std[0]", init_vel_std[0]),
            ("init_vel_std[1]", init_vel_std[1]),
            ("gate", gate),
            ("max_age", max_age),
        ):
            if not (val > 0 and math.isfinite(val)):
                raise InvalidInputError(f"{name}: must be a positive finite number, got {val}")
        if max_rejects < 1:
            raise InvalidInputError(f"max_rejects: must be >= 1, got {max_rejects}")
        self.model = model
        self._m = 2 if model == "cv" else 3
        n = 6 * self._m
        self._rot = 3 * self._m  # start of the rotation blocks
        self._idx = np.r_[0:3, self._rot : self._rot + 3]
        self.q_a = accel_noise**2
        self.q_w = angular_accel_noise**2
        self.R_default = np.diag([meas_std[0] ** 2] * 3 + [meas_std[1] ** 2] * 3)
        self.init_vel_var = (init_vel_std[0] ** 2, init_vel_std[1] ** 2)
        self.gate = float(gate)
        self.max_rejects = int(max_rejects)
        self.max_age = float(max_age)
        self._F = np.eye(n)
        self._Q = np.zeros((n, n))
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything (the next measurement initialises the filter)."""
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.R = np.eye(3)
        self.w = np.zeros(3)
        self.alpha = np.zeros(3)
        self.P = np.zeros((6 * self._m, 6 * self._m))
        self.t: float | None = None
        self.accepted = 0
        self.rejected = 0
        self._consecutive_rejects = 0

    @property
    def initialized(self) -> bool:
        """True once a measurement has been accepted."""
        return self.t is not None

    def _init(self, T: Array, stamp: float, Rm: Array) -> None:
        self.p = T[:3, 3].copy()
        self.R = T[:3, :3].copy()
        self.v, self.a, self.w, self.alpha = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        r = self._rot
        P = np.zeros_like(self.P)
        P[np.ix_(self._idx, self._idx)] = Rm
        P[3:6, 3:6] = self.init_vel_var[0] * np.eye(3)
        P[r + 3 : r + 6, r + 3 : r + 6] = self.init_vel_var[1] * np.eye(3)
        if self._m == 3:
            P[6:9, 6:9] = 100.0 * self.init_vel_var[0] * np.eye(3)
            P[r + 6 : r + 9, r + 6 : r + 9] = 100.0 * self.init_vel_var[1] * np.eye(3)
        self.P = P
        self.t = stamp
        self._consecutive_rejects = 0

    def _fq(self, dt: float) -> tuple[Array, Array]:
        F, Q, m = self._F, self._Q, self._m
        a = abs(dt)
        f: tuple[tuple[int, int, float], ...]
        q: tuple[tuple[int, int, float], ...]
        if m == 2:
            f = ((0, 1, dt),)
            q = ((0, 0, a**3 / 3.0), (0, 1, a**2 / 2.0), (1, 1, a))
        else:
            f = ((0, 1, dt), (1, 2, dt), (0, 2, 0.5 * dt * dt))
            q = (
                (0, 0, a**5 / 20.0),
                (0, 1, a**4 / 8.0),
                (0, 2, a**3 / 6.0),
                (1, 1, a**3 / 3.0),
                (1, 2, a**2 / 2.0),
                (2, 2, a),
            )
        for off, qs in ((0, self.q_a), (self._rot, self.q_w)):
            for k in range(3):
                for i, j, val in f:
                    F[off + 3 * i + k, off + 3 * j + k] = val
                for i, j, val in q:
                    I, J = off + 3 * i + k, off + 3 * j + k
                    Q[I, J] = Q[J, I] = qs * val
        return F, Q

    def _predicted(self, t: float) -> tuple[Array, Array, Array]:
        assert self.t is not None
        dt = t - self.t
        if self._m == 2:
            p = self.p + self.v * dt
            phi = self.w * dt
        else:
            h = 0.5 * dt * dt
            p = self.p + self.v * dt + self.a * h
            phi = self.w * dt + self.alpha * h
        R = so3_exp_one(phi[0], phi[1], phi[2]) @ self.R
        F, Q = self._fq(dt)
        P = F @ self.P @ F.T + Q
        return p, R, P

    def _advance_rates(self, dt: float) -> None:
        if self._m == 3:
            self.v = self.v + self.a * dt
            self.w = self.w + self.alpha * dt

    # ------------------------------------------------------------------ API
    def update(self, T_meas: ArrayLike, stamp: float, cov: ArrayLike | None = None) -> bool:
        """Fuse a pose measured at ``stamp`` [s]; returns False if the gate rejected it.

        ``T_meas (4, 4)`` is ``T_world_body`` [m]; ``cov (6, 6)`` the covariance of ``[dp; dtheta]``
        (default: ``meas_std``). Stamps must not decrease.
        """
        T = check_transform(T_meas, "T_meas")
        if not math.isfinite(stamp):
            raise InvalidInputError(f"stamp: must be finite, got {stamp}")
        Rm = self.R_default if cov is None else np.asarray(cov, dtype=float)
        if Rm.shape != (6, 6) or not np.all(np.isfinite(Rm)):
            raise InvalidInputError(f"cov: expected a finite (6, 6) covariance, got shape {Rm.shape}")
        if self.t is None:
            self._init(T, float(stamp), Rm)
            self.accepted += 1
            return True
        if stamp < self.t:
            raise InvalidInputError(f"stamp: {stamp} is before the last measurement's stamp {self.t}")
        p, R, P = self._predicted(float(stamp))
        y = np.empty(6)
        y[:3] = T[:3, 3] - p
        y[3:] = _log(T[:3, :3] @ R.T)
        idx = self._idx
        PHt = P[:, idx]  # (n, 6)
        S = PHt[idx, :] + Rm
        Sinv = np.linalg.inv(S)
        d2 = float(y @ Sinv @ y)
        if d2 > self.gate:
            self.rejected += 1
            self._consecutive_rejects += 1
            if self._consecutive_rejects >= self.max_rejects:
                self._init(T, float(stamp), Rm)  # the body really moved: start again
                self.accepted += 1
                return True
            return False
        K = PHt @ Sinv  # (n, 6)
        dx = K @ y
        r = self._rot
        self._advance_rates(float(stamp) - self.t)
        self.p = p + dx[0:3]
        self.v = self.v + dx[3:6]
        self.R = so3_exp_one(dx[r], dx[r + 1], dx[r + 2]) @ R
        self.w = self.w + dx[r + 3 : r + 6]
        if self._m == 3:
            self.a = self.a + dx[6:9]
            self.alpha = self.alpha + dx[r + 6 : r + 9]
        P = P - K @ PHt.T
        self.P = 0.5 * (P + P.T)
        self.t = float(stamp)
        self.accepted += 1
        self._consecutive_rejects = 0
        return True

    def feed(self, m: Measurement) -> bool:
        """Fuse a :class:`~kinematics.tracking.Measurement` (its stamp and covariance)."""
        return self.update(m.T, m.stamp, m.cov)

    def estimate(self, t: float) -> PoseEstimate:
        """The pose predicted to time ``t`` [s] from the last posterior (also slightly before its stamp)."""
        if self.t is None:
            return PoseEstimate(np.eye(4), np.zeros(6), np.full((6, 6), np.inf), float(t), math.inf, False)
        p, R, P = self._predicted(float(t))
        T = np.empty((4, 4))
        T[:3, :3] = R
        T[:3, 3] = p
        T[3] = (0.0, 0.0, 0.0, 1.0)
        age = float(t) - self.t
        if self._m == 2:
            tw = np.concatenate([self.v, self.w])
        else:
            tw = np.concatenate([self.v + self.a * age, self.w + self.alpha * age])
        return PoseEstimate(T, tw, P[np.ix_(self._idx, self._idx)], float(t), age, age <= self.max_age)


class RawPoseHold:
    """Zero-order hold of the last measurement, with the :class:`PoseFilter` interface (no filtering)."""

    def __init__(self, *, max_age: float = 1.0) -> None:
        self.max_age = float(max_age)
        self.last: Measurement | None = None

    def feed(self, m: Measurement) -> bool:
        """Keep ``m`` as the current pose."""
        check_transform(m.T, "m.T")
        self.last = m
        return True

    def estimate(self, t: float) -> PoseEstimate:
        """The last measured pose (its covariance, its age at ``t``)."""
        if self.last is None:
            return PoseEstimate(np.eye(4), np.zeros(6), np.full((6, 6), np.inf), float(t), math.inf, False)
        age = float(t) - self.last.stamp
        return PoseEstimate(
            self.last.T.copy(), np.zeros(6), self.last.cov, float(t), age, age <= self.max_age
        )
