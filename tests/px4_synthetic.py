"""A PX4 ULog with known closed-loop poles, written by pyulog's own writer.

The template is the real PX4 SITL ULog in tests/data (its formats, parameters and info);
its armed, land-detector, attitude, rate, setpoint and torque-setpoint topics are replaced
by a flight simulated here: the vehicle lifts off with an attitude offset and responds
freely under ``u = -K x`` with the attitude setpoint held level (body-rate dynamics
``p' = b a`` with the lagged actuator ``a``, Euler kinematics for the angles, RK4 at 1 kHz),
logged at ``rate_hz`` with
sensor-like noise. The true poles are those of ``K`` on the flown plant (the airframe's lag,
the log rate's hold), so a pole check of this log has a known answer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mavquad.airframe import Airframe
from sitl_bridge.params.gains import k_to_params
from sitl_bridge.sim.physics import euler_rates

TEMPLATE = Path(__file__).resolve().parent / "data" / "px4_sitl_trimmed.ulg"
ANGLE_NOISE_RAD = 0.0005  # a quarter of our vehicle's: one free transient then decides
RATE_NOISE_RAD_S = 0.0025


def _simulate(k: np.ndarray, airframe: Airframe, x0: np.ndarray, t_s: np.ndarray,
              rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """States [phi, p, theta, q, psi, r] and commanded torque (N m) at ``t_s`` (uniform).

    The plant that flies (:mod:`mavquad.plant`): the command ``-K x`` is computed at each
    sample and held (zero-order hold at the log rate), and reaches the body through the
    airframe's first-order actuator lag. With ``rng`` a PRBS of 0.5 % of each axis's maximum
    torque (a new sign every 4 samples, as the streamer's) is added to the command: it is in
    the logged torque setpoint, a known input.
    """
    b = np.asarray(airframe.b(), dtype=float)
    tau = airframe.actuator_tau_s

    def f(x: np.ndarray, a: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        de = euler_rates(x[0], x[2], x[1], x[3], x[5])
        dx = np.array([de[0], b[0] * a[0], de[1], b[1] * a[1], de[2], b[2] * a[2]])
        return dx, (u - a) / tau if tau > 0 else np.zeros(3)

    sub = 4
    h = float(t_s[1] - t_s[0]) / sub
    x = x0.astype(float).copy()
    a = np.zeros(3)
    out = np.zeros((t_s.size, 6))
    cmd = np.zeros((t_s.size, 3))
    kick = np.zeros(3)
    prbs = 0.005 * np.asarray(airframe.max_torque_nm) / airframe.arm_m  # N
    for i in range(t_s.size):
        out[i] = x
        if rng is not None and i % 4 == 0:
            kick = prbs * rng.choice((-1.0, 1.0), 3)
        u = -k @ x + kick
        cmd[i] = u
        if tau == 0:
            a = u
        for _ in range(sub):
            k1 = f(x, a, u)
            k2 = f(x + h / 2 * k1[0], a + h / 2 * k1[1], u)
            k3 = f(x + h / 2 * k2[0], a + h / 2 * k2[1], u)
            k4 = f(x + h * k3[0], a + h * k3[1], u)
            x = x + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            a = a + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return out, cmd * airframe.arm_m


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
                 rate_hz: float = 250.0, flight_s: float = 8.0, seed: int = 0,
                 excite: bool = False) -> None:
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
    x0 = np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])  # the paper's initial condition (V-B)
    xs, ts = _simulate(k_flown, airframe, x0, t[fly] - takeoff_s, rng if excite else None)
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
