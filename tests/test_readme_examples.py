"""The Python API examples of the docs (``docs/api.md``, and the one the README shows): each
block is its file under ``examples/``, and each file runs as printed (a subprocess, against real
processes: our simulated vehicles over loopback UDP, the repository's logs) and prints what the
page shows."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import sitl_bridge

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
#: the pages that hold example blocks: every example is on the API guide, and a page may
#: repeat one (the README's) as long as its block is the same file
PAGES = [REPO / "docs" / "api.md", REPO / "README.md"]
_BLOCK = re.compile(r"<!-- example: (examples/\S+) -->\n```python\n(.*?)```\n(.*?)\n```\n(.*?)```",
                    re.S)


def _blocks(page: Path) -> dict[str, tuple[str, str]]:
    """example path -> (its code block, the output block after it), on one page."""
    text = page.read_text(encoding="utf-8")
    return {m[1]: (m[2], m[4]) for m in _BLOCK.finditer(text)}


def _api_guide() -> dict[str, tuple[str, str]]:
    """example path -> (its code block, the output block after it), from the API guide."""
    return _blocks(PAGES[0])


def _run(name: str, *args: str, cwd: Path = REPO, timeout: float = 600
         ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd, check=False)


def test_readme_blocks_are_the_example_files() -> None:
    blocks = _api_guide()
    assert set(blocks) == {f"examples/{p.name}" for p in EXAMPLES.glob("*.py")}
    for page in PAGES:
        for path, (code, out) in _blocks(page).items():
            assert code == (REPO / path).read_text(encoding="utf-8"), f"{page.name} block != {path}"
            assert out == blocks[path][1], f"{page.name} shows another output of {path}"
    assert _blocks(PAGES[1]), "the README shows no API example"


def test_upload_fleet_rolls_every_vehicle_back(design_json: Path) -> None:
    gains = sitl_bridge.export_params(design_json).values
    assert gains["MC_ROLLRATE_P"] != pytest.approx(0.15), "the design's gain is the default"
    res = _run("upload_fleet.py", str(design_json))
    assert res.returncode == 0, res.stderr
    assert res.stdout == _api_guide()["examples/upload_fleet.py"][1]
    lines = res.stdout.splitlines()
    assert lines[2].startswith("c: upload failed and the old values were restored")
    assert lines[-3:] == [f"{v}: MC_YAW_WEIGHT = 0.4, MC_ROLLRATE_P = 0.15" for v in "abc"]


def test_check_logs_prints_the_verdict_table() -> None:
    res = _run("check_logs.py", "logs", "logs/design-px4.json")
    assert res.returncode == 0, res.stderr
    assert res.stdout == _api_guide()["examples/check_logs.py"][1]
    rows = {line.split()[0]: line.split()[1] for line in res.stdout.splitlines()[1:]}
    assert rows == {"flight_correct.mcap": "PASS", "flight_mistuned.mcap": "FAIL",
                    "px4-sih-design.ulg": "PASS", "ardupilot-json-design.bin": "FAIL"}
    # every row that decided on a retained pole shows its error; ArduPilot's roll retains
    # none: its FAIL is the rate integral's slow pole, right of gamma (#27)
    for line in res.stdout.splitlines()[1:]:
        assert ("rad/s" in line) != line.startswith("ardupilot"), line


@pytest.mark.slow
def test_sweep_radius_plots_the_box_width(tmp_path: Path) -> None:
    res = _run("sweep_radius.py", "box_width.png", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout == _api_guide()["examples/sweep_radius.py"][1]
    widths = [float(w) for w in re.findall(r"certified \+-([\d.]+) %", res.stdout)]
    assert len(widths) == 2
    assert widths[1] > widths[0]  # a larger radius tolerates a wider box
    assert (tmp_path / "box_width.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
