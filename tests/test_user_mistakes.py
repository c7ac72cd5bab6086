"""A catalogue of user mistakes: each ends in one line naming the culprit and a non-zero exit,
with nothing written half-way (commands run as a user runs them)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from sitl_procs import free_udp_port, running_sim

TOML_NEG = ("[airframe]\nixx_kg_m2 = -1\niyy_kg_m2 = 1e-4\nizz_kg_m2 = 1e-4\nmass_kg = 0.5\n"
            "arm_m = 0.2\nomega_r_rad_s = 0\njr_kg_m2 = 0\n")


def _run(tool: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    module = "sitl_bridge.cli" if tool == "sitl-bridge" else "mavquad.cli"
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True,
                          text=True, timeout=60, check=False)


@pytest.fixture
def files(tmp_path: Path) -> Path:
    (tmp_path / "corrupt.json").write_text("{bad")
    (tmp_path / "future.json").write_text('{"schema": "mavquad.design/99"}')
    (tmp_path / "neg.toml").write_text(TOML_NEG)
    (tmp_path / "bad.params").write_text("1\t1\tMC_ROLL_P\tabc\t9\n")
    (tmp_path / "x.mcap").write_text("not an mcap")
    (tmp_path / "empty.key").write_text("\n")
    return tmp_path


@pytest.mark.parametrize(("tool", "args", "culprit", "code"), [
    ("sitl-bridge", ("fly", "--design", "corrupt.json"), "corrupt.json: not valid JSON", 2),
    ("sitl-bridge", ("params", "export", "future.json", "-o", "o.params"),
     "unknown design schema 'mavquad.design/99'", 2),
    ("sitl-bridge", ("sim", "--airframe", "neg.toml"), "ixx_kg_m2 must be positive", 2),
    ("mavquad", ("design", "--airframe", "neg.toml", "-o", "d.json"),
     "ixx_kg_m2 must be positive", 2),
    ("sitl-bridge", ("params", "upload", "bad.params", "--force"),
     "bad.params:1: value of MC_ROLL_P is not a number", 2),
    ("sitl-bridge", ("check-log", "x.mcap"), "x.mcap: not an MCAP file", 2),
    ("sitl-bridge", ("fly", "--design", "future.json"), "unknown design schema", 2),
    ("mavquad", ("plots", "--design", "corrupt.json"), "not valid JSON", 2),
    ("sitl-bridge", ("sim", "--signing-key", "empty.key"),
     "--signing-key empty.key: empty; put a 32-byte key or a passphrase in it", 2),
    ("sitl-bridge", ("sim", "--signing-key", "none.key"), "--signing-key none.key: cannot read", 2),
    ("sitl-bridge", ("relay", "--blackout", "5"), "--blackout '5': give START:DURATION", 2),
    ("sitl-bridge", ("relay", "--blackout", "5:-1"), "duration > 0", 2),
    ("sitl-bridge", ("fuzz", "--kinds", "random,nonsense"), "--kinds: unknown nonsense", 2),
    ("sitl-bridge", ("campaign", "--design", "corrupt.json", "--out", "c"), "not valid JSON", 2),
    ("sitl-bridge", ("campaign", "--design", "future.json", "--out", "c"),
     "unknown design schema", 2),
    ("sitl-bridge", ("params", "download", "--connect", "udpout:no.such.host.invalid:14560",
                     "-o", "x.params"), "host 'no.such.host.invalid' does not resolve", 2),
])
def test_mistake_is_one_clear_line(files: Path, tool: str, args: tuple[str, ...], culprit: str,
                                   code: int) -> None:
    before = set(files.iterdir())
    out = _run(tool, *args, cwd=files)
    assert out.returncode == code
    assert culprit in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert set(files.iterdir()) == before  # nothing written half-way


def test_vehicle_that_never_answers(tmp_path: Path, design_json: Path) -> None:
    port = free_udp_port()
    out = _run("sitl-bridge", "fly", "--design", str(design_json), "--connect",
               f"udpout:127.0.0.1:{port}", "--heartbeat-timeout", "1", cwd=tmp_path)
    assert out.returncode == 3
    assert "no heartbeat from a vehicle" in out.stderr
    assert "Traceback" not in out.stderr


def test_port_in_use(tmp_path: Path) -> None:
    port = free_udp_port()
    with running_sim(port):
        out = _run("sitl-bridge", "sim", "--listen", f"udpin:127.0.0.1:{port}", cwd=tmp_path)
    assert out.returncode == 2
    assert "address already in use" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize(("args", "culprit"), [
    (("--vary", "mass=10%"), "--vary 'mass=10%': use NAME=P% or NAME=LO:HI"),
    (("--vary", "loss=0:2"), "loss must be within [0, 1)"),
    (("--flights", "0"), "--flights 0: must be positive"),
    (("--workers", "0"), "--workers 0 must be at least 1"),
    (("--duration", "-1"), "--duration and --timeout must be positive"),
    (("--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1"),
     "--scheduler tcp://127.0.0.1:1: cannot connect"),
])
def test_campaign_mistakes(tmp_path: Path, design_json: Path, args: tuple[str, ...],
                           culprit: str) -> None:
    out = _run("sitl-bridge", "campaign", "--design", str(design_json), "--out", "c", *args,
               cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert culprit in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists() or "scheduler" in culprit  # nothing flown
