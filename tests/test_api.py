"""The public API of both packages: what __all__ lists exists, is documented, and works."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest

import mavquad
from mavquad.errors import DesignFileError


def test_mavquad_all_lists_documented_names() -> None:
    for name in mavquad.__all__:
        if name == "__version__":
            continue
        obj = getattr(mavquad, name)
        assert inspect.getdoc(obj), f"mavquad.{name} has no docstring"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        mavquad.nope  # noqa: B018


def test_import_lists_the_api_from_the_shell() -> None:
    out = subprocess.run([sys.executable, "-c", "import mavquad; print(mavquad.__all__)"],
                         capture_output=True, text=True, timeout=60, check=True)
    assert "'make_design'" in out.stdout
    assert "'load_design'" in out.stdout


def test_design_save_load_spread_round_trip(tmp_path: Path) -> None:
    res = mavquad.make_design(plant="ideal", samples=500)
    assert res.certificate.passed
    assert "paper's plant" in res.statement
    path = mavquad.save_design(res, tmp_path / "d.json")
    loaded = mavquad.load_design(path)
    assert loaded.gains == pytest.approx(res.gains)
    sp = mavquad.spread_check(loaded, samples=500)
    assert sp.ok
    assert sp.check.worst_retained_shift < loaded.radius


def test_load_design_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DesignFileError, match=r"bad.json: not valid JSON \(line 1"):
        mavquad.load_design(bad)
    with pytest.raises(DesignFileError, match="cannot read design"):
        mavquad.load_design(tmp_path / "missing.json")
    (tmp_path / "other.json").write_text(json.dumps({"schema": "x/9"}))
    with pytest.raises(DesignFileError, match="unknown design schema 'x/9'"):
        mavquad.load_design(tmp_path / "other.json")


def test_audit_returns_claims() -> None:
    claims = mavquad.audit_paper()
    ids = {c.id for c in claims}
    assert "charpoly_eq12" in ids
    assert next(c for c in claims if c.id == "charpoly_eq12").holds
