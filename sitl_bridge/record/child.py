"""Recording in a child process: the streamer forwards bytes, the child writes the MCAP.

In lockstep the vehicle and the streamer take turns on one core; JSON encoding and MCAP
writing then run on the other core instead of lengthening every turn. The streamer sends
framed records down a pipe (``kind`` u8, ``log_ns`` u64, ``length`` u32, payload): raw
MAVLink frames as received or sent (decoded in the child by pymavlink), seven packed
doubles for a state or a torque setpoint, and JSON for an event. The child writes them with
:class:`sitl_bridge.record.writer.Recorder`, flushing a chunk at least every second; the records of
every lockstep period (those two frames, state, torque, excitation) with JSON built from a
template, the same bytes as the recorder's own encoding.

The streamer never waits for a busy child (still importing, or outrun by a lockstep flight):
it hands the pipe what fits every 50 ms and keeps the rest (up to 16 MiB) until the child
catches up, at the latest when the recording closes. A streamer killed with SIGKILL loses
what it still held (in a real-time flight, the last 50 ms).

If the streamer ends (even by SIGKILL), the child reads to the end of the pipe and finishes
the file cleanly. Killed together (the same process group), the file is truncated at the
last chunk on disk and ``check-log`` recovers it.

If writing fails (a full disk: ENOSPC, or a file size limit: EFBIG), the child stops, says
why on its stdout and exits; the client's next hand-over to the pipe raises
:class:`~sitl_bridge.errors.RecordingError` with that reason. The file keeps every chunk
written before the failure and reads as a truncated recording.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from ..errors import RecordingError
from ..link.lean import Attitude, SetActuatorControlTarget, decode_frame
from ..link.transport import mavlink
from ..procs import away_from_us
from .writer import STATE_FIELDS, TORQUE_FIELDS, Recorder

__all__ = ["RecorderClient", "main", "HEADER", "PIPE_FLUSH_S", "read_exact", "write_record",
           "grow_pipe"]

HEADER = struct.Struct("<BQI")
_SEVEN = struct.Struct("<7d")  # vehicle time and six floats: state or torque setpoint
#: A state record and a torque record (and an excitation record), headers included.
_STATE_TORQUE = struct.Struct("<BQI7dBQI7d")
_STATE_TORQUE_KICK = struct.Struct("<BQI7dBQI7dBQI7d")
KIND_START, KIND_RX, KIND_TX, KIND_STATE, KIND_TORQUE, KIND_EVENT, KIND_EXCITATION = range(7)
#: The client hands its buffer to the pipe at least this often, s.
PIPE_FLUSH_S = 0.05
_PIPE_BYTES = 1 << 20
#: Records the client holds for a busy child before it waits for it, bytes (about 4 min of
#: lockstep flight; the child writes them in seconds once it catches up).
_BACKLOG_BYTES = 16 << 20
#: At most this much of the backlog per write (a pipe holds 1 MiB at most), bytes.
_WRITE_BYTES = 1 << 18


def grow_pipe(fd: int) -> None:
    """A 1 MiB pipe (Linux F_SETPIPE_SZ) absorbs the child's pauses to compress a chunk."""
    try:
        import fcntl

        fcntl.fcntl(fd, 1031, _PIPE_BYTES)  # F_SETPIPE_SZ
    except (ImportError, OSError):
        pass


class RecordForwarder:
    """What a streamer records, as records on a pipe: the methods of
    :class:`~sitl_bridge.record.writer.Recorder`, over a subclass's ``_send_framed(data, records)``
    (records already framed: header and payload)."""

    def _send_framed(self, data: bytes, records: int) -> None:
        raise NotImplementedError

    def _send(self, kind: int, payload: bytes) -> None:
        self._send_framed(HEADER.pack(kind, time.time_ns(), len(payload)) + payload, 1)

    def mavlink(self, msg: Any, direction: str) -> None:
        """Forward one MAVLink frame (as packed or received)."""
        buf = msg.get_msgbuf()
        if buf:
            self._send(KIND_RX if direction == "rx" else KIND_TX, bytes(buf))

    def state(self, t_vehicle_s: float, x: tuple[float, ...]) -> None:
        """Forward a state sample."""
        self._send(KIND_STATE, _SEVEN.pack(t_vehicle_s, *x))

    def torque(self, t_vehicle_s: float, torque_nm: tuple[float, float, float],
               normalized: tuple[float, float, float]) -> None:
        """Forward a torque setpoint."""
        self._send(KIND_TORQUE, _SEVEN.pack(t_vehicle_s, *torque_nm, *normalized))

    def excitation(self, t_vehicle_s: float, torque_nm: tuple[float, float, float],
                   normalized: tuple[float, float, float]) -> None:
        """Forward the known excitation inside a torque setpoint."""
        self._send(KIND_EXCITATION, _SEVEN.pack(t_vehicle_s, *torque_nm, *normalized))

    def event(self, text: str, level: str = "info", name: str = "sitl-bridge",
              t_vehicle_s: float | None = None) -> None:
        """Forward an event line."""
        self._send(KIND_EVENT, json.dumps([text, level, name, t_vehicle_s]).encode())

    def control(self, t_vehicle_s: float, x: tuple[float, ...],
                torque_nm: tuple[float, float, float], normalized: tuple[float, float, float],
                kick_nm: tuple[float, float, float] | None = None,
                kick_normalized: tuple[float, float, float] | None = None) -> None:
        """Forward one control period: the state it used, the torque setpoint it sent and
        (``kick_nm``) the excitation inside that setpoint. The same records as
        :meth:`state`, :meth:`torque` and :meth:`excitation`, with one log time, packed and
        handed over in one go (the lockstep hot path)."""
        ns = time.time_ns()
        if kick_nm is None or kick_normalized is None:
            self._send_framed(_STATE_TORQUE.pack(
                KIND_STATE, ns, _SEVEN.size, t_vehicle_s, *x,
                KIND_TORQUE, ns, _SEVEN.size, t_vehicle_s, *torque_nm, *normalized), 2)
        else:
            self._send_framed(_STATE_TORQUE_KICK.pack(
                KIND_STATE, ns, _SEVEN.size, t_vehicle_s, *x,
                KIND_TORQUE, ns, _SEVEN.size, t_vehicle_s, *torque_nm, *normalized,
                KIND_EXCITATION, ns, _SEVEN.size, t_vehicle_s, *kick_nm, *kick_normalized), 3)


class RecorderClient(RecordForwarder):
    """The streamer's side: same methods as :class:`~sitl_bridge.record.writer.Recorder`."""

    def __init__(self, path: str | Path, *, design_doc: Mapping[str, Any] | None = None,
                 metadata: Mapping[str, str] | None = None, flush_interval_s: float = 1.0
                 ) -> None:
        self.path = Path(path)
        self.count = 0
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_bridge.record.child", str(self.path),
             str(flush_interval_s)], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert self._proc.stdin is not None
        away_from_us(self._proc.pid)
        grow_pipe(self._proc.stdin.fileno())
        self._pipe: IO[bytes] = self._proc.stdin
        self._fd = self._pipe.fileno()
        os.set_blocking(self._fd, False)  # a full pipe never stalls the flight: see _drain
        self._backlog = bytearray()
        self._sent = 0  # bytes at the backlog's head already in the pipe
        self._last_flush = time.monotonic()
        self._send(KIND_START, json.dumps({"design": design_doc,
                                           "metadata": dict(metadata or {})}).encode())

    def _send_framed(self, data: bytes, records: int) -> None:
        if self._pipe.closed:
            raise self._failure()
        backlog = self._backlog
        backlog += data
        self.count += records
        now = time.monotonic()
        waiting = len(backlog) - self._sent
        if now - self._last_flush >= PIPE_FLUSH_S or waiting >= _BACKLOG_BYTES:
            self._drain(block=waiting >= _BACKLOG_BYTES)
            self._last_flush = now

    def _drain(self, *, block: bool) -> None:
        """Hand the backlog to the pipe: as much as it takes now (``block``: all of it).

        While the child is busy (a lockstep flight outruns its JSON encoding, or it is
        still importing) the records wait here instead of stalling the streamer; past
        :data:`_BACKLOG_BYTES` the streamer waits for the child after all.
        """
        backlog = self._backlog
        while self._sent < len(backlog):
            try:
                n = os.write(self._fd, backlog[self._sent:self._sent + _WRITE_BYTES])
            except BlockingIOError:
                if not block:
                    break
                select.select([], [self._fd], [], 1.0)
                continue
            except OSError:  # EPIPE: the child stopped
                raise self._failure() from None
            self._sent += n
        if self._sent == len(backlog):
            backlog.clear()
            self._sent = 0
        elif self._sent > len(backlog) // 2:  # compact now and then, not on every write
            del backlog[:self._sent]
            self._sent = 0

    def _failure(self) -> RecordingError:
        """The child's reason for stopping, as an error (the child has exited or will)."""
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
        assert self._proc.stdout is not None
        reason = self._proc.stdout.read().decode(errors="replace").strip()
        try:
            self._pipe.close()
        except BrokenPipeError:
            pass
        return RecordingError(f"recording to {self.path} failed: "
                              f"{reason or f'recorder exited with {self._proc.returncode}'}; "
                              f"the file is readable up to its last complete chunk")

    def close(self) -> None:
        """End the pipe and wait for the child to finish the file."""
        if self._pipe.closed:
            return
        self._drain(block=True)
        try:
            self._pipe.close()
        except BrokenPipeError:
            pass
        self._proc.wait(timeout=60)
        if self._proc.stdout is not None:
            self._proc.stdout.close()


def read_exact(src: IO[bytes], n: int) -> bytes | None:
    buf = src.read(n)
    return buf if buf is not None and len(buf) == n else None


def main(argv: list[str] | None = None) -> int:
    """Child entry point: ``python -m sitl_bridge.record.child PATH FLUSH_S``."""
    args = sys.argv[1:] if argv is None else argv
    path, flush_s = Path(args[0]), float(args[1])
    # the streamer decides when the flight ends: it closes the pipe, even on Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if hasattr(signal, "SIGXFSZ"):  # a file size limit is a write error, not a kill
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    src = sys.stdin.buffer
    head = read_exact(src, HEADER.size)
    if head is None:
        return 1
    _kind, _t, n = HEADER.unpack(head)
    start = json.loads(read_exact(src, n) or b"{}")
    try:
        rec = Recorder(path, design_doc=start.get("design"), metadata=start.get("metadata"),
                       flush_interval_s=flush_s)
    except OSError as exc:
        sys.stdout.write(f"cannot write {path}: {exc.strerror or exc}\n")
        return 3
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        _copy(src, rec, parser)
        rec.close()
    except OSError as exc:
        written = path.stat().st_size if path.exists() else 0
        sys.stdout.write(f"{exc.strerror or exc} after {written} bytes\n")
        return 3
    return 0


#: How much of the pipe the child takes per read, bytes.
_READ_BYTES = 1 << 16


def _copy(src: IO[bytes], rec: Recorder, parser: Any) -> None:
    """Write every record of the pipe until it ends (a record cut short by the end of the
    pipe is left out). The pipe is read in blocks of up to :data:`_READ_BYTES`."""
    fast = _HotRecords(rec)
    buf = b""
    pos = 0
    head_size = HEADER.size
    unpack_head = HEADER.unpack_from
    read = getattr(src, "read1", src.read)
    while True:
        block = read(_READ_BYTES)
        if not block:
            break
        buf = buf[pos:] + block if pos < len(buf) else block
        pos = 0
        end = len(buf)
        while end - pos >= head_size:
            kind, log_ns, n = unpack_head(buf, pos)
            stop = pos + head_size + n
            if stop > end:
                break
            payload = buf[pos + head_size:stop]
            pos = stop
            try:
                if not fast.record(kind, log_ns, payload):
                    write_record(rec, parser, kind, log_ns, payload)
            except (mavlink.MAVError, struct.error, ValueError, TypeError, OverflowError):
                continue  # a frame that cannot be represented is left out, not fatal


class _HotRecords:
    """The records of every lockstep period (ATTITUDE and SET_ACTUATOR_CONTROL_TARGET frames,
    state, torque setpoint, excitation) written with JSON built from a template: the same
    bytes as :class:`~sitl_bridge.record.writer.Recorder`'s ``json.dumps`` of the same dict (floats
    as ``repr``, the same key order), at a fraction of the cost. Anything else, the first
    record of each topic (which registers its channel) and any record with a non-finite
    value go the ordinary way: :meth:`record` returns False for them."""

    _STATE = ("{" + ",".join(f'"{f}":%r' for f in (*STATE_FIELDS, "t_vehicle_s")) + "}")
    _TORQUE = ("{" + ",".join(f'"{f}":%r' for f in (*TORQUE_FIELDS, "t_vehicle_s")) + "}")
    _ATT = ('{"mavpackettype":"ATTITUDE","time_boot_ms":%d,' + ",".join(
        f'"{f}":%r' for f in Attitude._fields[1:]) + ',"direction":"%s"}')
    _SET = ('{"mavpackettype":"SET_ACTUATOR_CONTROL_TARGET","time_usec":%d,"group_mlx":%d,'
            '"target_system":%d,"target_component":%d,"controls":[' + ",".join(["%r"] * 8)
            + '],"direction":"%s"}')

    def __init__(self, rec: Recorder) -> None:
        self._rec = rec
        self._write = rec._write
        self._att_id = Attitude._msgid
        self._set_id = SetActuatorControlTarget._msgid
        self._topics = {KIND_STATE: "/state", KIND_TORQUE: "/torque_setpoint",
                        KIND_EXCITATION: "/excitation"}

    def record(self, kind: int, log_ns: int, payload: bytes) -> bool:
        """Write one record if it is a hot one with finite values; False: not written."""
        if kind >= KIND_STATE:
            topic = self._topics.get(kind)
            cid = self._rec._channels.get(topic) if topic else None
            if cid is None or len(payload) != _SEVEN.size:
                return False
            v = _SEVEN.unpack(payload)
            if not math.isfinite(sum(v)):
                return False
            text = (self._STATE % (*v[1:], v[0])) if kind == KIND_STATE else \
                (self._TORQUE % (*v[1:], v[0]))
            self._write(cid, log_ns, text.encode(), int(v[0] * 1e9))
            return True
        if kind not in (KIND_RX, KIND_TX):
            return False
        msg: Any = decode_frame(payload)  # ATTITUDE or SET_ACTUATOR_CONTROL_TARGET fields
        if msg is None:
            return False
        direction = "rx" if kind == KIND_RX else "tx"
        if msg._msgid == self._att_id:
            cid = self._rec._channels.get("/mavlink/ATTITUDE")
            f = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                 msg.yawspeed)
            if cid is None or not math.isfinite(sum(f)):
                return False
            ms = msg.time_boot_ms
            text = self._ATT % (ms, *f, direction)
            pub = ms * 1_000_000 if ms else log_ns
        else:
            cid = self._rec._channels.get("/mavlink/SET_ACTUATOR_CONTROL_TARGET")
            c = msg.controls
            if cid is None or not math.isfinite(sum(c)):
                return False
            us = msg.time_usec
            text = self._SET % (us, msg.group_mlx, msg.target_system,
                                msg.target_component, *c, direction)
            pub = us * 1000 if us else log_ns
        if not 0 <= pub < 1 << 64:  # as Recorder.mavlink: a hostile time field
            pub = log_ns
        self._write(cid, log_ns, text.encode(), pub)
        return True


def write_record(rec: Recorder, parser: Any, kind: int, log_ns: int, payload: bytes) -> None:
    """Write one record of the pipe."""
    if kind in (KIND_RX, KIND_TX):
        # the hot messages (ATTITUDE, setpoints) decode leanly, the same fields; others and
        # anything unsound go to pymavlink
        msg = decode_frame(payload) or parser.decode(bytearray(payload))
        rec.mavlink(msg, "rx" if kind == KIND_RX else "tx", log_ns)
    elif kind == KIND_STATE:
        v = _SEVEN.unpack(payload)
        rec.state(v[0], v[1:], log_ns)
    elif kind == KIND_TORQUE:
        v = _SEVEN.unpack(payload)
        rec.torque(v[0], v[1:4], v[4:7], log_ns)
    elif kind == KIND_EXCITATION:
        v = _SEVEN.unpack(payload)
        rec.torque(v[0], v[1:4], v[4:7], log_ns, topic="/excitation")
    elif kind == KIND_EVENT:
        text, level, name, t_v = json.loads(payload)
        rec.event(text, level, name, t_v, log_ns)


if __name__ == "__main__":
    raise SystemExit(main())
