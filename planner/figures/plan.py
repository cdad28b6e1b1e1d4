"""Figures of a job's plans (matplotlib, no pyplot state): courses on the mandrel, joint trajectories with the
limits shaded, margins along the course, platform offsets, coverage map.

Every function takes the plans of one job in lay-up order (their time axes are concatenated, course after
course) and returns a :class:`matplotlib.figure.Figure`. Units on the axes: mm, deg, s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from kinematics.cell import Cell

    from ..plan import Plan
    from ..report import Coverage, PlanMargins

__all__ = ["fig_courses", "fig_joints", "fig_margins", "fig_platform", "fig_coverage", "timeline"]

_LIMIT = dict(color="tab:red", alpha=0.15, lw=0)
_COLORS = [
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
]


def timeline(plans: Sequence[Plan]) -> list[np.ndarray]:
    """Each plan's time axis [s] shifted so the plans follow one another."""
    out, t0 = [], 0.0
    for p in plans:
        out.append(p.t - p.t[0] + t0)
        t0 = out[-1][-1] + p.dt
    return out


def _boundaries(ax: Axes, ts: list[np.ndarray]) -> None:
    for t in ts[1:]:
        ax.axvline(t[0], color="0.6", lw=0.6, ls=":")


def fig_courses(plans: Sequence[Plan], surface: np.ndarray | None = None, title: str = "") -> Figure:
    """The roller paths (press points) on the mandrel, mandrel frame [mm]; ``surface (K, 3)`` [m] points
    drawn grey."""
    fig = Figure(figsize=(7.0, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    pts = [p.T_mandrel_roller[:, :3, 3] * 1e3 for p in plans]
    if surface is not None and len(surface):
        s = np.asarray(surface) * 1e3
        ax.scatter(s[:, 0], s[:, 1], s[:, 2], s=1, c="0.75", alpha=0.35, depthshade=False, rasterized=True)
    for k, (p, x) in enumerate(zip(plans, pts)):
        c = _COLORS[k % len(_COLORS)]
        ax.plot(x[:, 0], x[:, 1], x[:, 2], color=c, lw=2, label=str(p.meta.get("course", f"course {k}")))
        ax.scatter(*x[0], color=c, marker="o", s=18)
        # lay-up direction arrow at the start
        d = p.T_mandrel_roller[0, :3, 0] * 20.0
        ax.quiver(*x[0], *d, color=c, lw=1)
    allp = np.vstack(pts + ([np.asarray(surface) * 1e3] if surface is not None and len(surface) else []))
    mid, half = allp.mean(axis=0), max(np.ptp(allp, axis=0).max() / 2, 1.0)
    ax.set(
        xlim=(mid[0] - half, mid[0] + half),
        ylim=(mid[1] - half, mid[1] + half),
        zlim=(mid[2] - half, mid[2] + half),
        xlabel="x [mm]",
        ylabel="y [mm]",
        zlabel="z [mm]",
    )
    ax.set_box_aspect((1, 1, 1))
    if len(plans) <= 12:
        ax.legend(loc="upper left", fontsize=7)
    ax.set_title(title or "Courses on the mandrel (mandrel frame)")
    return fig


def fig_joints(plans: Sequence[Plan], cell: Cell, title: str = "") -> Figure:
    """Robot joints (controller convention, deg) with their limits shaded, the platform cranks with the
    ±0.9948 rad actuator range shaded, and the spindle angle, against time [s]."""
    fig = Figure(figsize=(12.0, 6.5), layout="constrained")
    axes = fig.subplots(2, 4, sharex=True)
    ts = timeline(plans)
    J = [np.rad2deg(cell.robot.controller_from_dh(p.q)) for p in plans]
    lo, hi = np.rad2deg(cell.robot.limits.lower), np.rad2deg(cell.robot.limits.upper)
    for j in range(6):
        ax = axes.flat[j]
        lo_j, hi_j = lo[j], hi[j]
        vals = np.concatenate([x[:, j] for x in J])
        span = max(np.ptp(vals), 1.0)
        ymin, ymax = min(vals.min() - 0.3 * span, lo_j - 5), max(vals.max() + 0.3 * span, hi_j + 5)
        ymin, ymax = max(ymin, vals.min() - 3 * span - 5), min(ymax, vals.max() + 3 * span + 5)
        for t, x in zip(ts, J):
            ax.plot(t, x[:, j], color="tab:blue", lw=1.2)
        ax.axhspan(min(ymin, lo_j), lo_j, **_LIMIT)
        ax.axhspan(hi_j, max(ymax, hi_j), **_LIMIT)
        if j == 4:
            ax.axhspan(-3.5, 3.5, color="tab:orange", alpha=0.2, lw=0, label="wrist zone")
            ax.legend(fontsize=7, loc="best")
        ax.set_ylim(ymin, ymax)
        ax.set_title(f"J{j + 1} [deg]  (limits {lo_j:g} … {hi_j:g})", fontsize=9)
        _boundaries(ax, ts)
    ax = axes.flat[6]
    lim = np.rad2deg(cell.platform.params.theta_limit)
    for t, p in zip(ts, plans):
        for k in range(6):
            ax.plot(
                t,
                np.rad2deg(p.theta[:, k]),
                color=_COLORS[k],
                lw=1,
                label=f"crank {k + 1}" if t is ts[0] else None,
            )
    th = np.concatenate([np.rad2deg(p.theta).ravel() for p in plans])
    top = max(lim * 1.15, np.abs(th).max() * 1.1)
    ax.axhspan(lim, top, **_LIMIT)
    ax.axhspan(-top, -lim, **_LIMIT)
    ax.set_ylim(-top, top)
    ax.set_title(f"platform cranks [deg]  (±{lim:.1f})", fontsize=9)
    ax.legend(fontsize=6, ncol=2, loc="lower left")
    _boundaries(ax, ts)
    ax = axes.flat[7]
    for t, p in zip(ts, plans):
        ax.plot(t, np.rad2deg(p.phi), color="tab:green", lw=1.2)
    ax.set_title("spindle φ [deg]", fontsize=9)
    _boundaries(ax, ts)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title or "Joint trajectories (red: beyond the limits)")
    return fig


def fig_margins(plans: Sequence[Plan], margins: Sequence[PlanMargins], title: str = "") -> Figure:
    """Safety margins along the lay-up (course after course, against cumulative arclength [mm])."""
    fig = Figure(figsize=(10.0, 6.0), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    s0, ss = 0.0, []
    for p in plans:
        ss.append((p.s - p.s[0]) * 1e3 + s0)
        s0 = ss[-1][-1]
    panels = [
        ("joint_limit_deg", "closest joint limit [deg]"),
        ("wrist_deg", "|J5| − wrist stop 3.5° [deg]"),
        ("crank_deg", "crank range left [deg]"),
        ("speed_pct", "robot joint speed [% of max]"),
    ]
    for ax, (key, label) in zip(axes.flat, panels):
        for s, m in zip(ss, margins):
            v = getattr(m, key)
            ax.plot(s, v, color="tab:blue", lw=1.2)
        if key == "speed_pct":
            ax.axhline(100.0, color="tab:red", lw=1)
        else:
            ax.axhline(0.0, color="tab:red", lw=1)
            lo = min(float(np.min(getattr(m, key))) for m in margins)
            if lo < 0:
                ax.axhspan(lo * 1.1 - 1, 0, **_LIMIT)
        ax.set_title(label, fontsize=9)
        for s in ss[1:]:
            ax.axvline(s[0], color="0.6", lw=0.6, ls=":")
    for ax in axes[1]:
        ax.set_xlabel("lay-up arclength [mm]")
    fig.suptitle(title or "Margins along the courses (positive = safe)")
    return fig


def fig_platform(plans: Sequence[Plan], cell: Cell, title: str = "") -> Figure:
    """The platform's offset from its home pose: x, y, z [mm] and α, β, γ [deg] against time [s]."""
    fig = Figure(figsize=(10.0, 4.5), layout="constrained")
    a1, a2 = fig.subplots(1, 2, sharex=True)
    ts = timeline(plans)
    home = cell.pose_home
    for t, p in zip(ts, plans):
        d = p.pose - home
        first = t is ts[0]
        for k, n in enumerate("xyz"):
            a1.plot(t, d[:, k] * 1e3, color=_COLORS[k], label=n if first else None)
        for k, n in enumerate("αβγ"):
            a2.plot(t, np.rad2deg(d[:, 3 + k]), color=_COLORS[k], label=n if first else None)
    a1.set(title="position offset [mm]", xlabel="t [s]")
    a2.set(title="orientation offset [deg]", xlabel="t [s]")
    for ax in (a1, a2):
        ax.legend(fontsize=8)
        _boundaries(ax, ts)
    fig.suptitle(title or "Platform offsets from home")
    return fig


def fig_coverage(coverage: Coverage, title: str = "") -> Figure:
    """Coverage map: mesh faces (centroids) coloured by how many courses cover them (0 = gap inside the ply
    region, 2+ = overlap), in a cylindrical projection (azimuth about the mandrel z axis vs. height) and in
    3D."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    fig = Figure(figsize=(12.0, 5.0), layout="constrained")
    ax = fig.add_subplot(1, 2, 1)
    p = coverage.points * 1e3
    cnt = np.minimum(coverage.count, 3)
    cmap = ListedColormap(["0.85", "tab:red", "tab:green", "tab:orange", "tab:purple"])
    norm = BoundaryNorm([-1.5, -0.5, 0.5, 1.5, 2.5, 3.5], cmap.N)
    code = np.where(coverage.in_region, cnt, -1)
    az = np.rad2deg(np.arctan2(p[:, 1], p[:, 0]))
    sc = ax.scatter(az, p[:, 2], c=code, cmap=cmap, norm=norm, s=2, rasterized=True)
    ax.set(xlabel="azimuth about the mandrel z axis [deg]", ylabel="z [mm]", xlim=(-180, 180))
    cb = fig.colorbar(sc, ax=ax, ticks=[-1, 0, 1, 2, 3])
    cb.ax.set_yticklabels(["outside", "gap", "1", "2", "3+"])
    ax.set_title(
        f"covered {100 * coverage.covered_fraction:.1f} % of the ply region, "
        f"overlap {100 * coverage.overlap_fraction:.1f} %",
        fontsize=9,
    )
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.scatter(
        p[:, 0], p[:, 1], p[:, 2], c=code, cmap=cmap, norm=norm, s=1, depthshade=False, rasterized=True
    )
    mid, half = p.mean(axis=0), max(np.ptp(p, axis=0).max() / 2, 1.0)
    ax3.set(
        xlim=(mid[0] - half, mid[0] + half),
        ylim=(mid[1] - half, mid[1] + half),
        zlim=(mid[2] - half, mid[2] + half),
        xlabel="x [mm]",
        ylabel="y [mm]",
        zlabel="z [mm]",
    )
    ax3.set_box_aspect((1, 1, 1))
    fig.suptitle(title or f"Coverage map (course width {coverage.width * 1e3:.1f} mm)")
    return fig
