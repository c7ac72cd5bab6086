"""A cold flight: vehicle, relay (over a lossy link) and streamer started for the flight and
stopped after it, then checked (what ``sitl-bridge sim --lockstep`` and ``sitl-bridge fly
--record`` do by hand). Any failure on the worker is the flight's row, not a lost flight."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from mavquad.design import design_from_dict

from .. import procs
from ..errors import CampaignError
from .plan import NOISE_PARAMS, CampaignConfig, FlightPlan, airframe_toml
from .rows import add_check, add_theory, base_row, write_json_atomically
from .vary import airframe_for

__all__ = ["run_flight", "flight_task", "flight_as_result", "worker_cpu"]


#: Lockstep wait before a packet counts as lost (only with a lossy link), ms.
_LOCKSTEP_TIMEOUT_MS = 10.0


#: How long a flight's vehicle or relay may take to bind its port, s.
_PORT_TIMEOUT_S = 30.0


def _start(cmd: list[str], log: IO[bytes]) -> subprocess.Popen[bytes]:
    """A flight process, registered with :mod:`sitl_bridge.procs` (Ctrl-C stops it)."""
    try:
        return procs.start(cmd, stdout=log, stderr=subprocess.STDOUT)
    except procs.ChildFailed:
        raise CampaignError("the campaign is stopping") from None


def run_flight(plan: FlightPlan, cfg: CampaignConfig, design_text: str, out_dir: str,
               cpu: int | None = None) -> dict[str, Any]:
    """Fly one planned flight (vehicle, streamer, relay if lossy), check it, write its result.

    Returns the result row (also written to ``flights/<stem>.json``).
    """
    from ..check.poles import LogError, check_flight, read_log

    out = Path(out_dir)
    fdir = out / "flights"
    fdir.mkdir(parents=True, exist_ok=True)
    design_path = out / "design.json"
    if not design_path.exists():  # a worker without the client's file system
        design_path.write_text(design_text)
    design = design_from_dict(json.loads(design_text), source=str(design_path))
    af = airframe_for(plan.point, design.airframe)
    toml = fdir / f"{plan.stem}.toml"
    toml.write_text(airframe_toml(af))
    files = {n: fdir / f"{plan.stem}.{n}" for n in (
        "mcap", "stats.json", "sim.port", "relay.port", "sim.log", "fly.log", "relay.log")}
    for stale in files.values():
        stale.unlink(missing_ok=True)
    mcap, stats = files["mcap"], files["stats.json"]
    row = base_row(plan, cpu)
    t0 = time.monotonic()
    code, failure, sim = _run_processes(plan, cfg, design_path, toml, files, cpu)
    if code in (130, -signal.SIGINT, -signal.SIGTERM) or procs.stopping():
        row["status"] = "interrupted"  # no result file: a rerun flies it again
        return row
    row["wall_s"] = round(time.monotonic() - t0, 3)
    if failure:
        row["status"], row["detail"] = "crashed", failure
    elif code is None:
        row["status"], row["detail"] = "timeout", f"no end within {cfg.timeout_s:g} s"
    elif code != 0:
        row["status"] = "crashed"
        row["detail"] = f"fly exit {code}: {procs.tail(files['fly.log'])}"
    elif sim is not None and sim.returncode not in (0, -signal.SIGTERM):
        row["status"] = "crashed"
        row["detail"] = f"vehicle exit {sim.returncode}: {procs.tail(files['sim.log'])}"
    try:
        st = json.loads(stats.read_text())
        row["held_periods"] = st.get("held_periods", 0)
        row["failsafes"] = st.get("failsafes", 0)
    except (OSError, json.JSONDecodeError):
        pass
    add_theory(row, design, af)
    if not row["status"]:
        try:
            res = check_flight(read_log(mcap), design)
            row["status"], row["verdict"] = "ok", res.verdict
            add_check(row, res)
        except LogError as exc:
            row["status"], row["detail"] = "check-failed", str(exc)
    write_json_atomically(fdir / f"{plan.stem}.json", row)
    return row


def _run_processes(plan: FlightPlan, cfg: CampaignConfig, design_path: Path, toml: Path,
                   files: dict[str, Path], cpu: int | None
                   ) -> tuple[int | None, str, subprocess.Popen[bytes] | None]:
    """Vehicle, relay (lossy SPEC) and streamer of one flight, all stopped on return.

    Returns the streamer's exit code (None: timed out), why the flight could not start
    ("" if it did), and the vehicle process (exited).
    """
    loss = plan.point.get("loss", 0.0)
    # port 0: the vehicle binds a free port itself and says which (no probe-then-bind race
    # between workers)
    sim_args = ["--lockstep", "--airframe", str(toml), "--seed", str(plan.seed), "--stats",
                str(files["stats.json"]), "--exit-with-parent"]
    noise = plan.point.get("noise")
    if noise is not None:
        from ..params.definitions import definitions

        defaults = {d.name: d.default for d in definitions("px4")}
        sim_args += [a for n in NOISE_PARAMS for a in ("--param", f"{n}={defaults[n] * noise}")]
    if loss > 0:
        sim_args += ["--lockstep-timeout-ms", str(_LOCKSTEP_TIMEOUT_MS)]
    pin = [] if cpu is None else ["--cpu", str(cpu)]
    sim = relay = None
    code: int | None = None
    failure = ""
    try:
        with open(files["sim.log"], "wb") as sim_log:
            sim = _start(procs.sim_command(*sim_args, *pin, port_file=files["sim.port"]),
                         sim_log)
        vport = port = procs.wait_port_file(files["sim.port"], sim, _PORT_TIMEOUT_S,
                                            output=files["sim.log"])
        if loss > 0:
            with open(files["relay.log"], "wb") as relay_log:
                relay = _start(procs.bridge_command(
                    "relay", "--listen", "udpin:127.0.0.1:0", "--port-file",
                    str(files["relay.port"]), "--to", f"127.0.0.1:{vport}", "--loss",
                    repr(loss), "--seed", str(plan.seed), "--exit-with-parent"), relay_log)
            port = procs.wait_port_file(files["relay.port"], relay, _PORT_TIMEOUT_S,
                                        output=files["relay.log"])
        init = ",".join(repr(v) for v in cfg.init_rad)
        with open(files["fly.log"], "wb") as fly_log:
            fly = _start(procs.bridge_command(
                "fly", "--design", str(design_path), "--connect", f"udpout:127.0.0.1:{port}",
                "--duration", repr(cfg.duration_s), "--init", init, "--record",
                str(files["mcap"]), *pin), fly_log)
            try:
                code = fly.wait(timeout=cfg.timeout_s)
            except subprocess.TimeoutExpired:
                code = None
            finally:
                procs.stop(fly)
    except procs.ChildFailed as exc:
        failure = f"{'relay' if sim is not None and relay is not None else 'vehicle'}: {exc}"
    finally:
        procs.stop(relay)
        procs.stop(sim)
    return code, failure, sim


def worker_cpu() -> int | None:
    """The CPU for this Dask worker's flights: its slot number, if it has one on this host."""
    try:
        from distributed import get_worker

        name = get_worker().name
    except (ImportError, ValueError):
        return None
    if isinstance(name, str) and name.isdigit():  # `dask worker --name 1`
        name = int(name)
    n = os.cpu_count() or 1
    return name if isinstance(name, int) and 0 <= name < n and n > 1 else None


def flight_task(plan: FlightPlan, cfg: CampaignConfig, design_text: str, out_dir: str,
                 pin: bool) -> dict[str, Any]:
    """A flight on a Dask worker: whatever goes wrong there is a result, not a lost flight."""
    return flight_as_result(run_flight, plan, cfg, design_text, out_dir, pin)


def flight_as_result(fly: Callable[..., dict[str, Any]], plan: FlightPlan, cfg: CampaignConfig,
                     design_text: str, out_dir: str, pin: bool) -> dict[str, Any]:
    """``fly(plan, cfg, design_text, out_dir, cpu)``, any exception turned into the flight's
    row (written), or an "interrupted" row while the campaign stops."""
    try:
        return fly(plan, cfg, design_text, out_dir, worker_cpu() if pin else None)
    except Exception as exc:  # noqa: BLE001 - reported as the flight's result
        if procs.stopping():
            return {"index": plan.index, "status": "interrupted"}
        row = base_row(plan, None)
        row["status"], row["detail"] = "crashed", f"on the worker: {type(exc).__name__}: {exc}"
        try:
            write_json_atomically(Path(out_dir) / "flights" / f"{plan.stem}.json", row)
        except OSError:
            pass
        return row
