"""Tests written to kill mutants that survived the suite (#17), each against a reference
computed here, independently of the code under test: a Routh array and Kharitonov's four
polynomials written out below, the closed-loop polynomial as a product of the three axes'
quadratics (the decoupled (9): det(sI - A + BK) is block diagonal), LAPACK's
characteristic polynomial of A(q) - BK, the quadratic formula, the vehicle's own cascade.
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.certify import certify_box
from mavquad.charpoly import GainStructure, closed_loop_polynomial
from mavquad.kharitonov import box_search, family_interval, kharitonov_test
from mavquad.model import UncertaintySet, input_matrix, nominal_a
from mavquad.retention import DesignSpec, vertex_box_ok, vertex_half_width
from sitl_bridge.params.gains import AXIS_NAMES, k_to_params, params_to_k
from sitl_bridge.params.upload import check_against_design
from sitl_bridge.sim.onboard import Cascade, CascadeGains

AF = Airframe.paper()
B = AF.b()
POLY = closed_loop_polynomial(b=B)


# -- independent references --------------------------------------------------------------
def _routh_stable(coeffs: list[float] | np.ndarray) -> bool:
    """Routh's criterion, written out here in exact rationals: every root strictly left."""
    c = [Fraction(float(v)) for v in coeffs]
    if c[0] < 0:
        c = [-v for v in c]
    n = len(c) - 1
    top, bot = c[0::2], c[1::2]
    bot += [Fraction(0)] * (len(top) - len(bot))
    first = [top[0]]
    for _ in range(n):
        if bot[0] <= 0:
            return False
        first.append(bot[0])
        new = [(bot[0] * top[j + 1] - top[0] * bot[j + 1]) / bot[0]
               for j in range(len(top) - 1)] + [Fraction(0)]
        top, bot = bot, new
    return all(v > 0 for v in first)


def _axis_product(gains: np.ndarray) -> np.ndarray:
    """p(s) = prod_i (s^2 + b_i k_rate_i s + b_i k_angle_i), descending coefficients."""
    p = np.array([1.0])
    for i in range(3):
        p = np.polymul(p, [1.0, B[i] * gains[2 * i + 1], B[i] * gains[2 * i]])
    return p


def _shift(coeffs: np.ndarray, sigma: float) -> np.ndarray:
    """p(s + sigma) by Horner's rule on polynomials (numpy.polynomial does the arithmetic)."""
    out = np.array([0.0])
    for c in coeffs:
        out = np.polyadd(np.polymul(out, [1.0, sigma]), [c])
    return out


def _kharitonov_stable(lo: np.ndarray, hi: np.ndarray, sigma: float = 0.0) -> bool:
    """Kharitonov on the overbounding interval polynomial of a gain box, all from here: the
    coefficient ranges from the 64 vertices (exact for a multiaffine family), the four
    polynomials by their sign patterns (ascending powers), each judged by Routh."""
    verts = np.array([_shift(_axis_product(np.where(bits, hi, lo)), sigma)
                      for bits in itertools.product([False, True], repeat=6)])
    c_lo, c_hi = verts.min(axis=0)[::-1], verts.max(axis=0)[::-1]  # ascending
    for pattern in ("llhh", "hhll", "lhhl", "hllh"):
        asc = [c_lo[i] if pattern[i % 4] == "l" else c_hi[i] for i in range(c_lo.size)]
        if not _routh_stable(asc[::-1]):
            return False
    return True


def _gains_of_poles(pairs: list[tuple[float, float]]) -> np.ndarray:
    """Gains (k_angle, k_rate per axis) that put each axis' poles at -a +- i w."""
    g = np.empty(6)
    for i, (a, w) in enumerate(pairs):
        g[2 * i], g[2 * i + 1] = (a * a + w * w) / B[i], 2 * a / B[i]
    return g


def test_the_references_themselves() -> None:
    assert _routh_stable(np.poly([-1, -2, -3 + 1j, -3 - 1j]).real)
    assert not _routh_stable(np.poly([-1, 0.01 + 1j, 0.01 - 1j]).real)
    assert not _routh_stable([1, 0, 4])  # +-2i
    assert not _routh_stable([1, 1, 1, 1])  # -1, +-i
    g = _gains_of_poles([(2, 2), (3, 1), (5, 5)])
    np.testing.assert_allclose(np.sort_complex(np.roots(_axis_product(g))),
                               np.sort_complex([-2 - 2j, -2 + 2j, -3 - 1j, -3 + 1j,
                                                -5 - 5j, -5 + 5j]), atol=1e-9)
    np.testing.assert_allclose(POLY.evaluate(g[None, :])[0], _axis_product(g), rtol=1e-12)


# -- the Fig. 2 box search on several centres -----------------------------------------------
CENTRES = {
    "eq16": np.full(6, 0.00125),
    "paper poles": _gains_of_poles([(2, 2), (2, 2), (2, 2)]),
    "mixed": _gains_of_poles([(1, 0.5), (4, 3), (8, 1)]),
    "fast yaw": _gains_of_poles([(3, 3), (3, 3), (12, 6)]),
    "slow": _gains_of_poles([(0.5, 0.2), (0.7, 0.1), (0.6, 0.6)]),
}


@pytest.mark.parametrize("name", sorted(CENTRES))
@pytest.mark.parametrize("sigma", [0.0, -0.25])
def test_box_search_returns_the_largest_box_kharitonov_passes(name: str, sigma: float) -> None:
    c = CENTRES[name]
    if sigma and not _kharitonov_stable(c, c, sigma):
        pytest.skip("this centre's poles are not left of the shifted line")
    res = box_search(POLY, c, start=0.9, sigma=sigma)
    assert res.half_width > 0
    np.testing.assert_allclose(res.lo, c * (1 - res.half_width), rtol=1e-12)
    np.testing.assert_allclose(res.hi, c * (1 + res.half_width), rtol=1e-12)
    assert _kharitonov_stable(res.lo, res.hi, sigma)  # what it returns passes...
    w = 1.01 * res.half_width  # ...and is the largest, to its 1e-3 tolerance
    assert not _kharitonov_stable(c * (1 - w), c * (1 + w), sigma)


# -- PX4's MC_*RATE_K != 1 -----------------------------------------------------------------
def _torque_from_cascade(params: dict[str, float], angle_err: tuple[float, float, float],
                         rate: tuple[float, float, float]) -> np.ndarray:
    """What the simulated PX4 vehicle commands (N m) for these parameters: its cascade."""
    names = AXIS_NAMES["px4"]
    g = CascadeGains(tuple(params[a] for a, _ in names), tuple(params[p + "P"] for _, p in names),
                     (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                     tuple(params[p + "K"] for _, p in names))  # type: ignore[arg-type]
    u = Cascade().update(g, angle_err, rate, 0.004)
    return np.array(u) * np.array(AF.max_torque_nm)


@pytest.mark.parametrize("rate_k", [0.5, 2.0, 3.7])
def test_rate_k_is_honoured_by_the_mapping_as_by_the_vehicle(rate_k: float) -> None:
    k = GainStructure.paper().matrix(_gains_of_poles([(2, 2), (3, 1), (5, 5)]))
    params = k_to_params(k, AF, "px4")
    for _, prefix in AXIS_NAMES["px4"]:
        params[prefix + "K"] = rate_k  # the vehicle multiplies P (and I, D) by K
    k_back = params_to_k(params, AF, "px4")
    # by hand: the rate loop's gain is K x P, so k_rate and k_angle = P_angle k_rate scale by K
    np.testing.assert_allclose(k_back, rate_k * k, rtol=1e-12)
    # the reference: u = -K x from params_to_k, against the vehicle's cascade, small errors
    x = np.array([0.02, -0.1, -0.04, 0.05, 0.01, 0.2])  # phi, p, theta, q, psi, r
    want = _torque_from_cascade(params, (-x[0], -x[2], -x[4]), (x[1], x[3], x[5]))
    np.testing.assert_allclose(AF.arm_m * -(k_back @ x), want, rtol=1e-9)


def test_upload_guard_sees_rate_k(loaded_design) -> None:  # type: ignore[no-untyped-def]
    params = k_to_params(loaded_design.k, AF, "px4")
    assert check_against_design(params, loaded_design, "px4") == []
    doubled = dict(params)
    for _, prefix in AXIS_NAMES["px4"]:
        doubled[prefix + "K"] = 2.0  # the vehicle would fly twice the rate gains
    problems = check_against_design(doubled, loaded_design, "px4")
    assert len([p for p in problems if "outside the certified box" in p]) == 6
    compensated = dict(doubled)
    for _, prefix in AXIS_NAMES["px4"]:
        compensated[prefix + "P"] = params[prefix + "P"] / 2.0  # K x P as designed
    assert check_against_design(compensated, loaded_design, "px4") == []


def test_upload_guard_refuses_a_failed_certificate(loaded_design) -> None:  # type: ignore[no-untyped-def]
    """A design document records a failed certificate (``mavquad design`` writes it, exit 1):
    its exact gains, inside its box, are still refused, first for the certificate, and the
    box is not called certified."""
    import copy

    from mavquad.design import design_from_dict

    params = k_to_params(loaded_design.k, AF, "px4")
    doc = copy.deepcopy(loaded_design.doc)
    doc["certificate"]["passed"] = False
    doc["certificate"]["reason"] = "the disks tightened by the margin are empty"
    failed = design_from_dict(doc)
    assert check_against_design(params, failed, "px4") == [
        "the design's certificate FAILED (the disks tightened by the margin are empty): no "
        "gains of it are guaranteed to keep its promise"]
    doubled = dict(params)
    for _, prefix in AXIS_NAMES["px4"]:
        doubled[prefix + "K"] = 2.0
    problems = check_against_design(doubled, failed, "px4")
    assert problems[0].startswith("the design's certificate FAILED")
    assert len([p for p in problems if "outside the design's box (not certified)" in p]) == 6
    assert not [p for p in problems if "certified box" in p]


# -- a retention spec where gamma, not the radius, binds -----------------------------------
#: Roll retained at -2 +- 2i within 1.5 rad/s; pitch (-3.2 +- 8i) and yaw (-8 +- 1i) are
#: residues, gamma -3: widening the box slows the pitch pair, whose real part is
#: -b k_rate (1 - w) / 2 = -3.2 (1 - w) at the slow vertex, so gamma binds at w = 1 - 3/3.2.
GAMMA_SPEC = DesignSpec(AF, desired=(-2 + 2j, -2 - 2j), gamma=-3.0, radius=1.5,
                        uncertainty=UncertaintySet(q_bounds=((0.0, 0.0), (0.0, 0.0))))
GAMMA_GAINS = _gains_of_poles([(2, 2), (3.2, 8), (8, 1)])
W_GAMMA = 1 - 3.0 / 3.2


def _pitch_worst_real(w: float) -> float:
    """The largest real part of the pitch poles over the box's four pitch vertices."""
    worst = -np.inf
    for sa, sc in itertools.product([-1, 1], repeat=2):
        a = B[1] * GAMMA_GAINS[3] * (1 + sa * w)
        c = B[1] * GAMMA_GAINS[2] * (1 + sc * w)
        disc = a * a - 4 * c
        re = -a / 2 if disc < 0 else (-a + np.sqrt(disc)) / 2
        worst = max(worst, re)
    return float(worst)


def test_gamma_binds_the_vertex_box() -> None:
    assert _pitch_worst_real(W_GAMMA) == pytest.approx(-3.0, abs=1e-12)
    gains = dict(zip(GainStructure.paper().names, GAMMA_GAINS, strict=True))
    w = vertex_half_width(GAMMA_SPEC, gains)
    assert w == pytest.approx(W_GAMMA, rel=2e-3)
    # the radius does not bind there: with gamma moved to -2, the box grows past twice as wide
    loose = DesignSpec(AF, desired=GAMMA_SPEC.desired, gamma=-2.0, radius=1.5,
                       uncertainty=GAMMA_SPEC.uncertainty)
    assert vertex_half_width(loose, gains) > 2 * W_GAMMA
    assert not vertex_box_ok(GAMMA_SPEC, gains, dict.fromkeys(gains, 1.05 * W_GAMMA))


def test_certificate_refuses_a_box_whose_residue_crosses_gamma_by_a_little() -> None:
    lo_ok, hi_ok = GAMMA_GAINS * (1 - 0.5 * W_GAMMA), GAMMA_GAINS * (1 + 0.5 * W_GAMMA)
    good = certify_box(POLY, lo_ok, hi_ok, nominal=GAMMA_GAINS, desired=GAMMA_SPEC.desired,
                       radius=1.5, gamma=-3.0)
    assert good.passed, good.reason
    w = 0.1  # a member's pitch poles at -2.88: right of gamma by 0.12 rad/s only
    assert -3.0 < _pitch_worst_real(w) < -2.8
    bad = certify_box(POLY, GAMMA_GAINS * (1 - w), GAMMA_GAINS * (1 + w), nominal=GAMMA_GAINS,
                      desired=GAMMA_SPEC.desired, radius=1.5, gamma=-3.0)
    assert not bad.passed


# -- interval families whose coefficients are not monotone in the gains ----------------------
def _vertex_range(lo: np.ndarray, hi: np.ndarray, q_bounds: np.ndarray | None,
                  model: str | None) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient ranges over the box from LAPACK: np.poly(A(q) - B K) at every vertex."""
    st = GainStructure.paper()
    bm = input_matrix(B)
    qs = ([np.zeros(2)] if q_bounds is None else
          [np.array(v) for v in itertools.product(*q_bounds)])
    unc = None if model is None else UncertaintySet(model, tuple(map(tuple, q_bounds)))  # type: ignore[arg-type]
    rows = []
    for bits in itertools.product([False, True], repeat=6):
        km = st.matrix(np.where(bits, hi, lo))
        for q in qs:
            a = nominal_a() if unc is None else unc.a_of_q(q)
            rows.append(np.poly(a - bm @ km))
    r = np.array(rows)
    return r.min(axis=0), r.max(axis=0)


def test_interval_of_a_box_across_zero_gains() -> None:
    lo = np.array([-0.001, 0.002, 0.0005, -0.0005, 0.001, 0.0002])
    hi = np.array([0.002, 0.004, 0.0015, 0.0015, 0.003, 0.0009])
    iv = family_interval(POLY, lo, hi)
    want_lo, want_hi = _vertex_range(lo, hi, None, None)
    np.testing.assert_allclose(iv.lo, want_lo, rtol=1e-9, atol=1e-9 * np.abs(want_lo).max())
    np.testing.assert_allclose(iv.hi, want_hi, rtol=1e-9, atol=1e-9 * np.abs(want_hi).max())
    # not monotone: the corners lo and hi do not give the range
    corners = POLY.evaluate(np.vstack([lo, hi]))
    assert np.any(corners.min(axis=0) > iv.lo + 1e-6 * np.abs(iv.lo).max())


def test_interval_of_a_gyro_family_over_q() -> None:
    poly = closed_loop_polynomial(b=B, uncertainty="gyro")
    c = _gains_of_poles([(2, 2), (2, 2), (2, 2)])
    lo, hi = 0.8 * c, 1.2 * c
    qb = np.array([[-20.0, 20.0], [-20.0, 20.0]])  # large enough to flip a coefficient's slope
    iv = family_interval(poly, lo, hi, q_bounds=qb)
    want_lo, want_hi = _vertex_range(lo, hi, qb, "gyro")
    scale = np.abs(want_hi).max()
    np.testing.assert_allclose(iv.lo, want_lo, rtol=1e-9, atol=1e-9 * scale)
    np.testing.assert_allclose(iv.hi, want_hi, rtol=1e-9, atol=1e-9 * scale)
    corners = poly.evaluate(np.vstack([lo, hi]), np.vstack([qb[:, 0], qb[:, 1]]))
    assert np.any(corners.min(axis=0) > iv.lo + 1e-9 * scale)  # not monotone in (k, q)
    # and the Kharitonov verdict on it agrees with the one built here when q is zero-width
    assert kharitonov_test(POLY, lo, hi).stable == _kharitonov_stable(lo, hi)


# -- golden numbers, paired with an independent computation -------------------------------
def test_paper_fixed_roll_gains_residue_from_the_quadratic_formula() -> None:
    """-2.0216 (test_retention, test_cli, the audit's -2.021564): the roll axis of (20),
    s^2 + b1 k2 s + b1 k1 with k1 = 0.005, k2 = 0.003, by the quadratic formula."""
    a, c = B[0] * 0.003, B[0] * 0.005
    slow = (-a + np.sqrt(a * a - 4 * c)) / 2
    assert slow == pytest.approx(-2.021564, abs=1e-6)
    assert f"{slow:.4f}" == "-2.0216"


# -- survivors of `make mutate` (docs/develop.md, "Mutation testing"), killed -----------------
def test_box_search_when_even_the_centre_fails() -> None:
    c = _gains_of_poles([(2, 2), (2, 2), (2, 2)])
    c[1] = -c[1]  # roll's rate gain negative: the centre itself is unstable
    assert not _kharitonov_stable(c, c)
    res = box_search(POLY, c, start=0.5)
    assert res.half_width == 0.0
    np.testing.assert_array_equal(res.centre, c)
    np.testing.assert_array_equal(res.lo, c)
    np.testing.assert_array_equal(res.hi, c)
    assert res.history[-1] == (0.0, False)
    assert res.iterations == len(res.history) > 1


def test_box_search_that_passes_at_its_start_grows_to_the_largest() -> None:
    c = CENTRES["mixed"]
    res = box_search(POLY, c, start=1e-4)
    assert res.history[0] == (1e-4, True)
    assert _kharitonov_stable(res.lo, res.hi)
    w = 1.01 * res.half_width
    assert not _kharitonov_stable(c * (1 - w), c * (1 + w))
    assert res.half_width == pytest.approx(box_search(POLY, c, start=0.9).half_width, rel=2e-3)


def test_box_search_with_absolute_widths() -> None:
    c = CENTRES["eq16"]
    res = box_search(POLY, c, start=1e-3, relative=False)
    np.testing.assert_allclose(res.hi - res.lo, 2 * res.half_width, rtol=1e-12)
    assert _kharitonov_stable(res.lo, res.hi)
    w = 1.01 * res.half_width
    assert not _kharitonov_stable(c - w, c + w)


def test_box_search_takes_the_q_box_into_account() -> None:
    poly = closed_loop_polynomial(b=B, uncertainty="gyro")
    c = CENTRES["paper poles"]
    qb = [[-0.6, 0.6], [-0.6, 0.6]]
    res = box_search(poly, c, start=0.9, q_bounds=qb)
    assert kharitonov_test(poly, res.lo, res.hi, qb).stable
    w = 1.01 * res.half_width
    assert not kharitonov_test(poly, c * (1 - w), c * (1 + w), qb).stable


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_k_to_params_writes_exactly_the_cascade_it_maps_to(flavor: str) -> None:
    k = GainStructure.paper().matrix(CENTRES["mixed"])
    got = k_to_params(k, AF, flavor)  # type: ignore[arg-type]
    want: dict[str, float] = {}
    for i, (angle, prefix) in enumerate(AXIS_NAMES[flavor]):
        k_angle, k_rate = k[i, 2 * i], k[i, 2 * i + 1]
        want[angle] = k_angle / k_rate  # the docstring's formulas, by hand
        want[prefix + "P"] = AF.arm_m * k_rate / AF.max_torque_nm[i]
        want[prefix + "I"] = 0.0 if flavor == "px4" else 0.01  # ArduPilot's documented minimum
        want[prefix + "D"] = 0.0
        want[prefix + "FF"] = 0.0
        if flavor == "px4":
            want[prefix + "K"] = 1.0
    assert list(got) == list(want)
    for name, value in want.items():
        assert got[name] == pytest.approx(value, rel=1e-12, abs=0.0), name
        assert type(got[name]) is float, name


def test_k_to_params_refuses_what_has_no_cascade() -> None:
    k = GainStructure.paper().matrix(CENTRES["mixed"])
    with pytest.raises(ValueError, match=r"^K must be 3x6, got \(6,\)$"):
        k_to_params(CENTRES["mixed"], AF, "px4")
    zero = k.copy()
    zero[1, 3] = 0.0
    with pytest.raises(ValueError, match=r"^pitch axis: k_rate = 0.0 has no cascade equivalent "
                                         r"\(the rate gain must be positive\)$"):
        k_to_params(zero, AF, "px4")


def test_params_to_k_defaults_and_flavors() -> None:
    k = GainStructure.paper().matrix(CENTRES["mixed"])
    px4 = k_to_params(k, AF, "px4")
    no_k = {n: v for n, v in px4.items() if not n.endswith("RATE_K")}
    np.testing.assert_allclose(params_to_k(no_k, AF, "px4"), k, rtol=1e-12)  # K absent: 1
    ap = k_to_params(k, AF, "ardupilot")
    stray = dict(ap, **{prefix + "K": 2.0 for _, prefix in AXIS_NAMES["ardupilot"]})
    np.testing.assert_allclose(params_to_k(stray, AF, "ardupilot"), k, rtol=1e-12)  # no K there


def test_shift_coefficients_of_integers_and_by_zero() -> None:
    from mavquad.kharitonov import shift_coefficients

    np.testing.assert_allclose(shift_coefficients([1, 4, 8], -1.5), _shift(np.array([1.0, 4, 8]),
                                                                            -1.5), rtol=1e-15)
    np.testing.assert_array_equal(shift_coefficients([1.0, 4.0, 8.0], 0.0), [1.0, 4.0, 8.0])
    c = _axis_product(CENTRES["fast yaw"])
    np.testing.assert_allclose(shift_coefficients(c, -0.7), _shift(c, -0.7), rtol=1e-12)
