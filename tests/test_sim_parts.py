"""Parts of the simulated vehicle against plain versions of themselves: the body's control
period stepped in one call, and an ATTITUDE's six noise samples drawn at once."""

from __future__ import annotations

import random

from mavquad.airframe import Airframe
from sitl_bridge.params.definitions import store_for
from sitl_bridge.sim.body import Body
from sitl_bridge.sim.config import Stats, VehicleConfig
from sitl_bridge.sim.telemetry import _Noise


def _body() -> Body:
    body = Body(VehicleConfig(Airframe.paper(), lockstep=True), store_for("px4", False),
                Stats(), lambda _text, _severity: None)
    body.arm(True)
    body.reset_state(0.3, -0.2, 0.1)
    return body


def _advance_step_by_step(body: Body, duration_s: float) -> None:
    """What ``Body.advance`` does, one physics step per call."""
    dt = body._dt_s
    n = max(1, round(duration_s / dt))
    for _ in range(n):
        if body.t_s >= body._t_ctrl - 1e-12:
            body.control()
            body._t_ctrl = body.t_s + body.control_period_s
        body.state = body.stepper(body.state, body.torque_cmd_nm, dt)
        body.t_s += dt
    body.stats.steps += n


def test_a_control_period_in_one_call_is_its_steps_one_by_one() -> None:
    """Bit for bit, over periods of any length, control rates changed mid-flight, setpoints
    that stop (the failsafe's cascade takes over) and come back."""
    rng = random.Random(3)
    fast, plain = _body(), _body()
    failsafes = 0
    for i in range(4000):
        cmd = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1))
        fresh = not 1500 <= i < 1800  # 1.2 s without setpoints: past the 0.5 s watchdog
        duration = rng.choice((0.004, 0.004, 0.001, 0.002, 0.0035, 0.01))
        hz = rng.choice((100.0, 250.0, 400.0)) if rng.random() < 0.003 else None
        for body in (fast, plain):
            if hz is not None:
                i_hz = body.params.index["SIM_CTRL_HZ"]
                body.params.set("SIM_CTRL_HZ", hz, body.params.defs[i_hz].ptype)
            body.offboard_cmd = cmd
            if fresh:
                body.last_setpoint_s = body.t_s
        fast.advance(duration)
        _advance_step_by_step(plain, duration)
        assert (fast.state, fast.t_s, fast.torque_cmd_nm, fast.failsafe) == (
            plain.state, plain.t_s, plain.torque_cmd_nm, plain.failsafe), i
        failsafes += fast.failsafe
    assert fast.stats.steps == plain.stats.steps
    assert failsafes > 0  # the cascade's periods were compared too


def test_six_noise_samples_at_once_are_six_draws() -> None:
    at_once, one_by_one = _Noise((7, 0)), _Noise((7, 0))
    for i in range(3000):  # across block refills (4096 is not a multiple of 6)
        assert at_once.six() == tuple(one_by_one() for _ in range(6)), i
        if i % 11 == 0:
            assert at_once() == one_by_one()
