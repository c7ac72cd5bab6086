"""SITL timing: lockstep real-time factors beside the floor, and real-time latency.

* Lockstep (vehicle ``--lockstep``, 1 kHz physics, 250 Hz control; streamer recording to
  MCAP, as a user runs them): real-time factor = simulated s / wall s,
  - **flight only**: the streamer's own wall time of the flight (start-up excluded);
  - **whole command**: ``sitl-bridge fly --duration D --record f.mcap`` from spawn to exit,
    against a vehicle already running (what a user waits for);
  each with the default placement (both processes pin themselves to one CPU chosen from
  the port) and with ``--cpu any`` (left to the scheduler).
* Floor, measured in the same run, both processes pinned to one CPU:
  - a UDP ping-pong of one ~60-byte datagram between two Python processes;
  - the same carrying what lockstep needs: pymavlink decode of the setpoint, 4 RK4 steps and
    pymavlink encode of ATTITUDE on one side, pymavlink decode of ATTITUDE and encode of a
    setpoint on the other;
  as rounds per second, and as real-time factor at one round per 4 ms control period.
* Real time: the vehicle stamps each setpoint's arrival against the sender's
  ``time_usec`` (both processes read the same CLOCK_MONOTONIC); p50/p99 in us, beside the
  raw UDP round trip.

Every figure is the median of ``--repeat`` runs; the machine's load average is printed with
them (the figures are only comparable within one run, as ratios to the floor).

Run:  .venv/bin/python benchmarks/sitl.py [--duration 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PERIOD_S = 0.004  # the 250 Hz control period: one round per period


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _bridge(*args: str) -> list[str]:
    return [sys.executable, "-m", "sitl_bridge.cli", *args]


def _wait_port_file(path: Path, proc: subprocess.Popen[str]) -> int:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            return int(path.read_text())
        except (OSError, ValueError):
            if proc.poll() is not None:
                raise SystemExit(f"vehicle exited: {proc.communicate()[1]}") from None
            time.sleep(0.01)
    raise SystemExit("vehicle did not bind")


def _flight(design: Path, tmp: Path, duration: float, lockstep: bool, cpu: list[str],
            record: bool = True, stats: Path | None = None) -> tuple[float, float, float]:
    """(simulated s, flight wall s, whole-command wall s) of one flight."""
    port_file = tmp / "sim.port"
    port_file.unlink(missing_ok=True)
    sim = subprocess.Popen(_bridge("sim", "--listen", "udpin:127.0.0.1:0", "--port-file",
                                   str(port_file), *(["--lockstep"] if lockstep else []),
                                   *(["--stats", str(stats)] if stats else []), *cpu),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = _wait_port_file(port_file, sim)
        t0 = time.perf_counter()
        out = subprocess.run(_bridge("fly", "--design", str(design), "--connect",
                                     f"udpout:127.0.0.1:{port}", "--duration", str(duration),
                                     *cpu, *(["--record", str(tmp / "f.mcap")] if record
                                             else [])),
                             capture_output=True, text=True, timeout=600, check=True).stdout
        whole = time.perf_counter() - t0
    finally:
        sim.terminate()
        sim.communicate(timeout=10)
    m = re.search(r"([\d.]+) s simulated in ([\d.]+) s wall", out)
    assert m, out
    return float(m.group(1)), float(m.group(2)), whole


_PONG = r"""
import os, socket, sys
cpu, work = int(sys.argv[1]), sys.argv[2] == "1"
if cpu >= 0:
    os.sched_setaffinity(0, {cpu})
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
if work:
    from pymavlink.dialects.v20 import common as mavlink
    from mavquad.airframe import Airframe
    from sitl_bridge.sim.physics import BodyParams, initial_state, make_stepper
    class Out:
        def write(self, b): self.b = bytes(b)
    out = Out()
    mav = mavlink.MAVLink(out, 1, 1)
    rx = mavlink.MAVLink(None, 1, 1)
    step = make_stepper(BodyParams.of(Airframe.paper()))
    st = initial_state(0.3, -0.2, 0.1)
print(s.getsockname()[1], flush=True)
n = 0
while True:
    d, a = s.recvfrom(2048)
    if d == b"quit":
        break
    if work:
        sp = rx.decode(bytearray(d))
        tq = (sp.controls[0] * 0.1, sp.controls[1] * 0.1, sp.controls[2] * 0.1)
        for _ in range(4):
            st = step(st, tq, 0.001)
        n += 1
        mav.send(mav.attitude_encode(n * 4, st[1], st[2], st[3], st[4], st[5], st[6]))
        d = out.b
    s.sendto(d, a)
"""


def _pingpong(rounds: int, cpu: int, work: bool) -> float:
    """Rounds per second of a UDP ping-pong between this process and a child, both on
    ``cpu`` (-1: unpinned); ``work``: with the pymavlink codec and the RK4 steps."""
    child = subprocess.Popen([sys.executable, "-c", _PONG, str(cpu), "1" if work else "0"],
                             stdout=subprocess.PIPE, text=True, cwd=ROOT,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert child.stdout is not None
    port = int(child.stdout.readline())
    mine = os.sched_getaffinity(0)
    if cpu >= 0:
        os.sched_setaffinity(0, {cpu})
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = ("127.0.0.1", port)
    try:
        if work:
            from pymavlink.dialects.v20 import common as mavlink

            class _Out:
                b = b""

                def write(self, b: bytes) -> None:
                    self.b = bytes(b)

            out = _Out()
            mav = mavlink.MAVLink(out, 255, 190)
            rx = mavlink.MAVLink(None, 255, 190)
            t0 = 0.0
            for i in range(rounds + 200):
                if i == 200:
                    t0 = time.perf_counter()
                mav.send(mav.set_actuator_control_target_encode(i, 0, 1, 1,
                                                                [0.1, -0.2, 0.05, 0, 0, 0, 0, 0]))
                s.sendto(out.b, addr)
                att = rx.decode(bytearray(s.recvfrom(2048)[0]))
                _x = (att.roll, att.rollspeed, att.pitch, att.pitchspeed, att.yaw, att.yawspeed)
        else:
            payload = b"x" * 60  # about one SET_ACTUATOR_CONTROL_TARGET frame
            for i in range(rounds + 200):
                if i == 200:
                    t0 = time.perf_counter()
                s.sendto(payload, addr)
                s.recvfrom(2048)
        rate = rounds / (time.perf_counter() - t0)
    finally:
        s.sendto(b"quit", addr)
        child.wait(timeout=10)
        s.close()
        os.sched_setaffinity(0, mine)
    return rate


def _udp_rtt(n: int = 2000) -> np.ndarray:
    echo = subprocess.Popen([sys.executable, "-c", _PONG, "-1", "0"], stdout=subprocess.PIPE,
                            text=True)
    assert echo.stdout is not None
    port = int(echo.stdout.readline())
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rtts = []
    for i in range(n + 100):
        t0 = time.perf_counter_ns()
        s.sendto(b"x" * 60, ("127.0.0.1", port))
        s.recvfrom(2048)
        if i >= 100:  # warm-up
            rtts.append((time.perf_counter_ns() - t0) / 1000.0)
        time.sleep(0.0005)
    s.sendto(b"quit", ("127.0.0.1", port))
    echo.wait(timeout=5)
    s.close()
    return np.array(rtts)


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} CPUs"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per flight")
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (median)")
    ap.add_argument("--rounds", type=int, default=20000, help="ping-pong rounds per floor run")
    args = ap.parse_args()
    med = statistics.median
    print(f"start: {_load()}")
    cpu = max(os.sched_getaffinity(0))
    placements = (("default placement (both on one CPU)", [], True),
                  ("default placement, recording off", [], False),
                  ("--cpu any (the scheduler's placement)", ["--cpu", "any"], True))
    raw: list[float] = []
    work: list[float] = []
    runs: dict[str, list[tuple[float, float, float]]] = {name: [] for name, _c, _r in placements}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        design = tmp / "design.json"
        subprocess.run([sys.executable, "-m", "mavquad.cli", "design", "--samples", "1000",
                        "-o", str(design)], check=True, capture_output=True)
        for _ in range(args.repeat):  # interleaved: floor and flights see the same load
            raw.append(_pingpong(args.rounds, cpu, False))
            work.append(_pingpong(args.rounds // 4, cpu, True))
            for name, cpu_args, record in placements:
                runs[name].append(_flight(design, tmp, args.duration, True, cpu_args, record))
        rows = [(name, med(r[0] / r[1] for r in runs[name]), med(r[0] / r[2] for r in runs[name]))
                for name, _c, _r in placements]
        floor_raw, floor_work = med(raw), med(work)
        stats = tmp / "rt.json"
        _flight(design, tmp, min(args.duration, 10.0), False, [], record=False, stats=stats)
        lat = np.array(json.loads(stats.read_text())["latency_us"])
    rtt = _udp_rtt()
    print(f"end: {_load()}")
    rtf_raw, rtf_work = floor_raw * PERIOD_S, floor_work * PERIOD_S
    print(f"\nfloor, same run, two Python processes pinned to CPU {cpu} (median of "
          f"{args.repeat}):")
    print(f"  UDP ping-pong:                               {floor_raw:8.0f} rounds/s = "
          f"{rtf_raw:6.1f}x real time at one round per 4 ms")
    print(f"  + pymavlink encode/decode + 4 RK4 steps:     {floor_work:8.0f} rounds/s = "
          f"{rtf_work:6.1f}x real time")
    print(f"\nlockstep flight of {args.duration:g} s simulated, 1 kHz physics / 250 Hz control, "
          f"recording on unless said (median of {args.repeat}):")
    print(f"  {'placement':<40}{'flight only':>12}{'whole command':>15}"
          f"{'flight / floor+work':>21}")
    for name, flight, whole in rows:
        print(f"  {name:<40}{flight:>11.1f}x{whole:>14.1f}x{flight / rtf_work:>20.2f}x")
    p50, p99 = np.percentile(lat, [50, 99])
    r50, r99 = np.percentile(rtt, [50, 99])
    print(f"\nreal time: setpoint-to-apply latency over {lat.size} setpoints: p50 {p50:.0f} us, "
          f"p99 {p99:.0f} us")
    print(f"floor, same run: raw UDP round trip between two processes: p50 {r50:.0f} us, "
          f"p99 {r99:.0f} us (one way ~{r50 / 2:.0f} us)")
    print(f"p99 latency minus p99 round trip: {p99 - r99:+.0f} us (target: within 1000 us)")


if __name__ == "__main__":
    main()
