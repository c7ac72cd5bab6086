"""Exceptions raised by the bridge; each is a subclass of a standard exception."""

from __future__ import annotations

__all__ = ["BridgeError", "InputError", "LinkError", "LinkTimeout", "VehicleRefused",
           "RecordingError"]


class BridgeError(Exception):
    """Base class of every error the bridge raises on purpose."""


class InputError(BridgeError, ValueError):
    """An input file or setting is unusable (a design that does not load, a bad option)."""


class LinkError(BridgeError, ValueError):
    """A connection URL is malformed or its socket cannot be opened."""


class LinkTimeout(BridgeError, TimeoutError):
    """The peer did not answer in time."""


class VehicleRefused(BridgeError, RuntimeError):
    """The vehicle refused a command or a parameter."""


class RecordingError(BridgeError, OSError):
    """The flight record could not be written (a full disk, a write error)."""
