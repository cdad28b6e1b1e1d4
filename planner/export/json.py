"""The plan as one self-contained JSON document (SI units, every array), and back.

Layout: ``{"format": "coafp-plan", "version": 1, "units": {...}, "meta": {...}, "feasible": bool,
"check": {...} (:meth:`planner.check.PlanCheck.to_json`, or null), "n": N, "dt": dt,
"t": [...], "s": [...], "q": [[...]], "pose": [[...]], "phi": [...], "theta": [[...]],
"T_mandrel_roller": [[[...]]]}``. Floats are written with Python's shortest round-trip repr, so
:func:`read_json` returns the plan bit for bit.
"""

from __future__ import annotations

import json as _json
from pathlib import Path
from typing import Any

import numpy as np

from kinematics.errors import InvalidInputError

from ..check import PlanCheck
from ..plan import Plan, _json_default
from ._atomic import atomic_write_text

__all__ = ["plan_to_dict", "plan_from_dict", "write_json", "read_json", "JSON_FORMAT", "JSON_VERSION"]

JSON_FORMAT = "coafp-plan"
JSON_VERSION = 1
_ARRAYS = ("t", "s", "q", "pose", "phi", "theta", "T_mandrel_roller")
UNITS = {
    "t": "s",
    "s": "m",
    "q": "rad (serial DH joint variables)",
    "pose": "m, m, m, rad, rad, rad (x, y, z, alpha, "
    "beta, gamma of the platform top in the platform base, R = Rz Ry Rx)",
    "phi": "rad (spindle)",
    "theta": "rad (platform cranks)",
    "T_mandrel_roller": "m (4x4 homogeneous, roller seen from the mandrel)",
}


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The JSON document of a plan (nested lists of floats)."""
    d: dict[str, Any] = {
        "format": JSON_FORMAT,
        "version": JSON_VERSION,
        "units": UNITS,
        "n": plan.n,
        "dt": plan.dt,
        "duration_s": plan.duration,
        "meta": plan.meta,
        "feasible": plan.feasible,
        "check": None if plan.check is None else plan.check.to_json(),
    }
    for k in _ARRAYS:
        d[k] = np.asarray(getattr(plan, k)).tolist()
    return d


def plan_from_dict(d: dict[str, Any], where: str = "plan JSON") -> Plan:
    """Rebuild a :class:`Plan` from :func:`plan_to_dict`'s document (validated)."""
    if d.get("format") != JSON_FORMAT:
        raise InvalidInputError(
            f"{where}: not a coafp plan (format {d.get('format')!r}, expected {JSON_FORMAT!r})"
        )
    if d.get("version") != JSON_VERSION:
        raise InvalidInputError(f"{where}: version {d.get('version')!r}, this coafp reads {JSON_VERSION}")
    missing = [k for k in _ARRAYS if k not in d]
    if missing:
        raise InvalidInputError(f"{where}: missing arrays {missing}")
    chk = d.get("check")
    return Plan(
        meta=dict(d.get("meta") or {}),
        check=None if chk is None else PlanCheck.from_json(chk),
        **{k: np.asarray(d[k], dtype=float) for k in _ARRAYS},
    )


def write_json(plan: Plan, path: str | Path) -> Path:
    """Write the plan's JSON document atomically; returns the path."""
    return atomic_write_text(path, _json.dumps(plan_to_dict(plan), default=_json_default))


def read_json(path: str | Path) -> Plan:
    """Read a plan written by :func:`write_json`."""
    path = Path(path)
    try:
        d = _json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidInputError(f"{path}: cannot read the plan JSON: {exc}") from None
    return plan_from_dict(d, str(path))
