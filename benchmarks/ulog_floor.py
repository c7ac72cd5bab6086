"""What a ULog import through the Foxglove SDK's MCAP writer costs at the least, beside pyulog.

Issue #14 asks for an import within 2x of the bare reader (pyulog's ``ULog(path)``). This
times, on one ULog and in the same run, each part an import cannot do without, as a
multiple of pyulog's parse of the same file:

* the SDK writer alone, one message per logged sample, with payloads of a fixed size (8,
  48 and 350 bytes, the same bytes each time): the writer's cost per message, whatever the
  encoding;
* the SDK writer alone on the import's own JSON messages (``sitl-bridge log import``'s
  encoding, already made): zstd level 1 as the import writes, lz4, and uncompressed;
* the import's JSON encoding alone (pyulog's columns to one JSON document per sample).

Best of ``--repeat`` runs in CPU time (``time.process_time``), each part in turn (the timing
of ``benchmarks/logs.py``).

Run:  .venv/bin/python benchmarks/ulog_floor.py [--ulog FILE.ulg] [--repeat 7]
"""

from __future__ import annotations

import argparse
import contextlib
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

from logs import _best_of  # benchmarks/logs.py, beside this script: the same timing

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared" / "logs"


def _parse(path: Path) -> Any:
    from pyulog import ULog

    with contextlib.redirect_stdout(io.StringIO()):
        return ULog(str(path), disable_str_exceptions=True)


def _write(rows: list[tuple[str, int, bytes]], compression: Any, level: int) -> int:
    """The rows through the SDK's MCAP writer into memory; the file's size, bytes."""
    import foxglove
    from foxglove.mcap import MCAPWriteOptions

    fh = io.BytesIO()
    ctx = foxglove.Context()
    mcap = foxglove.open_mcap(fh, context=ctx, writer_options=MCAPWriteOptions(
        compression=compression, profile="", compression_level=level, compression_threads=0))
    schema = foxglove.Schema(name="x", encoding="jsonschema", data=b"{}")
    logs = {t: foxglove.Channel(t, message_encoding="json", context=ctx, schema=schema).base.log
            for t in {r[0] for r in rows}}
    for topic, t_us, data in rows:
        logs[topic](data, t_us * 1000)
    mcap.close()
    return fh.tell()


def main() -> int:
    from foxglove.mcap import MCAPCompression

    from sitl_bridge.logs.ulog import _encoded_rows
    from sitl_bridge.logs.writer import _ZSTD_LEVEL

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ulog", type=Path, default=SHARED / "pyulog_sample_px4_events.ulg")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    if not args.ulog.is_file():
        raise SystemExit(f"benchmarks/ulog_floor.py: {args.ulog}: no such file (--ulog FILE)")
    ulog = _parse(args.ulog)
    rows = list(_encoded_rows(ulog))
    n = len(rows)
    json_mb = sum(len(r[2]) for r in rows) / 1e6
    fixed = {size: [(t, ts, b"x" * size) for t, ts, _d in rows] for size in (8, 48, 350)}
    parts: list[tuple[str, Callable[[], object]]] = [
        ("pyulog ULog(path) (the baseline)", lambda: _parse(args.ulog)),
        *((f"SDK writer, {size}-byte messages, zstd {_ZSTD_LEVEL}",
           (lambda r=r: _write(r, MCAPCompression.Zstd, _ZSTD_LEVEL)))
          for size, r in fixed.items()),
        (f"SDK writer, the import's JSON, zstd {_ZSTD_LEVEL}",
         lambda: _write(rows, MCAPCompression.Zstd, _ZSTD_LEVEL)),
        ("SDK writer, the import's JSON, lz4", lambda: _write(rows, MCAPCompression.Lz4, 0)),
        ("SDK writer, the import's JSON, uncompressed", lambda: _write(rows, None, 0)),
        ("the import's JSON encoding alone", lambda: list(_encoded_rows(ulog))),
    ]
    times = _best_of([fn for _name, fn in parts], args.repeat)
    sizes = {"zstd": _write(rows, MCAPCompression.Zstd, _ZSTD_LEVEL),
             "lz4": _write(rows, MCAPCompression.Lz4, 0), "uncompressed": _write(rows, None, 0)}
    print(f"{args.ulog.name}: {args.ulog.stat().st_size / 1e6:.2f} MB, {n} messages "
          f"(samples and logged text), {json_mb:.1f} MB as the import's JSON; best of "
          f"{args.repeat} in CPU time")
    print(f"{'part':<48}{'ms':>8}{'x pyulog':>10}{'us/message':>12}")
    for (name, _fn), t in zip(parts, times, strict=True):
        print(f"{name:<48}{1e3 * t:>8.1f}{t / times[0]:>10.2f}{1e6 * t / n:>12.2f}")
    print("MCAP sizes of the import's JSON: " + ", ".join(f"{k} {v / 1e6:.2f} MB"
                                                          for k, v in sizes.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
