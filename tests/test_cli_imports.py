"""What a command imports before it can tell the user anything: a bad file, or a command that
needs no fit, answers without the fit's scipy (0.8 s of imports here), the audit's sympy
(0.3 s) or the plots' python-control (1.4 s). Real processes, with ``-X importtime``
listing every module they imported."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

#: the heavy modules, and what needs them: the pole fit, the audit, the figures
HEAVY = ("scipy.signal", "scipy.optimize", "sympy", "control", "matplotlib")


def _imported(args: list[str], cwd: Path) -> tuple[subprocess.CompletedProcess[str], set[str]]:
    run = subprocess.run([sys.executable, "-X", "importtime", *args], cwd=cwd,
                         capture_output=True, text=True, timeout=120, check=False)
    names = {line.rsplit("|", 1)[1].strip() for line in run.stderr.splitlines()
             if line.startswith("import time:") and line.count("|") == 2}
    return run, names


@pytest.mark.parametrize(("argv", "exit_code", "says"), [
    (["-m", "sitl_bridge.cli", "log", "info", "bad.bin"], 2, "not an MCAP file"),
    (["-m", "sitl_bridge.cli", "check-log", "bad.bin"], 2, "not an MCAP file"),
    (["-m", "sitl_bridge.cli", "log", "import", "bad.bin", "-o", "o.mcap"], 2, "not an MCAP"),
    (["-m", "mavquad.cli", "plots", "--design", "bad.json", "--out", "o"], 2, "not valid JSON"),
    (["-m", "sitl_bridge.cli", "params", "export", "bad.json", "-o", "o.params"], 2,
     "not valid JSON"),
])
def test_a_bad_file_is_told_before_the_heavy_imports(tmp_path: Path, argv: list[str],
                                                     exit_code: int, says: str) -> None:
    (tmp_path / "bad.bin").write_bytes(b"\x00garbage, not a log" * 10)
    (tmp_path / "bad.json").write_text("{not json")
    run, names = _imported(argv, tmp_path)
    assert run.returncode == exit_code, run.stderr[-500:]
    assert says in run.stderr
    assert len(names) > 50  # the listing worked (numpy alone is more)
    assert sorted(names & set(HEAVY)) == []


def test_exporting_a_design_needs_neither_sympy_nor_the_fit(design_json: Path,
                                                            tmp_path: Path) -> None:
    run, names = _imported(["-m", "sitl_bridge.cli", "params", "export", str(design_json),
                            "-o", "d.params"], tmp_path)
    assert run.returncode == 0, run.stderr[-500:]
    assert (tmp_path / "d.params").stat().st_size > 0
    assert sorted(names & set(HEAVY)) == []
