"""Exports of a plan: per-device CSV (8 ms), the JSON plan, a Fanuc TP program (``.LS``), a URDF of the cell.

Import the sub-modules directly (``from planner.export import fanuc_ls``); :func:`export_plan` writes any
set of formats for one plan.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from kinematics.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

    from ..plan import Plan

__all__ = ["export_plan", "FORMATS"]

FORMATS = ("csv", "json", "fanuc-ls", "urdf")


def export_plan(plan: "Plan", cell: "Cell", out_dir: str | Path, formats: tuple[str, ...] | list[str] = FORMATS,
                stem: str = "plan", mandrel_mesh: str | Path | None = None, T_mandrel_mesh=None,
                ) -> dict[str, list[Path]]:
    """Write ``formats`` of ``plan`` into ``out_dir`` as ``<stem>_<device>.csv``, ``<stem>.plan.json``,
    ``<stem>.ls``, ``cell.urdf`` (with ``mandrel_mesh`` at ``T_mandrel_mesh`` as the mandrel's visual);
    returns the written paths per format."""
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise InvalidInputError(f"unknown export format(s) {bad}; allowed: {', '.join(FORMATS)}")
    out_dir = Path(out_dir)
    written: dict[str, list[Path]] = {}
    if "csv" in formats:
        from .csv import write_csv

        written["csv"] = list(write_csv(plan, cell, out_dir, prefix=f"{stem}_").values())
    if "json" in formats:
        from .json import write_json

        written["json"] = [write_json(plan, out_dir / f"{stem}.plan.json")]
    if "fanuc-ls" in formats:
        from .fanuc_ls import write_ls

        path = out_dir / f"{stem}.ls"
        write_ls(plan, cell, path)
        written["fanuc-ls"] = [path]
    if "urdf" in formats:
        from .urdf import write_urdf

        written["urdf"] = [write_urdf(cell, out_dir / "cell.urdf", mandrel_mesh=mandrel_mesh,
                                      T_mandrel_mesh=T_mandrel_mesh)]
    return written
