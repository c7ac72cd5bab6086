"""Tests written against the mutants of ``mavquad/api.py`` (#17, ``make mutate
MODULE=mavquad/api.py``): the atomic write (whole or nothing, parents made, nothing left
behind), the design file's read errors with their messages, ``Spread.ok``. Making a design
(``make_design``, ``save_design``) and re-checking one (``spread_check``, 8 s on the
reference design) are left to the slow tests.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from mavquad.api import Spread, load_design, write_atomic
from mavquad.design import SampledCheck
from mavquad.errors import DesignFileError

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
