from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from mavquad.design import (
    SCHEMA,
    DesignResult,
    certify_design_box,
    design_from_dict,
    design_hash,
    design_to_dict,
    sampled_check,
)
from mavquad.errors import DesignFileError

REQUIRED = ("airframe", "b", "K", "gains", "box", "desired_poles", "poles", "gamma", "radius",
            "uncertainty", "certificate")


def test_default_design_is_certified(default_design: DesignResult) -> None:
    res = default_design
    assert res.certificate.passed, res.certificate.reason
    s = res.sampled
    assert s.random >= 100_000
    assert s.vertices == 256
    assert s.violations == 0
    assert s.worst_retained_shift < res.spec.radius
    assert s.worst_residue_real < res.spec.gamma
    assert res.retention.retention_error < 1e-9


def test_box_contains_nominal_and_is_not_trivial(default_design: DesignResult) -> None:
    for name, (lo, hi) in default_design.box.items():
        g = default_design.gains[name]
        assert lo < g < hi
        assert (hi - lo) / (2 * abs(g)) > 0.005  # every free gain gets at least +-0.5 %


def test_document_fields(default_design: DesignResult) -> None:
    doc = design_to_dict(default_design)
    assert doc["schema"] == SCHEMA == "mavquad.design/2"
    for key in REQUIRED:
        assert key in doc
    assert len(doc["b"]) == 3
    assert np.asarray(doc["K"]).shape == (3, 6)
    assert sorted(doc["gains"]) == [f"k{i}" for i in range(1, 7)]
    assert doc["uncertainty"]["model"] == "paper"
    assert doc["uncertainty"]["q_bounds"] == [[-0.6, 0.6], [-0.6, 0.6]]
    assert {complex(*p) for p in doc["desired_poles"]} == {-2 + 2j, -2 - 2j, -3 + 0j}
    poles = [complex(*p) for p in doc["poles"]]
    for d in (-2 + 2j, -2 - 2j, -3):
        assert min(abs(p - d) for p in poles) < 1e-9
    json.dumps(doc)  # serialisable as is


def test_round_trip_and_recheck(default_design: DesignResult) -> None:
    doc = json.loads(json.dumps(design_to_dict(default_design)))
    loaded = design_from_dict(doc)
    np.testing.assert_array_equal(loaded.k, default_design.k_matrix())
    spec = loaded.spec()
    cert = certify_design_box(spec, loaded.gains, loaded.box)
    assert cert.passed
    again = sampled_check(spec, loaded.box, samples=5000, seed=7)
    assert again.violations == 0
    assert design_hash(doc) == design_hash(design_to_dict(default_design))


@pytest.mark.parametrize(("mutate", "match"), [
    (lambda d: d.update(schema="mavquad.design/9"), "unknown design schema 'mavquad.design/9'"),
    (lambda d: d.pop("box"), "missing key 'box'"),
    (lambda d: d.update(K=[[1, 2]]), "K must be a finite 3x6 matrix"),
    (lambda d: d["airframe"].update(ixx_kg_m2=-1.0), "ixx_kg_m2 must be positive"),
    (lambda d: d["box"].update(k1=[1.0, 2.0]), "gain k1=.* lies outside its box"),
    (lambda d: d["uncertainty"].update(model="wind"), "unknown uncertainty model"),
])
def test_malformed_documents_are_refused(default_design: DesignResult, mutate: object,
                                         match: str) -> None:
    doc = copy.deepcopy(design_to_dict(default_design))
    mutate(doc)  # type: ignore[operator]
    with pytest.raises((DesignFileError, ValueError), match=match):
        design_from_dict(doc)


def test_not_an_object() -> None:
    with pytest.raises(DesignFileError, match="JSON object"):
        design_from_dict([1, 2])
