"""Exceptions raised by the design core.

Every error is a subclass of a standard exception so callers can catch either the
precise class or the standard one. The command line turns each into a one-line
message and a non-zero exit code.
"""

from __future__ import annotations

__all__ = [
    "MavquadError",
    "AirframeError",
    "ShapeError",
    "DesignInputError",
    "InfeasibleDesign",
    "StructureError",
    "DesignFileError",
]


class MavquadError(Exception):
    """Base class of every error the design core raises on purpose."""


class AirframeError(MavquadError, ValueError):
    """An airframe constant is missing, not finite, or out of its physical range."""


class ShapeError(MavquadError, ValueError):
    """A matrix or vector argument has the wrong shape."""


class DesignInputError(MavquadError, ValueError):
    """A design specification is inconsistent (poles, gamma line, radius, fixed gains)."""


class InfeasibleDesign(MavquadError, ValueError):
    """No gains retain the desired poles with every residue pole left of the gamma line."""


class StructureError(MavquadError, ValueError):
    """The structure of K or A(q) is outside what a method supports."""


class DesignFileError(MavquadError, ValueError):
    """A design document is malformed or has an unknown schema version."""
