"""`check-log` on the real stacks' own logs, kept small in logs/ so that CI (no SITL
binaries) checks them: a PX4 v1.17.0 SIH ULog and an ArduPilot 4.7.0-dev DataFlash log of
`sitl-bridge autopilot` flights of logs/design-px4.json, each cut to one doublet by
logs/trim_real_logs.py (values as logged): yaw on PX4 (its retained pair), roll on ArduPilot
(400 Hz records are twice as many bytes per second: a roll doublet, whose residues and the
rate integral's slow pole decide, fits in the size).

PASS means the design's promise held on what flew (#27): on PX4 it does; on ArduPilot the
rate integral (ATC_RAT_*_I at its documented minimum, 0.01) adds a slow pole right of gamma,
which the loop model explains and the design does not allow: FAIL. Against a consistent
design whose desired poles lie 0.3 rad/s away (logs/design-px4-moved.json) both FAIL; a
document whose K was halved after it was made is refused (exit 2)."""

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


MOVED = LOGS / "design-px4-moved.json"
#: each log's verdict against the design it flew, and why
OWN_VERDICT = {".ulg": "PASS", ".bin": "FAIL"}


@pytest.mark.parametrize("log", REFERENCE, ids=lambda p: p.suffix)
def test_reference_log_against_its_design(log: Path) -> None:
    assert log.stat().st_size < 600_000  # small enough to keep in the repository
    rc, doc = _check(log, DESIGN)
    want = OWN_VERDICT[log.suffix]
    assert doc["verdict"] == want, doc["reasons"]
    assert rc == {"PASS": 0, "FAIL": 1}[want]
    axes = doc["axes"]
    assert [a["axis"] for a in axes] == [AXIS[log.suffix]]  # the one doublet kept
    assert axes[0]["model_validity"] == "explained"  # the model explains both flights
    decisions = axes[0]["decisions"]
    if log.suffix == ".ulg":  # the design's retained yaw pair, placed within the radius
        assert {d["status"] for d in decisions} <= {"inside", "left"}
        assert sum(d["kind"] == "retained" for d in decisions) == 2
        assert axes[0]["promise"] == "kept"
    else:  # the integral's slow pole, right of gamma, and nothing else against the promise
        assert axes[0]["promise"] == "missed"
        right = [d for d in decisions if d["status"] == "right"]
        assert len(right) == 1
        assert -0.6 < right[0]["identified"][0] < -0.5  # -I/P-like: I 0.01 over rate P
        assert any("right of gamma -3" in r for r in doc["reasons"])
    assert doc["param_differences"] == []


@pytest.mark.parametrize("log", REFERENCE, ids=lambda p: p.suffix)
def test_reference_log_fails_against_a_design_whose_poles_lie_elsewhere(log: Path) -> None:
    """A consistent design (its gains give its poles) retaining -1.7 +- 2i and -2.7, 0.3
    rad/s right of what flew: the model still explains the flight (it predicts from the
    log's parameters), and the promise is missed."""
    rc, doc = _check(log, MOVED)
    assert doc["verdict"] == "FAIL", doc["reasons"]
    assert rc == 1
    assert doc["axes"][0]["model_validity"] == "explained"
    assert doc["axes"][0]["promise"] == "missed"
    assert any("RATE" in d or "RAT_" in d for d in doc["param_differences"])
    if log.suffix == ".ulg":
        assert sum("> radius 0.1 at 3 sigma" in r for r in doc["reasons"]) == 2


def test_a_document_edited_after_it_was_made_is_refused(tmp_path: Path) -> None:
    """Rate P halved in the document's K, its claims left: exit 2, one line naming it."""
    doc = json.loads(DESIGN.read_text())
    for i in range(3):
        doc["K"][i][2 * i] *= 0.5
        doc["K"][i][2 * i + 1] *= 0.5
    path = tmp_path / "design.json"
    path.write_text(json.dumps(doc))
    res = subprocess.run([sys.executable, "-m", "sitl_bridge.cli", "check-log",
                          str(REFERENCE[0]), "--design", str(path)], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 2
    assert res.stdout == ""
    assert res.stderr.count("\n") == 1
    assert "K is not the matrix of its gains" in res.stderr
    # gains and box too: K and gains agree, the claimed poles do not
    doc["gains"] = {f"k{j + 1}": doc["K"][j // 2][j] for j in range(6)}
    doc["box"] = {n: [0.999 * v, 1.001 * v] for n, v in doc["gains"].items()}
    path.write_text(json.dumps(doc))
    res = subprocess.run([sys.executable, "-m", "sitl_bridge.cli", "check-log",
                          str(REFERENCE[0]), "--design", str(path)], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 2
    assert "its gains do not give the desired pole" in res.stderr
    assert "Traceback" not in res.stderr


def test_reference_log_plot_draws_the_identified_poles(tmp_path: Path) -> None:
    """`check-log --plot` on a cascade check draws it (before: "no plot written: PASS,
    nothing identified"): the PNG decodes, and the figure holds each identified pole."""
    from matplotlib.image import imread

    from sitl_bridge import check_log
    from sitl_bridge.check.report import plot_cascade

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


def test_every_log_type_carries_both_answers() -> None:
    """#27: LogCheck and check-log --json carry the promise and the model's validity beside
    the verdict, on our MCAP records and on the real stacks' logs alike."""
    from sitl_bridge import check_log

    cases = {LOGS / "flight_correct.mcap": ("PASS", "kept", "explained"),
             LOGS / "flight_mistuned.mcap": ("FAIL", "missed", "explained"),
             REFERENCE[0]: ("PASS", "kept", "explained"),
             REFERENCE[1]: ("FAIL", "missed", "explained")}
    for log, want in cases.items():
        c = check_log(log, design=None if log.suffix == ".mcap" else DESIGN)
        assert (c.verdict, c.promise, c.model_validity) == want, log.name
        doc = c.to_json()
        assert (doc["verdict"], doc["promise"], doc["model_validity"]) == want, log.name


def test_px4_sih_predictions_come_from_the_stack_loop() -> None:
    """#27: on a PX4 SIH log (SIH_T_TAU among its parameters) the model validity predicts
    with PX4's loop as it runs (mavquad.stackloop: the 40 Hz gyro biquad, SIH's step), which
    puts the yaw pair at -2.019 +- 1.992i, 0.018 from the identified -2.011 +- 2.008i; the
    ArduPilot log keeps the lumped cascade."""
    _, doc = _check(REFERENCE[0], DESIGN)
    axis = doc["axes"][0]
    assert axis["prediction_model"].startswith("the stack's loop as it runs")
    pred = np.array([complex(*p) for p in axis["predicted_poles"]])
    assert np.min(np.abs(pred - (-2.019 + 1.992j))) < 2e-3
    ident = np.array([complex(*p) for p in axis["identified_poles"]])
    assert np.min(np.abs(ident - (-2.019 + 1.992j))) < 0.02
    _, ap = _check(REFERENCE[1], DESIGN)
    assert ap["axes"][0]["prediction_model"].startswith("the lumped cascade")


#: PX4 v1.17.0 SIH flown stock (`sitl-bridge autopilot --stack px4 --stock --design
#: logs/design-px4-stock.json`, 2026-12-24 17:20 UTC: PX4's own parameters and logging
#: profile, only the export uploaded, the 2 Hz yaw torque filter and 40 Hz gyro filter on),
#: cut to its four yaw doublets by logs/trim_real_logs.py (98.5-129.5 s).
STOCK = LOGS / "stock" / "px4-sih-stock.ulg"
STOCK_DESIGN = LOGS / "design-px4-stock.json"


def test_stock_px4_keeps_the_stack_design_s_promise_within_a_fifth_of_the_radius() -> None:
    assert STOCK.stat().st_size < 800_000
    rc, doc = _check(STOCK, STOCK_DESIGN)
    assert (rc, doc["verdict"]) == (0, "PASS"), doc["reasons"]
    assert doc["param_differences"] == []
    (yaw,) = doc["axes"]
    assert (yaw["axis"], yaw["model_validity"], yaw["promise"]) == ("yaw", "explained", "kept")
    retained = [d for d in yaw["decisions"] if d["kind"] == "retained"]
    assert len(retained) == 2
    for d in retained:  # r / 5: the stack loop's model is what the design was made for
        assert abs(complex(*d["identified"]) - complex(-2.0, np.sign(d["identified"][1]) * 2)
                   ) < 0.02


def test_stock_px4_fails_a_design_whose_poles_lie_elsewhere() -> None:
    rc, doc = _check(STOCK, MOVED)
    assert (rc, doc["verdict"]) == (1, "FAIL"), doc["reasons"]
    assert doc["axes"][0]["promise"] == "missed"
