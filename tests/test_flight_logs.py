"""Recording, the offline pole check, and their failure modes, on real files and flights."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import struct
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink import mavutil
from sitl_procs import bridge, free_udp_port, running_sim

from mavquad.design import design_from_dict
from sitl_bridge.check.poles import LogError, read_log
from sitl_bridge.link.transport import mavlink
from sitl_bridge.params.gains import k_to_params, params_to_k
from sitl_bridge.record.writer import Recorder


def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bridge(*args), capture_output=True, text=True, timeout=timeout,
                          check=False)


def test_recorder_round_trip(tmp_path: Path, design_json: Path) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [mav.attitude_encode(i, 0.1 * i, -0.2, 0.3, 0.01, 0.02, 0.03) for i in range(50)]
    msgs += [mav.statustext_encode(4, b"failsafe: test"), mav.heartbeat_encode(2, 12, 1, 0, 4),
             mav.set_actuator_control_target_encode(123, 0, 1, 1, [0.1] * 8)]
    for m in msgs:
        m.pack(mav)
    doc = json.loads(design_json.read_text())
    path = tmp_path / "r.mcap"
    rec = Recorder(path, design_doc=doc, metadata={"mode": "test"})
    for i, m in enumerate(msgs):
        rec.mavlink(m, "rx" if i % 2 else "tx", log_ns=1_000_000 + i)
    rec.state(0.5, (0.1, 0.2, 0.3, 0.4, 0.5, 0.6), log_ns=2_000_000)
    rec.event("reset", "info", "reset", 0.25, log_ns=3_000_000)
    rec.close()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        got = [(c.topic, json.loads(m.data), m.log_time) for _s, c, m in reader.iter_messages()]
        attachments = list(reader.iter_attachments())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        schemas = {c.topic: s for s, c, _m in reader.iter_messages()}
    assert len(got) == len(msgs) + 2
    for i, m in enumerate(msgs):
        topic, data, log_time = got[i]
        assert topic == f"/mavlink/{m.get_type()}"
        want = m.to_dict()
        want["direction"] = "rx" if i % 2 else "tx"
        assert data == want
        assert log_time == 1_000_000 + i
    assert got[-2][1]["p_rad_s"] == 0.2
    assert got[-1][1]["name"] == "reset"
    assert attachments[0].name == "design.json"
    assert json.loads(attachments[0].data) == doc
    assert meta["mavquad.flight"] == {"mode": "test"}
    assert json.loads(meta["mavquad.design"]["K"]) == doc["K"]
    att_schema = json.loads(schemas["/mavlink/ATTITUDE"].data)
    assert schemas["/mavlink/ATTITUDE"].encoding == "jsonschema"
    assert att_schema["title"] == "ATTITUDE"
    assert att_schema["properties"]["rollspeed"]["description"] == "units: rad/s"
    assert schemas["/events"].name == "foxglove.Log"


def _record(port: int, design: Path, path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return run("fly", "--design", str(design), "--connect", f"udpout:127.0.0.1:{port}",
               "--duration", "10", "--record", str(path), *extra)


def test_correct_flight_passes(design_json: Path, ideal_design_json: Path,
                               tmp_path: Path) -> None:
    """A design that keeps its poles on the flown plant PASSes, resolved to radius / 10; the
    default design (made for the paper's plant) FAILs where the flown-plant model says its
    yaw pair flies: the check sees the model's error, not its own."""
    port = free_udp_port()
    path, ideal = tmp_path / "ok.mcap", tmp_path / "ideal.mcap"
    with running_sim(port, "--lockstep", "--seed", "3"):
        out = _record(port, design_json, path)
        assert out.returncode == 0, out.stderr
        out = _record(port, ideal_design_json, ideal)
        assert out.returncode == 0, out.stderr
    chk = run("check-log", str(path), "--json", "--plot", str(tmp_path / "p.png"))
    assert chk.returncode == 0, chk.stdout + chk.stderr
    res = json.loads(chk.stdout)
    assert res["verdict"] == "PASS"
    assert res["recovered"] is False
    assert res["radius_ok"]
    assert res["gamma_ok"]
    assert res["mode"] == "known_input"
    assert res["segments"] == 4
    for m in res["matches"]:
        assert m["sigma"] <= res["radius"] / 10
        assert m["bound"][1] <= res["radius"]
    assert len(res["predicted_poles"]) == 9
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    info = run("log", "info", str(path))
    assert "closed cleanly" in info.stdout
    assert "/mavlink/ATTITUDE" in info.stdout
    assert "/excitation" in info.stdout
    chk = run("check-log", str(ideal), "--json")
    assert chk.returncode == 1, chk.stdout + chk.stderr
    res = json.loads(chk.stdout)
    assert res["verdict"] == "FAIL"
    pred = np.array([complex(*p) for p in res["predicted_poles"]])
    for m in res["matches"]:
        ident = complex(*m["identified"])
        assert np.min(np.abs(pred - ident)) <= 3 * m["sigma"]


def test_tampered_flight_fails_near_the_gains_flown(design_json: Path, tmp_path: Path) -> None:
    d = design_from_dict(json.loads(design_json.read_text()))
    params = k_to_params(d.k, d.airframe, "px4")
    tampered = dict(params)
    for axis in ("ROLL", "PITCH", "YAW"):
        tampered[f"MC_{axis}RATE_P"] = params[f"MC_{axis}RATE_P"] / 2  # behind the design's back
    port = free_udp_port()
    path = tmp_path / "tampered.mcap"
    with running_sim(port, "--lockstep", "--seed", "4"):
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                         dialect="common")
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
            gcs.wait_heartbeat(timeout=5)
            flown_params = {}
            for name, value in tampered.items():
                gcs.mav.param_set_send(1, 1, name.encode(), value, 9)
                echo = None
                while echo is None or echo.param_id != name:
                    echo = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
                    assert echo is not None
                flown_params[name] = echo.param_value  # what the vehicle accepted
        finally:
            gcs.close()
        out = _record(port, design_json, path, "--mode", "onboard", "--no-upload")
    assert out.returncode == 0, out.stderr
    chk = run("check-log", str(path), "--json")
    assert chk.returncode == 1
    res = json.loads(chk.stdout)
    assert res["verdict"] == "FAIL"
    assert flown_params["MC_YAWRATE_P"] == pytest.approx(tampered["MC_YAWRATE_P"], rel=1e-6)
    flown = params_to_k(flown_params, d.airframe, "px4")
    # the gains actually flown, on the flown plant (python-control's ZOH of each lagged axis:
    # independent of mavquad.plant)
    import control

    tau, expected_l = d.airframe.actuator_tau_s, []
    for i, b in enumerate(d.airframe.b()):
        a = np.array([[0, 1, 0], [0, 0, b], [0, 0, -1 / tau]])
        c = np.array([[flown[i, 2 * i], flown[i, 2 * i + 1], 0.0]])
        sysd = control.c2d(control.ss(a, np.array([[0], [0], [1 / tau]]), c, 0), 0.004, "zoh")
        expected_l.extend(np.log(np.asarray(control.poles(control.feedback(sysd, 1)),
                                            dtype=complex)) / 0.004)
    expected = np.array(expected_l)
    ident = np.array([complex(*p) for p in res["identified_poles"]])
    dominant = [p for p in expected if p.real > -4]
    for p in dominant:  # the poles of the gains actually flown (within 10 % of |p|)
        assert np.min(np.abs(ident - p)) < 0.1 * abs(p), (p, ident)


def test_sigkill_leaves_a_recoverable_file(design_json: Path, tmp_path: Path) -> None:
    port = free_udp_port()
    path = tmp_path / "killed.mcap"
    with running_sim(port):
        proc = subprocess.Popen(bridge("fly", "--design", str(design_json), "--connect",
                                       f"udpout:127.0.0.1:{port}", "--duration", "30",
                                       "--record", str(path), "--flush-interval", "0.5"),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        # until the file itself holds 4 s of flight state (250 Hz), read as check-log reads
        # it: start-up (imports, arming) and how much of the flight a starved streamer
        # receives vary with the load, so the test waits for the recording, not a clock
        deadline = time.monotonic() + 60
        flushed = 0
        while flushed < 4.0 * 250:
            assert time.monotonic() < deadline, f"{flushed} /state recorded within 60 s"
            assert proc.poll() is None
            if path.exists() and path.stat().st_size > 0:
                with contextlib.suppress(LogError):  # no complete chunk yet
                    flushed = read_log(path).counts["/state"]
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)  # the streamer and its recorder child
        proc.wait(timeout=10)
    assert path.stat().st_size > 0
    chk = run("check-log", str(path), "--json")
    assert chk.returncode in (0, 1, 3), chk.stderr
    res = json.loads(chk.stdout)
    assert res["recovered"] is True
    assert "recovered" in chk.stderr
    info = run("log", "info", str(path))
    assert "NOT closed cleanly" in info.stdout
    # nothing that was in the file before the kill is lost (the recovery reads every
    # complete chunk), and most of the flight's state is there
    n_state = int([ln for ln in info.stdout.splitlines() if ln.startswith("/state")][0].split()[1])
    assert n_state >= flushed
    assert n_state > 3.5 * 250


def test_unusable_inputs_exit_2(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    out = run("check-log", str(junk))
    assert out.returncode == 2
    assert "not an MCAP" in out.stderr
    assert "Traceback" not in out.stderr
    missing = run("check-log", str(tmp_path / "nope.mcap"))
    assert missing.returncode == 2
    assert "cannot read" in missing.stderr


def test_tlog_import(tmp_path: Path, design_json: Path) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    blob = b""
    t0 = 1_700_000_000_000_000
    for k in range(500):
        m = mav.attitude_encode(4 * k, 0.3 * np.exp(-3 * k * 0.004), 0.0, 0.0, 0.0, 0.0, 0.0)
        blob += struct.pack(">Q", t0 + 4000 * k) + m.pack(mav)
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes(blob)
    out = run("log", "import", str(tlog), "-o", str(tmp_path / "flight.mcap"), "--design",
              str(design_json))
    assert out.returncode == 0, out.stderr
    assert "500 messages imported" in out.stdout
    with open(tmp_path / "flight.mcap", "rb") as fh:
        msgs = [(c.topic, m.log_time) for _s, c, m in make_reader(fh).iter_messages()]
    att = [t for topic, t in msgs if topic == "/mavlink/ATTITUDE"]
    assert len(att) == 500
    assert att[1] - att[0] == 4_000_000  # the tlog's own timestamps, in ns
    assert sum(1 for topic, _ in msgs if topic == "/state") == 500
    assert not (tmp_path / "flight.mcap.partial").exists()


def test_sigterm_finishes_the_file(design_json: Path, tmp_path: Path) -> None:
    port = free_udp_port()
    path = tmp_path / "term.mcap"
    with running_sim(port):
        proc = subprocess.Popen(bridge("fly", "--design", str(design_json), "--connect",
                                       f"udpout:127.0.0.1:{port}", "--duration", "30",
                                       "--record", str(path)),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        # signalled once the recording holds flight data (the recorder flushes every 1 s),
        # however long this machine takes to get there
        deadline = time.monotonic() + 60
        while not (path.exists() and path.stat().st_size > 20_000):
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "the recording never grew past its header"
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=20)
    assert proc.returncode == 130, err  # interrupted, as documented
    info = run("log", "info", str(path))
    assert "closed cleanly" in info.stdout, err
    state = next(line for line in info.stdout.splitlines() if line.startswith("/state "))
    assert int(state.split()[1]) > 0  # the flight up to the signal is in the file


def _gcs_tlog(port: int, tlog: Path, seconds: float, *, arm: bool, interval_us: float) -> None:
    """A ground station's tlog of our vehicle: every message received, each after its
    8-byte big-endian microsecond stamp (what pymavlink's ``setup_logfile`` writes for
    serial links; its UDP reader skips that, so the frames are written here), ATTITUDE
    every ``interval_us``, optionally armed and reset to the paper's initial condition."""
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                     dialect="common")
    with open(tlog, "wb") as fh:
        def pump(timeout_s: float) -> Any:
            m = gcs.recv_match(blocking=True, timeout=timeout_s)
            if m is not None and m.get_type() != "BAD_DATA":
                fh.write(struct.pack(">Q", int(time.time() * 1e6)) + m.get_msgbuf())
            return m

        try:
            deadline = time.monotonic() + 30  # the vehicle may still be starting
            while True:
                gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
                m = pump(1.0)
                if m is not None and m.get_type() == "HEARTBEAT":
                    break
                assert time.monotonic() < deadline, "no HEARTBEAT from the vehicle"
            gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mavlink.MAVLINK_MSG_ID_ATTITUDE, interval_us, 0, 0, 0, 0,
                                      0)
            if arm:
                gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0,
                                          0, 0, 0, 0, 0)
                gcs.mav.command_long_send(1, 1, 31010, 0, 0.3, -0.2, 0.1, 0, 0, 0, 0)
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                pump(0.2)
        finally:
            gcs.close()


def test_ground_station_logs_that_cannot_decide_are_inconclusive(
        design_json: Path, tmp_path: Path) -> None:
    """A bench log of a vehicle that never armed, and a flight with ATTITUDE at 2 Hz, both
    recorded as tlogs by a real ground-station library from our vehicle: imported, checked:
    INCONCLUSIVE (exit 3) with the reason, and no pole table presented as evidence."""
    port = free_udp_port()
    bench, slow = tmp_path / "bench.tlog", tmp_path / "slow.tlog"
    with running_sim(port, "--seed", "6"):
        _gcs_tlog(port, bench, 3.0, arm=False, interval_us=20_000)
        _gcs_tlog(port, slow, 8.0, arm=True, interval_us=500_000)
    for tlog, why in ((bench, "never armed"), (slow, "logged too slowly")):
        mc = tmp_path / (tlog.stem + ".mcap")
        out = run("log", "import", str(tlog), "-o", str(mc), "--design", str(design_json))
        assert out.returncode == 0, out.stderr
        chk = run("check-log", str(mc), "--json")
        assert chk.returncode == 3, chk.stdout + chk.stderr
        res = json.loads(chk.stdout)
        assert res["verdict"] == "INCONCLUSIVE"
        assert any(why in r for r in res["reasons"]), res["reasons"]
        assert res["identified_poles"] == []
        assert res["matches"] == []
        text = run("check-log", str(mc))
        assert text.returncode == 3
        assert "verdict: INCONCLUSIVE" in text.stdout
        assert "Traceback" not in text.stderr
