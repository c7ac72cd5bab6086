"""The robust design on the loop a stack runs: retune, box, certificate and sampled check.

:func:`mavquad.design.run_design` hands a spec with a :class:`mavquad.stockloop.StackLoop`
here after pole retention on the continuous equivalent. The steps mirror the equivalent's:

1. **retune** (:mod:`mavquad.stacktune`): per axis, the gains with which the stack loop
   retains the axis' desired poles exactly; the stack's documented ranges are checked on
   the retuned gains;
2. **box**: the widest uniform relative half-width of the free gains, then each gain grown
   in turn, judged on the vertices of gains x inertia x lag x q on the stack loop
   (:func:`mavquad.stackcert.stack_poles`), backed off to 90 %;
3. **certificate** (:func:`mavquad.stackcert.certify_stack_box`): zero exclusion for the
   stack loop's characteristic polynomial in z, shrinking the box until it passes;
4. **sampled check**: all vertices and random members, on the stack loop.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from .boxgrow import BISECT_STEPS, GROW_CAP, grow_widths
from .certify import CertificateResult
from .errors import InfeasibleDesign
from .retention import AXES, DesignSpec, Retention, retention_margins
from .spread import box_vertices
from .stackcert import StackMember, certify_stack_box, stack_poles
from .stackloop import loop_poles
from .stacktune import fastest_axis, retune_axis

__all__ = ["StackDesign", "run_stack_design", "axis_gain_names", "stack_nominal_poles",
           "stack_axis_poles", "stack_statement", "retune"]

#: Steps from the undamped loop to the vehicle's angular damper in a retune.
_DRAG_STEPS = 8
_BACK_OFF = 0.9
_BACK_OFF_TRIES = 66


@dataclass(frozen=True)
class StackDesign:
    """The stack loop's part of a design: retuned gains, their box, certificate, check."""

    gains: dict[str, float]
    box: dict[str, tuple[float, float]]
    uniform_half_width: float
    certificate: CertificateResult
    sampled: tuple[int, int, int, float, float, int]  # vertices, random, seed, shift, re, bad
    poles: NDArray[np.complex128]


def _drag(spec: DesignSpec) -> tuple[float, float, float]:
    """Each axis' angular damper over its nominal inertia, 1/s (the box's inertia spread
    leaves it at the nominal value: 1 % of PX4 SIH's 1 1/s)."""
    af = spec.airframe
    return (af.drag_1_s(0), af.drag_1_s(1), af.drag_1_s(2))


def axis_gain_names(spec: DesignSpec) -> list[tuple[str | None, str | None]]:
    """(angle gain, rate gain) names per axis of the decoupled K."""
    return [(row[2 * i], row[2 * i + 1]) for i, row in enumerate(spec.structure.layout)]


def _axis_gains(spec: DesignSpec, gains: Mapping[str, float]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ka, kr = np.zeros(3), np.zeros(3)
    for i, (an, rn) in enumerate(axis_gain_names(spec)):
        ka[i] = 0.0 if an is None else gains[an]
        kr[i] = 0.0 if rn is None else gains[rn]
    return ka, kr


def stack_nominal_poles(spec: DesignSpec, gains: Mapping[str, float]
                        ) -> NDArray[np.complex128]:
    """The stack loop's closed-loop poles of ``gains`` on the nominal vehicle (q = 0),
    rad/s, sorted by real part."""
    assert spec.stack_loop is not None
    ka, kr = _axis_gains(spec, gains)
    p = stack_poles(spec.stack_loop.loops(_drag(spec)), ka[None], kr[None], spec.b[None],
                    np.full((1, 3), spec.plant.lag_s), np.zeros((1, 2)),
                    spec.uncertainty.model)[0]
    p = p[np.isfinite(p)]
    return np.asarray(sorted(p, key=lambda z: (z.real, z.imag)), dtype=complex)


def stack_axis_poles(spec: DesignSpec, gains: Mapping[str, float], axis: int
                     ) -> NDArray[np.complex128]:
    """One axis' stack-loop poles of ``gains`` on the nominal vehicle, rad/s (q = 0: the
    axes decouple)."""
    assert spec.stack_loop is not None
    ka, kr = _axis_gains(spec, gains)
    b = float(spec.b[axis])
    loop = spec.stack_loop.axis_loop(axis, drag_1_s=spec.airframe.drag_1_s(axis))
    return loop_poles(loop, b * ka[axis], b * kr[axis], spec.plant.lag_s)


def _members(spec: DesignSpec, box: Mapping[str, tuple[float, float]], samples: int,
             rng: np.random.Generator) -> tuple[NDArray[np.float64], ...]:
    """(ka, kr, b, lag, q) rows: the roll-pitch factor's vertices (k1..k4, b, lag of both
    axes, q) each paired with one of the yaw factor's (k5, k6, b, lag), cycled, then
    ``samples`` random members of the whole set."""
    names = axis_gain_names(spec)
    lo_k = np.array([[box[n][0] if n else 0.0 for n in pair] for pair in names])
    hi_k = np.array([[box[n][1] if n else 0.0 for n in pair] for pair in names])
    bb = spec.physical.b_bounds(spec.airframe, spec.convention)
    lag_lo, lag_hi = spec.physical.lag_range(spec.plant)
    qb = np.asarray(spec.uncertainty.q_bounds, dtype=float)
    rp = box_vertices(np.r_[lo_k[0], lo_k[1], bb[0, 0], bb[1, 0], lag_lo, lag_lo, qb[:, 0]],
                      np.r_[hi_k[0], hi_k[1], bb[0, 1], bb[1, 1], lag_hi, lag_hi, qb[:, 1]])
    yw = box_vertices(np.r_[lo_k[2], bb[2, 0], lag_lo], np.r_[hi_k[2], bb[2, 1], lag_hi])
    yw = yw[np.arange(rp.shape[0]) % yw.shape[0]]
    ka = np.column_stack([rp[:, 0], rp[:, 2], yw[:, 0]])
    kr = np.column_stack([rp[:, 1], rp[:, 3], yw[:, 1]])
    b = np.column_stack([rp[:, 4], rp[:, 5], yw[:, 2]])
    lag = np.column_stack([rp[:, 6], rp[:, 7], yw[:, 3]])
    q = rp[:, 8:10]
    if samples:
        u = rng.uniform(size=(samples, 3 * 4 + 2))
        ka = np.vstack([ka, lo_k[:, 0] + u[:, 0:3] * (hi_k[:, 0] - lo_k[:, 0])])
        kr = np.vstack([kr, lo_k[:, 1] + u[:, 3:6] * (hi_k[:, 1] - lo_k[:, 1])])
        b = np.vstack([b, bb[:, 0] + u[:, 6:9] * (bb[:, 1] - bb[:, 0])])
        lag = np.vstack([lag, lag_lo + u[:, 9:12] * (lag_hi - lag_lo)])
        q = np.vstack([q, qb[:, 0] + u[:, 12:14] * (qb[:, 1] - qb[:, 0])])
    return ka, kr, b, lag, q


#: Filter settings drawn for the random members when the cutoffs have a tolerance.
_DRAWN_LOOPS = 8


def _worst(spec: DesignSpec, box: Mapping[str, tuple[float, float]], samples: int = 0,
           seed: int = 0, chunk: int = 20_000) -> tuple[int, float, float, int]:
    """(vertex rows, worst retained shift, worst residue real part, violations) over the
    vertices for every corner of the filter cutoffs, and ``samples`` random members (with
    cutoffs drawn within their tolerance, in :data:`_DRAWN_LOOPS` groups)."""
    assert spec.stack_loop is not None
    rng = np.random.default_rng(seed)
    ka, kr, b, lag, q = _members(spec, box, 0, rng)
    groups = [(c.loops(_drag(spec)), (ka, kr, b, lag, q)) for c in spec.stack_loop.corners()]
    n_vert = ka.shape[0] * len(groups)
    if samples:
        drawn = spec.stack_loop.cutoff_tolerance_rel > 0
        parts = np.array_split(np.arange(samples), _DRAWN_LOOPS if drawn else 1)
        for part in parts:
            if part.size:
                loop = spec.stack_loop.drawn(rng) if drawn else spec.stack_loop
                rows = _members(spec, box, part.size, rng)
                nv = rows[0].shape[0] - part.size
                ka_s, kr_s, b_s, lag_s, q_s = (r[nv:] for r in rows)
                groups.append((loop.loops(_drag(spec)), (ka_s, kr_s, b_s, lag_s, q_s)))
    shift, re, bad = 0.0, -np.inf, 0
    for loops, (ka, kr, b, lag, q) in groups:
        for idx in np.array_split(np.arange(ka.shape[0]), max(1, ka.shape[0] // chunk)):
            p = stack_poles(loops, ka[idx], kr[idx], b[idx], lag[idx], q[idx],
                            spec.uncertainty.model)
            p = np.where(np.isfinite(p), p, -1e300)
            s, r = retention_margins(p, spec.desired)
            shift, re = max(shift, float(s.max())), max(re, float(r.max()))
            bad += int(np.sum((s >= spec.radius) | (r >= spec.gamma)))
    return n_vert, shift, re, bad


def _box(spec: DesignSpec, gains: Mapping[str, float], widths: Mapping[str, float]
         ) -> dict[str, tuple[float, float]]:
    out = {}
    for n in spec.structure.names:
        w = 0.0 if n in spec.fixed else widths.get(n, 0.0) * abs(gains[n])
        out[n] = (gains[n] - w, gains[n] + w)
    return out


def _judged_ok(spec: DesignSpec, gains: Mapping[str, float], widths: Mapping[str, float]
               ) -> bool:
    return _worst(spec, _box(spec, gains, widths))[3] == 0


def _certify(spec: DesignSpec, gains: Mapping[str, float],
             box: Mapping[str, tuple[float, float]]) -> CertificateResult:
    assert spec.stack_loop is not None
    names = axis_gain_names(spec)
    kab = np.array([[box[a][0], box[a][1]] if a else [0.0, 0.0] for a, _ in names])
    krb = np.array([[box[r][0], box[r][1]] if r else [0.0, 0.0] for _, r in names])
    lag_lo, lag_hi = spec.physical.lag_range(spec.plant)
    ka, kr = _axis_gains(spec, gains)
    results: list[CertificateResult] = []
    for corner in spec.stack_loop.corners():
        res = certify_stack_box(corner.loops(_drag(spec)), kab, krb,
                                spec.physical.b_bounds(spec.airframe, spec.convention),
                                np.tile([lag_lo, lag_hi], (3, 1)),
                                np.asarray(spec.uncertainty.q_bounds, dtype=float),
                                spec.uncertainty.model, spec.desired, spec.radius, spec.gamma,
                                StackMember(tuple(ka), tuple(kr), tuple(spec.b),
                                            (spec.plant.lag_s,) * 3))
        if not res.passed:
            if len(results) or spec.stack_loop.cutoff_tolerance_rel:
                return replace(res, reason=f"{res.reason} (with {corner.describe()})")
            return res
        results.append(res)
    first = results[0]
    return replace(first, segments=sum(r.segments for r in results),
                   min_margin=min(r.min_margin for r in results),
                   root_bound=max(r.root_bound for r in results),
                   vertices=sum(r.vertices for r in results))


def retune(spec: DesignSpec, ret: Retention) -> dict[str, float]:
    """The retention's gains moved so the stack loop retains each axis' desired poles.

    Raises
    ------
    InfeasibleDesign
        A retune does not converge, a retuned gain leaves the stack's documented range, or
        the stack loop puts a residue pole right of gamma (each names the axis).
    """
    assert spec.stack_loop is not None
    gains = dict(ret.gains)
    names = axis_gain_names(spec)
    for i, plan in enumerate(ret.plans):
        an, rn = names[i]
        if not plan.retained:
            _fastest_if_needed(spec, i, gains, an, rn)
            continue
        if an is None or rn is None or an in spec.fixed or rn in spec.fixed:
            raise InfeasibleDesign(f"{AXES[i]} axis: retaining a pole in the stack loop needs "
                                   "both of its gains free")
        drag = spec.airframe.drag_1_s(i)
        # the equivalent has no damper: reach the damped loop through damped ones in steps
        for frac in (np.linspace(0.0, 1.0, _DRAG_STEPS + 1) if drag else [0.0]):
            loop = spec.stack_loop.axis_loop(i, drag_1_s=frac * drag)
            gains[an], gains[rn] = retune_axis(loop, spec.plant.lag_s, float(spec.b[i]),
                                               gains[an], gains[rn], plan.retained)
    if spec.limits is not None:
        for i, (an, rn) in enumerate(names):
            why = spec.limits.violation(i, gains[an] if an else 0.0, gains[rn] if rn else 0.0,
                                        spec.airframe)
            if why:
                raise InfeasibleDesign(f"{AXES[i]} axis in the {spec.stack_loop.stack} loop: "
                                       f"{why}")
    poles = stack_nominal_poles(spec, gains)
    _, re = retention_margins(poles[None], spec.desired)
    if re[0] >= spec.gamma:
        raise InfeasibleDesign(f"the {spec.stack_loop.describe()} puts a residue pole at "
                               f"{re[0]:.4g}, not left of gamma {spec.gamma:g}: choose "
                               "other desired poles or gamma")
    return gains


def _fastest_if_needed(spec: DesignSpec, axis: int, gains: dict[str, float],
                       an: str | None, rn: str | None) -> None:
    """An axis that retains nothing: where the stack loop puts one of its poles right of
    the residue band with the equivalent's gains, take the gains that put its slowest pole
    furthest left (in ``gains``); refuse where even those leave it right of gamma."""
    assert spec.stack_loop is not None
    p = stack_axis_poles(spec, gains, axis)
    if p.real.max() < spec.band[1] or an is None or rn is None or an in spec.fixed \
            or rn in spec.fixed:
        return
    loop = spec.stack_loop.axis_loop(axis, drag_1_s=spec.airframe.drag_1_s(axis))
    ka, kr, best = fastest_axis(loop, spec.plant.lag_s, float(spec.b[axis]), gains[an],
                                gains[rn])
    if best >= spec.gamma:
        raise InfeasibleDesign(
            f"{AXES[axis]} axis: in the {spec.stack_loop.describe()} its slowest pole is at "
            f"best {best:.4g} rad/s, not left of gamma {spec.gamma:g}: choose gamma (and the "
            "desired poles) right of it, or another loop setting")
    if best < p.real.max():
        gains[an], gains[rn] = ka, kr


def run_stack_design(spec: DesignSpec, ret: Retention, *, samples: int, seed: int,
                     progress: Callable[[str], None] | None = None) -> StackDesign:
    """Retune, box, certify and check ``spec``'s design on its stack loop."""
    say = progress or (lambda _msg: None)
    assert spec.stack_loop is not None
    say(f"retuning for the {spec.stack_loop.describe()}")
    gains = retune(spec, ret)
    say("retuned: " + ", ".join(f"{n} x{gains[n] / ret.gains[n]:.4f}"
                                for n in spec.free_names if ret.gains[n]))
    free = spec.free_names
    lo_w, hi_w = 0.0, GROW_CAP
    if not _judged_ok(spec, gains, {}):
        raise InfeasibleDesign("the retuned gains retain the poles in the stack loop, but a "
                               "corner of the physical set (inertia, lag" + (
                                   ", the filter cutoffs at their tolerance's ends"
                                   if spec.stack_loop.cutoff_tolerance_rel else "")
                               + ") with q moves a retained pole out of the radius or a "
                               "residue across gamma: shrink the uncertainty")
    for _ in range(BISECT_STEPS):
        mid = 0.5 * (lo_w + hi_w)
        lo_w, hi_w = (mid, hi_w) if _judged_ok(spec, gains, dict.fromkeys(free, mid)) \
            else (lo_w, mid)
    w_u = lo_w
    if w_u <= 0:
        raise InfeasibleDesign("no box of positive width around the retuned gains keeps the "
                               "requirement on the stack loop's vertices")
    say(f"stack loop: uniform box judged at +-{w_u:.4%} of each free gain")
    widths = grow_widths(free, w_u, lambda w: _judged_ok(spec, gains, w), say,
                         "stack loop: ")
    factor = _BACK_OFF
    box = _box(spec, gains, {n: factor * w for n, w in widths.items()})
    cert = _certify(spec, gains, box)
    for _ in range(_BACK_OFF_TRIES):
        if cert.passed:
            break
        factor *= _BACK_OFF
        box = _box(spec, gains, {n: factor * w for n, w in widths.items()})
        cert = _certify(spec, gains, box)
    say(f"stack loop certificate: {'passed' if cert.passed else 'FAILED: ' + cert.reason} "
        f"({cert.segments} boundary segments)")
    say(f"stack loop sampled check: all vertices and {samples} random members")
    n_vert, shift, re, bad = _worst(spec, box, samples, seed)
    return StackDesign(gains, box, w_u, cert, (n_vert, samples, seed, shift, re, bad),
                       stack_nominal_poles(spec, gains))


def stack_statement(spec: DesignSpec) -> str:
    """One line: what a stack design's certificate covers."""
    assert spec.stack_loop is not None
    lo, hi = spec.physical.lag_range(spec.plant)
    q = max(abs(v) for pair in spec.uncertainty.q_bounds for v in pair)
    lag = f"{lo * 1e3:g} ms" if lo == hi else f"[{lo * 1e3:g}, {hi * 1e3:g}] ms"
    drag = spec.airframe.angular_drag_nm_s
    damper = f", angular damper {drag:g} N m s/rad" if drag else ""
    tol = spec.stack_loop.cutoff_tolerance_rel
    cut = (f"; certified with each filter cutoff at both ends of its +-{tol:.0%} (every "
           "combination), judged between them on the sampled check's members" if tol else "")
    return (f"retained poles within {spec.radius:g} and residues left of {spec.gamma:g} rad/s "
            f"in the {spec.stack_loop.describe()}, for every gain in the box and every "
            f"vehicle with inertia within +-{spec.physical.inertia_rel:.1%}, actuator lag in "
            f"{lag}, |q| <= {q:g} 1/s{damper}{cut}")
