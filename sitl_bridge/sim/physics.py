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
from dataclasses import dataclass
from typing import Protocol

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


class Stepper(Protocol):
    """``step(state, torque_cmd_nm, dt_s, n=1) -> state``: ``n`` RK4 steps of ``dt_s`` s
    each, holding the commanded torque (N m, saturated at the airframe's maximum)."""

    def __call__(self, s: State, torque_cmd_nm: tuple[float, float, float], dt_s: float,
                 n: int = 1) -> State: ...


def make_stepper(bp: BodyParams) -> Stepper:
    """A pure RK4 step function ``step(state, torque_cmd_nm, dt_s, n=1) -> state`` for ``bp``.

    ``n`` steps in one call are the same as ``n`` calls, bit for bit: the command is held,
    so it is saturated once. The airframe constants are bound once (closure locals) and the
    four stages of each step are written out (no call per stage): a step costs about 2.5 us
    here (4 us with a function per derivative evaluation). The stages compute exactly
    ``f(x) = (0.5 q * w, I^-1 (tau - w x I w - w x h), (sat(tau_cmd) - tau) / tau_s)`` in a
    fixed order, so the result does not depend on how the steps are grouped.
    """
    ixx, iyy, izz, h = bp.ixx, bp.iyy, bp.izz, bp.h_rotor
    a_p, a_q, a_r = (izz - iyy), (ixx - izz), (iyy - ixx)
    lag = bp.tau_s > 0
    k = 1.0 / bp.tau_s if lag else 0.0
    t0, t1, t2 = bp.tmax

    def step(s: State, torque_cmd_nm: tuple[float, float, float], dt_s: float,
             n: int = 1) -> State:
        c0 = max(-t0, min(t0, torque_cmd_nm[0]))
        c1 = max(-t1, min(t1, torque_cmd_nm[1]))
        c2 = max(-t2, min(t2, torque_cmd_nm[2]))
        qw, qx, qy, qz, p, q, r, tx, ty, tz = s
        if not lag:
            tx, ty, tz = c0, c1, c2
        hh = 0.5 * dt_s
        w = dt_s / 6.0
        for _ in range(n):
            # stage 1 at the state
            a0 = 0.5 * (-qx * p - qy * q - qz * r)
            a1 = 0.5 * (qw * p + qy * r - qz * q)
            a2 = 0.5 * (qw * q - qx * r + qz * p)
            a3 = 0.5 * (qw * r + qx * q - qy * p)
            a4 = (tx - a_p * q * r - q * h) / ixx
            a5 = (ty - a_q * p * r + p * h) / iyy
            a6 = (tz - a_r * p * q) / izz
            a7 = (c0 - tx) * k
            a8 = (c1 - ty) * k
            a9 = (c2 - tz) * k
            # stage 2 at state + dt/2 * stage 1
            sw, sx, sy, sz = qw + hh * a0, qx + hh * a1, qy + hh * a2, qz + hh * a3
            sp, sq, sr = p + hh * a4, q + hh * a5, r + hh * a6
            su, sv, st = tx + hh * a7, ty + hh * a8, tz + hh * a9
            b0 = 0.5 * (-sx * sp - sy * sq - sz * sr)
            b1 = 0.5 * (sw * sp + sy * sr - sz * sq)
            b2 = 0.5 * (sw * sq - sx * sr + sz * sp)
            b3 = 0.5 * (sw * sr + sx * sq - sy * sp)
            b4 = (su - a_p * sq * sr - sq * h) / ixx
            b5 = (sv - a_q * sp * sr + sp * h) / iyy
            b6 = (st - a_r * sp * sq) / izz
            b7 = (c0 - su) * k
            b8 = (c1 - sv) * k
            b9 = (c2 - st) * k
            # stage 3 at state + dt/2 * stage 2
            sw, sx, sy, sz = qw + hh * b0, qx + hh * b1, qy + hh * b2, qz + hh * b3
            sp, sq, sr = p + hh * b4, q + hh * b5, r + hh * b6
            su, sv, st = tx + hh * b7, ty + hh * b8, tz + hh * b9
            e0 = 0.5 * (-sx * sp - sy * sq - sz * sr)
            e1 = 0.5 * (sw * sp + sy * sr - sz * sq)
            e2 = 0.5 * (sw * sq - sx * sr + sz * sp)
            e3 = 0.5 * (sw * sr + sx * sq - sy * sp)
            e4 = (su - a_p * sq * sr - sq * h) / ixx
            e5 = (sv - a_q * sp * sr + sp * h) / iyy
            e6 = (st - a_r * sp * sq) / izz
            e7 = (c0 - su) * k
            e8 = (c1 - sv) * k
            e9 = (c2 - st) * k
            # stage 4 at state + dt * stage 3
            sw, sx, sy, sz = qw + dt_s * e0, qx + dt_s * e1, qy + dt_s * e2, qz + dt_s * e3
            sp, sq, sr = p + dt_s * e4, q + dt_s * e5, r + dt_s * e6
            su, sv, st = tx + dt_s * e7, ty + dt_s * e8, tz + dt_s * e9
            d0 = 0.5 * (-sx * sp - sy * sq - sz * sr)
            d1 = 0.5 * (sw * sp + sy * sr - sz * sq)
            d2 = 0.5 * (sw * sq - sx * sr + sz * sp)
            d3 = 0.5 * (sw * sr + sx * sq - sy * sp)
            d4 = (su - a_p * sq * sr - sq * h) / ixx
            d5 = (sv - a_q * sp * sr + sp * h) / iyy
            d6 = (st - a_r * sp * sq) / izz
            qw += w * (a0 + 2.0 * (b0 + e0) + d0)
            qx += w * (a1 + 2.0 * (b1 + e1) + d1)
            qy += w * (a2 + 2.0 * (b2 + e2) + d2)
            qz += w * (a3 + 2.0 * (b3 + e3) + d3)
            m = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            qw, qx, qy, qz = qw * m, qx * m, qy * m, qz * m
            p += w * (a4 + 2.0 * (b4 + e4) + d4)
            q += w * (a5 + 2.0 * (b5 + e5) + d5)
            r += w * (a6 + 2.0 * (b6 + e6) + d6)
            if lag:
                tx += w * (a7 + 2.0 * (b7 + e7) + (c0 - su) * k)
                ty += w * (a8 + 2.0 * (b8 + e8) + (c1 - sv) * k)
                tz += w * (a9 + 2.0 * (b9 + e9) + (c2 - st) * k)
        return (qw, qx, qy, qz, p, q, r, tx, ty, tz)

    return step


def step(s: State, torque_cmd_nm: tuple[float, float, float], dt_s: float,
         bp: BodyParams) -> State:
    """One RK4 step of ``dt_s`` seconds (convenience; loops should use :func:`make_stepper`)."""
    return make_stepper(bp)(s, torque_cmd_nm, dt_s)
