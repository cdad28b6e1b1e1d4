"""A URDF of the cell (robot, platform, spindle, mandrel) for ROS/RViz and pinocchio.

Tree (joint names in brackets; all 13 cell joints are URDF joints, so a plan can be replayed):

- ``world`` -[robot_mount, fixed]- ``robot_base`` -[joint1..joint6, revolute z: the DH joint variables q, with
  the table's constant offsets in the joint origins]- ``link1..link6`` -[flange_mount]- ``flange``
  -[roller_mount]- ``roller`` (the press point F_t^S).
- ``world`` -[platform_mount, fixed]- ``platform_base`` -[platform_x, platform_y, platform_z: prismatic;
  platform_alpha (z), platform_beta (y), platform_gamma (x): revolute]- ``platform_top`` (F_t^P): the pose
  vector of Eq. 5-3, T = Trans(x, y, z) Rz(α) Ry(β) Rx(γ), as six virtual joints whose values are the pose
  coordinates (the 6-RSS legs are not in the tree; their cranks follow from the pose).
- ``platform_top`` -[spindle, revolute z: φ]- ``spindle`` -[chuck, fixed]- ``mandrel``.

Limits: the robot's controller box mapped to DH joint intervals, the platform's reach along each pose
coordinate (:func:`kinematics.platform.reach_ranges`), ±50 turns for the spindle.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import escape

import numpy as np

from kinematics.transforms import euler_zyx_from_matrix, make_T, rot_x, rot_z, trans

from ._atomic import atomic_write_text

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["cell_urdf", "write_urdf", "SERIAL_JOINTS", "PLATFORM_JOINTS", "SPINDLE_JOINT", "CELL_JOINTS",
           "dh_joint_ranges"]

SERIAL_JOINTS = tuple(f"joint{i}" for i in range(1, 7))
PLATFORM_JOINTS = (
    "platform_x",
    "platform_y",
    "platform_z",
    "platform_alpha",
    "platform_beta",
    "platform_gamma",
)
SPINDLE_JOINT = "spindle"
#: the comment at the top of every URDF naming its joint convention
URDF_CONVENTION_COMMENT = (
    "<!-- coafp cell URDF. joint1..joint6 are the {robot}'s DH joint variables q [rad] (coafp's "
    "internal convention, the JSON plan's q), NOT the controller joints J1..J6 of the CSV and "
    ".LS exports; convert with SerialRobot.dh_from_controller / controller_from_dh. "
    "platform_*: the pose (x, y, z [m], alpha, beta, gamma [rad]) of the platform top; "
    "spindle: phi [rad]. -->"
)
#: the 13 movable URDF joints in the cell's joint order (q, pose, phi)
CELL_JOINTS = SERIAL_JOINTS + PLATFORM_JOINTS + (SPINDLE_JOINT,)


def _origin(T: np.ndarray) -> str:
    rpy = euler_zyx_from_matrix(T[:3, :3])[::-1]  # URDF: R = Rz(yaw) Ry(pitch) Rx(roll) = Eq. 5-3 reversed
    xyz = T[:3, 3]
    return (
        f'<origin xyz="{xyz[0]:.17g} {xyz[1]:.17g} {xyz[2]:.17g}" '
        f'rpy="{rpy[0]:.17g} {rpy[1]:.17g} {rpy[2]:.17g}"/>'
    )


def dh_joint_ranges(cell: Cell) -> tuple[np.ndarray, np.ndarray]:
    """``lower, upper (6,)`` [rad]: the smallest DH-joint box holding the controller box (interval
    arithmetic).

    With the Fanuc's J2/J3 coupling the true set is not a box; the controller's limits still apply.
    """
    lim = cell.robot.limits
    Mi = lim.M_inv
    lo_c, hi_c = lim.lower - lim.c, lim.upper - lim.c
    lo = np.where(Mi >= 0, Mi * lo_c, Mi * hi_c).sum(axis=1)
    hi = np.where(Mi >= 0, Mi * hi_c, Mi * lo_c).sum(axis=1)
    return lo, hi


def _visual_segment(p: np.ndarray, radius: float, color: str) -> str:
    """A cylinder from the link origin to the point ``p`` (in the link frame)."""
    L = float(np.linalg.norm(p))
    if L < 1e-6:
        return ""
    z = p / L
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = make_T(np.column_stack([np.cross(y, z), y, z]), p / 2)
    return (
        f'<visual>{_origin(T)}<geometry><cylinder radius="{radius:g}" length="{L:.6g}"/></geometry>'
        f'<material name="{color}"/></visual>'
    )


def cell_urdf(
    cell: Cell,
    name: str | None = None,
    mandrel_mesh: str | Path | None = None,
    mesh_scale: float = 1.0,
    T_mandrel_mesh: np.ndarray | None = None,
) -> str:
    """The URDF text of ``cell`` (see the module doc); ``mandrel_mesh`` adds a mesh visual to ``mandrel``,
    placed at ``T_mandrel_mesh`` (4x4 [m], default identity) and scaled by ``mesh_scale``."""
    from kinematics.platform import reach_ranges

    p = cell.robot.params
    robot_name = escape(name or f"coafp_{cell.name}")
    out = [
        '<?xml version="1.0"?>',
        URDF_CONVENTION_COMMENT.format(robot=escape(cell.robot.name)),
        f'<robot name="{robot_name}">',
        '<material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>',
        '<material name="yellow"><color rgba="0.95 0.75 0.1 1"/></material>',
        '<material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>',
        '<material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>',
    ]

    def link(n: str, visual: str = "") -> None:
        out.append(f'<link name="{n}">{visual}</link>')

    def joint(
        n: str,
        kind: str,
        parent: str,
        child: str,
        T: np.ndarray,
        axis: str | None = None,
        limits: tuple[float, float, float] | None = None,
    ) -> None:
        s = f'<joint name="{n}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>{_origin(T)}'
        if axis:
            s += f'<axis xyz="{axis}"/>'
        if limits:
            s += (
                f'<limit lower="{limits[0]:.17g}" upper="{limits[1]:.17g}" effort="1000" '
                f'velocity="{limits[2]:.6g}"/>'
            )
        out.append(s + "</joint>")

    # ---------------------------------------------------------------- serial robot
    link("world")
    link(
        "robot_base",
        '<visual><geometry><cylinder radius="0.2" length="0.05"/></geometry>'
        '<material name="yellow"/></visual>',
    )
    joint("robot_mount", "fixed", "world", "robot_base", cell.T_world_robot)
    lo, hi = dh_joint_ranges(cell)
    vel = np.abs(cell.robot.limits.M_inv) @ cell.robot.limits.velocity
    dh = [
        make_T(rot_x(p.alpha[i])) @ trans(p.a[i]) @ make_T(rot_z(p.theta_offset[i])) @ trans(0, 0, p.d[i])
        for i in range(6)
    ]
    dh[0] = p.T_base_0 @ dh[0]
    nxt = [dh[i + 1][:3, 3] if i < 5 else p.T_6_flange[:3, 3] for i in range(6)]
    parent = "robot_base"
    for i in range(6):
        child = f"link{i + 1}"
        link(child, _visual_segment(nxt[i], 0.06 if i < 3 else 0.04, "yellow"))
        joint(SERIAL_JOINTS[i], "revolute", parent, child, dh[i], "0 0 1", (lo[i], hi[i], vel[i]))
        parent = child
    link("flange")
    joint("flange_mount", "fixed", "link6", "flange", p.T_6_flange)
    link(
        "roller",
        _visual_segment(-cell.T_flange_roller[:3, :3].T @ cell.T_flange_roller[:3, 3], 0.02, "dark")
        + '<visual><origin xyz="0 0 -0.02" rpy="1.5707963267948966 0 0"/><geometry>'
        '<cylinder radius="0.02" length="0.05"/></geometry><material name="dark"/></visual>',
    )
    joint("roller_mount", "fixed", "flange", "roller", cell.T_flange_roller)

    # ---------------------------------------------------------------- platform + spindle + mandrel
    rr = reach_ranges(cell.platform)
    home = cell.pose_home
    plo, phi_ = home + rr.lower, home + rr.upper
    pv = cell.platform.params.velocity
    link(
        "platform_base",
        '<visual><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.25" length="0.02"/>'
        '</geometry><material name="grey"/></visual>',
    )
    joint("platform_mount", "fixed", "world", "platform_base", cell.T_world_platform)
    axes = ("1 0 0", "0 1 0", "0 0 1", "0 0 1", "0 1 0", "1 0 0")
    kids = ("platform_px", "platform_py", "platform_pz", "platform_ra", "platform_rb", "platform_top")
    parent = "platform_base"
    eye = np.eye(4)
    for k in range(6):
        kind = "prismatic" if k < 3 else "revolute"
        link(
            kids[k],
            '<visual><geometry><cylinder radius="0.2" length="0.02"/></geometry><material name="blue"/>'
            "</visual>"
            if kids[k] == "platform_top"
            else "",
        )
        joint(PLATFORM_JOINTS[k], kind, parent, kids[k], eye, axes[k], (plo[k], phi_[k], pv))
        parent = kids[k]
    link(
        "spindle",
        '<visual><origin xyz="0 0 0.03"/><geometry><cylinder radius="0.08" length="0.06"/></geometry>'
        '<material name="dark"/></visual>',
    )
    joint(
        SPINDLE_JOINT,
        "revolute",
        "platform_top",
        "spindle",
        eye,
        "0 0 1",
        (-100 * math.pi, 100 * math.pi, cell.spindle.velocity),
    )
    mesh = ""
    if mandrel_mesh is not None:
        mesh = (
            f"<visual>{_origin(np.eye(4) if T_mandrel_mesh is None else np.asarray(T_mandrel_mesh))}"
            f'<geometry><mesh filename="{escape(Path(mandrel_mesh).as_posix())}" '
            f'scale="{mesh_scale:g} {mesh_scale:g} {mesh_scale:g}"/></geometry>'
            '<material name="grey"/></visual>'
        )
    link("mandrel", mesh)
    joint("chuck", "fixed", "spindle", "mandrel", cell.T_top_mandrel)
    out.append("</robot>")
    return "\n".join(out) + "\n"


def write_urdf(
    cell: Cell,
    path: str | Path,
    name: str | None = None,
    mandrel_mesh: str | Path | None = None,
    mesh_scale: float = 1.0,
    T_mandrel_mesh: np.ndarray | None = None,
) -> Path:
    """Write :func:`cell_urdf` to ``path`` atomically; returns the path."""
    return atomic_write_text(path, cell_urdf(cell, name, mandrel_mesh, mesh_scale, T_mandrel_mesh))
