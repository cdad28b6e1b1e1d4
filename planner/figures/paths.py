"""Figures of fiber paths: courses on the mandrel (PNG and self-contained interactive HTML), coverage
maps and geodesic curvature along arclength. matplotlib / plotly are imported lazily, here only."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from trimesh import Trimesh

    from ..coverage import Coverage
    from ..mandrels.base import Mandrel
    from ..paths.course import Course

__all__ = ["courses_html", "plot_courses", "plot_coverage", "plot_curvature"]


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _equal_axes(ax: Any, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    try:
        ax.set_box_aspect((1, 1, 1))
    except AttributeError:  # pragma: no cover
        pass


def _draw_mesh(ax: Any, mesh: Trimesh, colors: Any = "0.85", alpha: float = 0.35) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    pc = Poly3DCollection(np.asarray(mesh.triangles), facecolors=colors, edgecolors="none", alpha=alpha,
                          rasterized=True)
    ax.add_collection3d(pc)


def plot_courses(mandrel: Mandrel, courses: Sequence[Course], path: str, *, title: str = "",
                 mesh: Trimesh | None = None,
                 views: Sequence[tuple[float, float]] = ((25, -60), (25, 120)), dpi: int = 110) -> str:
    """PNG of ``courses`` on the mandrel (mm axes), one panel per (elev, azim) view; returns ``path``."""
    plt = _mpl()
    mesh = mesh if mesh is not None else mandrel.to_mesh(0.008)
    fig = plt.figure(figsize=(5.5 * len(views), 5.2))
    cmap = plt.get_cmap("turbo")
    for k, (el, az) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        m = mesh.copy()
        m.apply_scale(1000.0)
        _draw_mesh(ax, m)
        for i, c in enumerate(courses):
            P = c.points * 1000.0 + 0.8 * c.normals  # slightly above the surface
            ax.plot(P[:, 0], P[:, 1], P[:, 2], lw=1.0, color=cmap(i / max(1, len(courses) - 1)))
        _equal_axes(ax, np.asarray(m.vertices))
        ax.view_init(el, az)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
    fig.suptitle(title or f"{len(courses)} courses")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def courses_html(mandrel: Mandrel, courses: Sequence[Course], path: str, *, title: str = "",
                 mesh: Trimesh | None = None,
                 counts: np.ndarray | None = None) -> str:
    """Self-contained interactive HTML (plotly.js embedded) of the mandrel and the courses (mm).

    With ``counts (F,)`` (from a coverage on ``mesh``), the mesh is coloured by band count.
    """
    import plotly.graph_objects as go

    mesh = mesh if mesh is not None else mandrel.to_mesh(0.006)
    V = np.asarray(mesh.vertices) * 1000.0
    F = np.asarray(mesh.faces)
    data = []
    if counts is not None and len(counts) == len(F):
        data.append(go.Mesh3d(x=V[:, 0], y=V[:, 1], z=V[:, 2], i=F[:, 0], j=F[:, 1], k=F[:, 2],
                              intensity=np.asarray(counts, float), intensitymode="cell", colorscale="Viridis",
                              colorbar={"title": "bands"}, opacity=1.0, name="coverage"))
    else:
        data.append(go.Mesh3d(x=V[:, 0], y=V[:, 1], z=V[:, 2], i=F[:, 0], j=F[:, 1], k=F[:, 2],
                              color="lightgrey", opacity=0.5, name="mandrel"))
    for c in courses:
        P = c.points * 1000.0 + 0.8 * c.normals
        data.append(go.Scatter3d(x=P[:, 0], y=P[:, 1], z=P[:, 2], mode="lines", line={"width": 4},
                                 name=c.name or "course",
                                 text=[f"s={s * 1000:.1f} mm, kg={k:.3g} 1/m, {r}" for s, k, r in
                                       zip(c.s, c.geodesic_curvature, c.regions)],
                                 hoverinfo="text+name"))
    fig = go.Figure(data=data)
    fig.update_layout(title=title, scene={"aspectmode": "data", "xaxis_title": "x [mm]",
                                          "yaxis_title": "y [mm]", "zaxis_title": "z [mm]"},
                      margin={"l": 0, "r": 0, "t": 40, "b": 0})
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.write_html(path, include_plotlyjs=True, full_html=True)
    return path


def plot_coverage(cov: Coverage, path: str, *, title: str = "",
                  views: Sequence[tuple[float, float]] = ((25, -60), (25, 120)), dpi: int = 110) -> str:
    """PNG map of (bands - target layers) per face: red below target (gap), green on target, blue above
    (overlap), grey where the region is not targeted."""
    plt = _mpl()
    from matplotlib.colors import BoundaryNorm, ListedColormap

    if cov.mesh is None:
        from kinematics.errors import InvalidInputError

        raise InvalidInputError("plot_coverage: cov has no mesh (build it with planner.coverage.coverage)")
    mesh = cov.mesh.copy()
    mesh.apply_scale(1000.0)
    diff = np.asarray(cov.counts) - np.asarray(cov.target)
    lo, hi = -3, 4
    colors = ["#67000d", "#cb181d", "#fc9272", "#41ab5d", "#9ecae1", "#4292c6", "#2171b5", "#08306b"]
    cmap = ListedColormap(colors)
    norm = BoundaryNorm(np.arange(lo - 0.5, hi + 1.5), cmap.N)
    col = cmap(norm(np.clip(diff, lo, hi)))
    col[np.asarray(cov.target) == 0] = (0.8, 0.8, 0.8, 1.0)
    fig = plt.figure(figsize=(5.5 * len(views) + 1, 5.2))
    for k, (el, az) in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1, projection="3d")
        _draw_mesh(ax, mesh, colors=col, alpha=1.0)
        _equal_axes(ax, np.asarray(mesh.vertices))
        ax.view_init(el, az)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=fig.axes, shrink=0.6, ticks=range(lo, hi + 1))
    cb.set_label("bands - target layers (< 0 gap, > 0 overlap)")
    fig.suptitle(title or f"coverage: gap {cov.gap_pct:.1f} %, overlap {cov.overlap_pct:.1f} %")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_curvature(courses: Sequence[Course], path: str, *, limit: float | None = None, title: str = "",
                   dpi: int = 110) -> str:
    """PNG of |kappa_g| [1/m] along the arclength [mm] of each course, with the steering limit."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    cmap = plt.get_cmap("turbo")
    for i, c in enumerate(courses):
        ax.plot(c.s * 1000.0, np.abs(c.geodesic_curvature), lw=0.8,
                color=cmap(i / max(1, len(courses) - 1)))
    if limit is not None:
        ax.axhline(limit, color="k", ls="--", lw=1.2, label=f"1/R_min = {limit:.3g} 1/m")
        ax.legend(loc="upper right")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_xlabel("arclength s [mm]")
    ax.set_ylabel("|geodesic curvature| [1/m]")
    ax.set_title(title or "geodesic curvature along the courses")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
