"""The recorder child's templated fast path writes the same MCAP messages as its ordinary
path (pymavlink-like ``to_dict`` + ``json.dumps`` in :class:`sitl_bridge.record.writer.Recorder`),
on real pipe records with hostile values: NaN, infinities, -0.0, float32 extremes, zero and
maximal time fields, frames that are not hot messages, garbage, a record cut short."""

from __future__ import annotations

import io
import json
import math
import random
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from sitl_bridge.link.lean import Attitude, SetActuatorControlTarget
from sitl_bridge.link.transport import mavlink
from sitl_bridge.record import child as rp
from sitl_bridge.record.writer import Recorder


def _value(rng: random.Random) -> float:
    r = rng.random()
    if r < 0.02:
        return rng.choice([math.nan, math.inf, -math.inf])
    if r < 0.04:
        return rng.choice([0.0, -0.0, 3e38, -1e-40, 1e16, 123456789.125])
    return rng.uniform(-3.0, 3.0)


def _stream(periods: int, seed: int) -> bytes:
    rng = random.Random(seed)
    buf = io.BytesIO()

    def put(kind: int, t_ns: int, payload: bytes) -> None:
        buf.write(rp.HEADER.pack(kind, t_ns, len(payload)))
        buf.write(payload)

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000_000
    for k in range(periods):
        t = t0 + 4_000_000 * k
        att = Attitude(rng.choice([0, 4 * k, 2**32 - 1]), *[_value(rng) for _ in range(6)])
        put(rp.KIND_RX if k % 7 else rp.KIND_TX, t, att.pack(k % 256, 1, 1))
        sp = SetActuatorControlTarget(rng.choice([0, 4000 * k, 2**64 - 1]), k % 3, 1, 1,
                                      [_value(rng) for _ in range(8)])
        put(rp.KIND_TX if k % 5 else rp.KIND_RX, t + 1000, sp.pack(k % 256, 255, 190))
        for kind in (rp.KIND_STATE, rp.KIND_TORQUE, rp.KIND_EXCITATION):
            put(kind, t + 2000, rp._SEVEN.pack(0.004 * k, *[_value(rng) for _ in range(6)]))
        if k % 50 == 0:
            put(rp.KIND_RX, t, bytes(mav.heartbeat_encode(2, 12, 128, 0, 4).pack(mav)))
            put(rp.KIND_EVENT, t, json.dumps(["reset", "info", "reset", 0.5]).encode())
            put(rp.KIND_RX, t, b"\xfd\x01garbage")
    return buf.getvalue()


def _messages(path: Path) -> list[tuple[Any, ...]]:
    with open(path, "rb") as fh:
        return [(c.topic, s.data if s else b"", m.data, m.log_time, m.publish_time)
                for s, c, m in make_reader(fh).iter_messages(log_time_order=False)]


def _parser() -> Any:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser


def _ordinary(data: bytes, path: Path) -> None:
    """Every record through ``write_record``, one by one (the path before the templates)."""
    rec = Recorder(path, flush_interval_s=1e9)
    parser = _parser()
    pos = 0
    while pos + rp.HEADER.size <= len(data):
        kind, log_ns, n = rp.HEADER.unpack_from(data, pos)
        payload = data[pos + rp.HEADER.size:pos + rp.HEADER.size + n]
        pos += rp.HEADER.size + n
        if len(payload) < n:
            break
        try:
            rp.write_record(rec, parser, kind, log_ns, payload)
        except (mavlink.MAVError, ValueError, TypeError, OverflowError):
            continue
    rec.close()


def test_templated_records_are_the_ordinary_messages(tmp_path: Path) -> None:
    data = _stream(2000, seed=5)
    for cut in (len(data), len(data) - 7):  # whole, and the last record cut short
        fast, slow = tmp_path / f"fast{cut}.mcap", tmp_path / f"slow{cut}.mcap"
        rec = Recorder(fast, flush_interval_s=1e9)
        rp._copy(io.BufferedReader(io.BytesIO(data[:cut])), rec, _parser())  # type: ignore[arg-type]
        rec.close()
        _ordinary(data[:cut], slow)
        got, want = _messages(fast), _messages(slow)
        assert len(want) > 5 * 2000  # the five records of every period, and the rest
        assert got == want
    nulls = sum(b"null" in m[2] for m in got)
    assert nulls > 100  # non-finite values were there, and written as the recorder does


class _Capture(rp.RecordForwarder):
    """A forwarder that keeps what it would hand to the pipe."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.count = 0

    def _send_framed(self, data: bytes, records: int) -> None:
        self.data += data
        self.count += records


def test_a_control_period_forwards_the_records_of_state_torque_and_excitation(
        monkeypatch: Any) -> None:
    """``control`` packs a period's records in one go: the same bytes as ``state``,
    ``torque`` and ``excitation`` one by one, at the same log time."""
    monkeypatch.setattr(rp.time, "time_ns", lambda: 1_700_000_000_123_456_789)
    rng = random.Random(11)
    for i in range(300):
        t = 0.004 * i
        x = tuple(_value(rng) for _ in range(6))
        tq, norm = tuple(_value(rng) for _ in range(3)), tuple(_value(rng) for _ in range(3))
        kick, kick_n = tuple(_value(rng) for _ in range(3)), tuple(_value(rng) for _ in range(3))
        for with_kick in (False, True):
            once, one_by_one = _Capture(), _Capture()
            if with_kick:
                once.control(t, x, tq, norm, kick, kick_n)  # type: ignore[arg-type]
            else:
                once.control(t, x, tq, norm)  # type: ignore[arg-type]
            one_by_one.state(t, x)
            one_by_one.torque(t, tq, norm)  # type: ignore[arg-type]
            if with_kick:
                one_by_one.excitation(t, kick, kick_n)  # type: ignore[arg-type]
            assert bytes(once.data) == bytes(one_by_one.data)
            assert once.count == one_by_one.count == (3 if with_kick else 2)
