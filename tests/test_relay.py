"""The fault-injecting relay (groundwork for #6): a lossy, late link still flies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sitl_procs import fly, free_udp_port, running_relay, running_sim

from sitl_bridge.link.relay import Impairments


def test_impairments_are_validated() -> None:
    with pytest.raises(ValueError, match="--loss 1.5 must be within"):
        Impairments(loss=1.5)
    with pytest.raises(ValueError, match="must be >= 0"):
        Impairments(delay_ms=-1)


# real time through a delaying relay: with three xdist workers, two suites and a CPU hog on the
# machine the flight did not settle within 0.02 rad (0.03, 0.16 rad; 2 runs of 2); alone it does
@pytest.mark.alone
def test_offboard_flight_through_20_percent_loss_and_20ms_delay(design_json: Path,
                                                                 tmp_path: Path) -> None:
    vport, rport = free_udp_port(), free_udp_port()
    trace = tmp_path / "trace.csv"
    with running_sim(vport), running_relay(
            vport, rport, "--loss", "0.2", "--delay-ms", "20", "--jitter-ms", "10",
            "--duplicate", "0.01", "--reorder", "0.01", "--seed", "5") as relay:
        out = fly(rport, design_json, "--duration", "10", "--trace", str(trace))
    rout = relay.stdout
    assert out.returncode == 0, out.stderr
    lost = int(out.stdout.split(" late or lost")[0].split()[-1])
    assert lost > 100  # the summary says how much telemetry the link lost
    assert "dropped" in rout
    dropped_up = int(rout.split("up: ")[1].split(" dropped")[0].split(", ")[-1])
    assert dropped_up > 50  # setpoints were lost on the way to the vehicle
    x = np.loadtxt(trace, delimiter=",", skiprows=1)
    late = x[x[:, 0] >= 5.0]
    assert np.max(np.abs(late[:, [1, 3, 5]])) < 0.02  # it still stabilises
