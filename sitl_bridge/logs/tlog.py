"""Ground-station ``.tlog`` (QGroundControl, MAVProxy), read with pymavlink's tlog reader.

The import keeps what it always did: each MAVLink message on ``/mavlink/<NAME>`` (schema
from pymavlink's definitions, units included), ``ATTITUDE`` as ``/state`` at the vehicle's
``time_boot_ms``, accepted resets as ``reset`` events and STATUSTEXT on ``/events``. For the
pole check it also reads armed (``HEARTBEAT.base_mode`` bit 128 of the autopilot), airborne
(``EXTENDED_SYS_STATE.landed_state`` 2 IN_AIR, else assumed while armed), the vehicle type
(``HEARTBEAT.type``), parameters (``PARAM_VALUE``). A tlog holds no controller output.
Heartbeat times (the ground station's clock) are put on the vehicle clock by the median
offset between the two over the ATTITUDE messages.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..link.transport import read_tlog
from .detect import LogFormatError
from .source import LogSource, Row, Signals, intervals_from_flags
from .ulog import MAV_TYPE_KINDS, quat_to_euler
from .writer import ImportRecorder

__all__ = ["open_tlog", "import_tlog"]

_ARMED_BIT = 128
_MAV_AUTOPILOT_INVALID = 8
_LANDED_IN_AIR = 2
_RESET_COMMAND = 31010


class _Collect:
    def __init__(self) -> None:
        self.att: list[tuple[float, float, float, float, float, float, float]] = []
        self.offsets: list[float] = []
        self.hb: list[tuple[float, bool, int]] = []
        self.landed: list[tuple[float, bool]] = []
        self.params: dict[str, float] = {}
        self.msgs: list[tuple[float, str]] = []
        self.resets: list[float] = []
        self.targets: list[tuple[float, float, float, float, float]] = []
        self.count = 0
        self.last_log_s = 0.0

    def add(self, t_ns: int, msg: Any) -> None:
        self.count += 1
        t_log = t_ns / 1e9
        self.last_log_s = t_log
        name = msg.get_type()
        if name == "ATTITUDE":
            t = msg.time_boot_ms / 1000.0
            self.att.append((t, msg.roll, msg.rollspeed, msg.pitch, msg.pitchspeed, msg.yaw,
                             msg.yawspeed))
            self.offsets.append(t_log - t)
        elif name == "HEARTBEAT" and msg.autopilot != _MAV_AUTOPILOT_INVALID:
            self.hb.append((t_log, bool(msg.base_mode & _ARMED_BIT), int(msg.type)))
        elif name == "ATTITUDE_TARGET":
            q = msg.q
            self.targets.append((t_log, float(q[0]), float(q[1]), float(q[2]), float(q[3])))
        elif name == "EXTENDED_SYS_STATE":
            self.landed.append((t_log, msg.landed_state == _LANDED_IN_AIR))
        elif name == "PARAM_VALUE":
            pid = msg.param_id
            self.params[pid if isinstance(pid, str) else pid.decode()] = float(msg.param_value)
        elif name == "STATUSTEXT":
            self.msgs.append((t_log, str(msg.text)))
        elif name == "COMMAND_ACK" and msg.command == _RESET_COMMAND and msg.result == 0:
            self.resets.append(getattr(msg, "result_param2", 0) / 1000.0)

    def signals(self) -> Signals:
        sig = Signals()
        off = float(np.median(self.offsets)) if self.offsets else 0.0
        end = self.last_log_s - off
        if self.att:
            a = np.asarray(self.att, dtype=float)
            sig.t_state_s, sig.states = a[:, 0], a[:, 1:7]
            dt = np.diff(a[:, 0])
            sig.rates_hz["ATTITUDE"] = float(1 / np.median(dt[dt > 0])) if np.any(dt > 0) else 0
            sig.state_source = "ATTITUDE (roll, rollspeed, pitch, ...) at time_boot_ms"
        if self.hb:
            sig.armed_s = intervals_from_flags(np.array([h[0] - off for h in self.hb]),
                                               np.array([h[1] for h in self.hb]), end)
        if self.landed:
            sig.airborne_s = intervals_from_flags(np.array([x[0] - off for x in self.landed]),
                                                  np.array([x[1] for x in self.landed]), end)
            sig.airborne_source = "EXTENDED_SYS_STATE.landed_state"
        else:
            sig.airborne_s = list(sig.armed_s)
            sig.airborne_source = "assumed airborne while armed (no EXTENDED_SYS_STATE)"
        sig.messages = [(t - off, m) for t, m in self.msgs]
        sig.resets_s = sorted(self.resets)
        if self.targets:
            tg = np.asarray(self.targets, dtype=float)
            sig.t_setpoint_s = tg[:, 0] - off
            sig.setpoint_rad = quat_to_euler(tg[:, 1:5])
            sig.setpoint_source = "ATTITUDE_TARGET.q"
        return sig

    def kind(self) -> tuple[str, str]:
        if not self.hb:
            return "unknown", "no autopilot HEARTBEAT in the tlog"
        types, counts = np.unique([h[2] for h in self.hb], return_counts=True)
        mt = int(types[np.argmax(counts)])
        return MAV_TYPE_KINDS.get(mt, f"other (MAV_TYPE {mt})"), f"HEARTBEAT.type {mt}"


def _messages(p: Path) -> Iterator[tuple[int, Any]]:
    try:
        yield from read_tlog(str(p))
    except Exception as exc:  # noqa: BLE001 - a torn frame in pymavlink's reader
        raise LogFormatError(f"{p}: not a readable MAVLink tlog: {type(exc).__name__}: "
                             f"{exc}".splitlines()[0]) from None


def open_tlog(path: str | Path) -> LogSource:
    """A tlog as a LogSource (one pass, for ``log info`` and ``check-log``).

    Raises
    ------
    LogFormatError
        No MAVLink message in it.
    """
    p = Path(path)
    col = _Collect()
    counts: dict[str, int] = {}
    for t_ns, msg in _messages(p):
        col.add(t_ns, msg)
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    if col.count == 0:
        raise LogFormatError(f"{p}: no MAVLink messages (not a tlog?)")
    kind, why = col.kind()

    def rows() -> Iterator[Row]:
        for t_ns, msg in _messages(p):
            d = msg.to_dict()
            d["direction"] = "rx"
            yield "/mavlink/" + msg.get_type(), t_ns // 1000, d

    sig = col.signals()
    return LogSource(p, "tlog", {}, rows, col.params, {"messages": str(col.count)}, kind, why,
                     lambda: sig, [], p.stat().st_size)


def import_tlog(path: str | Path, out: str | Path, design_doc: Mapping[str, Any] | None,
                extra_metadata: Mapping[str, str]) -> tuple[int, Signals, dict[str, float],
                                                          tuple[str, str]]:
    """Convert a tlog to MCAP at ``out`` (written to ``out.partial``, renamed when complete).

    Returns
    -------
    (messages, signals, parameters, (vehicle kind, how decided))

    Raises
    ------
    LogFormatError
        Nothing readable in it (no output file is left).
    """
    p, o = Path(path), Path(out)
    tmp = o.with_name(o.name + ".partial")
    col = _Collect()
    try:
        rec = ImportRecorder(tmp, design_doc=design_doc,  # publish time = the vehicle's
                             metadata={"imported_from": str(p), **dict(extra_metadata)},
                             publish_times=True)
    except OSError as exc:
        raise LogFormatError(f"{o}: cannot write: {exc.strerror}") from None
    try:
        for t_ns, msg in _messages(p):
            rec.mavlink(msg, "rx", t_ns)
            col.add(t_ns, msg)
            name = msg.get_type()
            if name == "ATTITUDE":
                rec.state(msg.time_boot_ms / 1000.0, (msg.roll, msg.rollspeed, msg.pitch,
                                                      msg.pitchspeed, msg.yaw, msg.yawspeed),
                          t_ns)
            elif name == "COMMAND_ACK" and msg.command == _RESET_COMMAND and msg.result == 0:
                rec.event("reset (from COMMAND_ACK)", "info", "reset",
                          getattr(msg, "result_param2", 0) / 1000.0, t_ns)
            elif name == "STATUSTEXT":
                rec.event(str(msg.text), "info", "vehicle", None, t_ns)
        if col.count == 0:
            raise LogFormatError(f"{p}: no MAVLink messages (not a tlog?)")
        sig = col.signals()
        kind = col.kind()
        from .source import import_metadata

        for name, meta in import_metadata("tlog", col.params, {}, kind, sig).items():
            rec.add_metadata(name, meta)
    except BaseException:
        rec.close()
        tmp.unlink(missing_ok=True)
        raise
    rec.close()
    os.replace(tmp, o)
    return col.count, sig, col.params, kind
