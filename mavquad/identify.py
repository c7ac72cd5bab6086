"""Closed-loop poles from sampled state trajectories, and the pure checks a log must pass
before any identification (pure arrays in and out).

The pole check itself identifies the flown plant with its structure
(:mod:`mavquad.axisfit`, :mod:`mavquad.flownid`) and decides by :mod:`mavquad.verdict`;
:func:`rate_check` and :func:`excitation_snr` say whether a log can support that at all.
:func:`identify_poles` below is the generic, structure-free estimator (any linear loop).

A free response of the closed loop obeys ``x[k+1] = Ad x[k]`` with ``Ad = expm(A_cl dt)``.
Measured states carry sensor noise, and plain least squares (``X1 X0^+``) is then biased
towards zero (errors in variables). The estimator here is instrumental variables: the
regressors are instrumented by the states ``lag`` samples earlier, which are uncorrelated
with the current noise, so the estimate is consistent under white measurement noise (and
under the process noise that feedback of that noise injects). Continuous-time poles are
``log(eig(F)) / (m dt)`` for the ``m``-step transition ``F``. Each pole's uncertainty is a
parametric bootstrap: the identified model is simulated from each segment's first sample,
white noise at the level measured on the segment is added, and the spread of the
re-identified poles is the standard error (a jackknife over blocks of this strongly
dependent, decaying data overstated it several times).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_matrix
from .errors import DesignInputError

__all__ = ["Identification", "identify_poles", "match_poles", "PoleMatch", "RATE_FACTOR",
           "MIN_SNR", "rate_check", "noise_level", "excitation_snr"]

#: The sample rate (rad/s) must exceed the fastest pole to identify this many times.
RATE_FACTOR = 10.0
#: A state channel carries a response when its RMS exceeds its noise this many times.
MIN_SNR = 5.0


def rate_check(dt_s: float, fastest_rad_s: float, factor: float = RATE_FACTOR
               ) -> tuple[bool, str]:
    """Can samples ``dt_s`` apart resolve a pole of modulus ``fastest_rad_s``?

    The sampling rate ``2 pi / dt_s`` (rad/s) must be at least ``factor`` times the pole's
    modulus (at 10 the pole's oscillation or decay spans more than ten samples).

    Parameters
    ----------
    dt_s : float
        Sample period, s.
    fastest_rad_s : float
        Modulus of the fastest pole the check must identify, rad/s.
    factor : float
        Required ratio.

    Returns
    -------
    (ok, message) : bool, str

    Examples
    --------
    >>> rate_check(0.004, 50.0)[0], rate_check(0.5, 3.0)[0]
    (True, False)
    """
    if not (dt_s > 0 and np.isfinite(dt_s)):
        return False, f"the states have no usable sample period ({dt_s})"
    ws = 2 * np.pi / dt_s
    ok = bool(ws >= factor * fastest_rad_s)
    msg = (f"states logged at {1 / dt_s:.3g} Hz ({ws:.3g} rad/s) against the fastest pole to "
           f"identify, {fastest_rad_s:.3g} rad/s: " + (
               "enough" if ok else f"needs at least {factor * fastest_rad_s / (2 * np.pi):.3g} "
               "Hz (a higher logging rate)"))
    return ok, msg


def noise_level(x: ArrayLike) -> NDArray[np.float64]:
    """White-noise level of each column from second differences (``std / sqrt 6``).

    A response sampled fast is smooth, so its second differences are noise; a column that
    is mostly noise gives its own RMS.
    """
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.shape[0] < 4:
        return np.full(a.shape[1], np.inf)
    return np.asarray(np.std(np.diff(a, 2, axis=0), axis=0) / np.sqrt(6.0))


def excitation_snr(x: ArrayLike) -> NDArray[np.float64]:
    """Per column: RMS about the mean over :func:`noise_level` (1 or less: noise only).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(2500) * 0.004
    >>> sig = 0.3 * np.exp(-2 * t) * np.cos(2 * t)
    >>> snr = excitation_snr(np.column_stack([sig + 0.002 * rng.standard_normal(t.size),
    ...                                       0.002 * rng.standard_normal(t.size)]))
    >>> bool(snr[0] > 10), bool(snr[1] < 1.5)
    (True, True)
    """
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    lvl = noise_level(a)
    rms = np.sqrt(np.mean((a - a.mean(axis=0)) ** 2, axis=0))
    return np.asarray(np.where(lvl > 0, rms / np.where(lvl > 0, lvl, 1.0), np.inf))

#: Default instrument lag (samples), prediction horizon (s), bootstrap replications, and
#: the signal-to-noise ratio below which the tail of a segment is left out.
DEFAULT_LAG = 2
DEFAULT_HORIZON_S = 0.04
DEFAULT_REPS = 30
DEFAULT_SNR = 10.0


@dataclass(frozen=True)
class Identification:
    """Identified closed-loop dynamics.

    Attributes
    ----------
    poles : numpy.ndarray of complex
        Continuous-time poles, rad/s, sorted by real part then imaginary part.
    sigma : numpy.ndarray
        Bootstrap standard error of each pole (RMS modulus of the complex error), rad/s.
    samples : int
        Sample pairs used (summed over state blocks).
    dt_s : float
        Sample period, s.
    horizon : int
        Prediction horizon in samples.
    """

    poles: NDArray[np.complex128]
    sigma: NDArray[np.float64]
    samples: int
    dt_s: float
    horizon: int


def _iv_estimate(x0: NDArray[np.float64], x1: NDArray[np.float64],
                 z: NDArray[np.float64]) -> NDArray[np.float64]:
    """``F`` solving ``x1 = F x0`` with instruments ``z`` (columns are samples)."""
    a = x1 @ z.T
    b = x0 @ z.T
    try:
        return np.asarray(np.linalg.solve(b.T, a.T).T)
    except np.linalg.LinAlgError:
        return np.asarray(a @ np.linalg.pinv(b))


def _poles_of(f: NDArray[np.float64], t_s: float) -> NDArray[np.complex128]:
    ev = np.linalg.eigvals(f).astype(complex)
    ev[ev == 0] = 1e-300
    return np.asarray(np.log(ev) / t_s)


def _noise_level(seg: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-state white-noise level from the last third (first differences / sqrt 2)."""
    tail = seg[2 * seg.shape[0] // 3 :]
    if tail.shape[0] < 4:
        return np.zeros(seg.shape[1])
    return np.asarray(np.std(np.diff(tail, axis=0), axis=0) / np.sqrt(2.0))


def _window(seg: NDArray[np.float64], snr: float, minimum: int) -> NDArray[np.float64]:
    """The segment up to where every state has sunk below ``snr`` x its noise level."""
    level = _noise_level(seg)
    if not np.any(level > 0):
        return seg
    loud = np.any(np.abs(seg) > snr * level[None, :], axis=1)
    idx = np.flatnonzero(loud)
    end = int(idx[-1]) + 1 if idx.size else seg.shape[0]
    return seg[: max(end, minimum)]


def _pairs(segments: Sequence[NDArray[np.float64]], lag: int, m: int,
           inputs: Sequence[NDArray[np.float64]] | None = None
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Regressors ``[x[k], u[k]]``, targets ``x[k + m]``, instruments ``[x[k - lag], u[k]]``."""
    x0s, x1s, zs = [], [], []
    for i, seg in enumerate(segments):
        n = seg.shape[0]
        if n < lag + m + 3:
            continue
        x0, x1, z = seg[lag : n - m], seg[lag + m :], seg[: n - m - lag]
        if inputs is not None:
            u = inputs[i][lag : n - m]
            x0, z = np.hstack([x0, u]), np.hstack([z, u])
        x0s.append(x0)
        x1s.append(x1)
        zs.append(z)
    if not x0s:
        raise DesignInputError(f"no segment has more than {lag + m + 2} samples to identify "
                               "from")
    return np.vstack(x0s).T, np.vstack(x1s).T, np.vstack(zs).T


def _fit(segs: Sequence[NDArray[np.float64]], lag: int, m: int, dt: float,
         inputs: Sequence[NDArray[np.float64]] | None = None
         ) -> tuple[NDArray[np.float64], NDArray[np.complex128], int]:
    x0, x1, z = _pairs(segs, lag, m, inputs)
    fg = _iv_estimate(x0, x1, z)
    f = fg[:, : x1.shape[0]]  # the state part; the rest multiplies the inputs
    return f, _poles_of(f, m * dt), x0.shape[1]


def _one_step(f: NDArray[np.float64], m: int) -> NDArray[np.float64]:
    """The one-sample transition whose m-th power is ``f`` (principal root)."""
    ev, vec = np.linalg.eig(f)
    ev = ev.astype(complex)
    ev[ev == 0] = 1e-300
    return np.asarray((vec @ np.diag(ev ** (1.0 / m)) @ np.linalg.inv(vec)).real)


def _bootstrap_sigma(f: NDArray[np.float64], poles: NDArray[np.complex128],
                     segs: Sequence[NDArray[np.float64]], levels: Sequence[NDArray[np.float64]],
                     lag: int, m: int, dt: float, reps: int, seed: int
                     ) -> NDArray[np.float64]:
    """Standard error of each pole: re-identify ``reps`` simulated copies of the segments
    (the identified model from each segment's first sample, plus white noise at the level
    measured on the segment)."""
    rng = np.random.default_rng(seed)
    ad = _one_step(f, m)
    clean = []
    for seg in segs:
        x = np.empty_like(seg)
        x[0] = seg[0]
        for k in range(1, seg.shape[0]):
            x[k] = ad @ x[k - 1]
        clean.append(x)
    draws = []
    for _ in range(reps):
        noisy = [c + lv[None, :] * rng.standard_normal(c.shape) for c, lv in zip(clean, levels,
                                                                                   strict=True)]
        try:
            _, pb, _ = _fit(noisy, lag, m, dt)
        except (np.linalg.LinAlgError, DesignInputError):
            continue
        draws.append(pb[[int(np.argmin(np.abs(pb - p))) for p in poles]])
    if len(draws) < 2:
        return np.full(poles.size, np.inf)
    d = np.array(draws)
    return np.asarray(np.sqrt(np.mean(np.abs(d - poles[None, :]) ** 2, axis=0)))


def identify_poles(segments: Sequence[ArrayLike] | ArrayLike, dt_s: float, *,
                   state_blocks: Sequence[Sequence[int]] | None = None,
                   inputs: Sequence[ArrayLike] | None = None,
                   input_blocks: Sequence[Sequence[int]] | None = None,
                   horizon_s: float = DEFAULT_HORIZON_S, lag: int = DEFAULT_LAG,
                   reps: int = DEFAULT_REPS, snr: float = DEFAULT_SNR,
                   seed: int = 0) -> Identification:
    """Identify the closed-loop poles from free-response segments.

    The model is ``x[k + m] = F x[k]`` with ``F = expm(A_cl m dt)`` over a horizon of
    ``m = round(horizon_s / dt_s)`` samples (one step at 250 Hz changes the state too little
    to see through noise), estimated by instrumental variables with instruments
    ``x[k - lag]``, on the part of each segment where the response stands above the noise
    (``snr`` x the noise level measured on the segment's last third).

    Parameters
    ----------
    segments : array_like, shape (n, s), or a sequence of such arrays
        Uniformly sampled states (rad, rad/s), one array per free-response segment.
    dt_s : float
        Sample period, s (the same for every segment).
    state_blocks : sequence of index sequences, optional
        Groups of state columns identified separately (the decoupled axes of the design,
        e.g. ``[(0, 1), (2, 3), (4, 5)]``); default one block with every state.
    inputs : sequence of array_like, optional
        Known exogenous signals per segment, shape (n, q), sampled with the states: the
        model becomes ``x[k + m] = F x[k] + G u[k]`` and only ``F`` gives poles. They must
        not carry the states' current measurement noise (they are their own instruments).
    input_blocks : sequence of index sequences, optional
        Which input columns enter each state block (default: all of them in every block).
    horizon_s : float
        Prediction horizon, s.
    lag : int
        Instrument lag in samples (>= 1; 2 also covers noise fed back through control).
    reps : int
        Simulated re-identifications behind each pole's standard error (>= 2).
    snr : float
        Signal-to-noise ratio that ends the useful part of a segment (0: use it all).
    seed : int
        Seed of the bootstrap noise.

    Returns
    -------
    Identification

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.linalg import expm
    >>> ad = expm(np.array([[0.0, 1.0], [-8.0, -4.0]]) * 0.01)
    >>> x = [np.array([1.0, 0.0])]
    >>> for _ in range(300):
    ...     x.append(ad @ x[-1])
    >>> np.round(identify_poles(np.array(x), 0.01, snr=0).poles, 6).tolist()
    [(-2-2j), (-2+2j)]
    """
    if not (dt_s > 0 and np.isfinite(dt_s)):
        raise DesignInputError(f"sample period must be positive, got {dt_s}")
    if lag < 1 or reps < 2 or horizon_s < 0:
        raise DesignInputError("lag must be >= 1, reps >= 2 and horizon_s >= 0")
    segs_in = [segments] if isinstance(segments, np.ndarray) else list(segments)  # type: ignore[arg-type]
    segs = [as_matrix(s, "segment", (None, None)) for s in segs_in]
    width = segs[0].shape[1]
    groups = [list(range(width))] if state_blocks is None else [list(b) for b in state_blocks]
    m = max(1, int(round(horizon_s / dt_s)))
    ins = None if inputs is None else [as_matrix(u, "inputs", (None, None)) for u in inputs]
    poles, sigmas, total = [], [], 0
    for bi, g in enumerate(groups):
        full = [s[:, g] for s in segs]
        cols = None if input_blocks is None else list(input_blocks[bi])
        levels = [_noise_level(s) for s in full]
        sub = [_window(s, snr, lag + m + 20) for s in full] if snr > 0 else full
        sub_in = None if ins is None else [(u if cols is None else u[:, cols])[: s.shape[0]]
                                           for u, s in zip(ins, sub, strict=True)]
        f, p, n = _fit(sub, lag, m, dt_s, sub_in)
        poles.append(p)
        sigmas.append(_bootstrap_sigma(f, p, sub, levels, lag, m, dt_s, reps, seed))
        total += n
    p_all = np.concatenate(poles)
    s_all = np.concatenate(sigmas)
    order = np.lexsort((p_all.imag, np.round(p_all.real, 9)))
    return Identification(p_all[order], s_all[order], total, dt_s, m)


@dataclass(frozen=True)
class PoleMatch:
    """A designed pole and the identified pole matched to it."""

    designed: complex
    identified: complex
    error: float
    sigma: float


def match_poles(designed: ArrayLike, ident: Identification) -> tuple[list[PoleMatch],
                                                                     NDArray[np.complex128]]:
    """Match each designed pole to the nearest identified pole not yet taken.

    Returns the matches (in the order of ``designed``) and the identified poles left over.
    """
    d = np.asarray(designed, dtype=complex).ravel()
    taken = np.zeros(ident.poles.size, dtype=bool)
    out = []
    for p in d:
        dist = np.where(taken, np.inf, np.abs(ident.poles - p))
        j = int(np.argmin(dist))
        taken[j] = True
        out.append(PoleMatch(complex(p), complex(ident.poles[j]), float(dist[j]),
                             float(ident.sigma[j])))
    return out, ident.poles[~taken]
