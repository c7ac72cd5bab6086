"""Tests written against the mutants of ``mavquad/flown.py`` (#17, ``make mutate
MODULE=mavquad/flown.py``), each fast (the tests of ``tests/test_flown.py`` need a full design).

References computed here: the one-line messages a user sees; the boxes on b = l / I and on
lambda = 1 / (tau + T / 2 + d T) by hand; an axis's continuous characteristic polynomial
(s^2 (s + lambda) + lambda b (k_rate s + k_angle)) expanded by hand; the sampled loop (with its
delay) discretised and closed by python-control; the continuous equivalent's poles as LAPACK's
eigenvalues of a 9-state closed-loop matrix written out here (rigid body, q at the model's
positions, a first-order lag per axis); members of a certified box judged by those eigenvalues.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import control
import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError
from mavquad.flown import (
    PhysicalSet,
    axis_options,
    certified_statement,
    certify_flown_box,
    member_poles,
)
from mavquad.model import UncertaintySet
from mavquad.plant import FlownPlant

AF = Airframe.paper()
B = AF.b()
T = 0.004  # 250 Hz
NAMES = ("k1", "k2", "k3", "k4", "k5", "k6")
LAYOUT = (("k1", "k2", None, None, None, None), (None, None, "k3", "k4", None, None),
          (None, None, None, None, "k5", "k6"))
GRID = np.linspace(-4.5, -14.0, 7)  # the band grid of gamma -4, from the gamma line outwards
PAIR = (complex(-2, -2), complex(-2, 2))
PAIR_B = (complex(-4, -1), complex(-4, 1))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"inertia_rel": 0.5}, "inertia uncertainty must be a fraction in [0, 0.5), got 0.5"),
    ({"inertia_rel": -0.01}, "inertia uncertainty must be a fraction in [0, 0.5), got -0.01"),
    ({"inertia_rel": math.inf}, "inertia uncertainty must be a fraction in [0, 0.5), got inf"),
    ({"arm_rel": math.nan}, "arm uncertainty must be a fraction in [0, 0.5), got nan"),
    ({"arm_rel": 0.5}, "arm uncertainty must be a fraction in [0, 0.5), got 0.5"),
    ({"lag_s": (0.0, 0.02)}, "lag range must satisfy 0 < lo <= hi (s), got (0.0, 0.02)"),
    ({"lag_s": (0.03, 0.02)}, "lag range must satisfy 0 < lo <= hi (s), got (0.03, 0.02)"),
    ({"lag_s": (0.01, math.inf)}, "lag range must satisfy 0 < lo <= hi (s), got (0.01, inf)"),
    ({"lag_s": (math.nan, 0.02)}, "lag range must satisfy 0 < lo <= hi (s), got (nan, 0.02)"),
])
def test_physical_set_refuses_in_exactly_one_line(kwargs: dict[str, object], message: str
                                                  ) -> None:
    with pytest.raises(DesignInputError) as err:
        PhysicalSet(**kwargs)  # type: ignore[arg-type]
    assert str(err.value) == message


def test_physical_set_boxes_by_hand() -> None:
    edge = PhysicalSet(inertia_rel=0.0, arm_rel=0.4999, lag_s=(0.02, 0.02))  # accepted
    assert edge.is_point is False  # the arm range alone is uncertainty
    ps = PhysicalSet(inertia_rel=0.1, arm_rel=0.05, lag_s=(0.01, 0.03))
    plant = FlownPlant(0.02, 250.0, 0)
    assert ps.lag_range(plant) == (0.01, 0.03)
    assert PhysicalSet().lag_range(plant) == (0.02, 0.02)  # the plant's own lag
    for conv in ("arm_over_inertia", "unit_arm"):
        b = AF.b(conv)
        # low end: shortest arm over largest inertia; high end: longest arm over smallest
        want = np.column_stack([b * 0.95 / 1.1, b * 1.05 / 0.9])
        np.testing.assert_allclose(ps.b_bounds(AF, conv), want, rtol=1e-12)
    # lambda = 1 / (tau + T / 2 + d T): the longest lag gives the low end
    np.testing.assert_allclose(ps.lam_bounds(plant), np.tile([1 / 0.032, 1 / 0.012], (3, 1)),
                               rtol=1e-12)
    np.testing.assert_allclose(ps.lam_bounds(FlownPlant(0.02, 250.0, 2)),
                               np.tile([1 / 0.040, 1 / 0.020], (3, 1)), rtol=1e-12)
    np.testing.assert_allclose(PhysicalSet().lam_bounds(FlownPlant(0.02, 0.0, 0)),
                               np.full((3, 2), 1 / 0.02), rtol=1e-12)  # continuous: tau
    assert PhysicalSet().is_point
    assert PhysicalSet(lag_s=(0.03, 0.03)).is_point
    assert not PhysicalSet(inertia_rel=0.01).is_point
    assert not PhysicalSet(arm_rel=0.01).is_point
    assert not PhysicalSet(lag_s=(0.02, 0.021)).is_point
    assert ps.to_dict() == {"inertia_rel": 0.1, "arm_rel": 0.05, "lag_s": [0.01, 0.03]}
    assert PhysicalSet().to_dict() == {"inertia_rel": 0.0, "arm_rel": 0.0, "lag_s": None}


def _axis_poles(b: float, k_angle: float, k_rate: float, plant: FlownPlant) -> np.ndarray:
    """One axis (x, x', a), a' = (u - a) / tau, sampled by python-control with the plant's
    delay as z^-d, loop closed there, z mapped back by s = log(z) / T."""
    lag = plant.lag_s
    a = np.array([[0, 1, 0], [0, 0, b], [0, 0, -1 / lag]])
    bm = np.array([[0], [0], [1 / lag]])
    c = np.array([[k_angle, k_rate, 0.0]])
    sysd = control.c2d(control.ss(a, bm, c, 0), plant.period_s, "zoh")
    for _ in range(plant.delay_periods):
        sysd = sysd * control.tf([1], [1, 0], plant.period_s)
    cl = control.feedback(sysd, 1)
    return np.log(np.asarray(control.poles(cl), dtype=complex)) / plant.period_s


def _matches(poles: np.ndarray, want: tuple[complex, ...], atol: float) -> list[complex]:
    """Take each of ``want`` from ``poles`` (nearest, within atol); return what is left."""
    left = list(poles)
    for z in want:
        j = min(range(len(left)), key=lambda m: abs(left[m] - z))
        assert abs(left[j] - z) < atol, (z, left)
        left.pop(j)
    return left


@pytest.mark.parametrize("plant", [FlownPlant(), FlownPlant(0.02, 250.0, 1)],
                         ids=["lockstep", "one period late"])
def test_axis_options_retain_exactly_on_the_sampled_plant(plant: FlownPlant) -> None:
    n_poles = 3 + plant.delay_periods
    b = B[0]
    # a pair: both gains, one option, the other poles are the residues
    opts, why = axis_options(b, plant, None, None, PAIR, GRID)
    assert why == ""
    assert len(opts) == 1
    ka, kr, res = opts[0]
    left = _matches(_axis_poles(b, ka, kr, plant), (*PAIR, *res), 1e-6)
    assert not left
    assert len(res) == n_poles - 2
    # a real pole: one option per grid point, placed there; the rest are residues
    opts, why = axis_options(b, plant, None, None, (complex(-3),), GRID)
    assert why == ""
    assert len(opts) == 7
    for (ka, kr, res), r in zip(opts, GRID, strict=True):
        assert any(abs(z - r) < 1e-6 for z in res)
        assert not _matches(_axis_poles(b, ka, kr, plant), (complex(-3), *res), 1e-6)
        assert len(res) == n_poles - 1
    # nothing retained: two grid points per option, 21 of them
    opts, why = axis_options(b, plant, None, None, (), GRID)
    assert len(opts) == 21
    for (ka, kr, res), (r1, r2) in zip(opts, itertools.combinations(GRID, 2), strict=True):
        assert not _matches(_axis_poles(b, ka, kr, plant), res, 1e-6)
        assert sum(abs(z - r1) < 1e-6 for z in res) == 1
        assert sum(abs(z - r2) < 1e-6 for z in res) == 1
        assert len(res) == n_poles


def test_axis_options_keep_fixed_gains_and_refuse_what_they_cannot_retain() -> None:
    plant = FlownPlant()
    b = B[1]
    ((ka, kr, _),), _ = axis_options(b, plant, None, None, (complex(-3),), GRID[:1])
    # the angle gain fixed at that value: the rate gain follows, one option, -3 retained
    opts, why = axis_options(b, plant, ka, None, (complex(-3),), GRID)
    assert why == ""
    assert len(opts) == 1
    assert opts[0][0] == ka
    assert opts[0][1] == pytest.approx(kr, rel=1e-9)
    # the rate gain fixed: likewise
    opts, _ = axis_options(b, plant, None, kr, (complex(-3),), GRID)
    assert len(opts) == 1
    assert opts[0][1] == kr
    assert opts[0][0] == pytest.approx(ka, rel=1e-9)
    # both fixed and consistent with -3: kept as they are
    opts, _ = axis_options(b, plant, ka, kr, (complex(-3),), GRID)
    assert [(o[0], o[1]) for o in opts] == [(ka, kr)]
    assert not _matches(_axis_poles(b, ka, kr, plant), (complex(-3), *opts[0][2]), 1e-6)
    # both fixed, nothing to retain: the poles they place are the residues
    opts, _ = axis_options(b, plant, 0.005, 0.003, (), GRID)
    assert [(o[0], o[1]) for o in opts] == [(0.005, 0.003)]
    assert not _matches(_axis_poles(b, 0.005, 0.003, plant), opts[0][2], 1e-6)
    # one gain fixed, nothing retained: the other places one grid point, 7 options
    opts, _ = axis_options(b, plant, 0.005, None, (), GRID)
    assert len(opts) == 7
    assert all(o[0] == 0.005 for o in opts)
    for (_, k_rate, res), r in zip(opts, GRID, strict=True):
        assert any(abs(z - r) < 1e-6 for z in res)
        assert not _matches(_axis_poles(b, 0.005, k_rate, plant), res, 1e-6)
    # what they cannot retain: named in one line
    assert axis_options(b, plant, 0.005, 0.003, (complex(-3),), GRID) == (
        [], "fixed gains cannot retain -3+0i on the flown plant")
    assert axis_options(b, plant, 0.005, None, PAIR, GRID) == (
        [], "fixed gains cannot retain -2-2i, -2+2i on the flown plant")
    assert axis_options(b, plant, None, 0.003, PAIR_B[::-1], GRID) == (
        [], "fixed gains cannot retain -4+1i, -4-1i on the flown plant")


def test_axis_options_on_continuous_control_with_lag_by_hand() -> None:
    # s^2 (s + lam) + lam b (k_rate s + k_angle) with lam = 1 / 0.02 = 50; retaining -2 +- 2i:
    # (s^2 + 4 s + 8)(s - r) = s^3 + (4 - r) s^2 + (8 - 4 r) s - 8 r, so r = 4 - 50 = -46,
    # k_angle = -8 r / (50 b), k_rate = (8 - 4 r) / (50 b)
    plant = FlownPlant(0.02, 0.0, 0)
    b = B[2]
    opts, why = axis_options(b, plant, None, None, PAIR, GRID)
    assert why == ""
    assert len(opts) == 1
    ka, kr, res = opts[0]
    assert ka == pytest.approx(368 / (50 * b), rel=1e-9)
    assert kr == pytest.approx(192 / (50 * b), rel=1e-9)
    assert len(res) == 1
    assert res[0] == pytest.approx(-46.0, abs=1e-9)
    # a real pole -3 and a grid point r: the roots sum to -lam, so the third is x = -47 - r;
    # lam b k_angle = -(-3) r x and lam b k_rate = -3 r - 3 x + r x
    opts, _ = axis_options(b, plant, None, None, (complex(-3),), GRID)
    assert len(opts) == 7
    for (ka, kr, res), r in zip(opts, GRID, strict=True):
        x = -47.0 - r
        assert sorted(z.real for z in res) == pytest.approx(sorted([r, x]), abs=1e-7)
        assert ka == pytest.approx(3 * r * x / (50 * b), rel=1e-9)
        assert kr == pytest.approx((-3 * r - 3 * x + r * x) / (50 * b), rel=1e-9)


def _equivalent_matrix(unc_model: str, q: np.ndarray, k: np.ndarray, b: np.ndarray,
                       lam: np.ndarray) -> np.ndarray:
    """Closed loop of the rigid body (q at the model's positions) with a' = lam (u - a) on
    each axis and u = -K x: 9 states, x then a_roll, a_pitch, a_yaw."""
    out = np.zeros((9, 9))
    out[:6, :6] = UncertaintySet(unc_model).a_of_q(q)  # type: ignore[arg-type]
    for i in range(3):
        out[2 * i + 1, 6 + i] = b[i]
        out[6 + i, :6] = -lam[i] * k[i]
        out[6 + i, 6 + i] = -lam[i]
    return out


def _k(g: np.ndarray) -> np.ndarray:
    k = np.zeros((3, 6))
    for i in range(3):
        k[i, 2 * i], k[i, 2 * i + 1] = g[2 * i], g[2 * i + 1]
    return k


def _sorted(p: np.ndarray) -> np.ndarray:
    return np.array(sorted(p, key=lambda z: (round(z.real, 5), round(z.imag, 5))))


@pytest.mark.parametrize("model", ["gyro", "paper"])
def test_member_poles_of_the_continuous_equivalent_are_the_9_state_eigenvalues(model: str
                                                                              ) -> None:
    rng = np.random.default_rng(7)
    n = 6
    g = np.array([0.0019, 0.001, 0.0037, 0.0018, 0.005, 0.0025]) * (1 + 0.3 * rng.random((n, 6)))
    q = rng.uniform(-0.6, 0.6, (n, 2))
    b = B * (1 + 0.2 * rng.random((n, 3)))
    lam = rng.uniform(30, 60, (n, 3))
    poles = member_poles(LAYOUT, NAMES, g, q, b, lam, model)
    assert poles.shape == (n, 9)
    for m in range(n):
        ref = np.linalg.eigvals(_equivalent_matrix(model, q[m], _k(g[m]), b[m], lam[m]))
        np.testing.assert_allclose(_sorted(poles[m]), _sorted(ref), rtol=1e-7, atol=1e-7)
    # names in another order and a structural zero (no yaw angle gain): the layout decides
    names = ("k6", "k5", "k4", "k3", "k2", "k1")
    layout = (("k1", "k2", None, None, None, None), (None, None, "k3", "k4", None, None),
              (None, None, None, None, None, "k6"))
    g2 = g[:, ::-1].copy()
    poles2 = member_poles(layout, names, g2, q, b, lam, model)
    for m in range(n):
        k = _k(g[m])
        k[2, 4] = 0.0
        ref = np.linalg.eigvals(_equivalent_matrix(model, q[m], k, b[m], lam[m]))
        np.testing.assert_allclose(_sorted(poles2[m]), _sorted(ref), rtol=1e-7, atol=1e-7)


def test_member_poles_exact_are_python_controls_sampled_loop() -> None:
    plant = FlownPlant()
    g = np.array([[0.0019, 0.001, 0.0037, 0.0018, 0.005, 0.0025],
                  [0.0025, 0.0013, 0.003, 0.0015, 0.004, 0.002]])
    b = np.vstack([B, B * 1.05])
    lag = np.array([[0.02, 0.02, 0.02], [0.018, 0.022, 0.025]])
    poles = member_poles(LAYOUT, NAMES, g, np.zeros((2, 2)), b, None, "gyro", plant=plant,
                         lag_s=lag, exact=True)
    assert poles.shape == (2, 9)
    for m in range(2):
        ref = []
        for i in range(3):
            axis = FlownPlant(float(lag[m, i]), 250.0, 0)
            ref.extend(_axis_poles(b[m, i], g[m, 2 * i], g[m, 2 * i + 1], axis))
        np.testing.assert_allclose(_sorted(poles[m]), _sorted(np.array(ref)), atol=1e-6)
    with pytest.raises(DesignInputError) as err:
        member_poles(LAYOUT, NAMES, g, np.zeros((2, 2)), b, None, "gyro", exact=True)
    assert str(err.value) == "exact poles need the plant and the lags"
    with pytest.raises(DesignInputError) as err:
        member_poles(LAYOUT, NAMES, g, np.zeros((2, 2)), b, None, "gyro", plant=plant,
                     exact=True)
    assert str(err.value) == "exact poles need the plant and the lags"
    with pytest.raises(DesignInputError) as err:
        member_poles(LAYOUT, NAMES, g, np.zeros((2, 2)), b, None, "gyro")
    assert str(err.value) == "the continuous equivalent needs lambda"


def test_certified_statement_in_physical_units() -> None:
    ps = PhysicalSet(inertia_rel=0.01, arm_rel=0.02, lag_s=(0.018, 0.022))
    # |Omega_r| <= q I_min / J_r with I_min = min(Ixx, Iyy) (1 - 0.01)
    omega = 0.6 * min(AF.ixx_kg_m2, AF.iyy_kg_m2) * 0.99 / AF.jr_kg_m2
    assert certified_statement(0.1, -3.0, ps, FlownPlant(), 0.6, AF) == (
        "retained poles within 0.1 and residues left of -3 rad/s for every gain in the box "
        "and every vehicle with inertia within +-1.0%, arm within +-2.0%, actuator lag in "
        f"[18, 22] ms, |q| <= 0.6 1/s (|Omega_r| <= {omega:.3g} rad/s), 250 Hz zero-order hold")
    one = certified_statement(0.25, -2.5, PhysicalSet(), FlownPlant(0.02, 400.0, 2), 0.3, AF)
    assert one.endswith("actuator lag in 20 ms, |q| <= 0.3 1/s (|Omega_r| <= "
                        f"{0.3 * min(AF.ixx_kg_m2, AF.iyy_kg_m2) / AF.jr_kg_m2:.3g} rad/s), "
                        "400 Hz zero-order hold + 2 period delay")
    assert "inertia within +-0.0%, arm within +-0.0%" in one
    no_rotor = dataclasses.replace(AF, jr_kg_m2=0.0)  # no rotor inertia: any Omega_r
    cont = certified_statement(0.1, -3.0, PhysicalSet(), FlownPlant(0.02, 0.0, 0), 0.6,
                               no_rotor)
    assert cont.endswith("(|Omega_r| <= inf rad/s), continuous control")


DESIRED = (*PAIR, *PAIR_B, complex(-3))
RADIUS, GAMMA = 0.6, -4.0
Q_BOUNDS = np.array([[-0.1, 0.1], [-0.1, 0.1]])
LAM_NOM = np.full(3, 1 / 0.022)


def _retaining_gains() -> dict[str, float]:
    """Roll on -2 +- 2i, pitch on -4 +- i, yaw on -3 with a residue at -9.25, on the flown
    plant (checked against python-control in the tests above)."""
    plant = FlownPlant()
    (r,), _ = axis_options(B[0], plant, None, None, PAIR, GRID)
    (p,), _ = axis_options(B[1], plant, None, None, PAIR_B, GRID)
    y = axis_options(B[2], plant, None, None, (complex(-3),), GRID)[0][3]
    return {"k1": r[0], "k2": r[1], "k3": p[0], "k4": p[1], "k5": y[0], "k6": y[1]}


def _meets(poles: np.ndarray) -> bool:
    left = list(poles)
    for d in DESIRED:
        j = min(range(len(left)), key=lambda m: abs(left[m] - d))
        if abs(left[j] - d) >= RADIUS:
            return False
        left.pop(j)
    return all(z.real < GAMMA for z in left)


def _members(box: dict[str, tuple[float, float]], b_bounds: np.ndarray, lam_bounds: np.ndarray,
             q_bounds: np.ndarray, n_random: int, seed: int = 3) -> list[tuple[np.ndarray, ...]]:
    """Every vertex of gains x b x lambda x q (the 2^17 are too many: the gains' and
    q's vertices with b and lambda at their joint low and high ends) and random members."""
    glo = np.array([box[n][0] for n in NAMES])
    ghi = np.array([box[n][1] for n in NAMES])
    out = []
    for bits in itertools.product((0, 1), repeat=8):
        g = np.where(np.array(bits[:6]) == 1, ghi, glo)
        q = np.array([q_bounds[0, bits[6]], q_bounds[1, bits[7]]])
        for e in (0, 1):
            out.append((g, q, b_bounds[:, e], lam_bounds[:, 1 - e]))
    rng = np.random.default_rng(seed)
    for _ in range(n_random):
        out.append((glo + (ghi - glo) * rng.random(6),
                    q_bounds[:, 0] + np.ptp(q_bounds, axis=1) * rng.random(2),
                    b_bounds[:, 0] + np.ptp(b_bounds, axis=1) * rng.random(3),
                    lam_bounds[:, 0] + np.ptp(lam_bounds, axis=1) * rng.random(3)))
    return out


def _certify(box: dict[str, tuple[float, float]], b_bounds: np.ndarray, lam_bounds: np.ndarray,
             q_bounds: np.ndarray = Q_BOUNDS, model: str = "gyro",
             b_nominal: np.ndarray = B, lam_nominal: np.ndarray = LAM_NOM,
             gains: dict[str, float] | None = None):  # type: ignore[no-untyped-def]
    return certify_flown_box(LAYOUT, NAMES, box, gains or _retaining_gains(), b_bounds,
                             lam_bounds, q_bounds, model, DESIRED, RADIUS, GAMMA, b_nominal,
                             lam_nominal)


def test_certified_flown_box_holds_on_every_member_tried() -> None:
    g = _retaining_gains()
    box = {n: (v * 0.997, v * 1.003) for n, v in g.items()}
    ps = PhysicalSet(inertia_rel=0.001, lag_s=(0.0195, 0.0205))
    bb, lb = ps.b_bounds(AF, "arm_over_inertia"), ps.lam_bounds(FlownPlant())
    res = _certify(box, bb, lb)
    assert res.passed, res.reason
    assert res.reason == ""
    assert res.vertices == 2 ** 9 + 2 ** 4  # the roll-pitch factor's and the yaw factor's
    assert res.segments > 0
    assert res.min_margin > 1.0
    worst = 0.0
    for g_m, q_m, b_m, lam_m in _members(box, bb, lb, Q_BOUNDS, 100):
        poles = np.linalg.eigvals(_equivalent_matrix("gyro", q_m, _k(g_m), b_m, lam_m))
        assert _meets(poles)
        worst = max(worst, float(np.abs(poles).max()))
    assert res.root_bound >= worst  # Fujiwara's bound holds every root's modulus
    # the paper's positions: q does not enter the roll-pitch factor, its axis collapses
    paper = _certify(box, bb, lb, model="paper")
    assert paper.vertices in (2 ** 8 + 2 ** 4, 2 ** 8)


def _point_box(g: dict[str, float]) -> dict[str, tuple[float, float]]:
    return {n: (v, v) for n, v in g.items()}


@pytest.mark.parametrize("which", ["k1", "k2", "k3", "k4", "k5", "k6", "b1", "b2", "b3",
                                   "lam1", "lam2", "lam3", "q"])
def test_certificate_refuses_when_one_range_alone_breaks_a_member(which: str) -> None:
    """Every other range a point; this one widened until a vertex member fails by the
    eigenvalues: the certificate must refuse (a mutant that drops or misplaces the range
    certifies it)."""
    g = _retaining_gains()
    for scale in (0.05, 0.1, 0.2, 0.4, 0.8):
        box = _point_box(g)
        bb = np.column_stack([B, B])
        lb = np.column_stack([LAM_NOM, LAM_NOM])
        qb = np.zeros((2, 2))
        if which.startswith("k"):
            box[which] = (g[which] * (1 - scale), g[which] * (1 + scale))
        elif which.startswith("b"):
            i = int(which[1]) - 1
            bb[i] = B[i] * (1 - scale), B[i] * (1 + scale)
        elif which.startswith("lam"):
            i = int(which[3]) - 1
            lb[i] = LAM_NOM[i] * (1 - scale), LAM_NOM[i] * (1 + scale)
        else:
            qb = np.array([[-1.0, 1.0], [-1.0, 1.0]]) * 40 * scale
        members = _members(box, bb, lb, qb, 0)
        mats = np.array([_equivalent_matrix("gyro", m[1], _k(m[0]), m[2], m[3])
                         for m in members])
        broken = [p for p in np.linalg.eigvals(mats) if not _meets(p)]
        if broken:
            break
    assert broken, which
    res = _certify(box, bb, lb, q_bounds=qb)
    assert not res.passed
    assert res.reason


@pytest.mark.parametrize(("axis", "what"), [(0, "b"), (2, "b"), (1, "lam"), (2, "lam")])
def test_certificate_checks_the_counts_on_the_nominal_member(axis: int, what: str) -> None:
    """A nominal vehicle whose b or lambda on one axis misses the retained poles (its gains
    were placed for the other value): refused on the counts, whatever the box."""
    g = _retaining_gains()
    b_nom, lam_nom = B.copy(), LAM_NOM.copy()
    if what == "b":
        b_nom[axis] *= 3.0
    else:
        lam_nom[axis] *= 0.2
    k = _k(np.array([g[n] for n in NAMES]))
    assert not _meets(np.linalg.eigvals(_equivalent_matrix("gyro", np.zeros(2), k, b_nom,
                                                           lam_nom)))
    res = _certify(_point_box(g), np.column_stack([B, B]), np.column_stack([LAM_NOM, LAM_NOM]),
                   q_bounds=np.zeros((2, 2)), b_nominal=b_nom, lam_nominal=lam_nom)
    assert not res.passed
    assert res.reason.startswith("nominal ")


def test_certificate_passes_the_point_box_of_the_true_nominal_vehicle() -> None:
    g = _retaining_gains()
    res = _certify(_point_box(g), np.column_stack([B, B]), np.column_stack([LAM_NOM, LAM_NOM]),
                   q_bounds=np.zeros((2, 2)))
    assert res.passed, res.reason
    assert res.vertices == 2  # every range a point: one vertex per factor


def _sampled_reference(model: str, q: np.ndarray, k: np.ndarray, b: np.ndarray,
                       lag: np.ndarray) -> np.ndarray:
    """The whole 9-state plant (rigid body with q at the model's positions, a first-order lag
    per axis) discretised by python-control with a zero-order hold, u = -K x closed there."""
    a = np.zeros((9, 9))
    a[:6, :6] = UncertaintySet(model).a_of_q(q)  # type: ignore[arg-type]
    bm = np.zeros((9, 3))
    for i in range(3):
        a[2 * i + 1, 6 + i] = b[i]
        a[6 + i, 6 + i] = -1 / lag[i]
        bm[6 + i, i] = 1 / lag[i]
    sysd = control.c2d(control.ss(a, bm, np.eye(9), 0), T, "zoh")
    kk = np.zeros((3, 9))
    kk[:, :6] = k
    z = np.linalg.eigvals(sysd.A - sysd.B @ kk)
    return np.log(z.astype(complex)) / T


@pytest.mark.parametrize("model", ["gyro", "paper"])
def test_member_poles_exact_with_gyroscopic_coupling(model: str) -> None:
    g = np.array([[0.0019, 0.001, 0.0037, 0.0018, 0.005, 0.0025],
                  [0.0025, 0.0013, 0.003, 0.0015, 0.004, 0.002],
                  [0.002, 0.0011, 0.0033, 0.0016, 0.0045, 0.0022]])
    q = np.array([[0.6, -0.6], [0.3, 0.5], [-0.5, 0.2]])
    b = np.vstack([B, B * 1.05, B * 0.97])
    lag = np.array([[0.02] * 3, [0.018, 0.022, 0.025], [0.021] * 3])
    poles = member_poles(LAYOUT, NAMES, g, q, b, None, model, plant=FlownPlant(), lag_s=lag,
                         exact=True)
    assert poles.shape == (3, 9)
    for m in range(3):
        ref = _sampled_reference(model, q[m], _k(g[m]), b[m], lag[m])
        np.testing.assert_allclose(_sorted(poles[m]), _sorted(ref), atol=1e-6)


@pytest.mark.parametrize("n", [1, 5])
def test_member_poles_of_any_batch_size(n: int) -> None:
    rng = np.random.default_rng(n)
    g = np.array([0.0019, 0.001, 0.0037, 0.0018, 0.005, 0.0025]) * (1 + 0.3 * rng.random((n, 6)))
    q = rng.uniform(-0.6, 0.6, (n, 2))
    b = B * (1 + 0.2 * rng.random((n, 3)))
    lam = rng.uniform(30, 60, (n, 3))
    poles = member_poles(LAYOUT, NAMES, g, q, b, lam, "gyro")
    assert poles.shape == (n, 9)
    for m in range(n):
        ref = np.linalg.eigvals(_equivalent_matrix("gyro", q[m], _k(g[m]), b[m], lam[m]))
        np.testing.assert_allclose(_sorted(poles[m]), _sorted(ref), rtol=1e-7, atol=1e-7)


def test_the_roll_pitch_factor_sees_q_only_through_its_product() -> None:
    """With q1 at (phi'', theta') and q2 at (theta'', phi'), the roll-pitch block's polynomial
    depends on q1 q2 alone (checked here on the eigenvalues): two q boxes with the same range
    of products give the same certificate, whatever their corners."""
    g = _retaining_gains()
    k = _k(np.array([g[n] for n in NAMES]))
    e1 = np.linalg.eigvals(_equivalent_matrix("gyro", np.array([0.3, 0.5]), k, B, LAM_NOM))
    e2 = np.linalg.eigvals(_equivalent_matrix("gyro", np.array([0.15, 1.0]), k, B, LAM_NOM))
    np.testing.assert_allclose(_sorted(e1), _sorted(e2), atol=1e-8)
    box = {n: (v * 0.998, v * 1.002) for n, v in g.items()}
    bb = np.column_stack([B, B])
    lb = np.column_stack([LAM_NOM, LAM_NOM])
    # q1 in [0.1, 0.3], q2 in [-0.2, 0.5]: products -0.02, 0.05, -0.06, 0.15 -> [-0.06, 0.15]
    first = _certify(box, bb, lb, q_bounds=np.array([[0.1, 0.3], [-0.2, 0.5]]))
    same = _certify(box, bb, lb, q_bounds=np.array([[-0.06, 0.15], [1.0, 1.0]]))
    assert first.passed, first.reason
    assert (first.passed, first.segments, first.vertices) == (same.passed, same.segments,
                                                              same.vertices)
    assert first.min_margin == pytest.approx(same.min_margin, rel=1e-12)
    # a product range that excludes those members: not the same certificate
    other = _certify(box, bb, lb, q_bounds=np.array([[0.1, 0.3], [0.2, 0.5]]))
    assert (other.segments, other.min_margin) != (first.segments, first.min_margin)


@pytest.mark.parametrize(("which", "side"), [
    ("b1", "low"), ("b1", "high"), ("b2", "low"), ("b2", "high"), ("b3", "low"),
    ("b3", "high"), ("lam1", "low"), ("lam2", "low"), ("lam3", "low")])
def test_certificate_refuses_when_one_end_of_one_range_breaks_a_member(which: str, side: str
                                                                      ) -> None:
    """As above, one end at a time: the range widened on one side only (the other end at
    the nominal value), until a member at that end fails by the eigenvalues. (A faster
    actuator, lambda's high end, breaks nothing here even at 11 x.)"""
    g = _retaining_gains()
    sign = -1.0 if side == "low" else 1.0
    box = _point_box(g)
    broken: list[np.ndarray] = []
    for scale in (0.05, 0.1, 0.2, 0.4, 0.8, 1.5):
        bb = np.column_stack([B, B])
        lb = np.column_stack([LAM_NOM, LAM_NOM])
        i = int(which[-1]) - 1
        col = 0 if side == "low" else 1
        if which.startswith("b"):
            bb[i, col] = B[i] * (1 + sign * scale)
        else:
            lb[i, col] = LAM_NOM[i] * (1 + sign * scale)
        mats = np.array([_equivalent_matrix("gyro", m[1], _k(m[0]), m[2], m[3])
                         for m in _members(box, bb, lb, np.zeros((2, 2)), 0)])
        # _members pairs low b with high lambda; judge the one-sided corner itself too
        corner_b, corner_l = B.copy(), LAM_NOM.copy()
        if which.startswith("b"):
            corner_b[i] = bb[i, col]
        else:
            corner_l[i] = lb[i, col]
        k = _k(np.array([g[n] for n in NAMES]))
        mats = np.vstack([mats, _equivalent_matrix("gyro", np.zeros(2), k, corner_b,
                                                   corner_l)[None]])
        broken = [p for p in np.linalg.eigvals(mats) if not _meets(p)]
        if broken:
            break
    assert broken, (which, side)
    res = _certify(box, bb, lb, q_bounds=np.zeros((2, 2)))
    assert not res.passed
    assert res.reason


def test_the_root_counts_are_taken_at_the_centre_of_the_q_box() -> None:
    """The nominal member sits at the q box's centre: at q = (1.5, 1.5) the retained poles
    leave their disks (eigenvalues), so a point q box there is refused on the counts; at
    q = (0, 3) the product is 0, the same member as q = 0, and the box is certified."""
    g = _retaining_gains()
    k = _k(np.array([g[n] for n in NAMES]))
    bb = np.column_stack([B, B])
    lb = np.column_stack([LAM_NOM, LAM_NOM])
    far = np.array([1.5, 1.5])
    assert not _meets(np.linalg.eigvals(_equivalent_matrix("gyro", far, k, B, LAM_NOM)))
    res = _certify(_point_box(g), bb, lb, q_bounds=np.column_stack([far, far]))
    assert not res.passed
    assert res.reason.startswith("nominal ")
    assert _meets(np.linalg.eigvals(_equivalent_matrix("gyro", np.array([0.0, 3.0]), k, B,
                                                       LAM_NOM)))
    zero_product = _certify(_point_box(g), bb, lb, q_bounds=np.array([[0.0, 0.0], [3.0, 3.0]]))
    assert zero_product.passed, zero_product.reason


def test_a_residue_right_of_the_retained_pole_stays_a_residue() -> None:
    # a grid point at -1, right of the retained -3: the sampled loop's poles (python-control)
    # are -3, -1 and the lag's; -3 is the retained one, -1 and the lag pole the residues
    plant = FlownPlant()
    (ka, kr, res), = axis_options(B[0], plant, None, None, (complex(-3),), np.array([-1.0]))[0]
    left = _matches(_axis_poles(B[0], ka, kr, plant), (complex(-3),), 1e-6)
    assert sorted(z.real for z in res) == pytest.approx(sorted(z.real for z in left), abs=1e-6)
    assert any(abs(z + 1.0) < 1e-6 for z in res)
    assert all(abs(z + 3.0) > 1e-3 for z in res)


@pytest.mark.parametrize("q_bounds", [
    [[-0.5, 0.1], [-0.4, 0.2]],  # products 0.2, -0.1, -0.04, 0.02: low-low the largest
    [[-0.5, 0.1], [-0.1, 0.4]],  # products 0.05, -0.2, -0.01, 0.04: low-high the smallest
])
def test_the_q_product_range_takes_every_corner(q_bounds: list[list[float]]) -> None:
    """Each corner product in turn is the only extreme of q1 q2 over the box: the
    certificate must equal the one on a box of q1 alone spanning those products (q2 = 1)."""
    g = _retaining_gains()
    box = {n: (v * 0.998, v * 1.002) for n, v in g.items()}
    bb = np.column_stack([B, B])
    lb = np.column_stack([LAM_NOM, LAM_NOM])
    qb = np.array(q_bounds)
    products = [qb[0, i] * qb[1, j] for i in (0, 1) for j in (0, 1)]
    same = np.array([[min(products), max(products)], [1.0, 1.0]])
    first = _certify(box, bb, lb, q_bounds=qb)
    second = _certify(box, bb, lb, q_bounds=same)
    assert (first.passed, first.segments, first.vertices) == (second.passed, second.segments,
                                                              second.vertices)
    assert first.min_margin == pytest.approx(second.min_margin, rel=1e-12)


# -- the survivors left on 2026-12-16 -------------------------------------------------------
# axis_options' consistency tolerances, on b = 1 (exact arithmetic): without lag the axis is
# s^2 + k_rate s + k_angle, with lag 1/8 s it is s^3 + 8 s^2 + 8 k_rate s + 8 k_angle.
# Retaining the pole 0 asks for a zero constant coefficient, so a k_angle of eps leaves a
# mismatch of exactly eps (x 8 with the lag). The tolerance on that mismatch is 1e-9 times
# the largest of 1 and the polynomial's coefficients (both gains fixed), or of 1 and the
# right-hand sides (some gain free; allclose's rtol of 1e-5 adds nothing on a zero side).

IDEAL, LAG8 = FlownPlant.ideal(), FlownPlant(0.125, 0.0, 0)


@pytest.mark.parametrize(("plant", "mismatch", "retained"), [
    (IDEAL, 0.5e-9, True),  # below 1e-9 x max(1, 1)
    (IDEAL, 1.5e-9, False),  # above it (and below 2e-9 and allclose's default 1e-8)
    (LAG8, 4e-9, True),  # below 1e-9 x max(1, 8)
    (LAG8, 1e-8, False),
])
def test_fixed_gains_retain_a_pole_within_the_documented_tolerance(
        plant: FlownPlant, mismatch: float, retained: bool) -> None:
    lam = 8.0 if plant.lag_s else 1.0
    ka = mismatch / lam  # the constant coefficient lam k_angle is the mismatch
    opts, why = axis_options(1.0, plant, ka, 3.0, (complex(0),), GRID)
    if retained:
        assert why == ""
        assert len(opts) == 1
        assert opts[0][:2] == (ka, 3.0)
    else:
        assert opts == []
        assert why == "fixed gains cannot retain 0+0i on the flown plant"


@pytest.mark.parametrize(("mismatch", "d", "retained"), [
    (0.5e-9, -1.0, True),  # the other side -(d^2 + k_angle) is about 1: tolerance 1e-9
    (1.5e-9, -1.0, False),
    (8e-9, -4.0, True),  # about 16: tolerance 1.6e-8
    (2e-8, -4.0, False),
])
def test_a_free_gain_whose_system_is_off_by_more_than_the_tolerance_is_refused(
        mismatch: float, d: float, retained: bool) -> None:
    """k_angle fixed at eps, k_rate free, 0 and d retained: the row of 0 reads 0 k_rate = -eps
    (off by eps whatever k_rate is); the row of d, d^2 + d k_rate + eps = 0, gives
    k_rate = -(d^2 + eps) / d and fits exactly."""
    opts, why = axis_options(1.0, IDEAL, mismatch, None, (complex(0), complex(d)), GRID)
    if retained:
        assert why == ""
        ((ka, kr, res),) = opts
        assert ka == mismatch
        assert kr == pytest.approx(-(d * d + mismatch) / d, rel=1e-12)
        assert res == ()  # both roots are retained ones
    else:
        assert opts == []
        assert why == f"fixed gains cannot retain 0+0i, {d:g}+0i on the flown plant"


def test_a_grid_point_that_cannot_be_a_root_is_skipped_not_the_end_of_the_grid() -> None:
    """k_angle = 2 fixed, k_rate free, nothing retained: a residue r needs
    r^2 + k_rate r + 2 = 0, k_rate = -(r^2 + 2) / r, impossible at r = 0 (the first grid
    point); r = -1 and r = -2 both give k_rate = 3, the roots -1 and -2."""
    opts, why = axis_options(1.0, IDEAL, 2.0, None, (), np.array([0.0, -1.0, -2.0]))
    assert why == ""
    assert len(opts) == 2
    for ka, kr, res in opts:
        assert (ka, kr) == (2.0, pytest.approx(3.0, rel=1e-12))
        assert sorted(z.real for z in res) == pytest.approx([-2.0, -1.0], abs=1e-12)


def test_the_root_bound_covers_each_axis_own_lambda_range() -> None:
    """Per-axis lambda ranges with different upper ends (roll 4, pitch 2, yaw 3 x nominal):
    q = 0, so the roll-pitch factor is the product of the two axes' cubics
    s^3 + lam s^2 + lam b k_rate s + lam b k_angle, whose coefficients grow with every
    parameter (positive gains): the largest |a_k| over the box is at the upper ends. The
    certificate's root bound is Fujiwara's on those, widened as certify_coefficients does."""
    g = _retaining_gains()
    assert all(v > 0 for v in g.values())
    lam = LAM_NOM[0]
    lb = np.array([[lam, 4 * lam], [lam, 2 * lam], [lam, 3 * lam]])
    bb = np.column_stack([B, B])
    res = _certify(_point_box(g), bb, lb, q_bounds=np.zeros((2, 2)))

    def cubic(lm: float, b: float, ka: float, kr: float) -> np.ndarray:
        return np.array([1.0, lm, lm * b * kr, lm * b * ka])

    def fujiwara(c: np.ndarray) -> float:
        n = c.size - 1
        return 2 * max([abs(c[k]) ** (1 / k) for k in range(1, n)] + [(abs(c[n]) / 2) ** (1 / n)])

    rp = np.polymul(cubic(4 * lam, B[0], g["k1"], g["k2"]), cubic(2 * lam, B[1], g["k3"], g["k4"]))
    yaw = cubic(3 * lam, B[2], g["k5"], g["k6"])
    assert fujiwara(rp) > fujiwara(yaw)
    assert res.root_bound == pytest.approx(fujiwara(rp) * 1.001 + 1e-9, rel=1e-9)
