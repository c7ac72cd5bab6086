"""MAVLink parameter protocol client: read, set with verified echo, retry, roll back.

Written to the MAVLink parameter protocol so that it works against PX4 and ArduPilot too:
the parameter encoding is chosen from the heartbeat's autopilot field (PX4: bytewise, the
float field carries an integer's bytes; ArduPilot: C cast), every PARAM_SET is sent with the
type the vehicle reports, and float32 echoes are compared bytewise.
"""

from __future__ import annotations

import logging
import math
import struct
import time
from collections import deque
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavquad.design import LoadedDesign

from ..errors import InputError, LinkTimeout, VehicleRefused
from ..link.client import VehicleInfo, command, identify, wait_for
from ..link.flavors import Flavor
from ..link.streams import quiet_streams
from ..link.transport import Link, mavlink
from .files import ParamFile, format_of, write_params
from .ftp import DownloadedParams, download_ftp
from .gains import AXIS_NAMES
from .guard import check_against_design, range_problems
from .loopsettings import loop_mismatches

__all__ = ["read_param", "set_param", "download_all", "METHODS", "adaptive_timeout",
           "ParamOutcome", "UploadReport", "upload", "check_against_design",
           "rollback_path_for", "range_problems", "PX4_AUTOSAVE_S", "quiet_if_slow"]

#: Per request: how long to wait for the answer (s), and how often to ask. 20 tries of
#: 0.25 s ride out 30 % loss each way (a try fails with p = 0.51; twenty with p = 1.4e-6)
#: and declare a dead link after 5 s.
DEFAULT_TIMEOUT_S = 0.25
DEFAULT_RETRIES = 20
#: PX4 saves its parameters about 2-3 s after the last change (measured, v1.17.0 SITL).
PX4_AUTOSAVE_S = 3.5
#: PX4's autosave runs at most this long after a change (300 ms delay, one save per 2 s:
#: ``src/lib/parameters/autosave.cpp``), with a margin, s.
AUTOSAVE_WINDOW_S = 2.5
_INT_TYPES = {1, 2, 3, 4, 5, 6, 7, 8}
_log = logging.getLogger(__name__)
_INT_FMT = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def _decode(info: VehicleInfo, raw: float, ptype: int) -> float:
    if info.bytewise and ptype in _INT_FMT:
        return float(struct.unpack(_INT_FMT[ptype], struct.pack("<f", raw)[: struct.calcsize(
            _INT_FMT[ptype])])[0])
    return float(raw)


def _encode(info: VehicleInfo, value: float, ptype: int) -> float:
    if info.bytewise and ptype in _INT_FMT:
        raw = struct.pack(_INT_FMT[ptype], int(value)).ljust(4, b"\x00")
        return float(struct.unpack("<f", raw)[0])
    return float(value)


def _f32(v: float) -> bytes:
    return struct.pack("<f", v)


def _name_of(msg: Any) -> str:
    pid = msg.param_id
    return pid.rstrip("\x00") if isinstance(pid, str) else pid.decode().rstrip("\x00")


def _await_value(link: Link, name: str | None, index: int | None, timeout_s: float) -> Any:
    return wait_for(link, lambda m: m.get_type() == "PARAM_VALUE" and (
        (name is not None and _name_of(m) == name)
        or (index is not None and m.param_index == index)), timeout_s)


def read_param(link: Link, info: VehicleInfo, name: str,
               timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES
               ) -> tuple[float, int]:
    """Current (value, MAV_PARAM_TYPE) of a parameter, by name.

    Raises
    ------
    LinkTimeout
        No PARAM_VALUE after ``retries`` requests (or the vehicle has no such parameter).
    """
    for _ in range(retries):
        link.send(link.mav.param_request_read_encode(info.sysid, info.compid, name.encode(), -1))
        msg = _await_value(link, name, None, timeout_s)
        if msg is not None:
            if msg.param_index == 65535 and msg.param_value != msg.param_value:
                raise VehicleRefused(f"{name}: the vehicle has no such parameter", param=name)
            return _decode(info, msg.param_value, msg.param_type), int(msg.param_type)
    raise LinkTimeout(f"{name}: no answer to PARAM_REQUEST_READ after {retries} tries "
                      "(does the vehicle have this parameter?)")


def set_param(link: Link, info: VehicleInfo, name: str, value: float, ptype: int,
              timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES) -> float:
    """PARAM_SET and verify the echo (float32 bytewise); retried on timeout or mismatch.

    Returns the value the vehicle echoed.

    Raises
    ------
    VehicleRefused
        Every echo carried another value (the vehicle refused it).
    LinkTimeout
        No echo at all.
    """
    raw = _encode(info, value, ptype)
    echoed: Any = None
    for _ in range(retries):
        link.send(link.mav.param_set_encode(info.sysid, info.compid, name.encode(), raw, ptype))
        msg = _await_value(link, name, None, timeout_s)
        if msg is None:
            continue
        echoed = msg
        if _f32(msg.param_value) == _f32(raw):
            return _decode(info, msg.param_value, msg.param_type)
    if echoed is not None:
        got = _decode(info, echoed.param_value, echoed.param_type)
        raise VehicleRefused(f"{name}: vehicle kept {got:.9g}, refused {value:.9g}",
                             param=name)
    raise LinkTimeout(f"{name}: no PARAM_VALUE echo after {retries} tries")


#: How to download every parameter (:func:`download_all`).
METHODS = ("auto", "ftp", "list")
#: Tries of the MAVFTP open before ``auto`` falls back to PARAM_REQUEST_LIST on a silent
#: vehicle (an ArduPilot built without FTP): at the default 0.25 s per try, 1 s lost; a NAK,
#: or an ArduPilot that says "FTP disabled", falls back at once.
AUTO_FTP_OPEN_TRIES = 4


def download_all(link: Link, info: VehicleInfo, timeout_s: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES,
                 progress: Callable[[int, int], None] | None = None, *,
                 method: str = "auto", with_defaults: bool = False) -> DownloadedParams:
    """Every parameter of the vehicle: through MAVFTP where it serves ``@PARAM/param.pck``
    (:mod:`sitl_bridge.params.ftp`), else PARAM_REQUEST_LIST (then the gaps by index).

    ``method`` "auto" tries MAVFTP on an ArduPilot (PX4 serves no param.pck) and falls back
    to the list on a NAK, on silence after :data:`AUTO_FTP_OPEN_TRIES` tries, or on a file
    that does not decode (``fallback`` says why); "ftp" only MAVFTP (raising what it
    raises); "list" only PARAM_REQUEST_LIST. ``with_defaults`` asks MAVFTP for the defaults.

    Raises
    ------
    InputError
        An unknown ``method``.
    VehicleRefused, LinkTimeout
        "ftp": the vehicle refused it, or stopped answering; any method: no parameters came.
    """
    if method not in METHODS:
        raise InputError(f"method {method!r}: choose one of {', '.join(METHODS)}")
    fallback = ""
    if method == "ftp" or (method == "auto" and info.flavor == "ardupilot"):
        try:
            return download_ftp(link, info, with_defaults=with_defaults, timeout_s=timeout_s,
                                retries=retries, progress=progress,
                                open_tries=None if method == "ftp" else AUTO_FTP_OPEN_TRIES)
        except (VehicleRefused, LinkTimeout) as exc:
            if method == "ftp":
                raise
            fallback = str(exc)
            _log.info("%s; downloading with PARAM_REQUEST_LIST", fallback)
    pf = _download_list(link, info, timeout_s, retries, progress)
    return DownloadedParams(pf.values, pf.types, pf.comments, pf.sysid, pf.compid,
                            method="list", fallback=fallback)


#: PARAM_REQUEST_READs in flight at once while the gaps of a list are fetched: a slow link
#: (a radio whose buffer dropped most of a burst) answers a window in about one round trip,
#: where one request at a time costs a round trip each.
GAP_WINDOW = 8


def _fill_gaps(link: Link, info: VehicleInfo, values: dict[int, tuple[str, float, int]],
               count: int, timeout_s: float, retries: int,
               progress: Callable[[int, int], None] | None) -> None:
    """Fetch every index missing from ``values`` by PARAM_REQUEST_READ, :data:`GAP_WINDOW`
    requests in flight, each retried after ``timeout_s`` up to ``retries`` times."""
    queue = deque(i for i in range(count) if i not in values)
    tries = dict.fromkeys(queue, 0)
    pending: dict[int, float] = {}  # index -> when its request times out
    while queue or pending:
        now = time.monotonic()
        for idx, deadline in list(pending.items()):
            if deadline <= now:
                del pending[idx]
                if tries[idx] >= retries:
                    raise LinkTimeout(f"parameter index {idx} of {count}: no answer after "
                                      f"{retries} tries")
                queue.appendleft(idx)
        while queue and len(pending) < GAP_WINDOW:
            idx = queue.popleft()
            tries[idx] += 1
            link.send(link.mav.param_request_read_encode(info.sysid, info.compid, b"", idx))
            pending[idx] = time.monotonic() + timeout_s
        for msg, _ in link.recv(0.02):
            if msg.get_type() != "PARAM_VALUE" or msg.param_index == 65535:
                continue
            idx = int(msg.param_index)
            if idx in values or idx not in tries:
                continue
            values[idx] = (_name_of(msg), _decode(info, msg.param_value, msg.param_type),
                           int(msg.param_type))
            pending.pop(idx, None)
            if idx in queue:
                queue.remove(idx)
            if progress is not None:
                progress(len(values), count)


def _download_list(link: Link, info: VehicleInfo, timeout_s: float, retries: int,
                   progress: Callable[[int, int], None] | None) -> ParamFile:
    """Every parameter through PARAM_REQUEST_LIST, then the gaps by index."""
    values: dict[int, tuple[str, float, int]] = {}
    count: int | None = None
    asked = 0
    idle_deadline = 0.0
    while count is None or len(values) < count:
        if time.monotonic() >= idle_deadline:
            if count is not None or asked >= retries:
                break  # the stream went quiet: fetch the gaps one by one
            link.send(link.mav.param_request_list_encode(info.sysid, info.compid))
            asked += 1
            idle_deadline = time.monotonic() + max(timeout_s, 0.5)
        for msg, _ in link.recv(0.05):
            if msg.get_type() != "PARAM_VALUE" or msg.param_index == 65535:
                continue
            count = int(msg.param_count)
            values[int(msg.param_index)] = (_name_of(msg),
                                           _decode(info, msg.param_value, msg.param_type),
                                           int(msg.param_type))
            idle_deadline = time.monotonic() + timeout_s
            if progress is not None:
                progress(len(values), count)
    if count is None:
        raise LinkTimeout(f"no PARAM_VALUE in answer to {asked} PARAM_REQUEST_LIST")
    _fill_gaps(link, info, values, count, timeout_s, retries, progress)
    pf = ParamFile(sysid=info.sysid, compid=info.compid)
    for idx in sorted(values):
        name, value, ptype = values[idx]
        pf.values[name] = value
        pf.types[name] = ptype
    return pf


@dataclass
class ParamOutcome:
    """What happened to one parameter.

    Attributes
    ----------
    name : str
        The parameter.
    old, new, final : float or None
        Its value before the upload, the one asked for, the one it holds now (the stack's
        units; None: unknown).
    state : str
        "unchanged", "set", "refused", "restored", "restore-failed", "mismatch" or
        "unknown" (the link died before the answer).
    """

    name: str
    old: float | None
    new: float
    final: float | None = None
    state: str = "pending"  # unchanged, set, refused, restored, restore-failed, unknown


@dataclass
class UploadReport:
    """The result of :func:`upload`, per parameter.

    Attributes
    ----------
    ok : bool
        Every value set and verified.
    outcomes : list of ParamOutcome
        One per parameter of the upload, in file order.
    rollback_path : pathlib.Path or None
        Where the old values were saved (None: refused before reading them).
    message : str
        One line: what happened.
    failure_kind : str
        "refused" (by the vehicle or the guard), "link", "mismatch"; "" when ok.
    """

    ok: bool
    outcomes: list[ParamOutcome] = field(default_factory=list)
    rollback_path: Path | None = None
    message: str = ""
    #: why it failed: "refused" (by the vehicle or the check), "link", "mismatch"; "" if ok
    failure_kind: str = ""

    def table(self) -> str:
        """A fixed-width table for the terminal."""
        rows = [f"{'parameter':<17}{'old':>14}{'new':>14}{'now':>14}  state"]
        for o in self.outcomes:
            def f(v: float | None) -> str:
                return "?" if v is None else f"{v:.7g}"
            rows.append(f"{o.name:<17}{f(o.old):>14}{f(o.new):>14}{f(o.final):>14}  {o.state}")
        return "\n".join(rows)


def adaptive_timeout(round_trip_s: float, timeout_s: float, retries: int
                     ) -> tuple[float, int]:
    """Per-try wait and tries for a link whose fastest answer took ``round_trip_s``.

    Four round trips (at least 50 ms, at most ``timeout_s``) per try, and as many tries as
    keep ``timeout_s * retries``, the time after which the link is declared dead.

    >>> adaptive_timeout(0.04, 0.25, 20)
    (0.16, 31)
    >>> adaptive_timeout(0.001, 0.25, 20)
    (0.05, 100)
    >>> adaptive_timeout(0.3, 0.25, 20)
    (0.25, 20)
    """
    per_try = min(timeout_s, max(0.05, 4.0 * round_trip_s))
    return per_try, max(retries, int(round(timeout_s * retries / per_try)))


def _mapping_names(flavor: Flavor) -> list[str]:
    names = []
    for angle, prefix in AXIS_NAMES[flavor]:
        names += [angle, prefix + "P"] + ([prefix + "K"] if flavor == "px4" else [])
    return names


def _refuse_all(report: UploadReport, message: str) -> UploadReport:
    for o in report.outcomes:
        o.state, o.final = "unchanged", o.old
    report.message = message
    report.failure_kind = "refused"
    return report


def _persist(link: Link, info: VehicleInfo, timeout_s: float, retries: int,
             say: Callable[[str], None]) -> str:
    """Make a PX4 keep what was set: ask it to save; failing that, wait out its autosave."""
    try:
        command(link, info, mavlink.MAV_CMD_PREFLIGHT_STORAGE, [1.0], timeout_s,
                max(3, retries // 4))
        # PX4 accepts before its worker saves (written within ~10 ms here: measured on the
        # v1.17.0 SITL), and its autosave rewrites the file in place 0.3-2 s after the last
        # change (src/lib/parameters/autosave.cpp): a power cycle during that rewrite loses it
        return (f"saved by the vehicle (MAV_CMD_PREFLIGHT_STORAGE; allow it "
                f"{AUTOSAVE_WINDOW_S:g} s before a power cycle)")
    except (VehicleRefused, LinkTimeout) as exc:
        say(f"the vehicle did not confirm a save ({exc}); waiting {PX4_AUTOSAVE_S:g} s for "
            "PX4's own save after the last change")
        time.sleep(PX4_AUTOSAVE_S)
        return f"left {PX4_AUTOSAVE_S:g} s for PX4's autosave"


def upload(link: Link, pf: ParamFile, *, design: LoadedDesign | None, force: bool = False,
           allow_out_of_range: bool = False,
           timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES,
           rollback_path: Path,
           heartbeat_timeout_s: float = 5.0,
           progress: Callable[[str], None] | None = None) -> UploadReport:
    """Upload a parameter file: read back-up, check, set and verify, re-read, roll back on failure.

    Nothing is sent to the vehicle before the rollback copy is saved and every check passed:
    every value finite (always), inside the stack's documented range (unless
    ``allow_out_of_range``), every name on the vehicle's parameter list, and with a design
    the gains inside its certified box and the vehicle's loop settings the ones the design
    assumed (:mod:`sitl_bridge.params.loopsettings`; both unless ``force``). On PX4 the upload ends
    once the vehicle saved the values (MAV_CMD_PREFLIGHT_STORAGE, or its own save 2-3 s after
    the last change).

    On a serial link the vehicle's streams are quieted meanwhile (:func:`quiet_if_slow`).
    The phases, each its own function: :func:`_preflight` (what can be refused from the file
    and the vehicle's list alone), :func:`_read_current` (the values it replaces, and the
    link's round trip), the rollback copy, :func:`_design_problems`, :func:`_set_and_verify`
    and, on failure, :func:`_roll_back`.
    """
    say = progress or (lambda _m: None)
    names = list(pf.values)
    bad = [f"{n} = {v} is not finite" for n, v in pf.values.items() if not math.isfinite(v)]
    if bad:  # no vehicle refuses these (PX4 takes NaN and inf, then cannot save): we do
        return _refuse_all(UploadReport(False, [ParamOutcome(n, None, pf.values[n])
                                                for n in names]),
                           "refused before sending anything: " + "; ".join(bad))
    with quiet_if_slow(link, timeout_s, retries, say):
        info = identify(link, heartbeat_timeout_s)
        say(f"vehicle {info.sysid}/{info.compid}: {info.flavor}, "
            f"{'bytewise' if info.bytewise else 'C-cast'} parameter encoding")
        return _upload(link, info, pf, design, force, allow_out_of_range, timeout_s, retries,
                       rollback_path, say)


def quiet_if_slow(link: Link, timeout_s: float = DEFAULT_TIMEOUT_S,
                  retries: int = DEFAULT_RETRIES, say: Callable[[str], None] = lambda _m: None
                  ) -> AbstractContextManager[object]:
    """On a serial link (a radio: a few kB/s, shared with the vehicle's streams), the
    vehicle's streams quieted for the parameter work and restored after it
    (:func:`~sitl_bridge.link.streams.quiet_streams`, before the heartbeat is waited for:
    a flooded radio drops most heartbeats); elsewhere nothing."""
    if link.endpoint.kind != "serial":
        return nullcontext()
    return quiet_streams(link, None, timeout_s=timeout_s, retries=retries, say=say)


def _upload(link: Link, info: VehicleInfo, pf: ParamFile, design: LoadedDesign | None,
            force: bool, allow_out_of_range: bool, timeout_s: float, retries: int,
            rollback_path: Path, say: Callable[[str], None]) -> UploadReport:
    """:func:`upload` once the vehicle is known (and its streams quieted on a slow link)."""
    names = list(pf.values)
    pre = _preflight(link, info, pf, allow_out_of_range, timeout_s, retries, say)
    if isinstance(pre, UploadReport):
        return pre
    listed = pre
    extra = [n for n in _mapping_names(info.flavor) if n not in pf.values]
    current, timeout_s, retries = _read_current(link, info, names, extra, timeout_s, retries,
                                                say)
    _save_backup(rollback_path, info, names, current)
    say(f"rollback copy saved to {rollback_path}")
    report = UploadReport(False, [ParamOutcome(n, current[n][0], pf.values[n]) for n in names],
                          rollback_path)
    problems = _design_problems(pf, design, info, current, listed.values)
    if problems is None and not force:
        return _refuse_all(report, "refused before sending anything: no design to check the "
                           "gains against (pass --design design.json, or --force)")
    if problems and not force:
        return _refuse_all(report, "refused before sending anything: "
                           + "; ".join(problems) + " (use --force to upload anyway)")
    if problems:
        say("warning (--force): " + "; ".join(problems))
    failure = _set_and_verify(link, info, report, current, timeout_s, retries, say)
    if not failure:
        report.ok = True
        report.message = f"{len(names)} parameters set and verified"
        if info.flavor == "px4":
            report.message += "; " + _persist(link, info, timeout_s, retries, say)
        return report
    say(f"upload failed ({failure}); restoring the rollback copy")
    _roll_back(link, info, report, current, failure, timeout_s, retries, say)
    return report


def _preflight(link: Link, info: VehicleInfo, pf: ParamFile, allow_out_of_range: bool,
               timeout_s: float, retries: int, say: Callable[[str], None]
               ) -> UploadReport | DownloadedParams:
    """The checks that need only the file and the vehicle's list: every value inside the
    stack's documented range, every name on the list. Returns the refusal (nothing sent),
    or the vehicle's full list."""
    names = list(pf.values)
    out_of_range = range_problems(pf.values, info.flavor)
    if out_of_range and not allow_out_of_range:
        return _refuse_all(UploadReport(False, [ParamOutcome(n, None, pf.values[n])
                                                for n in names]),
                           "refused before sending anything: " + "; ".join(out_of_range)
                           + " (the vehicle would accept it; use --allow-out-of-range to "
                           "upload anyway)")
    if out_of_range:
        say("warning (--allow-out-of-range): " + "; ".join(out_of_range))
    listed = download_all(link, info, timeout_s, retries)  # MAVFTP where the vehicle has it
    unknown = [n for n in names if n not in listed.values]
    if unknown:
        return _refuse_all(UploadReport(False, [ParamOutcome(n, listed.values.get(n),
                                                             pf.values[n]) for n in names]),
                           f"refused before sending anything: the vehicle has no parameter "
                           f"{', '.join(unknown)} (its list has {len(listed.values)})")
    how = ("MAVFTP @PARAM/param.pck" if listed.method == "ftp" else "PARAM_REQUEST_LIST")
    say(f"every name is on the vehicle's list of {len(listed.values)} parameters ({how})")
    return listed


def _read_current(link: Link, info: VehicleInfo, names: list[str], extra: list[str],
                  timeout_s: float, retries: int, say: Callable[[str], None]
                  ) -> tuple[dict[str, tuple[float, int]], float, int]:
    """The current (value, type) of every name to set and of the ``extra`` names the design
    check needs (those may be absent), and the per-try wait and tries the link's measured
    round trip allows (:func:`adaptive_timeout`)."""
    current: dict[str, tuple[float, int]] = {}
    fastest = timeout_s
    base_timeout_s, base_retries = timeout_s, retries
    for n in names + extra:
        t0 = time.monotonic()
        try:
            current[n] = read_param(link, info, n, timeout_s, retries)
        except VehicleRefused:
            if n not in extra:
                raise
        # wait per try a few round trips (not the full timeout: a lossy link then costs
        # retries, not seconds), keeping the time before a link is declared dead
        fastest = min(fastest, time.monotonic() - t0)
        timeout_s, retries = adaptive_timeout(fastest, base_timeout_s, base_retries)
    say(f"read {len(current)} current values (round trip {fastest * 1000:.0f} ms: "
        f"{timeout_s * 1000:.0f} ms per try, up to {retries} tries)")
    return current, timeout_s, retries


def _save_backup(path: Path, info: VehicleInfo, names: list[str],
                 current: dict[str, tuple[float, int]]) -> None:
    """Write the rollback copy: the values the upload replaces, with their types."""
    backup = ParamFile(sysid=info.sysid, compid=info.compid,
                       comments=[f"rollback copy written by sitl-bridge before uploading "
                                 f"{len(names)} parameters", f"vehicle: {info.flavor} "
                                 f"sysid {info.sysid} compid {info.compid}",
                                 f"time: {time.strftime('%Y-%m-%dT%H:%M:%S')}"])
    for n in names:
        backup.values[n], backup.types[n] = current[n]
    write_params(path, backup)


def _design_problems(pf: ParamFile, design: LoadedDesign | None, info: VehicleInfo,
                     current: dict[str, tuple[float, int]], listed: dict[str, float]
                     ) -> list[str] | None:
    """What the design says against the vehicle after the upload (the gains outside its
    certified box, the loop settings it did not assume); None: no design, or the vehicle
    lacks a name the check needs."""
    merged = {n: v for n, (v, _t) in current.items()}
    merged.update(pf.values)
    if design is None or not all(n in merged for n in _mapping_names(info.flavor)):
        return None
    problems = check_against_design(merged, design, info.flavor)
    # the loop the design assumed: what this upload does not set must already be so
    loop = loop_mismatches(listed, info.flavor, pf.values, design.stack_loop)
    if loop:
        problems.append("the vehicle's loop is not the one the design assumed: "
                        + "; ".join(loop))
    return problems


def _set_and_verify(link: Link, info: VehicleInfo, report: UploadReport,
                    current: dict[str, tuple[float, int]], timeout_s: float, retries: int,
                    say: Callable[[str], None]) -> str:
    """Set every value (echo verified), then re-read every one; returns the failure ("" if
    none), with ``report``'s outcomes and ``failure_kind`` updated."""
    for o in report.outcomes:
        ptype = current[o.name][1]
        try:
            o.final = set_param(link, info, o.name, o.new, ptype, timeout_s, retries)
            o.state = "set"
            say(f"{o.name} set to {o.final:.9g}")
        except VehicleRefused as exc:
            o.state, o.final = "refused", o.old
            report.failure_kind = "refused"
            return str(exc)
        except LinkTimeout as exc:
            o.state = "unknown"
            report.failure_kind = "link"
            return str(exc)
    for o in report.outcomes:
        try:
            value, _t = read_param(link, info, o.name, timeout_s, retries)
        except (LinkTimeout, VehicleRefused) as exc:
            report.failure_kind = "link" if isinstance(exc, LinkTimeout) else "refused"
            o.state = "unknown"
            return f"verification read of {o.name} failed: {exc}"
        o.final = value
        ptype = current[o.name][1]
        if _f32(_encode(info, value, ptype)) != _f32(_encode(info, o.new, ptype)):
            report.failure_kind = "mismatch"
            o.state = "mismatch"
            return f"{o.name}: re-read {value:.9g}, expected {o.new:.9g}"
    return ""


def _roll_back(link: Link, info: VehicleInfo, report: UploadReport,
               current: dict[str, tuple[float, int]], failure: str, timeout_s: float,
               retries: int, say: Callable[[str], None]) -> None:
    """Put back every value the failed upload changed (or may have), and say in
    ``report.message`` what the vehicle holds now and how to finish a restore that could
    not complete."""
    restore_ok = True
    link_dead = False
    for o in report.outcomes:
        if o.state in ("pending",):
            o.state, o.final = "unchanged", o.old
            continue
        if o.state == "refused":
            continue
        if link_dead:  # no use waiting out every parameter on a dead link
            o.state = "restore-failed" if o.state != "unknown" else "unknown"
            continue
        try:
            assert o.old is not None
            o.final = set_param(link, info, o.name, o.old, current[o.name][1], timeout_s, retries)
            o.state = "restored"
            say(f"{o.name} restored to {o.final:.9g}")
        except (VehicleRefused, LinkTimeout) as exc:
            o.state = "restore-failed" if o.state != "unknown" else "unknown"
            restore_ok = False
            link_dead = isinstance(exc, LinkTimeout)
    if restore_ok:
        report.message = f"upload failed and the old values were restored and verified: {failure}"
        return
    held = {"unchanged": "old", "restored": "old", "refused": "old",
            "restore-failed": "NEW (set, not restored)", "unknown": "old or new (unknown)"}
    odd = [f"{o.name}: {held.get(o.state, o.state)}" for o in report.outcomes
           if held.get(o.state) != "old"]
    n_old = len(report.outcomes) - len(odd)
    where = "; ".join(odd + ([f"the other {n_old}: old"] if n_old else []))
    report.message = (f"upload failed and the restore did not complete: {failure}. "
                      f"On the vehicle now: {where}. When the link is back, restore every "
                      f"one of them with: sitl-bridge params upload {report.rollback_path} "
                      f"--connect URL --force")


def rollback_path_for(path: Path) -> Path:
    """Where the rollback copy of an upload of ``path`` goes (same format, beside it)."""
    kind = format_of(path)
    return path.with_name(f"{path.stem}.rollback.{kind}")
