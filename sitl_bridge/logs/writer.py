"""The MCAP writer of an import: the recorder's file layout (``/state``,
``/torque_setpoint``, ``/events``, the design attachment) plus one channel per logged
message type with the log's own schema, and named metadata records."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..record import Recorder, _dumps

__all__ = ["ImportRecorder"]

#: Flush interval that never comes (an import writes its chunks as they fill).
_NEVER_S = 1e9


class ImportRecorder(Recorder):
    """A :class:`~sitl_bridge.record.Recorder` that also writes foreign message types.

    Chunks are flushed only at the end (an import is not a live flight: ``fsync`` once).
    """

    def __init__(self, path: str | Path, *, design_doc: Mapping[str, Any] | None = None,
                 metadata: Mapping[str, str] | None = None) -> None:
        super().__init__(path, design_doc=design_doc, metadata=metadata,
                         flush_interval_s=_NEVER_S)
        self._schemas: dict[str, tuple[str, Mapping[str, Any]]] = {}
        self._add = self._w.add_message

    def declare(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> None:
        """Say which schema ``topic`` has (the channel is registered on its first row)."""
        self._schemas[topic] = (schema_name, schema)

    def row(self, topic: str, values: dict[str, Any], t_ns: int) -> None:
        """One logged message of a declared topic at ``t_ns`` (log and publish time)."""
        cid = self._channels.get(topic)
        if cid is None:
            name, schema = self._schemas[topic]
            cid = self._channel(topic, name, schema)
        self._write(cid, t_ns, _dumps(values), t_ns)

    def row_json(self, topic: str, data: bytes, t_ns: int) -> None:
        """Like :meth:`row` for a message already encoded as JSON (straight to the MCAP
        writer: an import never flushes before its end)."""
        cid = self._channels.get(topic)
        if cid is None:
            name, schema = self._schemas[topic]
            cid = self._channel(topic, name, schema)
        self._add(cid, t_ns, data, t_ns)
        self.count += 1

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A named MCAP metadata record (string values)."""
        self._w.add_metadata(name, {k: str(v) for k, v in data.items()})
