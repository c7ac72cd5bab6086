"""SITL timing: lockstep real-time factor, and real-time setpoint-to-apply latency.

* Lockstep: vehicle (``--lockstep``, 1 kHz physics, 250 Hz control) and streamer as two
  processes on loopback, free and pinned to one core; real-time factor = simulated seconds
  / wall seconds of the flight (start-up excluded: the streamer reports its own wall time).
* Real time: the vehicle stamps each setpoint's arrival against the sender's
  ``time_usec`` (both processes read the same CLOCK_MONOTONIC); p50/p99 in us.
* Floor, measured in the same run: raw UDP round trip between two processes (a Python echo
  server and client, 2000 pings), p50/p99 in us, and its half as the one-way floor.

Run:  .venv/bin/python benchmarks/sitl.py [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _bridge(*args: str) -> list[str]:
    return [sys.executable, "-m", "sitl_bridge.cli", *args]


def _flight(design: Path, duration: float, lockstep: bool, stats: Path,
            cpu: int | None = None, record: Path | None = None) -> tuple[float, float]:
    port = _free_port()
    pin = ["--cpu", str(cpu)] if cpu is not None else []
    sim = subprocess.Popen(_bridge("sim", "--listen", f"udpin:127.0.0.1:{port}", "--stats",
                                   str(stats), *(["--lockstep"] if lockstep else []), *pin),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.0)
        out = subprocess.run(_bridge("fly", "--design", str(design), "--connect",
                                     f"udpout:127.0.0.1:{port}", "--duration", str(duration),
                                     *pin, *(["--record", str(record)] if record else [])),
                             capture_output=True, text=True, timeout=600, check=True).stdout
    finally:
        sim.terminate()
        sim.communicate(timeout=10)
    m = re.search(r"([\d.]+) s simulated in ([\d.]+) s wall", out)
    assert m, out
    return float(m.group(1)), float(m.group(2))


_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    d, a = s.recvfrom(2048)
    if d == b"quit":
        break
    s.sendto(d, a)
"""


def _udp_rtt(n: int = 2000) -> np.ndarray:
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    assert echo.stdout is not None
    port = int(echo.stdout.readline())
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    payload = b"x" * 60  # about one SET_ACTUATOR_CONTROL_TARGET frame
    rtts = []
    for i in range(n + 100):
        t0 = time.perf_counter_ns()
        s.sendto(payload, ("127.0.0.1", port))
        s.recvfrom(2048)
        if i >= 100:  # warm-up
            rtts.append((time.perf_counter_ns() - t0) / 1000.0)
        time.sleep(0.0005)
    s.sendto(b"quit", ("127.0.0.1", port))
    echo.wait(timeout=5)
    s.close()
    return np.array(rtts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per flight")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        design = Path(tmp) / "design.json"
        subprocess.run([sys.executable, "-m", "mavquad.cli", "design", "--samples", "1000",
                        "-o", str(design)], check=True, capture_output=True)
        for cpu, where, rec in ((None, "on any core", None),
                                (0, "both pinned to CPU 0 (--cpu 0)", None),
                                (0, "both pinned to CPU 0 (--cpu 0)", Path(tmp) / "f.mcap")):
            sim_s, wall_s = _flight(design, args.duration, True, Path(tmp) / "lock.json", cpu,
                                    rec)
            print(f"lockstep, 1 kHz physics / 250 Hz control, {where}, recording "
                  f"{'on' if rec else 'off'}: {sim_s:.1f} s simulated in {wall_s:.2f} s wall = "
                  f"{sim_s / wall_s:.1f}x real time")
        _flight(design, min(args.duration, 10.0), False, Path(tmp) / "rt.json")
        lat = np.array(json.loads((Path(tmp) / "rt.json").read_text())["latency_us"])
    rtt = _udp_rtt()
    p50, p99 = np.percentile(lat, [50, 99])
    r50, r99 = np.percentile(rtt, [50, 99])
    print(f"real time: setpoint-to-apply latency over {lat.size} setpoints: p50 {p50:.0f} us, "
          f"p99 {p99:.0f} us")
    print(f"floor, same run: raw UDP round trip between two processes: p50 {r50:.0f} us, "
          f"p99 {r99:.0f} us (one way ~{r50 / 2:.0f} us)")
    print(f"p99 latency minus p99 round trip: {p99 - r99:+.0f} us (target: within 1000 us)")


if __name__ == "__main__":
    main()
