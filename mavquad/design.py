"""The robust design pipeline and its versioned document (``design.json``).

``run_design(spec)`` chains: nominal retention -> uniform box certified -> per-gain growth
judged on vertices -> back-off to 90 % -> final certificate -> sampled check (all vertices
and random members of box x q-set). ``design_to_dict`` / ``design_from_dict`` give and read the
``mavquad.design/2`` document the rest of the pipeline carries (``/1`` files still read).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .airframe import Airframe, airframe_from_mapping
from .boxgrow import BISECT_STEPS, grow_widths
from .certify import CertificateResult, certify_box
from .charpoly import GainStructure, closed_loop_polynomial
from .errors import DesignFileError, DesignInputError, InfeasibleDesign
from .flown import (
    ZOH_MARGIN_FLOOR,
    PhysicalSet,
    certified_statement,
    certify_flown_box,
    member_poles,
)
from .model import UncertaintySet, input_matrix
from .plant import FlownPlant
from .retention import (
    DesignSpec,
    Retention,
    design_retention,
    nominal_poles,
    retention_margins,
    vertex_box_ok,
    vertex_half_width,
)
from .spread import box_samples, box_vertices, pole_spread
from .stackdesign import (
    StackDesign,
    run_stack_design,
    stack_axis_poles,
    stack_nominal_poles,
    stack_statement,
)
from .stockloop import StackLoop, stack_loop_from_dict
from .version import __version__

__all__ = [
    "SCHEMA",
    "SampledCheck",
    "DesignResult",
    "run_design",
    "sampled_check",
    "certify_design_box",
    "design_to_dict",
    "design_from_dict",
    "design_hash",
    "certified_statement_of",
    "schema_note",
    "zoh_margin",
    "default_spec",
]

SCHEMA = "mavquad.design/2"
#: Older schemas still read: /1 designs were made for the paper's plant (no lag, no hold).
OLD_SCHEMAS = ("mavquad.design/1",)
#: Random members of box x q-set in the sampled check (the issue asks for >= 1e5).
DEFAULT_SAMPLES = 100_000
_BISECT_STEPS = BISECT_STEPS
#: The reported box is this fraction of the widest box the vertex judge accepts: a stated
#: safety margin that also keeps the certificate's boundary refinement short.
_BACK_OFF = 0.9
#: Further back-offs tried when the certificate refuses the backed-off box: 0.9^66 < 1e-3.
_BACK_OFF_TRIES = 66


@dataclass(frozen=True)
class SampledCheck:
    """Worst case over all vertices and random members of box x q-set."""

    vertices: int
    random: int
    seed: int
    worst_retained_shift: float
    worst_residue_real: float
    violations: int

    def to_dict(self) -> dict[str, Any]:
        """Mapping for design documents."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class DesignResult:
    """A certified robust design."""

    spec: DesignSpec
    retention: Retention
    box: dict[str, tuple[float, float]]
    uniform_half_width: float
    certificate: CertificateResult
    sampled: SampledCheck
    #: rad/s by which the certificate tightened radius and gamma for the hold (flown plant)
    zoh_margin: float = 0.0
    #: the stack loop's design (a spec with a stack loop): retuned gains, box, certificate
    stack: StackDesign | None = None

    @property
    def statement(self) -> str:
        """One line: what is certified."""
        return certified_statement_of(self.spec)

    @property
    def gains(self) -> dict[str, float]:
        """Nominal gains k1..k6 (on a stack loop: the retuned ones)."""
        return self.stack.gains if self.stack is not None else self.retention.gains

    def k_matrix(self) -> NDArray[np.float64]:
        """K (3x6) of the nominal gains."""
        st = self.spec.structure
        return st.matrix([self.gains[n] for n in st.names])


def _q_array(unc: UncertaintySet) -> NDArray[np.float64]:
    return np.asarray(unc.q_bounds, dtype=float)


def certify_design_box(spec: DesignSpec, gains: Mapping[str, float],
                       box: Mapping[str, tuple[float, float]], *,
                       margin: float = 0.0) -> CertificateResult:
    """Certify a box of the spec's free gains (with q and, on the flown plant, the physical
    set); ``margin`` (rad/s) tightens the radius and the gamma line (the hold's error)."""
    if not spec.plant.is_ideal:
        st = spec.structure
        return certify_flown_box(
            st.layout, st.names, box, gains,
            spec.physical.b_bounds(spec.airframe, spec.convention),
            spec.physical.lam_bounds(spec.plant), _q_array(spec.uncertainty),
            spec.uncertainty.model, spec.desired, spec.radius - margin, spec.gamma - margin,
            spec.b, np.full(3, 1.0 / spec.plant.equivalent_lag_s()))
    poly = closed_loop_polynomial(spec.structure, spec.b, uncertainty=spec.uncertainty.model,
                                  fixed=dict(spec.fixed))
    names = [str(g) for g in poly.gains]
    return certify_box(poly, [box[n][0] for n in names], [box[n][1] for n in names],
                       nominal=[gains[n] for n in names], desired=spec.desired,
                       radius=spec.radius - margin, gamma=spec.gamma - margin,
                       q_bounds=_q_array(spec.uncertainty), q_nominal=np.zeros(2)
                       if _contains_zero(spec.uncertainty) else None)


def _contains_zero(unc: UncertaintySet) -> bool:
    return all(lo <= 0 <= hi for lo, hi in unc.q_bounds)


def _box_from_widths(spec: DesignSpec, gains: Mapping[str, float],
                     widths: Mapping[str, float]) -> dict[str, tuple[float, float]]:
    box = {}
    for n in spec.structure.names:
        g = gains[n]
        w = 0.0 if n in spec.fixed else widths.get(n, 0.0) * abs(g)
        box[n] = (g - w, g + w)
    return box


def sampled_check(spec: DesignSpec, box: Mapping[str, tuple[float, float]], *,
                  samples: int = DEFAULT_SAMPLES, seed: int = 0) -> SampledCheck:
    """All vertices and ``samples`` random members of box x q-set, worst case reported.

    On the flown plant the members also draw each axis's b and lag from the physical set, and
    their poles are the exact ones of the sampled loop.
    """
    if not spec.plant.is_ideal:
        return _sampled_check_flown(spec, box, samples=samples, seed=seed)
    st = spec.structure
    lo = np.array([box[n][0] for n in st.names] + [b[0] for b in spec.uncertainty.q_bounds])
    hi = np.array([box[n][1] for n in st.names] + [b[1] for b in spec.uncertainty.q_bounds])
    rng = np.random.default_rng(seed)
    pts = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, samples, rng)])
    n_vert = pts.shape[0] - samples
    bmat = input_matrix(spec.b)
    worst = _Worst()
    for chunk in np.array_split(pts, max(1, pts.shape[0] // 50_000)):
        poles = pole_spread(st, bmat, chunk[:, :6], spec.uncertainty, chunk[:, 6:])
        worst.add(*retention_margins(poles, spec.desired), spec.radius, spec.gamma)
    return SampledCheck(n_vert, samples, seed, worst.shift, worst.residue_real, worst.violations)


@dataclass
class _Worst:
    """The worst retained shift and residue real part seen so far (rad/s), and how many
    members broke the requirement: a shift of at least the radius, or a residue at or right
    of gamma (the disks and the half-plane are open)."""

    shift: float = 0.0
    residue_real: float = -np.inf
    violations: int = 0

    def add(self, shift: NDArray[np.float64], residue_real: NDArray[np.float64],
            radius: float, gamma: float) -> None:
        self.shift = max(self.shift, float(shift.max()))
        self.residue_real = max(self.residue_real, float(residue_real.max()))
        self.violations += int(np.sum((shift >= radius) | (residue_real >= gamma)))


def _flown_members(spec: DesignSpec, box: Mapping[str, tuple[float, float]], samples: int,
                   rng: np.random.Generator) -> tuple[NDArray[np.float64], ...]:
    """Vertices (gains x q x joint physical corners) and random members of the flown set:
    (gains, q, b, lag_s) rows, and how many rows are vertices."""
    st = spec.structure
    glo = np.array([box[n][0] for n in st.names])
    ghi = np.array([box[n][1] for n in st.names])
    qb = _q_array(spec.uncertainty)
    gv = box_vertices(np.r_[glo, qb[:, 0]], np.r_[ghi, qb[:, 1]])
    lag_lo, lag_hi = spec.physical.lag_range(spec.plant)
    bb = spec.physical.b_bounds(spec.airframe, spec.convention)
    corners = [(spec.b, spec.plant.lag_s)] + [(bb[:, i], lag) for i in (0, 1)
                                               for lag in (lag_lo, lag_hi)]
    rows_g, rows_q, rows_b, rows_l = [], [], [], []
    for b, lag in corners:
        rows_g.append(gv[:, :6])
        rows_q.append(gv[:, 6:])
        rows_b.append(np.tile(b, (gv.shape[0], 1)))
        rows_l.append(np.full((gv.shape[0], 3), lag))
    n_vert = sum(r.shape[0] for r in rows_g)
    rows_g.append(rng.uniform(glo, ghi, (samples, 6)))
    rows_q.append(rng.uniform(qb[:, 0], qb[:, 1], (samples, 2)))
    rows_b.append(rng.uniform(bb[:, 0], bb[:, 1], (samples, 3)))
    rows_l.append(rng.uniform(lag_lo, lag_hi, (samples, 3)))
    return (np.vstack(rows_g), np.vstack(rows_q), np.vstack(rows_b), np.vstack(rows_l),
            np.array([n_vert]))


def _sampled_check_flown(spec: DesignSpec, box: Mapping[str, tuple[float, float]], *,
                         samples: int, seed: int, chunk: int = 20_000) -> SampledCheck:
    """:func:`sampled_check` on the flown plant, the members in chunks of about ``chunk``
    (the exact loop's matrices of 20,000 members take about 100 MB)."""
    st = spec.structure
    g, q, b, lag, nv = _flown_members(spec, box, samples, np.random.default_rng(seed))
    worst = _Worst()
    for idx in np.array_split(np.arange(g.shape[0]), max(1, g.shape[0] // chunk)):
        poles = member_poles(st.layout, st.names, g[idx], q[idx], b[idx], None,
                             spec.uncertainty.model, plant=spec.plant, lag_s=lag[idx],
                             exact=True)
        worst.add(*retention_margins(poles, spec.desired), spec.radius, spec.gamma)
    return SampledCheck(int(nv[0]), samples, seed, worst.shift, worst.residue_real,
                        worst.violations)


def zoh_margin(spec: DesignSpec, box: Mapping[str, tuple[float, float]], *,
               samples: int = 2000, seed: int = 1) -> float:
    """Largest distance (rad/s) between a pole of the exact sampled loop near the requirement
    (within 3 radii of a desired pole, or right of gamma - 1) and the nearest pole of the
    continuous equivalent, over the flown set's vertices and ``samples`` random members; the
    certificate's margin is 1.5 x that, at least :data:`ZOH_MARGIN_FLOOR`."""
    st = spec.structure
    g, q, b, lag, _ = _flown_members(spec, box, samples, np.random.default_rng(seed))
    exact = member_poles(st.layout, st.names, g, q, b, None, spec.uncertainty.model,
                         plant=spec.plant, lag_s=lag, exact=True)
    lam = 1.0 / (lag + spec.plant.equivalent_lag_s(0.0))
    equiv = member_poles(st.layout, st.names, g, q, b, lam, spec.uncertainty.model)
    near = _near_the_requirement(exact, spec.desired, spec.radius, spec.gamma)
    dist = np.min(np.abs(exact[:, :, None] - equiv[:, None, :]), axis=2)
    worst = float(np.max(np.where(near, dist, 0.0)))
    return max(ZOH_MARGIN_FLOOR, 1.5 * worst)


def _near_the_requirement(poles: NDArray[np.complex128], desired: Sequence[complex],
                         radius: float, gamma: float) -> NDArray[np.bool_]:
    """Which poles (m, n) the hold's error matters for: within 3 radii of a desired pole, or
    right of ``gamma - 1`` (rad/s; both bounds strict)."""
    des = np.asarray(desired, dtype=complex)
    dist = np.min(np.abs(poles[:, :, None] - des[None, None, :]), axis=2)
    return (dist < 3 * radius) | (poles.real > gamma - 1.0)


def _certified_uniform_width(spec: DesignSpec, gains: Mapping[str, float],
                            judged: float) -> float:
    """The uniform relative half-width of the free gains that the certificate passes.

    ``judged`` (the width the vertex judge accepts) when the certificate passes it, else
    the largest passing width of a bisection of [0, judged] in :data:`_BISECT_STEPS` halvings
    (to ``judged / 2**14``; 0.0 when none passes).
    """
    free = spec.free_names

    def passes(w: float) -> bool:
        return certify_design_box(spec, gains,
                                  _box_from_widths(spec, gains, dict.fromkeys(free, w))).passed

    if passes(judged):
        return judged
    lo_w, hi_w = 0.0, judged
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo_w + hi_w)
        lo_w, hi_w = (mid, hi_w) if passes(mid) else (lo_w, mid)
    return lo_w


def _back_off_and_certify(spec: DesignSpec, gains: Mapping[str, float],
                         widths: Mapping[str, float], margin: float = 0.0
                         ) -> tuple[dict[str, tuple[float, float]], CertificateResult]:
    """Certify the box of relative half-widths ``widths``, shrinking it by :data:`_BACK_OFF`
    until the certificate (disks tightened by ``margin``, rad/s) passes, at most
    :data:`_BACK_OFF_TRIES` times (down to 0.9^66 < 1e-3 of ``widths``).

    Returns the box and its certificate: the first box that passed, or the last one tried
    with the failed certificate. When ``margin`` is not below the spec's radius the tightened
    disks are empty, no box can pass, and the box is returned unshrunk with that reason.
    """
    box = _box_from_widths(spec, gains, widths)
    cert = certify_design_box(spec, gains, box, margin=margin)
    if not cert.passed and margin >= spec.radius:
        return box, replace(cert, reason=(
            f"the hold margin {margin:.4g} rad/s (the continuous equivalent against the exact "
            f"sampled loop) is not below the radius {spec.radius:g}: no box can be certified "
            f"for these poles on this plant"))
    factor = 1.0
    for _ in range(_BACK_OFF_TRIES):
        if cert.passed:
            break
        factor *= _BACK_OFF
        box = _box_from_widths(spec, gains, {n: factor * w for n, w in widths.items()})
        cert = certify_design_box(spec, gains, box, margin=margin)
    return box, cert


def run_design(spec: DesignSpec, *, samples: int = DEFAULT_SAMPLES, seed: int = 0,
               progress: Callable[[str], None] | None = None) -> DesignResult:
    """Design, certify and check a robust box of gains for ``spec``.

    Raises
    ------
    InfeasibleDesign
        No gains retain the desired poles with every residue pole left of gamma, or no
        box of positive width can be certified around the nominal gains.
    """
    say = progress or (lambda _msg: None)
    say("retention: choosing the axis assignment and residue poles")
    ret = design_retention(spec, progress=say)
    if spec.stack_loop is not None:
        sd = run_stack_design(spec, ret, samples=samples, seed=seed, progress=say)
        return DesignResult(spec, ret, sd.box, sd.uniform_half_width, sd.certificate,
                            SampledCheck(*sd.sampled), 0.0, sd)
    gains = ret.gains
    free = spec.free_names
    # 1. uniform box, certified (on the flown plant: judged; certified at the end)
    w_u = ret.uniform_half_width
    flown = not spec.plant.is_ideal
    if flown:
        w_u = vertex_half_width(spec, gains)
        if w_u <= 0:
            raise InfeasibleDesign(
                "the nominal gains retain the poles on the flown plant, but a corner of the "
                "physical set (inertia, arm, lag) with q moves a retained pole out of the "
                "radius or a residue across gamma: shrink the uncertainty")
    else:
        w_u = _certified_uniform_width(spec, gains, w_u)
    if w_u <= 0:
        raise InfeasibleDesign("the nominal design retains the poles but no box of positive "
                               "width could be certified around it")
    say(f"uniform box {'judged' if flown else 'certified'} at +-{w_u:.4%} of each free gain")
    # 2. grow each gain in turn, judged on vertices
    widths = grow_widths(free, w_u, lambda w: vertex_box_ok(spec, gains, w), say)
    # 3. back off by a stated safety factor, certify; shrink further until it passes
    widths = {n: _BACK_OFF * w for n, w in widths.items()}
    box = _box_from_widths(spec, gains, widths)
    margin = zoh_margin(spec, box) if flown else 0.0
    if flown:
        say(f"continuous equivalent vs exact sampled loop: margin {margin:.4f} rad/s")
    box, cert = _back_off_and_certify(spec, gains, widths, margin)
    say(f"certificate: {'passed' if cert.passed else 'FAILED: ' + cert.reason} "
        f"({cert.segments} boundary segments)")
    say(f"sampled check: all vertices and {samples} random members of box x q-set")
    check = sampled_check(spec, box, samples=samples, seed=seed)
    return DesignResult(spec, ret, box, w_u, cert, check, margin)


#: Default physical set of a flown-plant design (``mavquad design``, the demo): each inertia
#: within +-1 %, actuator lag in [18, 22] ms around the airframe's 20 ms, gyroscopic |q| <= 0.6
#: (the paper's (25)); measured: the default design certifies +-0.64 % on the free gains with
#: it, and +-2 % inertia with a [15, 25] ms lag is infeasible at the radius 0.1 (docs/design.md).
DEFAULT_INERTIA_REL = 0.01
DEFAULT_LAG_SPREAD_S = 0.002


def default_spec(airframe: Airframe, *, plant: str = "flown", lag_s: float | None = None,
                 rate_hz: float = 250.0, delay_periods: int = 0,
                 inertia_rel: float | None = None, arm_rel: float = 0.0,
                 lag_range_s: tuple[float, float] | None = None, **spec_args: Any) -> DesignSpec:
    """The DesignSpec ``mavquad design`` makes: flown plant and physical set by default.

    Parameters
    ----------
    airframe : Airframe
        The vehicle; its ``actuator_tau_s`` is the default lag, s.
    plant : {"flown", "ideal"}
        Design for the flown plant (lag, hold, delay) or the paper's (7)-(8).
    lag_s, rate_hz, delay_periods : float, float, int
        Flown plant: actuator lag (s; default the airframe's), control rate (Hz), delay
        (control periods).
    inertia_rel, arm_rel : float
        Physical set: inertia and arm within +- these fractions (default 1 %, 0).
    lag_range_s : (float, float), optional
        Physical set: the lag range, s (default the lag +- 2 ms).
    spec_args : dict
        Passed to :class:`mavquad.retention.DesignSpec` (desired, gamma, radius, fixed,
        uncertainty, ...). On the flown plant the default uncertainty is the gyroscopic
        coupling with the paper's bounds (25).
    """
    if plant == "ideal":
        return DesignSpec(airframe, **spec_args)
    if plant != "flown":
        raise DesignInputError(f"unknown plant {plant!r}; use 'flown' or 'ideal'")
    lag = airframe.actuator_tau_s if lag_s is None else lag_s
    fp = FlownPlant(lag, rate_hz, delay_periods)
    if lag_range_s is None:
        lag_range_s = (max(lag - DEFAULT_LAG_SPREAD_S, 1e-4), lag + DEFAULT_LAG_SPREAD_S) \
            if lag > 0 else None
    phys = PhysicalSet(DEFAULT_INERTIA_REL if inertia_rel is None else inertia_rel, arm_rel,
                       lag_range_s)
    spec_args.setdefault("uncertainty", UncertaintySet("gyro"))
    return DesignSpec(airframe, plant=fp, physical=phys, **spec_args)


def _pole_list(poles: Any) -> list[list[float]]:
    return [[float(np.real(z)), float(np.imag(z))] for z in np.asarray(poles, dtype=complex)]


def certified_statement_of(spec: DesignSpec) -> str:
    """One line saying what a design of ``spec`` certifies, in physical units."""
    if spec.stack_loop is not None:
        return stack_statement(spec)
    q_bound = float(np.max(np.abs(_q_array(spec.uncertainty))))
    if spec.plant.is_ideal:
        return (f"retained poles within {spec.radius:g} and residues left of {spec.gamma:g} "
                f"rad/s for every gain in the box and |q| <= {q_bound:g} 1/s "
                f"({spec.uncertainty.model} A(q)), on the paper's plant (7)-(8): no actuator "
                "lag, continuous control")
    return certified_statement(spec.radius, spec.gamma, spec.physical, spec.plant, q_bound,
                               spec.airframe)


def design_to_dict(res: DesignResult) -> dict[str, Any]:
    """The ``mavquad.design/2`` document of a design."""
    spec = res.spec
    st = spec.structure
    k = res.k_matrix()
    return {
        "schema": SCHEMA,
        "tool_version": __version__,
        "airframe": spec.airframe.to_dict(),
        "b_convention": spec.convention,
        "b": [float(v) for v in spec.b],
        "structure": [list(r) for r in st.layout],
        "K": k.tolist(),
        "gains": {n: float(res.gains[n]) for n in st.names},
        "fixed": {n: float(v) for n, v in spec.fixed.items()},
        "box": {n: [float(res.box[n][0]), float(res.box[n][1])] for n in st.names},
        "desired_poles": _pole_list(spec.desired),
        **_poles_entries(res),
        "gamma": spec.gamma,
        "radius": spec.radius,
        "residue_band": list(spec.band),
        "uncertainty": spec.uncertainty.to_dict(),
        "plant": {"model": "ideal" if spec.plant.is_ideal else "flown",
                  **spec.plant.to_dict()},
        "physical": spec.physical.to_dict(),
        "stack_limits": None if spec.limits is None else spec.limits.stack,
        "stack_loop": None if spec.stack_loop is None else spec.stack_loop.to_dict(),
        "certified": res.statement,
        "objective": res.retention.objective,
        "certificate": {
            **res.certificate.to_dict(),
            "uniform_half_width": res.uniform_half_width,
            "zoh_margin": res.zoh_margin,
            "sampled": res.sampled.to_dict(),
        },
    }


def _poles_entries(res: DesignResult) -> dict[str, Any]:
    """The document's poles: the stack loop's where the design has one (with the
    equivalent's beside, as ``equivalent``), else the plant's."""
    ret = res.retention
    plans = [{"axis": p.axis, "retained": _pole_list(p.retained),
              "residues": _pole_list(p.residues)} for p in ret.plans]
    if res.stack is None:
        return {"poles": _pole_list(ret.poles), "residue_poles": _pole_list(ret.residues),
                "retention_error": ret.retention_error, "axes": plans}
    spec = res.spec
    axes: list[dict[str, Any]] = []
    err = 0.0
    residues: list[complex] = []
    for i, plan in enumerate(ret.plans):
        p = stack_axis_poles(spec, res.gains, i)
        held = []
        for d in plan.retained:
            j = int(np.argmin(np.abs(p - d)))
            err = max(err, float(abs(p[j] - d)))
            held.append(j)
        rest = [complex(z) for j, z in enumerate(p) if j not in held]
        residues += rest
        axes.append({"axis": plan.axis, "retained": _pole_list(plan.retained),
                     "residues": _pole_list(rest)})
    return {"poles": _pole_list(res.stack.poles),
            "residue_poles": _pole_list(sorted(residues, key=lambda z: (z.real, z.imag))),
            "retention_error": err, "axes": axes,
            "equivalent": {"gains": {n: float(v) for n, v in ret.gains.items()},
                           "poles": _pole_list(ret.poles), "axes": plans}}


def design_hash(doc: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a design document (hex)."""
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()


_REQUIRED = ("airframe", "b", "K", "gains", "box", "desired_poles", "poles", "gamma", "radius",
             "uncertainty", "certificate")


@dataclass(frozen=True)
class LoadedDesign:
    """A design document read back, with the pieces typed."""

    doc: dict[str, Any]
    airframe: Airframe
    structure: GainStructure
    k: NDArray[np.float64]
    gains: dict[str, float]
    box: dict[str, tuple[float, float]]
    desired: tuple[complex, ...]
    gamma: float
    radius: float
    uncertainty: UncertaintySet
    plant: FlownPlant = FlownPlant.ideal()
    physical: PhysicalSet = PhysicalSet()
    #: the stack loop the design was made for (None: the plant alone)
    stack_loop: StackLoop | None = None

    def spec(self) -> DesignSpec:
        """The DesignSpec this document was made from."""
        return DesignSpec(self.airframe, self.desired, self.gamma, self.radius,
                          dict(self.doc.get("fixed", {})), self.uncertainty,
                          convention=self.doc.get("b_convention", "arm_over_inertia"),
                          structure=self.structure, plant=self.plant, physical=self.physical,
                          stack_loop=self.stack_loop)


def design_from_dict(doc: Any, *, source: str = "design", verify_claims: bool = True
                     ) -> LoadedDesign:
    """Validate and type a ``mavquad.design/2`` (or ``/1``) document.

    Parameters
    ----------
    doc : dict
        The parsed JSON document.
    source : str
        What to call it in errors (a path).
    verify_claims : bool
        Refuse a document whose ``K`` is not its gains, or whose gains do not give, on its
        own plant, the desired poles it claims (to :data:`CLAIM_TOLERANCE_REL` of its radius):
        every check of a flight judges against the claimed poles. False only reads it.

    Raises
    ------
    DesignFileError
        Unknown schema, missing keys or malformed values (the message names the key), or
        claims its numbers contradict (the message names the pole and the distance).
    """
    if not isinstance(doc, dict):
        raise DesignFileError(f"{source}: a design document is a JSON object")
    schema = doc.get("schema")
    if schema != SCHEMA and schema not in OLD_SCHEMAS:
        raise DesignFileError(f"{source}: unknown design schema {schema!r}; this tool reads "
                              f"{', '.join(repr(x) for x in (SCHEMA, *OLD_SCHEMAS))}")
    for key in _REQUIRED:
        if key not in doc:
            raise DesignFileError(f"{source}: missing key {key!r}")
    try:
        af = airframe_from_mapping(doc["airframe"], source=f"{source}: airframe")
        layout = tuple(tuple(e for e in row) for row in doc.get("structure",
                                                                 GainStructure.paper().layout))
        st = GainStructure(layout)
        k = np.asarray(doc["K"], dtype=float)
        if k.shape != (3, 6) or not np.all(np.isfinite(k)):
            raise DesignFileError(f"{source}: K must be a finite 3x6 matrix")
        gains = {n: float(doc["gains"][n]) for n in st.names}
        box = {n: (float(doc["box"][n][0]), float(doc["box"][n][1])) for n in st.names}
        desired = tuple(complex(float(p[0]), float(p[1])) for p in doc["desired_poles"])
        unc_doc = doc["uncertainty"]
        qb = tuple((float(a), float(b)) for a, b in unc_doc["q_bounds"])
        unc = UncertaintySet(unc_doc["model"], (qb[0], qb[1]))
        gamma, radius = float(doc["gamma"]), float(doc["radius"])
        plant_doc = doc.get("plant") or {"lag_s": 0.0, "rate_hz": 0.0, "delay_periods": 0}
        plant = FlownPlant(float(plant_doc["lag_s"]), float(plant_doc["rate_hz"]),
                           int(plant_doc["delay_periods"]))
        phys_doc = doc.get("physical") or {}
        lag_rng = phys_doc.get("lag_s")
        physical = PhysicalSet(float(phys_doc.get("inertia_rel", 0.0)),
                               float(phys_doc.get("arm_rel", 0.0)),
                               None if lag_rng is None else (float(lag_rng[0]),
                                                             float(lag_rng[1])))
        stack_loop = None if doc.get("stack_loop") is None else stack_loop_from_dict(
            doc["stack_loop"], source=source)
    except DesignFileError:
        raise
    except DesignInputError as exc:
        raise DesignFileError(str(exc)) from None
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DesignFileError(f"{source}: malformed design document ({type(exc).__name__}: "
                              f"{exc})") from None
    for n, (lo, hi) in box.items():
        if not lo <= gains[n] <= hi:
            raise DesignFileError(f"{source}: gain {n}={gains[n]} lies outside its box "
                                  f"[{lo}, {hi}]")
    loaded = LoadedDesign(doc, af, st, k, gains, box, desired, gamma, radius, unc, plant,
                          physical, stack_loop)
    if verify_claims:
        _check_claims(loaded, source)
    return loaded


#: How far a document's gains may place a pole from a desired pole it claims, rad/s, as a
#: fraction of its retention radius: a design retains its poles exactly (to ~1e-9 rad/s), so
#: anything near this is a document that was edited after it was made.
CLAIM_TOLERANCE_REL = 1e-3


def _check_claims(design: LoadedDesign, source: str) -> None:
    """Refuse a document whose numbers contradict each other: K not its gains, or gains that do
    not give the desired poles it claims (each check of a flight judges against those)."""
    st = design.structure
    k_gains = st.matrix([design.gains[n] for n in st.names])
    if not np.allclose(design.k, k_gains, rtol=1e-9, atol=0.0):
        raise DesignFileError(f"{source}: K is not the matrix of its gains k1..k6 (the "
                              "document was edited after it was made): remake it with "
                              "`mavquad design`")
    try:
        spec = design.spec()
        poles = (nominal_poles(spec, design.gains) if spec.stack_loop is None
                 else stack_nominal_poles(spec, design.gains))
    except (DesignInputError, ValueError) as exc:
        raise DesignFileError(f"{source}: its specification is invalid ({exc})") from None
    tol = CLAIM_TOLERANCE_REL * design.radius
    claimed = list(design.desired)
    for entry in design.doc.get("axes") or []:
        for p in entry.get("retained") or []:
            z = complex(float(p[0]), float(p[1]))
            if not any(abs(z - d) <= tol for d in design.desired):
                raise DesignFileError(
                    f"{source}: axis {entry.get('axis')} claims to retain {_fmt_pole(z)}, "
                    "which is not among its desired poles")
    taken = np.zeros(poles.size, dtype=bool)
    for d in claimed:
        dist = np.where(taken, np.inf, np.abs(poles - d))
        j = int(np.argmin(dist))
        if dist[j] > tol:
            raise DesignFileError(
                f"{source}: its gains do not give the desired pole {_fmt_pole(d)} it claims: "
                f"the nearest closed-loop pole of its K on its plant is {_fmt_pole(poles[j])}, "
                f"{dist[j]:.3g} rad/s away (tolerance {tol:.2g}); the document was edited "
                "after it was made: remake it with `mavquad design`")
        taken[j] = True


def _fmt_pole(z: complex) -> str:
    return f"{z.real:.4g}{z.imag:+.4g}i" if z.imag else f"{z.real:.4g}"


def schema_note(design: LoadedDesign) -> str:
    """A one-line note for a design read from an older schema ("" for the current one)."""
    if design.doc.get("schema") == "mavquad.design/1":
        return ("note: this is a mavquad.design/1 file, designed and certified for the paper's "
                "plant (no actuator lag, continuous control); remake it with `mavquad design` "
                "to certify the flown plant")
    return ""
