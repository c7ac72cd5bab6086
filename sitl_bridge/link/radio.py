"""A telemetry radio on a pseudo-terminal, to rehearse a serial link without hardware.

``sitl-bridge relay --listen pty --to HOST:PORT --baud 57600 --delay-ms 30 --loss 0.01``
makes a pseudo-terminal pair: its device (``/dev/pts/N``, printed and written to
``--port-file``) is what a ground tool opens as it would open ``/dev/ttyUSB0``; the other end
is carried to the vehicle (UDP to ``HOST:PORT``, as our simulated vehicle listens, or
``tcp:HOST:PORT``, as ArduPilot SITL serves its serial ports). On the way, as a SiK radio at
that serial rate does:

* **throughput**: each direction carries at most ``baud / 10`` bytes/s (8N1: a start bit, 8
  data bits, a stop bit), so 5,760 bytes/s at 57,600 baud, shared with whatever the vehicle
  streams;
* **a buffer**: bytes waiting for the air queue in a buffer of ``buffer_bytes`` per direction
  (a SiK radio holds a few kB); what arrives while it is full is dropped (counted), as a
  radio drops a vehicle's streams that exceed its air rate;
* **air packets, latency and loss**: the bytes go in packets of at most ``packet_bytes``
  (252 for a SiK radio), each delivered ``delay_ms`` later, or lost whole with probability
  ``loss`` (a seeded generator). A lost packet usually cuts a MAVLink frame; the receiver's
  parser drops it on its CRC and finds the next one, as behind a real radio.

The pseudo-terminal is put in raw mode at once, so nothing is echoed or translated before the
ground tool opens it.
"""

from __future__ import annotations

import errno
import heapq
import os
import select
import socket
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RadioLink", "RadioStats", "AIR_PACKET_BYTES"]

#: A SiK radio's largest air packet, bytes.
AIR_PACKET_BYTES = 252
#: What a SiK radio buffers per direction, bytes.
RADIO_BUFFER_BYTES = 4096


@dataclass
class RadioStats:
    """Bytes per direction: 'up' (ground -> vehicle) and 'down'."""

    carried: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    lost: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    overflowed: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})
    packets_lost: dict[str, int] = field(default_factory=lambda: {"up": 0, "down": 0})

    def summary(self) -> str:
        """One line per direction."""
        return "; ".join(f"{d}: {self.carried[d]} bytes carried, {self.lost[d]} lost in "
                         f"{self.packets_lost[d]} packets, {self.overflowed[d]} dropped on a "
                         "full buffer" for d in ("up", "down"))


class RadioLink:
    """A pseudo-terminal carried to a vehicle at a serial rate, with latency and loss.

    Parameters
    ----------
    target : str
        ``HOST:PORT`` or ``udpout:HOST:PORT`` (UDP), or ``tcp:HOST:PORT``.
    baud : int
        The serial rate, bit/s (8N1: ``baud / 10`` bytes/s per direction).
    delay_ms : float
        Latency of each air packet, ms.
    loss : float
        Probability that an air packet is lost, in [0, 1].
    buffer_bytes, packet_bytes : int
        The radio's buffer per direction and its largest air packet, bytes.
    seed : int
        Seed of the loss draws.
    """

    def __init__(self, target: str, *, baud: int = 57600, delay_ms: float = 0.0,
                 loss: float = 0.0, buffer_bytes: int = RADIO_BUFFER_BYTES,
                 packet_bytes: int = AIR_PACKET_BYTES, seed: int = 0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if baud <= 0:
            raise ValueError(f"--baud {baud} must be positive")
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"--loss {loss} must be within [0, 1]")
        if delay_ms < 0 or buffer_bytes <= 0 or packet_bytes <= 0:
            raise ValueError("--delay-ms must be >= 0, buffer and packet sizes > 0")
        self.rate_bytes_s = baud / 10.0
        self.delay_s = delay_ms / 1000.0
        self.loss = loss
        self.buffer_bytes = buffer_bytes
        self.packet_bytes = packet_bytes
        self.rng = np.random.default_rng(seed)
        self.clock = clock
        self.stats = RadioStats()
        self.sock, self._dest, self._tcp = _vehicle_socket(target)
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline, before anyone opens it
        os.set_blocking(self.master, False)
        self.device = os.ttyname(self._slave)
        self._queued = {"up": bytearray(), "down": bytearray()}
        now = clock()
        self._air_free = {"up": now, "down": now}  # when the air is free for the next packet
        self._in_flight: list[tuple[float, int, str, bytes]] = []
        self._n = 0

    def _take(self, direction: str, data: bytes) -> None:
        q = self._queued[direction]
        room = self.buffer_bytes - len(q)
        if len(data) > room:
            self.stats.overflowed[direction] += len(data) - max(room, 0)
            data = data[:max(room, 0)]
        q += data

    def _air(self) -> None:
        """Put queued bytes on the air as fast as the rate allows, one packet at a time."""
        now = self.clock()
        for direction, q in self._queued.items():
            while q and self._air_free[direction] <= now:
                packet = bytes(q[:self.packet_bytes])
                del q[:len(packet)]
                start = max(self._air_free[direction], now - 0.05)  # no credit for idling
                self._air_free[direction] = start + len(packet) / self.rate_bytes_s
                if self.rng.random() < self.loss:
                    self.stats.lost[direction] += len(packet)
                    self.stats.packets_lost[direction] += 1
                    continue
                self._n += 1
                heapq.heappush(self._in_flight, (self._air_free[direction] + self.delay_s,
                                                 self._n, direction, packet))

    def _deliver(self) -> None:
        now = self.clock()
        while self._in_flight and self._in_flight[0][0] <= now:
            _t, _n, direction, packet = heapq.heappop(self._in_flight)
            try:
                if direction == "up":
                    if self._tcp:
                        self.sock.sendall(packet)
                    else:
                        self.sock.sendto(packet, self._dest)
                else:
                    os.write(self.master, packet)
                self.stats.carried[direction] += len(packet)
            except BlockingIOError:  # nobody reads the ground side: a radio with no GCS
                self.stats.overflowed[direction] += len(packet)
            except OSError as exc:
                if exc.errno not in (errno.EIO, errno.ECONNREFUSED):
                    raise
                self.stats.overflowed[direction] += len(packet)

    def _next_due(self) -> float:
        now = self.clock()
        due = [self._air_free[d] for d, q in self._queued.items() if q]
        if self._in_flight:
            due.append(self._in_flight[0][0])
        return min((max(0.0, t - now) for t in due), default=0.1)

    def run(self, stop: Callable[[], bool] = lambda: False) -> None:
        """Carry bytes until ``stop()`` is true (checked at least every 0.1 s)."""
        while not stop():
            sock_fd = self.sock.fileno()
            ready, _, _ = select.select([self.master, sock_fd], [], [],
                                        min(0.1, self._next_due()))
            if self.master in ready:
                try:
                    self._take("up", os.read(self.master, 65536))
                except (BlockingIOError, InterruptedError):
                    pass
                except OSError as exc:  # EIO: no program has the device open
                    if exc.errno != errno.EIO:
                        raise
                    time.sleep(0.01)
            if sock_fd in ready:
                data: bytes | None
                try:
                    data = self.sock.recv(65536)
                except (BlockingIOError, ConnectionRefusedError):
                    data = None
                if self._tcp and data == b"":
                    raise ConnectionError("the vehicle closed its TCP port")
                if data:
                    self._take("down", data)
            self._air()
            self._deliver()

    def close(self) -> None:
        """Close the pseudo-terminal and the vehicle's socket."""
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.sock.close()


def _vehicle_socket(target: str) -> tuple[socket.socket, tuple[str, int], bool]:
    """The socket to the vehicle: UDP for ``HOST:PORT`` / ``udpout:HOST:PORT``, a connected
    TCP stream for ``tcp:HOST:PORT``."""
    kind, _sep, rest = target.partition(":") if target.startswith(("tcp:", "udpout:")) \
        else ("udpout", ":", target)
    host, sep, port_txt = rest.rpartition(":")
    if not sep or not host or not port_txt.isdigit():
        raise ValueError(f"--to {target!r}: give HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    dest = (socket.gethostbyname(host), int(port_txt))
    if kind == "tcp":
        sock = socket.create_connection(dest, timeout=5.0)
        sock.setblocking(False)
        return sock, dest, True
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
    sock.setblocking(False)
    return sock, dest, False
