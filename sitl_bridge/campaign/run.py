"""Robustness campaigns: many lockstep SITL flights over a sampled uncertainty set, on Dask.

A campaign is a directory::

    DIR/campaign.json          what was asked (design hash, SPEC, flights, seed, sampler)
    DIR/design.json            the design flown
    DIR/flights/flight_0007.*  per flight: airframe TOML, MCAP, vehicle stats, result JSON
    DIR/results.csv            one row per flight
    DIR/report.md, poles.png   the fleet report (:mod:`sitl_bridge.campaign.report`)

A cold flight (``warm=False``, and every flight over a lossy link) is what ``sitl-bridge sim
--lockstep`` and ``sitl-bridge fly --record`` do by hand: two processes on the worker's
loopback (three with a lossy link: a relay between them), pinned together to one CPU when the
worker has a slot number. A warm flight (the default for loss-free flights) flies on the
worker's kept vehicle and streamer, made new between flights
(:mod:`sitl_bridge.campaign.warm`). The flight's MCAP is then pole-checked on the worker. A
flight whose processes fail or outlive ``timeout_s`` is a result with status ``crashed`` or
``timeout``, not a lost one; its result JSON is written like any other, atomically, last. A
rerun with the same DIR skips every flight with a result JSON.

Dask: :func:`run_campaign` takes a ``distributed.Client``; the CLI makes a ``LocalCluster``
(one single-threaded worker per CPU, no scheduler to start) or connects to ``--scheduler``.
Workers of a remote cluster need this package installed and DIR on a shared file system
(the rows come back to the client either way; the MCAP files stay where the worker wrote them).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from mavquad.airframe import Airframe
from mavquad.design import LoadedDesign, design_from_dict, design_hash
from mavquad.plant import DEFAULT_RATE_HZ, FlownPlant, closed_loop_poles

from ..errors import BridgeError
from .vary import Dimension, airframe_for, parse_spec, sample

__all__ = ["CampaignError", "CampaignConfig", "FlightPlan", "plan_flights", "run_flight",
           "predicted_poles", "run_campaign", "load_results", "stop_all", "CSV_FIELDS"]

#: Default noise levels of the vehicle (SIM_NOISE_ATT rad, SIM_NOISE_GYR rad/s); ``noise``
#: multiplies them.
_NOISE_PARAMS = ("SIM_NOISE_ATT", "SIM_NOISE_GYR")
#: Lockstep wait before a packet counts as lost (only with a lossy link), ms.
_LOCKSTEP_TIMEOUT_MS = 10.0


class CampaignError(BridgeError, ValueError):
    """A campaign that cannot start (a DIR holding another campaign, a bad setting)."""


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign flies. ``spec`` follows :mod:`sitl_bridge.campaign.vary`."""

    flights: int
    spec: str
    seed: int = 0
    sampler: str = "lhs"
    duration_s: float = 10.0
    init_rad: tuple[float, float, float] = (0.3, -0.2, 0.1)
    timeout_s: float = 120.0
    #: fly loss-free flights on warm workers (:mod:`sitl_bridge.campaign.warm`)
    warm: bool = True

    def identity(self, design_doc: dict[str, Any]) -> dict[str, Any]:
        """What must match for a rerun to resume (not the timeout, nor warm or cold)."""
        d = asdict(self)
        d.pop("timeout_s")
        d.pop("warm")
        d["init_rad"] = list(self.init_rad)
        d["design_sha256"] = design_hash(design_doc)
        return d


@dataclass(frozen=True)
class FlightPlan:
    """One flight: its index, the sampled point and the vehicle's noise seed."""

    index: int
    point: dict[str, float]
    seed: int

    @property
    def stem(self) -> str:
        """File name stem under ``DIR/flights``."""
        return f"flight_{self.index:04d}"


def plan_flights(cfg: CampaignConfig, design: LoadedDesign) -> tuple[list[Dimension],
                                                                     list[FlightPlan]]:
    """The dimensions of the SPEC and one plan per flight (pure, seeded)."""
    dims = parse_spec(cfg.spec, design.airframe, design)
    points = sample(dims, cfg.flights, cfg.seed, cfg.sampler)
    return dims, [FlightPlan(i, p, cfg.seed * 100_003 + i) for i, p in enumerate(points)]


def predicted_poles(design: LoadedDesign, airframe: Airframe) -> np.ndarray:
    """The six slowest closed-loop poles of ``K`` on ``airframe`` as the campaign flies it
    (rad/s), sorted by imaginary then real part.

    The flown plant of :mod:`mavquad.plant`: ``b = l / I``, the airframe's actuator lag, the
    vehicle's 250 Hz zero-order hold (lockstep, no delay), and the rotor's gyroscopic coupling
    as the simulated vehicle has it (the physical cross product: ``A[1, 3] = -Jr Omega_r /
    Ixx``, ``A[3, 1] = +Jr Omega_r / Iyy``).
    """
    h = airframe.jr_kg_m2 * airframe.omega_r_rad_s
    q = (-h / airframe.ixx_kg_m2, h / airframe.iyy_kg_m2)
    plant = FlownPlant(airframe.actuator_tau_s, DEFAULT_RATE_HZ, 0)
    poles = closed_loop_poles(np.asarray(design.k, dtype=float), airframe.b(), plant, q=q)[0]
    poles = poles[np.argsort(-poles.real)][:6]
    return poles[np.lexsort((poles.real, poles.imag))]


class _NoPort(RuntimeError):
    """A flight process ended before saying which port it bound."""


def _read_port(path: Path, proc: subprocess.Popen[bytes], log: Path,
               timeout_s: float = 30.0) -> int:
    """The port a process wrote to ``path`` (``--port-file``), once it has."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            return int(path.read_text())
        except (OSError, ValueError):
            pass
        if proc.poll() is not None:
            raise _NoPort(f"exit {proc.returncode} before binding: {_tail(log)}")
        time.sleep(0.01)
    raise _NoPort(f"no port after {timeout_s:g} s")


def _toml(airframe: Airframe) -> str:
    rows = ["[airframe]"]
    for name, value in asdict(airframe).items():
        rows.append(f"{name} = {json.dumps(value)}")
    return "\n".join(rows) + "\n"


def _bridge(*args: str) -> list[str]:
    return [sys.executable, "-m", "sitl_bridge.cli", *args]


#: Every flight process this process started and has not reaped (for :func:`stop_all`).
_LIVE: set[subprocess.Popen[bytes]] = set()
_LIVE_LOCK = threading.Lock()
_STOPPING = threading.Event()


def _start(cmd: list[str], log: IO[bytes]) -> subprocess.Popen[bytes]:
    if _STOPPING.is_set():
        raise CampaignError("the campaign is stopping")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    with _LIVE_LOCK:
        _LIVE.add(proc)
    return proc


def _stop(proc: subprocess.Popen[bytes] | None) -> None:
    if proc is None:
        return
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    with _LIVE_LOCK:
        _LIVE.discard(proc)


def stop_all() -> int:
    """Stop every flight process of this process's workers (Ctrl-C, SIGTERM); returns how
    many were still running. Flights cut short this way leave no result: a rerun flies them.
    """
    _STOPPING.set()
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
    return sum(p.returncode not in (0, None) for p in procs)


def _tail(path: Path, n: int = 3) -> str:
    try:
        lines = [s for s in path.read_text(errors="replace").splitlines() if s.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def _write_json_atomically(path: Path, doc: dict[str, Any], *, exclusive: bool = False
                           ) -> bool:
    """Write ``doc`` to ``path`` whole or not at all; ``exclusive``: only if no file is there
    (a row the supervisor wrote, e.g. a timeout, stays final). Returns whether it wrote."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    tmp = Path(name)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps(doc, indent=1) + "\n")
        if not exclusive:
            os.replace(tmp, path)
            return True
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        return True
    finally:
        tmp.unlink(missing_ok=True)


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
    toml.write_text(_toml(af))
    files = {n: fdir / f"{plan.stem}.{n}" for n in (
        "mcap", "stats.json", "sim.port", "relay.port", "sim.log", "fly.log", "relay.log")}
    for stale in files.values():
        stale.unlink(missing_ok=True)
    mcap, stats = files["mcap"], files["stats.json"]
    row = _base_row(plan, cpu)
    t0 = time.monotonic()
    code, failure, sim = _run_processes(plan, cfg, design_path, toml, files, cpu)
    if code in (130, -signal.SIGINT, -signal.SIGTERM) or _STOPPING.is_set():
        row["status"] = "interrupted"  # no result file: a rerun flies it again
        return row
    row["wall_s"] = round(time.monotonic() - t0, 3)
    if failure:
        row["status"], row["detail"] = "crashed", failure
    elif code is None:
        row["status"], row["detail"] = "timeout", f"no end within {cfg.timeout_s:g} s"
    elif code != 0:
        row["status"] = "crashed"
        row["detail"] = f"fly exit {code}: {_tail(files['fly.log'])}"
    elif sim is not None and sim.returncode not in (0, -signal.SIGTERM):
        row["status"] = "crashed"
        row["detail"] = f"vehicle exit {sim.returncode}: {_tail(files['sim.log'])}"
    try:
        st = json.loads(stats.read_text())
        row["held_periods"] = st.get("held_periods", 0)
        row["failsafes"] = st.get("failsafes", 0)
    except (OSError, json.JSONDecodeError):
        pass
    _add_theory(row, design, af)
    if not row["status"]:
        try:
            res = check_flight(read_log(mcap), design)
            row["status"], row["verdict"] = "ok", res.verdict
            _add_check(row, res)
        except LogError as exc:
            row["status"], row["detail"] = "check-failed", str(exc)
    _write_json_atomically(fdir / f"{plan.stem}.json", row)
    return row


def _base_row(plan: FlightPlan, cpu: int | None) -> dict[str, Any]:
    """The result row of a flight before it is flown: what was planned, no outcome yet."""
    return {"index": plan.index, **{f"vary_{k}": v for k, v in plan.point.items()},
            "seed": plan.seed, "cpu": cpu, "status": "", "verdict": "", "detail": "",
            "mcap": f"flights/{plan.stem}.mcap"}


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
    sim_args = ["sim", "--listen", "udpin:127.0.0.1:0", "--port-file", str(files["sim.port"]),
                "--lockstep", "--airframe", str(toml), "--seed", str(plan.seed), "--stats",
                str(files["stats.json"]), "--exit-with-parent"]
    noise = plan.point.get("noise")
    if noise is not None:
        from ..params.definitions import definitions

        defaults = {d.name: d.default for d in definitions("px4")}
        sim_args += [a for n in _NOISE_PARAMS for a in ("--param", f"{n}={defaults[n] * noise}")]
    if loss > 0:
        sim_args += ["--lockstep-timeout-ms", str(_LOCKSTEP_TIMEOUT_MS)]
    pin = [] if cpu is None else ["--cpu", str(cpu)]
    sim = relay = None
    code: int | None = None
    failure = ""
    try:
        with open(files["sim.log"], "wb") as sim_log:
            sim = _start(_bridge(*sim_args, *pin), sim_log)
        vport = port = _read_port(files["sim.port"], sim, files["sim.log"])
        if loss > 0:
            with open(files["relay.log"], "wb") as relay_log:
                relay = _start(_bridge(
                    "relay", "--listen", "udpin:127.0.0.1:0", "--port-file",
                    str(files["relay.port"]), "--to", f"127.0.0.1:{vport}", "--loss",
                    repr(loss), "--seed", str(plan.seed), "--exit-with-parent"), relay_log)
            port = _read_port(files["relay.port"], relay, files["relay.log"])
        init = ",".join(repr(v) for v in cfg.init_rad)
        with open(files["fly.log"], "wb") as fly_log:
            fly = _start(_bridge(
                "fly", "--design", str(design_path), "--connect", f"udpout:127.0.0.1:{port}",
                "--duration", repr(cfg.duration_s), "--init", init, "--record",
                str(files["mcap"]), *pin), fly_log)
            try:
                code = fly.wait(timeout=cfg.timeout_s)
            except subprocess.TimeoutExpired:
                code = None
            finally:
                _stop(fly)
    except _NoPort as exc:
        failure = f"{'relay' if sim is not None and relay is not None else 'vehicle'}: {exc}"
    finally:
        _stop(relay)
        _stop(sim)
    return code, failure, sim


def _add_check(row: dict[str, Any], res: Any) -> None:
    poles = res.identification.poles
    row["ident_poles"] = [[float(p.real), float(p.imag)] for p in poles]
    row["rightmost_re"] = float(np.max(poles.real)) if poles.size else math.nan
    row["max_retained_error"] = max((m["error"] for m in res.matches), default=math.nan)
    row["residue_max_re"] = max((r["pole"][0] for r in res.residues), default=math.nan)
    row["radius_ok"] = res.radius_ok
    row["gamma_ok"] = res.gamma_ok
    # did the flight land on its own plant's predicted poles (each within 3 sigma)?
    pred = [complex(*p) for p in row["pred_poles"]]
    dist = []
    for m in res.matches:
        ident = complex(*m["identified"])
        near = min(pred, key=lambda p: abs(p - complex(*m["designed"])))
        dist.append(abs(ident - near) / max(m["sigma"], 1e-9))
    row["pred_match"] = bool(dist) and max(dist) <= 3.0
    row["pred_distance_sigma"] = max(dist, default=math.nan)
    if res.notes:
        row["detail"] = "; ".join(res.notes)


def _add_theory(row: dict[str, Any], design: LoadedDesign, af: Airframe) -> None:
    """The sampled plant's predicted poles, and whether they keep the design's promise."""
    pred = predicted_poles(design, af)
    row["pred_poles"] = [[float(p.real), float(p.imag)] for p in pred]
    left = list(pred)
    worst = 0.0
    for d in design.desired:
        j = int(np.argmin([abs(p - d) for p in left]))
        worst = max(worst, abs(left[j] - d))
        left.pop(j)
    row["pred_error"] = float(worst)
    row["pred_ok"] = bool(worst <= design.radius and all(p.real < design.gamma for p in left))


CSV_FIELDS = ("index", "status", "verdict", "seed", "wall_s", "rightmost_re",
              "max_retained_error", "residue_max_re", "radius_ok", "gamma_ok", "pred_ok",
              "pred_error", "pred_match", "pred_distance_sigma", "held_periods", "failsafes",
              "mcap", "detail")


def load_results(out: Path) -> dict[int, dict[str, Any]]:
    """Every finished flight's row under ``out/flights`` (by index)."""
    rows: dict[int, dict[str, Any]] = {}
    for p in sorted((out / "flights").glob("flight_*.json")):
        if p.name.count(".") != 1:
            continue  # stats files
        try:
            row = json.loads(p.read_text())
            rows[int(row["index"])] = row
        except (OSError, json.JSONDecodeError, KeyError, ValueError):
            continue  # half-written by a killed run: flown again
    return rows


@dataclass
class Progress:
    """Flights done, passed, failed, and an ETA."""

    total: int
    skipped: int = 0
    done: int = 0
    passed: int = 0
    failed: int = 0
    broken: int = 0
    t0: float = field(default_factory=time.monotonic)

    def add(self, row: dict[str, Any]) -> None:
        """Count one finished flight."""
        self.done += 1
        if row.get("verdict") == "PASS":
            self.passed += 1
        elif row.get("verdict") == "FAIL":
            self.failed += 1
        else:
            self.broken += 1

    def line(self) -> str:
        """One progress line."""
        todo = self.total - self.skipped
        left = todo - self.done
        el = time.monotonic() - self.t0
        eta = "?" if self.done == 0 else time.strftime(
            "%H:%M:%S", time.gmtime(el / self.done * left))
        width = 24
        filled = 0 if todo == 0 else round(width * self.done / todo)
        return (f"[{'#' * filled}{'.' * (width - filled)}] {self.done + self.skipped}/"
                f"{self.total} flights ({self.skipped} already done), {self.passed} passed, "
                f"{self.failed} failed, {self.broken} crashed or timed out, ETA {eta}")


def _worker_cpu() -> int | None:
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


def _flight_task(plan: FlightPlan, cfg: CampaignConfig, design_text: str, out_dir: str,
                 pin: bool) -> dict[str, Any]:
    """A flight on a Dask worker: whatever goes wrong there is a result, not a lost flight."""
    return flight_as_result(run_flight, plan, cfg, design_text, out_dir, pin)


def flight_as_result(fly: Callable[..., dict[str, Any]], plan: FlightPlan, cfg: CampaignConfig,
                     design_text: str, out_dir: str, pin: bool) -> dict[str, Any]:
    """``fly(plan, cfg, design_text, out_dir, cpu)``, any exception turned into the flight's
    row (written), or an "interrupted" row while the campaign stops."""
    try:
        return fly(plan, cfg, design_text, out_dir, _worker_cpu() if pin else None)
    except Exception as exc:  # noqa: BLE001 - reported as the flight's result
        if _STOPPING.is_set():
            return {"index": plan.index, "status": "interrupted"}
        row = _base_row(plan, None)
        row["status"], row["detail"] = "crashed", f"on the worker: {type(exc).__name__}: {exc}"
        try:
            _write_json_atomically(Path(out_dir) / "flights" / f"{plan.stem}.json", row)
        except OSError:
            pass
        return row


def _warm_ok(cfg: CampaignConfig, plan: FlightPlan) -> bool:
    """Flies warm: warm campaigns, loss-free flights (a lossy one needs its seeded relay)."""
    return cfg.warm and not plan.point.get("loss", 0.0) > 0


def prepare(cfg: CampaignConfig, design_path: Path, out: Path
            ) -> tuple[LoadedDesign, str, list[Dimension], list[FlightPlan]]:
    """Check and write ``campaign.json`` and ``design.json``; refuse a DIR of another
    campaign."""
    design_text = design_path.read_text(encoding="utf-8")
    design = design_from_dict(json.loads(design_text), source=str(design_path))
    dims, plans = plan_flights(cfg, design)
    if cfg.duration_s <= 0 or cfg.timeout_s <= 0:
        raise CampaignError("--duration and --timeout must be positive (s)")
    ident = cfg.identity(design.doc)
    meta = out / "campaign.json"
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
        except json.JSONDecodeError:
            raise CampaignError(f"{meta}: not valid JSON; remove it or use another --out"
                                ) from None
        if old != ident:
            diff = sorted(k for k in set(old) | set(ident) if old.get(k) != ident.get(k))
            raise CampaignError(f"{out} holds another campaign (differs in {', '.join(diff)}); "
                                "use another --out, or the same settings to resume it")
    out.mkdir(parents=True, exist_ok=True)
    (out / "flights").mkdir(exist_ok=True)
    _write_json_atomically(meta, ident)
    (out / "design.json").write_text(design_text)
    return design, design_text, dims, plans


def run_campaign(client: Any, cfg: CampaignConfig, design_path: Path, out: Path, *,
                 pin: bool = True, progress: Callable[[str], None] | None = None
                 ) -> tuple[LoadedDesign, list[Dimension], list[dict[str, Any]]]:
    """Fly every planned flight not already done, on the Dask ``client`` (None: in this
    process, one after the other). Returns the design, the dimensions and all rows by index.
    """
    design, design_text, dims, plans = prepare(cfg, design_path, out)
    done = load_results(out)
    todo = [p for p in plans if p.index not in done]
    prog = Progress(len(plans), skipped=len(plans) - len(todo))
    say = progress or (lambda _s: None)
    say(prog.line())
    from .warm import _warm_flight_task, close_warm

    results: Iterable[dict[str, Any]]
    pool = None
    if client is None and not any(_warm_ok(cfg, p) for p in todo):
        results = (run_flight(p, cfg, design_text, str(out), None) for p in todo)
    elif client is None:
        from concurrent.futures import ThreadPoolExecutor, as_completed

        # two at a time: one flight flies while the previous one's check finishes
        pool = ThreadPoolExecutor(max_workers=2)
        futs = [pool.submit(_warm_flight_task if _warm_ok(cfg, p) else _flight_task, p, cfg,
                            design_text, str(out.resolve()), False) for p in todo]
        results = (f.result() for f in as_completed(futs))
    else:
        from distributed import as_completed as dask_completed

        # a key per campaign directory and settings: two campaigns on one cluster never share
        tag = hashlib.sha256(json.dumps([str(out.resolve()), cfg.identity(design.doc)],
                                        sort_keys=True).encode()).hexdigest()[:12]
        futures = [client.submit(_warm_flight_task if _warm_ok(cfg, p) else _flight_task, p,
                                 cfg, design_text, str(out.resolve()), pin,
                                 key=f"mavquad-flight-{tag}-{p.index}", pure=False)
                   for p in todo]
        results = (f.result() for f in dask_completed(futures))
    try:
        for row in results:
            if row.get("status") == "interrupted":
                continue
            done[int(row["index"])] = row
            prog.add(row)
            say(prog.line())
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if client is None:
            close_warm(str(out.resolve()))
        elif cfg.warm:
            client.run(close_warm, str(out.resolve()))
    return design, dims, [done[i] for i in sorted(done)]
