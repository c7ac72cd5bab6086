"""Parameter download through MAVLink FTP (#29): the param.pck decoder on files packed here
from ArduPilot's documented format, the FTP client against a small server in this file
(lost blocks, lost replies, refusals, silence), the fallback on our simulated vehicle, and
the real ArduPilot SITL: MAVFTP equals PARAM_REQUEST_LIST, value for value, type for type."""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from sitl_bridge.errors import LinkTimeout, ParamFileError, VehicleRefused
from sitl_bridge.link.client import VehicleInfo
from sitl_bridge.link.transport import Link, open_link
from sitl_bridge.params.files import read_params
from sitl_bridge.params.ftp import (
    PARAM_FILE,
    PARAM_FILE_WITH_DEFAULTS,
    decode_param_pck,
    download_ftp,
    read_file,
)
from sitl_bridge.params.upload import download_all

# -- param.pck, packed from ArduPilot's libraries/AP_Filesystem/README.md ------------------
#: AP_Param type -> (struct format, MAV_PARAM_TYPE of its PARAM_VALUE)
AP_TYPES = {1: ("<b", 2), 2: ("<h", 4), 3: ("<i", 6), 4: ("<f", 9)}
MAGIC, MAGIC_DEFAULTS = 0x671B, 0x671C


def pack(params: list[tuple[str, int, float, float]], *, with_defaults: bool,
         block: int = 239, total: int | None = None) -> bytes:
    """``(name, AP type, value, default)`` as param.pck: the header, then per parameter the
    type and flags byte, the shared / new name lengths byte, the new characters, the value
    (and the default when it differs and ``with_defaults``), zero pad bytes first wherever a
    value would cross a ``block`` boundary."""
    out = bytearray(struct.pack("<HHH", MAGIC_DEFAULTS if with_defaults else MAGIC,
                                len(params), len(params) if total is None else total))
    last = ""
    for name, aptype, value, default in params:
        common = 0
        while common < min(len(name), len(last), 15) and name[common] == last[common]:
            common += 1
        if common == len(name):  # at least one new character
            common -= 1
        fmt = AP_TYPES[aptype][0]
        cast = float if aptype == 4 else int
        data = struct.pack(fmt, cast(value))
        has_default = with_defaults and default != value
        if has_default:
            data += struct.pack(fmt, cast(default))
        new = name[common:].encode()
        rec = bytes([aptype | (int(has_default) << 4), common | ((len(new) - 1) << 4)]) + new
        start = len(out) + len(rec)  # where the value would begin
        if start // block != (start + len(data) - 1) // block:
            out += bytes(block - start % block)
        out += rec + data
        last = name
    return bytes(out)


PARAMS = [("ATC_ANG_PIT_P", 4, 4.5, 4.5), ("ATC_ANG_RLL_P", 4, 0.1, 4.5),
          ("ATC_RAT_RLL_P", 4, 0.135, 0.135), ("ATC_RAT_RLL_I", 4, -1e-7, 0.135),
          ("A", 1, -128, 5), ("AB", 2, -32768, 0), ("ABC", 3, 2**31 - 1, 0),
          ("LOG_BITMASK", 3, 180223, 176126), ("LOG_DISARMED", 1, 1, 0),
          ("SERIAL0_BAUD", 3, 115, 115), ("SERIAL0_PROTOCOL", 1, 2, 2)]


def f32(v: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", v))[0])


def expected(params: list[tuple[str, int, float, float]]) -> dict[str, tuple[float, int]]:
    return {n: (f32(v) if t == 4 else float(v), AP_TYPES[t][1]) for n, t, v, _d in params}


def test_decoder_reads_names_types_values_and_defaults_exactly() -> None:
    pf = decode_param_pck(pack(PARAMS, with_defaults=True, block=37))
    assert list(pf.values) == [p[0] for p in PARAMS]  # file order: the vehicle's index order
    assert {n: (pf.values[n], pf.types[n]) for n in pf.values} == expected(PARAMS)
    assert pf.values["ATC_ANG_RLL_P"] == f32(0.1) != 0.1  # the float32, not a decimal
    assert pf.values["ABC"] == 2**31 - 1  # exact: a PARAM_VALUE's float would round it
    assert pf.defaults is not None
    assert pf.defaults["ATC_ANG_RLL_P"] == 4.5
    assert pf.defaults["LOG_BITMASK"] == 176126
    assert pf.defaults["A"] == 5
    assert pf.defaults["SERIAL0_BAUD"] == 115  # no default sent: the value is the default
    assert pf.method == "ftp"


def test_decoder_without_defaults_and_with_pad_bytes() -> None:
    buf = pack(PARAMS, with_defaults=False, block=16)
    assert b"\x00\x00" in buf[6:]  # pad bytes were needed at this block size
    pf = decode_param_pck(buf + bytes(5))  # trailing pad too
    assert pf.defaults is None
    assert {n: (pf.values[n], pf.types[n]) for n in pf.values} == expected(PARAMS)


@pytest.mark.parametrize(("buf", "why"), [
    (b"\x1b\x67\x01", "Not enough data"),
    (struct.pack("<HHH", 0x1234, 0, 0), "bad magic 0x1234"),
    (pack(PARAMS, with_defaults=False)[:-2], "truncated parameter record"),
    (pack(PARAMS[:3], with_defaults=False, total=1354), "3 of the vehicle's 1354 parameters"),
    (struct.pack("<HHH", MAGIC, 3, 3) + pack(PARAMS[:2], with_defaults=False)[6:],
     "bad count 2 should be 3"),
    (pack([("X", 4, 1, 1), ("X", 4, 2, 2)], with_defaults=False), "parameter X twice"),
    (struct.pack("<HHH", MAGIC, 1, 1) + bytes([0x09, 0x00]) + b"X", "bad type 0x9"),
    (struct.pack("<HHH", MAGIC, 1, 1) + bytes([0x04, 0x05]) + b"X" + bytes(4),
     "shared parameter name prefix"),
])
def test_decoder_names_what_is_wrong(buf: bytes, why: str) -> None:
    with pytest.raises(ParamFileError, match=f"^@PARAM/param.pck: .*{why}"):
        decode_param_pck(buf)


def test_decoder_leaves_logging_alone() -> None:
    """pymavlink's decoder says why with ``logging.error``, which configures the root logger
    (a stderr handler) when it has none: not here."""
    code = ("import logging; from sitl_bridge.params.ftp import decode_param_pck\n"
            "try: decode_param_pck(bytes(6))\n"
            "except ValueError as exc: print(exc)\n"
            "print(logging.getLogger().handlers)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout == "@PARAM/param.pck: bad magic 0x0 expected 0x671b\n[]\n"
    assert out.stderr == ""


# -- a MAVFTP server serving one file (ArduPilot's GCS_FTP behaviour, in brief) -------------
@dataclass
class Server:
    """Serves ``files`` on a udpin link from a thread; ``drop`` takes replies by their index
    in the order sent (0-based) that never leave; every ReadFile / BurstReadFile size is
    recorded (param.pck must be read with one size)."""

    files: dict[str, bytes]
    drop: set[int] = field(default_factory=set)
    silent: bool = False
    statustext: str = ""
    busy_session: bool = False  # a session of ours still open: NAK Fail until ResetSessions
    busy_until_s: float = 0.0  # another's session (one-session ArduPilot): InvalidSession
    ops: list[tuple[int, int, int]] = field(default_factory=list)  # (opcode, offset, size)
    sizes: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.link = open_link("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.port = self.link.sock.getsockname()[1]
        self.sent = 0
        self.open: bytes | None = None
        self.last: tuple[int, list[bytes]] | None = None  # the last request's seq, replies
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.link.close()

    def _run(self) -> None:
        while not self.stop.is_set():
            for msg, addr in self.link.recv(0.02):
                if msg.get_type() == "FILE_TRANSFER_PROTOCOL" and not self.silent:
                    self._handle(bytes(msg.payload), addr)
                elif self.statustext and msg.get_type() == "FILE_TRANSFER_PROTOCOL":
                    self.link.send(self.link.mav.statustext_encode(6, self.statustext.encode()),
                                   addr)

    def _reply(self, addr: Any, seq: int, session: int, opcode: int, req: int,
               offset: int = 0, data: bytes = b"", burst_complete: int = 0) -> bytes:
        payload = struct.pack("<HBBBBBxI", seq & 0xFFFF, session, opcode, len(data), req,
                              burst_complete, offset) + data
        payload = payload.ljust(251, b"\x00")
        if self.sent not in self.drop:
            self.link.send(self.link.mav.file_transfer_protocol_encode(0, 255, 190,
                                                                       list(payload)), addr)
        self.sent += 1
        return payload

    def _handle(self, p: bytes, addr: Any) -> None:
        seq, session, opcode, size, _req, _bc, offset = struct.unpack_from("<HBBBBBxI", p)
        data = p[12:12 + size]
        self.ops.append((opcode, offset, size))
        if self.last is not None and self.last[0] == seq:  # a repeated request: last reply
            for payload in self.last[1]:
                self.link.send(self.link.mav.file_transfer_protocol_encode(
                    0, 255, 190, list(payload)), addr)
            return
        ack, nak, req = 128, 129, opcode

        def reply(opcode: int, **kw: Any) -> bytes:
            return self._reply(addr, seq + 1, session, opcode, req, **kw)

        out: list[bytes] = []
        if opcode == 2:  # ResetSessions
            self.open, self.busy_session = None, False
            out.append(reply(ack))
        elif opcode == 1:  # TerminateSession
            self.open = None
            out.append(reply(ack))
        elif opcode == 4:  # OpenFileRO
            name = data.decode()
            if time.monotonic() < self.busy_until_s:
                out.append(reply(nak, data=b"\x04"))  # InvalidSession
            elif self.open is not None or self.busy_session:
                out.append(reply(nak, data=b"\x01"))  # Fail: one file per session
            elif name not in self.files:
                out.append(reply(nak, data=b"\x0a"))  # FileNotFound
            else:
                self.open = self.files[name]
                out.append(reply(ack, data=struct.pack("<I", len(self.open) + 100)))
        elif opcode in (5, 15) and self.open is not None:
            self.sizes.add(size)
            out += self._read(addr, seq, session, opcode, offset, size)
        else:
            out.append(reply(nak, data=b"\x07"))
        self.last = (seq, out[-1:])

    def _read(self, addr: Any, seq: int, session: int, opcode: int, offset: int,
              size: int) -> list[bytes]:
        assert self.open is not None
        out = []
        for i in range(1 if opcode == 5 else 2000):
            chunk = self.open[offset + i * size: offset + (i + 1) * size]
            if not chunk:
                out.append(self._reply(addr, seq + 1 + i, session, 129, opcode, data=b"\x06"))
                break
            out.append(self._reply(addr, seq + 1 + i, session, 128, opcode, offset + i * size,
                                   chunk, int(len(chunk) < size and opcode == 15)))
        return out


VEHICLE = VehicleInfo(1, 1, "ardupilot", False)
#: enough parameters for a few dozen blocks, of every type
LONG = [(f"P{i:04d}_{'X' * (i % 9)}", 1 + i % 4, float(i % 97) - 40.5 * (i % 4 == 3), float(i % 5))
        for i in range(400)]


@pytest.fixture
def served() -> Iterator[tuple[Server, Link]]:
    server = Server({PARAM_FILE: pack(LONG, with_defaults=False),
                     PARAM_FILE_WITH_DEFAULTS: pack(LONG, with_defaults=True)})
    link = open_link(f"udpout:127.0.0.1:{server.port}")
    try:
        yield server, link
    finally:
        link.close()
        server.close()


def test_ftp_download_in_one_burst(served: tuple[Server, Link]) -> None:
    server, link = served
    pf = download_ftp(link, VEHICLE, timeout_s=0.2, retries=5)
    assert {n: (pf.values[n], pf.types[n]) for n in pf.values} == expected(LONG)
    assert pf.defaults == {n: float(d) if t != 4 else f32(d) if d != v else pf.values[n]
                           for n, t, v, d in LONG}
    assert [op for op, _o, _s in server.ops] == [4, 15, 1]  # open, one burst, close
    assert server.sizes == {239}


@pytest.mark.parametrize("block", [239, 110])
def test_lost_blocks_are_read_again_with_the_same_size(served: tuple[Server, Link],
                                                       block: int) -> None:
    server, link = served
    n_blocks = -(-len(server.files[PARAM_FILE]) // block)
    # blocks 1, 2, 8, the last, the EOF and the first ReadFile reply (asked again)
    server.drop = {2, 3, 9, n_blocks, n_blocks + 1, n_blocks + 2}
    data = read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2, retries=5, block_bytes=block)
    assert data == server.files[PARAM_FILE]
    assert server.sizes == {block}  # param.pck refuses a read of another size
    assert [o for op, o, _s in server.ops if op == 5] == [block, 2 * block, 8 * block, block]


def test_a_file_of_whole_blocks_and_a_lost_tail(served: tuple[Server, Link]) -> None:
    server, link = served
    whole = pack(LONG, with_defaults=False)
    whole += bytes(-len(whole) % 239)  # trailing pad bytes: whole blocks, no short one
    server.files[PARAM_FILE] = whole
    n_blocks = len(whole) // 239
    server.drop = {n_blocks - 1, n_blocks, n_blocks + 1}  # the last two blocks and the EOF
    assert read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2, retries=5) == whole
    assert decode_param_pck(whole).values == decode_param_pck(whole.rstrip(b"\x00")).values


def test_a_lost_open_reply_is_asked_again_not_opened_twice(served: tuple[Server,
                                                                         Link]) -> None:
    server, link = served
    server.drop = {0}  # the OpenFileRO ACK: a new request would get NAK Fail (already open)
    assert read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2,
                     retries=5) == server.files[PARAM_FILE]
    assert [op for op, _o, _s in server.ops][:2] == [4, 4]


def test_a_session_left_open_is_reset(served: tuple[Server, Link]) -> None:
    server, link = served
    server.busy_session = True
    assert read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2,
                     retries=5) == server.files[PARAM_FILE]
    assert [op for op, _o, _s in server.ops][:3] == [4, 2, 4]


def test_another_session_is_waited_out_once(served: tuple[Server, Link],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    from sitl_bridge.params import ftp

    server, link = served
    monkeypatch.setattr(ftp, "SESSION_TIMEOUT_S", 0.3)
    server.busy_until_s = time.monotonic() + 0.15  # its ResetSessions spares that session
    assert read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2,
                     retries=5) == server.files[PARAM_FILE]
    assert [op for op, _o, _s in server.ops][:5] == [4, 2, 4, 2, 4]
    server.busy_until_s = time.monotonic() + 10
    with pytest.raises(VehicleRefused, match="OpenFileRO @PARAM/param.pck: InvalidSession"):
        read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2, retries=5)


def test_refusal_is_at_once_and_silence_after_the_open_tries(served: tuple[Server,
                                                                            Link]) -> None:
    server, link = served
    t0 = time.monotonic()
    with pytest.raises(VehicleRefused, match="OpenFileRO @PARAM/nothing: FileNotFound"):
        read_file(link, VEHICLE, "@PARAM/nothing", timeout_s=0.5, retries=20)
    assert time.monotonic() - t0 < 0.5
    server.silent = True
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout, match="OpenFileRO: no answer after 3 tries of 0.1 s"):
        read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.1, retries=20, open_tries=3)
    assert 0.3 <= time.monotonic() - t0 < 1.0


def test_ftp_disabled_is_a_refusal(served: tuple[Server, Link]) -> None:
    server, link = served
    server.silent, server.statustext = True, "FTP disabled"
    with pytest.raises(VehicleRefused, match="MAVFTP: the vehicle says 'FTP disabled'"):
        read_file(link, VEHICLE, PARAM_FILE, timeout_s=0.2, retries=20)


def test_auto_uses_ftp_and_ftp_alone_raises(served: tuple[Server, Link]) -> None:
    server, link = served
    pf = download_all(link, VEHICLE, 0.2, 5)  # the upload's preflight: no defaults asked
    assert pf.method == "ftp"
    assert pf.defaults is None
    assert len(pf.values) == len(LONG)
    del server.files[PARAM_FILE]
    with pytest.raises(VehicleRefused, match="FileNotFound"):
        download_all(link, VEHICLE, 0.2, 5, method="ftp")
    with pytest.raises(ValueError, match="method 'mavftp': choose one of auto, ftp, list"):
        download_all(link, VEHICLE, 0.2, 5, method="mavftp")


# -- our simulated vehicle: it NAKs MAVFTP, so auto falls back --------------------------------
def bridge(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_bridge.cli", *args],
                          capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture(scope="module")
def ardu_sim() -> Iterator[str]:
    import sitl_bridge

    with sitl_bridge.SimVehicle(flavor="ardupilot") as sim:
        yield sim.url


def test_auto_falls_back_to_the_list_on_our_vehicle(ardu_sim: str) -> None:
    import sitl_bridge

    with sitl_bridge.connect(ardu_sim) as conn:
        t0 = time.monotonic()
        auto = sitl_bridge.download_params(conn)
        took_s = time.monotonic() - t0
        listed = sitl_bridge.download_params(conn, method="list")
        with pytest.raises(VehicleRefused, match="OpenFileRO .*: FileNotFound"):
            sitl_bridge.download_params(conn, method="ftp")
    assert auto.method == "list"
    assert "FileNotFound" in auto.fallback
    assert auto.defaults is None
    assert auto.values == listed.values
    assert auto.types == listed.types
    assert listed.fallback == ""
    assert auto.comments[1].startswith("method: PARAM_REQUEST_LIST (MAVFTP not used: ")
    assert took_s < 5


def test_cli_methods_and_their_exit_codes(ardu_sim: str, tmp_path: Path) -> None:
    out = tmp_path / "v.parm"
    ftp = bridge("params", "download", "--connect", ardu_sim, "--method", "ftp", "-o", str(out))
    assert ftp.returncode == 5, ftp.stderr
    assert ftp.stderr.strip().splitlines()[-1].startswith("sitl-bridge params: error: MAVFTP "
                                                          "OpenFileRO")
    assert "Traceback" not in ftp.stderr
    assert not out.exists()
    auto = bridge("params", "download", "--connect", ardu_sim, "-o", str(out))
    assert auto.returncode == 0, auto.stderr
    assert "(PARAM_REQUEST_LIST, " in auto.stdout
    assert "MAVFTP not used (MAVFTP OpenFileRO" in auto.stderr
    assert read_params(out).header_value("method").startswith("PARAM_REQUEST_LIST")
    bad = bridge("params", "download", "--connect", ardu_sim, "--method", "mavftp", "-o",
                 str(tmp_path / "b.parm"))
    assert bad.returncode == 2
    assert "invalid choice: 'mavftp'" in bad.stderr
    nodef = bridge("params", "download", "--connect", ardu_sim, "--method", "list",
                   "--defaults", str(tmp_path / "d.parm"), "-o", str(tmp_path / "c.parm"))
    assert nodef.returncode == 2
    assert "--defaults needs MAVFTP" in nodef.stderr
    nodef = bridge("params", "download", "--connect", ardu_sim, "--defaults",
                   str(tmp_path / "d.parm"), "-o", str(tmp_path / "c.parm"))
    assert nodef.returncode == 5
    assert "the vehicle sent no defaults" in nodef.stderr
    assert not (tmp_path / "c.parm").exists()
    assert not (tmp_path / "d.parm").exists()


# -- the real ArduPilot SITL ------------------------------------------------------------------
@pytest.fixture(scope="module")
def arducopter() -> Iterator[str]:
    """ArduCopter SITL with its own physics (``--model quad``), MAVLink on TCP 5760."""
    from sitl_bridge.stacks.ardupilot import BASE_PORT, ardupilot_root
    from sitl_bridge.stacks.launch import SitlMissing, StackProcess, sitl_dir, temp_cwd

    try:
        root = ardupilot_root(sitl_dir())
    except SitlMissing as exc:
        pytest.skip(f"real ArduPilot SITL absent: {exc}")
    cwd = temp_cwd("ftp-params")
    proc = StackProcess("arducopter", [str(root / "arducopter"), "--model", "quad",
                                       "--speedup", "1", "-w", "-I0", "--defaults",
                                       str(root / "copter.parm"), "--serial0", "tcp:0"], cwd)
    try:
        up = proc.wait_for_output(rf"SERIAL0 on TCP port {BASE_PORT}|bind failed on port \d+", 60)
        assert "failed" not in up.group(0), f"arducopter: {up.group(0)} (another SITL runs)"
        yield f"tcp:127.0.0.1:{BASE_PORT}"
    finally:
        proc.stop()
        shutil.rmtree(cwd, ignore_errors=True)


@pytest.mark.slow
@pytest.mark.realstack_quick
def test_real_ardupilot_ftp_equals_the_list_value_for_value(arducopter: str) -> None:
    """Both downloads of ArduCopter 4.7.0-dev: the same 1,354 names in the same order, the
    same MAV_PARAM_TYPE, the same float32 bits. A value the vehicle changes by itself between
    two reads (the boot's sensor ids, the barometer's ground pressure) must equal one of the
    list downloads taken before and after; a value set here shows with its old default."""
    from sitl_bridge.link.client import identify
    from sitl_bridge.params.upload import read_param, set_param

    link = open_link(arducopter)
    try:
        info = identify(link, 30)
        booted = read_param(link, info, "ATC_RAT_RLL_P")[0]  # -w: its default
        assert set_param(link, info, "ATC_RAT_RLL_P", 0.2, 9) == f32(0.2)
        before = download_all(link, info, method="list")
        ftp = download_all(link, info, method="ftp", with_defaults=True)
        after = download_all(link, info, method="list")
    finally:
        link.close()
    assert ftp.method == "ftp"
    assert len(ftp.values) > 1000
    assert list(ftp.values) == list(before.values) == list(after.values)
    assert ftp.types == before.types == after.types
    bits = struct.Struct("<f")
    moved = [n for n in ftp.values if bits.pack(before.values[n]) != bits.pack(after.values[n])]
    assert len(moved) < 10, moved  # the comparison below is not vacuous
    for n, v in ftp.values.items():  # a PARAM_VALUE carries a float32, integers C-cast
        assert bits.pack(v) in (bits.pack(before.values[n]), bits.pack(after.values[n])), n
    assert ftp.values["ATC_RAT_RLL_P"] == f32(0.2)
    assert ftp.defaults is not None
    assert set(ftp.defaults) == set(ftp.values)
    assert ftp.defaults["ATC_RAT_RLL_P"] == booted != ftp.values["ATC_RAT_RLL_P"]
    changed = [n for n, v in ftp.values.items() if ftp.defaults[n] != v]
    assert "ATC_RAT_RLL_P" in changed
    assert len(changed) < 60, changed  # sensor ids set at boot, calibrations, ours
