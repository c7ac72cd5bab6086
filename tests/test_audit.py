from __future__ import annotations

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.audit import CLAIM_IDS, PAPER, run_audit
from mavquad.model import input_matrix, nominal_a
from mavquad.spread import sort_poles

REQUIRED = ("kharitonov_box_eq16", "nominal_poles_eq23", "assigned_poles_eq20_23",
            "gamma_region_eq22_23", "robust_stability_eq24_25", "dominant_radius_fig6")


@pytest.fixture(scope="module")
def claims() -> dict[str, object]:
    return {c.id: c for c in run_audit()}


def test_every_required_claim_is_audited(claims: dict[str, object]) -> None:
    for cid in REQUIRED:
        assert cid in claims
    assert tuple(claims) == CLAIM_IDS


def test_nominal_poles_are_those_of_k23(claims: dict[str, object]) -> None:
    b = Airframe.paper().b()
    acl = nominal_a() - input_matrix(b) @ np.array(PAPER["K_eq23"])
    want = sort_poles(np.linalg.eigvals(acl))
    got = np.array([complex(re, im) for re, im in claims["nominal_poles_eq23"].computed])
    np.testing.assert_allclose(sort_poles(got), want, atol=1e-5)
    assert claims["nominal_poles_eq23"].holds  # stable


def test_paper_claims_that_do_not_hold(claims: dict[str, object]) -> None:
    assert not claims["assigned_poles_eq20_23"].holds
    assert not claims["gamma_region_eq22_23"].holds
    assert not claims["dominant_radius_fig6"].holds
    assert not claims["fixed_gains_eq20"].holds
    assert claims["charpoly_eq12"].holds
    assert claims["kharitonov_box_eq16"].holds


def test_robust_stability_numbers(claims: dict[str, object]) -> None:
    c = claims["robust_stability_eq24_25"]
    assert c.holds
    assert c.computed["max_pole_shift"] == 0.0  # printed A(q) is block triangular
    assert c.computed["worst_real_part"] == pytest.approx(-2.021564, abs=1e-5)
    assert c.computed["gyro_model"]["max_pole_shift"] > 0.01
    assert "block" in c.detail


def test_every_claim_has_fields(claims: dict[str, object]) -> None:
    for c in claims.values():
        d = c.to_dict()
        assert set(d) == {"id", "where", "claim", "computed", "holds", "detail"}
        assert d["detail"]
