"""The fits and pole checks agree across OpenBLAS kernels (#26).

CI runs on whichever machine it gets, and OpenBLAS picks its kernel by processor (or by
``OPENBLAS_CORETYPE``), so the last bits of every matrix product differ from one machine to
the next. What the project returns must not: ``tests/kernel_probe.py`` computes the axis fits
and the reference logs' pole checks under each of the five kernel settings of ``make
test-kernels``, and every value agrees with the first kernel's to a tenth of its own sigma,
every sigma to a tenth of itself, every verdict exactly. A fit started outside its lag's
search range lands where the one started inside does, on every kernel.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

PROBE = Path(__file__).resolve().parent / "kernel_probe.py"
#: the settings of `make test-kernels` ("" = unset: the processor's own choice)
KERNELS = ("", "Haswell", "Zen", "Sandybridge", "Prescott")
#: a tenth of sigma: the issue's bound on what a kernel may change
TENTH = 0.1


def _probe(kernel: str) -> dict[str, Any]:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE",)}
    if kernel:
        env["OPENBLAS_CORETYPE"] = kernel
    out = subprocess.run([sys.executable, str(PROBE)], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    return dict(json.loads(out.stdout))


@pytest.fixture(scope="module")
def probes() -> dict[str, dict[str, Any]]:
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(KERNELS, pool.map(_probe, KERNELS), strict=True))


def _agree(ref: dict[str, Any], got: dict[str, Any], where: str) -> None:
    assert got["names"] == ref["names"], where
    assert got.get("verdict") == ref.get("verdict"), where
    for name, v0, s0, v, s in zip(ref["names"], ref["values"], ref["sigmas"], got["values"],
                                  got["sigmas"], strict=True):
        assert s0 > 0, f"{where} {name}: no sigma to compare with"
        assert abs(v - v0) <= TENTH * s0, f"{where} {name}: {v} vs {v0} (sigma {s0})"
        assert abs(s - s0) <= TENTH * s0, f"{where} {name}: sigma {s} vs {s0}"


def test_the_kernels_are_really_different(probes: dict[str, dict[str, Any]]) -> None:
    """Otherwise the comparison below proves nothing: OpenBLAS answers the variable."""
    kernels = {p["kernel"] for p in probes.values()}
    if not all(k.startswith("openblas:") for k in kernels):
        pytest.skip(f"numpy's BLAS is not OpenBLAS here ({kernels}): the kernels cannot be set")
    assert len(kernels) >= 3, kernels


def test_fits_and_pole_checks_agree_across_kernels(probes: dict[str, dict[str, Any]]) -> None:
    ref = probes[KERNELS[0]]
    assert len(ref["cases"]) == 8
    for kernel in KERNELS[1:]:
        got = probes[kernel]
        assert set(got["cases"]) == set(ref["cases"])
        for case, r in ref["cases"].items():
            _agree(r, got["cases"][case], f"{case} under {kernel} ({got['kernel']})")


def test_a_start_outside_the_lag_range_finds_the_inside_optimum_on_every_kernel(
        probes: dict[str, dict[str, Any]]) -> None:
    for kernel, p in probes.items():
        for loop in ("state_feedback", "soft_loop"):
            inside, outside = p["cases"][f"{loop}_inside"], p["cases"][f"{loop}_outside"]
            _agree(inside, outside, f"{loop} under {kernel or 'unset'} ({p['kernel']})")


def test_the_reference_logs_give_their_verdicts(probes: dict[str, dict[str, Any]]) -> None:
    """The verdicts compared above are the ones the logs are shipped for (ArduPilot's FAIL:
    its rate integral's slow pole, right of gamma; tests/test_realstack_reference.py)."""
    cases = probes[KERNELS[0]]["cases"]
    assert {k: v["verdict"] for k, v in cases.items() if k.startswith("check_")} == {
        "check_flight_correct.mcap": "PASS", "check_px4-sih-design.ulg": "PASS",
        "check_ardupilot-json-design.bin": "FAIL"}
