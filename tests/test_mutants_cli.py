"""Tests written against the mutants of ``mavquad/cli.py`` (#17, ``make mutate
MODULE=mavquad/cli.py``): the ``mavquad`` command called in process (``main(argv)``), its exit
codes, its one-line errors, the files it writes and what it prints.

The designs are small: roll and pitch held by fixed gains on -2 +- 2i and -4 +- i
((s + 2)^2 + 4 = s^2 + 4 s + 8, (s + 4)^2 + 1 = s^2 + 8 s + 17), yaw retaining -3 on the
paper's plant with q = 0 (one assignment, two free gains: about 1 s with the default 100,000
sampled members). Every number is checked against a reference computed here: the gains by
hand from the axis polynomials, the poles of every box vertex by LAPACK on A - B K written out
per axis, the audit's roll poles by ``np.roots`` of s^2 + b1 k2 s + b1 k1, the vertex count
as 2^(free gains) x q corners x physical corners.
"""

from __future__ import annotations

import importlib.metadata
import itertools
import json
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mavquad import cli
from mavquad.airframe import Airframe
from mavquad.errors import DesignInputError

B = Airframe.paper().b()
REFERENCE = Path(__file__).resolve().parents[1] / "logs" / "design-px4.json"
FIXED = {"k1": 8.0 / B[0], "k2": 4.0 / B[0], "k3": 17.0 / B[1], "k4": 8.0 / B[1]}
FIX_ARG = ",".join(f"{n}={float(v)!r}" for n, v in FIXED.items())
SMALL = ["design", "--desired", "-2+2i,-2-2i,-4+1i,-4-1i,-3", "--gamma", "-4", "--radius",
         "0.3", "--fix", FIX_ARG, "--plant", "ideal", "--q-bound", "0"]
# yaw: (s + 3)(s + 14) = s^2 + 17 s + 42, the residue at the far end of the band [-14, -4.5]
YAW = {"k5": 42.0 / B[2], "k6": 17.0 / B[2]}
SMALL_WALL_S: list[float] = []  # the small design's wall time, measured by the fixture
FLOWN_INFEASIBLE = ["design", "--fix", "k1=0.005,k2=0.003"]  # fails in 0.1 s (test_cli.py)


def _axis_poles(gains: dict[str, float]) -> np.ndarray:
    """LAPACK's eigenvalues of A - B K on (7)-(8) at q = 0: per axis a double integrator
    (angle, rate) under u = -k_angle angle - k_rate rate."""
    out = []
    for i in range(3):
        ka, kr = gains[f"k{2 * i + 1}"], gains[f"k{2 * i + 2}"]
        out.extend(np.linalg.eigvals(np.array([[0.0, 1.0], [-B[i] * ka, -B[i] * kr]])))
    return np.sort_complex(np.asarray(out))


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = cli.main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def _exit(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """A call that argparse ends with SystemExit."""
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    out = capsys.readouterr()
    return int(exc.value.code or 0), out.out, out.err


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, str, Path]:
    """The small design, run once for the module through ``main`` (stdout and stderr
    captured by redirecting the file descriptors' Python objects)."""
    import contextlib
    import io

    path = tmp_path_factory.mktemp("cli") / "sub" / "small.json"  # parent made
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main([*SMALL, "-o", str(path)])
    SMALL_WALL_S.append(time.perf_counter() - t0)
    return rc, out.getvalue(), err.getvalue(), path


# --- parsing helpers -------------------------------------------------------------------

def test_parse_desired_reads_i_and_spaces() -> None:
    assert cli.parse_desired("-2+2i,-2-2i,-3") == (complex(-2, 2), complex(-2, -2),
                                                   complex(-3, 0))
    assert cli.parse_desired(" -4 + 1i ,-3j") == (complex(-4, 1), complex(0, -3))
    for text in ("", "-2+2i,", " , -3"):
        with pytest.raises(DesignInputError, match=r"^empty desired pole$"):
            cli.parse_desired(text)
    with pytest.raises(DesignInputError,
                       match=r"^desired pole ' -2\+xi' is not a number like -2\+2i$"):
        cli.parse_desired("-3, -2+xi")
    with pytest.raises(DesignInputError) as exc:
        cli.parse_desired("q")
    assert exc.value.__cause__ is None
    assert exc.value.__suppress_context__


def test_parse_fix_names_the_entry_that_is_wrong() -> None:
    assert cli.parse_fix("") == {}
    assert cli.parse_fix(" , ,") == {}
    assert cli.parse_fix(" k1 = 0.005 ,k2=3e-3,") == {"k1": 0.005, "k2": 0.003}
    assert cli.parse_fix("k1=1,k1=2") == {"k1": 2.0}
    with pytest.raises(DesignInputError, match=r"^--fix entry 'k1' is not NAME=VALUE$"):
        cli.parse_fix("k2=1, k1 ")
    with pytest.raises(DesignInputError,
                       match=r"^--fix value for 'k1' is not a number: ' x'$") as exc:
        cli.parse_fix(" k1 = x")
    assert exc.value.__cause__ is None
    assert exc.value.__suppress_context__
    with pytest.raises(DesignInputError, match=r"^--fix value for 'k3' is not a number: "
                                               r"'1=2'$"):
        cli.parse_fix("k3=1=2")


def test_lag_range_is_lo_colon_hi() -> None:
    assert cli._lag_range(None) is None
    assert cli._lag_range("0.018:0.022") == (0.018, 0.022)
    assert cli._lag_range(" 1e-3 :2e-3") == (0.001, 0.002)
    for text in ("0.018", "0.018-0.022", "a:0.02", "0.01:b", "0.01:0.02:0.03"):
        with pytest.raises(DesignInputError) as exc:
            cli._lag_range(text)
        assert str(exc.value) == (f"--lag-range {text!r} is not LO:HI in seconds, e.g. "
                                  "0.018:0.022")
        assert exc.value.__cause__ is None
        assert exc.value.__suppress_context__


def test_desired_may_start_with_a_minus() -> None:
    m = cli._merge_option_values
    assert m(["design", "--desired", "-2+2i,-3", "-o", "x"]) == ["design", "--desired=-2+2i,-3",
                                                                 "-o", "x"]
    assert m(["--desired", "-1", "--desired", "-2"]) == ["--desired=-1", "--desired=-2"]
    assert m(["design", "--desired"]) == ["design", "--desired"]  # argparse says what is missing
    assert m(["--gamma", "-4", "--desired=-3"]) == ["--gamma", "-4", "--desired=-3"]
    assert m([]) == []


# --- errors as the user sees them --------------------------------------------------------

@pytest.mark.parametrize(("args", "line"), [
    (["--q-bound", "-1"], "--q-bound must be finite and >= 0, got -1.0"),
    (["--q-bound", "nan"], "--q-bound must be finite and >= 0, got nan"),
    (["--q-bound", "inf"], "--q-bound must be finite and >= 0, got inf"),
    (["--inertia-pct", "150"], "inertia uncertainty must be a fraction in [0, 0.5), got 1.5"),
    (["--arm-pct", "60"], "arm uncertainty must be a fraction in [0, 0.5), got 0.6"),
    (["--lag-range", "0.03:0.01"], "lag range must satisfy 0 < lo <= hi (s), got (0.03, 0.01)"),
    (["--lag-range", "0.03"], "--lag-range '0.03' is not LO:HI in seconds, e.g. 0.018:0.022"),
    (["--rate-hz", "-1"], "control rate must be finite and >= 0 Hz, got -1.0"),
    (["--delay-periods", "-1"], "delay must be a whole number of periods >= 0, got -1"),
    (["--lag-s", "-1"], "actuator lag must be finite and >= 0 s, got -1.0"),
    (["--radius", "-1"], "radius must be positive, got -1.0"),
    (["--gamma", "nan"], "gamma line must be finite, got nan"),
    (["--fix", "k1=x"], "--fix value for 'k1' is not a number: 'x'"),
    # (ignored, --fix would leave the stack's infeasible design, 0.5 s, to say something else)
    (["--stack", "ardupilot", "--fix", "k9=0.1"],
     "unknown gain 'k9' in --fix; gains are k1, k2, k3, k4, k5, k6"),
    (["--desired", "-2+xi"], "desired pole '-2+xi' is not a number like -2+2i"),
])
def test_bad_design_input_is_one_line_exit_2_and_writes_nothing(
        args: list[str], line: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The paper's fixed roll gains come first (the case's own --fix overrides them): if the
    bad value were ignored, the design would still stop within 0.1 s, on another message."""
    out = tmp_path / "d.json"
    rc, stdout, stderr = _run([*FLOWN_INFEASIBLE, *args, "-o", str(out)], capsys)
    assert rc == 2
    assert stdout == ""
    assert stderr.splitlines()[-1] == f"mavquad design: error: {line}"
    assert not out.exists()


def test_parser_errors_are_one_line_with_a_pointer_to_help(
        capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = _exit(["design", "--uncertainty", "wind"], capsys)
    assert rc == 2
    assert out == ""
    assert err == ("mavquad design: error: argument --uncertainty: invalid choice: 'wind' "
                   "(choose from 'paper', 'gyro') (see --help)\n")
    rc, out, err = _exit([], capsys)
    assert rc == 2
    assert out == ""
    assert err == ("mavquad: error: the following arguments are required: command "
                   "(see --help)\n")
    rc, _, err = _exit(["spread"], capsys)
    assert rc == 2
    assert err == ("mavquad spread: error: the following arguments are required: --design "
                   "(see --help)\n")
    for opt in ("--gamma", "--radius"):
        rc, _, err = _exit(["design", opt, "abc"], capsys)
        assert rc == 2
        assert err == (f"mavquad design: error: argument {opt}: invalid float value: 'abc' "
                       "(see --help)\n")
    rc, _, err = _exit(["design", "--delay-periods", "0.5"], capsys)
    assert rc == 2
    assert err == ("mavquad design: error: argument --delay-periods: invalid int value: "
                   "'0.5' (see --help)\n")
    for bad in (["design", "--stack", "betaflight"], ["design", "--plant", "real"],
                ["plots"], ["fly"]):
        rc, _, err = _exit(bad, capsys)
        assert rc == 2, err
        assert err.count("\n") == 1, err
        assert err.endswith(" (see --help)\n"), err


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _exit(["--version"], capsys)
    assert rc == 0
    assert out == f"mavquad {importlib.metadata.version('mavquad')}\n"
    rc, out, _ = _exit(["--help"], capsys)
    assert rc == 0
    assert out.startswith("usage: mavquad ")
    assert "\n\nRobust quadrotor attitude design by pole retention\n\n" in out
    for line in ("design a certified robust box of gains",
                 "recompute every numerical claim of the paper",
                 "pole spread of a design over its box x q-set",
                 "write Figs. 3-7 style PNGs for a design"):
        assert _words(line, out), line
    rc, out, _ = _exit(["design", "--help"], capsys)
    assert rc == 0
    text = " ".join(out.split())  # argparse wraps the help
    for phrase in ("airframe TOML (default: Table I of the paper)",
                   "poles to retain, e.g. -2+2i,-2-2i,-3 (rad/s)",
                   "gamma line sigma (rad/s)", "retention radius rho (rad/s)",
                   "fixed gains, e.g. k1=0.005,k2=0.003",
                   "where q enters A(q): as printed in (24), or the gyroscopic coupling "
                   "(default: gyro on the flown plant, paper on the ideal one)",
                   "design for the plant that flies (actuator lag, sampled control, delay; "
                   "default) or the paper's (7)-(8)",
                   "actuator lag (s; default the airframe's actuator_tau_s)",
                   "control rate with zero-order hold (Hz; 0 = continuous)",
                   "transport delay in control periods (0 in lockstep)",
                   "each inertia within +- this % (default 1)",
                   "arm length within +- this %",
                   "keep the gains within this stack's documented angle-P and rate-P ranges "
                   "(or say which desired pole cannot be represented)",
                   "actuator lag range LO:HI in s (default the lag +- 0.002)",
                   "|q_i| bound (1/s), (25)",
                   "random members in the sampled check (>= 1e5 recommended)",
                   "seed of the sampled check", "design document to write",
                   "{paper,gyro}", "{flown,ideal}", "{px4,ardupilot}"):
        assert _words(phrase, text), phrase
    rc, out, _ = _exit(["audit", "--help"], capsys)
    text = " ".join(out.split())
    for phrase in ("airframe TOML (default: Table I)", "print JSON instead of the table",
                   "also write the JSON to this file"):
        assert _words(phrase, text), phrase


def _words(phrase: str, text: str) -> bool:
    """``phrase`` in ``text`` as whole words (not inside a longer word)."""
    return re.search(rf"(^|\s){re.escape(phrase)}(\s|$)", text) is not None


def test_the_header_names_what_is_designed_and_the_default_model_follows_the_plant(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d.json"
    # the paper's fixed roll gains: infeasible (residue -1.9982 on the flown plant), 0.1 s
    rc, stdout, err = _run([*FLOWN_INFEASIBLE, "-o", str(out)], capsys)
    assert rc == 2
    assert stdout == ""
    assert not out.exists()
    lines = err.splitlines()
    assert lines[0] == ("mavquad design: paper-table-1, desired -2+2i,-2-2i,-3, gamma -3, "
                        "radius 0.1, uncertainty gyro |q| <= 0.6, plant flown")
    assert lines[1] == "  retention: choosing the axis assignment and residue poles"
    assert lines[-1].startswith("mavquad design: error: no gains retain the desired poles")
    # -1.9982: the 20 ms lag sampled at 250 Hz with no delay (test_cli.py's derivation)
    assert "roll axis: residue pole -1.9982 is not left of the gamma line -3" in lines[-1]
    rc, _, err = _run([*FLOWN_INFEASIBLE, "--uncertainty", "paper", "--gamma", "-3.5",
                       "--radius", "0.25", "--q-bound", "0.3", "--desired", "-2+2i,-2-2i,-3.2",
                       "-o", str(out)], capsys)
    assert rc == 2
    assert err.splitlines()[0] == ("mavquad design: paper-table-1, desired -2+2i,-2-2i,-3.2, "
                                   "gamma -3.5, radius 0.25, uncertainty paper |q| <= 0.3, "
                                   "plant flown")
    rc, _, err = _run([*FLOWN_INFEASIBLE, "--plant", "ideal", "-o", str(out)], capsys)
    assert rc == 2
    assert err.splitlines()[0].endswith("uncertainty paper |q| <= 0.6, plant ideal")
    # (7)-(8) by hand: s^2 + b1 k2 s + b1 k1, its slower root -2.0216
    slow = max(np.roots([1.0, B[0] * 0.003, B[0] * 0.005]).real)
    assert f"{slow:.4f}" == "-2.0216"
    assert f"residue pole {slow:.4f} is not left of the gamma line -3" in err
    assert not out.exists()


def test_a_stack_keeps_the_gains_in_its_ranges(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    # on (7)-(8) the pair -2 +- 2i needs s^2 + 4 s + 8: k_angle = 8 / b, k_rate = 4 / b, so
    # the cascade's angle P = k_angle / k_rate = 2 1/s, below ArduPilot's documented 3
    out = tmp_path / "d.json"
    rc, _, err = _run(["design", "--plant", "ideal", "--stack", "ardupilot", "-o", str(out)],
                      capsys)
    assert rc == 2
    assert not out.exists()
    assert ("roll axis retaining -2-2i, -2+2i: needs ATC_ANG_RLL_P = 2 1/s, outside "
            "ArduPilot's documented [3, 12]") in err.splitlines()[-1]


def test_an_airframe_file_is_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    af = tmp_path / "af.toml"
    af.write_text('name = "tiny"\nixx_kg_m2 = 6.12233e-5\niyy_kg_m2 = 6.12233e-5\n'
                  "izz_kg_m2 = 8.11858e-5\nmass_kg = 0.5\narm_m = 0.235\n"
                  "omega_r_rad_s = 0.125\njr_kg_m2 = 6e-5\n", encoding="utf-8")
    rc, _, err = _run([*FLOWN_INFEASIBLE, "--airframe", str(af), "-o", str(tmp_path / "d")],
                      capsys)
    assert rc == 2
    assert err.startswith("mavquad design: tiny, desired ")
    af.write_text("ixx_kg_m2 = -1\n", encoding="utf-8")
    rc, _, err = _run(["audit", "--airframe", str(af)], capsys)
    assert rc == 2
    assert err.startswith("mavquad audit: error: ")
    assert err.count("\n") == 1


def test_a_file_that_cannot_be_written_exits_1_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    target = blocker / "audit.json"  # its parent is a file
    with pytest.raises(FileExistsError) as ref:
        os.makedirs(blocker)
    rc, stdout, err = _run(["audit", "-o", str(target)], capsys)
    assert rc == 1
    assert stdout == ""
    assert err == f"mavquad audit: error: {blocker}: {ref.value.strerror}\n"
    assert blocker.read_text(encoding="utf-8") == "x"


def test_an_interrupt_exits_130(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A real SIGINT to this process while the default design (7 s and more) runs."""
    pid = os.getpid()
    timer = threading.Timer(0.5, os.kill, (pid, signal.SIGINT))
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer.start()
    try:
        rc, stdout, err = _run(["design", "--plant", "ideal", "-o", str(tmp_path / "d.json")],
                               capsys)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old)
    assert rc == 130
    assert err.splitlines()[-1] == "mavquad design: interrupted"
    assert stdout == ""
    assert not (tmp_path / "d.json").exists()


# --- a design, its document and what is printed --------------------------------------------

def test_small_design_document_against_lapack_and_what_is_printed(
        small: tuple[int, str, str, Path]) -> None:
    rc, _, _, path = small
    assert rc == 0
    text = path.read_text(encoding="utf-8")
    doc = json.loads(text)
    assert text == json.dumps(doc, indent=2) + "\n"
    want = {**FIXED, **YAW}
    for n, v in want.items():
        assert doc["gains"][n] == pytest.approx(v, rel=1e-9), n
    assert doc["fixed"] == pytest.approx(FIXED, rel=1e-15)
    np.testing.assert_allclose(np.sort_complex([complex(*p) for p in doc["poles"]]),
                               _axis_poles(want), atol=1e-9)
    assert doc["gamma"] == -4.0
    assert doc["radius"] == 0.3
    assert doc["uncertainty"]["model"] == "paper"
    assert doc["uncertainty"]["q_bounds"] == [[0.0, 0.0], [0.0, 0.0]]
    assert doc["plant"]["model"] == "ideal"
    # the CLI's defaults: 100,000 random members, seed 0
    assert doc["certificate"]["sampled"]["random"] == 100_000
    assert doc["certificate"]["sampled"]["seed"] == 0
    assert doc["certificate"]["passed"] is True
    # the box: fixed gains have no width; at every vertex of the free gains LAPACK finds
    # -3 within the radius and the residue left of gamma
    for n in FIXED:
        assert doc["box"][n] == [doc["gains"][n]] * 2
    (lo5, hi5), (lo6, hi6) = doc["box"]["k5"], doc["box"]["k6"]
    assert lo5 < YAW["k5"] < hi5
    assert lo6 < YAW["k6"] < hi6
    for k5, k6 in itertools.product((lo5, hi5), (lo6, hi6)):
        yaw = np.linalg.eigvals(np.array([[0.0, 1.0], [-B[2] * k5, -B[2] * k6]]))
        assert min(abs(yaw + 3.0)) < 0.3
        assert max(yaw.real[abs(yaw + 3.0) > 0.3]) < -4.0
    # what is printed (in this test: mutmut credits the fixture's calls to the first test
    # that uses it, so the output is checked where the design is made)
    _, out, err, _ = small
    lines = out.splitlines()
    m = re.fullmatch(rf"design written to {re.escape(str(path))} in (\d+\.\d) s", lines[0])
    assert m, lines[0]
    assert float(m.group(1)) <= SMALL_WALL_S[-1] + 0.05  # at most what the test's clock saw
    assert lines[1] == "gain        nominal        box lo        box hi  half-width"
    for i, n in enumerate(("k1", "k2", "k3", "k4", "k5", "k6")):
        g = {**FIXED, **YAW}[n]
        lo, hi = doc["box"][n]
        row = lines[2 + i].split()
        assert row[0] == n
        assert float(row[1]) == pytest.approx(g, rel=1e-5)
        assert (float(row[2]), float(row[3])) == pytest.approx((lo, hi), rel=1e-5)
        assert float(row[4].rstrip("%")) == pytest.approx(100 * (hi - lo) / (2 * g), abs=0.006)
        assert (row[5:] == ["(fixed)"]) == (n in FIXED)
        assert len(lines[2 + i]) == 5 + 14 * 3 + 11 + (8 if n in FIXED else 0)
    poles = _axis_poles({**FIXED, **YAW})
    printed = re.findall(r"(-?\d+\.\d{4})([+-]\d+\.\d{4})i", lines[8])
    assert lines[8] == "poles: " + ", ".join(f"{p[0]:.4f}{p[1]:+.4f}i" for p in doc["poles"])
    assert len(printed) == 6
    got = np.sort_complex([complex(float(a), float(b)) for a, b in printed])
    np.testing.assert_allclose(got, poles, atol=6e-5)
    assert re.fullmatch(r"certificate: PASSED \(\d+ boundary segments, 4 vertices\)", lines[9])
    assert lines[10] == ("certified: retained poles within 0.3 and residues left of -4 rad/s "
                         "for every gain in the box and |q| <= 0 1/s (paper A(q)), on the "
                         "paper's plant (7)-(8): no actuator lag, continuous control")
    m = re.fullmatch(r"sampled check: 4 vertices \+ 100000 random members: worst retained "
                     r"shift (\d\.\d{4}) \(radius 0\.3\), worst residue real part "
                     r"(-\d+\.\d{4}) \(gamma -4\), violations 0", lines[11])
    assert m, lines[11]
    # the worst shift is at least that of the vertices (LAPACK), and within the radius
    (lo5, hi5), (lo6, hi6) = doc["box"]["k5"], doc["box"]["k6"]
    shift = max(min(abs(np.linalg.eigvals(np.array([[0.0, 1.0], [-B[2] * a, -B[2] * b]])) + 3))
                for a, b in itertools.product((lo5, hi5), (lo6, hi6)))
    assert shift - 6e-5 <= float(m.group(1)) < 0.3
    assert len(lines) == 12
    head = err.splitlines()
    assert head[0] == ("mavquad design: paper-table-1, desired -2+2i,-2-2i,-4+1i,-4-1i,-3, "
                       "gamma -4, radius 0.3, uncertainty paper |q| <= 0, plant ideal")
    assert all(h.startswith("  ") for h in head[1:])
    assert len(head) > 3


# five of the six gains of the repository's flown design (logs/design-px4.json) fixed: the
# flown plant with every CLI default designs in about 1.3 s (only k6 is searched)
PX4_FIVE = ("k1=0.01860407558575003,k2=0.0038727325029452816,k3=0.0066743407139172985,"
            "k4=0.0029550605937923814,k5=0.0025214739036385227")


def test_flown_design_uses_the_documented_defaults(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """The defaults `--help` states: the airframe's 20 ms lag, 250 Hz hold, no delay, inertia
    within 1 %, no arm range, lag +- 2 ms, the gyroscopic q within 0.6."""
    out = tmp_path / "f.json"
    rc, stdout, _ = _run(["design", "--fix", PX4_FIVE, "--samples", "1", "-o", str(out)],
                         capsys)
    assert rc == 0
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert Airframe.paper().actuator_tau_s == 0.02
    assert doc["plant"] == {"model": "flown", "lag_s": 0.02, "rate_hz": 250.0,
                            "delay_periods": 0, "equivalent_lag_s": pytest.approx(0.022)}
    assert doc["physical"]["inertia_rel"] == 0.01
    assert doc["physical"]["arm_rel"] == 0.0
    assert doc["physical"]["lag_s"] == pytest.approx([0.018, 0.022], abs=1e-15)
    assert doc["uncertainty"]["model"] == "gyro"
    assert doc["uncertainty"]["q_bounds"] == [[-0.6, 0.6], [-0.6, 0.6]]
    assert doc["stack_limits"] is None
    assert doc["gamma"] == -3.0
    assert doc["radius"] == 0.1
    assert [complex(*p) for p in doc["desired_poles"]] == [-2 + 2j, -2 - 2j, -3]
    for item in PX4_FIVE.split(","):
        n, v = item.split("=")
        assert doc["gains"][n] == float(v)
    # vertices: 2 (k6, the one free gain) x 4 q corners x 5 physical corners (the nominal
    # vehicle and the 4 joint corners of inertia and lag)
    assert doc["certificate"]["vertices"] == 2 * 4 * 5
    assert doc["certificate"]["sampled"]["random"] == 1
    assert "250 Hz zero-order hold" in stdout
    assert "delay" not in stdout


def test_design_writes_design_json_by_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    rc, out, _ = _run([*SMALL, "--samples", "3", "--seed", "7"], capsys)
    assert rc == 0
    assert out.startswith("design written to design.json in ")
    doc = json.loads((tmp_path / "design.json").read_text(encoding="utf-8"))
    assert doc["certificate"]["sampled"]["random"] == 3
    assert doc["certificate"]["sampled"]["seed"] == 7
    assert "sampled check: 4 vertices + 3 random members" in out
    assert sorted(os.listdir(tmp_path)) == ["design.json"]


def test_a_design_that_fails_its_check_exits_1(small: tuple[int, str, str, Path],
                                               tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """``spread`` on the small design with its radius cut to 0.01: the vertices' shifts
    (LAPACK: up to 0.27) violate it."""
    doc = json.loads(small[3].read_text(encoding="utf-8"))
    doc["radius"] = 0.01
    p = tmp_path / "tight.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    rc, out, _ = _run(["spread", "--design", str(p), "--samples", "2", "--json"], capsys)
    assert rc == 1
    res = json.loads(out)
    assert res["violations"] >= 4
    assert res["radius"] == 0.01


# --- spread, plots, audit -----------------------------------------------------------------

def test_spread_of_the_small_design(small: tuple[int, str, str, Path],
                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = small[3]
    rc, out, err = _run(["spread", "--design", str(path), "--samples", "2", "--json"], capsys)
    assert rc == 0
    assert err == ""
    res = json.loads(out)
    assert set(res) == {"members", "worst_retained_shift", "worst_residue_real", "violations",
                        "radius", "gamma", "seconds"}
    assert res["members"] == 2**2 * 1 * 1 + 2  # 4 vertices (2 free gains, q = 0) + 2
    assert res["radius"] == 0.3
    assert res["gamma"] == -4.0
    assert res["violations"] == 0
    assert 0.0 <= res["seconds"] < 60
    doc = json.loads(path.read_text(encoding="utf-8"))
    (lo5, hi5), (lo6, hi6) = doc["box"]["k5"], doc["box"]["k6"]
    verts = [np.linalg.eigvals(np.array([[0.0, 1.0], [-B[2] * a, -B[2] * b]]))
             for a, b in itertools.product((lo5, hi5), (lo6, hi6))]
    shift = max(min(abs(v + 3.0)) for v in verts)
    assert shift - 1e-9 <= res["worst_retained_shift"] < 0.3
    # the residue: yaw's pole that is not -3 (roll's and pitch's poles are all retained)
    resid = max(max(v.real[abs(v + 3.0) > 0.3]) for v in verts)
    assert resid - 1e-9 <= res["worst_residue_real"] < -4.0
    assert out == json.dumps(res, indent=2) + "\n"
    rc, text, _ = _run(["spread", "--design", str(path), "--samples", "2"], capsys)
    assert rc == 0
    assert re.fullmatch(
        rf"spread over box x q-set \(paper\): 6 members in \d+\.\d\d s; worst retained shift "
        rf"{res['worst_retained_shift']:.4f} \(radius 0\.3\); worst residue real part "
        rf"{res['worst_residue_real']:.4f} \(gamma -4\); violations 0\n", text), text


def test_spread_seed(small: tuple[int, str, str, Path], tmp_path: Path,
                     capsys: pytest.CaptureFixture[str]) -> None:
    """With the radius cut to 0.15 (the vertices shift by 0.27, the centre by 0), some random
    members violate and some do not, so the count depends on which members are drawn: the
    default seed 1 draws what --seed 1 draws, --seed 2 others."""
    doc = json.loads(small[3].read_text(encoding="utf-8"))
    doc["radius"] = 0.15
    p = tmp_path / "mid.json"
    p.write_text(json.dumps(doc), encoding="utf-8")

    def violations(*extra: str) -> int:
        rc, out, _ = _run(["spread", "--design", str(p), "--samples", "5000", "--json",
                           *extra], capsys)
        assert rc == 1
        return int(json.loads(out)["violations"])

    # 5,000 members: two different draws give the same count with a chance of about 1 %
    default, one, two = violations(), violations("--seed", "1"), violations("--seed", "2")
    assert 4 < default < 5004  # the 4 vertices and some of the 5,000
    assert default == one
    assert default != two


def test_spread_default_samples(small: tuple[int, str, str, Path],
                                capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(["spread", "--design", str(small[3]), "--json"], capsys)
    assert rc == 0
    assert json.loads(out)["members"] == 4 + 100_000


@pytest.mark.parametrize("given", [True, False], ids=["out_given", "default_out"])
def test_plots_writes_the_five_figures(small: tuple[int, str, str, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str],
                                       monkeypatch: pytest.MonkeyPatch, given: bool) -> None:
    from mavquad.plots import FIGURES

    monkeypatch.chdir(tmp_path)  # without --out the figures go to ./out
    folder = tmp_path / "f" if given else Path("out")
    rc, out, err = _run(["plots", "--design", str(small[3]),
                         *(["--out", str(folder)] if given else [])], capsys)
    assert rc == 0
    assert err == ""
    assert out.splitlines() == [f"wrote {folder / name}" for name in FIGURES]
    for name in FIGURES:
        assert (tmp_path / folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_main_reads_the_command_line(monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """``main()`` with no list reads ``sys.argv[1:]`` (as the console script calls it)."""
    monkeypatch.setattr(sys, "argv", ["mavquad", "audit", "--json"])
    assert cli.main() == 0
    assert {c["id"] for c in json.loads(capsys.readouterr().out)["claims"]} >= {
        "kharitonov_box_eq16", "fixed_gains_eq20"}


def test_bad_design_files_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.json"
    for cmd in ("spread", "plots"):
        rc, out, err = _run([cmd, "--design", str(missing)], capsys)
        assert rc == 2
        assert out == ""
        assert err == (f"mavquad {cmd}: error: {missing}: cannot read design: "
                       f"{os.strerror(2)}\n")


def test_audit_json_table_and_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = _run(["audit", "--json"], capsys)
    assert rc == 0
    assert err == ""
    doc = json.loads(out)
    assert doc["tool_version"] == importlib.metadata.version("mavquad")
    claims = {c["id"]: c for c in doc["claims"]}
    # (20): the roll axis alone, s^2 + b1 k2 s + b1 k1 with k1 = 0.005, k2 = 0.003
    roll = claims["fixed_gains_eq20"]["computed"]["roll_poles"]
    ref = np.sort(np.roots([1.0, B[0] * 0.003, B[0] * 0.005]).real)
    np.testing.assert_allclose(np.sort([p[0] for p in roll]), ref, rtol=1e-5)
    assert claims["fixed_gains_eq20"]["holds"] is False  # -2.0216 is right of -3
    # the table: one row per claim, the same claims in the same order
    rc, table, _ = _run(["audit"], capsys)
    assert rc == 0
    rows = table.splitlines()
    assert rows[0] == f"{'claim':<26}{'where':<26}{'holds':<7}detail"
    assert len(rows) == 1 + len(doc["claims"])
    for row, c in zip(rows[1:], doc["claims"], strict=True):
        assert row == f"{c['id']:<26}{c['where']:<26}{'yes' if c['holds'] else 'NO':<7}" \
                      f"{c['detail']}"
    # -o: the JSON written (whole, with a newline), the table printed and where it went
    target = tmp_path / "a" / "audit.json"
    rc, out, _ = _run(["audit", "-o", str(target)], capsys)
    assert rc == 0
    assert target.read_text(encoding="utf-8") == json.dumps(doc, indent=2) + "\n"
    assert out.splitlines()[:-1] == rows
    assert out.splitlines()[-1] == f"audit written to {target}"
    # --json with -o: the file, and the table on stdout (not the JSON twice)
    target.unlink()
    rc, out, _ = _run(["audit", "--json", "-o", str(target)], capsys)
    assert rc == 0
    assert json.loads(target.read_text(encoding="utf-8")) == doc
    assert out.splitlines()[-1] == f"audit written to {target}"
    assert out.splitlines()[0] == rows[0]


# --- the design report (``_print_design``) on documents no fast design gives ---------------

def _report(doc: dict, capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    rc = cli._print_design(doc)
    cap = capsys.readouterr()
    assert cap.err == ""
    return rc, cap.out.splitlines()


def test_a_failed_certificate_is_reported_as_failed_and_exits_1(
        small: tuple[int, str, str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """The small design's document with its certificate marked failed (the sampled check
    clean): the report says FAILED with the reason, claims nothing, and exits 1; the same
    document certified but with a sampled violation exits 1 as well, and clean exits 0."""
    doc = json.loads(small[3].read_text(encoding="utf-8"))
    cert = doc["certificate"]
    assert cert["passed"] is True
    assert cert["sampled"]["violations"] == 0
    assert _report(doc, capsys)[0] == 0
    failed = {**doc, "certificate": {**cert, "passed": False, "reason": "K2 fails at k5"}}
    rc, lines = _report(failed, capsys)
    assert rc == 1
    assert lines[8] == (f"certificate: FAILED K2 fails at k5 ({cert['segments']} boundary "
                        f"segments, {cert['vertices']} vertices)")
    assert lines[9] == ("not certified: the certificate failed, so the box is not guaranteed "
                        "to keep " + doc["certified"])
    assert not [ln for ln in lines if ln.startswith("certified")]
    violated = {**doc, "certificate": {**cert, "sampled": {**cert["sampled"], "violations": 2}}}
    rc, lines = _report(violated, capsys)
    assert rc == 1
    assert lines[9] == "certified: " + doc["certified"]
    assert lines[10].endswith("violations 2")


def test_a_nominal_gain_of_zero_has_no_relative_half_width(
        small: tuple[int, str, str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    """The half-width column is relative to the nominal gain; at a nominal of 0 it is
    undefined and printed as n/a (the other rows unchanged: (hi - lo) / 2 |g|)."""
    doc = json.loads(small[3].read_text(encoding="utf-8"))
    doc["gains"]["k5"] = 0.0
    doc["box"]["k5"] = [-0.001, 0.001]
    rc, lines = _report(doc, capsys)
    assert rc == 0
    assert lines[5] == f"k5   {0.0:>14.6g}{-0.001:>14.6g}{0.001:>14.6g}        n/a"
    lo, hi = doc["box"]["k6"]
    assert lines[6].split()[4] == f"{100 * (hi - lo) / (2 * doc['gains']['k6']):.2f}%"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (Linux)")
def test_a_full_disk_on_stdout_is_one_line_exit_1(monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """`mavquad audit > /dev/full`: the write fails with ENOSPC, an OSError naming no file:
    the error line gives the reason alone (no empty file name before it)."""
    import errno
    import io

    # unbuffered: every write reaches the device (and fails), nothing is left for close()
    with io.TextIOWrapper(open("/dev/full", "wb", buffering=0), encoding="utf-8",
                          write_through=True) as full:
        monkeypatch.setattr(sys, "stdout", full)
        rc = cli.main(["audit"])
        monkeypatch.undo()
    assert rc == 1
    assert capsys.readouterr().err == f"mavquad audit: error: {os.strerror(errno.ENOSPC)}\n"


def test_a_design_whose_certificate_fails_says_so_and_claims_nothing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """k1 = 1 fixed puts roll's poles near -3.4 +- 119i, where a 250 Hz hold moves them by
    tens of rad/s from the continuous equivalent: more than the 0.1 radius, so the disks
    tightened by that margin are empty and no box can be certified (4-5 s: the one failing
    design found; it reaches `run_design`'s FAILED progress line too)."""
    path = tmp_path / "d.json"
    rc, out, err = _run(["design", "--fix", "k1=1", "--samples", "0", "-o", str(path)], capsys)
    assert rc == 1, err
    lines = out.splitlines()
    [cert] = [ln for ln in lines if ln.startswith("certificate: ")]
    m = re.match(r"certificate: FAILED (the hold margin ([0-9.]+) rad/s \(the continuous "
                 r"equivalent against the exact sampled loop\) is not below the radius 0\.1: "
                 r"no box can be certified for these poles on this plant) \(\d+ boundary "
                 r"segments, \d+ vertices\)$", cert)
    assert m, cert
    assert float(m[2]) >= 0.1
    assert not [ln for ln in lines if ln.startswith("certified: ")]
    [claim] = [ln for ln in lines if ln.startswith("not certified: ")]
    assert "not guaranteed to keep retained poles within 0.1" in claim
    doc = json.loads(path.read_text(encoding="utf-8"))
    assert doc["certificate"]["passed"] is False
    assert doc["certificate"]["reason"] == m[1]
    # the progress line of run_design says the same, after "FAILED: "
    [said] = [ln for ln in err.splitlines() if ln.startswith("  certificate: ")]
    assert re.fullmatch(r"  certificate: FAILED: " + re.escape(m[1]) + r" \(\d+ boundary "
                        r"segments\)", said), said


def test_a_reader_that_goes_away_ends_quietly_with_141(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """`mavquad audit | head -1` in process: stdout is a pipe whose reader has closed, so the
    first write raises BrokenPipeError (Python ignores SIGPIPE). No error line, exit 141
    (128 + SIGPIPE), and stdout's descriptor now leads to /dev/null, so nothing left in its
    buffer fails again at exit."""
    import io

    r, w = os.pipe()
    os.close(r)
    with io.TextIOWrapper(open(w, "wb", buffering=0), encoding="utf-8",
                          write_through=True) as pipe:
        monkeypatch.setattr(sys, "stdout", pipe)
        rc = cli.main(["audit"])
        monkeypatch.undo()
        assert os.path.samestat(os.fstat(w), os.stat(os.devnull))
        pipe.write("after: goes to /dev/null\n")
    assert rc == 141 == 128 + signal.SIGPIPE
    assert capsys.readouterr().err == ""
