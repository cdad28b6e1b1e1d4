"""Per-device CSV files on the 8 ms controller grid: robot (controller joints), platform (pose and cranks),
spindle.

Units at this edge: time [s], angles [deg], lengths [mm]. The robot's joints ``J1_deg … J6_deg`` are in its
controller's convention (:meth:`kinematics.serial.SerialRobot.controller_from_dh`), not the DH joint
variables of the URDF and the JSON plan. A CSV of an infeasible plan (written only when asked) starts with
``#`` lines saying why; :func:`read_csv` skips them.
"""

from __future__ import annotations

import csv as _csv
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from kinematics.errors import InvalidInputError

from ..plan import CONTROL_PERIOD, Plan
from ._atomic import atomic_write_text

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["DeviceTable", "device_tables", "write_csv", "read_csv", "resample", "DEVICES"]

DEVICES = ("robot", "platform", "spindle")


class DeviceTable(NamedTuple):
    """One device's samples: ``columns`` (names with units) and ``values (N, len(columns))``."""

    device: str
    columns: tuple[str, ...]
    values: np.ndarray


def resample(
    plan: Plan, dt: float = CONTROL_PERIOD
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``t, q, pose, phi, theta`` linearly interpolated on the uniform grid ``t0, t0 + dt, ...``.

    The grid stays uniform to its last sample: when the plan's duration is not a whole number of ``dt``,
    the grid runs on to the next multiple (less than one period) holding the plan's last sample there (the
    plan ends at rest). Returns the plan's own samples unchanged when it is already on that grid.
    """
    if not dt > 0:
        raise InvalidInputError(f"dt must be > 0 [s], got {dt!r}")
    if plan.n < 2 or abs(plan.dt - dt) < 1e-12:
        return plan.t, plan.q, plan.pose, plan.phi, plan.theta
    t0, t1 = float(plan.t[0]), float(plan.t[-1])
    n = int(np.ceil((t1 - t0) / dt - 1e-9)) + 1
    t = t0 + dt * np.arange(n)

    def interp(a: np.ndarray) -> np.ndarray:
        a2 = a.reshape(plan.n, -1)
        return np.column_stack([np.interp(t, plan.t, a2[:, k]) for k in range(a2.shape[1])]).reshape(
            (len(t),) + a.shape[1:]
        )

    return t, interp(plan.q), interp(plan.pose), interp(plan.phi), interp(plan.theta)


def device_tables(plan: Plan, cell: Cell, dt: float = CONTROL_PERIOD) -> list[DeviceTable]:
    """The three device tables of a plan on the ``dt`` grid (robot, platform, spindle)."""
    t, q, pose, phi, theta = resample(plan, dt)
    J = np.rad2deg(cell.robot.controller_from_dh(q))
    robot = DeviceTable("robot", ("t_s",) + tuple(f"J{i}_deg" for i in range(1, 7)), np.column_stack([t, J]))
    plat_cols = ("t_s", "x_mm", "y_mm", "z_mm", "alpha_deg", "beta_deg", "gamma_deg") + tuple(
        f"theta{i}_deg" for i in range(1, 7)
    )
    platform = DeviceTable(
        "platform",
        plat_cols,
        np.column_stack([t, pose[:, :3] * 1e3, np.rad2deg(pose[:, 3:]), np.rad2deg(theta)]),
    )
    spindle = DeviceTable("spindle", ("t_s", "phi_deg"), np.column_stack([t, np.rad2deg(phi)]))
    return [robot, platform, spindle]


def write_csv(
    plan: Plan, cell: Cell, out_dir: str | Path, prefix: str = "", dt: float = CONTROL_PERIOD, note: str = ""
) -> dict[str, Path]:
    """Write ``<prefix>robot.csv``, ``<prefix>platform.csv``, ``<prefix>spindle.csv`` (atomically); returns
    the paths.

    ``note`` (why the plan is infeasible) is written as ``# INFEASIBLE PLAN: ...`` lines before the header."""
    out_dir = Path(out_dir)
    out: dict[str, Path] = {}
    head = [f"# INFEASIBLE PLAN - do not run: {note}".replace("\n", " ")] if note else []
    for tab in device_tables(plan, cell, dt):
        lines = head + [",".join(tab.columns)]
        lines += [",".join(f"{v:.6f}" for v in row) for row in tab.values]
        path = out_dir / f"{prefix}{tab.device}.csv"
        atomic_write_text(path, "\n".join(lines) + "\n")
        out[tab.device] = path
    return out


def read_csv(path: str | Path) -> DeviceTable:
    """Read a device CSV written by :func:`write_csv` back into a :class:`DeviceTable`."""
    path = Path(path)
    with path.open(newline="") as f:
        rows = list(_csv.reader(line for line in f if not line.startswith("#")))
    if not rows:
        raise InvalidInputError(f"{path}: empty CSV")
    values = (
        np.array([[float(x) for x in r] for r in rows[1:]]) if len(rows) > 1 else np.zeros((0, len(rows[0])))
    )
    return DeviceTable(path.stem.split("_")[-1] if "_" in path.stem else path.stem, tuple(rows[0]), values)
