"""Pose of a rigid body from measured targets (thesis §5.2) and a photogrammetry sensor model.

The C-Track is a dual-camera sensor: it triangulates each reflective target, so what reaches the
pose estimator is a set of 3-D target positions ``p_meas (n, 3)`` [m] in the sensor frame, to be
matched with the targets' known body coordinates ``p_body (n, 3)`` [m]. The pose is the
least-squares absolute orientation (Horn 1987 / Umeyama 1991, no scale)::

    min_{R, t}  sum_i w_i |R p_body_i + t - p_meas_i|^2

solved in closed form by an SVD of the weighted cross-covariance, with the reflection fix.
Three non-collinear targets fix the pose; the thesis asks for at least four (with image-plane
measurements three give up to four solutions, and a fourth makes an outlier visible), so fewer than
four targets, or a nearly collinear set, is flagged in :attr:`TargetFit.warnings`.

Noise convention used throughout: ``noise_std`` is the standard deviation *per axis* of a target's
position [m]; the sensor's volumetric accuracy (0.085 mm for the C-Track 780, §5.4) is read as the
RMS 3-D error, so ``noise_std = 0.085e-3 / sqrt(3)`` by default.

Pose errors and covariances use the project's one convention (:func:`kinematics.transforms.pose_error`):
``[dp; dtheta]`` with ``T' = (exp(dtheta) R, p + dp)``, both in the sensor (world) frame.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from typing import NamedTuple, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError
from .transforms import as_array, check_transform, skew

Array = NDArray[np.float64]

__all__ = [
    "DEFAULT_NOISE_STD",
    "VOLUMETRIC_ACCURACY",
    "Measurement",
    "PhotogrammetrySensor",
    "TargetFit",
    "TrackingWarning",
    "default_targets",
    "pose_covariance_from_targets",
    "pose_from_targets",
    "predicted_position_rms",
]

VOLUMETRIC_ACCURACY = 0.085e-3
"""C-Track 780 volumetric accuracy, 7.8 m^3 volume (thesis §5.4) [m]."""
DEFAULT_NOISE_STD = VOLUMETRIC_ACCURACY / math.sqrt(3.0)
"""Per-axis target noise whose 3-D RMS equals the volumetric accuracy [m]."""

_DUPLICATE_TOL = 1e-6  # two body targets closer than this [m] are the same target
_COLLINEAR_TOL = 1e-9  # second singular value / first below this: collinear (error)


class TrackingWarning(UserWarning):
    """The pose is determined but weakly: fewer than 4 targets or a nearly collinear target set."""


class TargetFit(NamedTuple):
    """Result of :func:`pose_from_targets`."""

    T: Array
    """``(4, 4)`` pose of the body in the measurement frame (``T_sensor_body``) [m]."""
    residuals: Array
    """``(n,)`` distance of every measured target from its fitted position [m] (outliers included)."""
    rms: float
    """RMS of the residuals over the targets used [m]."""
    inliers: NDArray[np.bool_]
    """``(n,)`` True for the targets used in the final fit."""
    n_used: int
    """Number of targets used in the final fit."""
    unique: bool
    """True when the fit has >= 4 targets and the set is not nearly collinear."""
    warnings: tuple[str, ...]
    """Human-readable reasons why the fit is weak (empty when ``unique``)."""


class Measurement(NamedTuple):
    """One pose delivered by :class:`PhotogrammetrySensor`."""

    T: Array
    """``(4, 4)`` measured pose of the body in the sensor's world frame (``T_world_body``) [m]."""
    stamp: float
    """Time at which the pose was captured [s] (delivery is ``latency_frames`` frames later)."""
    n_visible: int
    """Number of targets seen in this frame."""
    rms: float
    """RMS target residual of the fit [m]."""
    cov: Array
    """``(6, 6)`` predicted covariance of ``[dp; dtheta]`` from noise and visible geometry [m^2, rad^2]."""


def _check_pair(p_body: ArrayLike, p_meas: ArrayLike) -> tuple[Array, Array]:
    b = as_array(p_body, "p_body", (3,))
    m = as_array(p_meas, "p_meas", (3,))
    if b.ndim != 2:
        raise InvalidInputError(f"p_body: expected shape (n, 3), got {b.shape}")
    if m.shape != b.shape:
        raise InvalidInputError(f"p_meas: expected shape {b.shape} to match p_body, got {m.shape}")
    if b.shape[0] < 3:
        raise InvalidInputError(f"p_body: at least 3 targets are needed for a pose, got {b.shape[0]}")
    return b, m


def _check_geometry(b: Array) -> float:
    """Raise on duplicated or collinear body targets; return the collinearity ratio s2/s1."""
    n = b.shape[0]
    d = np.linalg.norm(b[:, None, :] - b[None, :, :], axis=-1)
    d[np.arange(n), np.arange(n)] = np.inf
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    if d[i, j] < _DUPLICATE_TOL:
        i, j = min(i, j), max(i, j)
        raise InvalidInputError(
            f"p_body: targets {i} and {j} coincide ({d[i, j]:.3g} m apart); each target must be distinct"
        )
    s = np.linalg.svd(b - b.mean(axis=0), compute_uv=False)
    ratio = float(s[1] / s[0])
    if ratio < _COLLINEAR_TOL:
        raise InvalidInputError(
            f"p_body: the {n} targets are collinear (singular values {s[0]:.3g}, {s[1]:.3g} m); "
            "the rotation about their line is undetermined"
        )
    return ratio


def _kabsch(b: Array, m: Array, w: Array) -> Array:
    ws = w / w.sum()
    cb = ws @ b
    cm = ws @ m
    H = (b - cb).T @ ((m - cm) * ws[:, None])
    U, _, Vt = np.linalg.svd(H)
    D = np.ones(3)
    D[2] = 1.0 if np.linalg.det(Vt.T @ U.T) > 0 else -1.0
    R = (Vt.T * D) @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cm - R @ cb
    return T


def pose_from_targets(
    p_body: ArrayLike,
    p_meas: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    outlier_threshold: float | None = None,
    near_collinear_ratio: float = 0.05,
    warn: bool = True,
) -> TargetFit:
    """Least-squares pose (Horn/Umeyama) of a body from ``n >= 3`` matched targets.

    Args:
        p_body: ``(n, 3)`` target coordinates in the body frame [m].
        p_meas: ``(n, 3)`` measured target positions in the sensor frame [m], row-matched to ``p_body``.
        weights: optional ``(n,)`` positive weights (e.g. inverse variances).
        outlier_threshold: if given [m], the target with the largest residual is dropped and the pose
            refitted while that residual exceeds the threshold and more than 3 targets remain.
        near_collinear_ratio: second/first singular value of the centred body targets below which the
            set is flagged as nearly collinear (rotation about the line poorly determined).
        warn: also emit a :class:`TrackingWarning` when the fit is weak.

    Returns:
        :class:`TargetFit` with ``T = T_sensor_body``.

    Raises:
        InvalidInputError: fewer than 3 targets, mismatched shapes, NaN/inf, duplicated or collinear
            body targets, non-positive weights, a non-positive threshold.
    """
    b, m = _check_pair(p_body, p_meas)
    n = b.shape[0]
    if weights is None:
        w = np.ones(n)
    else:
        w = as_array(weights, "weights")
        if w.shape != (n,):
            raise InvalidInputError(f"weights: expected shape ({n},), got {w.shape}")
        if np.any(w <= 0):
            raise InvalidInputError(f"weights: must be > 0, got {w.min():.3g} at index {int(np.argmin(w))}")
    if outlier_threshold is not None and not (outlier_threshold > 0 and math.isfinite(outlier_threshold)):
        raise InvalidInputError(
            f"outlier_threshold: must be a positive finite length [m], got {outlier_threshold}"
        )
    ratio = _check_geometry(b)

    inl = np.ones(n, dtype=bool)
    T = _kabsch(b, m, w)
    res = np.linalg.norm(b @ T[:3, :3].T + T[:3, 3] - m, axis=1)
    if outlier_threshold is not None:
        while inl.sum() > 3:
            r_in = np.where(inl, res, -1.0)
            k = int(np.argmax(r_in))
            if r_in[k] <= outlier_threshold:
                break
            trial = inl.copy()
            trial[k] = False
            bi = b[trial]
            s = np.linalg.svd(bi - bi.mean(axis=0), compute_uv=False)
            if s[1] / s[0] < _COLLINEAR_TOL:
                break  # dropping it would leave a collinear set
            inl = trial
            T = _kabsch(bi, m[trial], w[trial])
            res = np.linalg.norm(b @ T[:3, :3].T + T[:3, 3] - m, axis=1)
        if inl.sum() < n:
            bi = b[inl]
            s = np.linalg.svd(bi - bi.mean(axis=0), compute_uv=False)
            ratio = float(s[1] / s[0])
    n_used = int(inl.sum())
    msgs: list[str] = []
    if n_used < 4:
        msgs.append(
            f"only {n_used} targets used: the pose is determined but has no redundancy to expose a bad "
            "target; the thesis (§5.2) asks for at least 4"
        )
    if ratio < near_collinear_ratio:
        msgs.append(
            f"targets nearly collinear (singular value ratio {ratio:.3g} < {near_collinear_ratio}): the "
            "rotation about their line is poorly determined"
        )
    if msgs and warn:
        warnings.warn("; ".join(msgs), TrackingWarning, stacklevel=2)
    rms = float(np.sqrt(np.mean(res[inl] ** 2)))
    return TargetFit(T, res, rms, inl, n_used, not msgs, tuple(msgs))


def pose_covariance_from_targets(p_body: ArrayLike, T: ArrayLike, noise_std: float) -> Array:
    """First-order covariance ``(6, 6)`` of ``[dp; dtheta]`` of the least-squares pose.

    For isotropic target noise ``noise_std`` per axis [m], ``Cov = s^2 (sum_i J_i^T J_i)^-1`` with
    ``J_i = [I, -skew(R p_body_i)]`` (the pose-error convention, sensor frame). ``p`` is the body origin.
    """
    b = as_array(p_body, "p_body", (3,))
    T = check_transform(T, "T")
    if not (noise_std > 0):
        raise InvalidInputError(f"noise_std: must be > 0, got {noise_std}")
    q = b @ T[:3, :3].T
    n = q.shape[0]
    S = skew(q)  # (n, 3, 3)
    A = np.zeros((6, 6))
    A[:3, :3] = n * np.eye(3)
    A[:3, 3:] = -S.sum(axis=0)
    A[3:, :3] = A[:3, 3:].T
    A[3:, 3:] = np.einsum("nji,njk->ik", S, S)
    return np.asarray(noise_std**2 * np.linalg.inv(A), dtype=np.float64)


def predicted_position_rms(p_body: ArrayLike, noise_std: float, point: ArrayLike | None = None) -> float:
    """Predicted RMS 3-D position error [m] of a body point (default: the body origin) from target noise."""
    b = as_array(p_body, "p_body", (3,))
    C = pose_covariance_from_targets(b, np.eye(4), noise_std)
    x = np.zeros(3) if point is None else as_array(point, "point", (3,))
    G = np.hstack([np.eye(3), -skew(x)])  # d(R x + t) = dp - skew(R x) dtheta
    return float(math.sqrt(np.trace(G @ C @ G.T)))


def default_targets(n: int = 8, radius: float = 0.15, height: float = 0.02) -> Array:
    """``(n, 3)`` target layout [m]: evenly spaced on a circle of ``radius``, at z = 0 and ``height`` in turn.

    A stand-in for the reflectors stuck on the upper platform (thesis Fig. 5.2); non-coplanar for n >= 4.
    """
    if n < 3:
        raise InvalidInputError(f"n: at least 3 targets, got {n}")
    a = 2 * np.pi * np.arange(n) / n + 0.1
    z = np.where(np.arange(n) % 2 == 0, 0.0, height)
    return np.stack([radius * np.cos(a), radius * np.sin(a), z], axis=1)


class TargetLayout(TypedDict):
    """The arguments of :func:`default_targets`."""

    n: int
    radius: float
    height: float


SERIAL_TOOL_TARGETS: TargetLayout = {"n": 6, "radius": 0.06, "height": 0.015}
"""The reflectors on the serial robot's tool (the roller holder, F_t^S) for :meth:`PhotogrammetrySensor.
measure_pair`: 6 on a 60 mm circle (ASSUMPTION: a tool is smaller than the platform's 0.15 m top; the thesis
gives no layout)."""


class _Pending(NamedTuple):
    release: int
    meas: Measurement | None
    meas2: Measurement | None = None


class PhotogrammetrySensor:
    """A C-Track-like tracker: 29 Hz frames, noisy targets, occlusions, dropouts and latency.

    Call :meth:`measure` from the simulation loop (at any rate >= the frame rate) with the true pose;
    at each frame boundary the sensor captures the pose, adds Gaussian noise ``noise_std`` per axis to
    every visible target, fits the pose with :func:`pose_from_targets` and delivers the result
    ``latency_frames`` frames later. It returns ``None`` when no measurement is delivered at this call
    (between frames, frame dropped, fewer than ``min_targets`` visible, or inside a blackout).

    Args:
        targets_body: ``(n, 3)`` target coordinates in the body frame [m] (default :func:`default_targets`).
        rate_hz: frame rate [Hz] (C-Track: 29).
        noise_std: per-axis target noise [m] (default: 0.085 mm volumetric / sqrt(3)).
        latency_frames: delivery delay in frames (>= 0).
        dropout_prob: probability that a whole frame is lost.
        target_visibility: probability that each target is seen in a frame (independent occlusions).
        min_targets: frames with fewer visible targets are lost (C-Track: 4).
        outlier_prob, outlier_size: probability that a visible target carries a gross error of
            ``outlier_size`` [m] (random direction); such targets are rejected at 5 sigma.
        blackouts: ``((t0, t1), ...)`` [s] intervals in which nothing is captured (long occlusions).
        seed: random seed.
        targets_body2: ``(m, 3)`` the second body's targets for :meth:`measure_pair` [m] (default
            :data:`SERIAL_TOOL_TARGETS`).
    """

    def __init__(
        self,
        targets_body: ArrayLike | None = None,
        *,
        rate_hz: float = 29.0,
        noise_std: float = DEFAULT_NOISE_STD,
        latency_frames: int = 1,
        dropout_prob: float = 0.0,
        target_visibility: float = 1.0,
        min_targets: int = 4,
        outlier_prob: float = 0.0,
        outlier_size: float = 2e-3,
        blackouts: tuple[tuple[float, float], ...] = (),
        seed: int | None = None,
        targets_body2: ArrayLike | None = None,
    ) -> None:
        tb = default_targets() if targets_body is None else as_array(targets_body, "targets_body", (3,))
        if tb.ndim != 2 or tb.shape[0] < 3:
            raise InvalidInputError(f"targets_body: expected (n >= 3, 3), got {tb.shape}")
        _check_geometry(tb)
        tb2 = default_targets(**SERIAL_TOOL_TARGETS) if targets_body2 is None else \
            as_array(targets_body2, "targets_body2", (3,))
        if tb2.ndim != 2 or tb2.shape[0] < min_targets:
            raise InvalidInputError(f"targets_body2: expected (m >= min_targets, 3), got {tb2.shape}")
        _check_geometry(tb2)
        self.targets_body2 = tb2
        if not (rate_hz > 0):
            raise InvalidInputError(f"rate_hz: must be > 0, got {rate_hz}")
        if not (noise_std >= 0):
            raise InvalidInputError(f"noise_std: must be >= 0 [m], got {noise_std}")
        if int(latency_frames) != latency_frames or latency_frames < 0:
            raise InvalidInputError(f"latency_frames: must be a non-negative integer, got {latency_frames}")
        for name, pr in (
            ("dropout_prob", dropout_prob),
            ("target_visibility", target_visibility),
            ("outlier_prob", outlier_prob),
        ):
            if not (0.0 <= pr <= 1.0):
                raise InvalidInputError(f"{name}: must be a probability in [0, 1], got {pr}")
        if not (3 <= min_targets <= tb.shape[0]):
            raise InvalidInputError(f"min_targets: must be in [3, {tb.shape[0]}], got {min_targets}")
        bl = tuple((float(a), float(b)) for a, b in blackouts)
        for k, (a, b) in enumerate(bl):
            if not (b > a):
                raise InvalidInputError(f"blackouts[{k}]: need t0 < t1, got ({a}, {b})")
        self.targets_body = tb
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.noise_std = float(noise_std)
        self.latency_frames = int(latency_frames)
        self.dropout_prob = float(dropout_prob)
        self.target_visibility = float(target_visibility)
        self.min_targets = int(min_targets)
        self.outlier_prob = float(outlier_prob)
        self.outlier_size = float(outlier_size)
        self.blackouts = bl
        self.seed = seed
        self.reset()

    @property
    def latency(self) -> float:
        """Delivery delay [s]."""
        return self.latency_frames * self.period

    def reset(self) -> None:
        """Forget pending frames and restart the random stream and the frame clock."""
        self._rng = np.random.default_rng(self.seed)
        self._next_frame: int | None = None
        self._queue: deque[_Pending] = deque()
        self.frames = 0
        self.lost = 0

    def _blacked_out(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.blackouts)

    def capture(self, t: float, T_world_body: ArrayLike, targets: Array | None = None,
                whole_frame: bool = True) -> Measurement | None:
        """Measure ``T_world_body`` now, without frame clock or latency (``None`` if the frame is lost).

        ``targets``: the body's targets (default :attr:`targets_body`); ``whole_frame``: this capture draws
        the frame's dropout (False for the second body of a frame already drawn)."""
        T = check_transform(T_world_body, "T_world_body")
        rng = self._rng
        tb = self.targets_body if targets is None else targets
        n = tb.shape[0]
        if self._blacked_out(t) or (whole_frame and rng.random() < self.dropout_prob):
            return None
        if self.target_visibility >= 1.0:
            vis = np.ones(n, bool)
        else:
            vis = np.less(rng.random(n), self.target_visibility)
        k = int(vis.sum())
        if k < self.min_targets:
            return None
        b = tb[vis]
        p = b @ T[:3, :3].T + T[:3, 3] + self.noise_std * rng.standard_normal((k, 3))
        if self.outlier_prob > 0:
            bad = rng.random(k) < self.outlier_prob
            if bad.any():
                d = rng.standard_normal((int(bad.sum()), 3))
                p[bad] += self.outlier_size * d / np.linalg.norm(d, axis=1, keepdims=True)
        thr = max(5.0 * math.sqrt(3.0) * self.noise_std, 1e-9)
        fit = pose_from_targets(b, p, outlier_threshold=thr, warn=False)
        if fit.n_used < self.min_targets:
            return None
        used = b[fit.inliers]
        cov = pose_covariance_from_targets(used, fit.T, max(self.noise_std, 1e-12))
        return Measurement(fit.T, float(t), fit.n_used, fit.rms, cov)

    def measure(self, t: float, T_world_body: ArrayLike) -> Measurement | None:
        """Advance the sensor to time ``t`` [s] given the true pose now; return a delivered measurement/None.

        A frame fires at every multiple of ``1/rate_hz``; the call at or after that instant captures the
        pose passed in (stamped with ``t``). A frame's result is delivered ``latency_frames`` frames later.
        """
        return self.measure_pair(t, T_world_body, None)[0]

    def measure_pair(
        self, t: float, T_world_body: ArrayLike, T_world_body2: ArrayLike | None
    ) -> tuple[Measurement | None, Measurement | None]:
        """:meth:`measure` of two bodies seen in the same frames (the platform tool frame and the serial tool
        frame, thesis §6.6): both captured at the same instant with their own targets (:attr:`targets_body`,
        :attr:`targets_body2`) and occlusions, a dropped frame or a blackout loses both, both delivered
        ``latency_frames`` frames later. ``T_world_body2 = None``: the first body only (the same random
        stream as :meth:`measure`)."""
        if not math.isfinite(t):
            raise InvalidInputError(f"t: must be finite, got {t}")
        k = math.floor(t * self.rate_hz + 1e-9)
        if self._next_frame is None:
            self._next_frame = k
        if k < self._next_frame:
            return None, None
        self._next_frame = k + 1
        self.frames += 1
        dropped = self._blacked_out(t) or self._rng.random() < self.dropout_prob
        m = None if dropped else self.capture(t, T_world_body, whole_frame=False)
        m2 = None
        if T_world_body2 is not None and not dropped:
            m2 = self.capture(t, T_world_body2, self.targets_body2, whole_frame=False)
        if m is None:
            self.lost += 1
        self._queue.append(_Pending(k + self.latency_frames, m, m2))
        out: Measurement | None = None
        out2: Measurement | None = None
        while self._queue and self._queue[0].release <= k:
            item = self._queue.popleft()
            if item.meas is not None or item.meas2 is not None:
                out, out2 = item.meas, item.meas2
        return out, out2
