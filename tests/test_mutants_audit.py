"""Tests written against the mutants of ``mavquad/audit.py`` that survived its tests (#17,
``.venv/bin/python tools/mutate.py mavquad/audit.py run``).

``tests/test_audit.py`` checks each claim's verdict. Its claims come from one module
fixture, and mutmut credits a function to the test during which it ran: the fixture runs in
the set-up of the first test, so every claim function was credited to that test alone and
the file's later checks never ran against a mutant. Each test here therefore calls the
claim it checks (1-70 ms each; ``run_audit`` itself once, for its order) and checks what a
claim reports, not only ``holds``: every figure, key, and the text with the numbers in it.

Every reference is computed here from the paper (/work/shared/paper.md) and Table I, not
from ``mavquad``: b = l / I typed from Table I; K (23) and the boxes (16) and (22) typed from
the paper; each axis' poles by the quadratic formula on s^2 + b k_rate s + b k_angle (the
paper's decoupled K of (9)); A - BK and A(q) - BK of (7), (8), (24) written out entry by entry
and solved by LAPACK (``numpy.linalg.eigvals``, ``numpy.poly``); det(sI - A + BK) by sympy on
matrices typed here; Kharitonov's four polynomials of the box's coefficient ranges judged by
Routh's array (``test_mutants._routh_stable``, exact rationals) and the largest passing box
by bisection on that; the matching "each desired pole takes the nearest pole not yet taken"
as a loop over Python complex numbers. The prose of each claim is compared word for word
with the text written here (docs/design.md, "The paper, audited", says the same).
"""

from __future__ import annotations

import cmath
import dataclasses
import functools
import itertools
import math

import numpy as np
import pytest
import sympy as sp
from test_mutants import _routh_stable

from mavquad import audit
from mavquad.airframe import Airframe
from mavquad.errors import InfeasibleDesign
from mavquad.retention import DesignSpec, plan_axes

# -- the paper's numbers, typed from it ---------------------------------------------------
ARM_M = 0.235
INERTIA_KG_M2 = (6.12233e-5, 6.12233e-5, 8.11858e-5)
B_PAPER = ARM_M / np.array(INERTIA_KG_M2)  # b = l / I (Table I)
K23 = {"k1": 0.005, "k2": 0.003, "k3": 0.003, "k4": 0.0014, "k5": 0.009, "k6": 0.002}
DESIRED = (complex(-2, 2), complex(-2, -2), complex(-3, 0))
GAMMA = -3.0
RADIUS = 0.1
Q_GRID = np.arange(-60, 61) / 100.0  # (25) gridded with step 0.01, ends included


# -- independent references -----------------------------------------------------------------
def _axis_roots(b: float, k_angle: float, k_rate: float) -> list[complex]:
    """Roots of s^2 + b k_rate s + b k_angle by the quadratic formula."""
    p, q = b * k_rate, b * k_angle
    r = cmath.sqrt(p * p / 4.0 - q)
    return [-p / 2.0 - r, -p / 2.0 + r]


def _k23_poles(b: np.ndarray, k: dict[str, float] = K23) -> list[complex]:
    """The six poles of the decoupled K, axis by axis, sorted by real then imaginary part."""
    poles = (_axis_roots(b[0], k["k1"], k["k2"]) + _axis_roots(b[1], k["k3"], k["k4"])
             + _axis_roots(b[2], k["k5"], k["k6"]))
    return sorted(poles, key=lambda z: (round(z.real, 9), z.imag))


def _acl(b: np.ndarray, k: dict[str, float], q: tuple[float, float] = (0.0, 0.0),
         model: str = "paper") -> np.ndarray:
    """A(q) - BK written out: (7) three double integrators, (8) b at the rate rows, K of (9);
    q1, q2 at row 2 column 5 and row 4 column 2 as (24) prints them, or at row 2 column 4
    and row 4 column 2 where linearising (2) with the Omega_r terms puts them ("gyro")."""
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    if model == "paper":
        a[1, 4] += q[0]
    else:
        a[1, 3] += q[0]
    a[3, 1] += q[1]
    a[1, 0] -= b[0] * k["k1"]
    a[1, 1] -= b[0] * k["k2"]
    a[3, 2] -= b[1] * k["k3"]
    a[3, 3] -= b[1] * k["k4"]
    a[5, 4] -= b[2] * k["k5"]
    a[5, 5] -= b[2] * k["k6"]
    return a


@functools.lru_cache(maxsize=8)
def _q_grid_poles_of(b: tuple[float, float, float], model: str) -> np.ndarray:
    q1, q2 = (g.ravel() for g in np.meshgrid(Q_GRID, Q_GRID, indexing="ij"))
    mats = np.repeat(_acl(np.array(b), K23)[None], q1.size, axis=0)
    mats[:, 1, 4 if model == "paper" else 3] += q1  # as _acl places q, for the whole grid
    mats[:, 3, 1] += q2
    ev = np.linalg.eigvals(mats)
    order = np.lexsort((ev.imag, np.round(ev.real, 9)), axis=-1)
    return np.take_along_axis(ev, order, axis=-1)


def _q_grid_poles(b: np.ndarray, model: str) -> np.ndarray:
    """LAPACK's eigenvalues of A(q) - BK on the whole q grid, shape (121 * 121, 6), each row
    sorted by real then imaginary part (conjugates in ascending imaginary part)."""
    return _q_grid_poles_of(tuple(float(v) for v in b), model)


def _greedy(poles: list[complex], desired: tuple[complex, ...] = DESIRED
            ) -> tuple[list[float], list[complex], list[complex]]:
    """Each desired pole takes the nearest pole not yet taken, in the order given; returns
    the distances, the poles taken and the poles left over (the residues, in their order)."""
    left = list(range(len(poles)))
    dists, taken = [], []
    for d in desired:
        j = min(left, key=lambda i: abs(poles[i] - d))
        dists.append(abs(poles[j] - d))
        taken.append(poles[j])
        left.remove(j)
    return dists, taken, [poles[i] for i in left]


def _axis_coeffs(b: np.ndarray, k: list[float]) -> np.ndarray:
    """prod_i (s^2 + b_i k_rate_i s + b_i k_angle_i), descending; k in k1..k6 order."""
    p = np.array([1.0])
    for i in range(3):
        p = np.polymul(p, [1.0, b[i] * k[2 * i + 1], b[i] * k[2 * i]])
    return p


def _kharitonov_verdicts(b: np.ndarray, lo: float, hi: float) -> dict[str, bool]:
    """Kharitonov's four polynomials of the box [lo, hi]^6, each judged by Routh. Every
    coefficient is a sum of products of positive b and k, so its range over the box runs
    from the all-lo corner to the all-hi corner."""
    c_lo = _axis_coeffs(b, [lo] * 6)[::-1]  # ascending powers
    c_hi = _axis_coeffs(b, [hi] * 6)[::-1]
    out = {}
    for name, pattern in (("K1", "llhh"), ("K2", "hhll"), ("K3", "lhhl"), ("K4", "hllh")):
        asc = [c_lo[i] if pattern[i % 4] == "l" else c_hi[i] for i in range(c_lo.size)]
        out[name] = _routh_stable(asc[::-1])
    return out


def _critical_relative_width(b: np.ndarray, c: float) -> tuple[float, float]:
    """The relative half-widths (passing, failing) between which Kharitonov on
    [c (1 - w), c (1 + w)]^6 stops passing, by bisection to 1e-6 (it passes at 0 for these
    b and fails at 1, where lo = 0)."""
    ok, bad = 0.0, 1.0
    while bad - ok > 1e-6:
        mid = 0.5 * (ok + bad)
        if all(_kharitonov_verdicts(b, c * (1 - mid), c * (1 + mid)).values()):
            ok = mid
        else:
            bad = mid
    return ok, bad


def _airframe(**changes: float) -> Airframe:
    return dataclasses.replace(Airframe.paper(), **changes)


def _rows_close(got: object, want: list[list[float]], atol: float = 1e-6) -> None:
    """A claim's list of [re, im] rows against the reference, entry by entry."""
    assert isinstance(got, list)
    assert all(isinstance(r, list) and len(r) == 2 for r in got)
    np.testing.assert_allclose(np.array(got, dtype=float), np.array(want, dtype=float),
                               rtol=0, atol=atol)


def _fmt_poles(poles: list[complex]) -> str:
    return ", ".join(f"{z.real:.4f}{z.imag:+.4f}i" for z in poles)


# -- the helpers ----------------------------------------------------------------------------
def test_poles_list_rounds_each_part_to_six_decimals() -> None:
    got = audit._poles_list(np.array([1.23456789 + 2.34567891j, -7.12345649 - 0.00000049j]))
    assert got == [[1.234568, 2.345679], [-7.123456, -0.0]]
    assert all(type(v) is float for row in got for v in row)


def test_match_takes_each_pole_once_in_the_desired_order() -> None:
    # -2.6+1i is the nearest pole of both -2+2i (sqrt(1.36)) and -3 (sqrt(1.16)): -2+2i comes
    # first and takes it, so -3 takes -4.5 (1.5 away); -2-2i is a pole itself (0)
    poles = np.array([-2.6 + 1j, -2 - 2j, -4.5 + 0j, -10 + 0j, -11 + 0j, -12 + 0j])
    dists, residues, matched = audit._match(poles)
    assert dists == pytest.approx([math.sqrt(1.36), 0.0, 1.5], abs=1e-12)
    assert residues.tolist() == [-10, -11, -12]
    assert matched.tolist() == [-2.6 + 1j, -2 - 2j, -4.5]


# -- each claim -----------------------------------------------------------------------------
def test_charpoly_claim_holds_with_a_zero_difference() -> None:
    c = audit._claim_charpoly()
    # the reason it holds, computed here: det(sI - A + BK) of matrices typed from (7)-(9)
    s = sp.Symbol("s")
    b = sp.symbols("b1:4", real=True)
    k = sp.symbols("k1:7", real=True)
    a = sp.zeros(6, 6)
    a[0, 1] = a[2, 3] = a[4, 5] = 1
    bm = sp.zeros(6, 3)
    bm[1, 0], bm[3, 1], bm[5, 2] = b
    km = sp.zeros(3, 6)
    km[0, 0], km[0, 1], km[1, 2], km[1, 3], km[2, 4], km[2, 5] = k
    det = sp.expand((s * sp.eye(6) - a + bm * km).det())
    axes = sp.expand((s**2 + b[0] * k[1] * s + b[0] * k[0]) * (s**2 + b[1] * k[3] * s + b[1] * k[2])
                     * (s**2 + b[2] * k[5] * s + b[2] * k[4]))
    assert sp.expand(det - axes) == 0
    assert (c.id, c.where) == ("charpoly_eq12", "eq. (12)")
    assert c.claim == "det(sI - A + BK) for the K of (9) is (12)"
    assert c.computed == {"difference": "0"}
    assert c.holds is True
    assert c.detail == ("symbolic det(sI - A + BK) expanded and compared with (12) as printed, "
                        "term by term")


@pytest.mark.parametrize("b", [B_PAPER, np.array([2000.0, 3000.0, 4000.0]),
                               np.array([300.0, 600.0, 2000.0])],
                         ids=["table1", "passes", "K2_fails"])
def test_kharitonov_claim_reports_the_largest_passing_box(b: np.ndarray) -> None:
    c = audit._claim_kharitonov(b)
    verdicts = _kharitonov_verdicts(b, 0.0012, 0.0013)
    w_ok, w_bad = _critical_relative_width(b, 0.00125)
    w = c.computed["largest_relative_half_width_around_0.00125"]
    # box_search bisects to tol = 1e-3 relative: passing w, failing w' with w' - w <= tol w'
    assert w <= w_bad
    assert w_ok <= w / (1 - 1e-3)
    assert all(_kharitonov_verdicts(b, 0.00125 * (1 - w), 0.00125 * (1 + w)).values())
    assert set(c.computed) == {"hurwitz", "largest_relative_half_width_around_0.00125"}
    assert c.computed["hurwitz"] == verdicts
    assert c.holds is all(verdicts.values())
    assert (c.id, c.where) == ("kharitonov_box_eq16", "eq. (16), Fig. 3")
    assert c.claim == "the overbounding polynomial is stable for every k_i in [0.0012, 0.0013]"
    assert c.detail == (
        "(16) prints '0.0012 > k > 0.0013', an empty set; read as 0.0012 < k < 0.0013. All "
        f"four Kharitonov polynomials are Hurwitz: {all(verdicts.values())}. The test passes "
        f"up to +-{w_ok:.1%} around 0.00125, so the printed box is "
        + ("conservative, as the paper says" if all(verdicts.values())
           else "not certified for this airframe (the paper says it is conservative)")
        + "; note that any positive gains stabilise each decoupled axis.")
    # the box (16) is +-4 % around 0.00125: it passes exactly when the largest box reaches it
    assert all(verdicts.values()) is (w_ok >= 0.04 - 1e-9)


def _why_infeasible(af: Airframe) -> str:
    try:
        plan_axes(DesignSpec(af, fixed={"k1": 0.005, "k2": 0.003}))
    except InfeasibleDesign as exc:
        return str(exc)
    return "a feasible assignment exists"


@pytest.mark.parametrize("changes", [{}, {"iyy_kg_m2": 2 * INERTIA_KG_M2[1]}],
                         ids=["table1", "pitch_inertia_doubled"])
def test_fixed_gains_claim_roll_axis_of_k1_k2(changes: dict[str, float]) -> None:
    af = _airframe(**changes)
    c = audit._claim_fixed(af)
    roll = sorted(_axis_roots(ARM_M / INERTIA_KG_M2[0], 0.005, 0.003), key=lambda z: z.real)
    assert roll[0].imag == roll[1].imag == 0  # b1 = 3838.4: two real roots
    assert set(c.computed) == {"roll_poles", "feasible"}
    _rows_close(c.computed["roll_poles"], [[z.real, 0.0] for z in roll])
    assert c.computed["roll_poles"][1][0] == pytest.approx(-2.021564, abs=1e-6)
    assert c.computed["feasible"] is False
    assert c.holds is False
    assert (c.id, c.where) == ("fixed_gains_eq20", "eq. (20), section V-A")
    assert c.claim == ("with k1 = 0.005 and k2 = 0.003 fixed, k3..k6 can retain the desired "
                       "poles with the residues left of -3")
    head = ("the roll axis alone is s^2 + b1 k2 s + b1 k1, whose roots "
            f"{roll[0].real:.4f}, {roll[1].real:.4f} no k3..k6 can move; ")
    assert c.detail.startswith(head)
    why = c.detail[len(head):]
    assert why == _why_infeasible(af)
    # the design refuses for the reasons worked by hand: -2.0216 is right of gamma, and
    # retaining -2 +- 2i on roll needs s^2 + 4 s + 8 = s^2 + b1 k_rate s + b1 k_angle
    b1 = ARM_M / INERTIA_KG_M2[0]
    assert f"residue pole {roll[1].real:.4f} is not left of the gamma line -3" in why
    assert f"k_angle={8 / b1:.5g}, k_rate={4 / b1:.5g}" in why


def test_fixed_gains_claim_holds_when_the_roll_poles_sit_left_of_gamma() -> None:
    # b1 = 2100: s^2 + 6.3 s + 10.5 = (s + 3.15)^2 + 0.5775, both poles left of -3, and
    # pitch and yaw are free to take -2 +- 2i and -3
    af = _airframe(ixx_kg_m2=ARM_M / 2100.0)
    c = audit._claim_fixed(af)
    w = math.sqrt(10.5 - 3.15**2)
    assert set(c.computed) == {"roll_poles", "feasible"}
    _rows_close(c.computed["roll_poles"], [[-3.15, -w], [-3.15, w]])
    assert c.computed["feasible"] is True
    assert c.holds is True
    assert _why_infeasible(af) == "a feasible assignment exists"
    assert c.detail == ("the roll axis alone is s^2 + b1 k2 s + b1 k1, whose roots "
                        f"-3.1500-{w:.4f}i, -3.1500+{w:.4f}i no k3..k6 can move; "
                        "a feasible assignment exists")


def _a0_factor(b: np.ndarray) -> float:
    """a0 / (k3 k5) from the constant term of det(sI - A + BK) (LAPACK, k3 = k5 = 1) and the
    constant term a0 p wn^2 of (19)."""
    k = dict(K23, k3=1.0, k5=1.0)
    return float(np.poly(_acl(b, k))[-1].real) / (3.0 * 2.838**2)


# the second b: b1 b2 b3 = 1.03 x 6.7e6 p wn^2 / k1, so a0 = 1.03 x the printed 6.7e6 k3 k5
B_A0_WITHIN = np.full(3, (1.03 * 6.7e6 * 3 * 2.838**2 / 0.005) ** (1 / 3))


@pytest.mark.parametrize("b", [B_PAPER, B_A0_WITHIN], ids=["table1", "within_5_percent"])
def test_eq21_claim_a0_from_the_constant_terms(b: np.ndarray) -> None:
    c = audit._claim_eq21(b)
    factor = _a0_factor(b)
    ratio = factor / 6.7e6
    zw, wd = 0.707 * 2.838, 2.838 * math.sqrt(1 - 0.707**2)  # -zeta wn +- i wn sqrt(1 - zeta^2)
    assert set(c.computed) == {"a0_factor", "ratio_to_printed", "desired_from_zeta_wn_p"}
    assert c.computed["a0_factor"] == pytest.approx(factor, rel=1e-9)
    assert c.computed["ratio_to_printed"] == pytest.approx(ratio, rel=1e-9)
    _rows_close(c.computed["desired_from_zeta_wn_p"], [[-3.0, 0.0], [-zw, -wd], [-zw, wd]])
    assert c.holds is (abs(ratio - 1) < 0.05)
    assert (c.id, c.where, c.claim) == ("residue_a0_eq21", "eq. (19), (21)", "a0 = 6.7e6 k3 k5")
    assert c.detail == (
        "equating constant terms of (12) and (19): a0 = b1 b2 b3 k1 k3 k5 / (p wn^2) = "
        f"{factor:.4g} k3 k5, {ratio:.3f} x the printed 6.7e6. (17) prints '+' where the "
        "product of the quadratic and (s + p) is meant; zeta = 0.707, wn = 2.838 give "
        f"-{zw:.3f} +- {wd:.3f}i, which the paper rounds to -2 +- 2i.")


def test_eq21_claim_of_table1_is_off_by_a_third() -> None:
    c = audit._claim_eq21(B_PAPER)
    assert c.holds is False
    assert "8.825e+06 k3 k5, 1.317 x" in c.detail  # docs/design.md's figures
    c = audit._claim_eq21(B_A0_WITHIN)
    assert c.computed["ratio_to_printed"] == pytest.approx(1.03, rel=1e-12)
    assert c.holds is True


def _box22_reference(b: np.ndarray) -> tuple[int, float, float]:
    """Members, worst retained shift and worst residue real part over the 5-point grid of (22)
    with k1, k2 fixed: each member's poles axis by axis, matched greedily."""
    axes = [np.linspace(0.0028, 0.0032, 5), np.linspace(0.00136, 0.0014, 5),
            np.linspace(0.008, 0.0095, 5), np.linspace(0.0019, 0.0021, 5)]
    n, shift, res = 0, 0.0, -math.inf
    for k3, k4, k5, k6 in itertools.product(*axes):
        poles = _k23_poles(b, dict(K23, k3=k3, k4=k4, k5=k5, k6=k6))
        dists, _, residues = _greedy(poles)
        n += 1
        shift = max(shift, *dists)
        res = max(res, *(z.real for z in residues))
    return n, shift, res


@pytest.mark.parametrize("b", [B_PAPER, np.array([2100.0, 2000.0, 5000.0])],
                         ids=["table1", "residues_left_of_gamma"])
def test_box22_claim_figures_over_the_grid(b: np.ndarray) -> None:
    c = audit._claim_box22(b)
    n, shift, res = _box22_reference(b)
    assert n == 5**4  # k1 and k2 are single values
    assert set(c.computed) == {"members", "worst_retained_shift", "worst_residue_real_part"}
    assert c.computed["members"] == n
    assert c.computed["worst_retained_shift"] == pytest.approx(shift, rel=1e-9)
    assert c.computed["worst_residue_real_part"] == pytest.approx(res, rel=1e-9)
    assert c.holds is bool(shift < RADIUS and res < GAMMA)
    assert c.holds is False  # (the second b: residues left of -3, poles missed by 0.77)
    assert (c.id, c.where) == ("box_eq22", "eq. (22), Fig. 4")
    assert c.claim == ("every K in the box (22) keeps the assigned poles and puts the residues "
                       "left of -3")
    assert c.detail == (
        "on a 5-point grid per gain of (22) (read with lo < hi; printed reversed like (16)), "
        f"the desired poles are missed by up to {shift:.3f} rad/s and a residue pole "
        f"reaches real part {res:.4f}.")


@pytest.mark.parametrize("b", [B_PAPER, np.array([0.0, B_PAPER[1], B_PAPER[2]]),
                               np.array([-10.0, B_PAPER[1], B_PAPER[2]])],
                         ids=["table1", "roll_b_zero", "roll_b_negative"])
def test_nominal_claim_poles_of_k23(b: np.ndarray) -> None:
    c, poles = audit._claim_nominal(b)
    want = _k23_poles(b)
    stable = all(z.real < 0 for z in want)
    np.testing.assert_allclose(poles, want, atol=1e-9)
    _rows_close(c.computed, [[z.real, z.imag] for z in want])
    assert c.holds is stable
    assert (c.id, c.where) == ("nominal_poles_eq23", "eq. (23), Fig. 5")
    assert c.claim == "K (23) gives a stable, satisfactory initial-condition response"
    shown = [complex(z.real + 0.0, z.imag + 0.0) for z in want]  # -0.0 prints as 0.0000
    assert c.detail == ("closed-loop poles of K (23) with b = l / I: " + _fmt_poles(shown)
                        + f"; all in the left half plane: {stable}")


def test_nominal_claim_of_table1_is_stable_and_the_others_not() -> None:
    assert audit._claim_nominal(B_PAPER)[0].holds is True
    # b1 = 0 leaves a double pole at 0 (not left of the axis); b1 = -10 one at +0.2391
    assert audit._claim_nominal(np.array([0.0, 1.0, 1.0]))[0].holds is False
    roots = _axis_roots(-10.0, 0.005, 0.003)
    assert max(z.real for z in roots) == pytest.approx(0.015 + math.sqrt(0.015**2 + 0.05))
    assert audit._claim_nominal(np.array([-10.0, 1.0, 1.0]))[0].holds is False


# a pole exactly 0.1 from -2+2i in floating point (|p - d| rounds to the double 0.1), found
# by a search along the circle; its conjugate is as far from -2-2i
ON_RADIUS = complex(-1.9975292646323162, 2.0999694726741263)


def test_assigned_claim_distances_of_k23() -> None:
    poles = _k23_poles(B_PAPER)
    c = audit._claim_assigned(np.array(poles))
    dists, taken, _ = _greedy(poles)
    # by hand: -2 +- 2i take the pitch pair -2.6869 +- 2.0726i, -3 the roll root -2.0216
    assert taken == [poles[4], poles[3], poles[5]]
    assert dists[0] == pytest.approx(abs(complex(-2.686886 + 2, 2.072648 - 2)), abs=2e-6)
    assert dists[2] == pytest.approx(3 - 2.021564, abs=2e-6)
    assert c.computed == {"distance_to_nearest_pole": {
        "-2+2i": pytest.approx(dists[0], rel=1e-12), "-2-2i": pytest.approx(dists[1], rel=1e-12),
        "-3": pytest.approx(dists[2], rel=1e-12)}}
    assert list(c.computed["distance_to_nearest_pole"]) == ["-2+2i", "-2-2i", "-3"]
    assert c.holds is False
    assert (c.id, c.where) == ("assigned_poles_eq20_23", "eq. (20), (23)")
    assert c.claim == "K (23) places poles at -2+2i, -2-2i and -3"
    assert c.detail == (
        f"nearest poles of K (23) lie {dists[0]:.3f}, {dists[1]:.3f}, {dists[2]:.3f} rad/s "
        "from the desired ones (tolerance: the paper's own radius 0.1). With the decoupled K "
        "each axis is s^2 + b k_rate s + b k_angle, and none of the three axes of (23) has "
        "these roots.")


def test_assigned_claim_counts_a_pole_on_the_radius_as_placed() -> None:
    d = complex(-2, 2)
    assert abs(ON_RADIUS - d) == 0.1
    assert abs(ON_RADIUS.conjugate() - d.conjugate()) == 0.1
    c = audit._claim_assigned(np.array([ON_RADIUS, ON_RADIUS.conjugate(), -3, -10, -11, -12]))
    assert c.computed["distance_to_nearest_pole"] == {"-2+2i": 0.1, "-2-2i": 0.1, "-3": 0.0}
    assert c.holds is True  # within the circle of radius 0.1, its edge included
    c = audit._claim_assigned(np.array([ON_RADIUS + 1e-9j, -2 - 2j, -3, -10, -11, -12]))
    assert c.holds is False


def test_gamma_claim_residues_of_k23() -> None:
    poles = _k23_poles(B_PAPER)
    c = audit._claim_gamma(np.array(poles))
    _, taken, residues = _greedy(poles)
    worst = max(z.real for z in residues)
    assert worst == pytest.approx(-2.894595, abs=1e-6)  # yaw's pair -2.8946 +- 4.2039i
    assert set(c.computed) == {"residue_poles", "worst_real_part"}
    _rows_close(c.computed["residue_poles"], [[z.real, z.imag] for z in residues])
    assert c.computed["worst_real_part"] == pytest.approx(worst, rel=1e-12)
    assert c.holds is False
    assert (c.id, c.where) == ("gamma_region_eq22_23", "eq. (22), (23), Fig. 4")
    assert c.claim == "the residue poles of K (23) lie left of the gamma line s = -3"
    assert c.detail == (
        "after matching the three desired poles, the residue poles have largest real part "
        f"{worst:.4f} (gamma line -3.0); the pole matched to -3 is itself at "
        f"{taken[2].real:.4f}, right of the line.")


@pytest.mark.parametrize(("poles", "holds", "at3", "side"), [
    # a residue exactly on the line is not left of it; the pole matched to -3 is on it
    ([-2 + 2j, -2 - 2j, -3, -3, -10, -11], False, -3.0, "on"),
    # -3.5 is nearer -3 than -4: matched, left of the line, while the rightmost pole is -2
    ([-2 + 2j, -2 - 2j, -3.5, -4, -5, -6], True, -3.5, "left of"),
])
def test_gamma_claim_names_the_pole_matched_to_minus_3(poles: list[complex], holds: bool,
                                                        at3: float, side: str) -> None:
    c = audit._claim_gamma(np.array(poles, dtype=complex))
    _, taken, residues = _greedy([complex(z) for z in poles])
    assert taken[2].real == at3
    worst = max(z.real for z in residues)
    assert c.computed["worst_real_part"] == worst
    assert c.holds is holds
    assert c.detail.endswith(f"largest real part {worst:.4f} (gamma line -3.0); the pole "
                             f"matched to -3 is itself at {at3:.4f}, {side} the line.")


def _nominal_sorted(b: np.ndarray) -> np.ndarray:
    return np.array(_k23_poles(b))


@pytest.mark.parametrize("b", [B_PAPER, np.array([0.0, B_PAPER[1], B_PAPER[2]])],
                         ids=["table1", "roll_b_zero"])
def test_robust_claim_over_the_q_grid(b: np.ndarray) -> None:
    c = audit._claim_robust(b)
    nominal = _nominal_sorted(b)
    paper, gyro = _q_grid_poles(b, "paper"), _q_grid_poles(b, "gyro")
    assert paper.shape == gyro.shape == (121 * 121, 6)
    # (24) as printed is block triangular: yaw feeds roll through q1, roll feeds pitch
    # through q2: q moves no pole (LAPACK agrees to rounding; b1 = 0 leaves a Jordan block)
    assert np.max(np.abs(paper - nominal)) < (1e-9 if b[0] else 1e-6)
    worst = float(nominal.real.max())
    worst_g = float(gyro.real.max())
    shift_g = float(np.max(np.abs(gyro - nominal)))
    assert set(c.computed) == {"worst_real_part", "max_pole_shift", "grid_step", "gyro_model"}
    assert c.computed["worst_real_part"] == pytest.approx(worst, abs=1e-9)
    assert c.computed["max_pole_shift"] == 0.0
    assert c.computed["grid_step"] == 0.01
    assert set(c.computed["gyro_model"]) == {"worst_real_part", "max_pole_shift"}
    assert c.computed["gyro_model"]["worst_real_part"] == pytest.approx(worst_g, abs=1e-6)
    assert c.computed["gyro_model"]["max_pole_shift"] == pytest.approx(shift_g, rel=1e-6)
    assert c.holds is (worst < 0)
    assert (c.id, c.where) == ("robust_stability_eq24_25", "eq. (24), (25), Fig. 6-7")
    assert c.claim == "K (23) stabilises A(q) for every q in [-0.6, 0.6]^2"
    assert c.detail == (
        f"over the q grid (step 0.01) with A(q) as printed the worst real part is "
        f"{worst + 0.0:.4f} and the poles move by at most 0.00e+00: the printed A(q) is block "
        "triangular (yaw feeds roll through q1, roll feeds pitch through q2, nothing feeds "
        "back), so q cannot move any pole and the robustness test is vacuous. With the "
        f"coupling that linearising (2) gives (model 'gyro'), worst real part {worst_g:.4f}, "
        f"largest shift {shift_g:.3f}.")


def test_robust_claim_of_table1_and_of_a_marginal_roll() -> None:
    c = audit._claim_robust(B_PAPER)
    assert c.holds is True
    assert c.computed["worst_real_part"] == pytest.approx(-2.021564, abs=1e-6)
    # b1 = 0: roll is s^2 for every q, a double pole exactly on the axis: not stable
    c = audit._claim_robust(np.array([0.0, B_PAPER[1], B_PAPER[2]]))
    assert c.computed["worst_real_part"] == 0.0
    assert c.holds is False


# roll and yaw slow (-0.15 +- 0.69i, -0.1 +- 0.94i), pitch at -2 +- 2.138i: the pole nearest
# -2 +- 2i is 0.138 away, while nothing comes within 1 of -2, -3 + 2i or -3 - 2i
B_PITCH_NEAR = np.array([100.0, 4 / 0.0014, 100.0])


@pytest.mark.parametrize("b", [B_PAPER, B_PITCH_NEAR], ids=["table1", "pitch_near"])
def test_radius_claim_over_the_q_grid(b: np.ndarray) -> None:
    c = audit._claim_radius(b)
    near = {m: max(float(np.min(np.abs(_q_grid_poles(b, m) - d), axis=1).max())
                   for d in DESIRED[:2]) for m in ("paper", "gyro")}
    # the printed A(q) moves nothing: the nominal distance of the pitch pair from -2 +- 2i
    pitch = _axis_roots(b[1], 0.003, 0.0014)[1]
    assert near["paper"] == pytest.approx(abs(pitch - complex(-2, 2)), abs=1e-9)
    if b is B_PAPER:
        assert pitch.real == pytest.approx(-2.686886, abs=1e-6)
    else:
        assert pitch == pytest.approx(complex(-2, math.sqrt(4 * 3 / 1.4 - 4)), abs=1e-9)
        others = [z for z in _k23_poles(b) if abs(z - pitch) and abs(z - pitch.conjugate())]
        assert min(abs(z - w) for z in others for w in (-2, -3 + 2j, -3 - 2j)) > 1
    assert set(c.computed) == {"max_distance_paper_model", "max_distance_gyro_model"}
    assert c.computed["max_distance_paper_model"] == pytest.approx(near["paper"], rel=1e-9)
    assert c.computed["max_distance_gyro_model"] == pytest.approx(near["gyro"], rel=1e-6)
    assert c.holds is False
    assert (c.id, c.where) == ("dominant_radius_fig6", "Fig. 6, section V-C")
    assert c.claim == ("the poles placed at -2+-2i stay within a circle of radius 0.1 for "
                       "every q")
    assert c.detail == (
        f"over the q grid the pole nearest to -2+-2i is up to {near['paper']:.3f} rad/s away "
        f"(printed A(q)), {near['gyro']:.3f} (gyro model): K (23) never placed poles at "
        "-2+-2i, so the circle cannot contain them.")


def test_run_audit_in_the_paper_order_with_the_airframe_given() -> None:
    # half Table I's inertias: b doubled, all six poles real but yaw's pair -5.79 +- 4.31i.
    # -2+2i takes -1.809, -2-2i takes -2.956 and -3 takes -7.792, left of the line; the
    # detail used to name the rightmost pole, -1.809, as "the pole matched to -3"
    af = _airframe(ixx_kg_m2=INERTIA_KG_M2[0] / 2, iyy_kg_m2=INERTIA_KG_M2[1] / 2,
                   izz_kg_m2=INERTIA_KG_M2[2] / 2)
    claims = audit.run_audit(af)
    assert [c.id for c in claims] == list(audit.CLAIM_IDS)
    b = 2 * B_PAPER
    poles = _k23_poles(b)
    _, taken, _ = _greedy(poles)
    assert [z.real for z in taken] == pytest.approx([-1.808716, -2.955721, -7.791822], abs=1e-6)
    assert max(z.real for z in poles) == pytest.approx(-1.808716, abs=1e-6)
    by_id = {c.id: c for c in claims}
    _rows_close(by_id["nominal_poles_eq23"].computed, [[z.real, z.imag] for z in poles])
    assert by_id["gamma_region_eq22_23"].detail.endswith(
        f"the pole matched to -3 is itself at {taken[2].real:.4f}, left of the line.")
    assert by_id["fixed_gains_eq20"].computed["roll_poles"][0][0] == pytest.approx(
        min(z.real for z in _axis_roots(b[0], 0.005, 0.003)), abs=1e-6)
    assert by_id["robust_stability_eq24_25"].to_dict() == audit._claim_robust(b).to_dict()
