"""``sitl-bridge autopilot``: a design flown by a real PX4 or ArduPilot, recorded and checked.

Start the stack in a fresh cwd, give it the airframe, upload the design's parameters (the
verified upload, with its rollback copy), fly the check manoeuvre, record our MCAP, collect
the autopilot's own log, run the pole check and write ``DIR/summary.json``. Every process
started is stopped, also on failure and on Ctrl-C.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mavquad.design import LoadedDesign, design_hash

from ..check.cascadecheck import check_axes, overall
from ..check.stackloops import FILTER_PARAMS, loop_models, stack_loops
from ..errors import LinkError, LinkTimeout, VehicleRefused
from ..link.client import VehicleInfo, identify
from ..link.flavors import REAL32, Flavor
from ..link.transport import Link, open_link
from ..params.files import ParamFile, write_params
from ..params.gains import AXIS_NAMES, export_paramfile, params_to_k
from ..params.upload import read_param, upload
from ..record.writer import Recorder
from ..version import __version__
from .authority import ardupilot_authority, px4_authority
from .flight import STACK_DOUBLETS, fly_check, save_flight_data, set_params
from .launch import StackError, sitl_dir
from .px4 import SAVE_TIMEOUT_S

__all__ = ["run_autopilot", "EXIT_CODES", "read_back"]

#: As check-log: 0 PASS, 1 FAIL, 3 INCONCLUSIVE (2: unusable input, raised before).
EXIT_CODES = {"PASS": 0, "FAIL": 1, "INCONCLUSIVE": 3}


class _Stack(Protocol):
    cwd: Path

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def logs(self) -> list[Path]: ...
    @property
    def url(self) -> str: ...


def _make_stack(stack: Flavor, sitl: Path, design: LoadedDesign, stock: bool = False
                ) -> tuple[_Stack, dict[str, float]]:
    if stack == "px4":
        from .px4 import Px4Sitl, stack_params, stock_params
        return Px4Sitl(sitl), (stock_params if stock else stack_params)(design.airframe)
    from .ardupilot import ArduPilotSitl
    ap = ArduPilotSitl(sitl, design.airframe)
    return ap, ap.runtime_params()


class _Connected:
    """A vehicle someone else started (``autopilot --connect``): nothing to start, stop or
    restart here, and no log of its own to copy (the verdict then comes from the MAVLink
    record of the flight)."""

    def __init__(self, url: str) -> None:
        self._url = url
        self.cwd = Path(tempfile.mkdtemp(prefix="mavquad-connected-"))

    def start(self) -> None:
        """Nothing to start: the vehicle runs."""

    def stop(self) -> None:
        """Nothing to stop: the vehicle is not ours."""

    def logs(self) -> list[Path]:
        """None: its logs stay on the vehicle."""
        return []

    @property
    def url(self) -> str:
        return self._url


def _connect(url: str, timeout_s: float, stop: Callable[[], bool],
             link_options: dict[str, Any] | None = None, retry: bool = True
             ) -> tuple[Link, VehicleInfo]:
    """Open the link and find the vehicle, retrying while a just-started stack resets or
    refuses connections (``retry``; a vehicle someone else started is tried once)."""
    deadline = time.monotonic() + timeout_s
    while True:
        link = None
        try:
            link = open_link(url, **(link_options or {}))
            return link, identify(link, 10.0)
        except (OSError, LinkError, LinkTimeout) as exc:
            if link is not None:
                link.close()
            if not retry and isinstance(exc, (LinkError, LinkTimeout)):
                raise
            if time.monotonic() > deadline or stop():
                raise StackError(f"no vehicle on {url} within {timeout_s:g} s: {exc}") from None
            time.sleep(1.0)


def _read_filters(link: Link, info: VehicleInfo, stack: Flavor) -> dict[str, float]:
    out = {}
    for name in FILTER_PARAMS[stack]:
        try:
            out[name] = float(read_param(link, info, name)[0])
        except (LinkTimeout, VehicleRefused):
            continue  # a build without it: the model leaves that filter out (said)
    return out


def read_back(link: Link, info: VehicleInfo, values: dict[str, float],
              say: Callable[[str], None] = lambda _m: None) -> None:
    """Read every value back from the vehicle; refuse to fly on any mismatch.

    After a restart a stack reloads its saved parameters: one that had not written them
    flies its defaults (seen once on PX4: ``MC_ROLL_P`` 4 and ``MC_ROLLRATE_P`` 0.15 in the
    log, after an upload "saved by the vehicle"), and a check of that flight judges the
    defaults as the design.

    Raises
    ------
    StackError
        A value differs from the one uploaded (beyond float32 rounding) or cannot be read;
        the message names each one.
    """
    wrong = []
    for name, want in values.items():
        try:
            got = float(read_param(link, info, name)[0])
        except (LinkTimeout, VehicleRefused) as exc:
            wrong.append(f"{name} unreadable ({exc})")
            continue
        if not abs(got - want) <= 1e-6 * max(1.0, abs(want)):
            wrong.append(f"{name} = {got:.7g} (uploaded {want:.7g})")
    if wrong:
        raise StackError(f"refusing to fly what was not read back: the vehicle has "
                         f"{'; '.join(wrong)}")
    say(f"read back all {len(values)} uploaded parameters: as uploaded")


def _check_own_log(path: Path, design: LoadedDesign, say: Callable[[str], None],
                   overrides: dict[str, float] | None = None) -> Any:
    """``check-log``'s check of the autopilot's own log, or None when it cannot be read."""
    from ..check.poles import LogError
    from ..logs.convert import load_flight_log
    from ..logs.realcheck import check_real_log

    say(f"checking the autopilot's own log {path.name}")
    try:
        log, facts = load_flight_log(path)
        if facts is None:
            return None
        return check_real_log(log, facts, design, None, overrides)
    except LogError as exc:
        say(f"its log could not be checked: {exc}")
        return None


def run_autopilot(stack: Flavor, design: LoadedDesign, out: Path, *, sitl: str | None = None,
                  rate_p_scale: float = 1.0, overrides: dict[str, float] | None = None,
                  connect: str | None = None, link_options: dict[str, Any] | None = None,
                  stock: bool = False, stop: Callable[[], bool] = lambda: False,
                  say: Callable[[str], None] = lambda _m: None) -> tuple[str, dict[str, Any]]:
    """Fly ``design`` on ``stack``; returns the verdict and the summary written to
    ``out/summary.json``. ``rate_p_scale`` scales every uploaded rate P (and so the flown
    K): a deliberately mistuned vehicle, to see the check FAIL. ``overrides`` replace or add
    uploaded parameters (part of the loop the check predicts). ``connect`` flies a vehicle
    already running at that URL (a SITL started elsewhere; a serial port, with
    ``link_options`` ``baud`` / ``rtscts``) instead of starting one: it is armed and flies
    the check manoeuvre; its physics and logging are left as they are, and a PX4 is not
    restarted (so the verdict comes from the MAVLink record). ``stock`` starts the stack
    with its stock parameters and uploads only the export (PX4: plus the design's airframe
    through ``SIH_*`` where it is not SIH's own quad; no logging profile, so no restart).

    The phases: the parameter file (:func:`_parameters`), start, upload, read back and fly
    (:func:`_upload_and_fly`), keep the stack's logs (:func:`_keep_logs`), check
    (:func:`_decide`)."""
    root = None if connect is not None else sitl_dir(sitl)  # absent: said before any file
    out.mkdir(parents=True, exist_ok=True)
    pf, issues, model_values, params_path = _parameters(stack, design, out, rate_p_scale,
                                                        overrides)
    sp: _Stack
    extra: dict[str, float]
    if connect is not None:
        where, sp, extra = connect, _Connected(connect), {}
    else:
        assert root is not None
        sp, extra = _make_stack(stack, root, design, stock)
        where = str(root)
    authority = (px4_authority if stack == "px4" else ardupilot_authority)(design.airframe)
    summary: dict[str, Any] = {"stack": stack, "design_sha256": design_hash(design.doc),
                               "sitl": where, "authority": authority.describe(),
                               "configuration": "stock" if stock else "configured",
                               "range_issues": [str(i) for i in issues]}
    flown = False
    try:
        # a mistuned rate P or a --param is flown on purpose: the design's guard would
        # refuse exactly that
        data = _upload_and_fly(sp, stack, design, pf, extra, model_values, params_path,
                               out, where, rate_p_scale, summary, stop, say,
                               link_options, force=rate_p_scale != 1.0 or bool(overrides))
        flown = True
    finally:
        sp.stop()
        if not flown:  # interrupted or failed: nothing of the stack's cwd is kept
            shutil.rmtree(sp.cwd, ignore_errors=True)
    copied = _keep_logs(sp, out)
    summary["autopilot_logs"] = copied
    verdict = _decide(stack, design, data, pf, extra, model_values, copied, overrides,
                      summary, say)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return verdict, summary


def _parameters(stack: Flavor, design: LoadedDesign, out: Path, rate_p_scale: float,
                overrides: dict[str, float] | None
                ) -> tuple[ParamFile, list[Any], dict[str, float], Path]:
    """The export to upload (with ``overrides``, rate P scaled), written beside the flight;
    its range issues, and the values the loop is configured to be (before mistuning)."""
    pf, issues = export_paramfile(design, stack, __version__)
    for name, value in (overrides or {}).items():
        pf.values[name] = value
        pf.types.setdefault(name, REAL32)
    model_values = dict(pf.values)  # what the loop is configured to be (before mistuning)
    if rate_p_scale != 1.0:
        for _angle, prefix in AXIS_NAMES[stack]:
            pf.values[prefix + "P"] *= rate_p_scale
        pf.comments.append(f"rate P scaled by {rate_p_scale:g} (deliberately mistuned)")
    params_path = out / ("design.params" if stack == "px4" else "design.parm")
    write_params(params_path, pf)
    return pf, list(issues), model_values, params_path


def _upload_and_fly(sp: _Stack, stack: Flavor, design: LoadedDesign, pf: ParamFile,
                    extra: dict[str, float], model_values: dict[str, float], params_path: Path,
                    out: Path, where: str, rate_p_scale: float, summary: dict[str, Any],
                    stop: Callable[[], bool], say: Callable[[str], None],
                    link_options: dict[str, Any] | None = None, force: bool = False) -> Any:
    """Start the stack, upload (``force``: past the design's guard), (PX4) restart once
    saved, read every value back, fly the check manoeuvre recorded; returns the flight data.
    ``summary`` and ``model_values`` grow."""
    link: Link | None = None
    t0 = time.monotonic()
    try:
        connected = isinstance(sp, _Connected)
        if connected:
            say(f"connecting to the {stack} vehicle on {sp.url} (it will be armed and fly)")
        else:
            say(f"starting {stack} in {sp.cwd}")
            sp.start()
            say(f"{stack} up after {time.monotonic() - t0:.1f} s; connecting on {sp.url}")
        link, info = _connect(sp.url, 60.0, stop, link_options, retry=not connected)
        if info.flavor != stack:
            raise StackError(f"the vehicle on {sp.url} is {info.flavor}, not {stack}: give "
                             f"--stack {info.flavor}")
        set_params(link, info, extra, say)
        upload_started = time.time()
        rep = upload(link, pf, design=design, force=force,
                     allow_out_of_range=True,
                     rollback_path=out / f"rollback{params_path.suffix}",
                     progress=lambda m: say("upload: " + m))
        uploaded_at = time.time()
        if not rep.ok:
            raise StackError(f"parameter upload failed: {rep.message}")
        summary["upload"] = rep.message
        filters = _read_filters(link, info, stack)
        summary["filters"] = filters
        model_values.update(filters)
        if stack == "px4" and connected:
            say("a connected PX4 is not restarted: its own logging stays as it is, and the "
                "verdict comes from the MAVLink record")
        elif stack == "px4" and "SDLOG_PROFILE" not in extra:
            say("px4 keeps its stock logging profile: no restart")
        elif stack == "px4":  # SDLOG_PROFILE (high-rate logging) is read only at boot
            link.close()
            link = None
            # PX4 saves on a worker thread after acknowledging: stopping it before the
            # file is written loses the upload (it then boots with its defaults)
            if not sp.wait_saved(uploaded_at,  # type: ignore[attr-defined]
                                 written_after_s=upload_started):
                say("px4 did not write parameters.bson within "
                    f"{SAVE_TIMEOUT_S:g} s; restarting anyway (the read-back will tell)")
            say("restarting px4 so that its boot-time parameters (SDLOG_PROFILE) apply")
            sp.restart()  # type: ignore[attr-defined]
            link, info = _connect(sp.url, 60.0, stop, link_options)
        # never fly what was not read back (after a restart: what the stack reloaded)
        read_back(link, info, {**extra, **pf.values}, say)
        summary["parameters_flown"] = {**extra, **pf.values}
        mcap = out / "flight.mcap"
        rec = Recorder(mcap, design_doc=design.doc,
                       metadata={"stack": stack, "sitl": where})
        try:
            data = fly_check(link, info, rec, stack=stack, stop=stop, say=say,
                             doublets=STACK_DOUBLETS[stack])
        finally:
            rec.close()
        summary["mcap"] = str(mcap)
        save_flight_data(out / "flight.npz", data)
        summary["flight_data"] = str(out / "flight.npz")
        return data
    finally:
        if link is not None:
            link.close()


def _keep_logs(sp: _Stack, out: Path) -> list[str]:
    """Copy the stack's own logs into ``out``, then remove its working directory."""
    copied = []
    for src in sp.logs():
        dst = out / src.name
        shutil.copy2(src, dst)
        copied.append(str(dst))
    shutil.rmtree(sp.cwd, ignore_errors=True)  # its parameters and logs are copied or in DIR
    return copied


def _decide(stack: Flavor, design: LoadedDesign, data: Any, pf: ParamFile,
            extra: dict[str, float], model_values: dict[str, float], copied: list[str],
            overrides: dict[str, float] | None, summary: dict[str, Any],
            say: Callable[[str], None]) -> str:
    """The verdict: the check of the autopilot's own log (the controller's setpoint and
    state, at its own clock and full logging rate), the MAVLink record's check beside it
    (the verdict when no log could be read). ``summary`` grows by both."""
    checks = check_axes(np.asarray(data.t_s), np.asarray(data.euler_rad),
                        np.asarray(data.rate_rad_s), np.asarray(data.sp_t_s),
                        np.asarray(data.sp_euler_rad), data.windows, design,
                        loop_models(stack, model_values),
                        flown_models=loop_models(stack, {**model_values, **pf.values}),
                        flown_k=params_to_k({**model_values, **pf.values}, design.airframe,
                                            stack),
                        stack_loops=stack_loops(stack, {**extra, **model_values, **pf.values}))
    summary["identification"] = ("cascade fit (sitl_bridge.check.cascadefit): setpoint -> "
                                 "angle P -> rate P (+I, filters) -> lag -> airframe, "
                                 "decided by mavquad.verdict.decide at 3 sigma")
    summary["axes_mavlink"] = [c.as_dict() for c in checks]
    summary["verdict_mavlink"] = overall(checks)
    own = _check_own_log(Path(copied[-1]), design, say, overrides) if copied else None
    if own is not None and str(own.verdict) == "INCONCLUSIVE" \
            and summary["verdict_mavlink"] != "INCONCLUSIVE":
        # the log cannot decide (logged too slowly, too short; PX4's stock profile logs the
        # rates at 100 Hz, the record has them at 200 Hz): the record can
        why = (own.precheck.reasons or own.reasons or ["undecided"])[0]
        summary["log_check"] = own.to_json()
        summary["verdict_source"] = ("the MAVLink record (the autopilot's own log "
                                     f"{Path(copied[-1]).name} is INCONCLUSIVE: {why})")
        summary["axes"] = summary["axes_mavlink"]
        verdict = str(summary["verdict_mavlink"])
    elif own is not None:
        summary["log_check"] = own.to_json()
        summary["verdict_source"] = f"the autopilot's own log {Path(copied[-1]).name}"
        summary["axes"] = summary["log_check"].get("axes", [])
        verdict = str(own.verdict)
    else:
        summary["verdict_source"] = "the MAVLink record (no autopilot log could be read)"
        summary["axes"] = summary["axes_mavlink"]
        verdict = str(summary["verdict_mavlink"])
    summary["verdict"] = verdict
    summary["doublet_windows_vehicle_s"] = [list(w) for w in data.windows]
    summary["radius"] = float(design.doc["radius"])
    return verdict
