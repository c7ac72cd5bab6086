"""Tests written against the mutants of ``mavquad/design.py``'s document layer (#17, ``make
mutate MODULE=mavquad/design.py``): reading a design document back (every typed piece
against the JSON as the json module reads it), each refusal and its message, the hash as
its definition states it (SHA-256 of the canonical JSON), the old schema's defaults and
note. The document is the repository's reference design, ``logs/design-px4.json``.

Then running a design: ``run_design`` and what it calls (``certify_design_box``,
``sampled_check``, ``zoh_margin``, the flown members, ``design_to_dict``, ``default_spec``)
on small specs that design in 0.2-1 s (b = 1 on every axis, roll and pitch held by fixed
gains, yaw free); every reference computed here (see the section's comment below).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
import scipy.linalg

import mavquad
from mavquad.airframe import Airframe
from mavquad.design import (
    _BACK_OFF,
    _BACK_OFF_TRIES,
    DesignResult,
    _back_off_and_certify,
    _certified_uniform_width,
    _near_the_requirement,
    _sampled_check_flown,
    _Worst,
    certified_statement_of,
    certify_design_box,
    default_spec,
    design_from_dict,
    design_hash,
    design_to_dict,
    run_design,
    sampled_check,
    schema_note,
    zoh_margin,
)
from mavquad.errors import DesignFileError, DesignInputError, InfeasibleDesign
from mavquad.flown import PhysicalSet, axis_options
from mavquad.model import UncertaintySet
from mavquad.plant import FlownPlant
from mavquad.retention import DesignSpec
from mavquad.stacks import STACK_LIMITS

DOC: dict[str, Any] = json.loads(
    (Path(__file__).resolve().parents[1] / "logs" / "design-px4.json").read_text())


def _doc() -> dict[str, Any]:
    return copy.deepcopy(DOC)


def test_every_piece_is_read_as_written() -> None:
    d = design_from_dict(_doc())
    assert d.doc == DOC
    np.testing.assert_array_equal(d.k, np.array(DOC["K"]))
    assert d.k.dtype == np.float64
    assert d.gains == DOC["gains"]
    assert d.box == {n: (lo, hi) for n, (lo, hi) in DOC["box"].items()}
    assert d.desired == tuple(complex(re, im) for re, im in DOC["desired_poles"])
    assert (d.gamma, d.radius) == (DOC["gamma"], DOC["radius"])
    assert d.uncertainty.model == DOC["uncertainty"]["model"]
    assert d.uncertainty.q_bounds == tuple(tuple(b) for b in DOC["uncertainty"]["q_bounds"])
    assert d.structure.layout == tuple(tuple(r) for r in DOC["structure"])
    p = DOC["plant"]
    assert (d.plant.lag_s, d.plant.rate_hz, d.plant.delay_periods) == (
        p["lag_s"], p["rate_hz"], p["delay_periods"])
    ph = DOC["physical"]
    assert (d.physical.inertia_rel, d.physical.arm_rel, d.physical.lag_s) == (
        ph["inertia_rel"], ph["arm_rel"], tuple(ph["lag_s"]))
    assert d.airframe.to_dict() == DOC["airframe"]
    spec = d.spec()
    assert spec.convention == DOC["b_convention"]
    assert spec.fixed == DOC["fixed"]
    assert (spec.gamma, spec.radius, spec.desired) == (d.gamma, d.radius, d.desired)
    assert spec.plant == d.plant
    assert spec.physical == d.physical
    assert spec.structure == d.structure
    assert spec.uncertainty == d.uncertainty
    assert spec.airframe == d.airframe
    assert schema_note(d) == ""


def test_defaults_of_an_older_document() -> None:
    doc = _doc()
    doc["schema"] = "mavquad.design/1"
    for key in ("plant", "physical", "structure", "b_convention", "fixed"):
        del doc[key]
    # the flown design's gains do not retain its poles on the ideal plant this makes it say,
    # so only read (the defaults are what is tested here)
    d = design_from_dict(doc, verify_claims=False)
    assert (d.plant.lag_s, d.plant.rate_hz, d.plant.delay_periods) == (0.0, 0.0, 0)
    assert d.plant.is_ideal
    assert (d.physical.inertia_rel, d.physical.arm_rel, d.physical.lag_s) == (0.0, 0.0, None)
    # the paper's layout of (9): k1 k2 on roll, k3 k4 on pitch, k5 k6 on yaw
    assert d.structure.layout == tuple(tuple(r) for r in DOC["structure"])
    assert d.spec().convention == "arm_over_inertia"
    assert d.spec().fixed == {}
    assert schema_note(d) == (
        "note: this is a mavquad.design/1 file, designed and certified for the paper's plant "
        "(no actuator lag, continuous control); remake it with `mavquad design` to certify "
        "the flown plant")
    doc["plant"] = None  # written as null: the ideal plant too
    doc["physical"] = {"inertia_rel": 0.02}
    d = design_from_dict(doc, verify_claims=False)
    assert d.plant.is_ideal
    assert (d.physical.inertia_rel, d.physical.arm_rel, d.physical.lag_s) == (0.02, 0.0, None)


def _refused(doc: Any, message: str, source: str | None = None) -> None:
    kw = {} if source is None else {"source": source}
    with pytest.raises(DesignFileError, match=message):
        design_from_dict(doc, **kw)


def test_refusals_name_the_source_and_the_key() -> None:
    _refused([1, 2], r"^design: a design document is a JSON object$")
    _refused("x", r"^f\.json: a design document is a JSON object$", "f.json")
    doc = _doc()
    doc["schema"] = "mavquad.design/9"
    _refused(doc, r"^design: unknown design schema 'mavquad\.design/9'; this tool reads "
                  r"'mavquad\.design/2', 'mavquad\.design/1'$")
    for key in ("airframe", "b", "K", "gains", "box", "desired_poles", "poles", "gamma",
                "radius", "uncertainty", "certificate"):
        doc = _doc()
        del doc[key]
        _refused(doc, rf"^design: missing key '{key}'$")
    for k in ([[0.0] * 6] * 2, [[0.0] * 5] * 3, [[float("nan")] + [0.0] * 5] + [[0.0] * 6] * 2):
        doc = _doc()
        doc["K"] = k
        _refused(doc, r"^design: K must be a finite 3x6 matrix$")
    doc = _doc()
    del doc["gains"]["k3"]
    _refused(doc, r"^design: malformed design document \(KeyError: 'k3'\)$")
    doc = _doc()
    doc["uncertainty"]["q_bounds"] = [[-0.6, 0.6]]
    _refused(doc, r"^design: malformed design document \(IndexError: ")
    doc = _doc()
    doc["airframe"]["arm_m"] = -1.0
    _refused(doc, r"^design: malformed design document \(AirframeError: design: airframe: "
                  r"airframe arm_m must be positive, got -1\.0\)$")
    doc = _doc()
    lo, hi = doc["box"]["k2"]
    for outside in (lo - 1e-9, hi + 1e-9):
        doc["gains"]["k2"] = outside
        _refused(doc, rf"^design: gain k2={outside} lies outside its box \[{lo}, {hi}\]$")
    for edge in (lo, hi):  # the box's ends are in it (K left as it was: only read)
        doc["gains"]["k2"] = edge
        assert design_from_dict(doc, verify_claims=False).gains["k2"] == edge


def test_a_document_whose_numbers_contradict_its_claims_is_refused() -> None:
    """#27: a check judges a flight against the desired poles a document claims, so a
    document whose K is not its gains, whose gains do not give those poles on its plant, or
    whose axes claim a pole it does not desire, is refused, naming the discrepancy."""
    assert design_from_dict(_doc()).desired  # the reference design is consistent
    doc = _doc()
    doc["K"][1][3] *= 1.01
    _refused(doc, r"^design: K is not the matrix of its gains k1\.\.k6 \(the document was "
                  r"edited after it was made\): remake it with `mavquad design`$")
    doc = _doc()  # the desired pole moved by 0.3 rad/s, the gains unchanged
    doc["desired_poles"] = [[-2.0, 2.0], [-2.0, -2.0], [-2.7, 0.0]]
    for ax in doc["axes"]:
        if ax["axis"] == "pitch":
            ax["retained"] = [[-2.7, 0.0]]
    _refused(doc, r"^design: its gains do not give the desired pole -2\.7 it claims: the "
                  r"nearest closed-loop pole of its K on its plant is -3, 0\.3 rad/s away "
                  r"\(tolerance 0\.0001\); the document was edited after it was made")
    assert design_from_dict(doc, verify_claims=False).desired[2] == -2.7  # read, if asked
    doc = _doc()
    doc["axes"][1]["retained"] = [[-3.05, 0.0]]
    _refused(doc, r"^design: axis pitch claims to retain -3\.05, which is not among its "
                  r"desired poles$")
    doc = _doc()  # within the tolerance (a thousandth of the radius): accepted
    doc["desired_poles"][2] = [-3.0 + 0.5e-4, 0.0]
    assert design_from_dict(doc).desired[2] == pytest.approx(-3.0, abs=1e-4)


def test_hash_is_sha256_of_the_canonical_json() -> None:
    canonical = json.dumps(DOC, sort_keys=True, separators=(",", ":")).encode()
    assert design_hash(DOC) == hashlib.sha256(canonical).hexdigest()
    reordered = dict(reversed(list(DOC.items())))
    assert design_hash(reordered) == design_hash(DOC)  # key order is not content
    changed = _doc()
    changed["gamma"] = -3.5
    assert design_hash(changed) != design_hash(DOC)


def test_the_optional_pieces_are_read_when_present() -> None:
    """The reference design has no fixed gains, the default b convention, the paper's
    layout, a symmetric q box, no delay and no arm uncertainty: a document with each of them
    otherwise."""
    doc = _doc()
    doc["fixed"] = {"k3": 0.5}
    doc["b_convention"] = "unit_arm"
    layout = [["k2", "k1", None, None, None, None], [None, None, "k4", "k3", None, None],
              [None, None, None, None, "k6", "k5"]]
    doc["structure"] = layout
    doc["uncertainty"]["q_bounds"] = [[-0.6, 0.5], [-0.3, 0.4]]
    doc["K"] = [[int(round(v * 1000)) for v in row] for row in doc["K"]]  # integers
    doc["plant"]["delay_periods"] = 1
    doc["physical"]["arm_rel"] = 0.02
    d = design_from_dict(doc, verify_claims=False)  # parsed only: the gains no longer fit
    assert d.plant.delay_periods == 1
    assert d.physical.arm_rel == 0.02
    assert d.k.dtype == np.float64
    np.testing.assert_array_equal(d.k, np.array(doc["K"], dtype=float))
    assert d.structure.layout == tuple(tuple(r) for r in layout)
    assert d.uncertainty.q_bounds == ((-0.6, 0.5), (-0.3, 0.4))
    spec = d.spec()
    assert spec.fixed == {"k3": 0.5}
    assert spec.convention == "unit_arm"
    assert spec.structure.layout == tuple(tuple(r) for r in layout)


# ---------------------------------------------------------------------------------------------
# Running a design on small specs (0.2-1 s each), so that ``run_design`` and what it calls are
# reached by fast tests. The airframe has b = l / I = 1 on every axis, so an axis's gains are
# the coefficients of its quadratic s^2 + k_rate s + k_angle; roll and pitch are held by fixed
# gains on -2 +- 2i ((s + 2)^2 + 4 = s^2 + 4 s + 8) and -4 +- i (s^2 + 8 s + 17), and yaw
# retains -6 +- 3i (s^2 + 12 s + 45). Every reference below is computed here: LAPACK's
# eigenvalues of closed-loop state matrices written out in this file (A(q) with q at the
# model's positions, a first-order lag per axis on the flown plant), the sampled loop as the
# matrix exponential of the augmented continuous system (scipy), checked against
# python-control's ``c2d`` once, and the random members drawn again from numpy's generator
# with the documented seed and order.
# ---------------------------------------------------------------------------------------------

ONE = dataclasses.replace(Airframe.paper(), ixx_kg_m2=0.25, iyy_kg_m2=0.25, izz_kg_m2=0.25,
                          arm_m=0.25)
P1 = (complex(-2, 2), complex(-2, -2))
P2 = (complex(-4, 1), complex(-4, -1))
P3 = (complex(-6, 3), complex(-6, -3))
ROLL_PITCH = {"k1": 8.0, "k2": 4.0, "k3": 17.0, "k4": 8.0}
NAMES = ("k1", "k2", "k3", "k4", "k5", "k6")
#: where q1 and q2 enter A (row, column), from the model's documentation: the paper's (26)
#: puts q1 at phi'' by psi; linearising (2) with the rotor terms puts it at phi'' by theta'
Q_AT = {"paper": ((1, 4), (3, 1)), "gyro": ((1, 3), (3, 1))}


def _design_scope(fixture_name: str, config: pytest.Config) -> str:
    """Module scope, except under mutmut (``MUTANT_UNDER_TEST`` set): mutmut credits a test
    with the mutated functions it runs, and a design made once in a module fixture would be
    credited to the first test that asked for it only, so a mutant of ``run_design`` would
    not be checked by the tests that read the design. Each test makes its own there."""
    return "function" if os.environ.get("MUTANT_UNDER_TEST") else "module"


def _k(g: np.ndarray) -> np.ndarray:
    """K (n, 3, 6) of the decoupled layout (9) from gain rows (n, 6)."""
    g = np.atleast_2d(g)
    k = np.zeros((g.shape[0], 3, 6))
    for i in range(3):
        k[:, i, 2 * i], k[:, i, 2 * i + 1] = g[:, 2 * i], g[:, 2 * i + 1]
    return k


def _a(model: str, q: np.ndarray) -> np.ndarray:
    """A(q) (n, 6, 6): three double integrators, q at the model's positions."""
    q = np.atleast_2d(q)
    a = np.zeros((q.shape[0], 6, 6))
    a[:, 0, 1] = a[:, 2, 3] = a[:, 4, 5] = 1.0
    for j, (r, c) in enumerate(Q_AT[model]):
        a[:, r, c] += q[:, j]
    return a


def _ideal_poles(model: str, g: np.ndarray, q: np.ndarray, b: np.ndarray) -> np.ndarray:
    """LAPACK's eigenvalues of A(q) - B K, B = b_i at (2 i + 1, i)."""
    bm = np.zeros((6, 3))
    for i in range(3):
        bm[2 * i + 1, i] = b[i]
    return np.linalg.eigvals(_a(model, q) - bm @ _k(g))


def _lagged(model: str, g: np.ndarray, q: np.ndarray, b: np.ndarray, lag: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The open loop with a first-order lag a' = (u - a) / tau per axis (9 states: x, then
    a_roll, a_pitch, a_yaw) and K padded to 9 columns: (A, B, K), batched."""
    n = np.atleast_2d(g).shape[0]
    b = np.broadcast_to(b, (n, 3))
    lag = np.broadcast_to(lag, (n, 3))
    a = np.zeros((n, 9, 9))
    a[:, :6, :6] = _a(model, np.broadcast_to(q, (n, 2)))
    bm = np.zeros((n, 9, 3))
    for i in range(3):
        a[:, 2 * i + 1, 6 + i] = b[:, i]
        a[:, 6 + i, 6 + i] = -1.0 / lag[:, i]
        bm[:, 6 + i, i] = 1.0 / lag[:, i]
    kk = np.zeros((n, 3, 9))
    kk[:, :, :6] = _k(g)
    return a, bm, kk


def _exact_poles(model: str, g: np.ndarray, q: np.ndarray, b: np.ndarray, lag: np.ndarray,
                 period_s: float) -> np.ndarray:
    """The sampled loop: Phi, Gamma from expm([[A, B], [0, 0]] T) (scipy, batched), u = -K x
    held over each period; z = eig(Phi - Gamma K), s = log(z) / T."""
    a, bm, kk = _lagged(model, g, q, b, lag)
    m = np.zeros((a.shape[0], 12, 12))
    m[:, :9, :9] = a * period_s
    m[:, :9, 9:] = bm * period_s
    e = scipy.linalg.expm(m)
    z = np.linalg.eigvals(e[:, :9, :9] - e[:, :9, 9:] @ kk)
    return np.log(z.astype(complex)) / period_s


def _equivalent_poles(model: str, g: np.ndarray, q: np.ndarray, b: np.ndarray,
                      lag: np.ndarray, hold_s: float) -> np.ndarray:
    """The continuous equivalent: each lag lengthened by ``hold_s`` (T / 2 + d T), A - B K."""
    a, bm, kk = _lagged(model, g, q, b, np.asarray(lag) + hold_s)
    return np.linalg.eigvals(a - bm @ kk)


def _margins(poles: np.ndarray, desired: tuple[complex, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Per row: the largest distance of a desired pole to the nearest pole not yet taken (in
    the order given), and the largest real part of the poles left over (-inf if none)."""
    shift, res = [], []
    for row in np.atleast_2d(poles):
        left, worst = list(row), 0.0
        for d in desired:
            j = min(range(len(left)), key=lambda m: abs(left[m] - d))
            worst = max(worst, abs(left[j] - d))
            left.pop(j)
        shift.append(worst)
        res.append(max((z.real for z in left), default=-math.inf))
    return np.array(shift), np.array(res)


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Every corner of a box, each degenerate axis once."""
    axes = [sorted({a, b}) for a, b in zip(lo, hi, strict=True)]
    return np.array(list(itertools.product(*axes)), dtype=float)


def _ideal_spec(**kw: object) -> DesignSpec:
    args: dict[str, object] = dict(
        desired=(*P1, *P2, *P3), gamma=-6.0, radius=0.5, fixed=ROLL_PITCH,
        uncertainty=UncertaintySet("gyro", ((-0.2, 0.2), (-0.1, 0.3))))
    args.update(kw)
    return DesignSpec(ONE, **args)  # type: ignore[arg-type]


def test_default_spec_is_the_flown_plant_with_the_stated_physical_set() -> None:
    spec = default_spec(ONE, desired=(*P1, *P3), gamma=-6.0)
    # by hand: the airframe's 20 ms lag, 250 Hz, no delay; inertia +-1 %, arm exact, the lag
    # +- 2 ms; the gyroscopic coupling with the paper's bounds (25), |q| <= 0.6
    assert (spec.plant.lag_s, spec.plant.rate_hz, spec.plant.delay_periods) == (0.02, 250.0, 0)
    assert spec.physical.inertia_rel == 0.01
    assert spec.physical.arm_rel == 0.0
    assert spec.physical.lag_s == pytest.approx((0.018, 0.022), abs=1e-15)
    assert spec.uncertainty == UncertaintySet("gyro", ((-0.6, 0.6), (-0.6, 0.6)))
    assert spec.airframe == ONE
    assert (spec.desired, spec.gamma) == ((*P1, *P3), -6.0)
    other = default_spec(ONE, lag_s=0.03, rate_hz=400.0, delay_periods=2, inertia_rel=0.05,
                         arm_rel=0.02, lag_range_s=(0.025, 0.04),
                         uncertainty=UncertaintySet("paper", ((-0.1, 0.1), (0.0, 0.2))))
    assert (other.plant.lag_s, other.plant.rate_hz, other.plant.delay_periods) == (0.03, 400.0, 2)
    assert (other.physical.inertia_rel, other.physical.arm_rel, other.physical.lag_s) == (
        0.05, 0.02, (0.025, 0.04))
    assert other.uncertainty == UncertaintySet("paper", ((-0.1, 0.1), (0.0, 0.2)))
    assert default_spec(ONE, lag_s=0.03).physical.lag_s == pytest.approx((0.028, 0.032),
                                                                         abs=1e-15)
    # a lag shorter than the 2 ms spread: the range starts at 0.1 ms, not at or below zero
    assert default_spec(ONE, lag_s=0.0015).physical.lag_s == pytest.approx((1e-4, 0.0035),
                                                                           abs=1e-15)
    assert default_spec(ONE, lag_s=0.0025).physical.lag_s == pytest.approx((0.0005, 0.0045),
                                                                           abs=1e-15)
    # no lag: no lag range (the physical set's lag is the plant's)
    assert default_spec(ONE, lag_s=0.0).physical.lag_s is None
    assert default_spec(ONE, inertia_rel=0.0).physical.inertia_rel == 0.0  # 0 is not "default"
    ideal = default_spec(ONE, plant="ideal", desired=(*P1, *P3), gamma=-6.0)
    assert ideal == DesignSpec(ONE, desired=(*P1, *P3), gamma=-6.0)
    assert ideal.plant.is_ideal
    assert ideal.uncertainty == UncertaintySet()  # the paper's model, not the flown default
    with pytest.raises(DesignInputError) as err:
        default_spec(ONE, plant="Flown")
    assert str(err.value) == "unknown plant 'Flown'; use 'flown' or 'ideal'"


def test_certified_statement_of_the_paper_plant_names_the_q_bound_and_the_model() -> None:
    spec = _ideal_spec()
    # |q| <= the largest bound in magnitude, 0.3 (q2's upper end), by hand
    assert certified_statement_of(spec) == (
        "retained poles within 0.5 and residues left of -6 rad/s for every gain in the box "
        "and |q| <= 0.3 1/s (gyro A(q)), on the paper's plant (7)-(8): no actuator lag, "
        "continuous control")
    low = _ideal_spec(uncertainty=UncertaintySet("paper", ((-0.45, 0.1), (-0.2, 0.3))),
                      radius=0.25, gamma=-6.5)
    assert certified_statement_of(low) == (
        "retained poles within 0.25 and residues left of -6.5 rad/s for every gain in the box "
        "and |q| <= 0.45 1/s (paper A(q)), on the paper's plant (7)-(8): no actuator lag, "
        "continuous control")
    flown = default_spec(ONE, desired=(*P1, *P2, *P3), gamma=-6.5, radius=0.25,
                         uncertainty=UncertaintySet("gyro", ((-0.1, 0.2), (-0.3, 0.1))),
                         inertia_rel=0.02, lag_range_s=(0.019, 0.021))
    omega = 0.3 * 0.25 * (1 - 0.02) / ONE.jr_kg_m2  # |Omega_r| <= q I_min / J_r
    assert certified_statement_of(flown) == (
        "retained poles within 0.25 and residues left of -6.5 rad/s for every gain in the box "
        "and every vehicle with inertia within +-2.0%, arm within +-0.0%, actuator lag in "
        f"[19, 21] ms, |q| <= 0.3 1/s (|Omega_r| <= {omega:.3g} rad/s), 250 Hz zero-order hold")


YAW = {**ROLL_PITCH, "k5": 45.0, "k6": 12.0}


def _yaw_box(k5: tuple[float, float], k6: tuple[float, float] = (12.0, 12.0)
             ) -> dict[str, tuple[float, float]]:
    return {**{n: (v, v) for n, v in ROLL_PITCH.items()}, "k5": k5, "k6": k6}


def _worst_shift_on_a_grid(spec: DesignSpec, box: dict[str, tuple[float, float]]) -> float:
    """LAPACK over a 9 x 9 grid of (k5, k6) times the q box's corners and centre."""
    qb = np.array(spec.uncertainty.q_bounds)
    qs = np.vstack([_corners(qb[:, 0], qb[:, 1]), qb.mean(axis=1)])
    rows = [[*(box[n][0] for n in NAMES[:4]), k5, k6, *q]
            for k5 in np.linspace(*box["k5"], 9) for k6 in np.linspace(*box["k6"], 9)
            for q in qs]
    pts = np.array(rows)
    shift, _ = _margins(_ideal_poles(spec.uncertainty.model, pts[:, :6], pts[:, 6:],
                                     np.ones(3)), spec.desired)
    return float(shift.max())


def test_certify_design_box_on_the_paper_plant_reads_both_ends_of_each_gain() -> None:
    spec = _ideal_spec()
    # by hand: s^2 + 12 s + k5 has roots -6 +- i sqrt(k5 - 36); k5 = 45 (1 - 0.08) = 41.4 puts
    # them 3 - 2.32 = 0.68 from -6 +- 3i, k5 = 45 x 1.08 = 48.6 0.59 away, k5 = 45 x 1.05 only
    # 0.35 away: a box is refused when either end breaks the radius, passed when neither does
    for box, ok in ((_yaw_box((41.4, 45.0)), False), (_yaw_box((45.0, 48.6)), False),
                    (_yaw_box((45.0, 47.25)), True),
                    (_yaw_box((44.55, 45.45), (11.88, 12.12)), True)):
        assert (_worst_shift_on_a_grid(spec, box) < spec.radius) is ok
        res = certify_design_box(spec, YAW, box)
        assert res.passed is ok, (box, res.reason)
        assert res.vertices == 4 * (2 if box["k6"][0] == box["k6"][1] else 4)


def test_certify_design_box_counts_roots_at_q_zero_when_the_q_box_holds_it() -> None:
    """The nominal member's root count is taken at q = 0 when the q box contains it, else at
    the box's centre; with fixed roll and pitch gains, q = (1, 1) moves -2 +- 2i by 1.39 (by
    LAPACK here), so the count fails at that centre but not at q = 0."""
    point = _yaw_box((45.0, 45.0))
    g = np.array([[YAW[n] for n in NAMES]])
    for qb in (((0.0, 2.0), (0.0, 2.0)), ((0.5, 1.5), (0.5, 1.5))):
        spec = _ideal_spec(uncertainty=UncertaintySet("gyro", qb))
        shift, _ = _margins(_ideal_poles("gyro", g, np.array([1.0, 1.0]), np.ones(3)),
                            spec.desired)
        assert shift[0] > 1.3
        assert _margins(_ideal_poles("gyro", g, np.zeros(2), np.ones(3)), spec.desired)[0][0] \
            < 1e-9
        res = certify_design_box(spec, YAW, point)
        assert not res.passed
        if qb[0][0] <= 0.0:  # q = 0 is in the box (on its edge): counted there, so the count
            # passes and the boundary search runs (and finds no proof)
            assert res.segments > 0
            assert not res.reason.startswith("nominal member")
        else:  # centre (1, 1): the count fails before any boundary segment
            assert res.segments == 0
            assert res.reason.startswith("nominal member has 0 roots within 0.5 of desired "
                                         "pole ")
    # zero on the box's upper edge: counted at q = 0 too (the centre (-1, -1) fails)
    edge = certify_design_box(_ideal_spec(uncertainty=UncertaintySet(
        "gyro", ((-2.0, 0.0), (-2.0, 0.0)))), YAW, point)
    assert edge.segments > 0
    assert not edge.reason.startswith("nominal member")
    for qb in (((-0.2, 0.0), (-0.1, 0.3)), ((0.0, 0.0), (-0.1, 0.3)), ((-0.2, 0.2), (0.0, 0.3))):
        spec = _ideal_spec(uncertainty=UncertaintySet("gyro", qb))  # zero held, on edges too
        assert certify_design_box(spec, YAW, _yaw_box((45.0, 45.0))).passed


def test_box_from_widths_is_relative_to_each_gains_magnitude_and_fixed_gains_have_none() -> None:
    from mavquad.design import _box_from_widths

    spec = _ideal_spec(fixed={"k1": 8.0, "k2": 4.0, "k3": 17.0})
    gains = {"k1": 8.0, "k2": 4.0, "k3": 17.0, "k4": -8.0, "k5": 45.0, "k6": 12.0}
    box = _box_from_widths(spec, gains, {"k3": 0.5, "k4": 0.25, "k5": 0.1})
    assert box == {"k1": (8.0, 8.0), "k2": (4.0, 4.0), "k3": (17.0, 17.0),
                   "k4": (-10.0, -6.0), "k5": (40.5, 49.5), "k6": (12.0, 12.0)}


def _margins_np(poles: np.ndarray, desired: tuple[complex, ...]
                ) -> tuple[np.ndarray, np.ndarray]:
    """``_margins`` vectorised over rows (the same rule, for large batches)."""
    p = np.array(poles, dtype=complex)
    rows = np.arange(p.shape[0])
    free = np.ones(p.shape, dtype=bool)
    shift = np.zeros(p.shape[0])
    for d in desired:
        dist = np.where(free, np.abs(p - d), np.inf)
        j = np.argmin(dist, axis=1)
        shift = np.maximum(shift, dist[rows, j])
        free[rows, j] = False
    res = np.where(free, p.real, -np.inf).max(axis=1)
    return shift, res


def _ideal_members(spec: DesignSpec, box: dict[str, tuple[float, float]], samples: int,
                   seed: int) -> np.ndarray:
    """Every corner of box x q-set, then ``samples`` uniform members drawn by numpy's
    generator (lo + (hi - lo) u, u from ``default_rng(seed).random``), rows (k1..k6, q1, q2)."""
    lo = np.array([box[n][0] for n in NAMES] + [b[0] for b in spec.uncertainty.q_bounds])
    hi = np.array([box[n][1] for n in NAMES] + [b[1] for b in spec.uncertainty.q_bounds])
    u = np.random.default_rng(seed).random((samples, 8))
    return np.vstack([_corners(lo, hi), lo + (hi - lo) * u])


def _ideal_check(spec: DesignSpec, box: dict[str, tuple[float, float]], samples: int,
                 seed: int) -> tuple[int, float, float, int]:
    """(vertices, worst shift, worst residue real part, violations) by LAPACK."""
    pts = _ideal_members(spec, box, samples, seed)
    poles = _ideal_poles(spec.uncertainty.model, pts[:, :6], pts[:, 6:], spec.b)
    shift, res = _margins_np(poles, spec.desired)
    bad = int(np.sum((shift >= spec.radius) | (res >= spec.gamma)))
    return pts.shape[0] - samples, float(shift.max()), float(res.max()), bad


def _judged_rows(spec: DesignSpec, centre: np.ndarray, rel: dict[str, float]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """What the vertex judges visit: every corner of the relative box of the free gains
    (half-widths ``rel`` of ``|centre|``) against the q box's corners and its centre, as
    (gain rows, q rows)."""
    half = np.array([rel.get(n, 0.0) for n in NAMES]) * np.abs(centre)
    qb = np.array(spec.uncertainty.q_bounds)
    qs = np.vstack([_corners(qb[:, 0], qb[:, 1]), qb.mean(axis=1)])
    gs = _corners(centre - half, centre + half)
    return np.repeat(gs, len(qs), axis=0), np.tile(qs, (len(gs), 1))


def _vertex_ok(spec: DesignSpec, gains: dict[str, float], rel: dict[str, float]) -> bool:
    """The search's judge, by LAPACK: every corner of the relative box of the free gains x
    (the q box's corners and its centre)."""
    g, q = _judged_rows(spec, np.array([gains[n] for n in NAMES]), rel)
    shift, res = _margins_np(_ideal_poles(spec.uncertainty.model, g, q, spec.b), spec.desired)
    return bool(np.all(shift < spec.radius) and np.all(res < spec.gamma))


def _widest(ok: Callable[[float], bool], lo: float = 0.0, hi: float = 0.5,
            tol: float = 1e-7) -> float:
    if ok(hi):
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@pytest.fixture(scope=_design_scope)
def ideal() -> tuple[DesignResult, list[str]]:
    messages: list[str] = []
    return run_design(_ideal_spec(), samples=300, seed=5, progress=messages.append), messages


def _rel_widths(res: DesignResult) -> dict[str, float]:
    return {n: (hi - lo) / 2 / abs(res.gains[n]) for n, (lo, hi) in res.box.items()}


def test_small_design_on_the_paper_plant(ideal: tuple[DesignResult, list[str]]) -> None:
    res, messages = ideal
    spec = res.spec
    # gains: roll and pitch as fixed, yaw s^2 + 12 s + 45 (b = 1)
    assert {n: res.gains[n] for n in ROLL_PITCH} == ROLL_PITCH
    assert res.gains["k5"] == pytest.approx(45.0, rel=1e-12)
    assert res.gains["k6"] == pytest.approx(12.0, rel=1e-12)
    np.testing.assert_allclose(res.k_matrix(), _k(np.array([YAW[n] for n in NAMES]))[0],
                               rtol=1e-12)
    assert res.statement == certified_statement_of(spec)
    assert res.zoh_margin == 0.0
    # the uniform width the vertex judge accepts (LAPACK), certified as it is
    w_u = _widest(lambda w: _vertex_ok(spec, YAW, {"k5": w, "k6": w}))
    assert res.uniform_half_width == pytest.approx(w_u, rel=2e-3)
    assert res.uniform_half_width <= w_u + 1e-12
    # each free gain grown in turn (k5 with k6 at the uniform width, then k6), then 90 %
    rel = _rel_widths(res)
    assert all(rel[n] == 0.0 for n in ROLL_PITCH)
    for n in ROLL_PITCH:
        assert res.box[n] == (ROLL_PITCH[n], ROLL_PITCH[n])
    grown5 = rel["k5"] / 0.9
    ref5 = _widest(lambda w: _vertex_ok(spec, YAW, {"k5": w, "k6": res.uniform_half_width}),
                   lo=res.uniform_half_width)
    assert ref5 - 5e-5 <= grown5 <= ref5 + 1e-9
    grown6 = rel["k6"] / 0.9
    ref6 = _widest(lambda w: _vertex_ok(spec, YAW, {"k5": grown5, "k6": w}),
                   lo=res.uniform_half_width)
    assert ref6 - 5e-5 <= grown6 <= ref6 + 1e-9
    for n in ("k5", "k6"):
        g, w = res.gains[n], rel[n]
        assert res.box[n] == pytest.approx((g - w * g, g + w * g), rel=1e-12)
    # certified, and nothing in it breaks the requirement by LAPACK on a grid
    assert res.certificate.passed
    assert res.certificate.segments > 0
    assert _worst_shift_on_a_grid(spec, res.box) < spec.radius
    # the sampled check: 2 x 2 gain corners x 2 x 2 q corners, and 300 members of seed 5
    assert (res.sampled.vertices, res.sampled.random, res.sampled.seed) == (16, 300, 5)
    nv, worst, worst_res, bad = _ideal_check(spec, res.box, 300, 5)
    assert nv == 16
    assert res.sampled.worst_retained_shift == pytest.approx(worst, abs=1e-9)
    assert res.sampled.worst_residue_real == worst_res == -math.inf  # six retained, no residue
    assert res.sampled.violations == bad == 0
    assert messages == [
        "retention: choosing the axis assignment and residue poles",
        f"assignment 1/1: uniform half-width {round(res.retention.uniform_half_width, 3):.4%}",
        f"uniform box certified at +-{res.uniform_half_width:.4%} of each free gain",
        f"grew k5 to +-{grown5:.4%}",
        f"grew k6 to +-{grown6:.4%}",
        f"certificate: passed ({res.certificate.segments} boundary segments)",
        "sampled check: all vertices and 300 random members of box x q-set"]


def test_a_design_without_progress_is_the_same_design(ideal: tuple[DesignResult, list[str]]
                                                      ) -> None:
    res, _ = ideal
    again = run_design(res.spec, samples=300, seed=5)
    assert again.box == res.box
    assert again.sampled == res.sampled


def test_sampled_check_counts_every_member_that_breaks_the_requirement() -> None:
    # yaw +-8 %: k5 = 45 (1 -+ 0.08) alone puts a root 0.68 / 0.59 from -6 +- 3i (by hand)
    spec = _ideal_spec()
    box = _yaw_box((41.4, 48.6), (11.04, 12.96))
    got = sampled_check(spec, box, samples=400, seed=3)
    nv, worst, worst_res, bad = _ideal_check(spec, box, 400, 3)
    assert (got.vertices, got.random, got.seed) == (nv, 400, 3) == (16, 400, 3)
    assert got.worst_retained_shift == pytest.approx(worst, abs=1e-9)
    assert 0 < bad < 416
    assert got.violations == bad
    # residues: only -2 +- 2i retained (gamma -3.5); pitch (s + 3.7)(s + 5) = s^2 + 8.7 s + 18.5,
    # yaw (s + 4)(s + 6); pitch's rate gain -10 % moves -3.7 right of gamma in some members
    res_spec = DesignSpec(ONE, desired=P1, gamma=-3.5, radius=0.5, fixed={"k1": 8.0, "k2": 4.0},
                          uncertainty=UncertaintySet("gyro", ((-0.1, 0.1), (-0.1, 0.1))))
    rbox = {"k1": (8.0, 8.0), "k2": (4.0, 4.0), "k3": (18.5, 18.5), "k4": (7.83, 9.57),
            "k5": (24.0, 24.0), "k6": (10.0, 10.0)}
    got = sampled_check(res_spec, rbox, samples=200, seed=0)
    nv, worst, worst_res, bad = _ideal_check(res_spec, rbox, 200, 0)
    assert got.worst_residue_real == pytest.approx(worst_res, abs=1e-9)
    assert worst_res > -3.5
    assert got.worst_retained_shift == pytest.approx(worst, abs=1e-9)
    assert 0 < bad < 200 + nv
    assert got.violations == bad
    assert got.to_dict() == {"vertices": nv, "random": 200, "seed": 0,
                             "worst_retained_shift": got.worst_retained_shift,
                             "worst_residue_real": got.worst_residue_real, "violations": bad}
    # the defaults: 100,000 members of seed 0, in chunks (two here): the counts add up
    many = sampled_check(res_spec, rbox)
    nv, worst, worst_res, bad = _ideal_check(res_spec, rbox, 100_000, 0)
    assert (many.random, many.seed, many.vertices) == (100_000, 0, nv)
    assert many.violations == bad
    assert many.worst_residue_real == pytest.approx(worst_res, abs=1e-9)
    assert many.worst_retained_shift == pytest.approx(worst, abs=1e-9)


def _uniform(w: float) -> dict[str, tuple[float, float]]:
    """The yaw box of relative half-width w on both gains (45 and 12 are exact), roll and
    pitch fixed."""
    return _yaw_box((45.0 - w * 45.0, 45.0 + w * 45.0), (12.0 - w * 12.0, 12.0 + w * 12.0))


def test_the_uniform_width_is_bisected_to_the_largest_certified_one() -> None:
    """A judged width the certificate refuses is bisected over [0, judged] in 14 halvings;
    one it passes is kept. LAPACK shows 0.3 breaks the radius and the result keeps it."""
    spec = _ideal_spec()
    assert _worst_shift_on_a_grid(spec, _uniform(0.3)) > spec.radius
    w = _certified_uniform_width(spec, YAW, 0.3)
    lo, hi = 0.0, 0.3  # the documented bisection, the certificate as its oracle
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if certify_design_box(spec, YAW, _uniform(mid)).passed else (lo, mid)
    assert w == lo
    assert 0.01 < w < 0.3
    assert not certify_design_box(spec, YAW, _uniform(hi)).passed
    assert _worst_shift_on_a_grid(spec, _uniform(w)) < spec.radius
    assert _certified_uniform_width(spec, YAW, 0.01) == 0.01


def test_the_paper_plant_certificate_tightens_by_the_margin() -> None:
    """A member of the box shifts -6 + 3i by s (LAPACK); with the disks tightened below s the
    certificate must refuse the box, with no margin it passes."""
    spec = _ideal_spec()
    box = _uniform(0.01)
    s = _worst_shift_on_a_grid(spec, box)
    assert 0.0 < s < spec.radius
    assert certify_design_box(spec, YAW, box).passed
    assert not certify_design_box(spec, YAW, box, margin=spec.radius - 0.5 * s).passed


def test_the_paper_plant_certificate_moves_gamma_left_by_the_margin() -> None:
    """Only -2 +- 2i retained, gamma -3.5: pitch (s + 3.7)(s + 5) leaves a residue at -3.7
    (by hand, b = 1), left of gamma but right of gamma - 0.3: with a margin of 0.3 the
    certificate must refuse the box (LAPACK: the residue stays right of -3.8 in it)."""
    spec = DesignSpec(ONE, desired=P1, gamma=-3.5, radius=0.5, fixed={"k1": 8.0, "k2": 4.0},
                      uncertainty=UncertaintySet("gyro", ((-0.01, 0.01), (-0.01, 0.01))))
    gains = {"k1": 8.0, "k2": 4.0, "k3": 18.5, "k4": 8.7, "k5": 24.0, "k6": 10.0}
    box = {n: (v, v) if n in ("k1", "k2") else (v * 0.999, v * 1.001) for n, v in gains.items()}
    g = np.array([[box[n][i] for n, i in zip(NAMES, c, strict=True)]
                  for c in itertools.product((0, 1), repeat=6)])
    q = np.array(spec.uncertainty.q_bounds)
    _, resid = _margins_np(_ideal_poles("gyro", np.repeat(g, 4, axis=0),
                                        np.tile(_corners(q[:, 0], q[:, 1]), (len(g), 1)),
                                        np.ones(3)), spec.desired)
    assert -3.8 < resid.min()
    assert resid.max() < -3.5
    assert certify_design_box(spec, gains, box).passed
    assert not certify_design_box(spec, gains, box, margin=0.3).passed


def test_a_member_on_the_circle_or_the_line_breaks_the_requirement() -> None:
    """The disks and the half-plane are open: a shift of exactly the radius, or a residue
    exactly at gamma, is a violation; the worst values are the maxima over every chunk."""
    worst = _Worst()
    worst.add(np.array([0.25, 0.5, 0.125]), np.array([-5.0, -6.0, -4.0]), 0.5, -4.0)
    assert (worst.shift, worst.residue_real, worst.violations) == (0.5, -4.0, 2)
    worst.add(np.array([0.375]), np.array([-4.5]), 0.5, -4.0)
    assert (worst.shift, worst.residue_real, worst.violations) == (0.5, -4.0, 2)
    assert (_Worst().shift, _Worst().residue_real, _Worst().violations) == (0.0, -math.inf, 0)
    # on the paper plant: yaw s^2 + 12 s + 48.25 has roots -6 +- 3.5i exactly (the quadratic
    # formula: sqrt(144 - 193) = 7i), 0.5 from -6 +- 3i: the radius of 0.5 is broken
    spec = _ideal_spec(uncertainty=UncertaintySet("gyro", ((0.0, 0.0), (0.0, 0.0))))
    assert spec.radius == 0.5
    point = _yaw_box((48.25, 48.25))
    got = sampled_check(spec, point, samples=0)
    assert (got.worst_retained_shift, got.violations) == (0.5, 1)
    wider = sampled_check(dataclasses.replace(spec, radius=0.5 + 2**-40), point, samples=0)
    assert wider.violations == 0


def test_the_hold_matters_near_a_desired_pole_or_the_gamma_line_both_strict() -> None:
    """Within 3 radii of a desired pole (0.75 for 0.25: -2 + 2.75i is exactly 0.75 from
    -2 + 2i, so not within) or right of gamma - 1 (-2 for gamma -1: -2 itself is not)."""
    poles = np.array([[-2 + 2.75j, -2 + 2.7j, -2.0 + 0j, -1.99 + 0j, -30 + 0j]])
    near = _near_the_requirement(poles, (complex(-2, 2), complex(-2, -2)), 0.25, -1.0)
    assert near.tolist() == [[False, True, False, True, False]]


def test_the_back_off_stops_after_66_tries_and_at_an_empty_disk() -> None:
    spec = _ideal_spec()
    widths = {"k5": 0.01, "k6": 0.01}
    box, cert = _back_off_and_certify(spec, YAW, widths)
    assert cert.passed
    assert box == _uniform(0.01)
    # disks of radius 5e-10: LAPACK finds every shrunk box's members farther than that, so
    # none passes; the last box tried is 0.9^66 of the widths (0.9^66 < 1e-3 < 0.9^65)
    assert (_BACK_OFF, _BACK_OFF_TRIES) == (0.9, 66)
    assert 0.9 ** 66 < 1e-3 < 0.9 ** 65
    margin = spec.radius * (1 - 1e-9)
    box, cert = _back_off_and_certify(spec, YAW, widths, margin)
    assert not cert.passed
    factor = 1.0
    for _ in range(66):
        factor *= 0.9
    assert box == _uniform(factor * 0.01)
    assert _worst_shift_on_a_grid(spec, box) > spec.radius - margin
    # a margin not below the radius: the disks are empty, the box comes back unshrunk with
    # the reason (no certification is tried beyond the first)
    box, cert = _back_off_and_certify(spec, YAW, widths, 0.5)
    assert not cert.passed
    assert box == _uniform(0.01)
    assert cert.reason == ("the hold margin 0.5 rad/s (the continuous equivalent against the "
                           "exact sampled loop) is not below the radius 0.5: no box can be "
                           "certified for these poles on this plant")


def test_the_growth_stops_at_its_cap_of_half_each_gain() -> None:
    # yaw retains nothing: its residues go on the band [-34, -4.5] of a 30-wide band, far
    # enough that +-50 % of both yaw gains keeps them left of -4 and out of every disk
    spec = DesignSpec(ONE, desired=(*P1, *P2), gamma=-4.0, radius=0.5, fixed=ROLL_PITCH,
                      band_width=30.0,
                      uncertainty=UncertaintySet("gyro", ((-0.1, 0.1), (-0.1, 0.1))))
    messages: list[str] = []
    res = run_design(spec, samples=50, progress=messages.append)
    assert _vertex_ok(spec, res.gains, {"k5": 0.5, "k6": 0.5})  # LAPACK: the cap is met
    assert (res.sampled.random, res.sampled.seed) == (50, 0)  # the default seed
    assert res.uniform_half_width == 0.5
    rel = _rel_widths(res)
    assert rel["k5"] == pytest.approx(0.45, rel=1e-12)  # the cap, backed off to 90 %
    assert rel["k6"] == pytest.approx(0.45, rel=1e-12)
    assert messages[3:5] == ["grew k5 to +-50.0000%", "grew k6 to +-50.0000%"]
    assert res.certificate.passed
    assert len(res.retention.residues) == 2
    assert res.sampled.worst_residue_real == pytest.approx(
        _ideal_check(spec, res.box, 50, 0)[2], abs=1e-9)
    assert res.sampled.worst_residue_real < -4.0


def test_no_certifiable_box_is_refused_in_one_line() -> None:
    # q in [2, 3]^2 moves -2 +- 2i out of its disk even at the nominal gains (q = 0 retains)
    spec = _ideal_spec(uncertainty=UncertaintySet("gyro", ((2.0, 3.0), (2.0, 3.0))))
    g = np.array([[YAW[n] for n in NAMES]])
    assert _margins(_ideal_poles("gyro", g, np.array([2.0, 2.0]), np.ones(3)),
                    spec.desired)[0][0] > 0.5
    with pytest.raises(InfeasibleDesign) as err:
        run_design(spec, samples=10)
    assert str(err.value) == ("the nominal design retains the poles but no box of positive "
                              "width could be certified around it")


# ----- the flown plant: 20 ms lag, 250 Hz hold, physical set, q -------------------------------

T_S = 0.004
FLOWN_Q = UncertaintySet("gyro", ((-0.1, 0.1), (-0.1, 0.1)))


def _flown_fixed() -> dict[str, float]:
    """Roll and pitch gains that hold -2 +- 2i and -4 +- i on the sampled loop (checked in
    the test against the matrix exponential)."""
    grid = np.linspace(-6.5, -16.0, 7)
    (r1,), _ = axis_options(1.0, FlownPlant(), None, None, P1, grid)
    (r2,), _ = axis_options(1.0, FlownPlant(), None, None, P2, grid)
    return {"k1": r1[0], "k2": r1[1], "k3": r2[0], "k4": r2[1]}


def _flown_spec(**kw: object) -> DesignSpec:
    args: dict[str, object] = dict(desired=(*P1, *P2, *P3), gamma=-6.0, radius=0.5,
                                   fixed=_flown_fixed(), uncertainty=FLOWN_Q,
                                   inertia_rel=0.002, lag_range_s=(0.0195, 0.0205))
    args.update(kw)
    return default_spec(ONE, **args)  # type: ignore[arg-type]


@pytest.fixture(scope=_design_scope)
def flown() -> tuple[DesignResult, list[str]]:
    messages: list[str] = []
    return run_design(_flown_spec(), samples=100, seed=2, progress=messages.append), messages


def _flown_members(spec: DesignSpec, box: dict[str, tuple[float, float]], samples: int,
                   seed: int) -> tuple[np.ndarray, ...]:
    """Vertices: every corner of gains x q, at the nominal vehicle and at the four joint
    corners (b low / high x lag low / high); then ``samples`` members drawn by numpy in the
    documented order (gains, q, b, lag, each uniform)."""
    glo = np.array([box[n][0] for n in NAMES])
    ghi = np.array([box[n][1] for n in NAMES])
    qb = np.array(spec.uncertainty.q_bounds)
    gv = _corners(np.r_[glo, qb[:, 0]], np.r_[ghi, qb[:, 1]])
    inertia = spec.physical.inertia_rel
    b_lo, b_hi = np.full(3, 1.0 / (1 + inertia)), np.full(3, 1.0 / (1 - inertia))  # b = l / I
    lag_lo, lag_hi = spec.physical.lag_s
    corners = [(np.ones(3), 0.02), (b_lo, lag_lo), (b_lo, lag_hi), (b_hi, lag_lo),
               (b_hi, lag_hi)]
    g = np.vstack([gv[:, :6]] * 5)
    q = np.vstack([gv[:, 6:]] * 5)
    b = np.vstack([np.tile(c[0], (len(gv), 1)) for c in corners])
    lag = np.vstack([np.full((len(gv), 3), c[1]) for c in corners])
    rng = np.random.default_rng(seed)
    g = np.vstack([g, rng.uniform(glo, ghi, (samples, 6))])
    q = np.vstack([q, rng.uniform(qb[:, 0], qb[:, 1], (samples, 2))])
    b = np.vstack([b, rng.uniform(b_lo, b_hi, (samples, 3))])
    lag = np.vstack([lag, rng.uniform(lag_lo, lag_hi, (samples, 3))])
    return g, q, b, lag, 5 * len(gv)


def _flown_judged(spec: DesignSpec, centre: np.ndarray, rel: dict[str, float]) -> bool:
    """The flown search's judge, by LAPACK: the continuous equivalent (lag + T / 2) at the
    nominal vehicle and the four joint corners of b = l / I and the lag, over every corner of
    the relative gain box x (the q corners and centre), radius and gamma less 2 mrad/s."""
    floor = 2e-3
    rows_g, rows_q = _judged_rows(spec, centre, rel)
    i_rel = spec.physical.inertia_rel
    lo, hi = spec.physical.lag_s
    for b, lag in ((1.0, spec.plant.lag_s), (1 / (1 + i_rel), hi), (1 / (1 + i_rel), lo),
                   (1 / (1 - i_rel), hi), (1 / (1 - i_rel), lo)):
        poles = _equivalent_poles("gyro", rows_g, rows_q, np.full(3, b), np.full(3, lag),
                                  T_S / 2)
        shift, resid = _margins_np(poles, spec.desired)
        if not (np.all(shift < spec.radius - floor) and np.all(resid < spec.gamma - floor)):
            return False
    return True


def test_the_sampled_loop_reference_is_python_controls() -> None:
    """The matrix-exponential reference used below, against python-control's c2d of the
    same 9-state plant for one member with q."""
    g = np.array([7.3, 3.8, 14.0, 7.0, 45.0, 12.0])
    q, b, lag = np.array([0.1, -0.1]), np.array([1.0, 0.99, 1.01]), np.array([0.02, 0.0195,
                                                                              0.0205])
    a, bm, kk = _lagged("gyro", g[None], q, b, lag)
    sysd = control.c2d(control.ss(a[0], bm[0], np.eye(9), 0), T_S, "zoh")
    ref = np.log(np.linalg.eigvals(sysd.A - sysd.B @ kk[0]).astype(complex)) / T_S
    got = _exact_poles("gyro", g[None], q, b, lag, T_S)[0]
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(ref), atol=1e-8)


def test_small_design_on_the_flown_plant(flown: tuple[DesignResult, list[str]]) -> None:
    res, messages = flown
    spec = res.spec
    fixed = _flown_fixed()
    g = np.array([[res.gains[n] for n in NAMES]])
    # every desired pole held on the exact sampled loop of the nominal vehicle
    nominal = _exact_poles("gyro", g, np.zeros(2), np.ones(3), np.full(3, 0.02), T_S)[0]
    for d in spec.desired:
        assert np.min(np.abs(nominal - d)) < 1e-6
    assert {n: res.gains[n] for n in fixed} == fixed
    np.testing.assert_allclose(g[0], _nominal_flown(spec), rtol=1e-9)
    # the uniform width judged on the continuous equivalent (lag + T / 2) at the nominal
    # vehicle and the four joint corners, radius and gamma less the 2 mrad/s floor, by LAPACK
    floor = 2e-3

    def judged(rel: dict[str, float]) -> bool:
        return _flown_judged(spec, g[0], rel)

    w_u = _widest(lambda w: judged({"k5": w, "k6": w}), tol=1e-6)
    assert res.uniform_half_width == pytest.approx(w_u, rel=2e-3)
    # the hold's margin: 1.5 x the largest distance between a pole of the exact loop near
    # the requirement and the nearest pole of the continuous equivalent, over the members
    # (vertices and 2000 of seed 1) of the box, the grown box backed off to 90 %
    rel = _rel_widths(res)
    assert rel["k5"] == pytest.approx(rel["k6"], rel=1e-9)
    grown = {n: rel[n] / 0.9 for n in ("k5", "k6")}
    # neither gain grows past the uniform width (the pair binds both), by LAPACK
    for n in ("k5", "k6"):
        assert not judged({"k5": w_u, "k6": w_u, n: w_u + 2e-4})
        assert grown[n] == pytest.approx(res.uniform_half_width, abs=5e-5)
    mg, mq, mb, ml, _ = _flown_members(spec, res.box, 2000, 1)
    exact = _exact_poles("gyro", mg, mq, mb, ml, T_S)
    equiv = _equivalent_poles("gyro", mg, mq, mb, ml, T_S / 2)
    des = np.array(spec.desired)
    near = (np.min(np.abs(exact[:, :, None] - des), axis=2) < 3 * spec.radius) \
        | (exact.real > spec.gamma - 1.0)
    dist = np.min(np.abs(exact[:, :, None] - equiv[:, None, :]), axis=2)
    margin = max(floor, 1.5 * float(np.max(np.where(near, dist, 0.0))))
    assert res.zoh_margin == pytest.approx(margin, rel=1e-6)
    assert res.zoh_margin > 0.02
    assert res.certificate.passed
    # the sampled check: 4 gain x q corners ... 16, at 5 physical corners; 100 of seed 2
    assert (res.sampled.vertices, res.sampled.random, res.sampled.seed) == (80, 100, 2)
    sg, sq, sb, sl, nv = _flown_members(spec, res.box, 100, 2)
    assert nv == 80
    shift, resid = _margins_np(_exact_poles("gyro", sg, sq, sb, sl, T_S), spec.desired)
    assert res.sampled.worst_retained_shift == pytest.approx(float(shift.max()), abs=1e-7)
    assert res.sampled.worst_residue_real == pytest.approx(float(resid.max()), abs=1e-7)
    assert res.sampled.violations == int(np.sum((shift >= 0.5) | (resid >= -6.0))) == 0
    assert messages[1].startswith("assignment 1/1: uniform half-width ")  # retention's
    assert messages[:1] + messages[2:] == [
        "retention: choosing the axis assignment and residue poles",
        f"uniform box judged at +-{res.uniform_half_width:.4%} of each free gain",
        f"grew k5 to +-{grown['k5']:.4%}",
        f"grew k6 to +-{grown['k6']:.4%}",
        f"continuous equivalent vs exact sampled loop: margin {res.zoh_margin:.4f} rad/s",
        f"certificate: passed ({res.certificate.segments} boundary segments)",
        "sampled check: all vertices and 100 random members of box x q-set"]


def test_the_flown_design_refuses_when_a_physical_corner_breaks_the_nominal_gains() -> None:
    # inertia +-10 %: b = 1 / 1.1 at a corner moves the held pairs out of 0.5 - 2 mrad/s
    spec = _flown_spec(inertia_rel=0.1)
    assert not _flown_judged(spec, _nominal_flown(spec), {})
    with pytest.raises(InfeasibleDesign) as err:
        run_design(spec, samples=10)
    assert str(err.value) == (
        "the nominal gains retain the poles on the flown plant, but a corner of the physical "
        "set (inertia, arm, lag) with q moves a retained pole out of the radius or a residue "
        "across gamma: shrink the uncertainty")


def _nominal_flown(spec: DesignSpec) -> np.ndarray:
    """Gains holding -6 +- 3i on yaw's sampled loop: det(z I - Phi + Gamma k) = 0 at
    z = exp(p T) is linear in (k_angle, k_rate) (Gamma k has rank one): two real equations,
    solved here with the matrix exponential of yaw's 3-state plant."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -50.0]])
    m = np.zeros((4, 4))
    m[:3, :3], m[2, 3] = a * T_S, 50.0 * T_S
    e = scipy.linalg.expm(m)
    phi, gam = e[:3, :3], e[:3, 3:]
    z = np.exp(P3[0] * T_S)

    def char(k: np.ndarray) -> complex:
        return complex(np.linalg.det(z * np.eye(3) - phi + gam @ np.array([[k[0], k[1], 0.0]])))

    c0 = char(np.zeros(2))
    ca, cr = char(np.array([1.0, 0.0])) - c0, char(np.array([0.0, 1.0])) - c0
    ka, kr = np.linalg.solve(np.array([[ca.real, cr.real], [ca.imag, cr.imag]]),
                             -np.array([c0.real, c0.imag]))
    return np.array([spec.fixed[n] for n in NAMES[:4]] + [ka, kr])


def _pairs(poles: object) -> list[list[float]]:
    return [[float(np.real(z)), float(np.imag(z))] for z in np.ravel(np.asarray(poles))]


@pytest.mark.parametrize("which", ["ideal", "flown"])
def test_design_document_holds_what_was_designed(which: str,
                                                 request: pytest.FixtureRequest) -> None:
    res, _ = request.getfixturevalue(which)
    spec = res.spec
    doc = design_to_dict(res)
    assert json.loads(json.dumps(doc)) == doc  # plain JSON types throughout
    assert doc["schema"] == "mavquad.design/2"
    assert doc["tool_version"] == mavquad.__version__
    assert doc["airframe"] == ONE.to_dict()
    assert doc["b_convention"] == "arm_over_inertia"
    assert doc["b"] == [1.0, 1.0, 1.0]
    assert doc["structure"] == [["k1", "k2", None, None, None, None],
                                [None, None, "k3", "k4", None, None],
                                [None, None, None, None, "k5", "k6"]]
    g = [res.gains[n] for n in NAMES]
    assert doc["K"] == [[g[0], g[1], 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, g[2], g[3], 0.0, 0.0],
                        [0.0, 0.0, 0.0, 0.0, g[4], g[5]]]
    assert doc["gains"] == dict(zip(NAMES, g, strict=True))
    assert doc["fixed"] == dict(spec.fixed)
    assert doc["box"] == {n: [lo, hi] for n, (lo, hi) in res.box.items()}
    assert doc["desired_poles"] == [[-2.0, 2.0], [-2.0, -2.0], [-4.0, 1.0], [-4.0, -1.0],
                                    [-6.0, 3.0], [-6.0, -3.0]]
    if which == "ideal":  # LAPACK's poles of A - B K at q = 0
        want = _ideal_poles("gyro", np.array([g]), np.zeros(2), np.ones(3))[0]
        assert doc["residue_poles"] == []
        assert doc["plant"] == {"model": "ideal", "lag_s": 0.0, "rate_hz": 0.0,
                                "delay_periods": 0, "equivalent_lag_s": 0.0}
        assert doc["physical"] == {"inertia_rel": 0.0, "arm_rel": 0.0, "lag_s": None}
        assert doc["uncertainty"]["q_bounds"] == [[-0.2, 0.2], [-0.1, 0.3]]
    else:  # the exact sampled loop: the six held poles and three lag poles
        want = _exact_poles("gyro", np.array([g]), np.zeros(2), np.ones(3), np.full(3, 0.02),
                            T_S)[0]
        assert len(doc["residue_poles"]) == 3
        assert all(re < -30 for re, _ in doc["residue_poles"])
        assert doc["plant"] == {"model": "flown", "lag_s": 0.02, "rate_hz": 250.0,
                                "delay_periods": 0, "equivalent_lag_s": 0.022}
        assert doc["physical"] == {"inertia_rel": 0.002, "arm_rel": 0.0,
                                   "lag_s": [0.0195, 0.0205]}
        assert doc["uncertainty"]["q_bounds"] == [[-0.1, 0.1], [-0.1, 0.1]]
    got = sorted(doc["poles"])
    ref = sorted(_pairs(want))
    np.testing.assert_allclose(np.array(got), np.array(ref), atol=1e-6)
    assert doc["uncertainty"]["model"] == "gyro"
    assert doc["retention_error"] == res.retention.retention_error < 1e-6
    assert [a["axis"] for a in doc["axes"]] == ["roll", "pitch", "yaw"]
    assert sorted(doc["axes"][2]["retained"]) == [[-6.0, -3.0], [-6.0, 3.0]]
    assert sorted(doc["axes"][0]["retained"]) == [[-2.0, -2.0], [-2.0, 2.0]]
    for axis, plan in zip(doc["axes"], res.retention.plans, strict=True):
        assert axis["residues"] == _pairs(plan.residues)
        assert len(axis["residues"]) == (0 if which == "ideal" else 1)  # its lag pole
    assert (doc["gamma"], doc["radius"]) == (-6.0, 0.5)
    assert doc["residue_band"] == [-16.0, -6.5]  # gamma - 10, gamma - 0.5
    assert doc["stack_limits"] is None
    assert doc["certified"] == certified_statement_of(spec)
    assert doc["objective"] == res.retention.objective
    cert = doc["certificate"]
    assert cert["passed"] is True
    assert cert["segments"] == res.certificate.segments
    assert cert["uniform_half_width"] == res.uniform_half_width
    assert cert["zoh_margin"] == res.zoh_margin
    assert cert["sampled"] == dataclasses.asdict(res.sampled)
    # the document reads back as the spec it was made from
    back = design_from_dict(json.loads(json.dumps(doc)))
    assert back.spec() == dataclasses.replace(spec, band_width=10.0, band_margin=0.5)
    assert back.box == res.box
    # a stack's ranges are named by the stack
    limited = dataclasses.replace(res, spec=dataclasses.replace(spec,
                                                                limits=STACK_LIMITS["px4"]))
    assert design_to_dict(limited)["stack_limits"] == STACK_LIMITS["px4"].stack


def _zoh_reference(spec: DesignSpec, box: dict[str, tuple[float, float]], samples: int,
                   seed: int) -> tuple[float, float]:
    """(1.5 x the largest exact-vs-equivalent distance of the poles near the requirement,
    the same over every pole), over the members drawn as documented; the margin is the first
    or the 2 mrad/s floor, whichever is larger."""
    mg, mq, mb, ml, _ = _flown_members(spec, box, samples, seed)
    exact = _exact_poles("gyro", mg, mq, mb, ml, spec.plant.period_s)
    hold = spec.plant.period_s * (0.5 + spec.plant.delay_periods)
    equiv = _equivalent_poles("gyro", mg, mq, mb, ml, hold)
    des = np.array(spec.desired)
    near = (np.min(np.abs(exact[:, :, None] - des), axis=2) < 3 * spec.radius) \
        | (exact.real > spec.gamma - 1.0)
    dist = np.min(np.abs(exact[:, :, None] - equiv[:, None, :]), axis=2)
    return 1.5 * float(np.max(np.where(near, dist, 0.0))), 1.5 * float(dist.max())


def test_flown_members_are_the_corners_then_the_draws(flown: tuple[DesignResult, list[str]]
                                                      ) -> None:
    from mavquad.design import _flown_members as members

    res, _ = flown
    spec = dataclasses.replace(res.spec, physical=PhysicalSet(0.002, 0.0, (0.0195, 0.0205)))
    got = members(spec, res.box, 7, np.random.default_rng(4))
    want = _flown_members(spec, res.box, 7, 4)
    assert len(got) == 5
    for a, b in zip(got[:4], want[:4], strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    assert got[4].tolist() == [want[4]] == [80]
    # no lag range in the physical set: every member flies the plant's own 20 ms lag
    no_range = dataclasses.replace(spec, physical=PhysicalSet(0.002, 0.0, None))
    got = members(no_range, res.box, 3, np.random.default_rng(4))
    np.testing.assert_array_equal(got[3], np.full((83, 3), 0.02))


def test_zoh_margin_takes_the_poles_near_the_requirement(flown: tuple[DesignResult, list[str]]
                                                         ) -> None:
    res, _ = flown
    base = res.spec
    box = res.box
    near, every = _zoh_reference(base, box, 30, 3)
    assert near > 2e-3
    assert zoh_margin(base, box, samples=30, seed=3) == pytest.approx(near, rel=1e-6)
    assert every > 3 * near  # the lag poles near -45 differ the most: left out here
    # the gamma line 0.5 right of the lag poles' least real part takes them in; 1.5 right of
    # their greatest leaves them out
    mg, mq, mb, ml, _ = _flown_members(base, box, 30, 3)
    lag_re = np.sort(_exact_poles("gyro", mg, mq, mb, ml, T_S).real, axis=1)[:, :3]
    assert lag_re.max() < -30
    for gamma in (float(lag_re.min()) + 0.5, float(lag_re.max()) + 1.5):
        spec = dataclasses.replace(base, gamma=gamma)
        want, _ = _zoh_reference(spec, box, 30, 3)
        assert zoh_margin(spec, box, samples=30, seed=3) == pytest.approx(want, rel=1e-6)
    assert _zoh_reference(dataclasses.replace(base, gamma=float(lag_re.min()) + 0.5), box, 30,
                          3)[0] == pytest.approx(every, rel=1e-9)
    # a 100 Hz hold, only -2 +- 2i required, radius 0.7: the poles near -4 +- i lie 2.3-2.5
    # away, outside 3 x 0.7 but inside 4 x 0.7; those near -6 +- 3i 4.1-4.6 away; gamma -2
    # (gamma - 1 = -3 takes none of them)
    one = dataclasses.replace(base, desired=P1, gamma=-2.0, radius=0.7,
                              plant=FlownPlant(0.02, 100.0, 0))
    mg, mq, mb, ml, _ = _flown_members(one, box, 30, 3)
    d = np.sort(np.abs(_exact_poles("gyro", mg, mq, mb, ml, 0.01)[:, :, None]
                       - np.array(P1)).min(axis=2), axis=1)
    assert 2.1 < d[:, 2:4].min()
    assert d[:, 2:4].max() < 2.8
    assert d[:, 4:6].min() > 4.1
    want, _ = _zoh_reference(one, box, 30, 3)
    wider, _ = _zoh_reference(dataclasses.replace(one, radius=0.7 * 4 / 3), box, 30, 3)
    assert wider > 10 * want > 10 * 3e-3  # the poles it would add differ more
    assert zoh_margin(one, box, samples=30, seed=3) == pytest.approx(want, rel=1e-6)
    # a 10 kHz hold: the two loops agree to far below the 2 mrad/s floor, which is kept
    fast = dataclasses.replace(base, plant=FlownPlant(0.02, 10_000.0, 0))
    tiny, _ = _zoh_reference(fast, box, 30, 3)
    assert 0 < tiny < 2e-3
    assert zoh_margin(fast, box, samples=30, seed=3) == 2e-3
    # the defaults, 2000 members of seed 1: on the design's box the largest distance sits at
    # a vertex, so the draws do not show; with radius 0.78 the 3-radius ring (2.34) cuts
    # through the members' poles near -4 +- i, and the largest distance inside it is an
    # interior member's (vertices alone 0.03725; 2000 of seed 1 0.038377, of seed 2 0.038389,
    # 2001 of seed 1 0.038496, measured with this reference)
    ring = dataclasses.replace(one, radius=0.78)
    assert zoh_margin(ring, box) == pytest.approx(_zoh_reference(ring, box, 2000, 1)[0],
                                                  rel=1e-7)
    # a delay lengthens the equivalent lag by d T
    late = dataclasses.replace(base, plant=FlownPlant(0.02, 250.0, 1))
    assert zoh_margin(late, box, samples=30, seed=3) == pytest.approx(
        _zoh_reference_delayed(late, box, 30, 3), rel=1e-6)


def _zoh_reference_delayed(spec: DesignSpec, box: dict[str, tuple[float, float]],
                           samples: int, seed: int) -> float:
    """As ``_zoh_reference`` with one period of delay: the sampled state grows by the three
    held inputs of the previous period (u_k applied at k + 1)."""
    mg, mq, mb, ml, _ = _flown_members(spec, box, samples, seed)
    a, bm, kk = _lagged("gyro", mg, mq, mb, ml)
    t = spec.plant.period_s
    m = np.zeros((a.shape[0], 12, 12))
    m[:, :9, :9], m[:, :9, 9:] = a * t, bm * t
    e = scipy.linalg.expm(m)
    big = np.zeros((a.shape[0], 12, 12))
    big[:, :9, :9], big[:, :9, 9:] = e[:, :9, :9], e[:, :9, 9:]
    big[:, 9:, :9] = -kk  # the input held next period is -K x now
    exact = np.log(np.linalg.eigvals(big).astype(complex)) / t
    equiv = _equivalent_poles("gyro", mg, mq, mb, ml, 1.5 * t)
    des = np.array(spec.desired)
    near = (np.min(np.abs(exact[:, :, None] - des), axis=2) < 3 * spec.radius) \
        | (exact.real > spec.gamma - 1.0)
    dist = np.min(np.abs(exact[:, :, None] - equiv[:, None, :]), axis=2)
    return max(2e-3, 1.5 * float(np.max(np.where(near, dist, 0.0))))


def _bisect(ok: Callable[[float], bool], lo: float, hi: float, steps: int = 14) -> float:
    """The documented bisection: ``steps`` halvings of [lo, hi], keeping the passing end."""
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def test_each_gain_grows_by_fourteen_halvings_up_to_the_cap(
        ideal: tuple[DesignResult, list[str]]) -> None:
    res, _ = ideal
    spec = res.spec
    w_u = res.uniform_half_width
    rel = _rel_widths(res)
    grown5 = _bisect(lambda w: _vertex_ok(spec, YAW, {"k5": w, "k6": w_u}), w_u, 0.5)
    grown6 = _bisect(lambda w: _vertex_ok(spec, YAW, {"k5": grown5, "k6": w}), w_u, 0.5)
    assert rel["k5"] == pytest.approx(0.9 * grown5, rel=1e-9)
    assert rel["k6"] == pytest.approx(0.9 * grown6, rel=1e-9)
    assert grown5 > w_u  # k5 did grow, on the LAPACK judge too
    assert _vertex_ok(spec, YAW, {"k5": grown5, "k6": w_u})


def test_certify_design_box_on_the_flown_plant_tightens_by_the_margin(
        flown: tuple[DesignResult, list[str]]) -> None:
    res, _ = flown
    spec, box, gains = res.spec, res.box, res.gains
    # the continuous equivalent (lag + T / 2) over members of gains x q x b x lag, by LAPACK
    g, q, b, lag, _ = _flown_members(spec, box, 400, 9)
    poles = _equivalent_poles("gyro", g, q, b, lag, T_S / 2)
    shift, resid = _margins_np(poles, spec.desired)
    worst = float(shift.max())
    assert certify_design_box(spec, gains, box).passed
    assert certify_design_box(spec, gains, box, margin=0.02).passed
    # a margin that brings the radius below what a member reaches: refused
    margin = spec.radius - worst + 0.01
    assert not certify_design_box(spec, gains, box, margin=margin).passed
    # the gamma line 0.01 right of the nominal vehicle's lag pole (q = 0, b = 1, 20 ms):
    # a margin of 0.02 puts the line left of it, so the nominal count refuses at once
    nom = _equivalent_poles("gyro", np.array([[gains[n] for n in NAMES]]), np.zeros(2),
                            np.ones(3), np.full(3, 0.02), T_S / 2)[0]
    x = float(np.max(nom.real[nom.real < -20]))
    assert float(resid.min()) < x - 0.5  # the members' lag poles spread further than that
    near = dataclasses.replace(spec, gamma=x + 0.01)
    tight = certify_design_box(near, gains, box, margin=0.02)
    assert not tight.passed
    assert tight.segments == 0
    assert tight.reason.startswith("nominal residue pole ")
    assert tight.reason.endswith(f"is not left of the gamma line {x + 0.01 - 0.02}")


def test_the_flown_design_backs_off_until_the_certificate_passes() -> None:
    spec = _flown_spec(inertia_rel=0.01, lag_range_s=(0.018, 0.022))
    messages: list[str] = []
    res = run_design(spec, samples=10, progress=messages.append)
    centre = np.array([res.gains[n] for n in NAMES])
    w_u = res.uniform_half_width
    assert w_u == pytest.approx(_widest(lambda w: _flown_judged(spec, centre,
                                                                {"k5": w, "k6": w}),
                                        tol=1e-6), rel=2e-3)
    grown5 = _bisect(lambda w: _flown_judged(spec, centre, {"k5": w, "k6": w_u}), w_u, 0.5)
    grown6 = _bisect(lambda w: _flown_judged(spec, centre, {"k5": grown5, "k6": w}), w_u, 0.5)
    rel = _rel_widths(res)

    def box_at(factor: float) -> dict[str, tuple[float, float]]:
        return {n: (res.gains[n] - f * res.gains[n], res.gains[n] + f * res.gains[n])
                for n, f in (("k1", 0.0), ("k2", 0.0), ("k3", 0.0), ("k4", 0.0),
                             ("k5", 0.9 * factor * grown5), ("k6", 0.9 * factor * grown6))}

    # the hold's margin is taken on the grown box backed off to 90 %, before any shrinking
    # (zoh_margin's own value is checked against the references in the tests above)
    assert res.zoh_margin == pytest.approx(zoh_margin(spec, box_at(1.0)), rel=1e-9)
    assert abs(res.zoh_margin - zoh_margin(spec, res.box)) > 1e-4
    # then 0.9 x, 0.81 x, ... of it until the certificate passes: the first that does
    m = round(math.log(rel["k5"] / (0.9 * grown5)) / math.log(0.9))
    assert m >= 1
    assert rel["k5"] == pytest.approx(0.9 ** (m + 1) * grown5, rel=1e-9)
    assert rel["k6"] == pytest.approx(0.9 ** (m + 1) * grown6, rel=1e-9)
    for j in range(m):
        assert not certify_design_box(spec, res.gains, box_at(0.9 ** j),
                                      margin=res.zoh_margin).passed
    assert res.certificate.passed
    # the box reported is the one certified with the hold's margin (without it, 0.9 x would
    # already pass: the margin is what shrinks it further here)
    assert certify_design_box(spec, res.gains, res.box, margin=res.zoh_margin).passed
    assert certify_design_box(spec, res.gains, box_at(1.0)).passed
    assert messages[-2] == f"certificate: passed ({res.certificate.segments} boundary segments)"


def test_the_flown_sampled_check_counts_every_member_that_breaks_the_requirement(
        flown: tuple[DesignResult, list[str]]) -> None:
    res, _ = flown
    spec = res.spec
    # yaw's gains +-8 %: some members leave the radius (by hand for the b = 1 quadratic, 0.68)
    box = {n: (v * 0.92, v * 1.08) if n in ("k5", "k6") else (v, v)
           for n, v in res.gains.items()}
    got = sampled_check(spec, box, samples=300, seed=8)
    g, q, b, lag, nv = _flown_members(spec, box, 300, 8)
    shift, resid = _margins_np(_exact_poles("gyro", g, q, b, lag, T_S), spec.desired)
    bad = int(np.sum((shift >= spec.radius) | (resid >= spec.gamma)))
    assert (got.vertices, got.random, got.seed) == (nv, 300, 8) == (80, 300, 8)
    assert 0 < bad < 380
    assert got.violations == bad
    assert got.worst_retained_shift == pytest.approx(float(shift.max()), abs=1e-7)
    assert got.worst_residue_real == pytest.approx(float(resid.max()), abs=1e-7)
    # in chunks of about 25 members (15 chunks): the counts add up the same
    chunked = _sampled_check_flown(spec, box, samples=300, seed=8, chunk=25)
    assert chunked.violations == bad
    assert chunked.worst_retained_shift == pytest.approx(float(shift.max()), abs=1e-7)
    assert chunked.worst_residue_real == pytest.approx(float(resid.max()), abs=1e-7)
    # q at +-0.5 with yaw's gains a point: the worst shift is roll's and pitch's, through q
    wide_q = dataclasses.replace(spec, uncertainty=UncertaintySet("gyro", ((-0.5, 0.5),
                                                                           (-0.5, 0.5))))
    point = {n: (v, v) for n, v in res.gains.items()}
    got = sampled_check(wide_q, point, samples=40, seed=5)
    g, q, b, lag, _ = _flown_members(wide_q, point, 40, 5)
    shift, _ = _margins_np(_exact_poles("gyro", g, q, b, lag, T_S), spec.desired)
    q0, _ = _margins_np(_exact_poles("gyro", g, np.zeros_like(q), b, lag, T_S), spec.desired)
    assert float(shift.max()) > float(q0.max()) + 0.01  # q matters here
    assert got.worst_retained_shift == pytest.approx(float(shift.max()), abs=1e-7)
    # the gamma line alone: right of the lag poles of some members only
    x = float(np.sort(resid)[len(resid) // 2])
    line = dataclasses.replace(spec, gamma=x)
    got = sampled_check(line, res.box, samples=300, seed=1)
    g, q, b, lag, _ = _flown_members(line, res.box, 300, 1)
    shift, resid = _margins_np(_exact_poles("gyro", g, q, b, lag, T_S), line.desired)
    assert float(shift.max()) < spec.radius
    bad = int(np.sum(resid >= x))
    assert 0 < bad < 380
    assert got.violations == bad


def test_certify_design_box_reads_the_spec_s_layout_of_k() -> None:
    """A layout with each axis's gains the other way round (rate gain first): the same
    quadratics with the names exchanged certify alike; read with the paper's layout they
    would put 12 as yaw's angle gain and 45 as its rate gain (s^2 + 45 s + 12, roots far
    from -6 +- 3i)."""
    from mavquad.charpoly import GainStructure

    layout = (("k2", "k1", None, None, None, None), (None, None, "k4", "k3", None, None),
              (None, None, None, None, "k6", "k5"))
    spec = _ideal_spec(fixed={"k1": 4.0, "k2": 8.0, "k3": 8.0, "k4": 17.0},
                       structure=GainStructure(layout))
    gains = {"k1": 4.0, "k2": 8.0, "k3": 8.0, "k4": 17.0, "k5": 12.0, "k6": 45.0}
    box = {n: (v, v) for n, v in gains.items()} | {"k5": (11.88, 12.12), "k6": (44.55, 45.45)}
    assert certify_design_box(spec, gains, box).passed
    # the other reading: roots -44.7 and -0.27, far from -6 +- 3i
    assert np.min(np.abs(np.roots([1.0, 45.0, 12.0]) - P3[0])) > 6


def test_the_flown_certificate_covers_q(flown: tuple[DesignResult, list[str]]) -> None:
    """q in +-0.5 at the design's nominal gains: LAPACK finds members of the continuous
    equivalent whose held pole leaves the radius, so the certificate must refuse (the q box
    enters through the gyroscopic model named in the spec)."""
    res, _ = flown
    spec = dataclasses.replace(res.spec, uncertainty=UncertaintySet("gyro", ((-0.5, 0.5),
                                                                             (-0.5, 0.5))))
    point = {n: (v, v) for n, v in res.gains.items()}
    g, q, b, lag, _ = _flown_members(spec, point, 200, 1)
    shift, _ = _margins_np(_equivalent_poles("gyro", g, q, b, lag, T_S / 2), spec.desired)
    assert float(shift.max()) > spec.radius
    assert not certify_design_box(spec, res.gains, point).passed
