"""Ground-station interoperability: several peers at once, and the conventions GCS tools use."""

from __future__ import annotations

import json
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from sitl_procs import bridge, free_udp_port, running_sim

mavlink = mavutil.mavlink


#: How long a wait for the vehicle may take on a busy machine, s (a deadline, not a sleep).
DEADLINE_S = 30.0


def _gcs(port: int) -> object:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                      dialect="common")
    deadline = time.monotonic() + DEADLINE_S
    hb = None
    while hb is None and time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
    if hb is None:
        conn.close()
        raise AssertionError(f"no HEARTBEAT from the vehicle on {port} in {DEADLINE_S:g} s")
    return conn


def _median_gap_ms(conn: object, msg_type: str, n: int = 20) -> float:
    """The median step of ``time_boot_ms`` between ``n + 1`` successive ``msg_type``
    messages: the rate in the vehicle's own time, which a busy machine does not bend (a stall
    drops a message, which the median ignores, rather than shrinking a count in wall time)."""
    stamps: list[int] = []
    deadline = time.monotonic() + DEADLINE_S
    while len(stamps) <= n and time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # type: ignore[attr-defined]
        m = conn.recv_match(type=msg_type, blocking=True, timeout=0.05)  # type: ignore[attr-defined]
        if m is not None:
            stamps.append(m.time_boot_ms)
    assert len(stamps) > n, f"{len(stamps)} {msg_type} in {DEADLINE_S:g} s"
    return float(np.median(np.diff(stamps)))


def _wait_gap_ms(conn: object, msg_type: str, at_least_ms: int) -> None:
    """Wait until two successive ``msg_type`` are ``at_least_ms`` apart in vehicle time (a
    new, slower interval took effect)."""
    last = None
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # type: ignore[attr-defined]
        m = conn.recv_match(type=msg_type, blocking=True, timeout=0.05)  # type: ignore[attr-defined]
        if m is not None:
            if last is not None and m.time_boot_ms - last >= at_least_ms:
                return
            last = m.time_boot_ms
    raise AssertionError(f"{msg_type} never came {at_least_ms} ms apart")


def test_ground_station_alongside_a_flight(design_json: Path, tmp_path: Path) -> None:
    """Lockstep, so the pole check judges the design and not this machine's scheduling: in
    real time on 2 cores, a second peer shifted the identified yaw poles by 0.2-0.3 rad/s
    (see docs/sitl.md); rates are then in vehicle time (time_boot_ms)."""
    api, gport = free_udp_port(), free_udp_port()
    log = tmp_path / "flight.mcap"
    with running_sim(api, "--lockstep", "--gcs", f"udpin:127.0.0.1:{gport}") as sim:
        conn = _gcs(gport)
        try:
            # lockstep flies ~30x real time, so a GCS taking the default streams gets ~10k
            # datagrams/s: it asks for what it reads and keeps a deeper socket buffer, as a
            # real one would (under load the default 208 kB buffer overflowed: 1 s gaps)
            conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # type: ignore[attr-defined]
            for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                           mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
                           mavlink.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET):
                conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,  # type: ignore[attr-defined]
                                           msg_id, -1, 0, 0, 0, 0, 0)
            conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,  # type: ignore[attr-defined]
                                       mavlink.MAVLINK_MSG_ID_ATTITUDE, 50_000, 0, 0, 0, 0, 0)
            conn.mav.param_request_list_send(1, 1)  # type: ignore[attr-defined]
            names: set[str] = set()
            count = None
            deadline = time.monotonic() + DEADLINE_S
            while time.monotonic() < deadline and (count is None or len(names) < count):
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)  # type: ignore[attr-defined]
                if m is not None:
                    names.add(m.param_id)
                    count = m.param_count
            conn.mav.param_set_send(1, 1, b"SIM_WDOG_S", 0.35, 9)  # type: ignore[attr-defined]
            echo = None
            while echo is None or echo.param_id != "SIM_WDOG_S":
                echo = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)  # type: ignore[attr-defined]
                assert echo is not None
            streamer = subprocess.Popen(bridge("fly", "--design", str(design_json), "--connect",
                                               f"udpout:127.0.0.1:{api}", "--duration", "10",
                                               "--record", str(log)),
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True)
            stamps = []
            while streamer.poll() is None:
                conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # type: ignore[attr-defined]
                m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.05)  # type: ignore[attr-defined]
                if m is not None:
                    stamps.append(m.time_boot_ms)
            out, err = streamer.communicate(timeout=60)
        finally:
            conn.close()  # type: ignore[attr-defined]
    assert streamer.returncode == 0, err
    gaps = np.diff(sorted(set(stamps)))
    assert len(gaps) > 150  # 10 s of vehicle time at 20 Hz
    # the GCS's 20 Hz on its own link (on the 4 ms control grid: 48 and 52 ms alternate)
    assert abs(float(np.mean(gaps)) - 50.0) < 1.0
    assert count == 25  # 18 gains and the yaw weight, 2 loop settings, 4 of the simulator
    assert len(names) == 25
    assert echo.param_value == pytest.approx(0.35)
    n_att = int(out.split(" ATTITUDE received")[0].split()[-1])
    assert n_att > 2400  # the streamer kept its 250 Hz on the API link
    chk = subprocess.run(bridge("check-log", str(log), "--json"), capture_output=True, text=True,
                         timeout=120, check=False)
    assert json.loads(chk.stdout)["verdict"] == "PASS", chk.stdout
    assert "1 parameters set" in sim.stdout


def test_conventions(tmp_path: Path) -> None:
    port = free_udp_port()
    with running_sim(port):
        conn = _gcs(port)
        try:
            conn.mav.ping_send(123456, 7, 0, 0)  # type: ignore[attr-defined]
            pong = conn.recv_match(type="PING", blocking=True, timeout=DEADLINE_S)  # type: ignore[attr-defined]
            assert pong.time_usec == 123456
            assert pong.seq == 7
            assert pong.target_system == 255
            conn.mav.timesync_send(0, 987654321)  # type: ignore[attr-defined]
            ts = conn.recv_match(type="TIMESYNC", blocking=True, timeout=DEADLINE_S)  # type: ignore[attr-defined]
            assert ts.ts1 == 987654321
            assert ts.tc1 != 0
            # MAVLink-FTP OpenFileRO of the parameter file: NAK, FileNotFound
            payload = bytearray(251)
            payload[0:2] = (41).to_bytes(2, "little")
            payload[3] = 4
            conn.mav.file_transfer_protocol_send(0, 1, 1, list(payload))  # type: ignore[attr-defined]
            nak = conn.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True,
                                  timeout=DEADLINE_S)  # type: ignore[attr-defined]
            assert nak.payload[3] == 129
            assert nak.payload[5] == 4
            assert nak.payload[12] == 10
            assert int.from_bytes(bytes(nak.payload[0:2]), "little") == 42
            # legacy data streams: EXTRA1 (attitude) at 10 Hz
            assert _median_gap_ms(conn, "ATTITUDE") < 10  # 250 Hz by default...
            conn.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 10, 1)  # type: ignore[attr-defined]
            _wait_gap_ms(conn, "ATTITUDE", 50)
            assert _median_gap_ms(conn, "ATTITUDE") == pytest.approx(100, abs=4)  # ...then 10
            # COMMAND_INT is answered like COMMAND_LONG, UNSUPPORTED for what we do not do
            conn.mav.command_int_send(1, 1, 0, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, 0, 0, 0,  # type: ignore[attr-defined]
                                      0, 0, 0, 0)
            ack = None
            while ack is None or ack.command != mavlink.MAV_CMD_DO_REPOSITION:
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=DEADLINE_S)  # type: ignore[attr-defined]
                assert ack is not None
            assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        finally:
            conn.close()  # type: ignore[attr-defined]


_NO_MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) is None


class _MAVProxy:
    """MAVProxy on a GCS port, driven through its stdin and read from its stdout."""

    def __init__(self, gport: int, cwd: Path) -> None:
        mavproxy = str(Path(sys.executable).parent / "mavproxy.py")
        self.proc = subprocess.Popen([mavproxy, f"--master=udpout:127.0.0.1:{gport}",
                                      f"--state-basedir={cwd}", "--logfile=mav.tlog"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, cwd=cwd)
        self.lines: queue.Queue[str] = queue.Queue()
        out = self.proc.stdout
        assert out is not None
        # the one reader of stdout, until EOF; close() waits for it and never reads stdout
        self.reader = threading.Thread(target=lambda: [self.lines.put(ln) for ln in out],
                                       daemon=True)
        self.reader.start()

    def wait_for(self, text: str, seconds: float) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                if text in self.lines.get(timeout=0.2):
                    return True
            except queue.Empty:
                continue
        return False

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=30)
        self.reader.join(timeout=30)  # EOF once the process is gone
        assert not self.reader.is_alive()
        for pipe in (self.proc.stdin, self.proc.stdout):
            assert pipe is not None
            try:
                pipe.close()
            except BrokenPipeError:  # MAVProxy died with its stdin unread
                pass


@pytest.mark.skipif(_NO_MAVPROXY, reason="MAVProxy is a test extra; `make test` installs it")
def test_mavproxy_detects_downloads_and_sets(tmp_path: Path) -> None:
    api, gport = free_udp_port(), free_udp_port()
    with running_sim(api, "--gcs", f"udpin:127.0.0.1:{gport}"):
        mp = _MAVProxy(gport, tmp_path)
        try:
            assert mp.wait_for("Detected vehicle 1:1", 30)
            assert mp.wait_for("Received 25 parameters", 30)
            mp.send("param set SIM_WDOG_S 0.35")
            conn = _gcs(api)
            try:  # read it back on the other link until MAVProxy's set has landed
                value = None
                deadline = time.monotonic() + DEADLINE_S
                while (value is None or abs(value - 0.35) > 1e-6) and time.monotonic() < deadline:
                    conn.mav.param_request_read_send(1, 1, b"SIM_WDOG_S", -1)  # type: ignore[attr-defined]
                    m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)  # type: ignore[attr-defined]
                    if m is not None and m.param_id == "SIM_WDOG_S":
                        value = m.param_value
            finally:
                conn.close()  # type: ignore[attr-defined]
            assert value == pytest.approx(0.35)
        finally:
            mp.close()


@pytest.mark.skipif(_NO_MAVPROXY, reason="MAVProxy is a test extra; `make test` installs it")
def test_mavproxy_with_the_signing_key(tmp_path: Path) -> None:
    api, gport = free_udp_port(), free_udp_port()
    key = tmp_path / "key.txt"
    key.write_text("staple\n")  # MAVProxy's `signing key` takes one word
    stats = tmp_path / "stats.json"
    with running_sim(api, "--gcs", f"udpin:127.0.0.1:{gport}", "--signing-key", str(key),
                     "--stats", str(stats)):
        mp = _MAVProxy(gport, tmp_path)
        try:
            assert not mp.wait_for("Detected vehicle", 3)  # unsigned: the vehicle stays silent
            mp.send("signing key staple")
            assert mp.wait_for("Detected vehicle 1:1", 30)
            assert mp.wait_for("Received 25 parameters", 30)
            mp.send("param set SIM_WDOG_S 0.33")
            shown = False
            deadline = time.monotonic() + DEADLINE_S
            while not shown and time.monotonic() < deadline:  # until the echo has landed
                mp.send("param show SIM_WDOG_S")
                shown = mp.wait_for("SIM_WDOG_S       0.33", 1.0)
            assert shown
        finally:
            mp.close()
    st = json.loads(stats.read_text())
    assert st["params_set"] == 1
    assert st["signing"]["unsigned"] > 0  # what MAVProxy sent before it had the key
    assert st["signing"]["accepted"] > 5  # its signed list request, set and show
