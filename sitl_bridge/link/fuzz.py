"""Hostile MAVLink input, seeded: what a vehicle or a streamer must survive on its port.

:func:`hostile_frames` yields ``(kind, bytes)`` pairs drawn from a seeded generator, so a
fuzzing run can be repeated exactly. Each frame is one of:

``random``
    random bytes, 1-280 of them, sometimes starting with a MAVLink magic byte;
``truncated``
    a valid frame cut short;
``bad_crc``
    a valid frame with a byte of its payload or checksum changed;
``bitflip``
    a valid frame with 1-4 random bits flipped anywhere;
``mavlink1``
    a valid MAVLink 1 frame of a message the target handles;
``other_system``
    a valid frame addressed to another system, or from an unexpected one;
``unknown_id``
    a MAVLink 2 frame with a message id no dialect here knows;
``hostile_values``
    a valid frame (correct checksum) of a message the target handles, its fields NaN,
    infinite, huge, out-of-range enums or invalid UTF-8;
``bad_signature``
    a frame flagged as signed with a random signature.

Frames are built with pymavlink (packing and checksums are its); only the mutations are here.
Real parameter names are only ever sent with values that must be refused, so fuzzing does not
retune the target, and valid setpoints are never generated (every setpoint here is out of
range or not finite), so none may reach the physics.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from .transport import mavlink

__all__ = ["KINDS", "hostile_frames", "VEHICLE_MESSAGES", "GROUND_MESSAGES"]

KINDS = ("random", "truncated", "bad_crc", "bitflip", "mavlink1", "other_system",
         "unknown_id", "hostile_values", "bad_signature")
#: Messages a vehicle acts on (what a streamer or a GCS sends it).
VEHICLE_MESSAGES = ("SET_ACTUATOR_CONTROL_TARGET", "COMMAND_LONG", "COMMAND_INT", "PARAM_SET",
                    "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "REQUEST_DATA_STREAM", "PING",
                    "TIMESYNC", "FILE_TRANSFER_PROTOCOL", "HEARTBEAT", "SYSTEM_TIME")
#: Messages a ground tool acts on (what a vehicle sends it).
GROUND_MESSAGES = ("ATTITUDE", "HEARTBEAT", "COMMAND_ACK", "PARAM_VALUE", "STATUSTEXT",
                   "SYS_STATUS", "ATTITUDE_QUATERNION", "SYSTEM_TIME", "HIGHRES_IMU")
_HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 3.0e38, -3.0e38, 1e-45, -0.0, 1.0001,
                   -1.0001, 2.0, 1e9)
_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
               "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
               "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-(2**63), 2**63 - 1)}
_KNOWN_IDS = frozenset(mavlink.mavlink_map)
_REAL_PARAMS = ("MC_ROLL_P", "MC_ROLLRATE_P", "MC_ROLLRATE_K", "SIM_WDOG_S", "SIM_CTRL_HZ",
                "SIM_NOISE_ATT", "SIM_NOISE_GYR", "ATC_ANG_RLL_P", "MC_YAWRATE_K")
_COMMANDS = (400, 511, 512, 520, 31010, 176, 246, 0, 65535)


def _message_class(name: str) -> Any:
    return getattr(mavlink, f"MAVLink_{name.lower()}_message")


_SETPOINT = _message_class("SET_ACTUATOR_CONTROL_TARGET")


def _hostile_value(rng: np.random.Generator, ftype: str, field: str) -> Any:
    if ftype in ("float", "double"):
        return float(_HOSTILE_FLOATS[rng.integers(len(_HOSTILE_FLOATS))])
    lo, hi = _INT_RANGES[ftype]
    if field in ("target_system",):
        return int(rng.choice([0, 1]))  # the target's own: the values must be refused
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 else np.int64))


def _field_values(rng: np.random.Generator, cls: Any, hostile: bool,
                  target_system: int) -> list[Any]:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    values: list[Any] = []
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = lengths[fname]
        if ftype == "char":
            if fname == "param_id" and rng.random() < 0.5:
                values.append(_REAL_PARAMS[rng.integers(len(_REAL_PARAMS))].encode())
            else:
                values.append(rng.bytes(int(rng.integers(0, n + 1))))
            continue
        if fname == "target_system" and not hostile:
            values.append(target_system)
            continue
        if fname == "group_mlx" and rng.random() < 0.5:
            values.append(0)  # the group the vehicle acts on: the controls must be refused
            continue
        if fname == "command":
            values.append(int(_COMMANDS[rng.integers(len(_COMMANDS))]))
            continue
        if n:
            values.append([_hostile_value(rng, ftype, fname) for _ in range(n)])
        else:
            values.append(_hostile_value(rng, ftype, fname))
    return values


def _pack(mav: Any, cls: Any, values: Sequence[Any], mavlink1: bool = False) -> bytes | None:
    try:
        return bytes(cls(*values).pack(mav, force_mavlink1=mavlink1))
    except (struct.error, TypeError, ValueError, OverflowError):
        return None


def hostile_frames(seed: int, n: int, *, messages: Sequence[str] = VEHICLE_MESSAGES,
                   src_system: int = 255, src_component: int = 190, target_system: int = 1,
                   kinds: Sequence[str] = KINDS) -> Iterator[tuple[str, bytes]]:
    """``n`` hostile frames as ``(kind, bytes)``, the same for the same seed.

    Parameters
    ----------
    seed : int
        Seed of the generator (numpy's PCG64).
    n : int
        How many frames.
    messages : sequence of str
        Message names the target acts on: the templates of the valid-looking frames.
    src_system, src_component : int
        The identity the frames claim (the target's expected peer, to get past filters).
    target_system : int
        The target's system id (frames of kind ``other_system`` address another).
    kinds : sequence of str
        Which kinds of :data:`KINDS` to draw from (uniformly).
    """
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise ValueError(f"unknown frame kinds {bad}; choose from {', '.join(KINDS)}")
    rng = np.random.default_rng(seed)
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    classes = [_message_class(m) for m in messages]
    unknown = [i for i in range(1, 2**16) if i not in _KNOWN_IDS]
    made = 0
    while made < n:
        kind = kinds[int(rng.integers(len(kinds)))]
        cls = classes[int(rng.integers(len(classes)))]
        frame: bytes | None
        if kind == "random":
            frame = rng.bytes(int(rng.integers(1, 281)))
            if rng.random() < 0.5:
                frame = bytes([int(rng.choice([0xFD, 0xFE]))]) + frame
        elif kind == "unknown_id":
            msgid = unknown[int(rng.integers(len(unknown)))]
            payload = rng.bytes(int(rng.integers(0, 64)))
            frame = (struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, int(rng.integers(256)),
                                 src_system, src_component, msgid & 0xFFFF, msgid >> 16)
                     + payload + rng.bytes(2))
        elif kind == "other_system":
            values = _field_values(rng, cls, False, target_system)
            if "target_system" in cls.fieldnames:
                values[cls.fieldnames.index("target_system")] = int(rng.integers(2, 255))
            other = mavlink.MAVLink(None, srcSystem=int(rng.integers(2, 255)),
                                    srcComponent=int(rng.integers(256)))
            frame = _pack(other if rng.random() < 0.5 else mav, cls, values)
        else:
            values = _field_values(rng, cls, True, target_system)
            if cls is _SETPOINT:
                c = values[cls.fieldnames.index("controls")]
                if all(math.isfinite(v) and abs(v) <= 1.0 for v in c[:3]):
                    c[int(rng.integers(3))] = math.nan  # never a setpoint that may be applied
            frame = _pack(mav, cls, values, mavlink1=kind == "mavlink1")
            if frame is not None and kind == "truncated":
                frame = frame[: int(rng.integers(1, len(frame)))]
            elif frame is not None and kind == "bad_crc":
                i = int(rng.integers(10, len(frame)))
                frame = frame[:i] + bytes([frame[i] ^ int(rng.integers(1, 256))]) + frame[i + 1:]
            elif frame is not None and kind == "bitflip":
                buf = bytearray(frame)
                for _ in range(int(rng.integers(1, 5))):
                    i = int(rng.integers(len(buf)))
                    buf[i] ^= 1 << int(rng.integers(8))
                frame = bytes(buf)
            elif frame is not None and kind == "bad_signature":
                buf = bytearray(frame)
                buf[2] |= 0x01  # MAVLINK_IFLAG_SIGNED
                frame = bytes(buf) + rng.bytes(13)
        if frame:
            made += 1
            yield kind, frame


def throw_at_vehicle(link: Any, frames: Iterator[tuple[str, bytes]], *, sync_every: int = 250,
                     sync_timeout_s: float = 2.0,
                     progress: Any = None) -> tuple[dict[str, int], int]:
    """Send ``frames`` one per datagram, pausing every ``sync_every`` for a PING round trip.

    The PING (to all systems) must be answered before more is sent, so nothing is lost in
    the socket buffers and a vehicle that stopped answering is noticed at once.

    Returns
    -------
    counts : dict
        Frames sent per kind.
    answered : int
        PINGs the vehicle answered (one per ``sync_every`` frames when it kept up).

    Raises
    ------
    LinkTimeout
        A PING went unanswered for ``sync_timeout_s``: the vehicle died or hung.
    """
    from ..errors import LinkTimeout
    from .client import wait_for

    counts: dict[str, int] = dict.fromkeys(KINDS, 0)
    answered = 0
    sent = 0

    def sync() -> None:
        nonlocal answered
        seq = answered + 1
        link.send(link.mav.ping_encode(0, seq, 0, 0))
        reply = wait_for(link, lambda m: m.get_type() == "PING" and m.seq == seq
                         and m.target_system == link.source_system, sync_timeout_s)
        if reply is None:
            raise LinkTimeout(f"the vehicle stopped answering PING after {sent} frames")
        link.recv(0.0)  # drop what the hostile frames made it say
        answered += 1

    for kind, frame in frames:
        link.send_raw(frame)
        counts[kind] += 1
        sent += 1
        if sent % sync_every == 0:
            sync()
            if progress is not None and sent % (sync_every * 40) == 0:
                progress(sent)
    sync()
    return counts, answered
