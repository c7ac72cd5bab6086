"""Parameter export and verified upload against the real vehicle process on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from sitl_procs import free_udp_port, running_sim

from mavquad.design import design_from_dict
from sitl_bridge.link.client import identify
from sitl_bridge.link.transport import open_link
from sitl_bridge.params.definitions import definitions
from sitl_bridge.params.files import ParamFile, read_params, write_params
from sitl_bridge.params.gains import k_to_params
from sitl_bridge.params.upload import read_param, set_param


def bridge(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_bridge.cli", *args],
                          capture_output=True, text=True, timeout=timeout, check=False)


def vehicle_params(port: int, names: list[str]) -> dict[str, float]:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254,
                                      dialect="common")
    try:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        conn.wait_heartbeat(timeout=5)
        out: dict[str, float] = {}
        for n in names:
            for _ in range(3):
                conn.mav.param_request_read_send(1, 1, n.encode(), -1)
                deadline = time.monotonic() + 1
                while time.monotonic() < deadline and n not in out:
                    m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
                    if m is not None and m.param_id == n:
                        out[n] = m.param_value
                if n in out:
                    break
        return out
    finally:
        conn.close()


@pytest.fixture
def exported(design_json: Path, tmp_path: Path) -> Path:
    out = bridge("params", "export", str(design_json), "--flavor", "px4", "-o",
                 str(tmp_path / "design.params"))
    assert out.returncode == 0, out.stderr
    return tmp_path / "design.params"


def test_export_carries_design_identity(exported: Path, design_json: Path) -> None:
    from mavquad.design import design_hash

    pf = read_params(exported)
    doc = json.loads(design_json.read_text())
    assert pf.header_value("mavquad design sha256") == design_hash(doc)
    d = design_from_dict(doc)
    want = k_to_params(d.k, d.airframe, "px4")
    want["MC_YAW_TQ_CUTOFF"] = 0.0  # the loop setting the design assumes (stock 2 Hz)
    assert set(pf.values) == set(want)
    for n, v in want.items():
        assert pf.values[n] == pytest.approx(v, rel=1e-7)  # float32 in the file


def test_strict_export_refuses_out_of_range(ideal_design_json: Path, tmp_path: Path) -> None:
    # the paper's-plant design: its pitch pair needs an angle P of 2.38 on ArduPilot
    out = bridge("params", "export", str(ideal_design_json), "--flavor", "ardupilot", "--strict",
                 "-o", str(tmp_path / "a.parm"))
    assert out.returncode == 2
    assert "ATC_ANG_PIT_P = 2.37572 outside [3, 12]" in out.stderr
    assert not (tmp_path / "a.parm").exists()
    lax = bridge("params", "export", str(ideal_design_json), "--flavor", "ardupilot",
                 "-o", str(tmp_path / "a.parm"))
    assert lax.returncode == 0
    assert "warning: ATC_RAT_YAW_P" in lax.stderr


def test_full_upload_and_verify(exported: Path, design_json: Path) -> None:
    port = free_udp_port()
    with running_sim(port) as sim:
        out = bridge("params", "upload", str(exported), "--connect", f"udpout:127.0.0.1:{port}",
                     "--design", str(design_json))
        assert out.returncode == 0, out.stdout + out.stderr
        assert "19 parameters set and verified" in out.stdout
        want = read_params(exported).values
        got = vehicle_params(port, list(want))
    for n, v in want.items():
        assert got[n] == pytest.approx(v, rel=1e-7, abs=0)
    rollback = read_params(exported.with_name("design.rollback.params"))
    assert rollback.values["MC_ROLLRATE_P"] == pytest.approx(0.15)  # the vehicle's old value
    assert "19 parameters set (0 refused)" in sim.stdout


def test_refused_value_is_rolled_back_and_reported(exported: Path, design_json: Path,
                                                   tmp_path: Path) -> None:
    pf = read_params(exported)
    bad = ParamFile(comments=pf.comments)
    for n, v in pf.values.items():
        bad.values[n], bad.types[n] = v, 9
    bad.values["MC_YAWRATE_K"] = 7.5  # above the documented maximum 5: a strict vehicle refuses
    path = tmp_path / "bad.params"
    write_params(path, bad)
    port = free_udp_port()
    with running_sim(port, "--strict-params"):
        out = bridge("params", "upload", str(path), "--connect", f"udpout:127.0.0.1:{port}",
                     "--design", str(design_json), "--force", "--allow-out-of-range",
                     "--retries", "2")
        got = vehicle_params(port, list(pf.values))
    assert out.returncode == 5, out.stdout + out.stderr
    assert "MC_YAWRATE_K: vehicle kept 1, refused 7.5" in out.stdout
    assert "restored and verified" in out.stdout
    assert "refused" in out.stdout
    assert "restored" in out.stdout
    # every parameter is back on the vehicle's old (default) value
    assert got["MC_ROLLRATE_P"] == pytest.approx(0.15)
    assert got["MC_ROLL_P"] == pytest.approx(4.0)
    assert got["MC_YAWRATE_K"] == pytest.approx(1.0)


def test_outside_the_box_is_refused_before_sending(exported: Path, design_json: Path,
                                                   tmp_path: Path) -> None:
    pf = read_params(exported)
    pf.values["MC_ROLLRATE_P"] *= 1.5  # k2 well outside its certified +-0.95 %
    path = tmp_path / "outside.params"
    write_params(path, pf)
    port = free_udp_port()
    with running_sim(port) as sim:
        out = bridge("params", "upload", str(path), "--connect", f"udpout:127.0.0.1:{port}",
                     "--design", str(design_json))
    assert out.returncode == 5
    assert "refused before sending anything" in out.stdout
    assert "k2 =" in out.stdout
    assert "outside the certified box" in out.stdout
    assert "0 parameters set (0 refused)" in sim.stdout  # no PARAM_SET reached the vehicle


def test_a_design_whose_certificate_failed_is_not_uploaded_without_force(
        design_json: Path, tmp_path: Path) -> None:
    """`mavquad design` writes a document whose certificate failed (and exits 1): its export
    says so, and an upload against it sends nothing unless forced, as for gains outside a
    certified box."""
    doc = json.loads(design_json.read_text())
    doc["certificate"]["passed"] = False
    doc["certificate"]["reason"] = "no box can be certified for these poles on this plant"
    failed = tmp_path / "failed.json"
    failed.write_text(json.dumps(doc))
    params = tmp_path / "failed.params"
    ex = bridge("params", "export", str(failed), "-o", str(params))
    assert ex.returncode == 0, ex.stderr
    assert ex.stderr.startswith(
        f"sitl-bridge params export: warning: {failed}: the design's certificate FAILED (no box "
        "can be certified for these poles on this plant): these gains are not guaranteed")
    port = free_udp_port()
    with running_sim(port) as sim:
        args = ("params", "upload", str(params), "--connect", f"udpout:127.0.0.1:{port}",
                "--design", str(failed))
        refused = bridge(*args)
        forced = bridge(*args, "--force")
    assert refused.returncode == 5, refused.stdout + refused.stderr
    assert ("refused before sending anything: the design's certificate FAILED (no box can be "
            "certified for these poles on this plant)") in refused.stdout
    assert forced.returncode == 0, forced.stdout + forced.stderr
    assert "warning (--force): the design's certificate FAILED" in forced.stderr
    assert "19 parameters set and verified" in forced.stdout
    assert "19 parameters set (0 refused)" in sim.stdout  # the forced upload's, only


def test_download(tmp_path: Path) -> None:
    port = free_udp_port()
    with running_sim(port, "--flavor", "ardupilot"):
        out = bridge("params", "download", "--connect", f"udpout:127.0.0.1:{port}", "-o",
                     str(tmp_path / "all.parm"))
    assert out.returncode == 0, out.stderr
    pf = read_params(tmp_path / "all.parm")
    assert pf.values["ATC_ANG_RLL_P"] == pytest.approx(4.5)
    assert pf.values["SIM_CTRL_HZ"] == 250
    assert pf.values["ATC_RAT_YAW_FLTE"] == pytest.approx(2.5)  # a loop setting, stock
    assert len(pf.values) == 28  # 15 gains, 9 loop settings, 4 of the simulator


def test_ardupilot_flavor_upload_uses_c_cast(design_json: Path, tmp_path: Path) -> None:
    d = design_from_dict(json.loads(design_json.read_text()))
    full = k_to_params(d.k, d.airframe, "ardupilot")
    pf = ParamFile(comments=["roll axis only: in ArduPilot's ranges"])
    for n in ("ATC_ANG_RLL_P", "ATC_RAT_RLL_P", "ATC_RAT_RLL_I", "ATC_RAT_RLL_D"):
        pf.values[n], pf.types[n] = full[n], 9
    path = tmp_path / "roll.parm"
    write_params(path, pf)
    port = free_udp_port()
    with running_sim(port, "--flavor", "ardupilot"):
        out = bridge("params", "upload", str(path), "--connect", f"udpout:127.0.0.1:{port}",
                     "--force")
        got = vehicle_params(port, list(pf.values))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "C-cast parameter encoding" in out.stderr
    for n, v in pf.values.items():
        assert got[n] == pytest.approx(v, rel=1e-7)


def test_upload_while_a_ground_station_is_connected(exported: Path, design_json: Path) -> None:
    api, gport = free_udp_port(), free_udp_port()
    with running_sim(api, "--gcs", f"udpin:127.0.0.1:{gport}") as sim:
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gport}", source_system=250,
                                         dialect="common")
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
            assert gcs.wait_heartbeat(timeout=30) is not None
            gcs.mav.param_request_list_send(1, 1)  # the GCS is busy with its own list
            out = bridge("params", "upload", str(exported), "--connect",
                         f"udpout:127.0.0.1:{api}", "--design", str(design_json))
            names = {d.name for d in definitions("px4")}
            seen: set[str] = set()
            deadline = time.monotonic() + 30
            while seen != names and time.monotonic() < deadline:
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
                if m is not None:
                    seen.add(m.param_id)
        finally:
            gcs.close()
    assert out.returncode == 0, out.stdout + out.stderr
    assert "19 parameters set and verified" in out.stdout
    assert "19 parameters set (0 refused)" in sim.stdout
    assert seen == names  # the GCS got its whole list, an upload on the other link meanwhile


def _with(exported: Path, tmp_path: Path, **changes: float) -> Path:
    pf = read_params(exported)
    pf.values.update(changes)
    path = tmp_path / "changed.params"
    write_params(path, pf)
    return path


def test_out_of_range_is_refused_by_the_upload_not_the_vehicle(exported: Path,
                                                                design_json: Path,
                                                                tmp_path: Path) -> None:
    path = _with(exported, tmp_path, MC_YAWRATE_K=7.5)
    port = free_udp_port()
    with running_sim(port) as sim:  # the vehicle, like the real PX4, would take it
        out = bridge("params", "upload", str(path), "--connect", f"udpout:127.0.0.1:{port}",
                     "--design", str(design_json), "--force")
        assert out.returncode == 5, out.stdout + out.stderr
        assert ("MC_YAWRATE_K = 7.5 is outside px4's documented range [0.01, 5]"
                in out.stdout)
        assert "refused before sending anything" in out.stdout
        asked = bridge("params", "upload", str(path), "--connect", f"udpout:127.0.0.1:{port}",
                       "--design", str(design_json), "--force", "--allow-out-of-range")
        got = vehicle_params(port, ["MC_YAWRATE_K"])
    assert asked.returncode == 0, asked.stdout + asked.stderr
    assert "19 parameters set and verified" in asked.stdout
    assert "saved by the vehicle" in asked.stdout  # a PX4 is asked to persist
    assert got["MC_YAWRATE_K"] == pytest.approx(7.5)  # real-stack semantics: accepted
    assert "19 parameters set (0 refused)" in sim.stdout


def test_unknown_name_fails_before_anything_is_sent(exported: Path, design_json: Path,
                                                    tmp_path: Path) -> None:
    pf = read_params(exported)
    pf.values["MC_NO_SUCH"], pf.types["MC_NO_SUCH"] = 1.0, 9
    path = tmp_path / "unknown.params"
    write_params(path, pf)
    port = free_udp_port()
    with running_sim(port) as sim:
        out = bridge("params", "upload", str(path), "--connect", f"udpout:127.0.0.1:{port}",
                     "--design", str(design_json))
    assert out.returncode == 5, out.stdout + out.stderr
    assert "the vehicle has no parameter MC_NO_SUCH (its list has 25)" in out.stdout
    assert "0 parameters set (0 refused)" in sim.stdout


def test_non_finite_values_are_never_sent(exported: Path, tmp_path: Path) -> None:
    from sitl_bridge.link.transport import open_link
    from sitl_bridge.params.upload import upload

    pf = read_params(exported)
    pf.values["MC_ROLL_P"] = float("inf")  # a PX4 would accept it, then fail to save
    link = open_link(f"udpout:127.0.0.1:{free_udp_port()}")  # nobody there: nothing is asked
    try:
        rep = upload(link, pf, design=None, force=True, allow_out_of_range=True,
                     rollback_path=tmp_path / "rb.params")
    finally:
        link.close()
    assert not rep.ok
    assert rep.message == "refused before sending anything: MC_ROLL_P = inf is not finite"
    assert not (tmp_path / "rb.params").exists()


def test_silent_udpout_gets_the_first_client_hint(tmp_path: Path) -> None:
    out = bridge("params", "download", "--connect", f"udpout:127.0.0.1:{free_udp_port()}",
                 "--heartbeat-timeout", "1", "-o", str(tmp_path / "x.params"))
    assert out.returncode == 3, out.stderr
    assert "answers only the first UDP client" in out.stderr
    assert "udpin:127.0.0.1:14550" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.params").exists()


def test_an_upload_refuses_a_vehicle_whose_loop_is_not_the_designs(exported: Path,
                                                                  design_json: Path) -> None:
    """#27: the export carries the loop settings the design assumes where the stock value
    differs (MC_YAW_TQ_CUTOFF 0: PX4's 2 Hz yaw-torque low-pass moved the yaw pair 0.54);
    the ones it leaves at their stock value are checked on the vehicle first. A vehicle
    whose gyro filter was moved to 80 Hz is refused before anything is sent, the setting
    named; --force uploads anyway, with the warning."""
    assert read_params(exported).values["MC_YAW_TQ_CUTOFF"] == 0.0
    port = free_udp_port()
    with running_sim(port) as sim:
        url = f"udpout:127.0.0.1:{port}"
        link = open_link(url)
        try:
            info = identify(link, 5.0)
            set_param(link, info, "IMU_GYRO_CUTOFF", 80.0, read_param(link, info,
                                                                       "IMU_GYRO_CUTOFF")[1])
        finally:
            link.close()
        out = bridge("params", "upload", str(exported), "--connect", url, "--design",
                     str(design_json))
        assert out.returncode == 5, out.stdout + out.stderr
        assert ("refused before sending anything: the vehicle's loop is not the one the design "
                "assumed: IMU_GYRO_CUTOFF is 80 on the vehicle; the design assumed 40") \
            in out.stdout
        forced = bridge("params", "upload", str(exported), "--connect", url, "--design",
                        str(design_json), "--force")
        assert forced.returncode == 0, forced.stdout + forced.stderr
        assert "warning (--force): the vehicle's loop is not the one" in forced.stderr
    assert "20 parameters set (0 refused)" in sim.stdout  # the filter's, the forced upload's
