"""Tests written against the mutants of ``mavquad/retention.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/retention.py``). References computed here: the one-line
messages a user sees (each rule of the spec at and just past its boundary), the axis
quadratics ``s^2 + b k_rate s + b k_angle`` solved by the quadratic formula, and the
per-axis pole positions written out by hand.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError, InfeasibleDesign
from mavquad.model import UncertaintySet, input_matrix
from mavquad.retention import DesignSpec, plan_axes, retention_margins, vertex_box_ok

AF = Airframe.paper()
B = AF.b()
PAIR = (complex(-2, 2), complex(-2, -2))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"desired": ()}, "give at least one desired pole"),
    ({"desired": (-4, -5, -6, -7, -8, -9, -10), "gamma": -10.0},
     "7 desired poles for a 6th-order plant"),
    ({"desired": (complex(math.nan, 0),)}, "desired pole nan is not finite"),
    ({"desired": (complex(-2, math.inf), complex(-2, -math.inf))},
     "desired pole -2+infi is not finite"),
    ({"desired": (0.0,)},
     "desired pole 0 is not in the open left half plane (real part must be negative)"),
    ({"desired": (complex(-2, 2), complex(-2, -2.5))},
     "desired pole -2+2i has no conjugate -2-2i; complex poles come in pairs"),
    ({"desired": PAIR, "gamma": math.nan}, "gamma line must be finite, got nan"),
    ({"desired": PAIR, "gamma": -1.5},
     "gamma line -1.5 is right of desired pole -2+2i: residue poles would be allowed to be "
     "more dominant than the poles you retain"),
    ({"desired": PAIR, "radius": 0.0}, "radius must be positive, got 0.0"),
    ({"desired": PAIR, "radius": math.nan}, "radius must be positive, got nan"),
    ({"desired": PAIR, "radius": 2.0},  # |(-2+2i) - (-2-2i)| = 4 = 2 x radius: touching
     "desired poles -2+2i and -2-2i are closer than 2 x radius = 4; their disks overlap"),
    ({"desired": PAIR, "fixed": {"k7": 0.1}},
     "unknown gain 'k7' in --fix; gains are k1, k2, k3, k4, k5, k6"),
    ({"desired": PAIR, "fixed": {"k1": math.inf}}, "fixed gain k1=inf is not finite"),
    ({"desired": PAIR, "band_width": 1.0, "band_margin": 1.0},
     "residue band needs band_width > band_margin >= 0"),
    ({"desired": PAIR, "band_margin": -0.1}, "residue band needs band_width > band_margin >= 0"),
])
def test_spec_refuses_in_exactly_one_line(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(DesignInputError) as err:
        DesignSpec(AF, **kwargs)  # type: ignore[arg-type]
    assert str(err.value) == message


def test_spec_accepts_each_rule_at_its_boundary() -> None:
    six = DesignSpec(AF, desired=(-4, -5, -6, -7, -8, -9), gamma=-9.0)  # 6 poles, gamma on one
    assert six.desired == tuple(complex(v) for v in (-4, -5, -6, -7, -8, -9))
    assert all(type(d) is complex for d in six.desired)
    spec = DesignSpec(AF, desired=PAIR, gamma=-2.0, radius=1.99, band_width=0.5,
                      band_margin=0.0, fixed={"k3": 0.01})
    assert spec.band == (-2.5, -2.0)  # (gamma - width, gamma - margin), by hand
    assert spec.free_names == ("k1", "k2", "k4", "k5", "k6")
    np.testing.assert_array_equal(spec.b, B)


def test_retention_margins_takes_each_pole_once_in_the_given_order() -> None:
    # two desired poles both nearest the same pole: the second must take another one
    poles = np.array([[-3.0 + 0j, -3.3, -8, -9, -10, -11],
                      [-2.0 + 2j, -2 - 2j, -3.05, -6, -1.5, -7]])
    shift, res = retention_margins(poles, [-3.05, -3.0])
    # by hand: row 0: -3.05 takes -3 (0.05), -3 then takes -3.3 (0.3); row 1: -3.05 takes
    # itself, -3 then takes -1.5 (1.5, nearer than -2+-2i at sqrt(5)), leaving -2+-2i
    np.testing.assert_allclose(shift, [0.3, 1.5], atol=1e-12)
    np.testing.assert_allclose(res, [-8.0, -2.0], atol=1e-12)
    one_shift, one_res = retention_margins(poles[0], [-3.0])  # a single member, 1-D
    assert one_shift.shape == (1,)
    assert one_shift[0] == 0.0
    assert one_res[0] == -3.3


def _axis_roots(k_angle: float, k_rate: float, b: float) -> set[complex]:
    """Roots of s^2 + b k_rate s + b k_angle, by the quadratic formula, rounded."""
    a, c = b * k_rate, b * k_angle
    disc = complex(a * a - 4 * c) ** 0.5
    return {complex(round(z.real, 9), round(z.imag, 9)) for z in ((-a + disc) / 2,
                                                                  (-a - disc) / 2)}


def test_plans_place_every_axis_where_the_plan_says() -> None:
    spec = DesignSpec(AF, desired=(complex(-2, 2), complex(-2, -2), -3.5), gamma=-4.0)
    plans = plan_axes(spec)
    assert plans
    seen_pair = seen_real = False
    for assignment in plans:
        assert len(assignment) == 3
        for i, axis_plans in enumerate(assignment):
            for p in axis_plans:
                roots = _axis_roots(p.k_angle, p.k_rate, B[i])
                want = {complex(round(z.real, 9), round(z.imag, 9))
                        for z in (*p.retained, *p.residues)}
                assert roots == want, (i, p)
                assert all(z.real < spec.gamma for z in p.residues)
                assert all(abs(z - d) > spec.radius for z in p.residues for d in spec.desired)
                seen_pair |= len(p.retained) == 2
                seen_real |= p.retained == (complex(-3.5),)
    assert seen_pair
    assert seen_real


def test_fixed_gains_that_cannot_retain_a_pair_say_what_they_would_need() -> None:
    # roll fixed; every assignment giving roll the pair fails, and roll's residues of the
    # others sit at the fixed quadratic's roots -b k2 / 2 +- ...: right of gamma -10
    fixed = {"k1": 0.005, "k2": 0.003}
    spec = DesignSpec(AF, desired=PAIR, gamma=-10.0, fixed=fixed)
    with pytest.raises(InfeasibleDesign) as err:
        plan_axes(spec)
    text = str(err.value)
    assert text.startswith("no gains retain the desired poles with every residue pole left "
                           "of gamma -10: ")
    need_angle, need_rate = 8.0 / B[0], 4.0 / B[0]  # (s+2)^2 + 4 = s^2 + 4 s + 8
    assert (f"roll axis: fixed gains cannot retain -2-2i and -2+2i (they need "
            f"k_angle={need_angle:.6g}, k_rate={need_rate:.6g})") in text
    slow = (-B[0] * 0.003 + math.sqrt((B[0] * 0.003) ** 2 - 4 * B[0] * 0.005)) / 2
    assert (f"roll axis: residue pole {slow:.4f} is not left of the gamma line -10 "
            "(set by fixed gains)") in text


def _gains_of(pairs: list[tuple[complex, complex]]) -> dict[str, float]:
    """Gains placing each axis' two poles: k_rate = -(p1 + p2) / b, k_angle = p1 p2 / b."""
    out = {}
    for i, (p1, p2) in enumerate(pairs):
        out[f"k{2 * i + 1}"] = float((p1 * p2).real / B[i])
        out[f"k{2 * i + 2}"] = float(-(p1 + p2).real / B[i])
    return out


def _brute_force_box_ok(spec: DesignSpec, gains: dict[str, float], rel: dict[str, float],
                        q_points: np.ndarray) -> bool:
    """Every vertex of the gain box x every q point, judged from LAPACK's eigenvalues with a
    nearest-pole matching written here."""
    names = [f"k{i}" for i in range(1, 7)]
    centre = np.array([gains[n] for n in names])
    half = np.array([rel.get(n, 0.0) for n in names]) * np.abs(centre)
    bm = input_matrix(B)
    for bits in itertools.product([-1.0, 1.0], repeat=6):
        g = centre + np.array(bits) * half
        k = np.zeros((3, 6))
        for i in range(3):
            k[i, 2 * i], k[i, 2 * i + 1] = g[2 * i], g[2 * i + 1]
        for q in q_points:
            poles = list(np.linalg.eigvals(spec.uncertainty.a_of_q(q) - bm @ k))
            for d in spec.desired:
                j = min(range(len(poles)), key=lambda i: abs(poles[i] - d))
                if abs(poles[j] - d) >= spec.radius:
                    return False
                poles.pop(j)
            if max(p.real for p in poles) >= spec.gamma:
                return False
    return True


def test_vertex_box_ok_agrees_with_a_brute_force_over_gains_and_q() -> None:
    unc = UncertaintySet("gyro", ((0.1, 0.3), (0.1, 0.3)))  # off zero: q matters
    spec = DesignSpec(AF, uncertainty=unc)  # -2 +- 2i and -3 retained, gamma -3.0
    gains = _gains_of([(complex(-2, 2), complex(-2, -2)), (-3.0, -6.0), (-4.5, -8.0)])
    q_points = np.vstack([unc.vertices(), [[0.2, 0.2]]])  # the corners and the centre
    verdicts = []
    for w in (0.0, 0.001, 0.003, 0.004, 0.006, 0.03):  # edge near 0.0034 (0.0063 at q = 0)
        rel = dict.fromkeys(gains, w)
        want = _brute_force_box_ok(spec, gains, rel, q_points)
        assert vertex_box_ok(spec, gains, rel) is want, w
        verdicts.append(want)
    assert verdicts == [True, True, True, False, False, False]  # both answers exercised
    # a fixed gain has no width, whatever half_widths says
    fixed = DesignSpec(AF, uncertainty=unc, fixed={"k3": gains["k3"]})
    rel = dict.fromkeys(gains, 0.0045) | {"k3": 5.0}  # k3 fixed: edge near 0.0057
    assert _brute_force_box_ok(fixed, gains, dict(rel, k3=0.0), q_points)
    assert not _brute_force_box_ok(fixed, gains, rel, q_points)
    assert vertex_box_ok(fixed, gains, rel) is True


@pytest.mark.parametrize("fixed", [
    {},
    {"k1": 22.75 / B[0]},  # roll's angle gain: s^2 + c1 s + 22.75, e.g. (s + 3.5)(s + 6.5)
    {"k2": 10.0 / B[0]},  # roll's rate gain: s^2 + 10 s + c0
    {"k1": 22.75 / B[0], "k2": 10.0 / B[0]},  # both: roll's poles are -3.5 and -6.5
    {"k1": 8.0 / B[0], "k2": 4.0 / B[0]},  # both: roll's poles are -2 +- 2i
])
def test_plans_with_fixed_gains_keep_them_and_put_free_residues_on_the_band_grid(
        fixed: dict[str, float]) -> None:
    spec = DesignSpec(AF, desired=(complex(-2, 2), complex(-2, -2), -3.5), gamma=-4.0,
                      fixed=fixed)
    lo, hi = -4.0 - 10.0, -4.0 - 0.5  # the band: gamma - band_width .. gamma - band_margin
    grid = {round(hi - i * (hi - lo) / 6, 9) for i in range(7)}  # 7 points, by hand
    n_plans = 0
    for assignment in plan_axes(spec):
        for i, axis_plans in enumerate(assignment):
            for p in axis_plans:
                n_plans += 1
                want = {complex(round(z.real, 9), round(z.imag, 9))
                        for z in (*p.retained, *p.residues)}
                assert _axis_roots(p.k_angle, p.k_rate, B[i]) == want, (i, p)
                angle, rate = fixed.get(f"k{2 * i + 1}"), fixed.get(f"k{2 * i + 2}")
                if angle is not None:
                    assert p.k_angle == pytest.approx(angle, rel=1e-9)
                if rate is not None:
                    assert p.k_rate == pytest.approx(rate, rel=1e-9)
                if angle is None and rate is None:
                    assert {round(z.real, 9) for z in p.residues} <= grid, p
                    assert all(z.imag == 0 for z in p.residues)
    assert n_plans > 0
    if fixed:  # roll's fixed gains put it where the comment says, in some assignment
        roll = {(p.retained, p.residues) for a in plan_axes(spec) for p in a[0]}
        if len(fixed) == 2 and fixed["k2"] == 4.0 / B[0]:
            assert ((complex(-2, -2), complex(-2, 2)), ()) in roll
        elif len(fixed) == 2:
            assert any(np.allclose(sorted(z.real for z in (*r, *s)), [-6.5, -3.5])
                       for r, s in roll)
        else:
            assert any(r == (complex(-3.5),) and abs(s[0] - (-6.5)) < 1e-9 for r, s in roll)
