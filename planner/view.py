"""An interactive 3D view of the cell along its plans: one self-contained HTML file (plotly, no network).

The scene is in the world frame, in millimetres: the robot's links (its DH frames 1…6 and the flange, then
the roller), the 6-RSS platform (base hexagon through the crank pivots A_i, cranks A_i→B_i, rods B_i→T_i,
top hexagon through T_i), the spindle (top centre to the mandrel frame), the mandrel mesh, every plan's
course (the planned roller path, carried by the mandrel) and the roller. It is animated along the plans
(one after the other) with a time slider and play/pause buttons; every frame updates the same traces.

:func:`cell_figure` builds the :class:`plotly.graph_objects.Figure`; :func:`view_div` the ``<div>`` for the
report (plotly.js inlined); :func:`write_view` a whole page; :func:`figure_dict` the figure as a plain
dictionary (what the two writers render, unvalidated for speed). The page records what it drew on its
``<body>`` (``data-coafp-traces``, ``data-coafp-frames``) once plotly has rendered.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .export._atomic import atomic_write_text
from .plan import Plan

if TYPE_CHECKING:  # pragma: no cover
    import plotly.graph_objects as go

    from kinematics.cell import Cell

    from .mandrels import Mandrel

__all__ = [
    "cell_figure",
    "figure_dict",
    "view_div",
    "write_view",
    "scene_geometry",
    "TRACE_NAMES",
    "DEFAULT_FRAMES",
]

#: frames of the animation over all plans (at most; fewer when the plans have fewer samples)
DEFAULT_FRAMES = 40
#: the fixed traces, in order; one course trace per plan follows them
TRACE_NAMES = ("robot", "platform base", "cranks", "rods", "platform top", "spindle", "mandrel", "roller")
_MM = 1e3


def _apply(T: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``(..., 4, 4)`` poses applied to points ``(..., K, 3)`` (or one point set for every pose)."""
    return np.einsum("...ij,...kj->...ki", T[..., :3, :3], P) + T[..., None, :3, 3]


def _segments(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Segments A_i→B_i ``(6, 3)`` as one polyline with NaN breaks ``(18, 3)``."""
    gap = np.full_like(A, np.nan)
    return np.stack([A, B, gap], axis=1).reshape(-1, 3)


def _loop(P: np.ndarray) -> np.ndarray:
    return np.vstack([P, P[:1]])


def scene_geometry(plan: Plan, cell: Cell, k: int) -> dict[str, np.ndarray]:
    """The moving parts at sample ``k`` of ``plan``, world frame [m]: ``robot (8, 3)`` (base, DH frames 1…6,
    flange… roller: 9 points), ``base``/``top (7, 3)`` closed hexagons, ``cranks``/``rods`` segment
    polylines, ``spindle (2, 3)``, ``roller (1, 3)`` and ``T_world_mandrel (4, 4)``."""
    q, pose, phi, theta = plan.q[k], plan.pose[k], plan.phi[k], plan.theta[k]
    Tr = cell.T_world_robot
    F = Tr @ cell.robot.frames(q)
    roller = Tr @ cell.T_robot_roller(q)
    robot = np.vstack([Tr[:3, 3], F[:, :3, 3], roller[:3, 3]])
    jp = cell.platform.joint_points(pose, theta)
    Tp = cell.T_world_platform
    A, B, Tt = (_apply(Tp, x) for x in (jp.A, jp.B, jp.T))
    Tm = cell.T_world_mandrel(pose, phi)
    top_centre = (Tp @ cell.platform.T_base_top(pose))[:3, 3]
    return {
        "robot": robot,
        "base": _loop(A),
        "top": _loop(Tt),
        "cranks": _segments(A, B),
        "rods": _segments(B, Tt),
        "spindle": np.vstack([top_centre, Tm[:3, 3]]),
        "roller": roller[None, :3, 3],
        "T_world_mandrel": Tm,
    }


def _mm(P: np.ndarray) -> np.ndarray:
    """[m] -> [mm], rounded to 0.1 mm (what a view needs; keeps the page small)."""
    return np.round(np.asarray(P) * _MM, 1)


def _line(P: np.ndarray, name: str, color: str, width: float = 6, mode: str = "lines") -> dict[str, Any]:
    P = _mm(P)
    return dict(
        type="scatter3d",
        x=P[:, 0],
        y=P[:, 1],
        z=P[:, 2],
        mode=mode,
        name=name,
        line=dict(color=color, width=width),
        marker=dict(size=3, color=color),
        hoverinfo="name",
    )


def _mandrel_mesh(
    mandrel: Mandrel, placement: Sequence[float] | None, resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` in the mandrel (chuck) frame [m] and faces ``(F, 3)`` of the mandrel's mesh."""
    from kinematics.transforms import T_from_pose

    mesh = mandrel.to_mesh(resolution)
    V = np.asarray(mesh.vertices, dtype=float)
    if placement is not None and np.any(np.asarray(placement) != 0):
        V = _apply(T_from_pose(np.asarray(placement, dtype=float)), V)
    return V, np.asarray(mesh.faces)


def cell_figure(
    plans: Sequence[Plan],
    cell: Cell,
    *,
    mandrel: Mandrel | None = None,
    placement: Sequence[float] | None = None,
    frames: int = DEFAULT_FRAMES,
    mesh_resolution: float = 0.02,
    title: str = "coafp cell",
) -> go.Figure:
    """The animated 3D view of ``plans`` (played one after the other) on ``cell``; ``mandrel`` (a
    :class:`planner.mandrels.Mandrel` posed by ``placement`` in the mandrel frame, x, y, z [m], α, β, γ [rad])
    adds its mesh (edges about ``mesh_resolution`` [m]). Traces: :data:`TRACE_NAMES`, then one course per
    plan; ``frames`` animation frames at most (one per sample when the plans have fewer)."""
    import plotly.graph_objects as go

    return go.Figure(
        figure_dict(
            plans,
            cell,
            mandrel=mandrel,
            placement=placement,
            frames=frames,
            mesh_resolution=mesh_resolution,
            title=title,
        )
    )


def figure_dict(
    plans: Sequence[Plan],
    cell: Cell,
    *,
    mandrel: Mandrel | None = None,
    placement: Sequence[float] | None = None,
    frames: int = DEFAULT_FRAMES,
    mesh_resolution: float = 0.02,
    title: str = "coafp cell",
) -> dict[str, Any]:
    """:func:`cell_figure` as the plain plotly figure dictionary (``data``, ``layout``, ``frames``), built
    without plotly's validation (several times faster; what the HTML writers use)."""
    if not plans:
        from kinematics.errors import InvalidInputError

        raise InvalidInputError("cell_figure: no plans")
    counts = np.array([p.n for p in plans])
    total = int(counts.sum())
    picks = np.unique(np.linspace(0, total - 1, max(2, min(frames, total))).round().astype(int))
    offsets = np.r_[0, np.cumsum(counts)[:-1]]
    plan_of = np.searchsorted(offsets, picks, side="right") - 1
    where = [(int(i), int(g - offsets[i])) for i, g in zip(plan_of, picks)]
    V: np.ndarray | None = None
    Fc: np.ndarray | None = None
    if mandrel is not None:
        V, Fc = _mandrel_mesh(mandrel, placement, mesh_resolution)
    # each course's roller path in the mandrel frame (what the mandrel carries), decimated
    paths = [p.T_mandrel_roller[:: max(1, p.n // 200), :3, 3] for p in plans]
    colours = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]

    def traces(i: int, k: int, first: bool = False) -> list[dict[str, Any]]:
        g = scene_geometry(plans[i], cell, k)
        Tm = g["T_world_mandrel"]
        out = [
            _line(g["robot"], "robot", "#f2b01e", 9, "lines+markers"),
            _line(g["base"], "platform base", "#555555", 5),
            _line(g["cranks"], "cranks", "#1f3a93", 7),
            _line(g["rods"], "rods", "#7f7f7f", 3),
            _line(g["top"], "platform top", "#333333", 5),
            _line(g["spindle"], "spindle", "#000000", 8),
        ]
        if V is not None and Fc is not None:
            W = _mm(_apply(Tm, V))
            mesh: dict[str, Any] = dict(type="mesh3d", x=W[:, 0], y=W[:, 1], z=W[:, 2], name="mandrel")
            if first:  # the faces and the style once; the frames move the vertices only
                mesh.update(
                    i=Fc[:, 0],
                    j=Fc[:, 1],
                    k=Fc[:, 2],
                    color="#9ecae1",
                    opacity=0.55,
                    flatshading=True,
                    showlegend=True,
                    hoverinfo="name",
                )
            out.append(mesh)
        else:
            out.append(_line(Tm[None, :3, 3], "mandrel", "#9ecae1", 4, "markers"))
        r = _mm(g["roller"])
        out.append(
            dict(
                type="scatter3d",
                x=r[:, 0],
                y=r[:, 1],
                z=r[:, 2],
                mode="markers",
                name="roller",
                marker=dict(size=7, color="#ff0000", symbol="diamond"),
                hoverinfo="name",
            )
        )
        for c, P in enumerate(paths):
            W = _mm(_apply(Tm, P))
            out.append(
                dict(
                    type="scatter3d",
                    x=W[:, 0],
                    y=W[:, 1],
                    z=W[:, 2],
                    mode="lines",
                    name=f"course {plans[c].meta.get('course', c)}",
                    line=dict(color=colours[c % len(colours)], width=6 if c == i else 3),
                )
            )
        return out

    names = [str(p.meta.get("course", n)) for n, p in enumerate(plans)]
    frame_list = [dict(data=traces(i, k), name=f"f{n}") for n, (i, k) in enumerate(where)]
    steps = [
        dict(
            method="animate",
            label=f"{names[i]} {plans[i].t[k]:.2f} s",
            args=[
                [f"f{n}"],
                dict(mode="immediate", frame=dict(duration=0, redraw=True), transition=dict(duration=0)),
            ],
        )
        for n, (i, k) in enumerate(where)
    ]
    layout = dict(
        title=dict(text=title),
        height=720,
        margin=dict(l=0, r=0, t=40, b=0),
        showlegend=True,
        uirevision="cell",
        scene=dict(aspectmode="data", **{f"{a}axis": dict(title=dict(text=f"{a} [mm]")) for a in "xyz"}),
        updatemenus=[
            dict(
                type="buttons",
                showactive=False,
                x=0.02,
                y=0.02,
                xanchor="left",
                yanchor="bottom",
                buttons=[
                    dict(
                        label="play",
                        method="animate",
                        args=[
                            None,
                            dict(
                                frame=dict(duration=80, redraw=True),
                                fromcurrent=True,
                                transition=dict(duration=0),
                            ),
                        ],
                    ),
                    dict(
                        label="pause",
                        method="animate",
                        args=[[None], dict(mode="immediate", frame=dict(duration=0, redraw=False))],
                    ),
                ],
            )
        ],
        sliders=[
            dict(
                active=0,
                x=0.12,
                len=0.86,
                y=0.0,
                currentvalue=dict(prefix="course, time: "),
                steps=steps,
                font=dict(size=9),
            )
        ],
    )
    return dict(data=traces(*where[0], first=True), layout=layout, frames=frame_list)


_POST = (
    "var gd = document.getElementById('{plot_id}');"
    "document.body.setAttribute('data-coafp-traces', String(gd.data.length));"
    "document.body.setAttribute('data-coafp-frames', String((gd._transitionData && "
    "gd._transitionData._frames) ? gd._transitionData._frames.length : 0));"
)


def view_div(
    plans: Sequence[Plan],
    cell: Cell,
    *,
    mandrel: Mandrel | None = None,
    placement: Sequence[float] | None = None,
    frames: int = DEFAULT_FRAMES,
    include_plotlyjs: bool = True,
) -> str:
    """The view as an HTML ``<div>`` with plotly.js inlined (no network): for a section of ``report.html``."""
    import plotly.io as pio

    fig = figure_dict(plans, cell, mandrel=mandrel, placement=placement, frames=frames)
    return pio.to_html(
        fig,
        full_html=False,
        include_plotlyjs=include_plotlyjs,
        auto_play=False,
        post_script=_POST,
        config={"displaylogo": False, "responsive": True},
        validate=False,
    )


def write_view(
    path: str | Path,
    plans: Sequence[Plan],
    cell: Cell,
    *,
    mandrel: Mandrel | None = None,
    placement: Sequence[float] | None = None,
    frames: int = DEFAULT_FRAMES,
    title: str = "coafp cell",
) -> Path:
    """Write the view as one self-contained HTML page (plotly.js inlined) to ``path`` (atomically)."""
    import plotly.io as pio

    fig = figure_dict(plans, cell, mandrel=mandrel, placement=placement, frames=frames, title=title)
    text = pio.to_html(
        fig,
        full_html=True,
        include_plotlyjs=True,
        auto_play=False,
        post_script=_POST,
        config={"displaylogo": False, "responsive": True},
        validate=False,
    )
    return atomic_write_text(path, text)
