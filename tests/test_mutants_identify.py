"""Tests written against the mutants of ``mavquad/identify.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/identify.py``): the prechecks every log goes through (the
sample-rate rule, the noise level from second differences, the signal-to-noise ratio) and
the generic estimator's helpers, each on inputs whose answer is derived by hand in the test.
"""

from __future__ import annotations

import numpy as np
import pytest

from mavquad.identify import (
    Identification,
    _iv_estimate,
    _poles_of,
    _window,
    excitation_snr,
    match_poles,
    noise_level,
    rate_check,
)

#: alternating +-h: first differences +-2h, second differences +-4h (std exactly 4h over an
#: even count), so noise_level = 4h / sqrt 6 and the tail level of _window = 2h / sqrt 2.
ALT = np.array([1.0, -1.0] * 20)


def test_rate_check_messages_and_rule_by_hand() -> None:
    ok, msg = rate_check(0.004, 50.0)  # 250 Hz = 1570.8 rad/s >= 10 x 50
    assert ok
    assert msg == ("states logged at 250 Hz (1.57e+03 rad/s) against the fastest pole to "
                   "identify, 50 rad/s: enough")
    ok, msg = rate_check(0.5, 3.0)  # 2 Hz = 12.57 rad/s < 30: needs 30 / (2 pi) = 4.77 Hz
    assert not ok
    assert msg == ("states logged at 2 Hz (12.6 rad/s) against the fastest pole to identify, "
                   "3 rad/s: needs at least 4.77 Hz (a higher logging rate)")
    ws = 2 * np.pi / 0.01
    assert rate_check(0.01, ws, factor=1.0)[0]  # exactly at the bound: enough
    assert not rate_check(0.01, np.nextafter(ws, np.inf), factor=1.0)[0]
    for dt in (0.0, -0.004, float("inf"), float("nan")):
        assert rate_check(dt, 50.0) == (False, f"the states have no usable sample period "
                                               f"({dt})")


def test_noise_level_per_column_by_hand() -> None:
    x = np.column_stack([0.5 * ALT, 3.0 + 0.25 * np.arange(40.0), 2.0 * ALT])
    np.testing.assert_allclose(noise_level(x), [2.0 / np.sqrt(6), 0.0, 8.0 / np.sqrt(6)],
                               rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(noise_level(0.5 * ALT), [2.0 / np.sqrt(6)], rtol=1e-14)
    assert noise_level(np.zeros((3, 2))).tolist() == [np.inf, np.inf]  # under 4 samples
    assert np.all(np.isfinite(noise_level(np.zeros((4, 2)))))


def test_excitation_snr_by_hand() -> None:
    # column 0: 5 + alternating 1 (RMS about the mean 1, level 4 / sqrt 6); column 1: a ramp
    # (no second differences: no noise, any response is infinitely clear); column 2: -7 + 2 alt
    x = np.column_stack([5.0 + ALT, np.arange(40.0), -7.0 + 2.0 * ALT])
    snr = excitation_snr(x)
    np.testing.assert_allclose(snr[[0, 2]], [np.sqrt(6) / 4, np.sqrt(6) / 4], rtol=1e-14)
    assert np.isinf(snr[1])
    assert snr.dtype == np.float64
    np.testing.assert_allclose(excitation_snr(5.0 + ALT), [np.sqrt(6) / 4], rtol=1e-14)


def test_window_ends_where_the_response_sinks_into_the_noise() -> None:
    quiet = 0.25 * ALT[:20]  # tail level 0.5 / sqrt 2 = 0.354: 10 x that is 3.54
    seg = np.concatenate([np.full(10, 5.0), quiet])[:, None]
    assert _window(seg, 10.0, 5).shape == (10, 1)  # rows 0-9 are loud, then noise only
    assert _window(seg, 10.0, 15).shape == (15, 1)  # never shorter than the minimum
    assert _window(seg, 20.0, 5).shape == (30, 1)  # 5 < 20 x 0.354: nothing loud, all
    only_noise = quiet[:, None]
    assert _window(only_noise, 10.0, 3).shape == (20, 1)  # nothing loud: all of it
    silent_tail = np.concatenate([np.full(10, 5.0), np.zeros(20)])[:, None]
    assert _window(silent_tail, 10.0, 3).shape == (30, 1)  # no noise measured: all of it


def test_poles_of_a_singular_transition() -> None:
    t = 0.5
    p = _poles_of(np.diag([0.0, 1.0]), t)  # eigenvalue 0 is taken as 1e-300
    np.testing.assert_allclose(sorted(p.real), [np.log(1e-300) / t, 0.0], rtol=1e-15)
    np.testing.assert_allclose(_poles_of(np.diag([np.exp(-1.0), np.exp(-2.0)]), t).real,
                               [-2.0, -4.0], rtol=1e-14)


def test_iv_estimate_falls_back_to_the_pseudo_inverse() -> None:
    x0 = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])  # a state that never moves: singular
    x1 = np.array([[2.0, 4.0, 6.0], [1.0, 2.0, 3.0]])
    # b = x0 x0^T = diag(14, 0), a = x1 x0^T = [[28, 0], [14, 0]]: a pinv(b) by hand
    np.testing.assert_allclose(_iv_estimate(x0, x1, x0), [[2.0, 0.0], [1.0, 0.0]],
                               rtol=1e-14, atol=1e-15)
    x0 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
    f = np.array([[0.5, 0.25], [-1.0, 2.0]])
    np.testing.assert_allclose(_iv_estimate(x0, f @ x0, x0), f, rtol=1e-14)


def test_match_poles_takes_each_identified_pole_once() -> None:
    ident = Identification(np.array([-2.05 + 0j, -5.0 + 0j, -9.0 + 1j]),
                           np.array([0.01, 0.02, 0.03]), 100, 0.004, 10)
    matches, left = match_poles([-2.0, -2.1], ident)  # both nearest to -2.05
    assert [(m.designed, m.identified) for m in matches] == [(-2.0, -2.05), (-2.1, -5.0)]
    assert matches[0].error == pytest.approx(0.05, abs=1e-15)
    assert matches[1].error == pytest.approx(2.9, abs=1e-15)
    assert [m.sigma for m in matches] == [0.01, 0.02]
    assert left.tolist() == [-9.0 + 1j]


# --- identify_poles and its private steps -------------------------------------------------

def _free(a: np.ndarray, x0: np.ndarray, dt: float, n: int) -> np.ndarray:
    """n samples of x' = a x from x0, exactly stepped by the matrix exponential."""
    from scipy.linalg import expm

    ad = expm(a * dt)
    x = [np.asarray(x0, dtype=float)]
    for _ in range(n - 1):
        x.append(ad @ x[-1])
    return np.array(x)


def _two_axes(n: int = 300) -> np.ndarray:
    """Two decoupled axes: s^2 + 4.6 s + 6.29 (-2.3 +- 1i) and s^2 + 4.2 s + 13.41
    (-2.1 +- 3i), sampled at 100 Hz, noise-free."""
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    a[1] = [-6.29, -4.6, 0, 0]
    a[3] = [0, 0, -13.41, -4.2]
    return _free(a, np.array([1.0, 0.0, -0.5, 0.3]), 0.01, n)


def test_identify_two_blocks_exactly_with_their_bookkeeping() -> None:
    from mavquad.identify import identify_poles

    res = identify_poles(_two_axes(), 0.01, state_blocks=[(0, 1), (2, 3)], snr=0, reps=2)
    # sorted by real part then imaginary part (the real parts -2.3 and -2.1 differ, so
    # their order is by real part, not by imaginary part)
    np.testing.assert_allclose(res.poles, [-2.3 - 1j, -2.3 + 1j, -2.1 - 3j, -2.1 + 3j],
                               atol=1e-8)
    assert res.dt_s == 0.01
    assert res.horizon == 4  # 0.04 s at 100 Hz
    assert res.samples == 2 * (300 - 4 - 2)  # per block: pairs x[k], x[k + 4], z = x[k - 2]
    assert np.all(np.isfinite(res.sigma))  # two replications are enough for a spread
    again = identify_poles(_two_axes(), 0.01, state_blocks=[(0, 1), (2, 3)], snr=0, reps=2)
    np.testing.assert_array_equal(again.sigma, res.sigma)  # seeded
    one = identify_poles(_two_axes(), 0.01, horizon_s=0.0, snr=0, reps=2)
    assert one.horizon == 1  # at least one step
    assert one.samples == 300 - 1 - 2


def test_identify_default_seed_is_zero_and_the_seed_matters() -> None:
    from mavquad.identify import identify_poles

    rng = np.random.default_rng(3)
    x = _two_axes()[:, :2] + 1e-3 * rng.standard_normal((300, 2))
    base = identify_poles(x, 0.01, snr=0, reps=5)
    np.testing.assert_array_equal(identify_poles(x, 0.01, snr=0, reps=5, seed=0).sigma,
                                  base.sigma)
    assert not np.array_equal(identify_poles(x, 0.01, snr=0, reps=5, seed=1).sigma,
                              base.sigma)


def test_identify_refusals_and_their_messages() -> None:
    from mavquad.errors import DesignInputError, ShapeError
    from mavquad.identify import identify_poles

    x = _two_axes()[:, :2]
    msg = r"^lag must be >= 1, reps >= 2 and horizon_s >= 0$"
    for kw in (dict(lag=0), dict(reps=1), dict(horizon_s=-0.01)):
        with pytest.raises(DesignInputError, match=msg):
            identify_poles(x, 0.01, snr=0, **kw)  # type: ignore[arg-type]
    for kw in (dict(lag=1), dict(reps=2), dict(horizon_s=0.0)):  # the limits themselves
        assert identify_poles(x, 0.01, snr=0, **kw).poles.size == 2  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"^segment must have shape nxn, got 300$"):
        identify_poles([x[:, 0]], 0.01)
    with pytest.raises(ShapeError, match=r"^inputs must have shape nxn, got 300$"):
        identify_poles([x], 0.01, inputs=[np.zeros(300)])
    # a sequence of segments of different lengths is a list, not one array
    two = identify_poles([x[:200], x[100:]], 0.01, snr=0, reps=2)
    assert two.samples == (200 - 6) + (200 - 6)


def test_pairs_length_rule() -> None:
    from mavquad.errors import DesignInputError
    from mavquad.identify import _pairs

    lag, m = 2, 4
    seg = np.arange(2.0 * (lag + m + 3)).reshape(-1, 2)  # exactly lag + m + 3 samples: used
    x0, x1, z = _pairs([seg[:lag + m + 2], seg], lag, m)  # the shorter one is skipped
    assert x0.shape == (2, 3)
    np.testing.assert_array_equal(x0, seg[lag:lag + 3].T)
    np.testing.assert_array_equal(x1, seg[lag + m:].T)
    np.testing.assert_array_equal(z, seg[:3].T)
    with pytest.raises(DesignInputError, match=r"^no segment has more than 8 samples to "
                                               r"identify from$"):
        _pairs([seg[:lag + m + 2]], lag, m)


def test_one_step_is_the_principal_root() -> None:
    from mavquad.identify import _one_step

    np.testing.assert_allclose(_one_step(np.diag([np.exp(-2.0), np.exp(-4.0)]), 2),
                               np.diag([np.exp(-1.0), np.exp(-2.0)]), rtol=1e-14)
    np.testing.assert_allclose(_one_step(np.diag([0.0, 1.0]), 2), np.diag([1e-150, 1.0]),
                               rtol=1e-14, atol=0)


def test_window_and_its_minimum_inside_identify() -> None:
    """The part of a segment used: the response, then noise 1e-6 (10 x its level 1.4e-5 is
    above it): rows 0-99 are used; never fewer than lag + m + 20 rows; snr 0 uses every
    row (trailing exact zeros too, which any window would cut)."""
    from mavquad.identify import identify_poles

    resp = _two_axes(100)[:, :2]
    noise = 1e-6 * np.column_stack([ALT[:20]] * 2)
    seg = np.vstack([resp] + [noise] * 10)  # 100 + 200 rows
    assert identify_poles(seg, 0.01, reps=2).samples == 100 - 6
    assert identify_poles(seg, 0.01, reps=2, snr=1.0).samples == 100 - 6  # 1e-6 < 1.41e-6
    assert identify_poles(seg, 0.01, reps=2, snr=0.0).samples == 300 - 6  # no window
    zeros = np.vstack([seg, np.zeros((20, 2))])
    assert identify_poles(zeros, 0.01, reps=2, snr=0.0).samples == 320 - 6
    assert identify_poles(zeros, 0.01, reps=2, snr=1.0).samples == 100 - 6
    short = np.vstack([resp[:10]] + [noise] * 10)  # loud for 10 rows only
    assert identify_poles(short, 0.01, reps=2).samples == (2 + 4 + 20) - 6  # the minimum


def test_segment_noise_level_from_its_last_third() -> None:
    from mavquad.identify import _noise_level

    # rows 0-21 alternate +-10, rows 22-32 (the last third, from 2 * 33 // 3) +-1: ten first
    # differences of +-2, mean 0, so their std is exactly 2 and the level 2 / sqrt 2
    seg = np.concatenate([10.0 * ALT[:22], ALT[:11]])[:, None]
    np.testing.assert_allclose(_noise_level(seg), [np.sqrt(2.0)], rtol=1e-14)
    # 10 rows: the last 4 (from 2 * 10 // 3 = 6), differences [2, -2, 2] or the negatives:
    # std sqrt(32 / 9) = 4 sqrt 2 / 3, so the level is exactly 4 / 3
    np.testing.assert_allclose(_noise_level(ALT[:10, None]), [4.0 / 3.0], rtol=1e-14)
    np.testing.assert_array_equal(_noise_level(ALT[:9, None]), [0.0])  # a tail of 3 rows


def test_input_blocks_keep_each_axis_to_its_own_inputs() -> None:
    """Block A is driven by input 0; input 1 is block A's own angle, known to block B only.
    Given to block A as well, it would duplicate a regressor and the estimate of A's
    transition would split between the two (a pseudo-inverse): poles off."""
    from scipy.linalg import expm

    from mavquad.identify import identify_poles

    dt, n = 0.01, 400
    a_a = np.array([[0.0, 1.0], [-8.0, -4.0]])  # -2 +- 2i
    a_b = np.array([[0.0, 1.0], [-15.0, -8.0]])  # -3, -5
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[1, 2] = a_a, 1.0
    phi = expm(aug * dt)  # zero-order hold of u0 on block A's rate
    ad_b = expm(a_b * dt)
    u0 = np.random.default_rng(5).standard_normal(n)
    xa, xb = np.zeros((n, 2)), np.zeros((n, 2))
    xa[0], xb[0] = [0.3, 0.0], [-0.2, 0.1]
    for k in range(n - 1):
        xa[k + 1] = phi[:2, :2] @ xa[k] + phi[:2, 2] * u0[k]
        xb[k + 1] = ad_b @ xb[k]
    x = np.hstack([xa, xb])
    u = np.column_stack([u0, xa[:, 0]])
    res = identify_poles([x], dt, state_blocks=[(0, 1), (2, 3)], inputs=[u],
                         input_blocks=[(0,), (1,)], horizon_s=0.0, snr=0, reps=2)
    np.testing.assert_allclose(res.poles, [-5.0, -3.0, -2 - 2j, -2 + 2j], atol=1e-6)


def test_window_counts_a_sample_exactly_at_the_threshold_as_sunk() -> None:
    """A state is loud where |x| > snr x level, strictly: the tail's first differences are
    +-2 over an even count (std exactly 2), so the level is 2 / sqrt 2 and snr 2 makes the
    threshold exactly 2 x that; a head exactly on it is not loud, one ulp above it is."""
    level = 2.0 / np.sqrt(2.0)
    for head, rows in ((2.0 * level, 33), (np.nextafter(2.0 * level, np.inf), 13)):
        seg = np.concatenate([np.full(13, head), ALT[:20]])[:, None]  # tail: rows 22-32
        assert _window(seg, 2.0, 5).shape == (rows, 1)


def test_identified_poles_are_ordered_by_real_part_to_nine_decimals() -> None:
    """Block A -2 +- 1i, block B (-2 + 3e-10) +- 3i, identified to 1e-13 from exact
    free responses: real parts equal to 9 decimals, so the order is by imaginary part
    alone (B's -3i first); at 10 decimals A would come first."""
    from mavquad.identify import identify_poles

    def pair(re: float, im: float) -> np.ndarray:
        return np.array([[0.0, 1.0], [-(re * re + im * im), 2.0 * re]])

    a = np.zeros((4, 4))
    a[:2, :2], a[2:, 2:] = pair(-2.0, 1.0), pair(-2.0 + 3e-10, 3.0)
    x = _free(a, np.array([1.0, 0.0, -0.5, 0.3]), 0.01, 300)
    res = identify_poles(x, 0.01, state_blocks=[(0, 1), (2, 3)], snr=0, reps=2)
    want = [-2.0 + 3e-10 - 3j, -2.0 - 1j, -2.0 + 1j, -2.0 + 3e-10 + 3j]
    np.testing.assert_allclose(res.poles, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.poles.real[[0, 3]] + 2.0, [3e-10, 3e-10], atol=1e-12)


def test_bootstrap_copies_start_from_each_segment_s_first_sample() -> None:
    """The simulated copies are the model's response from each segment's first sample:
    what the segment holds after it does not change sigma (same seed), its first sample
    does."""
    from scipy.linalg import expm

    from mavquad.identify import _bootstrap_sigma

    a = np.array([[0.0, 1.0], [-8.0, -4.0]])  # -2 +- 2i
    f = expm(a * 0.04)  # the 4-step transition at 100 Hz
    poles = np.array([-2.0 - 2j, -2.0 + 2j])
    seg = _free(a, np.array([1.0, 0.0]), 0.01, 200)
    other = seg.copy()
    other[1:] = np.random.default_rng(2).standard_normal((199, 2))
    lv = [np.array([1e-3, 1e-3])]
    base = _bootstrap_sigma(f, poles, [seg], lv, 2, 4, 0.01, 10, 0)
    np.testing.assert_array_equal(_bootstrap_sigma(f, poles, [other], lv, 2, 4, 0.01, 10, 0),
                                  base)
    moved = seg.copy()
    moved[0] = seg[1]
    assert not np.allclose(_bootstrap_sigma(f, poles, [moved], lv, 2, 4, 0.01, 10, 0), base,
                           rtol=1e-6)
    assert np.all((base > 0) & (base < 0.5))  # 1e-3 noise on a unit response: small


def _hand_bootstrap(level: float, seed: int, reps: int = 6) -> tuple[str, float]:
    """One state x[k+1] = 0.5 x[k] from 1, six samples, lag 1, one step: each copy is
    0.5^k plus level x the next draws, its IV estimate F = sum(x[k+1] x[k-1]) /
    sum(x[k] x[k-1]) by hand. The sums are judged on the products scaled by 2^-1200
    (exact): a sum whose moduli add up below the largest double is finite in any order of
    summation (with or without fused multiply-adds); one whose exact value is beyond it
    overflows in any order. A copy fits ("S") when both sums are finite, fails ("F") when
    the numerator overflows (inf or nan over anything is not finite); anything else is "?"
    (such a seed is not used). Returns the pattern and sigma over the fitting copies."""
    rng = np.random.default_rng(seed)
    top, sc = np.finfo(float).max, 2.0 ** -600
    pole = np.log(0.5) / 0.01
    pattern, errs = "", []
    for _ in range(reps):
        x = (0.5 ** np.arange(6.0) + level * rng.standard_normal((6, 1))[:, 0]) * sc
        kinds = []
        for prod in (x[2:] * x[:-2], x[1:-1] * x[:-2]):
            if np.sum(np.abs(prod)) < top * sc * sc:
                kinds.append("finite")
            elif abs(np.sum(prod)) > top * sc * sc * (1 + 1e-9):
                kinds.append("overflow")
            else:
                kinds.append("?")
        if kinds[0] == "overflow":  # +-inf or nan over anything: not finite
            pattern += "F"
        elif kinds == ["finite", "finite"]:
            pattern += "S"
            est = float(np.sum(x[2:] * x[:-2]) / np.sum(x[1:-1] * x[:-2]))
            errs.append(abs(np.log(complex(est)) / 0.01 - pole) ** 2)
        else:
            pattern += "?"
    return pattern, (float(np.sqrt(np.mean(errs))) if len(errs) >= 2 else np.inf)


def test_bootstrap_skips_copies_that_fail_to_fit_and_needs_two_that_fit() -> None:
    """Noise of 7e153 on a 6-sample segment: the IV products (~5e307 x draw x draw)
    overflow for some draws and not others, so some copies fail to re-identify. They are
    skipped and the rest give sigma (by hand, seeded as the bootstrap is); with fewer than
    two fitting (1e160: every product overflows) sigma is inf."""
    from mavquad.identify import _bootstrap_sigma

    f = np.array([[0.5]])
    poles = np.array([np.log(0.5) / 0.01 + 0j])
    seg = 0.5 ** np.arange(6.0)[:, None]
    for level, seed, pattern in ((7e153, 69, "FSSSSS"), (7e153, 4, "FSFSSS"),
                                 (1e160, 0, "F" * 6)):
        got_pattern, want = _hand_bootstrap(level, seed)
        assert got_pattern == pattern  # a first copy that fails, later ones that fit
        with np.errstate(over="ignore", invalid="ignore"):
            got = _bootstrap_sigma(f, poles, [seg], [np.array([level])], 1, 1, 0.01, 6, seed)
        if np.isinf(want):
            assert got.tolist() == [np.inf]
        else:
            assert got[0] == pytest.approx(want, rel=1e-9)
