"""What the project computes, printed as JSON, for one BLAS kernel (``tests/test_kernels.py``).

Run as ``python tests/kernel_probe.py`` under an ``OPENBLAS_CORETYPE`` of the caller's: it
prints one JSON object with the kernel OpenBLAS actually chose and, per case, the values and
the sigmas (1-sigma standard errors, same units) that the case's fit or check returned. A
design has no sigma: its gains and box are printed with sigma null, compared to rounding.

Cases: the axis fit on noisy flights of known truth (state feedback from inside and from
outside the lag's search range, known input with coloured noise), and the pole check of the
shipped reference logs (our MCAP flight, the real PX4 ULog and ArduPilot DataFlash logs).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


def _kernel() -> str:
    from threadpoolctl import threadpool_info

    blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    return ",".join(f"{i['internal_api']}:{i.get('architecture')}" for i in blas) or "none"


def _fit(f: Any) -> dict[str, Any]:
    return {"names": list(f.names), "values": [float(v) for v in f.values],
            "sigmas": [f.std(n) for n in f.names]}


def _axis_fits() -> dict[str, Any]:
    from test_mutants_axisfit import _closed_loop, _flight

    from mavquad.axisfit import fit_axis

    out: dict[str, Any] = {}
    # a stiff state-feedback loop with white noise (the covariance test's flight)
    truth = np.array([0.015, 2000.0, 90.0, 0.02, 0.3, 0.2, 0.0])
    y = _closed_loop(truth, 500) + np.random.default_rng(3).standard_normal((500, 2)) * [
        1e-4, 2e-3]
    for label, tau0 in (("inside", 0.02), ("outside", 1.0)):
        out[f"state_feedback_{label}"] = _fit(
            fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(1800.0, 99.0), tau0_s=tau0))
    # a soft loop (8 1/s^2, 4 1/s, 20 ms) whose start outside the range found another valley
    truth = np.array([0.02, 8.0, 4.0, 0.0, 0.3, 0.2, 0.0])
    y = _closed_loop(truth, 600) + np.random.default_rng(4).standard_normal((600, 2)) * [
        1e-4, 2e-3]
    for label, tau0 in (("inside", 0.02), ("outside", 1.0)):
        out[f"soft_loop_{label}"] = _fit(
            fit_axis(y[:, 0], y[:, 1], 0.004, gains0=(7.5, 3.8), tau0_s=tau0))
    # known input, AR(1) angle noise (the coloured covariance test's flight)
    rng = np.random.default_rng(41)
    n = 400
    u = np.repeat(rng.choice([-1.0, 1.0], n // 4), 4) * 1e-4
    clean = _flight(0.02, 3000.0, u, d=0.05, x0=(0.05, 0.1, 0.0))
    ar = np.zeros(n)
    e = rng.standard_normal(n) * 1e-4
    for k in range(1, n):
        ar[k] = 0.8 * ar[k - 1] + e[k]
    y = clean + np.column_stack([ar, 0.03 * rng.standard_normal(n)])
    out["known_input"] = _fit(fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u))
    return out


def _log_checks() -> dict[str, Any]:
    from sitl_bridge import check_log

    out: dict[str, Any] = {}
    for name in ("flight_correct.mcap", "px4-sih-design.ulg", "ardupilot-json-design.bin"):
        c = check_log(REPO / "logs" / name, design=None if name.endswith(".mcap")
                      else REPO / "logs" / "design-px4.json")
        values, sigmas, names = [], [], []
        for i, p in enumerate(c.poles):
            if p.identified is None or not np.isfinite(p.sigma_rad_s):
                continue
            z = complex(p.identified)
            names += [f"pole{i}.re", f"pole{i}.im"]
            values += [z.real, z.imag]
            sigmas += [float(p.sigma_rad_s)] * 2
        out[f"check_{name}"] = {"names": names, "values": values, "sigmas": sigmas,
                                "verdict": c.verdict}
    return out


def main() -> None:
    result = {"kernel": _kernel(), "cases": {**_axis_fits(), **_log_checks()}}
    json.dump(result, sys.stdout)


if __name__ == "__main__":
    main()
