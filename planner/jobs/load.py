"""Reading job files: TOML -> validated :class:`Job` (SI), with errors that name file, field, line,
allowed values."""

from __future__ import annotations

import hashlib
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from .errors import JobFileError, JobProblem
from .schema import MANDREL_KINDS, MODELS_BY_TABLE, CellFileSpec, JobSpec, MeshSpec

if TYPE_CHECKING:  # pragma: no cover
    from kinematics.cell import Cell

__all__ = ["PIPELINE_VERSION", "Job", "build_cell", "load_cell_file", "load_job", "parse_job"]

#: bumped when the planning pipeline changes what it produces for the same job (part of the job hash)
PIPELINE_VERSION = "1"

_UNITS = {"mm": 1e-3, "m": 1.0}


@dataclass(frozen=True, eq=False)
class Job:
    """A validated planning job.

    Attributes:
        spec: the validated job (SI units).
        source: the job file (``None`` for a job built from text).
        content_hash: sha256 of the validated job, the files it refers to and :data:`PIPELINE_VERSION`
            (hex); the batch runner's key for "already done".
        cell_file: the validated cell file when ``[cell] file`` is given.
    """

    spec: JobSpec
    source: Path | None
    content_hash: str
    cell_file: CellFileSpec | None = None

    @property
    def name(self) -> str:
        """The job's name: ``name`` in the file, else the file's stem, else ``"job"``."""
        if self.spec.name:
            return self.spec.name
        return _safe_name(self.source.stem) if self.source is not None else "job"

    def build_cell(self) -> Cell:
        """The cell this job runs on."""
        return build_cell(self.spec.cell.name, self.cell_file, Path(self.spec.cell.file or "cell").stem)

    def error_at(self, field: str, message: str) -> JobFileError:
        """A :class:`JobFileError` for ``field`` (a dotted path, ``plies[0].step``) of this job, with the line
        of the job file where the field (or its table) is written when the job came from a file."""
        line = None
        if self.source is not None and self.source.is_file():
            parts = tuple(
                int(p) if p.isdigit() else p for p in field.replace("[", ".").replace("]", "").split(".")
            )
            lines = key_lines(self.source.read_text())
            line = lines.get(parts) or lines.get(parts[:1])
        return JobFileError(self.source, [JobProblem(field, message, line)])


def _safe_name(stem: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.\-]", "_", stem)[:64]
    return s if s and s[0].isalnum() else f"job{s}"


# --------------------------------------------------------------------------------------------- locating
_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(
    r"^\s*((?:[A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')(?:\s*\.\s*(?:[A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*'))*)\s*="
)


def _split_key(k: str) -> list[str]:
    return [p.strip().strip("\"'") for p in re.split(r"\.(?=(?:[^\"']*[\"'][^\"']*[\"'])*[^\"']*$)", k)]


def key_lines(text: str) -> dict[tuple, int]:
    """Map every table header and key of a TOML text to its 1-based line: ``("plies", 1, "angle") -> 17``."""
    out: dict[tuple, int] = {}
    table: tuple = ()
    counts: dict[tuple, int] = {}
    in_multiline = False
    for i, line in enumerate(text.splitlines(), start=1):
        if in_multiline:
            if line.count('"""') % 2 == 1 or line.count("'''") % 2 == 1:
                in_multiline = False
            continue
        m = _HEADER.match(line)
        if m and not _KEY.match(line):
            parts = tuple(_split_key(m.group(2)))
            if m.group(1) == "[[":
                n = counts.get(parts, -1) + 1
                counts[parts] = n
                table = parts + (n,)
            else:
                table = parts
            out.setdefault(table, i)
            continue
        m = _KEY.match(line)
        if m:
            out.setdefault(table + tuple(_split_key(m.group(1))), i)
            if line.count('"""') % 2 == 1 or line.count("'''") % 2 == 1:
                in_multiline = True
    return out


def _line_of(lines: dict[tuple, int], loc: tuple) -> int | None:
    for k in range(len(loc), 0, -1):
        if tuple(loc[:k]) in lines:
            return lines[tuple(loc[:k])]
    return None


# --------------------------------------------------------------------------------------------- messages
def _field_text(loc: tuple) -> str:
    s = ""
    for p in loc:
        s += f"[{p}]" if isinstance(p, int) else (f".{p}" if s else str(p))
    return s


def _table_key(loc: tuple) -> str:
    return ".".join(str(p) for p in loc if not isinstance(p, int))


_TYPE_NAMES = {
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "true or false",
    "string_type": "a string",
    "list_type": "an array",
    "model_type": "a table",
    "dict_type": "a table",
    "tuple_type": "an array",
    "int_from_float": "an integer",
    "float_parsing": "a number",
    "int_parsing": "an integer",
}


def _toml_type(v: Any) -> str:
    return {bool: "boolean", int: "integer", float: "float", str: "string", list: "array", dict: "table"}.get(
        type(v), type(v).__name__
    )


def _problems(err: ValidationError, text: str | None, root: str = "") -> list[JobProblem]:
    """Turn pydantic's errors into :class:`JobProblem` s; ``root`` picks the models in
    :data:`MODELS_BY_TABLE`."""
    lines = key_lines(text) if text is not None else {}
    probs: list[JobProblem] = []
    for e in err.errors(include_url=False):
        loc = tuple(e["loc"])
        if loc[:1] == ("mandrel",) and len(loc) > 1 and loc[1] in MANDREL_KINDS:
            model_key = f"mandrel.{loc[1]}"
            loc = loc[:1] + loc[2:]
        else:
            model_key = None
        # pydantic adds the validator name for Annotated/union steps (e.g. 'function-after[...]'): drop them
        loc = tuple(p for p in loc if not (isinstance(p, str) and ("[" in p and "]" in p and "(" in p)))
        kind, inp, ctx = e["type"], e.get("input"), e.get("ctx") or {}
        last = loc[-1] if loc else ""
        if kind == "extra_forbidden":
            parent = model_key or ".".join(p for p in (root, _table_key(loc[:-1])) if p)
            model = MODELS_BY_TABLE.get(parent)
            allowed = (
                f"; allowed keys: {', '.join(sorted(model.model_fields, key=lambda k: k != 'kind'))}"
                if model
                else ""
            )
            where = (
                f"[{_table_key(loc[:-1])}]" if loc[:-1] else ("the cell file" if root else "the top level")
            )
            msg = f"unknown key '{last}' in {where}{allowed}"
        elif kind == "missing":
            msg = "required key is missing"
        elif kind == "union_tag_not_found":
            msg = f"missing 'kind'; allowed values: {', '.join(MANDREL_KINDS)}"
            loc = loc + ("kind",)
        elif kind == "union_tag_invalid":
            msg = f"kind {ctx.get('tag')!r} is not known; allowed values: {', '.join(MANDREL_KINDS)}"
            loc = loc + ("kind",)
        elif kind == "literal_error":
            msg = f"{inp!r} is not allowed; allowed values: {ctx.get('expected')}"
        elif kind in _TYPE_NAMES:
            msg = f"wrong type: expected {_TYPE_NAMES[kind]}, got {_toml_type(inp)} {inp!r}"
        elif kind in ("too_short", "too_long"):
            msg = e["msg"].replace("List", "array").replace("Input", "value")
        elif kind == "string_pattern_mismatch":
            msg = (
                f"{inp!r} is not a valid name; allowed: letters, digits, '_', '.', '-' (up to 64, starting "
                "with a letter or digit)"
            )
        else:
            msg = e["msg"]
        probs.append(JobProblem(_field_text(loc), msg, _line_of(lines, loc)))
    probs.sort(key=lambda p: (p.line is None, p.line or 0))
    return probs


def _read_toml(path: Path | None, text: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise JobFileError(
            path, [JobProblem("", f"TOML syntax error: {exc}", int(m.group(1)) if m else None)]
        ) from None


# --------------------------------------------------------------------------------------------- loading
def load_cell_file(path: str | Path) -> CellFileSpec:
    """Read and validate a cell file (the keys of one ``cells.toml`` entry); raises :class:`JobFileError`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise JobFileError(path, [JobProblem("", f"cannot read the cell file: {exc.strerror}")]) from None
    raw = _read_toml(path, text)
    try:
        return CellFileSpec.model_validate(raw)
    except ValidationError as err:
        raise JobFileError(path, _problems(err, text, root="cellfile")) from None


def parse_job(text: str, path: str | Path | None = None, base_dir: str | Path | None = None) -> Job:
    """Validate a job given as TOML text; ``base_dir`` resolves relative paths (default: the file's
    folder)."""
    path = Path(path) if path is not None else None
    base = Path(base_dir) if base_dir is not None else (path.parent if path is not None else Path.cwd())
    raw = _read_toml(path, text)
    unit = raw.get("unit", "mm")
    if unit not in _UNITS:
        line = key_lines(text).get(("unit",))
        raise JobFileError(
            path, [JobProblem("unit", f"{unit!r} is not allowed; allowed values: 'mm', 'm'", line)]
        )
    try:
        spec = JobSpec.model_validate(raw, context={"length_scale": _UNITS[unit], "base_dir": str(base)})
    except ValidationError as err:
        raise JobFileError(path, _problems(err, text)) from None
    cell_file = None
    if spec.cell.file:
        try:
            cell_file = load_cell_file(spec.cell.file)
        except JobFileError as exc:
            line = key_lines(text).get(("cell", "file"))
            raise JobFileError(
                path, [JobProblem("cell.file", p.format(exc.path), line) for p in exc.problems]
            ) from None
    return Job(spec=spec, source=path, content_hash=job_hash(spec, cell_file), cell_file=cell_file)


def load_job(path: str | Path) -> Job:
    """Read and validate a job file; raises :class:`JobFileError` naming the file, field, line and allowed
    values."""
    path = Path(path)
    if not path.exists():
        raise JobFileError(path, [JobProblem("", "job file not found")])
    if path.is_dir():
        raise JobFileError(path, [JobProblem("", "is a folder, not a job file")])
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise JobFileError(path, [JobProblem("", f"cannot read the job file: {exc}")]) from None
    return parse_job(text, path)


def job_hash(spec: JobSpec, cell_file: CellFileSpec | None = None) -> str:
    """sha256 (hex) of the validated job (name excluded), the files it refers to and
    :data:`PIPELINE_VERSION`."""
    h = hashlib.sha256()
    h.update(f"coafp-job/{PIPELINE_VERSION}\n".encode())
    h.update(spec.model_dump_json(exclude={"name", "description", "truth"}).encode())
    if cell_file is not None:
        h.update(cell_file.model_dump_json(exclude={"description", "sources"}).encode())
    if isinstance(spec.mandrel, MeshSpec):
        h.update(hashlib.sha256(Path(spec.mandrel.path).read_bytes()).digest())
    return h.hexdigest()


def _pose_T(v: list[float]) -> np.ndarray:
    from kinematics.transforms import T_from_pose

    a = np.asarray(v, dtype=float)
    return T_from_pose(np.concatenate([a[:3] * 1e-3, np.deg2rad(a[3:])]))


def build_cell(name: str = "default", cell_file: CellFileSpec | None = None, file_stem: str = "cell") -> Cell:
    """The cell: ``cell_file`` when given (mm/deg -> SI), else the built-in layout ``name``."""
    from kinematics.cell import Cell

    if cell_file is None:
        return Cell.from_data(name)
    from kinematics.cell import Spindle
    from kinematics.params import serial_params
    from kinematics.platform import Rss6Platform
    from kinematics.serial import SerialRobot

    d2r = np.pi / 180.0
    sp = cell_file.spindle
    spindle = Spindle(
        velocity=sp.velocity * d2r,
        acceleration=sp.acceleration * d2r,
        jerk=sp.jerk * d2r,
        accuracy=sp.accuracy_arcsec * d2r / 3600.0,
    )
    return Cell(
        file_stem,
        SerialRobot(serial_params(cell_file.robot)),
        Rss6Platform.thesis(),
        spindle,
        _pose_T(cell_file.world_robot),
        _pose_T(cell_file.world_platform),
        _pose_T(cell_file.top_mandrel),
        _pose_T(cell_file.flange_roller),
    )
