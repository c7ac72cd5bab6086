"""Parameter download from the real ArduPilot SITL: MAVFTP ``@PARAM/param.pck`` against
PARAM_REQUEST_LIST, side by side on each link, in the same run.

Starts ArduCopter SITL (``../shared/sitl``, or ``--sitl`` / ``$MAVQUAD_SITL_DIR``) with its
own physics (``--model quad``) and ``copter.parm``, MAVLink on TCP 5760 (``--serial0``) and
on UDP to ``--udp-port`` (``--serial2 udpclient``); ``--instance N`` moves ArduPilot's ports
by 10 N. ``--loss P`` adds a UDP link through ``sitl-bridge relay``, losing P of the
datagrams each way (on ``--serial1``). ``--connect URL`` (repeatable) measures a vehicle
already reachable at URL too (a serial radio, a pty relay; without ``--loss``, ``--serial1
tcp:2``, TCP 5762, is left free for one); ``--connect`` without ``--start`` starts nothing.

On each link, after one download not timed, the two methods alternate ``--repeat`` times
(so load on the machine falls on both alike): the wall time of ``download_all`` (identify
excluded), the bytes received during it, and the ratio of the medians list / ftp. Each FTP
download is checked against the list download before it, name, type and value.

UDP is measured first. The ArduPilot 4.7.0-dev of ../shared/sitl (commit 90700977) checks,
before each FTP reply on any link, for room on the link that first used FTP (its FTP worker
belongs to that link's GCS_MAVLINK): once a TCP client that used FTP first has gone, MAVFTP
answers nothing on any link until a client connects to that port again (measured; later
ArduPilot checks the replying link).

Run:  flock /tmp/mavquad-alone.lock .venv/bin/python benchmarks/params_download.py --repeat 5
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import struct
import sys
import time
from pathlib import Path

from sitl_bridge.link.client import identify
from sitl_bridge.link.transport import open_link
from sitl_bridge.params.upload import download_all
from sitl_bridge.stacks.ardupilot import BASE_PORT, ardupilot_root
from sitl_bridge.stacks.launch import StackProcess, sitl_dir, temp_cwd

#: Where the relay listens for ArduPilot when --loss is given (it forwards to --udp-port + 1).
RELAY_OFFSET = 1


def _f32(v: float) -> bytes:
    return struct.pack("<f", v)


def _start(sitl: str | None, instance: int, udp_port: int, loss: float, cwd: Path
           ) -> list[StackProcess]:
    """ArduCopter (and the relay), in ``cwd``; returns what to stop."""
    root = ardupilot_root(sitl_dir(sitl))
    procs = []
    to_ardu = 0
    if loss > 0:
        procs.append(StackProcess("relay", [sys.executable, "-m", "sitl_bridge.cli", "relay",
                                            "--listen", f"udpin:127.0.0.1:{udp_port + 100}",
                                            "--to", f"127.0.0.1:{udp_port + RELAY_OFFSET}",
                                            "--loss", str(loss)], cwd))
        to_ardu = udp_port + 100
    # SERIAL1 and 2 speak MAVLink by default (SERIAL3 is the GPS: taking it changes the
    # parameter list), so the lossy UDP link takes SERIAL1 from the TCP 5762 hook
    serial1 = f"udpclient:127.0.0.1:{to_ardu}" if loss > 0 else "tcp:2"
    procs.append(StackProcess("arducopter", [
        str(root / "arducopter"), "--model", "quad", "--speedup", "1", "-w", f"-I{instance}",
        "--defaults", str(root / "copter.parm"), "--serial0", "tcp:0", "--serial1", serial1,
        "--serial2", f"udpclient:127.0.0.1:{udp_port}"], cwd))
    tcp = BASE_PORT + 10 * instance
    up = procs[-1].wait_for_output(rf"SERIAL0 on TCP port {tcp}|bind failed on port \d+", 60)
    if "failed" in up.group(0):
        raise SystemExit(f"arducopter: {up.group(0)} (another SITL there? try --instance)")
    time.sleep(3.0)  # the boot sets sensor ids and calibrations: let them settle
    return procs


def measure(url: str, repeat: int) -> tuple[int, dict[str, list[tuple[float, int]]]]:
    """The vehicle's parameter count, and (seconds, bytes received) per download, per
    method, on ``url``."""
    link = open_link(url)
    out: dict[str, list[tuple[float, int]]] = {"ftp": [], "list": []}
    try:
        info = identify(link, 30)
        listed = download_all(link, info, method="list")  # not timed
        for _ in range(repeat):
            for method in ("ftp", "list"):
                rx0, t0 = link.bytes_rx, time.monotonic()
                pf = download_all(link, info, method=method)
                out[method].append((time.monotonic() - t0, link.bytes_rx - rx0))
                if method == "ftp":
                    bad = [n for n, v in pf.values.items() if pf.types[n] != listed.types[n]
                           or _f32(v) != _f32(listed.values[n])]
                    if list(pf.values) != list(listed.values) or len(bad) > 5:
                        raise SystemExit(f"{url}: MAVFTP and the list differ: {bad[:10]}")
                else:
                    listed = pf
    finally:
        link.close()
    return len(listed.values), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--connect", action="append", default=[], metavar="URL",
                    help="also measure a vehicle at URL (without --start: only these)")
    ap.add_argument("--start", action="store_true",
                    help="start ArduPilot SITL even with --connect (the default without)")
    ap.add_argument("--sitl", help="the SITL folder (default $MAVQUAD_SITL_DIR or "
                    "../shared/sitl)")
    ap.add_argument("--instance", type=int, default=0,
                    help="ArduPilot's -I: TCP on 5760 + 10 x this")
    ap.add_argument("--udp-port", type=int, default=14591)
    ap.add_argument("--loss", type=float, default=0.0,
                    help="also through the fault relay, losing this fraction each way")
    args = ap.parse_args()
    urls: list[tuple[str, str]] = []
    procs: list[StackProcess] = []
    cwd = temp_cwd("bench-params")
    try:
        if args.start or not args.connect:
            procs = _start(args.sitl, args.instance, args.udp_port, args.loss, cwd)
            # UDP first: this ArduPilot sends every FTP reply only while the link that first
            # asked for FTP has room (below), and a closed TCP client has none
            urls.append(("UDP", f"udpin:127.0.0.1:{args.udp_port}"))
            if args.loss > 0:
                urls.append((f"UDP, {args.loss:g} loss each way",
                             f"udpin:127.0.0.1:{args.udp_port + RELAY_OFFSET}"))
            urls.append(("TCP", f"tcp:127.0.0.1:{BASE_PORT + 10 * args.instance}"))
        urls += [(u, u) for u in args.connect]
        print(f"{'link':<24}{'params':>7}{'ftp s (min-max)':>22}{'ftp kB':>8}"
              f"{'list s (min-max)':>22}{'list kB':>8}{'list/ftp':>10}")
        for name, url in urls:
            count, got = measure(url, args.repeat)
            cells = []
            for method in ("ftp", "list"):
                ts = [t for t, _b in got[method]]
                kb = statistics.median(b for _t, b in got[method]) / 1000
                cells.append(f"{statistics.median(ts):>10.3f} ({min(ts):.3f}-{max(ts):.3f})"
                             f"{kb:>8.1f}")
            ratio = (statistics.median(t for t, _b in got["list"])
                     / statistics.median(t for t, _b in got["ftp"]))
            print(f"{name:<24}{count:>7}{cells[0]}{cells[1]}{ratio:>9.2f}x",
                  flush=True)
    finally:
        for p in reversed(procs):
            p.stop()
        shutil.rmtree(cwd, ignore_errors=True)


if __name__ == "__main__":
    main()
