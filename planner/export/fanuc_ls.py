"""Fanuc TP program (``.LS`` text) of a plan's robot motion: joint-position points with the plan's times.

The robot's 8 ms trajectory is decimated to one point every ``point_period`` seconds (and the last sample);
points are in the controller's joint convention, degrees
(:meth:`kinematics.serial.SerialRobot.controller_from_dh`). The first point is reached by ``J P[1] 100% FINE``
(the approach, not part of the plan); every later point is a timed joint move ``J P[i] <d>msec CNT100``
(``FINE`` at the last point, where the plan ends at rest) whose duration ``d`` is the plan's interval
between the two points, in whole milliseconds rounded on the cumulative time
(``d_k = round(1000 (t_k − t_1)) − round(1000 (t_{k−1} − t_1))``), so the program's total time equals the
plan's duration within 0.5 ms and never drifts ahead of the platform's and spindle's timelines. A move whose
joint changes would need more than a joint's datasheet speed in its time is counted in
:attr:`LsProgram.clipped` (the controller would stretch it). Only the robot (motion group 1) is in the
program: the platform and the spindle have their own controllers (see the CSV export).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kinematics.errors import InvalidInputError

from ..plan import Plan
from ._atomic import atomic_write_text

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["LsProgram", "ls_program", "write_ls", "program_name", "with_remarks", "infeasible_remarks"]


@dataclass(frozen=True, eq=False)
class LsProgram:
    """A generated TP program.

    Attributes:
        name: the program name (``/PROG``).
        text: the ``.LS`` text.
        t: ``(P,)`` [s] plan times of the points.
        J_deg: ``(P, 6)`` [deg] controller joints of the points (as written, rounded to 0.001 deg).
        duration_ms: ``(P,)`` [ms] the timed move to each point (0 for the first point: its approach is
            ``100%``, outside the plan); ``duration_ms.sum()`` is the plan's duration to 0.5 ms.
        speed_pct: ``(P,)`` [%] speed of the fastest joint of the move to each point, of its datasheet speed
            (the first point: 100, its approach).
        clipped: number of moves that would need more than 100 % of a joint's speed in their time.
    """

    name: str
    text: str
    t: np.ndarray
    J_deg: np.ndarray
    duration_ms: np.ndarray
    speed_pct: np.ndarray
    clipped: int


def program_name(name: str) -> str:
    """A valid TP program name: upper-case letters, digits and ``_``, starting with a letter, at most 36
    chars."""
    s = re.sub(r"[^A-Z0-9_]", "_", name.upper())
    if not s or not s[0].isalpha():
        s = "P" + s
    return s[:36]


def _decimate(t: np.ndarray, period: float) -> np.ndarray:
    """Sample indices about every ``period`` seconds, always with the first and the last."""
    if len(t) == 1:
        return np.array([0])
    marks = np.arange(t[0], t[-1], period)
    idx = np.unique(np.searchsorted(t, marks - 1e-9))
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return idx


def ls_program(
    plan: Plan,
    cell: Cell,
    name: str = "COAFP",
    point_period: float = 0.1,
    uframe: int = 0,
    utool: int = 1,
    comment: str = "coafp plan",
) -> LsProgram:
    """Build the TP program of ``plan``'s robot motion (see the module doc for the format)."""
    if not point_period > 0:
        raise InvalidInputError(f"point_period must be > 0 [s], got {point_period!r}")
    if not (0 <= uframe <= 9 and 0 <= utool <= 10):
        raise InvalidInputError(f"uframe must be 0..9 and utool 0..10, got {uframe}, {utool}")
    prog = program_name(name)
    idx = _decimate(plan.t, point_period)
    t = plan.t[idx]
    J = np.round(np.rad2deg(cell.robot.controller_from_dh(plan.q[idx])), 3)
    vmax = np.rad2deg(cell.robot.limits.velocity)
    speed = np.full(len(idx), 100.0)
    dur = np.zeros(len(idx), dtype=np.int64)
    clipped = 0
    if len(idx) > 1:
        cum = np.round(1e3 * (t - t[0])).astype(np.int64)
        dur[1:] = np.maximum(np.diff(cum), 1)
        speed[1:] = 100.0 * np.max(np.abs(np.diff(J, axis=0)) / (1e-3 * dur[1:, None] * vmax), axis=1)
        clipped = int(np.sum(speed[1:] > 100.0 + 1e-9))
    now = datetime.now(UTC).strftime("%y-%m-%d  TIME %H:%M:%S")
    n = len(idx)
    mn = []
    for i in range(n):
        term = "FINE" if i in (0, n - 1) else "CNT100"
        motion = "100%" if i == 0 else f"{dur[i]}msec"
        mn.append(f"{i + 1:4d}:J P[{i + 1}] {motion} {term}    ;")
    pos = []
    for i in range(n):
        j = J[i]
        pos.append(
            f"P[{i + 1}]{{\n   GP1:\n\tUF : {uframe}, UT : {utool},\t\n"
            f"\tJ1= {j[0]:10.3f} deg,\tJ2= {j[1]:10.3f} deg,\tJ3= {j[2]:10.3f} deg,\n"
            f"\tJ4= {j[3]:10.3f} deg,\tJ5= {j[4]:10.3f} deg,\tJ6= {j[5]:10.3f} deg\n}};"
        )
    safe_comment = re.sub(r"[^A-Za-z0-9 _.\-]", "_", comment)[:16]
    head = [
        f"/PROG  {prog}",
        "/ATTR",
        "OWNER\t\t= MNEDITOR;",
        f'COMMENT\t\t= "{safe_comment}";',
        "PROG_SIZE\t= 0;",
        f"CREATE\t\t= DATE {now};",
        f"MODIFIED\t= DATE {now};",
        "FILE_NAME\t= ;",
        "VERSION\t\t= 0;",
        f"LINE_COUNT\t= {n};",
        "MEMORY_SIZE\t= 0;",
        "PROTECT\t\t= READ_WRITE;",
        "TCD:  STACK_SIZE\t= 0,",
        "      TASK_PRIORITY\t= 50,",
        "      TIME_SLICE\t= 0,",
        "      BUSY_LAMP_OFF\t= 0,",
        "      ABORT_REQUEST\t= 0,",
        "      PAUSE_REQUEST\t= 0;",
        "DEFAULT_GROUP\t= 1,*,*,*,*;",
        "CONTROL_CODE\t= 00000000 00000000;",
        "/MN",
    ]
    text = "\n".join(head + mn + ["/POS"] + pos + ["/END"]) + "\n"
    return LsProgram(prog, text, t, J, dur, speed, clipped)


def with_remarks(prog: LsProgram, remarks: list[str]) -> LsProgram:
    """``prog`` with ``! <remark>`` lines at the top of its ``/MN`` section (lines renumbered, ``LINE_COUNT``
    updated); each remark is cut to the TP's 32-character comment."""
    if not remarks:
        return prog
    lines = prog.text.split("\n")
    mn = lines.index("/MN")
    pos = lines.index("/POS")
    rem = [
        f"{i + 1:4d}:  ! {re.sub(r'[^A-Za-z0-9 _.,:=()<>%+-]', '_', r)[:32]} ;" for i, r in enumerate(remarks)
    ]
    k = len(rem)
    body = [re.sub(r"^(\s*)(\d+):", lambda m: f"{int(m.group(2)) + k:4d}:", ln) for ln in lines[mn + 1 : pos]]
    head = [re.sub(r"^LINE_COUNT\t= \d+;$", f"LINE_COUNT\t= {len(body) + k};", ln) for ln in lines[: mn + 1]]
    return dataclasses.replace(prog, text="\n".join(head + rem + body + lines[pos:]))


def infeasible_remarks(reason: str) -> list[str]:
    """The remark lines of a program written for an infeasible plan: a warning and ``reason`` in pieces."""
    words = ("INFEASIBLE PLAN - DO NOT RUN", "written on request (--export-infeasible)")
    parts = [reason[i : i + 32] for i in range(0, min(len(reason), 32 * 6), 32)]
    return list(words) + parts


def write_ls(
    plan: Plan,
    cell: Cell,
    path: str | Path,
    name: str | None = None,
    point_period: float = 0.1,
    uframe: int = 0,
    utool: int = 1,
    infeasible: str = "",
) -> LsProgram:
    """Write the TP program to ``path`` (atomically); the program name defaults to the file's stem.

    ``infeasible`` (why the plan is infeasible) puts remark lines saying so at the top of the program
    (:func:`infeasible_remarks`); callers write such a program only when asked to
    (:func:`planner.export.export_plan`)."""
    path = Path(path)
    prog = ls_program(
        plan,
        cell,
        name or path.stem,
        point_period,
        uframe,
        utool,
        comment=str(plan.meta.get("course", "coafp plan")),
    )
    if infeasible:
        prog = with_remarks(prog, infeasible_remarks(infeasible))
    atomic_write_text(path, prog.text)
    return prog
