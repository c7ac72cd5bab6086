"""The pole check's decision rule: PASS, FAIL or INCONCLUSIVE from poles and their errors.

Each identified pole ``p`` carries a standard error ``sigma`` (RMS modulus of its complex
error). Its confidence bound at ``z`` (default 3) is the disk of radius ``z sigma`` around
it: a Gaussian error of any shape leaves that disk with probability at most
``2 Phi(-z)`` (0.27 % at z = 3; all the variance along one direction is the worst case).

* a retained pole (matched to a designed one, error ``e`` = distance) is **inside** when
  ``e + z sigma <= radius``, **outside** when ``e - z sigma > radius``, else undecided;
* a residue is **left** of gamma when ``Re p + z sigma < gamma``, **right** when
  ``Re p - z sigma > gamma``, else undecided.

PASS when every retained pole is inside and every residue left; FAIL when at least one is
outside or right; INCONCLUSIVE otherwise, naming the undecided poles and how much smaller
their sigma would have to be. A log that failed its pre-checks never gets here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["Z_DEFAULT", "PoleDecision", "Verdict", "decide"]

#: Confidence multiplier of the bounds (per pole >= 99.7 % for any Gaussian error shape).
Z_DEFAULT = 3.0


@dataclass(frozen=True)
class PoleDecision:
    """One pole's evidence and what it shows."""

    kind: str  # "retained" or "residue"
    identified: complex
    sigma: float
    designed: complex | None
    error: float  # distance to the designed pole (retained) or Re p - gamma (residue)
    bound_lo: float
    bound_hi: float
    status: str  # "inside"/"outside"/"undecided" or "left"/"right"/"undecided"

    def to_json(self) -> dict[str, Any]:
        """Mapping for the ``--json`` document."""
        d: dict[str, Any] = {"kind": self.kind,
                             "identified": [self.identified.real, self.identified.imag],
                             "sigma": self.sigma, "error": self.error,
                             "bound": [self.bound_lo, self.bound_hi], "status": self.status}
        if self.designed is not None:
            d["designed"] = [self.designed.real, self.designed.imag]
        return d


@dataclass(frozen=True)
class Verdict:
    """The decision and why."""

    verdict: str
    poles: list[PoleDecision]
    reasons: list[str] = field(default_factory=list)
    z: float = Z_DEFAULT


def decide(designed: ArrayLike, identified: ArrayLike, sigma: ArrayLike, radius: float,
           gamma: float, z: float = Z_DEFAULT) -> Verdict:
    """Apply the rule of the module docstring.

    Parameters
    ----------
    designed : array_like of complex
        The retained (desired) poles, rad/s.
    identified : array_like of complex
        Every identified closed-loop pole, rad/s; each designed pole takes the nearest one
        not yet taken, the rest are residues.
    sigma : array_like of float
        Standard error of each identified pole, rad/s.
    radius : float
        Retention radius, rad/s.
    gamma : float
        Abscissa every residue must lie left of, rad/s.
    z : float
        Confidence multiplier.

    Returns
    -------
    Verdict

    Examples
    --------
    >>> decide([-2 + 2j], [-2.01 + 2j, -9.0], [0.005, 0.1], 0.1, -3.0).verdict
    'PASS'
    >>> decide([-2 + 2j], [-2.3 + 2j, -9.0], [0.005, 0.1], 0.1, -3.0).verdict
    'FAIL'
    >>> decide([-2 + 2j], [-2.1 + 2j, -9.0], [0.05, 0.1], 0.1, -3.0).verdict
    'INCONCLUSIVE'
    """
    d = np.asarray(designed, dtype=complex).ravel()
    p = np.asarray(identified, dtype=complex).ravel()
    s = np.asarray(sigma, dtype=float).ravel()
    taken = np.zeros(p.size, dtype=bool)
    out: list[PoleDecision] = []
    for pd in d:
        dist = np.where(taken, np.inf, np.abs(p - pd))
        j = int(np.argmin(dist))
        taken[j] = True
        e = float(dist[j])
        lo, hi = max(0.0, e - z * s[j]), e + z * s[j]
        status = "inside" if hi <= radius else "outside" if lo > radius else "undecided"
        out.append(PoleDecision("retained", complex(p[j]), float(s[j]), complex(pd), e, lo, hi,
                                status))
    for j in (int(i) for i in np.flatnonzero(~taken)):
        re = float(p[j].real)
        lo, hi = re - z * s[j], re + z * s[j]
        status = "left" if hi < gamma else "right" if lo > gamma else "undecided"
        out.append(PoleDecision("residue", complex(p[j]), float(s[j]), None, re - gamma, lo, hi,
                                status))
    bad = [o for o in out if o.status in ("outside", "right")]
    open_ = [o for o in out if o.status == "undecided"]
    reasons = []
    for o in bad:
        if o.kind == "retained":
            reasons.append(f"pole {_c(o.identified)} is {o.error:.3f} from {_c(o.designed)}: "
                           f"at least {o.bound_lo:.3f} > radius {radius:g} at {z:g} sigma")
        else:
            reasons.append(f"residue {_c(o.identified)} is right of gamma {gamma:g} even at "
                           f"{z:g} sigma (Re >= {o.bound_lo:.3f})")
    for o in open_:
        if o.kind == "retained":
            need = abs(radius - o.error) / z
            what = (f"error {o.error:.3f} +- {z:g} x {o.sigma:.4f} straddles radius {radius:g}")
        else:
            need = abs(o.identified.real - gamma) / z
            what = (f"Re {o.identified.real:.3f} +- {z:g} x {o.sigma:.4f} straddles gamma "
                    f"{gamma:g}")
        more = (o.sigma / need) ** 2 if need > 0 else np.inf
        reasons.append(f"pole {_c(o.identified)} undecided: {what}; deciding needs sigma < "
                       f"{need:.4f} (about {more:.3g}x the information: a longer flight, "
                       "excitation, more resets)")
    verdict = "FAIL" if bad else "INCONCLUSIVE" if open_ else "PASS"
    return Verdict(verdict, out, reasons, z)


def _c(v: complex | None) -> str:
    if v is None:
        return "?"
    return f"{v.real:.3f}{v.imag:+.3f}i"
