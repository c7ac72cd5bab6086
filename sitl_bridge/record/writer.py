"""Flight recording to MCAP (the ``mcap`` package's writer, zstd chunks).

Channels (JSON messages, JSON Schema schemas, as Foxglove documents them):

* ``/mavlink/<NAME>``: every MAVLink message seen in either direction; one schema per
  message type generated from pymavlink's field definitions (title = the MAVLink name,
  units in each field's description); a ``direction`` field says ``rx`` or ``tx``.
* ``/state``: the state the streamer fed back, ``[phi, p, theta, q, psi, r]`` (Euler
  angles, body rates), units in the field names.
* ``/torque_setpoint``: what the bridge commanded, N m and normalized.
* ``/excitation``: the known excitation (PRBS) inside each torque setpoint, same fields.
* ``/events``: ``foxglove.Log`` (arming, resets, parameters, failsafe, watchdog).

log_time is when this process received or sent the message (ns since the epoch);
publish_time is the message's own timestamp where it has one (``time_boot_ms`` or
``time_usec``, as ns of vehicle time), else the log time. The design travels as the
``design.json`` attachment and as the ``mavquad.design`` metadata record. A chunk reaches the
disk at least every ``flush_interval_s`` (default 1 s), so a writer killed with SIGKILL loses
at most about that much; :meth:`Recorder.close` finishes the file with its summary.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from ..link.transport import mavlink
from ..version import __version__

__all__ = ["Recorder", "STATE_FIELDS", "TORQUE_FIELDS", "LOG_LEVEL", "mavlink_schema", "dumps"]

STATE_FIELDS = ("phi_rad", "p_rad_s", "theta_rad", "q_rad_s", "psi_rad", "r_rad_s")
TORQUE_FIELDS = ("roll_nm", "pitch_nm", "yaw_nm", "roll_norm", "pitch_norm", "yaw_norm")
#: foxglove.Log levels.
LOG_LEVEL = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
_NUMBER_TYPES = {"float", "double"}
_INT_TYPES = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
              "uint64_t", "uint8_t_mavlink_version"}
_FOXGLOVE_LOG = {
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "title": "time",
                      "properties": {"sec": {"type": "integer", "minimum": 0},
                                     "nsec": {"type": "integer", "minimum": 0,
                                              "maximum": 999999999}}},
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}}}


def _field_schema(ftype: str, units: str, length: int) -> dict[str, Any]:
    base: dict[str, Any]
    if ftype == "char":
        base = {"type": "string"}
        length = 0
    elif ftype in _NUMBER_TYPES:
        base = {"type": "number"}
    else:
        base = {"type": "integer"}
    if units:
        base["description"] = f"units: {units}"
    if length:
        arr: dict[str, Any] = {"type": "array", "items": base, "maxItems": length}
        if units:
            arr["description"] = f"units: {units}"
        return arr
    return base


def mavlink_schema(msg_cls: Any) -> dict[str, Any]:
    """JSON Schema of a pymavlink message class, titled with the MAVLink name."""
    props: dict[str, Any] = {"mavpackettype": {"type": "string"},
                             "direction": {"type": "string", "enum": ["rx", "tx"]}}
    units = getattr(msg_cls, "fieldunits_by_name", {}) or {}
    for name, ftype, length in zip(msg_cls.fieldnames, msg_cls.fieldtypes,
                                   msg_cls.array_lengths, strict=True):
        props[name] = _field_schema(ftype, units.get(name, ""), length)
    return {"title": msg_cls.msgname, "type": "object", "properties": props}


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, bytes | bytearray):
        return value.decode("utf-8", "replace")
    return value


def dumps(obj: dict[str, Any]) -> bytes:
    try:
        return json.dumps(obj, allow_nan=False, separators=(",", ":")).encode()
    except (ValueError, TypeError):
        return json.dumps({k: _clean(v) for k, v in obj.items()}, allow_nan=False,
                          separators=(",", ":")).encode()


class Recorder:
    """Writes one flight to an MCAP file.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.mcap`` file to create.
    design_doc : mapping, optional
        The design document, attached as ``design.json`` with its key facts as metadata.
    metadata : mapping of str to str, optional
        Flight facts (mode, rates, ...) stored as the ``mavquad.flight`` metadata record.
    flush_interval_s : float
        Longest time between chunks reaching the disk, s.
    clock_ns : callable
        Wall clock in ns for log_time.
    """

    def __init__(self, path: str | Path, *, design_doc: Mapping[str, Any] | None = None,
                 metadata: Mapping[str, str] | None = None, flush_interval_s: float = 1.0,
                 clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.path = Path(path)
        self.clock_ns = clock_ns
        self.flush_interval_ns = int(flush_interval_s * 1e9)
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._w = self._open_writer()
        self._channels: dict[str, int] = {}
        self._last_flush_ns = clock_ns()
        self.count = 0
        self.closed = False
        if design_doc is not None:
            self._attach_design(design_doc)
        if metadata:
            self._w.add_metadata("mavquad.flight", {k: str(v) for k, v in metadata.items()})
        self._flush()

    def _attach_design(self, doc: Mapping[str, Any]) -> None:
        from mavquad.design import design_hash

        now = self.clock_ns()
        blob = json.dumps(doc, indent=2).encode()
        self._w.add_attachment(now, now, "design.json", "application/json", blob)
        af = doc.get("airframe", {})
        self._w.add_metadata("mavquad.design", {
            "K": json.dumps(doc.get("K")),
            "desired_poles": json.dumps(doc.get("desired_poles")),
            "poles": json.dumps(doc.get("poles")),
            "gamma": str(doc.get("gamma")),
            "radius": str(doc.get("radius")),
            "design_hash": design_hash(doc),
            "tool_version": str(doc.get("tool_version")),
            "airframe": str(af.get("name", "")),
            "schema": str(doc.get("schema")),
        })

    def _channel(self, topic: str, schema_name: str, schema: Mapping[str, Any]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._w.register_schema(schema_name, "jsonschema",
                                          json.dumps(schema).encode())
            cid = self._w.register_channel(topic, "json", sid)
            self._channels[topic] = cid
        return cid

    def _write(self, cid: int, log_ns: int, data: bytes, publish_ns: int) -> None:
        self._w.add_message(cid, log_ns, data, publish_ns)
        self.count += 1
        if log_ns - self._last_flush_ns >= self.flush_interval_ns:
            self._flush()

    def _open_writer(self) -> Any:
        """The MCAP writer on ``self._fh``, started (a subclass may write with another)."""
        w = Writer(self._fh, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"sitl-bridge {__version__}")
        return w

    def _flush(self) -> None:
        self._w.flush()
        os.fsync(self._fh.fileno())
        self._last_flush_ns = self.clock_ns()

    # -- what the bridge records ------------------------------------------------------
    def mavlink(self, msg: Any, direction: str, log_ns: int | None = None) -> None:
        """One MAVLink message, received (``rx``) or sent (``tx``) at ``log_ns``."""
        name = msg.get_type()
        topic = "/mavlink/" + name
        cid = self._channels.get(topic)
        if cid is None:
            cls = mavlink.mavlink_map.get(msg.get_msgId())
            if cls is None:
                return
            cid = self._channel(topic, name, mavlink_schema(cls))
        d = msg.to_dict()
        d["direction"] = direction
        now = self.clock_ns() if log_ns is None else log_ns
        stamp = getattr(msg, "time_usec", None)
        if stamp:
            pub = int(stamp) * 1000
        else:
            ms = getattr(msg, "time_boot_ms", None)
            pub = int(ms) * 1_000_000 if ms else now
        if not 0 <= pub < 1 << 64:  # a corrupted or hostile time field
            pub = now
        self._write(cid, now, dumps(d), pub)

    def state(self, t_vehicle_s: float, x: tuple[float, ...], log_ns: int | None = None) -> None:
        """The state ``[phi, phi_dot, theta, theta_dot, psi, psi_dot]`` at vehicle time."""
        cid = self._channels.get("/state")
        if cid is None:
            props = {"t_vehicle_s": {"type": "number", "description": "units: s"}}
            props.update({f: {"type": "number"} for f in STATE_FIELDS})
            cid = self._channel("/state", "mavquad.State",
                                {"title": "mavquad.State", "type": "object", "properties": props})
        d = dict(zip(STATE_FIELDS, x, strict=True))
        d["t_vehicle_s"] = t_vehicle_s
        now = self.clock_ns() if log_ns is None else log_ns
        self._write(cid, now, dumps(d), int(t_vehicle_s * 1e9))

    def torque(self, t_vehicle_s: float, torque_nm: tuple[float, float, float],
               normalized: tuple[float, float, float], log_ns: int | None = None,
               topic: str = "/torque_setpoint") -> None:
        """A torque setpoint, N m and normalized (``topic="/excitation"``: the known
        excitation the setpoint contains)."""
        cid = self._channels.get(topic)
        if cid is None:
            props = {"t_vehicle_s": {"type": "number", "description": "units: s"}}
            props.update({f: {"type": "number"} for f in TORQUE_FIELDS})
            cid = self._channel(topic, "mavquad.TorqueSetpoint",
                                {"title": "mavquad.TorqueSetpoint", "type": "object",
                                 "properties": props})
        d = dict(zip(TORQUE_FIELDS, (*torque_nm, *normalized), strict=True))
        d["t_vehicle_s"] = t_vehicle_s
        now = self.clock_ns() if log_ns is None else log_ns
        self._write(cid, now, dumps(d), int(t_vehicle_s * 1e9))

    def event(self, text: str, level: str = "info", name: str = "sitl-bridge",
              t_vehicle_s: float | None = None, log_ns: int | None = None) -> None:
        """A foxglove.Log line on ``/events``."""
        cid = self._channel("/events", "foxglove.Log", _FOXGLOVE_LOG)
        now = self.clock_ns() if log_ns is None else log_ns
        d = {"timestamp": {"sec": now // 1_000_000_000, "nsec": now % 1_000_000_000},
             "level": LOG_LEVEL[level], "message": text, "name": name, "file": "", "line": 0}
        pub = now if t_vehicle_s is None else int(t_vehicle_s * 1e9)
        self._write(cid, now, dumps(d), pub)

    def close(self) -> None:
        """Finish the file (summary, footer) and close it."""
        if self.closed:
            return
        self.closed = True
        self._w.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
