"""The pole check of a real stack's attitude loop: the cascade fit against the design.

Per axis (:mod:`.cascadefit`): the identified poles are those of the fitted cascade; the
predicted poles are the same cascade with the design's gains (``g_angle = b k_angle``,
``g_rate = b k_rate``), the airframe's lag plus half the design's control period (the
flown plant's equivalent lag) and what the stack adds (:class:`~.stepid.LoopModel`, e.g.
ArduPilot's rate integral). :func:`mavquad.verdict.decide` then rules at 3 sigma: the
predicted poles the design retains on this axis, and any slow pole the stack adds (right of
gamma, e.g. the integral's), must be matched within the retention radius; every other
identified pole is a residue that must lie left of gamma. A second decision against the
design's loop without the stack's additions says whether the design's own retained poles are kept
(the promise; a slow pole only the stack's loop has is matched to its prediction there).

The flight FAILs when any axis FAILs, PASSes when every axis PASSes, and is INCONCLUSIVE
otherwise (each undecided pole named with the sigma that would decide it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mavquad.design import LoadedDesign
from mavquad.verdict import Verdict, decide

from .cascadefit import CascadeFit, cascade_poles, fit_cascade
from .stepid import AXES, LoopModel

__all__ = ["CascadeAxis", "check_axes", "overall", "design_loop"]


@dataclass(frozen=True)
class CascadeAxis:
    """One axis: the fit, the predictions, and the decisions."""

    axis: str
    fit: CascadeFit | None
    predicted: NDArray[np.complex128]
    lag_only: NDArray[np.complex128]
    verdict: Verdict
    promise: Verdict
    model: LoopModel
    window_s: tuple[float, float]
    error: str = ""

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
            "stack_model": {"gyro_lp_hz": self.model.gyro_lp_hz,
                            "target_lp_hz": self.model.target_lp_hz,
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


def design_loop(design: LoadedDesign, axis: int) -> tuple[float, float, float]:
    """``(g_angle 1/s^2, g_rate 1/s, lag s)`` of the design on one axis: its K through the
    airframe's ``b``, and the flown plant's equivalent lag (actuator lag plus half the
    control period) when the design states it, else the airframe's actuator lag."""
    b = design.airframe.b()
    g_a = float(b[axis] * design.k[axis, 2 * axis])
    g_r = float(b[axis] * design.k[axis, 2 * axis + 1])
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
               fit_lag: bool = False, flown_models: dict[int, LoopModel] | None = None
               ) -> list[CascadeAxis]:
    """Fit and decide every window ``(axis, start s, end s)`` of a flight or log.

    Angles (rad; yaw unwrapped here), body rates (rad/s) and the setpoint (rad) at their
    own times (s, one clock). ``models``: what the stack adds, as the design's parameters
    configure it (the prediction); ``flown_models``: as the parameters actually flown
    configure it (the fit's structure; default ``models``), e.g. a mistuned rate P changes
    ArduPilot's I / P."""
    e = np.asarray(euler_rad, dtype=float).reshape(-1, 3).copy()
    e[:, 2] = np.unwrap(e[:, 2])
    se = np.asarray(sp_euler_rad, dtype=float).reshape(-1, 3).copy()
    se[:, 2] = np.unwrap(se[:, 2])
    w = np.asarray(rate_rad_s, dtype=float).reshape(-1, 3)
    radius = float(design.doc["radius"])
    gamma = float(design.doc.get("gamma", -np.inf))
    out = []
    for axis, start, end in windows:
        model = (models or {}).get(axis, LoopModel())
        flown = (flown_models or models or {}).get(axis, LoopModel())
        g_a, g_r, tau = design_loop(design, axis)
        predicted = cascade_poles(g_a, g_r, tau, model)
        lag_only = cascade_poles(g_a, g_r, tau, LoopModel())
        retained = _retained(design, axis)
        fit, err = None, ""
        try:
            fit = fit_cascade(np.asarray(t_s, dtype=float), e[:, axis], w[:, axis],
                              np.asarray(sp_t_s, dtype=float), se[:, axis], start, end,
                              model=flown, guess=(g_a, g_r, tau), fit_lag=fit_lag)
        except (ValueError, np.linalg.LinAlgError) as exc:
            err = f"{AXES[axis]}: no fit ({exc})"
        if fit is None or not np.all(np.isfinite(fit.sigma)):
            none = Verdict("INCONCLUSIVE", [], [err or f"{AXES[axis]}: the fit's covariance "
                                                "is singular (not excited)"])
            out.append(CascadeAxis(AXES[axis], fit, predicted, lag_only, none, none, model,
                                   (start, end), err))
            continue
        verdict = decide(_targets(predicted, retained, gamma), fit.poles, fit.sigma, radius,
                         gamma)
        # the promise: the design's own retained poles (its loop without what the stack
        # adds); a slow pole only the stack's loop has (the integral's) is matched to its
        # prediction, so that the promise is about the design's poles
        added = [complex(z) for z in predicted
                 if z.real > gamma and np.min(np.abs(lag_only - z)) > radius]
        promise = decide(_targets(lag_only, retained, gamma) + added, fit.poles, fit.sigma,
                         radius, gamma)
        out.append(CascadeAxis(AXES[axis], fit, predicted, lag_only, verdict, promise, model,
                               (start, end)))
    return out


def overall(axes: list[CascadeAxis]) -> str:
    """FAIL if any axis fails, PASS if every axis passes, else INCONCLUSIVE."""
    kinds = [a.verdict.verdict for a in axes]
    if "FAIL" in kinds:
        return "FAIL"
    return "PASS" if kinds and all(k == "PASS" for k in kinds) else "INCONCLUSIVE"
