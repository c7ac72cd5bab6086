"""Initial-condition responses: linear (python-control) and nonlinear (equations (2)).

The paper's Fig. 5 starts from phi = 0.3, theta = -0.2, psi = 0.1 rad with zero rates;
Fig. 7 repeats roll and pitch for the uncertain family A(q).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from ._checks import as_matrix
from .airframe import Airframe, BConvention
from .model import UncertaintySet, f, input_matrix, nominal_a

__all__ = ["PAPER_X0", "Response", "linear_response", "nonlinear_response", "family_responses"]

#: Initial state of Fig. 5: phi = 0.3, theta = -0.2, psi = 0.1 rad, rates 0.
PAPER_X0 = np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])


@dataclass(frozen=True)
class Response:
    """A state trajectory: ``t_s`` (n,), ``x`` (n, 6) in rad and rad/s, ``u`` (n, 3) in N."""

    t_s: NDArray[np.float64]
    x: NDArray[np.float64]
    u: NDArray[np.float64]


def linear_response(k: ArrayLike, b: ArrayLike, t_s: ArrayLike, x0: ArrayLike = PAPER_X0,
                    a: ArrayLike | None = None) -> Response:
    """Response of ``x' = (A - B K) x`` from ``x0``, by python-control.

    Parameters
    ----------
    k : array_like, shape (3, 6)
        Gains, N per rad and N per rad/s.
    b : array_like, shape (3,)
        Input gains, 1/(kg m).
    t_s : array_like, shape (n,)
        Time points, s (increasing, from 0).
    x0 : array_like, shape (6,)
        Initial state, rad and rad/s.
    a : array_like, shape (6, 6), optional
        Open-loop A (default (7)); pass A(q) for an uncertain member.
    """
    km = as_matrix(k, "K", (3, 6))
    am = nominal_a() if a is None else as_matrix(a, "A", (6, 6))
    bm = input_matrix(b)
    t = as_matrix(t_s, "t_s", (None,))
    sys = control.ss(am - bm @ km, np.zeros((6, 1)), np.eye(6), np.zeros((6, 1)))
    resp = control.initial_response(sys, timepts=t, initial_state=as_matrix(x0, "x0", (6,)))
    x = np.asarray(resp.states).T
    return Response(t, x, -(km @ x.T).T)


def nonlinear_response(k: ArrayLike, airframe: Airframe, t_s: ArrayLike,
                       x0: ArrayLike = PAPER_X0, *, uncertainty: UncertaintySet | None = None,
                       q: ArrayLike | None = None,
                       convention: BConvention = "arm_over_inertia") -> Response:
    """Response of the nonlinear equations (2) under ``u = -K x``, by scipy ``solve_ivp``.

    With ``uncertainty`` and ``q`` the extra coupling ``(A(q) - A) x`` is added to (2).
    """
    km = as_matrix(k, "K", (3, 6))
    t = as_matrix(t_s, "t_s", (None,))
    extra = np.zeros((6, 6))
    if uncertainty is not None and q is not None:
        extra = uncertainty.a_of_q(as_matrix(q, "q", (2,))) - nominal_a()

    def rhs(_t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return f(x, -km @ x, airframe, convention) + extra @ x

    sol = solve_ivp(rhs, (float(t[0]), float(t[-1])), as_matrix(x0, "x0", (6,)), t_eval=t,
                    method="RK45", rtol=1e-9, atol=1e-12)
    if not sol.success:
        raise RuntimeError(f"nonlinear response integration failed: {sol.message}")
    x = sol.y.T
    return Response(t, x, -(km @ x.T).T)


def family_responses(k: ArrayLike, b: ArrayLike, t_s: ArrayLike, uncertainty: UncertaintySet,
                     q_samples: ArrayLike, x0: ArrayLike = PAPER_X0) -> list[Response]:
    """Linear responses of every member A(q) of the uncertain family (one per q sample)."""
    qs = as_matrix(q_samples, "q_samples", (None, 2))
    return [linear_response(k, b, t_s, x0, uncertainty.a_of_q(q)) for q in qs]
