"""Job files: TOML planning jobs validated with pydantic (:mod:`.schema`), read by :func:`load_job`."""

from .errors import JobFileError, JobProblem
from .load import PIPELINE_VERSION, Job, build_cell, load_cell_file, load_job, parse_job
from .schema import EXPORT_FORMATS, MANDREL_KINDS, PATH_KINDS, JobSpec

__all__ = [
    "Job",
    "JobFileError",
    "JobProblem",
    "JobSpec",
    "load_job",
    "parse_job",
    "load_cell_file",
    "build_cell",
    "PIPELINE_VERSION",
    "EXPORT_FORMATS",
    "MANDREL_KINDS",
    "PATH_KINDS",
]
