"""Against the real PX4 v1.17.0 and ArduPilot 4.7.0-dev SITL binaries (#13).

Found through ``MAVQUAD_SITL_DIR`` (default ``<repo>/../shared/sitl``); skipped with the
reason when absent. Each test starts its stack in a fresh temporary cwd and stops it, also on
failure. CPU hungry: few, marked ``slow`` and ``realstack``, run one at a time.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from sitl_bridge.paramfile import read_params
from sitl_bridge.stacks.launch import SitlMissing, sitl_dir

pytestmark = [pytest.mark.slow]


def _sitl() -> Path:
    try:
        return sitl_dir()
    except SitlMissing as exc:
        pytest.skip(f"real SITL binaries absent: {exc}")


def bridge(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_bridge.cli", *args],
                          capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture
def px4() -> Iterator[object]:
    from sitl_bridge.stacks.launch import SitlMissing as Missing
    from sitl_bridge.stacks.px4 import Px4Sitl

    try:
        stack = Px4Sitl(_sitl())
    except Missing as exc:
        pytest.skip(f"no PX4 SITL: {exc}")
    try:
        stack.start()
        yield stack
    finally:
        stack.stop()
        shutil.rmtree(stack.cwd, ignore_errors=True)


@pytest.fixture
def ardupilot(loaded_design: object) -> Iterator[object]:
    from sitl_bridge.stacks.ardupilot import ArduPilotSitl
    from sitl_bridge.stacks.launch import SitlMissing as Missing

    try:
        stack = ArduPilotSitl(_sitl(), loaded_design.airframe)  # type: ignore[attr-defined]
    except Missing as exc:
        pytest.skip(f"no ArduPilot SITL: {exc}")
    try:
        stack.start()
        yield stack
    finally:
        stack.stop()
        shutil.rmtree(stack.cwd, ignore_errors=True)


def _upload_verify_rollback(url: str, flavor: str, design_json: Path, tmp_path: Path,
                            probe: str, probe_default: float, out_of_range: float) -> None:
    params = tmp_path / ("design.params" if flavor == "px4" else "design.parm")
    ex = bridge("params", "export", str(design_json), "--flavor", flavor, "-o", str(params))
    assert ex.returncode == 0, ex.stderr
    want = read_params(params).values
    # the guard: the real stack would accept this, the upload refuses before sending
    bad = read_params(params)
    bad.values[probe] = out_of_range
    from sitl_bridge.paramfile import write_params

    bad_path = tmp_path / f"bad{params.suffix}"
    write_params(bad_path, bad)
    ref = bridge("params", "upload", str(bad_path), "--connect", url, "--design",
                 str(design_json), "--force")
    assert ref.returncode == 5, ref.stdout + ref.stderr
    assert f"{probe} = {out_of_range:g} is outside {flavor}'s documented range" in ref.stdout
    up = bridge("params", "upload", str(params), "--connect", url, "--design",
                str(design_json), "--allow-out-of-range")
    assert up.returncode == 0, up.stdout + up.stderr
    assert f"{len(want)} parameters set and verified" in up.stdout
    if flavor == "px4":
        assert "saved by the vehicle" in up.stdout
    down = tmp_path / f"all{params.suffix}"
    dl = bridge("params", "download", "--connect", url, "-o", str(down))
    assert dl.returncode == 0, dl.stderr
    got = read_params(down).values
    for n, v in want.items():
        assert got[n] == pytest.approx(v, rel=1e-7, abs=0), n  # float32, read back
    rollback = params.with_name(f"design.rollback{params.suffix}")
    assert read_params(rollback).values[probe] == pytest.approx(probe_default, rel=1e-6)
    rb = bridge("params", "upload", str(rollback), "--connect", url, "--force")
    assert rb.returncode == 0, rb.stdout + rb.stderr
    dl2 = bridge("params", "download", "--connect", url, "-o", str(down))
    assert dl2.returncode == 0, dl2.stderr
    assert read_params(down).values[probe] == pytest.approx(probe_default, rel=1e-6)


@pytest.mark.realstack_quick
def test_px4_upload_verify_rollback(px4: object, design_json: Path, tmp_path: Path) -> None:
    _upload_verify_rollback(px4.url, "px4", design_json, tmp_path,  # type: ignore[attr-defined]
                            "MC_ROLLRATE_P", 0.15, 0.9)


@pytest.mark.realstack_quick
def test_ardupilot_upload_verify_rollback(ardupilot: object, design_json: Path,
                                          tmp_path: Path) -> None:
    _upload_verify_rollback(ardupilot.url, "ardupilot", design_json,  # type: ignore[attr-defined]
                            tmp_path, "ATC_RAT_RLL_P", 0.135, 0.9)


def _flight(stack: str, design_json: Path, out: Path, *extra: str) -> dict[str, object]:
    _sitl()
    run = bridge("autopilot", "--stack", stack, "--design", str(design_json), "--out",
                 str(out), *extra)
    summary = json.loads((out / "summary.json").read_text())
    summary["returncode"] = run.returncode
    summary["stdout"] = run.stdout + run.stderr
    return summary


@pytest.mark.realstack
def test_px4_flies_the_design_and_the_check_decides(design_json: Path, tmp_path: Path) -> None:
    s = _flight("px4", design_json, tmp_path / "px4")
    assert s["verdict"] == "PASS", s["stdout"]
    assert s["returncode"] == 0
    assert any(a["verdict"] == "PASS" for a in s["axes"])  # type: ignore[attr-defined]
    assert Path(s["mcap"]).stat().st_size > 10_000  # type: ignore[arg-type]
    assert [Path(p).suffix for p in s["autopilot_logs"]] == [".ulg"]  # type: ignore[attr-defined]
    assert s["parameters_flown"]["SIH_KDW"] == 0.0  # type: ignore[index]


@pytest.mark.realstack
def test_px4_mistuned_rate_p_fails(design_json: Path, tmp_path: Path) -> None:
    s = _flight("px4", design_json, tmp_path / "px4-mistuned", "--rate-p-scale", "0.5")
    assert s["verdict"] == "FAIL", s["stdout"]
    assert s["returncode"] == 1


@pytest.mark.realstack
def test_ardupilot_flies_the_design_and_its_integral_is_what_moves_yaw(
        design_json: Path, tmp_path: Path) -> None:
    s = _flight("ardupilot", design_json, tmp_path / "ardupilot")
    assert s["verdict"] == "PASS", s["stdout"]  # with the rate integral in the model
    assert s["returncode"] == 0
    yaw = next(a for a in s["axes"] if a["axis"] == "yaw")  # type: ignore[attr-defined]
    assert yaw["verdict"] == "PASS"
    assert yaw["stack_model"]["i_over_p_1_s"] > 0.5  # ATC_RAT_YAW_I 0.01 over P 0.016
    # the integral ArduPilot's documented range forces (>= 0.01) moves the yaw pair off the
    # design's by more than the radius: the promise is missed, and the check says so
    assert yaw["promise"] == "missed"
    assert [Path(p).suffix for p in s["autopilot_logs"]] == [".BIN"]  # type: ignore[attr-defined]
