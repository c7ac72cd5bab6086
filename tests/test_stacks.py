"""Stack parameter ranges as design constraints (mavquad design --stack)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mavquad.airframe import Airframe
from mavquad.design import DesignResult, default_spec
from mavquad.stacks import STACK_LIMITS
from sitl_bridge.params.definitions import definitions
from sitl_bridge.params.gains import check_ranges, k_to_params


@pytest.mark.parametrize("stack", ["px4", "ardupilot"])
def test_limits_are_the_bridge_parameter_ranges(stack: str) -> None:
    defs = {d.name: d for d in definitions(stack)}  # type: ignore[arg-type]
    lim = STACK_LIMITS[stack]
    for name, lo, hi in (*lim.angle_p, *lim.rate_p):
        assert (defs[name].lo, defs[name].hi) == (lo, hi), name


def test_px4_constrained_design_exports_within_px4_ranges(flown_design: DesignResult) -> None:
    # the shared fixture is that design (`mavquad design --stack px4`): its retention step is
    # design_retention(default_spec(paper, limits=px4)), deterministic, so not computed again
    af = Airframe.paper()
    spec = default_spec(af, limits=STACK_LIMITS["px4"])
    assert flown_design.spec == spec
    ret = flown_design.retention
    k = spec.structure.matrix([ret.gains[n] for n in spec.structure.names])
    # independent path: the bridge's own mapping and range check
    params = k_to_params(k, af, "px4")
    issues = [i for i in check_ranges(params, af, "px4") if i.name.endswith(("_P",))]
    assert not issues, issues


def test_ardupilot_says_which_pole_cannot_be_represented(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "mavquad.cli", "design", "--stack", "ardupilot",
                          "-o", str(tmp_path / "d.json")], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 2
    err = out.stderr.strip().splitlines()[-1]
    assert "retaining -2-2i, -2+2i: needs ATC_ANG_" in err
    assert "outside ArduPilot's documented [3, 12]" in err
    assert not (tmp_path / "d.json").exists()
