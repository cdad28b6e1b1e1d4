"""Kinematic calibration of the 6-RSS platform (thesis §5.4) and beyond.

Two parts:

1. **The thesis's tables** (Tables 5-1 .. 5-5): the raw lengths measured with the C-Track, transcribed in
   ``data/calibration_tables.toml``, and the averages the thesis takes as the model parameters
   (:func:`load_thesis_tables`, :func:`thesis_averages_mm`).
2. **Per-leg identification** by nonlinear least squares (:func:`identify`): from platform poses
   ``T_base_top (K, 4, 4)`` measured (photogrammetry) at commanded crank angles ``theta (K, 6)``, find per
   leg the base joint ``A_i``, the top joint ``t_i`` (in F_t^P), the crank radius ``r_i``, the rod length
   ``L_i``, the crank zero offset and (optionally) the crank-plane azimuth, minimising the loop-closure
   residuals (implicit, "inverse" calibration; the legs decouple)::

       e_ki = | c_k + R_k t_i - B_i(theta_ki) | - L_i,
       B_i(theta) = A_i + r_i (cos(theta + off_i) u_i + sin(theta + off_i) z),
       u_i = (cos psi_i, sin psi_i, 0)

   with an analytic Jacobian and an identifiability report (rank, conditioning, near-null directions and
   the parameters they mix, predicted standard deviations).

Units: SI inside; the thesis's tables are mm. Angle parameters are compared "at the crank" (times the
nominal crank radius) when an RMS in mm over all parameters is wanted.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import OptimizeResult, least_squares

from .errors import ConvergenceError, InvalidInputError
from .platform import PlatformParams, Rss6Platform, require_vertical_cranks
from .tracking import PhotogrammetrySensor, default_targets
from .transforms import T_from_pose, as_array, check_transform, inv_T, pose_error

Array = NDArray[np.float64]

__all__ = [
    "DEFAULT_GROUPS",
    "GROUPS",
    "TABLES_TOML",
    "CalibrationResult",
    "Identifiability",
    "JointCentrePrior",
    "ParameterLayout",
    "ThesisParameter",
    "ThesisTable",
    "identifiability",
    "identify",
    "load_thesis_tables",
    "loop_jacobian",
    "loop_residuals",
    "measure_joint_centres",
    "parameter_errors",
    "perturb_params",
    "platform_pose_errors",
    "sample_poses",
    "select_poses",
    "simulate_measured_poses",
    "thesis_averages_mm",
]

TABLES_TOML = Path(__file__).with_name("data") / "calibration_tables.toml"

GROUPS = ("A", "T", "r", "L", "offset", "azimuth")
"""Parameter groups of the per-leg identification (A, T: 3 coordinates each; the rest 1 per leg)."""
DEFAULT_GROUPS = ("A", "T", "r", "L", "offset")
"""The groups identified by default (the crank-plane azimuth stays nominal)."""
_Z = np.array([0.0, 0.0, 1.0])
_ANGLE_GROUPS = ("offset", "azimuth")


# ----------------------------------------------------------------------------------------------------------
# the thesis's tables
# ----------------------------------------------------------------------------------------------------------


class ThesisParameter(NamedTuple):
    """One model parameter of the thesis and the measured lengths it averages."""

    name: str
    """Symbol (L, r, a, c, b, d, Lz)."""
    members: tuple[str, ...]
    """Labels of the averaged lengths."""
    values_mm: Array
    """``(n,)`` the measured lengths [mm]."""
    average_mm: float
    """Average recomputed from ``values_mm`` [mm]."""
    stated_average_mm: float
    """Average as printed in the thesis [mm] (rounded to 1 µm)."""


class ThesisTable(NamedTuple):
    """A calibration table of the thesis (§5.4)."""

    number: str
    caption: str
    labels: tuple[str, ...]
    values_mm: Array
    """``(n,)`` [mm], one per label."""
    parameters: dict[str, ThesisParameter]


def load_thesis_tables(path: str | Path = TABLES_TOML) -> dict[str, ThesisTable]:
    """Tables 5-1 .. 5-5 keyed by number (``"5-1"`` ...), averages recomputed from the raw lengths."""
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    out: dict[str, ThesisTable] = {}
    for key, tab in data.items():
        labels = tuple(tab["labels"])
        vals = np.asarray(tab["values_mm"], dtype=float)
        if vals.shape != (len(labels),):
            raise InvalidInputError(f"{path}: [{key}] has {len(labels)} labels but {vals.size} values")
        params: dict[str, ThesisParameter] = {}
        for name, p in tab["parameters"].items():
            idx = [labels.index(m) for m in p["members"]]
            v = vals[idx]
            params[name] = ThesisParameter(
                name, tuple(p["members"]), v, float(v.mean()), float(p["average_mm"])
            )
        out[str(tab["number"])] = ThesisTable(str(tab["number"]), tab["caption"], labels, vals, params)
    return out


def thesis_averages_mm(tables: dict[str, ThesisTable] | None = None) -> dict[str, float]:
    """The thesis's calibrated parameters ``{L, r, a, c, b, d, Lz}`` [mm], recomputed from the raw tables."""
    tables = load_thesis_tables() if tables is None else tables
    out: dict[str, float] = {}
    for tab in tables.values():
        for name, p in tab.parameters.items():
            out[name] = p.average_mm
    return out


# ----------------------------------------------------------------------------------------------------------
# parameter vector
# ----------------------------------------------------------------------------------------------------------


class ParameterLayout:
    """Which per-leg parameters are identified, and how they map to/from a vector ``x``.

    ``names`` are like ``"A3.x"``, ``"T1.z"``, ``"r2"``, ``"L6"``, ``"offset4"``, ``"azimuth5"`` (legs
    1-based). Lengths are in [m], angles in [rad] (the azimuth is absolute, ``atan2(u_y, u_x)``).
    """

    def __init__(
        self, groups: Sequence[str] = DEFAULT_GROUPS, legs: Sequence[int] = (1, 2, 3, 4, 5, 6)
    ) -> None:
        groups = tuple(groups)
        for g in groups:
            if g not in GROUPS:
                raise InvalidInputError(f"groups: unknown group {g!r}; valid: {GROUPS}")
        if len(set(groups)) != len(groups) or not groups:
            raise InvalidInputError(f"groups: need distinct groups, got {groups}")
        legs = tuple(int(i) for i in legs)
        if not legs or any(not 1 <= i <= 6 for i in legs) or len(set(legs)) != len(legs):
            raise InvalidInputError(f"legs: need distinct leg numbers in 1..6, got {legs}")
        self.groups = groups
        self.legs = legs
        names: list[str] = []
        entries: list[tuple[str, int, int]] = []  # (group, leg index 0-based, component)
        for i in legs:
            for g in GROUPS:
                if g not in groups:
                    continue
                if g in ("A", "T"):
                    for k, ax in enumerate("xyz"):
                        names.append(f"{g}{i}.{ax}")
                        entries.append((g, i - 1, k))
                else:
                    names.append(f"{g}{i}")
                    entries.append((g, i - 1, 0))
        self.names = tuple(names)
        self._entries = entries
        self.is_angle = np.array([e[0] in _ANGLE_GROUPS for e in entries])

    @property
    def size(self) -> int:
        return len(self.names)

    def pack(self, params: PlatformParams) -> Array:
        """``x (n,)`` of ``params`` [m, rad]."""
        az = np.arctan2(params.crank_dir[:, 1], params.crank_dir[:, 0])
        src = {"r": params.r, "L": params.L, "offset": params.theta_offset, "azimuth": az}
        x = np.empty(self.size)
        for j, (g, i, k) in enumerate(self._entries):
            if g == "A":
                x[j] = params.A[i, k]
            elif g == "T":
                x[j] = params.T[i, k]
            else:
                x[j] = src[g][i]
        return x

    def unpack(self, x: ArrayLike, template: PlatformParams) -> PlatformParams:
        """A copy of ``template`` with the identified entries set from ``x (n,)``."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.size,):
            raise InvalidInputError(f"x: expected shape ({self.size},), got {x.shape}")
        A, T = template.A.copy(), template.T.copy()
        r, L, off = template.r.copy(), template.L.copy(), template.theta_offset.copy()
        u = template.crank_dir.copy()
        for j, (g, i, k) in enumerate(self._entries):
            if g == "A":
                A[i, k] = x[j]
            elif g == "T":
                T[i, k] = x[j]
            elif g == "r":
                r[i] = x[j]
            elif g == "L":
                L[i] = x[j]
            elif g == "offset":
                off[i] = x[j]
            else:
                u[i] = (math.cos(x[j]), math.sin(x[j]), 0.0)
        return dataclasses.replace(template, A=A, T=T, r=r, L=L, theta_offset=off, crank_dir=u)

    def scale(self, params: PlatformParams) -> Array:
        """``(n,)`` length per unit of each parameter [m]: 1 for lengths, the crank radius for angles."""
        return np.array([params.r[i] if g in _ANGLE_GROUPS else 1.0 for g, i, _ in self._entries])


# ----------------------------------------------------------------------------------------------------------
# residuals and Jacobian
# ----------------------------------------------------------------------------------------------------------


def _check_data(theta: ArrayLike, T_base_top: ArrayLike) -> tuple[Array, Array]:
    th = as_array(theta, "theta", (6,))
    T = check_transform(T_base_top, "T_base_top", tol=1e-6)
    if th.ndim != 2 or T.ndim != 3 or T.shape[0] != th.shape[0]:
        raise InvalidInputError(
            f"theta (K, 6) and T_base_top (K, 4, 4) must match, got {th.shape}, {T.shape}"
        )
    return th, T


def _legs(params: PlatformParams, T: Array, theta: Array) -> tuple[Array, ...]:
    require_vertical_cranks(params, "calibration")
    Rt = np.einsum("kab,ib->kia", T[:, :3, :3], params.T)  # (K, 6, 3)
    X = Rt + T[:, None, :3, 3]
    phi = theta + params.theta_offset
    c, s = np.cos(phi), np.sin(phi)
    u = params.crank_dir
    B = params.A + (params.r * c)[..., None] * u
    B[..., 2] += params.r * s
    e = X - B
    n = np.linalg.norm(e, axis=-1)
    return e, n, c, s, T[:, :3, :3]


def loop_residuals(params: PlatformParams, theta: ArrayLike, T_base_top: ArrayLike) -> Array:
    """``(K, 6)`` loop residuals ``|T_i^b - B_i| - L_i`` [m] of poses ``(K, 4, 4)`` at ``theta (K, 6)``."""
    th, T = _check_data(theta, T_base_top)
    _, n, *_ = _legs(params, T, th)
    return n - params.L


def loop_jacobian(layout: ParameterLayout, params: PlatformParams, theta: ArrayLike,
                  T_base_top: ArrayLike) -> tuple[Array, Array]:
    """The stacked loop residuals ``(6K,)`` [m] of poses ``(K, 4, 4)`` at ``theta (K, 6)`` and their
    Jacobian ``(6K, layout.size)`` in ``layout``'s parameters (what :func:`identify` and
    :func:`identifiability` use)."""
    th, T = _check_data(theta, T_base_top)
    return _jacobian(layout, params, T, th)


def _jacobian(layout: ParameterLayout, params: PlatformParams, T: Array, theta: Array) -> tuple[Array, Array]:
    e, n, c, s, R = _legs(params, T, theta)
    g = e / n[..., None]  # unit rod directions (K, 6, 3)
    K = T.shape[0]
    J = np.zeros((K, 6, layout.size))
    u = params.crank_dir
    zu = np.stack([-u[:, 1], u[:, 0], np.zeros(6)], axis=1)  # z x u
    for j, (grp, i, k) in enumerate(layout._entries):
        gi = g[:, i]
        if grp == "A":
            J[:, i, j] = -gi[:, k]
        elif grp == "T":
            J[:, i, j] = np.einsum("ka,ka->k", gi, R[:, :, k])
        elif grp == "r":
            J[:, i, j] = -(c[:, i] * (gi @ u[i]) + s[:, i] * gi[:, 2])
        elif grp == "L":
            J[:, i, j] = -1.0
        elif grp == "offset":
            J[:, i, j] = -params.r[i] * (-s[:, i] * (gi @ u[i]) + c[:, i] * gi[:, 2])
        else:
            J[:, i, j] = -params.r[i] * c[:, i] * (gi @ zu[i])
    return (n - params.L).reshape(-1), J.reshape(K * 6, layout.size)


# ----------------------------------------------------------------------------------------------------------
# identification
# ----------------------------------------------------------------------------------------------------------


class Identifiability(NamedTuple):
    """What the data can tell apart (from the Jacobian at the solution, angles scaled to the crank)."""

    n_params: int
    rank: int
    """Numerical rank (singular values above ``1e-9`` of the largest)."""
    condition: float
    """Largest / smallest singular value of the scaled Jacobian."""
    singular_values: Array
    """``(n,)`` descending [m/m]."""
    std: Array
    """``(n,)`` predicted standard deviation of each parameter [m or rad] from the residual RMS."""
    weak: tuple[tuple[float, tuple[tuple[str, float], ...]], ...]
    """Near-null directions ``(sv / sv_max, ((name, component), ...))`` below ``weak_ratio``
    (not separable)."""
    weakest: tuple[tuple[float, tuple[tuple[str, float], ...]], ...]
    """The ``n_weakest`` least-determined directions, whatever their size (what is hardest to separate)."""
    correlated: tuple[tuple[str, str, float], ...]
    """Parameter pairs with |correlation| above 0.95 (hard to separate)."""


class CalibrationResult(NamedTuple):
    """Outcome of :func:`identify`."""

    params: PlatformParams
    """Identified geometry."""
    layout: ParameterLayout
    x0: Array
    """``(n,)`` starting parameters (nominal) [m, rad]."""
    x: Array
    """``(n,)`` identified parameters [m, rad]."""
    rms_before: float
    """RMS loop residual with the nominal parameters [m]."""
    rms_after: float
    """RMS loop residual with the identified parameters [m]."""
    nfev: int
    identifiability: Identifiability


def identifiability(
    J: ArrayLike,
    layout: ParameterLayout,
    scale: ArrayLike,
    sigma: float,
    weak_ratio: float = 1e-3,
    blocks: Sequence[ArrayLike] | None = None,
    n_weakest: int = 3,
) -> Identifiability:
    """Identifiability report of a residual Jacobian ``J (m, n)`` [m per unit], column scales ``scale (n,)``.

    ``sigma`` [m] is the residual noise level used for the predicted standard deviations. ``blocks``
    (column index arrays) declares a block-diagonal ``J`` (e.g. one block per leg): each block is analysed on
    the rows where it is non-zero, which is exact and much cheaper than one SVD of the whole matrix.
    """
    J = np.asarray(J, dtype=float)
    sc = np.asarray(scale, dtype=float)
    Js = J / sc  # per length-equivalent unit
    n = Js.shape[1]
    col_blocks = [np.arange(n)] if blocks is None else [np.asarray(c, dtype=int) for c in blocks]
    svals: list[Array] = []
    vecs: list[Array] = []
    cov_s = np.zeros((n, n))
    parts = []
    for cols in col_blocks:
        rows = np.flatnonzero(np.any(Js[:, cols] != 0.0, axis=1))
        _, s, Vt = np.linalg.svd(Js[np.ix_(rows, cols)], full_matrices=False)
        if s.size < cols.size:
            s = np.r_[s, np.zeros(cols.size - s.size)]
            Vt = np.linalg.svd(Js[np.ix_(rows, cols)])[2]
        parts.append((cols, s, Vt))
    smax = max(float(p[1].max()) for p in parts)
    tol = smax * 1e-9
    for cols, s, Vt in parts:
        s_inv = np.where(s > tol, 1.0 / np.maximum(s, 1e-300), 0.0)
        cov_s[np.ix_(cols, cols)] = (Vt.T * s_inv**2) @ Vt  # (J_s^T J_s)^+
        for k in range(s.size):
            v = np.zeros(n)
            v[cols] = Vt[k]
            svals.append(s[k : k + 1])
            vecs.append(v)
    s_all = np.concatenate(svals)
    order = np.argsort(-s_all)
    s_all = s_all[order]
    V = np.array(vecs)[order]
    rank = int(np.sum(s_all > tol))
    cond = float(s_all[0] / s_all[-1]) if s_all[-1] > 0 else math.inf
    std = sigma * np.sqrt(np.diag(cov_s)) / sc

    def direction(k: int) -> tuple[float, tuple[tuple[str, float], ...]]:
        v = V[k]
        idx = np.argsort(-np.abs(v))
        return float(s_all[k] / s_all[0]), tuple(
            (layout.names[j], float(v[j])) for j in idx if abs(v[j]) > 0.2
        )

    weak = [direction(int(k)) for k in np.flatnonzero(s_all < weak_ratio * s_all[0])]
    weakest = [direction(k) for k in range(len(s_all) - 1, max(len(s_all) - 1 - n_weakest, -1), -1)]
    d = np.sqrt(np.maximum(np.diag(cov_s), 1e-300))
    corr = cov_s / np.outer(d, d)
    pairs = []
    for a, b in zip(*np.triu_indices(n, 1)):
        if abs(corr[a, b]) > 0.95:
            pairs.append((layout.names[a], layout.names[b], float(corr[a, b])))
    return Identifiability(layout.size, rank, cond, s_all, std, tuple(weak), tuple(weakest), tuple(pairs))


class JointCentrePrior(NamedTuple):
    """Direct measurements of the joint centres (thesis §5.4: circle fits of motor sweeps, sphere fits of
    probe points), fused with the pose data as independent Gaussian observations."""

    A: Array
    """``(6, 3)`` base revolute-joint centres in F_b [m]."""
    T: Array
    """``(6, 3)`` top spherical-joint centres in F_t^P [m]."""
    std: float
    """Standard deviation of each coordinate [m]."""



def _least_squares(
    fun: Callable[[Array], Array], x0: Array, jac: Callable[[Array], Array], scale: Array
) -> OptimizeResult:
    """The one least-squares setting of the calibration (trust-region reflective, tight tolerances)."""
    return least_squares(fun, x0, jac=jac, x_scale=scale, method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                         max_nfev=200)

def identify(
    nominal: PlatformParams,
    theta: ArrayLike,
    T_base_top: ArrayLike,
    *,
    groups: Sequence[str] = DEFAULT_GROUPS,
    legs: Sequence[int] = (1, 2, 3, 4, 5, 6),
    prior: JointCentrePrior | None = None,
) -> CalibrationResult:
    """Per-leg geometry from measured poses ``T_base_top (K, 4, 4)`` [m] at commanded ``theta (K, 6)`` [rad].

    Starts from ``nominal`` and solves the loop-closure least squares with ``scipy.optimize.least_squares``
    (trust region, analytic Jacobian), leg by leg (the residuals of a leg depend on its own parameters
    only). Parameters not in ``groups``/``legs`` stay at their nominal values.
    With a ``prior`` (direct joint-centre measurements), the residuals are whitened — loop residuals by
    their RMS from a first pose-only solve, prior residuals by ``prior.std`` — and solved jointly; this
    pins the directions the poses alone barely see (joint centres moved along the rod together with the
    rod length). The identifiability report is that of the pose data alone; ``std`` is the fused one.

    Raises :class:`InvalidInputError` on bad data (shapes, NaN, fewer poses than parameters per leg, a bad
    prior) and :class:`ConvergenceError` if the solver fails.
    """
    th, T = _check_data(theta, T_base_top)
    layout = ParameterLayout(groups, legs)
    per_leg = layout.size // len(layout.legs)
    if th.shape[0] < per_leg:
        raise InvalidInputError(
            f"theta: {th.shape[0]} poses for {per_leg} parameters per leg; need more poses"
        )
    if prior is not None:
        pa = as_array(prior.A, "prior.A", (6, 3))
        pt = as_array(prior.T, "prior.T", (6, 3))
        if pa.shape != (6, 3) or pt.shape != (6, 3):
            raise InvalidInputError(f"prior: A and T must be (6, 3), got {pa.shape}, {pt.shape}")
        if not (prior.std > 0 and math.isfinite(prior.std)):
            raise InvalidInputError(f"prior.std: must be a positive length [m], got {prior.std}")
    x0 = layout.pack(nominal)
    sc = layout.scale(nominal)
    x = x0.copy()
    std = np.empty(layout.size)
    nfev = 0
    # Each leg's loop residuals depend on that leg's parameters only: solve the legs one by one.
    for leg in layout.legs:
        sub = ParameterLayout(groups, (leg,))
        cols = np.array([layout.names.index(nm) for nm in sub.names])
        i = leg - 1

        def fun(xl: Array, sub: ParameterLayout = sub, i: int = i) -> Array:
            return _jacobian(sub, sub.unpack(xl, nominal), T, th)[0].reshape(-1, 6)[:, i]

        def jac(xl: Array, sub: ParameterLayout = sub, i: int = i) -> Array:
            return _jacobian(sub, sub.unpack(xl, nominal), T, th)[1].reshape(-1, 6, sub.size)[:, i]

        sol = _least_squares(fun, x0[cols], jac, sc[cols])
        if not sol.success:
            raise ConvergenceError(f"identify: least squares failed for leg {leg} ({sol.message})", sol)
        nfev += int(sol.nfev)
        xl = sol.x
        dof = max(sol.fun.size - sub.size, 1)
        sigma = max(float(np.sqrt(np.sum(sol.fun**2) / dof)), 1e-12)
        Jw = sol.jac / sigma
        if prior is not None:
            sel = np.array([g in ("A", "T") for g, _, _ in sub._entries])
            target = np.array([(pa if g == "A" else pt)[i, k] for g, _, k in sub._entries if g in ("A", "T")])
            P = np.eye(sub.size)[sel] / prior.std

            def fun_p(
                xl: Array,
                fun: Callable[[Array], Array] = fun,
                sigma: float = sigma,
                sel: NDArray[np.bool_] = sel,
                target: Array = target,
            ) -> Array:
                return np.concatenate([fun(xl) / sigma, (xl[sel] - target) / prior.std])

            def jac_p(
                xl: Array, jac: Callable[[Array], Array] = jac, sigma: float = sigma, P: Array = P
            ) -> Array:
                return np.vstack([jac(xl) / sigma, P])

            solp = _least_squares(fun_p, xl, jac_p, sc[cols])
            if not solp.success:
                raise ConvergenceError(
                    f"identify: fused least squares failed for leg {leg} ({solp.message})", solp
                )
            nfev += int(solp.nfev)
            xl = solp.x
            Jw = solp.jac
        std[cols] = np.sqrt(np.diag(np.linalg.pinv(Jw.T @ Jw)))
        x[cols] = xl
    params = layout.unpack(x, nominal)
    legs_rows = np.array(layout.legs) - 1
    r0, J1 = _jacobian(layout, nominal, T, th)
    r1, J1 = _jacobian(layout, params, T, th)
    keep = np.isin(np.tile(np.arange(6), th.shape[0]), legs_rows)
    r0, r1, J1 = r0[keep], r1[keep], J1[keep]
    sigma_all = max(float(np.sqrt(np.sum(r1**2) / max(r1.size - layout.size, 1))), 1e-12)
    blocks = [
        np.array([layout.names.index(nm) for nm in ParameterLayout(groups, (leg,)).names])
        for leg in layout.legs
    ]
    ident = identifiability(J1, layout, sc, sigma_all, blocks=blocks)
    if prior is not None:
        ident = ident._replace(std=std)
    return CalibrationResult(
        params, layout, x0, x, float(np.sqrt(np.mean(r0**2))), float(np.sqrt(np.mean(r1**2))), nfev, ident
    )


def select_poses(
    platform: Rss6Platform, candidates: ArrayLike, n: int, *, groups: Sequence[str] = DEFAULT_GROUPS
) -> Array:
    """Indices ``(n,)`` of a D-optimal subset of candidate poses ``(M, 6)`` for :func:`identify`.

    Greedy: each step adds the pose that most increases ``sum_legs log det(J_i^T J_i)`` of the per-leg loop
    Jacobians at the nominal geometry (angles scaled to the crank), by rank-one updates.
    """
    cand = as_array(candidates, "candidates", (6,))
    if cand.ndim != 2 or not (1 <= n <= cand.shape[0]):
        raise InvalidInputError(f"n: need 1 <= n <= {cand.shape[0] if cand.ndim == 2 else 0}, got {n}")
    layout = ParameterLayout(groups)
    per = layout.size // 6
    th = platform.ik(cand)
    _, J = _jacobian(layout, platform.params, T_from_pose(cand), th)
    J = (J / layout.scale(platform.params)).reshape(cand.shape[0], 6, layout.size)
    Jl = np.stack([J[:, i, i * per : (i + 1) * per] for i in range(6)], axis=1)  # (M, 6, per)
    Minv = np.repeat((np.eye(per) / 1e-10)[None], 6, axis=0)
    chosen: list[int] = []
    taken = np.zeros(cand.shape[0], dtype=bool)
    for _ in range(n):
        g = np.einsum("nli,lij,nlj->nl", Jl, Minv, Jl)
        gain = np.where(taken, -np.inf, np.sum(np.log1p(g), axis=1))
        c = int(np.argmax(gain))
        chosen.append(c)
        taken[c] = True
        for leg in range(6):
            j = Jl[c, leg]
            mj = Minv[leg] @ j
            Minv[leg] -= np.outer(mj, mj) / (1.0 + j @ mj)
    return np.array(chosen)


def measure_joint_centres(
    truth: PlatformParams,
    *,
    noise_std: float,
    seed: int | None = None,
    sweep: tuple[float, float] = (-0.9, 0.9),
    n_sweep: int = 7,
    n_probe: int = 8,
    ball_radius: float = 6.35e-3,
) -> JointCentrePrior:
    """Simulated §5.4 direct measurements of the joint centres of ``truth``.

    A_i: a target on crank i (at the crank end) recorded at ``n_sweep`` angles over ``sweep`` [rad],
    circle fit (:func:`kinematics.fitting.fit_circle`). T_i: ``n_probe`` probe touches on the upper
    hemisphere of a ball of
    ``ball_radius`` [m], sphere fit (:func:`kinematics.fitting.fit_sphere`). Every point carries ``noise_std``
    per axis [m]. The returned ``std`` is the per-coordinate RMS of the centre error predicted by a small
    Monte Carlo on the same geometry.
    """
    from .fitting import fit_circle, fit_sphere

    rng = np.random.default_rng(seed)
    th = np.linspace(sweep[0], sweep[1], n_sweep)

    def one(P: PlatformParams, rng: np.random.Generator) -> tuple[Array, Array]:
        A = np.empty((6, 3))
        T = np.empty((6, 3))
        for i in range(6):
            phi = th + P.theta_offset[i]
            pts = P.A[i] + P.r[i] * (np.cos(phi)[:, None] * P.crank_dir[i] + np.sin(phi)[:, None] * _Z)
            A[i] = fit_circle(pts + noise_std * rng.standard_normal(pts.shape)).centre
            d = rng.standard_normal((n_probe, 3))
            d[:, 2] = np.abs(d[:, 2]) + 0.3
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            q = P.T[i] + ball_radius * d
            T[i] = fit_sphere(q + noise_std * rng.standard_normal(q.shape)).centre
        return A, T

    A, T = one(truth, rng)
    mc = np.random.default_rng(None if seed is None else seed + 1)
    errs = [
        np.concatenate([(a - truth.A).ravel(), (t - truth.T).ravel()])
        for a, t in (one(truth, mc) for _ in range(20))
    ]
    std = float(np.sqrt(np.mean(np.square(errs))))
    return JointCentrePrior(A, T, std)


# ----------------------------------------------------------------------------------------------------------
# simulation helpers (truth, measurements, errors)
# ----------------------------------------------------------------------------------------------------------


def perturb_params(
    params: PlatformParams,
    rng: np.random.Generator,
    *,
    length: float = 2e-3,
    angle: float = math.radians(1.0),
    groups: Sequence[str] = DEFAULT_GROUPS,
) -> PlatformParams:
    """A copy with every parameter of ``groups`` moved uniformly within ``±length`` [m] / ``±angle`` [rad]."""
    layout = ParameterLayout(groups)
    x = layout.pack(params)
    d = rng.uniform(-1.0, 1.0, x.size) * np.where(layout.is_angle, angle, length)
    return layout.unpack(x + d, params)


def parameter_errors(est: PlatformParams, truth: PlatformParams, layout: ParameterLayout) -> Array:
    """``(n,)`` estimate minus truth of every parameter of ``layout``, as length at the crank [m]."""
    d = layout.pack(est) - layout.pack(truth)
    d = np.where(layout.is_angle, np.mod(d + np.pi, 2 * np.pi) - np.pi, d)  # angles wrapped to (-pi, pi]
    return d * layout.scale(truth)


def sample_poses(
    platform: Rss6Platform,
    n: int,
    rng: np.random.Generator,
    *,
    span: tuple[float, float] = (15e-3, math.radians(4.0)),
    margin: float = 0.1,
    also: Sequence[Rss6Platform] = (),
) -> Array:
    """``(n, 6)`` random poses around ``platform``'s home pose within ``±span`` (translation [m], angles)
    whose cranks stay reachable and ``margin`` [rad] inside the actuator range, for ``platform`` and every
    platform in ``also`` (e.g. the true and the identified geometry)."""
    home = platform.home_pose
    out: list[Array] = []
    lim = np.r_[[span[0]] * 3, [span[1]] * 3]
    for _ in range(200):
        cand = home + rng.uniform(-1.0, 1.0, (4 * n, 6)) * lim
        ok = np.ones(len(cand), dtype=bool)
        for p in (platform, *also):
            det = p.ik_detail(cand)
            ok &= np.all(det.reachable, axis=1) & p.in_actuator_range(
                np.nan_to_num(det.theta, nan=9.0), margin
            )
        out.extend(cand[ok])
        if len(out) >= n:
            return np.array(out[:n])
    raise InvalidInputError(
        f"sample_poses: could not find {n} poses inside the actuator range with span {span}"
    )


def platform_pose_errors(model: PlatformParams, truth: PlatformParams, poses: ArrayLike) -> Array:
    """``(K, 6)`` pose errors ``[dp; dtheta]`` [m, rad] when ``poses (K, 6)`` are commanded by ``model``'s IK
    and the real platform (``truth``) moves to its forward kinematics of those crank angles."""
    poses = as_array(poses, "poses", (6,))
    theta = Rss6Platform(model).ik(poses)
    reached = Rss6Platform(truth).fk(theta, guess=poses)
    return pose_error(T_from_pose(poses), T_from_pose(reached))


def simulate_measured_poses(
    T_base_top: ArrayLike,
    *,
    noise_std: float,
    seed: int | None = None,
    T_sensor_base: ArrayLike | None = None,
    base_targets: ArrayLike | None = None,
    top_targets: ArrayLike | None = None,
) -> Array:
    """Photogrammetric measurements ``(K, 4, 4)`` of ``T_base_top (K, 4, 4)`` in dynamic referencing (§5.3.1).

    The sensor sees the referential targets on the base (motors) and the targets on the upper platform, each
    with ``noise_std`` per axis [m]; the measured pose is ``inv(T_sensor_base_meas) @ T_sensor_top_meas``.
    """
    T = check_transform(T_base_top, "T_base_top")
    Tsb = (
        T_from_pose([0.3, -1.2, 1.0, 0.4, 0.5, -0.2])
        if T_sensor_base is None
        else check_transform(T_sensor_base, "T_sensor_base")
    )
    bt = default_targets(8, radius=0.16, height=0.05) if base_targets is None else base_targets
    tt = default_targets(8, radius=0.18, height=0.02) if top_targets is None else top_targets
    ss = np.random.SeedSequence(seed).spawn(2)
    sb = PhotogrammetrySensor(bt, noise_std=noise_std, seed=int(ss[0].generate_state(1)[0]))
    st = PhotogrammetrySensor(tt, noise_std=noise_std, seed=int(ss[1].generate_state(1)[0]))
    out = np.empty_like(T)
    for k in range(T.shape[0]):
        mb = sb.capture(0.0, Tsb)
        mt = st.capture(0.0, Tsb @ T[k])
        if mb is None or mt is None:  # cannot happen: no dropouts, all targets visible
            raise RuntimeError("simulate_measured_poses: a frame was lost")
        out[k] = inv_T(mb.T) @ mt.T
    return out
