"""Figures of the online-correction experiments (thesis Fig. 7.13–7.16), matplotlib, no pyplot state.

Each function takes ``{policy name: SimResult}`` of one course and returns a Figure. Units: s, deg, mm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell
    from planner.simulate import SimResult

__all__ = ["fig_joint5", "fig_relative_error", "fig_trajectory"]

_STYLE: dict[str, dict[str, str | float]] = {
    "none": {"color": "tab:blue", "ls": "-", "label": "without correction"},
    "rule": {"color": "tab:red", "ls": ":", "lw": 1.8, "label": "rule-based offsets (§6.5)"},
    "qp": {"color": "tab:green", "ls": "--", "label": "QP offsets"},
}


def _style(name: str) -> dict[str, str | float]:
    return dict(_STYLE.get(name, {"label": name}))


def fig_joint5(results: Mapping[str, SimResult], limit_deg: float | None = None,
               zone_deg: float | None = None, title: str = "") -> Figure:
    """Fig. 7.13 / 7.15: (a) J5 of the serial robot, (b) the platform's Euler angle about Y (beta), (c) its
    other angles (alpha solid, gamma faint), (d) J4 and J6 (J6 faint); the plan's J5 dash-dotted, the limit or
    the wrist zone shaded, stops marked."""
    fig = Figure(figsize=(8.0, 9.5))
    ax = fig.subplots(4, 1, sharex=True)
    first = next(iter(results.values()))
    L0 = first.log
    ax[0].plot(L0.trimmed("t"), np.degrees(L0.trimmed("J_plan")[:, 4]), color="0.5", lw=0.8, ls="-.",
               label="plan (stationary platform)")
    for name, r in results.items():
        L = r.log
        t = L.trimmed("t")
        st = _style(name)
        ax[0].plot(t, np.degrees(L.trimmed("J")[:, 4]), **st)
        ax[1].plot(t, np.degrees(L.trimmed("pose")[:, 4]), **st)
        st2 = dict(st)
        st2.pop("label")
        ax[2].plot(t, np.degrees(L.trimmed("pose")[:, 3]), **st2)
        ax[2].plot(t, np.degrees(L.trimmed("pose")[:, 5]), alpha=0.5, **st2)
        ax[3].plot(t, np.degrees(L.trimmed("J")[:, 3]), **st2)
        ax[3].plot(t, np.degrees(L.trimmed("J")[:, 5]), alpha=0.5, **st2)
        if r.fault is not None:
            ax[0].plot([r.fault.t], [math.degrees(r.fault.value)], "x", color=st.get("color", "k"), ms=9)
    if limit_deg is not None:
        ax[0].axhspan(limit_deg, limit_deg + 5, color="tab:red", alpha=0.12, lw=0)
        ax[0].axhline(limit_deg, color="tab:red", lw=0.8)
    if zone_deg is not None:
        ax[0].axhspan(-zone_deg, zone_deg, color="tab:red", alpha=0.12, lw=0)
    ax[0].set_ylabel("J5 [deg]")
    ax[0].legend(fontsize=8, loc="best")
    ax[1].set_ylabel("platform β (about Y) [deg]")
    ax[2].set_ylabel("platform α, γ [deg]")
    ax[3].set_ylabel("J4, J6 [deg]")
    ax[3].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig_trajectory(results: Mapping[str, SimResult], cell: Cell, title: str = "") -> Figure:
    """Fig. 7.14 / 7.16: the serial robot's roller path in the world (x-y and x-z views) for each policy;
    the stops marked."""
    fig = Figure(figsize=(9.0, 4.2))
    ax = fig.subplots(1, 2)
    for name, r in results.items():
        L = r.log
        q = cell.robot.dh_from_controller(L.trimmed("J"))
        p = (cell.T_world_robot @ cell.T_robot_roller(q))[:, :3, 3] * 1e3
        st = _style(name)
        ax[0].plot(p[:, 0], p[:, 1], **st)
        st.pop("label")
        ax[1].plot(p[:, 0], p[:, 2], **st)
        if r.fault is not None:
            ax[0].plot(p[-1, 0], p[-1, 1], "x", color=st.get("color", "k"), ms=9)
            ax[1].plot(p[-1, 0], p[-1, 2], "x", color=st.get("color", "k"), ms=9)
    ax[0].set_xlabel("x [mm]")
    ax[0].set_ylabel("y [mm]")
    ax[1].set_xlabel("x [mm]")
    ax[1].set_ylabel("z [mm]")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
        a.set_aspect("equal", adjustable="datalim")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def fig_relative_error(results: Mapping[str, SimResult], title: str = "") -> Figure:
    """The relative pose error of the roller on the mandrel against the plan (Eq. 6-7's synchronisation
    error): position [mm] and rotation [deg] over time."""
    fig = Figure(figsize=(8.0, 4.8))
    ax = fig.subplots(2, 1, sharex=True)
    for name, r in results.items():
        L = r.log
        e = L.trimmed("rel_err")
        st = _style(name)
        ax[0].plot(L.trimmed("t"), np.linalg.norm(e[:, :3], axis=1) * 1e3, **st)
        st.pop("label")
        ax[1].plot(L.trimmed("t"), np.degrees(np.linalg.norm(e[:, 3:], axis=1)), **st)
    ax[0].set_ylabel("|position error| [mm]")
    ax[1].set_ylabel("|rotation error| [deg]")
    ax[1].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
