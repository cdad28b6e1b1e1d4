"""The exception hierarchy of coafp.

Every error raised at a public boundary derives from :class:`CoafpError`; the ones caused by the
caller's input also derive from :class:`ValueError`, so ``except ValueError`` keeps working.
"""

from __future__ import annotations


class CoafpError(Exception):
    """Base class of every coafp error."""


class InvalidInputError(CoafpError, ValueError):
    """An argument has the wrong shape, a non-finite value or an invalid value (the message names it)."""


class UnreachableError(CoafpError):
    """A pose cannot be reached by a machine.

    Attributes:
        reason: one of ``"out_of_reach"``, ``"outside_limits"``, ``"singular"``.
        index: the index of the offending pose in a batch (or ``None``).
    """

    def __init__(self, message: str, reason: str = "out_of_reach", index: int | None = None):
        super().__init__(message)
        self.reason = reason
        self.index = index


class ConvergenceError(CoafpError):
    """A numerical method did not converge; ``result`` carries the last iterate and its residual."""

    def __init__(self, message: str, result: object | None = None):
        super().__init__(message)
        self.result = result
