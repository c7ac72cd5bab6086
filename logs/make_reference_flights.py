"""Regenerate the reference flights in logs/ (run from the repository root).

* ``flight_correct.mcap``: the default design (``mavquad design``: the flown plant), flown
  onboard with its PX4 parameters, lockstep, seed 1, 10 s from roll 0.3, pitch -0.2, yaw
  0.1 rad with the recorded flight's three further resets. check-log: PASS.
* ``flight_mistuned.mcap``: the same, but the vehicle's rate P gains were halved behind
  the design's back (the vehicle takes every value, as the real PX4 does). check-log: FAIL
  (the retained poles about 1 rad/s away).

    .venv/bin/python logs/make_reference_flights.py
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

from mavquad.design import design_from_dict
from sitl_bridge.params.gains import k_to_params

HERE = Path(__file__).resolve().parent


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "sitl_bridge.cli", *args], check=True)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        design = Path(tmp) / "design.json"
        subprocess.run([sys.executable, "-m", "mavquad.cli", "design", "-o", str(design)],
                       check=True, capture_output=True)
        d = design_from_dict(json.loads(design.read_text()))
        for name, factor in (("flight_correct.mcap", 1.0), ("flight_mistuned.mcap", 0.5)):
            port = _port()
            sim = subprocess.Popen([sys.executable, "-m", "sitl_bridge.cli", "sim", "--listen",
                                    f"udpin:127.0.0.1:{port}", "--lockstep", "--seed", "1"])
            try:
                time.sleep(1.0)
                gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                                 dialect="common")
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                gcs.wait_heartbeat(timeout=5)
                for pname, value in k_to_params(d.k, d.airframe, "px4").items():
                    if pname.endswith("RATE_P"):
                        value *= factor
                    gcs.mav.param_set_send(1, 1, pname.encode(), value, 9)
                    gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
                gcs.close()
                _cli("fly", "--design", str(design), "--connect", f"udpout:127.0.0.1:{port}",
                     "--mode", "onboard", "--no-upload", "--duration", "10", "--record",
                     str(HERE / name))
            finally:
                sim.terminate()
                sim.wait(timeout=10)


if __name__ == "__main__":
    main()
