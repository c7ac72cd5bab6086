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
loss=0:0.05``. ``certified`` stands for the design's certified physical set (each inertia and
the arm within the design's +- fractions, the lag in its range, Omega_r within what the
certified |q| bound allows), and ``certified*F`` for that set with every half-range times F
(e.g. ``certified*2``, beyond the certificate); other items may follow it, e.g.
``certified,noise=0.5:2``. With Table I (``Jr / Ixx = 0.98``), ``omega_r=-0.6:0.6`` rad/s spans the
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

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign

from ..errors import VaryError

__all__ = ["VaryError", "Dimension", "parse_spec", "sample", "airframe_for", "NAMES",
           "DEFAULT_SPEC", "certified_spec"]

#: name -> (Airframe field or None, unit, whether only +-% makes sense)
NAMES: dict[str, tuple[str | None, str, bool]] = {
    "ixx": ("ixx_kg_m2", "kg m^2", True), "iyy": ("iyy_kg_m2", "kg m^2", True),
    "izz": ("izz_kg_m2", "kg m^2", True), "arm": ("arm_m", "m", True),
    "omega_r": ("omega_r_rad_s", "rad/s", False), "noise": (None, "x default", False),
    "lag": ("actuator_tau_s", "s", False), "loss": (None, "probability", False),
}
#: The default of ``sitl-bridge campaign --vary`` and :func:`sitl_bridge.run_campaign`: the
#: design's certified set, so a correct design's first campaign shows what is certified
#: (+-10 % inertia, the old default, lies ten times outside a default design's +-1 %).
DEFAULT_SPEC = "certified"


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


def certified_spec(design: LoadedDesign, factor: float = 1.0) -> str:
    """The SPEC of a design's certified physical set, every half-range times ``factor``.

    Parameters
    ----------
    design : LoadedDesign
        A design; its ``physical`` set, plant lag and q bounds are read.
    factor : float
        Scale of each half-range (1: the certified set; 2: twice as wide).

    Returns
    -------
    str
        E.g. ``"ixx=1%,iyy=1%,izz=1%,lag=0.018:0.022,omega_r=-0.606:0.606"``.
    """
    if not (math.isfinite(factor) and factor > 0):
        raise VaryError(f"--vary certified*{factor:g}: the factor must be positive")
    af, phys = design.airframe, design.physical
    items = []
    inertia = 100 * phys.inertia_rel * factor
    if inertia:
        items += [f"{n}={inertia:.6g}%" for n in ("ixx", "iyy", "izz")]
    if phys.arm_rel:
        items.append(f"arm={100 * phys.arm_rel * factor:.6g}%")
    lo, hi = phys.lag_range(design.plant) if not design.plant.is_ideal else (
        af.actuator_tau_s, af.actuator_tau_s)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * factor
    if half:
        items.append(f"lag={max(mid - half, 0.0):.6g}:{mid + half:.6g}")
    q_bound = max(abs(v) for pair in design.uncertainty.q_bounds for v in pair)
    if q_bound and af.jr_kg_m2 > 0:
        i_min = min(af.ixx_kg_m2, af.iyy_kg_m2) * (1 - phys.inertia_rel)
        om = q_bound * i_min / af.jr_kg_m2 * factor
        items.append(f"omega_r={-om:.6g}:{om:.6g}")
    if not items:
        raise VaryError("--vary certified: the design certifies no physical uncertainty "
                        "(a point); vary something by name instead")
    return ",".join(items)


def _expand_certified(spec: str, design: LoadedDesign | None) -> str:
    head, _, rest = spec.partition(",")
    word = head.strip()
    if not word.startswith("certified"):
        return spec
    if design is None:
        raise VaryError("--vary certified needs a design")
    factor = 1.0
    if word != "certified":
        if not word.startswith("certified*"):
            raise VaryError(f"--vary {word!r}: write certified or certified*F, e.g. "
                            "certified*2")
        try:
            factor = float(word[len("certified*"):])
        except ValueError:
            raise VaryError(f"--vary {word!r}: F in certified*F must be a number") from None
    base = certified_spec(design, factor)
    return base + ("," + rest if rest.strip() else "")


def parse_spec(spec: str, airframe: Airframe, design: LoadedDesign | None = None
               ) -> list[Dimension]:
    """The dimensions of ``spec`` (see the module docstring), in the order given.

    ``design`` is needed for ``certified`` (the design's certified physical set).

    Raises
    ------
    VaryError
        An unknown name, a malformed range, a repeated name, or a range outside what the
        quantity can be (negative inertia, loss above 1).
    """
    spec = _expand_certified(spec, design)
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
    from scipy.stats import qmc  # here: 0.5 s of imports a warm worker's streamer never needs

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
