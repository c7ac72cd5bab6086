"""The vehicle's parameter server and commands, driven by pymavlink as a ground station."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest
from pymavlink import mavutil
from sitl_procs import Sim, free_udp_port, running_sim

from sitl_bridge.params.definitions import definitions

mavlink = mavutil.mavlink


#: How long a wait for the vehicle may take on a busy machine, s (a deadline, not a sleep).
DEADLINE_S = 30.0


@pytest.fixture(params=["px4", "ardupilot"])
def gcs(request: pytest.FixtureRequest) -> Iterator[tuple[object, str, Sim]]:
    port = free_udp_port()
    with running_sim(port, "--flavor", request.param, "--strict-params") as sim:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                          dialect="common")
        try:
            hb = None
            deadline = time.monotonic() + DEADLINE_S
            while hb is None and time.monotonic() < deadline:
                conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0,
                                        0, 0)
                hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            assert hb is not None
            yield conn, request.param, sim
        finally:
            conn.close()


def _param(conn: object, name: str, timeout: float = DEADLINE_S) -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)  # type: ignore[attr-defined]
        if m is not None and m.param_id == name:
            return m
    raise AssertionError(f"no PARAM_VALUE for {name}")


def test_heartbeat_identifies_the_flavor(gcs: tuple[object, str, Sim]) -> None:
    conn, flavor, _ = gcs
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=DEADLINE_S)  # type: ignore[attr-defined]
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    want = mavlink.MAV_AUTOPILOT_PX4 if flavor == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.autopilot == want
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_list_read_set_and_refuse(gcs: tuple[object, str, Sim]) -> None:
    conn, flavor, _ = gcs
    defs = definitions(flavor)  # type: ignore[arg-type]
    conn.mav.param_request_list_send(1, 1)  # type: ignore[attr-defined]
    seen: dict[str, object] = {}
    deadline = time.monotonic() + DEADLINE_S
    while len(seen) < len(defs) and time.monotonic() < deadline:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)  # type: ignore[attr-defined]
        if m is not None:
            seen[m.param_id] = m
    assert sorted(seen) == sorted(d.name for d in defs)
    assert {m.param_count for m in seen.values()} == {len(defs)}
    assert sorted(m.param_index for m in seen.values()) == list(range(len(defs)))
    for d in defs:
        if d.ptype == 9:
            assert seen[d.name].param_value == pytest.approx(d.default, rel=1e-6)

    rate_p = "MC_ROLLRATE_P" if flavor == "px4" else "ATC_RAT_RLL_P"
    conn.mav.param_request_read_send(1, 1, rate_p.encode(), -1)  # type: ignore[attr-defined]
    assert _param(conn, rate_p).param_value == pytest.approx(0.15 if flavor == "px4" else 0.135)
    conn.mav.param_request_read_send(1, 1, b"", 2)  # type: ignore[attr-defined]
    m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=DEADLINE_S)  # type: ignore[attr-defined]
    assert m.param_index == 2
    assert m.param_id == defs[2].name

    # a valid set is echoed with the new value
    conn.mav.param_set_send(1, 1, rate_p.encode(), 0.05, mavlink.MAV_PARAM_TYPE_REAL32)  # type: ignore[attr-defined]
    assert _param(conn, rate_p).param_value == pytest.approx(0.05)
    # out of range: refused, the unchanged value echoed
    conn.mav.param_set_send(1, 1, rate_p.encode(), 0.9, mavlink.MAV_PARAM_TYPE_REAL32)  # type: ignore[attr-defined]
    assert _param(conn, rate_p).param_value == pytest.approx(0.05)
    # wrong type: refused, unchanged
    conn.mav.param_set_send(1, 1, rate_p.encode(), 0.1, mavlink.MAV_PARAM_TYPE_INT32)  # type: ignore[attr-defined]
    assert _param(conn, rate_p).param_value == pytest.approx(0.05)
    # NaN: refused, unchanged
    conn.mav.param_set_send(1, 1, rate_p.encode(), math.nan, mavlink.MAV_PARAM_TYPE_REAL32)  # type: ignore[attr-defined]
    assert _param(conn, rate_p).param_value == pytest.approx(0.05)
    # unknown name: answered at once with NaN and index 65535
    conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)  # type: ignore[attr-defined]
    m = _param(conn, "NO_SUCH_PARAM")
    assert math.isnan(m.param_value)
    assert m.param_index == 65535


def test_int32_parameter_encoding(gcs: tuple[object, str, Sim]) -> None:
    conn, flavor, _ = gcs
    conn.mav.param_request_read_send(1, 1, b"SIM_CTRL_HZ", -1)  # type: ignore[attr-defined]
    m = _param(conn, "SIM_CTRL_HZ")
    assert m.param_type == mavlink.MAV_PARAM_TYPE_INT32
    if flavor == "px4":  # bytewise: the float field carries the int32's bytes
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 250
    else:  # C cast
        assert m.param_value == 250.0


def test_commands_are_acknowledged(gcs: tuple[object, str, Sim]) -> None:
    conn, flavor, _ = gcs

    def ack_of(cmd: int) -> object:
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)  # type: ignore[attr-defined]
            if m is not None and m.command == cmd:
                return m
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,  # type: ignore[attr-defined]
                               mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    assert ack_of(mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_ACCEPTED
    ver = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=DEADLINE_S)  # type: ignore[attr-defined]
    assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    enc = (mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if flavor == "px4"
           else mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    assert ver.capabilities & enc

    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,  # type: ignore[attr-defined]
                               mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000, 0, 0, 0, 0, 0)
    assert ack_of(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == mavlink.MAV_RESULT_ACCEPTED
    # 50 Hz, seen in the vehicle's own time (time_boot_ms), which a busy machine does not
    # bend: wait for the first 20 ms step, then the median step of the next 50 ATTITUDE
    stamps: list[int] = []
    deadline = time.monotonic() + DEADLINE_S
    while len(stamps) < 51 and time.monotonic() < deadline:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # type: ignore[attr-defined]
        m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.1)  # type: ignore[attr-defined]
        if m is None:
            continue
        if len(stamps) == 1 and m.time_boot_ms - stamps[0] < 12:  # still the old 250 Hz
            stamps.clear()
        stamps.append(m.time_boot_ms)
    assert len(stamps) == 51
    assert float(np.median(np.diff(stamps))) == pytest.approx(20.0, abs=4.0)  # one 4 ms step

    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,  # type: ignore[attr-defined]
                               1, 0, 0, 0, 0, 0, 0)
    assert ack_of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
    deadline = time.monotonic() + DEADLINE_S
    armed = False
    while time.monotonic() < deadline and not armed:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)  # type: ignore[attr-defined]
        armed = hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert armed

    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10)  # type: ignore[attr-defined]
    assert ack_of(mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_setpoints_out_of_range_are_never_applied(gcs: tuple[object, str, Sim]) -> None:
    conn, _, sim = gcs
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,  # type: ignore[attr-defined]
                               1, 0, 0, 0, 0, 0, 0)
    for bad in ([math.nan, 0, 0], [2.0, 0, 0], [0, -math.inf, 0]):
        conn.mav.set_actuator_control_target_send(0, 0, 1, 1, bad + [0.0] * 5)  # type: ignore[attr-defined]
    # one socket, read in order: once a PING sent after them is answered, they were handled
    conn.mav.ping_send(4242, 1, 0, 0)  # type: ignore[attr-defined]
    deadline = time.monotonic() + DEADLINE_S
    pong = None
    while pong is None and time.monotonic() < deadline:
        m = conn.recv_match(type="PING", blocking=True, timeout=0.5)  # type: ignore[attr-defined]
        pong = m if m is not None and m.time_usec == 4242 else None
    assert pong is not None
    sim.proc.terminate()
    out, _ = sim.proc.communicate(timeout=10)
    sim.stdout = out
    assert "0 setpoints (3 refused)" in out
