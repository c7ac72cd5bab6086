"""Tests written against the mutants of ``sitl_bridge/params/gains.py`` that no fast test reached
(#17, ``make mutate MODULE=sitl_bridge/params/gains.py``): ``check_ranges``, ``RangeIssue`` and
``export_paramfile`` were tested only through a computed design (9 s). Here they get
hand-made parameter sets and a design document typed by hand (no design run). References:
the documented ranges (PX4 and ArduPilot parameter references, as in ``params.py``) read
off by hand, the mapping P_rate = arm_m k_rate / max torque solved for the max torque,
pymavlink's MAV_PARAM_TYPE_REAL32 and SHA-256 of the canonical JSON from hashlib.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavquad.airframe import Airframe
from mavquad.charpoly import GainStructure
from mavquad.design import LoadedDesign
from mavquad.model import UncertaintySet
from sitl_bridge.params.gains import RangeIssue, check_ranges, export_paramfile

AF = Airframe.paper()
ARM, TMAX = AF.arm_m, AF.max_torque_nm


def _k_rate(p_rate: float, axis: int) -> float:
    """The rate gain (N per rad/s) a normalized P_rate stands for: P_rate tmax / arm."""
    return p_rate * TMAX[axis] / ARM


def test_range_issue_text() -> None:
    assert str(RangeIssue("X_P", 1.23456789, None, 2.5, "why")) == \
        "X_P = 1.23457 outside [-inf, 2.5]: why"
    assert str(RangeIssue("X_P", -0.5, 0.0, None, "why")) == "X_P = -0.5 outside [0, inf]: why"
    assert str(RangeIssue("X_P", 3e-7, 1e-6, 1e6, "c")) == "X_P = 3e-07 outside [1e-06, 1e+06]: c"


def test_check_ranges_px4_names_each_cause() -> None:
    params = {
        "MC_ROLL_P": 15.0,  # documented [0, 12]
        "MC_PITCH_P": 6.0,  # inside: no issue
        "MC_YAW_P": 5.0,  # on the maximum: no issue
        "MC_PITCHRATE_P": 0.001,  # documented [0.01, 0.6]
        "MC_YAWRATE_P": 0.75,  # documented [0, 0.6]: the minimum 0 gives no bound
        "MC_ROLLRATE_I": -1.0,  # [0, inf)
        "SIM_WDOG_S": 20.0,  # [0.02, 10], not a gain
        "NOT_A_PARAM": 1e9,  # unknown: not judged
    }
    issues = check_ranges(params, AF, "px4")
    assert [i.name for i in issues] == ["MC_ROLL_P", "MC_PITCHRATE_P", "MC_YAWRATE_P",
                                        "MC_ROLLRATE_I", "SIM_WDOG_S"]
    by = {i.name: i for i in issues}
    assert (by["MC_ROLL_P"].value, by["MC_ROLL_P"].lo, by["MC_ROLL_P"].hi) == (15.0, 0.0, 12.0)
    assert by["MC_ROLL_P"].cause == (
        "roll P_angle = k1 / k2 is the product over the sum of the roll axis' two closed-loop "
        "poles: the poles the design puts on that axis set it")
    # the max torque that would bring P_rate onto each bound: arm k_rate / bound
    k4 = _k_rate(0.001, 1)
    need = sorted(ARM * k4 / bound for bound in (0.01, 0.6))
    assert by["MC_PITCHRATE_P"].cause == (
        f"pitch P_rate = arm_m * k4 / max_torque_pitch_nm = {ARM:g} m x k4 / {TMAX[1]:g} N m; "
        "the airframe's max torque (or the design's k4) would have to change, e.g. "
        f"max_torque_pitch_nm in [{need[0]:.3g}, {need[1]:.3g}] N m")
    k6 = _k_rate(0.75, 2)
    only = ARM * k6 / 0.6
    assert by["MC_YAWRATE_P"].cause == (
        f"yaw P_rate = arm_m * k6 / max_torque_yaw_nm = {ARM:g} m x k6 / {TMAX[2]:g} N m; "
        "the airframe's max torque (or the design's k6) would have to change, e.g. "
        f"max_torque_yaw_nm in [{only:.3g}, {only:.3g}] N m")
    assert by["MC_ROLLRATE_I"].cause == "set by the design"
    assert (by["MC_ROLLRATE_I"].lo, by["MC_ROLLRATE_I"].hi) == (0.0, None)
    assert by["SIM_WDOG_S"].cause == "set by the design"
    assert str(by["MC_ROLLRATE_I"]) == "MC_ROLLRATE_I = -1 outside [0, inf]: set by the design"


def test_check_ranges_ardupilot_axes_and_bounds() -> None:
    params = {"ATC_ANG_PIT_P": 2.0, "ATC_ANG_YAW_P": 4.0, "ATC_RAT_RLL_P": 0.6,
              "ATC_RAT_YAW_P": 0.05, "ATC_RAT_RLL_I": 0.01}
    issues = check_ranges(params, AF, "ardupilot")
    assert [(i.name, i.lo, i.hi) for i in issues] == [
        ("ATC_ANG_PIT_P", 3.0, 12.0), ("ATC_RAT_RLL_P", 0.01, 0.5), ("ATC_RAT_YAW_P", 0.1, 2.5)]
    assert issues[0].cause.startswith("pitch P_angle = k3 / k4 is the product")
    need = sorted(ARM * _k_rate(0.6, 0) / b for b in (0.01, 0.5))
    assert issues[1].cause.startswith("roll P_rate = arm_m * k2 / max_torque_roll_nm")
    assert issues[1].cause.endswith(f"max_torque_roll_nm in [{need[0]:.3g}, {need[1]:.3g}] N m")
    need = sorted(ARM * _k_rate(0.05, 2) / b for b in (0.1, 2.5))
    assert issues[2].cause.endswith(f"max_torque_yaw_nm in [{need[0]:.3g}, {need[1]:.3g}] N m")
    assert check_ranges({}, AF, "ardupilot") == []


def _design(k_diag: list[tuple[float, float]], tool_version: str | None = "1.2.3"
            ) -> LoadedDesign:
    """A design document typed by hand: only what the export reads is meaningful."""
    st = GainStructure.paper()
    gains = [v for pair in k_diag for v in pair]
    doc: dict[str, object] = {"schema": "mavquad.design/2", "K": st.matrix(gains).tolist(),
                              "note": "hand-made for the export test"}
    if tool_version is not None:
        doc["tool_version"] = tool_version
    return LoadedDesign(doc=doc, airframe=AF, structure=st, k=st.matrix(gains),
                        gains=dict(zip(st.names, gains, strict=True)), box={},
                        desired=(), gamma=0.0, radius=0.0, uncertainty=UncertaintySet("paper"))


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_export_paramfile_header_values_and_issues(flavor: str) -> None:
    # (k_angle, k_rate) per axis, N per rad and N per rad/s; roll's P_angle = 20 is too big
    k_diag = [(20 * 0.02, 0.02), (4 * 0.03, 0.03), (3 * 0.04, 0.04)]
    design = _design(k_diag)
    pf, issues = export_paramfile(design, flavor, "9.9")  # type: ignore[arg-type]
    canonical = json.dumps(design.doc, sort_keys=True, separators=(",", ":")).encode()
    ap = flavor == "ardupilot"
    names = ((("ATC_ANG_RLL_P", "ATC_RAT_RLL_"), ("ATC_ANG_PIT_P", "ATC_RAT_PIT_"),
              ("ATC_ANG_YAW_P", "ATC_RAT_YAW_")) if ap else
             (("MC_ROLL_P", "MC_ROLLRATE_"), ("MC_PITCH_P", "MC_PITCHRATE_"),
              ("MC_YAW_P", "MC_YAWRATE_")))
    want: dict[str, float] = {}
    for i, ((k_angle, k_rate), (angle, prefix)) in enumerate(zip(k_diag, names, strict=True)):
        want[angle] = k_angle / k_rate
        want[prefix + "P"] = ARM * k_rate / TMAX[i]
        want[prefix + "I"] = 0.01 if ap else 0.0
        want[prefix + "D"] = 0.0
        want[prefix + "FF"] = 0.0
        if not ap:
            want[prefix + "K"] = 1.0
    types = dict.fromkeys(want, mavlink.MAV_PARAM_TYPE_REAL32)
    # then the loop settings the design assumes where the stack's stock value differs (#27)
    loop = ({"ATC_RATE_FF_ENAB": (0.0, mavlink.MAV_PARAM_TYPE_INT32),
             "ATC_RAT_YAW_FLTE": (0.0, mavlink.MAV_PARAM_TYPE_REAL32)} if ap else
            {"MC_YAW_TQ_CUTOFF": (0.0, mavlink.MAV_PARAM_TYPE_REAL32)})
    for name, (value, ptype) in loop.items():
        want[name], types[name] = value, ptype
    assert list(pf.values) == list(want)
    for name, value in want.items():
        assert pf.values[name] == pytest.approx(value, rel=1e-12), name
    assert pf.types == types
    angle_hi = 12.0  # both stacks document 12 for the roll angle gain
    assert [(i.name, i.hi) for i in issues] == [(names[0][0], angle_hi)]
    assert pf.comments == [
        f"mavquad design sha256: {hashlib.sha256(canonical).hexdigest()}",
        "mavquad tool version: 1.2.3 (design), sitl-bridge 9.9 (export)",
        f"flavor: {flavor}",
        f"airframe: {AF.name}, arm {ARM:g} m, max torque {TMAX[0]:g} / {TMAX[1]:g} / "
        f"{TMAX[2]:g} N m",
        "mapping: P_angle = k_angle / k_rate (1/s); P_rate = arm * k_rate / max torque "
        "(normalized torque per rad/s); I = D = FF = 0"
        + (" (ArduPilot I at its minimum 0.01)" if ap else ""),
        "loop settings the design assumes (stock values differ): "
        + ("ATC_RATE_FF_ENAB 0 (stock 1); ATC_RAT_YAW_FLTE 0 (stock 2.5)" if ap else
           "MC_YAW_TQ_CUTOFF 0 (stock 2)"),
        f"range issues: 1; {names[0][0]}",
    ]
    assert pf.header_value("flavor") == flavor


def test_export_paramfile_without_a_tool_version_and_without_issues() -> None:
    design = _design([(4 * 0.02, 0.02), (4 * 0.03, 0.03), (2 * 0.04, 0.04)], tool_version=None)
    pf, issues = export_paramfile(design, "px4", "0.1")
    assert issues == []
    assert pf.comments[1] == "mavquad tool version: ? (design), sitl-bridge 0.1 (export)"
    assert pf.comments[-1] == "range issues: 0"
    assert pf.values["MC_YAW_P"] == pytest.approx(2.0, rel=1e-12)
    assert np.isclose(pf.values["MC_ROLLRATE_P"], ARM * 0.02 / TMAX[0], rtol=1e-12)


def test_export_paramfile_lists_every_issue_in_its_header() -> None:
    design = _design([(20 * 0.02, 0.02), (15 * 0.03, 0.03), (2 * 0.04, 0.04)])
    pf, issues = export_paramfile(design, "px4", "0.1")
    assert [i.name for i in issues] == ["MC_ROLL_P", "MC_PITCH_P"]  # 20 and 15 > 12
    assert pf.comments[-1] == "range issues: 2; MC_ROLL_P; MC_PITCH_P"
