"""Hostile bytes on the wire (#6): the vehicle and the streamer survive 100,000 fuzzed frames.

Seeded, counted and loopback-only; each run stops by itself. After the fuzzing a normal flight
must still pass the pole check.
"""

from __future__ import annotations

import collections
import json
import math
import subprocess
from pathlib import Path

import pytest
from sitl_procs import bridge, fly, free_udp_port, running_relay, running_sim

from sitl_bridge.link.fuzz import GROUND_MESSAGES, KINDS, hostile_frames
from sitl_bridge.link.transport import mavlink

FRAMES = 100_000
#: The streamer test injects at 20,000 frames/s at most and counts what the relay really sent:
#: all 100,000 in the lockstep flight (parsing them slows the flight down), on an idle machine
#: and on a busy one; fewer than this says the fuzzing itself did not happen.
MIN_INJECTED_MID_FLIGHT = 20_000


def test_hostile_frames_are_seeded_and_cover_every_kind() -> None:
    a = list(hostile_frames(7, 3000))
    assert a == list(hostile_frames(7, 3000))  # the same seed, the same frames
    assert a != list(hostile_frames(8, 3000))
    kinds = collections.Counter(k for k, _ in a)
    assert set(kinds) == set(KINDS)
    assert min(kinds.values()) > 3000 / len(KINDS) / 2  # drawn uniformly


def test_hostile_setpoints_are_never_applicable() -> None:
    mav = mavlink.MAVLink(None)
    n = 0
    for kind, frame in hostile_frames(3, 20_000, kinds=["hostile_values"]):
        msg = mav.decode(bytearray(frame))
        assert kind == "hostile_values"
        if msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET":
            n += 1
            c = msg.controls[:3]
            assert not all(math.isfinite(v) and abs(v) <= 1 for v in c), c
    assert n > 1000


def test_unknown_kind_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="unknown frame kinds \\['nonsense'\\]"):
        next(hostile_frames(1, 1, kinds=["nonsense"]))


def test_vehicle_survives_100k_fuzzed_frames_then_flies_a_passing_flight(
        design_json: Path, tmp_path: Path) -> None:
    port = free_udp_port()
    stats = tmp_path / "stats.json"
    log = tmp_path / "after_fuzz.mcap"
    with running_sim(port, "--lockstep", "--strict-params", "--stats", str(stats)) as sim:
        fz = subprocess.run(bridge("fuzz", "--connect", f"udpout:127.0.0.1:{port}", "--frames",
                                   str(FRAMES), "--seed", "11"),
                            capture_output=True, text=True, timeout=120, check=False)
        assert fz.returncode == 0, fz.stderr
        assert f"{FRAMES} hostile frames (seed 11)" in fz.stdout
        assert "answered all 401 PINGs" in fz.stdout  # alive after every 250 frames
        out = fly(port, design_json, "--duration", "10", "--record", str(log))
        assert out.returncode == 0, out.stderr
    assert sim.returncode == 0, sim.stderr
    assert "Traceback" not in sim.stderr
    st = json.loads(stats.read_text())
    assert st["datagrams_rx"] >= FRAMES  # every frame reached the vehicle's parser
    assert st["handler_errors"] == 0
    assert st["state_finite"]
    assert st["bad_frames"] > FRAMES // 3  # counted, and shown in the summary
    assert f"{st['bad_frames']} bad frames" in sim.stdout
    assert st["bad_setpoints"] > 100  # NaN / infinite / out-of-range torque refused
    assert st["params_set"] == 0  # every hostile PARAM_SET was refused
    ck = subprocess.run(bridge("check-log", str(log)), capture_output=True, text=True,
                        timeout=60, check=False)
    assert ck.returncode == 0, ck.stdout + ck.stderr
    assert "verdict: PASS" in ck.stdout


# a flood of 100,000 frames competes for the CPU with the parallel part of the suite: there its
# telemetry watchdog fired (1 run in 3); alone it passed every run
@pytest.mark.alone
def test_streamer_survives_100k_fuzzed_frames_mid_flight(design_json: Path,
                                                          tmp_path: Path) -> None:
    """Lockstep, so what is judged is what the hostile frames did to the flight, not what a
    CPU starved by parsing them did to a real-time control loop."""
    vport, rport = free_udp_port(), free_udp_port()
    log = tmp_path / "fuzzed.mcap"
    with running_sim(vport, "--lockstep"):
        with running_relay(vport, rport, "--fuzz-down", str(FRAMES), "--fuzz-rate", "20000",
                           "--fuzz-after", "0.2", "--seed", "12") as relay:
            # lockstep: 60 s of vehicle time, which a loaded machine stretches past 60 s of
            # wall time (make test-under-load timed the first run out at 60 s): the bound is
            # the test's patience, not a claim about speed
            out = fly(rport, design_json, "--duration", "60", "--record", str(log),
                      timeout=300.0)
        after = fly(vport, design_json, "--duration", "10", "--record",
                    str(tmp_path / "after.mcap"), timeout=120.0)
    # what the relay managed to inject during the flight: the rate is a promise that a busy
    # machine does not keep, so the checks below count what was really sent
    injected = int(relay.stdout.split(" hostile frames injected")[-2].split()[-1])
    assert MIN_INJECTED_MID_FLIGHT <= injected <= FRAMES, relay.stdout
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    counters = next(line for line in out.stderr.splitlines() if line.startswith("link: "))
    bad = int(counters.split(" bad frames")[0].split()[-1])
    # 5-6 of the 9 kinds are malformed (seeded, drawn uniformly): a third of the injected
    # frames leaves room for the datagrams a busy kernel dropped on the streamer's socket
    assert injected // 3 < bad <= injected, (bad, injected)
    assert "bad ATTITUDE ignored" in out.stdout  # NaN / leaping telemetry was not used
    err = float(out.stdout.split("final attitude error ")[1].split()[0])
    assert err < 0.02  # and the flight was not thrown off
    info = subprocess.run(bridge("log", "info", str(log)), capture_output=True, text=True,
                          timeout=60, check=False)
    assert info.returncode == 0, info.stderr  # the hostile frames did not break the record
    assert after.returncode == 0, after.stderr
    ck = subprocess.run(bridge("check-log", str(tmp_path / "after.mcap")), capture_output=True,
                        text=True, timeout=60, check=False)
    assert "verdict: PASS" in ck.stdout, ck.stdout


def test_ground_profile_frames_decode_as_ground_messages() -> None:
    mav = mavlink.MAVLink(None)
    names = set()
    for _kind, frame in hostile_frames(2, 3000, messages=GROUND_MESSAGES, src_system=1,
                                       src_component=1, kinds=["hostile_values"]):
        names.add(mav.decode(bytearray(frame)).get_type())
    assert names == set(GROUND_MESSAGES)
