"""The certificate on the loop the stack runs: :mod:`mavquad.stackloop`'s three axes, coupled.

The three axes' recursions ``x[k+1] = F x[k]`` (:func:`mavquad.stackloop.loop_matrix`, gains
``g = b k``) stand block diagonal; the gyroscopic couplings ``q`` of
:data:`mavquad.model.UNCERTAINTY_POSITIONS` enter the rate update of the Euler-stepped body,
``omega_next = omega + T (a_next + q x_other)`` (``x_other`` the other axis' rate, or angle,
at step ``k``): ``T q`` at one entry of this axis' rate row. The poles are ``s = log(z) / T``.

**Why the coefficients are multiaffine.** Parameters per axis ``i``: ``kappa_i = T / tau_i``,
``b_i``, ``k_angle_i``, ``k_rate_i``; plus ``q1``, ``q2``. Split ``F`` into the body (plant
states ``theta, omega, a``) and the controller (gyro biquad, delay line, target / error
filters, integral, output filter). The controller maps ``(theta, omega)`` to the command
``c_i = b_i (k_angle_i C_theta(z) theta + k_rate_i C_omega(z) omega)`` with ``C_theta``,
``C_omega`` fixed by the loop's constants (the rate target ``-(k_angle / k_rate) theta`` times
the rate P ``b k_rate`` is ``-b k_angle theta``; the integral's I/P is fixed). Its state
matrix is block triangular with fixed diagonal blocks (the ratio ``k_angle / k_rate`` only
feeds the delay line into the target filter), so ``D_i(z) = det(zI - A_c,i)`` is fixed and
``D_i C`` are fixed polynomials. The Schur complement on the controller block gives
``det(zI - F) = prod_i D_i(z) det M(z)``, ``M = zI - A_p - B_p G_c(z) C_p``. In ``M``:

* subtracting ``T`` times row ``a_i`` from row ``omega_i`` (Euler: ``omega_next = omega +
  T a_next + T q x_other``) leaves in the rate row only ``z``, ``T`` and ``q``; the angle
  row ``theta_next = theta + T omega`` holds no parameter;
* row ``a_i`` times ``D_i`` is ``(z - 1 + kappa_i) D_i e_a - kappa_i b_i (k_angle_i
  D_i C_theta e_theta + k_rate_i D_i C_omega e_omega)``: each entry multiaffine in
  ``(kappa_i, b_i, k_angle_i, k_rate_i)``, which appear in no other row;
* ``q_j`` stands alone in one rate row.

A determinant is affine in each row, so every coefficient of ``det(zI - F)`` is multiaffine
in all parameters (:func:`certify_stack_box` checks second differences at its nominal member
too; ``tests/test_stackcert.py`` at random points). With a zero-order hold the body rows hold
``gamma_r c_i`` with ``gamma`` an exponential in ``T / tau``: multiaffine in ``(b, k_angle,
k_rate)`` for a fixed lag only, so a "zoh" axis is certified only with a point lag box; and the
hold of a coupled body is the exponential of the coupled plant, not one entry of ``F``, so q
into a "zoh" axis is refused (``StructureError``).

**The certificate** (:func:`certify_stack_box`) is
:func:`mavquad.certify.certify_sampled_coefficients` per factor: the roll-pitch factor (coupled
by q) over 2^10 vertices and the yaw factor over 2^4; the root counts on the nominal member's
whole loop. The coefficients are those of
``det(wI - (F - I) / T)``, ``w = (z - 1) / T``: the z-polynomial scaled and shifted, the same
zeros, without the digits the z coefficients cancel near ``z = 1``.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import as_matrix
from .certify import (
    SAMPLED_CONDITION,
    CertificateResult,
    _check_strip,
    _root_counts_ok,
    certify_sampled_coefficients,
)
from .errors import DesignInputError, StructureError
from .model import UNCERTAINTY_POSITIONS
from .spread import box_vertices
from .stackloop import AxisLoop, loop_matrix

__all__ = ["StackMember", "stack_loop_matrix", "stack_poles", "certify_stack_box"]

_LOG = logging.getLogger(__name__)
AXES = ("roll", "pitch", "yaw")
#: Eigenvalues of F below this modulus are dead-beat states (z = 0); their pole is -inf. The
#: same floor as :func:`mavquad.stackloop.loop_poles`, which leaves them out.
Z_FLOOR = 1e-9
#: Relative tolerance of the multiaffinity checks (second differences of eigenvalue-computed
#: coefficients; rounding is ~1e-13 of the coefficient).
_AFFINE_RTOL = 1e-7
#: Relative agreement demanded of the interpolated loop matrices with loop_matrix.
_INTERP_RTOL = 1e-9


@dataclass(frozen=True)
class StackMember:
    """One vehicle and gain set of the stack loop, the certificate's nominal member.

    Parameters
    ----------
    k_angle : tuple of 3 float
        Angle gains per axis (roll, pitch, yaw), N/rad.
    k_rate : tuple of 3 float
        Rate gains per axis, N s/rad (> 0).
    b : tuple of 3 float
        ``l / I`` per axis, 1/(kg m) (> 0).
    lag_s : tuple of 3 float
        Actuator lag per axis, s (> 0).
    q : tuple of 2 float
        Gyroscopic couplings (q1, q2), 1/s.
    """

    k_angle: tuple[float, float, float]
    k_rate: tuple[float, float, float]
    b: tuple[float, float, float]
    lag_s: tuple[float, float, float]
    q: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for name, size in (("k_angle", 3), ("k_rate", 3), ("b", 3), ("lag_s", 3), ("q", 2)):
            v = as_matrix(getattr(self, name), name, (size,))
            object.__setattr__(self, name, tuple(float(x) for x in v))
        for name in ("k_rate", "b", "lag_s"):
            if min(getattr(self, name)) <= 0:
                raise DesignInputError(f"{name} must be positive, got {getattr(self, name)}")


def _check_loops(loops: Sequence[AxisLoop]) -> tuple[AxisLoop, AxisLoop, AxisLoop]:
    if len(loops) != 3 or not all(isinstance(x, AxisLoop) for x in loops):
        raise DesignInputError("loops must be three AxisLoop (roll, pitch, yaw)")
    rates = {x.rate_hz for x in loops}
    if len(rates) != 1:
        raise DesignInputError(f"the three axes must run at one loop rate (one recursion), "
                               f"got {sorted(rates)} Hz")
    return loops[0], loops[1], loops[2]


def _q_entries(model: str) -> tuple[tuple[int, int, int, int, int], ...]:
    """(q index, row axis, row offset, column axis, column offset) in the loop matrices."""
    if model not in UNCERTAINTY_POSITIONS:
        raise DesignInputError(f"unknown uncertainty model {model!r}; use one of "
                               f"{', '.join(sorted(UNCERTAINTY_POSITIONS))}")
    out = []
    for j, (r, c) in enumerate(UNCERTAINTY_POSITIONS[model]):
        if r % 2 != 1:
            raise StructureError(f"q{j + 1} of model {model!r} enters an angle row; the stack "
                                 "loop takes q in the rate update only")
        out.append((j, r // 2, 1, c // 2, c % 2))  # loop_matrix: theta at 0, omega at 1
    return tuple(out)


def _components(entries: Sequence[tuple[int, int, int, int, int]]
                ) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """Axes coupled by q, as (axes, q indices), in axis order: the factors of det(zI - F)."""
    group = list(range(3))
    for _, ra, _, ca, _ in entries:
        old, new = group[ca], group[ra]
        group = [new if g == old else g for g in group]
    out = []
    for g in dict.fromkeys(group):
        axes = tuple(i for i in range(3) if group[i] == g)
        out.append((axes, tuple(e[0] for e in entries if e[1] in axes)))
    return out


def _multilinear(build: Callable[..., NDArray[np.float64]], cols: Sequence[NDArray[np.float64]]
                 ) -> NDArray[np.float64]:
    """``build(*x)`` for every member (rows of ``cols``), by multilinear interpolation between
    the corners of the members' range when ``build`` is multiaffine (checked on one member),
    else member by member."""
    n = cols[0].size
    if n <= 2 ** len(cols) + 1:
        return np.stack([build(*(float(c[i]) for c in cols)) for i in range(n)])
    nodes: list[tuple[float, ...]] = []
    weights: list[tuple[NDArray[np.float64], ...]] = []
    for c in cols:
        lo, hi = float(c.min()), float(c.max())
        if hi > lo:
            t = (c - lo) / (hi - lo)
            nodes.append((lo, hi))
            weights.append((1.0 - t, t))
        else:
            nodes.append((lo,))
            weights.append((np.ones(n),))
    corners = list(itertools.product(*[range(len(x)) for x in nodes]))
    mats = np.stack([build(*(nodes[d][k] for d, k in enumerate(cr))) for cr in corners])
    w = np.stack([np.prod([weights[d][k] for d, k in enumerate(cr)], axis=0)
                  for cr in corners], axis=1)
    out = np.einsum("nc,cij->nij", w, mats)
    probe = n // 2
    direct = build(*(float(c[probe]) for c in cols))
    if np.abs(out[probe] - direct).max() > _INTERP_RTOL * max(1.0, float(np.abs(direct).max())):
        _LOG.warning("loop matrix not multiaffine in (kappa, k_angle / k_rate, g_rate); "
                     "building it member by member")
        return np.stack([build(*(float(c[i]) for c in cols)) for i in range(n)])
    return out


def _axis_matrices(loop: AxisLoop, ka: NDArray[np.float64], kr: NDArray[np.float64],
                   b: NDArray[np.float64], lag: NDArray[np.float64]) -> NDArray[np.float64]:
    """loop_matrix for n members of one axis, shape (n, m, m)."""
    t = loop.period_s
    rho, g_rate = ka / kr, b * kr
    if loop.motor == "euler":  # multiaffine in kappa = T / tau as well
        return _multilinear(lambda r, g, k: loop_matrix(loop, r * g, g, t / k),
                            [rho, g_rate, t / lag])
    out: NDArray[np.float64] | None = None
    for lag_v in np.unique(lag):
        idx = lag == lag_v
        part = _multilinear(lambda r, g, tau=float(lag_v): loop_matrix(loop, r * g, g, tau),
                            [rho[idx], g_rate[idx]])
        if out is None:
            out = np.empty((lag.size, *part.shape[1:]))
        out[idx] = part
    assert out is not None
    return out


def _assemble(loops: Sequence[AxisLoop], axes: Sequence[int],
              blocks: Sequence[NDArray[np.float64]], q: NDArray[np.float64],
              entries: Sequence[tuple[int, int, int, int, int]]) -> NDArray[np.float64]:
    """Block diagonal of the axes' matrices plus ``T q`` at the coupling entries, (n, N, N)."""
    sizes = [blk.shape[1] for blk in blocks]
    off = dict(zip(axes, np.cumsum([0, *sizes[:-1]]).tolist(), strict=True))
    n, size = blocks[0].shape[0], sum(sizes)
    f = np.zeros((n, size, size))
    for a, blk in zip(axes, blocks, strict=True):
        f[:, off[a]:off[a] + blk.shape[1], off[a]:off[a] + blk.shape[1]] = blk
    t = loops[0].period_s
    for j, ra, ro, ca, co in entries:
        if ra not in off:
            continue
        if loops[ra].motor != "euler" and np.any(q[:, j] != 0):
            raise StructureError(
                f"q{j + 1} enters the {AXES[ra]} rate, whose motor is 'zoh': the hold of a "
                "coupled body is the exponential of the coupled plant (q inside phi and gamma "
                "of both axes, not affine), not one entry of F; use motor='euler' or q = 0")
        f[:, off[ra] + ro, off[ca] + co] += t * q[:, j]
    return f


def _members(k_angle: ArrayLike, k_rate: ArrayLike, b: ArrayLike, lag_s: ArrayLike,
             q: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    arrs = [as_matrix(np.atleast_2d(np.asarray(v, dtype=float)), name, (None, w))
            for v, name, w in ((k_angle, "k_angle", 3), (k_rate, "k_rate", 3), (b, "b", 3),
                               (lag_s, "lag_s", 3), (q, "q", 2))]
    n = arrs[0].shape[0]
    for a, name in zip(arrs, ("k_angle", "k_rate", "b", "lag_s", "q"), strict=True):
        if a.shape[0] != n:
            raise DesignInputError(f"{name} has {a.shape[0]} members, k_angle {n}")
    for a, name in zip(arrs[1:4], ("k_rate", "b", "lag_s"), strict=True):
        if np.any(a <= 0):
            raise DesignInputError(f"{name} must be positive, got min {a.min()}")
    return tuple(arrs)


def _component_matrices(loops: Sequence[AxisLoop], axes: Sequence[int],
                        ka: NDArray[np.float64], kr: NDArray[np.float64],
                        b: NDArray[np.float64], lag: NDArray[np.float64],
                        q: NDArray[np.float64], entries: Sequence[tuple[int, int, int, int, int]]
                        ) -> NDArray[np.float64]:
    blocks = [_axis_matrices(loops[i], ka[:, i], kr[:, i], b[:, i], lag[:, i]) for i in axes]
    return _assemble(loops, axes, blocks, q, entries)


def stack_loop_matrix(loops: Sequence[AxisLoop], k_angle: ArrayLike, k_rate: ArrayLike,
                      b: ArrayLike, lag_s: ArrayLike, q: ArrayLike = (0.0, 0.0),
                      model: str = "gyro") -> NDArray[np.float64]:
    """``F`` of ``x[k+1] = F x[k]`` for the three axes and their gyroscopic coupling.

    Parameters
    ----------
    loops : sequence of 3 AxisLoop
        The stack's loop on roll, pitch and yaw (one loop rate).
    k_angle, k_rate : array_like, shape (3,)
        Gains per axis, N/rad and N s/rad (``k_rate > 0``).
    b : array_like, shape (3,)
        ``l / I`` per axis, 1/(kg m).
    lag_s : array_like, shape (3,)
        Actuator lag per axis, s.
    q : array_like, shape (2,)
        Gyroscopic couplings, 1/s, entering the Euler-stepped rate update at
        ``mavquad.model.UNCERTAINTY_POSITIONS[model]`` (``T q`` at the coupled state's
        column of the rate row). Nonzero q into a "zoh" axis raises ``StructureError``.
    model : {"gyro", "paper"}
        Where q enters.

    Returns
    -------
    numpy.ndarray
        Square: roll's states (:func:`mavquad.stackloop.loop_matrix` order), pitch's, yaw's.

    Examples
    --------
    >>> lp = AxisLoop(250.0, motor="euler")
    >>> f = stack_loop_matrix([lp] * 3, [0.02] * 3, [0.004] * 3, [3800.0] * 3, [0.02] * 3,
    ...                       q=(0.5, 0.0))
    >>> f.shape, float(f[1, 4])  # T q1 at the roll rate's row, the pitch rate's column
    ((9, 9), 0.002)
    """
    lps = _check_loops(loops)
    ka, kr, bb, lag, qq = _members(k_angle, k_rate, b, lag_s, q)
    entries = _q_entries(model)
    blocks = [loop_matrix(lps[i], bb[0, i] * ka[0, i], bb[0, i] * kr[0, i], lag[0, i])[None]
              for i in range(3)]
    return _assemble(lps, (0, 1, 2), blocks, qq, entries)[0]


def stack_poles(loops: Sequence[AxisLoop], k_angle: ArrayLike, k_rate: ArrayLike,
                b: ArrayLike, lag_s: ArrayLike, q: ArrayLike, model: str = "gyro"
                ) -> NDArray[np.complex128]:
    """Closed-loop poles ``s = log(z) / T`` of members of the stack loop, batched.

    Parameters
    ----------
    loops : sequence of 3 AxisLoop
        The stack's loop on roll, pitch and yaw.
    k_angle, k_rate : array_like, shape (n, 3)
        Gains per member and axis, N/rad and N s/rad.
    b : array_like, shape (n, 3)
        ``l / I``, 1/(kg m).
    lag_s : array_like, shape (n, 3)
        Actuator lags, s.
    q : array_like, shape (n, 2)
        Gyroscopic couplings, 1/s (see :func:`stack_loop_matrix`).
    model : {"gyro", "paper"}
        Where q enters.

    Returns
    -------
    numpy.ndarray of complex, shape (n, N)
        Every eigenvalue of each member's ``F`` (N the state count, the same for all), rad/s,
        sorted by real then imaginary part; dead-beat states (``|z| < Z_FLOOR``) as
        ``-inf + 0j``. ``F`` is factored by the axes q couples (roll-pitch, yaw for "gyro")
        and each factor's eigenvalues computed batched: 1e5 members take a few seconds.
    """
    lps = _check_loops(loops)
    ka, kr, bb, lag, qq = _members(k_angle, k_rate, b, lag_s, q)
    entries = _q_entries(model)
    parts = []
    for axes, _ in _components(entries):
        f = _component_matrices(lps, axes, ka, kr, bb, lag, qq, entries)
        parts.append(np.linalg.eigvals(f).astype(complex))
    z = np.concatenate(parts, axis=1)
    dead = np.abs(z) < Z_FLOOR
    s: NDArray[np.complex128] = np.where(
        dead, complex(-np.inf, 0.0), np.log(np.where(dead, 1.0, z)) / lps[0].period_s
    ).astype(np.complex128)
    order = np.lexsort((s.imag, s.real), axis=-1)
    return np.take_along_axis(s, order, axis=1)


def _charpoly_delta(f: NDArray[np.float64], period_s: float) -> NDArray[np.float64]:
    """Coefficients (descending, monic) of det(wI - (F - I) / T) for a batch of F."""
    g = (f - np.eye(f.shape[1])[None]) / period_s
    roots = np.linalg.eigvals(g).astype(complex)
    c = np.ones((roots.shape[0], 1), dtype=complex)
    for k in range(roots.shape[1]):
        c = np.concatenate([c, np.zeros((c.shape[0], 1))], axis=1) - roots[:, k:k + 1] * \
            np.concatenate([np.zeros((c.shape[0], 1)), c], axis=1)
    return c.real


def _component_coefficients(loops: Sequence[AxisLoop], axes: Sequence[int],
                            q_idx: Sequence[int], model: str, params: NDArray[np.float64]
                            ) -> NDArray[np.float64]:
    """Delta coefficients of one factor at parameter rows ``(kappa, b, k_angle, k_rate)`` per
    axis of ``axes``, then the q's of ``q_idx``: shape (n, N + 1)."""
    t = loops[0].period_s
    n = params.shape[0]
    full = {name: np.ones((n, 3)) for name in ("ka", "kr", "b", "lag")}
    for j, i in enumerate(axes):
        kap, full["b"][:, i], full["ka"][:, i], full["kr"][:, i] = params[:, 4 * j:4 * j + 4].T
        full["lag"][:, i] = t / kap
    q = np.zeros((n, 2))
    for j, qi in enumerate(q_idx):
        q[:, qi] = params[:, 4 * len(axes) + j]
    f = _component_matrices(loops, axes, full["ka"], full["kr"], full["b"], full["lag"], q,
                            _q_entries(model))
    return _charpoly_delta(f, t)


def _check_multiaffine(loops: Sequence[AxisLoop], axes: Sequence[int], q_idx: Sequence[int],
                       model: str, lo: NDArray[np.float64], hi: NDArray[np.float64],
                       mid: NDArray[np.float64]) -> None:
    """Second differences across the box along each parameter vanish at ``mid``."""
    free = np.flatnonzero(hi > lo)
    if free.size == 0:
        return
    rows = []
    for j in free:
        for v in (lo[j], 0.5 * (lo[j] + hi[j]), hi[j]):
            p = mid.copy()
            p[j] = v
            rows.append(p)
    c = _component_coefficients(loops, axes, q_idx, model, np.array(rows)).reshape(
        free.size, 3, -1)
    second = np.abs(c[:, 0] - 2 * c[:, 1] + c[:, 2])
    scale = np.abs(c).max(axis=1)
    bad = second > _AFFINE_RTOL * scale + 1e-300
    if np.any(bad):
        j = free[np.argmax(bad.any(axis=1))]
        raise StructureError(f"the {'-'.join(AXES[i] for i in axes)} coefficients are not "
                             f"multiaffine in parameter {j} (second difference "
                             f"{second.max():.3g}); the mapping theorem does not apply")


def _bounds(v: ArrayLike, name: str, rows: int) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=float)
    if a.shape == (2,):
        a = np.tile(a, (rows, 1))
    a = as_matrix(a, name, (rows, 2))
    if np.any(a[:, 0] > a[:, 1]):
        raise DesignInputError(f"{name} must have lo <= hi, got {a.tolist()}")
    return a


def certify_stack_box(loops: Sequence[AxisLoop], k_angle_box: ArrayLike, k_rate_box: ArrayLike,
                      b_bounds: ArrayLike, lag_bounds: ArrayLike, q_bounds: ArrayLike,
                      model: str, desired: ArrayLike, radius: float, gamma: float,
                      nominal: StackMember) -> CertificateResult:
    """Certify that every member of the box keeps the retention and gamma requirements on the
    stack loop (module docstring: why the coefficients are multiaffine).

    Parameters
    ----------
    loops : sequence of 3 AxisLoop
        The stack's loop on roll, pitch and yaw (one loop rate; "zoh" axes need a point lag
        box and no q into them).
    k_angle_box, k_rate_box : array_like, shape (3, 2)
        Gain intervals per axis, N/rad and N s/rad (``k_rate > 0``).
    b_bounds : array_like, shape (3, 2)
        ``l / I`` intervals, 1/(kg m).
    lag_bounds : array_like, shape (3, 2) or (2,)
        Actuator lag intervals, s; the box is taken in ``kappa = T / tau``, whose interval
        ``[T / hi, T / lo]`` is the same set of lags.
    q_bounds : array_like, shape (2, 2)
        Intervals of q1 and q2, 1/s.
    model : {"gyro", "paper"}
        Where q enters (:data:`mavquad.model.UNCERTAINTY_POSITIONS`).
    desired : array_like of complex
        Retained poles, rad/s.
    radius : float
        Retention radius, rad/s (the disks must not reach ``|Im s| = pi / T``).
    gamma : float
        Gamma line, rad/s; checked for ``|Im s| <= pi / T``.
    nominal : StackMember
        A member of the box; its whole loop's poles must have the required counts.

    Returns
    -------
    CertificateResult
        Segments and vertices summed over the factors, the smallest margin of any;
        ``root_bound`` is ``pi / T``. A failing factor names itself in ``reason``.
    """
    lps = _check_loops(loops)
    t = lps[0].period_s
    kab, krb = _bounds(k_angle_box, "k_angle_box", 3), _bounds(k_rate_box, "k_rate_box", 3)
    bb, lagb = _bounds(b_bounds, "b_bounds", 3), _bounds(lag_bounds, "lag_bounds", 3)
    qb = _bounds(q_bounds, "q_bounds", 2)
    if krb[:, 0].min() <= 0 or bb[:, 0].min() <= 0 or lagb[:, 0].min() <= 0:
        raise DesignInputError("k_rate, b and lag intervals must be positive")
    nom = {"k_angle": kab, "k_rate": krb, "b": bb, "lag_s": lagb, "q": qb}
    for name, box in nom.items():
        v = np.asarray(getattr(nominal, name))
        tol = 1e-12 * np.abs(box).max(axis=1)
        if np.any(v < box[:, 0] - tol) or np.any(v > box[:, 1] + tol):
            raise DesignInputError(f"nominal {name} {list(v)} lies outside its box")
    entries = _q_entries(model)
    for i, lp in enumerate(lps):
        if lp.motor != "euler" and lagb[i, 0] != lagb[i, 1]:
            raise StructureError(f"{AXES[i]} runs motor='zoh': its coefficients are not "
                                 "multiaffine in the lag (exponentials of T / tau); give a "
                                 "point lag box or motor='euler'")
    for j, ra, *_ in entries:
        if lps[ra].motor != "euler" and np.any(qb[j] != 0):
            raise StructureError(f"q{j + 1} enters the {AXES[ra]} rate, whose motor is "
                                 "'zoh'; the zoh hold of a coupled body is not multiaffine in q")
    des = np.asarray(desired, dtype=complex).ravel()
    _check_strip(des, radius, t)
    pnom = stack_poles(lps, nominal.k_angle, nominal.k_rate, nominal.b, nominal.lag_s,
                       nominal.q, model)[0]
    comps = _components(entries)
    why = _root_counts_ok(pnom, des, radius, gamma)
    if why:
        return CertificateResult(False, why, 0, 0.0, math.pi / t, 0, SAMPLED_CONDITION)
    results = []
    for axes, q_idx in comps:
        lo = np.concatenate([np.r_[t / lagb[i, 1], bb[i, 0], kab[i, 0], krb[i, 0]]
                             for i in axes] + [qb[list(q_idx), 0]])
        hi = np.concatenate([np.r_[t / lagb[i, 0], bb[i, 1], kab[i, 1], krb[i, 1]]
                             for i in axes] + [qb[list(q_idx), 1]])
        mid = np.concatenate([np.r_[t / nominal.lag_s[i], nominal.b[i], nominal.k_angle[i],
                                    nominal.k_rate[i]] for i in axes]
                             + [np.asarray(nominal.q)[list(q_idx)]])
        _check_multiaffine(lps, axes, q_idx, model, lo, hi, mid)
        coeffs = _component_coefficients(lps, axes, q_idx, model, box_vertices(lo, hi))
        res = certify_sampled_coefficients(coeffs, None, des, radius, gamma, t)
        if not res.passed:
            name = "-".join(AXES[i] for i in axes)
            return CertificateResult(False, f"{name} factor: {res.reason}", res.segments,
                                     res.min_margin, res.root_bound, res.vertices,
                                     SAMPLED_CONDITION)
        results.append(res)
    return CertificateResult(True, "", sum(r.segments for r in results),
                             min(r.min_margin for r in results), math.pi / t,
                             sum(r.vertices for r in results), SAMPLED_CONDITION)
