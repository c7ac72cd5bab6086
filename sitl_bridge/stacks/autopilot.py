"""``sitl-bridge autopilot``: a design flown by a real PX4 or ArduPilot, recorded and checked.

Start the stack in a fresh cwd, give it the airframe, upload the design's parameters (the
verified upload, with its rollback copy), fly the check manoeuvre, record our MCAP, collect
the autopilot's own log, run the pole check and write ``DIR/summary.json``. Every process
started is stopped, also on failure and on Ctrl-C.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mavquad.design import LoadedDesign, design_hash

from .. import __version__
from ..client import VehicleInfo, identify
from ..errors import LinkError, LinkTimeout, VehicleRefused
from ..gains import AXIS_NAMES, export_paramfile
from ..link import Link, open_link
from ..paramfile import write_params
from ..params import REAL32, Flavor
from ..record import Recorder
from ..upload import read_param, upload
from .authority import ardupilot_authority, px4_authority
from .cascadecheck import check_axes, overall
from .flight import STACK_DOUBLETS, fly_check, save_flight_data, set_params
from .launch import StackError, sitl_dir
from .stepid import LoopModel

__all__ = ["run_autopilot", "EXIT_CODES", "loop_models"]

#: As check-log: 0 PASS, 1 FAIL, 3 INCONCLUSIVE (2: unusable input, raised before).
EXIT_CODES = {"PASS": 0, "FAIL": 1, "INCONCLUSIVE": 3}


class _Stack(Protocol):
    cwd: Path

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def logs(self) -> list[Path]: ...
    @property
    def url(self) -> str: ...


def _make_stack(stack: Flavor, sitl: Path, design: LoadedDesign) -> tuple[_Stack, dict[str, float]]:
    if stack == "px4":
        from .px4 import Px4Sitl, stack_params
        return Px4Sitl(sitl), stack_params(design.airframe)
    from .ardupilot import ArduPilotSitl
    ap = ArduPilotSitl(sitl, design.airframe)
    return ap, ap.runtime_params()


def _connect(url: str, timeout_s: float, stop: Callable[[], bool]) -> tuple[Link, VehicleInfo]:
    """Open the link and find the vehicle, retrying while a just-started stack resets or
    refuses connections."""
    deadline = time.monotonic() + timeout_s
    while True:
        link = None
        try:
            link = open_link(url)
            return link, identify(link, 10.0)
        except (OSError, LinkError, LinkTimeout) as exc:
            if link is not None:
                link.close()
            if time.monotonic() > deadline or stop():
                raise StackError(f"no vehicle on {url} within {timeout_s:g} s: {exc}") from None
            time.sleep(1.0)


#: Filter parameters each stack's rate loop runs with, read from the vehicle after the
#: upload: PX4's gyro low-pass, ArduPilot's gyro low-pass and per-axis rate-target filters.
FILTER_PARAMS = {"px4": ("IMU_GYRO_CUTOFF",),
                 "ardupilot": ("INS_GYRO_FILTER", "ATC_RAT_RLL_FLTT", "ATC_RAT_PIT_FLTT",
                               "ATC_RAT_YAW_FLTT")}


def loop_models(stack: Flavor, values: dict[str, float]) -> dict[int, LoopModel]:
    """What each axis' real loop adds to P_angle and rate P, from the parameters it flies.

    ArduPilot: the gyro low-pass INS_GYRO_FILTER (two-pole), the rate-target filter
    ATC_RAT_*_FLTT (one pole) and the rate integral I / P (ATC_RAT_*_I cannot go below 0.01
    within its documented range); absent values count as absent filters. PX4 (I = 0 in the
    export): nothing beyond the lag. Its IMU_GYRO_CUTOFF (40 Hz) is read and recorded but
    not modelled: with it in the model the PX4 SIH flights fit with loop gains 8 % below
    the uploaded ones and poles 0.1 rad/s from the prediction; without it the fitted gains
    are the uploaded ones to 0.1-2 % (README, "Real PX4 and ArduPilot in the loop").
    """
    out = {}
    for axis, (_angle, prefix) in enumerate(AXIS_NAMES[stack]):
        p, i = values.get(prefix + "P", 0.0), values.get(prefix + "I", 0.0)
        ratio = i / p if p > 0 else 0.0
        if stack == "px4":
            out[axis] = LoopModel(i_over_p_1_s=ratio)
        else:
            out[axis] = LoopModel(gyro_lp_hz=values.get("INS_GYRO_FILTER", 0.0),
                                  target_lp_hz=values.get(prefix + "FLTT", 0.0),
                                  i_over_p_1_s=ratio)
    return out


def _read_filters(link: Link, info: VehicleInfo, stack: Flavor) -> dict[str, float]:
    out = {}
    for name in FILTER_PARAMS[stack]:
        try:
            out[name] = float(read_param(link, info, name)[0])
        except (LinkTimeout, VehicleRefused):
            continue  # a build without it: the model leaves that filter out (said)
    return out


def run_autopilot(stack: Flavor, design: LoadedDesign, out: Path, *, sitl: str | None = None,
                  rate_p_scale: float = 1.0, overrides: dict[str, float] | None = None,
                  stop: Callable[[], bool] = lambda: False,
                  say: Callable[[str], None] = lambda _m: None) -> tuple[str, dict[str, Any]]:
    """Fly ``design`` on ``stack``; returns the verdict and the summary written to
    ``out/summary.json``. ``rate_p_scale`` scales every uploaded rate P (and so the flown
    K): a deliberately mistuned vehicle, to see the check FAIL. ``overrides`` replace or add
    uploaded parameters (part of the loop the check predicts)."""
    root = sitl_dir(sitl)
    out.mkdir(parents=True, exist_ok=True)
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
    sp, extra = _make_stack(stack, root, design)
    authority = (px4_authority if stack == "px4" else ardupilot_authority)(design.airframe)
    summary: dict[str, Any] = {"stack": stack, "design_sha256": design_hash(design.doc),
                               "sitl": str(root), "authority": authority.describe(),
                               "range_issues": [str(i) for i in issues]}
    link: Link | None = None
    t0 = time.monotonic()
    flown = False
    try:
        say(f"starting {stack} in {sp.cwd}")
        sp.start()
        say(f"{stack} up after {time.monotonic() - t0:.1f} s; connecting on {sp.url}")
        link, info = _connect(sp.url, 60.0, stop)
        set_params(link, info, extra, say)
        rep = upload(link, pf, design=design, force=rate_p_scale != 1.0,
                     allow_out_of_range=True,
                     rollback_path=out / f"rollback{params_path.suffix}",
                     progress=lambda m: say("upload: " + m))
        if not rep.ok:
            raise StackError(f"parameter upload failed: {rep.message}")
        summary["upload"] = rep.message
        filters = _read_filters(link, info, stack)
        summary["filters"] = filters
        model_values.update(filters)
        if stack == "px4":  # SDLOG_PROFILE (high-rate logging) is read only at boot
            link.close()
            link = None
            say("restarting px4 so that its boot-time parameters (SDLOG_PROFILE) apply")
            sp.restart()  # type: ignore[attr-defined]
            link, info = _connect(sp.url, 60.0, stop)
        summary["parameters_flown"] = {**extra, **pf.values}
        mcap = out / "flight.mcap"
        rec = Recorder(mcap, design_doc=design.doc,
                       metadata={"stack": stack, "sitl": str(root)})
        try:
            data = fly_check(link, info, rec, stack=stack, stop=stop, say=say,
                             doublets=STACK_DOUBLETS[stack])
        finally:
            rec.close()
        summary["mcap"] = str(mcap)
        save_flight_data(out / "flight.npz", data)
        summary["flight_data"] = str(out / "flight.npz")
        flown = True
    finally:
        if link is not None:
            link.close()
        sp.stop()
        if not flown:  # interrupted or failed: nothing of the stack's cwd is kept
            shutil.rmtree(sp.cwd, ignore_errors=True)
    logs = sp.logs()
    copied = []
    for src in logs:
        dst = out / src.name
        shutil.copy2(src, dst)
        copied.append(str(dst))
    summary["autopilot_logs"] = copied
    shutil.rmtree(sp.cwd, ignore_errors=True)  # its parameters and logs are copied or in DIR
    checks = check_axes(np.asarray(data.t_s), np.asarray(data.euler_rad),
                        np.asarray(data.rate_rad_s), np.asarray(data.sp_t_s),
                        np.asarray(data.sp_euler_rad), data.windows, design,
                        loop_models(stack, model_values),
                        flown_models=loop_models(stack, {**model_values, **pf.values}))
    verdict = overall(checks)
    summary["verdict"] = verdict
    summary["identification"] = ("cascade fit (sitl_bridge.stacks.cascadefit): setpoint -> "
                                 "angle P -> rate P (+I, filters) -> lag -> airframe, "
                                 "decided by mavquad.verdict.decide at 3 sigma")
    summary["axes"] = [c.as_dict() for c in checks]
    summary["doublet_windows_vehicle_s"] = [list(w) for w in data.windows]
    summary["radius"] = float(design.doc["radius"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return verdict, summary
