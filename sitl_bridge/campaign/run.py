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
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavquad.design import LoadedDesign, design_from_dict

from ..errors import CampaignError, InputError
from ..fly import require_own_loop
from .cold import flight_task, run_flight
from .plan import CampaignConfig, FlightPlan, plan_flights
from .rows import load_results, write_json_atomically
from .vary import Dimension

__all__ = ["run_campaign", "prepare", "Progress"]


@dataclass
class Progress:
    """Flights done, passed, failed, inconclusive, crashed or timed out, and an ETA (the
    same four outcomes as the final summary)."""

    total: int
    skipped: int = 0
    done: int = 0
    passed: int = 0
    failed: int = 0
    inconclusive: int = 0
    broken: int = 0
    t0: float = field(default_factory=time.monotonic)

    def add(self, row: dict[str, Any]) -> None:
        """Count one finished flight."""
        self.done += 1
        if row.get("verdict") == "PASS":
            self.passed += 1
        elif row.get("verdict") == "FAIL":
            self.failed += 1
        elif row.get("verdict") == "INCONCLUSIVE":
            self.inconclusive += 1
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
                f"{self.failed} failed, {self.inconclusive} inconclusive, {self.broken} crashed or "
                f"timed out, ETA {eta}")


def _warm_ok(cfg: CampaignConfig, plan: FlightPlan) -> bool:
    """Flies warm: warm campaigns, loss-free flights (a lossy one needs its seeded relay)."""
    return cfg.warm and not plan.point.get("loss", 0.0) > 0


def prepare(cfg: CampaignConfig, design_path: Path, out: Path
            ) -> tuple[LoadedDesign, str, list[Dimension], list[FlightPlan]]:
    """Check and write ``campaign.json`` and ``design.json``; refuse a DIR of another
    campaign."""
    design_text = design_path.read_text(encoding="utf-8")
    design = design_from_dict(json.loads(design_text), source=str(design_path))
    try:
        require_own_loop(design)
    except InputError as exc:
        raise CampaignError(f"{design_path}: {exc}") from None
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
    write_json_atomically(meta, ident)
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
    from .warm import close_warm, warm_flight_task

    results: Iterable[dict[str, Any]]
    pool = None
    if client is None and not any(_warm_ok(cfg, p) for p in todo):
        results = (run_flight(p, cfg, design_text, str(out), None) for p in todo)
    elif client is None:
        from concurrent.futures import ThreadPoolExecutor, as_completed

        # two at a time: one flight flies while the previous one's check finishes
        pool = ThreadPoolExecutor(max_workers=2)
        futs = [pool.submit(warm_flight_task if _warm_ok(cfg, p) else flight_task, p, cfg,
                            design_text, str(out.resolve()), False) for p in todo]
        results = (f.result() for f in as_completed(futs))
    else:
        from distributed import as_completed as dask_completed

        # a key per campaign directory and settings: two campaigns on one cluster never share
        tag = hashlib.sha256(json.dumps([str(out.resolve()), cfg.identity(design.doc)],
                                        sort_keys=True).encode()).hexdigest()[:12]
        futures = [client.submit(warm_flight_task if _warm_ok(cfg, p) else flight_task, p,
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
