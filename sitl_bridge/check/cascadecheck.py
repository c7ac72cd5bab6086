"""The pole check of a real stack's attitude loop: the cascade fit against the design.

Per axis (:mod:`.cascadefit`) the identified poles are those of the fitted cascade. Two
questions are answered at 3 sigma by :func:`mavquad.verdict.decide`, and both reported:

* **model validity**: did the loop fly as its parameters predict? The prediction is the
  cascade with the gains the flown parameters give (``g = b k``), the airframe's lag plus
  half the design's control period (the flown plant's equivalent lag) and what the stack
  adds as its flown parameters configure it (:class:`~.stepid.LoopModel`, e.g. ArduPilot's
  rate integral). The predicted poles nearest the design's retained ones, and every
  predicted pole right of gamma, must be matched within the retention radius, every other
  identified pole must lie left of gamma.
* **the promise**: did the design's retained poles hold? Each retained pole the design
  document *claims* (its ``axes[].retained``, which loading checked its gains give) must be
  matched within the radius, and every other identified pole, a slow one the stack adds
  included, must lie left of gamma.

The axis verdict is the promise's, when the model explains the flight; INCONCLUSIVE ("the
model does not explain this flight") when it does not or cannot tell: a PASS is never read
off a model that does not describe what flew. The flight FAILs when any axis FAILs, PASSes
when every axis PASSes, and is INCONCLUSIVE otherwise (each undecided pole named with the
sigma that would decide it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavquad.design import LoadedDesign
from mavquad.stackloop import AxisLoop, loop_poles
from mavquad.verdict import Verdict, decide

from .cascadefit import CascadeFit, cascade_poles, fit_cascade
from .stepid import AXES, LoopModel

__all__ = ["CascadeAxis", "check_axes", "overall", "design_loop", "VALIDITY_WORDS"]

#: How the model-validity decision is reported.
VALIDITY_WORDS = {"PASS": "explained", "FAIL": "not explained", "INCONCLUSIVE": "undecided"}


@dataclass(frozen=True)
class CascadeAxis:
    """One axis: the fit, the predictions, and the decisions."""

    axis: str
    fit: CascadeFit | None
    #: poles of the loop the flown parameters give (the model validity's prediction)
    predicted: NDArray[np.complex128]
    #: poles of the design's gains on the design's loop, without what the stack adds
    lag_only: NDArray[np.complex128]
    #: the axis verdict: the promise's when the model explains the flight
    verdict: Verdict
    #: the design's claimed retained poles, and gamma, on what flew
    promise: Verdict
    #: what the stack adds, as the flown parameters configure it (the prediction's)
    model: LoopModel
    window_s: tuple[float, float]
    error: str = ""
    #: the identified poles against the flown parameters' prediction
    validity: Verdict | None = None
    #: the stack's loop as it runs that made the prediction (None: the lumped cascade)
    loop: AxisLoop | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        def c(p: NDArray[np.complex128]) -> list[list[float]]:
            return [[round(float(z.real), 5), round(float(z.imag), 5)] for z in p]

        doc: dict[str, Any] = {
            "axis": self.axis, "verdict": self.verdict.verdict,
            "reasons": self.verdict.reasons, "window_s": list(self.window_s),
            "predicted_poles": c(self.predicted), "design_loop_poles": c(self.lag_only),
            "promise": {"PASS": "kept", "FAIL": "missed", "INCONCLUSIVE": "undecided"}[
                self.promise.verdict],
            "promise_reasons": self.promise.reasons,
            "model_validity": VALIDITY_WORDS[
                (self.validity or self.promise).verdict],
            "model_validity_reasons": (self.validity or self.promise).reasons,
            "prediction_model": ("the lumped cascade (sitl_bridge.check.cascadefit)"
                                 if self.loop is None else
                                 f"the stack's loop as it runs (mavquad.stackloop): "
                                 f"{self.loop}"),
            "stack_model": {"gyro_lp_hz": self.model.gyro_lp_hz,
                            "target_lp_hz": self.model.target_lp_hz,
                            "output_lp_hz": self.model.output_lp_hz,
                            "drag_1_s": self.model.drag_1_s,
                            "i_over_p_1_s": round(self.model.i_over_p_1_s, 6)},
            "decisions": [d.to_json() for d in self.verdict.poles]}
        if self.fit is not None:
            f = self.fit
            # the slowest poles side by side (the keys the terminal summary prints)
            i = int(np.argmax([z.real + 1e-9 * z.imag for z in f.poles]))
            dom = complex(f.poles[i])
            pd = complex(self.predicted[np.argmax([z.real + 1e-9 * z.imag
                                                   for z in self.predicted])])
            ld = complex(self.lag_only[np.argmax([z.real + 1e-9 * z.imag
                                                  for z in self.lag_only])])
            doc.update({"identified_dominant": [round(dom.real, 5), round(dom.imag, 5)],
                        "predicted_dominant": [round(pd.real, 5), round(pd.imag, 5)],
                        "distance": round(abs(dom - pd), 5),
                        "sigma": round(float(f.sigma[i]), 5),
                        "lag_only_distance": round(abs(dom - ld), 5)})
            doc.update({"identified_poles": c(f.poles),
                        "identified_sigma": [round(float(s), 5) for s in f.sigma],
                        "g_angle_1_s2": round(f.g_angle_1_s2, 5),
                        "g_rate_1_s": round(f.g_rate_1_s, 5), "tau_s": round(f.tau_s, 6),
                        "setpoint_delay_s": round(f.delay_s, 5),
                        "noise": [float(v) for v in f.noise], "nrmse": round(f.nrmse, 5),
                        "inflation": round(f.inflation, 3), "samples": f.samples,
                        "dt_s": f.dt_s})
        else:  # nothing identified: the printed summary shows NaN, the reasons say why
            nan = float("nan")
            doc.update({"identified_dominant": [nan, nan], "predicted_dominant": [nan, nan],
                        "distance": nan, "sigma": nan, "lag_only_distance": nan})
        if self.error:
            doc["error"] = self.error
        return doc


def design_loop(design: LoadedDesign, axis: int, k: NDArray[np.float64] | None = None
                ) -> tuple[float, float, float]:
    """``(g_angle 1/s^2, g_rate 1/s, lag s)`` of the design on one axis: its K (or ``k``, the
    K a set of flown parameters gives) through the airframe's ``b``, and the flown plant's
    equivalent lag (actuator lag plus half the control period) when the design states it,
    else the airframe's actuator lag."""
    b = design.airframe.b()
    km = design.k if k is None else np.asarray(k, dtype=float)
    g_a = float(b[axis] * km[axis, 2 * axis])
    g_r = float(b[axis] * km[axis, 2 * axis + 1])
    plant = design.doc.get("plant") or {}
    tau = float(plant.get("equivalent_lag_s") or design.airframe.actuator_tau_s)
    return g_a, g_r, tau


def _retained(design: LoadedDesign, axis: int) -> list[complex]:
    for entry in design.doc.get("axes", []):
        if entry.get("axis") == AXES[axis]:
            return [complex(*p) for p in entry.get("retained", [])]
    return []


def _targets(predicted: NDArray[np.complex128], retained: list[complex], gamma: float
             ) -> list[complex]:
    """The predicted poles that must be matched: nearest to each retained one, and every
    other one right of gamma (a slow pole the stack adds)."""
    out: list[complex] = []
    free = np.ones(predicted.size, dtype=bool)
    for p in retained:
        j = int(np.argmin(np.where(free, np.abs(predicted - p), np.inf)))
        free[j] = False
        out.append(complex(predicted[j]))
    out += [complex(z) for z, f in zip(predicted, free, strict=True) if f and z.real > gamma]
    return out


def check_axes(t_s: NDArray[np.float64], euler_rad: NDArray[np.float64],
               rate_rad_s: NDArray[np.float64], sp_t_s: NDArray[np.float64],
               sp_euler_rad: NDArray[np.float64], windows: list[tuple[int, float, float]],
               design: LoadedDesign, models: dict[int, LoopModel] | None = None,
               fit_lag: bool = False, flown_models: dict[int, LoopModel] | None = None,
               flown_k: NDArray[np.float64] | None = None,
               stack_loops: Mapping[int, tuple[AxisLoop, float]] | None = None
               ) -> list[CascadeAxis]:
    """Fit and decide every window ``(axis, start s, end s)`` of a flight or log.

    Angles (rad; yaw unwrapped here), body rates (rad/s) and the setpoint (rad) at their
    own times (s, one clock). ``flown_models``: what the stack adds, as the parameters
    actually flown configure it (the fit's structure and the model validity's prediction),
    e.g. a mistuned rate P changes ArduPilot's I / P; ``models``: the same as the design's
    parameters configure it, used where ``flown_models`` is not given; ``flown_k``: the K
    (3x6) the flown parameters give (default the design's); ``stack_loops``: per axis the
    stack's loop as it runs and its actuator lag (:mod:`mavquad.stackloop`), which then
    makes the model validity's prediction in place of the lumped cascade."""
    e = np.asarray(euler_rad, dtype=float).reshape(-1, 3).copy()
    e[:, 2] = np.unwrap(e[:, 2])
    se = np.asarray(sp_euler_rad, dtype=float).reshape(-1, 3).copy()
    se[:, 2] = np.unwrap(se[:, 2])
    w = np.asarray(rate_rad_s, dtype=float).reshape(-1, 3)
    radius = float(design.doc["radius"])
    gamma = float(design.doc.get("gamma", -np.inf))
    out = []
    for axis, start, end in windows:
        flown = (flown_models or models or {}).get(axis, LoopModel())
        g_a, g_r, tau = design_loop(design, axis)
        fg_a, fg_r, _ = design_loop(design, axis, flown_k)
        loop: AxisLoop | None = None
        if stack_loops is not None and axis in stack_loops:
            loop, lag_s = stack_loops[axis]
            predicted = loop_poles(loop, fg_a, fg_r, lag_s)
        else:
            predicted = cascade_poles(fg_a, fg_r, tau, flown)
        lag_only = cascade_poles(g_a, g_r, tau, LoopModel())
        retained = _retained(design, axis)
        fit, err = None, ""
        try:
            fit = fit_cascade(np.asarray(t_s, dtype=float), e[:, axis], w[:, axis],
                              np.asarray(sp_t_s, dtype=float), se[:, axis], start, end,
                              model=flown, guess=(fg_a, fg_r, tau), fit_lag=fit_lag)
        except (ValueError, np.linalg.LinAlgError) as exc:
            err = f"{AXES[axis]}: no fit ({exc})"
        if fit is None or not np.all(np.isfinite(fit.sigma)):
            none = Verdict("INCONCLUSIVE", [], [err or f"{AXES[axis]}: the fit's covariance "
                                                "is singular (not excited)"])
            out.append(CascadeAxis(AXES[axis], fit, predicted, lag_only, none, none, flown,
                                   (start, end), err, none, loop))
            continue
        validity = decide(_targets(predicted, retained, gamma), fit.poles, fit.sigma, radius,
                          gamma)
        promise = decide(retained, fit.poles, fit.sigma, radius, gamma)
        if validity.verdict == "PASS":
            verdict = promise
        else:
            why = ("the model does not explain this flight" if validity.verdict == "FAIL"
                   else "the fit cannot tell whether the model explains this flight")
            verdict = Verdict("INCONCLUSIVE", promise.poles,
                              [f"{AXES[axis]}: {why} (the loop its parameters predict: "
                               f"{VALIDITY_WORDS[validity.verdict]}), so its poles say "
                               "nothing of the design's promise"] + validity.reasons,
                              promise.z)
        out.append(CascadeAxis(AXES[axis], fit, predicted, lag_only, verdict, promise, flown,
                               (start, end), "", validity, loop))
    return out


def overall(axes: list[CascadeAxis]) -> str:
    """FAIL if any axis fails, PASS if every axis passes, else INCONCLUSIVE."""
    kinds = [a.verdict.verdict for a in axes]
    if "FAIL" in kinds:
        return "FAIL"
    return "PASS" if kinds and all(k == "PASS" for k in kinds) else "INCONCLUSIVE"
