"""The job-file schema (pydantic): what a planning job may say, with units and allowed ranges.

A job file is TOML. Lengths are in the file's ``unit`` (``"mm"``, the default, or ``"m"``), angles in
degrees, speeds in length units per second; after validation every value is SI (m, rad, s).
Layout (every table but ``[mandrel]`` and ``[[plies]]`` may be left out)::

    name = "demo"                 # optional; default: the file's stem
    unit = "mm"
    [cell]       name = "default" | file = "my_cell.toml"
    [mandrel]    kind = "yshape" | "cylinder" | ... | "mesh", its dimensions, placement = [x, y, z, a, b, c]
    [[plies]]    name, angle, path, tows, tow_width, r_min, courses, first_course, branches, region,
                 direction, step (courses are offset by the course width, tows x tow_width)
    [decomposition]  method = "rule" | "nlp", max_iter, grid_step, clearance, clearance_pairs,
                 [decomposition.weights] smooth, excursion, limits
    [timing]     layup_speed, dt
    [outputs]    formats = ["csv", "json", "fanuc-ls", "urdf"], report = true, figures = true
    truth = "calibrated" | "uncalibrated"   # the world `coafp simulate` runs the job's plans in (top level)

Validation context (``model_validate(data, context=...)``): ``length_scale`` [m per file unit] and
``base_dir`` (the job file's folder, for relative paths).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    ValidationInfo,
    field_validator,
)
from pydantic_core import PydanticCustomError

from ..plan import CONTROL_PERIOD

__all__ = [
    "JobSpec", "CellSpec", "PlySpec", "DecompositionSpec", "WeightsSpec", "TimingSpec", "OutputsSpec",
    "MandrelSpec", "MANDREL_KINDS", "PATH_KINDS", "EXPORT_FORMATS", "MESH_SUFFIXES", "MODELS_BY_TABLE",
    "PlaneSpec", "CylinderSpec", "ConeSpec", "SphereSpec", "BowlSpec", "TorusSpec", "YShapeSpec", "MeshSpec",
    "ROBOT_BODIES", "PLATFORM_BODIES", "CLEARANCE_BODIES", "MIN_STEP_MM", "MIN_LAYUP_SPEED_MM_S", "MIN_DT",
    "CONTROL_PERIOD_S",
]

PATH_KINDS = ("constant_angle", "geodesic", "plane_intersection", "curvature_limited")
ExportFormat = Literal["csv", "json", "fanuc-ls", "urdf"]
EXPORT_FORMATS: tuple[ExportFormat, ...] = ("csv", "json", "fanuc-ls", "urdf")
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb")
#: collision bodies of :meth:`constraints.collision.CollisionModel.default` a clearance pair may name: one of
#: the robot side against one of the platform side (``mandrel``: the job's mandrel as a closed solid)
ClearanceBody = Literal["head", "bracket", "flange", "forearm", "top", "spindle", "chuck", "mandrel"]
CLEARANCE_BODIES: tuple[str, ...] = get_args(ClearanceBody)
ROBOT_BODIES, PLATFORM_BODIES = CLEARANCE_BODIES[:4], CLEARANCE_BODIES[4:]


#: [mm] the finest waypoint spacing a ply may ask for (assumption: a tenth of a millimetre is finer than the
#: placement head's repeatability and keeps a metre-long course at 10 000 waypoints)
MIN_STEP_MM = 0.1
#: [mm/s] the slowest lay-up speed a job may ask for (assumption: slower than any AFP head runs; a typo
#: such as 0.0001 would otherwise ask for billions of 8 ms samples)
MIN_LAYUP_SPEED_MM_S = 1.0
#: [s] the controller's path-update period (:data:`planner.plan.CONTROL_PERIOD`): the coarsest plan
#: sample period
CONTROL_PERIOD_S = CONTROL_PERIOD
#: [s] the finest plan sample period (assumption: 1 ms, an eighth of the controller period)
MIN_DT = 1e-3


# ------------------------------------------------------------------------------------------------ units
def _unit_name(info: ValidationInfo) -> tuple[float, str]:
    scale = float((info.context or {}).get("length_scale", 1e-3))
    return scale, ("mm" if abs(scale - 1e-3) < 1e-15 else "m" if scale == 1.0 else f"x{scale:g} m")


def _fmt(x: float) -> str:
    return f"{x:g}"


def _range_text(lo: float | None, hi: float | None, lo_open: bool, unit: str) -> str:
    if lo is not None and hi is not None:
        return f"{'>' if lo_open else '>='} {_fmt(lo)} and <= {_fmt(hi)} {unit}".rstrip()
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_fmt(lo)} {unit}".rstrip()
    assert hi is not None, "a range has at least one end"
    return f"<= {_fmt(hi)} {unit}".rstrip()


def _check_range(
    v: float, lo: float | None, hi: float | None, lo_open: bool, shown: tuple, unit: str
) -> None:
    if (
        not math.isfinite(v)
        or (lo is not None and (v <= lo if lo_open else v < lo))
        or (hi is not None and v > hi)
    ):
        raise PydanticCustomError(
            "out_of_range",
            "{value} is out of range; allowed: {allowed}",
            {"value": shown[0], "allowed": _range_text(shown[1], shown[2], lo_open, unit)},
        )


def Length(
    lo_mm: float | None = 0.0, hi_mm: float | None = None, lo_open: bool = True, per: str = ""
) -> AfterValidator:
    """The validator of a length field, ``Annotated[float, Length(...)]`` (``per="/s"``: a speed): the value
    in the file's unit, checked against ``(lo_mm, hi_mm]`` [mm], returned in [m]."""

    def conv(v: float, info: ValidationInfo) -> float:
        scale, unit = _unit_name(info)
        unit += per
        m = v * scale
        to_file = 1e-3 / scale
        _check_range(
            m,
            None if lo_mm is None else lo_mm * 1e-3,
            None if hi_mm is None else hi_mm * 1e-3,
            lo_open,
            (_fmt(v), None if lo_mm is None else lo_mm * to_file, None if hi_mm is None else hi_mm * to_file),
            unit,
        )
        return m

    return AfterValidator(conv)


def Angle(lo_deg: float, hi_deg: float) -> AfterValidator:
    """The validator of an angle field, ``Annotated[float, Angle(...)]``: [deg] in the file, checked against
    ``[lo_deg, hi_deg]`` and returned in [rad]."""

    def conv(v: float) -> float:
        _check_range(v, lo_deg, hi_deg, False, (_fmt(v), lo_deg, hi_deg), "deg")
        return math.radians(v)

    return AfterValidator(conv)


def Number(lo: float | None, hi: float | None, lo_open: bool = False, unit: str = "") -> AfterValidator:
    """The validator of a unitless (or already SI) number, ``Annotated[float, Number(...)]``, checked against
    a range."""

    def check(v: float) -> float:
        _check_range(v, lo, hi, lo_open, (_fmt(v), lo, hi), unit)
        return v

    return AfterValidator(check)


def IntRange(lo: int, hi: int) -> AfterValidator:
    """The validator of an integer in ``[lo, hi]``, ``Annotated[int, IntRange(...)]``."""

    def check(v: int) -> int:
        if not lo <= v <= hi:
            raise PydanticCustomError(
                "out_of_range",
                "{value} is out of range; allowed: {allowed}",
                {"value": v, "allowed": f"{lo} … {hi}"},
            )
        return v

    return AfterValidator(check)


def _placement(v: list[float], info: ValidationInfo) -> list[float]:
    scale, _ = _unit_name(info)
    if len(v) != 6:
        raise PydanticCustomError(
            "wrong_length",
            "expected 6 numbers [x, y, z, alpha, beta, gamma] "
            "(lengths in the file unit, angles in deg), got {n}",
            {"n": len(v)},
        )
    if not all(math.isfinite(x) for x in v):
        raise PydanticCustomError("not_finite", "values must be finite numbers")
    return [x * scale for x in v[:3]] + [math.radians(x) for x in v[3:]]


Placement = Annotated[list[float], AfterValidator(_placement)]
_ZERO_PLACEMENT = [0.0] * 6


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# ------------------------------------------------------------------------------------------------ cell
class CellSpec(_Spec):
    """The cell: a built-in layout of ``kinematics/data/cells.toml`` (``name``) or a cell file (``file``)."""

    name: str = "default"
    file: str | None = None

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        from kinematics.params import load_data

        known = sorted(load_data("cells"))
        if v not in known:
            raise PydanticCustomError(
                "unknown_cell",
                "'{value}' is not a built-in cell; allowed values: {allowed}",
                {"value": v, "allowed": ", ".join(known)},
            )
        return v

    @field_validator("file")
    @classmethod
    def _exists(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None:
            return v
        p = _resolve(v, info)
        if not p.is_file():
            raise PydanticCustomError("file_not_found", "cell file not found: {path}", {"path": str(p)})
        if p.suffix.lower() != ".toml":
            raise PydanticCustomError(
                "bad_suffix", "cell file must be a .toml file, got {path}", {"path": str(p)}
            )
        return str(p)


def _resolve(v: str, info: ValidationInfo) -> Path:
    base = Path((info.context or {}).get("base_dir", "."))
    p = Path(v).expanduser()
    return p if p.is_absolute() else (base / p)


# ------------------------------------------------------------------------------------------------ mandrels
class _MandrelBase(_Spec):
    placement: Placement = Field(default=_ZERO_PLACEMENT, validate_default=False)
    """Pose of the mandrel geometry in the mandrel (chuck) frame: x, y, z [m], α, β, γ [rad] (Eq. 5-3)."""


class PlaneSpec(_MandrelBase):
    """A flat rectangle |x| <= size_x / 2, |y| <= size_y / 2 in z = 0 of its frame, normal +z."""

    kind: Literal["plane"]
    size_x: Annotated[float, Length(0.0, 5000.0)] = 0.3
    size_y: Annotated[float, Length(0.0, 5000.0)] = 0.3


class CylinderSpec(_MandrelBase):
    """A cylinder about the z axis of its frame, from z = 0 to ``length``."""

    kind: Literal["cylinder"]
    radius: Annotated[float, Length(0.0, 2000.0)]
    length: Annotated[float, Length(0.0, 5000.0)]


class ConeSpec(_MandrelBase):
    """A truncated cone about z: ``radius_start`` at z = 0, ``radius_end`` at z = ``length``."""

    kind: Literal["cone"]
    radius_start: Annotated[float, Length(0.0, 2000.0, lo_open=False)]
    radius_end: Annotated[float, Length(0.0, 2000.0, lo_open=False)]
    length: Annotated[float, Length(0.0, 5000.0)]


class SphereSpec(_MandrelBase):
    """A sphere of ``radius`` resting on the frame origin (centre at (0, 0, radius), axis z)."""

    kind: Literal["sphere"]
    radius: Annotated[float, Length(0.0, 2000.0)]


class BowlSpec(_MandrelBase):
    """The bowl of the thesis's §3.4: flat rim, fillet, spherical shell of base radius R (default depth R)."""

    kind: Literal["bowl"]
    radius: Annotated[float, Length(0.0, 2000.0)] = 0.062
    rim_width: Annotated[float, Length(0.0, 2000.0)] = 0.03
    depth: Annotated[float, Length(0.0, 2000.0)] | None = None
    fillet: Annotated[float, Length(0.0, 2000.0, lo_open=False)] = 0.008


class TorusSpec(_MandrelBase):
    """A torus about z: ``major_radius`` to the tube's centre, ``minor_radius`` of the tube."""

    kind: Literal["torus"]
    major_radius: Annotated[float, Length(0.0, 2000.0)]
    minor_radius: Annotated[float, Length(0.0, 2000.0)]


class YShapeSpec(_MandrelBase):
    """The Y-shape of the thesis's experiments: branches A (trunk, along -z to z = 0), B and C of one
    radius."""

    kind: Literal["yshape"]
    radius: Annotated[float, Length(0.0, 1000.0)] = 0.05
    length_a: Annotated[float, Length(0.0, 3000.0)] = 0.25
    length_b: Annotated[float, Length(0.0, 3000.0)] = 0.22
    length_c: Annotated[float, Length(0.0, 3000.0)] = 0.22
    arm_angle: Annotated[float, Angle(20.0, 90.0)] = math.radians(60.0)
    """Angle of branches B and C from +z [rad] (file: deg)."""
    blend: Annotated[float, Length(0.0, 1000.0)] = 0.02


class MeshSpec(_MandrelBase):
    """A triangle mesh file (STL/OBJ/PLY/OFF/GLB); ``mesh_unit`` is the unit the mesh file's numbers are
    in."""

    kind: Literal["mesh"]
    path: str
    mesh_unit: Literal["mm", "m"] = "mm"
    flip_normals: bool = False

    @field_validator("path")
    @classmethod
    def _mesh_exists(cls, v: str, info: ValidationInfo) -> str:
        p = _resolve(v, info)
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise PydanticCustomError(
                "bad_suffix",
                "mesh file {path} has an unsupported type; allowed: {allowed}",
                {"path": str(p), "allowed": ", ".join(MESH_SUFFIXES)},
            )
        if not p.is_file():
            raise PydanticCustomError("file_not_found", "mesh file not found: {path}", {"path": str(p)})
        return str(p)


MandrelSpec = Annotated[
    PlaneSpec | CylinderSpec | ConeSpec | SphereSpec | BowlSpec | TorusSpec | YShapeSpec | MeshSpec,
    Discriminator("kind"),
]
MANDREL_KINDS = ("plane", "cylinder", "cone", "sphere", "bowl", "torus", "yshape", "mesh")


# ------------------------------------------------------------------------------------------------ plies
class PlySpec(_Spec):
    """One ply: fiber angle, path generator, course width (tows x tow width), steering limit, extent."""

    name: str | None = None
    angle: Annotated[float, Angle(-90.0, 90.0)] = 0.0
    """Fiber angle to the mandrel's reference direction [rad] (file: deg)."""
    path: Literal["constant_angle", "geodesic", "plane_intersection", "curvature_limited"] = "constant_angle"
    tows: Annotated[int, IntRange(1, 64)] = 8
    tow_width: Annotated[float, Length(0.0, 25.4)] = 3.175e-3
    r_min: Annotated[float, Length(0.0, 1e6)] = 0.635
    """Minimum steering radius [m] (§6.4.1 B: 635 mm for 3.175 mm tows)."""
    courses: Annotated[int, IntRange(1, 10000)] | None = None
    """How many courses of the ply to plan (default: all the ply needs)."""
    first_course: Annotated[int, IntRange(0, 100000)] = 0
    """Index of the first course to plan (with ``courses``, a window of the ply)."""
    branches: list[Literal["A", "B", "C"]] | None = None
    """Y-shape: the branches the courses run over (e.g. ["A", "B"])."""
    region: list[float] | None = None
    """``[start, end]`` extent along the mandrel's reference axis, in the file's length unit."""
    direction: Literal[1, -1] = 1
    """+1: lay each course along its own direction; -1: against it."""
    step: Annotated[float, Length(MIN_STEP_MM, 1000.0, lo_open=False)] = 5e-3
    """Waypoint spacing along a course [m] (file: length unit; at least :data:`MIN_STEP_MM` mm)."""

    @field_validator("region")
    @classmethod
    def _region(cls, v: list[float] | None, info: ValidationInfo) -> list[float] | None:
        if v is None:
            return v
        if len(v) != 2 or not all(math.isfinite(x) for x in v) or v[0] >= v[1]:
            raise PydanticCustomError(
                "bad_region", "expected [start, end] with start < end, got {value}", {"value": v}
            )
        scale, _ = _unit_name(info)
        return [v[0] * scale, v[1] * scale]

    @property
    def course_width(self) -> float:
        """Course width [m] = tows x tow width."""
        return self.tows * self.tow_width


# ------------------------------------------------------------------------------------------------ the rest
class WeightsSpec(_Spec):
    """Weights of the offline NLP objective (``nlp`` decomposition), as multipliers of its defaults:
    ``smooth`` (joint velocity and acceleration terms), ``excursion`` (platform away from home),
    ``limits`` (distance of the robot joints from mid-range)."""

    smooth: Annotated[float, Number(0.0, 1e6)] = 1.0
    excursion: Annotated[float, Number(0.0, 1e6)] = 1.0
    limits: Annotated[float, Number(0.0, 1e6)] = 1.0


def _clearance_pair(v: list[str]) -> list[str]:
    """``[a, b]`` -> ``[robot-side, platform-side]``; both names are already known body names."""
    a, b = v
    if a in PLATFORM_BODIES and b in ROBOT_BODIES:
        a, b = b, a
    if a not in ROBOT_BODIES or b not in PLATFORM_BODIES:
        raise PydanticCustomError(
            "bad_pair",
            "[{a}, {b}] is not a robot-side body against a platform-side body; "
            "robot side: {robot}; platform side: {platform}",
            {"a": v[0], "b": v[1], "robot": ", ".join(ROBOT_BODIES), "platform": ", ".join(PLATFORM_BODIES)},
        )
    return [a, b]


_ClearancePair = Annotated[
    list[ClearanceBody], Field(min_length=2, max_length=2), AfterValidator(_clearance_pair)
]


class DecompositionSpec(_Spec):
    """How the 13 joints are found: the thesis's rule-based offsets or the CasADi/IPOPT NLP."""

    method: Literal["rule", "nlp"] = "rule"
    weights: WeightsSpec = WeightsSpec()
    max_iter: Annotated[int, IntRange(1, 100000)] = 300
    grid_step: Annotated[float, Length(0.0, 1000.0, lo_open=False)] | None = None
    """[m] (file: length unit) spacing of the NLP's nodes along a course (the waypoints between are filled in
    and re-checked); 0 puts a node at every waypoint; unset: the NLP's default
    (:attr:`planner.decompose.NlpOptions.grid_step`)."""
    clearance: Annotated[float, Length(0.0, 1000.0, lo_open=False)] | None = None
    """[m] (file: length unit) the least distance every checked body pair keeps at every waypoint (the NLP
    keeps it, the rule-based plan is checked against it); unset: no collision model."""
    clearance_pairs: Annotated[list[_ClearancePair], Field(min_length=1)] | None = None
    """The checked pairs ``[robot-side body, platform-side body]`` (:data:`ROBOT_BODIES`,
    :data:`PLATFORM_BODIES`); unset: the forearm against the top, spindle, chuck and (when it is a closed
    solid: :meth:`planner.mandrels.Mandrel.to_solid`) the mandrel: the pairs the decomposition can change (the
    head, bracket and flange housing move rigidly with the roller, whose pose relative to the mandrel the
    course fixes)."""

    @field_validator("clearance_pairs")
    @classmethod
    def _pairs(cls, v: list[list[str]] | None, info: ValidationInfo) -> list[list[str]] | None:
        if v is None:
            return v
        if "clearance" in info.data and info.data["clearance"] is None:
            raise PydanticCustomError(
                "needs_clearance",
                "clearance_pairs needs clearance = <length> in "
                "[decomposition] (the least distance the pairs keep)",
            )
        seen = set()
        for a, b in v:
            if (a, b) in seen:
                raise PydanticCustomError(
                    "duplicate_pair", "pair [{a}, {b}] is listed twice", {"a": a, "b": b}
                )
            seen.add((a, b))
        return v


class TimingSpec(_Spec):
    """The time law: lay-up speed along the course and the output sample period."""

    layup_speed: Annotated[float, Length(MIN_LAYUP_SPEED_MM_S, 2000.0, lo_open=False, per="/s")] = 0.05
    """[m/s] (file: length unit per second; at least :data:`MIN_LAYUP_SPEED_MM_S` mm/s)."""
    dt: Annotated[float, Number(MIN_DT, CONTROL_PERIOD_S, lo_open=False, unit="s")] = 0.008
    """[s] sample period of the plan: at most the controller's 8 ms path-update period (the verdict is taken
    on these samples, so none may be coarser than what the controller runs)."""


class OutputsSpec(_Spec):
    """What a job writes besides the plans."""

    formats: list[ExportFormat] = list(EXPORT_FORMATS)
    report: bool = True
    figures: bool = True


class JobSpec(_Spec):
    """A planning job, SI after validation."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")] | None = None
    description: str = ""
    unit: Literal["mm", "m"] = "mm"
    seed: Annotated[int, IntRange(0, 2**31 - 1)] = 0
    cell: CellSpec = CellSpec()
    mandrel: MandrelSpec
    plies: Annotated[list[PlySpec], Field(min_length=1, max_length=1000)]
    decomposition: DecompositionSpec = DecompositionSpec()
    timing: TimingSpec = TimingSpec()
    outputs: OutputsSpec = OutputsSpec()
    #: the simulated world ``coafp simulate`` runs this job's plans in (:meth:`planner.simulate.Truth.named`):
    #: ``"calibrated"`` (the machines are their models) or ``"uncalibrated"`` (Tables 5-1/5-2 platform and a
    #: perturbed serial arm)
    truth: Literal["calibrated", "uncalibrated"] = "calibrated"


#: the model behind each table path (list indices dropped, mandrel kind kept) — for "allowed keys" messages
_MANDREL_SPECS: tuple[type[BaseModel], ...] = (
    PlaneSpec, CylinderSpec, ConeSpec, SphereSpec, BowlSpec, TorusSpec, YShapeSpec, MeshSpec,
)
MODELS_BY_TABLE: dict[str, type[BaseModel]] = {
    "": JobSpec,
    "cell": CellSpec,
    "plies": PlySpec,
    "decomposition": DecompositionSpec,
    "decomposition.weights": WeightsSpec,
    "timing": TimingSpec,
    "outputs": OutputsSpec,
    **{
        f"mandrel.{k}": m
        for k, m in zip(
            MANDREL_KINDS,
            _MANDREL_SPECS,
        )
    },
}


# ------------------------------------------------------------------------------------------------ cell files
_Pose6 = Annotated[list[float], Field(min_length=6, max_length=6)]


class SpindleFileSpec(_Spec):
    """Spindle limits of a cell file ([deg/s], [deg/s^2], [deg/s^3], [arcsec]); kept in file units here."""

    velocity: Annotated[float, Number(0.0, 1e5, lo_open=True, unit="deg/s")]
    acceleration: Annotated[float, Number(0.0, 1e7, lo_open=True, unit="deg/s^2")]
    jerk: Annotated[float, Number(0.0, 1e9, lo_open=True, unit="deg/s^3")]
    accuracy_arcsec: Annotated[float, Number(0.0, 1e5, unit="arcsec")] = 20.0


class CellFileSpec(_Spec):
    """A cell file: the same keys as an entry of ``kinematics/data/cells.toml`` (mm and deg)."""

    description: str = ""
    robot: Literal["fanuc_m20ia", "denso_vp6242g"]
    platform: Literal["rss6_thesis"] = "rss6_thesis"
    world_robot: _Pose6
    world_platform: _Pose6
    top_mandrel: _Pose6
    flange_roller: _Pose6
    spindle: SpindleFileSpec
    sources: dict[str, str] = {}


MODELS_BY_TABLE["cellfile"] = CellFileSpec
MODELS_BY_TABLE["cellfile.spindle"] = SpindleFileSpec
__all__ += ["CellFileSpec", "SpindleFileSpec"]
