"""Tests written against the mutants of ``mavquad/retention.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/retention.py``). References computed here: the one-line
messages a user sees (each rule of the spec at and just past its boundary), the axis
quadratics ``s^2 + b k_rate s + b k_angle`` solved by the quadratic formula, and the
per-axis pole positions written out by hand; for the design search, the flown plant and the
stack ranges: LAPACK's eigenvalues of closed-loop state matrices written out here, the sampled
loop discretised by python-control, corners, gains and parameter values derived by hand.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re

import control
import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure
from mavquad.errors import DesignInputError, InfeasibleDesign
from mavquad.flown import ZOH_MARGIN_FLOOR, PhysicalSet, axis_options
from mavquad.model import UncertaintySet, input_matrix
from mavquad.plant import FlownPlant
from mavquad.retention import (
    AXES,
    DesignSpec,
    _assignments,
    _axis_options,
    design_retention,
    nominal_poles,
    physical_corners,
    plan_axes,
    retention_margins,
    vertex_box_ok,
    vertex_half_width,
)
from mavquad.stacks import STACK_LIMITS, CascadeLimits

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


# --- design_retention, _score, nominal_poles, physical_corners and the flown-plant branches,
# --- each on a spec small enough to design in about a second (#17, the 195 mutants that no
# --- fast test reached). References: LAPACK's eigenvalues of the closed-loop state matrix
# --- written out here (the 6-state plant, or the 9-state one with a first-order lag), the
# --- sampled loop discretised by python-control, and gains and corners derived by hand.

def _k_matrix(gains: dict[str, float]) -> np.ndarray:
    k = np.zeros((3, 6))
    for i in range(3):
        k[i, 2 * i] = gains.get(f"k{2 * i + 1}", 0.0)
        k[i, 2 * i + 1] = gains.get(f"k{2 * i + 2}", 0.0)
    return k


def _closed_loop(unc: UncertaintySet, q: np.ndarray, k: np.ndarray, b: np.ndarray,
                 lam: np.ndarray | None) -> np.ndarray:
    """A(q) - B K (6 states), or with a first-order lag a' = lam (u - a) on each axis's
    torque (9 states: x, then a_roll, a_pitch, a_yaw) when ``lam`` is given."""
    a = unc.a_of_q(q)
    if lam is None:
        bm = np.zeros((6, 3))
        for i in range(3):
            bm[2 * i + 1, i] = b[i]
        return a - bm @ k
    out = np.zeros((9, 9))
    out[:6, :6] = a
    for i in range(3):
        out[2 * i + 1, 6 + i] = b[i]
        out[6 + i, :6] = -lam[i] * k[i]
        out[6 + i, 6 + i] = -lam[i]
    return out


def _judge(poles: np.ndarray, desired: tuple[complex, ...], radius: float, gamma: float
           ) -> bool:
    """Nearest-pole matching written here: each desired pole within the radius of a pole not
    yet taken, every other pole left of gamma."""
    left = list(poles)
    for d in desired:
        j = min(range(len(left)), key=lambda i: abs(left[i] - d))
        if abs(left[j] - d) >= radius:
            return False
        left.pop(j)
    return all(p.real < gamma for p in left)


def _box_ok_by_eigenvalues(spec: DesignSpec, gains: dict[str, float], w: float,
                           corners: list[tuple[np.ndarray, np.ndarray | None]],
                           margin: float = 0.0) -> bool:
    """Every vertex of the relative box (free gains only) x q vertices and centre x corners
    (b, lambda), judged on LAPACK's eigenvalues of the closed-loop matrix."""
    free = [n for n in sorted(gains) if n not in spec.fixed]
    qb = np.array(spec.uncertainty.q_bounds)
    q_points = [np.array(q) for q in itertools.product(*qb)] + [qb.mean(axis=1)]
    for bits in itertools.product([-1.0, 1.0], repeat=len(free)):
        g = dict(gains)
        for n, s in zip(free, bits, strict=True):
            g[n] = gains[n] * (1 + s * w)
        k = _k_matrix(g)
        for q in q_points:
            for b, lam in corners:
                poles = np.linalg.eigvals(_closed_loop(spec.uncertainty, q, k, b, lam))
                if not _judge(poles, spec.desired, spec.radius - margin, spec.gamma - margin):
                    return False
    return True


def _width_by_eigenvalues(spec: DesignSpec, gains: dict[str, float], tol: float = 1e-5,
                          corners: list[tuple[np.ndarray, np.ndarray | None]] | None = None,
                          margin: float = 0.0) -> float:
    """Largest relative half-width the eigenvalue judge accepts, by bisection on [0, 0.5]."""
    at = corners or [(B, None)]
    if not _box_ok_by_eigenvalues(spec, gains, 0.0, at, margin):
        return 0.0
    lo, hi = 0.0, 0.5
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _box_ok_by_eigenvalues(spec, gains, mid, at, margin) else (lo, mid)
    return lo


def _sorted_poles(p: np.ndarray) -> np.ndarray:
    return np.array(sorted(np.asarray(p, dtype=complex), key=lambda z: (round(z.real, 6),
                                                                        round(z.imag, 6))))


PAIR_B = (complex(-4, 1), complex(-4, -1))


def _small_spec(**kw: object) -> DesignSpec:
    """Roll held on -2 +- 2i by fixed gains ((s + 2)^2 + 4 = s^2 + 4 s + 8), so only two
    assignments are feasible: -4 +- i on pitch and -3 on yaw, or the other way round."""
    args: dict[str, object] = dict(
        desired=(*PAIR, *PAIR_B, -3.0), gamma=-4.0, radius=0.6,
        fixed={"k1": 8.0 / B[0], "k2": 4.0 / B[0]},
        uncertainty=UncertaintySet("paper", ((-0.3, 0.3), (-0.3, 0.3))))
    args.update(kw)
    return DesignSpec(AF, **args)  # type: ignore[arg-type]


def test_design_retention_picks_the_widest_box_then_the_capped_residue_margin() -> None:
    spec = _small_spec()
    messages: list[str] = []
    ret = design_retention(spec, progress=messages.append)
    # the candidates of the yaw axis retaining -3 (assignment 1): residue r on the 7-point
    # band grid from gamma - 0.5 outwards; (s + 3)(s - r) gives k5 = -3 r / b3, k6 = (3 - r) / b3
    grid = [-4.5 - i * 9.5 / 6 for i in range(7)]
    pitch = {"k3": 17.0 / B[1], "k4": 8.0 / B[1]}  # (s + 4)^2 + 1 = s^2 + 8 s + 17
    widths = []
    for r in grid:
        gains = {**spec.fixed, **pitch, "k5": -3 * r / B[2], "k6": (3 - r) / B[2]}
        widths.append(_width_by_eigenvalues(spec, gains))
    assert widths[0] < widths[1] - 3e-3  # the residue 0.5 from gamma binds the box
    assert max(widths[1:]) - min(widths[1:]) < 1e-4  # the others: the pairs bind
    # widest box to 0.1 %, then the margin from gamma capped at half the band (5), first wins
    keys = [(round(w, 3), min(-4.0 - r, 5.0)) for w, r in zip(widths, grid, strict=True)]
    best = keys.index(max(keys))
    assert grid[best] == -9.25  # the first residue at least 5 from gamma
    yaw = ret.plans[2]
    assert ret.plans[0].retained == (PAIR[1], PAIR[0])
    assert ret.plans[1].retained == (PAIR_B[1], PAIR_B[0])  # ties: the first assignment kept
    assert yaw.retained == (complex(-3.0),)
    assert yaw.residues[0] == pytest.approx(-9.25, abs=1e-12)
    want = {**spec.fixed, **pitch, "k5": -3 * -9.25 / B[2], "k6": (3 + 9.25) / B[2]}
    assert set(ret.gains) == set(want)
    for n, v in want.items():
        assert ret.gains[n] == pytest.approx(v, rel=1e-12), n
    assert ret.gains["k1"] == spec.fixed["k1"]  # fixed gains exactly as given
    assert ret.gains["k2"] == spec.fixed["k2"]
    # the poles: LAPACK on A - B K at the q centre
    ref = np.linalg.eigvals(_closed_loop(spec.uncertainty, np.zeros(2), _k_matrix(want), B,
                                         None))
    np.testing.assert_allclose(_sorted_poles(ret.poles), _sorted_poles(ref), atol=1e-9)
    np.testing.assert_allclose(ret.residues, [-9.25], atol=1e-9)
    assert 0.0 <= ret.retention_error < 1e-9
    assert ret.uniform_half_width == pytest.approx(widths[best], rel=2e-3)
    assert ret.uniform_half_width <= widths[best] + 1e-5  # bisection keeps a passing width
    assert messages == [f"assignment {n}/2: uniform half-width {round(widths[best], 3):.4%}"
                        for n in (1, 2)]
    assert ret.objective == ("widest uniform relative half-width of the free gains, judged on "
                             "the vertices of box x q-set; residues chosen on 7 points of "
                             "[-14, -4.5] rad/s")
    # no progress callback: the same design
    again = design_retention(spec)
    assert again.gains == ret.gains


FLOWN = FlownPlant()  # 20 ms lag, 250 Hz hold, no delay: tau_eq = 0.02 + 0.004 / 2 = 0.022 s


def _flown_spec(**kw: object) -> DesignSpec:
    args: dict[str, object] = dict(
        desired=(*PAIR, *PAIR_B, -3.0), gamma=-4.0, radius=0.6, plant=FLOWN,
        physical=PhysicalSet(inertia_rel=0.01, lag_s=(0.018, 0.022)),
        uncertainty=UncertaintySet("gyro", ((-0.3, 0.3), (-0.3, 0.3))))
    args.update(kw)
    return DesignSpec(AF, **args)  # type: ignore[arg-type]


def test_physical_corners_are_the_nominal_vehicle_then_the_four_joint_corners() -> None:
    spec = _flown_spec(physical=PhysicalSet(inertia_rel=0.01, arm_rel=0.02,
                                            lag_s=(0.018, 0.024)))
    corners = physical_corners(spec)
    # by hand: b = l / I, low end l (1 - 0.02) / (I (1 + 0.01)), high end l (1.02) / (I 0.99);
    # lambda = 1 / (tau + T / 2) with T = 4 ms: 1 / 0.022 nominal, 1 / 0.026 and 1 / 0.020
    b_lo, b_hi = B * 0.98 / 1.01, B * 1.02 / 0.99
    lam_lo, lam_hi = np.full(3, 1 / 0.026), np.full(3, 1 / 0.020)
    want = [(B, np.full(3, 1 / 0.022)), (b_lo, lam_lo), (b_lo, lam_hi), (b_hi, lam_lo),
            (b_hi, lam_hi)]
    assert len(corners) == 5
    for (b, lam), (wb, wl) in zip(corners, want, strict=True):
        np.testing.assert_allclose(b, wb, rtol=1e-12)
        np.testing.assert_allclose(lam, wl, rtol=1e-12)
    # a point set (no inertia, arm or lag range): the nominal vehicle alone
    for point in (PhysicalSet(), PhysicalSet(lag_s=(0.03, 0.03))):
        only = physical_corners(_flown_spec(physical=point))
        assert len(only) == 1
        np.testing.assert_allclose(only[0][0], B, rtol=1e-12)
        np.testing.assert_allclose(only[0][1], np.full(3, 1 / 0.022), rtol=1e-12)
    delayed = physical_corners(_flown_spec(plant=FlownPlant(0.02, 250.0, 1),
                                           physical=PhysicalSet()))
    np.testing.assert_allclose(delayed[0][1], np.full(3, 1 / 0.026), rtol=1e-12)  # + d T


def _control_poles(k: np.ndarray, b: np.ndarray, lag_s: float, period_s: float) -> np.ndarray:
    """Each axis (x, x', a) with a' = (u - a) / tau discretised by python-control, loop
    closed there, z mapped back by s = log(z) / T."""
    out = []
    for i in range(3):
        a = np.array([[0, 1, 0], [0, 0, b[i]], [0, 0, -1 / lag_s]])
        bm = np.array([[0], [0], [1 / lag_s]])
        c = np.array([[k[i, 2 * i], k[i, 2 * i + 1], 0.0]])
        cl = control.feedback(control.c2d(control.ss(a, bm, c, 0), period_s, "zoh"), 1)
        out.extend(np.log(np.asarray(control.poles(cl), dtype=complex)) / period_s)
    return np.array(out)


def test_nominal_poles_on_the_paper_plant_and_on_the_flown_plant() -> None:
    gains = _gains_of([(complex(-2, 2), complex(-2, -2)), (-3.0, -6.0), (-4.5, -8.0)])
    k = _k_matrix(gains)
    ideal = nominal_poles(DesignSpec(AF), gains)
    ref = np.linalg.eigvals(_closed_loop(UncertaintySet(), np.zeros(2), k, B, None))
    np.testing.assert_allclose(_sorted_poles(ideal), _sorted_poles(ref), atol=1e-9)
    np.testing.assert_allclose(_sorted_poles(ideal),
                               _sorted_poles(np.array([-2 - 2j, -2 + 2j, -3, -6, -4.5, -8])),
                               atol=1e-9)
    flown = nominal_poles(_flown_spec(), gains)
    assert flown.shape == (9,)
    np.testing.assert_allclose(_sorted_poles(flown),
                               _sorted_poles(_control_poles(k, B, 0.02, 0.004)), atol=1e-6)


def test_vertex_box_ok_on_the_flown_plant_agrees_with_eigenvalues_over_the_corners() -> None:
    spec = _flown_spec()
    plans = plan_axes(spec)[0]
    gains: dict[str, float] = {}
    for i, axis_plans in enumerate(plans):
        p = axis_plans[min(3, len(axis_plans) - 1)]
        gains[f"k{2 * i + 1}"], gains[f"k{2 * i + 2}"] = p.k_angle, p.k_rate
    b_lo, b_hi = B / 1.01, B / 0.99
    lam_lo, lam_hi = np.full(3, 1 / 0.024), np.full(3, 1 / 0.020)
    corners: list[tuple[np.ndarray, np.ndarray | None]] = [
        (B, np.full(3, 1 / 0.022)), (b_lo, lam_lo), (b_lo, lam_hi), (b_hi, lam_lo),
        (b_hi, lam_hi)]
    verdicts = []
    for w in (0.0, 0.0004, 0.0008, 0.0012, 0.003):
        want = _box_ok_by_eigenvalues(spec, gains, w, corners, margin=ZOH_MARGIN_FLOOR)
        assert vertex_box_ok(spec, gains, dict.fromkeys(gains, w)) is want, w
        verdicts.append(want)
    assert True in verdicts
    assert False in verdicts
    # the nominal vehicle alone (a point physical set) accepts a wider box
    point = _flown_spec(physical=PhysicalSet())
    nominal = [(B, np.full(3, 1 / 0.022))]
    wide = [w for w in (0.0012, 0.003, 0.006, 0.012, 0.05)
            if _box_ok_by_eigenvalues(point, gains, w, nominal, margin=ZOH_MARGIN_FLOOR)]
    assert wide
    for w in (0.0012, 0.003, 0.006, 0.012, 0.05):
        assert vertex_box_ok(point, gains, dict.fromkeys(gains, w)) is (w in wide), w
    assert len(wide) < 5


def test_flown_plans_retain_the_poles_exactly_on_the_sampled_plant() -> None:
    spec = _flown_spec()
    seen: set[tuple[int, float, float]] = set()
    for assignment in plan_axes(spec):
        assert len(assignment) == 3
        for i, axis_plans in enumerate(assignment):
            for p in axis_plans:
                if (i, p.k_angle, p.k_rate) in seen:
                    continue
                seen.add((i, p.k_angle, p.k_rate))
                assert p.axis == AXES[i]
                k = np.zeros((3, 6))
                k[i, 2 * i], k[i, 2 * i + 1] = p.k_angle, p.k_rate
                ref = list(_control_poles(k, B, 0.02, 0.004)[3 * i:3 * i + 3])
                for z in (*p.retained, *p.residues):  # the axis's 3 poles, each once
                    j = min(range(len(ref)), key=lambda m: abs(ref[m] - z))
                    assert abs(ref[j] - z) < 1e-6, (i, p, ref)
                    ref.pop(j)
                assert not ref
                assert len(p.residues) == 3 - len(p.retained)
                assert all(z.real < spec.gamma for z in p.residues)
    # pairs take one option per axis, -3 one per grid point: 3 axes x (2 + 7)
    assert len(seen) == 27


def test_flown_plan_with_fixed_gains_that_cannot_retain_says_so_per_axis() -> None:
    spec = _flown_spec(fixed={"k1": 0.005, "k2": 0.003})
    with pytest.raises(InfeasibleDesign) as err:
        plan_axes(spec)
    text = str(err.value)
    assert text.startswith("no gains retain the desired poles with every residue pole left "
                           "of gamma -4: ")
    for held in ("-2-2i, -2+2i", "-4-1i, -4+1i", "-3+0i"):
        assert f"roll axis: fixed gains cannot retain {held} on the flown plant" in text


def _hand_violation(limits: CascadeLimits, i: int, k_angle: float, k_rate: float) -> bool:
    """The stack's angle P = k_angle / k_rate and rate P = arm k_rate / torque_max, by hand."""
    p_angle = k_angle / k_rate
    p_rate = AF.arm_m * k_rate / AF.max_torque_nm[i]
    return not (limits.angle_p[i][1] <= p_angle <= limits.angle_p[i][2]
                and limits.rate_p[i][1] <= p_rate <= limits.rate_p[i][2])


def test_plans_within_a_stacks_ranges_are_exactly_those_the_ranges_admit() -> None:
    px4 = STACK_LIMITS["px4"]
    free = plan_axes(DesignSpec(AF))
    held = plan_axes(DesignSpec(AF, limits=px4))
    want, trimmed = [], 0
    for assignment in free:  # filter each axis by hand; an assignment needs all three axes
        axes = [[p for p in o if not _hand_violation(px4, i, p.k_angle, p.k_rate)]
                for i, o in enumerate(assignment)]
        if all(axes):
            want.append(axes)
            trimmed += sum(len(o) - len(x) for o, x in zip(assignment, axes, strict=True))
    assert held == want
    assert 0 < len(held) < len(free)  # whole assignments go
    assert trimmed > 0  # and some plans of the assignments that stay


def test_plans_outside_every_range_name_the_parameter_and_the_poles_held() -> None:
    tight = CascadeLimits("Tight", (("ANG_R", 0.0, 1.0), ("ANG_P", 0.0, 1.0), ("ANG_Y", 0.0, 1.0)),
                          (("RAT_R", 0.0, 1.0), ("RAT_P", 0.0, 1.0), ("RAT_Y", 0.0, 1.0)))
    with pytest.raises(InfeasibleDesign) as err:
        plan_axes(DesignSpec(AF, limits=tight))
    text = str(err.value)
    # roll holding -2 +- 2i: s^2 + 4 s + 8, so angle P = k_angle / k_rate = 8 / 4 = 2 1/s
    assert ("roll axis retaining -2-2i, -2+2i: needs ANG_R = 2 1/s, outside Tight's "
            "documented [0, 1]") in text
    # an axis holding no desired pole: residues r1, r2 of the band grid, P = c0 / c1 =
    # r1 r2 / -(r1 + r2); the message names one of them
    grid = [-3.5 - i * 9.5 / 6 for i in range(7)]
    values = {f"{r1 * r2 / -(r1 + r2):.4g}" for r1, r2 in itertools.combinations(grid, 2)}
    found = re.search(r"roll axis retaining no desired pole: needs ANG_R = (\S+) 1/s, outside "
                      r"Tight's documented \[0, 1\]", text)
    assert found is not None
    assert found.group(1) in values


def test_assignments_in_order_each_pair_kept_together_and_sorted() -> None:
    pair = (complex(-2, -2), complex(-2, 2))  # each axis's poles sorted by (real, imag)
    real = (complex(-3),)
    want = [((), real, pair), ((), pair, real), (real, (), pair), (real, pair, ()),
            (pair, (), real), (pair, real, ())]
    for desired in ((complex(-2, 2), complex(-2, -2), -3.0), (-3.0, complex(-2, -2),
                                                             complex(-2, 2))):
        got = _assignments(tuple(complex(d) for d in desired))
        assert got == want
        assert all(type(a) is tuple and all(type(p) is tuple for p in a) for a in got)
    # two real poles: 9 ways; per axis [] < [-5] < [-5, -3] < [-3] (lists compare entrywise,
    # a prefix first)
    m5, m3 = complex(-5), complex(-3)
    assert _assignments((m3, m5)) == [
        ((), (), (m5, m3)), ((), (m5,), (m3,)), ((), (m5, m3), ()), ((), (m3,), (m5,)),
        ((m5,), (), (m3,)), ((m5,), (m3,), ()), ((m5, m3), (), ()),
        ((m3,), (), (m5,)), ((m3,), (m5,), ())]
    # three pairs: one per axis, 3! ways; four real poles: at most two per axis
    pairs = (complex(-2, 2), complex(-2, -2), complex(-4, 1), complex(-4, -1), complex(-6, 3),
             complex(-6, -3))
    assert len(_assignments(pairs)) == 6
    assert all(all(len(p) == 2 for p in a) for a in _assignments(pairs))
    four = _assignments(tuple(complex(v) for v in (-3, -5, -7, -9)))
    # 4 labelled poles on 3 axes, at most 2 each: (2, 2, 0) 3 x C(4, 2) = 18 and (2, 1, 1)
    # 3 x C(4, 2) x 2 = 36
    assert len(four) == 54
    assert len(set(four)) == 54


def test_spec_checks_conjugates_of_poles_near_the_real_axis_and_of_close_pairs() -> None:
    with pytest.raises(DesignInputError) as err:
        DesignSpec(AF, desired=(complex(-2, 0.5),))
    assert str(err.value) == ("desired pole -2+0.5i has no conjugate -2-0.5i; complex poles "
                              "come in pairs")
    # two pairs 0.71 apart (more than 2 x radius): each pole's conjugate is found exactly
    close = (complex(-2, 2), complex(-2, -2), complex(-2.5, 2.5), complex(-2.5, -2.5))
    assert DesignSpec(AF, desired=close, gamma=-2.5).desired == close


def _infeasible_text(**kw: object) -> str:
    with pytest.raises(InfeasibleDesign) as err:
        plan_axes(DesignSpec(AF, **kw))  # type: ignore[arg-type]
    text = str(err.value)
    head, _, reasons = text.partition(": ")
    assert head.startswith("no gains retain the desired poles with every residue pole left of "
                           "gamma ")
    for reason in reasons.split("; "):  # one reason per axis, "; " between them
        assert reason.split(" ")[0] in AXES, reason
    return text


def test_an_axis_without_angle_feedback_has_a_pole_at_zero() -> None:
    # yaw with no angle gain: s (s + b k6) has a root at 0, never left of gamma
    layout = GainStructure.paper().layout[:2] + ((None, None, None, None, None, "k6"),)
    text = _infeasible_text(structure=GainStructure(layout))
    assert re.search(r"yaw axis: residue pole -?0 is not left of the gamma line -3 \(set by "
                     r"fixed gains\)", text), text


def test_fixed_gains_retain_two_real_poles_within_the_stated_tolerance() -> None:
    desired = (complex(-2, 2), complex(-2, -2), -3.0, -5.0)
    exact = {"k1": 15.0 / B[0], "k2": 8.0 / B[0]}  # (s + 3)(s + 5) = s^2 + 8 s + 15
    for rel in (0.0, 5e-10):  # within 1e-9 of each coefficient: kept
        fixed = {n: v * (1 + rel) for n, v in exact.items()}
        roll = [p for a in plan_axes(DesignSpec(AF, desired=desired, gamma=-5.0, fixed=fixed))
                for p in a[0]]
        assert {p.retained for p in roll} == {(complex(-5), complex(-3))}
        assert all(p.residues == () for p in roll)
        assert all(p.k_angle == pytest.approx(fixed["k1"], rel=1e-9) for p in roll)
    # 2e-9 off: no longer the value retention needs
    fixed = {n: v * (1 + 2e-9) for n, v in exact.items()}
    text = _infeasible_text(desired=desired, gamma=-5.0, fixed=fixed)
    assert "roll axis: fixed gains cannot retain -5 and -3" in text


@pytest.mark.parametrize("which", ["k1", "k2"])
def test_fixed_gains_of_a_slow_pair_are_matched_absolutely_below_one(which: str) -> None:
    # -0.5 +- i: s^2 + s + 1.25, both coefficients below 2; 1.5e-9 off one of them is beyond
    # the tolerance of 1e-9 x max(|c|, 1)
    fixed = {"k1": 1.25 / B[0], "k2": 1.0 / B[0]}
    fixed[which] += 1.5e-9 / B[0]
    text = _infeasible_text(desired=(complex(-0.5, 1), complex(-0.5, -1)), gamma=-0.5,
                            fixed=fixed)
    assert "roll axis: fixed gains cannot retain -0.5-1i and -0.5+1i" in text


def test_fixed_gains_that_place_the_real_pole_are_not_reported_as_missing_it() -> None:
    # roll fixed on (s + 6)(s + 3), or 6 (1 + 3e-10): within 1e-9 x 6 of -6, so it holds -6 and
    # the residue -3 is what fails
    for slow in (6.0, 6.0 * (1 + 3e-10)):
        fixed = {"k1": 3 * slow / B[0], "k2": (3 + slow) / B[0]}
        text = _infeasible_text(desired=(complex(-2, 2), complex(-2, -2), -6.0), gamma=-6.0,
                                fixed=fixed)
        assert "roll axis: residue pole -3 is not left of the gamma line -6 (set by fixed " \
               "gains)" in text
        assert "place poles at" not in text


def test_fixed_gains_that_miss_the_real_pole_name_where_they_put_them() -> None:
    # roots -1.5 - 1.7e-9 (beyond 1e-9 x max(1, 1.5) of -1.5) and -0.123456, to 4 decimals
    r1, r2 = 1.5 + 1.7e-9, 0.123456
    fixed = {"k1": r1 * r2 / B[0], "k2": (r1 + r2) / B[0]}
    text = _infeasible_text(desired=(-1.5,), gamma=-1.5, fixed=fixed)
    assert ("roll axis: fixed gains place poles at -1.5, -0.1235, not at desired -1.5" in text
            or "roll axis: fixed gains place poles at -0.1235, -1.5, not at desired -1.5"
            in text), text


def test_fixed_rate_gain_alone_sets_the_second_residue() -> None:
    # roll's k2 fixed at 10 / b: two residues r, -10 - r; only r = -4.5 (then -5.5) puts both
    # left of gamma -4 among the grid -4.5 .. -14
    spec = DesignSpec(AF, desired=(complex(-2, 2), complex(-2, -2), -3.5), gamma=-4.0,
                      fixed={"k2": 10.0 / B[0]})
    free_roll = {p.residues for a in plan_axes(spec) for p in a[0] if p.retained == ()}
    assert len(free_roll) == 1
    (res,) = free_roll
    np.testing.assert_allclose(sorted(z.real for z in res), [-5.5, -4.5], atol=1e-12)


def test_a_residue_exactly_on_the_gamma_line_is_refused_and_the_others_kept() -> None:
    # band margin 0: the grid starts on gamma -3 itself; of its 21 pairs, 6 contain it
    spec = DesignSpec(AF, desired=PAIR, gamma=-3.0, band_margin=0.0)
    plans = plan_axes(spec)
    assert plans
    for assignment in plans:
        for axis_plans in assignment:
            if axis_plans[0].retained == ():
                assert len(axis_plans) == 15
                assert all(z.real < -3.0 for p in axis_plans for z in p.residues)


def test_a_residue_on_a_retention_circle_is_refused_and_the_others_kept() -> None:
    # -6.5 retained with radius 0.5: the grid's first point -7.0 lies on its circle
    spec = DesignSpec(AF, desired=(*PAIR, -6.5), gamma=-6.5, radius=0.5)
    holding = [p for a in plan_axes(spec) for o in a for p in o
               if p.retained == (complex(-6.5),)]
    assert holding
    assert {round(p.residues[0].real, 9) for p in holding} == {
        round(-7.0 - i * 9.5 / 6, 9) for i in range(1, 7)}
    # fixed gains on (s + 6.5)(s + 7): the residue -7 falls in -6.5's disk
    fixed = {"k1": 6.5 * 7 / B[0], "k2": 13.5 / B[0]}
    text = _infeasible_text(desired=(*PAIR, -6.5), gamma=-6.5, radius=0.6, fixed=fixed)
    assert "roll axis: a residue pole falls inside a retention disk" in text


def test_a_candidate_list_all_right_of_gamma_is_not_said_to_be_set_by_fixed_gains() -> None:
    # roll's angle gain fixed with b k1 = 5: with no desired pole its residues are r and 5 / r,
    # all right of gamma -3 for r on the grid (5 / r in [-1.43, -0.38])
    text = _infeasible_text(fixed={"k1": 5.0 / B[0]})
    grid = [-3.5 - i * 9.5 / 6 for i in range(7)]
    values = {f"{round(5.0 / r, 4):g}" for r in grid}
    found = re.findall(r"roll axis: residue pole (\S+) is not left of the gamma line -3(;|$)",
                       text)
    assert found, text
    assert all(v in values for v, _ in found)
    # the one candidate of roll holding -3 (5 / -3) is set by the fixed gain
    assert "roll axis: residue pole -1.6667 is not left of the gamma line -3 (set by fixed " \
           "gains)" in text


def test_assignments_pair_each_pole_with_its_own_conjugate() -> None:
    apart = (complex(-2, 2), complex(-3), complex(-2, -2))  # conjugate not next to it
    pair = (complex(-2, -2), complex(-2, 2))
    real = (complex(-3),)
    assert _assignments(apart) == [((), real, pair), ((), pair, real), (real, (), pair),
                                   (real, pair, ()), (pair, (), real), (pair, real, ())]
    # two pairs closer than 1: each axis holds nothing or one conjugate pair
    near = (complex(-2, 0.3), complex(-2.2, 0.3), complex(-2, -0.3), complex(-2.2, -0.3))
    got = _assignments(near)
    assert len(got) == 6  # two pairs on three axes
    for a in got:
        for p in a:
            assert p == () or (len(p) == 2 and abs(p[0] - p[1].conjugate()) < 1e-12), a


def test_vertex_box_ok_gives_no_width_to_gains_left_out_of_half_widths() -> None:
    unc = UncertaintySet("gyro", ((0.1, 0.3), (0.1, 0.3)))
    spec = DesignSpec(AF, uncertainty=unc)
    gains = _gains_of([(complex(-2, 2), complex(-2, -2)), (-3.0, -6.0), (-4.5, -8.0)])
    q_points = np.vstack([unc.vertices(), [[0.2, 0.2]]])
    for w in (0.002, 0.05):  # only k6 widened
        want = _brute_force_box_ok(spec, gains, {"k6": w}, q_points)
        assert vertex_box_ok(spec, gains, {"k6": w}) is want
    assert vertex_box_ok(spec, gains, {}) is True


def test_vertex_half_width_stops_at_its_upper_end_and_at_a_failing_centre() -> None:
    # roll fixed on (s + 3)(s + 20); pitch and yaw on (s + 20)(s + 40): even 50 % of every
    # free gain keeps them left of gamma -3 (slowest root about -4.7)
    spec = DesignSpec(AF, desired=(-3.0,), gamma=-3.0, fixed={"k1": 60 / B[0], "k2": 23 / B[0]},
                      uncertainty=UncertaintySet("paper", ((0.0, 0.0), (0.0, 0.0))))
    gains = {**spec.fixed, "k3": 800 / B[1], "k4": 60 / B[1], "k5": 800 / B[2], "k6": 60 / B[2]}
    nominal: list[tuple[np.ndarray, np.ndarray | None]] = [(B, None)]
    assert _box_ok_by_eigenvalues(spec, gains, 0.5, nominal)
    assert vertex_half_width(spec, gains) == 0.5
    # pitch on (s + 2)(s + 40): a pole right of gamma at the centre already
    bad = dict(gains, k3=80 / B[1], k4=42 / B[1])
    assert not _box_ok_by_eigenvalues(spec, bad, 0.0, nominal)
    assert vertex_half_width(spec, bad) == 0.0


P3 = (complex(-6, -3), complex(-6, 3))


def _plan_gains(spec: DesignSpec, assignment: list[list[object]]) -> dict[str, float]:
    gains = dict(spec.fixed)
    for i, axis_plans in enumerate(assignment):
        p = axis_plans[0]
        gains.setdefault(f"k{2 * i + 1}", p.k_angle)  # type: ignore[attr-defined]
        gains.setdefault(f"k{2 * i + 2}", p.k_rate)  # type: ignore[attr-defined]
    return gains


def test_design_with_six_desired_poles_has_no_residue_and_keeps_the_wider_assignment() -> None:
    # roll's gains fixed 5e-10 off (s + 2)^2 + 4 (within the match tolerance): kept as given
    spec = DesignSpec(AF, desired=(*PAIR, *PAIR_B, *P3), gamma=-6.0, radius=0.6,
                      fixed={"k1": 8.0 / B[0] * (1 + 5e-10), "k2": 4.0 / B[0] * (1 - 5e-10)},
                      uncertainty=UncertaintySet("gyro", ((-0.3, 0.3), (-0.3, 0.3))))
    messages: list[str] = []
    ret = design_retention(spec, progress=messages.append)
    # by hand: (s + 6)^2 + 9 = s^2 + 12 s + 45 and (s + 4)^2 + 1 = s^2 + 8 s + 17
    orders = [(P3, PAIR_B), (PAIR_B, P3)]  # pitch, yaw of the two assignments, in order
    widths, all_gains = [], []
    for pitch, yaw in orders:
        g = dict(spec.fixed)
        for i, pair in ((1, pitch), (2, yaw)):
            c1, c0 = -2 * pair[0].real, abs(pair[0]) ** 2
            g[f"k{2 * i + 1}"], g[f"k{2 * i + 2}"] = c0 / B[i], c1 / B[i]
        all_gains.append(g)
        widths.append(_width_by_eigenvalues(spec, g))
    assert messages == [f"assignment {n}/2: uniform half-width {round(w, 3):.4%}"
                        for n, w in enumerate(widths, start=1)]
    best = 0 if round(widths[0], 3) >= round(widths[1], 3) else 1
    assert ret.plans[1].retained == orders[best][0]
    assert all(p.residues == () for p in ret.plans)
    assert ret.residues.size == 0
    for n, v in all_gains[best].items():
        assert ret.gains[n] == pytest.approx(v, rel=1e-12)
    assert ret.gains["k1"] == spec.fixed["k1"]
    assert ret.gains["k2"] == spec.fixed["k2"]
    assert ret.uniform_half_width == pytest.approx(widths[best], rel=2e-3)


def test_flown_design_searches_on_the_nominal_vehicle_and_reports_the_physical_width() -> None:
    plant = FLOWN
    grid = np.linspace(-6.5, -16.0, 7)
    # the roll gains that hold -2 +- 2i on the sampled plant (checked below)
    (roll,), _ = axis_options(B[0], plant, None, None, PAIR, grid)
    spec = _flown_spec(desired=(*PAIR, *PAIR_B, *P3), gamma=-6.0,
                       fixed={"k1": roll[0], "k2": roll[1]})
    messages: list[str] = []
    ret = design_retention(spec, progress=messages.append)
    nominal: list[tuple[np.ndarray, np.ndarray | None]] = [(B, np.full(3, 1 / 0.022))]
    corners = nominal + [(b, np.full(3, lam)) for b in (B / 1.01, B / 0.99)
                         for lam in (1 / 0.024, 1 / 0.020)]
    feasible = plan_axes(spec)
    assert len(feasible) == 2
    widths = []
    for assignment in feasible:
        g = _plan_gains(spec, assignment)  # type: ignore[arg-type]
        k = _k_matrix(g)
        for i, axis_plans in enumerate(assignment):  # each axis's pair on the sampled loop
            ref = list(_control_poles(k, B, 0.02, 0.004)[3 * i:3 * i + 3])
            for z in axis_plans[0].retained:
                assert min(abs(r - z) for r in ref) < 1e-6
        widths.append(_width_by_eigenvalues(spec, g, corners=nominal, margin=ZOH_MARGIN_FLOOR))
    # the search judges on the nominal vehicle only
    assert messages == [f"assignment {n}/2: uniform half-width {round(w, 3):.4%}"
                        for n, w in enumerate(widths, start=1)]
    assert round(widths[0], 3) != round(widths[1], 3)
    best = int(np.argmax(widths))
    chosen = _plan_gains(spec, feasible[best])  # type: ignore[arg-type]
    assert ret.gains == pytest.approx(chosen, rel=1e-12)
    # the reported width covers the physical set's corners too, so it is narrower
    full = _width_by_eigenvalues(spec, chosen, corners=corners, margin=ZOH_MARGIN_FLOOR)
    assert full < widths[best]
    assert ret.uniform_half_width == pytest.approx(full, rel=2e-3)
    # the poles: python-control's sampled loop; the residues the three lag poles
    ref = _control_poles(_k_matrix(chosen), B, 0.02, 0.004)
    np.testing.assert_allclose(_sorted_poles(ret.poles), _sorted_poles(ref), atol=1e-6)
    assert ret.residues.shape == (3,)
    assert all(z.real < -30 for z in ret.residues)
    assert ret.retention_error < 1e-6


def test_vertex_box_ok_is_strict_on_the_circle_and_on_the_gamma_line() -> None:
    # b = l / I = 1 exactly, so gains are the coefficients: roll (s + 3.5)(s + 12) =
    # s^2 + 15.5 s + 42 (disc 72.25 = 8.5^2: roots exactly -3.5 and -12), pitch and yaw (s + 8)^2
    one = dataclasses.replace(AF, ixx_kg_m2=0.25, iyy_kg_m2=0.25, izz_kg_m2=0.25, arm_m=0.25)
    np.testing.assert_array_equal(one.b(), [1.0, 1.0, 1.0])
    point = UncertaintySet("paper", ((0.0, 0.0), (0.0, 0.0)))
    gains = {"k1": 42.0, "k2": 15.5, "k3": 64.0, "k4": 16.0, "k5": 64.0, "k6": 16.0}
    # -3.5 is exactly 0.5 from -3: on the circle is not within it
    assert vertex_box_ok(DesignSpec(one, desired=(-3.0,), gamma=-3.0, radius=0.5,
                                    uncertainty=point), gains, {}) is False
    assert vertex_box_ok(DesignSpec(one, desired=(-3.0,), gamma=-3.0, radius=0.5000001,
                                    uncertainty=point), gains, {}) is True
    # -3.5 retained, residues -12 and four at -8: on the gamma line -8 is not left of it
    assert vertex_box_ok(DesignSpec(one, desired=(-3.5,), gamma=-8.0, radius=0.5,
                                    uncertainty=point), gains, {}) is False
    assert vertex_box_ok(DesignSpec(one, desired=(-3.5,), gamma=-7.9999999, radius=0.5,
                                    uncertainty=point), gains, {}) is True


def test_flown_judge_keeps_the_hold_margin_from_the_gamma_line() -> None:
    # band margin 0.001: the free axes' first residues sit 0.001 left of gamma -2 on the
    # sampled plant; on the continuous equivalent (LAPACK, 9 states) one is at about -2.0005,
    # inside the hold margin ZOH_MARGIN_FLOOR of the gamma line: refused
    spec = _flown_spec(desired=PAIR, gamma=-2.0, radius=0.5, band_margin=0.001,
                       physical=PhysicalSet(),
                       uncertainty=UncertaintySet("gyro", ((0.0, 0.0), (0.0, 0.0))))
    gains: dict[str, float] = {}
    for i, axis_plans in enumerate(plan_axes(spec)[0]):
        gains[f"k{2 * i + 1}"], gains[f"k{2 * i + 2}"] = (axis_plans[0].k_angle,
                                                          axis_plans[0].k_rate)
    lam = np.full(3, 1 / 0.022)
    poles = np.linalg.eigvals(_closed_loop(spec.uncertainty, np.zeros(2), _k_matrix(gains), B,
                                           lam))
    residue = max(z.real for z in poles if min(abs(z - d) for d in PAIR) > 0.5)
    assert -2.0 - ZOH_MARGIN_FLOOR < residue < -2.0
    assert not _box_ok_by_eigenvalues(spec, gains, 0.0, [(B, lam)], margin=ZOH_MARGIN_FLOOR)
    assert vertex_box_ok(spec, gains, {}) is False


# -- the exact ties left on 2026-12-16: inputs exact in binary floating point ------------------

def test_a_pole_exactly_1e_12_from_another_is_not_its_copy_nor_its_conjugate() -> None:
    """d = -1e-12 + i and its conjugate, and e = -2e-12 + i: e - d = -1e-12 exactly (2e-12 is
    1e-12 doubled), so |e - d| is exactly the 1e-12 below which two poles count as one.
    Strictly below: d and its conjugate match one for one, and e is the pole without its
    conjugate (its distance to d's conjugate is 1e-12 + 2i)."""
    d = complex(-1e-12, 1.0)
    e = complex(-2e-12, 1.0)
    assert abs(e - d) == 1e-12
    with pytest.raises(DesignInputError, match=re.escape(
            "desired pole -2e-12+1i has no conjugate -2e-12-1i; complex poles come in pairs")):
        DesignSpec(AF, desired=(d, d.conjugate(), e), gamma=-1.0, radius=1e-13)


def test_assignments_pair_each_pole_with_the_one_exactly_its_conjugate() -> None:
    """d = -1e-12 + i, e = -2e-12 - i and their conjugates, e listed before d's conjugate:
    e is exactly 1e-12 from d's conjugate (a valid spec with radius 1e-13), so "within 1e-12"
    must be strict for d to pair with its own conjugate. Each axis then holds whole pairs."""
    d, e = complex(-1e-12, 1.0), complex(-2e-12, -1.0)
    assert abs(e - d.conjugate()) == 1e-12
    spec = DesignSpec(AF, desired=(d, e, d.conjugate(), e.conjugate()), gamma=-1.0,
                      radius=1e-13)
    out = _assignments(spec.desired)
    # two pairs on two of the three axes, in either order: 3 x 2 assignments
    assert len(out) == 6
    for a in out:
        held = [p for p in a if p]
        assert sorted(len(p) for p in a) == [0, 2, 2]
        for p in held:
            assert p[0] == p[1].conjugate()


def test_fixed_gains_match_a_pair_at_exactly_the_relative_tolerance() -> None:
    """-2^-40 +- 2^-20 i: the axis needs b k_rate = 2^-39 and b k_angle = 2^-40 + 2^-80 (b = 1),
    both exact; adding 1e-9 to either is exact too (every term a multiple of 2^-82), so the
    mismatch is exactly the tolerance 1e-9 max(1, |c|) = 1e-9: matched (the tolerance is
    inclusive); twice that is not."""
    d = complex(-2.0 ** -40, 2.0 ** -20)
    pair = (d, d.conjugate())
    c1, c0 = 2.0 ** -39, 2.0 ** -40 + 2.0 ** -80
    assert (c1 + 1e-9) - c1 == 1e-9
    assert (c0 + 1e-9) - c0 == 1e-9
    assert _axis_options("roll", 1.0, c0 + 1e-9, None, pair, (-10.0, -1.0)) == ([()], "")
    assert _axis_options("roll", 1.0, None, c1 + 1e-9, pair, (-10.0, -1.0)) == ([()], "")
    assert _axis_options("roll", 1.0, c0 + 2e-9, None, pair, (-10.0, -1.0))[0] == []
    assert _axis_options("roll", 1.0, None, c1 + 2e-9, pair, (-10.0, -1.0))[0] == []


def test_fixed_gains_place_a_real_pole_at_exactly_the_root_tolerance() -> None:
    """k_angle = 0 and b k_rate = c (b = 1): the roots of s^2 + c s are exactly 0 and -c
    (np.roots drops the zero constant). Desired d = -1.5e-9 and c = -(d + 1e-9) = 5e-10,
    every term a multiple of 2^-82: the nearer root -c is exactly 1e-9 = 1e-9 max(1, |d|)
    from d, which is within the tolerance (inclusive), and the residue is the root 0."""
    d = -1.5e-9
    c = -(d + 1e-9)
    assert (-c) - d == 1e-9
    assert _axis_options("roll", 1.0, 0.0, c, (complex(d),), (-10.0, -1.0)) == ([(0j,)], "")
    opts, why = _axis_options("roll", 1.0, 0.0, -(d + 1.1e-9), (complex(d),), (-10.0, -1.0))
    assert opts == []
    assert why.endswith("not at desired -1.5e-09")


def test_vertex_half_width_stops_as_soon_as_the_bracket_is_within_tol() -> None:
    """With tol = 1 the first bracket [0, 0.5] already has hi - lo = tol x hi: no bisection,
    the answer is its lower end 0 (the box is good at width 0 and refused at 0.5, by the
    judge; the width it accepts is about 0.13 (tol 1e-3), so bisecting would return more)."""
    spec = DesignSpec(AF, desired=(-3.0,), gamma=-3.0, fixed={"k1": 60 / B[0], "k2": 23 / B[0]},
                      uncertainty=UncertaintySet("paper", ((0.0, 0.0), (0.0, 0.0))))
    gains = {**spec.fixed, "k3": 160 / B[1], "k4": 44 / B[1], "k5": 800 / B[2], "k6": 60 / B[2]}
    free = dict.fromkeys(spec.free_names)
    assert vertex_box_ok(spec, gains, dict.fromkeys(free, 0.0))
    assert not vertex_box_ok(spec, gains, dict.fromkeys(free, 0.5))
    assert vertex_box_ok(spec, gains, dict.fromkeys(free, 0.125))
    assert vertex_half_width(spec, gains, tol=1.0) == 0.0
    assert vertex_half_width(spec, gains, tol=0.5) == 0.125  # [0, .5] -> [0, .25] -> [.125, .25]
    # tol = 0: the bracket stops when it is one float wide (it would halve forever otherwise)
    w = vertex_half_width(spec, gains, tol=0.0)
    w3 = vertex_half_width(spec, gains)
    assert vertex_box_ok(spec, gains, dict.fromkeys(free, w))
    assert w3 <= w <= w3 * (1 + 1e-3) / (1 - 1e-3)
    assert 0.125 <= w < 0.25


def test_an_axis_with_two_candidates_is_searched_too() -> None:
    """The small spec with yaw's angle P held to [2.1, 2.3] (a made-up stack range): yaw
    retaining -3 with residue r has P_angle = k5 / k6 = 3 |r| / (3 + |r|), which is inside only
    for r = -7.67 (2.156) and r = -9.25 (2.265) of the band grid (-6.08 gives 2.009, -10.83
    gives 2.349). Both boxes are equally wide to 0.1 % (the pairs bind, widths by
    eigenvalues), so the residue margin decides: -9.25, 5 from gamma (capped), over -7.67."""
    from mavquad.stacks import CascadeLimits

    wide = ("P", 0.0, 1e9)
    limits = CascadeLimits("T", (wide, wide, ("YAW_P", 2.1, 2.3)), (wide, wide, wide))
    spec = _small_spec(limits=limits)
    grid = [-4.5 - i * 9.5 / 6 for i in range(7)]
    inside = [r for r in grid if 2.1 <= 3 * abs(r) / (3 + abs(r)) <= 2.3]
    assert inside == pytest.approx([-4.5 - 2 * 9.5 / 6, -9.25])
    first = plan_axes(spec)[0]
    assert [p.residues[0].real for p in first[2]] == pytest.approx(inside)
    pitch = {"k3": 17.0 / B[1], "k4": 8.0 / B[1]}
    widths = [_width_by_eigenvalues(spec, {**spec.fixed, **pitch, "k5": -3 * r / B[2],
                                           "k6": (3 - r) / B[2]}) for r in inside]
    assert round(widths[0], 3) == round(widths[1], 3)
    ret = design_retention(spec)
    assert ret.plans[2].retained == (complex(-3.0),)
    assert ret.plans[2].residues[0] == pytest.approx(-9.25, abs=1e-12)
    assert ret.gains["k5"] == pytest.approx(-3 * -9.25 / B[2], rel=1e-12)


def test_flown_judge_is_strict_at_exactly_the_radius_and_gamma_less_the_hold_margin() -> None:
    """Continuous control with lag 1/16 s (lambda = 16 exactly) on a unit-b airframe: each
    axis's continuous equivalent is s^3 + 16 s^2 + 16 k_rate s + 16 k_angle. Roll and pitch
    (s + 4)(s + 5)(s + 7) = s^3 + 16 s^2 + 83 s + 140; yaw with k_angle = 0 and
    16 k_rate = 39 is s (s + 3)(s + 13), whose companion matrix has an all-zero column, so
    LAPACK returns 0, -3 and -13 exactly. Desired d retained by the root 0 (|d| from it):
    |d| = radius - ZOH_MARGIN_FLOOR exactly is refused, as is the residue -3 at exactly
    gamma - ZOH_MARGIN_FLOOR (gamma = -2.998); a hair inside either is accepted."""
    one = dataclasses.replace(AF, ixx_kg_m2=0.25, iyy_kg_m2=0.25, izz_kg_m2=0.25, arm_m=0.25)
    np.testing.assert_array_equal(one.b(), [1.0, 1.0, 1.0])
    plant = FlownPlant(0.0625, 0.0, 0)
    assert 1.0 / plant.equivalent_lag_s() == 16.0
    point = UncertaintySet("paper", ((0.0, 0.0), (0.0, 0.0)))
    gains = {"k1": 140 / 16, "k2": 83 / 16, "k3": 140 / 16, "k4": 83 / 16, "k5": 0.0,
             "k6": 39 / 16}

    def judge(d: float, gamma: float, radius: float) -> bool:
        spec = DesignSpec(one, desired=(d,), gamma=gamma, radius=radius, plant=plant,
                          uncertainty=point)
        return vertex_box_ok(spec, gains, {})

    on_circle = -(0.01 - ZOH_MARGIN_FLOOR)
    assert judge(on_circle, -2.0, 0.01) is False
    assert judge(on_circle, -2.0, 0.0100001) is True
    assert -2.998 - ZOH_MARGIN_FLOOR == -3.0
    assert judge(-0.001, -2.998, 0.01) is False
    assert judge(-0.001, -2.9979, 0.01) is True


def test_the_reported_residues_are_the_poles_left_after_each_desired_takes_its_own() -> None:
    """Desired -10 and -1 +- 5i (gamma -10); yaw held by fixed gains on
    s^2 + 21 s + 135.25 = (s + 10.5)^2 + 25, residues -10.5 +- 5i. The nominal poles are the
    three desired ones, yaw's pair and the residue of the axis retaining -10 (on the band,
    real, at or left of -10.5). The residues reported are the three poles other than the
    desired ones, each farther than the radius from every desired pole; -10.5 + 5i is nearer
    to 1 + 5i (the mirror of -1 - 5i) than -10 is, so matching mirrors would report -10."""
    b = B
    spec = DesignSpec(AF, desired=(-10.0, complex(-1, 5), complex(-1, -5)), gamma=-10.0,
                      radius=0.6, fixed={"k5": 135.25 / b[2], "k6": 21.0 / b[2]},
                      uncertainty=UncertaintySet("paper", ((0.0, 0.0), (0.0, 0.0))))
    yaw = np.roots([1.0, 21.0, 135.25])
    np.testing.assert_allclose(np.sort_complex(yaw), [-10.5 - 5j, -10.5 + 5j], atol=1e-12)
    assert abs((1 + 5j) - (-10.5 + 5j)) < abs((1 + 5j) - (-10.0))
    ret = design_retention(spec)
    assert ret.residues.size == 3
    for z in ret.residues:
        assert min(abs(z - d) for d in spec.desired) > spec.radius
    for y in yaw:
        assert min(abs(z - y) for z in ret.residues) < 1e-9
    real = [z for z in ret.residues if abs(z.imag) < 1e-9]
    assert len(real) == 1
    assert real[0].real <= -10.5 + 1e-9


def test_the_search_sweeps_the_axes_exactly_twice() -> None:
    """Roll held on -2 +- 2i; pitch retains -1 and yaw -0.5 (made-up angle-P ranges leave only
    that assignment), each with a residue r_k = -5.1 - 0.1 k on the band, near enough to the
    gamma line -5 to bind: each axis's box width W(k) grows with k. Roll's gains are fixed and
    the axes decoupled (q = 0), so the box of a choice (kp, ky) is as wide as the narrower
    axis, min(Wp(kp), Wy(ky)), each W judged alone (the other axis fixed). The widths
    interleave (Wp(k) < Wy(k) < Wp(k + 1)), so each sweep moves each axis one step: the
    documented search (first candidates, then two sweeps keeping the strictly better score)
    ends at (2, 2), residues -5.3, where a third sweep would still move pitch to -5.4."""
    from mavquad.stacks import CascadeLimits

    wide = ("P", 0.0, 1e9)
    limits = CascadeLimits("T", (wide, ("PIT_P", 0.7, 1.0), ("YAW_P", 0.4, 0.5)),
                           (wide, wide, wide))
    roll = {"k1": 8.0 / B[0], "k2": 4.0 / B[0]}
    spec = DesignSpec(AF, desired=(*PAIR, -0.5, -1.0), gamma=-5.0, radius=0.2, fixed=roll,
                      band_width=0.7, band_margin=0.1, limits=limits,
                      uncertainty=UncertaintySet("paper", ((0.0, 0.0), (0.0, 0.0))))
    grid = [-5.1 - 0.1 * k for k in range(7)]

    def axis(i: int, d: float, r: float) -> dict[str, float]:  # (s - d)(s - r) over b_i
        return {f"k{2 * i + 1}": d * r / B[i], f"k{2 * i + 2}": -(d + r) / B[i]}

    def alone(i: int, d: float, r: float, other: dict[str, float]) -> float:
        held = dataclasses.replace(spec, fixed={**roll, **other})
        return vertex_half_width(held, {**roll, **other, **axis(i, d, r)})

    wp = [alone(1, -1.0, r, axis(2, -0.5, grid[6])) for r in grid]
    wy = [alone(2, -0.5, r, axis(1, -1.0, grid[6])) for r in grid]
    assert wp[0] < wy[0] < wp[1] < wy[1] < wp[2] < wy[2] < wp[3]

    def score(kp: int, ky: int) -> tuple[float, float]:
        return (round(min(wp[kp], wy[ky]), 3), min(0.1 + 0.1 * min(kp, ky), 0.35))

    def search(sweeps: int) -> list[int]:
        choice = [0, 0]
        best = score(*choice)
        for _ in range(sweeps):
            for i in range(2):
                for k in range(7):
                    trial = list(choice)
                    trial[i] = k
                    if score(*trial) > best:
                        best, choice = score(*trial), trial
        return choice

    assert search(2) == [2, 2]
    assert search(3)[0] == 3  # a third sweep would still move pitch
    ret = design_retention(spec)
    assert ret.plans[1].retained == (complex(-1.0),)
    assert ret.plans[2].retained == (complex(-0.5),)
    assert ret.plans[1].residues[0] == pytest.approx(grid[2], abs=1e-12)
    assert ret.plans[2].residues[0] == pytest.approx(grid[2], abs=1e-12)
