"""Rigid-body rotation of the simulated quadrotor: pure functions on plain floats.

State (a tuple of 10 floats): attitude quaternion ``(qw, qx, qy, qz)`` (body to NED,
Hamilton, unit), body rates ``(p, q, r)`` in rad/s, and the torque the actuators currently
apply ``(tx, ty, tz)`` in N m. One fixed RK4 step of Euler's equations

    I w' = tau - w x (I w) - w x h_rotor,   h_rotor = Jr Omega_r e_z (body),

with first-order actuator lag ``tau' = (sat(tau_cmd) - tau) / tau_s`` and saturation at the
airframe's maximum torque per axis. The rotor term gives roll ``-Jr Omega_r q`` and pitch
``+Jr Omega_r p``: the paper's (1) prints ``+`` on both; the physical cross product is used
here, which the ``gyro`` uncertainty set (independent q1, q2 of either sign) covers.

Plain Python floats on purpose: one step costs a few microseconds, against about 100 us
for the same arithmetic on small numpy arrays.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from mavquad.airframe import Airframe

__all__ = ["BodyParams", "State", "Stepper", "initial_state", "make_stepper", "step",
           "euler_of", "quaternion_of", "euler_rates"]

State = tuple[float, float, float, float, float, float, float, float, float, float]


@dataclass(frozen=True)
class BodyParams:
    """What the physics needs of an airframe, as plain floats (SI units)."""

    ixx: float
    iyy: float
    izz: float
    h_rotor: float
    tmax: tuple[float, float, float]
    tau_s: float

    @classmethod
    def of(cls, af: Airframe) -> BodyParams:
        """From an :class:`~mavquad.airframe.Airframe`."""
        return cls(af.ixx_kg_m2, af.iyy_kg_m2, af.izz_kg_m2, af.jr_kg_m2 * af.omega_r_rad_s,
                   af.max_torque_nm, af.actuator_tau_s)


def quaternion_of(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of ZYX Euler angles in rad."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_of(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in rad of a unit quaternion."""
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    s = max(-1.0, min(1.0, 2 * (qw * qy - qz * qx)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def euler_rates(roll: float, pitch: float, p: float, q: float, r: float
                ) -> tuple[float, float, float]:
    """Euler angle rates (rad/s) from body rates (rad/s): the paper's x2, x4, x6."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    if abs(cp) < 1e-6:
        cp = math.copysign(1e-6, cp)
    tp = math.sin(pitch) / cp
    return (p + sr * tp * q + cr * tp * r, cr * q - sr * r, (sr * q + cr * r) / cp)


def initial_state(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0, p: float = 0.0,
                  q: float = 0.0, r: float = 0.0) -> State:
    """A state at the given attitude (rad) and body rates (rad/s), actuators at rest."""
    return (*quaternion_of(roll, pitch, yaw), p, q, r, 0.0, 0.0, 0.0)


Stepper = Callable[[State, tuple[float, float, float], float], State]


def make_stepper(bp: BodyParams) -> Stepper:
    """A pure RK4 step function ``step(state, torque_cmd_nm, dt_s) -> state`` for ``bp``.

    The airframe constants are bound once (closure locals), which is what keeps a step at a
    few microseconds. The commanded torque is saturated at ``bp.tmax`` per axis.
    """
    ixx, iyy, izz, h = bp.ixx, bp.iyy, bp.izz, bp.h_rotor
    a_p, a_q, a_r = (izz - iyy), (ixx - izz), (iyy - ixx)
    lag = bp.tau_s > 0
    k = 1.0 / bp.tau_s if lag else 0.0
    t0, t1, t2 = bp.tmax

    def deriv(qw: float, qx: float, qy: float, qz: float, p: float, q: float, r: float,
              tx: float, ty: float, tz: float, c0: float, c1: float, c2: float
              ) -> tuple[float, ...]:
        return (0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
                0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
                (tx - a_p * q * r - q * h) / ixx, (ty - a_q * p * r + p * h) / iyy,
                (tz - a_r * p * q) / izz, (c0 - tx) * k, (c1 - ty) * k, (c2 - tz) * k)

    def step(s: State, torque_cmd_nm: tuple[float, float, float], dt_s: float) -> State:
        c0 = max(-t0, min(t0, torque_cmd_nm[0]))
        c1 = max(-t1, min(t1, torque_cmd_nm[1]))
        c2 = max(-t2, min(t2, torque_cmd_nm[2]))
        qw, qx, qy, qz, p, q, r, tx, ty, tz = s
        if not lag:
            tx, ty, tz = c0, c1, c2
        hh = 0.5 * dt_s
        a = deriv(qw, qx, qy, qz, p, q, r, tx, ty, tz, c0, c1, c2)
        b = deriv(qw + hh * a[0], qx + hh * a[1], qy + hh * a[2], qz + hh * a[3],
                  p + hh * a[4], q + hh * a[5], r + hh * a[6], tx + hh * a[7],
                  ty + hh * a[8], tz + hh * a[9], c0, c1, c2)
        c = deriv(qw + hh * b[0], qx + hh * b[1], qy + hh * b[2], qz + hh * b[3],
                  p + hh * b[4], q + hh * b[5], r + hh * b[6], tx + hh * b[7],
                  ty + hh * b[8], tz + hh * b[9], c0, c1, c2)
        d = deriv(qw + dt_s * c[0], qx + dt_s * c[1], qy + dt_s * c[2], qz + dt_s * c[3],
                  p + dt_s * c[4], q + dt_s * c[5], r + dt_s * c[6], tx + dt_s * c[7],
                  ty + dt_s * c[8], tz + dt_s * c[9], c0, c1, c2)
        w = dt_s / 6.0
        qw += w * (a[0] + 2.0 * (b[0] + c[0]) + d[0])
        qx += w * (a[1] + 2.0 * (b[1] + c[1]) + d[1])
        qy += w * (a[2] + 2.0 * (b[2] + c[2]) + d[2])
        qz += w * (a[3] + 2.0 * (b[3] + c[3]) + d[3])
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        return (qw * n, qx * n, qy * n, qz * n,
                p + w * (a[4] + 2.0 * (b[4] + c[4]) + d[4]),
                q + w * (a[5] + 2.0 * (b[5] + c[5]) + d[5]),
                r + w * (a[6] + 2.0 * (b[6] + c[6]) + d[6]),
                tx + w * (a[7] + 2.0 * (b[7] + c[7]) + d[7]) if lag else c0,
                ty + w * (a[8] + 2.0 * (b[8] + c[8]) + d[8]) if lag else c1,
                tz + w * (a[9] + 2.0 * (b[9] + c[9]) + d[9]) if lag else c2)

    return step


def step(s: State, torque_cmd_nm: tuple[float, float, float], dt_s: float,
         bp: BodyParams) -> State:
    """One RK4 step of ``dt_s`` seconds (convenience; loops should use :func:`make_stepper`)."""
    return make_stepper(bp)(s, torque_cmd_nm, dt_s)
