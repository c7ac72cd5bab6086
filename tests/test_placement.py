"""Where lockstep processes run (#15): the vehicle and its streamer pick the same CPU from
the port they share; ``--cpu N`` pins, ``--cpu any`` leaves it to the scheduler."""

from __future__ import annotations

import os

import pytest

from sitl_bridge.cli import CPU_ANY, build_parser
from sitl_bridge.procs import lockstep_cpu


def test_cpu_argument(capsys: pytest.CaptureFixture[str]) -> None:
    p = build_parser()
    assert p.parse_args(["sim", "--cpu", "any"]).cpu == CPU_ANY
    assert p.parse_args(["fly", "--design", "d.json", "--cpu", "1"]).cpu == 1
    assert p.parse_args(["fly", "--design", "d.json"]).cpu is None  # the default placement
    for bad in ("fast", "-2"):
        with pytest.raises(SystemExit) as exc:
            p.parse_args(["fly", "--design", "d.json", "--cpu", bad])
        assert exc.value.code == 2
        assert "--cpu" in capsys.readouterr().err


def test_both_ends_of_a_port_pick_one_cpu_and_ports_spread_over_cpus() -> None:
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        assert lockstep_cpu(14560) is None  # one CPU: nothing to choose
        return
    picks = [lockstep_cpu(port) for port in range(14560, 14560 + 4 * len(cpus))]
    assert set(picks) == set(cpus)  # every allowed CPU gets ports
    assert picks == [lockstep_cpu(port) for port in range(14560, 14560 + 4 * len(cpus))]
