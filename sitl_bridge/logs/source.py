"""What every log reader gives: channels with JSON schemas, rows, parameters, and the
signals the pole check needs (state, controller output, armed and airborne intervals).

Times are seconds of the log's own clock (boot time for ULog and DataFlash, the recording
computer's clock for a tlog).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["import_metadata", "LogSource", "Signals", "Row", "intervals_from_flags", "VehicleKind",
           "flown_intervals", "span_in"]

#: One logged message: channel topic, time in us of the log clock, field values.
Row = tuple[str, int, dict[str, Any]]
#: "multirotor", "fixed-wing", "vtol", "rover", "other ..." or "unknown".
VehicleKind = str


@dataclass
class Signals:
    """The signals the pole check reads, as arrays (times in s of the log clock)."""

    #: ``/state`` times, s, and rows ``[phi, p, theta, q, psi, r]`` (rad, rad/s).
    t_state_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    #: Controller output times, s, and rows (roll, pitch, yaw) normalized torque.
    t_torque_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    torque_norm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: Where the controller output comes from and how it maps to torque.
    torque_source: str = ""
    #: Sample rates of the signals the state is built from, Hz, by name.
    rates_hz: dict[str, float] = field(default_factory=dict)
    #: Where the state comes from (message and fields).
    state_source: str = ""
    #: Armed and airborne intervals, (start, end) in s.
    armed_s: list[tuple[float, float]] = field(default_factory=list)
    airborne_s: list[tuple[float, float]] = field(default_factory=list)
    #: How airborne was decided (a land detector, or "assumed = armed").
    airborne_source: str = ""
    #: Attitude setpoint times, s, and rows (roll, pitch, yaw), rad; empty when not logged.
    t_setpoint_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    setpoint_rad: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    setpoint_source: str = ""
    #: Free-response starts (accepted resets), s.
    resets_s: list[float] = field(default_factory=list)
    #: Text the vehicle logged, (t_s, text).
    messages: list[tuple[float, str]] = field(default_factory=list)
    #: The log's clock minus the clock of these signals' times, s: 0 but for a tlog, whose
    #: messages are stamped by the ground station and whose state is on the vehicle's clock.
    clock_offset_s: float = 0.0


@dataclass
class LogSource:
    """One opened flight log, format-independent.

    ``rows`` is a callable giving a fresh iterator of every logged message in log order;
    ``signals`` computes (once) what the pole check needs.
    """

    path: Path
    fmt: str
    #: topic -> (schema name, JSON schema) for every channel ``rows`` writes to.
    schemas: dict[str, tuple[str, dict[str, Any]]]
    rows: Callable[[], Iterator[Row]]
    params: dict[str, float]
    #: Version and system info (strings), stored as MCAP metadata.
    info: dict[str, str]
    vehicle: VehicleKind
    #: How the vehicle kind was decided.
    vehicle_source: str
    signals_fn: Callable[[], Signals]
    #: Facts about the file itself (appended data, corruption, truncation), one line each.
    notes: list[str] = field(default_factory=list)
    #: Bytes of the file.
    size_bytes: int = 0
    #: For streaming formats: fills params, info and vehicle after a full pass over ``rows``
    #: (reusing the pass an import just made, else making one).
    finish_fn: Callable[[LogSource], None] | None = None
    #: The rows already as the JSON bytes of each message, when the reader can do that
    #: faster than per-message encoding (same documents as ``rows``; "/events" rows hold
    #: ``{"level", "message"}``).
    encoded_rows: Callable[[], Iterator[tuple[str, int, bytes]]] | None = None
    #: The rows with values only where the signals need them (the others empty): enough
    #: for counts and times, cheaper than ``rows`` for a reader that decodes per message.
    time_rows: Callable[[], Iterator[Row]] | None = None
    _signals: Signals | None = None
    _finished: bool = False

    def complete(self) -> None:
        """Make sure parameters, info, vehicle kind and notes are known."""
        if not self._finished:
            self._finished = True
            if self.finish_fn is not None:
                self.finish_fn(self)

    @property
    def signals(self) -> Signals:
        """The pole-check signals (computed on first use)."""
        self.complete()
        if self._signals is None:
            self._signals = self.signals_fn()
        return self._signals


def intervals_from_flags(t_s: np.ndarray, flags: np.ndarray, end_s: float
                         ) -> list[tuple[float, float]]:
    """Intervals where a sampled boolean is true; the last one runs to ``end_s``.

    >>> intervals_from_flags(np.array([0., 1., 2., 3.]), np.array([0, 1, 1, 0]), 4.0)
    [(1.0, 3.0)]
    """
    out: list[tuple[float, float]] = []
    start: float | None = None
    for t, f in zip(np.asarray(t_s, dtype=float), np.asarray(flags, dtype=bool), strict=True):
        if f and start is None:
            start = float(t)
        elif not f and start is not None:
            out.append((start, float(t)))
            start = None
    if start is not None:
        out.append((start, float(end_s)))
    return out


def flown_intervals(armed: list[tuple[float, float]], airborne: list[tuple[float, float]]
                    ) -> list[tuple[float, float]]:
    """Intersection of the armed and airborne intervals, s.

    >>> flown_intervals([(0.0, 10.0)], [(2.0, 5.0), (8.0, 12.0)])
    [(2.0, 5.0), (8.0, 10.0)]
    """
    out = []
    for a0, a1 in armed:
        for b0, b1 in airborne:
            lo, hi = max(a0, b0), min(a1, b1)
            if hi > lo:
                out.append((float(lo), float(hi)))
    return sorted(out)


def span_in(t_s: np.ndarray, values: np.ndarray, intervals: list[tuple[float, float]]
            ) -> tuple[float, int] | None:
    """Largest peak-to-peak of any column of ``values`` within any of ``intervals``, and
    that column; None when no sample falls in them.

    >>> span_in(np.arange(4.0), np.array([[0., 5.], [1., 5.], [3., 5.], [2., 9.]]), [(1, 2)])
    (2.0, 0)
    """
    best: tuple[float, int] | None = None
    for a, b in intervals:
        inside = (t_s >= a) & (t_s <= b)
        if inside.sum() >= 2:
            spans = np.ptp(values[inside], axis=0)
            j = int(np.argmax(spans))
            if best is None or spans[j] > best[0]:
                best = (float(spans[j]), j)
    return best


_AXES = ("roll", "pitch", "yaw")


def _setpoint_span(sig: Signals) -> tuple[float | None, str]:
    """Largest peak-to-peak of the attitude setpoint while flying, rad, and its axis."""
    if not sig.t_setpoint_s.size:
        return None, ""
    sp = sig.setpoint_rad.copy()
    sp[:, 2] = np.unwrap(sp[:, 2])
    got = span_in(sig.t_setpoint_s, sp, flown_intervals(sig.armed_s, sig.airborne_s))
    return (None, "") if got is None else (got[0], _AXES[got[1]])


def import_metadata(fmt: str, params: Mapping[str, float], info: Mapping[str, str],
                    kind: tuple[str, str], sig: Signals, notes: list[str] | None = None
                    ) -> dict[str, dict[str, str]]:
    """The metadata records an import writes (see the module docstring)."""
    span, axis = _setpoint_span(sig)
    return {
        "log.info": {"format": fmt, **{k: str(v) for k, v in info.items()}},
        "log.parameters": {k: repr(float(v)) for k, v in params.items()},
        "mavquad.import": {
            "format": fmt, "vehicle": kind[0], "vehicle_source": kind[1],
            "armed_s": json.dumps(sig.armed_s), "airborne_s": json.dumps(sig.airborne_s),
            "airborne_source": sig.airborne_source, "rates_hz": json.dumps(sig.rates_hz),
            "state_source": sig.state_source, "torque_source": sig.torque_source,
            "notes": json.dumps(notes or []),
            "setpoint_span_rad": json.dumps(span),
            "setpoint_axis": axis,
            "setpoint_source": sig.setpoint_source,
            "clock_offset_s": json.dumps(sig.clock_offset_s),
        },
    }
