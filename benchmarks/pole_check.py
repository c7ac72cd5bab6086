"""Bias and honesty of the pole check's identification, on flights with known truth.

In-process flights of the vehicle's own physics (``tests/sim_flight.py``: RK4 at 1 kHz,
20 ms lag, 250 Hz hold, the vehicle's sensor noise), the design's K, three kinds of 10 s
recorded flight: offboard without excitation, offboard with the 0.5 % PRBS, onboard with
four transients. Truth: the design's K on the flown-plant model. Per retained pole: mean
error (bias), spread, mean sigma and the RMS of error / sigma (1 = sigma honest).

    .venv/bin/python benchmarks/pole_check.py [flights per kind, default 10]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from sim_flight import prbs_nm, simulate  # noqa: E402

from mavquad.design import design_from_dict  # noqa: E402
from mavquad.flownid import identify_flown, regress_gains  # noqa: E402
from sitl_bridge.check.poles import predicted_poles  # noqa: E402
from sitl_bridge.fly import RESETS_DEFAULT  # noqa: E402

INIT = (0.3, -0.2, 0.1)


def one(d, kind: str, seed: int):  # type: ignore[no-untyped-def]
    af = d.airframe
    inertia = (af.ixx_kg_m2, af.iyy_kg_m2, af.izz_kg_m2)
    if kind.startswith("offboard"):
        exc = prbs_nm(af, 2501, 0.005, seed) if kind == "offboard+prbs" else None
        y, u = simulate(d.k, af, "offboard", seed, 10.0, INIT, excitation_nm=exc)
        kap, _ = regress_gains(y, u - (0 if exc is None else exc / af.arm_m))
        return identify_flown(y, 0.004, mode="known_input", command=u, k_applied=kap,
                              inertia_kg_m2=inertia)
    parts = [simulate(d.k, af, "onboard", 100 * seed + j, 2.5, ic)[0]
             for j, ic in enumerate([INIT, *RESETS_DEFAULT])]
    b = af.b()
    g0 = np.array([[b[i] * d.k[i, 2 * i], b[i] * d.k[i, 2 * i + 1]] for i in range(3)])
    return identify_flown(np.vstack(parts), 0.004, mode="state_feedback", gains0=g0,
                          inertia_kg_m2=inertia,
                          segment_starts=np.cumsum([len(p) for p in parts[:-1]]))


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "design.json"
        subprocess.run([sys.executable, "-m", "mavquad.cli", "design", "-o", str(path)],
                       check=True, capture_output=True)
        d = design_from_dict(json.loads(path.read_text()))
    truth = predicted_poles(d)
    print(f"{n} flights per kind; truth = the design's K on the flown plant")
    print(f"{'kind':<14}{'pole':>16}{'bias':>9}{'spread':>9}{'sigma':>9}{'rms z':>7}")
    for kind in ("offboard", "offboard+prbs", "onboard+resets"):
        errs, sigs = [], []
        for seed in range(n):
            ident = one(d, kind, seed)
            idx = [int(np.argmin(np.abs(ident.poles - p))) for p in d.desired]
            t = np.array([truth[int(np.argmin(np.abs(truth - p)))] for p in d.desired])
            errs.append(ident.poles[idx] - t)
            sigs.append(ident.sigma[idx])
        e, s = np.array(errs), np.array(sigs)
        for j, p in enumerate(d.desired):
            if p.imag < 0:
                continue
            bias = abs(e[:, j].mean())
            spread = np.sqrt(np.mean(np.abs(e[:, j] - e[:, j].mean()) ** 2))
            z = np.sqrt(np.mean(np.abs(e[:, j]) ** 2 / s[:, j] ** 2))
            print(f"{kind:<14}{p.real:>9.3f}{p.imag:+6.3f}i{bias:>9.4f}{spread:>9.4f}"
                  f"{s[:, j].mean():>9.4f}{z:>7.2f}", flush=True)


if __name__ == "__main__":
    main()
