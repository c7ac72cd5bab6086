"""The MCAP writer of an import: the recorder's file layout (``/state``,
``/torque_setpoint``, ``/events``, the design attachment) plus one channel per logged
message type with the log's own schema, and named metadata records.

ULog and DataFlash imports write through the Foxglove SDK's MCAP writer (``foxglove-sdk``, a
Rust core): the pure-Python ``mcap`` writer the live recorder uses costs about 4 us per
message, which for a PX4 ULog is 4x pyulog's own parse of the file. The file is the same
kind of MCAP (zstd chunks, message and chunk indexes, statistics, summary offsets, CRCs)
and reads with the ``mcap`` reader. The SDK writes one time per message (publish time =
log time), so a tlog import, whose messages carry the vehicle's own time as publish time,
keeps the ``mcap`` writer (``publish_times=True``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import orjson

from ..record.writer import STATE_FIELDS, TORQUE_FIELDS, Recorder, dumps

__all__ = ["ImportRecorder", "McapSdkWriter"]

#: Flush interval that never comes (an import writes its chunks as they fill).
_NEVER_S = 1e9
#: zstd level 1: 2.38 MB against 2.37 MB at the default level (3) on the shared PX4 ULog's
#: messages, and 8 ms less CPU (issue 14's measurement, benchmarks/logs.py's file).
_ZSTD_LEVEL = 1

#: A channel's writer: (JSON bytes, log time in ns).
LogFn = Callable[[bytes, int], None]


class McapSdkWriter:
    """The part of ``mcap.writer.Writer``'s interface a :class:`Recorder` uses, written by the
    Foxglove SDK's MCAP writer into ``fh`` (an open binary file).

    Every message's publish time is its log time (the SDK writes one time).
    """

    def __init__(self, fh: IO[bytes]) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._foxglove = foxglove
        self._ctx = foxglove.Context()
        self._fh = fh
        self._options = MCAPWriteOptions(compression=MCAPCompression.Zstd, profile="",
                                         compression_level=_ZSTD_LEVEL,
                                         compression_threads=0)
        self._mcap: Any = None
        self._schemas: list[tuple[str, str, bytes]] = []
        #: Channel id -> that channel's :data:`LogFn`.
        self.log_fns: dict[int, LogFn] = {}

    def start(self, profile: str = "", library: str = "") -> None:
        """Write the header (``profile`` empty; the SDK names itself as the library)."""
        self._mcap = self._foxglove.open_mcap(self._fh, context=self._ctx,
                                              writer_options=self._options)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema, written with its first channel; its id."""
        self._schemas.append((name, encoding, data))
        return len(self._schemas)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        """A channel on ``topic`` with schema ``schema_id``; its id."""
        name, encoding, data = self._schemas[schema_id - 1]
        ch = self._foxglove.Channel(topic, message_encoding=message_encoding, context=self._ctx,
                                    schema=self._foxglove.Schema(name=name, encoding=encoding,
                                                                 data=data))
        cid = int(ch.id())
        self.log_fns[cid] = ch.base.log
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """One message (``publish_time`` is not written: see the class docstring)."""
        self.log_fns[channel_id](data, log_time)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A named metadata record (the SDK writes none for an empty ``data``)."""
        self._mcap.write_metadata(name, dict(data))

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        """An attachment."""
        self._mcap.attach(log_time=log_time, create_time=create_time, name=name,
                          media_type=media_type, data=data)

    def flush(self) -> None:
        """Finish the current chunk and write it."""
        self._mcap.flush()

    def finish(self) -> None:
        """Write the summary and footer."""
        self._mcap.close()


class ImportRecorder(Recorder):
    """A :class:`~sitl_bridge.record.writer.Recorder` that also writes foreign message types.

    Chunks are flushed only at the end (an import is not a live flight: ``fsync`` once).

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.mcap`` file to create.
    design_doc : mapping, optional
        A design, attached as the recorder attaches it.
    metadata : mapping of str to str, optional
        The ``mavquad.flight`` metadata record.
    publish_times : bool
        Keep each message's own publish time (the ``mcap`` writer); False: publish time =
        log time, written by the Foxglove SDK (:class:`McapSdkWriter`).
    """

    def __init__(self, path: str | Path, *, design_doc: Mapping[str, Any] | None = None,
                 metadata: Mapping[str, str] | None = None, publish_times: bool = False
                 ) -> None:
        self._schemas: dict[str, tuple[str, Mapping[str, Any]]] = {}
        #: topic -> its :data:`LogFn`, once registered.
        self._logs: dict[str, LogFn] = {}
        self._sdk: McapSdkWriter | None = None
        self._publish_times = publish_times
        super().__init__(path, design_doc=design_doc, metadata=metadata,
                         flush_interval_s=_NEVER_S)

    def _open_writer(self) -> Any:
        """The ``mcap`` writer with ``publish_times``, else the Foxglove SDK's."""
        if self._publish_times:
            return super()._open_writer()
        self._sdk = McapSdkWriter(self._fh)
        self._sdk.start()
        return self._sdk

    def declare(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> None:
        """Say which schema ``topic`` has (the channel is registered on its first row)."""
        self._schemas[topic] = (schema_name, schema)

    def _channel(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        cid = super()._channel(topic, schema_name, schema)
        if topic not in self._logs:
            if self._sdk is not None:
                self._logs[topic] = self._sdk.log_fns[cid]
            else:
                add = self._w.add_message

                def log(data: bytes, t_ns: int) -> None:
                    add(cid, t_ns, data, t_ns)
                self._logs[topic] = log
        return cid

    def row(self, topic: str, values: dict[str, Any], t_ns: int) -> None:
        """One logged message of a declared topic at ``t_ns`` (log and publish time),
        encoded by ``orjson`` (NaN as null), else, for what it does not take (bytes, integers
        past 64 bits), by the recorder's encoder."""
        try:
            data = orjson.dumps(values)
        except orjson.JSONEncodeError:
            data = dumps(values)
        self.row_json(topic, data, t_ns)

    def row_json(self, topic: str, data: bytes, t_ns: int) -> None:
        """Like :meth:`row` for a message already encoded as JSON (straight to the MCAP
        writer: an import never flushes before its end)."""
        log = self._logs.get(topic)
        if log is None:
            name, schema = self._schemas[topic]
            self._channel(topic, name, schema)
            log = self._logs[topic]
        log(data, t_ns)
        self.count += 1

    def state(self, t_vehicle_s: float, x: tuple[float, ...], log_ns: int | None = None) -> None:
        """As :meth:`Recorder.state`; with the SDK writer (publish time = log time) encoded
        by ``orjson``."""
        log = self._logs.get("/state") if self._sdk is not None else None
        if log is None or log_ns is None:
            super().state(t_vehicle_s, x, log_ns)
            return
        d = dict(zip(STATE_FIELDS, x, strict=True))
        d["t_vehicle_s"] = t_vehicle_s
        log(orjson.dumps(d), log_ns)
        self.count += 1

    def torque(self, t_vehicle_s: float, torque_nm: tuple[float, float, float],
               normalized: tuple[float, float, float], log_ns: int | None = None,
               topic: str = "/torque_setpoint") -> None:
        """As :meth:`Recorder.torque`; with the SDK writer encoded by ``orjson`` (a NaN,
        N m without an airframe, as null, as the recorder writes it)."""
        log = self._logs.get(topic) if self._sdk is not None else None
        if log is None or log_ns is None:
            super().torque(t_vehicle_s, torque_nm, normalized, log_ns, topic)
            return
        d = dict(zip(TORQUE_FIELDS, (*torque_nm, *normalized), strict=True))
        d["t_vehicle_s"] = t_vehicle_s
        log(orjson.dumps(d), log_ns)
        self.count += 1

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A named MCAP metadata record (string values)."""
        self._w.add_metadata(name, {k: str(v) for k, v in data.items()})
