"""ArduPilot DataFlash (``.bin``), read with pymavlink's DFReader (ArduPilot's own reader).

Channels: ``/dataflash/<NAME>`` for every message type (FMT, FMTU, UNIT, MULT and PARM
included); multi-instance types (IMU, BARO, ...) keep their instance field (named in the
schema) in one channel per type. Each JSON schema comes from the log's FMT record (field
order, format characters) and its FMTU/UNIT/MULT records (each field's unit with the
multiplier folded in, as DFReader derives them: e.g. ``TimeUS`` in ``µs``). Values are as
DFReader returns them: scaled where the format character itself scales (``c`` = centi,
``L`` = 1e-7 degrees), otherwise raw, with the unit saying what they are.

Signals for the pole check (ArduCopter 4.x names and units):

* ``/state``: ``ANG.Roll/Pitch/Yaw`` (deg, yaw unwrapped; the attitude controller's attitude
  at its loop rate, logged by 4.5+ with fast attitude logging), else ``ATT`` (10 Hz), with
  the body rates ``RATE.R/P/Y`` (deg/s) interpolated to those times; in rad and rad/s. The
  attitude setpoint is the same message's ``DesRoll/DesPitch/DesYaw``.
* controller output: ``RATE.ROut/POut/YOut``, the rate controllers' outputs that the motor
  mixer takes, normalized (+-1 = full roll/pitch/yaw authority of the mixer).
* armed: ``ARM.ArmState`` (4.1+), else ``EV`` ids 10 ARMED / 11 DISARMED; airborne: ``EV``
  28 NOT_LANDED / 18 LAND_COMPLETE, else assumed while armed.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .detect import LogFormatError
from .source import LogSource, Row, Signals, intervals_from_flags

__all__ = ["open_dataflash"]

_EV_ARMED, _EV_DISARMED = 10, 11
_EV_LAND_COMPLETE, _EV_NOT_LANDED = 18, 28
_INT_CHARS = set("bBhHiIMqQ")
#: Where DFReader's prints about skipped bytes go while reading records.
class _Discard(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


_SINK = _Discard()
#: Records held back at most while waiting for the log's first TimeUS.
_FIRST_TIME_SCAN = 10_000
_STR_CHARS = set("nNZ")
#: Firmware name -> vehicle kind (the first word of VER.FWS / the first MSG).
_FIRMWARE_KINDS = {"ArduCopter": "multirotor", "ArduPlane": "fixed-wing",
                   "ArduRover": "rover", "Rover": "rover", "ArduSub": "other (submarine)",
                   "Blimp": "other (blimp)", "AntennaTracker": "other (antenna tracker)",
                   "ArduHeli": "other (helicopter)"}


def _schema(fmt: Any) -> dict[str, Any]:
    props: dict[str, Any] = {"mavpackettype": {"type": "string"}}
    units = fmt.units or [""] * len(fmt.columns)
    for col, ch, unit in zip(fmt.columns, fmt.format, units, strict=False):
        if ch in _STR_CHARS:
            prop: dict[str, Any] = {"type": "string"}
        elif ch == "a":
            prop = {"type": "array", "items": {"type": "integer"}, "maxItems": 32}
        elif ch in _INT_CHARS:
            prop = {"type": "integer"}
        else:
            prop = {"type": "number"}
        desc = f"DataFlash format '{ch}'"
        if unit:
            desc += f"; units: {unit}"
        prop["description"] = desc
        props[col] = prop
    doc: dict[str, Any] = {"title": fmt.name, "type": "object", "properties": props,
                           "description": f"ArduPilot DataFlash message {fmt.name} (type "
                                          f"{fmt.type}), from the log's FMT/FMTU records"}
    if fmt.instance_field:
        doc["description"] += f"; instance field {fmt.instance_field}"
    return doc


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """DFReader and its compiled indexer print complaints about bad bytes to stdout and to
    the stderr file descriptor; our own one-line errors say what matters."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            with contextlib.redirect_stdout(io.StringIO()), \
                    contextlib.redirect_stderr(io.StringIO()):
                yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _open(p: Path) -> Any:
    from pymavlink import DFReader

    try:
        with _quiet():
            return DFReader.DFReader_binary(str(p), zero_time_base=True)
    except Exception as exc:  # noqa: BLE001 - DFReader raises bare Exception, struct.error
        raise LogFormatError(f"{p}: not a readable ArduPilot DataFlash log: "
                             f"{type(exc).__name__}: {exc}".splitlines()[0]) from None


class _Collect:
    """Accumulates the pole-check signals while the rows stream past."""

    def __init__(self) -> None:
        self.att: list[tuple[float, ...]] = []
        self.ang: list[tuple[float, ...]] = []
        self.rate: list[tuple[float, float, float, float, float, float, float]] = []
        self.arm: list[tuple[float, bool]] = []
        self.ev_arm: list[tuple[float, bool]] = []
        self.ev_air: list[tuple[float, bool]] = []
        self.msgs: list[tuple[float, str]] = []
        self.params: dict[str, float] = {}
        self.firmware = ""
        self.missing: set[str] = set()
        self.last_s = 0.0
        self.done = False

    def add(self, name: str, t_s: float, d: dict[str, Any]) -> None:
        self.last_s = max(self.last_s, t_s)
        try:
            if name == "ATT":
                self.att.append((t_s, d["Roll"], d["Pitch"], d["Yaw"], d["DesRoll"],
                                 d["DesPitch"], d["DesYaw"]))
            elif name == "ANG":
                self.ang.append((t_s, d["Roll"], d["Pitch"], d["Yaw"], d["DesRoll"],
                                 d["DesPitch"], d["DesYaw"]))
            elif name == "RATE":
                self.rate.append((t_s, d["R"], d["P"], d["Y"], d["ROut"], d["POut"],
                                  d["YOut"]))
        except KeyError as exc:  # an older message format without that field
            self.missing.add(f"{name}.{exc.args[0]}")
            return
        if name in ("ATT", "ANG", "RATE"):
            return
        if name == "ARM":
            self.arm.append((t_s, bool(d.get("ArmState"))))
        elif name == "EV":
            ev = d.get("Id")
            if ev in (_EV_ARMED, _EV_DISARMED):
                self.ev_arm.append((t_s, ev == _EV_ARMED))
            elif ev in (_EV_NOT_LANDED, _EV_LAND_COMPLETE):
                self.ev_air.append((t_s, ev == _EV_NOT_LANDED))
        elif name == "MSG":
            text = str(d.get("Message", ""))
            self.msgs.append((t_s, text))
            if not self.firmware and text.split(" ")[0] in _FIRMWARE_KINDS:
                self.firmware = text
        elif name == "VER" and d.get("FWS"):
            self.firmware = str(d["FWS"])
        elif name == "PARM":
            self.params[str(d["Name"])] = float(d["Value"])

    def signals(self) -> Signals:
        sig = Signals()
        # ANG (4.5+) logs the attitude controller's attitude at its loop rate with fast
        # attitude logging; ATT holds the same at 10 Hz
        use_ang = len(self.ang) > len(self.att)
        rows, name = (self.ang, "ANG") if use_ang else (self.att, "ATT")
        if rows and len(self.rate) >= 2:
            att = np.asarray(rows, dtype=float)
            rate = np.asarray(self.rate, dtype=float)
            t = att[:, 0]
            inside = (t >= rate[0, 0]) & (t <= rate[-1, 0])
            att = att[inside]
            t = att[:, 0]
            ang = np.radians(att[:, 1:4])
            ang[:, 2] = np.unwrap(ang[:, 2])
            w = np.column_stack([np.interp(t, rate[:, 0], np.radians(rate[:, i]))
                                 for i in (1, 2, 3)])
            sig.t_state_s = t
            sig.states = np.column_stack([ang[:, 0], w[:, 0], ang[:, 1], w[:, 1], ang[:, 2],
                                          w[:, 2]])
            sig.state_source = (f"{name}.Roll/Pitch/Yaw (deg) with RATE.R/P/Y (deg/s) "
                                f"interpolated to the {name} times, in rad and rad/s")
            sig.t_setpoint_s = t
            sig.setpoint_rad = np.radians(att[:, 4:7])
            sig.setpoint_source = f"{name}.DesRoll/DesPitch/DesYaw"
            sig.t_torque_s = rate[:, 0]
            sig.torque_norm = rate[:, 4:7]
            sig.torque_source = ("ArduPilot RATE.ROut/POut/YOut (rate controller outputs into "
                                 "the motor mixer, normalized: +-1 = full authority)")
            sig.rates_hz[name] = _rate(rows)
            sig.rates_hz["RATE"] = _rate(self.rate)
        end = self.last_s
        flags = self.arm or self.ev_arm
        if flags:
            sig.armed_s = intervals_from_flags(np.array([f[0] for f in flags]),
                                               np.array([f[1] for f in flags]), end)
        if self.ev_air:
            sig.airborne_s = intervals_from_flags(np.array([f[0] for f in self.ev_air]),
                                                  np.array([f[1] for f in self.ev_air]), end)
            sig.airborne_source = "EV NOT_LANDED / LAND_COMPLETE"
        else:
            sig.airborne_s = list(sig.armed_s)
            sig.airborne_source = "assumed airborne while armed (no land-detector events)"
        sig.messages = list(self.msgs)
        return sig


def _rate(rows: list[Any]) -> float:
    if len(rows) < 2 or rows[-1][0] <= rows[0][0]:
        return 0.0
    return (len(rows) - 1) / (rows[-1][0] - rows[0][0])


#: The message types the pole-check signals and the log's facts come from.
_NEEDED = frozenset({"ATT", "ANG", "RATE", "ARM", "EV", "MSG", "VER", "PARM"})


def _iter(r: Any, col: _Collect, *, values: bool = True) -> Iterator[Row]:
    """Every record as a row; with ``values`` False only the types in ``_NEEDED`` are
    decoded and the others come with an empty dict (their time only)."""
    t_us = 0
    # records before the first TimeUS (the format records) wait for it, then take it
    pending: list[tuple[str, dict[str, Any]]] = []
    try:
        while True:
            try:
                with contextlib.redirect_stdout(_SINK), contextlib.redirect_stderr(_SINK):
                    m = r.recv_msg()
            except Exception as exc:  # noqa: BLE001 - a torn record at the end of a cut log
                col.msgs.append((t_us / 1e6, f"sitl-bridge: reading stopped: {exc}"))
                break
            if m is None:
                break
            name = m.get_type()
            if name == "BAD_DATA":
                continue
            if not values and name not in _NEEDED:
                t = getattr(m, "TimeUS", None) if "TimeUS" in m.fmt.colhash else None
                if isinstance(t, int) and t > 0:
                    t_us = t
                if t_us:
                    yield "/dataflash/" + name, t_us, {}
                continue
            d = m.to_dict()
            t = d.get("TimeUS")
            if isinstance(t, int) and t > 0:
                t_us = t
            for i in m.fmt.a_indexes:  # int16[32] arrays come as array.array
                col_name = m.fmt.columns[i]
                d[col_name] = list(d[col_name])
            # NaN and bytes (a FILE record) are made JSON by the recorder's encoder
            if t_us == 0 and len(pending) < _FIRST_TIME_SCAN:
                pending.append((name, d))
                continue
            for pname, pd in pending:
                col.add(pname, t_us / 1e6, pd)
                yield "/dataflash/" + pname, t_us, pd
            pending.clear()
            col.add(name, t_us / 1e6, d)
            yield "/dataflash/" + name, t_us, d
        for pname, pd in pending:  # a log with no timestamp at all
            col.add(pname, 0.0, pd)
            yield "/dataflash/" + pname, 0, pd
    finally:
        r.close()
    col.done = True


def _kind(firmware: str, params: dict[str, float]) -> tuple[str, str]:
    word = firmware.split(" ")[0] if firmware else ""
    if word in _FIRMWARE_KINDS:
        kind = _FIRMWARE_KINDS[word]
        if kind == "fixed-wing" and params.get("Q_ENABLE", 0) >= 1:
            return "vtol", f"{word} with Q_ENABLE 1 (QuadPlane)"
        if kind == "multirotor" and params.get("FRAME_CLASS", 1) == 6:
            return "other (helicopter)", f"{word} with FRAME_CLASS 6 (Heli)"
        return kind, f"firmware {firmware!r}"
    # no firmware string (a log cut before it): the parameters tell Copter from Plane
    # (DFReader's own guess defaults to fixed-wing, so it is not used)
    if "FRAME_CLASS" in params and "ATC_RAT_RLL_P" in params:
        if params["FRAME_CLASS"] == 6:
            return "other (helicopter)", "parameter FRAME_CLASS 6 (Heli)"
        return "multirotor", f"parameters FRAME_CLASS {params['FRAME_CLASS']:g} and ATC_*"
    if "TECS_CLMB_MAX" in params:
        return "fixed-wing", "parameter TECS_CLMB_MAX (ArduPlane)"
    return "unknown", "no VER, no firmware MSG and no FRAME_CLASS in the log"


def open_dataflash(path: str | Path) -> LogSource:
    """Open a DataFlash log with DFReader.

    Parameters, firmware, vehicle kind and the pole-check signals are collected while
    ``rows`` streams (one pass for an import; :meth:`LogSource.complete` makes the pass when
    nothing has).

    Raises
    ------
    LogFormatError
        DFReader cannot parse it.
    """
    p = Path(path)
    r = _open(p)  # indexes the whole file: the first pass over the rows reuses it
    schemas = {"/dataflash/" + f.name: (f.name, _schema(f)) for f in r.formats.values()}
    unused = [r]
    last: list[_Collect] = []

    def rows() -> Iterator[Row]:
        col = _Collect()
        last[:] = [col]
        yield from _iter(unused.pop() if unused else _open(p), col)

    def times() -> Iterator[Row]:
        col = _Collect()
        last[:] = [col]
        yield from _iter(unused.pop() if unused else _open(p), col, values=False)

    def finish(src: LogSource) -> None:
        if not last or not last[0].done:
            for _ in rows():
                pass
        col = last[0]
        src.params.update(col.params)
        src.vehicle, src.vehicle_source = _kind(col.firmware, col.params)
        src.info.update({"firmware": col.firmware or "unknown",
                         "parameters": str(len(col.params))})
        src.notes.extend(text[len("sitl-bridge: "):] for _t, text in col.msgs
                         if text.startswith("sitl-bridge: reading stopped"))
        if col.missing:
            src.notes.append("older message formats: no " + ", ".join(sorted(col.missing)) +
                             " (the state or controller output needs them)")

    def signals() -> Signals:
        return last[0].signals()

    return LogSource(p, "dataflash", schemas, rows, {}, {}, "unknown", "not read yet",
                     signals, [], p.stat().st_size, finish, time_rows=times)
