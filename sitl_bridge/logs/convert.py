"""``log import`` (a ULog, DataFlash log or tlog to MCAP) and loading any log as a
:class:`~sitl_bridge.check.poles.FlightLog` with the facts the precheck needs.

An import writes ``<out>.partial`` and renames it only when complete: a file that cannot be
read leaves nothing behind. Metadata records written besides the recorder's:

* ``log.info``: the log's version and system information (ULog INFO messages, the
  DataFlash firmware string);
* ``log.parameters``: every parameter at the start of the log (name -> value);
* ``mavquad.import``: format, vehicle kind, armed and airborne intervals, the sample rate of
  each signal the state is built from, where ``/state`` and ``/torque_setpoint`` come from,
  the offset of the log's clock from the intervals' (a tlog's) (JSON strings), so
  ``check-log`` on the MCAP can run the same precheck.

Whatever a parser raises on a file it was not made for is one :class:`LogFormatError`
naming the file (``_reading``): a strange log is unusable input, not a traceback.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavquad.airframe import Airframe

from ..check.poles import FlightLog, read_log
from ..errors import BridgeError
from .dataflash import open_dataflash
from .detect import FORMAT_NAMES, LogFormatError, detect_format
from .source import LogSource, _setpoint_span, import_metadata
from .tlog import import_tlog, open_tlog
from .ulog import open_ulog
from .writer import ImportRecorder

__all__ = ["LogFacts", "open_source", "import_log", "load_flight_log",
           "ImportReport"]

_LEVELS = {"EMERGENCY": "fatal", "ALERT": "fatal", "CRITICAL": "fatal", "ERROR": "error",
           "WARNING": "warning", "NOTICE": "info", "INFO": "info", "DEBUG": "debug"}


@dataclass
class LogFacts:
    """What the precheck needs to know about a real-stack log (times in s, log clock)."""

    fmt: str
    vehicle: str
    vehicle_source: str
    armed_s: list[tuple[float, float]]
    airborne_s: list[tuple[float, float]]
    airborne_source: str
    rates_hz: dict[str, float]
    state_source: str
    torque_source: str
    params: dict[str, float]
    notes: list[str] = field(default_factory=list)
    #: Controller output, (t_s, roll, pitch, yaw) normalized; empty when not logged.
    torque: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    #: Largest peak-to-peak of the attitude setpoint while flying, rad (None: not logged),
    #: and its axis.
    setpoint_span_rad: float | None = None
    setpoint_source: str = ""
    setpoint_axis: str = ""
    #: The log's clock minus the clock of the intervals above, s (a tlog's ground-station
    #: clock minus the vehicle's; 0 otherwise).
    clock_offset_s: float = 0.0

    @property
    def input_known(self) -> bool:
        """True when the controller's output was logged."""
        return bool(self.torque_source)


@contextlib.contextmanager
def _reading(path: str | Path) -> Iterator[None]:
    """What a parser raises on a file it was not made for (pyulog's and DFReader's
    ``struct.error``, ``IndexError``, ``KeyError``, ``ValueError`` on a torn or strange log)
    as one :class:`LogFormatError` naming the file: such a file is unusable input, and the
    commands say so in one line (exit 2) instead of a traceback. Our own errors, the
    system's and interrupts pass unchanged."""
    try:
        yield
    except (BridgeError, OSError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - any parser failure on a strange file
        detail = str(exc).splitlines()[0] if str(exc) else "no detail"
        try:
            fmt = FORMAT_NAMES.get(detect_format(path), "flight log")
        except LogFormatError:
            fmt = "flight log"
        raise LogFormatError(f"{path}: cannot be read ({fmt}): {type(exc).__name__}: "
                             f"{detail}") from exc


def open_source(path: str | Path) -> LogSource | None:
    """The log at ``path`` opened by its format's reader; None for an MCAP.

    Raises
    ------
    LogFormatError
        Unreadable, or not a flight log (the message names the file and what was seen).
    """
    fmt = detect_format(path)
    if fmt == "ulog":
        return open_ulog(path)
    if fmt == "dataflash":
        return open_dataflash(path)
    if fmt == "tlog":
        return open_tlog(path)
    return None


def _facts(src: LogSource) -> LogFacts:
    sig = src.signals
    torque = (np.column_stack([sig.t_torque_s, sig.torque_norm]) if sig.t_torque_s.size
              else np.zeros((0, 4)))
    span, axis = _setpoint_span(sig)
    return LogFacts(src.fmt, src.vehicle, src.vehicle_source, sig.armed_s, sig.airborne_s,
                    sig.airborne_source, sig.rates_hz, sig.state_source, sig.torque_source,
                    src.params, list(src.notes), torque, span, sig.setpoint_source, axis,
                    sig.clock_offset_s)


@dataclass
class ImportReport:
    """What an import wrote."""

    fmt: str
    messages: int
    channels: int
    state_samples: int
    torque_samples: int
    notes: list[str]


def _recorder(tmp: Path, out: Path, design_doc: Mapping[str, Any] | None,
              meta: Mapping[str, str]) -> ImportRecorder:
    try:
        return ImportRecorder(tmp, design_doc=design_doc, metadata=meta)
    except OSError as exc:
        raise LogFormatError(f"{out}: cannot write: {exc.strerror}") from None


def import_log(path: str | Path, out: str | Path, *, design_doc: Mapping[str, Any] | None = None,
               airframe: Airframe | None = None) -> ImportReport:
    """Convert a ULog, DataFlash log or tlog to MCAP.

    Parameters
    ----------
    path, out : str or pathlib.Path
        The log, and the ``.mcap`` to write (replaced only when the import completes).
    design_doc : mapping, optional
        A design to attach.
    airframe : Airframe, optional
        Turns the normalized controller output into N m (``max_torque_*_nm``); without one
        ``/torque_setpoint`` carries the normalized values and null N m.

    Raises
    ------
    LogFormatError
        Not a readable log, an MCAP already, or nothing in it.
    """
    with _reading(path):
        return _import_log(Path(path), Path(out), design_doc, airframe)


def _import_log(p: Path, o: Path, design_doc: Mapping[str, Any] | None,
                airframe: Airframe | None) -> ImportReport:
    fmt = detect_format(p)
    meta = {"imported_from": str(p), "format": fmt}
    if fmt == "mcap":
        raise LogFormatError(f"{p}: is already an MCAP file; nothing to import")
    if fmt == "tlog":
        n, sig, _params, _kind, notes = import_tlog(p, o, design_doc, meta)
        return ImportReport(fmt, n, -1, sig.t_state_s.size, 0, notes)
    src = open_source(p)
    assert src is not None
    tmp = o.with_name(o.name + ".partial")
    rec = _recorder(tmp, o, design_doc, meta)
    n = 0
    try:
        for topic, (name, schema) in src.schemas.items():
            rec.declare(topic, name, schema)
        if src.encoded_rows is not None:
            row_json = rec.row_json
            for topic, t_us, data in src.encoded_rows():
                n += 1
                if topic == "/events":
                    row = json.loads(data)
                    rec.event(str(row["message"]), _LEVELS.get(str(row["level"]), "info"),
                              "vehicle", t_us / 1e6, t_us * 1000)
                else:
                    row_json(topic, data, t_us * 1000)
        else:
            for topic, t_us, row in src.rows():
                n += 1
                if topic == "/events":
                    rec.event(str(row["message"]), _LEVELS.get(str(row["level"]), "info"),
                              "vehicle", t_us / 1e6, t_us * 1000)
                else:
                    rec.row(topic, row, t_us * 1000)
        if n == 0:
            raise LogFormatError(f"{p}: the {FORMAT_NAMES.get(fmt, fmt)} holds no logged messages")
        sig = src.signals
        for t, x in zip(sig.t_state_s.tolist(), sig.states.tolist(), strict=True):
            rec.state(t, tuple(x), int(t * 1e9))
        tmax = (np.asarray(airframe.max_torque_nm) if airframe is not None
                else np.full(3, np.nan))
        nm_all = (np.asarray(sig.torque_norm, dtype=float).reshape(-1, 3) * tmax).tolist()
        for t, u, nm in zip(sig.t_torque_s.tolist(), sig.torque_norm.tolist(), nm_all,
                            strict=True):
            rec.torque(t, (nm[0], nm[1], nm[2]), (u[0], u[1], u[2]), int(t * 1e9))
        for name, md in import_metadata(fmt, src.params, src.info,
                                        (src.vehicle, src.vehicle_source), sig,
                                        src.notes).items():
            rec.add_metadata(name, md)
        if sig.torque_source:
            rec.add_metadata("mavquad.torque_setpoint", {
                "source": sig.torque_source,
                "roll_nm": "normalized x airframe max_torque_roll_nm" if airframe else "null: "
                           "no --airframe given"})
        channels = len(rec._channels)
    except BaseException:
        rec.close()
        tmp.unlink(missing_ok=True)
        raise
    rec.close()
    os.replace(tmp, o)
    return ImportReport(fmt, n, channels, sig.t_state_s.size, sig.t_torque_s.size,
                        list(src.notes))


def _facts_from_mcap(log: FlightLog) -> LogFacts | None:
    md = log.metadata.get("mavquad.import")
    if not md:
        return None
    params = {k: float(v) for k, v in log.metadata.get("log.parameters", {}).items()}
    return LogFacts(md.get("format", "?"), md.get("vehicle", "unknown"),
                    md.get("vehicle_source", ""),
                    [tuple(x) for x in json.loads(md.get("armed_s", "[]"))],
                    [tuple(x) for x in json.loads(md.get("airborne_s", "[]"))],
                    md.get("airborne_source", ""), json.loads(md.get("rates_hz", "{}")),
                    md.get("state_source", ""), md.get("torque_source", ""), params,
                    json.loads(md.get("notes", "[]")),
                    setpoint_span_rad=json.loads(md.get("setpoint_span_rad", "null")),
                    setpoint_source=md.get("setpoint_source", ""),
                    setpoint_axis=md.get("setpoint_axis", ""),
                    clock_offset_s=float(json.loads(md.get("clock_offset_s", "0"))))


def load_flight_log(path: str | Path) -> tuple[FlightLog, LogFacts | None]:
    """Any supported log as a FlightLog, with its real-stack facts (None for our own flight
    recordings, which carry no import record).

    Raises
    ------
    LogError
        Unreadable or not a flight log.
    """
    with _reading(path):
        return _load_flight_log(Path(path))


def _load_flight_log(p: Path) -> tuple[FlightLog, LogFacts | None]:
    src = open_source(p)
    if src is None:
        log = read_log(p)
        return log, _facts_from_mcap(log)
    counts: Counter[str] = Counter()
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    events: list[tuple[int, int, str, str]] = []
    for topic, t_us, row in (src.time_rows or src.rows)():
        counts[topic] += 1
        if t_us <= 0:
            continue
        first.setdefault(topic, t_us * 1000)
        last[topic] = t_us * 1000
        if topic == "/events":
            events.append((t_us * 1000, t_us * 1000, "vehicle", str(row.get("message", ""))))
    if sum(counts.values()) == 0:
        raise LogFormatError(f"{p}: the {FORMAT_NAMES.get(src.fmt, src.fmt)} holds no logged "
                             "messages")
    src.complete()  # after the pass above, which a streaming reader reuses
    sig = src.signals
    for topic, ts in (("/state", sig.t_state_s), ("/torque_setpoint", sig.t_torque_s)):
        if ts.size:  # on the log's clock, as every other channel
            counts[topic] = int(ts.size)
            first[topic] = round((float(ts[0]) + sig.clock_offset_s) * 1e9)
            last[topic] = round((float(ts[-1]) + sig.clock_offset_s) * 1e9)
    truncated = any("cut short" in n or "reading stopped" in n for n in src.notes)
    metadata = import_metadata(src.fmt, src.params, src.info, (src.vehicle, src.vehicle_source),
                               sig, src.notes)
    log = FlightLog(p, sig.t_state_s, sig.states, list(sig.resets_s), events, counts, first,
                    last, metadata, None, not truncated, src.size_bytes, src.size_bytes,
                    {t: s[0] for t, s in src.schemas.items()})
    return log, _facts(src)


def format_facts(facts: LogFacts, log: FlightLog) -> str:
    """``log info``'s lines about a real-stack log."""
    def spans(iv: list[tuple[float, float]]) -> str:
        # the log's start on the intervals' clock
        t0 = (min(log.first_ns.values()) / 1e9 if log.first_ns else 0.0) - facts.clock_offset_s
        return ", ".join(f"{a - t0:.1f}-{b - t0:.1f} s" for a, b in iv) or "none"

    rows = [f"format {facts.fmt}; vehicle {facts.vehicle} ({facts.vehicle_source}); "
            f"{len(facts.params)} parameters",
            f"armed: {spans(facts.armed_s)}; airborne: {spans(facts.airborne_s)} "
            f"({facts.airborne_source}) [s from the log's start]",
            "signal rates: " + (", ".join(f"{k} {v:.1f} Hz" for k, v in facts.rates_hz.items())
                                or "no attitude / rate signals"),
            "/state from " + (facts.state_source or "nothing (no attitude with rates)"),
            "controller output from " + (facts.torque_source or "nothing (not logged)")]
    rows.extend(f"note: {n}" for n in facts.notes)
    return "\n".join(rows)
