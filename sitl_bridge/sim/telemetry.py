"""Telemetry: what the vehicle sends on its own, to whom, and how often (simulated time).

Streams are kept per peer, as a peer asks for them: a peer that never sent
SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM receives the defaults
(:data:`~sitl_bridge.sim.config.DEFAULT_INTERVALS_S`, what a ground station expects to see),
and one that did gets its own copy of them with its changes (the streamer turns off what it
does not read, so a lockstep period carries one ATTITUDE and nothing else). On a ``udpin``
link every peer has its own table; a ``udpout`` or ``tcp`` link has one peer.

Each message due is built once per emission, so every peer sees the same sample; sensor
noise comes from one seeded generator per message, so what one peer asks for does not
change the noise another peer sees.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..link.lean import Attitude
from ..link.transport import Address, Link, mavlink
from ..params.definitions import ParamStore
from .body import Body
from .config import AUTOPILOT, DEFAULT_INTERVALS_S, VehicleConfig
from .physics import euler_of

__all__ = ["Telemetry", "StreamTable"]

_NOISE_BLOCK = 4096
_G = 9.80665
#: The noise generator of each noisy message is seeded with (seed, this).
_NOISE_STREAM = {"ATTITUDE": 0, "HIGHRES_IMU": 1}


@dataclass
class StreamTable:
    """Message intervals (s; 0 = off) and when each is next due (simulated s)."""

    intervals: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_INTERVALS_S))
    next_due: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(DEFAULT_INTERVALS_S, 0.0))

    def copy(self) -> StreamTable:
        """An independent copy."""
        return StreamTable(dict(self.intervals), dict(self.next_due))


class _Noise:
    """Standard normal samples drawn in blocks from one seeded generator."""

    def __init__(self, seed: Sequence[int]) -> None:
        self._rng = np.random.default_rng(list(seed))
        self._block: list[float] = []

    def __call__(self) -> float:
        if not self._block:
            self._block = self._rng.standard_normal(_NOISE_BLOCK).tolist()
        return self._block.pop()

    def six(self) -> tuple[float, float, float, float, float, float]:
        """Six samples: the same as six calls, in one (an ATTITUDE's noise)."""
        b = self._block
        if len(b) < 6:
            return (self(), self(), self(), self(), self(), self())
        v = (b[-1], b[-2], b[-3], b[-4], b[-5], b[-6])
        del b[-6:]
        return v


class Telemetry:
    """Stream tables per link and peer, and the messages built from the body's state."""

    def __init__(self, cfg: VehicleConfig, params: ParamStore, body: Body, links: list[Link],
                 error_counts: Callable[[], tuple[int, int, int, int]]) -> None:
        self.cfg = cfg
        self.params = params
        self.body = body
        self.links = links
        self.error_counts = error_counts
        #: per link: the table of peers that asked for nothing, and one per peer that asked
        self.defaults = [StreamTable() for _ in links]
        self.asked: list[dict[Address, StreamTable]] = [{} for _ in links]
        self.reseed(cfg.seed)

    def reseed(self, seed: int) -> None:
        """Start every noise generator afresh from ``seed``."""
        self._noise = {name: _Noise((seed, k)) if k else _Noise((seed,))
                       for name, k in _NOISE_STREAM.items()}

    def restart(self, seed: int) -> None:
        """A new flight: noise from ``seed``, every stream due at once (time restarts at 0)."""
        self.reseed(seed)
        for li in range(len(self.links)):
            for table in (self.defaults[li], *self.asked[li].values()):
                table.next_due = dict.fromkeys(table.next_due, 0.0)

    # -- who gets what ----------------------------------------------------------------
    def table_for(self, li: int, addr: Address) -> StreamTable:
        """The stream table of the peer at ``addr`` on link ``li``, made on first request
        (a copy of the defaults: a peer changes only what it asks to change)."""
        table = self.asked[li].get(addr)
        if table is None:
            if len(self.asked[li]) > 256:  # a flood of addresses: forget those gone quiet
                live = set(self.links[li].live_peers())
                for a in [a for a in self.asked[li] if a not in live]:
                    del self.asked[li][a]
            table = self.asked[li][addr] = self.defaults[li].copy()
        return table

    def set_interval(self, li: int, addr: Address, name: str, interval_s: float) -> None:
        """Send ``name`` to that peer every ``interval_s`` s (0 = off), starting now."""
        table = self.table_for(li, addr)
        table.intervals[name] = interval_s
        table.next_due[name] = self.body.t_s

    def silence(self, name: str) -> None:
        """Stop ``name`` everywhere (in lockstep, HEARTBEAT goes by the wall clock)."""
        for li in range(len(self.links)):
            self.defaults[li].intervals[name] = 0.0
            for table in self.asked[li].values():
                table.intervals[name] = 0.0

    # -- sending ----------------------------------------------------------------------
    def emit_due(self) -> None:
        """Send every message whose interval has elapsed (simulated time), per peer."""
        built: dict[str, Any] = {}
        t_s = self.body.t_s
        for li, link in enumerate(self.links):
            asked = self.asked[li]
            if not asked:
                self._emit_table(self.defaults[li], link, None, t_s, built)
                continue
            peers = link.live_peers()
            rest = [a for a in peers if a not in asked]
            for addr in rest:
                self._emit_table(self.defaults[li], link, addr, t_s, built, shared=True)
            if rest:
                self._advance_due(self.defaults[li], t_s)
            for addr in peers:
                table = asked.get(addr)
                if table is not None:
                    self._emit_table(table, link, addr, t_s, built)

    @staticmethod
    def _advance_due(table: StreamTable, t_s: float) -> None:
        due = table.next_due
        now = t_s + 1e-9
        for name, interval in table.intervals.items():
            if interval > 0 and now >= due[name]:
                due[name] = max(due[name] + interval, t_s + 0.5 * interval)

    def _emit_table(self, table: StreamTable, link: Link, to: Address | None, t_s: float,
                    built: dict[str, Any], shared: bool = False) -> None:
        """Send what is due in ``table`` (to one peer, or every live peer of the link);
        ``shared``: the table serves several peers, whose dues move on afterwards."""
        due = table.next_due
        now = t_s + 1e-9
        for name, interval in table.intervals.items():
            if interval <= 0 or now < due[name]:
                continue
            if not shared:
                due[name] = max(due[name] + interval, t_s + 0.5 * interval)
            msg = built.get(name)
            if msg is None:
                msg = built[name] = self.build(name)
            if msg is not None:
                link.send(msg, to)

    def send_message(self, name: str, link: Link | None = None, to: Address | None = None
                     ) -> bool:
        """Send one message by name (to one peer, or everywhere); False if unknown."""
        msg = self.build(name)
        if msg is None:
            return False
        for lk in [link] if link is not None else self.links:
            lk.send(msg, to)
        return True

    # -- building ---------------------------------------------------------------------
    def build(self, name: str) -> Any:
        """The message ``name`` for the current state, or None if we do not provide it."""
        body = self.body
        mav = self.links[0].mav
        qw, qx, qy, qz, p, q, r, tx, ty, tz = body.state
        if name == "ATTITUDE":
            roll, pitch, yaw = euler_of(qw, qx, qy, qz)
            if self.cfg.noise:
                na, ng = self.params["SIM_NOISE_ATT"], self.params["SIM_NOISE_GYR"]
                n0, n1, n2, n3, n4, n5 = self._noise["ATTITUDE"].six()
                return Attitude(body.ms(), roll + na * n0, pitch + na * n1, yaw + na * n2,
                                p + ng * n3, q + ng * n4, r + ng * n5)
            return Attitude(body.ms(), roll, pitch, yaw, p, q, r)
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if body.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            status = (mavlink.MAV_STATE_CRITICAL if body.failsafe else
                      mavlink.MAV_STATE_ACTIVE if body.armed else mavlink.MAV_STATE_STANDBY)
            return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, AUTOPILOT[self.cfg.flavor],
                                        base, 0, status)
        if name == "ATTITUDE_QUATERNION":
            return mav.attitude_quaternion_encode(body.ms(), qw, qx, qy, qz, p, q, r,
                                                  [0.0, 0.0, 0.0, 0.0])
        if name == "HIGHRES_IMU":
            ng = self.params["SIM_NOISE_GYR"] if self.cfg.noise else 0.0
            g = self._noise["HIGHRES_IMU"]
            gx = 2 * (qx * qz - qw * qy) * _G
            gy = 2 * (qy * qz + qw * qx) * _G
            gz = (1 - 2 * (qx * qx + qy * qy)) * _G
            return mav.highres_imu_encode(int(body.t_s * 1e6), -gx, -gy, -gz, p + ng * g(),
                                          q + ng * g(), r + ng * g(), 0.2, 0.0, 0.4, 1013.25,
                                          0.0, 0.0, 20.0, 0b111111)
        if name == "ACTUATOR_CONTROL_TARGET":
            tm = body.bp.tmax
            return mav.actuator_control_target_encode(
                int(body.t_s * 1e6), 0, [tx / tm[0], ty / tm[1], tz / tm[2], 0, 0, 0, 0, 0])
        if name == "SYS_STATUS":
            return mav.sys_status_encode(0, 0, 0, 100, 12600, -1, -1, 0, 0,
                                         *(min(v, 65535) for v in self.error_counts()))
        if name == "SYSTEM_TIME":
            return mav.system_time_encode(int(time.time() * 1e6), body.ms())
        if name == "AUTOPILOT_VERSION":
            caps = mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | (
                mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.cfg.flavor == "px4"
                else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
            return mav.autopilot_version_encode(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0,
                                                0, 1)
        return None
