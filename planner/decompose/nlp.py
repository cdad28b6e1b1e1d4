r"""Optimal decomposition over the 13 cell joints: one CasADi NLP over all waypoints, solved by IPOPT.

Decision variables, per waypoint i (columns of ``X``, 13 x N): 6 serial DH joints q, the platform pose
(x, y, z, α, β, γ), the spindle angle φ.

.. math::

    \min_X \; \sum_i \|W_1 (x_{i+1} - x_i)\|^2 + \|W_2 (x_{i+1} - 2 x_i + x_{i-1})\|^2
             + \|W_p (p_i - p_{home})\|^2 + w_l \|(J_i - J_{mid}) / J_{half}\|^2

    \text{s.t.}\quad T_{mandrel,roller}(x_i) = T^{task}_i \quad (\text{position and rotation residuals}),
    \quad J_{lo} + m_J \le M q_i + c \le J_{hi} - m_J,
    \quad |\theta(p_i)| \le \theta_{max} - m_\theta,\; \sqrt{D(p_i)}/L \ge t_{min},
    \quad s_w \theta_{5,i} \ge \Delta_5,\quad s_e f_{elbow}(q_i) \ge \Delta_e,
    \quad s_s f_{shoulder}(q_i) \ge \Delta_s

Structure: one SX function of a single waypoint (expanded), ``map``-ped over the waypoints inside an MX
graph, so IPOPT sees a block-banded problem whose nonzeros grow linearly with N; the constraint Jacobian
and the Lagrangian Hessian are assembled from mapped per-waypoint SX derivatives (block diagonal, plus
the objective's constant banded Hessian). The differences are taken on the waypoints' own (possibly
uneven) arclengths.

The per-waypoint rows are declared as :data:`BLOCKS` (:class:`ConstraintBlock`: name, row names, CasADi
expression, bounds, scaling, the margins they report), mink style; :data:`CONSTRAINT_NAMES`,
:func:`row_bounds`, :func:`margins_from_rows` and the infeasibility reports are derived from that list, and
:class:`WaypointModel` compiles it once per cell. This module is the problem: it puts a node at every
waypoint it is given; :mod:`.nodes` is the node strategy (which nodes, filling in the waypoints between,
refinement). Infeasibility: an elastic re-solve (slacks on every constraint) reports the worst
(waypoint, constraint) pairs in :class:`InfeasiblePlanError`.
"""

from __future__ import annotations

import itertools
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import casadi as ca
import numpy as np

from constraints.platform_singularity import tangency_margins_sx
from constraints.safe_set import PLAN as SAFE_PLAN  # the margins: one safe set
from constraints.safe_set import WRIST_STOP, joint_issues
from constraints.singularity import elbow_sx, shoulder_sx, singularity_factors
from kinematics.platform_casadi import platform_ik_expressions
from kinematics.serial_casadi import roller_in_mandrel_sx, rot_log_sx
from kinematics.transforms import pose_error

from .result import Decomposition, InfeasiblePlanError, TaskTrajectory
from .stats import ClearanceStats, IpoptStats, ProblemSize, Residuals, SolveStats, SolveTiming

if TYPE_CHECKING:
    from scipy.sparse import csc_matrix

    from constraints.collision import CollisionModel
    from kinematics.cell import Cell

__all__ = [
    "BLOCKS",
    "CLEARANCE_TOL",
    "CONSTRAINT_NAMES",
    "INTERRUPT_STATUSES",
    "Closest",
    "ConstraintBlock",
    "NlpOptions",
    "NlpProblem",
    "SolverInterrupted",
    "WaypointModel",
    "WaypointSymbols",
    "build_nlp",
    "margins_from_rows",
    "objective_value",
    "optimal_at_waypoints",
    "pose_residuals",
    "row_bounds",
    "singularity_sides",
    "step_rows",
]

Sides = tuple[float, float, float]


@dataclass(frozen=True)
class NlpOptions:
    """Weights and margins of the NLP (SI: rad, m).

    Every joint enters the objective divided by ``scale`` (13,) [rad or m]: a 1 cm platform shift costs as
    much as 1 rad of serial joint motion per metre of course.

    Attributes:
        scale: ``(13,)`` normalisation of the joints.
        w_velocity: ``(13,)`` weights of first differences (per unit arclength).
        w_accel: ``(13,)`` weights of second differences.
        w_platform: ``(6,)`` weights of the platform's excursion from home.
        w_limits: weight of the normalised distance from mid-range of the serial controller joints.
        joint_margin: margin to every serial joint limit [rad] (default 0.2°, the thesis's trigger).
        crank_margin: margin inside ±0.9948 rad [rad].
        wrist_margin: |θ5| ≥ this [rad] (default 4°, the thesis's wrist trigger).
        elbow_margin: the elbow factor of :func:`constraints.singularity.serial_singularity` (the wrist
            centre's distance from the stretched/folded arm) at least this [m].
        shoulder_margin: the wrist centre at least this far from axis 1 [m].
        min_tangency: every platform leg at least this far from tangency (sqrt(D)/L, dimensionless).
        layup_speed, step_speed_ratio: between consecutive waypoints every controller joint and the
            spindle move at most ``step_speed_ratio`` × their speed limit × (Δs / ``layup_speed``) [m/s].
        clearance_min, clearance_rounds: with a collision model, every checked pair keeps at least
            ``clearance_min`` [m]; its linearisation is added as rows at the waypoints that need it, for up
            to ``clearance_rounds`` re-solves.
        grid_step: the NLP's node spacing along the course [m]; the waypoints between nodes get the platform
            and spindle by cubic spline and the serial joints by closed-form IK, every constraint is
            re-checked at every waypoint and violators become nodes (see :mod:`.nodes`). ``None`` (or a
            spacing no coarser than the waypoints') puts a node at every waypoint.
        grid_tighten: the node constraints' extra margin [rad, m or tangency units, in each row's own unit]
            that absorbs the dip of an active constraint between nodes.
        grid_refine: a node interval whose serial joints leave the cubic spline through the nodes' joints
            by more than this [rad] gets a node at its middle waypoint.
        grid_rounds: refinement rounds; when the constraints still fail between nodes after them, a solve
            with a node at every waypoint takes over.
        max_iter, tol: IPOPT settings; ``print_level`` 0..12.
    """

    scale: tuple[float, ...] = (1.0,) * 6 + (0.01,) * 3 + (0.05,) * 3 + (1.0,)
    w_velocity: tuple[float, ...] = (1.0,) * 13
    w_accel: tuple[float, ...] = (1e-4,) * 13
    w_platform: tuple[float, ...] = (1.0,) * 6
    w_limits: float = 1e-3
    joint_margin: float = SAFE_PLAN.joint_margin  # the margins: constraints.safe_set.PLAN (one safe set)
    crank_margin: float = SAFE_PLAN.crank_margin
    wrist_margin: float = SAFE_PLAN.wrist_margin
    elbow_margin: float = SAFE_PLAN.elbow_margin
    shoulder_margin: float = SAFE_PLAN.shoulder_margin
    min_tangency: float = SAFE_PLAN.min_tangency
    layup_speed: float = 0.05
    step_speed_ratio: float = 1.0
    clearance_min: float = 0.01
    clearance_rounds: int = 4
    grid_step: float | None = 0.005
    grid_tighten: float = 1e-3
    grid_refine: float = 2e-3
    grid_rounds: int = 4
    max_iter: int = 300
    tol: float = 1e-5
    print_level: int = 0


class WaypointSymbols(NamedTuple):
    """The symbols one waypoint's rows are built from: ``x (13)`` = ``q (6)``, ``pose (6)``, ``phi``; the task
    frame ``task (12)`` (R column-major 9, p 3); the singularity sides ``sides (3)`` (+1/−1)."""

    x: ca.SX
    q: ca.SX
    pose: ca.SX
    phi: ca.SX
    task: ca.SX
    sides: ca.SX


Bounds = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class ConstraintBlock:
    """One block of the per-waypoint constraint rows.

    Attributes:
        name: the block's name.
        rows: the names of its rows (their count is the block's size).
        expression: ``(cell, symbols) -> SX (len(rows),)``, the rows at one waypoint.
        bounds: ``(cell, options) -> (lo, hi)``, each ``(len(rows),)`` in the rows' own unit.
        margins: ``(G, lo, hi, options) -> {name: (M,)}``, the named margins [rad or m] the block reports,
            from its rows ``G (M, len(rows))`` and their bounds; ``None``: it reports none.
        scale: the rows enter the NLP multiplied by this (bounds alike); reported rows are unscaled.
        equality: the rows are equalities (``lo == hi``).
    """

    name: str
    rows: tuple[str, ...]
    expression: Callable[[Cell, WaypointSymbols], ca.SX]
    bounds: Callable[[Cell, NlpOptions], Bounds]
    margins: Callable[[np.ndarray, np.ndarray, np.ndarray, NlpOptions], dict[str, np.ndarray]] | None = None
    scale: float = 1.0
    equality: bool = False

    @property
    def size(self) -> int:
        return len(self.rows)


def _pose_rows(cell: Cell, w: WaypointSymbols) -> ca.SX:
    T = roller_in_mandrel_sx(cell, w.q, w.pose, w.phi)
    Rt = ca.reshape(w.task[:9], 3, 3)
    return ca.vertcat(T[:3, 3] - w.task[9:12], rot_log_sx(ca.mtimes(Rt.T, T[:3, :3])))


def _joint_rows(cell: Cell, w: WaypointSymbols) -> ca.SX:
    p = cell.robot.params
    return ca.mtimes(ca.DM(p.limits.M), w.q) + ca.DM(p.limits.c)


def _crank_rows(cell: Cell, w: WaypointSymbols) -> ca.SX:
    theta, _ = platform_ik_expressions(cell.platform.params, w.pose)
    return theta


def _tangency_rows(cell: Cell, w: WaypointSymbols) -> ca.SX:
    return tangency_margins_sx(cell.platform, w.pose, 0.0)


def _singularity_rows(cell: Cell, w: WaypointSymbols) -> ca.SX:
    t5 = w.q[4] + cell.robot.params.theta_offset[4]
    return ca.vertcat(
        w.sides[0] * t5, w.sides[1] * elbow_sx(cell.robot, w.q), w.sides[2] * shoulder_sx(cell.robot, w.q)
    )


def _joint_bounds(cell: Cell, o: NlpOptions) -> Bounds:
    lim = cell.robot.limits
    return lim.lower + o.joint_margin, lim.upper - o.joint_margin


def _crank_bounds(cell: Cell, o: NlpOptions) -> Bounds:
    th = cell.platform.params.theta_limit - o.crank_margin
    return -th * np.ones(6), th * np.ones(6)


def _min_slack(G: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.minimum(G - lo, hi - G).min(axis=1)


BLOCKS: tuple[ConstraintBlock, ...] = (
    ConstraintBlock(
        "pose",
        ("pos_x", "pos_y", "pos_z", "rot_x", "rot_y", "rot_z"),
        _pose_rows,
        lambda cell, o: (np.zeros(6), np.zeros(6)),
        equality=True,
    ),
    ConstraintBlock(
        "joints",
        tuple(f"J{k}" for k in range(1, 7)),
        _joint_rows,
        _joint_bounds,
        lambda G, lo, hi, o: {"joint_limit": _min_slack(G, lo, hi) + o.joint_margin},
    ),
    ConstraintBlock(
        "cranks",
        tuple(f"crank{k}" for k in range(1, 7)),
        _crank_rows,
        _crank_bounds,
        lambda G, lo, hi, o: {"crank": _min_slack(G, lo, hi) + o.crank_margin},
    ),
    ConstraintBlock(
        "tangency",
        tuple(f"leg{k}_tangency" for k in range(1, 7)),
        _tangency_rows,
        lambda cell, o: (o.min_tangency * np.ones(6), np.inf * np.ones(6)),
        lambda G, lo, hi, o: {"tangency": G.min(axis=1)},
    ),
    ConstraintBlock(
        "singularity",
        ("wrist", "elbow", "shoulder"),
        _singularity_rows,
        lambda cell, o: (np.array([o.wrist_margin, o.elbow_margin, o.shoulder_margin]), np.full(3, np.inf)),
        lambda G, lo, hi, o: {"wrist": G[:, 0] - WRIST_STOP, "elbow": G[:, 1], "shoulder": G[:, 2]},
    ),
)
"""The per-waypoint rows of the NLP, in order: the roller pose relative to the mandrel equals the task's
(position [m], rotation log [rad]); controller joints J = M q + c inside the limits with margins; cranks
inside ±theta_limit with margins; every leg's tangency sqrt(D)/L above its minimum; the wrist (J5) /
elbow / shoulder factors, each on its side, above their margins. The singularity and tangency rows are
the CasADi forms of :mod:`constraints` (one definition of each measure)."""

CONSTRAINT_NAMES: list[str] = [r for b in BLOCKS for r in b.rows]
"""Names of the per-waypoint rows, in order (derived from :data:`BLOCKS`)."""


def _offsets(blocks: tuple[ConstraintBlock, ...]) -> list[slice]:
    ends = np.cumsum([0] + [b.size for b in blocks])
    return [slice(int(a), int(b)) for a, b in itertools.pairwise(ends)]


def _scales(blocks: tuple[ConstraintBlock, ...]) -> np.ndarray:
    return np.concatenate([np.full(b.size, b.scale) for b in blocks])


def _waypoint_function(cell: Cell, blocks: tuple[ConstraintBlock, ...] = BLOCKS) -> ca.Function:
    """SX function of one waypoint: g(x (13), T_task (12: R col-major 9 + p 3), sides (3)) -> the rows of
    ``blocks`` (each block's rows times its scale), expanded."""
    x = ca.SX.sym("x", 13)
    Pt = ca.SX.sym("Pt", 12)
    sides = ca.SX.sym("sides", 3)
    w = WaypointSymbols(x, x[:6], x[6:12], x[12], Pt, sides)
    parts = []
    for b in blocks:
        e = b.expression(cell, w)
        if e.size1() != b.size:
            raise ValueError(
                f"constraint block {b.name!r}: expression has {e.size1()} rows, declared {b.size}"
            )
        parts.append(e if b.scale == 1.0 else b.scale * e)
    return ca.Function("waypoint", [x, Pt, sides], [ca.vertcat(*parts)]).expand()


def row_bounds(
    cell: Cell, opts: NlpOptions, n: int, blocks: tuple[ConstraintBlock, ...] = BLOCKS
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` of the rows of ``n`` waypoints, ``(n m,)`` each, waypoint-major (as scaled in the
    NLP; every block of :data:`BLOCKS` has scale 1)."""
    lo, hi = zip(*(b.bounds(cell, opts) for b in blocks))
    s = _scales(blocks)
    lo_, hi_ = np.concatenate(lo), np.concatenate(hi)
    if np.any(s != 1.0):
        lo_, hi_ = lo_ * s, hi_ * s
    return np.tile(lo_, n), np.tile(hi_, n)


def margins_from_rows(
    G: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    opts: NlpOptions,
    blocks: tuple[ConstraintBlock, ...] = BLOCKS,
) -> dict[str, np.ndarray]:
    """Named per-waypoint margins [rad or m] from the (unscaled) waypoint rows ``G (M, m)`` and their
    bounds ``(M, m)``, each block reporting its own."""
    out: dict[str, np.ndarray] = {}
    for b, sl in zip(blocks, _offsets(blocks)):
        if b.margins is not None:
            out.update(b.margins(G[:, sl], lo[:, sl], hi[:, sl], opts))
    return out


class WaypointModel:
    """The per-waypoint rows of a cell compiled once: the CasADi function of :data:`BLOCKS`, the row names
    and the blocks' offsets. :meth:`of` gives the cell's model (built on first use, kept while the cell
    lives).

    Attributes:
        function: ``g(x (13), task (12), sides (3)) -> (m,)`` (scaled rows), expanded SX.
        blocks: the declared blocks; ``names`` their rows' names; ``m`` the rows per waypoint.
    """

    _models: ClassVar[weakref.WeakKeyDictionary[Cell, WaypointModel]] = weakref.WeakKeyDictionary()

    def __init__(self, cell: Cell, blocks: tuple[ConstraintBlock, ...] = BLOCKS):
        self._cell = weakref.ref(cell)
        self.blocks = blocks
        self.names: list[str] = [r for b in blocks for r in b.rows]
        self.m = len(self.names)
        self.slices = dict(zip((b.name for b in blocks), _offsets(blocks)))
        self.n_equalities = sum(b.size for b in blocks if b.equality)
        self.scales = _scales(blocks)
        self.function = _waypoint_function(cell, blocks)

    @classmethod
    def of(cls, cell: Cell) -> WaypointModel:
        """The model of ``cell`` with the default :data:`BLOCKS` (compiled once per cell object)."""
        model = cls._models.get(cell)
        if model is None:
            model = cls._models[cell] = cls(cell)
        return model

    @property
    def cell(self) -> Cell:
        cell = self._cell()
        if cell is None:
            raise ReferenceError("WaypointModel: its cell no longer exists")
        return cell

    def rows(self, task: TaskTrajectory, X: np.ndarray, sides: Sides) -> np.ndarray:
        """The (unscaled) rows at the joints ``X (M, 13)`` of ``task``'s waypoints: ``(M, m)``."""
        G = np.array(
            self.function.map(task.n, "serial")(
                np.asarray(X, float).T, task_parameters(task), ca.DM(list(sides))
            )
        ).T
        return G if np.all(self.scales == 1.0) else G / self.scales

    def bounds(self, opts: NlpOptions, n: int) -> tuple[np.ndarray, np.ndarray]:
        """:func:`row_bounds` of this model's blocks."""
        return row_bounds(self.cell, opts, n, self.blocks)

    def margins(
        self, G: np.ndarray, lo: np.ndarray, hi: np.ndarray, opts: NlpOptions
    ) -> dict[str, np.ndarray]:
        """:func:`margins_from_rows` of this model's blocks (``G``, ``lo``, ``hi`` unscaled, ``(M, m)``)."""
        return margins_from_rows(G, lo, hi, opts, self.blocks)


def task_parameters(task: TaskTrajectory) -> np.ndarray:
    """``(12, M)`` the task frames as the waypoint function takes them: R column-major (9), p (3)."""
    T = task.T_mandrel_roller
    return np.concatenate([T[:, :3, :3].transpose(0, 2, 1).reshape(task.n, 9), T[:, :3, 3]], axis=1).T


@dataclass
class NlpProblem:
    """The assembled NLP (inspectable): the CasADi ``nlp`` dict, bounds, parameters, the solver."""

    n: int
    nlp: dict[str, Any]
    lbg: np.ndarray
    ubg: np.ndarray
    params: np.ndarray
    solver: Any = None
    meta: dict[str, Any] = field(default_factory=dict)


def build_nlp(
    task: TaskTrajectory,
    cell: Cell,
    opts: NlpOptions,
    sides: Sides,
    elastic: bool = False,
    extra_rows: tuple | None = None,
    model: WaypointModel | None = None,
) -> NlpProblem:
    """Assemble the NLP for ``task`` (see the module docstring). ``elastic`` adds slacks to every constraint;
    ``extra_rows`` = ``(A (r, 13 n) sparse, lo (r,))`` adds constant rows ``A x >= lo``; ``model`` defaults
    to :meth:`WaypointModel.of` ``(cell)``."""
    n = task.n
    model = model or WaypointModel.of(cell)
    F = model.function
    m = model.m
    X = ca.MX.sym("X", 13, n)
    P = ca.MX.sym("P", 12, n)
    G = F.map(n, "serial")(X, P, ca.DM(list(sides)))  # (m, n)
    ds = np.diff(task.s)  # a task has >= 2 waypoints
    S = np.asarray(opts.scale)
    W1 = ca.DM(np.asarray(opts.w_velocity) / S**2)
    W2 = ca.DM(np.asarray(opts.w_accel) / S**2)
    # differences on the (possibly non-uniform) arclength grid: velocity per interval, acceleration per
    # interior waypoint, each weighted by the arclength it stands for
    V = (X[:, 1:] - X[:, :-1]) * ca.repmat(ca.DM(1.0 / ds).T, 13, 1)
    f = ca.mtimes(ca.mtimes(W1.T, V**2), ca.DM(ds))
    if n > 2:
        hm = (ds[1:] + ds[:-1]) / 2
        A = (V[:, 1:] - V[:, :-1]) * ca.repmat(ca.DM(1.0 / hm).T, 13, 1)
        f = f + ca.mtimes(ca.mtimes(W2.T, A**2), ca.DM(hm))
    w = np.r_[ds, 0.0] / 2 + np.r_[0.0, ds] / 2  # trapezoid weights, normalised to sum 1
    w = ca.DM(w / w.sum())
    home = ca.DM(cell.pose_home)
    dP = X[6:12, :] - ca.repmat(home, 1, n)
    f = f + ca.mtimes(ca.mtimes(ca.DM(np.asarray(opts.w_platform) / S[6:12] ** 2).T, dP**2), w)
    lim = cell.robot.limits
    mid = (lim.upper + lim.lower) / 2
    half = (lim.upper - lim.lower) / 2
    Jc = ca.mtimes(ca.DM(lim.M), X[:6, :]) + ca.repmat(ca.DM(lim.c - mid), 1, n)
    f = f + opts.w_limits * ca.mtimes(ca.sum1((Jc / ca.repmat(ca.DM(half), 1, n)) ** 2), w)
    g = ca.vec(G)
    lbg, ubg = model.bounds(opts, n)
    x = ca.vec(X)
    D, d_hi = step_rows(cell, opts, task.s)
    d_lo = -d_hi
    if extra_rows is not None:  # constant linear rows A x >= lo (the linearised clearances)
        from scipy.sparse import vstack

        A, a_lo = extra_rows
        D, d_lo, d_hi = vstack([D, A]).tocsc(), np.r_[d_lo, a_lo], np.r_[d_hi, np.full(len(a_lo), np.inf)]
    if elastic:
        Sp = ca.MX.sym("Sp", m * n)
        Sm = ca.MX.sym("Sm", m * n)
        g = g + Sp - Sm
        x = ca.vertcat(x, Sp, Sm)
        f = 1e-3 * f + 1e3 * (ca.sum1(Sp) + ca.sum1(Sm))
    Pt = task_parameters(task)
    g = ca.vertcat(g, ca.mtimes(ca.DM(D), x[: 13 * n]))
    lbg, ubg = np.r_[lbg, d_lo], np.r_[ubg, d_hi]
    nlp = {"x": x, "f": f, "g": g, "p": ca.vec(P)}
    params = Pt.reshape(-1, order="F")
    derivatives = {"hess_lag": _lagrangian_hessian(F, nlp, X, P, n, m, sides, params)}
    if not elastic:
        derivatives["jac_g"] = _constraint_jacobian(F, nlp, X, P, n, m, sides, D)
    return NlpProblem(
        n=n,
        nlp=nlp,
        lbg=lbg,
        ubg=ubg,
        params=params,
        meta={"m_per_waypoint": m, "elastic": elastic, "derivatives": derivatives, "model": model},
    )


def objective_value(task: TaskTrajectory, cell: Cell, X: np.ndarray, opts: NlpOptions | None = None) -> float:
    """The NLP's objective with a node at every waypoint of ``task``, at the joints ``X (M, 13)``."""
    pr = build_nlp(task, cell, opts or NlpOptions(), (1.0, 1.0, 1.0))
    f = ca.Function("f", [pr.nlp["x"], pr.nlp["p"]], [pr.nlp["f"]])
    return float(f(np.asarray(X, float).reshape(-1), pr.params))


def _nonzeros(M: ca.SX) -> ca.SX:
    """The structural nonzeros of ``M`` as a column, in column-major order."""
    return ca.vertcat(*[M.nz[k] for k in range(M.nnz())])


def _block_diagonal(block: ca.Sparsity, n: int) -> ca.Sparsity:
    """``n`` copies of ``block`` on the diagonal: each copy's nonzeros are contiguous, in its own order."""
    return ca.diagcat(*([ca.DM(block, 1.0)] * n)).sparsity()


def _lagrangian_hessian(
    F: ca.Function, nlp: dict, X: ca.MX, P: ca.MX, n: int, m: int, sides: tuple, params: np.ndarray
) -> ca.Function:
    """Hessian of the Lagrangian (upper triangle, as IPOPT takes it): per-waypoint SX Hessians of the
    constraints, ``map``-ped and laid into one block-diagonal sparsity by their nonzeros, plus the
    objective's constant Hessian (the objective is quadratic in X).

    CasADi's generic MX Hessian through ``map`` costs an order of magnitude more per evaluation.
    """
    x = ca.SX.sym("x", 13)
    pt = ca.SX.sym("pt", 12)
    lam = ca.SX.sym("lam", m)
    Hi = ca.triu(ca.hessian(ca.dot(lam, F(x, pt, ca.DM(list(sides)))), x)[0])
    block = Hi.sparsity()
    Hw = ca.Function("Hw", [x, pt, lam], [_nonzeros(Hi)]).expand()
    xv = nlp["x"]
    nx = xv.size1()
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", nlp["g"].size1())
    Hb = ca.MX(_block_diagonal(block, n), ca.vec(Hw.map(n, "serial")(X, P, ca.reshape(lam_g[: m * n], m, n))))
    if nx > 13 * n:  # elastic slacks enter linearly
        Hb = ca.diagcat(Hb, ca.MX(nx - 13 * n, nx - 13 * n))
    Hf = ca.Function("hess_f", [xv, nlp["p"]], [ca.hessian(nlp["f"], xv)[0]])(np.zeros(nx), params)
    return ca.Function(
        "nlp_hess_l",
        [xv, nlp["p"], lam_f, lam_g],
        [lam_f * ca.triu(Hf) + Hb],
        ["x", "p", "lam_f", "lam_g"],
        ["hess_gamma_x_x"],
    )


def step_rows(cell: Cell, opts: NlpOptions, s: np.ndarray) -> tuple[csc_matrix, np.ndarray]:
    """Linear rows bounding the joint change between consecutive waypoints: ``|M (q_{i+1} − q_i)|`` and
    ``|φ_{i+1} − φ_i|`` at most the actuator speed times the time the step takes at the lay-up speed
    (times ``opts.step_speed_ratio``). Without them the wrist may swing around the singularity *between*
    waypoints, where no waypoint constraint sees it. Returns ``(D (7(n-1), 13n) sparse, bound (7(n-1),))``."""
    from scipy.sparse import csc_matrix, eye, hstack, kron

    n = len(s)
    dt = np.diff(s) / opts.layup_speed * opts.step_speed_ratio
    lim = cell.robot.limits
    sel = np.zeros((7, 13))
    sel[:6, :6] = lim.M
    sel[6, 12] = 1.0
    diff = hstack([csc_matrix((n - 1, 1)), eye(n - 1)]) - hstack([eye(n - 1), csc_matrix((n - 1, 1))])
    D = kron(diff, csc_matrix(sel)).tocsc()  # rows: step i, joint k; columns: waypoint-major x
    rate = np.r_[lim.velocity, cell.spindle.velocity]
    return D, (dt[:, None] * rate[None, :]).ravel()


def _constraint_jacobian(
    F: ca.Function, nlp: dict, X: ca.MX, P: ca.MX, n: int, m: int, sides: tuple, D: csc_matrix
) -> ca.Function:
    """Constraints and their Jacobian: the mapped per-waypoint SX Jacobian (block diagonal) over the
    constant rows of :func:`step_rows`."""
    x = ca.SX.sym("x", 13)
    pt = ca.SX.sym("pt", 12)
    Ji = ca.jacobian(F(x, pt, ca.DM(list(sides))), x)
    Jw = ca.Function("Jw", [x, pt], [_nonzeros(Ji)]).expand()
    Jb = ca.MX(_block_diagonal(Ji.sparsity(), n), ca.vec(Jw.map(n, "serial")(X, P)))
    Jb = ca.vertcat(Jb, ca.DM(D))
    return ca.Function("nlp_jac_g", [nlp["x"], nlp["p"]], [nlp["g"], Jb], ["x", "p"], ["g", "jac_g_x"])


def _solver(problem: NlpProblem, opts: NlpOptions, elastic: bool) -> Any:
    ipopt = {
        "print_level": opts.print_level,
        "max_iter": opts.max_iter,
        "tol": opts.tol,
        "constr_viol_tol": 1e-10,
        "acceptable_tol": 1e-4,
        "acceptable_iter": 3,
        "acceptable_constr_viol_tol": 1e-10,
        "mu_strategy": "adaptive",
        "linear_solver": "mumps",
        "sb": "yes",
        "mu_init": 1e-5 if not elastic else 1e-1,
        "bound_relax_factor": 0.0,
    }
    # evaluation warnings (NaN where a trial step leaves a platform leg's reach) are expected: IPOPT
    # cuts the step back
    solver_opts = {
        "ipopt": ipopt,
        "print_time": False,
        "show_eval_warnings": False,
        **problem.meta["derivatives"],
    }
    nx = problem.nlp["x"].size1()
    if elastic:
        solver_opts["ipopt"]["warm_start_init_point"] = "no"
    return ca.nlpsol("decompose", "ipopt", problem.nlp, solver_opts), nx


def pose_residuals(
    cell: Cell, task: TaskTrajectory, q: np.ndarray, pose: np.ndarray, phi: np.ndarray
) -> tuple[float, float]:
    """Largest position [m] and rotation [rad] error of the roller against the task (numeric model)."""
    T = cell.roller_in_mandrel(q, pose, phi)
    e = pose_error(T, task.T_mandrel_roller)
    return float(np.linalg.norm(e[:, :3], axis=1).max()), float(np.linalg.norm(e[:, 3:], axis=1).max())


def singularity_sides(cell: Cell, q: np.ndarray) -> Sides:
    """The side (+1/−1) of the wrist, elbow and shoulder factors that most of ``q (M, 6)`` is on: each
    singularity margin keeps that side."""
    f = singularity_factors(cell.robot, q)
    w, e, s = (1.0 if np.sum(np.sign(v)) >= 0 else -1.0 for v in (f.wrist, f.elbow, f.shoulder))
    return w, e, s


class Closest(NamedTuple):
    """The closest collision pair found: distance [m], waypoint, pair of body names."""

    distance: float
    waypoint: int
    pair: tuple[str, str]


NO_CLOSEST = Closest(np.inf, -1, ("", ""))


class ClearanceRow(NamedTuple):
    """A linearised clearance row ``gradient · x_waypoint >= lower`` (``gradient (13,)``)."""

    waypoint: int
    gradient: np.ndarray
    lower: float


def optimal_at_waypoints(
    task: TaskTrajectory,
    cell: Cell,
    opts: NlpOptions,
    x0: np.ndarray,
    sides: Sides,
    clearance: CollisionModel | None = None,
    model: WaypointModel | None = None,
) -> Decomposition:
    """The NLP with a node at every waypoint of ``task``, started at ``x0 (13, M)``; see :func:`optimal`
    (:mod:`.nodes`) for the arguments and errors. ``stats`` is a :class:`SolveStats` without grid or start."""
    t0 = time.perf_counter()
    model = model or WaypointModel.of(cell)
    rows: list[ClearanceRow] = []
    rounds = 0
    worst = NO_CLOSEST
    while True:
        extra = _clearance_rows(rows, task.n) if rows else None
        problem, sol, st, t_build = _solve_once(task, cell, opts, sides, x0, extra, t0, model)
        X = np.array(sol["x"]).reshape(13, task.n, order="F")
        q, pose, phi = X[:6].T, X[6:12].T, X[12]
        pos_err, rot_err = pose_residuals(cell, task, q, pose, phi)
        g = np.array(sol["g"]).ravel()
        viol = np.maximum(problem.lbg - g, g - problem.ubg).max()
        # IPOPT sometimes ends a converged run with a failed final step (dual residual at round-off):
        # the point is kept when it is feasible and re-checks on the numeric model, and the status says so.
        stalled = st["return_status"] in ("Error_In_Step_Computation", "Restoration_Failed")
        ok = (st["success"] or stalled) and viol < 1e-7 and pos_err < 1e-6 and rot_err < 1e-6

        stats = _solve_stats(
            task,
            problem,
            sol,
            st,
            ok,
            viol,
            (pos_err, rot_err),
            sides,
            (t0, t_build),
            ClearanceStats(rounds, len(rows)),
        )
        if not ok and rows:  # the clearance rows made it infeasible: name the pair that asked for them
            d, i, pair = worst
            raise InfeasiblePlanError(
                f"{task.name}: no decomposition keeps clearance {pair[0]}–{pair[1]} "
                f">= {opts.clearance_min * 1e3:.1f} mm (waypoint {i}: {d * 1e3:.1f} mm; "
                f"IPOPT: {st['return_status']})",
                [(i, f"clearance_{pair[0]}_{pair[1]}", opts.clearance_min - d)],
                stats,
            )
        if not ok:
            violations = _elastic_report(task, cell, opts, sides, x0, model)
            where = ", ".join(f"waypoint {i}: {c} by {v:.3g}" for i, c, v in violations[:5])
            raise InfeasiblePlanError(
                f"{task.name}: no decomposition satisfies every constraint "
                f"(IPOPT: {st['return_status']}); worst: {where}",
                violations,
                stats,
            )
        if clearance is None:
            break
        new_rows, worst = _clearance_cuts(clearance, X.T, opts.clearance_min)
        stats = replace(stats, clearance=stats.clearance._replace(min_clearance_m=worst.distance))
        if not new_rows:
            break
        if rounds >= opts.clearance_rounds:
            d, i, pair = worst
            raise InfeasiblePlanError(
                f"{task.name}: clearance {pair[0]}–{pair[1]} at waypoint {i} is {d * 1e3:.1f} mm "
                f"< {opts.clearance_min * 1e3:.1f} mm after {rounds} rounds",
                [(i, f"clearance_{pair[0]}_{pair[1]}", opts.clearance_min - d)],
                stats,
            )
        rows += new_rows
        rounds += 1
        x0 = X
    theta = cell.platform.ik(pose)
    issues = joint_issues(q, theta, cell)
    m = model.m
    G = g[: m * task.n].reshape(task.n, -1)
    lo = problem.lbg[: m * task.n].reshape(task.n, -1)
    hi = problem.ubg[: m * task.n].reshape(task.n, -1)
    if np.any(model.scales != 1.0):
        G, lo, hi = G / model.scales, lo / model.scales, hi / model.scales
    return Decomposition(
        task=task,
        q=q,
        pose=pose,
        phi=phi,
        theta=theta,
        method="nlp",
        issues=issues,
        margins=model.margins(G, lo, hi, opts),
        stats=stats,
    )


def _solve_stats(
    task: TaskTrajectory,
    problem: NlpProblem,
    sol: Any,
    st: dict,
    ok: bool,
    viol: float,
    pose_err: tuple[float, float],
    sides: Sides,
    times: tuple[float, float],
    clearance: ClearanceStats,
) -> SolveStats:
    t0, t_build = times
    return SolveStats(
        ipopt=IpoptStats(
            st["return_status"], bool(st["success"]), int(st["iter_count"]), bool(ok and not st["success"])
        ),
        timing=SolveTiming(time.perf_counter() - t0 - t_build, t_build),
        size=ProblemSize(
            task.n,
            int(problem.nlp["x"].size1()),
            int(problem.nlp["g"].size1()),
            int(problem.meta["derivatives"]["jac_g"].sparsity_out(1).nnz()),
        ),
        residuals=Residuals(float(viol), *pose_err),
        objective=float(sol["f"]),
        sides=(float(sides[0]), float(sides[1]), float(sides[2])),
        clearance=clearance,
    )


#: IPOPT statuses that mean the solve was stopped from outside: IPOPT swallows SIGINT (CasADi catches the
#: KeyboardInterrupt a signal handler raises inside the solve and IPOPT returns NonIpopt_Exception_Thrown;
#: no coafp callback raises otherwise), so these are an interruption, never an infeasibility
INTERRUPT_STATUSES = ("User_Requested_Stop", "NonIpopt_Exception_Thrown")


class SolverInterrupted(KeyboardInterrupt):
    """The NLP solve was interrupted (SIGINT/SIGTERM during IPOPT); raised instead of an infeasibility."""


def _raise_if_interrupted(stats: dict, task_name: str) -> None:
    from ..interrupts import requested

    status = stats.get("return_status")
    if status in INTERRUPT_STATUSES or requested():  # an interrupt IPOPT (or CasADi) swallowed
        raise SolverInterrupted(f"{task_name}: the NLP solve was interrupted (IPOPT: {status})")


def _solve_once(
    task: TaskTrajectory,
    cell: Cell,
    opts: NlpOptions,
    sides: Sides,
    x0: np.ndarray,
    extra: tuple | None,
    t0: float,
    model: WaypointModel,
) -> tuple[NlpProblem, Any, dict, float]:
    problem = build_nlp(task, cell, opts, sides, extra_rows=extra, model=model)
    solver, _ = _solver(problem, opts, elastic=False)
    t_build = time.perf_counter() - t0
    sol = solver(x0=x0.reshape(-1, order="F"), lbg=problem.lbg, ubg=problem.ubg, p=problem.params)
    _raise_if_interrupted(solver.stats(), task.name)
    return problem, sol, solver.stats(), t_build


CLEARANCE_BAND = 2e-3  # [m] pairs closer than minimum + band get a row (keeps the next solve from crossing)
CLEARANCE_TOL = 1e-4  # [m] accepted violation of the minimum (the rows are linearisations)


def _clearance_cuts(
    model: CollisionModel, X: np.ndarray, minimum: float
) -> tuple[list[ClearanceRow], Closest]:
    """Linearised rows ``∇d·x >= ∇d·x_i − (d − minimum)`` at waypoints where a pair is within the band, and
    the closest pair; no rows when every pair keeps ``minimum − CLEARANCE_TOL``."""
    rows: list[ClearanceRow] = []
    worst = NO_CLOSEST
    violated = False
    for i, x in enumerate(X):
        mg = model.clearance_margins(x, minimum)
        k = int(np.argmin(mg.value))
        if mg.value[k] + minimum < worst.distance:
            worst = Closest(float(mg.value[k] + minimum), i, model.pairs[k])
        violated |= bool(mg.value.min() < -CLEARANCE_TOL)
        for v, grad in zip(mg.value, mg.gradient):
            if v < CLEARANCE_BAND:
                rows.append(ClearanceRow(i, grad.copy(), float(grad @ x - v)))
    return (rows if violated else []), worst


def _clearance_rows(rows: list[ClearanceRow], n: int) -> tuple:
    from scipy.sparse import csc_matrix

    data, ri, ci, lo = [], [], [], []
    for r, row in enumerate(rows):
        nz = np.nonzero(row.gradient)[0]
        data += row.gradient[nz].tolist()
        ri += [r] * len(nz)
        ci += (13 * row.waypoint + nz).tolist()
        lo.append(row.lower)
    return csc_matrix((data, (ri, ci)), shape=(len(rows), 13 * n)), np.array(lo)


def _elastic_report(
    task: TaskTrajectory, cell: Cell, opts: NlpOptions, sides: Sides, x0: np.ndarray, model: WaypointModel
) -> list[tuple[int, str, float]]:
    """Solve with slacks on every constraint; the (waypoint, constraint, slack) triples, largest first (the
    slacks in each row's unscaled unit)."""
    problem = build_nlp(task, cell, replace(opts, max_iter=200), sides, elastic=True, model=model)
    solver, _ = _solver(problem, opts, elastic=True)
    m = model.m
    n = task.n
    z0 = np.r_[x0.reshape(-1, order="F"), np.zeros(2 * m * n)]
    lbx = np.r_[-np.inf * np.ones(13 * n), np.zeros(2 * m * n)]
    sol = solver(x0=z0, lbx=lbx, lbg=problem.lbg, ubg=problem.ubg, p=problem.params)
    _raise_if_interrupted(solver.stats(), task.name)
    z = np.array(sol["x"]).ravel()
    s = (z[13 * n : 13 * n + m * n] + z[13 * n + m * n :]).reshape(n, m)
    if np.any(model.scales != 1.0):
        s = s / model.scales
    order = np.argsort(s, axis=None)[::-1]
    out = []
    for k in order[:20]:
        i, c = divmod(int(k), m)
        if s[i, c] < 1e-6:
            break
        out.append((i, model.names[c], float(s[i, c])))
    return out
