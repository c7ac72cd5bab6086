"""Parameter files: QGroundControl ``.params`` and ArduPilot ``.parm``, read and write.

``.params`` (QGroundControl): ``#`` header comments, then one tab-separated line per
parameter, ``sysid compid NAME value type`` (type: MAV_PARAM_TYPE, 9 = REAL32, 6 = INT32).
``.parm`` (ArduPilot, Mission Planner, MAVProxy): ``NAME VALUE`` or ``NAME,VALUE``, ``#``
comments. Values are written with 9 significant digits, which round-trips every float32
exactly. Files we write carry the design's identity in their header comments.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ParamFileError
from ..link.flavors import REAL32
from .definitions import as_float32

__all__ = ["ParamFileError", "ParamFile", "read_params", "write_params", "format_of",
           "MAX_NAME_LEN"]

MAX_NAME_LEN = 16
#: MAV_PARAM_TYPE values a .params file may carry (UINT8 .. REAL64).
_TYPES = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10}
_INT_TYPES = {1, 2, 3, 4, 5, 6, 7, 8}
_NAME_RE = re.compile(r"^[A-Za-z0-9_]+$")


@dataclass
class ParamFile:
    """Parameters in file order, with their MAVLink types and header comments.

    Attributes
    ----------
    values : dict of str to float
        Name -> value, in the stack's units (rate gains per rad/s, angle gains 1/s).
    types : dict of str to int
        Name -> MAV_PARAM_TYPE (9 float32, 6 int32...).
    comments : list of str
        Header lines (without the ``#``).
    sysid, compid : int
        The vehicle's MAVLink ids the file is for.
    """

    values: dict[str, float] = field(default_factory=dict)
    types: dict[str, int] = field(default_factory=dict)
    comments: list[str] = field(default_factory=list)
    sysid: int = 1
    compid: int = 1

    def header_value(self, key: str) -> str | None:
        """The value of a ``# key: value`` header comment, if present."""
        for c in self.comments:
            k, sep, v = c.partition(":")
            if sep and k.strip().lower() == key.lower():
                return v.strip()
        return None


def format_of(path: str | Path) -> str:
    """``"params"`` (QGroundControl) or ``"parm"`` (ArduPilot) from the file name."""
    suffix = Path(path).suffix.lower()
    if suffix == ".params":
        return "params"
    if suffix in (".parm", ".param"):
        return "parm"
    raise ParamFileError(f"{path}: unknown parameter file type {suffix!r}; use .params "
                         "(QGroundControl) or .parm (ArduPilot)")


def _number(text: str, where: str, name: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ParamFileError(f"{where}: value of {name} is not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ParamFileError(f"{where}: value of {name} is not finite: {text!r}")
    return v


def _check_name(name: str, where: str, seen: dict[str, float]) -> None:
    if len(name) > MAX_NAME_LEN:
        raise ParamFileError(f"{where}: name {name!r} is longer than {MAX_NAME_LEN} characters")
    if not _NAME_RE.match(name):
        raise ParamFileError(f"{where}: name {name!r} has characters other than A-Z, 0-9, _")
    if name in seen:
        raise ParamFileError(f"{where}: duplicate parameter {name}")


def read_params(path: str | Path) -> ParamFile:
    """Read a ``.params`` or ``.parm`` file (format from its suffix)."""
    p = Path(path)
    kind = format_of(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParamFileError(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ParamFileError(f"{p}: not a text file") from None
    pf = ParamFile()
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        where = f"{p}:{n}"
        if not line:
            continue
        if line.startswith("#"):
            pf.comments.append(line[1:].strip())
            continue
        if kind == "params":
            parts = line.split("\t") if "\t" in line else line.split()
            if len(parts) != 5:
                raise ParamFileError(f"{where}: expected 'sysid compid NAME value type' "
                                     f"(5 fields), got {len(parts)}")
            sysid, compid, name, value_txt, type_txt = (s.strip() for s in parts)
            _check_name(name, where, pf.values)
            try:
                ptype = int(type_txt)
                pf.sysid, pf.compid = int(sysid), int(compid)
            except ValueError:
                raise ParamFileError(f"{where}: sysid, compid and type must be integers") from None
            if ptype not in _TYPES:
                raise ParamFileError(f"{where}: unknown parameter type {ptype} for {name}")
            value = _number(value_txt, where, name)
            if ptype in _INT_TYPES and value != int(value):
                raise ParamFileError(f"{where}: {name} has integer type {ptype} but value "
                                     f"{value_txt}")
        else:
            parts = [s for s in re.split(r"[,\s]+", line.split("#", 1)[0].strip()) if s]
            if len(parts) != 2:
                raise ParamFileError(f"{where}: expected 'NAME VALUE' or 'NAME,VALUE'")
            name, value_txt = parts
            _check_name(name, where, pf.values)
            value = _number(value_txt, where, name)
            ptype = REAL32
        pf.values[name] = value
        pf.types[name] = ptype
    return pf


def _fmt(value: float, ptype: int) -> str:
    if ptype in _INT_TYPES:
        return str(int(value))
    return format(as_float32(value) if ptype == REAL32 else value, ".9g" if ptype == REAL32
                  else ".17g")


def write_params(path: str | Path, pf: ParamFile) -> None:
    """Write ``pf`` to a ``.params`` or ``.parm`` file, atomically (whole or not at all)."""
    p = Path(path)
    kind = format_of(p)
    lines = [f"# {c}" if c else "#" for c in pf.comments]
    if kind == "params":
        lines.append("# Vehicle-Id Component-Id Name Value Type")
        for name, value in pf.values.items():
            t = pf.types.get(name, REAL32)
            lines.append(f"{pf.sysid}\t{pf.compid}\t{name}\t{_fmt(value, t)}\t{t}")
    else:
        for name, value in pf.values.items():
            t = pf.types.get(name, REAL32)
            lines.append(f"{name:<16} {_fmt(value, t)}")
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

