"""The real-stack identification (:mod:`sitl_bridge.check.cascadefit`) on responses with
known truth: a cascade like ArduPilot's (rate integral, 20 Hz gyro and target filters)
simulated exactly between setpoint steps at arbitrary times, sampled at 200 Hz with white
measurement noise. No binaries needed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sitl_bridge.check.cascadecheck import check_axes, overall
from sitl_bridge.check.cascadefit import cascade_matrices, cascade_poles, fit_cascade
from sitl_bridge.check.stepid import LoopModel

#: The paper design's pitch loop (g_angle 1/s^2, g_rate 1/s) with the 22 ms equivalent lag.
G_A, G_R, TAU = 25.6188, 11.3427, 0.022
MODEL = LoopModel(gyro_lp_hz=20.0, target_lp_hz=20.0, i_over_p_1_s=0.7)
NOISE = (2e-4, 2e-3)  # rad, rad/s


def _flight(g_a: float, g_r: float, seed: int, model: LoopModel = MODEL
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Doublets of +-0.3 rad, steps at irregular times (setpoint sent at ~50 Hz with jitter),
    a constant disturbance; returns t, angle, rate, setpoint times and values."""
    rng = np.random.default_rng(seed)
    sp_t = np.cumsum(rng.uniform(0.012, 0.03, 1400))
    sp_t = sp_t[sp_t < 32.0]
    sp = np.zeros_like(sp_t)
    for k, v in enumerate([0.3, -0.3, 0.0] * 4):
        sp[sp_t >= 2.0 + 2.5 * k] = v
    a_m, b_v, e_v = cascade_matrices(g_a, g_r, TAU, model)
    dist = 0.4  # rad/s^2
    x = np.linalg.solve(a_m, -e_v * dist)  # at rest under the disturbance
    # exact on a 0.5 ms grid (the setpoint's times rounded to it: steps between samples)
    h = 0.0005
    d = signal.StateSpace(a_m, np.column_stack([b_v, e_v]), np.eye(a_m.shape[0]),
                          np.zeros((a_m.shape[0], 2))).to_discrete(h)
    fine = np.arange(0.0, 32.0, h)
    idx = np.clip(np.searchsorted(np.round(sp_t / h) * h, fine + h / 2, side="right") - 1,
                  0, sp.size - 1)
    r = np.where(fine + h / 2 >= np.round(sp_t[0] / h) * h, sp[idx], 0.0)
    u = d.B[:, 0][None, :] * r[:, None] + d.B[:, 1][None, :] * dist
    xs = np.empty((fine.size, 2))
    for k in range(fine.size):
        xs[k] = x[:2]
        x = d.A @ x + u[k]
    t_out, y = fine[::10], xs[::10]
    y = y + rng.normal(0.0, NOISE, y.shape)
    return t_out, y[:, 0], y[:, 1], sp_t, sp


def test_poles_within_their_sigma_on_known_truth() -> None:
    truth = cascade_poles(G_A, G_R, TAU, MODEL)
    # the dominant pole and the next pair (the integral's pole, nearly cancelled by its zero,
    # is placed to 1e-5 with a sigma below that: it is left out)
    slow = truth[np.argsort(-truth.real)][1:3]
    z = []
    for seed in range(6):
        t, ang, rate, st, sv = _flight(G_A, G_R, seed)
        fit = fit_cascade(t, ang, rate, st, sv, 2.0, 32.0, model=MODEL,
                          guess=(G_A * 1.2, G_R * 0.85, TAU), fit_lag=False)
        for p in slow:
            j = int(np.argmin(np.abs(fit.poles - p)))
            z.append(abs(fit.poles[j] - p) / fit.sigma[j])
        assert fit.g_angle_1_s2 == pytest.approx(G_A, rel=0.02)
        assert fit.g_rate_1_s == pytest.approx(G_R, rel=0.02)
    z_arr = np.array(z)
    # a 2-D Gaussian error leaves the 3-sigma disc with probability 1.1 %: allow 1 of 12
    assert np.sum(z_arr > 3.0) <= 1, np.round(z_arr, 2)
    assert np.median(z_arr) < 2.0  # and sigma is not wildly inflated either
    assert np.median(z_arr) > 0.2


class _Design:
    """The parts of a LoadedDesign the check reads: one axis (pitch) retaining -3."""

    def __init__(self) -> None:
        from mavquad.airframe import Airframe

        self.airframe = Airframe.paper()
        b = self.airframe.b()
        self.k = np.zeros((3, 6))
        for i in range(3):
            self.k[i, 2 * i], self.k[i, 2 * i + 1] = G_A / b[i], G_R / b[i]
        self.doc = {"radius": 0.1, "gamma": -3.0, "plant": {"equivalent_lag_s": TAU},
                    "axes": [{"axis": "pitch", "retained": [[-3.0, 0.0]]}]}


def _check(design: _Design, flown: LoopModel, scale: float, k_scale: float,
           model: LoopModel | None = None) -> list:  # type: ignore[type-arg]
    """Fly ``flown`` with both loop gains times ``scale`` (seed 3); check it, the flown
    parameters saying the gains are the design's times ``k_scale``."""
    t, ang, rate, st, sv = _flight(G_A * scale, G_R * scale, 3, flown)
    e = np.column_stack([np.zeros_like(ang), ang, np.zeros_like(ang)])
    w = np.column_stack([np.zeros_like(rate), rate, np.zeros_like(rate)])
    spe = np.column_stack([np.zeros_like(sv), sv, np.zeros_like(sv)])
    return check_axes(t, e, w, st, spe, [(1, 2.0, 32.0)], design,  # type: ignore[arg-type]
                      {1: model or flown}, flown_models={1: flown},
                      flown_k=design.k * k_scale)


def test_the_design_flown_passes() -> None:
    """Its own loop (pitch -2.999 with the 22 ms lag, residues -13.3 and -29.1): the model
    explains it, the retained -3 is kept, every other pole lies left of gamma."""
    axes = _check(_Design(), LoopModel(), 1.0, 1.0)
    assert overall(axes) == "PASS", axes[0].verdict.reasons
    doc = axes[0].as_dict()
    assert (doc["axis"], doc["model_validity"], doc["promise"]) == ("pitch", "explained",
                                                                     "kept")
    assert len(doc["identified_poles"]) == 3


def test_halved_rate_p_fails() -> None:
    """Both loop gains halved, as the flown parameters say: the model explains the flight
    (-3.09 +- 2.29i, as predicted), and the promise is missed."""
    axes = _check(_Design(), LoopModel(), 0.5, 0.5)
    assert overall(axes) == "FAIL", axes[0].verdict.reasons
    doc = axes[0].as_dict()
    assert (doc["model_validity"], doc["promise"]) == ("explained", "missed")


def test_a_rate_integral_the_design_does_not_allow_fails() -> None:
    """ArduPilot-like: the stack adds a rate integral (I / P 0.7 1/s) and 20 Hz gyro and
    target filters; the model with them explains the flight, and the integral's slow pole
    lies right of gamma: the promise is missed (before #27 this PASSed, judged against the
    loop's own prediction)."""
    axes = _check(_Design(), MODEL, 1.0, 1.0, model=LoopModel())
    assert overall(axes) == "FAIL", axes[0].verdict.reasons
    doc = axes[0].as_dict()
    assert (doc["model_validity"], doc["promise"]) == ("explained", "missed")
    assert len(doc["identified_poles"]) == 7  # 3 of the body and lag, xi, 1 + 2 filters
    assert any("right of gamma -3" in r for r in axes[0].promise.reasons)


def test_a_flight_the_model_does_not_explain_is_inconclusive() -> None:
    """Flown with both gains halved while its parameters say the design's: the promise is
    missed, but the loop did not fly as its parameters predict, so nothing is concluded."""
    axes = _check(_Design(), LoopModel(), 0.5, 1.0)
    assert overall(axes) == "INCONCLUSIVE", axes[0].verdict.reasons
    doc = axes[0].as_dict()
    assert (doc["model_validity"], doc["promise"]) == ("not explained", "missed")
    assert "the model does not explain this flight" in axes[0].verdict.reasons[0]


def test_excited_windows_finds_each_axis_doublets() -> None:
    from sitl_bridge.logs.setpointcheck import excited_windows

    t = np.arange(0.0, 100.0, 0.02)
    sp = np.zeros((t.size, 3))
    for axis, t0 in enumerate((10.0, 40.0, 70.0)):
        for k, v in enumerate([0.3, -0.3, 0.0] * 2):
            sp[(t >= t0 + 2.5 * k) & (t < t0 + 2.5 * (k + 1)), axis] = v
    got = excited_windows(t, sp, [(5.0, 95.0)])
    assert [g[0] for g in got] == [0, 1, 2]
    for (axis, a, b), t0 in zip(got, (10.0, 40.0, 70.0), strict=True):
        assert a == pytest.approx(t0 - 1.0, abs=0.05), axis
        assert b == pytest.approx(t0 + 12.5 + 3.0, abs=0.05), axis
    assert excited_windows(t, np.zeros((t.size, 3)), [(5.0, 95.0)]) == []
