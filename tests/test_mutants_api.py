"""Tests written against the mutants of ``mavquad/api.py`` (#17, ``make mutate
MODULE=mavquad/api.py``): the atomic write (whole or nothing, parents made, nothing left
behind), the design file's read errors with their messages, ``Spread.ok``; and making,
saving and re-checking small designs (0.2-1 s each, the specs and the references of
``tests/test_mutants_design.py``: LAPACK, the matrix-exponential sampled loop, the members
drawn again from numpy).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from test_mutants_design import (
    NAMES,
    ONE,
    P1,
    P2,
    P3,
    _design_scope,
    _exact_poles,
    _flown_fixed,
    _flown_members,
    _ideal_check,
    _ideal_spec,
    _margins_np,
    _yaw_box,
)

from mavquad.airframe import Airframe
from mavquad.api import Spread, load_design, make_design, save_design, spread_check, write_atomic
from mavquad.design import DesignResult, SampledCheck, design_to_dict
from mavquad.errors import DesignFileError
from mavquad.model import UncertaintySet

REFERENCE = Path(__file__).resolve().parents[1] / "logs" / "design-px4.json"


def test_write_atomic_whole_or_nothing(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "out.json"  # parents made
    assert write_atomic(target, "first\nÄ\n") == target
    assert target.read_bytes() == "first\nÄ\n".encode()  # UTF-8 whatever the locale
    assert write_atomic(str(target), "second") == target  # a str path too, replaced whole
    assert target.read_text(encoding="utf-8") == "second"
    assert sorted(os.listdir(target.parent)) == ["out.json"]  # no temporary file left
    with pytest.raises(TypeError):
        write_atomic(target, b"bytes are not text")  # type: ignore[arg-type]
    assert target.read_text(encoding="utf-8") == "second"  # the old content kept
    assert sorted(os.listdir(target.parent)) == ["out.json"]


def test_load_design_errors_say_what_and_where(tmp_path: Path) -> None:
    missing = tmp_path / "none.json"
    with pytest.raises(DesignFileError, match=rf"^{missing}: cannot read design: No such file "
                                              r"or directory$"):
        load_design(missing)
    bad = tmp_path / "bad.json"
    bad.write_text("{\n  \"schema\": \n}", encoding="utf-8")
    with pytest.raises(DesignFileError, match=rf"^{bad}: not valid JSON \(line 3: Expecting "
                                              r"value\)$"):
        load_design(bad)
    latin = tmp_path / "latin.json"
    latin.write_bytes(b'{"name": "F\xe4hre"}')
    with pytest.raises(DesignFileError, match=rf"^{latin}: not valid JSON$"):
        load_design(latin)
    wrong = tmp_path / "wrong.json"
    doc = json.loads(REFERENCE.read_text(encoding="utf-8"))
    doc["schema"] = "x"
    wrong.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(DesignFileError, match=rf"^{wrong}: unknown design schema 'x'"):
        load_design(wrong)
    assert load_design(str(REFERENCE)).doc == json.loads(REFERENCE.read_text("utf-8"))


def test_spread_ok_means_no_violation() -> None:
    def spread(violations: int) -> Spread:
        return Spread(SampledCheck(1280, 20, 1, 0.05, -4.0, violations), 0.1, -3.0)

    assert spread(0).ok
    assert not spread(1).ok


def test_write_atomic_writes_beside_the_target(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """The temporary file is made in the target's folder (a rename across file systems
    would fail), never in the system's temporary folder, which is made unusable here."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "no such folder"))
    target = tmp_path / "out" / "design.json"
    write_atomic(target, "{}")
    assert target.read_text(encoding="utf-8") == "{}"


def test_audit_paper_audits_the_airframe_given() -> None:
    from mavquad.airframe import Airframe
    from mavquad.api import audit_paper
    from mavquad.audit import run_audit

    assert [c.to_dict() for c in audit_paper()] == [c.to_dict() for c in run_audit()]
    other = Airframe(**{**Airframe.paper().to_dict(), "ixx_kg_m2": 9e-5, "iyy_kg_m2": 9e-5})
    assert [c.to_dict() for c in audit_paper(other)] == [c.to_dict() for c in run_audit(other)]
    assert [c.to_dict() for c in audit_paper(other)] != [c.to_dict() for c in audit_paper()]


# ----- making, saving and re-checking small designs (0.2-1 s each; see test_mutants_design) --

@pytest.fixture(scope=_design_scope)
def small() -> tuple[DesignResult, list[str]]:
    messages: list[str] = []
    return make_design(spec=_ideal_spec(), samples=300, seed=5,
                       progress=messages.append), messages


def test_make_design_runs_the_spec_given(small: tuple[DesignResult, list[str]]) -> None:
    res, messages = small
    # the spec given, with the samples, seed and progress given: yaw s^2 + 12 s + 45 (b = 1)
    assert res.spec == _ideal_spec()
    assert res.gains["k5"] == pytest.approx(45.0, rel=1e-12)
    assert res.gains["k6"] == pytest.approx(12.0, rel=1e-12)
    assert (res.sampled.random, res.sampled.seed) == (300, 5)
    assert messages[0] == "retention: choosing the axis assignment and residue poles"
    assert messages[-1] == "sampled check: all vertices and 300 random members of box x q-set"
    assert res.certificate.passed


def test_make_design_defaults_to_table_one_and_the_documented_sample() -> None:
    # Table I: b = arm / inertia per axis (by hand); the same poles as the b = 1 spec, so
    # yaw's gains are 45 / b3 and 12 / b3
    b = np.array([0.235 / 6.12233e-05, 0.235 / 6.12233e-05, 0.235 / 8.11858e-05])
    fixed = {"k1": 8.0 / b[0], "k2": 4.0 / b[0], "k3": 17.0 / b[1], "k4": 8.0 / b[1]}
    res = make_design(plant="ideal", desired=(*P1, *P2, *P3), gamma=-6.0, radius=0.5,
                      fixed=fixed, uncertainty=UncertaintySet("gyro", ((-0.1, 0.1), (-0.1, 0.1))))
    assert res.spec.airframe == Airframe.paper()
    assert res.spec.plant.is_ideal
    assert res.gains["k5"] == pytest.approx(45.0 / b[2], rel=1e-9)
    assert res.gains["k6"] == pytest.approx(12.0 / b[2], rel=1e-9)
    assert (res.sampled.random, res.sampled.seed) == (100_000, 0)
    assert res.sampled.violations == 0


@pytest.fixture(scope=_design_scope)
def flown_made() -> tuple[DesignResult, list[str]]:
    messages: list[str] = []
    return make_design(ONE, samples=20, seed=2, progress=messages.append,
                       desired=(*P1, *P2, *P3), gamma=-6.0, radius=0.5, fixed=_flown_fixed(),
                       uncertainty=UncertaintySet("gyro", ((-0.1, 0.1), (-0.1, 0.1))),
                       inertia_rel=0.002, lag_range_s=(0.0195, 0.0205)), messages


def test_make_design_passes_the_options_to_the_flown_default(
        flown_made: tuple[DesignResult, list[str]]) -> None:
    res, messages = flown_made
    spec = res.spec
    assert spec.airframe == ONE
    assert (spec.plant.lag_s, spec.plant.rate_hz, spec.plant.delay_periods) == (0.02, 250.0, 0)
    assert (spec.physical.inertia_rel, spec.physical.lag_s) == (0.002, (0.0195, 0.0205))
    g = np.array([[res.gains[n] for n in NAMES]])
    poles = _exact_poles("gyro", g, np.zeros(2), np.ones(3), np.full(3, 0.02), 0.004)[0]
    for d in spec.desired:  # held on the exact sampled loop (matrix exponential)
        assert np.min(np.abs(poles - d)) < 1e-6
    assert (res.sampled.random, res.sampled.seed, res.sampled.vertices) == (20, 2, 80)
    assert any(m.startswith("continuous equivalent vs exact sampled loop") for m in messages)


def test_save_design_writes_the_document_whole(small: tuple[DesignResult, list[str]],
                                               tmp_path: Path) -> None:
    res, _ = small
    path = tmp_path / "out" / "design.json"
    assert save_design(res, path) == path
    text = path.read_text(encoding="utf-8")
    doc = json.loads(json.dumps(design_to_dict(res)))
    assert text == json.dumps(doc, indent=2) + "\n"
    assert json.loads(text) == doc
    assert sorted(os.listdir(path.parent)) == ["design.json"]
    assert load_design(path).box == res.box


def test_spread_check_resamples_the_saved_design(small: tuple[DesignResult, list[str]],
                                                 tmp_path: Path) -> None:
    res, _ = small
    path = save_design(res, tmp_path / "design.json")
    loaded = load_design(path)
    spec = loaded.spec()
    got = spread_check(loaded, samples=200, seed=4)
    nv, worst, _, bad = _ideal_check(spec, loaded.box, 200, 4)  # LAPACK on the same members
    assert (got.check.vertices, got.check.random, got.check.seed) == (nv, 200, 4)
    assert got.check.worst_retained_shift == pytest.approx(worst, abs=1e-9)
    assert got.check.violations == bad == 0
    assert (got.radius, got.gamma) == (0.5, -6.0)
    assert got.ok
    # the defaults: 100,000 members of seed 1
    many = spread_check(loaded)
    nv, worst, _, bad = _ideal_check(spec, loaded.box, 100_000, 1)
    assert (many.check.random, many.check.seed) == (100_000, 1)
    assert many.check.worst_retained_shift == pytest.approx(worst, abs=1e-9)
    # a box wider than certified: the members that break the radius are counted, not ok
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc["box"] = {n: list(v) for n, v in _yaw_box((41.4, 48.6), (11.04, 12.96)).items()}
    doc["gains"] = {**doc["gains"], "k5": 45.0, "k6": 12.0}
    wide = tmp_path / "wide.json"
    wide.write_text(json.dumps(doc), encoding="utf-8")
    bad_check = spread_check(load_design(wide), samples=100, seed=2)
    _, _, _, bad = _ideal_check(spec, load_design(wide).box, 100, 2)
    assert bad_check.check.violations == bad > 0
    assert not bad_check.ok


def test_spread_check_of_a_flown_design_samples_the_physical_set(
        flown_made: tuple[DesignResult, list[str]], tmp_path: Path) -> None:
    res, _ = flown_made
    loaded = load_design(save_design(res, tmp_path / "flown.json"))
    got = spread_check(loaded, samples=40, seed=6)
    g, q, b, lag, nv = _flown_members(loaded.spec(), loaded.box, 40, 6)
    shift, resid = _margins_np(_exact_poles("gyro", g, q, b, lag, 0.004), loaded.desired)
    assert (got.check.vertices, got.check.random, got.check.seed) == (nv, 40, 6) == (80, 40, 6)
    assert got.check.worst_retained_shift == pytest.approx(float(shift.max()), abs=1e-7)
    assert got.check.worst_residue_real == pytest.approx(float(resid.max()), abs=1e-7)
    assert got.ok
