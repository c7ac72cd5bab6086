"""Gains for the loop a stack runs: each axis moved until that loop retains its desired poles.

Pole retention (:mod:`mavquad.retention`) places the desired poles exactly on the design's
continuous equivalent (one lumped lag). The loop a stack runs (:mod:`mavquad.stackloop`:
its filters where they sit, its loop rate, its motor step) puts them elsewhere: on PX4 SIH
the stock 40 Hz gyro biquad moves the design's pitch -3 by 0.036 rad/s, and the stock 2 Hz
yaw-torque low-pass moves the yaw pair -2 +- 2i by 0.54 (docs/stacks.md). Per axis, the
angle and rate gains are two unknowns:

* an axis retaining a complex pair: two equations (its real and imaginary part), solved by
  Newton's method in the logarithms of the gains;
* an axis retaining one real pole: one equation, solved by the smallest relative change of
  the two gains (Gauss-Newton with the pseudo-inverse);
* an axis retaining nothing keeps its gains, unless the stack loop puts one of its poles
  right of the residue band: then its gains are those that put its slowest pole furthest
  left (:func:`fastest_axis`: the smallest spectral abscissa, Nelder-Mead in the logarithms
  of the gains).

Each solve starts from the equivalent's gains and follows the pole nearest the desired one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import InfeasibleDesign
from .stackloop import AxisLoop, loop_poles

__all__ = ["retune_axis", "nearest_pole", "fastest_axis", "RETUNE_TOL"]

#: The retained pole's distance from the desired one at which a retune stops, rad/s.
RETUNE_TOL = 1e-10
_MAX_STEPS = 40
_FD_STEP = 1e-7


def nearest_pole(poles: NDArray[np.complex128], want: complex) -> complex:
    """The pole of ``poles`` nearest ``want``."""
    return complex(poles[int(np.argmin(np.abs(poles - want)))])


def retune_axis(loop: AxisLoop, lag_s: float, b: float, k_angle: float, k_rate: float,
                retained: Sequence[complex]) -> tuple[float, float]:
    """``(k_angle, k_rate)`` (N/rad, N s/rad) with which ``loop`` retains ``retained``.

    Parameters
    ----------
    loop : AxisLoop
        The stack's loop on this axis.
    lag_s : float
        The actuator lag, s.
    b : float
        The axis' input gain l / I, 1/(kg m).
    k_angle, k_rate : float
        The starting gains (the continuous equivalent's), N/rad and N s/rad.
    retained : sequence of complex
        The axis' desired poles, rad/s: none, one real pole, or a conjugate pair.

    Returns
    -------
    (float, float)
        The gains; the starting ones when nothing is retained.

    Raises
    ------
    InfeasibleDesign
        Newton's method did not bring the pole within :data:`RETUNE_TOL` (the message
        names the pole and how near it came).
    """
    targets = sorted({complex(z.real, abs(z.imag)) for z in retained},
                     key=lambda z: (z.real, z.imag))
    if not targets:
        return k_angle, k_rate
    if len(targets) > 1:
        raise InfeasibleDesign(f"an axis of the stack loop retains one real pole or one pair, "
                               f"not {len(targets)}: {targets}")
    want = targets[0]

    def residual(lg: NDArray[np.float64]) -> NDArray[np.float64]:
        ka, kr = np.exp(lg)
        z = nearest_pole(loop_poles(loop, b * ka, b * kr, lag_s), want)
        return np.array([z.real - want.real, z.imag - want.imag] if want.imag
                        else [z.real - want.real])

    lg = np.log([k_angle, k_rate])
    err = residual(lg)
    for _ in range(_MAX_STEPS):
        if float(np.linalg.norm(err)) < RETUNE_TOL:
            ka, kr = np.exp(lg)
            return float(ka), float(kr)
        jac = np.column_stack([(residual(lg + h) - err) / _FD_STEP
                               for h in np.eye(2) * _FD_STEP])
        step = -np.linalg.pinv(jac) @ err
        # damped: a filter pole near the retained one can make the first steps overshoot
        scale = 1.0
        for _half in range(20):
            trial = residual(lg + scale * step)
            if np.linalg.norm(trial) < np.linalg.norm(err):
                break
            scale *= 0.5
        lg = lg + scale * step
        err = trial
    raise InfeasibleDesign(
        f"the stack loop ({loop.rate_hz:g} Hz) cannot be made to retain {want:.4g} from "
        f"the equivalent's gains: the nearest pole stayed {float(np.linalg.norm(err)):.3g} "
        "rad/s away")


def fastest_axis(loop: AxisLoop, lag_s: float, b: float, k_angle: float, k_rate: float
                 ) -> tuple[float, float, float]:
    """The gains (N/rad, N s/rad), started from ``(k_angle, k_rate)``, that put the axis'
    slowest stack-loop pole furthest left, and that pole's real part (rad/s).

    A local search (Nelder-Mead in the logarithms of the gains, from the given gains and
    from a grid of 49 points within x/ 30 of them, the best kept): the spectral abscissa is
    not smooth where two poles meet, so a gradient method stalls there.
    """
    from scipy.optimize import minimize

    def abscissa(lg: NDArray[np.float64]) -> float:
        ka, kr = np.exp(lg)
        return float(loop_poles(loop, b * ka, b * kr, lag_s).real.max())

    start = np.log([k_angle, k_rate])
    grid = [start + np.array([u, v]) for u in np.linspace(-3.4, 3.4, 7)
            for v in np.linspace(-3.4, 3.4, 7)]
    best = min([start, *grid], key=abscissa)
    res = minimize(abscissa, best, method="Nelder-Mead",
                   options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 4000})
    lg = res.x if res.fun <= abscissa(best) else best
    ka, kr = np.exp(lg)
    return float(ka), float(kr), abscissa(lg)
