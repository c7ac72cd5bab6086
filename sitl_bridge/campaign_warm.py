"""Warm campaign workers: one vehicle and one streamer kept across flights.

A cold flight (:func:`sitl_bridge.campaign.run_flight`) starts a vehicle, a streamer and a
recorder and stops them: most of a 10 s lockstep flight's 3-5 s is spent starting Python
processes. A warm worker starts them once:

* a **streamer process** (``python -m sitl_bridge.campaign_warm DESIGN CPU``) that owns a
  lockstep vehicle process (``sitl-bridge sim --lockstep``, both pinned to the worker's CPU)
  and flies one flight per job line on its stdin with :func:`sitl_bridge.fly.fly`;
* before each flight the vehicle is made new: ``MAV_CMD_USER_2`` (a new flight: the sampled
  inertias, rotor momentum and actuator lag, the flight's noise seed, time 0, at rest;
  see :mod:`sitl_bridge.sim.commands`) and PARAM_SET of both noise levels, so nothing of one
  flight reaches the next (``tests/test_campaign_warm.py`` checks the tenth flight of a warm
  worker against the first of a fresh one, bit for bit);
* every flight records through the worker's one :mod:`sitl_bridge.campaign_post` child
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
import subprocess
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import IO, Any

from .errors import BridgeError

__all__ = ["WarmWorker", "WarmError", "serve", "job_for"]

#: How long a warm streamer may take to start its vehicle and find it, s.
_START_TIMEOUT_S = 60.0
#: The streamer's telemetry watchdog on a warm worker, s: in lockstep the vehicle only
#: waits, and the streamer may wait on the recording child's full pipe (the recording and
#: checks of earlier flights still being written).
_TELEMETRY_TIMEOUT_S = 30.0


class WarmError(BridgeError, RuntimeError):
    """The warm streamer failed or stopped answering (the worker is started afresh)."""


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
            [sys.executable, "-m", "sitl_bridge.campaign_warm", str(design_path),
             str(-1 if cpu is None else cpu)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log)
        self._fly_lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[tuple[int, str], dict[str, Any]] = {}
        self._eof = False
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


# -- the warm streamer process ------------------------------------------------------------
class _PostClient:
    """The streamer's side of the worker's :mod:`sitl_bridge.campaign_post` child: the
    methods of :class:`~sitl_bridge.recorder_proc.RecorderClient`, one flight after another
    on one pipe, and nothing waits at the end of a flight."""

    def __init__(self, cpu_away: bool, on_checked: Any) -> None:
        from .recorder_proc import _away_from_us, _grow_pipe

        self.proc = subprocess.Popen([sys.executable, "-m", "sitl_bridge.campaign_post"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        assert self.proc.stdin is not None
        if cpu_away:
            _away_from_us(self.proc.pid)
        _grow_pipe(self.proc.stdin.fileno())
        self._pipe: IO[bytes] = self.proc.stdin
        self.count = 0
        self._last_flush = time.monotonic()
        threading.Thread(target=self._read, args=(on_checked,), daemon=True).start()

    def _read(self, on_checked: Any) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                on_checked(json.loads(line))
            except (json.JSONDecodeError, KeyError, TypeError):
                continue

    @property
    def alive(self) -> bool:
        """The child is running."""
        return self.proc.poll() is None

    def start(self, job: dict[str, Any], design_doc: dict[str, Any], metadata: dict[str, str]
              ) -> None:
        """A flight begins: its START record."""
        from .recorder_proc import KIND_START

        self._send(KIND_START, json.dumps({"design": design_doc, "metadata": metadata,
                                           "job": job}).encode())

    def _send(self, kind: int, payload: bytes) -> None:
        from .errors import RecordingError
        from .recorder_proc import _HEADER, _PIPE_FLUSH_S

        try:
            self._pipe.write(_HEADER.pack(kind, time.time_ns(), len(payload)))
            self._pipe.write(payload)
            self.count += 1
            now = time.monotonic()
            if now - self._last_flush >= _PIPE_FLUSH_S:
                self._pipe.flush()
                self._last_flush = now
        except (BrokenPipeError, ValueError):
            raise RecordingError(f"the recording child {self.proc.pid} stopped") from None

    def mavlink(self, msg: Any, direction: str) -> None:
        """Forward one MAVLink frame."""
        from .recorder_proc import KIND_RX, KIND_TX

        buf = msg.get_msgbuf()
        if buf:
            self._send(KIND_RX if direction == "rx" else KIND_TX, bytes(buf))

    def state(self, t_vehicle_s: float, x: tuple[float, ...]) -> None:
        """Forward a state sample."""
        from .recorder_proc import _SEVEN, KIND_STATE

        self._send(KIND_STATE, _SEVEN.pack(t_vehicle_s, *x))

    def torque(self, t_vehicle_s: float, torque_nm: tuple[float, float, float],
               normalized: tuple[float, float, float]) -> None:
        """Forward a torque setpoint."""
        from .recorder_proc import _SEVEN, KIND_TORQUE

        self._send(KIND_TORQUE, _SEVEN.pack(t_vehicle_s, *torque_nm, *normalized))

    def event(self, text: str, level: str = "info", name: str = "sitl-bridge",
              t_vehicle_s: float | None = None) -> None:
        """Forward an event line."""
        from .recorder_proc import KIND_EVENT

        self._send(KIND_EVENT, json.dumps([text, level, name, t_vehicle_s]).encode())

    def finish(self, flown: bool, wall_s: float) -> None:
        """The flight ended (``flown``: to its end, so the child checks it)."""
        from .campaign_post import KIND_END

        self._send(KIND_END, json.dumps({"flown": flown, "wall_s": wall_s}).encode())
        self._pipe.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """End the pipe and stop the child."""
        try:
            self._pipe.close()
        except (BrokenPipeError, OSError):
            pass
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def _emit(lock: threading.Lock, msg: dict[str, Any]) -> None:
    with lock:
        sys.stdout.write(json.dumps(msg) + "\n")
        sys.stdout.flush()


def _new_flight(link: Any, info: Any, job: dict[str, Any], af: Any) -> None:
    """MAV_CMD_USER_2 with the flight's body constants and seed; PARAM_SET of the noise."""
    from .client import _MAV_RESULTS, wait_for
    from .errors import LinkTimeout, VehicleRefused
    from .link import mavlink
    from .params import REAL32, definitions
    from .upload import set_param
    from .vehicle import MAV_CMD_NEW_FLIGHT

    h = af.jr_kg_m2 * af.omega_r_rad_s
    for attempt in range(20):
        link.send(link.mav.command_int_encode(
            info.sysid, info.compid, 0, MAV_CMD_NEW_FLIGHT, attempt, 0, af.ixx_kg_m2,
            af.iyy_kg_m2, af.izz_kg_m2, h, int(job["seed"]), 0, af.actuator_tau_s))
        ack = wait_for(link, lambda m: m.get_type() == "COMMAND_ACK"
                       and m.command == MAV_CMD_NEW_FLIGHT and m.result in _MAV_RESULTS, 0.25)
        if ack is not None:
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise VehicleRefused(f"new flight refused with result {ack.result}")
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

    from mavquad.design import design_from_dict

    from .campaign import _toml
    from .cli import _lockstep_cpu
    from .client import identify
    from .errors import LinkError, LinkTimeout, RecordingError, VehicleRefused
    from .fly import fly
    from .link import open_link
    from .vary import airframe_for

    signal.signal(signal.SIGTERM, lambda *_a: sys.exit(0))
    out_lock = threading.Lock()
    design = design_from_dict(json.loads(Path(design_path).read_text()), source=design_path)
    work = Path(design_path).parent / "flights"
    work.mkdir(exist_ok=True)
    tag = f"warm_{os.getpid()}"
    toml, port_file = work / f"{tag}.toml", work / f"{tag}.port"
    toml.write_text(_toml(design.airframe))
    port_file.unlink(missing_ok=True)
    pin = ["--cpu", str(cpu)] if cpu is not None else []
    sim = subprocess.Popen([sys.executable, "-m", "sitl_bridge.cli", "sim", "--listen",
                            "udpin:127.0.0.1:0", "--port-file", str(port_file), "--lockstep",
                            "--airframe", str(toml), *pin],
                           stdout=subprocess.DEVNULL, stderr=sys.stderr)
    posts: list[_PostClient] = []
    try:
        deadline = time.monotonic() + _START_TIMEOUT_S
        while True:
            try:
                port = int(port_file.read_text())
                break
            except (OSError, ValueError):
                if sim.poll() is not None or time.monotonic() > deadline:
                    raise LinkError(f"vehicle did not start (exit {sim.poll()})") from None
                time.sleep(0.01)
        mine = cpu if cpu is not None else _lockstep_cpu(port)
        if mine is not None:
            os.sched_setaffinity(0, {mine})
        link = open_link(f"udpout:127.0.0.1:{port}")
        info = identify(link, 10.0)
        def checked(msg: dict[str, Any]) -> None:
            _emit(out_lock, {"kind": "checked", "index": int(msg["index"]), "rc": msg["rc"]})

        post: _PostClient | None = None
        _emit(out_lock, {"kind": "ready", "index": -1, "port": port})
        for line in sys.stdin:
            job = json.loads(line)
            index = int(job["index"])
            if post is None or not post.alive:
                post = _PostClient(mine is not None, checked)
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
        for pc in posts:
            pc.close()
        if sim.poll() is None:
            sim.terminate()
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
        toml.unlink(missing_ok=True)
        port_file.unlink(missing_ok=True)
    return 0


if __name__ == "__main__":
    _cpu = int(sys.argv[2]) if len(sys.argv) > 2 else -1
    raise SystemExit(serve(sys.argv[1], None if _cpu < 0 else _cpu))
