"""The stack loops a design is made for (mavquad.stockloop) and the retune onto them
(mavquad.stacktune)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mavquad.airframe import Airframe, load_airframe, shipped_airframes
from mavquad.errors import DesignInputError, InfeasibleDesign
from mavquad.stackloop import AxisLoop, loop_poles
from mavquad.stacktune import fastest_axis, nearest_pole, retune_axis
from mavquad.stockloop import STOCK_SETTINGS, stack_loop, stack_loop_from_dict

REPO = Path(__file__).resolve().parents[1]
LEGACY = json.loads((REPO / "logs" / "design-px4.json").read_text())
B = np.array(LEGACY["b"])
K = np.array(LEGACY["K"])


def test_stock_px4_loop_has_the_stock_filters_where_they_sit():
    sl = stack_loop("px4")
    assert sl.settings == STOCK_SETTINGS["px4"]
    roll, pitch, yaw = sl.loops()
    assert roll.gyro_lp_hz == pitch.gyro_lp_hz == yaw.gyro_lp_hz == 40.0
    assert roll.output_lp_hz == pitch.output_lp_hz == 0.0
    assert yaw.output_lp_hz == 2.0
    assert sl.rate_hz == 250.0
    assert yaw.motor == "euler"


def test_values_override_the_stock_settings_and_absent_ones_stay_stock():
    sl = stack_loop("px4", {"MC_YAW_TQ_CUTOFF": 0.0, "MC_ROLL_P": 9.0})
    assert sl.settings == {"IMU_GYRO_CUTOFF": 40.0, "MC_YAW_TQ_CUTOFF": 0.0}
    assert stack_loop_from_dict(sl.to_dict()) == sl


@pytest.mark.parametrize(("doc", "needle"), [
    ({"stack": "px4"}, "settings"),
    ({"stack": "betaflight", "settings": {}, "rate_hz": 250.0, "motor": "euler"},
     "no loop model"),
    ({"stack": "px4", "settings": {"IMU_GYRO_CUTOFF": -1.0}, "rate_hz": 250.0,
      "motor": "euler"}, "IMU_GYRO_CUTOFF"),
    ({"stack": "px4", "settings": {}, "rate_hz": 250.0, "motor": "rk4"}, "motor"),
    ([], "object"),
])
def test_a_malformed_stack_loop_entry_is_named(doc, needle):
    with pytest.raises(DesignInputError, match=needle):
        stack_loop_from_dict(doc)


@pytest.mark.parametrize(("axis", "want"), [(1, -3.0 + 0j), (2, -2.0 + 2j)])
@pytest.mark.parametrize("yaw_cutoff_hz", [0.0, 2.0])
def test_retune_retains_the_desired_pole_in_the_stack_loop(axis, want, yaw_cutoff_hz):
    loop = stack_loop("px4", {"MC_YAW_TQ_CUTOFF": yaw_cutoff_hz}).axis_loop(axis)
    ka0, kr0 = K[axis, 2 * axis], K[axis, 2 * axis + 1]
    before = nearest_pole(loop_poles(loop, B[axis] * ka0, B[axis] * kr0, 0.02), want)
    assert abs(before - want) > 0.01  # the lumped design misses it in the stack loop
    ka, kr = retune_axis(loop, 0.02, B[axis], ka0, kr0, [want, want.conjugate()])
    after = nearest_pole(loop_poles(loop, B[axis] * ka, B[axis] * kr, 0.02), want)
    assert abs(after - want) < 1e-9


def test_the_stock_yaw_filter_needs_a_real_retune_and_it_stays_stable():
    loop = stack_loop("px4").axis_loop(2)
    ka, kr = retune_axis(loop, 0.02, B[2], K[2, 4], K[2, 5], [-2 + 2j, -2 - 2j])
    assert 0.5 < ka / K[2, 4] < 0.8
    assert 0.7 < kr / K[2, 5] < 0.95
    rest = [z for z in loop_poles(loop, B[2] * ka, B[2] * kr, 0.02) if abs(abs(z.imag) - 2) > 1e-6]
    assert max(z.real for z in rest) < -3.0


def test_retune_refuses_more_than_one_pole_per_axis():
    with pytest.raises(InfeasibleDesign, match="one real pole or one pair"):
        retune_axis(AxisLoop(250.0), 0.02, B[1], K[1, 2], K[1, 3], [-3.0, -4.0])


def test_nothing_retained_keeps_the_gains():
    assert retune_axis(AxisLoop(250.0), 0.02, B[0], 1.0, 2.0, []) == (1.0, 2.0)


def test_fastest_axis_moves_the_slowest_pole_left():
    loop = stack_loop("px4").axis_loop(2)
    af = load_airframe("px4-sih-quad")
    b = af.b()[2]
    start = (0.05, 0.05)
    before = loop_poles(loop, b * start[0], b * start[1], 0.05).real.max()
    ka, kr, best = fastest_axis(loop, 0.05, b, *start)
    assert best < before - 0.5
    assert best == pytest.approx(loop_poles(loop, b * ka, b * kr, 0.05).real.max())


def test_the_sih_quad_ships_with_its_simulator_defaults():
    assert "px4-sih-quad" in shipped_airframes()
    af = load_airframe("px4-sih-quad")
    assert (af.ixx_kg_m2, af.iyy_kg_m2, af.izz_kg_m2, af.mass_kg, af.arm_m,
            af.actuator_tau_s) == (0.025, 0.025, 0.03, 1.0, 0.2, 0.05)
    # PX4's quad-X allocation: 2 sqrt(2) L T_MAX per unit roll, 4 Q_MAX per unit yaw
    assert af.max_torque_roll_nm == pytest.approx(2 * np.sqrt(2) * 0.2 * 5.0)
    assert af.max_torque_yaw_nm == pytest.approx(4 * 0.1)


def test_the_sih_damper_enters_the_euler_rate_update_only():
    from mavquad.stackloop import loop_matrix

    f = loop_matrix(AxisLoop(250.0, motor="euler", drag_1_s=1.0), 1.0, 2.0, 0.05)
    f0 = loop_matrix(AxisLoop(250.0, motor="euler"), 1.0, 2.0, 0.05)
    diff = f - f0
    assert diff[1, 1] == pytest.approx(-1.0 / 250.0)  # omega += T (a - drag omega)
    diff[1, 1] = 0.0
    assert not diff.any()
    with pytest.raises(DesignInputError, match="Euler"):
        AxisLoop(250.0, motor="zoh", drag_1_s=1.0)


def test_a_lumped_design_refuses_an_airframe_with_a_damper():
    from mavquad.design import default_spec

    with pytest.raises(DesignInputError, match="angular damper"):
        default_spec(load_airframe("px4-sih-quad"))
    spec = default_spec(load_airframe("px4-sih-quad"), stack_loop=stack_loop("px4"))
    assert spec.airframe.drag_1_s(0) == pytest.approx(0.025 / 0.025)
    # an airframe without one keeps its document as it was (no new key)
    assert "angular_drag_nm_s" not in Airframe.paper().to_dict()
