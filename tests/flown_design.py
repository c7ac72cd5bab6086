"""A design document whose K places its poles exactly on the flown plant (test helper).

Until the design core designs for the flown plant (#12 part 1), the default design's yaw
pair flies 0.135 rad/s from -2 +- 2i: an honest pole check FAILs it. The pole-check tests
need a flight that truly keeps the promise, so this helper re-solves each axis's two gains
on the exact sampled polynomial (:func:`mavquad.plant.axis_polynomial_affine`, affine in the
gains) for the design's own poles of that axis, and keeps the rest of the document.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from mavquad.airframe import airframe_from_mapping
from mavquad.plant import FlownPlant, axis_polynomial_affine


def _axis_gains(b_axis: float, poles: list[complex], plant: FlownPlant) -> tuple[float, float]:
    c0, m, _ = axis_polynomial_affine(b_axis, plant)
    rows, rhs = [], []
    zs = [np.exp(p * plant.period_s) for p in poles]
    for z in zs[:1] if abs(zs[0].imag) > 0 else zs:
        powers = z ** np.arange(c0.size - 1, -1, -1)
        lhs = powers @ m
        val = -(powers @ c0)
        if abs(z.imag) > 0:
            rows += [lhs.real, lhs.imag]
            rhs += [val.real, val.imag]
        else:
            rows.append(lhs.real)
            rhs.append(val.real)
    sol = np.linalg.solve(np.array(rows), np.array(rhs))
    return float(sol[0]), float(sol[1])


def flown_design_doc(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with K re-solved so each axis's ideal-plant poles hold on the flown plant."""
    out = copy.deepcopy(doc)
    af = airframe_from_mapping(doc["airframe"])
    b = np.asarray(doc.get("b", af.b()), dtype=float)
    k = np.asarray(doc["K"], dtype=float)
    plant = FlownPlant(af.actuator_tau_s, 250.0, 0)
    for i in range(3):
        ka, kr = k[i, 2 * i], k[i, 2 * i + 1]
        poles = list(np.roots([1.0, b[i] * kr, b[i] * ka]))  # the axis's ideal-plant poles
        k[i, 2 * i], k[i, 2 * i + 1] = _axis_gains(float(b[i]), poles, plant)
    out["K"] = k.tolist()
    layout = doc.get("structure")
    for r, row in enumerate(layout):
        for c, name in enumerate(row):
            if isinstance(name, str) and name in out["gains"]:
                out["gains"][name] = float(k[r, c])
                lo, hi = sorted((0.99 * k[r, c], 1.01 * k[r, c]))
                out["box"][name] = [lo, hi]
    return out
