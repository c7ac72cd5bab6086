"""Designs for the flown plant: exact retention, the physical certificate, documents, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

from mavquad.design import (
    DesignResult,
    certify_design_box,
    design_from_dict,
    design_to_dict,
    schema_note,
)
from mavquad.retention import retention_margins


def _python_control_poles(k: np.ndarray, b: np.ndarray, lag_s: float, period_s: float
                          ) -> np.ndarray:
    """Independent reference: each axis discretised by python-control, loop closed there."""
    out = []
    for i in range(3):
        a = np.array([[0, 1, 0], [0, 0, b[i]], [0, 0, -1 / lag_s]])
        bm = np.array([[0], [0], [1 / lag_s]])
        c = np.array([[k[i, 2 * i], k[i, 2 * i + 1], 0.0]])
        cl = control.feedback(control.c2d(control.ss(a, bm, c, 0), period_s, "zoh"), 1)
        out.extend(np.log(np.asarray(control.poles(cl), dtype=complex)) / period_s)
    return np.array(out)


def test_flown_design_retains_the_poles_exactly_on_the_sampled_lagged_plant(
        flown_design: DesignResult) -> None:
    spec = flown_design.spec
    ref = _python_control_poles(flown_design.k_matrix(), spec.b, spec.plant.lag_s,
                                spec.plant.period_s)
    for d in spec.desired:
        assert np.min(np.abs(ref - d)) < 1e-6
    shift, res = retention_margins(ref[None], spec.desired)
    assert res[0] < spec.gamma


def test_paper_design_misses_the_radius_on_the_flown_plant(default_design: DesignResult) -> None:
    """Why the flown plant is the default: the (7)-(8) design flown with 20 ms and 250 Hz."""
    spec = default_design.spec
    ref = _python_control_poles(default_design.k_matrix(), spec.b, 0.02, 0.004)
    shift, _ = retention_margins(ref[None], spec.desired)
    assert shift[0] > spec.radius


def test_flown_certificate_and_sampled_check_hold(flown_design: DesignResult) -> None:
    assert flown_design.certificate.passed, flown_design.certificate.reason
    assert flown_design.sampled.violations == 0
    assert flown_design.sampled.worst_retained_shift < flown_design.spec.radius
    assert 0 < flown_design.zoh_margin < 0.02
    # every free gain has a box of positive width
    for n in flown_design.spec.free_names:
        lo, hi = flown_design.box[n]
        assert hi > lo


def test_flown_certificate_refuses_a_box_that_breaks_the_radius(
        flown_design: DesignResult) -> None:
    spec = flown_design.spec
    g = flown_design.gains
    wide = {n: (g[n] - 6 * (g[n] - lo), g[n] + 6 * (hi - g[n]))
            for n, (lo, hi) in flown_design.box.items()}
    assert not certify_design_box(spec, g, wide).passed
    # and a member of that box really breaks it (exact sampled loop, python-control)
    k = flown_design.k_matrix().copy()
    k[2, 4] = wide["k5"][1]
    k[2, 5] = wide["k6"][0]
    k[1, 2] = wide["k3"][1]
    k[1, 3] = wide["k4"][0]
    worst = 0.0
    for scale in (0.99, 1.01):
        ref = _python_control_poles(k, spec.b * scale, 0.022, 0.004)
        worst = max(worst, float(retention_margins(ref[None], spec.desired)[0][0]))
    assert worst > spec.radius


def test_document_states_the_certified_physical_set(flown_design: DesignResult) -> None:
    doc = design_to_dict(flown_design)
    assert doc["schema"] == "mavquad.design/2"
    assert doc["plant"] == {"model": "flown", "lag_s": 0.02, "rate_hz": 250.0,
                            "delay_periods": 0, "equivalent_lag_s": pytest.approx(0.022)}
    assert doc["physical"] == {"inertia_rel": 0.01, "arm_rel": 0.0,
                               "lag_s": [pytest.approx(0.018), pytest.approx(0.022)]}
    assert "inertia within +-1.0%" in doc["certified"]
    assert "actuator lag in [18, 22] ms" in doc["certified"]
    back = design_from_dict(json.loads(json.dumps(doc)))
    assert back.plant == flown_design.spec.plant
    assert back.physical == flown_design.spec.physical
    assert schema_note(back) == ""


def test_version_1_documents_still_read_with_a_note(default_design: DesignResult) -> None:
    doc = design_to_dict(default_design)
    doc["schema"] = "mavquad.design/1"
    for key in ("plant", "physical", "certified"):
        doc.pop(key)
    back = design_from_dict(doc)
    assert back.plant.is_ideal
    assert "mavquad.design/1" in schema_note(back)


@pytest.mark.parametrize(("args", "needle"), [
    (["--lag-range", "abc"], "--lag-range 'abc' is not LO:HI"),
    (["--lag-s", "-1"], "actuator lag must be finite and >= 0"),
    (["--inertia-pct", "70"], "inertia uncertainty must be a fraction"),
    (["--delay-periods", "1", "--rate-hz", "0"], "needs a control rate"),
])
def test_design_options_refuse_bad_values_in_one_line(tmp_path: Path, args: list[str],
                                                      needle: str) -> None:
    out = subprocess.run([sys.executable, "-m", "mavquad.cli", "design", *args, "-o",
                          str(tmp_path / "d.json")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert needle in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "d.json").exists()
