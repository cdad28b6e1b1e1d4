"""Workspaces (thesis §4.2): the serial robot's polar workspace and reachability map, the platform's
constant-orientation workspace.

**Serial (Eq. 4-10).** The wrist centre ``P_w = centre + R_w [cos θ_w cos α_w, cos θ_w sin α_w, sin θ_w]``
with ``0 <= R_w <= R_max``, ``θ_min <= θ_w <= θ_max`` (elevation), ``α_min <= α_w <= α_max`` (azimuth),
centred on axis 1 at the height of axis 2. ``R_max = a1 + a2 + sqrt(a3² + d4²)`` is the exact reach of the
wrist centre from that point (arm stretched horizontally); the angle bounds come from the joint box. The
polar box is the thesis's coarse description; :func:`reachability_map` answers exactly (closed-form IK of
every branch and the controller box) for flange positions and a set of tool orientations.

**Platform (§4.2.1).** For a fixed orientation R, leg i can close its loop (Eq. 4-2) for some crank angle
iff the point ``T_i = c + R t_i`` is at distance L from some point of its crank circle, i.e. iff the
discriminant ``D_i = x_i² + z_i² - p_i²`` of the closed-form IK is >= 0: the *vertex space* of leg i is
a translate of ``{P : d_min(P) <= L <= d_max(P)}`` (distances to the circle), of volume
``2 π² r L²`` (Pappus; exact for r < L). The constant-orientation workspace is the intersection of the six
vertex spaces (Fig. 4.2 B); :func:`constant_orientation_workspace` samples it on a grid (optionally also
inside the actuator box on the working IK branch), reports its volume and boundary points (refined by
bisection on the grid edges where ``min_i D_i`` changes sign), and :func:`workspace_figure` draws it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics.errors import InvalidInputError
from kinematics.platform import Rss6Platform
from kinematics.serial import SerialRobot
from kinematics.transforms import as_array, matrix_from_euler_zyx

from .margin import Array

__all__ = [
    "PlatformWorkspace",
    "PolarWorkspace",
    "RadialBoundary",
    "ReachabilityMap",
    "constant_orientation_workspace",
    "leg_discriminants",
    "radial_boundary",
    "reachability_map",
    "tool_orientations",
    "vertex_space_volume",
    "workspace_figure",
]


# ---------------------------------------------------------------------------------------------- serial
@dataclass(frozen=True)
class PolarWorkspace:
    """Eq. 4-10 polar box of the wrist centre, in the robot base frame.

    Attributes:
        centre: ``(3,)`` [m] pole: on axis 1 at the height of axis 2.
        radius: ``(R_min, R_max)`` [m].
        elevation: ``(θ_min, θ_max)`` [rad] above the horizontal plane through the centre.
        azimuth: ``(α_min, α_max)`` [rad] about the base z axis.
    """

    centre: Array
    radius: tuple[float, float]
    elevation: tuple[float, float]
    azimuth: tuple[float, float]

    @classmethod
    def from_robot(cls, robot: SerialRobot, grid: int = 201) -> PolarWorkspace:
        """The polar box of ``robot``'s wrist centre: exact ``R_max``; the elevation bounds from a
        ``grid x grid`` scan of the (J2, J3) box (±π/2 where the wrist centre crosses axis 1 above/below the
        centre); the azimuth bounds are the J1 range, or the whole circle when the arm reaches over the top
        (wrist centre behind axis 1)."""
        from .singularity import singularity_factors

        p = robot.params
        centre = (p.T_base_0 @ np.array([0.0, 0.0, p.d[0], 1.0]))[:3]
        r_max = float(p.a[1] + p.a[2] + math.hypot(p.a[3], p.d[3]))
        box = robot.limits
        lo, hi = box.lower[1:3], box.upper[1:3]
        g = np.stack(
            np.meshgrid(np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid), indexing="ij"), -1
        )
        J = np.concatenate([np.zeros(g.shape[:-1] + (1,)), g, np.zeros(g.shape[:-1] + (3,))], -1)
        Q = robot.dh_from_controller(J)
        # wrist centre in DH frame 1 (closed form, see constraints.singularity): (rho, 0, h)
        rho = singularity_factors(robot, Q).shoulder
        t2, t3 = Q[..., 1] + p.theta_offset[1], Q[..., 2] + p.theta_offset[2]
        w = -math.sin(p.alpha[3]) * p.d[3]
        u = p.a[2] + p.a[3] * np.cos(t3) - w * np.sin(t3)
        v = p.a[3] * np.sin(t3) + w * np.cos(t3)
        h = math.sin(p.alpha[1]) * (np.sin(t2) * u + np.cos(t2) * v)
        el = np.arctan2(h, np.abs(rho))
        el_lo, el_hi = float(el.min()), float(el.max())
        behind = bool(np.any(rho < 0.0))
        if behind:  # crossing axis 1: straight above / below the pole
            cross = np.sign(rho[1:]) != np.sign(rho[:-1])
            h = 0.5 * (h[1:] + h[:-1])[cross]
            el_hi = 0.5 * math.pi if np.any(h > 0) else el_hi
            el_lo = -0.5 * math.pi if np.any(h < 0) else el_lo
            az = (-math.pi, math.pi)
        else:
            q1 = robot.dh_from_controller(np.c_[np.r_[box.lower[0], box.upper[0]], np.zeros((2, 5))])[:, 0]
            q1 = q1 + p.theta_offset[0]
            az = (float(min(q1)), float(max(q1)))
        return cls(centre, (0.0, r_max), (el_lo, el_hi), az)

    def cartesian(self, polar: ArrayLike) -> Array:
        """Eq. 4-10: ``(..., 3)`` points [m] of ``(R_w, θ_w, α_w)`` ``(..., 3)`` [m, rad, rad]."""
        P = as_array(polar, "polar", (3,))
        R, th, al = P[..., 0], P[..., 1], P[..., 2]
        return self.centre + np.stack(
            [R * np.cos(th) * np.cos(al), R * np.cos(th) * np.sin(al), R * np.sin(th)], -1
        )

    def polar(self, points: ArrayLike) -> Array:
        """``(R_w, θ_w, α_w)`` ``(..., 3)`` of points ``(..., 3)`` [m] in the robot base (inverse of
        Eq. 4-10)."""
        return _polar(as_array(points, "points", (3,)) - self.centre)

    def margins(self, points: ArrayLike) -> Array:
        """``(..., 6)`` signed margins ``R - R_min, R_max - R`` [m], ``θ - θ_min, θ_max - θ``,
        ``α - α_min, α_max - α`` [rad] of points ``(..., 3)`` (azimuth margins are +inf for the full
        circle)."""
        P = self.polar(points)
        out = np.stack(
            [
                P[..., 0] - self.radius[0],
                self.radius[1] - P[..., 0],
                P[..., 1] - self.elevation[0],
                self.elevation[1] - P[..., 1],
                P[..., 2] - self.azimuth[0],
                self.azimuth[1] - P[..., 2],
            ],
            -1,
        )
        if self.azimuth[1] - self.azimuth[0] >= 2 * math.pi - 1e-12:
            out[..., 4:] = np.inf
        return out

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """``(...)`` bool: inside the polar box."""
        return np.all(self.margins(points) >= 0.0, axis=-1)


def _polar(d: Array) -> Array:
    R = np.linalg.norm(d, axis=-1)
    th = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    return np.stack([R, th, np.arctan2(d[..., 1], d[..., 0])], axis=-1)


class ReachabilityMap(NamedTuple):
    """Which flange poses the serial robot reaches inside its joint box.

    Attributes:
        points: ``(N, 3)`` [m] flange positions in the robot base.
        orientations: ``(K, 3, 3)`` flange orientations tried at every point.
        reachable: ``(N, K)`` bool, some IK branch is valid and inside the controller box (shrunk by margin).
        fraction: ``(N,)`` share of the K orientations reachable.
    """

    points: Array
    orientations: Array
    reachable: NDArray[np.bool_]
    fraction: Array


def tool_orientations(k: int = 26, max_tilt: float = math.pi) -> Array:
    """``(k, 3, 3)`` rotations whose z axes are spread over the cap ``angle(z, -e_z) <= max_tilt`` [rad] (a
    Fibonacci lattice; ``max_tilt = π`` = the whole sphere); x axes horizontal where possible."""
    if not (isinstance(k, int) and k >= 1) or not 0 < max_tilt <= math.pi:
        raise InvalidInputError(f"tool_orientations: need k >= 1 and 0 < max_tilt <= pi, got {k}, {max_tilt}")
    i = np.arange(k) + 0.5
    cos_t = 1.0 - (1.0 - math.cos(max_tilt)) * i / k
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    st = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
    z = np.stack([st * np.cos(phi), st * np.sin(phi), -cos_t], -1)
    ref = np.where(np.abs(z[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    x = np.cross(ref, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def reachability_map(
    robot: SerialRobot, points: ArrayLike, orientations: ArrayLike | None = None, margin: float = 0.0
) -> ReachabilityMap:
    """Reachability of flange positions ``points (N, 3)`` [m] (robot base) at ``orientations (K, 3, 3)``
    (default :func:`tool_orientations`) with every joint inside its controller limits shrunk by ``margin``
    [rad]. A joint whose controller range is narrower than 2π is tested modulo 2π (the same pose)."""
    P = as_array(points, "points", (3,)).reshape(-1, 3)
    O = (
        tool_orientations()
        if orientations is None
        else as_array(orientations, "orientations", (3, 3)).reshape(-1, 3, 3)
    )
    if not (np.isfinite(margin) and margin >= 0.0):
        raise InvalidInputError(f"margin: must be a finite number >= 0 [rad], got {margin!r}")
    N, K = len(P), len(O)
    T = np.zeros((N, K, 4, 4))
    T[..., :3, :3] = O[None]
    T[..., :3, 3] = P[:, None]
    T[..., 3, 3] = 1.0
    Q, ok = robot.ik_all(T, check=False)  # (N, K, 8, 6), (N, K, 8)
    J = robot.controller_from_dh(Q)
    lo, hi = robot.limits.lower + margin, robot.limits.upper - margin
    width = hi - lo
    inside = np.where(width >= 2.0 * math.pi, True, np.mod(J - lo, 2.0 * math.pi) <= width)
    reach = np.any(ok & np.all(inside, axis=-1), axis=-1)
    return ReachabilityMap(P, O, reach, reach.mean(axis=1))


# ---------------------------------------------------------------------------------------------- platform
def leg_discriminants(
    platform: Rss6Platform, centres: ArrayLike, R: ArrayLike, legs: Sequence[int] = range(6)
) -> Array:
    """``D (..., k)`` [m²] of the closed-form IK (Eq. 3-8) of ``legs`` (0-based, default all six) for top
    origins ``centres (..., 3)`` [m] at one orientation ``R (3, 3)``; leg i closes for some crank angle iff
    ``D_i >= 0``."""
    P = platform.params
    idx = list(legs)
    c = np.asarray(centres, float)
    off = (P.T @ np.asarray(R, float).T - P.A)[idx]  # (k, 3): R t_i - A_i
    U, Wp, r2l2, tr = P.crank_dir[idx], P.crank_perp[idx], (P.r**2 - P.L**2)[idx], 2.0 * P.r[idx]
    out = np.empty(c.shape[:-1] + (len(idx),))
    for j in range(len(idx)):
        d = c + off[j]
        x = d[..., 0] * U[j, 0] + d[..., 1] * U[j, 1]
        z = d @ Wp[j]
        p = (np.einsum("...i,...i->...", d, d) + r2l2[j]) / tr[j]
        out[..., j] = x * x + z * z - p * p
    return out


class PlatformWorkspace(NamedTuple):
    """A constant-orientation workspace sampled on a grid.

    Attributes:
        axes: ``(x (nx,), y (ny,), z (nz,))`` [m] grid of the top origin in F_b.
        inside: ``(nx, ny, nz)`` bool.
        orientation: ``(3,)`` (alpha, beta, gamma) [rad] of the top.
        volume: [m³] inside voxels times the voxel volume.
        boundary: ``(B, 3)`` [m] points on the workspace boundary (grid-edge crossings, bisected).
        legs: the legs whose vertex spaces were intersected.
        actuator_box: whether ``|theta_i| <= theta_limit`` on the working branch was also required.
    """

    axes: tuple[Array, Array, Array]
    inside: NDArray[np.bool_]
    orientation: Array
    volume: float
    boundary: Array
    legs: tuple[int, ...]
    actuator_box: bool

    @property
    def spacing(self) -> Array:
        """``(3,)`` grid spacing [m]."""
        return np.array([a[1] - a[0] for a in self.axes])


def vertex_space_volume(platform: Rss6Platform, leg: int = 0) -> float:
    """Exact volume [m³] of leg ``leg``'s vertex space, ``2 π² r L²`` (needs r < L)."""
    P = platform.params
    r, L = float(P.r[leg]), float(P.L[leg])
    if not r < L:
        raise InvalidInputError(f"vertex_space_volume: needs crank r < rod L, got r={r}, L={L}")
    return 2.0 * math.pi**2 * r * L * L


def _membership(
    platform: Rss6Platform, centres: Array, R: Array, legs: Sequence[int], box: bool, orientation: Array
) -> Array:
    """Signed membership ``(...)``: >= 0 inside (min over legs of D_i, and of the box slack if ``box``)."""
    D = leg_discriminants(platform, centres, R, legs)
    f = D.min(axis=-1)
    if box:
        flat = centres.reshape(-1, 3)
        poses = np.concatenate([flat, np.broadcast_to(orientation, flat.shape)], axis=1)
        th = platform.ik_detail(poses).theta.reshape(centres.shape[:-1] + (6,))[..., list(legs)]
        slack = platform.params.theta_limit - np.abs(np.nan_to_num(th, nan=np.inf)).max(axis=-1)
        f = np.where(f >= 0.0, np.minimum(f, slack), f)  # slack in rad: only its sign matters
    return f


def constant_orientation_workspace(
    platform: Rss6Platform,
    orientation: ArrayLike = (0.0, 0.0, 0.0),
    *,
    spacing: float = 2e-3,
    bounds: ArrayLike | None = None,
    legs: Sequence[int] = range(6),
    actuator_box: bool = False,
    refine: int = 30,
) -> PlatformWorkspace:
    """Sample the constant-orientation workspace (intersection of the vertex spaces of ``legs``) on a grid.

    Args:
        platform: the 6-RSS platform.
        orientation: (alpha, beta, gamma) [rad] of the top (Eq. 5-3).
        spacing: grid step [m].
        bounds: ``(3, 2)`` [m] box of top origins; default: the intersection of the legs' bounding boxes
            ``A_i - R t_i ± (L + r)``, cut at the base plane (the set is mirror-symmetric about the plane of
            the crank axes; the half below it is the platform assembled upside down).
        legs: 0-based legs to intersect (all six = Fig. 4.2 B; one = Fig. 4.2 A).
        actuator_box: also require ``|theta_i| <= theta_limit`` on the working IK branch.
        refine: bisection steps for the boundary points on the grid edges (0: no boundary points).
    """
    o = as_array(orientation, "orientation", (3,))
    if o.shape != (3,):
        raise InvalidInputError(f"orientation: expected shape (3,), got {o.shape}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise InvalidInputError(f"spacing: must be > 0 [m], got {spacing!r}")
    legs = tuple(int(i) for i in legs)
    if not legs or any(i < 0 or i > 5 for i in legs):
        raise InvalidInputError(f"legs: 0-based leg indices in 0..5, got {legs}")
    P = platform.params
    R = matrix_from_euler_zyx(o[0], o[1], o[2])
    if bounds is None:
        Rt = P.T @ R.T
        reach = (P.L + P.r)[:, None]
        lo = np.max((P.A - Rt - reach)[list(legs)], axis=0)
        hi = np.min((P.A - Rt + reach)[list(legs)], axis=0)
        lo[2] = max(lo[2], float(np.max(P.A[:, 2] - Rt[:, 2])))
        B = np.stack([lo, hi], axis=1)
    else:
        B = as_array(bounds, "bounds", (2,))
        if B.shape != (3, 2) or np.any(B[:, 0] >= B[:, 1]):
            raise InvalidInputError(
                f"bounds: expected (3, 2) [[lo, hi] per axis] with lo < hi, got {B.tolist()}"
            )
    gx, gy, gz = (np.arange(B[k, 0] + 0.5 * spacing, B[k, 1], spacing) for k in range(3))
    axes = (gx, gy, gz)
    if any(len(a) < 2 for a in axes):
        raise InvalidInputError("spacing: larger than the bounds (fewer than 2 grid points on an axis)")
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    f = _membership(platform, G, R, legs, actuator_box, o)
    inside = f >= 0.0
    volume = float(inside.sum() * spacing**3)
    boundary = [np.zeros((0, 3))]
    for k in range(3 if refine > 0 else 0):
        sl0 = [slice(None)] * 3
        sl1 = [slice(None)] * 3
        sl0[k], sl1[k] = slice(0, -1), slice(1, None)
        cross = inside[tuple(sl0)] != inside[tuple(sl1)]
        a = G[tuple(sl0)][cross]
        b = G[tuple(sl1)][cross]
        fa = f[tuple(sl0)][cross]
        for _ in range(refine):  # bisection on each crossing edge
            m = 0.5 * (a + b)
            fm = _membership(platform, m, R, legs, actuator_box, o)
            same = (fm >= 0.0) == (fa >= 0.0)
            a = np.where(same[:, None], m, a)
            fa = np.where(same, fm, fa)
            b = np.where(same[:, None], b, m)
        boundary.append(0.5 * (a + b))
    return PlatformWorkspace(
        axes, inside, o, volume, np.concatenate(boundary, axis=0), legs, bool(actuator_box)
    )


class RadialBoundary(NamedTuple):
    """The workspace boundary as a surface ``centre + radius(θ, α) · direction(θ, α)`` (for a star-shaped
    set).

    Attributes:
        centre: ``(3,)`` [m] the pole (the centroid of the inside grid points).
        points: ``(n_polar, n_azimuth, 3)`` [m] boundary points.
        radius: ``(n_polar, n_azimuth)`` [m].
        star_shaped: every ray left the set exactly once on a fine scan (else ``points`` is the first exit).
    """

    centre: Array
    points: Array
    radius: Array
    star_shaped: bool


def radial_boundary(
    platform: Rss6Platform,
    ws: PlatformWorkspace,
    n_polar: int = 36,
    n_azimuth: int = 72,
    scan: int = 200,
    refine: int = 40,
) -> RadialBoundary:
    """The boundary of ``ws`` along rays from its centroid: a scan of ``scan`` steps out to the grid's corner
    distance (leaving the grid's bounds counts as leaving the set), then bisection to ``refine`` steps on
    the first exit."""
    if not ws.inside.any():
        raise InvalidInputError("radial_boundary: the workspace is empty")
    G = np.stack(np.meshgrid(*ws.axes, indexing="ij"), axis=-1)
    centre = G[ws.inside].mean(axis=0)
    R = matrix_from_euler_zyx(*ws.orientation)
    args = (R, ws.legs, ws.actuator_box, ws.orientation)
    if _membership(platform, centre, *args) < 0:
        raise InvalidInputError(
            "radial_boundary: the centroid is outside the workspace (not star-shaped about it)"
        )
    th = np.linspace(0.0, math.pi, n_polar)
    al = np.linspace(-math.pi, math.pi, n_azimuth)
    T, A = np.meshgrid(th, al, indexing="ij")
    u = np.stack([np.sin(T) * np.cos(A), np.sin(T) * np.sin(A), np.cos(T)], axis=-1)
    span = float(np.linalg.norm([a[-1] - a[0] for a in ws.axes]))
    s = np.linspace(0.0, span, scan + 1)[1:]
    lo = np.array([a[0] for a in ws.axes]) - 0.5 * ws.spacing
    hi = np.array([a[-1] for a in ws.axes]) + 0.5 * ws.spacing

    def is_in(X: Array) -> NDArray[np.bool_]:
        return (_membership(platform, X, *args) >= 0.0) & np.all((X >= lo) & (X <= hi), axis=-1)

    out = ~is_in(centre + s[:, None, None, None] * u)  # (scan, n_p, n_a)
    first = np.argmax(out, axis=0)
    exits = np.sum(out[1:] & ~out[:-1], axis=0) + out[0]
    star = bool(np.all(exits == 1) and np.all(np.any(out, axis=0)))
    r_lo = np.where(first > 0, s[np.maximum(first - 1, 0)], 0.0)
    r_hi = s[first]
    for _ in range(refine):
        mid = 0.5 * (r_lo + r_hi)
        inside = is_in(centre + mid[..., None] * u)
        r_lo, r_hi = np.where(inside, mid, r_lo), np.where(inside, r_hi, mid)
    rad = 0.5 * (r_lo + r_hi)
    return RadialBoundary(centre, centre + rad[..., None] * u, rad, star)


def workspace_figure(
    ws: PlatformWorkspace,
    path: str | Path = "results/workspace/platform_workspace.png",
    title: str | None = None,
    platform: Rss6Platform | None = None,
) -> Path:
    """Draw a constant-orientation workspace like Fig. 4.2 B (3D view of the boundary, horizontal and
    vertical sections through its centroid) and write it as PNG to ``path``; returns the path. With
    ``platform`` the 3D view is the :func:`radial_boundary` surface, else the boundary points."""
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)
    from matplotlib.figure import Figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x, y, z = ws.axes
    mm = 1e3
    fig = Figure(figsize=(13, 4.6))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    rb = radial_boundary(platform, ws) if platform is not None else None
    if rb is not None and rb.star_shaped:
        S = rb.points * mm
        ax.plot_surface(
            S[..., 0], S[..., 1], S[..., 2], cmap="viridis", linewidth=0.2, edgecolor="k", alpha=0.9
        )
    else:
        bp = ws.boundary * mm
        ax.scatter(bp[:, 0], bp[:, 1], bp[:, 2], s=0.3, c=bp[:, 2], cmap="viridis", alpha=0.5, linewidths=0)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.set_title("boundary")
    idx = np.argwhere(ws.inside)
    if len(idx):
        G = np.stack([x[idx[:, 0]], y[idx[:, 1]], z[idx[:, 2]]], axis=1) * mm
        ext = np.stack([G.min(axis=0) - 10.0, G.max(axis=0) + 10.0], axis=1)
        ax.set_box_aspect(tuple(ext[:, 1] - ext[:, 0]))
    else:
        ext = np.array([[x[0], x[-1]], [y[0], y[-1]], [z[0], z[-1]]]) * mm
    ci = np.round(idx.mean(axis=0)).astype(int) if len(idx) else np.array([len(x), len(y), len(z)]) // 2
    ax2 = fig.add_subplot(1, 3, 2)
    ax2.contourf(
        x * mm, y * mm, ws.inside[:, :, ci[2]].T.astype(float), levels=[0.5, 1.5], colors=["tab:blue"]
    )
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [mm]")
    ax2.set_ylabel("y [mm]")
    ax2.set_xlim(*ext[0])
    ax2.set_ylim(*ext[1])
    ax2.set_title(f"section z = {z[ci[2]] * mm:.1f} mm")
    ax3 = fig.add_subplot(1, 3, 3)
    ax3.contourf(
        x * mm, z * mm, ws.inside[:, ci[1], :].T.astype(float), levels=[0.5, 1.5], colors=["tab:green"]
    )
    ax3.set_aspect("equal")
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("z [mm]")
    ax3.set_xlim(*ext[0])
    ax3.set_ylim(*ext[2])
    ax3.set_title(f"section y = {y[ci[1]] * mm:.1f} mm")
    deg = np.degrees(ws.orientation)
    fig.suptitle(
        title
        or (
            f"Constant-orientation workspace (α, β, γ) = ({deg[0]:.1f}, {deg[1]:.1f}, {deg[2]:.1f})°, "
            f"legs {', '.join(str(i + 1) for i in ws.legs)}"
            f"{', actuator box' if ws.actuator_box else ''}: volume {ws.volume * 1e6:.0f} cm³"
        )
    )
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    return path
