"""Tests written against the mutants of ``mavquad/verdict.py`` that survived its tests (#17,
``make mutate MODULE=mavquad/verdict.py``). Every number below is derived by hand from
the rule of the module docstring (bounds ``e -+ z sigma`` against the radius, ``Re -+ z
sigma`` against gamma), on values exact in binary so that each boundary is hit exactly.
"""

from __future__ import annotations

import math

import pytest

from mavquad.verdict import PoleDecision, decide

RADIUS, GAMMA, Z = 0.25, -3.0, 2.0

#: (designed or None, identified, sigma) and the decision each must get, by hand.
CASES = [
    # retained, hi = 0 + 2 x 0.125 = 0.25 = radius exactly: inside (hi <= radius)
    (-2.0, -2.0, 0.125, "inside", 0.0, 0.0, 0.25),
    # retained, lo = 0.5 - 0.25 = 0.25 = radius exactly: undecided (outside needs lo > radius)
    (-4.0, -4.5, 0.125, "undecided", 0.5, 0.25, 0.75),
    # retained, e = 1, lo = 0.75 > radius: outside
    (-6.0, -7.0, 0.125, "outside", 1.0, 0.75, 1.25),
    # retained, e = 5/16, bounds 1/8 .. 1/2: undecided
    (-8.0 + 1j, -8.3125 + 1j, 0.09375, "undecided", 0.3125, 0.125, 0.5),
    # residues: hi = -3.25 + 0.25 = gamma exactly: undecided (left needs hi < gamma)
    (None, -3.25, 0.125, "undecided", -0.25, -3.5, -3.0),
    # residue, lo = -2.75 - 0.25 = gamma exactly: undecided (right needs lo > gamma)
    (None, -2.75, 0.125, "undecided", 0.25, -3.0, -2.5),
    (None, -9.0, 0.125, "left", -6.0, -9.25, -8.75),
    (None, -1.0 + 5j, 0.125, "right", 2.0, -1.25, -0.75),
    (None, -3.0625, 0.125, "undecided", -0.0625, -3.3125, -2.8125),
    (None, -3.0 - 7j, 0.125, "undecided", 0.0, -3.25, -2.75),  # on gamma: need = 0
]


def test_every_status_at_and_past_its_boundary_with_exact_reasons() -> None:
    designed = [c[0] for c in CASES if c[0] is not None]
    v = decide(designed, [c[1] for c in CASES], [c[2] for c in CASES], RADIUS, GAMMA, Z)
    assert v.verdict == "FAIL"
    assert v.z == Z
    want = [PoleDecision("retained" if d is not None else "residue", complex(p), s,
                         None if d is None else complex(d), e, lo, hi, status)
            for d, p, s, status, e, lo, hi in CASES]
    assert v.poles == want
    assert v.reasons == [
        "pole -7.000+0.000i is 1.000 from -6.000+0.000i: at least 0.750 > radius 0.25 at "
        "2 sigma",
        "residue -1.000+5.000i is right of gamma -3 even at 2 sigma (Re >= -1.250)",
        # need = |radius - e| / z = 0.125, more = (sigma / need)^2 = 1
        "pole -4.500+0.000i undecided: error 0.500 +- 2 x 0.1250 straddles radius 0.25; "
        "deciding needs sigma < 0.1250 (about 1x the information: a longer flight, "
        "excitation, more resets)",
        # need = 0.0625 / 2 = 0.03125, more = (0.09375 / 0.03125)^2 = 9
        "pole -8.312+1.000i undecided: error 0.312 +- 2 x 0.0938 straddles radius 0.25; "
        "deciding needs sigma < 0.0312 (about 9x the information: a longer flight, "
        "excitation, more resets)",
        # need = |Re - gamma| / z = 0.125, more = 1
        "pole -3.250+0.000i undecided: Re -3.250 +- 2 x 0.1250 straddles gamma -3; "
        "deciding needs sigma < 0.1250 (about 1x the information: a longer flight, "
        "excitation, more resets)",
        "pole -2.750+0.000i undecided: Re -2.750 +- 2 x 0.1250 straddles gamma -3; "
        "deciding needs sigma < 0.1250 (about 1x the information: a longer flight, "
        "excitation, more resets)",
        # need = 0.0625 / 2 = 0.03125, more = (0.125 / 0.03125)^2 = 16
        "pole -3.062+0.000i undecided: Re -3.062 +- 2 x 0.1250 straddles gamma -3; "
        "deciding needs sigma < 0.0312 (about 16x the information: a longer flight, "
        "excitation, more resets)",
        # on the gamma line: no sigma decides it
        "pole -3.000-7.000i undecided: Re -3.000 +- 2 x 0.1250 straddles gamma -3; "
        "deciding needs sigma < 0.0000 (about infx the information: a longer flight, "
        "excitation, more resets)",
    ]


def test_each_designed_pole_takes_a_pole_not_yet_taken() -> None:
    # both designed poles are nearest -2.0: the second must take -2.5 (0.4375 away)
    v = decide([-2.0, -2.0625], [-2.0, -2.5, -9.0], [0.0078125] * 3, RADIUS, GAMMA, Z)
    assert [p.identified for p in v.poles] == [-2.0, -2.5, -9.0]
    assert v.poles[1].error == 0.4375
    assert v.poles[1].status == "outside"
    assert v.verdict == "FAIL"
    ok = decide([-2.0], [-2.0, -9.0], [0.0078125] * 2, RADIUS, GAMMA, Z)
    assert (ok.verdict, ok.reasons) == ("PASS", [])
    assert decide([-2.0], [-2.0, -3.25], [0.0078125, 0.125], RADIUS, GAMMA,
                  Z).verdict == "INCONCLUSIVE"


def test_pole_decisions_as_json() -> None:
    retained = PoleDecision("retained", -2 + 1j, 0.1, -2 + 1.5j, 0.5, 0.2, 0.8, "outside")
    assert retained.to_json() == {"kind": "retained", "identified": [-2.0, 1.0], "sigma": 0.1,
                                  "error": 0.5, "bound": [0.2, 0.8], "status": "outside",
                                  "designed": [-2.0, 1.5]}
    residue = PoleDecision("residue", complex(-9), 0.1, None, -6.0, -9.3, -8.7, "left")
    assert residue.to_json() == {"kind": "residue", "identified": [-9.0, 0.0], "sigma": 0.1,
                                 "error": -6.0, "bound": [-9.3, -8.7], "status": "left"}
    assert math.isfinite(residue.to_json()["sigma"])


@pytest.mark.parametrize("z", [1.0, 3.0])
def test_the_confidence_multiplier_is_reported(z: float) -> None:
    assert decide([-2.0], [-2.0, -9.0], [0.01, 0.01], RADIUS, GAMMA, z).z == z
