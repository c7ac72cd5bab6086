"""What a campaign varies, and the seeded sample of it (pure: no I/O).

SPEC syntax (``--vary``): comma-separated ``NAME=RANGE`` items, where RANGE is either ``P%``
(uniform within +- P percent of the nominal value) or ``LO:HI`` (uniform within [LO, HI], in
the unit the name gives). Names:

============  =====================================================  ===========
name          what                                                   nominal
============  =====================================================  ===========
``ixx``       roll inertia, kg m^2 (``P%`` only)                     airframe's
``iyy``       pitch inertia, kg m^2 (``P%`` only)                    airframe's
``izz``       yaw inertia, kg m^2 (``P%`` only)                      airframe's
``arm``       arm length l, m (``P%`` only)                          airframe's
``omega_r``   residual rotor speed Omega_r, rad/s (the paper's q)    airframe's
``noise``     sensor noise, times the vehicle's default levels       1
``lag``       actuator time constant, s                              airframe's
``loss``      probability a datagram is lost, each way               0
============  =====================================================  ===========

Example: ``ixx=10%,iyy=10%,izz=10%,arm=5%,omega_r=-0.6:0.6,noise=0.5:2,lag=0.01:0.03,
loss=0:0.05``. With Table I (``Jr / Ixx = 0.98``), ``omega_r=-0.6:0.6`` rad/s spans the
paper's ``q`` bounds of (25), +-0.6 1/s; hundreds of rad/s couple roll and pitch far beyond
anything the design was made for. The sample is a scrambled Latin hypercube
(``scipy.stats.qmc``; Sobol with ``sampler="sobol"``), so the same SPEC, N and seed give the
same flights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.stats import qmc

from mavquad.airframe import Airframe

from .errors import BridgeError

__all__ = ["VaryError", "Dimension", "parse_spec", "sample", "airframe_for", "NAMES",
           "DEFAULT_SPEC"]

#: name -> (Airframe field or None, unit, whether only +-% makes sense)
NAMES: dict[str, tuple[str | None, str, bool]] = {
    "ixx": ("ixx_kg_m2", "kg m^2", True), "iyy": ("iyy_kg_m2", "kg m^2", True),
    "izz": ("izz_kg_m2", "kg m^2", True), "arm": ("arm_m", "m", True),
    "omega_r": ("omega_r_rad_s", "rad/s", False), "noise": (None, "x default", False),
    "lag": ("actuator_tau_s", "s", False), "loss": (None, "probability", False),
}
DEFAULT_SPEC = "ixx=10%,iyy=10%,izz=10%"


class VaryError(BridgeError, ValueError):
    """A SPEC that cannot be sampled; the message names the item and what to write."""


@dataclass(frozen=True)
class Dimension:
    """One varied quantity: uniform in [lo, hi] (absolute units)."""

    name: str
    lo: float
    hi: float
    text: str

    @property
    def unit(self) -> str:
        """Unit of lo and hi."""
        return NAMES[self.name][1]


def _nominal(name: str, airframe: Airframe) -> float:
    field = NAMES[name][0]
    if field is not None:
        return float(getattr(airframe, field))
    return 1.0 if name == "noise" else 0.0


def parse_spec(spec: str, airframe: Airframe) -> list[Dimension]:
    """The dimensions of ``spec`` (see the module docstring), in the order given.

    Raises
    ------
    VaryError
        An unknown name, a malformed range, a repeated name, or a range outside what the
        quantity can be (negative inertia, loss above 1).
    """
    dims: list[Dimension] = []
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        name, sep, rng = item.partition("=")
        name, rng = name.strip(), rng.strip()
        if not sep or name not in NAMES:
            raise VaryError(f"--vary {item!r}: use NAME=P% or NAME=LO:HI with NAME one of "
                            f"{', '.join(NAMES)}")
        if any(d.name == name for d in dims):
            raise VaryError(f"--vary: {name} is given twice")
        nominal = _nominal(name, airframe)
        try:
            if rng.endswith("%"):
                pct = float(rng[:-1])
                if not 0 <= pct < 100:
                    raise VaryError(f"--vary {item!r}: the percentage must be in [0, 100)")
                lo, hi = nominal * (1 - pct / 100), nominal * (1 + pct / 100)
                lo, hi = min(lo, hi), max(lo, hi)
            else:
                if NAMES[name][2]:
                    raise VaryError(f"--vary {item!r}: give {name} as a percentage, e.g. "
                                    f"{name}=10%")
                lo_t, sep2, hi_t = rng.partition(":")
                if not sep2:
                    raise VaryError(f"--vary {item!r}: give a range LO:HI or a percentage P%")
                lo, hi = float(lo_t), float(hi_t)
        except ValueError as exc:
            if isinstance(exc, VaryError):
                raise
            raise VaryError(f"--vary {item!r}: {rng!r} is not a number range") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise VaryError(f"--vary {item!r}: need finite LO <= HI")
        if name in ("noise", "lag") and lo < 0:
            raise VaryError(f"--vary {item!r}: {name} cannot be negative")
        if name == "loss" and not (0 <= lo and hi < 1):
            raise VaryError(f"--vary {item!r}: loss must be within [0, 1)")
        dims.append(Dimension(name, lo, hi, item))
    return dims


def sample(dims: list[Dimension], n: int, seed: int, sampler: str = "lhs"
           ) -> list[dict[str, float]]:
    """``n`` points of the box ``dims``, seeded: a scrambled Latin hypercube or Sobol.

    >>> from mavquad.airframe import Airframe
    >>> d = parse_spec("ixx=10%,loss=0:0.1", Airframe.paper())
    >>> pts = sample(d, 4, seed=1)
    >>> pts == sample(d, 4, seed=1), len(pts), sorted(pts[0])
    (True, 4, ['ixx', 'loss'])
    """
    if n <= 0:
        raise VaryError(f"--flights {n}: must be positive")
    if not dims:
        return [{} for _ in range(n)]
    if sampler == "lhs":
        unit = qmc.LatinHypercube(d=len(dims), seed=seed).random(n)
    elif sampler == "sobol":
        m = max(0, math.ceil(math.log2(n)))
        unit = qmc.Sobol(d=len(dims), scramble=True, seed=seed).random_base2(m)[:n]
    else:
        raise VaryError(f"--sampler {sampler!r}: use lhs or sobol")
    lo = np.array([d.lo for d in dims])
    hi = np.array([d.hi for d in dims])
    pts = qmc.scale(unit, lo, hi) if np.all(hi > lo) else lo + unit * (hi - lo)
    return [{d.name: float(v) for d, v in zip(dims, row, strict=True)} for row in pts]


def airframe_for(point: dict[str, float], airframe: Airframe) -> Airframe:
    """The airframe of one sampled flight (the fields the point varies replaced)."""
    changes: dict[str, Any] = {}
    for name, value in point.items():
        field = NAMES[name][0]
        if field is not None:
            changes[field] = value
    if not changes:
        return airframe
    return replace(airframe, name=f"{airframe.name} (campaign sample)", **changes)
