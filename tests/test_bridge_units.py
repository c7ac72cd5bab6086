from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.design import design_from_dict
from sitl_bridge.errors import LinkError
from sitl_bridge.link.flavors import INT32, REAL32
from sitl_bridge.link.transport import open_link, parse_url
from sitl_bridge.params.definitions import ParamStore, definitions
from sitl_bridge.params.gains import k_to_params, params_to_k
from sitl_bridge.sim.onboard import Cascade, CascadeGains

AF = Airframe.paper()


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_definitions_are_valid(flavor: str) -> None:
    defs = definitions(flavor)  # type: ignore[arg-type]
    names = [d.name for d in defs]
    assert len(names) == len(set(names))
    assert all(len(n) <= 16 for n in names)
    for d in defs:
        assert d.check(d.default) == "", d.name


def test_store_validates() -> None:
    store = ParamStore(definitions("px4"))
    assert store.set("MC_ROLLRATE_P", 0.6, REAL32) == "MC_ROLLRATE_P: 0.6 is above the maximum 0.5"
    assert "below the minimum" in store.set("MC_ROLLRATE_P", 0.001, REAL32)
    assert "unknown parameter" in store.set("NOPE", 1.0, REAL32)
    assert "does not match" in store.set("MC_ROLLRATE_P", 0.1, INT32)
    assert "not an integer" in store.set("SIM_CTRL_HZ", 250.5, INT32)
    assert store.set("MC_ROLLRATE_P", 0.1, REAL32) == ""
    assert store["MC_ROLLRATE_P"] == pytest.approx(0.1, rel=1e-7)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_gain_mapping_round_trip(flavor: str, design_json: Path) -> None:
    d = design_from_dict(json.loads(design_json.read_text()))
    params = k_to_params(d.k, d.airframe, flavor)  # type: ignore[arg-type]
    np.testing.assert_allclose(params_to_k(params, d.airframe, flavor), d.k, rtol=1e-12,  # type: ignore[arg-type]
                               atol=0)


def test_cascade_reproduces_state_feedback(design_json: Path, rng: np.random.Generator) -> None:
    d = design_from_dict(json.loads(design_json.read_text()))
    p = k_to_params(d.k, d.airframe, "px4")
    g = CascadeGains((p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]),
                     (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"]),
                     (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    tmax = np.array(d.airframe.max_torque_nm)
    for _ in range(20):
        x = 1e-3 * rng.standard_normal(6)
        norm = Cascade().update(g, (-x[0], -x[2], -x[4]), (x[1], x[3], x[5]), 0.004)
        torque = np.array(norm) * tmax
        want = d.airframe.arm_m * -(d.k @ x)
        np.testing.assert_allclose(torque, want, rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize(("url", "match"), [
    ("udp:127.0.0.1:1", "use udpin"),
    ("udpin:127.0.0.1", "missing HOST:PORT"),
    ("udpin:127.0.0.1:abc", "is not a number"),
    ("udpout:127.0.0.1:70000", "out of range"),
])
def test_bad_urls(url: str, match: str) -> None:
    with pytest.raises(LinkError, match=match):
        parse_url(url)


def test_port_in_use_is_a_clear_error() -> None:
    a = open_link("udpin:127.0.0.1:0")
    port = a.sock.getsockname()[1]
    try:
        with pytest.raises(LinkError, match="address already in use"):
            open_link(f"udpin:127.0.0.1:{port}")
    finally:
        a.close()


def test_cli_upload_defaults_are_the_uploaders() -> None:
    from sitl_bridge import cli
    from sitl_bridge.params import upload

    assert (cli.DEFAULT_TIMEOUT_S, cli.DEFAULT_RETRIES) == (upload.DEFAULT_TIMEOUT_S,
                                                            upload.DEFAULT_RETRIES)


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_store_follows_the_real_stack_unless_strict(flavor: str) -> None:
    from sitl_bridge.params.definitions import store_for

    rate_p = "MC_ROLLRATE_P" if flavor == "px4" else "ATC_RAT_RLL_P"
    lax = store_for(flavor)  # type: ignore[arg-type]
    assert lax.set(rate_p, 5.0, REAL32) == ""  # out of range: taken, as PX4 and ArduPilot do
    assert lax[rate_p] == 5.0
    assert lax.set(rate_p, -1.0, REAL32) == ""
    nan_why = lax.set(rate_p, float("nan"), REAL32)
    assert (nan_why == "") == (flavor == "px4")  # PX4 also takes NaN; ArduPilot ignores it
    assert "does not match" in lax.set(rate_p, 0.1, INT32)  # a wrong type stays refused
    assert "below the minimum" in lax.set("SIM_CTRL_HZ", 1, INT32)  # our own: validated
    strict = store_for(flavor, strict=True)  # type: ignore[arg-type]
    assert "above the maximum" in strict.set(rate_p, 5.0, REAL32)
    assert "not finite" in strict.set(rate_p, float("inf"), REAL32)
