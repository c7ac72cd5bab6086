"""The pole check of a real-stack flight: identified against predicted, per axis, three verdicts.

Per axis the dominant (slowest) pole of the fitted response is compared with the same fit of
the design's predicted response (:mod:`.stepid`): the design's K, the actuator lag, and what
the stack is known to add (its :class:`~.stepid.LoopModel`: on ArduPilot the rate
integral ATC_RAT_*_I, which cannot be 0 within its documented range). With ``r`` the
design's retention radius and ``sigma`` the identified pole's standard error:

* the axis is undecided (INCONCLUSIVE) when the fit explains too little (normalised rms
  residual above :data:`MAX_NRMSE`);
* otherwise it FAILs when ``|identified - predicted| > r + 2 sigma`` (the pole is outside the
  disc with margin, however wide sigma is), PASSes when the distance is within that and
  ``sigma <= r`` (the fit is sharp enough to place the pole in the disc), and is INCONCLUSIVE
  otherwise.

The flight FAILs when any axis FAILs, PASSes when at least one axis PASSes and none FAILs,
and is INCONCLUSIVE otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavquad.design import LoadedDesign

from .flight import FlightData
from .stepid import AXES, AxisFit, LoopModel, dominant, fit_axis, predicted_response

__all__ = ["AxisCheck", "check_flight_data", "MAX_NRMSE", "overall"]

MAX_NRMSE = 0.3


@dataclass(frozen=True)
class AxisCheck:
    """One axis: identified and predicted fits, distance, verdict."""

    axis: str
    identified: AxisFit
    predicted: AxisFit
    design_loop_poles: tuple[complex, ...]
    distance: float
    verdict: str
    model: LoopModel
    #: the same fit of the design's loop with the actuator lag only (no stack model)
    lag_only: AxisFit
    radius: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        def c(z: complex) -> list[float]:
            return [round(z.real, 5), round(z.imag, 5)]
        return {"axis": self.axis, "verdict": self.verdict,
                "identified_poles": [c(z) for z in self.identified.poles],
                "predicted_poles": [c(z) for z in self.predicted.poles],
                "identified_dominant": c(dominant(self.identified.poles)),
                "predicted_dominant": c(dominant(self.predicted.poles)),
                "distance": round(self.distance, 5),
                "sigma": round(self.identified.pole_sigma, 5),
                "nrmse": round(self.identified.nrmse, 5), "gain": round(self.identified.gain, 5),
                "predicted_loop_poles": [c(z) for z in self.design_loop_poles],
                "stack_model": {"gyro_lp_hz": self.model.gyro_lp_hz,
                                "target_lp_hz": self.model.target_lp_hz,
                                "i_over_p_1_s": round(self.model.i_over_p_1_s, 6)},
                "lag_only_dominant": c(dominant(self.lag_only.poles)),
                "lag_only_distance": round(self.lag_only_distance, 5),
                "promise": self.promise}

    @property
    def lag_only_distance(self) -> float:
        """Identified dominant pole to the design's loop with the lag only, 1/s."""
        return float(abs(dominant(self.identified.poles) - dominant(self.lag_only.poles)))

    @property
    def promise(self) -> str:
        """Whether the real loop keeps the design's poles (its K plus the lag) within the
        radius: "kept", "missed", or "undecided" (as the verdict decides, on the lag-only
        prediction)."""
        return {"PASS": "kept", "FAIL": "missed", "INCONCLUSIVE": "undecided"}[
            _decide(self.lag_only_distance, self.identified, self.radius)]


def check_flight_data(data: FlightData, design: LoadedDesign,
                      models: dict[int, LoopModel] | None = None) -> list[AxisCheck]:
    """Check every doublet of a flight against the design (see the module docstring).

    ``models`` gives, per axis index, what the stack adds to the design's loop (default:
    nothing but the actuator lag)."""
    t = np.asarray(data.t_s)
    e = np.asarray(data.euler_rad, dtype=float).reshape(-1, 3)
    if len(t) < 10 or not data.windows:
        return []
    e[:, 2] = np.unwrap(e[:, 2])
    st = np.asarray(data.sp_t_s)
    se = np.asarray(data.sp_euler_rad, dtype=float).reshape(-1, 3)
    b = design.airframe.b()
    radius = float(design.doc["radius"])
    out = []
    for axis, start, end in data.windows:
        ident = fit_axis(t, e[:, axis], st, se[:, axis], start, end)
        model = (models or {}).get(axis, LoopModel())
        args = (st, se[:, axis], float(design.k[axis, 2 * axis]),
                float(design.k[axis, 2 * axis + 1]), float(b[axis]),
                design.airframe.actuator_tau_s, start, end)
        pred, raw = predicted_response(*args, model=model)
        lag_only = pred if model == LoopModel() else predicted_response(*args)[0]
        dist = abs(dominant(ident.poles) - dominant(pred.poles))
        verdict = _decide(dist, ident, radius)
        out.append(AxisCheck(AXES[axis], ident, pred, raw, float(dist), verdict, model,
                             lag_only, radius))
    return out


def _decide(distance: float, ident: AxisFit, radius: float) -> str:
    if ident.nrmse > MAX_NRMSE:
        return "INCONCLUSIVE"
    if distance > radius + 2 * ident.pole_sigma:
        return "FAIL"
    return "PASS" if ident.pole_sigma <= radius else "INCONCLUSIVE"


def overall(checks: list[AxisCheck]) -> str:
    """FAIL if any axis fails, PASS if one passes and none fails, else INCONCLUSIVE."""
    kinds = {c.verdict for c in checks}
    if "FAIL" in kinds:
        return "FAIL"
    return "PASS" if "PASS" in kinds else "INCONCLUSIVE"
