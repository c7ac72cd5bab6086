"""The real-stack plumbing that needs no binary: authority, JSON physics, step fits, launcher."""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, signal

from mavquad.airframe import Airframe
from sitl_bridge.check.stepid import fit_axis
from sitl_bridge.sim.physics import initial_state
from sitl_bridge.stacks.authority import ardupilot_authority, px4_authority, sih_params
from sitl_bridge.stacks.jsonsim import MAGIC, JsonPhysics, thrust_fraction
from sitl_bridge.stacks.launch import SitlMissing, StackProcess, sitl_dir, stop_all


def test_authority_matches_the_export_and_the_measured_allocation() -> None:
    af = Airframe.paper()
    for a in (px4_authority(af), ardupilot_authority(af)):
        assert a.torque_per_unit_nm == pytest.approx(af.max_torque_nm, rel=1e-12)
    sih = sih_params(af)
    # the prototypes' SIH values for the paper's airframe
    assert sih["SIH_T_MAX"] == pytest.approx(2.4517, abs=1e-4)
    assert sih["SIH_L_ROLL"] == pytest.approx(0.00721, abs=1e-5)
    assert sih["SIH_Q_MAX"] == pytest.approx(0.005)
    assert sih["SIH_KDW"] == 0.0


def _hover_pwm() -> int:
    return round(optimize.brentq(lambda x: thrust_fraction(x) - 0.5, 1000, 2000))


def test_json_physics_hovers_and_its_imu_is_consistent() -> None:
    af = Airframe.paper()
    ph = JsonPhysics(af)
    for _ in range(1200):  # 1 s at rest: on the ground, specific force -g on body z
        rep = ph.step((1000, 1000, 1000, 1000), 1 / 1200)
    assert rep["imu"]["accel_body"] == pytest.approx([0, 0, -9.80665])  # type: ignore[index]
    # tilted and thrusting in the air: the only force besides gravity is the thrust along
    # body -z, so the specific force in body axes is (0, 0, -T/m) whatever the attitude
    ph.s = initial_state(0.3, -0.2, 1.0)
    ph.pos = [0.0, 0.0, -10.0]
    ph.thrust_n = 4 * 2.4516625 * 0.5
    hover = _hover_pwm()
    rep = ph.step((hover,) * 4, 1e-6)
    acc = rep["imu"]["accel_body"]  # type: ignore[index]
    assert acc[0] == pytest.approx(0.0, abs=1e-6)
    assert acc[1] == pytest.approx(0.0, abs=1e-6)
    assert acc[2] == pytest.approx(-ph.thrust_n / af.mass_kg, rel=1e-4)


def test_json_physics_torque_per_unit_is_the_airframes() -> None:
    from dataclasses import replace

    af = replace(Airframe.paper(), actuator_tau_s=0.0, jr_kg_m2=0.0)
    ph = JsonPhysics(af)
    ph.pos = [0.0, 0.0, -10.0]

    def pwm_for(frac: float) -> float:
        return float(optimize.brentq(lambda x: thrust_fraction(x) - frac, 1000, 2000))

    # ArduPilot's quad X mixer, a roll command of 0.5: each motor +-0.25 of full thrust
    # around hover (factors +-0.5), motors 1 front-right, 2 back-left, 3 front-left, 4 back-right
    for axis, signs, tmax in ((4, (-1, 1, 1, -1), af.max_torque_roll_nm),
                              (5, (1, -1, 1, -1), af.max_torque_pitch_nm),
                              (6, (1, 1, -1, -1), af.max_torque_yaw_nm)):
        ph.reset()
        ph.pos = [0.0, 0.0, -10.0]
        pwms = tuple(round(pwm_for(0.5 + 0.25 * sgn)) for sgn in signs)
        ph.step(pwms, 1e-4)
        inertia = (af.ixx_kg_m2, af.iyy_kg_m2, af.izz_kg_m2)[axis - 4]
        torque = ph.s[axis] / 1e-4 * inertia
        assert torque == pytest.approx(0.5 * tmax, rel=0.02)  # PWM is whole microseconds


def test_json_server_answers_a_packet_over_udp(tmp_path: Path) -> None:
    from sitl_procs import free_udp_port

    from sitl_bridge.stacks.jsonsim import airframe_json

    port = free_udp_port()
    sp = StackProcess("jsonsim", [sys.executable, "-m", "sitl_bridge.stacks.jsonsim",
                                  "--airframe-json", airframe_json(Airframe.paper()),
                                  "--port", str(port)], tmp_path)
    try:
        sp.wait_for_output("jsonsim: serving", 30)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(5)
            s.sendto(struct.pack("<HHI16H", MAGIC, 1200, 1, *([1000] * 16)), ("127.0.0.1", port))
            first = s.recv(4096)
            s.sendto(struct.pack("<HHI16H", MAGIC, 1200, 1, *([1000] * 16)), ("127.0.0.1", port))
            again = s.recv(4096)
    finally:
        sp.stop()
    assert first == again  # a re-sent frame gets the same answer
    assert first.startswith(b"\n")
    assert first.endswith(b"\n")
    reply = json.loads(first)
    assert reply["timestamp"] == pytest.approx(1 / 1200)
    assert set(reply) == {"timestamp", "imu", "position", "velocity", "quaternion"}
    assert not sp.alive()


def test_stopping_kills_the_whole_process_group(tmp_path: Path) -> None:
    sp = StackProcess("tree", ["/bin/sh", "-c", "sleep 300 & echo child $!; wait"], tmp_path)
    m = sp.wait_for_output(r"child (\d+)", 10)
    child = int(m.group(1))
    stop_all()
    assert not sp.alive()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        raise AssertionError("the child outlived its group")


def test_sitl_setting_names_the_missing_folder(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAVQUAD_SITL_DIR", str(tmp_path / "nope"))
    with pytest.raises(SitlMissing, match="MAVQUAD_SITL_DIR"):
        sitl_dir()
    assert sitl_dir(str(tmp_path)) == tmp_path


@pytest.mark.parametrize(("zeta", "wn"), [(0.7, 2.8), (1.3, 5.0), (0.4, 9.0)])
def test_step_fit_recovers_known_poles(zeta: float, wn: float) -> None:
    rng = np.random.default_rng(7)
    t = np.arange(0, 25, 0.005)
    sp_t = np.arange(0, 25, 0.02)
    sp = np.where((sp_t > 2) & (sp_t < 4.5), 0.15, np.where((sp_t >= 4.5) & (sp_t < 7), -0.15, 0))
    sp = np.where(sp_t > 9.5, np.roll(sp, 375), sp)
    u = sp[np.clip(np.searchsorted(sp_t, t, side="right") - 1, 0, len(sp) - 1)]
    _, y, _ = signal.lsim(([wn * wn], [1, 2 * zeta * wn, wn * wn]), u, t)
    y = y + rng.normal(0, 0.002, len(y))
    fit = fit_axis(t, y, sp_t, sp, 2.0, 24.0)
    want = np.roots([1, 2 * zeta * wn, wn * wn])
    got = np.array(fit.poles)
    assert np.max(np.abs(np.sort_complex(got) - np.sort_complex(want))) < 0.1 * wn
    assert fit.nrmse < 0.1
    assert math.isfinite(fit.pole_sigma)


def test_autopilot_without_binaries_is_one_clear_line(design_json: Path, tmp_path: Path) -> None:
    import subprocess

    out = subprocess.run([sys.executable, "-m", "sitl_bridge.cli", "autopilot", "--stack",
                          "ardupilot", "--design", str(design_json), "--out",
                          str(tmp_path / "o"), "--sitl", str(tmp_path / "none")],
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 2
    assert out.stderr.strip() == (f"sitl-bridge autopilot: error: no SITL folder at "
                                  f"{tmp_path / 'none'} (--sitl)")
    assert not (tmp_path / "o").exists()
