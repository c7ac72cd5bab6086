"""A fault-injecting UDP relay, to rehearse bad links: loss, delay, jitter, duplicates, reordering.

Jitter varies each datagram's delay but keeps their order (one path is a FIFO); only
``--reorder`` puts a datagram behind later ones.

``sitl-bridge relay --listen udpin:127.0.0.1:14570 --to 127.0.0.1:14560 --loss 0.2
--delay-ms 20 --jitter-ms 10 --duplicate 0.01 --reorder 0.01``: clients connect to the listen
address; every datagram goes on to ``--to`` (and answers come back to the last client) after
the impairments, drawn from a seeded generator so a rehearsal can be repeated. Datagrams are
relayed whole (a MAVLink frame is never cut).

Outages: ``--blackout AT:FOR`` (s after the relay starts, repeatable) drops everything in both
directions for ``FOR`` seconds, to rehearse a link that dies and comes back.

Fuzzing through the relay: ``--fuzz-down N`` sends N hostile frames (:mod:`sitl_bridge.link.fuzz`)
to the client as if from the vehicle, at ``--fuzz-rate`` frames/s at most (a relay that falls
behind sends fewer, and says how many), interleaved with the real traffic; ``--fuzz-up N``
sends them to the vehicle; both start ``--fuzz-after`` s after the first client datagram. The
client sees them from the address it talks to, so they reach its parser (a stray address
would be dropped unread).
"""

from __future__ import annotations

import heapq
import select
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from .transport import parse_url

__all__ = ["Impairments", "RelayStats", "Relay"]

#: Hostile frames sent per loop turn at most, in s of the injection rate: the real traffic
#: waits for no longer than this (plus the time to build the frames).
_INJECT_BURST_S = 0.01


@dataclass(frozen=True)
class Impairments:
    """What the relay does to each datagram (probabilities in [0, 1], times in ms)."""

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    #: (start, duration) of outages, s after the relay starts
    blackouts: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"--{name} {v} must be within [0, 1]")
        if self.delay_ms < 0 or self.jitter_ms < 0:
            raise ValueError("--delay-ms and --jitter-ms must be >= 0")
        for at, dur in self.blackouts:
            if at < 0 or dur <= 0:
                raise ValueError(f"--blackout {at:g}:{dur:g}: start must be >= 0 and duration "
                                 "> 0 (s)")


@dataclass
class RelayStats:
    """Counters per direction: 'up' (client -> vehicle) and 'down'."""

    forwarded: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    dropped: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    duplicated: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    reordered: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    blacked_out: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    injected: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})

    def summary(self) -> str:
        """One line per direction."""
        return "; ".join(f"{d}: {self.forwarded[d]} forwarded, {self.dropped[d]} dropped, "
                         f"{self.duplicated[d]} duplicated, {self.reordered[d]} reordered, "
                         f"{self.blacked_out[d]} lost in blackouts, {self.injected[d]} hostile "
                         "frames injected"
                         for d in ("up", "down"))


class Relay:
    """Relays datagrams between a listening socket and a target address, impaired."""

    def __init__(self, listen_url: str, target: tuple[str, int], imp: Impairments,
                 seed: int = 0, clock: Callable[[], float] = time.monotonic,
                 inject: dict[str, Iterator[tuple[str, bytes]]] | None = None,
                 inject_rate_per_s: float = 10_000.0, inject_after_s: float = 0.0) -> None:
        ep = parse_url(listen_url)
        if ep.kind != "udpin":
            raise ValueError(f"--listen {listen_url}: the relay listens with udpin:HOST:PORT")
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((ep.host, ep.port))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1" if target[0].startswith("127.") else "0.0.0.0", 0))
        self.target = target
        self.imp = imp
        self.rng = np.random.default_rng(seed)
        self.clock = clock
        self.client: tuple[str, int] | None = None
        self.stats = RelayStats()
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self._last_due = {"up": 0.0, "down": 0.0}
        self.start_s = clock()
        self.inject = dict(inject or {})
        self.inject_rate_per_s = inject_rate_per_s
        self.inject_after_s = inject_after_s
        self._inject_t = {d: self.start_s for d in self.inject}
        self._client_since: float | None = None

    def _blacked_out(self) -> bool:
        t = self.clock() - self.start_s
        return any(at <= t < at + dur for at, dur in self.imp.blackouts)

    def _inject(self) -> None:
        """Send the hostile frames that fell due (the client direction waits for a client)."""
        now = self.clock()
        if self.client is not None and self._client_since is None:
            self._client_since = now
        for direction, frames in list(self.inject.items()):
            if self._client_since is None or now < self._client_since + self.inject_after_s:
                self._inject_t[direction] = now  # start when a client has been here a while
                continue
            rate = self.inject_rate_per_s
            due = int((now - self._inject_t[direction]) * rate)
            if due <= 0:
                continue
            # one burst at most per turn, and a backlog of at most one more: a relay that
            # falls behind (a busy machine) injects fewer frames, never a burst that grows
            # until it holds back the real traffic for seconds
            burst = max(1, int(rate * _INJECT_BURST_S))
            due = min(due, burst)
            self._inject_t[direction] = max(self._inject_t[direction] + due / rate,
                                            now - burst / rate)
            for _ in range(due):
                item = next(frames, None)
                if item is None:
                    del self.inject[direction]
                    break
                try:
                    if direction == "up":
                        self.back.sendto(item[1], self.target)
                    else:
                        assert self.client is not None
                        self.front.sendto(item[1], self.client)
                    self.stats.injected[direction] += 1
                except OSError:
                    pass

    @property
    def injecting(self) -> bool:
        """True while hostile frames remain to be sent."""
        return bool(self.inject)

    def _schedule(self, data: bytes, direction: str) -> None:
        imp = self.imp
        if imp.blackouts and self._blacked_out():
            self.stats.blacked_out[direction] += 1
            return
        if self.rng.random() < imp.loss:
            self.stats.dropped[direction] += 1
            return
        copies = 2 if self.rng.random() < imp.duplicate else 1
        if copies == 2:
            self.stats.duplicated[direction] += 1
        now = self.clock()
        for _ in range(copies):
            delay = imp.delay_ms + imp.jitter_ms * (2.0 * self.rng.random() - 1.0)
            due = now + max(delay, 0.0) / 1000.0
            if self.rng.random() < imp.reorder:
                due += (2.0 * imp.jitter_ms + 5.0) / 1000.0  # behind the ones sent after it
                self.stats.reordered[direction] += 1
            else:  # jitter alone keeps the order, as on one path: FIFO behind the last one
                due = max(due, self._last_due[direction])
                self._last_due[direction] = due
            self._n += 1
            heapq.heappush(self._queue, (due, self._n, direction, data))

    def _release(self) -> None:
        now = self.clock()
        while self._queue and self._queue[0][0] <= now:
            _t, _n, direction, data = heapq.heappop(self._queue)
            try:
                if direction == "up":
                    self.back.sendto(data, self.target)
                elif self.client is not None:
                    self.front.sendto(data, self.client)
                self.stats.forwarded[direction] += 1
            except OSError:
                self.stats.dropped[direction] += 1

    def run(self, stop: Callable[[], bool] = lambda: False) -> None:
        """Relay until ``stop()`` is true (checked at least every 0.1 s)."""
        while not stop():
            wait = 0.005 if self.inject else 0.1
            if self._queue:
                wait = min(wait, max(0.0, self._queue[0][0] - self.clock()))
            ready, _, _ = select.select([self.front, self.back], [], [], wait)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.front:
                    self.client = addr
                    self._schedule(data, "up")
                else:
                    self._schedule(data, "down")
            self._release()
            if self.inject:
                self._inject()

    def close(self) -> None:
        """Close both sockets."""
        self.front.close()
        self.back.close()
