"""Every exception the bridge raises on purpose; each subclasses a standard exception, so a
caller may catch ``ValueError`` or ``TimeoutError`` without knowing the bridge.

Layer 0: imports nothing. The CLI prints any :class:`BridgeError` as one line and exits with
its code (docs/api.md, "Errors and exit codes").
"""

from __future__ import annotations

__all__ = ["BridgeError", "InputError", "LinkError", "LinkTimeout", "VehicleRefused",
           "RecordingError", "CampaignError", "LogError", "LogFormatError",
           "UnsupportedVehicle", "VaryError", "SitlMissing", "StackError", "WarmError",
           "ParamFileError", "ChildFailed", "LoopMismatch"]


class BridgeError(Exception):
    """Base class of every error the bridge raises on purpose."""


class InputError(BridgeError, ValueError):
    """An input file or setting is unusable (a design that does not load, a bad option)."""


class LoopMismatch(InputError):
    """A design made for one stack's loop used with another stack."""


class LinkError(BridgeError, ValueError):
    """A connection URL is malformed or its socket cannot be opened."""


class LinkTimeout(BridgeError, TimeoutError):
    """The peer did not answer in time."""


class VehicleRefused(BridgeError, RuntimeError):
    """The vehicle refused a command or a parameter.

    Parameters
    ----------
    message : str
        What was refused, in a line.
    command : int, optional
        The ``MAV_CMD`` it refused (a command), else None.
    result : int, optional
        The ``MAV_RESULT`` it answered with (a command), else None.
    param : str, optional
        The parameter it refused or did not keep (a PARAM_SET), else None.

    Attributes
    ----------
    command, result, param
        As given. ``result_name`` is the ``MAV_RESULT`` enum's name (``"DENIED"``...).
    """

    #: MAV_RESULT values and names (MAVLink common.xml), kept here so errors import nothing.
    _RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                     4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED", 7: "COMMAND_LONG_ONLY",
                     8: "COMMAND_INT_ONLY", 9: "COMMAND_UNSUPPORTED_MAV_FRAME"}

    def __init__(self, message: str, *, command: int | None = None, result: int | None = None,
                 param: str | None = None) -> None:
        super().__init__(message)
        self.command = command
        self.result = result
        self.param = param

    @property
    def result_name(self) -> str | None:
        """The name of :attr:`result` (None when there is none)."""
        if self.result is None:
            return None
        return self._RESULT_NAMES.get(self.result, str(self.result))


class RecordingError(BridgeError, OSError):
    """The flight record could not be written (a full disk, a write error)."""


class CampaignError(BridgeError, ValueError):
    """A campaign that cannot start (a DIR holding another campaign, a bad setting)."""


class LogError(BridgeError, ValueError):
    """The file is not a usable flight log (not MCAP, no state, no segment)."""


class LogFormatError(LogError):
    """The file is none of the flight-log formats this tool reads."""


class UnsupportedVehicle(LogError):
    """The log is of a vehicle the attitude model does not describe (fixed-wing, rover...)."""


class VaryError(BridgeError, ValueError):
    """A SPEC that cannot be sampled; the message names the item and what to write."""


class SitlMissing(BridgeError, FileNotFoundError):
    """The SITL binaries are not where the setting says."""


class StackError(BridgeError, RuntimeError):
    """A flight stack did not start, or stopped, or did not do what was asked."""


class WarmError(BridgeError, RuntimeError):
    """The warm streamer failed or stopped answering (the worker is started afresh)."""


class ParamFileError(BridgeError, ValueError):
    """A parameter file is malformed; the message names the file and line."""


class ChildFailed(BridgeError, RuntimeError):
    """A child ended, or did not answer in time, before it was ready.

    Attributes
    ----------
    returncode : int or None
        Its exit status (None: still running when the wait gave up).
    """

    def __init__(self, message: str, returncode: int | None) -> None:
        super().__init__(message)
        self.returncode = returncode
