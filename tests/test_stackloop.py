"""The stack loop model (:mod:`mavquad.stackloop`, #27): each element against a reference
computed another way, the whole against the design's own sampled loop, and PX4's stock loop
against the poles identified from a real PX4 SIH flight."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm

from mavquad.design import design_from_dict
from mavquad.errors import DesignInputError
from mavquad.plant import FlownPlant, closed_loop_poles
from mavquad.stackloop import (
    AxisLoop,
    butterworth_biquad,
    loop_matrix,
    loop_poles,
    lowpass_alpha,
)

DESIGN = Path(__file__).resolve().parents[1] / "logs" / "design-px4.json"


def _axis_gains(axis: int) -> tuple[float, float]:
    d = design_from_dict(json.loads(DESIGN.read_text()))
    b = d.airframe.b()
    return float(b[axis] * d.k[axis, 2 * axis]), float(b[axis] * d.k[axis, 2 * axis + 1])


def test_with_every_element_off_it_is_the_designs_sampled_loop() -> None:
    """The design's exact sampled loop (mavquad.plant, 250 Hz, 20 ms lag, no delay) has, on
    each axis, the three poles of the stack loop with nothing added: to 1e-9."""
    d = design_from_dict(json.loads(DESIGN.read_text()))
    want = closed_loop_poles(d.k, d.airframe.b(), FlownPlant(0.02, 250.0, 0))[0]
    got = np.concatenate([loop_poles(AxisLoop(250.0), *_axis_gains(i), 0.02)
                          for i in range(3)])
    assert got.size == want.size == 9
    for p in want:
        assert np.min(np.abs(got - p)) < 1e-9


def test_the_biquad_is_scipys_butterworth_and_the_alpha_the_stacks() -> None:
    """The gyro biquad: scipy's bilinear Butterworth with the cutoff prewarped (its ``fs``
    form); the first-order alpha: T / (T + RC)."""
    for fc, fs in ((40.0, 250.0), (20.0, 400.0), (80.0, 1000.0)):
        (b0, b1, b2), (a1, a2) = butterworth_biquad(fc, fs)
        b, a = signal.butter(2, fc, fs=fs)
        np.testing.assert_allclose([b0, b1, b2], b, rtol=1e-12)
        np.testing.assert_allclose([1.0, a1, a2], a, rtol=1e-12, atol=1e-15)
    assert lowpass_alpha(2.0, 250.0) == pytest.approx(0.004 / (0.004 + 1 / (4 * math.pi)))
    assert lowpass_alpha(0.0, 250.0) == 1.0


def _simulate(loop: AxisLoop, g_a: float, g_r: float, tau: float, steps: int) -> np.ndarray:
    """The loop stepped by hand, element by element, in the stack's order (the body by the
    matrix exponential), from theta = 0.1: theta per step."""
    t = loop.period_s
    (b0, b1, b2), (a1, a2) = butterworth_biquad(loop.gyro_lp_hz, loop.rate_hz) \
        if loop.gyro_lp_hz else ((1.0, 0.0, 0.0), (0.0, 0.0))
    x = np.array([0.1, 0.0, 0.0])  # theta, omega, a
    big = np.zeros((4, 4))
    big[0, 1], big[1, 2], big[2, 2], big[2, 3] = 1.0, 1.0, -1 / tau, 1 / tau
    e_big = expm(big * t)
    om_hist, f_hist = [0.0, 0.0], [0.0, 0.0]
    th_hist = [0.1] * (loop.angle_delay_steps + 1)
    wtf = ef = xi = cf = 0.0
    out = []
    for _ in range(steps):
        out.append(x[0])
        om = x[1]
        of = b0 * om + b1 * om_hist[0] + b2 * om_hist[1] - a1 * f_hist[0] - a2 * f_hist[1]
        om_hist, f_hist = [om, om_hist[0]], [of, f_hist[0]]
        th_hist = [x[0], *th_hist[:-1]]
        w_t = -(g_a / g_r) * th_hist[loop.angle_delay_steps]
        wtf += lowpass_alpha(loop.target_lp_hz, loop.rate_hz) * (w_t - wtf)
        e = wtf - of
        ef += lowpass_alpha(loop.error_lp_hz, loop.rate_hz) * (e - ef)
        if loop.integrate_first:
            xi += t * ef
            c = g_r * (ef + loop.i_over_p_1_s * xi)
        else:
            c = g_r * (ef + loop.i_over_p_1_s * xi)
            xi += t * ef
        cf += lowpass_alpha(loop.output_lp_hz, loop.rate_hz) * (c - cf)
        if loop.motor == "zoh":
            x = (e_big @ np.r_[x, cf])[:3]
        else:
            a = x[2] + t / tau * (cf - x[2])  # SIH: the motors first, then the body
            x = np.array([x[0] + t * x[1], x[1] + t * a, a])  # attitude from the old rate
    return np.array(out)


@pytest.mark.parametrize("loop", [
    AxisLoop(250.0, gyro_lp_hz=40.0, angle_delay_steps=1, motor="euler"),
    AxisLoop(400.0, gyro_lp_hz=20.0, target_lp_hz=20.0, error_lp_hz=2.5, i_over_p_1_s=0.7,
             integrate_first=True, angle_delay_steps=1),
    AxisLoop(250.0, output_lp_hz=2.0, i_over_p_1_s=3.0, angle_delay_steps=2),
], ids=["px4-like", "ardupilot-like", "yaw-filter"])
def test_the_matrix_is_the_loop_stepped_by_hand(loop: AxisLoop) -> None:
    """F's recursion from theta = 0.1 against the elements stepped one by one: 400 steps."""
    g_a, g_r = _axis_gains(1)
    f = loop_matrix(loop, g_a, g_r, 0.02)
    x = np.zeros(f.shape[0])
    x[0] = 0.1
    # the delay line starts at rest at theta0, as the hand loop's history does
    for j in range(loop.angle_delay_steps):
        x[3 + (2 if loop.gyro_lp_hz else 0) + j] = 0.1
    got = []
    for _ in range(400):
        got.append(x[0])
        x = f @ x
    np.testing.assert_allclose(got, _simulate(loop, g_a, g_r, 0.02, 400), rtol=1e-9,
                               atol=1e-12)


def test_px4s_stock_loop_explains_the_poles_identified_on_px4_sih() -> None:
    """docs/stacks.md ("Each stack's loop as it runs"): flown with logs/design-px4.json, PX4
    v1.17.0 SIH gave pitch -2.95 (sigma 0.009), yaw -2.02 +- 2.00i (0.007) and roll -9.44
    (0.28) where the design's loop says -3, -2 +- 2i and -11.42. PX4's loop as it runs (the
    40 Hz gyro biquad at SIH's 250 Hz, SIH's step with SIH_T_TAU 0.02) puts pitch within
    0.01, yaw within 0.01 and roll within 1 sigma of what flew. The rate loop on the
    previous step's attitude (one step of delay, which the lockstep order might suggest)
    fits worse: pitch -3.007, roll -11.7; the design's loop is 0.05 off on pitch."""
    loop = AxisLoop(250.0, gyro_lp_hz=40.0, motor="euler")
    pitch = loop_poles(loop, *_axis_gains(1), 0.02)[-1]
    yaw = loop_poles(loop, *_axis_gains(2), 0.02)[-1]
    roll = loop_poles(loop, *_axis_gains(0), 0.02)[-1]
    assert abs(pitch - (-2.95)) < 0.01
    assert abs(yaw - (-2.02 + 2.00j)) < 0.01
    assert abs(roll - (-9.44)) < 0.28
    delayed = AxisLoop(250.0, gyro_lp_hz=40.0, angle_delay_steps=1, motor="euler")
    assert abs(loop_poles(delayed, *_axis_gains(1), 0.02)[-1] - (-2.95)) > 0.05
    design_pitch = loop_poles(AxisLoop(250.0), *_axis_gains(1), 0.02)[-1]
    assert abs(design_pitch - (-3.0)) < 1e-6
    assert abs(design_pitch - (-2.95)) > 0.04


def test_bad_loops_are_refused_in_one_line() -> None:
    with pytest.raises(DesignInputError, match="loop rate must be positive, got 0"):
        AxisLoop(0.0)
    with pytest.raises(DesignInputError, match=r"gyro low-pass 130 Hz must lie below the "
                       r"loop's Nyquist rate 125 Hz"):
        AxisLoop(250.0, gyro_lp_hz=130.0)
    with pytest.raises(DesignInputError, match="angle_delay_steps must be a whole number"):
        AxisLoop(250.0, angle_delay_steps=-1)
    with pytest.raises(DesignInputError, match="motor must be 'zoh' or 'euler'"):
        AxisLoop(250.0, motor="rk4")  # type: ignore[arg-type]
    with pytest.raises(DesignInputError, match="actuator lag must be positive"):
        loop_matrix(AxisLoop(250.0), 25.0, 11.0, 0.0)
