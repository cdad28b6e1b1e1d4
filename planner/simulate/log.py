"""The simulation log: every signal of a run, preallocated per cycle, and its summary metrics.

Signals (``N`` cycles): ``t``; serial joints commanded/actual (controller convention) ``J_cmd``, ``J``;
platform pose commanded/actual ``pose_cmd``, ``pose``; cranks ``theta``; spindle ``phi``; relative pose
error of the roller on the mandrel against the plan ``rel_err (N, 6)`` ([m, rad], Eq. 6-7's
synchronisation error, of the real poses of both machines); the DPM path correction asked for ``correction (N,
6)``, the one the DPM applied ``correction_applied (N, 6)`` and whether it clipped it ``dpm_clipped``;
corrector ``status``, policy
``trigger``; ``sensor_ok`` (a frame arrived); ``step_us`` / ``step_cpu_us`` (the corrector's wall / thread
CPU time per cycle, for profiling; the CPU time leaves out the time the thread waited for a core).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinematics.transforms import so3_log

Array = np.ndarray

__all__ = ["Metrics", "SimLog"]


@dataclass(frozen=True)
class Metrics:
    """Summary of a run (SI units; the JSON of the experiments converts to mm/deg).

    Attributes:
        completed: the plan ran to its end without a stop.
        stop_time: time of the stop [s] or ``None``.
        fault: the stop's kind (``"joint_limit"``, ``"wrist_singularity"``, ``"unreachable"``) or ``None``.
        max_abs_j5, min_abs_j5: extremes of |J5| (actual) [rad].
        max_rel_pos_err [m], max_rel_rot_err [rad]: largest relative pose error (roller on the mandrel).
        rms_sync_err: RMS of the relative position error [m].
        max_platform_offset [m], max_platform_offset_rot [rad]: largest platform excursion from its plan.
    """

    completed: bool
    stop_time: float | None
    fault: str | None
    max_abs_j5: float
    min_abs_j5: float
    max_rel_pos_err: float
    max_rel_rot_err: float
    rms_sync_err: float
    max_platform_offset: float
    max_platform_offset_rot: float

    def to_json(self) -> dict:
        """The experiments' JSON record (mm, deg)."""
        return {
            "completed": self.completed,
            "stop_time_s": None if self.stop_time is None else round(self.stop_time, 4),
            "fault": self.fault,
            "max_abs_j5_deg": round(math.degrees(self.max_abs_j5), 4),
            "min_abs_j5_deg": round(math.degrees(self.min_abs_j5), 4),
            "max_rel_pos_err_mm": round(self.max_rel_pos_err * 1e3, 5),
            "max_rel_rot_err_deg": round(math.degrees(self.max_rel_rot_err), 5),
            "rms_sync_err_mm": round(self.rms_sync_err * 1e3, 5),
            "max_platform_offset_mm": round(self.max_platform_offset * 1e3, 4),
            "max_platform_offset_deg": round(math.degrees(self.max_platform_offset_rot), 4),
        }


@dataclass
class SimLog:
    """Preallocated signals of ``n`` cycles (rows past :attr:`length` are unused)."""

    n: int
    t: Array = field(init=False)
    J_cmd: Array = field(init=False)
    J: Array = field(init=False)
    pose_cmd: Array = field(init=False)
    pose: Array = field(init=False)
    pose_plan: Array = field(init=False)
    theta: Array = field(init=False)
    phi: Array = field(init=False)
    rel_err: Array = field(init=False)
    correction: Array = field(init=False)
    correction_applied: Array = field(init=False)
    dpm_clipped: Array = field(init=False)
    status: Array = field(init=False)
    trigger: list = field(init=False)
    sensor_ok: Array = field(init=False)
    step_us: Array = field(init=False)
    step_cpu_us: Array = field(init=False)
    J_plan: Array = field(init=False)
    length: int = 0

    def __post_init__(self) -> None:
        n = self.n
        self.t = np.zeros(n)
        self.J_cmd = np.zeros((n, 6))
        self.J = np.zeros((n, 6))
        self.J_plan = np.zeros((n, 6))
        self.pose_cmd = np.zeros((n, 6))
        self.pose = np.zeros((n, 6))
        self.pose_plan = np.zeros((n, 6))
        self.theta = np.zeros((n, 6))
        self.phi = np.zeros(n)
        self.rel_err = np.zeros((n, 6))
        self.correction = np.zeros((n, 6))
        self.correction_applied = np.zeros((n, 6))
        self.dpm_clipped = np.zeros(n, dtype=bool)
        self.status = np.zeros(n, dtype=np.int8)
        self.trigger = [""] * n
        self.sensor_ok = np.zeros(n, dtype=bool)
        self.step_us = np.zeros(n)
        self.step_cpu_us = np.zeros(n)

    def tail(self, start: int) -> SimLog:
        """A log of the cycles from ``start`` on (times shifted so that cycle ``start`` is ``t = 0``)."""
        L = max(self.length - start, 0)
        out = SimLog(max(self.n - start, 1))
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if isinstance(v, np.ndarray):
                getattr(out, name)[:L] = v[start : start + L]
        out.trigger = list(self.trigger[start : start + L]) + [""] * (out.n - L)
        out.t[:L] -= self.t[start] if L else 0.0
        out.length = L
        return out

    def trimmed(self, name: str) -> Array:
        """The signal ``name`` up to :attr:`length`."""
        a = getattr(self, name)
        return a[: self.length]

    def metrics(self, completed: bool, stop_time: float | None, fault: str | None) -> Metrics:
        """Summary over the logged cycles."""
        L = max(self.length, 1)
        j5 = np.abs(self.J[:L, 4])
        ep = np.linalg.norm(self.rel_err[:L, :3], axis=1)
        er = np.linalg.norm(self.rel_err[:L, 3:], axis=1)
        dp = np.linalg.norm(self.pose[:L, :3] - self.pose_plan[:L, :3], axis=1)
        from kinematics.transforms import matrix_from_euler_zyx

        Ra = matrix_from_euler_zyx(self.pose[:L, 3], self.pose[:L, 4], self.pose[:L, 5])
        Rp = matrix_from_euler_zyx(self.pose_plan[:L, 3], self.pose_plan[:L, 4], self.pose_plan[:L, 5])
        dr = np.linalg.norm(so3_log(Ra @ np.swapaxes(Rp, -1, -2)), axis=1)
        return Metrics(
            bool(completed),
            stop_time,
            fault,
            float(j5.max()),
            float(j5.min()),
            float(ep.max()),
            float(er.max()),
            float(np.sqrt(np.mean(ep**2))),
            float(dp.max()),
            float(dr.max()),
        )

    def save(self, path: str | Path) -> None:
        """Write the signals to ``path`` (NPZ)."""
        L = self.length
        np.savez_compressed(
            path,
            t=self.t[:L],
            J_cmd=self.J_cmd[:L],
            J=self.J[:L],
            J_plan=self.J_plan[:L],
            pose_cmd=self.pose_cmd[:L],
            pose=self.pose[:L],
            pose_plan=self.pose_plan[:L],
            theta=self.theta[:L],
            phi=self.phi[:L],
            rel_err=self.rel_err[:L],
            correction=self.correction[:L],
            correction_applied=self.correction_applied[:L],
            dpm_clipped=self.dpm_clipped[:L],
            status=self.status[:L],
            sensor_ok=self.sensor_ok[:L],
            trigger=np.array(self.trigger[:L]),
            step_us=self.step_us[:L],
            step_cpu_us=self.step_cpu_us[:L],
        )
