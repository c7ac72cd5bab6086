"""Pole retention, box judging and the certificate on the flown plant (:mod:`mavquad.plant`).

What changes against the paper's plant (:mod:`mavquad.retention`, :mod:`mavquad.certify`):

* **Retention is exact on the sampled plant.** Each axis's characteristic polynomial (in z,
  with lag, hold and delay) is affine in its two gains, so retaining a desired pole ``d`` is
  a linear condition ``p(exp(d T)) = 0``; a complex pair takes both gains of an axis, a real
  pole one, and residue poles chosen on the band fix the rest.
* **The uncertainty set is physical.** Besides the gain box and q, each inertia within
  +- a fraction, the arm length within +- a fraction, and the actuator lag in a range; the
  sets are covered by independent boxes on ``b_i = l / I_i`` and ``lambda_i = 1 / tau_eq``
  per axis (a superset of the physical set, so the certificate stays sufficient).
* **The certificate is on the continuous equivalent**
  (:func:`mavquad.plant.equivalent_coefficients`), whose coefficients are multiaffine in
  (k, b, lambda, q). Its polynomial factors as roll-pitch x yaw, and zero exclusion is
  checked per factor (a product has a root on the boundary only
  if a factor does), which keeps the vertex count at 2^9 and 2^4. The hold's error against the
  exact sampled loop is measured on the sampled check's members and covered by a margin: the
  certificate is run with the radius and the gamma line tightened by that margin.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .airframe import Airframe, BConvention
from .certify import CertificateResult, certify_coefficients
from .errors import DesignInputError
from .plant import FlownPlant, axis_polynomial_affine, closed_loop_poles, equivalent_coefficients
from .spread import box_vertices

__all__ = ["PhysicalSet", "axis_options", "member_poles", "certify_flown_box",
           "certified_statement", "ZOH_MARGIN_FLOOR"]

#: Smallest margin (rad/s) kept between the certificate's regions and the requirement for the
#: difference between the continuous equivalent and the exact sampled loop.
ZOH_MARGIN_FLOOR = 2e-3


@dataclass(frozen=True)
class PhysicalSet:
    """Physical uncertainty of the vehicle that flies, in physical units.

    Parameters
    ----------
    inertia_rel : float
        Each of Ixx, Iyy, Izz within +- this fraction of the airframe's value (independently).
    arm_rel : float
        Arm length within +- this fraction.
    lag_s : tuple of (lo, hi), optional
        Actuator lag range, s; default the plant's lag alone.
    """

    inertia_rel: float = 0.0
    arm_rel: float = 0.0
    lag_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("inertia_rel", "arm_rel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v < 0.5):
                raise DesignInputError(f"{name.replace('_rel', '')} uncertainty must be a "
                                       f"fraction in [0, 0.5), got {v}")
        if self.lag_s is not None:
            lo, hi = self.lag_s
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise DesignInputError(f"lag range must satisfy 0 < lo <= hi (s), got "
                                       f"({lo}, {hi})")

    def lag_range(self, plant: FlownPlant) -> tuple[float, float]:
        """Actuator lag range, s."""
        return self.lag_s if self.lag_s is not None else (plant.lag_s, plant.lag_s)

    def b_bounds(self, airframe: Airframe, convention: BConvention) -> NDArray[np.float64]:
        """Box on (b1, b2, b3) covering the inertia and arm ranges, shape (3, 2), 1/(kg m)."""
        # b scales with the true arm in both conventions: u is a differential thrust, or a
        # torque that the mixer turns into thrusts with the nominal arm
        b = airframe.b(convention)
        lo = b * (1 - self.arm_rel) / (1 + self.inertia_rel)
        hi = b * (1 + self.arm_rel) / (1 - self.inertia_rel)
        return np.column_stack([lo, hi])

    def lam_bounds(self, plant: FlownPlant) -> NDArray[np.float64]:
        """Box on lambda_i = 1 / tau_eq per axis, shape (3, 2), 1/s."""
        lo_s, hi_s = self.lag_range(plant)
        lam_lo, lam_hi = 1.0 / plant.equivalent_lag_s(hi_s), 1.0 / plant.equivalent_lag_s(lo_s)
        return np.tile([lam_lo, lam_hi], (3, 1))

    @property
    def is_point(self) -> bool:
        """No physical uncertainty beyond the plant's nominal values."""
        return self.inertia_rel == 0 and self.arm_rel == 0 and (
            self.lag_s is None or self.lag_s[0] == self.lag_s[1])

    def to_dict(self) -> dict[str, Any]:
        """Mapping for design documents (physical units)."""
        return {"inertia_rel": self.inertia_rel, "arm_rel": self.arm_rel,
                "lag_s": None if self.lag_s is None else list(self.lag_s)}


def _powers(v: complex, degree: int) -> NDArray[np.complex128]:
    return np.array([v ** p for p in range(degree, -1, -1)], dtype=complex)


def axis_options(b_axis: float, plant: FlownPlant, angle: float | None, rate: float | None,
                 retained: tuple[complex, ...], grid: NDArray[np.float64]
                 ) -> tuple[list[tuple[float, float, tuple[complex, ...]]], str]:
    """Gains (k_angle, k_rate) and residue poles for one axis that retain ``retained`` exactly.

    ``angle`` / ``rate`` are fixed gain values or None when free; residue poles fill the
    remaining degrees of freedom from ``grid`` (rad/s). Returns the options, or [] and why.
    """
    c0, m, var = axis_polynomial_affine(b_axis, plant)
    deg = c0.size - 1
    t = plant.period_s

    def to_var(s: complex) -> complex:
        return complex(np.exp(s * t)) if var == "z" else complex(s)

    rows: list[tuple[NDArray[np.float64], float]] = []

    def add(s: complex) -> None:
        pw = _powers(to_var(s), deg)
        a, r = pw @ m, -(pw @ c0)
        rows.append((a.real.copy(), float(r.real)))
        if abs(s.imag) > 0:
            rows.append((a.imag.copy(), float(r.imag)))

    for d in retained:
        if d.imag >= 0:
            add(d)
    fixed = [angle, rate]
    free = [j for j in range(2) if fixed[j] is None]

    def solve(extra: Sequence[complex]) -> tuple[float, float] | None:
        if not rows and not extra:  # both gains fixed, nothing to retain on this axis
            return float(angle), float(rate)  # type: ignore[arg-type]
        base = len(rows)
        for s in extra:
            add(s)
        a_mat = np.array([r[0] for r in rows])
        rhs = np.array([r[1] for r in rows])
        del rows[base:]
        for j in range(2):
            if fixed[j] is not None:
                rhs = rhs - a_mat[:, j] * float(fixed[j])  # type: ignore[arg-type]
        a_free = a_mat[:, free]
        if not free:
            return (float(angle), float(rate)) if np.allclose(  # type: ignore[arg-type]
                rhs, 0, atol=1e-9 * max(1.0, float(np.abs(c0).max()))) else None
        sol, *_ = np.linalg.lstsq(a_free, rhs, rcond=None)
        if not np.allclose(a_free @ sol, rhs, atol=1e-9 * max(1.0, float(np.abs(rhs).max()))):
            return None
        k = [angle, rate]
        for j, v in zip(free, sol, strict=True):
            k[j] = float(v)
        return float(k[0]), float(k[1])  # type: ignore[arg-type]

    n_eq = sum(2 if d.imag > 0 else (1 if d.imag == 0 else 0) for d in retained)
    need = len(free) - n_eq
    extras: list[tuple[complex, ...]]
    if need <= 0:
        extras = [()]
    elif need == 1:
        extras = [(complex(r),) for r in grid]
    else:
        extras = [(complex(a), complex(b)) for a, b in itertools.combinations(grid, 2)]
    out = []
    for ex in extras:
        k = solve(ex)
        if k is None:
            continue
        roots = np.roots(c0 + m @ np.array(k))
        s_roots = (np.log(roots.astype(complex)) / t) if var == "z" else roots.astype(complex)
        taken = np.zeros(s_roots.size, dtype=bool)
        for d in retained:
            j = int(np.argmin(np.where(taken, np.inf, np.abs(s_roots - d))))
            taken[j] = True
        out.append((k[0], k[1], tuple(complex(z) for z in s_roots[~taken])))
    if not out:
        names = ", ".join(f"{d.real:g}{d.imag:+g}i" for d in retained) or "no pole"
        return [], f"fixed gains cannot retain {names} on the flown plant"
    return out, ""


def _axis_gains(gains_batch: NDArray[np.float64], structure_layout: Sequence[Sequence[str | None]],
                names: Sequence[str]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    idx = {n: i for i, n in enumerate(names)}
    n = gains_batch.shape[0]
    ka = np.zeros((n, 3))
    kr = np.zeros((n, 3))
    for i, row in enumerate(structure_layout):
        a_name, r_name = row[2 * i], row[2 * i + 1]
        if a_name is not None:
            ka[:, i] = gains_batch[:, idx[a_name]]
        if r_name is not None:
            kr[:, i] = gains_batch[:, idx[r_name]]
    return ka, kr


def _companion_roots(coeffs: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Roots of monic polynomials, one per row, by batched companion eigenvalues."""
    n, w = coeffs.shape
    deg = w - 1
    comp = np.zeros((n, deg, deg))
    comp[:, 0, :] = -coeffs[:, 1:]
    if deg > 1:
        comp[:, np.arange(1, deg), np.arange(deg - 1)] = 1.0
    return np.linalg.eigvals(comp).astype(complex)


def member_poles(layout: Sequence[Sequence[str | None]], names: Sequence[str],
                 gains: NDArray[np.float64], q: NDArray[np.float64], b: NDArray[np.float64],
                 lam: NDArray[np.float64] | None, model: str, *, plant: FlownPlant | None = None,
                 lag_s: NDArray[np.float64] | None = None, exact: bool = False
                 ) -> NDArray[np.complex128]:
    """Closed-loop poles of members (gains, q, b, lambda or lag), rad/s, batched.

    ``exact=False`` uses the continuous equivalent factored as roll-pitch x yaw (fast, the
    search's judge); ``exact=True`` the sampled loop of ``plant`` with lags ``lag_s`` (n, 3).
    """
    ka, kr = _axis_gains(gains, layout, names)
    if exact:
        if plant is None or lag_s is None:
            raise DesignInputError("exact poles need the plant and the lags")
        k = np.zeros((gains.shape[0], 3, 6))
        for i in range(3):
            k[:, i, 2 * i] = ka[:, i]
            k[:, i, 2 * i + 1] = kr[:, i]
        return closed_loop_poles(k, b, plant, lag_s=lag_s, q=q, model=model)  # type: ignore[arg-type]
    if lam is None:
        raise DesignInputError("the continuous equivalent needs lambda")
    one = np.ones(gains.shape[0])
    yaw = np.column_stack([one, lam[:, 2], lam[:, 2] * b[:, 2] * kr[:, 2],
                           lam[:, 2] * b[:, 2] * ka[:, 2]])
    rp_coeffs = _roll_pitch_coefficients(ka, kr, b, lam, q, model)
    return np.concatenate([_companion_roots(rp_coeffs), _companion_roots(yaw)], axis=1)


def _roll_pitch_coefficients(ka: NDArray[np.float64], kr: NDArray[np.float64],
                             b: NDArray[np.float64], lam: NDArray[np.float64],
                             q: NDArray[np.float64], model: str) -> NDArray[np.float64]:
    """Monic degree-6 polynomial of the roll-pitch block of the continuous equivalent."""
    full = equivalent_coefficients(np.column_stack([ka[:, :2], np.zeros(ka.shape[0])]),
                                   np.column_stack([kr[:, :2], np.zeros(ka.shape[0])]),
                                   np.column_stack([b[:, :2], np.ones(ka.shape[0])]),
                                   np.column_stack([lam[:, :2], np.zeros(ka.shape[0])]),
                                   q, model)  # type: ignore[arg-type]
    # the yaw factor of that call is s^3 (all its coefficients zero): drop it
    return full[:, :-3]


def certified_statement(radius: float, gamma: float, physical: PhysicalSet, plant: FlownPlant,
                        q_bound: float, airframe: Airframe) -> str:
    """One line: what the certificate covers, in physical units."""
    lo, hi = physical.lag_range(plant)
    jr = airframe.jr_kg_m2
    i_min = min(airframe.ixx_kg_m2, airframe.iyy_kg_m2) * (1 - physical.inertia_rel)
    omega = q_bound * i_min / jr if jr > 0 else math.inf
    lag = f"{lo * 1e3:g} ms" if lo == hi else f"[{lo * 1e3:g}, {hi * 1e3:g}] ms"
    ctl = (f"{plant.rate_hz:g} Hz zero-order hold"
           + (f" + {plant.delay_periods} period delay" if plant.delay_periods else "")
           if plant.rate_hz else "continuous control")
    return (f"retained poles within {radius:g} and residues left of {gamma:g} rad/s for every "
            f"gain in the box and every vehicle with inertia within +-{physical.inertia_rel:.1%}, "
            f"arm within +-{physical.arm_rel:.1%}, actuator lag in {lag}, |q| <= {q_bound:g} 1/s "
            f"(|Omega_r| <= {omega:.3g} rad/s), {ctl}")


def _vertex_rows(lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.float64]:
    return box_vertices(lo, hi)


def certify_flown_box(layout: Sequence[Sequence[str | None]], names: Sequence[str],
                      box: Mapping[str, tuple[float, float]], nominal: Mapping[str, float],
                      b_bounds: NDArray[np.float64], lam_bounds: NDArray[np.float64],
                      q_bounds: NDArray[np.float64], model: str, desired: Sequence[complex],
                      radius: float, gamma: float, b_nominal: NDArray[np.float64],
                      lam_nominal: NDArray[np.float64]) -> CertificateResult:
    """Certify the continuous equivalent over gains x b x lambda x q, factor by factor.

    The root counts (one root in each retention disk, the rest left of gamma) are checked on
    the nominal member's whole polynomial; zero exclusion on the boundary runs on the
    roll-pitch factor (vertices of k1..k4, b1, b2, lambda1, lambda2 and the product q1 q2)
    and on the yaw factor (k5, k6, b3, lambda3) separately.
    """
    des = np.asarray(desired, dtype=complex)
    g_lo = np.array([box[n][0] for n in names])
    g_hi = np.array([box[n][1] for n in names])
    ka_lo, kr_lo = _axis_gains(g_lo[None], layout, names)
    ka_hi, kr_hi = _axis_gains(g_hi[None], layout, names)
    # roll-pitch factor: parameters (ka1, kr1, ka2, kr2, b1, b2, lam1, lam2, q1 q2)
    qprod = np.array([q_bounds[0, 0] * q_bounds[1, 0], q_bounds[0, 0] * q_bounds[1, 1],
                      q_bounds[0, 1] * q_bounds[1, 0], q_bounds[0, 1] * q_bounds[1, 1]])
    if model != "gyro":
        qprod = np.zeros(1)
    lo = np.array([ka_lo[0, 0], kr_lo[0, 0], ka_lo[0, 1], kr_lo[0, 1], b_bounds[0, 0],
                   b_bounds[1, 0], lam_bounds[0, 0], lam_bounds[1, 0], qprod.min()])
    hi = np.array([ka_hi[0, 0], kr_hi[0, 0], ka_hi[0, 1], kr_hi[0, 1], b_bounds[0, 1],
                   b_bounds[1, 1], lam_bounds[0, 1], lam_bounds[1, 1], qprod.max()])
    v = _vertex_rows(lo, hi)
    zeros = np.zeros(v.shape[0])
    rp = _roll_pitch_coefficients(np.column_stack([v[:, 0], v[:, 2], zeros]),
                                  np.column_stack([v[:, 1], v[:, 3], zeros]),
                                  np.column_stack([v[:, 4], v[:, 5], zeros + 1]),
                                  np.column_stack([v[:, 6], v[:, 7], zeros]),
                                  np.column_stack([v[:, 8], np.ones(v.shape[0])]), "gyro")
    ylo = np.array([ka_lo[0, 2], kr_lo[0, 2], b_bounds[2, 0], lam_bounds[2, 0]])
    yhi = np.array([ka_hi[0, 2], kr_hi[0, 2], b_bounds[2, 1], lam_bounds[2, 1]])
    w = _vertex_rows(ylo, yhi)
    yaw = np.column_stack([np.ones(w.shape[0]), w[:, 3], w[:, 3] * w[:, 2] * w[:, 1],
                           w[:, 3] * w[:, 2] * w[:, 0]])
    g_nom = np.array([nominal[n] for n in names])[None]
    qn = np.mean(q_bounds, axis=1)[None]
    nom = np.concatenate([
        _roll_pitch_coefficients(*_axis_gains(g_nom, layout, names), b_nominal[None],
                                 lam_nominal[None], qn, model),
    ], axis=1)
    ka_n, kr_n = _axis_gains(g_nom, layout, names)
    yaw_nom = np.array([1.0, lam_nominal[2], lam_nominal[2] * b_nominal[2] * kr_n[0, 2],
                        lam_nominal[2] * b_nominal[2] * ka_n[0, 2]])
    full_nom = np.polymul(nom[0], yaw_nom)
    results = []
    for verts, count in ((rp, True), (yaw, False)):
        res = certify_coefficients(verts, full_nom if count else None, des, radius, gamma)
        if not res.passed:
            return res
        results.append(res)
    return CertificateResult(True, "", sum(r.segments for r in results),
                             min(r.min_margin for r in results),
                             max(r.root_bound for r in results),
                             sum(r.vertices for r in results))
