"""Closed-loop poles of the flown plant identified from one flight (structured fit).

Each axis is fitted by :func:`mavquad.axisfit.fit_axis` (lag, loop gain or input gain,
gyroscopic coupling, constant disturbance, initial state); the closed-loop poles are then the
exact poles of the sampled loop (:func:`mavquad.plant.closed_loop_poles`) at the fitted
parameters, and their covariance follows from the parameters' by the delta method (a
numerical Jacobian of each pole, matched by nearness). Each pole's ``sigma`` is the RMS
modulus of its complex error, ``sqrt(var(Re) + var(Im))``, rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .axisfit import AxisFit, FitMode, fit_axis
from .errors import DesignInputError
from .plant import FlownPlant, closed_loop_poles

__all__ = ["FlownIdentification", "identify_flown", "regress_gains", "euler_excess"]


@dataclass(frozen=True)
class FlownIdentification:
    """Identified closed-loop poles of the flown plant.

    Attributes
    ----------
    poles : numpy.ndarray of complex, shape (9,)
        Continuous-time poles (rad/s), sorted by real part then imaginary part.
    sigma : numpy.ndarray, shape (9,)
        Standard error of each pole, RMS modulus of the complex error, rad/s.
    cov : numpy.ndarray, shape (9, 2, 2)
        Covariance of (Re, Im) of each pole, (rad/s)^2.
    fits : tuple of AxisFit
        Roll, pitch, yaw.
    mode : str
        ``known_input`` or ``state_feedback``.
    dt_s : float
        Sample period, s.
    samples : int
        Samples per axis.
    """

    poles: NDArray[np.complex128]
    sigma: NDArray[np.float64]
    cov: NDArray[np.float64]
    fits: tuple[AxisFit, ...]
    mode: str
    dt_s: float
    samples: int
    k_applied: NDArray[np.float64] | None = field(default=None)


def euler_excess(states: ArrayLike) -> NDArray[np.float64]:
    """Euler angle rates minus body rates of ``[phi, p, theta, q, psi, r]`` samples, rad/s.

    Parameters
    ----------
    states : array_like, shape (n, 6)
        Angles (rad) and body rates (rad/s).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
    """
    x = np.asarray(states, dtype=float)
    phi, p, th, q, r = x[:, 0], x[:, 1], x[:, 2], x[:, 3], x[:, 5]
    cp = np.cos(th)
    cp = np.where(np.abs(cp) < 1e-6, np.copysign(1e-6, cp), cp)
    tp = np.sin(th) / cp
    sr, cr = np.sin(phi), np.cos(phi)
    return np.column_stack([p + sr * tp * q + cr * tp * r - p, cr * q - sr * r - q,
                            (sr * q + cr * r) / cp - r])


def regress_gains(states: ArrayLike, command: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """The gains ``K`` (3x6) with ``command = -K states`` by least squares, and the largest
    residual relative to the command's RMS (0 when the controller was exactly linear).

    Parameters
    ----------
    states : array_like, shape (n, 6)
        The states the controller fed back (rad, rad/s).
    command : array_like, shape (n, 3)
        What it commanded, without any known excitation, N.
    """
    x = np.asarray(states, dtype=float)
    u = np.asarray(command, dtype=float)
    sol, *_ = np.linalg.lstsq(x, -u, rcond=None)
    k = np.asarray(sol.T)
    res = u + x @ k.T
    rms = np.sqrt(np.mean(u ** 2, axis=0))
    rel = np.max(np.abs(res), axis=0) / np.where(rms > 0, rms, 1.0)
    return k, float(np.max(rel))


def _assemble(fits: list[AxisFit], mode: str, k_applied: NDArray[np.float64] | None,
              theta: NDArray[np.float64], dt_s: float) -> NDArray[np.complex128]:
    """Poles at parameter vector ``theta`` = per axis (tau, g_angle, g_rate | beta), then q."""
    taus = np.empty(3)
    kk = np.zeros((3, 6))
    b = np.ones(3)
    j = 0
    for i in range(3):
        taus[i] = theta[j]
        if mode == "state_feedback":
            kk[i, 2 * i], kk[i, 2 * i + 1] = theta[j + 1], theta[j + 2]
            j += 3
        else:
            assert k_applied is not None
            kk[i] = k_applied[i]
            b[i] = theta[j + 1]
            j += 2
    q = theta[j:j + 2]
    plant = FlownPlant(float(np.mean(taus)), 1.0 / dt_s, 0)
    return closed_loop_poles(kk, b, plant, lag_s=taus[None, :], q=q)[0]


def _param_index(fit: AxisFit, mode: str) -> list[int]:
    names = ["tau_s", "g_angle", "g_rate"] if mode == "state_feedback" else ["tau_s", "beta"]
    return [fit.names.index(n) for n in names]


def identify_flown(states: ArrayLike, dt_s: float, *, mode: FitMode,
                   command: ArrayLike | None = None, k_applied: ArrayLike | None = None,
                   gains0: ArrayLike | None = None, inertia_kg_m2: ArrayLike | None = None,
                   tau0_s: float = 0.02, segment_starts: ArrayLike | None = None
                   ) -> FlownIdentification:
    """Identify the nine closed-loop poles of the flown plant from one segment.

    Parameters
    ----------
    states : array_like, shape (n, 6)
        ``[phi, p, theta, q, psi, r]`` (rad, rad/s) sampled every ``dt_s``.
    dt_s : float
        Sample period = control period, s.
    mode : {"state_feedback", "known_input"}
        See :mod:`mavquad.axisfit`.
    command : array_like, shape (n, 3), optional
        The command applied from each sample on, N (``known_input``).
    k_applied : array_like, shape (3, 6), optional
        The controller's gains (``known_input``), N per rad and N per rad/s.
    gains0 : array_like, shape (3, 2), optional
        Starting loop gains per axis (``b k_angle``, ``b k_rate``) (``state_feedback``).
    inertia_kg_m2 : array_like, shape (3,), optional
        Principal inertias; when given, the rigid body's rate products enter as known
        accelerations.
    tau0_s : float
        Starting actuator lag, s.
    segment_starts : array_like of int, optional
        Where each further segment (after a reset) starts in the concatenated samples.

    Returns
    -------
    FlownIdentification
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 2 or x.shape[1] != 6:
        raise DesignInputError(f"states must have shape (n, 6), got {x.shape}")
    kin = euler_excess(x)
    accel = None
    if inertia_kg_m2 is not None:
        ixx, iyy, izz = (float(v) for v in np.asarray(inertia_kg_m2, dtype=float))
        p, q, r = x[:, 1], x[:, 3], x[:, 5]
        accel = np.column_stack([-(izz - iyy) * q * r / ixx, -(ixx - izz) * p * r / iyy,
                                 -(iyy - ixx) * p * q / izz])
    u = None if command is None else np.asarray(command, dtype=float)
    kap = None if k_applied is None else np.asarray(k_applied, dtype=float)
    if mode == "known_input" and (u is None or kap is None):
        raise DesignInputError("known_input needs the command and the applied gains")
    g0 = None if gains0 is None else np.asarray(gains0, dtype=float)
    if mode == "state_feedback" and (g0 is None or g0.shape != (3, 2)):
        raise DesignInputError("state_feedback needs starting gains of shape (3, 2)")
    other = [x[:, 3], x[:, 1], None]
    fits = []
    for i in range(3):
        fits.append(fit_axis(
            x[:, 2 * i], x[:, 2 * i + 1], dt_s, mode=mode,
            command=None if u is None else u[:, i], other_rate_rad_s=other[i],
            kin_rate_rad_s=kin[:, i], accel_rad_s2=None if accel is None else accel[:, i],
            tau0_s=tau0_s, segment_starts=segment_starts,
            gains0=None if g0 is None else (float(g0[i, 0]), float(g0[i, 1]))))
    # parameter vector and its (block-diagonal) covariance
    idx = [_param_index(f, mode) for f in fits]
    qi = [fits[0].names.index("q"), fits[1].names.index("q")]
    theta = np.concatenate([f.values[ix] for f, ix in zip(fits, idx, strict=True)]
                           + [np.array([fits[0].values[qi[0]], fits[1].values[qi[1]]])])
    blocks = [f.cov[np.ix_(ix, ix)] for f, ix in zip(fits, idx, strict=True)]
    blocks += [np.array([[fits[0].cov[qi[0], qi[0]]]]), np.array([[fits[1].cov[qi[1], qi[1]]]])]
    cov = np.zeros((theta.size, theta.size))
    j = 0
    for bl in blocks:
        cov[j:j + bl.shape[0], j:j + bl.shape[0]] = bl
        j += bl.shape[0]
    p0 = _assemble(fits, mode, kap, theta, dt_s)
    jac = np.zeros((p0.size, 2, theta.size))
    for k in range(theta.size):
        h = 1e-6 * max(abs(theta[k]), 1e-3)
        t1, t2 = theta.copy(), theta.copy()
        t1[k] += h
        t2[k] -= h
        pu = _match(p0, _assemble(fits, mode, kap, t1, dt_s))
        pd = _match(p0, _assemble(fits, mode, kap, t2, dt_s))
        dp = (pu - pd) / (2 * h)
        jac[:, 0, k] = dp.real
        jac[:, 1, k] = dp.imag
    pc = np.einsum("pik,kl,pjl->pij", jac, cov, jac)
    sigma = np.sqrt(np.maximum(pc[:, 0, 0] + pc[:, 1, 1], 0.0))
    return FlownIdentification(p0, sigma, pc, tuple(fits), mode, dt_s, x.shape[0], kap)


def _match(ref: NDArray[np.complex128], new: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``new`` reordered to follow ``ref`` (greedy nearest, each taken once)."""
    out = np.empty_like(ref)
    free = np.ones(new.size, dtype=bool)
    for i, p in enumerate(ref):
        d = np.where(free, np.abs(new - p), np.inf)
        j = int(np.argmin(d))
        free[j] = False
        out[i] = new[j]
    return out
