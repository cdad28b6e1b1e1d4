"""Exports of a plan: per-device CSV (8 ms), the JSON plan, a Fanuc TP program (``.LS``), a URDF of the cell.

Import the sub-modules directly (``from planner.export import fanuc_ls``); :func:`export_plan` writes any
set of formats for one plan.

Joint conventions at this edge: the CSV's ``J1_deg … J6_deg`` and the ``.LS`` points are the robot
controller's joints (where the limits of Table 4-1 apply; for the Fanuc J3 is coupled to J2); the URDF's
``joint1 … joint6`` and the JSON's ``q`` are the DH joint variables. Convert with
:meth:`kinematics.serial.SerialRobot.controller_from_dh` / ``dh_from_controller`` — feeding one to the
other puts the roller far off.

Runnable formats (:data:`RUNNABLE`: the 8 ms command streams and robot programs) are written only for a
feasible plan (:attr:`planner.plan.Plan.feasible`), unless ``allow_infeasible``; then each carries a header
saying why it is infeasible. Robot programs only for robots that run them (:func:`program_refusal`): the
``.LS`` is a Fanuc program; coafp has no Denso (PAC) program writer, so a Denso cell gets a refusal
naming the formats it can have.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from kinematics.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from kinematics.cell import Cell

    from ..plan import Plan

__all__ = [
    "export_plan",
    "FORMATS",
    "RUNNABLE",
    "InfeasibleExportError",
    "program_refusal",
    "infeasible_reason",
]

FORMATS = ("csv", "json", "fanuc-ls", "urdf")
#: formats a cell runs as they are (command streams, robot programs)
RUNNABLE = ("csv", "fanuc-ls")
#: the robot models (``SerialRobot.name``) each robot-program format is for
PROGRAM_ROBOTS = {"fanuc-ls": ("fanuc_m20ia",)}


class InfeasibleExportError(InvalidInputError):
    """A runnable export of an infeasible (or never checked) plan was asked for without
    ``allow_infeasible``."""


def program_refusal(fmt: str, cell: Cell) -> str:
    """``""`` when ``cell``'s robot runs programs of format ``fmt`` (or ``fmt`` is no robot program), else
    the refusal: which robot, what the format is for, and the formats available."""
    robots = PROGRAM_ROBOTS.get(fmt)
    name = cell.robot.name
    if robots is None or name in robots:
        return ""
    avail = [f for f in FORMATS if f not in PROGRAM_ROBOTS or name in PROGRAM_ROBOTS[f]]
    return (
        f"{fmt}: a Fanuc TP program is not written for the {name} (it runs no Fanuc programs, and coafp has "
        f"no writer for its own language, Denso PAC); available for this cell: {', '.join(avail)} (the CSV "
        f"holds its controller joints every 8 ms)"
    )


def infeasible_reason(plan: Plan) -> str:
    """``""`` for a feasible plan, else one line saying why it is not (its check's summary)."""
    if plan.feasible:
        return ""
    if plan.check is None:
        return "the plan was never checked"
    return plan.check.summary()


def export_plan(
    plan: Plan,
    cell: Cell,
    out_dir: str | Path,
    formats: tuple[str, ...] | list[str] = FORMATS,
    stem: str = "plan",
    mandrel_mesh: str | Path | None = None,
    T_mandrel_mesh: np.ndarray | None = None,
    allow_infeasible: bool = False,
) -> dict[str, list[Path]]:
    """Write ``formats`` of ``plan`` into ``out_dir`` as ``<stem>_<device>.csv``, ``<stem>.plan.json``,
    ``<stem>.ls``, ``cell.urdf`` (with ``mandrel_mesh`` at ``T_mandrel_mesh`` as the mandrel's visual);
    returns the written paths per format.

    Raises :class:`InvalidInputError` for an unknown format or a robot program the cell's robot does not run
    (:func:`program_refusal`), :class:`InfeasibleExportError` for a runnable format (:data:`RUNNABLE`) of an
    infeasible plan unless ``allow_infeasible`` (then the CSV and ``.LS`` carry a header saying why);
    nothing is written then.
    """
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise InvalidInputError(f"unknown export format(s) {bad}; allowed: {', '.join(FORMATS)}")
    refused = [r for r in (program_refusal(f, cell) for f in formats) if r]
    if refused:
        raise InvalidInputError("; ".join(refused))
    why = infeasible_reason(plan)
    runnable = [f for f in formats if f in RUNNABLE]
    if why and runnable and not allow_infeasible:
        name = plan.meta.get("course", stem)
        raise InfeasibleExportError(
            f"{name}: not writing {', '.join(runnable)} of an infeasible plan ({why}); "
            f"allow_infeasible (--export-infeasible) writes them with a header saying so"
        )
    out_dir = Path(out_dir)
    written: dict[str, list[Path]] = {}
    if "csv" in formats:
        from .csv import write_csv

        written["csv"] = list(write_csv(plan, cell, out_dir, prefix=f"{stem}_", note=why).values())
    if "json" in formats:
        from .json import write_json

        written["json"] = [write_json(plan, out_dir / f"{stem}.plan.json")]
    if "fanuc-ls" in formats:
        from .fanuc_ls import write_ls

        path = out_dir / f"{stem}.ls"
        write_ls(plan, cell, path, infeasible=why)
        written["fanuc-ls"] = [path]
    if "urdf" in formats:
        from .urdf import write_urdf

        written["urdf"] = [
            write_urdf(cell, out_dir / "cell.urdf", mandrel_mesh=mandrel_mesh, T_mandrel_mesh=T_mandrel_mesh)
        ]
    return written
