"""A design made for the loop PX4 runs (``mavquad design --stack px4``): retained in that loop,
certified on it, carried by its document and its export, refused where it would not hold."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavquad.airframe import Airframe
from mavquad.design import (
    DesignFileError,
    default_spec,
    design_from_dict,
    design_to_dict,
    run_design,
)
from mavquad.stackcert import stack_poles
from mavquad.stacks import stack_limits
from mavquad.stockloop import stack_loop

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def stack_doc() -> dict:
    spec = default_spec(Airframe.paper(), limits=stack_limits("px4"),
                        stack_loop=stack_loop("px4"))
    return design_to_dict(run_design(spec, samples=5000))


def _members(doc: dict, n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Random members of the document's certified set: gains in the box, each inertia
    within its +-%, lag within its range, q within its bounds."""
    rng = np.random.default_rng(seed)
    names = [("k1", "k2"), ("k3", "k4"), ("k5", "k6")]
    box = doc["box"]
    ka = np.column_stack([rng.uniform(*box[a], n) for a, _ in names])
    kr = np.column_stack([rng.uniform(*box[r], n) for _, r in names])
    rel = doc["physical"]["inertia_rel"]
    b = np.array(doc["b"]) / rng.uniform(1 - rel, 1 + rel, (n, 3))
    lag = rng.uniform(*doc["physical"]["lag_s"], (n, 3))
    qb = np.array(doc["uncertainty"]["q_bounds"])
    q = rng.uniform(qb[:, 0], qb[:, 1], (n, 2))
    return ka, kr, b, lag, q


def test_the_stack_loop_retains_the_desired_poles_exactly(stack_doc):
    assert stack_doc["stack_loop"]["settings"] == {"IMU_GYRO_CUTOFF": 40.0,
                                                   "MC_YAW_TQ_CUTOFF": 2.0}
    assert stack_doc["retention_error"] < 1e-8
    poles = np.array([complex(*p) for p in stack_doc["poles"]])
    for d in (-3.0, -2 + 2j, -2 - 2j):
        assert np.min(np.abs(poles - d)) < 1e-8
    # the equivalent's gains, kept beside, miss -3 in the stack loop: the retune was needed
    eq = stack_doc["equivalent"]["gains"]
    assert abs(stack_doc["gains"]["k5"] / eq["k5"] - 1) > 0.2  # the 2 Hz yaw filter
    assert stack_doc["certificate"]["passed"]
    assert "px4 loop at 250 Hz" in stack_doc["certified"]


def test_independent_members_of_the_certified_set_keep_the_promise(stack_doc):
    design = design_from_dict(stack_doc)
    assert design.stack_loop is not None
    ka, kr, b, lag, q = _members(stack_doc, 20_000, seed=7)
    p = stack_poles(design.stack_loop.loops(), ka, kr, b, lag, q)
    for d in (-3.0, -2 + 2j, -2 - 2j):
        assert np.abs(p - d).min(axis=1).max() < stack_doc["radius"]
    # every other pole left of gamma: drop, per member, the one nearest each desired pole
    rest = p.copy()
    for d in (-3.0, -2 + 2j, -2 - 2j):
        j = np.argmin(np.abs(rest - d), axis=1)
        rest[np.arange(rest.shape[0]), j] = -np.inf
    assert np.nanmax(rest.real) < stack_doc["gamma"]


def test_a_member_outside_the_box_can_break_it(stack_doc):
    """The box is not vacuous: far outside it (yaw rate gain halved) the pair leaves."""
    design = design_from_dict(stack_doc)
    g = stack_doc["gains"]
    p = stack_poles(design.stack_loop.loops(), [[g["k1"], g["k3"], g["k5"]]],
                    [[g["k2"], g["k4"], g["k6"] * 0.5]], [stack_doc["b"]],
                    [[0.02] * 3], [[0.0, 0.0]])[0]
    assert np.min(np.abs(p - (-2 + 2j))) > stack_doc["radius"]


def test_the_document_is_refused_when_its_loop_or_its_poles_are_edited(stack_doc):
    design_from_dict(copy.deepcopy(stack_doc))  # as made: loads
    moved = copy.deepcopy(stack_doc)
    moved["desired_poles"] = [[-2.3, 2.0], [-2.3, -2.0], [-3.0, 0.0]]
    for ax in moved["axes"]:
        ax["retained"] = [[p[0] - 0.3, p[1]] if p[0] == -2.0 else p for p in ax["retained"]]
    with pytest.raises(DesignFileError, match="do not give the desired pole -2.3"):
        design_from_dict(moved)
    off = copy.deepcopy(stack_doc)
    off["stack_loop"]["settings"]["MC_YAW_TQ_CUTOFF"] = 0.0  # the gains were made for 2 Hz
    with pytest.raises(DesignFileError, match="do not give the desired pole -2"):
        design_from_dict(off)
    bad = copy.deepcopy(stack_doc)
    bad["stack_loop"]["motor"] = "rk4"
    with pytest.raises(DesignFileError, match="motor"):
        design_from_dict(bad)


def _bridge(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl_bridge.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_the_export_carries_the_loop_it_was_made_for_and_only_to_that_stack(stack_doc,
                                                                           tmp_path):
    path = tmp_path / "design.json"
    path.write_text(json.dumps(stack_doc))
    out = tmp_path / "design.params"
    r = _bridge("params", "export", str(path), "--flavor", "px4", "-o", str(out))
    assert r.returncode == 0, r.stderr
    rows = {ln.split("\t")[2]: float(ln.split("\t")[3]) for ln in out.read_text().splitlines()
            if ln and not ln.startswith("#")}
    assert rows["IMU_GYRO_CUTOFF"] == 40.0
    assert rows["MC_YAW_TQ_CUTOFF"] == 2.0
    g = stack_doc["gains"]
    assert rows["MC_YAW_P"] == pytest.approx(g["k5"] / g["k6"], rel=1e-7)
    r = _bridge("params", "export", str(path), "--flavor", "ardupilot", "-o",
                str(tmp_path / "design.parm"))
    assert r.returncode == 2
    assert "made for the px4 loop, not ardupilot's" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "design.parm").exists()


def test_the_simulated_vehicle_refuses_a_stack_design(stack_doc):
    from sitl_bridge.errors import InputError
    from sitl_bridge.fly import require_own_loop

    with pytest.raises(InputError, match="autopilot --stack px4"):
        require_own_loop(design_from_dict(stack_doc))
    require_own_loop(design_from_dict(json.loads((REPO / "logs" / "design-px4.json")
                                                 .read_text())))  # lumped: flies


@pytest.mark.parametrize(("args", "needle"), [
    (["--stack", "px4", "--loop-setting", "MC_ROLL_P=3"], "not a px4 loop setting"),
    (["--stack", "px4", "--loop-setting", "IMU_GYRO_CUTOFF"], "NAME=NUMBER"),
    (["--loop", "stock"], "needs --stack"),
    (["--stack", "ardupilot", "--loop", "stock"], "no loop model for ardupilot"),
    (["--stack", "px4", "--loop", "lumped", "--filter-tolerance", "5"], "need a stack loop"),
    (["--stack", "px4", "--filter-tolerance", "150"], "percentage"),
    (["--stack", "px4", "--plant", "ideal"], "flown plant"),
])
def test_bad_stack_options_are_one_line_errors(args, needle, tmp_path):
    r = subprocess.run([sys.executable, "-m", "mavquad.cli", "design", *args, "-o",
                        str(tmp_path / "d.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "d.json").exists()


def test_stock_px4_sets_no_sih_parameter_for_sih_s_own_quad():
    from mavquad.airframe import load_airframe
    from sitl_bridge.stacks.authority import sih_params
    from sitl_bridge.stacks.px4 import stock_params

    assert stock_params(load_airframe("px4-sih-quad")) == {}
    table_1 = stock_params(Airframe.paper())
    assert table_1 == sih_params(Airframe.paper())
    assert table_1["SIH_KDW"] == 0.0
    assert table_1["SIH_T_TAU"] == 0.02


def test_ulog_parameters_are_those_in_force_at_arming():
    """An upload after boot (no restart) is in the log as changes: those before the first
    arming count, later ones do not."""
    from types import SimpleNamespace

    from sitl_bridge.logs.ulog import _flown_parameters

    armed = SimpleNamespace(name="actuator_armed",
                            data={"timestamp": np.array([10, 20, 30]),
                                  "armed": np.array([0, 1, 1])})
    ulog = SimpleNamespace(initial_parameters={"MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0},
                           data_list=[armed],
                           changed_parameters=[(5, "MC_ROLL_P", 4.8), (25, "MC_PITCH_P", 9.0)])
    assert _flown_parameters(ulog) == {"MC_ROLL_P": 4.8, "MC_PITCH_P": 4.0}
    ulog.data_list = []  # never armed: every change
    assert _flown_parameters(ulog) == {"MC_ROLL_P": 4.8, "MC_PITCH_P": 9.0}


def test_filter_tolerance_certifies_every_corner_of_the_cutoffs_and_refuses_too_wide():
    """--filter-tolerance: the certificate runs at both ends of both cutoffs (four times the
    vertices); +-5 % of the 2 Hz yaw filter alone moves the yaw pair past the radius."""
    from mavquad.errors import InfeasibleDesign

    def spec(tol: float):
        return default_spec(Airframe.paper(), limits=stack_limits("px4"),
                            stack_loop=stack_loop("px4", cutoff_tolerance_rel=tol))

    doc = design_to_dict(run_design(spec(0.02), samples=2000))
    assert doc["certificate"]["passed"]
    assert doc["certificate"]["vertices"] == 4 * 1040
    assert "cutoffs within +-2%" in doc["certified"]
    assert "both ends" in doc["certified"]
    assert doc["stack_loop"]["cutoff_tolerance_rel"] == 0.02
    assert design_from_dict(doc).stack_loop.corners()[0].settings["MC_YAW_TQ_CUTOFF"] == 1.96
    with pytest.raises(InfeasibleDesign, match="filter cutoffs at their tolerance"):
        run_design(spec(0.05), samples=2000)


def test_the_export_brings_a_vehicle_to_the_loop_and_a_gains_only_file_is_refused(
        stack_doc, tmp_path):
    """A vehicle whose gyro filter was moved to 80 Hz: the stack design's export writes it
    back to 40 (the loop the design was made for), so the guarded upload goes through; the
    same gains without the loop settings are refused before anything is sent, naming it."""
    from sitl_procs import free_udp_port, running_sim

    from sitl_bridge.link.client import identify
    from sitl_bridge.link.transport import open_link
    from sitl_bridge.params.files import read_params, write_params
    from sitl_bridge.params.upload import read_param, set_param

    path = tmp_path / "design.json"
    path.write_text(json.dumps(stack_doc))
    exported = tmp_path / "design.params"
    assert _bridge("params", "export", str(path), "--flavor", "px4", "-o",
                   str(exported)).returncode == 0
    gains_only = read_params(exported)
    for name in ("IMU_GYRO_CUTOFF", "MC_YAW_TQ_CUTOFF"):
        del gains_only.values[name]
    write_params(tmp_path / "gains.params", gains_only)
    port = free_udp_port()
    with running_sim(port):
        url = f"udpout:127.0.0.1:{port}"

        def gyro_cutoff(value: float | None = None) -> float:
            link = open_link(url)
            try:
                info = identify(link, 5.0)
                if value is not None:
                    set_param(link, info, "IMU_GYRO_CUTOFF", value,
                              read_param(link, info, "IMU_GYRO_CUTOFF")[1])
                return float(read_param(link, info, "IMU_GYRO_CUTOFF")[0])
            finally:
                link.close()

        gyro_cutoff(80.0)
        refused = _bridge("params", "upload", str(tmp_path / "gains.params"), "--connect",
                          url, "--design", str(path))
        assert refused.returncode == 5, refused.stdout + refused.stderr
        assert "IMU_GYRO_CUTOFF is 80 on the vehicle; the design assumed 40" in refused.stdout
        assert gyro_cutoff() == 80.0  # nothing sent
        done = _bridge("params", "upload", str(exported), "--connect", url, "--design",
                       str(path))
        assert done.returncode == 0, done.stdout + done.stderr
        assert gyro_cutoff() == 40.0
