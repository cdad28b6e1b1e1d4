"""Machine parameters: one data file per machine in ``kinematics/data``, read once into frozen dataclasses.

The files speak mm and degrees (the thesis's units); everything here is SI (m, rad, s).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from typing import Any

import numpy as np

from .errors import InvalidInputError
from .transforms import trans

Array = np.ndarray

__all__ = ["JointBox", "SerialParams", "load_data", "safe_set_data", "serial_params"]


@cache
def load_data(name: str) -> dict[str, Any]:
    """The parsed TOML file ``kinematics/data/<name>.toml`` (cached; treat as read-only)."""
    try:
        text = resources.files("kinematics").joinpath("data", f"{name}.toml").read_text()
    except FileNotFoundError:
        raise InvalidInputError(f"no machine data file 'kinematics/data/{name}.toml'") from None
    return tomllib.loads(text)


_UNIT_SUFFIXES = {"_deg": math.pi / 180.0, "_mm": 1e-3, "_rad": 1.0, "_m": 1.0}


def _si_table(raw: dict[str, Any], where: str) -> dict[str, Any]:
    """Numbers of a data table in SI, keys without their unit suffix (``_deg`` -> rad, ``_mm`` -> m,
    ``_rad`` / ``_m`` dropped; no suffix: dimensionless); sub-tables recursively; ``sources`` skipped."""
    out: dict[str, Any] = {}
    for k, v in raw.items():
        if k == "sources":
            continue
        if isinstance(v, dict):
            out[k] = _si_table(v, f"{where}.{k}")
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InvalidInputError(f"{where}: '{k}' must be a number, got {v!r}")
        for suffix, factor in _UNIT_SUFFIXES.items():
            if k.endswith(suffix):
                # x * (pi / 180) is math.radians(x) bit for bit
                out[k[: -len(suffix)]] = float(v) * factor if factor != 1.0 else float(v)
                break
        else:
            out[k] = float(v)
    return out


def safe_set_data(cell: str = "default") -> dict[str, Any]:
    """The ``[<cell>.safe_set]`` table of ``kinematics/data/cells.toml`` in SI (rad, m): the thesis's stop
    and triggers and the tiers ``plan`` / ``policy`` / ``supervisor`` (read by
    :mod:`constraints.safe_set`)."""
    cells = load_data("cells")
    if cell not in cells or "safe_set" not in cells[cell]:
        raise InvalidInputError(f"cells.toml: no [{cell}.safe_set] table")
    return _si_table(cells[cell]["safe_set"], f"cells.toml [{cell}.safe_set]")


def _arr(x: Any, shape: tuple[int, ...], what: str) -> Array:
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        raise InvalidInputError(f"{what}: expected shape {shape}, got {a.shape}")
    return a


@dataclass(frozen=True)
class JointBox:
    """Joint limits of a serial robot, a box in the *controller's* joint convention.

    Attributes:
        lower, upper: position limits ``(6,)`` [rad], controller convention.
        velocity: speed limits ``(6,)`` [rad/s] of the controller joints.
        acceleration: acceleration limits ``(6,)`` [rad/s^2].
        M, c: the controller joints are ``J = M q + c`` for DH joint variables ``q`` [rad].
    """

    lower: Array
    upper: Array
    velocity: Array
    acceleration: Array
    M: Array
    c: Array
    M_inv: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "M_inv", np.linalg.inv(self.M))


@dataclass(frozen=True)
class SerialParams:
    """A wrist-partitioned 6R arm in modified (Craig) DH form, SI units.

    Row i (0-based) is joint i+1:
    ``T_{i,i+1}(q) = Rx(alpha[i]) Tx(a[i]) Rz(q[i] + theta_offset[i]) Tz(d[i])``.
    ``T_base_0`` places DH frame 0 in the robot's base frame; ``T_6_flange`` places the flange in frame 6.
    """

    name: str
    alpha: Array
    a: Array
    d: Array
    theta_offset: Array
    T_base_0: Array
    T_6_flange: Array
    limits: JointBox
    repeatability: float


def serial_params(name: str) -> SerialParams:
    """Read ``kinematics/data/<name>.toml`` into :class:`SerialParams` (mm/deg -> m/rad)."""
    raw = load_data(name)
    dh = _arr(raw["dh"], (6, 4), f"{name}.toml: dh")
    lim = raw["limits"]
    ctrl = raw["controller"]
    d2r = np.pi / 180.0
    box = JointBox(
        lower=_arr(lim["position_min"], (6,), f"{name}.toml: limits.position_min") * d2r,
        upper=_arr(lim["position_max"], (6,), f"{name}.toml: limits.position_max") * d2r,
        velocity=_arr(lim["velocity"], (6,), f"{name}.toml: limits.velocity") * d2r,
        acceleration=_arr(lim["acceleration"], (6,), f"{name}.toml: limits.acceleration") * d2r,
        M=_arr(ctrl["M"], (6, 6), f"{name}.toml: controller.M"),
        c=_arr(ctrl["c"], (6,), f"{name}.toml: controller.c") * d2r,
    )
    if np.any(box.lower >= box.upper):
        raise InvalidInputError(f"{name}.toml: limits.position_min must be below position_max")
    return SerialParams(
        name=raw["name"],
        alpha=dh[:, 0] * d2r,
        a=dh[:, 1] * 1e-3,
        d=dh[:, 2] * 1e-3,
        theta_offset=dh[:, 3] * d2r,
        T_base_0=trans(0.0, 0.0, float(raw.get("base_z", 0.0)) * 1e-3),
        T_6_flange=trans(0.0, 0.0, float(raw.get("flange_z", 0.0)) * 1e-3),
        limits=box,
        repeatability=float(raw.get("repeatability_mm", 0.0)) * 1e-3,
    )
