"""Each loop element checked open-loop against the stacks' own logs
(:mod:`sitl_bridge.logs.loopcheck`).

The two loop logs are windows of ``sitl-bridge autopilot`` flights cut with
``/work/exp/loopcheck/trim_loops.py`` (the kept values unchanged):

* ``px4-sih-loops.ulg``: PX4 v1.17 SIH, the stock-loop design (``MC_YAW_TQ_CUTOFF`` 2 Hz,
  ``IMU_GYRO_CUTOFF`` 40 Hz) with a rate I of 0.02 on every axis, D 1e-4 / 2e-4 on roll /
  pitch, and roll flown through ``MC_ROLLRATE_K`` 2 (its P halved); three 2 s windows
  around a roll, a pitch and a yaw step.
* ``ardupilot-loops.bin``: ArduCopter 4.7 on our JSON physics, the design's gains (I 0.01),
  pitch D 2e-4, and ``LOG_BITMASK`` with IMU_RAW (the raw gyro, ``GYR``); three 0.75 s
  windows around a roll, a pitch and a yaw step.

On them every element is explained to a residual of 2e-3 or less and a fitted parameter
within 0.5 % of the logged one; each parameter replaced by one 5-10 % off (or a filter that
is there called absent) is flagged, and the untouched elements stay explained. The repo's
own reference logs lack the topics, and the errors say which.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl_bridge.errors import LogError, LogFormatError
from sitl_bridge.logs.loopcheck import (
    EXPLAINED,
    NOT_CHECKABLE,
    NOT_EXPLAINED,
    ElementCheck,
    check_loop_elements,
)

REPO = Path(__file__).resolve().parents[1]
#: Where the loop logs are (to become REPO / "logs" / "loops").
LOOPS_DIR = Path(__file__).resolve().parents[1] / "logs" / "loops"
PX4_LOG = LOOPS_DIR / "px4-sih-loops.ulg"
AP_LOG = LOOPS_DIR / "ardupilot-loops.bin"
#: The values the PX4 flight flew (its upload), to see the fits find them.
PX4_FLOWN = {("rate P", "roll"): 0.00910092145, ("rate D", "roll"): 1e-4,
             ("rate D", "pitch"): 2e-4, ("rate I", "yaw"): 0.02,
             ("yaw torque low-pass", "yaw"): 2.0, ("gyro low-pass", "pitch"): 40.0}
PX4_ELEMENTS = {"gyro low-pass", "rate P", "rate D", "rate I", "yaw torque low-pass",
                "angle P", "loop order"}
AP_ELEMENTS = {"gyro low-pass", "target low-pass", "error low-pass", "rate P", "rate I",
               "rate D", "angle P", "loop order"}


def _by_key(checks: list[ElementCheck]) -> dict[tuple[str, str], ElementCheck]:
    return {(c.element, c.axis): c for c in checks}


@pytest.fixture(scope="module")
def px4() -> dict[tuple[str, str], ElementCheck]:
    return _by_key(check_loop_elements(PX4_LOG))


@pytest.fixture(scope="module")
def ardupilot() -> dict[tuple[str, str], ElementCheck]:
    return _by_key(check_loop_elements(AP_LOG))


def test_px4_every_element_is_checked_and_explained(px4: dict) -> None:
    assert {e for e, _ in px4} == PX4_ELEMENTS
    assert len(px4) == 3 * 6 + 1  # the torque filter is yaw's only
    for (element, _axis), c in px4.items():
        assert c.stack == "px4"
        assert c.source.startswith("src/")
        if element == "loop order":
            continue
        assert c.verdict == EXPLAINED, c
        assert c.residual_rel < 2e-3, c
        assert c.fitted == pytest.approx(c.logged, rel=5e-3, abs=1e-6), c
    for key, flown in PX4_FLOWN.items():
        assert px4[key].logged == pytest.approx(flown, rel=1e-6)
        assert px4[key].fitted == pytest.approx(flown, rel=1e-3)


def test_px4_loop_order_is_measured_against_the_model(px4: dict) -> None:
    from mavquad.stockloop import stack_loop

    for axis in ("roll", "pitch", "yaw"):
        c = px4[("loop order", axis)]
        # the rate controller takes the setpoint of the step before; the setpoint took the
        # attitude of its own step in 2/3 of these steps, of the one before in 1/3
        assert c.fitted == 1.0
        assert "{0: 991, 1: 492}" in c.note
        model = stack_loop("px4").axis_loop(("roll", "pitch", "yaw").index(axis))
        assert c.logged == model.angle_delay_steps
        assert c.verdict == (EXPLAINED if model.angle_delay_steps == 1 else NOT_EXPLAINED)


def test_px4_wrong_parameters_are_flagged() -> None:
    wrong = {"IMU_GYRO_CUTOFF": 42.0, "MC_PITCHRATE_P": 0.0138194 * 1.05,
             "MC_YAWRATE_I": 0.021, "MC_YAW_TQ_CUTOFF": 0.0, "MC_ROLL_P": 4.80386 * 1.10,
             "MC_ROLLRATE_K": 1.0}
    got = _by_key(check_loop_elements(PX4_LOG, params=wrong))
    for key in [("gyro low-pass", a) for a in ("roll", "pitch", "yaw")] + [
            ("rate P", "pitch"), ("rate I", "yaw"), ("yaw torque low-pass", "yaw"),
            ("angle P", "roll"), ("rate P", "roll")]:
        assert got[key].verdict == NOT_EXPLAINED, got[key]
    # the fits still find what flew: the data, not the parameter
    assert got[("gyro low-pass", "roll")].fitted == pytest.approx(40.0, rel=1e-3)
    assert got[("rate P", "pitch")].fitted == pytest.approx(0.0138194, rel=1e-3)
    assert got[("yaw torque low-pass", "yaw")].fitted == pytest.approx(2.0, rel=1e-3)
    assert got[("rate P", "pitch")].residual_rel > 0.03
    # K 1 instead of 2: the roll torque shows twice the gain (its I and D halved too,
    # which the P fit absorbs in part)
    assert got[("rate P", "roll")].fitted == pytest.approx(2 * 0.00910092145, rel=0.02)
    # the elements left alone: the angle loops of the other axes, and pitch's integral
    # (its growth against the logged error), whatever its P
    for key in (("angle P", "pitch"), ("angle P", "yaw"), ("rate I", "pitch")):
        assert got[key].verdict == EXPLAINED, got[key]


def test_px4_log_without_high_rate_setpoints_is_not_checkable() -> None:
    got = _by_key(check_loop_elements(PX4_LOG, params={"SDLOG_PROFILE": 1.0}))
    for axis in ("roll", "pitch", "yaw"):
        assert got[("angle P", axis)].verdict == NOT_CHECKABLE
        assert "SDLOG_PROFILE 1 lacks the high-rate topics" in got[("angle P", axis)].note
        assert got[("gyro low-pass", axis)].verdict == EXPLAINED


def test_ardupilot_every_element_is_checked_and_explained(ardupilot: dict) -> None:
    assert {e for e, _ in ardupilot} == AP_ELEMENTS
    assert len(ardupilot) == 3 * 8
    for c in ardupilot.values():
        assert c.verdict == EXPLAINED, c
        assert c.residual_rel < 2e-3, c
        assert c.fitted == pytest.approx(c.logged, rel=5e-3, abs=1e-6), c
    assert ardupilot[("rate D", "pitch")].fitted == pytest.approx(2e-4, rel=1e-3)
    assert ardupilot[("rate I", "yaw")].fitted == pytest.approx(0.01, rel=1e-3)
    assert ardupilot[("error low-pass", "roll")].fitted == 0.0  # FLTE 0: no filter
    gyro = ardupilot[("gyro low-pass", "roll")]
    assert gyro.fitted == pytest.approx(20.0, rel=2e-3)
    assert "1000 Hz" in gyro.note
    assert "1 tick(s) before" in ardupilot[("target low-pass", "yaw")].note
    assert ardupilot[("loop order", "pitch")].fitted == 1.0


def test_ardupilot_wrong_parameters_are_flagged() -> None:
    wrong = {"INS_GYRO_FILTER": 21.0, "ATC_RAT_PIT_FLTT": 21.0, "ATC_RAT_YAW_FLTE": 2.5,
             "ATC_RAT_RLL_P": 0.0182018 * 1.05, "ATC_RAT_YAW_I": 0.0105,
             "ATC_RAT_PIT_D": 2.1e-4, "ATC_ANG_RLL_P": 4.80386 * 1.05}
    got = _by_key(check_loop_elements(AP_LOG, params=wrong))
    for key in [("gyro low-pass", a) for a in ("roll", "pitch", "yaw")] + [
            ("target low-pass", "pitch"), ("error low-pass", "yaw"), ("rate P", "roll"),
            ("rate I", "yaw"), ("rate D", "pitch"), ("angle P", "roll")]:
        assert got[key].verdict == NOT_EXPLAINED, got[key]
    assert got[("target low-pass", "pitch")].fitted == pytest.approx(20.0, rel=1e-3)
    assert got[("gyro low-pass", "pitch")].fitted == pytest.approx(20.0, rel=2e-3)
    assert got[("error low-pass", "yaw")].residual_rel > 0.05
    for key in (("target low-pass", "roll"), ("rate P", "pitch"), ("angle P", "yaw")):
        assert got[key].verdict == EXPLAINED, got[key]


def test_repo_px4_log_names_the_missing_topics() -> None:
    with pytest.raises(LogError, match=r"px4-sih-design\.ulg: no loop element can be "
                                       r"checked: the log has no sensor_combined, "
                                       r"vehicle_rates_setpoint, vehicle_torque_setpoint"):
        check_loop_elements(REPO / "logs" / "px4-sih-design.ulg")


def test_repo_ardupilot_log_names_the_missing_records() -> None:
    with pytest.raises(LogError, match=r"the log has no PIDR, PIDP, PIDY records"):
        check_loop_elements(REPO / "logs" / "ardupilot-json-design.bin")


def test_unreadable_logs_raise_one_line_errors(tmp_path: Path) -> None:
    text = tmp_path / "notes.ulg"
    text.write_text("not a log\n")
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35\x01" + b"\xff" * 64)
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(PX4_LOG.read_bytes()[:3000])
    for path, kind in ((text, LogFormatError), (bad, LogFormatError), (cut, LogError),
                       (REPO / "logs" / "flight_correct.mcap", LogFormatError)):
        with pytest.raises(kind) as info:
            check_loop_elements(path)
        assert "\n" not in str(info.value)
        assert str(path) in str(info.value)
