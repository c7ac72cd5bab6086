"""The one place pymavlink is reached: MAVLink 2 links over UDP and TCP.

Connection URLs are spelled as pymavlink spells them: ``udpin:HOST:PORT`` (bind and answer
every peer that has sent to us), ``udpout:HOST:PORT`` (send to one address), and
``tcp:HOST:PORT`` (connect as a client). The dialect is chosen once, here: MAVLink 2,
``common``. Framing, CRCs and sequence numbers are pymavlink's (``MAVLink.send`` and
``parse_buffer``); this module only moves the bytes.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from .errors import LinkError

__all__ = ["mavlink", "Link", "open_link", "parse_url", "Endpoint", "read_tlog"]

Address = tuple[str, int]
#: A peer that has not sent anything for this long stops receiving our broadcasts, s.
PEER_TIMEOUT_S = 5.0
#: Frames are packed into datagrams of at most this many bytes (below a 1500-byte MTU).
_MAX_DATAGRAM = 1400


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL."""

    kind: str
    host: str
    port: int


def parse_url(url: str) -> Endpoint:
    """Parse ``udpin:``, ``udpout:`` or ``tcp:`` URLs; errors name what is wrong."""
    kind, sep, rest = url.partition(":")
    if not sep or kind not in ("udpin", "udpout", "tcp"):
        raise LinkError(f"connection {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT or "
                        "tcp:HOST:PORT")
    host, sep, port_txt = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"connection {url!r}: missing HOST:PORT")
    try:
        port = int(port_txt)
    except ValueError:
        raise LinkError(f"connection {url!r}: port {port_txt!r} is not a number") from None
    if not (0 < port < 65536 or (port == 0 and kind == "udpin")):
        raise LinkError(f"connection {url!r}: port {port} is out of range 1-65535")
    return Endpoint(kind, host, port)


class _Sink:
    """File-like target of ``MAVLink.send``: the bytes go to the chosen peers."""

    def __init__(self, out: Callable[[bytes], None]) -> None:
        self._out = out

    def write(self, buf: bytes) -> None:
        self._out(bytes(buf))


@dataclass
class _Peer:
    mav: Any
    last_rx_s: float


@dataclass
class Link:
    """A MAVLink 2 link.

    Use :func:`open_link` to make one. ``send`` goes to every live peer (``udpin``) or to
    the one remote (``udpout``/``tcp``); ``recv`` returns ``(message, address)`` pairs.
    """

    endpoint: Endpoint
    sock: socket.socket
    source_system: int
    source_component: int
    clock: Callable[[], float] = time.monotonic
    remote: Address | None = None
    peers: dict[Address, _Peer] = field(default_factory=dict)
    bytes_rx: int = 0
    bytes_tx: int = 0
    bad_frames: int = 0
    _target: list[Address] = field(default_factory=list)
    _pending: deque[tuple[Any, Address]] = field(default_factory=deque)

    def __post_init__(self) -> None:
        self._batch: dict[Address, list[bytes]] | None = None
        #: Called with (message, "rx" | "tx") for every message parsed or sent (recording).
        self.taps: list[Callable[[Any, str], None]] = []
        self.mav = mavlink.MAVLink(_Sink(self._write), srcSystem=self.source_system,
                                   srcComponent=self.source_component)
        self.mav.robust_parsing = True
        self._rx_mav: Any = None

    # -- sending ---------------------------------------------------------------------
    def begin_batch(self) -> None:
        """Collect what is sent until :meth:`flush` into one datagram per peer.

        Several frames per UDP datagram is what PX4 does on its UDP links, and every MAVLink
        parser reads it; it saves a system call and a wake-up of the peer per frame.
        """
        self._batch = {}

    def flush(self) -> None:
        """Send the frames collected since :meth:`begin_batch` (at most ~1400 bytes each)."""
        batch, self._batch = self._batch, None
        if not batch:
            return
        for addr, frames in batch.items():
            chunk = b""
            for f in frames:
                if chunk and len(chunk) + len(f) > _MAX_DATAGRAM:
                    self._sendto(chunk, addr)
                    chunk = b""
                chunk += f
            if chunk:
                self._sendto(chunk, addr)

    def _sendto(self, buf: bytes, addr: Address) -> None:
        try:
            if self.endpoint.kind == "tcp":
                self.sock.sendall(buf)
            else:
                self.sock.sendto(buf, addr)
            self.bytes_tx += len(buf)
        except OSError as exc:
            if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                raise

    def _write(self, buf: bytes) -> None:
        if self._batch is not None:
            for addr in self._target:
                self._batch.setdefault(addr, []).append(buf)
            return
        for addr in self._target:
            self._sendto(buf, addr)

    def live_peers(self) -> list[Address]:
        """Peers heard within :data:`PEER_TIMEOUT_S` (``udpin``), or the remote."""
        if self.remote is not None:
            return [self.remote]
        now = self.clock()
        return [a for a, p in self.peers.items() if now - p.last_rx_s <= PEER_TIMEOUT_S]

    def send(self, msg: Any, to: Address | None = None) -> None:
        """Send one message to ``to``, or to every live peer."""
        self._target = [to] if to is not None else self.live_peers()
        if self._target:
            self.mav.send(msg)
            for tap in self.taps:
                tap(msg, "tx")

    # -- receiving -------------------------------------------------------------------
    def _parser_for(self, addr: Address) -> Any:
        peer = self.peers.get(addr)
        if peer is None:
            mav = mavlink.MAVLink(None, srcSystem=self.source_system,
                                  srcComponent=self.source_component)
            mav.robust_parsing = True
            peer = _Peer(mav, self.clock())
            self.peers[addr] = peer
        peer.last_rx_s = self.clock()
        return peer.mav

    def _parse(self, data: bytes, addr: Address) -> list[tuple[Any, Address]]:
        mav = self._parser_for(addr)
        self.bytes_rx += len(data)
        out: list[tuple[Any, Address]] = []
        off = 0
        if self.endpoint.kind != "tcp":
            # Fast path for datagrams of whole MAVLink 2 frames (how stacks send over UDP):
            # each frame goes to pymavlink's decode, which checks CRC and signature, without
            # parse_buffer's byte state machine (21 us for two frames against 8 us).
            n = len(data)
            while off + 12 <= n and data[off] == 0xFD:
                end = off + data[off + 1] + (25 if data[off + 2] & 1 else 12)
                if end > n:
                    break
                try:
                    msg = mav.decode(bytearray(data[off:end]))
                except mavlink.MAVError:
                    self.bad_frames += 1
                    msg = None
                if msg is not None and msg.get_type() in ("BAD_DATA", "UNKNOWN"):
                    self.bad_frames += 1
                elif msg is not None:
                    out.append((msg, addr))
                off = end
            if off == n:
                return out
            data = data[off:]  # anything else: pymavlink's own parser
        try:
            msgs = mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.bad_frames += 1
            return out
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.bad_frames += 1
                continue
            out.append((m, addr))
        return out

    def push_back(self, items: list[tuple[Any, Address]]) -> None:
        """Return messages to the front of the queue (a reader that took too many)."""
        self._pending.extendleft(reversed(items))

    def _drain(self, out: list[tuple[Any, Address]]) -> int:
        """Read every datagram (or TCP chunk) already queued, without blocking."""
        n = 0
        while True:
            try:
                if self.endpoint.kind == "tcp":
                    data = self.sock.recv(65535)
                    addr: Address = self.remote or ("tcp", 0)
                    if not data:
                        raise LinkError(f"{self.endpoint.host}:{self.endpoint.port}: "
                                        "connection closed by peer")
                else:
                    data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                return n
            n += 1
            got = self._parse(data, addr)
            for tap in self.taps:
                for msg, _a in got:
                    tap(msg, "rx")
            out.extend(got)

    def recv(self, timeout_s: float = 0.0) -> list[tuple[Any, Address]]:
        """Messages already queued, or those that arrive within ``timeout_s``."""
        out: list[tuple[Any, Address]] = list(self._pending)
        self._pending.clear()
        if self._drain(out) == 0 and not out and timeout_s > 0:
            ready, _, _ = select.select([self.sock], [], [], timeout_s)
            if ready:
                self._drain(out)
        return out

    def fileno(self) -> int:
        """The socket's descriptor (for select)."""
        return self.sock.fileno()

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


def open_link(url: str, *, source_system: int = 255, source_component: int = 190,
              clock: Callable[[], float] = time.monotonic) -> Link:
    """Open a MAVLink 2 link from a pymavlink-style URL.

    Parameters
    ----------
    url : str
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT`` or ``tcp:HOST:PORT``.
    source_system, source_component : int
        Our MAVLink identity (vehicle: 1/1; ground tools: 255/190).
    clock : callable
        Monotonic clock in s (tests and lockstep may drive it).

    Raises
    ------
    LinkError
        Malformed URL, an address in use, or a host that does not resolve.
    """
    ep = parse_url(url)
    sock: socket.socket | None = None
    try:
        if ep.kind == "tcp":
            sock = socket.create_connection((ep.host, ep.port), timeout=5.0)
            sock.setblocking(False)
            return Link(ep, sock, source_system, source_component, clock, (ep.host, ep.port))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.setblocking(False)
        if ep.kind == "udpin":
            sock.bind((ep.host, ep.port))
            return Link(ep, sock, source_system, source_component, clock)
        sock.bind(("127.0.0.1" if ep.host.startswith("127.") else "0.0.0.0", 0))
        return Link(ep, sock, source_system, source_component, clock, (ep.host, ep.port))
    except OSError as exc:
        if sock is not None:
            sock.close()
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        if exc.errno == errno.EADDRINUSE:
            reason = "address already in use (another vehicle or ground station on that port?)"
        raise LinkError(f"{url}: {reason}") from None


def read_tlog(path: str) -> Iterator[tuple[int, Any]]:
    """Messages of a ``.tlog`` (QGroundControl, MAVProxy) with their log times in ns.

    A tlog is a stream of 8-byte big-endian microsecond timestamps, each followed by one
    MAVLink frame; pymavlink's tlog reader parses it.
    """
    from pymavlink import mavutil

    try:
        conn = mavutil.mavlink_connection(path, dialect="common", robust_parsing=True)
    except OSError as exc:
        raise LinkError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            yield int(getattr(msg, "_timestamp", 0.0) * 1e9), msg
    finally:
        conn.close()
