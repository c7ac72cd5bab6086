"""The whole loop in one command: design -> parameters -> SITL flights -> logs -> checks.

``sitl-bridge demo`` (and ``make demo``): design with defaults, export PX4 and ArduPilot
parameter files, start the simulated vehicle (lockstep), fly offboard from the paper's
initial condition (recorded), upload the PX4 parameters and fly onboard (recorded), check
both logs, write the figures, the audit and ``report.md``, and say where everything is.
Every process it starts is stopped on the way out, Ctrl-C included.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from . import procs

__all__ = ["run_demo"]

INIT = (0.3, -0.2, 0.1)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _vehicle(port: int, cpu: int | None, log: Path) -> Iterator[subprocess.Popen[bytes]]:
    cmd = procs.sim_command("--lockstep", *(["--cpu", str(cpu)] if cpu is not None else []),
                            listen=f"udpin:127.0.0.1:{port}")
    with open(log, "wb") as fh:
        proc = procs.start(cmd, stdout=fh, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            procs.stop(proc, 10.0)


def _step(say: Callable[[str], None], text: str) -> float:
    say(text)
    return time.perf_counter()


def run_demo(out: Path, say: Callable[[str], None]) -> dict[str, Any]:
    """Run the loop into ``out``; returns what the report holds."""
    from mavquad.airframe import Airframe
    from mavquad.audit import run_audit
    from mavquad.design import default_spec, design_from_dict, design_to_dict, run_design
    from mavquad.plots import write_figures

    from .check.poles import check_flight, read_log
    from .check.report import format_table, plot_check
    from .fly import fly
    from .link.transport import open_link
    from .params.files import ParamFile, write_params
    from .params.gains import export_paramfile
    from .params.upload import rollback_path_for, upload
    from .record.child import RecorderClient
    from .version import __version__

    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    result: dict[str, Any] = {"files": {}}
    _step(say, "1/8 design with defaults (certified box, 1e5 sampled members)")
    res = run_design(default_spec(Airframe.paper()))
    doc = design_to_dict(res)
    (out / "design.json").write_text(json.dumps(doc, indent=2) + "\n")
    design = design_from_dict(doc)
    result["files"]["design"] = out / "design.json"
    result["design"] = doc

    _step(say, "2/8 PX4 and ArduPilot parameter files")
    files: dict[str, ParamFile] = {}
    for flavor, name in (("px4", "design_px4.params"), ("ardupilot", "design_ardupilot.parm")):
        pf, issues = export_paramfile(design, flavor, __version__)  # type: ignore[arg-type]
        write_params(out / name, pf)
        files[flavor] = pf
        result["files"][f"params_{flavor}"] = out / name
        result[f"issues_{flavor}"] = [str(i) for i in issues]
    result["params"] = {f: dict(pf.values) for f, pf in files.items()}

    port = _free_port()
    cpu = 0 if (os.cpu_count() or 1) > 1 else None
    mine = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    flights: dict[str, Any] = {}
    _step(say, f"3/8 simulated vehicle (lockstep) on udpin:127.0.0.1:{port}")
    with _vehicle(port, cpu, out / "vehicle.log"):
        time.sleep(0.5)
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        try:
            for mode in ("offboard", "onboard"):
                if mode == "onboard":
                    _step(say, "5/8 upload the PX4 parameters (verified, with rollback copy)")
                    link = open_link(f"udpout:127.0.0.1:{port}")
                    try:
                        # the export's range issues are in the report; the vehicle, like the
                        # real PX4, takes a value below a documented minimum
                        rep = upload(link, files["px4"], design=design,
                                     allow_out_of_range=True,
                                     rollback_path=rollback_path_for(out / "design_px4.params"))
                    finally:
                        link.close()
                    if not rep.ok:
                        raise RuntimeError(f"parameter upload failed: {rep.message}")
                    result["upload"] = rep.message
                step = "4/8" if mode == "offboard" else "6/8"
                _step(say, f"{step} fly {mode} 10 s from roll 0.3, pitch -0.2, yaw 0.1 rad, "
                      "recorded")
                path = out / f"flight_{mode}.mcap"
                rec = RecorderClient(path, design_doc=doc, metadata={
                    "mode": mode, "rate_hz": "250", "duration_s": "10", "init_rad": "0.3,-0.2,0.1",
                    "source": "sitl-bridge demo"})
                link = open_link(f"udpout:127.0.0.1:{port}")
                try:
                    fr = fly(design, link, mode=mode, duration_s=10.0, init=INIT,
                             recorder=rec, upload_params=False)
                finally:
                    link.close()
                    rec.close()
                flights[mode] = {"summary": fr.summary(), "log": path,
                                 "rtf": fr.duration_s / fr.wall_s if fr.wall_s else 0.0}
                result["files"][f"flight_{mode}"] = path
        finally:
            if mine is not None:
                os.sched_setaffinity(0, mine)
    _step(say, "7/8 check both logs")
    for mode, f in flights.items():
        chk = check_flight(read_log(f["log"]))
        png = out / f"check_{mode}.png"
        plot_check(chk, png)
        f["check"] = chk
        f["table"] = format_table(chk)
        result["files"][f"check_{mode}"] = png
    result["flights"] = flights
    _step(say, "8/8 figures, audit and report")
    figs = write_figures(design, out)
    claims = run_audit()
    (out / "audit.json").write_text(json.dumps({"claims": [c.to_dict() for c in claims]},
                                               indent=2) + "\n")
    result["figures"] = figs
    result["claims"] = claims
    result["seconds"] = time.perf_counter() - t_all
    report = _report(result)
    (out / "report.md").write_text(report)
    result["files"]["report"] = out / "report.md"
    return result


def _report(r: dict[str, Any]) -> str:
    doc = r["design"]
    lines = ["# mavquad demo report", "",
             f"Made by `sitl-bridge demo` in {r['seconds']:.1f} s.", "", "## Design", "",
             "| gain | nominal | box lo | box hi |", "| --- | --- | --- | --- |"]
    for n, g in doc["gains"].items():
        lo, hi = doc["box"][n]
        lines.append(f"| {n} | {g:.6g} | {lo:.6g} | {hi:.6g} |")
    cert = doc["certificate"]
    poles = ", ".join(f"{re:.3f}{im:+.3f}i" if im else f"{re:.3f}" for re, im in doc["poles"])
    lines += ["", f"Certified: {doc['certified']}.", "",
              f"Flown-plant poles of the nominal design ({doc['plant']['model']} plant): {poles}."]
    lines += ["", f"Certificate: {'passed' if cert['passed'] else 'FAILED'} ({cert['condition']}); "
              f"sampled check over {cert['sampled']['vertices']} vertices and "
              f"{cert['sampled']['random']} random members: worst retained shift "
              f"{cert['sampled']['worst_retained_shift']:.4f} rad/s, worst residue real part "
              f"{cert['sampled']['worst_residue_real']:.4f}, violations "
              f"{cert['sampled']['violations']}.", "", "## Parameters", "",
              "| parameter | PX4 | | parameter | ArduPilot |", "| --- | --- | --- | --- | --- |"]
    px4 = list(r["params"]["px4"].items())
    ap = list(r["params"]["ardupilot"].items())
    for i in range(max(len(px4), len(ap))):
        a = px4[i] if i < len(px4) else ("", "")
        b = ap[i] if i < len(ap) else ("", "")
        fa = f"{a[1]:.7g}" if a[0] else ""
        fb = f"{b[1]:.7g}" if b[0] else ""
        lines.append(f"| {a[0]} | {fa} | | {b[0]} | {fb} |")
    for flavor in ("px4", "ardupilot"):
        for issue in r[f"issues_{flavor}"]:
            lines.append(f"\n- {flavor} range issue: {issue}")
    lines += ["", "## Flights", ""]
    for mode, f in r["flights"].items():
        lines += [f"### {mode}", "", f["summary"], "", "```", f["table"], "```", "",
                  f"![pole check {mode}](check_{mode}.png)", ""]
    lines += ["## Paper audit", "", "| claim | where | holds |", "| --- | --- | --- |"]
    for c in r["claims"]:
        lines.append(f"| {c.id} | {c.where} | {'yes' if c.holds else 'no'} |")
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in r["figures"]]
    return "\n".join(lines) + "\n"
