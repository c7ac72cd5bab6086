"""Warm campaign workers: one vehicle and one streamer kept across flights.

A cold flight (:func:`sitl_bridge.campaign.cold.run_flight`) starts a vehicle, a streamer and a
recorder and stops them: most of a 10 s lockstep flight's 3-5 s is spent starting Python
processes. A warm worker starts them once:

* a **streamer process** (``python -m sitl_bridge.campaign.warm DESIGN CPU``) that owns a
  lockstep vehicle process (``sitl-bridge sim --lockstep``, both pinned to the worker's CPU)
  and flies one flight per job line on its stdin with :func:`sitl_bridge.fly.fly`;
* before each flight the vehicle is made new: ``MAV_CMD_USER_2`` (a new flight: the sampled
  inertias, rotor momentum and actuator lag, the flight's noise seed, time 0, at rest;
  see :mod:`sitl_bridge.sim.commands`) and PARAM_SET of both noise levels, so nothing of one
  flight reaches the next (``tests/test_campaign_warm.py`` checks the tenth flight of a warm
  worker against the first of a fresh one, bit for bit);
* every flight records through the worker's one :mod:`sitl_bridge.campaign.post` child
  (its imports paid once): it writes the MCAP, then checks the flight and writes its row
  while the next flight flies.

:class:`WarmWorker` is the side a Dask task (or the plain loop) talks to: ``fly`` sends a job
and waits for the flight (one at a time per worker), ``wait_checked`` waits for its row. Two
tasks per worker (a LocalCluster of 2 threads per worker) overlap one flight's check with the
next flight. Flights over a lossy link (``loss`` > 0) still fly cold: their relay is seeded
per flight.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mavquad.design import design_from_dict

from .. import procs
from ..errors import CampaignError, WarmError
from .cold import flight_as_result
from .plan import CampaignConfig, FlightPlan
from .rows import add_theory, base_row, write_json_atomically
from .vary import airframe_for

__all__ = ["WarmWorker", "WarmError", "serve", "job_for", "run_flight_warm", "close_warm"]

#: How long a warm streamer may take to start its vehicle and find it, s.
_START_TIMEOUT_S = 60.0
#: The streamer's telemetry watchdog on a warm worker, s: in lockstep the vehicle only
#: waits, and the streamer may wait on the recording child's full pipe (the recording and
#: checks of earlier flights still being written).
_TELEMETRY_TIMEOUT_S = 30.0


def job_for(plan: Any, cfg: Any, out: Path, cpu: int | None) -> dict[str, Any]:
    """The job line of one planned flight (what :func:`serve` and the post child read)."""
    fdir = out / "flights"
    return {"index": plan.index, "point": plan.point, "seed": plan.seed, "cpu": cpu,
            "duration_s": cfg.duration_s, "init_rad": list(cfg.init_rad),
            "design_path": str(out / "design.json"),
            "mcap": str(fdir / f"{plan.stem}.mcap"), "row": str(fdir / f"{plan.stem}.json"),
            "cfg": {k: v for k, v in asdict(cfg).items() if k != "init_rad"}}


class WarmWorker:
    """A warm streamer process (and through it, its vehicle), driven by jobs."""

    def __init__(self, design_path: Path, cpu: int | None, log_path: Path) -> None:
        self._log = open(log_path, "ab")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_bridge.campaign.warm", str(design_path),
             str(-1 if cpu is None else cpu)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log)
        self._fly_lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[tuple[int, str], dict[str, Any]] = {}
        self._eof = False
        #: set once :meth:`close` begins: a flight cut short after that is interrupted
        self.closing = False
        #: set when a failed flight restarts the worker: a flight it cut short flies again
        self.restarting = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._wait(("ready", -1), _START_TIMEOUT_S)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            with self._cond:
                self._replies[(int(msg.get("index", -1)), str(msg.get("kind")))] = msg
                self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    def _wait(self, key: tuple[str, int], timeout_s: float) -> dict[str, Any]:
        kind, index = key
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (index, kind) not in self._replies:
                left = deadline - time.monotonic()
                if self._eof:
                    raise WarmError(f"the warm streamer exited ({self.proc.poll()})")
                if left <= 0:
                    raise WarmError(f"no {kind} from the warm streamer within {timeout_s:g} s")
                self._cond.wait(min(left, 1.0))
            return self._replies.pop((index, kind))

    @property
    def alive(self) -> bool:
        """The streamer process is running."""
        return self.proc.poll() is None and not self._eof

    def fly(self, job: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        """Fly one job; its ``flown`` reply (status ``flown`` or ``crashed`` with detail)."""
        with self._fly_lock:
            assert self.proc.stdin is not None
            try:
                self.proc.stdin.write((json.dumps(job) + "\n").encode())
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                raise WarmError("the warm streamer is gone") from None
            return self._wait(("flown", int(job["index"])), timeout_s)

    def wait_checked(self, index: int, timeout_s: float) -> dict[str, Any]:
        """Wait until the flight's post child has ended; its ``checked`` reply (``rc``)."""
        return self._wait(("checked", index), timeout_s)

    def close(self) -> None:
        """Stop the streamer (it stops its vehicle and its post children)."""
        self.closing = True
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe is not None:
                try:
                    pipe.close()
                except OSError:
                    pass
        self._reader.join(timeout=5)
        self._log.close()


# -- the worker side: one warm worker per (campaign, Dask worker, CPU) --------------------
#: Warm workers of this process, by (campaign directory, worker name, CPU).
_WARM: dict[tuple[str, str, int | None], WarmWorker] = {}
_WARM_LOCK = threading.Lock()


def _warm_worker(out: Path, name: str, cpu: int | None) -> WarmWorker:
    key = (str(out), name, cpu)
    with _WARM_LOCK:
        ww = _WARM.get(key)
        if ww is None or not ww.alive:
            if procs.stopping():
                raise CampaignError("the campaign is stopping")
            ww = WarmWorker(out / "design.json", cpu, out / "flights" / f"warm_{name}.log")
            procs.register(ww.proc)
            _WARM[key] = ww
        return ww


def close_warm(out: str | None = None) -> int:
    """Stop the warm workers of this process (of campaign directory ``out``, or all)."""
    with _WARM_LOCK:
        keys = [k for k in _WARM if out is None or k[0] == out]
        workers = [_WARM.pop(k) for k in keys]
    for ww in workers:
        ww.close()
        procs.unregister(ww.proc)
    return len(workers)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):
        return "local"


def run_flight_warm(plan: FlightPlan, cfg: CampaignConfig, design_text: str, out_dir: str,
                    cpu: int | None = None, name: str | None = None) -> dict[str, Any]:
    """Fly one loss-free planned flight on this worker's warm vehicle and streamer; returns
    its row once its check (which overlaps the worker's next flight) has written it."""
    out = Path(out_dir)
    (out / "flights").mkdir(parents=True, exist_ok=True)
    if not (out / "design.json").exists():  # a worker without the client's file system
        (out / "design.json").write_text(design_text)
    job = job_for(plan, cfg, out, cpu)
    row_path = Path(job["row"])
    row = base_row(plan, cpu)
    for attempt in (1, 2):
        for stale in (row_path, Path(job["mcap"])):
            stale.unlink(missing_ok=True)
        ww = _warm_worker(out, name or _worker_name(), cpu)
        try:
            flown = ww.fly(job, cfg.timeout_s)
            if flown["status"] == "flown":
                checked = ww.wait_checked(plan.index, cfg.timeout_s)
                if checked.get("rc") == 0:
                    return dict(json.loads(row_path.read_text()))
                row["status"] = "crashed"
                row["detail"] = f"recording or check exit {checked.get('rc')}"
            else:
                row["status"], row["detail"] = "crashed", flown.get("detail", "")
            row["wall_s"] = flown.get("wall_s")
        except WarmError as exc:
            timed_out = "within" in str(exc)
            if ww.restarting and not timed_out and attempt == 1 and not procs.stopping():
                continue  # another flight's timeout restarted the worker under this one
            code = None
            if not timed_out:
                try:  # its stdout closes a moment before the process can be reaped
                    code = ww.proc.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    pass
            # a warm streamer leaves mid-flight on its own only when told to stop: Ctrl-C or
            # SIGTERM reach it with the campaign's process group, maybe before this worker
            # hears of it, or the campaign's end closes every worker (close_warm, which kills
            # a streamer slow to exit: -9); a rerun flies an interrupted flight again
            if (procs.stopping() or (ww.closing and not ww.restarting)
                    or code in (0, 130, -signal.SIGTERM, -signal.SIGINT)):
                row["status"] = "interrupted"
                return row
            ww.restarting = True
            ww.close()  # started afresh for the next flight
            if timed_out:
                row["status"], row["detail"] = "timeout", f"no end within {cfg.timeout_s:g} s"
            else:
                row["status"], row["detail"] = "crashed", f"warm worker: {exc}"
        break
    design = design_from_dict(json.loads(design_text))
    add_theory(row, design, airframe_for(plan.point, design.airframe))
    write_json_atomically(row_path, row)
    return row


def warm_flight_task(plan: FlightPlan, cfg: CampaignConfig, design_text: str, out_dir: str,
                      pin: bool) -> dict[str, Any]:
    """A warm flight on a Dask worker (or a loop's thread); any failure is its result."""
    return flight_as_result(run_flight_warm, plan, cfg, design_text, out_dir, pin)


# -- the warm streamer process ------------------------------------------------------------
def _emit(lock: threading.Lock, msg: dict[str, Any]) -> None:
    with lock:
        sys.stdout.write(json.dumps(msg) + "\n")
        sys.stdout.flush()


def _new_flight(link: Any, info: Any, job: dict[str, Any], af: Any) -> None:
    """MAV_CMD_USER_2 with the flight's body constants and seed; PARAM_SET of the noise."""
    from ..errors import LinkTimeout, VehicleRefused
    from ..link.client import MAV_RESULTS, wait_for
    from ..link.flavors import REAL32
    from ..link.transport import mavlink
    from ..params.definitions import definitions
    from ..params.upload import set_param
    from ..sim import MAV_CMD_NEW_FLIGHT

    h = af.jr_kg_m2 * af.omega_r_rad_s
    for attempt in range(20):
        link.send(link.mav.command_int_encode(
            info.sysid, info.compid, 0, MAV_CMD_NEW_FLIGHT, attempt, 0, af.ixx_kg_m2,
            af.iyy_kg_m2, af.izz_kg_m2, h, int(job["seed"]), 0, af.actuator_tau_s))
        ack = wait_for(link, lambda m: m.get_type() == "COMMAND_ACK"
                       and m.command == MAV_CMD_NEW_FLIGHT and m.result in MAV_RESULTS, 0.25)
        if ack is not None:
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise VehicleRefused(f"new flight refused with result {ack.result}",
                                     command=MAV_CMD_NEW_FLIGHT, result=int(ack.result))
            break
    else:
        raise LinkTimeout("new flight: no COMMAND_ACK after 20 tries")
    defaults = {d.name: d.default for d in definitions("px4")}
    noise = float(job["point"].get("noise", 1.0))
    for name in ("SIM_NOISE_ATT", "SIM_NOISE_GYR"):
        set_param(link, info, name, defaults[name] * noise, REAL32)


def serve(design_path: str, cpu: int | None) -> int:
    """The warm streamer: start the vehicle, then fly each job line of stdin."""
    import signal

    from ..errors import LinkError, LinkTimeout, RecordingError, VehicleRefused
    from ..fly import fly
    from ..link.client import identify
    from ..link.transport import open_link
    from ..procs import away_from_us, lockstep_cpu
    from .plan import airframe_toml
    from .post import PostClient

    signal.signal(signal.SIGTERM, lambda *_a: sys.exit(0))
    out_lock = threading.Lock()
    design = design_from_dict(json.loads(Path(design_path).read_text()), source=design_path)
    work = Path(design_path).parent / "flights"
    work.mkdir(exist_ok=True)
    tag = f"warm_{os.getpid()}"
    toml, port_file = work / f"{tag}.toml", work / f"{tag}.port"
    toml.write_text(airframe_toml(design.airframe))
    port_file.unlink(missing_ok=True)
    pin = ["--cpu", str(cpu)] if cpu is not None else []

    def checked(msg: dict[str, Any]) -> None:
        _emit(out_lock, {"kind": "checked", "index": int(msg["index"]), "rc": msg["rc"]})

    # the recording child first: its imports (~0.7 s) overlap the vehicle's start-up, not
    # the first flight (it is moved off this process's CPU once that is known)
    posts: list[PostClient] = [PostClient(False, checked)]
    sim = subprocess.Popen(procs.sim_command("--lockstep", "--airframe", str(toml),
                                             "--exit-with-parent", *pin, port_file=port_file),
                           stdout=subprocess.DEVNULL, stderr=sys.stderr)
    post = posts[0]
    try:
        try:
            port = procs.wait_port_file(port_file, sim, _START_TIMEOUT_S)
        except procs.ChildFailed as exc:
            raise LinkError(f"vehicle did not start ({exc})") from None
        mine = cpu if cpu is not None else lockstep_cpu(port)
        if mine is not None:
            os.sched_setaffinity(0, {mine})
            away_from_us(post.proc.pid)
        link = open_link(f"udpout:127.0.0.1:{port}")
        info = identify(link, 10.0)
        _emit(out_lock, {"kind": "ready", "index": -1, "port": port})
        for line in sys.stdin:
            job = json.loads(line)
            index = int(job["index"])
            if not post.alive:
                post = PostClient(mine is not None, checked)
                posts.append(post)
            t0 = time.monotonic()
            flown, detail = False, ""
            try:
                af = airframe_for(job["point"], design.airframe)
                _new_flight(link, info, job, af)
                post.start(job, design.doc, {
                    "mode": "offboard", "rate_hz": "250.0",
                    "duration_s": str(job["duration_s"]),
                    "init_rad": ",".join(repr(v) for v in job["init_rad"]),
                    "connect": f"udpout:127.0.0.1:{port}", "flush_interval_s": "1.0",
                    "warm_worker": tag})
                init = tuple(float(v) for v in job["init_rad"])
                fly(design, link, duration_s=float(job["duration_s"]),
                    init=(init[0], init[1], init[2]), recorder=post,  # type: ignore[arg-type]
                    telemetry_timeout_s=_TELEMETRY_TIMEOUT_S)
                flown = True
            except (LinkTimeout, VehicleRefused, RecordingError, LinkError) as exc:
                detail = f"{type(exc).__name__}: {exc}"
            finally:
                link.taps.clear()
                wall = time.monotonic() - t0
                try:
                    post.finish(flown, wall)
                except RecordingError as exc:
                    flown, detail = False, str(exc)
            _emit(out_lock, {"kind": "flown", "index": index, "wall_s": round(wall, 3),
                             "status": "flown" if flown else "crashed", "detail": detail})
            if not flown and sim.poll() is not None:
                return 4  # the vehicle died: the worker starts afresh
    finally:
        if sim.poll() is None:  # first: whoever stops us may not wait for the recordings
            sim.terminate()
        for pc in posts:  # the recording children end with the vehicle, not after it
            pc.end()
        try:
            sim.wait(timeout=5)
        except subprocess.TimeoutExpired:
            sim.kill()
        for pc in posts:
            pc.close()
        toml.unlink(missing_ok=True)
        port_file.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    _cpu = int(sys.argv[2]) if len(sys.argv) > 2 else -1
    raise SystemExit(serve(sys.argv[1], None if _cpu < 0 else _cpu))
