from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_bridge.params.files import ParamFile, ParamFileError, read_params, write_params

QGC = """# Onboard parameters for Vehicle 1
#
# Vehicle-Id Component-Id Name Value Type
1\t1\tMC_ROLL_P\t6.500000000000000000\t9
1\t1\tSIM_CTRL_HZ\t250\t6
"""


def test_reads_qgc_params(tmp_path: Path) -> None:
    p = tmp_path / "a.params"
    p.write_text(QGC)
    pf = read_params(p)
    assert pf.values == {"MC_ROLL_P": 6.5, "SIM_CTRL_HZ": 250.0}
    assert pf.types == {"MC_ROLL_P": 9, "SIM_CTRL_HZ": 6}
    assert pf.comments[0] == "Onboard parameters for Vehicle 1"


def test_reads_ardupilot_parm_both_separators(tmp_path: Path) -> None:
    p = tmp_path / "a.parm"
    p.write_text("# comment\nATC_ANG_RLL_P 4.5\nATC_RAT_RLL_P,0.135  # trailing\n\n")
    assert read_params(p).values == {"ATC_ANG_RLL_P": 4.5, "ATC_RAT_RLL_P": 0.135}


@pytest.mark.parametrize(("suffix", "text", "match"), [
    (".params", "1\t1\tA_VERY_LONG_PARAM_NAME\t1\t9\n", r":1: name .* longer than 16"),
    (".params", "1\t1\tMC_ROLL_P\t1\t9\n1\t1\tMC_ROLL_P\t2\t9\n", r":2: duplicate parameter"),
    (".params", "1\t1\tMC_ROLL_P\tabc\t9\n", r":1: value of MC_ROLL_P is not a number"),
    (".params", "1\t1\tMC_ROLL_P\t1\t42\n", r":1: unknown parameter type 42"),
    (".params", "1\t1\tMC_ROLL_P\t1\n", r":1: expected 'sysid compid NAME value type'"),
    (".params", "1\t1\tSIM_CTRL_HZ\t2.5\t6\n", r":1: SIM_CTRL_HZ has integer type"),
    (".parm", "# x\nATC_ANG_RLL_P nan\n", r":2: value of ATC_ANG_RLL_P is not finite"),
    (".parm", "JUSTANAME\n", r":1: expected 'NAME VALUE'"),
])
def test_errors_name_the_line(tmp_path: Path, suffix: str, text: str, match: str) -> None:
    p = tmp_path / f"bad{suffix}"
    p.write_text(text)
    with pytest.raises(ParamFileError, match=match):
        read_params(p)


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ParamFileError, match="unknown parameter file type '.txt'"):
        read_params(tmp_path / "x.txt")


f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=100, deadline=None)
@given(values=st.lists(f32, min_size=1, max_size=20), suffix=st.sampled_from([".params", ".parm"]))
def test_round_trip_is_exact_for_float32(tmp_path_factory: pytest.TempPathFactory,
                                         values: list[float], suffix: str) -> None:
    pf = ParamFile(comments=["mavquad design sha256: abc"])
    for i, v in enumerate(values):
        pf.values[f"P_{i}"] = v
        pf.types[f"P_{i}"] = 9
    path = tmp_path_factory.mktemp("rt") / f"x{suffix}"
    write_params(path, pf)
    back = read_params(path)
    for i, v in enumerate(values):
        assert struct.pack("<f", back.values[f"P_{i}"]) == struct.pack("<f", v)
    assert back.header_value("mavquad design sha256") == "abc"
