"""Every parameter in one file through MAVLink FTP: ArduPilot's ``@PARAM/param.pck``.

ArduPilot (4.1 and later) serves its whole parameter list as one packed file on its MAVLink
FTP server, ``@PARAM/param.pck``; ``@PARAM/param.pck?withdefaults=1`` adds each parameter's
default where it differs from the value. The format (ArduPilot
``libraries/AP_Filesystem/README.md`` and ``AP_Filesystem_Param.cpp``): a 6-byte
little-endian header (magic 0x671b, or 0x671c with defaults; parameters in the file;
parameters on the vehicle), then per parameter one byte of type (low nibble: AP_Param INT8 1,
INT16 2, INT32 3, FLOAT 4) and flags (high nibble; bit 0: a default follows the value), one
byte of name lengths (low nibble: characters shared with the previous name; high nibble: new
characters - 1), the new characters and the little-endian value (then the default). Zero
bytes before a record are padding that keeps a value inside one FTP block. Where
PARAM_REQUEST_LIST sends one 37-byte message per parameter, the file carries ~11 bytes per
parameter in 239-byte blocks, in one burst.

The file is read over a :class:`~sitl_bridge.link.transport.Link` with five FTP operations
(mavlink.io ``services/ftp``): OpenFileRO, BurstReadFile, ReadFile for the blocks a burst lost,
TerminateSession, and ResetSessions only when the vehicle still holds a session of ours. It is
decoded by pymavlink's own ``MAVFTP.ftp_param_decode``. pymavlink's MAVFTP client is not used
for the transfer: it drives a pymavlink ``mavfile`` (``recv_match``), polls the wall clock,
blocks in its constructor until a ResetSessions reply or its 3.7 s idle time, and its
``read`` answers None alike for a refusal, a silent vehicle and a transfer with holes, where
the fallback to PARAM_REQUEST_LIST needs to tell a refusal (at once) from silence (a few
request timeouts) and a transfer must not end with a hole.
"""

from __future__ import annotations

import logging
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.mavftp_op import (
    FTP_OP,
    OP_Ack,
    OP_BurstReadFile,
    OP_Nack,
    OP_OpenFileRO,
    OP_ReadFile,
    OP_ResetSessions,
    OP_TerminateSession,
)

from ..errors import InputError, LinkTimeout, ParamFileError, VehicleRefused
from ..link.client import VehicleInfo
from ..link.transport import Link
from .files import ParamFile

__all__ = ["PARAM_FILE", "PARAM_FILE_WITH_DEFAULTS", "BLOCK_BYTES", "AP_TO_MAV_TYPE",
           "DownloadedParams", "decode_param_pck", "read_file", "download_ftp"]

_log = logging.getLogger(__name__)

PARAM_FILE = "@PARAM/param.pck"
PARAM_FILE_WITH_DEFAULTS = PARAM_FILE + "?withdefaults=1"
#: FILE_TRANSFER_PROTOCOL payload: a 12-byte header (seq u16, session, opcode, size,
#: req_opcode, burst_complete, padding, offset u32), then at most 239 data bytes.
_HEADER = struct.Struct("<HBBBBBxI")
PAYLOAD_BYTES = 251
BLOCK_BYTES = PAYLOAD_BYTES - _HEADER.size
#: ArduPilot sends at most this many replies to one BurstReadFile (GCS_FTP.cpp, 4.7: 2000
#: blocks, then the client asks again); their sequence numbers follow the request's.
BURST_MAX_REPLIES = 2000
#: AP_Param type in param.pck -> the MAV_PARAM_TYPE its PARAM_VALUE carries (INT8, INT16,
#: INT32, REAL32: ArduPilot's ``GCS_MAVLINK::mav_param_type``).
AP_TO_MAV_TYPE = {1: 2, 2: 4, 3: 6, 4: 9}
#: ArduPilot's OpenFileRO of param.pck announces this many bytes per parameter (an estimate:
#: ``AP_Filesystem_Param::stat``); used for progress only.
_AP_ESTIMATE_BYTES_PER_PARAM = 12
#: ReadFile requests in flight at most while the blocks a burst lost are read again
#: (ArduPilot queues 5 FTP requests per link; pymavlink's client keeps 5 in flight).
READ_WINDOW = 4
#: FTP NAK error codes (mavlink.io ``services/ftp``, "Error codes").
_ERR_FAIL, _ERR_ERRNO, _ERR_INVALID_SESSION, _ERR_NO_SESSIONS, _ERR_EOF = 1, 2, 4, 5, 6
#: The NAKs of an OpenFileRO while the vehicle holds another session open.
_BUSY = (_ERR_FAIL, _ERR_INVALID_SESSION, _ERR_NO_SESSIONS)
#: ArduPilot gives a silent session's file to another after this long (GCS_FTP.cpp
#: FTP_SESSION_TIMEOUT, 3 s), with a margin, s.
SESSION_TIMEOUT_S = 3.2
_NAK_NAMES = {1: "Fail", 2: "FailErrno", 3: "InvalidDataSize", 4: "InvalidSession",
              5: "NoSessionsAvailable", 6: "EndOfFile", 7: "UnknownCommand", 8: "FileExists",
              9: "FileProtected", 10: "FileNotFound"}
_OP_NAMES = {OP_OpenFileRO: "OpenFileRO", OP_ReadFile: "ReadFile",
             OP_BurstReadFile: "BurstReadFile", OP_TerminateSession: "TerminateSession",
             OP_ResetSessions: "ResetSessions"}


@dataclass
class DownloadedParams(ParamFile):
    """A vehicle's parameters as downloaded (a :class:`~sitl_bridge.params.files.ParamFile`),
    with the way they came and, through MAVFTP, their defaults.

    Attributes
    ----------
    defaults : dict of str to float or None
        Name -> the firmware's default (the stack's units), for every parameter; None when
        the download carried none (PARAM_REQUEST_LIST, or a file without defaults).
    method : str
        "ftp" (``@PARAM/param.pck``) or "list" (PARAM_REQUEST_LIST).
    fallback : str
        Why MAVFTP was not used ("" when it was, or was not asked for).
    """

    defaults: dict[str, float] | None = None
    method: str = "list"
    fallback: str = ""


class _Capture(logging.Handler):
    """The error lines pymavlink's decoder logs (it returns None and logs why)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def decode_param_pck(data: bytes) -> DownloadedParams:
    """Names, MAV_PARAM_TYPEs, values and defaults of a ``param.pck`` file.

    Decoded by pymavlink's ``MAVFTP.ftp_param_decode``; float32 values are exact (a double
    holding the float32), integers exact (an INT32 above 2**24 too, which a PARAM_VALUE's
    float rounds).

    Parameters
    ----------
    data : bytes
        The whole file, header included.

    Returns
    -------
    DownloadedParams
        In file order (the vehicle's parameter index order); ``defaults`` None for a file
        without them (magic 0x671b).

    Raises
    ------
    ParamFileError
        Not a whole param.pck (the reason pymavlink gives), a partial one (fewer parameters
        than the vehicle has), or a name twice.
    """
    from pymavlink.mavftp import MAVFTP

    capture = _Capture()
    root = logging.getLogger()
    root.addHandler(capture)  # also keeps logging.error from configuring the root logger
    try:
        pdata = MAVFTP.ftp_param_decode(bytes(data))
    finally:
        root.removeHandler(capture)
    if pdata is None:
        why = capture.lines[-1] if capture.lines else "not decodable"
        raise ParamFileError(f"{PARAM_FILE}: {why.removeprefix('paramftp: ')}")
    num, total = struct.unpack_from("<HH", data, 2)
    if num != total:
        raise ParamFileError(f"{PARAM_FILE}: {num} of the vehicle's {total} parameters")
    pf = DownloadedParams(method="ftp")
    for raw, value, ptype in pdata.params:
        name = raw.decode()
        if name in pf.values:
            raise ParamFileError(f"{PARAM_FILE}: parameter {name} twice")
        pf.values[name] = float(value)
        pf.types[name] = AP_TO_MAV_TYPE[int(ptype)]
    if pdata.defaults is not None:
        pf.defaults = {raw.decode(): float(value) for raw, value, _t in pdata.defaults}
    return pf


def _nak_text(op: Any) -> str:
    data = bytes(op.payload or b"")
    code = data[0] if data else 0
    text = _NAK_NAMES.get(code, f"error {code}")
    if code == _ERR_ERRNO and len(data) > 1:
        text += f" (errno {data[1]}: {os.strerror(data[1])})"
    return text


class _Client:
    """One MAVFTP session with the vehicle: requests retried with their sequence number
    (the server answers a repeated number with its last reply: an OpenFileRO whose ACK was
    lost is not opened twice), replies matched by sequence number and request opcode."""

    def __init__(self, link: Link, info: VehicleInfo, timeout_s: float, retries: int,
                 on_block: Callable[[], None] | None = None) -> None:
        self.link, self.info = link, info
        self.timeout_s, self.retries = timeout_s, retries
        self.on_block = on_block or (lambda: None)
        # a fresh session and sequence number each time: late replies of an earlier
        # transfer (another session) are not taken for this one's, and a server that still
        # holds our last reply does not answer a request of the same number with it
        self.session = os.urandom(1)[0]
        self.seq = int.from_bytes(os.urandom(2), "little")
        self.refusal = ""

    def _next_seq(self, skip: int = 1) -> int:
        seq, self.seq = self.seq, (self.seq + skip) & 0xFFFF
        return seq

    def send(self, opcode: int, seq: int, size: int = 0, offset: int = 0,
             data: bytes = b"") -> None:
        op = FTP_OP(seq, self.session, opcode, size, 0, 0, offset, bytearray(data))
        payload = bytes(op.pack()).ljust(PAYLOAD_BYTES, b"\x00")
        self.link.send(self.link.mav.file_transfer_protocol_encode(
            0, self.info.sysid, self.info.compid, list(payload)))

    def replies(self, wait_s: float) -> list[Any]:
        """The FTP replies addressed to us within ``wait_s`` (other messages are dropped);
        an ArduPilot that says "FTP disabled" is noted in :attr:`refusal`."""
        lk, out = self.link, []
        for msg, _addr in lk.recv(wait_s):
            if msg.get_srcSystem() != self.info.sysid:
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT" and "FTP disabled" in str(msg.text):
                self.refusal = f"the vehicle says {str(msg.text).strip()!r}"
            if kind != "FILE_TRANSFER_PROTOCOL" or msg.target_system not in (
                    0, lk.source_system) or msg.target_component not in (0, lk.source_component):
                continue
            raw = bytes(msg.payload)
            seq, session, opcode, size, req, burst_complete, offset = _HEADER.unpack_from(raw)
            if session == self.session:
                out.append(FTP_OP(seq, session, opcode, size, req, burst_complete, offset,
                                  bytearray(raw[_HEADER.size:_HEADER.size + min(size,
                                                                                BLOCK_BYTES)])))
        return out

    def request(self, opcode: int, size: int = 0, offset: int = 0, data: bytes = b"",
                tries: int | None = None) -> Any:
        """Send until the reply (ACK or NAK) comes; returns it.

        Raises
        ------
        LinkTimeout
            No reply after ``tries`` (default :attr:`retries`) sends.
        VehicleRefused
            The vehicle said its FTP is disabled.
        """
        seq = self._next_seq()
        want = (seq + 1) & 0xFFFF
        n = tries or self.retries
        for _ in range(n):
            self.send(opcode, seq, size, offset, data)
            deadline = self.link.clock() + self.timeout_s
            while (left := deadline - self.link.clock()) > 0:
                for op in self.replies(min(left, 0.05)):
                    if op.req_opcode == opcode and op.seq == want:
                        return op
                if self.refusal:
                    raise VehicleRefused(f"MAVFTP: {self.refusal}")
        raise LinkTimeout(f"MAVFTP {_OP_NAMES[opcode]}: no answer after {n} tries of "
                          f"{self.timeout_s:g} s")

    def open(self, path: str, tries: int | None) -> int:
        """Open ``path`` for reading; returns the size the vehicle announces (bytes)."""
        name = path.encode("ascii")
        op = self.request(OP_OpenFileRO, len(name), data=name, tries=tries)
        for attempt in range(2):
            if op.opcode != OP_Nack or not op.payload or op.payload[0] not in _BUSY:
                break
            # a session still open on the vehicle: ours from a run that ended mid-transfer
            # (ResetSessions closes it), or another's, which an ArduPilot of one FTP session
            # (the 4.7.0-dev SITL here) frees only after 3 s without traffic (its
            # ResetSessions spares other sessions)
            self.request(OP_ResetSessions, tries=tries)
            if attempt:
                time.sleep(SESSION_TIMEOUT_S)
            op = self.request(OP_OpenFileRO, len(name), data=name, tries=tries)
        if op.opcode != OP_Ack:
            raise VehicleRefused(f"MAVFTP OpenFileRO {path}: {_nak_text(op)}")
        return int.from_bytes(bytes(op.payload[:4]), "little") if op.size >= 4 else 0

    def close(self) -> None:
        """TerminateSession, three tries; a vehicle that does not answer frees the session
        itself (ArduPilot: after 3 s for a new client, 20 s at most)."""
        try:
            self.request(OP_TerminateSession, tries=min(3, self.retries))
        except (LinkTimeout, VehicleRefused) as exc:
            _log.info("MAVFTP session not closed: %s", exc)

    def burst(self, offset: int, block: int, chunks: dict[int, bytes]) -> int | None:
        """One BurstReadFile from ``offset`` into ``chunks``, sent again while nothing comes;
        returns the file's size when it learnt it (a short block, or an end of file at
        ``offset`` itself)."""
        for _ in range(self.retries):
            seq = self._next_seq(BURST_MAX_REPLIES + 2)  # past every reply of this burst
            self.send(OP_BurstReadFile, seq, block, offset)
            got, end = self._collect(seq, offset, block, chunks)
            if got:
                return end
        raise LinkTimeout(f"MAVFTP BurstReadFile at {offset}: no answer after "
                          f"{self.retries} tries of {self.timeout_s:g} s")

    def _collect(self, seq: int, offset: int, block: int, chunks: dict[int, bytes]
                 ) -> tuple[bool, int | None]:
        """The replies of the burst sent as ``seq``, until its last block, its end of file
        or ``2 * timeout_s`` of silence."""
        got, end = False, None
        deadline = self.link.clock() + self.timeout_s
        while self.link.clock() < deadline:
            for op in self.replies(0.05):
                k = (op.seq - seq - 1) & 0xFFFF  # which reply of the burst
                if op.req_opcode != OP_BurstReadFile or k > BURST_MAX_REPLIES:
                    continue  # a late reply of an earlier request
                got = True
                deadline = self.link.clock() + 2 * self.timeout_s
                if op.opcode == OP_Ack:
                    chunks[op.offset] = bytes(op.payload[:op.size])
                    self.on_block()
                    if op.size < block:
                        end = op.offset + op.size
                    if op.burst_complete:
                        return got, end
                elif op.payload and op.payload[0] == _ERR_EOF:
                    return got, (offset if k == 0 else end)
                else:
                    raise VehicleRefused(f"MAVFTP BurstReadFile at {offset}: {_nak_text(op)}")
        return got, end

    def read_blocks(self, offsets: list[int], block: int, chunks: dict[int, bytes]
                    ) -> int | None:
        """ReadFile of one block at each of ``offsets`` into ``chunks``, up to
        :data:`READ_WINDOW` of them in flight, each retried with its sequence number;
        returns the first offset that was the end of the file (None: none was)."""
        todo, eof = list(reversed(offsets)), None
        pending: dict[int, _Pending] = {}  # by the sequence number of the reply
        while todo or pending:
            while todo and len(pending) < READ_WINDOW:
                pending[(self._next_seq() + 1) & 0xFFFF] = _Pending(todo.pop())
            now = self.link.clock()
            for want, p in pending.items():
                if p.tries and now - p.sent_s < self.timeout_s:
                    continue
                if p.tries >= self.retries:
                    raise LinkTimeout(f"MAVFTP ReadFile at {p.offset}: no answer after "
                                      f"{self.retries} tries of {self.timeout_s:g} s")
                self.send(OP_ReadFile, (want - 1) & 0xFFFF, block, p.offset)
                p.tries, p.sent_s = p.tries + 1, now
            for op in self.replies(0.02):
                got = pending.pop(op.seq) if op.req_opcode == OP_ReadFile and \
                    op.seq in pending else None
                if got is None:
                    continue
                if op.opcode == OP_Ack and op.size:
                    chunks[got.offset] = bytes(op.payload[:op.size])
                    self.on_block()
                elif op.opcode == OP_Ack or (op.payload and op.payload[0] == _ERR_EOF):
                    eof = got.offset if eof is None else min(eof, got.offset)
                else:
                    raise VehicleRefused(f"MAVFTP ReadFile at {got.offset}: {_nak_text(op)}")
        return eof


@dataclass
class _Pending:
    """A ReadFile in flight."""

    offset: int
    tries: int = 0
    sent_s: float = 0.0


def _contiguous(chunks: dict[int, bytes], start: int = 0) -> int:
    """The end of the data held without a hole from ``start``."""
    pos = start
    while chunks.get(pos):
        pos += len(chunks[pos])
    return pos


def _fill(client: _Client, chunks: dict[int, bytes], block: int, end: int | None) -> int | None:
    """Read every block missing below ``end`` (or below the last block held); returns the
    file's size when known."""
    hi = end if end is not None else max((o + len(c) for o, c in chunks.items()), default=0)
    holes, pos = [], 0
    while pos < hi:
        held = chunks.get(pos)
        if not held:
            holes.append(pos)
        pos += len(held) if held else block
    eof = client.read_blocks(holes, block, chunks) if holes else None
    if eof is not None:
        return eof
    short = [o + len(c) for o, c in chunks.items() if len(c) < block]
    return min(short) if short else end


def read_file(link: Link, info: VehicleInfo, path: str, *, timeout_s: float, retries: int,
              open_tries: int | None = None, block_bytes: int = BLOCK_BYTES,
              progress: Callable[[int, int], None] | None = None) -> bytes:
    """A whole file from the vehicle's MAVFTP server: burst reads, the lost blocks read again.

    Parameters
    ----------
    link : Link
        The link to the vehicle.
    info : VehicleInfo
        The vehicle (from :func:`~sitl_bridge.link.client.identify`).
    path : str
        The file (``@PARAM/param.pck``...).
    timeout_s : float
        Wait for a reply, s; a burst ends after twice this without a block.
    retries : int
        Tries per request, and bursts that bring nothing new before the link is declared
        dead.
    open_tries : int, optional
        Tries of the first request (OpenFileRO), default ``retries``: fewer when the caller
        falls back to another method on silence.
    block_bytes : int
        Data bytes per FTP packet, 1-239 (ArduPilot advises 110 on SiK radios); every read of
        one file uses the same size (param.pck requires it).
    progress : callable, optional
        Called with (bytes received, bytes the vehicle announced when it opened the file).

    Returns
    -------
    bytes
        The file.

    Raises
    ------
    VehicleRefused
        The vehicle refused (a NAK: no such file, FTP not supported) or said FTP is disabled.
    LinkTimeout
        It stopped answering.
    """
    if not 1 <= block_bytes <= BLOCK_BYTES:
        raise InputError(f"block_bytes {block_bytes}: 1-{BLOCK_BYTES}")
    chunks: dict[int, bytes] = {}
    announced = 0

    def on_block() -> None:
        if progress is not None:
            progress(sum(map(len, chunks.values())), announced)

    client = _Client(link, info, timeout_s, retries, on_block)
    announced = client.open(path, open_tries)
    try:
        end: int | None = None
        stalls = 0
        while end is None or _contiguous(chunks) < end:
            held = sum(map(len, chunks.values()))
            learnt = client.burst(_contiguous(chunks), block_bytes, chunks)
            end = learnt if learnt is not None else end
            end = _fill(client, chunks, block_bytes, end)
            stalls = 0 if sum(map(len, chunks.values())) > held else stalls + 1
            if stalls > retries:
                raise LinkTimeout(f"MAVFTP {path}: {retries} bursts brought nothing new")
    finally:
        client.close()
    parts, pos = [], 0
    while pos < end:
        parts.append(chunks[pos])
        pos += len(chunks[pos])
    return b"".join(parts)[:end]


def download_ftp(link: Link, info: VehicleInfo, *, with_defaults: bool = True,
                 timeout_s: float, retries: int, open_tries: int | None = None,
                 block_bytes: int = BLOCK_BYTES,
                 progress: Callable[[int, int], None] | None = None) -> DownloadedParams:
    """Every parameter of an ArduPilot through MAVFTP (``@PARAM/param.pck``).

    Parameters
    ----------
    link : Link
        The link to the vehicle.
    info : VehicleInfo
        The vehicle.
    with_defaults : bool
        Ask for the defaults too (``?withdefaults=1``; a firmware built without them sends
        none: ``defaults`` is then None).
    timeout_s, retries, open_tries, block_bytes : float, int, int, int
        As :func:`read_file`.
    progress : callable, optional
        Called with (parameters received, parameters the vehicle has): estimated from the
        bytes received until the file is whole.

    Returns
    -------
    DownloadedParams
        ``method`` "ftp", with the vehicle's ids.

    Raises
    ------
    VehicleRefused
        The vehicle refused the file, or sent one that does not decode.
    LinkTimeout
        It stopped answering.
    """
    def on_bytes(got: int, announced: int) -> None:
        total = announced // _AP_ESTIMATE_BYTES_PER_PARAM
        if progress is not None and total:
            progress(min(total - 1, got // _AP_ESTIMATE_BYTES_PER_PARAM), total)

    path = PARAM_FILE_WITH_DEFAULTS if with_defaults else PARAM_FILE
    data = read_file(link, info, path, timeout_s=timeout_s, retries=retries,
                     open_tries=open_tries, block_bytes=block_bytes, progress=on_bytes)
    try:
        pf = decode_param_pck(data)
    except ParamFileError as exc:
        raise VehicleRefused(f"MAVFTP: the vehicle's {exc}") from None
    pf.sysid, pf.compid = info.sysid, info.compid
    if progress is not None:
        progress(len(pf.values), len(pf.values))
    return pf

