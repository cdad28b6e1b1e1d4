"""The metadata a job's plan carries (``plan.meta``, written to the plan's ``.json`` by
:meth:`planner.plan.Plan.save`): the job, the course, the cell, the mandrel and its placement, the ply's
parameters, the decomposition's issues and statistics (SI units)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .load import Job
from .schema import MeshSpec

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

    from ..decompose import Decomposition
    from ..mandrels import Mandrel

__all__ = ["jsonable", "plan_meta"]


def jsonable(x: Any) -> Any:
    """``x`` with every container, numpy scalar and small array made JSON-ready (arrays of more than 64
    entries as ``"<array (shape)>"``, non-finite floats and unknown objects as their ``str``)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 64 else f"<array {x.shape}>"
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


def plan_meta(job: Job, cell: Cell, mandrel: Mandrel, name: str, ply: int, index: int,
              d: Decomposition) -> dict[str, Any]:
    """The metadata of the plan of course ``index`` of ply ``ply`` (stem ``name``) of ``job``, decomposed as
    ``d`` on ``cell``, on ``mandrel`` (a mesh mandrel is named by its file)."""
    spec = job.spec
    ply_spec = spec.plies[ply]
    cell_meta: dict[str, Any] = {"name": cell.name}
    if spec.cell.file:
        cell_meta["file"] = str(Path(spec.cell.file).resolve())
    mandrel_meta = ({"kind": "mesh", "path": spec.mandrel.path} if isinstance(spec.mandrel, MeshSpec)
                    else mandrel.to_dict())
    return {
        "job": job.name, "content_hash": job.content_hash, "course": name, "ply": ply, "course_index": index,
        "method": d.method, "cell": cell_meta, "mandrel": jsonable(mandrel_meta),
        "placement": list(spec.mandrel.placement), "course_width_m": ply_spec.course_width,
        "layup_speed_m_s": spec.timing.layup_speed, "ply_angle_rad": ply_spec.angle, "path": ply_spec.path,
        "issues": [{"index": int(i.index), "kind": i.kind, "joint": i.joint,
                    "value": None if i.value is None else float(i.value)} for i in d.issues],
        "decomposition_stats": jsonable(d.stats.to_json() if d.stats is not None else {}),
    }
