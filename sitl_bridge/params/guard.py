"""What the upload checks before it sends anything: values inside the stack's documented
ranges, and gains that fly a certified design (inside its certified box, stabilising).

The real stacks check neither (PARAM_SET enforces no range on PX4 v1.17.0 nor on ArduPilot
4.7.0-dev), so these checks are the guard.
"""

from __future__ import annotations

import numpy as np

from mavquad.design import LoadedDesign
from mavquad.model import input_matrix, nominal_a

from ..link.flavors import Flavor
from .definitions import SIM_PREFIX, definitions
from .gains import params_to_k

__all__ = ["check_against_design", "failed_certificate", "range_problems"]


def failed_certificate(design: LoadedDesign) -> str | None:
    """Why the design's certificate failed (``mavquad design`` writes such a document, with
    exit 1, and its box is certified for nothing), or None when it passed or the document
    records none."""
    cert = design.doc.get("certificate")
    if isinstance(cert, dict) and cert.get("passed") is False:
        return str(cert.get("reason") or "no reason recorded")
    return None


def range_problems(values: dict[str, float], flavor: Flavor) -> list[str]:
    """Each value outside the flight stack's documented range (names we know ranges of).

    The real stacks accept such values (PARAM_SET enforces no range on PX4 v1.17.0 nor on
    ArduPilot 4.7.0-dev), so the upload is the guard.

    >>> range_problems({"MC_ROLLRATE_P": 0.9, "MC_ROLL_P": 6.0, "SIH_MASS": 0.5}, "px4")
    ["MC_ROLLRATE_P = 0.9 is outside px4's documented range [0.01, 0.5]"]
    """
    defs = {d.name: d for d in definitions(flavor) if not d.name.startswith(SIM_PREFIX)}
    out = []
    for name, value in values.items():
        d = defs.get(name)
        if d is not None and d.check(value):
            lo = "-inf" if d.lo is None else f"{d.lo:g}"
            hi = "inf" if d.hi is None else f"{d.hi:g}"
            out.append(f"{name} = {value:.7g} is outside {flavor}'s documented range "
                       f"[{lo}, {hi}]")
    return out


def check_against_design(params: dict[str, float], design: LoadedDesign, flavor: Flavor
                         ) -> list[str]:
    """Why a parameter set does not fly the design (empty when it does).

    The design's certificate must have passed (a design document records a failed one: its
    box is then certified for nothing); the set is mapped back to K; each gain must lie in
    the design's box (to float32 rounding), and K must stabilise the nominal model (7)-(8).
    """
    k = params_to_k(params, design.airframe, flavor)
    problems = []
    why = failed_certificate(design)
    if why is not None:
        problems.append(f"the design's certificate FAILED ({why}): no gains of it are "
                        "guaranteed to keep its promise")
    box = "the certified box" if why is None else "the design's box (not certified)"
    for name in design.structure.names:
        g = float(k[design.structure.position(name)])
        lo, hi = design.box[name]
        tol = 1e-6 * max(abs(lo), abs(hi))
        if not lo - tol <= g <= hi + tol:
            problems.append(f"{name} = {g:.6g} is outside {box} [{lo:.6g}, {hi:.6g}]")
    acl = nominal_a() - input_matrix(design.airframe.b()) @ k
    worst = float(np.max(np.linalg.eigvals(acl).real))
    if worst >= 0:
        problems.append(f"K does not stabilise the nominal model (a pole at real part {worst:.4g})")
    return problems
