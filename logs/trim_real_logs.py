"""Cut a real-stack flight's own log down to a small reference case (a few hundred kB).

    .venv/bin/python logs/trim_real_logs.py SRC DST START_S END_S

keeps, of a PX4 ULog (pyulog reads and writes it), the topics the pole check reads, with the
samples in ``[START_S, END_S]`` (log time, s) and, for the state topics (armed, landed,
status), also the last sample before; of an ArduPilot DataFlash log (pymavlink's DFReader
reads it; each kept record is written back byte for byte), the format, unit, parameter,
version, text, arming and event records whole and ANG / RATE in the window. The values kept
are the logged ones, unchanged. Used to make ``logs/px4-sih-design.ulg`` and
``logs/ardupilot-json-design.bin`` from ``sitl-bridge autopilot`` flights (docs/logs.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ULOG_TOPICS = ("vehicle_attitude", "vehicle_angular_velocity", "vehicle_attitude_setpoint",
               "actuator_armed", "vehicle_land_detected", "vehicle_status")
ULOG_STATE = ("actuator_armed", "vehicle_land_detected", "vehicle_status")
DF_WHOLE = ("FMT", "FMTU", "UNIT", "MULT", "PARM", "VER", "MSG", "ARM", "EV")
DF_WINDOW = ("ANG", "RATE")


def trim_ulog(src: Path, dst: Path, start_s: float, end_s: float) -> None:
    """Write the trimmed ULog."""
    from pyulog import ULog

    ulog = ULog(str(src), list(ULOG_TOPICS))
    for d in ulog.data_list:
        t = np.asarray(d.data["timestamp"], dtype=float) / 1e6
        keep = (t >= start_s) & (t <= end_s)
        if d.name in ULOG_STATE:
            before = np.flatnonzero(t < start_s)
            if before.size:
                keep[before[-1]] = True
        d.data = {k: np.asarray(v)[keep] for k, v in d.data.items()}
    ulog._logged_messages = [m for m in ulog.logged_messages  # noqa: SLF001
                             if m.timestamp / 1e6 <= end_s]
    ulog.write_ulog(str(dst))


def trim_dataflash(src: Path, dst: Path, start_s: float, end_s: float) -> None:
    """Write the trimmed DataFlash log."""
    from pymavlink import DFReader

    r = DFReader.DFReader_binary(str(src), zero_time_base=False)
    out = bytearray()
    while True:
        m = r.recv_msg()
        if m is None:
            break
        kind = m.get_type()
        if kind in DF_WINDOW:
            t = float(getattr(m, "TimeUS", 0)) / 1e6
            if not start_s <= t <= end_s:
                continue
        elif kind not in DF_WHOLE:
            continue
        out += m.get_msgbuf()
    r.close()
    dst.write_bytes(bytes(out))


def main(argv: list[str]) -> int:
    """CLI: SRC DST START_S END_S."""
    if len(argv) != 4:
        sys.stderr.write(__doc__.strip().splitlines()[2].strip() + "\n")
        return 2
    src, dst = Path(argv[0]), Path(argv[1])
    start_s, end_s = float(argv[2]), float(argv[3])
    head = src.read_bytes()[:8]
    if head.startswith(b"ULog"):
        trim_ulog(src, dst, start_s, end_s)
    else:
        trim_dataflash(src, dst, start_s, end_s)
    sys.stdout.write(f"{dst}: {dst.stat().st_size / 1e3:.0f} kB\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
