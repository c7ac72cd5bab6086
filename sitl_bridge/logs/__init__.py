"""Flight-log formats: recognising them by content and reading them (PX4 ULog, ArduPilot
DataFlash, ground-station tlog) into MCAP and into :class:`sitl_bridge.check.poles.FlightLog`.

* :mod:`.detect`: the format from the file's first bytes, never its name.
* :mod:`.ulog`, :mod:`.dataflash`, :mod:`.tlog`: one reader per format (pyulog, pymavlink's
  DFReader, pymavlink's tlog reader), each giving a :class:`.source.LogSource`.
* :mod:`.convert`: ``log import`` (a source to MCAP) and loading a source as a FlightLog.
* :mod:`.precheck`: can this log decide a pole check at all (armed, airborne, rates, input)?
* :mod:`.stackparams`: the K a log's own MC_* / ATC_* parameters fly, and its poles.
"""

from __future__ import annotations

__all__: list[str] = []
