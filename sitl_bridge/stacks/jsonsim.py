"""ArduPilot's JSON physics backend served by our rigid body (``sitl_bridge.sim.physics``).

ArduPilot SITL started with ``--model JSON:127.0.0.1`` sends, to UDP 127.0.0.1:9002, 40-byte
packets ``<HHI16H`` (magic 18458, frame rate Hz, frame count, 16 PWM values in us) and waits
(lockstep) for one line of JSON per packet: time, gyro and specific force in body axes,
NED position and velocity, attitude quaternion. A repeated frame count is a re-sent packet:
the last reply is sent again.

Motors (quad X, ArduPilot's order: 1 front-right CCW, 2 back-left CCW, 3 front-left CW,
4 back-right CW): PWM -> actuator (1000-2000 us) -> thrust fraction by inverting ArduPilot's
MOT_SPIN_MIN / MAX and MOT_THST_EXPO -> newtons at T_MAX per motor. Torques use the
effective levers of :func:`.authority.ardupilot_authority`, so one unit of ArduPilot's
normalised rate-controller output is the airframe's max torque, as the export assumes. The
torque and the collective thrust lag by the airframe's actuator time constant.

Run as ``python -m sitl_bridge.stacks.jsonsim --airframe-json '{...}'``.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
from dataclasses import asdict, dataclass

from mavquad.airframe import Airframe

from ..sim.physics import BodyParams, initial_state, make_stepper
from .authority import G_M_S2, ardupilot_authority

__all__ = ["MotorModel", "JsonPhysics", "serve", "PORT", "MAGIC", "thrust_fraction"]

PORT = 9002
MAGIC = 18458
_PACKET = struct.Struct("<HHI16H")
#: ArduPilot's motor output defaults (copter.parm / AP_MotorsMulticopter), set explicitly.
SPIN_MIN, SPIN_MAX, THST_EXPO = 0.15, 0.95, 0.65
_ROLL = (-1.0, 1.0, 1.0, -1.0)
_PITCH = (1.0, -1.0, 1.0, -1.0)
_YAW = (1.0, 1.0, -1.0, -1.0)
#: linear drag on velocity (1/s): keeps the translational model tame, no effect on attitude
_DRAG_1_S = 0.3


def thrust_fraction(pwm_us: int, spin_min: float = SPIN_MIN, spin_max: float = SPIN_MAX,
                    expo: float = THST_EXPO) -> float:
    """Fraction of full thrust a PWM value gives (ArduPilot's thrust curve inverted).

    >>> round(thrust_fraction(1000), 3), round(thrust_fraction(2000), 3)
    (0.0, 1.0)
    """
    act = (pwm_us - 1000) / 1000.0
    a = min(1.0, max(0.0, (act - spin_min) / (spin_max - spin_min)))
    return (1.0 - expo) * a + expo * a * a


@dataclass(frozen=True)
class MotorModel:
    """What turns four thrusts (N) into forces and torques."""

    tmax_n: float
    lever_roll_m: float
    lever_pitch_m: float
    yaw_nm_per_n: float

    @classmethod
    def of(cls, af: Airframe) -> MotorModel:
        """From the airframe, through the stated authority."""
        a = ardupilot_authority(af)
        return cls(a.thrust_max_per_motor_n, a.constants["lever_roll_m"],
                   a.constants["lever_pitch_m"], a.constants["yaw_nm_per_n"])


class JsonPhysics:
    """Our rigid body plus translation, advanced one ArduPilot frame at a time."""

    def __init__(self, af: Airframe) -> None:
        self.af = af
        self.motors = MotorModel.of(af)
        self.stepper = make_stepper(BodyParams.of(af))
        self.tau_s = af.actuator_tau_s
        self.reset()

    def reset(self) -> None:
        """At rest on the ground, level, heading north."""
        self.s = initial_state()
        self.t_s = 0.0
        self.thrust_n = 0.0
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]

    def step(self, pwm: tuple[int, ...], dt_s: float) -> dict[str, object]:
        """Advance ``dt_s`` with these motor PWMs; the JSON reply as a dict."""
        m = self.motors
        t = [m.tmax_n * thrust_fraction(pwm[i]) for i in range(4)]
        torque = (m.lever_roll_m * sum(f * x for f, x in zip(_ROLL, t, strict=True)),
                  m.lever_pitch_m * sum(f * x for f, x in zip(_PITCH, t, strict=True)),
                  m.yaw_nm_per_n * sum(f * x for f, x in zip(_YAW, t, strict=True)))
        total = sum(t)
        if self.tau_s > 0:
            self.thrust_n += (total - self.thrust_n) * min(1.0, dt_s / self.tau_s)
        else:
            self.thrust_n = total
        self.s = self.stepper(self.s, torque, dt_s)
        qw, qx, qy, qz, p, q, r = self.s[:7]
        # body z axis in NED: third column of R(body->NED)
        zx = 2 * (qx * qz + qw * qy)
        zy = 2 * (qy * qz - qw * qx)
        zz = 1 - 2 * (qx * qx + qy * qy)
        f = self.thrust_n / self.af.mass_kg
        acc = [-f * zx - _DRAG_1_S * self.vel[0], -f * zy - _DRAG_1_S * self.vel[1],
               -f * zz + G_M_S2 - _DRAG_1_S * self.vel[2]]
        for i in range(3):
            self.vel[i] += acc[i] * dt_s
            self.pos[i] += self.vel[i] * dt_s
        if self.pos[2] >= 0.0 and self.vel[2] >= 0.0:  # on the ground
            self.pos[2] = 0.0
            self.vel = [0.0, 0.0, 0.0]
            acc = [0.0, 0.0, 0.0]
        self.t_s += dt_s
        sf = (acc[0], acc[1], acc[2] - G_M_S2)  # specific force, NED
        # rotate into body axes: R^T sf, R = body -> NED (its third column is zx, zy, zz)
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        body = (r00 * sf[0] + r10 * sf[1] + r20 * sf[2], r01 * sf[0] + r11 * sf[1] + r21 * sf[2],
                zx * sf[0] + zy * sf[1] + zz * sf[2])
        return {"timestamp": self.t_s, "imu": {"gyro": [p, q, r], "accel_body": list(body)},
                "position": list(self.pos), "velocity": list(self.vel),
                "quaternion": [qw, qx, qy, qz]}


def _line(reply: dict[str, object]) -> bytes:
    return ("\n" + json.dumps(reply, separators=(",", ":")) + "\n").encode()


def serve(af: Airframe, port: int = PORT, host: str = "127.0.0.1") -> None:
    """Answer ArduPilot's packets until killed."""
    phys = JsonPhysics(af)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    sys.stdout.write(f"jsonsim: serving {af.name} on {host}:{port}\n")
    sys.stdout.flush()
    last_count = -1
    last_reply = b""
    while True:
        data, addr = sock.recvfrom(512)
        if len(data) != _PACKET.size:
            continue
        magic, rate_hz, count, *pwm = _PACKET.unpack(data)
        if magic != MAGIC or rate_hz == 0:
            continue
        if count == last_count and last_reply:
            sock.sendto(last_reply, addr)
            continue
        if count < last_count:  # ArduPilot restarted
            phys.reset()
        last_count = count
        last_reply = _line(phys.step(tuple(pwm), 1.0 / rate_hz))
        sock.sendto(last_reply, addr)


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``--airframe-json`` (the airframe's fields) and ``--port``."""
    ap = argparse.ArgumentParser(prog="jsonsim")
    ap.add_argument("--airframe-json", required=True)
    ap.add_argument("--port", type=int, default=PORT)
    args = ap.parse_args(argv)
    try:
        af = Airframe(**json.loads(args.airframe_json))
    except (TypeError, ValueError) as exc:
        sys.stderr.write(f"jsonsim: error: bad airframe: {exc}\n")
        return 2
    try:
        serve(af, args.port)
    except KeyboardInterrupt:
        return 0
    return 0


def airframe_json(af: Airframe) -> str:
    """The airframe's fields as the ``--airframe-json`` argument."""
    return json.dumps(asdict(af))


if __name__ == "__main__":
    raise SystemExit(main())


