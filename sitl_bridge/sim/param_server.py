"""The vehicle's parameter server: PARAM_REQUEST_LIST / _READ, PARAM_SET with echo.

PX4 encodes integer parameters bytewise in ``param_value``, ArduPilot casts them; a set is
validated by the :class:`~sitl_bridge.params.definitions.ParamStore` and its result
broadcast; a list is streamed a few values per loop turn (:meth:`ParamServer.drain`), and a
flood of list requests is cut at :data:`LISTS_QUEUED` lists.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable
from typing import Any

from ..link.flavors import INT32
from ..link.transport import Address, Link, mavlink
from ..params.definitions import ParamStore
from .config import Stats, VehicleConfig

__all__ = ["ParamServer", "PACE", "LISTS_QUEUED"]

PACE = 4  # PARAM_VALUE messages sent per loop turn while a list is streaming
LISTS_QUEUED = 8  # at most this many parameter lists wait to be sent (a flood is cut)


class ParamServer:
    """Serves ``params`` on ``links``; ``announce(text, severity)`` reports refusals."""

    def __init__(self, cfg: VehicleConfig, params: ParamStore, stats: Stats,
                 links: list[Link], announce: Callable[[str, int], None]) -> None:
        self.cfg = cfg
        self.params = params
        self.stats = stats
        self.links = links
        self.announce = announce
        self.queue: deque[tuple[int, Link, Address | None]] = deque()

    def encode_value(self, i: int) -> float:
        """``param_value`` of parameter ``i`` as the flavor puts it on the wire."""
        d = self.params.defs[i]
        v = self.params.values[i]
        if d.ptype == INT32 and self.cfg.flavor == "px4":  # bytewise encoding
            return float(struct.unpack("<f", struct.pack("<i", int(v)))[0])
        return v

    def decode_value(self, raw: float, ptype: int) -> float:
        """The value a ``param_value`` on the wire stands for."""
        if ptype == INT32 and self.cfg.flavor == "px4":
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw

    def send(self, i: int, link: Link | None = None, to: Address | None = None) -> None:
        """PARAM_VALUE for parameter index ``i`` (to one peer, or broadcast on every link)."""
        d = self.params.defs[i]
        msg = self.links[0].mav.param_value_encode(d.name.encode(), self.encode_value(i),
                                                   d.ptype, len(self.params), i)
        for lk in [link] if link is not None else self.links:
            lk.send(msg, to)

    def handle_set(self, msg: Any, addr: Address, link: Link) -> None:
        """PARAM_SET: apply if valid, then broadcast the value in force."""
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
        if name not in self.params.index:
            # no value to echo: answer with NaN and index 65535 so a client knows at once
            self.stats.params_refused += 1
            self.announce(f"param refused: unknown {name}"[:50], mavlink.MAV_SEVERITY_WARNING)
            link.send(link.mav.param_value_encode(
                name.encode()[:16], math.nan, int(msg.param_type), len(self.params), 65535), addr)
            return
        value = self.decode_value(float(msg.param_value), int(msg.param_type))
        why = self.params.set(name, value, int(msg.param_type))
        if why:
            self.stats.params_refused += 1
            self.announce(f"param refused: {why}"[:50], mavlink.MAV_SEVERITY_WARNING)
        else:
            self.stats.params_set += 1
        self.send(self.params.index[name])  # a change is broadcast

    def handle_list(self, link: Link, addr: Address) -> None:
        """PARAM_REQUEST_LIST: queue every value for that peer."""
        if len(self.queue) < LISTS_QUEUED * len(self.params):
            self.queue.extend((i, link, addr) for i in range(len(self.params)))

    def handle_read(self, msg: Any, addr: Address, link: Link) -> None:
        """PARAM_REQUEST_READ by index, or by name when the index is negative."""
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        i = int(msg.param_index)
        if i < 0:
            i = self.params.index.get(name, -1)
        if 0 <= i < len(self.params):
            self.send(i, link, addr)

    def drain(self) -> None:
        """Send the next few queued values of a list being streamed."""
        for _ in range(PACE):
            if not self.queue:
                return
            i, link, addr = self.queue.popleft()
            self.send(i, link, addr)
