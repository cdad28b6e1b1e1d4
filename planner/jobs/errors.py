"""The job-file error: which file, which field, which line, which values are allowed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from kinematics.errors import CoafpError

__all__ = ["JobFileError", "JobProblem"]


@dataclass(frozen=True)
class JobProblem:
    """One problem in a job file.

    Attributes:
        field: dotted field path (``plies[1].angle``) or ``""`` for the file itself.
        message: what is wrong, with the allowed values where there is a closed set or a range.
        line: 1-based line in the file, when it could be located.
    """

    field: str
    message: str
    line: int | None = None

    def format(self, path: Path | str | None) -> str:
        """``file:line: field: message`` (parts that are unknown are left out)."""
        where = str(path) if path is not None else "<job>"
        if self.line is not None:
            where += f":{self.line}"
        return f"{where}: {self.field}: {self.message}" if self.field else f"{where}: {self.message}"


class JobFileError(CoafpError, ValueError):
    """A job file (or a file it refers to) is malformed; ``problems`` lists every problem found.

    Attributes:
        path: the job file.
        problems: the problems, in file order where known.
    """

    def __init__(self, path: Path | str | None, problems: list[JobProblem]):
        self.path = Path(path) if path is not None else None
        self.problems = list(problems)
        super().__init__("\n".join(p.format(self.path) for p in self.problems) or f"{path}: invalid job")

    @property
    def fields(self) -> list[str]:
        """The dotted field paths named by the problems."""
        return [p.field for p in self.problems]
