"""A PX4 ULog with known closed-loop poles, written by pyulog's own writer.

The template is the real PX4 SITL ULog in tests/data (its formats, parameters and info);
its armed, land-detector, attitude, rate, setpoint and torque-setpoint topics are replaced
by a flight simulated here: the vehicle lifts off with an attitude offset and responds
freely under ``u = -K x`` with the attitude setpoint held level (body-rate dynamics
``p' = b u``, Euler kinematics for the angles, RK4 at 1 kHz), logged at ``rate_hz`` with
sensor-like noise. The true poles are those of ``K`` on (7)-(8), so a pole check of this
log has a known answer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mavquad.airframe import Airframe
from sitl_bridge.gains import k_to_params
from sitl_bridge.physics import euler_rates

TEMPLATE = Path(__file__).resolve().parent / "data" / "px4_sitl_trimmed.ulg"
ANGLE_NOISE_RAD = 0.002
RATE_NOISE_RAD_S = 0.01


def _simulate(k: np.ndarray, airframe: Airframe, x0: np.ndarray, t_s: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """States [phi, p, theta, q, psi, r] and torque (N m) at ``t_s`` (uniform)."""
    b = np.asarray(airframe.b(), dtype=float)

    def f(x: np.ndarray) -> np.ndarray:
        u = -k @ x
        de = euler_rates(x[0], x[2], x[1], x[3], x[5])
        return np.array([de[0], b[0] * u[0], de[1], b[1] * u[1], de[2], b[2] * u[2]])

    sub = 4
    h = float(t_s[1] - t_s[0]) / sub
    x = x0.astype(float).copy()
    out = np.zeros((t_s.size, 6))
    for i in range(t_s.size):
        out[i] = x
        for _ in range(sub):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    torque = -(k @ out.T).T * airframe.arm_m
    return out, torque


def _quat(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _replace(d: Any, n: int, values: dict[str, np.ndarray]) -> None:
    for f in d.field_data:
        old = d.data[f.field_name]
        new = np.zeros(n, dtype=old.dtype)
        if old.size:
            new[:] = old[0]
        if f.field_name in values:
            new[:] = values[f.field_name]
        d.data[f.field_name] = new


def write_flight(path: Path, k_flown: np.ndarray, airframe: Airframe, *,
                 rate_hz: float = 250.0, flight_s: float = 8.0, seed: int = 0) -> None:
    """Write the simulated flight of ``k_flown`` (3x6) as a PX4 ULog at ``path``."""
    from pyulog import ULog

    rng = np.random.default_rng(seed)
    ulog = ULog(str(TEMPLATE))
    t0_us = int(ulog.start_timestamp)
    arm_s, takeoff_s, land_s = 1.0, 2.0, 2.0 + flight_s
    end_s = land_s + 1.0
    t = np.arange(0.0, end_s, 1.0 / rate_hz)
    x = np.zeros((t.size, 6))
    tq = np.zeros((t.size, 3))
    fly = t >= takeoff_s
    x0 = np.array([0.05, 0.0, -0.04, 0.0, 0.03, 0.0])
    xs, ts = _simulate(k_flown, airframe, x0, t[fly] - takeoff_s)
    x[fly], tq[fly] = xs, ts
    x[:, [0, 2, 4]] += rng.normal(0, ANGLE_NOISE_RAD, (t.size, 3))
    x[:, [1, 3, 5]] += rng.normal(0, RATE_NOISE_RAD_S, (t.size, 3))
    us = (t0_us + np.round(t * 1e6)).astype(np.uint64)
    q = _quat(x[:, 0], x[:, 2], x[:, 4])
    tmax = np.asarray(airframe.max_torque_nm)
    slow = np.arange(0.0, end_s, 0.5)
    slow_us = (t0_us + np.round(slow * 1e6)).astype(np.uint64)
    keep = {"vehicle_attitude", "vehicle_angular_velocity", "vehicle_torque_setpoint",
            "actuator_armed", "vehicle_land_detected", "vehicle_status",
            "vehicle_attitude_setpoint"}
    ulog._data_list = [d for d in ulog.data_list if d.name in keep]  # noqa: SLF001
    for d in ulog.data_list:
        if d.name == "vehicle_attitude":
            _replace(d, t.size, {"timestamp": us, "timestamp_sample": us,
                                 **{f"q[{i}]": q[:, i] for i in range(4)}})
        elif d.name == "vehicle_angular_velocity":
            _replace(d, t.size, {"timestamp": us, "timestamp_sample": us,
                                 **{f"xyz[{i}]": x[:, 2 * i + 1] for i in range(3)}})
        elif d.name == "vehicle_torque_setpoint":
            _replace(d, t.size, {"timestamp": us, "timestamp_sample": us,
                                 **{f"xyz[{i}]": tq[:, i] / tmax[i] for i in range(3)}})
        elif d.name == "actuator_armed":
            _replace(d, slow.size, {"timestamp": slow_us,
                                    "armed": ((slow >= arm_s) & (slow < end_s - 0.5))})
        elif d.name == "vehicle_land_detected":
            _replace(d, slow.size, {"timestamp": slow_us,
                                    "landed": ~((slow >= takeoff_s) & (slow < land_s))})
        elif d.name == "vehicle_status":
            _replace(d, slow.size, {"timestamp": slow_us})
        elif d.name == "vehicle_attitude_setpoint":  # held level: a free response
            _replace(d, slow.size, {"timestamp": slow_us, "roll_body": 0.0, "pitch_body": 0.0,
                                    "yaw_body": 0.0, "q_d[0]": 1.0, "q_d[1]": 0.0,
                                    "q_d[2]": 0.0, "q_d[3]": 0.0})
    ulog._logged_messages = []  # noqa: SLF001
    for name, value in k_to_params(k_flown, airframe, "px4").items():
        ulog.initial_parameters[name] = float(np.float32(value))
    ulog.write_ulog(str(path))
