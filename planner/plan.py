"""The timed plan: joint trajectories of the three devices, the task trajectory, metadata; NPZ + JSON I/O.

All arrays are sampled on one time grid (the 8 ms controller period by default) and use the cell's joint
convention (:mod:`kinematics.cell`): ``q`` serial DH joint variables [rad], ``pose`` platform pose of F_t^P
in the platform base (x, y, z [m], α, β, γ [rad]), ``phi`` spindle angle [rad], ``theta`` crank angles [rad].
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kinematics.errors import InvalidInputError

from .check import PlanCheck

Array = np.ndarray

__all__ = ["Plan", "PLAN_FORMAT_VERSION", "CONTROL_PERIOD"]

PLAN_FORMAT_VERSION = 2  # 2: the typed check (meta["check"])
CONTROL_PERIOD = 0.008  # [s] Fanuc DPM path-update cycle


@dataclass(frozen=True, eq=False)
class Plan:
    """A timed plan of the 13 cell joints.

    Attributes:
        t: ``(N,)`` [s] sample times ``i·dt`` from 0, uniform to the last sample (a plan from
            :func:`planner.timing.time_parameterize` ends there at rest on the course's last point; its
            :attr:`check` flags a grid that is not uniform).
        s: ``(N,)`` [m] course arclength reached at each sample.
        q: ``(N, 6)`` [rad] serial DH joint variables.
        pose: ``(N, 6)`` [m, rad] platform pose.
        phi: ``(N,)`` [rad] spindle angle.
        theta: ``(N, 6)`` [rad] platform crank angles (the actuators) for ``pose``.
        T_mandrel_roller: ``(N, 4, 4)`` [m] the planned roller pose seen from the mandrel.
        meta: JSON-serialisable metadata (cell, course, method, solver statistics, timing summary).
        check: the verdict on these samples (:class:`~planner.check.PlanCheck`); ``None`` for a plan nobody
            checked, which is never :attr:`feasible`. Saved as ``meta["check"]`` (and ``meta["feasible"]``).
    """

    t: Array
    s: Array
    q: Array
    pose: Array
    phi: Array
    theta: Array
    T_mandrel_roller: Array
    meta: dict[str, Any] = field(default_factory=dict)
    check: PlanCheck | None = None

    def __post_init__(self) -> None:
        n = len(self.t)
        shapes = {"s": (n,), "q": (n, 6), "pose": (n, 6), "phi": (n,), "theta": (n, 6),
                  "T_mandrel_roller": (n, 4, 4)}
        for name, shape in shapes.items():
            a = getattr(self, name)
            if np.shape(a) != shape:
                raise InvalidInputError(f"Plan.{name}: expected shape {shape}, got {np.shape(a)}")
            if not np.all(np.isfinite(a)):
                raise InvalidInputError(f"Plan.{name}: non-finite values")

    @property
    def feasible(self) -> bool:
        """True when the plan was checked and its check found nothing over a limit."""
        return self.check is not None and self.check.feasible

    @property
    def n(self) -> int:
        """Number of samples."""
        return len(self.t)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return float(self.t[1] - self.t[0]) if self.n > 1 else CONTROL_PERIOD

    @property
    def duration(self) -> float:
        """Total time [s]."""
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    @property
    def joints(self) -> Array:
        """``(N, 13)`` cell joints (q, pose, phi)."""
        return np.column_stack([self.q, self.pose, self.phi])

    def save(self, path: str | Path) -> Path:
        """Write ``<path>.npz`` (arrays) and ``<path>.json`` (metadata + format version); returns the npz
        path."""
        path = Path(path)
        base = path.with_suffix("") if path.suffix in (".npz", ".json") else path
        base.parent.mkdir(parents=True, exist_ok=True)
        npz = base.with_suffix(".npz")
        tmp = base.with_name(base.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            t=self.t,
            s=self.s,
            q=self.q,
            pose=self.pose,
            phi=self.phi,
            theta=self.theta,
            T_mandrel_roller=self.T_mandrel_roller,
        )
        tmp.replace(npz)
        meta = {
            "format_version": PLAN_FORMAT_VERSION,
            "n": self.n,
            "dt": self.dt,
            "duration_s": self.duration,
            **self.meta,
            "feasible": self.feasible,
            "check": None if self.check is None else self.check.to_json(),
        }
        base.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=_json_default))
        return npz

    @classmethod
    def load(cls, path: str | Path) -> Plan:
        """Read a plan written by :meth:`save` (either file name, or the common stem)."""
        path = Path(path)
        base = path.with_suffix("") if path.suffix in (".npz", ".json") else path
        npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
        for f in (npz, js):
            if not f.exists():
                raise InvalidInputError(f"plan file missing: {f}")
        meta = json.loads(js.read_text())
        version = meta.get("format_version")
        if version != PLAN_FORMAT_VERSION:
            raise InvalidInputError(
                f"{js}: plan format_version {version!r}, this coafp reads {PLAN_FORMAT_VERSION}"
            )
        with np.load(npz) as z:
            arrays = {k: z[k] for k in ("t", "s", "q", "pose", "phi", "theta", "T_mandrel_roller")}
        for k in ("format_version", "n", "dt", "duration_s", "feasible"):
            meta.pop(k, None)
        chk = meta.pop("check", None)
        return cls(meta=meta, check=None if chk is None else PlanCheck.from_json(chk), **arrays)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
