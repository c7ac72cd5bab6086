"""The format of a flight log, from its first bytes (never from its file name).

=============  ==========================================================================
format         how it is recognised
=============  ==========================================================================
``mcap``       the MCAP magic ``89 'MCAP0' 0D 0A``
``ulog``       the ULog magic ``'ULog' 01 12 35`` (then the file version byte)
``dataflash``  ``A3 95`` and a FMT record (message type 0x80) first, as ArduPilot writes
``tlog``       an 8-byte big-endian microsecond timestamp followed by MAVLink frames
               (``FE`` v1 or ``FD`` v2 start bytes) whose lengths chain to the next record
=============  ==========================================================================

Anything else raises :class:`LogFormatError` naming the file and what its first bytes are.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Literal

from ..errors import LogFormatError

__all__ = ["LogFormat", "LogFormatError", "detect_format", "FORMAT_NAMES"]

LogFormat = Literal["mcap", "ulog", "dataflash", "tlog"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_HEAD = b"\xa3\x95"
#: DataFlash message type of the FMT record every log starts with.
DATAFLASH_FMT_TYPE = 0x80
#: How many tlog records must chain for the file to count as a tlog.
TLOG_FRAMES_CHECKED = 3
#: Human names, for messages.
FORMAT_NAMES = {"mcap": "MCAP", "ulog": "PX4 ULog", "dataflash": "ArduPilot DataFlash",
                "tlog": "MAVLink tlog"}
_HEAD_BYTES = 4096


def _mavlink_frame_len(buf: bytes, i: int) -> int | None:
    """Length of the MAVLink frame starting at ``buf[i]``, or None when none starts there."""
    if i + 2 > len(buf):
        return None
    stx, plen = buf[i], buf[i + 1]
    if stx == 0xFE:
        return plen + 8
    if stx == 0xFD:
        if i + 3 > len(buf):
            return None
        signed = buf[i + 2] & 0x01
        return plen + 12 + (13 if signed else 0)
    return None


def _looks_like_tlog(head: bytes, size: int) -> bool:
    i = 0
    frames = 0
    while frames < TLOG_FRAMES_CHECKED and i + 8 < len(head):
        n = _mavlink_frame_len(head, i + 8)
        if n is None:
            return False
        i += 8 + n
        frames += 1
        if i >= size:  # a short file whose every record chained to its end
            return True
    return frames >= TLOG_FRAMES_CHECKED or (frames > 0 and i >= size)


def _describe(head: bytes) -> str:
    if not head:
        return "the file is empty"
    shown = head[:8]
    text = "".join(chr(c) if 32 <= c < 127 else "." for c in shown)
    return f"first bytes {shown.hex(' ')} ({text!r})"


def detect_format(path: str | Path) -> LogFormat:
    """Which flight-log format ``path`` holds, by its content.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    str
        ``"mcap"``, ``"ulog"``, ``"dataflash"`` or ``"tlog"``.

    Raises
    ------
    LogFormatError
        The file cannot be read, or it is none of these (the message says what was seen).
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            head = fh.read(_HEAD_BYTES)
        size = p.stat().st_size
    except OSError as exc:
        raise LogFormatError(f"{p}: cannot read: {exc.strerror}") from None
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_HEAD) and len(head) > 2 and head[2] == DATAFLASH_FMT_TYPE:
        return "dataflash"
    if len(head) >= 8 + 8 and _looks_like_tlog(head, size):
        (t_us,) = struct.unpack(">Q", head[:8])
        if t_us > 0:
            return "tlog"
    raise LogFormatError(f"{p}: not an MCAP file (nor a PX4 ULog, ArduPilot DataFlash log or "
                         f"MAVLink tlog): {_describe(head)}")
