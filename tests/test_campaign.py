"""Robustness campaigns (#7): SPEC parsing and sampling, theory, and an 8-flight campaign on a
Dask LocalCluster with 2 workers whose report is checked against the per-flight results."""

from __future__ import annotations

import csv
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from sitl_procs import bridge

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign
from sitl_bridge.campaign.plan import predicted_poles
from sitl_bridge.campaign.report import BINS, summarize
from sitl_bridge.campaign.vary import VaryError, airframe_for, parse_spec, sample

SPEC = "ixx=10%,iyy=10%,izz=10%,arm=5%,omega_r=-0.6:0.6,noise=0.5:2,lag=0.015:0.025,loss=0:0.03"


def test_spec_ranges_are_absolute_and_named() -> None:
    af = Airframe.paper()
    dims = {d.name: d for d in parse_spec(SPEC, af)}
    assert list(dims) == ["ixx", "iyy", "izz", "arm", "omega_r", "noise", "lag", "loss"]
    assert dims["ixx"].lo == pytest.approx(0.9 * af.ixx_kg_m2, rel=1e-12)
    assert dims["ixx"].hi == pytest.approx(1.1 * af.ixx_kg_m2, rel=1e-12)
    assert (dims["omega_r"].lo, dims["omega_r"].hi) == (-0.6, 0.6)
    assert dims["noise"].unit == "x default"


@pytest.mark.parametrize(("spec", "message"), [
    ("mass=10%", "NAME one of ixx"),
    ("ixx=0.1:0.2", "give ixx as a percentage"),
    ("loss=0:1.5", "loss must be within [0, 1)"),
    ("noise=2:1", "need finite LO <= HI"),
    ("lag=-1:0", "lag cannot be negative"),
    ("ixx=10%,ixx=5%", "ixx is given twice"),
    ("omega_r=fast", "give a range LO:HI or a percentage"),
    ("izz=120%", "percentage must be in [0, 100)"),
])
def test_bad_specs_say_what_to_write(spec: str, message: str) -> None:
    with pytest.raises(VaryError, match=re.escape(message)):
        parse_spec(spec, Airframe.paper())


@pytest.mark.parametrize("sampler", ["lhs", "sobol"])
def test_sample_is_seeded_and_inside_the_box(sampler: str) -> None:
    dims = parse_spec(SPEC, Airframe.paper())
    a = sample(dims, 20, seed=3, sampler=sampler)
    assert a == sample(dims, 20, seed=3, sampler=sampler)
    assert a != sample(dims, 20, seed=4, sampler=sampler)
    for d in dims:
        v = np.array([p[d.name] for p in a])
        assert np.all((v >= d.lo) & (v <= d.hi))


def test_latin_hypercube_puts_one_flight_in_every_stratum() -> None:
    dims = parse_spec("ixx=10%,omega_r=-0.6:0.6", Airframe.paper())
    pts = sample(dims, 16, seed=0)
    for d in dims:
        strata = sorted(int((p[d.name] - d.lo) / (d.hi - d.lo) * 16) for p in pts)
        assert strata == list(range(16))


def test_airframe_for_replaces_only_what_is_varied() -> None:
    af = Airframe.paper()
    got = airframe_for({"ixx": 7e-5, "noise": 2.0, "loss": 0.1}, af)
    assert got.ixx_kg_m2 == 7e-5
    assert (got.iyy_kg_m2, got.arm_m, got.actuator_tau_s) == (af.iyy_kg_m2, af.arm_m,
                                                              af.actuator_tau_s)


def test_predicted_poles_on_the_nominal_airframe_are_the_design_flown_poles(
        loaded_design: LoadedDesign) -> None:
    from mavquad.plant import FlownPlant

    pred = predicted_poles(loaded_design, loaded_design.airframe)
    assert pred.shape == (6,)
    for d in loaded_design.desired:  # retained exactly, but for Table I's rotor coupling
        assert min(abs(p - d) for p in pred) < 0.01
    # independent: python-control's ZOH discretisation of each axis with the 20 ms lag, with
    # the rotor coupling of Table I (0.12 1/s) left out, moves the retained poles by far less
    # than the radius
    import control

    af, k, out = loaded_design.airframe, loaded_design.k, []
    for i, b in enumerate(af.b()):
        a = np.array([[0, 1, 0], [0, 0, b], [0, 0, -1 / af.actuator_tau_s]])
        bm = np.array([[0], [0], [1 / af.actuator_tau_s]])
        c = np.array([[k[i, 2 * i], k[i, 2 * i + 1], 0.0]])
        sysd = control.c2d(control.ss(a, bm, c, 0), 1 / 250, "zoh")
        out.extend(np.log(np.asarray(control.poles(control.feedback(sysd, 1)), dtype=complex))
                   * 250)
    for d in loaded_design.desired:
        assert min(abs(p - d) for p in out) < 0.01
    assert FlownPlant().rate_hz == 250.0


def _row(i: int, verdict: str, ixx: float, gamma_ok: bool = True, pred_ok: bool = False
         ) -> dict[str, object]:
    return {"index": i, "status": "ok", "verdict": verdict, "vary_ixx": ixx,
            "rightmost_re": -1.0 - i, "max_retained_error": 0.01 * i, "gamma_ok": gamma_ok,
            "radius_ok": verdict == "PASS", "pred_ok": pred_ok, "pred_match": verdict == "PASS"}


def test_summary_numbers_follow_the_rows(loaded_design: LoadedDesign) -> None:
    dims = parse_spec("ixx=10%", loaded_design.airframe)
    lo, hi = dims[0].lo, dims[0].hi
    rows = [_row(0, "PASS", lo), _row(1, "FAIL", hi, gamma_ok=False, pred_ok=True),
            _row(2, "PASS", lo + 0.6 * (hi - lo), pred_ok=True),
            {"index": 3, "status": "timeout", "verdict": "", "vary_ixx": lo}]
    s = summarize(rows, dims, loaded_design)
    assert (s["flights"], s["checked"], s["passed"], s["failed"], s["timeout"]) == (4, 3, 2, 1, 1)
    assert s["pass_rate"] == pytest.approx(2 / 3)
    assert s["gamma_violations"] == 1
    assert s["boundary"]["ixx"] == (hi, hi)
    bins = s["bins"]["ixx"]
    assert len(bins) == BINS
    assert [b["flights"] for b in bins] == [1, 0, 1, 1]
    assert bins[3]["worst_re"] == -2.0
    assert s["theory"] == {"pred_ok": 2, "pred_match": 2, "agree": 1, "pred_ok_flew_fail": 1,
                           "pred_fail_flew_ok": 1}


def test_poles_png_zooms_on_each_retained_pole(loaded_design: LoadedDesign,
                                               tmp_path: Path) -> None:
    """One panel per retained pole (a pair once), spanning ZOOM_RADII radii either side of
    it, with each decided flight's identified pole and its 3-sigma bars there."""
    from sitl_bridge.campaign.report import ZOOM_RADII, plot_poles, retained_panels

    d = loaded_design
    panels = retained_panels(d)
    assert panels
    assert all(p.imag >= 0 for p in panels)
    assert len(panels) == sum(1 for p in d.desired if p.imag >= 0)
    rows = []
    for i, verdict in enumerate(("PASS", "FAIL", "INCONCLUSIVE", "")):
        off = complex(0.02 * i, -0.01 * i)
        rows.append({"index": i, "verdict": verdict,
                     "ident_poles": [[(p + off).real, (p + off).imag] for p in d.desired],
                     "pred_poles": [[p.real, p.imag] for p in d.desired],
                     "retained": [{"designed": [p.real, p.imag],
                                   "identified": [(p + off).real, (p + off).imag],
                                   "sigma": 0.004} for p in d.desired]})
    fig = plot_poles(rows, d, tmp_path / "poles.png")
    assert (tmp_path / "poles.png").stat().st_size > 10_000
    zooms = fig.axes[1:]
    assert len(zooms) == len(panels)
    for ax, p in zip(zooms, panels, strict=True):
        lo, hi = ax.get_xlim()
        assert (lo, hi) == pytest.approx((p.real - ZOOM_RADII * d.radius,
                                          p.real + ZOOM_RADII * d.radius))
        # three flights with a verdict: three identified poles with bars of 3 sigma
        bars = [c for c in ax.containers if c.__class__.__name__ == "ErrorbarContainer"]
        assert len(bars) == 3
        x, _y = bars[0].lines[0].get_data()
        assert x[0] == pytest.approx(p.real)


def _report_number(report: str, pattern: str) -> float:
    m = re.search(pattern, report)
    assert m is not None, pattern
    return float(m.group(1))


#: Flights of the local-cluster campaign: two per ixx bin of the report (Latin hypercube), so
#: every bin's count is checked against the CSV, with both workers busy throughout.
CAMPAIGN_FLIGHTS = 2 * BINS


def test_campaign_on_a_local_cluster(design_json: Path, tmp_path: Path) -> None:
    n = CAMPAIGN_FLIGHTS
    out = tmp_path / "campaign"
    args = ("campaign", "--design", str(design_json), "--flights", str(n), "--vary", SPEC,
            "--seed", "7", "--workers", "2", "--out", str(out))
    run = subprocess.run(bridge(*args), capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "LocalCluster, 2 workers" in run.stderr
    assert f"{n}/{n} flights (0 already done)" in run.stderr  # the progress line's last state
    rows = [json.loads(p.read_text()) for p in sorted((out / "flights").glob("flight_????.json"))]
    assert [r["index"] for r in rows] == list(range(n))
    assert all((out / r["mcap"]).exists() for r in rows)
    with open(out / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [int(t["index"]) for t in table] == list(range(n))
    assert [t["verdict"] for t in table] == [r["verdict"] for r in rows]
    checked = [r for r in rows if r["status"] == "ok"]
    passed = sum(r["verdict"] == "PASS" for r in checked)
    assert len(checked) >= n - 1  # crashes and timeouts are results, but should be rare here
    report = (out / "report.md").read_text()
    assert _report_number(report, rf"flown and pole-checked: (\d+) of {n}") == len(checked)
    assert _report_number(report, r"\*\*PASS (\d+), FAIL") == passed
    failed = sum(r["verdict"] == "FAIL" for r in checked)
    assert _report_number(report, r"FAIL (\d+), INCONCLUSIVE") == failed
    undecided = len(checked) - passed - failed
    assert _report_number(report, r"INCONCLUSIVE (\d+): pass rate") == undecided
    rate = _report_number(report, r"pass rate ([\d.]+) %")
    assert rate == pytest.approx(100 * passed / len(checked), abs=0.01)
    gamma_bad = sum(r["verdict"] in ("PASS", "FAIL") and not r["gamma_ok"] for r in checked)
    assert _report_number(report, r"residues right of gamma: (\d+) flights") == gamma_bad
    pred_ok = sum(r["pred_ok"] for r in checked)
    assert _report_number(report, r"exactly\): (\d+) of") == pred_ok
    # the ixx bins of the report, recomputed from the CSV
    ixx = [(float(t["vary_ixx"]), t["verdict"]) for t in table if t["status"] == "ok"]
    ixx_dim = parse_spec(SPEC, Airframe.paper())[0]
    lo, hi = ixx_dim.lo, ixx_dim.hi
    counts = [0] * BINS
    for v, _verdict in ixx:
        counts[min(BINS - 1, int((v - lo) / (hi - lo) * BINS))] += 1
    section = report.split("### ixx")[1].split("###")[0]
    got = [int(line.split("|")[2]) for line in section.splitlines() if line.startswith("| [")]
    assert got == counts
    assert (out / "poles.png").stat().st_size > 10_000
    # resumable: the same command skips everything; a lost result is flown again
    (out / "flights" / "flight_0004.json").unlink()
    again = subprocess.run(bridge(*args), capture_output=True, text=True, timeout=300,
                           check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{n}/{n} flights ({n - 1} already done)" in again.stderr
    assert json.loads((out / "flights" / "flight_0004.json").read_text())["index"] == 4
    other = subprocess.run(bridge(*args[:-2], "--out", str(out), "--seed", "8"),
                           capture_output=True, text=True, timeout=60, check=False)
    assert other.returncode == 2
    assert "holds another campaign (differs in seed)" in other.stderr


def _free_tcp_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_campaign_on_an_existing_dask_cluster(design_json: Path, tmp_path: Path) -> None:
    import sys

    port = _free_tcp_port()
    dask = [str(Path(sys.executable).with_name("dask"))]  # the venv's Dask command
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        # one worker, named "1", two threads: every flight must be pinned to CPU 1 (a pin
        # that ignored the name, or counted from 0, would say otherwise)
        procs.append(subprocess.Popen([*dask, "worker", f"tcp://127.0.0.1:{port}",
                                       "--nthreads", "2", "--name", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "remote"
        run = subprocess.run(bridge("campaign", "--design", str(design_json), "--flights", "2",
                                    "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out),
                                    "--connect-timeout", "30", "--duration", "4"),
                             capture_output=True, text=True, timeout=300, check=False)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert run.returncode == 0, run.stderr[-2000:]
    assert f"on tcp://127.0.0.1:{port}" in run.stderr
    rows = [json.loads(p.read_text()) for p in sorted((out / "flights").glob("flight_????.json"))]
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert [r["cpu"] for r in rows] == [1, 1]  # pinned by the worker's name


def _flight_processes(out: Path) -> list[str]:
    found = []
    for proc in Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(out) in cmd and "sitl_bridge.cli" in cmd and "campaign" not in cmd:
            found.append(cmd)
    return found


def test_interrupted_campaign_stops_its_flights_and_resumes(design_json: Path,
                                                           tmp_path: Path) -> None:
    import signal
    import time

    out = tmp_path / "cut"
    # 6 flights of 20 s: when the second result is written, the two workers are flying the
    # third and fourth (seconds of wall each however fast they fly), so the signal lands
    # mid-campaign, with flights in the air and flights not started
    n = 6
    args = ("campaign", "--design", str(design_json), "--flights", str(n), "--workers", "2",
            "--duration", "20", "--out", str(out))
    proc = subprocess.Popen(bridge(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while len(list(out.glob("flights/flight_????.json"))) < 2:
        assert time.monotonic() < deadline
        assert proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "the same command resumes" in err
    assert _flight_processes(out) == []  # no vehicle, streamer or relay left behind
    kept = len(list(out.glob("flights/flight_????.json")))
    assert 2 <= kept < n
    again = subprocess.run(bridge(*args), capture_output=True, text=True, timeout=300,
                           check=False)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"{n}/{n} flights ({kept} already done)" in again.stderr
    rows = [json.loads(p.read_text()) for p in sorted(out.glob("flights/flight_????.json"))]
    assert [r["index"] for r in rows] == list(range(n))
    assert all(r["status"] == "ok" for r in rows)  # the cut flights were flown again


def test_theory_boundary_is_where_the_predicted_residues_cross_gamma(
        loaded_design: LoadedDesign) -> None:
    from dataclasses import replace

    from sitl_bridge.campaign.report import theory_boundary

    dim = parse_spec("lag=0:0.2", loaded_design.airframe)[0]
    lo, hi, c = theory_boundary(loaded_design, dim)
    assert (lo, hi) == (0.0, 0.4)
    assert c is not None

    def residue_margin(lag: float) -> float:
        pred = list(predicted_poles(loaded_design,
                                    replace(loaded_design.airframe, actuator_tau_s=lag)))
        for d in loaded_design.desired:
            pred.pop(int(np.argmin([abs(p - d) for p in pred])))
        return max(p.real for p in pred) - loaded_design.gamma

    assert residue_margin(c - 0.003) * residue_margin(c + 0.003) < 0  # a sign change at c
    assert residue_margin(loaded_design.airframe.actuator_tau_s) < 0  # nominal: left of gamma
    none = theory_boundary(loaded_design, parse_spec("ixx=10%", loaded_design.airframe)[0])
    assert none[2] is None


def test_a_flight_that_times_out_is_a_recorded_result(design_json: Path, tmp_path: Path) -> None:
    out = tmp_path / "slow"
    run = subprocess.run(bridge("campaign", "--design", str(design_json), "--flights", "2",
                                "--scheduler", "none", "--timeout", "0.3", "--out", str(out)),
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "timed out 2" in run.stdout
    rows = [json.loads(p.read_text()) for p in sorted(out.glob("flights/flight_????.json"))]
    assert [r["status"] for r in rows] == ["timeout", "timeout"]
    assert all(r["detail"] == "no end within 0.3 s" for r in rows)
    report = (out / "report.md").read_text()
    assert "flown and pole-checked: 0 of 2 (crashed 0, timed out 2" in report
    assert "flights/flight_0001.mcap: timeout: no end within 0.3 s" in report
    assert _flight_processes(out) == []  # the timed-out processes were stopped


def test_the_default_campaign_varies_the_certified_set() -> None:
    """`--vary` and run_campaign default to the design's certified set (#27): +-10 %
    inertia, the old default, lay ten times outside a default design's +-1 %."""
    import inspect

    from sitl_bridge import run_campaign
    from sitl_bridge.campaign.vary import DEFAULT_SPEC
    from sitl_bridge.cli import build_parser

    assert DEFAULT_SPEC == "certified"
    args = build_parser().parse_args(["campaign", "--design", "d.json", "--out", "o"])
    assert args.vary == DEFAULT_SPEC
    assert inspect.signature(run_campaign).parameters["vary"].default == DEFAULT_SPEC
