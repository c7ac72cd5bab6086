"""SITL loopback flights: the vehicle and the streamer as separate processes (real UDP)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from sitl_procs import bridge, fly, free_udp_port, running_sim

from mavquad.design import design_from_dict

#: |telemetry - flown-plant prediction| allowed at 0.25, 0.5 and 1.0 s, rad. The prediction
#: (lag and hold, linear) leaves out the rotor gyro coupling, body vs Euler rates at 0.3 rad,
#: the real-time loop's latency and stalls, and 0.002 rad noise: measured 0.012-0.036 rad over
#: runs on a busy machine and 0.049 under a two-core CPU hog (a period of delay moves the
#: prediction by only 0.0006: it is the stalls); with the rate gains halved the prediction
#: itself moves by 0.109 (roll, 0.5 s) and 0.068 rad (pitch, 1 s), beyond it.
PREDICTION_TOL_RAD = 0.06
#: Largest |angle| allowed over t in [2, 10] s once converged, rad.
SETTLED_TOL_RAD = 0.015


def _trace(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1)


def _flown_response(k: np.ndarray, b: np.ndarray, tau_s: float, period_s: float = 0.004,
                    t_end_s: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """The paper's initial-condition response on the plant that flies: each axis's lag,
    the command -K x held for a period (ZOH), by the exact matrix exponential."""
    from scipy.linalg import expm

    from mavquad.response import PAPER_X0

    a = np.zeros((9, 9))
    bm = np.zeros((9, 3))
    for i in range(3):
        a[2 * i, 2 * i + 1] = 1.0
        a[2 * i + 1, 6 + i] = b[i]
        a[6 + i, 6 + i] = -1.0 / tau_s
        bm[6 + i, i] = 1.0 / tau_s
    aug = np.zeros((12, 12))
    aug[:9, :9], aug[:9, 9:] = a * period_s, bm * period_s
    e = expm(aug)
    phi, gam = e[:9, :9], e[:9, 9:]
    n = int(round(t_end_s / period_s)) + 1
    x = np.zeros(9)
    x[:6] = PAPER_X0
    out = np.zeros((n, 6))
    for j in range(n):
        out[j] = x[:6]
        x = phi @ x + gam @ (-k @ x[:6])
    return out, np.arange(n) * period_s


def _check_against_design(trace: np.ndarray, design_path: Path, duration_s: float = 10.0
                          ) -> None:
    """The trace follows the design's predicted response over its first second and stays
    settled from 2 s to its end (the whole ``duration_s`` flown)."""
    d = design_from_dict(json.loads(design_path.read_text()))
    t = trace[:, 0]
    assert t[-1] >= duration_s - 0.1
    pred, grid = _flown_response(d.k, d.airframe.b(), d.airframe.actuator_tau_s)
    for tt in (0.25, 0.5, 1.0):
        i = int(np.argmin(np.abs(t - tt)))
        j = int(np.argmin(np.abs(grid - t[i])))
        for col in (0, 2, 4):
            err = abs(trace[i, 1 + col] - pred[j, col])
            assert err < PREDICTION_TOL_RAD, f"state {col} at {t[i]:.3f} s off by {err:.4f} rad"
    late = trace[t >= 2.0]
    assert np.max(np.abs(late[:, [1, 3, 5]])) < SETTLED_TOL_RAD


#: Real-time flights (the serial part of `make unit` waits for them): the response is checked
#: over the first second and settled from 2 s on, so 5 s gives 3 s of settled flight.
REAL_TIME_FLIGHT_S = 5.0


@pytest.mark.alone  # real time: the identified poles move when the flight shares its core
@pytest.mark.parametrize("mode", ["offboard", "onboard"])
def test_real_time_flight_follows_the_design(mode: str, design_json: Path,
                                             tmp_path: Path) -> None:
    port = free_udp_port()
    trace = tmp_path / "trace.csv"
    with running_sim(port) as sim:
        out = fly(port, design_json, "--mode", mode, "--duration", str(REAL_TIME_FLIGHT_S),
                  "--trace", str(trace))
        assert out.returncode == 0, out.stderr
    received = int(out.stdout.split(" ATTITUDE received")[0].split()[-1])
    late = int(out.stdout.split("ATTITUDE received, ")[1].split(" late or lost")[0])
    # the count of late or lost ATTITUDE, redone from the trace's stamps: each gap of more
    # than 1.5 periods of 4 ms (250 Hz) hides round(gap / 4 ms) - 1 of them
    stamps_ms = np.round(_trace(trace)[:, 0] * 1000).astype(int)
    assert len(stamps_ms) == received
    gaps = np.diff(stamps_ms)
    assert late == sum(round(int(g) / 4) - 1 for g in gaps if g > 6)
    summary = sim.stdout
    assert "sitl-bridge sim:" in summary
    if mode == "offboard":
        assert "setpoints (0 refused)" in summary
    else:
        assert "18 parameters set (0 refused)" in summary
    _check_against_design(_trace(trace), design_json, REAL_TIME_FLIGHT_S)


@pytest.mark.alone  # "fast" is a wall time
def test_lockstep_is_deterministic_and_fast(design_json: Path, tmp_path: Path) -> None:
    traces = []
    for n in range(2):
        port = free_udp_port()
        trace = tmp_path / f"trace{n}.csv"
        with running_sim(port, "--lockstep", "--seed", "7"):
            t0 = time.monotonic()
            out = fly(port, design_json, "--duration", "10", "--trace", str(trace))
            wall = time.monotonic() - t0
        assert out.returncode == 0, out.stderr
        assert wall < 10.0  # lockstep runs faster than real time (process start included)
        traces.append(_trace(trace))
    np.testing.assert_array_equal(traces[0], traces[1])
    _check_against_design(traces[0], design_json)


def test_watchdog_fails_safe_and_holds_level(design_json: Path) -> None:
    port = free_udp_port()
    with running_sim(port):
        streamer = subprocess.Popen(bridge("fly", "--design", str(design_json), "--connect",
                                           f"udpout:127.0.0.1:{port}", "--duration", "30",
                                           "--init", "0.0,0.0,0.0"),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                         dialect="common")
        try:
            # until the streamer has armed the vehicle (its HEARTBEAT says so) and flown it for
            # 1 s of the vehicle's time (ATTITUDE time_boot_ms), so that its setpoints reached
            # the vehicle (the watchdog guards only a vehicle that has had one), however long
            # a busy machine takes to start it
            deadline = time.monotonic() + 60.0
            armed_ms: int | None = None
            now_ms = 0
            while armed_ms is None or now_ms < armed_ms + 1000:
                assert time.monotonic() < deadline, "the streamer never armed and flew the vehicle"
                assert streamer.poll() is None, streamer.stderr.read() if streamer.stderr else ""
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                m = gcs.recv_match(type=["HEARTBEAT", "ATTITUDE"], blocking=True, timeout=0.2)
                if m is None:
                    continue
                if m.get_type() == "ATTITUDE":
                    now_ms = m.time_boot_ms
                elif armed_ms is None and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                    armed_ms = now_ms
            streamer.kill()  # the streamer dies mid-flight: setpoints stop
            streamer.communicate(timeout=5)
            # kick the vehicle off level so "holds level" means something
            gcs.mav.command_long_send(1, 1, 31010, 0, 0.2, -0.1, 0, 0, 0, 0, 0)
            # until the failsafe and the reset are announced and 4 s of the vehicle's time have
            # passed since the first ATTITUDE after both; the last of those 4 s is judged
            texts: list[str] = []
            atts: list[tuple[int, float, float]] = []
            failsafe_ms: int | None = None
            deadline = time.monotonic() + 60.0
            while failsafe_ms is None or not atts or atts[-1][0] < failsafe_ms + 4000:
                assert time.monotonic() < deadline, f"no failsafe + reset or 4 s: {texts}"
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                m = gcs.recv_match(type=["STATUSTEXT", "ATTITUDE"], blocking=True, timeout=0.2)
                if m is None:
                    continue
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                else:
                    if failsafe_ms is None and any("failsafe" in t for t in texts) and any(
                            t.startswith("reset:") for t in texts):
                        failsafe_ms = m.time_boot_ms
                    atts.append((m.time_boot_ms, m.roll, m.pitch))
        finally:
            gcs.close()
    assert any("failsafe" in t for t in texts), texts
    assert failsafe_ms is not None
    settled = [a for a in atts if a[0] >= failsafe_ms + 3000]
    assert settled, "no ATTITUDE after the failsafe"
    assert max(abs(r) for _, r, _ in settled) < 0.02
    assert max(abs(p) for _, _, p in settled) < 0.02


def test_fly_without_vehicle_exits_3(design_json: Path) -> None:
    port = free_udp_port()
    out = fly(port, design_json, "--heartbeat-timeout", "1.5")  # fails if it hangs 60 s
    assert out.returncode == 3
    # the 1.5 s asked for, not the default (a wall-clock bound here failed under load: the
    # process start-up alone took 20-25 s)
    assert "no heartbeat" in out.stderr
    assert "within 1.5 s" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr


def test_fly_says_when_the_design_was_not_certified(design_json: Path, tmp_path: Path) -> None:
    """A document whose certificate failed flies (a simulation may show what such gains do),
    but the first line says so; here against no vehicle, so the flight itself ends at once."""
    doc = json.loads(design_json.read_text())
    doc["certificate"]["passed"] = False
    doc["certificate"]["reason"] = "the disks tightened by the margin are empty"
    failed = tmp_path / "failed.json"
    failed.write_text(json.dumps(doc))
    out = fly(free_udp_port(), failed, "--heartbeat-timeout", "0.5")
    assert out.returncode == 3
    assert out.stderr.splitlines()[0] == (
        f"sitl-bridge fly: warning: {failed}: the design's certificate FAILED (the disks "
        "tightened by the margin are empty): the flight shows what these gains do, not a "
        "certified design")
    passed = fly(free_udp_port(), design_json, "--heartbeat-timeout", "0.5")
    assert passed.returncode == 3
    assert "certificate" not in passed.stderr


def test_sim_stops_cleanly_on_sigterm() -> None:
    port = free_udp_port()
    with running_sim(port) as sim:
        time.sleep(0.5)
    assert sim.returncode == 0
    assert "simulated" in sim.stdout


#: A script that starts two vehicles, one with ``--exit-with-parent`` and one without (the
#: control), and a relay in front of the first with it, writes their pids, and waits.
_PARENT = """
import subprocess, sys, time
from pathlib import Path
d = Path(sys.argv[1])
cmd = [sys.executable, "-m", "sitl_bridge.cli"]
def start(name, *args):
    p = subprocess.Popen([*cmd, *args, "--listen", "udpin:127.0.0.1:0", "--port-file",
                          str(d / (name + ".port"))], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    while not (d / (name + ".port")).exists():
        assert p.poll() is None, name
        time.sleep(0.01)
    return p
sim = start("sim", "sim", "--lockstep", "--stats", str(d / "stats.json"), "--exit-with-parent")
port = int((d / "sim.port").read_text())
relay = start("relay", "relay", "--to", f"127.0.0.1:{port}", "--exit-with-parent")
control = start("control", "sim", "--lockstep")
(d / "pids").write_text(f"{sim.pid} {relay.pid} {control.pid}")
time.sleep(600)
"""


def _running(pid: int) -> bool:
    """The process exists and has not exited (an orphan nobody reaped is a zombie: exited)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_exit_with_parent_leaves_nothing_behind_a_killed_script(tmp_path: Path) -> None:
    import os
    import signal
    import sys

    parent = subprocess.Popen([sys.executable, "-c", _PARENT, str(tmp_path)])
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "pids").exists():
            assert parent.poll() is None, "the script exited early"
            assert time.monotonic() < deadline, "the script did not start its processes"
            time.sleep(0.05)
        pids = [int(v) for v in (tmp_path / "pids").read_text().split()]
        parent.send_signal(signal.SIGKILL)  # no clean-up of its own
        parent.wait(timeout=30)
        deadline = time.monotonic() + 30
        while _running(pids[0]) or _running(pids[1]):
            assert time.monotonic() < deadline, "a process with --exit-with-parent outlived it"
            time.sleep(0.1)
        assert (tmp_path / "stats.json").exists()  # the vehicle stopped cleanly (as on SIGTERM)
        assert _running(pids[2])  # without the option a vehicle outlives its parent
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for pid in pids:
            if _running(pid):
                os.kill(pid, signal.SIGTERM)


def _until_armed(port: int, streamer: subprocess.Popen[str], timeout_s: float = 60.0) -> None:
    """Until the vehicle on ``port`` says (HEARTBEAT) that the streamer armed it."""
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                     dialect="common")
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            assert time.monotonic() < deadline, "the streamer never armed the vehicle"
            assert streamer.poll() is None, streamer.stderr.read() if streamer.stderr else ""
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                return
    finally:
        gcs.close()


def test_streamer_stops_when_telemetry_goes_stale(design_json: Path) -> None:
    port = free_udp_port()
    with running_sim(port) as sim:
        streamer = subprocess.Popen(bridge("fly", "--design", str(design_json), "--connect",
                                           f"udpout:127.0.0.1:{port}", "--duration", "30"),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _until_armed(port, streamer)  # a busy machine takes a while to start the streamer
        sim.proc.kill()  # the vehicle vanishes mid-flight
        out, err = streamer.communicate(timeout=20)
    assert streamer.returncode == 4
    assert "ATTITUDE stale" in err
    assert "Traceback" not in err
