"""Closed-loop characteristic polynomial ``det(sI - A + B K)`` for structured K, (11)-(14).

A :class:`GainStructure` says which entries of the 3x6 gain matrix are free symbols and
which are structural zeros; fixed gains are free symbols given a value. The polynomial
is built once in sympy and compiled to numpy functions that evaluate its coefficients
for many gain (and uncertainty) samples at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_matrix
from .errors import DesignInputError, StructureError
from .model import UNCERTAINTY_POSITIONS, nominal_a

__all__ = ["GainStructure", "ClosedLoopPolynomial", "closed_loop_polynomial"]  # and S (lazy)

#: The Laplace variable.
if TYPE_CHECKING:
    import sympy as sp


@lru_cache(maxsize=1)
def _s() -> Any:
    """The Laplace variable ``s`` (sympy is imported on first use: it costs 0.2 s, and
    reading a design or flying one needs no symbolic algebra)."""
    import sympy as sp

    return sp.Symbol("s")


def __getattr__(name: str) -> Any:
    if name == "S":
        return _s()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class GainStructure:
    """Which entries of the 3x6 gain matrix K are free gains and which are zero.

    Parameters
    ----------
    layout : tuple of tuple of (str or None)
        3 rows of 6 entries; a string names a gain, ``None`` is a structural zero.

    Examples
    --------
    >>> GainStructure.paper().names
    ('k1', 'k2', 'k3', 'k4', 'k5', 'k6')
    """

    layout: tuple[tuple[str | None, ...], ...]
    names: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        if len(self.layout) != 3 or any(len(r) != 6 for r in self.layout):
            raise StructureError("gain layout must be 3 rows of 6 entries")
        seen: list[str] = []
        for row in self.layout:
            for name in row:
                if name is None:
                    continue
                if not isinstance(name, str) or not name.isidentifier():
                    raise StructureError(f"gain name {name!r} is not an identifier")
                if name in seen:
                    raise StructureError(f"gain {name!r} appears twice in the layout")
                seen.append(name)
        object.__setattr__(self, "names", tuple(seen))

    @classmethod
    def paper(cls) -> GainStructure:
        """The decoupled structure (9): roll (k1, k2), pitch (k3, k4), yaw (k5, k6)."""
        return cls((("k1", "k2", None, None, None, None),
                    (None, None, "k3", "k4", None, None),
                    (None, None, None, None, "k5", "k6")))

    def position(self, name: str) -> tuple[int, int]:
        """0-based (row, column) of a gain."""
        for r, row in enumerate(self.layout):
            for c, n in enumerate(row):
                if n == name:
                    return r, c
        raise DesignInputError(f"unknown gain {name!r}; gains are {', '.join(self.names)}")

    def matrix(self, gains: ArrayLike) -> NDArray[np.float64]:
        """K from gain values in :attr:`names` order; shape (n,) -> (3, 6), (m, n) -> (m, 3, 6)."""
        g = np.asarray(gains, dtype=float)
        single = g.ndim == 1
        gb = as_matrix(np.atleast_2d(g), "gains", (None, len(self.names)))
        k = np.zeros((gb.shape[0], 3, 6))
        for j, name in enumerate(self.names):
            r, c = self.position(name)
            k[:, r, c] = gb[:, j]
        return k[0] if single else k

    def gains_of(self, k: ArrayLike) -> NDArray[np.float64]:
        """Gain values in :attr:`names` order from a 3x6 K (entries off the layout must be 0)."""
        km = as_matrix(k, "K", (3, 6))
        out = np.array([km[self.position(n)] for n in self.names])
        if not np.allclose(self.matrix(out), km, rtol=0, atol=0):
            raise StructureError("K has non-zero entries outside the gain layout")
        return out


@dataclass(frozen=True)
class ClosedLoopPolynomial:
    """``det(sI - A(q) + B K)`` with symbolic gains (and optionally b and q).

    Attributes
    ----------
    coefficients : tuple of sympy.Expr
        Coefficients from ``s^n`` down to ``s^0`` (the first is 1).
    gains : tuple of sympy.Symbol
        Free gain symbols in structure order (fixed gains are substituted).
    q : tuple of sympy.Symbol
        Uncertainty symbols (empty without an uncertainty model).
    """

    coefficients: tuple[sp.Expr, ...]
    gains: tuple[sp.Symbol, ...]
    q: tuple[sp.Symbol, ...]
    _numeric: object = field(repr=False, compare=False, default=None)

    @property
    def degree(self) -> int:
        """Polynomial degree (6 for the quadrotor)."""
        return len(self.coefficients) - 1

    def expr(self) -> sp.Expr:
        """The polynomial as one sympy expression in :data:`S`."""
        import sympy as sp

        n = self.degree
        S = _s()  # noqa: N806 - the Laplace variable
        return sp.Add(*[c * S ** (n - i) for i, c in enumerate(self.coefficients)])

    def is_multiaffine(self) -> bool:
        """True when every coefficient has degree <= 1 in each gain and each q."""
        import sympy as sp

        variables = (*self.gains, *self.q)
        for c in self.coefficients:
            poly = sp.Poly(sp.expand(c), *variables) if variables else None
            if poly is None:
                continue
            for monom in poly.monoms():
                if any(e > 1 for e in monom):
                    return False
        return True

    def evaluate(self, gains: ArrayLike, q: ArrayLike | None = None) -> NDArray[np.float64]:
        """Coefficients for many samples at once.

        Parameters
        ----------
        gains : array_like, shape (m, n_gains) or (n_gains,)
            Free gain values in :attr:`gains` order.
        q : array_like, shape (m, 2) or (2,), optional
            Uncertainty values; required when the polynomial has q symbols.

        Returns
        -------
        numpy.ndarray, shape (m, degree + 1)
            Coefficients from ``s^n`` down to ``s^0``.
        """
        g = np.atleast_2d(np.asarray(gains, dtype=float))
        g = as_matrix(g, "gains", (None, len(self.gains)))
        m = g.shape[0]
        args = [g[:, j] for j in range(g.shape[1])]
        if self.q:
            if q is None:
                raise DesignInputError("this polynomial depends on q; pass q samples")
            qa = as_matrix(np.atleast_2d(np.asarray(q, dtype=float)), "q", (None, 2))
            if qa.shape[0] == 1 and m > 1:
                qa = np.broadcast_to(qa, (m, 2))
            if m == 1 and qa.shape[0] > 1:
                m = qa.shape[0]
                args = [np.broadcast_to(a, (m,)) for a in args]
            args += [qa[:, 0], qa[:, 1]]
        fn = self._numeric
        assert callable(fn)
        out = np.empty((m, self.degree + 1))
        for i, col in enumerate(fn(*args)):
            out[:, i] = col
        return out


@lru_cache(maxsize=32)
def _build(layout: tuple[tuple[str | None, ...], ...], b_key: tuple[float, ...] | None,
           model: str | None, fixed_key: tuple[tuple[str, float], ...]
           ) -> ClosedLoopPolynomial:
    import sympy as sp

    S = _s()  # noqa: N806 - the Laplace variable
    structure = GainStructure(layout)
    gsyms = {n: sp.Symbol(n, real=True) for n in structure.names}
    fixed = dict(fixed_key)
    if b_key is None:
        b = sp.symbols("b1:4", real=True)
    else:
        b = tuple(sp.Float(v) if not float(v).is_integer() else sp.Integer(int(v)) for v in b_key)
    bmat = sp.zeros(6, 3)
    bmat[1, 0], bmat[3, 1], bmat[5, 2] = b
    kmat = sp.zeros(3, 6)
    for r, row in enumerate(layout):
        for c, name in enumerate(row):
            if name is not None:
                kmat[r, c] = sp.Float(fixed[name]) if name in fixed else gsyms[name]
    amat = sp.Matrix(nominal_a().astype(int))
    qsyms: tuple[sp.Symbol, ...] = ()
    if model is not None:
        qsyms = sp.symbols("q1:3", real=True)
        for qs, (r, c) in zip(qsyms, UNCERTAINTY_POSITIONS[model], strict=True):
            amat[r, c] += qs
    mat = S * sp.eye(6) - amat + bmat * kmat
    poly = sp.Poly(sp.expand(mat.det(method="berkowitz")), S)
    coeffs = tuple(sp.expand(c) for c in poly.all_coeffs())
    free = tuple(gsyms[n] for n in structure.names if n not in fixed)
    fn = sp.lambdify((*free, *qsyms), list(coeffs), modules="numpy", cse=True)

    def numeric(*args: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        shape = args[0].shape if args else (1,)
        return [np.broadcast_to(np.asarray(v, dtype=float), shape) for v in fn(*args)]

    return ClosedLoopPolynomial(coeffs, free, qsyms, numeric)


def closed_loop_polynomial(
    structure: GainStructure | None = None,
    b: Sequence[float] | NDArray[np.float64] | None = None,
    *,
    uncertainty: str | None = None,
    fixed: Mapping[str, float] | None = None,
) -> ClosedLoopPolynomial:
    """Build ``det(sI - A(q) + B K)`` for a structured K.

    Parameters
    ----------
    structure : GainStructure, optional
        Which entries of K are gains; default the paper's (9).
    b : sequence of 3 floats, optional
        Input gains (b1, b2, b3) in 1/(kg m); ``None`` keeps them symbolic as in (12).
    uncertainty : {"paper", "gyro"}, optional
        Add the symbols q1, q2 of A(q) at the positions of that model.
    fixed : mapping, optional
        Gains held at a value (substituted, no longer free).

    Returns
    -------
    ClosedLoopPolynomial

    Examples
    --------
    >>> p = closed_loop_polynomial()
    >>> str(p.coefficients[1])
    'b1*k2 + b2*k4 + b3*k6'
    """
    st = structure or GainStructure.paper()
    fx = dict(fixed or {})
    for name in fx:
        if name not in st.names:
            raise DesignInputError(f"unknown gain {name!r} in fixed gains; gains are "
                                   f"{', '.join(st.names)}")
    if uncertainty is not None and uncertainty not in UNCERTAINTY_POSITIONS:
        raise DesignInputError(f"unknown uncertainty model {uncertainty!r}")
    b_key = None if b is None else tuple(float(v) for v in as_matrix(b, "b", (3,)))
    fixed_key = tuple(sorted((k, float(v)) for k, v in fx.items()))
    return _build(st.layout, b_key, uncertainty, fixed_key)
