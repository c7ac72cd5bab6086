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
