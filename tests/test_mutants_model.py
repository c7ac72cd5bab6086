"""Tests written against the mutants of ``mavquad/model.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/model.py``). Every test before these flew Table I, whose roll
and pitch inertias are equal, so a roll input scaled by the pitch gain went unseen; here an
airframe with three different inertias, and references derived by hand from equations (2),
(5) and (24): ``b_i = l / I_ii``, the positions of q in A(q), the grid's order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError, ShapeError
from mavquad.model import UncertaintySet, f, input_matrix, linearise, nominal_a
from mavquad.response import nonlinear_response  # at collection: python-control's import

#: Three different inertias (kg m^2), so b1, b2, b3 all differ; gyro terms on.
ODD = Airframe(ixx_kg_m2=2e-5, iyy_kg_m2=3e-5, izz_kg_m2=5e-5, mass_kg=0.03, arm_m=0.04,
               omega_r_rad_s=100.0, jr_kg_m2=1e-7)


def test_each_axis_takes_its_own_input_gain() -> None:
    """(2): phi'' gets l/Ixx u1, theta'' l/Iyy u2, psi'' l/Izz u3 (at rest: nothing else)."""
    u = np.array([1.0, 10.0, 100.0])
    xdot = f(np.zeros(6), u, ODD)
    np.testing.assert_allclose(xdot[[1, 3, 5]], [0.04 / 2e-5 * 1.0, 0.04 / 3e-5 * 10.0,
                                                 0.04 / 5e-5 * 100.0], rtol=1e-14)
    _, b = linearise(ODD)
    np.testing.assert_allclose(b, input_matrix([0.04 / 2e-5, 0.04 / 3e-5, 0.04 / 5e-5]),
                               rtol=1e-14)
    assert b[1, 0] != b[3, 1]  # the airframe tells roll from pitch


def test_input_and_matrix_errors_name_the_argument() -> None:
    with pytest.raises(ShapeError, match=r"^u must have shape 3, got 2$"):
        f(np.zeros(6), [1.0, 2.0], ODD)
    with pytest.raises(ShapeError, match=r"^b must have shape 3, got 4$"):
        input_matrix([1.0, 2.0, 3.0, 4.0])
    box = UncertaintySet()
    with pytest.raises(ShapeError, match=r"^A must have shape 6x6, got 6x7$"):
        box.a_of_q([0.1, 0.2], np.zeros((6, 7)))
    with pytest.raises(ShapeError, match=r"^A must have shape 6x6, got 7x6$"):
        box.a_of_q([0.1, 0.2], np.zeros((7, 6)))
    with pytest.raises(ShapeError, match=r"^q must have shape nx2, got 1x3$"):
        box.a_of_q([0.1, 0.2, 0.3])


def test_a_of_q_adds_q_to_a_given_base() -> None:
    """(24) on a base that is not (7): q is added at its positions, the rest kept."""
    base = np.arange(36.0).reshape(6, 6) / 10.0
    for model, ((r1, c1), (r2, c2)) in (("paper", ((1, 4), (3, 1))),
                                         ("gyro", ((1, 3), (3, 1)))):
        got = UncertaintySet(model).a_of_q([0.25, -0.5], base)
        want = base.copy()
        want[r1, c1] += 0.25
        want[r2, c2] += -0.5
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(UncertaintySet().a_of_q([0.0, 0.0], base), base)


def test_a_of_q_batches_of_any_length() -> None:
    qs = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    got = UncertaintySet().a_of_q(qs)
    assert got.shape == (3, 6, 6)
    for q, a in zip(qs, got, strict=True):
        want = nominal_a()
        want[1, 4], want[3, 1] = q
        np.testing.assert_array_equal(a, want)


def test_bounds_checks_and_their_messages() -> None:
    with pytest.raises(DesignInputError, match=r"^unknown uncertainty model 'x'; use one of "
                                               r"gyro, paper$"):
        UncertaintySet("x")  # type: ignore[arg-type]
    with pytest.raises(DesignInputError, match=r"^q_bounds must hold two \(lo, hi\) pairs$"):
        UncertaintySet(q_bounds=((0.0, 1.0),))  # type: ignore[arg-type]
    for lo, hi in ((float("nan"), 1.0), (0.0, float("inf")), (1.0, 0.0)):
        with pytest.raises(DesignInputError, match=r"^q1 bounds must be finite with lo <= hi"):
            UncertaintySet(q_bounds=((lo, hi), (0.0, 0.0)))
    one = UncertaintySet(q_bounds=((0.3, 0.3), (-0.2, -0.2)))  # a single q is a box too
    np.testing.assert_array_equal(one.grid(0.1), [[0.3, -0.2]])


def test_vertices_are_floats_in_the_documented_order() -> None:
    v = UncertaintySet(q_bounds=((-1, 1), (0, 2))).vertices()  # integer bounds
    assert v.dtype == np.float64
    np.testing.assert_array_equal(v, [[-1, 0], [-1, 2], [1, 0], [1, 2]])


def test_grid_order_step_and_refusal() -> None:
    g = UncertaintySet(q_bounds=((0.0, 0.02), (0.0, 0.01))).grid(0.01)
    # q1 varies slowest (row-major over (q1, q2)), ends included
    np.testing.assert_allclose(g, [[0.0, 0.0], [0.0, 0.01], [0.01, 0.0], [0.01, 0.01],
                                   [0.02, 0.0], [0.02, 0.01]], atol=1e-15)
    for step in (0.0, -0.1):
        with pytest.raises(DesignInputError, match=rf"^q grid step must be positive, got "
                                                   rf"{step}$"):
            UncertaintySet().grid(step)


def test_to_dict_is_the_documented_mapping() -> None:
    assert UncertaintySet("gyro", ((-0.5, 0.5), (-0.25, 0.75))).to_dict() == {
        "model": "gyro", "q_bounds": [[-0.5, 0.5], [-0.25, 0.75]],
        "positions": [[1, 3], [3, 1]]}


# --- mavquad/airframe.py (``make mutate MODULE=mavquad/airframe.py``) ---------------------

def test_a_constants_of_three_different_inertias_by_hand() -> None:
    """(5): a1 = (Iyy - Izz) / Ixx, a2 = Jr / Ixx, a3 = (Izz - Ixx) / Iyy, a4 = Jr / Iyy,
    a5 = (Ixx - Iyy) / Izz (Table I has Ixx = Iyy, where a5 = 0 and a3 = -a1)."""
    a = ODD.a_constants()
    want = {"a1": (3e-5 - 5e-5) / 2e-5, "a2": 1e-7 / 2e-5, "a3": (5e-5 - 2e-5) / 3e-5,
            "a4": 1e-7 / 3e-5, "a5": (2e-5 - 3e-5) / 5e-5}
    assert a.keys() == want.keys()
    for k, v in want.items():
        assert a[k] == pytest.approx(v, rel=1e-14), k


FIELDS = dict(ixx_kg_m2=2e-5, iyy_kg_m2=3e-5, izz_kg_m2=5e-5, mass_kg=0.03, arm_m=0.04,
              omega_r_rad_s=100.0, jr_kg_m2=1e-7)


@pytest.mark.parametrize("name", ["ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "mass_kg", "arm_m",
                                  "max_torque_roll_nm", "max_torque_pitch_nm",
                                  "max_torque_yaw_nm"])
def test_every_positive_field_refuses_zero(name: str) -> None:
    from mavquad.errors import AirframeError

    with pytest.raises(AirframeError, match=rf"^airframe {name} must be positive, got 0.0$"):
        Airframe(**{**FIELDS, name: 0.0})


def test_lag_and_rotor_inertia_may_be_zero_not_negative() -> None:
    from mavquad.errors import AirframeError

    for name in ("jr_kg_m2", "actuator_tau_s"):
        assert getattr(Airframe(**{**FIELDS, name: 0.0}), name) == 0.0
        with pytest.raises(AirframeError, match=rf"^airframe {name} must be >= 0, got -0.01$"):
            Airframe(**{**FIELDS, name: -0.01})


def test_airframe_messages() -> None:
    from mavquad.airframe import airframe_from_mapping
    from mavquad.errors import AirframeError

    with pytest.raises(AirframeError, match=r"^airframe name must be a string, got 3$"):
        Airframe(**FIELDS, name=3)  # type: ignore[arg-type]
    with pytest.raises(AirframeError, match=r"^unknown b convention 'x'; use "
                                            r"'arm_over_inertia' or 'unit_arm'$"):
        ODD.b("x")  # type: ignore[arg-type]
    known = ("actuator_tau_s, angular_drag_nm_s, arm_m, ixx_kg_m2, iyy_kg_m2, izz_kg_m2, "
             "jr_kg_m2, mass_kg, "
             "max_torque_pitch_nm, max_torque_roll_nm, max_torque_yaw_nm, name, omega_r_rad_s")
    with pytest.raises(AirframeError, match=rf"^src: unknown airframe key 'zz'; known keys: "
                                            rf"{known}$"):
        airframe_from_mapping({**FIELDS, "zz": 1.0}, source="src")


def test_to_dict_and_a_toml_file_round_trip(tmp_path: Path) -> None:
    from mavquad.airframe import airframe_from_mapping, load_airframe
    from mavquad.errors import AirframeError

    doc = ODD.to_dict()
    assert doc == {**FIELDS, "max_torque_roll_nm": 0.05, "max_torque_pitch_nm": 0.05,
                   "max_torque_yaw_nm": 0.02, "actuator_tau_s": 0.02, "name": "airframe"}
    assert airframe_from_mapping(doc) == ODD
    path = tmp_path / "odd.toml"
    path.write_text("[airframe]\n" + "".join(f"{k} = {v!r}\n" for k, v in FIELDS.items())
                    + 'name = "Fähre"\n', encoding="utf-8")
    got = load_airframe(path)
    assert got == Airframe(**FIELDS, name="Fähre")
    path.write_text("airframe = 3\n", encoding="utf-8")
    with pytest.raises(AirframeError, match=rf"^{path}: \[airframe\] must be a table$"):
        load_airframe(path)


# --- mavquad/response.py (``make mutate MODULE=mavquad/response.py``) ---------------------

def _k23() -> np.ndarray:
    from mavquad.audit import PAPER

    return np.array(PAPER["K_eq23"], dtype=float)


def test_response_errors_name_the_argument() -> None:
    from mavquad.response import family_responses, linear_response, nonlinear_response

    k, b, t = _k23(), Airframe.paper().b(), np.linspace(0, 1, 11)
    cases = [
        (lambda: linear_response(k[:2], b, t), r"^K must have shape 3x6, got 2x6$"),
        (lambda: linear_response(k, b, t, a=np.zeros((5, 6))), r"^A must have shape 6x6, got 5x6$"),
        (lambda: linear_response(k, b, t[:, None]), r"^t_s must have shape n, got 11x1$"),
        (lambda: linear_response(k, b, t, np.zeros(5)), r"^x0 must have shape 6, got 5$"),
        (lambda: nonlinear_response(k[:2], ODD, t), r"^K must have shape 3x6, got 2x6$"),
        (lambda: nonlinear_response(k, ODD, t[:, None]), r"^t_s must have shape n, got 11x1$"),
        (lambda: nonlinear_response(k, ODD, t, np.zeros(5)), r"^x0 must have shape 6, got 5$"),
        (lambda: nonlinear_response(k, ODD, t, uncertainty=UncertaintySet(), q=[0.1]),
         r"^q must have shape 2, got 1$"),
        (lambda: family_responses(k, b, t, UncertaintySet(), [[0.1, 0.2, 0.3]]),
         r"^q_samples must have shape nx2, got 1x3$"),
    ]
    for call, message in cases:
        with pytest.raises(ShapeError, match=message):
            call()


def test_nonlinear_response_with_q_tends_to_the_linear_member() -> None:
    """Small states: (2) plus (A(q) - A) x is A_gyro + (A(q) - A) - B K to first order, for
    either b convention; q without an uncertainty set (or the reverse) adds nothing."""
    from mavquad.response import linear_response, nonlinear_response

    k, t = _k23(), np.linspace(0, 2, 201)
    x0 = 1e-3 * np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    unc, q = UncertaintySet("paper"), np.array([0.5, -0.4])
    for conv in ("arm_over_inertia", "unit_arm"):
        k_c = k if conv == "arm_over_inertia" else k * Airframe.paper().arm_m  # same loop
        a_gyro, b = linearise(ODD, keep_gyro=True, convention=conv)
        lin = linear_response(k_c, np.diag(b[[1, 3, 5]]), t, x0,
                              a_gyro + unc.a_of_q(q) - nominal_a())
        non = nonlinear_response(k_c, ODD, t, x0, uncertainty=unc, q=q, convention=conv)
        scale = np.max(np.abs(x0))
        assert np.max(np.abs(non.x - lin.x)) < 1e-4 * scale
        np.testing.assert_array_equal(non.t_s, t)
        np.testing.assert_allclose(non.u, -(k_c @ non.x.T).T, rtol=1e-15, atol=0)
        plain = nonlinear_response(k_c, ODD, t, x0, convention=conv)
        assert np.max(np.abs(non.x - plain.x)) > 1e-3 * scale  # q is felt
        for only in (dict(q=q), dict(uncertainty=unc)):
            np.testing.assert_array_equal(
                nonlinear_response(k_c, ODD, t, x0, convention=conv, **only).x, plain.x)
    np.testing.assert_array_equal(linear_response(k, Airframe.paper().b(), t, x0).t_s, t)


def test_default_grid_step_is_a_hundredth() -> None:
    g = UncertaintySet().grid()  # (25): [-0.6, 0.6] in steps of 0.01, ends included
    assert g.shape == (121 * 121, 2)
    np.testing.assert_allclose(np.unique(g[:, 0]), np.arange(-60, 61) / 100, atol=1e-15)


def test_a_mapping_missing_a_key_names_it_and_the_default_source() -> None:
    from mavquad.airframe import airframe_from_mapping
    from mavquad.errors import AirframeError

    partial = {k: v for k, v in FIELDS.items() if k != "arm_m"}
    with pytest.raises(AirframeError, match=r"^airframe: missing airframe key 'arm_m'$"):
        airframe_from_mapping(partial)


def _hand_k(b: np.ndarray) -> np.ndarray:
    """Gains placing each axis's linear loop s^2 + 2 zeta w s + w^2 (w = 4, 3, 2 rad/s,
    zeta 0.8): k = (w^2, 2 zeta w) / b_i (cheap: no import of the paper's design)."""
    k = np.zeros((3, 6))
    for i, w in enumerate((4.0, 3.0, 2.0)):
        k[i, 2 * i:2 * i + 2] = w * w / b[i], 1.6 * w / b[i]
    return k


def test_nonlinear_response_over_a_short_span_is_the_closed_loop_of_minus_k() -> None:
    """u = -K x over 0.05 s from a small state: the linear loop A_gyro - B K by scipy's
    matrix exponential (to the quadratic terms), far from A_gyro + B K (positive feedback,
    which over the usual 2-3 s spans diverges until a timeout rather than failing fast;
    this test is cheap so that it runs first)."""
    from scipy.linalg import expm

    k, t = _hand_k(ODD.b()), np.array([0.0, 0.025, 0.05])
    x0 = 1e-3 * np.array([0.3, 0.1, -0.2, 0.05, 0.1, -0.1])
    # (2) linearised by hand: the angles integrate the rates, the rates get the Omega_r
    # terms a2 Omega x4 and a4 Omega x2 and b_i u_i (the products x4 x6 ... are quadratic)
    c, om, bi = ODD.a_constants(), ODD.omega_r_rad_s, ODD.b()
    a_gyro = np.zeros((6, 6))
    a_gyro[0, 1] = a_gyro[2, 3] = a_gyro[4, 5] = 1.0
    a_gyro[1, 3], a_gyro[3, 1] = c["a2"] * om, c["a4"] * om
    b = np.zeros((6, 3))
    b[1, 0], b[3, 1], b[5, 2] = bi
    lin = np.array([expm((a_gyro - b @ k) * ti) @ x0 for ti in t])
    wrong = np.array([expm((a_gyro + b @ k) * ti) @ x0 for ti in t])
    non = nonlinear_response(k, ODD, t, x0)
    scale = np.max(np.abs(x0))
    assert np.max(np.abs(non.x - lin)) < 1e-5 * scale
    assert np.max(np.abs(wrong - lin)) > 1e-2 * scale  # the test can tell the sign
    np.testing.assert_allclose(non.u, -(k @ non.x.T).T, rtol=1e-15, atol=0)


def test_a_failed_integration_is_a_one_line_error_with_scipy_s_reason() -> None:
    """Time points near 1e17 s are 16 s apart in float64: RK45's smallest step (ten times
    that spacing) is too large for the loop, so scipy's solve_ivp itself reports failure
    (checked here on the same right-hand side) and nonlinear_response names it."""
    from scipy.integrate import solve_ivp

    af = Airframe.paper()
    k, x0 = _hand_k(af.b()), np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    t = 1e17 + np.array([0.0, 1024.0, 2048.0])
    ref = solve_ivp(lambda _t, x: f(x, -k @ x, af), (t[0], t[-1]), x0, t_eval=t,
                    method="RK45", rtol=1e-9, atol=1e-12)
    assert not ref.success
    with pytest.raises(RuntimeError) as err:
        nonlinear_response(k, af, t, x0)
    assert str(err.value) == f"nonlinear response integration failed: {ref.message}"
    assert ref.message == "Required step size is less than spacing between numbers."
