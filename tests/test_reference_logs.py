"""The reference flights kept in logs/ (docs/logs.md's examples use them)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl_bridge.check.poles import check_flight, read_log

LOGS = Path(__file__).resolve().parents[1] / "logs"


@pytest.mark.parametrize(("name", "verdict"), [("flight_correct.mcap", "PASS"),
                                               ("flight_mistuned.mcap", "FAIL")])
def test_reference_flight_verdicts(name: str, verdict: str) -> None:
    log = read_log(LOGS / name)
    assert log.closed_cleanly
    res = check_flight(log)
    assert res.verdict == verdict
    yaw = [m for m in res.matches if m["designed"][1] > 0][0]
    if verdict == "FAIL":  # yaw rate gains halved: -2+2i moved to about -1+1.7i
        assert yaw["error"] > 0.5
    else:
        assert yaw["error"] < 0.3
