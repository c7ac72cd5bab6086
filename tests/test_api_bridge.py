"""The public API of both packages: every name of ``__all__`` exists, is documented and works
against real processes (our simulated vehicle over loopback UDP, real log files); the
package ships whole."""

from __future__ import annotations

import inspect
import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import mavquad
import sitl_bridge
from sitl_bridge.errors import InputError, LinkError

REPO = Path(__file__).resolve().parents[1]
LOGS = REPO / "logs"


#: public classes whose fields are not yet documented in an Attributes section (defined in a
#: module another change owns: sitl_bridge.logs.convert)
_FIELDS_LATER = {"ImportReport"}


def _takes_arguments(obj: object) -> bool:
    try:
        sig = inspect.signature(obj)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False
    return any(p.name not in ("self", "cls") for p in sig.parameters.values())


def _returns_something(obj: object) -> bool:
    if inspect.isclass(obj):
        return False
    ann = inspect.signature(obj).return_annotation  # type: ignore[arg-type]
    return ann not in (None, "None", inspect.Signature.empty)


@pytest.mark.parametrize("pkg", [mavquad, sitl_bridge], ids=["mavquad", "sitl_bridge"])
def test_every_public_name_exists_and_is_documented(pkg: object) -> None:
    names = [n for n in pkg.__all__ if n != "__version__"]  # type: ignore[attr-defined]
    assert len(names) == len(set(names)), "a name listed twice"
    undocumented, no_params, no_returns = [], [], []
    for name in names:
        obj = getattr(pkg, name)
        doc = inspect.getdoc(obj) or ""
        if not doc:
            undocumented.append(name)
            continue
        if inspect.isclass(obj) and issubclass(obj, BaseException):
            continue  # an exception says what it means; its argument is the message
        routine = inspect.isfunction(obj)
        if routine and _takes_arguments(obj) and "Parameters\n---" not in doc:
            no_params.append(name)
        if routine and _returns_something(obj) and not re.search(r"Returns\n---|Yields", doc):
            no_returns.append(name)
        if inspect.isclass(obj) and not re.search(r"(Parameters|Attributes)\n---", doc) \
                and _takes_arguments(obj) and sitl_bridge is pkg and name not in _FIELDS_LATER:
            no_params.append(name)
    assert not undocumented, f"no docstring: {undocumented}"
    assert not no_params, f"arguments but no Parameters/Attributes section: {no_params}"
    assert not no_returns, f"a return value but no Returns section: {no_returns}"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        pkg.nope  # type: ignore[attr-defined]  # noqa: B018


def test_public_names_survive_their_modules_being_imported() -> None:
    # sitl_bridge.params.upload and sitl_bridge.fly are modules: a public name equal to a submodule
    # would be replaced by the module once it is imported
    code = ("import importlib, pkgutil, sitl_bridge, mavquad\n"
            "for pkg in (sitl_bridge, mavquad):\n"
            "    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
            "        if not m.name.endswith('__main__'):\n"
            "            importlib.import_module(m.name)\n"
            "    bad = [n for n in pkg.__all__ if type(getattr(pkg, n)).__name__ == 'module']\n"
            "    print(pkg.__name__, bad)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, check=True, cwd=REPO).stdout
    assert out.split("\n")[:2] == ["sitl_bridge []", "mavquad []"]


def test_import_is_cheap_and_lists_the_api() -> None:
    code = ("import sys, sitl_bridge, mavquad\n"
            "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('numpy', 'pymavlink', 'mcap', 'scipy', 'dask', 'matplotlib'))\n"
            "print(heavy)\nprint(sitl_bridge.__all__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.splitlines()
    assert out[0] == "[]"
    for name in ("'connect'", "'upload_params'", "'SimVehicle'", "'check_log'",
                 "'run_campaign'", "'fly_design'"):
        assert name in out[1]


def test_bad_design_is_an_input_error(tmp_path: Path) -> None:
    bad = tmp_path / "design.json"
    bad.write_text("{oops")
    with pytest.raises(InputError, match=r"design.json: not valid JSON \(line 1"):
        sitl_bridge.load_design(bad)
    with pytest.raises(InputError, match="cannot read design"):
        sitl_bridge.export_params(tmp_path / "missing.json")
    with pytest.raises(InputError, match="flavor 'inav'"):
        sitl_bridge.export_params(tmp_path / "missing.json", "inav")  # type: ignore[arg-type]


def test_upload_of_values_needs_a_rollback_path(design_json: Path) -> None:
    ex = sitl_bridge.export_params(design_json)
    # refused before any socket is opened: the URL is never used
    with pytest.raises(InputError, match="give rollback_path"):
        sitl_bridge.upload_params("udpout:127.0.0.1:9", ex, design=design_json)


def test_connect_refuses_a_bad_url_and_a_short_key() -> None:
    with pytest.raises(LinkError, match="nope:1"):
        sitl_bridge.connect("nope:1")
    with pytest.raises(InputError, match="5 bytes, a MAVLink 2 key is 32"):
        sitl_bridge.connect("udpout:127.0.0.1:9", signing_key=b"short")


def test_sim_vehicle_that_cannot_start_says_why() -> None:
    sim = sitl_bridge.SimVehicle(params={"NO_SUCH_PARAM": 1.0})
    with pytest.raises(LinkError, match="exited \\(2\\).*unknown parameter 'NO_SUCH_PARAM'"):
        sim.start()
    assert sim.returncode == 2
    with pytest.raises(InputError, match="not started"):
        sim.url  # noqa: B018


def test_upload_download_rollback_on_a_simulated_vehicle(design_json: Path,
                                                         tmp_path: Path) -> None:
    ex = sitl_bridge.export_params(design_json, "px4")
    saved = sitl_bridge.save_params(ex, tmp_path / "gains.params")
    assert sitl_bridge.load_params(saved).values == pytest.approx(ex.values)
    lines: list[str] = []
    with sitl_bridge.SimVehicle() as sim, sitl_bridge.connect(sim.url) as conn:
        before = sitl_bridge.download_params(conn).values
        assert conn.identify().flavor == "px4"
        report = sitl_bridge.upload_params(conn, saved, design=design_json,
                                           progress=lines.append)
        assert report.ok, report.message
        assert report.rollback_path == tmp_path / "gains.rollback.params"
        assert {o.name for o in report.outcomes} == set(ex.values)
        assert all(o.state == "set" for o in report.outcomes)
        assert any("MC_ROLLRATE_P set to" in line for line in lines)
        after = sitl_bridge.download_params(conn).values
        for name, value in ex.values.items():
            assert after[name] == pytest.approx(value, rel=1e-6)
        changed = [n for n in ex.values if before[n] != pytest.approx(ex.values[n], rel=1e-6)]
        assert changed, "the design's gains equal the defaults: the test proves nothing"
        back = sitl_bridge.rollback_params(conn, report)
        assert back.ok, back.message
        restored = sitl_bridge.download_params(conn).values
        for name in ex.values:
            assert restored[name] == pytest.approx(before[name], rel=1e-6)
    assert sim.returncode == 0  # stopped cleanly by SIGTERM


def test_fly_record_check_on_a_simulated_vehicle(design_json: Path, tmp_path: Path) -> None:
    recorded: list[tuple[Path, int]] = []
    with sitl_bridge.SimVehicle(lockstep=True) as sim:
        flight = sitl_bridge.fly_design(design_json, sim.url, duration_s=10.0,
                                        record=tmp_path / "flight.mcap",
                                        on_recorded=lambda p, n: recorded.append((p, n)))
    assert flight.result.stopped_by == "duration"
    assert flight.result.setpoints_sent >= 2500  # 10 s at 250 Hz (resets, so no final check)
    assert recorded == [(tmp_path / "flight.mcap", flight.recorded_messages)]
    assert flight.recorded_messages > 1000
    check = sitl_bridge.check_log(flight.record)  # type: ignore[arg-type]
    assert check.verdict == "PASS", check.reasons
    assert check.passed
    retained = [p for p in check.poles if p.designed is not None]
    assert len(retained) == 3
    for p in retained:
        assert p.status == "inside"
        assert p.bound_rad_s[0] <= p.error_rad_s <= p.bound_rad_s[1]  # type: ignore[operator]
    doc = check.to_json()
    assert doc["verdict"] == "PASS"
    json.dumps(doc)  # JSON types only
    png = check.plot(tmp_path / "poles.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_check_log_is_what_the_cli_prints() -> None:
    check = sitl_bridge.check_log(LOGS / "flight_mistuned.mcap")
    assert check.verdict == "FAIL"
    assert any(p.status == "outside" for p in check.poles)
    assert check.reasons
    cli = subprocess.run([sys.executable, "-m", "sitl_bridge.cli", "check-log", "--json",
                          str(LOGS / "flight_mistuned.mcap")], capture_output=True, text=True,
                         timeout=300, check=False)
    assert cli.returncode == 1
    assert json.loads(cli.stdout) == json.loads(json.dumps(check.to_json()))


def test_import_log_then_check_it(tmp_path: Path) -> None:
    lines: list[str] = []
    rep = sitl_bridge.import_log(REPO / "tests" / "data" / "px4_sitl_trimmed.ulg",
                                 tmp_path / "px4.mcap", progress=lines.append)
    assert rep.fmt == "ulog"
    assert rep.messages > 0
    assert rep.state_samples > 0
    assert lines[-1] == f"{rep.messages} messages written to {tmp_path / 'px4.mcap'}"
    check = sitl_bridge.check_log(tmp_path / "px4.mcap")
    assert check.verdict in ("PASS", "FAIL", "INCONCLUSIVE")
    assert check.to_json()["verdict"] == check.verdict
    with pytest.raises(sitl_bridge.LogError):
        sitl_bridge.import_log(REPO / "README.md", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_wheel_ships_every_subpackage_and_py_typed(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    for pkg in ("mavquad", "sitl_bridge"):
        shutil.copytree(REPO / pkg, src / pkg,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--no-index", "-q", "-w", str(tmp_path / "dist"), str(src)],
                   capture_output=True, text=True, timeout=300, check=True)
    (wheel,) = (tmp_path / "dist").glob("mavquad-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    want = {str(p.relative_to(REPO)) for pkg in ("mavquad", "sitl_bridge")
            for p in (REPO / pkg).rglob("__init__.py")}
    assert {"sitl_bridge/sim/__init__.py", "sitl_bridge/stacks/__init__.py",
            "sitl_bridge/logs/__init__.py"} <= want
    assert want <= names, f"missing from the wheel: {sorted(want - names)}"
    assert {"mavquad/py.typed", "sitl_bridge/py.typed"} <= names
    modules = {str(p.relative_to(REPO)) for pkg in ("mavquad", "sitl_bridge")
               for p in (REPO / pkg).rglob("*.py")}
    assert modules <= names, f"missing from the wheel: {sorted(modules - names)}"


def test_campaign_table_and_resume(design_json: Path, tmp_path: Path) -> None:
    design = sitl_bridge.load_design(design_json)  # a LoadedDesign, not a path
    out = tmp_path / "camp"
    lines: list[str] = []
    table = sitl_bridge.run_campaign(design, out, flights=2, duration_s=3.0, seed=3,
                                     scheduler="none", progress=lines.append)
    assert [r["index"] for r in table.rows] == [0, 1]
    assert [r["status"] for r in table.rows] == ["ok", "ok"]
    assert {r["verdict"] for r in table.rows} <= {"PASS", "FAIL", "INCONCLUSIVE"}
    assert table.summary["flights"] == 2
    assert table.summary["checked"] == 2
    assert "status" in table.columns
    assert table.report.read_text().startswith("# Campaign report")
    assert len(table.results_csv.read_text().splitlines()) == 3  # header and two flights
    assert lines
    again = sitl_bridge.run_campaign(design_json, out, flights=2, duration_s=3.0, seed=3,
                                     scheduler="none")
    assert again.rows == table.rows  # resumed: nothing flown again
    with pytest.raises(sitl_bridge.CampaignError, match="holds another campaign"):
        sitl_bridge.run_campaign(design_json, out, flights=3, duration_s=3.0, seed=3)
    with pytest.raises(InputError, match="workers=0: must be at least 1"):
        sitl_bridge.run_campaign(design_json, out, workers=0)
