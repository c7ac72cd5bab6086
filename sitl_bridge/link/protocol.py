"""Replies ground-station tools rely on (pure: a request in, a reply message out).

PING and TIMESYNC echoes, a MAVLink-FTP NAK (so a GCS that asks for the parameter file over
FTP falls back to PARAM_REQUEST_LIST at once), and the legacy REQUEST_DATA_STREAM mapped onto
message intervals.
"""

from __future__ import annotations

from typing import Any

from .transport import mavlink

__all__ = ["ping_reply", "timesync_reply", "ftp_nak", "data_stream_intervals",
           "FTP_NAK", "FTP_ERR_UNKNOWN_COMMAND", "FTP_ERR_FILE_NOT_FOUND"]

#: MAVLink-FTP opcodes and error codes (FILE_TRANSFER_PROTOCOL payload).
FTP_NAK = 129
FTP_ERR_FAIL = 1
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10
_FTP_OPEN_FILE_RO = 4
_FTP_LIST_DIR = 3
#: REQUEST_DATA_STREAM stream ids -> our telemetry.
_STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: ("HIGHRES_IMU",),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "SYSTEM_TIME"),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: ("ACTUATOR_CONTROL_TARGET",),
    mavlink.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "ATTITUDE_QUATERNION"),
}


def ping_reply(mav: Any, msg: Any) -> Any:
    """PING answered to its sender with the same time and sequence (a response, not a request)."""
    return mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())


def timesync_reply(mav: Any, msg: Any, now_ns: int) -> Any | None:
    """TIMESYNC request (tc1 == 0) answered with our time in tc1 and theirs in ts1."""
    if msg.tc1 != 0:
        return None
    return mav.timesync_encode(now_ns, msg.ts1)


def ftp_nak(mav: Any, msg: Any) -> Any:
    """A NAK for any FTP request: no file system here (the parameter file included)."""
    payload = bytes(msg.payload)
    seq = int.from_bytes(payload[0:2], "little")
    session, opcode = payload[2], payload[3]
    err = FTP_ERR_FILE_NOT_FOUND if opcode in (_FTP_OPEN_FILE_RO, _FTP_LIST_DIR) else \
        FTP_ERR_UNKNOWN_COMMAND
    reply = bytearray(251)
    reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
    reply[2] = session
    reply[3] = FTP_NAK
    reply[4] = 1  # data size
    reply[5] = opcode  # req_opcode
    reply[12] = err
    return mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                             list(reply))


def data_stream_intervals(msg: Any, known: tuple[str, ...]) -> dict[str, float]:
    """Message intervals (s; 0 = off) that a REQUEST_DATA_STREAM asks for."""
    rate = float(msg.req_message_rate)
    interval = 0.0 if (not msg.start_stop or rate <= 0) else 1.0 / rate
    if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
        names: tuple[str, ...] = tuple(n for n in known if n != "HEARTBEAT")
    else:
        names = _STREAMS.get(int(msg.req_stream_id), ())
    return {n: interval for n in names if n in known}
