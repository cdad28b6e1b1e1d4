"""Staged writing of a planned job: the output folder checked before planning, the plans, exports and
report built in a staging folder inside it, then installed file by file.

The outputs are additive (:func:`install_outputs`: the user's files stay; only the files the previous run
listed in its ``summary.json`` and this run did not write again are removed), runnable exports of an
infeasible course are withheld (:func:`withheld_formats`), and staging folders a killed run left are removed
(:func:`clean_stale_stages`). :func:`write_outputs` writes a :class:`planner.pipeline.PlannedJob` as it is:
its cell, mandrel and placement, nothing rebuilt.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from kinematics.errors import CoafpError

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

    from .pipeline import PlannedJob
    from .plan import Plan

__all__ = [
    "MANAGED",
    "RUNNABLE_FORMATS",
    "STAGE_PREFIX",
    "OutputDirError",
    "Progress",
    "check_output_dir",
    "clean_stale_stages",
    "files_under",
    "install_outputs",
    "pid_alive",
    "previous_files",
    "withheld_formats",
    "write_outputs",
]

#: ``progress(stage, done, total)``: what the pipeline reports while it plans and writes
Progress = Callable[[str, int, int], None]
#: the entries of an output folder that :func:`planner.pipeline.run_job` writes (file by file: see
#: :func:`install_outputs`)
MANAGED = ("plans", "exports", "report.html", "summary.json", "job.toml", "courses.png", "joints.png",
           "margins.png", "platform.png", "coverage.png")


class OutputDirError(CoafpError):
    """The output folder cannot be used: a file in the way, not writable, a special file. ``path`` is the
    offending path (the CLI exits 2 naming it)."""

    def __init__(self, path: Path, reason: str):
        super().__init__(f"output folder {path}: {reason}")
        self.path = path
        self.reason = reason


#: plan formats that a cell runs (8 ms command streams, robot programs): withheld for an infeasible plan
RUNNABLE_FORMATS = ("csv", "fanuc-ls")
#: prefix of run_job's staging folders (inside the output folder; ``<prefix><host>-<pid>-<hex>``)
STAGE_PREFIX = ".coafp-stage-"


def check_output_dir(out_dir: str | Path) -> Path:
    """Check, before any planning, that ``out_dir`` can be written; returns it absolute.

    Every existing component of the path must be a folder, and the deepest existing one must accept a new
    file (a probe file is created there and removed: this holds for root too, whom ``os.access`` does not
    stop). Raises :class:`OutputDirError` naming the offending path. Creates nothing that stays.
    """
    out = Path(os.path.abspath(out_dir))
    probe_dir = out
    while not probe_dir.exists():
        if probe_dir.is_symlink():
            raise OutputDirError(probe_dir, "is a dangling symbolic link")
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        what = (
            "is a file, not a folder" if probe_dir.is_file() else "is not a folder (a device or special file)"
        )
        raise OutputDirError(probe_dir, what)
    try:
        fd, tmp = tempfile.mkstemp(prefix=".coafp-probe-", dir=probe_dir)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputDirError(probe_dir, f"cannot create files there ({exc.strerror or exc})") from None
    return out


def pid_alive(pid: int) -> bool:
    """True when a process ``pid`` exists on this host (one of another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_stages(out: Path) -> list[Path]:
    """Remove the staging folders a killed :func:`run_job` left in ``out`` (this host's, whose process is
    gone); returns what was removed."""
    host = socket.gethostname()
    removed: list[Path] = []
    if not out.is_dir():
        return removed
    for d in out.glob(f"{STAGE_PREFIX}*"):
        parts = d.name[len(STAGE_PREFIX) :].rsplit("-", 2)
        if len(parts) != 3 or parts[0] != host or not parts[1].isdigit():
            continue
        if int(parts[1]) != os.getpid() and not pid_alive(int(parts[1])):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def files_under(root: Path) -> list[str]:
    """Every file below ``root``, as sorted POSIX paths relative to it."""
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file() or p.is_symlink())


def previous_files(out: Path) -> list[str]:
    """The files the last run wrote into ``out`` (``summary.json``'s ``files``; none when unknown)."""
    try:
        d = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return []
    files = d.get("files") if isinstance(d, dict) else None
    return [f for f in files if isinstance(f, str)] if isinstance(files, list) else []


def install_outputs(stage: Path, out: Path, previous: list[str] | tuple[str, ...] = ()) -> list[str]:
    """Move every file of ``stage`` into ``out`` (same relative paths, each by an atomic rename) and remove
    the files of ``previous`` (what an earlier run of coafp wrote there) that this run did not write again.

    Nothing else in ``out`` is touched: the user's own files, even inside ``plans/`` or ``exports/``, stay.
    Returns the installed files (relative POSIX paths). Raises :class:`OutputDirError` when a folder of the
    user's is where a file goes.
    """
    files = files_under(stage)
    out.mkdir(parents=True, exist_ok=True)
    for rel in files:
        target = out / rel
        for parent in reversed(target.relative_to(out).parents):
            p = out / parent
            if p.exists() and not p.is_dir():
                raise OutputDirError(p, f"a file is where coafp writes the folder {parent}/")
        if target.is_dir() and not target.is_symlink():
            raise OutputDirError(target, "a folder is where coafp writes a file")
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage / rel, target)
    new = set(files)
    root = out.resolve()
    for rel in previous:
        if rel in new or rel == "summary.json" or rel.startswith("/") or ".." in Path(rel).parts:
            continue
        old = out / rel
        if old.is_file() and root in old.resolve().parents:
            old.unlink()
            with contextlib.suppress(OSError):  # an emptied managed folder goes too
                if old.parent != out and not any(old.parent.iterdir()):
                    old.parent.rmdir()
    return files


def withheld_formats(
    plan: Plan, formats: Sequence[str], cell: Cell, export_infeasible: bool = False
) -> dict[str, str]:
    """The formats of ``formats`` not to write for ``plan``, each with why: runnable formats
    (:data:`RUNNABLE_FORMATS`) of an infeasible plan (unless ``export_infeasible``), and robot programs the
    cell's robot does not run (:func:`planner.export.program_refusal`)."""
    from .export import program_refusal

    out: dict[str, str] = {}
    for f in formats:
        why = program_refusal(f, cell)
        if why:
            out[f] = why
        elif f in RUNNABLE_FORMATS and not plan.feasible and not export_infeasible:
            first = plan.check.summary() if plan.check is not None else "the plan was never checked"
            out[f] = (
                f"not written: the plan is infeasible ({first}); --export-infeasible writes it with a "
                f"header saying so"
            )
    return out


def write_outputs(
    planned: PlannedJob,
    stage: Path,
    progress: Progress | None = None,
    export_infeasible: bool = False,
) -> tuple[Path | None, dict[str, list[str]], dict[str, dict[str, str]]]:
    """Write the plans, exports and report of ``planned`` into ``stage`` (the job's ``[outputs]``).

    Returns the report page relative to ``stage`` (``report.html``, or ``None``), the written exports per
    format and the withheld formats per course (:func:`withheld_formats`). Uses the planned job's cell,
    mandrel and placement (:attr:`PlannedJob.T_mandrel_geometry`): nothing is rebuilt.
    """
    from .export import export_plan
    from .report import write_report

    job, cell, courses = planned.job, planned.cell, planned.courses
    out = job.spec.outputs
    exports: dict[str, list[str]] = {}
    withheld: dict[str, dict[str, str]] = {}
    mesh_name = None
    T_mesh = None
    if courses and "urdf" in out.formats:
        mesh_name = "mandrel.stl"
        (stage / "exports").mkdir(parents=True, exist_ok=True)
        planned.mandrel.export_mesh(str(stage / "exports" / mesh_name))
        T_mesh = planned.T_mandrel_geometry
    for n, pc in enumerate(courses):
        if progress:
            progress(f"exporting {pc.name}", n, len(courses))
        pc.plan.save(stage / "plans" / pc.name)
        skip = withheld_formats(pc.plan, out.formats, cell, export_infeasible)
        if skip:
            withheld[pc.name] = skip
        fmts: list[str] = [f for f in out.formats if f not in skip]
        w = export_plan(
            pc.plan,
            cell,
            stage / "exports",
            fmts,
            stem=pc.name,
            mandrel_mesh=mesh_name,
            T_mandrel_mesh=T_mesh,
            allow_infeasible=export_infeasible,
        )
        for k, v in w.items():
            exports.setdefault(k, []).extend(p.relative_to(stage).as_posix() for p in v)
    exports = {k: sorted(set(v)) for k, v in exports.items()}
    report = None
    if courses and (out.report or out.figures):
        if progress:
            progress("report", 0, 1)
        summary = {
            "job": job.name,
            "description": job.spec.description,
            "cell": cell.name,
            "mandrel": job.spec.mandrel.kind,
            "method": job.spec.decomposition.method,
            "lay-up speed [mm/s]": round(job.spec.timing.layup_speed * 1e3, 3),
            "content hash": job.content_hash[:16],
        }
        rep = write_report(
            stage,
            [pc.plan for pc in courses],
            cell,
            title=f"coafp — {job.name}",
            mandrel=planned.mandrel,
            placement=job.spec.mandrel.placement,
            courses=[pc.course for pc in courses],
            summary=summary,
            html_page=out.report,
            figures=out.figures,
            seed=job.spec.seed,
            results=planned.results,
            withheld=withheld,
        )
        report = Path("report.html") if rep.html else None
    return report, exports, withheld
