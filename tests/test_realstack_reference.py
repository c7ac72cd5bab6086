"""`check-log` on the real stacks' own logs, kept small in logs/ so that CI (no SITL
binaries) checks them: a PX4 v1.17.0 SIH ULog and an ArduPilot 4.7.0-dev DataFlash log of
`sitl-bridge autopilot` flights of logs/design-px4.json, each cut to one doublet by
logs/trim_real_logs.py (values as logged): yaw on PX4 (its retained pair), roll on ArduPilot
(400 Hz records are twice as many bytes per second: a roll doublet, whose residues and the
rate integral's slow pole decide, fits in the size). Against the design they flew they PASS;
against the same design with every rate P halved (so both loop gains halve, and ArduPilot's
I / P doubles) they FAIL."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

LOGS = Path(__file__).resolve().parents[1] / "logs"
DESIGN = LOGS / "design-px4.json"
REFERENCE = [LOGS / "px4-sih-design.ulg", LOGS / "ardupilot-json-design.bin"]
AXIS = {".ulg": "yaw", ".bin": "roll"}


def _check(log: Path, design: Path) -> tuple[int, dict[str, object]]:
    res = subprocess.run([sys.executable, "-m", "sitl_bridge.cli", "check-log", str(log),
                          "--design", str(design), "--json"], capture_output=True, text=True,
                         timeout=300, check=False)
    return res.returncode, json.loads(res.stdout)


@pytest.fixture(scope="module")
def mistuned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    doc = json.loads(DESIGN.read_text())
    for i in range(3):  # rate P halved: k_rate and k_angle = P_angle k_rate both halve
        doc["K"][i][2 * i] *= 0.5
        doc["K"][i][2 * i + 1] *= 0.5
    path = tmp_path_factory.mktemp("mistuned") / "design.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("log", REFERENCE, ids=lambda p: p.suffix)
def test_reference_log_passes_with_its_design(log: Path) -> None:
    assert log.stat().st_size < 600_000  # small enough to keep in the repository
    rc, doc = _check(log, DESIGN)
    assert doc["verdict"] == "PASS", doc["reasons"]
    assert rc == 0
    axes = doc["axes"]
    assert [a["axis"] for a in axes] == [AXIS[log.suffix]]  # the one doublet kept
    decisions = axes[0]["decisions"]
    assert {d["status"] for d in decisions} <= {"inside", "left"}
    if log.suffix == ".ulg":  # the design's retained yaw pair, placed within the radius
        assert sum(d["kind"] == "retained" for d in decisions) == 2
    assert doc["param_differences"] == []


@pytest.mark.parametrize("log", REFERENCE, ids=lambda p: p.suffix)
def test_reference_log_fails_against_a_mistuned_design(log: Path, mistuned: Path) -> None:
    rc, doc = _check(log, mistuned)
    assert doc["verdict"] == "FAIL", doc["reasons"]
    assert rc == 1
    assert any("RATE" in d or "RAT_" in d for d in doc["param_differences"])
    assert any("> radius 0.1 at 3 sigma" in r for r in doc["reasons"])


def test_reference_log_plot_draws_the_identified_poles(tmp_path: Path) -> None:
    """`check-log --plot` on a cascade check draws it (before: "no plot written: PASS,
    nothing identified"): the PNG decodes, and the figure holds each identified pole."""
    from matplotlib.image import imread

    from sitl_bridge import check_log
    from sitl_bridge.logreport import plot_cascade

    png = tmp_path / "check.png"
    res = subprocess.run([sys.executable, "-m", "sitl_bridge.cli", "check-log",
                          str(REFERENCE[0]), "--design", str(DESIGN), "--plot", str(png)],
                         capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert "no plot" not in res.stderr
    assert imread(png).shape[:2] == (576, 768)  # 6.4 x 4.8 in at 120 dpi
    lc = check_log(REFERENCE[0], design=DESIGN)
    real = lc.result
    fig = plot_cascade(real.cascade, real.radius, real.gamma, lc.verdict,
                       tmp_path / "again.png")
    drawn = np.concatenate([line.get_xydata() for line in fig.axes[0].lines
                            if line.get_marker() == "x"])
    fit = real.cascade[0].fit
    assert fit is not None
    assert fit.poles.size >= 3
    for z in fit.poles:  # every identified pole is a marker at its place
        assert np.min(np.hypot(drawn[:, 0] - z.real, drawn[:, 1] - z.imag)) < 1e-9
