"""The recorder child's cost per lockstep flight, beside the bare mcap writer, in one run.

What a recorded lockstep flight sends down the recorder pipe each 4 ms period (the streamer's
:class:`~sitl_bridge.record.child.RecordForwarder`): the ATTITUDE frame received, the
SET_ACTUATOR_CONTROL_TARGET frame sent, a state, a torque setpoint and an excitation record,
and a HEARTBEAT a second. The child's path (``recorder_proc._copy``: read the pipe, decode,
JSON-encode, write the MCAP with zstd chunks) is timed on that stream as CPU seconds
(``time.process_time``), beside a bare ``mcap`` Writer given the same messages already
encoded. ``sustains`` = simulated s / child CPU s: the real-time factor above which the child,
on a core of its own, falls behind the flight (the streamer then keeps the records in its
backlog instead of waiting: see ``sitl_bridge/record/child.py``).

Run:  .venv/bin/python benchmarks/recorder_child.py [--seconds 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from sitl_bridge.link.lean import Attitude, SetActuatorControlTarget
from sitl_bridge.link.transport import mavlink
from sitl_bridge.record import child as rp
from sitl_bridge.record.writer import Recorder

PERIOD_S = 0.004  # 250 Hz control


def _stream(seconds: float) -> bytes:
    """The pipe's bytes for ``seconds`` of recorded lockstep flight."""
    buf = io.BytesIO()

    def put(kind: int, t_ns: int, payload: bytes) -> None:
        buf.write(rp.HEADER.pack(kind, t_ns, len(payload)))
        buf.write(payload)

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000_000
    for k in range(int(seconds / PERIOD_S)):
        t = t0 + 4_000_000 * k
        t_s = PERIOD_S * k
        x = (0.3 * 0.99 ** k, 0.01, -0.2 * 0.99 ** k, 0.02, 0.1, 0.03)
        put(rp.KIND_RX, t, Attitude(4 * k, x[0], x[2], x[4], x[1], x[3], x[5]).pack(
            k % 256, 1, 1))
        u = [-0.1 * x[0], 0.1 * x[2], 0.01, 0.0, 0.0, 0.0, 0.0, 0.0]
        put(rp.KIND_TX, t + 1000, SetActuatorControlTarget(4000 * k, 0, 1, 1, u).pack(
            k % 256, 255, 190))
        put(rp.KIND_STATE, t + 2000, rp._SEVEN.pack(t_s, *x))
        put(rp.KIND_TORQUE, t + 3000, rp._SEVEN.pack(t_s, *(1e-3 * v for v in u[:3]), *u[:3]))
        put(rp.KIND_EXCITATION, t + 3000, rp._SEVEN.pack(t_s, 1e-4, -1e-4, 1e-4, 0.01, -0.01,
                                                         0.01))
        if k % 250 == 0:
            put(rp.KIND_RX, t, bytes(mav.heartbeat_encode(2, 12, 128, 0, 4).pack(mav)))
    return buf.getvalue()


def _child(data: bytes, out: Path) -> float:
    t0 = time.process_time()
    rec = Recorder(out, flush_interval_s=1.0)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    rp._copy(io.BufferedReader(io.BytesIO(data)), rec, parser)  # type: ignore[arg-type]
    rec.close()
    return time.process_time() - t0


def _bare(msgs: list[tuple[str, bytes, int, int]], out: Path) -> float:
    t0 = time.process_time()
    with open(out, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        chans: dict[str, int] = {}
        for topic, data, log_ns, pub_ns in msgs:
            cid = chans.get(topic)
            if cid is None:
                sid = w.register_schema(topic, "jsonschema", b"{}")
                cid = chans[topic] = w.register_channel(topic, "json", sid)
            w.add_message(cid, log_ns, data, pub_ns)
        w.finish()
    return time.process_time() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="flight time simulated")
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (best)")
    args = ap.parse_args()
    data = _stream(args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "child.mcap"
        t_child = min(_child(data, out) for _ in range(args.repeat))
        with open(out, "rb") as fh:
            msgs = [(c.topic, m.data, m.log_time, m.publish_time)
                    for _s, c, m in make_reader(fh).iter_messages(log_time_order=False)]
        t_bare = min(_bare(msgs, Path(tmp) / "bare.mcap") for _ in range(args.repeat))
    print(f"{args.seconds:g} s of recorded lockstep flight: {len(data) / 1e6:.1f} MB of "
          f"records, {len(msgs)} messages")
    print(f"child: {t_child:.3f} s CPU ({1e6 * t_child / len(msgs):.1f} us/message), "
          f"sustains {args.seconds / t_child:.0f}x real time on a core of its own")
    print(f"bare mcap writer, same messages already encoded: {t_bare:.3f} s CPU "
          f"({1e6 * t_bare / len(msgs):.1f} us/message); child / bare {t_child / t_bare:.2f}x")


if __name__ == "__main__":
    main()
