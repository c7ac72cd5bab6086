"""Offline pole check of a recorded flight: read the MCAP, identify, compare with the design.

The file is read as a stream, so a file whose writer was killed (no summary, a torn last
chunk) is read as far as it goes and reported as recovered. Free-response segments start at
each ``reset`` event on ``/events`` and end at the next reset or the end of the log (a
torque setpoint is feedback, not a setpoint change); within a segment a few lost ``/state``
samples are interpolated on the uniform grid and longer gaps split it. The identification is
:func:`mavquad.identify.identify_poles` per decoupled axis of the design.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from mavquad.design import LoadedDesign, design_from_dict
from mavquad.errors import MavquadError
from mavquad.identify import Identification, identify_poles, match_poles

from .errors import BridgeError
from .physics import euler_rates
from .record import STATE_FIELDS

__all__ = ["LogError", "FlightLog", "read_log", "CheckResult", "check_flight", "segments_of",
           "kinematic_split", "design_of", "format_table", "plot_check"]

#: Gaps up to this many sample periods are filled by interpolation; longer ones split.
_MAX_FILLED_GAP = 5.5
#: Matches within radius + this many standard errors pass.
_SIGMAS = 3.0
#: Signal-to-noise ratio that ends the part of a segment used (see mavquad.identify).
IDENT_SNR = 4.0


class LogError(BridgeError, ValueError):
    """The file is not a usable flight log (not MCAP, no state, no segment)."""


@dataclass
class FlightLog:
    """What a flight log holds, as arrays and counts."""

    path: Path
    t_state_s: np.ndarray
    states: np.ndarray
    resets_s: list[float]
    events: list[tuple[int, int, str, str]]
    counts: Counter[str]
    first_ns: dict[str, int]
    last_ns: dict[str, int]
    metadata: dict[str, dict[str, str]]
    design_json: bytes | None
    closed_cleanly: bool
    recovered_bytes: int
    total_bytes: int
    schemas: dict[str, str] = field(default_factory=dict)
    #: Real-stack facts (format, vehicle, armed, rates) for logs imported or read by
    #: sitl_bridge.logs; None for our own recordings.
    facts: Any = None

    @property
    def duration_s(self) -> float:
        """From the first to the last message, s (log time)."""
        if not self.first_ns:
            return 0.0
        return (max(self.last_ns.values()) - min(self.first_ns.values())) / 1e9


def read_log(path: str | Path) -> FlightLog:
    """Read a flight MCAP as far as it goes.

    Raises
    ------
    LogError
        The file cannot be read or is not an MCAP.
    """
    p = Path(path)
    try:
        fh = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror}") from None
    channels: dict[int, str] = {}
    schemas: dict[int, str] = {}
    counts: Counter[str] = Counter()
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    t_state, states, resets, events = [], [], [], []
    metadata: dict[str, dict[str, str]] = {}
    design_blob = None
    footer = False
    total = p.stat().st_size
    try:
        reader = StreamReader(fh, skip_magic=False)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id, "?")
                    counts[topic] += 1
                    first.setdefault(topic, rec.log_time)
                    last[topic] = rec.log_time
                    if topic == "/state":
                        d = json.loads(rec.data)
                        t_state.append(d["t_vehicle_s"])
                        states.append([d[f] for f in STATE_FIELDS])
                    elif topic == "/events":
                        d = json.loads(rec.data)
                        events.append((rec.log_time, rec.publish_time, d.get("name", ""),
                                       d.get("message", "")))
                        if d.get("name") == "reset":
                            resets.append(rec.publish_time / 1e9)
                elif isinstance(rec, Attachment) and rec.name == "design.json":
                    design_blob = bytes(rec.data)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    footer = True
        except McapError as exc:
            if not counts and not channels:
                raise LogError(f"{p}: not an MCAP file ({exc})") from None
        except Exception as exc:  # noqa: BLE001 - a torn chunk raises from zstd or struct
            if not counts and not channels:
                raise LogError(f"{p}: not an MCAP file ({type(exc).__name__})") from None
        pos = fh.tell()
    finally:
        fh.close()
    return FlightLog(p, np.asarray(t_state, dtype=float), np.asarray(states, dtype=float),
                     sorted(resets), events, counts, first, last, metadata, design_blob, footer,
                     pos if not footer else total, total,
                     {channels.get(k, str(k)): v for k, v in schemas.items()})


def segments_of(log: FlightLog) -> tuple[list[np.ndarray], float]:
    """Free-response segments of uniformly sampled states, and the sample period, s."""
    if log.states.size == 0:
        raise LogError(f"{log.path}: no /state messages: nothing to identify")
    t = log.t_state_s
    dts = np.diff(t)
    dts = dts[dts > 0]
    if dts.size == 0:
        raise LogError(f"{log.path}: /state has no time spread")
    dt = float(np.median(dts))
    starts = log.resets_s or [float(t[0])]
    bounds = [*starts, np.inf]
    segs = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        idx = np.flatnonzero((t >= a - 1e-9) & (t < b))
        if idx.size < 10:
            continue
        ts = t[idx]
        cut = np.flatnonzero(np.diff(ts) > _MAX_FILLED_GAP * dt) + 1
        for part in np.split(idx, cut):
            if part.size < 10:
                continue
            tp = t[part]
            # a few lost packets are filled in on the uniform grid (linear interpolation);
            # only longer gaps split the segment
            grid = tp[0] + dt * np.arange(int(round((tp[-1] - tp[0]) / dt)) + 1)
            segs.append(np.column_stack([np.interp(grid, tp, log.states[part, j])
                                         for j in range(log.states.shape[1])]))
    if not segs:
        raise LogError(f"{log.path}: no free-response segment of at least 10 samples")
    return segs, dt


@dataclass
class CheckResult:
    """The verdict of a pole check."""

    verdict: str
    identification: Identification
    matches: list[dict[str, Any]]
    residues: list[dict[str, Any]]
    gamma_ok: bool
    radius_ok: bool
    segments: int
    recovered: bool
    design: LoadedDesign
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        return {
            "verdict": self.verdict,
            "identified_poles": [[float(p.real), float(p.imag)]
                                 for p in self.identification.poles],
            "sigma": [float(s) for s in self.identification.sigma],
            "matches": self.matches,
            "residues": self.residues,
            "gamma_ok": self.gamma_ok,
            "radius_ok": self.radius_ok,
            "segments": self.segments,
            "recovered": self.recovered,
            "gamma": self.design.gamma,
            "radius": self.design.radius,
            "notes": self.notes,
        }


def design_of(log: FlightLog, override: LoadedDesign | None) -> LoadedDesign:
    """The design to compare with: ``override``, else the one attached to the log."""
    if override is not None:
        return override
    if log.design_json is None:
        raise LogError(f"{log.path}: no design.json attached; pass --design")
    try:
        return design_from_dict(json.loads(log.design_json), source=f"{log.path}:design.json")
    except (json.JSONDecodeError, MavquadError) as exc:
        raise LogError(f"{log.path}: attached design is unusable: {exc}") from None


def kinematic_split(seg: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Separate the linear dynamics from the Euler kinematics of a ``[phi, p, theta, q, psi,
    r]`` segment.

    The design is linear in (angle, body rate); the vehicle's angles integrate the Euler
    rates, which away from hover mix the axes (at roll 0.3 rad, 30 % of the pitch rate
    turns the yaw angle). The accumulated excess ``E = sum (euler_rate - body_rate) dt``
    (from samples before each one, so it carries none of their own noise) is taken out of
    the angles and given to the identification as a known input.
    """
    excess = np.array([np.subtract(euler_rates(x[0], x[2], x[1], x[3], x[5]), x[[1, 3, 5]])
                       for x in seg])
    acc = np.vstack([np.zeros(3), np.cumsum(excess[:-1], axis=0) * dt])
    corrected = seg.copy()
    corrected[:, [0, 2, 4]] -= acc
    return corrected, acc


def check_flight(log: FlightLog, design: LoadedDesign | None = None) -> CheckResult:
    """Identify the closed-loop poles of a flight and compare them with its design."""
    d = design_of(log, design)
    segs, dt = segments_of(log)
    split = [kinematic_split(s, dt) for s in segs]
    try:
        ident = identify_poles([c for c, _ in split], dt, state_blocks=[(0, 1), (2, 3), (4, 5)],
                               inputs=[e for _, e in split], input_blocks=[(0,), (1,), (2,)],
                               snr=IDENT_SNR)
    except (MavquadError, np.linalg.LinAlgError) as exc:
        raise LogError(f"{log.path}: identification failed: {exc}") from None
    found, left = match_poles(d.desired, ident)
    matches = []
    radius_ok = True
    for m in found:
        ok = bool(m.error <= d.radius + _SIGMAS * m.sigma)
        radius_ok = radius_ok and ok
        matches.append({"designed": [float(m.designed.real), float(m.designed.imag)],
                        "identified": [float(m.identified.real), float(m.identified.imag)],
                        "error": float(m.error), "sigma": float(m.sigma), "within_radius": ok})
    residues = []
    gamma_ok = True
    for p in left:
        j = int(np.argmin(np.abs(ident.poles - p)))
        s = float(ident.sigma[j])
        ok = bool(p.real < d.gamma + _SIGMAS * s)
        gamma_ok = gamma_ok and ok
        residues.append({"pole": [float(p.real), float(p.imag)], "sigma": s, "left_of_gamma": ok})
    notes = []
    recovered = not log.closed_cleanly
    if recovered:
        notes.append(f"file was not closed cleanly: read {log.recovered_bytes} of "
                     f"{log.total_bytes} bytes, {sum(log.counts.values())} messages recovered")
    notes += _link_notes(log)
    verdict = "PASS" if radius_ok and gamma_ok else "FAIL"
    return CheckResult(verdict, ident, matches, residues, gamma_ok, radius_ok, len(segs),
                       recovered, d, notes)


#: Setpoints lost on the way above this share make the identification unreliable.
LOST_SETPOINTS_WARN = 0.02


def _link_notes(log: FlightLog) -> list[str]:
    """Warnings from the flight's link events: the identification takes every setpoint the
    streamer sent as applied, which a lossy link breaks (the vehicle held the previous one)."""
    notes = []
    for _t, _pub, name, text in log.events:
        if name != "link" or not text.startswith("setpoints: "):
            continue
        try:
            sent = int(text.split("setpoints: ")[1].split(" sent")[0])
            lost = int(text.split("vehicle, ")[1].split(" lost")[0])
        except (IndexError, ValueError):
            continue
        if sent and lost / sent > LOST_SETPOINTS_WARN:
            notes.append(f"{lost} of {sent} setpoints ({100 * lost / sent:.1f} %) never reached "
                         "the vehicle or were overtaken; the identification assumes each sent "
                         "setpoint was applied, so this verdict says little about the design")
    return notes


def format_table(res: CheckResult) -> str:
    """The terminal report of a pole check."""
    rows = [f"{'designed pole':>18}{'identified':>22}{'error':>9}{'sigma':>8}  within radius"]
    for m in res.matches:
        dz = complex(*m["designed"])
        iz = complex(*m["identified"])
        ok = "yes" if m["within_radius"] else "NO"
        rows.append(f"{dz.real:>9.3f}{dz.imag:+8.3f}i {iz.real:>12.3f}{iz.imag:+8.3f}i"
                    f"{m['error']:>9.3f}{m['sigma']:>8.3f}  {ok}")
    for r in res.residues:
        z = complex(*r["pole"])
        rows.append(f"{'residue':>18} {z.real:>12.3f}{z.imag:+8.3f}i{'':>9}{r['sigma']:>8.3f}  "
                    f"left of gamma {res.design.gamma:g}: {'yes' if r['left_of_gamma'] else 'NO'}")
    rows.append(f"radius {res.design.radius:g} (+{_SIGMAS:g} sigma): "
                f"{'ok' if res.radius_ok else 'VIOLATED'}; gamma {res.design.gamma:g} "
                f"(+{_SIGMAS:g} sigma): {'ok' if res.gamma_ok else 'VIOLATED'}; "
                f"segments {res.segments}")
    rows.extend(f"note: {n}" for n in res.notes)
    rows.append(f"verdict: {res.verdict}")
    return "\n".join(rows)


def plot_check(res: CheckResult, path: str | Path) -> None:
    """Designed vs identified poles with the gamma line and the radius circles (PNG)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    t = np.linspace(0, 2 * np.pi, 200)
    for i, d in enumerate(res.design.desired):
        ax.plot(d.real + res.design.radius * np.cos(t), d.imag + res.design.radius * np.sin(t),
                color="blue", lw=1, label=f"radius {res.design.radius:g}" if i == 0 else None)
    dz = np.array([complex(*p) for p in res.design.doc.get("poles", [])])
    if dz.size:
        ax.scatter(dz.real, dz.imag, marker="o", facecolors="none", edgecolors="blue",
                   label="designed poles")
    p = res.identification.poles
    ax.errorbar(p.real, p.imag, xerr=2 * res.identification.sigma, fmt="x", color="red",
                label="identified (2 sigma)")
    ax.axvline(res.design.gamma, color="green", label=f"gamma {res.design.gamma:g}")
    ax.set_xlabel("real part (rad/s)")
    ax.set_ylabel("imaginary part (rad/s)")
    ax.set_title(f"pole check: {res.verdict}", fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
