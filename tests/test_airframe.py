from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavquad.airframe import Airframe, airframe_from_mapping, load_airframe
from mavquad.errors import AirframeError

TABLE_I = dict(ixx_kg_m2=6.12233e-5, iyy_kg_m2=6.12233e-5, izz_kg_m2=8.11858e-5, mass_kg=0.5,
               arm_m=0.235, omega_r_rad_s=0.125, jr_kg_m2=6e-5)


def test_paper_is_table_i() -> None:
    af = Airframe.paper()
    for key, value in TABLE_I.items():
        assert getattr(af, key) == value


def test_b_is_arm_over_inertia_by_default() -> None:
    af = Airframe.paper()
    np.testing.assert_allclose(af.b(), [0.235 / 6.12233e-5, 0.235 / 6.12233e-5,
                                        0.235 / 8.11858e-5], rtol=1e-15)
    np.testing.assert_allclose(af.b("unit_arm"), [1 / 6.12233e-5, 1 / 6.12233e-5,
                                                  1 / 8.11858e-5], rtol=1e-15)


def test_a_constants_follow_eq5() -> None:
    a = Airframe.paper().a_constants()
    assert a["a1"] == pytest.approx((6.12233e-5 - 8.11858e-5) / 6.12233e-5, rel=1e-15)
    assert a["a2"] == pytest.approx(6e-5 / 6.12233e-5, rel=1e-15)
    assert a["a5"] == 0.0


@pytest.mark.parametrize(("key", "value", "match"), [
    ("ixx_kg_m2", -1e-5, "ixx_kg_m2 must be positive"),
    ("izz_kg_m2", 0.0, "izz_kg_m2 must be positive"),
    ("arm_m", math.nan, "arm_m must be finite"),
    ("jr_kg_m2", -1e-6, "jr_kg_m2 must be >= 0"),
    ("mass_kg", "heavy", "mass_kg must be a number"),
])
def test_validation_names_the_field(key: str, value: object, match: str) -> None:
    with pytest.raises(AirframeError, match=match):
        airframe_from_mapping({**TABLE_I, key: value})


def test_missing_and_unknown_keys_are_named() -> None:
    data = dict(TABLE_I)
    del data["iyy_kg_m2"]
    with pytest.raises(AirframeError, match="missing airframe key 'iyy_kg_m2'"):
        airframe_from_mapping(data)
    with pytest.raises(AirframeError, match="unknown airframe key 'ixx'"):
        airframe_from_mapping({**TABLE_I, "ixx": 1.0})


def _toml(values: dict[str, object], table: bool) -> str:
    lines = ["[airframe]"] if table else []
    lines += [f'{k} = {v!r}' if isinstance(v, str) else f"{k} = {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("table", [True, False])
def test_load_toml(tmp_path: Path, table: bool) -> None:
    path = tmp_path / "af.toml"
    path.write_text(_toml({**TABLE_I, "name": "test-frame"}, table))
    af = load_airframe(path)
    assert af.name == "test-frame"
    assert af.ixx_kg_m2 == TABLE_I["ixx_kg_m2"]


def test_load_toml_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("ixx_kg_m2 = [")
    with pytest.raises(AirframeError, match="bad.toml: not valid TOML"):
        load_airframe(bad)
    neg = tmp_path / "neg.toml"
    neg.write_text(_toml({**TABLE_I, "ixx_kg_m2": -6e-5}, True))
    with pytest.raises(AirframeError, match="neg.toml.*ixx_kg_m2 must be positive"):
        load_airframe(neg)
    with pytest.raises(AirframeError, match="cannot read airframe file"):
        load_airframe(tmp_path / "absent.toml")


def test_frozen() -> None:
    af = Airframe.paper()
    with pytest.raises(AttributeError):
        af.arm_m = 1.0  # type: ignore[misc]
