from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavquad.airframe import Airframe
from mavquad.certify import certify_box
from mavquad.charpoly import GainStructure, closed_loop_polynomial
from mavquad.model import UncertaintySet, input_matrix
from mavquad.retention import DesignSpec, design_retention, retention_margins
from mavquad.spread import box_samples, box_vertices, pole_spread

AF = Airframe.paper()
DESIRED = (-2 + 2j, -2 - 2j, -3)


@lru_cache(maxsize=1)
def _nominal() -> np.ndarray:
    ret = design_retention(DesignSpec(AF))
    return np.array([ret.gains[n] for n in GainStructure.paper().names])


def _violations(lo: np.ndarray, hi: np.ndarray, model: str, qb: float, n: int, seed: int
                ) -> tuple[int, float, float]:
    unc = UncertaintySet(model, ((-qb, qb), (-qb, qb)))  # type: ignore[arg-type]
    lo8, hi8 = np.r_[lo, -qb, -qb], np.r_[hi, qb, qb]
    pts = np.vstack([box_vertices(lo8, hi8), box_samples(lo8, hi8, n, np.random.default_rng(seed))])
    poles = pole_spread(GainStructure.paper(), input_matrix(AF.b()), pts[:, :6], unc, pts[:, 6:])
    shift, res = retention_margins(poles, DESIRED)
    return int(np.sum((shift >= 0.1) | (res >= -3.0))), float(shift.max()), float(res.max())


def _certify(lo: np.ndarray, hi: np.ndarray, model: str, qb: float) -> bool:
    poly = closed_loop_polynomial(b=AF.b(), uncertainty=model)
    return certify_box(poly, lo, hi, nominal=_nominal(), desired=DESIRED, radius=0.1, gamma=-3.0,
                       q_bounds=[[-qb, qb], [-qb, qb]], q_nominal=[0.0, 0.0]).passed


def test_small_box_passes_and_large_box_fails() -> None:
    g = _nominal()
    assert _certify(g * 0.995, g * 1.005, "gyro", 0.6)
    assert not _certify(g * 0.97, g * 1.03, "gyro", 0.6)
    bad, _, _ = _violations(g * 0.97, g * 1.03, "gyro", 0.6, 5000, 0)
    assert bad > 0  # the failing box really has members that break the requirement


@settings(max_examples=25, deadline=None)
@given(widths=st.lists(st.floats(0.0, 0.02), min_size=6, max_size=6),
       model=st.sampled_from(["paper", "gyro"]), qb=st.floats(0.0, 0.9),
       seed=st.integers(0, 10_000))
def test_certificate_never_passes_a_box_that_sampling_breaks(
        widths: list[float], model: str, qb: float, seed: int) -> None:
    g = _nominal()
    w = np.array(widths)
    lo, hi = g * (1 - w), g * (1 + w)
    if not _certify(lo, hi, model, qb):
        return
    bad, shift, res = _violations(lo, hi, model, qb, 20_000, seed)
    assert bad == 0, f"certified box breaks: shift {shift}, residue {res}"


def test_nominal_outside_requirement_is_reported() -> None:
    g = _nominal()
    poly = closed_loop_polynomial(b=AF.b())
    res = certify_box(poly, g, g, nominal=g, desired=(-2 + 2j, -2 - 2j, -3), radius=0.1,
                      gamma=-20.0)
    assert not res.passed
    assert "not left of the gamma line -20" in res.reason


@pytest.mark.parametrize("model", ["paper", "gyro"])
def test_certificate_reports_its_condition(model: str) -> None:
    g = _nominal()
    poly = closed_loop_polynomial(b=AF.b(), uncertainty=model)
    res = certify_box(poly, g * 0.999, g * 1.001, nominal=g, desired=DESIRED, radius=0.1,
                      gamma=-3.0, q_bounds=[[-0.6, 0.6], [-0.6, 0.6]])
    assert res.passed
    assert res.vertices == 256
    assert "zero exclusion" in res.condition
    assert res.min_margin > 1.0
