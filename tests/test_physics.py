from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from mavquad.airframe import Airframe
from mavquad.model import linearise
from sitl_bridge.sim.physics import (
    BodyParams,
    euler_of,
    euler_rates,
    initial_state,
    make_stepper,
    quaternion_of,
)

AF = Airframe.paper()


@settings(max_examples=50, deadline=None)
@given(r=st.floats(-3.1, 3.1), p=st.floats(-1.5, 1.5), y=st.floats(-3.1, 3.1))
def test_euler_quaternion_round_trip(r: float, p: float, y: float) -> None:
    q = quaternion_of(r, p, y)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    back = euler_of(*q)
    np.testing.assert_allclose(back, (r, p, y), atol=1e-9)


def test_torque_free_rotation_conserves_momentum() -> None:
    bp = BodyParams(AF.ixx_kg_m2, AF.iyy_kg_m2, AF.izz_kg_m2, 0.0, AF.max_torque_nm, 0.0)
    step = make_stepper(bp)
    s = initial_state(0.1, 0.2, 0.3, 0.5, -0.3, 0.8)
    inertia = np.diag([bp.ixx, bp.iyy, bp.izz])

    def world_momentum(s: tuple[float, ...]) -> np.ndarray:
        qw, qx, qy, qz = s[:4]
        rot = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz),
                         2 * (qx * qz + qw * qy)],
                        [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz),
                         2 * (qy * qz - qw * qx)],
                        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx),
                         1 - 2 * (qx * qx + qy * qy)]])
        return rot @ inertia @ np.array(s[4:7])

    h0 = world_momentum(s)
    for _ in range(5000):
        s = step(s, (0.0, 0.0, 0.0), 0.001)
    np.testing.assert_allclose(world_momentum(s), h0, rtol=1e-8, atol=1e-14)


def test_small_motion_matches_the_linear_model() -> None:
    bp = BodyParams(AF.ixx_kg_m2, AF.iyy_kg_m2, AF.izz_kg_m2, 0.0, (1.0, 1.0, 1.0), 0.0)
    step = make_stepper(bp)
    torque = (2e-7, -1e-7, 5e-8)
    s = initial_state()
    for _ in range(100):
        s = step(s, torque, 0.001)
    a, b = linearise(AF)
    u = np.array(torque) / AF.arm_m  # torque = arm * u
    # exact for a double integrator: x = 0.5 * b * u * t^2 (angles), b * u * t (rates)
    t = 0.1
    want = (b @ u) * t
    roll, pitch, yaw = euler_of(*s[:4])
    # Euler's cross terms (I_j - I_k) w_j w_k are second order: 1e-5 relative here
    np.testing.assert_allclose([s[4], s[5], s[6]], want[[1, 3, 5]], rtol=1e-5)
    np.testing.assert_allclose([roll, pitch, yaw], 0.5 * want[[1, 3, 5]] * t, rtol=1e-4)
    # and the linearised model itself, integrated exactly (the matrix exponential of the
    # system augmented with the constant input): it must land where the physics did
    aug = np.zeros((7, 7))
    aug[:6, :6] = a
    aug[:6, 6] = b @ u
    x = expm(aug * t)[:6, 6]
    np.testing.assert_allclose(x[[1, 3, 5]], [s[4], s[5], s[6]], rtol=1e-5)
    np.testing.assert_allclose(x[[0, 2, 4]], [roll, pitch, yaw], rtol=1e-4)


def test_saturation_and_actuator_lag() -> None:
    bp = BodyParams.of(AF)
    step = make_stepper(bp)
    s = initial_state()
    s = step(s, (10.0, -10.0, 10.0), 0.001)
    # after one 1 ms step of a 20 ms lag towards the saturated command
    frac = 1 - math.exp(-0.001 / AF.actuator_tau_s)
    assert s[7] == pytest.approx(AF.max_torque_roll_nm * frac, rel=1e-3)
    assert s[8] == pytest.approx(-AF.max_torque_pitch_nm * frac, rel=1e-3)
    assert s[9] == pytest.approx(AF.max_torque_yaw_nm * frac, rel=1e-3)


def test_rotor_gyro_coupling_sign() -> None:
    bp = BodyParams(AF.ixx_kg_m2, AF.iyy_kg_m2, AF.izz_kg_m2, 1e-5, (1.0, 1.0, 1.0), 0.0)
    step = make_stepper(bp)
    s = step(initial_state(p=1.0), (0.0, 0.0, 0.0), 1e-4)
    assert s[5] > 0  # pitch rate grows with +Jr Omega p / Iyy
    s = step(initial_state(q=1.0), (0.0, 0.0, 0.0), 1e-4)
    assert s[4] < 0  # roll rate with -Jr Omega q / Ixx


def test_euler_rates_level() -> None:
    assert euler_rates(0.0, 0.0, 0.1, 0.2, 0.3) == pytest.approx((0.1, 0.2, 0.3))


def _rk4_reference(bp: BodyParams, s: tuple[float, ...], cmd: tuple[float, float, float],
                   dt: float) -> tuple[float, ...]:
    """A plain RK4 step: a derivative function called at four points, the textbook
    combination, the quaternion renormalized (the same expressions, so the same bits)."""
    lag = bp.tau_s > 0
    k = 1.0 / bp.tau_s if lag else 0.0
    c = [max(-t, min(t, v)) for t, v in zip(bp.tmax, cmd, strict=True)]
    a_p, a_q, a_r = bp.izz - bp.iyy, bp.ixx - bp.izz, bp.iyy - bp.ixx

    def f(x: list[float]) -> list[float]:
        qw, qx, qy, qz, p, q, r, tx, ty, tz = x
        return [0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
                0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
                (tx - a_p * q * r - q * bp.h_rotor) / bp.ixx,
                (ty - a_q * p * r + p * bp.h_rotor) / bp.iyy, (tz - a_r * p * q) / bp.izz,
                (c[0] - tx) * k, (c[1] - ty) * k, (c[2] - tz) * k]

    x0 = list(s) if lag else [*s[:7], *c]
    k1 = f(x0)
    k2 = f([v + 0.5 * dt * d for v, d in zip(x0, k1, strict=True)])
    k3 = f([v + 0.5 * dt * d for v, d in zip(x0, k2, strict=True)])
    k4 = f([v + dt * d for v, d in zip(x0, k3, strict=True)])
    w = dt / 6.0
    x1 = [v + w * (a + 2.0 * (b + cc) + d) for v, a, b, cc, d in zip(x0, k1, k2, k3, k4,
                                                                     strict=True)]
    m = 1.0 / math.sqrt(sum(v * v for v in x1[:4]))
    return (x1[0] * m, x1[1] * m, x1[2] * m, x1[3] * m, *x1[4:7],
            *(x1[7:] if lag else c))


_any = st.floats(-4.0, 4.0)


@settings(max_examples=200, deadline=None)
@given(att=st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)),
       rates=st.tuples(_any, _any, _any), torque=st.tuples(_any, _any, _any),
       cmd=st.tuples(_any, _any, _any), n=st.integers(1, 6), lag=st.booleans(),
       dt=st.sampled_from([0.001, 0.0005, 0.004]))
def test_the_stepper_is_plain_rk4_and_n_steps_are_n_calls(
        att: tuple[float, float, float], rates: tuple[float, float, float],
        torque: tuple[float, float, float], cmd: tuple[float, float, float], n: int,
        lag: bool, dt: float) -> None:
    """Bit for bit: the written-out stages are the textbook RK4, and ``n`` steps in one call
    (the vehicle's control period) are ``n`` single steps."""
    bp = BodyParams.of(AF) if lag else BodyParams(AF.ixx_kg_m2, AF.iyy_kg_m2, AF.izz_kg_m2,
                                                  1e-4, AF.max_torque_nm, 0.0)
    step = make_stepper(bp)
    s = (*quaternion_of(*att), *rates, *(torque if lag else (0.0, 0.0, 0.0)))
    ref = s
    for _ in range(n):
        ref = _rk4_reference(bp, ref, cmd, dt)
    assert step(s, cmd, dt, n) == ref
    one = s
    for _ in range(n):
        one = step(one, cmd, dt)
    assert one == ref
