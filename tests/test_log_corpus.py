"""The log corpus (``logs/corpus/``, sources and licences in its ``SOURCES.md``) and hand-made
hostile files, through ``log info``, ``log import`` and ``check-log`` as real processes.

Every file gets a result or a one-line reason with a documented exit code (docs/sitl.md: 0
done, 1 FAIL, 2 unusable input, 3 INCONCLUSIVE), never a traceback. On the ArduCopter 3.x
logs (``TimeMS`` stamps, firmware "APM:Copter V3.3-dev", no FMTU) the armed and airborne
intervals and the logging rates are checked against what pymavlink's own reader, DFReader,
shows for the same file, read directly here.
"""

from __future__ import annotations

import json
import random
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from sitl_procs import bridge

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "logs" / "corpus"
DESIGN = ROOT / "logs" / "design-px4.json"
LOGS = sorted(p for p in CORPUS.iterdir() if p.suffix in (".bin", ".ulg", ".tlog"))
COPTER_3X = [p for p in LOGS if p.name.startswith("arducopter-3.")]
#: The documented exit codes of each command (docs/logs.md, docs/sitl.md).
EXITS = {"info": {0, 2}, "import": {0, 2}, "check": {0, 1, 2, 3}}
#: DataFlash event ids (ArduCopter's LogEvent, the same in 3.x and 4.x).
EV_ARMED, EV_DISARMED, EV_LAND_COMPLETE, EV_NOT_LANDED = 10, 11, 18, 28


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(bridge(*args), capture_output=True, text=True, timeout=120,
                          check=False)


def command(which: str, log: Path, out: Path) -> tuple[str, ...]:
    return {"info": ("log", "info", str(log)),
            "import": ("log", "import", str(log), "-o", str(out)),
            "check": ("check-log", str(log), "--design", str(DESIGN), "--json")}[which]


def assert_result_or_one_line(which: str, res: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in res.stderr, res.stderr
    assert res.returncode in EXITS[which], (res.returncode, res.stderr)
    if res.returncode not in (0, 1, 3):  # an error: one line naming what is wrong
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert res.stdout == ""


def import_record(mcap: Path) -> dict[str, str]:
    with open(mcap, "rb") as fh:
        meta = {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
    return meta["mavquad.import"]


def test_the_corpus_is_small_and_documented() -> None:
    sources = (CORPUS / "SOURCES.md").read_text()
    assert len(LOGS) >= 6
    for log in LOGS:
        assert log.name in sources, log.name
    assert sum(p.stat().st_size for p in LOGS) < 6_000_000
    assert {p.suffix for p in LOGS} == {".bin", ".ulg", ".tlog"}
    assert COPTER_3X


@pytest.mark.parametrize("which", ["info", "import", "check"])
@pytest.mark.parametrize("log", LOGS, ids=[p.name for p in LOGS])
def test_every_corpus_log_gets_a_result_or_one_line(log: Path, which: str,
                                                    tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    res = run(*command(which, log, out))
    assert_result_or_one_line(which, res)
    if which == "import":
        assert out.exists() == (res.returncode == 0)
        assert not (tmp_path / "out.mcap.partial").exists()
    if which == "check" and res.returncode in (0, 1, 3):
        assert json.loads(res.stdout)["verdict"] in ("PASS", "FAIL", "INCONCLUSIVE")


# -- ArduCopter 3.x against DFReader -----------------------------------------------------------
def _intervals(events: list[tuple[float, bool]], end: float) -> list[tuple[float, float]]:
    out, start = [], None
    for t, on in sorted(events):
        if on and start is None:
            start = t
        elif not on and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, end))
    return out


def dfreader_view(path: Path) -> dict[str, object]:
    """What DFReader itself shows: EV arming and landing events at its own timestamps, the
    ATT and RATE message times, the log's first and last time."""
    from pymavlink import DFReader

    r = DFReader.DFReader_binary(str(path), zero_time_base=True)
    armed, air, times = [], [], {"ATT": [], "RATE": []}
    first, last = None, 0.0
    while (m := r.recv_msg()) is not None:
        t = m._timestamp
        if t > 0:
            first = t if first is None else first
            last = max(last, t)
        kind = m.get_type()
        if kind == "EV" and m.Id in (EV_ARMED, EV_DISARMED):
            armed.append((t, m.Id == EV_ARMED))
        elif kind == "EV" and m.Id in (EV_NOT_LANDED, EV_LAND_COMPLETE):
            air.append((t, m.Id == EV_NOT_LANDED))
        elif kind in times:
            times[kind].append(t)
    r.close()
    armed_s = _intervals(armed, last)
    air_s = _intervals(air, last) if air else list(armed_s)
    flown = [(max(a0, b0), min(a1, b1)) for a0, a1 in armed_s for b0, b1 in air_s
             if min(a1, b1) > max(a0, b0)]
    return {"armed": armed_s, "airborne": air_s, "flown": flown, "first": first, "last": last,
            "att": np.asarray(times["ATT"]), "rate": np.asarray(times["RATE"])}


def flat(intervals: object) -> list[float]:
    """Intervals as one flat list (pytest.approx compares flat sequences)."""
    return [float(x) for pair in intervals for x in pair]  # type: ignore[attr-defined]


def _hz(t: np.ndarray) -> float:
    return (t.size - 1) / (t[-1] - t[0])


def check_against_dfreader(log: Path, tmp_path: Path) -> dict[str, object]:
    ref = dfreader_view(log)
    assert ref["armed"], "the reference log was armed"
    out = tmp_path / "imported.mcap"
    res = run("log", "import", str(log), "-o", str(out))
    assert res.returncode == 0, res.stderr
    rec = import_record(out)
    assert rec["vehicle"] == "multirotor"
    assert flat(json.loads(rec["armed_s"])) == pytest.approx(flat(ref["armed"]), abs=1e-6)
    assert flat(json.loads(rec["airborne_s"])) == pytest.approx(flat(ref["airborne"]),
                                                               abs=1e-6)
    rates = json.loads(rec["rates_hz"])
    assert rates["ATT"] == pytest.approx(_hz(ref["att"]), rel=1e-9)
    assert rates["RATE"] == pytest.approx(_hz(ref["rate"]), rel=1e-9)

    info = run("log", "info", str(log))
    assert info.returncode == 0, info.stderr
    t0 = ref["first"]
    spans = ", ".join(f"{a - t0:.1f}-{b - t0:.1f} s" for a, b in ref["armed"])
    assert f"armed: {spans};" in info.stdout
    assert f"ATT {_hz(ref['att']):.1f} Hz, RATE {_hz(ref['rate']):.1f} Hz" in info.stdout

    chk = run("check-log", str(log), "--design", str(DESIGN), "--json")
    assert chk.returncode == 3, chk.stderr  # logged at 10 Hz: too slowly for the design
    doc = json.loads(chk.stdout)
    assert flat(doc["flown_s"]) == pytest.approx(flat(ref["flown"]), abs=1e-6)
    att, rate = ref["att"], ref["rate"]
    in_flight = np.zeros(att.size, dtype=bool)
    for a, b in ref["flown"]:
        in_flight |= (att >= a) & (att <= b)
    in_flight &= (att >= rate[0]) & (att <= rate[-1])  # the state is ATT where RATE is
    assert doc["state_rate_hz"] == pytest.approx(1 / np.median(np.diff(att[in_flight])),
                                                 rel=1e-6)
    assert any("logged too slowly" in r for r in doc["reasons"])
    assert not any("vehicle type is not in the log" in r for r in doc["reasons"])
    return ref


@pytest.mark.parametrize("log", COPTER_3X, ids=[p.name for p in COPTER_3X])
def test_arducopter_3x_agrees_with_dfreader(log: Path, tmp_path: Path) -> None:
    ref = check_against_dfreader(log, tmp_path)
    armed = sum(b - a for a, b in ref["armed"])
    assert armed > 60  # the figures of docs/logs.md, "Old logs and the corpus"
    assert sum(b - a for a, b in ref["flown"]) > 60


def test_arducopter_3x_cut_short_agrees_with_dfreader(tmp_path: Path) -> None:
    cut = tmp_path / "cut.bin"
    blob = COPTER_3X[0].read_bytes()
    cut.write_bytes(blob[: int(len(blob) * 0.6) + 5])  # mid-record, mid-flight
    ref = check_against_dfreader(cut, tmp_path)
    assert ref["armed"][-1][1] == ref["last"]  # still armed where the log stops


def test_mavproxy_tlog_armed_agrees_with_pymavlink(tmp_path: Path) -> None:
    """MAVProxy logs what it sends too (its own HEARTBEATs, the commands of a client on its
    --out): only the autopilot's HEARTBEATs say the vehicle is armed."""
    from pymavlink import mavutil

    tlog = CORPUS / "arducopter-4.7-sitl-mavproxy.tlog"
    conn = mavutil.mavlink_connection(str(tlog))
    flags, last, senders = [], 0.0, set()
    while (m := conn.recv_msg()) is not None:
        last = max(last, m._timestamp)
        if m.get_type() == "HEARTBEAT":
            senders.add((m.get_srcSystem(), m.get_srcComponent()))
            if (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
                flags.append((m._timestamp, bool(m.base_mode & 128)))
    conn.close()
    assert (255, 230) in senders  # MAVProxy's own
    ref = _intervals(flags, last)
    out = tmp_path / "t.mcap"
    assert run("log", "import", str(tlog), "-o", str(out)).returncode == 0
    rec = import_record(out)
    off = json.loads(rec["clock_offset_s"])  # the ground station's clock minus the vehicle's
    got = [(a + off, b + off) for a, b in json.loads(rec["armed_s"])]
    assert flat(got) == pytest.approx(flat(ref), abs=0.05)
    assert rec["vehicle"] == "multirotor"


# -- hand-made hostile files ----------------------------------------------------------------
def _noise(n: int, seed: int) -> bytes:
    return random.Random(seed).randbytes(n)


def _hostile() -> dict[str, bytes]:
    by = {p.suffix: p for p in LOGS}
    ulog = next(p for p in LOGS if p.suffix == ".ulg").read_bytes()
    df = COPTER_3X[0].read_bytes()
    tlog = by[".tlog"].read_bytes()
    return {
        "empty.bin": b"",
        "ulog-header-only.ulg": ulog[:16],
        "ulog-definitions-then-garbage.ulg": ulog[:3000] + _noise(20_000, 1),
        "ulog-truncated.ulg": ulog[: len(ulog) // 3 + 7],
        "dataflash-magic-only.bin": df[:3],
        "dataflash-formats-then-garbage.bin": df[:89 * 40] + _noise(20_000, 2),
        "dataflash-garbage-in-the-middle.bin": df[:100_000] + _noise(30_000, 3) + df[200_000:],
        "tlog-truncated.tlog": tlog[:50_003],
        "tlog-garbage-after-valid-records.tlog": tlog[:20_000] + _noise(5_000, 4),
        "mcap-magic-then-garbage.mcap": b"\x89MCAP0\r\n" + _noise(4_000, 5),
        "garbage.bin": _noise(10_000, 6),
    }


HOSTILE = sorted(_hostile())


@pytest.mark.parametrize("name", HOSTILE)
def test_hostile_files_get_a_result_or_one_line(name: str, tmp_path: Path) -> None:
    bad = tmp_path / name
    bad.write_bytes(_hostile()[name])
    for which in ("info", "import", "check"):
        out = tmp_path / "out.mcap"
        res = run(*command(which, bad, out))
        assert_result_or_one_line(which, res)
        if res.returncode == 2:
            assert str(bad) in res.stderr
            assert not out.exists()
        assert not (tmp_path / "out.mcap.partial").exists()
        out.unlink(missing_ok=True)
