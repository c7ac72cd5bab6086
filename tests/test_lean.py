"""The lean codec of the hot messages against pymavlink: same bytes out, same fields in,
the same frames refused (hypothesis)."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.link.lean import Attitude, SetActuatorControlTarget, decode_frame
from sitl_bridge.link.transport import Endpoint, Link

_f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
_small = st.floats(min_value=-1.0, max_value=1.0, width=32)
_u8 = st.integers(0, 255)
_ids = st.tuples(_u8, _u8, _u8)  # seq, system, component


class _Out:
    buf = b""

    def write(self, b: bytes) -> None:
        self.buf = bytes(b)


def _pymavlink_pack(msg: Any, seq: int, sysid: int, compid: int) -> bytes:
    out = _Out()
    mav = mavlink.MAVLink(out, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    mav.send(msg)
    return out.buf


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return bool(a == b) and type(a) is type(b)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(_f32, min_size=6, max_size=6), _ids)
def test_attitude_packs_as_pymavlink(ms: int, v: list[float], ids: tuple[int, int, int]) -> None:
    ours = Attitude(ms, *v).pack(*ids)
    assert ours == _pymavlink_pack(mavlink.MAVLink_attitude_message(ms, *v), *ids)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**64 - 1), _u8, _u8, _u8,
       st.lists(st.one_of(_f32, st.just(0.0)), min_size=8, max_size=8), _ids)
def test_setpoint_packs_as_pymavlink(us: int, group: int, tsys: int, tcomp: int,
                                     controls: list[float], ids: tuple[int, int, int]) -> None:
    ours = SetActuatorControlTarget(us, group, tsys, tcomp, controls).pack(*ids)
    ref = mavlink.MAVLink_set_actuator_control_target_message(us, group, tsys, tcomp, controls)
    assert ours == _pymavlink_pack(ref, *ids)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**64 - 1), _u8, _u8, _u8,
       st.lists(st.one_of(_small, st.just(0.0)), min_size=8, max_size=8), _ids,
       st.integers(0, 2**32 - 1), st.lists(_f32, min_size=6, max_size=6))
def test_decoded_fields_equal_pymavlinks(us: int, group: int, tsys: int, tcomp: int,
                                         controls: list[float], ids: tuple[int, int, int],
                                         ms: int, v: list[float]) -> None:
    rx = mavlink.MAVLink(None)
    for py in (mavlink.MAVLink_set_actuator_control_target_message(us, group, tsys, tcomp,
                                                                   controls),
               mavlink.MAVLink_attitude_message(ms, *v)):
        frame = _pymavlink_pack(py, *ids)
        ref = rx.decode(bytearray(frame))
        ours = decode_frame(frame)
        assert ours is not None
        assert ours.get_type() == ref.get_type()
        assert (ours.get_srcSystem(), ours.get_srcComponent(), ours.get_seq()) == (
            ref.get_srcSystem(), ref.get_srcComponent(), ref.get_seq())
        assert ours.get_msgbuf() == bytes(ref.get_msgbuf())
        a, b = ours.to_dict(), ref.to_dict()
        assert a.keys() == b.keys()
        assert all(_same(a[k], b[k]) for k in a), (a, b)


def _link() -> Link:
    """A Link object for its parser only (no socket is touched)."""
    return Link(Endpoint("udpin", "127.0.0.1", 0), None, 1, 1)  # type: ignore[arg-type]


@settings(max_examples=400, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(_small, min_size=6, max_size=6), _ids,
       st.lists(st.tuples(st.integers(0, 60), _u8), min_size=1, max_size=3))
def test_corrupted_frames_are_judged_as_pymavlink_judges_them(
        ms: int, v: list[float], ids: tuple[int, int, int],
        flips: list[tuple[int, int]]) -> None:
    frame = bytearray(Attitude(ms, *v).pack(*ids))
    for pos, value in flips:
        if pos < len(frame):
            frame[pos] = value
    data = bytes(frame)
    lean, ref = _link(), _link()
    ref.lean = False  # pymavlink decodes everything
    got = lean._parse_frames(lean.mav, data, ("127.0.0.1", 1))
    want = ref._parse_frames(ref.mav, data, ("127.0.0.1", 1))
    assert lean.bad_frames == ref.bad_frames
    assert [m.get_type() for m, _ in got] == [m.get_type() for m, _ in want]
    for (a, _), (b, _) in zip(got, want, strict=True):
        if b.get_type() != "UNKNOWN":
            da, db = a.to_dict(), b.to_dict()
            assert da.keys() == db.keys()
            assert all(_same(da[k], db[k]) for k in da), (da, db)


def test_lean_message_goes_signed_through_pymavlink() -> None:
    """With signing on, a lean message is sent as pymavlink signs it (13 more bytes)."""
    link = Link(Endpoint("udpin", "127.0.0.1", 0), None, 1, 1,  # type: ignore[arg-type]
                signing_key=bytes(range(32)))
    sent: list[bytes] = []
    link._sendto = lambda buf, addr: sent.append(buf)  # type: ignore[method-assign]
    link.send(Attitude(5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), ("127.0.0.1", 9))
    assert len(sent) == 1
    assert sent[0][2] & 1
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = bytes(range(32))
    m = rx.decode(bytearray(sent[0]))
    assert m.get_type() == "ATTITUDE"
    assert m.time_boot_ms == 5
    assert m._signed
