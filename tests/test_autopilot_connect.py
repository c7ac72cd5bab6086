"""``sitl-bridge autopilot --connect``: the check flight on a vehicle someone else started (#29).

The refusals run against our simulated vehicle; the flight against a real ArduPilot SITL that
the test starts and ``autopilot`` only connects to (``realstack``: minutes; ``make
realstack``)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

import sitl_bridge
from sitl_bridge import procs

DESIGN = Path(__file__).resolve().parents[1] / "logs" / "design-px4.json"


def bridge(*args: str, timeout: float = 900) -> subprocess.CompletedProcess[str]:
    return subprocess.run(procs.bridge_command(*args), capture_output=True, text=True,
                          timeout=timeout, check=False)


def test_connect_refuses_an_absent_device_and_a_vehicle_of_another_stack(
        tmp_path: Path) -> None:
    absent = bridge("autopilot", "--stack", "px4", "--design", str(DESIGN), "--out",
                    str(tmp_path / "a"), "--connect", "/dev/ttyACM9")
    assert absent.returncode == 2
    assert absent.stderr.strip().splitlines()[-1] == (
        "sitl-bridge autopilot: error: serial device /dev/ttyACM9: not found (is the vehicle "
        "or radio plugged in? see ls /dev/ttyACM* /dev/ttyUSB*)")
    assert "Traceback" not in absent.stderr
    with sitl_bridge.SimVehicle() as sim:  # a PX4-flavoured vehicle
        url = sim.url
        wrong = bridge("autopilot", "--stack", "ardupilot", "--design", str(DESIGN), "--out",
                       str(tmp_path / "b"), "--connect", url)
    assert wrong.returncode == 2, wrong.stderr
    assert f"the vehicle on {url} is px4, not ardupilot: give --stack px4" in wrong.stderr
    assert not (tmp_path / "b" / "summary.json").exists()


@pytest.mark.slow
@pytest.mark.realstack
def test_autopilot_flies_an_ardupilot_it_did_not_start(tmp_path: Path) -> None:
    from sitl_bridge.stacks.ardupilot import ArduPilotSitl
    from sitl_bridge.stacks.launch import SitlMissing, sitl_dir

    try:
        stack = ArduPilotSitl(sitl_dir(), sitl_bridge.load_design(DESIGN).airframe)
    except SitlMissing as exc:
        pytest.skip(f"real SITL binaries absent: {exc}")
    try:
        stack.start()
        run = bridge("autopilot", "--stack", "ardupilot", "--design", str(DESIGN), "--out",
                     str(tmp_path), "--connect", stack.url)
        alive = stack.proc is not None and stack.proc.alive()
    finally:
        stack.stop()
        shutil.rmtree(stack.cwd, ignore_errors=True)
    assert run.returncode in (0, 1, 3), run.stderr[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sitl"] == stack.url
    assert summary["verdict_source"] == "the MAVLink record (no autopilot log could be read)"
    assert summary["autopilot_logs"] == []
    assert alive  # autopilot left the vehicle it did not start running
    for ax in summary["axes"]:
        assert ax["sigma"] > 0
