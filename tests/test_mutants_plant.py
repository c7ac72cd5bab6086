"""Tests written against the mutants of ``mavquad/plant.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/plant.py``). References computed here: the continuous axis
polynomials by hand, and the sampled axis by scipy's matrix exponential (ZOH through the
augmented matrix), a shift register of delayed commands written out below, and LAPACK's
``np.poly`` of the resulting closed-loop matrix.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from mavquad.errors import DesignInputError
from mavquad.plant import FlownPlant, axis_polynomial_affine

B_AXIS = 40.0
GAINS = [(0.05, 0.02), (0.3, 0.06), (1.0, 0.1)]  # (k_angle, k_rate)


def test_continuous_axis_polynomials_by_hand() -> None:
    c0, m, var = axis_polynomial_affine(B_AXIS, FlownPlant(lag_s=0.0, rate_hz=0.0))
    assert var == "s"
    np.testing.assert_array_equal(c0, [1.0, 0.0, 0.0])  # s^2 + b k_rate s + b k_angle
    np.testing.assert_array_equal(m, [[0, 0], [0, B_AXIS], [B_AXIS, 0]])
    lag = 0.05
    c0, m, var = axis_polynomial_affine(B_AXIS, FlownPlant(lag_s=lag, rate_hz=0.0))
    assert var == "s"
    lam = 1 / lag  # s^2 (s + lam) + lam b (k_rate s + k_angle)
    np.testing.assert_allclose(c0, [1.0, lam, 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(m, [[0, 0], [0, 0], [0, lam * B_AXIS], [lam * B_AXIS, 0]],
                               rtol=1e-15)


def _sampled_closed_loop(k_angle: float, k_rate: float, lag_s: float, period_s: float,
                         delay: int) -> np.ndarray:
    """The closed loop of one sampled axis, x = (phi, phi_dot[, torque state]) and the
    ``delay`` commands waiting to take effect; u_k = -(k_angle phi + k_rate phi_dot)."""
    if lag_s:
        lam = 1 / lag_s
        a = np.array([[0, 1, 0], [0, 0, B_AXIS], [0, 0, -lam]], dtype=float)
        b = np.array([[0], [0], [lam]], dtype=float)
    else:
        a = np.array([[0, 1], [0, 0]], dtype=float)
        b = np.array([[0], [B_AXIS]], dtype=float)
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = a, b
    e = expm(aug * period_s)  # ZOH: [[Phi, Gamma], [0, 1]]
    phi, gam = e[:n, :n], e[:n, n:]
    k = np.zeros((1, n))
    k[0, :2] = k_angle, k_rate
    if delay == 0:
        return phi - gam @ k
    dim = n + delay
    big = np.zeros((dim, dim))
    big[:n, :n] = phi
    big[:n, n:n + 1] = gam  # the oldest waiting command acts now
    for j in range(delay - 1):  # the queue moves up by one
        big[n + j, n + j + 1] = 1.0
    big[n + delay - 1, :n] = -k[0]  # today's command joins the end of the queue
    return big


@pytest.mark.parametrize("lag_s", [0.0, 0.03])
@pytest.mark.parametrize("delay", [0, 1, 2, 3])
def test_sampled_axis_polynomial_against_expm_and_a_shift_register(lag_s: float,
                                                                   delay: int) -> None:
    plant = FlownPlant(lag_s=lag_s, rate_hz=250.0, delay_periods=delay)
    c0, m, var = axis_polynomial_affine(B_AXIS, plant)
    assert var == "z"
    assert c0.shape == (len(m),)
    assert m.shape[1] == 2
    for ka, kr in GAINS:
        want = np.poly(_sampled_closed_loop(ka, kr, lag_s, 1 / 250.0, delay))
        got = c0 + m @ np.array([ka, kr])
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9)


# -- second round: the plant's description, batches and refusals (#17) ---------------------

def _hand_matrices(b: np.ndarray, lag: np.ndarray | None, q: tuple[float, float],
                   model: str) -> tuple[np.ndarray, np.ndarray]:
    """One member's (A, B) from the module docstring: angle' = rate, rate' = b a (or b u
    without lag), a' = (u - a) / tau; q at (1, 3), (3, 1) ("gyro") or (1, 4), (3, 1)."""
    size = 6 if lag is None else 9
    a = np.zeros((size, size))
    bm = np.zeros((size, 3))
    for i in range(3):
        a[2 * i, 2 * i + 1] = 1.0
        if lag is None:
            bm[2 * i + 1, i] = b[i]
        else:
            a[2 * i + 1, 6 + i] = b[i]
            a[6 + i, 6 + i] = -1.0 / lag[i]
            bm[6 + i, i] = 1.0 / lag[i]
    a[1, 3 if model == "gyro" else 4] += q[0]
    a[3, 1] += q[1]
    return a, bm


BB = np.array([40.0, 50.0, 30.0])


@pytest.mark.parametrize("model", ["gyro", "paper"])
def test_flown_matrices_by_hand_per_member_of_a_mixed_batch(model: str) -> None:
    from mavquad.plant import flown_matrices

    lag = np.array([[0.02, 0.03, 0.04], [0.05, 0.06, 0.07]])
    q = np.array([[0.3, -0.2], [0.1, 0.4]])
    b2 = np.array([BB, 2 * BB])
    a, bm = flown_matrices(b2, lag, q, model)  # one lag per member and axis
    assert a.shape == (2, 9, 9)
    assert bm.shape == (2, 9, 3)
    for j in range(2):
        ha, hb = _hand_matrices(b2[j], lag[j], tuple(q[j]), model)  # type: ignore[arg-type]
        np.testing.assert_array_equal(a[j], ha)
        np.testing.assert_array_equal(bm[j], hb)
    # one lag per member (shape (n,)), a (2,) q for all
    a, bm = flown_matrices(b2, [0.02, 0.05], [0.3, -0.2], model)
    for j in range(2):
        ha, hb = _hand_matrices(b2[j], np.full(3, [0.02, 0.05][j]), (0.3, -0.2), model)
        np.testing.assert_array_equal(a[j], ha)
        np.testing.assert_array_equal(bm[j], hb)
    # no lag at all (0, or an empty array): the 6-state plant (7)-(8), q still in place
    for nolag in (0.0, np.zeros(0), np.zeros((1, 3))):
        a, bm = flown_matrices(BB, nolag, [0.3, -0.2], model)
        ha, hb = _hand_matrices(BB, None, (0.3, -0.2), model)
        np.testing.assert_array_equal(a[0], ha)
        np.testing.assert_array_equal(bm[0], hb)
    a, _ = flown_matrices(BB, 0.02)  # q omitted: none
    np.testing.assert_array_equal(a[0], _hand_matrices(BB, np.full(3, 0.02), (0, 0), "gyro")[0])


def test_flown_matrices_refuse_a_partial_lag_and_bad_shapes() -> None:
    from mavquad.plant import flown_matrices

    with pytest.raises(DesignInputError,
                       match=r"^either every actuator lag is positive or all are zero$"):
        flown_matrices(BB, [[0.02, 0.0, 0.02]])
    with pytest.raises(DesignInputError, match=r"^b must be finite with shape \(3,\) or "
                                               r"\(n, \*\(3,\)\), got \(2,\)$"):
        flown_matrices([1.0, 2.0], 0.02)
    with pytest.raises(DesignInputError, match=r"^b must be finite with shape \(3,\) or "
                                               r"\(n, \*\(3,\)\), got \(1, 3\)$"):
        flown_matrices([[1.0, np.nan, 2.0]], 0.02)
    with pytest.raises(DesignInputError, match=r"^q must be finite with shape \(2,\) or "
                                               r"\(n, \*\(2,\)\), got \(3,\)$"):
        flown_matrices(BB, 0.02, [0.1, 0.2, 0.3])


def _zoh_hand(a: np.ndarray, bm: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = bm.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a * t, bm * t
    e = expm(aug)
    return e[:n, :n], e[:n, n:]


def _k_axes(pairs: list[tuple[float, float]]) -> np.ndarray:
    k = np.zeros((3, 6))
    for i, (ka, kr) in enumerate(pairs):
        k[i, 2 * i:2 * i + 2] = ka, kr
    return k


def test_closed_loop_poles_of_a_batch_member_by_member() -> None:
    """A batch of two gain sets on one b (and a per-member lag override): each member's poles
    are the eigenvalues of Phi - Gamma K (scipy's expm, LAPACK) mapped by log(z) / T, in
    ascending real part; the continuous case: eig(A - B K)."""
    from mavquad.plant import closed_loop_poles

    ks = np.array([_k_axes([(0.2, 0.05), (0.15, 0.04), (0.3, 0.09)]),
                   _k_axes([(0.1, 0.03), (0.25, 0.05), (0.2, 0.08)])])
    lags = np.array([[0.02, 0.025, 0.03], [0.04, 0.035, 0.03]])
    q = np.array([0.2, -0.1])
    plant = FlownPlant(0.02, 200.0, 0)
    got = closed_loop_poles(ks, BB, plant, lag_s=lags, q=q)
    assert got.shape == (2, 9)
    for j in range(2):
        a, bm = _hand_matrices(BB, lags[j], (0.2, -0.1), "gyro")
        kfull = np.zeros((3, 9))
        kfull[:, :6] = ks[j]
        phi, gam = _zoh_hand(a, bm, 1 / 200.0)
        want = np.log(np.linalg.eigvals(phi - gam @ kfull).astype(complex)) * 200.0
        np.testing.assert_allclose(np.sort_complex(got[j]), np.sort_complex(want), atol=1e-8)
        assert np.all(np.diff(np.round(got[j].real, 9)) >= 0)
    cont = closed_loop_poles(ks[0], BB[None], FlownPlant(0.0, 0.0), lag_s=lags[:1], q=q)
    a, bm = _hand_matrices(BB, lags[0], (0.2, -0.1), "gyro")
    kfull = np.zeros((3, 9))
    kfull[:, :6] = ks[0]
    np.testing.assert_allclose(np.sort_complex(cont[0]),
                               np.sort_complex(np.linalg.eigvals(a - bm @ kfull)), atol=1e-9)
    # the default lag is the plant's; b per member broadcasts a single K
    two_b = closed_loop_poles(ks[0], np.array([BB, BB]), FlownPlant(0.03, 0.0))
    a, bm = _hand_matrices(BB, np.full(3, 0.03), (0, 0), "gyro")
    want = np.linalg.eigvals(a - bm @ np.hstack([ks[0], np.zeros((3, 3))]))
    for row in two_b:
        np.testing.assert_allclose(np.sort_complex(row), np.sort_complex(want), atol=1e-9)


def test_a_pole_at_z_zero_maps_to_minus_infinity() -> None:
    """Lag-free sampled roll axis with k_angle = 0, k_rate = 1 / (b T): by hand
    Phi - Gamma K = [[1, T - b T^2 k_rate / 2], [-b T k_angle, 1 - b T k_rate]]
    = [[1, T / 2], [0, 0]], eigenvalues 1 (s = 0) and exactly 0 (s = -inf); b = 32 and
    T = 1 / 128 keep every entry exact. The other axes: eig of the hand ZOH."""
    from mavquad.plant import closed_loop_poles

    b = np.array([32.0, 32.0, 32.0])
    k = _k_axes([(0.0, 4.0), (0.1, 0.05), (0.2, 0.06)])
    got = closed_loop_poles(k, b, FlownPlant(0.0, 128.0))[0]
    assert got.size == 6
    assert got[0] == -np.inf  # sorted first
    assert np.sum(np.isinf(got)) == 1
    assert np.min(np.abs(got[1:])) == 0.0
    a, bm = _hand_matrices(b, None, (0, 0), "gyro")
    phi, gam = _zoh_hand(a, bm, 1 / 128.0)
    z = np.linalg.eigvals((phi - gam @ k)[2:, 2:]).astype(complex)  # pitch and yaw
    want = np.sort_complex(np.log(z) * 128.0)
    rest = np.sort_complex(got[np.isfinite(got) & (got != 0)])
    np.testing.assert_allclose(rest, want, atol=1e-9)


def test_delayed_sampled_poles_with_lag_against_a_hand_shift_register() -> None:
    from mavquad.plant import closed_loop_poles

    k = _k_axes([(0.2, 0.05), (0.15, 0.04), (0.3, 0.09)])
    for d in (1, 2, 3):  # 3: the queue has two links
        plant = FlownPlant(0.03, 250.0, d)
        got = closed_loop_poles(k, BB, plant)[0]
        a, bm = _hand_matrices(BB, np.full(3, 0.03), (0, 0), "gyro")
        phi, gam = _zoh_hand(a, bm, 1 / 250.0)
        n = 9
        dim = n + 3 * d
        big = np.zeros((dim, dim))
        big[:n, :n], big[:n, n:n + 3] = phi, gam
        for j in range(d - 1):
            big[n + 3 * j:n + 3 * j + 3, n + 3 * j + 3:n + 3 * j + 6] = np.eye(3)
        big[dim - 3:, :6] = -k
        want = np.log(np.linalg.eigvals(big).astype(complex)) * 250.0
        assert got.size == 9 + 3 * d
        np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(want), atol=1e-7)


def test_closed_loop_poles_refuse_bad_gains() -> None:
    from mavquad.plant import closed_loop_poles

    with pytest.raises(DesignInputError, match=r"^K must be finite with shape \(3, 6\) or "
                                               r"\(n, \*\(3, 6\)\), got \(3, 5\)$"):
        closed_loop_poles(np.zeros((3, 5)), BB, FlownPlant())


def test_equivalent_coefficients_of_a_batch_by_hand() -> None:
    """Without lag: (s^2 + b kr s + b ka) per axis, roll-pitch minus q1 q2 s^2 (gyro); with
    lag: s^3 + lam s^2 + lam b kr s + lam b ka; the "paper" coupling drops out. Checked
    against np.poly of A - B K from the hand matrices (LAPACK) per member of a batch."""
    from mavquad.plant import equivalent_coefficients

    ka = np.array([[8.0, 6.0, 5.0], [4.0, 9.0, 7.0]]) / BB
    kr = np.array([4.0, 5.0, 6.0]) / BB  # (3,): the same for both members
    q = np.array([[0.3, -0.4], [0.2, 0.5]])
    for model in ("gyro", "paper"):
        got = equivalent_coefficients(ka, kr, BB, None, q, model)
        assert got.shape == (2, 7)
        for j in range(2):
            a, bm = _hand_matrices(BB, None, tuple(q[j]), model)  # type: ignore[arg-type]
            k = np.zeros((3, 6))
            for i in range(3):
                k[i, 2 * i:2 * i + 2] = ka[j, i], kr[i]
            if model == "gyro":
                want = np.poly(a - bm @ k)
            else:  # (24) is block triangular: q drops out of the polynomial
                want = np.poly(_hand_matrices(BB, None, (0, 0), model)[0] - bm @ k)
            np.testing.assert_allclose(got[j], np.real(want), rtol=1e-9, atol=1e-9)
    lam = np.array([[40.0, 50.0, 60.0]])
    got = equivalent_coefficients(ka, kr, BB, lam, q, "gyro")
    assert got.shape == (2, 10)
    for j in range(2):
        a, bm = _hand_matrices(BB, 1 / lam[0], tuple(q[j]), "gyro")  # type: ignore[arg-type]
        k = np.zeros((3, 9))
        for i in range(3):
            k[i, 2 * i:2 * i + 2] = ka[j, i], kr[i]
        np.testing.assert_allclose(got[j], np.real(np.poly(a - bm @ k)), rtol=1e-8, atol=1e-6)


def test_the_plant_describes_itself() -> None:
    p = FlownPlant(0.03, 200.0, 2)
    assert p.period_s == 1 / 200.0
    assert p.equivalent_lag_s() == pytest.approx(0.03 + 0.005 * 2.5, rel=1e-15)
    assert p.equivalent_lag_s(0.01) == pytest.approx(0.01 + 0.005 * 2.5, rel=1e-15)
    assert p.to_dict() == {"lag_s": 0.03, "rate_hz": 200.0, "delay_periods": 2,
                           "equivalent_lag_s": pytest.approx(0.0425, rel=1e-15)}
    cont = FlownPlant(0.03, 0.0)
    assert cont.period_s == 0.0
    assert cont.equivalent_lag_s() == 0.03  # no hold, no delay
    assert cont.equivalent_lag_s(0.05) == 0.05
    assert not cont.is_ideal
    assert not FlownPlant(0.0, 250.0).is_ideal
    assert FlownPlant.ideal().is_ideal
    assert FlownPlant.ideal() == FlownPlant(0.0, 0.0, 0)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"lag_s": -0.01}, "actuator lag must be finite and >= 0 s, got -0.01"),
    ({"lag_s": float("inf")}, "actuator lag must be finite and >= 0 s, got inf"),
    ({"rate_hz": -1.0}, "control rate must be finite and >= 0 Hz, got -1.0"),
    ({"rate_hz": float("nan")}, "control rate must be finite and >= 0 Hz, got nan"),
    ({"delay_periods": -1}, "delay must be a whole number of periods >= 0, got -1"),
    ({"delay_periods": True}, "delay must be a whole number of periods >= 0, got True"),
    ({"delay_periods": 1.0}, "delay must be a whole number of periods >= 0, got 1.0"),
    ({"rate_hz": 0.0, "delay_periods": 1}, "a delay in control periods needs a control rate"),
])
def test_bad_plants_are_refused_in_one_line(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(DesignInputError) as err:
        FlownPlant(**kwargs)  # type: ignore[arg-type]
    assert str(err.value) == message
    FlownPlant(lag_s=0.0, rate_hz=0.0, delay_periods=0)  # the edges themselves are fine


def test_closed_loop_poles_refuse_bad_b_naming_it() -> None:
    from mavquad.plant import closed_loop_poles

    with pytest.raises(DesignInputError, match=r"^b must be finite with shape \(3,\) or "
                                               r"\(n, \*\(3,\)\), got \(2,\)$"):
        closed_loop_poles(np.zeros((3, 6)), [1.0, 2.0], FlownPlant())


def test_closed_loop_poles_put_q_where_the_model_says() -> None:
    """With the "paper" positions q1 couples the roll rate to the yaw angle (1, 4), not to
    the pitch rate (1, 3): the poles are those of the hand matrices for that model."""
    from mavquad.plant import closed_loop_poles

    k = _k_axes([(0.2, 0.05), (0.15, 0.04), (0.3, 0.09)])
    q = (0.8, -0.6)
    for model in ("paper", "gyro"):
        got = closed_loop_poles(k, BB, FlownPlant(0.02, 0.0), q=q, model=model)[0]
        a, bm = _hand_matrices(BB, np.full(3, 0.02), q, model)
        want = np.linalg.eigvals(a - bm @ np.hstack([k, np.zeros((3, 3))]))
        np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(want), atol=1e-9)


def test_an_empty_lag_override_means_no_lag() -> None:
    from mavquad.plant import closed_loop_poles

    k = _k_axes([(0.2, 0.05), (0.15, 0.04), (0.3, 0.09)])
    got = closed_loop_poles(k, BB, FlownPlant(0.02, 0.0), lag_s=np.zeros(0))[0]
    a, bm = _hand_matrices(BB, None, (0, 0), "gyro")
    assert got.size == 6
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(np.linalg.eigvals(
        a - bm @ k)), atol=1e-9)


def test_real_poles_come_back_complex() -> None:
    """Over-damped lag-free axes: every pole is real, LAPACK returns a float array, and the
    documented result is still complex."""
    from mavquad.plant import closed_loop_poles

    k = _k_axes([(2 / BB[0], 3 / BB[0]), (6 / BB[1], 5 / BB[1]), (12 / BB[2], 7 / BB[2])])
    got = closed_loop_poles(k, BB, FlownPlant.ideal())
    assert got.dtype == np.complex128
    np.testing.assert_allclose(got[0].real, [-4, -3, -3, -2, -2, -1], atol=1e-9)


def test_real_parts_equal_to_1e9_are_ordered_by_imaginary_part() -> None:
    """Roll -1.0000000003 +- 2i and pitch -1 +- 2i (s^2 + 2 sigma s + sigma^2 + 4 per axis):
    real parts within 1e-9 count as equal, so both -2i poles come before both +2i ones."""
    from mavquad.plant import closed_loop_poles

    sig = 1.0000000003
    k = _k_axes([((sig * sig + 4) / BB[0], 2 * sig / BB[0]), (5 / BB[1], 2 / BB[1]),
                 (50 / BB[2], 15 / BB[2])])
    got = closed_loop_poles(k, BB, FlownPlant.ideal())[0]
    np.testing.assert_allclose(got[:2], [-10.0, -5.0], atol=1e-9)  # yaw: s^2 + 15 s + 50
    np.testing.assert_allclose(got[2:].imag, [-2, -2, 2, 2], atol=1e-9)
    assert abs(got[2].real - got[3].real) == pytest.approx(3e-10, rel=1e-3)


def test_equivalent_coefficients_broadcast_a_batch_of_any_argument() -> None:
    """A batch only in k_rate, then only in b: each member by hand (np.polymul of the axes)."""
    from mavquad.plant import equivalent_coefficients

    ka = np.array([8.0, 6.0, 5.0]) / BB
    krs = np.array([[4.0, 5.0, 6.0], [3.0, 2.0, 1.0]]) / BB
    got = equivalent_coefficients(ka, krs, BB, None)
    assert got.shape == (2, 7)
    for j in range(2):
        axes = [[1.0, BB[i] * krs[j, i], BB[i] * ka[i]] for i in range(3)]
        np.testing.assert_allclose(got[j], np.polymul(np.polymul(axes[0], axes[1]), axes[2]),
                                   rtol=1e-12)
    bs = np.array([BB, 2 * BB, 3 * BB])
    got = equivalent_coefficients(ka, krs[0], bs, None)
    assert got.shape == (3, 7)
    for j in range(3):
        axes = [[1.0, bs[j, i] * krs[0, i], bs[j, i] * ka[i]] for i in range(3)]
        np.testing.assert_allclose(got[j], np.polymul(np.polymul(axes[0], axes[1]), axes[2]),
                                   rtol=1e-12)
