"""ArduPilot DataFlash (``.bin``), read with pymavlink's DFReader (ArduPilot's own reader).

Channels: ``/dataflash/<NAME>`` for every message type (FMT, FMTU, UNIT, MULT and PARM
included); multi-instance types (IMU, BARO, ...) keep their instance field (named in the
schema) in one channel per type. Each JSON schema comes from the log's FMT record (field
order, format characters) and its FMTU/UNIT/MULT records (each field's unit with the
multiplier folded in, as DFReader derives them: e.g. ``TimeUS`` in ``µs``). Values are as
DFReader returns them: scaled where the format character itself scales (``c`` = centi,
``L`` = 1e-7 degrees), otherwise raw, with the unit saying what they are.

Times are DFReader's own clock (zero time base): ``TimeUS`` (ArduPilot 3.4+), ``TimeMS``
(ArduCopter 3.x, ArduPlane 3.x), the GPS ``T`` of those logs, and a message without a time
field (FMT, PARM, EV before 4.0) takes the time of the message before it, as DFReader gives
it; records before the first time stamp wait for it. A log with no time field at all is on
DFReader's GPS-interpolated clock (said in a note).

Signals for the pole check (ArduCopter names; the older ones in brackets):

* ``/state``: ``ANG.Roll/Pitch/Yaw`` (deg, yaw unwrapped; the attitude controller's attitude
  at its loop rate, logged by 4.5+ with fast attitude logging), else ``ATT`` (10 Hz), with
  the body rates ``RATE.R/P/Y`` (deg/s; centideg/s before ArduCopter 3.4), else ``IMU``
  ``GyrX/GyrY/GyrZ`` (rad/s, instance 0; logs before RATE existed), interpolated to those
  times; in rad and rad/s. The attitude setpoint is the same message's
  ``DesRoll/DesPitch/DesYaw`` (``RollIn/PitchIn/YawIn`` in ArduCopter 3.0-3.1).
* controller output: ``RATE.ROut/POut/YOut``, the rate controllers' outputs that the motor
  mixer takes, normalized (+-1 = full roll/pitch/yaw authority of the mixer; before
  ArduCopter 3.4 the mixer took +-4500, divided out here).
* armed: ``ARM.ArmState`` (4.1+), else ``EV`` ids 10 ARMED / 11 DISARMED; airborne: ``EV``
  28 NOT_LANDED / 18 LAND_COMPLETE, else assumed while armed.
* vehicle: the firmware string (``VER.FWS``, else the first ``MSG`` naming a firmware:
  ``ArduCopter V4.5.7``, ``APM:Copter V3.3``, ...), with ``FRAME_CLASS`` 6 or a
  ``Frame: HELI`` message for a helicopter and ``Q_ENABLE`` for a QuadPlane.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import sys
from collections.abc import Iterator, Sequence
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
#: Records held back at most while waiting for the log's first time stamp.
_FIRST_TIME_SCAN = 10_000
_STR_CHARS = set("nNZ")
#: Firmware name -> vehicle kind (the first word of VER.FWS / the first MSG naming one);
#: "APM:<vehicle>" is how ArduPilot 3.x (before 2017) named its firmware.
_FIRMWARE_KINDS = {"ArduCopter": "multirotor", "APM:Copter": "multirotor",
                   "ArduPlane": "fixed-wing", "APM:Plane": "fixed-wing",
                   "ArduRover": "rover", "Rover": "rover", "APM:Rover": "rover",
                   "ArduSub": "other (submarine)", "APM:Sub": "other (submarine)",
                   "Blimp": "other (blimp)", "AntennaTracker": "other (antenna tracker)",
                   "APM:AntennaTracker": "other (antenna tracker)",
                   "ArduHeli": "other (helicopter)"}
_COPTER_WORDS = ("ArduCopter", "APM:Copter")
#: ArduCopter before this version logged RATE.R/P/Y in centideg/s and RATE.ROut/POut/YOut
#: on the motors' +-4500 scale (3.4 moved the attitude controller to radians and a +-1 mixer
#: input); measured on the corpus's 3.3 log: RATE.R = 5641-5689 x IMU.GyrX (rad/s), 100 x
#: 57.3 as centideg/s predicts.
_RADIAN_CONTROLLER_SINCE = (3, 4)
_CENTI = 100.0
_OLD_MIXER_FULL_SCALE = 4500.0
#: A controller output this large is on the old +-4500 scale (the new one is +-1).
_OLD_SCALE_IF_ABOVE = 1.5
_VERSION = re.compile(r"\bV(\d+)\.(\d+)")
#: Attitude setpoint fields, new name first (ArduCopter 3.0-3.1 called them RollIn, ...).
_DES_FIELDS = (("DesRoll", "RollIn"), ("DesPitch", "PitchIn"), ("DesYaw", "YawIn"))
_RATE_OUTS = ("ROut", "POut", "YOut")
_NAN = float("nan")
#: DFReader's clocks for logs without TimeUS / TimeMS, and what their times are.
_CLOCK_NOTES = {
    "DFReaderClock_gps_interpolated": "no time stamps in the log (ArduPilot before 3.2): "
    "times are DFReader's GPS-interpolated clock (GPS time, messages spaced by their rate)",
    "DFReaderClock_px4": "a PX4 DataFlash (sdlog2) log: times are DFReader's PX4 clock",
}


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
        elif not fmt.units and col in ("TimeMS", "TimeUS"):  # a log before FMTU (2017)
            desc += (f"; {'ms' if col == 'TimeMS' else 'µs'} since boot (ArduPilot's "
                     "convention: the log has no FMTU units)")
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


def _num(d: dict[str, Any], *names: str) -> float:
    """The first of ``names`` in ``d`` as a float; NaN when none is there (or not a number)."""
    for n in names:
        v = d.get(n)
        if isinstance(v, int | float):
            return float(v)
    return _NAN


def _copter_version(firmware: str) -> tuple[int, int] | None:
    if not firmware.startswith(_COPTER_WORDS):
        return None
    m = _VERSION.search(firmware)
    return (int(m.group(1)), int(m.group(2))) if m else None


def _sorted(rows: Sequence[tuple[float, ...]]) -> np.ndarray:
    """Rows as an array in time order (a log's clock may step back: a reboot, a wrap)."""
    a = np.asarray(rows, dtype=float)
    return a[np.argsort(a[:, 0], kind="stable")] if a.size else a


class _Collect:
    """Accumulates the pole-check signals while the rows stream past."""

    def __init__(self) -> None:
        self.att: list[tuple[float, ...]] = []
        self.ang: list[tuple[float, ...]] = []
        self.rate: list[tuple[float, ...]] = []
        #: IMU gyro rows, kept only while no RATE has come (logs before RATE existed)
        self.imu: list[tuple[float, float, float, float]] = []
        self.arm: list[tuple[float, bool]] = []
        self.ev_arm: list[tuple[float, bool]] = []
        self.ev_air: list[tuple[float, bool]] = []
        self.msgs: list[tuple[float, str]] = []
        self.params: dict[str, float] = {}
        self.firmware = ""
        #: the "Frame: QUAD" message's frame name (3.x logs name a helicopter there)
        self.frame = ""
        self.missing: set[str] = set()
        #: the setpoint fields are ArduCopter 3.0-3.1's RollIn/PitchIn/YawIn
        self.old_setpoint_names = False
        self.last_s = 0.0
        self.done = False

    def _attitude(self, name: str, t_s: float, d: dict[str, Any]) -> None:
        try:
            row = (t_s, float(d["Roll"]), float(d["Pitch"]), float(d["Yaw"]),
                   *(_num(d, *names) for names in _DES_FIELDS))
        except (KeyError, TypeError, ValueError) as exc:  # an older format without it
            self.missing.add(f"{name}.{exc.args[0] if exc.args else '?'}")
            return
        if "DesRoll" not in d and "RollIn" in d:
            self.old_setpoint_names = True
        (self.ang if name == "ANG" else self.att).append(row)

    def _rates(self, name: str, t_s: float, d: dict[str, Any]) -> None:
        if name == "RATE":
            try:
                row = (t_s, float(d["R"]), float(d["P"]), float(d["Y"]),
                       *(_num(d, n) for n in _RATE_OUTS))
            except (KeyError, TypeError, ValueError) as exc:
                self.missing.add(f"RATE.{exc.args[0] if exc.args else '?'}")
                return
            self.rate.append(row)
            self.imu.clear()
        else:  # IMU instance 0 (4.x has an I field; before, IMU2 / IMU3 were other names)
            inst = _num(d, "I")
            if self.rate or not (math.isnan(inst) or inst == 0):
                return
            g = (_num(d, "GyrX"), _num(d, "GyrY"), _num(d, "GyrZ"))
            if all(math.isfinite(v) for v in g):
                self.imu.append((t_s, *g))

    def add(self, name: str, t_s: float, d: dict[str, Any]) -> None:
        self.last_s = max(self.last_s, t_s)
        if name in ("ATT", "ANG"):
            self._attitude(name, t_s, d)
        elif name in ("RATE", "IMU"):
            self._rates(name, t_s, d)
        elif name == "ARM":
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
            elif text.startswith("Frame: ") and not self.frame:
                self.frame = text[len("Frame: "):].strip()
        elif name == "VER" and d.get("FWS"):
            self.firmware = str(d["FWS"])
        elif name == "PARM":
            with contextlib.suppress(KeyError, TypeError, ValueError):
                self.params[str(d["Name"])] = float(d["Value"])

    def old_units(self) -> tuple[bool, str]:
        """Are RATE's rates in centideg/s and its outputs on the +-4500 scale (ArduCopter
        before 3.4), and why."""
        version = _copter_version(self.firmware)
        if version is not None:
            old = version < _RADIAN_CONTROLLER_SINCE
            return old, f"firmware {version[0]}.{version[1]}"
        outs = np.asarray([r[4:7] for r in self.rate], dtype=float)
        big = bool(outs.size and np.nanmax(np.abs(outs), initial=0.0) > _OLD_SCALE_IF_ABOVE)
        return big, ("no firmware version: RATE outputs beyond +-1.5, so the +-4500 scale "
                     "of ArduCopter before 3.4" if big else "no firmware version: assumed 3.4+")

    def _body_rates(self) -> tuple[np.ndarray, str, str] | None:
        """(rows [t, p, q, r] in rad/s, their name, how converted)."""
        if len(self.rate) >= 2:
            rate = _sorted(self.rate)
            old, _why = self.old_units()
            deg = rate[:, 1:4] / _CENTI if old else rate[:, 1:4]
            unit = "centideg/s, ArduCopter before 3.4" if old else "deg/s"
            return (np.column_stack([rate[:, 0], np.radians(deg)]), "RATE",
                    f"RATE.R/P/Y ({unit})")
        if len(self.imu) >= 2:
            return _sorted(self.imu), "IMU", "IMU.GyrX/GyrY/GyrZ (rad/s, no RATE in the log)"
        return None

    def _torque(self, sig: Signals) -> None:
        if len(self.rate) < 2:
            return
        rate = _sorted(self.rate)
        outs = rate[:, 4:7]
        ok = np.isfinite(outs).all(axis=1)
        if not ok.any():
            return
        old, why = self.old_units()
        sig.t_torque_s = rate[ok, 0]
        sig.torque_norm = outs[ok] / (_OLD_MIXER_FULL_SCALE if old else 1.0)
        sig.torque_source = ("ArduPilot RATE.ROut/POut/YOut (rate controller outputs into "
                             "the motor mixer, normalized: +-1 = full authority" +
                             (f"; logged on the +-4500 scale ({why}), divided by 4500)"
                              if old else ")"))

    def signals(self) -> Signals:
        sig = Signals()
        # ANG (4.5+) logs the attitude controller's attitude at its loop rate with fast
        # attitude logging; ATT holds the same at 10 Hz
        use_ang = len(self.ang) > len(self.att)
        rows, name = (self.ang, "ANG") if use_ang else (self.att, "ATT")
        body = self._body_rates()
        if len(rows) >= 2 and body is not None:
            att = _sorted(rows)
            w_rows, w_name, w_src = body
            sig.rates_hz[name] = _rate(att)
            sig.rates_hz[w_name] = _rate(w_rows)
            t = att[:, 0]
            att = att[(t >= w_rows[0, 0]) & (t <= w_rows[-1, 0])]
            t = att[:, 0]
            ang = np.radians(att[:, 1:4])
            if ang.size:
                ang[:, 2] = np.unwrap(ang[:, 2])
            w = np.column_stack([np.interp(t, w_rows[:, 0], w_rows[:, i]) for i in (1, 2, 3)])
            sig.t_state_s = t
            sig.states = np.column_stack([ang[:, 0], w[:, 0], ang[:, 1], w[:, 1], ang[:, 2],
                                          w[:, 2]]).reshape(-1, 6)
            sig.state_source = (f"{name}.Roll/Pitch/Yaw (deg) with {w_src} interpolated to "
                                f"the {name} times, in rad and rad/s")
            des = att[:, 4:7]
            ok = np.isfinite(des).all(axis=1)
            if ok.sum() >= 2:  # an ATT without its setpoint fields has none
                sig.t_setpoint_s = t[ok]
                sig.setpoint_rad = np.radians(des[ok])
                fields = ("RollIn/PitchIn/YawIn" if self.old_setpoint_names else
                          "DesRoll/DesPitch/DesYaw")
                sig.setpoint_source = f"{name}.{fields}"
        self._torque(sig)
        end = self.last_s
        flags = sorted(self.arm or self.ev_arm, key=lambda f: f[0])
        if flags:
            sig.armed_s = intervals_from_flags(np.array([f[0] for f in flags]),
                                               np.array([f[1] for f in flags]), end)
        if self.ev_air:
            air = sorted(self.ev_air, key=lambda f: f[0])
            sig.airborne_s = intervals_from_flags(np.array([f[0] for f in air]),
                                                  np.array([f[1] for f in air]), end)
            sig.airborne_source = "EV NOT_LANDED / LAND_COMPLETE"
        else:
            sig.airborne_s = list(sig.armed_s)
            sig.airborne_source = "assumed airborne while armed (no land-detector events)"
        sig.messages = list(self.msgs)
        return sig


def _rate(rows: np.ndarray) -> float:
    if len(rows) < 2 or rows[-1][0] <= rows[0][0]:
        return 0.0
    return float((len(rows) - 1) / (rows[-1][0] - rows[0][0]))


#: The message types the pole-check signals and the log's facts come from.
_NEEDED = frozenset({"ATT", "ANG", "RATE", "ARM", "EV", "MSG", "VER", "PARM"})


def _iter(r: Any, col: _Collect, *, values: bool = True) -> Iterator[Row]:
    """Every record as a row, at DFReader's time for it; with ``values`` False only the
    types the signals need are decoded and the others come with an empty dict (their time
    only)."""
    t_us = 0
    # records before the first time stamp (the format records) wait for it, then take it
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
            ts = getattr(m, "_timestamp", 0.0)
            if isinstance(ts, int | float) and math.isfinite(ts) and ts > 0:
                t_us = round(ts * 1e6)
            if not values and name not in _NEEDED and not (name == "IMU" and not col.rate):
                d: dict[str, Any] = {}  # its time only (it still ends the log)
            else:
                d = m.to_dict()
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


def _kind(firmware: str, params: dict[str, float], frame: str = "") -> tuple[str, str]:
    word = firmware.split(" ")[0] if firmware else ""
    if word in _FIRMWARE_KINDS:
        kind = _FIRMWARE_KINDS[word]
        if kind == "fixed-wing" and params.get("Q_ENABLE", 0) >= 1:
            return "vtol", f"{word} with Q_ENABLE 1 (QuadPlane)"
        if kind == "multirotor" and params.get("FRAME_CLASS", 1) == 6:
            return "other (helicopter)", f"{word} with FRAME_CLASS 6 (Heli)"
        if kind == "multirotor" and frame.upper().startswith("HELI"):
            return "other (helicopter)", f"{word} with the message 'Frame: {frame}'"
        if kind == "multirotor" and "H_SWASH_TYPE" in params:  # 3.x heli builds
            return "other (helicopter)", f"{word} with H_SWASH_TYPE (Heli)"
        return kind, f"firmware {firmware!r}"
    # no firmware string (a log cut before it): the parameters tell Copter from Plane
    # (DFReader's own guess defaults to fixed-wing, so it is not used)
    if "FRAME_CLASS" in params and "ATC_RAT_RLL_P" in params:
        if params["FRAME_CLASS"] == 6:
            return "other (helicopter)", "parameter FRAME_CLASS 6 (Heli)"
        return "multirotor", f"parameters FRAME_CLASS {params['FRAME_CLASS']:g} and ATC_*"
    if "FRAME" in params and "RATE_RLL_P" in params and "H_SWASH_TYPE" not in params:
        return "multirotor", "parameters FRAME and RATE_RLL_P (ArduCopter 3.x)"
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
    clock = type(getattr(r, "clock", None)).__name__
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
        src.vehicle, src.vehicle_source = _kind(col.firmware, col.params, col.frame)
        src.info.update({"firmware": col.firmware or "unknown",
                         "parameters": str(len(col.params))})
        src.notes.extend(text[len("sitl-bridge: "):] for _t, text in col.msgs
                         if text.startswith("sitl-bridge: reading stopped"))
        if col.missing:
            src.notes.append("older message formats: no " + ", ".join(sorted(col.missing)) +
                             " (the state or controller output needs them)")
        if clock in _CLOCK_NOTES:
            src.notes.append(_CLOCK_NOTES[clock])
        if len(col.rate) >= 2 and col.old_units()[0]:
            src.notes.append(f"RATE in ArduCopter 3.3's units ({col.old_units()[1]}): rates "
                             "in centideg/s, outputs on the +-4500 scale, converted")

    def signals() -> Signals:
        return last[0].signals()

    return LogSource(p, "dataflash", schemas, rows, {}, {}, "unknown", "not read yet",
                     signals, [], p.stat().st_size, finish, time_rows=times)
