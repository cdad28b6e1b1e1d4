"""The 6-RSS parallel platform: geometry, closed-form IK, numerical FK, Jacobians (thesis §3.2, §4.4.1).

Model (one leg i = 1..6, everything in the base frame F_b, z up, SI units):

- ``A_i`` base revolute-joint centre [m]; ``u_i`` the unit horizontal crank direction at ``theta = 0``;
- crank end ``B_i = A_i + r_i (cos phi_i u_i + sin phi_i w_i)``, ``phi_i = theta_i + theta_offset_i``; the
  crank plane is spanned by ``u_i`` and ``w_i`` (``params.crank_perp``): ``w_i = z`` puts each crank in the
  vertical plane through ``u_i`` (the "vertical" reading of Eq. 3-2: in the leg frame), ``w_i = z x u_i``
  makes it a horizontal crank turning about a vertical axis (the "horizontal" reading: Eq. 3-2 in F_b,
  y up);
  which of the two is the thesis's robot is settled in ``docs/platform_geometry.md``;
- top spherical-joint centre ``T_i^b = c + R t_i`` with ``t_i`` (= ``params.T[i]``) in the top frame F_t^P
  and the pose ``(c, R)`` of F_t^P in F_b, ``R = Rz(alpha) Ry(beta) Rx(gamma)`` (Eq. 5-3);
- loop closure ``|T_i^b - B_i| = L_i`` (Eq. 3-5).

Closed-form IK (Eq. 3-7..3-10 in each leg's crank plane): with ``d_i = T_i^b - A_i``, ``x_i = d_i . u_i``,
``z_i = d_i . w_i`` and ``p_i = (|d_i|^2 + r_i^2 - L_i^2) / (2 r_i)`` the closure reads
``x_i cos phi + z_i sin phi = p_i``; with the discriminant ``D_i = x_i^2 + z_i^2 - p_i^2 >= 0`` and the
branch ``s_i = +-1``::

    phi_i = atan2(p_i z_i + s_i x_i sqrt(D_i),  p_i x_i - s_i z_i sqrt(D_i))

Velocity (Eq. 4-14..4-18): ``A v = B theta_dot`` with the twist ``v = [c_dot; omega]`` where ``c_dot`` is the
velocity of the origin of F_t^P and ``omega`` the angular velocity of F_t^P (``R_dot R^T = skew(omega)``),
both expressed in F_b. Row i of ``A`` is ``[(T_i - B_i)^T, ((R t_i) x (T_i - B_i))^T]`` (= the thesis's
``L [n_i^T, (t_bi x n_i)^T]``), and
``B = diag(r_i (z_i cos phi_i - x_i sin phi_i)) = diag(-s_i r_i sqrt(D_i))``.
For the pose vector, ``c_dot = d(x, y, z)/dt`` and ``omega = E(alpha, beta) d(alpha, beta, gamma)/dt`` with
:func:`euler_zyx_rate_matrix`.

The geometry is built from the hexagon side lengths (:func:`hexagon_from_sides`), not from the thesis's
Eq. 3-1/3-3, whose signs are scrambled (DESIGN.md errata).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConvergenceError, InvalidInputError, UnreachableError
from .transforms import (
    T_from_pose,
    as_array,
    check_finite,
    euler_zyx_from_matrix,
    euler_zyx_rate_matrix,
    matrix_from_euler_zyx,
    so3_exp,
    so3_exp_one,
)

Array = NDArray[np.float64]

_BLOCK = 2048  # poses per block in the batched IK

__all__ = [
    "PlatformParams",
    "Rss6Platform",
    "IkResult",
    "FkResult",
    "PlatformJacobians",
    "JointPoints",
    "ReachRanges",
    "PlatformUnreachableError",
    "hexagon_from_sides",
    "euler_zyx_rate_matrix",
    "reach_ranges",
    "load_thesis_params",
    "require_vertical_cranks",
    "THESIS_TOML",
    "HORIZONTAL_TOML",
    "PLATFORM_FILES",
    "CRANK_PLANES",
]

THESIS_TOML = Path(__file__).with_name("data") / "rss6_thesis.toml"
HORIZONTAL_TOML = Path(__file__).with_name("data") / "rss6_horizontal.toml"
PLATFORM_FILES = ("rss6_thesis", "rss6_horizontal")
CRANK_PLANES = ("vertical", "horizontal")

# ----------------------------------------------------------------------------------------------------------
# value objects
# ----------------------------------------------------------------------------------------------------------


def _vertical_crank_perp() -> Array:
    """``(6, 3)`` crank-plane normals ``w_i = z`` of every leg: vertical crank planes."""
    return np.tile([0.0, 0.0, 1.0], (6, 1))


def _frozen(a: ArrayLike, name: str, shape: tuple[int, ...]) -> Array:
    arr = np.array(a, dtype=float)  # a copy: the params own their arrays
    if arr.shape != shape:
        raise InvalidInputError(f"PlatformParams.{name}: expected shape {shape}, got {arr.shape}")
    check_finite(arr, f"PlatformParams.{name}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PlatformParams:
    """Geometry and actuator limits of a 6-RSS platform, per leg, SI units.

    Attributes:
        A: ``(6, 3)`` [m] base revolute-joint centres A_i in the base frame F_b.
        T: ``(6, 3)`` [m] top spherical-joint centres T_i in the top frame F_t^P.
        crank_dir: ``(6, 3)`` unit horizontal direction u_i of crank i at theta = 0.
        crank_perp: ``(6, 3)`` unit w_i perpendicular to u_i, the crank's direction at phi = 90 deg (the
            crank plane is span(u_i, w_i)); default (or ``None``) z for every leg (vertical crank planes).
        r: ``(6,)`` [m] crank radii.
        L: ``(6,)`` [m] rod lengths.
        theta_offset: ``(6,)`` [rad] crank zero offsets (phi_i = theta_i + offset_i).
        branch: ``(6,)`` of +-1, the IK branch s_i of each leg.
        theta_limit: [rad] symmetric actuator range |theta_i| <= theta_limit.
        velocity, acceleration, jerk: crank limits [rad/s], [rad/s^2], [rad/s^3] (assumptions).
        name: a label.
    """

    A: Array
    T: Array
    crank_dir: Array
    r: Array
    L: Array
    crank_perp: Array = field(default_factory=_vertical_crank_perp)
    theta_offset: Array = field(default_factory=lambda: np.zeros(6))
    branch: Array = field(default_factory=lambda: np.ones(6))
    theta_limit: float = 0.9948
    velocity: float = 1.5
    acceleration: float = 6.0
    jerk: float = 60.0
    name: str = "rss6"

    def __post_init__(self) -> None:
        if self.crank_perp is None:
            object.__setattr__(self, "crank_perp", _vertical_crank_perp())
        for nm, shp in (
            ("A", (6, 3)),
            ("T", (6, 3)),
            ("crank_dir", (6, 3)),
            ("crank_perp", (6, 3)),
            ("r", (6,)),
            ("L", (6,)),
            ("theta_offset", (6,)),
            ("branch", (6,)),
        ):
            object.__setattr__(self, nm, _frozen(getattr(self, nm), nm, shp))
        u = self.crank_dir
        if np.any(np.abs(np.linalg.norm(u, axis=1) - 1.0) > 1e-9) or np.any(np.abs(u[:, 2]) > 1e-9):
            bad = int(np.argmax(np.abs(np.linalg.norm(u, axis=1) - 1.0) + np.abs(u[:, 2])))
            raise InvalidInputError(
                f"PlatformParams.crank_dir: row {bad} must be a unit horizontal vector, got {u[bad].tolist()}"
            )
        w = self.crank_perp
        bad_w = np.abs(np.linalg.norm(w, axis=1) - 1.0) + np.abs(np.sum(u * w, axis=1))
        if np.any(bad_w > 1e-9):
            bad = int(np.argmax(bad_w))
            raise InvalidInputError(
                f"PlatformParams.crank_perp: row {bad} must be a unit vector perpendicular to "
                f"crank_dir, got {w[bad].tolist()}"
            )
        if np.any(self.r <= 0) or np.any(self.L <= 0):
            raise InvalidInputError("PlatformParams.r and .L must be > 0")
        if not np.all(np.abs(self.branch) == 1.0):
            raise InvalidInputError(
                f"PlatformParams.branch: entries must be +1 or -1, got {self.branch.tolist()}"
            )
        for nm in ("theta_limit", "velocity", "acceleration", "jerk"):
            v = getattr(self, nm)
            if not (isinstance(v, numbers.Real) and math.isfinite(v) and float(v) > 0):
                raise InvalidInputError(f"PlatformParams.{nm}: must be a finite number > 0, got {v!r}")
            object.__setattr__(self, nm, float(v))
        if self.theta_limit > math.pi:
            raise InvalidInputError(f"PlatformParams.theta_limit: must be <= pi, got {self.theta_limit}")

    def replace(self, **changes: Any) -> PlatformParams:
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlatformParams):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in dataclasses.fields(self)
        )

    __hash__ = None  # type: ignore[assignment]


class IkResult(NamedTuple):
    """Inverse kinematics without raising.

    Attributes:
        theta: ``(..., 6)`` [rad] crank angles (NaN where a leg is out of reach).
        reachable: ``(..., 6)`` bool, ``discriminant >= 0``.
        discriminant: ``(..., 6)`` [m^2] x_i^2 + z_i^2 - p_i^2 of Eq. 3-8.
    """

    theta: Array
    reachable: NDArray[np.bool_]
    discriminant: Array


class FkResult(NamedTuple):
    """Forward kinematics outcome.

    Attributes:
        pose: ``(..., 6)`` the last iterate (x, y, z [m], alpha, beta, gamma [rad]) of F_t^P in F_b.
        iterations: ``(...,)`` int, Newton/LM steps taken.
        residual: ``(...,)`` [m] max_i | |T_i - B_i| - L_i | at ``pose``.
        converged: ``(...,)`` bool, residual <= tol and same assembly mode (sign of det A) as the guess.
    """

    pose: Array
    iterations: NDArray[np.int64] | np.int64
    residual: Array | np.float64
    converged: NDArray[np.bool_] | np.bool_


class PlatformJacobians(NamedTuple):
    """Eq. 4-18 ``A v = B theta_dot``, ``v = [c_dot; omega]`` (origin velocity, angular velocity, in F_b).

    Attributes:
        A: ``(..., 6, 6)`` [m, m^2] rows ``[(T_i - B_i)^T, ((R t_i) x (T_i - B_i))^T]``.
        B: ``(..., 6, 6)`` [m^2] diagonal ``-s_i r_i sqrt(D_i)``.
    """

    A: Array
    B: Array


class JointPoints(NamedTuple):
    """Joint centres in F_b, each ``(..., 6, 3)`` [m]: base revolutes A, crank ends B, spherical joints T."""

    A: Array
    B: Array
    T: Array


class ReachRanges(NamedTuple):
    """Excursions from the home pose along each pose coordinate inside the actuator box.

    Attributes:
        lower: ``(6,)`` most negative offsets (x, y, z [m], alpha, beta, gamma [rad]), <= 0.
        upper: ``(6,)`` most positive offsets, >= 0.
        limiting_leg: ``(2, 6)`` int, the 0-based leg that stops each excursion (row 0 lower, row 1 upper).
        reach_limited: ``(2, 6)`` bool, True where the excursion ends because that leg loses reach
            (discriminant -> 0, a type-I singularity, det B = 0) before any crank hits the actuator limit;
            False where a crank reaches ``theta_limit - margin``.
    """

    lower: Array
    upper: Array
    limiting_leg: NDArray[np.int64]
    reach_limited: NDArray[np.bool_]


class PlatformUnreachableError(UnreachableError):
    """A platform pose has legs out of reach; ``legs`` lists them (1-based, thesis numbering)."""

    def __init__(self, message: str, legs: tuple[int, ...], index: int | None = None):
        super().__init__(message, reason="out_of_reach", index=index)
        self.legs = legs


# ----------------------------------------------------------------------------------------------------------
# geometry helpers
# ----------------------------------------------------------------------------------------------------------


def hexagon_from_sides(short: float, long: float, pair_azimuth: ArrayLike) -> Array:
    """Vertices ``(6, 3)`` [m] (z = 0) of a semi-regular hexagon (all angles 120 deg).

    Sides alternate ``short, long, short, long, ...``; the three short sides are centred at the azimuths
    ``pair_azimuth (3,)`` [rad] (ascending, 120 deg apart, counter-clockwise), so vertex 2k and 2k+1 are the
    pair of short side k, in counter-clockwise order. The short-side midpoints lie at the distance
    sqrt(3)/6 (2 long + short) from the centre.
    """
    az = as_array(pair_azimuth, "pair_azimuth", (3,))
    if az.shape != (3,) or not (short > 0 and long > 0):
        raise InvalidInputError(
            f"hexagon_from_sides: need short, long > 0 and 3 azimuths, got {short}, {long}, {az.shape}"
        )
    steps = np.mod(np.diff(np.r_[az, az[0] + 2 * np.pi]), 2 * np.pi)
    if np.any(np.abs(steps - 2 * np.pi / 3) > 1e-9):
        raise InvalidInputError(
            f"hexagon_from_sides: pair azimuths must be 120 deg apart counter-clockwise, "
            f"got {np.degrees(az).tolist()} deg"
        )
    h = math.sqrt(3.0) / 6.0 * (2.0 * long + short)
    P = np.zeros((6, 3))
    for k, psi in enumerate(az):
        m = h * np.array([math.cos(psi), math.sin(psi), 0.0])
        t = np.array([-math.sin(psi), math.cos(psi), 0.0])
        P[2 * k] = m - 0.5 * short * t
        P[2 * k + 1] = m + 0.5 * short * t
    return P


def require_vertical_cranks(params: PlatformParams, where: str) -> None:
    """Raise :class:`InvalidInputError` naming ``where`` unless every crank turns in a vertical plane
    (``crank_perp`` = z): for code written for that reading only."""
    if not np.allclose(params.crank_perp, [0.0, 0.0, 1.0], atol=1e-12):
        raise InvalidInputError(
            f"{where}: supports vertical crank planes only (crank_perp = z); platform "
            f"{params.name!r} has another crank plane"
        )


@lru_cache(maxsize=4)
def _read_toml(path: str) -> dict[str, Any]:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def load_thesis_params(path: str | Path = THESIS_TOML) -> PlatformParams:
    """:class:`PlatformParams` of the thesis's calibrated platform (data file in mm/deg, converted to SI)."""
    return Rss6Platform.thesis(path).params


# ----------------------------------------------------------------------------------------------------------
# the platform
# ----------------------------------------------------------------------------------------------------------


def _pose_input(pose: ArrayLike) -> Array:
    """Cheap validation of a pose ``(..., 6)``: float array with a trailing 6 (finiteness is checked where the
    features are built, naming the index)."""
    if type(pose) is not np.ndarray or pose.dtype != np.float64:
        try:
            pose = np.asarray(pose, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"pose: cannot be read as a float array ({exc})") from None
    if pose.shape[-1:] != (6,):
        raise InvalidInputError(f"pose: expected shape (..., 6), got {pose.shape}")
    return pose


class Rss6Platform:
    """A 6-RSS platform with per-leg geometry (:class:`PlatformParams`).

    Poses are ``(..., 6)`` vectors (x, y, z [m], alpha, beta, gamma [rad]) of F_t^P in F_b; crank angles
    ``theta (..., 6)`` [rad].
    """

    def __init__(self, params: PlatformParams):
        if not isinstance(params, PlatformParams):
            raise InvalidInputError(
                f"Rss6Platform: params must be PlatformParams, got {type(params).__name__}"
            )
        self.params = params
        P = params
        # linear map from the features f = [c (3), R row-major (9), c_k R_kj (9), |c|^2, 1] (23) to
        # [x_i (6), z_i (6), p_i (6)] of the closed-form IK, d_i = c + R t_i - A_i:
        #   x_i = u_i . d_i,  z_i = w_i . d_i,  p_i = (|d_i|^2 + r_i^2 - L_i^2) / (2 r_i),
        #   |d_i|^2 = |c|^2 + 2 c.(R t_i) - 2 c.A_i - 2 A_i.(R t_i) + |t_i|^2 + |A_i|^2.
        M = np.zeros((18, 23))
        for i in range(6):
            t, a, u, w = P.T[i], P.A[i], P.crank_dir[i], P.crank_perp[i]
            for k in range(3):
                M[i, k] = u[k]
                M[i, 3 + 3 * k : 6 + 3 * k] = u[k] * t
                M[6 + i, k] = w[k]
                M[6 + i, 3 + 3 * k : 6 + 3 * k] = w[k] * t
                M[12 + i, k] = -2.0 * a[k]
                M[12 + i, 3 + 3 * k : 6 + 3 * k] = -2.0 * a[k] * t
                M[12 + i, 12 + 3 * k : 15 + 3 * k] = 2.0 * t
            M[i, 22] = -u @ a
            M[6 + i, 22] = -w @ a
            M[12 + i, 21] = 1.0
            M[12 + i, 22] = t @ t + a @ a + P.r[i] ** 2 - P.L[i] ** 2
            M[12 + i] *= 0.5 / P.r[i]
        self._M = M
        self._s = P.branch.copy()
        self._has_offset = bool(np.any(P.theta_offset != 0.0))
        self._coff = np.cos(P.theta_offset)
        self._soff = np.sin(P.theta_offset)
        self._s_col = self._s[:, None]
        self._coff_col, self._soff_col = self._coff[:, None], self._soff[:, None]

    def __repr__(self) -> str:
        return f"Rss6Platform({self.params.name!r}, theta_limit={self.params.theta_limit:.4f} rad)"

    # ------------------------------------------------------------------ construction

    @classmethod
    def thesis(cls, path: str | Path = THESIS_TOML, *, crank_zero_deg: float | None = None) -> Rss6Platform:
        """The calibrated platform of the thesis (Ch. 5) from a data file (default
        ``kinematics/data/rss6_thesis.toml``, vertical crank planes; the horizontal-crank reading is
        :data:`HORIZONTAL_TOML`); ``crank_zero_deg`` overrides the file's crank zero rotation [deg] (for the
        evidence table of ``docs/platform_geometry.md``)."""
        t = dict(_read_toml(str(path)))
        if crank_zero_deg is not None:
            t["crank_zero_deg"] = float(crank_zero_deg)
        mm = 1e-3
        n_off = t.get("theta_offset_rad", [0.0] * 6)
        plane = t.get("crank_plane", "vertical")
        return cls.from_sides(
            L=t["rod_length"] * mm,
            r=t["crank_radius"] * mm,
            a=t["top_short"] * mm,
            b=t["base_long"] * mm,
            c=t["top_long"] * mm,
            d=t["base_short"] * mm,
            base_pair_azimuth=np.radians(t["base_pair_azimuth_deg"]),
            top_pair_azimuth=np.radians(t["top_pair_azimuth_deg"]),
            theta_offset=n_off,
            theta_limit=t["actuator_range_rad"],
            velocity=t["crank_velocity"],
            acceleration=t["crank_acceleration"],
            jerk=t["crank_jerk"],
            name=t.get("name", "rss6_thesis"),
            crank_plane=plane,
            crank_zero_rotation=math.radians(t.get("crank_zero_deg", 0.0)),
            where=str(path),
        )

    @classmethod
    def from_data(cls, name: str) -> Rss6Platform:
        """The platform of the data file ``kinematics/data/<name>.toml`` (``rss6_thesis`` or
        ``rss6_horizontal``)."""
        path = Path(__file__).with_name("data") / f"{name}.toml"
        if not path.is_file():
            raise InvalidInputError(
                f"no platform data file 'kinematics/data/{name}.toml'; known: {', '.join(PLATFORM_FILES)}"
            )
        return cls.thesis(path)

    @classmethod
    def from_sides(
        cls,
        L: float,
        r: float,
        a: float,
        b: float,
        c: float,
        d: float,
        *,
        base_pair_azimuth: ArrayLike = np.radians([270.0, 30.0, 150.0]),
        top_pair_azimuth: ArrayLike = np.radians([210.0, 330.0, 90.0]),
        theta_offset: ArrayLike = np.zeros(6),
        theta_limit: float = 0.9948,
        velocity: float = 1.5,
        acceleration: float = 6.0,
        jerk: float = 60.0,
        name: str = "rss6",
        crank_plane: str = "vertical",
        crank_zero_rotation: float = 0.0,
        where: str = "from_sides",
    ) -> Rss6Platform:
        """Platform from the side lengths [m]: rod L, crank r, top a (short) / c (long), base b (long) /
        d (short).

        Base pairs (A1, A2), (A3, A4), (A5, A6) (side d) centred at ``base_pair_azimuth`` [rad]; top pairs
        (T6, T1), (T2, T3), (T4, T5) (side a) at ``top_pair_azimuth`` [rad]; at theta = 0 crank i points
        along its base pair's side, away from its partner, turned by ``crank_zero_rotation`` [rad] about the
        vertical (counter-clockwise for A1, A3, A5, mirrored for their partners; the data files use 30 deg,
        the pi/6 of Eq. 4-3). ``crank_plane="vertical"``: the crank turns in the
        vertical plane through its base pair (w_i = z, positive theta lifts); ``"horizontal"``: it turns about
        a vertical axis through A_i (w_i = z x u_i, positive theta counter-clockwise seen from above). The
        crank ends at theta = 0, hence the home pose, are the same for both. The IK branch is the one with
        theta = 0 at the home pose ``fk(0)``. The default crank limits are the data file's assumptions.
        """
        if crank_plane not in CRANK_PLANES:
            raise InvalidInputError(
                f"{where}: crank_plane must be one of {list(CRANK_PLANES)}, got {crank_plane!r}"
            )
        for nm, v in (("L", L), ("r", r), ("a", a), ("b", b), ("c", c), ("d", d)):
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"from_sides: {nm} must be a finite length > 0 [m], got {v!r}")
        A = hexagon_from_sides(d, b, base_pair_azimuth)
        T = np.roll(hexagon_from_sides(a, c, top_pair_azimuth), -1, axis=0)  # T6, T1, T2, ... -> T1..T6
        U = np.zeros((6, 3))
        for k in range(3):
            e = A[2 * k] - A[2 * k + 1]
            e /= np.linalg.norm(e)
            U[2 * k], U[2 * k + 1] = e, -e
        if crank_zero_rotation != 0.0:
            cz, sz = math.cos(crank_zero_rotation), math.sin(crank_zero_rotation)
            for i in range(6):
                sgn = 1.0 if i % 2 == 0 else -1.0
                x, y = U[i, 0], U[i, 1]
                U[i, 0], U[i, 1] = cz * x - sgn * sz * y, sgn * sz * x + cz * y
        W = _vertical_crank_perp() if crank_plane == "vertical" else np.cross([0.0, 0.0, 1.0], U)
        return cls.from_geometry(
            A,
            T,
            U,
            np.full(6, r),
            np.full(6, L),
            crank_perp=W,
            theta_offset=theta_offset,
            theta_limit=theta_limit,
            velocity=velocity,
            acceleration=acceleration,
            jerk=jerk,
            name=name,
        )

    @classmethod
    def from_geometry(
        cls,
        A: ArrayLike,
        T: ArrayLike,
        crank_dir: ArrayLike,
        r: ArrayLike,
        L: ArrayLike,
        *,
        theta_offset: ArrayLike = np.zeros(6),
        branch: ArrayLike | None = None,
        crank_perp: ArrayLike | None = None,
        **limits: Any,
    ) -> Rss6Platform:
        """Platform from per-leg arrays (see :class:`PlatformParams`); ``branch=None`` picks, per leg, the
        IK branch on which theta = 0 at the home pose fk(0) (the calibration helper's entry point);
        ``crank_perp=None`` = vertical crank planes."""
        s = np.ones(6) if branch is None else branch
        p = PlatformParams(
            A=np.asarray(A, dtype=float),
            T=np.asarray(T, dtype=float),
            crank_dir=np.asarray(crank_dir, dtype=float),
            r=np.asarray(r, dtype=float),
            L=np.asarray(L, dtype=float),
            crank_perp=_vertical_crank_perp() if crank_perp is None else np.asarray(crank_perp, dtype=float),
            theta_offset=np.asarray(theta_offset, dtype=float),
            branch=np.asarray(s, dtype=float),
            **limits,
        )
        plat = cls(p)
        if branch is not None:
            return plat
        home = plat.home_pose
        X, _ = plat._legs_one(home)
        phi = plat.params.theta_offset  # theta = 0
        bdiag = X[6:12] * np.cos(phi) - X[:6] * np.sin(phi)  # z cos(phi) - x sin(phi) = -s sqrt(D)
        if np.any(np.abs(bdiag) < 1e-9):
            legs = (np.flatnonzero(np.abs(bdiag) < 1e-9) + 1).tolist()
            raise InvalidInputError(
                f"from_geometry: leg(s) {legs} singular at theta = 0 (rod tangent to the "
                "crank circle): branch undefined"
            )
        s = np.where(bdiag > 0, -1.0, 1.0)
        out = cls(p.replace(branch=s))
        out.__dict__["home_pose"] = home
        return out

    # ------------------------------------------------------------------ internals
    #
    # The IK works leg-major: X = M f with the features f (23,) of one pose or (23, N) of N poses gives
    # [x; z; p] (18,) or (18, N); everything per leg is then (6,) or (6, N). Public results are pose-major.

    @staticmethod
    def _features_one(pose: Array) -> Array:
        """Features ``(23,)`` = [c, R row-major, c_k R_kj, |c|^2, 1] of one pose ``(6,)`` (checks that it is
        finite)."""
        x, y, z, a, b, g = pose.tolist()
        if not math.isfinite(x + y + z + a + b + g):
            check_finite(pose, "pose")
        ca, sa, cb, sb, cg, sg = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(g), math.sin(g)
        r00, r01, r02 = ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg
        r10, r11, r12 = sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg
        r20, r21, r22 = -sb, cb * sg, cb * cg
        return np.array(
            [
                x,
                y,
                z,
                r00,
                r01,
                r02,
                r10,
                r11,
                r12,
                r20,
                r21,
                r22,
                x * r00,
                x * r01,
                x * r02,
                y * r10,
                y * r11,
                y * r12,
                z * r20,
                z * r21,
                z * r22,
                x * x + y * y + z * z,
                1.0,
            ]
        )

    @staticmethod
    def _features_many(flat: Array) -> Array:
        """Features ``(23, N)`` of poses ``(N, 6)`` (finite, checked by the caller)."""
        Pt = np.ascontiguousarray(flat.T)
        n = Pt.shape[1]
        F = np.empty((23, n))
        ca, sa, cb, sb = np.cos(Pt[3]), np.sin(Pt[3]), np.cos(Pt[4]), np.sin(Pt[4])
        cg, sg = np.cos(Pt[5]), np.sin(Pt[5])
        F[:3] = Pt[:3]
        sbsg, sbcg = sb * sg, sb * cg
        F[3] = ca * cb
        F[4] = ca * sbsg - sa * cg
        F[5] = ca * sbcg + sa * sg
        F[6] = sa * cb
        F[7] = sa * sbsg + ca * cg
        F[8] = sa * sbcg - ca * sg
        F[9] = -sb
        F[10] = cb * sg
        F[11] = cb * cg
        np.multiply(F[3:12].reshape(3, 3, n), Pt[:3, None, :], out=F[12:21].reshape(3, 3, n))
        F[21] = Pt[0] * Pt[0] + Pt[1] * Pt[1] + Pt[2] * Pt[2]
        F[22] = 1.0
        return F

    def _legs_one(self, pose: Array) -> tuple[Array, Array]:
        """Leg-major ``X = [x; z; p]`` (18,) and the discriminants ``D`` (6,) of one pose ``(6,)``."""
        X = self._M @ self._features_one(pose)
        Y = X * X
        return X, Y[:6] + Y[6:12] - Y[12:]

    def _ik_many(self, pose: Array) -> tuple[Array, Array, Array]:
        """Pose-major theta, D and sqrt(max(D, 0)), each ``(..., 6)``, of poses ``(..., 6)``.

        Works in blocks of ``_BLOCK`` poses so that the temporaries stay in cache (5-8x faster on 1e5 poses
        than one pass). theta is meaningless where D < 0.
        """
        check_finite(pose, "pose")
        flat = pose.reshape(-1, 6)
        n = flat.shape[0]
        theta, D, sq = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
        for a in range(0, n, _BLOCK):
            X = self._M @ self._features_many(flat[a : a + _BLOCK])
            Y = X * X
            Db = Y[:6] + Y[6:12] - Y[12:]
            sqb = np.sqrt(np.maximum(Db, 0.0))
            theta[a : a + _BLOCK] = self._phi_to_theta(X, sqb).T
            D[a : a + _BLOCK] = Db.T
            sq[a : a + _BLOCK] = sqb.T
        return theta.reshape(pose.shape), D.reshape(pose.shape), sq.reshape(pose.shape)

    def _phi_to_theta(self, X: Array, sq: Array) -> Array:
        """Leg-major crank angles theta from ``X`` and ``sqrt(D)`` (Eq. 3-8..3-10 with the branch s_i)."""
        XZ: Array
        if X.ndim == 1:
            XZ, s, co, so = X[:12].reshape(2, 6), self._s, self._coff, self._soff
        else:
            XZ, s, co, so = X[:12].reshape(2, 6, -1), self._s_col, self._coff_col, self._soff_col
        V = XZ * X[12:]  # [p x; p z]
        U = XZ * (s * sq)  # [s x sqrt(D); s z sqrt(D)]
        S = V[1] + U[0]  # ~ sin(phi)
        C = V[0] - U[1]  # ~ cos(phi)
        if self._has_offset:  # theta = phi - offset, wrapped into (-pi, pi]
            S, C = S * co - C * so, C * co + S * so
        return np.arctan2(S, C)

    def _raise_unreachable(self, D: Array) -> None:
        """Raise for pose-major discriminants ``D (..., 6)`` with a negative entry."""
        bad = D < 0.0
        if D.ndim == 1:
            legs = tuple(int(i) + 1 for i in np.flatnonzero(bad))
            raise PlatformUnreachableError(
                f"pose: leg(s) {list(legs)} out of reach (x^2 + z^2 - p^2 = "
                f"{[float(f'{v:.3g}') for v in D[bad]]} m^2 < 0)",
                legs=legs,
                index=None,
            )
        flat = bad.reshape(-1, 6)
        rows = np.flatnonzero(flat.any(axis=1))
        k = int(rows[0])
        legs = tuple(int(i) + 1 for i in np.flatnonzero(flat[k]))
        midx = np.unravel_index(k, D.shape[:-1])
        raise PlatformUnreachableError(
            f"pose[{', '.join(str(int(i)) for i in midx)}] (flat index {k}): leg(s) {list(legs)} out of "
            f"reach; {len(rows)} of {flat.shape[0]} poses unreachable",
            legs=legs,
            index=k,
        )

    def _ik_full(self, pose: Array) -> tuple[Array, Array]:
        """Pose-major theta and sqrt(D) of reachable poses (raises if a leg is out of reach)."""
        if pose.ndim == 1:
            X, D = self._legs_one(pose)
            if min(D.tolist()) < 0.0:
                self._raise_unreachable(D)
            sq = np.sqrt(D)
            return self._phi_to_theta(X, sq), sq
        theta, D, sq = self._ik_many(pose)
        if D.size and D.min() < 0.0:
            self._raise_unreachable(D)
        return theta, sq

    def _crank_points(self, theta: Array) -> Array:
        """Crank ends ``B (..., 6, 3)`` [m] in F_b for ``theta (..., 6)``."""
        P = self.params
        phi = theta + P.theta_offset
        return (
            P.A + (P.r * np.cos(phi))[..., None] * P.crank_dir + (P.r * np.sin(phi))[..., None] * P.crank_perp
        )

    def _rotation(self, pose: Array) -> Array:
        """``R (..., 3, 3)`` of poses ``(..., 6)`` (checks finiteness)."""
        if pose.ndim == 1:
            return self._features_one(pose)[3:12].reshape(3, 3)
        check_finite(pose, "pose")
        return matrix_from_euler_zyx(pose[..., 3], pose[..., 4], pose[..., 5])

    def _top_points(self, pose: Array) -> tuple[Array, Array]:
        """``T_i^b (..., 6, 3)`` [m] in F_b and ``R t_i (..., 6, 3)`` of poses ``(..., 6)``."""
        Rt = self._rotation(pose) @ self.params.T.T  # (..., 3, 6)
        Rt = np.swapaxes(Rt, -1, -2)
        return Rt + pose[..., None, :3], Rt

    # ------------------------------------------------------------------ inverse kinematics

    def ik(self, pose: ArrayLike) -> Array:
        """Crank angles ``theta (..., 6)`` [rad] of poses ``(..., 6)`` (closed form, ``params.branch``).

        Raises :class:`PlatformUnreachableError` (an :class:`UnreachableError`) naming the legs (1-based) and
        the pose index if a leg's discriminant x^2 + z^2 - p^2 < 0; :class:`InvalidInputError` on a bad shape
        or a non-finite value. Does not check the actuator range (see :meth:`in_actuator_range`).
        """
        pose = _pose_input(pose)
        if pose.ndim == 1:
            X, D = self._legs_one(pose)
            if min(D.tolist()) < 0.0:
                self._raise_unreachable(D)
            return self._phi_to_theta(X, np.sqrt(D))
        theta, D, _ = self._ik_many(pose)
        if D.size and D.min() < 0.0:
            self._raise_unreachable(D)
        return theta

    def ik_detail(self, pose: ArrayLike) -> IkResult:
        """Like :meth:`ik` without raising on unreachable legs: theta (NaN there), reachable mask and
        discriminant, each ``(..., 6)``."""
        pose = _pose_input(pose)
        if pose.ndim == 1:
            X, D = self._legs_one(pose)
            theta = self._phi_to_theta(X, np.sqrt(np.maximum(D, 0.0)))
        else:
            theta, D, _ = self._ik_many(pose)
        ok = D >= 0.0
        theta[~ok] = np.nan
        return IkResult(theta, ok, D)

    def in_actuator_range(self, theta: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """``(...,)`` bool: every crank within ``|theta_i| <= theta_limit - margin`` [rad] (NaN -> False)."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape[-1:] != (6,):
            raise InvalidInputError(f"theta: expected shape (..., 6), got {theta.shape}")
        return np.all(np.abs(theta) <= self.params.theta_limit - margin, axis=-1)

    # ------------------------------------------------------------------ forward kinematics

    @cached_property
    def home_pose(self) -> Array:
        """``(6,)`` pose with all cranks at theta = 0 (computed: fk(0) from a geometric guess)."""
        P = self.params
        B = self._crank_points(np.zeros(6))
        horiz = np.linalg.norm((B - P.T)[:, :2], axis=1)
        if np.any(horiz >= P.L):
            raise InvalidInputError("PlatformParams: rods too short to assemble at theta = 0")
        z0 = float(np.mean(B[:, 2] - P.T[:, 2] + np.sqrt(P.L**2 - horiz**2)))
        res = self.fk_detail(np.zeros(6), guess=np.array([0.0, 0.0, z0, 0.0, 0.0, 0.0]), max_iter=50)
        if not bool(res.converged):
            raise ConvergenceError("home_pose: fk(0) did not converge", res)
        pose = res.pose.copy()
        pose.setflags(write=False)
        return pose

    def loop_residual(self, pose: ArrayLike, theta: ArrayLike) -> Array:
        """``(..., 6)`` [m] loop-closure residuals ``|T_i^b(pose) - B_i(theta)| - L_i``."""
        pose = _pose_input(pose)
        theta = as_array(theta, "theta", (6,))
        Tb, _ = self._top_points(pose)
        B = self._crank_points(theta)
        return np.linalg.norm(Tb - B, axis=-1) - self.params.L

    def fk_detail(
        self, theta: ArrayLike, guess: ArrayLike | None = None, *, tol: float = 1e-12, max_iter: int = 30
    ) -> FkResult:
        """Numerical FK (§3.2.2) of ``theta (..., 6)`` [rad] from ``guess`` (``(6,)`` or ``(..., 6)``,
        default :attr:`home_pose`), without raising on non-convergence.

        Levenberg-Marquardt (damping 0 = Newton while the residual drops) on the 6 closures
        ``f_i = (|T_i - B_i|^2 - L_i^2) / (2 L_i)`` with the analytic Jacobian ``A / L`` w.r.t. the twist
        ``[dc; dw]``; the rotation is updated on SO(3), ``R <- exp(dw) R``. ``tol`` [m] on
        max_i | |T_i - B_i| - L_i |.
        """
        theta = as_array(theta, "theta", (6,))
        batch = theta.shape[:-1]
        g = self.home_pose if guess is None else as_array(guess, "guess", (6,))
        if g.shape[:-1] != batch:
            try:
                g = np.broadcast_to(g, batch + (6,))
            except ValueError:
                msg = f"guess: shape {g.shape} does not match theta {theta.shape}"
                raise InvalidInputError(msg) from None
        if not (tol > 0 and max_iter >= 1):
            raise InvalidInputError(f"fk: need tol > 0 and max_iter >= 1, got {tol}, {max_iter}")
        if batch == ():
            return self._fk_one(theta, np.asarray(g, dtype=float), tol, max_iter)
        P = self.params
        B = self._crank_points(theta)
        c = np.array(g[..., :3], dtype=float)
        R = T_from_pose(g)[..., :3, :3]
        invL = 1.0 / P.L

        def evaluate(c: Array, R: Array) -> tuple[Array, Array, Array]:
            Rt = np.einsum("...kj,ij->...ik", R, P.T)
            e = Rt + c[..., None, :] - B  # T_i - B_i
            n2 = np.einsum("...ij,...ij->...i", e, e)
            f = 0.5 * (n2 - P.L**2) * invL
            res = np.max(np.abs(np.sqrt(n2) - P.L), axis=-1)
            return f, np.concatenate([e, np.cross(Rt, e)], axis=-1), res  # J = A / L (rows scaled below)

        f, Araw, res = evaluate(c, R)
        det0 = np.sign(np.linalg.det(Araw))
        lam = np.zeros(batch)
        iters = np.zeros(batch, dtype=np.int64)
        active = res > tol
        for _ in range(max_iter):
            if not np.any(active):
                break
            J = Araw * invL[:, None]
            JT = np.swapaxes(J, -1, -2)
            H = JT @ J
            dH = np.diagonal(H, axis1=-2, axis2=-1)
            H = H + (lam[..., None] * (dH + 1e-12))[..., None] * np.eye(6)  # LM: H + lam (diag(H) + eps)
            xi = -np.linalg.solve(H, (JT @ f[..., None]))[..., 0]
            xi = np.where(active[..., None], xi, 0.0)
            c_new = c + xi[..., :3]
            R_new = so3_exp(xi[..., 3:]) @ R
            f_new, A_new, res_new = evaluate(c_new, R_new)
            better = active & (np.sum(f_new**2, -1) < np.sum(f**2, -1))
            iters = iters + active
            bm = better[..., None]
            c = np.where(bm, c_new, c)
            R = np.where(bm[..., None], R_new, R)
            f = np.where(bm, f_new, f)
            Araw = np.where(bm[..., None], A_new, Araw)
            res = np.where(better, res_new, res)
            lam = np.where(better, np.where(lam > 1e-6, lam * 0.1, 0.0), np.maximum(lam * 10.0, 1e-3))
            active = (res > tol) & (lam < 1e12)
        pose = np.concatenate([c, euler_zyx_from_matrix(R)], axis=-1)
        same_mode = np.sign(np.linalg.det(Araw)) == det0
        return FkResult(pose, iters, res, (res <= tol) & same_mode)

    def _fk_one(self, theta: Array, guess: Array, tol: float, max_iter: int) -> FkResult:
        """Single-pose FK (same method as the batched loop, without the batch bookkeeping)."""
        P = self.params
        BT = self._crank_points(theta).T  # (3, 6)
        TT, L = P.T.T, P.L
        invL = 1.0 / L
        L2 = L * L

        def evaluate(c: Array, R: Array) -> tuple[Array, Array, float]:
            Rt = R @ TT  # (3, 6) R t_i
            e = Rt + (c[:, None] - BT)  # (3, 6) T_i - B_i
            n2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
            JT = np.empty((6, 6))  # rows: twist components
            JT[:3] = e
            JT[3] = Rt[1] * e[2] - Rt[2] * e[1]  # (R t_i) x (T_i - B_i)
            JT[4] = Rt[2] * e[0] - Rt[0] * e[2]
            JT[5] = Rt[0] * e[1] - Rt[1] * e[0]
            JT *= invL
            return (n2 - L2) * (0.5 * invL), JT.T, float(np.max(np.abs(np.sqrt(n2) - L)))

        c = guess[:3].copy()
        R = self._features_one(guess)[3:12].reshape(3, 3)
        f, J, res = evaluate(c, R)
        det0 = np.linalg.det(J) > 0.0
        lam, it = 0.0, 0
        while res > tol and it < max_iter and lam < 1e12:
            it += 1
            if lam == 0.0:
                xi = np.linalg.solve(J, -f)
            else:
                H = J.T @ J
                H[np.diag_indices(6)] *= 1.0 + lam
                H[np.diag_indices(6)] += lam * 1e-12
                xi = np.linalg.solve(H, -(J.T @ f))
            c_new = c + xi[:3]
            R_new = so3_exp_one(*xi[3:].tolist()) @ R
            f_new, J_new, res_new = evaluate(c_new, R_new)
            if f_new @ f_new < f @ f:
                c, R, f, J, res = c_new, R_new, f_new, J_new, res_new
                lam = lam * 0.1 if lam > 1e-6 else 0.0
            else:
                lam = max(lam * 10.0, 1e-3)
        pose = np.concatenate([c, euler_zyx_from_matrix(R)])
        ok = res <= tol and (np.linalg.det(J) > 0.0) == det0
        return FkResult(pose, np.int64(it), np.float64(res), np.bool_(ok))

    def fk(
        self, theta: ArrayLike, guess: ArrayLike | None = None, *, tol: float = 1e-12, max_iter: int = 30
    ) -> Array:
        """Pose ``(..., 6)`` of crank angles ``theta (..., 6)`` [rad] (see :meth:`fk_detail`).

        Raises :class:`ConvergenceError` (``.result`` = the :class:`FkResult` with the last iterate) if any
        element does not converge or lands on another assembly mode than its guess.
        """
        res = self.fk_detail(theta, guess, tol=tol, max_iter=max_iter)
        if not np.all(res.converged):
            bad = np.flatnonzero(~np.atleast_1d(res.converged))
            k = int(bad[0])
            rr = float(np.atleast_1d(res.residual)[k])
            raise ConvergenceError(
                f"fk: no convergence for {len(bad)} element(s), first at flat index {k} "
                f"(residual {rr:.3g} m after {int(np.atleast_1d(res.iterations)[k])} iterations)",
                res,
            )
        return res.pose

    # ------------------------------------------------------------------ velocity

    def jacobians(self, pose: ArrayLike) -> PlatformJacobians:
        """Eq. 4-17/4-18: ``A (..., 6, 6)``, ``B (..., 6, 6)`` with ``A v = B theta_dot`` at poses
        ``(..., 6)``, ``v = [c_dot; omega]`` in F_b. Raises like :meth:`ik` if the pose is unreachable."""
        pose = _pose_input(pose)
        theta, sq = self._ik_full(pose)
        Tb, Rt = self._top_points(pose)
        Bp = self._crank_points(theta)
        e = Tb - Bp
        A = np.concatenate([e, np.cross(Rt, e)], axis=-1)
        Bm = np.zeros(A.shape)
        idx = np.arange(6)
        Bm[..., idx, idx] = -self._s * self.params.r * sq
        return PlatformJacobians(A, Bm)

    def theta_jacobian(self, pose: ArrayLike) -> Array:
        """``d theta / d pose (..., 6, 6)`` w.r.t. the pose vector (x, y, z, alpha, beta, gamma):
        ``B^-1 A diag(I, E(alpha, beta))`` (see :func:`euler_zyx_rate_matrix`). Infinite near B singular."""
        pose = _pose_input(pose)
        A, Bm = self.jacobians(pose)
        b = np.diagonal(Bm, axis1=-2, axis2=-1)
        J = A / b[..., None]
        E = euler_zyx_rate_matrix(pose)
        J[..., 3:] = J[..., 3:] @ E
        return J

    # ------------------------------------------------------------------ helpers

    def T_base_top(self, pose: ArrayLike) -> Array:
        """Homogeneous ``(..., 4, 4)`` pose of F_t^P in F_b."""
        return T_from_pose(pose)

    def joint_points(self, pose: ArrayLike, theta: ArrayLike) -> JointPoints:
        """Joint centres A_i, B_i(theta), T_i(pose) in F_b, each ``(..., 6, 3)`` [m]."""
        pose = _pose_input(pose)
        theta = as_array(theta, "theta", (6,))
        Tb, _ = self._top_points(pose)
        B = self._crank_points(theta)
        batch = np.broadcast_shapes(pose.shape[:-1], theta.shape[:-1])
        return JointPoints(
            np.broadcast_to(self.params.A, batch + (6, 3)),
            np.broadcast_to(B, batch + (6, 3)),
            np.broadcast_to(Tb, batch + (6, 3)),
        )


# ----------------------------------------------------------------------------------------------------------
# reach
# ----------------------------------------------------------------------------------------------------------


def reach_ranges(platform: Rss6Platform, *, margin: float = 0.0, xtol: float = 1e-11) -> ReachRanges:
    """Largest excursions from :attr:`Rss6Platform.home_pose` along each pose coordinate (the others held at
    home, i.e. at home orientation for x, y, z) such that every leg stays reachable and inside
    ``|theta_i| <= theta_limit - margin`` along the whole segment from home.

    The first infeasible point is bracketed by a scan (1 mm / 0.1 deg steps) and then bisected to ``xtol``
    [m or rad]; the returned excursion is the feasible end of the final bracket. (Bisection, not Brent: the
    feasibility margin jumps where a leg loses reach.)
    """
    home = platform.home_pose
    lim = platform.params.theta_limit - margin

    def feasible(k: int, s: Array) -> NDArray[np.bool_]:
        poses = np.repeat(home[None], len(s), axis=0)
        poses[:, k] += s
        th, ok, _ = platform.ik_detail(poses)
        return ok.all(-1) & np.all(np.abs(np.where(ok, th, 0.0)) <= lim, axis=-1)

    if not feasible(0, np.zeros(1))[0]:
        raise InvalidInputError("reach_ranges: the home pose is outside the actuator range (margin too big?)")
    lower, upper = np.zeros(6), np.zeros(6)
    leg = np.zeros((2, 6), dtype=np.int64)
    reach = np.zeros((2, 6), dtype=bool)
    for k in range(6):
        step, smax = (1e-3, 0.5) if k < 3 else (math.radians(0.1), math.radians(45.0))
        grid = np.arange(step, smax + step / 2, step)
        for j, sgn in enumerate((-1.0, 1.0)):
            ok = feasible(k, sgn * grid)
            if ok.all():
                lo, hi = grid[-1], None
            else:
                i = int(np.argmin(ok))
                lo, hi = (grid[i - 1] if i > 0 else 0.0), grid[i]
                while hi - lo > xtol:
                    mid = 0.5 * (lo + hi)
                    if feasible(k, np.array([sgn * mid]))[0]:
                        lo = mid
                    else:
                        hi = mid
            (lower if sgn < 0 else upper)[k] = sgn * lo
            if hi is not None:  # who stops it: look just outside
                out = home.copy()
                out[k] += sgn * hi
                det = platform.ik_detail(out)
                if not det.reachable.all():
                    reach[j, k] = True
                    leg[j, k] = int(np.argmin(det.discriminant))
                else:
                    leg[j, k] = int(np.argmax(np.abs(det.theta)))
    return ReachRanges(lower, upper, leg, reach)
