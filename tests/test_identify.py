from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from mavquad.errors import DesignInputError
from mavquad.identify import identify_poles, match_poles
from mavquad.spread import sort_poles

#: A decoupled closed loop with known poles: -2 +- 2i (axis 1), -3 and -11.4 (axis 2).
ACL = np.zeros((4, 4))
ACL[0, 1] = ACL[2, 3] = 1.0
ACL[1, :2] = [-8.0, -4.0]
ACL[3, 2:] = [-3.0 * 11.4, -(3.0 + 11.4)]
TRUE = sort_poles(np.linalg.eigvals(ACL))
DT = 0.004


def _flight(noise: float, rng: np.random.Generator, seconds: float = 6.0) -> np.ndarray:
    ad = expm(ACL * DT)
    x = [np.array([0.3, 0.0, -0.2, 0.0])]
    for _ in range(int(seconds / DT)):
        x.append(ad @ x[-1])
    xs = np.array(x)
    return xs + noise * rng.standard_normal(xs.shape) * np.array([1, 5, 1, 5])


def test_exact_without_noise(rng: np.random.Generator) -> None:
    ident = identify_poles(_flight(0.0, rng), DT, state_blocks=[(0, 1), (2, 3)], snr=0)
    np.testing.assert_allclose(ident.poles, TRUE, atol=1e-6)


def test_dominant_poles_within_5_percent_under_noise(rng: np.random.Generator) -> None:
    # sensor noise as the simulated vehicle's default: 0.002 rad, 0.01 rad/s
    errs = []
    for _ in range(20):
        ident = identify_poles(_flight(0.002, rng), DT, state_blocks=[(0, 1), (2, 3)])
        matches, _ = match_poles([-2 + 2j, -2 - 2j, -3], ident)
        errs.append([m.error / abs(m.designed) for m in matches])
    mean_err = np.mean(errs, axis=0)
    assert np.all(mean_err < 0.05), mean_err


def test_unbiased_where_least_squares_is_not(rng: np.random.Generator) -> None:
    iv, ls = [], []
    for _ in range(20):
        x = _flight(0.004, rng)
        iv.append(identify_poles(x, DT, state_blocks=[(0, 1), (2, 3)]).poles)
        x0, x1 = x[:-1].T, x[1:].T
        f = x1 @ np.linalg.pinv(x0)
        ls.append(sort_poles(np.log(np.linalg.eigvals(f).astype(complex)) / DT))
    # plain one-step least squares on noisy states is far off; IV is centred on the truth
    bias_ls = np.abs(np.mean(ls, axis=0) - TRUE).max()
    assert bias_ls > 1.0
    iv_mean = np.mean(iv, axis=0)
    for p in (-2 + 2j, -2 - 2j, -3):
        assert np.min(np.abs(iv_mean - p)) < 0.1


def test_sigma_matches_the_spread(rng: np.random.Generator) -> None:
    poles, sigmas = [], []
    for i in range(25):
        ident = identify_poles(_flight(0.002, rng), DT, state_blocks=[(0, 1), (2, 3)], seed=i)
        poles.append(ident.poles)
        sigmas.append(ident.sigma)
    spread = np.sqrt(np.mean(np.abs(np.array(poles) - np.mean(poles, axis=0)) ** 2, axis=0))
    ratio = np.mean(sigmas, axis=0) / spread
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_known_inputs_are_separated(rng: np.random.Generator) -> None:
    # x' = A x + g e with a known decaying input e: F must not absorb it
    a = np.array([[0.0, 1.0], [-8.0, -4.0]])
    g = np.array([0.0, 3.0])
    x = np.array([0.3, 0.0])
    xs, us = [], []
    for k in range(1500):
        e = np.exp(-0.5 * k * DT)
        xs.append(x.copy())
        us.append([e])
        x = x + DT * (a @ x + g * e)
    ident = identify_poles(np.array(xs), DT, inputs=[np.array(us)], snr=0)
    np.testing.assert_allclose(ident.poles, [-2 - 2j, -2 + 2j], atol=0.05)


def test_bad_input() -> None:
    with pytest.raises(DesignInputError, match="sample period"):
        identify_poles(np.zeros((100, 2)), 0.0)
    with pytest.raises(DesignInputError, match="no segment"):
        identify_poles(np.zeros((5, 2)), 0.01)


# -- the structured fit of the flown plant (mavquad.axisfit, mavquad.flownid) -------------

def _axis_flight(tau_s: float, gains: tuple[float, float], rng: np.random.Generator,
                 noise: tuple[float, float], n: int = 1500, x0: tuple[float, ...] = (0.3, 0, 0),
                 d: float = 0.0) -> np.ndarray:
    """One axis [theta, omega] of the exact sampled loop with state feedback, measured."""
    from mavquad.axisfit import axis_transition

    phi, gam = axis_transition(tau_s, 0.004)
    acl = phi - gam[:, :1] @ np.array([[gains[0], gains[1], 0.0]])
    x = np.array(x0, dtype=float)
    out = np.empty((n, 2))
    for k in range(n):
        out[k] = x[:2]
        x = acl @ x + gam[:, 1] * d
    return out + rng.standard_normal((n, 2)) * np.array(noise)


def test_axis_fit_recovers_the_plant_without_noise() -> None:
    from mavquad.axisfit import fit_axis

    y = _axis_flight(0.02, (8.0, 4.0), np.random.default_rng(0), (0.0, 0.0), d=0.01)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="state_feedback", gains0=(7.0, 3.5),
                 tau0_s=0.03)
    assert f.value("tau_s") == pytest.approx(0.02, rel=1e-6)
    assert f.value("g_angle") == pytest.approx(8.0, rel=1e-6)
    assert f.value("g_rate") == pytest.approx(4.0, rel=1e-6)
    assert f.value("d") == pytest.approx(0.01, rel=1e-4)


def test_axis_fit_known_input_recovers_the_gain() -> None:
    from mavquad.axisfit import axis_transition, fit_axis

    rng = np.random.default_rng(1)
    phi, gam = axis_transition(0.02, 0.004)
    u = np.repeat(rng.choice([-1.0, 1.0], 400), 4) * 1e-4  # N
    x = np.array([0.1, 0.0, 0.0])
    ys = []
    for uk in u:
        ys.append(x[:2].copy())
        x = phi @ x + gam[:, 0] * 2894.6 * uk
    y = np.array(ys)
    f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="known_input", command=u)
    assert f.value("beta") == pytest.approx(2894.6, rel=1e-6)
    assert f.value("tau_s") == pytest.approx(0.02, rel=1e-6)


def test_axis_fit_is_unbiased_and_its_sigma_honest() -> None:
    """On 16 noisy flights with known truth: each parameter's mean error is below its
    sigma / 2 and the RMS of error / sigma lies in [0.6, 1.5] (sigma neither hides nor
    overstates the spread)."""
    from mavquad.axisfit import fit_axis

    rng = np.random.default_rng(7)
    truth = {"tau_s": 0.022, "g_angle": 8.0, "g_rate": 4.0}
    errs: dict[str, list[float]] = {k: [] for k in truth}
    sig: dict[str, list[float]] = {k: [] for k in truth}
    for _ in range(16):
        y = _axis_flight(0.022, (8.0, 4.0), rng, (0.002, 0.01), x0=(0.3, 0.5, 0.0))
        f = fit_axis(y[:, 0], y[:, 1], 0.004, mode="state_feedback", gains0=(7.0, 3.5))
        for k, v in truth.items():
            errs[k].append(f.value(k) - v)
            sig[k].append(f.std(k))
    for k in truth:
        e, s = np.array(errs[k]), np.array(sig[k])
        assert abs(e.mean()) < 0.5 * s.mean(), k
        assert 0.6 < np.sqrt(np.mean((e / s) ** 2)) < 1.5, k


def test_axis_fit_refuses_bad_input() -> None:
    from mavquad.axisfit import fit_axis

    with pytest.raises(DesignInputError, match="at least 50"):
        fit_axis(np.zeros(10), np.zeros(10), 0.004, gains0=(1.0, 1.0))
    with pytest.raises(DesignInputError, match="needs the command"):
        fit_axis(np.zeros(100), np.zeros(100), 0.004, mode="known_input")
    with pytest.raises(DesignInputError, match="command must be finite"):
        fit_axis(np.zeros(100), np.zeros(100), 0.004, mode="known_input", command=np.zeros(3))


@pytest.fixture(scope="module")
def flown_k(loaded_design):  # type: ignore[no-untyped-def]
    """The default design (made for the flown plant), with the truth of its nine poles."""
    from sitl_bridge.check.poles import predicted_poles

    return loaded_design, predicted_poles(loaded_design)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["offboard", "onboard"])
def test_flown_identification_of_a_physics_flight(flown_k, mode: str) -> None:  # type: ignore[no-untyped-def]
    """A 10 s flight of the vehicle's own physics (offboard: 0.5 % PRBS; onboard: four
    transients): retained poles within 3 sigma of the truth, sigma <= radius / 10."""
    from sim_flight import prbs_nm, simulate

    from mavquad.flownid import identify_flown, regress_gains

    d, truth = flown_k
    af = d.airframe
    inertia = (af.ixx_kg_m2, af.iyy_kg_m2, af.izz_kg_m2)
    if mode == "offboard":
        exc = prbs_nm(af, 2501, 0.005, 3)
        y, u = simulate(d.k, af, "offboard", 3, 10.0, excitation_nm=exc)
        kap, rel = regress_gains(y, u - exc / af.arm_m)
        assert rel < 1e-9
        ident = identify_flown(y, 0.004, mode="known_input", command=u, k_applied=kap,
                               inertia_kg_m2=inertia)
    else:
        ics = [(0.3, -0.2, 0.1), (-0.3, 0.3, -0.4), (0.2, 0.3, 0.4), (-0.3, -0.3, -0.4)]
        parts = [simulate(d.k, af, "onboard", 10 + j, 2.5, init=ic)[0]
                 for j, ic in enumerate(ics)]
        starts = np.cumsum([len(p) for p in parts[:-1]])
        b = af.b()
        g0 = np.array([[b[i] * d.k[i, 2 * i], b[i] * d.k[i, 2 * i + 1]] for i in range(3)])
        ident = identify_flown(np.vstack(parts), 0.004, mode="state_feedback", gains0=g0,
                               inertia_kg_m2=inertia, segment_starts=starts)
    for p in d.desired:
        j = int(np.argmin(np.abs(ident.poles - p)))
        t = truth[int(np.argmin(np.abs(truth - p)))]
        assert ident.sigma[j] <= d.radius / 10
        assert abs(ident.poles[j] - t) <= 3 * ident.sigma[j]
