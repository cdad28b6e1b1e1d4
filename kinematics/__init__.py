"""coafp.kinematics: transforms, serial robots, the 6-RSS platform, the spindle and the cell."""

from .errors import CoafpError, ConvergenceError, InvalidInputError, UnreachableError

__all__ = ["CoafpError", "ConvergenceError", "InvalidInputError", "UnreachableError"]
