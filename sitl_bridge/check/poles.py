"""Offline pole check of a recorded flight: read the MCAP, identify, compare with the design.

The file is read as a stream, so a file whose writer was killed (no summary, a torn last
chunk) is read as far as it goes and reported as recovered. Free-response segments start at
each ``reset`` event on ``/events`` and end at the next reset or the end of the log (a
torque setpoint is feedback, not a setpoint change); within a segment a few lost ``/state``
samples are interpolated on the uniform grid and longer gaps split it. The identification is
the structured fit of the flown plant per axis (:func:`mavquad.flownid.identify_flown`, with
the logged torque setpoint as the known input where the log has it), after the prechecks of
:mod:`mavquad.identify`; :func:`mavquad.verdict.decide` rules at 3 sigma.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from mavquad.design import LoadedDesign, design_from_dict
from mavquad.errors import MavquadError
from mavquad.identify import MIN_SNR, Identification, excitation_snr, noise_level, rate_check
from mavquad.plant import DEFAULT_RATE_HZ, FlownPlant, closed_loop_poles
from mavquad.verdict import Z_DEFAULT, decide

from ..errors import LogError
from ..record.writer import STATE_FIELDS

if TYPE_CHECKING:
    from mavquad.flownid import FlownIdentification

__all__ = ["LogError", "FlightLog", "read_log", "CheckResult", "check_flight", "segments_of",
           "design_of", "predicted_poles"]

#: Gaps up to this many sample periods are filled by interpolation; longer ones split.
_MAX_FILLED_GAP = 5.5
#: The fitted model's residual may exceed the noise measured on the log by this factor.
FIT_RATIO_MAX = 1.5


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
    #: /torque_setpoint: vehicle time (s) and the commanded torque (N m) per axis
    t_torque_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    torque_nm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: /excitation: vehicle time (s) and the known excitation torque (N m) in the command
    t_excitation_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    excitation_nm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: vehicle HEARTBEATs seen, and how many of them said armed (None: no heartbeat logged)
    heartbeats: int = 0
    heartbeats_armed: int = 0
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
    torque: list[list[float]] = []
    excitation: list[list[float]] = []
    beats = [0, 0]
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
                    elif topic in ("/torque_setpoint", "/excitation"):
                        d = json.loads(rec.data)
                        (torque if topic == "/torque_setpoint" else excitation).append(
                            [d["t_vehicle_s"], d["roll_nm"], d["pitch_nm"], d["yaw_nm"]])
                    elif topic == "/mavlink/HEARTBEAT":
                        d = json.loads(rec.data)
                        if d.get("direction") == "rx" and d.get("autopilot", 8) != 8:
                            beats[0] += 1
                            beats[1] += int(bool(int(d.get("base_mode", 0)) & 128))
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
    tq = np.asarray(torque, dtype=float).reshape(-1, 4)
    ex = np.asarray(excitation, dtype=float).reshape(-1, 4)
    return FlightLog(p, np.asarray(t_state, dtype=float), np.asarray(states, dtype=float),
                     sorted(resets), events, counts, first, last, metadata, design_blob, footer,
                     pos if not footer else total, total,
                     {channels.get(k, str(k)): v for k, v in schemas.items()},
                     tq[:, 0], tq[:, 1:], ex[:, 0], ex[:, 1:], beats[0], beats[1])


def segments_of(log: FlightLog, with_times: bool = False) -> Any:
    """Free-response segments of uniformly sampled states, and the sample period, s (and,
    ``with_times``, each segment's sample times, s)."""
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
    segs, times = [], []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        idx = np.flatnonzero((t >= a - 1e-9) & (t < b))
        if idx.size < 10:
            continue
        ts = t[idx]
        cut = np.flatnonzero(np.diff(ts) > _MAX_FILLED_GAP * dt) + 1
        for part in np.split(idx, cut):
            # a sample stamped like the next one was overtaken (the state just before a
            # reset, logged at the reset's instant): the later one holds
            part = part[np.append(np.diff(t[part]) > 0, True)]
            if part.size < 10:
                continue
            tp = t[part]
            # a few lost packets are filled in on the uniform grid (linear interpolation);
            # only longer gaps split the segment
            grid = tp[0] + dt * np.arange(int(round((tp[-1] - tp[0]) / dt)) + 1)
            segs.append(np.column_stack([np.interp(grid, tp, log.states[part, j])
                                         for j in range(log.states.shape[1])]))
            times.append(grid)
    if not segs:
        raise LogError(f"{log.path}: no free-response segment of at least 10 samples")
    return (segs, dt, times) if with_times else (segs, dt)


#: How a verdict reads as the design's promise.
PROMISE_WORDS = {"PASS": "kept", "FAIL": "missed", "INCONCLUSIVE": "undecided"}


@dataclass
class CheckResult:
    """The verdict of a pole check: PASS, FAIL or INCONCLUSIVE, with the evidence."""

    verdict: str
    identification: Identification | FlownIdentification
    matches: list[dict[str, Any]]
    residues: list[dict[str, Any]]
    gamma_ok: bool
    radius_ok: bool
    segments: int
    recovered: bool
    design: LoadedDesign
    notes: list[str] = field(default_factory=list)
    #: why the verdict is what it is (the undecided or violating poles, failed pre-checks)
    reasons: list[str] = field(default_factory=list)
    #: the pre-checks and what each found
    checks: list[dict[str, Any]] = field(default_factory=list)
    #: the design's K on the flown-plant model of the log's airframe, rad/s
    predicted: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=complex))
    mode: str = ""
    z: float = Z_DEFAULT

    @property
    def promise(self) -> str:
        """"kept" / "missed" / "undecided": the design's retained poles within the radius
        and the residues left of gamma, on what flew (the verdict, once the model fits)."""
        return PROMISE_WORDS[self.verdict]

    @property
    def model_validity(self) -> str:
        """"explained" / "not explained" / "undecided": whether the fitted model explains
        the flight (its residual against the measured noise: the "model fit" check)."""
        fit = [c for c in self.checks if c.get("check") == "model fit"]
        if not fit:
            return "undecided"
        return "explained" if fit[-1]["ok"] else "not explained"

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        return {
            "verdict": self.verdict,
            "promise": self.promise,
            "model_validity": self.model_validity,
            "reasons": self.reasons,
            "checks": self.checks,
            "mode": self.mode,
            "z": self.z,
            "identified_poles": [[float(p.real), float(p.imag)]
                                 for p in self.identification.poles],
            "sigma": [float(s) for s in self.identification.sigma],
            "predicted_poles": [[float(p.real), float(p.imag)] for p in self.predicted],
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


def predicted_poles(d: LoadedDesign, control_hz: float = DEFAULT_RATE_HZ) -> np.ndarray:
    """The design's K on the flown-plant model of its airframe (lag, hold, no delay), rad/s."""
    af = d.airframe
    b = np.asarray(d.doc.get("b", af.b()), dtype=float)
    h = af.jr_kg_m2 * af.omega_r_rad_s
    return np.asarray(closed_loop_poles(d.k, b, FlownPlant(af.actuator_tau_s, control_hz, 0),
                                        q=(-h / af.ixx_kg_m2, h / af.iyy_kg_m2))[0])


def _at(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray, tol_s: float
        ) -> tuple[np.ndarray, np.ndarray]:
    """The rows of ``v_src`` stamped at each ``t`` (the latest at or before it), and where
    one was found within ``tol_s``."""
    order = np.argsort(t_src, kind="stable")  # equal stamps: the last recorded wins
    ts = t_src[order]
    j = np.clip(np.searchsorted(ts, t + 1e-6, side="right") - 1, 0, ts.size - 1)
    return v_src[order][j], np.abs(ts[j] - t) < tol_s


def _fit_data(log: FlightLog) -> tuple[np.ndarray, float, list[int], np.ndarray | None,
                                       np.ndarray | None]:
    """Segments concatenated, the period, where each starts, the command (N m) and the
    known excitation (N m) at each sample (None when the log has no command)."""
    segs, dt, times = segments_of(log, with_times=True)
    # the command in force over a segment's first period may predate its reset (the vehicle
    # applies the setpoint it holds): start each segment one sample in, from a fitted state
    segs = [s[1:] for s in segs]
    times = [t[1:] for t in times]
    x = np.vstack(segs)
    t = np.concatenate(times)
    starts = [int(v) for v in np.cumsum([0] + [s.shape[0] for s in segs[:-1]])]
    cmd = exc = None
    if log.t_torque_s.size >= 0.9 * x.shape[0]:
        c, hit = _at(log.t_torque_s, log.torque_nm, t, 1.5 * dt)
        if np.mean(hit) > 0.99:
            cmd = c
            exc = np.zeros_like(cmd)
            if log.t_excitation_s.size:
                e, ehit = _at(log.t_excitation_s, log.excitation_nm, t, 0.5 * dt)
                exc[ehit] = e[ehit]
    return x, dt, starts, cmd, exc


def _prechecks(log: FlightLog, x: np.ndarray, dt: float, predicted: np.ndarray
               ) -> list[dict[str, Any]]:
    """Can this log support an identification at all? Each check: name, ok, message."""
    out = []
    said_armed = any(text.lower().startswith("armed") for _t, _p, _n, text in log.events)
    if log.heartbeats or said_armed:
        armed = log.heartbeats_armed > 0 or said_armed
        seen = f"{log.heartbeats_armed} of {log.heartbeats} vehicle heartbeats armed"
        out.append({"check": "armed", "ok": armed, "message": (
            (f"armed (the vehicle said so; {seen})" if said_armed else f"armed ({seen})")
            if armed else
            f"the vehicle never armed ({log.heartbeats} heartbeats, none armed): nothing flew; "
            "a flight would decide")})
    fastest = float(np.max(np.abs(predicted[np.isfinite(predicted)])))
    ok, msg = rate_check(dt, fastest)
    out.append({"check": "rate", "ok": ok, "message": msg})
    if ok and abs(dt * DEFAULT_RATE_HZ - 1.0) > 0.05:
        out.append({"check": "control rate", "ok": False, "message": (
            f"states every {dt * 1e3:.3g} ms but the controller runs every "
            f"{1e3 / DEFAULT_RATE_HZ:.3g} ms: log the states at the control rate")})
    snr = excitation_snr(x[:, [0, 2, 4]])
    axes = ("roll", "pitch", "yaw")
    weak = [a for a, v in zip(axes, snr, strict=True) if not v >= MIN_SNR]
    out.append({"check": "excitation", "ok": not weak, "message": (
        "signal-to-noise " + ", ".join(f"{a} {v:.3g}" for a, v in zip(axes, snr, strict=True))
        + ("" if not weak else f": {', '.join(weak)} below {MIN_SNR:g}, no response to "
           "identify (a reset to an initial condition, or excitation, would give one)"))})
    return out


def _empty(dt: float) -> Identification:
    return Identification(np.zeros(0, dtype=complex), np.zeros(0), 0, dt, 0)


def _identify(log: FlightLog, d: LoadedDesign, x: np.ndarray, dt: float, starts: list[int],
              cmd: np.ndarray | None, exc: np.ndarray | None) -> FlownIdentification:
    # here, not at import: the fit's scipy (0.8 s of imports) is for a log that gets this far
    from mavquad.flownid import identify_flown, regress_gains

    af = d.airframe
    inertia = (af.ixx_kg_m2, af.iyy_kg_m2, af.izz_kg_m2)
    tau0 = af.actuator_tau_s or 0.02
    if cmd is not None and exc is not None:
        u = cmd / af.arm_m
        kap, _rel = regress_gains(x, u - exc / af.arm_m)
        return identify_flown(x, dt, mode="known_input", command=u, k_applied=kap,
                              inertia_kg_m2=inertia, tau0_s=tau0, segment_starts=starts[1:])
    b = np.asarray(d.doc.get("b", af.b()), dtype=float)
    g0 = np.array([[b[i] * d.k[i, 2 * i], b[i] * d.k[i, 2 * i + 1]] for i in range(3)])
    return identify_flown(x, dt, mode="state_feedback", gains0=g0, inertia_kg_m2=inertia,
                          tau0_s=tau0, segment_starts=starts[1:])


def check_flight(log: FlightLog, design: LoadedDesign | None = None) -> CheckResult:
    """Identify the closed-loop poles of a flight and decide PASS, FAIL or INCONCLUSIVE.

    Raises
    ------
    LogError
        The log has no usable states (unusable input, not a verdict).
    """
    d = design_of(log, design)
    predicted = predicted_poles(d)
    try:
        x, dt, starts, cmd, exc = _fit_data(log)
        short = ""
    except LogError as err:
        if log.states.shape[0] < 4 or "segment" not in str(err):
            raise  # no states at all: unusable input, not a verdict
        # states, but no stretch long enough: say why the log cannot decide
        x, dt, starts, cmd, exc = (log.states, float(np.median(np.diff(log.t_state_s))), [0],
                                   None, None)
        short = (f"no stretch of at least 10 states at a steady rate ({log.states.shape[0]} "
                 "states in all): a longer flight, logged faster")
    notes = []
    recovered = not log.closed_cleanly
    if recovered:
        notes.append(f"file was not closed cleanly: read {log.recovered_bytes} of "
                     f"{log.total_bytes} bytes, {sum(log.counts.values())} messages recovered")
    notes += _link_notes(log)
    checks = _prechecks(log, x, dt, predicted)

    def undecided(why: list[str], ident: Identification | FlownIdentification | None = None,
                  mode: str = "") -> CheckResult:
        return CheckResult("INCONCLUSIVE", ident if ident is not None else _empty(dt), [], [],
                           False, False, len(starts), recovered, d, notes, why, checks,
                           predicted, mode)

    failed = [c["message"] for c in checks if not c["ok"]] + ([short] if short else [])
    if failed:
        return undecided(failed)
    try:
        ident = _identify(log, d, x, dt, starts, cmd, exc)
    except (MavquadError, np.linalg.LinAlgError, ValueError) as err:
        return undecided([f"identification failed: {err}"])
    lvl = noise_level(x)
    ratio = max(f.noise[i] / max(float(lvl[2 * a + i]), 1e-12)
                for a, f in enumerate(ident.fits) for i in range(2))
    fits = bool(ratio <= FIT_RATIO_MAX)
    checks.append({"check": "model fit", "ok": fits, "message": (
        f"residual {ratio:.3g} x the measured noise (at most {FIT_RATIO_MAX:g}): the flown-plant "
        "model explains the log" if fits else
        f"residual {ratio:.3g} x the measured noise: the flown-plant model does not explain "
        "this log (a real-time loop whose commands do not line up with the samples, another "
        "controller, saturation, a failsafe), so its poles prove nothing; a lockstep flight "
        "would decide")})
    if not fits:
        return undecided([checks[-1]["message"]], ident, ident.mode)
    v = decide(d.desired, ident.poles, ident.sigma, d.radius, d.gamma)
    matches = [{"designed": [o.designed.real, o.designed.imag] if o.designed is not None
                else None, "identified": [o.identified.real, o.identified.imag],
                "error": o.error, "sigma": o.sigma, "bound": [o.bound_lo, o.bound_hi],
                "status": o.status, "within_radius": o.status == "inside"}
               for o in v.poles if o.kind == "retained"]
    residues = [{"pole": [o.identified.real, o.identified.imag], "sigma": o.sigma,
                 "bound": [o.bound_lo, o.bound_hi], "status": o.status,
                 "left_of_gamma": o.status == "left"} for o in v.poles if o.kind == "residue"]
    return CheckResult(v.verdict, ident, matches, residues,
                       all(r["left_of_gamma"] for r in residues),
                       all(m["within_radius"] for m in matches), len(starts), recovered, d,
                       notes, v.reasons, checks, predicted, ident.mode, v.z)
