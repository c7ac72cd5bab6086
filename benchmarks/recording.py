"""Recorder throughput against the bare mcap writer/reader, and check-log speed.

* write: the same MAVLink traffic (ATTITUDE, ATTITUDE_QUATERNION, SET_ACTUATOR_CONTROL_TARGET
  at 250 Hz, HIGHRES_IMU at 50 Hz) through ``sitl_bridge.record.writer.Recorder`` and through a
  bare ``mcap`` Writer given the same JSON payloads, zstd both; messages per second.
* read: ``sitl_bridge.check.poles.read_log`` against a bare ``mcap`` reader loop over the
  same file.
* check-log: seconds of ``read_log`` + ``check_flight`` per flight minute at 250 Hz (the
  5 s reference flight in logs/ repeated, one reset each).

Run:  .venv/bin/python benchmarks/recording.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from sitl_bridge.check.poles import check_flight, read_log
from sitl_bridge.link.transport import mavlink
from sitl_bridge.record.writer import Recorder

ROOT = Path(__file__).resolve().parents[1]


def _traffic(seconds: float) -> list[object]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for k in range(int(seconds * 250)):
        ms = 4 * k
        for m in (mav.attitude_encode(ms, 0.1, -0.1, 0.05, 0.01, 0.02, 0.03),
                  mav.attitude_quaternion_encode(ms, 1, 0, 0, 0, 0.01, 0.02, 0.03, [0] * 4),
                  mav.set_actuator_control_target_encode(ms * 1000, 0, 1, 1, [0.01] * 8)):
            m.pack(mav)
            out.append(m)
        if k % 5 == 0:
            m = mav.highres_imu_encode(ms * 1000, 0, 0, -9.8, 0.01, 0.02, 0.03, 0.2, 0, 0.4,
                                       1013, 0, 0, 20, 63)
            m.pack(mav)
            out.append(m)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="flight time simulated")
    args = ap.parse_args()
    msgs = _traffic(args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        ours = Path(tmp) / "ours.mcap"
        t0 = time.perf_counter()
        rec = Recorder(ours, flush_interval_s=1.0)
        for i, m in enumerate(msgs):
            rec.mavlink(m, "rx", log_ns=i * 1000)
        rec.close()
        t_ours = time.perf_counter() - t0

        bare = Path(tmp) / "bare.mcap"
        t0 = time.perf_counter()
        with open(bare, "wb") as fh:
            w = Writer(fh, compression=CompressionType.ZSTD)
            w.start()
            chans: dict[str, int] = {}
            for i, m in enumerate(msgs):
                name = m.get_type()  # type: ignore[attr-defined]
                cid = chans.get(name)
                if cid is None:
                    sid = w.register_schema(name, "jsonschema", b"{}")
                    cid = chans[name] = w.register_channel("/mavlink/" + name, "json", sid)
                w.add_message(cid, i * 1000, json.dumps(m.to_dict()).encode(), i * 1000)  # type: ignore[attr-defined]
            w.finish()
        t_bare = time.perf_counter() - t0
        n = len(msgs)
        print(f"{n} messages ({args.seconds:.0f} s of 250 Hz traffic)")
        print(f"write: recorder {n / t_ours:,.0f} msg/s, bare mcap writer (to_dict + "
              f"json.dumps + add_message) {n / t_bare:,.0f} msg/s, recorder/bare time ratio "
              f"{t_ours / t_bare:.2f}x")

        t0 = time.perf_counter()
        read_log(ours)
        t_read_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        with open(ours, "rb") as fh:
            for _s, _c, _m in make_reader(fh).iter_messages():
                pass
        t_read_bare = time.perf_counter() - t0
        print(f"read: read_log {n / t_read_ours:,.0f} msg/s, bare mcap reader (no decoding) "
              f"{n / t_read_bare:,.0f} msg/s, ratio {t_read_ours / t_read_bare:.2f}x")

        # check-log on a flight minute: the reference flight (10 s, four resets), repeated
        ref = read_log(ROOT / "logs" / "flight_correct.mcap")
        doc = json.loads(ref.design_json or b"{}")
        minute = Path(tmp) / "minute.mcap"
        rec = Recorder(minute, design_doc=doc)
        span = float(ref.t_state_s[-1] - ref.t_state_s[0]) + 0.004
        reps = int(np.ceil(args.seconds / span))
        for r in range(reps):
            t_off = r * span
            for t_r in ref.resets_s or [float(ref.t_state_s[0])]:  # its resets too
                rec.event("reset", "info", "reset", t_off + t_r, log_ns=int((t_off + t_r) * 1e9))
            for t, x in zip(ref.t_state_s, ref.states, strict=True):
                rec.state(t_off + float(t), tuple(x), log_ns=int((t_off + t) * 1e9))
        rec.close()
        t0 = time.perf_counter()
        res = check_flight(read_log(minute))  # reading the file is part of the cost
        t_check = time.perf_counter() - t0
        print(f"check-log: {t_check:.2f} s for {args.seconds:.0f} s of 250 Hz state "
              f"({res.segments} segments, verdict {res.verdict}) = "
              f"{t_check / (args.seconds / 60):.2f} s per flight minute")


if __name__ == "__main__":
    main()
