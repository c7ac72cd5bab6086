"""Audit of the paper's numerical claims: each recomputed, with holds / does not hold.

Every claim is checked as printed, with the documented reading of the model (b = l / I).
Where the paper is wrong or inconsistent the detail says so plainly; no check is bent to
make a claim hold.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import NDArray

from .airframe import Airframe
from .charpoly import GainStructure, S, closed_loop_polynomial
from .errors import InfeasibleDesign
from .kharitonov import box_search, kharitonov_test
from .model import UncertaintySet, input_matrix
from .retention import DEFAULT_DESIRED, DesignSpec, plan_axes, retention_margins
from .spread import box_grid, pole_spread

__all__ = ["Claim", "PAPER", "run_audit", "CLAIM_IDS"]

#: Numbers printed in the paper, by equation.
PAPER: dict[str, Any] = {
    "K_eq23": [[0.005, 0.003, 0, 0, 0, 0], [0, 0, 0.003, 0.0014, 0, 0], [0, 0, 0, 0, 0.009, 0.002]],
    "box_eq16": (0.0012, 0.0013),
    "box_eq22": {"k3": (0.0028, 0.0032), "k4": (0.00136, 0.0014), "k5": (0.008, 0.0095),
                 "k6": (0.0019, 0.0021)},
    "fixed_eq20": {"k1": 0.005, "k2": 0.003},
    "zeta_eq20": 0.707,
    "omega_n_eq20": 2.838,
    "p_eq20": 3.0,
    "a0_factor_eq21": 6.7e6,
    "gamma": -3.0,
    "q_bound_eq25": 0.6,
    "q_step": 0.01,
    "radius_fig6": 0.1,
}


@dataclass(frozen=True)
class Claim:
    """One audited claim."""

    id: str
    where: str
    claim: str
    computed: Any
    holds: bool
    detail: str

    def to_dict(self) -> dict[str, Any]:
        """Mapping for ``audit.json``."""
        return asdict(self)


def _poles_list(p: NDArray[np.complex128]) -> list[list[float]]:
    return [[round(float(z.real), 6), round(float(z.imag), 6)] for z in p]


def _k23_gains() -> NDArray[np.float64]:
    return GainStructure.paper().gains_of(PAPER["K_eq23"])


def _claim_charpoly() -> Claim:
    b1, b2, b3 = sp.symbols("b1:4", real=True)
    k1, k2, k3, k4, k5, k6 = sp.symbols("k1:7", real=True)
    printed = (S**6 + S**5 * (b1 * k2 + b2 * k4 + b3 * k6)
               + S**4 * (b1 * k1 + b2 * k3 + b1 * b2 * k2 * k4 + b3 * k5 + b1 * b3 * k2 * k6
                         + b2 * b3 * k4 * k6)
               + S**3 * (b1 * b2 * k2 * k3 + b1 * b2 * k1 * k4 + b1 * b3 * k2 * k5
                         + b2 * b3 * k4 * k5 + b1 * b3 * k1 * k6 + b2 * b3 * k3 * k6
                         + b1 * b2 * b3 * k2 * k4 * k6)
               + S**2 * (b1 * b2 * k1 * k3 + b1 * b3 * k1 * k5 + b2 * b3 * k3 * k5
                         + b1 * b2 * b3 * k2 * k4 * k5 + b1 * b2 * b3 * k2 * k3 * k6
                         + b1 * b2 * b3 * k1 * k4 * k6)
               + S * (b1 * b2 * b3 * k2 * k3 * k5 + b1 * b2 * b3 * k1 * k4 * k5
                      + b1 * b2 * b3 * k1 * k3 * k6)
               + b1 * b2 * b3 * k1 * k3 * k5)
    ours = closed_loop_polynomial().expr()
    diff = sp.expand(ours - printed)
    return Claim("charpoly_eq12", "eq. (12)", "det(sI - A + BK) for the K of (9) is (12)",
                 {"difference": str(diff)}, diff == 0,
                 "symbolic det(sI - A + BK) expanded and compared with (12) as printed, term "
                 "by term")


def _claim_kharitonov(b: NDArray[np.float64]) -> Claim:
    lo, hi = PAPER["box_eq16"]
    poly = closed_loop_polynomial(b=b)
    res = kharitonov_test(poly, [lo] * 6, [hi] * 6)
    grow = box_search(poly, [0.5 * (lo + hi)] * 6)
    return Claim(
        "kharitonov_box_eq16", "eq. (16), Fig. 3",
        "the overbounding polynomial is stable for every k_i in [0.0012, 0.0013]",
        {"hurwitz": res.hurwitz, "largest_relative_half_width_around_0.00125": grow.half_width},
        res.stable,
        "(16) prints '0.0012 > k > 0.0013', an empty set; read as 0.0012 < k < 0.0013. All four "
        f"Kharitonov polynomials are Hurwitz: {res.stable}. The test passes up to "
        f"+-{grow.half_width:.1%} around 0.00125, so the printed box is "
        + ("conservative, as the paper says" if res.stable
           else "not certified for this airframe (the paper says it is conservative)")
        + "; note that any positive gains stabilise each decoupled axis.")


def _claim_nominal(b: NDArray[np.float64]) -> tuple[Claim, NDArray[np.complex128]]:
    st = GainStructure.paper()
    poles = pole_spread(st, input_matrix(b), [_k23_gains()])[0]
    stable = bool(np.all(poles.real < 0))
    return Claim(
        "nominal_poles_eq23", "eq. (23), Fig. 5",
        "K (23) gives a stable, satisfactory initial-condition response",
        _poles_list(poles), stable,
        "closed-loop poles of K (23) with b = l / I: "
        + ", ".join(f"{z.real:.4f}{z.imag:+.4f}i" for z in poles)
        + f"; all in the left half plane: {stable}"), poles


def _match(poles: NDArray[np.complex128]
           ) -> tuple[list[float], NDArray[np.complex128], NDArray[np.complex128]]:
    taken = np.zeros(poles.size, dtype=bool)
    dists, chosen = [], []
    for d in DEFAULT_DESIRED:
        dist = np.where(taken, np.inf, np.abs(poles - d))
        j = int(np.argmin(dist))
        taken[j] = True
        dists.append(float(dist[j]))
        chosen.append(j)
    return dists, poles[~taken], poles[chosen]


def _claim_assigned(poles: NDArray[np.complex128]) -> Claim:
    dists, _, _ = _match(poles)
    tol = PAPER["radius_fig6"]
    holds = all(d <= tol for d in dists)
    return Claim(
        "assigned_poles_eq20_23", "eq. (20), (23)",
        "K (23) places poles at -2+2i, -2-2i and -3",
        {"distance_to_nearest_pole": dict(zip(["-2+2i", "-2-2i", "-3"], dists, strict=True))},
        holds,
        f"nearest poles of K (23) lie {', '.join(f'{d:.3f}' for d in dists)} rad/s from the "
        f"desired ones (tolerance: the paper's own radius {tol}). With the decoupled K each "
        "axis is s^2 + b k_rate s + b k_angle, and none of the three axes of (23) has these roots.")


def _claim_gamma(poles: NDArray[np.complex128]) -> Claim:
    _, residues, matched = _match(poles)
    gamma = PAPER["gamma"]
    worst = float(np.max(residues.real))
    at3 = float(matched[-1].real)  # the pole matched to -3
    side = "right of" if at3 > gamma else "on" if at3 == gamma else "left of"
    return Claim(
        "gamma_region_eq22_23", "eq. (22), (23), Fig. 4",
        "the residue poles of K (23) lie left of the gamma line s = -3",
        {"residue_poles": _poles_list(residues), "worst_real_part": worst}, worst < gamma,
        f"after matching the three desired poles, the residue poles have largest real part "
        f"{worst:.4f} (gamma line {gamma}); the pole matched to -3 is itself at "
        f"{at3:.4f}, {side} the line.")


def _claim_fixed(af: Airframe) -> Claim:
    spec = DesignSpec(af, fixed=PAPER["fixed_eq20"])
    try:
        plan_axes(spec)
        feasible, why = True, "a feasible assignment exists"
    except InfeasibleDesign as exc:
        feasible, why = False, str(exc)
    b1 = float(af.b()[0])
    roll = np.asarray(np.roots([1.0, b1 * 0.003, b1 * 0.005]), dtype=complex)
    return Claim(
        "fixed_gains_eq20", "eq. (20), section V-A",
        "with k1 = 0.005 and k2 = 0.003 fixed, k3..k6 can retain the desired poles with the "
        "residues left of -3",
        {"roll_poles": _poles_list(np.sort_complex(roll)), "feasible": feasible}, feasible,
        "the roll axis alone is s^2 + b1 k2 s + b1 k1, whose roots "
        + ", ".join(f"{z.real:.4f}" + (f"{z.imag:+.4f}i" if z.imag else "")
                    for z in np.sort_complex(roll))
        + " no k3..k6 can move; " + why)


def _claim_eq21(b: NDArray[np.float64]) -> Claim:
    z, wn, p = PAPER["zeta_eq20"], PAPER["omega_n_eq20"], PAPER["p_eq20"]
    factor = float(np.prod(b)) * PAPER["fixed_eq20"]["k1"] / (p * wn * wn)
    ratio = factor / PAPER["a0_factor_eq21"]
    desired = np.asarray(np.roots(np.polymul([1, 2 * z * wn, wn * wn], [1, p])), dtype=complex)
    return Claim(
        "residue_a0_eq21", "eq. (19), (21)",
        "a0 = 6.7e6 k3 k5",
        {"a0_factor": factor, "ratio_to_printed": ratio,
         "desired_from_zeta_wn_p": _poles_list(np.sort_complex(desired))},
        abs(ratio - 1) < 0.05,
        f"equating constant terms of (12) and (19): a0 = b1 b2 b3 k1 k3 k5 / (p wn^2) = "
        f"{factor:.4g} k3 k5, {ratio:.3f} x the printed 6.7e6. (17) prints '+' where the "
        "product of the quadratic and (s + p) is meant; zeta = 0.707, wn = 2.838 give "
        "-2.006 +- 2.007i, which the paper rounds to -2 +- 2i.")


def _claim_box22(b: NDArray[np.float64]) -> Claim:
    st = GainStructure.paper()
    box = {"k1": (0.005, 0.005), "k2": (0.003, 0.003), **PAPER["box_eq22"]}
    lo = [box[n][0] for n in st.names]
    hi = [box[n][1] for n in st.names]
    grid = box_grid(lo, hi, 5)
    poles = pole_spread(st, input_matrix(b), grid)
    shift, residue_re = retention_margins(poles, DEFAULT_DESIRED)
    worst_shift, worst_res = float(shift.max()), float(residue_re.max())
    holds = worst_shift < PAPER["radius_fig6"] and worst_res < PAPER["gamma"]
    return Claim(
        "box_eq22", "eq. (22), Fig. 4",
        "every K in the box (22) keeps the assigned poles and puts the residues left of -3",
        {"members": int(grid.shape[0]), "worst_retained_shift": worst_shift,
         "worst_residue_real_part": worst_res}, holds,
        f"on a 5-point grid per gain of (22) (read with lo < hi; printed reversed like (16)), "
        f"the desired poles are missed by up to {worst_shift:.3f} rad/s and a residue pole "
        f"reaches real part {worst_res:.4f}.")


def _q_family(b: NDArray[np.float64], model: str) -> tuple[float, float, NDArray[np.complex128]]:
    st = GainStructure.paper()
    unc = UncertaintySet(model)  # type: ignore[arg-type]
    q = unc.grid(PAPER["q_step"])
    poles = pole_spread(st, input_matrix(b), [_k23_gains()], unc, q)
    nominal = pole_spread(st, input_matrix(b), [_k23_gains()])[0]
    shift = float(np.max(np.abs(poles - nominal[None, :])))
    return float(poles.real.max()), shift, poles


def _claim_robust(b: NDArray[np.float64]) -> Claim:
    worst, shift, _ = _q_family(b, "paper")
    worst_g, shift_g, _ = _q_family(b, "gyro")
    return Claim(
        "robust_stability_eq24_25", "eq. (24), (25), Fig. 6-7",
        "K (23) stabilises A(q) for every q in [-0.6, 0.6]^2",
        {"worst_real_part": worst, "max_pole_shift": shift, "grid_step": PAPER["q_step"],
         "gyro_model": {"worst_real_part": worst_g, "max_pole_shift": shift_g}},
        worst < 0,
        f"over the q grid (step {PAPER['q_step']}) with A(q) as printed the worst real part is "
        f"{worst:.4f} and the poles move by at most {shift:.2e}: the printed A(q) is block "
        "triangular (yaw feeds roll through q1, roll feeds pitch through q2, nothing feeds "
        "back), so q cannot move any pole and the robustness test is vacuous. With the "
        f"coupling that linearising (2) gives (model 'gyro'), worst real part {worst_g:.4f}, "
        f"largest shift {shift_g:.3f}.")


def _claim_radius(b: NDArray[np.float64]) -> Claim:
    _, _, poles = _q_family(b, "paper")
    _, _, poles_g = _q_family(b, "gyro")
    d = [complex(-2, 2), complex(-2, -2)]
    near = float(max(np.min(np.abs(poles - z), axis=1).max() for z in d))
    near_g = float(max(np.min(np.abs(poles_g - z), axis=1).max() for z in d))
    r = PAPER["radius_fig6"]
    return Claim(
        "dominant_radius_fig6", "Fig. 6, section V-C",
        "the poles placed at -2+-2i stay within a circle of radius 0.1 for every q",
        {"max_distance_paper_model": near, "max_distance_gyro_model": near_g}, near <= r,
        f"over the q grid the pole nearest to -2+-2i is up to {near:.3f} rad/s away (printed "
        f"A(q)), {near_g:.3f} (gyro model): K (23) never placed poles at -2+-2i, so the circle "
        "cannot contain them.")




def run_audit(airframe: Airframe | None = None) -> list[Claim]:
    """Recompute every numerical claim of the paper.

    Parameters
    ----------
    airframe : Airframe, optional
        Default Table I.

    Returns
    -------
    list of Claim
        In the order of the paper.
    """
    af = airframe or Airframe.paper()
    b = af.b()
    nominal, poles = _claim_nominal(b)
    return [
        _claim_charpoly(),
        _claim_kharitonov(b),
        _claim_fixed(af),
        _claim_eq21(b),
        _claim_box22(b),
        nominal,
        _claim_assigned(poles),
        _claim_gamma(poles),
        _claim_robust(b),
        _claim_radius(b),
    ]


CLAIM_IDS = ("charpoly_eq12", "kharitonov_box_eq16", "fixed_gains_eq20", "residue_a0_eq21",
             "box_eq22", "nominal_poles_eq23", "assigned_poles_eq20_23", "gamma_region_eq22_23",
             "robust_stability_eq24_25", "dominant_radius_fig6")
