"""Serial links without hardware (#29): pseudo-terminals (``os.openpty``), and a telemetry
radio on one (``sitl-bridge relay --listen pty``: 57,600 baud 8N1, 30 ms latency, 1 % of air
packets lost, a 4 kB buffer) in front of our simulated vehicle and of the real ArduPilot SITL.

Real processes throughout: the vehicle, the radio and the ``sitl-bridge`` commands each run in
their own, and the bytes cross a real pseudo-terminal.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import serial

import sitl_bridge
from sitl_bridge import procs
from sitl_bridge.errors import LinkError
from sitl_bridge.link.transport import Endpoint, default_baud, mavlink, open_link, parse_url
from sitl_bridge.params.files import read_params, write_params

#: The radio of every test here: SiK-like at 57,600 baud, 30 ms latency, 1 % packet loss.
RADIO = ("--baud", "57600", "--delay-ms", "30", "--loss", "0.01")


def bridge(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(procs.bridge_command(*args), capture_output=True, text=True,
                          timeout=timeout, check=False)


@contextmanager
def radio(to: str, tmp_path: Path, *impairments: str) -> Iterator[str]:
    """A radio relay to ``to``; yields the device a ground tool opens."""
    dev_file = tmp_path / "radio.dev"
    proc = subprocess.Popen(procs.bridge_command("relay", "--listen", "pty", "--to", to,
                                                 *(impairments or RADIO), "--port-file",
                                                 str(dev_file), "--exit-with-parent"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield str(procs.wait_file_text(dev_file, proc, 20.0))
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert "bytes carried" in out


def test_connection_strings_name_serial_devices() -> None:
    assert parse_url("/dev/ttyACM0") == Endpoint("serial", "/dev/ttyACM0", 0)
    assert parse_url("/dev/ttyUSB0,57600") == Endpoint("serial", "/dev/ttyUSB0", 57600)
    assert parse_url("serial:/dev/ttyUSB0:57600") == Endpoint("serial", "/dev/ttyUSB0", 57600)
    assert parse_url("serial:///dev/ttyUSB1:921600") == Endpoint("serial", "/dev/ttyUSB1",
                                                                 921600)
    assert parse_url("serial:/dev/ttyS0") == Endpoint("serial", "/dev/ttyS0", 0)
    assert (default_baud("/dev/ttyACM0"), default_baud("/dev/ttyUSB0")) == (115200, 57600)
    with pytest.raises(LinkError, match="baud rate 12345 is not one of"):
        parse_url("/dev/ttyUSB0,12345")
    with pytest.raises(LinkError, match="baud rate 'fast' is not a number"):
        parse_url("serial:/dev/ttyUSB0:fast")
    with pytest.raises(LinkError, match="or a serial device"):
        parse_url("bluetooth:vehicle")


def test_a_pseudo_terminal_carries_mavlink_both_ways() -> None:
    master, slave = os.openpty()
    device = os.ttyname(slave)
    link = open_link(device)
    try:
        assert link.endpoint == Endpoint("serial", device, 0)
        theirs = mavlink.MAVLink(None, 1, 1)
        os.write(master, theirs.heartbeat_encode(2, 12, 0, 0, 0).pack(theirs))
        got = [m for m, _a in link.recv(1.0) if m.get_type() == "HEARTBEAT"]
        assert [(m.get_srcSystem(), m.autopilot) for m in got] == [(1, 12)]
        link.send(link.mav.heartbeat_encode(6, 8, 0, 0, 0))
        deadline = time.monotonic() + 2
        data = b""
        while len(data) < 21 and time.monotonic() < deadline:
            try:
                data += os.read(master, 1024)
            except BlockingIOError:
                time.sleep(0.01)
        parsed = theirs.parse_buffer(data) or []
        assert [(m.get_type(), m.get_srcSystem()) for m in parsed] == [("HEARTBEAT", 255)]
        with pytest.raises(LinkError, match=f"serial device {device}: busy"):
            open_link(device)  # opened exclusively: a second program is told, not garbled
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_an_absent_or_busy_device_is_one_line_and_writes_nothing(design_json: Path,
                                                                   tmp_path: Path) -> None:
    params = tmp_path / "design.params"
    assert bridge("params", "export", str(design_json), "-o", str(params)).returncode == 0
    absent = bridge("params", "upload", str(params), "--connect", "/dev/ttyACM9", "--design",
                    str(design_json))
    assert absent.returncode == 2
    assert absent.stderr.count("\n") == 1
    assert "Traceback" not in absent.stderr
    assert "serial device /dev/ttyACM9: not found" in absent.stderr
    assert not (tmp_path / "design.rollback.params").exists()
    master, slave = os.openpty()
    device = os.ttyname(slave)
    holder = serial.Serial(device, 57600, exclusive=True)  # a ground station has it open
    try:
        out = tmp_path / "all.params"
        busy = bridge("params", "download", "--connect", f"{device},57600", "-o", str(out))
        assert busy.returncode == 2
        assert busy.stderr.count("\n") == 1
        assert "Traceback" not in busy.stderr
        assert f"serial device {device}: busy" in busy.stderr
        assert not out.exists()
        both = bridge("params", "download", "--connect", f"{device},57600", "--baud",
                      "115200", "-o", str(out))
        assert both.returncode == 2
        assert "give one" in both.stderr
    finally:
        holder.close()
        os.close(master)
        os.close(slave)


def test_upload_rollback_and_download_through_a_radio(design_json: Path,
                                                      tmp_path: Path) -> None:
    """Through the 57,600-baud radio: a verified upload, a refused one rolled back, a full
    download equal to the one over UDP; the vehicle's 21 kB/s of streams are quieted for the
    parameter work and restored after it."""
    params = tmp_path / "design.params"
    assert bridge("params", "export", str(design_json), "-o", str(params)).returncode == 0
    bad = read_params(params)
    bad.values["MC_YAWRATE_K"] = 7.5  # above the documented maximum 5: a strict vehicle refuses
    write_params(tmp_path / "bad.params", bad)
    with sitl_bridge.SimVehicle(strict_params=True) as sim, \
            radio(f"127.0.0.1:{sim.port}", tmp_path) as device:
        udp = sitl_bridge.download_params(sim.url).values
        up = bridge("params", "upload", str(params), "--connect", device, "--design",
                    str(design_json))
        assert up.returncode == 0, up.stdout + up.stderr
        assert f"{len(read_params(params).values)} parameters set and verified" in up.stdout
        quieted = re.search(r"quieted (\d+) streams for the parameter work: (.*)", up.stderr)
        assert quieted is not None, up.stderr
        assert "ATTITUDE" in quieted[2].split(", ")
        assert f"restored {quieted[1]} streams" in up.stderr
        refused = bridge("params", "upload", str(tmp_path / "bad.params"), "--connect", device,
                         "--design", str(design_json), "--force", "--allow-out-of-range")
        assert refused.returncode == 5, refused.stdout + refused.stderr
        assert "MC_YAWRATE_K: vehicle kept" in refused.stdout
        assert "restored and verified" in refused.stdout
        down = tmp_path / "down.params"
        dl = bridge("params", "download", "--connect", device, "-o", str(down))
        assert dl.returncode == 0, dl.stderr
        got = read_params(down).values
        after_udp = sitl_bridge.download_params(sim.url).values
        # the streams are back: our own UDP link still receives ATTITUDE
        with sitl_bridge.connect(sim.url) as conn:
            conn.identify()
            deadline = time.monotonic() + 5
            seen = set()
            while time.monotonic() < deadline and "ATTITUDE" not in seen:
                seen |= {m.get_type() for m, _a in conn.link.recv(0.1)}
    assert set(got) == set(udp)
    assert got == pytest.approx(after_udp, rel=1e-7)
    for name, value in read_params(params).values.items():
        assert got[name] == pytest.approx(value, rel=1e-7)
    assert "ATTITUDE" in seen


def test_signing_holds_on_a_serial_link(tmp_path: Path) -> None:
    key = tmp_path / "key"
    key.write_bytes(bytes(range(32)))
    with sitl_bridge.SimVehicle(signing_key=key) as sim, \
            radio(f"127.0.0.1:{sim.port}", tmp_path) as device:
        signed = bridge("params", "download", "--connect", device, "--signing-key", str(key),
                        "-o", str(tmp_path / "a.params"))
        unsigned = bridge("params", "download", "--connect", device, "--timeout", "0.1",
                          "--retries", "2", "-o", str(tmp_path / "b.params"))
    assert signed.returncode == 0, signed.stderr
    assert len(read_params(tmp_path / "a.params").values) > 20
    assert unsigned.returncode != 0
    assert not (tmp_path / "b.params").exists()


def _sitl_or_skip() -> Path:
    from sitl_bridge.stacks.launch import SitlMissing, sitl_dir

    try:
        return sitl_dir()
    except SitlMissing as exc:
        pytest.skip(f"real SITL binaries absent: {exc}")


@pytest.mark.realstack_quick
def test_real_ardupilot_through_a_radio(loaded_design: object, design_json: Path,
                                        tmp_path: Path) -> None:
    """The real ArduPilot SITL's serial port (TCP 5760) behind the radio: upload verified,
    a full download of its ~1,350 parameters, rollback."""
    import shutil

    from sitl_bridge.stacks.ardupilot import ArduPilotSitl

    stack = ArduPilotSitl(_sitl_or_skip(), loaded_design.airframe)  # type: ignore[attr-defined]
    params = tmp_path / "design.parm"
    assert bridge("params", "export", str(design_json), "--flavor", "ardupilot", "-o",
                  str(params)).returncode == 0
    want = read_params(params).values
    try:
        stack.start()
        with radio(stack.url, tmp_path) as device:
            up = bridge("params", "upload", str(params), "--connect", device, "--design",
                        str(design_json), "--allow-out-of-range", timeout=600)
            assert up.returncode == 0, up.stdout[-3000:] + up.stderr
            down = tmp_path / "all.parm"
            dl = bridge("params", "download", "--connect", device, "-o", str(down),
                        timeout=600)
            assert dl.returncode == 0, dl.stderr
            got = read_params(down).values
            assert len(got) > 1000
            for n, v in want.items():
                assert got[n] == pytest.approx(v, rel=1e-7, abs=0), n
            rollback = params.with_name(f"design.rollback{params.suffix}")
            rb = bridge("params", "upload", str(rollback), "--connect", device, "--force",
                        timeout=600)
            assert rb.returncode == 0, rb.stdout[-3000:] + rb.stderr
    finally:
        stack.stop()
        shutil.rmtree(stack.cwd, ignore_errors=True)


@pytest.mark.alone  # its outcome is a rate in wall time: run one at a time, not niced
def test_the_radio_limits_throughput_to_the_serial_rate(tmp_path: Path) -> None:
    """57,600 baud 8N1 is 5,760 bytes/s: 23,040 bytes take 4 s (within 10 %)."""
    import socket

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(0.5)
    with radio(f"127.0.0.1:{sink.getsockname()[1]}", tmp_path, "--baud", "57600",
               "--buffer-bytes", "30000") as device:
        fd = os.open(device, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, bytes(23040))
            got = 0
            t0 = None
            t_last = 0.0
            while got < 23040:
                try:
                    got += len(sink.recv(65536))
                except TimeoutError:
                    break
                t_last = time.monotonic()
                t0 = t0 or t_last
        finally:
            os.close(fd)
    sink.close()
    assert got == 23040
    assert t0 is not None
    # the first packet left at once; the rest took 22,788 bytes / 5,760 bytes/s
    assert t_last - t0 == pytest.approx((23040 - 252) / 5760, rel=0.1)



def test_a_download_through_a_bad_radio_fetches_every_gap(tmp_path: Path) -> None:
    """A fifth of the air packets lost: the list's burst loses many PARAM_VALUEs, and the gaps
    are fetched by index, several requests in flight, until the file equals the UDP one."""
    with sitl_bridge.SimVehicle() as sim, \
            radio(f"127.0.0.1:{sim.port}", tmp_path, "--baud", "57600", "--delay-ms", "30",
                  "--loss", "0.2", "--seed", "3") as device:
        udp = sitl_bridge.download_params(sim.url, method="list").values
        down = tmp_path / "down.params"
        dl = bridge("params", "download", "--connect", device, "--method", "list", "-o",
                    str(down))
    assert dl.returncode == 0, dl.stderr
    assert read_params(down).values == pytest.approx(udp, rel=1e-7)
