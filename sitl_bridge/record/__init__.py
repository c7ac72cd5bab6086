"""Layer 3, flight records: the MCAP writer and the recording child process.

* :mod:`.writer`: :class:`.writer.Recorder`, MCAP channels and schemas of a flight;
* :mod:`.child`: the recording child (``python -m sitl_bridge.record.child``) and its pipe
  protocol (a frame header, then the record), public because the campaign's post child
  speaks it too.
"""

from __future__ import annotations

__all__: list[str] = []
