"""MAVLink 2 signing (#6): signed peers fly; intruders and replays are refused and counted."""

from __future__ import annotations

import hashlib
import json
import subprocess
import time
from pathlib import Path

import pytest
from sitl_procs import bridge, fly, free_udp_port, running_sim

from sitl_bridge.errors import LinkError
from sitl_bridge.link.client import command, identify, wait_for
from sitl_bridge.link.transport import Link, load_signing_key, mavlink, open_link
from sitl_bridge.params.upload import read_param, set_param


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    p = tmp_path / "key.txt"
    p.write_text("correct horse battery staple\n")
    return p


def test_key_file_is_raw_32_bytes_or_a_passphrase(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    assert load_signing_key(str(raw)) == bytes(range(32))
    phrase = tmp_path / "phrase"
    phrase.write_text("  secret words \n")
    assert load_signing_key(str(phrase)) == hashlib.sha256(b"secret words").digest()
    empty = tmp_path / "empty"
    empty.write_text("\n")
    with pytest.raises(LinkError, match="empty; put a 32-byte key or a passphrase"):
        load_signing_key(str(empty))
    with pytest.raises(LinkError, match="cannot read"):
        load_signing_key(str(tmp_path / "missing"))


def test_signed_flight_passes_the_pole_check(design_json: Path, key_file: Path,
                                             tmp_path: Path) -> None:
    port = free_udp_port()
    log = tmp_path / "signed.mcap"
    stats = tmp_path / "stats.json"
    with running_sim(port, "--lockstep", "--signing-key", str(key_file), "--stats", str(stats)):
        unsigned = fly(port, design_json, "--duration", "1", "--heartbeat-timeout", "1")
        out = fly(port, design_json, "--duration", "10", "--record", str(log), "--signing-key",
                  str(key_file))
    assert unsigned.returncode == 3  # an unsigned streamer hears nothing: no heartbeat
    assert out.returncode == 0, out.stderr
    st = json.loads(stats.read_text())
    assert st["signing"]["unsigned"] > 0
    assert st["setpoints"] > 2000  # all from the signed flight
    ck = subprocess.run(bridge("check-log", str(log)), capture_output=True, text=True,
                        timeout=60, check=False)
    assert "verdict: PASS" in ck.stdout, ck.stdout


def _received(link: Link, seconds: float) -> list[str]:
    end = time.monotonic() + seconds
    names: list[str] = []
    while time.monotonic() < end:
        names += [m.get_type() for m, _ in link.recv(0.05)]
    return names


def _received_until(link: Link, wanted: set[str], timeout_s: float, *,
                    frames: int = 0) -> list[str]:
    """The type of every frame received until all of ``wanted`` were among them and at least
    ``frames`` frames came (or the deadline)."""
    end = time.monotonic() + timeout_s
    names: list[str] = []
    while time.monotonic() < end and not (wanted <= set(names) and len(names) >= frames):
        names += [m.get_type() for m, _ in link.recv(0.05)]
    return names


def test_intruders_cannot_set_parameters_or_inject_torque_and_replays_are_refused(
        key_file: Path, tmp_path: Path) -> None:
    port = free_udp_port()
    stats = tmp_path / "stats.json"
    key = load_signing_key(str(key_file))
    with running_sim(port, "--signing-key", str(key_file), "--stats", str(stats)):
        gcs = open_link(f"udpout:127.0.0.1:{port}", signing_key=key)
        intruder = open_link(f"udpout:127.0.0.1:{port}")  # no key
        forger = open_link(f"udpout:127.0.0.1:{port}", source_system=254,
                           signing_key=hashlib.sha256(b"a guess").digest())
        try:
            info = identify(gcs, 5.0)
            before, ptype = read_param(gcs, info, "MC_ROLL_P")
            command(gcs, info, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0])
            for bad in (intruder, forger):
                for i in range(20):
                    bad.send(bad.mav.heartbeat_encode(6, 8, 0, 0, 0))
                    bad.send(bad.mav.param_set_encode(1, 1, b"MC_ROLL_P", 9.5, ptype))
                    bad.send(bad.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                         0, 0.0, 0, 0, 0, 0, 0, 0))
                    bad.send(bad.mav.set_actuator_control_target_encode(
                        int(time.monotonic() * 1e6) + i, 0, 1, 1, [1.0, 1.0, 1.0, 0, 0, 0, 0, 0]))
            heard = _received(intruder, 0.5) + _received(forger, 0.1)
            assert heard == []  # telemetry goes only to peers that signed
            assert read_param(gcs, info, "MC_ROLL_P")[0] == before  # not changed
            # a signed PARAM_SET, captured on the wire, then replayed by the intruder
            captured = gcs.mav.param_set_encode(1, 1, b"MC_ROLL_P", 7.0, ptype).pack(gcs.mav)
            gcs.send_raw(captured)
            assert _wait_value(gcs, info, 7.0)  # the original was accepted
            set_param(gcs, info, "MC_ROLL_P", before, ptype)
            intruder.send_raw(captured)
            gcs.send_raw(captured)  # even from the address that first sent it
            # one socket on the vehicle, read in order: the replays are handled before the read
            assert read_param(gcs, info, "MC_ROLL_P")[0] == before  # the replay was refused
            att = wait_for(gcs, lambda m: m.get_type() == "ATTITUDE", 10.0)
            assert att is not None
            assert abs(att.roll) < 0.01
        finally:
            for lk in (gcs, intruder, forger):
                lk.close()
    st = json.loads(stats.read_text())
    assert st["setpoints"] == 0  # no intruder torque was applied
    assert st["signing"]["unsigned"] >= 80
    assert st["signing"]["bad_signature"] >= 80
    assert st["signing"]["replayed"] >= 2
    assert st["params_set"] == 2  # the signed 7.0 and the signed restore


def _wait_value(link: Link, info: object, value: float) -> bool:
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        for m, _ in link.recv(0.05):
            if m.get_type() == "PARAM_VALUE" and m.param_id == "MC_ROLL_P":
                return abs(m.param_value - value) < 1e-6
    return False


def test_signed_upload_and_an_unsigned_one(design_json: Path, key_file: Path,
                                           tmp_path: Path) -> None:
    port = free_udp_port()
    params = tmp_path / "d.params"
    subprocess.run(bridge("params", "export", str(design_json), "-o", str(params)), check=True,
                   capture_output=True, timeout=60)
    connect = ("--connect", f"udpout:127.0.0.1:{port}")
    with running_sim(port, "--signing-key", str(key_file)):
        unsigned = subprocess.run(bridge("params", "upload", str(params), "--design",
                                         str(design_json), *connect),
                                  capture_output=True, text=True, timeout=60, check=False)
        signed = subprocess.run(bridge("params", "upload", str(params), "--design",
                                       str(design_json), *connect, "--signing-key",
                                       str(key_file)),
                                capture_output=True, text=True, timeout=60, check=False)
    assert unsigned.returncode == 3  # the vehicle never answers an unsigned peer
    assert "no heartbeat" in unsigned.stderr
    assert signed.returncode == 0, signed.stdout + signed.stderr
    assert "parameters set and verified" in signed.stdout


def test_everything_a_keyed_vehicle_sends_is_signed(key_file: Path) -> None:
    port = free_udp_port()
    key = load_signing_key(str(key_file))
    with running_sim(port, "--signing-key", str(key_file)):
        gcs = open_link(f"udpout:127.0.0.1:{port}", signing_key=key)
        try:
            identify(gcs, 5.0)
            # HEARTBEAT and SYS_STATUS come at 1 Hz, ATTITUDE at 250 Hz: wait for the three
            # kinds and for 100 frames, however busy the machine (a loaded one sends fewer
            # ATTITUDEs a second, but they still come: 100 took 0.4 s quiet)
            got = _received_until(gcs, {"HEARTBEAT", "ATTITUDE", "SYS_STATUS"}, 30.0,
                                  frames=100)
        finally:
            gcs.close()
    assert {"HEARTBEAT", "ATTITUDE", "SYS_STATUS"} <= set(got)
    assert len(got) >= 100  # many frames, each of them checked below
    assert gcs.signing_stats.unsigned == 0  # a keyed link refuses unsigned frames...
    assert gcs.signing_stats.accepted >= len(got)  # ...and every one it took was signed
