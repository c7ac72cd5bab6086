"""Real flight logs (PX4 ULog, ArduPilot DataFlash, tlog): import, info, precheck, verdicts.

Inputs are real files: a trimmed copy of a PX4 SITL ULog (tests/data/SOURCES.md), the real
ArduCopter DataFlash sample in ../shared/logs (skipped with the reason when absent), and
variants made from them with the projects' own libraries (pyulog's writer) or by cutting
bytes off (a log cut short).
"""

from __future__ import annotations

import array
import json
import math
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from sitl_procs import bridge

from mavquad.airframe import Airframe
from mavquad.design import design_from_dict
from sitl_bridge.link.transport import mavlink
from sitl_bridge.logs.convert import LogFacts, import_log, load_flight_log
from sitl_bridge.logs.detect import LogFormatError, detect_format
from sitl_bridge.logs.precheck import precheck
from sitl_bridge.logs.stackparams import closed_loop_poles, log_gains, param_differences
from sitl_bridge.params.gains import k_to_params

DATA = Path(__file__).resolve().parent / "data"
ULOG = DATA / "px4_sitl_trimmed.ulg"
SHARED_LOGS = Path(os.environ.get("MAVQUAD_SHARED_LOGS",
                                  Path(__file__).resolve().parents[1] / ".." / "shared" / "logs"))
DATAFLASH = SHARED_LOGS / "amc_backend_log_80k.bin"
needs_dataflash = pytest.mark.skipif(not DATAFLASH.exists(),
                                     reason=f"real DataFlash sample not found at {DATAFLASH} "
                                            "(set MAVQUAD_SHARED_LOGS)")


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bridge(*args), capture_output=True, text=True, timeout=120,
                          check=False)


def read_mcap(path: Path) -> tuple[dict[str, list[tuple[int, dict]]], dict, dict]:
    by_topic: dict[str, list[tuple[int, dict]]] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        schemas = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append((message.log_time,
                                                           json.loads(message.data)))
            schemas[channel.topic] = json.loads(schema.data)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return by_topic, schemas, meta


def assert_valid_mcap(path: Path) -> int:
    """Every record of the file read back with its CRCs checked, a summary whose statistics
    count the messages there are, and JSON channels with JSON Schema schemas: what the
    ``mcap`` reader and Foxglove need. Returns the message count."""
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as fh:
        kinds: dict[str, int] = {}
        for rec in StreamReader(fh, skip_magic=False, validate_crcs=True).records:
            kinds[type(rec).__name__] = kinds.get(type(rec).__name__, 0) + 1
    for kind in ("Header", "ChunkIndex", "MessageIndex", "Statistics", "SummaryOffset",
                 "DataEnd", "Footer"):
        assert kinds.get(kind), (kind, kinds)
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
        assert summary.statistics.message_count == n == kinds.get("Message", 0)
        for ch in summary.channels.values():
            assert ch.message_encoding == "json"
            assert summary.schemas[ch.schema_id].encoding == "jsonschema"
    return n


def same(a: object, b: object) -> bool:
    if isinstance(a, array.array):  # DataFlash 'a' fields (int16[32])
        a = a.tolist()
    if isinstance(a, float) and math.isnan(a):
        return b is None
    if isinstance(a, float) and isinstance(b, int | float):
        return a == b or math.isclose(a, b, rel_tol=0, abs_tol=0)
    return a == b


# -- format by content -----------------------------------------------------------------------
def test_format_is_recognised_by_content_not_name(tmp_path: Path) -> None:
    disguised = tmp_path / "flight.tlog"
    disguised.write_bytes(ULOG.read_bytes())
    assert detect_format(disguised) == "ulog"
    junk = tmp_path / "flight.ulg"
    junk.write_bytes(b"PK\x03\x04 a zip file, not a log")
    with pytest.raises(LogFormatError, match=r"flight.ulg: not an MCAP.*50 4b 03 04"):
        detect_format(junk)
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(LogFormatError, match="empty"):
        detect_format(empty)


# -- import round trips ----------------------------------------------------------------------
def test_ulog_import_round_trip(tmp_path: Path) -> None:
    from pyulog import ULog

    out = tmp_path / "px4.mcap"
    res = run("log", "import", str(ULOG), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "messages imported" in res.stdout
    ulog = ULog(str(ULOG))
    topics, schemas, meta = read_mcap(out)
    for d in ulog.data_list:
        topic = f"/ulog/{d.name}/{d.multi_id}"
        rows = topics[topic]
        fields = [f.field_name for f in d.field_data if not f.field_name.startswith("_padding")]
        assert set(schemas[topic]["properties"]) == set(fields)
        assert schemas[topic]["title"] == d.name
        assert len(rows) == len(d.data["timestamp"])
        order = np.argsort(d.data["timestamp"], kind="stable")
        for f in fields:  # every logged value reaches the MCAP
            want = d.data[f][order].tolist()
            got = [r[f] for _t, r in rows]
            assert all(same(w, g) for w, g in zip(want, got, strict=True)), (topic, f)
    assert "/ulog/sensor_baro/1" in topics  # multi-instance: one channel per instance
    params = meta["log.parameters"]
    assert len(params) == len(ulog.initial_parameters) == 875
    assert float(params["MC_ROLLRATE_K"]) == pytest.approx(1.05, rel=1e-6)
    assert meta["log.info"]["sys_name"] == "PX4"
    assert meta["log.info"]["ver_hw"] == "PX4_SITL"
    att = ulog.get_dataset("vehicle_attitude")
    assert len(topics["/state"]) == len(att.data["timestamp"])
    tq = ulog.get_dataset("vehicle_torque_setpoint")
    got = [r["roll_norm"] for _t, r in topics["/torque_setpoint"]]
    assert got == pytest.approx(tq.data["xyz[0]"].tolist(), abs=1e-7)
    assert all(r["roll_nm"] is None for _t, r in topics["/torque_setpoint"])  # no airframe
    assert len(topics["/events"]) == len(ulog.logged_messages)
    imp = meta["mavquad.import"]
    assert imp["vehicle"] == "multirotor"
    assert len(json.loads(imp["armed_s"])) == 1
    assert not (tmp_path / "px4.mcap.partial").exists()
    assert assert_valid_mcap(out) == sum(len(r) for r in topics.values())


def test_ulog_columns_encode_exactly() -> None:
    """The column encoder (orjson over whole numpy columns) gives back every value bit for
    bit: doubles at their extremes, float32 as the double it is, the sign of zero, the
    integer limits; NaN and infinities as null; a strided view (pyulog's columns) too; a
    constant column folded into the template keeps its exact value."""
    from types import SimpleNamespace

    from sitl_bridge.logs.ulog import _json_tokens, _topic_messages

    f64 = np.array([0.1, -0.0, 5e-324, 1.7976931348623157e308, 1e16, 1e-7, 2.5, np.nan,
                    np.inf, -np.inf])
    f32 = np.array([0.1, -0.0, 1.4e-45, 3.4028235e38, 1e-7, np.nan, np.inf], dtype=np.float32)
    ints = [np.array([np.iinfo(t).min, np.iinfo(t).max, 0], dtype=t)
            for t in (np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32, np.int64,
                      np.uint64)]
    rec = np.zeros(3, dtype=[("t", "<u8"), ("x", "<f4"), ("b", "i1")])
    rec["x"] = [0.3, -0.0, 7.5]
    rec["b"] = [1, 0, 1]
    for col in [f64, f32, *ints, rec["x"], rec["b"]]:
        got = [json.loads(t) for t in _json_tokens(col)]
        want = [None if isinstance(v, float) and not math.isfinite(v) else v
                for v in col.tolist()]
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            assert g == w, (col.dtype, g, w)
            assert type(g) is type(w), (col.dtype, g, w)
            if isinstance(w, float):
                assert math.copysign(1.0, g) == math.copysign(1.0, w)
    n = 4
    data = {"timestamp": np.arange(n, dtype=np.uint64), "neg0": np.full(n, -0.0),
            "mixed0": np.array([0.0, -0.0, 0.0, 0.0]), "nan": np.full(n, np.nan),
            "f32": np.full(n, 0.1, dtype=np.float32), "100%": np.ones(n, dtype=np.int8)}
    d = SimpleNamespace(data=data, field_data=[SimpleNamespace(field_name=k) for k in data])
    rows = [json.loads(m) for m in _topic_messages(d)]
    assert [r["timestamp"] for r in rows] == list(range(n))
    assert all(math.copysign(1.0, r["neg0"]) == -1.0 for r in rows)
    assert [math.copysign(1.0, r["mixed0"]) for r in rows] == [1.0, -1.0, 1.0, 1.0]
    assert all(r["nan"] is None and r["f32"] == float(np.float32(0.1)) and r["100%"] == 1
               for r in rows)


def test_ulog_state_matches_the_attitude_quaternion(tmp_path: Path) -> None:
    from pyulog import ULog

    log, facts = load_flight_log(ULOG)
    assert facts is not None
    att = ULog(str(ULOG)).get_dataset("vehicle_attitude")
    q = np.column_stack([att.data[f"q[{i}]"] for i in range(4)])
    # rotate the body x axis by q and compare its pitch with theta: an independent formula
    w, x, y, z = q.T
    body_x_down = 2 * (x * z - w * y)  # NED z component of the body x axis
    assert np.arcsin(-body_x_down) == pytest.approx(log.states[:, 2], abs=1e-6)
    assert facts.rates_hz["vehicle_attitude"] == pytest.approx(20.0, rel=0.05)


@needs_dataflash
def test_dataflash_import_round_trip(tmp_path: Path) -> None:
    from pymavlink import DFReader

    out = tmp_path / "ap.mcap"
    res = run("log", "import", str(DATAFLASH), "-o", str(out))
    assert res.returncode == 0, res.stderr
    topics, schemas, meta = read_mcap(out)
    r = DFReader.DFReader_binary(str(DATAFLASH), zero_time_base=True)
    want: dict[str, list[dict]] = {}
    params = {}
    while (m := r.recv_msg()) is not None:
        want.setdefault(m.get_type(), []).append(m.to_dict())
        if m.get_type() == "PARM":
            params[m.Name] = m.Value
    r.close()
    for name, rows in want.items():
        got = [d for _t, d in topics[f"/dataflash/{name}"]]
        assert len(got) == len(rows), name
        for w, g in zip(rows, got, strict=True):
            assert all(same(v, g[k]) for k, v in w.items()), name
    assert len(meta["log.parameters"]) == len(params) > 300
    assert float(meta["log.parameters"]["ATC_RAT_RLL_P"]) == pytest.approx(params["ATC_RAT_RLL_P"])
    imu = schemas["/dataflash/IMU"]
    assert "units: rad/s" in imu["properties"]["GyrX"]["description"]  # from FMTU / UNIT
    assert "instance field I" in imu["description"]
    assert "µs" in schemas["/dataflash/PIDR"]["properties"]["TimeUS"]["description"]
    assert meta["log.info"]["firmware"].startswith("ArduCopter V4.6.2")
    assert len(topics["/torque_setpoint"]) == len(want["RATE"])
    assert [d["roll_norm"] for _t, d in topics["/torque_setpoint"]] == pytest.approx(
        [d["ROut"] for d in want["RATE"]])
    assert assert_valid_mcap(out) == sum(len(r) for r in topics.values())


def test_tlog_import_carries_armed_and_parameters(tmp_path: Path) -> None:
    tlog = tmp_path / "gcs.tlog"
    tlog.write_bytes(_tlog(armed_from=50, n=500, rate_hz=50))
    out = tmp_path / "gcs.mcap"
    res = run("log", "import", str(tlog), "-o", str(out))
    assert res.returncode == 0, res.stderr
    topics, _schemas, meta = read_mcap(out)
    assert len(topics["/state"]) == 500
    assert meta["log.parameters"]["MC_ROLL_P"] == repr(float(np.float32(6.5)))
    armed = json.loads(meta["mavquad.import"]["armed_s"])
    assert armed[0][0] == pytest.approx(1.0, abs=0.03)  # on the vehicle clock (time_boot_ms)
    with open(out, "rb") as fh:  # a tlog's publish times stay the vehicle's own
        pub = [(m.publish_time, m.log_time) for _s, c, m in make_reader(fh).iter_messages()
               if c.topic == "/state"]
    assert [p for p, _t in pub[:2]] == [0, 20_000_000]  # time_boot_ms 0, 20 ms
    assert all(p != t for p, t in pub)
    assert_valid_mcap(out)


def _tlog(*, armed_from: int, n: int, rate_hz: float) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_700_000_000_000_000
    blob = b""
    dt_us = int(1e6 / rate_hz)
    for k in range(n):
        t = t0 + 5_000_000 + k * dt_us  # boot 5 s before the first ATTITUDE
        msgs = [mav.attitude_encode(int((5_000_000 + k * dt_us) / 1000) - 5000,
                                    0.05 * math.sin(k / 7), 0.01 * math.cos(k / 7), 0.0, 0.0,
                                    0.0, 0.0)]
        if k % 10 == 0:
            msgs.append(mav.heartbeat_encode(2, 12, 128 if k >= armed_from else 0, 0, 4))
        if k == 0:
            msgs.append(mav.param_value_encode(b"MC_ROLL_P", 6.5, 9, 1, 0))
        for m in msgs:
            blob += struct.pack(">Q", t) + m.pack(mav)
    return blob


# -- log info on each format -----------------------------------------------------------------
@pytest.mark.parametrize("which", ["ulog", "dataflash", "tlog"])
def test_log_info_on_each_format(which: str, tmp_path: Path) -> None:
    if which == "dataflash" and not DATAFLASH.exists():
        pytest.skip(f"real DataFlash sample not found at {DATAFLASH}")
    path = {"ulog": ULOG, "dataflash": DATAFLASH, "tlog": tmp_path / "x.tlog"}[which]
    if which == "tlog":
        path.write_bytes(_tlog(armed_from=0, n=100, rate_hz=50))
    res = run("log", "info", str(path))
    assert res.returncode == 0, res.stderr
    assert f"format {which}; vehicle multirotor" in res.stdout
    assert "/state" in res.stdout
    expect = {"ulog": ["/ulog/vehicle_attitude/0", "vehicle_attitude 20.0 Hz",
                       "armed: 15.2-30.4 s", "vehicle_torque_setpoint"],
              "dataflash": ["/dataflash/PIDR", "armed: none", "ATT 9.8 Hz",
                            "ArduCopter V4.6.2", "1077 parameters"],
              "tlog": ["/mavlink/ATTITUDE", "ATTITUDE 50.0 Hz", "controller output from "
                       "nothing"]}[which]
    for text in expect:
        assert text in res.stdout, text


# -- verdicts that say the log cannot decide --------------------------------------------------
@needs_dataflash
def test_never_armed_dataflash_is_inconclusive() -> None:
    res = run("check-log", str(DATAFLASH), "--json")
    assert res.returncode == 3, res.stderr
    doc = json.loads(res.stdout)
    assert doc["verdict"] == "INCONCLUSIVE"
    assert any("never armed" in r for r in doc["reasons"])
    assert doc["flavor"] == "ardupilot"
    assert len(doc["param_poles"]) == 9  # the flown plant: 6 + the 3 actuator lags
    assert "check" not in doc  # no pole table presented as evidence


def test_px4_sample_logged_too_slowly_is_inconclusive(design_json: Path) -> None:
    res = run("check-log", str(ULOG), "--design", str(design_json))
    assert res.returncode == 3, res.stderr
    assert "logged too slowly" in res.stdout
    assert "never armed" not in res.stdout
    assert "flown 11.4 s" in res.stdout  # armed and airborne: the flown segment was found
    # the design's parameters are not PX4's defaults: said, parameter by parameter
    assert "differ from the design's: MC_ROLL_P" in res.stdout
    assert "verdict: INCONCLUSIVE" in res.stdout
    assert "identified" not in res.stdout


def test_imported_mcap_gets_the_same_precheck(tmp_path: Path) -> None:
    out = tmp_path / "px4.mcap"
    assert run("log", "import", str(ULOG), "-o", str(out)).returncode == 0
    res = run("check-log", str(out), "--json")
    assert res.returncode == 3, res.stderr
    assert any("logged too slowly" in r for r in json.loads(res.stdout)["reasons"])


def test_tlog_without_controller_output_is_inconclusive(tmp_path: Path, design_json: Path
                                                        ) -> None:
    tlog = tmp_path / "fast.tlog"
    tlog.write_bytes(_tlog(armed_from=0, n=3000, rate_hz=250))
    res = run("check-log", str(tlog), "--design", str(design_json), "--json")
    assert res.returncode == 3, res.stderr
    reasons = json.loads(res.stdout)["reasons"]
    assert any("neither the controller output" in r for r in reasons)
    assert not any("too slowly" in r for r in reasons)  # 250 Hz is fast enough for the design


# -- precheck rules on known cases ------------------------------------------------------------
def _facts(**kw: object) -> LogFacts:
    base: dict = {"fmt": "ulog", "vehicle": "multirotor", "vehicle_source": "test",
                  "armed_s": [(0.0, 30.0)], "airborne_s": [(2.0, 28.0)],
                  "airborne_source": "test", "rates_hz": {"att": 250.0},
                  "state_source": "test", "torque_source": "test torque", "params": {},
                  "setpoint_span_rad": 0.002, "setpoint_source": "test setpoint"}
    base.update(kw)
    return LogFacts(**base)


def _states(rate_hz: float, dur_s: float, amp: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0, dur_s, 1 / rate_hz)
    x = np.zeros((t.size, 6))
    x[:, 1] = amp * np.sin(2 * t)
    return t, x


POLES = np.array([-2 + 2j, -2 - 2j, -3, -10, -12, -15])


def test_precheck_decides_on_a_good_log() -> None:
    t, x = _states(250, 30, 0.2)
    pc = precheck(_facts(), t, x, POLES)
    assert pc.decidable, pc.reasons
    assert pc.flown_s == [(2.0, 28.0)]
    assert pc.needed_rate_hz == pytest.approx(75.0)


@pytest.mark.parametrize(("change", "reason"), [
    ({"armed_s": []}, "never armed"),
    ({"airborne_s": []}, "never airborne"),
    ({"airborne_s": [(2.0, 5.0)]}, "shorter than"),
    ({"torque_source": ""}, "neither the controller output"),
    ({"vehicle": "unknown"}, "vehicle type is not in the log"),
    ({"setpoint_span_rad": 0.3}, "the attitude setpoint moves by 0.3 rad"),
    ({"setpoint_span_rad": None}, "no attitude setpoint logged"),
])
def test_precheck_reasons(change: dict, reason: str) -> None:
    t, x = _states(250, 30, 0.2)
    pc = precheck(_facts(**change), t, x, POLES)
    assert not pc.decidable
    assert any(reason in r for r in pc.reasons), pc.reasons
    assert all("would decide" in r for r in pc.reasons)


def test_precheck_rate_and_excitation() -> None:
    t, x = _states(50, 30, 0.2)  # 50 Hz < 5 x 15 rad/s
    slow = precheck(_facts(), t, x, POLES)
    assert any("logged too slowly" in r and "75.0 Hz" in r for r in slow.reasons)
    t, x = _states(250, 30, 0.001)
    still = precheck(_facts(), t, x, POLES)
    assert any("not excited" in r for r in still.reasons)


# -- other vehicles, cut-short and garbage logs ---------------------------------------------
def _fixed_wing_ulog(path: Path) -> None:
    from pyulog import ULog

    ulog = ULog(str(ULOG))
    ulog.get_dataset("vehicle_status").data["vehicle_type"][:] = 2  # FIXED_WING
    ulog.initial_parameters["MAV_TYPE"] = 1
    ulog.write_ulog(str(path))


def test_fixed_wing_ulog_gets_a_clear_message(tmp_path: Path) -> None:
    fw = tmp_path / "plane.ulg"
    _fixed_wing_ulog(fw)
    res = run("check-log", str(fw))
    assert res.returncode == 2
    assert "a fixed-wing log (vehicle_status.vehicle_type 2)" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr
    info = run("log", "info", str(fw))
    assert "vehicle fixed-wing" in info.stdout


def test_cut_short_ulog_reads_as_far_as_it_goes(tmp_path: Path) -> None:
    cut = tmp_path / "cut.ulg"
    blob = ULOG.read_bytes()
    cut.write_bytes(blob[: int(len(blob) * 0.6) + 3])  # mid-record
    out = tmp_path / "cut.mcap"
    res = run("log", "import", str(cut), "-o", str(out))
    assert "Traceback" not in res.stderr
    assert res.returncode == 0, res.stderr
    assert "note:" in res.stdout or "imported" in res.stdout
    chk = run("check-log", str(cut))
    assert chk.returncode in (2, 3)
    assert "Traceback" not in chk.stderr


@needs_dataflash
def test_cut_short_dataflash(tmp_path: Path) -> None:
    cut = tmp_path / "cut.bin"
    cut.write_bytes(DATAFLASH.read_bytes()[:40_003])
    res = run("log", "info", str(cut))
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    chk = run("check-log", str(cut))
    assert chk.returncode == 3
    assert "never armed" in chk.stdout


@pytest.mark.parametrize("content", [b"ULog\x01\x12\x35\x01" + b"\xff" * 200,
                                     b"\xa3\x95\x80" + b"\x00" * 50,
                                     b"just some text\n" * 20])
def test_garbage_gives_one_line_and_no_output(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(content)
    out = tmp_path / "bad.mcap"
    res = run("log", "import", str(bad), "-o", str(out))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert str(bad) in res.stderr
    assert not out.exists()
    assert not (tmp_path / "bad.mcap.partial").exists()
    for cmd in (("check-log", str(bad)), ("log", "info", str(bad))):
        r = run(*cmd)
        assert r.returncode == 2, (cmd, r.stdout)
        assert "Traceback" not in r.stderr


# -- the gains a log's parameters fly ---------------------------------------------------------
def test_log_parameters_invert_to_the_design_gains(design_json: Path) -> None:
    design = design_from_dict(json.loads(design_json.read_text()))
    for flavor in ("px4", "ardupilot"):
        params = k_to_params(design.k, design.airframe, flavor)
        got = log_gains(params, design.airframe)
        assert got is not None
        assert got[0] == flavor
        assert got[1] == pytest.approx(design.k, rel=1e-9)
        assert param_differences(params, design, flavor) == []
        designed = sorted((complex(*p) for p in design.doc["poles"]),
                          key=lambda z: (round(z.real, 6), z.imag))
        flown = sorted(closed_loop_poles(got[1], design.airframe),
                       key=lambda z: (round(z.real, 6), z.imag))
        assert flown == pytest.approx(designed, abs=1e-6)
        first = next(iter(params))
        params[first] *= 1.5
        assert param_differences(params, design, flavor)[0].startswith(first)


def test_import_with_airframe_gives_newton_metres(tmp_path: Path) -> None:
    out = tmp_path / "px4.mcap"
    import_log(ULOG, out, airframe=Airframe.paper())
    topics, _s, _m = read_mcap(out)
    row = topics["/torque_setpoint"][100][1]
    assert row["roll_nm"] == pytest.approx(row["roll_norm"] * Airframe.paper().max_torque_roll_nm)


def test_logs_package_imports_no_vehicle_or_streamer() -> None:
    import ast

    pkg = Path(__file__).resolve().parents[1] / "sitl_bridge" / "logs"
    offenders = []
    for path in sorted(pkg.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and node.module:
                mod = node.module.split(".")[-1]
                if mod in ("vehicle", "fly", "physics", "onboard", "campaign", "demo"):
                    offenders.append(f"{path.name}: {node.module}")
    assert not offenders, offenders


# -- a ULog that can decide: known poles, written by pyulog ------------------------------------
@pytest.mark.parametrize("mistuned", [False, True])
def test_ulog_with_known_poles_passes_or_fails(tmp_path: Path, design_json: Path,
                                               mistuned: bool) -> None:
    from px4_synthetic import write_flight

    design = design_from_dict(json.loads(design_json.read_text()))
    k = design.k.copy()
    if mistuned:  # rate gains halved behind the design's back
        for i in range(3):
            k[i, 2 * i + 1] *= 0.5
    path = tmp_path / "flight.ulg"
    write_flight(path, k, design.airframe, flight_s=12.0)
    res = run("check-log", str(path), "--design", str(design_json), "--json")
    doc = json.loads(res.stdout)
    # the precheck lets it through: armed, flown, 250 Hz, input known, setpoint held
    assert doc["precheck_reasons"] == []
    assert any("attitude setpoint spans" in f for f in doc["facts"])
    assert doc["flown_s"][0][1] - doc["flown_s"][0][0] == pytest.approx(12.0, abs=0.6)
    if mistuned:
        assert res.returncode == 1, res.stdout
        assert doc["verdict"] == "FAIL"
        assert len(doc["param_differences"]) == 6
        yaw = [m for m in doc["check"]["matches"] if m["designed"][1] > 0][0]
        assert yaw["error"] > 0.5
    else:
        assert res.returncode == 0, res.stdout
        assert doc["verdict"] == "PASS"
        assert doc["param_differences"] == []
    from sitl_bridge.logs.stackparams import closed_loop_poles as poles_of

    assert len(doc["param_poles"]) == 9  # the flown plant: 6 + the 3 actuator lags
    assert sorted(poles_of(k, design.airframe), key=lambda z: (z.real, z.imag)) == pytest.approx(
        sorted((complex(*p) for p in doc["param_poles"]), key=lambda z: (z.real, z.imag)),
        abs=1e-3)  # the poles the log's (float32) parameters give are the flown K's


def test_ulog_with_appended_data_flag(tmp_path: Path) -> None:
    """The flag-bits message (ULog spec: 3-byte header, compat[8], incompat[8], offsets[3])
    marked DATA_APPENDED with the appended section starting half-way through the data:
    pyulog's own appended-data path reads it; the result is a clear import with a note."""
    blob = bytearray(ULOG.read_bytes())
    assert blob[16 + 2] == ord("B")  # the flag-bits message follows the 16-byte header
    i = 16
    while i < len(blob) // 2:  # a message boundary half-way through
        size, _kind = struct.unpack_from("<HB", blob, i)
        i += 3 + size
    blob[16 + 3 + 8] |= 0x01
    struct.pack_into("<Q", blob, 16 + 3 + 16, i)
    path = tmp_path / "appended.ulg"
    path.write_bytes(bytes(blob))
    out = tmp_path / "appended.mcap"
    res = run("log", "import", str(path), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "note: the ULog has appended data sections" in res.stdout
    assert not [line for line in res.stdout.splitlines() if line.startswith("Warning")]
    assert "Traceback" not in res.stderr
    chk = run("check-log", str(path))
    assert chk.returncode in (2, 3)
    assert "Traceback" not in chk.stderr


def test_unwritable_output_is_one_line(tmp_path: Path) -> None:
    res = run("log", "import", str(ULOG), "-o", str(tmp_path / "no" / "such" / "out.mcap"))
    assert res.returncode == 2
    assert "out.mcap: cannot write: No such file or directory" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    again = run("log", "import", str(tmp_path / "none.ulg"), "-o", str(tmp_path / "o.mcap"))
    assert again.returncode == 2
    assert "none.ulg: cannot read" in again.stderr
    assert not (tmp_path / "o.mcap").exists()


def test_precheck_free_responses_need_no_held_setpoint() -> None:
    t, x = _states(250, 30, 0.2)
    pc = precheck(_facts(setpoint_span_rad=0.3, torque_source=""), t, x, POLES, resets=3)
    assert pc.decidable, pc.reasons
