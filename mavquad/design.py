"""The robust design pipeline and its versioned document (``design.json``).

``run_design(spec)`` chains: nominal retention -> uniform box certified -> per-gain growth
judged on vertices -> back-off to 90 % -> final certificate -> sampled check (all vertices
and random members of box x q-set). ``design_to_dict`` / ``design_from_dict`` give and read the
``mavquad.design/1`` document the rest of the pipeline carries.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import __version__
from .airframe import Airframe, airframe_from_mapping
from .certify import CertificateResult, certify_box
from .charpoly import GainStructure, closed_loop_polynomial
from .errors import DesignFileError, InfeasibleDesign
from .model import UncertaintySet, input_matrix
from .retention import (
    DesignSpec,
    Retention,
    design_retention,
    retention_margins,
    vertex_box_ok,
)
from .spread import box_samples, box_vertices, pole_spread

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
]

SCHEMA = "mavquad.design/1"
#: Random members of box x q-set in the sampled check (the issue asks for >= 1e5).
DEFAULT_SAMPLES = 100_000
#: Largest relative half-width a single gain may grow to.
_GROW_CAP = 0.5
_BISECT_STEPS = 14
#: The reported box is this fraction of the widest box the vertex judge accepts: a stated
#: safety margin that also keeps the certificate's boundary refinement short.
_BACK_OFF = 0.9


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

    @property
    def gains(self) -> dict[str, float]:
        """Nominal gains k1..k6."""
        return self.retention.gains

    def k_matrix(self) -> NDArray[np.float64]:
        """K (3x6) of the nominal gains."""
        st = self.spec.structure
        return st.matrix([self.gains[n] for n in st.names])


def _q_array(unc: UncertaintySet) -> NDArray[np.float64]:
    return np.asarray(unc.q_bounds, dtype=float)


def certify_design_box(spec: DesignSpec, gains: Mapping[str, float],
                       box: Mapping[str, tuple[float, float]]) -> CertificateResult:
    """Run :func:`mavquad.certify.certify_box` on a box of the spec's free gains."""
    poly = closed_loop_polynomial(spec.structure, spec.b, uncertainty=spec.uncertainty.model,
                                  fixed=dict(spec.fixed))
    names = [str(g) for g in poly.gains]
    return certify_box(poly, [box[n][0] for n in names], [box[n][1] for n in names],
                       nominal=[gains[n] for n in names], desired=spec.desired,
                       radius=spec.radius, gamma=spec.gamma,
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
    """All vertices and ``samples`` random members of box x q-set, worst case reported."""
    st = spec.structure
    lo = np.array([box[n][0] for n in st.names] + [b[0] for b in spec.uncertainty.q_bounds])
    hi = np.array([box[n][1] for n in st.names] + [b[1] for b in spec.uncertainty.q_bounds])
    rng = np.random.default_rng(seed)
    pts = np.vstack([box_vertices(lo, hi), box_samples(lo, hi, samples, rng)])
    n_vert = pts.shape[0] - samples
    bmat = input_matrix(spec.b)
    worst_shift, worst_res, bad = 0.0, -np.inf, 0
    for chunk in np.array_split(pts, max(1, pts.shape[0] // 50_000)):
        poles = pole_spread(st, bmat, chunk[:, :6], spec.uncertainty, chunk[:, 6:])
        shift, res = retention_margins(poles, spec.desired)
        worst_shift = max(worst_shift, float(shift.max()))
        worst_res = max(worst_res, float(res.max()))
        bad += int(np.sum((shift >= spec.radius) | (res >= spec.gamma)))
    return SampledCheck(n_vert, samples, seed, worst_shift, worst_res, bad)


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
    gains = ret.gains
    free = spec.free_names
    # 1. uniform box, certified
    w_u = ret.uniform_half_width
    cert = certify_design_box(spec, gains, _box_from_widths(spec, gains, dict.fromkeys(free, w_u)))
    if not cert.passed:
        lo_w, hi_w = 0.0, w_u
        for _ in range(_BISECT_STEPS):
            mid = 0.5 * (lo_w + hi_w)
            c = certify_design_box(spec, gains, _box_from_widths(spec, gains,
                                                                 dict.fromkeys(free, mid)))
            lo_w, hi_w = (mid, hi_w) if c.passed else (lo_w, mid)
        w_u = lo_w
    if w_u <= 0:
        raise InfeasibleDesign("the nominal design retains the poles but no box of positive "
                               "width could be certified around it")
    say(f"uniform box certified at +-{w_u:.4%} of each free gain")
    # 2. grow each gain in turn, judged on vertices
    widths = dict.fromkeys(free, w_u)
    for name in free:
        lo_w, hi_w = widths[name], _GROW_CAP
        if vertex_box_ok(spec, gains, {**widths, name: hi_w}):
            lo_w = hi_w
        else:
            for _ in range(_BISECT_STEPS):
                mid = 0.5 * (lo_w + hi_w)
                lo_w, hi_w = ((mid, hi_w) if vertex_box_ok(spec, gains, {**widths, name: mid})
                              else (lo_w, mid))
        widths[name] = lo_w
        say(f"grew {name} to +-{widths[name]:.4%}")
    # 3. back off by a stated safety factor, certify; shrink further until it passes
    widths = {n: _BACK_OFF * w for n, w in widths.items()}
    box = _box_from_widths(spec, gains, widths)
    cert = certify_design_box(spec, gains, box)
    factor = 1.0
    while not cert.passed and factor > 1e-3:
        factor *= _BACK_OFF
        box = _box_from_widths(spec, gains, {n: factor * w for n, w in widths.items()})
        cert = certify_design_box(spec, gains, box)
    say(f"certificate: {'passed' if cert.passed else 'FAILED: ' + cert.reason} "
        f"({cert.segments} boundary segments)")
    say(f"sampled check: all vertices and {samples} random members of box x q-set")
    check = sampled_check(spec, box, samples=samples, seed=seed)
    return DesignResult(spec, ret, box, w_u, cert, check)


def _pole_list(poles: Any) -> list[list[float]]:
    return [[float(np.real(z)), float(np.imag(z))] for z in np.asarray(poles, dtype=complex)]


def design_to_dict(res: DesignResult) -> dict[str, Any]:
    """The ``mavquad.design/1`` document of a design."""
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
        "poles": _pole_list(res.retention.poles),
        "residue_poles": _pole_list(res.retention.residues),
        "retention_error": res.retention.retention_error,
        "axes": [{"axis": p.axis, "retained": _pole_list(p.retained),
                  "residues": _pole_list(p.residues)} for p in res.retention.plans],
        "gamma": spec.gamma,
        "radius": spec.radius,
        "residue_band": list(spec.band),
        "uncertainty": spec.uncertainty.to_dict(),
        "objective": res.retention.objective,
        "certificate": {
            **res.certificate.to_dict(),
            "uniform_half_width": res.uniform_half_width,
            "sampled": res.sampled.to_dict(),
        },
    }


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

    def spec(self) -> DesignSpec:
        """The DesignSpec this document was made from."""
        return DesignSpec(self.airframe, self.desired, self.gamma, self.radius,
                          dict(self.doc.get("fixed", {})), self.uncertainty,
                          convention=self.doc.get("b_convention", "arm_over_inertia"),
                          structure=self.structure)


def design_from_dict(doc: Any, *, source: str = "design") -> LoadedDesign:
    """Validate and type a ``mavquad.design/1`` document.

    Raises
    ------
    DesignFileError
        Unknown schema, missing keys or malformed values; the message names the key.
    """
    if not isinstance(doc, dict):
        raise DesignFileError(f"{source}: a design document is a JSON object")
    schema = doc.get("schema")
    if schema != SCHEMA:
        raise DesignFileError(f"{source}: unknown design schema {schema!r}; this tool reads "
                              f"{SCHEMA!r}")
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
    except DesignFileError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DesignFileError(f"{source}: malformed design document ({type(exc).__name__}: "
                              f"{exc})") from None
    for n, (lo, hi) in box.items():
        if not lo <= gains[n] <= hi:
            raise DesignFileError(f"{source}: gain {n}={gains[n]} lies outside its box "
                                  f"[{lo}, {hi}]")
    return LoadedDesign(doc, af, st, k, gains, box, desired, gamma, radius, unc)
