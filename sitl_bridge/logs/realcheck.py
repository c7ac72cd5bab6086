"""The pole check of a real-stack log: vehicle kind, the gains its parameters fly, the
precheck, and only then :func:`sitl_bridge.check.poles.check_flight` on the flown segments.

Verdicts: PASS / FAIL come from ``check_flight``; INCONCLUSIVE when the precheck finds
the log cannot decide (with each reason), or when no design is given (the poles the log's
parameters give are shown, but a verdict needs the design they should retain).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign

from ..check.cascadecheck import CascadeAxis, overall
from ..check.poles import CheckResult, FlightLog, LogError, check_flight, design_of
from ..check.report import format_table
from ..errors import UnsupportedVehicle
from .convert import LogFacts
from .precheck import FLYING_KINDS, MAX_SETPOINT_SPAN_RAD, Precheck, precheck
from .setpointcheck import (
    MIN_MOVES,
    MOVE_RAD,
    MOVE_S,
    check_setpoint_log,
    excited_windows,
    setpoint_series,
)
from .stackparams import closed_loop_poles, log_gains, param_differences

__all__ = ["RealCheck", "UnsupportedVehicle", "check_real_log", "format_real", "INCONCLUSIVE"]

INCONCLUSIVE = "INCONCLUSIVE"


@dataclass
class RealCheck:
    """Everything ``check-log`` reports on a real-stack log."""

    verdict: str
    precheck: Precheck
    airframe_note: str
    flavor: str | None
    param_k: np.ndarray | None
    param_poles: np.ndarray | None
    design_poles: np.ndarray | None
    param_differences: list[str]
    reasons: list[str] = field(default_factory=list)
    check: CheckResult | None = None
    #: the cascade fit per excited axis, when the setpoint was the known input
    cascade: list[CascadeAxis] = field(default_factory=list)
    #: the design's retention radius and gamma, rad/s (None without a design)
    radius: float | None = None
    gamma: float | None = None

    @property
    def promise(self) -> str:
        """"kept" (every axis kept it), "missed" (an axis missed it) or "undecided"."""
        if self.cascade:
            words = [a.as_dict()["promise"] for a in self.cascade]
            return ("missed" if "missed" in words else
                    "kept" if all(w == "kept" for w in words) else "undecided")
        return self.check.promise if self.check is not None else "undecided"

    @property
    def model_validity(self) -> str:
        """"explained" (the loop flew as its parameters predict, every axis), "not explained"
        (on an axis) or "undecided"."""
        if self.cascade:
            words = [a.as_dict()["model_validity"] for a in self.cascade]
            return ("not explained" if "not explained" in words else
                    "explained" if all(w == "explained" for w in words) else "undecided")
        return self.check.model_validity if self.check is not None else "undecided"

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` document."""
        def plist(p: np.ndarray | None) -> list[list[float]] | None:
            return None if p is None else [[float(z.real), float(z.imag)] for z in p]

        doc: dict[str, Any] = {
            "verdict": self.verdict, "reasons": self.reasons,
            "facts": self.precheck.facts, "flown_s": self.precheck.flown_s,
            "state_rate_hz": self.precheck.state_rate_hz,
            "needed_rate_hz": self.precheck.needed_rate_hz,
            "airframe": self.airframe_note, "flavor": self.flavor,
            "param_K": None if self.param_k is None else self.param_k.tolist(),
            "param_poles": plist(self.param_poles), "design_poles": plist(self.design_poles),
            "param_differences": self.param_differences,
        }
        # the keys of our own recordings' document, so one reader handles both: empty when
        # nothing was identified (no pole table is evidence then)
        inner = self.check.to_json() if self.check is not None else {}
        doc["precheck_reasons"] = list(self.reasons)
        doc["reasons"] = self.reasons + [r for r in inner.get("reasons", [])
                                         if r not in self.reasons]
        for key in ("identified_poles", "sigma", "predicted_poles", "matches", "residues"):
            doc[key] = inner.get(key, [])
        if self.check is not None:
            doc["check"] = inner
        doc["promise"], doc["model_validity"] = self.promise, self.model_validity
        if self.cascade:
            axes = [a.as_dict() for a in self.cascade]
            doc["identification"] = ("cascade fit with the logged attitude setpoint as the "
                                     "input (sitl_bridge.check.cascadefit)")
            doc["axes"] = axes
            doc["identified_poles"] = [p for a in axes for p in a.get("identified_poles", [])]
            doc["sigma"] = [s for a in axes for s in a.get("identified_sigma", [])]
            doc["predicted_poles"] = [p for a in axes for p in a["predicted_poles"]]
            doc["reasons"] = self.reasons + [r for a in axes for r in a["reasons"]]
        return doc


def check_real_log(log: FlightLog, facts: LogFacts, design: LoadedDesign | None,
                   airframe: Airframe | None,
                   design_params: Mapping[str, float] | None = None) -> RealCheck:
    """Precheck a real-stack log and, when it can decide, identify its flown segments.

    Raises
    ------
    UnsupportedVehicle
        A fixed-wing, rover or other non-multirotor log.
    LogError
        No design and no attitude parameters: nothing to check against.
    """
    if design is None and log.design_json is not None:  # attached at import (--design)
        design = design_of(log, None)
    if facts.vehicle not in (*FLYING_KINDS, "unknown"):
        name = (facts.vehicle[len("other ("):-1] if facts.vehicle.startswith("other (")
                else facts.vehicle)
        article = "an" if name[:1].lower() in "aeiou" else "a"
        raise UnsupportedVehicle(
            f"{log.path}: {article} {name} log ({facts.vehicle_source}): the pole check "
            "models a multirotor's attitude loop, so it cannot check this vehicle")
    if airframe is not None:
        af, note = airframe, f"airframe {airframe.name or '(given)'} (--airframe)"
    elif design is not None:
        af, note = design.airframe, f"airframe {design.airframe.name} (from the design)"
    else:
        af, note = Airframe.paper(), ("airframe assumed: the paper's Table I (pass --airframe "
                                      "for the vehicle that flew)")
    gains = log_gains(facts.params, af)
    flavor, pk, ppoles = None, None, None
    if gains is not None:
        flavor, pk = gains
        ppoles = closed_loop_poles(pk, af)
    dpoles = (np.array([complex(*p) for p in design.doc.get("poles", [])])
              if design is not None else None)
    diffs = param_differences(facts.params, design, flavor) if design and flavor else []
    if dpoles is not None and dpoles.size:
        # a stack design's poles hold its filters' (PX4's 40 Hz biquad: |p| = 273 rad/s),
        # which no fit identifies: the sampling needed is its cascade's, the equivalent's
        eq = (design.doc.get("equivalent") or {}).get("poles") if design else None
        to_check = np.array([complex(*p) for p in eq]) if eq else dpoles
        origin = "the design"
    elif ppoles is not None:
        to_check = ppoles
        origin = (f"the log's {flavor} parameters on {note.split(': ')[-1]}"
                  if airframe is None and design is None else
                  f"the log's {flavor} parameters on the given airframe")
    else:
        old = (" (ArduCopter before 3.4 names its gains RATE_RLL_P / STB_RLL_P, on the "
               "centidegree and +-4500 scales of its old controller: they are not inverted)"
               if "RATE_RLL_P" in facts.params and "STB_RLL_P" in facts.params else "")
        raise LogError(f"{log.path}: no design and no complete MC_* / ATC_* attitude "
                       f"parameters in the log{old}: pass --design design.json")
    series = None
    moving = (facts.setpoint_span_rad or 0.0) > MAX_SETPOINT_SPAN_RAD
    if design is not None and flavor is not None and not log.resets_s and moving:
        # a setpoint that moves is the known input of the stack's cascade (a held one
        # leaves free responses, which check_flight fits)
        series = setpoint_series(log.path)
    pc = precheck(facts, log.t_state_s, log.states, to_check, resets=len(log.resets_s),
                  poles_from=origin, setpoint_input=series is not None)
    res = RealCheck(INCONCLUSIVE, pc, note, flavor, pk, ppoles, dpoles, diffs,
                    list(pc.reasons), radius=None if design is None else design.radius,
                    gamma=None if design is None else design.gamma)
    if not pc.decidable:
        return res
    if design is None:
        res.reasons.append("no design given: the poles the log's parameters give are shown; "
                           "pass --design design.json (the design that was uploaded) for a "
                           "PASS or FAIL")
        return res
    if series is not None:
        assert flavor is not None
        windows = excited_windows(series[0], series[1], pc.flown_s)
        if not windows:
            res.reasons.append(
                f"the attitude setpoint never moves by {MOVE_RAD:g} rad within {MOVE_S:g} s "
                f"at least {MIN_MOVES} times in flight: the cascade fit needs setpoint steps "
                "(doublets, PRBS); a flight with them would decide")
            return res
        res.cascade = check_setpoint_log(log.t_state_s, log.states, series[0], series[1],
                                         windows, design, flavor, facts.params, design_params)
        res.verdict = overall(res.cascade)
        return res
    keep = np.zeros(log.t_state_s.size, dtype=bool)
    for a, b in pc.flown_s:
        keep |= (log.t_state_s >= a) & (log.t_state_s <= b)
    flown = dataclasses.replace(log, t_state_s=log.t_state_s[keep], states=log.states[keep])
    # the logged controller output is not a known input here: regressing K from it (what the
    # known-input fit needs) is exact only when the command is -K x; the synthetic ULog's PRBS
    # is 87-97 % of the command's rms and biased K by up to 1.5x (poles -3 and -2 +- 2i came
    # out as -3.21 +- 1.93i and -2.18), and a real stack's output also carries its I, D and
    # filters (docs/logs.md, "Real flight logs"); the state-feedback fit of the free response is
    # used
    res.check = check_flight(flown, design)
    res.verdict = res.check.verdict
    return res


def _poles(p: np.ndarray) -> str:
    return ", ".join(f"{z.real:.3f}{z.imag:+.3f}i" for z in p)


def format_real(res: RealCheck) -> str:
    """The terminal report."""
    rows = list(res.precheck.facts)
    rows.append(res.airframe_note)
    if res.param_poles is not None:
        rows.append(f"{res.flavor} attitude parameters in the log give (linear, I/D/FF left "
                    f"out) poles: {_poles(res.param_poles)} rad/s")
    else:
        rows.append("no complete MC_* / ATC_* attitude parameters in the log")
    if res.design_poles is not None:
        rows.append(f"design poles: {_poles(res.design_poles)} rad/s")
        if res.flavor:
            rows.append("the log's parameters differ from the design's: " +
                        "; ".join(res.param_differences) if res.param_differences else
                        "the log's parameters are the design's (within 1 %)")
    if res.cascade:
        rows.append("identified from the logged attitude setpoint (cascade fit; 3 sigma):")
        for a in res.cascade:
            d = a.as_dict()
            if a.fit is None:
                rows.append(f"  {a.axis:<6} no fit: {a.error}")
                continue
            ident = ", ".join(f"{z.real:.3f}{z.imag:+.3f}i ({s:.3f})"
                              for z, s in zip(a.fit.poles, a.fit.sigma, strict=True))
            rows.append(f"  {a.axis:<6} {d['window_s'][0]:.1f}-{d['window_s'][1]:.1f} s: "
                        f"identified {ident}")
            rows.append(f"  {'':<6} its parameters predict {_poles(a.predicted)}: "
                        f"{d['model_validity']}; design's poles {d['promise']}; "
                        f"{a.verdict.verdict}")
            rows.extend(f"  {'':<6} - {r}" for r in a.verdict.reasons)
        rows.append(f"verdict: {res.verdict}")
    elif res.check is not None:
        rows.append(format_table(res.check))
    else:
        rows.extend(f"reason: {r}" for r in res.reasons)
        rows.append(f"verdict: {res.verdict}")
    return "\n".join(rows)
