"""The vehicle's body and its control choice: physics stepping, onboard cascade or offboard
torque, failsafe. No sockets: :meth:`Body.advance` moves simulated time, and what the body
has to say (failsafe in, offboard back) goes to an ``announce`` callable.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ..link.transport import mavlink
from ..params.definitions import ParamStore
from .config import Stats, VehicleConfig
from .onboard import Cascade, gains_from_params
from .physics import BodyParams, State, euler_of, initial_state, make_stepper

__all__ = ["Body"]

Announce = Callable[[str, int], None]


class Body:
    """Rigid body, actuators and the control law in force, advanced in simulated time."""

    def __init__(self, cfg: VehicleConfig, params: ParamStore, stats: Stats,
                 announce: Announce) -> None:
        self.cfg = cfg
        self.params = params
        self.stats = stats
        self.announce = announce
        self.bp = BodyParams.of(cfg.airframe)
        self.stepper = make_stepper(self.bp)
        self.state: State = initial_state()
        self.t_s = 0.0
        self.armed = False
        self.offboard_cmd = (0.0, 0.0, 0.0)
        self.last_setpoint_s: float | None = None
        self.failsafe = False
        self.yaw_hold = 0.0
        self.cascade = Cascade()
        self.torque_cmd_nm = (0.0, 0.0, 0.0)
        self._t_ctrl = 0.0
        self._dt_s = 1.0 / cfg.physics_hz

    @property
    def control_period_s(self) -> float:
        """1 / SIM_CTRL_HZ, s."""
        return 1.0 / self.params["SIM_CTRL_HZ"]

    def ms(self) -> int:
        """Simulated time, ms."""
        return int(round(self.t_s * 1000.0))

    def control(self) -> None:
        """Choose the torque command (N m) for the next control period."""
        tmax = self.bp.tmax
        if not self.armed:
            self.torque_cmd_nm = (0.0, 0.0, 0.0)
            return
        fresh = (self.last_setpoint_s is not None
                 and self.t_s - self.last_setpoint_s <= self.params["SIM_WDOG_S"])
        if fresh:
            if self.failsafe:
                self.failsafe = False
                self.announce("offboard setpoints back: offboard torque control",
                              mavlink.MAV_SEVERITY_INFO)
            c = self.offboard_cmd
            self.torque_cmd_nm = (c[0] * tmax[0], c[1] * tmax[1], c[2] * tmax[2])
            return
        if self.last_setpoint_s is not None and not self.failsafe:
            self.failsafe = True
            self.stats.failsafes += 1
            self.cascade.reset()
            self.yaw_hold = euler_of(*self.state[:4])[2]
            self.announce(f"failsafe: no setpoint for {self.params['SIM_WDOG_S']:g}s, "
                          "holding level", mavlink.MAV_SEVERITY_WARNING)
        roll, pitch, yaw = euler_of(*self.state[:4])
        yaw_err = math.remainder(self.yaw_hold - yaw, 2 * math.pi)
        g = gains_from_params(self.params, self.cfg.flavor)
        n = self.cascade.update(g, (-roll, -pitch, yaw_err), self.state[4:7],
                                self.control_period_s)
        self.torque_cmd_nm = (n[0] * tmax[0], n[1] * tmax[1], n[2] * tmax[2])

    def advance(self, duration_s: float) -> None:
        """Run physics (and the control loop at its period) for ``duration_s`` seconds."""
        dt = self._dt_s
        n = max(1, round(duration_s / dt))
        stepper = self.stepper
        state, t_s = self.state, self.t_s
        done = 0
        while done < n:
            if t_s >= self._t_ctrl - 1e-12:
                self.state, self.t_s = state, t_s
                self.control()
                self._t_ctrl = t_s + self.control_period_s
            # the steps until the control loop runs again, in one call (the command holds);
            # simulated time adds up step by step, as it always has
            due = self._t_ctrl - 1e-12
            k = 0
            t = t_s
            while True:
                k += 1
                t += dt
                if done + k >= n or t >= due:
                    break
            state = stepper(state, self.torque_cmd_nm, dt, k)
            t_s = t
            done += k
        self.state, self.t_s = state, t_s
        self.stats.steps += n

    def arm(self, armed: bool) -> None:
        """Arm (the cascade starts afresh, holding the current heading) or disarm (a flight
        ends: no offboard history, no failsafe)."""
        was_armed, self.armed = self.armed, armed
        if not armed:
            self.last_setpoint_s = None
            self.failsafe = False
        elif not was_armed:
            self.yaw_hold = euler_of(*self.state[:4])[2]
            self.cascade.reset()

    def new_flight(self, bp: BodyParams) -> None:
        """Start afresh with body constants ``bp``: disarmed, at rest and level, simulated
        time 0, no offboard history, no failsafe; what a freshly started vehicle is."""
        self.bp = bp
        self.stepper = make_stepper(bp)
        self.armed = False
        self.last_setpoint_s = None
        self.failsafe = False
        self.offboard_cmd = (0.0, 0.0, 0.0)
        self.t_s = 0.0
        self.reset_state(0.0, 0.0, 0.0)

    def reset_state(self, roll: float, pitch: float, yaw: float, p: float = 0.0,
                    q: float = 0.0, r: float = 0.0) -> None:
        """Put the vehicle at an attitude (rad) and body rates (rad/s); actuators at rest."""
        self.state = initial_state(roll, pitch, yaw, p, q, r)
        self.yaw_hold = 0.0  # the setpoint stays level, heading 0: the paper's zero reference
        self.cascade.reset()
        self.torque_cmd_nm = (0.0, 0.0, 0.0)
        self._t_ctrl = self.t_s
