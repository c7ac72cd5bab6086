"""In-process flights for identification tests: the vehicle's own physics, no sockets.

The lockstep loop of ``sitl-bridge sim`` + ``fly`` without the processes: every 4 ms the
measured state (true state plus the vehicle's white noise, 0.002 rad and 0.01 rad/s) is
sampled, the command ``-K y`` (offboard, from the measurement) or ``-K x`` (onboard, from
the true state) plus an optional known excitation is held for the period, and the rigid body
(:func:`sitl_bridge.sim.physics.make_stepper`, RK4 at 1 kHz, 20 ms actuator lag, saturation)
advances. Truth is known: the design's K on the airframe.
"""

from __future__ import annotations

import numpy as np

from mavquad.airframe import Airframe
from sitl_bridge.sim.physics import BodyParams, euler_of, initial_state, make_stepper

NOISE = (0.002, 0.01, 0.002, 0.01, 0.002, 0.01)


def simulate(k: np.ndarray, af: Airframe, mode: str, seed: int, duration_s: float = 10.0,
             init: tuple[float, float, float] = (0.3, -0.2, 0.1),
             excitation_nm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Measured states (n, 6) and the commands applied (n, 3, N) of one flight."""
    step = make_stepper(BodyParams.of(af))
    rng = np.random.default_rng(seed)
    s = initial_state(*init)
    n = int(round(duration_s * 250)) + 1
    tmax = np.array(af.max_torque_nm)
    ys = np.zeros((n, 6))
    us = np.zeros((n, 3))
    for i in range(n):
        qw, qx, qy, qz, p, q, r = s[:7]
        ro, pi, ya = euler_of(qw, qx, qy, qz)
        xt = np.array([ro, p, pi, q, ya, r])
        y = xt + rng.standard_normal(6) * np.array(NOISE)
        ys[i] = y
        u = -k @ (y if mode == "offboard" else xt)
        if excitation_nm is not None:
            u = u + excitation_nm[i] / af.arm_m
        tn = np.clip(u * af.arm_m / tmax, -1, 1)
        us[i] = tn * tmax / af.arm_m
        cmd = (float(tn[0] * tmax[0]), float(tn[1] * tmax[1]), float(tn[2] * tmax[2]))
        for _ in range(4):
            s = step(s, cmd, 0.001)
    return ys, us


def prbs_nm(af: Airframe, n: int, fraction: float, seed: int, hold: int = 4) -> np.ndarray:
    """A PRBS of ``fraction`` of each axis's maximum torque, a new sign every ``hold``."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2, size=(n // hold + 1, 3)) * 2 - 1
    return np.repeat(bits, hold, axis=0)[:n] * fraction * np.array(af.max_torque_nm)
