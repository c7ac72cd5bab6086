"""The `mavquad` command as a user runs it: real processes, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mavquad.plots import FIGURES

TABLE_I = ("ixx_kg_m2 = 6.12233e-5\niyy_kg_m2 = 6.12233e-5\nizz_kg_m2 = 8.11858e-5\n"
           "mass_kg = 0.5\narm_m = 0.235\nomega_r_rad_s = 0.125\njr_kg_m2 = 6e-5\n")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavquad.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300, check=False)


@pytest.fixture(scope="module")
def design_file(tmp_path_factory: pytest.TempPathFactory, once_per_run: Any) -> Path:
    """`mavquad design` run once per test run (whichever xdist worker asks first); the
    others read its document, written here for each."""
    def make() -> tuple[int, str, str, str]:
        d = tmp_path_factory.mktemp("cli")
        out = run("design", "--samples", "2000", "-o", "design.json", cwd=d)
        text = (d / "design.json").read_text() if out.returncode == 0 else ""
        return out.returncode, out.stdout, out.stderr, text

    rc, stdout, stderr, text = once_per_run("cli_design", make)
    assert rc == 0, stderr
    assert "certificate: PASSED" in stdout
    path = tmp_path_factory.mktemp("cli") / "design.json"
    path.write_text(text)
    return path


def test_design_writes_a_versioned_document(design_file: Path) -> None:
    doc = json.loads(design_file.read_text())
    assert doc["schema"] == "mavquad.design/2"
    assert doc["plant"]["model"] == "flown"
    assert doc["plant"]["rate_hz"] == 250.0
    assert doc["certificate"]["passed"] is True


def _bad_toml(tmp: Path, text: str) -> str:
    p = tmp / "af.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize(("args", "culprit"), [
    (("--airframe", "@neg"), "ixx_kg_m2 must be positive"),
    (("--airframe", "@missing"), "missing airframe key 'izz_kg_m2'"),
    (("--desired", "1+2i,1-2i,-3"), "desired pole 1+2i is not in the open left half plane"),
    (("--desired", "-2+2i,-2-2i,-3", "--gamma", "-1"), "gamma line -1 is right of desired pole"),
    (("--fix", "k9=0.1"), "unknown gain 'k9'"),
    (("--fix", "k1"), "is not NAME=VALUE"),
    (("--desired", "-2+xi"), "is not a number like -2+2i"),
    (("--uncertainty", "wind"), "invalid choice: 'wind'"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, args: tuple[str, ...],
                                                  culprit: str) -> None:
    resolved = []
    for a in args:
        if a == "@neg":
            a = _bad_toml(tmp_path, TABLE_I.replace("ixx_kg_m2 = 6.12233e-5", "ixx_kg_m2 = -1"))
        elif a == "@missing":
            a = _bad_toml(tmp_path, TABLE_I.replace("izz_kg_m2 = 8.11858e-5\n", ""))
        resolved.append(a)
    out = run("design", *resolved, "-o", "d.json", cwd=tmp_path)
    assert out.returncode != 0
    assert culprit in out.stderr
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr  # one line, no usage block, no stack
    assert lines[0].startswith("mavquad design: error: ")
    assert not (tmp_path / "d.json").exists()


@pytest.mark.parametrize(("plant", "root"), [("ideal", "-2.0216"), ("flown", "-1.9982")])
def test_infeasible_design_exits_2_naming_axis_and_pole(tmp_path: Path, plant: str,
                                                        root: str) -> None:
    # (20)'s fixed roll gains put a root right of gamma -3: -2.0216 on (7)-(8) (the paper's
    # s^2 + b1 k2 s + b1 k1 by hand: -b1 k2 / 2 + sqrt(...) = -2.0216), -1.9982 with the
    # 20 ms lag sampled at 250 Hz
    out = run("design", "--plant", plant, "--fix", "k1=0.005,k2=0.003", "-o", "d.json",
              cwd=tmp_path)
    assert out.returncode == 2
    assert "roll axis" in out.stderr
    assert root in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "d.json").exists()


def test_audit_json(tmp_path: Path) -> None:
    out = run("audit", "--json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    ids = {c["id"] for c in doc["claims"]}
    assert {"kharitonov_box_eq16", "robust_stability_eq24_25", "dominant_radius_fig6"} <= ids
    for c in doc["claims"]:
        assert set(c) == {"id", "where", "claim", "computed", "holds", "detail"}


def test_a_reader_that_goes_away_is_not_an_error(tmp_path: Path) -> None:
    """`mavquad audit | head -1`: the reader closes the pipe; no error line, exit 141."""
    with subprocess.Popen([sys.executable, "-m", "mavquad.cli", "audit"], cwd=tmp_path,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdout is not None
        assert proc.stderr is not None
        proc.stdout.close()  # before anything is written: every write meets a closed pipe
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=120) == 141, err
    assert err == ""


def _assert_drawn(png: Path) -> None:
    """A PNG that decodes, of a figure's size, with data drawn on it: coloured pixels (the
    frame, ticks and text are black or grey on white; poles and lines are in colour)."""
    from matplotlib.image import imread

    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rgb = imread(png)[..., :3]
    # 6.4 x 4.8, 11 x 4.8 or 11 x 6 in at 120 dpi
    assert rgb.shape[:2] in ((576, 768), (576, 1320), (720, 1320)), (png.name, rgb.shape)
    ink = float(np.mean(rgb.min(axis=2) < 0.9))
    assert 0.01 < ink < 0.6, (png.name, ink)  # neither blank nor filled
    coloured = int(np.sum(rgb.max(axis=2) - rgb.min(axis=2) > 0.3))
    assert coloured > 200, (png.name, coloured)  # the data, not only the frame


def test_plots_and_spread(design_file: Path, tmp_path: Path) -> None:
    out = run("plots", "--design", str(design_file), "--out", str(tmp_path / "figs"),
              cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    for name in FIGURES:
        _assert_drawn(tmp_path / "figs" / name)
    sp = run("spread", "--design", str(design_file), "--samples", "5000", "--json", cwd=tmp_path)
    assert sp.returncode == 0, sp.stderr
    assert json.loads(sp.stdout)["violations"] == 0


@pytest.mark.parametrize(("content", "culprit"), [
    ("{not json", "not valid JSON"),
    ('{"schema": "mavquad.design/7"}', "unknown design schema 'mavquad.design/7'"),
])
def test_bad_design_file(tmp_path: Path, content: str, culprit: str) -> None:
    p = tmp_path / "design.json"
    p.write_text(content)
    out = run("plots", "--design", str(p), "--out", str(tmp_path / "o"), cwd=tmp_path)
    assert out.returncode == 2
    assert culprit in out.stderr
    assert "Traceback" not in out.stderr
    missing = run("plots", "--design", str(tmp_path / "nope.json"), cwd=tmp_path)
    assert missing.returncode == 2
    assert "cannot read design" in missing.stderr
