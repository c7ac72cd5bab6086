"""Rotational dynamics of the paper: equations (1)-(2), linearisation (6)-(8), A(q) (24).

State order is the paper's: ``x = [phi, phi_dot, theta, theta_dot, psi, psi_dot]`` in
rad and rad/s (roll, pitch, yaw Euler angles and their rates). Input ``u`` is the
differential thrust per axis in newtons under the default ``b = l / I`` convention.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_matrix
from .airframe import Airframe, BConvention
from .errors import DesignInputError

if TYPE_CHECKING:
    import sympy as sp

__all__ = [
    "STATE_NAMES",
    "UNCERTAINTY_POSITIONS",
    "UncertaintyModel",
    "UncertaintySet",
    "f",
    "symbolic_f",
    "linearise",
    "nominal_a",
    "input_matrix",
    "physical_gyro_q",
]

#: State names with units, in the paper's order.
STATE_NAMES = ("phi_rad", "phi_dot_rad_s", "theta_rad", "theta_dot_rad_s", "psi_rad",
               "psi_dot_rad_s")

UncertaintyModel = Literal["paper", "gyro"]

#: Where q1 and q2 enter A(q), as 0-based (row, column).
#: ``paper``: equation (24) exactly as printed (q1 at row 2 column 5, q2 at row 4 column 2).
#: ``gyro``: what linearising (2) with the Omega_r terms kept gives (phi'' through theta_dot,
#: theta'' through phi_dot).
UNCERTAINTY_POSITIONS: dict[str, tuple[tuple[int, int], tuple[int, int]]] = {
    "paper": ((1, 4), (3, 1)),
    "gyro": ((1, 3), (3, 1)),
}

#: Bounds (25) of the paper on q1 and q2.
PAPER_Q_BOUNDS = ((-0.6, 0.6), (-0.6, 0.6))


def f(x: ArrayLike, u: ArrayLike, airframe: Airframe,
      convention: BConvention = "arm_over_inertia") -> NDArray[np.float64]:
    """Right-hand side of the nonlinear equations (2), ``x_dot = f(x, u)``.

    Parameters
    ----------
    x : array_like, shape (6,)
        State in the paper's order, rad and rad/s.
    u : array_like, shape (3,)
        Inputs per axis, N (differential thrust) under ``b = l / I``.
    airframe : Airframe
        Constants of Table I.
    convention : str
        The b convention, see :meth:`Airframe.b`.

    Returns
    -------
    numpy.ndarray, shape (6,)
        State derivative, rad/s and rad/s^2.

    Examples
    --------
    >>> import numpy as np
    >>> f(np.zeros(6), np.zeros(3), Airframe.paper()).tolist()
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    """
    xv = as_matrix(x, "x", (6,))
    uv = as_matrix(u, "u", (3,))
    a = airframe.a_constants()
    b = airframe.b(convention)
    om = airframe.omega_r_rad_s
    x2, x4, x6 = xv[1], xv[3], xv[5]
    return np.array([
        x2,
        a["a1"] * x4 * x6 + a["a2"] * om * x4 + b[0] * uv[0],
        x4,
        a["a3"] * x2 * x6 + a["a4"] * om * x2 + b[1] * uv[1],
        x6,
        a["a5"] * x4 * x2 + b[2] * uv[2],
    ])


@lru_cache(maxsize=1)
def symbolic_f() -> tuple[sp.Matrix, tuple[sp.Symbol, ...], tuple[sp.Symbol, ...],
                          dict[str, sp.Symbol]]:
    """Equations (2) in sympy: ``(f, x_symbols, u_symbols, parameter_symbols)``."""
    import sympy as sp

    xs = sp.symbols("x1:7", real=True)
    us = sp.symbols("u1:4", real=True)
    names = ("a1", "a2", "a3", "a4", "a5", "b1", "b2", "b3", "Omega_r")
    ps = {n: sp.Symbol(n, real=True) for n in names}
    x1, x2, x3, x4, x5, x6 = xs
    om = ps["Omega_r"]
    fx = sp.Matrix([
        x2,
        ps["a1"] * x4 * x6 + ps["a2"] * om * x4 + ps["b1"] * us[0],
        x4,
        ps["a3"] * x2 * x6 + ps["a4"] * om * x2 + ps["b2"] * us[1],
        x6,
        ps["a5"] * x4 * x2 + ps["b3"] * us[2],
    ])
    return fx, xs, us, ps


def linearise(airframe: Airframe, *, keep_gyro: bool = False,
              convention: BConvention = "arm_over_inertia"
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Jacobians of (2) at hover (x = 0, u = 0), by sympy.

    Parameters
    ----------
    airframe : Airframe
        Constants of Table I.
    keep_gyro : bool
        False (the paper's (7)) neglects the Omega_r terms; True keeps them, which puts
        ``a2 Omega_r`` at A[1, 3] and ``a4 Omega_r`` at A[3, 1].
    convention : str
        The b convention, see :meth:`Airframe.b`.

    Returns
    -------
    (A, B) : tuple of numpy.ndarray
        Shapes (6, 6) in 1/s and (6, 3) in 1/(kg m).
    """
    import sympy as sp

    fx, xs, us, ps = symbolic_f()
    a = airframe.a_constants()
    b = airframe.b(convention)
    subs = {ps[k]: v for k, v in a.items()}
    subs.update({ps["b1"]: b[0], ps["b2"]: b[1], ps["b3"]: b[2]})
    subs[ps["Omega_r"]] = airframe.omega_r_rad_s if keep_gyro else 0.0
    at_hover = {s: 0 for s in (*xs, *us)}
    jac_a = fx.jacobian(sp.Matrix(xs)).subs(at_hover).subs(subs)
    jac_b = fx.jacobian(sp.Matrix(us)).subs(at_hover).subs(subs)
    return (np.array(jac_a.tolist(), dtype=float), np.array(jac_b.tolist(), dtype=float))


def nominal_a() -> NDArray[np.float64]:
    """Matrix A of equation (7): three double integrators, 1/s."""
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    return a


def input_matrix(b: ArrayLike) -> NDArray[np.float64]:
    """Matrix B of equation (8) from ``b = (b1, b2, b3)``, 1/(kg m)."""
    bv = as_matrix(b, "b", (3,))
    bm = np.zeros((6, 3))
    bm[1, 0], bm[3, 1], bm[5, 2] = bv
    return bm


def physical_gyro_q(airframe: Airframe) -> tuple[float, float]:
    """The gyroscopic couplings (q1, q2) = (a2 Omega_r, a4 Omega_r) of the airframe, 1/s."""
    a = airframe.a_constants()
    return (a["a2"] * airframe.omega_r_rad_s, a["a4"] * airframe.omega_r_rad_s)


@dataclass(frozen=True)
class UncertaintySet:
    """A box of gyroscopic uncertainties ``q`` entering A(q).

    Parameters
    ----------
    model : {"paper", "gyro"}
        Where q enters A, see :data:`UNCERTAINTY_POSITIONS`.
    q_bounds : tuple of (lo, hi)
        Bounds on q1 and q2, 1/s. Default (25): [-0.6, 0.6] each.
    """

    model: UncertaintyModel = "paper"
    q_bounds: tuple[tuple[float, float], tuple[float, float]] = PAPER_Q_BOUNDS

    def __post_init__(self) -> None:
        if self.model not in UNCERTAINTY_POSITIONS:
            raise DesignInputError(
                f"unknown uncertainty model {self.model!r}; use one of "
                f"{', '.join(sorted(UNCERTAINTY_POSITIONS))}")
        if len(self.q_bounds) != 2:
            raise DesignInputError("q_bounds must hold two (lo, hi) pairs")
        for i, (lo, hi) in enumerate(self.q_bounds, start=1):
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
                raise DesignInputError(
                    f"q{i} bounds must be finite with lo <= hi, got ({lo}, {hi})")

    @property
    def positions(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """0-based (row, column) of q1 and q2 in A(q)."""
        return UNCERTAINTY_POSITIONS[self.model]

    def a_of_q(self, q: ArrayLike, a0: ArrayLike | None = None) -> NDArray[np.float64]:
        """A(q) for one q (shape (2,)) or a batch (shape (n, 2)), 1/s."""
        base = nominal_a() if a0 is None else as_matrix(a0, "A", (6, 6))
        qa = np.asarray(q, dtype=float)
        single = qa.ndim == 1
        qb = as_matrix(np.atleast_2d(qa), "q", (None, 2))
        out = np.broadcast_to(base, (qb.shape[0], 6, 6)).copy()
        for j, (r, c) in enumerate(self.positions):
            out[:, r, c] += qb[:, j]
        return out[0] if single else out

    def vertices(self) -> NDArray[np.float64]:
        """The four corners of the q box, shape (4, 2)."""
        (l1, h1), (l2, h2) = self.q_bounds
        return np.array([[l1, l2], [l1, h2], [h1, l2], [h1, h2]], dtype=float)

    def grid(self, step: float = 0.01) -> NDArray[np.float64]:
        """A regular grid over the q box with the given step (ends included), shape (n, 2)."""
        if not step > 0:
            raise DesignInputError(f"q grid step must be positive, got {step}")
        axes = []
        for lo, hi in self.q_bounds:
            n = int(round((hi - lo) / step)) + 1
            axes.append(np.linspace(lo, hi, max(n, 1)))
        g1, g2 = np.meshgrid(*axes, indexing="ij")
        return np.column_stack([g1.ravel(), g2.ravel()])

    def to_dict(self) -> dict[str, object]:
        """Mapping for design documents."""
        return {"model": self.model, "q_bounds": [list(b) for b in self.q_bounds],
                "positions": [list(p) for p in self.positions]}
