"""A real ArduCopter SITL flight's own DataFlash log through `log info`, `log import` and
`check-log`: armed and airborne found from the log's events, the attitude at the
controller's rate, the verdict only what the log can support.

The binary is ``ardupilot/arducopter`` in the SITL folder the real-stack tests use
(``MAVQUAD_SITL_DIR``, default ``../shared/sitl`` beside the repository; ``ARDUPILOT_SITL``
names the binary itself) and the test skips with the reason when it is absent.
The flight (ArduPilot's own quad physics, STABILIZE, arming checks off, fast attitude
logging) is flown by RC override: take off, hover, sink, cut, disarm (about 30 s).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil
from sitl_procs import bridge

ROOT = Path(__file__).resolve().parents[1]
SITL_DIR = Path(os.environ.get("MAVQUAD_SITL_DIR") or ROOT / ".." / "shared" / "sitl")
ARDUCOPTER = Path(os.environ.get("ARDUPILOT_SITL", SITL_DIR / "ardupilot" / "arducopter"))
DEFAULTS = ARDUCOPTER.parent / "copter.parm"
pytestmark = [pytest.mark.slow, pytest.mark.realstack_quick,
              pytest.mark.skipif(not ARDUCOPTER.exists(),
                                 reason=f"ArduPilot SITL not found at {ARDUCOPTER} "
                                        "(set MAVQUAD_SITL_DIR or ARDUPILOT_SITL)")]

#: LOG_BITMASK: ArduCopter's default set plus bit 0 ATTITUDE_FAST.
LOG_BITMASK_FAST = 180223
#: ARMING_CHECK 0 and the force-arm magic of MAV_CMD_COMPONENT_ARM_DISARM.
FORCE_ARM = 21196
#: RC throttle (us) and how long to hold it (s): take off, hover, sink, cut.
THROTTLE_PLAN = ((1700, 2.0), (1520, 8.0), (1300, 4.0), (1000, 3.0))


def _free_instance() -> int:
    for n in range(30, 90):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", 5760 + 10 * n))
            except OSError:
                continue
            return n
    raise RuntimeError("no free ArduPilot SITL instance port")


@contextmanager
def _arducopter(cwd: Path) -> Iterator[tuple[subprocess.Popen[bytes], int]]:
    inst = _free_instance()
    proc = subprocess.Popen([str(ARDUCOPTER), "--model", "quad", "--speedup", "1", "-w",
                             f"-I{inst}", "--defaults", str(DEFAULTS), "--serial0", "tcp:0"],
                            cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        yield proc, 5760 + 10 * inst
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _connect(port: int, deadline_s: float) -> mavutil.mavfile:
    end = time.monotonic() + deadline_s
    while True:
        try:
            return mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", retries=0)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


def _armed(m: mavutil.mavfile, want: bool, deadline_s: float, send: Callable[[], None]) -> bool:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        send()
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if hb is not None and hb.autopilot != 8 and bool(hb.base_mode & 128) == want:
            return True
    return False


@pytest.fixture(scope="module")
def ardupilot_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cwd = tmp_path_factory.mktemp("arducopter")
    with _arducopter(cwd) as (_proc, port):
        m = _connect(port, 30)
        m.wait_heartbeat(timeout=30)
        for name, value in (("LOG_BITMASK", LOG_BITMASK_FAST), ("ARMING_CHECK", 0)):
            m.mav.param_set_send(m.target_system, m.target_component, name.encode(), value,
                                 mavutil.mavlink.MAV_PARAM_TYPE_INT32)

        def rc(throttle: int) -> None:
            m.mav.rc_channels_override_send(m.target_system, m.target_component, 1500, 1500,
                                            throttle, 1500, 0, 0, 0, 0)

        def arm() -> None:
            rc(1000)
            m.set_mode(0)  # STABILIZE
            m.mav.command_long_send(m.target_system, m.target_component, 400, 0, 1, FORCE_ARM,
                                    0, 0, 0, 0, 0)

        assert _armed(m, True, 60, arm), "ArduCopter SITL did not arm"
        for throttle, hold_s in THROTTLE_PLAN:  # the manoeuvre itself, not a wait
            end = time.monotonic() + hold_s
            while time.monotonic() < end:
                rc(throttle)
                m.recv_match(blocking=True, timeout=0.05)

        def disarm() -> None:
            m.mav.command_long_send(m.target_system, m.target_component, 400, 0, 0, FORCE_ARM,
                                    0, 0, 0, 0, 0)

        assert _armed(m, False, 20, disarm), "ArduCopter SITL did not disarm"
        m.close()
    logs = sorted((cwd / "logs").glob("*.BIN"))
    assert logs, f"no DataFlash log under {cwd / 'logs'}"
    return logs[-1]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bridge(*args), capture_output=True, text=True, timeout=300,
                          check=False)


def test_info_finds_the_flight(ardupilot_log: Path) -> None:
    res = run("log", "info", str(ardupilot_log))
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "format dataflash; vehicle multirotor (firmware 'ArduCopter V4." in out
    assert "(EV NOT_LANDED / LAND_COMPLETE)" in out  # airborne from the log's own events
    assert "ANG 400.0 Hz" in out  # the attitude at the controller's rate, not ATT's 10 Hz
    assert "/state from ANG.Roll/Pitch/Yaw" in out


def test_check_log_says_only_what_the_flight_supports(ardupilot_log: Path,
                                                      design_json: Path) -> None:
    res = run("check-log", str(ardupilot_log), "--design", str(design_json), "--json")
    assert res.returncode in (1, 3), res.stderr
    doc = json.loads(res.stdout)
    assert doc["verdict"] != "PASS"  # ArduCopter's own gains are not the design's
    assert doc["flavor"] == "ardupilot"
    assert len(doc["param_differences"]) >= 3
    flown = doc["flown_s"]
    assert len(flown) == 1
    assert 8.0 < flown[0][1] - flown[0][0] < 25.0
    assert doc["state_rate_hz"] == pytest.approx(400.0, rel=0.02)
    if doc["verdict"] == "INCONCLUSIVE":
        assert doc["reasons"]
        assert "check" not in doc
    else:
        assert doc["reasons"] == []
        assert doc["check"]["verdict"] == "FAIL"


def test_import_keeps_every_record(ardupilot_log: Path, tmp_path: Path) -> None:
    from pymavlink import DFReader

    out = tmp_path / "flight.mcap"
    res = run("log", "import", str(ardupilot_log), "-o", str(out))
    assert res.returncode == 0, res.stderr
    r = DFReader.DFReader_binary(str(ardupilot_log), zero_time_base=True)
    n = 0
    while r.recv_msg() is not None:
        n += 1
    r.close()
    assert res.stdout.startswith(f"{n} messages imported")
