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

from sitl_bridge.params.files import read_params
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
    from sitl_bridge.params.files import write_params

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
def test_px4_keeps_an_upload_across_a_restart_once_it_wrote_it(px4: object) -> None:
    """#27: PX4 acknowledges a save before it writes (its autosave runs 0.3-2 s after a
    change, and a save still pending when it stops is lost), so `autopilot` waits for
    parameters.bson before restarting, then reads every value back: both hold here."""
    import time

    from sitl_bridge.link.client import identify
    from sitl_bridge.link.transport import open_link
    from sitl_bridge.params.upload import read_param, set_param
    from sitl_bridge.stacks.autopilot import read_back

    link = open_link(px4.url)  # type: ignore[attr-defined]
    try:
        info = identify(link, 30.0)
        _, ptype = read_param(link, info, "MC_ROLL_P")
        set_param(link, info, "MC_ROLL_P", 6.25, ptype)
        changed = time.time()
    finally:
        link.close()
    assert px4.wait_saved(changed)  # type: ignore[attr-defined]
    assert (px4.cwd / "parameters.bson").stat().st_mtime >= changed  # type: ignore[attr-defined]
    px4.restart()  # type: ignore[attr-defined]
    link = open_link(px4.url)  # type: ignore[attr-defined]
    try:
        info = identify(link, 30.0)
        read_back(link, info, {"MC_ROLL_P": 6.25})
    finally:
        link.close()


@pytest.mark.realstack_quick
def test_px4_upload_verify_rollback(px4: object, design_json: Path, tmp_path: Path) -> None:
    _upload_verify_rollback(px4.url, "px4", design_json, tmp_path,  # type: ignore[attr-defined]
                            "MC_ROLLRATE_P", 0.15, 0.9)


@pytest.mark.realstack_quick
def test_ardupilot_upload_verify_rollback(ardupilot: object, design_json: Path,
                                          tmp_path: Path) -> None:
    _upload_verify_rollback(ardupilot.url, "ardupilot", design_json,  # type: ignore[attr-defined]
                            tmp_path, "ATC_RAT_RLL_P", 0.135, 0.9)


#: The design the real-stack figures were measured with (`mavquad design --stack px4`);
#: ArduPilot flies it too (`--stack ardupilot` refuses Table I: no gains within its ranges).
DESIGN = Path(__file__).resolve().parents[1] / "logs" / "design-px4.json"


def _fly_autopilot(out: Path, *args: str) -> dict[str, object]:
    """``sitl-bridge autopilot ARGS --out OUT``: its summary, with the exit code and output."""
    _sitl()
    run = bridge("autopilot", *args, "--out", str(out), timeout=1500)
    path = out / "summary.json"
    assert path.is_file(), run.stdout + run.stderr
    summary = json.loads(path.read_text())
    summary["returncode"] = run.returncode
    summary["stdout"] = run.stdout + run.stderr
    return summary


class _Flights(dict):  # type: ignore[type-arg]
    """Each (stack, rate-P scale) flown once, on first use: its summary with the exit code."""

    def __init__(self, factory: pytest.TempPathFactory) -> None:
        super().__init__()
        self.factory = factory

    def __missing__(self, key: tuple[str, float]) -> dict[str, object]:
        stack, scale = key
        self[key] = _fly_autopilot(self.factory.mktemp(f"{stack}-{scale:g}"), "--stack", stack,
                                   "--design", str(DESIGN), "--rate-p-scale", str(scale))
        return self[key]


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> _Flights:
    """The module's flights (each stack's design and halved-rate-P flight, flown once)."""
    return _Flights(tmp_path_factory)


def _check_own_log(summary: dict[str, object]) -> tuple[int, dict[str, object]]:
    log = Path(summary["autopilot_logs"][-1])  # type: ignore[index]
    res = bridge("check-log", str(log), "--design", str(DESIGN), "--json", timeout=900)
    return res.returncode, json.loads(res.stdout)


#: A PASS means the design's promise held on what flew (#27). On ArduPilot it does not: its
#: rate integral (ATC_RAT_*_I at the documented minimum, 0.01) moves the design's poles and
#: adds a slow one right of gamma, which the loop model explains and the design ignores.
OWN_VERDICT = {"px4": ("PASS", 0), "ardupilot": ("FAIL", 1)}


@pytest.mark.realstack
@pytest.mark.parametrize("stack", ["px4", "ardupilot"])
def test_design_flight_decides_on_the_promise(flights: _Flights, stack: str) -> None:
    s = flights[(stack, 1.0)]
    want, code = OWN_VERDICT[stack]
    assert s["verdict"] == want, s["stdout"]
    assert s["returncode"] == code
    axes = s["axes"]
    assert [a["axis"] for a in axes] == ["roll", "pitch", "yaw"]
    # the model explains every axis of both stacks: the verdict is the promise's
    assert all(a["model_validity"] == "explained" for a in axes), [a["reasons"] for a in axes]
    assert Path(s["mcap"]).stat().st_size > 10_000  # type: ignore[arg-type]
    suffix = ".ulg" if stack == "px4" else ".BIN"
    assert Path(s["autopilot_logs"][-1]).suffix == suffix  # type: ignore[index]
    if stack == "px4":
        assert s["parameters_flown"]["SIH_KDW"] == 0.0  # type: ignore[index]
        assert all(a["verdict"] == "PASS" for a in axes), [a["reasons"] for a in axes]
        # the design retains -3 on pitch: placed within the radius at 3 sigma
        kept = [d for d in axes[1]["decisions"] if d["kind"] == "retained"]
        assert kept
        assert all(d["status"] == "inside" and d["bound"][1] <= 0.1 for d in kept)
    else:  # ATC_RAT_*_I at its documented minimum 0.01: in the model, and the design's
        yaw = axes[2]  # own yaw pair (no integral) is missed by the real loop
        assert yaw["stack_model"]["i_over_p_1_s"] > 0.5
        assert yaw["promise"] == "missed"
        assert yaw["verdict"] == "FAIL"


@pytest.mark.realstack
@pytest.mark.parametrize("stack", ["px4", "ardupilot"])
def test_halved_rate_p_fails(flights: _Flights, stack: str) -> None:
    s = flights[(stack, 0.5)]
    assert s["verdict"] == "FAIL", s["stdout"]
    assert s["returncode"] == 1
    assert {a["axis"] for a in s["axes"] if a["verdict"] == "FAIL"} >= {"pitch", "yaw"}


@pytest.mark.realstack
@pytest.mark.parametrize(("stack", "scale", "want", "code"),
                         [("px4", 1.0, "PASS", 0), ("px4", 0.5, "FAIL", 1),
                          ("ardupilot", 1.0, "FAIL", 1), ("ardupilot", 0.5, "FAIL", 1)])
def test_check_log_on_the_stacks_own_log(flights: _Flights, stack: str, scale: float,
                                         want: str, code: int) -> None:
    rc, doc = _check_own_log(flights[(stack, scale)])
    assert doc["verdict"] == want, doc["reasons"]
    assert rc == code
    assert doc["identification"].startswith("cascade fit with the logged attitude setpoint")
    assert [a["axis"] for a in doc["axes"]] == ["roll", "pitch", "yaw"]
    if scale != 1.0:  # the log's own parameters say it was tuned away from the design
        assert any("RATE_P" in d or "RAT_" in d for d in doc["param_differences"])


@pytest.mark.realstack_quick
def test_readme_fleet_example_rolls_a_real_px4_back(px4: object, design_json: Path) -> None:
    """docs/api.md's fleet upload with a real PX4 as vehicle a: it takes the out-of-range
    value (real stacks take any), the strict simulated vehicle c refuses it, and the real
    PX4 is rolled back to the values it had (a fresh PX4's defaults, as our sim's)."""
    example = Path(__file__).resolve().parents[1] / "examples" / "upload_fleet.py"
    run = subprocess.run([sys.executable, str(example), str(design_json),
                          px4.url],  # type: ignore[attr-defined]
                         capture_output=True, text=True, timeout=300, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.splitlines()
    assert lines[0].startswith("a: 20 parameters set and verified"), lines
    assert lines[2].startswith("c: upload failed and the old values were restored"), lines
    assert lines[3:5] == ["a: rolled back", "b: rolled back"]
    assert lines[-3:] == [f"{v}: MC_YAW_WEIGHT = 0.4, MC_ROLLRATE_P = 0.15" for v in "abc"]


#: The stock vehicle (#27): PX4's own parameters and logging, only the export uploaded.
STOCK_DESIGN = DESIGN.parent / "design-px4-stock.json"
SIH_DESIGN = DESIGN.parent / "design-px4-sih-quad.json"
STOCK_FLIGHTS = {
    "stack design": (STOCK_DESIGN, []),
    "stack design, rate P halved": (STOCK_DESIGN, ["--rate-p-scale", "0.5"]),
    "lumped design, stock yaw filter": (DESIGN, ["--param", "MC_YAW_TQ_CUTOFF=2"]),
    "SIH's own quad": (SIH_DESIGN, []),
}


@pytest.fixture(scope="module")
def stock_flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, object]]:
    """Each stock flight, flown once on first use."""

    class Flown(dict):  # type: ignore[type-arg]
        def __missing__(self, name: str) -> dict[str, object]:
            design, extra = STOCK_FLIGHTS[name]
            self[name] = _fly_autopilot(tmp_path_factory.mktemp("stock"), "--stack", "px4",
                                        "--stock", "--design", str(design), *extra)
            return self[name]

    return Flown()


@pytest.mark.realstack
@pytest.mark.parametrize("name", ["stack design", "SIH's own quad"])
def test_stock_px4_keeps_the_stack_design_s_promise_within_a_fifth_of_the_radius(
        stock_flights: dict[str, dict[str, object]], name: str) -> None:
    s = stock_flights[name]
    assert (s["verdict"], s["returncode"]) == ("PASS", 0), s["stdout"]
    assert s["configuration"] == "stock"
    if name == "SIH's own quad":  # nothing but the export: SIH flies its own quad
        assert "set 0 parameters" in s["stdout"]
    design = json.loads(STOCK_FLIGHTS[name][0].read_text())
    desired = [complex(*p) for p in design["desired_poles"]]
    for axis in s["axes"]:  # type: ignore[attr-defined]
        assert axis["model_validity"] == "explained", axis["reasons"]
        for d in axis["decisions"]:
            if d["kind"] == "retained":
                z = complex(*d["identified"])
                assert min(abs(z - p) for p in desired) < 0.02, (axis["axis"], z)


@pytest.mark.realstack
@pytest.mark.parametrize("name", ["stack design, rate P halved",
                                  "lumped design, stock yaw filter"])
def test_stock_px4_fails_a_mistuned_vehicle_and_a_design_that_ignores_its_filters(
        stock_flights: dict[str, dict[str, object]], name: str) -> None:
    s = stock_flights[name]
    assert (s["verdict"], s["returncode"]) == ("FAIL", 1), s["stdout"]
    yaw = s["axes"][2]  # type: ignore[index]
    assert yaw["promise"] == "missed"
    assert yaw["model_validity"] == "explained"
