"""The fault-injecting relay (groundwork for #6): a lossy, late link still flies."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from sitl_procs import bridge, fly, free_udp_port, running_sim

from sitl_bridge.relay import Impairments


def test_impairments_are_validated() -> None:
    with pytest.raises(ValueError, match="--loss 1.5 must be within"):
        Impairments(loss=1.5)
    with pytest.raises(ValueError, match="must be >= 0"):
        Impairments(delay_ms=-1)


def test_offboard_flight_through_20_percent_loss_and_20ms_delay(design_json: Path,
                                                                 tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    trace = tmp_path / "trace.csv"
    with running_sim(vport):
        relay = subprocess.Popen(bridge("relay", "--listen", f"udpin:127.0.0.1:{rport}", "--to",
                                        f"127.0.0.1:{vport}", "--loss", "0.2", "--delay-ms", "20",
                                        "--jitter-ms", "10", "--duplicate", "0.01", "--reorder",
                                        "0.01", "--seed", "5"),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            out = fly(rport, design_json, "--duration", "10", "--trace", str(trace))
        finally:
            relay.terminate()
            rout, _ = relay.communicate(timeout=10)
    assert out.returncode == 0, out.stderr
    lost = int(out.stdout.split(" late or lost")[0].split()[-1])
    assert lost > 100  # the summary says how much telemetry the link lost
    assert "dropped" in rout
    dropped_up = int(rout.split("up: ")[1].split(" dropped")[0].split(", ")[-1])
    assert dropped_up > 50  # setpoints were lost on the way to the vehicle
    x = np.loadtxt(trace, delimiter=",", skiprows=1)
    late = x[x[:, 0] >= 5.0]
    assert np.max(np.abs(late[:, [1, 3, 5]])) < 0.02  # it still stabilises
