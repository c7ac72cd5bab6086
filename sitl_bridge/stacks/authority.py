"""The torque one unit of each stack's normalised rate-controller output applies, derived from
the airframe, and the stack physics that make it so.

The export (:mod:`sitl_bridge.params.gains`) maps K to rate gains in "normalised torque per rad/s"
with one unit = the airframe's ``max_torque_<axis>_nm``. Each stack's physics is set so that
its normalised output of 1 is exactly that torque, so export and flight agree:

PX4 (SIH, quad X; v1.17.0 control allocation): a roll or pitch command of 1 offsets the
motors by +-sqrt(2)/2, a yaw command of 1 by +-1 (measured: 2.8275 / 2.8276 / 3.9996 for
2 sqrt(2) and 4), so

    roll torque per unit = 2 sqrt(2) SIH_L_ROLL T_MAX,   yaw torque per unit = 4 SIH_Q_MAX.

ArduPilot (quad X, ``AP_MotorsMatrix``): roll, pitch and yaw factors are normalised to
+-0.5, so a command of 1 changes each motor's thrust by +-T_MAX / 2 and the four together
give 2 T_MAX times the lever: our JSON physics uses an effective lever (N m per N of
differential thrust) of ``max_torque / (2 T_MAX)`` per axis.

In both, T_MAX (N per motor at full output) is chosen so that the vehicle hovers at
``HOVER_THRUST`` of full output: T_MAX = m g / (4 HOVER_THRUST). With the paper's real
0.235 m arm that T_MAX would give 1.63 N m per unit on PX4 and 0.815 N m on ArduPilot, 16 to
33 times the 0.05 / 0.05 / 0.02 N m the paper's airframe states; only torque per unit over
inertia enters the loop, so the lever is what is matched, not the arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavquad.airframe import Airframe

__all__ = ["HOVER_THRUST", "G_M_S2", "Authority", "px4_authority", "ardupilot_authority",
           "sih_params"]

#: Fraction of full thrust that hovers (PX4 MPC_THR_HOVER, ArduPilot MOT_THST_HOVER).
HOVER_THRUST = 0.5
G_M_S2 = 9.80665


@dataclass(frozen=True)
class Authority:
    """Torque per unit of normalised output (N m) per axis, and how the stack gets it."""

    stack: str
    torque_per_unit_nm: tuple[float, float, float]
    thrust_max_per_motor_n: float
    #: PX4: SIH_L_ROLL, SIH_L_PITCH (m), SIH_Q_MAX (N m); ArduPilot: effective levers (m)
    constants: dict[str, float]

    def describe(self) -> str:
        """One line for summaries."""
        r, p, y = self.torque_per_unit_nm
        return (f"{self.stack}: one unit of normalised torque = {r:.6g} / {p:.6g} / {y:.6g} "
                f"N m (roll / pitch / yaw), T_MAX {self.thrust_max_per_motor_n:.5g} N per "
                "motor; " + ", ".join(f"{k} {v:.6g}" for k, v in self.constants.items()))


def _tmax(af: Airframe) -> float:
    return af.mass_kg * G_M_S2 / (4 * HOVER_THRUST)


def px4_authority(af: Airframe) -> Authority:
    """SIH constants that make PX4's normalised torque equal the airframe's max torque.

    >>> a = px4_authority(Airframe.paper())
    >>> round(a.constants["SIH_L_ROLL"], 5), round(a.constants["SIH_Q_MAX"], 4)
    (0.00721, 0.005)
    """
    t = _tmax(af)
    c = {"SIH_L_ROLL": af.max_torque_roll_nm / (2 * math.sqrt(2) * t),
         "SIH_L_PITCH": af.max_torque_pitch_nm / (2 * math.sqrt(2) * t),
         "SIH_Q_MAX": af.max_torque_yaw_nm / 4}
    per_unit = (2 * math.sqrt(2) * c["SIH_L_ROLL"] * t, 2 * math.sqrt(2) * c["SIH_L_PITCH"] * t,
                4 * c["SIH_Q_MAX"])
    return Authority("px4", per_unit, t, c)


def ardupilot_authority(af: Airframe) -> Authority:
    """Effective levers of our JSON physics for ArduPilot's quad X mixer (factors +-0.5)."""
    t = _tmax(af)
    c = {"lever_roll_m": af.max_torque_roll_nm / (2 * t),
         "lever_pitch_m": af.max_torque_pitch_nm / (2 * t),
         "yaw_nm_per_n": af.max_torque_yaw_nm / (2 * t)}
    per_unit = (2 * t * c["lever_roll_m"], 2 * t * c["lever_pitch_m"], 2 * t * c["yaw_nm_per_n"])
    return Authority("ardupilot", per_unit, t, c)


def sih_params(af: Airframe) -> dict[str, float]:
    """PX4 SIH parameters that fly ``af``: inertia, mass, thrust, levers, motor lag, and
    its angular damper (SIH_KDW; 0 for an airframe without one: the default 0.025 acts
    like a pole near -408 1/s on the paper's 6e-5 kg m^2 and swamps the controller)."""
    a = px4_authority(af)
    return {"SIH_IXX": af.ixx_kg_m2, "SIH_IYY": af.iyy_kg_m2, "SIH_IZZ": af.izz_kg_m2,
            "SIH_MASS": af.mass_kg, "SIH_T_MAX": a.thrust_max_per_motor_n,
            **a.constants, "SIH_T_TAU": af.actuator_tau_s, "SIH_KDW": af.angular_drag_nm_s}
