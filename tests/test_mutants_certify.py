"""Tests written against the mutants of ``mavquad/certify.py`` that survived its fast tests
(#17, ``make mutate MODULE=mavquad/certify.py``): the zero-exclusion certificate on
families written by hand (their roots known), with the Fujiwara bound computed here from
its textbook form, 2 max(|a_1|, |a_2|^(1/2), ..., |a_n / 2|^(1/n)) for a monic polynomial.
"""

from __future__ import annotations

import numpy as np
import pytest

from mavquad.certify import certify_coefficients

DESIRED, RADIUS, GAMMA = [-2.0], 0.5, -3.0


def _fujiwara(coeffs: list[float]) -> float:
    a = np.abs(np.asarray(coeffs, dtype=float))
    n = a.size - 1
    return 2 * max([a[k] ** (1 / k) for k in range(1, n)] + [(a[n] / 2) ** (1 / n)])


def test_a_family_whose_roots_are_clear_of_the_boundary_passes() -> None:
    fam = [1.0, 7.0, 10.0]  # roots -2 (the disk's centre) and -5 (left of gamma)
    res = certify_coefficients([fam], fam, DESIRED, RADIUS, GAMMA)
    assert res.passed is True
    assert res.reason == ""
    assert res.segments > 0
    assert res.min_margin > 1.0
    assert res.vertices == 1
    assert _fujiwara(fam) == 14.0  # 2 x max(7, sqrt(10 / 2))
    assert res.root_bound == pytest.approx(14.0 * 1.001 + 1e-9, rel=1e-12)
    assert np.all(np.abs(np.roots(fam)) <= res.root_bound)


@pytest.mark.parametrize(("verts", "where"), [
    ([np.poly([-2.0, -3.0])], -3.0),  # a root on the gamma line
    ([np.poly([-2.0, -5.0]), np.poly([-2.0, -2.2])], -2.5),  # a member's root crosses -2.5
])
def test_a_family_with_a_root_on_the_boundary_fails(verts: list[np.ndarray],
                                                    where: float) -> None:
    res = certify_coefficients(verts, None, DESIRED, RADIUS, GAMMA)
    assert res.passed is False
    head = "a root lies on or within 1e-09 of the boundary near s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    assert abs(s - where) < 1e-6  # where the root is, by construction
    assert res.segments > 0
    assert 1.0 <= res.min_margin < np.inf
    assert res.vertices == len(verts)
    bound = max(_fujiwara(list(np.abs(np.array(verts)).max(axis=0))), 0.0)
    assert res.root_bound == pytest.approx(bound * 1.001 + 1e-9, rel=1e-12)


@pytest.mark.parametrize(("nominal", "reason"), [
    ([1.0, 4.0, 4.0], "nominal member has 2 roots within 0.5 of desired pole -2+0j"),
    (np.poly([-2.0, -2.9]), "nominal residue pole -2.9 is not left of the gamma line -3.0"),
])
def test_a_nominal_member_with_wrong_root_counts_fails_before_any_segment(
        nominal: list[float], reason: str) -> None:
    fam = [1.0, 7.0, 10.0]
    res = certify_coefficients([fam, fam], nominal, DESIRED, RADIUS, GAMMA)
    assert res.passed is False
    assert res.reason == reason
    assert res.segments == 0
    assert res.min_margin == 0.0
    assert res.root_bound == pytest.approx(14.0 * 1.001 + 1e-9, rel=1e-12)
    assert res.vertices == 2


def test_the_root_bound_is_fujiwaras_on_a_cubic_whose_last_term_dominates() -> None:
    fam = [1.0, 1.0, 6.25, 54.0]  # 2 x max(1, 6.25^(1/2), (54 / 2)^(1/3)) = 2 x 3 = 6
    assert _fujiwara(fam) == pytest.approx(6.0, rel=1e-15)
    res = certify_coefficients([fam], None, DESIRED, RADIUS, GAMMA)
    assert res.root_bound == pytest.approx(6.0 * 1.001 + 1e-9, rel=1e-12)
    assert np.all(np.abs(np.roots(fam)) <= res.root_bound)


def test_certify_box_refuses_what_the_mapping_theorem_does_not_cover() -> None:
    import sympy as sp

    from mavquad.airframe import Airframe
    from mavquad.certify import certify_box
    from mavquad.charpoly import ClosedLoopPolynomial, closed_loop_polynomial
    from mavquad.errors import StructureError

    k1, k2 = sp.symbols("k1 k2", real=True)
    square = ClosedLoopPolynomial((sp.Integer(1), k1 + k2, k1 ** 2), (k1, k2), (),
                                  lambda *a: [np.ones_like(a[0]), a[0] + a[1], a[0] ** 2])
    with pytest.raises(StructureError, match=r"^coefficients are not multiaffine in \(k, q\); "
                                             r"the mapping theorem does not apply$"):
        certify_box(square, [1.0, 1.0], [2.0, 2.0], nominal=[1.5, 1.5], desired=[-2.0],
                    radius=0.5, gamma=-3.0)
    gyro = closed_loop_polynomial(b=Airframe.paper().b(), uncertainty="gyro")
    g = np.full(6, 0.002)
    with pytest.raises(StructureError,
                       match=r"^polynomial depends on q but no q bounds were given$"):
        certify_box(gyro, 0.9 * g, 1.1 * g, nominal=g, desired=[-2.0], radius=0.5,
                    gamma=-3.0)


def test_certify_box_checks_the_nominal_members_counts_with_q_too() -> None:
    from mavquad.airframe import Airframe
    from mavquad.certify import certify_box
    from mavquad.charpoly import closed_loop_polynomial

    b = Airframe.paper().b()
    gyro = closed_loop_polynomial(b=b, uncertainty="gyro")
    # roll at -2 +- 2i (retained); pitch at -1 and -6: a residue right of gamma -3; yaw -5, -7
    g = np.array([8 / b[0], 4 / b[0], 6 / b[1], 7 / b[1], 35 / b[2], 12 / b[2]])
    res = certify_box(gyro, 0.999 * g, 1.001 * g, nominal=g, desired=[-2 + 2j, -2 - 2j],
                      radius=0.5, gamma=-3.0, q_bounds=[[-1e-3, 1e-3], [-1e-3, 1e-3]])
    assert res.passed is False
    assert res.reason.startswith("nominal residue pole -1")
    assert res.reason.endswith("is not left of the gamma line -3.0")
    assert res.segments == 0


# -- second round (the survivors of the re-run on 2026-12-16) ------------------------------

def _line_pieces(bound: float, desired: list[complex], radius: float, gamma: float
                 ) -> list[tuple[float, float]]:
    """The gamma line's 256 equal pieces of [-bound, bound] (imaginary part, rad/s), minus the
    open chords that the disks cut from it (a disk that only touches the line cuts nothing)."""
    edges = np.linspace(-bound, bound, 257)
    pieces = list(zip(edges[:-1], edges[1:], strict=True))
    for d in desired:
        dx = abs(d.real - gamma)
        if dx >= radius:
            continue
        lo, hi = d.imag - np.sqrt(radius ** 2 - dx ** 2), d.imag + np.sqrt(radius ** 2 - dx ** 2)
        out = []
        for a, b in pieces:
            out += [(a, min(b, lo))] if a < lo else []
            out += [(max(a, hi), b)] if b > hi else []
        pieces = out
    return pieces


def _g_samples(bound: float, desired: list[complex], radius: float, gamma: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Mid-points of G's initial segments and their half arc lengths: each circle in 64 equal
    arcs from angle 0, then the line's pieces (the layout the module docstring states)."""
    t = (np.arange(64) + 0.5) * 2 * np.pi / 64
    s = [d + radius * np.exp(1j * t) for d in desired]
    arc = [np.full(64, radius * np.pi / 64) for _ in desired]
    pieces = np.array(_line_pieces(bound, desired, radius, gamma))
    s.append(gamma + 1j * pieces.mean(axis=1))
    arc.append(0.5 * (pieces[:, 1] - pieces[:, 0]))
    return np.concatenate(s), np.concatenate(arc)


@pytest.mark.parametrize("desired", [
    [-2.0, -3.0 + 1.0j],  # two disks, the second across the gamma line, off the real axis
    [-2.5 + 0.3j],  # a disk that touches the gamma line at one point
    [],  # no disk: gamma stability alone
])
def test_every_first_segment_accepted_with_the_documented_lipschitz_margin(
        desired: list[complex]) -> None:
    """(s + 20)^3 is far from G: every first segment is accepted, so ``segments`` is their
    count and ``min_margin`` the smallest |p(s0)| / (h L(|s0| + h)) over them, with
    L(r) = sum k A_k r^(k-1) the derivative of the majorant sum A_k r^k (``np.polyder``)."""
    fam = np.poly([-20.0] * 3)  # 1, 60, 1200, 8000
    bound = _fujiwara(list(fam)) * 1.001 + 1e-9  # 2 x 60, widened as the module does
    s, arc = _g_samples(bound, desired, 0.5, -3.0)
    lip = np.polyval(np.polyder(np.abs(fam)), np.abs(s) + arc)
    ratio = np.abs(np.polyval(fam, s)) / (arc * lip)
    assert np.all(ratio > 1.0)
    res = certify_coefficients([fam], None, desired, 0.5, -3.0)
    assert res.passed is True
    assert res.segments == s.size == 64 * len(desired) + 256
    assert res.min_margin == pytest.approx(float(ratio.min()), rel=1e-9)
    assert res.root_bound == pytest.approx(bound, rel=1e-12)


@pytest.mark.parametrize("gamma", [-3.0, -0.5])
def test_a_root_on_the_line_is_chased_to_the_floor_as_derived_by_hand(gamma: float) -> None:
    """p(s) = s - gamma: on the line |p(gamma + i t)| = |t| and L = 1, so a segment is
    accepted iff |t_mid| > half. The 256 pieces meet at t = 0 (the root): the two beside it
    are refused, and each of their halves next to the root is refused again (|t| = half),
    the outer one accepted at 3 half-widths (``min_margin`` 3). Refinement ends at the first
    level j where the half-width h0 / 2^j drops below 1e-9 max(1, |s|): 4 segments a level."""
    fam = [1.0, -gamma]
    bound = abs(gamma) * 1.001 + 1e-9  # Fujiwara: 2 |gamma| / 2
    h0 = bound / 256
    s_abs = abs(gamma)  # |gamma + i h| to far below 1e-9
    j = 0
    while not h0 / 2 ** j < 1e-9 * max(1.0, s_abs):
        j += 1
    res = certify_coefficients([fam], None, DESIRED, 0.5, gamma)
    assert res.passed is False
    head = "a root lies on or within 1e-09 of the boundary near s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    assert s.real == gamma
    assert abs(s.imag) == pytest.approx(h0 / 2 ** j, rel=1e-5)  # the refused half, not 3 h
    assert res.segments == 64 + 256 + 4 * j
    assert res.min_margin == pytest.approx(3.0, rel=1e-9)


def test_a_box_whose_value_set_holds_zero_on_the_circle_names_a_member_root() -> None:
    """s^2 + a s + b over a in [3, 5], b in [3, 7]: every s = x + iy with -2x in [3, 5] and
    |s|^2 in [3, 7] is a root of a member, and many circle samples are such points."""
    verts = [[1.0, a, b] for a in (3.0, 5.0) for b in (3.0, 7.0)]
    res = certify_coefficients(verts, None, DESIRED, RADIUS, GAMMA)
    assert res.passed is False
    head = "zero may lie in the value set at s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    assert abs(s - DESIRED[0]) == pytest.approx(RADIUS, rel=1e-5)  # a point of the circle
    assert 3.0 <= -2 * s.real <= 5.0  # and a root of the member a = -2 Re s, b = |s|^2
    assert 3.0 <= abs(s) ** 2 <= 7.0
    assert res.segments == 0  # found among the first samples, before any was accepted
    assert res.min_margin == np.inf
    assert res.root_bound == pytest.approx(_fujiwara([1.0, 5.0, 7.0]) * 1.001 + 1e-9,
                                           rel=1e-12)
    assert res.vertices == 4


def test_a_hopeless_lipschitz_bound_exhausts_the_refinement_budget() -> None:
    """(s + 2)^20 has all roots at the disk's centre, but its coefficients (C(20, k) 2^k)
    make L so large that no segment near the disk is accepted before the budget of 200,000:
    the answer is "inconclusive", not a pass. The last level refused would have doubled,
    so more than a third of the budget was checked."""
    from math import comb

    fam = [comb(20, k) * 2.0 ** k for k in range(21)]
    np.testing.assert_allclose(fam, np.poly([-2.0] * 20), rtol=1e-12)
    res = certify_coefficients([fam], None, DESIRED, RADIUS, GAMMA)
    assert res.passed is False
    assert res.reason == ("inconclusive: boundary refinement budget (200000 segments) "
                          "exhausted")
    assert 200_000 / 3 < res.segments <= 200_000
    assert 1.0 < res.min_margin < np.inf  # far parts of the line were accepted
    assert res.root_bound == pytest.approx(_fujiwara(fam) * 1.001 + 1e-9, rel=1e-12)
    assert res.vertices == 1


@pytest.mark.parametrize(("roots", "reason"), [
    # a root exactly on the circle is not inside the disk
    ([-2.5, -5.0], "nominal member has 0 roots within 0.5 of desired pole -2+0j"),
    # ... and counts as a residue: on the circle it is right of the gamma line
    ([-2.0, -1.5], "nominal residue pole -1.5 is not left of the gamma line -3.0"),
    # a residue exactly on the gamma line (here -4) is not left of it
    ([-2.0, -4.0], "nominal residue pole -4 is not left of the gamma line -4.0"),
])
def test_nominal_roots_exactly_on_the_circle_or_the_line(roots: list[float],
                                                          reason: str) -> None:
    nominal = np.poly(roots)
    assert sorted(np.roots(nominal).real) == sorted(roots)  # np.roots finds them exactly
    gamma = -4.0 if -4.0 in roots else GAMMA
    fam = [1.0, 7.0, 10.0]
    res = certify_coefficients([fam], nominal, DESIRED, RADIUS, gamma)
    assert res.passed is False
    assert res.reason == reason


def test_overlapping_disks_sharing_one_root_leave_too_many_residues() -> None:
    """Disks at -2 and -2.2 (radius 0.5, overlapping, against the stated precondition) each
    hold the root -2.1: two of the three roots are left for one residue slot."""
    nominal = np.poly([-2.1, -5.0, -6.0])
    res = certify_coefficients([nominal], nominal, [-2.0, -2.2], 0.5, -3.0)
    assert res.passed is False
    assert res.reason == "nominal residue roots fall inside a retention disk"


def test_certify_box_uses_the_q_nominal_it_is_given() -> None:
    """p = s^2 + k s + (5 + 4 q1) (q2 absent) over k in [5.9, 6.1], q in [0, 2] x [0, 0]:
    at q1 = 0, k = 6 the roots are -1 and -5 (the counts hold for a disk at -1 and gamma -3);
    at the q box's centre q1 = 1 they are -3, -3 (the quadratic formula): no root in the disk."""
    import sympy as sp

    from mavquad.certify import certify_box
    from mavquad.charpoly import ClosedLoopPolynomial

    k, q1, q2 = sp.symbols("k q1 q2", real=True)
    poly = ClosedLoopPolynomial((sp.Integer(1), k, 5 + 4 * q1), (k,), (q1, q2),
                                lambda kk, a, b: [np.ones_like(kk), kk, 5 + 4 * a + 0 * b])
    for q1v, want in [(0.0, (-1.0, -5.0)), (1.0, (-3.0, -3.0))]:
        disc = 36 - 4 * (5 + 4 * q1v)
        assert sorted(((-6 + np.sqrt(disc)) / 2, (-6 - np.sqrt(disc)) / 2)) == sorted(want)
    kw = dict(nominal=[6.0], desired=[-1.0], radius=0.5, gamma=-3.0,
              q_bounds=[[0.0, 2.0], [0.0, 0.0]])
    at_centre = certify_box(poly, [5.9], [6.1], **kw)  # type: ignore[arg-type]
    assert at_centre.reason == "nominal member has 0 roots within 0.5 of desired pole -1+0j"
    given = certify_box(poly, [5.9], [6.1], q_nominal=[0.0, 0.0], **kw)  # type: ignore[arg-type]
    assert given.passed is False  # the counts held, but q1 near 2 puts roots on the line:
    head = "zero may lie in the value set at s = "
    assert given.reason.startswith(head)
    s = complex(given.reason[len(head):].replace("i", "j"))
    assert s.real == pytest.approx(-3.0, abs=1e-12)  # on the gamma line, a root of the
    assert 5.9 <= -2 * s.real <= 6.1  # member k = -2 Re s, 5 + 4 q1 = |s|^2
    assert 0.0 <= (abs(s) ** 2 - 5) / 4 <= 2.0


def test_to_dict_holds_every_field() -> None:
    fam = [1.0, 7.0, 10.0]
    res = certify_coefficients([fam], fam, DESIRED, RADIUS, GAMMA)
    from mavquad.certify import CONDITION

    assert res.to_dict() == {"passed": True, "reason": "", "segments": res.segments,
                             "min_margin": res.min_margin, "root_bound": res.root_bound,
                             "vertices": 1, "condition": CONDITION}


def test_the_first_margin_can_sit_on_a_circle() -> None:
    """(s + 1.45)(s + 20)^2: the root -1.45 is 0.05 outside the circle |s + 2| = 0.5, so the
    smallest first-level margin is on the circle (the 64 samples at angles (k + 1/2) 2 pi / 64),
    not on the line; computed as in the test above."""
    fam = np.poly([-1.45, -20.0, -20.0])
    bound = _fujiwara(list(fam)) * 1.001 + 1e-9
    s, arc = _g_samples(bound, [-2.0], 0.5, -3.0)
    ratio = np.abs(np.polyval(fam, s)) / (arc * np.polyval(np.polyder(np.abs(fam)),
                                                              np.abs(s) + arc))
    assert np.all(ratio > 1.0)
    assert int(np.argmin(ratio)) < 64  # on the circle
    res = certify_coefficients([fam], None, [-2.0], 0.5, -3.0)
    assert res.passed is True
    assert res.segments == 64 + 256
    assert res.min_margin == pytest.approx(float(ratio.min()), rel=1e-9)


def test_a_disk_whose_chord_ends_on_piece_edges_leaves_no_empty_piece() -> None:
    """A disk centred on the gamma line whose chord runs exactly from one piece edge to the
    one two pieces up removes those two pieces and nothing else: 256 - 2 line pieces."""
    fam = np.poly([-20.0] * 3)
    bound = _fujiwara(list(fam)) * 1.001 + 1e-9
    edges = np.linspace(-bound, bound, 257)
    for j in range(140, 250):  # find one chord whose ends are exact in floating point
        c, r = 0.5 * (edges[j] + edges[j + 2]), 0.5 * (edges[j + 2] - edges[j])
        if c - np.sqrt(r ** 2) == edges[j] and c + np.sqrt(r ** 2) == edges[j + 2]:
            break
    else:
        pytest.fail("no exact chord found")
    res = certify_coefficients([fam], None, [complex(-3.0, c)], r, -3.0)
    assert res.passed is True
    assert res.segments == 64 + 254


@pytest.mark.parametrize(("desired", "roots", "where"), [
    # chord |t| < sqrt(0.5^2 - 0.2^2) = 0.458: the roots -3 +- 0.47i are on the line, on G
    ([-2.8], [-3 + 0.47j, -3 - 0.47j], -3 + 0.47j),
    # a second disk's circle: root -6.5 on |s + 6| = 0.5
    ([-2.0, -6.0], [-6.5, -10.0], -6.5),
    # a disk off the real axis: its conjugate root -3 - i lies on the line, far from any disk
    # (-3 + i, its centre, is not on G)
    ([-3.0 + 1.0j], [-3 + 1j, -3 - 1j], -3 - 1j),
])
def test_a_root_on_each_part_of_g_is_found(desired: list[complex], roots: list[complex],
                                           where: complex) -> None:
    fam = np.real(np.poly(roots))
    res = certify_coefficients([fam], None, desired, 0.5, -3.0)
    assert res.passed is False
    head = "a root lies on or within 1e-09 of the boundary near s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    either = desired != [-3.0 + 1.0j]  # a conjugate pair on G: either may be named
    assert abs(s - where) < 1e-6 or (either and abs(s - np.conj(where)) < 1e-6)


def test_roots_inside_the_disk_on_the_line_are_not_on_g() -> None:
    """-3 +- 0.4i are on the gamma line but inside the disk |s + 2.8| < 0.5 (distance
    sqrt(0.2^2 + 0.4^2) = 0.447): the chord |t| < 0.458 is not part of G, so nothing fails."""
    fam = np.real(np.poly([-3 + 0.4j, -3 - 0.4j]))
    res = certify_coefficients([fam], None, [-2.8], 0.5, -3.0)
    assert res.passed is True


def test_of_two_roots_on_g_the_one_whose_floor_comes_first_is_named() -> None:
    """Roots -3 (on the line) and -0.3 (on the circle |s + 0.8| = 0.5, |s| < 1): the floor is
    1e-9 |s| on the line and 1e-9 on the circle; halving from the first half-widths
    (bound / 256 on the line, 0.5 pi / 64 on the circle) the line reaches it a level earlier."""
    fam = np.poly([-3.0, -0.3])
    bound = _fujiwara(list(fam)) * 1.001 + 1e-9

    def level(h0: float, floor: float) -> int:
        j = 0
        while not h0 / 2 ** j < floor:
            j += 1
        return j

    assert level(bound / 256, 3e-9) < level(0.5 * np.pi / 64, 1e-9)
    res = certify_coefficients([fam], None, [-0.8], 0.5, -3.0)
    head = "a root lies on or within 1e-09 of the boundary near s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    assert abs(s - (-3.0)) < 1e-6


# -- third round: the exact-equality corners (the survivors left on 2026-12-16) --------------

def test_a_vertex_value_exactly_zero_at_a_line_sample_is_refused_there() -> None:
    """gamma = 0 and no disk: G is the imaginary axis, sampled at the mid-points of 256 equal
    pieces of [-bound, bound]. The second vertex s^2 + 8 s + 1 fixes the bound (Fujiwara:
    2 x 8, widened as the module does); the first, s^2 + t0^2 with t0 the 101st mid-point,
    is exactly 0 at s = i t0 in floating point (Horner: (i t0) (i t0) = -t0^2 + 0i, then
    + t0^2). A value set holding 0 itself is refused at that point, among the first samples,
    and every earlier sample's hull (-t^2 + t0^2 < 0 real and 1 - t^2 + 8 i t, t < 0) is clear
    of 0."""
    bound = 2 * 8.0 * 1.001 + 1e-9
    edges = np.linspace(-bound, bound, 257)
    t0 = 0.5 * (edges[100] + edges[101])
    first = [1.0, 0.0, t0 * t0]
    assert np.polyval(first, 1j * t0) == 0  # exactly, by construction
    assert _fujiwara([1.0, 8.0, t0 * t0]) == 16.0  # 8 dominates sqrt(t0^2 / 2)
    res = certify_coefficients([first, [1.0, 8.0, 1.0]], None, [], 0.5, 0.0)
    assert res.passed is False
    head = "zero may lie in the value set at s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    assert s == pytest.approx(1j * t0, abs=1e-5)  # named where the zero is, not elsewhere
    assert res.segments == 0
    assert res.vertices == 2


def test_exactly_the_budget_of_segments_is_checked_not_refused() -> None:
    """3121 tiny disks far from the line (64 arcs each) and the line's 256 pieces make
    64 x 3121 + 256 = 200,000 first segments: the budget is the segments checked, so this
    many are checked. s + 1 (root bound 1.001, L = 1) clears every one: |s + 1| >= 9 on the
    circles around -10 + 0.01 j i, which is far more than their arcs 0.001 pi / 64, and
    |1 + i t| >= 1 on the line, more than its half-pieces 1.001 / 256."""
    desired = -10.0 + 0.01j * np.arange(3121)
    assert 64 * desired.size + 256 == 200_000
    res = certify_coefficients([[1.0, 1.0]], None, desired, 0.001, 0.0)
    assert res.reason == ""
    assert res.passed is True
    assert res.segments == 200_000


def test_a_half_width_exactly_on_the_floor_is_split_once_more() -> None:
    """s - c with c = d + r on the circle |s - d| = r (angle 0, where two of the 64 arcs
    meet): the arc beside the root is refused at every level (|p| = r sin(t) <= r t = h L)
    and halved. The radius is chosen so that r (pi / 64) / 2^24 is exactly 1e-9 in floating
    point; |s| < 1 there, so the floor is 1e-9 and refinement stops at the first level whose
    half-width is *below* it: level 25, naming the refused point d + r e^(i t) with
    t = (pi / 64) / 2^25, whose imaginary part is r sin t = 5e-10 (level 24's is 1e-9)."""
    h0, k = np.pi / 64, 24
    target = 1e-9 * 2.0 ** k
    r = target / h0
    for _ in range(8):  # the nearest radius whose product with pi / 64 rounds to it
        if r * h0 == target:
            break
        r = np.nextafter(r, np.inf if r * h0 < target else -np.inf)
    assert r * h0 * 2.0 ** -k == 1e-9
    d = -0.75
    c = d + r
    res = certify_coefficients([[1.0, -c]], None, [d], r, 0.0)
    assert res.passed is False
    head = "a root lies on or within 1e-09 of the boundary near s = "
    assert res.reason.startswith(head)
    s = complex(res.reason[len(head):].replace("i", "j"))
    assert s.real == pytest.approx(c, abs=1e-6)
    assert s.imag == pytest.approx(r * np.sin(h0 / 2.0 ** (k + 1)), rel=1e-4)
    assert abs(s) < 1.0
