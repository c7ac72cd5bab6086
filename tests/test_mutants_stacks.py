"""Tests written against the mutants of ``mavquad/stacks.py`` and ``mavquad/_checks.py``
(#17, ``make mutate MODULE=mavquad/stacks.py``, ``MODULE=mavquad/_checks.py``). References
by hand: the cascade mapping ``P_angle = k_angle / k_rate`` and ``P_rate = l k_rate /
tmax`` of the module's docstring with round numbers, the stacks' documented ranges as
published (ArduPilot Copter and PX4 parameter references), and the checker's messages.
"""

from __future__ import annotations

import numpy as np
import pytest

from mavquad._checks import as_matrix
from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError, ShapeError
from mavquad.stacks import STACK_LIMITS, CascadeLimits, stack_limits

#: arm 0.1 m and torque authority 0.5 / 0.25 / 0.1 N m: P_rate = 0.1 k_rate / tmax.
AF = Airframe(ixx_kg_m2=1e-3, iyy_kg_m2=1e-3, izz_kg_m2=2e-3, mass_kg=1.0, arm_m=0.1,
              omega_r_rad_s=0.0, jr_kg_m2=0.0, max_torque_roll_nm=0.5,
              max_torque_pitch_nm=0.25, max_torque_yaw_nm=0.1)
LIMITS = CascadeLimits("Test", (("A0", 2.0, 4.0), ("A1", 2.0, 4.0), ("A2", 1.0, 2.0)),
                       (("R0", 0.1, 0.2), ("R1", 0.1, 0.2), ("R2", 0.5, 1.0)))


def test_published_ranges() -> None:
    ap, px4 = STACK_LIMITS["ardupilot"], STACK_LIMITS["px4"]
    assert ap.stack == "ArduPilot"
    assert px4.stack == "PX4"
    assert ap.angle_p == (("ATC_ANG_RLL_P", 3.0, 12.0), ("ATC_ANG_PIT_P", 3.0, 12.0),
                          ("ATC_ANG_YAW_P", 3.0, 12.0))
    assert ap.rate_p == (("ATC_RAT_RLL_P", 0.01, 0.5), ("ATC_RAT_PIT_P", 0.01, 0.5),
                         ("ATC_RAT_YAW_P", 0.1, 2.5))
    assert px4.angle_p == (("MC_ROLL_P", 0.0, 12.0), ("MC_PITCH_P", 0.0, 12.0),
                           ("MC_YAW_P", 0.0, 5.0))
    assert px4.rate_p == (("MC_ROLLRATE_P", 0.01, 0.5), ("MC_PITCHRATE_P", 0.01, 0.6),
                          ("MC_YAWRATE_P", 0.0, 0.6))
    assert stack_limits("px4") is px4
    with pytest.raises(DesignInputError, match=r"^unknown stack 'inav'; use one of "
                                               r"ardupilot, px4$"):
        stack_limits("inav")


@pytest.mark.parametrize(("axis", "k_angle", "k_rate", "want"), [
    # k_rate 1.5 on roll: P_rate = 0.1 * 1.5 / 0.5 = 0.3 > 0.2; P_angle = 3 inside
    (0, 4.5, 1.5, "needs R0 = 0.3 per rad/s, outside Test's documented [0.1, 0.2]"),
    (0, 4.5, 0.75, "needs A0 = 6 1/s, outside Test's documented [2, 4]"),  # 4.5 / 0.75
    (1, 2.5, 0.5, "needs A1 = 5 1/s, outside Test's documented [2, 4]"),
    (1, 0.75, 0.5, "needs A1 = 1.5 1/s, outside Test's documented [2, 4]"),
    (1, 2.0, 0.5, ""),  # P_angle 4 and P_rate 0.2: both on their upper ends, inside
    (1, 1.0, 0.5, ""),  # P_angle 2 on its lower end
    (2, 1.0, 0.5, ""),  # yaw: P_angle 2, P_rate 0.1 * 0.5 / 0.1 = 0.5, both on ends
    (2, 0.375, 0.25, "needs R2 = 0.25 per rad/s, outside Test's documented [0.5, 1]"),
    (2, 0.0, 0.0, "R2 would be 0"),
])
def test_violation_by_hand(axis: int, k_angle: float, k_rate: float, want: str) -> None:
    assert LIMITS.violation(axis, k_angle, k_rate, AF) == want


def test_as_matrix_shapes_values_and_messages() -> None:
    got = as_matrix([[1, 2], [3, 4]], "M", (2, None))
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, [[1.0, 2.0], [3.0, 4.0]])
    assert as_matrix(5, "s", ()).shape == ()
    assert as_matrix([1, 2], "i", (2,), dtype=int).dtype.kind == "i"
    for value, shape, message in (
            ([1.0, 2.0], (3,), r"^v must have shape 3, got 2$"),
            ([[1.0, 2.0]], (2,), r"^v must have shape 2, got 1x2$"),
            ([1.0, 2.0], (None, 2), r"^v must have shape nx2, got 2$"),
            ([[1.0, 2.0, 3.0]], (None, 2), r"^v must have shape nx2, got 1x3$"),
            ([1.0], (), r"^v must have shape scalar, got 1$"),
            (3.0, (1,), r"^v must have shape 1, got scalar$"),
            ([1.0, float("nan")], (2,), r"^v must be finite, got array\(\[ 1., nan\]\)$"),
            ([1.0, float("inf")], (2,), r"^v must be finite, got array\(\[ 1., inf\]\)$")):
        with pytest.raises(ShapeError, match=message):
            as_matrix(value, "v", shape)
    with pytest.raises(ShapeError, match=r"^v must be numeric, got str: could not convert"):
        as_matrix("x", "v", ())
    with pytest.raises(ShapeError, match=r"^v must be numeric, got dict: "):
        as_matrix({"a": 1}, "v", ())
