"""Ground-station ``.tlog`` (QGroundControl, MAVProxy), read with pymavlink's tlog reader.

The import keeps what it always did: each MAVLink message on ``/mavlink/<NAME>`` (schema
from pymavlink's definitions, units included), ``ATTITUDE`` as ``/state`` at the vehicle's
``time_boot_ms``, accepted resets as ``reset`` events and STATUSTEXT on ``/events``. For the
pole check it also reads armed (``HEARTBEAT.base_mode`` bit 128 of the autopilot), airborne
(``EXTENDED_SYS_STATE.landed_state`` 2 IN_AIR, else assumed while armed), the vehicle type
(``HEARTBEAT.type``, a QuadPlane by ``Q_ENABLE``), parameters (``PARAM_VALUE``). A tlog holds
no controller output. Heartbeat times (the ground station's clock) are put on the vehicle
clock by the median offset between the two over the ATTITUDE messages.

A tlog holds whatever the ground station heard and, from MAVProxy and QGroundControl, what
it sent (its own HEARTBEATs, MAV_TYPE_GCS with MAV_AUTOPILOT_INVALID, and e.g. MANUAL_CONTROL),
often beside gimbals, cameras and companion computers: the vehicle is the system and
component of most autopilot HEARTBEATs, and only its messages make the signals. When its
``time_boot_ms`` restarts (a reboot during the session) the state is its longest boot.
The ATTITUDE channel ``/state`` of an import is written after the pass, each at its log time.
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


#: MAV_TYPE of a ground station's own HEARTBEAT (MAVProxy, QGroundControl).
_MAV_TYPE_GCS = 6
#: A drop of the vehicle's time_boot_ms by more than this is a reboot, s.
_REBOOT_STEP_S = 1.0


class _Collect:
    """What the pole check needs, with the sender of each message: a tlog holds every
    system and component the ground station heard (and, from MAVProxy and QGroundControl
    since 2019, what it sent), so the vehicle is chosen at the end: the system and component
    of most autopilot HEARTBEATs."""

    def __init__(self) -> None:
        #: (sender, time_boot_s, roll, rollspeed, pitch, pitchspeed, yaw, yawspeed, log_s)
        self.att: list[tuple[tuple[int, int], float, float, float, float, float, float,
                             float, float]] = []
        self.hb: list[tuple[tuple[int, int], float, bool, int]] = []
        self.landed: list[tuple[int, float, bool]] = []
        self.params: dict[int, dict[str, float]] = {}
        self.msgs: list[tuple[int, float, str]] = []
        self.resets: list[tuple[int, float]] = []
        self.targets: list[tuple[int, float, float, float, float, float]] = []
        self.count = 0
        self.last_log_s = 0.0

    def add(self, t_ns: int, msg: Any) -> None:
        self.count += 1
        t_log = t_ns / 1e9
        self.last_log_s = t_log
        name = msg.get_type()
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        sysid = src[0]
        if name == "ATTITUDE":
            self.att.append((src, msg.time_boot_ms / 1000.0, msg.roll, msg.rollspeed,
                             msg.pitch, msg.pitchspeed, msg.yaw, msg.yawspeed, t_log))
        elif name == "HEARTBEAT":
            if msg.autopilot != _MAV_AUTOPILOT_INVALID and msg.type != _MAV_TYPE_GCS:
                self.hb.append((src, t_log, bool(msg.base_mode & _ARMED_BIT), int(msg.type)))
        elif name == "ATTITUDE_TARGET":
            q = msg.q
            self.targets.append((sysid, t_log, float(q[0]), float(q[1]), float(q[2]),
                                 float(q[3])))
        elif name == "EXTENDED_SYS_STATE":
            self.landed.append((sysid, t_log, msg.landed_state == _LANDED_IN_AIR))
        elif name == "PARAM_VALUE":
            pid = msg.param_id
            key = pid if isinstance(pid, str) else pid.decode(errors="replace")
            self.params.setdefault(sysid, {})[key] = float(msg.param_value)
        elif name == "STATUSTEXT":
            self.msgs.append((sysid, t_log, str(msg.text)))
        elif name == "COMMAND_ACK" and msg.command == _RESET_COMMAND and msg.result == 0:
            self.resets.append((sysid, getattr(msg, "result_param2", 0) / 1000.0))

    def vehicle(self) -> tuple[int, int] | None:
        """The (system, component) of most autopilot HEARTBEATs, else of most ATTITUDEs."""
        senders = [h[0] for h in self.hb] or [a[0] for a in self.att]
        if not senders:
            return None
        keys, counts = np.unique(np.asarray(senders), axis=0, return_counts=True)
        k = keys[int(np.argmax(counts))]
        return int(k[0]), int(k[1])

    def vehicle_params(self) -> dict[str, float]:
        v = self.vehicle()
        if v is None:
            return next(iter(self.params.values()), {})
        return self.params.get(v[0], {})

    def _boot(self, v: tuple[int, int] | None) -> tuple[np.ndarray, list[str]]:
        """The vehicle's ATTITUDE rows of its longest boot (time_boot_ms restarts at a
        reboot), and a note when there were several."""
        rows = [a[1:] for a in self.att if v is None or a[0] == v]
        if not rows:
            return np.zeros((0, 8)), []
        a = np.asarray(rows, dtype=float)
        cuts = np.flatnonzero(np.diff(a[:, 0]) < -_REBOOT_STEP_S) + 1
        if not cuts.size:
            return a, []
        parts = np.split(a, cuts)
        best = max(parts, key=lambda p: float(p[-1, 7] - p[0, 7]))
        return best, [f"the vehicle rebooted {cuts.size} time(s) during the tlog "
                      f"(time_boot_ms restarts): the state is its longest boot, "
                      f"{best[-1, 7] - best[0, 7]:.1f} s of the ground station's clock"]

    def state_rows(self) -> np.ndarray:
        """The vehicle's ATTITUDE rows in vehicle-time order: ``[time_boot_s, roll,
        rollspeed, pitch, pitchspeed, yaw, yawspeed, log_s]``."""
        a = self._boot(self.vehicle())[0]
        return a[np.argsort(a[:, 0], kind="stable")] if a.size else a

    def signals(self) -> Signals:
        sig = Signals()
        v = self.vehicle()
        a, _notes = self._boot(v)
        # the median offset between the ground station's clock and the vehicle's, over the
        # ATTITUDE messages of that boot
        off = float(np.median(a[:, 7] - a[:, 0])) if a.size else 0.0
        sig.clock_offset_s = off
        lo, hi = (a[0, 7], a[-1, 7]) if a.size else (-np.inf, np.inf)
        end = (min(self.last_log_s, hi) if a.size else self.last_log_s) - off
        if a.size:
            a = self.state_rows()
            sig.t_state_s, sig.states = a[:, 0], a[:, 1:7]
            dt = np.diff(a[:, 0])
            sig.rates_hz["ATTITUDE"] = float(1 / np.median(dt[dt > 0])) if np.any(dt > 0) else 0
            sig.state_source = "ATTITUDE (roll, rollspeed, pitch, ...) at time_boot_ms"
        sysid = None if v is None else v[0]
        hb = [h for h in self.hb if (v is None or h[0] == v) and lo <= h[1] <= hi]
        if hb:
            sig.armed_s = intervals_from_flags(np.array([h[1] - off for h in hb]),
                                               np.array([h[2] for h in hb]), end)
        landed = [x for x in self.landed if (sysid is None or x[0] == sysid)
                  and lo <= x[1] <= hi]
        if landed:
            sig.airborne_s = intervals_from_flags(np.array([x[1] - off for x in landed]),
                                                  np.array([x[2] for x in landed]), end)
            sig.airborne_source = "EXTENDED_SYS_STATE.landed_state"
        else:
            sig.airborne_s = list(sig.armed_s)
            sig.airborne_source = "assumed airborne while armed (no EXTENDED_SYS_STATE)"
        sig.messages = [(t - off, m) for s, t, m in self.msgs if sysid is None or s == sysid]
        sig.resets_s = sorted(t for s, t in self.resets if sysid is None or s == sysid)
        targets = [x[1:] for x in self.targets if (sysid is None or x[0] == sysid)
                   and lo <= x[1] <= hi]
        if targets:
            tg = np.asarray(targets, dtype=float)
            sig.t_setpoint_s = tg[:, 0] - off
            sig.setpoint_rad = quat_to_euler(tg[:, 1:5])
            sig.setpoint_source = "ATTITUDE_TARGET.q"
        return sig

    def notes(self) -> list[str]:
        """What the reader had to decide about this tlog, one line each."""
        out = self._boot(self.vehicle())[1]
        systems = {h[0] for h in self.hb}
        v = self.vehicle()
        if len(systems) > 1 and v is not None:
            names = ", ".join(f"{s}/{c}" for s, c in sorted(systems))
            out.append(f"{len(systems)} autopilots in the tlog ({names}): the vehicle is "
                       f"system {v[0]} component {v[1]} (most HEARTBEATs)")
        return out

    def kind(self) -> tuple[str, str]:
        v = self.vehicle()
        hb = [h for h in self.hb if v is None or h[0] == v]
        if not hb:
            return "unknown", "no autopilot HEARTBEAT in the tlog"
        types, counts = np.unique([h[3] for h in hb], return_counts=True)
        mt = int(types[np.argmax(counts)])
        kind = MAV_TYPE_KINDS.get(mt, f"other (MAV_TYPE {mt})")
        if kind == "fixed-wing" and self.vehicle_params().get("Q_ENABLE", 0) >= 1:
            return "vtol", f"HEARTBEAT.type {mt} with Q_ENABLE 1 (QuadPlane)"
        return kind, f"HEARTBEAT.type {mt}"


def _messages(p: Path, notes: list[str] | None = None) -> Iterator[tuple[int, Any]]:
    """The tlog's messages; when pymavlink's reader fails part way (garbage after valid
    records, a torn frame), the messages before stay and ``notes`` says where it stopped."""
    n = 0
    try:
        for item in read_tlog(str(p)):
            n += 1
            yield item
    except Exception as exc:  # noqa: BLE001 - a torn frame in pymavlink's reader
        why = f"{type(exc).__name__}: {exc}".splitlines()[0]
        if n == 0:
            raise LogFormatError(f"{p}: not a readable MAVLink tlog: {why}") from None
        if notes is not None:
            notes.append(f"reading stopped after {n} messages: pymavlink's reader failed "
                         f"({why})")


def open_tlog(path: str | Path) -> LogSource:
    """A tlog as a LogSource (one pass, for ``log info`` and ``check-log``).

    Raises
    ------
    LogFormatError
        No MAVLink message in it.
    """
    p = Path(path)
    col = _Collect()
    stopped: list[str] = []
    for t_ns, msg in _messages(p, stopped):
        col.add(t_ns, msg)
    if col.count == 0:
        raise LogFormatError(f"{p}: no MAVLink messages (not a tlog?)")
    kind, why = col.kind()
    params = col.vehicle_params()

    def rows() -> Iterator[Row]:
        for t_ns, msg in _messages(p):
            d = msg.to_dict()
            d["direction"] = "rx"
            yield "/mavlink/" + msg.get_type(), t_ns // 1000, d

    sig = col.signals()
    return LogSource(p, "tlog", {}, rows, params, {"messages": str(col.count)}, kind, why,
                     lambda: sig, col.notes() + stopped, p.stat().st_size)


def import_tlog(path: str | Path, out: str | Path, design_doc: Mapping[str, Any] | None,
                extra_metadata: Mapping[str, str]
                ) -> tuple[int, Signals, dict[str, float], tuple[str, str], list[str]]:
    """Convert a tlog to MCAP at ``out`` (written to ``out.partial``, renamed when complete).

    Returns
    -------
    (messages, signals, parameters, (vehicle kind, how decided), notes)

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
    stopped: list[str] = []
    try:
        for t_ns, msg in _messages(p, stopped):
            rec.mavlink(msg, "rx", t_ns)
            col.add(t_ns, msg)
            name = msg.get_type()
            if name == "COMMAND_ACK" and msg.command == _RESET_COMMAND and msg.result == 0:
                rec.event("reset (from COMMAND_ACK)", "info", "reset",
                          getattr(msg, "result_param2", 0) / 1000.0, t_ns)
            elif name == "STATUSTEXT":
                rec.event(str(msg.text), "info", "vehicle", None, t_ns)
        if col.count == 0:
            raise LogFormatError(f"{p}: no MAVLink messages (not a tlog?)")
        sig = col.signals()
        kind = col.kind()
        # the vehicle's ATTITUDE (of its longest boot), each at its own log time; chosen
        # after the pass, when the vehicle is known
        for row in col.state_rows().tolist():
            rec.state(row[0], (row[1], row[2], row[3], row[4], row[5], row[6]),
                      round(row[7] * 1e9))
        from .source import import_metadata

        params = col.vehicle_params()
        notes = col.notes() + stopped
        for name, meta in import_metadata("tlog", params, {}, kind, sig, notes).items():
            rec.add_metadata(name, meta)
    except BaseException:
        rec.close()
        tmp.unlink(missing_ok=True)
        raise
    rec.close()
    os.replace(tmp, o)
    return col.count, sig, params, kind, notes
