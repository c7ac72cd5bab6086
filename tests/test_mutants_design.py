"""Tests written against the mutants of ``mavquad/design.py``'s document layer (#17, ``make
mutate MODULE=mavquad/design.py``): reading a design document back (every typed piece
against the JSON as the json module reads it), each refusal and its message, the hash as
its definition states it (SHA-256 of the canonical JSON), the old schema's defaults and
note. The document is the repository's reference design, ``logs/design-px4.json``; running
a design (7-40 s) is left to ``tests/test_design.py``.
"""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mavquad.design import design_from_dict, design_hash, schema_note
from mavquad.errors import DesignFileError

DOC: dict[str, Any] = json.loads(
    (Path(__file__).resolve().parents[1] / "logs" / "design-px4.json").read_text())


def _doc() -> dict[str, Any]:
    return copy.deepcopy(DOC)


def test_every_piece_is_read_as_written() -> None:
    d = design_from_dict(_doc())
    assert d.doc == DOC
    np.testing.assert_array_equal(d.k, np.array(DOC["K"]))
    assert d.k.dtype == np.float64
    assert d.gains == DOC["gains"]
    assert d.box == {n: (lo, hi) for n, (lo, hi) in DOC["box"].items()}
    assert d.desired == tuple(complex(re, im) for re, im in DOC["desired_poles"])
    assert (d.gamma, d.radius) == (DOC["gamma"], DOC["radius"])
    assert d.uncertainty.model == DOC["uncertainty"]["model"]
    assert d.uncertainty.q_bounds == tuple(tuple(b) for b in DOC["uncertainty"]["q_bounds"])
    assert d.structure.layout == tuple(tuple(r) for r in DOC["structure"])
    p = DOC["plant"]
    assert (d.plant.lag_s, d.plant.rate_hz, d.plant.delay_periods) == (
        p["lag_s"], p["rate_hz"], p["delay_periods"])
    ph = DOC["physical"]
    assert (d.physical.inertia_rel, d.physical.arm_rel, d.physical.lag_s) == (
        ph["inertia_rel"], ph["arm_rel"], tuple(ph["lag_s"]))
    assert d.airframe.to_dict() == DOC["airframe"]
    spec = d.spec()
    assert spec.convention == DOC["b_convention"]
    assert spec.fixed == DOC["fixed"]
    assert (spec.gamma, spec.radius, spec.desired) == (d.gamma, d.radius, d.desired)
    assert spec.plant == d.plant
    assert spec.physical == d.physical
    assert spec.structure == d.structure
    assert spec.uncertainty == d.uncertainty
    assert spec.airframe == d.airframe
    assert schema_note(d) == ""


def test_defaults_of_an_older_document() -> None:
    doc = _doc()
    doc["schema"] = "mavquad.design/1"
    for key in ("plant", "physical", "structure", "b_convention", "fixed"):
        del doc[key]
    d = design_from_dict(doc)
    assert (d.plant.lag_s, d.plant.rate_hz, d.plant.delay_periods) == (0.0, 0.0, 0)
    assert d.plant.is_ideal
    assert (d.physical.inertia_rel, d.physical.arm_rel, d.physical.lag_s) == (0.0, 0.0, None)
    # the paper's layout of (9): k1 k2 on roll, k3 k4 on pitch, k5 k6 on yaw
    assert d.structure.layout == tuple(tuple(r) for r in DOC["structure"])
    assert d.spec().convention == "arm_over_inertia"
    assert d.spec().fixed == {}
    assert schema_note(d) == (
        "note: this is a mavquad.design/1 file, designed and certified for the paper's plant "
        "(no actuator lag, continuous control); remake it with `mavquad design` to certify "
        "the flown plant")
    doc["plant"] = None  # written as null: the ideal plant too
    doc["physical"] = {"inertia_rel": 0.02}
    d = design_from_dict(doc)
    assert d.plant.is_ideal
    assert (d.physical.inertia_rel, d.physical.arm_rel, d.physical.lag_s) == (0.02, 0.0, None)


def _refused(doc: Any, message: str, source: str | None = None) -> None:
    kw = {} if source is None else {"source": source}
    with pytest.raises(DesignFileError, match=message):
        design_from_dict(doc, **kw)


def test_refusals_name_the_source_and_the_key() -> None:
    _refused([1, 2], r"^design: a design document is a JSON object$")
    _refused("x", r"^f\.json: a design document is a JSON object$", "f.json")
    doc = _doc()
    doc["schema"] = "mavquad.design/9"
    _refused(doc, r"^design: unknown design schema 'mavquad\.design/9'; this tool reads "
                  r"'mavquad\.design/2', 'mavquad\.design/1'$")
    for key in ("airframe", "b", "K", "gains", "box", "desired_poles", "poles", "gamma",
                "radius", "uncertainty", "certificate"):
        doc = _doc()
        del doc[key]
        _refused(doc, rf"^design: missing key '{key}'$")
    for k in ([[0.0] * 6] * 2, [[0.0] * 5] * 3, [[float("nan")] + [0.0] * 5] + [[0.0] * 6] * 2):
        doc = _doc()
        doc["K"] = k
        _refused(doc, r"^design: K must be a finite 3x6 matrix$")
    doc = _doc()
    del doc["gains"]["k3"]
    _refused(doc, r"^design: malformed design document \(KeyError: 'k3'\)$")
    doc = _doc()
    doc["uncertainty"]["q_bounds"] = [[-0.6, 0.6]]
    _refused(doc, r"^design: malformed design document \(IndexError: ")
    doc = _doc()
    doc["airframe"]["arm_m"] = -1.0
    _refused(doc, r"^design: malformed design document \(AirframeError: design: airframe: "
                  r"airframe arm_m must be positive, got -1\.0\)$")
    doc = _doc()
    lo, hi = doc["box"]["k2"]
    for outside in (lo - 1e-9, hi + 1e-9):
        doc["gains"]["k2"] = outside
        _refused(doc, rf"^design: gain k2={outside} lies outside its box \[{lo}, {hi}\]$")
    for edge in (lo, hi):  # the box's ends are in it
        doc["gains"]["k2"] = edge
        assert design_from_dict(doc).gains["k2"] == edge


def test_hash_is_sha256_of_the_canonical_json() -> None:
    canonical = json.dumps(DOC, sort_keys=True, separators=(",", ":")).encode()
    assert design_hash(DOC) == hashlib.sha256(canonical).hexdigest()
    reordered = dict(reversed(list(DOC.items())))
    assert design_hash(reordered) == design_hash(DOC)  # key order is not content
    changed = _doc()
    changed["gamma"] = -3.5
    assert design_hash(changed) != design_hash(DOC)


def test_the_optional_pieces_are_read_when_present() -> None:
    """The reference design has no fixed gains, the default b convention, the paper's
    layout, a symmetric q box, no delay and no arm uncertainty: a document with each of them
    otherwise."""
    doc = _doc()
    doc["fixed"] = {"k3": 0.5}
    doc["b_convention"] = "unit_arm"
    layout = [["k2", "k1", None, None, None, None], [None, None, "k4", "k3", None, None],
              [None, None, None, None, "k6", "k5"]]
    doc["structure"] = layout
    doc["uncertainty"]["q_bounds"] = [[-0.6, 0.5], [-0.3, 0.4]]
    doc["K"] = [[int(round(v * 1000)) for v in row] for row in doc["K"]]  # integers
    doc["plant"]["delay_periods"] = 1
    doc["physical"]["arm_rel"] = 0.02
    d = design_from_dict(doc)
    assert d.plant.delay_periods == 1
    assert d.physical.arm_rel == 0.02
    assert d.k.dtype == np.float64
    np.testing.assert_array_equal(d.k, np.array(doc["K"], dtype=float))
    assert d.structure.layout == tuple(tuple(r) for r in layout)
    assert d.uncertainty.q_bounds == ((-0.6, 0.5), (-0.3, 0.4))
    spec = d.spec()
    assert spec.fixed == {"k3": 0.5}
    assert spec.convention == "unit_arm"
    assert spec.structure.layout == tuple(tuple(r) for r in layout)
