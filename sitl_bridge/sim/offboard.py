"""Offboard torque input: SET_ACTUATOR_CONTROL_TARGET group 0, checked before it is applied.

Refused (counted in ``bad_setpoints``, never applied): a non-finite value or one outside
[-1, 1]. Not applied (``stale_setpoints``): a duplicate (same ``time_usec``) or one older
than the newest by less than 1 s (reordered on the way).
"""

from __future__ import annotations

import time
from typing import Any

from .body import Body
from .config import Stats

__all__ = ["OffboardInput"]

#: A setpoint stamped up to this much before the newest is taken as reordered, us.
_REORDER_WINDOW_US = 1_000_000


class OffboardInput:
    """Takes setpoints addressed to ``source_system`` (or broadcast) into ``body``."""

    def __init__(self, body: Body, stats: Stats, source_system: int) -> None:
        self.body = body
        self.stats = stats
        self.source_system = source_system
        self.last_stamp_us = 0

    def forget(self) -> None:
        """A new flight (arming, a reset): any stamp is fresh again."""
        self.last_stamp_us = 0

    def handle(self, msg: Any) -> bool:
        """True when the setpoint was taken (a lockstep tick)."""
        if msg.group_mlx != 0 or msg.target_system not in (0, self.source_system):
            return False
        c = msg.controls
        c0, c1, c2 = c[0], c[1], c[2]
        if not (-1.0 <= c0 <= 1.0 and -1.0 <= c1 <= 1.0 and -1.0 <= c2 <= 1.0):
            self.stats.bad_setpoints += 1  # NaN fails every comparison; inf is out of range
            return False
        stamp = int(msg.time_usec)
        last = self.last_stamp_us
        if stamp and last - _REORDER_WINDOW_US < stamp <= last:
            self.stats.stale_setpoints += 1  # a duplicate, or overtaken by a newer one
            self.stats.stale_armed += 1
            return False
        self.last_stamp_us = stamp
        body = self.body
        body.offboard_cmd = (float(c0), float(c1), float(c2))
        body.last_setpoint_s = body.t_s
        self.stats.setpoints += 1
        self.stats.setpoints_armed += 1
        if stamp:
            self.stats.latency_us.append(time.monotonic() * 1e6 - stamp)
        return True


