"""Resource guards of a job: limits checked before planning, so a typo asks for a clear error, not the
machine.

Every limit here is an assumption of coafp (no datasheet gives them): they keep one job inside a few
minutes and a few GiB on a workstation. Each check returns the problem as text that says what to change;
:func:`planner.jobs.build.check_resources` turns it into a :class:`~planner.jobs.JobFileError` naming the
field.
"""

from __future__ import annotations

import math

__all__ = [
    "MAX_WAYPOINTS_PER_COURSE",
    "MAX_SAMPLES_PER_COURSE",
    "BYTES_PER_SAMPLE",
    "MAX_JOB_BYTES",
    "MAX_WIDTH_FRACTION",
    "memory_limit",
    "waypoints_problem",
    "samples_problem",
    "memory_problem",
    "width_problem",
    "course_length_bound",
]

#: waypoints one course may have (assumption: 50 000, i.e. 5 m at 0.1 mm; the decomposition checks each)
MAX_WAYPOINTS_PER_COURSE = 50_000
#: 8 ms samples one course may have (assumption: 500 000, i.e. 66 min of lay-up at 8 ms)
MAX_SAMPLES_PER_COURSE = 500_000
#: [B] memory one planned sample costs while a job is planned and written (assumption, an upper estimate:
#: the plan's 37 floats, the time law's and the check's working arrays, the report's figures)
BYTES_PER_SAMPLE = 4096
#: [B] the most one job may ask for (assumption: 2 GiB, less when the machine has less than twice that free)
MAX_JOB_BYTES = 2 * 1024**3
#: the widest course relative to the mandrel's smallest extent (assumption: half, e.g. a cylinder's radius)
MAX_WIDTH_FRACTION = 0.5


def memory_limit() -> int:
    """[B] :data:`MAX_JOB_BYTES`, or half the memory the machine has available when that is less."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(min(MAX_JOB_BYTES, int(line.split()[1]) * 1024 // 2))
    except (OSError, ValueError, IndexError):
        pass
    return MAX_JOB_BYTES


def course_length_bound(extents: tuple[float, float, float]) -> float:
    """[m] a generous bound on one course's length on a mandrel of bounding-box ``extents`` [m]: π times
    the box's diagonal (a hoop around its widest girth, or a diagonal run along it)."""
    return math.pi * math.sqrt(sum(e * e for e in extents))


def _fmt_len(m: float) -> str:
    return f"{m * 1e3:.4g} mm"


def waypoints_problem(n_waypoints: float, step: float) -> str:
    """``""`` or why ``n_waypoints`` at spacing ``step`` [m] is too many, and what to change."""
    if n_waypoints <= MAX_WAYPOINTS_PER_COURSE:
        return ""
    need = step * n_waypoints / MAX_WAYPOINTS_PER_COURSE
    return (
        f"step {_fmt_len(step)} gives about {n_waypoints:,.0f} waypoints per course, more than the "
        f"{MAX_WAYPOINTS_PER_COURSE:,} allowed; use step >= {_fmt_len(need)}"
    )


def samples_problem(length: float, layup_speed: float, dt: float) -> str:
    """``""`` or why a course of ``length`` [m] at ``layup_speed`` [m/s] sampled every ``dt`` [s] has too many
    samples, and what to change."""
    n = length / (layup_speed * dt)
    if n <= MAX_SAMPLES_PER_COURSE:
        return ""
    need = length / (MAX_SAMPLES_PER_COURSE * dt)
    return (
        f"a {_fmt_len(length)} course at {layup_speed * 1e3:.4g} mm/s takes {length / layup_speed:,.0f} s: "
        f"about {n:,.0f} samples of {dt * 1e3:g} ms, more than the {MAX_SAMPLES_PER_COURSE:,} allowed; use "
        f"layup_speed >= {need * 1e3:.3g} mm/s"
    )


def memory_problem(n_samples: float, limit: int | None = None) -> str:
    """``""`` or why ``n_samples`` (all courses of a job) need more memory than ``limit`` [B]."""
    limit = memory_limit() if limit is None else limit
    need = n_samples * BYTES_PER_SAMPLE
    if need <= limit:
        return ""
    return (
        f"the job's {n_samples:,.0f} samples need about {need / 1024**3:.2f} GiB, more than the "
        f"{limit / 1024**3:.2f} GiB allowed; plan fewer courses at once (plies[].courses), or raise "
        f"layup_speed"
    )


def width_problem(width: float, extents: tuple[float, float, float]) -> str:
    """``""`` or why a course ``width`` [m] is too wide for a mandrel of bounding-box ``extents`` [m]."""
    ext = [e for e in extents if e > 1e-3]
    if not ext:
        return ""
    lim = MAX_WIDTH_FRACTION * min(ext)
    if width <= lim:
        return ""
    return (
        f"the course width (tows x tow_width) is {_fmt_len(width)}, more than {MAX_WIDTH_FRACTION:g} x the "
        f"mandrel's smallest extent ({_fmt_len(min(ext))}): at most {_fmt_len(lim)}; fewer or narrower tows"
    )
