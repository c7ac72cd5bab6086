"""Pole retention (robust partial pole assignment) with gamma-stability, (17)-(22).

With the decoupled K of (9) and the nominal A of (7) the closed-loop polynomial (12)
factors into one quadratic per axis, ``s^2 + b_i k_rate s + b_i k_angle``. Retaining a
complex desired pair takes a whole axis; a real desired pole takes one root of an axis,
whose other root becomes a residue pole; an axis with no desired pole has two residue
poles. The design enumerates the ways to share the desired poles among the axes, chooses
the residue poles in a stated band to widen the robust box, and certifies the box
(:mod:`mavquad.certify`).

Objective (reported in every design): the widest uniform relative half-width of the box
of free gains, judged on the vertices of box x q-set; residue poles are chosen on a grid
of real values in ``[gamma - band_width, gamma - band_margin]`` so gains stay physically
sane (the box grows without bound as residues go to -infinity).
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .airframe import Airframe, BConvention
from .charpoly import GainStructure
from .errors import DesignInputError, InfeasibleDesign, StructureError
from .flown import ZOH_MARGIN_FLOOR, PhysicalSet, axis_options, member_poles
from .model import UncertaintySet, input_matrix
from .plant import FlownPlant, closed_loop_poles
from .spread import box_vertices, pole_spread
from .stacks import CascadeLimits
from .stockloop import StackLoop

__all__ = [
    "AXES",
    "DesignSpec",
    "AxisPlan",
    "Retention",
    "plan_axes",
    "retention_margins",
    "vertex_half_width",
    "vertex_box_ok",
    "physical_corners",
    "design_retention",
    "nominal_poles",
]

log = logging.getLogger(__name__)

AXES = ("roll", "pitch", "yaw")

#: Default desired poles of the case study (V-A): -2 +- 2i and -3, rad/s.
DEFAULT_DESIRED = (complex(-2, 2), complex(-2, -2), complex(-3, 0))
#: Relative tolerance for "a fixed gain already has the value retention needs".
_FIXED_MATCH_RTOL = 1e-9
#: Number of candidate values of a free residue pole on the band.
_BAND_POINTS = 7


@dataclass(frozen=True)
class DesignSpec:
    """What the designer asks for.

    Parameters
    ----------
    airframe : Airframe
        Constants of Table I (or a TOML file's).
    desired : tuple of complex
        Poles to retain, rad/s; complex ones in conjugate pairs, all in the open left half plane.
    gamma : float
        Gamma line sigma, rad/s: residue poles must lie left of it; it may not lie right
        of any desired pole.
    radius : float
        Retention radius rho, rad/s: retained poles must stay within it under the box and q.
    fixed : mapping of str to float
        Gains held at a value (e.g. ``{"k1": 0.005, "k2": 0.003}`` as in (20)).
    uncertainty : UncertaintySet
        Where q enters A(q) and its bounds.
    band_width, band_margin : float
        Residue poles are chosen in ``[gamma - band_width, gamma - band_margin]``, rad/s.
    convention : str
        The b convention of :meth:`Airframe.b`.
    structure : GainStructure
        Layout of K; pole retention supports the decoupled (9) (the default).
    plant : FlownPlant
        The plant designed for: the paper's (7)-(8) (``FlownPlant.ideal()``, the default here)
        or the flown plant with actuator lag, sampled control and delay, on which retention is
        exact and the certificate covers :attr:`physical` too.
    physical : PhysicalSet
        Physical uncertainty of the flown plant (inertia, arm, lag range); ignored for the
        ideal plant.
    limits : CascadeLimits, optional
        A flight stack's documented angle-P and rate-P ranges the nominal gains must map into
        (:mod:`mavquad.stacks`); None for no constraint.
    stack_loop : StackLoop, optional
        The loop a flight stack runs (:mod:`mavquad.stockloop`): the design then retains
        the desired poles in that loop, and its box, certificate and sampled check are the
        stack loop's (:mod:`mavquad.stackdesign`); None designs for :attr:`plant` alone.
    """

    airframe: Airframe
    desired: tuple[complex, ...] = DEFAULT_DESIRED
    gamma: float = -3.0
    radius: float = 0.1
    fixed: Mapping[str, float] = field(default_factory=dict)
    uncertainty: UncertaintySet = field(default_factory=UncertaintySet)
    band_width: float = 10.0
    band_margin: float = 0.5
    convention: BConvention = "arm_over_inertia"
    structure: GainStructure = field(default_factory=GainStructure.paper)
    plant: FlownPlant = field(default_factory=FlownPlant.ideal)
    physical: PhysicalSet = field(default_factory=PhysicalSet)
    limits: CascadeLimits | None = None
    stack_loop: StackLoop | None = None

    def __post_init__(self) -> None:
        des = [complex(d) for d in self.desired]
        object.__setattr__(self, "desired", tuple(des))
        if not des:
            raise DesignInputError("give at least one desired pole")
        if len(des) > 6:
            raise DesignInputError(f"{len(des)} desired poles for a 6th-order plant")
        for d in des:
            if not (np.isfinite(d.real) and np.isfinite(d.imag)):
                raise DesignInputError(f"desired pole {_fmt(d)} is not finite")
            if d.real >= 0:
                raise DesignInputError(f"desired pole {_fmt(d)} is not in the open left half "
                                       "plane (real part must be negative)")
        for d in des:
            if abs(d.imag) > 0:
                n_d = sum(1 for e in des if abs(e - d) < 1e-12)
                n_c = sum(1 for e in des if abs(e - d.conjugate()) < 1e-12)
                if n_d != n_c:
                    raise DesignInputError(f"desired pole {_fmt(d)} has no conjugate "
                                           f"{_fmt(d.conjugate())}; complex poles come in pairs")
        if not np.isfinite(self.gamma):
            raise DesignInputError(f"gamma line must be finite, got {self.gamma}")
        worst = max(des, key=lambda z: self.gamma - z.real)
        if self.gamma > worst.real:
            raise DesignInputError(f"gamma line {self.gamma:g} is right of desired pole "
                                   f"{_fmt(worst)}: residue poles would be allowed to be more "
                                   "dominant than the poles you retain")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise DesignInputError(f"radius must be positive, got {self.radius}")
        for a, b in itertools.combinations(des, 2):
            if abs(a - b) <= 2 * self.radius:
                raise DesignInputError(f"desired poles {_fmt(a)} and {_fmt(b)} are closer than "
                                       f"2 x radius = {2 * self.radius:g}; their disks overlap")
        for name, value in self.fixed.items():
            if name not in self.structure.names:
                raise DesignInputError(f"unknown gain {name!r} in --fix; gains are "
                                       f"{', '.join(self.structure.names)}")
            if not np.isfinite(value):
                raise DesignInputError(f"fixed gain {name}={value} is not finite")
        if self.airframe.angular_drag_nm_s and self.stack_loop is None:
            raise DesignInputError(
                f"airframe {self.airframe.name} has an angular damper "
                f"({self.airframe.angular_drag_nm_s:g} N m s/rad), which only a stack loop "
                "models: design with --stack px4, or set angular_drag_nm_s = 0")
        if self.stack_loop is not None and self.plant.is_ideal:
            raise DesignInputError("a stack loop design needs the flown plant (its actuator "
                                   "lag): not --plant ideal")
        if not (self.band_width > self.band_margin >= 0):
            raise DesignInputError("residue band needs band_width > band_margin >= 0")

    @property
    def b(self) -> NDArray[np.float64]:
        """Input gains (b1, b2, b3), 1/(kg m)."""
        return self.airframe.b(self.convention)

    @property
    def band(self) -> tuple[float, float]:
        """Real interval in which free residue poles are chosen, rad/s."""
        return (self.gamma - self.band_width, self.gamma - self.band_margin)

    @property
    def free_names(self) -> tuple[str, ...]:
        """Gains the design may choose, in structure order."""
        return tuple(n for n in self.structure.names if n not in self.fixed)


@dataclass(frozen=True)
class AxisPlan:
    """One axis: which desired poles it retains and its residue poles and gains."""

    axis: str
    retained: tuple[complex, ...]
    residues: tuple[complex, ...]
    k_angle: float
    k_rate: float


@dataclass(frozen=True)
class Retention:
    """A nominal design that retains the desired poles exactly."""

    plans: tuple[AxisPlan, ...]
    gains: dict[str, float]
    poles: NDArray[np.complex128]
    residues: NDArray[np.complex128]
    retention_error: float
    uniform_half_width: float
    objective: str


def _fmt(z: complex) -> str:
    if z.imag == 0:
        return f"{z.real:g}"
    sign = "+" if z.imag > 0 else "-"
    return f"{z.real:g}{sign}{abs(z.imag):g}i"


def _axis_layout(structure: GainStructure) -> list[tuple[str | None, str | None]]:
    """(angle gain, rate gain) names per axis; raises unless K is decoupled as in (9)."""
    out = []
    for i, row in enumerate(structure.layout):
        for c, name in enumerate(row):
            if name is not None and c not in (2 * i, 2 * i + 1):
                raise StructureError(
                    f"pole retention supports the decoupled K of (9); gain {name} couples "
                    f"{AXES[i]} to state {c + 1}")
        out.append((row[2 * i], row[2 * i + 1]))
    return out


def _gain_value(name: str | None, fixed: Mapping[str, float]) -> float | None:
    """Fixed value of an axis gain, 0 for a structural zero, None when free."""
    if name is None:
        return 0.0
    return fixed.get(name)


def _axis_options(axis: str, b: float, angle: float | None, rate: float | None,
                  retained: tuple[complex, ...], band: tuple[float, float]
                  ) -> tuple[list[tuple[complex, ...]], str]:
    """Candidate residue tuples for an axis retaining ``retained``; or ([], why)."""
    lo, hi = band
    grid = np.linspace(hi, lo, _BAND_POINTS)
    c0_fixed = None if angle is None else b * angle
    c1_fixed = None if rate is None else b * rate

    def check(roots: tuple[complex, complex]) -> bool:
        c1 = -(roots[0] + roots[1]).real
        c0 = (roots[0] * roots[1]).real
        ok1 = c1_fixed is None or abs(c1 - c1_fixed) <= _FIXED_MATCH_RTOL * max(abs(c1), 1.0)
        ok0 = c0_fixed is None or abs(c0 - c0_fixed) <= _FIXED_MATCH_RTOL * max(abs(c0), 1.0)
        return ok1 and ok0

    if len(retained) == 2:
        if check((retained[0], retained[1])):
            return [()], ""
        r0, r1 = retained
        need_rate = -(r0 + r1).real / b
        need_angle = (r0 * r1).real / b
        return [], (f"{axis} axis: fixed gains cannot retain {_fmt(r0)} and {_fmt(r1)} "
                    f"(they need k_angle={need_angle:.6g}, k_rate={need_rate:.6g})")
    if c0_fixed is not None and c1_fixed is not None:
        roots = tuple(complex(z) for z in np.roots([1.0, c1_fixed, c0_fixed]))
        if len(retained) == 1:
            d = retained[0]
            i = int(np.argmin([abs(z - d) for z in roots]))
            if abs(roots[i] - d) > 1e-9 * max(1.0, abs(d)):
                return [], (f"{axis} axis: fixed gains place poles at "
                            f"{', '.join(_fmt(complex(np.round(z, 4))) for z in roots)}, "
                            f"not at desired {_fmt(d)}")
            return [(roots[1 - i],)], ""
        return [roots], ""
    if len(retained) == 1:
        d = retained[0].real
        if c0_fixed is not None:
            return ([(complex(c0_fixed / d),)] if d != 0 else []), ""
        if c1_fixed is not None:
            return [(complex(-c1_fixed - d),)], ""
        return [(complex(r),) for r in grid], ""
    # no retained pole: two residues
    if c0_fixed is not None:
        return [(complex(r), complex(c0_fixed / r)) for r in grid], ""
    if c1_fixed is not None:
        return [(complex(r), complex(-c1_fixed - r)) for r in grid], ""
    return [(complex(r1), complex(r2)) for r1, r2 in itertools.combinations(grid, 2)], ""


def _assignments(desired: tuple[complex, ...]) -> list[tuple[tuple[complex, ...], ...]]:
    """Every way to share desired poles among the three axes (at most 2 per axis)."""
    groups: list[tuple[complex, ...]] = []
    used = [False] * len(desired)
    for i, d in enumerate(desired):
        if used[i]:
            continue
        used[i] = True
        if d.imag != 0:
            j = next(j for j, e in enumerate(desired)
                     if not used[j] and abs(e - d.conjugate()) < 1e-12)
            used[j] = True
            groups.append((d, desired[j]) if d.imag > 0 else (desired[j], d))
        else:
            groups.append((d,))
    out = set()
    for choice in itertools.product(range(3), repeat=len(groups)):
        per = [[] for _ in range(3)]  # type: list[list[complex]]
        for g, ax in zip(groups, choice, strict=True):
            per[ax].extend(g)
        if all(len(p) <= 2 for p in per):
            out.add(tuple(tuple(sorted(p, key=lambda z: (z.real, z.imag))) for p in per))
    return sorted(out, key=lambda a: [[(z.real, z.imag) for z in p] for p in a])


def _options(spec: DesignSpec, i: int, b: float, angle: float | None, rate: float | None,
             retained: tuple[complex, ...]
             ) -> tuple[list[tuple[float, float, tuple[complex, ...]]], str]:
    """(k_angle, k_rate, residues) options of axis ``i`` on the spec's plant, or why none."""
    if not spec.plant.is_ideal:
        grid = np.linspace(spec.band[1], spec.band[0], _BAND_POINTS)
        opts, why = axis_options(b, spec.plant, angle, rate, retained, grid)
        return opts, (f"{AXES[i]} axis: {why}" if why else "")
    residue_sets, why = _axis_options(AXES[i], b, angle, rate, retained, spec.band)
    out = []
    for residues in residue_sets:
        roots = (*retained, *residues)
        c1 = -sum(roots).real
        c0 = np.prod(roots).real
        out.append((float(c0 / b), float(c1 / b), residues))
    return out, why


def plan_axes(spec: DesignSpec) -> list[list[list[AxisPlan]]]:
    """For each feasible assignment, the candidate plans of each axis.

    Raises
    ------
    InfeasibleDesign
        When no assignment is feasible; the message names the axis and the pole that block it.
    """
    layout = _axis_layout(spec.structure)
    b = spec.b
    feasible = []
    reasons: list[str] = []
    for assignment in _assignments(spec.desired):
        per_axis = []
        why = ""
        for i, retained in enumerate(assignment):
            ang_name, rate_name = layout[i]
            angle = _gain_value(ang_name, spec.fixed)
            rate = _gain_value(rate_name, spec.fixed)
            options = _options(spec, i, float(b[i]), angle, rate, retained)
            why = options[1]
            plans = []
            for k_angle, k_rate, residues in options[0]:
                if any(z.real >= spec.gamma for z in residues):
                    bad = max(residues, key=lambda z: z.real)
                    why = (f"{AXES[i]} axis: residue pole {_fmt(complex(np.round(bad, 4)))} is "
                           f"not left of the gamma line {spec.gamma:g}"
                           + (" (set by fixed gains)" if len(options[0]) == 1 else ""))
                    continue
                if any(abs(z - d) <= spec.radius for z in residues for d in spec.desired):
                    why = f"{AXES[i]} axis: a residue pole falls inside a retention disk"
                    continue
                if spec.limits is not None:
                    bad_param = spec.limits.violation(i, k_angle, k_rate, spec.airframe)
                    if bad_param:
                        held = ", ".join(_fmt(z) for z in retained) or "no desired pole"
                        why = f"{AXES[i]} axis retaining {held}: {bad_param}"
                        continue
                plans.append(AxisPlan(AXES[i], retained, residues, k_angle, k_rate))
            if not plans:
                break
            per_axis.append(plans)
        if len(per_axis) == 3:
            feasible.append(per_axis)
        elif why:
            reasons.append(why)
    if not feasible:
        uniq = list(dict.fromkeys(reasons))
        raise InfeasibleDesign("no gains retain the desired poles with every residue pole left "
                               f"of gamma {spec.gamma:g}: " + "; ".join(uniq))
    return feasible


def _gains_from_plans(spec: DesignSpec, plans: Sequence[AxisPlan]) -> dict[str, float]:
    layout = _axis_layout(spec.structure)
    gains: dict[str, float] = {}
    for i, plan in enumerate(plans):
        ang_name, rate_name = layout[i]
        if ang_name is not None:
            gains[ang_name] = spec.fixed.get(ang_name, plan.k_angle)
        if rate_name is not None:
            gains[rate_name] = spec.fixed.get(rate_name, plan.k_rate)
    return gains


def retention_margins(poles: NDArray[np.complex128], desired: Sequence[complex]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per member: the largest distance of a retained pole from its desired pole, and the
    largest real part of the residue poles (rad/s).

    Each desired pole takes the nearest pole not yet taken, in the order given.
    """
    p = np.atleast_2d(poles)
    taken = np.zeros(p.shape, dtype=bool)
    shift = np.zeros(p.shape[0])
    rows = np.arange(p.shape[0])
    for d in desired:
        dist = np.where(taken, np.inf, np.abs(p - d))
        j = np.argmin(dist, axis=1)
        shift = np.maximum(shift, dist[rows, j])
        taken[rows, j] = True
    residue_re = np.where(taken, -np.inf, p.real).max(axis=1)
    return shift, residue_re


def vertex_box_ok(spec: DesignSpec, gains: Mapping[str, float],
                  half_widths: Mapping[str, float]) -> bool:
    """Do all vertices of box x q-set (and the q centre) meet the requirement?

    ``half_widths`` are relative to each gain's magnitude; fixed gains have none.
    A fast judge of a candidate box, not a certificate.
    """
    st = spec.structure
    centre = np.array([gains[n] for n in st.names])
    rel = np.array([0.0 if n in spec.fixed else half_widths.get(n, 0.0) for n in st.names])
    half = rel * np.abs(centre)
    qv = spec.uncertainty.vertices()
    qv = np.vstack([qv, [np.mean(spec.uncertainty.q_bounds, axis=1)]])
    verts = box_vertices(centre - half, centre + half)
    g = np.repeat(verts, qv.shape[0], axis=0)
    q = np.tile(qv, (verts.shape[0], 1))
    if spec.plant.is_ideal:
        poles = pole_spread(st, input_matrix(spec.b), g, spec.uncertainty, q)
        shift, res = retention_margins(poles, spec.desired)
        return bool(np.all(shift < spec.radius) and np.all(res < spec.gamma))
    corners = physical_corners(spec)
    n = g.shape[0]
    g = np.tile(g, (len(corners), 1))
    q = np.tile(q, (len(corners), 1))
    b = np.repeat(np.array([c[0] for c in corners]), n, axis=0)
    lam = np.repeat(np.array([c[1] for c in corners]), n, axis=0)
    poles = member_poles(st.layout, st.names, g, q, b, lam, spec.uncertainty.model)
    shift, res = retention_margins(poles, spec.desired)
    return bool(np.all(shift < spec.radius - ZOH_MARGIN_FLOOR)
                and np.all(res < spec.gamma - ZOH_MARGIN_FLOOR))


def physical_corners(spec: DesignSpec) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """(b, lambda) at the nominal vehicle and the joint corners of the physical set.

    The search's judge (and only it) uses these: every axis at once at the low or high end of
    b and of lambda. The certificate covers each axis independently.
    """
    bb = spec.physical.b_bounds(spec.airframe, spec.convention)
    lb = spec.physical.lam_bounds(spec.plant)
    nominal = (spec.b, np.full(3, 1.0 / spec.plant.equivalent_lag_s()))
    if spec.physical.is_point:
        return [nominal]
    return [nominal] + [(bb[:, i], lb[:, j]) for i in (0, 1) for j in (0, 1)]


#: More halvings than any bisection of doubles needs before its bracket stalls.
_MAX_HALVINGS = 1100


def vertex_half_width(spec: DesignSpec, gains: Mapping[str, float], *, upper: float = 0.5,
                      tol: float = 1e-3) -> float:
    """Largest uniform relative half-width that :func:`vertex_box_ok` accepts: ``upper`` if it
    accepts that, 0.0 if it refuses the nominal gains, else the lower end of a bisection of
    [0, ``upper``] stopped when the bracket is within ``tol`` of its upper end (relative; with
    ``tol = 0``, when it is one float wide)."""
    free = spec.free_names

    def ok(w: float) -> bool:
        return vertex_box_ok(spec, gains, dict.fromkeys(free, w))

    if not ok(0.0):
        return 0.0
    lo, hi = 0.0, upper
    if ok(hi):
        return hi
    # a double's bracket stalls (its midpoint is one of its ends) within about 1075 halvings
    # of [0, upper], so the bound is never what stops a bisection: only a broken one
    for _ in range(_MAX_HALVINGS):
        if hi - lo <= tol * hi:
            break
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):  # one float wide: no tighter bracket exists (tol = 0)
            break
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _score(spec: DesignSpec, plans: Sequence[AxisPlan]) -> tuple[float, float]:
    """(uniform half-width rounded to 0.1 %, residue margin from gamma capped at half the band).

    The second entry breaks ties: among equally wide boxes, residues at least half the
    band away from the gamma line are preferred, and among those the smallest gains (the
    candidates are visited from the gamma line outwards and only a strict gain replaces).
    """
    width = vertex_half_width(spec, _gains_from_plans(spec, plans))
    residues = [z for p in plans for z in p.residues]
    margin = min((spec.gamma - z.real for z in residues), default=spec.band_width)
    return (round(width, 3), min(margin, 0.5 * spec.band_width))


def nominal_poles(spec: DesignSpec, gains: Mapping[str, float]) -> NDArray[np.complex128]:
    """Closed-loop poles of the nominal vehicle with ``gains`` on the spec's plant, rad/s.

    Ideal plant: the 6 poles of (11). Flown plant: the exact poles of the sampled loop with the
    airframe's lag (9, plus 3 per period of delay).
    """
    st = spec.structure
    if spec.plant.is_ideal:
        return pole_spread(st, input_matrix(spec.b), [gains[n] for n in st.names])[0]
    k = st.matrix([gains[n] for n in st.names])
    return closed_loop_poles(k, spec.b, spec.plant, model=spec.uncertainty.model)[0]


def design_retention(spec: DesignSpec, progress: Callable[[str], None] | None = None
                     ) -> Retention:
    """Choose the assignment and residue poles that maximise the vertex-judged box.

    Coordinate search: for each feasible assignment, start every axis at its first
    candidate (residues at the end of the band nearest the gamma line: the candidates run
    from there outwards), then sweep the axes twice, each time keeping the candidate with
    the widest uniform box (ties go to the earlier candidate).
    """
    feasible = plan_axes(spec)
    # the residue search judges boxes on the nominal vehicle (cheap); the physical set is
    # judged when the box grows and certified at the end (mavquad.design)
    spec_search = dataclasses.replace(spec, physical=PhysicalSet())
    best: tuple[tuple[float, float], list[AxisPlan]] | None = None
    for n_assign, per_axis in enumerate(feasible, start=1):
        choice = [opts[0] for opts in per_axis]
        score = _score(spec_search, choice)
        for _sweep in range(2):
            for i, opts in enumerate(per_axis):
                if len(opts) == 1:
                    continue
                for cand in opts:
                    trial = list(choice)
                    trial[i] = cand
                    s = _score(spec_search, trial)
                    if s > score:
                        score, choice = s, trial
        if progress is not None:
            progress(f"assignment {n_assign}/{len(feasible)}: uniform half-width {score[0]:.4%}")
        if best is None or score > best[0]:
            best = (score, choice)
    assert best is not None
    plans = best[1]
    width = vertex_half_width(spec, _gains_from_plans(spec, plans))
    gains = _gains_from_plans(spec, plans)
    poles = nominal_poles(spec, gains)
    shift, _ = retention_margins(poles, spec.desired)
    taken = np.zeros(poles.size, dtype=bool)
    for d in spec.desired:
        j = int(np.argmin(np.where(taken, np.inf, np.abs(poles - d))))
        taken[j] = True
    residues = poles[~taken]
    objective = (f"widest uniform relative half-width of the free gains, judged on the "
                 f"vertices of box x q-set; residues chosen on {_BAND_POINTS} points of "
                 f"[{spec.band[0]:g}, {spec.band[1]:g}] rad/s")
    return Retention(tuple(plans), gains, poles, residues, float(shift[0]), width, objective)
