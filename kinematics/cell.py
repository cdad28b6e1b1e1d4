"""The cooperative cell: serial robot + 6-RSS platform + spindle, their placements, and the roller pose
seen from the mandrel — the task-space quantity every planner keeps equal to the plan.

Frames: ``world`` = common base F_b (z up); ``robot`` = serial robot base; ``platform`` = platform base;
``top`` = F_t^P; ``mandrel`` = F_t^P · Rz(φ) · chuck offset; ``flange``; ``roller`` = F_t^S (z along the
pressing direction into the mandrel, x along the fiber feed).

The 13 joints of the cell, in this order everywhere: 6 serial DH joint variables ``q`` [rad], the platform
pose ``(x, y, z, α, β, γ)`` [m, rad] of F_t^P in the platform base (Eq. 5-3), the spindle angle ``φ`` [rad].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .errors import InvalidInputError
from .params import load_data
from .serial import SerialRobot
from .transforms import T_from_pose, as_array, euler_zyx_rate_matrix, inv_T, rot_z, skew

if TYPE_CHECKING:  # pragma: no cover
    from .platform import Rss6Platform

Array = np.ndarray

__all__ = ["Spindle", "Cell", "N_JOINTS", "split_joints"]

N_JOINTS = 13


def split_joints(x: ArrayLike) -> tuple[Array, Array, Array]:
    """Split ``(..., 13)`` cell joints into ``q (..., 6)``, ``pose (..., 6)``, ``phi (...)``."""
    x = np.asarray(x, dtype=float)
    return x[..., :6], x[..., 6:12], x[..., 12]


@dataclass(frozen=True)
class Spindle:
    """The 1-DOF rotary spindle on the platform top (axis = z of F_t^P). Limits in [rad/s], [rad/s²],
    [rad/s³]."""

    velocity: float
    acceleration: float
    jerk: float
    accuracy: float  # [rad]


def _pose_T(raw: dict, key: str, where: str) -> Array:
    v = raw.get(key)
    if v is None or len(v) != 6:
        raise InvalidInputError(
            f"{where}: '{key}' must be a 6-vector (x, y, z [mm], alpha, beta, gamma [deg])"
        )
    v = np.asarray(v, dtype=float)
    return T_from_pose(np.concatenate([v[:3] * 1e-3, np.deg2rad(v[3:])]))


class Cell:
    """Robot, platform, spindle and placements; built from one entry of ``kinematics/data/cells.toml``."""

    def __init__(
        self,
        name: str,
        robot: SerialRobot,
        platform: Rss6Platform,
        spindle: Spindle,
        T_world_robot: Array,
        T_world_platform: Array,
        T_top_mandrel: Array,
        T_flange_roller: Array,
        stationary_offset: ArrayLike | None = None,
    ):
        self.name = name
        self.stationary_offset = (
            np.zeros(6)
            if stationary_offset is None
            else as_array(stationary_offset, "stationary_offset", (6,)).copy()
        )
        self.robot = robot
        self.platform = platform
        self.spindle = spindle
        self.T_world_robot = np.asarray(T_world_robot, float)
        self.T_world_platform = np.asarray(T_world_platform, float)
        self.T_top_mandrel = np.asarray(T_top_mandrel, float)
        self.T_flange_roller = np.asarray(T_flange_roller, float)
        self._T_platform_robot = inv_T(self.T_world_platform) @ self.T_world_robot
        self._T_roller_flange = inv_T(self.T_flange_roller)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_data(cls, name: str) -> Cell:
        """Build the cell ``name`` of ``kinematics/data/cells.toml``."""
        from .params import serial_params
        from .platform import Rss6Platform
        from .serial import SerialRobot as _SR

        cells = load_data("cells")
        if name not in cells:
            raise InvalidInputError(f"unknown cell '{name}'; known cells: {', '.join(sorted(cells))}")
        raw = cells[name]
        where = f"cells.toml [{name}]"
        from .platform import PLATFORM_FILES

        if raw.get("platform") not in PLATFORM_FILES:
            raise InvalidInputError(
                f"{where}: platform must be one of {list(PLATFORM_FILES)}, got {raw.get('platform')!r}"
            )
        sp = raw["spindle"]
        d2r = np.pi / 180.0
        spindle = Spindle(
            velocity=sp["velocity"] * d2r,
            acceleration=sp["acceleration"] * d2r,
            jerk=sp["jerk"] * d2r,
            accuracy=sp["accuracy_arcsec"] * d2r / 3600.0,
        )
        off = np.zeros(6)
        if "stationary_offset" in raw:
            v = raw["stationary_offset"]
            if not isinstance(v, list) or len(v) != 6:
                raise InvalidInputError(
                    f"{where}: 'stationary_offset' must be a 6-vector (x, y, z [mm], "
                    "alpha, beta, gamma [deg])"
                )
            v = np.asarray(v, dtype=float)
            off = np.concatenate([v[:3] * 1e-3, np.deg2rad(v[3:])])
        return cls(
            name,
            _SR(serial_params(raw["robot"])),
            Rss6Platform.from_data(raw["platform"]),
            spindle,
            _pose_T(raw, "world_robot", where),
            _pose_T(raw, "world_platform", where),
            _pose_T(raw, "top_mandrel", where),
            _pose_T(raw, "flange_roller", where),
            off,
        )

    @classmethod
    def default(cls) -> Cell:
        """The Fanuc M-20iA cell (the thesis's experimental cell)."""
        return cls.from_data("default")

    @classmethod
    def denso_bowl(cls) -> Cell:
        """The Denso VP6242G cell of the bowl simulation (§3.4)."""
        return cls.from_data("denso_bowl")

    # ------------------------------------------------------------------ frames
    @property
    def pose_home(self) -> Array:
        """Platform home pose ``(6,)`` (all cranks at 0)."""
        return self.platform.home_pose

    @property
    def pose_stationary(self) -> Array:
        """``(6,)`` the platform pose the cell holds when the platform stands still (home + the cell's
        ``stationary_offset`` of ``cells.toml``, an assumption per cell) [m, rad]."""
        return self.pose_home + self.stationary_offset

    def T_platform_mandrel(self, pose: ArrayLike, phi: ArrayLike) -> Array:
        """Mandrel frame in the platform base ``(..., 4, 4)``: T(pose) · Rz(φ) · chuck offset."""
        Rz = np.zeros(np.shape(phi) + (4, 4))
        Rz[..., :3, :3] = rot_z(phi)
        Rz[..., 3, 3] = 1.0
        return T_from_pose(pose) @ Rz @ self.T_top_mandrel

    def T_world_mandrel(self, pose: ArrayLike, phi: ArrayLike) -> Array:
        """Mandrel frame in the world ``(..., 4, 4)`` [m]."""
        return self.T_world_platform @ self.T_platform_mandrel(pose, phi)

    def T_robot_roller(self, q: ArrayLike) -> Array:
        """Roller press point in the robot base ``(..., 4, 4)`` [m]."""
        return self.robot.fk(q) @ self.T_flange_roller

    def roller_in_mandrel(self, q: ArrayLike, pose: ArrayLike, phi: ArrayLike) -> Array:
        """``T_mandrel_roller (..., 4, 4)``: the roller pose seen from the mandrel [m]."""
        q = as_array(q, "q", (6,))
        pose = as_array(pose, "pose", (6,))
        phi = as_array(phi, "phi")
        return inv_T(self.T_platform_mandrel(pose, phi)) @ self._T_platform_robot @ self.T_robot_roller(q)

    def flange_target(self, T_mandrel_roller: ArrayLike, pose: ArrayLike, phi: ArrayLike) -> Array:
        """Flange pose in the robot base ``(..., 4, 4)`` that puts the roller at ``T_mandrel_roller``."""
        T_robot_platform = inv_T(self._T_platform_robot)
        return (
            T_robot_platform
            @ self.T_platform_mandrel(pose, phi)
            @ np.asarray(T_mandrel_roller)
            @ self._T_roller_flange
        )

    # ------------------------------------------------------------------ the 13-joint Jacobian
    def roller_jacobian(self, q: ArrayLike, pose: ArrayLike, phi: float) -> Array:
        """``(6, 13)`` Jacobian of the roller motion relative to the mandrel.

        Rows ``[v; ω]``: the roller's velocity relative to the mandrel, at the press point, expressed in the
        mandrel frame. Columns: the 13 cell joints (q, platform pose coordinates, φ). With
        :func:`kinematics.transforms.pose_error` this is the Jacobian of ``-pose_error(T_mandrel_roller, ·)``.
        """
        q = as_array(q, "q", (6,))
        pose = as_array(pose, "pose", (6,))
        T_pr = self._T_platform_robot
        R_pr = T_pr[:3, :3]
        T_rf = self.robot.fk(q)
        T_pro = T_pr @ T_rf @ self.T_flange_roller  # roller in the platform base
        p_ro = T_pro[:3, 3]
        # serial: move the flange Jacobian to the press point, into platform-base axes
        Js = self.robot.jacobian(q)
        Jv = R_pr @ Js[:3]
        Jw = R_pr @ Js[3:]
        lever = p_ro - (T_pr @ T_rf)[:3, 3]
        Jv = Jv - skew(lever) @ Jw
        # platform: the mandrel moves with the top; the roller's relative velocity is the opposite
        T_top = T_from_pose(pose)
        r_top = p_ro - T_top[:3, 3]
        E = euler_zyx_rate_matrix(pose)
        Jp_v = -np.hstack([np.eye(3), -skew(r_top) @ E])
        Jp_w = -np.hstack([np.zeros((3, 3)), E])
        # spindle: rotation about the top's z axis through its origin
        z_top = T_top[:3, 2]
        Jphi_v = -np.cross(z_top, r_top)[:, None]
        Jphi_w = -z_top[:, None]
        J = np.vstack([np.hstack([Jv, Jp_v, Jphi_v]), np.hstack([Jw, Jp_w, Jphi_w])])
        R_mp = self.T_platform_mandrel(pose, phi)[:3, :3].T
        J[:3] = R_mp @ J[:3]
        J[3:] = R_mp @ J[3:]
        return J
