"""The simulated vehicle's own attitude controller: a PX4-style cascade (pure).

angle P -> body-rate setpoint -> rate PID -> normalized torque. In the linear regime, with
I = D = FF = 0 and K = 1, it is ``tau_norm = P_rate (P_angle (angle_sp - angle) - rate)``;
:mod:`sitl_bridge.params.gains` maps a design's K onto exactly that. PX4's rate loop puts D on
the measured angular acceleration and scales P, I and D by K; ArduPilot has no K (taken as 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..link.flavors import Flavor
from ..params.definitions import ParamStore

__all__ = ["CascadeGains", "Cascade", "gains_from_params"]

#: PX4's MC_RR_INT_LIM / MC_PR_INT_LIM / MC_YR_INT_LIM default (normalized torque).
INTEGRATOR_LIMIT = 0.3
_AXES_PX4 = (("ROLL", "ROLLRATE"), ("PITCH", "PITCHRATE"), ("YAW", "YAWRATE"))
_AXES_AP = ("RLL", "PIT", "YAW")


@dataclass(frozen=True)
class CascadeGains:
    """Per-axis gains (roll, pitch, yaw): angle P (1/s); rate P, I, D, FF; K."""

    angle_p: tuple[float, float, float]
    rate_p: tuple[float, float, float]
    rate_i: tuple[float, float, float]
    rate_d: tuple[float, float, float]
    rate_ff: tuple[float, float, float]
    rate_k: tuple[float, float, float] = (1.0, 1.0, 1.0)


def gains_from_params(store: ParamStore, flavor: Flavor) -> CascadeGains:
    """Read the cascade gains from a vehicle's parameters."""
    if flavor == "px4":
        return CascadeGains(
            tuple(store[f"MC_{a}_P"] for a, _ in _AXES_PX4),  # type: ignore[arg-type]
            tuple(store[f"MC_{r}_P"] for _, r in _AXES_PX4),  # type: ignore[arg-type]
            tuple(store[f"MC_{r}_I"] for _, r in _AXES_PX4),  # type: ignore[arg-type]
            tuple(store[f"MC_{r}_D"] for _, r in _AXES_PX4),  # type: ignore[arg-type]
            tuple(store[f"MC_{r}_FF"] for _, r in _AXES_PX4),  # type: ignore[arg-type]
            tuple(store[f"MC_{r}_K"] for _, r in _AXES_PX4))  # type: ignore[arg-type]
    return CascadeGains(
        tuple(store[f"ATC_ANG_{a}_P"] for a in _AXES_AP),  # type: ignore[arg-type]
        tuple(store[f"ATC_RAT_{a}_P"] for a in _AXES_AP),  # type: ignore[arg-type]
        tuple(store[f"ATC_RAT_{a}_I"] for a in _AXES_AP),  # type: ignore[arg-type]
        tuple(store[f"ATC_RAT_{a}_D"] for a in _AXES_AP),  # type: ignore[arg-type]
        tuple(store[f"ATC_RAT_{a}_FF"] for a in _AXES_AP))  # type: ignore[arg-type]


@dataclass
class Cascade:
    """Stateful cascade (integrators, last rates); ``update`` is called once per period."""

    integ: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    last_rate: list[float] | None = None

    def reset(self) -> None:
        """Clear integrators and the derivative memory."""
        self.integ = [0.0, 0.0, 0.0]
        self.last_rate = None

    def update(self, g: CascadeGains, angle_err: tuple[float, float, float],
               rate: tuple[float, float, float], dt_s: float) -> tuple[float, float, float]:
        """Normalized torque in [-1, 1] per axis.

        Parameters
        ----------
        g : CascadeGains
            The gains in force.
        angle_err : tuple of 3 floats
            Setpoint minus attitude, rad (yaw wrapped to [-pi, pi]).
        rate : tuple of 3 floats
            Body rates, rad/s.
        dt_s : float
            Control period, s.
        """
        out = []
        last = self.last_rate or list(rate)
        for i in range(3):
            rate_sp = g.angle_p[i] * angle_err[i]
            err = rate_sp - rate[i]
            accel = (rate[i] - last[i]) / dt_s if dt_s > 0 else 0.0
            k = g.rate_k[i]
            integ = self.integ[i] + k * g.rate_i[i] * err * dt_s
            self.integ[i] = max(-INTEGRATOR_LIMIT, min(INTEGRATOR_LIMIT, integ))
            u = (k * (g.rate_p[i] * err - g.rate_d[i] * accel) + self.integ[i]
                 + g.rate_ff[i] * rate_sp)
            out.append(max(-1.0, min(1.0, u)))
        self.last_rate = list(rate)
        return (out[0], out[1], out[2])
