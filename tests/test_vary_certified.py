"""Campaigns over the design's certified physical set (``--vary certified``), in theory."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavquad.design import DesignResult, design_from_dict, design_to_dict
from mavquad.retention import retention_margins
from sitl_bridge.campaign.plan import predicted_poles
from sitl_bridge.campaign.vary import VaryError, airframe_for, certified_spec, parse_spec, sample


@pytest.fixture(scope="module")
def flown_loaded(flown_design: DesignResult):  # type: ignore[no-untyped-def]
    return design_from_dict(json.loads(json.dumps(design_to_dict(flown_design))))


def test_certified_spec_is_the_design_physical_set(flown_loaded) -> None:  # type: ignore[no-untyped-def]
    spec = certified_spec(flown_loaded)
    assert spec.startswith("ixx=1%,iyy=1%,izz=1%,lag=0.018:0.022,omega_r=")
    om = float(spec.rsplit(":", 1)[1])
    # |q| <= 0.6 with q = Jr Omega_r / I at the smallest certified inertia
    af = flown_loaded.airframe
    assert om == pytest.approx(0.6 * af.ixx_kg_m2 * 0.99 / af.jr_kg_m2, rel=1e-5)
    wide = certified_spec(flown_loaded, 2.0)
    assert wide.startswith("ixx=2%,iyy=2%,izz=2%,lag=0.016:0.024,")
    dims = parse_spec("certified*2,noise=0.5:2", af, flown_loaded)
    assert [d.name for d in dims] == ["ixx", "iyy", "izz", "lag", "omega_r", "noise"]


@pytest.mark.parametrize("bad", ["certified*x", "certified*-1", "certifiedX"])
def test_bad_certified_items_are_named(flown_loaded, bad: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(VaryError, match="certified"):
        parse_spec(bad, flown_loaded.airframe, flown_loaded)


def test_every_plant_in_the_certified_set_keeps_the_promise_in_theory(flown_loaded) -> None:  # type: ignore[no-untyped-def]
    dims = parse_spec("certified", flown_loaded.airframe, flown_loaded)
    worst = 0.0
    for point in sample(dims, 200, seed=3):
        poles = predicted_poles(flown_loaded, airframe_for(point, flown_loaded.airframe))
        shift, res = retention_margins(poles[None], flown_loaded.desired)
        worst = max(worst, float(shift[0]))
        assert res[0] < flown_loaded.gamma
    assert worst < flown_loaded.radius


def test_far_beyond_the_certified_set_theory_breaks_the_radius(flown_loaded) -> None:  # type: ignore[no-untyped-def]
    dims = parse_spec("certified*8", flown_loaded.airframe, flown_loaded)
    shifts = []
    for point in sample(dims, 200, seed=3):
        poles = predicted_poles(flown_loaded, airframe_for(point, flown_loaded.airframe))
        shifts.append(float(retention_margins(poles[None], flown_loaded.desired)[0][0]))
    assert np.max(shifts) > flown_loaded.radius
