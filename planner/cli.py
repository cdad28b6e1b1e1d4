"""``coafp``: the command line — plan, batch, simulate, experiment, export, inspect, demo.

Exit codes: 0 ok, 1 a job (or a command's work) failed — some course infeasible or not planned, a plan that
is infeasible, a simulation that stopped or fell back —, 2 bad input (malformed job file, unknown plan file,
bad option, an output folder that cannot be written: checked before any planning), 130 interrupted (SIGINT
or SIGTERM: planning stops, nothing is recorded as infeasible, a batch resumes on the next run).
Statuses come from each plan's typed check (:attr:`planner.plan.Plan.check`); ``plan``, ``batch``,
``inspect``, ``simulate`` and the report agree on them. ``--json`` prints a one-line JSON summary as the
last line on stdout; progress and messages go to stderr, ``--quiet`` silences them.
"""

from __future__ import annotations

import json
import sys
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, cast

import typer

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console
    from rich.progress import Progress, TaskID

    from kinematics.cell import Cell

    from .batch import JobOutcome
    from .mandrels import Mandrel
    from .online.corrector import OnlineCorrector
    from .pipeline import JobRun
    from .plan import Plan
    from .simulate import SimResult

__all__ = ["app", "main", "demo_job_path", "EXIT_OK", "EXIT_FAILED", "EXIT_BAD_INPUT", "EXIT_INTERRUPTED",
           "plan_status", "sim_verdict"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="coafp: trajectory planner for a cooperative AFP cell (robot + 6-RSS platform + spindle).",
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("coafp")
        except PackageNotFoundError:  # pragma: no cover - run from a source tree without installing
            v = "unknown (not installed)"
        print(f"coafp {v}")
        raise typer.Exit(EXIT_OK)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version and exit"
    ),
) -> None:
    """coafp: trajectory planner for a cooperative AFP cell (robot + 6-RSS platform + spindle)."""


def _interruptible():
    """SIGINT and SIGTERM stop the command (:func:`planner.interrupts.watch`)."""
    from .interrupts import watch

    return watch()


def _interrupted(what: str, as_json: bool, **extra: Any) -> NoReturn:
    """Say that ``what`` was interrupted (nothing recorded as infeasible) and exit 130."""
    print(f"interrupted: {what}", file=sys.stderr)
    if as_json:
        print(
            json.dumps(
                {"ok": False, "exit_code": EXIT_INTERRUPTED, "interrupted": True, **extra}, default=str
            )
        )
    raise typer.Exit(EXIT_INTERRUPTED)


def plan_status(plan: Plan) -> tuple[str, str]:
    """``(status, first violation)`` of a plan from its typed check: ``ok``/``""`` or ``infeasible`` and the
    first violation (or that it was never checked)."""
    if plan.feasible:
        return "ok", ""
    if plan.check is None or plan.check.first is None:
        return "infeasible", "the plan was never checked"
    return "infeasible", plan.check.summary()


_STATUS_COLOUR = {
    "ok": "green",
    "done": "green",
    "skipped": "cyan",
    "infeasible": "red",
    "failed": "red",
    "invalid": "red",
    "interrupted": "yellow",
}


def _status_markup(status: str) -> str:
    from rich.markup import escape

    return f"[{_STATUS_COLOUR.get(status, 'white')}]{escape(status)}[/]"


class Policy(StrEnum):
    none = "none"
    rule = "rule"
    qp = "qp"


class Format(StrEnum):
    csv = "csv"
    json = "json"
    fanuc_ls = "fanuc-ls"
    urdf = "urdf"


# --------------------------------------------------------------------------------------------- helpers
def _console(quiet: bool):
    from rich.console import Console

    return Console(stderr=True, quiet=quiet, highlight=False)


def _count_progress(label: str, con: Console, quiet: bool) -> Progress:
    """A transient ``label [bar] done/total elapsed item`` progress bar on ``con`` (off with ``quiet``): one
    task per item of a batch or a simulation run, its description the current item."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("{task.description}"), console=con, transient=True, disable=quiet)


def _fail(msg: str, code: int, quiet: bool = False, as_json: bool = False, **extra: Any) -> NoReturn:
    """Print ``msg`` to stderr (even with --quiet), the JSON summary when asked, and exit with ``code``."""
    print(f"error: {msg}", file=sys.stderr)
    if as_json:
        print(json.dumps({"ok": False, "exit_code": code, "error": msg, **extra}, default=str))
    raise typer.Exit(code)


def _emit_json(obj: dict[str, Any]) -> None:
    print(json.dumps(obj, default=str))


def demo_job_path() -> Path:
    """The demo job: ``examples/jobs/demo.toml`` of the source tree, else the copy shipped in the package."""
    repo = Path(__file__).resolve().parents[1] / "examples" / "jobs" / "demo.toml"
    if repo.is_file():
        return repo
    from importlib import resources

    return Path(str(resources.files("planner.jobs").joinpath("data", "demo.toml")))


def _load_job_or_exit(path: Path, quiet: bool, as_json: bool):
    from .jobs import JobFileError, load_job

    try:
        return load_job(path)
    except JobFileError as exc:
        _fail(
            str(exc),
            EXIT_BAD_INPUT,
            quiet,
            as_json,
            job=str(path),
            problems=[{"field": p.field, "line": p.line, "message": p.message} for p in exc.problems],
        )


def _plan_job(job_path: Path, out: Path, quiet: bool, as_json: bool, export_infeasible: bool = False) -> None:
    from kinematics.errors import CoafpError

    from .jobs import JobFileError
    from .outputs import OutputDirError, check_output_dir
    from .pipeline import run_job

    job = _load_job_or_exit(job_path, quiet, as_json)
    try:
        check_output_dir(out)
    except OutputDirError as exc:
        _fail(str(exc), EXIT_BAD_INPUT, quiet, as_json, job=job.name, path=str(exc.path))
    con = _console(quiet)
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=con,
        transient=True,
        disable=quiet,
    ) as prog:
        task = prog.add_task(f"planning {job.name}", total=None)

        def progress(stage: str, done: int, total: int) -> None:
            prog.update(task, description=f"{job.name}: {stage}", completed=done, total=total)

        try:
            with _interruptible():
                result = run_job(
                    job, out, progress=progress, quiet=quiet, export_infeasible=export_infeasible
                )
        except KeyboardInterrupt:
            prog.stop()
            _interrupted(f"{job.name}: planning stopped; nothing was written to {out}", as_json, job=job.name)
        except JobFileError as exc:  # the job is valid TOML but its geometry or plies cannot be used
            _fail(
                str(exc),
                EXIT_BAD_INPUT,
                quiet,
                as_json,
                job=job.name,
                problems=[{"field": p.field, "line": p.line, "message": p.message} for p in exc.problems],
            )
        except OutputDirError as exc:
            _fail(str(exc), EXIT_BAD_INPUT, quiet, as_json, job=job.name, path=str(exc.path))
        except CoafpError as exc:
            _fail(f"{job_path}: planning failed: {exc}", EXIT_FAILED, quiet, as_json, job=job.name)
    summary = result.to_dict()
    if not quiet:
        _print_run(con, result)
    if as_json:
        _emit_json({"ok": result.ok, "exit_code": EXIT_OK if result.ok else EXIT_FAILED, **summary})
    raise typer.Exit(EXIT_OK if result.ok else EXIT_FAILED)


def _print_run(con: Console, result: JobRun) -> None:
    from rich.markup import escape
    from rich.table import Table

    t = Table(
        title=escape(f"{result.job}: {len(result.courses)} course(s) -> {result.out_dir}"),
        title_justify="left",
    )
    for h in (
        "course",
        "status",
        "samples",
        "duration [s]",
        "length [mm]",
        "issues",
        "first violation / error",
    ):
        t.add_column(escape(h), overflow="fold")
    for c in result.courses:
        t.add_row(
            escape(c.name),
            _status_markup(c.status),
            str(c.samples),
            f"{c.duration:.2f}",
            f"{c.length * 1e3:.1f}",
            str(c.issues),
            escape(c.message[:200]),
        )
    con.print(t)
    for name, formats in result.withheld.items():
        for f, why in formats.items():
            con.print(
                f"{name}: {f} {why}" if not why.startswith(f) else f"{name}: {why}",
                markup=False,
                soft_wrap=True,
            )
    bad = [c for c in result.courses if c.status != "ok"]
    if bad:
        con.print(
            f"[red]{len(bad)} of {len(result.courses)} course(s) not ok[/]: "
            + escape(", ".join(f"{c.name} ({c.status})" for c in bad))
        )
    if result.report:
        con.print(f"report: {result.out_dir / result.report}", markup=False)


# --------------------------------------------------------------------------------------------- commands
_EXPORT_INFEASIBLE_HELP = (
    "also write the runnable exports (CSV, .LS) of infeasible courses, each with a header "
    "saying why it is infeasible"
)


@app.command()
def plan(
    job: Path = typer.Argument(..., help="job file (TOML)"),
    out: Path = typer.Option(..., "-o", "--out", help="output folder (your own files in it are kept)"),
    export_infeasible: bool = typer.Option(False, "--export-infeasible", help=_EXPORT_INFEASIBLE_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress or tables"),
    as_json: bool = typer.Option(False, "--json", help="print a JSON summary as the last line"),
) -> None:
    """Plan one job: courses -> decomposition -> time law -> plans, exports, report in OUT."""
    _plan_job(job, out, quiet, as_json, export_infeasible)


@app.command()
def demo(
    out: Path = typer.Option(Path("out/demo"), "-o", "--out", help="output folder"),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Plan the demo job (examples/jobs/demo.toml: a Y-shape ply on the default cell) into OUT."""
    _plan_job(demo_job_path(), out, quiet, as_json)


@app.command()
def batch(
    jobs: list[Path] = typer.Argument(..., help="job files"),
    out: Path = typer.Option(..., "-o", "--out", help="output folder (one sub-folder per job)"),
    workers: int | None = typer.Option(
        None, "--workers", "-w", min=0, help="local worker processes (default: #cores; 0 = in process)"
    ),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Dask scheduler address tcp://host:port"),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Plan many jobs; failed jobs do not stop the others; jobs already done (same content) are skipped.

    A job is ``done`` only when every course is ok; ``infeasible`` (exit 1) when some course is not.
    Ctrl-C (or SIGTERM) stops it (exit 130); the next run resumes with the jobs not finished."""
    from rich.markup import escape

    from .batch import BatchInterrupted, run_batch
    from .outputs import OutputDirError, check_output_dir

    try:
        check_output_dir(out)
    except OutputDirError as exc:
        _fail(str(exc), EXIT_BAD_INPUT, quiet, as_json, path=str(exc.path))
    con = _console(quiet)
    interrupted = False
    with _count_progress("batch", con, quiet) as prog:
        task = prog.add_task("", total=len(jobs))

        def on_outcome(o: JobOutcome) -> None:
            prog.advance(task)
            prog.update(task, description=escape(f"{o.job}: {o.status}"))

        try:
            with _interruptible():
                result = run_batch(jobs, out, workers=workers, scheduler=scheduler, on_outcome=on_outcome)
        except BatchInterrupted as exc:
            result = exc.result
            interrupted = True
        except KeyboardInterrupt:
            prog.stop()
            _interrupted("batch stopped before it had a result; run the same command again", as_json)
        except OSError as exc:
            _fail(f"batch: {exc}", EXIT_BAD_INPUT, quiet, as_json)
    if not quiet:
        from rich.table import Table

        t = Table(
            title=escape(
                f"batch: {len(result.outcomes)} job(s) in {result.seconds:.1f} s -> {result.out_dir}"
            ),
            title_justify="left",
        )
        for h in ("job", "status", "time [s]", "plans", "message"):
            t.add_column(escape(h), overflow="fold")
        for o in result.outcomes:
            n = o.summary.get("n_plans", "") if o.summary else ""
            t.add_row(
                escape(o.job),
                _status_markup(o.status),
                f"{o.seconds:.1f}",
                str(n),
                escape(o.message.splitlines()[0][:160]) if o.message else "",
            )
        con.print(t)
        for o in result.outcomes:
            if o.status in ("failed", "invalid", "infeasible"):
                con.print(f"[red]{escape(o.job)}[/]: {escape(o.message)}", soft_wrap=True)
    if interrupted:
        print(
            f"interrupted: batch stopped; {sum(o.status == 'interrupted' for o in result.outcomes)} "
            f"job(s) not finished; run the same command again to resume",
            file=sys.stderr,
        )
    if as_json:
        d = result.to_dict()
        _emit_json(
            {
                "ok": result.ok,
                "exit_code": result.exit_code,
                "counts": d["counts"],
                "seconds": d["seconds"],
                "jobs": [
                    {k: j[k] for k in ("job", "status", "out_dir", "message", "seconds")} for j in d["jobs"]
                ],
            }
        )
    raise typer.Exit(result.exit_code)


def _plans_in(path: Path) -> list[Path]:
    """Plan stems under ``path``: a plan file (.npz / .json / .plan.json) or a job's output folder."""
    if path.is_dir():
        d = path / "plans" if (path / "plans").is_dir() else path
        found = sorted({p.with_suffix("") for p in d.glob("*.npz")})
        return found
    if path.name.endswith(".plan.json"):
        return [path]
    if path.suffix in (".npz", ".json") and path.with_suffix(".npz").exists():
        return [path.with_suffix("")]
    if path.with_suffix(".npz").exists():
        return [path]
    return []


def _read_plans(path: Path, quiet: bool, as_json: bool):
    from kinematics.errors import InvalidInputError

    from .plan import Plan

    stems = _plans_in(path)
    if not stems:
        _fail(
            f"{path}: no plan found (give a plan .npz/.json, a .plan.json export or a job output folder)",
            EXIT_BAD_INPUT,
            quiet,
            as_json,
        )
    plans = []
    for s in stems:
        try:
            if s.name.endswith(".plan.json"):
                from .export.json import read_json

                plans.append((s.name[: -len(".plan.json")], read_json(s)))
            else:
                plans.append((s.name, Plan.load(s)))
        except (InvalidInputError, OSError, ValueError) as exc:
            _fail(f"{s}: cannot read the plan: {exc}", EXIT_BAD_INPUT, quiet, as_json)
    return plans


def _cell_of(plan: Plan, path: Path) -> Cell:
    """The cell a plan was made on (from its metadata; a job's ``cell.toml`` copy when it used a cell
    file)."""
    from .jobs import build_cell, load_cell_file

    cell_meta = plan.meta.get("cell") or "default"
    if isinstance(cell_meta, dict) and cell_meta.get("file"):
        f = Path(cell_meta["file"])
        return build_cell(cell_file=load_cell_file(f), file_stem=f.stem)
    name = cell_meta["name"] if isinstance(cell_meta, dict) else str(cell_meta)
    return build_cell(name)


def _margin_row(name: str, p: Plan, cell: Cell) -> dict[str, Any]:
    """One plan's row of ``inspect``: its status from the typed check, then its margins."""
    import numpy as np

    from .report import plan_margins

    m = plan_margins(p, cell)
    i = int(np.argmin(m.joint_limit_deg))
    status, first = plan_status(p)
    return {
        "plan": name,
        "status": status,
        "first_violation": first,
        "n_violations": 0 if p.check is None else p.check.n_violations,
        "course": p.meta.get("course"),
        "method": p.meta.get("method"),
        "samples": p.n,
        "dt_s": p.dt,
        "duration_s": round(p.duration, 4),
        "length_mm": round(float(p.s[-1] - p.s[0]) * 1e3, 3),
        "min_joint_limit_margin_deg": round(float(m.joint_limit_deg[i]), 3),
        "closest_joint": f"J{int(m.closest_joint[i])}",
        "min_wrist_margin_deg": round(float(m.wrist_deg.min()), 3),
        "min_crank_margin_deg": round(float(m.crank_deg.min()), 3),
        "max_joint_speed_pct": round(float(m.speed_pct.max()), 2),
        "max_platform_offset_mm": round(float(np.abs(p.pose - cell.pose_home)[:, :3].max()) * 1e3, 3),
        "issues": len(p.meta.get("issues") or []),
    }


#: the columns ``inspect`` prints (short headers, so the table fits 80 columns); the rest is in --json
_INSPECT_COLUMNS = (
    ("plan", "plan"),
    ("status", "status"),
    ("duration_s", "dur [s]"),
    ("min_joint_limit_margin_deg", "limit [°]"),
    ("closest_joint", "J"),
    ("min_wrist_margin_deg", "J5 [°]"),
    ("min_crank_margin_deg", "crank [°]"),
    ("max_joint_speed_pct", "v [%]"),
)
_INSPECT_CAPTION = (
    "least over each plan: limit = joint-limit margin (J: that joint), J5 = |J5| − 3.5°, crank = "
    "crank range left; v = fastest joint speed, % of its limit. --json has every field."
)


@app.command()
def inspect(
    plan_path: Path = typer.Argument(..., metavar="PLAN", help="plan file or a job's output folder"),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Summarise plans: status (from each plan's check) and first violation, duration, the tightest margins.

    Exits 1 when some plan is infeasible (or was never checked)."""
    plans = _read_plans(plan_path, quiet, as_json)
    rows = [_margin_row(name, p, _cell_of(p, plan_path)) for name, p in plans]
    ok = all(r["status"] == "ok" for r in rows)
    if not quiet:
        from rich.markup import escape
        from rich.table import Table

        con = _console(False)
        t = Table(
            title=escape(str(plan_path)),
            title_justify="left",
            caption=escape(_INSPECT_CAPTION),
            caption_justify="left",
        )
        for k, h in _INSPECT_COLUMNS:
            t.add_column(
                escape(h),
                no_wrap=k in ("plan", "status"),
                justify="left" if k in ("plan", "status", "closest_joint") else "right",
            )

        def cell_text(k: str, v: Any) -> str:
            if k == "status":
                return _status_markup(v)
            return escape(f"{v:.2f}" if isinstance(v, float) else str(v))

        for r in rows:
            t.add_row(*[cell_text(k, r[k]) for k, _ in _INSPECT_COLUMNS])
        con.print(t)
        for r in rows:
            if r["status"] != "ok":
                con.print(
                    f"[red]{escape(r['plan'])} infeasible[/]: {escape(r['first_violation'])}", soft_wrap=True
                )
    if as_json:
        _emit_json({"ok": ok, "exit_code": EXIT_OK if ok else EXIT_FAILED, "plans": rows})
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


@app.command()
def export(
    plan_path: Path = typer.Argument(..., metavar="PLAN", help="plan file or a job's output folder"),
    fmt: list[Format] = typer.Option(..., "--format", "-f", help="csv | json | fanuc-ls | urdf (repeatable)"),
    out: Path | None = typer.Option(None, "-o", "--out", help="output folder (default: next to the plan)"),
    export_infeasible: bool = typer.Option(False, "--export-infeasible", help=_EXPORT_INFEASIBLE_HELP),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Export plans as per-device CSV (8 ms, controller joints), JSON, a Fanuc TP program (.LS, Fanuc cells
    only) or a URDF of the cell (DH joints). Runnable formats of an infeasible plan need --export-infeasible
    (exit 1 without it: nothing is written for that plan)."""
    from kinematics.errors import InvalidInputError

    from .export import InfeasibleExportError, export_plan
    from .outputs import OutputDirError, check_output_dir

    plans = _read_plans(plan_path, quiet, as_json)
    written: dict[str, list[str]] = {}
    refused: list[str] = []
    for name, p in plans:
        cell = _cell_of(p, plan_path)
        base = plan_path if plan_path.is_dir() else plan_path.parent
        target = out or (base / "exports" if plan_path.is_dir() else base)
        try:
            check_output_dir(target)
            w = export_plan(
                p, cell, target, [f.value for f in fmt], stem=name, allow_infeasible=export_infeasible
            )
        except OutputDirError as exc:
            _fail(str(exc), EXIT_BAD_INPUT, quiet, as_json, path=str(exc.path))
        except InfeasibleExportError as exc:
            refused.append(str(exc))
            print(f"error: {exc}", file=sys.stderr)
            continue
        except InvalidInputError as exc:  # a robot program the cell's robot does not run
            _fail(f"{name}: {exc}", EXIT_BAD_INPUT, quiet, as_json)
        for k, v in w.items():
            written.setdefault(k, []).extend(str(x) for x in v)
    if not quiet:
        con = _console(False)
        for k, files in written.items():
            con.print(f"{k}: {', '.join(sorted(set(files)))}", soft_wrap=True, markup=False)
    code = EXIT_FAILED if refused else EXIT_OK
    if as_json:
        _emit_json(
            {
                "ok": not refused,
                "exit_code": code,
                "written": {k: sorted(set(v)) for k, v in written.items()},
                "refused": refused,
            }
        )
    raise typer.Exit(code)


@app.command()
def simulate(
    plan_path: Path = typer.Argument(..., metavar="PLAN", help="plan file or a job's output folder"),
    policy: Policy = typer.Option(Policy.qp, "--policy", help="online correction: none | rule | qp"),
    seed: int = typer.Option(0, "--seed", help="random seed of the simulated disturbances"),
    truth: str | None = typer.Option(
        None,
        "--truth",
        help="the simulated world: calibrated (the machines are their "
        "models) | uncalibrated (the per-leg lengths of thesis Tables "
        "5-1/5-2 and a perturbed serial arm); default: the job's "
        "`truth` (a job output folder), else calibrated",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Run the plans through the online simulator (sensor, servos, the Fanuc's stops, the safety supervisor)
    with a correction policy, in a calibrated or an uncalibrated world."""
    try:
        from .online import NoCorrection, QpOffsets, RuleBasedOffsets
        from .simulate import simulate as run
    except ImportError as exc:  # pragma: no cover - the simulator is part of the package
        _fail(f"the simulator is not available: {exc}", EXIT_FAILED, quiet, as_json)
    make = {"none": NoCorrection, "rule": RuleBasedOffsets, "qp": QpOffsets}[policy.value]
    if truth is None:
        truth = _job_truth(plan_path, quiet, as_json)
    if truth not in ("calibrated", "uncalibrated"):
        _fail(
            f"--truth: expected 'calibrated' or 'uncalibrated', got {truth!r}", EXIT_BAD_INPUT, quiet, as_json
        )
    plans = _read_plans(plan_path, quiet, as_json)
    results = []
    ok = True
    con = _console(quiet)
    try:
        with _interruptible(), _count_progress("simulate", con, quiet) as prog:
            task = prog.add_task("", total=len(plans))
            for name, p in plans:
                prog.update(task, description=name)
                cell = _cell_of(p, plan_path)
                r = run(cell, p, make(), seed=seed, truth=truth)
                d = {
                    "plan": name,
                    "truth": truth,
                    **sim_verdict(p, r),
                    **r.metrics.to_json(),
                    "supervisor_holds": int(sum(cast("OnlineCorrector", r.corrector).holds.values())),
                }
                ok = ok and d["status"] == "ok"
                results.append(d)
                prog.advance(task)
                if not quiet:
                    con.print(
                        f"{name}: " + ", ".join(f"{k}={v}" for k, v in d.items() if k != "plan"),
                        soft_wrap=True,
                        markup=False,
                    )
    except KeyboardInterrupt:
        _interrupted(
            f"simulate stopped after {len(results)} of {len(plans)} plan(s)", as_json, results=results
        )
    if as_json:
        _emit_json(
            {
                "ok": ok,
                "exit_code": EXIT_OK if ok else EXIT_FAILED,
                "policy": policy.value,
                "seed": seed,
                "truth": truth,
                "results": results,
            }
        )
    raise typer.Exit(EXIT_OK if ok else EXIT_FAILED)


def _job_truth(path: Path, quiet: bool, as_json: bool) -> str:
    """The ``truth`` of the job whose output folder ``path`` is (its ``job.toml``), else ``"calibrated"``."""
    job_file = path / "job.toml"
    if not (path.is_dir() and job_file.is_file()):
        return "calibrated"
    from .jobs import JobFileError, load_job

    try:
        return load_job(job_file).spec.truth
    except JobFileError as exc:
        _fail(str(exc), EXIT_BAD_INPUT, quiet, as_json)


def sim_verdict(plan: Plan, r: SimResult) -> dict[str, Any]:
    """A simulation's status: ``ok`` only when the plan is feasible (its typed check) and the run completed
    with no cycle on the policy's fallback nor held by the supervisor; else ``infeasible`` (the plan),
    ``stopped`` (the controller stopped the run) or ``degraded`` (fallback or held cycles)."""
    import numpy as np

    from .online import Status

    st = np.asarray(r.log.trimmed("status"))
    n = {
        "cycles": int(len(st)),
        "fallback_cycles": int(np.sum(st == Status.FALLBACK)),
        "held_cycles": int(np.sum(st == Status.HOLD)),
        "bad_input_cycles": int(np.sum(st == Status.BAD_INPUT)),
    }
    plan_st, first = plan_status(plan)
    if not r.metrics.completed:
        status = "stopped"
    elif plan_st != "ok":
        status = "infeasible"
    elif n["fallback_cycles"] or n["held_cycles"] or n["bad_input_cycles"]:
        status = "degraded"
    else:
        status = "ok"
    return {"status": status, "plan_status": plan_st, "plan_first_violation": first, **n}


def experiment_names() -> list[str]:
    """The runnable experiments: modules of the ``experiments`` package with a ``main(argv)``."""
    import importlib.util
    import pkgutil

    import experiments

    out = []
    for m in pkgutil.iter_modules(experiments.__path__):
        if m.name.startswith("_") or m.name in ("common", "utils"):
            continue
        if m.ispkg and importlib.util.find_spec(f"experiments.{m.name}.__main__") is None:
            continue
        out.append(m.name)
    return sorted(out)


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def experiment(
    ctx: typer.Context,
    name: str = typer.Argument(..., help="experiment name, or 'all'"),
    as_json: bool = typer.Option(False, "--json", help="passed to the experiment"),
) -> None:
    """Run a comparison experiment (``python -m experiments.<name>``); extra options are passed through."""
    names = experiment_names()
    todo = names if name == "all" else [name]
    if name != "all" and name not in names:
        _fail(f"unknown experiment {name!r}; allowed: {', '.join(names + ['all'])}", EXIT_BAD_INPUT)
    argv = (["--json"] if as_json else []) + list(ctx.args)
    code = EXIT_OK
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    prog = Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        TimeElapsedColumn(),
        console=_console(False),
        transient=True,
        redirect_stdout=False,
        redirect_stderr=False,
    )
    task = prog.add_task("", total=len(todo))
    prog.start()
    try:
        code = _run_experiments(todo, name, argv, prog, task)
    except KeyboardInterrupt:
        prog.stop()
        _interrupted(f"experiment {name}", False)
    finally:
        prog.stop()
    raise typer.Exit(code)


def _run_experiments(todo: list[str], name: str, argv: list[str], prog: Progress, task: TaskID) -> int:
    import importlib
    import inspect

    code = EXIT_OK
    for k, n in enumerate(todo):
        prog.update(task, description=f"experiment {n} ({k + 1}/{len(todo)})", completed=k)
        mod = importlib.import_module(f"experiments.{n}")
        entry = getattr(mod, "main", None)
        if entry is None:
            if name == "all":
                continue
            _fail(f"experiments.{n} has no main(argv)", EXIT_BAD_INPUT)
        try:
            if inspect.signature(entry).parameters:
                entry(argv)
            else:  # a main() that reads sys.argv itself
                saved = sys.argv
                sys.argv = [f"experiments.{n}", *argv]
                try:
                    entry()
                finally:
                    sys.argv = saved
        except SystemExit as exc:  # argparse errors (2) and explicit exits
            c = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_FAILED)
            code = max(code, c)
        except Exception as exc:  # noqa: BLE001 - report and go on with the next experiment
            print(f"experiments.{n}: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
            code = max(code, EXIT_FAILED)
    return code


@app.command()
def view(
    plan_path: Path = typer.Argument(..., metavar="PLAN", help="plan file or a job's output folder"),
    out: Path | None = typer.Option(
        None, "-o", "--out", help="HTML file (default: view.html in the folder / next to the plan)"
    ),
    frames: int = typer.Option(40, "--frames", min=2, max=2000, help="animation frames over all plans"),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
    as_json: bool = typer.Option(False, "--json"),
) -> None:
    """Write an interactive 3D view of the cell along the plans (robot, platform, spindle, mandrel, courses,
    roller; time slider): one self-contained HTML file, no network needed."""
    from .view import write_view

    plans = _read_plans(plan_path, quiet, as_json)
    cell = _cell_of(plans[0][1], plan_path)
    mandrel, placement = _mandrel_of(plans[0][1], plan_path)
    folder = plan_path if plan_path.is_dir() else plan_path.parent
    target = out or folder / "view.html"
    from .outputs import OutputDirError, check_output_dir

    try:
        check_output_dir(target.parent)
    except OutputDirError as exc:
        _fail(str(exc), EXIT_BAD_INPUT, quiet, as_json, path=str(exc.path))
    path = write_view(
        target,
        [p for _, p in plans],
        cell,
        mandrel=mandrel,
        placement=placement,
        frames=frames,
        title=f"coafp — {plan_path.name}",
    )
    if not quiet:
        _console(False).print(f"view: {path}", markup=False)
    if as_json:
        _emit_json({"ok": True, "view": str(path), "plans": [n for n, _ in plans]})


def _mandrel_of(plan: Plan, path: Path) -> tuple[Mandrel | None, list[float] | None]:
    """The mandrel of a plan and its placement: the job's own (``job.toml`` of its output folder) when there,
    else rebuilt from the plan's metadata; ``(None, None)`` when neither can be (the view then shows the
    mandrel frame only)."""
    import math

    folder = path if path.is_dir() else path.parent
    for job_file in (folder / "job.toml", folder.parent / "job.toml"):
        if job_file.is_file():
            from .jobs import JobFileError, load_job
            from .jobs.build import build_mandrel

            try:
                job = load_job(job_file)
                return build_mandrel(job), job.spec.mandrel.placement
            except (JobFileError, OSError):
                break
    meta = plan.meta.get("mandrel")
    if isinstance(meta, dict) and meta.get("kind") not in (None, "mesh"):
        from kinematics.errors import CoafpError

        from .mandrels import mandrel_from_dict

        try:
            placement = plan.meta.get("placement")
            ok = (
                isinstance(placement, list)
                and len(placement) == 6
                and all(math.isfinite(x) for x in placement)
            )
            return mandrel_from_dict(meta), placement if ok else None
        except (CoafpError, ValueError, TypeError, KeyError):
            pass
    return None, None


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point; returns (and exits with) the exit code."""
    try:
        app(args=argv, prog_name="coafp", standalone_mode=True)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_BAD_INPUT)
        if argv is None:
            raise
        return code
    return EXIT_OK


if __name__ == "__main__":
    main()
