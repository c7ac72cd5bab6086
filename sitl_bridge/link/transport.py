"""The one place pymavlink is reached: MAVLink 2 links over UDP, TCP and serial ports.

Connection URLs are spelled as pymavlink spells them: ``udpin:HOST:PORT`` (bind and answer
every peer that has sent to us), ``udpout:HOST:PORT`` (send to one address),
``tcp:HOST:PORT`` (connect as a client), and a serial device: ``/dev/ttyACM0``,
``/dev/ttyUSB0,57600`` (pymavlink's spelling) or ``serial:/dev/ttyUSB0:57600`` (a URL;
MAVSDK's ``serial:///dev/ttyUSB0:57600`` too). A serial port is opened exclusively (a second
program gets "busy"), at the baud rate given, else :func:`default_baud`'s, with RTS/CTS flow
control on request; it is a byte stream like TCP, framed by pymavlink's parser. The dialect is
chosen once, here: MAVLink 2, ``common``. Framing, CRCs and sequence numbers are pymavlink's
(``MAVLink.send`` and ``parse_buffer``); this module only moves the bytes.

Signing (MAVLink 2 message signing, pymavlink's implementation): with a key every frame we
send is signed, and every frame we accept must carry a valid signature with a timestamp newer
than the last one seen on its stream (link id, system, component). One signing state is shared
by every peer of a link, so a frame captured from one address and replayed from another is
refused too. Refusals are counted in :class:`SigningStats` by cause. A ``udpin`` peer starts
receiving our broadcasts only after its first frame we accept (an intruder hears nothing).
Signing authenticates; it does not encrypt: anyone on the path can read what is sent.
"""

from __future__ import annotations

import errno
import hashlib
import os
import select
import socket
import struct
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ..errors import LinkError
from .lean import LeanMessage, decode_frame

__all__ = ["mavlink", "Link", "open_link", "parse_url", "Endpoint", "read_tlog",
           "SigningStats", "load_signing_key", "signing_timestamp_now", "default_baud",
           "is_serial"]

Address = tuple[str, int]
#: A peer that has not sent anything for this long stops receiving our broadcasts, s.
PEER_TIMEOUT_S = 5.0
#: Waits at least this long use one blocking recvfrom with SO_RCVTIMEO; shorter ones select
#: (SO_RCVTIMEO counts scheduler ticks: a 0.3 ms timeout would sleep 4 ms at HZ=250), s.
_KERNEL_TIMEOUT_MIN_S = 0.02
#: Frames are packed into datagrams of at most this many bytes (below a 1500-byte MTU).
_MAX_DATAGRAM = 1400
#: Datagrams one ``recv`` reads at most: a flood that arrives faster than it is parsed must
#: not keep ``recv`` from returning (a streamer would stop answering, its watchdog would fire
#: while it held fresh telemetry); the rest stays queued in the socket for the next call.
_MAX_DRAIN = 512
#: MAVLink signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC.
_SIGNING_EPOCH_S = 1420070400
_UNSIGNED_OK: frozenset[int] = frozenset()  # with a key, no unsigned frame is accepted


def signing_timestamp_now() -> int:
    """The current MAVLink signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((time.time() - _SIGNING_EPOCH_S) * 1e5)


def load_signing_key(path: str) -> bytes:
    """The 32-byte signing key in ``path``.

    A file of exactly 32 bytes is the key itself; any other file holds a passphrase (its
    first line, surrounding white space removed), hashed with SHA-256 as MAVProxy's
    ``signing setup`` does.

    Raises
    ------
    LinkError
        The file cannot be read or the passphrase is empty.
    """
    try:
        with open(path, "rb") as fh:
            raw = fh.read(4097)
    except OSError as exc:
        raise LinkError(f"--signing-key {path}: cannot read: {exc.strerror}") from None
    if len(raw) == 32:
        return raw
    lines = raw.splitlines()
    phrase = lines[0].strip() if lines else b""
    if not phrase:
        raise LinkError(f"--signing-key {path}: empty; put a 32-byte key or a passphrase in it")
    return hashlib.sha256(phrase).digest()


@dataclass
class SigningStats:
    """Frames refused by signing, by cause."""

    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    accepted: int = 0

    @property
    def refused(self) -> int:
        """All refusals."""
        return self.unsigned + self.bad_signature + self.replayed


class _SignedMAVLink(mavlink.MAVLink):
    """pymavlink's parser, counting why a frame was refused.

    pymavlink moves a stream's timestamp forward before it compares the signature; a forged
    frame with a far-future timestamp would then lock the real sender out. The timestamp is
    put back when the signature is wrong, so only authentic frames move it.
    """

    stats: SigningStats

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        key = (msgbuf[-13], srcSystem, srcComponent)
        streams = self.signing.stream_timestamps
        had = key in streams
        prev = streams.get(key, 0)
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        ts = tlow + (thigh << 32)
        ok = bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        if ok:
            self.stats.accepted += 1
        elif (had and ts <= prev) or (not had and ts + 6000 * 1000 < self.signing.timestamp):
            self.stats.replayed += 1
        else:
            self.stats.bad_signature += 1
            if had:
                streams[key] = prev
            else:
                streams.pop(key, None)
        return ok

    def decode(self, msgbuf: bytearray) -> Any:
        try:
            return super().decode(msgbuf)
        except mavlink.MAVError as exc:
            if ("signature" in str(exc.message) and len(msgbuf) > 2 and msgbuf[0] == 0xFD
                    and not msgbuf[2] & 1):
                self.stats.unsigned += 1
            raise


def _make_mav(out: Any, src_sys: int, src_comp: int, signing: Any, stats: SigningStats) -> Any:
    if signing is None:
        mav = mavlink.MAVLink(out, srcSystem=src_sys, srcComponent=src_comp)
    else:
        mav = _SignedMAVLink(out, srcSystem=src_sys, srcComponent=src_comp)
        mav.signing = signing
        mav.stats = stats
    mav.robust_parsing = True
    return mav


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL (a serial port: ``kind`` "serial", ``host`` the device,
    ``port`` the baud rate, 0 when the URL gives none)."""

    kind: str
    host: str
    port: int


#: Baud rates a serial URL or ``--baud`` may name (the POSIX termios rates pyserial sets).
BAUD_RATES = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000,
              576000, 921600, 1000000, 1500000, 2000000, 3000000)


def is_serial(url: str) -> bool:
    """Whether ``url`` names a serial device rather than a network endpoint."""
    return url.startswith(("serial:", "/dev/")) or url.split(",")[0].startswith("COM")


def default_baud(device: str) -> int:
    """The rate a ground station opens ``device`` at: 115200 on a USB flight controller
    (``ttyACM*``: USB CDC, where the rate is nominal), 57600 elsewhere (a SiK telemetry
    radio on a USB-serial adapter, ``ttyUSB*``, as QGroundControl and MAVProxy default)."""
    return 115200 if "ttyACM" in device else 57600


def _baud(url: str, text: str) -> int:
    try:
        baud = int(text)
    except ValueError:
        raise LinkError(f"connection {url!r}: baud rate {text!r} is not a number") from None
    if baud not in BAUD_RATES:
        raise LinkError(f"connection {url!r}: baud rate {baud} is not one of "
                        f"{', '.join(map(str, BAUD_RATES))}")
    return baud


def _parse_serial(url: str) -> Endpoint:
    rest = url
    if rest.startswith("serial:"):
        rest = rest[len("serial:"):]
        if rest.startswith("//"):  # MAVSDK: serial:///dev/ttyUSB0:57600
            rest = rest[2:]
        device, sep, baud_txt = rest.rpartition(":")
        if not sep or "/" in baud_txt:
            device, baud_txt = rest, ""
    else:  # pymavlink: /dev/ttyUSB0 or /dev/ttyUSB0,57600
        device, _sep, baud_txt = rest.partition(",")
    if not device:
        raise LinkError(f"connection {url!r}: missing the serial device (serial:/dev/ttyUSB0)")
    return Endpoint("serial", device, _baud(url, baud_txt) if baud_txt else 0)


def parse_url(url: str) -> Endpoint:
    """Parse ``udpin:``, ``udpout:``, ``tcp:`` and serial URLs; errors name what is wrong."""
    if is_serial(url):
        return _parse_serial(url)
    kind, sep, rest = url.partition(":")
    if not sep or kind not in ("udpin", "udpout", "tcp"):
        raise LinkError(f"connection {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT, "
                        "tcp:HOST:PORT or a serial device (/dev/ttyACM0, /dev/ttyUSB0,57600, "
                        "serial:/dev/ttyUSB0:57600)")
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


class _SerialStream:
    """A serial port as the byte stream :class:`Link` reads like a TCP socket: non-blocking
    ``recv``, ``sendall`` that waits while the port's output buffer is full."""

    def __init__(self, port: Any, device: str) -> None:
        self.port = port
        self.device = device
        self._fd = int(port.fd)

    def recv(self, n: int) -> bytes:
        try:
            data = os.read(self._fd, n)
        except OSError as exc:
            if exc.errno == errno.EAGAIN:
                raise BlockingIOError from None
            raise LinkError(f"serial device {self.device}: {os.strerror(exc.errno or 0)} "
                            "(unplugged?)") from None
        if not data:
            raise BlockingIOError
        return data

    def sendall(self, buf: bytes) -> None:
        view = memoryview(buf)
        while view:
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                select.select([], [self._fd], [], 1.0)
                continue
            except OSError as exc:
                raise LinkError(f"serial device {self.device}: {os.strerror(exc.errno or 0)} "
                                "(unplugged?)") from None
            view = view[n:]

    def fileno(self) -> int:
        return self._fd

    def close(self) -> None:
        self.port.close()


def _open_serial(url: str, ep: Endpoint, baud: int | None, rtscts: bool) -> _SerialStream:
    """Open ``ep``'s device exclusively at its rate (the URL's, else ``baud``, else
    :func:`default_baud`); every failure a one-line :class:`LinkError` naming the device."""
    import serial  # pyserial: termios set-up, exclusive locking, flow control

    rate = ep.port or baud or default_baud(ep.host)
    if ep.port and baud and baud != ep.port:
        raise LinkError(f"connection {url!r} says {ep.port} baud, --baud {baud}: give one")
    if not os.path.exists(ep.host):
        raise LinkError(f"serial device {ep.host}: not found (is the vehicle or radio plugged "
                        "in? see ls /dev/ttyACM* /dev/ttyUSB*)")
    try:
        port = serial.Serial(ep.host, rate, timeout=0, write_timeout=None, rtscts=rtscts,
                             exclusive=True)
    except serial.SerialException as exc:
        code = getattr(exc, "errno", None)
        text = str(exc)
        if code == errno.EACCES or "Permission denied" in text:
            why = "permission denied (add your user to the dialout group, then log in again)"
        elif code == errno.EBUSY or "exclusively lock" in text or "busy" in text.lower():
            why = ("busy: another program has it open (a ground station, MAVProxy, "
                   "ModemManager?)")
        elif code == errno.ENOENT:
            why = "not found (is it plugged in?)"
        else:
            why = text.split(":")[-1].strip() or text
        raise LinkError(f"serial device {ep.host}: {why}") from None
    except (ValueError, OSError) as exc:
        raise LinkError(f"serial device {ep.host}: {exc}") from None
    return _SerialStream(port, ep.host)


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
    trusted: bool = True


@dataclass
class Link:
    """A MAVLink 2 link.

    Use :func:`open_link` to make one. ``send`` goes to every live peer (``udpin``) or to
    the one remote (``udpout``/``tcp``); ``recv`` returns ``(message, address)`` pairs.
    """

    endpoint: Endpoint
    sock: Any  # a socket, or a serial port's stream (_SerialStream: recv, sendall, fileno)
    source_system: int
    source_component: int
    clock: Callable[[], float] = time.monotonic
    remote: Address | None = None
    peers: dict[Address, _Peer] = field(default_factory=dict)
    bytes_rx: int = 0
    bytes_tx: int = 0
    datagrams_rx: int = 0
    bad_frames: int = 0
    #: frames from an address other than the remote (udpout/tcp), dropped unread
    foreign_frames: int = 0
    signing_key: bytes | None = None
    signing_stats: SigningStats = field(default_factory=SigningStats)
    _target: list[Address] = field(default_factory=list)
    _pending: deque[tuple[Any, Address]] = field(default_factory=deque)

    def __post_init__(self) -> None:
        self._batch: dict[Address, list[bytes]] | None = None
        #: Called with (message, "rx" | "tx") for every message parsed or sent (recording).
        self.taps: list[Callable[[Any, str], None]] = []
        self._signing: Any = None
        self._rcvtimeo_s = 0.0  # SO_RCVTIMEO of a UDP socket (0: block without limit)
        # a byte stream (TCP, serial): framed by the parser, not by datagrams
        self._tcp = self.endpoint.kind in ("tcp", "serial")
        #: decode unsigned ATTITUDE and setpoints with :mod:`sitl_bridge.link.lean` (tests compare)
        self.lean = True
        if self.signing_key is not None:
            if len(self.signing_key) != 32:
                raise LinkError(f"signing key must be 32 bytes, not {len(self.signing_key)}")
            self._signing = mavlink.MAVLinkSigning()
            self._signing.secret_key = self.signing_key
            self._signing.sign_outgoing = True
            self._signing.timestamp = signing_timestamp_now()
        self.mav = _make_mav(_Sink(self._write), self.source_system, self.source_component,
                             self._signing, self.signing_stats)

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
            if len(frames) == 1:  # the lockstep period: one ATTITUDE
                self._sendto(frames[0], addr)
                continue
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
            if self._tcp:
                self.sock.sendall(buf)
            else:
                self.sock.sendto(buf, socket.MSG_DONTWAIT, addr)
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

    def send_raw(self, data: bytes, to: Address | None = None) -> None:
        """Send bytes as they are (a fuzzer's frames) to ``to`` or to the remote."""
        addr = to or self.remote
        if addr is None:
            raise LinkError("send_raw needs an address on a udpin link")
        self._sendto(data, addr)

    def live_peers(self) -> list[Address]:
        """Peers heard within :data:`PEER_TIMEOUT_S` (``udpin``), or the remote.

        With signing, a peer counts only once a frame of its was accepted.
        """
        if self.remote is not None:
            return [self.remote]
        now = self.clock()
        return [a for a, p in self.peers.items()
                if now - p.last_rx_s <= PEER_TIMEOUT_S and p.trusted]

    def send(self, msg: Any, to: Address | None = None) -> None:
        """Send one message to ``to``, or to every live peer."""
        self._target = [to] if to is not None else self.live_peers()
        if self._target:
            if isinstance(msg, LeanMessage):
                if self._signing is None:  # the hot path: packed here, same bytes
                    mav = self.mav
                    self._write(msg.pack(mav.seq, mav.srcSystem, mav.srcComponent))
                    mav.seq = (mav.seq + 1) % 256
                else:  # signed: pymavlink packs and signs it
                    msg = msg.to_pymavlink()
                    self.mav.send(msg)
            else:
                self.mav.send(msg)
            for tap in self.taps:
                tap(msg, "tx")

    # -- receiving -------------------------------------------------------------------
    def _parser_for(self, addr: Address) -> Any:
        peer = self.peers.get(addr)
        if peer is None:
            if len(self.peers) > 256:  # a flood of source addresses: forget the silent ones
                now = self.clock()
                for a in [a for a, p in self.peers.items()
                          if now - p.last_rx_s > PEER_TIMEOUT_S or not p.trusted]:
                    del self.peers[a]
            mav = _make_mav(None, self.source_system, self.source_component, self._signing,
                            self.signing_stats)
            peer = _Peer(mav, self.clock(), self._signing is None)
            self.peers[addr] = peer
        return peer

    def _parse(self, data: bytes, addr: Address) -> list[tuple[Any, Address]]:
        self.bytes_rx += len(data)
        self.datagrams_rx += 1
        if self.remote is not None and not self._tcp and addr != self.remote:
            self.foreign_frames += 1  # udpout talks to one address; others are not heard
            return []
        peer = self.peers.get(addr) or self._parser_for(addr)
        if (self.lean and self._signing is None and not self._tcp and len(data) >= 12
                and data[0] == 0xFD
                and len(data) == data[1] + (25 if data[2] & 1 else 12)):
            msg = decode_frame(data)  # one whole hot frame (a lockstep period): 2 us
            if msg is not None:
                peer.last_rx_s = self.clock()
                peer.trusted = True
                return [(msg, addr)]
        out = self._parse_frames(peer.mav, data, addr)
        if out:
            peer.last_rx_s = self.clock()
            peer.trusted = True
        return out

    def _parse_frames(self, mav: Any, data: bytes, addr: Address) -> list[tuple[Any, Address]]:
        out: list[tuple[Any, Address]] = []
        off = 0
        if not self._tcp:
            # Fast path for datagrams of whole MAVLink 2 frames (how stacks send over UDP):
            # each frame goes to pymavlink's decode, which checks CRC and signature, without
            # parse_buffer's byte state machine (21 us for two frames against 8 us).
            n = len(data)
            lean = self.lean and self._signing is None
            while off + 12 <= n and data[off] == 0xFD:
                end = off + data[off + 1] + (25 if data[off + 2] & 1 else 12)
                if end > n:
                    break
                if lean:  # ATTITUDE and setpoints, unsigned and sound: 2 us, not 12
                    msg = decode_frame(data if off == 0 and end == n else data[off:end])
                    if msg is not None:
                        out.append((msg, addr))
                        off = end
                        continue
                try:
                    msg = mav.decode(bytearray(data[off:end]))
                except mavlink.MAVError as exc:
                    if "signature" not in str(exc.message):  # refusals are SigningStats'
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
                if "signature" not in str(getattr(m, "reason", "")):
                    self.bad_frames += 1
                continue
            out.append((m, addr))
        return out

    def push_back(self, items: list[tuple[Any, Address]]) -> None:
        """Return messages to the front of the queue (a reader that took too many)."""
        self._pending.extendleft(reversed(items))

    def _drain(self, out: list[tuple[Any, Address]], limit: int | None = None) -> int:
        """Read the datagrams (or TCP chunks) already queued, without blocking: at most
        ``limit`` of them, and never more than :data:`_MAX_DRAIN`."""
        n = 0
        cap = _MAX_DRAIN if limit is None else min(limit, _MAX_DRAIN)
        while n < cap:
            try:
                if self._tcp:
                    data = self.sock.recv(65535)
                    addr: Address = self.remote or ("tcp", 0)
                    if not data:  # (a serial port raises instead: it has no end)
                        raise LinkError(f"{self.endpoint.host}:{self.endpoint.port}: "
                                        "connection closed by peer")
                else:
                    data, addr = self.sock.recvfrom(65535, socket.MSG_DONTWAIT)
            except (BlockingIOError, ConnectionRefusedError):
                return n
            n += 1
            self._deliver(data, addr, out)
        return n

    def _deliver(self, data: bytes, addr: Address, out: list[tuple[Any, Address]]) -> None:
        got = self._parse(data, addr)
        for tap in self.taps:
            for msg, _a in got:
                tap(msg, "rx")
        out.extend(got)

    def _wait_datagram(self, timeout_s: float, out: list[tuple[Any, Address]]) -> bool:
        """One ``recvfrom`` that blocks up to ``timeout_s`` (the kernel's SO_RCVTIMEO), in
        place of an empty non-blocking read and a ``select``: one system call per wake-up."""
        if timeout_s != self._rcvtimeo_s:
            sec = int(timeout_s)
            usec = max(1, int((timeout_s - sec) * 1e6)) if timeout_s > sec else 0
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                                 struct.pack("@ll", sec, usec))
            self._rcvtimeo_s = timeout_s
        try:
            data, addr = self.sock.recvfrom(65535)
        except (BlockingIOError, ConnectionRefusedError):
            return False
        self._deliver(data, addr, out)
        return True

    def recv(self, timeout_s: float = 0.0, max_datagrams: int | None = None
             ) -> list[tuple[Any, Address]]:
        """Messages already queued, or those that arrive within ``timeout_s``.

        ``max_datagrams`` (UDP) stops after that many datagrams: a loop that takes one
        turn per datagram (lockstep) then makes one system call per turn, not two.
        """
        out: list[tuple[Any, Address]] = []
        if self._pending:
            out.extend(self._pending)
            self._pending.clear()
        if self._tcp:
            if self._drain(out) == 0 and not out and timeout_s > 0:
                ready, _, _ = select.select([self.sock], [], [], timeout_s)
                if ready:
                    self._drain(out)
            return out
        if out:
            if max_datagrams is None:
                self._drain(out)
            return out
        if timeout_s >= _KERNEL_TIMEOUT_MIN_S:
            if not self._wait_datagram(timeout_s, out):
                return out
            if max_datagrams is not None and max_datagrams <= 1:
                return out
            self._drain(out, None if max_datagrams is None else max_datagrams - 1)
        elif self._drain(out, max_datagrams) == 0 and timeout_s > 0:
            # a short wait (real time): select's high-resolution timer, not the kernel's
            # socket timeout, which counts whole scheduler ticks (4 ms at HZ=250)
            ready, _, _ = select.select([self.sock], [], [], timeout_s)
            if ready:
                self._drain(out, max_datagrams)
        return out

    def fileno(self) -> int:
        """The socket's descriptor (for select)."""
        return self.sock.fileno()

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


def open_link(url: str, *, source_system: int = 255, source_component: int = 190,
              clock: Callable[[], float] = time.monotonic,
              signing_key: bytes | None = None, baud: int | None = None,
              rtscts: bool = False) -> Link:
    """Open a MAVLink 2 link from a pymavlink-style URL.

    Parameters
    ----------
    url : str
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, or a serial device
        (``/dev/ttyACM0``, ``/dev/ttyUSB0,57600``, ``serial:/dev/ttyUSB0:57600``).
    source_system, source_component : int
        Our MAVLink identity (vehicle: 1/1; ground tools: 255/190).
    clock : callable
        Monotonic clock in s (tests and lockstep may drive it).
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key (:func:`load_signing_key`): sign everything sent,
        accept only frames signed with it.
    baud : int, optional
        A serial port's rate when the URL gives none (default :func:`default_baud`).
    rtscts : bool
        A serial port with RTS/CTS hardware flow control (SiK radios with the wires).

    Raises
    ------
    LinkError
        Malformed URL, an address in use, a host that does not resolve; a serial device
        that is absent, busy or not permitted (the message names it).
    """
    ep = parse_url(url)
    if ep.kind == "serial":
        stream = _open_serial(url, ep, baud, rtscts)
        return Link(ep, stream, source_system, source_component, clock, ("serial", 0),
                    signing_key=signing_key)
    if baud is not None or rtscts:
        raise LinkError(f"connection {url!r}: --baud and --rtscts are for serial devices")
    sock: socket.socket | None = None
    try:
        if ep.kind == "tcp":
            sock = socket.create_connection((ep.host, ep.port), timeout=5.0)
            sock.setblocking(False)
            return Link(ep, sock, source_system, source_component, clock, (ep.host, ep.port),
                        signing_key=signing_key)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        # blocking, read with SO_RCVTIMEO (Link.recv) or MSG_DONTWAIT; sent with MSG_DONTWAIT
        sock.setblocking(True)
        if ep.kind == "udpin":
            sock.bind((ep.host, ep.port))
            return Link(ep, sock, source_system, source_component, clock,
                        signing_key=signing_key)
        sock.bind(("127.0.0.1" if ep.host.startswith("127.") else "0.0.0.0", 0))
        remote = socket.gethostbyname(ep.host)
        return Link(ep, sock, source_system, source_component, clock, (remote, ep.port),
                    signing_key=signing_key)
    except OSError as exc:
        if sock is not None:
            sock.close()
        reason = os.strerror(exc.errno) if exc.errno else str(exc)
        if isinstance(exc, socket.gaierror):
            reason = f"host {ep.host!r} does not resolve ({exc.strerror})"
        elif exc.errno == errno.EADDRINUSE:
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
