from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from mavquad.airframe import Airframe
from mavquad.model import linearise
from sitl_bridge.physics import (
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
