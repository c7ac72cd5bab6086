"""A lean codec for the two messages of the lockstep hot path: ATTITUDE and
SET_ACTUATOR_CONTROL_TARGET.

pymavlink spends 10-14 us to build and pack, or to decode, one of these frames (a message
object with a header object, field maps, a CRC object); a lockstep period moves one of
each, encoded once and decoded once. The classes here pack the same fields into the same
bytes (MAVLink 2, unsigned, trailing zeros of the payload cut as pymavlink cuts them) and
read them back, in 2-3 us. Everything about the wire comes from pymavlink's own message
classes (struct layout, field order, CRC extra) and the X.25 CRC is pymavlink's
(``pymavlink.generator.mavcrc``); the tests compare the bytes and the decoded fields with
pymavlink's on generated messages and corrupted frames (hypothesis).

Used only where it is safe to be lean: :class:`~sitl_bridge.link.transport.Link` sends a lean
message through pymavlink (:meth:`LeanMessage.to_pymavlink`) when signing is on, and decodes a frame
leanly only when it is unsigned, of a known length and its CRC holds; any other frame goes
to pymavlink, which then reports it exactly as before.
"""

from __future__ import annotations

import struct
from typing import Any, ClassVar

from pymavlink.dialects.v20 import common as mavlink  # the dialect link.py chose
from pymavlink.generator import mavcrc

__all__ = ["LeanMessage", "Attitude", "SetActuatorControlTarget", "LEAN_BY_ID", "decode_frame"]

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_MAGIC_V2 = 0xFD
_HEADER_LEN = 10


def _x25(buf: bytes, start: int) -> int:  # pragma: no cover - without fastcrc
    """pymavlink's pure-Python X.25 CRC, with fastcrc's signature (it always starts at
    0xFFFF here, as MAVLink's does)."""
    return int(mavcrc.x25crc(buf).crc)


#: ``_crc(buf, 0xFFFF)``: fastcrc's MCRF4XX as pymavlink uses it, else pymavlink's own
#: (called directly on the hot path: no wrapper frame)
_crc: Any = mavcrc.mcrf4xx if mavcrc.mcrf4xx is not None else _x25


class LeanMessage:
    """Common part: identity, wire layout, and the pymavlink-like accessors code reads."""

    __slots__ = ("_msgbuf", "_src_system", "_src_component", "_seq")
    #: set per subclass from pymavlink's class
    _cls: ClassVar[Any]
    _name: ClassVar[str]
    _msgid: ClassVar[int]
    _crc_extra: ClassVar[bytes]
    _struct: ClassVar[struct.Struct]
    _fields: ClassVar[tuple[str, ...]]

    def __init__(self) -> None:
        self._msgbuf = b""
        self._src_system = 0
        self._src_component = 0
        self._seq = 0

    # -- the accessors of a pymavlink message that this code base uses ----------------
    def get_type(self) -> str:
        """The message name."""
        return self._name

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        """The message id."""
        return self._msgid

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        """Sender's system id (0 before packing)."""
        return self._src_system

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        """Sender's component id (0 before packing)."""
        return self._src_component

    def get_seq(self) -> int:
        """The frame's sequence number."""
        return self._seq

    def get_signed(self) -> bool:
        """Lean frames are never signed."""
        return False

    def get_msgbuf(self) -> bytes:
        """The frame as last packed or as received."""
        return self._msgbuf

    def to_dict(self) -> dict[str, Any]:
        """As pymavlink's ``to_dict``: the type and every field."""
        d: dict[str, Any] = {"mavpackettype": self._name}
        for name in self._fields:
            d[name] = getattr(self, name)
        return d

    def to_pymavlink(self) -> Any:
        """The same message as a pymavlink object (to send it signed)."""
        return self._cls(*(getattr(self, n) for n in self._fields))

    def _payload(self) -> bytes:
        raise NotImplementedError

    def pack(self, seq: int, src_system: int, src_component: int) -> bytes:
        """The MAVLink 2 frame (unsigned), byte for byte as pymavlink packs it."""
        payload = self._payload().rstrip(b"\x00") or b"\x00"
        msgid = self._msgid
        head = _HEADER.pack(_MAGIC_V2, len(payload), 0, 0, seq, src_system, src_component,
                            msgid & 0xFFFF, msgid >> 16)
        body = head + payload
        buf = body + _CRC.pack(_crc(body[1:] + self._crc_extra, 0xFFFF))
        self._msgbuf = buf
        self._seq = seq
        self._src_system = src_system
        self._src_component = src_component
        return buf

    def __repr__(self) -> str:
        return f"{self._name} {self.to_dict()}"


def _layout(cls: type[LeanMessage], name: str) -> None:
    py = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    cls._cls = py
    cls._name = name
    cls._msgid = py.id
    cls._crc_extra = bytes([py.crc_extra])
    cls._struct = struct.Struct(py.unpacker.format)
    cls._fields = tuple(py.fieldnames)


class Attitude(LeanMessage):
    """ATTITUDE (30): time since boot (ms), Euler angles (rad) and body rates (rad/s)."""

    __slots__ = ("time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed",
                 "yawspeed")

    def __init__(self, time_boot_ms: int, roll: float, pitch: float, yaw: float,
                 rollspeed: float, pitchspeed: float, yawspeed: float) -> None:
        self._msgbuf = b""  # LeanMessage's slots, set here: one call less per message
        self._src_system = self._src_component = self._seq = 0
        self.time_boot_ms = time_boot_ms
        self.roll = roll
        self.pitch = pitch
        self.yaw = yaw
        self.rollspeed = rollspeed
        self.pitchspeed = pitchspeed
        self.yawspeed = yawspeed

    def _payload(self) -> bytes:
        return self._struct.pack(self.time_boot_ms, self.roll, self.pitch, self.yaw,
                                 self.rollspeed, self.pitchspeed, self.yawspeed)

    @classmethod
    def _from(cls, payload: bytes) -> Attitude:
        return cls(*cls._struct.unpack(payload))


class SetActuatorControlTarget(LeanMessage):
    """SET_ACTUATOR_CONTROL_TARGET (139): ``controls`` (8 normalized values) for a group."""

    __slots__ = ("time_usec", "group_mlx", "target_system", "target_component", "controls")

    def __init__(self, time_usec: int, group_mlx: int, target_system: int,
                 target_component: int, controls: list[float]) -> None:
        self._msgbuf = b""  # LeanMessage's slots, set here: one call less per message
        self._src_system = self._src_component = self._seq = 0
        self.time_usec = time_usec
        self.group_mlx = group_mlx
        self.target_system = target_system
        self.target_component = target_component
        self.controls = controls

    def _payload(self) -> bytes:
        return self._struct.pack(self.time_usec, *self.controls, self.group_mlx,
                                 self.target_system, self.target_component)

    @classmethod
    def _from(cls, payload: bytes) -> SetActuatorControlTarget:
        t = cls._struct.unpack(payload)
        return cls(t[0], t[9], t[10], t[11], list(t[1:9]))


_layout(Attitude, "ATTITUDE")
_layout(SetActuatorControlTarget, "SET_ACTUATOR_CONTROL_TARGET")
#: Lean classes by message id.
LEAN_BY_ID: dict[int, type[Attitude] | type[SetActuatorControlTarget]] = {
    Attitude._msgid: Attitude, SetActuatorControlTarget._msgid: SetActuatorControlTarget}
assert SetActuatorControlTarget._struct.format == "<Q8fBBB", "pymavlink changed the layout"
assert Attitude._struct.format == "<Iffffff", "pymavlink changed the layout"


def decode_frame(frame: bytes) -> LeanMessage | None:
    """A lean message from one whole, unsigned MAVLink 2 frame of a hot message.

    None when the frame is anything else: another message, signed or with other flags, a
    payload longer than the message, or a CRC that does not hold. The caller then hands it
    to pymavlink, which decodes or refuses it as it always has.
    """
    if len(frame) < _HEADER_LEN + 3 or frame[0] != _MAGIC_V2 or frame[2] != 0:
        return None
    msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    cls = LEAN_BY_ID.get(msgid)
    if cls is None:
        return None
    mlen = frame[1]
    size = cls._struct.size
    if mlen > size or len(frame) != _HEADER_LEN + mlen + 2:
        return None
    end = _HEADER_LEN + mlen
    if _CRC.unpack_from(frame, end)[0] != _crc(frame[1:end] + cls._crc_extra, 0xFFFF):
        return None
    payload = frame[_HEADER_LEN:end]
    if mlen < size:
        payload += bytes(size - mlen)
    msg = cls._from(payload)
    msg._msgbuf = frame
    msg._seq = frame[4]
    msg._src_system = frame[5]
    msg._src_component = frame[6]
    return msg
