"""The certificate on the loop the stack runs (:mod:`mavquad.stackcert`): the coupled stack loop
against each axis' own loop, multiaffinity by second differences, the PX4-like case certified
and checked member by member, boxes with violating members refused."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np
import pytest

import mavquad.stackcert as sc
from mavquad.certify import SAMPLED_CONDITION, certify_sampled_coefficients
from mavquad.errors import DesignInputError, StructureError
from mavquad.spread import box_samples, box_vertices
from mavquad.stackcert import StackMember, certify_stack_box, stack_loop_matrix, stack_poles
from mavquad.stackloop import AxisLoop, loop_matrix, loop_poles

DESIGN = Path(__file__).resolve().parents[1] / "logs" / "design-px4.json"
RATE_HZ, T = 250.0, 0.004
RP = AxisLoop(RATE_HZ, gyro_lp_hz=40.0, motor="euler")
YAW = AxisLoop(RATE_HZ, gyro_lp_hz=40.0, output_lp_hz=2.0, motor="euler")
PX4 = (RP, RP, YAW)
#: Every element on: what the multiaffinity argument must survive (ArduPilot's order on pitch).
RICH = (AxisLoop(RATE_HZ, gyro_lp_hz=40.0, target_lp_hz=20.0, error_lp_hz=10.0,
                 output_lp_hz=30.0, i_over_p_1_s=2.0, angle_delay_steps=1, motor="euler"),
        AxisLoop(RATE_HZ, gyro_lp_hz=60.0, target_lp_hz=15.0, i_over_p_1_s=1.5,
                 integrate_first=True, motor="euler"),
        AxisLoop(RATE_HZ, error_lp_hz=5.0, i_over_p_1_s=0.5, output_lp_hz=2.0, motor="euler"))
DESIRED = (-2 + 2j, -2 - 2j, -3.0 + 0j)
RADIUS, GAMMA, LAG = 0.1, -3.0, 0.02
Q_BOX = ((-0.6, 0.6), (-0.6, 0.6))
#: design-px4.json's K times these (angle, rate) factors retains the poles on the stack loop
RETUNE = {1: (1.0037962, 0.9950074, (-3.0 + 0j,)), 2: (0.6614493, 0.8272663, (-2 + 2j,))}
log = logging.getLogger(__name__)


def _nearest(p: np.ndarray, want: complex) -> complex:
    return complex(p[np.argmin(np.abs(p - want))])


def _retune(axis: int, b: float, ka: float, kr: float, want: complex) -> tuple[float, float]:
    """Newton steps on loop_poles: a real pole by the rate gain alone, a pair by both."""
    loop = PX4[axis]
    for _ in range(8):
        r = _nearest(loop_poles(loop, b * ka, b * kr, LAG), want) - want
        if abs(r) < 1e-12:
            break
        h = 1e-7
        dr_r = (_nearest(loop_poles(loop, b * ka, b * kr * (1 + h), LAG), want) - want - r) / (
            h * kr)
        if want.imag == 0:
            kr -= r.real / dr_r.real
            continue
        dr_a = (_nearest(loop_poles(loop, b * ka * (1 + h), b * kr, LAG), want) - want - r) / (
            h * ka)
        jac = np.array([[dr_a.real, dr_r.real], [dr_a.imag, dr_r.imag]])
        da, dk = np.linalg.solve(jac, [r.real, r.imag])
        ka, kr = ka - da, kr - dk
    return ka, kr


@pytest.fixture(scope="module")
def px4() -> dict[str, np.ndarray]:
    """The airframe b and K of design-px4.json, pitch and yaw retuned to the stack loop."""
    doc = json.loads(DESIGN.read_text())
    k, b = np.array(doc["K"]), np.array(doc["b"])
    ka = np.array([k[i, 2 * i] for i in range(3)])
    kr = np.array([k[i, 2 * i + 1] for i in range(3)])
    for axis, (fa, fr, (want,)) in RETUNE.items():
        ka[axis], kr[axis] = _retune(axis, b[axis], ka[axis] * fa, kr[axis] * fr, want)
        assert abs(_nearest(loop_poles(PX4[axis], b[axis] * ka[axis], b[axis] * kr[axis], LAG),
                            want) - want) < 1e-9
        assert ka[axis] / (k[axis, 2 * axis] * fa) == pytest.approx(1, abs=1e-5)
    return {"ka": ka, "kr": kr, "b": b}


def _boxes(p: dict[str, np.ndarray], w: float) -> dict[str, object]:
    return {"k_angle_box": np.c_[p["ka"] * (1 - w), p["ka"] * (1 + w)],
            "k_rate_box": np.c_[p["kr"] * (1 - w), p["kr"] * (1 + w)],
            "b_bounds": np.c_[p["b"] * 0.99, p["b"] * 1.01], "lag_bounds": (0.018, 0.022),
            "q_bounds": Q_BOX}


def _certify(p: dict[str, np.ndarray], w: float, **over: object) -> sc.CertificateResult:
    kw: dict[str, object] = {**_boxes(p, w), "model": "gyro", "desired": DESIRED,
                             "radius": RADIUS, "gamma": GAMMA,
                             "nominal": StackMember(tuple(p["ka"]), tuple(p["kr"]),
                                                    tuple(p["b"]), (LAG,) * 3)}
    kw.update(over)
    return certify_stack_box(PX4, **kw)  # type: ignore[arg-type]


def _members(p: dict[str, np.ndarray], w: float, n_random: int) -> np.ndarray:
    """All 2^14 vertices of (k_angle, k_rate, b, lag, q) and n_random uniform members."""
    lo = np.r_[p["ka"] * (1 - w), p["kr"] * (1 - w), p["b"] * 0.99, [0.018] * 3, [-0.6] * 2]
    hi = np.r_[p["ka"] * (1 + w), p["kr"] * (1 + w), p["b"] * 1.01, [0.022] * 3, [0.6] * 2]
    rng = np.random.default_rng(7)
    return np.vstack([box_vertices(lo, hi), box_samples(lo, hi, n_random, rng)])


def _violations(poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per member: the largest distance of a desired pole to its nearest pole, and the
    largest real part of the poles outside every disk."""
    des = np.asarray(DESIRED)
    dist = np.abs(poles[:, :, None] - des[None, None, :])
    shift = dist.min(axis=1).max(axis=1)
    inside = (dist < RADIUS).sum(axis=1)  # poles in each disk
    residue = np.where((dist < RADIUS).any(axis=2), -np.inf, poles.real).max(axis=1)
    residue = np.where((inside == 1).all(axis=1), residue, np.inf)
    return shift, residue


def _meets(poles: np.ndarray) -> np.ndarray:
    shift, residue = _violations(poles)
    return (shift < RADIUS) & (residue < GAMMA)


@pytest.mark.parametrize("motor", ["zoh", "euler"])
def test_with_every_element_off_and_no_q_the_stack_poles_are_each_axis_loop_poles(
        motor: str) -> None:
    """12 members (enough to take the batched, interpolated path; zoh in two lag groups):
    each row is the three axes' loop_poles, to 1e-9 relative."""
    loops = (AxisLoop(RATE_HZ, motor=motor),) * 3  # type: ignore[arg-type]
    rng = np.random.default_rng(1)
    n = 12
    ka = 0.004 + 0.02 * rng.random((n, 3))
    kr = 0.001 + 0.004 * rng.random((n, 3))
    b = 2800 + 1200 * rng.random((n, 3))
    lag = np.where(rng.random((n, 3)) < 0.5, 0.018, 0.022) if motor == "zoh" \
        else 0.015 + 0.01 * rng.random((n, 3))
    got = stack_poles(loops, ka, kr, b, lag, np.zeros((n, 2)))
    assert got.shape == (n, 9)
    for m in range(n):
        want = np.concatenate([loop_poles(loops[i], b[m, i] * ka[m, i], b[m, i] * kr[m, i],
                                          lag[m, i]) for i in range(3)])
        want = np.array(sorted(want, key=lambda v: (v.real, v.imag)))
        np.testing.assert_allclose(got[m], want, rtol=1e-9)


def test_batched_poles_are_the_eigenvalues_of_the_stack_matrix_with_every_element_on() -> None:
    """The interpolated batch against stack_loop_matrix built member by member, q nonzero;
    a fixed count per member, dead-beat states at -inf on both sides."""
    rng = np.random.default_rng(2)
    n = 20
    ka = 0.004 + 0.01 * rng.random((n, 3))
    kr = 0.002 + 0.003 * rng.random((n, 3))
    b = 3000 + 800 * rng.random((n, 3))
    lag = 0.015 + 0.01 * rng.random((n, 3))
    q = rng.uniform(-0.6, 0.6, (n, 2))
    got = stack_poles(RICH, ka, kr, b, lag, q)
    size = stack_loop_matrix(RICH, ka[0], kr[0], b[0], lag[0], q[0]).shape[0]
    assert got.shape == (n, size)
    for m in range(n):
        z = np.linalg.eigvals(stack_loop_matrix(RICH, ka[m], kr[m], b[m], lag[m], q[m]))
        dead = np.abs(z) < sc.Z_FLOOR
        want = np.sort_complex(np.log(z[~dead].astype(complex)) / T)
        assert np.sum(np.isneginf(got[m].real)) == np.sum(dead)
        np.testing.assert_allclose(np.sort_complex(got[m][np.isfinite(got[m].real)]), want,
                                   rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize(("model", "q1_column"), [("gyro", 4), ("paper", 6)])
def test_q_enters_the_euler_rate_update_at_the_models_positions(model: str,
                                                               q1_column: int) -> None:
    """One step from a unit pitch rate (gyro) or yaw angle (paper): the roll rate gains
    T q1, and F(q) - F(0) holds T q1 and T q2 and nothing else."""
    lp = AxisLoop(RATE_HZ, motor="euler")
    args = ([0.02] * 3, [0.004] * 3, [3800.0] * 3, [0.02] * 3)
    f0 = stack_loop_matrix([lp] * 3, *args, q=(0.0, 0.0), model=model)
    fq = stack_loop_matrix([lp] * 3, *args, q=(0.5, -0.25), model=model)
    x = np.zeros(9)
    x[q1_column] = 1.0
    assert (fq @ x)[1] - (f0 @ x)[1] == pytest.approx(T * 0.5, rel=1e-12)
    diff = fq - f0
    assert np.count_nonzero(diff) == 2
    assert diff[1, q1_column] == pytest.approx(T * 0.5)
    assert diff[4, 1] == pytest.approx(T * -0.25)


def test_zoh_with_q_is_refused_and_the_reason_given() -> None:
    """The exact hold of a coupled body is not one entry of F; with q = 0 zoh is the three
    loop matrices; the certificate takes zoh only with a point lag box."""
    zoh = AxisLoop(RATE_HZ)
    args = ([0.02] * 3, [0.004] * 3, [3800.0] * 3, [0.02] * 3)
    with pytest.raises(StructureError, match="motor is 'zoh'.*exponential of the coupled"):
        stack_loop_matrix([zoh] * 3, *args, q=(0.1, 0.0))
    with pytest.raises(StructureError, match="motor is 'zoh'"):
        stack_poles([zoh] * 3, [args[0]], [args[1]], [args[2]], [args[3]], [[0.0, 0.2]])
    f = stack_loop_matrix([zoh] * 3, *args)
    np.testing.assert_allclose(f[3:6, 3:6], loop_matrix(zoh, 76.0, 15.2, 0.02), rtol=1e-13)
    assert np.count_nonzero(f[:3, 3:]) == 0
    nominal = StackMember((0.02,) * 3, (0.004,) * 3, (3800.0,) * 3, (0.02,) * 3)
    box = np.array([[0.0199, 0.0201]] * 3)
    with pytest.raises(StructureError, match="point lag box"):
        certify_stack_box([zoh] * 3, box, box / 5, [[3790, 3810]] * 3, (0.018, 0.022),
                          ((0, 0), (0, 0)), "gyro", DESIRED, RADIUS, GAMMA, nominal)


def _random_params(rng: np.random.Generator, axes: tuple[int, ...], nq: int) -> np.ndarray:
    per_axis = [T / 0.02, 3800.0, 0.01, 0.003]
    base = np.r_[np.tile(per_axis, len(axes)), [0.3] * nq]
    return base * rng.uniform(0.7, 1.3, base.size)


@pytest.mark.parametrize("loops", [PX4, RICH], ids=["px4", "every-element"])
def test_coefficients_are_multiaffine_in_kappa_b_gains_and_q(loops: tuple[AxisLoop, ...]
                                                             ) -> None:
    """Second differences along each of (kappa, b, k_angle, k_rate) per axis and q1, q2
    vanish (to 1e-9 of the coefficient) at random points, steps of 25 %; along the lag tau
    itself, which is not multiaffine, they do not (the test can fail)."""
    rng = np.random.default_rng(3)
    for axes, q_idx in ((0, 1), (0, 1)), ((2,), ()):
        for _ in range(3):
            x = _random_params(rng, axes, len(q_idx))
            rows = []
            for j in range(x.size):
                for sgn in (-1, 0, 1):
                    p = x.copy()
                    p[j] *= 1 + 0.25 * sgn
                    rows.append(p)
            c = sc._component_coefficients(loops, axes, q_idx, "gyro", np.array(rows))
            c = c.reshape(x.size, 3, -1)
            second = np.abs(c[:, 0] - 2 * c[:, 1] + c[:, 2])
            assert np.all(second <= 1e-9 * np.abs(c).max(axis=1))
            # control: the same steps in tau = T / kappa
            tau = T / x[0]
            rows = []
            for sgn in (-1, 0, 1):
                p = x.copy()
                p[0] = T / (tau * (1 + 0.25 * sgn))
                rows.append(p)
            c = sc._component_coefficients(loops, axes, q_idx, "gyro", np.array(rows))
            second = np.abs(c[0] - 2 * c[1] + c[2])
            assert np.max(second / np.maximum(np.abs(c).max(axis=0), 1e-300)) > 1e-3


def test_a_box_not_multiaffine_is_refused(monkeypatch: pytest.MonkeyPatch,
                                         px4: dict[str, np.ndarray],
                                         caplog: pytest.LogCaptureFixture) -> None:
    """A loop whose matrix is quadratic in kappa: the batch falls back to member by member
    (a warning), and the certificate's own second-difference check refuses it."""
    def bent(loop: AxisLoop, ga: float, gr: float, lag_s: float) -> np.ndarray:
        return loop_matrix(loop, ga, gr, lag_s**2 / LAG)

    monkeypatch.setattr(sc, "loop_matrix", bent)
    with caplog.at_level(logging.WARNING, logger="mavquad.stackcert"), \
            pytest.raises(StructureError, match="not multiaffine in parameter 0"):
        _certify(px4, 0.003)
    assert "member by member" in caplog.text


def test_the_px4_case_is_certified_and_every_member_checked_meets_the_requirement(
        px4: dict[str, np.ndarray]) -> None:
    """Gains +-0.3 %, b +-1 %, lag [18, 22] ms, q in [-0.6, 0.6]^2: certified; all 2^14
    vertices and 2000 random members meet the requirement on stack_poles."""
    t0 = time.perf_counter()
    res = _certify(px4, 0.003)
    elapsed = time.perf_counter() - t0
    log.info("PX4-like stack certificate: %.3f s, %s", elapsed, res)
    assert res.passed, res.reason
    assert res.reason == ""
    assert res.vertices == 2**10 + 2**4
    assert res.segments > 2 * (64 * 3 + 256)  # both factors, refined
    assert res.min_margin > 1.0
    assert res.root_bound == pytest.approx(np.pi / T)
    assert res.condition == SAMPLED_CONDITION
    assert elapsed < 10.0
    m = _members(px4, 0.003, 2000)
    poles = stack_poles(PX4, m[:, 0:3], m[:, 3:6], m[:, 6:9], m[:, 9:12], m[:, 12:14])
    assert poles.shape == (2**14 + 2000, 16)
    assert np.all(_meets(poles))


def test_the_certificate_is_tight_and_refuses_a_box_holding_a_violating_member(
        px4: dict[str, np.ndarray]) -> None:
    """+-0.57 % is certified; at +-0.58 % a vertex moves the pitch pole out of its disk, and
    the certificate says no, naming the factor; +-1 % likewise (a residue right of gamma)."""
    assert _certify(px4, 0.0057).passed
    for w in (0.0058, 0.01):
        m = box_vertices(*_boxes_as_rows(px4, w))
        poles = stack_poles(PX4, m[:, 0:3], m[:, 3:6], m[:, 6:9], m[:, 9:12], m[:, 12:14])
        assert not np.all(_meets(poles))
        res = _certify(px4, w)
        assert not res.passed
        assert res.reason.startswith("roll-pitch factor: ")
        assert res.segments > 0


def _boxes_as_rows(p: dict[str, np.ndarray], w: float) -> tuple[np.ndarray, np.ndarray]:
    lo = np.r_[p["ka"] * (1 - w), p["kr"] * (1 - w), p["b"] * 0.99, [0.018] * 3, [-0.6] * 2]
    hi = np.r_[p["ka"] * (1 + w), p["kr"] * (1 + w), p["b"] * 1.01, [0.022] * 3, [0.6] * 2]
    return lo, hi


def test_nominal_counts_and_inputs_are_checked(px4: dict[str, np.ndarray]) -> None:
    """Without -3 among the desired poles the nominal's pitch pole sits on gamma: refused
    before any segment; a disk reaching pi/T, a nominal outside its box: input errors."""
    res = _certify(px4, 0.003, desired=DESIRED[:2])
    assert not res.passed
    assert res.reason.startswith("nominal residue pole -3")
    assert "is not left of the gamma line -3.0" in res.reason
    assert res.segments == 0
    with pytest.raises(DesignInputError, match="fold"):
        _certify(px4, 0.003, desired=(*DESIRED, -20 + 1j * (np.pi / T - 0.05)))
    off = StackMember(tuple(px4["ka"] * 1.01), tuple(px4["kr"]), tuple(px4["b"]), (LAG,) * 3)
    with pytest.raises(DesignInputError, match="nominal k_angle .* outside its box"):
        _certify(px4, 0.003, nominal=off)


@pytest.mark.parametrize("variable", ["delta", "z"])
def test_the_sampled_certificate_on_families_whose_roots_are_known(variable: str) -> None:
    """T = 0.1 s: roots s = -2 (the disk's centre), -5 and a dead-beat z = 0 pass; a member
    with a root on gamma (-3) fails at that point; in either variable."""
    t = 0.1

    def coeffs(s_roots: list[complex], dead: int = 0) -> np.ndarray:
        z = np.r_[np.exp(np.asarray(s_roots, dtype=complex) * t), np.zeros(dead)]
        return np.real(np.poly(z if variable == "z" else (z - 1) / t))

    fam = coeffs([-2.0, -5.0], dead=1)
    res = certify_sampled_coefficients([fam], [-2.0, -5.0, -np.inf], [-2.0], 0.5, -3.0, t,
                                       variable=variable)
    assert res.passed, res.reason
    assert res.min_margin > 1.0
    res = certify_sampled_coefficients([fam, coeffs([-2.0, -3.0], dead=1)], None, [-2.0], 0.5,
                                       -3.0, t, variable=variable)
    head = "a root lies on or within 1e-09 of the boundary near s = "
    assert res.reason.startswith(head)
    assert abs(complex(res.reason[len(head):].replace("i", "j")) + 3.0) < 1e-6


def test_a_hundred_thousand_members_take_seconds(px4: dict[str, np.ndarray]) -> None:
    """stack_poles' batch: 20 000 PX4-like members well inside the budget (1e5 in ~5 s)."""
    m = _members(px4, 0.003, 20_000 - 2**14)
    t0 = time.perf_counter()
    poles = stack_poles(PX4, m[:, 0:3], m[:, 3:6], m[:, 6:9], m[:, 9:12], m[:, 12:14])
    assert time.perf_counter() - t0 < 10.0
    assert poles.shape == (20_000, 16)
    assert np.all(np.isfinite(poles))
