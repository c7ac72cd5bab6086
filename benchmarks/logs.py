"""Real-log import speed, MB/s of input, beside the bare reader on the same file in the run.

* ULog: ``sitl-bridge log import``'s code (``sitl_bridge.logs.convert.import_log``) against
  pyulog's ``ULog(path)`` alone (parse every message into arrays).
* DataFlash: the same import against pymavlink's ``DFReader_binary`` alone (open, index and
  ``recv_msg`` every record, ``to_dict`` each, i.e. every value decoded once).
* tlog: the import against pymavlink's tlog reader alone (``recv_msg`` every frame).

Each figure is the best of ``--repeat`` runs (bare reader and import in turn), in CPU time
(``time.process_time``, so MB/s are per CPU second, the writer's threads included); the
ratio is import time / bare time (target: within 2x). For context the last columns time the
import's own MCAP writer alone on the import's own messages, already encoded (the Foxglove
SDK's writer with the import's options for ULog and DataFlash; the ``mcap`` package's
Writer with zstd, as the recorder, for a tlog), give import time / (bare reader + bare
writer), what the conversion itself adds to the two libraries it joins, and time the
``mcap`` package's Writer on the same messages (``mcap py s``).
Inputs: the real samples in ../shared/logs (or ``--ulog``/``--bin``) and a tlog of 60 s of
50 Hz ATTITUDE + 1 Hz HEARTBEAT written here.

Run:  .venv/bin/python benchmarks/logs.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from sitl_bridge.link.transport import mavlink
from sitl_bridge.logs.convert import import_log

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared" / "logs"


def _best(fn: Callable[[], object], repeat: int) -> float:
    """Best CPU time of ``repeat`` calls, s (this process's user + system time: on a shared
    machine, wall time mostly measures the other jobs)."""
    return _best_of([fn], repeat)[0]


def _best_of(fns: list[Callable[[], object]], repeat: int) -> list[float]:
    """Best CPU time of each of ``fns``, s, called in turn ``repeat`` times (so that a
    burst of load on the shared machine falls on all of them alike)."""
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0 = time.process_time()
            fn()
            best[i] = min(best[i], time.process_time() - t0)
    return best


def _pyulog(path: Path) -> None:
    from pyulog import ULog

    ULog(str(path))


def _dfreader(path: Path) -> None:
    from pymavlink import DFReader

    r = DFReader.DFReader_binary(str(path), zero_time_base=True)
    while (m := r.recv_msg()) is not None:
        m.to_dict()
    r.close()


def _tlog_reader(path: Path) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    while conn.recv_msg() is not None:
        pass
    conn.close()


def _messages_of(path: Path) -> list[tuple[str, bytes, bytes, int]]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return [(c.topic, s.data if s else b"", m.data, m.log_time)
                for s, c, m in make_reader(fh).iter_messages(log_time_order=False)]


def _sdk_writer(msgs: list[tuple[str, bytes, bytes, int]], out: Path) -> None:
    """The Foxglove SDK's MCAP writer with the import's options (zstd level 1, one thread)."""
    import foxglove

    from sitl_bridge.logs.writer import McapSdkWriter

    with open(out, "wb") as fh:
        w = McapSdkWriter(fh)
        w.start()
        logs: dict[str, Callable[[bytes, int], None]] = {}
        for topic, schema, data, t in msgs:
            log = logs.get(topic)
            if log is None:
                ch = foxglove.Channel(topic, message_encoding="json", context=w._ctx,
                                      schema=foxglove.Schema(name=topic, encoding="jsonschema",
                                                             data=schema))
                log = logs[topic] = ch.base.log
            log(data, t)
        w.finish()


def _bare_writer(msgs: list[tuple[str, bytes, bytes, int]], out: Path) -> None:
    """The ``mcap`` package's Writer, zstd (as the recorder and a tlog import)."""
    from mcap.writer import CompressionType, Writer

    with open(out, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start()
        channels: dict[str, int] = {}
        for topic, schema, data, t in msgs:
            cid = channels.get(topic)
            if cid is None:
                sid = w.register_schema(topic, "jsonschema", schema)
                cid = channels[topic] = w.register_channel(topic, "json", sid)
            w.add_message(cid, t, data, t)
        w.finish()


def _write_tlog(path: Path, seconds: float) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000
    with open(path, "wb") as fh:
        for k in range(int(seconds * 50)):
            t = t0 + 20_000 * k
            msgs = [mav.attitude_encode(20 * k, 0.01, 0.02, 0.03, 0.001, 0.002, 0.003)]
            if k % 50 == 0:
                msgs.append(mav.heartbeat_encode(2, 12, 128, 0, 4))
            for m in msgs:
                fh.write(struct.pack(">Q", t) + m.pack(mav))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ulog", type=Path, default=SHARED / "pyulog_sample_px4_events.ulg")
    ap.add_argument("--bin", type=Path, default=SHARED / "amc_backend_log_80k.bin")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "gcs.tlog"
        _write_tlog(tlog, 60.0)
        cases = [("ULog", args.ulog, _pyulog, "pyulog", _sdk_writer),
                 ("DataFlash", args.bin, _dfreader, "DFReader", _sdk_writer),
                 ("tlog", tlog, _tlog_reader, "pymavlink tlog", _bare_writer)]
        print(f"{'format':<10}{'MB':>7}{'bare reader':>16}{'MB/s':>8}{'import MB/s':>13}"
              f"{'ratio':>7}{'messages':>10}{'bare writer s':>15}{'vs reader+writer':>18}"
              f"{'mcap py s':>11}")
        for name, path, bare, bare_name, writer in cases:
            if not path.exists():
                print(f"{name:<10} skipped: {path} not found")
                continue
            mb = path.stat().st_size / 1e6
            out = Path(tmp) / f"{name}.mcap"
            import_log(path, out)  # once first: the readers' and writers' imports
            t_bare, t_imp = _best_of([lambda p=path, f=bare: f(p),
                                      lambda p=path, o=out: import_log(p, o)], args.repeat)
            msgs = _messages_of(out)
            t_w = _best(lambda m=msgs, o=Path(tmp) / "bare.mcap", f=writer: f(m, o),
                        args.repeat)
            t_py = _best(lambda m=msgs, o=Path(tmp) / "bare.mcap": _bare_writer(m, o),
                         args.repeat)
            print(f"{name:<10}{mb:>7.2f}{bare_name:>16}{mb / t_bare:>8.2f}{mb / t_imp:>13.2f}"
                  f"{t_imp / t_bare:>7.2f}{len(msgs):>10}{t_w:>15.3f}"
                  f"{t_imp / (t_bare + t_w):>18.2f}{t_py:>11.3f}")


if __name__ == "__main__":
    main()
