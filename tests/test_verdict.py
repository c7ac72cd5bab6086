"""The pole check's decision rule (mavquad.verdict) and the pre-checks (mavquad.identify):
error rates on simulated identifications with known poles (pure arrays)."""

from __future__ import annotations

import numpy as np
import pytest

from mavquad.identify import excitation_snr, rate_check
from mavquad.verdict import decide

DESIRED = np.array([-2 + 2j, -2 - 2j, -3.0])
RESIDUES = np.array([-6.48, -20.8 + 13.8j, -20.8 - 13.8j, -22.8 + 8.0j, -22.8 - 8.0j, -45.4])
RES_SIGMA = np.array([0.01, 0.15, 0.15, 0.25, 0.25, 0.8])
RADIUS, GAMMA = 0.1, -3.0
CASES = 400


def _identified(true_retained: np.ndarray, sigma: float, rng: np.random.Generator
                ) -> tuple[np.ndarray, np.ndarray]:
    """An identification of the loop: truth plus complex Gaussian errors of RMS modulus
    ``sigma`` (the conjugate pole gets the conjugate error, as an estimate does)."""
    e = rng.normal(0, sigma / np.sqrt(2), 2) @ np.array([1, 1j])
    e3 = rng.normal(0, sigma)  # a real pole's error is real
    ret = np.array([true_retained[0] + e, np.conj(true_retained[0] + e), true_retained[2] + e3])
    er = rng.normal(0, 1, RESIDUES.size) * RES_SIGMA
    res = RESIDUES + er
    res[2], res[4] = np.conj(res[1]), np.conj(res[3])
    return (np.concatenate([ret, res]),
            np.concatenate([[sigma, sigma, sigma], RES_SIGMA]))


def _moved(distance: float, rng: np.random.Generator) -> np.ndarray:
    """The designed poles, the pair and the real pole each moved by ``distance``."""
    ang = rng.uniform(0, 2 * np.pi)
    pair = DESIRED[0] + distance * np.exp(1j * ang)
    return np.array([pair, np.conj(pair), DESIRED[2] + distance * rng.choice([-1, 1])])


@pytest.mark.parametrize("sigma", [0.003, 0.01])
def test_true_poles_within_half_the_radius_pass(sigma: float) -> None:
    """>= 95 % PASS (and never FAIL) when every true pole lies within radius / 2, at the
    sigma the check resolves (0.003 on the demo's flights; 0.01 = radius / 10, the bound)."""
    rng = np.random.default_rng(1)
    verdicts = []
    for _ in range(CASES):
        true = _moved(rng.uniform(0, RADIUS / 2), rng)
        p, s = _identified(true, sigma, rng)
        verdicts.append(decide(DESIRED, p, s, RADIUS, GAMMA).verdict)
    assert verdicts.count("PASS") >= 0.95 * CASES
    assert "FAIL" not in verdicts


@pytest.mark.parametrize("sigma", [0.003, 0.01, 0.03, 0.1])
def test_true_poles_one_and_a_half_radius_away_never_pass(sigma: float) -> None:
    rng = np.random.default_rng(2)
    verdicts = []
    for _ in range(CASES):
        p, s = _identified(_moved(1.5 * RADIUS, rng), sigma, rng)
        verdicts.append(decide(DESIRED, p, s, RADIUS, GAMMA).verdict)
    assert "PASS" not in verdicts
    if sigma <= 0.01:  # resolved: the evidence shows it outside
        assert verdicts.count("FAIL") >= 0.95 * CASES


def test_residue_right_of_gamma_fails_and_unresolved_is_inconclusive() -> None:
    rng = np.random.default_rng(3)
    for _ in range(CASES):
        p, s = _identified(_moved(0.0, rng), 0.003, rng)
        p = p.copy()
        p[3] = -2.5 + rng.normal(0, 0.01)  # the "-6.48" residue right of gamma -3
        assert decide(DESIRED, p, s, RADIUS, GAMMA).verdict == "FAIL"
        s2 = s.copy()
        s2[3] = 1.0  # now it cannot say which side
        v = decide(DESIRED, p, s2, RADIUS, GAMMA)
        assert v.verdict == "INCONCLUSIVE"
        assert any("straddles gamma" in r for r in v.reasons)


def test_an_identification_that_resolves_nothing_never_decides() -> None:
    """Sigma far above the radius (a log that cannot identify): never PASS, never FAIL,
    wherever the true poles are (inside, on, or 1.5 radius outside the circle)."""
    rng = np.random.default_rng(4)
    for i in range(CASES):
        dist = (0.0, RADIUS, 1.5 * RADIUS)[i % 3]
        p, s = _identified(_moved(dist, rng), 1.0, rng)
        s = np.maximum(s, 5.0)
        v = decide(DESIRED, p, s, RADIUS, GAMMA)
        assert v.verdict == "INCONCLUSIVE"
        assert v.reasons
        assert "information" in v.reasons[0]


def test_rate_check() -> None:
    assert rate_check(0.004, 45.0)[0]
    ok, msg = rate_check(0.5, 3.0)  # ATTITUDE at 2 Hz against the -2 +- 2i pair
    assert not ok
    assert "higher logging rate" in msg
    assert not rate_check(float("nan"), 3.0)[0]


def test_excitation_snr_tells_noise_from_a_response() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(2500) * 0.004
    resp = 0.1 * np.exp(-2 * t) * np.cos(2 * t)
    for _ in range(50):
        noise = 0.002 * rng.standard_normal((t.size, 2))
        snr = excitation_snr(np.column_stack([resp, np.zeros_like(t)]) + noise)
        assert snr[0] > 5
        assert snr[1] < 1.5
