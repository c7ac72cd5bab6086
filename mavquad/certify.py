"""Certificate that a gain box retains the desired poles and keeps the residues gamma-stable.

The sufficient condition (stated in every certificate):

* **Regions.** ``D_j`` is the open disk of radius ``rho`` around desired pole ``d_j`` (the
  disks are disjoint); ``H`` is the open half plane ``Re s < sigma`` minus the closed disks.
  The requirement is: one root in each ``D_j`` and the other ``n - m`` roots in ``H``.
* **Boundary crossing (zero exclusion).** The family ``p(s; k, q)`` over the box is
  connected and monic (its degree never drops), so its roots move continuously and can
  leave a connected component of ``C \\ G`` only through ``G``, where ``G`` is the union of
  the circles ``|s - d_j| = rho`` and the part of the line ``Re s = sigma`` outside the
  disks (truncated at the family's Fujiwara root bound; no root lies beyond it). If the
  nominal member has the required counts and no member has a root on ``G``, every member
  has them.
* **Mapping theorem.** The coefficients are multiaffine in (k, q) (checked symbolically),
  so for fixed ``s`` the value set ``{p(s; k, q)}`` lies in the convex hull of the values at
  the box's vertices. Zero is outside that hull when all vertex values lie in an open half
  plane through the origin; a separating direction gives a lower bound on the distance.
* **Between sample points.** On a segment of ``G`` of half-length ``h`` around ``s0`` every
  member changes by at most ``h * L`` with ``L = sum_k k A_k r^(k-1)`` (``A_k`` the largest
  ``|a_k|`` over the box, ``r`` the largest ``|s|`` on the segment). A segment is accepted
  when the distance bound at ``s0`` exceeds ``h * L``; otherwise it is split, up to a budget
  and down to a length floor below which the point counts as a possible root.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .charpoly import ClosedLoopPolynomial
from .errors import DesignInputError, StructureError
from .spread import box_vertices

__all__ = ["CertificateResult", "certify_box", "certify_coefficients",
           "certify_sampled_coefficients", "CONDITION", "SAMPLED_CONDITION"]

#: One-line name of the sufficient condition, recorded in design documents.
CONDITION = ("zero exclusion on the boundary of the retention disks and the gamma line, "
             "value sets bounded by the mapping theorem for multiaffine coefficients, "
             "Lipschitz-bounded between adaptive sample points")

#: The same condition carried to a sampled loop's z-plane (:func:`certify_sampled_coefficients`).
SAMPLED_CONDITION = ("zero exclusion at z = exp(sT) on the boundary of the retention disks and "
                     "the gamma line (|Im s| <= pi/T), value sets bounded by the mapping theorem "
                     "for multiaffine coefficients, Lipschitz-bounded in s between adaptive "
                     "sample points")

_INITIAL_SEGMENTS_CIRCLE = 64
_INITIAL_SEGMENTS_LINE = 256
_MAX_SEGMENTS = 200_000
#: Segments shorter than this (relative to |s|) are not split further: the boundary point is
#: then taken as a possible root (floating point cannot resolve it).
_ARC_FLOOR = 1e-9


@dataclass(frozen=True)
class CertificateResult:
    """Outcome of :func:`certify_box`.

    Attributes
    ----------
    passed : bool
        The sufficient condition holds: every member meets the requirement.
    reason : str
        Why it failed ("" when passed).
    segments : int
        Boundary segments checked (after refinement).
    min_margin : float
        Smallest ratio of distance bound to ``h * L`` over accepted segments (> 1).
    root_bound : float
        Fujiwara bound on every root's modulus over the box, rad/s.
    vertices : int
        Vertices of the box x q-set evaluated.
    """

    passed: bool
    reason: str
    segments: int
    min_margin: float
    root_bound: float
    vertices: int
    condition: str = CONDITION

    def to_dict(self) -> dict[str, object]:
        """Mapping for design documents."""
        return asdict(self)


def _vertex_coefficients(poly: ClosedLoopPolynomial, lo: NDArray[np.float64],
                         hi: NDArray[np.float64], q_bounds: NDArray[np.float64] | None
                         ) -> NDArray[np.float64]:
    if poly.q:
        if q_bounds is None:
            raise StructureError("polynomial depends on q but no q bounds were given")
        verts = box_vertices(np.r_[lo, q_bounds[:, 0]], np.r_[hi, q_bounds[:, 1]])
        return poly.evaluate(verts[:, : lo.size], verts[:, lo.size :])
    return poly.evaluate(box_vertices(lo, hi))


def _fujiwara(abs_max: NDArray[np.float64]) -> float:
    """Fujiwara bound for monic polynomials with |a_k| <= abs_max (descending, leading 1)."""
    n = abs_max.size - 1
    terms = [abs_max[k] ** (1.0 / k) for k in range(1, n)]
    terms.append((abs_max[n] / 2.0) ** (1.0 / n))
    return 2.0 * max(terms) if terms else 0.0


def _distance_bounds(values: NDArray[np.complex128]) -> NDArray[np.float64]:
    """Lower bounds on dist(0, conv(values[i, :])) per row; <= 0 where 0 may be inside."""
    ang = np.sort(np.angle(values), axis=1)
    gaps = np.diff(np.concatenate([ang, ang[:, :1] + 2 * np.pi], axis=1), axis=1)
    big = np.argmax(gaps, axis=1)
    rows = np.arange(values.shape[0])
    # the points span the arc opposite the largest gap; its bisector separates them
    start = ang[rows, (big + 1) % ang.shape[1]]
    span = 2 * np.pi - gaps[rows, big]
    direction = np.exp(1j * (start + 0.5 * span))
    proj = (values * np.conj(direction)[:, None]).real
    bound = proj.min(axis=1)
    return np.where(span < np.pi, bound, -1.0)


def _boundary_curves(desired: NDArray[np.complex128], radius: float, gamma: float,
                     bound: float) -> tuple[NDArray[np.intp], NDArray[np.float64],
                                            NDArray[np.float64]]:
    """Initial segments covering G as (curve id, parameter mid-point, parameter half-width).

    Curve ``j < m`` is the circle ``d_j + radius e^{it}`` (t in rad, arc length radius*t);
    curve ``m`` is the line ``gamma + i t`` (t in rad/s), minus the parts inside the disks.
    """
    ids, mids, halves = [], [], []
    for j, _d in enumerate(desired):
        n = _INITIAL_SEGMENTS_CIRCLE
        ids.append(np.full(n, j))
        mids.append((np.arange(n) + 0.5) * 2 * np.pi / n)
        halves.append(np.full(n, np.pi / n))
    edges = np.linspace(-bound, bound, _INITIAL_SEGMENTS_LINE + 1)
    pieces = [(edges[i], edges[i + 1]) for i in range(edges.size - 1)]
    for d in desired:
        dx = abs(d.real - gamma)
        if dx >= radius:
            continue
        half_chord = float(np.sqrt(radius**2 - dx**2))
        cut_lo, cut_hi = d.imag - half_chord, d.imag + half_chord
        kept = []
        for a, b in pieces:
            if b <= cut_lo or a >= cut_hi:
                kept.append((a, b))
                continue
            if a < cut_lo:
                kept.append((a, cut_lo))
            if b > cut_hi:
                kept.append((cut_hi, b))
        pieces = kept
    if pieces:
        arr = np.array(pieces)
        ids.append(np.full(arr.shape[0], desired.size))
        mids.append(arr.mean(axis=1))
        halves.append(0.5 * (arr[:, 1] - arr[:, 0]))
    return np.concatenate(ids), np.concatenate(mids), np.concatenate(halves)


def _points(ids: NDArray[np.intp], t: NDArray[np.float64], half: NDArray[np.float64],
            desired: NDArray[np.complex128], radius: float, gamma: float
            ) -> tuple[NDArray[np.complex128], NDArray[np.float64]]:
    """Points of G for segment parameters, and each segment's half arc length."""
    m = desired.size
    on_line = ids == m
    centre = np.where(on_line, 0, desired[np.minimum(ids, m - 1)] if m else 0)
    s = np.where(on_line, gamma + 1j * t, centre + radius * np.exp(1j * t))
    arc = np.where(on_line, half, radius * half)
    return s, arc


def _nominal_counts_ok(coeffs: NDArray[np.float64], desired: NDArray[np.complex128],
                       radius: float, gamma: float) -> str:
    return _root_counts_ok(np.roots(coeffs), desired, radius, gamma)


def certify_box(poly: ClosedLoopPolynomial, lo: ArrayLike, hi: ArrayLike, *,
                nominal: ArrayLike, desired: ArrayLike, radius: float, gamma: float,
                q_bounds: ArrayLike | None = None, q_nominal: ArrayLike | None = None
                ) -> CertificateResult:
    """Certify that every (k, q) in the box keeps the retention and gamma requirements.

    Parameters
    ----------
    poly : ClosedLoopPolynomial
        Closed-loop polynomial in the free gains (and q), numeric b.
    lo, hi : array_like, shape (n_gains,)
        Gain box, in ``poly.gains`` order.
    nominal : array_like, shape (n_gains,)
        A member of the box used for the root count.
    desired : array_like of complex
        Desired (retained) poles, rad/s; their disks of ``radius`` must be disjoint.
    radius : float
        Retention radius rho, rad/s.
    gamma : float
        Gamma line sigma, rad/s: residue poles must have real part below it.
    q_bounds : array_like, shape (2, 2), optional
        q box when ``poly`` depends on q.
    q_nominal : array_like, shape (2,), optional
        The q of the nominal member (default the centre of the q box).

    Returns
    -------
    CertificateResult
    """
    if not poly.is_multiaffine():
        raise StructureError("coefficients are not multiaffine in (k, q); the mapping "
                             "theorem does not apply")
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    qb = None if q_bounds is None else np.asarray(q_bounds, dtype=float)
    verts = _vertex_coefficients(poly, lo_a, hi_a, qb)
    if poly.q:
        if qb is None:
            raise StructureError("polynomial depends on q but no q bounds were given")
        qn = (qb.mean(axis=1) if q_nominal is None else np.asarray(q_nominal, dtype=float))
        nom_coeffs = poly.evaluate(np.asarray(nominal, dtype=float), qn)[0]
    else:
        nom_coeffs = poly.evaluate(np.asarray(nominal, dtype=float))[0]
    return certify_coefficients(verts, nom_coeffs, desired, radius, gamma)


def certify_coefficients(verts: ArrayLike, nominal_coeffs: ArrayLike | None, desired: ArrayLike,
                         radius: float, gamma: float) -> CertificateResult:
    """Zero exclusion on the boundary for a family given by its vertex coefficients.

    Parameters
    ----------
    verts : array_like, shape (n_vertices, degree + 1)
        Coefficients (descending, leading 1) of the family at every vertex of a box in which
        they are multiaffine; the caller vouches for multiaffinity.
    nominal_coeffs : array_like, shape (m + 1,), or None
        A member whose root counts are checked (one root in each disk, the rest left of
        gamma); it may be the product of this family with other factors. None skips the count
        (for one factor of a product whose counts are checked on the product).
    desired : array_like of complex
        Retention disk centres, rad/s.
    radius, gamma : float
        Disk radius and gamma line, rad/s.

    Returns
    -------
    CertificateResult
    """
    verts = np.asarray(verts, dtype=float)
    des = np.asarray(desired, dtype=complex).ravel()
    abs_max = np.abs(verts).max(axis=0)
    bound = _fujiwara(abs_max) * 1.001 + 1e-9
    nv = verts.shape[0]
    if nominal_coeffs is not None:
        why = _nominal_counts_ok(np.asarray(nominal_coeffs, dtype=float), des, radius, gamma)
        if why:
            return CertificateResult(False, why, 0, 0.0, bound, nv)
    ids, tmid, thalf = _boundary_curves(des, radius, gamma, bound)
    n = verts.shape[1] - 1
    deriv_w = np.arange(n, 0, -1).astype(float)

    def measure(s: NDArray[np.complex128], arc: NDArray[np.float64],
                _ids: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        vals = np.zeros((s.size, nv), dtype=complex)
        for k in range(n + 1):
            vals = vals * s[:, None] + verts[None, :, k]
        r = np.abs(s) + arc
        lip = np.zeros_like(r)
        for k in range(n):  # sum over powers n..1 of power * A * r^(power - 1)
            lip = lip * r + deriv_w[k] * abs_max[k]
        return _distance_bounds(vals), arc * lip

    return _refine(ids, tmid, thalf, des, radius, gamma, measure, bound, nv, CONDITION)


def _refine(ids: NDArray[np.intp], tmid: NDArray[np.float64], thalf: NDArray[np.float64],
            des: NDArray[np.complex128], radius: float, gamma: float,
            measure: Callable[[NDArray[np.complex128], NDArray[np.float64], NDArray[np.intp]],
                              tuple[NDArray[np.float64], NDArray[np.float64]]],
            bound: float, nv: int, condition: str) -> CertificateResult:
    """The boundary refinement both certificates share: ``measure(s, arc, ids)`` gives, per
    segment, the distance bound of the value set from zero at its midpoint ``s`` and what
    the family may change by over its ``arc``; a segment is accepted when the first exceeds
    the second, else split, within :data:`_MAX_SEGMENTS` and down to :data:`_ARC_FLOOR`."""
    checked = 0
    min_margin = np.inf
    while tmid.size:
        if checked + tmid.size > _MAX_SEGMENTS:
            return CertificateResult(False, "inconclusive: boundary refinement budget "
                                     f"({_MAX_SEGMENTS} segments) exhausted", checked,
                                     float(min_margin), bound, nv, condition)
        s, arc = _points(ids, tmid, thalf, des, radius, gamma)
        dist, need = measure(s, arc, ids)
        if np.any(dist <= 0):
            bad = s[np.argmax(dist <= 0)]
            return CertificateResult(False, f"zero may lie in the value set at s = {bad:.6g}",
                                     checked, float(min_margin), bound, nv, condition)
        ok = dist > need
        checked += s.size
        if np.any(ok):
            min_margin = min(min_margin, float(np.min(dist[ok] / np.maximum(need[ok], 1e-300))))
        unresolved = ~ok & (arc < _ARC_FLOOR * np.maximum(1.0, np.abs(s)))
        if np.any(unresolved):
            bad = s[np.argmax(unresolved)]
            return CertificateResult(False, f"a root lies on or within {_ARC_FLOOR:g} of the "
                                     f"boundary near s = {bad:.6g}", checked, float(min_margin),
                                     bound, nv, condition)
        ids, tm, th = ids[~ok], tmid[~ok], 0.5 * thalf[~ok]
        ids = np.concatenate([ids, ids])
        tmid = np.concatenate([tm - th, tm + th])
        thalf = np.concatenate([th, th])
    return CertificateResult(True, "", checked, float(min_margin), bound, nv, condition)


def _root_counts_ok(roots: NDArray[np.inexact[Any]], desired: NDArray[np.complex128],
                    radius: float, gamma: float) -> str:
    """Why the roots (rad/s) lack one root in each retention disk and the rest left of
    gamma ("" when they have them); ``-inf`` (a dead-beat ``z = 0`` state of a sampled loop)
    counts as left of gamma and outside every disk."""
    dist = np.abs(roots[:, None] - desired[None, :])
    for j, d in enumerate(desired):
        inside = int(np.sum(dist[:, j] < radius))
        if inside != 1:
            return f"nominal member has {inside} roots within {radius} of desired pole {d:.6g}"
    residues = roots[np.all(dist >= radius, axis=1)]
    if residues.size != roots.size - desired.size:
        return "nominal residue roots fall inside a retention disk"
    if np.any(residues.real >= gamma):
        worst = residues[np.argmax(residues.real)]
        return f"nominal residue pole {worst:.6g} is not left of the gamma line {gamma}"
    return ""


def _sampled_lipschitz(s: NDArray[np.complex128], arc: NDArray[np.float64],
                       on_line: NDArray[np.bool_], abs_max: NDArray[np.float64],
                       gamma: float, period_s: float, variable: str) -> NDArray[np.float64]:
    """Bound on ``|d/ds p(x(s))|`` over each segment, ``x = z = e^{sT}`` or ``x = (z - 1) / T``.

    ``|z|`` is at most ``e^{(Re s0 + arc) T}`` on a segment (exactly ``e^{gamma T}`` on the
    line); ``dz/ds = T z`` and ``d((z - 1)/T)/ds = z``, so ``|x|`` grows by at most the arc
    times that bound.
    """
    t = period_s
    rz = np.where(on_line, np.exp(gamma * t), np.exp((s.real + arc) * t))
    if variable == "z":
        rx, chain = rz, t * rz
    else:
        rx, chain = np.abs((np.exp(s * t) - 1.0) / t) + arc * rz, rz
    n = abs_max.size - 1
    lip = np.zeros_like(rx)
    for k in range(n):  # sum over powers n..1 of power * A * rx^(power - 1)
        lip = lip * rx + (n - k) * abs_max[k]
    return chain * lip


def _check_strip(desired: NDArray[np.complex128], radius: float, period_s: float) -> float:
    """``pi / T`` (rad/s), after checking every disk lies inside ``|Im s| < pi / T``, where
    ``z = e^{sT}`` is one to one."""
    half_strip = float(np.pi / period_s)
    if not 0 < radius < half_strip:
        raise DesignInputError(f"radius {radius} must lie in (0, pi/T = {half_strip:.6g}) rad/s")
    wraps = np.abs(desired.imag) + radius >= half_strip
    if np.any(wraps):
        raise DesignInputError(f"the disk around {desired[np.argmax(wraps)]:.6g} reaches "
                               f"|Im s| = pi/T = {half_strip:.6g} rad/s: z = e^(sT) would fold "
                               "it")
    return half_strip


def certify_sampled_coefficients(verts: ArrayLike, nominal_roots: ArrayLike | None,
                                 desired: ArrayLike, radius: float, gamma: float,
                                 period_s: float, *, variable: str = "delta"
                                 ) -> CertificateResult:
    """Zero exclusion on the boundary for a family of sampled-loop polynomials.

    The regions are those of :func:`certify_coefficients`, in ``s = log(z) / T``. Their
    boundary in ``s`` is the disks' circles and the gamma line for ``|Im s| <= pi / T``,
    which ``z = e^{sT}`` maps one to one onto the circle ``|z| = e^{gamma T}``; the
    polynomial is evaluated at ``z = e^{sT}`` of points of that boundary, and a segment is
    accepted when the distance bound exceeds its arc times a bound on ``|d/ds p(x(s))|``.
    A root at ``z = 0`` lies left of gamma.

    Parameters
    ----------
    verts : array_like, shape (n_vertices, degree + 1)
        Coefficients (descending, leading 1) at every vertex of a box in which they are
        multiaffine (the caller vouches for it), in the variable ``variable``.
    nominal_roots : array_like of complex, or None
        Roots ``s`` (rad/s; ``-inf`` for ``z = 0``) of a member of the family (or of a
        product with other factors), whose counts are checked; None skips the count.
    desired : array_like of complex
        Retention disk centres, rad/s; the disks must be disjoint and lie inside the strip
        ``|Im s| < pi / T``.
    radius, gamma : float
        Disk radius and gamma line, rad/s.
    period_s : float
        The sample period ``T``, s.
    variable : {"delta", "z"}
        ``"z"``: coefficients of ``p(z)``, Lipschitz bound ``T |z| sum_k k A_k |z|^(k-1)``.
        ``"delta"`` (default): coefficients of ``p(1 + T w) / T^n`` in the delta variable
        ``w = (z - 1) / T`` (1/s; Middleton and Goodwin's delta operator), bound
        ``|z| sum_k k A_k |w|^(k-1)``. The same zeros; near ``z = 1`` the z coefficients
        cancel to many digits and their bound is far too loose to close.

    Returns
    -------
    CertificateResult
        ``root_bound`` is ``pi / T`` (rad/s), the half-length of the gamma line checked.
    """
    if variable not in ("delta", "z"):
        raise StructureError(f"variable must be 'delta' or 'z', got {variable!r}")
    t = float(period_s)
    verts = np.asarray(verts, dtype=float)
    des = np.asarray(desired, dtype=complex).ravel()
    half_strip = _check_strip(des, radius, t)
    nv = verts.shape[0]
    if nominal_roots is not None:
        why = _root_counts_ok(np.asarray(nominal_roots, dtype=complex).ravel(), des, radius,
                              gamma)
        if why:
            return CertificateResult(False, why, 0, 0.0, half_strip, nv, SAMPLED_CONDITION)
    abs_max = np.abs(verts).max(axis=0)
    ids, tmid, thalf = _boundary_curves(des, radius, gamma, half_strip)
    n = verts.shape[1] - 1

    def measure(s: NDArray[np.complex128], arc: NDArray[np.float64],
                seg_ids: NDArray[np.intp]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        z = np.exp(s * t)
        x = z if variable == "z" else (z - 1.0) / t
        vals = np.zeros((s.size, nv), dtype=complex)
        for k in range(n + 1):
            vals = vals * x[:, None] + verts[None, :, k]
        return _distance_bounds(vals), arc * _sampled_lipschitz(
            s, arc, seg_ids == des.size, abs_max, gamma, t, variable)

    return _refine(ids, tmid, thalf, des, radius, gamma, measure, half_strip, nv,
                   SAMPLED_CONDITION)
